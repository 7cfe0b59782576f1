//! volume: wall solid → tetrahedral mesh by gmsh, with physical groups
//! `wall` (volume), `lumen`, `serosa`, `inlet`, `outlet` and `group_<name>`
//! for painted groups. Keeps the input triangulation as the boundary
//! (discrete surfaces, one per `solid` block). Outputs `wall.msh` (4.1),
//! `wall.geo`, `wall.stl`, `gmsh.log`, `volume_report.json`.

use super::thicken::WALL_FILE;
use super::write_json;
use crate::case::Case;
use crate::error::{Error, Result};
use crate::gmsh;
use crate::stage::{Stage, StageCtx, StageOutput};
use serde_json::json;
use stages::msh;
use stages::Surface;
use std::collections::BTreeMap;

pub struct Volume;

/// Entity ids (1-based, file order of the non-empty `solid` blocks) and the
/// physical surface groups made of them.
pub fn physical_surfaces(wall: &Surface) -> Vec<(String, Vec<usize>)> {
    let counts = wall.group_face_counts();
    let mut entity = 0;
    let mut groups: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    for (g, name) in wall.groups.iter().enumerate() {
        if counts[g] == 0 {
            continue;
        }
        entity += 1;
        let (part, painted) = match name.split_once('/') {
            Some((part, p)) => (part.to_string(), Some(format!("group_{p}"))),
            None => (name.clone(), None),
        };
        for key in std::iter::once(part).chain(painted) {
            if !groups.contains_key(&key) {
                order.push(key.clone());
            }
            groups.entry(key).or_default().push(entity);
        }
    }
    let base = ["lumen", "serosa", "inlet", "outlet"];
    order.sort_by_key(|k| base.iter().position(|b| b == k).unwrap_or(base.len()));
    order
        .into_iter()
        .map(|k| {
            let v = groups.remove(&k).unwrap_or_default();
            (k, v)
        })
        .collect()
}

impl Stage for Volume {
    fn name(&self) -> &'static str {
        "volume"
    }
    fn version(&self) -> u32 {
        3
    }
    fn describe(&self) -> &'static str {
        "tetrahedralise the wall with gmsh and tag its boundary"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["thicken"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["volume"]
    }
    fn extra_inputs(&self, case: &Case) -> Result<BTreeMap<String, String>> {
        // the mesher's version changes the mesh, as cargo hashes rustc's
        let cache = case.dir.join(".cache").join("gmsh-version");
        let v = gmsh::locate()
            .and_then(|exe| gmsh::version_cached(&exe, &cache))
            .unwrap_or_else(|_| "missing".into());
        Ok([("gmsh_version".to_string(), v)].into())
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let wall_path = ctx.input("thicken", WALL_FILE)?;
        let wall = super::read_surface(&wall_path)?;
        let phys = physical_surfaces(&wall);
        let n_entities: usize = wall.group_face_counts().iter().filter(|&&c| c > 0).count();
        let (exe, mesh, q, gmsh_seconds, used, threshold_used) = mesh_discrete(
            ctx,
            "wall",
            &wall,
            &[(1..=n_entities).collect()],
            "the wall's discrete surfaces, meshed as one volume",
            &phys,
        )?;
        let mut group_faces = Vec::new();
        for (i, (name, _)) in phys.iter().enumerate() {
            let tag = (i + 2) as u32;
            let n = mesh.face_tags.iter().filter(|t| t.contains(&tag)).count();
            if n == 0 {
                return Err(Error::internal(format!(
                    "physical surface `{name}` came back empty from gmsh"
                )));
            }
            group_faces.push(json!({"name": name, "tag": tag, "faces": n}));
        }
        let expected = wall.signed_volume();
        let report = json!({
            "gmsh": gmsh::version(&exe).unwrap_or_default(),
            "gmsh_seconds": gmsh_seconds,
            "algorithm": used,
            "optimize_threshold": threshold_used,
            "quality": q,
            "wall_volume_cm3": expected,
            "volume_error": (q.volume_cm3 - expected).abs() / expected.abs().max(1e-300),
            "physical_volumes": [{"name": "wall", "tag": 1, "tets": q.tets}],
            "physical_surfaces": group_faces,
        });
        write_json(ctx.out, "volume_report.json", &report)?;
        let mut notes = vec![format!(
            "{} tetrahedra, {} nodes, {:.2} cm³; radius ratio min {:.3} mean {:.3}, {} slivers (< 0.1); 0 inverted; gmsh {:.2} s",
            q.tets, q.nodes, q.volume_cm3, q.min_radius_ratio, q.mean_radius_ratio, q.slivers, gmsh_seconds
        )];
        if threshold_used != ctx.params.f64("volume.optimize_threshold")? {
            notes.push(format!(
                "tetrahedra below the floor: meshed again with gmsh's optimiser at {threshold_used}, which mended them (`volume.optimize_threshold`)"
            ));
        }
        notes.push(format!("radius ratio histogram: {}", histogram_text(&q)));
        if let Some(w) = quality_warning(&q, ctx.params.f64("volume.min_radius_ratio")?) {
            notes.push(w);
        }
        if used != ctx.params.str("volume.algorithm")? {
            notes.push(format!(
                "warning: gmsh's {} mesher could not recover the wall's boundary; meshed with its {used} mesher instead",
                ctx.params.str("volume.algorithm")?
            ));
        }
        Ok(StageOutput { report, notes })
    }
}

/// `<0.001: 1, 0.001-0.01: 0, …` (bins with no tets left out).
pub fn histogram_text(q: &msh::Quality) -> String {
    let mut lo = 0.0;
    let mut parts = Vec::new();
    for &(hi, n) in &q.histogram {
        if n > 0 {
            let hi_s = if hi > 1.0 {
                "1".to_string()
            } else {
                format!("{hi}")
            };
            parts.push(if lo == 0.0 {
                format!("<{hi_s}: {n}")
            } else {
                format!("{lo}-{hi_s}: {n}")
            });
        }
        lo = hi;
    }
    parts.join(", ")
}

/// The warning for tetrahedra below the radius-ratio floor, with the cause
/// and the fix: slivers with all four corners on the wall's surface come
/// from the surface triangulation (or a wall thin against its triangles),
/// which only a finer, more regular surface mends; others are the volume
/// mesher's, which a stronger optimisation mends.
pub fn quality_warning(q: &msh::Quality, floor: f64) -> Option<String> {
    let bad = q.below(floor);
    if bad == 0 || q.tets == 0 {
        return None;
    }
    let cause = if q.boundary_slivers * 2 >= q.slivers.max(1) {
        format!(
            "{} of the {} slivers (< 0.1) have all four corners on the wall's surface: the cause is the surface \
             (triangles long against the wall's thickness, or badly shaped). What can help: a finer, regular \
             surface, `--set repair.target_edge_length=E` with E about half the wall thickness; then \
             `--set volume.optimize_threshold=0.5` (slower)",
            q.boundary_slivers, q.slivers
        )
    } else {
        format!(
            "{} of the {} slivers (< 0.1) have a corner inside the wall, where gmsh's optimiser can move it. \
             What can help: `--set volume.optimize_threshold=0.5` (slower), or `--set volume.netgen=true`",
            q.slivers - q.boundary_slivers,
            q.slivers
        )
    };
    Some(format!(
        "warning: {bad} of {} tetrahedra have radius ratio below the floor {floor} (`volume.min_radius_ratio`; min {:.1e}): \
         mechanics may not converge on them. {cause}",
        q.tets, q.min_radius_ratio
    ))
}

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
    let algorithm = match ctx.params.str("volume.algorithm")? {
        "hxt" => 10,
        "delaunay" => 1,
        "frontal" => 4,
        other => {
            return Err(Error::input(format!(
                "`volume.algorithm` = `{other}`: use hxt, delaunay or frontal"
            )))
        }
    };
    let threads = ctx.params.usize("volume.threads")?.max(1);
    let max_size = ctx.params.f64("volume.max_size")?;
    let threshold = ctx.params.f64("volume.optimize_threshold")?;
    let floor = ctx.params.f64("volume.min_radius_ratio")?;
    let quality = |threshold: f64| -> Result<String> {
        Ok(format!(
        "Mesh.Optimize = 1;\nMesh.OptimizeThreshold = {threshold};\nMesh.OptimizeNetgen = {};\nMesh.MeshSizeFactor = {};\n{}",
        ctx.params.bool("volume.netgen")? as u8,
        ctx.params.f64("volume.size_factor")?,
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
