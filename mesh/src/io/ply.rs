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
        msg: plain_message(&e.to_string()),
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

/// The PLY parser's message for a person: the line, the column, what was
/// expected and what the line says, on one line, e.g. `line 3, column 16:
/// expected a digit or a space; the line reads "element vertex x"`. The
/// parser's own message nests its grammar's debug dump (`ParseError {
/// location: LineCol … }`); anything it says that is not recognised is
/// kept, flattened to one line.
pub fn plain_message(raw: &str) -> String {
    let one_line = |s: &str| s.split_whitespace().collect::<Vec<_>>().join(" ");
    let line = raw
        .strip_prefix("Line ")
        .and_then(|r| r.split(':').next())
        .and_then(|n| n.trim().parse::<usize>().ok());
    // the line's text, as the parser quotes it: `\n\tString: '<text>\n'\n\t…`
    let text = raw
        .find("String: '")
        .map(|i| &raw[i + 9..])
        .and_then(|r| r.split("'\n").next())
        .map(|t| t.trim().to_string());
    // the column: `column: C` in the grammar's dump, or `error at L:C`
    let column = raw
        .find("column: ")
        .and_then(|i| raw[i + 8..].split(|c: char| !c.is_ascii_digit()).next())
        .or_else(|| {
            raw.rfind("error at ")
                .and_then(|i| raw[i + 9..].split(':').nth(1))
                .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
        })
        .and_then(|c| c.parse::<usize>().ok());
    // what was expected: the set in the dump, or the list after `expected
    // one of`
    let set = raw
        .rfind("expected: {")
        .map(|i| {
            let r = &raw[i + 11..];
            &r[..r.find('}').unwrap_or(r.len())]
        })
        .or_else(|| raw.rfind("expected one of ").map(|i| &raw[i + 16..]));
    let Some(line) = line else {
        return one_line(raw);
    };
    let mut out = format!("line {line}");
    if let Some(c) = column {
        out.push_str(&format!(", column {c}"));
    }
    match set.map(expected_words) {
        Some(words) if !words.is_empty() => {
            out.push_str(&format!(": expected {}", words.join(" or ")))
        }
        _ => {
            // the reason without the nesting: the first sentence
            let why = raw
                .split_once(':')
                .map(|(_, r)| r)
                .unwrap_or(raw)
                .split('\n')
                .next()
                .unwrap_or("")
                .trim()
                .trim_end_matches('.');
            out.push_str(&format!(": {}", why.to_lowercase()));
        }
    }
    if let Some(t) = text.filter(|t| !t.is_empty()) {
        let t: String = t.chars().take(60).collect();
        out.push_str(&format!("; the line reads \"{}\"", one_line(&t)));
    }
    out
}

/// The grammar's alternatives in words: quoted keywords as they are,
/// character classes as what they stand for.
fn expected_words(set: &str) -> Vec<String> {
    let mut words: Vec<String> = Vec::new();
    let mut push = |w: String| {
        if !words.contains(&w) {
            words.push(w);
        }
    };
    for item in set.split(", ") {
        let item = item.trim();
        let word: String = item.chars().filter(|&c| c != '\\' && c != '"').collect();
        let w = if item.contains("'0'..='9'") {
            "a digit".to_string()
        } else if item.contains("'-'|'+'") {
            "a sign".to_string()
        } else if item.contains("' '|") {
            "a space".to_string()
        } else if item.contains("\\n") || item.contains("\\r") || word == "EOF" {
            "the end of the line".to_string()
        } else if !word.is_empty() && word.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            format!("`{word}`")
        } else {
            continue;
        };
        push(w);
    }
    // the parser's set has no order of its own
    words.sort();
    words
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A malformed header or element line is one plain line: where, what
    /// was expected, what the line says; never the grammar's dump.
    #[test]
    fn parse_errors_say_the_line_and_what_was_expected_in_words() {
        let cases: [(&[u8], &str, &str); 4] = [
            (
                b"ply\nformat ascii 1.0\nelement vertex x\nend_header\n",
                "line 3, column 16: expected a digit or a space",
                "element vertex x",
            ),
            (
                b"ply\nformat asci 1.0\nend_header\n",
                "line 2, column 8: expected `ascii` or `binary_big_endian` or `binary_little_endian`",
                "format asci 1.0",
            ),
            (
                b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1e\n",
                "line 6, column 3: expected a digit or a sign",
                "1e",
            ),
            (
                b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0\n",
                "line 11",
                "1 0",
            ),
        ];
        for (bytes, says, reads) in cases {
            let Err(ReadError::Format { msg, .. }) = read(bytes) else {
                panic!("{says}: read")
            };
            assert!(msg.starts_with(says), "{msg}");
            assert!(
                msg.contains(&format!("the line reads \"{reads}\"")),
                "{msg}"
            );
            for dump in [
                "ParseError",
                "LineCol",
                "ExpectedSet",
                "offset",
                "'\\t'",
                "\n",
            ] {
                assert!(!msg.contains(dump), "{dump} in {msg}");
            }
        }
    }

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
