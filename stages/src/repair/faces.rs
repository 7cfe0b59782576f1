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
