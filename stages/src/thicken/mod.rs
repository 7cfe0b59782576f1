//! thicken: turn the open tube surface into a closed wall solid.
//!
//! The input is the lumen (mucosal) surface for `outward`, the serosal
//! surface for `inward`, or the mid-wall for `centred`. Vertices are offset
//! along smoothed vertex normals; on the end rings the normals are kept in
//! the ring's plane so that the ends stay planar annuli. The offset is
//! limited locally: a ray cast along the offset direction finds the nearest
//! other part of the surface (the other limb of a U-loop, the opposite wall
//! for inward offsets), and the offset stays below `gap_fraction` of that
//! distance. Limited vertices are reported; if the wall would have to be
//! thinner than `min_fraction` of the target somewhere, that is an error.
//!
//! The result is one closed, outward-oriented surface whose faces carry the
//! groups `lumen`, `serosa`, `inlet`, `outlet`, and, for every group the
//! user painted, `lumen/<name>` and `serosa/<name>` in place of the plain
//! lumen and serosa faces under it. It is verified: every edge shared by two
//! faces, consistent orientation, positive volume, no two triangles that do
//! not share a vertex intersecting (parry's BVH and GJK).

/// The stage's policy behind one entry point: its parameters, the
/// thickness resolved, the fallbacks.
pub mod build;
/// The distance method: the serosa as the level set at the thickness.
pub mod envelope;
pub mod regular;

use crate::ends::TubeEnd;
use crate::intersect::{first_self_intersection, self_intersections};
use crate::measure::visible_direction;
use crate::mesh::Surface;
use crate::topology::{EdgeMap, VertexNeighbours};
use nalgebra::{Point3, Vector3};
use parry3d_f64::math::{Point as PPoint, Vector as PVector};
use parry3d_f64::query::{Ray, RayCast};
use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    Outward,
    Inward,
    Centred,
}

impl Direction {
    pub fn parse(s: &str) -> Option<Direction> {
        match s {
            "outward" => Some(Direction::Outward),
            "inward" => Some(Direction::Inward),
            "centred" | "centered" => Some(Direction::Centred),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Direction::Outward => "outward",
            Direction::Inward => "inward",
            Direction::Centred => "centred",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct ThickenParams {
    pub thickness: f64,
    pub direction: Direction,
    pub normal_smoothing: usize,
    /// The offset stays below this fraction of the free distance ahead.
    pub gap_fraction: f64,
    /// Thinner than this fraction of the target anywhere is an error.
    pub min_fraction: f64,
}

impl Default for ThickenParams {
    fn default() -> Self {
        ThickenParams {
            thickness: 0.5,
            direction: Direction::Outward,
            normal_smoothing: 5,
            gap_fraction: 0.45,
            min_fraction: 0.05,
        }
    }
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ThickenReport {
    pub target_thickness_cm: f64,
    pub min_thickness_cm: f64,
    /// Where the wall is thinnest (a lumen vertex).
    #[serde(default)]
    pub thinnest_at: [f64; 3],
    pub max_thickness_cm: f64,
    pub mean_thickness_cm: f64,
    /// Vertices whose offset was limited below the target.
    pub limited_vertices: usize,
    /// Vertices where the wall is thinner than `min_fraction` of the target
    /// (at most [`few_vertices`] of them; more is an error).
    #[serde(default)]
    pub below_min_fraction: usize,
    /// Vertices where the wall is under half the target thick: the cells
    /// the solver calls thinned (`THINNED_BELOW` in the solver's case).
    #[serde(default)]
    pub under_half: usize,
    /// Lumen vertices moved to blunt fins (edges where the surface turns
    /// back on itself) that folded the offset.
    #[serde(default)]
    pub fins_blunted: usize,
    pub volume_cm3: f64,
    pub triangles: usize,
    pub groups: Vec<(String, usize)>,
}

/// What to do about a wall that cannot be as thick as asked: a thinner one
/// helps where there is some room, none where the surface touches itself
/// (the limbs of a tight flexure pressed together, two loops fused), where
/// no wall fits at all.
fn too_thin_advice(min: f64, target: f64) -> String {
    if min < 0.01 * target {
        "there the surface touches itself (two parts of the lumen pressed together, as the limbs of a tight flexure are), so no wall fits however thin; cut the segment short of that place with `open.cut_planes`, or mend the segmentation there".into()
    } else {
        "use a thinner wall (`--set thicken.thickness=`)".into()
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ThickenError {
    #[error("`thicken.thickness` must be a positive length in cm, got {0}")]
    BadThickness(f64),
    #[error(
        "the wall would have to be {min:.3} cm thin near ({x:.2}, {y:.2}, {z:.2}) cm, under \
         {fraction} of the {target:.3} cm asked for: {why}; {}",
        too_thin_advice(*min, *target)
    )]
    TooThin {
        min: f64,
        target: f64,
        fraction: f64,
        x: f64,
        y: f64,
        z: f64,
        why: &'static str,
    },
    #[error(
        "a {thickness} cm wall does not fit inside the tube near ({x:.2}, {y:.2}, {z:.2}) cm, \
         where its radius is {radius:.2} cm; use a thinner wall (`--set thicken.thickness=`)"
    )]
    ThickerThanRadius {
        thickness: f64,
        radius: f64,
        x: f64,
        y: f64,
        z: f64,
    },
    #[error(
        "the surface passes through itself near ({x:.2}, {y:.2}, {z:.2}) cm (two parts of the tube \
         cross there, as repair warned): no wall can be built on it; cut that part away with \
         `open.cut_planes`, or mend the segmentation there"
    )]
    SurfaceCrossesItself { x: f64, y: f64, z: f64 },
    #[error("the thickened wall is not a valid solid: {0}")]
    Invalid(String),
    /// The wall does not fit the tube there, for a reason the user can act
    /// on (the message says how): a thinner wall, a finer grid, an end cut
    /// further in.
    #[error("the wall does not fit the tube: {0}")]
    NoFit(String),
}

pub fn thicken(
    s: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    p: &ThickenParams,
) -> Result<(Surface, ThickenReport), ThickenError> {
    match thicken_once(s, inlet, outlet, p) {
        // A fin (an edge where the surface turns back on itself, its two
        // faces almost back to back) folds the offset whatever its
        // thickness. Where that stops the wall, the fins are blunted (their
        // vertices moved towards their neighbours' average, a few rounds,
        // the end rings fixed) and the wall built once more.
        Err(e @ ThickenError::TooThin { .. }) => {
            let Some((blunted, moved)) = blunt_fins(s, inlet, outlet) else {
                return Err(e);
            };
            let (wall, mut rep) = thicken_once(&blunted, inlet, outlet, p).map_err(|_| e)?;
            rep.fins_blunted = moved;
            Ok((wall, rep))
        }
        other => other,
    }
}

/// Vertices at fins and crumples: any two of a vertex's faces turn by more
/// than [`FIN_TURN_DEG`] (across a shared edge, a fin; across the fan, a
/// pleat folded over the vertex).
fn fin_vertices(s: &Surface) -> Vec<usize> {
    let cos = FIN_TURN_DEG.to_radians().cos();
    let mut normals_of: Vec<Vec<Vector3<f64>>> = vec![Vec::new(); s.vertices.len()];
    for f in 0..s.triangles.len() {
        let n = s.face_normal_scaled(f);
        if n.norm() > 0.0 {
            let n = n.normalize();
            for &v in &s.triangles[f] {
                normals_of[v as usize].push(n);
            }
        }
    }
    (0..s.vertices.len())
        .filter(|&v| {
            let ns = &normals_of[v];
            (0..ns.len()).any(|i| (i + 1..ns.len()).any(|j| ns[i].dot(&ns[j]) < cos))
        })
        .collect()
}

/// Two faces of a vertex turning by more than this make a fin or a crumple.
const FIN_TURN_DEG: f64 = 125.0;

/// Move fin vertices and their neighbours towards their neighbours'
/// average, up to [`BLUNT_ROUNDS`] rounds while fins are left (the end rings
/// stay). Returns the surface and the vertices moved; None when there is no
/// fin or blunting leaves as many as there were.
fn blunt_fins(s: &Surface, inlet: &TubeEnd, outlet: &TubeEnd) -> Option<(Surface, usize)> {
    let nv = s.vertices.len();
    let nb = VertexNeighbours::build(nv, &s.triangles);
    let mut fixed = vec![false; nv];
    for e in [inlet, outlet] {
        for &v in &e.ring {
            if let Some(f) = fixed.get_mut(v as usize) {
                *f = true;
            }
        }
    }
    let mut fins = fin_vertices(s);
    let first = fins.len();
    if first == 0 {
        return None;
    }
    let mut out = s.clone();
    let mut moved = vec![false; nv];
    for _ in 0..BLUNT_ROUNDS {
        if fins.is_empty() {
            break;
        }
        let mut region = fins.clone();
        for &v in &fins {
            region.extend(nb.of(v).iter().map(|&u| u as usize));
        }
        region.sort_unstable();
        region.dedup();
        for _ in 0..3 {
            let next: Vec<(usize, Point3<f64>)> = region
                .iter()
                .copied()
                .filter(|&v| !fixed[v] && !nb.of(v).is_empty())
                .map(|v| {
                    let ns = nb.of(v);
                    let mean = ns.iter().fold(Vector3::zeros(), |a, &u| {
                        a + out.vertices[u as usize].coords
                    }) / ns.len() as f64;
                    (v, Point3::from(mean))
                })
                .collect();
            for (v, q) in next {
                out.vertices[v] = q;
                moved[v] = true;
            }
        }
        fins = fin_vertices(&out);
    }
    if fins.len() >= first {
        return None;
    }
    Some((out, moved.iter().filter(|&&m| m).count()))
}

/// Rounds of blunting before the fins left are given up on.
const BLUNT_ROUNDS: usize = 6;

/// The offset directions of a tube's vertices, and what they were made from.
struct Directions {
    /// Smoothed outward vertex normals, in their end's plane at a ring, each
    /// seeing all its vertex's faces.
    normals: Vec<Vector3<f64>>,
    /// The surface's own normals, before the ends and smoothing tilt them.
    raw: Vec<Vector3<f64>>,
    /// The axis of the end a ring vertex is on.
    ring_plane: Vec<Option<Vector3<f64>>>,
}

/// The offset directions: area-weighted vertex normals, smoothed
/// `smoothing` times over the neighbours, held in their end's plane at the
/// rings.
fn offset_directions(
    s: &Surface,
    nb: &VertexNeighbours,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    smoothing: usize,
) -> Directions {
    let nv = s.vertices.len();
    // smoothed vertex normals (outward, area-weighted)
    let mut normals = s.vertex_normals();
    // the surface's own normals, before the ends and smoothing tilt them
    let raw = normals.clone();
    let mut ring_plane: Vec<Option<Vector3<f64>>> = vec![None; nv];
    for e in [inlet, outlet] {
        let axis = Vector3::from(e.normal);
        for &v in &e.ring {
            ring_plane[v as usize] = Some(axis);
        }
    }
    let keep_in_plane = |n: &mut Vector3<f64>, v: usize| {
        if let Some(axis) = ring_plane[v] {
            *n -= axis * n.dot(&axis);
            if n.norm() > 0.0 {
                *n = n.normalize();
            }
        }
    };
    for (v, n) in normals.iter_mut().enumerate() {
        keep_in_plane(n, v);
    }
    for _ in 0..smoothing {
        let prev = normals.clone();
        for v in 0..nv {
            let mut acc = prev[v];
            for &u in nb.of(v) {
                acc += prev[u as usize];
            }
            if acc.norm() > 0.0 {
                normals[v] = acc.normalize();
            }
            keep_in_plane(&mut normals[v], v);
        }
    }
    // Each offset direction must see all its vertex's faces (positive dot
    // with each face normal), or the faces' offsets turn over whatever
    // the thickness: smoothing can leave a normal behind a face at a
    // saddle or crease. Turn such normals towards the face they miss most.
    let _invisible = make_visible(s, &mut normals, &ring_plane);
    Directions {
        normals,
        raw,
        ring_plane,
    }
}

/// The largest converging curvature of the offset directions at each
/// vertex (`sign` 1: outward, −1: inward), averaged twice over the
/// neighbours so that noise does not masquerade as a tight bend; edges much
/// shorter than the mesh's own (as a cut leaves beside a ring) count as if
/// of a quarter of the mean length.
fn convergence(
    s: &Surface,
    nb: &VertexNeighbours,
    normals: &[Vector3<f64>],
    sign: f64,
) -> Vec<f64> {
    let nv = s.vertices.len();
    let h2 = (0.25 * s.mean_edge_length()).powi(2);
    let mut k: Vec<f64> = (0..nv)
        .map(|v| {
            nb.of(v)
                .iter()
                .map(|&u| {
                    let e = s.vertices[u as usize] - s.vertices[v];
                    let dn = (normals[u as usize] - normals[v]) * sign;
                    (-e.dot(&dn) / e.norm_squared().max(h2)).max(0.0)
                })
                .fold(0.0, f64::max)
        })
        .collect();
    for _ in 0..2 {
        let prev = k.clone();
        for v in 0..nv {
            let ns = nb.of(v);
            if !ns.is_empty() {
                k[v] = 0.5 * prev[v]
                    + 0.5 * ns.iter().map(|&u| prev[u as usize]).sum::<f64>() / ns.len() as f64;
            }
        }
    }
    k
}

/// Apply `f` to the offsets `t` measured along the surface's normal (each
/// offset over its lengthening `lean`), so that the lengthening of tilted
/// offsets is not taken for a step.
fn along_normal(t: &mut [f64], lean: &[f64], f: impl FnOnce(&mut [f64])) {
    for (x, l) in t.iter_mut().zip(lean) {
        *x /= l;
    }
    f(t);
    for (x, l) in t.iter_mut().zip(lean) {
        *x *= l;
    }
}

/// Smooth the offsets' limits so that the offset surface has no steps
/// (never raising them): three rounds of halfway to the neighbours' mean,
/// then the slope limit, along the surface's normal.
fn smooth_limits(s: &Surface, nb: &VertexNeighbours, t: &mut [f64], lean: &[f64]) {
    along_normal(t, lean, |t| {
        for _ in 0..3 {
            let prev = t.to_vec();
            for v in 0..t.len() {
                let ns = nb.of(v);
                if ns.is_empty() {
                    continue;
                }
                let mean = ns.iter().map(|&u| prev[u as usize]).sum::<f64>() / ns.len() as f64;
                t[v] = prev[v].min(0.5 * (prev[v] + mean));
            }
        }
        limit_slope(s, nb, t, MAX_SLOPE);
    });
}

/// The free distance ahead of each vertex along ± its offset direction,
/// by ray casting against the tube itself. Hits on faces of the vertex's
/// own neighbourhood (a few rings) are local folds, which the thinning
/// deals with: they are passed through, unless met head-on (the other side
/// of a fin).
struct FreeDistance<'a> {
    s: &'a Surface,
    nb: &'a VertexNeighbours,
    normals: &'a [Vector3<f64>],
    ring_plane: &'a [Option<Vector3<f64>>],
    mesh: parry3d_f64::shape::TriMesh,
    eps: f64,
    reach: f64,
}

impl<'a> FreeDistance<'a> {
    fn new(
        s: &'a Surface,
        nb: &'a VertexNeighbours,
        normals: &'a [Vector3<f64>],
        ring_plane: &'a [Option<Vector3<f64>>],
        p: &ThickenParams,
    ) -> Result<FreeDistance<'a>, ThickenError> {
        let mesh = crate::mesh::parry_trimesh(&s.vertices, s.triangles.clone())
            .map_err(|e| ThickenError::Invalid(format!("cannot index the surface: {e}")))?;
        Ok(FreeDistance {
            s,
            nb,
            normals,
            ring_plane,
            mesh,
            eps: 1e-6 * p.thickness,
            reach: 4.0 * p.thickness / p.gap_fraction,
        })
    }

    /// Along `sign` · the direction of `v`.
    fn at(&self, v: usize, sign: f64) -> f64 {
        let (s, nb, normals, mesh, eps, reach) = (
            self.s,
            self.nb,
            self.normals,
            &self.mesh,
            self.eps,
            self.reach,
        );
        let nt = s.triangles.len() as u32;
        let n = normals[v] * sign;
        let dir = PVector::new(n.x, n.y, n.z);
        let q = s.vertices[v];
        let near = nb.rings(&[v as u32], LOCAL_RINGS);
        let mut travelled = 0.0;
        let mut origin = PPoint::new(q.x, q.y, q.z) + dir * eps;
        for _ in 0..8 {
            let Some(hit) =
                mesh.cast_local_ray_and_get_normal(&Ray::new(origin, dir), reach, false)
            else {
                return f64::INFINITY;
            };
            let t = hit.time_of_impact;
            let face = match hit.feature {
                parry3d_f64::shape::FeatureId::Face(f) => Some(if f >= nt { f - nt } else { f }),
                _ => None,
            };
            // a local face met head-on is the other side of a fin: it counts
            // (parry turns the hit normal against the ray: use the face's own)
            let facing = face.is_some_and(|f| {
                let n = s.face_normal_scaled(f as usize);
                n.norm() > 0.0
                    && n.normalize().dot(&Vector3::new(dir.x, dir.y, dir.z)) < -FIN_FACING
            });
            let local = !facing
                && face.is_some_and(|f| s.triangles[f as usize].iter().any(|x| near.contains(x)));
            travelled += t + eps;
            if !local {
                return travelled;
            }
            origin = origin + dir * (t + eps);
            if travelled > reach {
                break;
            }
        }
        f64::INFINITY
    }

    /// A ray from an end ring can slip past the open end of a neighbouring
    /// limb: rings also take the free distance of their inner neighbours.
    fn free(&self, v: usize, sign: f64) -> f64 {
        let mut h = self.at(v, sign);
        if self.ring_plane[v].is_some() {
            for &u in self.nb.of(v) {
                if self.ring_plane[u as usize].is_none() {
                    h = h.min(self.at(u as usize, sign));
                }
            }
        }
        h
    }
}

/// The offsets before the wall is built, and why they are short of the
/// thickness where they are.
struct Limits {
    /// Offsets outward and inward along each vertex's direction.
    t_out: Vec<f64>,
    t_in: Vec<f64>,
    /// Each offset's lengthening (its direction's tilt from the normal).
    lean: Vec<f64>,
    /// Vertices limited below the thickness, and which.
    limited: usize,
    limited_flag: Vec<bool>,
    /// The most limited vertex: its fraction of the thickness, and why.
    worst: Option<(f64, usize, &'static str)>,
}

/// Each vertex's offsets, as thick as asked where there is room: limited by
/// the focal distance where the surface curves towards the offset, and by
/// a fraction of the free distance ahead; refused where the wall would be
/// thicker than the tube is wide.
#[allow(clippy::too_many_arguments)]
fn offset_limits(
    s: &Surface,
    nb: &VertexNeighbours,
    normals: &[Vector3<f64>],
    raw: &[Vector3<f64>],
    ring_plane: &[Option<Vector3<f64>>],
    p: &ThickenParams,
    out_amount: f64,
    in_amount: f64,
) -> Result<Limits, ThickenError> {
    let nv = s.vertices.len();
    // free distance ahead along ±normal, by ray casting against the surface
    let ahead = FreeDistance::new(s, nb, normals, ring_plane, p)?;
    let free = |v: usize, sign: f64| ahead.free(v, sign);
    // Where the surface is concave in the offset direction, neighbouring
    // normals converge at the focal distance |e|²/(−e·Δn); an offset beyond
    // it folds the surface over.
    // (largest converging curvature at each vertex, then averaged over the
    // neighbours so that noise does not masquerade as a tight bend)
    // (edges much shorter than the mesh's own, as a cut leaves beside a
    // ring, count as if of a quarter of the mean length: curvature is
    // measured at the mesh's scale, not a sliver's)
    let k_out = convergence(s, nb, normals, 1.0);
    let k_in = convergence(s, nb, normals, -1.0);
    let focal = |v: usize, sign: f64| -> f64 {
        let k = if sign > 0.0 { k_out[v] } else { k_in[v] };
        if k > 0.0 {
            1.0 / k
        } else {
            f64::INFINITY
        }
    };
    // An offset tilted from the surface's normal (in an end's plane at its
    // ring, by smoothing elsewhere) is lengthened so that its normal
    // component is the thickness: the serosa stays parallel to the lumen.
    // Where an end cuts the tube obliquely, an untilted ring offset would
    // pull the serosa down to the lumen there, and with its neighbours'
    // full offsets leave a knife edge between the serosa and the end (a
    // wedge of cells that the solver crushes first). At most 2× (a tilt of
    // 60°).
    let lean: Vec<f64> = (0..nv)
        .map(|v| {
            let c = normals[v].dot(&raw[v]);
            if c.is_finite() && c > 0.0 {
                1.0 / c.max(0.5)
            } else {
                1.0
            }
        })
        .collect();
    let mut t_out: Vec<f64> = lean.iter().map(|l| out_amount * l).collect();
    let mut t_in: Vec<f64> = lean.iter().map(|l| in_amount * l).collect();
    let mut limited = 0;
    let mut limited_flag = vec![false; nv];
    let mut worst: Option<(f64, usize, &'static str)> = None;
    if in_amount > 0.0 {
        // the wall cannot be thicker than the tube is wide: at a few
        // vertices (a pinch of the lumen) the gap's cap below thins it
        // there; at more, the wall is too thick for the tube
        let pinched: Vec<(f64, usize)> = (0..nv)
            .map(|v| (0.5 * free(v, -1.0), v))
            .filter(|&(r, _)| in_amount >= r)
            .collect();
        if pinched.len() > few_vertices(nv) {
            let (radius, v) = pinched
                .iter()
                .copied()
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap_or((0.0, 0));
            let q = s.vertices[v];
            return Err(ThickenError::ThickerThanRadius {
                thickness: in_amount,
                radius,
                x: q.x,
                y: q.y,
                z: q.z,
            });
        }
    }
    for v in 0..nv {
        let mut lim = false;
        if out_amount > 0.0 {
            let fc = FOCAL_FRACTION * focal(v, 1.0);
            if fc < t_out[v] {
                t_out[v] = fc;
                lim = true;
                if worst.is_none_or(|w| fc / out_amount < w.0) {
                    worst = Some((fc / out_amount, v, "the surface curves too tightly there"));
                }
            }
        }
        if in_amount > 0.0 {
            let fc = FOCAL_FRACTION * focal(v, -1.0);
            if fc < t_in[v] {
                t_in[v] = fc;
                lim = true;
                if worst.is_none_or(|w| fc / in_amount < w.0) {
                    worst = Some((fc / in_amount, v, "the surface curves too tightly there"));
                }
            }
        }
        if out_amount > 0.0 {
            let h = free(v, 1.0);
            // both sides of a narrow gap grow towards each other
            let cap = p.gap_fraction * h;
            if cap < t_out[v] {
                t_out[v] = cap;
                lim = true;
                if worst.is_none_or(|w| cap / out_amount < w.0) {
                    worst = Some((
                        cap / out_amount,
                        v,
                        "another part of the tube is that close",
                    ));
                }
            }
        }
        if in_amount > 0.0 {
            let h = free(v, -1.0);
            // inward, the opposite wall grows towards this one as well
            let cap = p.gap_fraction * h;
            if cap < t_in[v] {
                t_in[v] = cap;
                lim = true;
                if worst.is_none_or(|w| cap / in_amount < w.0) {
                    worst = Some((
                        cap / in_amount,
                        v,
                        "the wall is thicker than the local radius",
                    ));
                }
            }
        }
        limited += lim as usize;
        limited_flag[v] = lim;
    }
    Ok(Limits {
        t_out,
        t_in,
        lean,
        limited,
        limited_flag,
        worst,
    })
}

fn thicken_once(
    s: &Surface,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
    p: &ThickenParams,
) -> Result<(Surface, ThickenReport), ThickenError> {
    if !(p.thickness > 0.0 && p.thickness.is_finite()) {
        return Err(ThickenError::BadThickness(p.thickness));
    }
    let nv = s.vertices.len();
    let nb = VertexNeighbours::build(nv, &s.triangles);
    let Directions {
        normals,
        raw,
        ring_plane,
    } = offset_directions(s, &nb, inlet, outlet, p.normal_smoothing);
    // directions and amounts for lumen-side and serosa-side offsets
    let (out_amount, in_amount) = match p.direction {
        Direction::Outward => (p.thickness, 0.0),
        Direction::Inward => (0.0, p.thickness),
        Direction::Centred => (0.5 * p.thickness, 0.5 * p.thickness),
    };
    let Limits {
        mut t_out,
        mut t_in,
        lean,
        mut limited,
        mut limited_flag,
        worst,
    } = offset_limits(
        s,
        &nb,
        &normals,
        &raw,
        &ring_plane,
        p,
        out_amount,
        in_amount,
    )?;
    for t in [&mut t_out, &mut t_in] {
        smooth_limits(s, &nb, t, &lean);
    }
    // A few vertices thinner than `min_fraction` (where two parts of the
    // tube touch, or a crease) do not stop the case: the wall there is as
    // thin as it must be to stay valid, and said. Many are an error.
    let few = few_vertices(nv);
    let thin_now = |t_in: &[f64], t_out: &[f64]| {
        (0..nv)
            .filter(|&v| (t_in[v] + t_out[v]) / lean[v] < p.min_fraction * (out_amount + in_amount))
            .count()
    };
    if let Some((frac, v, why)) = worst {
        if frac < p.min_fraction && thin_now(&t_in, &t_out) > few {
            let q = s.vertices[v];
            return Err(ThickenError::TooThin {
                min: frac * p.thickness,
                target: p.thickness,
                fraction: p.min_fraction,
                x: q.x,
                y: q.y,
                z: q.z,
                why,
            });
        }
    }
    // Build, then look for folds the local limits did not foresee (a
    // concave crease, a pinch): shrink the offset around each intersecting
    // pair of triangles and rebuild, a few times.
    let mut wall = build(s, &normals, &t_in, &t_out, inlet, outlet);
    let mut shrink_rounds = 0;
    loop {
        let bad = self_intersections(&wall, 4096);
        if bad.is_empty() {
            break;
        }
        // folds over a few vertices may shrink further, towards no wall
        let max_rounds = if thin_now(&t_in, &t_out) <= few {
            2 * MAX_SHRINK_ROUNDS
        } else {
            MAX_SHRINK_ROUNDS
        };
        if shrink_rounds >= max_rounds {
            // the shape defeats local thinning: a clear error, not a bad solid
            return Err(fold_error(s, &wall, &bad, &t_in, &t_out, p));
        }
        shrink_rounds += 1;
        shrink_around(s, &nb, &wall, &bad, &lean, &mut t_in, &mut t_out);
        wall = build(s, &normals, &t_in, &t_out, inlet, outlet);
    }
    verify(&wall)?;
    for v in 0..nv {
        let want = out_amount + in_amount;
        if (t_in[v] + t_out[v]) / lean[v] < want - 1e-12 && !limited_flag[v] {
            limited_flag[v] = true;
            limited += 1;
        }
    }
    let worst_now = (0..nv)
        .map(|v| ((t_in[v] + t_out[v]) / lean[v] / (out_amount + in_amount), v))
        .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a });
    let below = thin_now(&t_in, &t_out);
    if worst_now.0 < p.min_fraction && below > few {
        let q = s.vertices[worst_now.1];
        return Err(ThickenError::TooThin {
            min: worst_now.0 * p.thickness,
            target: p.thickness,
            fraction: p.min_fraction,
            x: q.x,
            y: q.y,
            z: q.z,
            why: if shrink_rounds > 0 && worst.is_none_or(|w| w.0 > worst_now.0) {
                "the offset surface folds over itself there"
            } else {
                worst
                    .map(|w| w.2)
                    .unwrap_or("the offset surface folds over itself there")
            },
        });
    }
    let report = report_of(s, &wall, p, &t_in, &t_out, &lean, limited, below);
    Ok((wall, report))
}
/// The error of an offset that still folds after the shrink rounds: the
/// input surface crossing itself where two faces of its own copy in the
/// wall intersect, else a wall too thin at the first fold.
fn fold_error(
    s: &Surface,
    wall: &Surface,
    bad: &[(usize, usize)],
    t_in: &[f64],
    t_out: &[f64],
    p: &ThickenParams,
) -> ThickenError {
    let f = bad.first().map_or(0, |b| b.0);
    // faces of the input's own copy crossing each other (of the first 2·F,
    // the even ones are the lumen's, the odd ones the serosa's): the input
    // surface passes through itself there. The copy that was offset (the
    // lumen of an inward wall, both of a centred one) crossing itself is a
    // fold of the offset, not of the input.
    let input = |f: usize| {
        f < 2 * s.triangles.len()
            && match p.direction {
                Direction::Outward => f % 2 == 0,
                Direction::Inward => f % 2 == 1,
                Direction::Centred => false,
            }
    };
    if let Some(&(f, _)) = bad.iter().find(|&&(f, g)| input(f) && input(g)) {
        let q = s.triangle_points(f / 2)[0];
        return ThickenError::SurfaceCrossesItself {
            x: q.x,
            y: q.y,
            z: q.z,
        };
    }
    let v = wall.triangles[f][0] as usize % s.vertices.len();
    let q = s.vertices[v];
    ThickenError::TooThin {
        min: t_in[v] + t_out[v],
        target: p.thickness,
        fraction: p.min_fraction,
        x: q.x,
        y: q.y,
        z: q.z,
        why: "the offset surface still folds over itself there after local thinning",
    }
}

/// One shrink round: the offsets at the vertices of each intersecting pair
/// of the wall's triangles `bad` and their neighbours to 0.6 of what they
/// were, graded back into the wall.
fn shrink_around(
    s: &Surface,
    nb: &VertexNeighbours,
    wall: &Surface,
    bad: &[(usize, usize)],
    lean: &[f64],
    t_in: &mut [f64],
    t_out: &mut [f64],
) {
    let nv = s.vertices.len();
    let mut hit = vec![false; nv];
    for &(f, g) in bad {
        for t in [f, g] {
            for &w in &wall.triangles[t] {
                let v = w as usize % nv;
                hit[v] = true;
                for &u in nb.of(v) {
                    hit[u as usize] = true;
                }
            }
        }
    }
    for v in 0..nv {
        if hit[v] {
            t_out[v] *= 0.6;
            t_in[v] *= 0.6;
        }
    }
    for t in [t_out, t_in] {
        along_normal(t, lean, |t| limit_slope(s, &nb, t, MAX_SLOPE));
    }
}

/// The report of a wall built with offsets `t_in`, `t_out` (leaning by
/// `lean`), `limited` vertices of which were limited and `below` below
/// `min_fraction`.
#[allow(clippy::too_many_arguments)]
fn report_of(
    s: &Surface,
    wall: &Surface,
    p: &ThickenParams,
    t_in: &[f64],
    t_out: &[f64],
    lean: &[f64],
    limited: usize,
    below: usize,
) -> ThickenReport {
    let nv = s.vertices.len();
    // the thickness along the surface's normal
    let thick: Vec<f64> = (0..nv).map(|v| (t_in[v] + t_out[v]) / lean[v]).collect();
    ThickenReport {
        target_thickness_cm: p.thickness,
        min_thickness_cm: thick.iter().copied().fold(f64::INFINITY, f64::min),
        thinnest_at: {
            let v = (0..nv)
                .min_by(|&a, &b| thick[a].total_cmp(&thick[b]))
                .unwrap_or(0);
            let q = s.vertices.get(v).copied().unwrap_or_else(Point3::origin);
            [q.x, q.y, q.z]
        },
        max_thickness_cm: thick.iter().copied().fold(0.0, f64::max),
        mean_thickness_cm: thick.iter().sum::<f64>() / nv.max(1) as f64,
        limited_vertices: limited,
        below_min_fraction: below,
        under_half: thick.iter().filter(|&&t| t < 0.5 * p.thickness).count(),
        fins_blunted: 0,
        volume_cm3: wall.signed_volume(),
        triangles: wall.triangles.len(),
        groups: wall
            .groups
            .iter()
            .cloned()
            .zip(wall.group_face_counts())
            .collect(),
    }
}

/// How fast the wall's thickness may change along the surface where it
/// was thinned: by at most this much per unit length (a serosa tilted at
/// most 27° from the lumen). A thin spot beside full-thickness columns
/// shears the prisms between them into slivers, the cells the solver
/// crushes first.
pub const MAX_SLOPE: f64 = 0.5;

/// Thin `t` (a thickness along the normal at each vertex) wherever it
/// rises faster than `slope` along the surface's edges, never raising it:
/// the largest field at most `t` with t_u ≤ t_v + slope·|x_u − x_v| on
/// every edge, a distance transform from the thin places (Dijkstra).
fn limit_slope(s: &Surface, nb: &VertexNeighbours, t: &mut [f64], slope: f64) {
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;
    // non-negative floats order as their bits
    let key = |x: f64| x.max(0.0).to_bits();
    let mut heap: BinaryHeap<Reverse<(u64, usize)>> =
        (0..t.len()).map(|v| Reverse((key(t[v]), v))).collect();
    let mut done = vec![false; t.len()];
    while let Some(Reverse((k, v))) = heap.pop() {
        if done[v] || k != key(t[v]) {
            continue;
        }
        done[v] = true;
        for &u in nb.of(v) {
            let u = u as usize;
            let cap = t[v] + slope * (s.vertices[u] - s.vertices[v]).norm();
            if !done[u] && cap < t[u] {
                t[u] = cap;
                heap.push(Reverse((key(cap), u)));
            }
        }
    }
}

/// How many vertices may be thinner than `min_fraction` of the target
/// without failing the case: 1 % of them, at least 25.
pub fn few_vertices(n: usize) -> usize {
    (n / 100).max(25)
}

/// Rings around a vertex whose faces do not count as "another part".
const LOCAL_RINGS: usize = 2;

/// Turn normals that are (nearly) behind one of their faces towards it
/// until every face of the vertex is seen at VISIBLE or better; ring
/// vertices stay in their plane. Returns the vertices where no direction
/// was found (fins: faces almost back to back).
fn make_visible(
    s: &Surface,
    normals: &mut [Vector3<f64>],
    ring_plane: &[Option<Vector3<f64>>],
) -> Vec<usize> {
    let nv = normals.len();
    let mut faces_of: Vec<Vec<Vector3<f64>>> = vec![Vec::new(); nv];
    for f in 0..s.triangles.len() {
        let n = s.face_normal_scaled(f);
        if n.norm() > 0.0 {
            for &v in &s.triangles[f] {
                faces_of[v as usize].push(n.normalize());
            }
        }
    }
    let mut invisible = Vec::new();
    for v in 0..nv {
        let fs = &faces_of[v];
        if fs.is_empty() {
            continue;
        }
        let (n, seen) = visible_direction(normals[v], fs, VISIBLE, ring_plane[v]);
        if seen < 0.05 {
            invisible.push(v);
        }
        normals[v] = n;
    }
    invisible
}

/// Offset directions see every face of their vertex at least this well
/// (cosine).
const VISIBLE: f64 = 0.2;

/// A neighbouring face hit with −cos(angle to the ray) above this is the
/// far side of a fin, not a local wrinkle.
const FIN_FACING: f64 = 0.5;

/// Offsets stay below this fraction of the focal distance.
const FOCAL_FRACTION: f64 = 0.9;

/// Most thinning rounds before giving up.
const MAX_SHRINK_ROUNDS: usize = 8;

/// Where an end cuts the tube obliquely, the offsets near its ring on the
/// acute side point out through the end's plane: the serosa there would
/// have to fold back to meet the ring, leaving a knife edge between the
/// serosa and the end (cells the solver crushes first). Within twice the
/// wall's thickness of an end, the offset `a` of vertex `v` is sheared
/// along the surface, away from the end, until the copy lies at least half
/// as deep inside the end's plane as the vertex itself: the prisms there
/// lean, and the serosa meets the end at the lumen's own angle.
fn end_shear(
    s: &Surface,
    v: usize,
    a: &Vector3<f64>,
    thickness: f64,
    inlet: &TubeEnd,
    outlet: &TubeEnd,
) -> Vector3<f64> {
    let mut shear = Vector3::zeros();
    if !(thickness > 0.0) || a.norm() == 0.0 {
        return shear;
    }
    let reach = 2.0 * thickness;
    let q = s.vertices[v];
    for e in [inlet, outlet] {
        let axis = Vector3::from(e.normal);
        let rel = q - Point3::from(e.centre);
        let depth = -rel.dot(&axis);
        // near this end: within reach of its plane, and of its ring
        if !(0.0..reach).contains(&depth) || (rel + axis * depth).norm() > 1.5 * e.radius + reach {
            continue;
        }
        let allowed = thickness * depth / reach;
        let out = (a + shear).dot(&axis);
        if out <= allowed {
            continue;
        }
        // along the surface away from the end
        let n = a.normalize();
        let w = -axis + n * n.dot(&axis);
        let towards = w.dot(&axis);
        if w.norm() < 1e-6 || towards >= -1e-9 {
            continue;
        }
        // where the wall runs nearly along the end's plane, w is short and
        // the shear that would reach `allowed` long: at most half the
        // thickness (a lean of 27°), so that no prism is sheared flat
        let mut step = w * ((allowed - out) / towards);
        let cap = 0.5 * thickness;
        if step.norm() > cap {
            step *= cap / step.norm();
        }
        shear += step;
    }
    shear
}

/// The wall solid for given offsets (lumen copy, serosa copy, end annuli).
fn build(
    s: &Surface,
    normals: &[Vector3<f64>],
    t_in: &[f64],
    t_out: &[f64],
    inlet: &TubeEnd,
    outlet: &TubeEnd,
) -> Surface {
    let nv = s.vertices.len();
    // build the solid: inner copy (lumen) then outer copy (serosa)
    let mut vertices = Vec::with_capacity(2 * nv);
    for v in 0..nv {
        let a = -normals[v] * t_in[v];
        vertices.push(s.vertices[v] + a + end_shear(s, v, &a, t_in[v] + t_out[v], inlet, outlet));
    }
    for v in 0..nv {
        let a = normals[v] * t_out[v];
        vertices.push(s.vertices[v] + a + end_shear(s, v, &a, t_in[v] + t_out[v], inlet, outlet));
    }
    let mut groups = WallGroups::of(s);
    let mut triangles =
        Vec::with_capacity(2 * s.triangles.len() + 2 * (inlet.ring.len() + outlet.ring.len()));
    let mut face_group = Vec::with_capacity(triangles.capacity());
    let off = nv as u32;
    for (f, t) in s.triangles.iter().enumerate() {
        let (gl, gs) = (groups.lumen(f), groups.serosa(f));
        // the lumen faces point into the lumen, out of the wall
        triangles.push([t[0], t[2], t[1]]);
        face_group.push(gl);
        triangles.push([t[0] + off, t[1] + off, t[2] + off]);
        face_group.push(gs);
    }
    for (e, g) in [(inlet, 2u32), (outlet, 3u32)] {
        let k = e.ring.len();
        let axis = Vector3::from(e.normal);
        let mut quads = Vec::with_capacity(2 * k);
        for i in 0..k {
            let (a, b) = (e.ring[i], e.ring[(i + 1) % k]);
            quads.push([a, b, b + off]);
            quads.push([a, b + off, a + off]);
        }
        // orient the annulus to face out of the tube along its axis
        let n0 = {
            let [a, b, c] = quads[0];
            let (pa, pb, pc) = (
                vertices[a as usize],
                vertices[b as usize],
                vertices[c as usize],
            );
            (pb - pa).cross(&(pc - pa))
        };
        let flip = n0.dot(&axis) < 0.0;
        for q in quads {
            triangles.push(if flip { [q[0], q[2], q[1]] } else { q });
            face_group.push(g);
        }
    }
    let mut wall = Surface {
        vertices,
        triangles,
        face_group,
        groups: groups.names,
    };
    wall.remove_unused_vertices();
    wall
}

/// The wall's groups: `lumen`, `serosa`, `inlet`, `outlet` (ids 0–3), then
/// `lumen/<g>` and `serosa/<g>` for each group `g` the user painted on the
/// tube surface, in order of first use.
pub(crate) struct WallGroups<'a> {
    s: &'a Surface,
    pub names: Vec<String>,
}

impl<'a> WallGroups<'a> {
    pub fn of(s: &'a Surface) -> Self {
        WallGroups {
            s,
            names: ["lumen", "serosa", "inlet", "outlet"]
                .map(String::from)
                .to_vec(),
        }
    }
    fn side(&mut self, side: usize, f: usize) -> u32 {
        if self.s.groups.len() <= 1 {
            return side as u32;
        }
        let name = format!(
            "{}/{}",
            self.names[side], self.s.groups[self.s.face_group[f] as usize]
        );
        match self.names.iter().position(|g| *g == name) {
            Some(i) => i as u32,
            None => {
                self.names.push(name);
                (self.names.len() - 1) as u32
            }
        }
    }
    /// The group of the lumen face over tube face `f`.
    pub fn lumen(&mut self, f: usize) -> u32 {
        self.side(0, f)
    }
    /// The group of the serosa face over tube face `f`.
    pub fn serosa(&mut self, f: usize) -> u32 {
        self.side(1, f)
    }
}

/// Closed, consistently and outward oriented, free of self-intersections.
pub fn verify(w: &Surface) -> Result<(), ThickenError> {
    let em = EdgeMap::build(&w.triangles);
    let open = em.boundary_edge_count();
    let nm = em.non_manifold_edge_count();
    if open > 0 || nm > 0 {
        return Err(ThickenError::Invalid(format!(
            "{open} open and {nm} non-manifold edges"
        )));
    }
    let (_, pieces) = crate::topology::face_components(&em, w.triangles.len());
    if pieces != 1 {
        return Err(ThickenError::Invalid(format!(
            "the wall's boundary is {pieces} separate closed surfaces, not one"
        )));
    }
    if !em.is_consistently_oriented_with(&w.triangles) {
        return Err(ThickenError::Invalid("inconsistent orientation".into()));
    }
    if w.signed_volume() <= 0.0 {
        return Err(ThickenError::Invalid("non-positive volume".into()));
    }
    if let Some((a, b)) = first_self_intersection(w) {
        let c = w.triangle_points(a)[0];
        return Err(ThickenError::Invalid(format!(
            "triangles {a} and {b} intersect near ({:.2}, {:.2}, {:.2}) cm",
            c.x, c.y, c.z
        )));
    }
    Ok(())
}

/// Thickness of the wall measured from lumen vertex positions: distance of
/// each lumen vertex to the serosa, by projection (for tests and reports).
pub fn measured_thickness(w: &Surface) -> Vec<(Point3<f64>, f64)> {
    let serosa: Vec<usize> = (0..w.triangles.len())
        .filter(|&f| w.groups[w.face_group[f] as usize].starts_with("serosa"))
        .collect();
    let tris: Vec<[u32; 3]> = serosa.iter().map(|&f| w.triangles[f]).collect();
    let Ok(mesh) = crate::mesh::parry_trimesh(&w.vertices, tris) else {
        return vec![];
    };
    let mut lumen_vertices: Vec<u32> = (0..w.triangles.len())
        .filter(|&f| w.groups[w.face_group[f] as usize].starts_with("lumen"))
        .flat_map(|f| w.triangles[f])
        .collect();
    lumen_vertices.sort_unstable();
    lumen_vertices.dedup();
    use parry3d_f64::query::PointQuery;
    lumen_vertices
        .iter()
        .map(|&v| {
            let q = w.vertices[v as usize];
            let pr = mesh.project_local_point(&PPoint::new(q.x, q.y, q.z), false);
            (q, (pr.point - PPoint::new(q.x, q.y, q.z)).norm())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Where the surface touches itself no thinner wall fits: the refusal
    /// says so instead of asking for one.
    #[test]
    fn a_wall_with_no_room_at_all_is_not_told_to_be_thinner() {
        let e = |min: f64| {
            ThickenError::TooThin {
                min,
                target: 0.5,
                fraction: 0.05,
                x: 1.0,
                y: 2.0,
                z: 3.0,
                why: "the lumen's two sides meet there",
            }
            .to_string()
        };
        assert!(e(0.0).contains("touches itself") && e(0.0).contains("open.cut_planes"));
        assert!(!e(0.0).contains("thicken.thickness"));
        assert!(e(0.02).contains("--set thicken.thickness="));
    }
    use crate::open::{open, OpenParams};
    use crate::samples::{generate, SampleParams, Shape};

    #[test]
    fn a_thin_spot_is_graded_into_the_wall_at_most_at_the_slope() {
        // an open tube; one vertex's thickness near zero, the rest 0.5
        let profile: Vec<(f64, f64)> = (0..=40).map(|i| (2.0, 0.25 * i as f64)).collect();
        let s = crate::samples::revolve_z(&profile, 32, None, false);
        let nb = VertexNeighbours::build(s.vertices.len(), &s.triangles);
        let full = 0.5;
        let mut t = vec![full; s.vertices.len()];
        let spot = 20 * 32 + 5;
        t[spot] = 0.01;
        let before = t.clone();
        limit_slope(&s, &nb, &mut t, MAX_SLOPE);
        // never raised; the spot stays; every edge within the slope
        assert!(t.iter().zip(&before).all(|(a, b)| a <= b));
        assert_eq!(t[spot], 0.01);
        for v in 0..t.len() {
            for &u in nb.of(v) {
                let e = (s.vertices[u as usize] - s.vertices[v]).norm();
                assert!(t[u as usize] <= t[v] + MAX_SLOPE * e + 1e-12, "{v}-{u}");
            }
        }
        // the largest such field: a vertex is as thick as the slope allows
        // along the mesh's edges from the spot (a distance transform), and
        // at full thickness once the spot is (0.5 − 0.01)/0.5 ≈ 1 cm away
        let mut d = vec![f64::INFINITY; t.len()];
        d[spot] = 0.0;
        let mut changed = true;
        while changed {
            changed = false;
            for v in 0..t.len() {
                for &u in nb.of(v) {
                    let via = d[u as usize] + (s.vertices[u as usize] - s.vertices[v]).norm();
                    if via < d[v] - 1e-15 {
                        d[v] = via;
                        changed = true;
                    }
                }
            }
        }
        for v in 0..t.len() {
            let want = (0.01 + MAX_SLOPE * d[v]).min(full);
            assert!((t[v] - want).abs() < 1e-12, "{v}: {} vs {want}", t[v]);
        }
        let thinned = t.iter().filter(|&&x| x < full).count();
        assert!(thinned > 1 && thinned < t.len() / 10, "{thinned}");
    }

    fn wall_of(
        p: &SampleParams,
        t: &ThickenParams,
    ) -> Result<(Surface, ThickenReport, crate::samples::Sample), ThickenError> {
        let sample = generate(p).unwrap();
        let mut s = sample.surface.clone();
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let (w, r) = thicken(&s, &ends.inlet, &ends.outlet, t)?;
        Ok((w, r, sample))
    }

    #[test]
    fn straight_colon_wall_matches_the_annulus() {
        let p = SampleParams {
            length: 12.0,
            edge: 0.3,
            ..Shape::Colon.defaults()
        };
        let (w, r, _) = wall_of(&p, &ThickenParams::default()).unwrap();
        // polygonal annulus volume: pi (ro^2 - ri^2) L, within 2 %
        let exact = std::f64::consts::PI * (3.0f64.powi(2) - 2.5f64.powi(2)) * 12.0;
        assert!(
            (r.volume_cm3 / exact - 1.0).abs() < 0.02,
            "{} vs {exact}",
            r.volume_cm3
        );
        assert_eq!(r.limited_vertices, 0);
        for (q, t) in measured_thickness(&w) {
            if q.x > 1.0 && q.x < 11.0 {
                assert!((t / 0.5 - 1.0).abs() < 0.05, "thickness {t} at {q:?}");
            }
        }
        let counts = w.group_face_counts();
        assert_eq!(&w.groups[..4], ["lumen", "serosa", "inlet", "outlet"]);
        assert!(counts.iter().all(|&c| c > 0));
    }

    /// A scrap beside the wall (a closed bubble a cut left behind) is not
    /// part of one solid: gmsh would leave it unmeshed.
    #[test]
    fn two_separate_closed_surfaces_are_not_a_wall() {
        let a = crate::samples::test_cube();
        assert_eq!(verify(&a), Ok(()));
        let mut two = a.clone();
        let off = a.vertices.len() as u32;
        two.vertices
            .extend(a.vertices.iter().map(|p| p + Vector3::new(5.0, 0.0, 0.0)));
        two.triangles
            .extend(a.triangles.iter().map(|t| t.map(|v| v + off)));
        two.face_group.extend(a.face_group.iter().copied());
        match verify(&two) {
            Err(ThickenError::Invalid(m)) => {
                assert!(m.contains("2 separate closed surfaces"), "{m}")
            }
            r => panic!("{r:?}"),
        }
    }

    #[test]
    fn fins_are_blunted_where_they_are_and_nowhere_else() {
        // a straight open colon with a blade pushed into its lumen: faces
        // almost back to back along it (a fin)
        let p = SampleParams {
            capped: false,
            ..Shape::Colon.defaults()
        };
        let sample = generate(&p).unwrap();
        let mut s = sample.surface.clone();
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let h = s.mean_edge_length();
        let blade: Vec<usize> = (0..s.vertices.len())
            .filter(|&v| {
                let q = s.vertices[v];
                (q.x - 0.5 * p.length).abs() < 2.0 && q.y.abs() < 1e-6 && q.z > 0.0
            })
            .collect();
        assert!(blade.len() >= 3, "{}", blade.len());
        for &v in &blade {
            s.vertices[v].z -= 4.0 * h;
        }
        let fins = fin_vertices(&s);
        assert!(!fins.is_empty());
        assert!(fins
            .iter()
            .all(|&v| (s.vertices[v].x - 0.5 * p.length).abs() < 2.0 + 2.0 * h));
        let (b, moved) = blunt_fins(&s, &ends.inlet, &ends.outlet).expect("blunted");
        assert!(moved > 0);
        assert!(fin_vertices(&b).len() < fins.len());
        for v in 0..s.vertices.len() {
            let far = (s.vertices[v].x - 0.5 * p.length).abs() > 2.0 + 8.0 * h;
            if far {
                assert_eq!(
                    b.vertices[v], s.vertices[v],
                    "vertex {v} far from the fin moved"
                );
            }
        }
        for e in [&ends.inlet, &ends.outlet] {
            for &v in &e.ring {
                assert_eq!(b.vertices[v as usize], s.vertices[v as usize]);
            }
        }
        // the blunted tube still makes a valid wall
        let t = ThickenParams {
            thickness: 0.5,
            ..Default::default()
        };
        let (w, _) = thicken(&b, &ends.inlet, &ends.outlet, &t).unwrap();
        verify(&w).unwrap();
        // a surface without fins has nothing to blunt
        let clean = sample.surface.clone();
        assert!(fin_vertices(&clean).is_empty());
    }

    #[test]
    fn every_sample_gives_a_valid_wall_capped_and_open_with_noise() {
        for &shape in Shape::ALL {
            for capped in [true, false] {
                let p = SampleParams {
                    capped,
                    noise: if capped { 0.0 } else { 0.01 },
                    ..shape.defaults()
                };
                let t = ThickenParams {
                    thickness: 0.3,
                    ..Default::default()
                };
                let (w, r, _) =
                    wall_of(&p, &t).unwrap_or_else(|e| panic!("{shape:?} capped {capped}: {e}"));
                verify(&w).unwrap();
                assert!(r.min_thickness_cm > 0.0);
            }
        }
    }

    #[test]
    fn close_u_loop_limbs_shrink_the_wall_locally_or_fail_clearly() {
        // lumens 0.8 cm apart: a 0.5 cm wall on each limb cannot fit, and
        // the inside of the bend has a radius of only 0.4 cm
        let p = SampleParams {
            gap: 0.8,
            ..Shape::ULoop.defaults()
        };
        let (w, r, _) = wall_of(
            &p,
            &ThickenParams {
                thickness: 0.5,
                min_fraction: 0.3,
                ..Default::default()
            },
        )
        .unwrap();
        verify(&w).unwrap();
        assert!(r.limited_vertices > 0);
        assert!(
            r.min_thickness_cm < 0.5 * 0.8 && r.min_thickness_cm > 0.15,
            "{r:?}"
        );
        assert!((r.max_thickness_cm - 0.5).abs() < 1e-9);
        // asked not to go below 90 % of the target, it refuses clearly
        let e = wall_of(
            &p,
            &ThickenParams {
                thickness: 0.5,
                min_fraction: 0.9,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(matches!(e, ThickenError::TooThin { .. }), "{e}");
    }

    #[test]
    fn inward_wall_thicker_than_the_radius_is_an_error() {
        let p = SampleParams {
            length: 10.0,
            edge: 0.4,
            ..Shape::Colon.defaults()
        };
        let e = wall_of(
            &p,
            &ThickenParams {
                thickness: 3.0,
                direction: Direction::Inward,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(matches!(e, ThickenError::ThickerThanRadius { .. }), "{e}");
    }

    /// Which copy of the tube folds decides the error: two faces of the
    /// input's own copy crossing (the lumen of an outward wall, the serosa
    /// of an inward one) are the input passing through itself; the offset
    /// copy crossing itself is a wall too thin there. (An inward wall's
    /// folded lumen was once reported as the input crossing itself, which
    /// repair had found it did not.)
    #[test]
    fn a_fold_is_the_inputs_crossing_only_on_the_inputs_own_copy() {
        let p = SampleParams {
            length: 6.0,
            edge: 0.5,
            ..Shape::Colon.defaults()
        };
        let (wall, _, sample) = wall_of(&p, &ThickenParams::default()).unwrap();
        let s = &sample.surface;
        let nv = s.vertices.len();
        let (t_in, t_out) = (vec![0.0; nv], vec![0.5; nv]);
        // faces 2f (lumen) and 2f + 1 (serosa) of tube triangles 0 and 7
        let lumen_pair = [(0, 14)];
        let serosa_pair = [(1, 15)];
        for (direction, input, offset) in [
            (Direction::Outward, lumen_pair, serosa_pair),
            (Direction::Inward, serosa_pair, lumen_pair),
        ] {
            let p = ThickenParams {
                direction,
                ..Default::default()
            };
            let e = fold_error(s, &wall, &input, &t_in, &t_out, &p);
            assert!(
                matches!(e, ThickenError::SurfaceCrossesItself { .. }),
                "{direction:?}: {e}"
            );
            let e = fold_error(s, &wall, &offset, &t_in, &t_out, &p);
            assert!(
                matches!(e, ThickenError::TooThin { .. }),
                "{direction:?}: {e}"
            );
        }
        // a centred wall offsets both copies
        let p = ThickenParams {
            direction: Direction::Centred,
            ..Default::default()
        };
        for pair in [lumen_pair, serosa_pair] {
            let e = fold_error(s, &wall, &pair, &t_in, &t_out, &p);
            assert!(matches!(e, ThickenError::TooThin { .. }), "{e}");
        }
    }

    /// A pinch of the lumen at one ring (a waist of 0.375 cm radius in a
    /// 2.5 cm colon) narrower than an inward wall is thick: the wall is
    /// thinned there, not refused; the same waist along the whole tube is
    /// a wall thicker than the tube, refused.
    #[test]
    fn an_inward_wall_is_thinned_at_a_pinch_of_the_lumen() {
        let p = SampleParams {
            length: 8.0,
            edge: 0.8,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let waist = |x: f64| 1.0 - 0.85 * (-((x - 4.0) / 0.6).powi(2)).exp();
        let mut pinched = s.clone();
        for q in &mut pinched.vertices {
            let f = waist(q.x);
            q.y *= f;
            q.z *= f;
        }
        let at = |t: f64| ThickenParams {
            thickness: t,
            direction: Direction::Inward,
            ..Default::default()
        };
        let narrow = pinched
            .vertices
            .iter()
            .filter(|q| (q.y * q.y + q.z * q.z).sqrt() <= 0.5)
            .count();
        assert!(
            narrow > 0 && narrow <= few_vertices(s.vertices.len()),
            "{narrow}"
        );
        let (w, r) = thicken(&pinched, &ends.inlet, &ends.outlet, &at(0.5)).unwrap();
        verify(&w).unwrap();
        assert!(r.limited_vertices >= narrow, "{r:?}");
        assert!(
            r.min_thickness_cm < 0.5 && r.min_thickness_cm > 0.1,
            "{r:?}"
        );
        assert!((r.max_thickness_cm - 0.5).abs() < 1e-9, "{r:?}");
        // the waist everywhere
        let mut narrow_tube = s.clone();
        for q in &mut narrow_tube.vertices {
            q.y *= 0.15;
            q.z *= 0.15;
        }
        let e = thicken(&narrow_tube, &ends.inlet, &ends.outlet, &at(0.5)).unwrap_err();
        assert!(matches!(e, ThickenError::ThickerThanRadius { .. }), "{e}");
    }

    /// A cylinder cut by oblique planes (its ends at 31° to the cross
    /// section): the serosa must meet each end at about the lumen's own
    /// angle, not fold down onto the end plane beside the ring.
    #[test]
    fn an_oblique_end_leaves_no_knife_edge_between_the_serosa_and_the_end() {
        let p = SampleParams {
            length: 10.0,
            edge: 0.35,
            capped: false,
            ..Shape::Colon.defaults()
        };
        let mut s = generate(&p).unwrap().surface;
        for v in s.vertices.iter_mut() {
            v.x += 0.85 * v.y;
        }
        let ends = open(&mut s, &OpenParams::default()).unwrap();
        let (w, _) = thicken(&s, &ends.inlet, &ends.outlet, &ThickenParams::default()).unwrap();
        let n = w.vertices.len() / 2;
        // (the end is cut at 40° to the axis) the smallest angle, over the
        // edges from a ring vertex inwards,
        // between the serosa edge and the end plane, against the lumen edge's
        let mut worst = f64::INFINITY;
        for e in [&ends.inlet, &ends.outlet] {
            let axis = Vector3::from(e.normal);
            let ring: std::collections::HashSet<u32> = e.ring.iter().copied().collect();
            for t in &s.triangles {
                for k in 0..3 {
                    let (a, b) = (t[k], t[(k + 1) % 3]);
                    if !ring.contains(&a) || ring.contains(&b) {
                        continue;
                    }
                    let angle = |x: Vector3<f64>| (x.dot(&axis).abs() / x.norm()).asin();
                    let lumen = w.vertices[b as usize] - w.vertices[a as usize];
                    let serosa = w.vertices[b as usize + n] - w.vertices[a as usize + n];
                    worst = worst.min(angle(serosa) / angle(lumen));
                }
            }
        }
        assert!(
            worst > 0.4,
            "serosa edge at {worst:.2} of the lumen edge's angle to the end"
        );
        // and the layered wall on it needs no untangling
        let prisms = crate::layers::prisms(&w).unwrap();
        let l = prisms.layered(3).unwrap();
        assert_eq!(l.moved, 0);
        let min_ratio = l
            .tets
            .iter()
            .map(|t| crate::msh::radius_ratio(&t.map(|v| l.vertices[v as usize])))
            .fold(f64::INFINITY, f64::min);
        // cells in the acute corner between a 40° end and the wall are wedges
        assert!(min_ratio > 0.05, "{min_ratio}");
    }

    #[test]
    fn painted_groups_survive_on_lumen_and_serosa() {
        let p = SampleParams {
            length: 10.0,
            edge: 0.4,
            bands: 2,
            ..Shape::Colon.defaults()
        };
        let (w, _, _) = wall_of(&p, &ThickenParams::default()).unwrap();
        for g in [
            "lumen/band1",
            "lumen/band2",
            "serosa/band1",
            "serosa/band2",
            "inlet",
            "outlet",
        ] {
            let i = w
                .groups
                .iter()
                .position(|x| x == g)
                .unwrap_or_else(|| panic!("{g} missing: {:?}", w.groups));
            assert!(w.group_face_counts()[i] > 0, "{g} empty");
        }
    }
}
