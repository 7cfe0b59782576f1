//! The solver stage: electrophysiology against the cable reference, a slow patch, option checks, passive inflation of a template and of a real thin wall, a case without probes, and electromechanics.

use super::*;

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

/// A folder holding the Rectum fixture (`rectum.vtk`) and its case
/// `r.case`, made with the defaults but for its columns, left as wide as
/// the surface's triangles (`volume.max_aspect=0`: 7.7 k cells, where the
/// default narrows them to 91 k, too many for the tests' time).
fn rectum_case() -> tempfile::TempDir {
    let t = tempfile::tempdir().unwrap();
    std::fs::copy(
        repo().join("tests/data/mech/rectum_00080.vtk"),
        t.path().join("rectum.vtk"),
    )
    .unwrap();
    run(
        t.path(),
        &[
            "make",
            "rectum.vtk",
            "--out",
            "r.case",
            "-q",
            "--set",
            "volume.max_aspect=0",
        ],
    )
    .ok();
    t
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
    let t = rectum_case();
    // its two walls: the outer is kept, and the input is read as the serosa
    let man: serde_json::Value =
        serde_json::from_slice(&std::fs::read(t.path().join("r.case/bundle/case.json")).unwrap())
            .unwrap();
    assert_eq!(man["input"]["surface_is"], "serosa", "{man}");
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
    assert_eq!(s["warnings"], serde_json::json!([]), "{s}");
    let (j1, j99, u_third, third) = solve(&(default / 3.0).to_string(), "third");
    assert!(
        j1 < 0.9 || j99 > 1.1,
        "κ = {} μ: J {j1:.3}–{j99:.3}",
        default / 3.0
    );
    // out of the band, the run says so and names the narrower columns that
    // converge it; the case made again as it says keeps J inside
    let w = third["warnings"][0].as_str().unwrap_or_default();
    assert!(w.contains("does not keep its volume"), "{third}");
    let key = "--set volume.max_aspect=";
    let aspect: f64 = w
        .split(key)
        .nth(1)
        .and_then(|v| v.split('`').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no narrower columns advised: {w}"));
    assert!(aspect >= 1.0 && aspect < 6.0, "{w}");
    let set = format!("volume.max_aspect={aspect}");
    run(
        t.path(),
        &["make", "rectum.vtk", "--out", "f.case", "-q", "--set", &set],
    )
    .ok();
    let r = run(
        t.path(),
        &[
            "solve",
            "f.case",
            "--physics",
            "mech",
            "--pressure",
            "1",
            "--no-frames",
            "--bulk",
            &(default / 3.0).to_string(),
            "--results",
            "fine",
        ],
    )
    .ok();
    assert!(
        !r.stderr.contains("does not keep its volume"),
        "{}",
        r.stderr
    );
    let f = solve_summary(&t.path().join("fine"));
    let fj = |k: usize| f["J_percentiles_1_99"][k].as_f64().unwrap();
    assert!(
        fj(0) > 0.9 && fj(1) < 1.1,
        "columns narrowed to {aspect}: {f}"
    );
    // the stiffer penalty does not lock the wall at this scale
    assert!((u - u_third).abs() < 0.02 * u, "max |u| {u_third} → {u} cm");
    // the thinned cells with the median wall's membrane stiffness by
    // default, said in the summary; `--thinned as-built` is a run of its own
    let rep = &s["thinned_cells_membrane"];
    let median = rep["median_cm"].as_f64().unwrap();
    assert!(
        median > 0.03 && median < 0.1,
        "the Rectum's thin wall: {rep}"
    );
    let cells = rep["cells"].as_u64().unwrap();
    assert!(cells < s["cells"].as_u64().unwrap() / 5, "{rep}");
    assert!(rep["max_factor"].as_f64().unwrap() <= 20.0, "{rep}");
    assert!(s["options"].get("thinned").is_none(), "{s}");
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
            "--thinned",
            "as-built",
            "--results",
            "as-built",
        ],
    )
    .ok();
    let b = solve_summary(&t.path().join("as-built"));
    assert!(b["thinned_cells_membrane"].is_null(), "{b}");
    assert_eq!(b["options"]["thinned"], "as-built", "{b}");
    if cells > 0 {
        assert_ne!(b["max_displacement_cm"], s["max_displacement_cm"], "{b}");
    }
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

/// The wall's volumetric energy stops a cell from being crushed: its
/// pressure grows without bound as a cell's volume goes to zero (U(J) =
/// κ/4 (J² − 1 − 2 ln J)), where κ/2 (J − 1)² held it at most at κ and let
/// the most compressed cell of the real rectum at 6 kPa keep 9 % of its
/// volume (and a collapsed lumen's cells invert on a converging load path).
#[test]
fn no_cell_of_a_real_wall_is_crushed_under_a_high_pressure() {
    if !gmsh_available() {
        return;
    }
    let t = rectum_case();
    run(
        t.path(),
        &[
            "solve",
            "r.case",
            "--physics",
            "mech",
            "--pressure",
            "6",
            "--no-frames",
            "--results",
            "high",
        ],
    )
    .ok();
    let s = solve_summary(&t.path().join("high"));
    assert_eq!(s["complete"], true, "{s}");
    let jmin = s["J_range"][0].as_f64().unwrap();
    assert!(
        jmin > 0.25,
        "the most compressed cell keeps {jmin:.3} of its volume: {s}"
    );
}
