//! The stages' adapters: read upstream artifacts, call the computation in
//! the `stages` crate, write outputs and a report. File layout policy lives
//! here, algorithms do not.

pub mod artifacts;
pub mod balloon;
pub mod bundle;
pub mod centreline;
pub mod ingest;
pub mod mesher;
pub mod midline;
pub mod open;
pub mod repair;
pub mod thicken;
pub mod volume;

use crate::error::{Error, Result};
use crate::stage::StageCtx;
use stages::centreline::{CentrelineError, Curve};
use stages::Surface;
use std::path::Path;

pub const SURFACE_FILE: &str = "surface.bin";

pub fn write_surface(dir: &Path, s: &Surface) -> Result<()> {
    let p = dir.join(SURFACE_FILE);
    std::fs::write(&p, s.to_bytes()).map_err(|e| Error::io("cannot write", &p, e))
}

pub fn read_surface(path: &Path) -> Result<Surface> {
    let bytes = std::fs::read(path).map_err(|e| Error::io("cannot read", path, e))?;
    Surface::from_bytes(&bytes).map_err(|e| {
        Error::internal(format!(
            "cache artifact `{}` is damaged ({e}); run `pipeline clean` on the case and retry",
            path.display()
        ))
    })
}

pub fn write_json(dir: &Path, name: &str, v: &serde_json::Value) -> Result<()> {
    let p = dir.join(name);
    let text = serde_json::to_vec_pretty(v).map_err(|e| Error::internal(e.to_string()))?;
    std::fs::write(&p, text).map_err(|e| Error::io("cannot write", &p, e))
}

/// Write `s` as `.vtp` into `dir/name`.
pub fn write_vtp(dir: &Path, name: &str, s: &Surface) -> Result<()> {
    let p = dir.join(name);
    let f = std::fs::File::create(&p).map_err(|e| Error::io("cannot create", &p, e))?;
    gut_mesh::io::vtk::write_vtp(s, std::io::BufWriter::new(f)).map_err(|e| Error::writing(&p, &e))
}

/// Write `s` as STL into `dir/name`: ASCII with one `solid` per group, or
/// binary.
pub fn write_stl(dir: &Path, name: &str, s: &Surface, ascii: bool) -> Result<()> {
    let p = dir.join(name);
    let f = std::fs::File::create(&p).map_err(|e| Error::io("cannot create", &p, e))?;
    let w = std::io::BufWriter::new(f);
    let r = if ascii {
        gut_mesh::io::stl::write_ascii(s, w)
    } else {
        gut_mesh::io::stl::write_binary(s, w)
    };
    r.map_err(|e| Error::io("cannot write", &p, e))
}

pub fn write_f64(dir: &Path, name: &str, fields: &[&[f64]]) -> Result<()> {
    let p = dir.join(name);
    let mut bytes = Vec::with_capacity(8 * fields.iter().map(|f| f.len()).sum::<usize>());
    for f in fields {
        for x in *f {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    std::fs::write(&p, bytes).map_err(|e| Error::io("cannot write", &p, e))
}

pub fn read_f64(path: &Path, n: usize, fields: usize) -> Result<Vec<Vec<f64>>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io("cannot read", path, e))?;
    if bytes.len() != 8 * n * fields {
        return Err(Error::internal(format!(
            "cache artifact `{}` has {} bytes, expected {} ({fields} fields × {n} nodes); run `pipeline clean` on the case and retry",
            path.display(),
            bytes.len(),
            8 * n * fields
        )));
    }
    Ok(bytes
        .chunks_exact(8 * n)
        .map(|c| {
            c.chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
                .collect()
        })
        .collect())
}

/// Write the centreline as `centreline.json`, `.csv` and `.vtp` into `out`.
pub fn write_curve(out: &Path, curve: &Curve) -> Result<()> {
    let p = out.join("centreline.json");
    let text = serde_json::to_vec(curve).map_err(|e| Error::internal(e.to_string()))?;
    std::fs::write(&p, text).map_err(|e| Error::io("cannot write", &p, e))?;
    let p = out.join("centreline.csv");
    let f = std::fs::File::create(&p).map_err(|e| Error::io("cannot create", &p, e))?;
    gut_mesh::io::vtk::write_centreline_csv(curve, std::io::BufWriter::new(f))
        .map_err(|e| Error::io("cannot write", &p, e))?;
    let p = out.join("centreline.vtp");
    let f = std::fs::File::create(&p).map_err(|e| Error::io("cannot create", &p, e))?;
    gut_mesh::io::vtk::write_centreline_vtp(curve, std::io::BufWriter::new(f))
        .map_err(|e| Error::writing(&p, &e))
}

pub fn centreline_error(ctx: &StageCtx, e: CentrelineError) -> Error {
    match e {
        CentrelineError::BadParameter { .. } | CentrelineError::ProbeBeyondEnd { .. } => {
            Error::input(e.to_string())
        }
        CentrelineError::NoSection { .. } | CentrelineError::NotATube { .. } => {
            Error::input(format!("{}: {e}", ctx.source()))
        }
        _ => Error::internal(e.to_string()),
    }
}

/// Every stage, in an order where dependencies come first.
pub static STAGES: &[&dyn crate::stage::Stage] = &[
    &crate::steps::ingest::Ingest,
    &crate::steps::repair::Repair,
    &crate::steps::open::Open,
    &crate::steps::midline::Midline,
    &crate::steps::thicken::Thicken,
    &crate::steps::volume::Volume,
    &crate::steps::centreline::Centreline,
    &crate::steps::centreline::Coordinates,
    &crate::steps::centreline::Probes,
    &crate::steps::centreline::Fibres,
    &crate::steps::centreline::Fields,
    &crate::steps::balloon::Balloon,
    &crate::steps::bundle::Bundle,
];

#[cfg(test)]
mod defaults_tests {
    use crate::params::Params;
    use stages::open::OpenParams;
    use stages::samples::{generate, SampleParams, Shape};
    use stages::thicken::ThickenParams;

    /// A stage's own defaults (`XParams::default()`, what its unit tests
    /// run) are what users get from `templates/defaults.toml`: the copies
    /// cannot drift apart unseen (repair, open, thicken, centreline,
    /// probes).
    #[test]
    fn stage_defaults_are_the_defaults_toml_values() {
        let p = Params::resolve(None, &[]).unwrap();
        assert_eq!(
            super::repair::repair_params(&p).unwrap(),
            stages::repair::RepairParams::default()
        );
        assert_eq!(super::open::open_params(&p), OpenParams::default());
        assert_eq!(
            super::centreline::centreline_params(&p),
            stages::centreline::CentrelineParams::default()
        );
        assert_eq!(
            super::centreline::probe_params(&p),
            stages::centreline::ProbeParams::default()
        );
        // thickness 0 in defaults.toml is automatic: on a colon, 0.5 cm
        let sample = generate(&SampleParams {
            length: 8.0,
            edge: 0.4,
            ..Shape::Colon.defaults()
        })
        .unwrap();
        let mut s = sample.surface.clone();
        let ends = stages::open::open(&mut s, &OpenParams::default()).unwrap();
        let t = super::thicken::thicken_params(&p, &ends).unwrap();
        assert_eq!(t.params, ThickenParams::default());
    }
}
