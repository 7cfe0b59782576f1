//! Sparse SPD solves: Cholesky reused across right-hand sides, or
//! Jacobi-preconditioned CG.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use rayon::prelude::*;
use std::sync::Arc;

use crate::sparse::Csc;
use crate::supernodal::{Packed, Storage};
use crate::FemError;

/// The drop tolerance of a single-precision Cholesky factor's packing
/// (see [`crate::supernodal`]): below single precision's rounding.
const DROP: f32 = 1e-8;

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

/// The symbolic Cholesky of a sparsity pattern (fill-reducing ordering,
/// elimination tree), reused by every [`Factor::with_symbolic`] of a matrix
/// with that pattern.
#[derive(Clone)]
pub struct SymbolicFactor {
    sym: Arc<SymbolicCholesky<usize>>,
    pattern: Arc<(Vec<usize>, Vec<usize>)>,
}

impl SymbolicFactor {
    pub fn new(a: &Csc) -> Result<SymbolicFactor, FemError> {
        let sym = factorize_symbolic_cholesky(
            a.as_faer().symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(|e| FemError::Solver(format!("symbolic Cholesky: {e:?}")))?;
        Ok(SymbolicFactor {
            sym: Arc::new(sym),
            pattern: Arc::new((a.col_ptr.clone(), a.row_idx.clone())),
        })
    }

    /// Nonzeros of the factor L.
    pub fn factor_nonzeros(&self) -> usize {
        self.sym.len_val()
    }
}

/// A factor's values, in double or single precision (shared by the
/// Cholesky and LDLᵀ factorisations).
pub(crate) enum Values {
    Double(Vec<f64>),
    Single(Vec<f32>),
}

/// Run a single-precision solve `f` on `b`: `b` rounded to single, solved
/// in place, and widened back.
pub(crate) fn in_single(b: &mut [f64], f: impl FnOnce(&mut [f32])) {
    let mut x: Vec<f32> = b.iter().map(|&q| q as f32).collect();
    f(&mut x);
    b.iter_mut().zip(&x).for_each(|(b, x)| *b = *x as f64);
}

/// A factorised SPD matrix, for repeated solves with one matrix.
pub struct Factor {
    sym: Arc<SymbolicCholesky<usize>>,
    values: Values,
    /// A single-precision supernodal factor in its solve's layout.
    packed: Option<Packed>,
    n: usize,
}

impl Factor {
    pub fn new(a: &Csc) -> Result<Factor, FemError> {
        Factor::with_symbolic(&SymbolicFactor::new(a)?, a)
    }

    /// The Cholesky factor in single precision: half the bytes of the
    /// double one, and so about half the time of a solve, which is bound
    /// by reading the factor. Its solves are accurate to single precision
    /// (times the condition number): use it for corrections, whose own
    /// size makes that error small.
    pub fn new_single(a: &Csc) -> Result<Factor, FemError> {
        let sym = SymbolicFactor::new(a)?;
        let v32: Vec<f32> = a.values.iter().map(|&v| v as f32).collect();
        let pattern = SymbolicSparseColMatRef::new_checked(a.n, a.n, &a.col_ptr, None, &a.row_idx);
        let mut values = vec![0.0f32; sym.sym.len_val()];
        numeric(&sym.sym, &mut values, SparseColMatRef::new(pattern, &v32))?;
        // The factor of a well-conditioned matrix decays away from the
        // diagonal; in single precision its far entries (and their products
        // in a solve) fall to subnormal numbers, which the processor
        // handles hundreds of times slower. They are zero to any accuracy
        // a single-precision solve has: flush them (the lumped-mass EP
        // factor had 4 % subnormals and solved 1.5× slower than it does
        // without them).
        let big = values.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let tiny = 1e-24 * big;
        values.iter_mut().for_each(|v| {
            if v.abs() < tiny {
                *v = 0.0;
            }
        });
        let packed = match sym.sym.raw() {
            SymbolicCholeskyRaw::Supernodal(sn) => {
                let mut p = Packed::default();
                p.pack::<false>(sn, sym.sym.perm(), &values, DROP, false, Storage::F32);
                Some(p)
            }
            SymbolicCholeskyRaw::Simplicial(_) => None,
        };
        Ok(Factor {
            sym: sym.sym,
            values: Values::Single(values),
            packed,
            n: a.n,
        })
    }

    /// True for a single-precision factor.
    pub fn is_single(&self) -> bool {
        matches!(self.values, Values::Single(_))
    }

    /// Factor `a` on the analysis of its pattern, made once.
    pub fn with_symbolic(sym: &SymbolicFactor, a: &Csc) -> Result<Factor, FemError> {
        if sym.pattern.0 != a.col_ptr || sym.pattern.1 != a.row_idx {
            return Err(FemError::Solver(
                "the matrix's sparsity pattern is not the one analysed".into(),
            ));
        }
        let mut values = vec![0.0f64; sym.sym.len_val()];
        numeric(&sym.sym, &mut values, a.as_faer())?;
        Ok(Factor {
            sym: sym.sym.clone(),
            values: Values::Double(values),
            packed: None,
            n: a.n,
        })
    }

    /// Solve A x = b in place (in the factor's precision). Sequential: a
    /// solve is bound by reading the factor, and faer's parallel one costs
    /// more than it gains on two cores; callers run independent solves
    /// side by side instead (the EP's two layers).
    pub fn solve_in_place(&self, b: &mut [f64]) {
        let par = Par::Seq;
        match &self.values {
            Values::Double(v) => {
                let mut mem = MemBuffer::new(self.sym.solve_in_place_scratch::<f64>(1, par));
                LltRef::<usize, f64>::new(&self.sym, v).solve_in_place_with_conj(
                    Conj::No,
                    MatMut::from_column_major_slice_mut(b, self.n, 1),
                    par,
                    MemStack::new(&mut mem),
                );
            }
            Values::Single(v) => match &self.packed {
                Some(p) => p.solve::<false>(b),
                None => self.solve_single_faer(v, b),
            },
        }
    }

    /// The single-precision solve by faer's own code (the reference of
    /// the one-column solve in the tests; used for simplicial factors).
    fn solve_single_faer(&self, v: &[f32], b: &mut [f64]) {
        let par = Par::Seq;
        in_single(b, |x| {
            let mut mem = MemBuffer::new(self.sym.solve_in_place_scratch::<f32>(1, par));
            LltRef::<usize, f32>::new(&self.sym, v).solve_in_place_with_conj(
                Conj::No,
                MatMut::from_column_major_slice_mut(x, self.n, 1),
                par,
                MemStack::new(&mut mem),
            );
        })
    }
}

/// The numeric Cholesky of `a` into `values` (no regularisation: a pivot
/// that is not positive is an error).
fn numeric<T: faer::traits::ComplexField>(
    sym: &SymbolicCholesky<usize>,
    values: &mut [T],
    a: SparseColMatRef<'_, usize, T>,
) -> Result<(), FemError> {
    let par = Par::rayon(0);
    let mut mem = MemBuffer::new(sym.factorize_numeric_llt_scratch::<T>(par, Default::default()));
    sym.factorize_numeric_llt(
        values,
        a,
        Side::Lower,
        LltRegularization::default(),
        par,
        MemStack::new(&mut mem),
        Default::default(),
    )
    // the one numeric failure: a pivot that is not positive
    .map_err(|_| FemError::NotPositiveDefinite)?;
    Ok(())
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
            method: "conjugate gradients",
            iterations: max_iterations,
            residual: res,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::P1;
    use gut_mesh::samples::annulus_tets;

    /// One analysis, two matrices of its pattern: each solve is that
    /// matrix's (2A gives half the solution), and another pattern is
    /// refused.
    #[test]
    fn a_symbolic_cholesky_is_reused_across_matrices_of_its_pattern() {
        let m = annulus_tets(1.0, 2.0, 2.0, 2, 8, 2);
        let p1 = P1::new(&m.vertices, &m.tets).unwrap();
        let a = p1.stiffness(None).add_scaled(1.0, &p1.mass());
        let sym = SymbolicFactor::new(&a).unwrap();
        let b: Vec<f64> = (0..a.n).map(|i| (i % 5) as f64 - 2.0).collect();
        let mut x1 = b.clone();
        Factor::with_symbolic(&sym, &a)
            .unwrap()
            .solve_in_place(&mut x1);
        let mut x2 = b.clone();
        Factor::with_symbolic(&sym, &a.add_scaled(1.0, &a))
            .unwrap()
            .solve_in_place(&mut x2);
        let mut direct = b.clone();
        Factor::new(&a).unwrap().solve_in_place(&mut direct);
        for i in 0..a.n {
            assert!((x1[i] - direct[i]).abs() < 1e-10 * (1.0 + direct[i].abs()));
            assert!((2.0 * x2[i] - x1[i]).abs() < 1e-10 * (1.0 + x1[i].abs()));
        }
        let other = Csc::from_triplets(2, &[(0, 0, 1.0), (1, 1, 1.0)]);
        assert!(Factor::with_symbolic(&sym, &other).is_err());
    }

    /// The one-column supernodal solve gives faer's single-precision
    /// solution (to single-precision rounding) and the double solve's to
    /// the accuracy of single precision, on a tube whose factor is
    /// supernodal, with the fill-reducing permutation applied; dropping the
    /// negligible rows of the factor (as `new_single` does) leaves some out
    /// and changes the solution by less than single precision's rounding.
    #[test]
    fn the_single_column_supernodal_solve_matches_faers() {
        let m = annulus_tets(1.0, 1.4, 12.0, 3, 24, 60);
        let p1 = P1::new(&m.vertices, &m.tets).unwrap();
        let a = p1.mass().add_scaled(0.05, &p1.stiffness(None));
        let f = Factor::new_single(&a).unwrap();
        let SymbolicCholeskyRaw::Supernodal(sn) = f.sym.raw() else {
            panic!("the test factor is not supernodal")
        };
        assert!(sn.n_supernodes() > 100 && f.sym.perm().is_some());
        let Values::Single(v) = &f.values else {
            panic!()
        };
        let mut all = Packed::default();
        all.pack::<false>(sn, f.sym.perm(), v, 0.0, false, Storage::F32);
        let upper: usize = (0..sn.n_supernodes())
            .map(|s| {
                let nc = sn.supernode_end()[s] - sn.supernode_begin()[s];
                nc * (nc - 1) / 2
            })
            .sum();
        assert_eq!(all.left_out, upper);
        let dropped = f.packed.as_ref().unwrap().left_out - upper;
        assert!(dropped > v.len() / 100, "{dropped} of {}", v.len());
        let b: Vec<f64> = (0..a.n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
        let (mut ours, mut faer, mut exact) = (b.clone(), b.clone(), b.clone());
        all.solve::<false>(&mut ours);
        f.solve_single_faer(v, &mut faer);
        Factor::new(&a).unwrap().solve_in_place(&mut exact);
        let scale = exact.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let diff = |x: &[f64], y: &[f64]| {
            x.iter()
                .zip(y)
                .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()))
                / scale
        };
        assert!(diff(&ours, &faer) < 1e-5, "{}", diff(&ours, &faer));
        assert!(diff(&ours, &exact) < 1e-5, "{}", diff(&ours, &exact));
        // solve_in_place takes the path with the rows dropped
        let mut again = b.clone();
        f.solve_in_place(&mut again);
        assert!(diff(&again, &ours) < 1e-6, "{}", diff(&again, &ours));
        assert!(diff(&again, &exact) < 1e-5, "{}", diff(&again, &exact));
        let mut packed = b.clone();
        f.packed.as_ref().unwrap().solve::<false>(&mut packed);
        assert_eq!(again, packed);
    }
}
