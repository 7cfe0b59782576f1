//! bundle: the case bundle of SPEC §3, the directory other tools read.
//! Built in the stage's cache entry (complete or absent, as every stage
//! result), then published as `<case>/bundle/` by [`publish`]. The format
//! is documented in `docs/bundle.md`; `case.json` follows
//! `docs/case.schema.json`, which is copied into every bundle.

use super::read_f64;
use crate::cache::{self, StageRecord};
use crate::case::Case;
use crate::error::{Error, Result};
use crate::stage::{Stage, StageCtx, StageOutput};
use gut_mesh::manifest as mf;
use serde_json::json;
use stages::bundle::{CaseMesh, Field, Location};
use std::path::{Path, PathBuf};

pub struct Bundle;

/// Previews: where in the bundle, and how wide (pixels).
pub const PREVIEW_DIR: &str = "preview";
pub const PREVIEW_WIDTH: usize = 1200;

/// What each preview shows.
pub fn preview_meaning(file: &str) -> &'static str {
    match file {
        "groups.png" => "boundary faces by physical group, outside and cut away",
        "centreline.png" => "the centreline over a translucent lumen, inlet and outlet ends marked",
        "fibres.png" => {
            "fibre directions as short strokes on the serosa: n_l and n_c, then n_d1 and n_d2"
        }
        "s.png" => "arc length s as a colour map, outside and cut away",
        "epsilon_i.png" => "ICC excitability ε_i as a colour map",
        "regions.png" => "boundary faces by the region of their cell, outside and cut away",
        _ => "preview",
    }
}

/// Render every preview of `cm` into `dir` (created); returns (file, meaning).
pub fn render_previews(
    cm: &CaseMesh,
    bodies: &[&CaseMesh],
    centreline: &[gut_mesh::surface::Point3<f64>],
    width: usize,
    dir: &Path,
) -> Result<Vec<(String, String)>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
    let scene = stages::preview::Scene {
        mesh: cm,
        bodies,
        centreline,
        width,
    };
    let mut out = Vec::new();
    for (name, img) in scene.all() {
        // written beside and renamed, so that a reader never sees half a file
        let p = dir.join(name);
        let tmp = format!(".{name}.tmp-{}", std::process::id());
        img.write_png(create(dir, &tmp)?)
            .map_err(|e| Error::writing(&p, &e))?;
        std::fs::rename(dir.join(&tmp), &p).map_err(|e| Error::io("cannot write", &p, e))?;
        out.push((name.to_string(), preview_meaning(name).to_string()));
    }
    Ok(out)
}

pub const SCHEMA_VERSION: u32 = 1;
pub const SCHEMA: &str = include_str!("../../../docs/case.schema.json");
pub const MANIFEST: &str = "case.json";
/// Where a case publishes its bundle.
pub const DIR: &str = "bundle";
/// The stage's name.
pub const STAGE: &str = "bundle";

/// A field of the bundle: name, location, components, meaning, units.
pub type FieldSpec = (&'static str, Location, usize, &'static str, &'static str);

/// The bundle's fields before the material's: the coordinates, fibres,
/// electrophysiology, springs and regions.
const FIELDS_BEFORE_MATERIAL: &[FieldSpec] = &[
    (
        "zeta_z",
        Location::Point,
        1,
        "longitudinal harmonic coordinate: 0 on the inlet, 1 on the outlet",
        "1",
    ),
    (
        "zeta_r",
        Location::Point,
        1,
        "transmural harmonic coordinate: 0 on the lumen, 1 on the serosa",
        "1",
    ),
    (
        "s",
        Location::Point,
        1,
        "arc length along the centreline from the proximal end",
        "cm",
    ),
    (
        "r",
        Location::Point,
        1,
        "distance from the centreline point of the node's cross-section",
        "cm",
    ),
    (
        "theta",
        Location::Point,
        1,
        "azimuth in the centreline's rotation-minimising frame, from coordinates.theta_zero",
        "rad",
    ),
    (
        "fibre_l",
        Location::Point,
        3,
        "longitudinal fibre direction n_l (unit)",
        "1",
    ),
    (
        "fibre_c",
        Location::Point,
        3,
        "circumferential fibre direction n_c (unit)",
        "1",
    ),
    (
        "fibre_r",
        Location::Point,
        3,
        "radial (transmural) direction n_r (unit)",
        "1",
    ),
    (
        "fibre_d1",
        Location::Point,
        3,
        "diagonal collagen family n_d1 = cos θ n_c + sin θ n_l (unit)",
        "1",
    ),
    (
        "fibre_d2",
        Location::Point,
        3,
        "diagonal collagen family n_d2 = cos θ n_c − sin θ n_l (unit)",
        "1",
    ),
    (
        "epsilon_i",
        Location::Point,
        1,
        "ICC excitability ε_i(s)",
        "1",
    ),
    (
        "eta",
        Location::Point,
        1,
        "mesentery Robin spring stiffness on the serosa (0 elsewhere)",
        "kPa/cm",
    ),
    (
        "eta_a",
        Location::Point,
        1,
        "adhesion springs towards u_ref = 0 on the adhesion band's serosa (0 elsewhere)",
        "kPa/cm",
    ),
    (
        "fibre_l",
        Location::Cell,
        3,
        "longitudinal fibre direction per cell",
        "1",
    ),
    (
        "fibre_c",
        Location::Cell,
        3,
        "circumferential fibre direction per cell",
        "1",
    ),
    (
        "fibre_r",
        Location::Cell,
        3,
        "radial direction per cell",
        "1",
    ),
    (
        "fibre_d1",
        Location::Cell,
        3,
        "diagonal family 1 per cell",
        "1",
    ),
    (
        "fibre_d2",
        Location::Cell,
        3,
        "diagonal family 2 per cell",
        "1",
    ),
    (
        "region",
        Location::Cell,
        1,
        "region id: 0 healthy, 1 patch, 2 pre_strangulation, 3 strangulation, 4 adhesion",
        "1",
    ),
];

/// Every field of the bundle, in its order: the fields above, then one per
/// constant of the material record (`gut_mesh::material::Material::FIELDS`).
pub fn fields() -> Vec<FieldSpec> {
    let material = stages::regions::Material::FIELDS
        .iter()
        .map(|f| (f.name, Location::Cell, 1, f.meaning, f.units));
    FIELDS_BEFORE_MATERIAL
        .iter()
        .copied()
        .chain(material)
        .collect()
}

/// Files of a bundle besides `case.json`, with their format.
pub const FILES: &[(&str, &str)] = &[
    (
        "mesh.msh",
        "gmsh 4.1 ASCII: tetrahedra, boundary triangles, physical groups",
    ),
    ("mesh.vtu", "VTK XML unstructured grid with every field"),
    (
        "boundary.vtu",
        "VTK XML unstructured grid: the boundary triangles with their wall surface (`boundary`) and physical group (`group`), Int32",
    ),
    (
        "boundary.vtm",
        "VTK multiblock: one block per surface group, named as the group (files in boundary/)",
    ),
    ("mesh.xml", "legacy DOLFIN XML mesh"),
    (
        "mesh_regions.xml",
        "DOLFIN mesh value collection (dim 3): region id per cell",
    ),
    (
        "mesh_boundaries.xml",
        "DOLFIN mesh value collection (dim 2): lumen/serosa/inlet/outlet tag per boundary facet",
    ),
    (
        "mesh_groups.xml",
        "DOLFIN mesh value collection (dim 2): each boundary facet's physical group, as in mesh.msh",
    ),
    (
        "centreline.vtp",
        "VTK XML polydata: the centreline with s, radius, curvature, torsion, frames",
    ),
    (
        "centreline.csv",
        "x,y,z,s,radius,curvature,torsion,t_x,t_y,t_z,n_x,n_y,n_z",
    ),
    (
        "probes.csv",
        "id,x,y,z,s: manometry sensor positions on the lumen",
    ),
    (
        "parameters.toml",
        "the fully resolved parameters, and the material of each region",
    ),
    ("case.schema.json", "JSON Schema of case.json"),
];

fn all_sections() -> Vec<&'static str> {
    use std::sync::OnceLock;
    static S: OnceLock<Vec<&'static str>> = OnceLock::new();
    S.get_or_init(|| {
        let mut v: Vec<&'static str> = crate::params::defaults()
            .keys()
            .filter_map(|k| k.split('.').next())
            .map(|s| &*Box::leak(s.to_string().into_boxed_str()))
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    })
    .clone()
}

fn read_record(dir: &Path) -> Result<StageRecord> {
    let p = dir.join(cache::RECORD_FILE);
    let bytes = std::fs::read(&p).map_err(|e| Error::io("cannot read", &p, e))?;
    serde_json::from_slice(&bytes)
        .map_err(|e| Error::internal(format!("`{}` is damaged: {e}", p.display())))
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let bytes = std::fs::read(path).map_err(|e| Error::io("cannot read", path, e))?;
    serde_json::from_slice(&bytes)
        .map_err(|e| Error::internal(format!("`{}` is damaged: {e}", path.display())))
}

fn create(dir: &Path, name: &str) -> Result<std::io::BufWriter<std::fs::File>> {
    let p = dir.join(name);
    let f = std::fs::File::create(&p).map_err(|e| Error::io("cannot create", &p, e))?;
    Ok(std::io::BufWriter::new(f))
}

fn written(dir: &Path, name: &str, r: std::io::Result<()>) -> Result<()> {
    r.map_err(|e| Error::io("cannot write", &dir.join(name), e))
}

impl Stage for Bundle {
    fn name(&self) -> &'static str {
        STAGE
    }
    fn version(&self) -> u32 {
        // 6: case.json's input.surface_is
        6
    }
    fn describe(&self) -> &'static str {
        "the case bundle: mesh.msh, mesh.vtu, boundary.vtu, mesh.xdmf + mesh.h5, mesh.xml, centreline, probes, parameters, case.json"
    }
    fn deps(&self) -> &'static [&'static str] {
        &[
            "ingest",
            "repair",
            "open",
            "thicken",
            "volume",
            "centreline",
            "coordinates",
            "probes",
            "fibres",
            "fields",
            "balloon",
        ]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        // parameters.toml holds every resolved parameter
        all_sections()
    }

    fn published_as(&self) -> Option<&'static str> {
        Some(DIR)
    }
    fn publish(&self, case_dir: &Path, entry: &Path) -> Result<PathBuf> {
        publish(case_dir, entry)
    }
    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let (cm, specs) = case_mesh(ctx)?;
        let out = ctx.out;
        let hdf5 = ctx.params.typed.bundle.heavy_data == crate::sections::HeavyData::Hdf5;
        let mut files = write_mesh_files(ctx, &cm, hdf5)?;
        let (bodies_json, bodies) = write_bodies(ctx, hdf5, &mut files)?;
        let curve = ctx.curve()?;
        write_previews_and_copies(ctx, &cm, &bodies, &curve, &mut files)?;
        let fields_rep = read_json(&ctx.path(&super::artifacts::FIELDS_REGIONS_JSON)?)?;
        write_parameters(ctx, &fields_rep)?;
        // the manifest, last: it hashes every other file
        ctx.progress.step("case.json", 5, 6);
        let manifest = manifest(
            self,
            ctx,
            &cm,
            &specs,
            &curve,
            &files,
            bodies_json,
            &fields_rep,
        )?;
        let manifest =
            serde_json::to_value(&manifest).map_err(|e| Error::internal(e.to_string()))?;
        super::write_json(out, MANIFEST, &manifest)?;
        let (n, nt) = (cm.vertices.len(), cm.tets.len());
        let report = json!({
            "nodes": n,
            "cells": nt,
            "groups": cm.groups.iter().map(|g| &g.name).collect::<Vec<_>>(),
            "files": files.len() + 1,
        });
        let notes = vec![format!(
            "{} files; groups: {}",
            files.len() + 1,
            cm.groups
                .iter()
                .map(|g| format!("{} ({})", g.name, g.elements))
                .collect::<Vec<_>>()
                .join(", ")
        )];
        Ok(StageOutput { report, notes })
    }
}

/// The case mesh in bundle order, with every field (in [`fields`] order,
/// which it returns too): the volume mesh and what the coordinates, fibres
/// and fields stages wrote for it.
fn case_mesh(ctx: &StageCtx) -> Result<(CaseMesh, Vec<FieldSpec>)> {
    let m = ctx.volume_mesh()?;
    let (n, nt) = (m.vertices.len(), m.tets.len());
    // coordinates.f64 holds s, r, θ, ζ_z, ζ_r
    let [s, r, theta, zeta_z, zeta_r]: [Vec<f64>; 5] =
        read_f64(&ctx.path(&super::artifacts::COORDINATES)?, n, 5)?
            .try_into()
            .map_err(|_| Error::internal("coordinates.f64 holds five fields"))?;
    let fib_n = read_f64(&ctx.path(&super::artifacts::FIBRES_NODES)?, 3 * n, 5)?;
    let fib_c = read_f64(&ctx.path(&super::artifacts::FIBRES_CELLS)?, 3 * nt, 5)?;
    let fl = read_f64(&ctx.path(&super::artifacts::FIELDS)?, n, 3)?;
    let reg = read_f64(&ctx.path(&super::artifacts::FIELDS_REGIONS)?, nt, 11)?;
    let contact = read_json(&ctx.path(&super::artifacts::FIELDS_CONTACT)?)?;
    let faces_of = |k: &str| -> Vec<usize> {
        contact[k]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|x| x.as_u64())
                    .map(|x| x as usize)
                    .collect()
            })
            .unwrap_or_default()
    };
    let (c1, c2) = (faces_of("contact_1"), faces_of("contact_2"));
    // field data in fields() order
    let mut data: Vec<Vec<f64>> = vec![zeta_z, zeta_r, s, r, theta];
    data.extend(fib_n);
    data.extend(fl);
    data.extend(fib_c);
    data.extend(reg.iter().cloned());
    // regions.f64 holds region, then the material in Material::FIELDS
    // order; fields() lists region, then the same names
    let region: Vec<u32> = reg[0].iter().map(|&x| x as u32).collect();
    let specs = fields();
    if specs.len() != data.len() {
        return Err(Error::internal(format!(
            "the bundle lists {} fields and has data for {}",
            specs.len(),
            data.len()
        )));
    }
    let fields: Vec<Field> = specs
        .iter()
        .zip(data)
        .map(|(&(name, location, components, _, _), data)| Field {
            name: name.into(),
            location,
            components,
            data,
        })
        .collect();
    let cm = CaseMesh::assemble(
        &m,
        &region,
        &stages::regions::NAMES,
        &[("contact_1", &c1), ("contact_2", &c2)],
        fields,
    );
    Ok((cm, specs))
}

/// The mesh in every format of the bundle (gmsh, VTK, XDMF with HDF5 or
/// inline, legacy DOLFIN with its mesh value collections): the list of
/// files written, with what each is.
fn write_mesh_files(ctx: &StageCtx, cm: &CaseMesh, hdf5: bool) -> Result<Vec<(String, String)>> {
    let out = ctx.out;
    ctx.progress.step("mesh.msh", 0, 6);
    written(out, "mesh.msh", cm.write_msh(create(out, "mesh.msh")?))?;
    ctx.progress.step("mesh.vtu", 1, 6);
    cm.write_vtu(create(out, "mesh.vtu")?)
        .map_err(|e| Error::writing(&out.join("mesh.vtu"), &e))?;
    let boundary_files = write_boundary(out, "boundary", &cm)?;
    ctx.progress.step("mesh.xdmf", 2, 6);
    let xdmf_files = write_xdmf_set(out, "mesh", &cm, hdf5)?;
    ctx.progress.step("mesh.xml", 3, 6);
    written(
        out,
        "mesh.xml",
        cm.write_dolfin_mesh(create(out, "mesh.xml")?),
    )?;
    let region_field = cm
        .field("region")
        .map(|f| f.data.clone())
        .unwrap_or_default();
    let cells: Vec<(usize, usize, u32)> = region_field
        .iter()
        .enumerate()
        .map(|(c, &r)| (c, 0, r as u32))
        .collect();
    written(
        out,
        "mesh_regions.xml",
        cm.write_dolfin_mvc("regions", 3, &cells, create(out, "mesh_regions.xml")?),
    )?;
    let fc = cm.face_cells_dolfin();
    let tags = cm.boundary_tags();
    let facets = |pick: &dyn Fn(usize) -> u32| -> Vec<(usize, usize, u32)> {
        fc.iter()
            .enumerate()
            .filter_map(|(f, x)| x.map(|(c, l)| (c, l, pick(f))))
            .filter(|x| x.2 != 0)
            .collect()
    };
    written(
        out,
        "mesh_boundaries.xml",
        cm.write_dolfin_mvc(
            "boundaries",
            2,
            &facets(&|f| tags[f]),
            create(out, "mesh_boundaries.xml")?,
        ),
    )?;
    let groups = cm.group_tags();
    written(
        out,
        "mesh_groups.xml",
        cm.write_dolfin_mvc(
            "groups",
            2,
            &facets(&|f| groups[f]),
            create(out, "mesh_groups.xml")?,
        ),
    )?;
    let mut files: Vec<(String, String)> = FILES
        .iter()
        .map(|(f, d)| (f.to_string(), d.to_string()))
        .collect();
    files.extend(boundary_files);
    files.extend(xdmf_files);
    Ok(files)
}

/// The second bodies (a balloon) in their own files, added to `files`: their
/// manifest entries and meshes.
fn write_bodies(
    ctx: &StageCtx,
    hdf5: bool,
    files: &mut Vec<(String, String)>,
) -> Result<(Vec<mf::Body>, Vec<CaseMesh>)> {
    let out = ctx.out;
    let mut bodies_json = Vec::new();
    let mut bodies = Vec::new();
    let balloon_rep = read_json(&ctx.path(&super::artifacts::BALLOON_REPORT)?)?;
    if balloon_rep["enabled"] == true {
        let p = ctx.path(&super::artifacts::BALLOON_MESH)?;
        let text = std::fs::read_to_string(&p).map_err(|e| Error::io("cannot read", &p, e))?;
        let bm = gut_mesh::msh::parse(&text).map_err(|e| {
            Error::internal(format!("cache artifact `{}` is damaged: {e}", p.display()))
        })?;
        let body = body_mesh(&bm, "balloon");
        let mut body_files = Vec::new();
        for (file, what) in write_body(out, "balloon", &body, hdf5)? {
            body_files.push(file.clone());
            files.push((file, what));
        }
        bodies_json.push(mf::Body {
            name: "balloon".into(),
            counts: mf::BodyCounts {
                nodes: body.vertices.len(),
                cells: body.tets.len(),
                boundary_faces: body.faces.len(),
            },
            groups: body.groups.clone(),
            files: body_files,
            geometry: balloon_rep["geometry"].clone(),
            pressure_kpa: balloon_rep["pressure_kpa"].clone(),
            ramp_s: balloon_rep["ramp_s"].clone(),
        });
        bodies.push(body);
    }
    Ok((bodies_json, bodies))
}

/// The previews, and the centreline and probes copied in, added to `files`.
fn write_previews_and_copies(
    ctx: &StageCtx,
    cm: &CaseMesh,
    bodies: &[CaseMesh],
    curve: &gut_mesh::curve::Curve,
    files: &mut Vec<(String, String)>,
) -> Result<()> {
    let out = ctx.out;
    ctx.progress.step("previews", 4, 6);
    let body_refs: Vec<&CaseMesh> = bodies.iter().collect();
    let previews = render_previews(
        &cm,
        &body_refs,
        &curve.points,
        PREVIEW_WIDTH,
        &out.join(PREVIEW_DIR),
    )?;
    for (f, what) in previews {
        files.push((format!("{PREVIEW_DIR}/{f}"), format!("PNG preview: {what}")));
    }
    for a in [
        super::artifacts::CENTRELINE_VTP,
        super::artifacts::CENTRELINE_CSV,
        super::artifacts::PROBES_CSV,
    ] {
        let from = ctx.path(&a)?;
        std::fs::copy(&from, out.join(a.file)).map_err(|e| Error::io("cannot copy", &from, e))?;
    }
    Ok(())
}

/// `parameters.toml` (every parameter, resolved, and the material of each
/// region present) and `case.schema.json`.
fn write_parameters(ctx: &StageCtx, fields_rep: &serde_json::Value) -> Result<()> {
    let out = ctx.out;
    let mut toml_text = format!(
        "# Fully resolved parameters of this case (units: cm, s, kPa).\n# Written by pipeline {}; `pipeline templates show` explains each key.\n\n{}",
        env!("CARGO_PKG_VERSION"),
        ctx.params.to_toml()
    );
    toml_text
        .push_str("\n# The material of each region present, as written per cell in mesh.vtu.\n");
    for r in fields_rep["regions"].as_array().into_iter().flatten() {
        toml_text.push_str(&format!(
            "\n[regions.{}]\nid = {}\ncells = {}\n",
            r["name"].as_str().unwrap_or("unknown"),
            r["id"],
            r["cells"]
        ));
        if let Some(mt) = r["material"].as_object() {
            for (k, v) in mt {
                toml_text.push_str(&format!("{k} = {v}\n"));
            }
        }
    }
    std::fs::write(out.join("parameters.toml"), toml_text)
        .map_err(|e| Error::io("cannot write", &out.join("parameters.toml"), e))?;
    std::fs::write(out.join("case.schema.json"), SCHEMA)
        .map_err(|e| Error::io("cannot write", &out.join("case.schema.json"), e))?;
    Ok(())
}

/// The manifest (`case.json`) of the bundle written in `ctx.out`: the
/// stages with their keys, every file with its SHA-256, every field, the
/// counts, groups, regions and bodies.
#[allow(clippy::too_many_arguments)]
fn manifest(
    stage: &Bundle,
    ctx: &StageCtx,
    cm: &CaseMesh,
    specs: &[FieldSpec],
    curve: &gut_mesh::curve::Curve,
    files: &[(String, String)],
    bodies_json: Vec<mf::Body>,
    fields_rep: &serde_json::Value,
) -> Result<mf::Manifest> {
    let out = ctx.out;
    let (n, nt) = (cm.vertices.len(), cm.tets.len());
    let ends = ctx.ends()?;
    let mut stages_json = Vec::new();
    let mut input_sha = None;
    for s in stage.deps() {
        let dir = ctx
            .inputs
            .get(s)
            .ok_or_else(|| Error::internal(format!("stage input `{s}` not wired")))?;
        let rec = read_record(dir)?;
        if *s == "ingest" {
            if let Some(h) = rec.parts.inputs.get("input_sha256") {
                input_sha = Some(h.to_string());
            }
        }
        stages_json.push(mf::StageEntry {
            name: s.to_string(),
            version: rec.parts.version,
            key: rec.key.clone(),
            seconds: rec.seconds,
            parameters: serde_json::to_value(&rec.parts.params)
                .map_err(|e| Error::internal(e.to_string()))?,
        });
    }
    let mut files_json = Vec::new();
    for (f, format) in files {
        let p = out.join(f);
        let bytes = std::fs::metadata(&p)
            .map_err(|e| Error::io("cannot read", &p, e))?
            .len();
        files_json.push(mf::FileEntry {
            path: f.clone(),
            bytes,
            sha256: cache::sha256_file(&p)?,
            format: format.clone(),
        });
    }
    let fields_json: Vec<mf::FieldEntry> = specs
        .iter()
        .map(
            |&(name, location, components, meaning, units)| mf::FieldEntry {
                name: name.into(),
                location,
                components,
                meaning: meaning.into(),
                units: units.into(),
            },
        )
        .collect();
    let probes = std::fs::read_to_string(out.join("probes.csv"))
        .map(|t| t.lines().skip(1).filter(|l| !l.trim().is_empty()).count())
        .unwrap_or(0);
    Ok(mf::Manifest {
        schema_version: SCHEMA_VERSION,
        tool: mf::Tool {
            name: "pipeline".into(),
            version: env!("CARGO_PKG_VERSION").into(),
        },
        units: mf::Units {
            length: "cm".into(),
            time: "s".into(),
            stress: "kPa".into(),
        },
        input: mf::Input {
            file: ctx
                .case
                .config
                .input
                .as_ref()
                .and_then(|p| p.file_name())
                .map(|f| f.to_string_lossy().to_string()),
            sha256: input_sha,
            template: ctx.case.config.template.clone(),
            kept: Some(mf::Kept {
                area_fraction: ends.kept_area_fraction,
                length_fraction: ends.kept_length_fraction(curve.length()),
            }),
            surface_is: Some(surface_is(ctx)?.into()),
        },
        counts: mf::Counts {
            nodes: n,
            cells: nt,
            boundary_faces: cm.faces.len(),
            probes,
        },
        ordering: "nodes as listed in every file (mesh.msh node tag = index + 1); cells grouped by region, the same order in every file (mesh.msh tetrahedron tag = index + 1); boundary triangles in mesh.msh after the tetrahedra".into(),
        groups: cm.groups.clone(),
        bodies: bodies_json,
        regions: fields_rep["regions"].as_array().cloned().unwrap_or_default(),
        fields: fields_json,
        files: files_json,
        stages: stages_json,
    })
}

/// Which surface of the wall the input is, from the side thicken built
/// the wall on (`direction` of its report).
fn surface_is(ctx: &StageCtx) -> Result<&'static str> {
    let v: serde_json::Value = ctx.json(&super::artifacts::THICKEN_REPORT)?;
    match v["direction"].as_str() {
        Some("outward") => Ok("lumen"),
        Some("inward") => Ok("serosa"),
        Some("centred") => Ok("mid-wall"),
        other => Err(Error::internal(format!(
            "thicken's report has no wall direction ({other:?}); run `pipeline clean` on the case and retry"
        ))),
    }
}

/// Publish a committed bundle (the stage's cache entry) as `<case>/bundle/`:
/// copies (with the cached files' modification times) into a temporary
/// sibling, then renamed into place. Readers see the old bundle, then none for an
/// instant, then the new one — never a mixture.
pub fn publish(case_dir: &Path, entry: &Path) -> Result<PathBuf> {
    let target = case_dir.join(DIR);
    let pid = std::process::id();
    let tmp = case_dir.join(format!(".bundle.tmp-{pid}"));
    let old = case_dir.join(format!(".bundle.old-{pid}"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| Error::io("cannot create", &tmp, e))?;
    for (rel, from) in cache::files_under(entry)? {
        if rel == cache::RECORD_FILE {
            continue;
        }
        copy_keeping_time(&from, &tmp.join(&rel))?;
    }
    if target.exists() {
        std::fs::rename(&target, &old).map_err(|e| Error::io("cannot replace", &target, e))?;
    }
    std::fs::rename(&tmp, &target).map_err(|e| Error::io("cannot publish", &target, e))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(target)
}

/// Copy a file (creating its folder) and give the copy the original's
/// modification time, so that the copy verifies against the cache record
/// without being hashed. A copy, not a hard link: a user who edits a
/// bundle file must not change the cache under it.
fn copy_keeping_time(from: &Path, to: &Path) -> Result<()> {
    if let Some(parent) = to.parent() {
        std::fs::create_dir_all(parent).map_err(|e| Error::io("cannot create", parent, e))?;
    }
    std::fs::copy(from, to).map_err(|e| Error::io("cannot copy", from, e))?;
    let modified = std::fs::metadata(from)
        .and_then(|m| m.modified())
        .map_err(|e| Error::io("cannot read", from, e))?;
    std::fs::OpenOptions::new()
        .write(true)
        .open(to)
        .and_then(|f| {
            f.set_modified(modified)?;
            f.sync_all()
        })
        .map_err(|e| Error::io("cannot write", to, e))
}

/// A second body's mesh in bundle form: one volume group named `name`,
/// its surfaces as gmsh tagged them.
pub fn body_mesh(m: &gut_mesh::msh::TetMesh, name: &str) -> CaseMesh {
    let mut b = CaseMesh::assemble(m, &vec![0; m.tets.len()], &["healthy"], &[], vec![]);
    for g in &mut b.groups {
        if g.dim == 3 {
            g.name = name.to_string();
            g.covers = vec![];
        }
    }
    b
}

/// `<name>.msh`, `<name>.vtu` and the XDMF set of a second body; returns
/// (file, format).
pub fn write_body(
    out: &Path,
    name: &str,
    b: &CaseMesh,
    hdf5: bool,
) -> Result<Vec<(String, String)>> {
    let msh = format!("{name}.msh");
    written(out, &msh, b.write_msh(create(out, &msh)?))?;
    let vtu = format!("{name}.vtu");
    b.write_vtu(create(out, &vtu)?)
        .map_err(|e| Error::writing(&out.join(&vtu), &e))?;
    let mut files = vec![
        (
            msh,
            format!("gmsh 4.1 ASCII: the {name} (second body) with its physical groups"),
        ),
        (vtu, format!("VTK XML unstructured grid: the {name}")),
    ];
    files.extend(write_xdmf_set(out, name, b, hdf5)?);
    Ok(files)
}

/// `<name>.xdmf`, `<name>_facets.xdmf` and `<name>_tags.xdmf`, each with
/// its arrays in the HDF5 file of the same stem (`hdf5`: dolfinx 0.5 reads
/// an XDMF file's heavy data from `<stem>.h5`, whatever file its data items
/// name) or inline; returns (file, format).
pub fn write_xdmf_set(
    out: &Path,
    name: &str,
    m: &CaseMesh,
    hdf5: bool,
) -> Result<Vec<(String, String)>> {
    use gut_mesh::xdmf::Heavy;
    type Writer =
        fn(&CaseMesh, &mut std::io::BufWriter<std::fs::File>, &mut Heavy) -> std::io::Result<()>;
    let set: [(String, &str, Writer); 3] = [
        (
            name.to_string(),
            "grid `mesh`, the tetrahedra with every field (`region` first)",
            |m, w, h| m.write_xdmf(w, h),
        ),
        (
            format!("{name}_facets"),
            "grid `facets`, the boundary triangles with their wall surface (`boundary`) and physical group (`groups`)",
            |m, w, h| m.write_xdmf_facets(w, h),
        ),
        (
            format!("{name}_tags"),
            "one grid per tag (`regions`, `boundary`, `groups`), for dolfinx's read_meshtags",
            |m, w, h| m.write_xdmf_tags(w, h),
        ),
    ];
    let mut files = Vec::new();
    for (stem, what, write) in set {
        let (x, h5) = (format!("{stem}.xdmf"), format!("{stem}.h5"));
        let mut heavy = if hdf5 {
            Heavy::hdf5(&h5)
        } else {
            Heavy::inline()
        };
        let mut w = create(out, &x)?;
        written(
            out,
            &x,
            write(m, &mut w, &mut heavy).and_then(|_| std::io::Write::flush(&mut w)),
        )?;
        if hdf5 {
            crate::h5::write(&out.join(&h5), heavy.datasets())?;
            let paths: Vec<&str> = heavy.datasets().iter().map(|d| d.path.as_str()).collect();
            files.push((x, format!("XDMF 3, data in {h5}: {what}")));
            files.push((
                h5,
                format!("HDF5: the arrays of {stem}.xdmf ({})", paths.join(", ")),
            ));
        } else {
            files.push((x, format!("XDMF 3, inline XML data: {what}")));
        }
    }
    Ok(files)
}

/// `<name>.vtu` (every boundary triangle, tagged) and `<name>.vtm`, one
/// block per surface group in `<name>/<group>.vtu`; returns (file, format).
pub fn write_boundary(out: &Path, name: &str, m: &CaseMesh) -> Result<Vec<(String, String)>> {
    let vtk_err = |p: &Path, e: vtkio::Error| Error::writing(p, &e);
    let all = out.join(format!("{name}.vtu"));
    m.write_boundary_vtu(None, create(out, &format!("{name}.vtu"))?)
        .map_err(|e| vtk_err(&all, e))?;
    let dir = out.join(name);
    std::fs::create_dir_all(&dir).map_err(|e| Error::io("cannot create", &dir, e))?;
    let vtm = format!("{name}.vtm");
    written(out, &vtm, m.write_boundary_vtm(name, create(out, &vtm)?))?;
    let mut files = Vec::new();
    for (g, faces) in m.surface_blocks() {
        let file = format!("{name}/{}.vtu", g.name);
        m.write_boundary_vtu(Some(&faces), create(out, &file)?)
            .map_err(|e| vtk_err(&out.join(&file), e))?;
        files.push((
            file,
            format!(
                "VTK XML unstructured grid: the faces of group `{}` (a block of {vtm}); point data `node` is the mesh node",
                g.name
            ),
        ));
    }
    Ok(files)
}
