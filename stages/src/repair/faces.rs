//! Degenerate and duplicate faces.

use crate::mesh::Surface;

/// Faces whose corners are not three distinct vertices.
pub fn repeated_vertex_faces(s: &Surface) -> Vec<bool> {
    s.triangles
        .iter()
        .map(|t| t[0] == t[1] || t[1] == t[2] || t[0] == t[2])
        .collect()
}

/// Faces with three distinct vertices but (numerically) zero area: returns,
/// per such face, its shortest edge, to be collapsed.
pub fn zero_area_faces(s: &Surface, area_eps: f64) -> Vec<(usize, [u32; 2])> {
    let mut out = Vec::new();
    for (f, t) in s.triangles.iter().enumerate() {
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            continue;
        }
        if s.face_area(f) <= area_eps {
            let p = s.triangle_points(f);
            let mut best = (f64::INFINITY, [t[0], t[1]]);
            for k in 0..3 {
                let l = (p[(k + 1) % 3] - p[k]).norm();
                if l < best.0 {
                    best = (l, [t[k], t[(k + 1) % 3]]);
                }
            }
            out.push((f, best.1));
        }
    }
    out
}

/// Faces that repeat an earlier face's vertex set (in either orientation).
pub fn duplicate_faces(s: &Surface) -> Vec<bool> {
    let mut keyed: Vec<([u32; 3], usize)> = s
        .triangles
        .iter()
        .enumerate()
        .map(|(f, t)| {
            let mut k = *t;
            k.sort_unstable();
            (k, f)
        })
        .collect();
    keyed.sort_unstable();
    let mut dup = vec![false; s.triangles.len()];
    for w in keyed.windows(2) {
        if w[0].0 == w[1].0 {
            dup[w[1].1] = true;
        }
    }
    dup
}

/// The faces to drop so that no edge has more than two: at an edge with
/// three or more faces (a flap, a fin a segmentation left, or two sheets
/// glued along an edge), the pair that continues the surface most smoothly
/// across it stays — the two whose third corners lie most nearly opposite
/// round the edge — and the others go. None when there are more than
/// `max_edges` such edges: then they are not a few spots, and mending them
/// face by face would tear the surface. Edges with a corner on a boundary
/// loop of more than RIM_EDGES edges (a tube's ragged rim) are left:
/// dropping faces there would move the tube's opening, which repair's hole
/// filling handles as it is.
pub fn non_manifold_extras(s: &Surface, max_edges: usize) -> Option<Vec<bool>> {
    let em = crate::topology::EdgeMap::build(&s.triangles);
    let edges = em.non_manifold_edges();
    if edges.len() > max_edges {
        return None;
    }
    let mut on_boundary = vec![false; s.vertices.len()];
    for lp in crate::topology::boundary_loops(&s.triangles) {
        if lp.len() > RIM_EDGES {
            for v in lp {
                on_boundary[v as usize] = true;
            }
        }
    }
    let mut drop = vec![false; s.triangles.len()];
    for e in edges {
        let [a, b] = em.edges[e];
        if on_boundary[a as usize] || on_boundary[b as usize] {
            continue;
        }
        let (pa, pb) = (s.vertices[a as usize], s.vertices[b as usize]);
        let axis = (pb - pa).normalize();
        // each face's direction away from the edge, square to it
        let faces: Vec<(usize, nalgebra::Vector3<f64>)> = em
            .half_edges(e)
            .iter()
            .map(|&h| (h / 3) as usize)
            .filter(|&f| !drop[f])
            .filter_map(|f| {
                let c = s.triangles[f].iter().find(|&&v| v != a && v != b)?;
                let w = s.vertices[*c as usize] - pa;
                let w = w - axis * w.dot(&axis);
                (w.norm() > 0.0).then(|| (f, w.normalize()))
            })
            .collect();
        if faces.len() <= 2 {
            continue;
        }
        let mut best = (f64::INFINITY, 0, 1);
        for i in 0..faces.len() {
            for j in i + 1..faces.len() {
                let d = faces[i].1.dot(&faces[j].1);
                if d < best.0 {
                    best = (d, i, j);
                }
            }
        }
        for (k, (f, _)) in faces.iter().enumerate() {
            if k != best.1 && k != best.2 {
                drop[*f] = true;
            }
        }
    }
    Some(drop)
}

/// A boundary loop longer than this is a rim, not a flap's or a slit's.
const RIM_EDGES: usize = 8;
