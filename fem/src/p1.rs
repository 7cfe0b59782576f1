//! P1 (linear) tetrahedra and triangles.

use nalgebra::{Matrix3, Point3, Vector3};
use rayon::prelude::*;

use crate::sparse::Csc;
use crate::FemError;

/// Geometry of a P1 tetrahedral mesh: per-cell gradients of the four hat
/// functions and volumes, and node → cells adjacency.
#[derive(Debug, Clone)]
pub struct P1 {
    pub n_nodes: usize,
    pub tets: Vec<[u32; 4]>,
    /// ∇φ_k on each cell (constant), k = 0..4.
    pub grads: Vec<[Vector3<f64>; 4]>,
    pub volumes: Vec<f64>,
    node_cells_start: Vec<u32>,
    node_cells: Vec<u32>,
}

impl P1 {
    /// Fails on a degenerate or inverted tetrahedron (gmsh orients its
    /// tetrahedra positively) or an out-of-range node.
    pub fn new(vertices: &[Point3<f64>], tets: &[[u32; 4]]) -> Result<P1, FemError> {
        let n = vertices.len();
        for t in tets {
            for &v in t {
                if v as usize >= n {
                    return Err(FemError::BadNode { node: v, nodes: n });
                }
            }
        }
        let geo: Vec<Result<([Vector3<f64>; 4], f64), FemError>> = tets
            .par_iter()
            .enumerate()
            .map(|(i, t)| {
                let p = t.map(|v| vertices[v as usize]);
                let j = Matrix3::from_columns(&[p[1] - p[0], p[2] - p[0], p[3] - p[0]]);
                let det = j.determinant();
                let vol = det / 6.0;
                let scale = (p[1] - p[0])
                    .norm()
                    .max((p[2] - p[0]).norm())
                    .max((p[3] - p[0]).norm());
                if !(vol > 1e-14 * scale.powi(3)) {
                    return Err(FemError::BadTet {
                        tet: i,
                        volume: vol,
                    });
                }
                // rows of J⁻¹ are ∇λ1..∇λ3; ∇λ0 = −(sum)
                let inv = j.try_inverse().ok_or(FemError::BadTet {
                    tet: i,
                    volume: vol,
                })?;
                let g1 = inv.row(0).transpose();
                let g2 = inv.row(1).transpose();
                let g3 = inv.row(2).transpose();
                Ok(([-(g1 + g2 + g3), g1, g2, g3], vol))
            })
            .collect();
        let mut grads = Vec::with_capacity(tets.len());
        let mut volumes = Vec::with_capacity(tets.len());
        for g in geo {
            let (g, v) = g?;
            grads.push(g);
            volumes.push(v);
        }
        let (node_cells_start, node_cells) = gut_mesh::topology::vertex_elements(n, tets);
        Ok(P1 {
            n_nodes: n,
            tets: tets.to_vec(),
            grads,
            volumes,
            node_cells_start,
            node_cells,
        })
    }

    pub fn cells_of(&self, node: usize) -> &[u32] {
        &self.node_cells
            [self.node_cells_start[node] as usize..self.node_cells_start[node + 1] as usize]
    }

    pub fn total_volume(&self) -> f64 {
        self.volumes.iter().sum()
    }

    /// Assemble Σ_cells w(c) · local(c, a, b) into a symmetric sparse
    /// matrix, column by column in parallel. `local` gives the entry for
    /// the local corners (a, b) of cell c.
    fn assemble(&self, local: impl Fn(usize, usize, usize) -> f64 + Sync) -> Csc {
        let columns: Vec<Vec<(u32, f64)>> = (0..self.n_nodes)
            .into_par_iter()
            .map(|j| {
                let mut col: Vec<(u32, f64)> = Vec::with_capacity(16);
                for &c in self.cells_of(j) {
                    let t = self.tets[c as usize];
                    let b = t.iter().position(|&v| v as usize == j).unwrap_or(0);
                    for (a, &i) in t.iter().enumerate() {
                        col.push((i, local(c as usize, a, b)));
                    }
                }
                col.sort_unstable_by_key(|e| e.0);
                let mut out: Vec<(u32, f64)> = Vec::with_capacity(col.len() / 3 + 1);
                for (i, v) in col {
                    match out.last_mut() {
                        Some(last) if last.0 == i => last.1 += v,
                        _ => out.push((i, v)),
                    }
                }
                out
            })
            .collect();
        Csc::from_columns(self.n_nodes, columns)
    }

    /// Stiffness matrix ∫ k ∇φ_i·∇φ_j with a per-cell coefficient `k`
    /// (1 everywhere when `None`).
    pub fn stiffness(&self, k: Option<&[f64]>) -> Csc {
        self.assemble(|c, a, b| {
            let w = k.map_or(1.0, |k| k[c]);
            w * self.volumes[c] * self.grads[c][a].dot(&self.grads[c][b])
        })
    }

    /// Anisotropic stiffness ∫ ∇φ_i·D ∇φ_j with a per-cell tensor.
    pub fn stiffness_tensor(&self, d: &[Matrix3<f64>]) -> Csc {
        self.assemble(|c, a, b| self.volumes[c] * self.grads[c][a].dot(&(d[c] * self.grads[c][b])))
    }

    /// Consistent mass matrix ∫ φ_i φ_j = |T|/20 (1 + δ_ij).
    pub fn mass(&self) -> Csc {
        self.assemble(|c, a, b| self.volumes[c] / 20.0 * if a == b { 2.0 } else { 1.0 })
    }

    /// Lumped (row-sum) mass: |T|/4 to each corner.
    pub fn lumped_mass(&self) -> Vec<f64> {
        let mut m = vec![0.0; self.n_nodes];
        for (t, &v) in self.tets.iter().zip(&self.volumes) {
            for &i in t {
                m[i as usize] += 0.25 * v;
            }
        }
        m
    }

    /// Gradient of a nodal field on each cell.
    pub fn cell_gradients(&self, u: &[f64]) -> Vec<Vector3<f64>> {
        self.tets
            .par_iter()
            .zip(&self.grads)
            .map(|(t, g)| (0..4).map(|k| g[k] * u[t[k] as usize]).sum())
            .collect()
    }

    /// Volume-weighted average of the cell gradients around each node.
    pub fn nodal_gradients(&self, u: &[f64]) -> Vec<Vector3<f64>> {
        let cell = self.cell_gradients(u);
        (0..self.n_nodes)
            .into_par_iter()
            .map(|j| {
                let (mut acc, mut w) = (Vector3::zeros(), 0.0);
                for &c in self.cells_of(j) {
                    acc += cell[c as usize] * self.volumes[c as usize];
                    w += self.volumes[c as usize];
                }
                if w > 0.0 {
                    acc / w
                } else {
                    acc
                }
            })
            .collect()
    }

    /// L2 norm of (u − f) with the consistent mass (exact for P1 data).
    pub fn l2_error(&self, u: &[f64], exact: &[f64]) -> f64 {
        let e: Vec<f64> = u.iter().zip(exact).map(|(a, b)| a - b).collect();
        let mut s = 0.0;
        for (t, &v) in self.tets.iter().zip(&self.volumes) {
            let sum: f64 = t.iter().map(|&i| e[i as usize]).sum();
            let sq: f64 = t.iter().map(|&i| e[i as usize].powi(2)).sum();
            // ∫ (Σ e_i φ_i)² = |T|/20 (Σ e_i² + (Σ e_i)²)
            s += v / 20.0 * (sq + sum * sum);
        }
        s.sqrt()
    }
}

/// The P1 (cotangent) Laplace–Beltrami stiffness of a triangulated
/// surface: K_ij = −(cot α_ij + cot β_ij)/2 for an edge ij, rows summing to
/// zero. Degenerate triangles add nothing.
pub fn surface_stiffness(vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> Csc {
    let n = vertices.len();
    let mut cols: Vec<std::collections::BTreeMap<u32, f64>> = vec![Default::default(); n];
    for t in triangles {
        let p = t.map(|v| vertices[v as usize]);
        let area2 = (p[1] - p[0]).cross(&(p[2] - p[0])).norm();
        if !(area2 > 0.0) {
            continue;
        }
        for k in 0..3 {
            // the angle at vertex k faces the edge (i, j)
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            let (a, b) = (p[i] - p[k], p[j] - p[k]);
            let w = 0.5 * a.dot(&b) / area2; // ½ cot of the angle at k
            let (vi, vj) = (t[i], t[j]);
            *cols[vi as usize].entry(vj).or_default() -= w;
            *cols[vj as usize].entry(vi).or_default() -= w;
            *cols[vi as usize].entry(vi).or_default() += w;
            *cols[vj as usize].entry(vj).or_default() += w;
        }
    }
    Csc::from_columns(
        n,
        cols.into_iter().map(|c| c.into_iter().collect()).collect(),
    )
}
