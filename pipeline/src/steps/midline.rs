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
use stages::centreline as cl;

pub struct Midline;

impl Stage for Midline {
    fn name(&self) -> &'static str {
        "midline"
    }
    fn version(&self) -> u32 {
        // 2: the length kept along the axis
        2
    }
    fn describe(&self) -> &'static str {
        "the centreline of the opened lumen surface alone (no wall needed)"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["open"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        // `open.min_kept_length` is checked here, where the length is known
        vec!["centreline", "coordinates", "open"]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let s = read_surface(&ctx.path(&super::artifacts::OPEN_SURFACE)?)?;
        let ends = ctx.ends()?;
        let centre = |e: &stages::open::TubeEnd| Point3::from(e.centre);
        let (inlet_c, outlet_c) = (centre(&ends.inlet), centre(&ends.outlet));
        let params = super::centreline::centreline_params(ctx.params);
        ctx.progress.step("ζ_z on the lumen, sections", 0, 1);
        let (curve, rep, solve_seconds) =
            cl::midline(&s, inlet_c, outlet_c, &params).map_err(|e| match e {
                cl::CentrelineError::Solve(e) => Error::internal(format!("ζ_z on the lumen: {e}")),
                e => centreline_error(ctx, e),
            })?;
        kept_enough(ctx, &ends, &curve)?;
        write_curve(ctx.out, &curve)?;
        let mut report = serde_json::to_value(&rep).map_err(|e| Error::internal(e.to_string()))?;
        report["source"] = json!("lumen surface (Laplace–Beltrami ζ_z)");
        report["kept_length_fraction"] = json!(ends.kept_length_fraction(curve.length()));
        report["zeta_solve_seconds"] = json!(solve_seconds);
        write_json(ctx.out, "midline_report.json", &report)?;
        let notes = vec![format!(
            "{:.2} cm long, radius {:.2}–{:.2} cm (mean {:.2}), {} sections, from the lumen alone",
            rep.length_cm, rep.min_radius_cm, rep.max_radius_cm, rep.mean_radius_cm, rep.sections
        )];
        Ok(StageOutput { report, notes })
    }
}

/// A case built from a small part of its input looks right and is wrong.
/// The lumen's centreline, with what open removed beyond each end, says how
/// much of the input's length along its axis the tube keeps: below
/// `open.min_kept_length` the case stops. (A centreline shorter than the
/// tube's radius, no tube segment at all, stopped the centreline already.)
fn kept_enough(ctx: &StageCtx, ends: &stages::open::OpenReport, curve: &cl::Curve) -> Result<()> {
    let source = ctx.source();
    let length = curve.length();
    let kept = ends.kept_length_fraction(length);
    let min = ctx.params.typed.open.min_kept_length;
    if kept < min {
        let [a, b] = ends.removed_length_cm;
        return Err(Error::input(format!(
            "{source}: the ends found remove {:.0} % of the surface's length along its axis: the tube's centreline is {length:.2} cm long, and the parts removed reached {a:.2} cm beyond the inlet at ({:.2}, {:.2}, {:.2}) cm and {b:.2} cm beyond the outlet at ({:.2}, {:.2}, {:.2}) cm; a case built from the rest would model a small part of the segment. Where the ends belong elsewhere, give their planes with `--set 'open.cut_planes=[[x, y, z, nx, ny, nz], …]'` (a point and the normal towards the part to remove); where the segment is mostly cap, `--set open.min_kept_length={:.2}` accepts it",
            100.0 * (1.0 - kept),
            ends.inlet.centre[0],
            ends.inlet.centre[1],
            ends.inlet.centre[2],
            ends.outlet.centre[0],
            ends.outlet.centre[1],
            ends.outlet.centre[2],
            (kept - 0.005).max(0.0)
        )));
    }
    Ok(())
}
