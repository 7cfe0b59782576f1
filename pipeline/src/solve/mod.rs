//! `pipeline solve`: the shared solver stage, run on a case bundle. Physics:
//! `ep`, the two-layer slow-wave electrophysiology (SPEC §4.1, `ep.rs`);
//! `mech`, passive inflation of the wall (§4.2, `mech.rs`); `em`, the two
//! coupled (`em.rs`). Every physics runs through one lifecycle, `Solve`.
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
use gut_solver::ep::{Aliev, Mass, Precision, State, Tissue};
use gut_solver::ep_run;
use serde_json::json;
use stages::bundle::{CaseMesh, Field, Location};

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

pub use gut_solver::ep_run::{SPREAD, SPREAD_FINE, THRESHOLD, U_RANGE, V_RANGE, WINDOW};
/// Bumped when the same bundle and options would give other EP results.
pub const EP_VERSION: u32 = 5;
/// Default limit of the number of time steps (`--max-steps`).
pub const MAX_STEPS: u64 = 5_000_000;

#[derive(Debug, Clone)]
pub struct Options {
    pub t_end: f64,
    pub dt: f64,
    pub output_every: f64,
    pub mass: Mass,
    /// The precision of the diffusion solves' factors.
    pub precision: Precision,
    /// Interval of the VTU frames, s (None: no frames). A multiple of
    /// `output_every` is kept: frames fall on output times.
    pub frames_every: Option<f64>,
    pub results: Option<PathBuf>,
    /// `ep.key=value` overrides of the bundle's parameters.
    pub sets: Vec<(String, toml::Value)>,
    /// Refuse more time steps than this.
    pub max_steps: u64,
    /// Save the state every this many seconds (in `checkpoints/`).
    pub checkpoint_every: Option<f64>,
    /// Start from a checkpoint: a file, or a results directory whose
    /// `checkpoints/` has one at `t_start`.
    pub from: Option<PathBuf>,
    pub t_start: Option<f64>,
}

/// Where a run's checkpoints go, inside its results.
pub const CHECKPOINTS: &str = "checkpoints";

/// The checkpoint file of `step` in a results directory.
pub fn checkpoint_name(step: u64) -> String {
    format!("{CHECKPOINTS}/ep_{step:08}.bin")
}

/// The checkpoint to start from: `from` itself, or the one of `t_start`
/// in `from`'s `checkpoints/`; checked against the run's time step and
/// node count. Returns it and its SHA-256.
pub(crate) fn load_checkpoint(
    from: &Path,
    t_start: Option<f64>,
    dt: f64,
    nodes: usize,
    ui: &Ui,
) -> Result<(gut_solver::ep::Checkpoint, String)> {
    if !from.exists() {
        return Err(Error::input(format!(
            "--from `{}` does not exist: give a checkpoint file, or a results directory (such as CASE/results/ep) that has checkpoints",
            from.display()
        )));
    }
    let path = if from.is_dir() {
        let Some(t) = t_start else {
            return Err(Error::input(format!(
                "--from `{}` is a directory: give --t-start, the time of the checkpoint to start from",
                from.display()
            )));
        };
        let step = (t / dt).round() as u64;
        let p = from.join(checkpoint_name(step));
        if !p.is_file() {
            let mut steps: Vec<u64> = std::fs::read_dir(from.join(CHECKPOINTS))
                .into_iter()
                .flatten()
                .flatten()
                .filter_map(|e| {
                    let n = e.file_name().to_string_lossy().to_string();
                    n.strip_prefix("ep_")?.strip_suffix(".bin")?.parse().ok()
                })
                .collect();
            steps.sort_unstable();
            let have: Vec<String> = steps
                .iter()
                .map(|s| format!("{}", *s as f64 * dt))
                .collect();
            return Err(Error::input(format!(
                "`{}` has no checkpoint at t = {t} s (with --dt {dt}); it has {}",
                from.display(),
                if have.is_empty() {
                    "none (run the EP with --checkpoint-every)".to_string()
                } else {
                    format!("t = {} s", have.join(", "))
                }
            )));
        }
        p
    } else {
        from.to_path_buf()
    };
    let bytes = std::fs::read(&path).map_err(|e| Error::io("cannot read", &path, e))?;
    let (cp, verified) = gut_solver::ep::Checkpoint::read(&bytes)
        .map_err(|why| Error::input(format!("`{}`: {why}", path.display())))?;
    if !verified {
        ui.note(&format!(
            "`{}` is a checkpoint of the first format, which has no checksum: it could not be verified",
            path.display()
        ));
    }
    if cp.dt != dt {
        return Err(Error::input(format!(
            "`{}` was taken with --dt {}, not {dt}: restart with --dt {}",
            path.display(),
            cp.dt,
            cp.dt
        )));
    }
    if cp.state.u_s.len() != nodes {
        return Err(Error::input(format!(
            "`{}` holds {} nodes, the bundle's mesh {nodes}: it belongs to another bundle",
            path.display(),
            cp.state.u_s.len()
        )));
    }
    if let Some(t) = t_start {
        if (cp.t() - t).abs() > 0.5 * dt {
            return Err(Error::input(format!(
                "`{}` is the state at t = {} s, not --t-start {t}",
                path.display(),
                cp.t()
            )));
        }
    }
    Ok((cp, cache::sha256_bytes(&bytes)))
}

/// The sections of a bundle's `parameters.toml` that `solve` reads, typed
/// as `make` wrote them (the other sections are the stages', and are
/// skipped).
#[derive(Debug, Clone, serde::Deserialize)]
pub(crate) struct SolveSections {
    /// The EP model's constants, merged with `--set ep.…` before they are
    /// read as the model (see [`model`]).
    pub ep: Option<toml::Table>,
    pub activation: Option<crate::sections::Activation>,
    pub lumen: Option<crate::sections::Lumen>,
}

/// The bundle's `parameters.toml`, read into [`SolveSections`] (its path,
/// for messages): the one reader of it that `solve` has.
pub(crate) fn bundle_parameters(bundle: &Path) -> Result<(std::path::PathBuf, SolveSections)> {
    let p = bundle.join("parameters.toml");
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io("cannot read", &p, e))?;
    let sections: SolveSections = toml::from_str(&text).map_err(|e: toml::de::Error| {
        let at = e
            .span()
            .map(|r| format!(" line {}", text[..r.start].matches('\n').count() + 1))
            .unwrap_or_default();
        Error::input(format!("`{}`{at}: {}", p.display(), e.message()))
    })?;
    Ok((p, sections))
}

/// The model parameters: the bundle's `[ep]`, then the overrides.
fn model(bundle: &Path, sets: &[(String, toml::Value)]) -> Result<(Aliev, serde_json::Value)> {
    let (p, sections) = bundle_parameters(bundle)?;
    let mut ep = sections
        .ep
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
        if let Some(why) = crate::params::problem(k, &toml::Value::Float(x)) {
            return Err(Error::input(format!("--set {k}={x}: {why}")));
        }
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

/// Probe positions and s from `probes.csv` (none for a case without
/// manometry sensors).
pub(crate) fn probes(bundle: &Path) -> Result<Vec<([f64; 3], f64)>> {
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
    Ok(out)
}

/// `probes.csv` at `path` with its header: `first` (the time or the
/// pressure), then each of `quantities` at each of the `ns` probes
/// (`pi_0`, `pi_1`, …).
pub(crate) fn open_probes(
    path: &Path,
    first: &str,
    quantities: &[&str],
    ns: usize,
) -> Result<std::io::BufWriter<std::fs::File>> {
    use std::io::Write;
    let mut pw = std::io::BufWriter::new(
        std::fs::File::create(path).map_err(|e| Error::io("cannot create", path, e))?,
    );
    let header: Vec<String> = quantities
        .iter()
        .flat_map(|q| (0..ns).map(move |k| format!("{q}_{k}")))
        .collect();
    writeln!(pw, "{}", ep_run::csv_line(first, &header))
        .map_err(|e| Error::io("cannot write", path, e))?;
    Ok(pw)
}

/// The note for a case without probes: what is skipped and how to place
/// them (in the case directory the bundle sits in, when there is one).
pub(crate) fn note_no_probes(ui: &Ui, bundle: &Path, physics: &str, skipped: &str) {
    let case = bundle
        .parent()
        .filter(|p| p.join("pipeline.toml").is_file())
        .map_or_else(|| "CASE".to_string(), |p| p.display().to_string());
    ui.note(&format!(
        "solve {physics}: the case has no probes, so {skipped} are skipped; `pipeline run probes {case} --set probes.n=36` places manometry sensors along its centreline (`probes.s0`, `probes.ds` and `probes.theta` say where), then solve again"
    ));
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

/// Refuse a `--results` that cannot be a directory, before anything runs.
pub(crate) fn check_results_option(results: &Option<PathBuf>) -> Result<()> {
    if let Some(r) = results {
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
    Ok(())
}

/// A bundle opened for a solve: read under a shared lock (a `make` does not
/// republish it meanwhile; dropping this releases it), with the digest of
/// its manifest without the stage timings, so that a bundle made again
/// with the same bytes everywhere else keeps its results.
pub(crate) struct Opened {
    pub bundle: PathBuf,
    pub manifest: String,
    _lock: Option<crate::case::CaseLock>,
}

pub(crate) fn open_bundle(dir: &Path, ui: &Ui) -> Result<Opened> {
    // read the bundle under a shared lock: a `make` does not republish it
    // while it is read (the solve itself runs after the lock is released),
    // and a `make` that is building the case is waited for; the bundle is
    // looked for once the lock is held, since that `make` may publish it
    let lock = crate::case::read_lock(&crate::check::locate(dir), |m| ui.note(m))?;
    let bundle = crate::check::locate(dir);
    let manifest = bundle.join(crate::steps::bundle::MANIFEST);
    let man_bytes = std::fs::read(&manifest).map_err(|_| no_bundle(dir))?;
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
    Ok(Opened {
        bundle,
        manifest: cache::sha256_bytes(&man_json),
        _lock: lock,
    })
}

/// The one lifecycle of a solve, whatever the physics. A physics checks its
/// options, opens the bundle ([`open_bundle`]) and says what its results
/// depend on; [`Solve::key`] keys them by that and by the bundle's manifest
/// and returns the results sealed with that key when they are there
/// ([`Keyed::Cached`]). Otherwise the physics reads the case,
/// [`Solve::release`]s the bundle's lock, computes in the temporary
/// directory that [`Solve::begin`] makes, and [`Solve::finish`] writes the
/// summary, seals the results and moves them into place — also when a
/// failure or an interrupt stopped the run.
pub(crate) struct Solve {
    out: PathBuf,
    parts: cache::KeyParts,
    opened: Option<Opened>,
    tmp: Option<PathBuf>,
}

/// What [`Solve::key`] found.
pub(crate) enum Keyed {
    Cached(Outcome),
    New(Solve),
}

impl Solve {
    /// Key the results of `physics` (stage `solve-<physics>`, bumped by
    /// `version`) on the bundle `opened` by `params` (its model, options, …,
    /// by name) and the bundle's manifest; in `results`, or the case's
    /// `results/<physics>/`.
    pub fn key(
        opened: Opened,
        physics: &str,
        version: u32,
        params: Vec<(&str, serde_json::Value)>,
        results: &Option<PathBuf>,
        ui: &Ui,
    ) -> Result<Keyed> {
        let parts = cache::KeyParts {
            stage: format!("solve-{physics}"),
            version,
            tool: env!("CARGO_PKG_VERSION").into(),
            params: params
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
            inputs: [("manifest".to_string(), opened.manifest.clone())].into(),
        };
        let out = results_dir(&opened.bundle, physics, results);
        if let Some(done) = lookup(&out, &parts, ui)? {
            return Ok(Keyed::Cached(done));
        }
        Ok(Keyed::New(Solve {
            out,
            parts,
            opened: Some(opened),
            tmp: None,
        }))
    }

    /// The key the results are sealed with.
    pub fn key_digest(&self) -> String {
        self.parts.key()
    }

    /// The case is read: a `make` may republish the bundle from now on.
    pub fn release(&mut self) {
        self.opened = None;
    }

    /// The temporary sibling of `out` the results are built in, with
    /// `frames/` and the subdirectories `subdirs`.
    pub fn begin(&mut self, subdirs: &[&str]) -> Result<PathBuf> {
        self.release();
        let tmp = begin_results(&self.out, subdirs)?;
        self.tmp = Some(tmp.clone());
        Ok(tmp)
    }

    /// End the run (see [`finish_results`]): `at` says where it got to.
    pub fn finish(
        self,
        seconds: f64,
        complete: bool,
        summary: serde_json::Value,
        failure: Option<Error>,
        at: &str,
        ui: &Ui,
    ) -> Result<Outcome> {
        let tmp = self
            .tmp
            .ok_or_else(|| Error::internal("a solve finished before it began its results"))?;
        finish_results(
            &tmp, &self.out, self.parts, seconds, complete, summary, failure, at, ui,
        )
    }
}

/// Why `dir` has no bundle to solve, for a person: not a case at all, a
/// case whose last make stopped before its bundle, or one whose bundle was
/// made but could not be published (a full disk, say).
fn no_bundle(dir: &Path) -> Error {
    let case_dir = if dir.join(crate::case::CONFIG_FILE).is_file() {
        Some(dir)
    } else {
        dir.parent()
            .filter(|p| p.join(crate::case::CONFIG_FILE).is_file())
    };
    let Some(case_dir) = case_dir else {
        return Error::input(format!(
            "`{}` is not a case bundle (no case.json); make one with `pipeline make`",
            dir.display()
        ));
    };
    let made = !cache::Store::new(case_dir)
        .records(crate::steps::bundle::STAGE)
        .is_empty();
    let d = case_dir.display();
    Error::input(if made {
        format!(
            "the bundle of `{d}` is missing: the last make failed while publishing it; \
             run `pipeline make` on the case again (`pipeline status {d}` says what it will do)"
        )
    } else {
        format!(
            "`{d}` has no bundle yet: its last make stopped before the bundle stage; \
             `pipeline status {d}` says where, and `pipeline make` on the case goes on from there"
        )
    })
}

/// The results in `out` if they are sealed with `parts`' key, complete and
/// verify; a note when a sealed directory does not verify.
fn lookup(out: &Path, parts: &cache::KeyParts, ui: &Ui) -> Result<Option<Outcome>> {
    let what = parts.stage.replace('-', " ");
    match cache::verify_dir(out, &parts.stage, &parts.key()) {
        cache::Found::Fresh(rec) if rec.report["complete"] == true => {
            // its size and time can be the recorded ones while its bytes
            // are not (the record rehashes only a file whose time changed):
            // a summary that does not parse is damaged results, computed
            // again like any other
            let summary = match read_summary(out) {
                Ok(s) => s,
                Err(e) => {
                    ui.note(&format!(
                        "{what}: the results in {} do not verify ({e}); computing them again",
                        out.display()
                    ));
                    return Ok(None);
                }
            };
            ui.note(&format!("{what}: cached ({})", out.display()));
            Ok(Some(Outcome {
                dir: out.to_path_buf(),
                cached: true,
                summary,
            }))
        }
        cache::Found::Damaged(why) if out.join(cache::RECORD_FILE).is_file() => {
            ui.note(&format!(
                "{what}: the results in {} do not verify ({why}); computing them again",
                out.display()
            ));
            Ok(None)
        }
        _ => Ok(None),
    }
}

/// The lumen node nearest each probe.
pub(crate) fn probe_nodes(cm: &CaseMesh, probes: &[([f64; 3], f64)]) -> Vec<usize> {
    probes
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
        .collect()
}

/// The temporary sibling of `out` the results are built in (with the
/// subdirectories `subdirs`).
fn begin_results(out: &Path, subdirs: &[&str]) -> Result<PathBuf> {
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
    for d in subdirs {
        std::fs::create_dir_all(tmp.join(d)).map_err(|e| Error::io("cannot create", &tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| Error::io("cannot create", &tmp, e))?;
    Ok(tmp)
}

/// Seal the results built in `tmp` and move them into place at `out`.
fn commit_results(
    tmp: &Path,
    out: &Path,
    parts: cache::KeyParts,
    seconds: f64,
    complete: bool,
) -> Result<()> {
    cache::seal(
        tmp,
        parts,
        seconds,
        json!({ "complete": complete }),
        Default::default(),
    )?;
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(|e| Error::io("cannot replace", out, e))?;
    }
    std::fs::rename(tmp, &out).map_err(|e| Error::io("cannot write", out, e))?;
    Ok(())
}

/// End a run: write `summary` (with what stopped it, if anything), seal
/// the results and move them into place. What was computed is kept also
/// when `failure` stopped the run (then it is returned, after a note) or an
/// interrupt did (`complete` false: a note). `at` says where the run got
/// to, for the notes.
#[allow(clippy::too_many_arguments)]
fn finish_results(
    tmp: &Path,
    out: &Path,
    parts: cache::KeyParts,
    seconds: f64,
    complete: bool,
    mut summary: serde_json::Value,
    failure: Option<Error>,
    at: &str,
    ui: &Ui,
) -> Result<Outcome> {
    let what = parts.stage.replace('-', " ");
    if let Some(e) = &failure {
        summary["stopped_by"] = json!(e.to_string());
    }
    crate::steps::write_json(tmp, "summary.json", &summary)?;
    commit_results(tmp, out, parts, seconds, complete)?;
    if let Some(e) = failure {
        ui.note(&format!(
            "{what}: stopped at {at}; what was computed is in {}",
            out.display()
        ));
        return Err(e);
    }
    if !complete {
        ui.note(&format!(
            "{what}: interrupted at {at}; what was computed is in {}",
            out.display()
        ));
    }
    Ok(Outcome {
        dir: out.to_path_buf(),
        cached: false,
        summary,
    })
}

/// Ctrl-C sets the flag (a second handler cannot be installed in one
/// process: then the first one's flag is the one set).
pub(crate) fn ctrl_c() -> Arc<AtomicBool> {
    static STOP: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    STOP.get_or_init(|| {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let _ = ctrlc::set_handler(move || s.store(true, Ordering::SeqCst));
        stop
    })
    .clone()
}

/// A ParaView time series of `frames` (time, file relative to it).
pub(crate) fn write_pvd(path: &Path, frames: &[(f64, String)]) -> Result<()> {
    let mut pvd = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n",
    );
    for (t, f) in frames {
        pvd.push_str(&format!(
            "<DataSet timestep=\"{t}\" part=\"0\" file=\"{f}\"/>\n"
        ));
    }
    pvd.push_str("</Collection>\n</VTKFile>\n");
    std::fs::write(path, pvd).map_err(|e| Error::io("cannot write", path, e))
}

mod em;
mod ep;
mod mech;
pub use em::{solve_em, EmOptions};
pub use ep::solve_ep;
pub use mech::{solve_mech, MechOptions};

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

    /// `[activation]` and `[lumen]` are read through the sections' own
    /// structs: what `make` wrote is what `solve` gets, a wrong key or
    /// type is named with the file, and the sections `solve` does not read
    /// are skipped.
    #[test]
    fn activation_and_lumen_are_read_through_the_typed_sections() {
        let t = tempfile::tempdir().unwrap();
        let d = crate::params::defaults();
        let typed = crate::sections::Sections::from_flat(&d).unwrap();
        let write = |text: &str| std::fs::write(t.path().join("parameters.toml"), text).unwrap();
        let good = "[repair]\nsmooth_iterations = 10\n\n[activation]\nalpha_c = 0.3\nalpha_l = 0.2\nbeta_1 = 10.0\nbeta_2 = 10\nv_th = 0.5\n\n[lumen]\npressure = 2\n";
        write(good);
        let a = mech::activation(t.path()).unwrap();
        assert_eq!(
            a,
            gut_solver::mech::Activation {
                alpha_c: 0.3,
                ..typed.activation
            }
        );
        assert_eq!(
            mech::luminal_pressure(t.path(), None, 1.0).unwrap(),
            (2.0, "parameters.toml [lumen] pressure")
        );
        assert_eq!(
            mech::luminal_pressure(t.path(), Some(3.0), 1.0).unwrap().0,
            3.0
        );
        // no [lumen]: the fallback; out of range: refused, naming the file
        write(&good.replace("[lumen]\npressure = 2\n", ""));
        assert_eq!(
            mech::luminal_pressure(t.path(), None, 1.0).unwrap(),
            (1.0, "default")
        );
        write(&good.replace("pressure = 2", "pressure = 80"));
        let e = mech::luminal_pressure(t.path(), None, 1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("parameters.toml") && e.contains("80"), "{e}");
        write(&good.replace("pressure = 2", "pressure = \"high\""));
        let e = mech::luminal_pressure(t.path(), None, 1.0).unwrap_err();
        let m = e.to_string();
        assert!(
            matches!(e, Error::Input(_)) && m.contains("parameters.toml` line 12"),
            "{m}"
        );
        // an unknown key in [activation] is named
        write(&good.replace("v_th", "v_thr"));
        let e = mech::activation(t.path()).unwrap_err().to_string();
        assert!(e.contains("v_thr"), "{e}");
    }
}
