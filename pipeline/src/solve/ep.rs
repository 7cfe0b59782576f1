//! `pipeline solve --physics ep`: the two-layer slow-wave
//! electrophysiology (SPEC §4.1) on a bundle.

use super::*;

/// The options, checked before anything is read.
fn check_options(o: &Options) -> Result<()> {
    for (name, v, lo) in [
        ("--dt", o.dt, 0.0),
        ("--t-end", o.t_end, 0.0),
        ("--output-every", o.output_every, 0.0),
    ] {
        if !(v > lo && v.is_finite()) {
            return Err(Error::input(format!(
                "{name} {v}: must be a positive number of seconds"
            )));
        }
    }
    let steps_f = (o.t_end / o.dt).round();
    if steps_f > o.max_steps as f64 {
        return Err(Error::input(format!(
            "--t-end {:?} / --dt {:?} is {steps_f:.3e} time steps, more than --max-steps {}; \
             check the two values, or raise --max-steps to run it on purpose",
            o.t_end, o.dt, o.max_steps
        )));
    }
    if let Some(f) = o.frames_every {
        if !(f >= o.output_every && f.is_finite()) {
            return Err(Error::input(format!(
                "--frames-every {f}: must be at least --output-every ({})",
                o.output_every
            )));
        }
    }
    if o.output_every < o.dt {
        return Err(Error::input(format!(
            "--output-every {} is shorter than --dt {}",
            o.output_every, o.dt
        )));
    }
    if let Some(c) = o.checkpoint_every {
        if !(c >= o.dt && c.is_finite()) {
            return Err(Error::input(format!(
                "--checkpoint-every {c}: must be at least --dt ({})",
                o.dt
            )));
        }
    }
    check_results_option(&o.results)
}

/// The checkpoint to start from (`--from`; None: rest), recorded in the
/// key's options.
fn start_from(
    o: &Options,
    bundle: &Path,
    options_json: &mut serde_json::Value,
    ui: &Ui,
) -> Result<Option<gut_solver::ep::Checkpoint>> {
    let n_nodes = crate::check::read_manifest(bundle)
        .map(|m| m.counts.nodes)
        .unwrap_or(0);
    Ok(match &o.from {
        Some(f) => {
            let (cp, sha) = load_checkpoint(f, o.t_start, o.dt, n_nodes, ui)?;
            if !(o.t_end > cp.t()) {
                return Err(Error::input(format!(
                    "--t-end {} is not after the checkpoint's t = {} s",
                    o.t_end,
                    cp.t()
                )));
            }
            options_json["t_start"] = json!(cp.t());
            options_json["from_checkpoint"] = json!(sha);
            Some(cp)
        }
        None if o.t_start.is_some_and(|t| t != 0.0) => {
            return Err(Error::input(
                "--t-start needs --from, the checkpoint (or results directory) to start from",
            ))
        }
        None => None,
    })
}

/// `us_map.png`, the space–time map of u_s along the probes, in `dir`
/// (none without probes).
fn write_us_map(dir: &Path, us_trace: &[Vec<f64>], times: &[f64], probe_s: &[f64]) -> Result<()> {
    if probe_s.is_empty() {
        return Ok(());
    }
    let img = stages::preview::space_time_map(
        "U_S ALONG THE PROBES",
        us_trace,
        times,
        probe_s,
        -0.4,
        1.0,
        "",
    );
    let png = dir.join("us_map.png");
    let f = std::fs::File::create(&png).map_err(|e| Error::io("cannot create", &png, e))?;
    img.write_png(std::io::BufWriter::new(f))
        .map_err(|e| Error::writing(&png, &e))
}

/// The summary's entrainment, frequencies and conduction velocity.
fn analysis_json(an: &ep_run::Analysis) -> serde_json::Value {
    json!({
        "entrained_at_s": an.entrained_at,
        "entrainment": {
            "definition": format!(
                "the first output time from which the relative spread (max − min) / mean of \
                 the probes' frequencies, each over the {WINDOW:.0} s window before it, stays \
                 below the tolerance to the end of the run"
            ),
            "spread_1_percent": { "tolerance": SPREAD, "entrained_at_s": an.entrained_at },
            "spread_0.1_percent": { "tolerance": SPREAD_FINE, "entrained_at_s": an.entrained_at_fine },
        },
        "frequency_cpm": an.frequency,
        "frequency_spread_at_end": an.spread_at_end,
        "proximal_intrinsic_cpm": an.proximal_intrinsic,
        "probe_frequency_cpm_at_end": an.last,
        "cv_cm_per_s": an.cv,
        "cv_probes": an.cv_probes,
        "cv_distance_cm": an.cv_distance,
        "cv_definition": "distance along s between the probes' nodes over the time the same wave (tracked probe by probe) takes between them; the last wave that crossed both",
        "cv_profile": an.cv_profile.iter().map(|(s, v)| json!({"s_cm": s, "cv_cm_per_s": v})).collect::<Vec<_>>(),
    })
}

/// The EP from `start_step` to `--t-end`: probe rows into `pw` (the file

/// The run's options as its key and summary record them. Options added
/// later appear only when given: a default run keeps the summary (and the
/// recorded digests) it always had.
fn ep_options_json(o: &Options) -> serde_json::Value {
    let mut options_json = json!({
        "physics": "ep", "t_end": o.t_end, "dt": o.dt, "output_every": o.output_every,
        "mass": o.mass, "factor": o.precision, "frames_every": o.frames_every,
    });
    if let Some(c) = o.checkpoint_every {
        options_json["checkpoint_every"] = json!(c);
    }
    options_json
}

/// `frequency.csv` and `us_map.png` of the analysed traces.
fn write_analysis(
    tmp: &Path,
    an: &ep_run::Analysis,
    us_trace: &[Vec<f64>],
    times: &[f64],
    probe_s: &[f64],
) -> Result<()> {
    let fpath = tmp.join("frequency.csv");
    let mut fcsv = Vec::new();
    ep_run::write_frequency_csv(an, &mut fcsv)
        .and_then(|_| std::fs::write(&fpath, fcsv))
        .map_err(|e| Error::io("cannot write", &fpath, e))?;
    write_us_map(tmp, us_trace, times, probe_s)
}

/// `pcsv`), frames and checkpoints through `obs`, and the traces.
fn run_tissue(
    tissue: &mut Tissue,
    o: &Options,
    start_step: u64,
    probe_node: &[usize],
    pw: &mut std::io::BufWriter<std::fs::File>,
    obs: &mut Frames,
    pcsv: &Path,
) -> Result<ep_run::Traces> {
    let run = ep_run::RunOptions {
        t_end: o.t_end,
        dt: o.dt,
        output_every: o.output_every,
        frames_every: o.frames_every,
        start_step,
        checkpoint_every: o
            .checkpoint_every
            .map(|c| ((c / o.dt).round() as u64).max(1)),
    };
    let traces = ep_run::run(tissue, &run, probe_node, pw, obs);
    obs.pb.finish();
    match traces {
        Ok(t) => Ok(t),
        Err(ep_run::RunError::Unstable { t, what }) => Err(Error::input(format!(
                "the solution became unstable at t = {t:.2} s ({what}); take a smaller --dt than {} (0.1 s is stable on the templates' meshes)",
                o.dt
            ))),
        Err(ep_run::RunError::Io(e)) => Err(obs
            .failed
            .take()
            .unwrap_or_else(|| Error::io("cannot write", pcsv, e))),
    }
}

pub fn solve_ep(dir: &Path, o: &Options, ui: Ui) -> Result<Outcome> {
    // the options first: a bad one is reported before anything is read
    check_options(o)?;
    let opened = open_bundle(dir, &ui)?;
    let bundle = opened.bundle.clone();
    let (model, model_json) = model(&bundle, &o.sets)?;
    let mut options_json = ep_options_json(o);
    let start = start_from(o, &bundle, &mut options_json, &ui)?;
    let mut solve = match Solve::key(
        opened,
        "ep",
        EP_VERSION,
        vec![
            ("model", model_json.clone()),
            ("options", options_json.clone()),
        ],
        &o.results,
        &ui,
    )? {
        Keyed::Cached(done) => return Ok(done),
        Keyed::New(solve) => solve,
    };
    let key = solve.key_digest();
    // the case
    let cm = crate::check::read_case_mesh(&bundle)?;
    let eps_i = field(&cm, "epsilon_i", Location::Point)?.to_vec();
    let d_scale = field(&cm, "d_scale", Location::Cell)?;
    let rho = field(&cm, "reaction_scale", Location::Cell)?;
    let probes = probes(&bundle)?;
    solve.release();
    if probes.is_empty() {
        note_no_probes(
            &ui,
            &bundle,
            "ep",
            "the probe traces, frequencies, entrainment and CV",
        );
    }
    let probe_node = probe_nodes(&cm, &probes);
    let p1 = P1::new(&cm.vertices, &cm.tets)
        .map_err(|e| Error::input(format!("the bundle's mesh cannot be used: {e}")))?;
    let t_setup = std::time::Instant::now();
    let mut tissue = Tissue::new(
        &p1,
        model,
        o.dt,
        o.mass,
        o.precision,
        eps_i.clone(),
        d_scale,
        rho,
    )
    .map_err(|e| Error::internal(format!("cannot factor the diffusion matrices: {e}")))?;
    let setup_seconds = t_setup.elapsed().as_secs_f64();
    let start_step = start.as_ref().map_or(0, |c| c.step);
    if let Some(cp) = start {
        tissue.state = cp.state;
    }
    let tmp = solve.begin(&["frames", CHECKPOINTS])?;
    let stop = ctrl_c();
    let np = probes.len();
    let pcsv = tmp.join("probes.csv");
    let mut pw = std::io::BufWriter::new(
        std::fs::File::create(&pcsv).map_err(|e| Error::io("cannot create", &pcsv, e))?,
    );
    let mut obs = Frames {
        mesh: CaseMesh {
            fields: vec![],
            ..cm.clone()
        },
        dir: tmp.clone(),
        written: Vec::new(),
        pb: ui.stage_progress("solve ep".into()),
        stop: stop.clone(),
        failed: None,
        dt: o.dt,
        checkpoints: Vec::new(),
    };
    let traces = run_tissue(
        &mut tissue,
        o,
        start_step,
        &probe_node,
        &mut pw,
        &mut obs,
        &pcsv,
    )?;
    drop(pw);
    let frames = obs.written;
    let (times, us_trace, cross_s, cross_i) =
        (&traces.times, &traces.us, &traces.cross_s, &traces.cross_i);
    let done = traces.done;
    let wall = traces.wall_seconds;
    let t_reached = done as f64 * o.dt;
    let complete = traces.complete();
    write_pvd(&tmp.join("ep.pvd"), &frames)?;
    // frequency per probe over a sliding window, entrainment, CV
    let probe_s: Vec<f64> = probes.iter().map(|p| p.1).collect();
    // distances between probes are those of the nodes sampled, along s
    let s_field = field(&cm, "s", Location::Point)?;
    let node_s: Vec<f64> = probe_node.iter().map(|&v| s_field[v]).collect();
    let an = ep_run::analyse(&traces, &node_s, &model, &eps_i, o.dt);
    write_analysis(&tmp, &an, us_trace, times, &probe_s)?;
    let summary = json!({
        "key": key,
        "complete": complete,
        "t_reached_s": t_reached,
        "steps": done,
        "nodes": cm.vertices.len(),
        "cells": cm.tets.len(),
        "probes": np,
        "options": options_json,
        "model": model_json,
        "threshold": THRESHOLD,
        "frequency_window_s": WINDOW,
        "entrainment_spread": SPREAD,
        "initial_state": if start_step > 0 { "a checkpoint (--from)" } else { "rest: u = v = 0 at every node" },
        "wall_seconds": wall,
        "setup_seconds": setup_seconds,
        "steps_per_second": done as f64 / wall.max(1e-9),
        "solve_seconds": tissue.solve_seconds,
        "reaction_seconds": tissue.reaction_seconds,
        "probe_s": probe_s,
        "probe_node_s": node_s,
        "crossings_s": cross_s,
        "icc_crossings": cross_i.iter().map(|c| c.len()).collect::<Vec<_>>(),
    });
    let mut summary = summary;
    if let (Some(m), serde_json::Value::Object(a)) = (summary.as_object_mut(), analysis_json(&an)) {
        m.extend(a);
    }
    if start_step > 0 {
        summary["t_start_s"] = json!(start_step as f64 * o.dt);
    }
    if !obs.checkpoints.is_empty() {
        summary["checkpoints_s"] = json!(obs.checkpoints);
    }
    solve.finish(
        wall,
        complete,
        summary,
        None,
        &format!("t = {t_reached:.1} s"),
        &ui,
    )
}

/// Writes the state frames as VTU files beside the probes, and shows the
/// loop's progress.
struct Frames {
    mesh: CaseMesh,
    dir: PathBuf,
    written: Vec<(f64, String)>,
    pb: crate::ui::StageProgress,
    stop: Arc<AtomicBool>,
    /// The error of a frame that could not be written, with its file.
    failed: Option<Error>,
    dt: f64,
    /// Times of the checkpoints written.
    checkpoints: Vec<f64>,
}

impl ep_run::Observer for Frames {
    fn frame(&mut self, t: f64, st: &State) -> std::io::Result<()> {
        let name = format!("frames/ep_{:06}.vtu", self.written.len());
        self.mesh.fields = [
            ("u_s", &st.u_s),
            ("v_s", &st.v_s),
            ("u_i", &st.u_i),
            ("v_i", &st.v_i),
        ]
        .iter()
        .map(|(n, d)| Field {
            name: n.to_string(),
            location: Location::Point,
            components: 1,
            data: (*d).clone(),
        })
        .collect();
        let p = self.dir.join(&name);
        let written = std::fs::File::create(&p)
            .map_err(|e| Error::io("cannot create", &p, e))
            .and_then(|f| {
                self.mesh
                    .write_vtu(std::io::BufWriter::new(f))
                    .map_err(|e| Error::writing(&p, &e))
            });
        if let Err(e) = written {
            let msg = e.to_string();
            self.failed = Some(e);
            return Err(std::io::Error::other(msg));
        }
        self.written.push((t, name));
        Ok(())
    }

    fn checkpoint(&mut self, step: u64, st: &State) -> std::io::Result<()> {
        let p = self.dir.join(checkpoint_name(step));
        let cp = gut_solver::ep::Checkpoint {
            step,
            dt: self.dt,
            state: st.clone(),
        };
        let mut b = Vec::new();
        cp.write(&mut b)?;
        if let Err(e) = std::fs::write(&p, b) {
            let msg = format!("cannot write `{}`: {e}", p.display());
            self.failed = Some(Error::io("cannot write", &p, e));
            return Err(std::io::Error::other(msg));
        }
        self.checkpoints.push(cp.t());
        Ok(())
    }

    fn progress(&mut self, step: u64, steps: u64, t: f64) {
        stages::progress::Progress::step(&self.pb, &format!("t = {t:.1} s"), step, steps);
    }

    fn stop(&self) -> bool {
        self.stop.load(Ordering::SeqCst)
    }
}
