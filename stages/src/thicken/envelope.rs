//! The serosa as a level set: the surface at distance t from the lumen, on
//! the wall's side of it.
//!
//! A vertex-normal offset folds where the lumen turns back on itself (thin
//! haustral folds, clefts, fins, bridges where the segmentation fused two
//! sides of the wall). The set of points outside the lumen cavity within t
//! of the lumen surface has none of these problems: it fills folds thinner
//! than 2t with wall, and its boundary never crosses itself. Here that
//! boundary is extracted from a grid:
//!
//! 1. the exact distance d to the lumen at grid nodes within t + 2h of it
//!    (parry's BVH), h the grid spacing;
//! 2. which nodes farther away lie inside the cavity: a flood fill from the
//!    grid's border through nodes farther than h/2 from the lumen and from
//!    the two end discs that close it (a grid step that crosses the closed
//!    surface always has an end within h/2 of it, so the fill cannot leak);
//! 3. marching tetrahedra (six per cell, Freudenthal split) on
//!    f = t − d outside and f > 0 inside, giving a closed, oriented,
//!    manifold surface round the whole organ;
//! 4. its largest piece, remeshed isotropically (the tool's remesher) to the
//!    lumen's edge length, and cut with the two end planes, which leaves
//!    planar rings in the lumen rings' planes.
//!
//! [`thicken_by_distance`] joins the lumen, that serosa and two planar
//! annuli (zipped between the two rings of each end) into the wall solid.

use crate::ends::TubeEnd;
use crate::mesh::Surface;
use crate::thicken::{measured_thickness, verify, ThickenError, ThickenReport, WallGroups};
use crate::topology::{boundary_loops, face_components, EdgeMap};
use nalgebra::{Point3, Vector3};
use parry3d_f64::math::Point as PPoint;
use parry3d_f64::query::PointQueryWithLocation;
use parry3d_f64::shape::TriMesh;
use rayon::prelude::*;
use rustc_hash::FxHashMap;
use std::collections::VecDeque;

/// Grid nodes allowed at most (memory: about 13 bytes each).
const MAX_NODES: usize = 60_000_000;

/// The nodes the automatic grid steps may use, all attempts together
/// (some 6–8 µs a node on two cores, cuts and all: half a minute): the
/// real segments of the corpus that need the distance method take 4.8 M. A `thicken.grid` given by the user may use
/// up to [`MAX_NODES`].
const AUTO_NODES: usize = 5_000_000;

/// What the level-set build measured.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct EnvelopeStats {
    pub grid_spacing_cm: f64,
    pub grid_nodes: usize,
    pub band_nodes: usize,
    /// Pieces of the level set other than the organ's (dropped).
    pub pieces_dropped: usize,
    pub serosa_triangles: usize,
    /// Grid steps tried until one gave a valid wall.
    pub attempts: usize,
}

/// The closing radius, as a fraction of the lumen's mean edge length.
const CLOSING: f64 = 0.5;

/// Grid steps tried in turn, as fractions of the wall thickness, when the
/// caller leaves the step to us: where the serosa nearly touches itself the
/// result depends on where the grid's nodes fall, and a slightly different
/// grid usually clears a near-contact that a remeshed face would cross.
const SCHEDULE: [f64; 4] = [1.0 / 3.0, 1.0 / 3.1, 1.0 / 4.0, 1.0 / 5.0];

/// Grid nodes the automatic grid steps may still visit: one budget for all
/// the attempts of a stage (each grid step and each thinner wall), so that
/// a surface no grid builds is refused in bounded time.
#[derive(Debug, Clone, Copy)]
pub struct NodeBudget {
    left: f64,
}

impl Default for NodeBudget {
    fn default() -> Self {
        NodeBudget {
            left: AUTO_NODES as f64,
        }
    }
}

impl NodeBudget {
    /// The nodes left, in millions.
    pub fn left_millions(&self) -> f64 {
        self.left / 1e6
    }
}

/// The wall solid between the lumen `s` and the surface at distance
/// `thickness` outside it; `spacing` is the grid step (0: a third of the
/// thickness, then finer ones if that fails). Groups as
/// [`crate::thicken::thicken`] makes them.
pub fn thicken_by_distance(
    s: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    thickness: f64,
    spacing: f64,
) -> Result<(Surface, ThickenReport, EnvelopeStats), ThickenError> {
    thicken_by_distance_within(
        s,
        inlet,
        outlet,
        thickness,
        spacing,
        &mut NodeBudget::default(),
    )
}

/// [`thicken_by_distance`], the automatic grid steps drawing on `budget`
/// (shared with the caller's other attempts). The first step is tried
/// whenever the budget still covers it; a user's `spacing` is bounded by
/// [`MAX_NODES`] alone.
pub fn thicken_by_distance_within(
    s: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    thickness: f64,
    spacing: f64,
    budget: &mut NodeBudget,
) -> Result<(Surface, ThickenReport, EnvelopeStats), ThickenError> {
    if !(thickness > 0.0 && thickness.is_finite()) {
        return Err(ThickenError::BadThickness(thickness));
    }
    let steps: Vec<f64> = if spacing > 0.0 {
        vec![spacing]
    } else {
        SCHEDULE.iter().map(|f| f * thickness).collect()
    };
    // each step after the first is a finer grid, and a surface the first
    // could not build rarely needs a grid many times its size: the steps
    // are tried while the budget covers them
    let closing = CLOSING * s.mean_edge_length();
    let limit = if spacing > 0.0 { MAX_NODES } else { AUTO_NODES };
    let mut first_error = None;
    for (k, &h) in steps.iter().enumerate() {
        let nodes = s
            .bounding_box()
            .map(|bb| grid_nodes(bb.max - bb.min, thickness, closing, h))
            .unwrap_or(0.0)
            .min(limit as f64);
        if spacing <= 0.0 {
            if nodes > budget.left {
                if k == 0 && budget.left < AUTO_NODES as f64 {
                    // earlier attempts spent it: say so rather than
                    // blame the grid this wall would need
                    return Err(ThickenError::NoFit(format!(
                        "the distance method's grid budget ({} M nodes for all attempts) is spent: a {thickness:.3} cm wall would need {:.1} M more, with {:.1} M left. \
                         `--set thicken.grid=` chooses the step and allows a grid of up to {} M nodes (minutes)",
                        AUTO_NODES / 1_000_000,
                        nodes / 1e6,
                        budget.left / 1e6,
                        MAX_NODES / 1_000_000
                    )));
                }
                if k > 0 {
                    break;
                }
            }
            budget.left = (budget.left - nodes).max(0.0);
        }
        match attempt(s, inlet, outlet, thickness, h, limit) {
            Ok((w, r, mut st)) => {
                st.attempts = k + 1;
                return Ok((w, r, st));
            }
            Err(e @ (ThickenError::Invalid(_) | ThickenError::NoFit(_))) => {
                first_error.get_or_insert(e);
            }
            Err(e) => return Err(e),
        }
    }
    Err(first_error.unwrap_or(ThickenError::Invalid("no grid step to try".into())))
}

/// The nodes of the grid [`level_set`] lays over a surface of extent `ext`
/// for a wall `t` thick, closing radius `r` and step `h` (before any
/// coarsening).
fn grid_nodes(ext: Vector3<f64>, t: f64, r: f64, h: f64) -> f64 {
    let margin = t + r + 3.0 * h;
    let e = ext + Vector3::repeat(2.0 * margin);
    [e.x, e.y, e.z]
        .iter()
        .map(|&x| ((x / h).ceil() + 1.0).max(1.0))
        .product()
}

/// The vertex of the serosa level set's cap round end `e`: the farthest
/// beyond its plane, near its axis (other parts of the organ may reach
/// farther along the normal).
fn cap_tip(
    serosa: &Surface,
    e: &TubeEnd,
    thickness: f64,
    h: f64,
    name: &str,
) -> Result<usize, ThickenError> {
    let c = Point3::from(e.centre);
    let n = Vector3::from(e.normal);
    let reach = e.radius + thickness + 2.0 * h;
    (0..serosa.vertices.len())
        .filter(|&v| {
            let d = serosa.vertices[v] - c;
            let along = d.dot(&n);
            along > 0.0 && along < 2.0 * thickness + 3.0 * h && (d - n * along).norm() < reach
        })
        .max_by(|&a, &b| {
            (serosa.vertices[a] - c)
                .dot(&n)
                .total_cmp(&(serosa.vertices[b] - c).dot(&n))
        })
        .ok_or_else(|| {
            ThickenError::Invalid(format!(
                "the serosa level set has no cap beyond the {name} plane"
            ))
        })
}

/// Cut the level set's caps off at the two end planes, each within a region
/// round its end's rim.
fn cut_caps_by_region(
    serosa: &mut Surface,
    s: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    thickness: f64,
    target: f64,
    h: f64,
) -> Result<(), ThickenError> {
    // cut the caps off first: the level set wraps tightly round the lumen's
    // rims there, which a coarser mesh cannot follow without folding
    for (e, name) in [(inlet, "inlet"), (outlet, "outlet")] {
        let c = Point3::from(e.centre);
        let n = Vector3::from(e.normal);
        // the cap the level set puts round this end: beyond the plane, near
        // the axis (other parts of the organ may reach farther along n)
        let tip = cap_tip(serosa, e, thickness, h, name)?;
        // the serosa's outline in the plane lies within a wall (and the
        // closing radius) of the lumen ring; another part of the organ
        // farther out is left alone
        let ring_reach = e
            .ring
            .iter()
            .map(|&v| {
                let d = s.vertices[v as usize] - c;
                (d - n * d.dot(&n)).norm()
            })
            .fold(0.0, f64::max);
        let mut result = Err(ThickenError::Invalid(String::new()));
        for grow in [1.0, 1.25, 1.6] {
            let region = ring_reach + grow * (thickness + target + 3.0 * h);
            let mut trial = (*serosa).clone();
            // only the cap round this end's rim goes, not another part of
            // the organ that crosses the plane farther out
            let rim: Vec<Point3<f64>> = e.ring.iter().map(|&v| s.vertices[v as usize]).collect();
            let near = grow * (thickness + target + 3.0 * h);
            let near_rim = |p: &Point3<f64>| {
                let d = p - c;
                let radial = (d - n * d.dot(&n)).norm();
                radial <= ring_reach || rim.iter().any(|q| (p - q).norm() < near)
            };
            match crate::ops::cut::plane_cut_within(
                &mut trial, c, n, region, tip as u32, name, &near_rim,
            ) {
                Ok(_) => {
                    *serosa = trial;
                    result = Ok(());
                    break;
                }
                Err(err) => {
                    if grow == 1.0 {
                        result = Err(ThickenError::NoFit(format!(
                            "cutting the serosa level set at the {name} plane: {err} (is another part of the tube within a wall's thickness of that end? then cut the end further in with `open.cut_planes`)"
                        )));
                    }
                }
            }
        }
        result?;
    }
    Ok(())
}

fn attempt(
    s: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    thickness: f64,
    h: f64,
    limit: usize,
) -> Result<(Surface, ThickenReport, EnvelopeStats), ThickenError> {
    let target = s.mean_edge_length();
    let (mut serosa, mut stats) =
        level_set(s, inlet, outlet, thickness, h, CLOSING * target, limit)?;
    let uncut = serosa.clone();
    let by_region = cut_caps_by_region(&mut serosa, s, inlet, outlet, thickness, target, h);
    // Where the region cut fails, or leaves the serosa crossing an end plane
    // more than once (a fold or a haustrum beside the end: extra rings), cut
    // each cap along the one contour round its end's centre instead: on the
    // closed level set (a sphere's topology) that separates the cap whole.
    if by_region.is_err() || boundary_loops(&serosa.triangles).len() != 2 {
        let mut trial = uncut;
        let mut ok = true;
        for e in [inlet, outlet] {
            let (c, n) = (Point3::from(e.centre), Vector3::from(e.normal));
            let Ok(tip) = cap_tip(&trial, e, thickness, h, "") else {
                ok = false;
                break;
            };
            if crate::cut::contour_cut(&mut trial, c, n, tip as u32).is_err() {
                ok = false;
                break;
            }
        }
        if ok && boundary_loops(&trial.triangles).len() == 2 {
            serosa = trial;
        } else {
            by_region?;
        }
    }
    serosa.compact_vertices();
    // to the lumen's edge length (the rings stay in their planes: the
    // remesher never moves boundary vertices)
    crate::ops::remesh::remesh(&mut serosa, target, 5);
    // the remesher can fold a few faces over at the level set's creases
    let (left, _, _) = crate::ops::untangle::untangle(&mut serosa);
    if let Some(&(f, _)) = left.first() {
        let q = serosa.triangle_points(f)[0];
        return Err(ThickenError::NoFit(format!(
            "the serosa level set folds over itself near ({:.2}, {:.2}, {:.2}) cm after remeshing; try a finer grid (`--set thicken.grid=`)",
            q.x, q.y, q.z
        )));
    }
    serosa.compact_vertices();
    // its two rings, by the end plane they lie in
    let loops = boundary_loops(&serosa.triangles);
    if loops.len() != 2 {
        return Err(ThickenError::NoFit(format!(
            "the cut serosa level set has {} boundary loops, not two end rings: at an end, the wall meets another part of the tube; use a thinner wall (`--set thicken.thickness=`) or cut that end further in (`open.cut_planes`)",
            loops.len()
        )));
    }
    let off_plane = |l: &[u32], e: &TubeEnd| {
        let (c, n) = (Point3::from(e.centre), Vector3::from(e.normal));
        l.iter()
            .map(|&v| (serosa.vertices[v as usize] - c).dot(&n).abs())
            .sum::<f64>()
            / l.len() as f64
    };
    let first_is_inlet = off_plane(&loops[0], inlet) + off_plane(&loops[1], outlet)
        <= off_plane(&loops[1], inlet) + off_plane(&loops[0], outlet);
    let rings = if first_is_inlet {
        [loops[0].clone(), loops[1].clone()]
    } else {
        [loops[1].clone(), loops[0].clone()]
    };
    stats.serosa_triangles = serosa.triangles.len();
    let wall = assemble(s, &serosa, inlet, outlet, &rings[0], &rings[1])?;
    verify(&wall)?;
    let th = measured_thickness(&wall);
    let (mut lo, mut hi, mut sum) = (f64::INFINITY, 0.0f64, 0.0);
    let mut at = Point3::origin();
    for (q, d) in &th {
        if *d < lo {
            lo = *d;
            at = *q;
        }
        hi = hi.max(*d);
        sum += d;
    }
    let limited = th.iter().filter(|(_, d)| *d < 0.95 * thickness).count();
    let report = ThickenReport {
        target_thickness_cm: thickness,
        min_thickness_cm: lo,
        thinnest_at: [at.x, at.y, at.z],
        max_thickness_cm: hi,
        mean_thickness_cm: sum / th.len().max(1) as f64,
        limited_vertices: limited,
        below_min_fraction: 0,
        under_half: th.iter().filter(|(_, d)| *d < 0.5 * thickness).count(),
        fins_blunted: 0,
        volume_cm3: wall.signed_volume(),
        triangles: wall.triangles.len(),
        groups: wall
            .groups
            .iter()
            .cloned()
            .zip(wall.group_face_counts())
            .collect(),
    };
    Ok((wall, report, stats))
}

fn parry_mesh(vertices: &[Point3<f64>], triangles: Vec<[u32; 3]>) -> Result<TriMesh, ThickenError> {
    crate::mesh::parry_trimesh(vertices, triangles)
        .map_err(|e| ThickenError::Invalid(format!("cannot index the surface: {e}")))
}

/// Fan triangles closing an end ring (for the inside test only).
fn disc(s: &Surface, e: &TubeEnd, vertices: &mut Vec<Point3<f64>>, tris: &mut Vec<[u32; 3]>) {
    let c = vertices.len() as u32;
    vertices.push(Point3::from(e.centre));
    let k = e.ring.len();
    for i in 0..k {
        let (a, b) = (e.ring[i], e.ring[(i + 1) % k]);
        let base = vertices.len() as u32;
        vertices.push(s.vertices[a as usize]);
        vertices.push(s.vertices[b as usize]);
        tris.push([c, base, base + 1]);
    }
}

/// A regular grid of nodes.
struct Grid {
    lo: Point3<f64>,
    h: f64,
    dims: [usize; 3],
}

impl Grid {
    fn len(&self) -> usize {
        self.dims.iter().product()
    }
    fn pos(&self, id: usize) -> PPoint<f64> {
        let [nx, ny, _] = self.dims;
        let (i, r) = (id % nx, id / nx);
        let (j, k) = (r % ny, r / ny);
        PPoint::new(
            self.lo.x + i as f64 * self.h,
            self.lo.y + j as f64 * self.h,
            self.lo.z + k as f64 * self.h,
        )
    }

    /// Marching tetrahedra (six per cell, Freudenthal split) on the node
    /// values `f`: the closed surface f = 0, facing from f > 0 to f ≤ 0,
    /// its largest piece only. Returns it and the number of pieces dropped.
    fn march(&self, f: &[f32]) -> Result<(Surface, usize), ThickenError> {
        const CORNERS: [[usize; 3]; 8] = [
            [0, 0, 0],
            [1, 0, 0],
            [0, 1, 0],
            [1, 1, 0],
            [0, 0, 1],
            [1, 0, 1],
            [0, 1, 1],
            [1, 1, 1],
        ];
        // the six tets round the main diagonal 0–7
        const TETS: [[usize; 4]; 6] = [
            [0, 1, 3, 7],
            [0, 3, 2, 7],
            [0, 2, 6, 7],
            [0, 6, 4, 7],
            [0, 4, 5, 7],
            [0, 5, 1, 7],
        ];
        let [nx, ny, nz] = self.dims;
        let node = |i: usize, j: usize, k: usize| i + nx * (j + ny * k);
        let mut vertices: Vec<Point3<f64>> = Vec::new();
        let mut key: FxHashMap<(usize, usize), u32> = FxHashMap::default();
        let mut triangles: Vec<[u32; 3]> = Vec::new();
        let point_on = |a: usize, b: usize| {
            let (fa, fb) = (f[a] as f64, f[b] as f64);
            let w = fa / (fa - fb);
            let (pa, pb) = (self.pos(a), self.pos(b));
            Point3::new(
                pa.x + (pb.x - pa.x) * w,
                pa.y + (pb.y - pa.y) * w,
                pa.z + (pb.z - pa.z) * w,
            )
        };
        for k in 0..nz - 1 {
            for j in 0..ny - 1 {
                for i in 0..nx - 1 {
                    let c: [usize; 8] = CORNERS.map(|[a, b, d]| node(i + a, j + b, k + d));
                    let inside_count = c.iter().filter(|&&id| f[id] > 0.0).count();
                    if inside_count == 0 || inside_count == 8 {
                        continue;
                    }
                    for tet in TETS {
                        let v = tet.map(|q| c[q]);
                        let (mut ins, mut outs) = ([0usize; 4], [0usize; 4]);
                        let (mut ni, mut no) = (0, 0);
                        for &id in &v {
                            if f[id] > 0.0 {
                                ins[ni] = id;
                                ni += 1;
                            } else {
                                outs[no] = id;
                                no += 1;
                            }
                        }
                        if ni == 0 || no == 0 {
                            continue;
                        }
                        let mut edge_vertex = |a: usize, b: usize| -> u32 {
                            let kk = if a < b { (a, b) } else { (b, a) };
                            *key.entry(kk).or_insert_with(|| {
                                vertices.push(point_on(kk.0, kk.1));
                                (vertices.len() - 1) as u32
                            })
                        };
                        let mut tris = [[0u32; 3]; 2];
                        let nt = match (ni, no) {
                            (1, 3) => {
                                tris[0] = [
                                    edge_vertex(ins[0], outs[0]),
                                    edge_vertex(ins[0], outs[1]),
                                    edge_vertex(ins[0], outs[2]),
                                ];
                                1
                            }
                            (3, 1) => {
                                tris[0] = [
                                    edge_vertex(outs[0], ins[0]),
                                    edge_vertex(outs[0], ins[1]),
                                    edge_vertex(outs[0], ins[2]),
                                ];
                                1
                            }
                            _ => {
                                // a quad: in0–out0, in0–out1, in1–out1, in1–out0
                                let a = edge_vertex(ins[0], outs[0]);
                                let b = edge_vertex(ins[0], outs[1]);
                                let cc = edge_vertex(ins[1], outs[1]);
                                let d = edge_vertex(ins[1], outs[0]);
                                tris[0] = [a, b, cc];
                                tris[1] = [a, cc, d];
                                2
                            }
                        };
                        // orient each triangle to face out of f > 0
                        let centre = |ids: &[usize]| {
                            let mut q = Vector3::zeros();
                            for &id in ids {
                                q += self.pos(id).coords;
                            }
                            q / ids.len() as f64
                        };
                        let outward = centre(&outs[..no]) - centre(&ins[..ni]);
                        for tr in &tris[..nt] {
                            if tr[0] == tr[1] || tr[1] == tr[2] || tr[0] == tr[2] {
                                continue;
                            }
                            let [p0, p1, p2] = tr.map(|x| vertices[x as usize]);
                            let nrm = (p1 - p0).cross(&(p2 - p0));
                            triangles.push(if nrm.dot(&outward) < 0.0 {
                                [tr[0], tr[2], tr[1]]
                            } else {
                                *tr
                            });
                        }
                    }
                }
            }
        }
        let mut surf = Surface::new(vertices, triangles);
        let em = EdgeMap::build(&surf.triangles);
        let (comp, nc) = face_components(&em, surf.triangles.len());
        let mut size = vec![0usize; nc];
        for &c in &comp {
            size[c as usize] += 1;
        }
        let big = (0..nc).max_by_key(|&c| size[c]).unwrap_or(0) as u32;
        let keep: Vec<bool> = comp.iter().map(|&c| c == big).collect();
        surf.retain_faces(&keep);
        surf.remove_unused_vertices();
        if surf.triangles.is_empty() || !boundary_loops(&surf.triangles).is_empty() {
            return Err(ThickenError::Invalid(
                "the serosa level set is not closed (the grid does not hold the organ)".into(),
            ));
        }
        Ok((surf, nc.saturating_sub(1)))
    }
}

/// Keep node values off zero, so that no level-set vertex sits on a node
/// (which would leave degenerate triangles).
fn off_zero(v: f64, snap: f64) -> f32 {
    (if v.abs() < snap {
        if v < 0.0 {
            -snap
        } else {
            snap
        }
    } else {
        v
    }) as f32
}

/// The closed level set round the organ (before cutting and remeshing):
/// the boundary of {within t of the lumen, or in its cavity}, closed
/// morphologically with radius `r` (dilated by r, eroded by r), which
/// fills valleys narrower than about 2r between bulges of the serosa that
/// a mesh of edge r could not follow.
fn level_set(
    s: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    t: f64,
    h0: f64,
    r: f64,
    limit: usize,
) -> Result<(Surface, EnvelopeStats), ThickenError> {
    let grid = grid_for(s, t, h0, r, limit)?;
    let (h, n) = (grid.h, grid.len());
    let lumen = parry_mesh(&s.vertices, s.triangles.clone())?;
    let (mut dv, mut dt) = (Vec::new(), Vec::new());
    disc(s, inlet, &mut dv, &mut dt);
    disc(s, outlet, &mut dv, &mut dt);
    let discs = parry_mesh(&dv, dt)?;
    // the dilated organ's level is t + r
    let level = t + r;
    let band = level + 2.0 * h;
    let barrier = 0.51 * h;
    // distance to the lumen within the band (NaN beyond), and whether the
    // node is a barrier for the flood fill
    // The discs close the cavity, which is part of the organ: the dilation
    // pushes them out by r + h too, so that after the erosion the organ
    // still reaches a little past the end planes (where the cut takes it
    // off) instead of stopping short of them.
    let disc_reach = r + h;
    let (dist, disc_dist): (Vec<f32>, Vec<f32>) = (0..n)
        .into_par_iter()
        .map(|id| {
            let p = grid.pos(id);
            let d = lumen
                .project_local_point_and_get_location_with_max_dist(&p, false, band)
                .map(|(pr, _)| (pr.point - p).norm())
                .unwrap_or(f64::NAN);
            let dd = discs
                .project_local_point_and_get_location_with_max_dist(&p, false, disc_reach + 2.0 * h)
                .map(|(pr, _)| (pr.point - p).norm())
                .unwrap_or(f64::NAN);
            (d as f32, dd as f32)
        })
        .unzip();
    let wall: Vec<bool> = dist
        .iter()
        .zip(&disc_dist)
        .map(|(&d, &dd)| (d as f64) <= barrier || (dd as f64) <= barrier)
        .collect();
    let outside = flood_outside(&grid, &wall);
    drop(wall);
    // f > 0 inside the dilated organ (the cavity, or within t + r of the
    // lumen on either side)
    let snap = 0.02 * h;
    let f: Vec<f32> = (0..n)
        .into_par_iter()
        .map(|id| {
            let d = dist[id] as f64;
            let v = if d.is_nan() {
                if outside[id] {
                    level - band
                } else {
                    band
                }
            } else if outside[id] {
                level - d
            } else {
                level + d
            };
            let dd = disc_dist[id] as f64;
            let v = if outside[id] && !dd.is_nan() {
                v.max(disc_reach - dd)
            } else {
                v
            };
            off_zero(v, snap)
        })
        .collect();
    let band_nodes = dist.iter().filter(|d| !d.is_nan()).count();
    drop(dist);
    drop(disc_dist);
    drop(outside);
    let (dilated, mut dropped) = grid.march(&f)?;
    let stats = |pieces_dropped| EnvelopeStats {
        grid_spacing_cm: h,
        grid_nodes: n,
        band_nodes,
        pieces_dropped,
        serosa_triangles: 0,
        attempts: 0,
    };
    if !(r > 0.0) {
        return Ok((dilated, stats(dropped)));
    }
    let (closed, more) = erode(&grid, f, &dilated, r, snap)?;
    dropped += more;
    Ok((closed, stats(dropped)))
}

/// The grid round `s` for a wall `t` thick dilated by `r`, at step `h0`,
/// coarsened (by 1.25×, never past half the wall when `h0` is finer) until
/// it has at most `limit` nodes. A grid step above half the wall does not
/// resolve the wall: a surface whose extent needs more nodes than that (a
/// spike or a stray part far from the tube, or a wall very thin against
/// the organ) is refused at once, before any node is computed.
fn grid_for(s: &Surface, t: f64, h0: f64, r: f64, limit: usize) -> Result<Grid, ThickenError> {
    let bb = s
        .bounding_box()
        .ok_or_else(|| ThickenError::Invalid("empty surface".into()))?;
    let margin = t + r + 3.0 * h0;
    let lo = bb.min - Vector3::repeat(margin);
    let ext = bb.max - bb.min + Vector3::repeat(2.0 * margin);
    let dims = |h: f64| {
        [
            (ext.x / h).ceil() as usize + 1,
            (ext.y / h).ceil() as usize + 1,
            (ext.z / h).ceil() as usize + 1,
        ]
    };
    let nodes = |h: f64| dims(h).iter().map(|&d| d as f64).product::<f64>();
    if nodes(h0.max(0.5 * t)) > limit as f64 {
        return Err(ThickenError::NoFit(format!(
            "the distance method cannot build this wall: the surface spans {:.1} × {:.1} × {:.1} cm, and a grid fine \
             enough for a {t:.3} cm wall (a step of at most {:.3} cm) would need {:.0} M nodes, more than the {} M it may use. \
             A spike or a part far from the tube (repair's report lists what it kept), or a wall very thin for so large \
             an organ (`--set thicken.thickness=`); `--set thicken.grid={:.3}` allows a grid of up to {} M nodes (minutes)",
            ext.x,
            ext.y,
            ext.z,
            0.5 * t,
            nodes(h0.max(0.5 * t)) / 1e6,
            limit / 1_000_000,
            0.5 * t,
            MAX_NODES / 1_000_000
        )));
    }
    let mut h = h0;
    while nodes(h) > limit as f64 {
        h *= 1.25;
    }
    if h > 0.5 * t && h0 <= 0.5 * t {
        // coarsened past half the wall, which fits (checked above)
        h = 0.5 * t;
    }
    Ok(Grid {
        lo,
        h,
        dims: dims(h),
    })
}

/// The grid's nodes outside the organ: flooded from the grid's border
/// through the nodes that are not `wall`.
fn flood_outside(grid: &Grid, wall: &[bool]) -> Vec<bool> {
    let [nx, ny, nz] = grid.dims;
    let n = grid.len();
    let node = |i: usize, j: usize, k: usize| i + nx * (j + ny * k);
    let mut outside = vec![false; n];
    let mut queue = VecDeque::new();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1 {
                    let id = node(i, j, k);
                    if !wall[id] && !outside[id] {
                        outside[id] = true;
                        queue.push_back(id);
                    }
                }
            }
        }
    }
    while let Some(id) = queue.pop_front() {
        let (i, rest) = (id % nx, id / nx);
        let (j, k) = (rest % ny, rest / ny);
        let mut visit = |m: usize| {
            if !wall[m] && !outside[m] {
                outside[m] = true;
                queue.push_back(m);
            }
        };
        if i > 0 {
            visit(id - 1);
        }
        if i + 1 < nx {
            visit(id + 1);
        }
        if j > 0 {
            visit(id - nx);
        }
        if j + 1 < ny {
            visit(id + nx);
        }
        if k > 0 {
            visit(id - nx * ny);
        }
        if k + 1 < nz {
            visit(id + nx * ny);
        }
    }
    outside
}

/// The `dilated` surface (the zero level of `f` on `grid`) eroded by `r`:
/// the nodes at least `r` inside it, marched; and the pieces dropped.
fn erode(
    grid: &Grid,
    f: Vec<f32>,
    dilated: &Surface,
    r: f64,
    snap: f64,
) -> Result<(Surface, usize), ThickenError> {
    let m = parry_mesh(&dilated.vertices, dilated.triangles.clone())?;
    let reach = r + 2.0 * grid.h;
    let g: Vec<f32> = (0..grid.len())
        .into_par_iter()
        .map(|id| {
            let inside = f[id] > 0.0;
            let p = grid.pos(id);
            let d = m
                .project_local_point_and_get_location_with_max_dist(&p, false, reach)
                .map(|(pr, _)| (pr.point - p).norm())
                .unwrap_or(reach);
            let v = if inside { d - r } else { -(d + r) };
            off_zero(v, snap)
        })
        .collect();
    drop(f);
    grid.march(&g)
}

/// The wall: lumen faces (reversed, facing into the lumen), serosa faces,
/// and an annulus at each end zipped between the lumen's and the serosa's
/// rings.
fn assemble(
    s: &Surface,
    serosa: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    serosa_inlet: &[u32],
    serosa_outlet: &[u32],
) -> Result<Surface, ThickenError> {
    let nv = s.vertices.len() as u32;
    let mut vertices = s.vertices.clone();
    vertices.extend_from_slice(&serosa.vertices);
    let painted = s.groups.len() > 1;
    let mut groups = WallGroups::of(s);
    let mut triangles = Vec::new();
    let mut face_group = Vec::new();
    for (f, t) in s.triangles.iter().enumerate() {
        triangles.push([t[0], t[2], t[1]]);
        face_group.push(groups.lumen(f));
    }
    // a serosa face takes the painted group of the lumen face nearest it
    let nearest_lumen_face: Vec<u32> = if painted {
        let m = parry_mesh(&s.vertices, s.triangles.clone())?;
        serosa
            .triangles
            .par_iter()
            .map(|t| {
                let c = (serosa.vertices[t[0] as usize].coords
                    + serosa.vertices[t[1] as usize].coords
                    + serosa.vertices[t[2] as usize].coords)
                    / 3.0;
                m.project_local_point_and_get_location(&PPoint::from(c), false)
                    .1
                     .0
            })
            .collect()
    } else {
        vec![]
    };
    for (f, t) in serosa.triangles.iter().enumerate() {
        triangles.push([t[0] + nv, t[1] + nv, t[2] + nv]);
        face_group.push(groups.serosa(nearest_lumen_face.get(f).map_or(0, |&lf| lf as usize)));
    }
    for (e, outer, g) in [(inlet, serosa_inlet, 2u32), (outlet, serosa_outlet, 3u32)] {
        let outer: Vec<u32> = outer.iter().map(|&v| v + nv).collect();
        for tr in zip_annulus(&vertices, e, &e.ring, &outer)? {
            triangles.push(tr);
            face_group.push(g);
        }
    }
    let mut wall = Surface {
        vertices,
        triangles,
        face_group,
        groups: groups.names,
    };
    wall.remove_unused_vertices();
    Ok(wall)
}

/// Triangulate the planar annulus between an inner and an outer ring of the
/// same plane, facing along the end's normal (out of the tube): both rings
/// run the same way round, start at their closest pair, and are zipped
/// with the shorter of the two possible diagonals at each step (the
/// greedy contour stitching of Christiansen and Sederberg), which suits a
/// ring and its offset whatever their shape.
fn zip_annulus(
    vertices: &[Point3<f64>],
    e: &TubeEnd,
    inner: &[u32],
    outer: &[u32],
) -> Result<Vec<[u32; 3]>, ThickenError> {
    let c = Point3::from(e.centre);
    let n = Vector3::from(e.normal);
    if inner.len() < 3 || outer.len() < 3 {
        return Err(ThickenError::Invalid(format!(
            "an end ring of the {} end has fewer than three vertices",
            e.kind
        )));
    }
    // counter-clockwise about n
    let ccw = |ring: &[u32]| -> Vec<u32> {
        let mut r: Vec<u32> = ring.to_vec();
        let area: f64 = (0..r.len())
            .map(|i| {
                let a = vertices[r[i] as usize] - c;
                let b = vertices[r[(i + 1) % r.len()] as usize] - c;
                a.cross(&b).dot(&n)
            })
            .sum();
        if area < 0.0 {
            r.reverse();
        }
        r
    };
    let ri = ccw(inner);
    let mut ro = ccw(outer);
    let p = |v: u32| vertices[v as usize];
    let start = (0..ro.len())
        .min_by(|&a, &b| {
            (p(ro[a]) - p(ri[0]))
                .norm()
                .total_cmp(&(p(ro[b]) - p(ri[0])).norm())
        })
        .unwrap_or(0);
    ro.rotate_left(start);
    let (ni, no) = (ri.len(), ro.len());
    let mut tris = Vec::with_capacity(ni + no);
    let (mut i, mut j) = (0usize, 0usize);
    while i < ni || j < no {
        let (a, b) = (ri[i % ni], ro[j % no]);
        let (a1, b1) = (ri[(i + 1) % ni], ro[(j + 1) % no]);
        let advance_inner = if i == ni {
            false
        } else if j == no {
            true
        } else {
            (p(a1) - p(b)).norm() <= (p(a) - p(b1)).norm()
        };
        // both rings counter-clockwise about n, the outer one to the right
        // of the inner one's edges: these corner orders face along n
        if advance_inner {
            tris.push([a, b, a1]);
            i += 1;
        } else {
            tris.push([a, b, b1]);
            j += 1;
        }
    }
    Ok(tris)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::open::{open, OpenParams};
    use crate::samples::{generate, SampleParams, Shape};
    use crate::thicken::{thicken, ThickenParams};

    fn straight(edge: f64) -> Surface {
        let p = SampleParams {
            length: 12.0,
            edge,
            ..Shape::Colon.defaults()
        };
        generate(&p).unwrap().surface
    }

    #[test]
    fn ends_within_a_wall_of_each_other_do_not_fit_and_say_so() {
        // the U-loop's two ends lie side by side, their lumens 1 cm apart:
        // a 0.8 cm wall round both merges across the gap, so no cut at an
        // end plane leaves two end rings; that is the user's to fix (a
        // thinner wall, ends cut further in), not an internal failure
        let p = crate::samples::SampleParams {
            capped: false,
            ..crate::samples::Shape::ULoop.defaults()
        };
        let mut s = crate::samples::generate(&p).unwrap().surface;
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        match thicken_by_distance(&s, &ends.inlet, &ends.outlet, 0.8, 0.0) {
            Err(ThickenError::NoFit(why)) => assert!(
                why.contains("thickness") || why.contains("cut_planes") || why.contains("grid"),
                "{why}"
            ),
            Err(e) => panic!("expected a wall that does not fit, got {e}"),
            Ok(_) => panic!("a wall across the gap between the two ends was built"),
        }
        // a wall that fits the gap is built
        thicken_by_distance(&s, &ends.inlet, &ends.outlet, 0.3, 0.0).unwrap();
    }

    /// The automatic grids of all attempts share one budget: with it spent,
    /// the next wall is refused at once and the refusal says why; a fresh
    /// budget builds the same wall.
    #[test]
    fn attempts_sharing_a_spent_node_budget_are_refused_at_once() {
        let mut s = straight(0.3);
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let mut budget = NodeBudget::default();
        thicken_by_distance_within(&s, &ends.inlet, &ends.outlet, 0.5, 0.0, &mut budget).unwrap();
        let spent = AUTO_NODES as f64 / 1e6 - budget.left_millions();
        assert!(spent > 0.0 && budget.left_millions() > 0.0, "{budget:?}");
        // what is left does not cover a grid for a wall four times thinner
        budget.left = 1000.0;
        match thicken_by_distance_within(&s, &ends.inlet, &ends.outlet, 0.125, 0.0, &mut budget) {
            Err(ThickenError::NoFit(why)) => {
                assert!(
                    why.contains("grid budget") && why.contains("thicken.grid"),
                    "{why}"
                )
            }
            Err(e) => panic!("expected the spent budget to refuse, got {e}"),
            Ok(_) => panic!("built a wall with the budget spent"),
        }
        assert_eq!(budget.left, 1000.0, "a refused attempt spends nothing");
        thicken_by_distance(&s, &ends.inlet, &ends.outlet, 0.5, 0.0).unwrap();
    }

    /// A surface far larger than the wall can be sampled on (a spike, or a
    /// stray part 80 cm off) is refused before any grid node is computed,
    /// with the extent and the nodes it would need; the same tube without
    /// it is built.
    #[test]
    fn a_surface_too_large_for_the_walls_grid_is_refused_at_once() {
        let mut s = straight(0.3);
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let mut spiked = s.clone();
        let n = spiked.vertices.len() as u32;
        for p in [[80.0, 0.0, 0.0], [80.0, 0.1, 0.0], [80.0, 0.0, 0.1]] {
            spiked.vertices.push(Point3::new(p[0], p[1], p[2]));
        }
        spiked.triangles.push([n, n + 1, n + 2]);
        spiked.face_group.push(0);
        match thicken_by_distance(&spiked, &ends.inlet, &ends.outlet, 0.05, 0.0) {
            Err(ThickenError::NoFit(why)) => {
                assert!(
                    why.contains("M nodes") && why.contains("spans 80."),
                    "{why}"
                )
            }
            Err(e) => panic!("expected a refusal for the grid's size, got {e}"),
            Ok(_) => panic!("built"),
        }
        thicken_by_distance(&s, &ends.inlet, &ends.outlet, 0.5, 0.0).unwrap();
    }

    #[test]
    fn a_straight_tube_gets_a_wall_of_the_asked_thickness() {
        let mut s = straight(0.3);
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let (w, r, st) = thicken_by_distance(&s, &ends.inlet, &ends.outlet, 0.5, 0.0).unwrap();
        assert_eq!(&w.groups[..4], ["lumen", "serosa", "inlet", "outlet"]);
        assert!(w.group_face_counts().iter().all(|&c| c > 0));
        assert!(st.attempts >= 1 && st.grid_nodes > 0);
        // the level set of a cylinder is the cylinder r + t: the annulus
        // volume, within 3 % (grid, remeshing and the end cuts)
        let exact = std::f64::consts::PI * (3.0f64.powi(2) - 2.5f64.powi(2)) * 12.0;
        assert!(
            (r.volume_cm3 / exact - 1.0).abs() < 0.03,
            "{} vs {exact}",
            r.volume_cm3
        );
        for (q, t) in measured_thickness(&w) {
            if q.x > 1.0 && q.x < 11.0 {
                assert!((t / 0.5 - 1.0).abs() < 0.05, "thickness {t} at {q:?}");
            }
        }
        // both end annuli lie in their rings' planes
        for (g, e) in [(2u32, &ends.inlet), (3u32, &ends.outlet)] {
            let (c, n) = (Point3::from(e.centre), Vector3::from(e.normal));
            for (f, t) in w.triangles.iter().enumerate() {
                if w.face_group[f] == g {
                    for &v in t {
                        let off = (w.vertices[v as usize] - c).dot(&n).abs();
                        assert!(off < 0.02, "an end face corner {off} cm off its plane");
                    }
                }
            }
        }
    }

    /// Painted groups reach the serosa above them: each serosa face takes
    /// the group of the lumen face nearest it.
    #[test]
    fn painted_bands_cover_the_serosa_above_them() {
        let p = SampleParams {
            length: 12.0,
            edge: 0.3,
            bands: 3,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let (w, _, _) = thicken_by_distance(&s, &ends.inlet, &ends.outlet, 0.5, 0.0).unwrap();
        let counts = w.group_face_counts();
        for b in 1..=3 {
            for side in ["lumen", "serosa"] {
                let name = format!("{side}/band{b}");
                let g = w.groups.iter().position(|x| *x == name).unwrap();
                assert!(counts[g] > 0, "{name} is empty");
                // every face of the group lies over its band (a third of
                // the 12 cm each, along x)
                let (lo, hi) = (4.0 * (b - 1) as f64, 4.0 * b as f64);
                for (f, t) in w.triangles.iter().enumerate() {
                    if w.face_group[f] as usize == g {
                        let x = t.iter().map(|&v| w.vertices[v as usize].x).sum::<f64>() / 3.0;
                        assert!(x > lo - 0.4 && x < hi + 0.4, "{name} face at x = {x}");
                    }
                }
            }
        }
        // the plain groups are only the ends now
        assert_eq!(counts[0] + counts[1], 0);
    }

    /// A lumen with a thin annular fold (a haustral fold, one or two
    /// vertex rows wide): the fold is filled with wall, which is nowhere
    /// thinner than asked.
    #[test]
    fn a_thin_fold_of_the_lumen_is_filled_with_wall() {
        let mut s = straight(0.25);
        let (amp, width, x0) = (1.0, 0.12, 6.0);
        for p in s.vertices.iter_mut() {
            let rr = (p.y * p.y + p.z * p.z).sqrt();
            if rr > 0.0 {
                let k = (2.5 - amp * (-((p.x - x0) / width).powi(2)).exp()) / rr;
                p.y *= k;
                p.z *= k;
            }
        }
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let (w, r, _) = thicken_by_distance(&s, &ends.inlet, &ends.outlet, 0.5, 0.0).unwrap();
        let th = measured_thickness(&w);
        let inner: Vec<f64> = th
            .iter()
            .filter(|(q, _)| q.x > 1.0 && q.x < 11.0)
            .map(|(_, t)| *t)
            .collect();
        let lo = inner.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = inner.iter().copied().fold(0.0, f64::max);
        assert!(lo > 0.45, "thinnest {lo}");
        // the fold's tip is a full fold height from the serosa
        assert!(hi > 0.5 + 0.8 * amp, "thickest {hi}");
        // more wall than the same tube without the fold
        let mut plain = straight(0.25);
        let pe = open(&mut plain, &OpenParams::default()).unwrap();
        let (_, rp, _) = thicken_by_distance(&plain, &pe.inlet, &pe.outlet, 0.5, 0.0).unwrap();
        assert!(
            r.volume_cm3 > rp.volume_cm3,
            "{} vs {}",
            r.volume_cm3,
            rp.volume_cm3
        );
        // the normal offset does not fill it: it thins the wall there or fails
        if let Ok((_, ro)) = thicken(&s, &ends.inlet, &ends.outlet, &ThickenParams::default()) {
            assert!(ro.max_thickness_cm < hi, "{} vs {hi}", ro.max_thickness_cm);
        }
    }
}
