//! Tetrahedral elements (linear Tet4, quadratic Tet10) and quadrature
//! rules on the reference tetrahedron {ξ, η, ζ ≥ 0, ξ + η + ζ ≤ 1}.
//!
//! Tet10's nodes: the four corners, then the midpoints of the edges in
//! [`TET10_EDGES`] order (gmsh's second-order tetrahedron, element type 11).

use nalgebra::{Matrix3, Point3, Vector3};

/// The edges whose midpoints are Tet10's nodes 4–9, as corner pairs.
pub const TET10_EDGES: [[usize; 2]; 6] = [[0, 1], [1, 2], [2, 0], [3, 0], [3, 2], [3, 1]];

/// A Lagrange element on the reference tetrahedron.
pub trait Element: Sync {
    /// Nodes per element.
    fn nodes(&self) -> usize;
    /// Shape functions and their reference gradients at `xi`.
    fn eval(&self, xi: [f64; 3], n: &mut [f64], dn: &mut [Vector3<f64>]);
    /// The nodes' reference coordinates.
    fn reference_nodes(&self) -> Vec<[f64; 3]>;
}

/// Linear tetrahedron: N = (1 − ξ − η − ζ, ξ, η, ζ).
#[derive(Debug, Clone, Copy, Default)]
pub struct Tet4;

/// Quadratic tetrahedron: corners λ(2λ − 1), edges 4 λ_a λ_b.
#[derive(Debug, Clone, Copy, Default)]
pub struct Tet10;

/// Barycentric coordinates of `xi` and their (constant) gradients.
fn barycentric(xi: [f64; 3]) -> ([f64; 4], [Vector3<f64>; 4]) {
    let [x, y, z] = xi;
    (
        [1.0 - x - y - z, x, y, z],
        [
            Vector3::new(-1.0, -1.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
        ],
    )
}

const CORNERS: [[f64; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
];

impl Element for Tet4 {
    fn nodes(&self) -> usize {
        4
    }
    fn eval(&self, xi: [f64; 3], n: &mut [f64], dn: &mut [Vector3<f64>]) {
        let (l, dl) = barycentric(xi);
        n[..4].copy_from_slice(&l);
        dn[..4].copy_from_slice(&dl);
    }
    fn reference_nodes(&self) -> Vec<[f64; 3]> {
        CORNERS.to_vec()
    }
}

impl Element for Tet10 {
    fn nodes(&self) -> usize {
        10
    }
    fn eval(&self, xi: [f64; 3], n: &mut [f64], dn: &mut [Vector3<f64>]) {
        let (l, dl) = barycentric(xi);
        for k in 0..4 {
            n[k] = l[k] * (2.0 * l[k] - 1.0);
            dn[k] = dl[k] * (4.0 * l[k] - 1.0);
        }
        for (e, [a, b]) in TET10_EDGES.iter().enumerate() {
            n[4 + e] = 4.0 * l[*a] * l[*b];
            dn[4 + e] = (dl[*a] * l[*b] + dl[*b] * l[*a]) * 4.0;
        }
    }
    fn reference_nodes(&self) -> Vec<[f64; 3]> {
        let mut v = CORNERS.to_vec();
        for [a, b] in TET10_EDGES {
            v.push(std::array::from_fn(|i| {
                0.5 * (CORNERS[a][i] + CORNERS[b][i])
            }));
        }
        v
    }
}

/// A quadrature rule: points and weights (summing to 1/6, the reference
/// tetrahedron's volume).
#[derive(Debug, Clone, PartialEq)]
pub struct Quadrature {
    pub points: Vec<[f64; 3]>,
    pub weights: Vec<f64>,
    /// Polynomials up to this degree are integrated exactly.
    pub degree: usize,
}

impl Quadrature {
    /// The cheapest rule here exact to `degree` (1, 2 or up to 5): the
    /// centroid, 4 points, or 14 points (positive weights).
    pub fn of_degree(degree: usize) -> Quadrature {
        match degree {
            0 | 1 => Quadrature {
                points: vec![[0.25; 3]],
                weights: vec![1.0 / 6.0],
                degree: 1,
            },
            2 => {
                let (a, b) = (0.138_196_601_125_010_5, 0.585_410_196_624_968_5);
                Quadrature {
                    points: vec![[a, a, a], [b, a, a], [a, b, a], [a, a, b]],
                    weights: vec![1.0 / 24.0; 4],
                    degree: 2,
                }
            }
            _ => {
                // degree 5 with 14 points (Walkington's rule)
                let mut points = Vec::new();
                let mut weights = Vec::new();
                for (a, w) in [
                    (0.092_735_250_310_891_2, 0.012_248_840_519_393_66),
                    (0.310_885_919_263_300_6, 0.018_781_320_953_002_64),
                ] {
                    let b = 1.0 - 3.0 * a;
                    for p in [[a, a, a], [b, a, a], [a, b, a], [a, a, b]] {
                        points.push(p);
                        weights.push(w);
                    }
                }
                let (c, w) = (0.454_496_295_874_350_4, 0.007_091_003_462_846_911);
                let d = 0.5 - c;
                // barycentric (c, c, d, d) and its 6 arrangements; the
                // reference coordinates are the last three
                for bary in [
                    [c, c, d, d],
                    [c, d, c, d],
                    [c, d, d, c],
                    [d, c, c, d],
                    [d, c, d, c],
                    [d, d, c, c],
                ] {
                    points.push([bary[1], bary[2], bary[3]]);
                    weights.push(w);
                }
                Quadrature {
                    points,
                    weights,
                    degree: 5,
                }
            }
        }
    }
}

/// An element's geometry at one quadrature point: shape values, physical
/// gradients and the weight times |J|.
#[derive(Debug, Clone)]
pub struct PointData {
    pub n: Vec<f64>,
    pub grad: Vec<Vector3<f64>>,
    pub weight: f64,
}

/// Why an element cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ElementError {
    #[error(
        "element {cell} is inverted or flat (Jacobian determinant {det:.3e} at a quadrature point)"
    )]
    BadJacobian { cell: usize, det: f64 },
}

/// Shape values, physical gradients and weights of element `cell` with
/// node positions `x` (isoparametric), at every point of `q`.
pub fn point_data(
    el: &dyn Element,
    q: &Quadrature,
    cell: usize,
    x: &[Point3<f64>],
) -> Result<Vec<PointData>, ElementError> {
    let m = el.nodes();
    let mut n = vec![0.0; m];
    let mut dn = vec![Vector3::zeros(); m];
    let mut out = Vec::with_capacity(q.points.len());
    for (xi, w) in q.points.iter().zip(&q.weights) {
        el.eval(*xi, &mut n, &mut dn);
        // J_ij = ∂x_i/∂ξ_j
        let mut j = Matrix3::zeros();
        for k in 0..m {
            j += x[k].coords * dn[k].transpose();
        }
        let det = j.determinant();
        let inv = match j.try_inverse() {
            Some(inv) if det > 0.0 => inv,
            _ => return Err(ElementError::BadJacobian { cell, det }),
        };
        let grad = dn.iter().map(|g| inv.transpose() * g).collect();
        out.push(PointData {
            n: n.clone(),
            grad,
            weight: w * det,
        });
    }
    Ok(out)
}

/// Quadratic tetrahedra from linear ones: a node at the midpoint of every
/// edge (shared between the tetrahedra around it), numbered after the
/// corners. Returns the nodes and the Tet10 cells.
pub fn tet10_from_tet4(
    vertices: &[Point3<f64>],
    tets: &[[u32; 4]],
) -> (Vec<Point3<f64>>, Vec<[u32; 10]>) {
    let mut nodes = vertices.to_vec();
    let mut mid: rustc_hash::FxHashMap<(u32, u32), u32> = Default::default();
    let cells = tets
        .iter()
        .map(|t| {
            let mut c = [0u32; 10];
            c[..4].copy_from_slice(t);
            for (e, [a, b]) in TET10_EDGES.iter().enumerate() {
                let (va, vb) = (t[*a], t[*b]);
                let key = (va.min(vb), va.max(vb));
                c[4 + e] = *mid.entry(key).or_insert_with(|| {
                    let p = Point3::from(
                        (vertices[va as usize].coords + vertices[vb as usize].coords) * 0.5,
                    );
                    nodes.push(p);
                    (nodes.len() - 1) as u32
                });
            }
            c
        })
        .collect();
    (nodes, cells)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn factorial(n: usize) -> f64 {
        (1..=n).map(|k| k as f64).product()
    }

    /// ∫ ξ^a η^b ζ^c over the reference tetrahedron = a! b! c! / (a+b+c+3)!.
    #[test]
    fn quadrature_rules_integrate_monomials_exactly_to_their_degree() {
        for degree in [1, 2, 5] {
            let q = Quadrature::of_degree(degree);
            assert_eq!(q.degree, degree);
            assert!((q.weights.iter().sum::<f64>() - 1.0 / 6.0).abs() < 1e-15);
            assert!(q.weights.iter().all(|&w| w > 0.0));
            for a in 0..=degree {
                for b in 0..=degree - a {
                    for c in 0..=degree - a - b {
                        let got: f64 = q
                            .points
                            .iter()
                            .zip(&q.weights)
                            .map(|(p, w)| {
                                w * p[0].powi(a as i32) * p[1].powi(b as i32) * p[2].powi(c as i32)
                            })
                            .sum();
                        let exact =
                            factorial(a) * factorial(b) * factorial(c) / factorial(a + b + c + 3);
                        assert!(
                            (got - exact).abs() < 1e-14,
                            "degree {degree}: ξ^{a} η^{b} ζ^{c}: {got} vs {exact}"
                        );
                    }
                }
            }
        }
    }

    /// Kronecker at the nodes, partition of unity, gradients summing to
    /// zero, and gradients against central differences.
    #[test]
    fn shape_functions_are_nodal_sum_to_one_and_differentiate_right() {
        let els: [&dyn Element; 2] = [&Tet4, &Tet10];
        for el in els {
            let m = el.nodes();
            let (mut n, mut dn) = (vec![0.0; m], vec![Vector3::zeros(); m]);
            for (i, xi) in el.reference_nodes().iter().enumerate() {
                el.eval(*xi, &mut n, &mut dn);
                for (k, v) in n.iter().enumerate() {
                    let want = if k == i { 1.0 } else { 0.0 };
                    assert!((v - want).abs() < 1e-14, "N_{k}({xi:?}) = {v}");
                }
            }
            let xi = [0.21, 0.17, 0.33];
            el.eval(xi, &mut n, &mut dn);
            assert!((n.iter().sum::<f64>() - 1.0).abs() < 1e-14);
            assert!(dn.iter().fold(Vector3::zeros(), |a, g| a + g).norm() < 1e-13);
            let h = 1e-6;
            for d in 0..3 {
                let (mut np, mut nm) = (vec![0.0; m], vec![0.0; m]);
                let mut scratch = vec![Vector3::zeros(); m];
                let (mut a, mut b) = (xi, xi);
                a[d] += h;
                b[d] -= h;
                el.eval(a, &mut np, &mut scratch);
                el.eval(b, &mut nm, &mut scratch);
                for k in 0..m {
                    let fd = (np[k] - nm[k]) / (2.0 * h);
                    assert!(
                        (fd - dn[k][d]).abs() < 1e-8,
                        "∂N_{k}/∂ξ_{d}: {fd} vs {}",
                        dn[k][d]
                    );
                }
            }
        }
    }

    /// On a straight-sided tetrahedron both elements reproduce the volume,
    /// and a Tet10 built from it reproduces quadratic fields' gradients.
    #[test]
    fn the_geometry_of_a_tetrahedron_is_reproduced() {
        let x4 = [
            Point3::new(0.1, 0.0, 0.0),
            Point3::new(2.0, 0.2, 0.1),
            Point3::new(0.3, 1.5, -0.1),
            Point3::new(0.2, 0.4, 1.2),
        ];
        let vol = (x4[1] - x4[0])
            .cross(&(x4[2] - x4[0]))
            .dot(&(x4[3] - x4[0]))
            / 6.0;
        let (nodes, cells) = tet10_from_tet4(&x4, &[[0, 1, 2, 3]]);
        let x10: Vec<Point3<f64>> = cells[0].iter().map(|&v| nodes[v as usize]).collect();
        let q = Quadrature::of_degree(5);
        for (el, x) in [(&Tet4 as &dyn Element, &x4[..]), (&Tet10, &x10[..])] {
            let pd = point_data(el, &q, 0, x).unwrap();
            let v: f64 = pd.iter().map(|p| p.weight).sum();
            assert!((v - vol).abs() < 1e-13 * vol, "{v} vs {vol}");
        }
        // f = x² + y z: Σ f(x_k) ∇N_k = ∇f exactly for Tet10
        let f = |p: &Point3<f64>| p.x * p.x + p.y * p.z;
        let g = |p: &Point3<f64>| Vector3::new(2.0 * p.x, p.z, p.y);
        for p in point_data(&Tet10, &q, 0, &x10).unwrap() {
            let at = x10
                .iter()
                .zip(&p.n)
                .fold(Vector3::zeros(), |a, (x, n)| a + x.coords * *n);
            let grad = x10
                .iter()
                .zip(&p.grad)
                .fold(Vector3::zeros(), |a, (x, d)| a + d * f(x));
            assert!((grad - g(&Point3::from(at))).norm() < 1e-12);
        }
        // an inverted element is refused
        let flipped = [x4[1], x4[0], x4[2], x4[3]];
        assert!(matches!(
            point_data(&Tet4, &q, 7, &flipped),
            Err(ElementError::BadJacobian { cell: 7, .. })
        ));
    }
}
