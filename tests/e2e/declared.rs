//! A stage reads only the parameter sections it declares: they are what its
//! cache key hashes (`Stage::sections`), so a value read from any other
//! section would change the stage's result without changing its key, and a
//! stale result would be reused.
//!
//! For each stage of a built case, every key of every section the stage
//! does not declare is set to another value its rule accepts, and the stage
//! is run again on the same inputs: its files must come out byte for byte
//! the same.

use super::*;
use pipeline::case::{Case, CaseConfig};
use pipeline::params::{self, Params};
use pipeline::stage::{StageCtx, STAGES};
use toml::Value;

/// Other values `key` accepts than `v` (by its rule, where it has one).
fn alternatives(key: &str, v: &Value) -> Vec<Value> {
    let candidates: Vec<Value> = match v {
        Value::Boolean(b) => vec![Value::Boolean(!b)],
        Value::Integer(i) => [i + 1, i - 1, 2 * i, 1, 3]
            .into_iter()
            .map(Value::Integer)
            .collect(),
        Value::Float(x) if *x != 0.0 => [1.1 * x, 0.9 * x, 2.0 * x, 0.5 * x, -x]
            .into_iter()
            .map(Value::Float)
            .collect(),
        Value::Float(_) => [0.1, 0.5, 1.0, 0.01, 2.0, -0.1]
            .into_iter()
            .map(Value::Float)
            .collect(),
        Value::String(s) => match params::words(key) {
            Some(w) => w
                .iter()
                .filter(|x| **x != s.as_str())
                .map(|x| Value::String(x.to_string()))
                .collect(),
            None => vec![],
        },
        _ => vec![],
    };
    candidates
        .into_iter()
        .filter(|c| c != v && params::problem(key, c).is_none())
        .collect()
}

/// The case's parameters with every key outside `declared` changed to
/// another value that still resolves (keys whose change another key's rule
/// refuses, and lists, keep theirs); and the keys changed.
fn perturbed(case: &Case, declared: &[&str]) -> (Params, Vec<String>) {
    let template = case
        .config
        .template
        .as_deref()
        .map(|t| params::load_template(t).unwrap());
    let mut sets: Vec<(String, Value)> = case
        .config
        .set
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let base = case.params().unwrap();
    let mut changed = Vec::new();
    for (k, v) in &base.values {
        let section = k.split_once('.').map_or(k.as_str(), |(s, _)| s);
        if declared.contains(&section) {
            continue;
        }
        for c in alternatives(k, v) {
            let mut trial = sets.clone();
            trial.push((k.clone(), c));
            if Params::resolve(template.as_ref(), &trial).is_ok() {
                sets = trial;
                changed.push(k.clone());
                break;
            }
        }
    }
    (Params::resolve(template.as_ref(), &sets).unwrap(), changed)
}

/// Where two files differ: the first differing line of a text, else the
/// first differing byte.
fn first_difference(a: &[u8], b: &[u8]) -> String {
    if let (Ok(x), Ok(y)) = (std::str::from_utf8(a), std::str::from_utf8(b)) {
        if let Some((k, (l, m))) = x
            .lines()
            .zip(y.lines())
            .enumerate()
            .find(|(_, (l, m))| l != m)
        {
            return format!("line {}: `{l}` then `{m}`", k + 1);
        }
    }
    let k = a
        .iter()
        .zip(b)
        .position(|(x, y)| x != y)
        .unwrap_or(a.len().min(b.len()));
    format!(
        "{} then {} bytes, first difference at byte {k}",
        a.len(),
        b.len()
    )
}

fn drop_timings(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| !k.contains("seconds"));
            m.values_mut().for_each(drop_timings);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(drop_timings),
        _ => {}
    }
}

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        // the record of the run and gmsh's log (its clock) are not results
        if !p.is_file() || name == "stage.json" || name.ends_with(".log") {
            continue;
        }
        let mut bytes = std::fs::read(&p).unwrap();
        // a report's timings are not results
        if name.ends_with(".json") {
            if let Ok(mut v) = serde_json::from_slice::<serde_json::Value>(&bytes) {
                drop_timings(&mut v);
                bytes = serde_json::to_vec_pretty(&v).unwrap();
            }
        }
        out.insert(name, bytes);
    }
    out
}

fn stages_read_only_their_sections(template: &str, sets: &[(&str, Value)]) {
    let t = tempfile::tempdir().unwrap();
    let config = CaseConfig {
        input: None,
        template: Some(template.into()),
        set: sets
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect(),
    };
    let (case, _lock) = Case::create(&t.path().join("c.case"), config, false, |_| {}).unwrap();
    case.save_config().unwrap();
    let params = case.params().unwrap();
    let plan = pipeline::runner::plan(&case, &params).unwrap();
    let names = pipeline::stage::names();
    let ui = pipeline::ui::Ui::new(true);
    let runs = pipeline::runner::execute(&case, &params, &plan, &names, &[], ui).unwrap();
    let dir_of = |name: &str| {
        runs.iter()
            .find(|r| r.name == name)
            .map(|r| r.dir.clone())
            .unwrap_or_else(|| panic!("no run of {name}"))
    };
    let mut tried = 0;
    for stage in STAGES {
        let declared = stage.sections(&case);
        let (pp, changed) = perturbed(&case, &declared);
        if changed.is_empty() {
            continue; // it declares every section (the bundle)
        }
        tried += 1;
        let outside = pp
            .values
            .keys()
            .filter(|k| !declared.iter().any(|d| k.starts_with(&format!("{d}."))))
            .count();
        // every key but the lists (planes, ranges, points) takes another value
        assert!(
            changed.len() * 10 >= outside * 9,
            "{template}: only {} of the {outside} keys outside {declared:?} could be changed",
            changed.len()
        );
        eprintln!(
            "{template}: {}: {} of {outside} keys outside its sections changed",
            stage.name(),
            changed.len()
        );
        let out = t.path().join(format!("again-{}", stage.name()));
        std::fs::create_dir(&out).unwrap();
        let ctx = StageCtx {
            case: &case,
            params: &pp,
            inputs: stage.deps().iter().map(|d| (*d, dir_of(d))).collect(),
            out: &out,
            progress: &stages::progress::NoProgress,
        };
        if let Err(e) = stage.run(&ctx) {
            panic!(
                "{template}: stage `{}` failed with only the sections it does not declare ({}) changed: {e}",
                stage.name(),
                changed.join(", ")
            );
        }
        let (before, after) = (files(&dir_of(stage.name())), files(&out));
        assert_eq!(
            before.keys().collect::<Vec<_>>(),
            after.keys().collect::<Vec<_>>(),
            "{template}: stage `{}`",
            stage.name()
        );
        for (f, bytes) in &before {
            assert!(
                after[f] == *bytes,
                "{template}: stage `{}` wrote another `{f}` ({}) with only sections it does not declare changed \
                 (it declares {declared:?}; changed: {})",
                stage.name(),
                first_difference(bytes, &after[f]),
                changed.join(", ")
            );
        }
    }
    assert!(tried >= STAGES.len() - 1, "{tried} stages tried");
}

#[test]
fn a_stage_reads_only_the_parameter_sections_its_key_hashes() {
    if !gmsh_available() {
        return;
    }
    // a coarse adhesion case: zones, regions and springs in the fields
    stages_read_only_their_sections("adhesion", &[("geometry.edge", Value::Float(0.5))]);
    // and the balloon's second body
    stages_read_only_their_sections(
        "balloon-distension",
        &[
            ("geometry.edge", Value::Float(0.5)),
            ("geometry.length", Value::Float(10.0)),
        ],
    );
}
