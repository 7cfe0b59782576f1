//! STL reading and writing.
//!
//! Written here rather than through `stl_io` because SPEC §6 asks for one
//! precise message per kind of damage (truncation, a lying triangle count,
//! non-finite coordinates, ASCII syntax errors with line numbers), because a
//! binary file whose 80-byte header starts with `solid` must still be read as
//! binary, and because several ASCII `solid` blocks carry the user's group
//! labels. `stl_io` is used in the tests as an independent reader.
//!
//! The reader never allocates from the declared triangle count before
//! checking it against the file length.

use super::{Place, ReadError, VertexIndexer};
use crate::surface::Surface;
use nalgebra::Point3;
use std::io::Write;

const HEADER: usize = 80;
const RECORD: usize = 50;

/// Decide whether `bytes` is binary STL. A binary STL has exactly
/// 84 + 50·n bytes where n is the count at byte 80; that test wins over a
/// header that happens to start with `solid`.
pub fn looks_binary(bytes: &[u8]) -> bool {
    if bytes.len() < HEADER + 4 {
        return false;
    }
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
    (HEADER as u64 + 4 + RECORD as u64 * n) == bytes.len() as u64 && n > 0
}

/// Whether the content starts (after optional whitespace) with the ASCII
/// keyword `solid`.
pub fn starts_with_solid(bytes: &[u8]) -> bool {
    let trimmed = bytes
        .iter()
        .position(|b| !b.is_ascii_whitespace())
        .map(|i| &bytes[i..])
        .unwrap_or(&[]);
    trimmed.len() >= 5 && trimmed[..5].eq_ignore_ascii_case(b"solid")
}

/// Read an STL file (binary or ASCII) already loaded into memory.
pub fn read(bytes: &[u8]) -> Result<Surface, ReadError> {
    if bytes.is_empty() {
        return Err(ReadError::Empty);
    }
    if looks_binary(bytes) {
        return read_binary(bytes);
    }
    if starts_with_solid(bytes) && looks_textual(bytes) {
        return read_ascii(bytes);
    }
    // Neither a consistent binary file nor ASCII: find the best explanation.
    if let Some(what) = super::sniff_other_format(bytes) {
        return Err(ReadError::NotSurface(format!(
            "this is {what}, not an STL surface"
        )));
    }
    if bytes.len() < HEADER + 4 {
        if looks_textual(bytes) {
            return Err(ReadError::NotSurface(
                "text that does not start with `solid`, so not an ASCII STL".into(),
            ));
        }
        return Err(ReadError::StlTooShort {
            len: bytes.len() as u64,
        });
    }
    if looks_textual(bytes) {
        return Err(ReadError::NotSurface(
            "text that does not start with `solid`, so not an ASCII STL".into(),
        ));
    }
    read_binary(bytes)
}

/// Text heuristic: no NUL bytes and mostly printable in the first 4 KiB.
fn looks_textual(bytes: &[u8]) -> bool {
    let head = &bytes[..bytes.len().min(4096)];
    if head.contains(&0) {
        return false;
    }
    let printable = head
        .iter()
        .filter(|b| b.is_ascii_graphic() || b.is_ascii_whitespace())
        .count();
    printable * 100 >= head.len() * 95
}

/// Read binary STL. Checks the declared count against the length first.
pub fn read_binary(bytes: &[u8]) -> Result<Surface, ReadError> {
    let len = bytes.len() as u64;
    if bytes.len() < HEADER + 4 {
        return Err(ReadError::StlTooShort { len });
    }
    let declared = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
    let expected = HEADER as u64 + 4 + RECORD as u64 * declared;
    let holds = (len - HEADER as u64 - 4) / RECORD as u64;
    if declared == 0 && len == HEADER as u64 + 4 {
        return Err(ReadError::ZeroTriangles);
    }
    if len < expected {
        return Err(ReadError::StlTruncated {
            declared,
            expected,
            actual: len,
            complete: holds,
        });
    }
    if len > expected {
        return Err(ReadError::StlCountMismatch {
            declared,
            actual: len,
            holds,
            extra: (len - HEADER as u64 - 4) % RECORD as u64,
        });
    }
    let n = declared as usize;
    let mut indexer = VertexIndexer::with_capacity(n / 2 + 16);
    let mut triangles = Vec::with_capacity(n);
    let body = &bytes[HEADER + 4..];
    for (t, rec) in body.chunks_exact(RECORD).enumerate() {
        let mut tri = [0u32; 3];
        for (c, slot) in tri.iter_mut().enumerate() {
            let mut p = [0f64; 3];
            for (k, pk) in p.iter_mut().enumerate() {
                let o = 12 + 12 * c + 4 * k;
                let v = f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]);
                if !v.is_finite() {
                    return Err(ReadError::NonFinite {
                        triangle: t as u64,
                        corner: c as u8,
                        value: v.to_string(),
                        place: Place::Byte((HEADER + 4 + t * RECORD + o) as u64),
                    });
                }
                *pk = v as f64;
            }
            *slot = indexer.index(p);
        }
        triangles.push(tri);
    }
    let vertices = indexer.into_vertices();
    Ok(Surface::new(vertices, triangles))
}

/// Read ASCII STL; each `solid NAME … endsolid` block becomes a group.
pub fn read_ascii(bytes: &[u8]) -> Result<Surface, ReadError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        ReadError::Syntax {
            place: Place::Line(line),
            msg: "the file is not valid UTF-8/ASCII text".into(),
        }
    })?;
    let mut p = AsciiParser::new(text);
    let mut indexer = VertexIndexer::with_capacity(1024);
    let mut triangles = Vec::new();
    let mut face_group = Vec::new();
    let mut groups: Vec<String> = Vec::new();

    loop {
        let Some((tok, line)) = p.next_token() else {
            break;
        };
        if !tok.eq_ignore_ascii_case("solid") {
            return Err(ReadError::Syntax {
                place: Place::Line(line),
                msg: format!("expected `solid`, found `{}`", clip(tok)),
            });
        }
        let name = p.rest_of_line().trim().to_string();
        let name = if name.is_empty() {
            format!("solid{}", groups.len() + 1)
        } else {
            name
        };
        let group = match groups.iter().position(|g| *g == name) {
            Some(i) => i as u32,
            None => {
                groups.push(name);
                (groups.len() - 1) as u32
            }
        };
        // facets until endsolid
        loop {
            let (tok, line) = p.expect_any("`facet` or `endsolid`")?;
            if tok.eq_ignore_ascii_case("endsolid") {
                p.rest_of_line();
                break;
            }
            if !tok.eq_ignore_ascii_case("facet") {
                return Err(ReadError::Syntax {
                    place: Place::Line(line),
                    msg: format!("expected `facet` or `endsolid`, found `{}`", clip(tok)),
                });
            }
            p.expect_word("normal")?;
            for _ in 0..3 {
                // normals are recomputed; only check that they are numbers
                p.number(None)?;
            }
            p.expect_word("outer")?;
            p.expect_word("loop")?;
            let mut tri = [0u32; 3];
            for (c, slot) in tri.iter_mut().enumerate() {
                p.expect_word("vertex")?;
                let t = triangles.len() as u64;
                let x = p.number(Some((t, c as u8)))?;
                let y = p.number(Some((t, c as u8)))?;
                let z = p.number(Some((t, c as u8)))?;
                *slot = indexer.index([x, y, z]);
            }
            let (tok, line) = p.expect_any("`endloop`")?;
            if !tok.eq_ignore_ascii_case("endloop") {
                let msg = if tok.eq_ignore_ascii_case("vertex") {
                    "a facet has more than 3 vertices (only triangles are allowed)".to_string()
                } else {
                    format!("expected `endloop`, found `{}`", clip(tok))
                };
                return Err(ReadError::Syntax {
                    place: Place::Line(line),
                    msg,
                });
            }
            p.expect_word("endfacet")?;
            triangles.push(tri);
            face_group.push(group);
        }
    }
    if groups.is_empty() {
        return Err(ReadError::Syntax {
            place: Place::Line(1),
            msg: "no `solid` block".into(),
        });
    }
    if triangles.is_empty() {
        return Err(ReadError::ZeroTriangles);
    }
    // Drop groups that received no faces, renumbering the rest.
    let mut counts = vec![0usize; groups.len()];
    for &g in &face_group {
        counts[g as usize] += 1;
    }
    let mut remap = vec![u32::MAX; groups.len()];
    let mut kept = Vec::new();
    for (i, g) in groups.into_iter().enumerate() {
        if counts[i] > 0 {
            remap[i] = kept.len() as u32;
            kept.push(g);
        }
    }
    for g in &mut face_group {
        *g = remap[*g as usize];
    }
    Ok(Surface {
        vertices: indexer.into_vertices(),
        triangles,
        face_group,
        groups: kept,
    })
}

fn clip(s: &str) -> String {
    if s.chars().count() > 24 {
        format!("{}…", s.chars().take(24).collect::<String>())
    } else {
        s.to_string()
    }
}

struct AsciiParser<'a> {
    text: &'a str,
    at: usize,
    line: usize,
}

impl<'a> AsciiParser<'a> {
    fn new(text: &'a str) -> Self {
        AsciiParser {
            text,
            at: 0,
            line: 1,
        }
    }

    fn next_token(&mut self) -> Option<(&'a str, usize)> {
        let b = self.text.as_bytes();
        while self.at < b.len() && b[self.at].is_ascii_whitespace() {
            if b[self.at] == b'\n' {
                self.line += 1;
            }
            self.at += 1;
        }
        if self.at >= b.len() {
            return None;
        }
        let start = self.at;
        while self.at < b.len() && !b[self.at].is_ascii_whitespace() {
            self.at += 1;
        }
        Some((&self.text[start..self.at], self.line))
    }

    fn rest_of_line(&mut self) -> &'a str {
        let b = self.text.as_bytes();
        let start = self.at;
        while self.at < b.len() && b[self.at] != b'\n' {
            self.at += 1;
        }
        &self.text[start..self.at]
    }

    fn expect_any(&mut self, what: &str) -> Result<(&'a str, usize), ReadError> {
        self.next_token().ok_or_else(|| ReadError::Syntax {
            place: Place::Line(self.line),
            msg: format!("file ends early: expected {what} (is the file truncated?)"),
        })
    }

    fn expect_word(&mut self, word: &str) -> Result<(), ReadError> {
        let (tok, line) = self.expect_any(&format!("`{word}`"))?;
        if tok.eq_ignore_ascii_case(word) {
            Ok(())
        } else {
            Err(ReadError::Syntax {
                place: Place::Line(line),
                msg: format!("expected `{word}`, found `{}`", clip(tok)),
            })
        }
    }

    fn number(&mut self, corner: Option<(u64, u8)>) -> Result<f64, ReadError> {
        let (tok, line) = self.expect_any("a number")?;
        let v: f64 = tok.parse().map_err(|_| ReadError::Syntax {
            place: Place::Line(line),
            msg: format!("expected a number, found `{}`", clip(tok)),
        })?;
        if !v.is_finite() {
            if let Some((triangle, corner)) = corner {
                return Err(ReadError::NonFinite {
                    triangle,
                    corner,
                    value: tok.to_string(),
                    place: Place::Line(line),
                });
            }
        }
        Ok(v)
    }
}

/// Unit normal of a triangle, or zero for a degenerate one.
fn unit_normal(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> [f32; 3] {
    let n = (b - a).cross(&(c - a));
    let l = n.norm();
    if l > 0.0 && l.is_finite() {
        [(n.x / l) as f32, (n.y / l) as f32, (n.z / l) as f32]
    } else {
        [0.0; 3]
    }
}

/// Write binary STL (single precision, as the format requires).
pub fn write_binary(s: &Surface, mut w: impl Write) -> std::io::Result<()> {
    let mut header = [b' '; 80];
    let title = b"binary STL written by pipeline (units: cm)";
    header[..title.len()].copy_from_slice(title);
    let mut buf = Vec::with_capacity(84 + 50 * s.triangles.len());
    buf.extend_from_slice(&header);
    buf.extend_from_slice(&(s.triangles.len() as u32).to_le_bytes());
    for f in 0..s.triangles.len() {
        let [a, b, c] = s.triangle_points(f);
        for v in unit_normal(&a, &b, &c) {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        for p in [a, b, c] {
            for k in 0..3 {
                buf.extend_from_slice(&(p[k] as f32).to_le_bytes());
            }
        }
        buf.extend_from_slice(&[0, 0]);
    }
    w.write_all(&buf)
}

/// Write ASCII STL with one `solid` block per group, in group order (the
/// form gmsh turns into one discrete surface per block).
pub fn write_ascii(s: &Surface, mut w: impl Write) -> std::io::Result<()> {
    let mut out = String::with_capacity(s.triangles.len() * 260);
    use std::fmt::Write as _;
    for (g, name) in s.groups.iter().enumerate() {
        let faces: Vec<usize> = (0..s.triangles.len())
            .filter(|&f| s.face_group[f] as usize == g)
            .collect();
        if faces.is_empty() {
            continue;
        }
        let _ = writeln!(out, "solid {name}");
        for f in faces {
            let [a, b, c] = s.triangle_points(f);
            let n = unit_normal(&a, &b, &c);
            let _ = writeln!(out, "  facet normal {:e} {:e} {:e}", n[0], n[1], n[2]);
            let _ = writeln!(out, "    outer loop");
            for p in [a, b, c] {
                // 17 significant digits: an f64 survives the round trip.
                let _ = writeln!(out, "      vertex {:.17e} {:.17e} {:.17e}", p.x, p.y, p.z);
            }
            let _ = writeln!(out, "    endloop");
            let _ = writeln!(out, "  endfacet");
        }
        let _ = writeln!(out, "endsolid {name}");
    }
    w.write_all(out.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::test_cube;

    fn binary_bytes(s: &Surface) -> Vec<u8> {
        let mut b = Vec::new();
        write_binary(s, &mut b).unwrap();
        b
    }

    #[test]
    fn binary_round_trip_matches_stl_io() {
        let cube = test_cube();
        let bytes = binary_bytes(&cube);
        let back = read(&bytes).unwrap();
        assert_eq!(back.triangles.len(), 12);
        assert_eq!(back.vertices.len(), 8);
        // independent reader agrees on every coordinate
        let other = stl_io::read_stl(&mut std::io::Cursor::new(&bytes)).unwrap();
        assert_eq!(other.faces.len(), back.triangles.len());
        for (f, face) in other.faces.iter().enumerate() {
            for c in 0..3 {
                let a = other.vertices[face.vertices[c]];
                let b = back.vertices[back.triangles[f][c] as usize];
                for k in 0..3 {
                    assert_eq!(a[k] as f64, b[k]);
                }
            }
        }
    }

    #[test]
    fn binary_with_solid_header_is_binary() {
        let cube = test_cube();
        let mut bytes = binary_bytes(&cube);
        bytes[..20].copy_from_slice(b"solid but binary    ");
        let back = read(&bytes).unwrap();
        assert_eq!(back.triangles.len(), 12);
    }

    #[test]
    fn ascii_round_trip_keeps_groups_and_exact_coordinates() {
        let mut cube = test_cube();
        cube.groups = vec!["lumen".into(), "inlet patch".into()];
        for f in 0..6 {
            cube.face_group[f] = 1;
        }
        cube.vertices[3].x = 1.0 / 3.0;
        let mut text = Vec::new();
        write_ascii(&cube, &mut text).unwrap();
        let back = read(&text).unwrap();
        assert_eq!(
            back.groups,
            vec!["lumen".to_string(), "inlet patch".to_string()]
        );
        assert_eq!(back.group_face_counts(), vec![6, 6]);
        assert!(back.vertices.iter().any(|p| p.x == 1.0 / 3.0));
        assert_eq!(back.triangles.len(), 12);
        assert_eq!(back.vertices.len(), 8);
    }

    #[test]
    fn errors_are_specific() {
        let cube = test_cube();
        let bytes = binary_bytes(&cube);
        assert!(matches!(read(&[]), Err(ReadError::Empty)));
        assert!(matches!(
            read(&bytes[..bytes.len() - 7]),
            Err(ReadError::StlTruncated {
                declared: 12,
                complete: 11,
                ..
            })
        ));
        let mut more = bytes.clone();
        more.extend_from_slice(&[0u8; 50]);
        assert!(matches!(
            read(&more),
            Err(ReadError::StlCountMismatch {
                declared: 12,
                holds: 13,
                ..
            })
        ));
        let mut nan = bytes.clone();
        nan[84 + 50 * 3 + 12 + 4..84 + 50 * 3 + 12 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(matches!(
            read(&nan),
            Err(ReadError::NonFinite {
                triangle: 3,
                corner: 0,
                ..
            })
        ));
        let mut zero = bytes[..84].to_vec();
        zero[80..84].copy_from_slice(&0u32.to_le_bytes());
        assert!(matches!(read(&zero), Err(ReadError::ZeroTriangles)));
        assert!(matches!(
            read(b"solid x\nendsolid x\n"),
            Err(ReadError::ZeroTriangles)
        ));
        let bad = b"solid x\n facet normal 0 0 1\n outer loop\n vertex 0 0 zz\n";
        match read(bad) {
            Err(ReadError::Syntax {
                place: Place::Line(4),
                msg,
            }) => assert!(msg.contains("zz")),
            other => panic!("{other:?}"),
        }
        let inf = b"solid x\n facet normal 0 0 1\n outer loop\n vertex 0 0 0\n vertex inf 0 0\n";
        assert!(matches!(
            read(inf),
            Err(ReadError::NonFinite {
                triangle: 0,
                corner: 1,
                place: Place::Line(5),
                ..
            })
        ));
        assert!(matches!(
            read(b"hello world, not a mesh"),
            Err(ReadError::NotSurface(_))
        ));
    }
}
