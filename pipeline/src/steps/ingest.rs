//! ingest: the user's surface file (or the template's built-in geometry)
//! → `surface.bin` in cm, plus `ingest_report.json`.

use super::{write_json, write_surface};
use crate::case::Case;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::stage::{Stage, StageCtx, StageOutput};
use gut_mesh::samples::{self, SampleParams};
use serde_json::json;
use stages::ingest;
use std::collections::BTreeMap;

pub struct Ingest;

/// Built-in geometry from the `[geometry]` section.
pub fn sample_params(p: &Params) -> SampleParams {
    p.typed.geometry
}

impl Stage for Ingest {
    fn name(&self) -> &'static str {
        "ingest"
    }
    fn version(&self) -> u32 {
        // 4: coordinates below 1e-12 of the extent set to zero
        // 5: the triangles' size is a cue to the units
        5
    }
    fn describe(&self) -> &'static str {
        "read the surface (STL, VTK, VTP, OBJ, PLY, OFF) or build the template's geometry; convert to cm"
    }
    fn deps(&self) -> &'static [&'static str] {
        &[]
    }
    fn sections(&self, case: &Case) -> Vec<&'static str> {
        if case.config.input.is_some() {
            vec!["ingest"]
        } else {
            vec!["geometry"]
        }
    }
    fn extra_inputs(&self, case: &Case) -> Result<BTreeMap<String, String>> {
        let mut m = BTreeMap::new();
        if let Some(sha) = case.input_sha256()? {
            m.insert("input_sha256".to_string(), sha);
        }
        Ok(m)
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let mut notes = Vec::new();
        let Some(path) = &ctx.case.config.input else {
            let sp = sample_params(ctx.params);
            let sample = samples::generate(&sp)
                .map_err(|e| Error::input(format!("[geometry] of the template: {e}")))?;
            write_surface(ctx.out, &sample.surface)?;
            let report = json!({
                "source": "builtin",
                "shape": sp.shape.name(),
                "vertices": sample.surface.vertices.len(),
                "triangles": sample.surface.triangles.len(),
                "centreline_length_cm": sample.centreline.length(),
            });
            write_json(ctx.out, "ingest_report.json", &report)?;
            return Ok(StageOutput { report, notes });
        };
        let bytes = std::fs::read(path).map_err(|e| Error::io("cannot read", path, e))?;
        let ext = path.extension().and_then(|e| e.to_str());
        let units = ctx.params.typed.ingest.units.units();
        let part = Some(ctx.params.typed.ingest.part.as_str()).filter(|p| !p.is_empty());
        let (surface, rep) = ingest::ingest_part(&bytes, ext, units, part)
            .map_err(|e| Error::input(format!("`{}`: {e}", path.display())))?;
        if rep.format == stages::io::Format::Gltf && units.is_none() {
            notes.push(
                "units: m, glTF's unit by its specification (pass --units to override)".into(),
            );
        }
        if let Some(p) = part {
            notes.push(format!("the part `{p}`: {} triangles", rep.triangles));
        }
        if rep.units_inferred {
            let u = rep.units.name();
            let cues = rep
                .cues
                .map(|c| {
                    let k = rep.units.to_cm();
                    format!(
                        "tube radius {:.3} {u} = {:.2} cm, {:.1} cm across, {:.1} cm long",
                        c.radius,
                        c.radius * k,
                        c.extent * k,
                        c.length * k
                    )
                })
                .unwrap_or_default();
            if rep.alternatives.is_empty() {
                notes.push(format!(
                    "units inferred as {u}: {cues} (pass --units to override)"
                ));
            } else {
                let alt: Vec<&str> = rep.alternatives.iter().map(|a| a.name()).collect();
                notes.push(format!(
                    "warning: units inferred as {u} ({cues}), but {} would also fit a gut segment; pass --units {} if that is right",
                    alt.join(" or "),
                    alt[0]
                ));
            }
        }
        write_surface(ctx.out, &surface)?;
        let report = json!({
            "source": path.display().to_string(),
            "format": rep.format.name(),
            "units": rep.units.name(),
            "units_inferred": rep.units_inferred,
            "units_alternatives": rep.alternatives.iter().map(|a| a.name()).collect::<Vec<_>>(),
            "unit_cues": rep.cues,
            "radius_cm": rep.radius_cm,
            "vertices": rep.vertices,
            "triangles": rep.triangles,
            "groups": rep.groups.iter().map(|(n, c)| json!({"name": n, "faces": c})).collect::<Vec<_>>(),
        });
        write_json(ctx.out, "ingest_report.json", &report)?;
        Ok(StageOutput { report, notes })
    }
}
