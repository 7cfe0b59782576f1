//! Sparse SPD solves: Cholesky reused across right-hand sides, or
//! Jacobi-preconditioned CG.

use faer::linalg::solvers::Solve;
use faer::Side;
use rayon::prelude::*;

use crate::sparse::Csc;
use crate::FemError;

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
