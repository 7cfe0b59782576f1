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
        .env_clear()
        .envs(environment())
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

/// How a run of gmsh failed. Only [`Failure::Mesher`] is a failure of the
/// 3-D mesher on this input (another algorithm may succeed); a gmsh that
/// was killed or could not be started is a failure of the run itself.
#[derive(Debug)]
pub enum FailureKind {
    /// gmsh could not be started.
    Spawn(String),
    /// gmsh was ended by a signal (killed, out of memory, a crash).
    Signal(i32),
    /// gmsh finished, and reported that its 3-D mesher failed (an `Error`
    /// line while meshing in 3-D, e.g. a boundary it could not recover).
    Mesher,
    /// gmsh finished otherwise unsuccessfully: a non-zero exit status, an
    /// `Error` line outside the 3-D meshing, or no mesh written.
    Other,
}

/// A failed run of gmsh: what happened, with the command to reproduce it
/// and the log's tail.
#[derive(Debug)]
pub struct Failure {
    pub kind: FailureKind,
    pub message: String,
}

impl From<Failure> for Error {
    fn from(f: Failure) -> Error {
        Error::internal(f.message)
    }
}

/// Whether an `Error` line of gmsh's log is its 3-D mesher's: it follows
/// gmsh's "Meshing 3D" line, or names the 3-D mesh or boundary recovery.
fn mesher_errors(log: &str) -> bool {
    let mut in_3d = false;
    for l in log.lines() {
        if l.contains("Meshing 3D") {
            in_3d = true;
        }
        if l.starts_with("Error") && !l.contains("0 errors") {
            let lower = l.to_ascii_lowercase();
            if in_3d || lower.contains("3d") || lower.contains("recover") {
                return true;
            }
        }
    }
    false
}

/// The environment gmsh runs in: fixed, so that its mesh is a function of
/// its input files and options alone. gmsh reads options at startup from
/// `$HOME/.gmshrc` and `$HOME/.gmsh-options` (the GUI's "save options as
/// default" writes the latter: a saved `Mesh.ElementOrder = 2` makes every
/// later mesh second-order), and it reads `GMSH_HOME`, the `OMP_*` and
/// `GOMP_*` variables, OpenCascade's `MMGT_*`, `PATH` and the locale's
/// variables. So HOME names no folder, numbers are formatted in the C
/// locale, OpenMP takes its thread count from the command line (`-nt`)
/// alone, and nothing else of the caller's environment reaches it. A gmsh
/// of one's own build keeps the libraries it was pointed to
/// (`LD_LIBRARY_PATH`): which libraries run is part of which gmsh runs.
pub fn environment() -> Vec<(&'static str, std::ffi::OsString)> {
    let mut env: Vec<(&'static str, std::ffi::OsString)> = vec![
        ("PATH", "/usr/local/bin:/usr/bin:/bin".into()),
        ("HOME", "/nonexistent".into()),
        ("LC_ALL", "C".into()),
    ];
    if let Some(v) = std::env::var_os("LD_LIBRARY_PATH").filter(|v| !v.is_empty()) {
        env.push(("LD_LIBRARY_PATH", v));
    }
    env
}

/// Run gmsh in `dir` with `args`, writing its output to `log` there.
/// Succeeds when gmsh exits 0, logs no `Error` and `expect` exists.
pub fn run(
    exe: &Path,
    dir: &Path,
    args: &[&str],
    expect: &Path,
    log: &str,
) -> std::result::Result<String, Failure> {
    let cmd = format!(
        "cd {} && {} {}",
        dir.display(),
        exe.display(),
        args.join(" ")
    );
    let mut command = Command::new(exe);
    command
        .current_dir(dir)
        .args(args)
        .env_clear()
        .envs(environment());
    let out = command.output().map_err(|e| Failure {
        kind: FailureKind::Spawn(e.to_string()),
        message: format!("cannot run `{}`: {e}", exe.display()),
    })?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let log_path = dir.join(log);
    if let Err(e) = std::fs::write(&log_path, &text) {
        return Err(Failure {
            kind: FailureKind::Other,
            message: format!("cannot write `{}`: {e}", log_path.display()),
        });
    }
    let errors = text
        .lines()
        .any(|l| l.starts_with("Error") && !l.contains("0 errors"));
    let written = expect.is_file();
    if out.status.success() && !errors && written {
        return Ok(text);
    }
    #[cfg(unix)]
    let signal = {
        use std::os::unix::process::ExitStatusExt;
        out.status.signal()
    };
    #[cfg(not(unix))]
    let signal: Option<i32> = None;
    let kind = match signal {
        Some(s) => FailureKind::Signal(s),
        None if mesher_errors(&text) => FailureKind::Mesher,
        None => FailureKind::Other,
    };
    let tail: Vec<&str> = text
        .lines()
        .rev()
        .take(15)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    let what = match &kind {
        FailureKind::Signal(s) => format!(
            "gmsh was ended by signal {s}{} before it finished: nothing was kept; run again \
             (if memory ran out, mesh coarser: `--set volume.size_factor=` above 1)",
            signal_name(*s)
                .map(|n| format!(" ({n})"))
                .unwrap_or_default()
        ),
        _ => format!(
            "gmsh failed ({}{})",
            out.status,
            if written { "" } else { ", no mesh written" }
        ),
    };
    Err(Failure {
        kind,
        message: format!(
            "{what}; to reproduce: {cmd}\n{}\n{}\n{}\n(full log: {})",
            "-".repeat(60),
            tail.join("\n"),
            "-".repeat(60),
            log_path.display()
        ),
    })
}

fn signal_name(s: i32) -> Option<&'static str> {
    Some(match s {
        1 => "SIGHUP",
        2 => "SIGINT",
        6 => "SIGABRT",
        9 => "SIGKILL: killed, or out of memory",
        11 => "SIGSEGV: gmsh crashed",
        15 => "SIGTERM",
        _ => return None,
    })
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
