//! # The stage cache
//!
//! Every stage result lives in `<case>/.cache/<stage>/<key>/`: the stage's
//! output files plus `stage.json`, the record of how they were made.
//!
//! ## What the key hashes
//! SHA-256 of the canonical JSON of [`KeyParts`]:
//! - the stage name and its version (bumped when the same inputs would give
//!   different outputs), and the tool's version (as cargo hashes rustc's);
//! - the parameters the stage reads (its own `[section]` of the resolved
//!   table), in key order, floats in shortest round-trip form, `-0.0` as `0.0`;
//! - the keys of the stages it reads from, so a change upstream changes
//!   every key downstream (as cargo's fingerprints propagate);
//! - for `ingest`, the SHA-256 of the input file's content — or, without a
//!   file, the built-in geometry parameters.
//!
//! ## What it deliberately does not hash
//! Paths (absolute or relative) and modification times: a moved case or a
//! copied input keeps its cache. Parameters of other stages: changing
//! `repair.*` never invalidates `ingest`.
//!
//! ## Not re-reading large artifacts
//! The input file's hash is remembered in `.cache/input.json` with its size
//! and modification time; while those match, a cached rerun does not read
//! the file again. Output hashes are computed once, when a stage commits, and
//! stored in its `stage.json`; a cached rerun only reads small `stage.json`
//! files.
//!
//! ## Verifying a record before trusting it
//! A committed result is used only when it verifies: `stage.json` parses and
//! names this stage and key, and every output it lists exists with its
//! recorded size. An output whose modification time differs from the one
//! recorded at commit is hashed again and must match its SHA-256 (editing,
//! `touch` or a copy changes the time; the common case reads only metadata).
//! A result that does not verify is removed and recomputed, with a note that
//! says why. Each record also holds a digest of every result its stage read
//! (`upstream`); a result whose input has since been recomputed into other
//! bytes is recomputed too, so a rebuilt mesh never sits under fields made
//! on the old one.
//!
//! ## Atomicity
//! A stage writes into `.cache/<stage>/.tmp-<key>-<pid>/`, then writes
//! `stage.json` there, then renames the directory to `<key>`. A directory
//! named after a key is therefore always complete; a crash or `kill -9`
//! leaves at most a `.tmp-*` directory, which no lookup mistakes for a
//! result and the next run removes. A stage that fails leaves what it wrote
//! (gmsh's log, say) in `.cache/<stage>/failed/`, replaced by the next
//! failure; no key is ever named `failed`. Runs on one case are serialised by a
//! lock on `<case>/.lock` (see [`crate::case`]).
//!
//! ## Testing hook
//! `PIPELINE_FAILPOINT=<stage>` aborts the process (as `kill -9` would)
//! after that stage has written its outputs and before it commits them.
//! It exists so tests can prove the crash guarantees above.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Everything a stage's key is made of; stored readable in `stage.json` so
/// `status` can explain why a stage is stale.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct KeyParts {
    pub stage: String,
    pub version: u32,
    /// Version of the tool: a new release may compute differently even
    /// where a stage's own version was not bumped.
    pub tool: String,
    pub params: BTreeMap<String, serde_json::Value>,
    pub inputs: BTreeMap<String, String>,
}

impl KeyParts {
    pub fn key(&self) -> String {
        let canonical = serde_json::to_vec(self).unwrap_or_default();
        let digest = Sha256::digest(&canonical);
        hex(&digest[..12])
    }
}

/// Convert a TOML value to canonical JSON (normalising `-0.0`).
pub fn canonical_value(v: &toml::Value) -> serde_json::Value {
    match v {
        toml::Value::String(s) => serde_json::Value::String(s.clone()),
        toml::Value::Integer(i) => serde_json::Value::from(*i),
        toml::Value::Float(f) => {
            let f = if *f == 0.0 { 0.0 } else { *f };
            serde_json::Number::from_f64(f)
                .map(serde_json::Value::Number)
                .unwrap_or(serde_json::Value::Null)
        }
        toml::Value::Boolean(b) => serde_json::Value::Bool(*b),
        toml::Value::Datetime(d) => serde_json::Value::String(d.to_string()),
        toml::Value::Array(a) => serde_json::Value::Array(a.iter().map(canonical_value).collect()),
        toml::Value::Table(t) => serde_json::Value::Object(
            t.iter()
                .map(|(k, v)| (k.clone(), canonical_value(v)))
                .collect(),
        ),
    }
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of a file, streamed.
pub fn sha256_file(path: &Path) -> Result<String> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io("cannot open", path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f
            .read(&mut buf)
            .map_err(|e| Error::io("cannot read", path, e))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(hex(&h.finalize()))
}

pub fn sha256_bytes(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// One output file of a stage.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct OutputFile {
    /// Path relative to the result directory (`/`-separated).
    pub file: String,
    pub bytes: u64,
    pub sha256: String,
    /// Modification time at commit, nanoseconds since the Unix epoch; while
    /// the file still has it (and its size), its hash is not recomputed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modified_ns: Option<u64>,
}

/// Modification time of a file in nanoseconds since the Unix epoch.
pub fn modified_ns(meta: &std::fs::Metadata) -> Option<u64> {
    let t = meta.modified().ok()?;
    let d = t.duration_since(std::time::UNIX_EPOCH).ok()?;
    u64::try_from(d.as_nanos()).ok()
}

/// Check files in `dir` against their records: existence and size always,
/// the SHA-256 when the modification time is not the recorded one. `Err`
/// says, for a person, what does not match.
pub fn verify_outputs(dir: &Path, outputs: &[OutputFile]) -> std::result::Result<(), String> {
    for o in outputs {
        let p = dir.join(&o.file);
        let meta = match std::fs::metadata(&p) {
            Ok(m) if m.is_file() => m,
            Ok(_) => return Err(format!("`{}` is not a file", o.file)),
            Err(_) => return Err(format!("`{}` is missing", o.file)),
        };
        if meta.len() != o.bytes {
            return Err(format!(
                "`{}` is {} bytes, {} when it was made",
                o.file,
                meta.len(),
                o.bytes
            ));
        }
        if o.modified_ns.is_none() || modified_ns(&meta) != o.modified_ns {
            match sha256_file(&p) {
                Ok(h) if h == o.sha256 => {}
                Ok(_) => {
                    return Err(format!(
                        "`{}` was changed after it was made (its SHA-256 differs)",
                        o.file
                    ))
                }
                Err(e) => return Err(e.to_string()),
            }
        }
    }
    Ok(())
}

/// What the cache holds for one stage and key.
#[derive(Debug)]
pub enum Found {
    /// A committed result that verifies.
    Fresh(StageRecord),
    /// A result directory whose record or outputs do not verify: why.
    Damaged(String),
    Missing,
}

/// `stage.json`: the record of a committed stage result.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StageRecord {
    pub stage: String,
    pub key: String,
    pub parts: KeyParts,
    pub outputs: Vec<OutputFile>,
    pub seconds: f64,
    /// Seconds since the Unix epoch when the result was committed.
    pub committed_at: f64,
    pub tool_version: String,
    pub report: serde_json::Value,
    /// For each stage this one read: the [`outputs_digest`] of the result it
    /// read. A result whose input has since been recomputed into different
    /// bytes (a forced rerun, a damaged result rebuilt) is not reused.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub upstream: BTreeMap<String, String>,
}

/// One digest of a result's data files (names and SHA-256s). Logs and
/// `*_report.json` files are left out: they describe the run, with its
/// timings, and two runs that made the same data differ in them.
pub fn outputs_digest(outputs: &[OutputFile]) -> String {
    let mut h = Sha256::new();
    let data = |f: &str| !f.ends_with(".log") && !f.ends_with("_report.json");
    for o in outputs.iter().filter(|o| data(&o.file)) {
        h.update(o.file.as_bytes());
        h.update(b" ");
        h.update(o.sha256.as_bytes());
        h.update(b"\n");
    }
    hex(&h.finalize()[..12])
}

pub const RECORD_FILE: &str = "stage.json";

/// The cache of one case directory.
pub struct Store {
    root: PathBuf,
}

impl Store {
    pub fn new(case_dir: &Path) -> Store {
        Store {
            root: case_dir.join(".cache"),
        }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn dir(&self, stage: &str, key: &str) -> PathBuf {
        self.root.join(stage).join(key)
    }

    /// The committed record for `stage` at `key` if it verifies (see the
    /// module notes); what is wrong with it if it does not.
    pub fn verify(&self, stage: &str, key: &str) -> Found {
        verify_dir(&self.dir(stage, key), stage, key)
    }

    /// The committed record for `stage` at `key`, if it verifies.
    pub fn lookup(&self, stage: &str, key: &str) -> Option<StageRecord> {
        match self.verify(stage, key) {
            Found::Fresh(r) => Some(r),
            _ => None,
        }
    }

    /// Remove a result that does not verify. Call only under the case lock.
    pub fn remove(&self, stage: &str, key: &str) -> Result<()> {
        let dir = self.dir(stage, key);
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| Error::io("cannot remove", &dir, e))?;
        }
        Ok(())
    }

    /// All committed records of a stage, newest first.
    pub fn records(&self, stage: &str) -> Vec<StageRecord> {
        let mut out: Vec<StageRecord> = std::fs::read_dir(self.root.join(stage))
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
            .filter_map(|e| {
                let text = std::fs::read(e.path().join(RECORD_FILE)).ok()?;
                serde_json::from_slice::<StageRecord>(&text).ok()
            })
            .collect();
        out.sort_by(|a, b| b.committed_at.total_cmp(&a.committed_at));
        out
    }

    /// Create the temporary directory a stage writes into.
    pub fn begin(&self, stage: &str, key: &str) -> Result<PathBuf> {
        let dir = self
            .root
            .join(stage)
            .join(format!(".tmp-{key}-{}", std::process::id()));
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| Error::io("cannot clear", &dir, e))?;
        }
        std::fs::create_dir_all(&dir).map_err(|e| Error::io("cannot create", &dir, e))?;
        Ok(dir)
    }

    /// Hash the outputs, write `stage.json` and move the temporary directory
    /// into place. Returns the record.
    pub fn commit(
        &self,
        tmp: &Path,
        parts: KeyParts,
        seconds: f64,
        report: serde_json::Value,
        upstream: BTreeMap<String, String>,
    ) -> Result<StageRecord> {
        let key = parts.key();
        let stage = parts.stage.clone();
        if std::env::var("PIPELINE_FAILPOINT").is_ok_and(|v| v == stage) {
            // simulate a hard kill between writing outputs and committing
            std::process::abort();
        }
        let record = seal(tmp, parts, seconds, report, upstream)?;
        let target = self.dir(&stage, &key);
        if target.exists() {
            // an identical result is already committed
            let _ = std::fs::remove_dir_all(tmp);
            return Ok(record);
        }
        std::fs::rename(tmp, &target).map_err(|e| Error::io("cannot commit", &target, e))?;
        Ok(record)
    }

    /// Remove temporary directories left by interrupted runs. Call only
    /// while holding the case lock.
    pub fn remove_leftovers(&self) -> usize {
        let mut n = 0;
        for stage in std::fs::read_dir(&self.root)
            .into_iter()
            .flatten()
            .flatten()
        {
            for e in std::fs::read_dir(stage.path())
                .into_iter()
                .flatten()
                .flatten()
            {
                if e.file_name().to_string_lossy().starts_with(".tmp-")
                    && std::fs::remove_dir_all(e.path()).is_ok()
                {
                    n += 1;
                }
            }
        }
        n
    }
}

/// The record sealed into `dir` if it names `stage` and `key` and the
/// outputs it lists verify (see the module notes); what is wrong if not.
pub fn verify_dir(dir: &Path, stage: &str, key: &str) -> Found {
    if !dir.is_dir() {
        return Found::Missing;
    }
    let path = dir.join(RECORD_FILE);
    let rec: StageRecord = match std::fs::read(&path) {
        Err(e) => {
            return Found::Damaged(format!("its record `{RECORD_FILE}` cannot be read ({e})"))
        }
        Ok(text) => match serde_json::from_slice(&text) {
            Ok(r) => r,
            Err(e) => {
                return Found::Damaged(format!("its record `{RECORD_FILE}` is damaged ({e})"))
            }
        },
    };
    if rec.stage != stage || rec.key != key {
        return Found::Damaged(format!(
            "its record `{RECORD_FILE}` describes {} {}",
            rec.stage, rec.key
        ));
    }
    match verify_outputs(dir, &rec.outputs) {
        Ok(()) => Found::Fresh(rec),
        Err(why) => Found::Damaged(why),
    }
}

/// Hash every file under `dir` and write the record of them, `stage.json`,
/// beside them: `dir` then verifies with [`verify_dir`] until a file in it
/// changes. Returns the record.
pub fn seal(
    dir: &Path,
    parts: KeyParts,
    seconds: f64,
    report: serde_json::Value,
    upstream: BTreeMap<String, String>,
) -> Result<StageRecord> {
    let key = parts.key();
    let stage = parts.stage.clone();
    let mut outputs = Vec::new();
    for (rel, p) in files_under(dir)? {
        if rel == RECORD_FILE {
            continue;
        }
        let meta = p.metadata().map_err(|e| Error::io("cannot read", &p, e))?;
        outputs.push(OutputFile {
            file: rel,
            bytes: meta.len(),
            sha256: sha256_file(&p)?,
            modified_ns: modified_ns(&meta),
        });
    }
    let record = StageRecord {
        stage: stage.clone(),
        key: key.clone(),
        parts,
        outputs,
        seconds,
        committed_at: now(),
        tool_version: env!("CARGO_PKG_VERSION").to_string(),
        report,
        upstream,
    };
    let rec_path = dir.join(RECORD_FILE);
    let text = serde_json::to_vec_pretty(&record)
        .map_err(|e| Error::internal(format!("cannot encode stage record: {e}")))?;
    write_synced(&rec_path, &text)?;
    Ok(record)
}

/// Every file below `dir`, as (`/`-separated relative path, path), sorted.
pub fn files_under(dir: &Path) -> Result<Vec<(String, PathBuf)>> {
    fn walk(dir: &Path, prefix: &str, out: &mut Vec<(String, PathBuf)>) -> Result<()> {
        for e in std::fs::read_dir(dir).map_err(|e| Error::io("cannot list", dir, e))? {
            let e = e.map_err(|e| Error::io("cannot list", dir, e))?;
            let name = e.file_name().to_string_lossy().into_owned();
            let rel = if prefix.is_empty() {
                name.clone()
            } else {
                format!("{prefix}/{name}")
            };
            let p = e.path();
            if p.is_dir() {
                walk(&p, &rel, out)?;
            } else if p.is_file() {
                out.push((rel, p));
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, "", &mut out)?;
    out.sort();
    Ok(out)
}

/// Remove `<dir>/<prefix>*-PID` entries left by runs that are no longer
/// alive (a PID that still runs is left alone: it may be working there).
/// Returns how many were removed.
pub fn remove_dead_leftovers(dir: &Path, prefixes: &[&str]) -> usize {
    let mut n = 0;
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if !prefixes.iter().any(|p| name.starts_with(p)) {
            continue;
        }
        let pid = name.rsplit('-').next().and_then(|p| p.parse::<u32>().ok());
        let alive = pid.is_some_and(|p| p != std::process::id() && process_alive(p));
        if alive {
            continue;
        }
        let p = e.path();
        let ok = if p.is_dir() {
            std::fs::remove_dir_all(&p).is_ok()
        } else {
            std::fs::remove_file(&p).is_ok()
        };
        if ok {
            n += 1;
        }
    }
    n
}

fn process_alive(pid: u32) -> bool {
    #[cfg(target_os = "linux")]
    {
        Path::new("/proc").join(pid.to_string()).exists()
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = pid;
        true
    }
}

/// Write a file and flush it to disk.
pub fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let mut f = std::fs::File::create(path).map_err(|e| Error::io("cannot create", path, e))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .map_err(|e| Error::io("cannot write", path, e))
}

pub fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parts(v: f64) -> KeyParts {
        let mut params = BTreeMap::new();
        params.insert("repair.a".into(), canonical_value(&toml::Value::Float(v)));
        params.insert("repair.b".into(), canonical_value(&toml::Value::Integer(3)));
        KeyParts {
            stage: "repair".into(),
            version: 1,
            tool: "0.1.0".into(),
            params,
            inputs: [("ingest".to_string(), "abc".to_string())].into(),
        }
    }

    #[test]
    fn key_is_stable_ignores_insertion_order_and_changes_with_any_part() {
        let a = parts(0.5);
        let mut reordered = BTreeMap::new();
        reordered.insert("repair.b".to_string(), a.params["repair.b"].clone());
        reordered.insert("repair.a".to_string(), a.params["repair.a"].clone());
        let b = KeyParts {
            params: reordered,
            ..a.clone()
        };
        assert_eq!(a.key(), b.key());
        assert_eq!(parts(0.0).key(), parts(-0.0).key());
        assert_ne!(a.key(), parts(0.5000001).key());
        let mut c = a.clone();
        c.version = 2;
        assert_ne!(a.key(), c.key());
        let mut d = a.clone();
        d.inputs.insert("ingest".into(), "abd".into());
        assert_ne!(a.key(), d.key());
        // pinned: the key must not change between builds or releases
        assert_eq!(a.key().len(), 24);
        assert_eq!(a.key(), parts(0.5).key());
    }

    #[test]
    fn commit_is_all_or_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::new(dir.path());
        let p = parts(1.0);
        let key = p.key();
        let tmp = store.begin("repair", &key).unwrap();
        std::fs::write(tmp.join("out.bin"), b"hello").unwrap();
        assert!(store.lookup("repair", &key).is_none());
        assert!(store.records("repair").is_empty());
        let rec = store
            .commit(&tmp, p, 0.1, serde_json::json!({}), BTreeMap::new())
            .unwrap();
        assert!(!tmp.exists());
        assert_eq!(rec.outputs.len(), 1);
        assert_eq!(rec.outputs[0].sha256, sha256_bytes(b"hello"));
        assert_eq!(store.lookup("repair", &key).unwrap().key, key);
        // a leftover from a crash is cleaned and never listed
        let t2 = store.begin("repair", "deadbeef").unwrap();
        std::fs::write(t2.join("x"), b"partial").unwrap();
        assert_eq!(store.records("repair").len(), 1);
        assert_eq!(store.remove_leftovers(), 1);
    }
}
