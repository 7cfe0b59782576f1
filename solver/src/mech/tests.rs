//! Whole-problem checks of the mechanics against closed forms.

use super::problem::{GammaAt, Newton, Problem, Setup, Slide};
use super::{Activation, Fibres, Material};
use gut_mesh::msh::TetMesh;
use gut_mesh::samples::{annulus_tets, box_tets};
use nalgebra::{Matrix3, Vector3};

fn faces(m: &TetMesh, tag: u32) -> Vec<[u32; 3]> {
    m.faces
        .iter()
        .zip(&m.face_tags)
        .filter(|(_, t)| t.contains(&tag))
        .map(|(f, _)| *f)
        .collect()
}

/// Both ends (tags 4 and 5) sliding on their planes.
fn sliding_ends(m: &TetMesh) -> Vec<Slide> {
    [4, 5]
        .map(|tag| Slide {
            facets: faces(m, tag),
            value: 0.0,
        })
        .to_vec()
}

fn setup<'a>(m: &'a TetMesh, material: Material, fibres: Fibres) -> Setup<'a> {
    let nt = m.tets.len();
    Setup {
        nodes: &m.vertices,
        tets: &m.tets,
        materials: vec![material; nt],
        fibres: vec![fibres; nt],
        contractility: vec![1.0; nt],
        activation: Activation::TABLE_2,
        lumen: Vec::new(),
        springs: Vec::new(),
        slides: Vec::new(),
        stab: 0.1,
        bulk: super::problem::DEFAULT_BULK,
        remove_rigid_modes: None,
    }
}

fn tight() -> Newton {
    Newton {
        atol: 1e-13,
        rtol: 1e-14,
        inner_tol: 1e-12,
        ..Newton::default()
    }
}

fn axes() -> Fibres {
    Fibres::from_frame(Vector3::x(), Vector3::y(), 39.5f64.to_radians())
}

/// A unit cube activated uniformly, with nothing holding it but the
/// removal of its rigid motions, takes the active deformation itself:
/// F = F_a and no stress, p = 2μ.
#[test]
fn free_activation_gives_the_active_deformation_and_no_stress() {
    let m = box_tets([1.0; 3], [3, 3, 3]);
    // fibres along a skew frame, so that F_a is not diagonal
    let l = Vector3::new(1.0, 0.5, 0.2).normalize();
    let c0 = Vector3::new(-0.3, 1.0, 0.1);
    let c = (c0 - l * l.dot(&c0)).normalize();
    let fib = Fibres::from_frame(l, c, 0.6);
    let mut p = Problem::new(setup(&m, Material::HEALTHY, fib)).unwrap();
    assert_eq!(p.space().n_multipliers(), 6);
    let gamma = Activation::TABLE_2.gamma(0.95);
    p.set_gamma(&vec![gamma; m.tets.len()]);
    let mut x = p.initial();
    let rep = p.solve(&mut x, 0.0, &tight()).unwrap();
    assert!(rep.iterations >= 2, "{rep:?}");
    let fa = super::material::active_inverse(gamma, &Activation::TABLE_2, 1.0, &fib)
        .try_inverse()
        .unwrap();
    for c in 0..m.tets.len() {
        let f = p.deformation(&x, c);
        assert!((f - fa).norm() < 1e-10, "cell {c}: {f} vs {fa}");
        let s = p.cauchy(&x, c).unwrap();
        assert!(s.norm() < 1e-10, "cell {c}: σ = {s}");
    }
    for q in p.pressures(&x) {
        assert!((q - 5.0).abs() < 1e-10, "{q}");
    }
}

/// Cauchy stress of Ψ in a homogeneous stretch diag(λ1, λ2, λ3), λ1λ2λ3 = 1,
/// with fibres l = e1, c = e2 and the diagonal families at ±θ from c.
fn analytic_uniaxial(m: &Material, theta: f64, l1: f64) -> (f64, f64) {
    let c = |k1: f64, k2: f64, i4: f64| {
        let e = (i4 - 1.0).max(0.0);
        k1 * e * (k2 * e * e).exp()
    };
    let (s, co) = theta.sin_cos();
    let sigma = |l2: f64| {
        let l3 = 1.0 / (l1 * l2);
        let p = 2.0 * m.mu * l3 * l3; // σ33 = 0: no family has an e3 part
        let cl = c(m.k1_l, m.k2_l, l1 * l1);
        let cc = c(m.k1_c, m.k2_c, l2 * l2);
        let cd = c(m.k1_d, m.k2_d, co * co * l2 * l2 + s * s * l1 * l1);
        let s11 = 2.0 * m.mu * l1 * l1 + cl * l1 * l1 + 2.0 * cd * s * s * l1 * l1 - p;
        let s22 = 2.0 * m.mu * l2 * l2 + cc * l2 * l2 + 2.0 * cd * co * co * l2 * l2 - p;
        (s11, s22)
    };
    // σ22(λ2) = 0 by bisection
    let (mut lo, mut hi) = (0.2, 1.5);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if sigma(mid).1 > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let l2 = 0.5 * (lo + hi);
    (l2, sigma(l2).0)
}

/// A fibre-reinforced block stretched along its longitudinal fibres, free
/// to contract sideways (symmetry planes x = 0, y = 0, z = 0), matches the
/// analytic stress of Ψ.
#[test]
fn a_fibre_reinforced_block_in_uniaxial_stretch_matches_the_analytic_stress() {
    let m = box_tets([1.0, 0.8, 0.6], [3, 2, 2]);
    let theta = 39.5f64.to_radians();
    let mut s = setup(&m, Material::HEALTHY, axes());
    let l1 = 1.3;
    s.slides = vec![
        Slide {
            facets: faces(&m, 1),
            value: 0.0,
        },
        Slide {
            facets: faces(&m, 3),
            value: 0.0,
        },
        Slide {
            facets: faces(&m, 5),
            value: 0.0,
        },
        Slide {
            facets: faces(&m, 2),
            value: (l1 - 1.0) * 1.0,
        },
    ];
    let mut p = Problem::new(s).unwrap();
    assert_eq!(
        p.space().n_multipliers(),
        0,
        "the planes hold every rigid motion"
    );
    let mut x = p.initial();
    p.solve(&mut x, 0.0, &tight()).unwrap();
    let (l2, s11) = analytic_uniaxial(&Material::HEALTHY, theta, l1);
    assert!(s11 > 10.0, "the fibres carry load: {s11}");
    for c in 0..m.tets.len() {
        let f = p.deformation(&x, c);
        let want = Matrix3::from_diagonal(&Vector3::new(l1, l2, 1.0 / (l1 * l2)));
        assert!((f - want).norm() < 1e-9, "cell {c}: {f} vs {want}");
        let sig = p.cauchy(&x, c).unwrap();
        assert!(
            (sig[(0, 0)] - s11).abs() < 1e-8 * s11,
            "σ11 {} vs {s11}",
            sig[(0, 0)]
        );
        let rest = sig - Matrix3::from_diagonal(&Vector3::new(sig[(0, 0)], 0.0, 0.0));
        assert!(rest.norm() < 1e-8 * s11, "{sig}");
    }
}

/// Inner pressure of an incompressible neo-Hookean tube in plane strain
/// whose inner radius went from `ri` to `a` (outer from `ro`):
/// P = 2μ [ln(B/A) − ln(b/a) + (c/2)(1/a² − 1/b²)], c = a² − A², b² = B² + c.
fn tube_pressure(mu: f64, ri: f64, ro: f64, a: f64) -> f64 {
    let c = a * a - ri * ri;
    let b = (ro * ro + c).sqrt();
    2.0 * mu * ((ro / ri).ln() - (b / a).ln() + 0.5 * c * (1.0 / (a * a) - 1.0 / (b * b)))
}

/// The inner radius the closed form gives at pressure `p`.
fn tube_radius(mu: f64, ri: f64, ro: f64, p: f64) -> f64 {
    let (mut lo, mut hi) = (ri, 3.0 * ri);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if tube_pressure(mu, ri, ro, mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Inflate a thick-walled tube (plane strain: its ends slide on their
/// planes) and measure the relative error of its inner radius.
fn inflate(nr: usize, nt: usize, p0: f64) -> (f64, usize) {
    inflate_with(nr, nt, p0, None)
}

/// The mean distance from the z axis of the nodes `nodes` of `m` moved by
/// `u`.
fn mean_radius(m: &TetMesh, u: &[Vector3<f64>], nodes: &[usize]) -> f64 {
    nodes
        .iter()
        .map(|&v| (m.vertices[v].coords + u[v]).xy().norm())
        .sum::<f64>()
        / nodes.len() as f64
}

fn inflate_with(nr: usize, nt: usize, p0: f64, bulk: Option<f64>) -> (f64, usize) {
    let (ri, ro, mu) = (1.0, 1.5, 1.0);
    let m = annulus_tets(ri, ro, 0.4, nr, nt, 1);
    let mut s = setup(&m, Material::neo_hookean(mu), axes());
    if let Some(b) = bulk {
        s.bulk = b;
    }
    s.lumen = faces(&m, 2);
    s.slides = sliding_ends(&m);
    let mut p = Problem::new(s).unwrap();
    // two translations across the axis and the rotation about it
    assert_eq!(p.space().n_multipliers(), 3);
    let mut x = p.initial();
    let steps = 4;
    let mut newton = 0;
    for k in 1..=steps {
        let rep = p
            .solve(&mut x, p0 * k as f64 / steps as f64, &Newton::default())
            .unwrap();
        newton += rep.iterations;
    }
    let u = p.displacements(&x);
    let lumen: Vec<usize> = (0..m.vertices.len())
        .filter(|&v| ((m.vertices[v].x.hypot(m.vertices[v].y)) - ri).abs() < 1e-9)
        .collect();
    let a = mean_radius(&m, &u, &lumen);
    let want = tube_radius(mu, ri, ro, p0);
    assert!(
        want > 1.2 * ri && want < 2.0 * ri,
        "a large deformation: {want}"
    );
    (((a - want) / (want - ri)).abs(), newton)
}

/// A thick tube inflated between sliding ends whose faces are warped
/// (each end node moved along the axis by up to a tenth of the tube's
/// length, as a segmentation's cut leaves an end): the ends slide in their
/// mean planes, so the tube inflates as one with flat ends (its inner
/// radius at mid-length within 0.1 % of the radial displacement). Where
/// each end node slid in the plane of its own triangles, the nodes were
/// held against each other in different directions: the inner radius came
/// out 56 % of the radial displacement short of the flat-ended tube's, and
/// J spread to 0.92–1.11 (0.98–1.02 with flat ends).
#[test]
fn warped_ends_slide_in_their_planes() {
    let (ri, ro, len, p0) = (1.0, 1.5, 0.8, 0.4);
    let run = |warp: f64| {
        let mut m = annulus_tets(ri, ro, len, 4, 48, 4);
        for (v, x) in m.vertices.iter_mut().enumerate() {
            if x.z.abs() < 1e-9 || (x.z - len).abs() < 1e-9 {
                // a fixed pseudo-random offset per node, within ±warp
                let h = ((v as f64 * 12.9898).sin() * 43_758.545_3).fract();
                x.z += warp * h;
            }
        }
        let mut s = setup(&m, Material::neo_hookean(1.0), axes());
        s.lumen = faces(&m, 2);
        // the two ends' mean planes are not quite parallel: soft springs on
        // the serosa hold the tube, as the mesentery does a case
        s.springs = faces(&m, 3).into_iter().map(|f| (f, 0.02)).collect();
        s.slides = sliding_ends(&m);
        let mut p = Problem::new(s).unwrap();
        let mut x = p.initial();
        for k in 1..=4 {
            p.solve(&mut x, p0 * k as f64 / 4.0, &Newton::default())
                .unwrap();
        }
        let u = p.displacements(&x);
        let mid: Vec<usize> = (0..m.vertices.len())
            .filter(|&v| {
                let q = m.vertices[v];
                (q.x.hypot(q.y) - ri).abs() < 1e-9 && (q.z - 0.5 * len).abs() < 1e-9
            })
            .collect();
        let a = mean_radius(&m, &u, &mid);
        let js: Vec<f64> = (0..p.n_cells())
            .map(|c| p.deformation(&x, c).determinant())
            .collect();
        let lo = js.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = js.iter().copied().fold(0.0, f64::max);
        (a, lo, hi)
    };
    let (flat, flat_lo, flat_hi) = run(0.0);
    let (warped, lo, hi) = run(0.08);
    let off = (warped - flat).abs() / (flat - ri);
    assert!(
        off < 0.01,
        "inner radius {warped:.4} against {flat:.4}: {off:.4}"
    );
    assert!(
        lo > flat_lo - 0.1 && hi < flat_hi + 0.1,
        "J {lo:.3}–{hi:.3} against {flat_lo:.3}–{flat_hi:.3} with flat ends"
    );
}

/// The wall's median thickness is taken over its surface, not over its
/// cells: a wall 1 cm thick over 10 cm² and 0.1 cm thick over 3 cm², its
/// thin part meshed in 30 cells (as narrowing the columns meshes it) and
/// its thick part in 10, has the median 1 cm (over the cells, 0.1).
#[test]
fn the_walls_median_thickness_does_not_follow_the_mesh() {
    let mut thickness = vec![Some(1.0); 10];
    let mut volumes = vec![1.0; 10];
    thickness.extend(vec![Some(0.1); 30]);
    volumes.extend(vec![0.01; 30]);
    thickness.push(None);
    volumes.push(5.0);
    assert_eq!(super::case::surface_median(&thickness, &volumes), Some(1.0));
    // the same cells, the thin part over more of the surface
    let volumes: Vec<f64> = volumes
        .iter()
        .zip(&thickness)
        .map(|(v, t)| if *t == Some(0.1) { 0.05 } else { *v })
        .collect();
    assert_eq!(super::case::surface_median(&thickness, &volumes), Some(0.1));
    assert_eq!(super::case::surface_median(&[None], &[1.0]), None);
}

/// Newton assembles each trial state once: the full step with its tangent
/// where it is expected to go on from there (the last solve's contraction
/// says), the residual alone where it is expected to stop. Assembling the
/// residual alone and then both again costs two assemblies per iteration;
/// here an iteration costs one, and a solve at most one more for a wrong
/// guess.
#[test]
fn newton_assembles_each_trial_state_once() {
    let m = annulus_tets(1.0, 1.5, 0.4, 2, 24, 1);
    let mut s = setup(&m, Material::neo_hookean(1.0), axes());
    s.lumen = faces(&m, 2);
    s.slides = sliding_ends(&m);
    let mut p = Problem::new(s).unwrap();
    let mut x = p.initial();
    let (mut iterations, mut assemblies, mut alone) = (0, 0, 0);
    for k in 1..=6 {
        let rep = p
            .solve(&mut x, 0.4 * k as f64 / 6.0, &Newton::default())
            .unwrap();
        assert!(rep.iterations >= 3, "{rep:?}");
        iterations += rep.iterations;
        assemblies += rep.tangents + rep.residuals_alone;
        alone += rep.residuals_alone;
        // every correction had a tangent; one residual for the start
        assert!(rep.tangents >= rep.iterations, "{rep:?}");
    }
    assert!(
        assemblies <= iterations + 2 * 6,
        "{assemblies} assemblies for {iterations} iterations in 6 solves"
    );
    // the last trial of a solve is expected to be its last
    assert!(alone >= 3, "{alone} residuals alone");
}

/// Measured (stab 0.1): the error in the inner radius's displacement is
/// 14.5 %, 3.7 %, 0.89 % and 0.20 % on (nr, nθ) = (1, 12), (2, 24), (4, 48),
/// (8, 96) without the cells' volumetric penalty: second order. Smaller
/// stabilisation (0.01, 0.001) gives the same on the fine mesh and worse on
/// the coarse ones. The penalty stiffens the coarse meshes and keeps the
/// order: at its default (κ = 30 μ) 28 %, 11.7 %, 3.7 %, 0.98 % (3 μ:
/// 17.8 %, 4.9 %, 1.2 %, 0.30 %; 10 μ: 22.5 %, 7.2 %, 1.9 %, 0.49 %;
/// 100 μ: 32 %, 18 %, 7.9 %, 2.4 %).
#[test]
fn an_inflated_thick_tube_follows_the_closed_form_and_converges_under_refinement() {
    // below the limit point 2μ ln(ro/ri) = 0.81 μ, where the tube bursts
    let p0 = 0.4;
    // the mixed P1/P1 form alone
    let (fine, _) = inflate_with(4, 48, p0, Some(0.0));
    assert!(
        fine < 0.01,
        "fine mesh without the penalty: {fine:.4} of the radial displacement"
    );
    // with the penalty, from four cells through the wall to eight (from
    // two to four the order is 1.7: not yet asymptotic)
    let (coarse, _) = inflate(4, 48, p0);
    let (fine, newton) = inflate(8, 96, p0);
    assert!(
        fine < 0.0125,
        "fine mesh: {fine:.4} of the radial displacement"
    );
    let order = (coarse / fine).log2();
    assert!(
        order > 1.8,
        "error {coarse:.4} → {fine:.4}: order {order:.2}"
    );
    assert!(
        newton <= 4 * 8,
        "{newton} Newton iterations for 4 load steps"
    );
}

/// At a small inner pressure the sensors' Lamé reading p_i recovers the
/// applied pressure (the linear-elastic thick cylinder the formula is
/// exact for), and the wall moves outwards.
#[test]
fn the_manometry_of_a_slightly_inflated_tube_reads_the_applied_pressure() {
    let (ri, ro) = (1.0, 1.5);
    let m = annulus_tets(ri, ro, 0.4, 6, 48, 1);
    let mut s = setup(&m, Material::neo_hookean(1.0), axes());
    // the tube's own frame: longitudinal z, circumferential θ
    s.fibres = m
        .tets
        .iter()
        .map(|t| {
            let c: Vector3<f64> = t
                .iter()
                .map(|&v| m.vertices[v as usize].coords)
                .sum::<Vector3<f64>>()
                / 4.0;
            let hoop = Vector3::new(-c.y, c.x, 0.0).normalize();
            Fibres::from_frame(Vector3::z(), hoop, 0.5)
        })
        .collect();
    s.lumen = faces(&m, 2);
    s.slides = sliding_ends(&m);
    let mut p = Problem::new(s).unwrap();
    let mut x = p.initial();
    let p0 = 0.01;
    p.solve(&mut x, p0, &tight()).unwrap();
    let r: Vec<f64> = m.vertices.iter().map(|v| v.x.hypot(v.y)).collect();
    let probes: Vec<usize> = (0..m.vertices.len())
        .filter(|&v| (r[v] - ri).abs() < 1e-9 && m.vertices[v].z == 0.0)
        .step_by(6)
        .collect();
    let sensors = super::manometry::sensors(
        &m.vertices,
        &m.tets,
        &r,
        &faces(&m, 2),
        &faces(&m, 3),
        &probes,
    );
    assert_eq!(sensors.len(), 8);
    for s in &sensors {
        assert!((s.r_out - ro).abs() < 1e-9, "{s:?}");
        let radial = m.vertices[s.node].coords.xy().normalize();
        assert!((s.radial.xy() - radial).norm() < 0.05, "{s:?}");
        let got = super::manometry::read(&p, &x, s);
        assert!(got.u_r > 0.0, "{got:?}");
        assert!((got.p_i - p0).abs() < 0.1 * p0, "p_i {} vs {p0}", got.p_i);
        // p ≈ 2μ at rest, lowered by the mean stress
        assert!((got.p - 2.0).abs() < 0.05, "{got:?}");
    }
}

/// The assembled tangent is the derivative of the assembled residual:
/// K d against central differences of R along d, on a tube with every
/// term at once (skew fibres, activation varying by cell, the follower
/// pressure, the serosa's springs, sliding ends and the rigid-mode
/// multipliers), at a state away from the reference (displacements and
/// pressures not small). The element checks do not see the scatter, the
/// eliminated constraints or the transposed storage of the nonsymmetric
/// part: this does.
#[test]
fn the_assembled_tangent_is_the_derivative_of_the_assembled_residual() {
    tangent_against_differences(GammaAt::Cells);
}

/// The same with γ at the four points of each cell, varying between them.
#[test]
fn the_tangent_with_activation_at_the_points_is_the_derivative_of_the_residual() {
    tangent_against_differences(GammaAt::Points);
}

fn tangent_against_differences(at: GammaAt) {
    let m = annulus_tets(1.0, 1.4, 0.6, 2, 12, 3);
    let l = Vector3::new(0.2, 0.3, 1.0).normalize();
    let c0 = Vector3::new(1.0, 0.0, 0.0);
    let c = (c0 - l * l.dot(&c0)).normalize();
    let mut s = setup(&m, Material::HEALTHY, Fibres::from_frame(l, c, 0.6));
    s.lumen = faces(&m, 2);
    s.springs = faces(&m, 3).into_iter().map(|f| (f, 0.7)).collect();
    s.slides = vec![
        Slide {
            facets: faces(&m, 4),
            value: 0.0,
        },
        Slide {
            facets: faces(&m, 5),
            value: 0.01,
        },
    ];
    s.remove_rigid_modes = Some(true);
    let mut p = Problem::new(s).unwrap();
    p.set_gamma_at(at);
    let gamma: Vec<f64> = (0..p.n_cells() * p.gamma_points())
        .map(|c| 0.1 * (1.0 + (c as f64 * 0.37).sin()))
        .collect();
    p.set_gamma(&gamma);
    let n = p.space().len();
    // a state with O(0.05) displacements and pressures near 2μ
    let x: Vec<f64> = (0..n)
        .map(|i| 0.05 * ((i as f64 * 1.618).sin() + 0.3 * (i as f64 * 0.211).cos()))
        .collect();
    let mut x = x;
    let x0 = p.initial();
    for (xi, x0i) in x.iter_mut().zip(&x0) {
        *xi += x0i;
    }
    let d: Vec<f64> = (0..n).map(|i| (i as f64 * 2.399).cos()).collect();
    let p0 = 0.3;
    let (_, k) = p.assemble(&x, p0, true).unwrap();
    let k = k.unwrap();
    let mut kd = vec![0.0; n];
    k.mul_vec(&d, &mut kd);
    let eps = 1e-6;
    let at = |s: f64| -> Vec<f64> {
        let y: Vec<f64> = x.iter().zip(&d).map(|(a, b)| a + s * b).collect();
        p.assemble(&y, p0, false).unwrap().0
    };
    let (rp, rm) = (at(eps), at(-eps));
    let fd: Vec<f64> = rp
        .iter()
        .zip(&rm)
        .map(|(a, b)| (a - b) / (2.0 * eps))
        .collect();
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    let diff: Vec<f64> = kd.iter().zip(&fd).map(|(a, b)| a - b).collect();
    let rel = norm(&diff) / norm(&fd);
    assert!(norm(&fd) > 1e-3, "the residual moves along d");
    assert!(rel < 1e-6, "‖K d − FD‖ / ‖FD‖ = {rel:.3e}");
}

/// γ at the points: a potential constant over a cell gives every point
/// that cell's γ, the residual of the per-cell activation exactly; a
/// potential that varies gives the points different γ, a different
/// residual, and their mean is not the cells' mean of nodal γ (γ is
/// nonlinear in u_s).
#[test]
fn activation_at_the_points_agrees_with_the_cells_where_the_potential_is_flat() {
    let m = annulus_tets(1.0, 1.4, 0.6, 2, 12, 3);
    let s = setup(&m, Material::HEALTHY, axes());
    let mut cells = Problem::new(s.clone()).unwrap();
    let mut points = Problem::new(s).unwrap();
    points.set_gamma_at(GammaAt::Points);
    assert_eq!(points.gamma_points(), 4);
    let flat = vec![0.9; m.vertices.len()];
    let (gc, gp) = (cells.gamma_of(&flat), points.gamma_of(&flat));
    assert_eq!(gp.len(), 4 * gc.len());
    assert!(gp.iter().all(|&g| (g - gc[0]).abs() < 1e-12 && g > 0.0));
    cells.set_gamma(&gc);
    points.set_gamma(&gp);
    let x: Vec<f64> = cells
        .initial()
        .iter()
        .enumerate()
        .map(|(i, x0)| x0 + 0.02 * (i as f64 * 1.3).sin())
        .collect();
    let (rc, _) = cells.assemble(&x, 0.2, false).unwrap();
    let (rp, _) = points.assemble(&x, 0.2, false).unwrap();
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    let d: Vec<f64> = rc.iter().zip(&rp).map(|(a, b)| a - b).collect();
    assert!(norm(&d) < 1e-12 * norm(&rc), "{}", norm(&d));
    // a potential that rises along z through the threshold
    let ramp: Vec<f64> = m.vertices.iter().map(|v| 0.4 + 0.5 * v.z / 0.6).collect();
    let (gc, gp) = (cells.gamma_of(&ramp), points.gamma_of(&ramp));
    let spread = gp
        .chunks(4)
        .map(|c| {
            c.iter().cloned().fold(f64::MIN, f64::max) - c.iter().cloned().fold(f64::MAX, f64::min)
        })
        .fold(0.0, f64::max);
    assert!(spread > 1e-3, "the points of a cell differ: {spread}");
    let means = points.cell_mean(&gp);
    let differs = means
        .iter()
        .zip(&gc)
        .filter(|(a, b)| (*a - *b).abs() > 1e-6)
        .count();
    assert!(differs > 0);
    cells.set_gamma(&gc);
    points.set_gamma(&gp);
    let (rc, _) = cells.assemble(&x, 0.2, false).unwrap();
    let (rp, _) = points.assemble(&x, 0.2, false).unwrap();
    let d: Vec<f64> = rc.iter().zip(&rp).map(|(a, b)| a - b).collect();
    assert!(norm(&d) > 1e-8 * norm(&rc));
}

/// A real layered wall (tests/data/mech), inflated to 1 kPa. Its ends are
/// not quite planar: where each end node slid in the plane of its own
/// triangles, the end ring's nodes were held against each other, and a
/// cell beside it collapsed (J 0.0002 at 0.7 kPa with P1/P1 alone, where
/// Newton stopped; J 0.64 at least with the cells' volumetric penalty).
/// With the ends sliding in their mean planes both reach 1 kPa; the
/// nodal pressures alone hold the volume only on average over their
/// patches (J 0.56 at least, 0.91–1.10 at the 1st–99th percentiles), and
/// the cells' own penalty narrows that (J 0.82 at least, 0.96–1.04).
#[test]
fn a_real_wall_inflates_to_1_kpa_without_a_cell_collapsing() {
    let text = include_str!("../../../tests/data/mech/duodenum_ascending_00080_wall.msh");
    let m = gut_mesh::msh::parse(text).unwrap();
    let inflate = |bulk: f64| {
        let mut s = setup(&m, Material::HEALTHY, axes());
        s.bulk = bulk;
        s.lumen = faces(&m, 2);
        s.springs = faces(&m, 3).into_iter().map(|f| (f, 0.4)).collect();
        s.slides = sliding_ends(&m);
        let mut p = Problem::new(s).unwrap();
        let mut x = p.initial();
        let mut reached = 0.0;
        for k in 1..=10 {
            let p0 = k as f64 / 10.0;
            if p.solve(&mut x, p0, &Newton::default()).is_err() {
                break;
            }
            reached = p0;
        }
        let mut js: Vec<f64> = (0..p.n_cells())
            .map(|c| p.deformation(&x, c).determinant())
            .collect();
        js.sort_by(f64::total_cmp);
        let at = |q: f64| js[((js.len() - 1) as f64 * q).round() as usize];
        (reached, at(0.01), at(0.99), js[0])
    };
    let (alone, a1, a99, a_min) = inflate(0.0);
    let (reached, j1, j99, j_min) = inflate(super::problem::DEFAULT_BULK);
    assert_eq!((alone, reached), (1.0, 1.0));
    assert!(
        j1 > 0.9 && j99 < 1.1,
        "J 1st–99th percentiles {j1:.3}–{j99:.3}"
    );
    assert!(j_min > 0.75, "a cell near collapse: J {j_min:.3}");
    assert!(
        a_min < j_min - 0.1 && a99 - a1 > j99 - j1,
        "P1/P1 alone: J {a_min:.3} at least, {a1:.3}–{a99:.3}; with the penalty {j_min:.3}, {j1:.3}–{j99:.3}"
    );
}

/// A tube whose wall is thinned to a fifth over one sector, inflated a
/// little: as built, the thin sector carries the ring's hoop tension in a
/// fifth of the wall, stretches five times as much as the rest and bulges
/// out twice as far. With the membrane equivalent
/// (`case::membrane_equivalent`: μ five times there) it bulges out less
/// than one and a half times as far (its mid-surface lies nearer the
/// lumen, so the ring still bends there).
#[test]
fn a_thinned_sector_with_the_membrane_equivalent_bulges_less() {
    let (ri, ro) = (1.0, 1.5);
    let mut m = annulus_tets(ri, ro, 0.4, 2, 48, 1);
    let in_sector = |th: f64| th.abs() < 0.45;
    for q in &mut m.vertices {
        let (r, th) = (q.x.hypot(q.y), q.y.atan2(q.x));
        if in_sector(th) {
            let r2 = ri + 0.2 * (r - ri);
            q.x *= r2 / r;
            q.y *= r2 / r;
        }
    }
    let centre = |c: usize| -> Vector3<f64> {
        m.tets[c]
            .iter()
            .map(|&v| m.vertices[v as usize].coords)
            .sum::<Vector3<f64>>()
            / 4.0
    };
    // each cell's wall thickness, from where it stands
    let thickness: Vec<Option<f64>> = (0..m.tets.len())
        .map(|c| {
            let x = centre(c);
            Some(if in_sector(x.y.atan2(x.x)) {
                0.2 * (ro - ri)
            } else {
                ro - ri
            })
        })
        .collect();
    // the sector's mean hoop strain and radial displacement of the lumen,
    // each over that of the wall opposite
    let inflate = |membrane: bool| {
        let mut s = setup(&m, Material::neo_hookean(1.0), axes());
        if membrane {
            let volumes: Vec<f64> = m
                .tets
                .iter()
                .map(|t| gut_mesh::msh::signed_volume(&t.map(|v| m.vertices[v as usize])))
                .collect();
            let median = super::case::surface_median(&thickness, &volumes).unwrap();
            let rep = super::case::membrane_equivalent(&mut s.materials, &thickness, median);
            assert!(
                rep.cells > 0 && (rep.max_factor - 5.0).abs() < 1e-9,
                "{rep:?}"
            );
            assert!((rep.median_cm - (ro - ri)).abs() < 1e-12, "{rep:?}");
        }
        s.lumen = faces(&m, 2);
        s.slides = sliding_ends(&m);
        let mut p = Problem::new(s).unwrap();
        let mut x = p.initial();
        p.solve(&mut x, 0.02, &tight()).unwrap();
        let mean = |v: &[(f64, f64)], sector: bool| {
            let w: Vec<f64> = v
                .iter()
                .filter(|(th, _)| {
                    if sector {
                        th.abs() < 0.3
                    } else {
                        th.abs() > 1.5
                    }
                })
                .map(|p| p.1)
                .collect();
            w.iter().sum::<f64>() / w.len() as f64
        };
        let hoop: Vec<(f64, f64)> = (0..m.tets.len())
            .map(|c| {
                let x0 = centre(c);
                let th = x0.y.atan2(x0.x);
                let e = Vector3::new(-th.sin(), th.cos(), 0.0);
                (th, (p.deformation(&x, c) * e).norm() - 1.0)
            })
            .collect();
        let u = p.displacements(&x);
        let radial: Vec<(f64, f64)> = m
            .vertices
            .iter()
            .enumerate()
            .filter(|(_, q)| (q.x.hypot(q.y) - ri).abs() < 1e-9)
            .map(|(v, q)| (q.y.atan2(q.x), u[v].xy().dot(&q.coords.xy().normalize())))
            .collect();
        (
            mean(&hoop, true) / mean(&hoop, false),
            mean(&radial, true) / mean(&radial, false),
        )
    };
    let (hoop, bulge) = inflate(false);
    assert!(
        hoop > 4.0 && bulge > 1.7,
        "as built: hoop ×{hoop:.2}, bulge ×{bulge:.2}"
    );
    let (hoop, bulge) = inflate(true);
    assert!(
        hoop < 1.0 && bulge < 1.5,
        "membrane: hoop ×{hoop:.2}, bulge ×{bulge:.2}"
    );
}
