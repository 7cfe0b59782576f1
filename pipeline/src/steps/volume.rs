//! volume: wall solid → tetrahedral mesh, with physical groups `wall`
//! (volume), `lumen`, `serosa`, `inlet`, `outlet` and `group_<name>` for
//! painted groups. Keeps the input triangulation as the boundary. An offset
//! wall (every lumen vertex with its serosa partner) is meshed in layers of
//! prisms (`stages::layers`); other walls by gmsh, from their discrete
//! surfaces (one per `solid` block). Outputs `wall.msh` (4.1) and
//! `volume_report.json`, and for gmsh `wall.geo`, `wall.stl`, `gmsh.log`.

use super::write_json;
use crate::case::Case;
use crate::error::{Error, Result};
use crate::gmsh;
use crate::sections::Mesher;
use crate::stage::{Stage, StageCtx, StageOutput};
use gut_mesh::msh;
use serde_json::json;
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
        // 4: the kept run's files always (not a rejected re-mesh's), gmsh
        // in a fixed environment; 5: layered walls; 6: the lumen gives
        // way where the serosa alone does not untangle the layers; 7: a
        // wall gmsh meshes gets nodes inside (stages::interior); 8:
        // columns no wider than `volume.max_aspect` times the wall's
        // thickness (stages::layers::narrow)
        8
    }
    fn describe(&self) -> &'static str {
        "tetrahedralise the wall (layers of prisms, or gmsh) and tag its boundary"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["thicken"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["volume"]
    }
    fn extra_inputs(&self, case: &Case) -> Result<BTreeMap<String, String>> {
        Ok(gmsh::version_input(case))
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let wall_path = ctx.path(&super::artifacts::THICKEN_WALL)?;
        let wall = super::read_surface(&wall_path)?;
        let phys = physical_surfaces(&wall);
        let v = &ctx.params.typed.volume;
        let mut notes = Vec::new();
        let (report, mesh, q) = match layered_wall(&wall, v, &mut notes)? {
            Some((l, narrowed)) => {
                let t0 = std::time::Instant::now();
                let mesh = layered_mesh(&wall, &phys, &l, ctx)?;
                let q = msh::quality(&mesh);
                let seconds = t0.elapsed().as_secs_f64();
                (
                    json!({
                        "mesher": "layers",
                        "layers": l.layers,
                        "narrowed": narrowed,
                        "untangled_nodes": l.moved,
                        "seconds": seconds,
                    }),
                    mesh,
                    q,
                )
            }
            None => gmsh_wall(ctx, &wall, &phys, &mut notes)?,
        };
        let mut group_faces = Vec::new();
        for (i, (name, _)) in phys.iter().enumerate() {
            let tag = (i + 2) as u32;
            let n = mesh.face_tags.iter().filter(|t| t.contains(&tag)).count();
            if n == 0 {
                return Err(Error::internal(format!(
                    "physical surface `{name}` came back empty from the mesher"
                )));
            }
            group_faces.push(json!({"name": name, "tag": tag, "faces": n}));
        }
        let surface_corners = surface_corner_fraction(&mesh);
        let expected = wall.signed_volume();
        let mut report = report;
        let extra = json!({
            "quality": q,
            "wall_volume_cm3": expected,
            "volume_error": (q.volume_cm3 - expected).abs() / expected.abs().max(1e-300),
            "surface_corner_fraction": surface_corners,
            "physical_volumes": [{"name": "wall", "tag": 1, "tets": q.tets}],
            "physical_surfaces": group_faces,
        });
        if let (Some(r), Some(e)) = (report.as_object_mut(), extra.as_object()) {
            r.extend(e.clone());
        }
        write_json(ctx.out, "volume_report.json", &report)?;
        let how = match report["layers"].as_u64() {
            Some(n) => format!(
                "{n} layers of prisms through the wall, 3 tetrahedra each ({} nodes inside the wall moved to untangle twisted prisms)",
                report["untangled_nodes"].as_u64().unwrap_or(0)
            ),
            None => format!(
                "gmsh {:.2} s, with {} nodes given inside the wall (along the surface's inward rays: its layers; `volume.layers`)",
                report["gmsh_seconds"].as_f64().unwrap_or_default(),
                report["interior_nodes"].as_u64().unwrap_or_default()
            ),
        };
        notes.insert(
            0,
            format!(
                "{} tetrahedra, {} nodes, {:.2} cm³; radius ratio min {:.3} mean {:.3}, {} slivers (< 0.1); 0 inverted; {how}",
                q.tets, q.nodes, q.volume_cm3, q.min_radius_ratio, q.mean_radius_ratio, q.slivers
            ),
        );
        notes.push(format!("radius ratio histogram: {}", histogram_text(&q)));
        notes.push(format!(
            "{:.1} % of the cells away from the ends have all four corners on the wall's surface",
            100.0 * surface_corners
        ));
        if let Some(w) = quality_warning(&q, v.min_radius_ratio, report["layers"].is_u64()) {
            notes.push(w);
        }
        Ok(StageOutput { report, notes })
    }
}

/// The most prisms narrowing the columns may make, over the wall's own.
const MAX_GROWTH: usize = 16;

/// What narrowing the columns did, for people: None when nothing was too
/// wide.
fn narrowing_note(n: &stages::layers::Narrowed) -> Option<String> {
    if n.passes == 0 && !n.capped {
        return None;
    }
    let mut s = format!(
        "the columns were {:.1} times as wide as the wall is thick at most: the tube's triangles bisected in {} passes, {} prisms a layer where there were {} (`volume.max_aspect` = {})",
        n.aspect_before, n.passes, n.prisms_after, n.prisms_before, n.max_aspect
    );
    if n.aspect_after > n.max_aspect {
        s = format!(
            "warning: {s}; the widest is still {:.1} times as wide as the wall is thick{}: its cells can hold the volume only on average (a finer surface: `repair.target_edge_length`)",
            n.aspect_after,
            if n.capped {
                format!(", at the limit of {MAX_GROWTH} times the prisms")
            } else {
                String::new()
            }
        );
    }
    Some(s)
}

/// The layers of prisms, where thicken gave every lumen vertex a partner
/// and `volume.mesher` allows them, with what narrowing the columns did;
/// None for gmsh (with a warning in `notes` when `auto` falls back to it).
fn layered_wall(
    wall: &Surface,
    v: &crate::sections::Volume,
    notes: &mut Vec<String>,
) -> Result<Option<(stages::layers::Layered, stages::layers::Narrowed)>> {
    match (v.mesher, stages::layers::prisms(wall)) {
        (Mesher::Gmsh, _) => Ok(None),
        (asked, Ok(prisms)) => {
            let (narrowed, how) = prisms.narrowed(v.max_aspect, MAX_GROWTH * prisms.prisms());
            let narrowed_prisms = narrowed.as_ref().map(stages::layers::prisms);
            let prisms = match narrowed_prisms {
                Some(Ok(p)) => p,
                Some(Err(e)) => {
                    return Err(Error::internal(format!(
                        "the narrowed wall is not a wall of prisms: {e}"
                    )))
                }
                None => prisms,
            };
            if let Some(w) = narrowing_note(&how) {
                notes.push(w);
            }
            let n = if v.layers == 0 {
                prisms.automatic_layers()
            } else {
                v.layers
            };
            match prisms.layered(n) {
                Ok(l) => Ok(Some((l, how))),
                Err(e) if asked == Mesher::Auto => {
                    notes.push(format!(
                        "warning: {e}; the wall is meshed by gmsh instead, with its layers as nodes given inside it (`volume.mesher`)"
                    ));
                    Ok(None)
                }
                Err(e) => Err(Error::input(format!(
                    "`volume.mesher` = layers: {e}. Set `volume.mesher=gmsh`, or `thicken.normal_smoothing` higher so that the offset does not twist"
                ))),
            }
        }
        (Mesher::Layers, Err(e)) => Err(Error::input(format!(
            "`volume.mesher` = layers: {e} (thicken's distance method builds such walls); use `volume.mesher=auto` or `thicken.method=offset`"
        ))),
        (_, Err(_)) => Ok(None),
    }
}

/// The wall meshed by gmsh, with the layers' nodes given inside it: its
/// report's mesher part, the mesh and its quality (what gmsh's fallbacks
/// did goes to `notes`).
fn gmsh_wall(
    ctx: &StageCtx,
    wall: &Surface,
    phys: &[(String, Vec<usize>)],
    notes: &mut Vec<String>,
) -> Result<(serde_json::Value, msh::TetMesh, msh::Quality)> {
    let v = &ctx.params.typed.volume;
    let n_entities: usize = wall.group_face_counts().iter().filter(|&&c| c > 0).count();
    // gmsh adds no node inside a wall about as thick as its triangles are
    // wide: its layers are given as nodes
    let interior = stages::interior::interior_points(wall, &end_vertices(wall), v.layers);
    let m = super::mesher::mesh_discrete(
        ctx,
        "wall",
        wall,
        &[(1..=n_entities).collect()],
        "the wall's discrete surfaces, meshed as one volume",
        phys,
        &interior.points,
    )?;
    if m.threshold != v.optimize_threshold {
        notes.push(format!(
            "tetrahedra below the floor: meshed again with gmsh's optimiser at {}, which mended them (`volume.optimize_threshold`)",
            m.threshold
        ));
    }
    if m.algorithm != v.algorithm.name() {
        notes.push(format!(
            "warning: gmsh's {} mesher could not recover the wall's boundary; meshed with its {} mesher instead",
            v.algorithm.name(),
            m.algorithm
        ));
    }
    let report = json!({
        "mesher": "gmsh",
        "layers": serde_json::Value::Null,
        "gmsh": gmsh::version(&m.exe).unwrap_or_default(),
        "gmsh_seconds": m.seconds,
        "algorithm": m.algorithm,
        "optimize_threshold": m.threshold,
        "interior_nodes": interior.points.len(),
        "interior": interior,
    });
    Ok((report, m.mesh, m.quality))
}

/// The layered wall as a mesh with the physical groups gmsh would give it
/// (volume `wall` tag 1, the surfaces of `phys` tags 2, 3, …), written to
/// `wall.msh` and read back from it.
fn layered_mesh(
    wall: &Surface,
    phys: &[(String, Vec<usize>)],
    l: &stages::layers::Layered,
    ctx: &StageCtx,
) -> Result<msh::TetMesh> {
    // entity of each wall group (1-based among the non-empty groups, as
    // `physical_surfaces` numbers them), and its physical tags
    let counts = wall.group_face_counts();
    let mut entity = vec![0usize; wall.groups.len()];
    let mut e = 0;
    for (g, &c) in counts.iter().enumerate() {
        if c > 0 {
            e += 1;
            entity[g] = e;
        }
    }
    let tags_of = |g: u32| -> Vec<u32> {
        phys.iter()
            .enumerate()
            .filter(|(_, (_, ents))| ents.contains(&entity[g as usize]))
            .map(|(i, _)| (i + 2) as u32)
            .collect()
    };
    let mut physical = vec![(3, 1, "wall".to_string())];
    physical.extend(
        phys.iter()
            .enumerate()
            .map(|(i, (name, _))| (2, (i + 2) as u32, name.clone())),
    );
    let mesh = msh::TetMesh {
        vertices: l.vertices.clone(),
        tets: l.tets.clone(),
        tet_tag: vec![1; l.tets.len()],
        faces: l.faces.clone(),
        face_tags: l.face_group.iter().map(|&g| tags_of(g)).collect(),
        physical,
    };
    let mut text = Vec::new();
    mesh.write_msh(&mut text)
        .map_err(|e| Error::internal(format!("cannot format the layered mesh: {e}")))?;
    let path = ctx.out.join("wall.msh");
    std::fs::write(&path, &text).map_err(|e| Error::io("cannot write", &path, e))?;
    let text = String::from_utf8(text)
        .map_err(|e| Error::internal(format!("the layered mesh is not text: {e}")))?;
    msh::parse(&text)
        .map_err(|e| Error::internal(format!("the layered mesh does not read back: {e}")))
}

/// The fraction of cells whose four corners all lie on the wall's surface,
/// over the cells with no corner on an end (`inlet`, `outlet`).
/// The vertices of the wall's end faces (`inlet`, `outlet`).
fn end_vertices(wall: &Surface) -> Vec<bool> {
    let mut on = vec![false; wall.vertices.len()];
    for (f, t) in wall.triangles.iter().enumerate() {
        let g = wall.groups.get(wall.face_group[f] as usize);
        if g.is_some_and(|g| g == "inlet" || g == "outlet") {
            for &v in t {
                on[v as usize] = true;
            }
        }
    }
    on
}

fn surface_corner_fraction(m: &msh::TetMesh) -> f64 {
    let mut end = vec![false; m.vertices.len()];
    for name in ["inlet", "outlet"] {
        for v in m.group_nodes(name) {
            end[v as usize] = true;
        }
    }
    stages::layers::surface_corner_fraction(m.vertices.len(), &m.tets, &m.faces, &end)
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
pub fn quality_warning(q: &msh::Quality, floor: f64, layered: bool) -> Option<String> {
    let bad = q.below(floor);
    if bad == 0 || q.tets == 0 {
        return None;
    }
    let cause = if layered {
        "In a layered wall every cell is a third of a prism over a lumen triangle: the cause is the \
         surface (needle or flat triangles, or triangles long against a layer's thickness). What can help: \
         a regular surface, `--set repair.target_edge_length=E` with E about the wall thickness, or fewer \
         `volume.layers`"
            .to_string()
    } else if q.boundary_slivers * 2 >= q.slivers.max(1) {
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
