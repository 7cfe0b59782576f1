//! thicken: open tube + ends → closed wall solid `wall.bin` (groups lumen,
//! serosa, inlet, outlet, and `lumen/<g>`, `serosa/<g>` for painted
//! groups), `wall.stl` (one `solid` per group, the form gmsh reads),
//! `wall.vtp`, `thicken_report.json`.

use super::{read_surface, write_json, write_stl, write_vtp};
use crate::case::Case;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::stage::{Stage, StageCtx, StageOutput};
use stages::open::OpenReport;
use stages::thicken::{self, Direction, ThickenError, ThickenParams};

pub struct Thicken;

/// Where the wall thickness came from.
pub struct Resolved {
    pub params: ThickenParams,
    /// "auto", "offset" or "distance"
    pub method: &'static str,
    /// Grid step of the distance method, cm (0: a third of the thickness).
    pub grid: f64,
    /// "parameter" or "segmentation"
    pub thickness_source: &'static str,
}

/// The thicken parameters, with `direction = "auto"` and
/// `from_segmentation` resolved against what open found: a kept outer wall
/// of a double-walled segmentation is the serosa, and the gap between its
/// two walls is the wall thickness it was segmented with.
pub fn thicken_params(p: &Params, ends: &OpenReport) -> Result<Resolved> {
    let kept_outer = ends.double_wall.as_ref().map(|d| d.kept == "outer");
    let d = p.typed.thicken.direction.as_str();
    let direction = match d {
        "auto" if kept_outer == Some(true) => Direction::Inward,
        "auto" => Direction::Outward,
        _ => Direction::parse(d).ok_or_else(|| {
            Error::input(format!(
                "`thicken.direction` = `{d}`: use auto, outward (the input is the lumen), inward (the input is the serosa) or centred"
            ))
        })?,
    };
    let measured = ends
        .double_wall
        .as_ref()
        .map(|d| d.wall_gap_cm)
        .filter(|g| *g > 0.0 && g.is_finite());
    let (thickness, thickness_source) = match measured {
        Some(g) if p.typed.thicken.from_segmentation => (g, "segmentation"),
        _ => match p.typed.thicken.thickness {
            // automatic: a colon's wall, or a third of a narrower tube's radius
            t if t == 0.0 => (auto_thickness(ends.tube_radius_cm), "automatic"),
            t => (t, "parameter"),
        },
    };
    // SPEC §6: a wall thicker than the tube's radius is bad input (inward it
    // would close the lumen; outward no gut segment is built that way)
    let r = ends.tube_radius_cm;
    if thickness_source == "parameter" && r > 0.0 && thickness > r {
        let suggest = ((r / 3.0) * 100.0).round().max(1.0) / 100.0;
        return Err(Error::input(format!(
            "the wall thickness {thickness} cm (`thicken.thickness`) is larger than the tube's radius, {r:.3} cm; \
             gut walls are a fraction of the lumen's radius (if the radius looks wrong, check the units with `--units`); \
             for a wall a third of the radius: `--set thicken.thickness={suggest}`"
        )));
    }
    let m = p.typed.thicken.method.as_str();
    let method = match m {
        "auto" => "auto",
        "offset" => "offset",
        "distance" => "distance",
        _ => {
            return Err(Error::input(format!(
                "`thicken.method` = `{m}`: use auto (offset, and distance where the offset fails), offset or distance"
            )))
        }
    };
    if method == "distance" && direction != Direction::Outward {
        return Err(Error::input(format!(
            "`thicken.method` = distance builds the wall outwards from the lumen only; `thicken.direction` is {}",
            direction.name()
        )));
    }
    let grid = p.typed.thicken.grid;
    if !(grid >= 0.0 && grid.is_finite()) {
        return Err(Error::input(format!(
            "`thicken.grid` = {grid}: the grid step in cm must be ≥ 0 (0: a third of the thickness)"
        )));
    }
    Ok(Resolved {
        method,
        grid,
        thickness_source,
        params: ThickenParams {
            thickness,
            direction,
            normal_smoothing: p.typed.thicken.normal_smoothing,
            gap_fraction: p.typed.thicken.gap_fraction,
            min_fraction: p.typed.thicken.min_fraction,
        },
    })
}

/// A wall that fails its own verification is our fault (exit 1); anything
/// else is about the input or the parameters (exit 2).
/// The automatic wall thickness (`thicken.thickness = 0`): a colon's 0.5 cm,
/// or a third of the tube's radius (to 0.01 cm, at least 0.05 cm) where that
/// is less.
pub fn auto_thickness(radius_cm: f64) -> f64 {
    let third = ((radius_cm / 3.0) * 100.0).round() / 100.0;
    if third.is_finite() && third > 0.0 {
        third.clamp(0.05, 0.5)
    } else {
        0.5
    }
}

fn thicken_error(e: ThickenError) -> Error {
    match e {
        ThickenError::Invalid(_) => Error::internal(format!(
            "thicken: {e} (please report this with the input surface)"
        )),
        _ => Error::input(e.to_string()),
    }
}

/// What one wall build gave: the wall, its report, the method used, the
/// distance method's grid statistics, and the thickness built.
type Built = (
    gut_mesh::surface::Surface,
    stages::thicken::ThickenReport,
    &'static str,
    Option<stages::envelope::EnvelopeStats>,
    f64,
);

/// The wall on tube `s` with ends `ends`: the offset, the distance method
/// where the offset cannot make it (`auto`), thinner walls where neither
/// fits (`thicken.thinner`).
fn build_wall(
    ctx: &StageCtx,
    s: &gut_mesh::surface::Surface,
    ends: &OpenReport,
    params: &ThickenParams,
    method: &'static str,
    grid: f64,
    notes: &mut Vec<String>,
) -> Result<Built> {
    // The distance method's verdict on this surface, once it built an
    // invalid solid (not a wall that does not fit): a thinner wall is a
    // finer grid round the same geometry, slower and no more valid, so
    // the thinner attempts use the offset alone.
    let distance_broken: std::cell::RefCell<Option<String>> = std::cell::RefCell::new(None);
    // the grid nodes all the distance attempts below may visit together
    let budget = std::cell::RefCell::new(stages::envelope::NodeBudget::default());
    // one attempt at a given thickness: the offset, and the distance
    // method where the offset cannot make the wall (`auto`)
    let attempt = |t: f64,
                   notes: &mut Vec<String>|
     -> std::result::Result<
        (
            gut_mesh::surface::Surface,
            stages::thicken::ThickenReport,
            &'static str,
            Option<stages::envelope::EnvelopeStats>,
        ),
        // the error, and whether a thinner wall may fit
        (Error, bool),
    > {
        let params = ThickenParams {
            thickness: t,
            ..params.clone()
        };
        let by_distance = || {
            stages::envelope::thicken_by_distance_within(
                &s,
                &ends.inlet,
                &ends.outlet,
                t,
                grid,
                &mut budget.borrow_mut(),
            )
        };
        let offset = if method == "distance" {
            None
        } else {
            Some(thicken::thicken(&s, &ends.inlet, &ends.outlet, &params))
        };
        Ok(match offset {
            Some(Ok((w, r))) => (w, r, "offset", None),
            Some(Err(e @ (ThickenError::TooThin { .. } | ThickenError::Invalid(_))))
                if method == "auto"
                    && params.direction == Direction::Outward
                    && distance_broken.borrow().is_none() =>
            {
                let (w, r, st) = by_distance().map_err(|e2| {
                    let fits = matches!(e2, ThickenError::TooThin { .. } | ThickenError::NoFit(_));
                    if matches!(e2, ThickenError::Invalid(_)) {
                        *distance_broken.borrow_mut() = Some(format!("{t:.3} cm: {e2}"));
                    }
                    (
                        Error::input(format!("{e}; and the distance method failed too: {e2}")),
                        fits || matches!(e, ThickenError::TooThin { .. }),
                    )
                })?;
                notes.push(format!(
                    "the normal offset cannot make this wall ({e}); built the serosa as the surface at {t:.3} cm from the lumen instead (`thicken.method = \"distance\"`)"
                ));
                (w, r, "distance", Some(st))
            }
            Some(Err(e)) => {
                let fits = matches!(e, ThickenError::TooThin { .. } | ThickenError::NoFit(_));
                let e = match (thicken_error(e), distance_broken.borrow().as_ref()) {
                    (Error::Input(m), Some(d)) => Error::Input(format!(
                        "{m}; the distance method, which built no valid wall at {d}, was not tried again"
                    )),
                    (e, _) => e,
                };
                return Err((e, fits));
            }
            None => {
                let (w, r, st) = by_distance().map_err(|e| {
                    let fits = matches!(e, ThickenError::TooThin { .. } | ThickenError::NoFit(_));
                    (thicken_error(e), fits)
                })?;
                (w, r, "distance", Some(st))
            }
        })
    };
    // A wall that does not fit the tube (it comes closer to itself than
    // the wall allows, or folds) is built thinner, in steps of 0.6×, down
    // to a third of the asked thickness and not below 0.1 cm, with a
    // warning; `thicken.thinner = false` stops instead.
    let asked = params.thickness;
    let thinner = ctx.params.typed.thicken.thinner;
    let mut t = asked;
    let built = loop {
        match attempt(t, notes) {
            Ok(b) => break b,
            Err((Error::Input(why), true)) => {
                let next = t * 0.6;
                if !thinner || next < asked / 3.0 - 1e-12 || next < 0.1 {
                    let why = if t < asked {
                        format!(
                            "{why} (tried walls from {asked:.3} cm down to {t:.3} cm); the tube comes too close to itself for a wall: cut that part away with `open.cut_planes`, or smooth the surface (`--set repair.smooth_iterations=30`)"
                        )
                    } else {
                        why
                    };
                    return Err(Error::Input(format!("{}: {why}", ctx.source())));
                }
                notes.retain(|n| !n.starts_with("the normal offset cannot make this wall"));
                notes.push(format!(
                    "warning: a {t:.3} cm wall does not fit this tube ({}); trying {next:.3} cm",
                    why.split(';').next().unwrap_or(&why)
                ));
                t = next;
            }
            Err((Error::Input(why), _)) => {
                return Err(Error::Input(format!("{}: {why}", ctx.source())))
            }
            Err((e, _)) => return Err(e),
        }
    };
    let (wall, rep, used, grid_stats) = built;
    Ok((wall, rep, used, grid_stats, t))
}

impl Stage for Thicken {
    fn name(&self) -> &'static str {
        "thicken"
    }
    fn version(&self) -> u32 {
        // 11: one grid budget for all the distance method's attempts; 12:
        // a tube with needles or caps remeshed first; 13: thinned places
        // graded into the wall (stages::thicken::MAX_SLOPE)
        13
    }
    fn describe(&self) -> &'static str {
        "thicken the tube into a closed wall solid: normal offset, or the level set at the wall thickness where the offset fails"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["open"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["thicken"]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let mut s = read_surface(&ctx.path(&super::artifacts::OPEN_SURFACE)?)?;
        let mut ends: OpenReport = ctx.ends()?;
        // needles and caps of triangles become cells with no volume
        let before = (s.clone(), ends.clone());
        let mut regular = if ctx.params.typed.thicken.regularise {
            stages::thicken::regular::regularise(&mut s, &mut ends.inlet, &mut ends.outlet)
        } else {
            None
        };
        let original = regular.as_ref().map(|_| before);
        let Resolved {
            params,
            method,
            grid,
            thickness_source,
        } = thicken_params(ctx.params, &ends)?;
        let mut notes = Vec::new();
        if let Some(r) = &regular {
            notes.push(format!(
                "{} of the tube's {} triangles were needles or caps (quality below {}, or an edge under {} of the median): remeshed it at its median edge, {:.3} cm ({} triangles, {} such left, within {:.3} cm of the tube as it was; `--set thicken.regularise=false` keeps it as it is)",
                r.bad_before,
                r.triangles_before,
                stages::thicken::regular::BAD_QUALITY,
                stages::thicken::regular::SHORT_EDGE,
                r.target_edge_cm,
                r.triangles_after,
                r.bad_after,
                r.max_deviation_cm
            ));
        }
        // said first: the attempts below may build it thinner
        if thickness_source == "automatic" {
            notes.push(format!(
                "wall thickness {} cm, automatic (`thicken.thickness = 0`): {}; `--set thicken.thickness=` chooses it",
                params.thickness,
                if params.thickness < 0.5 {
                    format!("a third of the tube's radius, {:.2} cm, as the tube is narrower than a colon", ends.tube_radius_cm)
                } else {
                    "a colon's wall".to_string()
                }
            ));
        }
        let built = build_wall(ctx, &s, &ends, &params, method, grid, &mut notes);
        // a regularised tube whose wall cannot be built (the remesh moved
        // vertices near a close contact or a crease): the tube as it was
        let built = match (built, original) {
            (Err(Error::Input(why)), Some((s0, ends0))) => {
                notes.retain(|n| !n.contains("were needles or caps"));
                notes.push(format!(
                    "warning: no wall fits the regularised tube ({}); built it on the tube as open left it, needles and caps included",
                    why.split(';').next().unwrap_or(&why)
                ));
                regular = None;
                build_wall(ctx, &s0, &ends0, &params, method, grid, &mut notes)?
            }
            (built, _) => built?,
        };
        let (wall, rep, used, grid_stats, t) = built;
        let asked = params.thickness;
        let params = ThickenParams {
            thickness: t,
            ..params
        };
        if t < asked {
            notes.push(format!(
                "warning: built the wall {t:.3} cm thick instead of the {asked:.3} cm asked: the thicker wall does not fit this tube. `--set thicken.thickness={:.3}` asks for it directly; `--set thicken.thinner=false` stops instead",
                t
            ));
        }
        let p = ctx.out.join(super::artifacts::THICKEN_WALL.file);
        std::fs::write(&p, wall.to_bytes()).map_err(|e| Error::io("cannot write", &p, e))?;
        write_stl(ctx.out, "wall.stl", &wall, true)?;
        write_vtp(ctx.out, "wall.vtp", &wall)?;
        let mut report = serde_json::to_value(&rep).map_err(|e| Error::internal(e.to_string()))?;
        report["direction"] = serde_json::json!(params.direction.name());
        report["thickness_source"] = serde_json::json!(thickness_source);
        report["method"] = serde_json::json!(used);
        report["regularised"] =
            serde_json::to_value(&regular).map_err(|e| Error::internal(e.to_string()))?;
        if let Some(st) = &grid_stats {
            report["grid"] =
                serde_json::to_value(st).map_err(|e| Error::internal(e.to_string()))?;
        }
        write_json(ctx.out, "thicken_report.json", &report)?;
        if thickness_source == "segmentation" {
            notes.push(format!(
                "built {} from the kept wall at the segmentation's own wall thickness, {:.3} cm (`--set thicken.from_segmentation=false` uses `thicken.thickness`)",
                params.direction.name(),
                params.thickness
            ));
        }
        notes.push(format!(
            "wall {:.3}-{:.3} cm thick (target {:.3}), volume {:.2} cm³, {} triangles",
            rep.min_thickness_cm,
            rep.max_thickness_cm,
            rep.target_thickness_cm,
            rep.volume_cm3,
            rep.triangles
        ));
        if rep.limited_vertices > 0 && used == "offset" {
            notes.push(format!(
                "warning: the wall was made thinner at {} vertices where the tube is close to itself or curves tightly (down to {:.3} cm near ({:.2}, {:.2}, {:.2}) cm)",
                rep.limited_vertices, rep.min_thickness_cm, rep.thinnest_at[0], rep.thinnest_at[1], rep.thinnest_at[2]
            ));
        }
        if rep.fins_blunted > 0 {
            notes.push(format!(
                "warning: fins of the surface (edges where it turns back on itself) folded the wall; {} lumen vertices there were moved towards their neighbours to blunt them",
                rep.fins_blunted
            ));
        }
        if rep.below_min_fraction > 0 {
            notes.push(format!(
                "warning: at {} vertices the wall is thinner than `thicken.min_fraction` of the target, down to {:.4} cm, where two parts of the tube touch or the surface creases (up to 1 % of the lumen's vertices, at least 25, may be; more stop the case); the tetrahedra there are thin",
                rep.below_min_fraction,
                rep.min_thickness_cm
            ));
        }
        Ok(StageOutput { report, notes })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wall that does not fit is the user's to fix (exit 2); a wall that
    /// is no valid solid is ours (exit 1).
    #[test]
    fn a_wall_that_does_not_fit_is_bad_input_and_an_invalid_solid_is_ours() {
        let fit = thicken_error(ThickenError::NoFit("use a thinner wall".into()));
        assert!(matches!(fit, Error::Input(_)), "{fit}");
        assert_eq!(fit.exit_code(), 2);
        let ours = thicken_error(ThickenError::Invalid("3 open edges".into()));
        assert!(matches!(ours, Error::Internal(_)), "{ours}");
        assert_eq!(ours.exit_code(), 1);
    }
}
