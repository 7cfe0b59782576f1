//! Plans and runs stages: computes every key, reuses committed results,
//! runs what is missing in order, and commits each result atomically.

use crate::cache::{
    canonical_value, outputs_digest, Found, KeyParts, OutputFile, StageRecord, Store,
};
use crate::case::Case;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::stage::{Stage, StageCtx, STAGES};
use crate::ui::Ui;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub struct Planned {
    pub stage: &'static dyn Stage,
    pub parts: KeyParts,
    pub key: String,
}

/// Compute the key of every stage for the case as configured now.
pub fn plan(case: &Case, params: &Params) -> Result<Vec<Planned>> {
    plan_with(case, params, false)
}

/// [`plan`] for reporting: an input that cannot be read (a moved input
/// file) does not stop the plan; it becomes part of the key, so the stage
/// shows as stale with the reason.
pub fn plan_for_status(case: &Case, params: &Params) -> Result<Vec<Planned>> {
    plan_with(case, params, true)
}

fn plan_with(case: &Case, params: &Params, lenient: bool) -> Result<Vec<Planned>> {
    let mut keys: BTreeMap<&str, String> = BTreeMap::new();
    let mut out = Vec::new();
    for &stage in STAGES {
        let mut p = BTreeMap::new();
        for section in stage.sections(case) {
            for (k, v) in params.section(section) {
                p.insert(k, canonical_value(&v));
            }
        }
        let mut inputs = match stage.extra_inputs(case) {
            Ok(i) => i,
            Err(e) if lenient => [("unavailable".to_string(), e.to_string())].into(),
            Err(e) => return Err(e),
        };
        for d in stage.deps() {
            let k = keys.get(d).ok_or_else(|| {
                Error::internal(format!(
                    "stage `{}` listed before its input `{d}`",
                    stage.name()
                ))
            })?;
            inputs.insert(format!("stage:{d}"), k.clone());
        }
        let parts = KeyParts {
            stage: stage.name().to_string(),
            version: stage.version(),
            tool: env!("CARGO_PKG_VERSION").to_string(),
            params: p,
            inputs,
        };
        let key = parts.key();
        keys.insert(stage.name(), key.clone());
        out.push(Planned { stage, parts, key });
    }
    Ok(out)
}

/// One line of the `--json` report.
#[derive(Debug, Clone, Serialize)]
pub struct StageRun {
    pub name: String,
    pub key: String,
    pub cached: bool,
    pub seconds: f64,
    /// Directory holding the stage's outputs.
    pub dir: PathBuf,
}

/// Bring `targets` (and whatever they need) up to date. `force` stages are
/// recomputed even when cached. The caller holds the case lock.
/// Remove what an interrupted run left (unfinished results, half-published
/// directories), and say so.
fn remove_leftovers(case: &Case, store: &Store, ui: &Ui) {
    let removed = store.remove_leftovers()
        + STAGES
            .iter()
            .filter_map(|s| s.published_as())
            .map(|d| {
                let (tmp, old) = (format!(".{d}.tmp-"), format!(".{d}.old-"));
                crate::cache::remove_dead_leftovers(&case.dir, &[&tmp, &old])
            })
            .sum::<usize>();
    if removed > 0 {
        ui.note(&format!(
            "removed {removed} unfinished stage result(s) left by an interrupted run"
        ));
    }
}

/// The targets plus their upstream closure.
fn needed_stages<'a>(plan: &'a [Planned], targets: &[&'a str]) -> Vec<&'a str> {
    let mut needed: Vec<&str> = targets.to_vec();
    for p in plan.iter().rev() {
        if needed.contains(&p.stage.name()) {
            for d in p.stage.deps() {
                if !needed.contains(d) {
                    needed.push(d);
                }
            }
        }
    }
    needed
}

/// Run `stage` in `ctx`; a result without every file the stage declares
/// is an error of ours, and nothing of it is kept.
fn run_stage(stage: &dyn Stage, ctx: &StageCtx) -> Result<crate::stage::StageOutput> {
    let name = stage.name();
    stage.run(ctx).and_then(|o| {
        let missing: Vec<String> = stage
            .outputs()
            .into_iter()
            .filter(|f| !ctx.out.join(f).is_file())
            .map(|f| format!("`{f}`"))
            .collect();
        if missing.is_empty() {
            Ok(o)
        } else {
            Err(Error::internal(format!(
                "stage `{name}` finished without writing {}, which every result of it holds: nothing was kept; please report this",
                missing.join(", ")
            )))
        }
    })
}

/// Keep what a failed attempt wrote (logs) for inspection, under a name
/// no lookup takes for a result, and point the error at it.
fn keep_failed(store: &Store, name: &str, tmp: &Path, e: Error) -> Error {
    let failed = store.root().join(name).join("failed");
    let _ = std::fs::remove_dir_all(&failed);
    if std::fs::rename(tmp, &failed).is_err() {
        let _ = std::fs::remove_dir_all(tmp);
        return e;
    }
    let from = tmp.display().to_string();
    let to = failed.display().to_string();
    match e {
        Error::Internal(m) => Error::Internal(m.replace(&from, &to)),
        Error::Input(m) => Error::Input(m.replace(&from, &to)),
        other => other,
    }
}

pub fn execute(
    case: &Case,
    params: &Params,
    plan: &[Planned],
    targets: &[&str],
    force: &[&str],
    ui: Ui,
) -> Result<Vec<StageRun>> {
    let store = Store::new(&case.dir);
    remove_leftovers(case, &store, &ui);
    let needed = needed_stages(plan, targets);
    let total = plan
        .iter()
        .filter(|p| needed.contains(&p.stage.name()))
        .count();
    let mut runs = Vec::new();
    let mut dirs: BTreeMap<&'static str, PathBuf> = BTreeMap::new();
    // digest of the outputs of each stage's current result
    let mut digests: BTreeMap<&'static str, String> = BTreeMap::new();
    for p in plan {
        let name = p.stage.name();
        if !needed.contains(&name) {
            continue;
        }
        let n = runs.len() + 1;
        let dir = store.dir(name, &p.key);
        let forced = force.contains(&name);
        let upstream = upstream_of(p, &digests);
        match verify(&store, p.stage, &p.key) {
            Found::Fresh(rec) if !forced && upstream_differs(&rec, &upstream).is_none() => {
                ui.note(&format!("[{n}/{total}] {name}: cached ({})", short(&p.key)));
                dirs.insert(name, dir.clone());
                digests.insert(name, outputs_digest(&rec.outputs));
                link_current(case, name, &p.key);
                publish(case, p.stage, &dir, &rec.outputs, ui)?;
                runs.push(StageRun {
                    name: name.into(),
                    key: p.key.clone(),
                    cached: true,
                    seconds: rec.seconds,
                    dir,
                });
                continue;
            }
            Found::Fresh(rec) => {
                if let (false, Some(d)) = (forced, upstream_differs(&rec, &upstream)) {
                    ui.note(&format!(
                        "[{n}/{total}] {name}: recomputing: its input `{d}` was recomputed since and came out different"
                    ));
                }
            }
            Found::Damaged(why) => {
                ui.note(&format!(
                    "[{n}/{total}] {name}: the cached result does not verify ({why}); recomputing it"
                ));
                store.remove(name, &p.key)?;
            }
            Found::Missing => {}
        }
        let tmp = store.begin(name, &p.key)?;
        let pb = ui.stage_progress(format!("[{n}/{total}] {name}"));
        let t0 = Instant::now();
        let inputs = p
            .stage
            .deps()
            .iter()
            .filter_map(|d| dirs.get(d).map(|dir| (*d, dir.clone())))
            .collect();
        let ctx = StageCtx {
            case,
            params,
            inputs,
            out: &tmp,
            progress: &pb,
        };
        let result = run_stage(p.stage, &ctx);
        pb.finish();
        let out = match result {
            Ok(o) => o,
            Err(e) => {
                ui.note(&format!(
                    "[{n}/{total}] {name}: failed after {:.2} s",
                    t0.elapsed().as_secs_f64()
                ));
                return Err(keep_failed(&store, name, &tmp, e));
            }
        };
        let seconds = t0.elapsed().as_secs_f64();
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| Error::io("cannot replace", &dir, e))?;
        }
        let rec: StageRecord =
            store.commit(&tmp, p.parts.clone(), seconds, out.report, upstream)?;
        digests.insert(name, outputs_digest(&rec.outputs));
        ui.note(&format!(
            "[{n}/{total}] {name}: done in {seconds:.2} s ({})",
            short(&rec.key)
        ));
        for note in &out.notes {
            ui.note(&format!("      {name}: {note}"));
        }
        dirs.insert(name, dir.clone());
        link_current(case, name, &p.key);
        publish(case, p.stage, &dir, &rec.outputs, ui)?;
        runs.push(StageRun {
            name: name.into(),
            key: p.key.clone(),
            cached: false,
            seconds,
            dir,
        });
    }
    Ok(runs)
}

/// The stage's committed result at `key` if it verifies and its record
/// lists every file the stage always writes (a record sealed without one
/// would be trusted and then fail the stage that reads it).
fn verify(store: &Store, stage: &dyn Stage, key: &str) -> Found {
    match store.verify(stage.name(), key) {
        Found::Fresh(rec) => {
            let listed = |f: &str| rec.outputs.iter().any(|o| o.file == f);
            match stage.outputs().into_iter().find(|f| !listed(f)) {
                Some(f) => {
                    Found::Damaged(format!("`{f}` is missing (its record does not list it)"))
                }
                None => Found::Fresh(rec),
            }
        }
        other => other,
    }
}

/// The digests of the current results of the stages `p` reads.
fn upstream_of(p: &Planned, digests: &BTreeMap<&str, String>) -> BTreeMap<String, String> {
    p.stage
        .deps()
        .iter()
        .filter_map(|d| digests.get(d).map(|g| (d.to_string(), g.clone())))
        .collect()
}

/// The first input whose current result is not the one `rec` was made
/// from (records written before inputs were recorded are trusted).
fn upstream_differs<'a>(rec: &StageRecord, now: &'a BTreeMap<String, String>) -> Option<&'a str> {
    if rec.upstream.is_empty() {
        return None;
    }
    now.iter()
        .find(|(d, g)| rec.upstream.get(*d) != Some(g))
        .map(|(d, _)| d.as_str())
}

/// A stage's result that is also published (the bundle, as
/// `<case>/bundle/`) is published again whenever the copy there does not
/// verify against the cached result (missing, a file changed or removed).
fn publish(
    case: &Case,
    stage: &dyn Stage,
    entry: &Path,
    outputs: &[OutputFile],
    ui: Ui,
) -> Result<()> {
    let Some(as_dir) = stage.published_as() else {
        return Ok(());
    };
    let name = stage.name();
    let published = case.dir.join(as_dir);
    let why = match crate::cache::verify_outputs(&published, outputs) {
        Ok(()) => return Ok(()),
        Err(_) if !published.exists() => None,
        Err(why) => Some(why),
    };
    let dir = stage.publish(&case.dir, entry)?;
    match why {
        Some(why) => ui.note(&format!(
            "      {name}: {} did not match the cached result ({why}); published it again",
            dir.display()
        )),
        None => ui.note(&format!("      {name}: published {}", dir.display())),
    }
    Ok(())
}

/// Whether `<case>/<as_dir>` is the copy of a stage's result `rec`.
pub fn published_matches(
    case: &Case,
    as_dir: &str,
    rec: &StageRecord,
) -> std::result::Result<(), String> {
    let published = case.dir.join(as_dir);
    if !published.exists() {
        return Err(format!("{} is missing", published.display()));
    }
    crate::cache::verify_outputs(&published, &rec.outputs).map_err(|why| {
        format!(
            "{} differs from the cached result: {why}",
            published.display()
        )
    })
}

fn short(key: &str) -> &str {
    &key[..key.len().min(12)]
}

/// `<case>/stages/<name>` → the current result, for people browsing the
/// case (best effort; the cache does not rely on it).
fn link_current(case: &Case, name: &str, key: &str) {
    #[cfg(unix)]
    {
        let dir = case.dir.join("stages");
        if std::fs::create_dir_all(&dir).is_err() {
            return;
        }
        let link = dir.join(name);
        let target = PathBuf::from("..").join(".cache").join(name).join(key);
        if std::fs::read_link(&link).is_ok_and(|t| t == target) {
            return;
        }
        let tmp = dir.join(format!(".{name}.link-{}", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        if std::os::unix::fs::symlink(&target, &tmp).is_ok() {
            let _ = std::fs::rename(&tmp, &link);
        }
    }
}

/// State of one stage for `status`.
#[derive(Debug, Clone, Serialize)]
pub struct StageStatus {
    pub name: String,
    pub key: String,
    /// `fresh`, `stale`, `missing`, or `damaged` (a cached result whose
    /// record or outputs do not verify; the next run recomputes it).
    pub state: &'static str,
    pub cached: bool,
    /// Seconds the current (fresh) or latest (stale) result took.
    pub seconds: Option<f64>,
    /// Why a stale stage is stale.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub reasons: Vec<String>,
    pub dir: PathBuf,
}

pub fn status(case: &Case, plan: &[Planned]) -> Vec<StageStatus> {
    let store = Store::new(&case.dir);
    let mut digests: BTreeMap<&str, String> = BTreeMap::new();
    plan.iter()
        .map(|p| {
            let name = p.stage.name();
            let dir = store.dir(name, &p.key);
            match verify(&store, p.stage, &p.key) {
                Found::Fresh(rec) => {
                    let upstream = upstream_of(p, &digests);
                    digests.insert(name, outputs_digest(&rec.outputs));
                    let unpublished = match upstream_differs(&rec, &upstream) {
                        Some(d) => Some(format!(
                            "its input `{d}` was recomputed since and came out different"
                        )),
                        None => p
                            .stage
                            .published_as()
                            .and_then(|d| published_matches(case, d, &rec).err())
                            .map(|w| format!("{w}; `pipeline make` publishes it again")),
                    };
                    return StageStatus {
                        name: name.into(),
                        key: p.key.clone(),
                        state: if unpublished.is_some() {
                            "stale"
                        } else {
                            "fresh"
                        },
                        cached: true,
                        seconds: Some(rec.seconds),
                        reasons: unpublished.into_iter().collect(),
                        dir,
                    };
                }
                Found::Damaged(why) => {
                    return StageStatus {
                        name: name.into(),
                        key: p.key.clone(),
                        state: "damaged",
                        cached: false,
                        seconds: None,
                        reasons: vec![format!(
                            "the cached result does not verify: {why}; the next run recomputes it"
                        )],
                        dir,
                    };
                }
                Found::Missing => {}
            }
            let records = store.records(name);
            match records.first() {
                Some(latest) => StageStatus {
                    name: name.into(),
                    key: p.key.clone(),
                    state: "stale",
                    cached: false,
                    seconds: Some(latest.seconds),
                    reasons: diff(&latest.parts, &p.parts),
                    dir,
                },
                None => StageStatus {
                    name: name.into(),
                    key: p.key.clone(),
                    state: "missing",
                    cached: false,
                    seconds: None,
                    reasons: vec![],
                    dir,
                },
            }
        })
        .collect()
}

/// Human-readable differences between an old and a new key.
pub fn diff(old: &KeyParts, new: &KeyParts) -> Vec<String> {
    let mut out = Vec::new();
    if old.version != new.version {
        out.push(format!("stage version {} → {}", old.version, new.version));
    }
    if old.tool != new.tool {
        out.push(format!("tool version {} → {}", old.tool, new.tool));
    }
    let keys: std::collections::BTreeSet<&String> =
        old.params.keys().chain(new.params.keys()).collect();
    for k in keys {
        match (old.params.get(k), new.params.get(k)) {
            (Some(a), Some(b)) if a != b => out.push(format!("param {k} {a} → {b}")),
            (None, Some(b)) => out.push(format!("param {k} now {b}")),
            (Some(a), None) => out.push(format!("param {k} ({a}) no longer read")),
            _ => {}
        }
    }
    let inputs: std::collections::BTreeSet<&String> =
        old.inputs.keys().chain(new.inputs.keys()).collect();
    for k in inputs {
        if old.inputs.get(k) != new.inputs.get(k) {
            if k == "unavailable" {
                if let Some(why) = new.inputs.get(k) {
                    out.push(why.clone());
                }
            } else if k == "input_sha256" {
                if new.inputs.contains_key(k) {
                    out.push("input file content changed".into());
                }
            } else if let Some(stage) = k.strip_prefix("stage:") {
                out.push(format!("upstream {stage} changed"));
            } else {
                out.push(format!("input {k} changed"));
            }
        }
    }
    out
}
