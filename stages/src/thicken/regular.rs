//! A regular tube surface before the wall is built on it.
//!
//! Every cell of the wall stands on a tube triangle (a third of a prism
//! in a layered wall; gmsh's tetrahedra keep the surface's triangles as
//! their faces too). A needle or a cap of a triangle, which decimated
//! segmentations and the plane cuts at the ends leave, becomes a cell with
//! almost no volume: under load the solver inverts it first. Such a tube is
//! remeshed isotropically at its own median edge length (its resolution
//! kept, its triangles made regular, the end rings resampled along
//! themselves so that they stay planar).

use crate::ends::TubeEnd;
use crate::mesh::Surface;
use crate::topology::{boundary_loops, EdgeMap};
use serde::Serialize;

/// A triangle below this quality (4√3·area / Σ edge², 1 for an equilateral
/// one) is a needle or a cap.
pub const BAD_QUALITY: f64 = 0.1;
/// An edge below this fraction of the median edge is a sliver's.
pub const SHORT_EDGE: f64 = 0.1;

#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Regularised {
    /// Triangles below [`BAD_QUALITY`] or with an edge below
    /// [`SHORT_EDGE`] of the median, before and after.
    pub bad_before: usize,
    pub bad_after: usize,
    pub triangles_before: usize,
    pub triangles_after: usize,
    pub target_edge_cm: f64,
    /// Largest distance of a remeshed vertex from the tube as it was.
    pub max_deviation_cm: f64,
}

/// Triangles that are needles or caps, and the median edge length.
pub fn bad_triangles(s: &Surface) -> (usize, f64) {
    let em = EdgeMap::build(&s.triangles);
    let mut lengths: Vec<f64> = em
        .edges
        .iter()
        .map(|[a, b]| (s.vertices[*a as usize] - s.vertices[*b as usize]).norm())
        .collect();
    if lengths.is_empty() {
        return (0, 0.0);
    }
    let k = lengths.len() / 2;
    lengths.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    let median = lengths[k];
    let bad = s
        .triangles
        .iter()
        .filter(|t| {
            let [a, b, c] = t.map(|v| s.vertices[v as usize]);
            let (l0, l1, l2) = ((b - a).norm(), (c - b).norm(), (a - c).norm());
            let area = 0.5 * (b - a).cross(&(c - a)).norm();
            let q = 4.0 * 3f64.sqrt() * area / (l0 * l0 + l1 * l1 + l2 * l2).max(1e-300);
            q < BAD_QUALITY || l0.min(l1).min(l2) < SHORT_EDGE * median
        })
        .count();
    (bad, median)
}

/// Remesh the tube when it has needles or caps; the two ends get the
/// boundary loops that hold their rings now. None when the tube is regular
/// already, or when the remeshed tube lost an end or passes through itself
/// where the tube did not (it is then left as it was).
pub fn regularise(
    s: &mut Surface,
    inlet: &mut TubeEnd,
    outlet: &mut TubeEnd,
) -> Option<Regularised> {
    let (bad_before, median) = bad_triangles(s);
    if bad_before == 0 || !(median > 0.0) {
        return None;
    }
    let mut t = s.clone();
    let rep = crate::ops::remesh::remesh_with_boundary(&mut t, median, 5);
    // each end's ring is the loop nearest its centre, in its plane
    let loops = boundary_loops(&t.triangles);
    let nearest = |e: &TubeEnd| -> Option<usize> {
        let c = nalgebra::Point3::from(e.centre);
        let n = nalgebra::Vector3::from(e.normal);
        loops
            .iter()
            .enumerate()
            .filter(|(_, l)| l.len() >= 3)
            .filter(|(_, l)| {
                // on the end's plane, within its planarity and a hair
                l.iter().all(|&v| {
                    (t.vertices[v as usize] - c).dot(&n).abs() <= e.planarity + 1e-6 * e.radius
                })
            })
            .min_by(|(_, a), (_, b)| {
                let d = |l: &Vec<u32>| {
                    let m = l.iter().fold(nalgebra::Vector3::zeros(), |acc, &v| {
                        acc + t.vertices[v as usize].coords
                    }) / l.len() as f64;
                    (m - c.coords).norm()
                };
                d(a).total_cmp(&d(b))
            })
            .map(|(k, _)| k)
    };
    let (i, o) = (nearest(inlet)?, nearest(outlet)?);
    if i == o || loops.len() != 2 {
        return None;
    }
    // a remesh near a close contact can make the tube pass through
    // itself where it did not: then the tube stays as it was
    let crossings = |x: &Surface| crate::intersect::self_intersections(x, 100_000).len();
    if crossings(&t) > crossings(s) {
        return None;
    }
    let (bad_after, _) = bad_triangles(&t);
    let out = Regularised {
        bad_before,
        bad_after,
        triangles_before: s.triangles.len(),
        triangles_after: t.triangles.len(),
        target_edge_cm: median,
        max_deviation_cm: rep.max_deviation_cm,
    };
    inlet.ring = loops[i].clone();
    outlet.ring = loops[o].clone();
    *s = t;
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::open::{open, OpenParams};
    use crate::samples::{generate, SampleParams, Shape};

    fn tube() -> (Surface, TubeEnd, TubeEnd) {
        let p = SampleParams {
            length: 8.0,
            edge: 0.4,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        (s, ends.inlet, ends.outlet)
    }

    #[test]
    fn a_regular_tube_is_left_alone() {
        let (mut s, mut i, mut o) = tube();
        let before = s.clone();
        assert_eq!(bad_triangles(&s).0, 0);
        assert!(regularise(&mut s, &mut i, &mut o).is_none());
        assert_eq!(s, before);
    }

    #[test]
    fn needles_and_short_ring_edges_are_remeshed_and_the_ends_stay_planar() {
        let (mut s, mut i, mut o) = tube();
        // a needle: split one interior edge very near its end, and a ring
        // edge very near its end (a short ring edge, as a cut leaves)
        let em = EdgeMap::build(&s.triangles);
        let inner = (0..em.len()).find(|&e| {
            em.valence(e) == 2
                && em.edges[e]
                    .iter()
                    .all(|v| !i.ring.contains(v) && !o.ring.contains(v))
        });
        let ring = (0..em.len()).find(|&e| em.valence(e) == 1);
        for e in [inner.unwrap(), ring.unwrap()] {
            let [a, b] = em.edges[e];
            let (pa, pb) = (s.vertices[a as usize], s.vertices[b as usize]);
            let m = s.vertices.len() as u32;
            s.vertices.push(pa + (pb - pa) * 0.02);
            let faces: Vec<usize> = (0..s.triangles.len())
                .filter(|&f| s.triangles[f].contains(&a) && s.triangles[f].contains(&b))
                .collect();
            for f in faces {
                let t = s.triangles[f];
                let k = (0..3)
                    .find(|&k| t[k] == a && t[(k + 1) % 3] == b || t[k] == b && t[(k + 1) % 3] == a)
                    .unwrap();
                let (x, y, z) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
                s.triangles[f] = [x, m, z];
                s.triangles.push([m, y, z]);
                s.face_group.push(s.face_group[f]);
            }
            if em.valence(e) == 1 {
                let end = if i.ring.contains(&a) { &mut i } else { &mut o };
                let k = end.ring.iter().position(|&v| v == a).unwrap();
                let next = end.ring[(k + 1) % end.ring.len()];
                let at = if next == b { k + 1 } else { k };
                end.ring.insert(at, m);
            }
        }
        let (bad, _) = bad_triangles(&s);
        assert!(bad >= 2, "{bad}");
        let r = regularise(&mut s, &mut i, &mut o).expect("remeshed");
        assert_eq!(r.bad_after, 0, "{r:?}");
        for e in [&i, &o] {
            let c = nalgebra::Point3::from(e.centre);
            let n = nalgebra::Vector3::from(e.normal);
            assert!(e.ring.len() > 10);
            for &v in &e.ring {
                assert!((s.vertices[v as usize] - c).dot(&n).abs() < 1e-9);
            }
        }
        // the rings are the surface's two boundary loops
        let loops = boundary_loops(&s.triangles);
        assert_eq!(loops.len(), 2);
        for e in [&i, &o] {
            assert!(loops.iter().any(|l| {
                let mut a = l.clone();
                let mut b = e.ring.clone();
                a.sort_unstable();
                b.sort_unstable();
                a == b
            }));
        }
    }
}
