//! Simulated manometry (eqs. 5.1–5.2): at each sensor on the lumen, the
//! Lamé intraluminal pressure p_i = σ_c (r_o² − r_i²)/(r_o² + r_i²), with
//! σ_c the circumferential Cauchy stress at the lumen and r_i, r_o the
//! local inner and outer radius, and beside it the hydrostatic pressure p
//! at the same node (SPEC §4.2 says why both).

use super::problem::Problem;
use nalgebra::{Point3, Vector3};

/// A sensor: its lumen node, the serosa node across the wall from it, the
/// outward radial direction and the cells around the lumen node.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensor {
    pub node: usize,
    pub outer: usize,
    pub radial: Vector3<f64>,
    pub cells: Vec<usize>,
    /// Reference inner and outer radius, cm.
    pub r_in: f64,
    pub r_out: f64,
}

/// One reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Lamé intraluminal pressure, kPa.
    pub p_i: f64,
    /// Hydrostatic pressure at the sensor, kPa.
    pub p: f64,
    /// Circumferential Cauchy stress at the lumen, kPa.
    pub sigma_c: f64,
    /// Radial displacement, cm (outward positive).
    pub u_r: f64,
}

/// Sensors at the lumen nodes `probe_nodes`; `r` is each node's distance
/// from the centreline (the bundle's field), `lumen` and `serosa` the two
/// surfaces' triangles. The radial direction is the lumen's normal into
/// the wall; the outer node is the serosa node ahead along it nearest the
/// line.
pub fn sensors(
    nodes: &[Point3<f64>],
    tets: &[[u32; 4]],
    r: &[f64],
    lumen: &[[u32; 3]],
    serosa: &[[u32; 3]],
    probe_nodes: &[usize],
) -> Vec<Sensor> {
    // the lumen's normals into the wall: each triangle oriented by the
    // tetrahedron it bounds (its winding is not trusted)
    let mut opposite: rustc_hash::FxHashMap<[u32; 3], u32> = Default::default();
    for t in tets {
        for skip in 0..4 {
            let mut f: Vec<u32> = (0..4).filter(|&k| k != skip).map(|k| t[k]).collect();
            f.sort_unstable();
            opposite.insert([f[0], f[1], f[2]], t[skip]);
        }
    }
    let mut normal = vec![Vector3::zeros(); nodes.len()];
    for f in lumen {
        let [a, b, c] = f.map(|v| nodes[v as usize]);
        let mut n = (b - a).cross(&(c - a));
        let mut key = *f;
        key.sort_unstable();
        if let Some(&o) = opposite.get(&key) {
            if n.dot(&(nodes[o as usize] - a)) < 0.0 {
                n = -n;
            }
        }
        for v in f {
            normal[*v as usize] += n;
        }
    }
    let mut serosa_nodes: Vec<usize> = serosa.iter().flatten().map(|&v| v as usize).collect();
    serosa_nodes.sort_unstable();
    serosa_nodes.dedup();
    let mut cells_of = vec![Vec::new(); nodes.len()];
    for (c, t) in tets.iter().enumerate() {
        for &v in t {
            cells_of[v as usize].push(c);
        }
    }
    probe_nodes
        .iter()
        .map(|&v| {
            let e = normal[v].try_normalize(1e-300).unwrap_or(Vector3::x());
            // the serosa node across the wall: ahead along e, close to the
            // line (a node across the lumen is much further ahead)
            let outer = serosa_nodes
                .iter()
                .copied()
                .filter(|&w| (nodes[w] - nodes[v]).dot(&e) > 0.0)
                .min_by(|&a, &b| {
                    let score = |w: usize| {
                        let x = nodes[w] - nodes[v];
                        let t = x.dot(&e);
                        (x - e * t).norm() + 0.2 * t
                    };
                    score(a).total_cmp(&score(b))
                })
                .unwrap_or(v);
            Sensor {
                node: v,
                outer,
                radial: e,
                cells: cells_of[v].clone(),
                r_in: r[v],
                r_out: r[outer].max(r[v]),
            }
        })
        .collect()
}

/// Read a sensor at the state `x` of `problem`.
pub fn read(problem: &Problem, x: &[f64], s: &Sensor) -> Reading {
    let space = problem.space();
    let u = space.displacement(x, s.node);
    let uo = space.displacement(x, s.outer);
    let u_r = u.dot(&s.radial);
    let r_i = s.r_in + u_r;
    let r_o = s.r_out + uo.dot(&s.radial);
    let mut sigma = 0.0;
    let mut n = 0.0;
    for &c in &s.cells {
        let Some(sig) = problem.cauchy(x, c) else {
            continue;
        };
        let f = problem.deformation(x, c);
        let Some(cdir) = (f * problem.fibres(c).c).try_normalize(1e-300) else {
            continue;
        };
        sigma += cdir.dot(&(sig * cdir));
        n += 1.0;
    }
    let sigma_c = if n > 0.0 { sigma / n } else { 0.0 };
    let p_i = sigma_c * (r_o * r_o - r_i * r_i) / (r_o * r_o + r_i * r_i);
    Reading {
        p_i,
        p: space.pressure(x, s.node),
        sigma_c,
        u_r,
    }
}
