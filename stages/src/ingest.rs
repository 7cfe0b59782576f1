//! ingest: read the user's surface, whatever its format, and bring it to
//! centimetres.
//!
//! Units are either given or inferred from three cues measured in the file's
//! own units: the tube radius, the bounding box's diagonal and the tube's
//! length (area / 2πr). A unit is plausible when, converted with it, each cue
//! lies in the range of human gut segments (radius 0.15–4 cm: appendix to
//! caecum; extent 0.5–60 cm: a sphincter to a whole colon in the abdomen;
//! length 0.5–1000 cm). The units are a decade apart, so usually one unit is
//! plausible. When several are, the one whose radius is most typical
//! (0.5–3.5 cm) wins, and the others are reported unless its radius is
//! typical; when none is, the cues
//! disagree and the user must say (`--units`).
//!
//! A fourth cue settles a short or thin segment that is a plausible gut in two
//! units (an appendix in mm reads as a caecum in cm): the size of its
//! triangles. A segmentation's triangles are about its voxel size (0.3–2 mm
//! for CT and MRI; decimated ones up to 6 mm in the corpus); read in a unit
//! ten times too large they are 0.9 cm and more, coarser than any scanner
//! makes. Among the plausible units, one whose triangles are coarser than
//! 0.7 cm loses to one whose are not.

use crate::io::{self, Format, ReadError};
use crate::measure::estimate_tube_radius;
use crate::mesh::Surface;

gut_mesh::choice! {
    /// `ingest.units`: the input's length unit, or `auto` (inferred).
    pub enum UnitsChoice {
        Auto = "auto",
        Mm = "mm",
        Cm = "cm",
        M = "m",
    }
}

impl UnitsChoice {
    /// The unit given (None: inferred from the surface).
    pub fn units(self) -> Option<Units> {
        match self {
            UnitsChoice::Auto => None,
            UnitsChoice::Mm => Some(Units::Mm),
            UnitsChoice::Cm => Some(Units::Cm),
            UnitsChoice::M => Some(Units::M),
        }
    }
}

/// Length units of an input file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Units {
    Mm,
    Cm,
    M,
}

impl Units {
    pub fn parse(s: &str) -> Option<Units> {
        match s {
            "mm" => Some(Units::Mm),
            "cm" => Some(Units::Cm),
            "m" => Some(Units::M),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Units::Mm => "mm",
            Units::Cm => "cm",
            Units::M => "m",
        }
    }
    /// Factor that converts a length in these units to cm.
    pub fn to_cm(self) -> f64 {
        match self {
            Units::Mm => 0.1,
            Units::Cm => 1.0,
            Units::M => 100.0,
        }
    }
}

/// Typical gut radius range, cm.
pub const GUT_RADIUS_CM: (f64, f64) = (0.5, 3.5);
/// Plausible ranges of the three cues in cm: tube radius, bounding-box
/// diagonal, tube length.
pub const PLAUSIBLE_RADIUS_CM: (f64, f64) = (0.15, 4.0);
pub const PLAUSIBLE_EXTENT_CM: (f64, f64) = (0.5, 60.0);
pub const PLAUSIBLE_LENGTH_CM: (f64, f64) = (0.5, 1000.0);
/// Triangles larger than this (the median of each one's shortest edge, cm)
/// are coarser than a segmentation makes, decimated or not.
pub const COARSEST_TRIANGLE_CM: f64 = 0.7;
/// Coordinates beyond this magnitude (in any unit) are not a gut segment;
/// they are refused before any geometry is built on them.
pub const MAX_COORDINATE: f64 = 1e7;

/// What a file's size says about its units, in the file's own units.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct UnitCues {
    pub radius: f64,
    pub extent: f64,
    pub length: f64,
    /// The median over the triangles of each one's shortest edge (0: not
    /// measured).
    #[serde(default)]
    pub triangle: f64,
}

impl UnitCues {
    /// Which of the cues are out of their plausible range in units `u`.
    pub fn misfits(&self, u: Units) -> Vec<String> {
        let k = u.to_cm();
        let mut out = Vec::new();
        for (name, v, (lo, hi)) in [
            ("radius", self.radius, PLAUSIBLE_RADIUS_CM),
            ("extent", self.extent, PLAUSIBLE_EXTENT_CM),
            ("length", self.length, PLAUSIBLE_LENGTH_CM),
        ] {
            let c = v * k;
            if !(c >= lo && c <= hi) {
                out.push(format!("{name} {c:.3} cm outside {lo}–{hi}"));
            }
        }
        out
    }

    fn describe(&self, u: Units) -> String {
        let k = u.to_cm();
        format!(
            "as {}: radius {:.3} cm, extent {:.3} cm, length {:.3} cm, triangles {:.3} cm",
            u.name(),
            self.radius * k,
            self.extent * k,
            self.length * k,
            self.triangle * k
        )
    }
    /// Whether the triangles are coarser in units `u` than a segmentation
    /// makes them (false when they were not measured).
    pub fn too_coarse(&self, u: Units) -> bool {
        self.triangle > 0.0 && self.triangle * u.to_cm() > COARSEST_TRIANGLE_CM
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct IngestReport {
    pub format: Format,
    pub units: Units,
    /// True when the units were inferred rather than given.
    pub units_inferred: bool,
    /// Other units that would also make the surface a plausible gut segment.
    pub alternatives: Vec<Units>,
    /// What the units were inferred from (file units).
    pub cues: Option<UnitCues>,
    /// Estimated tube radius in cm (after conversion), if measurable.
    pub radius_cm: Option<f64>,
    pub vertices: usize,
    pub triangles: usize,
    /// Group names and face counts.
    pub groups: Vec<(String, usize)>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IngestError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error(
        "cannot infer the units: no tube radius could be measured (is this a tube?); \
         give them with `--units mm|cm|m`"
    )]
    UnitsUndecidable,
    #[error("not a tube segment: in the only unit that gives it a gut's radius, it is shorter along its axis than its radius ({why}), as a valve's rim or a sphincter is; the pipeline builds tube segments")]
    NotATube { why: String },
    #[error("cannot infer the units: no unit makes this a gut segment ({why}); give them with `--units mm|cm|m`")]
    UnitsDisagree { why: String },
    #[error("vertex {vertex} has a coordinate of {value:e}, beyond ±{MAX_COORDINATE:e} in any unit: not a gut surface (a corrupt or mis-scaled file?)")]
    HugeCoordinate { vertex: usize, value: f64 },
    #[error("the file holds {} parts (meshes of a multi-part organ): {}; choose the segment with `--part NAME`", parts.len(), list_parts(parts))]
    SeveralParts { parts: Vec<(String, usize)> },
    #[error(
        "the file has no part named `{part}`; its parts are: {}; give one with `--part NAME`",
        list_parts(parts)
    )]
    NoSuchPart {
        part: String,
        parts: Vec<(String, usize)>,
    },
}

/// The plausible units for these cues, best first: the first has the most
/// typical radius. Only the first when its radius is typical (0.5–3.5 cm).
/// An error when none is plausible.
pub fn infer_units(cues: &UnitCues) -> Result<Vec<Units>, IngestError> {
    let mut ok: Vec<(Units, f64)> = [Units::Mm, Units::Cm, Units::M]
        .into_iter()
        .filter(|&u| cues.misfits(u).is_empty())
        .map(|u| {
            let r = cues.radius * u.to_cm();
            let (lo, hi) = GUT_RADIUS_CM;
            let miss = if r < lo {
                (lo / r).ln()
            } else if r > hi {
                (r / hi).ln()
            } else {
                0.0
            };
            (u, miss)
        })
        .collect();
    if ok.is_empty() {
        // In a unit that gives it a gut's radius and extent, a surface
        // shorter along its axis than its radius is a ring or a flap (a
        // valve's rim, a sphincter), not a tube segment: say so rather than
        // ask for units that would not help.
        let ring = [Units::Mm, Units::Cm, Units::M].into_iter().find(|&u| {
            let m = cues.misfits(u);
            m.len() == 1 && m[0].starts_with("length") && cues.length < cues.radius
        });
        if let Some(u) = ring {
            return Err(IngestError::NotATube {
                why: cues.describe(u),
            });
        }
        let why = [Units::Mm, Units::Cm, Units::M]
            .into_iter()
            .map(|u| format!("{} ({})", cues.describe(u), cues.misfits(u).join(", ")))
            .collect::<Vec<_>>()
            .join("; ");
        return Err(IngestError::UnitsDisagree { why });
    }
    // triangles coarser than any segmentation's lose to fine ones
    if ok.iter().any(|&(u, _)| !cues.too_coarse(u)) {
        ok.retain(|&(u, _)| !cues.too_coarse(u));
    }
    ok.sort_by(|a, b| a.1.total_cmp(&b.1));
    // a typical radius settles it (the typical range spans less than a decade,
    // so no other unit can have one too)
    if ok[0].1 == 0.0 {
        ok.truncate(1);
    }
    Ok(ok.into_iter().map(|(u, _)| u).collect())
}

/// Radius, extent and length of a surface in its own units; `None` when no
/// tube radius can be measured.
///
/// The radius is the larger of the cross-section radius measured by rays
/// and the radius of the largest boundary loop (an opening's rim): in a
/// double-walled segmentation (the wall's two faces, a few mm apart) the
/// rays measure the gap between the walls, while the rims still span the
/// tube.
pub fn unit_cues(s: &Surface) -> Option<UnitCues> {
    let rays = estimate_tube_radius(s, 2000)?;
    let rim = crate::topology::boundary_loops(&s.triangles)
        .into_iter()
        .filter(|l| l.len() >= 8)
        .map(|l| {
            let c = l.iter().fold(nalgebra::Vector3::zeros(), |a, &v| {
                a + s.vertices[v as usize].coords
            }) / l.len() as f64;
            l.iter()
                .map(|&v| (s.vertices[v as usize].coords - c).norm())
                .sum::<f64>()
                / l.len() as f64
        })
        .fold(0.0, f64::max);
    let radius = rays.max(rim);
    let extent = s.bounding_box().map(|b| b.diagonal()).unwrap_or(0.0);
    Some(UnitCues {
        radius,
        extent,
        length: s.area() / (2.0 * std::f64::consts::PI * radius),
        triangle: median_shortest_edge(s),
    })
}

/// The median over a surface's triangles of each one's shortest edge (0 for
/// none with a positive one).
fn median_shortest_edge(s: &Surface) -> f64 {
    let mut shortest: Vec<f64> = s
        .triangles
        .iter()
        .map(|t| {
            (0..3)
                .map(|k| (s.vertices[t[k] as usize] - s.vertices[t[(k + 1) % 3] as usize]).norm())
                .fold(f64::INFINITY, f64::min)
        })
        .filter(|e| e.is_finite() && *e > 0.0)
        .collect();
    if shortest.is_empty() {
        return 0.0;
    }
    let mid = shortest.len() / 2;
    *shortest.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Coordinates smaller than this fraction of the surface's extent are
/// rounding noise (a CAD export's 1e-17 for 0, a damaged file's subnormal
/// numbers) and are set to zero. No segmentation resolves them, and
/// values far below any spacing the surface has break the ranges that
/// spatial indexes divide by.
const TINY_COORDINATE: f64 = 1e-12;

fn snap_tiny_coordinates(s: &mut Surface) {
    let extent = s
        .vertices
        .iter()
        .flat_map(|p| p.iter().map(|c| c.abs()))
        .fold(0.0f64, f64::max);
    let tiny = TINY_COORDINATE * extent;
    for p in &mut s.vertices {
        for c in p.iter_mut() {
            if c.abs() < tiny || c.abs() < f64::MIN_POSITIVE {
                *c = 0.0;
            }
        }
    }
}

/// A surface's groups and their triangle counts: the parts of a file.
fn parts_of(s: &Surface) -> Vec<(String, usize)> {
    s.groups
        .iter()
        .cloned()
        .zip(s.group_face_counts())
        .collect()
}

fn list_parts(parts: &[(String, usize)]) -> String {
    parts
        .iter()
        .map(|(n, f)| format!("`{n}` ({f} triangles)"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Keep only the faces of the group named `part` (case aside). The group
/// list becomes that one name.
fn take_part(s: &mut Surface, part: &str) -> Result<(), IngestError> {
    let Some(g) = s
        .groups
        .iter()
        .position(|n| n == part)
        .or_else(|| s.groups.iter().position(|n| n.eq_ignore_ascii_case(part)))
    else {
        return Err(IngestError::NoSuchPart {
            part: part.to_string(),
            parts: parts_of(s),
        });
    };
    let keep: Vec<bool> = s.face_group.iter().map(|&f| f as usize == g).collect();
    s.retain_faces(&keep);
    s.compact_vertices();
    s.groups = vec![s.groups[g].clone()];
    s.face_group = vec![0; s.triangles.len()];
    Ok(())
}

/// Read a surface from bytes and convert it to cm.
pub fn ingest(
    bytes: &[u8],
    extension: Option<&str>,
    units: Option<Units>,
) -> Result<(Surface, IngestReport), IngestError> {
    ingest_part(bytes, extension, units, None)
}

/// [`ingest`], taking one part (a named group: a glTF's mesh, an OBJ's
/// group) out of the file. A glTF of several meshes is a multi-part organ:
/// without `part` it is refused with the list. glTF is in metres by its
/// specification: its units are not inferred.
pub fn ingest_part(
    bytes: &[u8],
    extension: Option<&str>,
    units: Option<Units>,
    part: Option<&str>,
) -> Result<(Surface, IngestReport), IngestError> {
    let (mut surface, format) = io::read_surface(bytes, extension)?;
    match part {
        Some(name) => take_part(&mut surface, name)?,
        None if format == Format::Gltf && surface.groups.len() > 1 => {
            return Err(IngestError::SeveralParts {
                parts: parts_of(&surface),
            })
        }
        None => {}
    }
    let units = units.or((format == Format::Gltf).then_some(Units::M));
    if let Some((vertex, value)) = surface
        .vertices
        .iter()
        .enumerate()
        .flat_map(|(i, p)| p.iter().map(move |&c| (i, c)))
        .find(|(_, c)| c.abs() > MAX_COORDINATE)
    {
        return Err(IngestError::HugeCoordinate { vertex, value });
    }
    snap_tiny_coordinates(&mut surface);
    let cues = unit_cues(&surface);
    let raw_radius = cues.map(|c| c.radius);
    let (units, inferred, alternatives) = match units {
        Some(u) => (u, false, Vec::new()),
        None => {
            let c = cues.ok_or(IngestError::UnitsUndecidable)?;
            let mut ranked = infer_units(&c)?;
            let best = ranked.remove(0);
            (best, true, ranked)
        }
    };
    surface.scale(units.to_cm());
    let groups = surface
        .groups
        .iter()
        .cloned()
        .zip(surface.group_face_counts())
        .collect();
    let report = IngestReport {
        format,
        units,
        units_inferred: inferred,
        alternatives,
        cues,
        radius_cm: raw_radius.map(|r| r * units.to_cm()),
        vertices: surface.vertices.len(),
        triangles: surface.triangles.len(),
        groups,
    };
    Ok((surface, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::stl;
    use crate::samples::{generate, Shape};

    fn cues(radius: f64, extent: f64, length: f64) -> UnitCues {
        UnitCues {
            radius,
            extent,
            length,
            triangle: 0.0,
        }
    }

    /// The class of an appendix read as cm while it is mm: 2 cm long with
    /// a 3 mm radius, it is a plausible caecum 20 cm long in cm. Its 1 mm
    /// triangles (a scanner's voxels) would be 1 cm there: mm.
    #[test]
    fn triangles_coarser_than_a_segmentation_makes_settle_the_units() {
        let appendix = UnitCues {
            triangle: 1.0,
            ..cues(3.0, 22.0, 20.0)
        };
        assert_eq!(infer_units(&cues(3.0, 22.0, 20.0)), Ok(vec![Units::Cm]));
        assert_eq!(infer_units(&appendix), Ok(vec![Units::Mm]));
        // the corpus's coarsest decimated colon (5.8 mm triangles, in mm)
        // stays mm, and a colon in cm with 4 mm triangles stays cm
        let coarse = UnitCues {
            triangle: 5.8,
            ..cues(25.0, 300.0, 300.0)
        };
        assert_eq!(infer_units(&coarse), Ok(vec![Units::Mm]));
        let cm = UnitCues {
            triangle: 0.4,
            ..cues(2.5, 30.0, 30.0)
        };
        assert_eq!(infer_units(&cm), Ok(vec![Units::Cm]));
        // where every plausible unit has coarse triangles (a crude model),
        // they say nothing
        let crude = UnitCues {
            triangle: 9.0,
            ..cues(25.0, 300.0, 300.0)
        };
        assert_eq!(infer_units(&crude), Ok(vec![Units::Mm]));
        // a file's triangles are measured: the median shortest edge of the
        // colon sample (cm), a few mm
        let p = Shape::Colon.defaults();
        let s = generate(&p).unwrap().surface;
        let c = unit_cues(&s).unwrap();
        let mut e: Vec<f64> = s
            .triangles
            .iter()
            .map(|t| {
                (0..3)
                    .map(|k| {
                        (s.vertices[t[k] as usize] - s.vertices[t[(k + 1) % 3] as usize]).norm()
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        e.sort_by(f64::total_cmp);
        assert!((c.triangle - e[e.len() / 2]).abs() < 1e-12, "{c:?}");
        assert!(c.triangle > 0.05 && c.triangle < 0.7, "{c:?}");
        assert_eq!(infer_units(&c), Ok(vec![Units::Cm]));
    }

    #[test]
    fn units_are_inferred_from_radius_extent_and_length() {
        // a 50 cm colon of radius 2.5 cm, in each unit
        assert_eq!(infer_units(&cues(25.0, 500.0, 500.0)), Ok(vec![Units::Mm]));
        assert_eq!(infer_units(&cues(2.5, 50.0, 50.0)), Ok(vec![Units::Cm]));
        assert_eq!(infer_units(&cues(0.025, 0.5, 0.5)), Ok(vec![Units::M]));
        // a thin ileum in mm (radius 2.9 mm, 10 cm across): the radius alone
        // would say cm, but a 1 m extent is not a segment in the abdomen
        assert_eq!(infer_units(&cues(2.94, 99.9, 349.0)), Ok(vec![Units::Mm]));
        // an appendix in mm (3.7 mm, 5 cm across) is a plausible caecum in
        // cm as well: the more typical radius first, the other reported
        assert_eq!(
            infer_units(&cues(3.67, 51.9, 70.7)),
            Ok(vec![Units::Cm, Units::Mm])
        );
        // cues that no unit reconciles: the user must say
        let e = infer_units(&cues(0.11, 28.8, 302.0)).unwrap_err();
        assert!(matches!(e, IngestError::UnitsDisagree { .. }), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("--units") && msg.contains("as mm: radius"),
            "{msg}"
        );
    }

    #[test]
    fn a_ring_shorter_than_its_radius_is_not_a_tube() {
        // a valve's rim in mm: radius 9.7 mm and 29 mm across, but 3.6 mm
        // along its axis; no unit makes it a segment, and units are not the
        // problem
        let e = infer_units(&cues(9.7, 28.8, 3.56)).unwrap_err();
        assert!(matches!(e, IngestError::NotATube { .. }), "{e}");
        assert!(e.to_string().contains("as mm: radius 0.970 cm"), "{e}");
        // a short segment as long as it is wide is still a tube
        assert_eq!(infer_units(&cues(9.7, 28.8, 9.8)), Ok(vec![Units::Mm]));
    }

    #[test]
    fn a_double_walled_segment_is_measured_by_its_rims() {
        // a bulb's wall segmented with both its faces, 1 mm apart: a bowl
        // in mm, 14 mm in radius at its rim narrowing to 4 mm over 5 mm,
        // open at both ends. The faces' normals point along the axis, so
        // rays across the lumen leave through the openings and only the
        // gap between the faces is measured; the rims span the bowl.
        let m = 48;
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        for (k, off) in [0.0, 1.0].into_iter().enumerate() {
            let base = vertices.len() as u32;
            for i in 0..=10 {
                let z = 0.5 * i as f64 + off * 0.9;
                let r = 14.0 - 1.0 * (z / 0.5) - off * 0.45;
                for j in 0..m {
                    let t = 2.0 * std::f64::consts::PI * j as f64 / m as f64;
                    vertices.push(nalgebra::Point3::new(r * t.cos(), r * t.sin(), z));
                }
            }
            for i in 0..10u32 {
                for j in 0..m as u32 {
                    let a = base + i * m as u32 + j;
                    let b = base + i * m as u32 + (j + 1) % m as u32;
                    if k == 0 {
                        triangles.push([a, b, a + m as u32]);
                        triangles.push([b, b + m as u32, a + m as u32]);
                    } else {
                        triangles.push([a, a + m as u32, b]);
                        triangles.push([b, a + m as u32, b + m as u32]);
                    }
                }
            }
        }
        let s = Surface::new(vertices, triangles);
        let rays = estimate_tube_radius(&s, 2000).unwrap();
        let c = unit_cues(&s).unwrap();
        assert!(rays < 2.0, "the rays measure the gap: {rays}");
        assert!((c.radius - 13.8).abs() < 0.3, "{c:?}");
        assert_eq!(infer_units(&c), Ok(vec![Units::Mm]));
    }

    #[test]
    fn huge_coordinates_are_refused_before_any_geometry() {
        let p = Shape::Colon.defaults();
        let mut s = generate(&p).unwrap().surface;
        s.vertices[7].y = 1e86;
        let mut bytes = Vec::new();
        stl::write_ascii(&s, &mut bytes).unwrap();
        let e = ingest(&bytes, Some("stl"), None).unwrap_err();
        assert!(
            matches!(e, IngestError::HugeCoordinate { value, .. } if value > 1e85),
            "{e}"
        );
    }

    /// Subnormal coordinates (a damaged file's) and rounding noise are zero
    /// after ingest, and the rest of the surface is as it was: a spatial
    /// index over the surface then builds (parry's BVH overflowed on a
    /// spread of 1e-313).
    #[test]
    fn coordinates_far_below_the_surfaces_size_are_set_to_zero() {
        let p = Shape::Colon.defaults();
        let mut s = generate(&p).unwrap().surface;
        for (k, v) in s.vertices.iter_mut().enumerate().take(40) {
            v.x = 2.7e-313 * (1.0 + k as f64 / 100.0);
        }
        s.vertices[50].y = -1e-17;
        let keep = s.vertices[60];
        let mut bytes = Vec::new();
        crate::io::vtk::write_vtp(&s, &mut bytes).unwrap();
        let (cm, _) = ingest(&bytes, Some("vtp"), Some(Units::Cm)).unwrap();
        assert!(cm.vertices[..40].iter().all(|v| v.x == 0.0));
        assert_eq!(cm.vertices[50].y, 0.0);
        assert_eq!(cm.vertices[60], keep);
        crate::mesh::parry_trimesh(&cm.vertices, cm.triangles.clone()).unwrap();
    }

    #[test]
    fn millimetre_file_comes_out_in_cm() {
        let p = Shape::Colon.defaults();
        let mut s = generate(&p).unwrap().surface;
        s.scale(10.0); // the same tube, in mm
        let mut bytes = Vec::new();
        stl::write_binary(&s, &mut bytes).unwrap();
        let (cm, rep) = ingest(&bytes, Some("stl"), None).unwrap();
        assert_eq!(rep.units, Units::Mm);
        assert!(rep.units_inferred);
        let bb = cm.bounding_box().unwrap();
        assert!((bb.extent().x - 50.0).abs() < 1e-3);
        assert!((rep.radius_cm.unwrap() / 2.5 - 1.0).abs() < 0.1);
    }
}
