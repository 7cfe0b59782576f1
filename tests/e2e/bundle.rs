//! The case bundle: every template builds one that `check` and the field's tools (meshio, gmsh, FEniCS, dolfinx, ParaView) accept with the tool's counts and values, `check` catches damage, and the dolfinx export runs on two ranks.

use super::*;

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
        // a template's tube is its lumen: the wall is built outward
        assert_eq!(man["input"]["surface_is"], "lumen", "{name}");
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
        // checked: free its disk before the next template (a CI disk may be small)
        std::fs::remove_dir_all(&dir).unwrap();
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
