//! `pipeline solve --physics mech`: the passive wall inflated by a luminal
//! pressure (SPEC §4.2, no activation), ramped in load steps, with the
//! simulated manometry at every probe after each step.
//!
//! Results in `<case>/results/mech/`: `mech.pvd` with a frame per load step
//! (u, p at the nodes; J, σ_c and the region per cell), `probes.csv` (per
//! step: the pressure, then p_i, p and the radial displacement at every
//! probe), `summary.json`.

use super::*;
use gut_solver::mech::case::{Boundaries, MembraneReport, Thinned, Wall};
use gut_solver::mech::manometry::{self, Sensor};
use gut_solver::mech::{Activation, Newton, NewtonReport, Problem, ProblemError};
use std::io::Write;

/// Bumped when the same bundle and options would give other results.
pub const MECH_VERSION: u32 = 13;

#[derive(Debug, Clone)]
pub struct MechOptions {
    /// Peak luminal pressure, kPa (None: the bundle's `[lumen] pressure`,
    /// or 1 kPa when that is 0).
    pub pressure: Option<f64>,
    /// Equal load steps up to it (each is halved, up to four times, when
    /// Newton does not converge).
    pub load_steps: usize,
    /// Robin springs on the serosa.
    pub springs: bool,
    /// Pressure stabilisation ζ = stab · h² / μ.
    pub stab: f64,
    /// Each cell's volumetric penalty κ = bulk · μ.
    pub bulk: f64,
    /// The cells where the wall was built thinner than half its median.
    pub thinned: Thinned,
    pub frames: bool,
    pub results: Option<PathBuf>,
    /// Factorise the tangent (the GMRES preconditioner) in single precision.
    pub single_factor: bool,
}

/// A field with `components` values per node or cell.
pub(crate) fn field_n<'a>(
    cm: &'a CaseMesh,
    name: &str,
    loc: Location,
    components: usize,
) -> Result<&'a [f64]> {
    cm.fields
        .iter()
        .find(|f| f.name == name && f.location == loc && f.components == components)
        .map(|f| f.data.as_slice())
        .ok_or_else(|| {
            Error::input(format!(
                "the bundle's mesh.vtu has no {loc:?} field `{name}` with {components} components; make the bundle again with this version"
            ))
        })
}

fn faces(cm: &CaseMesh, name: &str) -> Vec<[u32; 3]> {
    cm.faces_on(name).into_iter().map(|f| cm.faces[f]).collect()
}

pub(crate) fn problem_error(e: ProblemError) -> Error {
    match e {
        ProblemError::NoConvergence { .. } => Error::input(e.to_string()),
        ProblemError::Inverted(_) => {
            Error::input(format!("{e}; smaller load or activation steps may help"))
        }
        ProblemError::BadTet(_)
        | ProblemError::BadFacet(_)
        | ProblemError::Dof(_)
        | ProblemError::Length { .. } => Error::input(format!(
            "the bundle's mesh cannot be used for mechanics: {e}"
        )),
        ProblemError::Linear(_) => Error::internal(e.to_string()),
    }
}

/// [`problem_error`] for a failure in this case: an inverted cell also
/// says where it is and how thick the wall is there against the wall's
/// median (the distances from its centre to the nearest lumen and serosa
/// nodes), since a cell that gives way first is usually where thicken had
/// to thin the wall.
pub(crate) fn case_problem_error(case: &MechCase, e: ProblemError) -> Error {
    inverted_error(&case.cm, e, case.membrane.is_some())
}

/// (`membrane`: `--thinned membrane` is in use already, so it is not
/// suggested.)
fn inverted_error(cm: &CaseMesh, e: ProblemError, membrane: bool) -> Error {
    let ProblemError::Inverted(c) = e else {
        return problem_error(e);
    };
    let Some(tet) = cm.tets.get(c) else {
        return problem_error(e);
    };
    let centre = tet.iter().fold([0.0; 3], |a, &v| {
        let p = cm.vertices[v as usize];
        [a[0] + p.x / 4.0, a[1] + p.y / 4.0, a[2] + p.z / 4.0]
    });
    let (x, y, z) = (centre[0], centre[1], centre[2]);
    let at = format!("{e} at ({x:.2}, {y:.2}, {z:.2}) cm");
    let Some((across, median)) = cell_wall_thickness(cm) else {
        return Error::input(format!("{at}; smaller load or activation steps may help"));
    };
    let m = median;
    let option = if membrane {
        ""
    } else {
        "`--thinned membrane` gives the cells thinner than half the median the membrane stiffness of the median wall, or "
    };
    Error::input(match across[c] {
        Some(h) if h < 0.5 * m => format!(
            "{at}, where the wall is {h:.3} cm thick against its median {m:.2} cm (thicken thinned it there, where the tube comes close to itself or bends tightly: its notes say where); {option}smaller load or activation steps may help, or a thinner `thicken.thickness` that fits there, or a higher `thicken.min_fraction` that stops such a case at thicken"
        ),
        Some(h) => format!(
            "{at}, where the wall is {h:.3} cm thick (median {m:.2} cm); smaller load or activation steps may help"
        ),
        None => format!("{at}; smaller load or activation steps may help"),
    })
}

/// Each cell's wall thickness, 1 / |∇ζ_r| (ζ_r runs from 0 on the lumen to
/// 1 on the serosa; None where its gradient vanishes), and the wall's
/// median over its surface (`case::surface_median`, which a mesh finer in
/// one place does not move); None when the bundle has no ζ_r or its mesh
/// cannot be used.
fn cell_wall_thickness(cm: &CaseMesh) -> Option<(Vec<Option<f64>>, f64)> {
    let zr = field(cm, "zeta_r", Location::Point).ok()?;
    let p1 = P1::new(&cm.vertices, &cm.tets).ok()?;
    let across: Vec<Option<f64>> = p1
        .cell_gradients(zr)
        .iter()
        .map(|g| (g.norm() > 0.0).then(|| 1.0 / g.norm()))
        .collect();
    let volumes: Vec<f64> = cm
        .tets
        .iter()
        .map(|t| gut_mesh::msh::signed_volume(&t.map(|v| cm.vertices[v as usize])))
        .collect();
    let median = gut_solver::mech::case::surface_median(&across, &volumes)?;
    Some((across, median))
}

/// The band J's 1st and 99th percentiles over the cells keep in an
/// incompressible wall that we call its volume held.
pub(crate) const J_BAND: [f64; 2] = [0.9, 1.1];

/// A warning when the cells do not keep their volume (J's 1st–99th
/// percentiles `j` outside [`J_BAND`]), with what the mesh says about why
/// and the surface that converges it. Flat cells, wider than the wall is
/// thick, hold the volume only on average over each node's patch; J's
/// spread shrinks about in proportion to their width (the Rectum of the
/// corpus at 1 kPa: ±0.13 under 0.52 cm cells, ±0.09 at 0.3 cm, ±0.065 at
/// 0.2 cm; the Sigmoid ±0.17 under 0.51 cm, ±0.10 at 0.23 cm, so more
/// slowly there), so the advice is a width that scales the spread
/// linearly to 70 % of the band's half-width: `volume.max_aspect` for
/// cells wider than twice the wall's thickness, else a finer surface.
pub(crate) fn volume_not_held(cm: &CaseMesh, j: [f64; 2]) -> Option<String> {
    if !(j[0] < J_BAND[0] || j[1] > J_BAND[1]) || !j.iter().all(|v| v.is_finite()) {
        return None;
    }
    let spread = (1.0 - j[0]).max(j[1] - 1.0);
    let mut edges: Vec<f64> = faces(cm, "lumen")
        .iter()
        .flat_map(|f| {
            (0..3).map(move |k| {
                (cm.vertices[f[k] as usize] - cm.vertices[f[(k + 1) % 3] as usize]).norm()
            })
        })
        .collect();
    edges.sort_by(f64::total_cmp);
    let mut msg = format!(
        "warning: the wall does not keep its volume: J (det F) over the cells is {:.3}–{:.3} at its 1st–99th percentiles, outside {}–{} (an incompressible wall keeps 1)",
        j[0], j[1], J_BAND[0], J_BAND[1]
    );
    let (Some(&h), Some((_, t))) = (edges.get(edges.len() / 2), cell_wall_thickness(cm)) else {
        return Some(msg);
    };
    let e = ((h * 0.7 * (J_BAND[1] - 1.0) / spread) * 100.0)
        .floor()
        .max(1.0)
        / 100.0;
    if h > 2.0 * t {
        // narrowing the columns (volume.max_aspect) bounds each triangle's
        // longest edge (the lumen's median edge is about 0.75 of it)
        let aspect = ((h / t / 0.75 * 0.7 * (J_BAND[1] - 1.0) / spread) * 10.0)
            .floor()
            .max(10.0)
            / 10.0;
        msg.push_str(&format!(
            ". The cells are {:.1} times as wide ({h:.2} cm at the lumen) as the wall is thick ({t:.3} cm): such flat cells hold the volume only on average over each node's patch, and the spread shrinks with their width. Narrower columns converge it: make the case again with `--set volume.max_aspect={aspect}` (or a finer surface, `--set repair.target_edge_length={e}`)",
            h / t
        ));
    } else {
        msg.push_str(&format!(
            ". A finer mesh converges it: make the case again with `--set repair.target_edge_length={e}` (the lumen's edges are {h:.2} cm now)"
        ));
    }
    Some(msg)
}

/// The luminal pressure of the bundle's parameters (`[lumen] pressure`;
/// None for a bundle made before the key existed), and where a run's
/// pressure came from: `--pressure` when given, else the bundle's, else
/// `fallback`.
pub(crate) fn luminal_pressure(
    bundle: &Path,
    given: Option<f64>,
    fallback: f64,
) -> Result<(f64, &'static str)> {
    if let Some(p) = given {
        return Ok((p, "--pressure"));
    }
    let (path, sections) = super::bundle_parameters(bundle)?;
    let Some(lumen) = sections.lumen else {
        return Ok((fallback, "default"));
    };
    let p = lumen.pressure;
    if !p.is_finite() {
        return Err(Error::input(format!(
            "`{}`: [lumen] pressure = {p}: must be a number of kPa",
            path.display()
        )));
    }
    if let Some(why) = crate::params::problem("lumen.pressure", &toml::Value::Float(p)) {
        return Err(Error::input(format!(
            "`{}`: [lumen] pressure = {p}: {why} kPa; give --pressure, or make the bundle again with a `lumen.pressure` in range",
            path.display()
        )));
    }
    Ok(if p == 0.0 && fallback != 0.0 {
        (fallback, "default")
    } else {
        (p, "parameters.toml [lumen] pressure")
    })
}

/// `[activation]` of the bundle's parameters.
pub(crate) fn activation(bundle: &Path) -> Result<Activation> {
    let (p, sections) = super::bundle_parameters(bundle)?;
    sections
        .activation
        .ok_or_else(|| Error::input(format!("`{}` has no [activation] section", p.display())))
}

/// The wall problem of a bundle, its sensors and the cells' region names.
pub(crate) struct MechCase {
    pub cm: CaseMesh,
    /// What `--thinned membrane` changed (None: the wall as built).
    pub membrane: Option<MembraneReport>,
    pub problem: Problem,
    pub sensors: Vec<Sensor>,
    pub probe_s: Vec<f64>,
    pub region: Vec<String>,
}

/// `--bulk`: finite and not negative.
pub(crate) fn check_bulk(bulk: f64) -> Result<()> {
    if !(bulk >= 0.0 && bulk.is_finite()) {
        return Err(Error::input(format!(
            "--bulk {bulk}: must be ≥ 0 (the cells' volumetric penalty over μ; {} by default, 0 for none)",
            gut_solver::mech::problem::DEFAULT_BULK
        )));
    }
    Ok(())
}

pub(crate) fn mech_case(
    bundle: &Path,
    springs: bool,
    stab: f64,
    bulk: f64,
    act: Activation,
    thinned: Thinned,
) -> Result<MechCase> {
    let cm = crate::check::read_case_mesh(bundle)?;
    let probes = probes(bundle)?;
    let probe_node = probe_nodes(&cm, &probes);
    let cell = |n: &str| field(&cm, n, Location::Cell);
    let cell3 = |n: &str| field_n(&cm, n, Location::Cell, 3);
    let (lumen, serosa, inlet, outlet) = (
        faces(&cm, "lumen"),
        faces(&cm, "serosa"),
        faces(&cm, "inlet"),
        faces(&cm, "outlet"),
    );
    // each cell's material, from its fields (in the record's order)
    let columns = gut_mesh::material::Material::names().map(cell);
    let mut cols = Vec::with_capacity(columns.len());
    for c in columns {
        cols.push(c?);
    }
    let mut materials: Vec<gut_mesh::material::Material> = (0..cm.tets.len())
        .map(|c| gut_mesh::material::Material::from_values(std::array::from_fn(|k| cols[k][c])))
        .collect();
    let membrane = match (thinned, cell_wall_thickness(&cm)) {
        (Thinned::Membrane, Some((across, median))) => Some(
            gut_solver::mech::case::membrane_equivalent(&mut materials, &across, median),
        ),
        _ => None,
    };
    let wall = Wall {
        nodes: &cm.vertices,
        tets: &cm.tets,
        fibre_l: cell3("fibre_l")?,
        fibre_c: cell3("fibre_c")?,
        fibre_d1: cell3("fibre_d1")?,
        fibre_d2: cell3("fibre_d2")?,
        materials: &materials,
        eta: field(&cm, "eta", Location::Point)?,
        eta_a: field(&cm, "eta_a", Location::Point)?,
        lumen: &lumen,
        serosa: &serosa,
        inlet: &inlet,
        outlet: &outlet,
    };
    let b = Boundaries {
        springs,
        sliding_ends: true,
    };
    let setup = wall
        .setup(&b, act, stab, bulk)
        .ok_or_else(|| Error::input("the bundle's fields do not match its mesh"))?;
    let problem = Problem::new(setup).map_err(problem_error)?;
    let r = field(&cm, "r", Location::Point)?;
    let sensors = manometry::sensors(&cm.vertices, &cm.tets, r, &lumen, &serosa, &probe_node);
    let names: std::collections::BTreeMap<u32, String> = cm
        .groups
        .iter()
        .filter(|g| g.dim == 3)
        .map(|g| (g.id, g.name.clone()))
        .collect();
    // the cell field `region` (0: healthy) names its volume group: `wall`,
    // or the region's own (id 100 + region)
    let region = field(&cm, "region", Location::Cell)?
        .iter()
        .map(|&r| {
            let id = if r == 0.0 {
                gut_mesh::case::WALL_ID
            } else {
                gut_mesh::case::REGION_ID0 + r as u32
            };
            names
                .get(&id)
                .cloned()
                .unwrap_or_else(|| format!("region {r}"))
        })
        .collect();
    Ok(MechCase {
        cm,
        membrane,
        problem,
        sensors,
        probe_s: probes.iter().map(|p| p.1).collect(),
        region,
    })
}

/// Per-cell J and σ_c, and nodal u and p, as VTU fields.
fn frame_fields(c: &MechCase, x: &[f64], extra: Vec<Field>) -> Vec<Field> {
    let p = &c.problem;
    let u: Vec<f64> = p
        .displacements(x)
        .iter()
        .flat_map(|u| [u.x, u.y, u.z])
        .collect();
    let mut j = Vec::with_capacity(p.n_cells());
    let mut sc = Vec::with_capacity(p.n_cells());
    for cell in 0..p.n_cells() {
        let f = p.deformation(x, cell);
        j.push(f.determinant());
        let s = p.cauchy(x, cell).unwrap_or_default();
        let cdir = (f * p.fibres(cell).c)
            .try_normalize(1e-300)
            .unwrap_or_default();
        sc.push(cdir.dot(&(s * cdir)));
    }
    let mut out = vec![
        Field {
            name: "u".into(),
            location: Location::Point,
            components: 3,
            data: u,
        },
        Field {
            name: "p".into(),
            location: Location::Point,
            components: 1,
            data: p.pressures(x),
        },
        Field {
            name: "J".into(),
            location: Location::Cell,
            components: 1,
            data: j,
        },
        Field {
            name: "sigma_c".into(),
            location: Location::Cell,
            components: 1,
            data: sc,
        },
    ];
    out.extend(extra);
    out
}

/// Write the case's mesh with the mechanics fields at `x` (and `extra`) as
/// the frame `name` (a path inside the results `tmp`) at time or load `t`,
/// and list it in `frames`.
pub(crate) fn write_frame_vtu(
    case: &MechCase,
    x: &[f64],
    extra: Vec<Field>,
    tmp: &Path,
    name: String,
    t: f64,
    frames: &mut Vec<(f64, String)>,
) -> Result<()> {
    let mesh = CaseMesh {
        fields: frame_fields(case, x, extra),
        ..case.cm.clone()
    };
    let p = tmp.join(&name);
    let f = std::fs::File::create(&p).map_err(|e| Error::io("cannot create", &p, e))?;
    mesh.write_vtu(std::io::BufWriter::new(f))
        .map_err(|e| Error::writing(&p, &e))?;
    frames.push((t, name));
    Ok(())
}

/// Ranges of a quantity over the cells of each region.
pub(crate) fn ranges_by_region(region: &[String], v: &[f64]) -> serde_json::Value {
    let mut m: std::collections::BTreeMap<&str, (f64, f64)> = Default::default();
    for (r, x) in region.iter().zip(v) {
        let e = m.entry(r).or_insert((f64::INFINITY, f64::NEG_INFINITY));
        e.0 = e.0.min(*x);
        e.1 = e.1.max(*x);
    }
    serde_json::Value::Object(
        m.into_iter()
            .map(|(k, (a, b))| (k.to_string(), json!([a, b])))
            .collect(),
    )
}

/// The largest and the mean displacement over each region's cells (a
/// cell's: the mean of its nodes' |u|), cm.
pub(crate) fn displacement_by_region(case: &MechCase, x: &[f64]) -> serde_json::Value {
    let u: Vec<f64> = case
        .problem
        .displacements(x)
        .iter()
        .map(|v| v.norm())
        .collect();
    let mut m: std::collections::BTreeMap<&str, (f64, f64, usize)> = Default::default();
    for (t, r) in case.cm.tets.iter().zip(&case.region) {
        let c = t.iter().map(|&v| u[v as usize]).sum::<f64>() / 4.0;
        let e = m.entry(r).or_insert((0.0, 0.0, 0));
        e.0 = e.0.max(c);
        e.1 += c;
        e.2 += 1;
    }
    serde_json::Value::Object(
        m.into_iter()
            .map(|(k, (mx, sum, n))| {
                (
                    k.to_string(),
                    json!({"max": mx, "mean": sum / n.max(1) as f64}),
                )
            })
            .collect(),
    )
}

/// The 1st and 99th percentiles of J over the cells (nearest rank): where
/// the bulk of the wall is, unlike the range, which one sliver can set.
pub(crate) fn j_percentiles(jac: &[f64]) -> [f64; 2] {
    let mut v: Vec<f64> = jac.iter().copied().filter(|j| j.is_finite()).collect();
    if v.is_empty() {
        return [f64::NAN, f64::NAN];
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    [at(0.01), at(0.99)]
}

/// Newton statistics of a run's steps.
pub(crate) fn newton_summary(reports: &[NewtonReport]) -> serde_json::Value {
    let its: Vec<usize> = reports.iter().map(|r| r.iterations).collect();
    let worst = reports
        .iter()
        .max_by_key(|r| r.iterations)
        .map(|r| r.residuals.clone())
        .unwrap_or_default();
    let sum = |f: &dyn Fn(&NewtonReport) -> f64| reports.iter().map(f).sum::<f64>();
    json!({
        "iterations_mean": its.iter().sum::<usize>() as f64 / its.len().max(1) as f64,
        "iterations_max": its.iter().max().copied().unwrap_or(0),
        "worst_step_residuals": worst,
        "krylov_iterations_mean": reports.iter().flat_map(|r| r.krylov.iter()).sum::<usize>() as f64
            / reports.iter().map(|r| r.krylov.len()).sum::<usize>().max(1) as f64,
        "factorisations": reports.iter().map(|r| r.factorisations).sum::<usize>(),
        "assemblies": {
            "with_tangent": reports.iter().map(|r| r.tangents).sum::<usize>(),
            "residual_alone": reports.iter().map(|r| r.residuals_alone).sum::<usize>(),
        },
        "seconds": {
            "assembly": sum(&|r| r.seconds_assembly),
            "factorisation": sum(&|r| r.seconds_factor),
            "solves": sum(&|r| r.seconds_solve),
        },
    })
}

/// The start of a load step from `reached` to `target`: the line through the
/// last two converged states `prev` (at its pressure) and `x` (at
/// `reached`), read at `target`; `x` itself on the first step.
fn secant(x: &[f64], prev: Option<&(Vec<f64>, f64)>, reached: f64, target: f64) -> Vec<f64> {
    match prev {
        Some((xp, pp)) if (reached - pp).abs() > 0.0 => {
            let s = (target - reached) / (reached - pp);
            x.iter().zip(xp).map(|(a, b)| a + s * (a - b)).collect()
        }
        _ => x.to_vec(),
    }
}

/// The options that need no bundle, checked first.
fn check_options(o: &MechOptions) -> Result<()> {
    if let Some(p) = o.pressure.filter(|p| !p.is_finite()) {
        return Err(Error::input(format!(
            "--pressure {p}: must be a number of kPa"
        )));
    }
    if o.load_steps == 0 {
        return Err(Error::input("--load-steps must be at least 1"));
    }
    if !(o.stab > 0.0 && o.stab.is_finite()) {
        return Err(Error::input(format!("--stab {}: must be > 0", o.stab)));
    }
    check_bulk(o.bulk)?;
    check_results_option(&o.results)
}

/// The options as the results' key and summary record them.
fn options_json(o: &MechOptions, pressure: f64, pressure_from: &str) -> serde_json::Value {
    let mut options_json = json!({
        "physics": "mech", "pressure_kpa": pressure, "pressure_from": pressure_from,
        "load_steps": o.load_steps,
        "springs": o.springs, "stab": o.stab, "bulk": o.bulk, "frames": o.frames,
        "factor": if o.single_factor { "single" } else { "double" },
    });
    // (given only when not the default, membrane)
    if o.thinned != Thinned::Membrane {
        options_json["thinned"] = json!(o.thinned);
    }
    options_json
}

/// What the probes read at the state `x`.
pub(crate) fn readings_at(case: &MechCase, x: &[f64]) -> Vec<manometry::Reading> {
    case.sensors
        .iter()
        .map(|s| manometry::read(&case.problem, x, s))
        .collect()
}

/// A `probes.csv` row: the pressure, then every probe's p_i, p and u_r.
fn readings_row(pressure: f64, r: &[manometry::Reading]) -> String {
    let row: Vec<String> = r
        .iter()
        .map(|q| q.p_i)
        .chain(r.iter().map(|q| q.p))
        .chain(r.iter().map(|q| q.u_r))
        .map(|v| v.to_string())
        .collect();
    ep_run::csv_line(pressure, &row)
}

/// `summary.json` of an inflation: the run's `facts`, and the state `x`'s
/// figures (J, displacements, pressures by region, the probes' readings),
/// with the warnings, said to `ui` too.
fn inflation_summary(
    mut facts: serde_json::Value,
    case: &MechCase,
    x: &[f64],
    reports: &[NewtonReport],
    readings: &[manometry::Reading],
    ui: &Ui,
) -> serde_json::Value {
    let u = case.problem.displacements(x);
    let max_u = u.iter().map(|v| v.norm()).fold(0.0, f64::max);
    let jac: Vec<f64> = (0..case.problem.n_cells())
        .map(|c| case.problem.deformation(x, c).determinant())
        .collect();
    let pcell: Vec<f64> = {
        let pn = case.problem.pressures(x);
        case.cm
            .tets
            .iter()
            .map(|t| t.iter().map(|&v| pn[v as usize]).sum::<f64>() / 4.0)
            .collect()
    };
    let j_pct = j_percentiles(&jac);
    let warnings: Vec<String> = volume_not_held(&case.cm, j_pct).into_iter().collect();
    for w in &warnings {
        ui.note(&format!("solve mech: {w}"));
    }
    let figures = json!({
        "load_steps": reports.len(),
        "nodes": case.cm.vertices.len(),
        "cells": case.cm.tets.len(),
        "unknowns": case.problem.space().len(),
        "factor_nonzeros": case.problem.factor_nonzeros(),
        "factor_values": case.problem.factor_values(),
        "tangent_nonzeros": case.problem.tangent_nonzeros(),
        "newton": newton_summary(reports),
        "newton_iterations": reports.iter().map(|r| r.iterations).collect::<Vec<_>>(),
        "max_displacement_cm": max_u,
        "J_range": [jac.iter().cloned().fold(f64::INFINITY, f64::min), jac.iter().cloned().fold(0.0, f64::max)],
        "J_percentiles_1_99": j_pct,
        "warnings": warnings,
        "p_range_by_region_kpa": ranges_by_region(&case.region, &pcell),
        "displacement_by_region_cm": displacement_by_region(case, x),
        "thinned_cells_membrane": case.membrane,
        "probe_s": case.probe_s,
        "probe_p_i_kpa": readings.iter().map(|r| r.p_i).collect::<Vec<_>>(),
        "probe_p_kpa": readings.iter().map(|r| r.p).collect::<Vec<_>>(),
        "probe_radial_displacement_cm": readings.iter().map(|r| r.u_r).collect::<Vec<_>>(),
    });
    if let (Some(f), serde_json::Value::Object(m)) = (facts.as_object_mut(), figures) {
        f.extend(m);
    }
    facts
}

pub fn solve_mech(dir: &Path, o: &MechOptions, ui: Ui) -> Result<Outcome> {
    check_options(o)?;
    let opened = open_bundle(dir, &ui)?;
    let bundle = opened.bundle.clone();
    let act = activation(&bundle)?;
    // inflation to 1 kPa unless the bundle or the command asks for another
    let (pressure, pressure_from) = luminal_pressure(&bundle, o.pressure, 1.0)?;
    let options_json = options_json(o, pressure, pressure_from);
    let mut solve = match Solve::key(
        opened,
        "mech",
        MECH_VERSION,
        vec![("options", options_json.clone())],
        &o.results,
        &ui,
    )? {
        Keyed::Cached(done) => return Ok(done),
        Keyed::New(solve) => solve,
    };
    let t0 = std::time::Instant::now();
    let mut case = mech_case(&bundle, o.springs, o.stab, o.bulk, act, o.thinned)?;
    solve.release();
    if case.sensors.is_empty() {
        note_no_probes(
            &ui,
            &bundle,
            "mech",
            "the manometry readings (p_i, p at the probes)",
        );
    }
    let setup_seconds = t0.elapsed().as_secs_f64();
    let tmp = solve.begin(&["frames"])?;
    let stop = ctrl_c();
    let pcsv = tmp.join("probes.csv");
    let mut pw = open_probes(
        &pcsv,
        "pressure_kpa",
        &["pi", "p", "ur"],
        case.sensors.len(),
    )?;
    let io = |e: std::io::Error| Error::io("cannot write", &pcsv, e);
    let mut x = case.problem.initial();
    let mut frames = Vec::new();
    let write_frame =
        |case: &MechCase, x: &[f64], t: f64, frames: &mut Vec<(f64, String)>| -> Result<()> {
            if !o.frames {
                return Ok(());
            }
            let name = format!("frames/mech_{:04}.vtu", frames.len());
            write_frame_vtu(case, x, vec![], &tmp, name, t, frames)
        };
    write_frame(&case, &x, 0.0, &mut frames)?;
    let newton = Newton {
        single_precision: o.single_factor,
        ..Newton::default()
    };
    let pb = ui.stage_progress("solve mech".into());
    let mut reports = Vec::new();
    let mut reached = 0.0;
    let full = pressure / o.load_steps as f64;
    let mut step = full;
    let mut readings = Vec::new();
    let mut failure: Option<Error> = None;
    // the last converged state and its pressure: each step starts from the
    // secant through the last two (a predictor), not from the last alone
    let mut last: Option<(Vec<f64>, f64)> = None;
    while reached != pressure && !stop.load(Ordering::SeqCst) {
        let target = if (pressure - reached).abs() <= step.abs() * (1.0 + 1e-12) {
            pressure
        } else {
            reached + step
        };
        let mut trial = secant(&x, last.as_ref(), reached, target);
        let got = match case.problem.solve(&mut trial, target, &newton) {
            // the prediction may overshoot (a fibre switching on): from the
            // last state
            Err(_) if last.is_some() => {
                trial = x.clone();
                case.problem.solve(&mut trial, target, &newton)
            }
            r => r,
        };
        match got {
            Ok(rep) => {
                last = Some((std::mem::replace(&mut x, trial), reached));
                reached = target;
                reports.push(rep);
                // grow a halved step back towards the full one
                step = if step.abs() < full.abs() {
                    2.0 * step
                } else {
                    full
                };
                let r = readings_at(&case, &x);
                writeln!(pw, "{}", readings_row(target, &r)).map_err(io)?;
                readings = r;
                write_frame(&case, &x, target, &mut frames)?;
                stages::progress::Progress::step(
                    &pb,
                    &format!("p₀ = {target:.3} kPa"),
                    (reached / pressure * 100.0).round() as u64,
                    100,
                );
            }
            Err(e @ (ProblemError::NoConvergence { .. } | ProblemError::Inverted(_)))
                if step.abs() > full.abs() / 16.0 * (1.0 + 1e-9) =>
            {
                ui.note(&format!(
                    "solve mech: {e} at p₀ = {target:.4} kPa; halving the load step"
                ));
                step /= 2.0;
            }
            Err(e) => {
                // keep what was computed: the results are sealed incomplete
                failure = Some(case_problem_error(&case, e));
                break;
            }
        }
    }
    pb.finish();
    pw.flush().map_err(io)?;
    drop(pw);
    write_pvd(&tmp.join("mech.pvd"), &frames)?;
    let complete = reached == pressure;
    let wall = t0.elapsed().as_secs_f64();
    let facts = json!({
        "complete": complete,
        "pressure_reached_kpa": reached,
        "options": options_json,
        "setup_seconds": setup_seconds,
        "wall_seconds": wall,
    });
    let summary = inflation_summary(facts, &case, &x, &reports, &readings, &ui);
    solve.finish(
        wall,
        complete,
        summary,
        failure,
        &format!("p₀ = {reached} kPa"),
        &ui,
    )
}

#[cfg(test)]
mod tests {
    /// One sliver sets the range; the percentiles give the bulk.
    #[test]
    fn j_percentiles_see_past_a_few_cells() {
        let mut jac = vec![1.0; 1000];
        jac[3] = 0.1;
        jac[500] = 9.0;
        jac[7] = f64::NAN;
        assert_eq!(super::j_percentiles(&jac), [1.0, 1.0]);
        let ramp: Vec<f64> = (0..=100).map(|k| 0.5 + k as f64 / 100.0).collect();
        let [lo, hi] = super::j_percentiles(&ramp);
        assert!(
            (lo - 0.51).abs() < 1e-12 && (hi - 1.49).abs() < 1e-12,
            "{lo} {hi}"
        );
        assert!(super::j_percentiles(&[]).iter().all(|j| j.is_nan()));
    }

    /// The predictor is the line through the last two states: exact on a
    /// path linear in the pressure, whatever the step sizes (a halved step
    /// included), and the last state itself on the first step.
    #[test]
    fn a_load_step_starts_on_the_secant_through_the_last_two() {
        let path = |p: f64| vec![2.0 * p, -p, 0.5 + 3.0 * p];
        assert_eq!(super::secant(&path(0.0), None, 0.0, 0.1), path(0.0));
        for (p_prev, p_now, target) in [(0.1, 0.2, 0.3), (0.2, 0.3, 0.35), (0.3, 0.35, 0.45)] {
            let got = super::secant(&path(p_now), Some(&(path(p_prev), p_prev)), p_now, target);
            for (g, w) in got.iter().zip(path(target)) {
                assert!(
                    (g - w).abs() < 1e-12,
                    "{p_prev} {p_now} → {target}: {got:?}"
                );
            }
        }
    }
}

#[cfg(test)]
mod inverted_tests {
    use super::*;

    fn annulus_case(thin_sector: bool) -> CaseMesh {
        // a wall 0.5 thick, one cell through it; in one sector the lumen
        // moved out to leave 0.05
        let mut m = gut_mesh::samples::annulus_tets(1.0, 1.5, 2.0, 1, 24, 4);
        if thin_sector {
            for q in &mut m.vertices {
                let (r, th) = (q.x.hypot(q.y), q.y.atan2(q.x));
                if (r - 1.0).abs() < 1e-9 && th.abs() < 0.4 {
                    q.x *= 1.45;
                    q.y *= 1.45;
                }
            }
        }
        let nt = m.tets.len();
        // ζ_r: 0 on the lumen (wherever it now is), 1 on the serosa
        let zeta: Vec<f64> = m
            .vertices
            .iter()
            .map(|q| {
                let (r, th) = (q.x.hypot(q.y), q.y.atan2(q.x));
                let ri = if thin_sector && th.abs() < 0.4 {
                    1.45
                } else {
                    1.0
                };
                ((r - ri) / (1.5 - ri)).clamp(0.0, 1.0)
            })
            .collect();
        let f = Field {
            name: "zeta_r".into(),
            location: Location::Point,
            components: 1,
            data: zeta,
        };
        CaseMesh::assemble(&m, &vec![0; nt], &["wall"], &[], vec![f])
    }

    #[test]
    fn an_inverted_cell_is_located_with_the_wall_thickness_there() {
        let cm = annulus_case(false);
        let e = inverted_error(&cm, ProblemError::Inverted(3), false).to_string();
        assert!(
            e.contains("inverted") && e.contains(" cm, where the wall is 0."),
            "{e}"
        );
        assert!(e.contains("median 0.50 cm"), "{e}");
        assert!(!e.contains("thinned"), "{e}");
        // a cell where the wall is a tenth of its median says so, with the
        // ways out
        let cm = annulus_case(true);
        let thin = (0..cm.tets.len())
            .find(|&c| {
                cm.tets[c].iter().all(|&v| {
                    let q = cm.vertices[v as usize];
                    q.y.atan2(q.x).abs() < 0.3
                })
            })
            .expect("a cell in the thin sector");
        let e = inverted_error(&cm, ProblemError::Inverted(thin), false).to_string();
        assert!(e.contains("thicken thinned it there"), "{e}");
        assert!(e.contains("`--thinned membrane`"), "{e}");
        assert!(
            e.contains("`thicken.thickness`") && e.contains("`thicken.min_fraction`"),
            "{e}"
        );
        // with the option in use already, it is not suggested again
        let e = inverted_error(&cm, ProblemError::Inverted(thin), true).to_string();
        assert!(
            e.contains("thicken thinned it there") && !e.contains("--thinned"),
            "{e}"
        );
        // other failures keep their own message
        let e = inverted_error(
            &cm,
            ProblemError::NoConvergence {
                iterations: 3,
                residual: 1.0,
            },
            false,
        );
        assert!(!e.to_string().contains("wall is"), "{e}");
    }
}
