//! Isotropic remeshing to a target edge length L (Botsch & Kobbelt 2004):
//! split edges longer than 4/3·L, collapse edges shorter than 4/5·L, flip
//! edges towards valence 6, relax vertices tangentially, and project them
//! back onto the input surface so the shape does not drift.
//!
//! The mesh is kept as plain indexed triangles; each sub-pass works on an
//! independent set of edges (no two touching the same face or, for
//! collapses, the same one-ring) and connectivity is rebuilt between
//! sub-passes. Boundary loops and group borders are features: their
//! vertices never move or merge (their edges may still be split), so tube
//! openings and painted regions keep their outlines.

use crate::mesh::Surface;
use crate::topology::{EdgeMap, VertexNeighbours};
use nalgebra::{Point3, Vector3};
use parry3d_f64::math::Point as PPoint;
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::TriMesh;
use serde::Serialize;

#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RemeshReport {
    pub target_edge_cm: f64,
    pub iterations: usize,
    pub splits: usize,
    pub collapses: usize,
    pub flips: usize,
    pub mean_edge_before_cm: f64,
    pub mean_edge_after_cm: f64,
    /// Largest distance of a remeshed vertex from the input surface.
    pub max_deviation_cm: f64,
}

pub fn remesh(s: &mut Surface, target: f64, iterations: usize) -> RemeshReport {
    remesh_with_progress(s, target, iterations, &crate::progress::NoProgress)
}

/// [`remesh`], where the short edges of a boundary loop also collapse
/// along it (to their midpoints: a planar ring stays in its plane, and
/// keeps its outline within a short edge's length). Vertices on a group
/// border still never move.
pub fn remesh_with_boundary(s: &mut Surface, target: f64, iterations: usize) -> RemeshReport {
    remesh_impl(s, target, iterations, true, &crate::progress::NoProgress)
}

/// [`remesh`], reporting one step per iteration.
pub fn remesh_with_progress(
    s: &mut Surface,
    target: f64,
    iterations: usize,
    progress: &dyn crate::progress::Progress,
) -> RemeshReport {
    remesh_impl(s, target, iterations, false, progress)
}

fn remesh_impl(
    s: &mut Surface,
    target: f64,
    iterations: usize,
    boundary: bool,
    progress: &dyn crate::progress::Progress,
) -> RemeshReport {
    let mut r = RemeshReport {
        target_edge_cm: target,
        iterations,
        mean_edge_before_cm: s.mean_edge_length(),
        ..Default::default()
    };
    if !(target > 0.0) || s.triangles.is_empty() {
        r.mean_edge_after_cm = r.mean_edge_before_cm;
        return r;
    }
    let reference = { crate::mesh::parry_trimesh(&s.vertices, s.triangles.clone()).ok() };
    let hi = 4.0 / 3.0 * target;
    let lo = 4.0 / 5.0 * target;
    for it in 0..iterations {
        progress.step("remeshing", it as u64, iterations as u64);
        for _ in 0..12 {
            let n = split_pass(s, hi);
            r.splits += n;
            if n == 0 {
                break;
            }
        }
        for _ in 0..12 {
            let n = collapse_pass(s, lo, hi, boundary);
            r.collapses += n;
            if n == 0 {
                break;
            }
        }
        compact(s);
        for _ in 0..3 {
            let n = flip_pass(s);
            r.flips += n;
            if n == 0 {
                break;
            }
        }
        relax(s, reference.as_ref());
    }
    compact(s);
    if let Some(m) = &reference {
        r.max_deviation_cm = s
            .vertices
            .iter()
            .map(|p| {
                let q = PPoint::new(p.x, p.y, p.z);
                let pr = m.project_local_point(&q, false).point;
                (pr - q).norm()
            })
            .fold(0.0, f64::max);
    }
    r.mean_edge_after_cm = s.mean_edge_length();
    r
}

/// Vertices that must stay: on boundary or non-manifold edges, or on a
/// border between groups.
fn fixed_vertices(s: &Surface, em: &EdgeMap) -> Vec<bool> {
    fixed_and_boundary(s, em).0
}

/// The fixed vertices, and those of them fixed only by lying on one
/// boundary loop (on exactly two boundary edges, no other feature edge).
fn fixed_and_boundary(s: &Surface, em: &EdgeMap) -> (Vec<bool>, Vec<bool>) {
    let mut fixed = vec![false; s.vertices.len()];
    let mut open_edges = vec![0u8; s.vertices.len()];
    let mut other = vec![false; s.vertices.len()];
    for e in 0..em.len() {
        let h = em.half_edges(e);
        let border =
            h.len() != 2 || s.face_group[(h[0] / 3) as usize] != s.face_group[(h[1] / 3) as usize];
        if border {
            for &v in &em.edges[e] {
                fixed[v as usize] = true;
                if h.len() == 1 {
                    open_edges[v as usize] = open_edges[v as usize].saturating_add(1);
                } else {
                    other[v as usize] = true;
                }
            }
        }
    }
    let on_loop = (0..s.vertices.len())
        .map(|v| open_edges[v] == 2 && !other[v])
        .collect();
    (fixed, on_loop)
}

fn corner(s: &Surface, h: u32, k: usize) -> u32 {
    s.triangles[(h / 3) as usize][((h % 3) as usize + k) % 3]
}

fn split_pass(s: &mut Surface, hi: f64) -> usize {
    let em = EdgeMap::build(&s.triangles);
    let mut long: Vec<(f64, usize)> = (0..em.len())
        .filter(|&e| em.valence(e) <= 2)
        .map(|e| {
            let [a, b] = em.edges[e];
            ((s.vertices[a as usize] - s.vertices[b as usize]).norm(), e)
        })
        .filter(|(l, _)| *l > hi)
        .collect();
    long.sort_by(|x, y| y.0.total_cmp(&x.0));
    let mut used = vec![false; s.triangles.len()];
    let mut n = 0;
    for (_, e) in long {
        let hs = em.half_edges(e);
        if hs.iter().any(|&h| used[(h / 3) as usize]) {
            continue;
        }
        let [a, b] = em.edges[e];
        let m = s.vertices.len() as u32;
        s.vertices.push(Point3::from(
            (s.vertices[a as usize].coords + s.vertices[b as usize].coords) * 0.5,
        ));
        for &h in hs {
            let f = (h / 3) as usize;
            used[f] = true;
            let k = (h % 3) as usize;
            let t = s.triangles[f];
            let (x, y, z) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
            // x→y is the split edge: (x, m, z) and (m, y, z)
            s.triangles[f] = [x, m, z];
            s.triangles.push([m, y, z]);
            s.face_group.push(s.face_group[f]);
            used.push(true);
        }
        n += 1;
    }
    n
}

fn face_normal(p: &[Point3<f64>], t: [u32; 3]) -> Vector3<f64> {
    let (a, b, c) = (p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]);
    (b - a).cross(&(c - a))
}

fn collapse_pass(s: &mut Surface, lo: f64, hi: f64, boundary: bool) -> usize {
    let em = EdgeMap::build(&s.triangles);
    let (fixed, on_loop) = fixed_and_boundary(s, &em);
    let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
    let (vf_start, vf) = crate::topology::vertex_elements(s.vertices.len(), &s.triangles);
    let mut short: Vec<(f64, usize)> = (0..em.len())
        .filter(|&e| {
            let [a, b] = em.edges[e];
            match em.valence(e) {
                2 => !fixed[a as usize] && !fixed[b as usize],
                // an edge of a boundary loop, both ends on that loop alone
                1 => boundary && on_loop[a as usize] && on_loop[b as usize],
                _ => false,
            }
        })
        .map(|e| {
            let [a, b] = em.edges[e];
            ((s.vertices[a as usize] - s.vertices[b as usize]).norm(), e)
        })
        .filter(|(l, _)| *l < lo)
        .collect();
    short.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut locked = vec![false; s.vertices.len()];
    let mut dead = vec![false; s.triangles.len()];
    let mut map: Vec<u32> = (0..s.vertices.len() as u32).collect();
    let mut n = 0;
    for (_, e) in short {
        let [a, b] = em.edges[e];
        if locked[a as usize] || locked[b as usize] {
            continue;
        }
        let hs = em.half_edges(e);
        let c = corner(s, hs[0], 2);
        let d = if hs.len() == 2 {
            corner(s, hs[1], 2)
        } else {
            c
        };
        // link condition: a and b share exactly the neighbours c and d (c
        // alone on a boundary edge)
        let na = nb.of(a as usize);
        let nbb = nb.of(b as usize);
        let common = na.iter().filter(|x| nbb.binary_search(x).is_ok()).count();
        if common != hs.len() || (hs.len() == 2 && c == d) {
            continue;
        }
        if nb.of(c as usize).len() <= 3 || nb.of(d as usize).len() <= 3 {
            continue;
        }
        // a boundary vertex opposite a boundary edge would pinch the loop
        if hs.len() == 1 && fixed[c as usize] {
            continue;
        }
        let p = Point3::from((s.vertices[a as usize].coords + s.vertices[b as usize].coords) * 0.5);
        if na
            .iter()
            .chain(nbb)
            .any(|&x| x != a && x != b && (s.vertices[x as usize] - p).norm() > hi)
        {
            continue;
        }
        // no face around a or b may flip or collapse
        let f1 = (hs[0] / 3) as usize;
        let f2 = hs.get(1).map_or(f1, |h| (h / 3) as usize);
        let mut ok = true;
        for &v in &[a, b] {
            for &f in &vf[vf_start[v as usize] as usize..vf_start[v as usize + 1] as usize] {
                let f = f as usize;
                if f == f1 || f == f2 {
                    continue;
                }
                let t = s.triangles[f];
                let before = face_normal(&s.vertices, t);
                let mut moved = [
                    s.vertices[t[0] as usize],
                    s.vertices[t[1] as usize],
                    s.vertices[t[2] as usize],
                ];
                for (k, &x) in t.iter().enumerate() {
                    if x == a || x == b {
                        moved[k] = p;
                    }
                }
                let after = (moved[1] - moved[0]).cross(&(moved[2] - moved[0]));
                if after.norm() < 1e-3 * before.norm()
                    || after.normalize().dot(&before.normalize()) < 0.5
                {
                    ok = false;
                    break;
                }
            }
            if !ok {
                break;
            }
        }
        if !ok {
            continue;
        }
        s.vertices[a as usize] = p;
        map[b as usize] = a;
        dead[f1] = true;
        dead[f2] = true;
        for &v in [a, b].iter().chain(na).chain(nbb) {
            locked[v as usize] = true;
        }
        n += 1;
    }
    if n > 0 {
        for t in &mut s.triangles {
            for v in t.iter_mut() {
                *v = map[*v as usize];
            }
        }
        let keep: Vec<bool> = dead.iter().map(|d| !d).collect();
        s.retain_faces(&keep);
    }
    n
}

fn flip_pass(s: &mut Surface) -> usize {
    let em = EdgeMap::build(&s.triangles);
    let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
    let mut boundary = vec![false; s.vertices.len()];
    for e in 0..em.len() {
        if em.valence(e) != 2 {
            for &v in &em.edges[e] {
                boundary[v as usize] = true;
            }
        }
    }
    let mut valence: Vec<i32> = (0..s.vertices.len())
        .map(|v| nb.of(v).len() as i32)
        .collect();
    let target = |v: u32, boundary: &[bool]| if boundary[v as usize] { 4 } else { 6 };
    let mut used = vec![false; s.triangles.len()];
    let mut created: std::collections::HashSet<(u32, u32)> = Default::default();
    let mut n = 0;
    for e in 0..em.len() {
        if em.valence(e) != 2 {
            continue;
        }
        let hs = em.half_edges(e);
        let (f1, f2) = ((hs[0] / 3) as usize, (hs[1] / 3) as usize);
        if used[f1] || used[f2] || s.face_group[f1] != s.face_group[f2] {
            continue;
        }
        // f1 holds a→b, f2 holds b→a
        let a = corner(s, hs[0], 0);
        let b = corner(s, hs[0], 1);
        let c = corner(s, hs[0], 2);
        let d = corner(s, hs[1], 2);
        if c == d || corner(s, hs[1], 0) != b {
            continue;
        }
        let dev = |va: i32, vb: i32, vc: i32, vd: i32| {
            (va - target(a, &boundary)).abs()
                + (vb - target(b, &boundary)).abs()
                + (vc - target(c, &boundary)).abs()
                + (vd - target(d, &boundary)).abs()
        };
        let (va, vb, vc, vd) = (
            valence[a as usize],
            valence[b as usize],
            valence[c as usize],
            valence[d as usize],
        );
        if dev(va - 1, vb - 1, vc + 1, vd + 1) >= dev(va, vb, vc, vd) || va <= 3 || vb <= 3 {
            continue;
        }
        let key = if c < d { (c, d) } else { (d, c) };
        if nb.of(c as usize).binary_search(&d).is_ok() || created.contains(&key) {
            continue;
        }
        let (n1, n2) = (
            face_normal(&s.vertices, s.triangles[f1]),
            face_normal(&s.vertices, s.triangles[f2]),
        );
        if n1.norm() == 0.0 || n2.norm() == 0.0 || n1.normalize().dot(&n2.normalize()) < 0.9 {
            continue; // a crease: flipping would change the shape
        }
        let t1 = [c, a, d];
        let t2 = [d, b, c];
        let (m1, m2) = (face_normal(&s.vertices, t1), face_normal(&s.vertices, t2));
        let avg = (n1 + n2).normalize();
        if m1.norm() < 1e-12
            || m2.norm() < 1e-12
            || m1.normalize().dot(&avg) < 0.5
            || m2.normalize().dot(&avg) < 0.5
        {
            continue;
        }
        s.triangles[f1] = t1;
        s.triangles[f2] = t2;
        used[f1] = true;
        used[f2] = true;
        created.insert(key);
        valence[a as usize] -= 1;
        valence[b as usize] -= 1;
        valence[c as usize] += 1;
        valence[d as usize] += 1;
        n += 1;
    }
    n
}

fn relax(s: &mut Surface, reference: Option<&TriMesh>) {
    let em = EdgeMap::build(&s.triangles);
    let fixed = fixed_vertices(s, &em);
    let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
    let mut normals = vec![Vector3::zeros(); s.vertices.len()];
    for t in &s.triangles {
        let n = face_normal(&s.vertices, *t);
        for &v in t {
            normals[v as usize] += n;
        }
    }
    let old = s.vertices.clone();
    for v in 0..s.vertices.len() {
        let ns = nb.of(v);
        if fixed[v] || ns.is_empty() {
            continue;
        }
        let mut q = Vector3::zeros();
        for &u in ns {
            q += old[u as usize].coords;
        }
        q /= ns.len() as f64;
        let p = old[v].coords;
        let n = normals[v];
        let moved = if n.norm() > 0.0 {
            let n = n.normalize();
            q + n * n.dot(&(p - q))
        } else {
            p
        };
        let mut out = Point3::from(moved);
        if let Some(m) = reference {
            out = Point3::from(
                m.project_local_point(&PPoint::new(out.x, out.y, out.z), false)
                    .point
                    .coords,
            );
        }
        s.vertices[v] = out;
    }
}

/// Drop unused vertices and degenerate faces left by collapses.
fn compact(s: &mut Surface) {
    let keep: Vec<bool> = s
        .triangles
        .iter()
        .map(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .collect();
    if keep.iter().any(|k| !k) {
        s.retain_faces(&keep);
    }
    s.remove_unused_vertices();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::{generate, SampleParams, Shape};
    use crate::topology::boundary_loops;

    fn edge_stats(s: &Surface) -> (f64, f64) {
        let em = EdgeMap::build(&s.triangles);
        let ls: Vec<f64> = em
            .edges
            .iter()
            .map(|[a, b]| (s.vertices[*a as usize] - s.vertices[*b as usize]).norm())
            .collect();
        let mean = ls.iter().sum::<f64>() / ls.len() as f64;
        let sd = (ls.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / ls.len() as f64).sqrt();
        (mean, sd / mean)
    }

    #[test]
    fn coarse_and_fine_targets_are_reached_and_the_tube_is_kept() {
        for (edge, target) in [(0.4, 0.2), (0.15, 0.35)] {
            let p = SampleParams {
                edge,
                length: 12.0,
                ..Shape::Colon.defaults()
            };
            let sample = generate(&p).unwrap();
            let mut s = sample.surface.clone();
            let vol0 = s.signed_volume();
            let rep = remesh(&mut s, target, 5);
            let (mean, cv) = edge_stats(&s);
            assert!(
                (mean / target - 1.0).abs() < 0.2,
                "edge {edge} -> {target}: mean {mean}"
            );
            assert!(cv < 0.35, "edge lengths too uneven: cv {cv}");
            let em = EdgeMap::build(&s.triangles);
            assert_eq!(em.boundary_edge_count(), 0);
            assert_eq!(em.non_manifold_edge_count(), 0);
            assert!(em.is_consistently_oriented_with(&s.triangles));
            assert!((s.signed_volume() / vol0 - 1.0).abs() < 0.02);
            assert!(rep.max_deviation_cm < 1e-6, "{rep:?}");
            // side vertices stay on the cylinder
            for v in &s.vertices {
                if v.x > 0.5 && v.x < p.length - 0.5 {
                    let r = (v.y * v.y + v.z * v.z).sqrt();
                    assert!((r - p.radius).abs() < 0.02 * p.radius, "r {r}");
                }
            }
        }
    }

    #[test]
    fn openings_and_group_borders_keep_their_vertices() {
        let p = SampleParams {
            edge: 0.2,
            length: 8.0,
            capped: false,
            bands: 2,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        let loops_before: Vec<usize> = boundary_loops(&s.triangles)
            .iter()
            .map(|l| l.len())
            .collect();
        remesh(&mut s, 0.4, 4);
        let loops_after = boundary_loops(&s.triangles);
        assert_eq!(loops_after.len(), 2);
        for (l, n) in loops_after.iter().zip(loops_before) {
            assert_eq!(l.len(), n, "an opening lost vertices");
            for &v in l {
                let x = s.vertices[v as usize].x;
                assert!(x.abs() < 1e-9 || (x - p.length).abs() < 1e-9);
            }
        }
        assert_eq!(s.group_face_counts().len(), 2);
        assert!(s.group_face_counts().iter().all(|&c| c > 0));
    }
}
