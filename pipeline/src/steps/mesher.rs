//! Meshing with gmsh, shared by the stages that make tetrahedra (the
//! wall's volume and the balloon): not a stage of its own.

use crate::error::{Error, Result};
use crate::gmsh;
use crate::stage::StageCtx;
use gut_mesh::msh;
use stages::Surface;

/// Mesh the volume bounded by a surface's discrete `solid` blocks with gmsh:
/// writes `<stem>.stl`, `<stem>.geo`, runs gmsh into `<stem>.msh`, reads it
/// back and checks it. `loops` are the surface loops (entity ids, 1-based,
/// in `solid` order; the first is the outer boundary, the others holes);
/// the physical volume is `<stem>` with tag 1 and the physical surfaces
/// take tags 2, 3, … in `phys` order. Returns gmsh, the mesh, its quality
/// and gmsh's seconds.
pub fn mesh_discrete(
    ctx: &StageCtx,
    stem: &str,
    surface: &Surface,
    loops: &[Vec<usize>],
    what: &str,
    phys: &[(String, Vec<usize>)],
) -> Result<(
    std::path::PathBuf,
    msh::TetMesh,
    msh::Quality,
    f64,
    &'static str,
    f64,
)> {
    let algorithm = match ctx.params.typed.volume.algorithm.as_str() {
        "hxt" => 10,
        "delaunay" => 1,
        "frontal" => 4,
        other => {
            return Err(Error::input(format!(
                "`volume.algorithm` = `{other}`: use hxt, delaunay or frontal"
            )))
        }
    };
    let threads = ctx.params.typed.volume.threads.max(1);
    let max_size = ctx.params.typed.volume.max_size;
    let threshold = ctx.params.typed.volume.optimize_threshold;
    let floor = ctx.params.typed.volume.min_radius_ratio;
    let quality = |threshold: f64| -> Result<String> {
        Ok(format!(
        "Mesh.Optimize = 1;\nMesh.OptimizeThreshold = {threshold};\nMesh.OptimizeNetgen = {};\nMesh.MeshSizeFactor = {};\n{}",
        ctx.params.typed.volume.netgen as u8,
        ctx.params.typed.volume.size_factor,
        if max_size > 0.0 {
            format!("Mesh.MeshSizeMax = {max_size};\n")
        } else {
            String::new()
        }
    ))
    };
    let exe = gmsh::locate()?;
    let stl = format!("{stem}.stl");
    super::write_stl(ctx.out, &stl, surface, true)?;
    let mut geo = format!("// written by pipeline: {what}\nMerge \"{stl}\";\n");
    for (i, l) in loops.iter().enumerate() {
        let list: Vec<String> = l.iter().map(|e| e.to_string()).collect();
        geo.push_str(&format!(
            "Surface Loop({}) = {{{}}};\n",
            i + 1,
            list.join(", ")
        ));
    }
    let all: Vec<String> = (1..=loops.len()).map(|i| i.to_string()).collect();
    geo.push_str(&format!(
        "Volume(1) = {{{}}};\nPhysical Volume(\"{stem}\", 1) = {{1}};\n",
        all.join(", ")
    ));
    for (i, (name, ents)) in phys.iter().enumerate() {
        let list: Vec<String> = ents.iter().map(|e| e.to_string()).collect();
        geo.push_str(&format!(
            "Physical Surface(\"{name}\", {}) = {{{}}};\n",
            i + 2,
            list.join(", ")
        ));
    }
    let geo_name = format!("{stem}.geo");
    let geo_path = ctx.out.join(&geo_name);
    let msh_name = format!("{stem}.msh");
    let msh_path = ctx.out.join(&msh_name);
    let nt = threads.to_string();
    let t0 = std::time::Instant::now();
    // one run of gmsh with 3-D algorithm `alg`, read back and checked
    let attempt = |alg: i32, threshold: f64| -> Result<(msh::TetMesh, msh::Quality)> {
        let text = format!(
            "{geo}Mesh.Algorithm3D = {alg};\nGeneral.NumThreads = {threads};\n{}",
            quality(threshold)?
        );
        std::fs::write(&geo_path, &text).map_err(|e| Error::io("cannot write", &geo_path, e))?;
        let _ = std::fs::remove_file(&msh_path);
        gmsh::run(
            &exe,
            ctx.out,
            &[
                "-3", &geo_name, "-o", &msh_name, "-format", "msh41", "-nt", &nt,
            ],
            &msh_path,
        )?;
        let text = std::fs::read_to_string(&msh_path)
            .map_err(|e| Error::io("cannot read", &msh_path, e))?;
        let mesh = msh::parse(&text).map_err(|e| {
            Error::internal(format!(
                "gmsh wrote an unreadable `{}`: {e}",
                msh_path.display()
            ))
        })?;
        let q = msh::quality(&mesh);
        if q.tets == 0 {
            return Err(Error::internal(
                "gmsh produced no tetrahedra (see gmsh.log)",
            ));
        }
        if q.inverted > 0 {
            return Err(Error::internal(format!(
                "gmsh produced {} inverted tetrahedra (see gmsh.log)",
                q.inverted
            )));
        }
        // a boundary it did not fully recover (gmsh can say nothing):
        // boundary faces that are no tetrahedron's face, nodes in no
        // tetrahedron
        let loose = mesh
            .boundary_face_cells()
            .iter()
            .filter(|c| c.is_none())
            .count();
        let mut used_node = vec![false; mesh.vertices.len()];
        for t in &mesh.tets {
            for &v in t {
                used_node[v as usize] = true;
            }
        }
        let orphans = used_node.iter().filter(|u| !**u).count();
        if loose > 0 || orphans > 0 {
            return Err(Error::internal(format!(
                "gmsh's volume mesh does not fill the wall's boundary: {loose} boundary faces are no tetrahedron's face and {orphans} nodes belong to no tetrahedron"
            )));
        }
        Ok((mesh, q))
    };
    // HXT cannot always recover a boundary with near-contacts that the
    // Delaunay mesher (TetGen's recovery) still takes: try it before
    // giving up
    let fallback: &[i32] = if algorithm == 10 {
        &[10, 1]
    } else {
        &[algorithm]
    };
    let mut result = None;
    for (k, &alg) in fallback.iter().enumerate() {
        match attempt(alg, threshold) {
            Ok(r) => {
                result = Some((alg, r));
                break;
            }
            Err(_) if k + 1 < fallback.len() => {}
            Err(e) => return Err(e),
        }
    }
    let mut threshold_used = threshold;
    let Some((used, (mut mesh, mut q))) = result else {
        return Err(Error::internal("gmsh was not run"));
    };
    // tets below the floor, and few tets for a stronger optimisation to
    // work on (at most 5 % below 0.5, where its cost goes): mesh once more
    // with it and keep the better mesh. Where many tets are poor (a wall
    // one tet thick on long triangles) it costs several times the meshing
    // and rarely helps; the warning then gives the fix.
    const STRONG: f64 = 0.5;
    if q.below(floor) > 0 && threshold < STRONG && q.below(STRONG) * 20 <= q.tets {
        // the first run's files are kept aside and put back unless the
        // second mesh is better: the stage's .geo, .msh and log stay one run's
        let files: Vec<std::path::PathBuf> = [&geo_name, &msh_name, &"gmsh.log".to_string()]
            .iter()
            .map(|f| ctx.out.join(f))
            .collect();
        let aside = |p: &std::path::Path| p.with_extension("first");
        for f in &files {
            if f.exists() {
                std::fs::rename(f, aside(f)).map_err(|e| Error::io("cannot move", f, e))?;
            }
        }
        let better = match attempt(used, STRONG) {
            Ok((m2, q2)) if q2.min_radius_ratio > q.min_radius_ratio => Some((m2, q2)),
            _ => None,
        };
        for f in &files {
            let a = aside(f);
            if !a.exists() {
                continue;
            }
            if better.is_some() {
                let _ = std::fs::remove_file(&a);
            } else {
                std::fs::rename(&a, f).map_err(|e| Error::io("cannot move", &a, e))?;
            }
        }
        if let Some((m2, q2)) = better {
            mesh = m2;
            q = q2;
            threshold_used = STRONG;
        }
    }
    let gmsh_seconds = t0.elapsed().as_secs_f64();
    let used = match used {
        10 => "hxt",
        1 => "delaunay",
        _ => "frontal",
    };
    Ok((exe, mesh, q, gmsh_seconds, used, threshold_used))
}
