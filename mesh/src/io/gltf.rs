//! glTF 2.0, binary (`.glb`) or JSON (`.gltf` with its buffers embedded as
//! `data:` URIs), through the `gltf` crate. Atlases ship organs this way,
//! one named mesh per segment (the NIH Human Reference Atlas). Every mesh
//! a node of the scene places becomes a group named after the mesh (or its
//! node), in the scene's coordinates: the nodes' transforms are applied.
//! Triangles, strips and fans are read; points and lines are not a surface.
//! glTF's unit is the metre (its specification says so).

use super::{ReadError, VertexIndexer};
use crate::surface::Surface;
use nalgebra::{Matrix4, Vector4};

fn err(msg: impl Into<String>) -> ReadError {
    ReadError::Format {
        format: "glTF",
        msg: msg.into(),
    }
}

/// A binary glTF's magic, or a JSON document whose opening holds an
/// `asset` member (every glTF has one).
pub fn looks_like_gltf(head: &[u8], extension: Option<&str>) -> bool {
    if head.starts_with(b"glTF") {
        return true;
    }
    let text = String::from_utf8_lossy(head);
    let t = text.trim_start_matches('\u{feff}').trim_start();
    t.starts_with('{')
        && (text.contains("\"asset\"") || matches!(extension, Some("gltf") | Some("glb")))
}

/// The bytes of each buffer: the GLB's `BIN` chunk or a `data:` URI.
fn buffers(g: &gltf::Gltf) -> Result<Vec<Vec<u8>>, ReadError> {
    g.buffers()
        .map(|b| match b.source() {
            gltf::buffer::Source::Bin => g
                .blob
                .clone()
                .ok_or_else(|| err(format!("buffer {} is the binary chunk, which the file lacks", b.index()))),
            gltf::buffer::Source::Uri(uri) => {
                let Some(rest) = uri.strip_prefix("data:") else {
                    return Err(err(format!(
                        "buffer {} is the external file `{uri}`; export the model as one binary .glb (or a .gltf with embedded buffers)",
                        b.index()
                    )));
                };
                let Some((_, data)) = rest.split_once(";base64,") else {
                    return Err(err(format!("buffer {} is a data URI that is not base64", b.index())));
                };
                base64::decode(data)
                    .map_err(|e| err(format!("buffer {}: its base64 data is damaged: {e}", b.index())))
            }
        })
        .collect()
}

/// A node's local transform as a matrix.
fn local(node: &gltf::Node) -> Matrix4<f64> {
    let m = node.transform().matrix();
    // column-major: m[column][row]
    Matrix4::from_fn(|r, c| m[c][r] as f64)
}

pub fn read(bytes: &[u8]) -> Result<Surface, ReadError> {
    let g = gltf::Gltf::from_slice(bytes).map_err(|e| err(e.to_string()))?;
    let data = buffers(&g)?;
    // the nodes to walk: the default scene's (or the first scene's), else
    // every root node
    let roots: Vec<gltf::Node> = match g.default_scene().or_else(|| g.scenes().next()) {
        Some(scene) => scene.nodes().collect(),
        None => {
            let mut child = vec![false; g.nodes().count()];
            for n in g.nodes() {
                for c in n.children() {
                    child[c.index()] = true;
                }
            }
            g.nodes().filter(|n| !child[n.index()]).collect()
        }
    };
    let mut indexer = VertexIndexer::with_capacity(4096);
    let mut triangles = Vec::new();
    let mut face_group = Vec::new();
    let mut groups: Vec<String> = Vec::new();
    let mut skipped = Vec::new();
    // depth first, in the file's order
    let mut stack: Vec<(gltf::Node, Matrix4<f64>, usize)> = roots
        .into_iter()
        .rev()
        .map(|n| (n, Matrix4::identity(), 0))
        .collect();
    while let Some((node, parent, depth)) = stack.pop() {
        if depth > 64 {
            return Err(err(
                "the node hierarchy is more than 64 levels deep (a cycle?)",
            ));
        }
        let world = parent * local(&node);
        let children: Vec<gltf::Node> = node.children().collect();
        for c in children.into_iter().rev() {
            stack.push((c, world, depth + 1));
        }
        let Some(mesh) = node.mesh() else {
            continue;
        };
        let name = mesh
            .name()
            .or(node.name())
            .map(str::to_string)
            .unwrap_or_else(|| format!("mesh{}", mesh.index()));
        let g_id = match groups.iter().position(|x| *x == name) {
            Some(i) => i as u32,
            None => {
                groups.push(name.clone());
                (groups.len() - 1) as u32
            }
        };
        for prim in mesh.primitives() {
            use gltf::mesh::Mode;
            let mode = prim.mode();
            if !matches!(
                mode,
                Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
            ) {
                skipped.push(format!("{name}: {mode:?}"));
                continue;
            }
            let reader = prim.reader(|b| data.get(b.index()).map(|v| v.as_slice()));
            let Some(pos) = reader.read_positions() else {
                return Err(err(format!(
                    "mesh `{name}` has a primitive without positions"
                )));
            };
            let ids: Vec<u32> = pos
                .map(|p| {
                    let q = world * Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
                    let w = if q.w != 0.0 { q.w } else { 1.0 };
                    indexer.index([q.x / w, q.y / w, q.z / w])
                })
                .collect();
            let order: Vec<usize> = match reader.read_indices() {
                Some(ix) => ix.into_u32().map(|i| i as usize).collect(),
                None => (0..ids.len()).collect(),
            };
            let corner = |k: usize| -> Result<u32, ReadError> {
                ids.get(order[k])
                    .copied()
                    .ok_or(ReadError::IndexOutOfRange {
                        cell: super::Place::Cell(k / 3),
                        index: order[k] as u64,
                        points: ids.len(),
                    })
            };
            let mut push = |t: [u32; 3]| {
                triangles.push(t);
                face_group.push(g_id);
            };
            match mode {
                Mode::Triangles => {
                    for k in (0..order.len() / 3 * 3).step_by(3) {
                        push([corner(k)?, corner(k + 1)?, corner(k + 2)?]);
                    }
                }
                Mode::TriangleStrip => {
                    for k in 0..order.len().saturating_sub(2) {
                        let (a, b, c) = (corner(k)?, corner(k + 1)?, corner(k + 2)?);
                        push(if k % 2 == 0 { [a, b, c] } else { [b, a, c] });
                    }
                }
                _ => {
                    for k in 1..order.len().saturating_sub(1) {
                        push([corner(0)?, corner(k)?, corner(k + 1)?]);
                    }
                }
            }
        }
    }
    // a mirroring transform turns faces inside out; repair orients them
    if triangles.is_empty() && !skipped.is_empty() {
        return Err(ReadError::NoPolygons {
            format: "glTF",
            what: skipped.join(", "),
        });
    }
    indexer.into_surface(triangles, face_group, groups)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A glTF of two named meshes (two triangles each, a unit square), the
    /// second placed by a node 2 m along x; positions f32, indices u16.
    fn two_squares(glb: bool) -> Vec<u8> {
        let mut bin = Vec::new();
        for p in [[0f32, 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]] {
            for c in p {
                bin.extend_from_slice(&c.to_le_bytes());
            }
        }
        for i in [0u16, 1, 2, 0, 2, 3] {
            bin.extend_from_slice(&i.to_le_bytes());
        }
        let uri = if glb {
            String::new()
        } else {
            format!(
                r#","uri":"data:application/octet-stream;base64,{}""#,
                base64::encode(&bin)
            )
        };
        let json = format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0,1]}}],
"nodes":[{{"mesh":0,"name":"n0"}},{{"mesh":1,"translation":[2,0,0]}}],
"meshes":[{{"name":"caecum","primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}},
{{"name":"ascending","primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":4,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}},
{{"bufferView":1,"componentType":5123,"count":6,"type":"SCALAR"}}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":48}},{{"buffer":0,"byteOffset":48,"byteLength":12}}],
"buffers":[{{"byteLength":60{uri}}}]}}"#
        );
        if !glb {
            return json.into_bytes();
        }
        let mut j = json.into_bytes();
        while j.len() % 4 != 0 {
            j.push(b' ');
        }
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        let total = 12 + 8 + j.len() + 8 + bin.len();
        let mut out = Vec::new();
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(j.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&j);
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
        out
    }

    #[test]
    fn named_meshes_become_groups_placed_by_their_nodes() {
        for glb in [true, false] {
            let bytes = two_squares(glb);
            assert!(looks_like_gltf(&bytes[..bytes.len().min(512)], None));
            let s = read(&bytes).unwrap();
            assert_eq!(s.triangles.len(), 4);
            assert_eq!(s.vertices.len(), 8);
            assert_eq!(
                s.groups,
                vec!["caecum".to_string(), "ascending".to_string()]
            );
            assert_eq!(s.group_face_counts(), vec![2, 2]);
            let xs: Vec<f64> = s
                .triangles
                .iter()
                .zip(&s.face_group)
                .filter(|(_, &g)| g == 1)
                .flat_map(|(t, _)| t.iter().map(|&v| s.vertices[v as usize].x))
                .collect();
            assert!(xs.iter().all(|&x| (2.0..=3.0).contains(&x)), "{xs:?}");
            assert!((s.area() - 2.0).abs() < 1e-9);
        }
    }

    #[test]
    fn external_buffers_and_damage_are_reported() {
        let json = String::from_utf8(two_squares(false)).unwrap();
        let start = json.find("data:").unwrap();
        let end = json[start..].find('"').unwrap() + start;
        let external = format!("{}organ.bin{}", &json[..start], &json[end..]);
        let e = read(external.as_bytes()).unwrap_err().to_string();
        assert!(e.contains("organ.bin") && e.contains(".glb"), "{e}");
        let mut glb = two_squares(true);
        glb.truncate(40);
        assert!(read(&glb).is_err());
        let bad = json.replace("\"indices\":1", "\"indices\":7");
        assert!(read(bad.as_bytes()).is_err());
    }
}
