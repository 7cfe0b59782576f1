//! The resolved parameters as typed sections, one struct per table of
//! `templates/defaults.toml`.
//!
//! [`Params`](crate::params::Params) keeps the flat `section.key → value`
//! map: it is what the cache hashes and what `--set` and the templates
//! write into. After the values are merged and checked against their rules,
//! they are deserialised once into [`Sections`], and the stage adapters read
//! fields (`p.typed.repair.smooth_iterations`) instead of string keys. Every
//! struct refuses unknown fields and every field is required, so a key added
//! to defaults.toml without its field here (or the other way round) fails
//! the first resolve, which a test runs.
//!
//! A key that takes one of a few words is an enum declared with
//! `gut_mesh::choice!`: serde reads its words, and its `NAMES` are the
//! words the key's rule in `params.rs` offers, so there is no second check
//! of the word in an adapter.
//!
//! Where a stage's parameters are a struct of the stage itself (repair,
//! open, thicken, probes, fibres, excitability, mesentery, the geometry), the
//! section is that struct: serde reads it here, and there is no copy to
//! keep in step. Keys whose value may take more than one form stay
//! `toml::Value` and are read by their stage adapter: the zones' `s` (one
//! range or a list of them).

use crate::error::Error;
use serde::Deserialize;
use std::collections::BTreeMap;
use toml::Value;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sections {
    pub geometry: Geometry,
    pub ingest: Ingest,
    pub repair: Repair,
    pub open: Open,
    pub thicken: Thicken,
    pub volume: Volume,
    pub centreline: Centreline,
    pub coordinates: Coordinates,
    pub probes: Probes,
    pub fibres: Fibres,
    pub excitability: Excitability,
    pub mesentery: Mesentery,
    pub contact: Contact,
    /// Read by the solver from the bundle's parameters.toml (`gut_solver::ep::Aliev`).
    pub ep: toml::Table,
    pub activation: Activation,
    pub lumen: Lumen,
    pub material: Material,
    pub patch: Patch,
    pub pre_strangulation: Zone,
    pub strangulation: Zone,
    pub adhesion: Adhesion,
    pub balloon: Balloon,
    pub bundle: BundleFiles,
}

/// `[geometry]`: the template's built-in tube, the sample generator's own
/// parameters.
pub use gut_mesh::samples::SampleParams as Geometry;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ingest {
    pub units: stages::ingest::UnitsChoice,
    /// One named part of the file ("" for the whole).
    pub part: String,
}

/// `[repair]`: the stage's own parameters.
pub use stages::repair::RepairParams as Repair;

/// `[open]`: the stage's own parameters.
pub use stages::open::OpenParams as Open;

/// `[thicken]`: the stage's own parameters.
pub use stages::thicken::build::ThickenSection as Thicken;

gut_mesh::choice! {
    /// `volume.mesher`: who meshes the wall.
    pub enum Mesher {
        /// Layers of prisms where thicken gave every lumen vertex a
        /// partner, gmsh elsewhere.
        Auto = "auto",
        Layers = "layers",
        Gmsh = "gmsh",
    }
}

gut_mesh::choice! {
    /// `volume.algorithm`: gmsh's 3-D mesher.
    pub enum Algorithm3d {
        Hxt = "hxt",
        Delaunay = "delaunay",
        Frontal = "frontal",
    }
}

impl Algorithm3d {
    /// gmsh's `Mesh.Algorithm3D` number.
    pub fn gmsh_number(self) -> i32 {
        match self {
            Algorithm3d::Hxt => 10,
            Algorithm3d::Delaunay => 1,
            Algorithm3d::Frontal => 4,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Volume {
    pub mesher: Mesher,
    pub layers: usize,
    pub max_aspect: f64,
    pub algorithm: Algorithm3d,
    pub threads: usize,
    pub optimize_threshold: f64,
    pub netgen: bool,
    pub size_factor: f64,
    pub max_size: f64,
    pub min_radius_ratio: f64,
}

/// `[centreline]`: the stage's own section.
pub use stages::centreline::{CentrelineSection as Centreline, ZetaFrom};

/// `[coordinates]`: θ = 0's direction, a non-zero finite one (its rule in
/// `params.rs`, checked before the sections are read).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Coordinates {
    pub theta_zero: [f64; 3],
}

/// `[probes]`: the stage's own parameters.
pub use stages::centreline::ProbeParams as Probes;

/// `[fibres]`: the fibres stage's own parameters.
pub use stages::fibres::FibreParams as Fibres;

/// `[excitability]`: the fields stage's own profile.
pub use stages::fields::Excitability;

/// `[mesentery]`: the fields stage's own springs.
pub use stages::fields::Mesentery;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Contact {
    pub max_gap: f64,
}

/// `[activation]`: the solver's own active strain (Table 2), which `solve`
/// reads from the bundle through the same struct.
pub use gut_solver::mech::Activation;

/// The healthy tissue's constants (`[material]`): the one material record
/// of every crate.
pub use gut_mesh::material::Material;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Patch {
    pub r_max: f64,
    pub r_min: f64,
    pub depth: f64,
    pub s: f64,
    pub theta: f64,
    pub mu_scale: f64,
    pub d_scale: f64,
    pub contractility_scale: f64,
    pub reaction_scale: f64,
}

/// A zone along s with its own material (`[pre_strangulation]`,
/// `[strangulation]`): the material's keys beside `s`.
#[derive(Debug, Clone, PartialEq)]
pub struct Zone {
    /// `[from, to]` or a list of them, cm.
    pub s: Value,
    pub material: Material,
}

/// The adhesion band (`[adhesion]`): a zone with an azimuth and its
/// springs, the material's keys beside them.
#[derive(Debug, Clone, PartialEq)]
pub struct Adhesion {
    pub s: Value,
    pub theta: f64,
    pub half_width: f64,
    pub eta_a: f64,
    pub material: Material,
}

impl Adhesion {
    /// The band as a zone (its material and its ranges).
    pub fn zone(&self) -> Zone {
        Zone {
            s: self.s.clone(),
            material: self.material,
        }
    }
}

/// Take `keys` out of a section's table (each required), and read the rest
/// as its material (which refuses a key it does not have).
fn with_material<'de, D: serde::Deserializer<'de>, const N: usize>(
    d: D,
    keys: [&'static str; N],
) -> std::result::Result<([Value; N], Material), D::Error> {
    use serde::de::Error as _;
    let mut t = toml::Table::deserialize(d)?;
    let mut taken = Vec::with_capacity(N);
    for k in keys {
        taken.push(t.remove(k).ok_or_else(|| D::Error::missing_field(k))?);
    }
    let material = Material::deserialize(Value::Table(t)).map_err(D::Error::custom)?;
    let taken: [Value; N] = taken
        .try_into()
        .map_err(|_| D::Error::custom("a section's keys"))?;
    Ok((taken, material))
}

impl<'de> Deserialize<'de> for Zone {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Zone, D::Error> {
        let ([s], material) = with_material(d, ["s"])?;
        Ok(Zone { s, material })
    }
}

impl<'de> Deserialize<'de> for Adhesion {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Adhesion, D::Error> {
        use serde::de::Error as _;
        let ([s, theta, half_width, eta_a], material) =
            with_material(d, ["s", "theta", "half_width", "eta_a"])?;
        let num = |v: Value, k: &str| {
            v.as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .ok_or_else(|| {
                    D::Error::custom(format!("`adhesion.{k}`: expected a number, got {v}"))
                })
        };
        Ok(Adhesion {
            s,
            theta: num(theta, "theta")?,
            half_width: num(half_width, "half_width")?,
            eta_a: num(eta_a, "eta_a")?,
            material,
        })
    }
}

/// The luminal pressure, kPa, which `solve` reads from the bundle through
/// this struct.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lumen {
    pub pressure: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Balloon {
    pub enabled: bool,
    pub position: f64,
    pub length: f64,
    pub radius_fraction: f64,
    pub thickness: f64,
    pub edge: f64,
    pub pressure: f64,
    pub ramp: f64,
}

gut_mesh::choice! {
    /// `bundle.heavy_data`: where the XDMF files keep their arrays.
    pub enum HeavyData {
        /// In `mesh.h5`, `mesh_tags.h5` and `mesh_facets.h5`.
        Hdf5 = "hdf5",
        /// Inline in the XDMF (no HDF5 library needed).
        Inline = "inline",
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BundleFiles {
    /// `hdf5` or `inline`.
    pub heavy_data: HeavyData,
}

/// Integers inside arrays become floats: `[0, 0, 1]` is a direction.
fn numbers_as_floats(v: &Value) -> Value {
    match v {
        Value::Array(a) => Value::Array(
            a.iter()
                .map(|x| match x {
                    Value::Integer(i) => Value::Float(*i as f64),
                    other => numbers_as_floats(other),
                })
                .collect(),
        ),
        other => other.clone(),
    }
}

impl Sections {
    /// The flat, checked `section.key → value` map as typed sections.
    pub fn from_flat(values: &BTreeMap<String, Value>) -> Result<Sections, Error> {
        let mut root = toml::Table::new();
        for (k, v) in values {
            let Some((section, key)) = k.split_once('.') else {
                return Err(Error::internal(format!("parameter `{k}` has no section")));
            };
            let entry = root
                .entry(section.to_string())
                .or_insert_with(|| Value::Table(toml::Table::new()));
            if let Value::Table(t) = entry {
                t.insert(key.to_string(), numbers_as_floats(v));
            }
        }
        Value::Table(root)
            .try_into()
            .map_err(|e: toml::de::Error| Error::input(format!("parameters: {}", e.message())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_default_has_its_typed_field_and_no_field_lacks_a_default() {
        let d = crate::params::defaults();
        let s = Sections::from_flat(&d).expect("defaults.toml deserialises into Sections");
        assert_eq!(s.repair.smooth_iterations, 10);
        assert_eq!(s.coordinates.theta_zero, [0.0, 0.0, 1.0]);
        assert_eq!(s.geometry.seed, 1);
        // a key the structs do not know is refused …
        let mut extra = d.clone();
        extra.insert("repair.no_such_key".into(), Value::Float(1.0));
        let e = Sections::from_flat(&extra).unwrap_err().to_string();
        assert!(e.contains("no_such_key"), "{e}");
        // … and so is a missing one
        let mut missing = d.clone();
        missing.remove("volume.threads");
        let e = Sections::from_flat(&missing).unwrap_err().to_string();
        assert!(e.contains("threads"), "{e}");
    }

    #[test]
    fn integer_points_read_as_floats() {
        let mut d = crate::params::defaults();
        d.insert(
            "coordinates.theta_zero".into(),
            Value::Array(vec![
                Value::Integer(1),
                Value::Integer(0),
                Value::Integer(0),
            ]),
        );
        let s = Sections::from_flat(&d).expect("integers in a point are numbers");
        assert_eq!(s.coordinates.theta_zero, [1.0, 0.0, 0.0]);
    }
}
