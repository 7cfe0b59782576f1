//! Taubin λ|μ smoothing: a shrinking step λ followed by an inflating step μ
//! (μ < −λ), which removes noise without the shrinkage of plain Laplacian
//! smoothing (Taubin 1995). Uniform umbrella weights; fixed vertices (the
//! boundary rings) do not move.

use crate::topology::VertexNeighbours;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

pub fn taubin(
    vertices: &mut [Point3<f64>],
    triangles: &[[u32; 3]],
    fixed: &[bool],
    iterations: usize,
    lambda: f64,
    mu: f64,
    progress: &dyn crate::progress::Progress,
) {
    if iterations == 0 {
        return;
    }
    let nb = VertexNeighbours::build(vertices.len(), triangles);
    let mut next = vertices.to_vec();
    for it in 0..iterations {
        progress.step("smoothing", it as u64, iterations as u64);
        for factor in [lambda, mu] {
            next.par_iter_mut().enumerate().for_each(|(v, out)| {
                let p = vertices[v];
                let ns = nb.of(v);
                if fixed[v] || ns.is_empty() {
                    *out = p;
                    return;
                }
                let mut c = Vector3::zeros();
                for &u in ns {
                    c += vertices[u as usize].coords;
                }
                c /= ns.len() as f64;
                *out = p + (c - p.coords) * factor;
            });
            vertices.copy_from_slice(&next);
        }
    }
}
