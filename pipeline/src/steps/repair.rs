//! repair: `surface.bin` → cleaned `surface.bin`, `surface.stl`,
//! `surface.vtp` and `repair_report.json`.

use super::{read_surface, write_json, write_stl, write_surface, write_vtp};
use crate::case::Case;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::stage::{Stage, StageCtx, StageOutput};
use stages::repair::{self, RepairError, RepairParams};

pub struct Repair;

/// The stage's parameters: the `[repair]` section as it was read.
pub fn repair_params(p: &Params) -> Result<RepairParams> {
    Ok(p.typed.repair.clone())
}

impl Stage for Repair {
    fn name(&self) -> &'static str {
        "repair"
    }
    fn version(&self) -> u32 {
        // 11: a dropped component nested in the kept one is its other
        // wall; a kept piece under `min_kept_area` of the whole stops;
        // fused loops pulled apart; edges with more than two faces mended
        11
    }
    fn describe(&self) -> &'static str {
        "weld, drop degenerate faces, keep the main component, orient outward, fill small holes, smooth"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["ingest"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["repair"]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let params = repair_params(ctx.params)?;
        let mut s = read_surface(&ctx.path(&super::artifacts::INGEST_SURFACE)?)?;
        let rep =
            repair::repair_with_progress(&mut s, &params, ctx.progress).map_err(|e| match e {
                RepairError::BadParameter { .. } | RepairError::RemeshTooFine { .. } => {
                    Error::input(e.to_string())
                }
                RepairError::NothingLeft { .. } | RepairError::MostDropped { .. } => {
                    Error::input(format!("{}: {e}", ctx.source()))
                }
            })?;
        write_surface(ctx.out, &s)?;
        write_stl(ctx.out, "surface.stl", &s, false)?;
        write_vtp(ctx.out, "surface.vtp", &s)?;
        let report = serde_json::to_value(&rep).map_err(|e| Error::internal(e.to_string()))?;
        write_json(ctx.out, "repair_report.json", &report)?;
        let mut notes = vec![summary(&rep)];
        if rep.non_manifold_edges > 0 {
            notes.push(format!(
                "warning: {} non-manifold edges (more than two faces on one edge) remain; \
                 orientation was propagated around them",
                rep.non_manifold_edges
            ));
        }
        if rep.orientation_conflicts > 0 {
            notes.push(format!(
                "warning: the surface is not orientable ({} edges disagree whichever way faces point)",
                rep.orientation_conflicts
            ));
        }
        if let Some(at) = rep.self_intersection_at {
            notes.push(format!(
                "warning: the surface passes through itself: {}{} pairs of crossing triangles, the first near ({:.2}, {:.2}, {:.2}) cm; a wall cannot be built there",
                rep.self_intersections,
                if rep.self_intersections >= 1000 { "+" } else { "" },
                at[0], at[1], at[2]
            ));
        }
        if let Some(f) = &rep.fused_separated {
            notes.push(format!(
                "warning: two parts of the tube passed through each other ({} pairs of crossing triangles, the first near ({:.2}, {:.2}, {:.2}) cm), as where a segmentation fuses loops that touch; each side was pulled back into its own lumen there ({} vertices, by at most {:.3} cm) so that they touch instead of crossing, and the wall will be thin where they meet",
                f.crossings, f.at[0], f.at[1], f.at[2], f.moved_vertices, f.max_moved_cm
            ));
        }
        if rep.local_folds_untangled > 0 {
            notes.push(format!(
                "smoothed out {} crossings of the surface with itself that were local folds",
                rep.local_folds_untangled
            ));
        }
        if let Some(at) = rep.fin_at {
            notes.push(format!(
                "warning: at {} edges the surface turns back on itself by more than 125° (fins or crumples), the first near ({:.2}, {:.2}, {:.2}) cm; a wall offset from there may fold",
                rep.fin_edges, at[0], at[1], at[2]
            ));
        }
        for l in rep.loops.iter().filter(|l| l.kind == "left-open") {
            notes.push(format!(
                "warning: a hole of {} edges ({:.2} cm around) is larger than repair.max_hole_edges and was left open",
                l.edges, l.perimeter_cm
            ));
        }
        Ok(StageOutput { report, notes })
    }
}

fn summary(r: &repair::RepairReport) -> String {
    let mut parts = Vec::new();
    if r.welded_vertices > 0 {
        parts.push(format!("welded {} vertices", r.welded_vertices));
    }
    let dropped = r.degenerate_faces_removed + r.duplicate_faces_removed;
    if dropped > 0 {
        parts.push(format!("dropped {dropped} degenerate/duplicate faces"));
    }
    if r.non_manifold_faces_removed > 0 {
        parts.push(format!(
            "dropped {} faces at edges with more than two (flaps or fins; the pair that continues the surface kept)",
            r.non_manifold_faces_removed
        ));
    }
    if !r.dropped_components.is_empty() {
        let faces: usize = r.dropped_components.iter().map(|c| c.faces).sum();
        let area: f64 = r.dropped_components.iter().map(|c| c.area_cm2).sum();
        parts.push(format!(
            "kept the main component, dropped {} others ({faces} faces, {area:.1} cm²{})",
            r.dropped_components.len(),
            match &r.other_wall {
                Some(w) => format!(
                    ", of them the inner wall: {:.1} cm², {:.2} cm inside the kept outer wall",
                    w.area_cm2, w.wall_gap_cm
                ),
                None => String::new(),
            }
        ));
    }
    if r.faces_flipped > 0 || r.flipped_to_outward {
        parts.push(format!(
            "re-oriented {} faces{}",
            if r.flipped_to_outward {
                r.output_triangles
            } else {
                r.faces_flipped
            },
            if r.flipped_to_outward {
                " (turned outward)"
            } else {
                ""
            }
        ));
    }
    if r.holes_filled > 0 {
        parts.push(format!("filled {} holes", r.holes_filled));
    }
    if let Some(m) = &r.remesh {
        parts.push(format!(
            "remeshed to {:.3} cm edges (mean {:.3} → {:.3} cm, {} splits, {} collapses, {} flips)",
            m.target_edge_cm,
            m.mean_edge_before_cm,
            m.mean_edge_after_cm,
            m.splits,
            m.collapses,
            m.flips
        ));
    }
    let openings = r.loops.iter().filter(|l| l.kind == "opening").count();
    parts.push(if openings > 0 {
        format!("{openings} tube openings left for the open stage")
    } else {
        "closed surface".to_string()
    });
    format!("{}; {} triangles", parts.join(", "), r.output_triangles)
}
