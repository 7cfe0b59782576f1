//! The Debian `gmsh` command-line program: finding it, its version, running
//! it with its log captured, and judging the result (never by the exit code
//! alone: the output must exist and parse, and `Error` lines count).

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

pub const ENV: &str = "PIPELINE_GMSH";

const INSTALL: &str = "install Debian's package (`apt-get install gmsh`), or point to the program \
with `--gmsh PATH` or the PIPELINE_GMSH environment variable";

/// The gmsh executable: `$PIPELINE_GMSH` (set by `--gmsh`), else `gmsh` on PATH.
pub fn locate() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os(ENV).filter(|p| !p.is_empty()) {
        let p = PathBuf::from(p);
        if p.is_file() {
            return Ok(p);
        }
        return Err(Error::internal(format!(
            "gmsh was given as `{}`, which is not a file; {INSTALL}",
            p.display()
        )));
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for dir in std::env::split_paths(&path) {
        let c = dir.join("gmsh");
        if c.is_file() {
            return Ok(c);
        }
    }
    Err(Error::internal(format!(
        "gmsh is needed to mesh the wall volume but was not found on PATH; {INSTALL}"
    )))
}

/// `gmsh --version` (it prints to stderr), e.g. `4.8.4`.
pub fn version(exe: &Path) -> Result<String> {
    let out = Command::new(exe)
        .arg("--version")
        .output()
        .map_err(|e| Error::internal(format!("cannot run `{}`: {e}", exe.display())))?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let v = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("")
        .to_string();
    if v.is_empty() {
        return Err(Error::internal(format!(
            "`{} --version` printed nothing; is it gmsh?",
            exe.display()
        )));
    }
    Ok(v)
}

/// Run gmsh in `dir` with `args`, writing its output to `gmsh.log` there.
/// Fails (exit status 1) with the command, the status and the log's tail.
pub fn run(exe: &Path, dir: &Path, args: &[&str], expect: &Path) -> Result<String> {
    let out = Command::new(exe)
        .current_dir(dir)
        .args(args)
        .output()
        .map_err(|e| Error::internal(format!("cannot run `{}`: {e}", exe.display())))?;
    let log = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let log_path = dir.join("gmsh.log");
    std::fs::write(&log_path, &log).map_err(|e| Error::io("cannot write", &log_path, e))?;
    let errors: Vec<&str> = log
        .lines()
        .filter(|l| l.starts_with("Error") && !l.contains("0 errors"))
        .collect();
    if !out.status.success() || !errors.is_empty() || !expect.is_file() {
        let tail: Vec<&str> = log
            .lines()
            .rev()
            .take(15)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        let cmd = format!(
            "cd {} && {} {}",
            dir.display(),
            exe.display(),
            args.join(" ")
        );
        return Err(Error::internal(format!(
            "gmsh failed ({}{}); to reproduce: {cmd}\n{}\n{}\n{}\n(full log: {})",
            out.status,
            if expect.is_file() {
                ""
            } else {
                ", no mesh written"
            },
            "-".repeat(60),
            tail.join("\n"),
            "-".repeat(60),
            log_path.display()
        )));
    }
    Ok(log)
}

/// [`version`], remembered in `cache_file` while the executable's path,
/// size and modification time are unchanged (a cached rerun then does not
/// start gmsh at all).
pub fn version_cached(exe: &Path, cache_file: &Path) -> Result<String> {
    let meta = std::fs::metadata(exe).map_err(|e| Error::io("cannot stat", exe, e))?;
    let mtime = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let stamp = format!("{}|{}|{}", exe.display(), meta.len(), mtime);
    if let Ok(text) = std::fs::read_to_string(cache_file) {
        if let Some((s, v)) = text.split_once('\n') {
            if s == stamp && !v.trim().is_empty() {
                return Ok(v.trim().to_string());
            }
        }
    }
    let v = version(exe)?;
    if let Some(dir) = cache_file.parent() {
        if std::fs::create_dir_all(dir).is_ok() {
            let _ = std::fs::write(cache_file, format!("{stamp}\n{v}\n"));
        }
    }
    Ok(v)
}

/// The mesher's version as key material of a stage that runs gmsh: its
/// version changes the mesh, as cargo hashes rustc's.
pub fn version_input(case: &crate::case::Case) -> std::collections::BTreeMap<String, String> {
    let cache = case.dir.join(".cache").join("gmsh-version");
    let v = locate()
        .and_then(|exe| version_cached(&exe, &cache))
        .unwrap_or_else(|_| "missing".into());
    [("gmsh_version".to_string(), v)].into()
}
