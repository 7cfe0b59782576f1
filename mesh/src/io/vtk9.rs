//! Readers for the VTK surfaces that VTK 9 writes (3D Slicer, ParaView,
//! VTK's own Python): legacy files of version 5 (cells as `OFFSETS` and
//! `CONNECTIVITY`, ASCII or binary) and XML PolyData (`.vtp`) in every data
//! mode — `ascii`, inline `binary` (base64) and `appended` (raw or base64),
//! uncompressed or zlib-compressed, with 32- or 64-bit block headers.
//!
//! Both hand their pieces to [`super::vtk::assemble`], which the older
//! readers share, so every format becomes a surface by one set of rules.

use super::vtk::{assemble, find, Cells, RawPiece};
use super::{Place, ReadError};
use crate::surface::Surface;
use std::collections::BTreeMap;

const LEGACY: &str = "legacy VTK";
const XML: &str = "VTK XML";

/// Whether a legacy file declares version 5 or later (VTK 9's layout).
pub fn is_legacy5(bytes: &[u8]) -> bool {
    let first = bytes.split(|&b| b == b'\n').next().unwrap_or(&[]);
    let text = String::from_utf8_lossy(first);
    text.to_ascii_lowercase()
        .split("version")
        .nth(1)
        .and_then(|v| v.trim().split('.').next().map(str::to_string))
        .and_then(|major| major.trim().parse::<u32>().ok())
        .is_some_and(|m| m >= 5)
}

// ---------------------------------------------------------------- legacy

struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
    binary: bool,
}

fn fmt_err(msg: impl Into<String>) -> ReadError {
    ReadError::Format {
        format: LEGACY,
        msg: msg.into(),
    }
}

impl<'a> Cursor<'a> {
    fn line_no(&self) -> usize {
        1 + self.bytes[..self.pos.min(self.bytes.len())]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
    }

    fn syntax(&self, msg: impl Into<String>) -> ReadError {
        ReadError::Syntax {
            place: Place::Line(self.line_no()),
            msg: msg.into(),
        }
    }

    /// The next line that is not blank, trimmed; `None` at the end.
    fn line(&mut self) -> Option<String> {
        while self.pos < self.bytes.len() {
            let rest = &self.bytes[self.pos..];
            let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
            self.pos += (end + 1).min(rest.len());
            let text = String::from_utf8_lossy(&rest[..end]).trim().to_string();
            if !text.is_empty() {
                return Some(text);
            }
        }
        None
    }

    /// Skip lines up to and including the next blank one (a METADATA
    /// block: INFORMATION, NAME and DATA lines).
    fn skip_block(&mut self) {
        while self.pos < self.bytes.len() {
            let rest = &self.bytes[self.pos..];
            let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
            self.pos += (end + 1).min(rest.len());
            if String::from_utf8_lossy(&rest[..end]).trim().is_empty() {
                break;
            }
        }
    }

    fn token(&mut self) -> Option<&'a str> {
        let b = self.bytes;
        while self.pos < b.len() && b[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        let start = self.pos;
        while self.pos < b.len() && !b[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        (self.pos > start)
            .then(|| std::str::from_utf8(&b[start..self.pos]).ok())
            .flatten()
    }

    /// `n` values of legacy type `ty`, as f64.
    fn values(&mut self, n: usize, ty: &str, what: &str) -> Result<Vec<f64>, ReadError> {
        let size = legacy_size(ty)
            .ok_or_else(|| self.syntax(format!("{what}: unknown data type `{ty}`")))?;
        if self.binary {
            let need = n
                .checked_mul(size)
                .ok_or_else(|| self.syntax("count overflows"))?;
            // the data starts after the keyword line's newline (already consumed)
            if self.pos + need > self.bytes.len() {
                return Err(self.syntax(format!(
                    "{what} declares {n} values ({need} bytes) but the file ends {} bytes later",
                    self.bytes.len() - self.pos
                )));
            }
            let raw = &self.bytes[self.pos..self.pos + need];
            self.pos += need;
            return Ok(raw.chunks_exact(size).map(|c| decode_be(c, ty)).collect());
        }
        let remaining = self.bytes.len().saturating_sub(self.pos);
        if n > remaining {
            return Err(self.syntax(format!(
                "{what} declares {n} values but only {remaining} bytes follow"
            )));
        }
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let t = self.token().ok_or_else(|| {
                self.syntax(format!(
                    "{what} declares {n} values but the file ends after {i}"
                ))
            })?;
            let v: f64 = t.parse().map_err(|_| {
                self.syntax(format!("{what}: `{t}` is not a number (value {i} of {n})"))
            })?;
            out.push(v);
        }
        Ok(out)
    }
}

fn legacy_size(ty: &str) -> Option<usize> {
    Some(match ty.to_ascii_lowercase().as_str() {
        "char" | "unsigned_char" | "vtktypeint8" | "vtktypeuint8" => 1,
        "short" | "unsigned_short" | "vtktypeint16" | "vtktypeuint16" => 2,
        "int" | "unsigned_int" | "float" | "vtktypeint32" | "vtktypeuint32" => 4,
        "long" | "unsigned_long" | "double" | "vtktypeint64" | "vtktypeuint64" | "vtkidtype" => 8,
        _ => return None,
    })
}

fn decode_be(c: &[u8], ty: &str) -> f64 {
    let ty = ty.to_ascii_lowercase();
    let mut a = [0u8; 8];
    a[..c.len()].copy_from_slice(c);
    match (ty.as_str(), c.len()) {
        ("float", 4) => f32::from_be_bytes([c[0], c[1], c[2], c[3]]) as f64,
        ("double", 8) => f64::from_be_bytes(a),
        (t, 1) if t.starts_with("unsigned") || t.contains("uint") => c[0] as f64,
        (_, 1) => c[0] as i8 as f64,
        (t, 2) if t.starts_with("unsigned") || t.contains("uint") => {
            u16::from_be_bytes([c[0], c[1]]) as f64
        }
        (_, 2) => i16::from_be_bytes([c[0], c[1]]) as f64,
        (t, 4) if t.starts_with("unsigned") || t.contains("uint") => {
            u32::from_be_bytes([c[0], c[1], c[2], c[3]]) as f64
        }
        (_, 4) => i32::from_be_bytes([c[0], c[1], c[2], c[3]]) as f64,
        (t, 8) if t.starts_with("unsigned") || t.contains("uint") => u64::from_be_bytes(a) as f64,
        _ => i64::from_be_bytes(a) as f64,
    }
}

/// Non-negative integers (cell indices) from values read as f64.
fn indices(v: Vec<f64>, what: &str, format: &'static str) -> Result<Vec<u64>, ReadError> {
    v.into_iter()
        .enumerate()
        .map(|(i, x)| {
            if x >= 0.0 && x.fract() == 0.0 && x < 9.0e15 {
                Ok(x as u64)
            } else {
                Err(ReadError::Format {
                    format,
                    msg: format!("{what} value {i} is {x}, not a point index"),
                })
            }
        })
        .collect()
}

/// A legacy VTK file of version 5 or later.
pub fn read_legacy5(bytes: &[u8]) -> Result<Surface, ReadError> {
    let mut c = Cursor {
        bytes,
        pos: 0,
        binary: false,
    };
    let _version = c.line();
    // the title line may be blank: take it raw
    {
        let rest = &bytes[c.pos.min(bytes.len())..];
        let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
        c.pos += (end + 1).min(rest.len());
    }
    match c.line().map(|l| l.to_ascii_uppercase()) {
        Some(l) if l == "ASCII" => {}
        Some(l) if l == "BINARY" => c.binary = true,
        other => {
            return Err(c.syntax(format!(
                "line 3 must be `ASCII` or `BINARY`, found `{}`",
                other.unwrap_or_default()
            )))
        }
    }
    let dataset = c.line().unwrap_or_default().to_ascii_uppercase();
    if !dataset.starts_with("DATASET") {
        return Err(c.syntax(format!("expected `DATASET POLYDATA`, found `{dataset}`")));
    }
    if !dataset.contains("POLYDATA") {
        let kind = if dataset.contains("UNSTRUCTURED_GRID") {
            "an unstructured grid (volume mesh)"
        } else if dataset.contains("STRUCTURED_POINTS") {
            "image data (segment it and export a surface)"
        } else {
            "not POLYDATA"
        };
        return Err(ReadError::NotSurface(format!(
            "this {LEGACY} file holds {kind}, not a PolyData surface"
        )));
    }
    let mut piece = RawPiece::default();
    let mut cell_count = 0usize;
    while let Some(line) = c.line() {
        let words: Vec<String> = line.split_whitespace().map(str::to_string).collect();
        let key = words[0].to_ascii_uppercase();
        let num = |i: usize, c: &Cursor| -> Result<usize, ReadError> {
            words
                .get(i)
                .and_then(|w| w.parse::<usize>().ok())
                .ok_or_else(|| c.syntax(format!("`{line}`: expected a count")))
        };
        match key.as_str() {
            "POINTS" => {
                let n = num(1, &c)?;
                let ty = words.get(2).cloned().unwrap_or_else(|| "float".into());
                let what = format!("POINTS {n}");
                piece.coords = c.values(n.saturating_mul(3), &ty, &what)?;
            }
            "METADATA" => c.skip_block(),
            "POLYGONS" | "TRIANGLE_STRIPS" | "VERTICES" | "LINES" => {
                let n_off = num(1, &c)?;
                let n_conn = num(2, &c)?;
                let head = c.line().unwrap_or_default();
                let hw: Vec<&str> = head.split_whitespace().collect();
                let cells = if hw
                    .first()
                    .is_some_and(|w| w.eq_ignore_ascii_case("OFFSETS"))
                {
                    let ty = hw.get(1).copied().unwrap_or("vtktypeint64");
                    let off = c.values(n_off, ty, &format!("{key} OFFSETS"))?;
                    let chead = c.line().unwrap_or_default();
                    let cw: Vec<&str> = chead.split_whitespace().collect();
                    if !cw
                        .first()
                        .is_some_and(|w| w.eq_ignore_ascii_case("CONNECTIVITY"))
                    {
                        return Err(c.syntax(format!(
                            "{key}: expected `CONNECTIVITY` after the offsets, found `{chead}`"
                        )));
                    }
                    let cty = cw.get(1).copied().unwrap_or("vtktypeint64");
                    let conn = c.values(n_conn, cty, &format!("{key} CONNECTIVITY"))?;
                    Cells::from_offsets(
                        indices(off, "OFFSETS", LEGACY)?,
                        indices(conn, "CONNECTIVITY", LEGACY)?,
                        LEGACY,
                    )?
                } else {
                    return Err(c.syntax(format!(
                        "{key} in a version 5 file must be followed by `OFFSETS`, found `{head}`"
                    )));
                };
                let n = cells.offsets.len().saturating_sub(1);
                match key.as_str() {
                    "POLYGONS" => {
                        cell_count += n;
                        piece.polys = Some(cells)
                    }
                    "TRIANGLE_STRIPS" => {
                        cell_count += n;
                        piece.strips = Some(cells)
                    }
                    "VERTICES" => piece.has_verts = n > 0,
                    _ => piece.has_lines = n > 0,
                }
            }
            "CELL_DATA" | "POINT_DATA" => {
                let is_cell = key == "CELL_DATA";
                let n = num(1, &c)?;
                // cell arrays count every cell (vertices and lines first)
                if let Some(g) = read_attributes(&mut c, n)? {
                    if is_cell && n == cell_count {
                        piece.group = Some(g);
                    }
                }
            }
            _ => {
                return Err(c.syntax(format!("unexpected section `{}`", words[0])));
            }
        }
    }
    if piece.coords.is_empty() {
        return Err(fmt_err("no POINTS section"));
    }
    assemble(vec![piece], LEGACY)
}

/// The arrays after `CELL_DATA n` / `POINT_DATA n`; returns the integer
/// array named `group` if there is one. Stops before the next section.
fn read_attributes(c: &mut Cursor, n: usize) -> Result<Option<Vec<i64>>, ReadError> {
    let mut group = None;
    loop {
        let save = c.pos;
        let Some(line) = c.line() else { break };
        let w: Vec<&str> = line.split_whitespace().collect();
        match w[0].to_ascii_uppercase().as_str() {
            "SCALARS" => {
                let name = w.get(1).copied().unwrap_or("");
                let ty = w.get(2).copied().unwrap_or("float").to_string();
                let comps: usize = w.get(3).and_then(|x| x.parse().ok()).unwrap_or(1);
                let lut = c.line().unwrap_or_default();
                if !lut.to_ascii_uppercase().starts_with("LOOKUP_TABLE") {
                    return Err(c.syntax(format!("SCALARS {name}: expected LOOKUP_TABLE")));
                }
                let v = c.values(n.saturating_mul(comps), &ty, &format!("SCALARS {name}"))?;
                if name == "group" && comps == 1 {
                    group = Some(v.iter().map(|&x| x as i64).collect());
                }
            }
            "VECTORS" | "NORMALS" => {
                let ty = w.get(2).copied().unwrap_or("float").to_string();
                c.values(n.saturating_mul(3), &ty, w[0])?;
            }
            "FIELD" => {
                let k: usize = w.get(2).and_then(|x| x.parse().ok()).unwrap_or(0);
                for _ in 0..k {
                    let Some(h) = c.line() else { break };
                    let hw: Vec<&str> = h.split_whitespace().collect();
                    if hw
                        .first()
                        .is_some_and(|x| x.eq_ignore_ascii_case("METADATA"))
                    {
                        continue;
                    }
                    let comps: usize = hw.get(1).and_then(|x| x.parse().ok()).unwrap_or(1);
                    let tuples: usize = hw.get(2).and_then(|x| x.parse().ok()).unwrap_or(0);
                    let ty = hw.get(3).copied().unwrap_or("float").to_string();
                    let v = c.values(
                        comps.saturating_mul(tuples),
                        &ty,
                        &format!("FIELD array {}", hw[0]),
                    )?;
                    if hw[0] == "group" && comps == 1 && tuples == n {
                        group = Some(v.iter().map(|&x| x as i64).collect());
                    }
                }
            }
            "METADATA" => c.skip_block(),
            _ => {
                c.pos = save;
                break;
            }
        }
    }
    Ok(group)
}

// ---------------------------------------------------------------- XML

#[derive(Debug)]
enum Tag {
    Open(String, BTreeMap<String, String>, bool),
    Close(String),
    Text(String),
}

/// The tags and text of an XML document (declarations and comments left
/// out). Enough for VTK's files; not a general XML parser.
fn tags(text: &str) -> Result<Vec<Tag>, String> {
    let mut out = Vec::new();
    let mut rest = text;
    while !rest.is_empty() {
        let Some(lt) = rest.find('<') else {
            if !rest.trim().is_empty() {
                out.push(Tag::Text(rest.to_string()));
            }
            break;
        };
        if lt > 0 {
            let t = &rest[..lt];
            if !t.trim().is_empty() {
                out.push(Tag::Text(t.to_string()));
            }
        }
        rest = &rest[lt..];
        let skip_to = |r: &str, end: &str| r.find(end).map(|i| i + end.len());
        if rest.starts_with("<?") {
            rest = &rest[skip_to(rest, "?>").ok_or("an unclosed `<?`")?..];
            continue;
        }
        if rest.starts_with("<!--") {
            rest = &rest[skip_to(rest, "-->").ok_or("an unclosed comment")?..];
            continue;
        }
        let gt = rest.find('>').ok_or("an unclosed tag")?;
        let inner = &rest[1..gt];
        rest = &rest[gt + 1..];
        if let Some(name) = inner.strip_prefix('/') {
            out.push(Tag::Close(name.trim().to_string()));
            continue;
        }
        let (inner, empty) = match inner.strip_suffix('/') {
            Some(i) => (i, true),
            None => (inner, false),
        };
        let inner = inner.trim();
        let name_end = inner
            .find(|c: char| c.is_whitespace())
            .unwrap_or(inner.len());
        let name = inner[..name_end].to_string();
        let mut attrs = BTreeMap::new();
        let mut a = inner[name_end..].trim_start();
        while !a.is_empty() {
            let eq = a
                .find('=')
                .ok_or_else(|| format!("attribute without a value in <{name}>"))?;
            let key = a[..eq].trim().to_string();
            let after = a[eq + 1..].trim_start();
            let quote = after.chars().next().ok_or("an attribute without a value")?;
            if quote != '"' && quote != '\'' {
                return Err(format!("attribute `{key}` of <{name}> is not quoted"));
            }
            let close = after[1..]
                .find(quote)
                .ok_or_else(|| format!("attribute `{key}` of <{name}> is not closed"))?;
            attrs.insert(key, after[1..1 + close].to_string());
            a = after[close + 2..].trim_start();
        }
        out.push(Tag::Open(name, attrs, empty));
    }
    Ok(out)
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Header {
    U32,
    U64,
}

impl Header {
    fn size(self) -> usize {
        match self {
            Header::U32 => 4,
            Header::U64 => 8,
        }
    }
}

struct Encoding {
    little: bool,
    header: Header,
    zlib: bool,
}

fn xml_err(msg: impl Into<String>) -> ReadError {
    ReadError::Format {
        format: XML,
        msg: msg.into(),
    }
}

fn word(b: &[u8], little: bool) -> u64 {
    let mut a = [0u8; 8];
    if little {
        a[..b.len()].copy_from_slice(b);
        u64::from_le_bytes(a)
    } else {
        a[8 - b.len()..].copy_from_slice(b);
        u64::from_be_bytes(a)
    }
}

/// One binary block (header, then data) from `bytes`; returns the data and
/// how many bytes the block took.
fn block(bytes: &[u8], enc: &Encoding, what: &str) -> Result<(Vec<u8>, usize), ReadError> {
    let w = enc.header.size();
    let short = || xml_err(format!("{what}: the binary data ends inside its block"));
    let get = |i: usize| -> Result<u64, ReadError> {
        bytes
            .get(i * w..(i + 1) * w)
            .map(|b| word(b, enc.little))
            .ok_or_else(short)
    };
    if !enc.zlib {
        let n = get(0)? as usize;
        let data = bytes.get(w..w.saturating_add(n)).ok_or_else(short)?;
        return Ok((data.to_vec(), w + n));
    }
    let nb = get(0)? as usize;
    let bs = get(1)? as usize;
    let last = get(2)? as usize;
    if nb > bytes.len() / w {
        return Err(xml_err(format!(
            "{what}: a compressed header of {nb} blocks does not fit"
        )));
    }
    let sizes: Vec<usize> = (0..nb)
        .map(|i| get(3 + i).map(|x| x as usize))
        .collect::<Result<_, _>>()?;
    let mut pos = (3 + nb) * w;
    let mut out = Vec::with_capacity(bs.saturating_mul(nb).min(1 << 30));
    for (i, &cs) in sizes.iter().enumerate() {
        let chunk = bytes.get(pos..pos.saturating_add(cs)).ok_or_else(short)?;
        let expect = if i + 1 == nb && last > 0 { last } else { bs };
        // at most one byte more than the header promises: a block that
        // inflates further is damaged, and is not inflated to the end
        let mut d = std::io::Read::take(flate2::read::ZlibDecoder::new(chunk), expect as u64 + 1);
        let mut buf = Vec::with_capacity(expect.min(1 << 28));
        std::io::Read::read_to_end(&mut d, &mut buf)
            .map_err(|e| xml_err(format!("{what}: block {i} does not inflate: {e}")))?;
        if buf.len() != expect {
            return Err(xml_err(format!(
                "{what}: block {i} inflates to {} bytes, its header says {expect}",
                buf.len()
            )));
        }
        out.extend_from_slice(&buf);
        pos += cs;
    }
    Ok((out, pos))
}

fn b64(text: &[u8]) -> Option<Vec<u8>> {
    base64::decode(text).ok()
}

fn scalar_size(ty: &str) -> Option<usize> {
    Some(match ty {
        "Int8" | "UInt8" => 1,
        "Int16" | "UInt16" => 2,
        "Int32" | "UInt32" | "Float32" => 4,
        "Int64" | "UInt64" | "Float64" => 8,
        _ => return None,
    })
}

fn scalars(bytes: &[u8], ty: &str, little: bool, what: &str) -> Result<Vec<f64>, ReadError> {
    let size = scalar_size(ty).ok_or_else(|| xml_err(format!("{what}: unknown type `{ty}`")))?;
    let le = |c: &[u8]| -> [u8; 8] {
        let mut a = [0u8; 8];
        if little {
            a[..c.len()].copy_from_slice(c);
        } else {
            for (i, b) in c.iter().rev().enumerate() {
                a[i] = *b;
            }
        }
        a
    };
    Ok(bytes
        .chunks_exact(size)
        .map(|c| {
            let a = le(c);
            match ty {
                "Float32" => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
                "Float64" => f64::from_le_bytes(a),
                "Int8" => a[0] as i8 as f64,
                "UInt8" => a[0] as f64,
                "Int16" => i16::from_le_bytes([a[0], a[1]]) as f64,
                "UInt16" => u16::from_le_bytes([a[0], a[1]]) as f64,
                "Int32" => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
                "UInt32" => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
                "Int64" => i64::from_le_bytes(a) as f64,
                _ => u64::from_le_bytes(a) as f64,
            }
        })
        .collect())
}

#[derive(Default)]
struct ArrayRef {
    attrs: BTreeMap<String, String>,
    text: String,
}

#[derive(Default)]
struct PieceRefs {
    counts: BTreeMap<String, String>,
    /// (section, array name) → array
    arrays: Vec<(String, ArrayRef)>,
}

/// An XML PolyData file (`.vtp`), in any data mode and compression.
pub fn read_vtp(bytes: &[u8]) -> Result<Surface, ReadError> {
    let (markup, appended, appended_b64) = split_appended(bytes)?;
    let text = String::from_utf8_lossy(&markup);
    let (kind, enc, pieces) = read_markup(&text)?;
    check_polydata(kind.as_deref())?;
    let dec = Decoder {
        enc,
        appended,
        appended_b64,
    };
    let raw = pieces
        .iter()
        .enumerate()
        .map(|(k, p)| read_piece(k, p, &dec))
        .collect::<Result<Vec<_>, _>>()?;
    if raw.is_empty() {
        return Err(xml_err("the file has no <Piece>"));
    }
    assemble(raw, XML)
}

/// Appended data is raw bytes after `<AppendedData …>_`: the markup
/// without it (closed again), the appended bytes, and whether they are
/// base64.
fn split_appended(bytes: &[u8]) -> Result<(Vec<u8>, &[u8], bool), ReadError> {
    Ok(match find(bytes, b"<AppendedData") {
        Some(at) => {
            let tag_end = bytes[at..]
                .iter()
                .position(|&b| b == b'>')
                .map(|i| at + i)
                .ok_or_else(|| xml_err("the <AppendedData> tag is not closed"))?;
            let head = String::from_utf8_lossy(&bytes[at..tag_end]).to_string();
            let underscore = bytes[tag_end..]
                .iter()
                .position(|&b| b == b'_')
                .map(|i| tag_end + i + 1)
                .ok_or_else(|| xml_err("<AppendedData> has no `_` before its data"))?;
            let end = rfind(bytes, b"</AppendedData>")
                .filter(|&e| e >= underscore)
                .unwrap_or(bytes.len());
            let mut markup = bytes[..at].to_vec();
            markup.extend_from_slice(b"</VTKFile>");
            (markup, &bytes[underscore..end], head.contains("base64"))
        }
        None => (bytes.to_vec(), &bytes[..0], false),
    })
}

/// The file's type (`VTKFile type=`), its encoding and its pieces' arrays.
fn read_markup(text: &str) -> Result<(Option<String>, Encoding, Vec<PieceRefs>), ReadError> {
    let tags = tags(text).map_err(|e| xml_err(format!("the XML is malformed: {e}")))?;
    let mut enc = Encoding {
        little: true,
        header: Header::U32,
        zlib: false,
    };
    let mut kind = None;
    let mut pieces: Vec<PieceRefs> = Vec::new();
    let mut stack: Vec<String> = Vec::new();
    let mut current: Option<ArrayRef> = None;
    for t in tags {
        match t {
            Tag::Open(name, attrs, empty) => {
                match name.as_str() {
                    "VTKFile" => {
                        kind = attrs.get("type").cloned();
                        enc.little = attrs.get("byte_order").is_none_or(|b| b != "BigEndian");
                        enc.header = match attrs.get("header_type").map(String::as_str) {
                            Some("UInt64") => Header::U64,
                            _ => Header::U32,
                        };
                        match attrs.get("compressor").map(String::as_str) {
                        None | Some("") => {}
                        Some("vtkZLibDataCompressor") => enc.zlib = true,
                        Some(other) => {
                            return Err(xml_err(format!(
                                "data compressed with `{other}` is not supported; save it with zlib or no compression (ParaView: Save Data → Compressor)"
                            )))
                        }
                    }
                    }
                    "Piece" => pieces.push(PieceRefs {
                        counts: attrs.clone(),
                        arrays: vec![],
                    }),
                    "DataArray" => {
                        current = Some(ArrayRef {
                            attrs: attrs.clone(),
                            text: String::new(),
                        })
                    }
                    _ => {}
                }
                if name == "DataArray" && empty {
                    if let (Some(a), Some(p)) = (current.take(), pieces.last_mut()) {
                        p.arrays
                            .push((stack.last().cloned().unwrap_or_default(), a));
                    }
                } else if !empty {
                    stack.push(name);
                }
            }
            Tag::Close(name) => {
                if stack.last() == Some(&name) {
                    stack.pop();
                }
                if name == "DataArray" {
                    if let (Some(a), Some(p)) = (current.take(), pieces.last_mut()) {
                        p.arrays
                            .push((stack.last().cloned().unwrap_or_default(), a));
                    }
                }
            }
            Tag::Text(s) => {
                // the array's own text, not that of elements inside it
                // (VTK 9 puts <InformationKey> ranges there)
                if let (Some(a), Some("DataArray")) =
                    (&mut current, stack.last().map(String::as_str))
                {
                    a.text.push_str(&s);
                }
            }
        }
    }
    Ok((kind, enc, pieces))
}

/// PolyData, or an error that says what the file holds instead.
fn check_polydata(kind: Option<&str>) -> Result<(), ReadError> {
    match kind {
        Some("PolyData") => {}
        Some(other) => {
            let what = match other {
                "UnstructuredGrid" => "an unstructured grid (volume mesh)",
                "ImageData" => "image data (segment it and export a surface)",
                "StructuredGrid" => "a structured grid",
                "RectilinearGrid" => "a rectilinear grid",
                _ => "not PolyData",
            };
            return Err(ReadError::NotSurface(format!(
                "this {XML} file holds {what}, not a PolyData surface"
            )));
        }
        None => return Err(xml_err("no <VTKFile type=…> element")),
    }
    Ok(())
}

/// Reads a `DataArray`'s numbers in whichever mode it is stored.
struct Decoder<'a> {
    enc: Encoding,
    appended: &'a [u8],
    appended_b64: bool,
}

impl Decoder<'_> {
    fn decode(&self, a: &ArrayRef, what: &str) -> Result<Vec<f64>, ReadError> {
        let (enc, appended, appended_b64) = (&self.enc, self.appended, self.appended_b64);
        let ty = a.attrs.get("type").map(String::as_str).unwrap_or("Float32");
        match a.attrs.get("format").map(String::as_str).unwrap_or("ascii") {
            "ascii" => a
                .text
                .split_whitespace()
                .enumerate()
                .map(|(i, t)| {
                    t.parse::<f64>()
                        .map_err(|_| xml_err(format!("{what}: value {i} `{t}` is not a number")))
                })
                .collect(),
            "binary" => scalars(
                &block_b64(a.text.as_bytes(), &enc, what)?,
                ty,
                enc.little,
                what,
            ),
            "appended" => {
                let off: usize = a
                    .attrs
                    .get("offset")
                    .and_then(|o| o.trim().parse().ok())
                    .ok_or_else(|| xml_err(format!("{what}: appended data without an offset")))?;
                let rest = appended.get(off..).ok_or_else(|| {
                    xml_err(format!("{what}: offset {off} is past the appended data"))
                })?;
                let data = if appended_b64 {
                    block_b64(rest, &enc, what)?
                } else {
                    block(rest, &enc, what)?.0
                };
                scalars(&data, ty, enc.little, what)
            }
            other => Err(xml_err(format!("{what}: unknown format `{other}`"))),
        }
    }
}

/// Piece `k`: its points, polygons and strips, and its `group` cell data.
fn read_piece(k: usize, p: &PieceRefs, dec: &Decoder) -> Result<RawPiece, ReadError> {
    let decode = |a: &ArrayRef, what: &str| dec.decode(a, what);
    let find_arr = |section: &str, name: Option<&str>| {
        p.arrays
            .iter()
            .find(|(s, a)| {
                s == section
                    && name.is_none_or(|n| a.attrs.get("Name").map(String::as_str) == Some(n))
            })
            .map(|(_, a)| a)
    };
    let count = |key: &str| {
        p.counts
            .get(key)
            .and_then(|v| v.trim().parse::<usize>().ok())
            .unwrap_or(0)
    };
    let pts = find_arr("Points", None)
        .ok_or_else(|| xml_err(format!("piece {k} has no <Points> array")))?;
    let coords = decode(pts, "Points")?;
    if coords.len() != 3 * count("NumberOfPoints") {
        return Err(xml_err(format!(
            "piece {k} declares {} points but its <Points> array holds {} numbers",
            count("NumberOfPoints"),
            coords.len()
        )));
    }
    let cells = |section: &str| -> Result<Option<Cells>, ReadError> {
        let (Some(c), Some(o)) = (
            find_arr(section, Some("connectivity")),
            find_arr(section, Some("offsets")),
        ) else {
            return Ok(None);
        };
        let conn = indices(
            decode(c, &format!("{section} connectivity"))?,
            "connectivity",
            XML,
        )?;
        let off = indices(decode(o, &format!("{section} offsets"))?, "offsets", XML)?;
        Cells::from_offsets(off, conn, XML).map(Some)
    };
    let polys = cells("Polys")?;
    let strips = cells("Strips")?;
    let group = find_arr("CellData", Some("group"))
        .map(|a| decode(a, "CellData group"))
        .transpose()?
        .map(|v| v.into_iter().map(|x| x as i64).collect());
    Ok(RawPiece {
        coords,
        polys,
        strips,
        has_verts: count("NumberOfVerts") > 0,
        has_lines: count("NumberOfLines") > 0,
        group,
    })
}

/// A base64 block (inline, or appended and running into the next array's
/// data). VTK encodes an appended array's header and data as one base64
/// stream and an inline array's as two (each padded); both are tried. The
/// header is decoded first, then exactly the data it announces.
fn block_b64(text: &[u8], enc: &Encoding, what: &str) -> Result<Vec<u8>, ReadError> {
    let clean: Vec<u8> = text
        .iter()
        .copied()
        .filter(|b| !b.is_ascii_whitespace())
        .collect();
    let w = enc.header.size();
    let chars = |bytes: usize| bytes.div_ceil(3).saturating_mul(4);
    let bad = || xml_err(format!("{what}: the base64 data does not decode"));
    // the first 3 words (or 1) decode the same in either encoding
    let lead = if enc.zlib { 3 * w } else { w };
    let first = b64(clean.get(..chars(lead)).ok_or_else(bad)?).ok_or_else(bad)?;
    if first.len() < lead {
        return Err(bad());
    }
    let head_bytes = if enc.zlib {
        (3 + word(&first[..w], enc.little) as usize).saturating_mul(w)
    } else {
        w
    };
    let split = chars(head_bytes);
    let head = b64(clean.get(..split).ok_or_else(bad)?).ok_or_else(bad)?;
    if head.len() < head_bytes {
        return Err(bad());
    }
    let data_len: usize = if enc.zlib {
        (0..head_bytes / w - 3)
            .map(|i| word(&head[(3 + i) * w..(4 + i) * w], enc.little) as usize)
            .fold(0usize, usize::saturating_add)
    } else {
        word(&head[..w], enc.little) as usize
    };
    let total = head_bytes.saturating_add(data_len);
    // one stream: header and data together (appended arrays)
    if let Some(mut all) = clean.get(..chars(total)).and_then(b64) {
        all.truncate(total);
        if let Ok((d, _)) = block(&all, enc, what) {
            return Ok(d);
        }
    }
    // two streams, each padded (inline arrays)
    let data = clean
        .get(split..split.saturating_add(chars(data_len)))
        .and_then(b64)
        .ok_or_else(bad)?;
    let mut all = head[..head_bytes].to_vec();
    all.extend_from_slice(&data[..data_len.min(data.len())]);
    block(&all, enc, what).map(|(d, _)| d)
}

fn rfind(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).rposition(|w| w == needle)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> Vec<u8> {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/data/vtk9")
            .join(name);
        std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    }

    fn read(bytes: &[u8], fmt: Fmt) -> Result<Surface, ReadError> {
        match fmt {
            Fmt::Xml => crate::io::vtk::read_xml(bytes),
            Fmt::Legacy => crate::io::vtk::read_legacy(bytes),
        }
    }

    #[derive(Clone, Copy)]
    enum Fmt {
        Legacy,
        Xml,
    }

    fn fmt_of(name: &str) -> Fmt {
        if name.ends_with(".vtp") {
            Fmt::Xml
        } else {
            Fmt::Legacy
        }
    }

    const ALL: [&str; 7] = [
        "tube_legacy51_ascii.vtk",
        "tube_legacy51_binary.vtk",
        "tube_legacy42_binary.vtk",
        "tube_ascii.vtp",
        "tube_zlib.vtp",
        "tube_zlib_inline.vtp",
        "tube_appended_b64_uint64.vtp",
    ];

    #[test]
    fn every_layout_vtk9_writes_reads_as_the_same_tube() {
        // the fixtures are one open tube, radius 1, length 6, 16 × 12 quads
        // split in two (written by VTK 9: tests/data/vtk9/generate.py)
        let reference = read(&fixture(ALL[0]), Fmt::Legacy).unwrap();
        assert_eq!(reference.vertices.len(), 16 * 13);
        assert_eq!(reference.triangles.len(), 16 * 12 * 2);
        for v in &reference.vertices {
            let r = (v.y * v.y + v.z * v.z).sqrt();
            assert!(
                (r - 1.0).abs() < 1e-9 && v.x >= -1e-12 && v.x <= 6.0 + 1e-12,
                "{v}"
            );
        }
        for name in ALL {
            let fmt = fmt_of(name);
            let s = read(&fixture(name), fmt).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(s.triangles, reference.triangles, "{name}");
            for (a, b) in s.vertices.iter().zip(&reference.vertices) {
                assert!((a - b).norm() < 1e-9, "{name}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn damaged_vtk9_files_are_errors_not_panics() {
        for name in ALL {
            let bytes = fixture(name);
            let fmt = fmt_of(name);
            // cut anywhere: always an error, never a panic or a wrong surface
            for frac in [0.2, 0.5, 0.9, 0.99] {
                let cut = &bytes[..(bytes.len() as f64 * frac) as usize];
                assert!(read(cut, fmt).is_err(), "{name} cut at {frac}");
            }
            // a flipped byte in the data: an error or a surface, never a panic
            let mut flipped = bytes.clone();
            let i = bytes.len() * 2 / 3;
            flipped[i] ^= 0x5a;
            let _ = read(&flipped, fmt);
        }
        let text = String::from_utf8(fixture("tube_ascii.vtp")).unwrap();
        let bad = text.replacen("0.9238795325112867", "0.92x", 1);
        let e = read(bad.as_bytes(), Fmt::Xml).unwrap_err().to_string();
        assert!(e.contains("`0.92x` is not a number"), "{e}");
        let grid = text.replace("type=\"PolyData\"", "type=\"UnstructuredGrid\"");
        let e = read(grid.as_bytes(), Fmt::Xml).unwrap_err().to_string();
        assert!(e.contains("unstructured grid"), "{e}");
    }
}
