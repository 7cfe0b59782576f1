//! The mesher's failures and fallbacks, records that name their outputs,
//! a mesh that depends on its key alone, and the solver's checks of what
//! it is given (checkpoints, ranges, paths), as a user meets them.

use super::*;

/// The gmsh on PATH, for the fakes that wrap it.
fn real_gmsh() -> String {
    let out = Command::new("sh")
        .args(["-c", "command -v gmsh"])
        .output()
        .unwrap();
    String::from_utf8(out.stdout).unwrap().trim().to_string()
}

/// An executable shell script `name` in `dir` with `body` after `#!/bin/sh`
/// (`REAL` in it is the real gmsh); answers `--version` as gmsh does.
fn fake_gmsh(dir: &Path, name: &str, body: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let p = dir.join(name);
    let text = format!(
        "#!/bin/sh\nif [ \"$1\" = --version ]; then exec {real} --version; fi\n{}\n",
        body.replace("REAL", &real_gmsh()),
        real = real_gmsh()
    );
    std::fs::write(&p, text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    p
}

/// The committed results of a stage in the cache (the `failed` folder and
/// temporary ones are not results).
fn results_of(case: &Path, stage: &str) -> Vec<String> {
    std::fs::read_dir(case.join(".cache").join(stage))
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != "failed" && !n.starts_with('.'))
        .collect()
}

/// When the stronger re-mesh is worse, the first mesh is kept: the stage's
/// `wall.msh` and `wall.geo` are that run's, and the bundle carries the
/// mesh the report describes.
#[test]
fn the_bundle_carries_the_mesh_the_volume_stage_kept_when_the_stronger_remesh_is_worse() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    // the sample's first mesh of its surface alone (`volume.layers=1`) has
    // a sliver below the floor, so the stage
    // meshes again at OptimizeThreshold 0.5; this gmsh makes that second
    // mesh without any optimisation, a worse one with other tetrahedra
    let fake = fake_gmsh(
        t.path(),
        "worse-strong-gmsh",
        "if [ \"$1\" = -3 ] && grep -q 'Mesh.OptimizeThreshold = 0.5;' \"$2\"; then\n  geo=$2; shift 2\n  sed 's/^Mesh.Optimize = 1;/Mesh.Optimize = 0;/' \"$geo\" > unoptimised.geo\n  REAL -3 unoptimised.geo \"$@\"; rc=$?; rm -f unoptimised.geo; exit $rc\nfi\nexec REAL \"$@\"",
    );
    let r = run(
        t.path(),
        &[
            "make",
            "colon_short.stl",
            "--out",
            "c.case",
            "--gmsh",
            fake.to_str().unwrap(),
            "--set",
            "volume.mesher=gmsh",
            "--set",
            "volume.layers=1",
        ],
    )
    .ok();
    assert!(
        !r.stderr.contains("meshed again with gmsh's optimiser"),
        "{}",
        r.stderr
    );
    let case = t.path().join("c.case");
    let rep = read_report(&case, "volume", "volume_report.json");
    assert_eq!(rep["optimize_threshold"], 0.3, "{rep}");
    let tets = rep["quality"]["tets"].as_u64().unwrap() as usize;
    let stage_dir = case.join("stages/volume");
    assert_eq!(msh_of(&stage_dir.join("wall.msh")).tets.len(), tets);
    let bundle = msh_of(&case.join("bundle/mesh.msh"));
    assert_eq!(
        bundle.tets.len(),
        tets,
        "the bundle's mesh is not the reported one"
    );
    // the .geo is the kept run's, and the log is its log
    let geo = std::fs::read_to_string(stage_dir.join("wall.geo")).unwrap();
    assert!(geo.starts_with("// written by pipeline"), "{geo}");
    assert!(geo.contains("Mesh.OptimizeThreshold = 0.3;"), "{geo}");
    let log = std::fs::read_to_string(stage_dir.join("gmsh.log")).unwrap();
    assert!(
        log.contains("wall.hxt.geo") && !log.contains("strong"),
        "{log}"
    );
    // nothing of the rejected run is left
    let mut names: Vec<String> = std::fs::read_dir(&stage_dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "gmsh.log",
            "stage.json",
            "volume_report.json",
            "wall.geo",
            "wall.msh",
            "wall.stl"
        ]
    );
    run(t.path(), &["check", "c.case"]).ok();
}

/// A gmsh that dies (killed, out of memory) is a failure: exit 1, nothing
/// cached, no fallback to another mesher; the next run meshes again.
#[test]
fn a_gmsh_killed_by_a_signal_is_a_failure_not_a_fallback() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let killed = fake_gmsh(
        t.path(),
        "killed-gmsh",
        "if [ \"$1\" = -3 ]; then kill -9 $$; fi\nexec REAL \"$@\"",
    );
    // killed in the stronger re-mesh only, after a first mesh was made (the
    // README sample's mesh of its surface alone, `volume.layers=1`, has a
    // sliver that the re-mesh mends)
    let killed_late = fake_gmsh(
        t.path(),
        "killed-late-gmsh",
        "if [ \"$1\" = -3 ] && grep -q 'Mesh.OptimizeThreshold = 0.5;' \"$2\"; then kill -9 $$; fi\nexec REAL \"$@\"",
    );
    let case = t.path().join("c.case");
    for fake in [&killed, &killed_late] {
        let r = run(
            t.path(),
            &[
                "make",
                "colon_short.stl",
                "--out",
                "c.case",
                "--gmsh",
                fake.to_str().unwrap(),
                "--set",
                "volume.mesher=gmsh",
                "--set",
                "volume.layers=1",
            ],
        );
        assert_eq!(r.code, 1, "{}", r.stderr);
        assert!(
            r.stderr.contains("gmsh was ended by signal 9"),
            "{}",
            r.stderr
        );
        assert!(!r.stderr.contains("delaunay"), "{}", r.stderr);
        let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
        assert_eq!(stage(&st, "thicken")["state"], "fresh");
        assert_eq!(stage(&st, "volume")["state"], "missing", "{st}");
        assert!(results_of(&case, "volume").is_empty());
    }
    // the next run meshes again, with HXT, and the case is whole
    let r = run(
        t.path(),
        &[
            "make",
            "colon_short.stl",
            "--out",
            "c.case",
            "--json",
            "--set",
            "volume.mesher=gmsh",
        ],
    )
    .ok();
    assert_eq!(stage(&r.json(), "volume")["cached"], false);
    assert!(!r.stderr.contains("delaunay"), "{}", r.stderr);
    let rep = read_report(&case, "volume", "volume_report.json");
    assert_eq!(rep["algorithm"], "hxt");
    assert!(case.join("stages/volume/wall.msh").is_file());
}

/// A record never stands without the outputs it must hold: one that does
/// not list `wall.msh` (as a kill once left) is damaged and made again, and
/// a kill between gmsh and the commit leaves nothing that counts as done.
#[test]
fn a_volume_record_without_its_mesh_does_not_verify_and_is_made_again() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    // killed after gmsh, before the commit
    let r = run_in(
        t.path(),
        &["make", "colon_short.stl", "--out", "c.case"],
        &[("PIPELINE_FAILPOINT", "volume")],
    );
    assert_ne!(r.code, 0, "{}", r.stderr);
    let case = t.path().join("c.case");
    assert!(results_of(&case, "volume").is_empty());
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "volume")["state"], "missing");
    run(t.path(), &["make", "colon_short.stl", "--out", "c.case"]).ok();
    // a record sealed without its mesh: removed from disk and from the record
    let key = results_of(&case, "volume").pop().unwrap();
    let entry = case.join(".cache/volume").join(&key);
    std::fs::remove_file(entry.join("wall.msh")).unwrap();
    let rec_path = entry.join("stage.json");
    let mut rec: Value = serde_json::from_slice(&std::fs::read(&rec_path).unwrap()).unwrap();
    rec["outputs"]
        .as_array_mut()
        .unwrap()
        .retain(|o| o["file"] != "wall.msh");
    std::fs::write(&rec_path, serde_json::to_vec_pretty(&rec).unwrap()).unwrap();
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    let v = stage(&st, "volume");
    assert_eq!(v["state"], "damaged", "{v}");
    assert!(
        v["reasons"][0]
            .as_str()
            .unwrap()
            .contains("`wall.msh` is missing"),
        "{v}"
    );
    let r = run(t.path(), &["make", "colon_short.stl", "--out", "c.case"]).ok();
    assert!(r.stderr.contains("does not verify"), "{}", r.stderr);
    assert!(entry.join("wall.msh").is_file());
    let st = run(t.path(), &["status", "c.case", "--json"]).ok().json();
    assert_eq!(stage(&st, "volume")["state"], "fresh");
}

/// The same key gives the same mesh whatever the caller's environment: a
/// HOME whose gmsh options would make second-order elements, a longer
/// PATH, OpenMP and gmsh variables, another case folder's name.
#[test]
fn the_mesh_is_a_function_of_the_key_alone_not_of_the_environment() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let home = t.path().join("home");
    std::fs::create_dir_all(&home).unwrap();
    // what gmsh's GUI writes with "save options as default"
    for f in [".gmsh-options", ".gmshrc"] {
        std::fs::write(
            home.join(f),
            "Mesh.ElementOrder = 2;\nMesh.RandomFactor3D = 1e-3;\n",
        )
        .unwrap();
    }
    let long_bin = t.path().join("a-rather-long-folder-name-on-the-path/bin");
    std::fs::create_dir_all(&long_bin).unwrap();
    let path = format!(
        "{}:{}:{}",
        long_bin.display(),
        "/opt/nothing/here/bin".repeat(20),
        std::env::var("PATH").unwrap_or_default()
    );
    let a = run_in(
        t.path(),
        &["make", "colon_short.stl", "--out", "a.case", "--json"],
        &[
            ("HOME", home.to_str().unwrap()),
            ("GMSH_HOME", home.to_str().unwrap()),
            ("PATH", &path),
            ("OMP_NUM_THREADS", "2"),
            ("MMGT_CLEAR", "0"),
        ],
    )
    .ok();
    let long = "a-case-folder-with-a-much-longer-name-than-the-first.case";
    let b = run(
        t.path(),
        &["make", "colon_short.stl", "--out", long, "--json"],
    )
    .ok();
    assert_eq!(
        stage(&a.json(), "volume")["key"],
        stage(&b.json(), "volume")["key"]
    );
    let msh = |case: &str, f: &str| std::fs::read(t.path().join(case).join(f)).unwrap();
    for f in ["stages/volume/wall.msh", "bundle/mesh.msh"] {
        assert!(msh("a.case", f) == msh(long, f), "{f} differs");
    }
    assert!(
        msh_of(&t.path().join("a.case/stages/volume/wall.msh"))
            .tets
            .len()
            > 1000
    );
}

/// `solve` on a case that a `make` is still building waits for it, as it
/// does for a rebuild, and then solves the new bundle.
#[test]
fn solve_waits_for_a_make_that_is_building_a_new_case() {
    if !gmsh_available() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    let slow = fake_gmsh(
        t.path(),
        "slow-gmsh",
        "if [ \"$1\" = -3 ]; then sleep 3; fi\nexec REAL \"$@\"",
    );
    let mut make = Command::new(env!("CARGO_BIN_EXE_pipeline"))
        .current_dir(t.path())
        .args([
            "make",
            "colon_short.stl",
            "--out",
            "n.case",
            "-q",
            "--gmsh",
            slow.to_str().unwrap(),
        ])
        .spawn()
        .unwrap();
    // its config is written under the lock: the make holds it from then on
    let config = t.path().join("n.case/pipeline.toml");
    let t0 = std::time::Instant::now();
    while !config.exists() && t0.elapsed().as_secs() < 30 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(config.exists(), "make did not start");
    let r = run(
        t.path(),
        &["solve", "n.case", "--t-end", "2", "--no-frames"],
    );
    let made = make.wait().unwrap();
    assert!(made.success());
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr.contains("waiting for it to finish"),
        "{}",
        r.stderr
    );
    assert_eq!(
        solve_summary(&t.path().join("n.case/results/ep"))["complete"],
        true
    );
}

/// Values out of their physical range are refused before anything runs;
/// options a physics does not read are refused, not ignored; a missing
/// `--from` is bad input.
#[test]
fn values_out_of_range_are_refused_before_anything_runs() {
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    for (set, says) in [
        ("centreline.spacing=1e9", "must be between 0.001 and 2"),
        ("excitability.base=-1", "must be above 0"),
        ("lumen.pressure=-5", "must be between 0 and 50"),
        ("lumen.pressure=1e9", "must be between 0 and 50"),
        ("ep.k_s=1e300", "must be above 0 and at most 100"),
    ] {
        let r = run(
            t.path(),
            &["make", "colon_short.stl", "--out", "x.case", "--set", set],
        );
        assert_eq!(r.code, 2, "{set}: {}", r.stderr);
        let key = set.split('=').next().unwrap();
        assert!(
            r.stderr.contains(key) && r.stderr.contains(says),
            "{set}: {}",
            r.stderr
        );
        assert!(!t.path().join("x.case").exists(), "{set}");
    }
    // the solver's own options, checked before the bundle is opened (there
    // is none here)
    for (args, says) in [
        (
            &["--physics", "mech", "--t-end", "-1"][..],
            "--t-end does not apply to --physics mech",
        ),
        (
            &["--physics", "mech", "--pressure", "-50"][..],
            "between 0 and 50",
        ),
        (
            &["--physics", "mech", "--pressure", "1e9"][..],
            "between 0 and 50",
        ),
        (&["--physics", "em", "--pressure", "nan"][..], "--pressure"),
        (
            &["--physics", "ep", "--pressure", "1"][..],
            "--pressure does not apply to --physics ep",
        ),
    ] {
        let mut a = vec!["solve", "nowhere"];
        a.extend(args);
        let r = run(t.path(), &a);
        assert_eq!(r.code, 2, "{args:?}: {}", r.stderr);
        assert!(r.stderr.contains(says), "{args:?}: {}", r.stderr);
    }
}

/// A checkpoint carries a checksum: a flipped bit, a NaN, a missing file
/// are bad input (exit 2), named; the first format is read and said to be
/// unverified; a damaged summary is computed again, like other results.
#[test]
fn damaged_checkpoints_and_results_are_named_or_computed_again() {
    if !gmsh_available() {
        return;
    }
    use sha2::Digest;
    let t = tempfile::tempdir().unwrap();
    copy_sample(t.path(), "colon_short.stl");
    run(
        t.path(),
        &["make", "colon_short.stl", "--out", "c.case", "-q"],
    )
    .ok();
    // the solver's ranges against the bundle
    let r = run(
        t.path(),
        &["solve", "c.case", "--t-end", "1", "--set", "ep.k_s=1e300"],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("ep.k_s"), "{}", r.stderr);
    let r = run(
        t.path(),
        &[
            "solve",
            "c.case",
            "--t-end",
            "3",
            "--from",
            "no/such/checkpoint.bin",
        ],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("does not exist"), "{}", r.stderr);
    let args = [
        "solve",
        "c.case",
        "--t-end",
        "2",
        "--checkpoint-every",
        "1",
        "--no-frames",
    ];
    run(t.path(), &args).ok();
    let cp = t
        .path()
        .join("c.case/results/ep/checkpoints/ep_00000010.bin");
    let good = std::fs::read(&cp).unwrap();
    assert_eq!(&good[..8], b"GUTEPCK2");
    let restart = |file: &Path, results: &str| {
        run(
            t.path(),
            &[
                "solve",
                "c.case",
                "--from",
                file.to_str().unwrap(),
                "--t-end",
                "2",
                "--no-frames",
                "--results",
                results,
            ],
        )
    };
    // one flipped bit in the payload
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x10;
    let f = t.path().join("flipped.bin");
    std::fs::write(&f, &flipped).unwrap();
    let r = restart(&f, "r1");
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("checksum does not match"), "{}", r.stderr);
    assert!(r.stderr.contains("flipped.bin"), "{}", r.stderr);
    // a NaN with a sound checksum: named as such
    let mut nan = good[..good.len() - 32].to_vec();
    nan[32..40].copy_from_slice(&f64::NAN.to_le_bytes());
    let sum = sha2::Sha256::digest(&nan);
    nan.extend_from_slice(&sum);
    let f = t.path().join("nan.bin");
    std::fs::write(&f, &nan).unwrap();
    let r = restart(&f, "r2");
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("NaN in u_s at node 0"), "{}", r.stderr);
    // the first format: read, said to be unverified
    let mut v1 = good[..good.len() - 32].to_vec();
    v1[..8].copy_from_slice(b"GUTEPCK1");
    let f = t.path().join("v1.bin");
    std::fs::write(&f, &v1).unwrap();
    let r = restart(&f, "r3").ok();
    assert!(r.stderr.contains("could not be verified"), "{}", r.stderr);
    // a summary damaged with its size and time kept is computed again
    let summary = t.path().join("c.case/results/ep/summary.json");
    let meta = std::fs::metadata(&summary).unwrap();
    let junk = vec![b'#'; meta.len() as usize];
    std::fs::write(&summary, junk).unwrap();
    std::fs::File::options()
        .write(true)
        .open(&summary)
        .unwrap()
        .set_modified(meta.modified().unwrap())
        .unwrap();
    let r = run(t.path(), &args).ok();
    assert!(r.stderr.contains("do not verify"), "{}", r.stderr);
    assert_eq!(
        solve_summary(&t.path().join("c.case/results/ep"))["complete"],
        true
    );
    // a bundle that is not there says why: never made, or not published
    std::fs::remove_dir_all(t.path().join("c.case/bundle")).unwrap();
    let r = run(t.path(), &["solve", "c.case", "--t-end", "1"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr
            .contains("the last make failed while publishing it"),
        "{}",
        r.stderr
    );
    run(
        t.path(),
        &[
            "make",
            "colon_short.stl",
            "--out",
            "early.case",
            "--until",
            "open",
            "-q",
        ],
    )
    .ok();
    let r = run(t.path(), &["solve", "early.case", "--t-end", "1"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("has no bundle yet"), "{}", r.stderr);
}

/// A lumen with fins whose outlet ring had an ear (a triangle with all
/// three corners on the ring): the offset folded there and the distance
/// method built no valid solid, so the case was refused. The ear flipped,
/// the offset builds the wall, its fins blunted, in layers.
#[test]
fn a_folded_colon_whose_ring_had_an_ear_is_built() {
    let t = tempfile::tempdir().unwrap();
    let src = repo().join("tests/data/fuzz/folded_colon.stl");
    let f = t.path().join("folded_colon.stl");
    std::fs::copy(&src, &f).unwrap();
    let r = run(
        t.path(),
        &[
            "make",
            "folded_colon.stl",
            "--out",
            "f.case",
            "--until",
            "volume",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr.contains("had all three corners on an end ring"),
        "{}",
        r.stderr
    );
    assert!(
        r.stderr
            .contains("moved towards their neighbours to blunt them"),
        "{}",
        r.stderr
    );
    assert!(
        r.stderr.contains("layers of prisms through the wall"),
        "{}",
        r.stderr
    );
}

/// The mutants the last campaign found panicking (a ring left pointing at
/// removed vertices; subnormal coordinates that broke a BVH build) or slow
/// (fins no wall fits, tried at many grids and thicknesses): each is now
/// refused with one line that names the file, or built, and the stage that
/// stopped says so.
#[test]
fn mutants_of_the_campaign_are_refused_or_built_without_a_panic() {
    let t = tempfile::tempdir().unwrap();
    let cases: [(&str, Option<&str>); 8] = [
        (
            "m02755.stl",
            Some("the cuts left no opening where the end ring"),
        ),
        (
            "m03675.stl",
            Some("the cuts left no opening where the end ring"),
        ),
        (
            "m08993.stl",
            Some("the cuts left no opening where the end ring"),
        ),
        ("m05693.vtp", None),
        ("m07560.vtp", None),
        ("m07848.vtp", None),
        (
            "m01769.stl",
            Some("tried walls from 0.300 cm down to 0.108 cm"),
        ),
        (
            "m07640.obj",
            Some("tried walls from 0.310 cm down to 0.112 cm"),
        ),
    ];
    for (name, refusal) in cases {
        let f = t.path().join(name);
        std::fs::copy(repo().join("tests/data/fuzz").join(name), &f).unwrap();
        let out = format!("{name}.case");
        let r = run(
            t.path(),
            &["make", name, "--out", &out, "--until", "thicken"],
        );
        assert!(
            !r.stderr.contains("panicked") && (r.code == 0 || r.code == 2),
            "{name}: exit {}\n{}",
            r.code,
            r.stderr
        );
        match refusal {
            Some(why) => {
                assert_eq!(r.code, 2, "{name}: {}", r.stderr);
                let errors: Vec<&str> = r
                    .stderr
                    .lines()
                    .filter(|l| l.starts_with("error"))
                    .collect();
                assert_eq!(errors.len(), 1, "{name}: {}", r.stderr);
                assert!(errors[0].contains(name), "{}", errors[0]);
                assert!(errors[0].contains(why), "{name}: {}", errors[0]);
                assert!(
                    r.stderr.lines().any(|l| l.contains(": failed after ")),
                    "{name}: the stage that stopped is not named\n{}",
                    r.stderr
                );
            }
            // a surface the fuzzer damaged only in its smallest coordinates
            // may build or be refused; either way its wall, when made, is
            // in the case
            None => {
                if r.code == 0 {
                    let case = t.path().join(&out);
                    assert!(
                        results_of(&case, "thicken").iter().any(|k| case
                            .join(".cache/thicken")
                            .join(k)
                            .join("wall.stl")
                            .is_file()),
                        "{name}: no wall.stl"
                    );
                }
            }
        }
    }
}
