//! Throughput of the surface stages on large generated tubes (not a test):
//! `cargo bench -p gut-stages --bench surface`.
//!
//! - binary STL parse of a ~2 M-triangle tube (target ≥ 2 M triangles/s)
//! - full ingest (parse + unit inference)
//! - repair of a ~500 k-triangle noisy tube (target ≤ 3 s)

use stages::io::stl;
use stages::repair::{repair, RepairParams};
use stages::samples::{generate, SampleParams, Shape};
use std::time::Instant;

fn best_of<T>(n: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..n {
        let t = Instant::now();
        let v = f();
        best = best.min(t.elapsed().as_secs_f64());
        last = Some(v);
    }
    (best, last.unwrap())
}

fn main() {
    // ~2 M triangles: colon L 50, r 2.5, edge 0.03
    let big = generate(&SampleParams {
        edge: 0.0301,
        capped: false,
        ..Shape::Colon.defaults()
    })
    .unwrap()
    .surface;
    let mut bytes = Vec::new();
    stl::write_binary(&big, &mut bytes).unwrap();
    let n = big.triangles.len();
    let (t, s) = best_of(3, || stl::read(&bytes).unwrap());
    println!(
        "stl::read binary: {n} triangles, {:.1} MB in {t:.3} s = {:.2} M triangles/s ({} vertices)",
        bytes.len() as f64 / 1e6,
        n as f64 / t / 1e6,
        s.vertices.len()
    );
    let (t, _) = best_of(3, || {
        stages::ingest::ingest(&bytes, Some("stl"), None).unwrap()
    });
    println!(
        "ingest (parse + unit inference): {t:.3} s = {:.2} M triangles/s",
        n as f64 / t / 1e6
    );
    drop(bytes);

    // ~500 k triangles, noisy, STL-like soup re-indexed by the reader
    let noisy = generate(&SampleParams {
        edge: 0.0602,
        noise: 0.005,
        ..Shape::Colon.defaults()
    })
    .unwrap()
    .surface;
    let mut b2 = Vec::new();
    stl::write_binary(&noisy, &mut b2).unwrap();
    let soup = stl::read(&b2).unwrap();
    let (t, rep) = best_of(3, || {
        let mut s = soup.clone();
        repair(&mut s, &RepairParams::default()).unwrap()
    });
    println!(
        "repair (defaults, {} smoothing passes): {} triangles in {t:.3} s (welded {}, watertight {})",
        rep.smoothing_iterations, rep.input_triangles, rep.welded_vertices, rep.watertight
    );
}
