//! Degrees of freedom of nodal spaces, with constraints eliminated.
//!
//! A [`Space`] numbers the unknowns of a vector field (three displacement
//! components per node) and, for the mixed u–p formulations, a scalar
//! pressure on every node (P1/P1) or on a subset of them (the vertices of
//! P2/P1, Taylor–Hood). A scalar space is the P1 of [`crate::P1`].
//!
//! Constraints on a node's displacement, `u · n_k = g_k` for up to three
//! directions (a sliding end: one direction, the end's normal; a fixed
//! node: three), are eliminated, not penalised: the node keeps only the
//! components in the orthogonal complement of the constrained directions,
//! `u = Σ g_k n_k + T ũ` with `T` an orthonormal basis of the complement.
//! Element vectors and matrices are given in the full layout (per node the
//! three Cartesian components, then the pressures) and reduced by `T`, so
//! the reduced system stays symmetric when the element matrices are.
//!
//! Global linear constraints (the rigid modes a problem's boundaries leave
//! free) take one Lagrange multiplier each, numbered after the field
//! unknowns.
//!
//! Unknowns are numbered node by node (a node's displacement components,
//! then its pressure; the nodes in their order or in one given), then the
//! multipliers.

use nalgebra::Vector3;

/// A constraint `u · normal = value` on one node's displacement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeConstraint {
    pub node: u32,
    pub normal: Vector3<f64>,
    pub value: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DofError {
    #[error("constraint on node {node}, which the mesh does not have ({nodes} nodes)")]
    BadNode { node: u32, nodes: usize },
    #[error("constraint on node {node} has a zero or non-finite normal")]
    BadNormal { node: u32 },
    #[error("the constraints on node {node} contradict each other")]
    Contradictory { node: u32 },
    #[error("the order of the nodes is not a permutation of them")]
    BadOrder,
}

/// Unknowns of a displacement field with an optional pressure.
#[derive(Debug, Clone)]
pub struct Space {
    n_nodes: usize,
    /// First unknown of each node's displacement, and how many it has (0–3).
    u_first: Vec<usize>,
    u_count: Vec<u8>,
    /// The first `u_count` columns: an orthonormal basis of the node's free
    /// displacements.
    basis: Vec<[Vector3<f64>; 3]>,
    /// The prescribed part Σ g_k n_k of each node's displacement.
    offset: Vec<Vector3<f64>>,
    /// The constrained directions, orthonormalised, and their prescribed
    /// values.
    constrained: Vec<Vec<(Vector3<f64>, f64)>>,
    /// Pressure unknown of each node (`usize::MAX`: none).
    p_dof: Vec<usize>,
    n_multipliers: usize,
    n_field: usize,
}

const NONE: usize = usize::MAX;

/// An order of points (a mesh's nodes, the centres of its cells) that
/// keeps near ones together: by their Morton code, the bits of the three
/// coordinates (21 each, scaled to the bounding box) interleaved. Ties
/// keep the given order. (A bundle's tetrahedron spans half the node
/// numbers in the median: gmsh's numbering is not local.)
pub fn spatial_order(points: &[nalgebra::Point3<f64>]) -> Vec<u32> {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    // 21 bits, each moved to every third place
    let spread = |v: u64| {
        let mut x = v & 0x1f_ffff;
        x = (x | x << 32) & 0x1f_0000_0000_ffff;
        x = (x | x << 16) & 0x1f_0000_ff00_00ff;
        x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
        x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
        (x | x << 2) & 0x1249_2492_4924_9249
    };
    let key = |p: &nalgebra::Point3<f64>| {
        (0..3).fold(0u64, |acc, k| {
            let w = (hi[k] - lo[k]).max(f64::MIN_POSITIVE);
            let q = ((p[k] - lo[k]) / w * 2_097_151.0).clamp(0.0, 2_097_151.0) as u64;
            acc | spread(q) << k
        })
    };
    let keys: Vec<u64> = points.iter().map(key).collect();
    let mut order: Vec<u32> = (0..points.len() as u32).collect();
    order.sort_by_key(|&i| keys[i as usize]);
    order
}

impl Space {
    /// A displacement field on `n_nodes` nodes with `constraints`, a pressure
    /// on the nodes `pressure_on` marks (None: no pressure; every entry
    /// true: P1/P1), and `multipliers` global constraints.
    pub fn new(
        n_nodes: usize,
        constraints: &[NodeConstraint],
        pressure_on: Option<&[bool]>,
        multipliers: usize,
    ) -> Result<Space, DofError> {
        Space::ordered(n_nodes, constraints, pressure_on, multipliers, None)
    }

    /// [`Space::new`] with the nodes' unknowns numbered in `order` (a
    /// permutation of the nodes; None: node by node), the multipliers
    /// after them. A mesh's own numbering need not be local; numbered in
    /// a [`spatial_order`], the unknowns of a cell are near each other,
    /// and so are the matrix columns that assembly and products touch one
    /// after another.
    pub fn ordered(
        n_nodes: usize,
        constraints: &[NodeConstraint],
        pressure_on: Option<&[bool]>,
        multipliers: usize,
        order: Option<&[u32]>,
    ) -> Result<Space, DofError> {
        if let Some(o) = order {
            let mut seen = vec![false; n_nodes];
            for &v in o {
                match seen.get_mut(v as usize) {
                    Some(s) if !*s => *s = true,
                    _ => {
                        return Err(DofError::BadNode {
                            node: v,
                            nodes: n_nodes,
                        })
                    }
                }
            }
            if o.len() != n_nodes {
                return Err(DofError::BadOrder);
            }
        }
        let mut constrained: Vec<Vec<(Vector3<f64>, f64)>> = vec![Vec::new(); n_nodes];
        for c in constraints {
            let v = c.node as usize;
            if v >= n_nodes {
                return Err(DofError::BadNode {
                    node: c.node,
                    nodes: n_nodes,
                });
            }
            let len = c.normal.norm();
            if !(len > 0.0 && len.is_finite() && c.value.is_finite()) {
                return Err(DofError::BadNormal { node: c.node });
            }
            // Gram–Schmidt against the node's earlier directions; a direction
            // they already span must agree with them
            let (mut n, mut g) = (c.normal / len, c.value / len);
            for (m, h) in &constrained[v] {
                let d = n.dot(m);
                n -= d * m;
                g -= d * h;
            }
            let r = n.norm();
            if r < 1e-6 {
                if g.abs() > 1e-9 * (1.0 + c.value.abs()) {
                    return Err(DofError::Contradictory { node: c.node });
                }
                continue;
            }
            constrained[v].push((n / r, g / r));
        }
        let mut u_first = vec![0; n_nodes];
        let mut u_count = vec![0; n_nodes];
        let mut basis = vec![[Vector3::zeros(); 3]; n_nodes];
        let mut offset = vec![Vector3::zeros(); n_nodes];
        let mut p_dof = vec![NONE; n_nodes];
        let mut next = 0;
        for k in 0..n_nodes {
            let v = order.map_or(k, |o| o[k] as usize);
            let cons = &constrained[v];
            let free = complement(cons);
            u_first[v] = next;
            u_count[v] = free.len() as u8;
            next += free.len();
            basis[v][..free.len()].copy_from_slice(&free);
            offset[v] = cons.iter().map(|(n, g)| n * *g).sum();
            let has_p = pressure_on.is_some_and(|p| p.get(v).copied().unwrap_or(false));
            if has_p {
                p_dof[v] = next;
                next += 1;
            }
        }
        Ok(Space {
            n_nodes,
            u_first,
            u_count,
            basis,
            offset,
            constrained,
            p_dof,
            n_multipliers: multipliers,
            n_field: next,
        })
    }

    /// All unknowns, multipliers included.
    pub fn len(&self) -> usize {
        self.n_field + self.n_multipliers
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn n_nodes(&self) -> usize {
        self.n_nodes
    }

    /// The unknown of global constraint `k`.
    pub fn multiplier(&self, k: usize) -> usize {
        self.n_field + k
    }

    pub fn n_multipliers(&self) -> usize {
        self.n_multipliers
    }

    pub fn has_pressure(&self, node: usize) -> bool {
        self.p_dof[node] != NONE
    }

    /// The pressure unknown of `node`, if it has one.
    pub fn pressure_dof(&self, node: usize) -> Option<usize> {
        (self.p_dof[node] != NONE).then_some(self.p_dof[node])
    }

    /// The unknowns of `node`'s displacement and the directions they move
    /// it in.
    pub fn displacement_dofs(
        &self,
        node: usize,
    ) -> impl Iterator<Item = (usize, Vector3<f64>)> + '_ {
        (0..self.u_count[node] as usize).map(move |k| (self.u_first[node] + k, self.basis[node][k]))
    }

    /// The directions constrained at `node` with their prescribed values.
    pub fn constraints(&self, node: usize) -> &[(Vector3<f64>, f64)] {
        &self.constrained[node]
    }

    /// Change the prescribed values of `node`'s constraints, in the order
    /// they are kept (a load step of a prescribed displacement).
    pub fn set_prescribed(&mut self, node: usize, values: &[f64]) {
        for (c, &g) in self.constrained[node].iter_mut().zip(values) {
            c.1 = g;
        }
        self.offset[node] = self.constrained[node].iter().map(|(n, g)| n * *g).sum();
    }

    /// The prescribed part of `node`'s displacement, Σ g_k n_k.
    pub fn prescribed(&self, node: usize) -> Vector3<f64> {
        self.offset[node]
    }

    /// `node`'s displacement for the unknowns `x`.
    pub fn displacement(&self, x: &[f64], node: usize) -> Vector3<f64> {
        let mut u = self.offset[node];
        for (d, t) in self.displacement_dofs(node) {
            u += t * x[d];
        }
        u
    }

    pub fn pressure(&self, x: &[f64], node: usize) -> f64 {
        self.pressure_dof(node).map_or(0.0, |d| x[d])
    }

    /// The expected pivot sign of each unknown: + for displacements, − for
    /// pressures and multipliers (for [`crate::Ldlt`]).
    pub fn signs(&self) -> Vec<i8> {
        let mut s = vec![1i8; self.len()];
        for &d in self.p_dof.iter().filter(|&&d| d != NONE) {
            s[d] = -1;
        }
        for k in 0..self.n_multipliers {
            s[self.multiplier(k)] = -1;
        }
        s
    }

    /// Values of a cell in the full layout: the three components of every
    /// node's displacement, node by node, then the pressure of every node
    /// that has one.
    pub fn gather(&self, x: &[f64], nodes: &[u32], with_pressure: bool) -> Vec<f64> {
        let mut out = vec![0.0; 4 * nodes.len()];
        let n = self.gather_to(x, nodes, with_pressure, &mut out);
        out.truncate(n);
        out
    }

    /// [`Space::gather`] into `out` (at least four values a node long),
    /// without allocating: how many values it wrote.
    pub fn gather_to(
        &self,
        x: &[f64],
        nodes: &[u32],
        with_pressure: bool,
        out: &mut [f64],
    ) -> usize {
        let mut n = 0;
        for &v in nodes {
            let u = self.displacement(x, v as usize);
            out[n..n + 3].copy_from_slice(&[u.x, u.y, u.z]);
            n += 3;
        }
        for &v in nodes.iter().filter(|_| with_pressure) {
            if self.has_pressure(v as usize) {
                out[n] = self.pressure(x, v as usize);
                n += 1;
            }
        }
        n
    }

    /// For each entry of a cell's full layout (see [`Space::gather`]), the
    /// unknowns it depends on and with what coefficient. Without
    /// `with_pressure` the layout has the displacements only (a boundary
    /// term's).
    pub fn cell_map(&self, nodes: &[u32], with_pressure: bool) -> Vec<Vec<(usize, f64)>> {
        let mut out = Vec::with_capacity(4 * nodes.len());
        for &v in nodes {
            for i in 0..3 {
                out.push(
                    self.displacement_dofs(v as usize)
                        .map(|(d, t)| (d, t[i]))
                        .filter(|(_, c)| *c != 0.0)
                        .collect(),
                );
            }
        }
        for &v in nodes.iter().filter(|_| with_pressure) {
            if let Some(d) = self.pressure_dof(v as usize) {
                out.push(vec![(d, 1.0)]);
            }
        }
        out
    }
}

/// An orthonormal basis of the complement of the orthonormal `cons`.
fn complement(cons: &[(Vector3<f64>, f64)]) -> Vec<Vector3<f64>> {
    let mut out: Vec<Vector3<f64>> = Vec::new();
    for e in [Vector3::x(), Vector3::y(), Vector3::z()] {
        if out.len() + cons.len() == 3 {
            break;
        }
        let mut v = e;
        for (n, _) in cons {
            v -= n * n.dot(&v);
        }
        for b in &out {
            v -= b * b.dot(&v);
        }
        let r = v.norm();
        if r > 0.3 {
            out.push(v / r);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Numbered in a given order: each node's unknowns (displacements,
    /// then pressure) in its place in the order, the multipliers last;
    /// an order that is not a permutation of the nodes is refused.
    #[test]
    fn nodes_are_numbered_in_the_order_given() {
        let cons = [NodeConstraint {
            node: 1,
            normal: Vector3::x(),
            value: 0.5,
        }];
        let s = Space::ordered(3, &cons, Some(&[true; 3]), 1, Some(&[2, 0, 1])).unwrap();
        let u = |v: usize| s.displacement_dofs(v).map(|d| d.0).collect::<Vec<_>>();
        assert_eq!((u(2), s.pressure_dof(2)), (vec![0, 1, 2], Some(3)));
        assert_eq!((u(0), s.pressure_dof(0)), (vec![4, 5, 6], Some(7)));
        assert_eq!((u(1), s.pressure_dof(1)), (vec![8, 9], Some(10)));
        assert_eq!((s.multiplier(0), s.len()), (11, 12));
        assert_eq!(s.prescribed(1), Vector3::new(0.5, 0.0, 0.0));
        let minus: Vec<usize> = (0..s.len()).filter(|&d| s.signs()[d] < 0).collect();
        assert_eq!(minus, vec![3, 7, 10, 11]);
        for bad in [&[0u32, 0, 1][..], &[0, 1], &[0, 1, 3]] {
            assert!(
                Space::ordered(3, &[], None, 0, Some(bad)).is_err(),
                "{bad:?}"
            );
        }
    }

    /// Points on a line, shuffled, come back in their order along it; near
    /// points of a grid stay near.
    #[test]
    fn a_spatial_order_keeps_near_points_together() {
        let xs = [3.0, 0.5, 2.0, 9.0, 4.5, 1.0];
        let line: Vec<nalgebra::Point3<f64>> = xs
            .iter()
            .map(|&x| nalgebra::Point3::new(x, 1.0, -2.0))
            .collect();
        assert_eq!(spatial_order(&line), vec![1, 5, 2, 0, 4, 3]);
        let grid: Vec<nalgebra::Point3<f64>> = (0..16 * 16 * 16)
            .map(|k| nalgebra::Point3::new((k % 16) as f64, (k / 16 % 16) as f64, (k / 256) as f64))
            .collect();
        let o = spatial_order(&grid);
        let jump = |o: &[u32]| -> f64 {
            o.windows(2)
                .map(|w| (grid[w[0] as usize] - grid[w[1] as usize]).norm())
                .sum::<f64>()
                / (o.len() - 1) as f64
        };
        let mut sorted = o.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..4096).collect::<Vec<u32>>());
        // each step of the Morton order is short on average (1.46 cells
        // here; row by row, about 1.9; in a random order, about 10)
        assert!(jump(&o) < 2.0, "{}", jump(&o));
    }

    #[test]
    fn a_sliding_node_keeps_two_unknowns_in_its_plane_and_its_prescribed_part() {
        let n = Vector3::new(1.0, 2.0, 2.0);
        let s = Space::new(
            3,
            &[NodeConstraint {
                node: 1,
                normal: n,
                value: 0.6,
            }],
            Some(&[true, true, false]),
            2,
        )
        .unwrap();
        // node 0: 3 + p; node 1: 2 + p; node 2: 3; two multipliers
        assert_eq!(s.len(), 4 + 3 + 3 + 2);
        assert_eq!(s.signs().iter().filter(|&&x| x < 0).count(), 4);
        let dofs: Vec<_> = s.displacement_dofs(1).collect();
        assert_eq!(dofs.len(), 2);
        for (_, t) in &dofs {
            assert!(t.dot(&n).abs() < 1e-14 && (t.norm() - 1.0).abs() < 1e-14);
        }
        assert!(dofs[0].1.dot(&dofs[1].1).abs() < 1e-14);
        // whatever the unknowns, u · n̂ is the prescribed value
        let x: Vec<f64> = (0..s.len()).map(|i| (i as f64).sin()).collect();
        let u = s.displacement(&x, 1);
        assert!((u.dot(&(n / 3.0)) - 0.6 / 3.0).abs() < 1e-14, "{u}");
        // gather and cell_map agree
        let full = s.gather(&x, &[0, 1, 2], true);
        let map = s.cell_map(&[0, 1, 2], true);
        assert_eq!(full.len(), 9 + 2);
        assert_eq!(s.cell_map(&[0, 1, 2], false).len(), 9);
        assert_eq!(full.len(), map.len());
        for (k, (f, m)) in full.iter().zip(&map).enumerate() {
            let lin: f64 = m.iter().map(|(d, c)| c * x[*d]).sum();
            let off = if (3..6).contains(&k) {
                s.offset[1][k - 3]
            } else {
                0.0
            };
            assert!((f - lin - off).abs() < 1e-14, "{k}");
        }
    }

    #[test]
    fn repeated_and_contradictory_constraints() {
        let c = |n: [f64; 3], g| NodeConstraint {
            node: 0,
            normal: Vector3::from(n),
            value: g,
        };
        // the same plane twice is one constraint
        let s = Space::new(
            1,
            &[c([0.0, 0.0, 1.0], 0.1), c([0.0, 0.0, 2.0], 0.2)],
            None,
            0,
        )
        .unwrap();
        assert_eq!(s.len(), 2);
        // three directions fix the node
        let s = Space::new(
            1,
            &[
                c([1.0, 0.0, 0.0], 0.1),
                c([1.0, 1.0, 0.0], 0.3),
                c([0.0, 0.0, 1.0], -0.2),
            ],
            None,
            0,
        )
        .unwrap();
        assert_eq!(s.len(), 0);
        let u = s.displacement(&[], 0);
        assert!((u - Vector3::new(0.1, 0.2, -0.2)).norm() < 1e-14, "{u}");
        assert_eq!(
            Space::new(
                1,
                &[c([0.0, 0.0, 1.0], 0.1), c([0.0, 0.0, 1.0], 0.2)],
                None,
                0
            )
            .unwrap_err(),
            DofError::Contradictory { node: 0 }
        );
        assert!(matches!(
            Space::new(1, &[c([0.0, 0.0, 0.0], 0.1)], None, 0),
            Err(DofError::BadNormal { .. })
        ));
    }
}
