//! fibres: Laplace–Dirichlet rule-based fibre directions (SPEC §4.4).
//!
//! n_l = ∇ζ_z/|∇ζ_z| (longitudinal), n_r from ∇ζ_r made normal to n_l
//! (radial, lumen → serosa), n_c = n_r × n_l (circumferential), so that
//! (n_l, n_c, n_r) is a right-handed orthonormal frame; the two diagonal
//! families are n_c rotated by ±θ about the wall normal n_r:
//! n_d1,2 = cos θ · n_c ± sin θ · n_l. Per cell from the cell gradients;
//! per node from the volume-weighted average of the cell gradients around
//! it, then normalised.

use crate::fem::P1;
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The stage's parameters (`[fibres]`; checked by the parameters' rules).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FibreParams {
    /// The diagonal families' angle from the circumferential direction,
    /// degrees, in [0, 90] (Table 3: 39.5).
    pub angle: f64,
}

/// The five unit fields at a set of locations (nodes or cells).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Fibres {
    pub l: Vec<Vector3<f64>>,
    pub c: Vec<Vector3<f64>>,
    pub r: Vec<Vector3<f64>>,
    pub d1: Vec<Vector3<f64>>,
    pub d2: Vec<Vector3<f64>>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct FibreReport {
    pub angle_deg: f64,
    /// Locations where ∇ζ_z vanished or ∇ζ_r was parallel to it (a
    /// fallback direction was used): should be 0 on a tube.
    pub degenerate_nodes: usize,
    pub degenerate_cells: usize,
}

/// The frame at one location; `None` when the gradients give no frame.
pub fn frame(gz: &Vector3<f64>, gr: &Vector3<f64>, angle: f64) -> Option<[Vector3<f64>; 5]> {
    let nz = gz.norm();
    if !(nz > 0.0) || !nz.is_finite() {
        return None;
    }
    let l = gz / nz;
    let r0 = gr - l * l.dot(gr);
    let nr = r0.norm();
    if !(nr > 1e-9 * gr.norm().max(f64::MIN_POSITIVE)) || !nr.is_finite() {
        return None;
    }
    let r = r0 / nr;
    let c = r.cross(&l);
    let (s, co) = angle.sin_cos();
    Some([l, c, r, c * co + l * s, c * co - l * s])
}

/// Fibres at nodes and cells from the nodal fields ζ_z and ζ_r; `angle` in
/// radians.
pub fn fibres(
    p1: &P1,
    zeta_z: &[f64],
    zeta_r: &[f64],
    angle: f64,
) -> (Fibres, Fibres, FibreReport) {
    let build = |gz: Vec<Vector3<f64>>, gr: Vec<Vector3<f64>>| -> (Fibres, usize) {
        let frames: Vec<Option<[Vector3<f64>; 5]>> = gz
            .par_iter()
            .zip(&gr)
            .map(|(a, b)| frame(a, b, angle))
            .collect();
        let bad = frames.iter().filter(|f| f.is_none()).count();
        let mut out = Fibres::default();
        for f in frames {
            // fallback: any orthonormal frame (counted above)
            let f = f.unwrap_or_else(|| {
                frame(&Vector3::x(), &Vector3::y(), angle).unwrap_or([Vector3::x(); 5])
            });
            out.l.push(f[0]);
            out.c.push(f[1]);
            out.r.push(f[2]);
            out.d1.push(f[3]);
            out.d2.push(f[4]);
        }
        (out, bad)
    };
    let (nodes, bad_n) = build(p1.nodal_gradients(zeta_z), p1.nodal_gradients(zeta_r));
    let (cells, bad_c) = build(p1.cell_gradients(zeta_z), p1.cell_gradients(zeta_r));
    (
        nodes,
        cells,
        FibreReport {
            angle_deg: angle.to_degrees(),
            degenerate_nodes: bad_n,
            degenerate_cells: bad_c,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::centreline::{centreline, default_solver, harmonic, CentrelineParams};
    use crate::samples::{annulus_tets, swept_annulus_tets, Centreline};

    fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
        a.dot(b).clamp(-1.0, 1.0).acos().to_degrees()
    }

    #[test]
    fn straight_cylinder_fibres_match_the_cylindrical_frame() {
        let (ri, ro, len) = (1.0, 1.5, 6.0);
        let m = annulus_tets(ri, ro, len, 4, 96, 48);
        let p1 = P1::new(&m.vertices, &m.tets).unwrap();
        let (zz, _) = harmonic(&m, &p1, "inlet", "outlet", default_solver()).unwrap();
        let (zr, _) = harmonic(&m, &p1, "lumen", "serosa", default_solver()).unwrap();
        let theta = 39.5f64.to_radians();
        let (nodes, cells, rep) = fibres(&p1, &zz, &zr, theta);
        assert_eq!((rep.degenerate_nodes, rep.degenerate_cells), (0, 0));
        let mut worst: f64 = 0.0;
        for (i, q) in m.vertices.iter().enumerate() {
            // every frame orthonormal, right-handed, diagonals at ±θ
            let (l, c, r) = (nodes.l[i], nodes.c[i], nodes.r[i]);
            for v in [l, c, r, nodes.d1[i], nodes.d2[i]] {
                assert!((v.norm() - 1.0).abs() < 1e-9);
            }
            assert!(l.dot(&c).abs() < 1e-9 && l.dot(&r).abs() < 1e-9 && c.dot(&r).abs() < 1e-9);
            assert!((l.cross(&c) - r).norm() < 1e-9);
            for (d, sign) in [(nodes.d1[i], 1.0), (nodes.d2[i], -1.0)] {
                assert!((d.dot(&c) - theta.cos()).abs() < 1e-9);
                assert!((d.dot(&l) - sign * theta.sin()).abs() < 1e-9);
                assert!(d.dot(&r).abs() < 1e-9);
            }
            // against e_z, e_r and e_r × e_z away from the ends
            if q.z < ro || q.z > len - ro {
                continue;
            }
            let er = Vector3::new(q.x, q.y, 0.0).normalize();
            let ez = Vector3::z();
            worst = worst
                .max(angle(&l, &ez))
                .max(angle(&r, &er))
                .max(angle(&c, &er.cross(&ez)));
        }
        // (measured 0.68° with 96 cells round; 1.01° with 64: the error is
        // the polygonal section's)
        assert!(worst < 1.0, "nodal fibres up to {worst}° off");
        let mut worst_cell: f64 = 0.0;
        for (k, t) in m.tets.iter().enumerate() {
            let cen = t
                .iter()
                .fold(Vector3::zeros(), |a, &v| a + m.vertices[v as usize].coords)
                / 4.0;
            if cen.z < ro || cen.z > len - ro {
                continue;
            }
            let er = Vector3::new(cen.x, cen.y, 0.0).normalize();
            worst_cell = worst_cell
                .max(angle(&cells.l[k], &Vector3::z()))
                .max(angle(&cells.r[k], &er));
        }
        assert!(worst_cell < 1.0, "cell fibres up to {worst_cell}° off");
    }

    #[test]
    fn c_loop_longitudinal_fibres_follow_the_centreline() {
        let a = Centreline::Arc {
            bend: 4.0,
            angle: 270f64.to_radians(),
        };
        let m = swept_annulus_tets(&a, 1.0, 1.3, 2, 40, 126);
        let p1 = P1::new(&m.vertices, &m.tets).unwrap();
        let (zz, st) = harmonic(&m, &p1, "inlet", "outlet", default_solver()).unwrap();
        let (zr, _) = harmonic(&m, &p1, "lumen", "serosa", default_solver()).unwrap();
        let (curve, _) = centreline(&m, &zz, &CentrelineParams::default(), st).unwrap();
        let (nodes, _, _) = fibres(&p1, &zz, &zr, 0.5);
        let mut worst: f64 = 0.0;
        for (i, &z) in zz.iter().enumerate() {
            let s = curve.s_of_zeta(z);
            if s < 1.5 || s > curve.length() - 1.5 {
                continue;
            }
            let (_, t, _, _) = curve.frame_at(s);
            worst = worst.max(angle(&nodes.l[i], &t));
        }
        assert!(
            worst < 5.0,
            "n_l up to {worst}° from the centreline tangent"
        );
    }
}
