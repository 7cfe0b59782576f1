//! Assembly through element kernels: a kernel gives each cell's degrees of
//! freedom and its element matrix and vector; assembly sums them into one
//! symmetric sparse matrix and a load vector, element matrices computed in
//! parallel and summed in cell order (the same bits on every run).

use crate::dofs::Space;
use crate::element::{point_data, Element, ElementError, Quadrature};
use crate::sparse::Csc;
use nalgebra::Point3;
use rayon::prelude::*;

/// What a cell contributes.
pub trait Kernel: Sync {
    /// Global degrees of freedom of cell `c`, in the order of its element
    /// matrix's rows.
    fn cell_dofs(&self, c: usize) -> Vec<usize>;
    /// The element matrix (row-major, symmetric) and vector of cell `c`.
    fn element(&self, c: usize) -> Result<(Vec<f64>, Vec<f64>), ElementError>;
}

/// Sum the kernel over `n_cells` cells into a matrix of `n_dofs` unknowns
/// and a load vector.
pub fn assemble(
    n_dofs: usize,
    n_cells: usize,
    k: &dyn Kernel,
) -> Result<(Csc, Vec<f64>), ElementError> {
    let elements: Vec<(Vec<usize>, Vec<f64>, Vec<f64>)> = (0..n_cells)
        .into_par_iter()
        .map(|c| k.element(c).map(|(ke, fe)| (k.cell_dofs(c), ke, fe)))
        .collect::<Result<_, _>>()?;
    let mut entries = Vec::new();
    let mut f = vec![0.0; n_dofs];
    for (dofs, ke, fe) in &elements {
        let m = dofs.len();
        for a in 0..m {
            f[dofs[a]] += fe[a];
            for b in 0..m {
                entries.push((dofs[a], dofs[b], ke[a * m + b]));
            }
        }
    }
    Ok((Csc::from_triplets(n_dofs, &entries), f))
}

/// One term of a residual and its tangent in the full layout of a
/// [`Space`] (see [`Space::gather`]): a cell (with its pressures) or a
/// boundary facet (displacements only).
pub struct Term {
    pub nodes: Vec<u32>,
    pub with_pressure: bool,
    /// The residual's entries.
    pub r: Vec<f64>,
    /// The tangent, row-major (∂r_a/∂x_b at `a·len + b`); not necessarily
    /// symmetric. Empty: the residual only.
    pub k: Vec<f64>,
}

/// The sparsity pattern of terms on `space`: every pair of unknowns two
/// entries of one term's layout depend on, and the `extra` pairs (given
/// once, both orders are added).
pub fn pattern(space: &Space, terms: &[(Vec<u32>, bool)], extra: &[(usize, usize)]) -> Csc {
    let mut entries: Vec<(u32, u32)> = Vec::new();
    for (nodes, with_p) in terms {
        let map = space.cell_map(nodes, *with_p);
        let mut dofs: Vec<u32> = map.iter().flatten().map(|(d, _)| *d as u32).collect();
        dofs.sort_unstable();
        dofs.dedup();
        for &a in &dofs {
            for &b in &dofs {
                entries.push((a, b));
            }
        }
    }
    for &(a, b) in extra {
        entries.push((a as u32, b as u32));
        entries.push((b as u32, a as u32));
    }
    for d in 0..space.len() as u32 {
        entries.push((d, d));
    }
    Csc::zeros_on(space.len(), &entries)
}

/// Sum `n` terms into the residual `r` and the tangent `a` (on a pattern
/// from [`pattern`], stored transposed: see [`Csc::add_transposed`]),
/// reduced to `space`'s unknowns. Terms are computed in parallel, in
/// chunks, and summed in their order: the same bits on every run.
pub fn assemble_terms<E: Send>(
    space: &Space,
    a: &mut Csc,
    r: &mut [f64],
    n: usize,
    term: &(dyn Fn(usize) -> Result<Term, E> + Sync),
) -> Result<(), E> {
    const CHUNK: usize = 4096;
    for start in (0..n).step_by(CHUNK) {
        let chunk: Vec<Term> = (start..(start + CHUNK).min(n))
            .into_par_iter()
            .map(term)
            .collect::<Result<_, _>>()?;
        for t in &chunk {
            let map = space.cell_map(&t.nodes, t.with_pressure);
            let m = map.len();
            debug_assert_eq!(t.r.len(), m);
            debug_assert!(t.k.is_empty() || t.k.len() == m * m);
            for (ka, ma) in map.iter().enumerate() {
                for &(da, ca) in ma {
                    r[da] += ca * t.r[ka];
                    if t.k.is_empty() {
                        continue;
                    }
                    for (kb, mb) in map.iter().enumerate() {
                        let v = ca * t.k[ka * m + kb];
                        if v == 0.0 {
                            continue;
                        }
                        for &(db, cb) in mb {
                            a.add_transposed(da, db, v * cb);
                        }
                    }
                }
            }
        }
    }
    Ok(())
}

/// Where every term's entries go, worked out once for a pattern: each
/// term's layout entries as (unknown, coefficient) lists, and the position
/// in the matrix's values of every product of two of them. Assembling
/// through it does no search and no allocation per term.
pub struct Scatter {
    term_first: Vec<usize>,
    entry_first: Vec<u32>,
    dof: Vec<u32>,
    coef: Vec<f64>,
    slot_first: Vec<usize>,
    slots: Vec<u32>,
    /// Per term: every entry one unknown with coefficient 1 (no node of it
    /// constrained), so that its slots are its matrix, row by row.
    simple: Vec<bool>,
    /// Per term: the least unknown it touches and one past the greatest,
    /// so that a range of rows skips the terms outside it at once.
    span: Vec<(u32, u32)>,
}

impl Scatter {
    /// `a` is the pattern (from [`pattern`] with the same terms).
    pub fn new(space: &Space, terms: &[(Vec<u32>, bool)], a: &Csc) -> Scatter {
        let mut sc = Scatter {
            term_first: vec![0],
            entry_first: vec![0],
            dof: Vec::new(),
            coef: Vec::new(),
            slot_first: vec![0],
            slots: Vec::new(),
            simple: Vec::with_capacity(terms.len()),
            span: Vec::with_capacity(terms.len()),
        };
        let slot = |i: usize, j: usize| -> u32 {
            let r = a.col_ptr[i]..a.col_ptr[i + 1];
            match a.row_idx[r.clone()].binary_search(&j) {
                Ok(k) => (r.start + k) as u32,
                Err(_) => u32::MAX,
            }
        };
        for (nodes, with_p) in terms {
            let map = space.cell_map(nodes, *with_p);
            for m in &map {
                for &(d, c) in m {
                    sc.dof.push(d as u32);
                    sc.coef.push(c);
                }
                sc.entry_first.push(sc.dof.len() as u32);
            }
            sc.term_first.push(sc.entry_first.len() - 1);
            let ds = map.iter().flatten().map(|&(d, _)| d as u32);
            sc.span
                .push(ds.fold((u32::MAX, 0), |(lo, hi), d| (lo.min(d), hi.max(d + 1))));
            sc.simple
                .push(map.iter().all(|m| m.len() == 1 && m[0].1 == 1.0));
            for ma in &map {
                for &(da, _) in ma {
                    for mb in &map {
                        for &(db, _) in mb {
                            sc.slots.push(slot(da, db));
                        }
                    }
                }
            }
            sc.slot_first.push(sc.slots.len());
        }
        sc
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        8 * (self.term_first.len() + self.coef.len() + self.slot_first.len() + self.span.len())
            + 4 * (self.entry_first.len() + self.dof.len() + self.slots.len())
    }

    /// Add term `t`'s residual `re` and tangent `ke` (row-major; empty: the
    /// residual only) into `r` and the values of `a`.
    pub fn add(&self, t: usize, re: &[f64], ke: &[f64], a: &mut Csc, r: &mut [f64]) {
        let (e0, e1) = (self.term_first[t], self.term_first[t + 1]);
        let m = e1 - e0;
        let entries = |k: usize| {
            let (a, b) = (
                self.entry_first[e0 + k] as usize,
                self.entry_first[e0 + k + 1] as usize,
            );
            (&self.dof[a..b], &self.coef[a..b])
        };
        let mut s = self.slot_first[t];
        for ka in 0..m {
            let (da, ca) = entries(ka);
            for (&d, &c) in da.iter().zip(ca) {
                r[d as usize] += c * re[ka];
                if ke.is_empty() {
                    continue;
                }
                for kb in 0..m {
                    let v = c * ke[ka * m + kb];
                    let (_, cb) = entries(kb);
                    for &c2 in cb {
                        let slot = self.slots[s];
                        s += 1;
                        if slot != u32::MAX {
                            a.values[slot as usize] += v * c2;
                        }
                    }
                }
            }
        }
    }
}

impl Scatter {
    /// The first `n` terms by the range of unknowns (of `bounds`) that
    /// holds every unknown they touch, and the rest, each in term order.
    fn owners(&self, n: usize, bounds: &[usize]) -> (Vec<Vec<u32>>, Vec<u32>) {
        let mut own = vec![Vec::new(); bounds.len() - 1];
        let mut shared = Vec::new();
        for t in 0..n {
            let (s0, s1) = (self.span[t].0 as usize, self.span[t].1 as usize);
            // the range holding s0: the last bound at or below it
            let k = bounds.partition_point(|&b| b <= s0).saturating_sub(1);
            if k < own.len() && s1 <= bounds[k + 1] {
                own[k].push(t as u32);
            } else {
                shared.push(t as u32);
            }
        }
        (own, shared)
    }

    /// Like [`Scatter::add`], for the unknowns `lo..hi` only: their residual
    /// entries (`r` holds `lo..hi`) and their matrix columns (`values` holds
    /// the values of columns `lo..hi`, from `v0` on).
    fn add_rows(
        &self,
        t: usize,
        re: &[f64],
        ke: &[f64],
        (lo, hi, v0): (usize, usize, usize),
        values: &mut [f64],
        r: &mut [f64],
    ) {
        let (s0, s1) = self.span[t];
        if s1 as usize <= lo || s0 as usize >= hi {
            return;
        }
        let (e0, e1) = (self.term_first[t], self.term_first[t + 1]);
        let m = e1 - e0;
        let first = self.entry_first[e0] as usize;
        let total = self.entry_first[e1] as usize - first;
        if self.simple[t] {
            // the common case, without the coefficient lists (the same
            // sums: every coefficient is 1)
            let base = self.slot_first[t];
            for ka in 0..m {
                let d = self.dof[first + ka] as usize;
                if d < lo || d >= hi {
                    continue;
                }
                r[d - lo] += re[ka];
                if ke.is_empty() {
                    continue;
                }
                let slots = &self.slots[base + ka * m..base + (ka + 1) * m];
                for (&slot, &v) in slots.iter().zip(&ke[ka * m..(ka + 1) * m]) {
                    if slot != u32::MAX {
                        values[slot as usize - v0] += v;
                    }
                }
            }
            return;
        }
        for ka in 0..m {
            let (a, b) = (
                self.entry_first[e0 + ka] as usize,
                self.entry_first[e0 + ka + 1] as usize,
            );
            for flat in a..b {
                let d = self.dof[flat] as usize;
                if d < lo || d >= hi {
                    continue;
                }
                let c = self.coef[flat];
                r[d - lo] += c * re[ka];
                if ke.is_empty() {
                    continue;
                }
                let mut s = self.slot_first[t] + (flat - first) * total;
                for kb in 0..m {
                    let v = c * ke[ka * m + kb];
                    let (ba, bb) = (
                        self.entry_first[e0 + kb] as usize,
                        self.entry_first[e0 + kb + 1] as usize,
                    );
                    for &c2 in &self.coef[ba..bb] {
                        let slot = self.slots[s];
                        s += 1;
                        if slot != u32::MAX {
                            values[slot as usize - v0] += v * c2;
                        }
                    }
                }
            }
        }
    }
}

/// [`assemble_terms`] through a [`Scatter`], in parallel: each of a few
/// jobs owns a range of unknowns (its residual entries and matrix
/// columns).
/// - A term whose unknowns all lie in one job's range is computed by that
///   job and added at once, while it is in cache (with unknowns numbered in
///   a spatial order, most terms; see [`crate::spatial_order`]).
/// - The others are computed in parallel, a chunk at a time, and every job
///   adds their entries in its range.
///
/// Each sum is taken in a fixed order (a job's own terms, then the shared
/// ones, each in term order), so the bits are the same on every run; they
/// are those of the sequential sum when no term is a job's own.
pub fn assemble_scattered<E: Send>(
    sc: &Scatter,
    a: &mut Csc,
    r: &mut [f64],
    n: usize,
    term: &(dyn Fn(usize, &mut TermValues) -> Result<(), E> + Sync),
) -> Result<(), E> {
    let parts = (2 * rayon::current_num_threads()).max(1);
    let nd = a.n;
    let bounds: Vec<usize> = (0..=parts).map(|k| k * nd / parts).collect();
    let (own, shared) = sc.owners(n, &bounds);
    let jobs = split_by_bounds(a, r, &bounds);
    // the terms that are a job's own, computed into one buffer the job
    // reuses (no allocation per term) and added by it
    let failed: Vec<E> = jobs
        .into_par_iter()
        .zip(own.par_iter())
        .filter_map(|((range, values, rr), mine)| {
            let mut e = TermValues::default();
            for &t in mine {
                e.clear();
                if let Err(err) = term(t as usize, &mut e) {
                    return Some(err);
                }
                sc.add_rows(t as usize, &e.r, &e.k, range, values, rr);
            }
            None
        })
        .collect();
    if let Some(e) = failed.into_iter().next() {
        return Err(e);
    }
    const CHUNK: usize = 8192;
    for ids in shared.chunks(CHUNK) {
        let chunk: Vec<TermValues> = ids
            .par_iter()
            .map(|&t| {
                let mut e = TermValues::default();
                term(t as usize, &mut e).map(|_| e)
            })
            .collect::<Result<_, _>>()?;
        split_by_bounds(a, r, &bounds)
            .into_par_iter()
            .for_each(|(range, values, rr)| {
                for (&t, e) in ids.iter().zip(&chunk) {
                    sc.add_rows(t as usize, &e.r, &e.k, range, values, rr);
                }
            });
    }
    Ok(())
}

/// One term's values for [`assemble_scattered`], in its layout (see
/// [`Space::gather`]): the residual's entries, and the tangent row-major
/// (empty: the residual only). A kernel pushes onto them; they come empty.
#[derive(Debug, Clone, Default)]
pub struct TermValues {
    pub r: Vec<f64>,
    pub k: Vec<f64>,
}

impl TermValues {
    /// Empty, keeping the memory.
    pub fn clear(&mut self) {
        self.r.clear();
        self.k.clear();
    }
}

/// A job's range of unknowns (first, one past the last, and the first
/// value of its columns) with its share of the matrix values and residual.
type Job<'a> = ((usize, usize, usize), &'a mut [f64], &'a mut [f64]);

/// The values and the residual split at the ranges' bounds.
fn split_by_bounds<'a>(a: &'a mut Csc, r: &'a mut [f64], bounds: &[usize]) -> Vec<Job<'a>> {
    let mut jobs = Vec::with_capacity(bounds.len() - 1);
    let (mut vals, mut res) = (&mut a.values[..], r);
    let (mut vdone, mut rdone) = (0usize, 0usize);
    for w in bounds.windows(2) {
        let (lo, hi) = (w[0], w[1]);
        let (v_lo, v_hi) = (a.col_ptr[lo], a.col_ptr[hi]);
        let (vh, vt) = std::mem::take(&mut vals).split_at_mut(v_hi - vdone);
        let (rh, rt) = std::mem::take(&mut res).split_at_mut(hi - rdone);
        vals = vt;
        res = rt;
        vdone = v_hi;
        rdone = hi;
        jobs.push(((lo, hi, v_lo), vh, rh));
    }
    jobs
}

/// Isotropic linear elasticity (Lamé λ, μ) on Lagrange tetrahedra, with a
/// body force; three displacement components per node, numbered
/// `3·node + component`. The small-strain building block of the mechanics.
pub struct Elasticity<'a> {
    pub nodes: &'a [Point3<f64>],
    /// Each cell's nodes, `element.nodes()` of them.
    pub cells: &'a [Vec<u32>],
    pub element: &'a dyn Element,
    pub quadrature: Quadrature,
    pub lambda: f64,
    pub mu: f64,
    pub body_force: [f64; 3],
}

impl Kernel for Elasticity<'_> {
    fn cell_dofs(&self, c: usize) -> Vec<usize> {
        self.cells[c]
            .iter()
            .flat_map(|&v| (0..3).map(move |i| 3 * v as usize + i))
            .collect()
    }

    fn element(&self, c: usize) -> Result<(Vec<f64>, Vec<f64>), ElementError> {
        let x: Vec<Point3<f64>> = self.cells[c]
            .iter()
            .map(|&v| self.nodes[v as usize])
            .collect();
        let m = x.len();
        let nd = 3 * m;
        let mut ke = vec![0.0; nd * nd];
        let mut fe = vec![0.0; nd];
        for p in point_data(self.element, &self.quadrature, c, &x)? {
            for a in 0..m {
                for i in 0..3 {
                    fe[3 * a + i] += p.weight * p.n[a] * self.body_force[i];
                }
                for b in 0..m {
                    let (ga, gb) = (p.grad[a], p.grad[b]);
                    let dot = ga.dot(&gb);
                    for i in 0..3 {
                        for j in 0..3 {
                            let mut v = self.lambda * ga[i] * gb[j] + self.mu * ga[j] * gb[i];
                            if i == j {
                                v += self.mu * dot;
                            }
                            ke[(3 * a + i) * nd + 3 * b + j] += p.weight * v;
                        }
                    }
                }
            }
        }
        Ok((ke, fe))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::element::{tet10_from_tet4, Tet10, Tet4, TET10_EDGES};
    use crate::{solve_dirichlet, Solver};
    use gut_mesh::samples::annulus_tets;
    use nalgebra::{Matrix3, Vector3};

    /// Nodes on the boundary: the corners of faces that one tetrahedron
    /// alone has, and (for Tet10) the midpoints of their edges.
    fn boundary_nodes(tets: &[[u32; 4]], cells: &[Vec<u32>]) -> Vec<bool> {
        let n = cells
            .iter()
            .flatten()
            .map(|&v| v as usize + 1)
            .max()
            .unwrap_or(0);
        let mut count: rustc_hash::FxHashMap<[u32; 3], usize> = Default::default();
        for t in tets {
            for skip in 0..4 {
                let mut f: Vec<u32> = (0..4).filter(|&k| k != skip).map(|k| t[k]).collect();
                f.sort_unstable();
                *count.entry([f[0], f[1], f[2]]).or_default() += 1;
            }
        }
        let mut on = vec![false; n];
        for (t, c) in tets.iter().zip(cells) {
            for skip in 0..4 {
                let mut f: Vec<u32> = (0..4).filter(|&k| k != skip).map(|k| t[k]).collect();
                f.sort_unstable();
                if count[&[f[0], f[1], f[2]]] != 1 {
                    continue;
                }
                for &v in &f {
                    on[v as usize] = true;
                }
                if c.len() == 10 {
                    for (e, [a, b]) in TET10_EDGES.iter().enumerate() {
                        if *a != skip && *b != skip {
                            on[c[4 + e] as usize] = true;
                        }
                    }
                }
            }
        }
        on
    }

    /// The patch test: a linear displacement imposed on the boundary is
    /// reproduced exactly inside (no body force), by Tet4 and by Tet10.
    #[test]
    fn linear_displacements_pass_the_patch_test_on_tet4_and_tet10() {
        let m = annulus_tets(1.0, 2.0, 3.0, 2, 8, 3);
        let (v4, t4) = (m.vertices, m.tets);
        let a = Matrix3::new(0.01, 0.02, -0.01, 0.00, -0.02, 0.03, 0.015, 0.0, 0.01);
        let b = Vector3::new(0.1, -0.2, 0.05);
        let (v10, c10) = tet10_from_tet4(&v4, &t4);
        let cells4: Vec<Vec<u32>> = t4.iter().map(|t| t.to_vec()).collect();
        let cells10: Vec<Vec<u32>> = c10.iter().map(|t| t.to_vec()).collect();
        for (nodes, cells, el) in [
            (&v4, &cells4, &Tet4 as &dyn Element),
            (&v10, &cells10, &Tet10 as &dyn Element),
        ] {
            let k = Elasticity {
                nodes,
                cells,
                element: el,
                quadrature: Quadrature::of_degree(2 * (el.nodes() / 10 + 1) - 1),
                lambda: 3.0,
                mu: 1.0,
                body_force: [0.0; 3],
            };
            let (mat, f) = assemble(3 * nodes.len(), cells.len(), &k).unwrap();
            let on = boundary_nodes(&t4, cells);
            let exact = |p: &Point3<f64>| a * p.coords + b;
            let mut bc = Vec::new();
            let mut interior = 0;
            for (v, p) in nodes.iter().enumerate() {
                if on[v] {
                    let u = exact(p);
                    for i in 0..3 {
                        bc.push(((3 * v + i) as u32, u[i]));
                    }
                } else {
                    interior += 1;
                }
            }
            assert!(interior > 0, "{} nodes, none inside", nodes.len());
            let (u, _) = solve_dirichlet(&mat, Some(&f), &bc, Solver::Cholesky).unwrap();
            for (v, p) in nodes.iter().enumerate() {
                let want = exact(p);
                for i in 0..3 {
                    assert!(
                        (u[3 * v + i] - want[i]).abs() < 1e-10,
                        "{} nodes/cell: node {v}: {} vs {}",
                        el.nodes(),
                        u[3 * v + i],
                        want[i]
                    );
                }
            }
        }
    }

    /// The element matrix is symmetric, and its null space holds the six
    /// rigid motions.
    #[test]
    fn element_matrices_are_symmetric_with_rigid_motions_free() {
        let m = annulus_tets(1.0, 2.0, 1.0, 1, 6, 1);
        let (v4, t4) = (m.vertices, m.tets);
        let (v10, c10) = tet10_from_tet4(&v4, &t4);
        let cells: Vec<Vec<u32>> = c10.iter().map(|t| t.to_vec()).collect();
        let k = Elasticity {
            nodes: &v10,
            cells: &cells,
            element: &Tet10,
            quadrature: Quadrature::of_degree(2),
            lambda: 2.0,
            mu: 0.7,
            body_force: [0.0; 3],
        };
        let (ke, _) = k.element(0).unwrap();
        let nd = 30;
        let scale = ke.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        for r in 0..nd {
            for c in 0..nd {
                assert!((ke[r * nd + c] - ke[c * nd + r]).abs() < 1e-12 * scale);
            }
        }
        let x: Vec<Point3<f64>> = cells[0].iter().map(|&v| v10[v as usize]).collect();
        let rigid: Vec<Box<dyn Fn(&Point3<f64>) -> Vector3<f64>>> = vec![
            Box::new(|_| Vector3::x()),
            Box::new(|_| Vector3::y()),
            Box::new(|_| Vector3::z()),
            Box::new(|p| Vector3::x().cross(&p.coords)),
            Box::new(|p| Vector3::y().cross(&p.coords)),
            Box::new(|p| Vector3::z().cross(&p.coords)),
        ];
        for r in &rigid {
            let u: Vec<f64> = x
                .iter()
                .flat_map(|p| r(p).iter().copied().collect::<Vec<_>>())
                .collect();
            for row in 0..nd {
                let s: f64 = (0..nd).map(|c| ke[row * nd + c] * u[c]).sum();
                assert!(s.abs() < 1e-10 * scale, "row {row}: {s}");
            }
        }
    }
}

#[cfg(test)]
mod scatter_tests {
    use super::*;
    use crate::dofs::NodeConstraint;
    use gut_mesh::samples::annulus_tets;
    use nalgebra::Vector3;

    /// The parallel scattered sum gives the plain sequential one (to
    /// rounding; its bits when no term is one job's own), the same bits
    /// every time, with constrained nodes (two unknowns) among the terms;
    /// numbered in a spatial order, most terms are one job's own.
    #[test]
    fn the_parallel_scatter_gives_the_sequential_sum() {
        let m = annulus_tets(1.0, 1.5, 2.0, 2, 12, 6);
        let n = m.vertices.len();
        let cons: Vec<NodeConstraint> = (0..n as u32)
            .filter(|&v| m.vertices[v as usize].z == 0.0)
            .map(|v| NodeConstraint {
                node: v,
                normal: Vector3::new(0.1, 0.2, 1.0),
                value: 0.01,
            })
            .collect();
        let order = crate::spatial_order(&m.vertices);
        for ordered in [false, true] {
            let space = Space::ordered(
                n,
                &cons,
                Some(&vec![true; n]),
                0,
                ordered.then_some(&order[..]),
            )
            .unwrap();
            let terms: Vec<(Vec<u32>, bool)> = m.tets.iter().map(|t| (t.to_vec(), true)).collect();
            let pat = pattern(&space, &terms, &[]);
            let sc = Scatter::new(&space, &terms, &pat);
            // both paths of the scatter are taken: plain terms and constrained
            assert!(sc.simple.iter().any(|s| *s) && sc.simple.iter().any(|s| !*s));
            let parts = (2 * rayon::current_num_threads()).max(1);
            let bounds: Vec<usize> = (0..=parts).map(|k| k * pat.n / parts).collect();
            let (own, shared) = sc.owners(terms.len(), &bounds);
            let owned: usize = own.iter().map(Vec::len).sum();
            assert_eq!(owned + shared.len(), terms.len());
            let value = |i: usize, k: usize| (((i * 131 + k * 17) % 97) as f64 - 48.0) / 7.0;
            let term = |i: usize| -> Result<Term, ()> {
                Ok(Term {
                    nodes: terms[i].0.clone(),
                    with_pressure: true,
                    r: (0..16).map(|k| value(i, k)).collect(),
                    k: (0..256).map(|k| value(i, k + 16)).collect(),
                })
            };
            let into = |i: usize, e: &mut TermValues| -> Result<(), ()> {
                e.r.extend((0..16).map(|k| value(i, k)));
                e.k.extend((0..256).map(|k| value(i, k + 16)));
                Ok(())
            };
            let (mut a1, mut r1) = (pat.clone(), vec![0.0; space.len()]);
            assemble_terms(&space, &mut a1, &mut r1, terms.len(), &term).unwrap();
            let run = || {
                let (mut a2, mut r2) = (pat.clone(), vec![0.0; space.len()]);
                assemble_scattered(&sc, &mut a2, &mut r2, terms.len(), &into).unwrap();
                (a2, r2)
            };
            let (a2, r2) = run();
            assert!(r1.iter().any(|x| *x != 0.0));
            let close = |x: &[f64], y: &[f64]| {
                x.iter()
                    .zip(y)
                    .all(|(p, q)| (p - q).abs() <= 1e-12 * (1.0 + p.abs()))
            };
            assert!(close(&r1, &r2) && close(&a1.values, &a2.values));
            if owned == 0 {
                assert_eq!(r1, r2);
                assert_eq!(a1.values, a2.values);
            }
            if ordered && parts > 1 {
                assert!(owned > terms.len() / 2, "{owned} of {}", terms.len());
                assert!(!shared.is_empty());
            }
            let (a3, r3) = run();
            assert_eq!((a2.values, r2), (a3.values, r3));
        }
    }
}
