//! midline: the centreline of the opened lumen surface alone, without a
//! wall mesh — for surfaces that cannot be thickened yet, or to look at a
//! segmentation's centreline quickly (`pipeline make scan.vtk --until
//! midline`). ζ_z is the Laplace–Beltrami harmonic on the lumen (0 on the
//! inlet ring, 1 on the outlet ring, cotangent P1); sections, centring,
//! smoothing and frames are those of the centreline stage. Outputs
//! `centreline.csv`, `centreline.vtp`, `centreline.json`,
//! `midline_report.json`.

use super::{centreline_error, write_curve};
use super::{read_surface, write_json};
use crate::case::Case;
use crate::error::{Error, Result};
use crate::stage::{Stage, StageCtx, StageOutput};
use gut_mesh::surface::Point3;
use serde_json::json;
use stages::centreline::{self as cl, CentrelineParams};

pub struct Midline;

impl Stage for Midline {
    fn name(&self) -> &'static str {
        "midline"
    }
    fn version(&self) -> u32 {
        1
    }
    fn describe(&self) -> &'static str {
        "the centreline of the opened lumen surface alone (no wall needed)"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["open"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["centreline", "coordinates"]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let s = read_surface(&ctx.path(&super::artifacts::OPEN_SURFACE)?)?;
        let ends = ctx.ends()?;
        let centre = |e: &stages::open::TubeEnd| Point3::from(e.centre);
        let (inlet_c, outlet_c) = (centre(&ends.inlet), centre(&ends.outlet));
        let params = CentrelineParams {
            spacing: ctx.params.typed.centreline.spacing,
            smoothing: ctx.params.typed.centreline.smoothing,
            theta_zero: ctx.params.typed.coordinates.theta_zero()?,
            solver: cl::default_solver(),
        };
        ctx.progress.step("ζ_z on the lumen, sections", 0, 1);
        let (curve, rep, solve_seconds) =
            cl::midline(&s, inlet_c, outlet_c, &params).map_err(|e| match e {
                cl::CentrelineError::Solve(e) => Error::internal(format!("ζ_z on the lumen: {e}")),
                e => centreline_error(ctx, e),
            })?;
        write_curve(ctx.out, &curve)?;
        let mut report = serde_json::to_value(&rep).map_err(|e| Error::internal(e.to_string()))?;
        report["source"] = json!("lumen surface (Laplace–Beltrami ζ_z)");
        report["zeta_solve_seconds"] = json!(solve_seconds);
        write_json(ctx.out, "midline_report.json", &report)?;
        let notes = vec![format!(
            "{:.2} cm long, radius {:.2}–{:.2} cm (mean {:.2}), {} sections, from the lumen alone",
            rep.length_cm, rep.min_radius_cm, rep.max_radius_cm, rep.mean_radius_cm, rep.sections
        )];
        Ok(StageOutput { report, notes })
    }
}
