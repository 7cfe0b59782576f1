//! centreline, coordinates and probes.
//!
//! - **centreline**: the longitudinal harmonic field ζ_z (0 on the inlet, 1
//!   on the outlet, no flux elsewhere) is solved on the wall; its level
//!   sets cut the lumen in cross-sections. Each section's centroid, moved
//!   within the section's plane to the centre of the largest inscribed
//!   sphere (gradient ascent of the distance to the lumen), is a
//!   centreline point; the end rings' centres close it. The points are
//!   smoothed (Taubin, ends fixed), resampled at uniform arc length, and
//!   differentiated by local cubic fits for tangent, curvature and torsion;
//!   a rotation-minimising frame (double reflection) is carried along from
//!   a reference direction at the inlet.
//! - **coordinates**: a node's s is the arc length of its own level set
//!   (ζ_z → s through the sections), never a nearest-point projection, so
//!   the limbs of a U-loop cannot swap; r and θ are measured in the plane
//!   normal to the centreline at s, θ from the frame's normal. ζ_r (0 on
//!   the lumen, 1 on the serosa) is solved alongside.
//! - **probes**: manometry sensors on the lumen at given s and θ, where a
//!   ray from the centreline in that direction meets the lumen.

use crate::curve;
use crate::fem::{solve_dirichlet_or_direct, FemError, SolveStats, Solver, P1};
use crate::msh::TetMesh;
use nalgebra::{Point3, Vector3};
use parry3d_f64::math::{Point as PPoint, Vector as PVector};
use parry3d_f64::query::{PointQuery, Ray, RayCast};
use serde::Serialize;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CentrelineError {
    #[error("the mesh has no `{0}` boundary group")]
    MissingGroup(&'static str),
    #[error("solving for ζ failed: {0}")]
    Solve(#[from] FemError),
    #[error(
        "the cross-section at ζ = {zeta:.3} has no lumen: the tube is not one passage from inlet to outlet"
    )]
    NoSection { zeta: f64 },
    #[error("bad parameter `{name}`: {why}")]
    BadParameter { name: &'static str, why: String },
    #[error("probe {id} at s = {s:.2} cm is beyond the centreline's {length:.2} cm; use fewer probes, a smaller spacing or start")]
    ProbeBeyondEnd { id: usize, s: f64, length: f64 },
    /// The opened surface's boundary is not two end rings.
    #[error("the opened surface has {0} boundary loops, not two end rings")]
    NotTwoRings(usize),
    #[error("the inlet and outlet centres fall on one ring")]
    OneRing,
    /// A centreline shorter than the tube is wide: a ring or a valve's
    /// rim, or a case whose ends removed most of it.
    #[error(
        "the tube's centreline is {length:.2} cm long, shorter than its median radius {radius:.2} cm: \
         the surface is no tube segment (a valve, a ring or a stub), or its ends removed most of it \
         (see open's notes); give a segment of tube with two ends"
    )]
    NotATube { length: f64, radius: f64 },
}

gut_mesh::choice! {
    /// `centreline.zeta`: which harmonic field ζ_z is.
    pub enum ZetaFrom {
        /// The lumen's own harmonic field, extended through the wall.
        Lumen = "lumen",
        /// One solve over the wall.
        Wall = "wall",
    }
}

/// `[centreline]` as a case gives it: the stage's own keys (θ = 0 is
/// `[coordinates]`' `theta_zero`; the solver is the stage's choice).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CentrelineSection {
    /// Spacing of the output points, cm.
    pub spacing: f64,
    /// Taubin passes over the section centres.
    pub smoothing: usize,
    pub zeta: ZetaFrom,
}

/// ζ_z on the wall `m`: the lumen's own harmonic field extended through
/// the wall, or one solve over the wall from `inlet` to `outlet`.
pub fn longitudinal_field(
    m: &TetMesh,
    p1: &P1,
    from: ZetaFrom,
    solver: Solver,
) -> Result<(Vec<f64>, SolveStats), CentrelineError> {
    match from {
        ZetaFrom::Lumen => harmonic_from_lumen(m, p1, solver),
        ZetaFrom::Wall => harmonic(m, p1, "inlet", "outlet", solver),
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct CentrelineParams {
    /// Spacing of the output points, cm.
    pub spacing: f64,
    /// Taubin passes over the section centres.
    pub smoothing: usize,
    /// Reference direction for θ = 0 at the inlet (projected normal to the
    /// tangent there), carried along by the rotation-minimising frame.
    pub theta_zero: [f64; 3],
    pub solver: Solver,
}

impl Default for CentrelineParams {
    fn default() -> Self {
        CentrelineParams {
            spacing: 0.1,
            smoothing: 10,
            theta_zero: [0.0, 0.0, 1.0],
            solver: default_solver(),
        }
    }
}

/// Jacobi CG to a tight tolerance: faster than Cholesky from 200 k tets on
/// (see `cargo bench --bench fem`).
pub fn default_solver() -> Solver {
    Solver::Cg {
        tolerance: 1e-10,
        max_iterations: 50_000,
    }
}

pub use gut_mesh::curve::Curve;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CentrelineReport {
    pub length_cm: f64,
    pub points: usize,
    pub sections: usize,
    pub mean_radius_cm: f64,
    pub min_radius_cm: f64,
    pub max_radius_cm: f64,
    pub max_curvature_per_cm: f64,
    /// Largest move from a section's centroid to its inscribed-sphere
    /// centre (haustra pull centroids off the axis).
    pub max_centroid_shift_cm: f64,
    pub zeta_solve: SolveStats,
}

/// Faces of a named boundary group.
fn group_faces(m: &TetMesh, name: &'static str) -> Result<Vec<[u32; 3]>, CentrelineError> {
    let tag = m
        .surface_tag(name)
        .ok_or(CentrelineError::MissingGroup(name))?;
    let f: Vec<[u32; 3]> = m
        .faces
        .iter()
        .zip(&m.face_tags)
        .filter(|(_, t)| t.contains(&tag))
        .map(|(f, _)| *f)
        .collect();
    if f.is_empty() {
        return Err(CentrelineError::MissingGroup(name));
    }
    Ok(f)
}

/// Solve the Laplace problem with value 0 on group `zero` and 1 on `one`.
pub fn harmonic(
    m: &TetMesh,
    p1: &P1,
    zero: &'static str,
    one: &'static str,
    solver: Solver,
) -> Result<(Vec<f64>, SolveStats), CentrelineError> {
    group_faces(m, zero)?;
    group_faces(m, one)?;
    let bc = m.dirichlet_0_1(zero, one);
    let k = p1.stiffness(None);
    // CG that stalls on a badly shaped mesh falls back to the direct solve
    Ok(solve_dirichlet_or_direct(&k, None, &bc, solver)?)
}

/// ζ_z whose lumen values are the lumen surface's own harmonic field: a
/// Laplace–Beltrami solve on the lumen (0 on the inlet ring, 1 on the
/// outlet ring), extended through the wall by a Laplace solve with those
/// values, and 0/1 on the end annuli, as Dirichlet data (the serosa is
/// free). Where the wall is far from uniform (folds of the lumen filled
/// with wall, a serosa that does not follow the lumen's pouches), the wall
/// solve alone bends the lumen's level sets into the thick parts; this way
/// the sections the centreline is built from depend on the lumen only, and
/// every node still gets a ζ_z consistent with them.
pub fn harmonic_from_lumen(
    m: &TetMesh,
    p1: &P1,
    solver: Solver,
) -> Result<(Vec<f64>, SolveStats), CentrelineError> {
    let view = LumenView::of_wall(m)?;
    let mut local = vec![u32::MAX; m.vertices.len()];
    let mut nodes: Vec<u32> = Vec::new();
    for t in &view.lumen {
        for &v in t {
            if local[v as usize] == u32::MAX {
                local[v as usize] = nodes.len() as u32;
                nodes.push(v);
            }
        }
    }
    let pts: Vec<Point3<f64>> = nodes.iter().map(|&v| m.vertices[v as usize]).collect();
    let tris: Vec<[u32; 3]> = view
        .lumen
        .iter()
        .map(|t| t.map(|v| local[v as usize]))
        .collect();
    let ks = crate::fem::surface_stiffness(&pts, &tris);
    let ring_bc: Vec<(u32, f64)> = view
        .inlet_ring
        .iter()
        .map(|&v| (local[v as usize], 0.0))
        .chain(view.outlet_ring.iter().map(|&v| (local[v as usize], 1.0)))
        .collect();
    let solve =
        |k: &crate::fem::Csc, bc: &[(u32, f64)]| solve_dirichlet_or_direct(k, None, bc, solver);
    let (zs, _) = solve(&ks, &ring_bc)?;
    let mut bc = m.dirichlet_0_1("inlet", "outlet");
    let mut fixed = vec![false; m.vertices.len()];
    for &(v, _) in &bc {
        fixed[v as usize] = true;
    }
    for (i, &v) in nodes.iter().enumerate() {
        if !fixed[v as usize] {
            bc.push((v, zs[i].clamp(0.0, 1.0)));
        }
    }
    let k = p1.stiffness(None);
    Ok(solve(&k, &bc)?)
}

/// The centreline of an opened lumen surface alone, with no wall (the
/// midline stage): ζ_z is the Laplace–Beltrami harmonic on the lumen
/// (cotangent P1), 0 on the boundary loop nearest `inlet`, 1 on the one
/// nearest `outlet`; sections, centring, smoothing and frames are those of
/// [`centreline_of`]. Returns the curve, its report and the seconds the ζ_z
/// solve took.
pub fn midline(
    s: &crate::mesh::Surface,
    inlet: Point3<f64>,
    outlet: Point3<f64>,
    p: &CentrelineParams,
) -> Result<(Curve, CentrelineReport, f64), CentrelineError> {
    let loops = crate::topology::boundary_loops(&s.triangles);
    if loops.len() < 2 {
        return Err(CentrelineError::NotTwoRings(loops.len()));
    }
    let loop_centre = |l: &Vec<u32>| {
        Point3::from(
            l.iter()
                .fold(Vector3::zeros(), |a, &v| a + s.vertices[v as usize].coords)
                / l.len() as f64,
        )
    };
    let nearest = |c: Point3<f64>| {
        (0..loops.len())
            .min_by(|&a, &b| {
                (loop_centre(&loops[a]) - c)
                    .norm()
                    .total_cmp(&(loop_centre(&loops[b]) - c).norm())
            })
            .unwrap_or(0)
    };
    let (li, lo) = (nearest(inlet), nearest(outlet));
    if li == lo {
        return Err(CentrelineError::OneRing);
    }
    let t0 = std::time::Instant::now();
    let k = crate::fem::surface_stiffness(&s.vertices, &s.triangles);
    let bc: Vec<(u32, f64)> = loops[li]
        .iter()
        .map(|&v| (v, 0.0))
        .chain(loops[lo].iter().map(|&v| (v, 1.0)))
        .collect();
    let (zeta, stats) = crate::fem::solve_dirichlet(&k, None, &bc, p.solver)?;
    let solve_seconds = t0.elapsed().as_secs_f64();
    let view = LumenView {
        vertices: &s.vertices,
        lumen: s.triangles.clone(),
        inlet_ring: loops[li].clone(),
        outlet_ring: loops[lo].clone(),
    };
    let (curve, rep) = centreline_of(&view, &zeta, p, stats)?;
    Ok((curve, rep, solve_seconds))
}

/// What the centreline is extracted from: the lumen triangles, the nodes of
/// the two end rings, and ζ_z at every node (of the wall mesh or of the
/// lumen surface alone).
pub struct LumenView<'a> {
    pub vertices: &'a [Point3<f64>],
    pub lumen: Vec<[u32; 3]>,
    pub inlet_ring: Vec<u32>,
    pub outlet_ring: Vec<u32>,
}

impl<'a> LumenView<'a> {
    /// From a wall mesh's `lumen`, `inlet` and `outlet` groups (the rings:
    /// end nodes on the lumen).
    pub fn of_wall(m: &'a TetMesh) -> Result<LumenView<'a>, CentrelineError> {
        let lumen = group_faces(m, "lumen")?;
        let lum = m.group_nodes("lumen");
        let ring = |end: &'static str| -> Result<Vec<u32>, CentrelineError> {
            let r: Vec<u32> = m
                .group_nodes(end)
                .into_iter()
                .filter(|v| lum.binary_search(v).is_ok())
                .collect();
            if r.is_empty() {
                return Err(CentrelineError::MissingGroup(end));
            }
            Ok(r)
        };
        Ok(LumenView {
            vertices: &m.vertices,
            lumen,
            inlet_ring: ring("inlet")?,
            outlet_ring: ring("outlet")?,
        })
    }
}

/// The centreline from ζ_z on the wall mesh `m`.
pub fn centreline(
    m: &TetMesh,
    zeta: &[f64],
    p: &CentrelineParams,
    zeta_solve: SolveStats,
) -> Result<(Curve, CentrelineReport), CentrelineError> {
    centreline_of(&LumenView::of_wall(m)?, zeta, p, zeta_solve)
}

/// The lumen's sections at `k_levels` evenly spaced levels of ζ_z between
/// the two end rings' centres: the levels (0 and 1 at the ends) and the
/// length-weighted centroid of each level set, and its reach (the farthest
/// point of the level set from the centroid; infinite at the ends). An
/// error where a level has no section.
fn section_centroids(
    m: &LumenView,
    zeta: &[f64],
    lumen: &[[u32; 3]],
    inlet: Point3<f64>,
    outlet: Point3<f64>,
    k_levels: usize,
) -> Result<Sections, CentrelineError> {
    // segments of each level set on the lumen
    let mut buckets: Vec<Vec<(Point3<f64>, Point3<f64>)>> = vec![Vec::new(); k_levels];
    for f in lumen {
        let z = f.map(|v| zeta[v as usize]);
        let (lo, hi) = (z[0].min(z[1]).min(z[2]), z[0].max(z[1]).max(z[2]));
        let k0 = ((lo * k_levels as f64).floor() as i64 + 1).max(1);
        let k1 = ((hi * k_levels as f64).ceil() as i64 - 1).min(k_levels as i64 - 1);
        for k in k0..=k1 {
            let c = k as f64 / k_levels as f64;
            let mut pts = Vec::with_capacity(2);
            for e in 0..3 {
                let (a, b) = (e, (e + 1) % 3);
                if (z[a] < c) != (z[b] < c) {
                    let w = (c - z[a]) / (z[b] - z[a]);
                    let pa = m.vertices[f[a] as usize];
                    let pb = m.vertices[f[b] as usize];
                    pts.push(pa + (pb - pa) * w);
                }
            }
            if pts.len() == 2 {
                buckets[k as usize].push((pts[0], pts[1]));
            }
        }
    }
    let mut zs = vec![0.0];
    let mut centroids = vec![inlet];
    let mut reach = vec![f64::INFINITY];
    for (k, segs) in buckets.iter().enumerate().skip(1) {
        let (mut acc, mut w) = (Vector3::zeros(), 0.0);
        for (a, b) in segs {
            let l = (b - a).norm();
            acc += (a.coords + b.coords) * (0.5 * l);
            w += l;
        }
        if w <= 0.0 {
            return Err(CentrelineError::NoSection {
                zeta: k as f64 / k_levels as f64,
            });
        }
        let c = Point3::from(acc / w);
        zs.push(k as f64 / k_levels as f64);
        centroids.push(c);
        reach.push(
            segs.iter()
                .flat_map(|(a, b)| [(a - c).norm(), (b - c).norm()])
                .fold(0.0, f64::max),
        );
    }
    zs.push(1.0);
    centroids.push(outlet);
    reach.push(f64::INFINITY);
    Ok(Sections {
        zeta: zs,
        centroids,
        reach,
    })
}

/// The lumen's sections: each one's ζ_z level, centroid and reach.
struct Sections {
    zeta: Vec<f64>,
    centroids: Vec<Point3<f64>>,
    reach: Vec<f64>,
}

/// Each inner section's centroid moved within its plane (normal to the
/// line through its neighbours) uphill in the distance to the lumen `dist`,
/// to the centre of the largest inscribed sphere there. The centres, their
/// distance to the lumen, and the largest move.
///
/// `dist` is unsigned: from a centroid that falls outside the lumen (the
/// level set of a sharp bend, or of a section in two loops) uphill leads
/// away from the tube without end. A move is therefore taken only while
/// the point stays within its section's `reach` of the centroid, as the
/// centre of a sphere inscribed in the section does.
fn inscribed_centres(
    centroids: &[Point3<f64>],
    reach: &[f64],
    dist: &dyn Fn(&Point3<f64>) -> (f64, Vector3<f64>),
) -> (Vec<Point3<f64>>, Vec<f64>, f64) {
    let n = centroids.len();
    let mut points = centroids.to_vec();
    let mut radius = vec![0.0; n];
    let mut max_shift: f64 = 0.0;
    for i in 0..n {
        let t = (centroids[(i + 1).min(n - 1)] - centroids[i.saturating_sub(1)]).normalize();
        let mut x = centroids[i];
        let (mut d, mut g) = dist(&x);
        if 0 < i && i < n - 1 {
            let mut step = 0.25;
            for _ in 0..60 {
                let mut dir = g - t * t.dot(&g);
                if dir.norm() < 1e-12 || d <= 0.0 {
                    break;
                }
                dir = dir.normalize();
                let y = x + dir * (step * d);
                let (dy, gy) = dist(&y);
                let within = (y - centroids[i]).norm() <= reach[i] && dy <= reach[i];
                if dy > d && within {
                    x = y;
                    d = dy;
                    g = gy;
                } else {
                    step *= 0.5;
                    if step < 1e-3 {
                        break;
                    }
                }
            }
            max_shift = max_shift.max((x - centroids[i]).norm());
        }
        points[i] = x;
        radius[i] = d;
    }
    (points, radius, max_shift)
}

pub fn centreline_of(
    m: &LumenView,
    zeta: &[f64],
    p: &CentrelineParams,
    zeta_solve: SolveStats,
) -> Result<(Curve, CentrelineReport), CentrelineError> {
    if !(p.spacing > 0.0 && p.spacing.is_finite()) {
        return Err(CentrelineError::BadParameter {
            name: "centreline.spacing",
            why: format!("must be a positive length in cm, got {}", p.spacing),
        });
    }
    let lumen = m.lumen.clone();
    let ring_centre = |end: &'static str| -> Result<(Point3<f64>, usize), CentrelineError> {
        let ring = if end == "inlet" {
            &m.inlet_ring
        } else {
            &m.outlet_ring
        };
        if ring.is_empty() {
            return Err(CentrelineError::MissingGroup(end));
        }
        let c = ring
            .iter()
            .fold(Vector3::zeros(), |a, &v| a + m.vertices[v as usize].coords)
            / ring.len() as f64;
        Ok((Point3::from(c), ring.len()))
    };
    let (inlet, ring_n) = ring_centre("inlet")?;
    let (outlet, _) = ring_centre("outlet")?;
    let n_lumen_nodes = {
        let mut v: Vec<u32> = lumen.iter().flatten().copied().collect();
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    // about two sections per ring of lumen vertices
    let k_levels = (2 * n_lumen_nodes / ring_n.max(1)).clamp(40, 4000);
    let Sections {
        zeta: zs,
        centroids,
        reach,
    } = section_centroids(m, zeta, &lumen, inlet, outlet, k_levels)?;
    // inscribed-sphere centres within each section's plane
    let lumen_mesh = crate::mesh::parry_trimesh(&m.vertices, lumen.clone()).map_err(|e| {
        CentrelineError::BadParameter {
            name: "mesh",
            why: format!("the lumen surface cannot be indexed: {e}"),
        }
    })?;
    let dist = |x: &Point3<f64>| -> (f64, Vector3<f64>) {
        let pr = lumen_mesh.project_local_point(&PPoint::new(x.x, x.y, x.z), false);
        let d = Vector3::new(x.x - pr.point.x, x.y - pr.point.y, x.z - pr.point.z);
        (d.norm(), d)
    };
    let n = centroids.len();
    let (mut points, radius, max_shift) = inscribed_centres(&centroids, &reach, &dist);
    // the end rings' radius: distance from the centre to the ring
    curve::smooth(&mut points, p.smoothing);
    let zeta_s = curve::arc_lengths(&points);
    let length = zeta_s.last().copied().unwrap_or(0.0);
    // shorter than it is wide, it is no tube (before the spacing is blamed)
    let mut rs: Vec<f64> = radius.iter().copied().filter(|r| r.is_finite()).collect();
    rs.sort_by(f64::total_cmp);
    if let Some(&median) = rs.get(rs.len() / 2) {
        if length < median {
            return Err(CentrelineError::NotATube {
                length,
                radius: median,
            });
        }
    }
    // a curve of a few points has no tangent, curvature or frame worth
    // the name: the spacing must leave at least this many along the tube
    const MIN_POINTS: f64 = 10.0;
    if length / p.spacing < MIN_POINTS - 1.0 {
        return Err(CentrelineError::BadParameter {
            name: "centreline.spacing",
            why: format!(
                "{} cm leaves {} points on the {length:.2} cm centreline, and at least {MIN_POINTS} are needed: use at most {:.3}",
                p.spacing,
                ((length / p.spacing).floor() as usize) + 1,
                length / (MIN_POINTS - 1.0)
            ),
        });
    }
    let count = ((length / p.spacing).ceil() as usize).max(2) + 1;
    let samples = curve::resample(&points, count);
    let s_out = curve::arc_lengths(&samples);
    // the sections' s on the resampled curve's scale (resampling cuts
    // corners by a fraction of a per cent)
    let scale = s_out.last().copied().unwrap_or(0.0) / length.max(f64::MIN_POSITIVE);
    let zeta_s: Vec<f64> = zeta_s.iter().map(|s| s * scale).collect();
    let length = length * scale;
    let h = length / (count - 1) as f64;
    let mean_r = radius.iter().sum::<f64>() / n as f64;
    // derivatives over about a radius either side
    let half = ((mean_r / h).round() as usize).clamp(3, 100);
    let d = curve::derivatives(&samples, h, half);
    let tangent: Vec<Vector3<f64>> = d
        .iter()
        .map(|x| {
            if x[0].norm() > 0.0 {
                x[0].normalize()
            } else {
                Vector3::x()
            }
        })
        .collect();
    let (curvature, torsion): (Vec<f64>, Vec<f64>) = d.iter().map(curve::curvature_torsion).unzip();
    let normal = curve::rotation_minimising_frames(&samples, &tangent, Vector3::from(p.theta_zero));
    // section radii at the output points (the end sections' radii are
    // their rings', not a sphere's touching the ring)
    let inner_r: Vec<f64> = radius[1..n - 1].to_vec();
    let inner_s: Vec<f64> = zeta_s[1..n - 1].to_vec();
    let radius_out: Vec<f64> = s_out
        .iter()
        .map(|&s| curve::interp(&inner_s, &inner_r, s))
        .collect();
    let report = CentrelineReport {
        length_cm: length,
        points: samples.len(),
        sections: n,
        mean_radius_cm: inner_r.iter().sum::<f64>() / inner_r.len().max(1) as f64,
        min_radius_cm: inner_r.iter().copied().fold(f64::INFINITY, f64::min),
        max_radius_cm: inner_r.iter().copied().fold(0.0, f64::max),
        max_curvature_per_cm: curvature.iter().copied().fold(0.0, f64::max),
        max_centroid_shift_cm: max_shift,
        zeta_solve,
    };
    Ok((
        Curve {
            points: samples,
            s: s_out,
            radius: radius_out,
            curvature,
            torsion,
            tangent,
            normal,
            zeta: zs,
            zeta_s,
        },
        report,
    ))
}

/// Centreline coordinates of every node.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Coordinates {
    pub s: Vec<f64>,
    pub r: Vec<f64>,
    pub theta: Vec<f64>,
    pub zeta_z: Vec<f64>,
    pub zeta_r: Vec<f64>,
}

/// s, r, θ from ζ_z and the centreline; ζ_r given (solved by the caller).
pub fn coordinates(m: &TetMesh, c: &Curve, zeta_z: &[f64], zeta_r: &[f64]) -> Coordinates {
    use rayon::prelude::*;
    let rows: Vec<(f64, f64, f64)> = m
        .vertices
        .par_iter()
        .zip(zeta_z)
        .map(|(x, &z)| {
            let s = c.s_of_zeta(z);
            let (p, t, n, b) = c.frame_at(s);
            let d = x - p;
            let dp = d - t * t.dot(&d);
            (s, dp.norm(), dp.dot(&b).atan2(dp.dot(&n)))
        })
        .collect();
    Coordinates {
        s: rows.iter().map(|r| r.0).collect(),
        r: rows.iter().map(|r| r.1).collect(),
        theta: rows.iter().map(|r| r.2).collect(),
        zeta_z: zeta_z.to_vec(),
        zeta_r: zeta_r.to_vec(),
    }
}

/// The probes' placement (`[probes]`, read as it is).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProbeParams {
    pub n: usize,
    pub ds: f64,
    pub s0: f64,
    pub theta: f64,
}

impl Default for ProbeParams {
    fn default() -> Self {
        ProbeParams {
            n: 36,
            ds: 1.0,
            s0: 1.0,
            theta: 0.0,
        }
    }
}

/// A manometry sensor on the lumen.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Probe {
    pub id: usize,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub s: f64,
}

/// What became of a probe that could not stay where it was asked to be.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProbeMove {
    /// Its index among the requested probes (s0 + index·ds).
    pub requested: usize,
    /// Where it was asked to be.
    pub s: f64,
    pub theta: f64,
    /// Where it was placed, or `None` when it was dropped.
    pub placed: Option<(f64, f64)>,
}

/// Probes placed on the lumen, and those that had to move or were dropped.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProbePlacement {
    pub probes: Vec<Probe>,
    pub moved: Vec<ProbeMove>,
}

impl ProbePlacement {
    pub fn dropped(&self) -> usize {
        self.moved.iter().filter(|m| m.placed.is_none()).count()
    }
}

/// Sensors at s0 + k·ds, k < n, on the lumen in direction θ.
///
/// A sensor sits where the ray from the centreline at s, normal to it in
/// direction θ, meets the lumen, and only if that wall belongs to the tube
/// at s: within ten radii, and nearest to a centreline point within
/// max(3 r, ds) of s. At an opening or a fold the ray can leave the tube or
/// land on another part of it; then the sensor turns in θ (steps of 15° either
/// way), then shifts along s (by up to 0.4 ds either way, within the
/// centreline), and is dropped if no direction finds the wall. Ids are
/// consecutive over the placed sensors; `moved` says what moved.
pub fn probes(m: &TetMesh, c: &Curve, p: &ProbeParams) -> Result<ProbePlacement, CentrelineError> {
    if !(p.ds > 0.0 && p.ds.is_finite()) || !(p.s0 >= 0.0) || !p.theta.is_finite() {
        return Err(CentrelineError::BadParameter {
            name: "probes",
            why: format!(
                "ds must be > 0, s0 ≥ 0 and theta finite (got ds {}, s0 {}, theta {})",
                p.ds, p.s0, p.theta
            ),
        });
    }
    let lumen = group_faces(m, "lumen")?;
    let mesh = crate::mesh::parry_trimesh(&m.vertices, lumen).map_err(|e| {
        CentrelineError::BadParameter {
            name: "mesh",
            why: format!("the lumen surface cannot be indexed: {e:?}"),
        }
    })?;
    let length = c.length();
    let nearest_s = |q: &Point3<f64>| {
        c.points
            .iter()
            .zip(&c.s)
            .min_by(|a, b| {
                (a.0 - q)
                    .norm_squared()
                    .total_cmp(&(b.0 - q).norm_squared())
            })
            .map(|(_, &s)| s)
            .unwrap_or(0.0)
    };
    let cast = |s: f64, theta: f64| -> Option<Point3<f64>> {
        let (o, _, n, b) = c.frame_at(s);
        let u = n * theta.cos() + b * theta.sin();
        let r = c.radius_at(s).max(1e-3);
        let ray = Ray::new(PPoint::new(o.x, o.y, o.z), PVector::new(u.x, u.y, u.z));
        let hit = mesh.cast_local_ray(&ray, 10.0 * r.max(1.0), false)?;
        let q = o + u * hit;
        ((nearest_s(&q) - s).abs() <= (3.0 * r).max(p.ds)).then_some(q)
    };
    let mut turns = vec![0.0];
    for k in 1..=12 {
        let a = k as f64 * std::f64::consts::PI / 12.0;
        turns.push(a);
        if k < 12 {
            turns.push(-a);
        }
    }
    let shifts = [0.0, 0.1, -0.1, 0.2, -0.2, 0.3, -0.3, 0.4, -0.4];
    let mut placement = ProbePlacement {
        probes: Vec::new(),
        moved: Vec::new(),
    };
    for k in 0..p.n {
        let s = p.s0 + p.ds * k as f64;
        if s > length + 1e-9 {
            return Err(CentrelineError::ProbeBeyondEnd { id: k, s, length });
        }
        let found = shifts
            .iter()
            .map(|f| (s + f * p.ds).clamp(0.0, length))
            .flat_map(|si| turns.iter().map(move |dt| (si, p.theta + dt)))
            .find_map(|(si, th)| cast(si, th).map(|q| (si, th, q)));
        match found {
            Some((si, th, q)) => {
                if si != s || th != p.theta {
                    placement.moved.push(ProbeMove {
                        requested: k,
                        s,
                        theta: p.theta,
                        placed: Some((si, th)),
                    });
                }
                placement.probes.push(Probe {
                    id: placement.probes.len(),
                    x: q.x,
                    y: q.y,
                    z: q.z,
                    s: si,
                });
            }
            None => placement.moved.push(ProbeMove {
                requested: k,
                s,
                theta: p.theta,
                placed: None,
            }),
        }
    }
    Ok(placement)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sections of a cylinder of radius 1 along z, whose middle centroid
    /// has fallen outside it, at ρ = 1.5: uphill in the unsigned distance
    /// leads away from the tube. The move stays within the section's reach
    /// (ρ = 1 on the far side: 2.5 from the centroid).
    #[test]
    fn a_centroid_outside_the_lumen_does_not_climb_away_from_it() {
        let dist = |x: &Point3<f64>| -> (f64, Vector3<f64>) {
            let rho = (x.x * x.x + x.y * x.y).sqrt();
            let radial = Vector3::new(x.x, x.y, 0.0) / rho;
            ((rho - 1.0).abs(), radial * (rho - 1.0).signum())
        };
        let centroids = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.5, 0.0, 1.0),
            Point3::new(0.0, 0.0, 2.0),
        ];
        let reach = [f64::INFINITY, 2.5, f64::INFINITY];
        let (points, radius, shift) = inscribed_centres(&centroids, &reach, &dist);
        assert!(shift <= 2.5, "{shift}");
        assert!((points[1] - centroids[1]).norm() <= 2.5, "{:?}", points[1]);
        assert!(radius[1] <= 2.5);
        // inside, it finds the axis
        let centroids = [centroids[0], Point3::new(0.3, 0.2, 1.0), centroids[2]];
        let (points, radius, _) = inscribed_centres(&centroids, &[0.0, 1.4, 0.0], &dist);
        assert!(points[1].x.hypot(points[1].y) < 0.01, "{:?}", points[1]);
        assert!((radius[1] - 1.0).abs() < 0.01);
    }
    use crate::samples::{swept_annulus_tets, Centreline as Analytic};

    fn run(m: &TetMesh) -> (Curve, CentrelineReport, Vec<f64>, P1) {
        let p1 = P1::new(&m.vertices, &m.tets).unwrap();
        let (z, st) = harmonic(m, &p1, "inlet", "outlet", default_solver()).unwrap();
        let (c, r) = centreline(m, &z, &CentrelineParams::default(), st).unwrap();
        (c, r, z, p1)
    }

    fn shapes() -> Vec<(&'static str, Analytic, f64)> {
        vec![
            ("straight", Analytic::Straight { length: 12.0 }, 1.0),
            (
                "c-loop",
                Analytic::Arc {
                    bend: 4.0,
                    angle: 270f64.to_radians(),
                },
                1.0,
            ),
            (
                "u-loop",
                Analytic::U {
                    limb: 6.0,
                    bend: 1.9,
                },
                1.0,
            ),
            (
                "helix",
                Analytic::Helix {
                    radius: 4.0,
                    pitch: 6.0,
                    turns: 1.0,
                },
                1.0,
            ),
        ]
    }

    fn mesh_of(a: &Analytic, ri: f64) -> TetMesh {
        let len = a.length();
        let nz = (len / 0.15).round() as usize;
        swept_annulus_tets(a, ri, ri + 0.3, 2, 40, nz)
    }

    /// Move every lumen node by up to `amp` in a random direction.
    fn noisy(mut m: TetMesh, amp: f64, seed: u64) -> TetMesh {
        let mut rng = fastrand::Rng::with_seed(seed);
        for v in m.group_nodes("lumen") {
            let d = Vector3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5) * (2.0 * amp);
            m.vertices[v as usize] += d;
        }
        m
    }

    #[test]
    fn centrelines_of_analytic_tubes() {
        for ((name, a, ri), noise) in shapes().into_iter().flat_map(|x| [(x, 0.0), (x, 0.02)]) {
            let m = noisy(mesh_of(&a, ri), noise, 7);
            let (c, rep, _, _) = run(&m);
            let len = a.length();
            assert!(
                (c.length() / len - 1.0).abs() < 0.01,
                "{name} {noise}: length {} vs {len}",
                c.length()
            );
            // (measured: at most 0.002 cm without noise, 0.009 with; length
            // within 0.04 %, radius within 2 %)
            let worst = c.points.iter().map(|q| a.distance(q)).fold(0.0, f64::max);
            assert!(
                worst < 0.1,
                "{name} {noise}: {worst} cm from the analytic centreline"
            );
            // a 40-gon inscribes a circle of radius ri·cos(π/40)
            let inscribed = ri * (std::f64::consts::PI / 40.0).cos();
            assert!(
                (rep.mean_radius_cm / inscribed - 1.0).abs() < 0.05,
                "{name}: radius {}",
                rep.mean_radius_cm
            );
            // curvature where the analytic one is known
            let mid = c.points.len() / 2;
            let k = a.curvature(c.s[mid]);
            let tol = if noise > 0.0 { 0.05 } else { 0.05 * k.max(0.2) };
            assert!(
                (c.curvature[mid] - k).abs() < tol,
                "{name} {noise}: κ {} vs {k}",
                c.curvature[mid]
            );
            // frames: unit, normal to the tangent, no flips
            for i in 0..c.points.len() {
                assert!(
                    (c.normal[i].norm() - 1.0).abs() < 1e-9
                        && c.normal[i].dot(&c.tangent[i]).abs() < 1e-9
                );
                if i > 0 {
                    assert!(
                        c.normal[i].dot(&c.normal[i - 1]) > 5f64.to_radians().cos(),
                        "{name}: frame jumps at {i}"
                    );
                }
            }
            // s is monotone in ζ
            assert!(c.zeta_s.windows(2).all(|w| w[1] >= w[0]));
        }
    }

    #[test]
    fn u_loop_limbs_keep_their_own_s() {
        let a = Analytic::U {
            limb: 6.0,
            bend: 1.9,
        };
        let m = mesh_of(&a, 1.0);
        let (c, _, z, _) = run(&m);
        let co = coordinates(&m, &c, &z, &vec![0.0; z.len()]);
        let len = a.length();
        for (q, &s) in m.vertices.iter().zip(&co.s) {
            // nodes of the first limb (y < bend) have s < limb + a bit; of
            // the second, s > length − limb − a bit
            if q.x < 5.0 && q.y < 0.5 {
                assert!(s < 6.0, "first-limb node {q:?} got s = {s}");
            }
            if q.x < 5.0 && q.y > 3.3 {
                assert!(s > len - 6.0, "second-limb node {q:?} got s = {s}");
            }
        }
        // and r is the distance from the centreline in the section
        let worst = m
            .vertices
            .iter()
            .zip(&co.r)
            .map(|(q, &r)| (a.distance(q) - r).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.05, "r off by {worst}");
    }

    #[test]
    fn probes_lie_on_the_lumen_at_their_s() {
        let a = Analytic::Straight { length: 12.0 };
        let m = mesh_of(&a, 1.0);
        let (c, _, _, _) = run(&m);
        let p = ProbeParams {
            n: 10,
            ds: 1.0,
            s0: 1.0,
            theta: 0.7,
        };
        let placed = probes(&m, &c, &p).unwrap();
        assert!(placed.moved.is_empty(), "{:?}", placed.moved);
        let pr = placed.probes;
        assert_eq!(pr.len(), 10);
        for q in &pr {
            let x = Point3::new(q.x, q.y, q.z);
            assert!((a.distance(&x) - 1.0).abs() < 0.01, "{q:?}");
            assert!((q.x - q.s).abs() < 0.02, "{q:?}");
        }
        // from s0 = 0.5 on the 12 cm centreline, probe 12 is at 12.5 cm
        // (not one exactly on the end ring, where a ray grazes the rim)
        let too_many = ProbeParams {
            n: 20,
            s0: 0.5,
            ..p
        };
        let r = probes(&m, &c, &too_many);
        assert!(
            matches!(r, Err(CentrelineError::ProbeBeyondEnd { id: 12, .. })),
            "{r:?}"
        );
    }

    /// Where the ray finds no lumen (an opening, a window, a gap between
    /// segments), the probe turns, then shifts along s, then is dropped; the
    /// others stay where they were asked to be.
    #[test]
    fn probes_move_around_missing_wall_or_are_dropped() {
        let a = Analytic::Straight { length: 14.0 };
        let mut m = mesh_of(&a, 1.0);
        let (c, _, _, _) = run(&m);
        let lumen = m.surface_tag("lumen").unwrap();
        let (_, _, n3, _) = c.frame_at(3.0);
        let verts = m.vertices.clone();
        for (f, tags) in m.faces.iter().zip(m.face_tags.iter_mut()) {
            let g = (verts[f[0] as usize].coords
                + verts[f[1] as usize].coords
                + verts[f[2] as usize].coords)
                / 3.0;
            let radial = Vector3::new(0.0, g.y, g.z).normalize();
            // a window 50° wide at s = 3 facing θ = 0, a ring gap around s = 7
            // that a shift of 0.3 cm clears, one around s = 10 that nothing clears
            let window = (g.x - 3.0).abs() < 0.3 && radial.dot(&n3) > 25f64.to_radians().cos();
            let ring = (g.x - 7.0).abs() < 0.2 || (g.x - 10.0).abs() < 0.5;
            if window || ring {
                tags.retain(|&t| t != lumen);
            }
        }
        let p = ProbeParams {
            n: 12,
            ds: 1.0,
            s0: 1.0,
            theta: 0.0,
        };
        let placed = probes(&m, &c, &p).unwrap();
        assert_eq!(placed.probes.len(), 11, "{:?}", placed.moved);
        assert_eq!(placed.dropped(), 1);
        let by = |k: usize| placed.moved.iter().find(|mv| mv.requested == k);
        // s = 3: turned, not shifted
        let (s3, t3) = by(2)
            .and_then(|mv| mv.placed)
            .expect("probe at s = 3 moved");
        assert_eq!(s3, 3.0);
        assert!(
            t3.abs() > 20f64.to_radians() && t3.abs() < 40f64.to_radians(),
            "{t3}"
        );
        // s = 7: shifted along s, past the gap
        let (s7, _) = by(6)
            .and_then(|mv| mv.placed)
            .expect("probe at s = 7 moved");
        assert!((s7 - 7.0).abs() >= 0.2 && (s7 - 7.0).abs() <= 0.41, "{s7}");
        // s = 10: dropped
        assert_eq!(by(9).map(|mv| mv.placed), Some(None));
        assert_eq!(placed.moved.len(), 3, "{:?}", placed.moved);
        // ids are consecutive, every probe is on the lumen at its own s
        for (i, q) in placed.probes.iter().enumerate() {
            assert_eq!(q.id, i);
            let x = Point3::new(q.x, q.y, q.z);
            assert!((a.distance(&x) - 1.0).abs() < 0.01, "{q:?}");
            assert!((q.x - q.s).abs() < 0.02, "{q:?}");
        }
    }
}
