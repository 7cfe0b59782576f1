//! Dirichlet conditions by elimination.

use crate::solve::{cg, Factor, SolveStats, Solver};
use crate::sparse::Csc;
use crate::FemError;

/// Solve A u = f with u = g on the Dirichlet nodes (given as (node, value);
/// a node given twice takes its last value). `f` is the load vector (zeros
/// for Laplace). The Dirichlet nodes are eliminated and the reduced SPD
/// system solved.
pub fn solve_dirichlet(
    a: &Csc,
    f: Option<&[f64]>,
    dirichlet: &[(u32, f64)],
    solver: Solver,
) -> Result<(Vec<f64>, SolveStats), FemError> {
    let n = a.n;
    if dirichlet.is_empty() {
        return Err(FemError::NoDirichlet);
    }
    let mut fixed: Vec<Option<f64>> = vec![None; n];
    for &(v, g) in dirichlet {
        if v as usize >= n {
            return Err(FemError::BadNode { node: v, nodes: n });
        }
        fixed[v as usize] = Some(g);
    }
    // reduced numbering of the free nodes
    let mut index = vec![usize::MAX; n];
    let mut free = Vec::new();
    for v in 0..n {
        if fixed[v].is_none() {
            index[v] = free.len();
            free.push(v);
        }
    }
    let mut u: Vec<f64> = fixed.iter().map(|g| g.unwrap_or(0.0)).collect();
    if free.is_empty() {
        return Ok((u, SolveStats::default()));
    }
    // rhs = f_free − A_fd g ; reduced matrix A_ff
    let mut rhs: Vec<f64> = free.iter().map(|&v| f.map_or(0.0, |f| f[v])).collect();
    let mut col_ptr = Vec::with_capacity(free.len() + 1);
    let mut row_idx = Vec::new();
    let mut values = Vec::new();
    col_ptr.push(0);
    for &j in &free {
        for k in a.col_ptr[j]..a.col_ptr[j + 1] {
            let i = a.row_idx[k];
            if let Some(g) = fixed[i] {
                // symmetric: A_ji = A_ij
                rhs[index[j]] -= a.values[k] * g;
            } else {
                row_idx.push(index[i]);
                values.push(a.values[k]);
            }
        }
        col_ptr.push(row_idx.len());
    }
    let red = Csc {
        n: free.len(),
        col_ptr,
        row_idx,
        values,
    };
    let mut x = vec![0.0; red.n];
    let iterations = match solver {
        Solver::Cholesky => {
            x.copy_from_slice(&rhs);
            Factor::new(&red)?.solve_in_place(&mut x);
            0
        }
        Solver::Cg {
            tolerance,
            max_iterations,
        } => cg(&red, &rhs, &mut x, tolerance, max_iterations)?,
    };
    let mut ax = vec![0.0; red.n];
    red.mul_vec(&x, &mut ax);
    let num: f64 = ax
        .iter()
        .zip(&rhs)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let den: f64 = rhs
        .iter()
        .map(|b| b * b)
        .sum::<f64>()
        .sqrt()
        .max(f64::MIN_POSITIVE);
    for (k, &v) in free.iter().enumerate() {
        u[v] = x[k];
    }
    Ok((
        u,
        SolveStats {
            unknowns: red.n,
            nonzeros: red.nnz(),
            iterations,
            residual: num / den,
        },
    ))
}

/// [`solve_dirichlet`], with the direct solve where CG stalls (a badly
/// shaped mesh).
pub fn solve_dirichlet_or_direct(
    a: &Csc,
    f: Option<&[f64]>,
    dirichlet: &[(u32, f64)],
    solver: Solver,
) -> Result<(Vec<f64>, SolveStats), FemError> {
    match solve_dirichlet(a, f, dirichlet, solver) {
        Err(FemError::NoConvergence { .. }) => solve_dirichlet(a, f, dirichlet, Solver::Cholesky),
        other => other,
    }
}
