//! Fill small holes with a fan around the hole's centroid; tube openings
//! (loops comparable to the tube's circumference) are left for the open
//! stage.

use crate::mesh::Surface;
use nalgebra::{Point3, Vector3};

pub fn loop_perimeter(s: &Surface, lp: &[u32]) -> f64 {
    (0..lp.len())
        .map(|i| (s.vertices[lp[(i + 1) % lp.len()] as usize] - s.vertices[lp[i] as usize]).norm())
        .sum()
}

/// Close `lp` (a boundary loop that follows its faces' orientation) so that
/// the new faces agree with their neighbours. Returns the faces added.
pub fn fill(s: &mut Surface, lp: &[u32], group: u32) -> usize {
    let n = lp.len();
    if n < 3 {
        return 0;
    }
    if n == 3 {
        s.triangles.push([lp[1], lp[0], lp[2]]);
        s.face_group.push(group);
        return 1;
    }
    let mut c = Vector3::zeros();
    for &i in lp {
        c += s.vertices[i as usize].coords;
    }
    let centre = s.vertices.len() as u32;
    s.vertices.push(Point3::from(c / n as f64));
    for i in 0..n {
        s.triangles.push([lp[(i + 1) % n], lp[i], centre]);
        s.face_group.push(group);
    }
    n
}
