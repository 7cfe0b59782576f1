//! open: repaired surface → open tube `surface.bin` with `ends.json`
//! (inlet = proximal, outlet = distal), `surface.vtp`, `open_report.json`.

use super::{read_surface, write_json, write_surface, write_vtp};
use crate::case::Case;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::stage::{Stage, StageCtx, StageOutput};
use stages::open::{self, OpenError, OpenParams};

pub struct Open;

/// The `[open]` section: the stage's parameters as they are.
pub fn open_params(p: &Params) -> OpenParams {
    p.typed.open.clone()
}

impl Stage for Open {
    fn name(&self) -> &'static str {
        "open"
    }
    fn version(&self) -> u32 {
        // 12: the area kept; an end ring whose vertices a cut removed
        // 13: the cut across a double wall's fold square to the axis
        // 14: pouches cut near their bottom; the length each end removed
        // 15: caps cut past the last ring-shaped section; slits closed first
        // 16: an inner wall that repair set aside makes a double wall
        16
    }
    fn describe(&self) -> &'static str {
        "find the tube's two ends and cut capped ends open, square to the axis"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["repair"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["open"]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let params = open_params(ctx.params);
        let mut s = read_surface(&ctx.path(&super::artifacts::REPAIR_SURFACE)?)?;
        let source = ctx.source();
        let mut rep = open::open(&mut s, &params).map_err(|e| match e {
            OpenError::NoTubeEnds { .. }
            | OpenError::DoubleWalled { .. }
            | OpenError::SeparateWalls { .. }
            | OpenError::Wedge { .. } => Error::input(format!("{source}: {e}")),
            OpenError::CutFailed { .. } => Error::input(format!(
                "{source}: {e}; for a capped end, try `--set open.cut_depth=` with a larger value; \
                 otherwise give that end's cut plane in `open.cut_planes` ([x, y, z, nx, ny, nz], \
                 the normal pointing at the part to remove) or check the surface near that end"
            )),
        })?;
        // An inner wall that repair set aside makes the kept surface the
        // outer wall of a double-walled segmentation.
        if let Some(other) = ctx.other_wall()? {
            open::take_separate_wall(&mut rep, &other, params.double_wall)
                .map_err(|e| Error::input(format!("{source}: {e}")))?;
        }
        // A case built from a small part of the input looks right and is
        // wrong: ends that removed most of the surface stop it.
        let min_kept = ctx.params.typed.open.min_kept_area;
        if rep.kept_area_fraction < min_kept {
            let end = |name: &str, e: &open::TubeEnd| {
                format!(
                    "the {name} ({}) at ({:.2}, {:.2}, {:.2}) cm",
                    kind_words(&e.kind),
                    e.centre[0],
                    e.centre[1],
                    e.centre[2]
                )
            };
            return Err(Error::input(format!(
                "{source}: the ends found remove {:.0} % of the surface's area (the tube keeps {:.1} of {:.1} cm²{}): {} and {}; a case built from the rest would model a small part of the segment. Where the ends belong elsewhere, give their planes with `--set 'open.cut_planes=[[x, y, z, nx, ny, nz], …]'` (a point and the normal towards the part to remove); where the segment is mostly cap, `--set open.min_kept_area={:.2}` accepts it",
                100.0 * (1.0 - rep.kept_area_fraction),
                rep.kept_area_fraction * rep.input_area_cm2,
                rep.input_area_cm2,
                if rep.double_wall.is_some() { ", its kept wall's side" } else { "" },
                end("inlet", &rep.inlet),
                end("outlet", &rep.outlet),
                (rep.kept_area_fraction - 0.005).max(0.0)
            )));
        }
        write_surface(ctx.out, &s)?;
        write_vtp(ctx.out, "surface.vtp", &s)?;
        let report = serde_json::to_value(&rep).map_err(|e| Error::internal(e.to_string()))?;
        write_json(ctx.out, "ends.json", &report)?;
        let describe = |name: &str, e: &open::TubeEnd| {
            format!(
                "{name} ({}) at ({:.2}, {:.2}, {:.2}) cm, radius {:.2} cm, normal ({:.2}, {:.2}, {:.2})",
                kind_words(&e.kind),
                e.centre[0], e.centre[1], e.centre[2], e.radius, e.normal[0], e.normal[1], e.normal[2]
            )
        };
        let mut notes = Vec::new();
        if let Some(dw) = rep.double_wall.as_ref().filter(|d| d.separate) {
            notes.push(format!(
                "warning: the surface is double-walled, its inner wall a separate surface ({} faces, {:.2} cm inside the outer one at the median) that repair set aside; the kept surface is the outer wall, and thicken builds the wall inwards from it at that thickness (`open.double_wall`, `thicken.from_segmentation`)",
                dw.faces_dropped, dw.wall_gap_cm
            ));
        } else if let Some(dw) = &rep.double_wall {
            notes.push(format!(
                "warning: the surface is double-walled (two rims {:.2} cm apart, walls {:.2} cm apart, joined at the far end); kept the {} wall and dropped {} faces of the other (`open.double_wall`); thicken rebuilds the wall from it",
                dw.rim_gap_cm, dw.wall_gap_cm, dw.kept, dw.faces_dropped
            ));
        }
        if !rep.capped.is_empty() {
            let list: Vec<String> = rep
                .capped
                .iter()
                .map(|e| {
                    format!(
                        "({:.2}, {:.2}, {:.2}) cm radius {:.2} cm",
                        e.centre[0], e.centre[1], e.centre[2], e.radius
                    )
                })
                .collect();
            notes.push(format!(
                "warning: {} openings besides the tube's two ends (the pair farthest apart along the surface) were capped: {}; to keep another pair, cut the surface with `open.cut_planes`",
                rep.capped.len(),
                list.join(", ")
            ));
        }
        if rep.defects_closed > 0 {
            notes.push(format!(
                "{} slit{} or pinhole{} (boundary loops under a tenth of the tube's circumference, a segmentation's defects) closed before the ends were found",
                rep.defects_closed,
                if rep.defects_closed == 1 { "" } else { "s" },
                if rep.defects_closed == 1 { "" } else { "s" }
            ));
        }
        if rep.holes_closed > 0 {
            notes.push(format!(
                "{} small boundary loop{} besides the end rings (left where a cut met a ragged rim) closed",
                rep.holes_closed,
                if rep.holes_closed == 1 { "" } else { "s" }
            ));
        }
        notes.push(describe("inlet", &rep.inlet));
        notes.push(describe("outlet", &rep.outlet));
        notes.push(format!(
            "kept {:.0} % of the surface's area ({:.1} of {:.1} cm²{})",
            100.0 * rep.kept_area_fraction,
            rep.kept_area_fraction * rep.input_area_cm2,
            rep.input_area_cm2,
            if rep.double_wall.is_some() {
                ", the kept wall's side"
            } else {
                ""
            }
        ));
        for (name, e) in [("inlet", &rep.inlet), ("outlet", &rep.outlet)] {
            if e.kind == "pouch" {
                notes.push(format!(
                    "warning: the {name} is a blind pouch (the surface widens from its tip like a bowl, a caecum's shape, with no stretch of tube to cut across); it is cut open where its section is half as wide as farther up, and the {:.2} cm of its bottom beyond that ring are left out; the tube's {name} is that ring (radius {:.2} cm); to choose the end yourself, give its plane in `open.cut_planes`",
                    rep.removed_length_cm[usize::from(name == "outlet")], e.radius
                ));
            }
            if e.kind == "ragged" {
                notes.push(format!(
                    "warning: the {name} ring strays {:.2} cm from a plane (radius {:.2} cm), and every cut that would square it off crossed the tube's other end or closed no ring; the {name} face is left that shape (sliding end conditions assume a flat end); to choose the end yourself, give its plane in `open.cut_planes`",
                    e.planarity, e.radius
                ));
            }
        }
        Ok(StageOutput { report, notes })
    }
}

/// How an end of each kind came to be, in the stage's words.
fn kind_words(kind: &str) -> &'static str {
    match kind {
        "cap" => "cut open",
        "pouch" => "a blind pouch, cut open near its bottom",
        "squared" => "ragged, squared off",
        "ragged" => "ragged, kept as it is: no plane across the tube squares it off",
        "fold" => "cut across the fold of the double wall",
        _ => "open",
    }
}
