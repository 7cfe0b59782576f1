//! Surface file formats: detection, reading, writing.
//!
//! Every reader works on bytes already in memory and reports damage with the
//! place it was found (byte offset, line, triangle or point index). The
//! caller adds the file name.

pub mod gltf;
pub mod obj;
pub mod off;
pub mod ply;
pub mod stl;
pub mod vtk;
pub mod vtk9;

use crate::surface::Surface;
use nalgebra::Point3;
use rustc_hash::FxHashMap;
use std::fmt;

/// Where in a file something was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Place {
    Byte(u64),
    Line(usize),
    Point(usize),
    Cell(usize),
}

impl fmt::Display for Place {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Place::Byte(b) => write!(f, "byte {b}"),
            Place::Line(l) => write!(f, "line {l}"),
            Place::Point(p) => write!(f, "point {p}"),
            Place::Cell(c) => write!(f, "cell {c}"),
        }
    }
}

/// A surface file that cannot be used, with the evidence.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReadError {
    #[error("the file is empty (0 bytes)")]
    Empty,
    #[error("not a surface file: {0}")]
    NotSurface(String),
    #[error(
        "too short for a binary STL: {len} bytes, but the header and triangle count alone take 84"
    )]
    StlTooShort { len: u64 },
    #[error(
        "binary STL is truncated: the count at byte 80 announces {declared} triangles \
         ({expected} bytes) but the file ends at byte {actual}, after {complete} complete triangles"
    )]
    StlTruncated {
        declared: u64,
        expected: u64,
        actual: u64,
        complete: u64,
    },
    #[error(
        "binary STL triangle count disagrees with the file size: the count at byte 80 says \
         {declared} but the {actual} bytes hold {holds} triangles{}",
        if *extra > 0 { format!(" and {extra} stray bytes") } else { String::new() }
    )]
    StlCountMismatch {
        declared: u64,
        actual: u64,
        holds: u64,
        extra: u64,
    },
    #[error("the surface has zero triangles")]
    ZeroTriangles,
    #[error("non-finite coordinate `{value}` in triangle {triangle}, corner {corner}, at {place}")]
    NonFinite {
        triangle: u64,
        corner: u8,
        value: String,
        place: Place,
    },
    #[error("non-finite coordinate in {place}")]
    NonFinitePoint { place: Place },
    #[error("syntax error at {place}: {msg}")]
    Syntax { place: Place, msg: String },
    #[error("{cell} refers to point {index}, but the file has only {points} points")]
    IndexOutOfRange {
        cell: Place,
        index: u64,
        points: usize,
    },
    #[error("unreadable {format} file: {msg}")]
    Format { format: &'static str, msg: String },
    #[error("{format} file holds no polygons (only {what}); a surface of triangles is needed")]
    NoPolygons { format: &'static str, what: String },
}

impl ReadError {
    /// Short stable identifier of the kind of damage (used by tests and by
    /// `--json` error output).
    pub fn code(&self) -> &'static str {
        match self {
            ReadError::Empty => "empty",
            ReadError::NotSurface(_) => "not-a-surface",
            ReadError::StlTooShort { .. } => "stl-too-short",
            ReadError::StlTruncated { .. } => "stl-truncated",
            ReadError::StlCountMismatch { .. } => "stl-count-mismatch",
            ReadError::ZeroTriangles => "zero-triangles",
            ReadError::NonFinite { .. } | ReadError::NonFinitePoint { .. } => "non-finite",
            ReadError::Syntax { .. } => "syntax",
            ReadError::IndexOutOfRange { .. } => "index-out-of-range",
            ReadError::Format { .. } => "format",
            ReadError::NoPolygons { .. } => "no-polygons",
        }
    }
}

/// Surface formats the tool reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    StlBinary,
    StlAscii,
    VtkLegacy,
    VtkXml,
    Obj,
    Ply,
    Off,
    Gltf,
}

impl Format {
    pub fn name(self) -> &'static str {
        match self {
            Format::StlBinary => "binary STL",
            Format::StlAscii => "ASCII STL",
            Format::VtkLegacy => "legacy VTK",
            Format::VtkXml => "VTK XML PolyData",
            Format::Obj => "Wavefront OBJ",
            Format::Ply => "PLY",
            Format::Off => "OFF",
            Format::Gltf => "glTF",
        }
    }
}

/// Recognise well-known non-surface files by their magic bytes, to say what
/// the user handed us instead.
pub fn sniff_other_format(bytes: &[u8]) -> Option<&'static str> {
    const MAGICS: &[(&[u8], &str)] = &[
        (b"\x89PNG", "a PNG image"),
        (b"\xff\xd8\xff", "a JPEG image"),
        (b"%PDF", "a PDF document"),
        (b"PK\x03\x04", "a ZIP archive"),
        (b"\x1f\x8b", "a gzip-compressed file (decompress it first)"),
        (b"DICM", "a DICOM file"),
        (b"\x7fELF", "an executable"),
        (b"$MeshFormat", "a gmsh mesh, not a surface"),
        (
            b"ply",
            "a PLY file (not supported yet: convert it to STL or VTP)",
        ),
        (b"\x93NUMPY", "a NumPy array"),
        (b"\x89HDF", "an HDF5 file"),
    ];
    for (m, what) in MAGICS {
        if bytes.starts_with(m) {
            return Some(what);
        }
    }
    if bytes.len() > 132 && &bytes[128..132] == b"DICM" {
        return Some("a DICOM file (segment it and export a surface first)");
    }
    if bytes.starts_with(b"\x5c\x01\x00\x00") || bytes.starts_with(b"n+1\0") {
        return Some("a NIfTI image (segment it and export a surface first)");
    }
    None
}

/// Decide the format from the content; the file extension only breaks ties
/// for formats without a signature (OBJ).
pub fn detect(bytes: &[u8], extension: Option<&str>) -> Result<Format, ReadError> {
    if bytes.is_empty() {
        return Err(ReadError::Empty);
    }
    let ext = extension.map(|e| e.to_ascii_lowercase());
    let head = &bytes[..bytes.len().min(512)];
    if stl::looks_binary(bytes) {
        return Ok(Format::StlBinary);
    }
    if head.starts_with(b"# vtk DataFile") || head.starts_with(b"# vtk datafile") {
        return Ok(Format::VtkLegacy);
    }
    let trimmed: &[u8] = {
        let i = head
            .iter()
            .position(|b| !b.is_ascii_whitespace())
            .unwrap_or(head.len());
        let h = &head[i..];
        h.strip_prefix(b"\xef\xbb\xbf".as_slice()).unwrap_or(h)
    };
    if trimmed.starts_with(b"<?xml") || trimmed.starts_with(b"<VTKFile") {
        return Ok(Format::VtkXml);
    }
    if stl::starts_with_solid(bytes) {
        return Ok(Format::StlAscii);
    }
    if head.starts_with(b"ply\n") || head.starts_with(b"ply\r\n") {
        return Ok(Format::Ply);
    }
    if gltf::looks_like_gltf(head, ext.as_deref()) {
        return Ok(Format::Gltf);
    }
    if off::looks_like_off(head) {
        return Ok(Format::Off);
    }
    if ext.as_deref() == Some("obj") || obj::looks_like_obj(head) {
        return Ok(Format::Obj);
    }
    if let Some(what) = sniff_other_format(bytes) {
        return Err(ReadError::NotSurface(format!("this is {what}")));
    }
    // Fall back to STL, whose reader explains what is wrong.
    Ok(Format::StlBinary)
}

/// Read a surface in any supported format.
pub fn read_surface(bytes: &[u8], extension: Option<&str>) -> Result<(Surface, Format), ReadError> {
    let format = detect(bytes, extension)?;
    let surface = match format {
        Format::StlBinary | Format::StlAscii => stl::read(bytes)?,
        Format::VtkLegacy => vtk::read_legacy(bytes)?,
        Format::VtkXml => vtk::read_xml(bytes)?,
        Format::Obj => obj::read(bytes)?,
        Format::Ply => ply::read(bytes)?,
        Format::Off => off::read(bytes)?,
        Format::Gltf => gltf::read(bytes)?,
    };
    let format = match format {
        Format::StlBinary | Format::StlAscii if stl::looks_binary(bytes) => Format::StlBinary,
        Format::StlBinary | Format::StlAscii => Format::StlAscii,
        f => f,
    };
    validate(&surface)?;
    Ok((surface, format))
}

/// Checks common to every format: triangles present, finite coordinates,
/// indices in range.
pub fn validate(s: &Surface) -> Result<(), ReadError> {
    if s.triangles.is_empty() {
        return Err(ReadError::ZeroTriangles);
    }
    for (i, p) in s.vertices.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(ReadError::NonFinitePoint {
                place: Place::Point(i),
            });
        }
    }
    for (f, t) in s.triangles.iter().enumerate() {
        for &v in t {
            if v as usize >= s.vertices.len() {
                return Err(ReadError::IndexOutOfRange {
                    cell: Place::Cell(f),
                    index: v as u64,
                    points: s.vertices.len(),
                });
            }
        }
    }
    Ok(())
}

/// Merges bit-identical coordinates into one vertex (STL stores every
/// triangle corner separately). Tolerance-based welding is repair's job.
pub struct VertexIndexer {
    map: FxHashMap<[u64; 3], u32>,
    vertices: Vec<Point3<f64>>,
}

impl VertexIndexer {
    pub fn with_capacity(n: usize) -> Self {
        VertexIndexer {
            map: FxHashMap::with_capacity_and_hasher(n, Default::default()),
            vertices: Vec::with_capacity(n),
        }
    }

    /// Index of the vertex at `p`, adding it if new. `-0.0` and `0.0` are
    /// the same point.
    #[inline]
    pub fn index(&mut self, p: [f64; 3]) -> u32 {
        let key = [
            (p[0] + 0.0).to_bits(),
            (p[1] + 0.0).to_bits(),
            (p[2] + 0.0).to_bits(),
        ];
        let next = self.vertices.len() as u32;
        let id = *self.map.entry(key).or_insert(next);
        if id == next {
            self.vertices.push(Point3::new(p[0], p[1], p[2]));
        }
        id
    }

    /// The surface of `triangles` over the vertices indexed, or the error
    /// of a file with none.
    pub fn into_surface(
        self,
        triangles: Vec<[u32; 3]>,
        face_group: Vec<u32>,
        groups: Vec<String>,
    ) -> Result<Surface, ReadError> {
        if triangles.is_empty() {
            return Err(ReadError::ZeroTriangles);
        }
        Ok(Surface {
            vertices: self.into_vertices(),
            triangles,
            face_group,
            groups,
        })
    }

    pub fn into_vertices(self) -> Vec<Point3<f64>> {
        self.vertices
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic fuzz: random truncations, byte flips and
    /// splices of valid files in every format never panic, and whatever
    /// parses is a valid surface.
    #[test]
    fn mutated_files_never_panic() {
        let cube = crate::samples::test_cube();
        let mut seeds: Vec<Vec<u8>> = Vec::new();
        let mut b = Vec::new();
        stl::write_binary(&cube, &mut b).unwrap();
        seeds.push(b);
        let mut a = Vec::new();
        stl::write_ascii(&cube, &mut a).unwrap();
        seeds.push(a);
        let mut v = Vec::new();
        vtk::write_vtp(&cube, &mut v).unwrap();
        seeds.push(v);
        seeds.push(b"# vtk DataFile Version 2.0\nt\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 0 1 0\nPOLYGONS 1 4\n3 0 1 2\n".to_vec());
        seeds.push(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".to_vec());
        seeds.push(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n3 0 1 2\n".to_vec());
        let mut rng = fastrand::Rng::with_seed(42);
        for round in 0..20000 {
            let mut d = seeds[round % seeds.len()].clone();
            match rng.u8(0..4) {
                0 => d.truncate(rng.usize(0..=d.len())),
                1 => {
                    for _ in 0..rng.usize(1..8) {
                        if !d.is_empty() {
                            let i = rng.usize(0..d.len());
                            d[i] = rng.u8(..);
                        }
                    }
                }
                2 => {
                    // lie about the triangle count
                    if d.len() >= 84 {
                        d[80..84].copy_from_slice(&rng.u32(..).to_le_bytes());
                    }
                }
                _ => {
                    let other = &seeds[rng.usize(0..seeds.len())];
                    let cut = rng.usize(0..=d.len());
                    d.truncate(cut);
                    d.extend_from_slice(&other[rng.usize(0..=other.len())..]);
                }
            }
            let ext = [None, Some("stl"), Some("obj")][round % 3];
            if let Ok((s, _)) = read_surface(&d, ext) {
                assert!(!s.triangles.is_empty());
                assert!(s
                    .triangles
                    .iter()
                    .flatten()
                    .all(|&v| (v as usize) < s.vertices.len()));
                assert!(s
                    .vertices
                    .iter()
                    .all(|p| p.coords.iter().all(|c| c.is_finite())));
            }
        }
    }
}
