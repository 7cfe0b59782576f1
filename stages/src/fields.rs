//! fields: model fields on the mesh from the centreline coordinates
//! (SPEC §4.1, §4.3).
//!
//! - ICC excitability ε_i(z) = base + amplitude · exp(−z/length), z the
//!   arc length from the proximal end (s).
//! - Mesentery springs on the serosa (eqs. 6.2–6.3):
//!   η = η_min + (η_max − η_min)(1 + β|s − s_min|/|s_max − s_min|)
//!   · exp(−γ(r − R)/R) · G(θ), G = exp(−(θ − θ₀)²/(2σ²)) for
//!   |θ − θ₀| ≤ π/2 and 0 beyond (θ − θ₀ wrapped to (−π, π]), R the mean
//!   serosa radius; 0 off the serosa.

use serde::Serialize;
use std::f64::consts::PI;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Excitability {
    pub base: f64,
    pub amplitude: f64,
    pub length: f64,
}

impl Excitability {
    pub fn at(&self, z: f64) -> f64 {
        self.base + self.amplitude * (-z / self.length).exp()
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mesentery {
    pub eta_max: f64,
    pub eta_min: f64,
    pub sigma: f64,
    pub beta: f64,
    pub gamma: f64,
    pub theta0: f64,
}

/// θ − θ₀ wrapped to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let mut x = a % (2.0 * PI);
    if x > PI {
        x -= 2.0 * PI;
    }
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

impl Mesentery {
    pub fn g(&self, theta: f64) -> f64 {
        let d = wrap(theta - self.theta0);
        if d.abs() <= 0.5 * PI {
            (-(d * d) / (2.0 * self.sigma * self.sigma)).exp()
        } else {
            0.0
        }
    }

    /// η at (s, r, θ) for serosa radius R and the serosa's s range.
    pub fn eta(&self, s: f64, r: f64, theta: f64, big_r: f64, s_min: f64, s_max: f64) -> f64 {
        let span = (s_max - s_min).abs();
        let along = if span > 0.0 {
            (s - s_min).abs() / span
        } else {
            0.0
        };
        self.eta_min
            + (self.eta_max - self.eta_min)
                * (1.0 + self.beta * along)
                * (-self.gamma * (r - big_r) / big_r).exp()
                * self.g(theta)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FieldsReport {
    pub epsilon_i_range: (f64, f64),
    pub serosa_nodes: usize,
    pub mean_serosa_radius_cm: f64,
    pub eta_range: (f64, f64),
}

/// ε_i at every node, and η at the `serosa` nodes (0 elsewhere).
pub fn fields(
    s: &[f64],
    r: &[f64],
    theta: &[f64],
    serosa: &[u32],
    ex: &Excitability,
    me: &Mesentery,
) -> (Vec<f64>, Vec<f64>, FieldsReport) {
    let eps: Vec<f64> = s.iter().map(|&z| ex.at(z)).collect();
    let mut eta = vec![0.0; s.len()];
    let big_r = serosa.iter().map(|&v| r[v as usize]).sum::<f64>() / serosa.len().max(1) as f64;
    let s_min = serosa
        .iter()
        .map(|&v| s[v as usize])
        .fold(f64::INFINITY, f64::min);
    let s_max = serosa
        .iter()
        .map(|&v| s[v as usize])
        .fold(f64::NEG_INFINITY, f64::max);
    for &v in serosa {
        let v = v as usize;
        eta[v] = me.eta(s[v], r[v], theta[v], big_r, s_min, s_max);
    }
    let range = |x: &mut dyn Iterator<Item = f64>| {
        x.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        })
    };
    let report = FieldsReport {
        epsilon_i_range: range(&mut eps.iter().copied()),
        serosa_nodes: serosa.len(),
        mean_serosa_radius_cm: big_r,
        eta_range: range(&mut serosa.iter().map(|&v| eta[v as usize])),
    };
    (eps, eta, report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table4() -> Mesentery {
        Mesentery {
            eta_max: 0.3,
            eta_min: 0.1,
            sigma: PI / 3.0,
            beta: 0.5,
            gamma: 0.2,
            theta0: 0.0,
        }
    }

    #[test]
    fn excitability_follows_the_proximal_gradient() {
        let ex = Excitability {
            base: 0.032,
            amplitude: 0.05,
            length: 68.0,
        };
        assert!((ex.at(0.0) - 0.082).abs() < 1e-15);
        assert!((ex.at(68.0) - (0.032 + 0.05 / std::f64::consts::E)).abs() < 1e-15);
    }

    #[test]
    fn mesentery_springs_by_hand_and_the_cut_off() {
        let m = table4();
        // on the mesentery side, at the serosa radius, at s_min: η_max
        assert!((m.eta(0.0, 3.0, 0.0, 3.0, 0.0, 50.0) - 0.3).abs() < 1e-15);
        // at s_max the longitudinal factor is 1 + β
        assert!((m.eta(50.0, 3.0, 0.0, 3.0, 0.0, 50.0) - (0.1 + 0.2 * 1.5)).abs() < 1e-15);
        // a point by hand: s = 20, r = 3.3, θ = 0.6
        let g = (-(0.36) / (2.0 * (PI / 3.0).powi(2))).exp();
        let want = 0.1 + 0.2 * (1.0 + 0.5 * 0.4) * (-0.2 * 0.1f64).exp() * g;
        assert!((m.eta(20.0, 3.3, 0.6, 3.0, 0.0, 50.0) - want).abs() < 1e-15);
        // beyond π/2 from θ₀: η_min exactly, on either side and across ±π
        for th in [PI / 2.0 + 1e-9, -PI / 2.0 - 1e-9, PI, -3.0] {
            assert_eq!(m.eta(10.0, 3.0, th, 3.0, 0.0, 50.0), 0.1, "θ = {th}");
        }
        // θ₀ near the wrap: θ = −3.0 is 0.28 rad from θ₀ = 3.0 the short way
        let m2 = Mesentery { theta0: 3.0, ..m };
        assert!(m2.g(-3.0) > 0.9);
    }
}
