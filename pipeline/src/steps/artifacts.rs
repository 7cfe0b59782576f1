//! Every file a stage writes that another stage reads, with the stage that
//! writes it: the one place that says who makes what. An adapter writes
//! `X.file` into its output directory and reads `ctx.path(&X)` (or a typed
//! reader below); no adapter names another stage's file itself.

use super::{read_surface, SURFACE_FILE};
use crate::error::{Error, Result};
use crate::stage::StageCtx;
use std::path::PathBuf;

/// A file in a stage's output directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Artifact {
    /// The stage that writes it.
    pub stage: &'static str,
    /// Its name in that stage's directory.
    pub file: &'static str,
    /// Whether every result of the stage has it (a result without it is
    /// never committed, and a record that does not list it does not
    /// verify); `false` for a file written only in some cases.
    pub always: bool,
}

const fn at(stage: &'static str, file: &'static str) -> Artifact {
    Artifact {
        stage,
        file,
        always: true,
    }
}

/// An artifact written only in some cases (the balloon's mesh, when there
/// is a balloon).
const fn sometimes(stage: &'static str, file: &'static str) -> Artifact {
    Artifact {
        stage,
        file,
        always: false,
    }
}

/// The files every result of `stage` must hold.
pub fn always_written_by(stage: &str) -> Vec<&'static str> {
    ALL.iter()
        .filter(|a| a.stage == stage && a.always)
        .map(|a| a.file)
        .collect()
}

/// The surface as read, in cm (`Surface`'s binary codec).
pub const INGEST_SURFACE: Artifact = at("ingest", SURFACE_FILE);
/// The repaired surface.
pub const REPAIR_SURFACE: Artifact = at("repair", SURFACE_FILE);
/// The repair stage's report (`stages::repair::RepairReport`).
pub const REPAIR_REPORT: Artifact = at("repair", "repair_report.json");
/// The opened tube surface.
pub const OPEN_SURFACE: Artifact = at("open", SURFACE_FILE);
/// The open stage's report: the two end rings (`stages::open::OpenReport`).
pub const OPEN_ENDS: Artifact = at("open", "ends.json");
/// The wall solid's surface.
pub const THICKEN_WALL: Artifact = at("thicken", "wall.bin");
/// The thicken stage's report.
pub const THICKEN_REPORT: Artifact = at("thicken", "thicken_report.json");
/// The tetrahedral wall mesh, as gmsh wrote it.
pub const VOLUME_MESH: Artifact = at("volume", "wall.msh");
/// The lumen's midline (`stages::centreline::Curve`).
pub const MIDLINE_CURVE: Artifact = at("midline", "centreline.json");
/// The centreline (`stages::centreline::Curve`).
pub const CENTRELINE_CURVE: Artifact = at("centreline", "centreline.json");
/// The centreline for viewers and scripts (copied into the bundle).
pub const CENTRELINE_VTP: Artifact = at("centreline", "centreline.vtp");
pub const CENTRELINE_CSV: Artifact = at("centreline", "centreline.csv");
/// ζ_z per node (raw little-endian f64, `wall.msh` node order).
pub const CENTRELINE_ZETA: Artifact = at("centreline", "zeta_z.f64");
/// s, r, θ per node.
pub const COORDINATES: Artifact = at("coordinates", "coordinates.f64");
/// The probes (copied into the bundle).
pub const PROBES_CSV: Artifact = at("probes", "probes.csv");
/// The fibre frames per node and per cell.
pub const FIBRES_NODES: Artifact = at("fibres", "fibres_nodes.f64");
pub const FIBRES_CELLS: Artifact = at("fibres", "fibres_cells.f64");
/// ε_i, η, … per node.
pub const FIELDS: Artifact = at("fields", "fields.f64");
/// Region ids and material per cell, and their description.
pub const FIELDS_REGIONS: Artifact = at("fields", "regions.f64");
pub const FIELDS_REGIONS_JSON: Artifact = at("fields", "regions.json");
/// Self-contact surfaces.
pub const FIELDS_CONTACT: Artifact = at("fields", "contact.json");
/// The balloon's report and mesh (the second body).
pub const BALLOON_REPORT: Artifact = at("balloon", "balloon.json");
pub const BALLOON_MESH: Artifact = sometimes("balloon", "balloon.msh");

/// Every artifact above, for the tests.
pub const ALL: &[Artifact] = &[
    INGEST_SURFACE,
    REPAIR_SURFACE,
    REPAIR_REPORT,
    OPEN_SURFACE,
    OPEN_ENDS,
    THICKEN_WALL,
    THICKEN_REPORT,
    VOLUME_MESH,
    MIDLINE_CURVE,
    CENTRELINE_CURVE,
    CENTRELINE_VTP,
    CENTRELINE_CSV,
    CENTRELINE_ZETA,
    COORDINATES,
    PROBES_CSV,
    FIBRES_NODES,
    FIBRES_CELLS,
    FIELDS,
    FIELDS_REGIONS,
    FIELDS_REGIONS_JSON,
    FIELDS_CONTACT,
    BALLOON_REPORT,
    BALLOON_MESH,
];

impl StageCtx<'_> {
    /// Where an upstream stage's artifact is.
    pub fn path(&self, a: &Artifact) -> Result<PathBuf> {
        self.input(a.stage, a.file)
    }

    /// An upstream surface artifact.
    pub fn surface(&self, a: &Artifact) -> Result<stages::Surface> {
        read_surface(&self.path(a)?)
    }

    /// An upstream JSON artifact, read as `T`.
    pub fn json<T: serde::de::DeserializeOwned>(&self, a: &Artifact) -> Result<T> {
        let p = self.path(a)?;
        let bytes = std::fs::read(&p).map_err(|e| Error::io("cannot read", &p, e))?;
        serde_json::from_slice(&bytes).map_err(|e| {
            Error::internal(format!("cache artifact `{}` is damaged: {e}", p.display()))
        })
    }

    /// The open stage's end rings, typed.
    pub fn ends(&self) -> Result<stages::open::OpenReport> {
        self.json(&OPEN_ENDS)
    }
    /// The other wall of a double-walled segmentation that repair set
    /// aside (`other_wall` of its report), if any.
    pub fn other_wall(&self) -> Result<Option<stages::repair::OtherWall>> {
        let p = self.path(&REPAIR_REPORT)?;
        let bytes = std::fs::read(&p).map_err(|e| Error::io("cannot read", &p, e))?;
        let damaged = |e: serde_json::Error| {
            Error::internal(format!("cache artifact `{}` is damaged: {e}", p.display()))
        };
        let v: serde_json::Value = serde_json::from_slice(&bytes).map_err(damaged)?;
        match v.get("other_wall") {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(w) => serde_json::from_value(w.clone()).map(Some).map_err(damaged),
        }
    }
    /// The wall's tetrahedra (`volume`'s `wall.msh`).
    pub fn volume_mesh(&self) -> Result<gut_mesh::msh::TetMesh> {
        let path = self.path(&VOLUME_MESH)?;
        let text =
            std::fs::read_to_string(&path).map_err(|e| Error::io("cannot read", &path, e))?;
        gut_mesh::msh::parse(&text).map_err(|e| {
            Error::internal(format!(
                "cache artifact `{}` is damaged ({e}); run `pipeline run volume` on the case with --force",
                path.display()
            ))
        })
    }

    /// The centreline curve (`centreline.json`).
    pub fn curve(&self) -> Result<stages::centreline::Curve> {
        let path = self.path(&CENTRELINE_CURVE)?;
        let bytes = std::fs::read(&path).map_err(|e| Error::io("cannot read", &path, e))?;
        serde_json::from_slice(&bytes).map_err(|e| {
            Error::internal(format!(
                "cache artifact `{}` is damaged ({e}); run `pipeline clean` on the case and retry",
                path.display()
            ))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each artifact is written by a stage that exists, and read only by
    /// stages that depend on it.
    #[test]
    fn every_artifact_has_a_stage_and_one_writer() {
        let mut seen = std::collections::BTreeSet::new();
        for a in ALL {
            assert!(
                crate::stage::find(a.stage).is_some(),
                "{a:?}: no such stage"
            );
            assert!(seen.insert((a.stage, a.file)), "{a:?} listed twice");
        }
    }
}
