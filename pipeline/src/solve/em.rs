//! `pipeline solve --physics em`: electromechanics, staggered (Algorithm 2
//! of the reference): an EP step, then Newton on the mechanics with the
//! active strain γ(u_s) of that step. It continues from an EP checkpoint
//! (`--from`, `--t-start`); without one the EP runs from rest up to
//! `--t-start` first.
//!
//! Results in `<case>/results/em/`: `em.pvd` with frames (u, p, u_s at the
//! nodes; γ, J, σ_c per cell) every `--frames-every` seconds,
//! `probes.csv` (time × probe: p_i, p, radial displacement and u_s),
//! `manometry.png` (the space–time maps of p_i and of p), `summary.json`.
//!
//! [`solve_em`] runs the phases: the options checked, the bundle opened and
//! the results keyed, the case and its EP tissue at the start, then the time
//! loop (an EP step; every `--mech-every` steps [`MechState::step`]; every
//! `--output-every` a [`Record::sample`] and a row of `probes.csv`), and the
//! maps and summary ([`Record`], [`RunFacts`]).

use super::mech::{
    activation, case_problem_error, displacement_by_region, luminal_pressure, mech_case,
    newton_summary, ranges_by_region, write_frame_vtu, MechCase,
};
use super::*;
use gut_solver::mech::manometry;
use gut_solver::mech::{Activation, Newton, ProblemError};
use std::io::Write;

/// Bumped when the same bundle and options would give other results.
pub const EM_VERSION: u32 = 14;

#[derive(Debug, Clone)]
pub struct EmOptions {
    pub t_start: f64,
    pub t_end: f64,
    /// The EP time step, s.
    pub dt: f64,
    pub mass: Mass,
    /// The mechanics is solved after every this many EP steps.
    pub mech_every: u64,
    /// Probe rows every this many seconds.
    pub output_every: f64,
    pub frames_every: Option<f64>,
    /// Luminal pressure, kPa, constant (None: the bundle's `[lumen]
    /// pressure`, 0 by default).
    pub pressure: Option<f64>,
    pub springs: bool,
    pub stab: f64,
    /// Each cell's volumetric penalty κ = bulk · μ.
    pub bulk: f64,
    /// The cells where the wall was built thinner than half its median.
    pub thinned: gut_solver::mech::case::Thinned,
    /// The activation is ramped from 0 over this many seconds after the
    /// start.
    pub ramp: f64,
    /// The thesis' printed γ (with its jump at the threshold).
    pub literal_gamma: bool,
    /// Where γ is evaluated in a cell.
    pub gamma_at: gut_solver::mech::GammaAt,
    pub from: Option<PathBuf>,
    pub results: Option<PathBuf>,
    /// Factorise the tangent (the GMRES preconditioner) in single precision.
    pub single_factor: bool,
}

/// The options that need no bundle, checked first.
fn check_options(o: &EmOptions) -> Result<()> {
    for (name, v) in [("--dt", o.dt), ("--output-every", o.output_every)] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(Error::input(format!(
                "{name} {v}: must be a positive number of seconds"
            )));
        }
    }
    if !(o.t_start >= 0.0 && o.t_end > o.t_start && o.t_end.is_finite()) {
        return Err(Error::input(format!(
            "--t-start {} and --t-end {}: the end must come after the start (≥ 0)",
            o.t_start, o.t_end
        )));
    }
    if o.mech_every == 0 {
        return Err(Error::input("--mech-every must be at least 1"));
    }
    if !(o.ramp >= 0.0 && o.ramp.is_finite() && o.pressure.is_none_or(|p| p.is_finite())) {
        return Err(Error::input(
            "--ramp must be ≥ 0 s and --pressure a number of kPa",
        ));
    }
    super::mech::check_bulk(o.bulk)?;
    check_results_option(&o.results)
}

/// The options as the results' key and summary record them.
fn options_json(
    o: &EmOptions,
    pressure: f64,
    pressure_from: &str,
    from_checkpoint: Option<String>,
) -> serde_json::Value {
    let mut options_json = json!({
        "physics": "em", "t_start": o.t_start, "t_end": o.t_end, "dt": o.dt, "mass": o.mass,
        "mech_every": o.mech_every, "output_every": o.output_every,
        "frames_every": o.frames_every, "pressure_kpa": pressure, "pressure_from": pressure_from, "springs": o.springs,
        "stab": o.stab, "bulk": o.bulk, "ramp_s": o.ramp, "gamma_at": o.gamma_at,
        "from_checkpoint": from_checkpoint,
        "factor": if o.single_factor { "single" } else { "double" },
    });
    // (given only when not the default, membrane)
    if o.thinned != gut_solver::mech::case::Thinned::Membrane {
        options_json["thinned"] = json!(o.thinned);
    }
    options_json
}

/// The EP tissue on the case's mesh and fields, at rest.
fn em_tissue(case: &MechCase, model: Aliev, o: &EmOptions) -> Result<Tissue> {
    let cm = &case.cm;
    let eps_i = field(cm, "epsilon_i", Location::Point)?.to_vec();
    let p1 = P1::new(&cm.vertices, &cm.tets)
        .map_err(|e| Error::input(format!("the bundle's mesh cannot be used: {e}")))?;
    Tissue::new(
        &p1,
        model,
        o.dt,
        o.mass,
        if o.single_factor {
            Precision::Single
        } else {
            Precision::Double
        },
        eps_i,
        field(cm, "d_scale", Location::Cell)?,
        field(cm, "reaction_scale", Location::Cell)?,
    )
    .map_err(|e| Error::internal(format!("cannot factor the diffusion matrices: {e}")))
}

/// The tissue's state at `--t-start`: the checkpoint's, or the EP run
/// from rest to it.
fn start_tissue(
    tissue: &mut Tissue,
    start: Option<(gut_solver::ep::Checkpoint, String)>,
    start_step: u64,
    o: &EmOptions,
    ui: &Ui,
    stop: &AtomicBool,
) -> Result<()> {
    match start {
        Some((cp, _)) => tissue.state = cp.state,
        None if start_step > 0 => {
            ui.note(&format!(
                "solve em: no EP checkpoint given (--from): running the EP from rest to t = {} s first",
                o.t_start
            ));
            let pb = ui.stage_progress("solve em: EP to the start".into());
            for k in 1..=start_step {
                tissue.step();
                if k % 100 == 0 {
                    stages::progress::Progress::step(
                        &pb,
                        &format!("t = {:.1} s", k as f64 * o.dt),
                        k,
                        start_step,
                    );
                }
                if stop.load(Ordering::SeqCst) {
                    return Err(Error::input("interrupted before the mechanics started"));
                }
            }
            pb.finish();
            if let Some(what) = ep_run::out_of_range(&tissue.state, usize::MAX) {
                return Err(Error::input(format!(
                    "the EP became unstable before t = {} s ({what}); take a smaller --dt",
                    o.t_start
                )));
            }
        }
        None => {}
    }
    Ok(())
}

/// The mechanics through the run: the solution, the one a solve back (the
/// next solve starts from the linear extrapolation of the last two), the
/// activation it holds, and what each Newton solve did.
struct MechState {
    x: Vec<f64>,
    x_prev: Option<Vec<f64>>,
    gamma: Vec<f64>,
    reports: Vec<gut_solver::mech::NewtonReport>,
}

impl MechState {
    fn new(problem: &gut_solver::mech::Problem) -> MechState {
        MechState {
            x: problem.initial(),
            x_prev: None,
            gamma: vec![0.0; problem.n_cells() * problem.gamma_points()],
            reports: Vec::new(),
        }
    }

    /// Equilibrium under the activation `target`: a change of activation
    /// Newton cannot take at once is taken in halves (up to 16 substeps).
    fn step(
        &mut self,
        problem: &mut gut_solver::mech::Problem,
        target: Vec<f64>,
        pressure: f64,
        newton: &Newton,
    ) -> std::result::Result<(), ProblemError> {
        let mut from = self.gamma.clone();
        let mut frac = 1.0;
        loop {
            let g: Vec<f64> = from
                .iter()
                .zip(&target)
                .map(|(a, b)| a + frac * (b - a))
                .collect();
            problem.set_gamma(&g);
            let mut trial = match (&self.x_prev, frac == 1.0) {
                (Some(xp), true) => self.x.iter().zip(xp).map(|(a, b)| 2.0 * a - b).collect(),
                _ => self.x.clone(),
            };
            let got = match problem.solve(&mut trial, pressure, newton) {
                Err(_) if self.x_prev.is_some() && frac == 1.0 => {
                    // the extrapolation may overshoot: from the last state
                    trial = self.x.clone();
                    problem.solve(&mut trial, pressure, newton)
                }
                r => r,
            };
            match got {
                Ok(rep) => {
                    self.x_prev = Some(std::mem::replace(&mut self.x, trial));
                    self.reports.push(rep);
                    from = g;
                    if frac == 1.0 {
                        break;
                    }
                    // the rest of the change, from here
                    frac = 1.0;
                }
                Err(ProblemError::NoConvergence { .. } | ProblemError::Inverted(_))
                    if frac > 1.0 / 16.0 =>
                {
                    frac /= 2.0;
                }
                Err(e) => return Err(e),
            }
        }
        self.gamma = target;
        Ok(())
    }
}

/// What the run's samples (every `--output-every`) gather for the maps and
/// the summary.
struct Record {
    times: Vec<f64>,
    /// Per probe, p_i and p at each sample.
    pi_map: Vec<Vec<f64>>,
    p_map: Vec<Vec<f64>>,
    jmin: f64,
    jmax: f64,
    /// The 1st percentile's least and the 99th's greatest over the samples.
    j01: f64,
    j99: f64,
    umax: f64,
    /// Per cell, the least and greatest of its mean pressure.
    pcell_range: Vec<(f64, f64)>,
}

impl Record {
    fn new(probes: usize, cells: usize) -> Record {
        Record {
            times: Vec::new(),
            pi_map: vec![Vec::new(); probes],
            p_map: vec![Vec::new(); probes],
            jmin: f64::INFINITY,
            jmax: 0.0,
            j01: f64::INFINITY,
            j99: f64::NEG_INFINITY,
            umax: 0.0,
            pcell_range: vec![(f64::INFINITY, f64::NEG_INFINITY); cells],
        }
    }

    /// The sample at time `t` of the state `x`, with the probes' readings `r`.
    fn sample(&mut self, case: &MechCase, x: &[f64], t: f64, r: &[manometry::Reading]) {
        self.times.push(t);
        for (k, q) in r.iter().enumerate() {
            self.pi_map[k].push(q.p_i);
            self.p_map[k].push(q.p);
        }
        let jac: Vec<f64> = (0..case.problem.n_cells())
            .map(|c| case.problem.deformation(x, c).determinant())
            .collect();
        for &j in &jac {
            self.jmin = self.jmin.min(j);
            self.jmax = self.jmax.max(j);
        }
        let [lo, hi] = super::mech::j_percentiles(&jac);
        self.j01 = self.j01.min(lo);
        self.j99 = self.j99.max(hi);
        self.umax = case
            .problem
            .displacements(x)
            .iter()
            .map(|u| u.norm())
            .fold(self.umax, f64::max);
        let pn = case.problem.pressures(x);
        for (c, t4) in case.cm.tets.iter().enumerate() {
            let pc = t4.iter().map(|&v| pn[v as usize]).sum::<f64>() / 4.0;
            self.pcell_range[c].0 = self.pcell_range[c].0.min(pc);
            self.pcell_range[c].1 = self.pcell_range[c].1.max(pc);
        }
    }

    /// `manometry.png`, the space–time maps of p_i and p (none without
    /// probes), in `dir`; the maps' ranges of p_i and of p.
    fn write_maps(&self, dir: &Path, probe_s: &[f64]) -> Result<((f64, f64), (f64, f64))> {
        let range = |m: &[Vec<f64>]| {
            let v = m.iter().flatten().copied().filter(|x| x.is_finite());
            let (lo, hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            });
            if lo < hi {
                (lo, hi)
            } else {
                (lo - 0.5, lo + 0.5)
            }
        };
        let (a, b) = range(&self.pi_map);
        let (c, d) = range(&self.p_map);
        if self.pi_map.is_empty() {
            return Ok(((a, b), (c, d)));
        }
        let img = stages::preview::Image::stack(vec![
            stages::preview::space_time_map(
                "P_I: LAME INTRALUMINAL PRESSURE",
                &self.pi_map,
                &self.times,
                probe_s,
                a,
                b,
                "KPA",
            ),
            stages::preview::space_time_map(
                "P: HYDROSTATIC PRESSURE",
                &self.p_map,
                &self.times,
                probe_s,
                c,
                d,
                "KPA",
            ),
        ]);
        let png = dir.join("manometry.png");
        let f = std::fs::File::create(&png).map_err(|e| Error::io("cannot create", &png, e))?;
        img.write_png(std::io::BufWriter::new(f))
            .map_err(|e| Error::writing(&png, &e))?;
        Ok(((a, b), (c, d)))
    }

    /// Every p_i sample with its probe's region: a sensor is over a region
    /// when one of its cells is in it (a coarse mesh has one cell through
    /// the wall, and a lumen-side patch's nodes touch healthy cells below
    /// it too).
    fn p_i_by_sensor_region(&self, case: &MechCase) -> (Vec<String>, Vec<f64>) {
        let sensor_region: Vec<String> = case
            .sensors
            .iter()
            .map(|s| {
                s.cells
                    .iter()
                    .map(|&c| &case.region[c])
                    .find(|r| r.as_str() != "wall")
                    .or_else(|| s.cells.first().map(|&c| &case.region[c]))
                    .cloned()
                    .unwrap_or_default()
            })
            .collect();
        sensor_region
            .iter()
            .zip(&self.pi_map)
            .flat_map(|(r, v)| v.iter().map(move |x| (r.clone(), *x)))
            .unzip()
    }

    /// Each cell's least and greatest mean pressure, with its region.
    fn p_by_cell_region(&self, case: &MechCase) -> (Vec<String>, Vec<f64>) {
        let region2: Vec<String> = case
            .region
            .iter()
            .flat_map(|r| [r.clone(), r.clone()])
            .collect();
        let pflat: Vec<f64> = self
            .pcell_range
            .iter()
            .flat_map(|(a, b)| [*a, *b])
            .collect();
        (region2, pflat)
    }
}

impl Record {
    /// The summary's figures of the run's mechanics (J, displacements,
    /// pressures by region, the maps' ranges `maps`) and its warnings, said
    /// to `ui` too.
    fn summary(
        &self,
        case: &MechCase,
        x: &[f64],
        ((a, b), (c, d)): ((f64, f64), (f64, f64)),
        ui: &Ui,
    ) -> serde_json::Map<String, serde_json::Value> {
        let warnings: Vec<String> = super::mech::volume_not_held(&case.cm, [self.j01, self.j99])
            .into_iter()
            .collect();
        for w in &warnings {
            ui.note(&format!(
                "solve em: {w} (the extremes of those over the run)"
            ));
        }
        let (pr, pv) = self.p_i_by_sensor_region(case);
        let (region2, pflat) = self.p_by_cell_region(case);
        let v = json!({
            "max_displacement_cm": self.umax,
            "J_range": [self.jmin, self.jmax],
            "J_percentiles_1_99": [self.j01, self.j99],
            "warnings": warnings,
            "p_i_range_by_region_kpa": ranges_by_region(&pr, &pv),
            "p_range_by_region_kpa": ranges_by_region(&region2, &pflat),
            "displacement_by_region_cm": displacement_by_region(case, x),
            "manometry_map_ranges_kpa": {"p_i": [a, b], "p": [c, d]},
        });
        match v {
            serde_json::Value::Object(m) => m,
            _ => serde_json::Map::new(),
        }
    }
}

/// A frame of the run (`frames/em_NNNNNN.vtu`, with u_s and γ besides the
/// mechanics' fields) in `dir`, added to `frames`.
fn em_frame(
    case: &MechCase,
    x: &[f64],
    gamma: &[f64],
    us: &[f64],
    dir: &Path,
    t: f64,
    frames: &mut Vec<(f64, String)>,
) -> Result<()> {
    let name = format!("frames/em_{:06}.vtu", frames.len());
    let extra = vec![
        Field {
            name: "u_s".into(),
            location: Location::Point,
            components: 1,
            data: us.to_vec(),
        },
        Field {
            name: "gamma".into(),
            location: Location::Cell,
            components: 1,
            data: case.problem.cell_mean(gamma),
        },
    ];
    write_frame_vtu(case, x, extra, dir, name, t, frames)
}

/// The activation the mechanics is solved for at time `t`: γ of the EP's
/// u_s, ramped up from 0 over `--ramp` seconds after the start.
fn activation_target(case: &MechCase, u_s: &[f64], t: f64, o: &EmOptions) -> Vec<f64> {
    let ramp = if o.ramp > 0.0 {
        ((t - o.t_start) / o.ramp).min(1.0)
    } else {
        1.0
    };
    case.problem
        .gamma_of(u_s)
        .iter()
        .map(|g| g * ramp)
        .collect()
}

/// One row of `probes.csv`: t, then p_i, p and u_r of each probe (the
/// readings `r`), then u_s at each probe's node.
fn probe_row(t: f64, r: &[manometry::Reading], case: &MechCase, u_s: &[f64]) -> String {
    let us: Vec<f64> = case.sensors.iter().map(|s| u_s[s.node]).collect();
    let row: Vec<String> = r
        .iter()
        .map(|q| q.p_i)
        .chain(r.iter().map(|q| q.p))
        .chain(r.iter().map(|q| q.u_r))
        .chain(us.iter().copied())
        .map(|v| v.to_string())
        .collect();
    ep_run::csv_line(t, &row)
}

/// What the summary says of a run besides its mechanics' figures.
struct RunFacts {
    complete: bool,
    start_step: u64,
    /// The last step taken.
    done: u64,
    options: serde_json::Value,
    model: serde_json::Value,
    activation: Activation,
    ep_seconds: f64,
    setup_seconds: f64,
    wall_seconds: f64,
}

impl RunFacts {
    /// `summary.json`.
    fn summary(
        self,
        o: &EmOptions,
        case: &MechCase,
        mech: &MechState,
        rec: &Record,
        maps: ((f64, f64), (f64, f64)),
        ui: &Ui,
    ) -> serde_json::Value {
        let coupled = mech.reports.len().max(1) as f64;
        let newton_json = newton_summary(&mech.reports);
        let per_step = |k: &str| newton_json["seconds"][k].as_f64().unwrap_or(0.0) / coupled;
        let mut summary = json!({
            "complete": self.complete,
            "t_start_s": o.t_start,
            "t_reached_s": self.done as f64 * o.dt,
            "ep_steps": self.done - self.start_step,
            "mechanics_solves": mech.reports.len(),
            "nodes": case.cm.vertices.len(),
            "cells": case.cm.tets.len(),
            "unknowns": case.problem.space().len(),
            "factor_nonzeros": case.problem.factor_nonzeros(),
            "factor_values": case.problem.factor_values(),
            "options": self.options,
            "model": self.model,
            "activation": self.activation,
            "seconds_per_coupled_step": {
                "assembly": per_step("assembly"),
                "factorisation": per_step("factorisation"),
                "solves": per_step("solves"),
                "ep": self.ep_seconds / coupled,
            },
            "newton": newton_json,
            "thinned_cells_membrane": case.membrane,
            "probe_s": case.probe_s,
            "setup_seconds": self.setup_seconds,
            "wall_seconds": self.wall_seconds,
        });
        for (k, v) in rec.summary(case, &mech.x, maps, ui) {
            summary[k] = v;
        }
        summary
    }
}

/// The EP tissue at `--t-start` (see [`start_tissue`]), said of a case

/// The EP state to start from (`--from` at `--t-start`), checked against
/// the bundle's node count, and its description; None from rest.
fn em_checkpoint(
    o: &EmOptions,
    bundle: &Path,
    ui: &Ui,
) -> Result<Option<(gut_solver::ep::Checkpoint, String)>> {
    let n_nodes = crate::check::read_manifest(bundle)
        .map(|m| m.counts.nodes)
        .unwrap_or(0);
    match &o.from {
        Some(f) => Ok(Some(load_checkpoint(
            f,
            Some(o.t_start),
            o.dt,
            n_nodes,
            ui,
        )?)),
        None => Ok(None),
    }
}

/// without probes that its manometry is left out.
#[allow(clippy::too_many_arguments)]
fn em_start(
    case: &MechCase,
    bundle: &Path,
    model: Aliev,
    start: Option<(gut_solver::ep::Checkpoint, String)>,
    start_step: u64,
    o: &EmOptions,
    ui: &Ui,
    stop: &AtomicBool,
) -> Result<Tissue> {
    if case.sensors.is_empty() {
        note_no_probes(
            ui,
            bundle,
            "em",
            "the manometry traces and maps (p_i, p at the probes)",
        );
    }
    let mut tissue = em_tissue(case, model, o)?;
    start_tissue(&mut tissue, start, start_step, o, ui, stop)?;
    Ok(tissue)
}

pub fn solve_em(dir: &Path, o: &EmOptions, ui: Ui) -> Result<Outcome> {
    check_options(o)?;
    let opened = open_bundle(dir, &ui)?;
    let bundle = opened.bundle.clone();
    let (model, model_json) = model(&bundle, &[])?;
    let mut act = activation(&bundle)?;
    act.literal = o.literal_gamma;
    let (pressure, pressure_from) = luminal_pressure(&bundle, o.pressure, 0.0)?;
    let start_step = (o.t_start / o.dt).round() as u64;
    let end_step = (o.t_end / o.dt).round() as u64;
    let start = em_checkpoint(o, &bundle, &ui)?;
    let options_json = options_json(
        o,
        pressure,
        pressure_from,
        start.as_ref().map(|s| s.1.clone()),
    );
    let activation_json = serde_json::to_value(act).map_err(|e| Error::internal(e.to_string()))?;
    let mut solve = match Solve::key(
        opened,
        "em",
        EM_VERSION,
        vec![
            ("model", model_json.clone()),
            ("activation", activation_json),
            ("options", options_json.clone()),
        ],
        &o.results,
        &ui,
    )? {
        Keyed::Cached(done) => return Ok(done),
        Keyed::New(solve) => solve,
    };
    let t0 = std::time::Instant::now();
    let mut case: MechCase = mech_case(&bundle, o.springs, o.stab, o.bulk, act, o.thinned)?;
    case.problem.set_gamma_at(o.gamma_at);
    solve.release();
    let stop = ctrl_c();
    let mut tissue = em_start(&case, &bundle, model, start, start_step, o, &ui, &stop)?;
    let setup_seconds = t0.elapsed().as_secs_f64();
    let tmp = solve.begin(&["frames"])?;
    let pcsv = tmp.join("probes.csv");
    let ns = case.sensors.len();
    let mut pw = open_probes(&pcsv, "t", &["pi", "p", "ur", "us"], ns)?;
    let io = |e: std::io::Error| Error::io("cannot write", &pcsv, e);
    let every = ((o.output_every / o.dt).round() as u64).max(1);
    let frame_every = o.frames_every.map(|f| ((f / o.dt).round() as u64).max(1));
    let mut frames: Vec<(f64, String)> = Vec::new();
    let mut mech = MechState::new(&case.problem);
    let newton = Newton {
        single_precision: o.single_factor,
        ..Newton::time_stepping()
    };
    let mut ep_seconds = 0.0;
    let mut rec = Record::new(ns, case.problem.n_cells());
    let pb = ui.stage_progress("solve em".into());
    let mut done = start_step;
    let mut failure: Option<Error> = None;
    if frame_every.is_some() {
        em_frame(
            &case,
            &mech.x,
            &mech.gamma,
            &tissue.state.u_s,
            &tmp,
            o.t_start,
            &mut frames,
        )?;
    }
    for step in start_step + 1..=end_step {
        let t = step as f64 * o.dt;
        let te = std::time::Instant::now();
        tissue.step();
        ep_seconds += te.elapsed().as_secs_f64();
        if let Some(what) = ep_run::out_of_range(&tissue.state, 64) {
            return Err(Error::input(format!(
                "the EP became unstable at t = {t:.2} s ({what}); take a smaller --dt"
            )));
        }
        if (step - start_step) % o.mech_every == 0 || step == end_step {
            let target = activation_target(&case, &tissue.state.u_s, t, o);
            if let Err(e) = mech.step(&mut case.problem, target, pressure, &newton) {
                failure = Some(Error::input(format!(
                    "the mechanics failed at t = {t:.2} s: {}",
                    case_problem_error(&case, e)
                )));
                break;
            }
        }
        if step % every == 0 || step == end_step {
            let r = super::mech::readings_at(&case, &mech.x);
            writeln!(pw, "{}", probe_row(t, &r, &case, &tissue.state.u_s)).map_err(io)?;
            rec.sample(&case, &mech.x, t, &r);
            stages::progress::Progress::step(
                &pb,
                &format!("t = {t:.1} s"),
                step - start_step,
                end_step - start_step,
            );
        }
        if frame_every.is_some_and(|f| (step - start_step) % f == 0) {
            em_frame(
                &case,
                &mech.x,
                &mech.gamma,
                &tissue.state.u_s,
                &tmp,
                t,
                &mut frames,
            )?;
        }
        done = step;
        if stop.load(Ordering::SeqCst) {
            break;
        }
    }
    pb.finish();
    pw.flush().map_err(io)?;
    drop(pw);
    write_pvd(&tmp.join("em.pvd"), &frames)?;
    let complete = done == end_step;
    let maps = rec.write_maps(&tmp, &case.probe_s)?;
    let wall = t0.elapsed().as_secs_f64();
    let run = RunFacts {
        complete,
        start_step,
        done,
        options: options_json,
        model: model_json,
        activation: act,
        ep_seconds,
        setup_seconds,
        wall_seconds: wall,
    };
    let summary = run.summary(o, &case, &mech, &rec, maps, &ui);
    solve.finish(
        wall,
        complete,
        summary,
        failure,
        &format!("t = {:.1} s", done as f64 * o.dt),
        &ui,
    )
}
