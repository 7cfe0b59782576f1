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
use crate::topology::{boundary_loops, EdgeMap};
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
    let e1 = n.cross(&if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() }).normalize();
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
    let mut worst = None;
    for c in contours.iter().take(6) {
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
                && faces_of[v]
                    .iter()
                    .all(|&g| in_strip[g] || !crosses(g, &d))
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
    let mut remove = vec![false; nf];
    let mut stack: Vec<usize> = (0..nf).filter(|&f| s.triangles[f].contains(&tip)).collect();
    if stack.is_empty() {
        return Err(ContourCutError::TipBehind);
    }
    for &f in &stack {
        remove[f] = true;
    }
    while let Some(f) = stack.pop() {
        for k in 0..3 {
            let e = em2.edge_of[3 * f + k] as usize;
            let [a, b] = em2.edges[e];
            if on_plane[a as usize] && on_plane[b as usize] {
                continue;
            }
            for &h in em2.half_edges(e) {
                let g = (h / 3) as usize;
                if !remove[g] {
                    remove[g] = true;
                    stack.push(g);
                }
            }
        }
    }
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
