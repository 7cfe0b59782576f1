//! The command line as a user meets it: unknown keys and bad inputs refused with exit 2 and one line each, templates and samples, `clean`, closed and full pipes, JSON reports, and parameters checked before any stage runs.

use super::*;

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
