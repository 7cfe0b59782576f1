//! Polylines in space: arc length, resampling, derivatives by local
//! polynomial fits, and rotation-minimising frames; the sampled centreline
//! ([`Curve`]) the stages exchange.

use nalgebra::{Matrix4, Point3, Vector3, Vector4};
use serde::Serialize;

/// Cumulative arc length at each vertex (0 at the first).
pub fn arc_lengths(points: &[Point3<f64>]) -> Vec<f64> {
    let mut s = Vec::with_capacity(points.len());
    let mut acc = 0.0;
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            acc += (p - points[i - 1]).norm();
        }
        s.push(acc);
    }
    s
}

/// Linear interpolation of `values` (given at increasing `at`) at `x`,
/// clamped to the ends.
pub fn interp(at: &[f64], values: &[f64], x: f64) -> f64 {
    let n = at.len();
    if n == 0 {
        return 0.0;
    }
    if x <= at[0] {
        return values[0];
    }
    if x >= at[n - 1] {
        return values[n - 1];
    }
    let i = at.partition_point(|&a| a <= x).clamp(1, n - 1);
    let (a, b) = (at[i - 1], at[i]);
    let w = if b > a { (x - a) / (b - a) } else { 0.0 };
    values[i - 1] * (1.0 - w) + values[i] * w
}

/// Points at `n` ≥ 2 uniformly spaced arc lengths along the polyline.
pub fn resample(points: &[Point3<f64>], n: usize) -> Vec<Point3<f64>> {
    let s = arc_lengths(points);
    let total = s.last().copied().unwrap_or(0.0);
    let xs: Vec<f64> = points.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = points.iter().map(|p| p.y).collect();
    let zs: Vec<f64> = points.iter().map(|p| p.z).collect();
    (0..n)
        .map(|k| {
            let t = total * k as f64 / (n - 1).max(1) as f64;
            Point3::new(interp(&s, &xs, t), interp(&s, &ys, t), interp(&s, &zs, t))
        })
        .collect()
}

/// Taubin (λ|μ) smoothing of a polyline with its two ends fixed: removes
/// noise without the shrinking plain averaging causes on bends.
pub fn smooth(points: &mut [Point3<f64>], passes: usize) {
    let n = points.len();
    if n < 3 {
        return;
    }
    for _ in 0..passes {
        for f in [0.5, -0.53] {
            let prev = points.to_vec();
            for i in 1..n - 1 {
                let mid = nalgebra::center(&prev[i - 1], &prev[i + 1]);
                points[i] = prev[i] + (mid - prev[i]) * f;
            }
        }
    }
}

/// First three derivatives with respect to arc length at each sample of
/// a curve sampled at uniform spacing `h`, from least-squares cubic fits
/// over ±`half` samples (the window shrinks, and shifts inside, at the ends).
pub fn derivatives(points: &[Point3<f64>], h: f64, half: usize) -> Vec<[Vector3<f64>; 3]> {
    let n = points.len();
    let half = half.max(2);
    (0..n)
        .map(|i| {
            let w = (2 * half + 1).min(n);
            let lo = i.saturating_sub(half).min(n - w);
            let mut ata = Matrix4::zeros();
            let mut atb = [Vector4::zeros(); 3];
            for j in lo..lo + w {
                let t = (j as f64 - i as f64) * h;
                let row = Vector4::new(1.0, t, t * t, t * t * t);
                ata += row * row.transpose();
                for (k, b) in atb.iter_mut().enumerate() {
                    *b += row * points[j][k];
                }
            }
            let inv = ata.try_inverse().unwrap_or_else(Matrix4::zeros);
            let c: Vec<Vector4<f64>> = atb.iter().map(|b| inv * b).collect();
            let d =
                |order: usize, fac: f64| Vector3::new(c[0][order], c[1][order], c[2][order]) * fac;
            [d(1, 1.0), d(2, 2.0), d(3, 6.0)]
        })
        .collect()
}

/// Curvature |r′×r″|/|r′|³ and torsion (r′×r″)·r‴/|r′×r″|².
pub fn curvature_torsion(d: &[Vector3<f64>; 3]) -> (f64, f64) {
    let c = d[0].cross(&d[1]);
    let sp = d[0].norm();
    let kappa = if sp > 0.0 { c.norm() / sp.powi(3) } else { 0.0 };
    let tau = if c.norm_squared() > 1e-18 {
        c.dot(&d[2]) / c.norm_squared()
    } else {
        0.0
    };
    (kappa, tau)
}

/// Rotation-minimising frame vectors along a polyline with unit tangents,
/// by double reflection (Wang, Jüttler, Zheng & Liu 2008), starting from
/// `r0` (made normal to the first tangent).
pub fn rotation_minimising_frames(
    points: &[Point3<f64>],
    tangents: &[Vector3<f64>],
    r0: Vector3<f64>,
) -> Vec<Vector3<f64>> {
    let n = points.len();
    let mut out = Vec::with_capacity(n);
    if n == 0 {
        return out;
    }
    let t0 = tangents[0];
    let mut r = r0 - t0 * t0.dot(&r0);
    if r.norm() < 1e-9 {
        r = any_normal(&t0);
    }
    r = r.normalize();
    out.push(r);
    for i in 0..n - 1 {
        let v1 = points[i + 1] - points[i];
        let c1 = v1.dot(&v1);
        let (rl, tl) = if c1 > 1e-300 {
            (
                r - v1 * (2.0 / c1) * v1.dot(&r),
                tangents[i] - v1 * (2.0 / c1) * v1.dot(&tangents[i]),
            )
        } else {
            (r, tangents[i])
        };
        let v2 = tangents[i + 1] - tl;
        let c2 = v2.dot(&v2);
        r = if c2 > 1e-300 {
            rl - v2 * (2.0 / c2) * v2.dot(&rl)
        } else {
            rl
        };
        let t = tangents[i + 1];
        r = r - t * t.dot(&r);
        r = if r.norm() > 1e-12 {
            r.normalize()
        } else {
            any_normal(&t)
        };
        out.push(r);
    }
    out
}

/// Some unit vector normal to `t`.
pub fn any_normal(t: &Vector3<f64>) -> Vector3<f64> {
    let seed = if t.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    (seed - t * t.dot(&seed)).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn helix(n: usize, a: f64, c: f64, turns: f64) -> Vec<Point3<f64>> {
        (0..n)
            .map(|i| {
                let t = 2.0 * PI * turns * i as f64 / (n - 1) as f64;
                Point3::new(a * t.cos(), a * t.sin(), c * t)
            })
            .collect()
    }

    #[test]
    fn helix_arc_length_curvature_and_torsion() {
        let (a, c, turns) = (3.0, 1.0, 2.0);
        let pts = resample(&helix(20001, a, c, turns), 2001);
        let len = arc_lengths(&pts).last().copied().unwrap();
        let exact = 2.0 * PI * turns * (a * a + c * c).sqrt();
        // (a polyline of 2000 chords: 1.5e-6 short)
        assert!((len / exact - 1.0).abs() < 1e-5, "{len} vs {exact}");
        let h = len / 2000.0;
        let d = derivatives(&pts, h, 6);
        for k in [5, 1000, 1995] {
            let (kappa, tau) = curvature_torsion(&d[k]);
            assert!((kappa - a / (a * a + c * c)).abs() < 1e-4, "κ {kappa}");
            assert!((tau - c / (a * a + c * c)).abs() < 1e-4, "τ {tau}");
        }
    }

    #[test]
    fn rotation_minimising_frame_on_a_helix_turns_at_the_torsion_rate() {
        // an RMF rotates against the Frenet frame at the torsion rate
        let (a, c, turns) = (2.0, 0.5, 1.0);
        let pts = resample(&helix(20001, a, c, turns), 4001);
        let s = arc_lengths(&pts);
        let h = s[1];
        let d = derivatives(&pts, h, 4);
        let t: Vec<Vector3<f64>> = d.iter().map(|x| x[0].normalize()).collect();
        let r = rotation_minimising_frames(&pts, &t, Vector3::z());
        let tau = c / (a * a + c * c);
        let angle_to_frenet = |i: usize| {
            let nf = d[i][1].normalize();
            let bf = t[i].cross(&nf);
            r[i].dot(&bf).atan2(r[i].dot(&nf))
        };
        let a0 = angle_to_frenet(0);
        let i = 3000;
        let mut turned = angle_to_frenet(i) - a0;
        while turned > PI {
            turned -= 2.0 * PI;
        }
        while turned < -PI {
            turned += 2.0 * PI;
        }
        assert!(
            (turned.abs() - tau * s[i]).abs() < 1e-3,
            "{turned} vs {}",
            tau * s[i]
        );
        for (ri, ti) in r.iter().zip(&t) {
            assert!((ri.norm() - 1.0).abs() < 1e-12 && ri.dot(ti).abs() < 1e-12);
        }
    }

    #[test]
    fn smoothing_keeps_the_ends_and_a_circle_its_length() {
        let n = 400;
        let mut pts: Vec<Point3<f64>> = (0..n)
            .map(|i| {
                let t = PI * i as f64 / (n - 1) as f64;
                let wobble = 0.01 * if i % 2 == 0 { 1.0 } else { -1.0 };
                Point3::new((2.0 + wobble) * t.cos(), (2.0 + wobble) * t.sin(), 0.0)
            })
            .collect();
        let ends = (pts[0], pts[n - 1]);
        smooth(&mut pts, 20);
        assert_eq!((pts[0], pts[n - 1]), ends);
        let len = arc_lengths(&pts).last().copied().unwrap();
        assert!((len / (2.0 * PI) - 1.0).abs() < 2e-3, "{len}");
        let worst = pts[10..n - 10]
            .iter()
            .map(|p| ((p.x * p.x + p.y * p.y).sqrt() - 2.0).abs())
            .fold(0.0, f64::max);
        assert!(worst < 2e-3, "{worst}");
    }
}

/// The centreline, sampled at uniform arc length.
#[derive(Debug, Clone, PartialEq, Default, Serialize, serde::Deserialize)]
pub struct Curve {
    pub points: Vec<Point3<f64>>,
    pub s: Vec<f64>,
    /// Inscribed-sphere radius.
    pub radius: Vec<f64>,
    pub curvature: Vec<f64>,
    pub torsion: Vec<f64>,
    pub tangent: Vec<Vector3<f64>>,
    /// Rotation-minimising frame normal (θ = 0); binormal = tangent × normal.
    pub normal: Vec<Vector3<f64>>,
    /// (ζ, s) of the sections, increasing in both: ζ_z → arc length.
    pub zeta: Vec<f64>,
    pub zeta_s: Vec<f64>,
}

impl Curve {
    pub fn length(&self) -> f64 {
        self.s.last().copied().unwrap_or(0.0)
    }

    /// Arc length of the section at longitudinal coordinate ζ.
    pub fn s_of_zeta(&self, z: f64) -> f64 {
        interp(&self.zeta, &self.zeta_s, z)
    }

    /// Point, tangent, normal and binormal at arc length s (interpolated
    /// between samples, the frame re-orthonormalised).
    pub fn frame_at(&self, s: f64) -> (Point3<f64>, Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let n = self.s.len();
        if n == 0 {
            return (Point3::origin(), Vector3::x(), Vector3::y(), Vector3::z());
        }
        let i = self
            .s
            .partition_point(|&a| a <= s)
            .clamp(1, n.max(2) - 1)
            .min(n - 1);
        let (a, b) = (i.saturating_sub(1), i);
        let w = if self.s[b] > self.s[a] {
            ((s - self.s[a]) / (self.s[b] - self.s[a])).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let p = self.points[a] + (self.points[b] - self.points[a]) * w;
        let t = (self.tangent[a] * (1.0 - w) + self.tangent[b] * w).normalize();
        let mut nn = self.normal[a] * (1.0 - w) + self.normal[b] * w;
        nn -= t * t.dot(&nn);
        let nn = if nn.norm() > 1e-12 {
            nn.normalize()
        } else {
            any_normal(&t)
        };
        (p, t, nn, t.cross(&nn))
    }

    pub fn radius_at(&self, s: f64) -> f64 {
        interp(&self.s, &self.radius, s)
    }
}

/// An angle wrapped to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let mut x = a % (2.0 * PI);
    if x > PI {
        x -= 2.0 * PI;
    }
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}
