//! The stage cache: a second make recomputes nothing, a changed parameter reruns exactly its stage and what depends on it, an interrupted or killed stage leaves a usable cache, and only results that verify are trusted.

use super::*;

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
    let made = run(
        t.path(),
        &[
            "make",
            "colon_short.stl",
            "--out",
            "c.case",
            "--until",
            "midline",
            "--json",
        ],
    )
    .ok()
    .json();
    assert_eq!(stage(&made, "midline")["action"], "ran", "{made}");
    assert_eq!(stage(&made, "thicken")["action"], "not needed", "{made}");
    assert_eq!(stage(&made, "thicken")["cached"], false, "{made}");
    let doc = run(t.path(), &["run", "volume", "c.case", "--json"])
        .ok()
        .json();
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(
        doc["stages"].as_array().unwrap().len(),
        st["stages"].as_array().unwrap().len()
    );
    // the centreline checks its length against the midline: reused
    assert_eq!(stage(&doc, "midline")["action"], "reused", "{doc}");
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
