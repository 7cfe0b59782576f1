//! A mechanics problem on a tetrahedral wall: the unknowns (P1 displacement
//! and pressure at every node, constraints eliminated), the assembly of
//! the residual and tangent, and Newton's method.
//!
//! Linear algebra (issue measurements, SPEC §7): the tangent is symmetric
//! indefinite but for the follower pressure. Its symmetric part is
//! factorised by LDLᵀ (nested dissection, pivots regularised by their
//! magnitude) and the factorisation kept; each Newton correction is found
//! by GMRES on the true tangent, preconditioned by the kept factorisation,
//! and the tangent is factorised again only when GMRES needs more than
//! `refactor_above` iterations. One symbolic analysis serves the whole run.
//! Each trial state is assembled once: with its tangent where Newton is
//! expected to go on from it, the residual alone where it is expected to
//! stop (on colon-healthy's electromechanics, 2.1 tangents and 0.9
//! residuals a step in place of 2.1 and 2.1, the same bits).

use super::element::{follower_pressure_into, springs_into, tet_p1p1_into, TetData, TetGeom};
use super::material::{active_inverse, cauchy, stress, Activation, Fibres, Material};
use gut_fem::assemble::{assemble_scattered, pattern, Scatter, TermValues};
use gut_fem::{spatial_order, Csc, DofError, Ldlt, NodeConstraint, Space, SymbolicLdlt};
use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use rustc_hash::FxHashMap;
use std::time::Instant;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProblemError {
    #[error("tetrahedron {0} has no volume or is inverted in the reference mesh")]
    BadTet(usize),
    #[error("boundary triangle {0:?} is not a face of any tetrahedron")]
    BadFacet([u32; 3]),
    #[error("{0}")]
    Dof(#[from] DofError),
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("the linear solver failed: {0}")]
    Linear(String),
    #[error(
        "Newton did not converge in {iterations} iterations (scaled residual {residual:.3e}); \
         smaller load or activation steps may help"
    )]
    NoConvergence { iterations: usize, residual: f64 },
    #[error("tetrahedron {0} inverted during the solve")]
    Inverted(usize),
}

/// Triangles whose nodes slide in their plane: `u · n = value` with `n` the
/// area-weighted normal of all the group's triangles. One normal for the
/// group, not each node's own: a real end is never quite planar (the
/// corpus' inlets stray up to 0.3 cm from a plane), and where each node
/// slid in the plane of its own triangles, the nodes of a warped or
/// twisted end were held against each other in different directions, and
/// the cells beside the end ring inverted under inflation (the Sigmoid of
/// the corpus at 0.66 kPa, on a mesh of 0.13 cm triangles).
#[derive(Debug, Clone)]
pub struct Slide {
    pub facets: Vec<[u32; 3]>,
    pub value: f64,
}

/// Everything a problem is made from.
#[derive(Debug, Clone)]
pub struct Setup<'a> {
    pub nodes: &'a [Point3<f64>],
    pub tets: &'a [[u32; 4]],
    /// Per cell.
    pub materials: Vec<Material>,
    pub fibres: Vec<Fibres>,
    /// Multiplies α_c, α_l per cell.
    pub contractility: Vec<f64>,
    pub activation: Activation,
    /// Triangles under the luminal pressure (any orientation).
    pub lumen: Vec<[u32; 3]>,
    /// Triangles with Robin springs and their stiffness, kPa/cm.
    pub springs: Vec<([u32; 3], f64)>,
    pub slides: Vec<Slide>,
    /// Pressure stabilisation: ζ = stab · h² / μ per cell.
    pub stab: f64,
    /// Each cell's volumetric penalty κ = bulk · μ (κ/4 (J² − 1 − 2 ln J) in
    /// Ψ, which no cell can be crushed through): it
    /// vanishes where the wall keeps its volume, and holds every cell's J
    /// where the nodal pressures alone do not (with equal-order P1/P1 one
    /// cell can collapse while its neighbours swell, the nodal pressure
    /// constraint met on average). 0 for none.
    pub bulk: f64,
    /// Remove the rigid motions the constraints leave free by multipliers
    /// (None: when there are no springs).
    pub remove_rigid_modes: Option<bool>,
}

/// Where the activation γ(u_s) is evaluated in a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GammaAt {
    /// Once per cell: the mean of its four nodes' γ(u_s).
    #[default]
    Cells,
    /// At the four points of the degree-2 rule, γ of u_s interpolated
    /// there; the elastic stress and tangent are averaged over them.
    Points,
}

/// The degree-2 rule on a tetrahedron: four points of equal weight, at
/// barycentric coordinates (a, b, b, b) and permutations.
pub const POINTS: [[f64; 4]; 4] = {
    const A: f64 = 0.585_410_196_624_968_5;
    const B: f64 = 0.138_196_601_125_010_5;
    [[A, B, B, B], [B, A, B, B], [B, B, A, B], [B, B, B, A]]
};

/// The cells' volumetric penalty by default, κ = 30 μ (`Setup::bulk`).
///
/// The nodal pressures hold the volume over each node's patch; the penalty
/// holds it in each cell. Measured on the corpus' real walls (flat cells, up
/// to 3 cm of displacement at 1 kPa): J's 1st–99th percentiles over the
/// cells leave 0.9–1.1 on five of them at 10 μ (down to 0.85–1.16) and on
/// two at 30 μ (0.89–1.11, and 0.83–1.17 on a 0.09 cm wall inflated by
/// 4 cm), with max |u| moved by 0–4 %. Refining the Rectum's surface from
/// 0.52 to 0.2 cm edges brings 10 μ's 0.87–1.13 to 0.93–1.06: the spread is
/// the cells', not the wall's. The price is a stiffer coarse mesh: on the thick-tube
/// benchmark the error is about twice 10 μ's (3.7 % against 1.9 % with four
/// cells through the wall), still second order.
pub const DEFAULT_BULK: f64 = 30.0;

/// Newton's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Newton {
    pub max_iterations: usize,
    /// Converged when the scaled residual falls below `atol` or by `rtol`
    /// from the first one. Rows are scaled: displacements (and the
    /// multipliers) by μ_max L², L the mesh's bounding-box diagonal,
    /// pressures by the wall's volume. On the colon (31.5 k nodes) atol =
    /// 3e-8 is a mean nodal force residual of 1e-6 kPa·cm², a displacement
    /// error of the order of micrometres.
    pub atol: f64,
    pub rtol: f64,
    /// GMRES's relative tolerance for each correction, at most (inexact
    /// Newton). Within it the forcing term follows Eisenstat and Walker's
    /// second choice, η = 0.9 (‖R_k‖/‖R_k−1‖)², safeguarded: while Newton
    /// contracts slowly (a tension-only fibre family switching on or off
    /// makes the residual kink, and the first iterations of a step only
    /// gain a factor of 3–10), a correction solved to 1e-5 is solved for
    /// nothing; as the contraction turns quadratic, η tightens with it.
    /// Never tighter than the last iteration needs (a tenth of the target
    /// over the residual).
    pub inner_tol: f64,
    /// When GMRES needed more iterations than this, the next correction
    /// starts with a new factorisation of the tangent; one that does not
    /// converge in three times as many is solved again with a new one.
    pub refactor_above: usize,
    /// Backtrack on the residual (with `GUT_NEWTON_TRACE` set in the
    /// environment, every trial step is printed on stderr).
    pub line_search: bool,
    /// Factorise in single precision (the preconditioner only: GMRES
    /// still converges to `inner_tol` in double).
    pub single_precision: bool,
}

impl Default for Newton {
    fn default() -> Newton {
        Newton {
            max_iterations: 25,
            atol: 3e-8,
            rtol: 1e-6,
            inner_tol: 1e-2,
            refactor_above: 20,
            line_search: true,
            single_precision: true,
        }
    }
}

impl Newton {
    /// The settings for a solve at every step of a time integration
    /// (`--physics em`): the default's, to an absolute residual of 1e-6.
    /// The mechanics is quasi-static and keeps no history, so a step's
    /// error is the tolerance's alone and does not add up over the steps.
    /// On colon-healthy's default mesh (600 → 601 s from the entrained
    /// state), the probes of a 1e-6 solve differ from a 3e-8 one's by at
    /// most 1.1e-4 kPa in p (of 5.1; p_i 3.7e-5 of 0.30) and 4e-5 cm in u_r
    /// (of 0.52), far below what a manometer resolves (0.1 mmHg, 0.013 kPa),
    /// and Newton takes 2.1 iterations a step instead of 3.
    ///
    /// Its corrections are solved to 5e-2 at most, not 1e-2: a step's first
    /// Newton iteration gains only a factor of about 15 however well its
    /// correction is solved (the wall's tension-only fibre families switch
    /// on and off about I₄ = 1, and the residual kinks), so the last digit
    /// of GMRES buys nothing there; the forcing term still tightens as the
    /// contraction does. On colon-healthy (600 → 606 s): GMRES 8.6
    /// iterations a correction instead of 10.2, Newton 2.12 a step instead
    /// of 2.08, 18.2 GMRES iterations a step instead of 21.2 (0.03: 18.9;
    /// 0.1: 19.5, Newton 2.6); the probes move by at most 1.6e-4 kPa in p,
    /// 5.8e-5 in p_i and 4.6e-5 cm in u_r, as much as the tolerance's own
    /// spread above.
    pub fn time_stepping() -> Newton {
        Newton {
            atol: 1e-6,
            inner_tol: 5e-2,
            ..Newton::default()
        }
    }
}

/// What one Newton solve did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NewtonReport {
    pub iterations: usize,
    /// Scaled residual norms, from the first.
    pub residuals: Vec<f64>,
    /// GMRES iterations of each correction.
    pub krylov: Vec<usize>,
    pub factorisations: usize,
    /// Assemblies of the residual with its tangent, and of the residual
    /// alone.
    pub tangents: usize,
    pub residuals_alone: usize,
    pub seconds_assembly: f64,
    pub seconds_factor: f64,
    pub seconds_solve: f64,
}

pub struct Problem {
    nodes: Vec<Point3<f64>>,
    tets: Vec<[u32; 4]>,
    geom: Vec<TetGeom>,
    materials: Vec<Material>,
    fibres: Vec<Fibres>,
    contractility: Vec<f64>,
    activation: Activation,
    zeta: Vec<f64>,
    bulk: Vec<f64>,
    /// F_a⁻¹ at each cell's activation points (`gamma_at`: one or four
    /// per cell, cell-major).
    fa_inv: Vec<Matrix3<f64>>,
    gamma_at: GammaAt,
    lumen: Vec<[u32; 3]>,
    springs: Vec<([u32; 3], f64)>,
    space: Space,
    /// Each multiplier's constraint: (unknown, coefficient), and the
    /// constant from prescribed displacements.
    rigid: Vec<(Vec<(usize, f64)>, f64)>,
    pattern: Csc,
    scatter: Scatter,
    /// Matrices of the pattern to assemble into (assembly would otherwise
    /// copy the pattern, 16 bytes per nonzero, every time).
    pool: std::sync::Mutex<Vec<Csc>>,
    /// Row scales of the residual norm: force for displacements and
    /// multipliers, volume for pressures.
    scale: Vec<f64>,
    symbolic: Option<SymbolicLdlt>,
    factor: Option<Ldlt>,
    /// The factor preconditioned poorly last time: make a new one first.
    stale: bool,
    /// Single-precision factors are read in bfloat16 (half the bytes)
    /// until a fresh one preconditions poorly; then in single precision.
    bfloat16: bool,
    /// A fresh single-precision factor preconditioned GMRES to no
    /// convergence: factors in double precision from now on.
    double: bool,
    /// The last factorised symmetric part (its memory is reused).
    sym_part: Option<Csc>,
    /// The contraction ‖R_k+1‖ / ‖R_k‖ of each iteration k of the last
    /// solve: whether the next solve's trial step at k will be its last.
    contraction: Vec<f64>,
}

/// Each boundary triangle oriented with its normal out of the solid.
fn orient(
    tets: &[[u32; 4]],
    nodes: &[Point3<f64>],
    facets: &[[u32; 3]],
) -> Result<Vec<[u32; 3]>, ProblemError> {
    let mut opposite: FxHashMap<[u32; 3], u32> = FxHashMap::default();
    for t in tets {
        for skip in 0..4 {
            let mut f: Vec<u32> = (0..4).filter(|&k| k != skip).map(|k| t[k]).collect();
            f.sort_unstable();
            opposite.insert([f[0], f[1], f[2]], t[skip]);
        }
    }
    facets
        .iter()
        .map(|f| {
            let mut k = *f;
            k.sort_unstable();
            let o = *opposite.get(&k).ok_or(ProblemError::BadFacet(*f))?;
            let [a, b, c] = f.map(|v| nodes[v as usize]);
            let n = (b - a).cross(&(c - a));
            Ok(if n.dot(&(nodes[o as usize] - a)) > 0.0 {
                [f[0], f[2], f[1]]
            } else {
                *f
            })
        })
        .collect()
}

/// The forcing term of the next correction (see [`Newton::inner_tol`]):
/// `eta` holds the last one and the residual before it, `norm` is the
/// residual now and `target` the one Newton stops at.
fn forcing_term(o: &Newton, eta: Option<(f64, f64)>, norm: f64, target: f64) -> f64 {
    let need = 0.1 * target / norm;
    let ew = match eta {
        None => o.inner_tol,
        Some((last, before)) => {
            let e = 0.9 * (norm / before).powi(2);
            // safeguard: do not tighten faster than η² would
            let g = 0.9 * last * last;
            if g > 0.1 {
                e.max(g)
            } else {
                e
            }
        }
    };
    ew.min(o.inner_tol)
        .max(need)
        .clamp(1e-12, o.inner_tol.max(need))
}

impl Problem {
    pub fn new(s: Setup) -> Result<Problem, ProblemError> {
        let (n, nt) = (s.nodes.len(), s.tets.len());
        for (what, got) in [
            ("materials", s.materials.len()),
            ("fibres", s.fibres.len()),
            ("contractility", s.contractility.len()),
        ] {
            if got != nt {
                return Err(ProblemError::Length {
                    what,
                    expected: nt,
                    got,
                });
            }
        }
        let geom: Vec<TetGeom> = s
            .tets
            .iter()
            .enumerate()
            .map(|(c, t)| {
                TetGeom::new(&t.map(|v| s.nodes[v as usize])).ok_or(ProblemError::BadTet(c))
            })
            .collect::<Result<_, _>>()?;
        let zeta = geom
            .iter()
            .zip(&s.materials)
            .map(|(g, m)| s.stab * g.size().powi(2) / m.mu.max(1e-12))
            .collect();
        let bulk = s.materials.iter().map(|m| s.bulk * m.mu).collect();
        let lumen = orient(s.tets, s.nodes, &s.lumen)?;
        let spring_facets: Vec<[u32; 3]> = s.springs.iter().map(|(f, _)| *f).collect();
        orient(s.tets, s.nodes, &spring_facets)?;
        // sliding constraints: one per node and group
        let mut constraints = Vec::new();
        for g in &s.slides {
            let oriented = orient(s.tets, s.nodes, &g.facets)?;
            let mut normal = Vector3::zeros();
            for f in &oriented {
                let [a, b, c] = f.map(|v| s.nodes[v as usize]);
                normal += (b - a).cross(&(c - a));
            }
            if !(normal.norm() > 0.0) {
                continue;
            }
            let normal = normal.normalize();
            let mut nodes: Vec<u32> = oriented.iter().flatten().copied().collect();
            nodes.sort_unstable();
            nodes.dedup();
            for v in nodes {
                constraints.push(NodeConstraint {
                    node: v,
                    normal,
                    value: g.value,
                });
            }
        }
        let has_springs = s.springs.iter().any(|(_, eta)| *eta > 0.0);
        let rigid_modes = if s.remove_rigid_modes.unwrap_or(!has_springs) {
            free_rigid_modes(s.nodes, &constraints)
        } else {
            Vec::new()
        };
        // unknowns numbered in a spatial order of the nodes (see
        // spatial_order)
        let order = spatial_order(s.nodes);
        let space = Space::ordered(
            n,
            &constraints,
            Some(&vec![true; n]),
            rigid_modes.len(),
            Some(&order),
        )?;
        // the multipliers' rows, weighted like a stiffness (μ h)
        let h = geom.iter().map(|g| g.size()).sum::<f64>() / nt.max(1) as f64;
        let mu = s
            .materials
            .iter()
            .map(|m| m.mu)
            .fold(0.0, f64::max)
            .max(1e-12);
        let rigid: Vec<(Vec<(usize, f64)>, f64)> = rigid_modes
            .iter()
            .map(|mode| {
                let mut row = Vec::new();
                let mut constant = 0.0;
                for v in 0..n {
                    let r = mode(&s.nodes[v]) * (mu * h);
                    for (d, t) in space.displacement_dofs(v) {
                        row.push((d, r.dot(&t)));
                    }
                    constant += r.dot(&space.prescribed(v));
                }
                (row, constant)
            })
            .collect();
        let mut terms: Vec<(Vec<u32>, bool)> = s.tets.iter().map(|t| (t.to_vec(), true)).collect();
        terms.extend(lumen.iter().map(|f| (f.to_vec(), false)));
        terms.extend(s.springs.iter().map(|(f, _)| (f.to_vec(), false)));
        let mut extra = Vec::new();
        for (k, (row, _)) in rigid.iter().enumerate() {
            let m = space.multiplier(k);
            for (d, _) in row {
                extra.push((*d, m));
            }
        }
        let pattern = pattern(&space, &terms, &extra);
        let scatter = Scatter::new(&space, &terms, &pattern);
        let force = mu * bbox_size(s.nodes).powi(2);
        let volume: f64 = geom.iter().map(|g| g.volume).sum();
        let mut scale = vec![force; space.len()];
        for v in 0..n {
            if let Some(d) = space.pressure_dof(v) {
                scale[d] = volume;
            }
        }
        let mut p = Problem {
            nodes: s.nodes.to_vec(),
            tets: s.tets.to_vec(),
            geom,
            materials: s.materials,
            fibres: s.fibres,
            contractility: s.contractility,
            activation: s.activation,
            zeta,
            bulk,
            fa_inv: vec![Matrix3::identity(); nt],
            gamma_at: GammaAt::Cells,
            lumen,
            springs: s.springs,
            space,
            rigid,
            pattern,
            scatter,
            pool: std::sync::Mutex::new(Vec::new()),
            scale,
            symbolic: None,
            factor: None,
            sym_part: None,
            contraction: Vec::new(),
            stale: false,
            bfloat16: true,
            double: false,
        };
        p.set_gamma(&vec![0.0; nt]);
        Ok(p)
    }

    pub fn space(&self) -> &Space {
        &self.space
    }

    pub fn n_cells(&self) -> usize {
        self.tets.len()
    }

    /// Nonzeros of the tangent's LDLᵀ factor (once analysed).
    /// How the last factor's values were read in its solves: "bfloat16",
    /// "single" or "double" (None before the first factorisation).
    pub fn factor_values(&self) -> Option<&'static str> {
        self.factor.as_ref().map(|f| {
            if f.is_bfloat16() {
                "bfloat16"
            } else if f.is_single() {
                "single"
            } else {
                "double"
            }
        })
    }

    pub fn factor_nonzeros(&self) -> Option<usize> {
        self.symbolic.as_ref().map(|s| s.factor_nonzeros())
    }

    /// Nonzeros of the tangent.
    pub fn tangent_nonzeros(&self) -> usize {
        self.pattern.nnz()
    }

    /// Activation γ per cell.
    /// Where γ is evaluated from now on (γ is reset to 0: set it again).
    pub fn set_gamma_at(&mut self, at: GammaAt) {
        self.gamma_at = at;
        let n = self.tets.len() * self.gamma_points();
        self.fa_inv = vec![Matrix3::identity(); n];
        self.set_gamma(&vec![0.0; n]);
    }

    pub fn gamma_at(&self) -> GammaAt {
        self.gamma_at
    }

    /// Activation points per cell: 1 (`Cells`) or 4 (`Points`).
    pub fn gamma_points(&self) -> usize {
        match self.gamma_at {
            GammaAt::Cells => 1,
            GammaAt::Points => 4,
        }
    }

    /// Set γ: one value per cell (each of its points takes it), or one per
    /// activation point, cell-major (as [`Problem::gamma_of`] gives).
    pub fn set_gamma(&mut self, gamma: &[f64]) {
        let nq = self.gamma_points();
        let per_cell = gamma.len() == self.tets.len();
        for c in 0..self.tets.len() {
            for q in 0..nq {
                let g = if per_cell {
                    gamma[c]
                } else {
                    gamma[c * nq + q]
                };
                self.fa_inv[c * nq + q] =
                    active_inverse(g, &self.activation, self.contractility[c], &self.fibres[c]);
            }
        }
    }

    /// γ from the SMC potential at the nodes: per cell the mean of its four
    /// nodes' γ(u_s) (`Cells`), or at each of its four points γ of u_s
    /// interpolated there (`Points`, cell-major).
    pub fn gamma_of(&self, u_s: &[f64]) -> Vec<f64> {
        match self.gamma_at {
            GammaAt::Cells => self
                .tets
                .iter()
                .map(|t| {
                    t.iter()
                        .map(|&v| self.activation.gamma(u_s[v as usize]))
                        .sum::<f64>()
                        / 4.0
                })
                .collect(),
            GammaAt::Points => self
                .tets
                .iter()
                .flat_map(|t| {
                    POINTS.iter().map(move |w| {
                        let u = (0..4).map(|k| w[k] * u_s[t[k] as usize]).sum::<f64>();
                        self.activation.gamma(u)
                    })
                })
                .collect(),
        }
    }

    /// The mean γ of each cell's activation points (for output).
    pub fn cell_mean(&self, gamma: &[f64]) -> Vec<f64> {
        let nq = self.gamma_points();
        if gamma.len() == self.tets.len() || nq == 1 {
            return gamma.to_vec();
        }
        gamma
            .chunks(nq)
            .map(|c| c.iter().sum::<f64>() / nq as f64)
            .collect()
    }

    /// The reference state: no displacement, p = 2μ (the pressure that
    /// makes it stress-free), averaged over each node's cells.
    pub fn initial(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.space.len()];
        let mut sum = vec![0.0f64; self.nodes.len()];
        let mut count = vec![0.0f64; self.nodes.len()];
        for (t, m) in self.tets.iter().zip(&self.materials) {
            for &v in t {
                sum[v as usize] += 2.0 * m.mu;
                count[v as usize] += 1.0;
            }
        }
        for v in 0..self.nodes.len() {
            if let Some(d) = self.space.pressure_dof(v) {
                x[d] = sum[v] / count[v].max(1.0);
            }
        }
        x
    }

    /// Residual and, with `tangent`, the tangent at `x` under the luminal
    /// pressure `p0`.
    pub fn assemble(
        &self,
        x: &[f64],
        p0: f64,
        tangent: bool,
    ) -> Result<(Vec<f64>, Option<Csc>), ProblemError> {
        let nt = self.tets.len();
        let nq = self.gamma_points();
        let nl = self.lumen.len();
        let n_terms = nt + nl + self.springs.len();
        let mut r = vec![0.0; self.space.len()];
        let mut a = self.buffer();
        let term = |i: usize, e: &mut TermValues| -> Result<(), ProblemError> {
            let mut xe = [0.0; 16];
            if i < nt {
                let t = &self.tets[i];
                self.space.gather_to(x, t, true, &mut xe);
                let d = TetData {
                    geom: &self.geom[i],
                    material: &self.materials[i],
                    fibres: &self.fibres[i],
                    fa_inv: &self.fa_inv[i * nq..(i + 1) * nq],
                    zeta: self.zeta[i],
                    bulk: self.bulk[i],
                };
                tet_p1p1_into(&d, &xe, tangent, &mut e.r, &mut e.k).ok_or(ProblemError::Inverted(i))
            } else {
                let (f, kind) = if i < nt + nl {
                    (self.lumen[i - nt], None)
                } else {
                    let (f, eta) = self.springs[i - nt - nl];
                    (f, Some(eta))
                };
                self.space.gather_to(x, &f, false, &mut xe);
                let ue = &xe[..9];
                let x0 = f.map(|v| self.nodes[v as usize]);
                match kind {
                    None => follower_pressure_into(&x0, ue, p0, tangent, &mut e.r, &mut e.k),
                    Some(eta) => springs_into(&x0, ue, eta, tangent, &mut e.r, &mut e.k),
                }
                Ok(())
            }
        };
        assemble_scattered(&self.scatter, &mut a, &mut r, n_terms, &term)?;
        for (k, (row, constant)) in self.rigid.iter().enumerate() {
            let m = self.space.multiplier(k);
            let lambda = x[m];
            let mut g = *constant;
            for &(d, c) in row {
                r[d] += c * lambda;
                g += c * x[d];
                if tangent {
                    a.add_transposed(d, m, c);
                    a.add_transposed(m, d, c);
                }
            }
            r[m] += g;
        }
        if tangent {
            Ok((r, Some(a)))
        } else {
            self.recycle(a);
            Ok((r, None))
        }
    }

    /// A zeroed matrix of the tangent's pattern.
    fn buffer(&self) -> Csc {
        let kept = self.pool.lock().ok().and_then(|mut p| p.pop());
        match kept {
            Some(mut c) => {
                c.clear();
                c
            }
            None => self.pattern.clone(),
        }
    }

    /// Give a matrix from [`Problem::assemble`] back for reuse.
    pub fn recycle(&self, c: Csc) {
        if let Ok(mut p) = self.pool.lock() {
            if p.len() < 2 {
                p.push(c);
            }
        }
    }

    fn scaled_norm(&self, r: &[f64]) -> f64 {
        r.iter()
            .zip(&self.scale)
            .map(|(v, s)| (v / s).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    fn factorise(&mut self, a: &Csc, single: bool) -> Result<(), ProblemError> {
        // the symmetric part and the factor go into the memory of the last
        // ones (hundreds of MB on the colon, and fresh memory is slow)
        let mut sym_part = self.sym_part.take().unwrap_or_else(|| a.clone());
        a.symmetric_part_into(&mut sym_part);
        if self.symbolic.is_none() {
            self.symbolic = Some(
                SymbolicLdlt::new(&sym_part).map_err(|e| ProblemError::Linear(e.to_string()))?,
            );
        }
        let sym = self
            .symbolic
            .as_ref()
            .ok_or_else(|| ProblemError::Linear("no analysis".into()))?;
        let big = sym_part
            .diagonal()
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()))
            .max(1e-300);
        // pivots are regularised by magnitude only: with the rigid-mode
        // multipliers the displacement block is singular by design, and
        // forcing its near-zero pivots to their expected sign breaks the
        // factorisation down (measured on the inflated tube)
        let (eps, delta) = (1e-7 * big, 1e-5 * big);
        let f = match (single && !self.double, self.factor.take()) {
            (true, Some(mut f)) => f
                .refactor_single(&sym_part, eps as f32, delta as f32)
                .map(|_| f),
            (true, None) => Ldlt::new_single(sym, &sym_part, eps as f32, delta as f32),
            (false, _) => Ldlt::new(sym, &sym_part, None, 1e-14 * big, 1e-10 * big),
        };
        self.sym_part = Some(sym_part);
        let mut f = f.map_err(|e| ProblemError::Linear(e.to_string()))?;
        f.set_bfloat16(self.bfloat16);
        self.factor = Some(f);
        Ok(())
    }

    /// Read the factors' values in single precision from now on (see
    /// `bfloat16`).
    fn single_values(&mut self) {
        self.bfloat16 = false;
        if let Some(f) = self.factor.as_mut() {
            f.set_bfloat16(false);
        }
    }

    /// Newton's method from `x` under the luminal pressure `p0`.
    /// The Newton correction: GMRES on the tangent `k` for `b` to the
    /// relative tolerance `forcing`, preconditioned by the kept factor (a
    /// new one first when there is none or it went stale). A correction that
    /// took many iterations makes the next one start with a new factor; one
    /// that does not converge is solved again with a fresh factor, in
    /// bfloat16, single and then double precision. The correction and its
    /// GMRES iterations.
    fn correction(
        &mut self,
        k: &Csc,
        b: &[f64],
        forcing: f64,
        o: &Newton,
        rep: &mut NewtonReport,
    ) -> Result<(Vec<f64>, usize), ProblemError> {
        let mut dx = vec![0.0; b.len()];
        let mut fresh = false;
        if self.factor.is_none() || self.stale {
            self.stale = false;
            let t = Instant::now();
            self.factorise(k, o.single_precision)?;
            rep.factorisations += 1;
            rep.seconds_factor += t.elapsed().as_secs_f64();
            fresh = true;
        }
        let iterations = loop {
            let t = Instant::now();
            let f = self
                .factor
                .as_ref()
                .ok_or_else(|| ProblemError::Linear("no factor".into()))?;
            let pre = |r: &[f64], z: &mut [f64]| {
                z.copy_from_slice(r);
                f.solve_in_place(z);
            };
            dx.iter_mut().for_each(|v| *v = 0.0);
            let res = gut_fem::gmres(
                k,
                b,
                &mut dx,
                &pre,
                forcing,
                60,
                3 * o.refactor_above.max(10),
            );
            rep.seconds_solve += t.elapsed().as_secs_f64();
            match res {
                // a converged correction is kept; when it took many
                // iterations, the next one starts with a new factor
                Ok(st) => {
                    if fresh && st.iterations > o.refactor_above {
                        self.single_values();
                    }
                    self.stale = !fresh && st.iterations > o.refactor_above;
                    break st.iterations;
                }
                // a fresh factor read in bfloat16 that does not do: the
                // same factor in single precision, from now on
                Err(_) if fresh && self.bfloat16 => self.single_values(),
                // then in double precision (a stiff, badly shaped cell
                // can leave single precision's pivots too coarse)
                Err(_) if fresh && o.single_precision && !self.double => {
                    self.double = true;
                    let t = Instant::now();
                    self.factorise(k, false)?;
                    rep.factorisations += 1;
                    rep.seconds_factor += t.elapsed().as_secs_f64();
                }
                Err(e) if fresh => return Err(ProblemError::Linear(e.to_string())),
                _ => {
                    let t = Instant::now();
                    self.factorise(k, o.single_precision)?;
                    rep.factorisations += 1;
                    rep.seconds_factor += t.elapsed().as_secs_f64();
                    fresh = true;
                }
            }
        };
        Ok((dx, iterations))
    }

    /// Backtracking along the correction `dx` from `x` on the scaled
    /// residual (`norm` at `x`). The accepted step (its state, residual and
    /// norm), or None; and the last cell that inverted on the way. `trace`
    /// (the correction's GMRES iterations and tolerance) is printed with
    /// each trial under `GUT_NEWTON_TRACE`. With `tangent`, the full step
    /// is assembled with its tangent, returned when that step is accepted
    /// (Newton goes on from it: the residual alone and then both again
    /// would assemble the residual twice).
    #[allow(clippy::type_complexity, clippy::too_many_arguments)]
    fn line_search(
        &self,
        x: &[f64],
        dx: &[f64],
        p0: f64,
        norm: f64,
        o: &Newton,
        rep: &mut NewtonReport,
        trace: (usize, f64),
        tangent: bool,
    ) -> (
        Option<(Vec<f64>, Vec<f64>, f64)>,
        Option<Csc>,
        Option<usize>,
    ) {
        // backtracking on the scaled residual: the first step length with
        // a sufficient decrease; when none has one (a tension-only fibre
        // switching on or off makes the residual kink), the one with the
        // least residual if it is any lower
        let (iterations, forcing) = trace;
        let mut alpha = 1.0;
        let mut accepted = None;
        let mut best: Option<(Vec<f64>, Vec<f64>, f64)> = None;
        let mut inverted = None;
        for _ in 0..10 {
            let trial: Vec<f64> = x.iter().zip(dx).map(|(xi, di)| xi + alpha * di).collect();
            let t = Instant::now();
            // the residual alone, unless Newton is expected to go on from
            // the full step
            let with = tangent && alpha == 1.0;
            let got = self.assemble(&trial, p0, with);
            rep.seconds_assembly += t.elapsed().as_secs_f64();
            if with {
                rep.tangents += 1;
            } else {
                rep.residuals_alone += 1;
            }
            if std::env::var_os("GUT_NEWTON_TRACE").is_some() {
                match &got {
                    Ok((rt, _)) => eprintln!(
                        "newton {}: α {alpha}: {:.3e} → {:.3e} (GMRES {iterations} to {forcing:.1e})",
                        rep.iterations,
                        norm,
                        self.scaled_norm(rt)
                    ),
                    Err(e) => eprintln!("newton {}: α {alpha}: {e}", rep.iterations),
                }
            }
            if let Err(ProblemError::Inverted(c)) = &got {
                inverted = Some(*c);
            }
            if let Ok((rt, k)) = got {
                let nt = self.scaled_norm(&rt);
                if nt.is_finite() && (!o.line_search || nt <= (1.0 - 1e-4 * alpha) * norm) {
                    accepted = Some((trial, rt, nt));
                    if k.is_some() {
                        return (accepted, k, inverted);
                    }
                    break;
                }
                if let Some(k) = k {
                    self.recycle(k);
                }
                if !o.line_search {
                    break;
                }
                if nt.is_finite() && nt < best.as_ref().map_or(norm, |b| b.2) {
                    best = Some((trial, rt, nt));
                }
            }
            alpha *= 0.5;
        }
        (accepted.or(best), None, inverted)
    }

    pub fn solve(
        &mut self,
        x: &mut [f64],
        p0: f64,
        o: &Newton,
    ) -> Result<NewtonReport, ProblemError> {
        let mut rep = NewtonReport::default();
        let t = Instant::now();
        let (mut r, mut a) = self.assemble(x, p0, true)?;
        rep.seconds_assembly += t.elapsed().as_secs_f64();
        rep.tangents += 1;
        let r0 = self.scaled_norm(&r);
        rep.residuals.push(r0);
        let mut norm = r0;
        // the forcing term of the last correction, and the residual before it
        let mut eta: Option<(f64, f64)> = None;
        loop {
            let target = o.atol.max(o.rtol * r0);
            if norm <= target {
                if let Some(k) = a.take() {
                    self.recycle(k);
                }
                self.contraction = rep.residuals.windows(2).map(|w| w[1] / w[0]).collect();
                return Ok(rep);
            }
            if rep.iterations >= o.max_iterations {
                return Err(ProblemError::NoConvergence {
                    iterations: rep.iterations,
                    residual: norm,
                });
            }
            let Some(k) = a.take() else {
                return Err(ProblemError::Linear("no tangent".into()));
            };
            let forcing = forcing_term(o, eta, norm, target);
            let b: Vec<f64> = r.iter().map(|v| -v).collect();
            let (dx, iterations) = self.correction(&k, &b, forcing, o, &mut rep)?;
            rep.krylov.push(iterations);
            self.recycle(k);
            // the full step's tangent with its residual when this is not
            // expected to be the last iteration: the last solve's
            // contraction at this iteration says (Newton goes on after
            // the first by default)
            let expected = self
                .contraction
                .get(rep.iterations)
                .map_or(f64::INFINITY, |q| q * norm);
            let speculate = expected > target && rep.iterations + 1 < o.max_iterations;
            let (accepted, mut k_next, inverted) = self.line_search(
                x,
                &dx,
                p0,
                norm,
                o,
                &mut rep,
                (iterations, forcing),
                speculate,
            );
            rep.iterations += 1;
            // a step that only ever inverts a cell names it
            if let (None, Some(c)) = (&accepted, inverted) {
                return Err(ProblemError::Inverted(c));
            }
            let Some((trial, rt, nt)) = accepted else {
                return Err(ProblemError::NoConvergence {
                    iterations: rep.iterations,
                    residual: norm,
                });
            };
            x.copy_from_slice(&trial);
            r = rt;
            eta = Some((forcing, norm));
            norm = nt;
            rep.residuals.push(norm);
            // the tangent for the next correction (the residual again with
            // it, the same bits), unless this one is the last
            let go_on = norm > o.atol.max(o.rtol * r0) && rep.iterations < o.max_iterations;
            match k_next.take() {
                Some(k) if go_on => a = Some(k),
                Some(k) => self.recycle(k),
                None => {}
            }
            if go_on && a.is_none() {
                let t = Instant::now();
                let (rk, k) = self.assemble(x, p0, true)?;
                rep.seconds_assembly += t.elapsed().as_secs_f64();
                rep.tangents += 1;
                r = rk;
                a = k;
            }
        }
    }

    /// Nodal displacements.
    pub fn displacements(&self, x: &[f64]) -> Vec<Vector3<f64>> {
        (0..self.nodes.len())
            .map(|v| self.space.displacement(x, v))
            .collect()
    }

    /// Nodal pressures.
    pub fn pressures(&self, x: &[f64]) -> Vec<f64> {
        (0..self.nodes.len())
            .map(|v| self.space.pressure(x, v))
            .collect()
    }

    /// Cell `c`'s fibres.
    pub fn fibres(&self, c: usize) -> &Fibres {
        &self.fibres[c]
    }

    /// Cell `c`'s deformation gradient.
    pub fn deformation(&self, x: &[f64], c: usize) -> Matrix3<f64> {
        self.geom[c].deformation(&self.space.gather(x, &self.tets[c], false))
    }

    /// Cell `c`'s Cauchy stress (its mean pressure).
    pub fn cauchy(&self, x: &[f64], c: usize) -> Option<Matrix3<f64>> {
        let f = self.deformation(x, c);
        let p = self.tets[c]
            .iter()
            .map(|&v| self.space.pressure(x, v as usize))
            .sum::<f64>()
            / 4.0;
        // the first Piola–Kirchhoff stress averaged over the cell's points
        let nq = self.gamma_points();
        let mut pk = Matrix3::zeros();
        for fa in &self.fa_inv[c * nq..(c + 1) * nq] {
            pk += stress(&self.materials[c], &self.fibres[c], fa, &f, p, false)?.0;
        }
        Some(cauchy(&(pk / nq as f64), &f))
    }
}

impl From<gut_fem::FemError> for ProblemError {
    fn from(e: gut_fem::FemError) -> ProblemError {
        ProblemError::Linear(e.to_string())
    }
}

fn bbox_size(nodes: &[Point3<f64>]) -> f64 {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in nodes {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    (hi - lo).norm().max(1e-12)
}

type Mode = Box<dyn Fn(&Point3<f64>) -> Vector3<f64>>;

/// The rigid motions a + ω × (x − x̄) that every constraint direction
/// leaves free (u · n = 0 at each constrained node), as an orthonormal set
/// of modes.
fn free_rigid_modes(nodes: &[Point3<f64>], constraints: &[NodeConstraint]) -> Vec<Mode> {
    let n = nodes.len().max(1) as f64;
    let centre: Vector3<f64> = nodes.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let radius = (nodes
        .iter()
        .map(|p| (p.coords - centre).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt()
        .max(1e-12);
    // the six modes, rotations scaled to the size of the body
    let base = |k: usize, p: &Point3<f64>| -> Vector3<f64> {
        let mut e = Vector3::zeros();
        e[k % 3] = 1.0;
        if k < 3 {
            e
        } else {
            e.cross(&(p.coords - centre)) / radius
        }
    };
    let mut c = nalgebra::Matrix6::<f64>::zeros();
    for nc in constraints {
        let p = &nodes[nc.node as usize];
        let v: Vec<f64> = (0..6).map(|k| base(k, p).dot(&nc.normal)).collect();
        for i in 0..6 {
            for j in 0..6 {
                c[(i, j)] += v[i] * v[j];
            }
        }
    }
    let eig = SymmetricEigen::new(c);
    let top = eig
        .eigenvalues
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1.0);
    let mut modes: Vec<Mode> = Vec::new();
    for k in 0..6 {
        if eig.eigenvalues[k].abs() <= 1e-9 * top {
            let w: Vec<f64> = eig.eigenvectors.column(k).iter().copied().collect();
            let centre = centre;
            modes.push(Box::new(move |p: &Point3<f64>| {
                let mut v = Vector3::zeros();
                for (i, wi) in w.iter().enumerate() {
                    let mut e = Vector3::zeros();
                    e[i % 3] = 1.0;
                    v += *wi
                        * if i < 3 {
                            e
                        } else {
                            e.cross(&(p.coords - centre)) / radius
                        };
                }
                v
            }));
        }
    }
    modes
}
