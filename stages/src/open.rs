//! open: find the two ends of the tube and open them.
//!
//! The phases, in order:
//! - Explicit cuts (`cut_planes`) first. Boundary loops a tenth of the
//!   tube's circumference or smaller are a segmentation's slits and
//!   pinholes: closed before the ends are counted (`close_defects`).
//! - A closed surface shaped as a ring (no boundary, Euler characteristic
//!   ≤ 0) is no tube segment: an error. So is an open sheet, or a surface
//!   with no elongation.
//! - Openings comparable to the circumference are tube openings. Two rims
//!   side by side are one end of a double-walled surface: one wall is kept
//!   (`double_wall`) and it is cut square across the fold. More than two:
//!   the ends are the two farthest apart along the surface; the others are
//!   capped with a membrane and reported. Ragged openings are squared off
//!   with their fitted plane; two flat cuts meeting inside the tube are a
//!   wedge, refused.
//! - Flat caps (planar patches bounded by a sharp rim) are removed.
//! - A rounded end is found as a geodesic extreme. A blind pouch (bands of
//!   equal geodesic distance that widen like a bowl) is cut near its
//!   bottom. Otherwise the cut stands square to the axis fitted from medial
//!   points, past the last cross-section that is still a ring
//!   (`cap_rule = "ring"`), or `cut_depth` radii inside the cap's outermost
//!   medial point (`"medial"`, and where no section narrows); where medial
//!   points cannot be read, by the geodesic bands. Every cut is made along
//!   the one contour of its plane that goes round the axis, so another limb
//!   the infinite plane would cross is untouched.
//! - The end rings are read again from their boundary loops, flanges are
//!   cut past, and the report says how much area each end removed and how
//!   far beyond its plane (`kept_area_fraction`, `removed_length_cm`).
//!
//! A double wall that repair found as two separate surfaces is recorded by
//! [`take_separate_wall`], which the pipeline calls after `open`.

use crate::measure::estimate_tube_radius;
use crate::mesh::Surface;
use crate::topology::{boundary_loops, face_components, EdgeMap, VertexNeighbours};
use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use parry3d_f64::math::{Point as PPoint, Vector as PVector};
use parry3d_f64::query::{Ray, RayCast};
use serde::{Deserialize, Serialize};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::f64::consts::PI;

/// Which end is proximal (the inlet).
#[derive(Debug, Clone, PartialEq)]
pub enum Proximal {
    /// The end with the smaller coordinate along `axis` (0 = x).
    Min(usize),
    /// The end with the larger coordinate along `axis`.
    Max(usize),
    /// The end nearest this point.
    Near([f64; 3]),
}

impl Proximal {
    /// `auto` (= `min-x`), `min-x`, `max-y`, …
    pub fn parse(s: &str) -> Option<Proximal> {
        let axis = |c: &str| match c {
            "x" => Some(0),
            "y" => Some(1),
            "z" => Some(2),
            _ => None,
        };
        match s {
            "auto" => Some(Proximal::Min(0)),
            _ => {
                let (side, a) = s.split_once('-')?;
                let a = axis(a)?;
                match side {
                    "min" => Some(Proximal::Min(a)),
                    "max" => Some(Proximal::Max(a)),
                    _ => None,
                }
            }
        }
    }
}

/// `open.proximal`: a word (`auto`, `min-x`, …) or a point `[x, y, z]`.
impl<'de> Deserialize<'de> for Proximal {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Proximal, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Form {
            Word(String),
            Point([f64; 3]),
        }
        match Form::deserialize(d)? {
            Form::Word(w) => Proximal::parse(&w).ok_or_else(|| {
                serde::de::Error::custom(format!(
                    "`open.proximal` = {w:?}: use auto, min-x, max-x, min-y, max-y, min-z, max-z or [x, y, z]"
                ))
            }),
            Form::Point(p) => Ok(Proximal::Near(p)),
        }
    }
}

/// Cut planes: (point, normal) each.
pub type Planes = Vec<([f64; 3], [f64; 3])>;

/// `open.cut_planes`: `[x, y, z, nx, ny, nz]` each, finite.
fn cut_planes<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Planes, D::Error> {
    let raw: Vec<Vec<f64>> = Deserialize::deserialize(d)?;
    raw.iter()
        .enumerate()
        .map(|(i, nums)| match nums.as_slice() {
            &[x, y, z, nx, ny, nz] if nums.iter().all(|x| x.is_finite()) => {
                Ok(([x, y, z], [nx, ny, nz]))
            }
            _ => Err(serde::de::Error::custom(format!(
                "`open.cut_planes` entry {}: expected [x, y, z, nx, ny, nz] (a point in cm and a normal pointing at the part to remove), got {nums:?}",
                i + 1
            ))),
        })
        .collect()
}

/// `[open]`: the stage's parameters, as `templates/defaults.toml` writes
/// them.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpenParams {
    pub proximal: Proximal,
    /// How far inside the cap's outermost point a capped end is cut, in
    /// local radii.
    pub cut_depth: f64,
    /// A loop with perimeter ≥ this × the tube circumference is an opening.
    pub opening_fraction: f64,
    /// Explicit cuts, applied first: (point, normal); the side the normal
    /// points to is removed.
    #[serde(deserialize_with = "cut_planes")]
    pub cut_planes: Planes,
    /// What to do with a double-walled surface.
    pub double_wall: DoubleWallPolicy,
    /// Where a capped end is cut.
    pub cap_rule: CapRule,
    /// The least fraction of the surface's area the opened tube keeps (the
    /// adapter's guard; `open` itself reports the fraction).
    pub min_kept_area: f64,
    /// The least fraction of the surface's length along its axis the
    /// opened tube keeps (checked once the centreline is known).
    pub min_kept_length: f64,
}

gut_mesh::choice! {
    /// Where a capped end (a closed tube end, not a pouch) is cut
    /// (`open.cap_rule`).
    pub enum CapRule {
        /// Past the last section of the tube that is a ring: the first section
        /// narrower than 0.8 of the widest from two radii inside the cap's
        /// outermost medial point ends the tube, so that a bulbous end keeps
        /// its bulb. The medial rule where no section narrows.
        Ring = "ring",
        /// `cut_depth` radii inside the cap's outermost medial point.
        Medial = "medial",
    }
}

gut_mesh::choice! {
    /// A double-walled surface (inner and outer wall, one sheet folded at the
    /// far end, two rims side by side at the open end): which wall is kept
    /// (`open.double_wall`).
    pub enum DoubleWallPolicy {
        /// Keep the inner wall (the lumen surface; thicken outward).
        Inner = "inner",
        /// Keep the outer wall (the serosal surface; thicken inward). The
        /// default: the organ's outline, where a collapsed segment's inner wall
        /// can be a narrow slit off its axis.
        Outer = "outer",
        /// Refuse such surfaces.
        Refuse = "refuse",
    }
}

/// What was done with a double-walled surface.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DoubleWall {
    /// "inner" or "outer".
    pub kept: String,
    /// Distance between the two rims' centres.
    pub rim_gap_cm: f64,
    /// Median distance from the kept wall's vertices to the dropped wall:
    /// the wall thickness the segmentation had.
    pub wall_gap_cm: f64,
    pub faces_dropped: usize,
    /// Area of the kept wall's side before the cut across the fold, cm².
    #[serde(default)]
    pub kept_wall_area_cm2: f64,
    /// The two walls were separate surfaces (repair kept the outer one),
    /// not one sheet folded at the far end.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub separate: bool,
}

/// A double-walled segmentation whose two walls are separate surfaces
/// (repair found `other`, the inner wall, and kept the outer one): under
/// the `Outer` policy the report records it as a double wall kept on its
/// outer side, so that thicken builds the wall inwards at the thickness
/// the segmentation has; `Refuse` refuses it, and `Inner` too, since the
/// inner wall was not kept. A surface open already split at a fold is left
/// as it is.
pub fn take_separate_wall(
    rep: &mut OpenReport,
    other: &crate::repair::OtherWall,
    policy: DoubleWallPolicy,
) -> Result<(), OpenError> {
    if rep.double_wall.is_some() {
        return Ok(());
    }
    match policy {
        DoubleWallPolicy::Outer => {
            rep.double_wall = Some(DoubleWall {
                kept: "outer".into(),
                rim_gap_cm: 0.0,
                wall_gap_cm: other.wall_gap_cm,
                faces_dropped: other.faces,
                kept_wall_area_cm2: other.kept_area_cm2,
                separate: true,
            });
            Ok(())
        }
        DoubleWallPolicy::Inner | DoubleWallPolicy::Refuse => Err(OpenError::SeparateWalls {
            gap: other.wall_gap_cm,
            area: other.area_cm2,
            policy: if policy == DoubleWallPolicy::Inner {
                "inner"
            } else {
                "refuse"
            },
        }),
    }
}

impl Default for OpenParams {
    fn default() -> Self {
        OpenParams {
            proximal: Proximal::Min(0),
            cut_depth: 1.0,
            opening_fraction: 0.5,
            cut_planes: Vec::new(),
            double_wall: DoubleWallPolicy::Outer,
            cap_rule: CapRule::Ring,
            min_kept_area: 0.5,
            min_kept_length: 0.5,
        }
    }
}

pub use gut_mesh::ends::TubeEnd;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct OpenReport {
    pub inlet: TubeEnd,
    pub outlet: TubeEnd,
    pub tube_radius_cm: f64,
    pub faces_removed: usize,
    pub faces_added: usize,
    /// Set when the input was double-walled and one wall was dropped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub double_wall: Option<DoubleWall>,
    /// Openings off the main tube (beyond the two ends), capped here.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub capped: Vec<TubeEnd>,
    /// Boundary loops besides the two end rings (small holes, loops pinched
    /// off an end ring by a cut) closed at the end.
    #[serde(default)]
    pub holes_closed: usize,
    /// Boundary loops far smaller than the tube's circumference (a
    /// segmentation's slits and pinholes) closed before the ends were
    /// found.
    #[serde(default)]
    pub defects_closed: usize,
    /// Area of the input the ends were found on, cm²: the surface after
    /// the explicit cuts (`open.cut_planes`, the user's choice), or the
    /// kept wall's side of a double wall, without the flat caps (lids a
    /// segmentation tool put on, not the organ's wall).
    #[serde(default)]
    pub input_area_cm2: f64,
    /// Area of the opened tube over that input's (membranes over side
    /// openings included; at most 1).
    #[serde(default)]
    pub kept_area_fraction: f64,
    /// How far the removed part of that input reached beyond the inlet's
    /// and the outlet's plane, along each end's outward normal, cm: the
    /// length of tube each end took away (0 for an opening kept as it was).
    #[serde(default)]
    pub removed_length_cm: [f64; 2],
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum OpenError {
    #[error(
        "the surface has no tube-like ends: {why}; a tube segment (open, or capped at both ends) is needed"
    )]
    NoTubeEnds { why: String },
    #[error(
        "the two openings (at {a:?} and {b:?} cm, {gap:.2} cm apart) are the inner and outer rims of \
         one end: the surface is double-walled (it already has a wall thickness), which is not \
         accepted with `open.double_wall = \"refuse\"`; use \"inner\" (keep the lumen) or \"outer\""
    )]
    DoubleWalled { a: [f64; 3], b: [f64; 3], gap: f64 },
    #[error(
        "the surface is double-walled: its inner wall ({area:.1} cm², {gap:.2} cm inside the outer \
         one) is a separate surface, which repair set aside and kept the outer wall; with \
         `open.double_wall = \"{policy}\"` that is not accepted: use \"outer\" (the default: thicken \
         builds the wall inwards from the outer wall at the segmentation's {gap:.2} cm), or export \
         the inner wall alone to model the lumen from it"
    )]
    SeparateWalls {
        gap: f64,
        area: f64,
        policy: &'static str,
    },
    #[error("cutting the {end} end failed: {why}")]
    CutFailed { end: &'static str, why: String },
    #[error(
        "the surface is a wedge, not a tube segment: its {end} opening is two flat cuts at {angle_deg:.0}° \
         to each other (at ({:.2}, {:.2}, {:.2}) and ({:.2}, {:.2}, {:.2}) cm) that meet inside the tube, \
         so the tube has no length along their line, as a flexure cut by two planes that cross in it \
         has; export the segment with its two end cuts farther apart (their line outside the tube)",
        a[0], a[1], a[2], b[0], b[1], b[2]
    )]
    Wedge {
        end: &'static str,
        angle_deg: f64,
        a: [f64; 3],
        b: [f64; 3],
    },
}

impl From<crate::ops::cut::RegionCutError> for OpenError {
    fn from(e: crate::ops::cut::RegionCutError) -> Self {
        OpenError::CutFailed {
            end: e.end,
            why: e.why,
        }
    }
}

/// Open the tube; returns the opened surface's report (the surface is
/// changed in place). `inlet` is the proximal end.
pub fn open(s: &mut Surface, p: &OpenParams) -> Result<OpenReport, OpenError> {
    let faces_at_start = s.triangles.len();
    let cut_faces_added = explicit_cuts(s, &p.cut_planes)?;
    let mut input_area_cm2 = s.area();
    // Slits and pinholes (boundary loops a tenth of the tube's circumference
    // or less) are a segmentation's defects, not ends: closed first, so
    // that a closed segment that has them is read as closed.
    let first_radius = estimate_tube_radius(s, 2000);
    let defects_closed = match first_radius {
        Some(r) => close_defects(s, 2.0 * PI * r),
        None => 0,
    };
    refuse_ring(s)?;
    // (measured again only where closing defects changed the surface)
    let radius = if defects_closed == 0 {
        first_radius
    } else {
        estimate_tube_radius(s, 2000)
    };
    let mut radius = radius.ok_or_else(|| OpenError::NoTubeEnds {
        why: "no cross-section could be measured (a flat sheet?)".into(),
    })?;
    let (double_wall, kept_rim) = match split_double_walled(s, p, radius)? {
        Some((dw, rim, r)) => {
            input_area_cm2 = dw.kept_wall_area_cm2;
            radius = r;
            (Some(dw), Some(rim))
        }
        None => (None, None),
    };
    // the input's vertices, to tell at the end how far along the axis the
    // removed part reached beyond each end
    let used = used_vertices(s);
    let input_points: Vec<Point3<f64>> = (0..s.vertices.len())
        .filter(|&v| used[v])
        .map(|v| s.vertices[v])
        .collect();
    let n_before = faces_at_start;
    let mut added = cut_faces_added;
    let circumference = 2.0 * PI * radius;
    let (openings, capped, small) = tube_openings_capped(s, p, circumference, &mut added);
    if small > 0 && openings.is_empty() {
        return Err(OpenError::NoTubeEnds {
            why: format!("{small} boundary loops, none as large as the tube's circumference"),
        });
    }

    let mut ends: Vec<TubeEnd> = openings
        .iter()
        .map(|lp| ring_end(s, lp, "opening"))
        .collect();
    if let Some(rim) = &kept_rim {
        // the other opening is the cut across the fold
        for e in ends.iter_mut() {
            if !e.ring.iter().any(|v| rim.contains(v)) {
                e.kind = "fold".into();
            }
        }
    }
    square_ragged(s, &mut ends, &mut added)?;
    remove_flat_caps(s, &mut ends, p, radius, circumference, &mut input_area_cm2);
    cut_capped_ends(s, &mut ends, p, radius, &mut added)?;
    cut_past_flanges(s, &mut ends, &mut added);
    drop_scraps(s, &mut ends, p, circumference)?;
    // renumber vertices after removing the caps, keeping the rings valid;
    // a ring vertex no face uses any more (a cut took its faces) leaves the
    // ring, and settling finds the boundary loop that holds the rest
    let remap = s.compact_vertices();
    for e in &mut ends {
        e.ring = e
            .ring
            .iter()
            .map(|&v| remap[v as usize])
            .filter(|&v| v != u32::MAX)
            .collect();
    }
    let (holes_closed, faces_added) = settle_rings(s, &mut ends).map_err(|i| {
        let e = &ends[i];
        OpenError::CutFailed {
            end: if i == 0 { "first" } else { "second" },
            why: format!(
                "the cuts left no opening where the end ring at ({:.2}, {:.2}, {:.2}) cm (radius {:.2} cm) was",
                e.centre[0], e.centre[1], e.centre[2], e.radius
            ),
        }
    })?;
    added += faces_added;
    let mut ends: [TubeEnd; 2] = [ends.remove(0), ends.remove(0)];
    let gap = (Point3::from(ends[0].centre) - Point3::from(ends[1].centre)).norm();
    if gap < radius {
        return Err(OpenError::NoTubeEnds {
            why: format!(
                "after opening, the two end rings are only {gap:.2} cm apart for a radius of {radius:.2} cm"
            ),
        });
    }
    if is_second_proximal(&ends, &p.proximal) {
        ends.swap(0, 1);
    }
    let removed_length_cm = removed_beyond(s, &input_points, &ends);
    let [inlet, outlet] = ends;
    Ok(OpenReport {
        removed_length_cm,
        inlet,
        outlet,
        tube_radius_cm: radius,
        faces_removed: n_before + added - s.triangles.len(),
        faces_added: added,
        double_wall,
        capped,
        holes_closed,
        defects_closed,
        kept_area_fraction: if input_area_cm2 > 0.0 {
            (s.area() / input_area_cm2).min(1.0)
        } else {
            1.0
        },
        input_area_cm2,
    })
}

/// The explicit cuts (`cut_planes`: a point and a normal pointing at the
/// part to remove), each along the one contour of its plane that goes
/// round the part: the faces the cuts added.
fn explicit_cuts(s: &mut Surface, planes: &[([f64; 3], [f64; 3])]) -> Result<usize, OpenError> {
    let mut cut_faces_added = 0;
    for (k, (o, nrm)) in planes.iter().enumerate() {
        let o = Point3::from(*o);
        let n = Vector3::from(*nrm);
        if !(n.norm() > 0.0) {
            return Err(OpenError::CutFailed {
                end: "explicit",
                why: format!("cut plane {} has a zero normal", k + 1),
            });
        }
        let n = n.normalize();
        let used = used_vertices(s);
        let Some((tip, d)) = (0..s.vertices.len())
            .filter(|&v| used[v])
            .map(|v| (v as u32, (s.vertices[v] - o).dot(&n)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
        else {
            break;
        };
        if d <= 0.0 {
            return Err(OpenError::CutFailed {
                end: "explicit",
                why: format!(
                    "cut plane {} removes nothing: the whole surface is behind it",
                    k + 1
                ),
            });
        }
        let diag = s.bounding_box().map(|b| b.diagonal()).unwrap_or(1.0);
        let (_, added) = plane_cut(s, o, n, 2.0 * diag, tip, "explicit", false)?;
        cut_faces_added += added;
        s.compact_vertices();
    }
    Ok(cut_faces_added)
}

/// A closed surface shaped as a ring is no tube segment: refused.
fn refuse_ring(s: &Surface) -> Result<(), OpenError> {
    // A closed surface shaped as a ring (a torus: Euler characteristic 0 or
    // less, no boundary), such as a sphincter or a valve's rim, is not a
    // tube segment: no pair of ends makes it one.
    if boundary_loops(&s.triangles).is_empty() {
        let em = EdgeMap::build(&s.triangles);
        let used = used_vertices(s);
        let v = used.iter().filter(|u| **u).count() as i64;
        let chi = v - em.edges.len() as i64 + s.triangles.len() as i64;
        if chi <= 0 {
            let genus = (2 - chi) / 2;
            return Err(OpenError::NoTubeEnds {
            why: format!(
                "it is closed on itself like a ring (a surface with {genus} handle{}, as a sphincter or a valve's rim is), not a tube segment with two ends; \
                 if it is a capped tube whose parts touch, cut one end open with `open.cut_planes`",
                if genus == 1 { "" } else { "s" }
            ),
        });
        }
    }
    Ok(())
}

/// Two rims side by side are the two walls of a double-walled sheet (an
/// inner and an outer wall joined at a fold): one wall is kept
/// (`double_wall`), cut square across the fold. The record, the kept rim
/// and the kept wall's radius; None when there is no such pair.
fn split_double_walled(
    s: &mut Surface,
    p: &OpenParams,
    radius: f64,
) -> Result<Option<(DoubleWall, Vec<u32>, f64)>, OpenError> {
    let openings = tube_openings(s, radius, p)?;
    // Two rims side by side are the two walls of a double-walled sheet (an
    // inner and an outer wall joined at a fold). With exactly two openings
    // the rims need only be closer than the smaller radius; among more (the
    // fold itself may leave a hole), they must nearly coincide: half the
    // smaller radius apart, facing the same way.
    let rims: Vec<TubeEnd> = openings
        .iter()
        .map(|lp| ring_end(s, lp, "opening"))
        .collect();
    let mut pair = None;
    for i in 0..rims.len() {
        for j in i + 1..rims.len() {
            let (a, b) = (&rims[i], &rims[j]);
            let gap = (Point3::from(a.centre) - Point3::from(b.centre)).norm();
            let r = a.radius.min(b.radius);
            let side_by_side = if rims.len() == 2 {
                gap < r
            } else {
                gap < 0.5 * r && Vector3::from(a.normal).dot(&Vector3::from(b.normal)).abs() > 0.8
            };
            if side_by_side && pair.is_none_or(|(_, _, g)| gap < g) {
                pair = Some((i, j, gap));
            }
        }
    }
    if let Some((i, j, gap)) = pair {
        let (a, b) = (&rims[i], &rims[j]);
        if p.double_wall == DoubleWallPolicy::Refuse {
            return Err(OpenError::DoubleWalled {
                a: a.centre.map(|x| (x * 100.0).round() / 100.0),
                b: b.centre.map(|x| (x * 100.0).round() / 100.0),
                gap,
            });
        }
        let inner_first = a.radius <= b.radius;
        let keep_first = inner_first == (p.double_wall == DoubleWallPolicy::Inner);
        let (keep, drop) = if keep_first {
            (&openings[i], &openings[j])
        } else {
            (&openings[j], &openings[i])
        };
        let mut dw = split_double_wall(s, keep, drop)?;
        dw.kept = if p.double_wall == DoubleWallPolicy::Inner {
            "inner"
        } else {
            "outer"
        }
        .into();
        dw.rim_gap_cm = gap;
        let radius = estimate_tube_radius(s, 2000).ok_or_else(|| OpenError::NoTubeEnds {
            why: "no cross-section of the kept wall could be measured".into(),
        })?;
        return Ok(Some((dw, keep.clone(), radius)));
    }
    Ok(None)
}

/// The vertices some face uses.
fn used_vertices(s: &Surface) -> Vec<bool> {
    let mut used = vec![false; s.vertices.len()];
    for t in &s.triangles {
        for &v in t {
            used[v as usize] = true;
        }
    }
    used
}

/// The tube's openings (boundary loops at least `opening_fraction` of the
/// circumference), how many smaller loops there are, and the openings
/// capped with a membrane when there are more than two (the main tube runs
/// between the two farthest apart along the surface); the faces the
/// membranes added go to `added`.
fn tube_openings_capped(
    s: &mut Surface,
    p: &OpenParams,
    circumference: f64,
    added: &mut usize,
) -> (Vec<Vec<u32>>, Vec<TubeEnd>, usize) {
    let loops = boundary_loops(&s.triangles);
    let mut openings: Vec<Vec<u32>> = Vec::new();
    let mut small = 0;
    for lp in loops {
        let per = crate::ops::holes::loop_perimeter(s, &lp);
        if per >= p.opening_fraction * circumference {
            openings.push(lp);
        } else {
            small += 1;
        }
    }
    // More than two openings (side branches, a second loop's stub): the main
    // tube runs between the two farthest apart along the surface; every other
    // opening is capped with a membrane, and reported.
    let mut capped = Vec::new();
    if openings.len() > 2 {
        let (a, b) = farthest_pair(s, &openings);
        let em = EdgeMap::build(&s.triangles);
        let groups: Vec<u32> = openings
            .iter()
            .map(|lp| crate::ops::untangle::group_next_to(s, &em, lp))
            .collect();
        let mut keep = Vec::new();
        for (i, lp) in openings.into_iter().enumerate() {
            if i == a || i == b {
                keep.push(lp);
            } else {
                capped.push(ring_end(s, &lp, "capped"));
                *added += crate::ops::holes::fill_membrane(s, &lp, groups[i], false);
            }
        }
        openings = keep;
    }
    (openings, capped, small)
}

/// Ragged openings are squared off: cut with the ring's fitted plane,
/// moved inside the tube past the ring's innermost point. A ring that no
/// plane squares off stays as it is, unless it is two flat cuts meeting
/// inside the tube: a wedge, refused.
fn square_ragged(
    s: &mut Surface,
    ends: &mut [TubeEnd],
    added: &mut usize,
) -> Result<(), OpenError> {
    // Ragged openings are squared off: cut with the ring's fitted plane,
    // moved inside the tube past the ring's innermost point.
    for i in 0..ends.len() {
        let e = &ends[i];
        if e.planarity <= RAGGED * e.radius {
            continue;
        }
        let c = Point3::from(e.centre);
        let n = Vector3::from(e.normal);
        let (deepest, tip) = e
            .ring
            .iter()
            .map(|&v| ((s.vertices[v as usize] - c).dot(&n), v))
            .fold((f64::INFINITY, 0u32), |a, b| {
                if b.0 < a.0 {
                    (b.0, a.1)
                } else {
                    a
                }
            });
        let tip_v = farthest_along(s, &e.ring, c, n).unwrap_or(tip);
        // clear of the ring by a good part of an edge, so that the cut
        // leaves no slivers between the old ring and the new one
        let clearance = (0.05 * e.radius).max(0.5 * s.mean_edge_length());
        let name = if i == 0 { "first" } else { "second" };
        let was_fold = e.kind == "fold";
        // just inside the ring's innermost point; where the plane still
        // meets the ragged rim and closes no ring, a little further in
        let r = e.radius;
        let mut cut = None;
        for extra in [0.0, 0.25, 0.5, 1.0, 1.5] {
            let plane_point = c + n * (deepest - clearance - extra * r);
            let before = s.clone();
            match plane_cut(s, plane_point, n, 2.0 * r, tip_v, name, true) {
                // a squared ring much larger than the opening ran along the
                // tube (a bulge, a haustrum), not across it
                Ok((ring, _)) if ring_end(s, &ring, "squared").radius > 1.5 * r => {
                    *s = before;
                }
                Ok(x) => {
                    cut = Some(Ok(x));
                    break;
                }
                Err(e) => {
                    if cut.is_none() {
                        cut = Some(Err(e));
                    }
                }
            }
        }
        // Where no plane squares it off (the ring is a wedge whose sides
        // run into the other end, as a flexure cut by two planes is), the
        // opening stays as it is: the tube ends there, with an end face that
        // is not flat.
        let Some(Ok((ring, faces_added))) = cut else {
            // A ring far from any plane made of two flat cuts that meet
            // inside the tube is a wedge: there is no tube between them.
            if let Some((angle_deg, a, b)) = two_flat_cuts(s, &ends[i]) {
                return Err(OpenError::Wedge {
                    end: name,
                    angle_deg,
                    a,
                    b,
                });
            }
            ends[i].kind = if was_fold { "fold" } else { "ragged" }.into();
            continue;
        };
        *added += faces_added;
        ends[i] = ring_end(s, &ring, "opening");
        // (a fold's cut squared off once more is still the fold's end)
        ends[i].kind = if was_fold { "fold" } else { "squared" }.into();
    }
    Ok(())
}

/// Flat caps, as segmentation tools make them: planar patches whose
/// whole outline is a sharp crease, removed while fewer than two ends are
/// known; each leaves a planar ring. Their area is not input the tube
/// could have kept: it leaves `input_area_cm2`.
fn remove_flat_caps(
    s: &mut Surface,
    ends: &mut Vec<TubeEnd>,
    p: &OpenParams,
    radius: f64,
    circumference: f64,
    input_area_cm2: &mut f64,
) {
    // Flat caps, as segmentation tools make them: planar patches whose whole
    // outline is a sharp crease. Removing one leaves a planar ring.
    if ends.len() < 2 {
        let caps = flat_caps(s, radius);
        let mut remove = vec![false; s.triangles.len()];
        let mut taken = 0;
        for cap in caps.iter().take(2 - ends.len()) {
            for &f in cap {
                remove[f] = true;
                // a segmentation tool's lid, not the organ's wall: not
                // input the tube could have kept
                *input_area_cm2 -= s.face_normal_scaled(f).norm() / 2.0;
            }
            taken += 1;
        }
        if taken > 0 {
            let keep: Vec<bool> = remove.iter().map(|r| !r).collect();
            s.retain_faces(&keep);
            let known: Vec<Vec<u32>> = ends.iter().map(|e| e.ring.clone()).collect();
            let mut new_rings: Vec<Vec<u32>> = boundary_loops(&s.triangles)
                .into_iter()
                .filter(|l| !known.iter().any(|k| k.contains(&l[0])))
                .filter(|l| {
                    crate::ops::holes::loop_perimeter(s, l)
                        >= p.opening_fraction * circumference * 0.25
                })
                .collect();
            new_rings.truncate(taken);
            for r in new_rings {
                ends.push(ring_end(s, &r, "cap"));
            }
        }
    }
}

/// A capped end: the geodesic extreme away from the known end (or, with
/// no known end, the two mutual extremes), cut open as a pouch or a cap.
fn cut_capped_ends(
    s: &mut Surface,
    ends: &mut Vec<TubeEnd>,
    p: &OpenParams,
    radius: f64,
    added: &mut usize,
) -> Result<(), OpenError> {
    while ends.len() < 2 {
        // a capped end: the geodesic extreme away from the known end (or,
        // with no known end, the two mutual extremes)
        let seeds: Vec<u32> = match ends.first() {
            Some(e) => e.ring.clone(),
            None => vec![farthest(s, &[0]).0],
        };
        let (tip, length) = farthest(s, &seeds);
        // room for a cap and `cut_depth` radii at each end, plus some tube
        if ends.is_empty() && length < (2.0 * p.cut_depth + 3.0) * radius {
            return Err(OpenError::NoTubeEnds {
                why: format!(
                    "the surface is only {length:.2} cm long for a radius of {radius:.2} cm"
                ),
            });
        }
        let name = if ends.is_empty() { "first" } else { "second" };
        let other = ends.first().map(|e| e.ring.clone());
        // a pouch has no tube wall for the medial rays to read: its bands
        // find its bottom
        let (ring, faces_added, pouch) = if is_pouch(s, tip, other.as_deref()) {
            level_cut(s, tip, p.cut_depth, other.as_deref(), name)?
        } else {
            match cut_cap(s, tip, radius, p.cut_depth, p.cap_rule, name) {
                Ok((ring, added)) => (ring, added, false),
                Err(e) => level_cut(s, tip, p.cut_depth, other.as_deref(), name).map_err(|_| e)?,
            }
        };
        *added += faces_added;
        // vertex ids of earlier rings are unchanged: cut_cap keeps indices
        ends.push(ring_end(s, &ring, if pouch { "pouch" } else { "cap" }));
    }
    Ok(())
}

/// An end ring whose neighbouring wall faces lie almost in its plane (a
/// flange: the cut ran along the wall) cannot take an end face there: cut
/// again a little further in, past those faces.
fn cut_past_flanges(s: &mut Surface, ends: &mut [TubeEnd], added: &mut usize) {
    // An end ring whose neighbouring wall faces lie almost in its plane (a
    // flange: the cut ran along the wall) cannot take an end face there;
    // cut again a little further in, past those faces.
    for (i, e) in ends.iter_mut().enumerate() {
        for _ in 0..3 {
            let c = Point3::from(e.centre);
            let n = Vector3::from(e.normal);
            let Some(depth) = flange_depth(s, &e.ring, c, n) else {
                break;
            };
            // a "flange" reaching deeper than half a radius is the wall's
            // own relief (a haustral fold across the tube), not a flange
            if -depth > 0.5 * e.radius {
                break;
            }
            let clearance = 0.5 * s.mean_edge_length();
            let tip = farthest_along(s, &e.ring, c, n).unwrap_or(e.ring[0]);
            let name = if i == 0 { "first" } else { "second" };
            let o = c + n * (depth - clearance);
            // (where no cut gets past the flange, the ring stays)
            let before = s.clone();
            let Ok((ring, faces_added)) = plane_cut(s, o, n, 2.0 * e.radius, tip, name, true)
            else {
                break;
            };
            let kind = e.kind.clone();
            let next = ring_end(s, &ring, &kind);
            // a cut past a flange that opens a much larger ring ran along
            // the tube, not across it: keep the ring as it was
            if next.radius > 1.5 * e.radius {
                *s = before;
                break;
            }
            *added += faces_added;
            *e = next;
        }
    }
}

/// A cut through a fold can leave a separate scrap (an island it closed
/// flat): only the piece that holds the end rings is the tube. An end ring
/// left on a scrap moves to the main piece's own opening nearest to it.
fn drop_scraps(
    s: &mut Surface,
    ends: &mut [TubeEnd],
    p: &OpenParams,
    circumference: f64,
) -> Result<(), OpenError> {
    // A cut through a fold can leave a separate scrap (an island it closed
    // flat): only the piece that holds the end rings is the tube.
    {
        let em = EdgeMap::build(&s.triangles);
        let (comp, nc) = crate::topology::face_components(&em, s.triangles.len());
        if nc > 1 {
            let mut size = vec![0usize; nc];
            for &c in &comp {
                size[c as usize] += 1;
            }
            let big = (0..nc).max_by_key(|&c| size[c]).unwrap_or(0) as u32;
            // every end ring must lie on the piece that is kept
            let mut on = vec![false; s.vertices.len()];
            for (f, t) in s.triangles.iter().enumerate() {
                if comp[f] == big {
                    for &v in t {
                        on[v as usize] = true;
                    }
                }
            }
            let off: Vec<usize> = (0..ends.len())
                .filter(|&i| ends[i].ring.iter().any(|&v| !on[v as usize]))
                .collect();
            let before = s.clone();
            let keep: Vec<bool> = comp.iter().map(|&c| c == big).collect();
            s.retain_faces(&keep);
            // An end ring left on a scrap: the cut closed it off the tube.
            // The tube's end there is then the main piece's own opening
            // nearest to it (one that is no other end's ring).
            let mut free: Vec<Vec<u32>> = boundary_loops(&s.triangles)
                .into_iter()
                .filter(|l| !ends.iter().any(|e| e.ring.contains(&l[0])))
                .filter(|l| {
                    crate::ops::holes::loop_perimeter(s, l)
                        >= p.opening_fraction * circumference * 0.25
                })
                .collect();
            for &i in &off {
                let c = Point3::from(ends[i].centre);
                let nearest = (0..free.len()).min_by(|&a, &b| {
                    let d = |l: &Vec<u32>| {
                        let e = ring_end(s, l, "opening");
                        (Point3::from(e.centre) - c).norm()
                    };
                    d(&free[a]).total_cmp(&d(&free[b]))
                });
                match nearest {
                    Some(k) => {
                        let lp = free.remove(k);
                        let kind = ends[i].kind.clone();
                        ends[i] = ring_end(s, &lp, &kind);
                    }
                    None => {
                        *s = before;
                        let e = &ends[i];
                        return Err(OpenError::CutFailed {
                        end: if i == 0 { "first" } else { "second" },
                        why: format!(
                            "the end ring at ({:.2}, {:.2}, {:.2}) cm (radius {:.2} cm) is not on the main piece of the tube after the cuts",
                            e.centre[0], e.centre[1], e.centre[2], e.radius
                        ),
                    });
                    }
                }
            }
        }
    }
    Ok(())
}

/// Close the boundary loops whose perimeter is at most a tenth of
/// `circumference`: a segmentation's slits, pinholes and the spots where it
/// touches itself, not tube ends. A loop that closes on itself is spanned
/// with faces that agree with its neighbours. A chain that does not (it
/// breaks where the surface is non-manifold or turns its orientation, as a
/// slit of two vertices does) has the faces round its vertices removed,
/// which leaves a larger proper loop, spanned in the next round. Returns
/// how many defects were closed; a loop still open after a few rounds is
/// left (the caller reports the loops it finds).
fn close_defects(s: &mut Surface, circumference: f64) -> usize {
    let tiny = 0.1 * circumference;
    let mut closed = 0;
    // vertices of faces removed round a broken chain: the loop they leave
    // is the defect's, however long
    let mut opened = vec![false; s.vertices.len()];
    for _ in 0..4 {
        let loops: Vec<Vec<u32>> = boundary_loops(&s.triangles)
            .into_iter()
            .filter(|lp| {
                crate::ops::holes::loop_perimeter(s, lp) <= tiny
                    || lp.iter().any(|&v| opened[v as usize])
            })
            .collect();
        if loops.is_empty() {
            break;
        }
        let em = EdgeMap::build(&s.triangles);
        // directed boundary edges, as the faces run
        let mut boundary = std::collections::HashSet::new();
        for e in 0..em.len() {
            if em.valence(e) == 1 {
                let h = em.half_edges(e)[0];
                let t = s.triangles[(h / 3) as usize];
                let k = (h % 3) as usize;
                boundary.insert((t[k], t[(k + 1) % 3]));
            }
        }
        let mut cut = vec![false; s.vertices.len()];
        let mut any_cut = false;
        for lp in &loops {
            let proper = lp.len() >= 3
                && lp.iter().collect::<std::collections::HashSet<_>>().len() == lp.len()
                && (0..lp.len()).all(|i| boundary.contains(&(lp[i], lp[(i + 1) % lp.len()])));
            if proper {
                let g = crate::ops::untangle::group_next_to(s, &em, lp);
                crate::ops::holes::fill_membrane(s, lp, g, false);
                closed += 1;
            } else {
                for &v in lp {
                    cut[v as usize] = true;
                }
                any_cut = true;
            }
        }
        if any_cut {
            let keep: Vec<bool> = s
                .triangles
                .iter()
                .map(|t| !t.iter().any(|&v| cut[v as usize]))
                .collect();
            for (t, k) in s.triangles.iter().zip(&keep) {
                if !k {
                    for &v in t {
                        opened[v as usize] = true;
                    }
                }
            }
            s.retain_faces(&keep);
        }
    }
    closed
}

/// How far the part of the input that is gone (its vertices no longer in
/// `s`) reached beyond each end's plane, along the end's outward normal:
/// the length of tube each end took away. Each removed vertex counts for
/// the end nearer to it.
fn removed_beyond(s: &Surface, input: &[Point3<f64>], ends: &[TubeEnd; 2]) -> [f64; 2] {
    let key = |p: &Point3<f64>| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
    let kept: std::collections::HashSet<[u64; 3]> = s.vertices.iter().map(key).collect();
    let mut depth = [0.0f64; 2];
    let c = ends.each_ref().map(|e| Point3::from(e.centre));
    let n = ends.each_ref().map(|e| Vector3::from(e.normal));
    for p in input.iter().filter(|p| !kept.contains(&key(p))) {
        let i = usize::from((p - c[1]).norm() < (p - c[0]).norm());
        depth[i] = depth[i].max((p - c[i]).dot(&n[i]));
    }
    depth
}

impl OpenReport {
    /// The fraction of the input's length along its axis that a tube with
    /// a centreline `length` cm long keeps: that length over itself plus
    /// how far the removed part reached beyond each end.
    pub fn kept_length_fraction(&self, length: f64) -> f64 {
        let whole = length + self.removed_length_cm[0] + self.removed_length_cm[1];
        if whole > 0.0 {
            (length / whole).clamp(0.0, 1.0)
        } else {
            1.0
        }
    }
}

/// Make each end ring the boundary loop that holds it now (a later cut that
/// met a ragged rim may have split its edges), and close every other
/// boundary loop (a small hole, a loop pinched off a ring), which would
/// leave the wall open. Returns the loops closed and the faces added, or
/// the index of an end that no boundary loop holds any more.
fn settle_rings(s: &mut Surface, ends: &mut [TubeEnd]) -> Result<(usize, usize), usize> {
    let em = EdgeMap::build(&s.triangles);
    let mut loops = boundary_loops(&s.triangles);
    for (i, e) in ends.iter_mut().enumerate() {
        let ring: std::collections::HashSet<u32> = e.ring.iter().copied().collect();
        let best =
            (0..loops.len()).max_by_key(|&k| loops[k].iter().filter(|v| ring.contains(v)).count());
        let found = best.filter(|&k| loops[k].iter().any(|v| ring.contains(v)));
        let Some(k) = found else {
            // the two tube ends must have an opening; any further entry
            // is dropped by the caller
            if i < 2 {
                return Err(i);
            }
            continue;
        };
        let lp = loops.remove(k);
        if lp.len() != e.ring.len() || lp.iter().any(|v| !ring.contains(v)) {
            let kind = e.kind.clone();
            *e = ring_end(s, &lp, &kind);
        }
    }
    let (mut closed, mut added) = (0, 0);
    for lp in loops {
        if lp.len() < 3 {
            continue;
        }
        let g = crate::ops::untangle::group_next_to(s, &em, &lp);
        added += crate::ops::holes::fill_membrane(s, &lp, g, false);
        closed += 1;
    }
    Ok((closed, added))
}

/// Whether an end ring that strays far from a plane (more than a quarter of
/// its radius) is two flat arcs at an angle: the ring split at two of its
/// vertices into arcs of at least a quarter of it each, both within a
/// tenth of their extent from their own fitted plane (a cut's rim on a
/// segmentation is notched), the planes at least 20° apart. Returns the angle and the two arcs' centres.
fn two_flat_cuts(s: &Surface, e: &TubeEnd) -> Option<(f64, [f64; 3], [f64; 3])> {
    let n = e.ring.len();
    if n < 8 || e.planarity <= 0.25 * e.radius {
        return None;
    }
    let pts: Vec<Point3<f64>> = e.ring.iter().map(|&v| s.vertices[v as usize]).collect();
    let fit = |arc: &[Point3<f64>]| {
        let (c, nrm) = plane_fit(arc);
        let r = arc.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
        let off = arc
            .iter()
            .map(|p| (p - c).dot(&nrm).abs())
            .fold(0.0, f64::max);
        (c, nrm, off / r.max(1e-12))
    };
    let step = (n / 120).max(1);
    let mut best: Option<(f64, f64, [f64; 3], [f64; 3])> = None;
    for i in (0..n).step_by(step) {
        for j in (i + n / 4..=i + n - n / 4).step_by(step) {
            let a: Vec<Point3<f64>> = (i..=j).map(|k| pts[k % n]).collect();
            let b: Vec<Point3<f64>> = (j..=i + n).map(|k| pts[k % n]).collect();
            let ((ca, na, fa), (cb, nb, fb)) = (fit(&a), fit(&b));
            let worst = fa.max(fb);
            if worst > 0.1 {
                continue;
            }
            let angle = na.dot(&nb).abs().min(1.0).acos().to_degrees();
            if angle < 20.0 {
                continue;
            }
            if best.is_none_or(|b| worst < b.0) {
                best = Some((worst, angle, [ca.x, ca.y, ca.z], [cb.x, cb.y, cb.z]));
            }
        }
    }
    best.map(|(_, angle, a, b)| (angle, a, b))
}

/// The two loops farthest apart along the surface (by the geodesic
/// distance between their nearest vertices).
fn farthest_pair(s: &Surface, loops: &[Vec<u32>]) -> (usize, usize) {
    let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
    let ends: Vec<TubeEnd> = loops.iter().map(|l| ring_end(s, l, "opening")).collect();
    // two openings side by side (closer than their radius: the rims of one
    // end of a double wall) are never the tube's two ends, however far
    // apart the surface runs between them
    let apart = |i: usize, j: usize| {
        (Point3::from(ends[i].centre) - Point3::from(ends[j].centre)).norm()
            >= ends[i].radius.min(ends[j].radius)
    };
    let mut best = (0, 1, -1.0);
    let mut best_any = (0, 1, -1.0);
    for i in 0..loops.len() {
        let d = dijkstra(s, &nb, &loops[i]);
        for (j, lp) in loops.iter().enumerate().skip(i + 1) {
            let dij = lp
                .iter()
                .map(|&v| d[v as usize])
                .fold(f64::INFINITY, f64::min);
            if dij.is_finite() && dij > best_any.2 {
                best_any = (i, j, dij);
            }
            if dij.is_finite() && dij > best.2 && apart(i, j) {
                best = (i, j, dij);
            }
        }
    }
    if best.2 < 0.0 {
        best = best_any;
    }
    (best.0, best.1)
}

/// Boundary loops large enough to be tube ends.
fn tube_openings(s: &Surface, radius: f64, p: &OpenParams) -> Result<Vec<Vec<u32>>, OpenError> {
    let circumference = 2.0 * PI * radius;
    Ok(boundary_loops(&s.triangles)
        .into_iter()
        .filter(|lp| crate::ops::holes::loop_perimeter(s, lp) >= p.opening_fraction * circumference)
        .collect())
}

/// Split a double-walled sheet into its two walls and keep the one whose
/// rim is `keep`. The sheet runs from one rim along one wall to the far
/// end, folds, and comes back along the other wall to the other rim. The
/// fold is where the geodesic distances from the two rims are equal; a
/// plane fitted to it, moved back inside the tube past its deepest point,
/// cuts across both walls, which removes the fold and leaves two nested
/// tubes; the one holding `keep` stays, with a planar ring at the far end.
fn split_double_wall(s: &mut Surface, keep: &[u32], drop: &[u32]) -> Result<DoubleWall, OpenError> {
    let fail = |why: &str| OpenError::CutFailed {
        end: "far (double-walled)",
        why: why.to_string(),
    };
    let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
    let dk = dijkstra(s, &nb, keep);
    let dd = dijkstra(s, &nb, drop);
    let side = |v: usize| dk[v] < dd[v];
    let mut fold: Vec<u32> = Vec::new();
    for v in 0..s.vertices.len() {
        if dk[v].is_finite() && nb.of(v).iter().any(|&u| side(u as usize) != side(v)) {
            fold.push(v as u32);
        }
    }
    if fold.len() < 3 {
        return Err(fail("the two walls do not meet: no fold was found"));
    }
    // the segmentation's wall thickness: median distance from the kept
    // wall's vertices to the other wall's
    let other: Vec<[f64; 3]> = (0..s.vertices.len())
        .filter(|&v| dd[v].is_finite() && !side(v))
        .map(|v| [s.vertices[v].x, s.vertices[v].y, s.vertices[v].z])
        .collect();
    let mut gaps: Vec<f64> = Vec::new();
    if !other.is_empty() {
        let tree: kiddo::ImmutableKdTree<f64, 3> = kiddo::ImmutableKdTree::new_from_slice(&other);
        gaps = (0..s.vertices.len())
            .filter(|&v| dk[v].is_finite() && side(v))
            .map(|v| {
                let p = s.vertices[v];
                tree.nearest_one::<kiddo::SquaredEuclidean>(&[p.x, p.y, p.z])
                    .distance
                    .sqrt()
            })
            .collect();
        gaps.sort_by(f64::total_cmp);
    }
    let wall_gap_cm = gaps.get(gaps.len() / 2).copied().unwrap_or(0.0);
    // the input the kept wall stands for: its side of the fold
    let kept_wall_area_cm2: f64 = (0..s.triangles.len())
        .filter(|&f| s.triangles[f].iter().all(|&v| side(v as usize)))
        .map(|f| s.face_normal_scaled(f).norm() / 2.0)
        .sum();
    let pts: Vec<Point3<f64>> = fold.iter().map(|&v| s.vertices[v as usize]).collect();
    let (c, mut n) = plane_fit(&pts);
    if (s.centroid() - c).dot(&n) > 0.0 {
        n = -n;
    }
    // A segmentation's fold is seldom a clean ring (an oblique end, a wall
    // that thins there): a plane fitted to it can lie along the tube and cut
    // it lengthwise. The cut stands square to the tube's axis near the fold
    // instead: the centres of two bands of the kept wall, at one and two and
    // a half rim radii (along the wall) short of the fold.
    if let Some(axis) = axis_before_fold(s, &nb, &dk, &fold, keep, &side) {
        n = axis;
    }
    let (deepest, tip) = fold
        .iter()
        .map(|&v| ((s.vertices[v as usize] - c).dot(&n), v))
        .fold(
            (f64::INFINITY, fold[0]),
            |a, b| if b.0 < a.0 { b } else { a },
        );
    let tip = farthest_along(s, &fold, c, n).unwrap_or(tip);
    let spread = pts.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
    let clearance = (0.5 * s.mean_edge_length()).max(wall_gap_cm);
    let faces_before = s.triangles.len();
    plane_cut(
        s,
        c + n * (deepest - clearance),
        n,
        1.5 * spread,
        tip,
        "far (double-walled)",
        false,
    )?;
    // two nested tubes now: keep the one holding the kept rim
    let em = EdgeMap::build(&s.triangles);
    let (comp, _) = face_components(&em, s.triangles.len());
    let rim: std::collections::HashSet<u32> = keep.iter().copied().collect();
    let label = (0..s.triangles.len())
        .find(|&f| s.triangles[f].iter().any(|v| rim.contains(v)))
        .map(|f| comp[f])
        .ok_or_else(|| fail("the cut across the fold removed the kept rim"))?;
    let keep_face: Vec<bool> = comp.iter().map(|&c| c == label).collect();
    let kept = keep_face.iter().filter(|&&k| k).count();
    if drop.iter().any(|v| {
        s.triangles
            .iter()
            .zip(&keep_face)
            .any(|(t, &k)| k && t.contains(v))
    }) {
        return Err(fail(
            "the cut across the fold did not separate the two walls (they are joined elsewhere too)",
        ));
    }
    s.retain_faces(&keep_face);
    Ok(DoubleWall {
        kept: String::new(),
        rim_gap_cm: 0.0,
        wall_gap_cm,
        faces_dropped: faces_before - kept,
        kept_wall_area_cm2,
        separate: false,
    })
}

/// The kept wall's axis just before the fold of a double wall, pointing at
/// the fold: the direction from the centre of the band of the kept wall's
/// vertices at geodesic distance d − 2.5 r from its rim to that of the band
/// at d − r (d the fold's nearest distance, r the rim's radius), stood
/// square to the axis at the nearer band. Where the tube bends before its
/// fold, the axis there is the one the fold stands on: squared halfway
/// between the bands instead, a 115° bend of radius 2 r left the cut 0.76 cm
/// off the axis and 5.5 cm short of the fold (the bent double walls' test).
/// None when the wall is too short for both bands or a band has too few
/// vertices.
fn axis_before_fold(
    s: &Surface,
    nb: &VertexNeighbours,
    dk: &[f64],
    fold: &[u32],
    keep: &[u32],
    side: &dyn Fn(usize) -> bool,
) -> Option<Vector3<f64>> {
    let d_fold = fold
        .iter()
        .map(|&v| dk[v as usize])
        .filter(|d| d.is_finite())
        .fold(f64::INFINITY, f64::min);
    let rim: Vec<Point3<f64>> = keep.iter().map(|&v| s.vertices[v as usize]).collect();
    if rim.is_empty() || !d_fold.is_finite() {
        return None;
    }
    let rc =
        Point3::from(rim.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / rim.len() as f64);
    let r = rim.iter().map(|p| (p - rc).norm()).sum::<f64>() / rim.len() as f64;
    let w = s.mean_edge_length().max(0.1 * r);
    let band = |l: f64| -> Option<Point3<f64>> {
        if l <= w {
            return None;
        }
        let pts: Vec<Vector3<f64>> = (0..s.vertices.len())
            .filter(|&v| side(v) && (dk[v] - l).abs() < w && !nb.of(v).is_empty())
            .map(|v| s.vertices[v].coords)
            .collect();
        (pts.len() >= 6).then(|| {
            Point3::from(pts.iter().fold(Vector3::zeros(), |a, p| a + p) / pts.len() as f64)
        })
    };
    let (a, b) = (band(d_fold - r)?, band(d_fold - 2.5 * r)?);
    let n = (a - b).try_normalize(1e-12)?;
    // A band leans where the wall bends or stretches; the centres of two
    // plane sections either side stand the axis square, as for a level cut
    // (the nearest contour of a section is one wall's: both are round the
    // same axis).
    let (_, n) = square_to_axis(s, a, n, 0.5 * r);
    Some(n)
}

/// Stand a plane (c, n) square to the tube's axis: the centres of two
/// parallel sections `h` either side give the axis, and a few rounds of
/// that converge where the tube bends. Stops when a section is missing or
/// the two are not of the same tube (their axis more than 60° off).
fn square_to_axis(
    s: &Surface,
    mut c: Point3<f64>,
    mut n: Vector3<f64>,
    h: f64,
) -> (Point3<f64>, Vector3<f64>) {
    for _ in 0..4 {
        let (Some((a, _)), Some((b, _))) = (
            crate::cut::section_centre(s, c + n * h, n),
            crate::cut::section_centre(s, c - n * h, n),
        ) else {
            break;
        };
        let Some(axis) = (a - b).try_normalize(1e-12) else {
            break;
        };
        if axis.dot(&n) < 0.5 {
            break; // not the same tube either side
        }
        n = axis;
        c = nalgebra::center(&a, &b);
    }
    (c, n)
}

fn is_second_proximal(ends: &[TubeEnd; 2], p: &Proximal) -> bool {
    let (a, b) = (ends[0].centre, ends[1].centre);
    match p {
        Proximal::Min(k) => b[*k] < a[*k],
        Proximal::Max(k) => b[*k] > a[*k],
        Proximal::Near(q) => {
            let d = |c: [f64; 3]| (0..3).map(|i| (c[i] - q[i]).powi(2)).sum::<f64>();
            d(b) < d(a)
        }
    }
}

/// Centroid and principal directions of a point set, by increasing spread.
fn principal_axes(points: &[Point3<f64>]) -> (Point3<f64>, [Vector3<f64>; 3]) {
    let n = points.len().max(1) as f64;
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut m = Matrix3::zeros();
    for p in points {
        let d = p.coords - c;
        m += d * d.transpose();
    }
    let eig = SymmetricEigen::new(m);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let axis = |k: usize| eig.eigenvectors.column(order[k]).into_owned();
    (Point3::from(c), [axis(0), axis(1), axis(2)])
}

/// Fit a plane: centroid and the normal (least spread direction).
fn plane_fit(points: &[Point3<f64>]) -> (Point3<f64>, Vector3<f64>) {
    let (c, axes) = principal_axes(points);
    (c, axes[0])
}

/// Fit a line: centroid and the direction of most spread.
fn line_fit(points: &[Point3<f64>]) -> (Point3<f64>, Vector3<f64>) {
    let (c, axes) = principal_axes(points);
    (c, axes[2])
}

/// Describe an end ring; the normal points away from the tube's body.
fn ring_end(s: &Surface, ring: &[u32], kind: &str) -> TubeEnd {
    let pts: Vec<Point3<f64>> = ring.iter().map(|&v| s.vertices[v as usize]).collect();
    let (c, mut n) = plane_fit(&pts);
    // the tube's body lies on the other side: the wall next to the ring
    // tells which (the surface's centroid need not, on a bent tube)
    let on_ring: std::collections::HashSet<u32> = ring.iter().copied().collect();
    let mut side = 0.0;
    for t in &s.triangles {
        if t.iter().any(|v| on_ring.contains(v)) {
            for &v in t {
                if !on_ring.contains(&v) {
                    side += (s.vertices[v as usize] - c).dot(&n);
                }
            }
        }
    }
    if side == 0.0 {
        side = (s.centroid() - c).dot(&n);
    }
    if side > 0.0 {
        n = -n;
    }
    let radius = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / pts.len().max(1) as f64;
    let planarity = pts
        .iter()
        .map(|p| (p - c).dot(&n).abs())
        .fold(0.0, f64::max);
    TubeEnd {
        centre: [c.x, c.y, c.z],
        normal: [n.x, n.y, n.z],
        radius,
        planarity,
        kind: kind.to_string(),
        ring: ring.to_vec(),
    }
}

/// Geodesic (edge-path) distances from `seeds`.
fn dijkstra(s: &Surface, nb: &VertexNeighbours, seeds: &[u32]) -> Vec<f64> {
    let mut dist = vec![f64::INFINITY; s.vertices.len()];
    let mut heap = BinaryHeap::new();
    for &v in seeds {
        dist[v as usize] = 0.0;
        heap.push(Reverse((0u64, v)));
    }
    while let Some(Reverse((dbits, v))) = heap.pop() {
        let d = f64::from_bits(dbits);
        if d > dist[v as usize] {
            continue;
        }
        for &u in nb.of(v as usize) {
            let nd = d + (s.vertices[u as usize] - s.vertices[v as usize]).norm();
            if nd < dist[u as usize] {
                dist[u as usize] = nd;
                heap.push(Reverse((nd.to_bits(), u)));
            }
        }
    }
    dist
}

/// The vertex farthest (geodesically) from `seeds`, and its distance.
fn farthest(s: &Surface, seeds: &[u32]) -> (u32, f64) {
    let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
    let d = dijkstra(s, &nb, seeds);
    let mut best = (seeds.first().copied().unwrap_or(0), 0.0);
    for (v, &x) in d.iter().enumerate() {
        if x.is_finite() && x > best.1 && !nb.of(v).is_empty() {
            best = (v as u32, x);
        }
    }
    best
}

/// Cut off the cap around `tip`; returns the new ring and faces added.
///
/// The axis near the end comes from medial points: each wall vertex near
/// the end casts a ray along its inward normal; where the ray meets the
/// opposite wall squarely after about one diameter, the chord's midpoint
/// lies on the centreline. Cap faces' rays run along the tube and are
/// rejected. A line fitted to the medial points of the last two radii of
/// wall gives the axis; the outermost medial point marks where the wall
/// ends. With [`CapRule::Ring`] the cut is past the last section that is
/// still a ring of the tube; with [`CapRule::Medial`] (or where no section
/// narrows), `depth` radii inside that point.
fn cut_cap(
    s: &mut Surface,
    tip: u32,
    radius: f64,
    depth: f64,
    rule: CapRule,
    end: &'static str,
) -> Result<(Vec<u32>, usize), OpenError> {
    let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
    let dist = dijkstra(s, &nb, &[tip]);
    let no_ring = || OpenError::CutFailed {
        end,
        why: "no stretch of tube wall found next to the end".into(),
    };
    let normals = s.vertex_normals();
    let mesh =
        crate::mesh::parry_trimesh(&s.vertices, s.triangles.clone()).map_err(|_| no_ring())?;
    let eps = 1e-6 * radius;
    // (medial point, half chord = local radius)
    let mut medial: Vec<(Point3<f64>, f64)> = Vec::new();
    for v in 0..s.vertices.len() {
        if !(dist[v] < 5.0 * radius) || normals[v].norm() == 0.0 {
            continue;
        }
        let n = normals[v].normalize();
        let p = s.vertices[v];
        let dir = PVector::new(-n.x, -n.y, -n.z);
        let origin = PPoint::new(p.x, p.y, p.z) + dir * eps;
        if let Some(hit) =
            mesh.cast_local_ray_and_get_normal(&Ray::new(origin, dir), 4.0 * radius, false)
        {
            let t = hit.time_of_impact;
            let facing = hit.normal.dot(&dir).abs();
            // the tube may taper: accept chords from well below to well
            // above the mean diameter
            if t > 0.5 * radius && t < 4.0 * radius && facing > 0.8 {
                medial.push((p - n * (0.5 * t), 0.5 * t));
            }
        }
    }
    if medial.len() < 10 {
        return Err(no_ring());
    }
    // fit, then refit on the last two radii of wall
    let tipp = s.vertices[tip as usize];
    let mut pts: Vec<Point3<f64>> = medial.iter().map(|m| m.0).collect();
    let mut c = Point3::origin();
    let mut u = Vector3::x();
    let mut s_max = 0.0;
    let mut local = radius;
    for _ in 0..4 {
        let (cc, uu) = line_fit(&pts);
        c = cc;
        u = if (tipp - c).dot(&uu) < 0.0 { -uu } else { uu };
        s_max = medial
            .iter()
            .map(|m| (m.0 - c).dot(&u))
            .fold(f64::NEG_INFINITY, f64::max);
        let near: Vec<&(Point3<f64>, f64)> = medial
            .iter()
            .filter(|m| (m.0 - c).dot(&u) > s_max - 2.0 * local)
            .collect();
        if near.len() < 10 {
            break;
        }
        let mut half: Vec<f64> = near.iter().map(|m| m.1).collect();
        half.sort_by(f64::total_cmp);
        local = half[half.len() / 2];
        pts = near.iter().map(|m| m.0).collect();
    }
    // The cap is what lies beyond the last section that is a ring of the
    // tube: the cut is there, where a section first narrows below 0.8 of
    // the widest one from two radii inside (a bulbous end keeps its bulb).
    let mut first_error = None;
    if rule == CapRule::Ring {
        if let Some(at) = last_ring_section(s, &dist, 5.0 * radius, c, u, s_max, local) {
            let o = c + u * at;
            let n = u;
            // (the geodesic tip need not be the end's pole: the part cut
            // off is the end's outermost point's)
            let outer = (0..s.vertices.len())
                .filter(|&v| dist[v] < 5.0 * radius)
                .max_by(|&a, &b| {
                    (s.vertices[a] - o)
                        .dot(&n)
                        .total_cmp(&(s.vertices[b] - o).dot(&n))
                })
                .map_or(tip, |v| v as u32);
            let mut trial = s.clone();
            match plane_cut(&mut trial, o, n, 2.0 * local, outer, end, true) {
                Ok(r) => {
                    *s = trial;
                    return Ok(r);
                }
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
    }
    // A rounded or irregular end can defeat the first cut (it does not close
    // a ring, or leaves the cap joined to the tube): cut further in, up to
    // three times as deep, before giving up.
    for deeper in [1.0, 1.5, 2.0, 3.0] {
        let plane_point = c + u * (s_max - deeper * depth * local);
        if (tipp - plane_point).dot(&u) <= 0.0 {
            break;
        }
        match plane_cut(s, plane_point, u, 2.0 * local, tip, end, true) {
            Ok(r) => return Ok(r),
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    let e = first_error.unwrap_or_else(no_ring);
    Err(with_plane(e, c + u * (s_max - depth * local), u, tipp))
}

/// Where along the axis (c, u) the last section of the tube that is still
/// a ring lies, short of the tip: the sections from two radii inside
/// `s_max` towards the end, each the wall's vertices (within `near` of the
/// tip along the surface, within three radii of the axis) in a slab across
/// the axis, measured by their median distance from it; the last before
/// the first that is narrower than 0.8 of the widest so far. None when no
/// section narrows before the tip.
#[allow(clippy::too_many_arguments)]
fn last_ring_section(
    s: &Surface,
    dist: &[f64],
    near: f64,
    c: Point3<f64>,
    u: Vector3<f64>,
    s_max: f64,
    local: f64,
) -> Option<f64> {
    let h = (0.5 * s.mean_edge_length()).max(0.05 * local);
    let pts: Vec<(f64, f64)> = (0..s.vertices.len())
        .filter(|&v| dist[v] < near)
        .map(|v| {
            let q = s.vertices[v] - c;
            let along = q.dot(&u);
            (along, (q - u * along).norm())
        })
        .filter(|&(_, r)| r < 3.0 * local)
        .collect();
    // (the end's outermost point: the tip found need not be its pole)
    let s_tip = pts.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    let mut at = s_max - 2.0 * local;
    let mut widest: f64 = 0.0;
    let mut last = None;
    while at < s_tip - h {
        let mut rs: Vec<f64> = pts
            .iter()
            .filter(|p| (p.0 - at).abs() < h)
            .map(|p| p.1)
            .collect();
        if rs.len() >= 6 {
            let mid = rs.len() / 2;
            let r = *rs.select_nth_unstable_by(mid, f64::total_cmp).1;
            if r < 0.8 * widest {
                return last;
            }
            widest = widest.max(r);
            last = Some(at);
        }
        at += h;
    }
    None
}

/// Cut off the cap around `tip` by the geodesic distance from it, for ends
/// the medial rays of [`cut_cap`] cannot read (a pouch, a stubby or flattened
/// end, a tube pressed against its neighbours).
///
/// Far enough from the tip, the bands of equal geodesic distance are the
/// tube's cross-sections: their centroids run down the axis and their mean
/// distance from the centroid is the local radius r(L). The cap ends where a
/// band's distance from the tip exceeds 1.6 r(L) (past a hemispherical
/// cap's equator, π/2 r); the cut is `depth` radii further in, but never
/// past 45 % of the way to the other end (`other`, or the farthest point),
/// with the plane fitted to that band (normal along the axis). An end whose
/// bands never get that far from the tip is a pouch (a bowl widening from
/// its tip), cut where a band is half as wide as at 45 % of the way; the
/// last value returned says so.
fn level_cut(
    s: &mut Surface,
    tip: u32,
    depth: f64,
    other: Option<&[u32]>,
    end: &'static str,
) -> Result<(Vec<u32>, usize, bool), OpenError> {
    let fail = |why: String| OpenError::CutFailed { end, why };
    let bands = Bands::new(s, tip, other)
        .ok_or_else(|| fail("the end's tip is not joined to the rest of the tube".into()))?;
    let reach = bands.reach;
    let band = |l: f64| bands.band(s, l);
    let step = bands.step();
    let wall = bands.wall(s);
    // Where no band reaches 1.6 of its radius from the tip within 45 % of
    // the way, the end is a pouch: the surface keeps widening from its tip
    // like a bowl (a caecum), and there is no tube wall past a cap to find.
    // Every section of a bowl is a ring, so only its bottom is cap: the cut
    // is where a band is first half as wide as the band at 45 % of the way.
    let pouch = wall.is_none();
    let target = match wall {
        Some((l_wall, r_wall)) => (l_wall + depth * r_wall).min(0.45 * reach),
        None => {
            let top = band(0.45 * reach).map(|b| b.1).unwrap_or(0.0);
            let mut l = step;
            loop {
                if l >= 0.45 * reach {
                    break 0.45 * reach;
                }
                if band(l).is_some_and(|b| b.1 >= 0.5 * top) {
                    break l;
                }
                l += step;
            }
        }
    };
    let tipp = s.vertices[tip as usize];
    let mut first_error = None;
    for f in [1.0, 0.8, 1.25, 0.6] {
        let Some((c, r, pts)) = band(target * f) else {
            continue;
        };
        let (_, n) = plane_fit(&pts);
        let n = if (tipp - c).dot(&n) < 0.0 { -n } else { n };
        // A band is a cross-section of a straight tube, but leans where the
        // tube bends (the inner side is shorter): sections half a radius
        // either side stand the plane square to the axis.
        let (c, n) = square_to_axis(s, c, n, 0.5 * r);
        let mut trial = s.clone();
        match plane_cut(&mut trial, c, n, 2.0 * r, tip, end, true) {
            Ok((ring, added)) => {
                *s = trial;
                return Ok((ring, added, pouch));
            }
            Err(e) => {
                first_error.get_or_insert(with_plane(e, c, n, tipp));
            }
        }
    }
    Err(first_error
        .unwrap_or_else(|| fail("no cross-section of the tube found near the end".into())))
}

/// The bands of equal geodesic distance from an end's tip, out to `reach`
/// (the other end, or the farthest point).
struct Bands {
    nb: VertexNeighbours,
    dist: Vec<f64>,
    reach: f64,
    edge: f64,
}

impl Bands {
    /// None when the tip is joined to nothing.
    fn new(s: &Surface, tip: u32, other: Option<&[u32]>) -> Option<Bands> {
        let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
        let dist = dijkstra(s, &nb, &[tip]);
        let reach = match other {
            Some(ring) => ring
                .iter()
                .map(|&v| dist[v as usize])
                .fold(f64::INFINITY, f64::min),
            None => dist
                .iter()
                .copied()
                .filter(|x| x.is_finite())
                .fold(0.0, f64::max),
        };
        (reach.is_finite() && reach > 0.0).then(|| Bands {
            nb,
            dist,
            reach,
            edge: s.mean_edge_length(),
        })
    }
    fn step(&self) -> f64 {
        self.edge.max(0.01 * self.reach)
    }
    /// The band of vertices at distance `l` from the tip: centroid, mean
    /// radius, points.
    fn band(&self, s: &Surface, l: f64) -> Option<(Point3<f64>, f64, Vec<Point3<f64>>)> {
        let w = self.edge.max(0.02 * self.reach);
        let pts: Vec<Point3<f64>> = (0..s.vertices.len())
            .filter(|&v| (self.dist[v] - l).abs() < w && !self.nb.of(v).is_empty())
            .map(|v| s.vertices[v])
            .collect();
        if pts.len() < 6 {
            return None;
        }
        let c =
            Point3::from(pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / pts.len() as f64);
        let r = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / pts.len() as f64;
        Some((c, r, pts))
    }
    /// Where the cap gives way to the tube's wall: the first band farther
    /// from the tip than 1.6 times its radius (past a hemisphere's equator,
    /// π/2 r), within 45 % of the way; its distance and radius. None for a
    /// pouch, which widens from its tip all that way.
    fn wall(&self, s: &Surface) -> Option<(f64, f64)> {
        let step = self.step();
        let mut l = step;
        while l < 0.45 * self.reach {
            if let Some((_, r, _)) = self.band(s, l) {
                if l >= 1.6 * r {
                    return Some((l, r));
                }
            }
            l += step;
        }
        None
    }
}

/// Whether the closed end round `tip` is a pouch (see [`Bands::wall`]).
fn is_pouch(s: &Surface, tip: u32, other: Option<&[u32]>) -> bool {
    Bands::new(s, tip, other).is_some_and(|b| b.wall(s).is_none())
}

/// Add to a failed end cut the plane it tried, as a ready `--set` line, and
/// where the end's tip is, so that a user can adjust it.
fn with_plane(e: OpenError, o: Point3<f64>, n: Vector3<f64>, tip: Point3<f64>) -> OpenError {
    match e {
        OpenError::CutFailed { end, why } => OpenError::CutFailed {
            end,
            why: format!(
                "{why}; the end's tip is at ({:.2}, {:.2}, {:.2}) cm and the plane tried was \
                 `--set 'open.cut_planes=[[{:.2},{:.2},{:.2},{:.3},{:.3},{:.3}]]'` (move its point along the normal, \
                 towards the tip to cut less)",
                tip.x, tip.y, tip.z, o.x, o.y, o.z, n.x, n.y, n.z
            ),
        },
        other => other,
    }
}

/// An opening whose ring strays more than this × its radius from a plane is
/// squared off.
const RAGGED: f64 = 0.05;

/// Dihedral angle above which an edge is a crease (a cap's rim).
const CREASE_DEG: f64 = 40.0;
/// Faces within this angle of their neighbour belong to the same flat patch.
const FLAT_DEG: f64 = 3.0;

/// Flat patches bounded all round by creases, large enough to close a tube
/// (area ≥ π(r/3)²), largest first.
fn flat_caps(s: &Surface, radius: f64) -> Vec<Vec<usize>> {
    let em = EdgeMap::build(&s.triangles);
    let nf = s.triangles.len();
    let normals: Vec<Vector3<f64>> = (0..nf)
        .map(|f| {
            let n = s.face_normal_scaled(f);
            if n.norm() > 0.0 {
                n.normalize()
            } else {
                n
            }
        })
        .collect();
    let flat = FLAT_DEG.to_radians().cos();
    let crease = CREASE_DEG.to_radians().cos();
    let mut patch = vec![u32::MAX; nf];
    let mut patches: Vec<Vec<usize>> = Vec::new();
    for f0 in 0..nf {
        if patch[f0] != u32::MAX {
            continue;
        }
        let id = patches.len() as u32;
        let mut faces = vec![f0];
        patch[f0] = id;
        let mut i = 0;
        while i < faces.len() {
            let f = faces[i];
            i += 1;
            for k in 0..3 {
                let e = em.edge_of[3 * f + k] as usize;
                let hs = em.half_edges(e);
                if hs.len() != 2 {
                    continue;
                }
                for &h in hs {
                    let g = (h / 3) as usize;
                    if patch[g] == u32::MAX && normals[f].dot(&normals[g]) > flat {
                        patch[g] = id;
                        faces.push(g);
                    }
                }
            }
        }
        patches.push(faces);
    }
    let min_area = PI * (radius / 3.0).powi(2);
    let mut caps: Vec<(f64, Vec<usize>)> = patches
        .into_iter()
        .filter(|faces| faces.len() >= 3)
        .filter_map(|faces| {
            let area: f64 = faces.iter().map(|&f| s.face_area(f)).sum();
            if area < min_area {
                return None;
            }
            // every edge leaving the patch must be a crease
            let id = patch[faces[0]];
            for &f in &faces {
                for k in 0..3 {
                    let e = em.edge_of[3 * f + k] as usize;
                    let hs = em.half_edges(e);
                    if hs.len() != 2 {
                        return None; // touches a boundary: not a cap
                    }
                    for &h in hs {
                        let g = (h / 3) as usize;
                        if patch[g] != id && normals[f].dot(&normals[g]) > crease {
                            return None;
                        }
                    }
                }
            }
            Some((area, faces))
        })
        .collect();
    caps.sort_by(|a, b| b.0.total_cmp(&a.0));
    caps.into_iter().map(|(_, f)| f).collect()
}

/// Split the faces near the axis that cross the plane (point `o`, normal
/// `n`), then remove the part on the tip's side. Vertex indices of the
/// remaining surface are kept (removed vertices become unused).
/// The vertex of `verts` farthest along `n` from `c` (a cut's tip).
fn farthest_along(s: &Surface, verts: &[u32], c: Point3<f64>, n: Vector3<f64>) -> Option<u32> {
    verts.iter().copied().max_by(|&a, &b| {
        (s.vertices[a as usize] - c)
            .dot(&n)
            .total_cmp(&(s.vertices[b as usize] - c).dot(&n))
    })
}

/// How deep (along `n` from `c`, negative = inside) the deepest vertex of
/// a flange face reaches: a face on the ring whose normal is within
/// FLANGE_DEG of the ring's axis. None when the ring has no flange.
fn flange_depth(s: &Surface, ring: &[u32], c: Point3<f64>, n: Vector3<f64>) -> Option<f64> {
    let on_ring: std::collections::HashSet<u32> = ring.iter().copied().collect();
    let cos = FLANGE_DEG.to_radians().cos();
    s.triangles
        .iter()
        .enumerate()
        .filter(|(_, t)| t.iter().any(|v| on_ring.contains(v)))
        .filter(|(f, _)| {
            let fn_ = s.face_normal_scaled(*f);
            fn_.norm() > 0.0 && fn_.normalize().dot(&n).abs() > cos
        })
        .map(|(_, t)| {
            t.iter()
                .map(|&v| (s.vertices[v as usize] - c).dot(&n))
                .fold(f64::INFINITY, f64::min)
        })
        .reduce(f64::min)
}

/// Wall faces on an end ring tilted less than this from the ring's plane
/// make a flange.
const FLANGE_DEG: f64 = 35.0;

pub(crate) fn plane_cut(
    s: &mut Surface,
    o: Point3<f64>,
    n: Vector3<f64>,
    region: f64,
    tip: u32,
    end: &'static str,
    one_piece: bool,
) -> Result<(Vec<u32>, usize), OpenError> {
    // A cross-section far from round (a flattened or pouched tube) reaches
    // past the first region; widen it until the cut closes, up to 4 times.
    let mut first_error = None;
    for grow in [1.0, 1.5, 2.25, 3.0, 4.0] {
        let mut trial = s.clone();
        match crate::ops::cut::plane_cut_within(&mut trial, o, n, grow * region, tip, end, &|_| {
            true
        }) {
            Ok(r) if !one_piece || cut_kept_the_tube(&trial, &r.0) => {
                *s = trial;
                return Ok(r);
            }
            Ok(_) => {
                first_error.get_or_insert(OpenError::CutFailed {
                    end,
                    why: "the cut also crossed another part of the tube and cut it apart".into(),
                });
            }
            Err(e) => {
                first_error.get_or_insert(e.into());
            }
        }
    }
    // Where the cap stays joined to the tube beside the plane (the tube
    // bends back through it, or the end is a pouch wider than the region),
    // cut along the one contour round the axis instead: on a tube's surface
    // that always separates the end.
    let mut trial = s.clone();
    if let Ok((ring, added)) = crate::cut::contour_cut(&mut trial, o, n, tip) {
        let ring = crate::ops::cut::merge_short_ring_edges(&mut trial, ring);
        *s = trial;
        return Ok((ring, added));
    }
    Err(first_error.unwrap_or(OpenError::CutFailed {
        end,
        why: "no cut closed".into(),
    }))
}

/// Whether a cut left the tube in one piece: the faces off the piece that
/// holds the new ring are at most a tenth of the surface (a flat scrap is
/// dropped later; a band taken out of another limb of the tube, which cuts
/// the tube in two, is not a cut of this end).
fn cut_kept_the_tube(s: &Surface, ring: &[u32]) -> bool {
    let em = EdgeMap::build(&s.triangles);
    let (comp, nc) = face_components(&em, s.triangles.len());
    if nc < 2 {
        return true;
    }
    let Some(&r0) = ring.first() else {
        return false;
    };
    let Some(main) = (0..s.triangles.len()).find(|&f| s.triangles[f].contains(&r0)) else {
        return false;
    };
    let off = comp.iter().filter(|&&c| c != comp[main]).count();
    off * 10 <= s.triangles.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::{generate, SampleParams, Shape};

    fn check_open(s: &Surface, r: &OpenReport) {
        let loops = boundary_loops(&s.triangles);
        assert_eq!(loops.len(), 2);
        let em = EdgeMap::build(&s.triangles);
        assert_eq!(em.non_manifold_edge_count(), 0);
        assert!(em.is_consistently_oriented_with(&s.triangles));
        for e in [&r.inlet, &r.outlet] {
            assert!(e.planarity < 1e-6 * e.radius.max(1.0), "{e:?}");
        }
        check_rings(s, r);
    }

    /// Each end ring is one whole boundary loop of the surface.
    fn check_rings(s: &Surface, r: &OpenReport) {
        let loops = boundary_loops(&s.triangles);
        for e in [&r.inlet, &r.outlet] {
            let mut ring = e.ring.clone();
            ring.sort_unstable();
            assert!(
                loops.iter().any(|l| {
                    let mut l = l.clone();
                    l.sort_unstable();
                    l == ring
                }),
                "the {} ring is not a boundary loop",
                e.kind
            );
        }
    }

    /// Bulge the flat end discs of a capped sample into domes of height
    /// `h`·r, so that the ends are rounded and no flat cap exists.
    fn domed(sample: &crate::samples::Sample, h: f64) -> Surface {
        let mut s = sample.surface.clone();
        let r = sample.params.radius;
        let len = sample.centreline.length();
        for (at, sign) in [(0.0, -1.0), (len, 1.0)] {
            let (c, t) = sample.centreline.eval(at);
            for p in s.vertices.iter_mut() {
                let q = *p - c;
                if q.dot(&t).abs() < 1e-9 {
                    let rho = q.norm() / r;
                    if rho < 1.0 - 1e-9 {
                        *p += t * (sign * h * r * (1.0 - rho * rho));
                    }
                }
            }
        }
        s
    }

    #[test]
    fn flat_caps_are_removed_leaving_the_rim() {
        for &shape in Shape::ALL {
            let p = shape.defaults();
            let sample = generate(&p).unwrap();
            let mut s = sample.surface.clone();
            let r = open(&mut s, &OpenParams::default()).unwrap();
            check_open(&s, &r);
            for e in [&r.inlet, &r.outlet] {
                assert_eq!(e.kind, "cap");
                assert!((e.radius / p.radius - 1.0).abs() < 0.01, "{shape:?} {e:?}");
                let c = Point3::from(e.centre);
                assert!(sample.centreline.distance(&c) < 1e-6, "{shape:?}");
            }
            // exactly the two discs went: an open grid tube is left
            let side = 2 * s.vertices.len() - r.inlet.ring.len() - r.outlet.ring.len();
            assert_eq!(s.triangles.len(), side, "{shape:?}");
            // the flat caps are lids, not input the tube could keep: the
            // input's area is the side's, and all of it is kept
            let whole = sample.surface.area();
            let discs = 2.0 * std::f64::consts::PI * p.radius * p.radius;
            assert!(
                (r.input_area_cm2 - (whole - discs)).abs() < 0.01 * discs,
                "{shape:?}: input {} cm², side {}",
                r.input_area_cm2,
                whole - discs
            );
            assert!((r.input_area_cm2 - s.area()).abs() < 1e-9 * whole);
            assert!(r.kept_area_fraction > 1.0 - 1e-9, "{shape:?}");
        }
    }

    #[test]
    fn rounded_ends_are_cut_square_one_radius_inside() {
        for &shape in Shape::ALL {
            let p = shape.defaults();
            let sample = generate(&p).unwrap();
            let mut s = domed(&sample, 0.6);
            let medial = OpenParams {
                cap_rule: CapRule::Medial,
                ..OpenParams::default()
            };
            let r = open(&mut s, &medial).unwrap();
            check_open(&s, &r);
            for e in [&r.inlet, &r.outlet] {
                assert_eq!(e.kind, "cap");
                assert!((e.radius / p.radius - 1.0).abs() < 0.03, "{shape:?} {e:?}");
                // the ring centre is on the centreline
                let c = Point3::from(e.centre);
                assert!(
                    sample.centreline.distance(&c) < 0.05 * p.radius,
                    "{shape:?}"
                );
            }
            if shape == Shape::Colon {
                // cap (0.6 r) plus one radius removed at each end
                let inlet = Point3::from(r.inlet.centre);
                let outlet = Point3::from(r.outlet.centre);
                let kept = (outlet - inlet).norm();
                let want = p.length - 2.0 * p.radius;
                assert!(
                    (kept - want).abs() < 0.2 * p.radius,
                    "kept {kept} expected {want}"
                );
                assert!(inlet.x < outlet.x, "auto proximal is min-x");
                assert!((Vector3::from(r.inlet.normal) + Vector3::x()).norm() < 1e-3);
            }
        }
    }

    /// The ring rule keeps the tube up to its last ring-shaped section:
    /// on a dome 0.6 r tall (a paraboloid, x = 0.6 r (1 − ρ²) past the
    /// rim), the section is 0.8 r wide 0.216 r past the rim, and the cut
    /// is there, square to the axis, on every sample shape.
    #[test]
    fn rounded_ends_are_cut_past_their_last_ring_shaped_section() {
        for &shape in Shape::ALL {
            let p = shape.defaults();
            let sample = generate(&p).unwrap();
            let mut s = domed(&sample, 0.6);
            let r = open(&mut s, &OpenParams::default()).unwrap();
            check_open(&s, &r);
            let len = sample.centreline.length();
            for e in [&r.inlet, &r.outlet] {
                // the centreline end it belongs to (auto proximal is min-x)
                let near = |at: f64| (sample.centreline.eval(at).0 - Point3::from(e.centre)).norm();
                let at = if near(0.0) < near(len) { 0.0 } else { len };
                assert_eq!(e.kind, "cap", "{shape:?}");
                // (the last section at least 0.8 of the widest, to a slab's
                // width; a leaning cut's ring is an ellipse)
                let w = e.radius / p.radius;
                assert!((0.7..0.95).contains(&w), "{shape:?} {w}");
                // on the axis beyond the tube's end, into the dome: 0.216 r
                let c = Point3::from(e.centre);
                let (end, t_end) = sample.centreline.eval(at);
                let q = c - end;
                let off = (q - t_end * q.dot(&t_end)).norm();
                // (on a bent tube the axis fitted to the last two radii of
                // medial points, the medial rule's too, leans off the end's
                // tangent: the C-loop's turns 40° over them, and its cut
                // leans 23°, its ring 0.2 r off the axis)
                assert!(off < 0.3 * p.radius, "{shape:?} {off}");
                let lean = Vector3::from(e.normal).dot(&t_end).abs();
                assert!(lean > 0.9, "{shape:?} {lean} {e:?}");
                let past = q.dot(&t_end) * if at == 0.0 { -1.0 } else { 1.0 };
                assert!(
                    (0.05..0.26).contains(&(past / p.radius)),
                    "{shape:?} at {at}: {} r past the rim; {e:?}",
                    past / p.radius
                );
            }
        }
    }

    #[test]
    fn the_geodesic_bands_cut_a_rounded_end_square_to_the_axis() {
        for &shape in Shape::ALL {
            let p = shape.defaults();
            let sample = generate(&p).unwrap();
            let r = p.radius;
            let mut s = domed(&sample, 1.0);
            let len = sample.centreline.length();
            let (c_end, t_end) = sample.centreline.eval(len);
            let pole = c_end + t_end * r;
            let tip = (0..s.vertices.len() as u32)
                .min_by(|&a, &b| {
                    (s.vertices[a as usize] - pole)
                        .norm()
                        .total_cmp(&(s.vertices[b as usize] - pole).norm())
                })
                .unwrap();
            let (ring, _, pouch) = level_cut(&mut s, tip, 1.0, None, "second").expect("cut");
            assert!(!pouch, "{shape:?}: a domed tube's end is no pouch");
            let e = ring_end(&s, &ring, "cap");
            let c = Point3::from(e.centre);
            let (at, off) = sample.centreline.project(&c);
            let (_, t) = sample.centreline.eval(at);
            assert!(off < 0.05 * r, "{shape:?}: ring centre {off} off the axis");
            assert!((e.radius / r - 1.0).abs() < 0.05, "{shape:?}: {e:?}");
            assert!(e.planarity < 1e-9, "{shape:?}");
            assert!(
                Vector3::from(e.normal).dot(&t).abs() > 0.996,
                "{shape:?}: normal {:?} against the axis {t:?}",
                e.normal
            );
            // inside the dome's base, by about the cap's rule (1.6 r from the
            // tip, then one radius; Dijkstra's paths run a little long)
            let inside = len - at;
            assert!(
                inside > 0.3 * r && inside < 2.0 * r,
                "{shape:?}: cut {inside} inside the end"
            );
        }
    }

    #[test]
    fn ragged_openings_are_squared_off() {
        let p = SampleParams {
            capped: false,
            length: 12.0,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        // a ragged first end: its ring vertices jitter along the axis
        let mut rng = fastrand::Rng::with_seed(3);
        for v in s.vertices.iter_mut() {
            if v.x == 0.0 {
                v.x += 0.4 * rng.f64();
            }
        }
        let r = open(&mut s, &OpenParams::default()).unwrap();
        check_open(&s, &r);
        assert_eq!(r.inlet.kind, "squared");
        assert_eq!(r.outlet.kind, "opening");
        assert!(
            (r.inlet.radius / p.radius - 1.0).abs() < 0.01,
            "{:?}",
            r.inlet
        );
        assert!(
            r.inlet.centre[0] > 0.4 && r.inlet.centre[0] < 0.6,
            "{:?}",
            r.inlet.centre
        );
        assert!((Vector3::from(r.inlet.normal) + Vector3::x()).norm() < 0.05);
    }

    #[test]
    fn a_flange_in_the_end_plane_is_cut_away() {
        let p = SampleParams {
            capped: false,
            length: 12.0,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        // an annular lip in the plane x = 12 around the outlet ring, as a
        // cut along the wall leaves: the ring's wall faces lie in its plane
        let ring = boundary_loops(&s.triangles)
            .into_iter()
            .find(|l| s.vertices[l[0] as usize].x > 6.0)
            .unwrap();
        let first = s.vertices.len() as u32;
        for &v in &ring {
            let q = s.vertices[v as usize];
            let rad = Vector3::new(0.0, q.y, q.z).normalize();
            s.vertices.push(q + rad * 0.4);
        }
        let n = ring.len();
        for i in 0..n {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            let (c, d) = (first + i as u32, first + ((i + 1) % n) as u32);
            // the ring runs with its faces; the lip's faces continue them
            s.triangles.push([b, a, c]);
            s.triangles.push([b, c, d]);
            s.face_group.push(0);
            s.face_group.push(0);
        }
        assert!(EdgeMap::build(&s.triangles).is_consistently_oriented_with(&s.triangles));
        let r = open(&mut s, &OpenParams::default()).unwrap();
        check_open(&s, &r);
        // the outlet ring is back on the tube, a little inside x = 12
        assert!(
            (r.outlet.radius / p.radius - 1.0).abs() < 0.01,
            "{:?}",
            r.outlet
        );
        assert!(
            r.outlet.centre[0] < 12.0 && r.outlet.centre[0] > 11.0,
            "{:?}",
            r.outlet.centre
        );
        assert!(s
            .vertices
            .iter()
            .all(|q| (q.y * q.y + q.z * q.z).sqrt() < p.radius + 1e-6));
    }

    #[test]
    fn explicit_cut_planes_come_first() {
        let p = SampleParams {
            length: 20.0,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        let params = OpenParams {
            cut_planes: vec![
                ([3.0, 0.0, 0.0], [-1.0, 0.0, 0.0]),
                ([15.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
            ],
            ..Default::default()
        };
        let r = open(&mut s, &params).unwrap();
        check_open(&s, &r);
        assert_eq!(r.inlet.kind, "opening");
        assert!((r.inlet.centre[0] - 3.0).abs() < 1e-9 && (r.outlet.centre[0] - 15.0).abs() < 1e-9);
        assert!((r.inlet.radius / p.radius - 1.0).abs() < 0.01);
    }

    #[test]
    fn open_samples_pass_through() {
        let p = SampleParams {
            capped: false,
            ..Shape::ULoop.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        let n = s.triangles.len();
        let r = open(&mut s, &OpenParams::default()).unwrap();
        assert_eq!(s.triangles.len(), n);
        assert_eq!(r.inlet.kind, "opening");
        check_open(&s, &r);
    }

    /// A side opening (a branch's stump) on an open tube: the ends are the
    /// two openings farthest apart; the side one is capped and reported.
    #[test]
    fn a_third_opening_off_the_main_tube_is_capped() {
        let p = SampleParams {
            capped: false,
            ..Shape::Colon.defaults()
        };
        let sample = generate(&p).unwrap();
        let mut s = sample.surface.clone();
        let len = sample.centreline.length();
        let (c, t) = sample.centreline.eval(0.4 * len);
        let side = c + crate::curve::any_normal(&t) * p.radius;
        let keep: Vec<bool> = (0..s.triangles.len())
            .map(|f| {
                let [a, b, d] = s.triangle_points(f);
                let g = Point3::from((a.coords + b.coords + d.coords) / 3.0);
                (g - side).norm() > 0.8 * p.radius
            })
            .collect();
        s.retain_faces(&keep);
        assert_eq!(boundary_loops(&s.triangles).len(), 3);
        let r = open(&mut s, &OpenParams::default()).unwrap();
        check_open(&s, &r);
        assert_eq!(r.capped.len(), 1, "{:?}", r.capped);
        assert!((Point3::from(r.capped[0].centre) - side).norm() < 0.3 * p.radius);
        for (e, at) in [(&r.inlet, 0.0), (&r.outlet, len)] {
            let (c, _) = sample.centreline.eval(at);
            assert!((Point3::from(e.centre) - c).norm() < 1e-6, "{e:?}");
        }
        // the membrane spans the hole: the surface stays consistently oriented and closed
        // there (check_open), and no vertex leaves the tube's neighbourhood
        for v in &s.vertices {
            assert!(sample.centreline.distance(v) < 1.01 * p.radius);
        }
    }

    /// Unit sphere: an octahedron subdivided `levels` times, projected.
    fn sphere(levels: usize) -> Surface {
        let mut v = vec![
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(-1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(0.0, -1.0, 0.0),
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(0.0, 0.0, -1.0),
        ];
        let mut t: Vec<[u32; 3]> = vec![
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        for _ in 0..levels {
            let mut mid = std::collections::HashMap::new();
            let mut next = Vec::new();
            let mut m = |a: u32, b: u32, v: &mut Vec<Point3<f64>>| {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    v.push(Point3::from(
                        (v[a as usize].coords + v[b as usize].coords).normalize(),
                    ));
                    (v.len() - 1) as u32
                })
            };
            for [a, b, c] in t {
                let (ab, bc, ca) = (m(a, b, &mut v), m(b, c, &mut v), m(c, a, &mut v));
                next.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
            }
            t = next;
        }
        Surface::new(v, t)
    }

    #[test]
    fn a_sphere_has_no_tube_ends() {
        let mut s = sphere(4);
        assert!(s.signed_volume() > 0.0);
        let r = open(&mut s, &OpenParams::default());
        assert!(matches!(r, Err(OpenError::NoTubeEnds { .. })), "{r:?}");
        // a flat sheet neither
        let mut sheet = Surface::new(
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(1.0, 1.0, 0.0),
            ],
            vec![[0, 1, 2], [1, 3, 2]],
        );
        let r = open(&mut sheet, &OpenParams::default());
        assert!(matches!(r, Err(OpenError::NoTubeEnds { .. })), "{r:?}");
    }

    /// A closed segment with a segmentation's slits: a pinhole (one face
    /// missing), and a slit of two vertices (a face missing next to one
    /// whose orientation is turned, so that the boundary breaks into
    /// chains). They are closed, and the segment is opened at its two
    /// capped ends as if it had none. (They were read as openings, none as
    /// large as the tube: "no tube-like ends".)
    #[test]
    fn slits_in_a_closed_segment_are_closed_before_the_ends_are_found() {
        let p = Shape::Colon.defaults();
        let sample = generate(&SampleParams { length: 12.0, ..p }).unwrap();
        let mut s = domed(&sample, 1.0);
        assert!(boundary_loops(&s.triangles).is_empty());
        let em = EdgeMap::build(&s.triangles);
        // two faces near the middle, far apart round the tube
        let mid = |f: usize| {
            let c = s.triangle_points(f);
            ((c[0].coords + c[1].coords + c[2].coords) / 3.0).x
        };
        let mut near: Vec<usize> = (0..s.triangles.len())
            .filter(|&f| (mid(f) - 0.5 * sample.centreline.length()).abs() < 0.3)
            .collect();
        near.sort();
        let (a, b) = (near[0], near[near.len() / 2]);
        // b's neighbour across its first edge has its orientation turned
        let e = em.edge_of[3 * b] as usize;
        let g = em
            .half_edges(e)
            .iter()
            .map(|&h| (h / 3) as usize)
            .find(|&f| f != b)
            .unwrap();
        s.triangles[g].swap(0, 1);
        let keep: Vec<bool> = (0..s.triangles.len()).map(|f| f != a && f != b).collect();
        s.retain_faces(&keep);
        let loops = boundary_loops(&s.triangles);
        assert!(loops.iter().any(|l| l.len() < 3), "{loops:?}");
        let r2 = open(&mut s, &OpenParams::default()).expect("open");
        assert!(r2.defects_closed >= 2, "{r2:?}");
        assert_eq!(r2.inlet.kind, "cap");
        assert_eq!(r2.outlet.kind, "cap");
        check_open(&s, &r2);
    }

    /// A bowl, the class of a caecum: open at z = 0 with radius 2.5, it
    /// narrows as a paraboloid to its bottom at z = −4. Every section of it
    /// is a ring; only the bottom is cap, and the tube keeps the rest. (The
    /// rule for capped tubes found no wall and cut 45 % of the way up.)
    #[test]
    fn a_bowl_is_cut_open_near_its_bottom_as_a_pouch() {
        let (rim, depth) = (2.5, 4.0);
        let profile: Vec<(f64, f64)> = (0..=40)
            .map(|i| {
                let z = -depth * i as f64 / 40.0;
                (rim * ((z + depth) / depth).sqrt(), z)
            })
            .filter(|&(r, _)| r > 0.05)
            .collect();
        // the profile descends in z: flipped, the faces point outwards
        let mut s = crate::samples::revolve_z(&profile, 48, Some(-depth), true);
        let area = s.area();
        let r = open(&mut s, &OpenParams::default()).expect("open");
        check_rings(&s, &r);
        let (rim_end, bottom) = if r.inlet.kind == "opening" {
            (&r.inlet, &r.outlet)
        } else {
            (&r.outlet, &r.inlet)
        };
        assert_eq!(rim_end.kind, "opening", "{r:?}");
        assert_eq!(bottom.kind, "pouch", "{r:?}");
        // half as wide as 45 % of the way up, about a quarter down to the
        // bottom; square to the axis
        assert!(
            bottom.centre[2] < -0.5 * depth && bottom.centre[2] > -0.95 * depth,
            "cut at z = {}",
            bottom.centre[2]
        );
        assert!(Vector3::from(bottom.normal).dot(&Vector3::z()).abs() > 0.99);
        assert!(r.kept_area_fraction > 0.85, "{}", r.kept_area_fraction);
        assert!((s.area() / area - r.kept_area_fraction).abs() < 1e-9);
        // what the bottom end took away along the axis
        let i = usize::from(bottom.kind == r.outlet.kind);
        let beyond = depth + bottom.centre[2];
        assert!(
            (r.removed_length_cm[i] - beyond).abs() < 0.05 * depth,
            "{:?} against {beyond}",
            r.removed_length_cm
        );
        assert!(
            r.removed_length_cm[1 - i] < 1e-9,
            "{:?}",
            r.removed_length_cm
        );
        let length = (Point3::from(r.inlet.centre) - Point3::from(r.outlet.centre)).norm();
        let kept = r.kept_length_fraction(length);
        assert!((kept - length / depth).abs() < 0.05, "{kept}");
    }

    /// A double-walled tube as a surface of revolution about z: an inner
    /// wall of radius `r1` from z = 0 to `len`, a half-torus fold at the far
    /// end, and an outer wall of radius `r2` back to z = 0. Both rims lie
    /// at z = 0; the normals point out of the wall material.
    fn folded_tube(r1: f64, r2: f64, len: f64) -> Surface {
        let mut profile: Vec<(f64, f64)> = Vec::new();
        let h = 0.1;
        let n_len = (len / h).round() as usize;
        for i in 0..n_len {
            profile.push((r1, len * i as f64 / n_len as f64));
        }
        let (rc, a) = (0.5 * (r1 + r2), 0.5 * (r2 - r1));
        let n_fold = 8;
        for i in 0..=n_fold {
            let phi = PI * i as f64 / n_fold as f64;
            profile.push((rc - a * phi.cos(), len + a * phi.sin()));
        }
        for i in (0..n_len).rev() {
            profile.push((r2, len * i as f64 / n_len as f64));
        }
        // inner wall faces the axis, outer wall faces away: the material
        // lies between them
        crate::samples::revolve_z(&profile, 48, None, true)
    }

    /// Bend every point past z = `z0` round an arc of radius `big_r`
    /// towards +x (the tube's axis, x = y = 0, becomes the arc).
    fn bend_past(s: &mut Surface, z0: f64, big_r: f64) {
        for q in &mut s.vertices {
            if q.z > z0 {
                let phi = (q.z - z0) / big_r;
                let rr = big_r - q.x;
                q.x = big_r - rr * phi.cos();
                q.z = z0 + rr * phi.sin();
            }
        }
    }

    #[test]
    fn a_double_wall_that_bends_before_its_fold_is_cut_square_across_the_bend() {
        // the far part of the double wall bent round arcs of radius 2 to 6
        // wall radii, by up to 180°, as a segmentation that ends in a
        // flexure: the kept (outer) wall is cut square to its axis, near
        // the fold, and nothing of the other wall or the fold is left
        let (r1, r2, len) = (1.0, 1.2, 10.0);
        for big_r in [6.0, 4.0, 3.0, 2.5, 2.0] {
            for bend_len in [2.0, 4.0, 6.0, 8.0] {
                let theta = bend_len / big_r;
                if theta > PI {
                    continue;
                }
                let z0 = len - bend_len;
                let mut s = folded_tube(r1, r2, len);
                bend_past(&mut s, z0, big_r);
                // distance from the bent axis, and the arc length there
                let axis = |q: &Point3<f64>| -> (f64, f64) {
                    let (dx, dz) = (big_r - q.x, q.z - z0);
                    let phi = dz.atan2(dx);
                    if q.z <= z0 || phi < 0.0 {
                        ((q.x * q.x + q.y * q.y).sqrt(), q.z)
                    } else {
                        let rho = (dx * dx + dz * dz).sqrt();
                        (((rho - big_r).powi(2) + q.y * q.y).sqrt(), z0 + big_r * phi)
                    }
                };
                let p = OpenParams {
                    proximal: Proximal::Min(2),
                    ..Default::default()
                };
                let what = format!("R {big_r}, {:.0}°", theta.to_degrees());
                let r = open(&mut s, &p).unwrap_or_else(|e| panic!("{what}: {e}"));
                check_open(&s, &r);
                assert_eq!(
                    r.double_wall.as_ref().map(|d| d.kept.as_str()),
                    Some("outer")
                );
                let worst = s
                    .vertices
                    .iter()
                    .map(|q| (axis(q).0 - r2).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst < 0.02,
                    "{what}: a vertex {worst} cm off the outer wall"
                );
                let fold = [&r.inlet, &r.outlet]
                    .into_iter()
                    .find(|e| e.kind == "fold")
                    .expect("one end is the cut across the fold");
                let (off, arc) = axis(&Point3::from(fold.centre));
                assert!(
                    off < 0.3 * r2,
                    "{what}: the cut's centre is {off:.3} cm off the axis"
                );
                assert!(
                    arc > len - 3.0 * r2,
                    "{what}: the cut is at {arc:.2} cm along the axis, more than 3 radii short of the fold at {len}"
                );
                assert!(
                    r.kept_area_fraction > 0.65,
                    "{what}: {}",
                    r.kept_area_fraction
                );
            }
        }
    }

    #[test]
    fn a_double_wall_with_an_oblique_fold_is_cut_square_to_its_axis() {
        // the far end sheared to 50° from square (the axis stays z: each
        // section's centre keeps its height), as a segmentation's oblique
        // end; a plane fitted to the fold lies at 50° to the axis
        let (r1, r2, len, k) = (1.0, 1.2, 10.0, 1.2);
        let mut s = folded_tube(r1, r2, len);
        for q in &mut s.vertices {
            let ramp = ((q.z - (len - 4.0)) / 4.0).clamp(0.0, 1.0);
            q.z += k * q.x * ramp;
        }
        let p = OpenParams {
            proximal: Proximal::Min(2),
            ..Default::default()
        };
        let r = open(&mut s, &p).unwrap();
        check_open(&s, &r);
        assert!(r.double_wall.is_some());
        let fold_end = [&r.inlet, &r.outlet]
            .into_iter()
            .find(|e| e.kind == "fold")
            .expect("one end is the cut across the fold");
        let tilt = fold_end.normal[2].abs().acos().to_degrees();
        assert!(
            tilt < 5.0,
            "the cut leans {tilt:.1}° from square: {fold_end:?}"
        );
        // it is made near the fold's lowest part (the inner wall ends at
        // z = 8.8 where the shear lowers it most), not along the tube
        assert!(
            fold_end.centre[2] > 7.5 && fold_end.centre[2] < 8.8,
            "{fold_end:?}"
        );
        assert!(r.kept_area_fraction > 0.75, "{}", r.kept_area_fraction);
    }

    #[test]
    fn a_double_wall_whose_fold_has_a_hole_is_split_as_a_double_wall() {
        // three openings: the two rims side by side at z = 0 and a hole
        // through the fold (a quarter of its circumference)
        let (r1, r2, len) = (1.0, 1.2, 10.0);
        let mut s = folded_tube(r1, r2, len);
        let m = 48;
        let n_len = (len / 0.1f64).round() as usize;
        let fold_strips = (n_len..n_len + 8).collect::<Vec<_>>();
        let keep: Vec<bool> = (0..s.triangles.len())
            .map(|f| {
                let (strip, j) = (f / (2 * m), (f % (2 * m)) / 2);
                !(fold_strips.contains(&strip) && j < 14)
            })
            .collect();
        s.retain_faces(&keep);
        assert_eq!(boundary_loops(&s.triangles).len(), 3);
        let p = OpenParams {
            proximal: Proximal::Min(2),
            ..Default::default()
        };
        let r = open(&mut s, &p).unwrap();
        check_open(&s, &r);
        assert!(r.capped.is_empty(), "{:?}", r.capped);
        let dw = r.double_wall.as_ref().expect("split as a double wall");
        assert!((dw.wall_gap_cm - (r2 - r1)).abs() < 0.02, "{dw:?}");
        // the outer wall is kept, cut square across below the fold
        for q in &s.vertices {
            let rho = (q.x * q.x + q.y * q.y).sqrt();
            assert!((rho - r2).abs() < 2e-3, "{q:?}");
        }
        assert_eq!(r.outlet.kind, "fold");
        assert!(
            r.outlet.centre[2] < len && r.outlet.centre[2] > len - 1.5 * r2,
            "{:?}",
            r.outlet
        );
    }

    /// The outer wall of a flexure cut by two planes that cross inside the
    /// tube: the part of a cylinder (radius 3, along z) between the planes
    /// z = ±k (x − x0), x > x0. Its one boundary is two flat arcs.
    fn wedge(k: f64, x0: f64) -> Surface {
        let r = 3.0;
        let th0 = (x0 / r).acos();
        let (m, n) = (40usize, 16usize);
        let mut vertices = Vec::new();
        for i in 1..m {
            let th = -th0 + 2.0 * th0 * i as f64 / m as f64;
            let (x, y) = (r * th.cos(), r * th.sin());
            for j in 0..=n {
                let z = (2.0 * j as f64 / n as f64 - 1.0) * k * (x - x0);
                vertices.push(Point3::new(x, y, z));
            }
        }
        let apex = |sgn: f64| Point3::new(x0, sgn * r * th0.sin(), 0.0);
        vertices.push(apex(-1.0));
        vertices.push(apex(1.0));
        let (a0, a1) = ((vertices.len() - 2) as u32, (vertices.len() - 1) as u32);
        let id = |i: usize, j: usize| ((i - 1) * (n + 1) + j) as u32;
        let mut triangles = Vec::new();
        for i in 1..m - 1 {
            for j in 0..n {
                triangles.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                triangles.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        for j in 0..n {
            triangles.push([a0, id(1, j), id(1, j + 1)]);
            triangles.push([a1, id(m - 1, j + 1), id(m - 1, j)]);
        }
        let face_group = vec![0; triangles.len()];
        Surface {
            vertices,
            triangles,
            face_group,
            groups: vec!["wall".into()],
        }
    }

    #[test]
    fn a_wedge_whose_two_cuts_meet_inside_the_tube_is_refused_as_one() {
        let mut s = wedge(1.0, -2.4);
        assert_eq!(boundary_loops(&s.triangles).len(), 1);
        match open(&mut s, &OpenParams::default()) {
            Err(OpenError::Wedge { angle_deg, .. }) => {
                assert!((angle_deg - 90.0).abs() < 3.0, "{angle_deg}")
            }
            other => panic!("expected a wedge, got {other:?}"),
        }
    }

    #[test]
    fn end_rings_follow_split_edges_and_other_loops_are_closed() {
        // an open tube; split one edge of the z = 0 ring (as a cut that
        // meets the ring does) and punch a small hole in the middle
        let profile: Vec<(f64, f64)> = (0..=40).map(|i| (1.0, 0.25 * i as f64)).collect();
        let mut s = crate::samples::revolve_z(&profile, 24, None, false);
        let loops = boundary_loops(&s.triangles);
        let mut ends: Vec<TubeEnd> = loops.iter().map(|l| ring_end(&s, l, "opening")).collect();
        let bottom = ends.iter().position(|e| e.centre[2].abs() < 1e-9).unwrap();
        let (a, b) = (ends[bottom].ring[0], ends[bottom].ring[1]);
        let f = s
            .triangles
            .iter()
            .position(|t| t.contains(&a) && t.contains(&b))
            .unwrap();
        let t = s.triangles[f];
        let c = *t.iter().find(|&&v| v != a && v != b).unwrap();
        let mid =
            Point3::from((s.vertices[a as usize].coords + s.vertices[b as usize].coords) / 2.0);
        s.vertices.push(mid);
        let m = (s.vertices.len() - 1) as u32;
        // keep the face's orientation: replace it by two halves
        let k = (0..3).find(|&k| t[k] == c).unwrap();
        let (p, q) = (t[(k + 1) % 3], t[(k + 2) % 3]);
        s.triangles[f] = [c, p, m];
        s.triangles.push([c, m, q]);
        s.face_group.push(s.face_group[f]);
        // a hole: drop the two faces of one quad half way up
        let mid_face = 20 * 48;
        let keep: Vec<bool> = (0..s.triangles.len())
            .map(|g| g != mid_face && g != mid_face + 1)
            .collect();
        s.retain_faces(&keep);
        assert_eq!(boundary_loops(&s.triangles).len(), 3);
        let (closed, added) = settle_rings(&mut s, &mut ends).expect("both ends have openings");
        assert_eq!(closed, 1);
        assert!(added >= 2);
        assert!(
            ends[bottom].ring.contains(&m),
            "the ring takes the new vertex"
        );
        assert_eq!(ends[bottom].ring.len(), 25);
        let r = OpenReport {
            inlet: ends[0].clone(),
            outlet: ends[1].clone(),
            tube_radius_cm: 1.0,
            faces_removed: 0,
            faces_added: added,
            double_wall: None,
            capped: Vec::new(),
            holes_closed: closed,
            defects_closed: 0,
            input_area_cm2: 0.0,
            kept_area_fraction: 1.0,
            removed_length_cm: [0.0; 2],
        };
        assert_eq!(boundary_loops(&s.triangles).len(), 2);
        check_rings(&s, &r);
        let em = EdgeMap::build(&s.triangles);
        assert_eq!(em.non_manifold_edge_count(), 0);
        assert!(em.is_consistently_oriented_with(&s.triangles));
    }

    #[test]
    fn double_walled_tube_keeps_the_chosen_wall_cut_square_across_the_fold() {
        let (r1, r2, len) = (1.0, 1.2, 10.0);
        for (policy, radius) in [(DoubleWallPolicy::Inner, r1), (DoubleWallPolicy::Outer, r2)] {
            let mut s = folded_tube(r1, r2, len);
            let p = OpenParams {
                double_wall: policy,
                proximal: Proximal::Min(2),
                ..Default::default()
            };
            let r = open(&mut s, &p).unwrap();
            check_open(&s, &r);
            let dw = r.double_wall.as_ref().unwrap();
            assert!((dw.wall_gap_cm - (r2 - r1)).abs() < 0.02, "{dw:?}");
            assert!(dw.rim_gap_cm < 1e-9, "{dw:?}");
            // every vertex left is on the kept wall
            for q in &s.vertices {
                let rho = (q.x * q.x + q.y * q.y).sqrt();
                assert!(
                    (rho - radius).abs() < 1e-6 * radius + 2e-3,
                    "{policy:?} {q:?}"
                );
            }
            // inlet = the rim at z = 0, outlet = the cut across the fold
            assert!(r.inlet.centre[2].abs() < 1e-9);
            assert_eq!(r.inlet.kind, "opening");
            assert_eq!(r.outlet.kind, "fold");
            assert!(r.inlet.normal[2] < -0.999);
            assert!(r.outlet.normal[2] > 0.999, "{:?}", r.outlet);
            let z = r.outlet.centre[2];
            assert!(z < len && z > len - 2.0 * radius, "outlet at z = {z}");
            for e in [&r.inlet, &r.outlet] {
                assert!((e.radius - radius).abs() < 0.01 * radius, "{e:?}");
            }
        }
        let mut s = folded_tube(r1, r2, len);
        let p = OpenParams {
            double_wall: DoubleWallPolicy::Refuse,
            ..Default::default()
        };
        assert!(matches!(
            open(&mut s, &p),
            Err(OpenError::DoubleWalled { .. })
        ));
    }
}
