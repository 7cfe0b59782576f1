//! regions: pathological regions of the wall as cell sets, with the full
//! material parameters of every cell (SPEC §4.3, Tables 5–6, ch. 5).
//!
//! Every cell starts healthy with the base material. Then, in this order
//! (a later region wins where two overlap):
//! - **zones along s** (hernia pre-strangulation and strangulation, the
//!   adhesion band): a cell whose centroid's s lies in one of the zone's
//!   `[from, to]` ranges (and, for a zone with an azimuth limit, whose θ
//!   lies within `half_width` of `theta`) takes the zone's material;
//! - **the laser-soldered patch**: an ellipse on the lumen with semi-axis
//!   `r_max` along s and `r_min` along the circumference (arc length on the
//!   lumen), reaching `depth` into the wall; its cells take the healthy
//!   material times the patch's multipliers.
//!
//! A cell's centroid coordinates are the means of its nodes' (s, r, θ, ζ_r),
//! θ as a circular mean, so that ±π never averages to 0. Depth from the lumen is ζ_r times the wall thickness.

use crate::curve::wrap_angle as wrap;
use crate::msh::TetMesh;
use nalgebra::Point3;
use serde::Serialize;

/// Region ids, as written in the `region` cell field.
pub const HEALTHY: u32 = 0;
pub const PATCH: u32 = 1;
pub const PRE_STRANGULATION: u32 = 2;
pub const STRANGULATION: u32 = 3;
pub const ADHESION: u32 = 4;
/// Names by id (the physical volume groups of the regions).
pub const NAMES: [&str; 5] = [
    "healthy",
    "patch",
    "pre_strangulation",
    "strangulation",
    "adhesion",
];

/// Material of one cell (one form for every crate: `gut_mesh::material`).
pub use gut_mesh::material::Material;

/// A zone along the centreline.
#[derive(Debug, Clone, PartialEq)]
pub struct Zone {
    /// `[from, to]` ranges of s, cm (empty: the zone is absent).
    pub ranges: Vec<(f64, f64)>,
    /// Azimuth limit: centre and half-width, rad (half-width ≥ π: all round).
    pub theta: f64,
    pub half_width: f64,
    pub material: Material,
}

impl Zone {
    fn contains(&self, s: f64, theta: f64) -> bool {
        self.ranges
            .iter()
            .any(|&(a, b)| s >= a.min(b) && s <= a.max(b))
            && (self.half_width >= std::f64::consts::PI
                || wrap(theta - self.theta).abs() <= self.half_width)
    }
}

/// The laser-soldered patch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Patch {
    pub s: f64,
    pub theta: f64,
    /// Semi-axis along s, cm (0: no patch).
    pub r_max: f64,
    /// Semi-axis along the circumference, cm.
    pub r_min: f64,
    /// How deep into the wall from the lumen, cm.
    pub depth: f64,
    pub mu_scale: f64,
    pub d_scale: f64,
    pub reaction_scale: f64,
    pub contractility_scale: f64,
}

impl Patch {
    /// Inside the ellipse at (s, lumen arc length from the centre's θ).
    fn covers(&self, s: f64, arc: f64) -> bool {
        let a = (s - self.s) / self.r_max;
        let b = arc / self.r_min;
        a * a + b * b <= 1.0
    }
}

/// Everything that defines the regions.
#[derive(Debug, Clone, PartialEq)]
pub struct RegionSpec {
    pub healthy: Material,
    pub pre_strangulation: Zone,
    pub strangulation: Zone,
    pub adhesion: Zone,
    /// Extra serosal springs on the adhesion band, kPa/cm (eq. 6.5).
    pub eta_a: f64,
    pub patch: Patch,
    /// Wall thickness, cm: depth from the lumen is ζ_r × this.
    pub thickness: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RegionReport {
    /// Cells per region id (index = id).
    pub cells: [usize; 5],
    /// Volume per region id, cm³.
    pub volume_cm3: [f64; 5],
    /// Area of the lumen faces on patch cells, and the ellipse's π·r_max·r_min.
    pub patch_lumen_area_cm2: f64,
    pub patch_ellipse_area_cm2: f64,
    /// Serosa nodes with adhesion springs.
    pub adhesion_nodes: usize,
}

pub struct Regions {
    /// Region id per cell.
    pub region: Vec<u32>,
    /// Material per cell.
    pub material: Vec<Material>,
    /// η_a per node (on the serosa nodes of the adhesion band; 0 elsewhere).
    pub eta_a: Vec<f64>,
    pub report: RegionReport,
}

/// Centreline coordinates of every node, as the coordinates stage gives them.
pub struct NodeCoords<'a> {
    pub s: &'a [f64],
    pub r: &'a [f64],
    pub theta: &'a [f64],
    pub zeta_r: &'a [f64],
}

fn tet_volume(p: [Point3<f64>; 4]) -> f64 {
    ((p[1] - p[0]).cross(&(p[2] - p[0])).dot(&(p[3] - p[0])) / 6.0).abs()
}

/// Circular mean of θ over `vs`, relative to `centre`, in (−π, π].
fn theta_rel(theta: &[f64], vs: &[u32], centre: f64) -> f64 {
    let (sn, cs) = vs.iter().fold((0.0, 0.0), |(a, b), &v| {
        let d = theta[v as usize] - centre;
        (a + d.sin(), b + d.cos())
    });
    sn.atan2(cs)
}

fn mean(x: &[f64], vs: &[u32]) -> f64 {
    vs.iter().map(|&v| x[v as usize]).sum::<f64>() / vs.len() as f64
}

pub fn regions(m: &TetMesh, c: &NodeCoords, spec: &RegionSpec) -> Regions {
    let nc = m.tets.len();
    let mut region = vec![HEALTHY; nc];
    let mut material = vec![spec.healthy; nc];
    let zones = [
        (PRE_STRANGULATION, &spec.pre_strangulation),
        (STRANGULATION, &spec.strangulation),
        (ADHESION, &spec.adhesion),
    ];
    let patch = &spec.patch;
    let has_patch = patch.r_max > 0.0 && patch.r_min > 0.0 && patch.depth > 0.0;
    let patch_material = Material {
        mu: spec.healthy.mu * patch.mu_scale,
        d_scale: spec.healthy.d_scale * patch.d_scale,
        reaction_scale: spec.healthy.reaction_scale * patch.reaction_scale,
        contractility_scale: spec.healthy.contractility_scale * patch.contractility_scale,
        ..spec.healthy
    };
    for (k, t) in m.tets.iter().enumerate() {
        let s = mean(c.s, t);
        for (id, z) in zones {
            if z.contains(s, z.theta + theta_rel(c.theta, t, z.theta)) {
                region[k] = id;
                material[k] = z.material;
            }
        }
        if has_patch {
            let depth = mean(c.zeta_r, t) * spec.thickness;
            let dtheta = theta_rel(c.theta, t, patch.theta);
            // lumen radius under the centroid: its r less its depth
            let r_lumen = (mean(c.r, t) - depth).max(0.0);
            if depth <= patch.depth && patch.covers(s, r_lumen * dtheta) {
                region[k] = PATCH;
                material[k] = patch_material;
            }
        }
    }
    let mut eta_a = vec![0.0; m.vertices.len()];
    let mut adhesion_nodes = 0;
    if spec.eta_a != 0.0 {
        for v in m.group_nodes("serosa") {
            let v = v as usize;
            if spec.adhesion.contains(c.s[v], c.theta[v]) {
                eta_a[v] = spec.eta_a;
                adhesion_nodes += 1;
            }
        }
    }
    let mut cells = [0usize; 5];
    let mut volume_cm3 = [0.0; 5];
    let p = |v: u32| m.vertices[v as usize];
    for (k, t) in m.tets.iter().enumerate() {
        let id = region[k] as usize;
        cells[id] += 1;
        volume_cm3[id] += tet_volume([p(t[0]), p(t[1]), p(t[2]), p(t[3])]);
    }
    let patch_lumen_area_cm2 = lumen_area_of(m, &region, PATCH);
    Regions {
        region,
        material,
        eta_a,
        report: RegionReport {
            cells,
            volume_cm3,
            patch_lumen_area_cm2,
            patch_ellipse_area_cm2: if has_patch {
                std::f64::consts::PI * patch.r_max * patch.r_min
            } else {
                0.0
            },
            adhesion_nodes,
        },
    }
}

/// Area of the `lumen` faces whose cell has region `id`.
pub fn lumen_area_of(m: &TetMesh, region: &[u32], id: u32) -> f64 {
    let Some(tag) = m.surface_tag("lumen") else {
        return 0.0;
    };
    let cells = m.boundary_face_cells();
    let p = |v: u32| m.vertices[v as usize];
    m.faces
        .iter()
        .zip(&m.face_tags)
        .zip(&cells)
        .filter(|((_, tags), cell)| {
            tags.contains(&tag) && cell.is_some_and(|c| region[c as usize] == id)
        })
        .map(|((f, _), _)| 0.5 * (p(f[1]) - p(f[0])).cross(&(p(f[2]) - p(f[0]))).norm())
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::{swept_annulus_tets, Centreline};
    use std::f64::consts::PI;

    /// (s, r, θ, ζ_r) of a straight annulus along x, analytically.
    fn coords(m: &TetMesh, ri: f64, ro: f64) -> [Vec<f64>; 4] {
        let s: Vec<f64> = m.vertices.iter().map(|q| q.x).collect();
        let r: Vec<f64> = m.vertices.iter().map(|q| q.y.hypot(q.z)).collect();
        // any fixed azimuth convention will do for the tests
        let th: Vec<f64> = m.vertices.iter().map(|q| q.z.atan2(q.y)).collect();
        let zr: Vec<f64> = r.iter().map(|&x| (x / ri).ln() / (ro / ri).ln()).collect();
        [s, r, th, zr]
    }

    /// Table 3's wall with a k₁_l of its own, so that a region taking the
    /// given healthy wall (not the constant) shows.
    fn healthy() -> Material {
        Material {
            k1_l: 5.14,
            ..Material::HEALTHY
        }
    }

    fn none() -> Zone {
        Zone {
            ranges: vec![],
            theta: 0.0,
            half_width: PI,
            material: healthy(),
        }
    }

    fn spec() -> RegionSpec {
        RegionSpec {
            healthy: healthy(),
            pre_strangulation: none(),
            strangulation: none(),
            adhesion: none(),
            eta_a: 0.0,
            patch: Patch {
                s: 0.0,
                theta: 0.0,
                r_max: 0.0,
                r_min: 0.0,
                depth: 0.0,
                mu_scale: 1.0,
                d_scale: 1.0,
                reaction_scale: 1.0,
                contractility_scale: 1.0,
            },
            thickness: 0.5,
        }
    }

    #[test]
    fn patch_lumen_area_is_the_ellipse_area_and_its_depth_is_h() {
        // colon-like wall: lumen radius 2.5, wall 0.5, ellipse 3 × 2 at mid-length
        let (ri, ro) = (2.5, 3.0);
        let m = swept_annulus_tets(&Centreline::Straight { length: 12.0 }, ri, ro, 5, 160, 120);
        let [s, r, th, zr] = coords(&m, ri, ro);
        let c = NodeCoords {
            s: &s,
            r: &r,
            theta: &th,
            zeta_r: &zr,
        };
        let mut sp = spec();
        sp.patch = Patch {
            s: 6.0,
            theta: 1.0,
            r_max: 3.0,
            r_min: 2.0,
            depth: 0.3,
            mu_scale: 2.0,
            d_scale: 0.01,
            reaction_scale: 1e-3,
            contractility_scale: 0.5,
        };
        let g = regions(&m, &c, &sp);
        let rep = &g.report;
        let want = PI * 3.0 * 2.0;
        assert!((rep.patch_ellipse_area_cm2 - want).abs() < 1e-12);
        let err = (rep.patch_lumen_area_cm2 - want).abs() / want;
        assert!(
            err < 0.05,
            "lumen area {} vs {want}",
            rep.patch_lumen_area_cm2
        );
        // the patch volume ≈ area × depth (on a curved wall: the shell between
        // r_i and r_i + h over the angular footprint)
        let shell = want / ri * 0.5 * ((ri + 0.3f64).powi(2) - ri * ri);
        let err = (rep.volume_cm3[PATCH as usize] - shell).abs() / shell;
        assert!(err < 0.08, "patch volume {} vs {shell}", rep.volume_cm3[1]);
        // every patch cell: inside the footprint, not deeper than h (+ a cell)
        for (k, t) in m.tets.iter().enumerate() {
            if g.region[k] != PATCH {
                assert_eq!(g.material[k], healthy());
                continue;
            }
            let q = t
                .iter()
                .map(|&v| m.vertices[v as usize].coords)
                .sum::<nalgebra::Vector3<f64>>()
                / 4.0;
            assert!(q.y.hypot(q.z) - ri < 0.3 + 0.1, "{q:?}");
            assert!((q.x - 6.0).abs() < 3.0 + 0.1, "{q:?}");
            assert!(wrap(q.z.atan2(q.y) - 1.0).abs() * ri < 2.0 + 0.15, "{q:?}");
            let mt = g.material[k];
            assert!((mt.mu - 5.0).abs() < 1e-12 && (mt.d_scale - 0.01).abs() < 1e-15);
            assert!((mt.reaction_scale - 1e-3).abs() < 1e-15 && mt.contractility_scale == 0.5);
            assert_eq!(mt.k1_l, 5.14);
        }
        assert!(rep.cells[PATCH as usize] > 100);
    }

    #[test]
    fn zones_along_s_take_their_material_and_adhesion_springs_sit_on_the_band() {
        let (ri, ro) = (1.0, 1.3);
        let m = swept_annulus_tets(&Centreline::Straight { length: 10.0 }, ri, ro, 2, 40, 100);
        let [s, r, th, zr] = coords(&m, ri, ro);
        let c = NodeCoords {
            s: &s,
            r: &r,
            theta: &th,
            zeta_r: &zr,
        };
        let mut sp = spec();
        let strang = Material {
            mu: 3.0,
            d_scale: 0.1,
            ..healthy()
        };
        let pre = Material {
            mu: 2.7,
            d_scale: 0.5,
            ..healthy()
        };
        sp.strangulation.ranges = vec![(4.0, 6.0)];
        sp.strangulation.material = strang;
        sp.pre_strangulation.ranges = vec![(2.0, 4.0), (6.0, 8.0)];
        sp.pre_strangulation.material = pre;
        // adhesion band on one side only, beyond the hernia
        sp.adhesion = Zone {
            ranges: vec![(8.5, 9.5)],
            theta: 0.0,
            half_width: 0.5,
            material: Material {
                mu: 3.1,
                ..healthy()
            },
        };
        sp.eta_a = 0.9;
        let g = regions(&m, &c, &sp);
        for (k, t) in m.tets.iter().enumerate() {
            let x = t.iter().map(|&v| m.vertices[v as usize].x).sum::<f64>() / 4.0;
            let want = if (4.0..=6.0).contains(&x) {
                STRANGULATION
            } else if (2.0..=8.0).contains(&x) {
                PRE_STRANGULATION
            } else {
                g.region[k]
            };
            assert_eq!(g.region[k], want, "cell {k} at x = {x}");
            match g.region[k] {
                STRANGULATION => assert_eq!(g.material[k], strang),
                PRE_STRANGULATION => assert_eq!(g.material[k], pre),
                ADHESION => assert!((8.5..=9.5).contains(&x) && g.material[k].mu == 3.1),
                _ => assert_eq!(g.material[k], healthy()),
            }
        }
        let rep = &g.report;
        assert!(rep.cells.iter().all(|&n| n > 0) || rep.cells[PATCH as usize] == 0);
        assert!(rep.cells[ADHESION as usize] > 0);
        // zone volumes: the annulus between the ranges' ends (a polygon
        // cross-section of 40 sides, so slightly under π(ro² − ri²))
        let ring = 0.5 * 40.0 * (2.0 * PI / 40.0).sin() * (ro * ro - ri * ri);
        assert!((rep.volume_cm3[STRANGULATION as usize] - 2.0 * ring).abs() < 0.03 * 2.0 * ring);
        assert!(
            (rep.volume_cm3[PRE_STRANGULATION as usize] - 4.0 * ring).abs() < 0.03 * 4.0 * ring
        );
        // η_a only on serosa nodes of the band, within the half-width
        let serosa = m.group_nodes("serosa");
        assert!(rep.adhesion_nodes > 0);
        for (v, &e) in g.eta_a.iter().enumerate() {
            if e != 0.0 {
                assert_eq!(e, 0.9);
                assert!(serosa.binary_search(&(v as u32)).is_ok());
                assert!((8.5..=9.5).contains(&s[v]) && th[v].abs() <= 0.5 + 1e-12);
            } else if serosa.binary_search(&(v as u32)).is_ok() {
                assert!(!((8.5..=9.5).contains(&s[v]) && th[v].abs() <= 0.5));
            }
        }
    }
}
