//! thicken: open tube + ends → closed wall solid `wall.bin` (groups lumen,
//! serosa, inlet, outlet, and `lumen/<g>`, `serosa/<g>` for painted
//! groups), `wall.stl` (one `solid` per group, the form gmsh reads),
//! `wall.vtp`, `thicken_report.json`.

use super::{read_surface, write_json, write_stl, write_vtp};
use crate::case::Case;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::stage::{Stage, StageCtx, StageOutput};
use stages::open::OpenReport;
use stages::thicken::build::{self, BuildError, Resolved, ThicknessSource, Wall};

pub struct Thicken;

/// The thicken parameters of `p`, resolved against what open found
/// (`stages::thicken::build::resolve`).
pub fn thicken_params(p: &Params, ends: &OpenReport) -> Result<Resolved> {
    build::resolve(&p.typed.thicken, ends).map_err(|e| build_error(e, None))
}

/// A wall that fails its own verification is our fault (exit 1); anything
/// else is about the input or the parameters (exit 2), said of `source`.
fn build_error(e: BuildError, source: Option<&str>) -> Error {
    match (e, source) {
        (BuildError::Input(m), Some(src)) => Error::Input(format!("{src}: {m}")),
        (BuildError::Input(m), None) => Error::Input(m),
        (BuildError::Internal(m), _) => Error::internal(m),
    }
}

impl Stage for Thicken {
    fn name(&self) -> &'static str {
        "thicken"
    }
    fn version(&self) -> u32 {
        // 11: one grid budget for all the distance method's attempts; 12:
        // a tube with needles or caps remeshed first; 13: thinned places
        // graded into the wall (stages::thicken::MAX_SLOPE); 14: `auto`
        // builds inward where the surface meets itself outside; 15: an
        // inward wall's folded lumen is a wall too thin there (thinner walls
        // are tried), not the input crossing itself
        15
    }
    fn describe(&self) -> &'static str {
        "thicken the tube into a closed wall solid: normal offset, or the level set at the wall thickness where the offset fails"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["open"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["thicken"]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let s = read_surface(&ctx.path(&super::artifacts::OPEN_SURFACE)?)?;
        let ends: OpenReport = ctx.ends()?;
        let mut notes = Vec::new();
        let Wall {
            surface: wall,
            report: rep,
            params,
            thickness_source,
            used,
            grid: grid_stats,
            regularised,
            ..
        } = build::build(&s, &ends, &ctx.params.typed.thicken, &mut notes)
            .map_err(|e| build_error(e, Some(&ctx.source())))?;
        let p = ctx.out.join(super::artifacts::THICKEN_WALL.file);
        std::fs::write(&p, wall.to_bytes()).map_err(|e| Error::io("cannot write", &p, e))?;
        write_stl(ctx.out, "wall.stl", &wall, true)?;
        write_vtp(ctx.out, "wall.vtp", &wall)?;
        let mut report = serde_json::to_value(&rep).map_err(|e| Error::internal(e.to_string()))?;
        report["direction"] = serde_json::json!(params.direction.name());
        report["thickness_source"] = serde_json::json!(thickness_source.name());
        report["method"] = serde_json::json!(used.name());
        report["regularised"] =
            serde_json::to_value(&regularised).map_err(|e| Error::internal(e.to_string()))?;
        if let Some(st) = &grid_stats {
            report["grid"] =
                serde_json::to_value(st).map_err(|e| Error::internal(e.to_string()))?;
        }
        write_json(ctx.out, "thicken_report.json", &report)?;
        if thickness_source == ThicknessSource::Segmentation {
            notes.push(format!(
                "built {} from the kept wall at the segmentation's own wall thickness, {:.3} cm (`--set thicken.from_segmentation=false` uses `thicken.thickness`)",
                params.direction.name(),
                params.thickness
            ));
        }
        notes.push(format!(
            "wall {:.3}-{:.3} cm thick (target {:.3}), volume {:.2} cm³, {} triangles",
            rep.min_thickness_cm,
            rep.max_thickness_cm,
            rep.target_thickness_cm,
            rep.volume_cm3,
            rep.triangles
        ));
        if rep.limited_vertices > 0 && used == build::Method::Offset {
            notes.push(format!(
                "warning: the wall was made thinner at {} vertices where the tube is close to itself or curves tightly (down to {:.3} cm near ({:.2}, {:.2}, {:.2}) cm)",
                rep.limited_vertices, rep.min_thickness_cm, rep.thinnest_at[0], rep.thinnest_at[1], rep.thinnest_at[2]
            ));
        }
        if rep.fins_blunted > 0 {
            notes.push(format!(
                "warning: fins of the surface (edges where it turns back on itself) folded the wall; {} lumen vertices there were moved towards their neighbours to blunt them",
                rep.fins_blunted
            ));
        }
        if rep.below_min_fraction > 0 {
            notes.push(format!(
                "warning: at {} vertices the wall is thinner than `thicken.min_fraction` of the target, down to {:.4} cm, where two parts of the tube touch or the surface creases (up to 1 % of the lumen's vertices, at least 25, may be; more stop the case); the tetrahedra there are thin",
                rep.below_min_fraction,
                rep.min_thickness_cm
            ));
        }
        Ok(StageOutput { report, notes })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wall that does not fit is the user's to fix (exit 2), said of its
    /// file; a wall that is no valid solid is ours (exit 1).
    #[test]
    fn a_wall_that_does_not_fit_is_bad_input_and_an_invalid_solid_is_ours() {
        let fit = build_error(
            BuildError::Input("use a thinner wall".into()),
            Some("`a.stl`"),
        );
        assert!(
            matches!(&fit, Error::Input(m) if m.starts_with("`a.stl`: ")),
            "{fit}"
        );
        assert_eq!(fit.exit_code(), 2);
        let ours = build_error(BuildError::Internal("3 open edges".into()), Some("`a.stl`"));
        assert!(matches!(ours, Error::Internal(_)), "{ours}");
        assert_eq!(ours.exit_code(), 1);
    }
}
