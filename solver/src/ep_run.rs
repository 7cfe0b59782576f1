//! The EP time loop on a tissue, and the analysis of its probe traces:
//! frequency over a sliding window, entrainment, conduction velocity.
//!
//! The loop writes the probe table through `io::Write` and hands frames
//! and progress to an [`Observer`]; it never opens a file.

use crate::ep::{self, Aliev, State, Tissue};
use std::io::Write;

/// Threshold of the upstroke that times a slow wave.
pub const THRESHOLD: f64 = 0.5;
/// Sliding window of the frequency estimate, s.
pub const WINDOW: f64 = 60.0;
/// Entrainment: the probes' frequencies within this relative spread, and
/// staying within it to the end of the run.
pub const SPREAD: f64 = 0.01;
/// The tighter tolerance, which matches the reference's "constant frequency
/// from about 550 s" (SPEC §4.1).
pub const SPREAD_FINE: f64 = 0.001;
/// The physical range of the model's variables: the Aliev potentials stay
/// within about [-0.3, 1.3] and the recovery variables within [0, 10]; a
/// value outside these wider bounds means the time step is unstable.
pub const U_RANGE: (f64, f64) = (-2.0, 3.0);
pub const V_RANGE: (f64, f64) = (-5.0, 50.0);

/// How long and how often.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    pub t_end: f64,
    pub dt: f64,
    pub output_every: f64,
    /// Interval of the state frames, s (None: no frames); rounded to a
    /// multiple of `output_every`, so that frames fall on output times.
    pub frames_every: Option<f64>,
    /// The step the tissue's state was taken after (0: from rest); the run
    /// continues with step `start_step + 1`, at t = (start_step + 1)·dt.
    pub start_step: u64,
    /// Hand the state to [`Observer::checkpoint`] every this many steps.
    pub checkpoint_every: Option<u64>,
}

/// What the loop tells its caller as it goes.
pub trait Observer {
    /// The whole state at output time `t` (every `frames_every`, and at 0).
    fn frame(&mut self, t: f64, state: &State) -> std::io::Result<()>;
    /// The state after `step` (every `checkpoint_every` steps).
    fn checkpoint(&mut self, _step: u64, _state: &State) -> std::io::Result<()> {
        Ok(())
    }
    /// Progress at an output time.
    fn progress(&mut self, _step: u64, _steps: u64, _t: f64) {}
    /// Whether to stop after this step (an interrupt).
    fn stop(&self) -> bool {
        false
    }
}

/// Why the loop stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("the solution became unstable at t = {t:.2} s ({what})")]
    Unstable { t: f64, what: String },
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// The traces a run leaves: output times, u_s at each probe, and the
/// upstroke times of both layers at each probe.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Traces {
    pub steps: u64,
    /// Steps done (fewer than `steps` when stopped).
    pub done: u64,
    pub times: Vec<f64>,
    pub us: Vec<Vec<f64>>,
    pub cross_s: Vec<Vec<f64>>,
    pub cross_i: Vec<Vec<f64>>,
    pub wall_seconds: f64,
}

impl Traces {
    pub fn complete(&self) -> bool {
        self.done == self.steps
    }
}

/// The first variable outside its physical range among the first `n`
/// nodes, described.
pub fn out_of_range(st: &State, n: usize) -> Option<String> {
    let fields = [
        ("u_s", &st.u_s, U_RANGE),
        ("u_i", &st.u_i, U_RANGE),
        ("v_s", &st.v_s, V_RANGE),
        ("v_i", &st.v_i, V_RANGE),
    ];
    for (name, data, (lo, hi)) in fields {
        if let Some((i, x)) = data
            .iter()
            .take(n)
            .enumerate()
            .find(|(_, x)| !(**x >= lo && **x <= hi))
        {
            return Some(format!(
                "{name} = {x:.3e} at node {i}, outside its physical range [{lo}, {hi}]"
            ));
        }
    }
    None
}

/// Step `tissue` to `o.t_end`, writing the probes' u_s and u_i at every
/// output time to `probe_csv` (a header `t,us_0,…,ui_0,…` first).
pub fn run(
    tissue: &mut Tissue,
    o: &RunOptions,
    probe_node: &[usize],
    probe_csv: &mut dyn Write,
    obs: &mut dyn Observer,
) -> Result<Traces, RunError> {
    let steps = (o.t_end / o.dt).round() as u64;
    let every = ((o.output_every / o.dt).round() as u64).max(1);
    let np = probe_node.len();
    let header: Vec<String> = (0..np)
        .map(|p| format!("us_{p}"))
        .chain((0..np).map(|p| format!("ui_{p}")))
        .collect();
    writeln!(probe_csv, "{}", csv_line("t", &header))?;
    let mut tr = Traces {
        steps,
        us: vec![Vec::new(); np],
        cross_s: vec![Vec::new(); np],
        cross_i: vec![Vec::new(); np],
        ..Default::default()
    };
    let mut prev_s: Vec<f64> = probe_node.iter().map(|&v| tissue.state.u_s[v]).collect();
    let mut prev_i: Vec<f64> = probe_node.iter().map(|&v| tissue.state.u_i[v]).collect();
    let t0 = std::time::Instant::now();
    let frame_every = o
        .frames_every
        .map(|f| ((f / o.output_every).round() as u64).max(1) * every);
    if frame_every.is_some() {
        obs.frame(o.start_step as f64 * o.dt, &tissue.state)?;
    }
    tr.done = o.start_step.min(steps);
    for step in o.start_step + 1..=steps {
        tissue.step();
        let t = step as f64 * o.dt;
        for (p, &v) in probe_node.iter().enumerate() {
            let (us, ui) = (tissue.state.u_s[v], tissue.state.u_i[v]);
            for (prev, now, list) in [
                (&mut prev_s[p], us, &mut tr.cross_s[p]),
                (&mut prev_i[p], ui, &mut tr.cross_i[p]),
            ] {
                list.extend(ep::upward_crossing(t, o.dt, *prev, now, THRESHOLD));
                *prev = now;
            }
        }
        // every step a cheap look at a few nodes, at every output the whole
        // state: any variable outside its physical range is an unstable step
        let look = if step % every == 0 { usize::MAX } else { 64 };
        if let Some(what) = out_of_range(&tissue.state, look) {
            return Err(RunError::Unstable { t, what });
        }
        if step % every == 0 {
            let row: Vec<String> = probe_node
                .iter()
                .map(|&v| format!("{}", tissue.state.u_s[v]))
                .chain(
                    probe_node
                        .iter()
                        .map(|&v| format!("{}", tissue.state.u_i[v])),
                )
                .collect();
            writeln!(probe_csv, "{}", csv_line(t, &row))?;
            tr.times.push(t);
            for (p, &v) in probe_node.iter().enumerate() {
                tr.us[p].push(tissue.state.u_s[v]);
            }
            if frame_every.is_some_and(|f| step % f == 0) {
                obs.frame(t, &tissue.state)?;
            }
            obs.progress(step, steps, t);
        }
        if o.checkpoint_every.is_some_and(|c| c > 0 && step % c == 0) {
            obs.checkpoint(step, &tissue.state)?;
        }
        tr.done = step;
        if obs.stop() {
            break;
        }
    }
    probe_csv.flush()?;
    tr.wall_seconds = t0.elapsed().as_secs_f64();
    Ok(tr)
}

/// What the traces say.
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    /// Times of the frequency estimates (output times from one window on).
    pub ftimes: Vec<f64>,
    /// `freq[p][k]`: probe p's frequency (cpm) at `ftimes[k]`.
    pub freq: Vec<Vec<Option<f64>>>,
    /// First time from which the spread stays below [`SPREAD`].
    pub entrained_at: Option<f64>,
    /// The same for [`SPREAD_FINE`].
    pub entrained_at_fine: Option<f64>,
    /// Each probe's frequency at the end (when all have one).
    pub last: Vec<f64>,
    pub frequency: Option<f64>,
    pub spread_at_end: Option<f64>,
    /// The proximal point model's own frequency, cpm.
    pub proximal_intrinsic: Option<f64>,
    /// Conduction velocity between probes `cv_probes`, from the last wave
    /// that crossed both, the same wave tracked probe by probe.
    pub cv: Option<f64>,
    pub cv_probes: [usize; 2],
    /// The distance along s between those probes, cm.
    pub cv_distance: Option<f64>,
    /// The conduction velocity between neighbouring probes, (s at the
    /// midpoint, cm/s), from the last wave tracked along every probe.
    pub cv_profile: Vec<(f64, f64)>,
}

/// The crossing times of one wave at the probes `from..=to`, tracked back
/// from its crossing `t_end` at `to`: at each probe the crossing nearest the
/// one at its distal neighbour, which must lie within half that probe's
/// median period of it (neighbouring probes are far closer than a wave
/// length). None when the wave is lost.
pub fn track_wave(cross: &[Vec<f64>], from: usize, to: usize, t_end: f64) -> Option<Vec<f64>> {
    let mut times = vec![t_end];
    let mut t = t_end;
    for k in (from..to).rev() {
        let c = &cross[k];
        let near = c
            .iter()
            .copied()
            .min_by(|a, b| (a - t).abs().total_cmp(&(b - t).abs()))?;
        let mut gaps: Vec<f64> = c.windows(2).map(|w| w[1] - w[0]).collect();
        gaps.sort_by(f64::total_cmp);
        let period = gaps.get(gaps.len() / 2).copied().unwrap_or(f64::INFINITY);
        if (near - t).abs() >= 0.5 * period {
            return None;
        }
        times.push(near);
        t = near;
    }
    times.reverse();
    Some(times)
}

/// The last wave that reached probe `to` and can be tracked back to
/// `from`: its crossing times at `from..=to`.
pub fn last_tracked_wave(cross: &[Vec<f64>], from: usize, to: usize) -> Option<Vec<f64>> {
    cross
        .get(to)?
        .iter()
        .rev()
        .find_map(|&t| track_wave(cross, from, to, t))
}

/// Frequency per probe over a sliding window, entrainment, the proximal
/// intrinsic frequency (of the highest ε_i) and the conduction velocity
/// between two interior probes. `probe_s` is the arc length of each probe's
/// node (its real position, not the nominal one).
pub fn analyse(tr: &Traces, probe_s: &[f64], model: &Aliev, eps_i: &[f64], dt: f64) -> Analysis {
    let eps0 = eps_i.iter().copied().fold(f64::MIN, f64::max);
    Analysis {
        proximal_intrinsic: ep::point_period(model, eps0, dt, 200.0, THRESHOLD).map(|p| 60.0 / p),
        ..analyse_traces(tr, probe_s)
    }
}

/// What the probes' traces alone say (everything of [`analyse`] but the
/// proximal intrinsic frequency, which needs the model): `tr.times` and
/// `tr.cross_s` are read, whoever computed them.
pub fn analyse_traces(tr: &Traces, probe_s: &[f64]) -> Analysis {
    let np = probe_s.len();
    let ftimes: Vec<f64> = tr.times.iter().copied().filter(|&t| t >= WINDOW).collect();
    let freq: Vec<Vec<Option<f64>>> = tr
        .cross_s
        .iter()
        .map(|c| {
            ftimes
                .iter()
                .map(|&t| ep::frequency_at(c, t, WINDOW))
                .collect()
        })
        .collect();
    let entrained_at = ep::entrained_at(&ftimes, &freq, SPREAD);
    let entrained_at_fine = ep::entrained_at(&ftimes, &freq, SPREAD_FINE);
    let last: Vec<f64> = freq
        .iter()
        .filter_map(|f| f.last().copied().flatten())
        .collect();
    let frequency = (last.len() == np && np > 0).then(|| last.iter().sum::<f64>() / np as f64);
    let spread_at_end = (last.len() == np && np > 0).then(|| {
        let (lo, hi) = last
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        (hi - lo) / (last.iter().sum::<f64>() / np as f64)
    });
    let (pa, pb) = (np / 3, (2 * np) / 3);
    let cv_distance = (pb > pa).then(|| (probe_s[pb] - probe_s[pa]).abs());
    let cv = cv_distance.and_then(|d| {
        let w = last_tracked_wave(&tr.cross_s, pa, pb)?;
        let dt = w[w.len() - 1] - w[0];
        (dt > 0.0).then(|| d / dt)
    });
    let cv_profile = if np >= 2 {
        last_tracked_wave(&tr.cross_s, 0, np - 1)
            .map(|w| {
                (0..np - 1)
                    .filter(|&k| w[k + 1] > w[k])
                    .map(|k| {
                        (
                            0.5 * (probe_s[k] + probe_s[k + 1]),
                            (probe_s[k + 1] - probe_s[k]).abs() / (w[k + 1] - w[k]),
                        )
                    })
                    .collect()
            })
            .unwrap_or_default()
    } else {
        Vec::new()
    };
    Analysis {
        ftimes,
        freq,
        entrained_at,
        entrained_at_fine,
        last,
        frequency,
        spread_at_end,
        proximal_intrinsic: None,
        cv,
        cv_probes: [pa, pb],
        cv_distance,
        cv_profile,
    }
}

/// One CSV line: `first`, then the cells (no trailing comma without any).
pub fn csv_line(first: impl std::fmt::Display, cells: &[String]) -> String {
    let mut line = first.to_string();
    for c in cells {
        line.push(',');
        line.push_str(c);
    }
    line
}

/// The frequency table: `t,f_0,…`, one row per estimate, 5 decimals, empty
/// where a probe has none yet.
pub fn write_frequency_csv(a: &Analysis, w: &mut dyn Write) -> std::io::Result<()> {
    let np = a.freq.len();
    let names: Vec<String> = (0..np).map(|p| format!("f_{p}")).collect();
    let mut text = format!("{}\n", csv_line("t", &names));
    for (k, t) in a.ftimes.iter().enumerate() {
        let row: Vec<String> = a
            .freq
            .iter()
            .map(|f| f[k].map(|x| format!("{x:.5}")).unwrap_or_default())
            .collect();
        text.push_str(&format!("{}\n", csv_line(t, &row)));
    }
    w.write_all(text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ep::{Checkpoint, Mass};
    use gut_fem::P1;
    use gut_mesh::samples::annulus_tets;

    #[derive(Default)]
    struct Keep {
        checkpoints: Vec<Checkpoint>,
        dt: f64,
    }

    impl Observer for Keep {
        fn frame(&mut self, _t: f64, _s: &State) -> std::io::Result<()> {
            Ok(())
        }
        fn checkpoint(&mut self, step: u64, s: &State) -> std::io::Result<()> {
            // through the file format, as a restart reads it
            let mut b = Vec::new();
            Checkpoint {
                step,
                dt: self.dt,
                state: s.clone(),
            }
            .write(&mut b)?;
            self.checkpoints
                .push(Checkpoint::read(&b).map_err(std::io::Error::other)?.0);
            Ok(())
        }
    }

    /// A wave that takes 1.3 periods to cross from one probe to the other
    /// is paired with itself, not with the later wave that left the
    /// proximal probe meanwhile (the last-before-the-last pairing gives
    /// d / (0.3 T)).
    #[test]
    fn cv_pairs_the_same_wave_when_it_takes_more_than_a_period_to_cross() {
        let period = 11.0;
        let s: Vec<f64> = (0..16).map(|k| 1.0 + k as f64).collect(); // 1 cm apart
        let travel = 1.3 * period; // from s[0] to s[15]
        let speed = (s[15] - s[0]) / travel;
        assert!((speed - 15.0 / 14.3).abs() < 1e-12);
        let cross: Vec<Vec<f64>> = s
            .iter()
            .map(|&x| {
                (0..12)
                    .map(|n| 3.0 + n as f64 * period + (x - s[0]) / speed)
                    .filter(|&t| t < 120.0)
                    .collect()
            })
            .collect();
        let w = last_tracked_wave(&cross, 0, 15).unwrap();
        let got = (s[15] - s[0]) / (w[15] - w[0]);
        assert!((got - speed).abs() < 1e-9, "{got} vs {speed}");
        // the old pairing: the last distal crossing with the latest
        // proximal one before it
        let t2 = *cross[15].last().unwrap();
        let t1 = cross[0].iter().rev().find(|&&t| t < t2).copied().unwrap();
        let wrong = (s[15] - s[0]) / (t2 - t1);
        assert!(wrong > 3.0 * speed, "{wrong}");
        // the profile is flat at the wave's speed
        let tr = Traces {
            steps: 1,
            done: 1,
            cross_s: cross.clone(),
            ..Default::default()
        };
        let a = analyse(&tr, &s, &Aliev::table1(), &[0.05], 0.1);
        assert_eq!(a.cv_profile.len(), 15);
        for (x, v) in &a.cv_profile {
            assert!((v - speed).abs() < 1e-9, "at {x}: {v}");
        }
        let (pa, pb) = (a.cv_probes[0], a.cv_probes[1]);
        assert_eq!(a.cv_distance, Some(s[pb] - s[pa]));
        assert!((a.cv.unwrap() - speed).abs() < 1e-9);
    }

    /// A run restarted from a checkpoint gives the same bits as one that
    /// was never stopped: the state, the probe rows after the restart and
    /// the crossing times.
    #[test]
    fn a_restart_from_a_checkpoint_gives_the_bits_of_an_uninterrupted_run() {
        let m = annulus_tets(1.0, 1.4, 6.0, 2, 12, 24);
        let p1 = P1::new(&m.vertices, &m.tets).unwrap();
        let nt = m.tets.len();
        let eps: Vec<f64> = m
            .vertices
            .iter()
            .map(|p| 0.032 + 0.05 * (-p.z / 68.0).exp())
            .collect();
        let dt = 0.1;
        let tissue = || {
            let mut t = Tissue::new(
                &p1,
                Aliev::table1(),
                dt,
                Mass::Consistent,
                crate::ep::Precision::Double,
                eps.clone(),
                &vec![1.0; nt],
                &vec![1.0; nt],
            )
            .unwrap();
            // a kick at one end, so that a wave runs during the test
            for (v, p) in m.vertices.iter().enumerate() {
                if p.z < 1.0 {
                    t.state.u_i[v] = 0.9;
                }
            }
            t
        };
        let probes = [0usize, 40, 200, 400];
        let opts = |start, t_end| RunOptions {
            t_end,
            dt,
            output_every: 0.5,
            frames_every: None,
            start_step: start,
            checkpoint_every: Some(100),
        };
        let mut whole = tissue();
        let mut csv_whole = Vec::new();
        let mut keep = Keep {
            dt,
            ..Default::default()
        };
        let tr = run(
            &mut whole,
            &opts(0, 30.0),
            &probes,
            &mut csv_whole,
            &mut keep,
        )
        .unwrap();
        assert_eq!(keep.checkpoints.len(), 3);
        assert!(
            tr.cross_i.iter().any(|c| !c.is_empty()),
            "no wave crossed a probe"
        );
        let cp = &keep.checkpoints[1];
        assert_eq!(cp.step, 200);
        let mut again = tissue();
        again.state = cp.state.clone();
        let mut csv_again = Vec::new();
        let tr2 = run(
            &mut again,
            &opts(cp.step, 30.0),
            &probes,
            &mut csv_again,
            &mut Keep {
                dt,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(tr2.complete());
        assert_eq!(whole.state, again.state, "the final states differ");
        let text = |b: &[u8]| String::from_utf8(b.to_vec()).unwrap();
        let (w, a) = (text(&csv_whole), text(&csv_again));
        let after: Vec<&str> = w
            .lines()
            .skip(1)
            .filter(|l| l.split(',').next().unwrap().parse::<f64>().unwrap() > cp.t() + 1e-9)
            .collect();
        let rows: Vec<&str> = a.lines().skip(1).collect();
        assert_eq!(after, rows);
        for (p, c) in tr.cross_i.iter().enumerate() {
            let late: Vec<f64> = c.iter().copied().filter(|&t| t > cp.t()).collect();
            assert_eq!(late, tr2.cross_i[p], "probe {p}");
        }
    }
}
