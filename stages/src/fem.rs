//! P1 finite elements on tetrahedra: element gradients, stiffness and mass
//! matrices assembled in parallel, Dirichlet conditions by elimination, a
//! sparse SPD solve (faer Cholesky, or Jacobi-preconditioned CG), and
//! gradient recovery at nodes.
//!
//! Matrices are symmetric and stored in full (both triangles) in
//! compressed columns; a column is assembled by the thread that owns it,
//! from the tetrahedra around its node, so assembly needs no locks.

use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::Side;
use nalgebra::{Matrix3, Point3, Vector3};
use rayon::prelude::*;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FemError {
    #[error("tetrahedron {tet} has no volume or is inverted (signed volume {volume:e})")]
    BadTet { tet: usize, volume: f64 },
    #[error("node {node} is referenced by a tetrahedron but the mesh has {nodes} nodes")]
    BadNode { node: u32, nodes: usize },
    #[error("the problem has no Dirichlet nodes: the solution is not unique")]
    NoDirichlet,
    #[error("the system is not positive definite (is every part of the mesh connected to a Dirichlet node?)")]
    NotPositiveDefinite,
    #[error(
        "conjugate gradients did not converge in {iterations} iterations (residual {residual:e})"
    )]
    NoConvergence { iterations: usize, residual: f64 },
    #[error("the sparse solver failed: {0}")]
    Solver(String),
}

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
        let (node_cells_start, node_cells) = crate::topology::vertex_elements(n, tets);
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

/// A symmetric sparse matrix, both triangles stored, compressed columns.
#[derive(Debug, Clone, PartialEq)]
pub struct Csc {
    pub n: usize,
    pub col_ptr: Vec<usize>,
    pub row_idx: Vec<usize>,
    pub values: Vec<f64>,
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

impl Csc {
    fn from_columns(n: usize, columns: Vec<Vec<(u32, f64)>>) -> Csc {
        let nnz: usize = columns.iter().map(|c| c.len()).sum();
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(nnz);
        let mut values = Vec::with_capacity(nnz);
        col_ptr.push(0);
        for c in columns {
            for (i, v) in c {
                row_idx.push(i as usize);
                values.push(v);
            }
            col_ptr.push(row_idx.len());
        }
        Csc {
            n,
            col_ptr,
            row_idx,
            values,
        }
    }

    pub fn nnz(&self) -> usize {
        self.values.len()
    }

    /// self + s · other (same pattern required: both from one mesh).
    pub fn add_scaled(&self, s: f64, other: &Csc) -> Csc {
        assert_eq!(self.col_ptr, other.col_ptr, "patterns differ");
        Csc {
            values: self
                .values
                .iter()
                .zip(&other.values)
                .map(|(a, b)| a + s * b)
                .collect(),
            ..self.clone()
        }
    }

    /// s · self + diag(d), on self's pattern (which holds the diagonal).
    pub fn scaled_plus_diagonal(&self, s: f64, d: &[f64]) -> Csc {
        let mut values: Vec<f64> = self.values.iter().map(|v| s * v).collect();
        for j in 0..self.n {
            for k in self.col_ptr[j]..self.col_ptr[j + 1] {
                if self.row_idx[k] == j {
                    values[k] += d[j];
                }
            }
        }
        Csc {
            values,
            ..self.clone()
        }
    }

    /// y = A x (A symmetric: column j of A is row j).
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        y.par_iter_mut().enumerate().for_each(|(j, yj)| {
            let r = self.col_ptr[j]..self.col_ptr[j + 1];
            *yj = self.row_idx[r.clone()]
                .iter()
                .zip(&self.values[r])
                .map(|(&i, &v)| v * x[i])
                .sum();
        });
    }

    pub fn diagonal(&self) -> Vec<f64> {
        (0..self.n)
            .map(|j| {
                let r = self.col_ptr[j]..self.col_ptr[j + 1];
                self.row_idx[r.clone()]
                    .iter()
                    .zip(&self.values[r])
                    .find(|(&i, _)| i == j)
                    .map_or(0.0, |(_, &v)| v)
            })
            .collect()
    }

    fn as_faer(&self) -> SparseColMatRef<'_, usize, f64> {
        let sym = SymbolicSparseColMatRef::new_checked(
            self.n,
            self.n,
            &self.col_ptr,
            None,
            &self.row_idx,
        );
        SparseColMatRef::new(sym, &self.values)
    }
}

/// Which linear solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solver {
    /// Sparse Cholesky (faer, fill-reducing ordering).
    Cholesky,
    /// Jacobi-preconditioned conjugate gradients to a relative residual.
    Cg {
        tolerance: f64,
        max_iterations: usize,
    },
}

/// A factorised SPD matrix, for repeated solves with one matrix.
pub struct Factor {
    llt: faer::sparse::linalg::solvers::Llt<usize, f64>,
    n: usize,
}

impl Factor {
    pub fn new(a: &Csc) -> Result<Factor, FemError> {
        let llt = a.as_faer().sp_cholesky(Side::Lower).map_err(|e| match e {
            faer::sparse::linalg::LltError::Numeric(_) => FemError::NotPositiveDefinite,
            other => FemError::Solver(format!("{other:?}")),
        })?;
        Ok(Factor { llt, n: a.n })
    }

    /// Solve A x = b in place.
    pub fn solve_in_place(&self, b: &mut [f64]) {
        let m = faer::MatMut::from_column_major_slice_mut(b, self.n, 1);
        self.llt.solve_in_place(m);
    }
}

/// What a solve did.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct SolveStats {
    pub unknowns: usize,
    pub nonzeros: usize,
    /// CG iterations (0 for Cholesky).
    pub iterations: usize,
    /// Relative residual ‖b − A x‖ / ‖b‖ of the reduced system.
    pub residual: f64,
}

/// u·v summed in fixed chunks, in parallel, then in order: the same bits
/// on every run (a work-stealing reduction's order, and so its rounding,
/// changes from run to run, and results must not).
pub fn deterministic_dot(u: &[f64], v: &[f64]) -> f64 {
    const CHUNK: usize = 4096;
    let parts: Vec<f64> = u
        .par_chunks(CHUNK)
        .zip(v.par_chunks(CHUNK))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>())
        .collect();
    parts.iter().sum()
}

/// Jacobi-preconditioned CG on `a x = b`, from the initial `x`.
pub fn cg(
    a: &Csc,
    b: &[f64],
    x: &mut [f64],
    tolerance: f64,
    max_iterations: usize,
) -> Result<usize, FemError> {
    let n = a.n;
    let dinv: Vec<f64> = a
        .diagonal()
        .iter()
        .map(|&d| if d > 0.0 { 1.0 / d } else { 1.0 })
        .collect();
    let dot = |u: &[f64], v: &[f64]| -> f64 { deterministic_dot(u, v) };
    let mut r = vec![0.0; n];
    a.mul_vec(x, &mut r);
    r.par_iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
    let bnorm = dot(b, b).sqrt().max(f64::MIN_POSITIVE);
    let mut z: Vec<f64> = r.iter().zip(&dinv).map(|(a, b)| a * b).collect();
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut q = vec![0.0; n];
    for it in 0..max_iterations {
        if dot(&r, &r).sqrt() <= tolerance * bnorm {
            return Ok(it);
        }
        a.mul_vec(&p, &mut q);
        let pq = dot(&p, &q);
        if !(pq > 0.0) {
            return Err(FemError::NotPositiveDefinite);
        }
        let alpha = rz / pq;
        x.par_iter_mut()
            .zip(&p)
            .for_each(|(xi, pi)| *xi += alpha * pi);
        r.par_iter_mut()
            .zip(&q)
            .for_each(|(ri, qi)| *ri -= alpha * qi);
        z.par_iter_mut()
            .zip(&r)
            .zip(&dinv)
            .for_each(|((zi, ri), di)| *zi = ri * di);
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        p.par_iter_mut()
            .zip(&z)
            .for_each(|(pi, zi)| *pi = zi + beta * *pi);
    }
    let res = dot(&r, &r).sqrt() / bnorm;
    if res <= tolerance {
        Ok(max_iterations)
    } else {
        Err(FemError::NoConvergence {
            iterations: max_iterations,
            residual: res,
        })
    }
}

/// Solve A u = f with u = g on the Dirichlet nodes (given as (node, value);
/// a node given twice takes its last value). `f` is the load vector (zeros
/// for Laplace). The Dirichlet nodes are eliminated and the reduced SPD
/// system solved.
pub fn solve_dirichlet(
    a: &Csc,
    f: Option<&[f64]>,
    dirichlet: &[(u32, f64)],
    solver: Solver,
) -> Result<(Vec<f64>, SolveStats), FemError> {
    let n = a.n;
    if dirichlet.is_empty() {
        return Err(FemError::NoDirichlet);
    }
    let mut fixed: Vec<Option<f64>> = vec![None; n];
    for &(v, g) in dirichlet {
        if v as usize >= n {
            return Err(FemError::BadNode { node: v, nodes: n });
        }
        fixed[v as usize] = Some(g);
    }
    // reduced numbering of the free nodes
    let mut index = vec![usize::MAX; n];
    let mut free = Vec::new();
    for v in 0..n {
        if fixed[v].is_none() {
            index[v] = free.len();
            free.push(v);
        }
    }
    let mut u: Vec<f64> = fixed.iter().map(|g| g.unwrap_or(0.0)).collect();
    if free.is_empty() {
        return Ok((u, SolveStats::default()));
    }
    // rhs = f_free − A_fd g ; reduced matrix A_ff
    let mut rhs: Vec<f64> = free.iter().map(|&v| f.map_or(0.0, |f| f[v])).collect();
    let mut col_ptr = Vec::with_capacity(free.len() + 1);
    let mut row_idx = Vec::new();
    let mut values = Vec::new();
    col_ptr.push(0);
    for &j in &free {
        for k in a.col_ptr[j]..a.col_ptr[j + 1] {
            let i = a.row_idx[k];
            if let Some(g) = fixed[i] {
                // symmetric: A_ji = A_ij
                rhs[index[j]] -= a.values[k] * g;
            } else {
                row_idx.push(index[i]);
                values.push(a.values[k]);
            }
        }
        col_ptr.push(row_idx.len());
    }
    let red = Csc {
        n: free.len(),
        col_ptr,
        row_idx,
        values,
    };
    let mut x = vec![0.0; red.n];
    let iterations = match solver {
        Solver::Cholesky => {
            x.copy_from_slice(&rhs);
            Factor::new(&red)?.solve_in_place(&mut x);
            0
        }
        Solver::Cg {
            tolerance,
            max_iterations,
        } => cg(&red, &rhs, &mut x, tolerance, max_iterations)?,
    };
    let mut ax = vec![0.0; red.n];
    red.mul_vec(&x, &mut ax);
    let num: f64 = ax
        .iter()
        .zip(&rhs)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let den: f64 = rhs
        .iter()
        .map(|b| b * b)
        .sum::<f64>()
        .sqrt()
        .max(f64::MIN_POSITIVE);
    for (k, &v) in free.iter().enumerate() {
        u[v] = x[k];
    }
    Ok((
        u,
        SolveStats {
            unknowns: red.n,
            nonzeros: red.nnz(),
            iterations,
            residual: num / den,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::annulus_tets;

    fn unit_tet() -> (Vec<Point3<f64>>, Vec<[u32; 4]>) {
        (
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 1, 2, 3]],
        )
    }

    #[test]
    fn element_matrices_of_the_unit_tet() {
        let (v, t) = unit_tet();
        let p = P1::new(&v, &t).unwrap();
        assert!((p.volumes[0] - 1.0 / 6.0).abs() < 1e-15);
        let k = p.stiffness(None);
        // known P1 stiffness of the reference tet: diag (1/2, 1/6, 1/6, 1/6)
        let d = k.diagonal();
        for (a, b) in d.iter().zip([0.5, 1.0 / 6.0, 1.0 / 6.0, 1.0 / 6.0]) {
            assert!((a - b).abs() < 1e-14, "{d:?}");
        }
        // rows sum to zero (constants are in the kernel)
        let mut y = vec![0.0; 4];
        k.mul_vec(&[1.0; 4], &mut y);
        assert!(y.iter().all(|x| x.abs() < 1e-14));
        let m = p.mass();
        let mut y = vec![0.0; 4];
        m.mul_vec(&[1.0; 4], &mut y);
        let total: f64 = y.iter().sum();
        assert!((total - 1.0 / 6.0).abs() < 1e-15);
        assert_eq!(p.lumped_mass(), vec![1.0 / 24.0; 4]);
    }

    #[test]
    fn inverted_tets_are_refused() {
        let (v, _) = unit_tet();
        assert!(matches!(
            P1::new(&v, &[[0, 2, 1, 3]]),
            Err(FemError::BadTet { tet: 0, .. })
        ));
        assert!(matches!(
            P1::new(&v, &[[0, 1, 2, 9]]),
            Err(FemError::BadNode { node: 9, .. })
        ));
    }

    #[test]
    fn linear_fields_are_reproduced_exactly_with_exact_gradients() {
        let m = annulus_tets(1.0, 1.5, 2.0, 3, 16, 4);
        let p = P1::new(&m.vertices, &m.tets).unwrap();
        let k = p.stiffness(None);
        let g = Vector3::new(0.3, -0.7, 1.1);
        let exact: Vec<f64> = m.vertices.iter().map(|q| g.dot(&q.coords) + 2.0).collect();
        // Dirichlet on every boundary node: the discrete harmonic function
        // with linear data is that linear function
        let bnd: Vec<(u32, f64)> = m
            .boundary_nodes()
            .into_iter()
            .map(|v| (v, exact[v as usize]))
            .collect();
        for solver in [
            Solver::Cholesky,
            Solver::Cg {
                tolerance: 1e-13,
                max_iterations: 2000,
            },
        ] {
            let (u, st) = solve_dirichlet(&k, None, &bnd, solver).unwrap();
            assert!(st.unknowns > 0);
            for (a, b) in u.iter().zip(&exact) {
                assert!((a - b).abs() < 1e-10, "{solver:?}");
            }
            for gr in p.nodal_gradients(&u) {
                assert!((gr - g).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn laplace_on_an_annulus_converges_at_second_order() {
        // u = ln(r/ri)/ln(ro/ri): 0 on the inner wall, 1 on the outer
        let (ri, ro) = (1.0, 2.0);
        let mut errors = Vec::new();
        for k in [2usize, 4, 8] {
            let m = annulus_tets(ri, ro, 0.5, 2 * k, 24 * k, k);
            let p = P1::new(&m.vertices, &m.tets).unwrap();
            let a = p.stiffness(None);
            let r = |q: &Point3<f64>| (q.x * q.x + q.y * q.y).sqrt();
            let bc: Vec<(u32, f64)> = m
                .vertices
                .iter()
                .enumerate()
                .filter_map(|(i, q)| {
                    let rr = r(q);
                    if (rr - ri).abs() < 1e-9 {
                        Some((i as u32, 0.0))
                    } else if (rr - ro).abs() < 1e-9 {
                        Some((i as u32, 1.0))
                    } else {
                        None
                    }
                })
                .collect();
            let (u, _) = solve_dirichlet(&a, None, &bc, Solver::Cholesky).unwrap();
            let exact: Vec<f64> = m
                .vertices
                .iter()
                .map(|q| (r(q) / ri).ln() / (ro / ri).ln())
                .collect();
            errors.push(p.l2_error(&u, &exact));
        }
        // (measured: 8.2e-4, 2.3e-4, 5.8e-5: orders 1.87, 1.97)
        let orders: Vec<f64> = errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
        assert!(
            orders.iter().all(|&o| o > 1.8 && o < 2.2),
            "L2 errors {errors:?}"
        );
        assert!(orders[1] > 1.9, "L2 errors {errors:?}");
    }

    #[test]
    fn solves_give_the_same_bits_every_time() {
        let m = annulus_tets(1.0, 1.5, 4.0, 3, 48, 30);
        let p = P1::new(&m.vertices, &m.tets).unwrap();
        let k = p.stiffness(None);
        let bc = m.dirichlet_0_1("inlet", "outlet");
        let solver = Solver::Cg {
            tolerance: 1e-10,
            max_iterations: 10_000,
        };
        let first = solve_dirichlet(&k, None, &bc, solver).unwrap().0;
        for _ in 0..5 {
            assert_eq!(solve_dirichlet(&k, None, &bc, solver).unwrap().0, first);
        }
    }

    #[test]
    fn laplace_beltrami_on_a_cylinder_is_linear_along_it() {
        // a cylinder of radius 1, length 4, 0 at one rim and 1 at the other
        let (nt, nz) = (24usize, 20usize);
        let mut v = Vec::new();
        for k in 0..=nz {
            for j in 0..nt {
                let a = 2.0 * std::f64::consts::PI * j as f64 / nt as f64;
                v.push(Point3::new(a.cos(), a.sin(), 4.0 * k as f64 / nz as f64));
            }
        }
        let id = |k: usize, j: usize| (k * nt + j % nt) as u32;
        let mut t = Vec::new();
        for k in 0..nz {
            for j in 0..nt {
                t.push([id(k, j), id(k, j + 1), id(k + 1, j + 1)]);
                t.push([id(k, j), id(k + 1, j + 1), id(k + 1, j)]);
            }
        }
        let a = surface_stiffness(&v, &t);
        let bc: Vec<(u32, f64)> = (0..nt)
            .map(|j| (id(0, j), 0.0))
            .chain((0..nt).map(|j| (id(nz, j), 1.0)))
            .collect();
        let (u, _) = solve_dirichlet(&a, None, &bc, Solver::Cholesky).unwrap();
        for (p, x) in v.iter().zip(&u) {
            assert!((x - p.z / 4.0).abs() < 1e-9, "{x} at z = {}", p.z);
        }
    }

    #[test]
    fn no_dirichlet_nodes_is_an_error() {
        let (v, t) = unit_tet();
        let p = P1::new(&v, &t).unwrap();
        let k = p.stiffness(None);
        assert_eq!(
            solve_dirichlet(&k, None, &[], Solver::Cholesky).unwrap_err(),
            FemError::NoDirichlet
        );
    }
}
