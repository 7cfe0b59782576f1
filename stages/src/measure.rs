//! Size measurements that need no orientation or topology: the tube radius
//! of a raw surface, used to infer units and to tell holes from tube ends.

use crate::mesh::Surface;
use nalgebra::Vector3;
use parry3d_f64::math::{Point as PPoint, Vector as PVector};
use parry3d_f64::query::{Ray, RayCast};

/// Estimate the radius of a tube-like surface.
///
/// From up to `samples` faces spread over the surface, rays are cast along
/// both senses of the face normal (the surface need not be oriented yet) and
/// followed through up to [`MAX_HITS`] crossings. The longest free interval
/// along a ray is, for most rays, a crossing of the lumen through the axis
/// (one diameter): a ray that starts on a single-walled lumen surface and
/// points inward crosses it at once; a ray that starts on a double-walled
/// surface first crosses the thin wall, then the lumen. Rays that leave the
/// tube find nothing, and gaps to neighbouring limbs are a minority, so the
/// median over rays of the longest interval, halved, is the estimate.
/// Returns `None` when no ray hits anything (a flat sheet).
pub fn estimate_tube_radius(s: &Surface, samples: usize) -> Option<f64> {
    if s.triangles.len() > COARSE_TRIANGLES {
        // Building a ray-casting tree over millions of triangles costs more
        // than the estimate is worth: cast against a clustered copy.
        return estimate_tube_radius_exact(&coarse_copy(s, COARSE_TRIANGLES), samples);
    }
    estimate_tube_radius_exact(s, samples)
}

/// Above this many triangles the radius is measured on a coarser copy.
pub const COARSE_TRIANGLES: usize = 200_000;

/// Vertex clustering on a uniform grid sized so that roughly `target`
/// triangles survive; the shape is kept to within one grid cell.
pub fn coarse_copy(s: &Surface, target: usize) -> Surface {
    use rustc_hash::FxHashMap;
    let n = s.triangles.len().max(1);
    let h = s.mean_edge_length() * (n as f64 / target.max(1) as f64).sqrt();
    let Some(bb) = s.bounding_box() else {
        return s.clone();
    };
    if !(h > 0.0 && h.is_finite()) {
        return s.clone();
    }
    let mut cells: FxHashMap<[i64; 3], u32> = FxHashMap::default();
    let mut vertices = Vec::new();
    let ids: Vec<u32> = s
        .vertices
        .iter()
        .map(|p| {
            let c = [
                ((p.x - bb.min.x) / h).floor() as i64,
                ((p.y - bb.min.y) / h).floor() as i64,
                ((p.z - bb.min.z) / h).floor() as i64,
            ];
            *cells.entry(c).or_insert_with(|| {
                vertices.push(*p);
                (vertices.len() - 1) as u32
            })
        })
        .collect();
    let triangles: Vec<[u32; 3]> = s
        .triangles
        .iter()
        .map(|t| [ids[t[0] as usize], ids[t[1] as usize], ids[t[2] as usize]])
        .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .collect();
    Surface::new(vertices, triangles)
}

fn estimate_tube_radius_exact(s: &Surface, samples: usize) -> Option<f64> {
    let n = s.triangles.len();
    if n == 0 {
        return None;
    }
    let mesh = crate::mesh::parry_trimesh(&s.vertices, s.triangles.clone()).ok()?;
    let diag = s.bounding_box()?.diagonal();
    let eps = 1e-7 * diag;
    let step = (n / samples.max(1)).max(1);
    let mut longest = Vec::with_capacity(2 * n.min(samples) + 2);
    let mut f = step / 2;
    while f < n {
        let nrm = s.face_normal_scaled(f);
        let len = nrm.norm();
        if len > 0.0 && len.is_finite() {
            let d = nrm / len;
            let [a, b, c] = s.triangle_points(f);
            let centre = (a.coords + b.coords + c.coords) / 3.0;
            for sign in [1.0, -1.0] {
                let dir = PVector::new(d.x * sign, d.y * sign, d.z * sign);
                let mut origin = PPoint::new(centre.x, centre.y, centre.z);
                let mut best: f64 = 0.0;
                for _ in 0..MAX_HITS {
                    let start = origin + dir * eps;
                    let Some(t) = mesh.cast_local_ray(&Ray::new(start, dir), 2.0 * diag, false)
                    else {
                        break;
                    };
                    best = best.max(t + eps);
                    origin = start + dir * t;
                }
                if best > 100.0 * eps {
                    longest.push(best);
                }
            }
        }
        f += step;
    }
    if longest.is_empty() {
        return None;
    }
    longest.sort_by(f64::total_cmp);
    Some(0.5 * longest[longest.len() / 2])
}

/// Crossings followed along one ray.
pub const MAX_HITS: usize = 6;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::{generate, Shape};

    #[test]
    fn radius_of_samples_within_ten_percent() {
        for &shape in Shape::ALL {
            let p = shape.defaults();
            let s = generate(&p).unwrap();
            let r = estimate_tube_radius(&s.surface, 1500).unwrap();
            assert!(
                (r / p.radius - 1.0).abs() < 0.1,
                "{shape:?}: {r} vs {}",
                p.radius
            );
        }
    }

    #[test]
    fn double_walled_tube_measures_the_lumen_not_the_wall() {
        // an inner and an outer wall 0.1 apart, as in a segmentation of the
        // wall's two faces
        let p = Shape::Colon.defaults();
        let inner = generate(&p).unwrap().surface;
        let outer = generate(&crate::samples::SampleParams {
            radius: p.radius + 0.1,
            ..p
        })
        .unwrap()
        .surface;
        let mut both = inner.clone();
        let base = both.vertices.len() as u32;
        both.vertices.extend(outer.vertices.iter().copied());
        both.triangles.extend(
            outer
                .triangles
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
        both.face_group = vec![0; both.triangles.len()];
        let r = estimate_tube_radius(&both, 2000).unwrap();
        assert!((r / p.radius - 1.0).abs() < 0.15, "{r}");
    }

    #[test]
    fn coarse_copy_keeps_the_radius() {
        let p = crate::samples::SampleParams {
            edge: 0.05,
            ..Shape::Colon.defaults()
        };
        let s = generate(&p).unwrap().surface;
        assert!(s.triangles.len() > 4 * 20_000);
        let c = coarse_copy(&s, 20_000);
        assert!(
            c.triangles.len() < 40_000 && c.triangles.len() > 5_000,
            "{}",
            c.triangles.len()
        );
        let r = estimate_tube_radius_exact(&c, 2000).unwrap();
        assert!((r / p.radius - 1.0).abs() < 0.1, "{r}");
    }

    #[test]
    fn flat_sheet_has_no_radius() {
        let s = Surface::new(
            vec![
                nalgebra::Point3::new(0.0, 0.0, 0.0),
                nalgebra::Point3::new(1.0, 0.0, 0.0),
                nalgebra::Point3::new(0.0, 1.0, 0.0),
                nalgebra::Point3::new(1.0, 1.0, 0.0),
            ],
            vec![[0, 1, 2], [1, 3, 2]],
        );
        assert_eq!(estimate_tube_radius(&s, 100), None);
    }
}

/// A direction that sees every one of the unit normals `faces` with a
/// cosine of at least `min_cos`, found by turning `start` towards the
/// face it sees worst (kept normal to `keep_normal_to` when given), and
/// the worst cosine reached. A vertex whose faces are almost back to back
/// (a fin) has none: the cosine stays low.
pub fn visible_direction(
    start: Vector3<f64>,
    faces: &[Vector3<f64>],
    min_cos: f64,
    keep_normal_to: Option<Vector3<f64>>,
) -> (Vector3<f64>, f64) {
    let worst = |n: &Vector3<f64>| -> (f64, Vector3<f64>) {
        faces
            .iter()
            .map(|f| (f.dot(n), *f))
            .fold((2.0, *n), |a, b| if b.0 < a.0 { b } else { a })
    };
    let mut n = start;
    for _ in 0..100 {
        let (m, f) = worst(&n);
        if m >= min_cos {
            break;
        }
        let mut next = n + (f - n * m) * 0.3;
        if let Some(axis) = keep_normal_to {
            next -= axis * next.dot(&axis);
        }
        if next.norm() == 0.0 {
            break;
        }
        n = next.normalize();
    }
    (n, worst(&n).0)
}
