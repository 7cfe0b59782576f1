//! Centreline + coordinates timings against the ζ_z solve alone, and the
//! fibres (ζ_z and ζ_r solves + frames at nodes and cells), on a structured
//! 50 cm colon wall (r 2.5–3.0 cm) at about 100 k, 200 k and 1 M
//! tetrahedra, and on a c-loop; peak memory (VmHWM) after each.
//! Run: cargo bench -p gut-stages --bench centreline

use stages::centreline::{
    centreline, coordinates, default_solver, harmonic, harmonic_from_lumen, CentrelineParams,
};
use stages::fem::P1;
use stages::samples::{swept_annulus_tets, Centreline};
use std::time::Instant;

fn main() {
    let cases = [
        (
            "colon 50 cm, ~100 k tets",
            Centreline::Straight { length: 50.0 },
            3usize,
            64usize,
            90usize,
        ),
        (
            "colon 50 cm, ~200 k tets",
            Centreline::Straight { length: 50.0 },
            3,
            80,
            140,
        ),
        (
            "c-loop 270°, ~300 k tets",
            Centreline::Arc {
                bend: 6.0,
                angle: 270f64.to_radians(),
            },
            3,
            80,
            210,
        ),
        (
            "colon 50 cm, ~1 M tets",
            Centreline::Straight { length: 50.0 },
            4,
            120,
            350,
        ),
    ];
    for (name, cl, nr, nt, nz) in cases {
        let m = swept_annulus_tets(&cl, 2.5, 3.0, nr, nt, nz);
        let t0 = Instant::now();
        let p1 = P1::new(&m.vertices, &m.tets).expect("mesh");
        let t_geo = t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        let (z, st) = harmonic(&m, &p1, "inlet", "outlet", default_solver()).expect("ζ_z");
        let t_z = t0.elapsed().as_secs_f64();
        // the pipeline's default: the lumen's own ζ, extended through the wall
        let t0 = Instant::now();
        let (zl, stl) = harmonic_from_lumen(&m, &p1, default_solver()).expect("ζ_z from the lumen");
        let t_zl = t0.elapsed().as_secs_f64();
        let dz = z
            .iter()
            .zip(&zl)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let t0 = Instant::now();
        let (c, rep) = centreline(&m, &z, &CentrelineParams::default(), st).expect("centreline");
        let t_c = t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        let (zr, str_) = harmonic(&m, &p1, "lumen", "serosa", default_solver()).expect("ζ_r");
        let t_r = t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        let co = coordinates(&m, &c, &z, &zr);
        let t_co = t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        let (_, _, frep) = stages::fibres::fibres(&p1, &z, &zr, 39.5f64.to_radians());
        let t_f = t0.elapsed().as_secs_f64();
        let worst = c.points.iter().map(|q| cl.distance(q)).fold(0.0, f64::max);
        let hwm = std::fs::read_to_string("/proc/self/status")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("VmHWM"))
                    .map(|l| l.to_string())
            })
            .unwrap_or_default();
        println!(
            "{name} fibres: frames {t_f:.2} s; fibre stage (P1 + ζ_z + ζ_r + frames) {:.2} s; degenerate {}/{}; peak {hwm}",
            t_geo + t_z + t_r + t_f,
            frep.degenerate_nodes,
            frep.degenerate_cells
        );
        println!(
            "{name}: {} tets, {} nodes; P1 geometry {t_geo:.2} s; ζ_z {t_z:.2} s ({} CG its); sections+curve {t_c:.2} s; ζ_r {t_r:.2} s ({} its); s,r,θ {t_co:.2} s; total {:.2} s; length {:.3} (exact {:.3}), max off-axis {worst:.4} cm, {} nodes",
            m.tets.len(),
            m.vertices.len(),
            st.iterations,
            str_.iterations,
            t_geo + t_z + t_c + t_r + t_co,
            rep.length_cm,
            cl.length(),
            co.s.len()
        );
        println!(
            "{name}: ζ_z from the lumen (surface solve + wall extension) {t_zl:.2} s ({} CG its in the wall), max |Δζ| vs the wall solve {dz:.2e}",
            stl.iterations
        );
    }
}
