//! midline: the centreline of the opened lumen surface alone, without a
//! wall mesh — for surfaces that cannot be thickened yet, or to look at a
//! segmentation's centreline quickly (`pipeline make scan.vtk --until
//! midline`). ζ_z is the Laplace–Beltrami harmonic on the lumen (0 on the
//! inlet ring, 1 on the outlet ring, cotangent P1); sections, centring,
//! smoothing and frames are those of the centreline stage. Outputs
//! `centreline.csv`, `centreline.vtp`, `centreline.json`,
//! `midline_report.json`.

use super::centreline::{centreline_error, write_curve, xyz};
use super::{read_surface, write_json, SURFACE_FILE};
use crate::case::Case;
use crate::error::{Error, Result};
use crate::stage::{Stage, StageCtx, StageOutput};
use serde_json::json;
use stages::centreline::{self as cl, CentrelineParams, LumenView};
use stages::mesh::Point3;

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
        let s = read_surface(&ctx.input("open", SURFACE_FILE)?)?;
        let ends_path = ctx.input("open", "ends.json")?;
        let bytes =
            std::fs::read(&ends_path).map_err(|e| Error::io("cannot read", &ends_path, e))?;
        let ends: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| Error::internal(format!("`{}` is damaged: {e}", ends_path.display())))?;
        let centre = |end: &str| -> Result<Point3<f64>> {
            let c = &ends[end]["centre"];
            match (c[0].as_f64(), c[1].as_f64(), c[2].as_f64()) {
                (Some(x), Some(y), Some(z)) => Ok(Point3::new(x, y, z)),
                _ => Err(Error::internal(format!(
                    "`{}` has no {end} centre",
                    ends_path.display()
                ))),
            }
        };
        let (inlet_c, outlet_c) = (centre("inlet")?, centre("outlet")?);
        let loops = stages::topology::boundary_loops(&s.triangles);
        if loops.len() < 2 {
            return Err(Error::internal(format!(
                "the opened surface has {} boundary loops, not two end rings",
                loops.len()
            )));
        }
        let loop_centre = |l: &Vec<u32>| {
            Point3::from(
                l.iter().fold(stages::mesh::Vector3::zeros(), |a, &v| {
                    a + s.vertices[v as usize].coords
                }) / l.len() as f64,
            )
        };
        let nearest = |c: Point3<f64>| {
            (0..loops.len())
                .min_by(|&a, &b| {
                    (loop_centre(&loops[a]) - c)
                        .norm()
                        .total_cmp(&(loop_centre(&loops[b]) - c).norm())
                })
                .unwrap_or(0)
        };
        let (li, lo) = (nearest(inlet_c), nearest(outlet_c));
        if li == lo {
            return Err(Error::internal(
                "the inlet and outlet centres fall on one ring",
            ));
        }
        let params = CentrelineParams {
            spacing: ctx.params.f64("centreline.spacing")?,
            smoothing: ctx.params.usize("centreline.smoothing")?,
            theta_zero: xyz(ctx.params, "coordinates.theta_zero")?,
            solver: cl::default_solver(),
        };
        ctx.progress.step("ζ_z on the lumen", 0, 2);
        let t0 = std::time::Instant::now();
        let k = stages::fem::surface_stiffness(&s.vertices, &s.triangles);
        let bc: Vec<(u32, f64)> = loops[li]
            .iter()
            .map(|&v| (v, 0.0))
            .chain(loops[lo].iter().map(|&v| (v, 1.0)))
            .collect();
        let (zeta, stats) = stages::fem::solve_dirichlet(&k, None, &bc, params.solver)
            .map_err(|e| Error::internal(format!("ζ_z on the lumen: {e}")))?;
        let solve_seconds = t0.elapsed().as_secs_f64();
        ctx.progress.step("sections", 1, 2);
        let view = LumenView {
            vertices: &s.vertices,
            lumen: s.triangles.clone(),
            inlet_ring: loops[li].clone(),
            outlet_ring: loops[lo].clone(),
        };
        let (curve, rep) = cl::centreline_of(&view, &zeta, &params, stats)
            .map_err(|e| centreline_error(ctx, e))?;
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
