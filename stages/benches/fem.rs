//! P1 Laplace solve timings: assembly, Cholesky vs Jacobi CG, at about
//! 200 k and 1 M tetrahedra on the structured annulus (no gmsh needed).
//! Run: cargo bench -p gut-stages --bench fem

use stages::fem::{solve_dirichlet, Solver, P1};
use stages::samples::annulus_tets;
use std::time::Instant;

fn main() {
    let only: Option<usize> = std::env::args().nth(1).and_then(|a| a.parse().ok());
    // (nr, nt, nz): 6·nr·nt·nz tets
    for (nr, nt, nz) in [(6usize, 96usize, 60usize), (8, 160, 130)] {
        let tets = 6 * nr * nt * nz;
        if only.is_some_and(|k| tets < k) {
            continue;
        }
        let m = annulus_tets(1.6, 2.1, 20.0, nr, nt, nz);
        let t0 = Instant::now();
        let p = P1::new(&m.vertices, &m.tets).expect("valid mesh");
        let t_geo = t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        let k = p.stiffness(None);
        let t_asm = t0.elapsed().as_secs_f64();
        // ζ_z: inlet 0, outlet 1
        let bc = m.dirichlet_0_1("inlet", "outlet");
        println!(
            "{} tets, {} nodes, {} nonzeros: geometry {:.2} s, stiffness {:.2} s",
            m.tets.len(),
            m.vertices.len(),
            k.nnz(),
            t_geo,
            t_asm
        );
        for solver in [
            Solver::Cholesky,
            Solver::Cg {
                tolerance: 1e-8,
                max_iterations: 20000,
            },
        ] {
            let t0 = Instant::now();
            let (u, st) = solve_dirichlet(&k, None, &bc, solver).expect("solves");
            let dt = t0.elapsed().as_secs_f64();
            // exact: z / len
            let err = m
                .vertices
                .iter()
                .zip(&u)
                .map(|(q, x)| (x - q.z / 20.0).abs())
                .fold(0.0, f64::max);
            println!(
                "  {:?}: {:.2} s, {} iterations, residual {:.1e}, max error {:.1e}",
                solver, dt, st.iterations, st.residual, err
            );
        }
    }
}
