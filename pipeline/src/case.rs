//! A case directory: its configuration (`pipeline.toml`: input file,
//! template, overrides), its lock, and the fingerprint of its input file.

use crate::cache::{sha256_file, write_synced};
use crate::error::{Error, Result};
use crate::params::{load_template, Params, Template};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

pub const CONFIG_FILE: &str = "pipeline.toml";
pub const LOCK_FILE: &str = ".lock";

/// What the user asked for; stored in `<case>/pipeline.toml`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct CaseConfig {
    /// Absolute path of the input surface; absent for built-in geometry.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input: Option<PathBuf>,
    /// Template name or path.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub template: Option<String>,
    /// `--set` overrides, `section.key` → value.
    #[serde(default)]
    pub set: BTreeMap<String, toml::Value>,
}

pub struct Case {
    pub dir: PathBuf,
    pub config: CaseConfig,
}

impl Case {
    /// Open an existing case directory.
    pub fn open(dir: &Path) -> Result<Case> {
        let path = dir.join(CONFIG_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(Error::input(format!(
                    "`{}` is not a case directory (no {CONFIG_FILE}); create one with `pipeline make SURFACE --out {}`",
                    dir.display(),
                    dir.display()
                )))
            }
            Err(e) => return Err(Error::io("cannot read", &path, e)),
        };
        let config: CaseConfig = toml::from_str(&text)
            .map_err(|e| Error::input(format!("`{}`: {}", path.display(), e.message())))?;
        Ok(Case {
            dir: dir.to_path_buf(),
            config,
        })
    }

    /// Create the directory if needed and write the configuration.
    /// Create (or reopen) the case directory `dir` and take its lock. The
    /// lock comes first and the directory is inspected under it, so two runs
    /// that create the same case at once do not refuse each other. A folder
    /// that holds only a lock (a run killed before it wrote its config) is
    /// still a new case.
    pub fn create(
        dir: &Path,
        config: CaseConfig,
        wait: bool,
        on_wait: impl FnOnce(&str),
    ) -> Result<(Case, CaseLock)> {
        if dir.exists() && !dir.is_dir() {
            return Err(Error::input(format!(
                "`{}` exists and is not a directory; choose another --out",
                dir.display()
            )));
        }
        if dir.is_dir() && !claimed_by_a_case(dir) {
            return Err(not_a_case(dir));
        }
        std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
        let mut held = lock(dir, wait, on_wait)?;
        // a run that held the lock may have removed the case (`clean --all`,
        // or a failed first run) while this one waited: start it again
        for _ in 0..5 {
            if held.is_at(&dir.join(LOCK_FILE)) {
                break;
            }
            drop(held);
            std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
            held = lock(dir, wait, |_| {})?;
        }
        if !dir.join(CONFIG_FILE).exists() && !only_case_leftovers(dir) {
            return Err(not_a_case(dir));
        }
        let case = Case {
            dir: dir.to_path_buf(),
            config,
        };
        Ok((case, held))
    }

    pub fn save_config(&self) -> Result<()> {
        let mut text = String::from(
            "# Written by `pipeline make`; `pipeline run STAGE DIR --set k=v` updates it.\n",
        );
        text.push_str(
            &toml::to_string(&self.config)
                .map_err(|e| Error::internal(format!("cannot encode case config: {e}")))?,
        );
        let path = self.dir.join(CONFIG_FILE);
        let tmp = self.dir.join(format!(".{CONFIG_FILE}.tmp"));
        write_synced(&tmp, text.as_bytes())?;
        std::fs::rename(&tmp, &path).map_err(|e| Error::io("cannot write", &path, e))
    }

    pub fn template(&self) -> Result<Option<Template>> {
        self.config
            .template
            .as_deref()
            .map(load_template)
            .transpose()
    }

    /// The resolved parameter table of this case.
    pub fn params(&self) -> Result<Params> {
        let t = self.template()?;
        let sets: Vec<(String, toml::Value)> = self
            .config
            .set
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        Params::resolve(t.as_ref(), &sets)
    }

    /// SHA-256 of the input file, reusing the stored hash while its size
    /// and modification time are unchanged.
    pub fn input_sha256(&self) -> Result<Option<String>> {
        let Some(input) = &self.config.input else {
            return Ok(None);
        };
        let meta = std::fs::metadata(input).map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                Error::input(format!(
                    "input surface `{}` of case `{}` does not exist (moved or deleted?)",
                    input.display(),
                    self.dir.display()
                ))
            } else {
                Error::io("cannot read", input, e)
            }
        })?;
        if !meta.is_file() {
            return Err(Error::input(format!(
                "input `{}` is not a file",
                input.display()
            )));
        }
        let mtime_ns = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        let fp_path = self.dir.join(".cache").join("input.json");
        if let Ok(text) = std::fs::read(&fp_path) {
            if let Ok(fp) = serde_json::from_slice::<InputFingerprint>(&text) {
                if fp.path == *input
                    && fp.bytes == meta.len()
                    && fp.mtime_ns == mtime_ns
                    && mtime_ns != 0
                {
                    return Ok(Some(fp.sha256));
                }
            }
        }
        let sha = sha256_file(input)?;
        let fp = InputFingerprint {
            path: input.clone(),
            bytes: meta.len(),
            mtime_ns,
            sha256: sha.clone(),
        };
        if std::fs::create_dir_all(self.dir.join(".cache")).is_ok() {
            if let Ok(text) = serde_json::to_vec_pretty(&fp) {
                // best effort: a missing fingerprint only costs a re-hash
                let tmp = fp_path.with_extension("json.tmp");
                if write_synced(&tmp, &text).is_ok() {
                    let _ = std::fs::rename(&tmp, &fp_path);
                }
            }
        }
        Ok(Some(sha))
    }
}

#[derive(Debug, Serialize, Deserialize)]
struct InputFingerprint {
    path: PathBuf,
    bytes: u64,
    mtime_ns: u64,
    sha256: String,
}

/// Whether `dir` holds nothing but what a case run leaves before it writes
/// its config: the lock file and the config's temporary file.
fn only_case_leftovers(dir: &Path) -> bool {
    let leftover =
        |n: &std::ffi::OsStr| n == LOCK_FILE || n == format!(".{CONFIG_FILE}.tmp").as_str();
    std::fs::read_dir(dir)
        .map(|d| d.flatten().all(|e| leftover(&e.file_name())))
        .unwrap_or(true)
}

/// Whether `dir` is, or is becoming, a case: it holds only a run's first
/// leftovers, or a lock or config. The listing comes first: another run
/// that is creating the case writes its lock before anything else and never
/// removes it, so any of its files seen in the listing means the lock is
/// seen by the checks after it. (Checking the config first and listing
/// after lets a run that is starting in between look like foreign files.)
fn claimed_by_a_case(dir: &Path) -> bool {
    only_case_leftovers(dir) || dir.join(LOCK_FILE).is_file() || dir.join(CONFIG_FILE).is_file()
}

fn not_a_case(dir: &Path) -> Error {
    Error::input(format!(
        "`{}` is a non-empty directory that is not a case; choose another --out",
        dir.display()
    ))
}

/// A lock on a case directory (exclusive for writers, shared for readers),
/// released on drop (and by the operating system if the process dies).
pub struct CaseLock {
    _file: File,
}

impl CaseLock {
    /// Whether the locked file is still the one at `path` (not removed or
    /// replaced since it was opened).
    pub fn is_at(&self, path: &Path) -> bool {
        use std::os::unix::fs::MetadataExt;
        match (self._file.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
}

/// A shared lock for a reader (`solve`, `check`, `preview`) of a case's
/// published bundle: many readers at once, but never while a writer
/// (`make`, `run`, `clean`) republishes it. `bundle` is the bundle folder
/// (or the case folder); a bundle that is not inside a case (copied
/// elsewhere, read-only) has no lock to take and gets `None`.
pub fn read_lock(bundle: &Path, on_wait: impl FnOnce(&str)) -> Result<Option<CaseLock>> {
    // a case folder has its config, or (while its first make is starting)
    // only its lock
    let is_case = |d: &Path| d.join(CONFIG_FILE).is_file() || d.join(LOCK_FILE).is_file();
    let case_dir = if is_case(bundle) {
        bundle.to_path_buf()
    } else {
        match bundle.parent() {
            Some(p) if is_case(p) => p.to_path_buf(),
            _ => return Ok(None),
        }
    };
    let path = case_dir.join(LOCK_FILE);
    let Ok(file) = File::open(&path) else {
        return Ok(None);
    };
    match file.try_lock_shared() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            on_wait(&format!(
                "a `pipeline` run is rebuilding `{}`; waiting for it to finish before reading the bundle…",
                case_dir.display()
            ));
            file.lock_shared()
                .map_err(|e| Error::io("cannot lock", &path, e))?;
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(Error::io("cannot lock", &path, e)),
    }
    Ok(Some(CaseLock { _file: file }))
}

/// Take the case lock. If another run holds it, either wait (calling
/// `on_wait` once with a message) or refuse.
pub fn lock(dir: &Path, wait: bool, on_wait: impl FnOnce(&str)) -> Result<CaseLock> {
    let path = dir.join(LOCK_FILE);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(&path)
        .map_err(|e| Error::io("cannot open lock file", &path, e))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let holder = std::fs::read_to_string(&path).unwrap_or_default();
            let holder = holder.trim();
            let who = if holder.is_empty() {
                String::new()
            } else {
                format!(" (held by {holder})")
            };
            if !wait {
                return Err(Error::input(format!(
                    "another `pipeline` run is working on `{}`{who}; wait for it to finish or drop --no-wait",
                    dir.display()
                )));
            }
            on_wait(&format!(
                "another `pipeline` run is working on `{}`{who}; waiting for it to finish…",
                dir.display()
            ));
            file.lock()
                .map_err(|e| Error::io("cannot lock", &path, e))?;
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(Error::io("cannot lock", &path, e)),
    }
    // record the holder for the message above (best effort)
    {
        use std::io::{Seek, Write};
        let mut f = &file;
        let _ = f.set_len(0);
        let _ = f.seek(std::io::SeekFrom::Start(0));
        let _ = write!(f, "pid {}", std::process::id());
    }
    Ok(CaseLock { _file: file })
}
