//! volume: wall solid → tetrahedral mesh by gmsh, with physical groups
//! `wall` (volume), `lumen`, `serosa`, `inlet`, `outlet` and `group_<name>`
//! for painted groups. Keeps the input triangulation as the boundary
//! (discrete surfaces, one per `solid` block). Outputs `wall.msh` (4.1),
//! `wall.geo`, `wall.stl`, `gmsh.log`, `volume_report.json`.

use super::write_json;
use crate::case::Case;
use crate::error::{Error, Result};
use crate::gmsh;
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
        // in a fixed environment
        4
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
        Ok(gmsh::version_input(case))
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let wall_path = ctx.path(&super::artifacts::THICKEN_WALL)?;
        let wall = super::read_surface(&wall_path)?;
        let phys = physical_surfaces(&wall);
        let n_entities: usize = wall.group_face_counts().iter().filter(|&&c| c > 0).count();
        let (exe, mesh, q, gmsh_seconds, used, threshold_used) = super::mesher::mesh_discrete(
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
        if threshold_used != ctx.params.typed.volume.optimize_threshold {
            notes.push(format!(
                "tetrahedra below the floor: meshed again with gmsh's optimiser at {threshold_used}, which mended them (`volume.optimize_threshold`)"
            ));
        }
        notes.push(format!("radius ratio histogram: {}", histogram_text(&q)));
        if let Some(w) = quality_warning(&q, ctx.params.typed.volume.min_radius_ratio) {
            notes.push(w);
        }
        if used != ctx.params.typed.volume.algorithm.as_str() {
            notes.push(format!(
                "warning: gmsh's {} mesher could not recover the wall's boundary; meshed with its {used} mesher instead",
                ctx.params.typed.volume.algorithm.as_str()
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
