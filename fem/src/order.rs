//! Fill-reducing orderings of a symmetric pattern: METIS's nested
//! dissection of the matrix's graph.
//!
//! Why not faer's AMD alone: a wall meshed in layers is a surface a few
//! cells thick, and minimum degree eliminates a long tube much as a band
//! along its axis, each ring of the wall a separator across the whole
//! circumference. Nested dissection cuts the surface both ways. On the
//! default colon's tangent (234 k unknowns, a P1/P1 wall of 3 layers) the
//! LDLᵀ factor has 190 M nonzeros under AMD and 134 M under METIS; its top
//! separator also splits the elimination tree into two halves of equal
//! work, which the factor's solve on two threads needs.
//!
//! METIS compresses unknowns with identical adjacency (a node's three
//! displacements and its pressure) by itself. Rows coupled to a large part
//! of the matrix (a rigid-mode multiplier) are left out of the graph and
//! ordered last: a dense row would be a separator of everything.

use crate::FemError;

/// The permutation that orders the pattern (`col_ptr`, `row_idx`: either
/// triangle, or both) by nested dissection: `fwd[new] = old`,
/// `inv[old] = new`. Deterministic: METIS's seed is fixed.
pub(crate) fn nested_dissection(
    n: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
) -> Result<(Vec<usize>, Vec<usize>), FemError> {
    // the graph's edges, each once (i > j), from either triangle
    let mut degree = vec![0usize; n];
    let mut edges = 0usize;
    for j in 0..n {
        for &i in &row_idx[col_ptr[j]..col_ptr[j + 1]] {
            if i != j {
                degree[i] += 1;
                degree[j] += 1;
                edges += 1;
            }
        }
    }
    // a full pattern holds every edge twice; a triangle once
    let mean = 2 * edges / n.max(1);
    let dense_above = (10 * mean).max(1000);
    let dense: Vec<bool> = degree.iter().map(|&d| d > dense_above).collect();
    let mut index = vec![u32::MAX; n];
    let mut kept = 0usize;
    for v in 0..n {
        if !dense[v] {
            index[v] = kept as u32;
            kept += 1;
        }
    }
    if kept > i32::MAX as usize / 64 {
        return Err(FemError::Solver(format!(
            "nested dissection: {kept} unknowns are too many for METIS's 32-bit indices"
        )));
    }
    let order = if kept < 2 {
        (0..kept).collect::<Vec<usize>>()
    } else {
        let adj = adjacency(n, col_ptr, row_idx, &index, kept);
        metis_order(kept, adj)?
    };
    let mut fwd = Vec::with_capacity(n);
    let old: Vec<usize> = (0..n).filter(|&v| !dense[v]).collect();
    fwd.extend(order.iter().map(|&k| old[k]));
    fwd.extend((0..n).filter(|&v| dense[v]));
    let mut inv = vec![0usize; n];
    for (new, &o) in fwd.iter().enumerate() {
        inv[o] = new;
    }
    Ok((fwd, inv))
}

/// The kept vertices' adjacency in METIS's compressed form (`xadj`,
/// `adjncy`), each neighbour once, no self loops.
fn adjacency(
    n: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
    index: &[u32],
    kept: usize,
) -> (Vec<i32>, Vec<i32>) {
    let mut lists: Vec<Vec<i32>> = vec![Vec::new(); kept];
    for j in 0..n {
        let Some(jj) = kept_index(index, j) else {
            continue;
        };
        for &i in &row_idx[col_ptr[j]..col_ptr[j + 1]] {
            if i == j {
                continue;
            }
            if let Some(ii) = kept_index(index, i) {
                lists[ii].push(jj as i32);
                lists[jj].push(ii as i32);
            }
        }
    }
    let mut xadj = Vec::with_capacity(kept + 1);
    let mut adjncy = Vec::new();
    xadj.push(0i32);
    for l in &mut lists {
        l.sort_unstable();
        l.dedup();
        adjncy.extend_from_slice(l);
        xadj.push(adjncy.len() as i32);
        *l = Vec::new();
    }
    (xadj, adjncy)
}

fn kept_index(index: &[u32], v: usize) -> Option<usize> {
    let k = index[v];
    (k != u32::MAX).then_some(k as usize)
}

/// METIS_NodeND on a graph of `n` vertices: `perm[new] = old`.
fn metis_order(
    n: usize,
    (mut xadj, mut adjncy): (Vec<i32>, Vec<i32>),
) -> Result<Vec<usize>, FemError> {
    use metis_sys as m;
    let mut options = [0 as m::idx_t; m::METIS_NOPTIONS as usize];
    let mut nv = n as m::idx_t;
    let mut perm = vec![0 as m::idx_t; n];
    let mut iperm = vec![0 as m::idx_t; n];
    // SAFETY: the arrays are METIS's documented sizes (options: NOPTIONS;
    // xadj: n + 1; adjncy: xadj[n]; perm, iperm: n), valid for the call,
    // and no weights are passed (null).
    let status = unsafe {
        m::METIS_SetDefaultOptions(options.as_mut_ptr());
        m::METIS_NodeND(
            &mut nv,
            xadj.as_mut_ptr(),
            adjncy.as_mut_ptr(),
            std::ptr::null_mut(),
            options.as_mut_ptr(),
            perm.as_mut_ptr(),
            iperm.as_mut_ptr(),
        )
    };
    if status != m::rstatus_et_METIS_OK {
        return Err(FemError::Solver(format!(
            "METIS's nested dissection failed (status {status})"
        )));
    }
    let mut seen = vec![false; n];
    let order: Vec<usize> = perm.iter().map(|&p| p as usize).collect();
    for &o in &order {
        if o >= n || std::mem::replace(&mut seen[o], true) {
            return Err(FemError::Solver(
                "METIS's nested dissection is not a permutation".into(),
            ));
        }
    }
    Ok(order)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sparse::Csc;
    use faer::perm::PermRef;
    use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, SymmetricOrdering};
    use faer::Side;

    /// The 5-point Laplacian's pattern on a k × k grid, both triangles.
    fn grid(k: usize) -> (usize, Vec<usize>, Vec<usize>) {
        let n = k * k;
        let mut col_ptr = vec![0];
        let mut rows = Vec::new();
        for j in 0..n {
            let (x, y) = (j % k, j / k);
            let mut c = vec![j];
            if x > 0 {
                c.push(j - 1);
            }
            if x + 1 < k {
                c.push(j + 1);
            }
            if y > 0 {
                c.push(j - k);
            }
            if y + 1 < k {
                c.push(j + k);
            }
            c.sort();
            rows.extend(c);
            col_ptr.push(rows.len());
        }
        (n, col_ptr, rows)
    }

    /// The pattern of a P1 field with `d` unknowns per node on a tube
    /// `nt` nodes round, `nz` long and `nl` node layers through its wall
    /// (hexahedral cells: each node coupled to the 26 around it).
    fn tube(nt: usize, nz: usize, nl: usize, d: usize) -> Csc {
        let node = |t: usize, z: usize, l: usize| (z * nt + t) * nl + l;
        let mut e = Vec::new();
        for z in 0..nz {
            for t in 0..nt {
                for l in 0..nl {
                    let a = node(t, z, l);
                    for dz in [-1i64, 0, 1] {
                        for dt in [-1i64, 0, 1] {
                            for dl in [-1i64, 0, 1] {
                                let (z2, l2) = (z as i64 + dz, l as i64 + dl);
                                if z2 < 0 || z2 >= nz as i64 || l2 < 0 || l2 >= nl as i64 {
                                    continue;
                                }
                                let t2 = (t as i64 + dt).rem_euclid(nt as i64) as usize;
                                let b = node(t2, z2 as usize, l2 as usize);
                                for i in 0..d {
                                    for j in 0..d {
                                        e.push(((a * d + i) as u32, (b * d + j) as u32));
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        Csc::zeros_on(nt * nz * nl * d, &e)
    }

    fn factor_nonzeros(a: &Csc, order: SymmetricOrdering<'_, usize>) -> usize {
        factorize_symbolic_cholesky(
            a.as_faer().symbolic(),
            Side::Lower,
            order,
            Default::default(),
        )
        .unwrap()
        .len_val()
    }

    /// A layered tube's wall, the mechanics' four unknowns a node: nested
    /// dissection fills its factor much less than minimum degree, which
    /// eliminates the tube as a band along its axis.
    #[test]
    fn nested_dissection_fills_a_layered_tube_less_than_minimum_degree() {
        let a = tube(48, 120, 4, 4);
        let amd = factor_nonzeros(&a, SymmetricOrdering::Amd);
        let (fwd, inv) = nested_dissection(a.n, &a.col_ptr, &a.row_idx).unwrap();
        let nd = factor_nonzeros(
            &a,
            SymmetricOrdering::Custom(PermRef::new_checked(&fwd, &inv, a.n)),
        );
        assert!(
            (nd as f64) < 0.85 * amd as f64,
            "nested dissection {nd} against minimum degree {amd} nonzeros"
        );
    }

    #[test]
    fn nested_dissection_is_a_permutation_and_puts_a_dense_row_last() {
        let (n, mut col_ptr, mut rows) = grid(30);
        // a row (and column) coupled to every unknown: appended as unknown n
        let n = n + 1;
        for c in 0..n - 1 {
            // insert row n-1 into each column c (sorted: it is the largest)
            let end = col_ptr[c + 1] + c;
            rows.insert(end, n - 1);
        }
        for (c, p) in col_ptr.iter_mut().enumerate().skip(1) {
            *p += c;
        }
        rows.extend(0..n);
        col_ptr.push(rows.len());
        let (fwd, inv) = nested_dissection(n, &col_ptr, &rows).unwrap();
        assert_eq!(fwd.len(), n);
        for (new, &old) in fwd.iter().enumerate() {
            assert_eq!(inv[old], new);
        }
        assert_eq!(fwd[n - 1], n - 1, "the dense row is ordered last");
        // twice gives the same order
        assert_eq!(nested_dissection(n, &col_ptr, &rows).unwrap().0, fwd);
    }
}
