//! repair: turn a raw segmentation surface into a clean, consistently and
//! outward oriented surface that is watertight except for the tube's own
//! openings.
//!
//! Steps, in order (each counted in [`RepairReport`]):
//! 1. weld vertices closer than `weld_tolerance` × mean edge length;
//! 2. drop faces with repeated corners, collapse zero-area slivers, drop
//!    duplicate faces;
//! 3. keep the largest edge-connected component (by area), report the rest;
//! 4. orient consistently, report non-manifold edges and conflicts;
//! 5. fill holes whose perimeter is small against the tube's circumference
//!    (openings of the tube itself are left alone);
//! 6. point the faces outward (signed volume with the openings closed);
//! 7. Taubin λ|μ smoothing with the boundary held fixed.

mod faces;
mod orient;
mod smooth;
mod weld;

// the surface operations repair shares with the other stages
pub use crate::ops::holes;
pub use crate::ops::untangle::{group_next_to, separate_fused, untangle, Separated};

pub use crate::ops::remesh::{remesh, remesh_with_progress, RemeshReport};
pub use holes::loop_perimeter;
pub use orient::closed_signed_volume;
pub use smooth::taubin;
pub use weld::weld_map;

use crate::measure::estimate_tube_radius;
use crate::mesh::Surface;
use crate::topology::{boundary_loops, face_components, EdgeMap};
use nalgebra::{Point3, Vector3};
use parry3d_f64::math::{Point as PPoint, Vector as PVector};
use parry3d_f64::query::{PointQuery, Ray, RayCast};
use parry3d_f64::shape::TriMesh;

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Repair switches (`[repair]`, read as they are: one form from
/// `templates/defaults.toml` to the stage); see that file for their
/// documentation.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RepairParams {
    /// Weld tolerance relative to the mean edge length (0: exact only).
    pub weld_tolerance: f64,
    /// Keep only the largest component.
    pub keep_largest: bool,
    /// Stop when the kept component (with its other wall) is less than this
    /// fraction of the surface's area.
    pub min_kept_area: f64,
    pub fill_holes: bool,
    /// Loops with at most this many edges may be filled.
    pub max_hole_edges: usize,
    /// A loop whose perimeter reaches this fraction of the tube's
    /// circumference is a tube opening, never filled.
    pub opening_fraction: f64,
    pub smooth_iterations: usize,
    pub smooth_lambda: f64,
    pub smooth_mu: f64,
    /// Remesh to this edge length, cm (0: keep the triangulation).
    pub target_edge_length: f64,
    pub remesh_iterations: usize,
    /// Edges whose faces meet at more than this angle are features that
    /// smoothing keeps (180: none).
    #[serde(rename = "feature_angle")]
    pub feature_angle_deg: f64,
}

impl Default for RepairParams {
    fn default() -> Self {
        RepairParams {
            weld_tolerance: 1e-3,
            keep_largest: true,
            min_kept_area: 0.65,
            fill_holes: true,
            max_hole_edges: 200,
            opening_fraction: 0.5,
            smooth_iterations: 10,
            smooth_lambda: 0.5,
            smooth_mu: -0.53,
            target_edge_length: 0.0,
            remesh_iterations: 5,
            feature_angle_deg: 40.0,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RepairError {
    #[error("`{name}` = {value} is out of range: {why}")]
    BadParameter {
        name: &'static str,
        value: f64,
        why: &'static str,
    },
    #[error(
        "nothing is left of the surface after removing {removed} degenerate and duplicate faces"
    )]
    NothingLeft { removed: usize },
    #[error(
        "`repair.target_edge_length` = {target} cm would make about {triangles:.0} triangles \
         (limit 20 million); use a longer edge"
    )]
    RemeshTooFine { target: f64, triangles: f64 },
    #[error(
        "the surface is {pieces} separate pieces, and the largest (with its inner wall, if it has \
         one) is {kept_pct:.0} % of their area ({kept:.1} of {total:.1} cm²): a case built from it \
         would model a part of the input; export one segment per file (or pick one with `--part` \
         from a multi-part file), or build from the largest with `--set repair.min_kept_area={accept:.2}`"
    )]
    MostDropped {
        pieces: usize,
        kept: f64,
        total: f64,
        kept_pct: f64,
        accept: f64,
    },
}

/// A component that was dropped.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DroppedComponent {
    pub faces: usize,
    pub area_cm2: f64,
}

/// The other wall of a double-walled segmentation given as two separate
/// surfaces: a dropped component that lies inside the kept one (most of
/// its vertices enclosed by it) and is a large part of its area (at least
/// [`OTHER_WALL_AREA`] of it), as an atlas's organ is modelled with its
/// inner and outer wall. The kept component is then the outer wall.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct OtherWall {
    pub faces: usize,
    pub area_cm2: f64,
    /// Median distance from the kept component's vertices to it: the wall
    /// thickness the segmentation has.
    pub wall_gap_cm: f64,
    /// Area of the kept component (the outer wall), cm².
    pub kept_area_cm2: f64,
}

/// A component nested in the kept one is its other wall when its area is at
/// least this fraction of the kept one's (an inner wall is a little smaller
/// than the outer; debris in the lumen is far smaller).
pub const OTHER_WALL_AREA: f64 = 0.4;

/// The share of rays from a component that must leave the kept surface an
/// odd number of times for it to lie inside that surface: 0.6 (a small
/// appendix's inner wall, whose outer wall is open at its base, has 0.77;
/// a tube beside the kept one, 0).
pub const ENCLOSED: f64 = 0.6;

/// Fused loops are pulled apart by at most this fraction of the tube's
/// radius: more is not a touching contact but a segmentation that merged
/// two loops, which is refused.
pub const SEPARATE_MAX: f64 = 0.25;

/// Edges with more than two faces are mended when there are at most this
/// many (a segmentation's few spots); more are left and reported.
pub const MAX_MENDED_EDGES: usize = 100;

/// A boundary loop after repair.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LoopInfo {
    pub edges: usize,
    pub perimeter_cm: f64,
    /// "opening" (left for the open stage), "filled", or "left-open" (a hole
    /// too large to fill by the parameters).
    pub kind: &'static str,
}

/// Counts of everything repair changed, written as `repair_report.json`.
#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct RepairReport {
    pub input_vertices: usize,
    pub input_triangles: usize,
    pub weld_tolerance_cm: f64,
    pub welded_vertices: usize,
    pub degenerate_faces_removed: usize,
    pub slivers_collapsed: usize,
    pub duplicate_faces_removed: usize,
    /// Faces dropped at edges with more than two (see
    /// [`faces::non_manifold_extras`]).
    pub non_manifold_faces_removed: usize,
    pub components: usize,
    pub dropped_components: Vec<DroppedComponent>,
    /// Set when a dropped component is the kept one's other wall.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub other_wall: Option<OtherWall>,
    pub non_manifold_edges: usize,
    pub orientation_conflicts: usize,
    pub orientation_patches: usize,
    pub faces_flipped: usize,
    pub flipped_to_outward: bool,
    pub tube_radius_cm: Option<f64>,
    pub holes_filled: usize,
    pub hole_faces_added: usize,
    pub loops: Vec<LoopInfo>,
    pub unused_vertices_removed: usize,
    pub smoothing_iterations: usize,
    /// Sharp edges held fixed while smoothing.
    pub feature_edges: usize,
    pub max_smoothing_displacement_cm: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub remesh: Option<RemeshReport>,
    pub output_vertices: usize,
    pub output_triangles: usize,
    pub boundary_edges: usize,
    pub watertight: bool,
    /// Pairs of triangles that cross each other (counted up to 1000): the
    /// surface passes through itself there, and no wall can be built on it.
    pub self_intersections: usize,
    /// Crossing pairs that were local folds (the two triangles a few edges
    /// apart) and were smoothed out.
    pub local_folds_untangled: usize,
    /// Edges where the surface turns back on itself (> 125°: faces almost
    /// back to back, a fin or a crumple); offsetting a wall from them folds
    /// it. (Cutting crumples out and filling them, or moving fin tips to
    /// their neighbours' average, was tried: on the real colon the fills
    /// crossed neighbouring folds, and on the dirty duodenum both flattened
    /// the fold that joins its two walls.)
    pub fin_edges: usize,
    /// Where the first fin edge is, cm.
    pub fin_at: Option<[f64; 3]>,
    /// Where the first one is, cm.
    pub self_intersection_at: Option<[f64; 3]>,
    /// Parts of the tube that passed through each other over small patches
    /// (fused loops), pulled apart (see [`separate_fused`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fused_separated: Option<Separated>,
    pub signed_volume_cm3: f64,
}

fn check(p: &RepairParams) -> Result<(), RepairError> {
    let bad = |name, value, why| Err(RepairError::BadParameter { name, value, why });
    if !(p.weld_tolerance >= 0.0 && p.weld_tolerance < 0.5) {
        return bad(
            "repair.weld_tolerance",
            p.weld_tolerance,
            "must be in [0, 0.5)",
        );
    }
    if !(0.0..=1.0).contains(&p.min_kept_area) {
        return bad("repair.min_kept_area", p.min_kept_area, "must be in [0, 1]");
    }
    if !(p.opening_fraction > 0.0 && p.opening_fraction.is_finite()) {
        return bad(
            "repair.opening_fraction",
            p.opening_fraction,
            "must be positive",
        );
    }
    if !(p.smooth_lambda > 0.0 && p.smooth_lambda < 1.0) {
        return bad("repair.smooth_lambda", p.smooth_lambda, "must be in (0, 1)");
    }
    if !(p.smooth_mu < -p.smooth_lambda && p.smooth_mu > -1.0) {
        return bad(
            "repair.smooth_mu",
            p.smooth_mu,
            "must be in (-1, -smooth_lambda) so that smoothing does not shrink the tube",
        );
    }
    if !(p.target_edge_length >= 0.0 && p.target_edge_length.is_finite()) {
        return bad(
            "repair.target_edge_length",
            p.target_edge_length,
            "must be 0 (keep the triangulation) or a positive length in cm",
        );
    }
    Ok(())
}

/// Repair `s` in place.
pub fn repair(s: &mut Surface, p: &RepairParams) -> Result<RepairReport, RepairError> {
    repair_with_progress(s, p, &crate::progress::NoProgress)
}

/// [`repair`], reporting progress.
/// Step 1: vertices closer than `weld_tolerance` of the mean edge become
/// one. The mean edge length.
fn weld(s: &mut Surface, p: &RepairParams, r: &mut RepairReport) -> f64 {
    let mean_edge = s.mean_edge_length();
    let tol = p.weld_tolerance * mean_edge;
    r.weld_tolerance_cm = tol;
    let (map, merged) = weld_map(&s.vertices, tol);
    r.welded_vertices = merged;
    if merged > 0 {
        for t in &mut s.triangles {
            for v in t.iter_mut() {
                *v = map[*v as usize];
            }
        }
    }
    mean_edge
}

/// Step 2: faces with a repeated vertex, slivers (their shortest edge
/// collapsed), duplicates, and the extra faces of a few non-manifold edges
/// go. An error when nothing is left.
fn drop_degenerate(
    s: &mut Surface,
    mean_edge: f64,
    r: &mut RepairReport,
) -> Result<(), RepairError> {
    let area_eps = 1e-12 * mean_edge * mean_edge;
    for _ in 0..8 {
        let rep = faces::repeated_vertex_faces(s);
        let n_rep = rep.iter().filter(|&&d| d).count();
        if n_rep > 0 {
            let keep: Vec<bool> = rep.iter().map(|d| !d).collect();
            s.retain_faces(&keep);
            r.degenerate_faces_removed += n_rep;
        }
        let slivers = faces::zero_area_faces(s, area_eps);
        if slivers.is_empty() {
            break;
        }
        // collapse the shortest edge of each sliver onto its lower vertex
        let mut map: Vec<u32> = (0..s.vertices.len() as u32).collect();
        for (_, [a, b]) in &slivers {
            let (ra, rb) = (resolve(&map, *a), resolve(&map, *b));
            if ra != rb {
                let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                map[hi as usize] = lo;
                r.slivers_collapsed += 1;
            }
        }
        for t in &mut s.triangles {
            for v in t.iter_mut() {
                *v = resolve(&map, *v);
            }
        }
    }
    let dup = faces::duplicate_faces(s);
    let n_dup = dup.iter().filter(|&&d| d).count();
    if n_dup > 0 {
        let keep: Vec<bool> = dup.iter().map(|d| !d).collect();
        s.retain_faces(&keep);
        r.duplicate_faces_removed = n_dup;
    }
    // a few edges with more than two faces (a flap, a fin): the pair that
    // continues the surface stays, the holes left are filled below
    if let Some(extra) = faces::non_manifold_extras(s, MAX_MENDED_EDGES) {
        let n = extra.iter().filter(|&&d| d).count();
        if n > 0 {
            let keep: Vec<bool> = extra.iter().map(|d| !d).collect();
            s.retain_faces(&keep);
            r.non_manifold_faces_removed = n;
        }
    }
    if s.triangles.is_empty() {
        return Err(RepairError::NothingLeft {
            removed: r.degenerate_faces_removed + r.duplicate_faces_removed,
        });
    }
    Ok(())
}

/// Step 3: the surface's components; with `keep_largest`, the largest by
/// area is kept (with a separate other wall, where there is one), and an
/// error when that is less than `min_kept_area` of the whole.
fn keep_largest(
    s: &mut Surface,
    p: &RepairParams,
    r: &mut RepairReport,
) -> Result<(), RepairError> {
    let em = EdgeMap::build(&s.triangles);
    let (comp, n_comp) = face_components(&em, s.triangles.len());
    r.components = n_comp;
    if n_comp > 1 && p.keep_largest {
        let mut area = vec![0.0; n_comp];
        let mut count = vec![0usize; n_comp];
        for f in 0..s.triangles.len() {
            area[comp[f] as usize] += s.face_area(f);
            count[comp[f] as usize] += 1;
        }
        let main = (0..n_comp)
            .max_by(|&a, &b| area[a].total_cmp(&area[b]).then(b.cmp(&a)))
            .unwrap_or(0);
        let mut dropped: Vec<DroppedComponent> = (0..n_comp)
            .filter(|&c| c != main)
            .map(|c| DroppedComponent {
                faces: count[c],
                area_cm2: area[c],
            })
            .collect();
        dropped.sort_by(|a, b| b.area_cm2.total_cmp(&a.area_cm2));
        r.dropped_components = dropped;
        r.other_wall = other_wall(s, &comp, main, &area, &count);
        // a case built from one of several pieces models part of the input
        let total: f64 = area.iter().sum();
        let kept = area[main] + r.other_wall.as_ref().map_or(0.0, |w| w.area_cm2);
        if total > 0.0 && kept < p.min_kept_area * total {
            return Err(RepairError::MostDropped {
                pieces: n_comp,
                kept,
                total,
                kept_pct: 100.0 * kept / total,
                accept: ((kept / total - 0.005) * 100.0).floor().max(0.0) / 100.0,
            });
        }
        let keep: Vec<bool> = comp.iter().map(|&c| c as usize == main).collect();
        s.retain_faces(&keep);
    }
    Ok(())
}

/// Step 5: each boundary loop is a tube opening (its perimeter at least
/// `opening_fraction` of the tube's circumference), a hole filled, or a
/// hole left open. The tube's radius, and the loops left open.
fn fill_holes(
    s: &mut Surface,
    p: &RepairParams,
    r: &mut RepairReport,
) -> (Option<f64>, Vec<Vec<u32>>) {
    let radius = estimate_tube_radius(s, 2000);
    r.tube_radius_cm = radius;
    let loops = boundary_loops(&s.triangles);
    let circumference = radius.map(|x| 2.0 * PI * x).unwrap_or(f64::INFINITY);
    let mut open_loops = Vec::new();
    let em = EdgeMap::build(&s.triangles);
    for lp in &loops {
        let per = loop_perimeter(s, lp);
        let opening = per >= p.opening_fraction * circumference;
        let kind = if opening {
            "opening"
        } else if p.fill_holes && lp.len() <= p.max_hole_edges {
            "filled"
        } else {
            "left-open"
        };
        if kind == "filled" {
            let group = group_next_to(s, &em, lp);
            r.hole_faces_added += holes::fill(s, lp, group);
            r.holes_filled += 1;
        } else {
            open_loops.push(lp.clone());
        }
        r.loops.push(LoopInfo {
            edges: lp.len(),
            perimeter_cm: per,
            kind,
        });
    }
    (radius, open_loops)
}

/// Step 7: Taubin smoothing; the boundary and sharp creases (the rims of
/// flat caps) are held fixed so that smoothing does not round them off.
fn smooth_holding_features(
    s: &mut Surface,
    p: &RepairParams,
    r: &mut RepairReport,
    progress: &dyn crate::progress::Progress,
) {
    let mut fixed = vec![false; s.vertices.len()];
    let em = EdgeMap::build(&s.triangles);
    let crease_cos = p.feature_angle_deg.to_radians().cos();
    for e in 0..em.len() {
        let hs = em.half_edges(e);
        let sharp = hs.len() != 2 || {
            let (a, b) = (
                s.face_normal_scaled((hs[0] / 3) as usize),
                s.face_normal_scaled((hs[1] / 3) as usize),
            );
            a.norm() > 0.0 && b.norm() > 0.0 && a.normalize().dot(&b.normalize()) < crease_cos
        };
        if sharp {
            r.feature_edges += (hs.len() == 2) as usize;
            for &v in &em.edges[e] {
                fixed[v as usize] = true;
            }
        }
    }
    let before = s.vertices.clone();
    smooth::taubin(
        &mut s.vertices,
        &s.triangles,
        &fixed,
        p.smooth_iterations,
        p.smooth_lambda,
        p.smooth_mu,
        progress,
    );
    r.smoothing_iterations = p.smooth_iterations;
    r.max_smoothing_displacement_cm = before
        .iter()
        .zip(&s.vertices)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
}

pub fn repair_with_progress(
    s: &mut Surface,
    p: &RepairParams,
    progress: &dyn crate::progress::Progress,
) -> Result<RepairReport, RepairError> {
    check(p)?;
    progress.step("welding", 0, 1);
    let mut r = RepairReport {
        input_vertices: s.vertices.len(),
        input_triangles: s.triangles.len(),
        ..Default::default()
    };

    // 1. weld
    let mean_edge = weld(s, p, &mut r);

    // 2. degenerate faces, slivers, duplicates
    progress.step("degenerate faces", 0, 1);
    drop_degenerate(s, mean_edge, &mut r)?;

    // 3. components
    progress.step("components and orientation", 0, 1);
    keep_largest(s, p, &mut r)?;

    // 4. orientation
    let em = EdgeMap::build(&s.triangles);
    r.non_manifold_edges = em.non_manifold_edge_count();
    let o = orient::make_consistent(s);
    r.orientation_conflicts = o.conflicts;
    r.orientation_patches = o.patches;
    r.faces_flipped = o.flipped;

    // 5. holes
    progress.step("holes", 0, 1);
    let (radius, mut open_loops) = fill_holes(s, p, &mut r);

    // 6. outward
    if closed_signed_volume(s, &open_loops) < 0.0 {
        orient::flip_all(s);
        r.flipped_to_outward = true;
        // loops follow face orientation: reverse them too
        for lp in &mut open_loops {
            lp.reverse();
        }
    }
    r.unused_vertices_removed = s.remove_unused_vertices();

    // 7. smoothing, holding the boundary and sharp creases
    smooth_holding_features(s, p, &mut r, progress);

    if p.target_edge_length > 0.0 {
        let estimate = 4.0 * s.area() / (3f64.sqrt() * p.target_edge_length.powi(2));
        if estimate > 2.0e7 {
            return Err(RepairError::RemeshTooFine {
                target: p.target_edge_length,
                triangles: estimate,
            });
        }
        r.remesh = Some(crate::ops::remesh::remesh_with_progress(
            s,
            p.target_edge_length,
            p.remesh_iterations,
            progress,
        ));
    }
    progress.step("self-intersections", 0, 1);
    let (mut crossings, untangled, fins) = untangle(s);
    r.local_folds_untangled = untangled;
    // two loops the segmentation fused where they touch, over small patches
    if !crossings.is_empty() {
        let max_move = SEPARATE_MAX * radius.unwrap_or(10.0 * s.mean_edge_length());
        if let Some(sep) = separate_fused(s, &crossings, max_move) {
            r.fused_separated = Some(sep);
            crossings.clear();
        }
    }
    let em = EdgeMap::build(&s.triangles);

    r.output_vertices = s.vertices.len();
    r.output_triangles = s.triangles.len();
    r.boundary_edges = em.boundary_edge_count();
    r.watertight = r.boundary_edges == 0 && em.non_manifold_edge_count() == 0;
    r.signed_volume_cm3 = closed_signed_volume(s, &boundary_loops(&s.triangles));
    r.fin_edges = fins.len();
    r.fin_at = fins.first().map(|e| {
        let p = s.vertices[e[0] as usize];
        [p.x, p.y, p.z]
    });
    r.self_intersections = crossings.len();
    r.self_intersection_at = crossings.first().map(|&(f, _)| {
        let p = s.triangle_points(f)[0];
        [p.x, p.y, p.z]
    });
    Ok(r)
}

fn resolve(map: &[u32], mut v: u32) -> u32 {
    while map[v as usize] != v {
        v = map[v as usize];
    }
    v
}

/// The largest dropped component that is the kept component's other wall
/// (see [`OtherWall`]), if any. Nested: of seven rays from each of (up to
/// 200 of) its vertices, at least [`ENCLOSED`] of all cross the kept
/// surface an odd number of times, as from inside it (a tube's openings
/// let out the rays along its axis and those from near an opening, not
/// the others; from beside the tube, every ray crosses it twice or not at
/// all).
fn other_wall(
    s: &Surface,
    comp: &[u32],
    main: usize,
    area: &[f64],
    count: &[usize],
) -> Option<OtherWall> {
    let faces_of = |c: usize| -> Vec<[u32; 3]> {
        s.triangles
            .iter()
            .zip(comp)
            .filter(|(_, &k)| k as usize == c)
            .map(|(t, _)| *t)
            .collect()
    };
    let vertices_of = |c: usize| -> Vec<usize> {
        let mut v: Vec<usize> = faces_of(c)
            .iter()
            .flat_map(|t| t.iter().map(|&x| x as usize))
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let outer = crate::mesh::parry_trimesh(&s.vertices, faces_of(main)).ok()?;
    let mut candidates: Vec<usize> = (0..area.len())
        .filter(|&c| c != main && area[c] >= OTHER_WALL_AREA * area[main])
        .collect();
    candidates.sort_by(|&a, &b| area[b].total_cmp(&area[a]));
    let dirs = [
        Vector3::new(1.0, 0.31, 0.17),
        Vector3::new(-0.23, 1.0, 0.41),
        Vector3::new(0.37, -0.29, 1.0),
        Vector3::new(-1.0, -0.43, 0.11),
        Vector3::new(0.19, -1.0, -0.33),
        Vector3::new(-0.41, 0.13, -1.0),
        Vector3::new(0.7, 0.7, -0.6),
    ];
    let reach = {
        let b = s.bounding_box()?;
        2.0 * (b.max - b.min).norm() + 1.0
    };
    for c in candidates {
        let vs = vertices_of(c);
        let step = vs.len().div_ceil(200).max(1);
        let sample: Vec<usize> = vs.iter().step_by(step).copied().collect();
        let odd: usize = sample
            .iter()
            .map(|&v| {
                dirs.iter()
                    .filter(|d| crossings(&outer, s.vertices[v], d.normalize(), reach) % 2 == 1)
                    .count()
            })
            .sum();
        if (odd as f64) < ENCLOSED * (sample.len() * dirs.len()) as f64 {
            continue;
        }
        let inner = crate::mesh::parry_trimesh(&s.vertices, faces_of(c)).ok()?;
        let mut gaps: Vec<f64> = vertices_of(main)
            .iter()
            .map(|&v| {
                let q = s.vertices[v];
                inner.distance_to_local_point(&PPoint::new(q.x, q.y, q.z), true)
            })
            .collect();
        gaps.sort_by(f64::total_cmp);
        let wall_gap_cm = gaps.get(gaps.len() / 2).copied()?;
        return Some(OtherWall {
            faces: count[c],
            area_cm2: area[c],
            wall_gap_cm,
            kept_area_cm2: area[main],
        });
    }
    None
}

/// How many times the ray from `o` along `dir` (unit) crosses the surface
/// within `reach`.
fn crossings(mesh: &TriMesh, o: Point3<f64>, dir: Vector3<f64>, reach: f64) -> usize {
    let d = PVector::new(dir.x, dir.y, dir.z);
    let eps = 1e-9 * reach;
    let mut origin = PPoint::new(o.x, o.y, o.z) + d * eps;
    let mut travelled = 0.0;
    let mut n = 0;
    while n < 64 {
        let Some(t) = mesh.cast_local_ray(&Ray::new(origin, d), reach - travelled, false) else {
            break;
        };
        n += 1;
        travelled += t + eps;
        origin += d * (t + eps);
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::{generate, SampleParams, Shape};
    use crate::topology::VertexNeighbours;
    use nalgebra::{Point3, Vector3};

    fn unweld(s: &Surface) -> Surface {
        // STL-like soup: every corner its own vertex, jittered below tolerance
        let mut v = Vec::new();
        let mut t = Vec::new();
        for (f, tri) in s.triangles.iter().enumerate() {
            let mut nt = [0u32; 3];
            for k in 0..3 {
                let mut p = s.vertices[tri[k] as usize];
                p.x += 1e-7 * ((f * 3 + k) % 5) as f64;
                nt[k] = v.len() as u32;
                v.push(p);
            }
            t.push(nt);
        }
        Surface::new(v, t)
    }

    #[test]
    fn weld_orient_and_fill_give_expected_counts() {
        let p = Shape::Colon.defaults();
        let clean = generate(&SampleParams { length: 10.0, ..p })
            .unwrap()
            .surface;
        let nv = clean.vertices.len();
        let nt = clean.triangles.len();
        let mut s = unweld(&clean);
        // flip 7 faces, remove a fan of 6 faces around one interior vertex
        // (a hole of 6 edges), add a duplicate and a degenerate face
        for f in [3usize, 100, 101, 500, 777, 1200, 2000] {
            s.triangles[f].swap(0, 1);
        }
        let welded_soup = {
            let (m, _) = weld_map(&s.vertices, 1e-5);
            m
        };
        let target_vertex = welded_soup[s.triangles[3000][0] as usize];
        let around: Vec<bool> = s
            .triangles
            .iter()
            .map(|t| !t.iter().any(|&v| welded_soup[v as usize] == target_vertex))
            .collect();
        let removed = around.iter().filter(|&&k| !k).count();
        assert_eq!(removed, 6);
        s.retain_faces(&around);
        let d = s.triangles[10];
        s.triangles.push(d);
        s.face_group.push(0);
        s.triangles.push([d[0], d[0], d[1]]);
        s.face_group.push(0);
        // a small floating triangle: a second component
        let base = s.vertices.len() as u32;
        s.vertices.extend([
            Point3::new(100.0, 0.0, 0.0),
            Point3::new(101.0, 0.0, 0.0),
            Point3::new(100.0, 1.0, 0.0),
        ]);
        s.triangles.push([base, base + 1, base + 2]);
        s.face_group.push(0);

        let rep = repair(
            &mut s,
            &RepairParams {
                smooth_iterations: 0,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(rep.welded_vertices, 3 * nt - nv);
        assert_eq!(rep.duplicate_faces_removed, 1);
        assert_eq!(rep.degenerate_faces_removed, 1);
        assert_eq!(rep.components, 2);
        assert_eq!(rep.dropped_components.len(), 1);
        assert_eq!(rep.dropped_components[0].faces, 1);
        assert_eq!(rep.holes_filled, 1);
        assert_eq!(rep.hole_faces_added, 6);
        assert_eq!(rep.orientation_conflicts, 0);
        assert!(rep.watertight, "{rep:?}");
        assert_eq!(rep.non_manifold_edges, 0);
        let em = EdgeMap::build(&s.triangles);
        assert!(em.is_consistently_oriented_with(&s.triangles));
        assert!(rep.signed_volume_cm3 > 0.0);
        // one vertex lost to the hole, one gained as the fan centre
        assert_eq!(s.vertices.len(), nv);
        assert_eq!(s.triangles.len(), nt);
    }

    #[test]
    fn inward_surface_is_turned_outward_and_open_ends_stay_open() {
        let p = SampleParams {
            capped: false,
            ..Shape::CLoop.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        orient::flip_all(&mut s);
        let rep = repair(&mut s, &RepairParams::default()).unwrap();
        assert!(rep.flipped_to_outward);
        assert_eq!(rep.holes_filled, 0);
        assert_eq!(rep.loops.iter().filter(|l| l.kind == "opening").count(), 2);
        assert!(rep.signed_volume_cm3 > 0.0);
    }

    #[test]
    fn smoothing_keeps_mean_radius_of_noisy_tube_within_one_percent() {
        let p = SampleParams {
            capped: false,
            noise: 0.02,
            seed: 7,
            ..Shape::Colon.defaults()
        };
        let sample = generate(&p).unwrap();
        let mut s = sample.surface.clone();
        let radius_dev = |s: &Surface| {
            let rs: Vec<f64> = s
                .vertices
                .iter()
                .filter(|v| v.x > 2.0 && v.x < p.length - 2.0)
                .map(|v| (v.y * v.y + v.z * v.z).sqrt())
                .collect();
            let mean = rs.iter().sum::<f64>() / rs.len() as f64;
            let sd = (rs.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / rs.len() as f64).sqrt();
            (mean, sd)
        };
        let (_, sd0) = radius_dev(&s);
        let rep = repair(
            &mut s,
            &RepairParams {
                smooth_iterations: 20,
                ..Default::default()
            },
        )
        .unwrap();
        let (mean, sd) = radius_dev(&s);
        assert!((mean / p.radius - 1.0).abs() < 0.01, "mean radius {mean}");
        assert!(sd < 0.5 * sd0, "noise not reduced: {sd0} -> {sd}");
        assert_eq!(rep.smoothing_iterations, 20);
    }

    #[test]
    fn repair_is_idempotent_on_its_own_output() {
        let p = Shape::ULoop.defaults();
        let mut s = generate(&p).unwrap().surface;
        let params = RepairParams {
            smooth_iterations: 0,
            ..Default::default()
        };
        repair(&mut s, &params).unwrap();
        let once = s.clone();
        let rep = repair(&mut s, &params).unwrap();
        assert_eq!(s, once);
        assert_eq!(
            rep.welded_vertices + rep.faces_flipped + rep.holes_filled,
            0
        );
    }

    #[test]
    fn a_surface_passing_through_itself_is_reported() {
        let p = SampleParams {
            capped: false,
            length: 8.0,
            edge: 0.5,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        let mut clean = s.clone();
        let rep = repair(&mut clean, &RepairParams::default()).unwrap();
        assert_eq!(rep.self_intersections, 0);
        // push one wall vertex through the opposite wall
        let v = s
            .vertices
            .iter()
            .position(|q| (q.x - 4.0).abs() < 0.3 && q.z > 2.4)
            .unwrap();
        s.vertices[v].z = -3.5;
        let rep = repair(
            &mut s,
            &RepairParams {
                smooth_iterations: 0,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(rep.self_intersections > 0, "{rep:?}");
        assert!(rep.self_intersection_at.is_some());
        assert_eq!(rep.local_folds_untangled, 0, "{rep:?}");
    }

    #[test]
    fn a_local_fold_is_smoothed_out() {
        let p = SampleParams {
            capped: false,
            length: 8.0,
            edge: 0.5,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        // drag one wall vertex past its neighbour along the tube and a little
        // outwards: its faces fold over the neighbour's
        let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
        let v = s
            .vertices
            .iter()
            .position(|q| (q.x - 4.0).abs() < 0.3 && q.z > 2.4)
            .unwrap();
        let u = *nb
            .of(v)
            .iter()
            .max_by(|&&a, &&b| {
                (s.vertices[a as usize].x - s.vertices[v].x)
                    .total_cmp(&(s.vertices[b as usize].x - s.vertices[v].x))
            })
            .unwrap();
        let (pv, pu) = (s.vertices[v], s.vertices[u as usize]);
        s.vertices[v] = pu + (pu - pv) * 1.5 + Vector3::new(0.0, 0.0, 0.05);
        assert!(!crate::intersect::self_intersections(&s, 100).is_empty());
        let rep = repair(
            &mut s,
            &RepairParams {
                smooth_iterations: 0,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(rep.local_folds_untangled > 0, "{rep:?}");
        assert_eq!(rep.self_intersections, 0, "{rep:?}");
        assert!(crate::intersect::self_intersections(&s, 100).is_empty());
        // the fold is gone, the tube is not: the vertex is back on the wall
        let r = (s.vertices[v].y.powi(2) + s.vertices[v].z.powi(2)).sqrt();
        assert!((r - p.radius).abs() < 0.03 * p.radius, "r = {r}");
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mut s = crate::samples::test_cube();
        let e = repair(
            &mut s,
            &RepairParams {
                smooth_mu: -0.4,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(matches!(
            e,
            RepairError::BadParameter {
                name: "repair.smooth_mu",
                ..
            }
        ));
    }

    /// Two open tubes, one `inner` radius inside the other (an atlas organ
    /// modelled with its inner and outer wall as separate surfaces), or
    /// beside it: both give a dropped component, but only the nested one is
    /// the kept tube's other wall, at the gap between the two.
    fn two_tubes(inner: f64, offset_y: f64) -> Surface {
        let outer = generate(&SampleParams {
            length: 10.0,
            radius: 1.5,
            ..Shape::Colon.defaults()
        })
        .unwrap()
        .surface;
        let other = generate(&SampleParams {
            length: 9.0,
            radius: inner,
            ..Shape::Colon.defaults()
        })
        .unwrap()
        .surface;
        let mut v = outer.vertices.clone();
        let mut t = outer.triangles.clone();
        let base = v.len() as u32;
        v.extend(
            other
                .vertices
                .iter()
                .map(|p| Point3::new(p.x + 0.5, p.y + offset_y, p.z)),
        );
        t.extend(other.triangles.iter().map(|f| f.map(|x| x + base)));
        Surface::new(v, t)
    }

    #[test]
    fn a_tube_nested_in_the_kept_one_is_its_other_wall_and_one_beside_it_is_not() {
        let p = RepairParams {
            smooth_iterations: 0,
            // (the tube beside would stop the case: see the next test)
            min_kept_area: 0.0,
            ..Default::default()
        };
        let mut nested = two_tubes(1.2, 0.0);
        let r = repair(&mut nested, &p).unwrap();
        assert_eq!(r.components, 2);
        let w = r
            .other_wall
            .as_ref()
            .expect("the inner tube is the other wall");
        assert!((w.wall_gap_cm - 0.3).abs() < 0.03, "{w:?}");
        assert!(w.area_cm2 < w.kept_area_cm2);
        assert_eq!(w.faces, r.dropped_components[0].faces);
        // the kept surface is the outer tube
        let far = nested
            .vertices
            .iter()
            .map(|q| (q.y * q.y + q.z * q.z).sqrt())
            .fold(0.0, f64::max);
        assert!((far - 1.5).abs() < 0.05, "{far}");
        // the same tube beside the kept one (3.5 cm over) is dropped, not a wall
        let mut beside = two_tubes(1.2, 3.5);
        let r = repair(&mut beside, &p).unwrap();
        assert_eq!(r.dropped_components.len(), 1);
        assert!(r.other_wall.is_none(), "{:?}", r.other_wall);
        // and a small tube inside is debris in the lumen, not a wall
        let mut debris = two_tubes(0.5, 0.0);
        let r = repair(&mut debris, &p).unwrap();
        assert_eq!(r.dropped_components.len(), 1);
        assert!(r.other_wall.is_none(), "{:?}", r.other_wall);
    }

    /// One file holding two segments side by side: keeping the larger would
    /// model half of the input, so repair stops and says how to accept it.
    #[test]
    fn two_segments_in_one_file_stop_unless_the_larger_is_accepted() {
        let mut s = two_tubes(1.4, 3.5);
        let e = repair(&mut s, &RepairParams::default()).unwrap_err();
        let RepairError::MostDropped {
            pieces,
            kept,
            total,
            accept,
            ..
        } = e
        else {
            panic!("{e}");
        };
        assert_eq!(pieces, 2);
        assert!(
            kept / total > 0.5 && kept / total < 0.65,
            "{kept} of {total}"
        );
        assert!(accept < kept / total && accept > kept / total - 0.02);
        let mut s = two_tubes(1.4, 3.5);
        let r = repair(
            &mut s,
            &RepairParams {
                min_kept_area: accept,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.dropped_components.len(), 1);
        // a wall's two surfaces are one piece of the input, not two
        let mut s = two_tubes(1.2, 0.0);
        repair(&mut s, &RepairParams::default()).unwrap();
    }

    /// A U-loop whose limbs the segmentation fused over a patch: one limb
    /// bulges 0.3 cm into the other near its middle. Repair pulls the two
    /// sides back into their own lumens, by a fraction of the radius and only
    /// there, until they touch instead of crossing; a limb pushed right
    /// through the other is not a touching contact and stays for thicken to
    /// refuse.
    #[test]
    fn loops_fused_over_a_patch_are_pulled_apart_there_only() {
        let p = SampleParams {
            capped: false,
            gap: 1.0,
            edge: 0.25,
            ..Shape::ULoop.defaults()
        };
        let fused = |depth: f64| {
            let mut s = generate(&p).unwrap().surface;
            // the limbs run along x; the second limb lies towards +y
            let mid_y = p.radius + 0.5 * p.gap;
            let x0 = 0.5 * p.length;
            for q in s.vertices.iter_mut() {
                if q.y < mid_y && q.x < p.length {
                    let bump = (-((q.x - x0) / 0.8).powi(2) - (q.z / 0.8).powi(2)).exp();
                    // the side facing the other limb (y up to the radius)
                    let toward = (q.y / p.radius).clamp(0.0, 1.0);
                    q.y += (p.gap + depth) * bump * toward.powi(2);
                }
            }
            s
        };
        let params = RepairParams {
            smooth_iterations: 0,
            ..Default::default()
        };
        let mut s = fused(0.3);
        assert!(!crate::intersect::self_intersections(&s, 10).is_empty());
        let before = s.clone();
        let r = repair(&mut s, &params).unwrap();
        assert_eq!(r.self_intersections, 0, "{r:?}");
        assert!(crate::intersect::self_intersections(&s, 10).is_empty());
        let sep = r.fused_separated.as_ref().expect("pulled apart");
        assert!(sep.crossings > 0);
        assert!(
            sep.max_moved_cm <= SEPARATE_MAX * p.radius + 1e-9,
            "{sep:?}"
        );
        // only near the patch: nothing farther than 2 cm from it moved
        for (a, b) in before.vertices.iter().zip(&s.vertices) {
            if (a - b).norm() > 0.0 {
                let d = ((a.x - 0.5 * p.length).powi(2) + a.z.powi(2)).sqrt();
                assert!(d < 2.0, "moved at {a:?}");
            }
        }
        // pushed through the other limb, it is no contact: left as it was
        let mut s = fused(2.5);
        let r = repair(&mut s, &params).unwrap();
        assert!(r.fused_separated.is_none(), "{r:?}");
        assert!(r.self_intersections > 0, "{r:?}");
    }

    /// A flap a segmentation left on the tube (one triangle on an edge that
    /// already has two): the edge has three faces, which made the wall
    /// non-manifold. Repair drops the flap, and the tube is as it was.
    #[test]
    fn a_flap_on_an_edge_is_dropped_and_the_tube_kept() {
        let mut s = generate(&SampleParams {
            capped: false,
            length: 6.0,
            ..Shape::Colon.defaults()
        })
        .unwrap()
        .surface;
        let tube = s.clone();
        let em = EdgeMap::build(&s.triangles);
        let e = (em.len() / 2..em.len())
            .find(|&e| em.valence(e) == 2)
            .unwrap();
        let [a, b] = em.edges[e];
        let (pa, pb) = (s.vertices[a as usize], s.vertices[b as usize]);
        // the flap stands out from the tube at the edge's midpoint
        let m = Point3::from((pa.coords + pb.coords) / 2.0);
        let out = Vector3::new(0.0, m.y, m.z).normalize() * 0.3;
        s.vertices.push(m + out);
        let c = (s.vertices.len() - 1) as u32;
        s.triangles.push([a, b, c]);
        s.face_group.push(0);
        assert_eq!(EdgeMap::build(&s.triangles).non_manifold_edge_count(), 1);
        let r = repair(
            &mut s,
            &RepairParams {
                smooth_iterations: 0,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.non_manifold_faces_removed, 1, "{r:?}");
        assert_eq!(r.non_manifold_edges, 0, "{r:?}");
        assert_eq!(s.triangles.len(), tube.triangles.len());
        assert_eq!(s.vertices.len(), tube.vertices.len());
    }
}
