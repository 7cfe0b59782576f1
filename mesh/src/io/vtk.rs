//! VTK surfaces: legacy `DATASET POLYDATA` before version 5 through
//! `vtkio`, version 5 and XML `.vtp` through [`super::vtk9`]; `.vtp` out
//! through `vtkio`.
//!
//! Polygons with more than three corners are split into fans; triangle
//! strips into triangles. An integer cell array named `group` (as this tool
//! writes) becomes the group labels.

use super::{Place, ReadError};
use crate::surface::Surface;
use nalgebra::Point3;
use vtkio::model::{
    Attribute, Attributes, ByteOrder, DataSet, IOBuffer, Piece, PolyDataPiece, Version,
    VertexNumbers, Vtk,
};

pub fn read_legacy(bytes: &[u8]) -> Result<Surface, ReadError> {
    if super::vtk9::is_legacy5(bytes) {
        return super::vtk9::read_legacy5(bytes);
    }
    precheck_legacy(bytes)?;
    let vtk = Vtk::parse_legacy_be(bytes).map_err(|e| ReadError::Format {
        format: "legacy VTK",
        msg: legacy_message(bytes, &e),
    })?;
    from_vtk(vtk, "legacy VTK")
}

/// vtkio's legacy parser does not say where it stopped; point at the first
/// section header it could not have accepted, which is usually the culprit.
fn legacy_message(bytes: &[u8], e: &vtkio::Error) -> String {
    let text = String::from_utf8_lossy(&bytes[..bytes.len().min(1 << 20)]);
    let mut lines = text.lines();
    let _ = lines.next();
    let second = lines.next().map(|_| ());
    let third = lines.next().unwrap_or("").trim().to_ascii_uppercase();
    if second.is_none() || !(third == "ASCII" || third == "BINARY") {
        return format!("line 3 must be `ASCII` or `BINARY`, found `{third}` ({e})");
    }
    let dataset = lines.next().unwrap_or("").trim().to_ascii_uppercase();
    if !dataset.starts_with("DATASET") {
        return format!("line 4 must be `DATASET POLYDATA`, found `{dataset}` ({e})");
    }
    if !dataset.contains("POLYDATA") {
        return format!("line 4 declares `{dataset}`; only `DATASET POLYDATA` is a surface ({e})");
    }
    format!("{e} (check the POINTS/POLYGONS counts against the data that follows)")
}

/// VTK XML PolyData, every data mode and zlib compression (see
/// [`super::vtk9`]; `vtkio` 0.6 reads neither ASCII nor compressed files).
pub fn read_xml(bytes: &[u8]) -> Result<Surface, ReadError> {
    precheck_xml(bytes)?;
    super::vtk9::read_vtp(bytes)
}

/// Check the counts a legacy file declares against what it holds before
/// `vtkio` allocates from them (it trusts them), and give line numbers for
/// the usual damage. ASCII files are checked exactly; binary ones against
/// the bytes that remain.
fn precheck_legacy(bytes: &[u8]) -> Result<(), ReadError> {
    let head = &bytes[..bytes.len().min(512)];
    let text = String::from_utf8_lossy(head);
    let binary = text
        .lines()
        .nth(2)
        .is_some_and(|l| l.trim().eq_ignore_ascii_case("BINARY"));
    if let Some(ds) = text.lines().nth(3) {
        let ds = ds.trim().to_ascii_uppercase();
        if ds.starts_with("DATASET") && !ds.contains("POLYDATA") {
            let kind = match ds.split_whitespace().nth(1).unwrap_or("") {
                "UNSTRUCTURED_GRID" => "an unstructured grid (volume mesh)",
                "STRUCTURED_POINTS" => "image data (segment it and export a surface)",
                "STRUCTURED_GRID" => "a structured grid",
                "RECTILINEAR_GRID" => "a rectilinear grid",
                _ => "not POLYDATA",
            };
            return Err(ReadError::NotSurface(format!(
                "this legacy VTK file holds {kind}, not a PolyData surface"
            )));
        }
    }
    if binary {
        precheck_binary(bytes)
    } else {
        precheck_ascii(bytes)
    }
}

/// A binary legacy file: its sections are interleaved with raw data, so
/// each declared point count is bounded by the file's length.
fn precheck_binary(bytes: &[u8]) -> Result<(), ReadError> {
    let mut at = 0usize;
    while let Some(pos) = find(&bytes[at..], b"POINTS ").map(|p| p + at) {
        let line_end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |e| pos + e);
        let line = String::from_utf8_lossy(&bytes[pos..line_end]).into_owned();
        let n: u64 = line
            .split_whitespace()
            .nth(1)
            .and_then(|x| x.parse().ok())
            .unwrap_or(0);
        if n.saturating_mul(12) > bytes.len() as u64 {
            return Err(ReadError::Format {
                format: "legacy VTK",
                msg: format!(
                    "`{}` declares {n} points but the whole file is {} bytes",
                    line.trim(),
                    bytes.len()
                ),
            });
        }
        at = line_end;
    }
    Ok(())
}

/// An ASCII legacy file: every section holds the numbers it declares, and
/// every cell list the cells; the first one that does not is named by line.
fn precheck_ascii(bytes: &[u8]) -> Result<(), ReadError> {
    let text = String::from_utf8_lossy(bytes);
    const KEYWORDS: &[&str] = &[
        "POINTS",
        "VERTICES",
        "LINES",
        "POLYGONS",
        "TRIANGLE_STRIPS",
        "POINT_DATA",
        "CELL_DATA",
        "SCALARS",
        "LOOKUP_TABLE",
        "VECTORS",
        "NORMALS",
        "TEXTURE_COORDINATES",
        "FIELD",
        "METADATA",
        "COLOR_SCALARS",
        "TENSORS",
        "INFORMATION",
        "NAME",
        "DATA",
    ];
    struct Section {
        kw: String,
        line: usize,
        want: u64,
        got: u64,
        /// For cell sections: declared cells, cells seen, numbers left in
        /// the current cell.
        cells: Option<(u64, u64, u64)>,
    }
    let close = |s: &Option<Section>| -> Result<(), ReadError> {
        let Some(s) = s else { return Ok(()) };
        if s.got != s.want {
            return Err(ReadError::Syntax {
                place: Place::Line(s.line),
                msg: format!(
                    "`{}` declares {} numbers but {} follow{}",
                    s.kw,
                    s.want,
                    s.got,
                    if s.got < s.want {
                        " (is the file truncated?)"
                    } else {
                        ""
                    }
                ),
            });
        }
        if let Some((n, seen, left)) = s.cells {
            if n != seen || left != 0 {
                return Err(ReadError::Syntax {
                    place: Place::Line(s.line),
                    msg: format!("`{}` declares {n} cells but the list holds {seen}", s.kw),
                });
            }
        }
        Ok(())
    };
    let mut section: Option<Section> = None;
    for (i, line) in text.lines().enumerate().skip(4) {
        let mut toks = line.split_whitespace();
        let Some(first) = toks.next() else { continue };
        if first.as_bytes()[0].is_ascii_alphabetic() && KEYWORDS.contains(&first) {
            close(&section)?;
            let nums: Vec<u64> = toks.filter_map(|t| t.parse().ok()).collect();
            section = match (first, nums.as_slice()) {
                ("POINTS", [n, ..]) => Some(Section {
                    kw: first.into(),
                    line: i + 1,
                    want: n.saturating_mul(3),
                    got: 0,
                    cells: None,
                }),
                ("VERTICES" | "LINES" | "POLYGONS" | "TRIANGLE_STRIPS", [n, size, ..]) => {
                    Some(Section {
                        kw: first.into(),
                        line: i + 1,
                        want: *size,
                        got: 0,
                        cells: Some((*n, 0, 0)),
                    })
                }
                _ => None,
            };
        } else if let Some(s) = &mut section {
            for t in line.split_whitespace() {
                s.got += 1;
                if let Some((_, seen, left)) = &mut s.cells {
                    if *left == 0 {
                        *left = t.parse::<u64>().unwrap_or(0);
                        *seen += 1;
                    } else {
                        *left -= 1;
                    }
                }
            }
        }
    }
    close(&section)
}

pub(crate) fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// Bound the sizes an XML file declares by its length before anything is
/// allocated from them (allowing for compressed data).
fn precheck_xml(bytes: &[u8]) -> Result<(), ReadError> {
    let text = String::from_utf8_lossy(&bytes[..bytes.len().min(1 << 16)]);
    for attr in ["NumberOfPoints=\"", "NumberOfPolys=\"", "NumberOfStrips=\""] {
        let mut rest = text.as_ref();
        while let Some(p) = rest.find(attr) {
            rest = &rest[p + attr.len()..];
            let n: u64 = rest
                .split('"')
                .next()
                .and_then(|x| x.trim().parse().ok())
                .unwrap_or(0);
            if n > 64 * bytes.len() as u64 + 1024 {
                return Err(ReadError::Format {
                    format: "VTK XML",
                    msg: format!(
                        "`{attr}{n}\"` cannot be true of a {}-byte file",
                        bytes.len()
                    ),
                });
            }
        }
    }
    Ok(())
}

/// Cells as VTK 9 stores them: cell `c` is `conn[offsets[c]..offsets[c + 1]]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Cells {
    pub offsets: Vec<u64>,
    pub conn: Vec<u64>,
}

impl Cells {
    /// From the legacy count-prefixed list `n i0 … i(n-1) n …`.
    fn from_counted(list: &[u64], format: &'static str) -> Result<Cells, ReadError> {
        let mut c = Cells {
            offsets: vec![0],
            conn: Vec::with_capacity(list.len()),
        };
        let mut i = 0usize;
        while i < list.len() {
            let n = list[i] as usize;
            let end = i.saturating_add(1).saturating_add(n);
            if end > list.len() {
                return Err(ReadError::Format {
                    format,
                    msg: "the polygon list ends inside a polygon".into(),
                });
            }
            c.conn.extend_from_slice(&list[i + 1..end]);
            c.offsets.push(c.conn.len() as u64);
            i = end;
        }
        Ok(c)
    }

    /// From offsets that hold each cell's end (VTK XML) or, with a leading
    /// 0, each cell's start and the last end (legacy 5.x).
    pub(crate) fn from_offsets(
        mut offsets: Vec<u64>,
        conn: Vec<u64>,
        format: &'static str,
    ) -> Result<Cells, ReadError> {
        if offsets.first() != Some(&0) {
            offsets.insert(0, 0);
        }
        let ok = offsets.windows(2).all(|w| w[0] <= w[1])
            && offsets.last().is_some_and(|&l| l as usize <= conn.len());
        if !ok {
            return Err(ReadError::Format {
                format,
                msg: "polygon offsets are not increasing or run past the connectivity".into(),
            });
        }
        Ok(Cells { offsets, conn })
    }

    fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    fn cell(&self, c: usize) -> &[u64] {
        &self.conn[self.offsets[c] as usize..self.offsets[c + 1] as usize]
    }
}

/// One piece of a PolyData file, as read by any of the readers.
#[derive(Debug, Clone, Default)]
pub(crate) struct RawPiece {
    /// x, y, z per point.
    pub coords: Vec<f64>,
    pub polys: Option<Cells>,
    pub strips: Option<Cells>,
    pub has_verts: bool,
    pub has_lines: bool,
    /// The cell array named `group`, one per cell (polys, then strips).
    pub group: Option<Vec<i64>>,
}

fn from_vtk(vtk: Vtk, format: &'static str) -> Result<Surface, ReadError> {
    let pieces = match vtk.data {
        DataSet::PolyData { pieces, .. } => pieces,
        other => {
            let kind = match other {
                DataSet::UnstructuredGrid { .. } => "an unstructured grid (volume mesh)",
                DataSet::ImageData { .. } => "image data (segment it and export a surface)",
                DataSet::StructuredGrid { .. } => "a structured grid",
                DataSet::RectilinearGrid { .. } => "a rectilinear grid",
                _ => "not POLYDATA",
            };
            return Err(ReadError::NotSurface(format!(
                "this {format} file holds {kind}, not a PolyData surface"
            )));
        }
    };
    let mut raw = Vec::new();
    for piece in pieces {
        let p: PolyDataPiece = match piece {
            Piece::Inline(b) => *b,
            _ => {
                return Err(ReadError::Format {
                    format,
                    msg: "pieces stored in other files are not supported; merge them first".into(),
                })
            }
        };
        let coords: Vec<f64> = p.points.cast_into().ok_or_else(|| ReadError::Format {
            format,
            msg: "point coordinates are not numbers".into(),
        })?;
        let cells = |v: Option<VertexNumbers>| -> Result<Option<Cells>, ReadError> {
            v.map(|v| match v {
                VertexNumbers::Legacy { vertices, .. } => {
                    let list: Vec<u64> = vertices.iter().map(|&x| x as u64).collect();
                    Cells::from_counted(&list, format)
                }
                VertexNumbers::XML {
                    connectivity,
                    offsets,
                } => Cells::from_offsets(offsets, connectivity, format),
            })
            .transpose()
        };
        let group = p.data.cell.iter().find_map(|a| match a {
            Attribute::DataArray(d) if d.name == "group" => d.data.clone().cast_into::<i64>(),
            _ => None,
        });
        raw.push(RawPiece {
            coords,
            has_verts: p.verts.is_some(),
            has_lines: p.lines.is_some(),
            polys: cells(p.polys)?,
            strips: cells(p.strips)?,
            group,
        });
    }
    assemble(raw, format)
}

/// The surface of a PolyData file's pieces: polygons split into fans, strips
/// into triangles, a `group` cell array into group labels.
pub(crate) fn assemble(pieces: Vec<RawPiece>, format: &'static str) -> Result<Surface, ReadError> {
    let mut vertices: Vec<Point3<f64>> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut groups_raw: Vec<i64> = Vec::new();
    let mut have_groups = true;
    let mut saw_other = Vec::new();
    for p in pieces {
        let base = vertices.len();
        if p.coords.len() % 3 != 0 {
            return Err(ReadError::Format {
                format,
                msg: format!(
                    "{} point coordinates is not a multiple of 3",
                    p.coords.len()
                ),
            });
        }
        for (i, c) in p.coords.chunks_exact(3).enumerate() {
            if !c.iter().all(|v| v.is_finite()) {
                return Err(ReadError::NonFinitePoint {
                    place: Place::Point(i),
                });
            }
            vertices.push(Point3::new(c[0], c[1], c[2]));
        }
        let np = p.coords.len() / 3;
        let tri_before = triangles.len();
        let mut cell = 0usize;
        let mut cell_of_tri: Vec<usize> = Vec::new();
        if p.has_verts {
            saw_other.push("vertices");
        }
        if p.has_lines {
            saw_other.push("lines");
        }
        let check = |ids: &[u64], c: usize| -> Result<(), ReadError> {
            match ids.iter().find(|&&i| i as usize >= np) {
                Some(&i) => Err(ReadError::IndexOutOfRange {
                    cell: Place::Cell(c),
                    index: i,
                    points: np,
                }),
                None => Ok(()),
            }
        };
        let id = |i: u64| (base + i as usize) as u32;
        if let Some(polys) = &p.polys {
            for k in 0..polys.len() {
                let ids = polys.cell(k);
                let c = cell;
                cell += 1;
                if ids.len() < 3 {
                    continue;
                }
                check(ids, c)?;
                for j in 1..ids.len() - 1 {
                    triangles.push([id(ids[0]), id(ids[j]), id(ids[j + 1])]);
                    cell_of_tri.push(c);
                }
            }
        }
        if let Some(strips) = &p.strips {
            for k in 0..strips.len() {
                let ids = strips.cell(k);
                let c = cell;
                cell += 1;
                check(ids, c)?;
                for j in 0..ids.len().saturating_sub(2) {
                    let (a, b) = if j % 2 == 0 { (j, j + 1) } else { (j + 1, j) };
                    triangles.push([id(ids[a]), id(ids[b]), id(ids[j + 2])]);
                    cell_of_tri.push(c);
                }
            }
        }
        match &p.group {
            Some(g) if g.len() == cell => {
                groups_raw.extend(cell_of_tri.iter().map(|&c| g[c]));
            }
            _ => {
                have_groups = false;
                groups_raw.extend(std::iter::repeat(0).take(triangles.len() - tri_before));
            }
        }
    }
    if triangles.is_empty() {
        if !saw_other.is_empty() {
            return Err(ReadError::NoPolygons {
                format,
                what: saw_other.join(" and "),
            });
        }
        return Err(ReadError::ZeroTriangles);
    }
    let mut surface = Surface::new(vertices, triangles);
    if have_groups {
        let mut ids: Vec<i64> = groups_raw.clone();
        ids.sort_unstable();
        ids.dedup();
        if ids.len() > 1 || ids.first().is_some_and(|&g| g != 0) {
            surface.groups = ids.iter().map(|g| format!("group{g}")).collect();
            surface.face_group = groups_raw
                .iter()
                .map(|g| ids.binary_search(g).map(|i| i as u32).unwrap_or(0))
                .collect();
        }
    }
    surface.remove_unused_vertices();
    Ok(surface)
}

/// Build the vtkio model of a surface (points f64, triangles, `group` cell
/// array, plus any extra cell arrays given).
pub fn to_vtk(s: &Surface, title: &str) -> Vtk {
    let points: Vec<f64> = s.vertices.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    let connectivity: Vec<u64> = s
        .triangles
        .iter()
        .flat_map(|t| t.iter().map(|&v| v as u64))
        .collect();
    let offsets: Vec<u64> = (1..=s.triangles.len() as u64).map(|i| 3 * i).collect();
    let groups: Vec<i32> = s.face_group.iter().map(|&g| g as i32).collect();
    Vtk {
        version: Version::new((1, 0)),
        title: title.to_string(),
        byte_order: ByteOrder::LittleEndian,
        file_path: None,
        data: DataSet::inline(PolyDataPiece {
            points: IOBuffer::F64(points),
            polys: Some(VertexNumbers::XML {
                connectivity,
                offsets,
            }),
            data: Attributes {
                point: vec![],
                cell: vec![Attribute::scalars("group", 1).with_data(groups)],
            },
            ..Default::default()
        }),
    }
}

/// Write a `.vtp` (VTK XML PolyData) surface.
pub fn write_vtp(s: &Surface, w: impl std::io::Write) -> Result<(), vtkio::Error> {
    to_vtk(s, "surface written by pipeline (units: cm)").write_xml(w)
}

/// Write a centreline as a `.vtp` polyline with point data `s`, `radius`,
/// `curvature`, `torsion`, `tangent`, `normal`.
pub fn write_centreline_vtp(
    c: &crate::curve::Curve,
    w: impl std::io::Write,
) -> Result<(), vtkio::Error> {
    let n = c.points.len() as u64;
    let points: Vec<f64> = c.points.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    let vec3 = |name: &str, v: &[nalgebra::Vector3<f64>]| {
        Attribute::DataArray(vtkio::model::DataArray {
            name: name.into(),
            elem: vtkio::model::ElementType::Vectors,
            data: IOBuffer::F64(v.iter().flat_map(|x| [x.x, x.y, x.z]).collect()),
        })
    };
    let vtk = Vtk {
        version: Version::new((1, 0)),
        title: "centreline written by pipeline (units: cm)".into(),
        byte_order: ByteOrder::LittleEndian,
        file_path: None,
        data: DataSet::inline(PolyDataPiece {
            points: IOBuffer::F64(points),
            lines: Some(VertexNumbers::XML {
                connectivity: (0..n).collect(),
                offsets: vec![n],
            }),
            data: Attributes {
                point: vec![
                    Attribute::scalars("s", 1).with_data(c.s.clone()),
                    Attribute::scalars("radius", 1).with_data(c.radius.clone()),
                    Attribute::scalars("curvature", 1).with_data(c.curvature.clone()),
                    Attribute::scalars("torsion", 1).with_data(c.torsion.clone()),
                    vec3("tangent", &c.tangent),
                    vec3("normal", &c.normal),
                ],
                cell: vec![],
            },
            ..Default::default()
        }),
    };
    vtk.write_xml(w)
}

/// Write a centreline as CSV: `x,y,z,s,radius,curvature,torsion,t_x,t_y,t_z,n_x,n_y,n_z`.
pub fn write_centreline_csv(
    c: &crate::curve::Curve,
    mut w: impl std::io::Write,
) -> std::io::Result<()> {
    writeln!(
        w,
        "x,y,z,s,radius,curvature,torsion,t_x,t_y,t_z,n_x,n_y,n_z"
    )?;
    for i in 0..c.points.len() {
        let (p, t, n) = (c.points[i], c.tangent[i], c.normal[i]);
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            p.x,
            p.y,
            p.z,
            c.s[i],
            c.radius[i],
            c.curvature[i],
            c.torsion[i],
            t.x,
            t.y,
            t.z,
            n.x,
            n.y,
            n.z
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vtp_round_trip_keeps_geometry_and_groups() {
        let mut cube = crate::samples::test_cube();
        cube.groups = vec!["a".into(), "b".into()];
        cube.face_group[5] = 1;
        let mut buf = Vec::new();
        write_vtp(&cube, &mut buf).unwrap();
        let back = read_xml(&buf).unwrap();
        assert_eq!(back.vertices, cube.vertices);
        assert_eq!(back.triangles, cube.triangles);
        assert_eq!(back.group_face_counts(), vec![11, 1]);
    }

    #[test]
    fn legacy_polygons_are_fanned() {
        let text = b"# vtk DataFile Version 2.0\nquad\nASCII\nDATASET POLYDATA\nPOINTS 4 float\n0 0 0 1 0 0 1 1 0 0 1 0\nPOLYGONS 1 5\n4 0 1 2 3\n";
        let s = read_legacy(text).unwrap();
        assert_eq!(s.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn lying_counts_are_caught_before_allocation() {
        let lie = b"# vtk DataFile Version 2.0\nt\nASCII\nDATASET POLYDATA\nPOINTS 4000000000 float\n0 0 0 1 0 0 0 1 0\nPOLYGONS 1 4\n3 0 1 2\n";
        match read_legacy(lie) {
            Err(ReadError::Syntax {
                place: Place::Line(5),
                msg,
            }) => {
                assert!(
                    msg.contains("declares 12000000000 numbers but 9 follow"),
                    "{msg}"
                )
            }
            other => panic!("{other:?}"),
        }
        let short = b"# vtk DataFile Version 2.0\nt\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 0 1 0\nPOLYGONS 2 8\n3 0 1 2\n";
        assert!(matches!(
            read_legacy(short),
            Err(ReadError::Syntax {
                place: Place::Line(7),
                ..
            })
        ));
        let cells = b"# vtk DataFile Version 2.0\nt\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 0 1 0\nPOLYGONS 900000000 4\n3 0 1 2\n";
        match read_legacy(cells) {
            Err(ReadError::Syntax {
                place: Place::Line(7),
                msg,
            }) => {
                assert!(
                    msg.contains("declares 900000000 cells but the list holds 1"),
                    "{msg}"
                )
            }
            other => panic!("{other:?}"),
        }
        let xml = br#"<?xml version="1.0"?><VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="99999999999" NumberOfPolys="1"></Piece></PolyData></VTKFile>"#;
        assert!(matches!(read_xml(xml), Err(ReadError::Format { .. })));
    }

    #[test]
    fn legacy_index_out_of_range_names_the_cell() {
        let text = b"# vtk DataFile Version 2.0\nt\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 1 1 0\nPOLYGONS 2 8\n3 0 1 2\n3 0 1 7\n";
        let e = read_legacy(text).unwrap_err();
        assert_eq!(
            e,
            ReadError::IndexOutOfRange {
                cell: Place::Cell(1),
                index: 7,
                points: 3
            }
        );
    }
}
