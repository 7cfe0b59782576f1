//! Nodes inside a wall that gmsh meshes from its surface alone.
//!
//! gmsh's 3-D meshers add nodes inside a volume only where its mesh size
//! asks for them. A wall about as thick as its surface triangles are wide
//! gets none: every tetrahedron then spans the wall with its four corners
//! on the surface (88 % of them on the corpus' one distance-method wall),
//! the lumen's stress is a whole-wall average, and bending through the wall
//! is not resolved. The walls thicken's offset builds are meshed in layers
//! of prisms instead ([`crate::layers`]); this module gives the others
//! their layers as nodes that gmsh embeds in the volume.
//!
//! From each surface vertex off the ends, a ray goes into the wall along
//! the vertex's inward normal to the first surface it meets, at distance
//! h: the lumen's rays meet the serosa, the serosa's the lumen, and a ray
//! from the side of a groove filled with wall meets the groove's other
//! side. Along it, nodes stand at h·k/n for k = 1 … n − 1, with n the
//! layers asked for (or about one per surface edge of depth, at least 2
//! and at most 6), fewer where the layers would be thinner than
//! [`MIN_LAYER`] of the vertex's edge (but never fewer than 2: as in the
//! layered walls, a wall thinner than its triangles are wide still gets
//! a middle). A node nearer the surface than half its layer (its ray ran
//! close past another part of the surface) is dropped, and so is one
//! within [`SPACING`] of its edge (or 0.8 of its layer, if less) of a node
//! already kept, in vertex order, so that the rays of the lumen and of
//! the serosa, which cross the same wall, give it one set of nodes.

use crate::mesh::Surface;
use nalgebra::{Point3, Vector3};
use parry3d_f64::math::{Point as PPoint, Vector as PVector};
use parry3d_f64::query::{PointQuery, Ray, RayCast};
use rustc_hash::FxHashMap;
use serde::Serialize;

/// Layers thinner than this fraction of their vertex's mean edge are
/// fewer (down to two).
pub const MIN_LAYER: f64 = 0.5;
/// Two nodes closer than this fraction of the mean edge are one (less
/// than [`MIN_LAYER`], so that one ray's layers are all kept).
pub const SPACING: f64 = 0.4;

/// The interior nodes, and what became of the rays.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Interior {
    #[serde(skip)]
    pub points: Vec<Point3<f64>>,
    /// Surface vertices whose ray was cast (those off the ends).
    pub rays: usize,
    /// Rays that met no surface facing away from them: no node along
    /// them.
    pub rays_without_nodes: usize,
    /// Nodes dropped as too close to the surface, and as too close to a
    /// node already kept.
    pub dropped_near_surface: usize,
    pub dropped_near_node: usize,
}

/// The interior nodes of the closed wall surface `s` (faces facing out of
/// the wall), with no ray from the vertices `skip` marks (the ends').
/// `layers` 0 is automatic; 1 is one layer of cells, with no node inside.
pub fn interior_points(s: &Surface, skip: &[bool], layers: usize) -> Interior {
    let mut out = Interior::default();
    if layers == 1 {
        return out;
    }
    let Ok(mesh) = crate::mesh::parry_trimesh(&s.vertices, s.triangles.clone()) else {
        return out;
    };
    let normals = s.vertex_normals();
    let edge = mean_edges(s);
    let mut candidates: Vec<(Point3<f64>, f64)> = Vec::new();
    for (v, p) in s.vertices.iter().enumerate() {
        if skip.get(v) == Some(&true) || !(edge[v] > 0.0) || !(normals[v].norm() > 0.0) {
            continue;
        }
        out.rays += 1;
        let e = edge[v];
        let dir = -normals[v].normalize();
        let Some(h) = depth(s, &mesh, p, &dir, e) else {
            out.rays_without_nodes += 1;
            continue;
        };
        let mut n = if layers == 0 {
            ((h / e).ceil() as usize).clamp(2, 6)
        } else {
            layers
        };
        while n > 2 && h / (n as f64) < MIN_LAYER * e {
            n -= 1;
        }
        let layer = h / n as f64;
        for k in 1..n {
            let q = p + dir * (layer * k as f64);
            let d = mesh
                .project_local_point(&PPoint::new(q.x, q.y, q.z), false)
                .point;
            if (Point3::new(d.x, d.y, d.z) - q).norm() < 0.5 * layer {
                out.dropped_near_surface += 1;
                continue;
            }
            candidates.push((q, (SPACING * e).min(0.8 * layer)));
        }
    }
    // one node where several rays put theirs: a hash grid at the largest
    // spacing, so that the 27 cells around a node hold every node near it
    // (a grid at the smallest would search (largest / smallest)³ cells)
    let cell = candidates.iter().map(|c| c.1).fold(0.0, f64::max);
    if !(cell > 0.0 && cell.is_finite()) {
        return out;
    }
    let span = 1i64;
    let key = |q: &Point3<f64>| {
        [
            (q.x / cell).floor() as i64,
            (q.y / cell).floor() as i64,
            (q.z / cell).floor() as i64,
        ]
    };
    let mut grid: FxHashMap<[i64; 3], Vec<usize>> = FxHashMap::default();
    for (q, r) in candidates {
        let k = key(&q);
        let mut near = false;
        'search: for dx in -span..=span {
            for dy in -span..=span {
                for dz in -span..=span {
                    if let Some(list) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        if list.iter().any(|&i| (out.points[i] - q).norm() < r) {
                            near = true;
                            break 'search;
                        }
                    }
                }
            }
        }
        if near {
            out.dropped_near_node += 1;
            continue;
        }
        grid.entry(k).or_default().push(out.points.len());
        out.points.push(q);
    }
    out
}

/// How far the ray from surface point `p` along `dir` (into the wall)
/// runs before it leaves the wall: the first face it meets, which must
/// face along the ray (a face met from behind means the ray did not start
/// inside). None when it meets none.
fn depth(
    s: &Surface,
    mesh: &parry3d_f64::shape::TriMesh,
    p: &Point3<f64>,
    dir: &Vector3<f64>,
    e: f64,
) -> Option<f64> {
    let eps = 1e-6 * e;
    let d = PVector::new(dir.x, dir.y, dir.z);
    let origin = PPoint::new(p.x, p.y, p.z) + d * eps;
    let nt = s.triangles.len() as u32;
    let hit = mesh.cast_local_ray_and_get_normal(&Ray::new(origin, d), 100.0 * e, false)?;
    let parry3d_f64::shape::FeatureId::Face(f) = hit.feature else {
        // an edge or a vertex met exactly: its faces' side is unknown
        return None;
    };
    let f = if f >= nt { f - nt } else { f } as usize;
    let n = s.face_normal_scaled(f);
    if !(n.norm() > 0.0 && n.dot(dir) > 0.0) {
        return None;
    }
    Some(hit.time_of_impact + eps)
}

/// Each vertex's mean edge length (0 for a vertex on no face).
fn mean_edges(s: &Surface) -> Vec<f64> {
    let mut sum = vec![0.0; s.vertices.len()];
    let mut count = vec![0usize; s.vertices.len()];
    for t in &s.triangles {
        for k in 0..3 {
            let (a, b) = (t[k] as usize, t[(k + 1) % 3] as usize);
            let l = (s.vertices[a] - s.vertices[b]).norm();
            for v in [a, b] {
                sum[v] += l;
                count[v] += 1;
            }
        }
    }
    sum.iter()
        .zip(&count)
        .map(|(s, &c)| if c > 0 { s / c as f64 } else { 0.0 })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed annular wall: a tube of radius 1 inside one of radius 1.5
    /// (the lumen's faces facing in, the serosa's out), 4 long, with flat
    /// annuli at both ends; about 0.25 edges. The ends' vertices in
    /// `skip`.
    fn annulus() -> (Surface, Vec<bool>) {
        let (nt, nz) = (24usize, 16usize);
        let (r0, r1, len) = (1.0, 1.5, 4.0);
        let mut v = Vec::new();
        for (k, r) in [r0, r1].into_iter().enumerate() {
            let _ = k;
            for j in 0..=nz {
                for i in 0..nt {
                    let a = std::f64::consts::TAU * i as f64 / nt as f64;
                    v.push(Point3::new(
                        r * a.cos(),
                        r * a.sin(),
                        len * j as f64 / nz as f64,
                    ));
                }
            }
        }
        let id = |side: usize, j: usize, i: usize| (side * (nz + 1) * nt + j * nt + i % nt) as u32;
        let mut t = Vec::new();
        for j in 0..nz {
            for i in 0..nt {
                let (a, b, c, d) = (
                    id(0, j, i),
                    id(0, j, i + 1),
                    id(0, j + 1, i),
                    id(0, j + 1, i + 1),
                );
                // lumen: facing the axis
                t.push([a, c, b]);
                t.push([b, c, d]);
                let (a, b, c, d) = (
                    id(1, j, i),
                    id(1, j, i + 1),
                    id(1, j + 1, i),
                    id(1, j + 1, i + 1),
                );
                t.push([a, b, c]);
                t.push([b, d, c]);
            }
        }
        for i in 0..nt {
            // z = 0 faces −z, z = len faces +z
            let (a, b, c, d) = (id(0, 0, i), id(0, 0, i + 1), id(1, 0, i), id(1, 0, i + 1));
            t.push([a, b, c]);
            t.push([b, d, c]);
            let (a, b, c, d) = (
                id(0, nz, i),
                id(0, nz, i + 1),
                id(1, nz, i),
                id(1, nz, i + 1),
            );
            t.push([a, c, b]);
            t.push([b, c, d]);
        }
        let n = v.len();
        let s = Surface {
            vertices: v,
            face_group: vec![0; t.len()],
            triangles: t,
            groups: vec!["wall".into()],
        };
        let skip = (0..n)
            .map(|k| {
                let z = s.vertices[k].z;
                z < 1e-9 || z > len - 1e-9
            })
            .collect();
        (s, skip)
    }

    #[test]
    fn the_nodes_lie_inside_the_wall_in_layers_away_from_its_surfaces() {
        let (s, skip) = annulus();
        assert!(s.signed_volume() > 0.0, "the test wall faces out");
        let got = interior_points(&s, &skip, 3);
        assert!(got.rays > 0 && got.rays_without_nodes == 0, "{got:?}");
        assert!(!got.points.is_empty());
        for q in &got.points {
            let r = (q.x * q.x + q.y * q.y).sqrt();
            // at a third or two thirds of the 0.5 wall, give or take the
            // polygon's flats and the spacing rule
            assert!(r > 1.0 + 0.1 && r < 1.5 - 0.1, "node at radius {r}");
            assert!(q.z > 0.0 && q.z < 4.0);
        }
        // both layers are there, and no two nodes are closer than the
        // spacing of the finest edge
        let inner = got
            .points
            .iter()
            .filter(|q| q.coords.xy().norm() < 1.25)
            .count();
        assert!(
            inner > 0 && inner < got.points.len(),
            "{inner} of {}: {got:?}",
            got.points.len()
        );
        for (i, a) in got.points.iter().enumerate() {
            for b in &got.points[i + 1..] {
                assert!((a - b).norm() > 0.1, "{a} and {b}");
            }
        }
    }

    #[test]
    fn a_wall_thinner_than_its_edges_gets_a_middle_layer() {
        let (mut s, skip) = annulus();
        // the serosa at radius 1.05: 0.05 thick under 0.26 edges
        let half = s.vertices.len() / 2;
        for v in &mut s.vertices[half..] {
            let r = v.coords.xy().norm();
            v.x *= 1.05 / r;
            v.y *= 1.05 / r;
        }
        let got = interior_points(&s, &skip, 0);
        assert_eq!(got.rays_without_nodes, 0, "{got:?}");
        assert!(!got.points.is_empty());
        for q in &got.points {
            let r = q.coords.xy().norm();
            assert!((r - 1.025).abs() < 0.01, "node at radius {r}");
        }
    }
}
