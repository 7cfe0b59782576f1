//! `pipeline export dolfinx`: scripts that run a case on dolfinx (FEniCSx)
//! with MPI, from the bundle as it is. The scripts are the files of
//! `templates/dolfinx/`, written as they are beside `export.json`, which
//! records the bundle (relative to the scripts' folder when it can be) and
//! the nodes our solver samples for the probes, so that both solvers sample
//! the same ones.

use crate::error::{Error, Result};
use serde_json::json;
use std::path::{Path, PathBuf};

/// The scripts and notes of `templates/dolfinx/`: (file, text).
pub const DOLFINX: &[(&str, &str)] = &[
    (
        "solve_ep.py",
        include_str!("../../templates/dolfinx/solve_ep.py"),
    ),
    (
        "README.md",
        include_str!("../../templates/dolfinx/README.md"),
    ),
];

/// What was written.
#[derive(Debug, Clone)]
pub struct Exported {
    pub dir: PathBuf,
    pub files: Vec<String>,
    pub bundle: PathBuf,
}

/// `path` relative to `base` when both are absolute and share a root
/// (`..` as needed), else `path` as it is.
fn relative(path: &Path, base: &Path) -> PathBuf {
    let (p, b): (Vec<_>, Vec<_>) = (path.components().collect(), base.components().collect());
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    if common == 0 {
        return path.to_path_buf();
    }
    let mut r = PathBuf::new();
    for _ in common..b.len() {
        r.push("..");
    }
    for c in &p[common..] {
        r.push(c);
    }
    r
}

/// Write the dolfinx scripts for the bundle of `case` (a case or bundle
/// directory) into `out`. A file there that differs from what would be
/// written (a script the user changed) is kept unless `force`.
pub fn dolfinx(case: &Path, out: &Path, force: bool) -> Result<Exported> {
    let bundle = crate::check::locate(case);
    if !bundle.join(crate::steps::bundle::MANIFEST).exists() {
        return Err(Error::input(format!(
            "`{}` is not a case bundle (no case.json); make one with `pipeline make`",
            case.display()
        )));
    }
    let man = crate::check::read_manifest(&bundle)?;
    if !bundle.join("mesh.h5").exists() {
        return Err(Error::input(format!(
            "`{}` keeps its XDMF arrays inline (bundle.heavy_data = \"inline\"); the dolfinx scripts read mesh.h5: make the case again with `--set bundle.heavy_data=hdf5`",
            bundle.display()
        )));
    }
    let cm = crate::check::read_case_mesh(&bundle)?;
    let probes = crate::solve::probes(&bundle)?;
    let nodes = crate::solve::probe_nodes(&cm, &probes);
    std::fs::create_dir_all(out).map_err(|e| Error::io("cannot create", out, e))?;
    let abs = |p: &Path| std::fs::canonicalize(p).map_err(|e| Error::io("cannot read", p, e));
    let (abs_bundle, abs_out) = (abs(&bundle)?, abs(out)?);
    let record = json!({
        "exported_by": format!("pipeline {}", env!("CARGO_PKG_VERSION")),
        "bundle": relative(&abs_bundle, &abs_out),
        "bundle_nodes": man.counts.nodes,
        "bundle_cells": man.counts.cells,
        "probe_nodes": nodes,
        "probe_nodes_rule": "the mesh node nearest each probe point of probes.csv, as `pipeline solve` samples it",
        "scripts": {"ep": "solve_ep.py", "mech": null, "em": null},
    });
    let record =
        serde_json::to_string_pretty(&record).map_err(|e| Error::internal(e.to_string()))?;
    let mut files: Vec<(&str, String)> = DOLFINX.iter().map(|(f, t)| (*f, t.to_string())).collect();
    files.push(("export.json", record + "\n"));
    // refuse before writing anything: a changed script is the user's work
    if !force {
        let changed: Vec<&str> = files
            .iter()
            .filter(|(f, text)| {
                *f != "export.json"
                    && std::fs::read_to_string(out.join(f)).is_ok_and(|old| old != *text)
            })
            .map(|(f, _)| *f)
            .collect();
        if !changed.is_empty() {
            return Err(Error::input(format!(
                "`{}` holds changed copies of {}: keep them elsewhere, or give --force to overwrite them",
                out.display(),
                changed.join(", ")
            )));
        }
    }
    for (f, text) in &files {
        let p = out.join(f);
        std::fs::write(&p, text).map_err(|e| Error::io("cannot write", &p, e))?;
    }
    Ok(Exported {
        dir: out.to_path_buf(),
        files: files.iter().map(|(f, _)| f.to_string()).collect(),
        bundle,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_climb_to_the_common_folder() {
        assert_eq!(
            relative(
                Path::new("/w/colon.case/bundle"),
                Path::new("/w/colon.dolfinx")
            ),
            PathBuf::from("../colon.case/bundle")
        );
        assert_eq!(
            relative(Path::new("/w/c/bundle"), Path::new("/w/c/bundle/x")),
            PathBuf::from("..")
        );
        assert_eq!(
            relative(Path::new("/a/b"), Path::new("/a/b")),
            PathBuf::new()
        );
    }
}
