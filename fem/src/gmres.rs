//! Restarted GMRES with right preconditioning, for the nonsymmetric or
//! indefinite systems of the mechanics, preconditioned by a factorisation
//! of an earlier matrix (a tangent from an earlier Newton step or time
//! step): A M⁻¹ y = b, x = M⁻¹ y.

use crate::solve::deterministic_dot;
use crate::sparse::Csc;
use crate::FemError;

/// What a GMRES solve did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GmresStats {
    pub iterations: usize,
    /// ‖b − A x‖ / ‖b‖ at the end.
    pub residual: f64,
}

/// Solve `a x = b` from the initial `x` to a relative residual `tol`,
/// restarting every `restart` iterations, at most `max_iterations` in all.
/// `precondition(r, z)` applies M⁻¹ (z = M⁻¹ r).
pub fn gmres(
    a: &Csc,
    b: &[f64],
    x: &mut [f64],
    precondition: &dyn Fn(&[f64], &mut [f64]),
    tol: f64,
    restart: usize,
    max_iterations: usize,
) -> Result<GmresStats, FemError> {
    let n = a.n;
    let m = restart.max(1);
    let norm = |v: &[f64]| deterministic_dot(v, v).sqrt();
    let bnorm = norm(b);
    if bnorm == 0.0 {
        x.iter_mut().for_each(|v| *v = 0.0);
        return Ok(GmresStats {
            iterations: 0,
            residual: 0.0,
        });
    }
    let residual = |x: &[f64], r: &mut Vec<f64>| {
        a.mul_vec(x, r);
        for (ri, bi) in r.iter_mut().zip(b) {
            *ri = bi - *ri;
        }
    };
    let mut r = vec![0.0; n];
    let mut iterations = 0;
    let mut z = vec![0.0; n];
    let mut w = vec![0.0; n];
    loop {
        residual(x, &mut r);
        let beta = norm(&r);
        if beta / bnorm <= tol {
            return Ok(GmresStats {
                iterations,
                residual: beta / bnorm,
            });
        }
        if iterations >= max_iterations {
            return Err(FemError::NoConvergence {
                method: "GMRES",
                iterations,
                residual: beta / bnorm,
            });
        }
        // Arnoldi on A M⁻¹ with Givens rotations
        let mut v: Vec<Vec<f64>> = vec![r.iter().map(|ri| ri / beta).collect()];
        let mut h = vec![vec![0.0; m]; m + 1];
        let (mut cs, mut sn) = (vec![0.0; m], vec![0.0; m]);
        let mut g = vec![0.0; m + 1];
        g[0] = beta;
        let mut k = 0;
        while k < m && iterations < max_iterations {
            precondition(&v[k], &mut z);
            a.mul_vec(&z, &mut w);
            for i in 0..=k {
                h[i][k] = deterministic_dot(&w, &v[i]);
                for (wj, vj) in w.iter_mut().zip(&v[i]) {
                    *wj -= h[i][k] * vj;
                }
            }
            h[k + 1][k] = norm(&w);
            for i in 0..k {
                let t = cs[i] * h[i][k] + sn[i] * h[i + 1][k];
                h[i + 1][k] = -sn[i] * h[i][k] + cs[i] * h[i + 1][k];
                h[i][k] = t;
            }
            let d = h[k][k].hypot(h[k + 1][k]);
            (cs[k], sn[k]) = if d > 0.0 {
                (h[k][k] / d, h[k + 1][k] / d)
            } else {
                (1.0, 0.0)
            };
            h[k][k] = d;
            h[k + 1][k] = 0.0;
            g[k + 1] = -sn[k] * g[k];
            g[k] *= cs[k];
            iterations += 1;
            let hk1 = norm(&w);
            let done = g[k + 1].abs() / bnorm <= tol || hk1 == 0.0;
            v.push(if hk1 > 0.0 {
                w.iter().map(|wj| wj / hk1).collect()
            } else {
                vec![0.0; n]
            });
            k += 1;
            if done {
                break;
            }
        }
        // y from the triangle, x += M⁻¹ V y
        let mut y = vec![0.0; k];
        for i in (0..k).rev() {
            let s: f64 = (i + 1..k).map(|j| h[i][j] * y[j]).sum();
            y[i] = if h[i][i] != 0.0 {
                (g[i] - s) / h[i][i]
            } else {
                0.0
            };
        }
        let mut u = vec![0.0; n];
        for (i, yi) in y.iter().enumerate() {
            for (uj, vj) in u.iter_mut().zip(&v[i]) {
                *uj += yi * vj;
            }
        }
        precondition(&u, &mut z);
        for (xi, zi) in x.iter_mut().zip(&z) {
            *xi += zi;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Ldlt, SymbolicLdlt, P1};
    use gut_mesh::samples::annulus_tets;

    fn laplace_plus_mass() -> Csc {
        let m = annulus_tets(1.0, 2.0, 2.0, 2, 8, 2);
        let p1 = P1::new(&m.vertices, &m.tets).unwrap();
        p1.stiffness(None).add_scaled(1.0, &p1.mass())
    }

    fn rel_residual(a: &Csc, x: &[f64], b: &[f64]) -> f64 {
        let mut ax = vec![0.0; a.n];
        a.mul_vec(x, &mut ax);
        let r: f64 = ax.iter().zip(b).map(|(p, q)| (p - q).powi(2)).sum();
        (r / b.iter().map(|q| q * q).sum::<f64>()).sqrt()
    }

    /// Unpreconditioned GMRES converges on an SPD system, restarts and all;
    /// preconditioned by the LDLᵀ of a nearby matrix (an earlier tangent)
    /// it needs a few iterations only.
    #[test]
    fn gmres_converges_and_an_earlier_factorisation_preconditions_it() {
        let a = laplace_plus_mass();
        let b: Vec<f64> = (0..a.n).map(|i| ((i * 31) % 7) as f64 - 3.0).collect();
        let mut x = vec![0.0; a.n];
        let plain = gmres(
            &a,
            &b,
            &mut x,
            &|r, z| z.copy_from_slice(r),
            1e-10,
            30,
            5000,
        )
        .unwrap();
        assert!(rel_residual(&a, &x, &b) < 1e-9, "{plain:?}");
        // precondition with the factor of 1.2 A
        let near = a.add_scaled(0.2, &a);
        let sym = SymbolicLdlt::new(&near).unwrap();
        let f = Ldlt::new(&sym, &near, None, 0.0, 0.0).unwrap();
        let mut y = vec![0.0; a.n];
        let pre = gmres(
            &a,
            &b,
            &mut y,
            &|r, z| {
                z.copy_from_slice(r);
                f.solve_in_place(z);
            },
            1e-10,
            30,
            100,
        )
        .unwrap();
        assert!(rel_residual(&a, &y, &b) < 1e-9, "{pre:?}");
        assert!(pre.iterations <= 15, "{pre:?}");
        assert!(
            pre.iterations * 4 < plain.iterations,
            "{pre:?} vs {plain:?}"
        );
        // too few iterations: an error that says how far it got
        let mut z = vec![0.0; a.n];
        match gmres(&a, &b, &mut z, &|r, z| z.copy_from_slice(r), 1e-12, 5, 5) {
            Err(e @ FemError::NoConvergence { iterations, .. }) => {
                assert_eq!(iterations, 5);
                // it names the method that stopped, not another
                assert!(e.to_string().starts_with("GMRES did not converge"), "{e}");
            }
            other => panic!("{other:?}"),
        }
    }
}
