//! balloon: a distension balloon as a second body, built from the
//! centreline (SPEC §5, `balloon-distension`): a capped thin-walled
//! cylinder of length `length`, centred at a fraction `position` of the
//! centreline's length, its outer radius `radius_fraction` × the smallest
//! lumen radius (inscribed-sphere radius) along its span.
//!
//! The result is the solid's closed boundary as a surface with three
//! groups: `outer` (the outer cylinder, which meets the intestine),
//! `ends` (the outer faces of the two caps, where the balloon is held) and
//! `inner` (the cavity: inner cylinder and the caps' inner faces, where the
//! inflation pressure acts). Each cross-section follows the centreline's
//! rotation-minimising frame, so the balloon bends with the gut.

use crate::curve::Curve;
use crate::mesh::Surface;
use nalgebra::{Point3, Vector3};
use serde::Serialize;
use std::f64::consts::PI;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BalloonParams {
    /// Centre as a fraction of the centreline's length (0.5: mid-length).
    pub position: f64,
    pub length: f64,
    pub radius_fraction: f64,
    pub thickness: f64,
    /// Target triangle edge, cm.
    pub edge: f64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BalloonError {
    #[error("the balloon ({length} cm centred at s = {centre:.2} cm) does not fit in the centreline's 0–{total:.2} cm")]
    DoesNotFit {
        length: f64,
        centre: f64,
        total: f64,
    },
    #[error("the balloon's wall ({thickness} cm) is not thinner than its radius ({radius:.3} cm)")]
    TooThick { thickness: f64, radius: f64 },
    #[error("{0}")]
    Param(String),
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BalloonReport {
    pub s_from: f64,
    pub s_to: f64,
    pub radius_cm: f64,
    pub inner_radius_cm: f64,
    /// Smallest lumen radius along the span, cm.
    pub lumen_radius_cm: f64,
    pub segments_around: usize,
    pub segments_along: usize,
    /// Volume enclosed by the inner surface (the cavity), cm³.
    pub cavity_cm3: f64,
    /// Volume of the balloon's solid wall, cm³.
    pub wall_cm3: f64,
}

/// Group indices of the balloon surface.
pub const OUTER: u32 = 0;
pub const ENDS: u32 = 1;
pub const INNER: u32 = 2;

struct Builder {
    v: Vec<Point3<f64>>,
    t: Vec<[u32; 3]>,
    g: Vec<u32>,
}

impl Builder {
    fn ring(
        &mut self,
        c: Point3<f64>,
        n: Vector3<f64>,
        b: Vector3<f64>,
        r: f64,
        k: usize,
    ) -> Vec<u32> {
        (0..k)
            .map(|j| {
                let a = 2.0 * PI * j as f64 / k as f64;
                self.v.push(c + r * (a.cos() * n + a.sin() * b));
                (self.v.len() - 1) as u32
            })
            .collect()
    }

    /// Quads between two rings of the same count, as triangles.
    fn band(&mut self, a: &[u32], b: &[u32], group: u32, flip: bool) {
        let k = a.len();
        for j in 0..k {
            let (a0, a1, b0, b1) = (a[j], a[(j + 1) % k], b[j], b[(j + 1) % k]);
            for tri in [[a0, a1, b1], [a0, b1, b0]] {
                self.t
                    .push(if flip { [tri[0], tri[2], tri[1]] } else { tri });
                self.g.push(group);
            }
        }
    }

    /// A flat disc closing `rim` at centre `c`: concentric rings every
    /// `edge`, each with as many points as its circumference needs.
    #[allow(clippy::too_many_arguments)]
    fn disc(
        &mut self,
        rim: &[u32],
        c: Point3<f64>,
        n: Vector3<f64>,
        b: Vector3<f64>,
        r: f64,
        edge: f64,
        group: u32,
        flip: bool,
    ) {
        let rings = ((r / edge).ceil() as usize).max(1);
        let mut outer: Vec<u32> = rim.to_vec();
        for m in (1..rings).rev() {
            let rr = r * m as f64 / rings as f64;
            let k = ((2.0 * PI * rr / edge).ceil() as usize).max(6);
            let inner = self.ring(c, n, b, rr, k);
            self.zip(&outer, &inner, group, flip);
            outer = inner;
        }
        self.v.push(c);
        let centre = (self.v.len() - 1) as u32;
        let k = outer.len();
        for j in 0..k {
            let tri = [outer[j], outer[(j + 1) % k], centre];
            self.t
                .push(if flip { [tri[0], tri[2], tri[1]] } else { tri });
            self.g.push(group);
        }
    }

    /// Triangulate between two concentric rings of any counts (both
    /// starting at angle 0, counter-clockwise), advancing on whichever is
    /// behind in angle.
    fn zip(&mut self, a: &[u32], b: &[u32], group: u32, flip: bool) {
        let (na, nb) = (a.len(), b.len());
        let (mut i, mut j) = (0usize, 0usize);
        while i < na || j < nb {
            let ta = (i as f64 + 1.0) / na as f64;
            let tb = (j as f64 + 1.0) / nb as f64;
            let tri = if j >= nb || (i < na && ta <= tb) {
                let t = [a[i % na], a[(i + 1) % na], b[j % nb]];
                i += 1;
                t
            } else {
                let t = [a[i % na], b[(j + 1) % nb], b[j % nb]];
                j += 1;
                t
            };
            self.t
                .push(if flip { [tri[0], tri[2], tri[1]] } else { tri });
            self.g.push(group);
        }
    }
}

pub fn balloon(c: &Curve, p: &BalloonParams) -> Result<(Surface, BalloonReport), BalloonError> {
    for (name, v) in [
        ("length", p.length),
        ("radius_fraction", p.radius_fraction),
        ("thickness", p.thickness),
        ("edge", p.edge),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(BalloonError::Param(format!(
                "`balloon.{name}` = {v}: must be > 0"
            )));
        }
    }
    let total = c.s.last().copied().unwrap_or(0.0);
    let centre = p.position * total;
    let (s0, s1) = (centre - 0.5 * p.length, centre + 0.5 * p.length);
    if !(p.position.is_finite() && s0 >= 0.0 && s1 <= total) {
        return Err(BalloonError::DoesNotFit {
            length: p.length,
            centre,
            total,
        });
    }
    let ns = ((p.length / p.edge).ceil() as usize).max(2);
    let lumen = (0..=4 * ns)
        .map(|k| c.radius_at(s0 + (s1 - s0) * k as f64 / (4 * ns) as f64))
        .fold(f64::INFINITY, f64::min);
    let r = p.radius_fraction * lumen;
    let ri = r - p.thickness;
    if !(ri > 0.0) || s1 - s0 <= 2.0 * p.thickness {
        return Err(BalloonError::TooThick {
            thickness: p.thickness,
            radius: r,
        });
    }
    let k = ((2.0 * PI * r / p.edge).ceil() as usize).max(12);
    let mut bd = Builder {
        v: vec![],
        t: vec![],
        g: vec![],
    };
    // outer cylinder s0..s1 and inner cylinder s0+t..s1−t, ring by ring
    let mut outer_rings = Vec::new();
    let mut inner_rings = Vec::new();
    let frame = |s: f64| {
        let (q, _t, n, b) = c.frame_at(s);
        (q, n, b)
    };
    for m in 0..=ns {
        let s = s0 + (s1 - s0) * m as f64 / ns as f64;
        let (q, n, b) = frame(s);
        outer_rings.push(bd.ring(q, n, b, r, k));
        let si = (s0 + p.thickness) + (s1 - s0 - 2.0 * p.thickness) * m as f64 / ns as f64;
        let (q, n, b) = frame(si);
        inner_rings.push(bd.ring(q, n, b, ri, k));
    }
    // orientation: outward from the solid. With (n, b, t) right-handed and
    // rings counter-clockwise about t, a band (a0, a1, b1) from ring s to
    // ring s + ds faces outwards.
    for m in 0..ns {
        bd.band(
            &outer_rings[m].clone(),
            &outer_rings[m + 1].clone(),
            OUTER,
            false,
        );
        bd.band(
            &inner_rings[m].clone(),
            &inner_rings[m + 1].clone(),
            INNER,
            true,
        );
    }
    let ends = [
        (0usize, s0, s0 + p.thickness, true),
        (ns, s1, s1 - p.thickness, false),
    ];
    for (m, s_out, s_in, first) in ends {
        let (q, n, b) = frame(s_out);
        let rim = outer_rings[m].clone();
        // the first cap faces −t, the last +t; the cavity's caps the other way
        bd.disc(&rim, q, n, b, r, p.edge, ENDS, first);
        let (q, n, b) = frame(s_in);
        let rim = inner_rings[m].clone();
        bd.disc(&rim, q, n, b, ri, p.edge, INNER, !first);
    }
    let surface = Surface {
        vertices: bd.v,
        triangles: bd.t,
        face_group: bd.g,
        groups: vec!["outer".into(), "ends".into(), "inner".into()],
    };
    // volumes from the divergence theorem, per closed part
    let vol = |inner: bool| -> f64 {
        (0..surface.triangles.len())
            .filter(|&f| (surface.face_group[f] == INNER) == inner)
            .map(|f| {
                let [a, b, cc] = surface.triangle_points(f);
                a.coords.dot(&b.coords.cross(&cc.coords)) / 6.0
            })
            .sum()
    };
    let outer_volume = vol(false);
    let cavity = -vol(true);
    let report = BalloonReport {
        s_from: s0,
        s_to: s1,
        radius_cm: r,
        inner_radius_cm: ri,
        lumen_radius_cm: lumen,
        segments_around: k,
        segments_along: ns,
        cavity_cm3: cavity,
        wall_cm3: outer_volume - cavity,
    };
    Ok((surface, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight centreline along x with lumen radius 1.4 (as the
    /// balloon-distension tube, Ø 2.8 cm, 20 cm long).
    fn straight(len: f64) -> Curve {
        let n = 201;
        let s: Vec<f64> = (0..n).map(|i| len * i as f64 / (n - 1) as f64).collect();
        Curve {
            points: s.iter().map(|&x| Point3::new(x, 0.0, 0.0)).collect(),
            radius: vec![1.4; n],
            curvature: vec![0.0; n],
            torsion: vec![0.0; n],
            tangent: vec![Vector3::x(); n],
            normal: vec![Vector3::y(); n],
            zeta: s.iter().map(|&x| x / len).collect(),
            zeta_s: s.clone(),
            s,
        }
    }

    #[test]
    fn a_closed_capped_shell_at_mid_length_with_the_volumes_of_its_cylinders() {
        let c = straight(20.0);
        let p = BalloonParams {
            position: 0.5,
            length: 5.0,
            radius_fraction: 0.9,
            thickness: 0.1,
            edge: 0.2,
        };
        let (s, rep) = balloon(&c, &p).unwrap();
        assert!((rep.s_from - 7.5).abs() < 1e-12 && (rep.s_to - 12.5).abs() < 1e-12);
        assert!((rep.radius_cm - 1.26).abs() < 1e-12);
        // watertight and consistently oriented: every edge used twice, once
        // each way
        let mut e = std::collections::HashMap::new();
        for t in &s.triangles {
            for k in 0..3 {
                *e.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        for (&(a, b), &n) in &e {
            assert_eq!(n, 1, "edge {a}-{b} used {n} times one way");
            assert_eq!(e.get(&(b, a)), Some(&1), "edge {a}-{b} has no twin");
        }
        // volumes: polygonal cylinders of k sides (cavity shorter by 2t)
        let k = rep.segments_around as f64;
        let poly = |r: f64| 0.5 * k * (2.0 * PI / k).sin() * r * r;
        let outer = poly(1.26) * 5.0;
        let cavity = poly(1.16) * 4.8;
        assert!(
            (rep.cavity_cm3 - cavity).abs() < 1e-9 * cavity,
            "{} vs {cavity}",
            rep.cavity_cm3
        );
        assert!((rep.wall_cm3 - (outer - cavity)).abs() < 1e-9 * outer);
        // the groups: outer radius on `outer`, caps on `ends`, the cavity inside
        for (f, t) in s.triangles.iter().enumerate() {
            let q = t
                .iter()
                .map(|&v| s.vertices[v as usize].coords)
                .sum::<Vector3<f64>>()
                / 3.0;
            let rho = q.y.hypot(q.z);
            match s.face_group[f] {
                OUTER => assert!(rho > 1.2 && q.x > 7.49 && q.x < 12.51),
                ENDS => assert!((q.x - 7.5).abs() < 1e-9 || (q.x - 12.5).abs() < 1e-9),
                _ => assert!(rho < 1.17 && q.x > 7.59 && q.x < 12.41),
            }
        }
        // too long or too thick: clear errors
        let long = BalloonParams { length: 25.0, ..p };
        assert!(matches!(
            balloon(&c, &long),
            Err(BalloonError::DoesNotFit { .. })
        ));
        let thick = BalloonParams {
            thickness: 1.3,
            ..p
        };
        assert!(matches!(
            balloon(&c, &thick),
            Err(BalloonError::TooThick { .. })
        ));
    }
}
