//! End-to-end tests: run the built `pipeline` binary as a user would, in a
//! temporary directory, and check exit codes, messages, JSON and files.
//!
//! The tests are grouped by feature, one module each; this file holds the harness they share.

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod bundle;
mod cache;
mod centreline;
mod cli;
mod concurrency;
mod declared;
mod geometry;
mod solve;
mod trust;
mod volume;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

impl Run {
    fn json(&self) -> Value {
        serde_json::from_str(&self.stdout)
            .unwrap_or_else(|e| panic!("stdout is not JSON ({e}):\n{}", self.stdout))
    }
    fn ok(self) -> Run {
        assert_eq!(self.code, 0, "stderr:\n{}", self.stderr);
        self
    }
}

fn run_in(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Run {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pipeline"));
    c.current_dir(dir).args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    let out: Output = c.output().expect("run pipeline");
    Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

fn run(dir: &Path, args: &[&str]) -> Run {
    run_in(dir, args, &[])
}

fn copy_sample(dir: &Path, name: &str) -> PathBuf {
    let to = dir.join(name);
    std::fs::copy(repo().join("samples").join(name), &to).expect("copy sample");
    to
}

/// The real surfaces committed with the tests (GCA-Models, CC-BY-4.0: `tests/data/gca/README.md`).
fn shared_data() -> PathBuf {
    let d = repo().join("tests").join("data").join("gca");
    assert!(
        d.is_dir(),
        "the real test surfaces are missing: expected {}",
        d.display()
    );
    d
}

fn stage<'a>(doc: &'a Value, name: &str) -> &'a Value {
    doc["stages"]
        .as_array()
        .and_then(|a| a.iter().find(|s| s["name"] == name))
        .unwrap_or_else(|| panic!("no stage {name} in {doc}"))
}

fn read_report(case: &Path, stage: &str, file: &str) -> Value {
    let p = case.join("stages").join(stage).join(file);
    serde_json::from_slice(&std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap()
}

/// gmsh is Debian's package: tests that need it skip when it is absent,
/// unless REQUIRE_GMSH=1 (as in CI), where its absence is a failure.
fn gmsh_available() -> bool {
    let ok = Command::new("gmsh")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("REQUIRE_GMSH").is_err(),
            "REQUIRE_GMSH is set but `gmsh` cannot be run"
        );
        eprintln!("skipping: gmsh is not installed (apt-get install gmsh)");
    }
    ok
}

fn msh_of(path: &Path) -> gut_mesh::msh::TetMesh {
    gut_mesh::msh::parse(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The median inscribed radius of the centreline written by `stage`.
fn median_radius(case: &Path, stage: &str) -> f64 {
    let text =
        std::fs::read_to_string(case.join("stages").join(stage).join("centreline.csv")).unwrap();
    let mut lines = text.lines();
    let col = lines
        .next()
        .unwrap()
        .split(',')
        .position(|h| h == "radius")
        .unwrap();
    let mut r: Vec<f64> = lines
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    r.sort_by(f64::total_cmp);
    r[r.len() / 2]
}

/// As [`midline_distance`], for the centreline written by `stage`.
fn midline_distance_of(case: &Path, stage: &str, reference: &Path) -> f64 {
    let text = std::fs::read_to_string(reference).unwrap();
    let mm: Vec<[f64; 3]> = if reference.extension().is_some_and(|e| e == "csv") {
        text.lines()
            .skip(1)
            .map(|l| {
                let v: Vec<f64> = l.split(',').map(|x| x.trim().parse().unwrap()).collect();
                [v[0], v[1], v[2]]
            })
            .collect()
    } else {
        let v: Value = serde_json::from_str(&text).unwrap();
        v["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| {
                let a = p.as_array().unwrap();
                [
                    a[0].as_f64().unwrap(),
                    a[1].as_f64().unwrap(),
                    a[2].as_f64().unwrap(),
                ]
            })
            .collect()
    };
    let refp: Vec<[f64; 3]> = mm
        .iter()
        .map(|p| [p[0] / 10.0, p[1] / 10.0, p[2] / 10.0])
        .collect();
    let ours: Vec<[f64; 3]> =
        std::fs::read_to_string(case.join("stages").join(stage).join("centreline.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let v: Vec<f64> = l.split(',').take(3).map(|x| x.parse().unwrap()).collect();
                [v[0], v[1], v[2]]
            })
            .collect();
    let dist = |a: &[f64; 3], b: &[f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let nearest = |q: &[f64; 3]| {
        (0..refp.len())
            .min_by(|&i, &j| dist(&refp[i], q).total_cmp(&dist(&refp[j], q)))
            .unwrap()
    };
    let (i0, i1) = (nearest(&ours[0]), nearest(ours.last().unwrap()));
    let clip = &refp[i0.min(i1)..=i0.max(i1)];
    assert!(
        clip.len() >= 2,
        "the midline does not overlap the centreline"
    );
    let to_segment = |p: &[f64; 3], a: &[f64; 3], b: &[f64; 3]| {
        let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
        let l = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
        let t = if l > 0.0 {
            ((ab[0] * ap[0] + ab[1] * ap[1] + ab[2] * ap[2]) / l).clamp(0.0, 1.0)
        } else {
            0.0
        };
        dist(p, &[a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]])
    };
    let sum: f64 = ours
        .iter()
        .map(|p| {
            clip.windows(2)
                .map(|w| to_segment(p, &w[0], &w[1]))
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    sum / ours.len() as f64
}

/// Distinct colours and the fraction of non-white pixels of a PNG.
fn png_coverage(path: &Path) -> (usize, f64) {
    let f = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut dec = png::Decoder::new(std::io::BufReader::new(f))
        .read_info()
        .unwrap();
    let mut buf = vec![0; dec.output_buffer_size()];
    let info = dec.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    let px: Vec<[u8; 3]> = buf[..info.buffer_size()]
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let ink = px.iter().filter(|&&p| p != [255, 255, 255]).count() as f64 / px.len() as f64;
    let mut seen = px;
    seen.sort_unstable();
    seen.dedup();
    (seen.len(), ink)
}

fn solve_summary(dir: &Path) -> Value {
    let p = dir.join("summary.json");
    serde_json::from_slice(&std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap()
}

fn file_sha(path: &Path) -> String {
    use sha2::Digest;
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    format!("{:x}", sha2::Sha256::digest(&bytes))
}

/// sha256 of every file under `bundle` (by path inside it), the fields
/// `skip` of its manifest or summary aside (`seconds`: the only bytes that
/// differ between two runs).
fn dir_digest(bundle: &Path, skip: &[&str]) -> BTreeMap<String, String> {
    use sha2::{Digest, Sha256};
    fn strip(v: &mut Value, skip: &[&str]) {
        match v {
            Value::Object(m) => {
                for k in skip {
                    m.remove(*k);
                }
                m.values_mut().for_each(|v| strip(v, skip));
            }
            Value::Array(a) => a.iter_mut().for_each(|v| strip(v, skip)),
            _ => {}
        }
    }
    let mut out = BTreeMap::new();
    let mut stack = vec![bundle.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let rel = p
                .strip_prefix(bundle)
                .unwrap()
                .to_string_lossy()
                .replace('\\', "/");
            let mut bytes = std::fs::read(&p).unwrap();
            if rel == "case.json" || rel == "summary.json" {
                let mut v: Value = serde_json::from_slice(&bytes).unwrap();
                strip(&mut v, skip);
                bytes = serde_json::to_vec(&v).unwrap();
            }
            out.insert(rel, format!("{:x}", Sha256::digest(&bytes)));
        }
    }
    out
}

/// Digests against `tests/data/<file>` (the templates' bundles, the EP
/// results), recorded before a refactoring that must not change behaviour.
/// When a change of behaviour is meant, record them again with
/// `PIPELINE_RECORD_SHA256=1 REQUIRE_GMSH=1 cargo test --release --test e2e`.
fn same_as_recorded(file: &str, digests: &BTreeMap<String, BTreeMap<String, String>>) {
    let path = repo().join("tests/data").join(file);
    if std::env::var_os("PIPELINE_RECORD_SHA256").is_some() {
        let mut text = serde_json::to_string_pretty(digests).unwrap();
        text.push('\n');
        std::fs::write(&path, text).unwrap();
        return;
    }
    let recorded: BTreeMap<String, BTreeMap<String, String>> =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let mut differ = Vec::new();
    for (name, files) in digests {
        let Some(before) = recorded.get(name) else {
            differ.push(format!("{name}: not recorded"));
            continue;
        };
        for (f, h) in files {
            if before.get(f) != Some(h) {
                differ.push(format!("{name}/{f}"));
            }
        }
        for f in before.keys().filter(|f| !files.contains_key(*f)) {
            differ.push(format!("{name}/{f}: gone"));
        }
    }
    assert!(
        differ.is_empty(),
        "files differ from the recorded ones (tests/data/{file}): {differ:?}"
    );
}
