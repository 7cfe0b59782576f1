//! Element residuals and tangents of the mixed u–p mechanics, in the full
//! layout of `gut_fem::Space` (per node the three displacement components,
//! then the nodal pressures):
//!
//! - a P1/P1 tetrahedron: ∫P:∇δu − ∫(J − 1)δp − ∫ζ∇p·∇δp (the pressure
//!   equation of eq. 3.26b with its sign changed, so that the tangent
//!   [K −Bᵀ; −B −C] is symmetric). The integrands are at most linear, so one
//!   quadrature point is exact;
//! - a follower pressure p₀ on a lumen triangle (its normal pointing out of
//!   the wall): the residual gains p₀/3 · a, a the current area vector, per
//!   node; its tangent is not symmetric;
//! - Robin springs η on a serosa triangle: ∫η u·δu, consistent mass.

use super::material::{families, stress, Family, Fibres, Material};
use nalgebra::{Matrix3, Point3, Vector3};

/// A tetrahedron's reference geometry.
#[derive(Debug, Clone, Copy)]
pub struct TetGeom {
    pub volume: f64,
    /// ∇N_a in the reference configuration.
    pub grad: [Vector3<f64>; 4],
}

impl TetGeom {
    /// None when the tetrahedron has no volume or is inverted.
    pub fn new(x: &[Point3<f64>; 4]) -> Option<TetGeom> {
        let m = Matrix3::from_columns(&[x[1] - x[0], x[2] - x[0], x[3] - x[0]]);
        let det = m.determinant();
        if !(det > 0.0) {
            return None;
        }
        let inv_t = m.try_inverse()?.transpose();
        let g1 = inv_t.column(0).into_owned();
        let g2 = inv_t.column(1).into_owned();
        let g3 = inv_t.column(2).into_owned();
        Some(TetGeom {
            volume: det / 6.0,
            grad: [-(g1 + g2 + g3), g1, g2, g3],
        })
    }

    /// The deformation gradient for nodal displacements `u` (12 values).
    pub fn deformation(&self, u: &[f64]) -> Matrix3<f64> {
        let mut f = Matrix3::identity();
        for a in 0..4 {
            let ua = Vector3::new(u[3 * a], u[3 * a + 1], u[3 * a + 2]);
            f += ua * self.grad[a].transpose();
        }
        f
    }

    /// The edge length of the regular tetrahedron of this volume.
    pub fn size(&self) -> f64 {
        (6.0 * std::f64::consts::SQRT_2 * self.volume).cbrt()
    }
}

/// What a tetrahedron needs besides its displacements and pressures.
#[derive(Debug, Clone, Copy)]
pub struct TetData<'a> {
    pub geom: &'a TetGeom,
    pub material: &'a Material,
    pub fibres: &'a Fibres,
    /// F_a⁻¹ at the cell's activation points (one, or the four of the
    /// degree-2 rule): the elastic stress and tangent are their mean.
    pub fa_inv: &'a [Matrix3<f64>],
    /// The pressure stabilisation ζ, cm²/kPa.
    pub zeta: f64,
    /// The cell's volumetric penalty κ, kPa: U(J) = κ/4 (J² − 1 − 2 ln J)
    /// added to Ψ (κ/2 (J − 1)² near J = 1; unbounded as J → 0).
    pub bulk: f64,
}

/// Residual (16) and, with `tangent`, the tangent (16 × 16, row-major) of a
/// P1/P1 tetrahedron at the full-layout values `x` (12 displacements, 4
/// pressures). None when the element is inverted or the stress overflows.
pub fn tet_p1p1(d: &TetData, x: &[f64], tangent: bool) -> Option<(Vec<f64>, Vec<f64>)> {
    let (mut r, mut k) = (Vec::new(), Vec::new());
    tet_p1p1_into(d, x, tangent, &mut r, &mut k)?;
    Some((r, k))
}

/// [`tet_p1p1`] into `r` and `k` (their memory reused: assembly calls it
/// for every cell several times a step); `k` is left empty without
/// `tangent`.
pub fn tet_p1p1_into(
    d: &TetData,
    x: &[f64],
    tangent: bool,
    r: &mut Vec<f64>,
    k: &mut Vec<f64>,
) -> Option<()> {
    let g = &d.geom.grad;
    let v = d.geom.volume;
    let f = d.geom.deformation(&x[..12]);
    let j = f.determinant();
    if !(j > 0.0) {
        return None;
    }
    let p = &x[12..16];
    // the penalty's stress U'(J) J F⁻ᵀ acts as a pressure −U'(J), with
    // U = κ/4 (J² − 1 − 2 ln J): U' = κ/2 (J − 1/J), U'' = κ/2 (1 + 1/J²).
    // κ/2 (J − 1)² has the same curvature at J = 1, but its pressure is at
    // most κ as J → 0: nothing stopped a cell from being crushed, and a
    // collapsed lumen's thinned cells inverted on a converging load path
    let pbar = p.iter().sum::<f64>() / 4.0 - 0.5 * d.bulk * (j - 1.0 / j);
    let nq = d.fa_inv.len().max(1) as f64;
    let mut pk = Matrix3::zeros();
    for fa in d.fa_inv {
        pk += stress(d.material, d.fibres, fa, &f, pbar, false)?.0;
    }
    let pk = pk / nq;
    r.clear();
    r.resize(16, 0.0);
    k.clear();
    for a in 0..4 {
        let pg = pk * g[a];
        for i in 0..3 {
            r[3 * a + i] = v * pg[i];
        }
        let mut lap = 0.0;
        for (b, pb) in p.iter().enumerate() {
            lap += g[a].dot(&g[b]) * pb;
        }
        r[12 + a] = -v / 4.0 * (j - 1.0) - v * d.zeta * lap;
    }
    if !tangent {
        return Some(());
    }
    // the tangent in closed form: with G = F_a⁻¹ (symmetric), h_a = F⁻ᵀ∇N_a
    // and s_a = G n · ∇N_a for each stretched family,
    // K_ab,ik = V [δ_ik (2μ G∇N_a · G∇N_b + Σ c s_a s_b)
    //              + Σ 2c' (F_e n)_i (F_e n)_k s_a s_b
    //              − pJ (h_a,i h_b,k − h_b,i h_a,k) + U''(J) J² h_a,i h_b,k]
    // (p including the penalty's −U'(J); U''(J) J² = κ/2 (J² + 1))
    // (the elastic part at each activation point, weighted equally)
    let f_inv_t = f.try_inverse()?.transpose();
    let h: [Vector3<f64>; 4] = std::array::from_fn(|a| f_inv_t * g[a]);
    let two_mu = 2.0 * d.material.mu / nq;
    let at_points: Vec<([Vector3<f64>; 4], Vec<Family>, Vec<[f64; 4]>)> = d
        .fa_inv
        .iter()
        .map(|fa| {
            let fe = f * fa;
            let (fams, nf) = families(d.material, d.fibres, fa, &fe);
            let fams: Vec<Family> = fams[..nf].iter().flatten().copied().collect();
            let gg: [Vector3<f64>; 4] = std::array::from_fn(|a| fa * g[a]);
            let sa: Vec<[f64; 4]> = fams
                .iter()
                .map(|fm| std::array::from_fn(|a| fm.g_n.dot(&g[a])))
                .collect();
            (gg, fams, sa)
        })
        .collect();
    let pj = pbar * j;
    k.resize(256, 0.0);
    for a in 0..4 {
        for b in 0..4 {
            let mut iso = 0.0;
            let mut aniso = Matrix3::zeros();
            for (gg, fams, sa) in &at_points {
                iso += two_mu * gg[a].dot(&gg[b]);
                for (fm, s) in fams.iter().zip(sa) {
                    let ss = s[a] * s[b] / nq;
                    iso += fm.c * ss;
                    aniso += (2.0 * fm.dc * ss) * fm.fe_n * fm.fe_n.transpose();
                }
            }
            let hab = h[a] * h[b].transpose();
            for i in 0..3 {
                for kk in 0..3 {
                    let mut val = aniso[(i, kk)] - pj * (hab[(i, kk)] - hab[(kk, i)])
                        + 0.5 * d.bulk * (j * j + 1.0) * hab[(i, kk)];
                    if i == kk {
                        val += iso;
                    }
                    k[(3 * a + i) * 16 + 3 * b + kk] = v * val;
                }
            }
        }
        let jfg = j * h[a];
        for q in 0..4 {
            for i in 0..3 {
                let c = -v / 4.0 * jfg[i];
                k[(3 * a + i) * 16 + 12 + q] = c;
                k[(12 + q) * 16 + 3 * a + i] = c;
            }
            k[(12 + a) * 16 + 12 + q] = -v * d.zeta * g[a].dot(&g[q]);
        }
    }
    Some(())
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Follower pressure `p0` on a triangle with reference corners `x0` and
/// displacements `u` (9 values), oriented with its normal out of the
/// wall: residual (9) and tangent (9 × 9, row-major).
pub fn follower_pressure(x0: &[Point3<f64>; 3], u: &[f64], p0: f64) -> (Vec<f64>, Vec<f64>) {
    let (mut r, mut k) = (Vec::new(), Vec::new());
    follower_pressure_into(x0, u, p0, true, &mut r, &mut k);
    (r, k)
}

/// [`follower_pressure`] into `r` and `k` (`k` left empty without
/// `tangent`).
pub fn follower_pressure_into(
    x0: &[Point3<f64>; 3],
    u: &[f64],
    p0: f64,
    tangent: bool,
    r: &mut Vec<f64>,
    k: &mut Vec<f64>,
) {
    let x: [Vector3<f64>; 3] =
        std::array::from_fn(|a| x0[a].coords + Vector3::new(u[3 * a], u[3 * a + 1], u[3 * a + 2]));
    let (e1, e2) = (x[1] - x[0], x[2] - x[0]);
    let area = 0.5 * e1.cross(&e2);
    r.clear();
    r.resize(9, 0.0);
    k.clear();
    for a in 0..3 {
        for i in 0..3 {
            r[3 * a + i] = p0 / 3.0 * area[i];
        }
    }
    if !tangent {
        return;
    }
    // ∂area/∂x_b
    let d = [
        0.5 * (skew(&e2) - skew(&e1)),
        -0.5 * skew(&e2),
        0.5 * skew(&e1),
    ];
    k.resize(81, 0.0);
    for a in 0..3 {
        for (b, db) in d.iter().enumerate() {
            for i in 0..3 {
                for kk in 0..3 {
                    k[(3 * a + i) * 9 + 3 * b + kk] = p0 / 3.0 * db[(i, kk)];
                }
            }
        }
    }
}

/// Springs of stiffness `eta` (kPa/cm) towards the reference position on a
/// triangle with reference corners `x0`: residual and tangent for `u`.
pub fn springs(x0: &[Point3<f64>; 3], u: &[f64], eta: f64) -> (Vec<f64>, Vec<f64>) {
    let (mut r, mut k) = (Vec::new(), Vec::new());
    springs_into(x0, u, eta, true, &mut r, &mut k);
    (r, k)
}

/// [`springs`] into `r` and `k` (`k` left empty without `tangent`).
pub fn springs_into(
    x0: &[Point3<f64>; 3],
    u: &[f64],
    eta: f64,
    tangent: bool,
    r: &mut Vec<f64>,
    k: &mut Vec<f64>,
) {
    let area = 0.5 * (x0[1] - x0[0]).cross(&(x0[2] - x0[0])).norm();
    // the consistent mass matrix's weights, times η
    let m = |a: usize, b: usize| eta * area / 12.0 * if a == b { 2.0 } else { 1.0 };
    r.clear();
    r.extend((0..9).map(|row| {
        (0..3)
            .map(|b| m(row / 3, b) * u[3 * b + row % 3])
            .sum::<f64>()
    }));
    k.clear();
    if tangent {
        k.resize(81, 0.0);
        for a in 0..3 {
            for b in 0..3 {
                for i in 0..3 {
                    k[(3 * a + i) * 9 + 3 * b + i] = m(a, b);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::material::{active_inverse, Activation};
    use super::*;

    /// Central differences of the residual against the tangent, relative to
    /// the tangent's largest entry.
    fn fd_error(n: usize, x: &[f64], f: &dyn Fn(&[f64], bool) -> (Vec<f64>, Vec<f64>)) -> f64 {
        let (_, k) = f(x, true);
        let scale = k.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        let mut worst: f64 = 0.0;
        for b in 0..n {
            let h = 1e-6;
            let mut xp = x.to_vec();
            xp[b] += h;
            let mut xm = x.to_vec();
            xm[b] -= h;
            let (rp, _) = f(&xp, false);
            let (rm, _) = f(&xm, false);
            for a in 0..n {
                let d = (rp[a] - rm[a]) / (2.0 * h);
                worst = worst.max((d - k[a * n + b]).abs() / scale);
            }
        }
        worst
    }

    #[test]
    fn the_tetrahedron_tangent_matches_finite_differences_on_a_distorted_element() {
        let x0 = [
            Point3::new(0.1, -0.05, 0.0),
            Point3::new(1.2, 0.1, 0.15),
            Point3::new(0.3, 0.9, -0.1),
            Point3::new(0.2, 0.35, 1.4),
        ];
        let geom = TetGeom::new(&x0).unwrap();
        let l = Vector3::new(0.9, 0.3, 0.1).normalize();
        let c0 = Vector3::new(-0.2, 1.0, 0.4);
        let c = (c0 - l * l.dot(&c0)).normalize();
        let fibres = Fibres::from_frame(l, c, 39.5f64.to_radians());
        let act = Activation::TABLE_2;
        let fa_inv = active_inverse(act.gamma(0.85), &act, 1.0, &fibres);
        let material = Material::HEALTHY;
        let d = TetData {
            geom: &geom,
            material: &material,
            fibres: &fibres,
            fa_inv: std::slice::from_ref(&fa_inv),
            zeta: 0.02,
            bulk: 7.5,
        };
        // displacements that stretch every family, and unequal pressures
        let mut x = vec![
            0.0, 0.0, 0.0, 0.35, 0.05, -0.02, -0.03, 0.3, 0.04, 0.02, -0.05, 0.25,
        ];
        x.extend_from_slice(&[4.0, 5.5, 4.8, 6.1]);
        let f = geom.deformation(&x[..12]);
        for n in [fibres.l, fibres.c, fibres.d1, fibres.d2] {
            assert!((f * fa_inv * n).norm() > 1.0 + 1e-3, "family {n} slack");
        }
        let err = fd_error(16, &x, &|x, t| {
            let (r, k) = tet_p1p1(&d, x, t).unwrap();
            (r, k)
        });
        assert!(err <= 1e-6, "relative error {err:e}");
        // the tangent is symmetric (a hyperelastic energy with a multiplier)
        let (_, k) = tet_p1p1(&d, &x, true).unwrap();
        for a in 0..16 {
            for b in 0..16 {
                assert!(
                    (k[a * 16 + b] - k[b * 16 + a]).abs() < 1e-10 * (1.0 + k[a * 16 + b].abs())
                );
            }
        }
    }

    #[test]
    fn the_follower_pressure_and_spring_tangents_match_finite_differences() {
        let x0 = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.2, 0.1),
            Point3::new(0.1, 0.8, 0.3),
        ];
        let u = [0.1, -0.05, 0.02, 0.0, 0.1, -0.1, 0.05, 0.02, 0.2];
        let err = fd_error(9, &u, &|u, _| follower_pressure(&x0, u, 1.7));
        assert!(err <= 1e-6, "pressure: {err:e}");
        let err = fd_error(9, &u, &|u, _| springs(&x0, u, 0.3));
        assert!(err <= 1e-6, "springs: {err:e}");
        // a uniform pressure on a closed surface (a tetrahedron's faces,
        // outward) gives no net force
        let t = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(0.0, 0.0, 1.0),
        ];
        let mut net = Vector3::zeros();
        for f in [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]] {
            let (r, _) = follower_pressure(&[t[f[0]], t[f[1]], t[f[2]]], &[0.0; 9], 2.0);
            for a in 0..3 {
                net += Vector3::new(r[3 * a], r[3 * a + 1], r[3 * a + 2]);
            }
        }
        assert!(net.norm() < 1e-14, "{net}");
    }
}
