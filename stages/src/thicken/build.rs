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
        /// segmentation (the serosa).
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

/// The stage: the wall on the opened tube `s` with the ends open found,
/// and the notes for people, in order.
pub fn build(
    s: &Surface,
    ends: &OpenReport,
    sec: &ThickenSection,
    notes: &mut Vec<String>,
) -> Result<Wall, BuildError> {
    // needles and caps of triangles become cells with no volume
    let (mut tube, mut tube_ends) = (s.clone(), ends.clone());
    let mut regularised = if sec.regularise {
        regular::regularise(&mut tube, &mut tube_ends.inlet, &mut tube_ends.outlet)
    } else {
        None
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
    let built = wall_at(&tube, &tube_ends, &params, sec, notes);
    // a regularised tube whose wall cannot be built (the remesh moved
    // vertices near a close contact or a crease): the tube as it was
    let ((surface, report, used, grid), t) = match built {
        Err(BuildError::Input(why)) if regularised.is_some() => {
            notes.retain(|n| !n.contains("were needles or caps"));
            notes.push(format!(
                "warning: no wall fits the regularised tube ({}); built it on the tube as open left it, needles and caps included",
                why.split(';').next().unwrap_or(&why)
            ));
            regularised = None;
            wall_at(s, ends, &params, sec, notes)?
        }
        built => built?,
    };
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

    /// A wall that does not fit is the user's to fix; a wall that is no
    /// valid solid is ours.
    #[test]
    fn a_wall_that_does_not_fit_is_bad_input_and_an_invalid_solid_is_ours() {
        let fit = classify(ThickenError::NoFit("use a thinner wall".into()));
        assert!(matches!(fit, BuildError::Input(_)), "{fit}");
        let ours = classify(ThickenError::Invalid("3 open edges".into()));
        assert!(matches!(ours, BuildError::Internal(_)), "{ours}");
    }

    #[test]
    fn the_automatic_wall_is_a_colons_or_a_third_of_a_narrower_tubes_radius() {
        assert_eq!(auto_thickness(2.5), 0.5);
        assert_eq!(auto_thickness(0.9), 0.3);
        assert_eq!(auto_thickness(0.05), 0.05);
        assert_eq!(auto_thickness(f64::NAN), 0.5);
    }
}
