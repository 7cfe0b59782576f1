//! Idealised lumen surfaces: the geometries of the reference experiments and
//! of the tests, each with its analytic centreline.
//!
//! A surface is swept by placing circles along the centreline in a
//! rotation-minimising frame (double reflection, Wang et al. 2008), so the
//! triangulation does not twist on curved or non-planar tubes. Ends are
//! either open or capped by flat discs, as segmentations cap them.

use crate::surface::Surface;
use nalgebra::{Point3, Vector3};
use std::f64::consts::PI;

crate::choice! {
    /// The shapes `pipeline sample` generates (`geometry.sample`).
    pub enum Shape {
        /// Straight tube along +x (the colon of the reference experiments).
        Colon = "colon",
        /// Planar arc (duodenum-like C).
        CLoop = "c-loop",
        /// Two parallel limbs joined by a half circle, a small gap apart.
        ULoop = "u-loop",
        /// Helical tube (non-planar, constant curvature and torsion).
        Helix = "helix",
    }
}

impl Shape {
    pub fn from_name(s: &str) -> Option<Shape> {
        Shape::ALL.iter().copied().find(|k| k.name() == s)
    }

    pub fn describe(self) -> &'static str {
        match self {
            Shape::Colon => "straight tube along +x (default L 50 cm, Ø 5 cm)",
            Shape::CLoop => "planar 270° arc, duodenum-like (default Ø 2.8 cm, bend radius 4 cm)",
            Shape::ULoop => "two parallel limbs joined by a half circle, lumens 1 cm apart",
            Shape::Helix => "helical tube, 1.5 turns (non-planar: curvature and torsion)",
        }
    }

    /// Default parameters of each shape (cm).
    pub fn defaults(self) -> SampleParams {
        let base = SampleParams {
            shape: self,
            radius: 2.5,
            length: 50.0,
            bend_radius: 4.0,
            angle_deg: 270.0,
            gap: 1.0,
            pitch: 6.0,
            turns: 1.5,
            capped: true,
            edge: 0.25,
            noise: 0.0,
            seed: 1,
            bands: 0,
        };
        match self {
            Shape::Colon => base,
            Shape::CLoop => SampleParams {
                radius: 1.4,
                edge: 0.15,
                ..base
            },
            Shape::ULoop => SampleParams {
                radius: 1.5,
                length: 10.0,
                edge: 0.15,
                ..base
            },
            Shape::Helix => SampleParams {
                radius: 1.0,
                bend_radius: 4.0,
                edge: 0.12,
                ..base
            },
        }
    }
}

/// Parameters of a generated tube; lengths in cm. Also the `[geometry]`
/// section of a case's parameters (the shape is its `sample`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleParams {
    #[serde(rename = "sample")]
    pub shape: Shape,
    /// Lumen radius.
    pub radius: f64,
    /// Colon: tube length. U-loop: length of each straight limb.
    pub length: f64,
    /// C-loop: radius of the arc. Helix: radius of the helix.
    pub bend_radius: f64,
    /// C-loop: angle swept by the arc, degrees.
    pub angle_deg: f64,
    /// U-loop: distance between the two limbs' lumen surfaces.
    pub gap: f64,
    /// Helix: rise per turn.
    pub pitch: f64,
    /// Helix: number of turns.
    pub turns: f64,
    /// Close both ends with flat discs.
    pub capped: bool,
    /// Target triangle edge length.
    pub edge: f64,
    /// Amplitude of the uniform random offset added to every coordinate.
    pub noise: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Paint the surface in this many equal bands along the centreline,
    /// groups `band1`, `band2`, … (0 or 1: a single group `surface`; not a
    /// case parameter, 0 there).
    #[serde(default)]
    pub bands: usize,
}

/// Why a set of sample parameters cannot make a tube.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SampleError {
    #[error("`{name}` must be a positive finite number, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    #[error("`edge` {edge} cm is too coarse for radius {radius} cm: use at most {max:.3} cm")]
    TooCoarse { edge: f64, radius: f64, max: f64 },
    #[error(
        "`edge` {edge} cm would make {triangles} triangles; use a coarser edge (limit 20 million)"
    )]
    TooFine { edge: f64, triangles: f64 },
    #[error("the bend radius {bend} cm must exceed the tube radius {radius} cm, or the tube folds through itself")]
    BendTooTight { bend: f64, radius: f64 },
    #[error("a {angle}° arc closes on itself; use at most 340°")]
    ArcTooLong { angle: f64 },
    #[error("the helix pitch {pitch} cm must exceed the tube diameter {diameter} cm, or the turns overlap")]
    PitchTooSmall { pitch: f64, diameter: f64 },
}

/// The analytic centreline of a sample, parametrised by arc length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Centreline {
    Straight { length: f64 },
    Arc { bend: f64, angle: f64 },
    U { limb: f64, bend: f64 },
    Helix { radius: f64, pitch: f64, turns: f64 },
}

impl Centreline {
    pub fn of(p: &SampleParams) -> Centreline {
        match p.shape {
            Shape::Colon => Centreline::Straight { length: p.length },
            Shape::CLoop => Centreline::Arc {
                bend: p.bend_radius,
                angle: p.angle_deg.to_radians(),
            },
            Shape::ULoop => Centreline::U {
                limb: p.length,
                bend: p.radius + 0.5 * p.gap,
            },
            Shape::Helix => Centreline::Helix {
                radius: p.bend_radius,
                pitch: p.pitch,
                turns: p.turns,
            },
        }
    }

    pub fn length(&self) -> f64 {
        match *self {
            Centreline::Straight { length } => length,
            Centreline::Arc { bend, angle } => bend * angle,
            Centreline::U { limb, bend } => 2.0 * limb + PI * bend,
            Centreline::Helix {
                radius,
                pitch,
                turns,
            } => turns * (4.0 * PI * PI * radius * radius + pitch * pitch).sqrt(),
        }
    }

    /// Point and unit tangent at arc length `s`.
    pub fn eval(&self, s: f64) -> (Point3<f64>, Vector3<f64>) {
        match *self {
            Centreline::Straight { .. } => (Point3::new(s, 0.0, 0.0), Vector3::x()),
            Centreline::Arc { bend, .. } => {
                // starts at (0, -bend) heading +x, turning left about (0,0)
                let a = s / bend - PI / 2.0;
                (
                    Point3::new(bend * a.cos(), bend * a.sin(), 0.0),
                    Vector3::new(-a.sin(), a.cos(), 0.0),
                )
            }
            Centreline::U { limb, bend } => {
                if s <= limb {
                    (Point3::new(s, 0.0, 0.0), Vector3::x())
                } else if s <= limb + PI * bend {
                    let a = (s - limb) / bend - PI / 2.0;
                    (
                        Point3::new(limb + bend * a.cos(), bend + bend * a.sin(), 0.0),
                        Vector3::new(-a.sin(), a.cos(), 0.0),
                    )
                } else {
                    let d = s - limb - PI * bend;
                    (Point3::new(limb - d, 2.0 * bend, 0.0), -Vector3::x())
                }
            }
            Centreline::Helix { radius, pitch, .. } => {
                let c = pitch / (2.0 * PI);
                let k = (radius * radius + c * c).sqrt();
                let t = s / k;
                (
                    Point3::new(radius * t.cos(), radius * t.sin(), c * t),
                    Vector3::new(-radius * t.sin(), radius * t.cos(), c) / k,
                )
            }
        }
    }

    /// Curvature κ at arc length `s`.
    pub fn curvature(&self, s: f64) -> f64 {
        match *self {
            Centreline::Straight { .. } => 0.0,
            Centreline::Arc { bend, .. } => 1.0 / bend,
            Centreline::U { limb, bend } => {
                if s > limb && s < limb + PI * bend {
                    1.0 / bend
                } else {
                    0.0
                }
            }
            Centreline::Helix { radius, pitch, .. } => {
                let c = pitch / (2.0 * PI);
                radius / (radius * radius + c * c)
            }
        }
    }

    /// Distance from `p` to the centreline (dense sampling plus local
    /// refinement; accurate to ~1e-9 of the length).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.project(p).1
    }

    /// Arc length of the centreline point nearest `p`, and the distance.
    pub fn project(&self, p: &Point3<f64>) -> (f64, f64) {
        let len = self.length();
        let n = 2000;
        let mut best = (f64::INFINITY, 0.0);
        for i in 0..=n {
            let s = len * i as f64 / n as f64;
            let d = (self.eval(s).0 - p).norm();
            if d < best.0 {
                best = (d, s);
            }
        }
        // golden-section refinement around the best sample
        let (mut a, mut b) = (
            (best.1 - len / n as f64).max(0.0),
            (best.1 + len / n as f64).min(len),
        );
        let g = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..60 {
            let c = b - g * (b - a);
            let d = a + g * (b - a);
            if (self.eval(c).0 - p).norm() < (self.eval(d).0 - p).norm() {
                b = d;
            } else {
                a = c;
            }
        }
        let s = 0.5 * (a + b);
        let d = (self.eval(s).0 - p).norm();
        if d <= best.0 {
            (s, d)
        } else {
            (best.1, best.0)
        }
    }
}

/// A generated tube and its analytic centreline.
#[derive(Debug, Clone)]
pub struct Sample {
    pub surface: Surface,
    pub centreline: Centreline,
    pub params: SampleParams,
}

fn check(p: &SampleParams) -> Result<(), SampleError> {
    let pos = |name, value: f64| {
        if value > 0.0 && value.is_finite() {
            Ok(())
        } else {
            Err(SampleError::NotPositive { name, value })
        }
    };
    pos("radius", p.radius)?;
    pos("edge", p.edge)?;
    match p.shape {
        Shape::Colon => pos("length", p.length)?,
        Shape::CLoop => {
            pos("bend_radius", p.bend_radius)?;
            pos("angle_deg", p.angle_deg)?;
            if p.angle_deg > 340.0 {
                return Err(SampleError::ArcTooLong { angle: p.angle_deg });
            }
            if p.bend_radius <= p.radius {
                return Err(SampleError::BendTooTight {
                    bend: p.bend_radius,
                    radius: p.radius,
                });
            }
        }
        Shape::ULoop => {
            pos("length", p.length)?;
            pos("gap", p.gap)?;
        }
        Shape::Helix => {
            pos("bend_radius", p.bend_radius)?;
            pos("pitch", p.pitch)?;
            pos("turns", p.turns)?;
            if p.bend_radius <= p.radius {
                return Err(SampleError::BendTooTight {
                    bend: p.bend_radius,
                    radius: p.radius,
                });
            }
            if p.pitch <= 2.0 * p.radius {
                return Err(SampleError::PitchTooSmall {
                    pitch: p.pitch,
                    diameter: 2.0 * p.radius,
                });
            }
        }
    }
    if !(p.noise >= 0.0 && p.noise.is_finite()) {
        return Err(SampleError::NotPositive {
            name: "noise",
            value: p.noise,
        });
    }
    let max = 2.0 * PI * p.radius / 8.0;
    if p.edge > max {
        return Err(SampleError::TooCoarse {
            edge: p.edge,
            radius: p.radius,
            max,
        });
    }
    let len = Centreline::of(p).length();
    let tris = 2.0 * (2.0 * PI * p.radius / p.edge) * (len / p.edge);
    if tris > 2.0e7 {
        return Err(SampleError::TooFine {
            edge: p.edge,
            triangles: tris,
        });
    }
    Ok(())
}

/// Generate the lumen surface of a sample.
pub fn generate(p: &SampleParams) -> Result<Sample, SampleError> {
    check(p)?;
    let cl = Centreline::of(p);
    let len = cl.length();
    let segments = ((2.0 * PI * p.radius / p.edge).round() as usize).max(8);
    // rings at a spacing matching the circumferential edge, so triangles are
    // close to equilateral
    let h = 2.0 * PI * p.radius / segments as f64 * 0.866;
    let rings = ((len / h).round() as usize).max(1) + 1;

    // rotation-minimising frame by double reflection
    let mut centres = Vec::with_capacity(rings);
    let mut tangents = Vec::with_capacity(rings);
    for i in 0..rings {
        let s = len * i as f64 / (rings - 1) as f64;
        let (c, t) = cl.eval(s);
        centres.push(c);
        tangents.push(t);
    }
    let t0 = tangents[0];
    let frames = crate::curve::rotation_minimising_frames(
        &centres,
        &tangents,
        crate::curve::any_normal(&t0),
    );

    let mut vertices = Vec::with_capacity(rings * segments + 64);
    let mut triangles = Vec::with_capacity(2 * rings * segments);
    for i in 0..rings {
        let t = tangents[i];
        let u = frames[i];
        let v = t.cross(&u);
        for j in 0..segments {
            let phi = 2.0 * PI * j as f64 / segments as f64;
            vertices.push(centres[i] + (u * phi.cos() + v * phi.sin()) * p.radius);
        }
    }
    let id = |i: usize, j: usize| (i * segments + j % segments) as u32;
    for i in 0..rings - 1 {
        for j in 0..segments {
            let (a, b, c, d) = (id(i, j), id(i, j + 1), id(i + 1, j), id(i + 1, j + 1));
            triangles.push([a, b, c]);
            triangles.push([b, d, c]);
        }
    }
    if p.capped {
        let first: Vec<u32> = (0..segments).map(|j| id(0, j)).collect();
        let last: Vec<u32> = (0..segments).map(|j| id(rings - 1, j)).collect();
        // outward normal at the start is -t, at the end +t
        cap(
            &mut vertices,
            &mut triangles,
            &first,
            centres[0],
            -tangents[0],
            p.edge,
        );
        cap(
            &mut vertices,
            &mut triangles,
            &last,
            centres[rings - 1],
            tangents[rings - 1],
            p.edge,
        );
    }
    let side_faces = triangles.len().min(2 * (rings - 1) * segments);
    let mut surface = Surface::new(vertices, triangles);
    if p.bands > 1 {
        surface.groups = (1..=p.bands).map(|b| format!("band{b}")).collect();
        for f in 0..surface.triangles.len() {
            let band = if f < side_faces {
                let ring = f / (2 * segments);
                ring * p.bands / (rings - 1)
            } else {
                // caps: first cap after the side faces belongs to the first band
                let first_cap = f < side_faces + (surface.triangles.len() - side_faces) / 2;
                if first_cap {
                    0
                } else {
                    p.bands - 1
                }
            };
            surface.face_group[f] = band.min(p.bands - 1) as u32;
        }
    }
    let vertices = &mut surface.vertices;
    if p.noise > 0.0 {
        let mut rng = fastrand::Rng::with_seed(p.seed);
        for q in vertices.iter_mut() {
            for k in 0..3 {
                q[k] += p.noise * (2.0 * rng.f64() - 1.0);
            }
        }
    }
    Ok(Sample {
        surface,
        centreline: cl,
        params: *p,
    })
}

/// Close a ring of vertices with a flat disc of concentric rings whose
/// faces point along `outward`.
fn cap(
    vertices: &mut Vec<Point3<f64>>,
    triangles: &mut Vec<[u32; 3]>,
    ring: &[u32],
    centre: Point3<f64>,
    outward: Vector3<f64>,
    edge: f64,
) {
    let radius = (vertices[ring[0] as usize] - centre).norm();
    let u = (vertices[ring[0] as usize] - centre) / radius;
    // orientation of the ring about `outward`
    let p1 = vertices[ring[1] as usize] - centre;
    let ccw = u.cross(&p1).dot(&outward) > 0.0;
    let v = outward.cross(&u);
    let levels = ((radius / (edge * 0.866)).round() as usize).max(1);
    let mut outer: Vec<u32> = ring.to_vec();
    let mut outer_angles: Vec<f64> = (0..ring.len())
        .map(|j| 2.0 * PI * j as f64 / ring.len() as f64)
        .collect();
    for k in (1..levels).rev() {
        let rk = radius * k as f64 / levels as f64;
        let n = ((2.0 * PI * rk / edge).round() as usize).max(6);
        let mut inner = Vec::with_capacity(n);
        let mut inner_angles = Vec::with_capacity(n);
        let offset = PI / n as f64 * (k % 2) as f64;
        for j in 0..n {
            let a = 2.0 * PI * j as f64 / n as f64 + offset;
            let (s, c) = if ccw { a.sin_cos() } else { (-a).sin_cos() };
            inner.push(vertices.len() as u32);
            vertices.push(centre + (u * c + v * s) * rk);
            inner_angles.push(a);
        }
        stitch(triangles, &outer, &outer_angles, &inner, &inner_angles, ccw);
        outer = inner;
        outer_angles = inner_angles;
    }
    let c = vertices.len() as u32;
    vertices.push(centre);
    for j in 0..outer.len() {
        let a = outer[j];
        let b = outer[(j + 1) % outer.len()];
        triangles.push(if ccw { [a, b, c] } else { [b, a, c] });
    }
}

/// Triangulate the band between two concentric closed rings given by their
/// angles (increasing, starting near 0), advancing along whichever ring has
/// the nearer next vertex.
fn stitch(
    triangles: &mut Vec<[u32; 3]>,
    outer: &[u32],
    oa: &[f64],
    inner: &[u32],
    ia: &[f64],
    ccw: bool,
) {
    let (no, ni) = (outer.len(), inner.len());
    let ang = |a: &[f64], i: usize, n: usize| a[i % n] + 2.0 * PI * (i / n) as f64;
    let (mut i, mut j) = (0usize, 0usize);
    while i < no || j < ni {
        let next_o = ang(oa, i + 1, no);
        let next_i = ang(ia, j + 1, ni);
        let advance_outer = j >= ni || (i < no && next_o <= next_i);
        let a = outer[i % no];
        let b = inner[j % ni];
        let tri = if advance_outer {
            let c = outer[(i + 1) % no];
            i += 1;
            [a, c, b]
        } else {
            let c = inner[(j + 1) % ni];
            j += 1;
            [a, c, b]
        };
        // [outer_i, next, inner_j] is counter-clockwise for a ccw ring
        triangles.push(if ccw { tri } else { [tri[0], tri[2], tri[1]] });
    }
}

/// The surface of revolution about z of the profile [(radius, z), …] with
/// `m` points round, open at the first profile point and, when `pole` is
/// given, closed by a pole at z = `pole` after the last; a fixture for tests.
/// Faces run (a, b, a + m) along the profile: outward for a profile that
/// climbs in z; `flip` reverses them all.
pub fn revolve_z(profile: &[(f64, f64)], m: usize, pole: Option<f64>, flip: bool) -> Surface {
    let mut vertices = Vec::new();
    for &(r, z) in profile {
        for j in 0..m {
            let t = 2.0 * PI * j as f64 / m as f64;
            vertices.push(Point3::new(r * t.cos(), r * t.sin(), z));
        }
    }
    let mut triangles = Vec::new();
    let mm = m as u32;
    for i in 0..profile.len().saturating_sub(1) as u32 {
        for j in 0..mm {
            let a = i * mm + j;
            let b = i * mm + (j + 1) % mm;
            triangles.push([a, b, a + mm]);
            triangles.push([b, b + mm, a + mm]);
        }
    }
    if let (Some(z), Some(last)) = (pole, profile.len().checked_sub(1)) {
        let p = vertices.len() as u32;
        vertices.push(Point3::new(0.0, 0.0, z));
        let last = last as u32 * mm;
        for j in 0..mm {
            triangles.push([last + j, last + (j + 1) % mm, p]);
        }
    }
    if flip {
        for t in &mut triangles {
            t.swap(1, 2);
        }
    }
    Surface::new(vertices, triangles)
}

/// Unit cube [0,1]³ with outward faces; a fixture for tests.
pub fn test_cube() -> Surface {
    let v = (0..8)
        .map(|i| Point3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
        .collect();
    let t = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    Surface::new(v, t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topology::EdgeMap;

    #[test]
    fn capped_samples_are_closed_outward_and_close_to_analytic_volume() {
        for &shape in Shape::ALL {
            let p = shape.defaults();
            let s = generate(&p).unwrap();
            let edges = EdgeMap::build(&s.surface.triangles);
            assert_eq!(edges.boundary_edge_count(), 0, "{shape:?} not closed");
            assert_eq!(edges.non_manifold_edge_count(), 0, "{shape:?}");
            assert!(
                edges.is_consistently_oriented_with(&s.surface.triangles),
                "{shape:?}"
            );
            let vol = s.surface.signed_volume();
            let exact = PI * p.radius * p.radius * s.centreline.length();
            // polygonal cross-section loses a little area
            assert!(
                vol > 0.0 && (vol / exact - 1.0).abs() < 0.01,
                "{shape:?}: {vol} vs {exact}"
            );
        }
    }

    #[test]
    fn open_samples_have_two_boundary_loops_on_the_circle() {
        for &shape in Shape::ALL {
            let p = SampleParams {
                capped: false,
                ..shape.defaults()
            };
            let s = generate(&p).unwrap();
            let loops = crate::topology::boundary_loops(&s.surface.triangles);
            assert_eq!(loops.len(), 2, "{shape:?}");
            for v in &s.surface.vertices {
                let d = s.centreline.distance(v);
                assert!(
                    (d - p.radius).abs() < 1e-6 * p.radius.max(1.0),
                    "{shape:?} {d}"
                );
            }
        }
    }

    #[test]
    fn analytic_lengths() {
        let h = Centreline::Helix {
            radius: 3.0,
            pitch: 4.0,
            turns: 2.0,
        };
        let exact = 2.0 * (4.0 * PI * PI * 9.0 + 16.0f64).sqrt();
        assert!((h.length() - exact).abs() < 1e-12);
        // numerical arc length of the parametrisation matches
        let n = 20000;
        let mut l = 0.0;
        for i in 0..n {
            let a = h.eval(h.length() * i as f64 / n as f64).0;
            let b = h.eval(h.length() * (i + 1) as f64 / n as f64).0;
            l += (b - a).norm();
        }
        assert!((l / exact - 1.0).abs() < 1e-6);
        let u = Centreline::U {
            limb: 10.0,
            bend: 2.0,
        };
        let (end, t) = u.eval(u.length());
        assert!((end - Point3::new(0.0, 4.0, 0.0)).norm() < 1e-12);
        assert!((t + Vector3::x()).norm() < 1e-12);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mut p = Shape::Colon.defaults();
        p.radius = -1.0;
        assert!(matches!(
            generate(&p),
            Err(SampleError::NotPositive { name: "radius", .. })
        ));
        let mut p = Shape::Helix.defaults();
        p.pitch = 1.0;
        assert!(matches!(
            generate(&p),
            Err(SampleError::PitchTooSmall { .. })
        ));
    }
}

/// A structured tetrahedral mesh of a straight thick-walled cylinder
/// about the z axis: inner radius `ri`, outer `ro`, length `len`, with
/// `nr` × `nt` × `nz` cells in (r, θ, z), each hexahedron split into six
/// tetrahedra (Kuhn), so the mesh is conforming, also across θ = 0. Tagged
/// like the volume stage's output: volume `wall` (1), surfaces `lumen`
/// (2, r = ri), `serosa` (3, r = ro), `inlet` (4, z = 0), `outlet` (5,
/// z = len). For analytic tests and benchmarks that need no gmsh.
pub fn annulus_tets(
    ri: f64,
    ro: f64,
    len: f64,
    nr: usize,
    nt: usize,
    nz: usize,
) -> crate::msh::TetMesh {
    let (nr, nt, nz) = (nr.max(1), nt.max(3), nz.max(1));
    let id = |i: usize, j: usize, k: usize| ((k * nt + j % nt) * (nr + 1) + i) as u32;
    let mut vertices = Vec::with_capacity((nr + 1) * nt * (nz + 1));
    for k in 0..=nz {
        for j in 0..nt {
            for i in 0..=nr {
                let r = ri + (ro - ri) * i as f64 / nr as f64;
                let t = 2.0 * PI * j as f64 / nt as f64;
                vertices.push(Point3::new(
                    r * t.cos(),
                    r * t.sin(),
                    len * k as f64 / nz as f64,
                ));
            }
        }
    }
    let vol = |p: &[u32; 4]| {
        let q = p.map(|v| vertices[v as usize]);
        (q[1] - q[0]).cross(&(q[2] - q[0])).dot(&(q[3] - q[0]))
    };
    let mut tets = Vec::with_capacity(6 * nr * nt * nz);
    const PATHS: [[usize; 3]; 6] = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    for k in 0..nz {
        for j in 0..nt {
            for i in 0..nr {
                let corner = |b: [usize; 3]| id(i + b[0], j + b[1], k + b[2]);
                for path in PATHS {
                    let mut b = [0usize; 3];
                    let mut t = [corner(b), 0, 0, 0];
                    for (s, &axis) in path.iter().enumerate() {
                        b[axis] = 1;
                        t[s + 1] = corner(b);
                    }
                    if vol(&t) < 0.0 {
                        t.swap(2, 3);
                    }
                    tets.push(t);
                }
            }
        }
    }
    let mut faces = Vec::new();
    let mut face_tags = Vec::new();
    let mut quad = |a: u32, b: u32, c: u32, d: u32, outward: Vector3<f64>, tag: u32| {
        // split along a–c (the diagonal the Kuhn tets use)
        for mut f in [[a, b, c], [a, c, d]] {
            let q = f.map(|v| vertices[v as usize]);
            if (q[1] - q[0]).cross(&(q[2] - q[0])).dot(&outward) < 0.0 {
                f.swap(1, 2);
            }
            faces.push(f);
            face_tags.push(vec![tag]);
        }
    };
    for k in 0..nz {
        for j in 0..nt {
            let t = 2.0 * PI * (j as f64 + 0.5) / nt as f64;
            let er = Vector3::new(t.cos(), t.sin(), 0.0);
            quad(
                id(0, j, k),
                id(0, j + 1, k),
                id(0, j + 1, k + 1),
                id(0, j, k + 1),
                -er,
                2,
            );
            quad(
                id(nr, j, k),
                id(nr, j + 1, k),
                id(nr, j + 1, k + 1),
                id(nr, j, k + 1),
                er,
                3,
            );
        }
    }
    for j in 0..nt {
        for i in 0..nr {
            quad(
                id(i, j, 0),
                id(i + 1, j, 0),
                id(i + 1, j + 1, 0),
                id(i, j + 1, 0),
                -Vector3::z(),
                4,
            );
            quad(
                id(i, j, nz),
                id(i + 1, j, nz),
                id(i + 1, j + 1, nz),
                id(i, j + 1, nz),
                Vector3::z(),
                5,
            );
        }
    }
    crate::msh::TetMesh {
        tet_tag: vec![1; tets.len()],
        vertices,
        tets,
        faces,
        face_tags,
        physical: vec![
            (3, 1, "wall".into()),
            (2, 2, "lumen".into()),
            (2, 3, "serosa".into()),
            (2, 4, "inlet".into()),
            (2, 5, "outlet".into()),
        ],
    }
}

/// A box [0, lx] × [0, ly] × [0, lz] of `nx` × `ny` × `nz` hexahedra,
/// each split into six tetrahedra (Kuhn), with its six sides as tagged
/// boundary triangles: `x0` (1), `x1` (2), `y0` (3), `y1` (4), `z0` (5),
/// `z1` (6); the volume is `box` (1). For analytic tests.
pub fn box_tets(l: [f64; 3], n: [usize; 3]) -> crate::msh::TetMesh {
    let n = n.map(|k| k.max(1));
    let id = |i: usize, j: usize, k: usize| ((k * (n[1] + 1) + j) * (n[0] + 1) + i) as u32;
    let mut vertices = Vec::new();
    for k in 0..=n[2] {
        for j in 0..=n[1] {
            for i in 0..=n[0] {
                vertices.push(Point3::new(
                    l[0] * i as f64 / n[0] as f64,
                    l[1] * j as f64 / n[1] as f64,
                    l[2] * k as f64 / n[2] as f64,
                ));
            }
        }
    }
    let vol = |p: &[u32; 4]| {
        let q = p.map(|v| vertices[v as usize]);
        (q[1] - q[0]).cross(&(q[2] - q[0])).dot(&(q[3] - q[0]))
    };
    const PATHS: [[usize; 3]; 6] = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut tets = Vec::new();
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                for path in PATHS {
                    let mut b = [0usize; 3];
                    let mut t = [id(i, j, k), 0, 0, 0];
                    for (s, &axis) in path.iter().enumerate() {
                        b[axis] = 1;
                        t[s + 1] = id(i + b[0], j + b[1], k + b[2]);
                    }
                    if vol(&t) < 0.0 {
                        t.swap(2, 3);
                    }
                    tets.push(t);
                }
            }
        }
    }
    // boundary triangles: the faces of one tetrahedron only
    let mut count: std::collections::HashMap<[u32; 3], (usize, [u32; 3])> = Default::default();
    for t in &tets {
        for skip in 0..4 {
            let f: Vec<u32> = (0..4).filter(|&k| k != skip).map(|k| t[k]).collect();
            let mut key = [f[0], f[1], f[2]];
            key.sort_unstable();
            count.entry(key).or_insert((0, [f[0], f[1], f[2]])).0 += 1;
        }
    }
    let mut boundary: Vec<[u32; 3]> = count
        .into_values()
        .filter(|(c, _)| *c == 1)
        .map(|(_, f)| f)
        .collect();
    boundary.sort_unstable();
    let mut faces = Vec::new();
    let mut face_tags = Vec::new();
    for f in boundary {
        let q = f.map(|v| vertices[v as usize]);
        let side = (0..3).flat_map(|a| [(a, 0usize), (a, 1)]).find(|&(a, hi)| {
            let at = if hi == 1 { l[a] } else { 0.0 };
            q.iter().all(|p| (p[a] - at).abs() < 1e-12 * l[a].max(1.0))
        });
        if let Some((a, hi)) = side {
            let mut f = f;
            let mut out = Vector3::zeros();
            out[a] = if hi == 1 { 1.0 } else { -1.0 };
            if (q[1] - q[0]).cross(&(q[2] - q[0])).dot(&out) < 0.0 {
                f.swap(1, 2);
            }
            faces.push(f);
            face_tags.push(vec![(2 * a + hi + 1) as u32]);
        }
    }
    crate::msh::TetMesh {
        tet_tag: vec![1; tets.len()],
        vertices,
        tets,
        faces,
        face_tags,
        physical: vec![
            (3, 1, "box".into()),
            (2, 1, "x0".into()),
            (2, 2, "x1".into()),
            (2, 3, "y0".into()),
            (2, 4, "y1".into()),
            (2, 5, "z0".into()),
            (2, 6, "z1".into()),
        ],
    }
}

/// The structured wall mesh of [`annulus_tets`] swept along a sample's
/// analytic centreline (rotation-minimising frame): a curved tube wall
/// with known centreline, for tests without gmsh. `nz` cells along it.
pub fn swept_annulus_tets(
    cl: &Centreline,
    ri: f64,
    ro: f64,
    nr: usize,
    nt: usize,
    nz: usize,
) -> crate::msh::TetMesh {
    let len = cl.length();
    let mut m = annulus_tets(ri, ro, len, nr, nt, nz);
    let nz = nz.max(1);
    let (mut centres, mut tangents) = (Vec::new(), Vec::new());
    for k in 0..=nz {
        let (c, t) = cl.eval(len * k as f64 / nz as f64);
        centres.push(c);
        tangents.push(t);
    }
    let normals = crate::curve::rotation_minimising_frames(
        &centres,
        &tangents,
        crate::curve::any_normal(&tangents[0]),
    );
    for p in m.vertices.iter_mut() {
        let k = ((p.z / len) * nz as f64).round() as usize;
        let (c, t, n) = (centres[k], tangents[k], normals[k]);
        let b = t.cross(&n);
        *p = c + n * p.x + b * p.y;
    }
    m
}
