//! The wall's constitutive law (SPEC §4.2): active strain F = F_e F_a, a
//! Holzapfel-type passive energy on C_e = F_eᵀF_e with four fibre families,
//! fully incompressible with the pressure p as a Lagrange multiplier:
//!
//! ```text
//! Ψ = μ(I₁ᵉ − 3) + Σ_j k₁ʲ/(4k₂ʲ) [exp(k₂ʲ (I₄ʲ − 1)₊²) − 1] − p (J − 1),
//! I₄ʲ = |F_e n_j|², j ∈ {l, c, d1, d2}
//! ```
//!
//! The first Piola–Kirchhoff stress is P = P_e F_a⁻ᵀ − p J F⁻ᵀ with
//! P_e = 2μ F_e + Σ_j c_j F_e n_j⊗n_j, c_j = k₁ E e^{k₂E²}, E = (I₄ − 1)₊.
//! Its derivative ∂P/∂F, derived by hand, is applied to the nine unit
//! directions of dF; tests check it against finite differences.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// One cell's material: the record of every crate (`gut_mesh::material`),
/// of which the law reads μ and the fibre families' k₁, k₂ (Table 3:
/// [`Material::HEALTHY`]).
pub use gut_mesh::material::Material;

/// The (k₁, k₂) of the four families l, c, d1, d2 (the two diagonal ones
/// share theirs).
fn constants(m: &Material) -> [(f64, f64); 4] {
    [
        (m.k1_l, m.k2_l),
        (m.k1_c, m.k2_c),
        (m.k1_d, m.k2_d),
        (m.k1_d, m.k2_d),
    ]
}

/// The activation γ(u_s) and its amplitudes (Table 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Activation {
    pub alpha_c: f64,
    pub alpha_l: f64,
    pub beta_1: f64,
    pub beta_2: f64,
    pub v_th: f64,
    /// The thesis' printed form, γ = (1 − β₁(u − V_th))… with its jump at
    /// the threshold, instead of the smooth exponential one.
    #[serde(default)]
    pub literal: bool,
}

impl Activation {
    pub const TABLE_2: Activation = Activation {
        alpha_c: 0.2,
        alpha_l: 0.2,
        beta_1: 10.0,
        beta_2: 10.0,
        v_th: 0.5,
        literal: false,
    };

    /// γ(u) = (1 − e^{−β₁(u−V_th)})(1 − e^{−β₂(u−V_th)}) H(u − V_th) (smooth);
    /// the literal form reads the exponents as e^{1−β(u−V_th)}.
    pub fn gamma(&self, u: f64) -> f64 {
        let d = u - self.v_th;
        if !(d > 0.0) {
            return 0.0;
        }
        let e = |b: f64| {
            if self.literal {
                1.0 - (1.0 - b * d).exp()
            } else {
                1.0 - (-b * d).exp()
            }
        };
        e(self.beta_1) * e(self.beta_2)
    }
}

/// A cell's fibre directions in the reference configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fibres {
    /// Longitudinal and circumferential (unit, orthogonal).
    pub l: Vector3<f64>,
    pub c: Vector3<f64>,
    /// The two diagonal (collagen) families.
    pub d1: Vector3<f64>,
    pub d2: Vector3<f64>,
}

impl Fibres {
    /// The frame (l, c) with the diagonal families at ±`angle` (rad) from c
    /// in the l–c plane (SPEC §4.4).
    pub fn from_frame(l: Vector3<f64>, c: Vector3<f64>, angle: f64) -> Fibres {
        let (s, co) = angle.sin_cos();
        Fibres {
            l,
            c,
            d1: co * c + s * l,
            d2: co * c - s * l,
        }
    }

    fn all(&self) -> [Vector3<f64>; 4] {
        [self.l, self.c, self.d1, self.d2]
    }
}

/// F_a⁻¹ for activation γ with amplitudes α_c, α_l scaled by
/// `contractility`: F_a = (1 − γα_l) l⊗l + (1 − γα_c) c⊗c + n⊗n / ((1 − γα_c)(1 − γα_l)),
/// n = c × l, so det F_a = 1.
pub fn active_inverse(gamma: f64, a: &Activation, contractility: f64, f: &Fibres) -> Matrix3<f64> {
    let sl = 1.0 - gamma * a.alpha_l * contractility;
    let sc = 1.0 - gamma * a.alpha_c * contractility;
    let n = f.c.cross(&f.l);
    f.l * f.l.transpose() / sl + f.c * f.c.transpose() / sc + n * n.transpose() * (sc * sl)
}

/// A stretched fibre family at F_e: G n (G = F_a⁻¹), F_e n, the stress
/// coefficient c = k₁ E e^{k₂E²} and its derivative in I₄,
/// c' = k₁ e^{k₂E²}(1 + 2k₂E²); families at rest or in compression carry
/// nothing and are left out.
#[derive(Debug, Clone, Copy)]
pub struct Family {
    pub g_n: Vector3<f64>,
    pub fe_n: Vector3<f64>,
    pub c: f64,
    pub dc: f64,
}

/// The stretched families of `fib` at F_e = F G.
pub fn families(
    m: &Material,
    fib: &Fibres,
    fa_inv: &Matrix3<f64>,
    fe: &Matrix3<f64>,
) -> ([Option<Family>; 4], usize) {
    let mut out = [None; 4];
    let mut k = 0;
    for (n, (k1, k2)) in fib.all().iter().zip(constants(m)) {
        if k1 == 0.0 {
            continue;
        }
        let fe_n = fe * n;
        let e = fe_n.norm_squared() - 1.0;
        if e <= 0.0 {
            continue;
        }
        let x = (k2 * e * e).exp();
        out[k] = Some(Family {
            g_n: fa_inv * n,
            fe_n,
            c: k1 * e * x,
            dc: k1 * x * (1.0 + 2.0 * k2 * e * e),
        });
        k += 1;
    }
    (out, k)
}

/// P(F, p) and, with `tangent`, ∂P_iJ/∂F_kL at `[3i+J][3k+L]`.
pub fn stress(
    m: &Material,
    fib: &Fibres,
    fa_inv: &Matrix3<f64>,
    f: &Matrix3<f64>,
    p: f64,
    tangent: bool,
) -> Option<(Matrix3<f64>, Option<[[f64; 9]; 9]>)> {
    let fe = f * fa_inv;
    let j = f.determinant();
    let f_inv_t = f.try_inverse()?.transpose();
    let g_t = fa_inv.transpose();
    // P_e and the fibre coefficients
    let mut pe = 2.0 * m.mu * fe;
    let mut fam: Vec<(Vector3<f64>, Vector3<f64>, f64, f64)> = Vec::with_capacity(4);
    for (n, (k1, k2)) in fib.all().iter().zip(constants(m)) {
        if k1 == 0.0 {
            continue;
        }
        let fn_ = fe * n;
        let e = fn_.norm_squared() - 1.0;
        if e <= 0.0 {
            continue;
        }
        let x = (k2 * e * e).exp();
        let c = k1 * e * x;
        let dc = k1 * x * (1.0 + 2.0 * k2 * e * e);
        pe += c * fn_ * n.transpose();
        fam.push((*n, fn_, c, dc));
    }
    let pk = pe * g_t - p * j * f_inv_t;
    if !pk.iter().all(|v| v.is_finite()) {
        return None;
    }
    if !tangent {
        return Some((pk, None));
    }
    let mut a = [[0.0; 9]; 9];
    for k in 0..3 {
        for l in 0..3 {
            let mut df = Matrix3::zeros();
            df[(k, l)] = 1.0;
            let dfe = df * fa_inv;
            let mut dpe = 2.0 * m.mu * dfe;
            for (n, fn_, c, dc) in &fam {
                let dfn = dfe * n;
                dpe += *c * dfn * n.transpose() + 2.0 * dc * fn_.dot(&dfn) * fn_ * n.transpose();
            }
            // d(J F⁻ᵀ) = J (F⁻ᵀ:dF) F⁻ᵀ − J F⁻ᵀ dFᵀ F⁻ᵀ
            let tr = f_inv_t.component_mul(&df).sum();
            let djf = j * (tr * f_inv_t - f_inv_t * df.transpose() * f_inv_t);
            let dp = dpe * g_t - p * djf;
            for i in 0..3 {
                for jj in 0..3 {
                    a[3 * i + jj][3 * k + l] = dp[(i, jj)];
                }
            }
        }
    }
    Some((pk, Some(a)))
}

/// The Cauchy stress σ = P Fᵀ / J.
pub fn cauchy(pk: &Matrix3<f64>, f: &Matrix3<f64>) -> Matrix3<f64> {
    pk * f.transpose() / f.determinant()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fibres() -> Fibres {
        let l = Vector3::new(1.0, 0.2, -0.1).normalize();
        let c0 = Vector3::new(0.0, 1.0, 0.3);
        let c = (c0 - l * l.dot(&c0)).normalize();
        Fibres::from_frame(l, c, 39.5f64.to_radians())
    }

    #[test]
    fn the_active_deformation_keeps_volume_and_shortens_along_both_fibres() {
        let f = fibres();
        let a = Activation::TABLE_2;
        let g = active_inverse(a.gamma(0.9), &a, 1.0, &f);
        let fa = g.try_inverse().unwrap();
        assert!((fa.determinant() - 1.0).abs() < 1e-14);
        let gamma = a.gamma(0.9);
        assert!(gamma > 0.9 && gamma < 1.0, "{gamma}");
        assert!(((fa * f.c).norm() - (1.0 - 0.2 * gamma)).abs() < 1e-14);
        assert!(((fa * f.l).norm() - (1.0 - 0.2 * gamma)).abs() < 1e-14);
        // the smooth γ starts at 0 at the threshold; the literal one jumps
        assert_eq!(a.gamma(0.5), 0.0);
        assert!(a.gamma(0.5001) < 1e-5);
        let lit = Activation { literal: true, ..a };
        assert!((lit.gamma(0.5 + 1e-12) - (1.0 - 1f64.exp()).powi(2)).abs() < 1e-9);
    }

    #[test]
    fn the_tangent_is_the_derivative_of_the_stress_with_every_family_stretched() {
        let m = Material::HEALTHY;
        let fib = fibres();
        let a = Activation::TABLE_2;
        let g = active_inverse(a.gamma(0.8), &a, 1.3, &fib);
        // a stretch that puts every family in tension, plus shear
        let f = Matrix3::new(1.25, 0.08, -0.05, 0.03, 1.3, 0.1, -0.02, 0.06, 0.7);
        let fe = f * g;
        for n in fib.all() {
            assert!((fe * n).norm() > 1.0, "{n}");
        }
        let p = 3.1;
        let (_, a4) = stress(&m, &fib, &g, &f, p, true).unwrap();
        let a4 = a4.unwrap();
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        let scale = a4.iter().flatten().fold(0.0f64, |s, v| s.max(v.abs()));
        for k in 0..3 {
            for l in 0..3 {
                let mut fp = f;
                fp[(k, l)] += h;
                let mut fm = f;
                fm[(k, l)] -= h;
                let (pp, _) = stress(&m, &fib, &g, &fp, p, false).unwrap();
                let (pm, _) = stress(&m, &fib, &g, &fm, p, false).unwrap();
                let d = (pp - pm) / (2.0 * h);
                for i in 0..3 {
                    for j in 0..3 {
                        worst = worst.max((d[(i, j)] - a4[3 * i + j][3 * k + l]).abs() / scale);
                    }
                }
            }
        }
        assert!(worst < 1e-8, "relative error {worst:e}");
    }

    #[test]
    fn at_the_active_deformation_the_stress_vanishes_for_p_equal_2mu() {
        let m = Material::HEALTHY;
        let fib = fibres();
        let a = Activation::TABLE_2;
        let g = active_inverse(a.gamma(1.0), &a, 1.0, &fib);
        let fa = g.try_inverse().unwrap();
        let (pk, _) = stress(&m, &fib, &g, &fa, 2.0 * m.mu, false).unwrap();
        assert!(pk.norm() < 1e-13, "{pk}");
    }
}
