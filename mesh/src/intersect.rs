//! Self-intersections of a triangle surface: pairs of triangles that
//! intersect other than in the corners they share, found with parry's BVH
//! and a GJK test.

use crate::surface::Surface;
use nalgebra::Isometry3;
use parry3d_f64::math::Point as PPoint;
use parry3d_f64::shape::{Shape, Triangle};

/// How far [`self_intersections`] pulls faces that share corners towards
/// their centroids before testing them (a fraction of each corner's
/// distance).
const SHRINK: f64 = 1e-3;

/// Two triangles that intersect other than in their shared corners, if
/// any.
pub fn first_self_intersection(w: &Surface) -> Option<(usize, usize)> {
    self_intersections(w, 1).first().copied()
}

/// Up to `limit` pairs of triangles that intersect other than in the
/// corners they share (neighbours folded through each other count).
pub fn self_intersections(w: &Surface, limit: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let Ok(mesh) = crate::surface::parry_trimesh(&w.vertices, w.triangles.clone()) else {
        return out;
    };
    let id = Isometry3::identity();
    let tri = |f: usize| {
        let [a, b, c] = w.triangle_points(f);
        Triangle::new(
            PPoint::new(a.x, a.y, a.z),
            PPoint::new(b.x, b.y, b.z),
            PPoint::new(c.x, c.y, c.z),
        )
    };
    // a triangle pulled a little towards its centroid: two faces that share
    // corners overlap for real when their shrunk copies still meet
    let shrunk = |f: usize| {
        let t = tri(f);
        let c = PPoint::from((t.a.coords + t.b.coords + t.c.coords) / 3.0);
        let pull = |p: PPoint<f64>| p + (c - p) * SHRINK;
        Triangle::new(pull(t.a), pull(t.b), pull(t.c))
    };
    for f in 0..w.triangles.len() {
        let tf = tri(f);
        let aabb = tf.compute_local_aabb();
        let vf = w.triangles[f];
        for g in mesh.bvh().intersect_aabb(&aabb) {
            let g = g as usize;
            if g <= f {
                continue;
            }
            let shared = w.triangles[g].iter().filter(|v| vf.contains(v)).count();
            let meet = match shared {
                0 => parry3d_f64::query::intersection_test(&id, &tf, &id, &tri(g)),
                // neighbours: a corner or an edge in common is no crossing,
                // a face folded through the other is
                1 | 2 => parry3d_f64::query::intersection_test(&id, &shrunk(f), &id, &shrunk(g)),
                _ => Ok(false),
            };
            if meet.unwrap_or(false) {
                out.push((f, g));
                if out.len() >= limit {
                    return out;
                }
            }
        }
    }
    out
}
