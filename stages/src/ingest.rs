//! ingest: read the user's surface, whatever its format, and bring it to
//! centimetres.
//!
//! Units are either given or inferred from the tube's radius: gut radii are
//! 0.5–3.5 cm, so a radius of 5–35 means millimetres and 0.005–0.035 means
//! metres. The three ranges are a decade apart, so the choice is clear-cut.

use crate::io::{self, Format, ReadError};
use crate::measure::estimate_tube_radius;
use crate::mesh::Surface;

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

#[derive(Debug, Clone, PartialEq)]
pub struct IngestReport {
    pub format: Format,
    pub units: Units,
    /// True when the units were inferred rather than given.
    pub units_inferred: bool,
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
}

/// Pick the units that put `radius` (in file units) into the gut range.
/// Returns the units and whether the radius actually falls in the range.
pub fn infer_units(radius: f64) -> (Units, bool) {
    let mut best = (Units::Cm, f64::INFINITY);
    for u in [Units::Mm, Units::Cm, Units::M] {
        let r = radius * u.to_cm();
        let (lo, hi) = GUT_RADIUS_CM;
        let miss = if r < lo {
            (lo / r).ln()
        } else if r > hi {
            (r / hi).ln()
        } else {
            0.0
        };
        if miss < best.1 {
            best = (u, miss);
        }
    }
    (best.0, best.1 == 0.0)
}

/// Read a surface from bytes and convert it to cm.
pub fn ingest(
    bytes: &[u8],
    extension: Option<&str>,
    units: Option<Units>,
) -> Result<(Surface, IngestReport), IngestError> {
    let (mut surface, format) = io::read_surface(bytes, extension)?;
    let raw_radius = estimate_tube_radius(&surface, 2000);
    let (units, inferred) = match units {
        Some(u) => (u, false),
        None => {
            let r = raw_radius.ok_or(IngestError::UnitsUndecidable)?;
            (infer_units(r).0, true)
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

    #[test]
    fn units_are_inferred_from_the_radius() {
        assert_eq!(infer_units(25.0), (Units::Mm, true));
        assert_eq!(infer_units(2.5), (Units::Cm, true));
        assert_eq!(infer_units(0.025), (Units::M, true));
        // outside every range: the nearest one (in log scale) wins, flagged
        assert_eq!(infer_units(3.9), (Units::Cm, false));
        assert_eq!(infer_units(4.5), (Units::Mm, false));
        assert_eq!(infer_units(200.0), (Units::Mm, false));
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
