//! Finite elements for the pipeline's solvers. The only crate that
//! touches faer.
//!
//! - `p1`: P1 tetrahedra (element gradients, stiffness and mass matrices
//!   assembled in parallel, gradient recovery) — the scalar fields of the
//!   stages and the EP;
//! - `element`: Tet4 and Tet10 Lagrange elements, quadrature rules exact to
//!   degree 1, 2 and 5, isoparametric geometry, Tet10 from Tet4;
//! - `assemble`: assembly through an element-kernel trait (each cell's
//!   DOFs, element matrix and vector), and the linear-elastic kernel with
//!   three components per node — the building block of the mechanics;
//! - `dofs`: the unknowns of vector and mixed u–p spaces (P1/P1, or a
//!   pressure on a subset of nodes for P2/P1), with node constraints
//!   `u·n = g` (sliding, fixed) eliminated and global constraints (rigid
//!   modes) given multipliers; `assemble::assemble_terms` sums residuals
//!   and possibly nonsymmetric tangents onto such a space;
//! - `sparse`, `dirichlet`: compressed-column matrices, Dirichlet
//!   conditions by elimination;
//! - `solve`: SPD solves (faer Cholesky reused across right-hand sides and,
//!   through [`SymbolicFactor`], its analysis across matrices of one
//!   pattern; or Jacobi CG); `ldlt`: symmetric indefinite LDLᵀ whose
//!   symbolic analysis is reused the same way; `gmres`: restarted GMRES,
//!   right-preconditioned (by an earlier factorisation, say);
//!   `order`: METIS's nested dissection, the LDLᵀ's ordering;
//!   `supernodal`: single-precision factors of either kind copied into the
//!   layout of our one-column solve (packed diagonal blocks, negligible
//!   rows dropped), and that solve.
//!
//! Matrices are symmetric and stored in full (both triangles) in
//! compressed columns; a column is assembled by the thread that owns it,
//! from the tetrahedra around its node, so assembly needs no locks.

pub mod assemble;
pub mod dirichlet;
pub mod dofs;
pub mod element;
pub mod gmres;
pub mod ldlt;
mod order;
pub mod p1;
pub mod solve;
pub mod sparse;
mod supernodal;

pub use dirichlet::{solve_dirichlet, solve_dirichlet_or_direct};
pub use dofs::{spatial_order, DofError, NodeConstraint, Space};
pub use gmres::{gmres, GmresStats};
pub use ldlt::{Ldlt, SymbolicLdlt};
pub use p1::{surface_stiffness, P1};
pub use solve::{cg, deterministic_dot, Factor, SolveStats, Solver, SymbolicFactor};
pub use sparse::Csc;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FemError {
    #[error("tetrahedron {tet} has no volume or is inverted (signed volume {volume:e})")]
    BadTet { tet: usize, volume: f64 },
    #[error("node {node} is referenced by a tetrahedron but the mesh has {nodes} nodes")]
    BadNode { node: u32, nodes: usize },
    #[error("the problem has no Dirichlet nodes: the solution is not unique")]
    NoDirichlet,
    #[error("the system is not positive definite (is every part of the mesh connected to a Dirichlet node?)")]
    NotPositiveDefinite,
    #[error(
        "{method} did not converge in {iterations} iterations (relative residual {residual:.3e})"
    )]
    NoConvergence {
        /// The iterative method: "conjugate gradients" or "GMRES".
        method: &'static str,
        iterations: usize,
        residual: f64,
    },
    #[error("the sparse solver failed: {0}")]
    Solver(String),
}

#[cfg(test)]
mod tests {
    use super::*;
    use gut_mesh::samples::annulus_tets;
    use nalgebra::{Point3, Vector3};

    fn unit_tet() -> (Vec<Point3<f64>>, Vec<[u32; 4]>) {
        (
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 1, 2, 3]],
        )
    }

    #[test]
    fn element_matrices_of_the_unit_tet() {
        let (v, t) = unit_tet();
        let p = P1::new(&v, &t).unwrap();
        assert!((p.volumes[0] - 1.0 / 6.0).abs() < 1e-15);
        let k = p.stiffness(None);
        // known P1 stiffness of the reference tet: diag (1/2, 1/6, 1/6, 1/6)
        let d = k.diagonal();
        for (a, b) in d.iter().zip([0.5, 1.0 / 6.0, 1.0 / 6.0, 1.0 / 6.0]) {
            assert!((a - b).abs() < 1e-14, "{d:?}");
        }
        // rows sum to zero (constants are in the kernel)
        let mut y = vec![0.0; 4];
        k.mul_vec(&[1.0; 4], &mut y);
        assert!(y.iter().all(|x| x.abs() < 1e-14));
        let m = p.mass();
        let mut y = vec![0.0; 4];
        m.mul_vec(&[1.0; 4], &mut y);
        let total: f64 = y.iter().sum();
        assert!((total - 1.0 / 6.0).abs() < 1e-15);
        assert_eq!(p.lumped_mass(), vec![1.0 / 24.0; 4]);
    }

    #[test]
    fn inverted_tets_are_refused() {
        let (v, _) = unit_tet();
        assert!(matches!(
            P1::new(&v, &[[0, 2, 1, 3]]),
            Err(FemError::BadTet { tet: 0, .. })
        ));
        assert!(matches!(
            P1::new(&v, &[[0, 1, 2, 9]]),
            Err(FemError::BadNode { node: 9, .. })
        ));
    }

    #[test]
    fn linear_fields_are_reproduced_exactly_with_exact_gradients() {
        let m = annulus_tets(1.0, 1.5, 2.0, 3, 16, 4);
        let p = P1::new(&m.vertices, &m.tets).unwrap();
        let k = p.stiffness(None);
        let g = Vector3::new(0.3, -0.7, 1.1);
        let exact: Vec<f64> = m.vertices.iter().map(|q| g.dot(&q.coords) + 2.0).collect();
        // Dirichlet on every boundary node: the discrete harmonic function
        // with linear data is that linear function
        let bnd: Vec<(u32, f64)> = m
            .boundary_nodes()
            .into_iter()
            .map(|v| (v, exact[v as usize]))
            .collect();
        for solver in [
            Solver::Cholesky,
            Solver::Cg {
                tolerance: 1e-13,
                max_iterations: 2000,
            },
        ] {
            let (u, st) = solve_dirichlet(&k, None, &bnd, solver).unwrap();
            assert!(st.unknowns > 0);
            for (a, b) in u.iter().zip(&exact) {
                assert!((a - b).abs() < 1e-10, "{solver:?}");
            }
            for gr in p.nodal_gradients(&u) {
                assert!((gr - g).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn laplace_on_an_annulus_converges_at_second_order() {
        // u = ln(r/ri)/ln(ro/ri): 0 on the inner wall, 1 on the outer
        let (ri, ro) = (1.0, 2.0);
        let mut errors = Vec::new();
        for k in [2usize, 4, 8] {
            let m = annulus_tets(ri, ro, 0.5, 2 * k, 24 * k, k);
            let p = P1::new(&m.vertices, &m.tets).unwrap();
            let a = p.stiffness(None);
            let r = |q: &Point3<f64>| (q.x * q.x + q.y * q.y).sqrt();
            let bc: Vec<(u32, f64)> = m
                .vertices
                .iter()
                .enumerate()
                .filter_map(|(i, q)| {
                    let rr = r(q);
                    if (rr - ri).abs() < 1e-9 {
                        Some((i as u32, 0.0))
                    } else if (rr - ro).abs() < 1e-9 {
                        Some((i as u32, 1.0))
                    } else {
                        None
                    }
                })
                .collect();
            let (u, _) = solve_dirichlet(&a, None, &bc, Solver::Cholesky).unwrap();
            let exact: Vec<f64> = m
                .vertices
                .iter()
                .map(|q| (r(q) / ri).ln() / (ro / ri).ln())
                .collect();
            errors.push(p.l2_error(&u, &exact));
        }
        // (measured: 8.2e-4, 2.3e-4, 5.8e-5: orders 1.87, 1.97)
        let orders: Vec<f64> = errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
        assert!(
            orders.iter().all(|&o| o > 1.8 && o < 2.2),
            "L2 errors {errors:?}"
        );
        assert!(orders[1] > 1.9, "L2 errors {errors:?}");
    }

    #[test]
    fn solves_give_the_same_bits_every_time() {
        let m = annulus_tets(1.0, 1.5, 4.0, 3, 48, 30);
        let p = P1::new(&m.vertices, &m.tets).unwrap();
        let k = p.stiffness(None);
        let bc = m.dirichlet_0_1("inlet", "outlet");
        let solver = Solver::Cg {
            tolerance: 1e-10,
            max_iterations: 10_000,
        };
        let first = solve_dirichlet(&k, None, &bc, solver).unwrap().0;
        for _ in 0..5 {
            assert_eq!(solve_dirichlet(&k, None, &bc, solver).unwrap().0, first);
        }
    }

    #[test]
    fn laplace_beltrami_on_a_cylinder_is_linear_along_it() {
        // a cylinder of radius 1, length 4, 0 at one rim and 1 at the other
        let (nt, nz) = (24usize, 20usize);
        let mut v = Vec::new();
        for k in 0..=nz {
            for j in 0..nt {
                let a = 2.0 * std::f64::consts::PI * j as f64 / nt as f64;
                v.push(Point3::new(a.cos(), a.sin(), 4.0 * k as f64 / nz as f64));
            }
        }
        let id = |k: usize, j: usize| (k * nt + j % nt) as u32;
        let mut t = Vec::new();
        for k in 0..nz {
            for j in 0..nt {
                t.push([id(k, j), id(k, j + 1), id(k + 1, j + 1)]);
                t.push([id(k, j), id(k + 1, j + 1), id(k + 1, j)]);
            }
        }
        let a = surface_stiffness(&v, &t);
        let bc: Vec<(u32, f64)> = (0..nt)
            .map(|j| (id(0, j), 0.0))
            .chain((0..nt).map(|j| (id(nz, j), 1.0)))
            .collect();
        let (u, _) = solve_dirichlet(&a, None, &bc, Solver::Cholesky).unwrap();
        for (p, x) in v.iter().zip(&u) {
            assert!((x - p.z / 4.0).abs() < 1e-9, "{x} at z = {}", p.z);
        }
    }

    #[test]
    fn no_dirichlet_nodes_is_an_error() {
        let (v, t) = unit_tet();
        let p = P1::new(&v, &t).unwrap();
        let k = p.stiffness(None);
        assert_eq!(
            solve_dirichlet(&k, None, &[], Solver::Cholesky).unwrap_err(),
            FemError::NoDirichlet
        );
    }
}
