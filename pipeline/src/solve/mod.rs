//! `pipeline solve`: the shared solver stage, run on a case bundle. Physics
//! so far: `ep`, the two-layer slow-wave electrophysiology (SPEC §4.1).
//!
//! Results go to `<case>/results/<physics>/` (or `--results DIR`), built in
//! a temporary sibling and renamed into place at the end, also when the
//! run is interrupted (Ctrl-C): then `summary.json` says `complete: false`
//! and how far it got. Before the rename the directory is sealed as a cache
//! entry is ([`cache::seal`]): `stage.json` records its key (the bundle's
//! manifest without its timings, the model parameters and the solver
//! options) and the SHA-256 of every file. A results directory is reused,
//! not recomputed, only when its record has the same key, says `complete`,
//! and every file verifies; an edited or damaged one is computed again,
//! with a note saying why.

use crate::cache;
use crate::error::{Error, Result};
use crate::ui::Ui;
use gut_fem::P1;
use gut_solver::ep::{Aliev, Mass, State, Tissue};
use gut_solver::ep_run;
use serde_json::json;
use stages::bundle::{CaseMesh, Field, Location};

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

pub use gut_solver::ep_run::{SPREAD, THRESHOLD, U_RANGE, V_RANGE, WINDOW};
/// Bumped when the same bundle and options would give other EP results.
pub const EP_VERSION: u32 = 1;
/// Default limit of the number of time steps (`--max-steps`).
pub const MAX_STEPS: u64 = 5_000_000;

#[derive(Debug, Clone)]
pub struct Options {
    pub t_end: f64,
    pub dt: f64,
    pub output_every: f64,
    pub mass: Mass,
    /// Interval of the VTU frames, s (None: no frames). A multiple of
    /// `output_every` is kept: frames fall on output times.
    pub frames_every: Option<f64>,
    pub results: Option<PathBuf>,
    /// `ep.key=value` overrides of the bundle's parameters.
    pub sets: Vec<(String, toml::Value)>,
    /// Refuse more time steps than this.
    pub max_steps: u64,
}

/// The model parameters: the bundle's `[ep]`, then the overrides.
fn model(bundle: &Path, sets: &[(String, toml::Value)]) -> Result<(Aliev, serde_json::Value)> {
    let p = bundle.join("parameters.toml");
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io("cannot read", &p, e))?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        Error::input(format!("`{}`: {}", p.display(), e.message()))
    })?;
    let mut ep = table
        .get("ep")
        .and_then(|v| v.as_table())
        .cloned()
        .ok_or_else(|| Error::input(format!("`{}` has no [ep] section", p.display())))?;
    for (k, v) in sets {
        let Some(key) = k.strip_prefix("ep.") else {
            return Err(Error::input(format!(
                "--set {k}: the solver reads only the [ep] parameters (e.g. --set ep.d_s=0.2); the others were fixed when the bundle was made"
            )));
        };
        if !ep.contains_key(key) {
            let known: Vec<&str> = ep.keys().map(|s| s.as_str()).collect();
            return Err(Error::input(format!(
                "--set {k}: no such parameter; [ep] has {}",
                known.join(", ")
            )));
        }
        let x = v
            .as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .filter(|x| x.is_finite())
            .ok_or_else(|| Error::input(format!("--set {k}: expects a number, got {v}")))?;
        ep.insert(key.to_string(), toml::Value::Float(x));
    }
    let m: Aliev = toml::Value::Table(ep)
        .try_into()
        .map_err(|e: toml::de::Error| {
            Error::input(format!("`{}`: [ep]: {}", p.display(), e.message()))
        })?;
    if !(m.d_s > 0.0 && m.d_i > 0.0) {
        return Err(Error::input("[ep] d_s and d_i must be > 0 (cm²/s)"));
    }
    let j = serde_json::to_value(m).map_err(|e| Error::internal(e.to_string()))?;
    Ok((m, j))
}

fn field<'a>(cm: &'a CaseMesh, name: &str, loc: Location) -> Result<&'a [f64]> {
    cm.fields
        .iter()
        .find(|f| f.name == name && f.location == loc && f.components == 1)
        .map(|f| f.data.as_slice())
        .ok_or_else(|| {
            Error::input(format!(
                "the bundle's mesh.vtu has no {loc:?} field `{name}`"
            ))
        })
}

/// Probe positions and s from `probes.csv`.
fn probes(bundle: &Path) -> Result<Vec<([f64; 3], f64)>> {
    let p = bundle.join("probes.csv");
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io("cannot read", &p, e))?;
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate().skip(1) {
        if l.trim().is_empty() {
            continue;
        }
        let v: Vec<f64> = l
            .split(',')
            .skip(1)
            .filter_map(|x| x.trim().parse().ok())
            .collect();
        match v.as_slice() {
            [x, y, z, s] => out.push(([*x, *y, *z], *s)),
            _ => {
                return Err(Error::input(format!(
                    "`{}` line {}: expected id,x,y,z,s",
                    p.display(),
                    i + 1
                )))
            }
        }
    }
    if out.is_empty() {
        return Err(Error::input(format!("`{}` lists no probes", p.display())));
    }
    Ok(out)
}

/// Where results go: `--results`, else `<case>/results/<physics>` when the
/// bundle sits in a case directory, else `<bundle>/results/<physics>`.
fn results_dir(bundle: &Path, physics: &str, given: &Option<PathBuf>) -> PathBuf {
    if let Some(d) = given {
        return d.clone();
    }
    let parent = bundle
        .parent()
        .filter(|p| p.join("pipeline.toml").is_file());
    match parent {
        Some(case) => case.join("results").join(physics),
        None => bundle.join("results").join(physics),
    }
}

fn read_summary(dir: &Path) -> Result<serde_json::Value> {
    let p = dir.join("summary.json");
    let bytes = std::fs::read(&p).map_err(|e| Error::io("cannot read", &p, e))?;
    serde_json::from_slice(&bytes)
        .map_err(|e| Error::internal(format!("`{}` is damaged: {e}", p.display())))
}

/// What `solve` did.
pub struct Outcome {
    pub dir: PathBuf,
    pub cached: bool,
    pub summary: serde_json::Value,
}

pub fn solve_ep(dir: &Path, o: &Options, ui: Ui) -> Result<Outcome> {
    // the options first: a bad one is reported before anything is read
    for (name, v, lo) in [
        ("--dt", o.dt, 0.0),
        ("--t-end", o.t_end, 0.0),
        ("--output-every", o.output_every, 0.0),
    ] {
        if !(v > lo && v.is_finite()) {
            return Err(Error::input(format!(
                "{name} {v}: must be a positive number of seconds"
            )));
        }
    }
    let steps_f = (o.t_end / o.dt).round();
    if steps_f > o.max_steps as f64 {
        return Err(Error::input(format!(
            "--t-end {:?} / --dt {:?} is {steps_f:.3e} time steps, more than --max-steps {}; \
             check the two values, or raise --max-steps to run it on purpose",
            o.t_end, o.dt, o.max_steps
        )));
    }
    if let Some(r) = &o.results {
        if r.exists() && !r.is_dir() {
            return Err(Error::input(format!(
                "--results `{}` is a file; give a directory (it is created, or replaced when it holds results)",
                r.display()
            )));
        }
        if let Some(parent) = r.parent().filter(|p| !p.as_os_str().is_empty()) {
            if parent.exists() && !parent.is_dir() {
                return Err(Error::input(format!(
                    "--results `{}`: `{}` is a file, not a directory",
                    r.display(),
                    parent.display()
                )));
            }
        }
    }
    let bundle = crate::check::locate(dir);
    // read the bundle under a shared lock: a `make` does not republish it
    // while it is read (the solve itself runs after the lock is released)
    let reading = crate::case::read_lock(&bundle, |m| ui.note(m))?;
    let manifest = bundle.join(crate::steps::bundle::MANIFEST);
    let man_bytes = std::fs::read(&manifest).map_err(|_| {
        Error::input(format!(
            "`{}` is not a case bundle (no case.json); make one with `pipeline make`",
            dir.display()
        ))
    })?;
    if let Some(f) = o.frames_every {
        if !(f >= o.output_every && f.is_finite()) {
            return Err(Error::input(format!(
                "--frames-every {f}: must be at least --output-every ({})",
                o.output_every
            )));
        }
    }
    if o.output_every < o.dt {
        return Err(Error::input(format!(
            "--output-every {} is shorter than --dt {}",
            o.output_every, o.dt
        )));
    }
    let (model, model_json) = model(&bundle, &o.sets)?;
    let options_json = json!({
        "physics": "ep", "t_end": o.t_end, "dt": o.dt, "output_every": o.output_every,
        "mass": o.mass, "frames_every": o.frames_every,
    });
    // the manifest without its timings: a bundle made again with the same
    // bytes everywhere else keeps its results
    let mut man: gut_mesh::manifest::Manifest =
        serde_json::from_slice(&man_bytes).map_err(|e| {
            Error::input(format!(
                "`{}` does not follow case.schema.json: {e}",
                manifest.display()
            ))
        })?;
    for st in &mut man.stages {
        st.seconds = 0.0;
    }
    let man_json = serde_json::to_vec(&man).map_err(|e| Error::internal(e.to_string()))?;
    let parts = cache::KeyParts {
        stage: "solve-ep".into(),
        version: EP_VERSION,
        tool: env!("CARGO_PKG_VERSION").into(),
        params: [
            ("model".to_string(), model_json.clone()),
            ("options".to_string(), options_json.clone()),
        ]
        .into(),
        inputs: [("manifest".to_string(), cache::sha256_bytes(&man_json))].into(),
    };
    let key = parts.key();
    let out = results_dir(&bundle, "ep", &o.results);
    match cache::verify_dir(&out, &parts.stage, &key) {
        cache::Found::Fresh(rec) if rec.report["complete"] == true => {
            let summary = read_summary(&out)?;
            ui.note(&format!("solve ep: cached ({})", out.display()));
            return Ok(Outcome {
                dir: out,
                cached: true,
                summary,
            });
        }
        cache::Found::Damaged(why) if out.join(cache::RECORD_FILE).is_file() => ui.note(&format!(
            "solve ep: the results in {} do not verify ({why}); computing them again",
            out.display()
        )),
        _ => {}
    }
    // the case
    let cm = crate::check::read_case_mesh(&bundle)?;
    let eps_i = field(&cm, "epsilon_i", Location::Point)?.to_vec();
    let d_scale = field(&cm, "d_scale", Location::Cell)?;
    let rho = field(&cm, "reaction_scale", Location::Cell)?;
    let probes = probes(&bundle)?;
    drop(reading);
    let probe_node: Vec<usize> = probes
        .iter()
        .map(|(x, _)| {
            (0..cm.vertices.len())
                .min_by(|&a, &b| {
                    let d = |v: usize| {
                        let p = cm.vertices[v];
                        (p.x - x[0]).powi(2) + (p.y - x[1]).powi(2) + (p.z - x[2]).powi(2)
                    };
                    d(a).total_cmp(&d(b))
                })
                .unwrap_or(0)
        })
        .collect();
    let p1 = P1::new(&cm.vertices, &cm.tets)
        .map_err(|e| Error::input(format!("the bundle's mesh cannot be used: {e}")))?;
    let t_setup = std::time::Instant::now();
    let mut tissue = Tissue::new(&p1, model, o.dt, o.mass, eps_i.clone(), d_scale, rho)
        .map_err(|e| Error::internal(format!("cannot factor the diffusion matrices: {e}")))?;
    let setup_seconds = t_setup.elapsed().as_secs_f64();
    // output directory, built beside and renamed into place
    let parent = out.parent().unwrap_or(Path::new(".")).to_path_buf();
    std::fs::create_dir_all(&parent).map_err(|e| Error::io("cannot create", &parent, e))?;
    let tmp = parent.join(format!(
        ".{}.tmp-{}",
        out.file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default(),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(tmp.join("frames")).map_err(|e| Error::io("cannot create", &tmp, e))?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // a second handler cannot be installed in one process: ignore that
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let np = probes.len();
    let pcsv = tmp.join("probes.csv");
    let mut pw = std::io::BufWriter::new(
        std::fs::File::create(&pcsv).map_err(|e| Error::io("cannot create", &pcsv, e))?,
    );
    let mut obs = Frames {
        mesh: CaseMesh {
            fields: vec![],
            ..cm.clone()
        },
        dir: tmp.clone(),
        written: Vec::new(),
        pb: ui.stage_progress("solve ep".into()),
        stop: stop.clone(),
        failed: None,
    };
    let run = ep_run::RunOptions {
        t_end: o.t_end,
        dt: o.dt,
        output_every: o.output_every,
        frames_every: o.frames_every,
    };
    let traces = ep_run::run(&mut tissue, &run, &probe_node, &mut pw, &mut obs);
    obs.pb.finish();
    let traces = match traces {
        Ok(t) => t,
        Err(ep_run::RunError::Unstable { t, what }) => {
            return Err(Error::input(format!(
                "the solution became unstable at t = {t:.2} s ({what}); take a smaller --dt than {} (0.1 s is stable on the templates' meshes)",
                o.dt
            )))
        }
        Err(ep_run::RunError::Io(e)) => {
            return Err(obs
                .failed
                .take()
                .unwrap_or_else(|| Error::io("cannot write", &pcsv, e)))
        }
    };
    drop(pw);
    let frames = obs.written;
    let (times, us_trace, cross_s, cross_i) =
        (&traces.times, &traces.us, &traces.cross_s, &traces.cross_i);
    let done = traces.done;
    let wall = traces.wall_seconds;
    let t_reached = done as f64 * o.dt;
    let complete = traces.complete();
    // ParaView time series
    let mut pvd = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n",
    );
    for (t, f) in &frames {
        pvd.push_str(&format!(
            "<DataSet timestep=\"{t}\" part=\"0\" file=\"{f}\"/>\n"
        ));
    }
    pvd.push_str("</Collection>\n</VTKFile>\n");
    std::fs::write(tmp.join("ep.pvd"), pvd)
        .map_err(|e| Error::io("cannot write", &tmp.join("ep.pvd"), e))?;
    // frequency per probe over a sliding window, entrainment, CV
    let probe_s: Vec<f64> = probes.iter().map(|p| p.1).collect();
    let an = ep_run::analyse(&traces, &probe_s, &model, &eps_i, o.dt);
    let fpath = tmp.join("frequency.csv");
    let mut fcsv = Vec::new();
    ep_run::write_frequency_csv(&an, &mut fcsv)
        .and_then(|_| std::fs::write(&fpath, fcsv))
        .map_err(|e| Error::io("cannot write", &fpath, e))?;
    // space–time map of u_s along the probes
    let img = stages::preview::space_time_map(
        "U_S ALONG THE PROBES",
        us_trace,
        times,
        &probe_s,
        -0.4,
        1.0,
    );
    let png = tmp.join("us_map.png");
    let f = std::fs::File::create(&png).map_err(|e| Error::io("cannot create", &png, e))?;
    img.write_png(std::io::BufWriter::new(f))
        .map_err(|e| Error::internal(format!("cannot write `{}`: {e}", png.display())))?;
    let summary = json!({
        "key": key,
        "complete": complete,
        "t_reached_s": t_reached,
        "steps": done,
        "nodes": cm.vertices.len(),
        "cells": cm.tets.len(),
        "probes": np,
        "options": options_json,
        "model": model_json,
        "threshold": THRESHOLD,
        "frequency_window_s": WINDOW,
        "entrainment_spread": SPREAD,
        "entrained_at_s": an.entrained_at,
        "frequency_cpm": an.frequency,
        "frequency_spread_at_end": an.spread_at_end,
        "proximal_intrinsic_cpm": an.proximal_intrinsic,
        "probe_frequency_cpm_at_end": an.last,
        "cv_cm_per_s": an.cv,
        "cv_probes": an.cv_probes,
        "wall_seconds": wall,
        "setup_seconds": setup_seconds,
        "steps_per_second": done as f64 / wall.max(1e-9),
        "solve_seconds": tissue.solve_seconds,
        "reaction_seconds": tissue.reaction_seconds,
        "probe_s": probe_s,
        "crossings_s": cross_s,
        "icc_crossings": cross_i.iter().map(|c| c.len()).collect::<Vec<_>>(),
    });
    crate::steps::write_json(&tmp, "summary.json", &summary)?;
    cache::seal(
        &tmp,
        parts,
        wall,
        json!({ "complete": complete }),
        Default::default(),
    )?;
    if out.exists() {
        std::fs::remove_dir_all(&out).map_err(|e| Error::io("cannot replace", &out, e))?;
    }
    std::fs::rename(&tmp, &out).map_err(|e| Error::io("cannot write", &out, e))?;
    if !complete {
        ui.note(&format!(
            "solve ep: interrupted at t = {t_reached:.1} s; what was computed is in {}",
            out.display()
        ));
    }
    Ok(Outcome {
        dir: out,
        cached: false,
        summary,
    })
}

/// Writes the state frames as VTU files beside the probes, and shows the
/// loop's progress.
struct Frames {
    mesh: CaseMesh,
    dir: PathBuf,
    written: Vec<(f64, String)>,
    pb: crate::ui::StageProgress,
    stop: Arc<AtomicBool>,
    /// The error of a frame that could not be written, with its file.
    failed: Option<Error>,
}

impl ep_run::Observer for Frames {
    fn frame(&mut self, t: f64, st: &State) -> std::io::Result<()> {
        let name = format!("frames/ep_{:06}.vtu", self.written.len());
        self.mesh.fields = [
            ("u_s", &st.u_s),
            ("v_s", &st.v_s),
            ("u_i", &st.u_i),
            ("v_i", &st.v_i),
        ]
        .iter()
        .map(|(n, d)| Field {
            name: n.to_string(),
            location: Location::Point,
            components: 1,
            data: (*d).clone(),
        })
        .collect();
        let p = self.dir.join(&name);
        let written = std::fs::File::create(&p)
            .map_err(|e| Error::io("cannot create", &p, e))
            .and_then(|f| {
                self.mesh
                    .write_vtu(std::io::BufWriter::new(f))
                    .map_err(|e| Error::internal(format!("cannot write `{}`: {e}", p.display())))
            });
        if let Err(e) = written {
            let msg = e.to_string();
            self.failed = Some(e);
            return Err(std::io::Error::other(msg));
        }
        self.written.push((t, name));
        Ok(())
    }

    fn progress(&mut self, step: u64, steps: u64, t: f64) {
        stages::progress::Progress::step(&self.pb, &format!("t = {t:.1} s"), step, steps);
    }

    fn stop(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `[ep]` is read typed: integers are numbers, a missing or an unknown
    /// key is named, and `--set ep.k=v` overrides.
    #[test]
    fn the_ep_section_is_read_typed_with_its_overrides() {
        let t = tempfile::tempdir().unwrap();
        let m = Aliev::table1();
        let mut text = String::from("[ep]\n");
        let j = serde_json::to_value(m).unwrap();
        for (k, v) in j.as_object().unwrap() {
            let v = v.as_f64().unwrap();
            if k == "k_s" {
                text.push_str(&format!("{k} = {}\n", v as i64));
            } else {
                text.push_str(&format!("{k} = {v:?}\n"));
            }
        }
        std::fs::write(t.path().join("parameters.toml"), &text).unwrap();
        let (got, _) = model(t.path(), &[]).unwrap();
        assert_eq!(got, m);
        let (got, _) = model(t.path(), &[("ep.d_s".into(), toml::Value::Float(0.2))]).unwrap();
        assert_eq!(got.d_s, 0.2);
        let e = model(t.path(), &[("ep.nope".into(), toml::Value::Float(1.0))]).unwrap_err();
        assert!(e.to_string().contains("no such parameter"), "{e}");
        std::fs::write(
            t.path().join("parameters.toml"),
            text.replace("d_i = ", "d_x = "),
        )
        .unwrap();
        let e = model(t.path(), &[]).unwrap_err();
        assert!(matches!(e, Error::Input(_)), "{e}");
        assert!(e.to_string().contains("d_x"), "{e}");
    }
}
