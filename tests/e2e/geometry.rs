//! The geometry stages on real and synthetic surfaces: ingest, repair, open (every kind of end), thicken, and the unseen-body classes each built right or stopped with a fix that works.

use super::*;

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

/// Mean distance (cm) from the case's centreline points to the reference
/// midline (mm; CSV `x,y,z` or JSON `{"points": [...]}`), clipped to the arc
/// between the midline points nearest the centreline's two ends.
fn midline_distance(case: &Path, reference: &Path) -> f64 {
    midline_distance_of(case, "centreline", reference)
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
