//! `pipeline compare A B`: two EP results directories side by side, probe by
//! probe. Each directory holds `summary.json` (with each probe's upstroke
//! crossings, `crossings_s`, and the arc length of each probe's node,
//! `probe_node_s`) and `probes.csv` (`t,us_0,…,ui_0,…`): ours
//! (`pipeline solve`) and the exported dolfinx script's both do. Frequency,
//! entrainment and conduction velocity are worked out from the crossings by
//! the one analysis of `gut_solver::ep_run`, for both sides alike.

use crate::error::{Error, Result};
use gut_solver::ep_run::{self, Traces};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// One results directory, read.
#[derive(Debug, Clone)]
pub struct Results {
    pub dir: PathBuf,
    pub solver: String,
    pub traces: Traces,
    pub node_s: Vec<f64>,
    pub seconds_per_step: Option<f64>,
}

fn bad(path: &Path, why: impl std::fmt::Display) -> Error {
    Error::input(format!("`{}`: {why}", path.display()))
}

/// Read a results directory (ours or the dolfinx script's).
pub fn read(dir: &Path) -> Result<Results> {
    let sp = dir.join("summary.json");
    let text = std::fs::read(&sp).map_err(|_| {
        bad(
            dir,
            "not an EP results directory (no summary.json); give the folder `pipeline solve` or solve_ep.py wrote",
        )
    })?;
    let s: Value = serde_json::from_slice(&text).map_err(|e| bad(&sp, e))?;
    if s["options"]["physics"].as_str().is_some_and(|p| p != "ep") {
        return Err(bad(
            &sp,
            format!(
                "holds `{}` results; compare reads EP results",
                s["options"]["physics"].as_str().unwrap_or("?")
            ),
        ));
    }
    let floats =
        |v: &Value| -> Option<Vec<f64>> { v.as_array()?.iter().map(|x| x.as_f64()).collect() };
    let cross_s: Vec<Vec<f64>> = s["crossings_s"]
        .as_array()
        .and_then(|a| a.iter().map(floats).collect())
        .ok_or_else(|| {
            bad(
                &sp,
                "no `crossings_s` (one list of crossing times per probe)",
            )
        })?;
    let node_s = floats(&s["probe_node_s"])
        .filter(|v| v.len() == cross_s.len())
        .ok_or_else(|| bad(&sp, "no `probe_node_s` with one arc length per probe"))?;
    let pp = dir.join("probes.csv");
    let csv = std::fs::read_to_string(&pp).map_err(|e| Error::io("cannot read", &pp, e))?;
    let np = cross_s.len();
    let mut times = Vec::new();
    let mut us = vec![Vec::new(); np];
    for (i, line) in csv.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let v: Option<Vec<f64>> = line.split(',').map(|x| x.trim().parse().ok()).collect();
        let v = v.filter(|v| v.len() == 1 + 2 * np).ok_or_else(|| {
            bad(
                &pp,
                format!("line {}: expected t and {} numbers", i + 1, 2 * np),
            )
        })?;
        times.push(v[0]);
        for p in 0..np {
            us[p].push(v[1 + p]);
        }
    }
    let solver = s["solver"].as_str().map(str::to_string).unwrap_or_else(|| {
        match s["options"]["factor"].as_str() {
            Some(f) => format!("pipeline solve, --factor {f}"),
            None => "pipeline solve".into(),
        }
    });
    let seconds_per_step = s["seconds_per_step"].as_f64().or_else(|| {
        let (w, n) = (s["wall_seconds"].as_f64()?, s["steps"].as_f64()?);
        (n > 0.0).then(|| w / n)
    });
    Ok(Results {
        dir: dir.to_path_buf(),
        solver,
        traces: Traces {
            times,
            us,
            cross_s,
            ..Default::default()
        },
        node_s,
        seconds_per_step,
    })
}

fn rel(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    let (a, b) = (a?, b?);
    let scale = a.abs().max(b.abs());
    Some(if scale > 0.0 {
        (a - b).abs() / scale
    } else {
        0.0
    })
}

/// The comparison of `a` and `b` as JSON: per probe (frequency at the end,
/// first-wave arrival, their relative differences, max |Δu_s| at the common
/// output times), and the whole (entrainment at 1 % and 0.1 %, the CV, the
/// largest differences); both up to the end of the shorter run.
pub fn compare(a: &Results, b: &Results) -> Result<Value> {
    let np = a.node_s.len();
    if b.node_s.len() != np {
        return Err(Error::input(format!(
            "`{}` has {np} probes and `{}` {}: compare results of the same bundle",
            a.dir.display(),
            b.dir.display(),
            b.node_s.len()
        )));
    }
    if let Some(p) = (0..np).find(|&p| (a.node_s[p] - b.node_s[p]).abs() > 1e-9) {
        return Err(Error::input(format!(
            "probe {p} samples s = {} cm in `{}` and s = {} cm in `{}`: the two sampled different nodes (compare results of the same bundle; export the dolfinx scripts again after a new `make`)",
            a.node_s[p],
            a.dir.display(),
            b.node_s[p],
            b.dir.display()
        )));
    }
    // both over the time they share: runs of different lengths are compared
    // over the shorter one
    let end = |r: &Results| r.traces.times.last().copied().unwrap_or(0.0);
    let span = end(a).min(end(b));
    let clip = |r: &Results| -> Traces {
        let keep = r.traces.times.iter().filter(|&&t| t <= span + 1e-9).count();
        Traces {
            times: r.traces.times[..keep].to_vec(),
            us: r
                .traces
                .us
                .iter()
                .map(|u| u[..keep.min(u.len())].to_vec())
                .collect(),
            cross_s: r
                .traces
                .cross_s
                .iter()
                .map(|c| c.iter().copied().filter(|&t| t <= span + 1e-9).collect())
                .collect(),
            ..Default::default()
        }
    };
    let (ta_, tb_) = (clip(a), clip(b));
    let (aa, ab) = (
        ep_run::analyse_traces(&ta_, &a.node_s),
        ep_run::analyse_traces(&tb_, &b.node_s),
    );
    // u_s at the output times both have (matched to a thousandth of the
    // smaller sampling interval)
    let step = |t: &[f64]| t.windows(2).map(|w| w[1] - w[0]).fold(f64::MAX, f64::min);
    let tol = 1e-3 * step(&ta_.times).min(step(&tb_.times)).min(1.0);
    let mut pairs = Vec::new();
    let mut j = 0;
    for (i, &t) in ta_.times.iter().enumerate() {
        while j < tb_.times.len() && tb_.times[j] < t - tol {
            j += 1;
        }
        if j < tb_.times.len() && (tb_.times[j] - t).abs() <= tol {
            pairs.push((i, j));
        }
    }
    let last_f = |an: &ep_run::Analysis, p: usize| an.freq[p].last().copied().flatten();
    let mut probes = Vec::new();
    let (mut worst_f, mut worst_arr, mut worst_u) = (None::<f64>, None::<f64>, 0.0f64);
    let max_opt = |m: Option<f64>, x: Option<f64>| match (m, x) {
        (Some(m), Some(x)) => Some(m.max(x)),
        (m, x) => m.or(x),
    };
    for p in 0..np {
        let (fa, fb) = (last_f(&aa, p), last_f(&ab, p));
        let (ta, tb) = (
            ta_.cross_s[p].first().copied(),
            tb_.cross_s[p].first().copied(),
        );
        let du = pairs
            .iter()
            .map(|&(i, j)| (ta_.us[p][i] - tb_.us[p][j]).abs())
            .fold(0.0, f64::max);
        let (rf, rt) = (rel(fa, fb), rel(ta, tb));
        worst_f = max_opt(worst_f, rf);
        worst_arr = max_opt(worst_arr, rt);
        worst_u = worst_u.max(du);
        probes.push(json!({
            "probe": p,
            "s_cm": a.node_s[p],
            "frequency_cpm": [fa, fb],
            "frequency_rel_diff": rf,
            "first_arrival_s": [ta, tb],
            "first_arrival_rel_diff": rt,
            "waves": [ta_.cross_s[p].len(), tb_.cross_s[p].len()],
            "max_abs_diff_us": du,
        }));
    }
    Ok(json!({
        "a": {"dir": a.dir, "solver": a.solver, "seconds_per_step": a.seconds_per_step},
        "b": {"dir": b.dir, "solver": b.solver, "seconds_per_step": b.seconds_per_step},
        "common_output_times": pairs.len(),
        "compared_until_s": span,
        "frequency_definition": format!(
            "each probe's upstroke crossings of u_s = {} over the {:.0} s before the last output time both have",
            ep_run::THRESHOLD, ep_run::WINDOW
        ),
        "probes": probes,
        "entrained_at_s": {
            "spread_1_percent": [aa.entrained_at, ab.entrained_at],
            "spread_0.1_percent": [aa.entrained_at_fine, ab.entrained_at_fine],
        },
        "cv_cm_per_s": [aa.cv, ab.cv],
        "cv_rel_diff": rel(aa.cv, ab.cv),
        "cv_probes": aa.cv_probes,
        "max_frequency_rel_diff": worst_f,
        "max_first_arrival_rel_diff": worst_arr,
        "max_abs_diff_us": worst_u,
    }))
}

/// The comparison as a table for people.
pub fn table(c: &Value) -> String {
    let f = |v: &Value, d: usize| v.as_f64().map_or("—".to_string(), |x| format!("{x:.d$}"));
    let e = |v: &Value| v.as_f64().map_or("—".to_string(), |x| format!("{x:.1e}"));
    let mut out = format!(
        "A: {} ({})\nB: {} ({})\n",
        c["a"]["dir"].as_str().unwrap_or(""),
        c["a"]["solver"].as_str().unwrap_or(""),
        c["b"]["dir"].as_str().unwrap_or(""),
        c["b"]["solver"].as_str().unwrap_or("")
    );
    out.push_str(&format!(
        "{:>5} {:>7} {:>9} {:>9} {:>8} {:>9} {:>9} {:>8} {:>9}\n",
        "probe", "s cm", "f_A cpm", "f_B cpm", "Δf rel", "t1_A s", "t1_B s", "Δt1 rel", "max|Δu_s|"
    ));
    for p in c["probes"].as_array().into_iter().flatten() {
        out.push_str(&format!(
            "{:>5} {:>7} {:>9} {:>9} {:>8} {:>9} {:>9} {:>8} {:>9}\n",
            p["probe"].as_u64().unwrap_or(0),
            f(&p["s_cm"], 2),
            f(&p["frequency_cpm"][0], 4),
            f(&p["frequency_cpm"][1], 4),
            e(&p["frequency_rel_diff"]),
            f(&p["first_arrival_s"][0], 3),
            f(&p["first_arrival_s"][1], 3),
            e(&p["first_arrival_rel_diff"]),
            e(&p["max_abs_diff_us"]),
        ));
    }
    let en = &c["entrained_at_s"];
    out.push_str(&format!(
        "entrained (1 % spread): A {} s, B {} s; (0.1 %): A {} s, B {} s\n",
        f(&en["spread_1_percent"][0], 1),
        f(&en["spread_1_percent"][1], 1),
        f(&en["spread_0.1_percent"][0], 1),
        f(&en["spread_0.1_percent"][1], 1)
    ));
    out.push_str(&format!(
        "CV (probes {} → {}): A {} cm/s, B {} cm/s (rel diff {})\n",
        c["cv_probes"][0],
        c["cv_probes"][1],
        f(&c["cv_cm_per_s"][0], 4),
        f(&c["cv_cm_per_s"][1], 4),
        e(&c["cv_rel_diff"])
    ));
    out.push_str(&format!(
        "largest differences: frequency {}, first arrival {}, u_s {} (over {} common output times)\n",
        e(&c["max_frequency_rel_diff"]),
        e(&c["max_first_arrival_rel_diff"]),
        e(&c["max_abs_diff_us"]),
        c["common_output_times"]
    ));
    let spd = |v: &Value| v.as_f64().map(|x| format!("{:.2} ms", 1e3 * x));
    if let (Some(x), Some(y)) = (
        spd(&c["a"]["seconds_per_step"]),
        spd(&c["b"]["seconds_per_step"]),
    ) {
        out.push_str(&format!("per step: A {x}, B {y}\n"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A results directory of `np` probes with crossings every `period`
    /// seconds, the wave reaching probe p at `t0 + p·lag`, and u_s a smooth
    /// function of time.
    fn results(dir: &Path, period: f64, t0: f64, lag: f64, shift_us: f64) {
        std::fs::create_dir_all(dir).unwrap();
        let np = 4;
        let cross: Vec<Vec<f64>> = (0..np)
            .map(|p| {
                (0..)
                    .map(|k| t0 + p as f64 * lag + k as f64 * period)
                    .take_while(|&t| t < 120.0)
                    .collect()
            })
            .collect();
        let summary = json!({
            "options": {"physics": "ep", "dt": 0.1},
            "solver": "test",
            "crossings_s": cross,
            "probe_node_s": (0..np).map(|p| 2.0 * p as f64).collect::<Vec<_>>(),
            "wall_seconds": 1.0, "steps": 1200,
        });
        std::fs::write(dir.join("summary.json"), summary.to_string()).unwrap();
        let mut csv = String::from("t,us_0,us_1,us_2,us_3,ui_0,ui_1,ui_2,ui_3\n");
        for k in 1..=120 {
            let t = k as f64;
            let u: Vec<String> = (0..2 * np)
                .map(|p| format!("{}", (t + p as f64).sin() + shift_us))
                .collect();
            csv.push_str(&format!("{t},{}\n", u.join(",")));
        }
        std::fs::write(dir.join("probes.csv"), csv).unwrap();
    }

    /// Frequencies, first arrivals and u_s differences come out as built
    /// in: 6 cpm against 6.06 (1 %), arrivals 10 s against 10.1 s, u_s
    /// shifted by 0.01; a CV of 2 cm / 0.5 s.
    #[test]
    fn two_results_compare_probe_by_probe() {
        let t = tempfile::tempdir().unwrap();
        let (a, b) = (t.path().join("a"), t.path().join("b"));
        results(&a, 10.0, 10.0, 0.5, 0.0);
        results(&b, 60.0 / 6.06, 10.1, 0.5, 0.01);
        let c = compare(&read(&a).unwrap(), &read(&b).unwrap()).unwrap();
        let p0 = &c["probes"][0];
        assert!(
            (p0["frequency_cpm"][0].as_f64().unwrap() - 6.0).abs() < 1e-9,
            "{p0}"
        );
        assert!(
            (p0["frequency_rel_diff"].as_f64().unwrap() - 0.06 / 6.06).abs() < 1e-3,
            "{p0}"
        );
        assert!((p0["first_arrival_rel_diff"].as_f64().unwrap() - 0.1 / 10.1).abs() < 1e-12);
        assert!((c["max_abs_diff_us"].as_f64().unwrap() - 0.01).abs() < 1e-9);
        assert_eq!(c["common_output_times"], 120);
        // CV between probes 1 and 2 (np/3, 2np/3): 2 cm in 0.5 s
        assert!(
            (c["cv_cm_per_s"][0].as_f64().unwrap() - 4.0).abs() < 1e-9,
            "{c}"
        );
        assert!(table(&c).contains("largest differences"));
        // a shorter run: both are analysed up to its end (60 s here)
        let short = t.path().join("short");
        results(&short, 60.0 / 6.06, 10.1, 0.5, 0.01);
        let text = std::fs::read_to_string(short.join("probes.csv")).unwrap();
        let cut: Vec<&str> = text.lines().take(61).collect();
        std::fs::write(short.join("probes.csv"), cut.join("\n")).unwrap();
        let c2 = compare(&read(&a).unwrap(), &read(&short).unwrap()).unwrap();
        assert_eq!(c2["compared_until_s"], 60.0);
        assert_eq!(c2["common_output_times"], 60);
        let w = &c2["probes"][0]["waves"];
        assert_eq!(w[0], 6, "{c2}");
        assert!((c2["probes"][0]["frequency_cpm"][0].as_f64().unwrap() - 6.0).abs() < 1e-9);
        // a results directory of another bundle is refused
        let d = t.path().join("d");
        results(&d, 10.0, 10.0, 0.5, 0.0);
        let mut s: Value =
            serde_json::from_slice(&std::fs::read(d.join("summary.json")).unwrap()).unwrap();
        s["probe_node_s"][2] = json!(4.5);
        std::fs::write(d.join("summary.json"), s.to_string()).unwrap();
        let e = compare(&read(&a).unwrap(), &read(&d).unwrap()).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("different nodes"), "{e}");
        // not a results directory
        let e = read(t.path()).unwrap_err();
        assert!(e.to_string().contains("no summary.json"), "{e}");
    }
}
