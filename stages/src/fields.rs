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

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The ICC excitability's profile (`[excitability]`; its values are
/// checked by the parameters' rules).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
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

/// The mesentery's springs (`[mesentery]`, Table 4).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mesentery {
    pub eta_max: f64,
    pub eta_min: f64,
    pub sigma: f64,
    pub beta: f64,
    pub gamma: f64,
    pub theta0: f64,
}

/// θ − θ₀ wrapped to (−π, π].
pub use crate::curve::wrap_angle as wrap;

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
    use crate::samples::{swept_annulus_tets, Centreline};

    /// s of each node: the analytic arc length of its nearest point.
    fn s_of(m: &crate::msh::TetMesh, a: &Centreline) -> Vec<f64> {
        m.vertices.iter().map(|q| a.project(q).0).collect()
    }

    #[test]
    fn contact_pairs_on_the_facing_strips_of_a_u_loop_only() {
        // limbs 3.8 cm apart centre to centre, serosa radius 1.3: 1.2 cm gap
        let a = Centreline::U {
            limb: 6.0,
            bend: 1.9,
        };
        let m = swept_annulus_tets(&a, 1.0, 1.3, 1, 40, 120);
        let s = s_of(&m, &a);
        let none = contact_pairs(&m, &s, 1.0);
        assert!(none.contact_1.is_empty() && none.contact_2.is_empty());
        let c = contact_pairs(&m, &s, 1.5);
        assert!(
            c.contact_1.len() > 20 && c.contact_2.len() > 20,
            "{} / {}",
            c.contact_1.len(),
            c.contact_2.len()
        );
        let centre = |f: usize| {
            let t = m.faces[f];
            (m.vertices[t[0] as usize].coords
                + m.vertices[t[1] as usize].coords
                + m.vertices[t[2] as usize].coords)
                / 3.0
        };
        // contact_1 on the first limb (y ≈ 0) facing +y, contact_2 on the
        // second (y ≈ 3.8) facing −y; none on the far sides or round the
        // bend beyond where the limbs part
        for &f in &c.contact_1 {
            let q = centre(f);
            assert!(q.y > 0.5 && q.y < 1.6 && q.x < 7.5, "{q:?}");
        }
        for &f in &c.contact_2 {
            let q = centre(f);
            assert!(q.y > 2.2 && q.y < 3.3 && q.x < 7.5, "{q:?}");
        }
        // the straight colon has none
        let straight = Centreline::Straight { length: 10.0 };
        let m = swept_annulus_tets(&straight, 1.0, 1.3, 1, 40, 60);
        let c = contact_pairs(&m, &s_of(&m, &straight), 1.5);
        assert!(c.contact_1.is_empty() && c.contact_2.is_empty());
    }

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

/// Self-contact surfaces: serosa faces that face another part of the
/// serosa within `max_gap` (a ray from the face centre along its outward
/// normal meets a serosa face turned back towards it). Each such face goes
/// to `contact_1` when its s is below its partner's, else to `contact_2`.
/// Faces are indices into `m.faces`.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Contact {
    pub contact_1: Vec<usize>,
    pub contact_2: Vec<usize>,
}

pub fn contact_pairs(m: &crate::msh::TetMesh, s: &[f64], max_gap: f64) -> Contact {
    use parry3d_f64::math::{Point as PPoint, Vector as PVector};
    use parry3d_f64::query::{Ray, RayCast};
    let Some(tag) = m.surface_tag("serosa") else {
        return Contact::default();
    };
    let faces: Vec<usize> = (0..m.faces.len())
        .filter(|&f| m.face_tags[f].contains(&tag))
        .collect();
    if faces.is_empty() || !(max_gap > 0.0) {
        return Contact::default();
    }
    // outward normals: away from the tetrahedron each face belongs to
    let cells = m.boundary_face_cells();
    let p = |v: u32| m.vertices[v as usize];
    let normals: Vec<nalgebra::Vector3<f64>> = faces
        .iter()
        .map(|&f| {
            let t = m.faces[f];
            let mut n = (p(t[1]) - p(t[0])).cross(&(p(t[2]) - p(t[0])));
            if let Some(c) = cells[f] {
                let inside = m.tets[c as usize]
                    .iter()
                    .map(|&v| p(v).coords)
                    .sum::<nalgebra::Vector3<f64>>()
                    / 4.0;
                if n.dot(&(inside - p(t[0]).coords)) > 0.0 {
                    n = -n;
                }
            }
            if n.norm() > 0.0 {
                n.normalize()
            } else {
                n
            }
        })
        .collect();
    let tris: Vec<[u32; 3]> = faces.iter().map(|&f| m.faces[f]).collect();
    let Ok(mesh) = crate::mesh::parry_trimesh(&m.vertices, tris.clone()) else {
        return Contact::default();
    };
    let nt = tris.len() as u32;
    let face_s = |k: usize| tris[k].iter().map(|&v| s[v as usize]).sum::<f64>() / 3.0;
    let mut out = Contact::default();
    for (k, &f) in faces.iter().enumerate() {
        let t = tris[k];
        let c = nalgebra::Point3::from((p(t[0]).coords + p(t[1]).coords + p(t[2]).coords) / 3.0);
        let n = normals[k];
        let o = PPoint::new(c.x, c.y, c.z) + PVector::new(n.x, n.y, n.z) * (1e-6 * max_gap);
        let ray = Ray::new(o, PVector::new(n.x, n.y, n.z));
        let Some(hit) = mesh.cast_local_ray_and_get_normal(&ray, max_gap, false) else {
            continue;
        };
        let parry3d_f64::shape::FeatureId::Face(g) = hit.feature else {
            continue;
        };
        let g = (if g >= nt { g - nt } else { g }) as usize;
        if g == k || normals[g].dot(&n) > -0.5 {
            continue;
        }
        if face_s(k) < face_s(g) {
            out.contact_1.push(f);
        } else {
            out.contact_2.push(f);
        }
    }
    out
}
