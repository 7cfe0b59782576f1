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

/// Flip the inner edge of every tube triangle whose three corners lie on
/// one end ring (an ear of the ring, which the end cuts and the remesh can
/// leave): its wall prism lies in the end's plane, so its cells are flat (the
/// layered mesher refuses them, gmsh keeps them, and the solver inverts them
/// first). The ear (p, q, b) and its neighbour across the inner edge pq,
/// (q, p, d), become (b, p, d) and (b, d, q), when the quad is convex there
/// (both new triangles face as the old ones did), the two faces share a
/// group and the edge bd is new. Returns how many ears were flipped.
pub fn flip_ring_ears(s: &mut Surface, ends: [&TubeEnd; 2]) -> usize {
    use rustc_hash::FxHashMap;
    let mut on_ring: FxHashMap<u32, (usize, usize)> = FxHashMap::default();
    for (e, end) in ends.iter().enumerate() {
        for (i, &v) in end.ring.iter().enumerate() {
            on_ring.insert(v, (e, i));
        }
    }
    // consecutive on the same ring
    let along = |a: u32, b: u32| match (on_ring.get(&a), on_ring.get(&b)) {
        (Some(&(ea, ia)), Some(&(eb, ib))) if ea == eb => {
            let k = ends[ea].ring.len();
            (ia + 1) % k == ib || (ib + 1) % k == ia
        }
        _ => false,
    };
    let same_ring = |t: &[u32; 3]| {
        let r: Vec<_> = t.iter().map(|v| on_ring.get(v).map(|x| x.0)).collect();
        r[0].is_some() && r[0] == r[1] && r[1] == r[2]
    };
    let mut directed: FxHashMap<(u32, u32), usize> = FxHashMap::default();
    for (f, t) in s.triangles.iter().enumerate() {
        for k in 0..3 {
            directed.insert((t[k], t[(k + 1) % 3]), f);
        }
    }
    let normal = |s: &Surface, t: [u32; 3]| {
        let [a, b, c] = t.map(|v| s.vertices[v as usize]);
        (b - a).cross(&(c - a))
    };
    let mut flipped = 0;
    for f in 0..s.triangles.len() {
        let t = s.triangles[f];
        if !same_ring(&t) {
            continue;
        }
        // the one edge of the ear that is not along its ring
        let Some(k) = (0..3).find(|&k| !along(t[k], t[(k + 1) % 3])) else {
            continue;
        };
        let (p, q, b) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
        let Some(&g) = directed.get(&(q, p)) else {
            continue;
        };
        let u = s.triangles[g];
        let Some(d) = u.iter().copied().find(|&v| v != p && v != q) else {
            continue;
        };
        if s.face_group[f] != s.face_group[g]
            || directed.contains_key(&(b, d))
            || directed.contains_key(&(d, b))
        {
            continue;
        }
        let (n_old, t1, t2) = (normal(s, t) + normal(s, u), [b, p, d], [b, d, q]);
        if normal(s, t1).dot(&n_old) <= 0.0 || normal(s, t2).dot(&n_old) <= 0.0 {
            continue;
        }
        for (x, y) in [(p, q), (q, b), (b, p), (q, p), (p, d), (d, q)] {
            directed.remove(&(x, y));
        }
        s.triangles[f] = t1;
        s.triangles[g] = t2;
        for (h, t) in [(f, t1), (g, t2)] {
            for k in 0..3 {
                directed.insert((t[k], t[(k + 1) % 3]), h);
            }
        }
        flipped += 1;
    }
    flipped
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

    /// The tube with one ear at its inlet: edges from ring vertices into
    /// the tube flipped until one triangle has all three corners there.
    fn eared() -> (Surface, TubeEnd, TubeEnd) {
        let (mut s, inlet, outlet) = tube();
        let ring: std::collections::HashSet<u32> = inlet.ring.iter().copied().collect();
        // flip edge (u, v) of face f = (u, v, b), with g = (v, u, d)
        let flip = |s: &mut Surface, need_both: bool| -> Option<bool> {
            let tris = s.triangles.clone();
            for (f, t) in tris.iter().enumerate() {
                for k in 0..3 {
                    let (u, v, b) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
                    if !(ring.contains(&u) && !ring.contains(&v) && ring.contains(&b)) {
                        continue;
                    }
                    let g = tris
                        .iter()
                        .position(|w| (0..3).any(|j| w[j] == v && w[(j + 1) % 3] == u))?;
                    let d = tris[g].iter().copied().find(|&x| x != u && x != v)?;
                    if ring.contains(&d) == need_both {
                        s.triangles[f] = [b, u, d];
                        s.triangles[g] = [b, d, v];
                        return Some(need_both);
                    }
                }
            }
            None
        };
        if flip(&mut s, true).is_none() {
            flip(&mut s, false).unwrap();
            flip(&mut s, true).unwrap();
        }
        (s, inlet, outlet)
    }

    /// An ear of an end ring gives flat prisms in the layered wall; its
    /// flip leaves the tube valid, with no ear, and a wall whose layers
    /// all have volume.
    #[test]
    fn an_ear_of_an_end_ring_is_flipped_and_its_wall_has_volume() {
        use crate::layers::prisms;
        use crate::thicken::{thicken, ThickenParams};
        let (mut s, inlet, outlet) = eared();
        let ring: std::collections::HashSet<u32> = inlet.ring.iter().copied().collect();
        let ears = |s: &Surface| {
            s.triangles
                .iter()
                .filter(|t| t.iter().all(|v| ring.contains(v)))
                .count()
        };
        assert_eq!(ears(&s), 1);
        let params = ThickenParams {
            thickness: 0.5,
            ..Default::default()
        };
        // the ear's wall folds, or its layers are flat
        if let Ok((w, _)) = thicken(&s, &inlet, &outlet, &params) {
            assert!(prisms(&w).unwrap().layered(3).is_err());
        }
        assert_eq!(flip_ring_ears(&mut s, [&inlet, &outlet]), 1);
        assert_eq!(ears(&s), 0);
        let em = EdgeMap::build(&s.triangles);
        assert!(em.is_consistently_oriented_with(&s.triangles));
        assert_eq!(em.non_manifold_edge_count(), 0);
        assert_eq!(boundary_loops(&s.triangles).len(), 2);
        let (w, _) = thicken(&s, &inlet, &outlet, &params).unwrap();
        let l = prisms(&w).unwrap().layered(3).unwrap();
        assert!(!l.tets.is_empty());
        // a tube with no ears is left as it is
        let before = s.triangles.clone();
        assert_eq!(flip_ring_ears(&mut s, [&inlet, &outlet]), 0);
        assert_eq!(s.triangles, before);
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
