//! The thicken stage's whole policy behind one entry point, [`build`]: its
//! parameters as `[thicken]` of `templates/defaults.toml` writes them
//! ([`ThickenSection`]), the wall thickness and direction resolved against
//! what open found, the tube regularised first, the normal offset, the
//! distance method where the offset cannot make the wall (`auto`), thinner
//! walls where neither fits (`thinner`), and the tube as open left it when
//! no wall fits the regularised one.
//!
//! What it says for people comes back as notes (warnings start with
//! `warning:`); errors say whether they are about the input
//! ([`BuildError::Input`]) or ours ([`BuildError::Internal`]).

use super::envelope::{self, EnvelopeStats, NodeBudget};
use super::regular::{self, Regularised};
use super::{thicken, Direction, ThickenError, ThickenParams, ThickenReport};
use crate::mesh::Surface;
use crate::open::OpenReport;
use serde::Deserialize;
use std::cell::RefCell;

/// `[thicken]`: the stage's parameters, read as they are (see
/// `templates/defaults.toml` for their documentation).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThickenSection {
    /// cm; 0: automatic ([`auto_thickness`]).
    pub thickness: f64,
    pub direction: DirectionChoice,
    /// A double-walled segmentation's own wall thickness, where open
    /// measured one, instead of `thickness`.
    pub from_segmentation: bool,
    pub method: Method,
    /// The distance method's grid step, cm (0: a third of the thickness).
    pub grid: f64,
    pub normal_smoothing: usize,
    pub gap_fraction: f64,
    pub min_fraction: f64,
    /// Build a thinner wall where the asked one does not fit.
    pub thinner: bool,
    /// Remesh a tube with needles or caps first.
    pub regularise: bool,
}

gut_mesh::choice! {
    /// `thicken.direction`: which surface the input is.
    pub enum DirectionChoice {
        /// Outward, or inward from the kept outer wall of a double-walled
        /// segmentation (the serosa), or inward where the outward wall
        /// must be thinned because the surface meets itself outside and
        /// the inward one fits better ([`outside_or_inside`]).
        Auto = "auto",
        Outward = "outward",
        Inward = "inward",
        Centred = "centred",
    }
}

gut_mesh::choice! {
    /// `thicken.method`: how the serosa is built.
    pub enum Method {
        /// The offset, and the distance method where the offset fails.
        Auto = "auto",
        Offset = "offset",
        Distance = "distance",
    }
}

/// Where the wall thickness came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThicknessSource {
    Parameter,
    Automatic,
    Segmentation,
}

impl ThicknessSource {
    pub fn name(self) -> &'static str {
        match self {
            ThicknessSource::Parameter => "parameter",
            ThicknessSource::Automatic => "automatic",
            ThicknessSource::Segmentation => "segmentation",
        }
    }
}

/// The section resolved against what open found: the offset's parameters
/// and where the thickness came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Resolved {
    pub params: ThickenParams,
    pub thickness_source: ThicknessSource,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BuildError {
    /// About the input or the parameters (exit 2).
    #[error("{0}")]
    Input(String),
    /// A wall that fails its own verification: ours (exit 1).
    #[error("{0}")]
    Internal(String),
}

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

/// The section with `direction = auto` and `from_segmentation` resolved
/// against what open found: a kept outer wall of a double-walled
/// segmentation is the serosa, and the gap between its two walls is the
/// wall thickness it was segmented with.
pub fn resolve(sec: &ThickenSection, ends: &OpenReport) -> Result<Resolved, BuildError> {
    let kept_outer = ends.double_wall.as_ref().map(|d| d.kept == "outer");
    let direction = match sec.direction {
        DirectionChoice::Auto if kept_outer == Some(true) => Direction::Inward,
        DirectionChoice::Auto | DirectionChoice::Outward => Direction::Outward,
        DirectionChoice::Inward => Direction::Inward,
        DirectionChoice::Centred => Direction::Centred,
    };
    let measured = ends
        .double_wall
        .as_ref()
        .map(|d| d.wall_gap_cm)
        .filter(|g| *g > 0.0 && g.is_finite());
    let (thickness, thickness_source) = match measured {
        Some(g) if sec.from_segmentation => (g, ThicknessSource::Segmentation),
        _ => match sec.thickness {
            // automatic: a colon's wall, or a third of a narrower tube's radius
            t if t == 0.0 => (
                auto_thickness(ends.tube_radius_cm),
                ThicknessSource::Automatic,
            ),
            t => (t, ThicknessSource::Parameter),
        },
    };
    // SPEC §6: a wall thicker than the tube's radius is bad input (inward it
    // would close the lumen; outward no gut segment is built that way)
    let r = ends.tube_radius_cm;
    if thickness_source == ThicknessSource::Parameter && r > 0.0 && thickness > r {
        let suggest = ((r / 3.0) * 100.0).round().max(1.0) / 100.0;
        return Err(BuildError::Input(format!(
            "the wall thickness {thickness} cm (`thicken.thickness`) is larger than the tube's radius, {r:.3} cm; \
             gut walls are a fraction of the lumen's radius (if the radius looks wrong, check the units with `--units`); \
             for a wall a third of the radius: `--set thicken.thickness={suggest}`"
        )));
    }
    if sec.method == Method::Distance && direction != Direction::Outward {
        return Err(BuildError::Input(format!(
            "`thicken.method` = distance builds the wall outwards from the lumen only; `thicken.direction` is {}",
            direction.name()
        )));
    }
    if !(sec.grid >= 0.0 && sec.grid.is_finite()) {
        return Err(BuildError::Input(format!(
            "`thicken.grid` = {}: the grid step in cm must be ≥ 0 (0: a third of the thickness)",
            sec.grid
        )));
    }
    Ok(Resolved {
        thickness_source,
        params: ThickenParams {
            thickness,
            direction,
            normal_smoothing: sec.normal_smoothing,
            gap_fraction: sec.gap_fraction,
            min_fraction: sec.min_fraction,
        },
    })
}

/// A wall that does not fit is about the input (exit 2); a wall that is no
/// valid solid is ours (exit 1).
fn classify(e: ThickenError) -> BuildError {
    match e {
        ThickenError::Invalid(_) => BuildError::Internal(format!(
            "thicken: {e} (please report this with the input surface)"
        )),
        _ => BuildError::Input(e.to_string()),
    }
}

/// Whether a thinner wall may fit where this error stopped one.
fn thinner_may_fit(e: &ThickenError) -> bool {
    matches!(e, ThickenError::TooThin { .. } | ThickenError::NoFit(_))
}

/// The wall [`build`] made.
#[derive(Debug, Clone)]
pub struct Wall {
    pub surface: Surface,
    pub report: ThickenReport,
    /// The offset's parameters at the thickness built.
    pub params: ThickenParams,
    /// The thickness asked for (resolved); `params.thickness` is less
    /// where a thinner wall was built.
    pub asked: f64,
    pub thickness_source: ThicknessSource,
    /// The method that built it: offset or distance.
    pub used: Method,
    /// The distance method's grid, where it built the wall.
    pub grid: Option<EnvelopeStats>,
    /// The tube's remesh, where it was regularised first.
    pub regularised: Option<Regularised>,
}

/// One wall at the offset's parameters: [`attempts`] at thinner and
/// thinner walls, each the offset and, where the offset cannot make it,
/// the distance method.
struct Attempts<'a> {
    s: &'a Surface,
    ends: &'a OpenReport,
    method: Method,
    grid: f64,
    /// The distance method's verdict on this surface, once it built an
    /// invalid solid (not a wall that does not fit): a thinner wall is a
    /// finer grid round the same geometry, slower and no more valid, so the
    /// thinner attempts use the offset alone.
    distance_broken: RefCell<Option<String>>,
    /// The grid nodes all the distance attempts may visit together.
    budget: RefCell<NodeBudget>,
}

type Attempt = (Surface, ThickenReport, Method, Option<EnvelopeStats>);

impl Attempts<'_> {
    fn by_distance(&self, t: f64) -> Result<(Surface, ThickenReport, EnvelopeStats), ThickenError> {
        envelope::thicken_by_distance_within(
            self.s,
            &self.ends.inlet,
            &self.ends.outlet,
            t,
            self.grid,
            &mut self.budget.borrow_mut(),
        )
    }

    /// One attempt at `params`: the error, and whether a thinner wall may
    /// fit.
    fn at(
        &self,
        params: &ThickenParams,
        notes: &mut Vec<String>,
    ) -> Result<Attempt, (BuildError, bool)> {
        let t = params.thickness;
        let offset = match self.method {
            Method::Distance => None,
            _ => Some(thicken(self.s, &self.ends.inlet, &self.ends.outlet, params)),
        };
        Ok(match offset {
            Some(Ok((w, r))) => (w, r, Method::Offset, None),
            Some(Err(e @ (ThickenError::TooThin { .. } | ThickenError::Invalid(_))))
                if self.method == Method::Auto
                    && params.direction == Direction::Outward
                    && self.distance_broken.borrow().is_none() =>
            {
                let (w, r, st) = self.by_distance(t).map_err(|e2| {
                    let fits = thinner_may_fit(&e2);
                    if matches!(e2, ThickenError::Invalid(_)) {
                        *self.distance_broken.borrow_mut() = Some(format!("{t:.3} cm: {e2}"));
                    }
                    (
                        BuildError::Input(format!("{e}; and the distance method failed too: {e2}")),
                        fits || matches!(e, ThickenError::TooThin { .. }),
                    )
                })?;
                notes.push(format!(
                    "the normal offset cannot make this wall ({e}); built the serosa as the surface at {t:.3} cm from the lumen instead (`thicken.method = \"distance\"`)"
                ));
                (w, r, Method::Distance, Some(st))
            }
            Some(Err(e)) => {
                let fits = thinner_may_fit(&e);
                let e = match (classify(e), self.distance_broken.borrow().as_ref()) {
                    (BuildError::Input(m), Some(d)) => BuildError::Input(format!(
                        "{m}; the distance method, which built no valid wall at {d}, was not tried again"
                    )),
                    (e, _) => e,
                };
                return Err((e, fits));
            }
            None => {
                let (w, r, st) = self.by_distance(t).map_err(|e| {
                    let fits = thinner_may_fit(&e);
                    (classify(e), fits)
                })?;
                (w, r, Method::Distance, Some(st))
            }
        })
    }
}

/// The wall on tube `s` with ends `ends` at `params`: a wall that does not
/// fit the tube (it comes closer to itself than the wall allows, or folds)
/// is built thinner, in steps of 0.6×, down to a third of the asked
/// thickness and not below 0.1 cm, with a warning; `thinner = false` stops
/// instead. Returns the wall and the thickness built.
fn wall_at(
    s: &Surface,
    ends: &OpenReport,
    params: &ThickenParams,
    sec: &ThickenSection,
    notes: &mut Vec<String>,
) -> Result<(Attempt, f64), BuildError> {
    let tries = Attempts {
        s,
        ends,
        method: sec.method,
        grid: sec.grid,
        distance_broken: RefCell::new(None),
        budget: RefCell::new(NodeBudget::default()),
    };
    let asked = params.thickness;
    let mut t = asked;
    loop {
        let at = ThickenParams {
            thickness: t,
            ..params.clone()
        };
        match tries.at(&at, notes) {
            Ok(b) => return Ok((b, t)),
            Err((BuildError::Input(why), true)) => {
                let next = t * 0.6;
                if !sec.thinner || next < asked / 3.0 - 1e-12 || next < 0.1 {
                    return Err(BuildError::Input(if t < asked {
                        format!(
                            "{why} (tried walls from {asked:.3} cm down to {t:.3} cm); the tube comes too close to itself for a wall: cut that part away with `open.cut_planes`, or smooth the surface (`--set repair.smooth_iterations=30`)"
                        )
                    } else {
                        why
                    }));
                }
                notes.retain(|n| !n.starts_with("the normal offset cannot make this wall"));
                notes.push(format!(
                    "warning: a {t:.3} cm wall does not fit this tube ({}); trying {next:.3} cm",
                    why.split(';').next().unwrap_or(&why)
                ));
                t = next;
            }
            Err((e, _)) => return Err(e),
        }
    }
}

/// The note that says how the tube was regularised.
fn regularised_note(r: &Regularised) -> String {
    format!(
        "{} of the tube's {} triangles were needles or caps (quality below {}, or an edge under {} of the median): remeshed it at its median edge, {:.3} cm ({} triangles, {} such left, within {:.3} cm of the tube as it was; `--set thicken.regularise=false` keeps it as it is)",
        r.bad_before,
        r.triangles_before,
        regular::BAD_QUALITY,
        regular::SHORT_EDGE,
        r.target_edge_cm,
        r.triangles_after,
        r.bad_after,
        r.max_deviation_cm
    )
}

/// One side's wall ([`side_wall`]): the attempt and its thickness, the
/// parameters, its notes, and whether it was built on the regularised tube.
struct Side {
    wall: (Attempt, f64),
    params: ThickenParams,
    notes: Vec<String>,
    regularised_kept: bool,
}

/// The tube a wall is built on: as open left it (its ears flipped), and
/// regularised where it was.
struct Tubes<'a> {
    raw: &'a Surface,
    raw_ends: &'a OpenReport,
    tube: &'a Surface,
    tube_ends: &'a OpenReport,
    regularised: bool,
}

/// The wall at `params` on the regularised tube, or on the tube as open
/// left it where no wall fits the regularised one (the remesh moved
/// vertices near a close contact or a crease).
fn side_wall(t: &Tubes, params: &ThickenParams, sec: &ThickenSection) -> Result<Side, BuildError> {
    let mut notes = Vec::new();
    let (wall, regularised_kept) = match wall_at(t.tube, t.tube_ends, params, sec, &mut notes) {
        Err(BuildError::Input(why)) if t.regularised => {
            notes.push(format!(
                "warning: no wall fits the regularised tube ({}); built it on the tube as open left it, needles and caps included",
                why.split(';').next().unwrap_or(&why)
            ));
            (wall_at(t.raw, t.raw_ends, params, sec, &mut notes)?, false)
        }
        built => (built?, t.regularised),
    };
    Ok(Side {
        wall,
        params: params.clone(),
        notes,
        regularised_kept,
    })
}

/// `direction = auto` on a single sheet: the wall outward (the surface as
/// the lumen), unless it had to be thinned there to under half its
/// thickness or built thinner overall, and the wall inward (the surface as
/// the serosa) fits better, as it does where the surface is an organ's
/// outline from CT and two limbs of the gut touch: no lumen wall can grow
/// into the neighbouring limb, while the organ's outline has its wall
/// inside it. Better: thicker as built, then fewer vertices under half;
/// and inward must fit, under half at no more than a few vertices
/// ([`super::few_vertices`]), or the surface stays the lumen.
fn outside_or_inside(
    tubes: &Tubes,
    params: &ThickenParams,
    sec: &ThickenSection,
    outward: Result<Side, BuildError>,
) -> Result<Side, BuildError> {
    let asked = params.thickness;
    let inward_params = ThickenParams {
        direction: Direction::Inward,
        ..params.clone()
    };
    let inward = || side_wall(tubes, &inward_params, sec);
    let outward = match outward {
        Ok(o) => o,
        // no wall fits outward at all: the surface may be the outline
        Err(BuildError::Input(why)) => {
            return match inward() {
                Ok(mut side) => {
                    side.notes.insert(
                        0,
                        format!(
                            "the wall is built inward, the surface as the serosa (`thicken.direction = \"auto\"`): no wall fits outward ({}); `--set thicken.direction=outward` asks for it outward only",
                            why.split(';').next().unwrap_or(&why)
                        ),
                    );
                    Ok(side)
                }
                Err(_) => Err(BuildError::Input(why)),
            };
        }
        Err(e) => return Err(e),
    };
    let (out_t, out_under) = (outward.wall.1, outward.wall.0 .1.under_half);
    if out_t >= asked && out_under == 0 {
        return Ok(outward);
    }
    let Ok(mut inward) = inward() else {
        return Ok(outward);
    };
    let (in_t, in_under) = (inward.wall.1, inward.wall.0 .1.under_half);
    let better = in_t > out_t + 1e-9 || (in_t >= out_t - 1e-9 && in_under < out_under);
    // where neither side fits (inward, a lumen collapsed along much of the
    // tube), the surface stays the lumen, as it is read by default
    let fits = in_under <= super::few_vertices(inward.wall.0 .0.vertices.len() / 2);
    if !(better && fits) {
        return Ok(outward);
    }
    let at = outward.wall.0 .1.thinnest_at;
    inward.notes.insert(
        0,
        format!(
            "the wall is built inward, the surface as the serosa (`thicken.direction = \"auto\"`): outward it {} ({:.3} cm thin near ({:.2}, {:.2}, {:.2}) cm), inward it {}; a surface that meets itself outside is an organ's outline, as a segmentation from CT gives where two limbs of the gut touch, and the wall lies inside it (`--set thicken.direction=outward` builds it outward from the surface as the lumen)",
            thinned_words(out_t, asked, out_under),
            outward.wall.0 .1.min_thickness_cm,
            at[0],
            at[1],
            at[2],
            thinned_words(in_t, asked, in_under),
        ),
    );
    Ok(inward)
}

/// How a side's wall was thinned, for [`outside_or_inside`]'s note.
fn thinned_words(t: f64, asked: f64, under_half: usize) -> String {
    let overall = if t < asked - 1e-9 {
        format!("fits only {t:.3} cm thick of the {asked:.3} cm asked, and ")
    } else {
        String::new()
    };
    format!("{overall}is under half its thickness at {under_half} vertices")
}

/// The stage: the wall on the opened tube `s` with the ends open found,
/// and the notes for people, in order.
pub fn build(
    s: &Surface,
    ends: &OpenReport,
    sec: &ThickenSection,
    notes: &mut Vec<String>,
) -> Result<Wall, BuildError> {
    // ears of the end rings become flat cells
    let mut raw = s.clone();
    let raw_ears = regular::flip_ring_ears(&mut raw, [&ends.inlet, &ends.outlet]);
    let s = &raw;
    // needles and caps of triangles become cells with no volume
    let (mut tube, mut tube_ends) = (s.clone(), ends.clone());
    let mut regularised = if sec.regularise {
        regular::regularise(&mut tube, &mut tube_ends.inlet, &mut tube_ends.outlet)
    } else {
        None
    };
    let tube_ears = match regularised {
        Some(_) => regular::flip_ring_ears(&mut tube, [&tube_ends.inlet, &tube_ends.outlet]),
        None => raw_ears,
    };
    let Resolved {
        params,
        thickness_source,
    } = resolve(sec, &tube_ends)?;
    if let Some(r) = &regularised {
        notes.push(regularised_note(r));
    }
    // said first: the attempts below may build it thinner
    if thickness_source == ThicknessSource::Automatic {
        notes.push(format!(
            "wall thickness {} cm, automatic (`thicken.thickness = 0`): {}; `--set thicken.thickness=` chooses it",
            params.thickness,
            if params.thickness < 0.5 {
                format!(
                    "a third of the tube's radius, {:.2} cm, as the tube is narrower than a colon",
                    tube_ends.tube_radius_cm
                )
            } else {
                "a colon's wall".to_string()
            }
        ));
    }
    let tubes = Tubes {
        raw: s,
        raw_ends: ends,
        tube: &tube,
        tube_ends: &tube_ends,
        regularised: regularised.is_some(),
    };
    let outward = side_wall(&tubes, &params, sec);
    let side = if sec.direction == DirectionChoice::Auto && params.direction == Direction::Outward {
        outside_or_inside(&tubes, &params, sec, outward)?
    } else {
        outward?
    };
    if !side.regularised_kept {
        notes.retain(|n| !n.contains("were needles or caps"));
        regularised = None;
    }
    let ears = if side.regularised_kept {
        tube_ears
    } else {
        raw_ears
    };
    if ears > 0 {
        notes.push(format!(
            "{ears} tube triangle(s) had all three corners on an end ring (their wall would lie flat in the end's plane): flipped the inner edge of each"
        ));
    }
    notes.extend(side.notes);
    let ((surface, report, used, grid), t) = side.wall;
    let params = side.params;
    let asked = params.thickness;
    if t < asked {
        notes.push(format!(
            "warning: built the wall {t:.3} cm thick instead of the {asked:.3} cm asked: the thicker wall does not fit this tube. `--set thicken.thickness={t:.3}` asks for it directly; `--set thicken.thinner=false` stops instead"
        ));
    }
    Ok(Wall {
        surface,
        report,
        params: ThickenParams {
            thickness: t,
            ..params
        },
        asked,
        thickness_source,
        used,
        grid,
        regularised,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::open::{open, OpenParams};
    use crate::samples::{generate, SampleParams, Shape};

    /// A wall that does not fit is the user's to fix; a wall that is no
    /// valid solid is ours.
    #[test]
    fn a_wall_that_does_not_fit_is_bad_input_and_an_invalid_solid_is_ours() {
        let fit = classify(ThickenError::NoFit("use a thinner wall".into()));
        assert!(matches!(fit, BuildError::Input(_)), "{fit}");
        let ours = classify(ThickenError::Invalid("3 open edges".into()));
        assert!(matches!(ours, BuildError::Internal(_)), "{ours}");
    }

    fn section(direction: DirectionChoice) -> ThickenSection {
        ThickenSection {
            thickness: 0.3,
            direction,
            from_segmentation: true,
            method: Method::Auto,
            grid: 0.0,
            normal_smoothing: 5,
            gap_fraction: 0.45,
            min_fraction: 0.05,
            thinner: true,
            regularise: true,
        }
    }

    /// The wall of the sample `p` with `direction`, and its notes.
    fn wall(p: &SampleParams, direction: DirectionChoice) -> (Wall, Vec<String>) {
        let mut s = generate(p).unwrap().surface;
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let mut notes = Vec::new();
        let w = build(&s, &ends, &section(direction), &mut notes).unwrap();
        (w, notes)
    }

    /// `auto` keeps the surface as the lumen where the wall fits outward,
    /// and takes it as the serosa where two limbs meet outside: the limbs
    /// of a U-loop 0.2 cm apart leave no room for two 0.3 cm walls between
    /// them, and inward the whole wall fits.
    #[test]
    fn auto_builds_inward_where_the_surface_meets_itself_outside() {
        let colon = SampleParams {
            length: 8.0,
            edge: 0.4,
            ..Shape::Colon.defaults()
        };
        let (w, notes) = wall(&colon, DirectionChoice::Auto);
        assert_eq!(w.params.direction, Direction::Outward);
        assert_eq!(w.report.under_half, 0);
        assert!(
            !notes.iter().any(|n| n.contains("built inward")),
            "{notes:?}"
        );
        let u = SampleParams {
            gap: 0.2,
            edge: 0.25,
            ..Shape::ULoop.defaults()
        };
        let (out, _) = wall(&u, DirectionChoice::Outward);
        assert_eq!(out.params.direction, Direction::Outward);
        assert!(out.report.under_half > 0, "{:?}", out.report);
        let (w, notes) = wall(&u, DirectionChoice::Auto);
        assert_eq!(w.params.direction, Direction::Inward, "{notes:?}");
        assert!(
            w.report.under_half < out.report.under_half
                || w.params.thickness > out.params.thickness,
            "{:?} vs {:?}",
            w.report,
            out.report
        );
        assert!(w.report.min_thickness_cm > 0.5 * 0.3, "{:?}", w.report);
        let said = notes.iter().find(|n| n.contains("built inward")).unwrap();
        assert!(said.contains("thicken.direction=outward"), "{said}");
        // inward the input is the serosa: the wall lies inside it
        let (inside, _) = wall(&u, DirectionChoice::Inward);
        assert_eq!(inside.report.volume_cm3, w.report.volume_cm3);
    }

    /// Where no wall fits outward at all (the U-loop's limbs 0.1 cm apart,
    /// a wall that may not be thinned below 0.3 of 0.3 cm, nor built
    /// thinner), `auto` builds it inward, and says why; asked for outward,
    /// the case stops.
    #[test]
    fn auto_builds_inward_where_no_wall_fits_outward() {
        let u = SampleParams {
            gap: 0.1,
            edge: 0.25,
            ..Shape::ULoop.defaults()
        };
        let strict = |direction| ThickenSection {
            min_fraction: 0.3,
            thinner: false,
            ..section(direction)
        };
        let mut s = generate(&u).unwrap().surface;
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let mut notes = Vec::new();
        let e = build(&s, &ends, &strict(DirectionChoice::Outward), &mut notes);
        assert!(matches!(e, Err(BuildError::Input(_))), "{notes:?}");
        let mut notes = Vec::new();
        let w = build(&s, &ends, &strict(DirectionChoice::Auto), &mut notes).unwrap();
        assert_eq!(w.params.direction, Direction::Inward);
        assert!(
            notes.iter().any(|n| n.contains("no wall fits outward")),
            "{notes:?}"
        );
    }

    #[test]
    fn the_automatic_wall_is_a_colons_or_a_third_of_a_narrower_tubes_radius() {
        assert_eq!(auto_thickness(2.5), 0.5);
        assert_eq!(auto_thickness(0.9), 0.3);
        assert_eq!(auto_thickness(0.05), 0.05);
        assert_eq!(auto_thickness(f64::NAN), 0.5);
    }
}
