//! Meshing with gmsh, shared by the stages that make tetrahedra (the
//! wall's volume and the balloon): not a stage of its own.

use crate::error::{Error, Result};
use crate::gmsh;
use crate::stage::StageCtx;
use gut_mesh::msh;
use gut_mesh::surface::Point3;
use stages::Surface;

/// What [`mesh_discrete`] made.
pub struct Meshed {
    /// The gmsh that ran.
    pub exe: std::path::PathBuf,
    pub mesh: msh::TetMesh,
    pub quality: msh::Quality,
    /// gmsh's seconds, every run included.
    pub seconds: f64,
    /// The 3-D algorithm of the kept mesh: `hxt`, `delaunay` or `frontal`.
    pub algorithm: &'static str,
    /// The optimisation threshold of the kept mesh.
    pub threshold: f64,
}

/// The first tag of the points embedded in the volume (above any the
/// merged surface's entities take).
const EMBEDDED_TAG: usize = 1_000_001;

/// The `.geo` that merges `<stem>.stl` and makes the volume of its surface
/// loops `loops` with its physical groups, and the points `embedded` in it
/// as nodes (see [`mesh_discrete`]).
fn geo_text(
    stem: &str,
    loops: &[Vec<usize>],
    what: &str,
    phys: &[(String, Vec<usize>)],
    embedded: &[Point3<f64>],
) -> String {
    let stl = format!("{stem}.stl");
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
    if !embedded.is_empty() {
        for (i, p) in embedded.iter().enumerate() {
            geo.push_str(&format!(
                "Point({}) = {{{}, {}, {}}};\n",
                EMBEDDED_TAG + i,
                p.x,
                p.y,
                p.z
            ));
        }
        geo.push_str(&format!(
            "Point{{{}:{}}} In Volume{{1}};\n",
            EMBEDDED_TAG,
            EMBEDDED_TAG + embedded.len() - 1
        ));
    }
    geo
}

/// One run of gmsh with 3-D algorithm `alg` and optimisation threshold
/// `threshold`, in files of its own (`<stem>.<label>.geo`, `.msh` and
/// `gmsh.<label>.log`): no run overwrites or moves another's, and the
/// files that are kept are the chosen run's (see [`RunFiles::keep`]).
fn attempt(
    ctx: &StageCtx,
    exe: &std::path::Path,
    stem: &str,
    geo: &str,
    alg: i32,
    threshold: f64,
) -> std::result::Result<Run, Failed> {
    let v = &ctx.params.typed.volume;
    let label = run_label(alg, threshold, v.optimize_threshold);
    let files = RunFiles::new(stem, &label);
    let threads = v.threads.max(1);
    let text = format!(
        "{geo}Mesh.Algorithm3D = {alg};\nGeneral.NumThreads = {threads};\nMesh.Optimize = 1;\nMesh.OptimizeThreshold = {threshold};\nMesh.OptimizeNetgen = {};\nMesh.MeshSizeFactor = {};\n{}",
        v.netgen as u8,
        v.size_factor,
        if v.max_size > 0.0 {
            format!("Mesh.MeshSizeMax = {};\n", v.max_size)
        } else {
            String::new()
        }
    );
    let geo_path = ctx.out.join(&files.geo);
    let msh_path = ctx.out.join(&files.msh);
    std::fs::write(&geo_path, &text)
        .map_err(|e| Failed::Error(Error::io("cannot write", &geo_path, e)))?;
    let nt = threads.to_string();
    gmsh::run(
        exe,
        ctx.out,
        &[
            "-3", &files.geo, "-o", &files.msh, "-format", "msh41", "-nt", &nt,
        ],
        &msh_path,
        &files.log,
    )
    .map_err(Failed::Gmsh)?;
    let text = std::fs::read_to_string(&msh_path)
        .map_err(|e| Failed::Error(Error::io("cannot read", &msh_path, e)))?;
    let mesh = msh::parse(&text).map_err(|e| {
        Failed::Error(Error::internal(format!(
            "gmsh wrote an unreadable `{}`: {e}",
            msh_path.display()
        )))
    })?;
    let q = msh::quality(&mesh);
    if q.tets == 0 {
        return Err(Failed::Unusable(format!(
            "gmsh produced no tetrahedra (see {})",
            files.log
        )));
    }
    if q.inverted > 0 {
        return Err(Failed::Unusable(format!(
            "gmsh produced {} inverted tetrahedra (see {})",
            q.inverted, files.log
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
        return Err(Failed::Unusable(format!(
            "gmsh's volume mesh does not fill the wall's boundary: {loose} boundary faces are no tetrahedron's face and {orphans} nodes belong to no tetrahedron"
        )));
    }
    Ok(Run {
        alg,
        threshold,
        files,
        mesh,
        q,
    })
}

/// Mesh the volume bounded by a surface's discrete `solid` blocks with gmsh:
/// writes `<stem>.stl`, `<stem>.geo`, runs gmsh into `<stem>.msh`, reads it
/// back and checks it. `loops` are the surface loops (entity ids, 1-based,
/// in `solid` order; the first is the outer boundary, the others holes);
/// the physical volume is `<stem>` with tag 1 and the physical surfaces
/// take tags 2, 3, … in `phys` order. The points `embedded` become nodes
/// of the mesh (inside the volume; `stages::interior`).
pub fn mesh_discrete(
    ctx: &StageCtx,
    stem: &str,
    surface: &Surface,
    loops: &[Vec<usize>],
    what: &str,
    phys: &[(String, Vec<usize>)],
    embedded: &[Point3<f64>],
) -> Result<Meshed> {
    let v = &ctx.params.typed.volume;
    let algorithm = v.algorithm.gmsh_number();
    let threshold = v.optimize_threshold;
    let floor = v.min_radius_ratio;
    let exe = gmsh::locate()?;
    super::write_stl(ctx.out, &format!("{stem}.stl"), surface, true)?;
    let geo = geo_text(stem, loops, what, phys, embedded);
    let t0 = std::time::Instant::now();
    let attempt = |alg: i32, threshold: f64| attempt(ctx, &exe, stem, &geo, alg, threshold);
    // HXT cannot always recover a boundary with near-contacts that the
    // Delaunay mesher (TetGen's recovery) still takes: when HXT's 3-D
    // meshing fails on this input, and only then, try Delaunay. A gmsh
    // that was killed, crashed or could not run is a failure of the run:
    // it is reported, and nothing is kept.
    let mut first = match attempt(algorithm, threshold) {
        Ok(r) => r,
        Err(f) if algorithm == 10 && f.is_mesher_failure() => {
            // HXT's log stays beside the mesh, for the warning's reader
            let hxt = RunFiles::new(stem, &run_label(10, threshold, threshold));
            for f in [&hxt.geo, &hxt.msh] {
                let _ = std::fs::remove_file(ctx.out.join(f));
            }
            attempt(1, threshold).map_err(|second| {
                let why = match f {
                    Failed::Unusable(m) => m,
                    _ => format!("see {}", hxt.log),
                };
                match second.into_error() {
                    Error::Internal(m) => Error::internal(format!(
                        "gmsh's hxt mesher could not mesh the wall ({why}), and its delaunay mesher failed too: {m}"
                    )),
                    other => other,
                }
            })?
        }
        Err(f) => return Err(f.into_error()),
    };
    // tets below the floor, and few tets for a stronger optimisation to
    // work on (at most 5 % below 0.5, where its cost goes): mesh once more
    // with it and keep the better mesh. Where many tets are poor (a wall
    // one tet thick on long triangles) it costs several times the meshing
    // and rarely helps; the warning then gives the fix.
    const STRONG: f64 = 0.5;
    let q = &first.q;
    if q.below(floor) > 0 && threshold < STRONG && q.below(STRONG) * 20 <= q.tets {
        match attempt(first.alg, STRONG) {
            Ok(second) if second.q.min_radius_ratio > first.q.min_radius_ratio => {
                first.files.remove(ctx.out);
                first = second;
            }
            Ok(second) => second.files.remove(ctx.out),
            // a stronger optimisation that gmsh cannot finish leaves the
            // first mesh standing; a gmsh that dies is a failure
            Err(f) if f.is_run_failure() => return Err(f.into_error()),
            Err(_) => RunFiles::new(stem, &run_label(first.alg, STRONG, threshold)).remove(ctx.out),
        }
    }
    first.files.keep(ctx.out, stem)?;
    let Run {
        alg: used,
        threshold: threshold_used,
        mesh,
        q,
        ..
    } = first;
    let gmsh_seconds = t0.elapsed().as_secs_f64();
    let used = match used {
        10 => "hxt",
        1 => "delaunay",
        _ => "frontal",
    };
    Ok(Meshed {
        exe,
        mesh,
        quality: q,
        seconds: gmsh_seconds,
        algorithm: used,
        threshold: threshold_used,
    })
}

/// One successful run of gmsh.
struct Run {
    alg: i32,
    threshold: f64,
    files: RunFiles,
    mesh: msh::TetMesh,
    q: msh::Quality,
}

/// Why a run of gmsh gave no usable mesh.
enum Failed {
    /// gmsh itself failed.
    Gmsh(gmsh::Failure),
    /// gmsh finished, but its mesh cannot be used (no tetrahedra, inverted
    /// ones, a boundary it did not recover).
    Unusable(String),
    /// Writing or reading its files failed.
    Error(Error),
}

impl Failed {
    /// A failure of the 3-D mesher on this input, which another mesher
    /// may not have.
    fn is_mesher_failure(&self) -> bool {
        matches!(
            self,
            Failed::Unusable(_)
                | Failed::Gmsh(gmsh::Failure {
                    kind: gmsh::FailureKind::Mesher,
                    ..
                })
        )
    }
    /// A failure of the run itself (gmsh killed or not started, a file
    /// that cannot be written): never read as the mesher's.
    fn is_run_failure(&self) -> bool {
        matches!(
            self,
            Failed::Error(_)
                | Failed::Gmsh(gmsh::Failure {
                    kind: gmsh::FailureKind::Signal(_) | gmsh::FailureKind::Spawn(_),
                    ..
                })
        )
    }
    fn into_error(self) -> Error {
        match self {
            Failed::Gmsh(f) => f.into(),
            Failed::Unusable(m) => Error::internal(m),
            Failed::Error(e) => e,
        }
    }
}

/// `hxt`, `delaunay` or `frontal`, with `-strong` for the stronger
/// optimisation than the one asked for.
fn run_label(alg: i32, threshold: f64, asked: f64) -> String {
    let name = match alg {
        10 => "hxt",
        1 => "delaunay",
        _ => "frontal",
    };
    if threshold != asked {
        format!("{name}-strong")
    } else {
        name.to_string()
    }
}

/// The files of one run of gmsh, by name in the stage's directory.
struct RunFiles {
    geo: String,
    msh: String,
    log: String,
}

impl RunFiles {
    fn new(stem: &str, label: &str) -> RunFiles {
        RunFiles {
            geo: format!("{stem}.{label}.geo"),
            msh: format!("{stem}.{label}.msh"),
            log: format!("gmsh.{label}.log"),
        }
    }

    /// Remove a rejected run's files.
    fn remove(&self, dir: &std::path::Path) {
        for f in [&self.geo, &self.msh, &self.log] {
            let _ = std::fs::remove_file(dir.join(f));
        }
    }

    /// The chosen run's files under the stage's names, `<stem>.geo`,
    /// `<stem>.msh` and `gmsh.log` (the `.geo` reads the same `.stl`, so
    /// `gmsh -3 <stem>.geo` there makes the same mesh again); every other
    /// run's files are gone by then.
    fn keep(&self, dir: &std::path::Path, stem: &str) -> Result<()> {
        for (from, to) in [
            (&self.geo, format!("{stem}.geo")),
            (&self.msh, format!("{stem}.msh")),
            (&self.log, "gmsh.log".to_string()),
        ] {
            let (a, b) = (dir.join(from), dir.join(&to));
            std::fs::rename(&a, &b).map_err(|e| Error::io("cannot move", &a, e))?;
        }
        Ok(())
    }
}
