//! Self-intersections of a triangle surface: pairs of triangles that share
//! no vertex yet intersect, found with parry's BVH and an exact GJK test.

use crate::mesh::Surface;
use nalgebra::Isometry3;
use parry3d_f64::math::Point as PPoint;
use parry3d_f64::shape::{Shape, TriMesh, Triangle};

/// Two triangles that share no vertex and intersect, if any.
pub fn first_self_intersection(w: &Surface) -> Option<(usize, usize)> {
    self_intersections(w, 1).first().copied()
}

/// Up to `limit` pairs of triangles that share no vertex and intersect.
pub fn self_intersections(w: &Surface, limit: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let verts: Vec<PPoint<f64>> = w
        .vertices
        .iter()
        .map(|q| PPoint::new(q.x, q.y, q.z))
        .collect();
    let Ok(mesh) = TriMesh::new(verts, w.triangles.clone()) else {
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
    for f in 0..w.triangles.len() {
        let tf = tri(f);
        let aabb = tf.compute_local_aabb();
        let vf = w.triangles[f];
        for g in mesh.bvh().intersect_aabb(&aabb) {
            let g = g as usize;
            if g <= f || w.triangles[g].iter().any(|v| vf.contains(v)) {
                continue;
            }
            if parry3d_f64::query::intersection_test(&id, &tf, &id, &tri(g)).unwrap_or(false) {
                out.push((f, g));
                if out.len() >= limit {
                    return out;
                }
            }
        }
    }
    out
}
