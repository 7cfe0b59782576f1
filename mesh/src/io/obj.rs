//! Wavefront OBJ through `tobj`; each object or group (`o`/`g`, as
//! Meshmixer writes face groups) becomes a group label.

use super::{ReadError, VertexIndexer};
use crate::surface::Surface;

/// OBJ has no signature: look for `v ` and `f ` lines near the start.
pub fn looks_like_obj(head: &[u8]) -> bool {
    let text = String::from_utf8_lossy(head);
    let mut v = false;
    for line in text.lines() {
        let l = line.trim_start();
        if l.starts_with("v ") {
            v = true;
        } else if !(l.is_empty()
            || l.starts_with('#')
            || l.starts_with("vn ")
            || l.starts_with("vt ")
            || l.starts_with("o ")
            || l.starts_with("g ")
            || l.starts_with("mtllib")
            || l.starts_with("usemtl")
            || l.starts_with("s ")
            || l.starts_with("f "))
        {
            return false;
        }
    }
    v
}

pub fn read(bytes: &[u8]) -> Result<Surface, ReadError> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ..Default::default()
    };
    let mut reader = std::io::BufReader::new(bytes);
    let (models, _) =
        tobj::load_obj_buf(&mut reader, &opts, |_| Err(tobj::LoadError::OpenFileFailed)).map_err(
            |e| ReadError::Format {
                format: "OBJ",
                msg: e.to_string(),
            },
        )?;
    let mut indexer = VertexIndexer::with_capacity(1024);
    let mut triangles = Vec::new();
    let mut face_group = Vec::new();
    let mut groups: Vec<String> = Vec::new();
    for m in &models {
        let pos = &m.mesh.positions;
        let name = if m.name.is_empty() || m.name == "unnamed_object" {
            format!("group{}", groups.len() + 1)
        } else {
            m.name.clone()
        };
        let g = match groups.iter().position(|x| *x == name) {
            Some(i) => i as u32,
            None => {
                groups.push(name);
                (groups.len() - 1) as u32
            }
        };
        for t in m.mesh.indices.chunks_exact(3) {
            let mut tri = [0u32; 3];
            for (k, &i) in t.iter().enumerate() {
                let i = i as usize;
                let p = [pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]];
                if !p.iter().all(|v| v.is_finite()) {
                    return Err(ReadError::NonFinitePoint {
                        place: super::Place::Point(i),
                    });
                }
                tri[k] = indexer.index(p);
            }
            triangles.push(tri);
            face_group.push(g);
        }
    }
    indexer.into_surface(triangles, face_group, groups)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_become_labels() {
        let text =
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\ng lumen\nf 1 2 3\ng patch\nf 1 2 4\nf 2 3 4\n";
        assert!(looks_like_obj(text));
        let s = read(text).unwrap();
        assert_eq!(s.triangles.len(), 3);
        assert_eq!(s.vertices.len(), 4);
        assert_eq!(s.groups, vec!["lumen".to_string(), "patch".to_string()]);
        assert_eq!(s.group_face_counts(), vec![1, 2]);
    }
}
