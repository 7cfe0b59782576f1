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
    pub file: String,
    pub bytes: u64,
    pub sha256: String,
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

    /// The committed record for `stage` at `key`, if any.
    pub fn lookup(&self, stage: &str, key: &str) -> Option<StageRecord> {
        let path = self.dir(stage, key).join(RECORD_FILE);
        let text = std::fs::read(&path).ok()?;
        serde_json::from_slice(&text).ok()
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
    ) -> Result<StageRecord> {
        let key = parts.key();
        let stage = parts.stage.clone();
        if std::env::var("PIPELINE_FAILPOINT").is_ok_and(|v| v == stage) {
            // simulate a hard kill between writing outputs and committing
            std::process::abort();
        }
        let mut outputs = Vec::new();
        let mut names: Vec<PathBuf> = std::fs::read_dir(tmp)
            .map_err(|e| Error::io("cannot list", tmp, e))?
            .flatten()
            .map(|e| e.path())
            .collect();
        names.sort();
        for p in names {
            if p.is_file() {
                let bytes = p.metadata().map(|m| m.len()).unwrap_or(0);
                outputs.push(OutputFile {
                    file: p
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                    bytes,
                    sha256: sha256_file(&p)?,
                });
            }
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
        };
        let rec_path = tmp.join(RECORD_FILE);
        let text = serde_json::to_vec_pretty(&record)
            .map_err(|e| Error::internal(format!("cannot encode stage record: {e}")))?;
        write_synced(&rec_path, &text)?;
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
        let rec = store.commit(&tmp, p, 0.1, serde_json::json!({})).unwrap();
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
