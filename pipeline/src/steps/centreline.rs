//! centreline, coordinates, probes, fibres: the wall mesh → the centreline
//! (`centreline.csv`, `centreline.vtp`, `centreline.json`, ζ_z per node in
//! `zeta_z.f64`), every node's centreline coordinates
//! (`coordinates.f64` + `coordinates.json`), and the manometry sensor
//! positions (`probes.csv`), and the fibre directions at nodes and cells
//! (`fibres_nodes.f64`, `fibres_cells.f64`, described by `fibres.json`).
//!
//! `*.f64` files are raw little-endian f64 arrays, one value per mesh node
//! in `wall.msh` node order (several fields: field after field, as listed
//! in the `.json` beside them) — `numpy.fromfile(path, "<f8")` reads them.

use super::{centreline_error, read_f64, write_curve, write_f64, write_json};
use crate::case::Case;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::stage::{Stage, StageCtx, StageOutput};
use gut_fem::P1;
use gut_mesh::msh::TetMesh;
use serde_json::json;
use stages::centreline::{self as cl, CentrelineParams, ProbeParams};

pub struct Centreline;

/// Probes keep this far (cm) from the centreline's ends.
const END_MARGIN: f64 = 0.05;
pub struct Coordinates;
pub struct Probes;

/// The centreline stage's parameters from the case's.
pub fn centreline_params(p: &Params) -> CentrelineParams {
    CentrelineParams {
        spacing: p.typed.centreline.spacing,
        smoothing: p.typed.centreline.smoothing,
        theta_zero: p.typed.coordinates.theta_zero,
        solver: cl::default_solver(),
    }
}

/// The probes' parameters from the case's.
pub fn probe_params(p: &Params) -> ProbeParams {
    p.typed.probes.clone()
}

fn p1_of(m: &TetMesh) -> Result<P1> {
    P1::new(&m.vertices, &m.tets)
        .map_err(|e| Error::internal(format!("the wall mesh cannot be used: {e}")))
}

impl Stage for Centreline {
    fn name(&self) -> &'static str {
        "centreline"
    }
    fn version(&self) -> u32 {
        // 4: a section's centre stays within its reach; the length is
        // checked against the lumen's midline
        4
    }
    fn describe(&self) -> &'static str {
        "the centreline from the longitudinal harmonic field: arc length, radius, curvature, torsion, frames"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["volume", "midline"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        // θ = 0 (the frame's start) is `coordinates.theta_zero`
        vec!["centreline", "coordinates"]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let m = ctx.volume_mesh()?;
        let p1 = p1_of(&m)?;
        let params = centreline_params(ctx.params);
        ctx.progress.step("ζ_z", 0, 2);
        let t0 = std::time::Instant::now();
        let (zeta, stats) =
            cl::longitudinal_field(&m, &p1, ctx.params.typed.centreline.zeta, params.solver)
                .map_err(|e| centreline_error(ctx, e))?;
        let solve_seconds = t0.elapsed().as_secs_f64();
        ctx.progress.step("sections", 1, 2);
        let (curve, rep) =
            cl::centreline(&m, &zeta, &params, stats).map_err(|e| centreline_error(ctx, e))?;
        let midline: cl::Curve = ctx.json(&super::artifacts::MIDLINE_CURVE)?;
        agrees_with_midline(curve.length(), midline.length())?;
        write_f64(ctx.out, "zeta_z.f64", &[&zeta])?;
        write_curve(ctx.out, &curve)?;
        let mut report = serde_json::to_value(&rep).map_err(|e| Error::internal(e.to_string()))?;
        report["zeta_solve_seconds"] = json!(solve_seconds);
        write_json(ctx.out, "centreline_report.json", &report)?;
        let mut notes = Vec::new();
        // θ = 0 is theta_zero projected normal to the inlet's tangent: a
        // direction nearly along the axis leaves little to project
        if let Some(t) = curve.tangent.first() {
            let z = params.theta_zero;
            let zn = (z[0] * z[0] + z[1] * z[1] + z[2] * z[2]).sqrt();
            let tn = t.norm().max(1e-300);
            let cos = (t.x * z[0] + t.y * z[1] + t.z * z[2]) / (zn * tn);
            let angle = cos.abs().clamp(0.0, 1.0).acos().to_degrees();
            if angle < 15.0 {
                notes.push(format!(
                    "warning: `coordinates.theta_zero` = {:?} is only {angle:.1}° from the tube's axis at the inlet ({:.2}, {:.2}, {:.2}), so θ = 0 is poorly defined there; give a direction across the tube (e.g. towards the mesentery)",
                    params.theta_zero, t.x, t.y, t.z
                ));
            }
            report["theta_zero_axis_angle_deg"] = json!(angle);
            write_json(ctx.out, "centreline_report.json", &report)?;
        }
        notes.push(format!(
            "{:.2} cm long, radius {:.2}–{:.2} cm (mean {:.2}), {} sections; ζ_z: {} unknowns, {} CG iterations, {:.2} s",
            rep.length_cm,
            rep.min_radius_cm,
            rep.max_radius_cm,
            rep.mean_radius_cm,
            rep.sections,
            rep.zeta_solve.unknowns,
            rep.zeta_solve.iterations,
            solve_seconds
        ));
        Ok(StageOutput { report, notes })
    }
}

/// The wall's centreline and the lumen's midline are two solves of one
/// axis: on the corpus their lengths agree within 0.77–1.07. Far apart, one
/// of them is wrong (a section's centre once climbed out of a Sigmoid and
/// made its centreline 381 cm long, against a 13.8 cm midline), and a case
/// built on it would look right and be wrong: it stops here instead.
fn agrees_with_midline(centreline: f64, midline: f64) -> Result<()> {
    const BAND: [f64; 2] = [0.5, 2.0];
    let ratio = centreline / midline;
    if midline > 0.0 && !(BAND[0]..=BAND[1]).contains(&ratio) {
        return Err(Error::internal(format!(
            "the wall's centreline is {centreline:.2} cm long and the lumen's midline {midline:.2} cm ({ratio:.2} times): they are two solves of the same axis, so one of them is wrong and the case is not built on it. `--set centreline.zeta=wall` solves the centreline another way; please report this with the input surface"
        )));
    }
    Ok(())
}

impl Stage for Coordinates {
    fn name(&self) -> &'static str {
        "coordinates"
    }
    fn version(&self) -> u32 {
        1
    }
    fn describe(&self) -> &'static str {
        "every node's s (from ζ_z), r, θ, ζ_z and ζ_r"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["volume", "centreline"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["coordinates"]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let m = ctx.volume_mesh()?;
        let curve = ctx.curve()?;
        let n = m.vertices.len();
        let zeta_z = read_f64(&ctx.path(&super::artifacts::CENTRELINE_ZETA)?, n, 1)?.remove(0);
        let p1 = p1_of(&m)?;
        ctx.progress.step("ζ_r", 0, 2);
        let t0 = std::time::Instant::now();
        let (zeta_r, stats) = cl::harmonic(&m, &p1, "lumen", "serosa", cl::default_solver())
            .map_err(|e| centreline_error(ctx, e))?;
        let solve_seconds = t0.elapsed().as_secs_f64();
        ctx.progress.step("s, r, θ", 1, 2);
        let c = cl::coordinates(&m, &curve, &zeta_z, &zeta_r);
        let names = ["s", "r", "theta", "zeta_z", "zeta_r"];
        write_f64(
            ctx.out,
            "coordinates.f64",
            &[&c.s, &c.r, &c.theta, &c.zeta_z, &c.zeta_r],
        )?;
        let range = |v: &[f64]| {
            (
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            )
        };
        let report = json!({
            "nodes": n,
            "fields": names,
            "units": {"s": "cm", "r": "cm", "theta": "rad", "zeta_z": "1", "zeta_r": "1"},
            "s_range": range(&c.s),
            "r_range": range(&c.r),
            "zeta_r_solve": stats,
            "zeta_r_solve_seconds": solve_seconds,
        });
        write_json(ctx.out, "coordinates.json", &report)?;
        let (s0, s1) = range(&c.s);
        let notes = vec![format!(
            "{n} nodes: s {s0:.2}–{s1:.2} cm; ζ_r: {} CG iterations, {:.2} s",
            stats.iterations, solve_seconds
        )];
        Ok(StageOutput { report, notes })
    }
}

impl Stage for Probes {
    fn name(&self) -> &'static str {
        "probes"
    }
    fn version(&self) -> u32 {
        // 3: no probe placed where some were asked for is an error; 4: the
        // nodes through the wall at each probe in the report
        4
    }
    fn describe(&self) -> &'static str {
        "manometry sensor positions on the lumen, evenly spaced along s"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["volume", "centreline"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["probes"]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let m = ctx.volume_mesh()?;
        let curve = ctx.curve()?;
        let p = probe_params(ctx.params);
        let want = p.n;
        let mut notes = Vec::new();
        // as many as fit on the centreline, with a warning for the rest
        // (not on the end rings themselves: a ray there grazes the rim)
        let usable = curve.length() - END_MARGIN;
        let fit = if p.ds > 0.0 && usable >= p.s0 {
            (((usable - p.s0) / p.ds + 1e-9).floor() as usize + 1).min(want)
        } else {
            0
        };
        if fit == 0 && want > 0 {
            return Err(Error::input(format!(
                "{}: no probe fits on the {:.2} cm centreline from s0 = {} cm: a case without manometry sensors, and a centreline this short is seldom the whole segment (see what open removed, in its notes). `--set probes.s0=0` places the first at the inlet",
                ctx.source(),
                curve.length(),
                p.s0
            )));
        }
        if fit < want {
            notes.push(format!(
                "warning: only {fit} of {want} probes fit on the {:.2} cm centreline from s0 = {} cm at ds = {} cm; placed {fit} (set `probes.n`, `probes.ds` or `probes.s0`)",
                curve.length(),
                p.s0,
                p.ds
            ));
        }
        let placed = cl::probes(
            &m,
            &curve,
            &ProbeParams {
                n: fit,
                ..p.clone()
            },
        )
        .map_err(|e| centreline_error(ctx, e))?;
        if !placed.moved.is_empty() {
            notes.push(probe_moves_warning(&placed, fit));
        }
        let probes = &placed.probes;
        if probes.is_empty() && want > 0 {
            return Err(Error::input(format!(
                "{}: no probe could be placed: every ray from the centreline missed its section's lumen, which on a tube it finds; the wall mesh may not be the segment's tube (see the notes of open and thicken). `--set probes.theta=` another azimuth, or `probes.s0`/`probes.ds` other positions, may place them; `--set probes.n=0` builds the case without manometry sensors",
                ctx.source()
            )));
        }
        let path = ctx.out.join("probes.csv");
        let mut text = String::from("id,x,y,z,s\n");
        for q in probes {
            text.push_str(&format!("{},{},{},{},{}\n", q.id, q.x, q.y, q.z, q.s));
        }
        std::fs::write(&path, text).map_err(|e| Error::io("cannot write", &path, e))?;
        let moves: Vec<_> = placed
            .moved
            .iter()
            .map(|mv| {
                json!({"requested": mv.requested, "s_cm": mv.s, "theta_rad": mv.theta,
                       "placed": mv.placed.map(|(s, t)| json!({"s_cm": s, "theta_rad": t}))})
            })
            .collect();
        let through = through_wall_at_probes(&m, &curve, probes);
        let report = json!({"requested": want, "placed": probes.len(), "ds_cm": p.ds, "s0_cm": p.s0,
                            "theta_rad": p.theta, "dropped": placed.dropped(), "moved": moves,
                            "through_wall_nodes": through});
        write_json(ctx.out, "probes_report.json", &report)?;
        if want == 0 {
            notes.push(
                "no probes (`probes.n = 0`): the case has no manometry sensors, and solve skips manometry"
                    .into(),
            );
        } else {
            notes.push(format!(
                "{} probes from s = {} cm, {} cm apart, at θ = {} rad",
                probes.len(),
                p.s0,
                p.ds,
                p.theta
            ));
            let mut n: Vec<usize> = through.iter().flatten().copied().collect();
            n.sort_unstable();
            if let (Some(lo), Some(hi)) = (n.first(), n.last()) {
                notes.push(format!(
                    "through the wall at the probes: {lo}–{hi} nodes from the lumen to the serosa (median {}){}",
                    n[n.len() / 2],
                    if n.len() < through.len() {
                        format!("; no path through at {} of them", through.len() - n.len())
                    } else {
                        String::new()
                    }
                ));
            }
        }
        Ok(StageOutput { report, notes })
    }
}

/// The nodes through the wall at each probe (`stages::layers::
/// through_wall_nodes` from the lumen node nearest it, along the lumen's
/// normal there, turned into the wall: away from the centreline; None
/// where the path found no way to the serosa).
fn through_wall_at_probes(
    m: &gut_mesh::msh::TetMesh,
    curve: &gut_mesh::curve::Curve,
    probes: &[cl::Probe],
) -> Vec<Option<usize>> {
    let on = |name: &str| {
        let mut on = vec![false; m.vertices.len()];
        for v in m.group_nodes(name) {
            on[v as usize] = true;
        }
        on
    };
    let (lumen, serosa) = (on("lumen"), on("serosa"));
    let neighbours = stages::layers::node_neighbours(m.vertices.len(), &m.tets);
    probes
        .iter()
        .map(|q| {
            let at = gut_mesh::surface::Point3::new(q.x, q.y, q.z);
            let start = (0..m.vertices.len())
                .filter(|&v| lumen[v])
                .min_by(|&a, &b| {
                    (m.vertices[a] - at)
                        .norm()
                        .total_cmp(&(m.vertices[b] - at).norm())
                })?;
            let lumen_tag = m.surface_tag("lumen")?;
            let mut dir = m
                .faces
                .iter()
                .zip(&m.face_tags)
                .filter(|(f, tags)| f.contains(&(start as u32)) && tags.contains(&lumen_tag))
                .map(|(f, _)| {
                    let [a, b, c] = f.map(|v| m.vertices[v as usize]);
                    (b - a).cross(&(c - a))
                })
                .fold(gut_mesh::surface::Vector3::zeros(), |acc, n| acc + n);
            if dir.dot(&(m.vertices[start] - curve.frame_at(q.s).0)) < 0.0 {
                dir = -dir;
            }
            if !(dir.norm() > 0.0) {
                return None;
            }
            stages::layers::through_wall_nodes(
                &m.vertices,
                &neighbours,
                &lumen,
                &serosa,
                start as u32,
                &dir.normalize(),
            )
        })
        .collect()
}

/// One line that lists every probe that moved or was dropped.
fn probe_moves_warning(placed: &cl::ProbePlacement, asked: usize) -> String {
    let dropped = placed.dropped();
    let moved = placed.moved.len() - dropped;
    let list: Vec<String> = placed
        .moved
        .iter()
        .map(|mv| match mv.placed {
            Some((s, t)) => format!(
                "#{} s {:.2}→{:.2} cm θ {:.2}→{:.2} rad",
                mv.requested, mv.s, s, mv.theta, t
            ),
            None => format!("#{} at s {:.2} cm dropped", mv.requested, mv.s),
        })
        .collect();
    format!(
        "warning: {moved} of {asked} probes moved and {dropped} dropped where no lumen wall lies in their direction (an opening or a fold): {}; placed {} (see probes_report.json)",
        list.join(", "),
        placed.probes.len()
    )
}

pub struct Fibres;

/// Vectors as interleaved xyz, one field after another.
fn flatten(fields: &[&Vec<gut_mesh::surface::Vector3<f64>>]) -> Vec<f64> {
    fields
        .iter()
        .flat_map(|f| f.iter().flat_map(|v| [v.x, v.y, v.z]))
        .collect()
}

impl Stage for Fibres {
    fn name(&self) -> &'static str {
        "fibres"
    }
    fn version(&self) -> u32 {
        1
    }
    fn describe(&self) -> &'static str {
        "Laplace–Dirichlet fibre directions at nodes and cells: longitudinal, circumferential, radial, two diagonal families"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["volume", "coordinates"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec!["fibres"]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let m = ctx.volume_mesh()?;
        let n = m.vertices.len();
        // in [0, 90] degrees: its rule refused other values first
        let angle = ctx.params.typed.fibres.angle;
        // ζ_z and ζ_r as solved for the coordinates (one solve each, not two)
        let co = read_f64(&ctx.path(&super::artifacts::COORDINATES)?, n, 5)?;
        let p1 = p1_of(&m)?;
        let (nodes, cells, rep) = stages::fibres::fibres(&p1, &co[3], &co[4], angle.to_radians());
        let names = ["fibre_l", "fibre_c", "fibre_r", "fibre_d1", "fibre_d2"];
        let data = flatten(&[&nodes.l, &nodes.c, &nodes.r, &nodes.d1, &nodes.d2]);
        write_f64(ctx.out, "fibres_nodes.f64", &[&data])?;
        let data = flatten(&[&cells.l, &cells.c, &cells.r, &cells.d1, &cells.d2]);
        write_f64(ctx.out, "fibres_cells.f64", &[&data])?;
        let report = json!({
            "fields": names,
            "layout": "each field 3 × count little-endian f64, xyz interleaved, fields in this order",
            "nodes": n,
            "cells": m.tets.len(),
            "angle_deg": rep.angle_deg,
            "degenerate_nodes": rep.degenerate_nodes,
            "degenerate_cells": rep.degenerate_cells,
        });
        write_json(ctx.out, "fibres.json", &report)?;
        let mut notes = vec![format!(
            "fibres at {n} nodes and {} cells, diagonal families at ±{angle}°",
            m.tets.len()
        )];
        if rep.degenerate_nodes + rep.degenerate_cells > 0 {
            notes.push(format!(
                "warning: {} nodes and {} cells had no longitudinal or radial gradient (a fallback frame was used there)",
                rep.degenerate_nodes, rep.degenerate_cells
            ));
        }
        Ok(StageOutput { report, notes })
    }
}

pub struct Fields;

impl Stage for Fields {
    fn name(&self) -> &'static str {
        "fields"
    }
    fn version(&self) -> u32 {
        3
    }
    fn describe(&self) -> &'static str {
        "model fields from the centreline coordinates: ICC excitability ε_i, mesentery springs η, regions and per-cell material, self-contact surfaces"
    }
    fn deps(&self) -> &'static [&'static str] {
        &["volume", "coordinates", "thicken"]
    }
    fn sections(&self, _case: &Case) -> Vec<&'static str> {
        vec![
            "excitability",
            "mesentery",
            "contact",
            "material",
            "patch",
            "pre_strangulation",
            "strangulation",
            "adhesion",
            "thicken",
        ]
    }

    fn run(&self, ctx: &StageCtx) -> Result<StageOutput> {
        let m = ctx.volume_mesh()?;
        let n = m.vertices.len();
        let co = read_f64(&ctx.path(&super::artifacts::COORDINATES)?, n, 5)?;
        let p = ctx.params;
        // the sections themselves: their rules refused bad values first
        let (ex, me) = (p.typed.excitability, p.typed.mesentery);
        let serosa = m.group_nodes("serosa");
        let (eps, eta, rep) = stages::fields::fields(&co[0], &co[1], &co[2], &serosa, &ex, &me);
        let spec = region_spec(p, wall_thickness(ctx)?)?;
        let coords = stages::regions::NodeCoords {
            s: &co[0],
            r: &co[1],
            theta: &co[2],
            zeta_r: &co[4],
        };
        let g = stages::regions::regions(&m, &coords, &spec);
        write_f64(ctx.out, "fields.f64", &[&eps, &eta, &g.eta_a])?;
        let region: Vec<f64> = g.region.iter().map(|&r| r as f64).collect();
        let mut cell_fields: Vec<Vec<f64>> = vec![region];
        for k in 0..stages::regions::Material::FIELDS.len() {
            cell_fields.push(g.material.iter().map(|mt| mt.values()[k]).collect());
        }
        let refs: Vec<&[f64]> = cell_fields.iter().map(|v| v.as_slice()).collect();
        write_f64(ctx.out, "regions.f64", &refs)?;
        let mut cell_names = vec!["region"];
        cell_names.extend(stages::regions::Material::names());
        let present: Vec<serde_json::Value> = (0..stages::regions::NAMES.len())
            .filter(|&id| g.report.cells[id] > 0)
            .map(|id| {
                let mt = g
                    .region
                    .iter()
                    .position(|&r| r as usize == id)
                    .map(|c| g.material[c]);
                json!({"id": id, "name": stages::regions::NAMES[id], "cells": g.report.cells[id],
                       "volume_cm3": g.report.volume_cm3[id], "material": mt})
            })
            .collect();
        write_json(
            ctx.out,
            "regions.json",
            &json!({
                "fields": cell_names,
                "layout": "one little-endian f64 per cell (wall.msh tetrahedra in file order), fields in this order",
                "cells": m.tets.len(),
                "regions": present,
                "report": g.report,
            }),
        )?;
        // its rule refused a negative or non-finite gap first
        let max_gap = p.typed.contact.max_gap;
        let contact = stages::fields::contact_pairs(&m, &co[0], max_gap);
        write_json(
            ctx.out,
            "contact.json",
            &json!({
                "max_gap_cm": max_gap,
                "faces": "indices into the boundary triangles of wall.msh, in file order",
                "contact_1": contact.contact_1,
                "contact_2": contact.contact_2,
            }),
        )?;
        let mut report = serde_json::to_value(&rep).map_err(|e| Error::internal(e.to_string()))?;
        report["fields"] = json!(["epsilon_i", "eta", "eta_a"]);
        report["nodes"] = json!(n);
        report["units"] = json!({"epsilon_i": "1", "eta": "kPa/cm", "eta_a": "kPa/cm"});
        write_json(ctx.out, "fields.json", &report)?;
        report["contact_faces"] = json!([contact.contact_1.len(), contact.contact_2.len()]);
        report["regions"] =
            serde_json::to_value(&g.report).map_err(|e| Error::internal(e.to_string()))?;
        let mut notes = vec![format!(
            "ε_i {:.4}–{:.4}; η {:.3}–{:.3} kPa/cm on {} serosa nodes (mean serosa radius {:.2} cm)",
            rep.epsilon_i_range.0,
            rep.epsilon_i_range.1,
            rep.eta_range.0,
            rep.eta_range.1,
            rep.serosa_nodes,
            rep.mean_serosa_radius_cm
        )];
        for id in 1..stages::regions::NAMES.len() {
            if g.report.cells[id] > 0 {
                notes.push(format!(
                    "region {}: {} cells, {:.2} cm³",
                    stages::regions::NAMES[id],
                    g.report.cells[id],
                    g.report.volume_cm3[id]
                ));
            }
        }
        if spec.patch.r_max > 0.0 {
            notes.push(format!(
                "patch: {:.2} cm² of lumen (ellipse π·r_max·r_min = {:.2} cm²)",
                g.report.patch_lumen_area_cm2, g.report.patch_ellipse_area_cm2
            ));
            if g.report.cells[stages::regions::PATCH as usize] == 0 {
                notes.push(format!(
                    "warning: the patch at s = {} cm, θ = {} covers no cell; check `patch.s` against the tube's length",
                    spec.patch.s, spec.patch.theta
                ));
            }
        }
        if g.report.adhesion_nodes > 0 {
            notes.push(format!(
                "adhesion springs η_a = {} kPa/cm on {} serosa nodes",
                spec.eta_a, g.report.adhesion_nodes
            ));
        }
        if !contact.contact_1.is_empty() || !contact.contact_2.is_empty() {
            notes.push(format!(
                "self-contact: {} + {} serosa faces face each other within {max_gap} cm (contact_1, contact_2)",
                contact.contact_1.len(),
                contact.contact_2.len()
            ));
        }
        Ok(StageOutput { report, notes })
    }
}

fn material(m: &stages::regions::Material, section: &str) -> Result<stages::regions::Material> {
    let mt = *m;
    for (name, v) in stages::regions::Material::names().iter().zip(mt.values()) {
        if !(v >= 0.0) {
            return Err(Error::input(format!(
                "`{section}.{name}` = {v}: material constants and multipliers must be ≥ 0"
            )));
        }
    }
    Ok(mt)
}

/// `[from, to]` or a list of them (cm along s).
fn ranges(v: &toml::Value, key: &str) -> Result<Vec<(f64, f64)>> {
    let bad = |v: &toml::Value| {
        Error::input(format!(
            "`{key}` = {v}: expected [from, to] or a list of [from, to] ranges of s in cm, e.g. [[10, 14], [20, 22]]"
        ))
    };
    let num = |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
    let pair = |v: &toml::Value| -> Option<(f64, f64)> {
        let a = v.as_array()?;
        match a.as_slice() {
            [x, y] => Some((num(x)?, num(y)?)),
            _ => None,
        }
    };
    let toml::Value::Array(items) = v else {
        return Err(bad(v));
    };
    if items.is_empty() {
        return Ok(vec![]);
    }
    if let Some(r) = pair(v).filter(|_| items.iter().all(|x| num(x).is_some())) {
        return Ok(vec![r]);
    }
    items
        .iter()
        .map(|x| pair(x).ok_or_else(|| bad(v)))
        .collect()
}

fn zone(
    z: &crate::sections::Zone,
    section: &str,
    theta: f64,
    half_width: f64,
) -> Result<stages::regions::Zone> {
    Ok(stages::regions::Zone {
        ranges: ranges(&z.s, &format!("{section}.s"))?,
        theta,
        half_width,
        material: material(&z.material, section)?,
    })
}

/// The wall thickness thicken built (the parameter, or what a double-walled
/// segmentation measured).
fn wall_thickness(ctx: &StageCtx) -> Result<f64> {
    let v: serde_json::Value = ctx.json(&super::artifacts::THICKEN_REPORT)?;
    v["target_thickness_cm"].as_f64().ok_or_else(|| {
        Error::internal(
            "thicken's report has no target_thickness_cm; run `pipeline clean` on the case and retry"
                .to_string(),
        )
    })
}

fn region_spec(p: &Params, thickness: f64) -> Result<stages::regions::RegionSpec> {
    let pi = std::f64::consts::PI;
    let patch = stages::regions::Patch {
        s: p.typed.patch.s,
        theta: p.typed.patch.theta,
        r_max: p.typed.patch.r_max,
        r_min: p.typed.patch.r_min,
        depth: p.typed.patch.depth,
        mu_scale: p.typed.patch.mu_scale,
        d_scale: p.typed.patch.d_scale,
        reaction_scale: p.typed.patch.reaction_scale,
        contractility_scale: p.typed.patch.contractility_scale,
    };
    for (k, v) in [
        ("r_max", patch.r_max),
        ("r_min", patch.r_min),
        ("depth", patch.depth),
        ("mu_scale", patch.mu_scale),
        ("d_scale", patch.d_scale),
        ("reaction_scale", patch.reaction_scale),
        ("contractility_scale", patch.contractility_scale),
    ] {
        if !(v >= 0.0) {
            return Err(Error::input(format!("`patch.{k}` = {v}: must be ≥ 0")));
        }
    }
    if patch.r_max > 0.0 && patch.depth > thickness {
        return Err(Error::input(format!(
            "`patch.depth` = {} cm is deeper than the wall ({thickness} cm, from `thicken`)",
            patch.depth
        )));
    }
    // `adhesion.half_width` in (0, π] and `adhesion.eta_a` ≥ 0: their rules
    // refused other values first
    let (half_width, eta_a) = (p.typed.adhesion.half_width, p.typed.adhesion.eta_a);
    Ok(stages::regions::RegionSpec {
        healthy: material(&p.typed.material, "material")?,
        pre_strangulation: zone(&p.typed.pre_strangulation, "pre_strangulation", 0.0, pi)?,
        strangulation: zone(&p.typed.strangulation, "strangulation", 0.0, pi)?,
        adhesion: zone(
            &p.typed.adhesion.zone(),
            "adhesion",
            p.typed.adhesion.theta,
            half_width,
        )?,
        eta_a,
        patch,
        thickness,
    })
}

#[cfg(test)]
mod tests {
    use super::agrees_with_midline;

    /// A centreline far longer or shorter than the lumen's midline stops
    /// the case as a failure of ours (exit 1); within the band it passes.
    #[test]
    fn a_centreline_that_disagrees_with_the_midline_stops_the_case() {
        let e = agrees_with_midline(381.3, 13.8).unwrap_err();
        assert_eq!(e.exit_code(), 1, "{e}");
        assert!(e.to_string().contains("381.30 cm"), "{e}");
        assert_eq!(agrees_with_midline(2.0, 13.8).unwrap_err().exit_code(), 1);
        for (c, m) in [(14.5, 13.8), (4.39, 5.67), (103.9, 100.1)] {
            assert!(agrees_with_midline(c, m).is_ok(), "{c} {m}");
        }
    }
}
