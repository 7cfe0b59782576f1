//! `pipeline check DIR`: validate a case bundle. Every problem is
//! collected (not just the first), each naming the file and what is wrong.
//!
//! Checks: `case.json` against the schema's structure; every listed file
//! present with its size and SHA-256; `mesh.msh` parses, with the node and
//! cell counts of the manifest and every physical group present and
//! non-empty; `mesh.vtu` has every field of the manifest with the right
//! length, no NaN or infinity, fibres of unit length and the (l, c, r)
//! frames orthogonal; the counts declared in `mesh.xdmf`, `mesh.xml` and
//! `probes.csv` agree with the manifest.

use crate::cache;
use crate::steps::bundle::{MANIFEST, SCHEMA_VERSION};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Fibre unit length and frame orthogonality tolerance.
pub const FIBRE_TOL: f64 = 1e-6;

use gut_mesh::case::Group as GroupEntry;
use gut_mesh::manifest::{Body as BodyEntry, Manifest};

/// What `check` found.
#[derive(Debug, Serialize)]
pub struct Report {
    pub bundle: PathBuf,
    pub valid: bool,
    pub problems: Vec<String>,
    /// Short facts about a bundle that parsed: counts, groups, fields.
    pub summary: BTreeMap<String, serde_json::Value>,
}

/// `dir` itself when it holds `case.json`, else `dir/bundle` when that
/// does (a case directory).
pub fn locate(dir: &Path) -> PathBuf {
    if dir.join(MANIFEST).is_file() {
        return dir.to_path_buf();
    }
    let b = dir.join(crate::steps::bundle::DIR);
    if b.join(MANIFEST).is_file() {
        return b;
    }
    dir.to_path_buf()
}

fn is_hex64(s: &str) -> bool {
    s.len() == 64
        && s.bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

pub fn check(dir: &Path) -> Report {
    let bundle = locate(dir);
    let mut problems = Vec::new();
    let mut summary = BTreeMap::new();
    let mp = bundle.join(MANIFEST);
    let done = |problems: Vec<String>, summary| Report {
        bundle: bundle.clone(),
        valid: problems.is_empty(),
        problems,
        summary,
    };
    let bytes = match std::fs::read(&mp) {
        Ok(b) => b,
        Err(e) => {
            problems.push(format!(
                "{}: cannot read the manifest ({e}); is this a case bundle (or a case directory with bundle/)?",
                mp.display()
            ));
            return done(problems, summary);
        }
    };
    let man: Manifest = match serde_json::from_slice(&bytes) {
        Ok(m) => m,
        Err(e) => {
            problems.push(format!("{MANIFEST}: does not follow case.schema.json: {e}"));
            return done(problems, summary);
        }
    };
    check_header(&man, &mut problems);
    check_files(&bundle, &man, &mut problems);
    check_groups(&man, &mut problems);
    check_msh(&bundle, &man, &mut problems);
    for b in &man.bodies {
        check_body(&bundle, b, &mut problems);
    }
    check_vtu(&bundle, &man, &mut problems);
    check_declared_counts(&bundle, &man, &mut problems);
    check_usable(&bundle, &mut problems);
    summary.insert("nodes".into(), man.counts.nodes.into());
    summary.insert("cells".into(), man.counts.cells.into());
    summary.insert("boundary_faces".into(), man.counts.boundary_faces.into());
    summary.insert("probes".into(), man.counts.probes.into());
    summary.insert(
        "groups".into(),
        man.groups
            .iter()
            .map(|g| format!("{} ({})", g.name, g.elements))
            .collect::<Vec<_>>()
            .into(),
    );
    summary.insert("fields".into(), man.fields.len().into());
    summary.insert("files".into(), (man.files.len() + 1).into());
    done(problems, summary)
}

/// The manifest's schema version, units and input digest.
fn check_header(man: &Manifest, problems: &mut Vec<String>) {
    if man.schema_version != SCHEMA_VERSION {
        problems.push(format!(
            "{MANIFEST}: schema_version {} (this tool reads {SCHEMA_VERSION})",
            man.schema_version
        ));
    }
    if (
        man.units.length.as_str(),
        man.units.time.as_str(),
        man.units.stress.as_str(),
    ) != ("cm", "s", "kPa")
    {
        problems.push(format!(
            "{MANIFEST}: units {:?} are not cm, s, kPa",
            man.units
        ));
    }
    if let Some(h) = &man.input.sha256 {
        if !is_hex64(h) {
            problems.push(format!("{MANIFEST}: input.sha256 `{h}` is not a SHA-256"));
        }
    }
}

/// Every listed file inside the bundle, with its size and SHA-256, and the
/// files every bundle holds listed.
fn check_files(bundle: &Path, man: &Manifest, problems: &mut Vec<String>) {
    // files: present, size, hash
    for f in &man.files {
        let p = bundle.join(&f.path);
        if f.path.starts_with('/') || f.path.split('/').any(|c| c == ".." || c.is_empty()) {
            problems.push(format!(
                "{MANIFEST}: file path `{}` leaves the bundle",
                f.path
            ));
            continue;
        }
        match std::fs::metadata(&p) {
            Err(_) => problems.push(format!("{}: missing (listed in {MANIFEST})", f.path)),
            Ok(md) => {
                if md.len() != f.bytes {
                    problems.push(format!(
                        "{}: {} bytes, the manifest says {}",
                        f.path,
                        md.len(),
                        f.bytes
                    ));
                }
                match cache::sha256_file(&p) {
                    Ok(h) if h != f.sha256 => problems.push(format!(
                        "{}: SHA-256 {h} does not match the manifest's {} (changed after it was written)",
                        f.path, f.sha256
                    )),
                    Err(e) => problems.push(format!("{}: cannot hash: {e}", f.path)),
                    _ => {}
                }
            }
        }
    }
    let listed = |name: &str| man.files.iter().any(|f| f.path == name);
    for required in [
        "mesh.msh",
        "mesh.vtu",
        "mesh.xdmf",
        "mesh.xml",
        "probes.csv",
        "centreline.csv",
    ] {
        if !listed(required) {
            problems.push(format!("{MANIFEST}: does not list {required}"));
        }
    }
}

/// The physical groups: none empty, the four boundary groups covered, a
/// volume group, and each dimension's groups partitioning its elements.
fn check_groups(man: &Manifest, problems: &mut Vec<String>) {
    for g in &man.groups {
        if g.elements == 0 {
            problems.push(format!("{MANIFEST}: physical group `{}` is empty", g.name));
        }
    }
    for want in ["lumen", "serosa", "inlet", "outlet"] {
        if !man
            .groups
            .iter()
            .any(|g| g.dim == 2 && g.covers.iter().any(|c| c == want))
        {
            problems.push(format!("{MANIFEST}: no physical group covers the {want}"));
        }
    }
    if !man.groups.iter().any(|g| g.dim == 3) {
        problems.push(format!("{MANIFEST}: no volume group"));
    }
    for (dim, total, what) in [
        (3, man.counts.cells, "cells"),
        (2, man.counts.boundary_faces, "boundary faces"),
    ] {
        let sum: usize = man
            .groups
            .iter()
            .filter(|g| g.dim == dim)
            .map(|g| g.elements)
            .sum();
        if sum != total {
            problems.push(format!(
                "{MANIFEST}: the dimension-{dim} groups hold {sum} elements, not the {total} {what} (they must partition the mesh)"
            ));
        }
    }
}

fn check_msh(bundle: &Path, man: &Manifest, problems: &mut Vec<String>) {
    let Ok(text) = std::fs::read_to_string(bundle.join("mesh.msh")) else {
        return; // reported as missing above
    };
    let m = match gut_mesh::msh::parse(&text) {
        Ok(m) => m,
        Err(e) => {
            problems.push(format!("mesh.msh: {e}"));
            return;
        }
    };
    if m.vertices.len() != man.counts.nodes {
        problems.push(format!(
            "mesh.msh: {} nodes, the manifest says {}",
            m.vertices.len(),
            man.counts.nodes
        ));
    }
    if m.tets.len() != man.counts.cells {
        problems.push(format!(
            "mesh.msh: {} tetrahedra, the manifest says {}",
            m.tets.len(),
            man.counts.cells
        ));
    }
    if m.faces.len() != man.counts.boundary_faces {
        problems.push(format!(
            "mesh.msh: {} boundary triangles, the manifest says {}",
            m.faces.len(),
            man.counts.boundary_faces
        ));
    }
    if m.vertices
        .iter()
        .any(|p| !p.coords.iter().all(|x| x.is_finite()))
    {
        problems.push("mesh.msh: a node coordinate is NaN or infinite".into());
    }
    let q = gut_mesh::msh::quality(&m);
    if q.inverted > 0 {
        problems.push(format!("mesh.msh: {} inverted tetrahedra", q.inverted));
    }
    for g in &man.groups {
        if !m.physical.contains(&(g.dim, g.id, g.name.clone())) {
            problems.push(format!(
                "mesh.msh: physical group `{}` (dim {}, id {}) of the manifest is not defined",
                g.name, g.dim, g.id
            ));
            continue;
        }
        group_count(&m, g, "mesh.msh", problems);
    }
    let untagged = m.face_tags.iter().filter(|t| t.len() != 1).count();
    if untagged > 0 {
        problems.push(format!(
            "mesh.msh: {untagged} boundary triangles are not in exactly one physical surface group"
        ));
    }
    let untagged = m.tet_tag.iter().filter(|&&t| t == 0).count();
    if untagged > 0 {
        problems.push(format!(
            "mesh.msh: {untagged} tetrahedra are in no physical volume group"
        ));
    }
    for (dim, id, name) in &m.physical {
        if !man.groups.iter().any(|g| g.dim == *dim && g.id == *id) {
            problems.push(format!(
                "mesh.msh: physical group `{name}` (dim {dim}, id {id}) is not in the manifest"
            ));
        }
    }
}

/// A physical group of `file` holds as many elements as the manifest says
/// (and some).
fn group_count(m: &gut_mesh::msh::TetMesh, g: &GroupEntry, file: &str, problems: &mut Vec<String>) {
    let n = if g.dim == 2 {
        m.face_tags.iter().filter(|t| t.contains(&g.id)).count()
    } else {
        m.tet_tag.iter().filter(|&&t| t == g.id).count()
    };
    if n == 0 {
        problems.push(format!("{file}: physical group `{}` is empty", g.name));
    } else if n != g.elements {
        problems.push(format!(
            "{file}: physical group `{}` has {n} elements, the manifest says {}",
            g.name, g.elements
        ));
    }
}

/// A second body: its mesh parses with the manifest's counts and groups.
fn check_body(bundle: &Path, b: &BodyEntry, problems: &mut Vec<String>) {
    let file = format!("{}.msh", b.name);
    let Ok(text) = std::fs::read_to_string(bundle.join(&file)) else {
        problems.push(format!(
            "{file}: missing (the manifest lists the body `{}`)",
            b.name
        ));
        return;
    };
    let m = match gut_mesh::msh::parse(&text) {
        Ok(m) => m,
        Err(e) => {
            problems.push(format!("{file}: {e}"));
            return;
        }
    };
    for (what, got, want) in [
        ("nodes", m.vertices.len(), b.counts.nodes),
        ("tetrahedra", m.tets.len(), b.counts.cells),
        ("boundary triangles", m.faces.len(), b.counts.boundary_faces),
    ] {
        if got != want {
            problems.push(format!("{file}: {got} {what}, the manifest says {want}"));
        }
    }
    if gut_mesh::msh::quality(&m).inverted > 0 {
        problems.push(format!("{file}: inverted tetrahedra"));
    }
    for g in &b.groups {
        group_count(&m, g, &file, problems);
    }
}

fn check_vtu(bundle: &Path, man: &Manifest, problems: &mut Vec<String>) {
    use vtkio::model::{DataSet, Piece};
    let p = bundle.join("mesh.vtu");
    if !p.is_file() {
        return;
    }
    let vtk = match vtkio::Vtk::import(&p) {
        Ok(v) => v,
        Err(e) => {
            problems.push(format!("mesh.vtu: cannot be read: {e}"));
            return;
        }
    };
    let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
        problems.push("mesh.vtu: not an unstructured grid".into());
        return;
    };
    let Some(Piece::Inline(piece)) = pieces.into_iter().next() else {
        problems.push("mesh.vtu: no inline piece".into());
        return;
    };
    let np = piece.num_points();
    if np != man.counts.nodes {
        problems.push(format!(
            "mesh.vtu: {np} points, the manifest says {}",
            man.counts.nodes
        ));
    }
    let nc = piece.cells.types.len();
    if nc != man.counts.cells {
        problems.push(format!(
            "mesh.vtu: {nc} cells, the manifest says {}",
            man.counts.cells
        ));
    }
    let point: Vec<_> = piece
        .data
        .point
        .iter()
        .filter_map(gut_mesh::case::vtu_array)
        .collect();
    let cell: Vec<_> = piece
        .data
        .cell
        .iter()
        .filter_map(gut_mesh::case::vtu_array)
        .collect();
    let mut frames: BTreeMap<(&str, String), Vec<f64>> = BTreeMap::new();
    for f in &man.fields {
        let (arrays, count, loc) = if f.location == gut_mesh::case::Location::Point {
            (&point, np, "point")
        } else {
            (&cell, nc, "cell")
        };
        let Some((_, k, v)) = arrays.iter().find(|(n, _, _)| *n == f.name) else {
            problems.push(format!("mesh.vtu: {loc} field `{}` is missing", f.name));
            continue;
        };
        if *k != f.components || v.len() != count * f.components {
            problems.push(format!(
                "mesh.vtu: {loc} field `{}` has {} values of {k} components, expected {count} × {}",
                f.name,
                v.len() / (*k).max(1),
                f.components
            ));
            continue;
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            problems.push(format!(
                "mesh.vtu: {loc} field `{}` is NaN or infinite at {loc} {}",
                f.name,
                i / f.components
            ));
            continue;
        }
        if f.name.starts_with("fibre_") {
            frames.insert((loc, f.name.clone()), v.clone());
        }
    }
    for loc in ["point", "cell"] {
        let get = |n: &str| frames.get(&(loc, n.to_string()));
        for name in ["fibre_l", "fibre_c", "fibre_r", "fibre_d1", "fibre_d2"] {
            if let Some(v) = get(name) {
                if let Some(i) = v.chunks_exact(3).position(|a| {
                    ((a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt() - 1.0).abs() > FIBRE_TOL
                }) {
                    problems.push(format!(
                        "mesh.vtu: {loc} field `{name}` is not unit length at {loc} {i}"
                    ));
                }
            }
        }
        if let (Some(l), Some(c), Some(r)) = (get("fibre_l"), get("fibre_c"), get("fibre_r")) {
            let dot = |a: &[f64], b: &[f64]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
            let bad = l
                .chunks_exact(3)
                .zip(c.chunks_exact(3))
                .zip(r.chunks_exact(3))
                .position(|((l, c), r)| {
                    dot(l, c).abs() > FIBRE_TOL
                        || dot(l, r).abs() > FIBRE_TOL
                        || dot(c, r).abs() > FIBRE_TOL
                });
            if let Some(i) = bad {
                problems.push(format!(
                    "mesh.vtu: the {loc} fibre frame (fibre_l, fibre_c, fibre_r) is not orthogonal at {loc} {i}"
                ));
            }
        }
    }
}

/// The first `attr="N"` after `after` in `text`.
fn declared(text: &str, after: &str, attr: &str) -> Option<usize> {
    let at = text.find(after)?;
    let rest = &text[at..];
    let key = format!("{attr}=\"");
    let s = rest.find(&key)? + key.len();
    rest[s..].split(['"', ' ']).next()?.parse().ok()
}

/// Every `Format="HDF"` data item of the XDMF files the manifest lists
/// names a dataset of its HDF5 file with the declared dimensions, and the
/// floating-point ones are finite.
fn check_hdf_references(bundle: &Path, man: &Manifest, problems: &mut Vec<String>) {
    let mut checked = std::collections::BTreeSet::new();
    for f in man.files.iter().filter(|f| f.path.ends_with(".xdmf")) {
        let Ok(t) = std::fs::read_to_string(bundle.join(&f.path)) else {
            continue;
        };
        for (file, path, dims) in gut_mesh::xdmf::hdf_references(&t) {
            if !checked.insert((file.clone(), path.clone())) {
                continue;
            }
            let h5 = bundle.join(&file);
            if !h5.exists() {
                problems.push(format!("{}: refers to {file}, which is missing", f.path));
                continue;
            }
            match crate::h5::shape(&h5, &path) {
                Ok(shape) if shape != dims => problems.push(format!(
                    "{file}:{path}: shape {shape:?}, {} declares {dims:?}",
                    f.path
                )),
                Err(e) => problems.push(format!("{file}:{path} ({}): {e}", f.path)),
                Ok(_) => {
                    if crate::h5::all_finite(&h5, &path) == Ok(false) {
                        problems.push(format!("{file}:{path}: holds NaN or infinite values"));
                    }
                }
            }
        }
    }
}

fn check_declared_counts(bundle: &Path, man: &Manifest, problems: &mut Vec<String>) {
    let (n, nt) = (man.counts.nodes, man.counts.cells);
    if let Ok(t) = std::fs::read_to_string(bundle.join("mesh.xdmf")) {
        if declared(&t, "<Topology", "NumberOfElements") != Some(nt) {
            problems.push(format!(
                "mesh.xdmf: the topology does not declare {nt} tetrahedra"
            ));
        }
        let bad = t
            .lines()
            .filter(|l| !l.trim_start().starts_with('<'))
            .flat_map(|l| l.split_whitespace())
            .any(|x| x.parse::<f64>().is_ok_and(|v| !v.is_finite()));
        if bad {
            problems.push("mesh.xdmf: holds NaN or infinite values".into());
        }
    }
    check_hdf_references(bundle, man, problems);
    if let Ok(t) = std::fs::read_to_string(bundle.join("mesh.xml")) {
        if declared(&t, "<vertices", "size") != Some(n)
            || declared(&t, "<cells", "size") != Some(nt)
        {
            problems.push(format!(
                "mesh.xml: does not declare {n} vertices and {nt} cells"
            ));
        }
    }
    if let Ok(t) = std::fs::read_to_string(bundle.join("probes.csv")) {
        let rows = t.lines().skip(1).filter(|l| !l.trim().is_empty()).count();
        if rows != man.counts.probes {
            problems.push(format!(
                "probes.csv: {rows} probes, the manifest says {}",
                man.counts.probes
            ));
        }
        // none where some were asked for: no ray found the lumen, which on
        // a good case it does (`probes.n = 0` asks for none)
        let asked = man
            .stages
            .iter()
            .find(|s| s.name == "probes")
            .and_then(|s| s.parameters.get("probes.n"))
            .and_then(|n| n.as_u64())
            .unwrap_or(0);
        if rows == 0 && asked > 0 {
            problems.push(format!(
                "probes.csv: no probes, where {asked} were asked for (`probes.n`): no sensor found the lumen, so the case's geometry is in doubt"
            ));
        }
    }
}

/// A bundle whose files agree can still be no case of a segment: a
/// centreline shorter than the tube's radius is a ring or a stub, not the
/// tube the surface was (the ends removed most of it, or the input was a
/// valve's rim). A bundle without probes is a case when none were asked
/// for (`probes.n = 0`): solve skips its manometry.
fn check_usable(bundle: &Path, problems: &mut Vec<String>) {
    let Ok(text) = std::fs::read_to_string(bundle.join("centreline.csv")) else {
        return;
    };
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let (Some(si), Some(ri)) = (
        head.iter().position(|h| h.trim() == "s"),
        head.iter().position(|h| h.trim() == "radius"),
    ) else {
        return;
    };
    let rows: Vec<(f64, f64)> = lines
        .filter_map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            Some((
                v.get(si)?.trim().parse().ok()?,
                v.get(ri)?.trim().parse().ok()?,
            ))
        })
        .collect();
    if rows.len() < 2 {
        return;
    }
    let length = rows[rows.len() - 1].0 - rows[0].0;
    let mut radii: Vec<f64> = rows.iter().map(|r| r.1).filter(|r| r.is_finite()).collect();
    radii.sort_by(f64::total_cmp);
    let Some(&median) = radii.get(radii.len() / 2) else {
        return;
    };
    if length < median {
        problems.push(format!(
            "centreline.csv: the centreline is {length:.2} cm long, shorter than the tube's median radius {median:.2} cm: not a tube segment (a ring, a valve's rim, or a case whose ends removed most of the surface)"
        ));
    }
}

/// The case mesh of a bundle, as the previews draw it and the solver reads
/// it: `mesh.msh` (nodes, cells, boundary faces and their groups), the
/// fields of `mesh.vtu`, the `boundary` tags of `boundary.vtu`, the group
/// table of `case.json`.
pub fn read_case_mesh(bundle: &Path) -> crate::error::Result<stages::bundle::CaseMesh> {
    use crate::error::Error;
    let man = read_manifest(bundle)?;
    let read = |f: &str| {
        let p = bundle.join(f);
        std::fs::read(&p).map_err(|e| Error::io("cannot read", &p, e))
    };
    let (msh, vtu, facets) = (read("mesh.msh")?, read("mesh.vtu")?, read("boundary.vtu")?);
    stages::bundle::CaseMesh::from_bundle_files(&msh, &vtu, &facets, man.groups)
        .map_err(|e| Error::input(format!("`{}`: {}", bundle.join(e.file).display(), e.why)))
}

/// Centreline points from a bundle's `centreline.csv`.
pub fn read_centreline_csv(
    bundle: &Path,
) -> crate::error::Result<Vec<gut_mesh::surface::Point3<f64>>> {
    use crate::error::Error;
    let p = bundle.join("centreline.csv");
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io("cannot read", &p, e))?;
    text.lines()
        .enumerate()
        .skip(1)
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let v: Vec<f64> = l
                .split(',')
                .take(3)
                .filter_map(|x| x.trim().parse().ok())
                .collect();
            match v.as_slice() {
                [x, y, z] => Ok(gut_mesh::surface::Point3::new(*x, *y, *z)),
                _ => Err(Error::input(format!(
                    "`{}` line {}: expected x,y,z,… numbers",
                    p.display(),
                    i + 1
                ))),
            }
        })
        .collect()
}

/// The second bodies of a bundle (`bodies` in case.json), from their `.msh`.
pub fn read_bodies(bundle: &Path) -> crate::error::Result<Vec<stages::bundle::CaseMesh>> {
    let man = read_manifest(bundle)?;
    man.bodies
        .iter()
        .map(|b| {
            let m = read_msh(&bundle.join(format!("{}.msh", b.name)))?;
            Ok(crate::steps::bundle::body_mesh(&m, &b.name))
        })
        .collect()
}

pub(crate) fn read_manifest(bundle: &Path) -> crate::error::Result<Manifest> {
    use crate::error::Error;
    let p = bundle.join(MANIFEST);
    let bytes = std::fs::read(&p).map_err(|e| Error::io("cannot read", &p, e))?;
    serde_json::from_slice(&bytes).map_err(|e| {
        Error::input(format!(
            "`{}` does not follow case.schema.json: {e}",
            p.display()
        ))
    })
}

fn read_msh(p: &Path) -> crate::error::Result<gut_mesh::msh::TetMesh> {
    use crate::error::Error;
    let text = std::fs::read_to_string(p).map_err(|e| Error::io("cannot read", p, e))?;
    gut_mesh::msh::parse(&text).map_err(|e| Error::input(format!("`{}`: {e}", p.display())))
}
