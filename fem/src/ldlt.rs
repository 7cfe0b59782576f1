//! Symmetric indefinite sparse solves (the mixed u–p saddle point
//! [K Bᵀ; B −C] of incompressible mechanics): LDLᵀ with a fill-reducing
//! ordering (nested dissection: `order`), the symbolic analysis done once per sparsity pattern and
//! reused by every numeric refactorisation (Newton iterations, time steps).
//! Pivots whose sign disagrees with the expected one (+ for displacements,
//! − for pressures) are regularised, not rejected.

use crate::order::nested_dissection;
use crate::sparse::Csc;
use crate::FemError;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LdltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::{Conj, MatMut, Par, Side};
use std::sync::Arc;

use crate::solve::{in_single, Values};
use crate::supernodal::{Packed, Storage};

/// The symbolic LDLᵀ of a sparsity pattern (nested dissection, elimination
/// tree, column counts), shared by the factorisations of matrices with
/// that pattern.
#[derive(Clone)]
pub struct SymbolicLdlt {
    sym: Arc<SymbolicCholesky<usize>>,
    /// The pattern it was made for: column pointers and row indices.
    pattern: Arc<(Vec<usize>, Vec<usize>)>,
}

impl SymbolicLdlt {
    pub fn new(a: &Csc) -> Result<SymbolicLdlt, FemError> {
        let (fwd, inv) = nested_dissection(a.n, &a.col_ptr, &a.row_idx)?;
        let perm = PermRef::new_checked(&fwd, &inv, a.n);
        let sym = factorize_symbolic_cholesky(
            a.as_faer().symbolic(),
            Side::Lower,
            SymmetricOrdering::Custom(perm),
            Default::default(),
        )
        .map_err(|e| FemError::Solver(format!("symbolic LDLᵀ: {e:?}")))?;
        Ok(SymbolicLdlt {
            sym: Arc::new(sym),
            pattern: Arc::new((a.col_ptr.clone(), a.row_idx.clone())),
        })
    }

    /// Nonzeros of the factor L.
    pub fn factor_nonzeros(&self) -> usize {
        self.sym.len_val()
    }

    fn fits(&self, a: &Csc) -> bool {
        self.pattern.0 == a.col_ptr && self.pattern.1 == a.row_idx
    }
}

/// A numeric LDLᵀ factorisation, in double or (as a preconditioner, half
/// the memory and bandwidth) single precision.
pub struct Ldlt {
    sym: SymbolicLdlt,
    values: Values,
    /// A single-precision supernodal factor in its solve's layout, and
    /// how its values are stored there.
    packed: Option<Packed>,
    storage: Storage,
    n: usize,
}

/// The drop tolerance of a single-precision factor's packing (see
/// [`crate::supernodal`]) when its values are read in bfloat16, the cheap
/// first try; read in single precision (the fallback of a factor that
/// preconditions poorly), every row is kept. The factor preconditions a
/// Krylov solve, which needs little accuracy, but how much dropping costs
/// depends on the matrix. On the colon's tangent (126 k unknowns, 1 s of
/// electromechanics from 600 s) GMRES took 7.44 iterations a correction
/// with every row kept, 7.47 with 1e-3 and 7.66 with 1e-2 (the solves 1.24,
/// 1.05 and 0.86 s a step), 15.2 with 3e-2, and failed with 1e-1; on the
/// default colon (234 k unknowns, nested dissection) 6.65 with every row
/// and 6.70 with 1e-3, the solves 0.70 and 0.57 s a step. On the saddle
/// matrix of the tests it took 6 with every row, 7 with 1e-6 and 16 with
/// 1e-3.
const DROP_BF16: f32 = 1e-3;

/// How a single-precision factor's values are stored for its solves:
/// bfloat16, half the bytes of single precision (the solve reads them
/// twice and is bound by reading them). On the colon's tangent GMRES took
/// 7.47 iterations a correction with values rounded to bfloat16's 8 bits,
/// 7.44 with single precision's 24.
const STORAGE: Storage = Storage::Bf16;

impl Ldlt {
    /// Factor `a` with the analysis `sym` of its pattern. `signs` gives the
    /// expected sign of each pivot (1 or −1, in the matrix's own order;
    /// None: no regularisation); a pivot of the wrong sign or smaller than
    /// `epsilon` becomes ±`delta`.
    pub fn new(
        sym: &SymbolicLdlt,
        a: &Csc,
        signs: Option<&[i8]>,
        epsilon: f64,
        delta: f64,
    ) -> Result<Ldlt, FemError> {
        if !sym.fits(a) {
            return Err(FemError::Solver(
                "the matrix's sparsity pattern is not the one analysed".into(),
            ));
        }
        if signs.is_some_and(|s| s.len() != a.n) {
            return Err(FemError::Solver(
                "one expected sign per unknown is needed".into(),
            ));
        }
        let par = Par::rayon(0);
        let mut values = vec![0.0; sym.sym.len_val()];
        let mut mem = MemBuffer::new(
            sym.sym
                .factorize_numeric_ldlt_scratch::<f64>(par, Default::default()),
        );
        let reg = LdltRegularization {
            dynamic_regularization_signs: signs,
            dynamic_regularization_delta: delta,
            dynamic_regularization_epsilon: epsilon,
        };
        sym.sym
            .factorize_numeric_ldlt(
                &mut values,
                a.as_faer(),
                Side::Lower,
                reg,
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| FemError::Solver(format!("LDLᵀ: {e:?}")))?;
        Ok(Ldlt {
            sym: sym.clone(),
            values: Values::Double(values),
            packed: None,
            storage: STORAGE,
            n: a.n,
        })
    }

    /// The factorisation in single precision (regularised by magnitude:
    /// pivots within `epsilon` of zero become ±`delta`), for
    /// preconditioning a double-precision Krylov solve.
    pub fn new_single(
        sym: &SymbolicLdlt,
        a: &Csc,
        epsilon: f32,
        delta: f32,
    ) -> Result<Ldlt, FemError> {
        let mut values = vec![0.0f32; sym.sym.len_val()];
        factor_single_into(sym, a, &mut values, epsilon, delta)?;
        let mut f = Ldlt {
            sym: sym.clone(),
            values: Values::Single(values),
            packed: None,
            storage: STORAGE,
            n: a.n,
        };
        f.repack();
        Ok(f)
    }

    /// Whether a single-precision factor's solves read its values in
    /// bfloat16 (the default) or in single precision. How much bfloat16's
    /// rounding costs a preconditioner depends on the matrix: on the colon's
    /// tangent nothing (7.47 GMRES iterations a correction against 7.44),
    /// on the saddle matrix of the tests 17 against 6; a caller whose
    /// fresh factor preconditions poorly turns it off. Read in bfloat16,
    /// rows below [`DROP_BF16`] are left out as well; in single precision,
    /// none.
    pub fn set_bfloat16(&mut self, on: bool) {
        let storage = if on { Storage::Bf16 } else { Storage::F32 };
        if storage != self.storage {
            self.storage = storage;
            self.repack();
        }
    }

    /// True for a single-precision factorisation.
    pub fn is_single(&self) -> bool {
        matches!(self.values, Values::Single(_))
    }

    /// True when the solves read bfloat16 values.
    pub fn is_bfloat16(&self) -> bool {
        self.storage == Storage::Bf16 && self.packed.is_some()
    }

    /// Copy a single-precision supernodal factor into its solve's layout
    /// (into the memory of the last copy).
    fn repack(&mut self) {
        let drop = match self.storage {
            Storage::Bf16 => DROP_BF16,
            Storage::F32 => 0.0,
        };
        if let (Values::Single(v), SymbolicCholeskyRaw::Supernodal(sn)) =
            (&self.values, self.sym.sym.raw())
        {
            self.packed
                .get_or_insert_with(Packed::default)
                .pack::<true>(sn, self.sym.sym.perm(), v, drop, true, self.storage);
        }
    }

    /// Factor `a` (of the analysed pattern) again in single precision, into
    /// this factorisation's memory: a factor of the colon's tangent is
    /// 200 MB, and fresh memory is paid for page by page as it is first
    /// written. On an error the factorisation is not usable.
    pub fn refactor_single(&mut self, a: &Csc, epsilon: f32, delta: f32) -> Result<(), FemError> {
        let Ldlt { sym, values, .. } = self;
        match values {
            Values::Single(v) => {
                factor_single_into(sym, a, v, epsilon, delta)?;
                self.repack();
                Ok(())
            }
            Values::Double(_) => {
                *self = Ldlt::new_single(&self.sym, a, epsilon, delta)?;
                Ok(())
            }
        }
    }

    /// Solve A x = b in place (in the factorisation's precision).
    pub fn solve_in_place(&self, b: &mut [f64]) {
        // sequential: the solve is bound by reading the factor, and on two
        // cores the parallel one's synchronisation costs more than it gains
        // (measured on the colon's tangent, 4.9e7 nonzeros: 28 % slower)
        let par = Par::Seq;
        match &self.values {
            Values::Double(v) => {
                let mut mem = MemBuffer::new(self.sym.sym.solve_in_place_scratch::<f64>(1, par));
                let ldlt = LdltRef::<usize, f64>::new(&self.sym.sym, v);
                ldlt.solve_in_place_with_conj(
                    Conj::No,
                    MatMut::from_column_major_slice_mut(b, self.n, 1),
                    par,
                    MemStack::new(&mut mem),
                );
            }
            Values::Single(v) => match &self.packed {
                Some(p) => p.solve::<true>(b),
                None => self.solve_single_faer(v, b),
            },
        }
    }

    /// The single-precision solve by faer's own code (the reference of the
    /// one-column supernodal solve; used for simplicial factors).
    fn solve_single_faer(&self, v: &[f32], b: &mut [f64]) {
        let par = Par::Seq;
        in_single(b, |x| {
            let mut mem = MemBuffer::new(self.sym.sym.solve_in_place_scratch::<f32>(1, par));
            LdltRef::<usize, f32>::new(&self.sym.sym, v).solve_in_place_with_conj(
                Conj::No,
                MatMut::from_column_major_slice_mut(x, self.n, 1),
                par,
                MemStack::new(&mut mem),
            );
        })
    }

    /// Bytes of the factor's values.
    pub fn bytes(&self) -> usize {
        match &self.values {
            Values::Double(v) => 8 * v.len(),
            Values::Single(v) => 4 * v.len() + self.packed.as_ref().map_or(0, Packed::bytes),
        }
    }
}

/// The single-precision numeric LDLᵀ of `a` into `values` (the analysis'
/// length), pivots regularised by magnitude.
fn factor_single_into(
    sym: &SymbolicLdlt,
    a: &Csc,
    values: &mut [f32],
    epsilon: f32,
    delta: f32,
) -> Result<(), FemError> {
    if !sym.fits(a) {
        return Err(FemError::Solver(
            "the matrix's sparsity pattern is not the one analysed".into(),
        ));
    }
    let par = Par::rayon(0);
    let a32: Vec<f32> = a.values.iter().map(|&v| v as f32).collect();
    let pattern =
        faer::sparse::SymbolicSparseColMatRef::new_checked(a.n, a.n, &a.col_ptr, None, &a.row_idx);
    let a_ref = faer::sparse::SparseColMatRef::new(pattern, &a32);
    let mut mem = MemBuffer::new(
        sym.sym
            .factorize_numeric_ldlt_scratch::<f32>(par, Default::default()),
    );
    let reg = LdltRegularization {
        dynamic_regularization_signs: None,
        dynamic_regularization_delta: delta,
        dynamic_regularization_epsilon: epsilon,
    };
    sym.sym
        .factorize_numeric_ldlt(
            values,
            a_ref,
            Side::Lower,
            reg,
            par,
            MemStack::new(&mut mem),
            Default::default(),
        )
        .map_err(|e| FemError::Solver(format!("LDLᵀ (single precision): {e:?}")))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Factor, P1};
    use gut_mesh::samples::annulus_tets;

    /// [K Bᵀ; B −C]: K a P1 stiffness plus mass (SPD), B one constraint
    /// row per pair of nodes, C small: symmetric and indefinite.
    fn saddle(scale: f64) -> (Csc, usize, usize) {
        saddle_on(&annulus_tets(1.0, 2.0, 2.0, 2, 8, 2), scale)
    }

    fn saddle_on(m: &gut_mesh::msh::TetMesh, scale: f64) -> (Csc, usize, usize) {
        let p1 = P1::new(&m.vertices, &m.tets).unwrap();
        let k = p1.stiffness(None).add_scaled(1.0, &p1.mass());
        let nu = k.n;
        let np = nu / 4;
        let mut e = Vec::new();
        for j in 0..nu {
            for idx in k.col_ptr[j]..k.col_ptr[j + 1] {
                e.push((k.row_idx[idx], j, scale * k.values[idx]));
            }
        }
        for p in 0..np {
            let (a, b) = (4 * p, 4 * p + 1);
            for (u, w) in [(a, 1.0), (b, -0.5)] {
                e.push((nu + p, u, w));
                e.push((u, nu + p, w));
            }
            e.push((nu + p, nu + p, -1e-3));
        }
        (Csc::from_triplets(nu + np, &e), nu, np)
    }

    fn residual(a: &Csc, x: &[f64], b: &[f64]) -> f64 {
        let mut ax = vec![0.0; a.n];
        a.mul_vec(x, &mut ax);
        let r: f64 = ax
            .iter()
            .zip(b)
            .map(|(p, q)| (p - q).powi(2))
            .sum::<f64>()
            .sqrt();
        r / b.iter().map(|q| q * q).sum::<f64>().sqrt()
    }

    #[test]
    fn an_indefinite_saddle_point_is_solved_and_refactored_on_one_analysis() {
        let (a, nu, np) = saddle(1.0);
        // Cholesky refuses it: it is indefinite
        assert!(matches!(
            Factor::new(&a),
            Err(FemError::NotPositiveDefinite)
        ));
        let sym = SymbolicLdlt::new(&a).unwrap();
        assert!(sym.factor_nonzeros() >= a.nnz() / 2);
        let signs: Vec<i8> = (0..nu + np).map(|i| if i < nu { 1 } else { -1 }).collect();
        let b: Vec<f64> = (0..a.n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
        for scale in [1.0, 3.5] {
            let (a, _, _) = saddle(scale);
            let f = Ldlt::new(&sym, &a, Some(&signs), 1e-14, 1e-10).unwrap();
            let mut x = b.clone();
            f.solve_in_place(&mut x);
            let r = residual(&a, &x, &b);
            assert!(r < 1e-10, "scale {scale}: relative residual {r}");
        }
        // in single precision it solves to single precision, and as a
        // preconditioner of GMRES it gives double precision in few steps
        let f32f = Ldlt::new_single(&sym, &a, 1e-7, 1e-5).unwrap();
        let mut x = b.clone();
        f32f.solve_in_place(&mut x);
        let r = residual(&a, &x, &b);
        assert!(r < 1e-4 && r > 1e-12, "single: relative residual {r}");
        let mut x = vec![0.0; a.n];
        let pre = |r: &[f64], z: &mut [f64]| {
            z.copy_from_slice(r);
            f32f.solve_in_place(z);
        };
        let st = crate::gmres(&a, &b, &mut x, &pre, 1e-12, 30, 30).unwrap();
        assert!(st.iterations <= 6, "{st:?}");
        assert!(residual(&a, &x, &b) < 1e-11);
        // another pattern is refused, not solved wrongly
        let other = Csc::from_triplets(2, &[(0, 0, 1.0), (1, 1, -1.0)]);
        assert!(Ldlt::new(&sym, &other, None, 0.0, 0.0).is_err());
    }

    /// The one-column supernodal LDLᵀ solve (unit L, D on the diagonal)
    /// gives faer's single-precision solution to single-precision rounding,
    /// on an indefinite saddle matrix whose factor is supernodal, on two
    /// threads (the same bits every time) as on one; its packing leaves out
    /// only the upper halves of the diagonal blocks. Read in bfloat16 it
    /// still preconditions GMRES to 1e-12, in more iterations.
    #[test]
    fn the_single_column_ldlt_solve_matches_faers() {
        let (a, _, _) = saddle_on(&annulus_tets(1.0, 1.4, 12.0, 3, 24, 60), 1.0);
        let sym = SymbolicLdlt::new(&a).unwrap();
        let mut f = Ldlt::new_single(&sym, &a, 1e-6, 1e-3).unwrap();
        let SymbolicCholeskyRaw::Supernodal(sn) = sym.sym.raw() else {
            panic!("the test factor is not supernodal")
        };
        assert!(sn.n_supernodes() > 100);
        let b: Vec<f64> = (0..a.n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
        // as a preconditioner: bfloat16 values (the default), then single
        let its = |f: &Ldlt| {
            let mut x = vec![0.0; a.n];
            let pre = |r: &[f64], z: &mut [f64]| {
                z.copy_from_slice(r);
                f.solve_in_place(z);
            };
            let st = crate::gmres(&a, &b, &mut x, &pre, 1e-12, 60, 60).unwrap();
            assert!(residual(&a, &x, &b) < 1e-11);
            st.iterations
        };
        assert!(f.is_bfloat16());
        let half = its(&f);
        f.set_bfloat16(false);
        assert!(!f.is_bfloat16());
        let single = its(&f);
        assert!(
            single <= 8 && half > single,
            "{single} iterations, {half} in bfloat16"
        );
        let Values::Single(v) = &f.values else {
            panic!()
        };
        let upper: usize = (0..sn.n_supernodes())
            .map(|s| {
                let nc = sn.supernode_end()[s] - sn.supernode_begin()[s];
                nc * (nc - 1) / 2
            })
            .sum();
        assert_eq!(f.packed.as_ref().unwrap().left_out, upper);
        let (mut ours, mut faer, mut serial) = (b.clone(), b.clone(), b.clone());
        f.solve_in_place(&mut ours);
        f.solve_single_faer(v, &mut faer);
        // on two threads (the factor's plan), and on one
        assert!(f.packed.as_ref().unwrap().split.is_some());
        let mut one = Packed::default();
        one.pack::<true>(sn, sym.sym.perm(), v, 0.0, false, Storage::F32);
        one.solve::<true>(&mut serial);
        let mut again = b.clone();
        f.solve_in_place(&mut again);
        assert_eq!(again, ours);
        let scale = faer.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let diff = ours
            .iter()
            .zip(&faer)
            .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()))
            / scale;
        assert!(diff < 1e-4 && diff > 0.0, "{diff}");
        let split = ours
            .iter()
            .zip(&serial)
            .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()))
            / scale;
        assert!(split < 1e-4 && split > 0.0, "{split}");
        assert!(
            residual(&a, &ours, &b) < 1e-3,
            "{}",
            residual(&a, &ours, &b)
        );
    }
}
