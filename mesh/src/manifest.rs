//! `case.json`, the bundle's manifest (SPEC §3, `docs/case.schema.json`):
//! one type that the bundle stage writes and `pipeline check` and the
//! solver read back.

use crate::case::{Group, Location};
use serde::{Deserialize, Serialize};
use serde_json::Value;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub schema_version: u32,
    pub tool: Tool,
    pub units: Units,
    pub input: Input,
    pub counts: Counts,
    /// How nodes and cells are ordered in every file.
    pub ordering: String,
    pub groups: Vec<Group>,
    /// Further bodies (the balloon), each with its own files.
    #[serde(default)]
    pub bodies: Vec<Body>,
    /// The regions present and their material.
    pub regions: Vec<Value>,
    pub fields: Vec<FieldEntry>,
    pub files: Vec<FileEntry>,
    pub stages: Vec<StageEntry>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tool {
    pub name: String,
    pub version: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Units {
    pub length: String,
    pub time: String,
    pub stress: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Input {
    pub file: Option<String>,
    pub sha256: Option<String>,
    pub template: Option<String>,
    /// How much of the input the case keeps, after open removed its caps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kept: Option<Kept>,
    /// Which surface of the wall the input is, as thicken read it: `lumen`
    /// (the wall built outward from it), `serosa` (inward) or `mid-wall`
    /// (centred).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub surface_is: Option<String>,
}

/// How much of the input surface a case keeps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Kept {
    /// The opened tube's area over the input's (flat lids a segmentation
    /// tool put on, and the dropped wall of a double wall, not counted).
    pub area_fraction: f64,
    /// The centreline's length over itself plus how far the removed parts
    /// reached beyond the two ends, along the axis.
    pub length_fraction: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    pub nodes: usize,
    pub cells: usize,
    pub boundary_faces: usize,
    pub probes: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub name: String,
    pub counts: BodyCounts,
    pub groups: Vec<Group>,
    pub files: Vec<String>,
    /// The balloon's geometry, pressure and ramp, as its stage reported
    /// them.
    #[serde(default)]
    pub geometry: Value,
    #[serde(default)]
    pub pressure_kpa: Value,
    #[serde(default)]
    pub ramp_s: Value,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyCounts {
    pub nodes: usize,
    pub cells: usize,
    pub boundary_faces: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldEntry {
    pub name: String,
    pub location: Location,
    pub components: usize,
    pub meaning: String,
    pub units: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileEntry {
    pub path: String,
    pub bytes: u64,
    pub sha256: String,
    pub format: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageEntry {
    pub name: String,
    pub version: u32,
    pub key: String,
    pub seconds: f64,
    pub parameters: Value,
}
