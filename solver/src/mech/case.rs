//! A mechanics problem from a case bundle's arrays: the wall's tetrahedra,
//! the per-cell fibres and material, the serosa's spring fields and the
//! four wall surfaces. Slices in, a [`Setup`] out; no files.

use super::problem::{Setup, Slide};
use super::{Activation, Fibres, Material};
use nalgebra::{Point3, Vector3};

/// The wall as the bundle describes it.
#[derive(Debug, Clone, Copy)]
pub struct Wall<'a> {
    pub nodes: &'a [Point3<f64>],
    pub tets: &'a [[u32; 4]],
    /// Cell fibres, three components per cell.
    pub fibre_l: &'a [f64],
    pub fibre_c: &'a [f64],
    pub fibre_d1: &'a [f64],
    pub fibre_d2: &'a [f64],
    /// Each cell's material (the bundle's per-cell material fields).
    pub materials: &'a [gut_mesh::material::Material],
    /// Spring stiffness at the nodes, kPa/cm: the mesentery's η and the
    /// adhesion band's extra η_a.
    pub eta: &'a [f64],
    pub eta_a: &'a [f64],
    pub lumen: &'a [[u32; 3]],
    pub serosa: &'a [[u32; 3]],
    pub inlet: &'a [[u32; 3]],
    pub outlet: &'a [[u32; 3]],
}

/// How the wall is held and loaded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Boundaries {
    /// Robin springs η + η_a on the serosa (eqs. 6.1, 6.5).
    pub springs: bool,
    /// u·n = 0 on the inlet and outlet.
    pub sliding_ends: bool,
}

fn vec3(a: &[f64], c: usize) -> Vector3<f64> {
    Vector3::new(a[3 * c], a[3 * c + 1], a[3 * c + 2])
}

impl<'a> Wall<'a> {
    /// The problem's setup; None when an array has the wrong length.
    pub fn setup(
        &self,
        b: &Boundaries,
        activation: Activation,
        stab: f64,
        bulk: f64,
    ) -> Option<Setup<'a>> {
        let nt = self.tets.len();
        let n = self.nodes.len();
        if self.materials.len() != nt
            || [self.fibre_l, self.fibre_c, self.fibre_d1, self.fibre_d2]
                .iter()
                .any(|a| a.len() != 3 * nt)
            || self.eta.len() != n
            || self.eta_a.len() != n
        {
            return None;
        }
        let materials = self.materials.to_vec();
        let fibres = (0..nt)
            .map(|c| Fibres {
                l: vec3(self.fibre_l, c),
                c: vec3(self.fibre_c, c),
                d1: vec3(self.fibre_d1, c),
                d2: vec3(self.fibre_d2, c),
            })
            .collect();
        let springs = if b.springs {
            self.serosa
                .iter()
                .map(|f| {
                    let k = f
                        .iter()
                        .map(|&v| self.eta[v as usize] + self.eta_a[v as usize])
                        .sum::<f64>()
                        / 3.0;
                    (*f, k)
                })
                .filter(|(_, k)| *k > 0.0)
                .collect()
        } else {
            Vec::new()
        };
        let slides = if b.sliding_ends {
            vec![
                Slide {
                    facets: self.inlet.to_vec(),
                    value: 0.0,
                },
                Slide {
                    facets: self.outlet.to_vec(),
                    value: 0.0,
                },
            ]
        } else {
            Vec::new()
        };
        Some(Setup {
            nodes: self.nodes,
            tets: self.tets,
            materials,
            fibres,
            contractility: self
                .materials
                .iter()
                .map(|m| m.contractility_scale)
                .collect(),
            activation,
            lumen: self.lumen.to_vec(),
            springs,
            slides,
            stab,
            bulk,
            remove_rigid_modes: None,
        })
    }
}

/// What a solve does with the cells where the wall was built much thinner
/// than it is elsewhere (thicken thins it where the tube comes close to
/// itself or to its other end, and grades it back): such a cell under the
/// luminal pressure carries the hoop tension of the whole wall in a
/// fraction of its thickness, and is the first to invert.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Thinned {
    /// The wall as it was built.
    AsBuilt,
    /// Each thinned cell gets the membrane stiffness of the median wall:
    /// μ and the fibres' k₁ scaled by (median thickness / its thickness),
    /// at most [`MEMBRANE_CAP`], so that its tension per unit length at a
    /// given stretch is the median wall's (its bending stiffness stays
    /// that of the thinner wall).
    Membrane,
}

/// A cell whose wall is thinner than this fraction of the median is a
/// thinned one.
pub const THINNED_BELOW: f64 = 0.5;
/// The largest factor [`Thinned::Membrane`] applies.
pub const MEMBRANE_CAP: f64 = 20.0;

/// What [`membrane_equivalent`] changed.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct MembraneReport {
    /// Cells thinner than [`THINNED_BELOW`] of the median.
    pub cells: usize,
    /// The wall's median thickness, cm.
    pub median_cm: f64,
    /// The largest factor applied (1 when none).
    pub max_factor: f64,
}

/// The wall's median thickness over its surface: each cell (thickness
/// `thickness[c]`, cm, None where it cannot be read; volume `volumes[c]`)
/// weighs its volume over its thickness, the share of the wall's surface
/// it spans. Over the cells alone the median follows the mesh: where the
/// volume stage narrows the columns of a thinned wall (A-DSJ of the
/// corpus), most cells stand there, and their median fell from 0.34 cm
/// to 0.11. None when no cell has a thickness.
pub fn surface_median(thickness: &[Option<f64>], volumes: &[f64]) -> Option<f64> {
    let mut all: Vec<(f64, f64)> = thickness
        .iter()
        .zip(volumes)
        .filter_map(|(t, v)| t.filter(|t| *t > 0.0).map(|t| (t, v.abs() / t)))
        .filter(|(_, w)| w.is_finite())
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = all.iter().map(|(_, w)| w).sum();
    let mut acc = 0.0;
    for (t, w) in &all {
        acc += w;
        if acc >= 0.5 * total {
            return Some(*t);
        }
    }
    all.last().map(|(t, _)| *t)
}

/// Give each cell whose wall thickness (`thickness[c]`, cm; None where it
/// cannot be read) is below [`THINNED_BELOW`] of the wall's `median`
/// ([`surface_median`]) the membrane stiffness of the median wall
/// ([`Thinned::Membrane`]).
pub fn membrane_equivalent(
    materials: &mut [Material],
    thickness: &[Option<f64>],
    median: f64,
) -> MembraneReport {
    if !(median > 0.0) || materials.len() != thickness.len() {
        return MembraneReport::default();
    }
    let mut rep = MembraneReport {
        cells: 0,
        median_cm: median,
        max_factor: 1.0,
    };
    for (m, t) in materials.iter_mut().zip(thickness) {
        let Some(t) = t.filter(|t| *t < THINNED_BELOW * median) else {
            continue;
        };
        let f = (median / t.max(1e-12)).min(MEMBRANE_CAP);
        m.mu *= f;
        m.k1_l *= f;
        m.k1_c *= f;
        m.k1_d *= f;
        rep.cells += 1;
        rep.max_factor = rep.max_factor.max(f);
    }
    rep
}
