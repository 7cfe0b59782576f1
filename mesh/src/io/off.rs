//! OFF (Object File Format), as CGAL, Geomview and mesh repair tools write
//! it: a header keyword (`OFF`, or with prefixes such as `COFF`, `NOFF`,
//! `STOFF`), the counts `vertices faces edges`, one vertex per line (x y z,
//! then any colour, normal or texture values the prefixes announce), then
//! one face per line (`n i1 … in`, then an optional colour). Polygons are
//! split into triangle fans. `#` starts a comment anywhere. The binary
//! variant (`OFF BINARY`) and 4-D vertices (`4OFF`) are refused with the
//! reason.

use super::{Place, ReadError};
use crate::surface::Surface;
use nalgebra::Point3;

/// Whether `word` is an OFF header keyword: `[ST][C][N][4][n]OFF`.
fn is_keyword(word: &str) -> bool {
    let Some(mut rest) = word.strip_suffix("OFF") else {
        return false;
    };
    for prefix in ["ST", "C", "N", "4", "n"] {
        if let Some(r) = rest.strip_prefix(prefix) {
            rest = r;
        }
    }
    rest.is_empty()
}

/// OFF starts with its keyword (after blank or comment lines).
pub fn looks_like_off(head: &[u8]) -> bool {
    let text = String::from_utf8_lossy(head);
    text.lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .find(|l| !l.is_empty())
        .and_then(|l| l.split_whitespace().next())
        .is_some_and(is_keyword)
}

pub fn read(bytes: &[u8]) -> Result<Surface, ReadError> {
    let text = std::str::from_utf8(bytes).map_err(|e| ReadError::Format {
        format: "OFF",
        msg: format!(
            "not text at byte {} (a binary OFF file? convert it to ASCII OFF, STL or VTP)",
            e.valid_up_to()
        ),
    })?;
    // the file's words, each with its line number, comments dropped
    let mut words = text.lines().enumerate().flat_map(|(i, l)| {
        l.split('#')
            .next()
            .unwrap_or("")
            .split_whitespace()
            .map(move |w| (i + 1, w))
    });
    let syntax = |line: usize, msg: String| ReadError::Syntax {
        place: Place::Line(line),
        msg,
    };
    let (line, keyword) = words
        .next()
        .ok_or_else(|| ReadError::NotSurface("an OFF file with no header".into()))?;
    if !is_keyword(keyword) {
        return Err(syntax(
            line,
            format!("expected the OFF header keyword, found `{keyword}`"),
        ));
    }
    if keyword.contains('4') {
        return Err(ReadError::Format {
            format: "OFF",
            msg: "4-D vertices (`4OFF`) are not a surface in space".into(),
        });
    }
    // per-vertex values besides x y z: a normal (N), a colour (C, RGBA),
    // texture coordinates (ST); a colour may also be written as 3 values,
    // so the count on each line is only checked to hold x y z
    let mut header = text
        .lines()
        .nth(line - 1)
        .unwrap_or("")
        .split('#')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .skip(1);
    if header.next() == Some("BINARY") {
        return Err(ReadError::Format {
            format: "OFF",
            msg: "binary OFF is not read; write it as ASCII OFF, STL or VTP".into(),
        });
    }
    let mut number = |what: &str| -> Result<(usize, &str), ReadError> {
        let (l, w) = words
            .next()
            .ok_or_else(|| syntax(text.lines().count(), format!("the file ends before {what}")))?;
        Ok((l, w))
    };
    let count = |(l, w): (usize, &str), what: &str| -> Result<usize, ReadError> {
        w.parse::<usize>()
            .map_err(|_| syntax(l, format!("expected {what} (a count), found `{w}`")))
    };
    let nv = count(number("the vertex count")?, "the vertex count")?;
    let nf = count(number("the face count")?, "the face count")?;
    let edges = number("the edge count")?;
    // vertices: one per line, x y z first; the rest of the line is ignored
    let lines: Vec<(usize, Vec<&str>)> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            (
                i + 1,
                l.split('#')
                    .next()
                    .unwrap_or("")
                    .split_whitespace()
                    .collect::<Vec<&str>>(),
            )
        })
        .filter(|(_, w)| !w.is_empty())
        .collect();
    // the header keyword and the counts take the first one or two lines
    let counts_line = edges.0;
    let body: Vec<&(usize, Vec<&str>)> = lines.iter().filter(|(l, _)| *l > counts_line).collect();
    if body.len() < nv + nf {
        let last = lines.last().map(|l| l.0).unwrap_or(1);
        return Err(syntax(
            last,
            format!(
                "the header announces {nv} vertices and {nf} faces, but the file ends after {} lines of them",
                body.len()
            ),
        ));
    }
    let vertices = read_vertices(&body[..nv], &syntax)?;
    let triangles = read_faces(&body[nv..nv + nf], nv, &syntax)?;
    if triangles.is_empty() {
        return Err(ReadError::ZeroTriangles);
    }
    Ok(Surface::new(vertices, triangles))
}

/// How a line's syntax error is made (its line number, the message).
type Syntax<'a> = dyn Fn(usize, String) -> ReadError + 'a;

/// The vertex lines: x y z first (the rest of each line is ignored).
fn read_vertices(
    body: &[&(usize, Vec<&str>)],
    syntax: &Syntax,
) -> Result<Vec<Point3<f64>>, ReadError> {
    let mut vertices = Vec::with_capacity(body.len());
    for (i, (l, w)) in body.iter().enumerate() {
        if w.len() < 3 {
            return Err(syntax(
                *l,
                format!("vertex {i} has {} coordinates, 3 are needed", w.len()),
            ));
        }
        let mut p = [0.0f64; 3];
        for k in 0..3 {
            p[k] = w[k]
                .parse::<f64>()
                .map_err(|_| syntax(*l, format!("vertex {i}: `{}` is not a number", w[k])))?;
            if !p[k].is_finite() {
                return Err(ReadError::NonFinitePoint {
                    place: Place::Line(*l),
                });
            }
        }
        vertices.push(Point3::new(p[0], p[1], p[2]));
    }
    Ok(vertices)
}

/// The face lines (a corner count, then the corners), each fanned into
/// triangles; `nv` vertices exist.
fn read_faces(
    body: &[&(usize, Vec<&str>)],
    nv: usize,
    syntax: &Syntax,
) -> Result<Vec<[u32; 3]>, ReadError> {
    let mut triangles = Vec::with_capacity(body.len());
    for (f, (l, w)) in body.iter().enumerate() {
        let n = w[0].parse::<usize>().map_err(|_| {
            syntax(
                *l,
                format!("face {f}: expected its corner count, found `{}`", w[0]),
            )
        })?;
        if n < 3 || w.len() < n + 1 {
            return Err(syntax(
                *l,
                format!(
                    "face {f}: {n} corners announced, {} given (3 or more are needed)",
                    w.len() - 1
                ),
            ));
        }
        let mut idx = Vec::with_capacity(n);
        for word in &w[1..=n] {
            let v = word
                .parse::<u64>()
                .map_err(|_| syntax(*l, format!("face {f}: `{word}` is not a vertex index")))?;
            if v as usize >= nv {
                return Err(ReadError::IndexOutOfRange {
                    cell: Place::Cell(f),
                    index: v,
                    points: nv,
                });
            }
            idx.push(v as u32);
        }
        for k in 1..n - 1 {
            triangles.push([idx[0], idx[k], idx[k + 1]]);
        }
    }
    Ok(triangles)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit cube: 8 vertices, 6 quads (12 triangles), written as CGAL
    /// does, with a comment and colours on some faces.
    const CUBE: &str =
        "OFF\n# a cube\n8 6 12\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n1 0 1\n1 1 1\n0 1 1\n\
4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4  255 0 0\n4 1 2 6 5\n4 2 3 7 6\n4 3 0 4 7\n";

    #[test]
    fn a_cube_reads_as_twelve_outward_triangles() {
        assert!(looks_like_off(CUBE.as_bytes()));
        let s = read(CUBE.as_bytes()).unwrap();
        assert_eq!(s.vertices.len(), 8);
        assert_eq!(s.triangles.len(), 12);
        assert!((s.area() - 6.0).abs() < 1e-12);
        assert!((s.signed_volume() - 1.0).abs() < 1e-12);
        // the counts may share the header's line, and prefixes are allowed
        let same_line = CUBE.replacen("OFF\n# a cube\n8 6 12", "COFF 8 6 12", 1);
        assert!(looks_like_off(same_line.as_bytes()));
        assert_eq!(read(same_line.as_bytes()).unwrap().triangles.len(), 12);
        assert!(!looks_like_off(b"v 0 0 0\nf 1 2 3\n"));
        assert!(!looks_like_off(b"OFFSET 1 2 3\n"));
    }

    #[test]
    fn damage_is_reported_with_its_line() {
        let bad_index = CUBE.replace("4 2 3 7 6", "4 2 3 9 6");
        assert!(matches!(
            read(bad_index.as_bytes()),
            Err(ReadError::IndexOutOfRange { index: 9, .. })
        ));
        let short = &CUBE[..CUBE.find("4 1 2 6 5").unwrap()];
        let e = read(short.as_bytes()).unwrap_err();
        assert!(
            e.to_string().contains("announces 8 vertices and 6 faces"),
            "{e}"
        );
        let nan = CUBE.replace("1 1 1\n", "1 nan 1\n");
        assert!(matches!(
            read(nan.as_bytes()),
            Err(ReadError::NonFinitePoint {
                place: Place::Line(10)
            })
        ));
        let word = CUBE.replace("0 1 1\n", "0 one 1\n");
        let e = read(word.as_bytes()).unwrap_err();
        assert!(
            e.to_string().contains("line 11") && e.to_string().contains("`one`"),
            "{e}"
        );
        let binary = "OFF BINARY\n8 6 12\n";
        assert!(read(binary.as_bytes())
            .unwrap_err()
            .to_string()
            .contains("binary OFF"));
    }
}
