//! Consistent orientation by breadth-first propagation across manifold
//! edges, then a global flip so that the faces point out of the lumen.

use crate::mesh::Surface;
use crate::topology::{direction, EdgeMap};
use std::collections::VecDeque;

pub struct OrientResult {
    /// Faces whose corner order was reversed.
    pub flipped: usize,
    /// Manifold edges whose two faces could not be made to agree (a
    /// Möbius-like surface); 0 for any orientable surface.
    pub conflicts: usize,
    /// Separately oriented patches (more than the number of components when
    /// non-manifold edges cut a component apart).
    pub patches: usize,
}

/// Make neighbouring faces agree. Does not decide inside from outside.
pub fn make_consistent(s: &mut Surface) -> OrientResult {
    let em = EdgeMap::build(&s.triangles);
    let n = s.triangles.len();
    let mut flip = vec![false; n];
    let mut seen = vec![false; n];
    let mut conflicts = 0;
    let mut patches = 0;
    let mut queue = VecDeque::new();
    for f0 in 0..n {
        if seen[f0] {
            continue;
        }
        patches += 1;
        seen[f0] = true;
        queue.push_back(f0);
        while let Some(f) = queue.pop_front() {
            for k in 0..3 {
                let hf = (3 * f + k) as u32;
                let e = em.edge_of[hf as usize] as usize;
                let hs = em.half_edges(e);
                if hs.len() != 2 {
                    continue;
                }
                let hg = if hs[0] == hf { hs[1] } else { hs[0] };
                let g = (hg / 3) as usize;
                if g == f {
                    continue;
                }
                let eff_f = direction(&s.triangles, hf) ^ flip[f];
                let want = direction(&s.triangles, hg) ^ !eff_f;
                if !seen[g] {
                    seen[g] = true;
                    flip[g] = want;
                    queue.push_back(g);
                } else if flip[g] != want {
                    conflicts += 1;
                }
            }
        }
    }
    let mut flipped = 0;
    for (f, t) in s.triangles.iter_mut().enumerate() {
        if flip[f] {
            t.swap(1, 2);
            flipped += 1;
        }
    }
    OrientResult {
        flipped,
        // each conflicting edge is seen from both sides
        conflicts: conflicts / 2,
        patches,
    }
}

/// Signed volume of the surface closed by a fan over each boundary loop;
/// positive when faces point outward. Works for open tubes too.
pub fn closed_signed_volume(s: &Surface, loops: &[Vec<u32>]) -> f64 {
    let mut v = s.signed_volume() * 6.0;
    let o = s.centroid();
    for lp in loops {
        if lp.len() < 3 {
            continue;
        }
        let mut c = nalgebra::Vector3::zeros();
        for &i in lp {
            c += s.vertices[i as usize].coords;
        }
        let c = nalgebra::Point3::from(c / lp.len() as f64);
        // the fan closes the loop traversed backwards
        for i in 0..lp.len() {
            let a = s.vertices[lp[(i + 1) % lp.len()] as usize];
            let b = s.vertices[lp[i] as usize];
            v += (a - o).dot(&(b - o).cross(&(c - o)));
        }
    }
    v / 6.0
}

/// Flip every face.
pub fn flip_all(s: &mut Surface) {
    for t in &mut s.triangles {
        t.swap(1, 2);
    }
}
