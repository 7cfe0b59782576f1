//! Cutting a surface with a plane along one closed contour.
//!
//! A plane meets a tube's surface in one or more closed curves: the
//! cross-section around the axis, and others where a neighbouring loop of a
//! coiled tube, a pouch or a fold crosses the same plane. On a surface of
//! genus 0 (a tube, open or capped), every simple closed curve separates the
//! surface in two (Jordan). So cutting along the one contour that goes round
//! the axis, and removing the side that holds the end's tip, always
//! separates the end, wherever else the plane crosses the surface: the other
//! crossings are left alone, and no side-of-the-plane test is needed.

use crate::mesh::Surface;
use crate::topology::{boundary_loops, flood_faces, EdgeMap};
use nalgebra::{Point3, Vector3};
use std::f64::consts::PI;

/// A plane cut closer than this fraction of an edge's length to one of its
/// ends moves that end onto the plane instead (no sliver beside the ring).
pub(crate) const SNAP: f64 = 0.15;

/// Why a contour cut failed.
#[derive(Debug, Clone, PartialEq)]
pub enum ContourCutError {
    /// The tip is not on the positive side of the plane.
    TipBehind,
    /// The plane meets the surface in no closed curve.
    NoClosedContour,
    /// Every closed contour tried leaves the tip with more than half of the
    /// surface (the plane does not cut an end off); `faces` of `of` would go.
    NotAnEnd { faces: usize, of: usize },
}

/// Split every face of `in_strip` that the plane (signed distances `d`)
/// crosses, adding the crossing points as vertices (shared between the two
/// faces of an edge) marked in `on_plane`; returns the faces added. `d` and
/// `on_plane` grow with the vertices. A vertex with `d == 0` is on the plane.
pub(crate) fn split_crossing_faces(
    s: &mut Surface,
    d: &mut Vec<f64>,
    on_plane: &mut Vec<bool>,
    in_strip: &[bool],
) -> usize {
    let mut cut_vertex: rustc_hash::FxHashMap<(u32, u32), u32> = Default::default();
    let mut added = 0;
    for f in 0..in_strip.len() {
        if !in_strip[f] {
            continue;
        }
        let t = s.triangles[f];
        let ds = [d[t[0] as usize], d[t[1] as usize], d[t[2] as usize]];
        let crosses = ds.iter().any(|&x| x > 0.0) && ds.iter().any(|&x| x < 0.0);
        if !crosses {
            continue;
        }
        let mut split = |a: u32, b: u32, s: &mut Surface, d: &mut Vec<f64>, on: &mut Vec<bool>| {
            let key = if a < b { (a, b) } else { (b, a) };
            *cut_vertex.entry(key).or_insert_with(|| {
                let (da, db) = (d[a as usize], d[b as usize]);
                let tpar = da / (da - db);
                let p = s.vertices[a as usize]
                    + (s.vertices[b as usize] - s.vertices[a as usize]) * tpar;
                s.vertices.push(p);
                d.push(0.0);
                on.push(true);
                (s.vertices.len() - 1) as u32
            })
        };
        let g = s.face_group[f];
        // rotate so that corner 0 is the one alone on its side (or on the plane)
        let k = (0..3)
            .find(|&k| {
                let (x, y, z) = (ds[k], ds[(k + 1) % 3], ds[(k + 2) % 3]);
                (x == 0.0 && y * z < 0.0) || (x * y < 0.0 && x * z < 0.0)
            })
            .unwrap_or(0);
        let (a, b, c) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
        if ds[k] == 0.0 {
            // the plane passes through a and crosses bc
            let m = split(b, c, s, d, on_plane);
            s.triangles[f] = [a, b, m];
            s.triangles.push([a, m, c]);
            s.face_group.push(g);
            added += 1;
        } else {
            let m1 = split(a, b, s, d, on_plane);
            let m2 = split(a, c, s, d, on_plane);
            s.triangles[f] = [a, m1, m2];
            s.triangles.push([m1, b, c]);
            s.triangles.push([m1, c, m2]);
            s.face_group.push(g);
            s.face_group.push(g);
            added += 2;
        }
    }
    added
}

/// One closed curve where the plane meets the surface: the faces it runs
/// through and its points (edge crossings, in order).
struct Contour {
    faces: Vec<usize>,
    points: Vec<Point3<f64>>,
}

/// The closed curves where the plane (signed distances `d`, a vertex with
/// `d > 0` on the positive side, any other on the negative) meets the
/// surface. Curves that run into the surface's boundary are not closed and
/// are left out.
fn closed_contours(s: &Surface, em: &EdgeMap, d: &[f64]) -> Vec<Contour> {
    let pos = |v: u32| d[v as usize] > 0.0;
    let crossing_edge = |e: usize| {
        let [a, b] = em.edges[e];
        pos(a) != pos(b)
    };
    let point_on = |e: usize| {
        let [a, b] = em.edges[e];
        let (da, db) = (d[a as usize], d[b as usize]);
        let t = da / (da - db);
        s.vertices[a as usize] + (s.vertices[b as usize] - s.vertices[a as usize]) * t
    };
    let n_faces = s.triangles.len();
    let mut seen = vec![false; n_faces];
    let mut out = Vec::new();
    for f0 in 0..n_faces {
        if seen[f0] {
            continue;
        }
        let edges_of = |f: usize| -> Vec<usize> {
            (0..3)
                .map(|k| em.edge_of[3 * f + k] as usize)
                .filter(|&e| crossing_edge(e))
                .collect()
        };
        let start_edges = edges_of(f0);
        if start_edges.len() != 2 {
            continue;
        }
        // walk from f0 across its second crossing edge until back at f0
        let mut faces = vec![f0];
        let mut points = vec![point_on(start_edges[0])];
        seen[f0] = true;
        let mut f = f0;
        let mut e = start_edges[1];
        let closed = loop {
            points.push(point_on(e));
            let uses = em.half_edges(e);
            if uses.len() != 2 {
                break false; // the boundary, or a non-manifold edge
            }
            let g = uses
                .iter()
                .map(|&h| (h / 3) as usize)
                .find(|&g| g != f)
                .unwrap_or(f);
            if g == f0 {
                break true;
            }
            if seen[g] {
                break false;
            }
            let ge = edges_of(g);
            if ge.len() != 2 {
                break false;
            }
            seen[g] = true;
            faces.push(g);
            e = if ge[0] == e { ge[1] } else { ge[0] };
            f = g;
        };
        if closed {
            points.pop(); // the walk ends on the first point again
            out.push(Contour { faces, points });
        }
    }
    out
}

/// How many times `pts` (a closed polygon) winds around `o` in the plane
/// of normal `n`.
fn winding(pts: &[Point3<f64>], o: Point3<f64>, n: Vector3<f64>) -> f64 {
    let e1 = n
        .cross(&if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        })
        .normalize();
    let e2 = n.cross(&e1);
    let angle = |p: &Point3<f64>| {
        let q = p - o;
        q.dot(&e2).atan2(q.dot(&e1))
    };
    let mut total = 0.0;
    for i in 0..pts.len() {
        let (a, b) = (angle(&pts[i]), angle(&pts[(i + 1) % pts.len()]));
        let mut da = b - a;
        while da > PI {
            da -= 2.0 * PI;
        }
        while da < -PI {
            da += 2.0 * PI;
        }
        total += da;
    }
    total / (2.0 * PI)
}

/// The centre (by length along the curve) and mean radius of the closed
/// curve where the plane (o, n) meets the surface round `o` (the nearest
/// such curve), if there is one.
pub fn section_centre(s: &Surface, o: Point3<f64>, n: Vector3<f64>) -> Option<(Point3<f64>, f64)> {
    let n = n.try_normalize(0.0)?;
    let d: Vec<f64> = s.vertices.iter().map(|p| (p - o).dot(&n)).collect();
    let em = EdgeMap::build(&s.triangles);
    let best = closed_contours(s, &em, &d)
        .into_iter()
        .filter(|c| winding(&c.points, o, n).abs() > 0.5)
        .min_by(|a, b| {
            let mean = |c: &Contour| {
                c.points.iter().map(|p| (p - o).norm()).sum::<f64>() / c.points.len() as f64
            };
            mean(a).total_cmp(&mean(b))
        })?;
    let pts = &best.points;
    let (mut sum, mut len) = (Vector3::zeros(), 0.0);
    for i in 0..pts.len() {
        let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
        let l = (b - a).norm();
        sum += (a.coords + b.coords) * (0.5 * l);
        len += l;
    }
    if !(len > 0.0) {
        return None;
    }
    let c = Point3::from(sum / len);
    let r = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / pts.len() as f64;
    Some((c, r))
}

/// Cut `s` with the plane (o, n) along the one closed contour that goes
/// round `o` (of those that do, the one closest to it; when none does, the
/// closest), and remove the side of that contour that holds `tip` (which
/// must be beyond the plane). Returns the new ring (the contour, in order)
/// and the number of faces added. Contours are tried from the best; one
/// whose tip side is more than half the surface is passed over.
pub fn contour_cut(
    s: &mut Surface,
    o: Point3<f64>,
    n: Vector3<f64>,
    tip: u32,
) -> Result<(Vec<u32>, usize), ContourCutError> {
    let n = n.normalize();
    let d0: Vec<f64> = s.vertices.iter().map(|p| (p - o).dot(&n)).collect();
    if d0.get(tip as usize).is_none_or(|&x| x <= 0.0) {
        return Err(ContourCutError::TipBehind);
    }
    let em = EdgeMap::build(&s.triangles);
    let mut contours = closed_contours(s, &em, &d0);
    if contours.is_empty() {
        return Err(ContourCutError::NoClosedContour);
    }
    let key = |c: &Contour| {
        let around = winding(&c.points, o, n).abs() > 0.5;
        let mean = c.points.iter().map(|p| (p - o).norm()).sum::<f64>() / c.points.len() as f64;
        (!around, mean)
    };
    contours.sort_by(|a, b| {
        let (ka, kb) = (key(a), key(b));
        ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
    });
    // only contours round the point are cross-sections of this end (the
    // nearest first: a nested inner wall before the outer one); with none,
    // the nearest of all
    let around = contours.iter().filter(|c| !key(c).0).count();
    let tried = if around > 0 { around.min(4) } else { 1 };
    let mut worst = None;
    for c in contours.iter().take(tried) {
        let mut trial = s.clone();
        match cut_along(&mut trial, n, &d0, c, tip) {
            Ok(r) => {
                *s = trial;
                return Ok(r);
            }
            Err(e) => {
                worst.get_or_insert(e);
            }
        }
    }
    Err(worst.unwrap_or(ContourCutError::NoClosedContour))
}

/// Split the faces of one contour (snapping near corners onto the plane
/// where that touches no other contour) and remove the tip's side.
fn cut_along(
    s: &mut Surface,
    n: Vector3<f64>,
    d0: &[f64],
    c: &Contour,
    tip: u32,
) -> Result<(Vec<u32>, usize), ContourCutError> {
    let n_faces = s.triangles.len();
    let mut d = d0.to_vec();
    let mut in_strip = vec![false; n_faces];
    for &f in &c.faces {
        in_strip[f] = true;
    }
    // faces around each vertex, to check that a snapped corner's crossing
    // faces all belong to this contour
    let mut faces_of: Vec<Vec<usize>> = vec![Vec::new(); s.vertices.len()];
    for (f, t) in s.triangles.iter().enumerate() {
        for &v in t {
            faces_of[v as usize].push(f);
        }
    }
    let mut on_boundary = vec![false; s.vertices.len()];
    for lp in boundary_loops(&s.triangles) {
        for v in lp {
            on_boundary[v as usize] = true;
        }
    }
    let pos = |v: usize, d: &[f64]| d[v] > 0.0;
    let crosses = |f: usize, d: &[f64]| {
        let t = s.triangles[f];
        let p = t.iter().filter(|&&v| pos(v as usize, d)).count();
        p == 1 || p == 2
    };
    let mut snap = vec![false; s.vertices.len()];
    for &f in &c.faces {
        let t = s.triangles[f];
        for k in 0..3 {
            let (a, b) = (t[k] as usize, t[(k + 1) % 3] as usize);
            if pos(a, &d) == pos(b, &d) {
                continue;
            }
            let tpar = d[a] / (d[a] - d[b]);
            let v = if tpar < SNAP {
                a
            } else if tpar > 1.0 - SNAP {
                b
            } else {
                continue;
            };
            if v as u32 != tip
                && !on_boundary[v]
                && faces_of[v].iter().all(|&g| in_strip[g] || !crosses(g, &d))
            {
                snap[v] = true;
            }
        }
    }
    // no face may lie in the plane: of three snapped corners, the farthest stays
    for &f in &c.faces {
        let t = s.triangles[f];
        if t.iter().all(|&v| snap[v as usize]) {
            if let Some(&far) = t
                .iter()
                .max_by(|&&a, &&b| d[a as usize].abs().total_cmp(&d[b as usize].abs()))
            {
                snap[far as usize] = false;
            }
        }
    }
    let mut on_plane = vec![false; s.vertices.len()];
    for v in 0..s.vertices.len() {
        if snap[v] {
            s.vertices[v] -= n * d[v];
            d[v] = 0.0;
            on_plane[v] = true;
        }
    }
    let mut strip = in_strip.clone();
    // faces around a snapped corner may now cross through it
    for v in 0..snap.len() {
        if snap[v] {
            for &g in &faces_of[v] {
                strip[g] = true;
            }
        }
    }
    let added = split_crossing_faces(s, &mut d, &mut on_plane, &strip);
    // flood from the tip's faces, never across an edge with both ends on
    // this contour
    let em2 = EdgeMap::build(&s.triangles);
    let nf = s.triangles.len();
    let mut remove: Vec<bool> = (0..nf).map(|f| s.triangles[f].contains(&tip)).collect();
    if !remove.iter().any(|&r| r) {
        return Err(ContourCutError::TipBehind);
    }
    crate::topology::flood_faces(&em2, &mut remove, |e, _| {
        let [a, b] = em2.edges[e];
        !(on_plane[a as usize] && on_plane[b as usize])
    });
    let removed = remove.iter().filter(|&&r| r).count();
    if removed * 2 > nf {
        return Err(ContourCutError::NotAnEnd {
            faces: removed,
            of: nf,
        });
    }
    let keep: Vec<bool> = remove.iter().map(|r| !r).collect();
    s.retain_faces(&keep);
    let ring = boundary_loops(&s.triangles)
        .into_iter()
        .filter(|l| l.iter().all(|&v| on_plane[v as usize]))
        .max_by_key(|l| l.len())
        .ok_or(ContourCutError::NoClosedContour)?;
    Ok((ring, added))
}

/// Why a region cut failed: `why`, at the `end` it was cutting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("cutting the {end} end failed: {why}")]
pub struct RegionCutError {
    pub end: &'static str,
    pub why: String,
}

/// Snap vertices close to the plane onto it: very close ones, and those
/// where the plane would cut an edge within SNAP of its length from
/// them (that cut would leave a sliver of a triangle beside the ring).
/// Returns each vertex's signed distance from the plane after the snap,
/// and which vertices lie on it within `in_region`.
fn snap_to_plane(
    s: &mut Surface,
    o: Point3<f64>,
    n: Vector3<f64>,
    eps: f64,
    in_region: &dyn Fn(&Point3<f64>) -> bool,
) -> (Vec<f64>, Vec<bool>) {
    let mut d: Vec<f64> = s.vertices.iter().map(|p| (p - o).dot(&n)).collect();
    let mut snap: Vec<bool> = d.iter().map(|dv| dv.abs() < eps).collect();
    for t in &s.triangles {
        for k in 0..3 {
            let (a, b) = (t[k] as usize, t[(k + 1) % 3] as usize);
            let (da, db) = (d[a], d[b]);
            if da * db < 0.0 {
                let tpar = da / (da - db);
                if tpar < SNAP {
                    snap[a] = true;
                } else if tpar > 1.0 - SNAP {
                    snap[b] = true;
                }
            }
        }
    }
    // no face may end up lying in the plane: of three snapped corners, the
    // farthest stays
    for t in &s.triangles {
        if t.iter().all(|&v| snap[v as usize]) {
            if let Some(&far) = t
                .iter()
                .max_by(|&&a, &&b| d[a as usize].abs().total_cmp(&d[b as usize].abs()))
            {
                if d[far as usize].abs() >= eps {
                    snap[far as usize] = false;
                }
            }
        }
    }
    // boundary vertices stay: one moved onto the plane would pinch the
    // new ring to an old boundary
    for lp in boundary_loops(&s.triangles) {
        for v in lp {
            if d[v as usize].abs() >= eps {
                snap[v as usize] = false;
            }
        }
    }
    for (v, dv) in d.iter_mut().enumerate() {
        if snap[v] && in_region(&s.vertices[v]) {
            s.vertices[v] -= n * *dv;
            *dv = 0.0;
        }
    }
    let mut on_plane = vec![false; s.vertices.len()];
    for (v, &dv) in d.iter().enumerate() {
        on_plane[v] = dv == 0.0 && in_region(&s.vertices[v]);
    }
    (d, on_plane)
}

/// Cut `s` with the plane (o, n) within `region` of its axis line and
/// remove the part that holds `tip`, made of faces whose corners are all
/// `removable`; returns the new ring and the number of faces added.
pub fn plane_cut_within(
    s: &mut Surface,
    o: Point3<f64>,
    n: Vector3<f64>,
    region: f64,
    tip: u32,
    end: &'static str,
    removable: &dyn Fn(&Point3<f64>) -> bool,
) -> Result<(Vec<u32>, usize), RegionCutError> {
    let eps = 1e-3 * s.mean_edge_length();
    let in_region = |p: &Point3<f64>| {
        let d = p - o;
        (d - n * d.dot(&n)).norm() < region
    };
    let (mut d, mut on_plane) = snap_to_plane(s, o, n, eps, &in_region);
    let n_faces = s.triangles.len();
    // The strip of faces to split: crossing faces near the axis, grown
    // through the edges that cross the plane. Every crossing edge of the
    // strip then has both its faces in the strip, so the split is
    // conforming; another part of the surface that the plane crosses
    // (a neighbouring limb) is a separate strip and is left alone.
    let crossing = |t: &[u32; 3], d: &[f64]| {
        t.iter().any(|&v| d[v as usize] > 0.0) && t.iter().any(|&v| d[v as usize] < 0.0)
    };
    let em0 = EdgeMap::build(&s.triangles);
    let mut in_strip: Vec<bool> = (0..n_faces)
        .map(|f| {
            let t = s.triangles[f];
            crossing(&t, &d) && t.iter().all(|&v| in_region(&s.vertices[v as usize]))
        })
        .collect();
    flood_faces(&em0, &mut in_strip, |e, _| {
        let [a, b] = em0.edges[e];
        d[a as usize] * d[b as usize] < 0.0
    });
    let mut added = split_crossing_faces(s, &mut d, &mut on_plane, &in_strip);
    // flood from the tip's faces without crossing edges on the plane
    let em = EdgeMap::build(&s.triangles);
    let mut remove: Vec<bool> = (0..s.triangles.len())
        .map(|f| s.triangles[f].contains(&tip))
        .collect();
    if !remove.iter().any(|&r| r) || d[tip as usize] <= 0.0 {
        return Err(RegionCutError {
            end,
            why: "the tip is not beyond the cut plane".into(),
        });
    }
    // faces on the tip's side of the plane (all faces crossing it near the
    // axis were split above, so the ring is a barrier), near the axis only:
    // a part of the surface beyond the plane but outside the region (the
    // next loop of a coiled tube) is never the cap
    let beyond = |f: usize, d: &[f64]| {
        let t = s.triangles[f];
        d[t[0] as usize] + d[t[1] as usize] + d[t[2] as usize] > 0.0
            && t.iter().all(|&v| {
                let p = &s.vertices[v as usize];
                in_region(p) && removable(p)
            })
    };
    flood_faces(&em, &mut remove, |_, g| beyond(g, &d));
    let removed = remove.iter().filter(|&&r| r).count();
    if removed * 2 > s.triangles.len() {
        return Err(RegionCutError {
            end,
            why: format!(
                "the cut did not separate the cap ({removed} of {} faces would go)",
                s.triangles.len()
            ),
        });
    }
    let keep: Vec<bool> = remove.iter().map(|r| !r).collect();
    s.retain_faces(&keep);
    // the new ring: the boundary loop made of on-plane vertices
    let ring = boundary_loops(&s.triangles)
        .into_iter()
        .filter(|l| l.iter().all(|&v| on_plane[v as usize]))
        .max_by_key(|l| l.len())
        .ok_or_else(|| RegionCutError {
            end,
            why: "the cut left no closed ring".into(),
        })?;
    // Where the surface crosses the plane more than once near the axis (a
    // fold reaching past it), the cut leaves small islands: close them flat.
    // (small ones only: a cut across two nested walls leaves two rings)
    let ring_length = crate::ops::holes::loop_perimeter(s, &ring);
    let islands: Vec<Vec<u32>> = boundary_loops(&s.triangles)
        .into_iter()
        .filter(|l| {
            l.iter().all(|&v| on_plane[v as usize])
                && !l.contains(&ring[0])
                && crate::ops::holes::loop_perimeter(s, l) < 0.5 * ring_length
        })
        .collect();
    for lp in &islands {
        let group = (0..s.triangles.len())
            .find(|&f| s.triangles[f].contains(&lp[0]))
            .map_or(0, |f| s.face_group[f]);
        added += crate::ops::holes::fill_membrane(s, lp, group, true);
    }
    let ring = merge_short_ring_edges(s, ring);
    Ok((ring, added))
}

/// Ring edges shorter than this fraction of the ring's median are merged.
const SHORT_RING_EDGE: f64 = 0.25;

/// Merge the ends of ring edges much shorter than the ring's median edge
/// (a cut through a cluster of short edges leaves them): the pair becomes
/// one vertex at their midpoint, still on the plane, and the one face on
/// that edge goes. An edge is kept when merging would pinch the surface
/// (its ends share another neighbour) or flip a face.
pub fn merge_short_ring_edges(s: &mut Surface, mut ring: Vec<u32>) -> Vec<u32> {
    let len =
        |s: &Surface, a: u32, b: u32| (s.vertices[a as usize] - s.vertices[b as usize]).norm();
    let mut lens: Vec<f64> = (0..ring.len())
        .map(|i| len(s, ring[i], ring[(i + 1) % ring.len()]))
        .collect();
    lens.sort_by(f64::total_cmp);
    let Some(&median) = lens.get(lens.len() / 2) else {
        return ring;
    };
    let min_len = SHORT_RING_EDGE * median;
    let mut faces_of: Vec<Vec<usize>> = vec![Vec::new(); s.vertices.len()];
    for (f, t) in s.triangles.iter().enumerate() {
        for &v in t {
            faces_of[v as usize].push(f);
        }
    }
    let mut dead = vec![false; s.triangles.len()];
    let mut i = 0;
    while i < ring.len() && ring.len() > 3 {
        let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
        if len(s, a, b) >= min_len {
            i += 1;
            continue;
        }
        let live = |v: u32, dead: &[bool]| -> Vec<usize> {
            faces_of[v as usize]
                .iter()
                .copied()
                .filter(|&f| !dead[f])
                .collect()
        };
        let (fa, fb) = (live(a, &dead), live(b, &dead));
        let shared: Vec<usize> = fa.iter().copied().filter(|f| fb.contains(f)).collect();
        let nbrs = |fs: &[usize], v: u32| -> Vec<u32> {
            let mut n: Vec<u32> = fs
                .iter()
                .flat_map(|&f| s.triangles[f])
                .filter(|&u| u != v)
                .collect();
            n.sort_unstable();
            n.dedup();
            n
        };
        let (na, nbv) = (nbrs(&fa, a), nbrs(&fb, b));
        let common = na.iter().filter(|u| **u != b && nbv.contains(u)).count();
        let mid = nalgebra::center(&s.vertices[a as usize], &s.vertices[b as usize]);
        let flips = fa
            .iter()
            .chain(&fb)
            .filter(|f| !shared.contains(f))
            .any(|&f| {
                let t = s.triangles[f];
                let before = s.face_normal_scaled(f);
                let p: Vec<Point3<f64>> = t
                    .iter()
                    .map(|&v| {
                        if v == a || v == b {
                            mid
                        } else {
                            s.vertices[v as usize]
                        }
                    })
                    .collect();
                let after = (p[1] - p[0]).cross(&(p[2] - p[0]));
                after.dot(&before) <= 0.0
            });
        if shared.len() != 1 || common != 1 || flips {
            i += 1;
            continue;
        }
        s.vertices[a as usize] = mid;
        dead[shared[0]] = true;
        for &f in &fb {
            if !dead[f] {
                for v in s.triangles[f].iter_mut() {
                    if *v == b {
                        *v = a;
                    }
                }
                faces_of[a as usize].push(f);
            }
        }
        ring.remove((i + 1) % ring.len());
        if (i + 1) > ring.len() {
            i = ring.len().saturating_sub(1);
        }
    }
    if dead.iter().any(|&d| d) {
        let keep: Vec<bool> = dead.iter().map(|d| !d).collect();
        s.retain_faces(&keep);
    }
    ring
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topology::face_components;

    fn revolve(profile: &[(f64, f64)], pole: Option<f64>, m: usize) -> Surface {
        crate::samples::revolve_z(profile, m, pole, false)
    }

    /// A stem of radius 1 (open at z = 0) under an umbrella of radius 3
    /// whose skirt hangs back down past z = 6.5 round the stem.
    fn mushroom() -> (Surface, u32) {
        let mut profile: Vec<(f64, f64)> = (0..=32).map(|i| (1.0, 8.0 * i as f64 / 32.0)).collect();
        // underside, out and down to the skirt's inner rim
        for i in 1..=4 {
            let t = i as f64 / 4.0;
            profile.push((1.0 + 2.0 * t, 8.0 - 1.5 * t));
        }
        profile.push((3.3, 6.5)); // the rim
        for i in 1..=4 {
            profile.push((3.3, 6.5 + 2.5 * i as f64 / 4.0)); // outer skirt up to z = 9
        }
        for i in 1..4 {
            let a = (PI / 2.0) * i as f64 / 4.0;
            profile.push((3.3 * a.cos(), 9.0 + a.sin()));
        }
        let s = revolve(&profile, Some(10.0), 32);
        let pole = (s.vertices.len() - 1) as u32;
        (s, pole)
    }

    #[test]
    fn the_contour_round_the_axis_cuts_the_whole_cap_off_where_it_folds_back_past_the_plane() {
        let (mut s, pole) = mushroom();
        let faces = s.triangles.len();
        // the plane z = 7 crosses the stem (radius 1) and the skirt twice
        // (radii 2.33 and 3.3); the cap (umbrella and skirt) is the pole's side
        // of the stem's contour
        let (ring, _) =
            contour_cut(&mut s, Point3::new(0.0, 0.0, 7.0), Vector3::z(), pole).expect("cut");
        let em = EdgeMap::build(&s.triangles);
        assert_eq!(face_components(&em, s.triangles.len()).1, 1);
        // nothing of the umbrella is left: every face is on the stem
        for f in 0..s.triangles.len() {
            for p in s.triangle_points(f) {
                let r = (p.x * p.x + p.y * p.y).sqrt();
                assert!(p.z <= 7.0 + 1e-9 && (r - 1.0).abs() < 1e-6, "{p:?} left");
            }
        }
        // the ring is the stem's cross-section at z = 7, in the plane
        assert!(ring.len() >= 32);
        for &v in &ring {
            let p = s.vertices[v as usize];
            assert!((p.z - 7.0).abs() < 1e-9, "{p:?}");
        }
        assert_eq!(boundary_loops(&s.triangles).len(), 2);
        assert!(s.triangles.len() < faces);
    }

    #[test]
    fn of_two_limbs_the_plane_crosses_only_the_one_round_the_point_is_cut() {
        // two parallel open tubes of radius 1 along z, 3 apart, one surface
        let profile: Vec<(f64, f64)> = (0..=20).map(|i| (1.0, 10.0 * i as f64 / 20.0)).collect();
        let a = revolve(&profile, None, 24);
        let mut b = a.clone();
        for p in &mut b.vertices {
            p.x += 3.0;
        }
        let na = a.vertices.len() as u32;
        let mut s = a.clone();
        s.vertices.extend(b.vertices.iter().copied());
        s.triangles.extend(
            b.triangles
                .iter()
                .map(|t| [t[0] + na, t[1] + na, t[2] + na]),
        );
        s.face_group = vec![0; s.triangles.len()];
        // a vertex at the top of the second limb
        let tip = (0..s.vertices.len() as u32)
            .find(|&v| s.vertices[v as usize].x > 2.0 && s.vertices[v as usize].z > 9.9)
            .unwrap();
        let faces_a = a.triangles.len();
        let o = Point3::new(3.0, 0.0, 6.1);
        contour_cut(&mut s, o, Vector3::z(), tip).expect("cut");
        // the first limb is whole, the second ends at z = 6.1
        let (mut on_a, mut top_b) = (0, f64::NEG_INFINITY);
        for f in 0..s.triangles.len() {
            let pts = s.triangle_points(f);
            if pts.iter().all(|p| p.x < 1.5) {
                on_a += 1;
            } else {
                top_b = pts.iter().map(|p| p.z).fold(top_b, f64::max);
            }
        }
        assert_eq!(on_a, faces_a);
        assert!((top_b - 6.1).abs() < 1e-9, "{top_b}");
    }

    #[test]
    fn a_plane_that_cuts_no_end_off_is_refused() {
        let (mut s, pole) = mushroom();
        let before = s.clone();
        // the pole behind the plane
        assert_eq!(
            contour_cut(&mut s, Point3::new(0.0, 0.0, 7.0), -Vector3::z(), pole),
            Err(ContourCutError::TipBehind)
        );
        // the plane misses the surface
        assert_eq!(
            contour_cut(&mut s, Point3::new(0.0, 0.0, -5.0), Vector3::z(), pole),
            Err(ContourCutError::NoClosedContour)
        );
        // a cut near the open end: the pole's side is almost all of it
        assert!(matches!(
            contour_cut(&mut s, Point3::new(0.0, 0.0, 0.5), Vector3::z(), pole),
            Err(ContourCutError::NotAnEnd { .. })
        ));
        assert_eq!(s, before, "a failed cut changes nothing");
    }
}
