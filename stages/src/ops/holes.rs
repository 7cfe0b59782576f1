//! Fill small holes with a fan around the hole's centroid; tube openings
//! (loops comparable to the tube's circumference) are left for the open
//! stage.

use crate::mesh::Surface;
use nalgebra::{Point3, Vector3};

pub fn loop_perimeter(s: &Surface, lp: &[u32]) -> f64 {
    (0..lp.len())
        .map(|i| (s.vertices[lp[(i + 1) % lp.len()] as usize] - s.vertices[lp[i] as usize]).norm())
        .sum()
}

/// Close `lp` (a boundary loop that follows its faces' orientation) so that
/// the new faces agree with their neighbours. Returns the faces added.
pub fn fill(s: &mut Surface, lp: &[u32], group: u32) -> usize {
    let n = lp.len();
    if n < 3 {
        return 0;
    }
    if n == 3 {
        s.triangles.push([lp[1], lp[0], lp[2]]);
        s.face_group.push(group);
        return 1;
    }
    let mut c = Vector3::zeros();
    for &i in lp {
        c += s.vertices[i as usize].coords;
    }
    let centre = s.vertices.len() as u32;
    s.vertices.push(Point3::from(c / n as f64));
    for i in 0..n {
        s.triangles.push([lp[(i + 1) % n], lp[i], centre]);
        s.face_group.push(group);
    }
    n
}

/// Close `lp` with a membrane: concentric rings from the loop to its
/// centroid (as many as the spokes are long in rim edges, at most
/// MAX_RINGS), strips between them, then the inner vertices moved towards
/// the average of their neighbours (rim fixed) — only along the loop's
/// mean normal when `along_normal`, so that the rings keep their spacing —
/// so that the patch spans a non-planar loop smoothly instead of folding
/// at a fan's centre.
/// Orientation as [`fill`]. Returns the faces added.
pub fn fill_membrane(s: &mut Surface, lp: &[u32], group: u32, along_normal: bool) -> usize {
    let n = lp.len();
    if n <= 4 {
        return fill(s, lp, group);
    }
    let rim: Vec<Point3<f64>> = lp.iter().map(|&v| s.vertices[v as usize]).collect();
    let c = Point3::from(rim.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n as f64);
    let edge = loop_perimeter(s, lp) / n as f64;
    let spoke = rim.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
    let k_rings = ((spoke / edge.max(f64::MIN_POSITIVE)).ceil() as usize).clamp(1, MAX_RINGS);
    let first = s.vertices.len() as u32;
    // ring k (1..k_rings) vertex i at first + (k-1)·n + i; centre last
    for k in 1..k_rings {
        let f = k as f64 / k_rings as f64;
        for p in &rim {
            s.vertices.push(p + (c - p) * f);
        }
    }
    let centre = s.vertices.len() as u32;
    s.vertices.push(c);
    let ring = |k: usize, i: usize| -> u32 {
        if k == 0 {
            lp[i % n]
        } else {
            first + ((k - 1) * n + i % n) as u32
        }
    };
    let before = s.triangles.len();
    for k in 0..k_rings - 1 {
        for i in 0..n {
            let (o0, o1, i0, i1) = (
                ring(k, i),
                ring(k, i + 1),
                ring(k + 1, i),
                ring(k + 1, i + 1),
            );
            s.triangles.push([o1, o0, i0]);
            s.triangles.push([o1, i0, i1]);
        }
    }
    for i in 0..n {
        s.triangles
            .push([ring(k_rings - 1, i + 1), ring(k_rings - 1, i), centre]);
    }
    let added = s.triangles.len() - before;
    s.face_group.extend(std::iter::repeat_n(group, added));
    // relax the inner vertices (umbrella, rim fixed)
    let inner: Vec<u32> = (first..=centre).collect();
    let mut nbrs: Vec<Vec<u32>> = vec![Vec::new(); inner.len()];
    for t in &s.triangles[before..] {
        for a in 0..3 {
            let v = t[a];
            if v >= first {
                for b in 1..3 {
                    let u = t[(a + b) % 3];
                    let list = &mut nbrs[(v - first) as usize];
                    if !list.contains(&u) {
                        list.push(u);
                    }
                }
            }
        }
    }
    // only along the loop's mean normal (Newell): the rings keep their
    // spacing across the patch and the height field is faired
    let mut axis = Vector3::zeros();
    for i in 0..n {
        axis += rim[i].coords.cross(&rim[(i + 1) % n].coords);
    }
    let axis = if axis.norm() > 0.0 {
        axis.normalize()
    } else {
        Vector3::zeros()
    };
    for _ in 0..RELAX_ITERATIONS {
        for (j, v) in inner.iter().enumerate() {
            let ns = &nbrs[j];
            let mean = ns
                .iter()
                .fold(Vector3::zeros(), |a, &u| a + s.vertices[u as usize].coords)
                / ns.len().max(1) as f64;
            let p = &mut s.vertices[*v as usize];
            if along_normal {
                *p += axis * (mean - p.coords).dot(&axis);
            } else {
                *p = Point3::from(mean);
            }
        }
    }
    added
}

/// Most concentric rings in a membrane fill.
const MAX_RINGS: usize = 8;
/// Relaxation sweeps of a membrane's inner vertices.
const RELAX_ITERATIONS: usize = 60;
