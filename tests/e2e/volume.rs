//! The volume stage: the wall meshes of the samples are valid and gmsh reads them back, a missing gmsh is a clear exit 1, and two clean runs give the same mesh.

use super::*;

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
        // and at every probe the path from the lumen to the serosa meets a
        // node per layer
        let layers = rep["layers"].as_u64().unwrap();
        let probes = read_report(&dir, "probes", "probes_report.json");
        let through = probes["through_wall_nodes"].as_array().unwrap();
        assert!(!through.is_empty(), "{shape}: {probes}");
        for n in through {
            assert_eq!(n.as_u64(), Some(layers + 1), "{shape}: {probes}");
        }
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
    // one layer: gmsh's mesh of the surface alone
    let one = run(
        t.path(),
        &[
            &["make", "colon_short.stl", "--out", "one.case"][..],
            &gm,
            &["--set", "volume.layers=1"],
        ]
        .concat(),
    )
    .ok();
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
    // gmsh adds no node inside a wall about as thick as its triangles are
    // wide: the wall's layers are given to it as nodes, so that no cell
    // spans the wall with its four corners on the surface
    assert_eq!(rep["mesher"], "gmsh", "{rep}");
    assert!(rep["interior_nodes"].as_u64().unwrap() > 100, "{rep}");
    assert!(
        rep["surface_corner_fraction"].as_f64().unwrap() < 0.05,
        "{rep}"
    );
    let hist = rep["quality"]["histogram"].as_array().unwrap();
    let total: u64 = hist.iter().map(|b| b[1].as_u64().unwrap()).sum();
    assert_eq!(total, rep["quality"]["tets"].as_u64().unwrap());
    assert!(a.stderr.contains("radius ratio histogram"), "{}", a.stderr);
    // the README sample meshes above the documented floor at once
    assert!(
        rep["quality"]["min_radius_ratio"].as_f64().unwrap() >= 0.01,
        "{rep}"
    );
    assert!(
        !a.stderr.contains("have radius ratio below the floor"),
        "{}",
        a.stderr
    );
    assert!(!a.stderr.contains("meshed again"), "{}", a.stderr);
    // gmsh's mesh of the surface alone spans the wall with every cell, and
    // its one sliver is mended by a stronger optimisation
    let rep1 = read_report(&t.path().join("one.case"), "volume", "volume_report.json");
    assert_eq!(rep1["interior_nodes"], 0, "{rep1}");
    assert_eq!(rep1["surface_corner_fraction"], 1.0, "{rep1}");
    // at the probes: a node inside the wall between the lumen and the
    // serosa with the given layers, none without
    let through = |case: &str| -> Vec<u64> {
        let r = read_report(&t.path().join(case), "probes", "probes_report.json");
        r["through_wall_nodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_u64().expect("a path through the wall at every probe"))
            .collect()
    };
    let (with, without) = (through("a.case"), through("one.case"));
    assert!(!with.is_empty() && with.iter().all(|&n| n >= 3), "{with:?}");
    assert!(without.iter().all(|&n| n == 2), "{without:?}");
    assert!(
        one.stderr
            .contains("meshed again with gmsh's optimiser at 0.5"),
        "{}",
        one.stderr
    );
    assert!(
        rep1["quality"]["min_radius_ratio"].as_f64().unwrap() >= 0.01,
        "{rep1}"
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
