//! balloon: the distension balloon of `balloon-distension` as a second
//! body, built from the centreline and meshed with gmsh. Off unless
//! `balloon.enabled`; then `balloon.msh` (physical volume `balloon`,
//! surfaces `balloon_outer`, `balloon_ends`, `balloon_inner`),
//! `balloon.stl`, `balloon.geo`, `gmsh.log` and `balloon.json`.

use super::write_json;
use crate::case::Case;
use crate::error::{Error, Result};
use crate::stage::{Stage, StageCtx, StageOutput};
use serde_json::json;
use stages::balloon::{BalloonError, BalloonParams};
use std::collections::BTreeMap;

pub struct Balloon;

use super::artifacts::BALLOON_REPORT;
/// Physical surfaces, in tag order 2, 3, 4.
pub const SURFACES: [&str; 3] = ["balloon_outer", "balloon_ends", "balloon_inner"];

impl Stage for Balloon {
    fn name(&self) -> &'static str {
        "balloon"
    }
    fn version(&self) -> u32 {
        // 2: meshed as the volume is since its version 4
        2
    }
    fn describe(&self) -> &'static str {
        "a distension balloon as a second body, from the centreline (when balloon.enabled)"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["centreline"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["balloon", "volume"]
    }
    fn extra_inputs(&self, case: &Case) -> Result<BTreeMap<String, String>> {
        Ok(crate::gmsh::version_input(case))
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let p = ctx.params;
        if !p.typed.balloon.enabled {
            let report = json!({"enabled": false});
            write_json(ctx.out, BALLOON_REPORT.file, &report)?;
            return Ok(StageOutput {
                report,
                notes: vec![],
            });
        }
        let bp = BalloonParams {
            position: p.typed.balloon.position,
            length: p.typed.balloon.length,
            radius_fraction: p.typed.balloon.radius_fraction,
            thickness: p.typed.balloon.thickness,
            edge: p.typed.balloon.edge,
        };
        let curve = ctx.curve()?;
        let (surface, rep) = stages::balloon::balloon(&curve, &bp).map_err(|e| match e {
            BalloonError::Param(m) => Error::input(m),
            e => Error::input(format!(
                "{e}; change `balloon.position`, `balloon.length`, `balloon.radius_fraction` or `balloon.thickness`"
            )),
        })?;
        let phys: Vec<(String, Vec<usize>)> = SURFACES
            .iter()
            .enumerate()
            .map(|(i, n)| (n.to_string(), vec![i + 1]))
            .collect();
        let super::mesher::Meshed {
            mesh,
            quality: q,
            seconds: gmsh_seconds,
            ..
        } = super::mesher::mesh_discrete(
            ctx,
            "balloon",
            &surface,
            &[vec![1, 2], vec![3]],
            "the balloon's outer surface and its cavity, meshed as one hollow volume",
            &phys,
            &[],
        )?;
        let mut faces = Vec::new();
        for (i, name) in SURFACES.iter().enumerate() {
            let tag = (i + 2) as u32;
            let n = mesh.face_tags.iter().filter(|t| t.contains(&tag)).count();
            if n == 0 {
                return Err(Error::internal(format!(
                    "the balloon's `{name}` came back empty from gmsh"
                )));
            }
            faces.push(json!({"name": name, "tag": tag, "faces": n}));
        }
        let err = (q.volume_cm3 - rep.wall_cm3).abs() / rep.wall_cm3;
        let report = json!({
            "enabled": true,
            "geometry": rep,
            "quality": q,
            "volume_error": err,
            "physical_surfaces": faces,
            "gmsh_seconds": gmsh_seconds,
            "pressure_kpa": p.typed.balloon.pressure,
            "ramp_s": p.typed.balloon.ramp,
        });
        write_json(ctx.out, BALLOON_REPORT.file, &report)?;
        let notes = vec![format!(
            "balloon s {:.2}–{:.2} cm, radius {:.3} cm (lumen {:.3}), wall {} cm: {} tetrahedra, radius ratio min {:.3}, cavity {:.2} cm³",
            rep.s_from, rep.s_to, rep.radius_cm, rep.lumen_radius_cm, bp.thickness, q.tets, q.min_radius_ratio, rep.cavity_cm3
        )];
        Ok(StageOutput { report, notes })
    }
}
