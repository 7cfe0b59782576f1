//! Plain owned mesh types shared by every stage.
//!
//! Stages exchange only these types. Geometry libraries (parry, kiddo) are
//! used at the call site and never stored here.

pub use nalgebra::{Point3, Vector3};

/// A triangulated surface with per-face group labels.
///
/// `face_group[f]` indexes `groups`, the names of the groups the user painted
/// on the surface (STL `solid` names, OBJ groups). A surface without groups
/// has one group named `surface`.
#[derive(Debug, Clone, PartialEq)]
pub struct Surface {
    pub vertices: Vec<Point3<f64>>,
    pub triangles: Vec<[u32; 3]>,
    pub face_group: Vec<u32>,
    pub groups: Vec<String>,
}

/// Axis-aligned bounding box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: Point3<f64>,
    pub max: Point3<f64>,
}

impl Aabb {
    pub fn extent(&self) -> Vector3<f64> {
        self.max - self.min
    }
    pub fn diagonal(&self) -> f64 {
        self.extent().norm()
    }
}

impl Surface {
    /// A surface with a single group named `surface`.
    pub fn new(vertices: Vec<Point3<f64>>, triangles: Vec<[u32; 3]>) -> Self {
        let n = triangles.len();
        Surface {
            vertices,
            triangles,
            face_group: vec![0; n],
            groups: vec!["surface".to_string()],
        }
    }

    pub fn triangle_points(&self, f: usize) -> [Point3<f64>; 3] {
        let [a, b, c] = self.triangles[f];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Area-weighted normal (twice the area times the unit normal).
    pub fn face_normal_scaled(&self, f: usize) -> Vector3<f64> {
        let [a, b, c] = self.triangle_points(f);
        (b - a).cross(&(c - a))
    }

    /// Area-weighted vertex normals, unit (zero at a vertex in no face or
    /// whose faces cancel).
    pub fn vertex_normals(&self) -> Vec<Vector3<f64>> {
        let mut n = vec![Vector3::zeros(); self.vertices.len()];
        for f in 0..self.triangles.len() {
            let a = self.face_normal_scaled(f);
            for &v in &self.triangles[f] {
                n[v as usize] += a;
            }
        }
        for x in n.iter_mut() {
            if x.norm() > 0.0 {
                *x = x.normalize();
            }
        }
        n
    }

    pub fn face_area(&self, f: usize) -> f64 {
        0.5 * self.face_normal_scaled(f).norm()
    }

    pub fn area(&self) -> f64 {
        (0..self.triangles.len()).map(|f| self.face_area(f)).sum()
    }

    pub fn bounding_box(&self) -> Option<Aabb> {
        let first = *self.vertices.first()?;
        let mut min = first;
        let mut max = first;
        for p in &self.vertices {
            for k in 0..3 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
            }
        }
        Some(Aabb { min, max })
    }

    /// Mean length of the triangle edges (each interior edge counted twice).
    pub fn mean_edge_length(&self) -> f64 {
        if self.triangles.is_empty() {
            return 0.0;
        }
        let mut sum = 0.0;
        for f in 0..self.triangles.len() {
            let [a, b, c] = self.triangle_points(f);
            sum += (b - a).norm() + (c - b).norm() + (a - c).norm();
        }
        sum / (3.0 * self.triangles.len() as f64)
    }

    /// Signed volume enclosed by the surface (positive when the faces point
    /// outward). Only meaningful for closed surfaces.
    pub fn signed_volume(&self) -> f64 {
        let o = self.centroid();
        let mut v = 0.0;
        for f in 0..self.triangles.len() {
            let [a, b, c] = self.triangle_points(f);
            v += (a - o).dot(&(b - o).cross(&(c - o)));
        }
        v / 6.0
    }

    pub fn centroid(&self) -> Point3<f64> {
        if self.vertices.is_empty() {
            return Point3::origin();
        }
        let mut s = Vector3::zeros();
        for p in &self.vertices {
            s += p.coords;
        }
        Point3::from(s / self.vertices.len() as f64)
    }

    /// Multiply every coordinate by `factor`.
    pub fn scale(&mut self, factor: f64) {
        for p in &mut self.vertices {
            p.coords *= factor;
        }
    }

    /// Drop vertices that no triangle uses, renumbering the triangles.
    pub fn remove_unused_vertices(&mut self) -> usize {
        let before = self.vertices.len();
        self.compact_vertices();
        before - self.vertices.len()
    }

    /// Drop vertices that no triangle uses, renumbering the rest in index
    /// order (their relative order is kept); returns old → new ids
    /// (`u32::MAX` for a dropped vertex).
    pub fn compact_vertices(&mut self) -> Vec<u32> {
        let mut used = vec![false; self.vertices.len()];
        for t in &self.triangles {
            for &v in t {
                used[v as usize] = true;
            }
        }
        let kept = used.iter().filter(|&&u| u).count();
        let mut remap = vec![u32::MAX; self.vertices.len()];
        let mut verts = Vec::with_capacity(kept);
        for (old, p) in self.vertices.iter().enumerate() {
            if used[old] {
                remap[old] = verts.len() as u32;
                verts.push(*p);
            }
        }
        if kept < self.vertices.len() {
            for t in &mut self.triangles {
                for v in t.iter_mut() {
                    *v = remap[*v as usize];
                }
            }
            self.vertices = verts;
        }
        remap
    }

    /// Keep only the faces for which `keep` is true (vertices are kept).
    pub fn retain_faces(&mut self, keep: &[bool]) {
        let mut tris = Vec::with_capacity(self.triangles.len());
        let mut groups = Vec::with_capacity(self.triangles.len());
        for (f, &k) in keep.iter().enumerate() {
            if k {
                tris.push(self.triangles[f]);
                groups.push(self.face_group[f]);
            }
        }
        self.triangles = tris;
        self.face_group = groups;
    }

    /// Number of faces in each group, in group order.
    pub fn group_face_counts(&self) -> Vec<usize> {
        let mut counts = vec![0; self.groups.len()];
        for &g in &self.face_group {
            if let Some(c) = counts.get_mut(g as usize) {
                *c += 1;
            }
        }
        counts
    }
}

/// A parry triangle mesh (with its BVH) over `vertices` and `triangles`,
/// for distance, ray and intersection queries.
pub fn parry_trimesh(
    vertices: &[Point3<f64>],
    triangles: Vec<[u32; 3]>,
) -> Result<parry3d_f64::shape::TriMesh, String> {
    // parry's BVH divides by the spread of the triangles' centres: a spread
    // near the smallest normal number overflows to infinity and the build
    // indexes out of bounds. Coordinates that small are zero to any mesh.
    let flush = |c: f64| if c.abs() < 1e-200 { 0.0 } else { c };
    let v: Vec<parry3d_f64::math::Point<f64>> = vertices
        .iter()
        .map(|p| parry3d_f64::math::Point::new(flush(p.x), flush(p.y), flush(p.z)))
        .collect();
    parry3d_f64::shape::TriMesh::new(v, triangles).map_err(|e| format!("{e:?}"))
}

/// Magic bytes of the internal binary surface format.
const SURFACE_MAGIC: &[u8; 8] = b"GUTSRF01";

/// Errors reading the internal binary surface format (a cache artifact, so a
/// failure here means the cache is damaged, not that the user's input is bad).
#[derive(Debug, thiserror::Error)]
pub enum SurfaceCodecError {
    #[error("not an internal surface file (bad magic)")]
    BadMagic,
    #[error("internal surface file is truncated")]
    Truncated,
    #[error("internal surface file is inconsistent: {0}")]
    Inconsistent(&'static str),
}

impl Surface {
    /// Serialise to the internal little-endian binary format used between
    /// stages (lossless, fast to read back).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(
            32 + self.vertices.len() * 24 + self.triangles.len() * 16 + 64 * self.groups.len(),
        );
        out.extend_from_slice(SURFACE_MAGIC);
        out.extend_from_slice(&(self.vertices.len() as u64).to_le_bytes());
        out.extend_from_slice(&(self.triangles.len() as u64).to_le_bytes());
        out.extend_from_slice(&(self.groups.len() as u64).to_le_bytes());
        for p in &self.vertices {
            for k in 0..3 {
                out.extend_from_slice(&p[k].to_le_bytes());
            }
        }
        for t in &self.triangles {
            for &v in t {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        for &g in &self.face_group {
            out.extend_from_slice(&g.to_le_bytes());
        }
        for name in &self.groups {
            out.extend_from_slice(&(name.len() as u64).to_le_bytes());
            out.extend_from_slice(name.as_bytes());
        }
        out
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Surface, SurfaceCodecError> {
        struct R<'a> {
            b: &'a [u8],
            at: usize,
        }
        impl<'a> R<'a> {
            fn take(&mut self, n: usize) -> Result<&'a [u8], SurfaceCodecError> {
                let end = self.at.checked_add(n).ok_or(SurfaceCodecError::Truncated)?;
                let s = self
                    .b
                    .get(self.at..end)
                    .ok_or(SurfaceCodecError::Truncated)?;
                self.at = end;
                Ok(s)
            }
            fn u64(&mut self) -> Result<u64, SurfaceCodecError> {
                let s = self.take(8)?;
                Ok(u64::from_le_bytes(
                    s.try_into().map_err(|_| SurfaceCodecError::Truncated)?,
                ))
            }
            fn u32(&mut self) -> Result<u32, SurfaceCodecError> {
                let s = self.take(4)?;
                Ok(u32::from_le_bytes(
                    s.try_into().map_err(|_| SurfaceCodecError::Truncated)?,
                ))
            }
            fn f64(&mut self) -> Result<f64, SurfaceCodecError> {
                Ok(f64::from_bits(self.u64()?))
            }
        }
        let mut r = R { b: bytes, at: 0 };
        if r.take(8)? != SURFACE_MAGIC {
            return Err(SurfaceCodecError::BadMagic);
        }
        let nv = r.u64()? as usize;
        let nt = r.u64()? as usize;
        let ng = r.u64()? as usize;
        let need = nv
            .checked_mul(24)
            .and_then(|a| nt.checked_mul(16).map(|b| a + b))
            .ok_or(SurfaceCodecError::Truncated)?;
        if bytes.len() < 32 + need {
            return Err(SurfaceCodecError::Truncated);
        }
        let mut vertices = Vec::with_capacity(nv);
        for _ in 0..nv {
            vertices.push(Point3::new(r.f64()?, r.f64()?, r.f64()?));
        }
        let mut triangles = Vec::with_capacity(nt);
        for _ in 0..nt {
            let t = [r.u32()?, r.u32()?, r.u32()?];
            if t.iter().any(|&v| v as usize >= nv) {
                return Err(SurfaceCodecError::Inconsistent("vertex index out of range"));
            }
            triangles.push(t);
        }
        let mut face_group = Vec::with_capacity(nt);
        for _ in 0..nt {
            let g = r.u32()?;
            if g as usize >= ng {
                return Err(SurfaceCodecError::Inconsistent("group index out of range"));
            }
            face_group.push(g);
        }
        let mut groups = Vec::with_capacity(ng.min(1 << 16));
        for _ in 0..ng {
            let len = r.u64()? as usize;
            let s = r.take(len)?;
            groups.push(
                String::from_utf8(s.to_vec())
                    .map_err(|_| SurfaceCodecError::Inconsistent("group name is not UTF-8"))?,
            );
        }
        if r.at != bytes.len() {
            return Err(SurfaceCodecError::Inconsistent("trailing bytes"));
        }
        Ok(Surface {
            vertices,
            triangles,
            face_group,
            groups,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_round_trip_is_lossless() {
        let mut s = Surface::new(
            vec![
                Point3::new(0.1, 0.2, 0.3),
                Point3::new(1.0 / 3.0, -0.0, 7.0),
                Point3::new(-1e-300, 2.0, 1e300),
            ],
            vec![[0, 1, 2], [2, 1, 0]],
        );
        s.groups.push("ileum ß".into());
        s.face_group[1] = 1;
        let b = s.to_bytes();
        let back = Surface::from_bytes(&b).unwrap();
        assert_eq!(back, s);
        assert!(matches!(
            Surface::from_bytes(&b[..b.len() - 1]),
            Err(SurfaceCodecError::Truncated) | Err(SurfaceCodecError::Inconsistent(_))
        ));
    }

    /// Triangles whose centres spread over less than the smallest normal
    /// number along an axis: parry's BVH build divided by that spread and
    /// indexed out of bounds; the index flushes such values to zero.
    #[test]
    fn a_bvh_over_subnormal_coordinates_builds() {
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        for k in 0..40u32 {
            let x = 2.5e-313 * (1.0 + k as f64 / 40.0);
            // the centres differ along x alone, by subnormal amounts
            vertices.push(Point3::new(x, 0.0, 0.0));
            vertices.push(Point3::new(x, 1.0, 0.0));
            vertices.push(Point3::new(x, 0.0, 1.0));
            triangles.push([3 * k, 3 * k + 1, 3 * k + 2]);
        }
        let m = parry_trimesh(&vertices, triangles).unwrap();
        assert_eq!(m.num_triangles(), 40);
    }

    #[test]
    fn unit_cube_volume_and_area() {
        let s = crate::samples::test_cube();
        assert!((s.signed_volume() - 1.0).abs() < 1e-12);
        assert!((s.area() - 6.0).abs() < 1e-12);
    }
}
