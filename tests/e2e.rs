//! End-to-end tests: run the built `pipeline` binary as a user would, in a
//! temporary directory, and check exit codes, messages, JSON and files.

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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

#[test]
fn make_twice_recomputes_nothing_and_status_is_fresh() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let first = run(
        t.path(),
        &["make", "colon_short.stl", "--out", "c.case", "--json"],
    )
    .ok();
    let doc = first.json();
    assert_eq!(doc["case"], "c.case");
    let stages = doc["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 13);
    for s in stages {
        assert_eq!(s["cached"], false, "{s}");
        assert!(s["seconds"].as_f64().unwrap() >= 0.0);
        assert_eq!(s["key"].as_str().unwrap().len(), 24);
    }
    let second = run(
        t.path(),
        &["make", "colon_short.stl", "--out", "c.case", "--json"],
    )
    .ok();
    let doc2 = second.json();
    for s in doc2["stages"].as_array().unwrap() {
        assert_eq!(s["cached"], true, "{s}");
    }
    assert_eq!(stage(&doc, "repair")["key"], stage(&doc2, "repair")["key"]);
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    for s in st["stages"].as_array().unwrap() {
        assert_eq!(s["state"], "fresh");
    }
    // human status names every stage
    let human = run(t.path(), &["status", "c.case"]).ok().stdout;
    assert!(human.contains("ingest") && human.contains("repair") && human.contains("fresh"));
    // the flat caps of the sample were removed: two planar end rings
    let ends = read_report(&t.path().join("c.case"), "open", "ends.json");
    for e in ["inlet", "outlet"] {
        assert_eq!(ends[e]["kind"], "cap");
        assert!(ends[e]["planarity"].as_f64().unwrap() < 1e-6);
        assert!((ends[e]["radius"].as_f64().unwrap() - 2.5).abs() < 0.05);
    }
    assert!(
        ends["inlet"]["centre"][0].as_f64().unwrap()
            < ends["outlet"]["centre"][0].as_f64().unwrap()
    );
}

#[test]
fn changing_a_parameter_reruns_exactly_that_stage_and_its_dependants() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let a = run(
        t.path(),
        &["make", "colon_short.stl", "--out", "c.case", "--json"],
    )
    .ok()
    .json();
    let b = run(
        t.path(),
        &[
            "run",
            "repair",
            "c.case",
            "--set",
            "repair.smooth_iterations=20",
            "--json",
        ],
    )
    .ok()
    .json();
    let names: Vec<&str> = b["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "ingest",
            "repair",
            "open",
            "midline",
            "thicken",
            "volume",
            "centreline",
            "coordinates",
            "probes",
            "fibres",
            "fields",
            "balloon",
            "bundle"
        ]
    );
    assert_eq!(stage(&b, "ingest")["cached"], true);
    assert_eq!(stage(&b, "repair")["cached"], false);
    assert_eq!(stage(&b, "open")["cached"], false);
    assert_ne!(stage(&a, "repair")["key"], stage(&b, "repair")["key"]);
    // the override is stored: a plain status is fresh
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "repair")["state"], "fresh");
    let rep = read_report(&t.path().join("c.case"), "repair", "repair_report.json");
    assert_eq!(rep["smoothing_iterations"], 20);

    // make with the old parameters: repair is stale, and status says why
    let cfg = t.path().join("c.case").join("pipeline.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, text.replace("= 20", "= 5")).unwrap();
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "ingest")["state"], "fresh");
    assert_eq!(stage(&st, "repair")["state"], "stale");
    let reasons = stage(&st, "repair")["reasons"].to_string();
    assert!(
        reasons.contains("repair.smooth_iterations 20 → 5"),
        "{reasons}"
    );

    // an input-stage parameter reruns both
    let c = run(
        t.path(),
        &[
            "run",
            "ingest",
            "c.case",
            "--set",
            "ingest.units=mm",
            // the tube is then 0.25 cm across and 1 cm long: a wall that
            // fits it, and probes from its inlet
            "--set",
            "thicken.thickness=0.05",
            "--set",
            "probes.s0=0",
            "--json",
        ],
    )
    .ok()
    .json();
    assert_eq!(stage(&c, "ingest")["cached"], false);
    assert_eq!(stage(&c, "repair")["cached"], false);
}

#[test]
fn unknown_parameter_lists_valid_keys_and_creates_nothing() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let r = run(
        t.path(),
        &[
            "make",
            "colon_short.stl",
            "--out",
            "c.case",
            "--set",
            "repair.smoth_iterations=3",
        ],
    );
    assert_eq!(r.code, 2);
    assert!(
        r.stderr
            .contains("unknown parameter `repair.smoth_iterations`"),
        "{}",
        r.stderr
    );
    assert!(
        r.stderr.contains("did you mean `repair.smooth_iterations`"),
        "{}",
        r.stderr
    );
    assert!(r.stderr.contains("valid keys in [repair]"), "{}", r.stderr);
    assert!(!t.path().join("c.case").exists());
    let r = run(
        t.path(),
        &["make", "--template", "colon-helthy", "--out", "x.case"],
    );
    assert_eq!(r.code, 2);
    assert!(
        r.stderr.contains("did you mean `colon-healthy`"),
        "{}",
        r.stderr
    );
}

/// Every file of the bad-input corpus: exit status 2, its own one-line
/// message naming the file and the place, and the input left untouched.
#[test]
fn bad_inputs_exit_2_with_their_own_message() {
    let cases: &[(&str, &[&str], &str)] = &[
        ("empty.stl", &[], "the file is empty (0 bytes)"),
        ("truncated.stl", &[], "binary STL is truncated: the count at byte 80 announces 4 triangles (284 bytes) but the file ends at byte 267, after 3 complete triangles"),
        ("count_mismatch.stl", &[], "triangle count disagrees with the file size: the count at byte 80 says 3 but the 284 bytes hold 4 triangles"),
        ("nan.stl", &[], "non-finite coordinate `NaN` in triangle 2, corner 0, at byte 200"),
        ("zero_triangles.stl", &[], "zero triangles"),
        ("zero_triangles_ascii.stl", &[], "zero triangles"),
        ("image.stl", &[], "this is a PNG image"),
        ("gzip.stl", &[], "gzip-compressed"),
        ("text.stl", &[], "text that does not start with `solid`"),
        ("short.stl", &[], "too short for a binary STL: 50 bytes"),
        ("ascii_syntax.stl", &[], "syntax error at line 4: expected a number, found `1,5`"),
        ("ascii_inf.stl", &[], "non-finite coordinate `inf` in triangle 0, corner 1, at line 5"),
        ("ascii_quad.stl", &[], "line 7: a facet has more than 3 vertices"),
        ("ascii_truncated.stl", &[], "line 6: file ends early"),
        ("vtk_index.vtk", &[], "cell 1 refers to point 9, but the file has only 3 points"),
        ("vtk_volume.vtk", &[], "unstructured grid (volume mesh), not a PolyData surface"),
        ("flat_sheet.stl", &[], "cannot infer the units"),
        ("degenerate_only.stl", &["--units", "cm"], "nothing is left of the surface"),
    ];
    let t = tempfile::tempdir().unwrap();
    let corpus = repo().join("tests").join("data").join("bad");
    let mut seen = std::collections::BTreeSet::new();
    for (file, extra, want) in cases {
        let input = t.path().join(file);
        std::fs::copy(corpus.join(file), &input).unwrap();
        let before = std::fs::read(&input).unwrap();
        let mut args = vec!["make", file, "--out", "bad.case"];
        args.extend_from_slice(extra);
        let r = run(t.path(), &args);
        assert_eq!(r.code, 2, "{file}: {}", r.stderr);
        let lines: Vec<&str> = r
            .stderr
            .lines()
            .filter(|l| l.starts_with("error:"))
            .collect();
        assert_eq!(lines.len(), 1, "{file}: {}", r.stderr);
        assert!(
            lines[0].contains(file),
            "{file}: message does not name the file: {}",
            lines[0]
        );
        assert!(
            lines[0].contains(want),
            "{file}: expected `{want}` in: {}",
            lines[0]
        );
        assert!(!r.stderr.contains("panicked"), "{file}: {}", r.stderr);
        assert_eq!(
            std::fs::read(&input).unwrap(),
            before,
            "{file} was modified"
        );
        if *file == "degenerate_only.stl" {
            // ingest succeeded: its committed result is kept for the next run
            let st = run(t.path(), &["status", "bad.case", "--json"]).ok().json();
            assert_eq!(stage(&st, "ingest")["state"], "fresh");
            std::fs::remove_dir_all(t.path().join("bad.case")).unwrap();
        } else {
            assert!(
                !t.path().join("bad.case").exists(),
                "{file}: a half-made case was left"
            );
        }
        seen.insert(lines[0].split(": ").skip(1).collect::<Vec<_>>().join(": "));
    }
    // each kind has its own message
    assert!(seen.len() >= cases.len() - 2, "{seen:#?}");
    // every file of the corpus is covered
    for e in std::fs::read_dir(&corpus).unwrap().flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if n.ends_with(".py") {
            continue;
        }
        assert!(
            cases.iter().any(|(f, _, _)| *f == n),
            "corpus file {n} has no expectation"
        );
    }
    let r = run(t.path(), &["make", "missing.stl"]);
    assert_eq!(r.code, 2);
    assert!(
        r.stderr.contains("cannot open input `missing.stl`"),
        "{}",
        r.stderr
    );
}

#[test]
fn a_run_killed_mid_stage_leaves_a_usable_cache_and_the_same_bytes() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let killed = run_in(
        t.path(),
        &["make", "colon_short.stl", "--out", "k.case"],
        &[("PIPELINE_FAILPOINT", "repair")],
    );
    assert_ne!(killed.code, 0, "the failpoint did not fire");
    let k = t.path().join("k.case");
    // ingest committed, repair left only a temporary directory
    let st = run(t.path(), &["status", "k.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "ingest")["state"], "fresh");
    assert_eq!(stage(&st, "repair")["state"], "missing");
    let leftovers: Vec<_> = std::fs::read_dir(k.join(".cache").join("repair"))
        .unwrap()
        .flatten()
        .collect();
    assert_eq!(leftovers.len(), 1);
    assert!(leftovers[0]
        .file_name()
        .to_string_lossy()
        .starts_with(".tmp-"));

    let again = run(
        t.path(),
        &["make", "colon_short.stl", "--out", "k.case", "--json"],
    )
    .ok();
    assert!(again.stderr.contains("interrupted run"), "{}", again.stderr);
    let doc = again.json();
    assert_eq!(stage(&doc, "ingest")["cached"], true);
    assert_eq!(stage(&doc, "repair")["cached"], false);
    let clean = run(
        t.path(),
        &["make", "colon_short.stl", "--out", "c.case", "--json"],
    )
    .ok()
    .json();
    for name in ["ingest", "repair"] {
        assert_eq!(stage(&doc, name)["key"], stage(&clean, name)["key"]);
        let dir_a = t.path().join(stage(&doc, name)["dir"].as_str().unwrap());
        let dir_b = t.path().join(stage(&clean, name)["dir"].as_str().unwrap());
        let mut files: Vec<_> = std::fs::read_dir(&dir_b)
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .filter(|n| n != "stage.json")
            .collect();
        files.sort();
        assert!(!files.is_empty());
        for f in files {
            assert_eq!(
                std::fs::read(dir_a.join(&f)).unwrap(),
                std::fs::read(dir_b.join(&f)).unwrap(),
                "{name}/{f:?} differs after the interrupted run"
            );
        }
    }
}

/// The same guarantee under a real `kill -9` while repair is busy.
#[test]
fn sigkill_during_a_stage_then_rerun_matches_a_clean_run() {
    let t = tempfile::tempdir().unwrap();
    run(
        t.path(),
        &[
            "sample", "colon", "--length", "15", "--edge", "0.1", "--noise", "0.01", "--out",
            "big.stl",
        ],
    )
    .ok();
    // remeshing makes repair take a few seconds: time to kill it
    let args = [
        "make",
        "big.stl",
        "--out",
        "k.case",
        "-q",
        "--set",
        "repair.target_edge_length=0.05",
        "--set",
        "repair.remesh_iterations=3",
        "--until",
        "repair",
    ];
    let mut child = Command::new(env!("CARGO_BIN_EXE_pipeline"))
        .current_dir(t.path())
        .args(args)
        .spawn()
        .unwrap();
    let repair_dir = t.path().join("k.case/.cache/repair");
    let started = std::time::Instant::now();
    let mut killed_mid_stage = false;
    while started.elapsed().as_secs() < 60 {
        let busy = std::fs::read_dir(&repair_dir)
            .map(|d| {
                d.flatten()
                    .any(|e| e.file_name().to_string_lossy().starts_with(".tmp-"))
            })
            .unwrap_or(false);
        if busy {
            std::thread::sleep(std::time::Duration::from_millis(300));
            killed_mid_stage = child.try_wait().unwrap().is_none();
            child.kill().unwrap(); // SIGKILL
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let _ = child.wait();
    assert!(
        killed_mid_stage,
        "repair finished before it could be killed"
    );
    let st = run(t.path(), &["status", "k.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "repair")["state"], "missing");
    let again = run(
        t.path(),
        &args.iter().copied().chain(["--json"]).collect::<Vec<_>>(),
    )
    .ok()
    .json();
    assert_eq!(stage(&again, "ingest")["cached"], true);
    let mut clean_args: Vec<&str> = args.to_vec();
    clean_args[3] = "c.case";
    clean_args.push("--json");
    let clean = run(t.path(), &clean_args).ok().json();
    let a = t
        .path()
        .join(stage(&again, "repair")["dir"].as_str().unwrap())
        .join("surface.bin");
    let b = t
        .path()
        .join(stage(&clean, "repair")["dir"].as_str().unwrap())
        .join("surface.bin");
    assert_eq!(std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
}

#[test]
fn a_second_run_on_a_locked_case_refuses_clearly() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    run(t.path(), &["make", "colon_short.stl", "--out", "c.case"]).ok();
    let lock = std::fs::OpenOptions::new()
        .write(true)
        .open(t.path().join("c.case").join(".lock"))
        .unwrap();
    lock.lock().unwrap();
    let r = run(
        t.path(),
        &["run", "repair", "c.case", "--force", "--no-wait"],
    );
    assert_ne!(r.code, 0);
    assert!(
        r.stderr.contains("another `pipeline` run is working on"),
        "{}",
        r.stderr
    );
    drop(lock);
    run(
        t.path(),
        &["run", "repair", "c.case", "--force", "--no-wait"],
    )
    .ok();
}

#[test]
fn template_geometry_builds_without_an_input_file() {
    let t = tempfile::tempdir().unwrap();
    let doc = run(
        t.path(),
        &[
            "make",
            "--template",
            "colon-healthy",
            "--out",
            "colon.case",
            "--json",
            "--set",
            "geometry.length=12",
            "--set",
            "geometry.edge=0.5",
        ],
    )
    .ok()
    .json();
    assert_eq!(stage(&doc, "repair")["cached"], false);
    let rep = read_report(&t.path().join("colon.case"), "repair", "repair_report.json");
    assert_eq!(rep["watertight"], true);
    // volume of the capped tube: pi r^2 L within 2 % (polygonal section)
    let v = rep["signed_volume_cm3"].as_f64().unwrap();
    let exact = std::f64::consts::PI * 2.5 * 2.5 * 12.0;
    assert!((v / exact - 1.0).abs() < 0.02, "{v} vs {exact}");
    let list = run(t.path(), &["templates"]).ok().stdout;
    assert!(list.contains("colon-healthy"));
    let show = run(t.path(), &["templates", "show", "colon-healthy"])
        .ok()
        .stdout;
    assert!(show.contains("[repair]") && show.contains("smooth_iterations"));
}

#[test]
fn samples_round_trip_and_units_are_inferred() {
    let t = tempfile::tempdir().unwrap();
    for shape in ["colon", "c-loop", "u-loop", "helix"] {
        let out = format!("{shape}.stl");
        run(
            t.path(),
            &["sample", shape, "--out", &out, "--open", "--edge", "0.5"],
        )
        .ok();
        let bytes = std::fs::read(t.path().join(&out)).unwrap();
        let mesh = stl_io::read_stl(&mut std::io::Cursor::new(&bytes)).unwrap();
        assert!(mesh.faces.len() > 100, "{shape}");
    }
    // a millimetre ASCII file with groups: inferred mm, groups kept
    run(
        t.path(),
        &[
            "sample", "colon", "--length", "10", "--edge", "0.5", "--units", "mm", "--bands", "3",
            "--ascii", "--out", "mm.stl",
        ],
    )
    .ok();
    let r = run(t.path(), &["make", "mm.stl", "--out", "mm.case"]).ok();
    assert!(r.stderr.contains("units inferred as mm"), "{}", r.stderr);
    let rep = read_report(&t.path().join("mm.case"), "ingest", "ingest_report.json");
    assert_eq!(rep["units"], "mm");
    assert_eq!(rep["groups"].as_array().unwrap().len(), 3);
    let r = (rep["radius_cm"].as_f64().unwrap() - 2.5).abs();
    assert!(r < 0.25, "{rep}");
    // the repaired VTP carries the groups too
    let vtp = std::fs::read_to_string(t.path().join("mm.case/stages/repair/surface.vtp")).unwrap();
    assert!(vtp.contains("Name=\"group\""));
    // explicit units win
    let r = run(
        t.path(),
        &[
            "make", "mm.stl", "--out", "cm.case", "--units", "cm", "--json",
        ],
    )
    .ok();
    assert!(!r.stderr.contains("inferred"));
}

#[test]
fn clean_removes_results_and_keeps_the_configuration() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    run(t.path(), &["make", "colon_short.stl", "--out", "c.case"]).ok();
    assert!(t.path().join("c.case/bundle/case.json").exists());
    run(t.path(), &["clean", "c.case"]).ok();
    assert!(!t.path().join("c.case/.cache").exists());
    assert!(!t.path().join("c.case/bundle").exists());
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "repair")["state"], "missing");
    let doc = run(t.path(), &["run", "ingest", "c.case", "--json"])
        .ok()
        .json();
    assert_eq!(stage(&doc, "repair")["cached"], false);
    // a moved input: status still reports, and says why ingest is stale
    std::fs::rename(t.path().join("colon_short.stl"), t.path().join("moved.stl")).unwrap();
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "ingest")["state"], "stale");
    let why = stage(&st, "ingest")["reasons"].to_string();
    assert!(why.contains("does not exist (moved or deleted?)"), "{why}");
    let r = run(t.path(), &["run", "ingest", "c.case"]);
    assert_eq!(r.code, 2);
    assert!(
        r.stderr.contains("does not exist (moved or deleted?)"),
        "{}",
        r.stderr
    );
    run(t.path(), &["clean", "c.case", "--all"]).ok();
    assert!(!t.path().join("c.case").exists());
    let r = run(t.path(), &["status", "nowhere.case"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("is not a case directory"));
}

/// The real segmented surfaces: ingest and repair must handle them as they
/// come (mm, VTK legacy, open, capped, dirty).
#[test]
fn real_surfaces_ingest_and_repair_cleanly() {
    let data = shared_data();
    let t = tempfile::tempdir().unwrap();
    // (file, tube openings, watertight, dropped components, still passes
    // through itself after repair)
    for (file, openings, watertight, dropped, crossing) in [
        ("colon_transverse_open_00020.vtk", 2, false, 0, false),
        ("duodenum_closed_00090.vtk", 0, true, 0, false),
        ("duodenum_dirty_vhm_00070.vtk", 2, false, 1, true),
    ] {
        std::fs::copy(data.join(file), t.path().join(file)).unwrap();
        let out = format!("{file}.case");
        let r = run(
            t.path(),
            &["make", file, "--out", &out, "--until", "repair"],
        )
        .ok();
        assert!(
            r.stderr.contains("units inferred as mm"),
            "{file}: {}",
            r.stderr
        );
        let case = t.path().join(&out);
        let ing = read_report(&case, "ingest", "ingest_report.json");
        assert_eq!(ing["format"], "legacy VTK");
        let rad = ing["radius_cm"].as_f64().unwrap();
        assert!((0.5..=3.5).contains(&rad), "{file}: radius {rad}");
        let rep = read_report(&case, "repair", "repair_report.json");
        let loops = rep["loops"].as_array().unwrap();
        let n_open = loops.iter().filter(|l| l["kind"] == "opening").count();
        assert_eq!(n_open, openings, "{file}: {rep}");
        assert!(
            loops.iter().all(|l| l["kind"] != "left-open"),
            "{file}: {rep}"
        );
        assert_eq!(rep["watertight"], watertight, "{file}");
        assert_eq!(
            rep["dropped_components"].as_array().unwrap().len(),
            dropped,
            "{file}"
        );
        assert_eq!(rep["orientation_conflicts"], 0, "{file}");
        // found by the repair report, checked by hand for the colon: two
        // triangle pairs cross near (33.3, 14.2, 56.7) cm, in a crumple of
        // tiny faces glued into a tiny handle that repair cuts out
        let n_cross = rep["self_intersections"].as_u64().unwrap();
        assert_eq!(n_cross > 0, crossing, "{file}: {n_cross} crossings");
        if file.starts_with("colon") {
            assert!(rep["local_folds_untangled"].as_u64().unwrap() >= 2, "{rep}");
        }
        assert!(
            rep["signed_volume_cm3"].as_f64().unwrap() > 0.0,
            "{file}: not outward"
        );
        // every boundary edge left belongs to a tube opening
        let opening_edges: u64 = loops
            .iter()
            .filter(|l| l["kind"] == "opening")
            .map(|l| l["edges"].as_u64().unwrap())
            .sum();
        assert_eq!(
            rep["boundary_edges"].as_u64().unwrap(),
            opening_edges,
            "{file}"
        );
    }
}

/// The open stage on the real surfaces: an open colon passes through, the
/// capped duodenum loses exactly its two flat caps, and the double-walled
/// one keeps its inner wall (or is refused, when asked).
#[test]
fn real_surfaces_are_opened() {
    let data = shared_data();
    let t = tempfile::tempdir().unwrap();
    for f in [
        "colon_transverse_open_00020.vtk",
        "duodenum_closed_00090.vtk",
        "duodenum_dirty_vhm_00070.vtk",
    ] {
        std::fs::copy(data.join(f), t.path().join(f)).unwrap();
    }
    run(
        t.path(),
        &[
            "make",
            "colon_transverse_open_00020.vtk",
            "--out",
            "colon.case",
            "--until",
            "open",
        ],
    )
    .ok();
    let e = read_report(&t.path().join("colon.case"), "open", "ends.json");
    // one cut end is ragged (0.78 cm off its plane): squared off; the other
    // is planar and kept
    assert_eq!(e["inlet"]["kind"], "squared");
    assert_eq!(e["outlet"]["kind"], "opening");
    for end in ["inlet", "outlet"] {
        assert!(e[end]["planarity"].as_f64().unwrap() < 0.01, "{e}");
    }

    run(
        t.path(),
        &[
            "make",
            "duodenum_closed_00090.vtk",
            "--out",
            "duo.case",
            "--until",
            "open",
        ],
    )
    .ok();
    let e = read_report(&t.path().join("duo.case"), "open", "ends.json");
    // the two flat caps of the segmentation (found by looking: 9.1 and
    // 1.7 cm², centroids below, in cm)
    let caps = [[21.70, 19.41, 30.58], [24.96, 22.96, 29.13]];
    for end in ["inlet", "outlet"] {
        assert_eq!(e[end]["kind"], "cap");
        assert!(e[end]["planarity"].as_f64().unwrap() < 0.02, "{e}");
        let c: Vec<f64> = e[end]["centre"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let d = caps
            .iter()
            .map(|k| ((c[0] - k[0]).powi(2) + (c[1] - k[1]).powi(2) + (c[2] - k[2]).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        assert!(d < 0.15, "{end} ring {c:?} is {d} cm from the nearest cap");
    }

    // the capped duodenum goes all the way to a valid tagged wall mesh,
    // thinned locally where it folds (with a warning)
    if gmsh_available() {
        let r = run(
            t.path(),
            &["make", "duodenum_closed_00090.vtk", "--out", "duo.case"],
        )
        .ok();
        assert!(r.stderr.contains("was made thinner"), "{}", r.stderr);
        let v = read_report(&t.path().join("duo.case"), "volume", "volume_report.json");
        assert_eq!(v["quality"]["inverted"], 0);
        assert_eq!(v["physical_surfaces"].as_array().unwrap().len(), 4);
        let th = read_report(&t.path().join("duo.case"), "thicken", "thicken_report.json");
        // the automatic wall: a third of the duodenum's radius (narrower
        // than a colon), reached away from the folds
        let target = th["target_thickness_cm"].as_f64().unwrap();
        assert_eq!(th["thickness_source"], "automatic", "{th}");
        let e = read_report(&t.path().join("duo.case"), "open", "ends.json");
        let r3 = e["tube_radius_cm"].as_f64().unwrap() / 3.0;
        assert!(
            target < 0.5 && (target - r3).abs() < 0.006,
            "{target} for a radius / 3 of {r3}"
        );
        assert!(
            (th["max_thickness_cm"].as_f64().unwrap() - target).abs() < 1e-9,
            "{th}"
        );
        // the centreline against the data authors' midline: VMTK 1.5.2,
        // seeded by hand, lands at a mean 0.37 cm; allowed 1.25 × that
        // (measured: 0.32 cm)
        let d = midline_distance(
            &t.path().join("duo.case"),
            &data.join("duodenum_00090_path.csv"),
        );
        assert!(d < 1.25 * 0.37, "mean {d} cm from the reference midline");
    }
    // The transverse colon's lumen nearly touches itself (0.01–0.05 cm at
    // three spots, folds back on itself in narrow clefts, and its outlet
    // lies against the colon 10 cm farther on): the normal offset cannot
    // make its wall, so the serosa is built as the level set at the wall
    // thickness from the lumen, with no option; the bundle checks out and
    // its centreline follows the authors' midline (VMTK: 0.32 cm; allowed
    // 1.25 × that).
    if gmsh_available() {
        let r = run(
            t.path(),
            &[
                "make",
                "colon_transverse_open_00020.vtk",
                "--out",
                "colon.case",
            ],
        )
        .ok();
        assert!(
            r.stderr.contains("the normal offset cannot make this wall"),
            "{}",
            r.stderr
        );
        let dir = t.path().join("colon.case");
        let th = read_report(&dir, "thicken", "thicken_report.json");
        assert_eq!(th["method"], "distance");
        // nowhere much thinner than asked; the filled folds are thicker
        assert!(th["min_thickness_cm"].as_f64().unwrap() > 0.4, "{th}");
        assert!(th["max_thickness_cm"].as_f64().unwrap() > 1.0, "{th}");
        let v = read_report(&dir, "volume", "volume_report.json");
        assert_eq!(v["quality"]["inverted"], 0);
        assert_eq!(v["physical_surfaces"].as_array().unwrap().len(), 4);
        assert!(v["volume_error"].as_f64().unwrap() < 1e-3, "{v}");
        run(t.path(), &["check", "colon.case"]).ok();
        let d = midline_distance(&dir, &data.join("colon_00020_path.jsn"));
        assert!(d < 1.25 * 0.32, "mean {d} cm from the reference midline");
        // and the solver runs on it (its mass and stiffness factor: every
        // node is in a tetrahedron)
        run(
            t.path(),
            &["solve", "colon.case", "--t-end", "5", "--no-frames", "-q"],
        )
        .ok();
        let s = solve_summary(&dir.join("results/ep"));
        assert_eq!(s["complete"], true);
    }

    // the dirty duodenum is double-walled: refused when asked to…
    let r = run(
        t.path(),
        &[
            "make",
            "duodenum_dirty_vhm_00070.vtk",
            "--out",
            "dirty.case",
            "--set",
            "open.double_wall=refuse",
        ],
    );
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("double-walled"), "{}", r.stderr);
    // what was computed before the failure is kept
    let st = run(t.path(), &["status", "dirty.case", "--json"])
        .ok()
        .json();
    assert_eq!(stage(&st, "repair")["state"], "fresh");
    // …and by default its outer wall (the organ's outline) is kept: the rim
    // is one end, the cut across the fold the other, both planar and far
    // apart. (Keeping the inner wall works too; its ragged rim once failed
    // to square off because the section reached past the cut's first
    // radius.)
    run(
        t.path(),
        &[
            "make",
            "duodenum_dirty_vhm_00070.vtk",
            "--out",
            "inner.case",
            "--until",
            "open",
            "--set",
            "open.double_wall=inner",
        ],
    )
    .ok();
    let e = read_report(&t.path().join("inner.case"), "open", "ends.json");
    assert_eq!(e["double_wall"]["kept"], "inner");
    let r = run(
        t.path(),
        &[
            "make",
            "duodenum_dirty_vhm_00070.vtk",
            "--out",
            "dirty.case",
            "--until",
            "open",
        ],
    )
    .ok();
    assert!(r.stderr.contains("double-walled"), "{}", r.stderr);
    let e = read_report(&t.path().join("dirty.case"), "open", "ends.json");
    assert_eq!(e["double_wall"]["kept"], "outer");
    // the segmentation's wall: about 3 mm between the two sheets
    let gap = e["double_wall"]["wall_gap_cm"].as_f64().unwrap();
    assert!(gap > 0.1 && gap < 0.5, "{e}");
    let kinds: Vec<&str> = ["inlet", "outlet"]
        .iter()
        .map(|k| e[*k]["kind"].as_str().unwrap())
        .collect();
    assert!(kinds.contains(&"fold"), "{kinds:?}");
    let c = |k: &str| -> Vec<f64> {
        e[k]["centre"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (a, b) = (c("inlet"), c("outlet"));
    let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    assert!(d > 2.0, "ends {d} cm apart");
    for end in ["inlet", "outlet"] {
        assert!(e[end]["planarity"].as_f64().unwrap() < 0.01, "{e}");
    }
    if gmsh_available() {
        run(
            t.path(),
            &[
                "make",
                "duodenum_dirty_vhm_00070.vtk",
                "--out",
                "dirty.case",
            ],
        )
        .ok();
        let v = read_report(&t.path().join("dirty.case"), "volume", "volume_report.json");
        assert_eq!(v["quality"]["inverted"], 0);
        assert_eq!(v["physical_surfaces"].as_array().unwrap().len(), 4);
        // the wall is built inwards from the serosa at the thickness the
        // segmentation measured
        let th = read_report(
            &t.path().join("dirty.case"),
            "thicken",
            "thicken_report.json",
        );
        assert_eq!(th["direction"], "inward");
        assert_eq!(th["thickness_source"], "segmentation");
        assert!((th["target_thickness_cm"].as_f64().unwrap() - gap).abs() < 1e-12);
        // VMTK returns nothing here; the target is a quarter of the median
        // radius
        let dir = t.path().join("dirty.case");
        let d = midline_distance(&dir, &data.join("small_intestine_vhm_00070_path.jsn"));
        let bound = 0.25 * median_radius(&dir, "centreline");
        assert!(
            d < bound,
            "mean {d} cm from the reference midline (bound {bound})"
        );
    }
}

#[path = "trust.rs"]
mod trust;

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

/// Every idealised shape, capped, becomes a valid tagged wall mesh that
/// gmsh itself reads back with the same groups.
#[test]
fn wall_meshes_of_the_samples_are_valid_and_reread_by_gmsh() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    // capped shapes, plus open and noisy variants
    let variants: [(&str, &str, &[&str]); 6] = [
        ("colon", "colon", &["--length", "12"]),
        ("c-loop", "c-loop", &[]),
        ("u-loop", "u-loop", &[]),
        ("helix", "helix", &[]),
        (
            "colon-open-noisy",
            "colon",
            &["--length", "12", "--open", "--noise", "0.02"],
        ),
        (
            "u-loop-open-noisy",
            "u-loop",
            &["--open", "--noise", "0.02"],
        ),
    ];
    for (name, kind, extra) in variants {
        let shape = name;
        let stl = format!("{name}.stl");
        let mut args = vec!["sample", kind, "--edge", "0.4", "--out", &stl];
        args.extend_from_slice(extra);
        run(t.path(), &args).ok();
        let case = format!("{shape}.case");
        run(
            t.path(),
            &[
                "make",
                &stl,
                "--out",
                &case,
                "--set",
                "thicken.thickness=0.3",
            ],
        )
        .ok();
        let dir = t.path().join(&case);
        check_centreline(&dir, kind, extra, shape);
        let rep = read_report(&dir, "volume", "volume_report.json");
        let q = &rep["quality"];
        assert_eq!(q["inverted"], 0, "{shape}");
        assert!(q["tets"].as_u64().unwrap() > 1000, "{shape}");
        // an offset wall is layered: at least three cells through the
        // wall, none with every corner on the surface away from the ends
        assert_eq!(rep["mesher"], "layers", "{shape}: {rep}");
        assert!(rep["layers"].as_u64().unwrap() >= 3, "{shape}: {rep}");
        assert_eq!(rep["surface_corner_fraction"], 0.0, "{shape}: {rep}");
        // a right prism's three tetrahedra have radius ratios near 0.4–0.5;
        // noise and the bends make some flatter. Where two limbs nearly
        // touch (the U-loop's 0.4 cm gap) the wall is thinned to a third of
        // its thickness, and cells there are flat against their 0.4 cm
        // triangles: a handful of slivers (< 0.1) in one in 2,000 cells,
        // none flatter than 0.05
        assert!(
            q["min_radius_ratio"].as_f64().unwrap() > 0.05,
            "{shape}: {q}"
        );
        assert!(
            q["slivers"].as_u64().unwrap() * 2000 <= q["tets"].as_u64().unwrap(),
            "{shape}: {q}"
        );
        assert!(
            q["mean_radius_ratio"].as_f64().unwrap() > 0.3,
            "{shape}: {q}"
        );
        assert!(
            rep["volume_error"].as_f64().unwrap() < 1e-6,
            "{shape}: {rep}"
        );
        let names: Vec<&str> = rep["physical_surfaces"]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| g["name"].as_str().unwrap())
            .collect();
        assert_eq!(names, ["lumen", "serosa", "inlet", "outlet"], "{shape}");
        if shape == "colon" {
            // the thickened colon wall against the analytic annulus
            let exact = std::f64::consts::PI * (2.8f64.powi(2) - 2.5f64.powi(2)) * 12.0;
            let v = q["volume_cm3"].as_f64().unwrap();
            assert!((v / exact - 1.0).abs() < 0.02, "{v} vs {exact}");
        }
        // gmsh re-reads the mesh with its groups, and the boundary is closed
        let msh = dir.join("stages/volume/wall.msh");
        let out = Command::new("gmsh")
            .arg(&msh)
            .args(["-0", "-o"])
            .arg(t.path().join("rt.msh"))
            .args(["-format", "msh41"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let a = msh_of(&msh);
        let b = msh_of(&t.path().join("rt.msh"));
        assert_eq!(a.physical, b.physical, "{shape}");
        assert_eq!(a.tets.len(), b.tets.len(), "{shape}");
        assert_eq!(a.faces.len(), b.faces.len(), "{shape}");
        let mut count: std::collections::HashMap<[u32; 3], usize> = Default::default();
        for f in &a.faces {
            let mut k = *f;
            k.sort_unstable();
            *count.entry(k).or_default() += 1;
        }
        assert!(
            count.values().all(|&c| c == 1),
            "{shape}: a boundary face is in two groups"
        );
        // each boundary face is a face of exactly one tet
        let mut tet_faces: std::collections::HashMap<[u32; 3], usize> = Default::default();
        for t4 in &a.tets {
            for skip in 0..4 {
                let mut k: Vec<u32> = (0..4).filter(|&i| i != skip).map(|i| t4[i]).collect();
                k.sort_unstable();
                *tet_faces.entry([k[0], k[1], k[2]]).or_default() += 1;
            }
        }
        let outer = tet_faces.values().filter(|&&c| c == 1).count();
        assert_eq!(
            outer,
            a.faces.len(),
            "{shape}: the tagged boundary is not the mesh's boundary"
        );
    }
}

#[test]
fn missing_gmsh_is_a_clear_error_with_exit_status_1() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let r = run(
        t.path(),
        &[
            "make",
            "colon_short.stl",
            "--out",
            "c.case",
            "--gmsh",
            "/nonexistent/gmsh",
            "--set",
            "volume.mesher=gmsh",
        ],
    );
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(
        r.stderr
            .contains("`/nonexistent/gmsh`, which is not a file"),
        "{}",
        r.stderr
    );
    assert!(r.stderr.contains("apt-get install gmsh"), "{}", r.stderr);
    let r = run_in(t.path(), &["run", "volume", "c.case"], &[("PATH", "")]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(
        r.stderr
            .contains("gmsh is needed to mesh the wall volume but was not found on PATH"),
        "{}",
        r.stderr
    );
    // a gmsh that fails: exit 1, the command to reproduce, the log's tail
    let fake = t.path().join("fake-gmsh");
    std::fs::write(
        &fake,
        "#!/bin/sh\nif [ \"$1\" = --version ]; then echo 9.9.9 >&2; exit 0; fi\necho 'Info    : Meshing 3D...'\necho 'Error   : No elements in volume 1' >&2\nexit 1\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let r = run(
        t.path(),
        &["run", "volume", "c.case", "--gmsh", fake.to_str().unwrap()],
    );
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("gmsh failed"), "{}", r.stderr);
    assert!(r.stderr.contains("to reproduce: cd "), "{}", r.stderr);
    // its 3-D meshing failed: Delaunay was tried after HXT, and both are said
    assert!(
        r.stderr.contains(
            "gmsh's hxt mesher could not mesh the wall (see gmsh.hxt.log), and its delaunay mesher failed too"
        ),
        "{}",
        r.stderr
    );
    assert!(
        r.stderr
            .contains("-3 wall.delaunay.geo -o wall.delaunay.msh -format msh41"),
        "{}",
        r.stderr
    );
    assert!(
        r.stderr.contains("Error   : No elements in volume 1"),
        "{}",
        r.stderr
    );
    // the failed attempts' logs are kept where the message says
    assert!(
        r.stderr
            .contains("(full log: c.case/.cache/volume/failed/gmsh.delaunay.log)"),
        "{}",
        r.stderr
    );
    for log in ["gmsh.hxt.log", "gmsh.delaunay.log"] {
        let log = t.path().join("c.case/.cache/volume/failed").join(log);
        assert!(std::fs::read_to_string(&log)
            .unwrap()
            .contains("No elements"));
    }
    // the stages before it are kept
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "thicken")["state"], "fresh");
    assert_eq!(stage(&st, "volume")["state"], "missing");

    // a gmsh whose HXT mesher fails (as it can on near-contacts that its
    // Delaunay mesher still recovers): the volume is meshed with Delaunay,
    // and the report and a warning say so
    if gmsh_available() {
        let real = String::from_utf8(
            Command::new("sh")
                .args(["-c", "command -v gmsh"])
                .output()
                .unwrap()
                .stdout,
        )
        .unwrap();
        let hxt_fails = t.path().join("hxt-fails-gmsh");
        std::fs::write(
            &hxt_fails,
            format!(
                "#!/bin/sh\nif [ \"$1\" = -3 ] && grep -q 'Mesh.Algorithm3D = 10;' \"$2\"; then echo 'Error   : HXT 3D mesh failed' >&2; exit 1; fi\nexec {} \"$@\"\n",
                real.trim()
            ),
        )
        .unwrap();
        std::fs::set_permissions(&hxt_fails, std::fs::Permissions::from_mode(0o755)).unwrap();
        let r = run(
            t.path(),
            &[
                "run",
                "volume",
                "c.case",
                "--gmsh",
                hxt_fails.to_str().unwrap(),
            ],
        )
        .ok();
        assert!(
            r.stderr.contains("meshed with its delaunay mesher instead"),
            "{}",
            r.stderr
        );
        let v = read_report(&t.path().join("c.case"), "volume", "volume_report.json");
        assert_eq!(v["algorithm"], "delaunay");
        assert_eq!(v["quality"]["inverted"], 0);
    }
}

/// The centreline stage's output against the sample's analytic centreline:
/// within 0.1 cm away from the end zones (one radius at each end) and 0.2
/// cm within them, arc length within 1 % of the analytic arc between its
/// ends, mean radius within 5 %; and s of the coordinates stage monotone
/// along it.
fn check_centreline(dir: &Path, kind: &str, extra: &[&str], name: &str) {
    use gut_mesh::samples::{Centreline, Shape};
    let mut p = Shape::from_name(kind).unwrap().defaults();
    if let Some(i) = extra.iter().position(|a| *a == "--length") {
        p.length = extra[i + 1].parse().unwrap();
    }
    let analytic = Centreline::of(&p);
    let text = std::fs::read_to_string(dir.join("stages/centreline/centreline.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "x,y,z,s,radius,curvature,torsion,t_x,t_y,t_z,n_x,n_y,n_z"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert!(rows.len() > 20, "{name}");
    let len = rows.last().unwrap()[3];
    let pt = |r: &Vec<f64>| gut_mesh::surface::Point3::new(r[0], r[1], r[2]);
    for r in &rows {
        let d = analytic.distance(&pt(r));
        let in_end = r[3] < p.radius || r[3] > len - p.radius;
        let tol = if in_end { 0.2 } else { 0.1 };
        assert!(
            d < tol,
            "{name}: centreline point at s = {:.2} is {d:.3} cm off",
            r[3]
        );
    }
    let (a, _) = analytic.project(&pt(&rows[0]));
    let (b, _) = analytic.project(&pt(rows.last().unwrap()));
    let arc = (b - a).abs();
    assert!(
        (len / arc - 1.0).abs() < 0.01,
        "{name}: length {len} vs analytic arc {arc}"
    );
    let inner: Vec<f64> = rows
        .iter()
        .filter(|r| r[3] > p.radius && r[3] < len - p.radius)
        .map(|r| r[4])
        .collect();
    let mean_r = inner.iter().sum::<f64>() / inner.len() as f64;
    assert!(
        (mean_r / p.radius - 1.0).abs() < 0.05,
        "{name}: radius {mean_r} vs {}",
        p.radius
    );
    // frames: adjacent normals within 5°
    for w in rows.windows(2) {
        let dot = w[0][10] * w[1][10] + w[0][11] * w[1][11] + w[0][12] * w[1][12];
        assert!(
            dot > 5f64.to_radians().cos(),
            "{name}: frame jumps at s = {}",
            w[1][3]
        );
    }
    // nodes' s grows along the analytic centreline: compare with the
    // analytic arc length of their nearest centreline point
    let meta: Value = serde_json::from_slice(
        &std::fs::read(dir.join("stages/coordinates/coordinates.json")).unwrap(),
    )
    .unwrap();
    let n = meta["nodes"].as_u64().unwrap() as usize;
    let bytes = std::fs::read(dir.join("stages/coordinates/coordinates.f64")).unwrap();
    assert_eq!(bytes.len(), 8 * 5 * n);
    let s: Vec<f64> = bytes[..8 * n]
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let m = msh_of(&dir.join("stages/volume/wall.msh"));
    let mut worst: f64 = 0.0;
    for (q, &si) in m.vertices.iter().zip(&s) {
        let (sa, d) = analytic.project(q);
        // Near a tight bend (the u-loop's: bend radius 2 cm for a 1.8 cm
        // outer radius) the level sets of ζ_z lean — the inner wall's path
        // is shorter — and the nearest centreline point is ambiguous, which
        // is why s comes from ζ_z; such nodes are not compared here.
        let kmax = (-8..=8)
            .map(|k| analytic.curvature(sa + 0.25 * k as f64))
            .fold(0.0, f64::max);
        if kmax * d > 0.45 {
            continue;
        }
        worst = worst.max((si - (sa - a).abs()).abs());
    }
    // fibres: five unit fields per node, (l, c, r) orthonormal and
    // right-handed, no NaN
    let f = std::fs::read(dir.join("stages/fibres/fibres_nodes.f64")).unwrap();
    assert_eq!(f.len(), 8 * 15 * n, "{name}");
    let x: Vec<f64> = f
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let v = |field: usize, i: usize| {
        let o = 3 * (field * n + i);
        gut_mesh::surface::Vector3::new(x[o], x[o + 1], x[o + 2])
    };
    for i in 0..n {
        let (l, c, r) = (v(0, i), v(1, i), v(2, i));
        for k in 0..5 {
            assert!(
                (v(k, i).norm() - 1.0).abs() < 1e-9,
                "{name}: fibre {k} at node {i}"
            );
        }
        assert!((l.cross(&c) - r).norm() < 1e-9, "{name}: frame at node {i}");
    }
    // ε_i on the straight colon at nodes of known z (distance from the
    // inlet plane): 0.032 + 0.05·exp(−z/68)
    if name == "colon" {
        let ends = read_report(dir, "open", "ends.json");
        let x0 = ends["inlet"]["centre"][0].as_f64().unwrap();
        assert!(ends["inlet"]["normal"][0].as_f64().unwrap() < -0.999999);
        let f = std::fs::read(dir.join("stages/fields/fields.f64")).unwrap();
        assert_eq!(f.len(), 8 * 3 * n);
        let eps: Vec<f64> = f[..8 * n]
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        for (i, q) in m.vertices.iter().enumerate() {
            let z = (q.x - x0).abs();
            assert!(
                (s[i] - z).abs() < 0.02,
                "{name}: node at z = {z} has s = {}",
                s[i]
            );
            let want = 0.032 + 0.05 * (-z / 68.0).exp();
            assert!(
                (eps[i] - want).abs() < 2e-5,
                "{name}: ε_i {} at z = {z}, want {want}",
                eps[i]
            );
        }
    }
    // self-contact: the u-loop's limbs face each other 0.4 cm apart (within
    // the default 0.5 cm), the straight colon has none
    let c = read_report(dir, "fields", "contact.json");
    let sides = [
        c["contact_1"].as_array().unwrap().len(),
        c["contact_2"].as_array().unwrap().len(),
    ];
    if kind == "u-loop" {
        assert!(
            sides[0] > 0 && sides[1] > 0,
            "{name}: contact faces {sides:?}"
        );
    }
    if kind == "colon" {
        assert_eq!(sides, [0, 0], "{name}");
    }
    // (through the wall the level sets of ζ_z lean a little at the bends)
    assert!(
        worst < 0.5,
        "{name}: a node's s is {worst:.3} cm from its analytic arc length"
    );
}

/// Mean distance (cm) from the case's centreline points to the reference
/// midline (mm; CSV `x,y,z` or JSON `{"points": [...]}`), clipped to the arc
/// between the midline points nearest the centreline's two ends.
fn midline_distance(case: &Path, reference: &Path) -> f64 {
    midline_distance_of(case, "centreline", reference)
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

/// A Python that can import `module` for a consumer test: `$var` if set,
/// else `fallback`. When `REQUIRE_CONSUMERS` is set (CI) a missing one is a
/// failure; otherwise the test says it skips.
fn consumer_python(var: &str, fallback: &str, module: &str) -> Option<String> {
    let py = std::env::var(var).unwrap_or_else(|_| fallback.to_string());
    let ok = Command::new(&py)
        .args(["-c", &format!("import {module}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("REQUIRE_CONSUMERS").is_err(),
            "REQUIRE_CONSUMERS is set but `{py}` cannot import {module} (set {var})"
        );
        eprintln!("skipping the {module} checks: `{py}` cannot import {module} (set {var})");
        return None;
    }
    Some(py)
}

fn consumer(py: &str, script: &str, bundle: &Path) -> Value {
    let out = Command::new(py)
        .arg(repo().join("tests").join("consumers").join(script))
        .arg(bundle)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "{script} on {}:\n{}",
        bundle.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    // the last line: FEniCS prints its JIT notes on stdout before it
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("");
    serde_json::from_str(last).unwrap_or_else(|e| panic!("{script}: {e}:\n{text}"))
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

fn raw_f64(path: &Path) -> Vec<f64> {
    std::fs::read(path)
        .unwrap()
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn close(a: f64, b: f64, what: &str) {
    assert!(
        (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs())),
        "{what}: {a} vs {b}"
    );
}

/// Every template builds a bundle (coarse meshes) that `pipeline check`
/// passes, and the tools of the field read it with the counts, groups and
/// values the tool wrote: meshio (mesh.msh, mesh.vtu, mesh.xdmf), gmsh
/// (re-reads and re-writes mesh.msh with its groups), legacy FEniCS
/// (mesh.xml and its mesh value collections).
#[test]
fn every_template_builds_a_bundle_that_check_and_other_tools_accept() {
    if !gmsh_available() {
        return;
    }
    let meshio = consumer_python(
        "PIPELINE_MESHIO_PYTHON",
        "python3",
        "meshio, h5py, jsonschema",
    );
    let dolfin = consumer_python("PIPELINE_DOLFIN_PYTHON", "/usr/bin/python3", "dolfin");
    let paraview = consumer_python("PIPELINE_PARAVIEW_PYTHON", "pvpython", "paraview.simple");
    let dolfinx = consumer_python(
        "PIPELINE_DOLFINX_PYTHON",
        "/usr/bin/python3",
        "dolfinx.io.gmshio, gmsh",
    );
    let t = tempfile::tempdir().unwrap();
    let duo = shared_data().join("duodenum_closed_00090.vtk");
    std::fs::copy(&duo, t.path().join("duo.vtk")).unwrap();
    let templates = run(t.path(), &["templates"]).ok().stdout;
    let names: Vec<&str> = templates
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert!(names.len() >= 7, "{templates}");
    let mut digests = BTreeMap::new();
    for name in names {
        let case = format!("{name}.case");
        let mut args = vec!["make", "--template", name, "--out", &case];
        if name == "duodenum" {
            args.insert(1, "duo.vtk");
        } else if name.starts_with("colon") {
            // coarse: a 16 cm colon, 0.6 cm edges, the patch at its middle
            args.extend([
                "--set",
                "geometry.length=16",
                "--set",
                "geometry.edge=0.6",
                "--set",
                "patch.s=8",
                "--set",
                "probes.n=12",
            ]);
        } else {
            args.extend(["--set", "geometry.edge=0.35"]);
        }
        // one bundle keeps the XDMF arrays inline (the fallback without HDF5)
        let inline = name == "hernia-moderate";
        if inline {
            args.extend(["--set", "bundle.heavy_data=inline"]);
        }
        run(t.path(), &args).ok();
        let dir = t.path().join(&case);
        let bundle = dir.join("bundle");
        let r = run(t.path(), &["check", &case, "--json"]).ok();
        assert_eq!(r.json()["valid"], true, "{name}: {}", r.stdout);
        digests.insert(name.to_string(), dir_digest(&bundle, &["seconds"]));
        let man: Value =
            serde_json::from_slice(&std::fs::read(bundle.join("case.json")).unwrap()).unwrap();
        // previews: every picture, not blank
        for pic in [
            "groups",
            "centreline",
            "fibres",
            "s",
            "epsilon_i",
            "regions",
        ] {
            let p = bundle.join("preview").join(format!("{pic}.png"));
            let (colours, ink) = png_coverage(&p);
            assert!(
                colours > 20 && ink > 0.15,
                "{name}: {pic}.png has {colours} colours, {ink:.2} of it drawn"
            );
        }
        let (n, nt) = (
            man["counts"]["nodes"].as_u64().unwrap(),
            man["counts"]["cells"].as_u64().unwrap(),
        );
        let groups = man["groups"].as_array().unwrap();
        let group = |g: &str| groups.iter().find(|x| x["name"] == g);
        // what each template is about is in its bundle
        let present = |g: &str| group(g).is_some();
        match name {
            "colon-patch" => assert!(present("patch"), "{name}"),
            "u-loop-contact" => assert!(present("contact_1") && present("contact_2"), "{name}"),
            "hernia-moderate" | "hernia-severe" => {
                assert!(
                    present("strangulation") && present("pre_strangulation"),
                    "{name}"
                )
            }
            "adhesion" => assert!(present("adhesion"), "{name}"),
            "colon-healthy" => assert!(!present("contact_1") && !present("patch"), "{name}"),
            "duodenum" => assert!(present("wall") && present("lumen"), "{name}"),
            "balloon-distension" => {
                let b = &man["bodies"][0];
                assert_eq!(b["name"], "balloon", "{name}");
                let names: Vec<&str> = b["groups"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|g| g["name"].as_str().unwrap())
                    .collect();
                assert_eq!(
                    names,
                    ["balloon", "balloon_outer", "balloon_ends", "balloon_inner"],
                    "{name}"
                );
                // gmsh reads the second body back with its groups
                let again = dir.join("balloon-reread.msh");
                let out = Command::new("gmsh")
                    .arg(bundle.join("balloon.msh"))
                    .args(["-0", "-format", "msh41", "-o"])
                    .arg(&again)
                    .output()
                    .unwrap();
                assert!(
                    out.status.success(),
                    "{}",
                    String::from_utf8_lossy(&out.stderr)
                );
                let g = msh_of(&again);
                assert_eq!(g.tets.len() as u64, b["counts"]["cells"].as_u64().unwrap());
                for grp in b["groups"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|g| g["dim"] == 2)
                {
                    let id = grp["id"].as_u64().unwrap() as u32;
                    let k = g.face_tags.iter().filter(|t| t.contains(&id)).count() as u64;
                    assert_eq!(k, grp["elements"].as_u64().unwrap(), "{name}: {grp}");
                }
                // the balloon sits inside the lumen: every node nearer the axis than the lumen
                let rep = read_report(&dir, "balloon", "balloon.json");
                assert!(
                    rep["geometry"]["radius_cm"].as_f64().unwrap()
                        < rep["geometry"]["lumen_radius_cm"].as_f64().unwrap()
                );
                let q = msh_of(&bundle.join("balloon.msh"));
                assert!(
                    q.vertices.iter().all(|p| p.y.hypot(p.z) < 1.4 * 0.95),
                    "{name}: a balloon node outside the lumen"
                );
            }
            _ => {}
        }
        // the groups partition the mesh; a wall surface's faces are its own
        // group's plus those of the groups taken out of it
        let total = |d: u64| -> u64 {
            groups
                .iter()
                .filter(|g| g["dim"] == d)
                .map(|g| g["elements"].as_u64().unwrap())
                .sum()
        };
        assert_eq!(total(3), nt, "{name}");
        assert_eq!(
            total(2),
            man["counts"]["boundary_faces"].as_u64().unwrap(),
            "{name}"
        );
        let wall_surface_faces: Vec<(&str, u64)> = ["lumen", "serosa", "inlet", "outlet"]
            .iter()
            .map(|w| {
                let n = groups
                    .iter()
                    .filter(|g| g["dim"] == 2 && g["covers"] == serde_json::json!([w]))
                    .map(|g| g["elements"].as_u64().unwrap())
                    .sum();
                (*w, n)
            })
            .collect();
        if name != "balloon-distension" {
            assert!(man["bodies"].as_array().unwrap().is_empty(), "{name}");
        }
        // values the tool wrote, from the stage artifacts
        let co = raw_f64(&dir.join("stages/coordinates/coordinates.f64"));
        let s_sum: f64 = co[..n as usize].iter().sum();
        let reg = raw_f64(&dir.join("stages/fields/regions.f64"));
        let mu_sum: f64 = reg[nt as usize..2 * nt as usize].iter().sum();
        if let Some(py) = &meshio {
            let got = consumer(py, "read_meshio.py", &bundle);
            assert_eq!(got["schema_valid"], true, "{name}");
            for b in man["bodies"].as_array().unwrap() {
                let mb = &got["bodies"][b["name"].as_str().unwrap()];
                assert_eq!(mb["tetra"], b["counts"]["cells"], "{name}");
                assert_eq!(mb["vtu_tetra"], b["counts"]["cells"], "{name}");
                for g in b["groups"].as_array().unwrap() {
                    assert_eq!(
                        mb["group_elements"][g["name"].as_str().unwrap()],
                        g["elements"],
                        "{name}: {g}"
                    );
                }
            }
            let msh = &got["msh"];
            assert_eq!(msh["points"], n, "{name}");
            assert_eq!(msh["cells"]["tetra"], nt, "{name}");
            for g in groups {
                let gname = g["name"].as_str().unwrap();
                assert_eq!(msh["groups"][gname][0], g["id"], "{name}: {gname}");
                assert_eq!(msh["groups"][gname][1], g["dim"], "{name}: {gname}");
                assert_eq!(
                    msh["group_elements"][gname], g["elements"],
                    "{name}: meshio's cell set {gname}"
                );
            }
            for file in ["vtu", "xdmf"] {
                let m = &got[file];
                assert_eq!(m["points"], n, "{name} {file}");
                assert_eq!(m["tetra"], nt, "{name} {file}");
                for f in man["fields"].as_array().unwrap() {
                    let key = if f["location"] == "point" {
                        "point_data"
                    } else {
                        "cell_data"
                    };
                    assert!(
                        m[key].get(f["name"].as_str().unwrap()).is_some(),
                        "{name} {file}: no {key} {}",
                        f["name"]
                    );
                }
                close(
                    m["point_data"]["s"][1].as_f64().unwrap(),
                    s_sum,
                    &format!("{name} {file} Σs"),
                );
                close(
                    m["cell_data"]["mu"][1].as_f64().unwrap(),
                    mu_sum,
                    &format!("{name} {file} Σμ"),
                );
                assert_eq!(m["point_data"]["fibre_l"][0][1], 3, "{name} {file}");
            }
            // the facet file: every boundary triangle, with its wall
            // surface and its own group
            let f = &got["facets"];
            assert_eq!(f["triangles"], man["counts"]["boundary_faces"], "{name}");
            for g in groups.iter().filter(|g| g["dim"] == 2) {
                assert_eq!(
                    f["tags"]["groups"][g["id"].to_string()],
                    g["elements"],
                    "{name} {g}"
                );
            }
            for (w, n) in &wall_surface_faces {
                let id = group(w).unwrap()["id"].to_string();
                assert_eq!(f["tags"]["boundary"][&id].as_u64(), Some(*n), "{name} {w}");
            }
            // boundary.vtu: the same faces and tags, as Int32, over every node
            let bv = &got["boundary_vtu"];
            assert_eq!(bv["points"], n, "{name}");
            assert_eq!(bv["triangles"], man["counts"]["boundary_faces"], "{name}");
            assert_eq!(bv["tags"]["boundary"], f["tags"]["boundary"], "{name}");
            assert_eq!(bv["tags"]["group"], f["tags"]["groups"], "{name}");
            assert_eq!(bv["dtypes"]["group"], "int32", "{name}");
            assert_eq!(got["region_dtype"]["vtu"], "int32", "{name}");
        }
        // ParaView: both XDMF readers, HDF5 or inline, and the multiblock
        // of the boundary with one named block per surface group
        if let Some(py) = &paraview {
            let got = consumer(py, "read_paraview.py", &bundle);
            for reader in ["xdmf3", "xdmf2"] {
                let m = &got[reader]["mesh"];
                assert_eq!(
                    (&m["points"], &m["cells"]),
                    (&serde_json::json!(n), &serde_json::json!(nt)),
                    "{name} {reader}"
                );
                close(
                    m["sum_s"].as_f64().unwrap(),
                    s_sum,
                    &format!("{name} {reader} Σs"),
                );
                for f in man["fields"].as_array().unwrap() {
                    let key = if f["location"] == "point" {
                        "point_arrays"
                    } else {
                        "cell_arrays"
                    };
                    assert!(
                        m[key].as_array().unwrap().contains(&f["name"]),
                        "{name} {reader}: no {key} {}",
                        f["name"]
                    );
                }
                let f = &got[reader]["facets"];
                assert_eq!(
                    f["cells"], man["counts"]["boundary_faces"],
                    "{name} {reader}"
                );
                for g in groups.iter().filter(|g| g["dim"] == 2) {
                    assert_eq!(
                        f["tags"]["groups"][g["id"].to_string()],
                        g["elements"],
                        "{name} {reader}: {g}"
                    );
                }
            }
            for g in groups.iter().filter(|g| g["dim"] == 2) {
                assert_eq!(
                    got["vtm_blocks"][g["name"].as_str().unwrap()],
                    g["elements"],
                    "{name}: boundary.vtm block {g}"
                );
            }
        }
        // gmsh reads mesh.msh and writes it back with the same groups
        let again = bundle.join("..").join("reread.msh");
        let out = Command::new("gmsh")
            .arg(bundle.join("mesh.msh"))
            .args(["-0", "-format", "msh41", "-o"])
            .arg(&again)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let g = msh_of(&again);
        assert_eq!(g.vertices.len() as u64, n, "{name}: gmsh's nodes");
        assert_eq!(g.tets.len() as u64, nt, "{name}: gmsh's tetrahedra");
        for grp in groups {
            let (dim, id) = (
                grp["dim"].as_u64().unwrap() as u32,
                grp["id"].as_u64().unwrap() as u32,
            );
            assert!(
                g.physical
                    .contains(&(dim, id, grp["name"].as_str().unwrap().to_string())),
                "{name}: gmsh lost {grp}"
            );
            if dim == 2 {
                let k = g.face_tags.iter().filter(|t| t.contains(&id)).count();
                assert_eq!(k as u64, grp["elements"].as_u64().unwrap(), "{name}: {grp}");
            }
        }
        if let Some(py) = &dolfinx {
            let d = consumer(py, "read_dolfinx.py", &bundle);
            for route in ["msh", "xdmf"] {
                assert_eq!(d[route]["cells"], nt, "{name}: dolfinx {route}");
                assert_eq!(d[route]["nodes"], n, "{name}: dolfinx {route}");
            }
            for g in groups {
                let key = if g["dim"] == 3 {
                    "cell_tags"
                } else {
                    "facet_tags"
                };
                assert_eq!(
                    d["msh"][key][g["id"].to_string()],
                    g["elements"],
                    "{name}: dolfinx gmshio {g}"
                );
            }
            assert_eq!(
                d["xdmf"]["encoding"],
                if inline { "ascii" } else { "hdf5" },
                "{name}"
            );
            assert_eq!(bundle.join("mesh.h5").exists(), !inline, "{name}");
            for r in man["regions"].as_array().unwrap() {
                for tags in [&d["xdmf"]["regions"], &d["xdmf"]["tags"]["regions"]] {
                    assert_eq!(tags[r["id"].to_string()], r["cells"], "{name}: dolfinx {r}");
                }
            }
            for g in groups.iter().filter(|g| g["dim"] == 2) {
                assert_eq!(
                    d["xdmf"]["tags"]["groups"][g["id"].to_string()],
                    g["elements"],
                    "{name}: dolfinx read_meshtags(groups) {g}"
                );
            }
            for (w, n) in &wall_surface_faces {
                let id = group(w).unwrap()["id"].to_string();
                for tags in [&d["xdmf"]["boundary"], &d["xdmf"]["tags"]["boundary"]] {
                    assert_eq!(tags[&id].as_u64(), Some(*n), "{name}: dolfinx {w}");
                }
            }
        }
        if let Some(py) = &dolfin {
            let d = consumer(py, "read_dolfin.py", &bundle);
            assert_eq!(d["vertices"], n, "{name}");
            assert_eq!(d["cells"], nt, "{name}");
            assert_eq!(d["tagged_facets_exterior"], true, "{name}");
            for (w, n) in &wall_surface_faces {
                let id = group(w).unwrap()["id"].to_string();
                assert_eq!(
                    d["boundaries"][&id].as_u64(),
                    Some(*n),
                    "{name}: dolfin {w}"
                );
            }
            for g in groups.iter().filter(|g| g["dim"] == 2) {
                assert_eq!(
                    d["groups"][g["id"].to_string()],
                    g["elements"],
                    "{name}: dolfin {g}"
                );
            }
            for r in man["regions"].as_array().unwrap() {
                assert_eq!(
                    d["regions"][r["id"].to_string()],
                    r["cells"],
                    "{name}: dolfin region {r}"
                );
            }
            let v = read_report(&dir, "volume", "volume_report.json")["quality"]["volume_cm3"]
                .as_f64()
                .unwrap();
            let dv = d["volume"].as_f64().unwrap();
            assert!(
                (dv - v).abs() < 1e-6 * v,
                "{name}: dolfin's volume {dv} vs {v}"
            );
        }
    }
    same_as_recorded("bundle_sha256.json", &digests);
}

/// `pipeline check` catches each kind of damage with its own message.
#[test]
fn check_catches_corrupted_bundles() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    run(
        t.path(),
        &[
            "make",
            "--template",
            "u-loop-contact",
            "--out",
            "u.case",
            "--set",
            "geometry.edge=0.4",
        ],
    )
    .ok();
    let good = t.path().join("u.case").join("bundle");
    fn copy_dir(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).unwrap();
        for e in std::fs::read_dir(from).unwrap() {
            let e = e.unwrap();
            if e.path().is_dir() {
                copy_dir(&e.path(), &to.join(e.file_name()));
            } else {
                std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
            }
        }
    }
    let copy = |name: &str| -> PathBuf {
        let to = t.path().join(name);
        copy_dir(&good, &to);
        to
    };
    let expect = |dir: &Path, what: &str| {
        let r = run(t.path(), &["check", dir.to_str().unwrap()]);
        assert_eq!(r.code, 2, "{what}: {}", r.stderr);
        assert!(r.stderr.contains(what), "wanted `{what}` in:\n{}", r.stderr);
        r
    };
    // a valid bundle passes (from the case directory or the bundle itself)
    run(t.path(), &["check", "u.case"]).ok();
    // previews drawn again from the bundle are the same bytes
    run(t.path(), &["preview", "u.case"]).ok();
    run(t.path(), &["check", "u.case"]).ok();
    let r = run(t.path(), &["preview", "u.case", "--width", "600"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    run(
        t.path(),
        &["preview", "u.case", "--width", "600", "--out", "pv"],
    )
    .ok();
    let (colours, ink) = png_coverage(&t.path().join("pv").join("groups.png"));
    assert!(colours > 20 && ink > 0.15);
    run(t.path(), &["check", good.to_str().unwrap()]).ok();
    // missing file
    let d = copy("missing");
    std::fs::remove_file(d.join("mesh.xml")).unwrap();
    expect(&d, "mesh.xml: missing");
    // wrong hash: one byte of probes.csv changed, same length
    let d = copy("hash");
    let mut p = std::fs::read(d.join("probes.csv")).unwrap();
    let at = p.iter().rposition(|b| b.is_ascii_digit()).unwrap();
    p[at] = if p[at] == b'1' { b'2' } else { b'1' };
    std::fs::write(d.join("probes.csv"), p).unwrap();
    let r = expect(&d, "probes.csv: SHA-256");
    assert!(
        !r.stderr.contains("bytes, the manifest says"),
        "{}",
        r.stderr
    );
    // a NaN fibre in mesh.vtu
    let d = copy("nan");
    let mut vtk = vtkio::Vtk::import(d.join("mesh.vtu")).unwrap();
    if let vtkio::model::DataSet::UnstructuredGrid { pieces, .. } = &mut vtk.data {
        if let vtkio::model::Piece::Inline(p) = &mut pieces[0] {
            for a in &mut p.data.point {
                if let vtkio::model::Attribute::DataArray(d) = a {
                    if d.name == "fibre_c" {
                        if let vtkio::model::IOBuffer::F64(v) = &mut d.data {
                            v[30] = f64::NAN;
                        }
                    }
                }
            }
        }
    }
    vtk.export(d.join("mesh.vtu")).unwrap();
    expect(&d, "point field `fibre_c` is NaN or infinite at point 10");
    // an empty group: contact_1's entities lose their physical tag
    let d = copy("empty");
    let man: Value = serde_json::from_slice(&std::fs::read(d.join("case.json")).unwrap()).unwrap();
    let id = man["groups"]
        .as_array()
        .unwrap()
        .iter()
        .find(|g| g["name"] == "contact_1")
        .unwrap()["id"]
        .as_u64()
        .unwrap();
    let text = std::fs::read_to_string(d.join("mesh.msh")).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let at = lines.iter().position(|l| l == "$Entities").unwrap() + 1;
    let n_surfaces: usize = lines[at].split(' ').nth(2).unwrap().parse().unwrap();
    let id = id.to_string();
    for l in &mut lines[at + 1..at + 1 + n_surfaces] {
        // a surface entity: tag, 6 × bbox, nphys, phys…, 0 bounding curves
        let v: Vec<&str> = l.split(' ').collect();
        let phys: Vec<&str> = v[8..v.len() - 1].to_vec();
        if phys.contains(&id.as_str()) {
            let rest: Vec<&str> = phys.into_iter().filter(|x| *x != id).collect();
            *l = format!("{} {} {} 0", v[..7].join(" "), rest.len(), rest.join(" "));
        }
    }
    std::fs::write(d.join("mesh.msh"), lines.join("\n") + "\n").unwrap();
    expect(&d, "physical group `contact_1` is empty");
    // probes taken out of a bundle that lists them
    let d = copy("no_probes");
    std::fs::write(d.join("probes.csv"), "id,x,y,z,s\n").unwrap();
    expect(&d, "probes.csv: 0 probes, the manifest says");
    // files that agree but no case of a segment: a centreline shorter
    // than the tube's radius
    let d = copy("stub");
    let text = std::fs::read_to_string(d.join("centreline.csv")).unwrap();
    let mut lines = text.lines();
    let head = lines.next().unwrap();
    let first = lines.next().unwrap();
    // the first point twice, 0.1 cm further along s
    let mut second: Vec<String> = first.split(',').map(String::from).collect();
    let s0: f64 = second[3].parse().unwrap();
    second[3] = format!("{}", s0 + 0.1);
    std::fs::write(
        d.join("centreline.csv"),
        format!("{head}\n{first}\n{}\n", second.join(",")),
    )
    .unwrap();
    expect(&d, "shorter than the tube's median radius");
    // not a bundle at all
    expect(t.path(), "cannot read the manifest");
}

fn solve_summary(dir: &Path) -> Value {
    let p = dir.join("summary.json");
    serde_json::from_slice(&std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap()
}

/// The 3-D electrophysiology on a coarse colon-healthy entrains like the
/// 1-D cable reference: one common frequency, that of the proximal end
/// within 2 %; a second run is cached; frames make a ParaView series;
/// Ctrl-C stops and keeps what was computed.
#[test]
fn solve_ep_on_the_colon_entrains_like_the_cable_reference() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    run(
        t.path(),
        &[
            "make",
            "--template",
            "colon-healthy",
            "--out",
            "c.case",
            "--set",
            "geometry.edge=0.6",
            "-q",
        ],
    )
    .ok();
    let args = [
        "solve",
        "c.case",
        "--physics",
        "ep",
        "--t-end",
        "700",
        "--dt",
        "0.1",
        "--no-frames",
    ];
    run(t.path(), &args).ok();
    let res = t.path().join("c.case/results/ep");
    let s = solve_summary(&res);
    assert_eq!(s["complete"], true);
    // the same bits as recorded: probes, frequencies, map and summary
    // (timings aside)
    let mut d = BTreeMap::new();
    d.insert(
        "colon-healthy edge 0.6, 700 s".to_string(),
        results_digest(&res),
    );
    same_as_recorded("ep_sha256.json", &d);
    let f = s["frequency_cpm"].as_f64().unwrap();
    let intrinsic = s["proximal_intrinsic_cpm"].as_f64().unwrap();
    assert!(
        (f - intrinsic).abs() < 0.02 * intrinsic,
        "{f} vs {intrinsic} cpm"
    );
    assert!(s["frequency_spread_at_end"].as_f64().unwrap() < 0.01, "{s}");
    let at = s["entrained_at_s"]
        .as_f64()
        .expect("entrained within 700 s");
    assert!(at > 200.0 && at < 650.0, "entrained at {at} s");
    // the 1-D cable of the same model (50 cm, dx 0.1 cm), probes 1–36 cm
    let m = gut_solver::ep::Aliev::table1();
    let eps = |z: f64| 0.032 + 0.05 * (-z / 68.0).exp();
    let mut cable = gut_solver::ep::Cable::new(m, 50.0, 501, 0.1, eps);
    let mut cross = Vec::new();
    let mut prev = 0.0;
    for k in 1..=7000 {
        cable.step();
        let u = cable.state.u_s[200];
        if prev < 0.5 && u >= 0.5 {
            cross.push(k as f64 * 0.1 - 0.1 * (u - 0.5) / (u - prev));
        }
        prev = u;
    }
    let f1 = gut_solver::ep::frequency_at(&cross, 700.0, 60.0).unwrap();
    assert!((f - f1).abs() < 0.005 * f1, "3-D {f} vs cable {f1} cpm");
    // the outputs
    let probes = std::fs::read_to_string(res.join("probes.csv")).unwrap();
    assert_eq!(probes.lines().count(), 701);
    assert_eq!(
        probes.lines().next().unwrap().split(',').count(),
        1 + 2 * 36
    );
    let (colours, ink) = png_coverage(&res.join("us_map.png"));
    assert!(colours > 50 && ink > 0.3, "{colours} {ink}");
    let freq = std::fs::read_to_string(res.join("frequency.csv")).unwrap();
    assert!(freq.lines().count() > 600);
    // the same again: cached
    let r = run(t.path(), &args).ok();
    assert!(r.stderr.contains("cached"), "{}", r.stderr);
    // the bundle made again (new timings in case.json, nothing else new):
    // still cached
    run(t.path(), &["run", "bundle", "c.case", "--force", "-q"]).ok();
    let r = run(t.path(), &args).ok();
    assert!(r.stderr.contains("cached"), "{}", r.stderr);
    // an edited result is not trusted: it is computed again, with the
    // reason, into the same bytes
    let good = std::fs::read(res.join("probes.csv")).unwrap();
    let mut edited = good.clone();
    let last = edited.len() - 2;
    edited[last] = if edited[last] == b'1' { b'2' } else { b'1' };
    std::fs::write(res.join("probes.csv"), &edited).unwrap();
    let r = run(t.path(), &args).ok();
    assert!(!r.stderr.contains("cached"), "{}", r.stderr);
    assert!(r.stderr.contains("do not verify"), "{}", r.stderr);
    assert!(r.stderr.contains("probes.csv"), "{}", r.stderr);
    assert_eq!(std::fs::read(res.join("probes.csv")).unwrap(), good);
    // frames: a ParaView series of u_s, v_s, u_i, v_i
    run(
        t.path(),
        &[
            "solve",
            "c.case",
            "--t-end",
            "3",
            "--frames-every",
            "1",
            "--results",
            "short",
        ],
    )
    .ok();
    let pvd = std::fs::read_to_string(t.path().join("short/ep.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), 4, "{pvd}");
    let vtk = vtkio::Vtk::import(t.path().join("short/frames/ep_000003.vtu")).unwrap();
    let vtkio::model::DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
        panic!()
    };
    let vtkio::model::Piece::Inline(p) = &pieces[0] else {
        panic!()
    };
    let names: Vec<String> = p
        .data
        .point
        .iter()
        .map(|a| match a {
            vtkio::model::Attribute::DataArray(d) => d.name.clone(),
            _ => String::new(),
        })
        .collect();
    assert_eq!(names, ["u_s", "v_s", "u_i", "v_i"]);
    assert_eq!(p.num_points() as u64, s["nodes"].as_u64().unwrap());
    // Ctrl-C: stops, keeps what was computed, exit status 130
    let child = Command::new(env!("CARGO_BIN_EXE_pipeline"))
        .current_dir(t.path())
        .args([
            "solve",
            "c.case",
            "--t-end",
            "100000",
            "--no-frames",
            "--results",
            "long",
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = solve_summary(&t.path().join("long"));
    assert_eq!(s["complete"], false);
    let reached = s["t_reached_s"].as_f64().unwrap();
    assert!(reached > 1.0 && reached < 100000.0, "{reached}");
    let rows = std::fs::read_to_string(t.path().join("long/probes.csv"))
        .unwrap()
        .lines()
        .count();
    assert!(
        rows as f64 >= reached.floor(),
        "{rows} rows for {reached} s"
    );
}

/// A patch where D is a hundredth slows the wave across it: the arrival
/// delay over the patch's 6 cm exceeds that over 6 cm of healthy wall.
#[test]
fn a_patch_of_slow_diffusion_delays_the_wave_across_it() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    run(
        t.path(),
        &[
            "make",
            "--template",
            "colon-patch",
            "--out",
            "p.case",
            "--set",
            "geometry.edge=0.6",
            "--set",
            "patch.d_scale=0.01",
            "--set",
            "patch.mu_scale=1",
            "-q",
        ],
    )
    .ok();
    run(
        t.path(),
        &["solve", "p.case", "--t-end", "500", "--no-frames"],
    )
    .ok();
    let s = solve_summary(&t.path().join("p.case/results/ep"));
    let ps: Vec<f64> = s["probe_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let cross: Vec<Vec<f64>> = s["crossings_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            c.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect();
    let probe = |at: f64| ps.iter().position(|&x| (x - at).abs() < 0.5).unwrap();
    // the last wave's arrival at b after its arrival at a
    let delay = |a: usize, b: usize| {
        let tb = *cross[b].last().unwrap();
        let ta = cross[a].iter().rev().find(|&&x| x < tb).unwrap();
        tb - ta
    };
    // the patch spans s 22–28 (r_max 3 about s = 25)
    let across = delay(probe(21.0), probe(29.0));
    let healthy = delay(probe(6.0), probe(14.0));
    assert!(
        across > healthy,
        "delay across the patch {across} s, over healthy wall {healthy} s"
    );
}

/// The lumen-only centreline (the midline stage) of the real surfaces,
/// including the transverse colon that cannot be thickened yet, against
/// the data authors' midlines: at most 1.25 × VMTK's mean distance (VMTK
/// 1.5.2 seeded by hand: 0.32 cm on the colon, 0.37 cm on the closed
/// duodenum; on the dirty duodenum it returns nothing).
#[test]
fn midlines_of_the_real_surfaces_follow_the_reference_paths() {
    let t = tempfile::tempdir().unwrap();
    let data = shared_data();
    let cases = [
        (
            "colon_transverse_open_00020.vtk",
            "colon_00020_path.jsn",
            1.25 * 0.32,
        ),
        (
            "duodenum_closed_00090.vtk",
            "duodenum_00090_path.csv",
            1.25 * 0.37,
        ),
        // (the target there is a quarter of the median radius; < 0 below)
        (
            "duodenum_dirty_vhm_00070.vtk",
            "small_intestine_vhm_00070_path.jsn",
            -0.25,
        ),
    ];
    for (file, path, bound) in cases {
        std::fs::copy(data.join(file), t.path().join(file)).unwrap();
        let case = format!("{file}.case");
        run(
            t.path(),
            &["make", file, "--out", &case, "--until", "midline", "-q"],
        )
        .ok();
        let dir = t.path().join(&case);
        let d = midline_distance_of(&dir, "midline", &data.join(path));
        let bound = if bound < 0.0 {
            -bound * median_radius(&dir, "midline")
        } else {
            bound
        };
        eprintln!("{file}: midline mean {d:.3} cm from the reference (bound {bound:.3})");
        assert!(
            d < bound,
            "{file}: mean {d} cm from the reference midline (bound {bound})"
        );
    }
}

/// Run `pipeline` with stdout and stderr going to the given places.
fn run_with_outputs(
    dir: &Path,
    args: &[&str],
    stdout: std::process::Stdio,
    stderr: std::process::Stdio,
) -> (i32, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pipeline"));
    c.current_dir(dir).args(args).stdout(stdout).stderr(stderr);
    let out = c.output().expect("run pipeline");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A reader that closes the pipe at once (`| head -c0`): the program stops
/// quietly, exit 0, no panic.
#[test]
fn a_closed_stdout_ends_quietly_and_a_full_one_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    for args in [
        &["templates"][..],
        &["templates", "show", "colon-healthy"][..],
    ] {
        // a pipe whose read end is already closed
        let (r, w) = std::io::pipe().unwrap();
        drop(r);
        let mut c = Command::new(env!("CARGO_BIN_EXE_pipeline"));
        c.current_dir(tmp.path()).args(args).stdout(w);
        let out = c.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        // a full device: an ordinary error, exit 1, one line that says so
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        let (code, err) =
            run_with_outputs(tmp.path(), args, full.into(), std::process::Stdio::piped());
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(err.contains("cannot write to standard output"), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
}

/// `make … 2>&1 | head -1`: the notes' pipe closes after the first line, and
/// the case is still built to the end.
#[test]
fn make_finishes_when_its_notes_pipe_closes() {
    let tmp = tempfile::tempdir().unwrap();
    let stl = copy_sample(tmp.path(), "colon_short.stl");
    let (r, w) = std::io::pipe().unwrap();
    drop(r);
    let w2 = w.try_clone().unwrap();
    let (code, _) = run_with_outputs(
        tmp.path(),
        &[
            "make",
            stl.to_str().unwrap(),
            "--out",
            "c.case",
            "--until",
            "open",
        ],
        w.into(),
        w2.into(),
    );
    assert_eq!(code, 0);
    let st = run(tmp.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "open")["state"], "fresh", "{st}");
}

/// `make --json` prints one JSON document when it fails too.
#[test]
fn make_json_reports_a_failure_as_json() {
    let tmp = tempfile::tempdir().unwrap();
    let stl = copy_sample(tmp.path(), "colon_short.stl");
    let r = run(
        tmp.path(),
        &[
            "make",
            stl.to_str().unwrap(),
            "--out",
            "c.case",
            "--json",
            "--set",
            "ingest.units=furlong",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    let doc = r.json();
    assert_eq!(doc["error"]["exit_status"], 2, "{doc}");
    assert_eq!(doc["error"]["class"], "input");
    // refused before any stage ran
    assert_eq!(doc["error"]["stage"], Value::Null, "{doc}");
    assert!(
        doc["error"]["message"]
            .as_str()
            .unwrap()
            .contains("ingest.units"),
        "{doc}"
    );
}

/// Two `make` on one new case at once: the second waits for the first's
/// lock and then reuses its work, instead of calling the folder "not a case".
/// A folder left holding only a lock (a run killed before writing its
/// configuration) is still a new case.
#[test]
fn concurrent_makes_on_a_new_case_both_succeed() {
    let tmp = tempfile::tempdir().unwrap();
    let stl = copy_sample(tmp.path(), "colon_short.stl");
    for trial in 0..3 {
        let out = format!("c{trial}.case");
        let args = [
            "make",
            stl.to_str().unwrap(),
            "--out",
            &out,
            "--until",
            "open",
            "-q",
        ];
        let spawn = || {
            Command::new(env!("CARGO_BIN_EXE_pipeline"))
                .current_dir(tmp.path())
                .args(args)
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        };
        let (a, b) = (spawn(), spawn());
        for c in [a, b] {
            let o = c.wait_with_output().unwrap();
            assert_eq!(
                o.status.code(),
                Some(0),
                "{}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
    }
    let left = tmp.path().join("left.case");
    std::fs::create_dir(&left).unwrap();
    std::fs::write(left.join(".lock"), "pid 1").unwrap();
    run(
        tmp.path(),
        &[
            "make",
            stl.to_str().unwrap(),
            "--out",
            "left.case",
            "--until",
            "ingest",
        ],
    )
    .ok();
    // a folder with anything else in it is still refused
    let other = tmp.path().join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let r = run(
        tmp.path(),
        &[
            "make",
            stl.to_str().unwrap(),
            "--out",
            "other",
            "--until",
            "ingest",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("not a case"), "{}", r.stderr);
    assert!(other.join("notes.txt").exists());
}

/// Every error is one line, a reader's multi-line message too; negative
/// numbers reach the option checks (and are refused there by name).
#[test]
fn errors_are_one_line_and_negative_options_are_checked() {
    let tmp = tempfile::tempdir().unwrap();
    let plys: [&[u8]; 3] = [
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0\n",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\nzero one two\n",
        b"ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\nproperty float y\nproperty float z\nend_header\n\x01\x02",
    ];
    for (i, bytes) in plys.iter().enumerate() {
        let f = tmp.path().join(format!("bad{i}.ply"));
        std::fs::write(&f, bytes).unwrap();
        let r = run(
            tmp.path(),
            &["make", f.to_str().unwrap(), "--out", "x.case"],
        );
        assert_eq!(r.code, 2, "{i}: {}", r.stderr);
        // one line besides the progress (`[1/13] ingest: failed after …`)
        let said: Vec<&str> = r
            .stderr
            .trim()
            .lines()
            .filter(|l| !l.starts_with('['))
            .collect();
        assert_eq!(said.len(), 1, "{i}: {}", r.stderr);
        assert!(said[0].starts_with("error: "), "{i}: {}", r.stderr);
        assert!(
            r.stderr.contains(&format!("bad{i}.ply")),
            "{i}: {}",
            r.stderr
        );
    }
    for (opt, val) in [
        ("--dt", "-0.1"),
        ("--t-end", "-5"),
        ("--output-every", "-1"),
    ] {
        let r = run(tmp.path(), &["solve", "nowhere", opt, val]);
        assert_eq!(r.code, 2, "{}", r.stderr);
        assert!(
            r.stderr
                .contains(&format!("{opt} {}", val.trim_start_matches('+'))),
            "{}",
            r.stderr
        );
        assert!(
            r.stderr.contains("must be a positive number"),
            "{}",
            r.stderr
        );
    }
}

fn file_sha(path: &Path) -> String {
    use sha2::Digest;
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    format!("{:x}", sha2::Sha256::digest(&bytes))
}

#[test]
fn the_cache_trusts_only_results_that_verify() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let make = |extra: &[&str]| {
        let mut a = vec!["make", "colon_short.stl", "--out", "c.case", "--json"];
        a.extend_from_slice(extra);
        run(t.path(), &a).ok()
    };
    let first = make(&[]);
    let case = t.path().join("c.case");
    let stages = case.join("stages");
    let msh_sha = file_sha(&stages.join("volume").join("wall.msh"));

    // 1. a truncated record: status says damaged, make recomputes and replaces it
    let rec = stages.join("volume").join("stage.json");
    let text = std::fs::read(&rec).unwrap();
    std::fs::write(&rec, &text[..text.len() / 2]).unwrap();
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "volume")["state"], "damaged", "{st}");
    assert!(stage(&st, "volume")["reasons"]
        .to_string()
        .contains("stage.json"));
    let human = run(t.path(), &["status", "c.case"]).ok().stdout;
    assert!(human.contains("damaged"), "{human}");
    let second = make(&[]);
    assert!(
        second
            .stderr
            .contains("volume: the cached result does not verify"),
        "{}",
        second.stderr
    );
    let doc = second.json();
    assert_eq!(stage(&doc, "volume")["action"], "ran");
    // one thread: gmsh gives the same mesh again, so what reads it is reused
    assert_eq!(file_sha(&stages.join("volume").join("wall.msh")), msh_sha);
    assert_eq!(stage(&doc, "centreline")["action"], "reused", "{doc}");
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    for s in st["stages"].as_array().unwrap() {
        assert_eq!(s["state"], "fresh", "{s}");
    }

    // 2. a deleted output, 3. an output changed in place with its size kept
    std::fs::remove_file(stages.join("thicken").join("wall.bin")).unwrap();
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "thicken")["state"], "damaged");
    assert!(stage(&st, "thicken")["reasons"]
        .to_string()
        .contains("wall.bin"));
    let third = make(&[]);
    assert_eq!(stage(&third.json(), "thicken")["action"], "ran");
    let report = stages.join("centreline").join("centreline.csv");
    let mut bytes = std::fs::read(&report).unwrap();
    let i = bytes.len() / 2;
    bytes[i] = if bytes[i] == b'1' { b'2' } else { b'1' };
    std::fs::write(&report, &bytes).unwrap();
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "centreline")["state"], "damaged");
    assert!(
        stage(&st, "centreline")["reasons"]
            .to_string()
            .contains("SHA-256"),
        "{st}"
    );
    let fourth = make(&[]);
    assert_eq!(stage(&fourth.json(), "centreline")["action"], "ran");
    assert_ne!(std::fs::read(&report).unwrap(), bytes);

    // 4. the bundle is a copy: editing it leaves the cache intact, and make
    // publishes it again
    let vtu = case.join("bundle").join("mesh.vtu");
    let cached_vtu = stages.join("bundle").join("mesh.vtu");
    let good = file_sha(&cached_vtu);
    std::fs::OpenOptions::new()
        .append(true)
        .open(&vtu)
        .and_then(|mut f| std::io::Write::write_all(&mut f, b"edited"))
        .unwrap();
    assert_eq!(file_sha(&cached_vtu), good);
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "bundle")["state"], "stale");
    assert!(stage(&st, "bundle")["reasons"]
        .to_string()
        .contains("mesh.vtu"));
    let fifth = make(&[]);
    assert!(
        fifth.stderr.contains("published it again"),
        "{}",
        fifth.stderr
    );
    assert_eq!(file_sha(&vtu), good);
    // a missing bundle (an interrupted publish) shows and is published again;
    // leftovers of dead runs are removed
    std::fs::rename(case.join("bundle"), case.join(".bundle.old-999999999")).unwrap();
    std::fs::create_dir(case.join(".bundle.tmp-999999999")).unwrap();
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "bundle")["state"], "stale");
    let sixth = make(&[]);
    assert!(
        case.join("bundle").join("case.json").is_file(),
        "{}",
        sixth.stderr
    );
    assert!(!case.join(".bundle.old-999999999").exists());
    assert!(!case.join(".bundle.tmp-999999999").exists());
    run(t.path(), &["check", "c.case"]).ok();
    let _ = first;
}

#[test]
fn run_json_lists_every_stage_and_make_says_which_overrides_it_drops() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    run(
        t.path(),
        &[
            "make",
            "colon_short.stl",
            "--out",
            "c.case",
            "--until",
            "midline",
        ],
    )
    .ok();
    let doc = run(t.path(), &["run", "volume", "c.case", "--json"])
        .ok()
        .json();
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(
        doc["stages"].as_array().unwrap().len(),
        st["stages"].as_array().unwrap().len()
    );
    assert_eq!(stage(&doc, "midline")["action"], "not needed", "{doc}");
    assert_eq!(stage(&doc, "midline")["cached"], true, "{doc}");
    assert_eq!(stage(&doc, "volume")["action"], "ran", "{doc}");
    assert_eq!(stage(&doc, "open")["action"], "reused", "{doc}");
    let human = run(t.path(), &["status", "c.case"]).ok().stdout;
    // columns line up: the state column starts at the same place in every row
    let rows: Vec<&str> = human
        .lines()
        .filter(|l| {
            ["ingest ", "coordinates ", "bundle "]
                .iter()
                .any(|s| l.starts_with(s))
        })
        .collect();
    assert_eq!(rows.len(), 3, "{human}");
    let col = |l: &str| {
        l.find(|c: char| c == ' ')
            .map(|i| i + l[i..].find(|c: char| c != ' ').unwrap())
    };
    assert!(rows.iter().all(|l| col(l) == col(rows[0])), "{human}");
    // a `run --set` override is shown, and a later make says it drops it
    run(
        t.path(),
        &[
            "run",
            "open",
            "c.case",
            "--set",
            "repair.smooth_iterations=3",
        ],
    )
    .ok();
    // (run open brings open and what follows it up to date: the whole chain)
    let human = run(t.path(), &["status", "c.case"]).ok().stdout;
    assert!(
        human.contains("set repair.smooth_iterations = 3"),
        "{human}"
    );
    let m = run(
        t.path(),
        &[
            "make",
            "colon_short.stl",
            "--out",
            "c.case",
            "--until",
            "open",
        ],
    )
    .ok();
    assert!(
        m.stderr
            .contains("drops the saved override(s) repair.smooth_iterations=3"),
        "{}",
        m.stderr
    );
    let human = run(t.path(), &["status", "c.case"]).ok().stdout;
    assert!(!human.contains("set repair.smooth_iterations"), "{human}");
}

#[test]
fn readers_wait_for_a_writer_and_do_not_block_each_other() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    run(t.path(), &["make", "colon_short.stl", "--out", "c.case"]).ok();
    let lock_path = t.path().join("c.case").join(".lock");
    // a second reader holds a shared lock: check still runs at once
    let shared = std::fs::File::open(&lock_path).unwrap();
    shared.lock_shared().unwrap();
    run(t.path(), &["check", "c.case"]).ok();
    drop(shared);
    // a writer holds the exclusive lock: check waits for it, and says so
    let writer = std::fs::OpenOptions::new()
        .write(true)
        .open(&lock_path)
        .unwrap();
    writer.lock().unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_pipeline"))
        .current_dir(t.path())
        .args(["check", "c.case"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let mut child = child;
    assert!(
        child.try_wait().unwrap().is_none(),
        "check did not wait for the writer"
    );
    drop(writer);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("waiting for it to finish before reading"),
        "{err}"
    );
}

/// A case on which no probe fits has no manometry, and so short a
/// centreline is seldom the segment: the probes stage refuses it with a
/// `--set` that places them, which works when pasted.
#[test]
fn a_case_on_which_no_probe_fits_is_refused() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let make = |s0: &str| {
        run(
            t.path(),
            &[
                "make",
                "colon_short.stl",
                "--out",
                "c.case",
                "--until",
                "probes",
                "--set",
                &format!("probes.s0={s0}"),
            ],
        )
    };
    let r = make("500");
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("no probe fits on the"), "{}", r.stderr);
    assert!(r.stderr.contains("probes: failed after"), "{}", r.stderr);
    assert!(r.stderr.contains("`--set probes.s0=0`"), "{}", r.stderr);
    make("0").ok();
}

#[test]
fn parameters_are_checked_before_any_stage_runs() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    for bad in [
        "contact.max_gap=-1",
        "thicken.thickness=1e-9",
        "thicken.thickness=10",
        "probes.n=-1",
        "coordinates.theta_zero=[0, 0, 0]",
    ] {
        let r = run(
            t.path(),
            &["make", "colon_short.stl", "--out", "c.case", "--set", bad],
        );
        assert_eq!(r.code, 2, "{bad}: {}", r.stderr);
        let key = bad.split('=').next().unwrap();
        assert!(
            r.stderr.contains(key) && r.stderr.contains("--set"),
            "{bad}: {}",
            r.stderr
        );
        assert!(
            !r.stderr.contains("[1/"),
            "a stage ran before `{bad}` was refused: {}",
            r.stderr
        );
        assert!(!t.path().join("c.case").exists(), "{bad} left a case");
    }
    // a rejected `run --set` is not saved: the next plain run still works
    run(
        t.path(),
        &[
            "make",
            "colon_short.stl",
            "--out",
            "c.case",
            "--until",
            "repair",
        ],
    )
    .ok();
    let r = run(
        t.path(),
        &[
            "run",
            "repair",
            "c.case",
            "--set",
            "repair.max_hole_edges=1",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    let cfg = std::fs::read_to_string(t.path().join("c.case").join("pipeline.toml")).unwrap();
    assert!(!cfg.contains("max_hole_edges"), "{cfg}");
    run(t.path(), &["run", "repair", "c.case"]).ok();
}

#[test]
fn a_wall_thicker_than_the_tube_is_refused_with_a_fix_that_works() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    // the sample's lumen radius is 2.5 cm
    let r = run(
        t.path(),
        &[
            "make",
            "colon_short.stl",
            "--out",
            "c.case",
            "--set",
            "thicken.thickness=3",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("larger than the tube's radius"),
        "{}",
        r.stderr
    );
    let fix = r
        .stderr
        .split('`')
        .find(|s| s.starts_with("--set thicken.thickness="))
        .unwrap_or_else(|| panic!("no fix in {}", r.stderr))
        .to_string();
    let mut args = vec!["make", "colon_short.stl", "--out", "c.case"];
    args.extend(fix.split(' '));
    let ok = run(t.path(), &args).ok();
    // θ = 0 along the axis (the sample lies along x) is warned about
    let w = run(
        t.path(),
        &[
            "run",
            "centreline",
            "c.case",
            "--set",
            "coordinates.theta_zero=[1, 0, 0.01]",
        ],
    )
    .ok();
    assert!(w.stderr.contains("from the tube's axis"), "{}", w.stderr);
    let _ = ok;
}

#[test]
fn two_clean_runs_give_the_same_mesh_and_its_quality_is_reported() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    // gmsh's mesh (the layered one is checked in
    // `wall_meshes_of_the_samples_are_valid_and_reread_by_gmsh`)
    let gm = ["--set", "volume.mesher=gmsh"];
    let a = run(
        t.path(),
        &[&["make", "colon_short.stl", "--out", "a.case"][..], &gm].concat(),
    )
    .ok();
    run(
        t.path(),
        &[&["make", "colon_short.stl", "--out", "b.case"][..], &gm].concat(),
    )
    .ok();
    // every file of the bundle but its manifest, which records the stages' timings
    let files: Vec<String> = std::fs::read_dir(t.path().join("a.case").join("bundle"))
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|f| f != "case.json")
        .collect();
    assert!(
        files.len() > 10 && files.contains(&"mesh.msh".to_string()),
        "{files:?}"
    );
    for f in &files {
        assert_eq!(
            file_sha(&t.path().join("a.case").join("bundle").join(f)),
            file_sha(&t.path().join("b.case").join("bundle").join(f)),
            "{f} differs between two clean runs"
        );
    }
    let rep = read_report(&t.path().join("a.case"), "volume", "volume_report.json");
    let hist = rep["quality"]["histogram"].as_array().unwrap();
    let total: u64 = hist.iter().map(|b| b[1].as_u64().unwrap()).sum();
    assert_eq!(total, rep["quality"]["tets"].as_u64().unwrap());
    assert!(a.stderr.contains("radius ratio histogram"), "{}", a.stderr);
    // the README sample meshes above the documented floor (gmsh's stronger
    // optimisation mends its one sliver)
    assert!(
        rep["quality"]["min_radius_ratio"].as_f64().unwrap() >= 0.01,
        "{rep}"
    );
    assert!(
        !a.stderr.contains("have radius ratio below the floor"),
        "{}",
        a.stderr
    );
    assert!(
        a.stderr
            .contains("meshed again with gmsh's optimiser at 0.5"),
        "{}",
        a.stderr
    );
    // a floor above the mesh's minimum warns with the cause and a remedy
    let w = run(
        t.path(),
        &[
            "run",
            "volume",
            "a.case",
            "--set",
            "volume.min_radius_ratio=0.6",
        ],
    )
    .ok();
    assert!(
        w.stderr.contains("below the floor 0.6") && w.stderr.contains("--set"),
        "{}",
        w.stderr
    );
}

#[test]
fn solve_checks_its_options_first_and_refuses_unstable_steps() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    run(t.path(), &["make", "colon_short.stl", "--out", "c.case"]).ok();
    let r = run(
        t.path(),
        &["solve", "c.case", "--t-end", "1e300", "--dt", "1e-300"],
    );
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("--max-steps"), "{}", r.stderr);
    std::fs::write(t.path().join("afile"), b"x").unwrap();
    let r = run(
        t.path(),
        &["solve", "c.case", "--t-end", "5", "--results", "afile"],
    );
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("is a file"), "{}", r.stderr);
    let leftovers: Vec<_> = std::fs::read_dir(t.path())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty());
    let r = run(
        t.path(),
        &[
            "solve",
            "c.case",
            "--t-end",
            "100",
            "--dt",
            "10",
            "--output-every",
            "10",
            "--no-frames",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("unstable") && r.stderr.contains("smaller --dt"),
        "{}",
        r.stderr
    );
    let first = run(
        t.path(),
        &["solve", "c.case", "--t-end", "20", "--no-frames"],
    )
    .ok();
    assert!(first.stderr.contains("60 s window"), "{}", first.stderr);
    assert!(!first.stderr.contains("reused"), "{}", first.stderr);
    let again = run(
        t.path(),
        &["solve", "c.case", "--t-end", "20", "--no-frames"],
    )
    .ok();
    assert!(again.stderr.contains("reused"), "{}", again.stderr);
}

/// The end kinds real segmentations have, on small committed surfaces
/// (`tests/data/ends/generate.py`): a blind end, rounded ends, a third
/// opening, and a ring that is no tube.
#[test]
fn every_end_kind_builds_or_is_refused_with_its_reason() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    let data = repo().join("tests").join("data").join("ends");
    let make = |name: &str| {
        let input = data.join(format!("{name}.stl"));
        run(
            t.path(),
            &[
                "make",
                input.to_str().unwrap(),
                "--out",
                &format!("{name}.case"),
            ],
        )
    };
    let ends =
        |name: &str| read_report(&t.path().join(format!("{name}.case")), "open", "ends.json");
    // a blind end (caecum, appendix): the open end passes, the dome is cut
    // open square to the axis past its last ring-shaped section (the tube
    // runs x 0..12, the hemisphere to 13.5: a section 0.8 r wide is 0.6 r
    // past its rim)
    let r = make("blind_end").ok();
    let e = ends("blind_end");
    let kinds = [e["inlet"]["kind"].clone(), e["outlet"]["kind"].clone()];
    assert!(
        kinds.contains(&Value::from("opening")) && kinds.contains(&Value::from("cap")),
        "{e}"
    );
    let cap = if e["inlet"]["kind"] == "cap" {
        &e["inlet"]
    } else {
        &e["outlet"]
    };
    let x = cap["centre"][0].as_f64().unwrap();
    assert!((12.7..=13.0).contains(&x), "cap cut at x = {x}: {e}");
    assert!(
        (cap["normal"][0].as_f64().unwrap().abs() - 1.0).abs() < 1e-3,
        "{e}"
    );
    assert!((cap["radius"].as_f64().unwrap() - 1.2).abs() < 0.1, "{e}");
    run(t.path(), &["check", "blind_end.case"]).ok();
    let _ = r;
    // rounded ends at both ends
    make("domed").ok();
    let e = ends("domed");
    assert_eq!(e["inlet"]["kind"], "cap", "{e}");
    assert_eq!(e["outlet"]["kind"], "cap", "{e}");
    let (a, b) = (
        e["inlet"]["centre"][0].as_f64().unwrap(),
        e["outlet"]["centre"][0].as_f64().unwrap(),
    );
    assert!(a > -1.0 && a < -0.7 && b > 12.7 && b < 13.0, "{e}");
    run(t.path(), &["check", "domed.case"]).ok();
    // the report says how much of the surface the tube keeps: the tube and
    // a zone 0.6 r high of each hemisphere (area 2π r h)
    let kept = e["kept_area_fraction"].as_f64().unwrap();
    let (r, l) = (1.5, 12.0);
    let want = (l + 1.2 * r) / (l + 2.0 * r);
    assert!(
        (kept - want).abs() < 0.03,
        "kept {kept}, want about {want}: {e}"
    );
    // ends cut so deep that most of the surface goes (the medial rule,
    // three radii inside) stop the case, with a `--set` that accepts it
    // when pasted
    let input = data.join("domed.stl");
    let deep_until = |until: &str, extra: &[&str]| {
        let mut args = vec![
            "make",
            input.to_str().unwrap(),
            "--out",
            "deep.case",
            "--until",
            until,
            "--set",
            "open.cap_rule=medial",
            "--set",
            "open.cut_depth=3",
        ];
        args.extend_from_slice(extra);
        run(t.path(), &args)
    };
    let deep = |extra: &[&str]| deep_until("open", extra);
    let r = deep(&[]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    let err = r.stderr.lines().find(|l| l.starts_with("error")).unwrap();
    assert!(err.contains("of the surface's area"), "{err}");
    assert!(err.contains("open.cut_planes"), "{err}");
    let fix = err
        .split('`')
        .find(|p| p.starts_with("--set open.min_kept_area="))
        .unwrap_or_else(|| panic!("no pasteable fix in: {err}"));
    let value = fix.trim_start_matches("--set ");
    deep(&["--set", value]).ok();
    // the length along the axis they remove stops it too, once the
    // lumen's centreline is known, with a `--set` that works when pasted
    let mut longer = vec!["--set", value];
    let r = deep_until("midline", &longer);
    assert_eq!(r.code, 2, "{}", r.stderr);
    let err = r.stderr.lines().find(|l| l.starts_with("error")).unwrap();
    assert!(
        err.contains("of the surface's length along its axis"),
        "{err}"
    );
    let fix = err
        .split('`')
        .find(|p| p.starts_with("--set open.min_kept_length="))
        .unwrap_or_else(|| panic!("no pasteable fix in: {err}"));
    longer.extend(["--set", fix.trim_start_matches("--set ")]);
    deep_until("midline", &longer).ok();
    // three openings: the two farthest apart are the ends, the side one is
    // capped and said
    let r = make("side_opening").ok();
    assert!(r.stderr.contains("were capped"), "{}", r.stderr);
    let e = ends("side_opening");
    assert_eq!(e["capped"].as_array().map(|c| c.len()), Some(1), "{e}");
    let (a, b) = (
        e["inlet"]["centre"][0].as_f64().unwrap(),
        e["outlet"]["centre"][0].as_f64().unwrap(),
    );
    assert!(
        a.min(b).abs() < 0.01 && (a.max(b) - 12.0).abs() < 0.01,
        "{e}"
    );
    run(t.path(), &["check", "side_opening.case"]).ok();
    // a ring is refused, with the reason, before anything is meshed
    let r = make("ring");
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("closed on itself like a ring"),
        "{}",
        r.stderr
    );
    assert!(!r.stderr.contains("volume:"), "{}", r.stderr);
    // a caecum-like pouch, wider than its opening and shorter than three of
    // its radii: the opening stays, the sac is cut open square to the axis
    // near the bottom of its dome (x 3..7: where its section is half as
    // wide as farther up), and the case keeps most of it
    let r = make("pouch").ok();
    assert!(r.stderr.contains("blind pouch"), "{}", r.stderr);
    let e = ends("pouch");
    let cap = if e["inlet"]["kind"] == "pouch" {
        &e["inlet"]
    } else {
        &e["outlet"]
    };
    assert_eq!(cap["kind"], "pouch", "{e}");
    let x = cap["centre"][0].as_f64().unwrap();
    assert!((5.5..6.8).contains(&x), "pouch cut at x = {x}: {e}");
    assert!(e["kept_area_fraction"].as_f64().unwrap() > 0.85, "{e}");
    assert!(
        (cap["normal"][0].as_f64().unwrap().abs() - 1.0).abs() < 1e-3,
        "{e}"
    );
    run(t.path(), &["check", "pouch.case"]).ok();
}

#[test]
fn a_narrow_tube_gets_a_wall_a_third_of_its_radius_unless_one_is_given() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    let input = repo()
        .join("tests")
        .join("data")
        .join("ends")
        .join("narrow.stl");
    let input = input.to_str().unwrap();
    // radius 0.36 cm: the automatic wall is 0.12 cm, not a colon's 0.5
    let r = run(t.path(), &["make", input, "--out", "n.case"]).ok();
    assert!(r.stderr.contains("automatic"), "{}", r.stderr);
    let rep = read_report(&t.path().join("n.case"), "thicken", "thicken_report.json");
    assert_eq!(rep["thickness_source"], "automatic", "{rep}");
    assert!(
        (rep["target_thickness_cm"].as_f64().unwrap() - 0.12).abs() < 1e-9,
        "{rep}"
    );
    run(t.path(), &["check", "n.case"]).ok();
    // a wall given as such is used as given, and refused when it is thicker
    // than the tube's radius (SPEC §6)
    let r = run(
        t.path(),
        &[
            "make",
            input,
            "--out",
            "m.case",
            "--set",
            "thicken.thickness=0.5",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("larger than the tube's radius"),
        "{}",
        r.stderr
    );
}

#[test]
fn surfaces_written_by_vtk9_make_a_case() {
    let t = tempfile::tempdir().unwrap();
    let data = repo().join("tests").join("data").join("vtk9");
    for name in [
        "tube_legacy51_binary.vtk",
        "tube_zlib.vtp",
        "tube_ascii.vtp",
    ] {
        let input = data.join(name);
        let r = run(
            t.path(),
            &[
                "make",
                input.to_str().unwrap(),
                "--out",
                "c.case",
                "--until",
                "open",
                "--json",
            ],
        )
        .ok();
        let doc = r.json();
        assert_eq!(stage(&doc, "open")["action"], "ran", "{name}: {doc}");
        let rep = read_report(&t.path().join("c.case"), "ingest", "ingest_report.json");
        assert!(
            rep.to_string().contains("208") || rep.to_string().contains("384"),
            "{name}: {rep}"
        );
        std::fs::remove_dir_all(t.path().join("c.case")).unwrap();
    }
}

/// `clean --all` deletes the case while it holds the lock; a `make` that was
/// waiting for that lock then finds the case gone and builds it anew.
#[test]
fn a_make_waiting_while_the_case_is_removed_starts_it_anew() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let args = [
        "make",
        "colon_short.stl",
        "--out",
        "c.case",
        "--until",
        "repair",
    ];
    run(t.path(), &args).ok();
    let case = t.path().join("c.case");
    // stand in for `clean --all`: hold the lock, start a make, delete the
    // case under the lock, then release it
    let lock = std::fs::OpenOptions::new()
        .write(true)
        .open(case.join(".lock"))
        .unwrap();
    lock.lock().unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_pipeline"))
        .current_dir(t.path())
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1000));
    std::fs::remove_dir_all(&case).unwrap();
    drop(lock);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("waiting"), "{err}");
    assert!(case.join("pipeline.toml").is_file(), "{err}");
    assert!(
        case.join("stages")
            .join("repair")
            .join("surface.bin")
            .is_file(),
        "{err}"
    );
    // and `clean --all` itself removes the case
    run(t.path(), &["clean", "c.case", "--all"]).ok();
    assert!(!case.exists());
}

/// sha256 of the EP results' files but the frames, the timings of
/// `summary.json` aside, and its cache key (which hashes the bundle's
/// manifest, timings and all).
fn results_digest(res: &Path) -> BTreeMap<String, String> {
    let mut d = dir_digest(
        res,
        &[
            "key",
            "wall_seconds",
            "setup_seconds",
            "steps_per_second",
            "solve_seconds",
            "reaction_seconds",
        ],
    );
    // stage.json: the seal, with the run's time in it
    d.retain(|f, _| !f.starts_with("frames/") && f != "stage.json");
    d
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

/// A coarse colon made for the mechanics tests.
fn coarse_colon(dir: &Path, edge: &str) {
    run(
        dir,
        &[
            "make",
            "--template",
            "colon-healthy",
            "--out",
            "c.case",
            "--set",
            &format!("geometry.edge={edge}"),
            "-q",
        ],
    )
    .ok();
}

/// Columns of a probes.csv: name → values.
fn csv_columns(path: &Path) -> BTreeMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut cols: BTreeMap<String, Vec<f64>> = header.iter().map(|h| (h.clone(), vec![])).collect();
    for l in lines {
        for (h, v) in header.iter().zip(l.split(',')) {
            cols.get_mut(h).unwrap().push(v.parse().unwrap());
        }
    }
    cols
}

/// A real thin wall (the HuBMAP Rectum: two wall surfaces 0.6–0.9 mm apart,
/// cells about 0.5 cm wide) inflated to 1 kPa, by about 2 cm: each cell
/// keeps its volume (J's 1st–99th percentiles inside 0.9–1.1) at the
/// default penalty and not at a third of it, and each load step starts
/// from the secant through the last two, so Newton takes few iterations.
#[test]
fn a_thin_real_wall_inflates_to_1_kpa_with_its_cells_volume_held() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    std::fs::copy(
        repo().join("tests/data/mech/rectum_00080.vtk"),
        t.path().join("rectum.vtk"),
    )
    .unwrap();
    run(t.path(), &["make", "rectum.vtk", "--out", "r.case", "-q"]).ok();
    let solve = |bulk: &str, out: &str| {
        run(
            t.path(),
            &[
                "solve",
                "r.case",
                "--physics",
                "mech",
                "--pressure",
                "1",
                "--no-frames",
                "--bulk",
                bulk,
                "--results",
                out,
            ],
        )
        .ok();
        let s = solve_summary(&t.path().join(out));
        assert_eq!(s["complete"], true, "{s}");
        let j = |k: usize| s["J_percentiles_1_99"][k].as_f64().unwrap();
        (j(0), j(1), s["max_displacement_cm"].as_f64().unwrap(), s)
    };
    let default = gut_solver::mech::problem::DEFAULT_BULK;
    let (j1, j99, u, s) = solve(&default.to_string(), "default");
    assert!(u > 1.5, "a large inflation: max |u| {u} cm");
    assert!(j1 > 0.9 && j99 < 1.1, "J {j1:.3}–{j99:.3}: {s}");
    let newton = s["newton"]["iterations_mean"].as_f64().unwrap();
    assert!(newton < 5.0, "{newton} Newton iterations per load step");
    let (j1, j99, u_third, _) = solve(&(default / 3.0).to_string(), "third");
    assert!(
        j1 < 0.9 || j99 > 1.1,
        "κ = {} μ: J {j1:.3}–{j99:.3}",
        default / 3.0
    );
    // the stiffer penalty does not lock the wall at this scale
    assert!((u - u_third).abs() < 0.02 * u, "max |u| {u_third} → {u} cm");
}

/// Passive inflation of the colon's wall: it moves outwards under the
/// luminal pressure, less when the serosa's springs hold it; the wall stays
/// nearly incompressible; the Lamé reading stays below the applied
/// pressure; a second run is cached; bad options are refused.
#[test]
fn solve_mech_inflates_the_colon_and_its_springs_hold_it() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    coarse_colon(t.path(), "0.8");
    let args = [
        "solve",
        "c.case",
        "--physics",
        "mech",
        "--pressure",
        "0.5",
        "--load-steps",
        "3",
    ];
    run(t.path(), &args).ok();
    let res = t.path().join("c.case/results/mech");
    let s = solve_summary(&res);
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["pressure_reached_kpa"], 0.5);
    let (jmin, jmax) = (
        s["J_range"][0].as_f64().unwrap(),
        s["J_range"][1].as_f64().unwrap(),
    );
    assert!(jmin > 0.85 && jmax < 1.15, "J {jmin}…{jmax}");
    // the bulk of the cells: inside the range, and nearer 1
    let (j01, j99) = (
        s["J_percentiles_1_99"][0].as_f64().unwrap(),
        s["J_percentiles_1_99"][1].as_f64().unwrap(),
    );
    assert!(jmin <= j01 && j01 <= j99 && j99 <= jmax, "{s}");
    assert!(j01 > 0.9 && j99 < 1.1, "J percentiles {j01}…{j99}");
    assert!(s["newton"]["iterations_max"].as_u64().unwrap() <= 10, "{s}");
    // how the preconditioner's values were read: bfloat16 for a supernodal
    // factor that preconditioned well, single precision otherwise
    let values = s["factor_values"].as_str().unwrap_or("");
    assert!(["bfloat16", "single"].contains(&values), "{s}");
    let cols = csv_columns(&res.join("probes.csv"));
    assert_eq!(cols["pressure_kpa"].len(), 3);
    let n = s["probe_s"].as_array().unwrap().len();
    for k in 0..n {
        let ur = *cols[&format!("ur_{k}")].last().unwrap();
        let pi = *cols[&format!("pi_{k}")].last().unwrap();
        assert!(ur > 0.0, "probe {k}: u_r {ur}");
        assert!(pi > 0.0 && pi < 0.5, "probe {k}: p_i {pi}");
    }
    let pvd = std::fs::read_to_string(res.join("mech.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), 4, "{pvd}");
    let mean_ur = |dir: &Path| {
        let c = csv_columns(&dir.join("probes.csv"));
        (0..n)
            .map(|k| *c[&format!("ur_{k}")].last().unwrap())
            .sum::<f64>()
            / n as f64
    };
    let with_springs = mean_ur(&res);
    // cached
    let r = run(t.path(), &args).ok();
    assert!(r.stderr.contains("cached"), "{}", r.stderr);
    // without springs: held by the sliding ends and the rigid-mode removal
    let mut free = args.to_vec();
    free.extend(["--no-springs", "--no-frames", "--results", "free"]);
    run(t.path(), &free).ok();
    let unconfined = mean_ur(&t.path().join("free"));
    assert!(unconfined > with_springs, "{unconfined} vs {with_springs}");
    // the pressure from the bundle's [lumen] when --pressure is not given
    run(
        t.path(),
        &[
            "make",
            "--template",
            "colon-healthy",
            "--out",
            "p.case",
            "--set",
            "geometry.edge=0.8",
            "--set",
            "lumen.pressure=0.5",
            "-q",
        ],
    )
    .ok();
    run(
        t.path(),
        &[
            "solve",
            "p.case",
            "--physics",
            "mech",
            "--load-steps",
            "3",
            "--no-frames",
        ],
    )
    .ok();
    let from_bundle = t.path().join("p.case/results/mech");
    let s = solve_summary(&from_bundle);
    assert_eq!(s["pressure_reached_kpa"], 0.5, "{s}");
    assert_eq!(
        s["options"]["pressure_from"], "parameters.toml [lumen] pressure",
        "{s}"
    );
    let same = mean_ur(&from_bundle);
    assert!(
        (same - with_springs).abs() <= 1e-12 * with_springs.abs(),
        "{same} vs {with_springs}"
    );
    // bad options are bad input
    for (bad, says) in [
        (&["--load-steps", "0"][..], "--load-steps"),
        (&["--stab", "-1"][..], "--stab"),
        (&["--set", "ep.d_s=1"][..], "--set"),
    ] {
        let mut a = args.to_vec();
        a.extend(bad);
        let r = run(t.path(), &a);
        assert_eq!(r.code, 2, "{bad:?}: {}", r.stderr);
        assert!(r.stderr.contains(says), "{bad:?}: {}", r.stderr);
    }
}

/// Electromechanics from an EP checkpoint: where the slow wave has
/// activated the wall (γ > 0) the lumen narrows; the manometry map is
/// drawn; without a checkpoint the EP runs from rest first, and says so.
#[test]
fn a_case_without_probes_solves_and_says_how_to_place_them() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    let r = run(
        t.path(),
        &[
            "make",
            "--template",
            "colon-healthy",
            "--out",
            "c.case",
            "--set",
            "geometry.edge=0.8",
            "--set",
            "probes.n=0",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr.contains("no probes (`probes.n = 0`)"),
        "{}",
        r.stderr
    );
    let b = t.path().join("c.case/bundle");
    let rows = std::fs::read_to_string(b.join("probes.csv")).unwrap();
    assert_eq!(rows.trim(), "id,x,y,z,s");
    let r = run(t.path(), &["check", "c.case"]);
    assert_eq!(
        r.code, 0,
        "a case without probes is a valid bundle: {}",
        r.stderr
    );
    let placing = "pipeline run probes";
    let r = run(
        t.path(),
        &[
            "solve",
            "c.case",
            "--t-end",
            "10",
            "--checkpoint-every",
            "10",
            "--no-frames",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr.contains("the case has no probes") && r.stderr.contains(placing),
        "{}",
        r.stderr
    );
    let ep = t.path().join("c.case/results/ep");
    assert_eq!(solve_summary(&ep)["probes"], 0);
    assert!(!ep.join("us_map.png").exists());
    let r = run(
        t.path(),
        &[
            "solve",
            "c.case",
            "--physics",
            "mech",
            "--pressure",
            "0.5",
            "--load-steps",
            "2",
            "--no-frames",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains(placing), "{}", r.stderr);
    let mech = t.path().join("c.case/results/mech");
    let s = solve_summary(&mech);
    assert_eq!(s["complete"], true, "{s}");
    assert!(s["max_displacement_cm"].as_f64().unwrap() > 0.0, "{s}");
    let cols = csv_columns(&mech.join("probes.csv"));
    assert_eq!(cols.len(), 1, "only the pressure column: {cols:?}");
    assert_eq!(cols["pressure_kpa"].len(), 2);
    let r = run(
        t.path(),
        &[
            "solve",
            "c.case",
            "--physics",
            "em",
            "--from",
            "c.case/results/ep",
            "--t-start",
            "10",
            "--t-end",
            "10.5",
            "--no-frames",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains(placing), "{}", r.stderr);
    let em = t.path().join("c.case/results/em");
    assert_eq!(solve_summary(&em)["complete"], true);
    assert!(!em.join("manometry.png").exists());
    let cols = csv_columns(&em.join("probes.csv"));
    assert_eq!(cols.len(), 1, "only the time column: {cols:?}");
}

#[test]
fn solve_em_contracts_the_wall_where_the_slow_wave_is() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    coarse_colon(t.path(), "0.8");
    run(
        t.path(),
        &[
            "solve",
            "c.case",
            "--t-end",
            "100",
            "--checkpoint-every",
            "50",
            "--no-frames",
            "-q",
        ],
    )
    .ok();
    let cp = t.path().join("c.case/results/ep/checkpoints");
    assert!(cp.join("ep_00000500.bin").is_file() && cp.join("ep_00001000.bin").is_file());
    let args = [
        "solve",
        "c.case",
        "--physics",
        "em",
        "--from",
        "c.case/results/ep",
        "--t-start",
        "100",
        "--t-end",
        "102",
        "--mech-every",
        "2",
        "--output-every",
        "0.2",
        "--frames-every",
        "1",
    ];
    run(t.path(), &args).ok();
    let res = t.path().join("c.case/results/em");
    let s = solve_summary(&res);
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["mechanics_solves"], 10, "{s}");
    let cols = csv_columns(&res.join("probes.csv"));
    let n = s["probe_s"].as_array().unwrap().len();
    // at the end: probes in an active band (u_s above the threshold) have
    // moved inwards more than the resting ones
    let last = |q: &str, k: usize| *cols[&format!("{q}_{k}")].last().unwrap();
    let (mut active, mut rest) = (vec![], vec![]);
    for k in 0..n {
        if last("us", k) > 0.7 {
            active.push(last("ur", k));
        } else if last("us", k) < 0.3 {
            rest.push(last("ur", k));
        }
    }
    assert!(
        !active.is_empty() && !rest.is_empty(),
        "{active:?} {rest:?}"
    );
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&active) < mean(&rest) - 0.01,
        "active {active:?} rest {rest:?}"
    );
    // p ≈ 2μ = 5 kPa at rest (SPEC §4.2), the Lamé p_i a few tenths at most
    let p = s["p_range_by_region_kpa"]["wall"].as_array().unwrap();
    assert!(
        p[0].as_f64().unwrap() > 3.0 && p[1].as_f64().unwrap() < 7.0,
        "{s}"
    );
    let (colours, ink) = png_coverage(&res.join("manometry.png"));
    assert!(colours > 50 && ink > 0.3, "{colours} {ink}");
    let pvd = std::fs::read_to_string(res.join("em.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), 3, "{pvd}");
    // γ at the cells' points: the same run, another key, a displacement
    // within a few per cent of the cells' (the two differ at O(h))
    let mut points = args.to_vec();
    points.extend(["--gamma-at", "points", "--results", "points", "--no-frames"]);
    points.retain(|a| *a != "--frames-every" && *a != "1");
    run(t.path(), &points).ok();
    let sp = solve_summary(&t.path().join("points"));
    assert_eq!(sp["complete"], true, "{sp}");
    assert_eq!(sp["options"]["gamma_at"], "points", "{sp}");
    let key = |d: &Path| -> Value {
        serde_json::from_slice::<Value>(&std::fs::read(d.join("stage.json")).unwrap()).unwrap()
            ["key"]
            .clone()
    };
    assert_ne!(key(&t.path().join("points")), key(&res));
    let (uc, up) = (
        s["max_displacement_cm"].as_f64().unwrap(),
        sp["max_displacement_cm"].as_f64().unwrap(),
    );
    assert!(
        up > 0.0 && (up - uc).abs() < 0.15 * uc,
        "cells {uc}, points {up}"
    );
    // no checkpoint: the EP from rest first, said
    let r = run(
        t.path(),
        &[
            "solve",
            "c.case",
            "--physics",
            "em",
            "--t-start",
            "1",
            "--t-end",
            "1.2",
            "--no-frames",
            "--results",
            "cold",
        ],
    )
    .ok();
    assert!(
        r.stderr.contains("running the EP from rest"),
        "{}",
        r.stderr
    );
    // a checkpoint that is not there is named, with those that are
    let r = run(
        t.path(),
        &[
            "solve",
            "c.case",
            "--physics",
            "em",
            "--from",
            "c.case/results/ep",
            "--t-start",
            "70",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("t = 50, 100 s"), "{}", r.stderr);
}

/// A coarse colon-healthy case (0.6 cm edges) with more `--set` values.
fn make_colon(dir: &Path, out: &str, sets: &[&str]) {
    let mut args = vec!["make", "-q", "--template", "colon-healthy", "--out", out];
    for s in std::iter::once(&"geometry.edge=0.6").chain(sets) {
        args.extend(["--set", s]);
    }
    run(dir, &args).ok();
}

/// `mpirun` for the tests, allowed to run as root (CI runs as root).
fn mpirun(n: usize, py: &str, script: &Path, args: &[&str], dir: &Path) -> Output {
    Command::new("mpirun")
        .args(["-n", &n.to_string(), "--oversubscribe"])
        .arg(py)
        .arg(script)
        .args(args)
        .current_dir(dir)
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .output()
        .expect("run mpirun")
}

/// The exported dolfinx script runs 120 s of EP on a coarse colon on two
/// MPI ranks, and `pipeline compare` finds the same per-probe frequency
/// (within 1 %) and first-wave arrival (within 2 %) as ours on the same
/// bundle; one rank and two give the same results to solver tolerance.
/// dolfinx also reads the HDF5 XDMF files in parallel with every tag.
#[test]
fn the_dolfinx_export_runs_on_two_ranks_and_compares_with_ours() {
    if !gmsh_available() {
        return;
    }
    let Some(py) = consumer_python(
        "PIPELINE_DOLFINX_PYTHON",
        "/usr/bin/python3",
        "dolfinx.fem.petsc, h5py",
    ) else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    let dir = t.path();
    make_colon(dir, "colon.case", &["geometry.length=16", "probes.n=12"]);
    // dolfinx reads the HDF5 XDMF files on two ranks, every tag by name
    let bundle = dir.join("colon.case/bundle");
    let out = mpirun(
        2,
        &py,
        &repo().join("tests/consumers/read_dolfinx.py"),
        &[bundle.to_str().unwrap()],
        dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let d: Value = serde_json::from_str(text.lines().last().unwrap_or("")).unwrap();
    let man: Value =
        serde_json::from_slice(&std::fs::read(bundle.join("case.json")).unwrap()).unwrap();
    assert_eq!(d["xdmf"]["ranks"], 2);
    assert_eq!(d["xdmf"]["cells"], man["counts"]["cells"]);
    assert_eq!(d["xdmf"]["nodes"], man["counts"]["nodes"]);
    for g in man["groups"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|g| g["dim"] == 2)
    {
        assert_eq!(
            d["xdmf"]["tags"]["groups"][g["id"].to_string()],
            g["elements"],
            "{g}"
        );
    }
    // ours, then the export
    run(
        dir,
        &["solve", "-q", "colon.case", "--t-end", "120", "--no-frames"],
    )
    .ok();
    let r = run(dir, &["export", "dolfinx", "colon.case"]).ok();
    assert!(r.stdout.contains("colon.dolfinx"), "{}", r.stdout);
    let ex = dir.join("colon.dolfinx");
    let record: Value =
        serde_json::from_slice(&std::fs::read(ex.join("export.json")).unwrap()).unwrap();
    assert_eq!(record["bundle"], "../colon.case/bundle");
    assert_eq!(record["probe_nodes"].as_array().unwrap().len(), 12);
    let script = ex.join("solve_ep.py");
    for (n, res) in [(2, "results/ep"), (1, "results/ep1")] {
        let out = mpirun(n, &py, &script, &["--t-end", "120", "--out", res], &ex);
        assert!(
            out.status.success(),
            "solve_ep.py on {n} rank(s):\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // frames for ParaView: u_s and u_i every 10 s, written in parallel
    let frames = std::fs::read_to_string(ex.join("results/ep/ep.xdmf")).unwrap();
    assert_eq!(frames.matches("<Time Value").count(), 2 * 12, "{frames}");
    assert!(ex.join("results/ep/ep.h5").exists());
    let cmp = |a: &str, b: &str| -> Value { run(dir, &["compare", a, b, "--json"]).ok().json() };
    let c = cmp("colon.case/results/ep", "colon.dolfinx/results/ep");
    assert_eq!(c["common_output_times"], 120, "{c}");
    let probes = c["probes"].as_array().unwrap();
    assert_eq!(probes.len(), 12);
    for p in probes {
        let waves = &p["waves"];
        assert!(
            waves[0].as_u64().unwrap() >= 10 && waves[0] == waves[1],
            "{p}"
        );
        assert!(p["frequency_rel_diff"].as_f64().unwrap() < 0.01, "{p}");
        assert!(p["first_arrival_rel_diff"].as_f64().unwrap() < 0.02, "{p}");
    }
    assert!(c["cv_rel_diff"].as_f64().unwrap() < 0.01, "{c}");
    // partitioning is harmless: one rank and two agree to solver tolerance
    let c = cmp("colon.dolfinx/results/ep1", "colon.dolfinx/results/ep");
    assert!(c["max_abs_diff_us"].as_f64().unwrap() < 1e-6, "{c}");
    assert!(
        c["max_first_arrival_rel_diff"].as_f64().unwrap() < 1e-6,
        "{c}"
    );
    let s1: Value =
        serde_json::from_slice(&std::fs::read(ex.join("results/ep1/summary.json")).unwrap())
            .unwrap();
    assert_eq!(s1["ranks"], 1);
    // the table for people
    let table = run(
        dir,
        &[
            "compare",
            "colon.case/results/ep",
            "colon.dolfinx/results/ep",
        ],
    )
    .ok();
    assert!(
        table.stdout.contains("largest differences"),
        "{}",
        table.stdout
    );
    // a script the user changed is kept unless --force
    std::fs::write(&script, "# mine\n").unwrap();
    let r = run(dir, &["export", "dolfinx", "colon.case"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("--force"), "{}", r.stderr);
    assert_eq!(std::fs::read_to_string(&script).unwrap(), "# mine\n");
    run(dir, &["export", "dolfinx", "colon.case", "--force"]).ok();
    assert_ne!(std::fs::read_to_string(&script).unwrap(), "# mine\n");
    // compare refuses what is not EP results, naming it
    let r = run(dir, &["compare", "colon.case", "colon.dolfinx/results/ep"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("no summary.json"), "{}", r.stderr);
    // a bundle with inline XDMF arrays cannot be exported: it says how to make one
    make_colon(
        dir,
        "inline.case",
        &["geometry.length=8", "bundle.heavy_data=inline"],
    );
    let r = run(dir, &["export", "dolfinx", "inline.case"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("bundle.heavy_data=hdf5"), "{}", r.stderr);
}

/// The classes of input an unseen body brings (issue: unseen bodies), each
/// on a small fixture of `tests/data/ends`: what the tool does with it.
#[test]
fn unseen_body_classes_build_right_or_stop() {
    let t = tempfile::tempdir().unwrap();
    let data = repo().join("tests").join("data").join("ends");
    let make = |name: &str, until: &str| {
        let input = data.join(name);
        run(
            t.path(),
            &[
                "make",
                input.to_str().unwrap(),
                "--out",
                &format!("{name}.case"),
                "--until",
                until,
            ],
        )
    };
    // an appendix in mm is a plausible caecum in cm by its radius, extent
    // and length; its 1 mm triangles say mm
    let r = make("appendix_mm.stl", "ingest").ok();
    assert!(r.stderr.contains("units inferred as mm"), "{}", r.stderr);
    let rep = read_report(
        &t.path().join("appendix_mm.stl.case"),
        "ingest",
        "ingest_report.json",
    );
    assert_eq!(rep["units"], "mm", "{rep}");
    // OFF, as CGAL writes it: quads fanned, the tube open at both ends
    make("tube.off", "open").ok();
    let rep = read_report(
        &t.path().join("tube.off.case"),
        "ingest",
        "ingest_report.json",
    );
    assert_eq!(rep["format"], "OFF", "{rep}");
    assert_eq!(rep["triangles"], 2 * 30 * 32, "{rep}");
    let e = read_report(&t.path().join("tube.off.case"), "open", "ends.json");
    assert_eq!(e["inlet"]["kind"], "opening", "{e}");
    assert_eq!(e["outlet"]["kind"], "opening", "{e}");
    // an atlas's organ as binary glTF, one named mesh per segment, metres:
    // without a part it stops with the list, and a part pasted from it builds
    let glb = data.join("organ.glb");
    let glb = glb.to_str().unwrap();
    let r = run(
        t.path(),
        &["make", glb, "--out", "organ.case", "--until", "open"],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("`sigmoid`") && r.stderr.contains("`rectum`"),
        "{}",
        r.stderr
    );
    assert!(r.stderr.contains("--part NAME"), "{}", r.stderr);
    let r = run(
        t.path(),
        &[
            "make",
            glb,
            "--out",
            "organ.case",
            "--part",
            "rectum",
            "--until",
            "open",
        ],
    )
    .ok();
    assert!(r.stderr.contains("glTF's unit"), "{}", r.stderr);
    let rep = read_report(&t.path().join("organ.case"), "ingest", "ingest_report.json");
    assert_eq!(rep["format"], "glTF", "{rep}");
    assert_eq!(rep["units"], "m", "{rep}");
    let e = read_report(&t.path().join("organ.case"), "open", "ends.json");
    // the rectum's node places it 5 cm along y; its tube is 1.5 cm in radius
    assert!(
        (e["inlet"]["centre"][1].as_f64().unwrap() - 5.0).abs() < 1e-6,
        "{e}"
    );
    assert!(
        (e["inlet"]["radius"].as_f64().unwrap() - 1.5).abs() < 0.01,
        "{e}"
    );
    let r = run(
        t.path(),
        &["make", glb, "--out", "x.case", "--part", "colon"],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("no part named `colon`"), "{}", r.stderr);
    // a valve's funnel, shorter than it is wide, is refused as no tube
    // (given its units: no unit makes its size a gut's), not built with a
    // centreline a fraction of a radius long
    let valve = data.join("valve.stl");
    let r = run(
        t.path(),
        &[
            "make",
            valve.to_str().unwrap(),
            "--out",
            "valve.case",
            "--units",
            "cm",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("no tube segment"), "{}", r.stderr);
    assert!(!r.stderr.contains("centreline.spacing"), "{}", r.stderr);
    // a capped tube whose end swells into a bulb keeps its bulb: the cap is
    // only what lies past the bulb's last ring-shaped section
    make("bulbous.stl", "midline").ok();
    let m = read_report(
        &t.path().join("bulbous.stl.case"),
        "midline",
        "midline_report.json",
    );
    let kept = m["kept_length_fraction"].as_f64().unwrap();
    assert!(kept > 0.85, "{m}");
    assert!(m["length_cm"].as_f64().unwrap() > 14.0, "{m}");
}

/// An atlas organ's wall given as two separate surfaces, the inner one
/// nested 0.3 cm inside the outer (as the HuBMAP organs are): repair keeps
/// the outer wall, and the wall is built inwards from it at the 0.3 cm the
/// segmentation has, not outwards from the serosa at a colon's 0.5 cm;
/// asked to refuse double walls, the case stops with exit 2.
#[test]
fn a_wall_given_as_two_surfaces_is_built_between_them() {
    let t = tempfile::tempdir().unwrap();
    let input = repo()
        .join("tests")
        .join("data")
        .join("ends")
        .join("nested_walls.stl");
    let input = input.to_str().unwrap();
    let r = run(
        t.path(),
        &["make", input, "--out", "w.case", "--until", "thicken"],
    )
    .ok();
    assert!(
        r.stderr.contains("its inner wall a separate surface"),
        "{}",
        r.stderr
    );
    let w = read_report(&t.path().join("w.case"), "repair", "repair_report.json");
    let gap = w["other_wall"]["wall_gap_cm"].as_f64().unwrap();
    assert!((gap - 0.3).abs() < 0.01, "{w}");
    let e = read_report(&t.path().join("w.case"), "open", "ends.json");
    assert_eq!(e["double_wall"]["kept"], "outer", "{e}");
    assert_eq!(e["double_wall"]["separate"], true, "{e}");
    // the serosa is the outer surface as given (radius 1.5)
    assert!(
        (e["inlet"]["radius"].as_f64().unwrap() - 1.5).abs() < 0.01,
        "{e}"
    );
    let th = read_report(&t.path().join("w.case"), "thicken", "thicken_report.json");
    assert_eq!(th["direction"], "inward", "{th}");
    assert_eq!(th["thickness_source"], "segmentation", "{th}");
    assert!(
        (th["min_thickness_cm"].as_f64().unwrap() - gap).abs() < 0.02,
        "{th}"
    );
    let r = run(
        t.path(),
        &[
            "make",
            input,
            "--out",
            "refused.case",
            "--until",
            "open",
            "--set",
            "open.double_wall=refuse",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("double-walled"), "{}", r.stderr);
}

/// Two loops a segmentation fused where they touch (fixture `fused.stl`:
/// one limb of a U-loop bulges 0.3 cm into the other): repair pulls both
/// sides back, says where and by how much, and the case builds.
#[test]
fn loops_fused_where_they_touch_are_pulled_apart_and_said() {
    let t = tempfile::tempdir().unwrap();
    let input = repo()
        .join("tests")
        .join("data")
        .join("ends")
        .join("fused.stl");
    let r = run(
        t.path(),
        &[
            "make",
            input.to_str().unwrap(),
            "--out",
            "f.case",
            "--until",
            "thicken",
        ],
    )
    .ok();
    assert!(
        r.stderr
            .contains("two parts of the tube passed through each other"),
        "{}",
        r.stderr
    );
    let w = read_report(&t.path().join("f.case"), "repair", "repair_report.json");
    assert_eq!(w["self_intersections"], 0, "{w}");
    let f = &w["fused_separated"];
    assert!(f["crossings"].as_u64().unwrap() > 0, "{w}");
    // the patch is near the first limb's middle, on the side facing the second
    assert!((f["at"][0].as_f64().unwrap() - 5.0).abs() < 1.0, "{w}");
    let moved = f["max_moved_cm"].as_f64().unwrap();
    assert!(moved > 0.1 && moved < 0.25 * 1.5, "{w}");
}

/// One file holding two segments side by side: keeping the larger would
/// model half of the input, so the case stops with exit 2, and the `--set`
/// the message gives builds it when pasted.
#[test]
fn two_segments_in_one_file_stop_and_the_given_set_builds_the_larger() {
    let t = tempfile::tempdir().unwrap();
    let input = repo()
        .join("tests")
        .join("data")
        .join("ends")
        .join("two_segments.stl");
    let input = input.to_str().unwrap();
    let r = run(
        t.path(),
        &["make", input, "--out", "two.case", "--until", "open"],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("2 separate pieces"), "{}", r.stderr);
    let set = r
        .stderr
        .split("--set ")
        .nth(1)
        .and_then(|rest| rest.split('`').next())
        .unwrap_or_else(|| panic!("no --set in {}", r.stderr))
        .to_string();
    assert!(set.starts_with("repair.min_kept_area="), "{set}");
    let r = run(
        t.path(),
        &[
            "make", input, "--out", "two.case", "--until", "open", "--set", &set,
        ],
    )
    .ok();
    let w = read_report(&t.path().join("two.case"), "repair", "repair_report.json");
    assert_eq!(
        w["dropped_components"].as_array().map(|a| a.len()),
        Some(1),
        "{w}"
    );
    assert!(r.stderr.contains("dropped 1 others"), "{}", r.stderr);
}
