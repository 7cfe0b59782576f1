//! PLY (ASCII and binary) through `ply-rs-bw`: `vertex` elements with
//! `x y z`, `face` elements with a `vertex_indices` (or `vertex_index`)
//! list; polygons are split into fans.

use super::{Place, ReadError, VertexIndexer};
use crate::surface::Surface;
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{DefaultElement, Property};

fn number(p: &Property) -> Option<f64> {
    Some(match p {
        Property::Char(v) => *v as f64,
        Property::UChar(v) => *v as f64,
        Property::Short(v) => *v as f64,
        Property::UShort(v) => *v as f64,
        Property::Int(v) => *v as f64,
        Property::UInt(v) => *v as f64,
        Property::Float(v) => *v as f64,
        Property::Double(v) => *v,
        _ => return None,
    })
}

fn list(p: &Property) -> Option<Vec<i64>> {
    Some(match p {
        Property::ListChar(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUChar(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListShort(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUShort(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListInt(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUInt(v) => v.iter().map(|&x| x as i64).collect(),
        _ => return None,
    })
}

pub fn read(bytes: &[u8]) -> Result<Surface, ReadError> {
    let parser = Parser::<DefaultElement>::new();
    let mut r = bytes;
    let ply = parser.read_ply(&mut r).map_err(|e| ReadError::Format {
        format: "PLY",
        msg: e.to_string(),
    })?;
    let fmt_err = |msg: String| ReadError::Format { format: "PLY", msg };
    let verts = ply
        .payload
        .get("vertex")
        .ok_or_else(|| fmt_err("no `vertex` element".into()))?;
    let mut points = Vec::with_capacity(verts.len());
    for (i, v) in verts.iter().enumerate() {
        let mut p = [0.0; 3];
        for (k, name) in ["x", "y", "z"].iter().enumerate() {
            p[k] = v
                .get(*name)
                .and_then(number)
                .ok_or_else(|| fmt_err(format!("vertex {i} has no numeric `{name}`")))?;
        }
        if !p.iter().all(|c| c.is_finite()) {
            return Err(ReadError::NonFinitePoint {
                place: Place::Point(i),
            });
        }
        points.push(p);
    }
    let faces = ply.payload.get("face").map(|f| f.as_slice()).unwrap_or(&[]);
    let mut indexer = VertexIndexer::with_capacity(points.len());
    let ids: Vec<u32> = points.iter().map(|p| indexer.index(*p)).collect();
    let mut triangles = Vec::with_capacity(faces.len());
    for (f, face) in faces.iter().enumerate() {
        let idx = face
            .get("vertex_indices")
            .or_else(|| face.get("vertex_index"))
            .and_then(list)
            .ok_or_else(|| fmt_err(format!("face {f} has no `vertex_indices` list")))?;
        for &i in &idx {
            if i < 0 || i as usize >= ids.len() {
                return Err(ReadError::IndexOutOfRange {
                    cell: Place::Cell(f),
                    index: i.max(0) as u64,
                    points: ids.len(),
                });
            }
        }
        for k in 1..idx.len().saturating_sub(1) {
            triangles.push([
                ids[idx[0] as usize],
                ids[idx[k] as usize],
                ids[idx[k + 1] as usize],
            ]);
        }
    }
    if triangles.is_empty() {
        return Err(ReadError::ZeroTriangles);
    }
    let mut s = Surface::new(indexer.into_vertices(), triangles);
    s.remove_unused_vertices();
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_ply_with_a_quad() {
        let text = b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
        let s = read(text).unwrap();
        assert_eq!(s.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        let bad = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n3 0 1 5\n";
        assert!(matches!(
            read(bad),
            Err(ReadError::IndexOutOfRange { index: 5, .. })
        ));
    }
}
