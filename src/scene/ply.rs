//! PLY (Stanford polygon file) loading and writing: ASCII, binary little endian and binary big
//! endian. A small parser of our own rather than a crate, so that every error names the file and
//! the header line or the element record (and, in ASCII, the line) at fault, and so that no input
//! can make it panic or allocate by a count the file does not back with data.
//!
//! What is read: the `x`, `y`, `z` properties of the `vertex` element (any scalar type; doubles and
//! integers are rounded to f32) and the `vertex_indices` (or `vertex_index`) list of the `face`
//! element, fan-triangulated (`v0, v_i, v_i+1`). Faces of fewer than three vertices and records of
//! every other element (`edge`, `material`, ...) are skipped and counted
//! ([`super::LoadStats::ignored_primitives`], [`super::LoadStats::ignored_elements`]); other vertex
//! properties (normals, colours) are parsed for validity and ignored. Strict where the format is
//! loose: a record must fill exactly one ASCII line, and data after the last element is an error,
//! since both mean the header's counts do not describe the file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Instant;

use glam::Vec3;

use super::{Mesh, SceneError};
use crate::geom::Triangle;

/// How a PLY file's data is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyEncoding {
    /// `format ascii 1.0`: one record per line, decimal values.
    Ascii,
    /// `format binary_little_endian 1.0`.
    BinaryLittleEndian,
    /// `format binary_big_endian 1.0`.
    BinaryBigEndian,
}

/// A PLY scalar type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// Inclusive range of an integer type.
    fn range(self) -> (i64, i64) {
        match self {
            Scalar::I8 => (i8::MIN as i64, i8::MAX as i64),
            Scalar::U8 => (0, u8::MAX as i64),
            Scalar::I16 => (i16::MIN as i64, i16::MAX as i64),
            Scalar::U16 => (0, u16::MAX as i64),
            Scalar::I32 => (i32::MIN as i64, i32::MAX as i64),
            Scalar::U32 => (0, u32::MAX as i64),
            Scalar::F32 | Scalar::F64 => (i64::MIN, i64::MAX),
        }
    }
}

/// One value as read. `F32` keeps a float property's own rounding (parsing its decimal through
/// f64 first could round twice).
#[derive(Clone, Copy, Debug)]
enum Value {
    Int(i64),
    F32(f32),
    F64(f64),
}

impl Value {
    fn to_f32(self) -> f32 {
        match self {
            Value::Int(i) => i as f32,
            Value::F32(x) => x,
            Value::F64(x) => x as f32,
        }
    }
}

#[derive(Clone, Debug)]
enum Property {
    Scalar {
        name: String,
        ty: Scalar,
    },
    List {
        name: String,
        count: Scalar,
        item: Scalar,
    },
}

impl Property {
    fn name(&self) -> &str {
        match self {
            Property::Scalar { name, .. } | Property::List { name, .. } => name,
        }
    }
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: u64,
    properties: Vec<Property>,
}

/// What the header says.
struct Header {
    encoding: PlyEncoding,
    elements: Vec<Element>,
    /// Byte offset of the data.
    data_start: usize,
    /// Lines in the header (ASCII data line numbers continue from here).
    lines: usize,
}

/// Where each position coordinate and the face list live in their elements.
struct Roles {
    vertex: Option<(usize, [usize; 3])>,
    face: Option<(usize, usize)>,
}

fn malformed(path: &Path, line: usize, message: String) -> SceneError {
    SceneError::Malformed {
        path: path.to_path_buf(),
        line,
        message,
    }
}

fn invalid(path: &Path, at: String, message: String) -> SceneError {
    SceneError::Invalid {
        path: path.to_path_buf(),
        at,
        message,
    }
}

/// A header line as text for messages: at most 60 characters, control characters escaped.
fn shown(text: &str) -> String {
    let mut s: String = text.chars().take(60).collect();
    if s.len() < text.len() {
        s.push('…');
    }
    s.escape_debug().to_string()
}

fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header, SceneError> {
    let mut at = 0usize;
    let mut line_no = 0usize;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        if at >= bytes.len() {
            return Err(malformed(
                path,
                line_no.max(1),
                "the header has no `end_header` line".into(),
            ));
        }
        let end = bytes[at..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |p| at + p);
        let raw = &bytes[at..end];
        at = (end + 1).min(bytes.len());
        line_no += 1;
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        let Ok(text) = std::str::from_utf8(raw) else {
            return Err(malformed(
                path,
                line_no,
                "header line is not text (UTF-8)".into(),
            ));
        };
        let mut words = text.split_whitespace();
        let keyword = words.next();
        if line_no == 1 {
            if text.trim_end() != "ply" {
                return Err(malformed(
                    path,
                    1,
                    format!("`{}` is not the PLY magic line `ply`", shown(text)),
                ));
            }
            continue;
        }
        match keyword {
            Some("format") => {
                let (Some(kind), Some(version), None) = (words.next(), words.next(), words.next())
                else {
                    return Err(malformed(
                        path,
                        line_no,
                        "expected `format ascii|binary_little_endian|binary_big_endian 1.0`".into(),
                    ));
                };
                if encoding.is_some() {
                    return Err(malformed(path, line_no, "second `format` line".into()));
                }
                encoding = Some(match kind {
                    "ascii" => PlyEncoding::Ascii,
                    "binary_little_endian" => PlyEncoding::BinaryLittleEndian,
                    "binary_big_endian" => PlyEncoding::BinaryBigEndian,
                    other => {
                        return Err(malformed(
                            path,
                            line_no,
                            format!("unknown format `{}`", shown(other)),
                        ))
                    }
                });
                if version != "1.0" {
                    return Err(malformed(
                        path,
                        line_no,
                        format!("format version `{}` is not 1.0", shown(version)),
                    ));
                }
            }
            Some("comment") | Some("obj_info") | None => {}
            Some("element") => {
                let (Some(name), Some(count), None) = (words.next(), words.next(), words.next())
                else {
                    return Err(malformed(
                        path,
                        line_no,
                        "expected `element NAME COUNT`".into(),
                    ));
                };
                let Ok(count) = count.parse::<u64>() else {
                    return Err(malformed(
                        path,
                        line_no,
                        format!("element count `{}` is not a whole number", shown(count)),
                    ));
                };
                if elements.iter().any(|e| e.name == name) {
                    return Err(malformed(
                        path,
                        line_no,
                        format!("second element `{}`", shown(name)),
                    ));
                }
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            Some("property") => {
                let Some(element) = elements.last_mut() else {
                    return Err(malformed(
                        path,
                        line_no,
                        "`property` before any `element`".into(),
                    ));
                };
                let words: Vec<&str> = words.collect();
                let ty = |w: &str| {
                    Scalar::parse(w).ok_or_else(|| {
                        malformed(
                            path,
                            line_no,
                            format!("unknown property type `{}`", shown(w)),
                        )
                    })
                };
                let property = match words.as_slice() {
                    ["list", count, item, name] => {
                        let count = ty(count)?;
                        if !count.is_integer() {
                            return Err(malformed(
                                path,
                                line_no,
                                format!("list count type of `{}` is not an integer type", shown(name)),
                            ));
                        }
                        Property::List {
                            name: name.to_string(),
                            count,
                            item: ty(item)?,
                        }
                    }
                    [t, name] if *t != "list" => Property::Scalar {
                        name: name.to_string(),
                        ty: ty(t)?,
                    },
                    _ => {
                        return Err(malformed(
                            path,
                            line_no,
                            "expected `property TYPE NAME` or `property list COUNT_TYPE ITEM_TYPE NAME`"
                                .into(),
                        ))
                    }
                };
                if element
                    .properties
                    .iter()
                    .any(|p| p.name() == property.name())
                {
                    return Err(malformed(
                        path,
                        line_no,
                        format!(
                            "second property `{}` in element `{}`",
                            shown(property.name()),
                            shown(&element.name)
                        ),
                    ));
                }
                element.properties.push(property);
            }
            Some("end_header") => {
                let Some(encoding) = encoding else {
                    return Err(malformed(
                        path,
                        line_no,
                        "no `format` line before `end_header`".into(),
                    ));
                };
                return Ok(Header {
                    encoding,
                    elements,
                    data_start: at,
                    lines: line_no,
                });
            }
            Some(other) => {
                return Err(malformed(
                    path,
                    line_no,
                    format!("unknown header keyword `{}`", shown(other)),
                ))
            }
        }
    }
}

/// Find the vertex coordinates and the face list; check their types.
fn roles(path: &Path, elements: &[Element]) -> Result<Roles, SceneError> {
    let mut roles = Roles {
        vertex: None,
        face: None,
    };
    for (e, element) in elements.iter().enumerate() {
        let find = |name: &str| element.properties.iter().position(|p| p.name() == name);
        match element.name.as_str() {
            "vertex" => {
                let mut xyz = [0; 3];
                for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
                    let Some(p) = find(axis) else {
                        return Err(invalid(
                            path,
                            "header".into(),
                            format!("element `vertex` has no property `{axis}`"),
                        ));
                    };
                    if matches!(element.properties[p], Property::List { .. }) {
                        return Err(invalid(
                            path,
                            "header".into(),
                            format!("vertex property `{axis}` is a list, not a number"),
                        ));
                    }
                    xyz[k] = p;
                }
                roles.vertex = Some((e, xyz));
            }
            "face" => {
                let Some(p) = find("vertex_indices").or_else(|| find("vertex_index")) else {
                    return Err(invalid(
                        path,
                        "header".into(),
                        "element `face` has no list property `vertex_indices` (or `vertex_index`)"
                            .into(),
                    ));
                };
                match element.properties[p] {
                    Property::List { item, .. } if item.is_integer() => {}
                    _ => {
                        return Err(invalid(
                            path,
                            "header".into(),
                            format!(
                                "face property `{}` is not a list of integers",
                                element.properties[p].name()
                            ),
                        ))
                    }
                }
                roles.face = Some((e, p));
            }
            _ => {}
        }
    }
    Ok(roles)
}

/// Reads values of one record in either encoding.
trait Source {
    /// The next value of type `ty`; `what` names it for messages.
    fn value(&mut self, ty: Scalar, what: &dyn Fn() -> String) -> Result<Value, SceneError>;
    /// Called after a record's last value (ASCII: the line must be used up).
    fn end_record(&mut self, what: &dyn Fn() -> String) -> Result<(), SceneError>;
    /// Called before a record.
    fn start_record(&mut self, what: &dyn Fn() -> String) -> Result<(), SceneError>;
    /// Called after the last element: nothing may follow.
    fn finish(&mut self) -> Result<(), SceneError>;
    /// The last value as the file writes it, where it is text (ASCII), for messages.
    fn written(&self) -> Option<&str> {
        None
    }
}

struct Binary<'a> {
    path: &'a Path,
    /// The data (after the header).
    bytes: &'a [u8],
    /// Where the data starts in the file (the header's length), for messages.
    offset: usize,
    /// The next byte of `bytes`.
    at: usize,
    big_endian: bool,
}

impl Binary<'_> {
    /// Byte `at` of the data as messages name it: its place in the file, then in the data.
    fn byte(&self, at: usize) -> String {
        format!("byte {} (data byte {at})", self.offset + at)
    }
}

impl Source for Binary<'_> {
    fn value(&mut self, ty: Scalar, what: &dyn Fn() -> String) -> Result<Value, SceneError> {
        let n = ty.size();
        let Some(b) = self.bytes.get(self.at..self.at + n) else {
            return Err(invalid(
                self.path,
                what(),
                format!(
                    "the file ends at {} inside this record: the header's element counts need more data",
                    self.byte(self.bytes.len())
                ),
            ));
        };
        self.at += n;
        let mut w = [0u8; 8];
        w[..n].copy_from_slice(b);
        if self.big_endian {
            w[..n].reverse();
        }
        Ok(match ty {
            Scalar::I8 => Value::Int(w[0] as i8 as i64),
            Scalar::U8 => Value::Int(w[0] as i64),
            Scalar::I16 => Value::Int(i16::from_le_bytes([w[0], w[1]]) as i64),
            Scalar::U16 => Value::Int(u16::from_le_bytes([w[0], w[1]]) as i64),
            Scalar::I32 => Value::Int(i32::from_le_bytes([w[0], w[1], w[2], w[3]]) as i64),
            Scalar::U32 => Value::Int(u32::from_le_bytes([w[0], w[1], w[2], w[3]]) as i64),
            Scalar::F32 => Value::F32(f32::from_le_bytes([w[0], w[1], w[2], w[3]])),
            Scalar::F64 => Value::F64(f64::from_le_bytes(w)),
        })
    }

    fn end_record(&mut self, _: &dyn Fn() -> String) -> Result<(), SceneError> {
        Ok(())
    }

    fn start_record(&mut self, _: &dyn Fn() -> String) -> Result<(), SceneError> {
        Ok(())
    }

    fn finish(&mut self) -> Result<(), SceneError> {
        let left = self.bytes.len() - self.at;
        if left > 0 {
            return Err(invalid(
                self.path,
                "data".into(),
                format!(
                    "{left} bytes after the last element, from {}: the header's element counts do not describe the file",
                    self.byte(self.at)
                ),
            ));
        }
        Ok(())
    }
}

struct Ascii<'a> {
    path: &'a Path,
    text: &'a [u8],
    at: usize,
    line: usize,
    words: Vec<&'a str>,
    next_word: usize,
}

impl<'a> Ascii<'a> {
    /// The next line that is not blank, split into words; `None` at the end.
    fn next_line(&mut self) -> Result<Option<Vec<&'a str>>, SceneError> {
        while self.at < self.text.len() {
            let end = self.text[self.at..]
                .iter()
                .position(|&b| b == b'\n')
                .map_or(self.text.len(), |p| self.at + p);
            let raw = &self.text[self.at..end];
            self.at = (end + 1).min(self.text.len());
            self.line += 1;
            let Ok(s) = std::str::from_utf8(raw) else {
                return Err(malformed(
                    self.path,
                    self.line,
                    "line is not text (UTF-8)".into(),
                ));
            };
            let words: Vec<&str> = s.split_whitespace().collect();
            if !words.is_empty() {
                return Ok(Some(words));
            }
        }
        Ok(None)
    }
}

impl Source for Ascii<'_> {
    fn start_record(&mut self, what: &dyn Fn() -> String) -> Result<(), SceneError> {
        match self.next_line()? {
            Some(words) => {
                self.words = words;
                self.next_word = 0;
                Ok(())
            }
            None => Err(invalid(
                self.path,
                what(),
                format!(
                    "the file ends after line {}: the header's element counts need more records",
                    self.line
                ),
            )),
        }
    }

    fn value(&mut self, ty: Scalar, what: &dyn Fn() -> String) -> Result<Value, SceneError> {
        let Some(&word) = self.words.get(self.next_word) else {
            return Err(malformed(
                self.path,
                self.line,
                format!("{}: the line ends before the record does", what()),
            ));
        };
        self.next_word += 1;
        let bad = |kind: &str| {
            malformed(
                self.path,
                self.line,
                format!("{}: `{}` is not {kind}", what(), shown(word)),
            )
        };
        Ok(match ty {
            Scalar::F32 => Value::F32(word.parse().map_err(|_| bad("a number"))?),
            Scalar::F64 => Value::F64(word.parse().map_err(|_| bad("a number"))?),
            _ => {
                let i: i64 = word.parse().map_err(|_| bad("an integer"))?;
                let (lo, hi) = ty.range();
                if i < lo || i > hi {
                    return Err(bad(&format!("in the range {lo}..={hi} of its type")));
                }
                Value::Int(i)
            }
        })
    }

    fn end_record(&mut self, what: &dyn Fn() -> String) -> Result<(), SceneError> {
        let extra = self.words.len() - self.next_word;
        if extra > 0 {
            return Err(malformed(
                self.path,
                self.line,
                format!("{}: {extra} value(s) after the end of the record", what()),
            ));
        }
        Ok(())
    }

    fn written(&self) -> Option<&str> {
        self.next_word
            .checked_sub(1)
            .and_then(|i| self.words.get(i))
            .copied()
    }

    fn finish(&mut self) -> Result<(), SceneError> {
        if self.next_line()?.is_some() {
            return Err(malformed(
                self.path,
                self.line,
                "data after the last element: the header's element counts do not describe the file"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// Load a PLY file (any encoding). Errors name the file and the header line, or the element
/// record (with its line in ASCII files).
pub fn load_ply(path: &Path, want_normals: bool) -> Result<Mesh, SceneError> {
    let start = Instant::now();
    let bytes = std::fs::read(path).map_err(|source| SceneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let header = parse_header(path, &bytes)?;
    let roles = roles(path, &header.elements)?;
    let data = &bytes[header.data_start..];
    let mut mesh = match header.encoding {
        PlyEncoding::Ascii => {
            let mut src = Ascii {
                path,
                text: data,
                at: 0,
                line: header.lines,
                words: Vec::new(),
                next_word: 0,
            };
            read_body(path, &header, &roles, &mut src, want_normals)?
        }
        encoding => {
            let mut src = Binary {
                path,
                bytes: data,
                offset: header.data_start,
                at: 0,
                big_endian: encoding == PlyEncoding::BinaryBigEndian,
            };
            read_body(path, &header, &roles, &mut src, want_normals)?
        }
    };
    mesh.stats.load_ms = start.elapsed().as_secs_f64() * 1e3;
    Ok(mesh)
}

fn read_body(
    path: &Path,
    header: &Header,
    roles: &Roles,
    src: &mut dyn Source,
    want_normals: bool,
) -> Result<Mesh, SceneError> {
    let vertex_count = roles.vertex.map_or(0, |(e, _)| header.elements[e].count);
    // Never reserve by a count alone: the data may not back it.
    let mut positions: Vec<Vec3> = Vec::with_capacity(vertex_count.min(1 << 20) as usize);
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut mesh = Mesh::new(want_normals);
    let mut face = Vec::new();
    for (e, element) in header.elements.iter().enumerate() {
        let is_vertex = roles.vertex.is_some_and(|(v, _)| v == e);
        let face_list = roles.face.and_then(|(f, p)| (f == e).then_some(p));
        if !is_vertex && face_list.is_none() {
            mesh.stats.ignored_elements = mesh
                .stats
                .ignored_elements
                .saturating_add(element.count.min(usize::MAX as u64) as usize);
        }
        if element.properties.is_empty() {
            // Records without properties hold no data (and a huge count must not spin).
            continue;
        }
        for r in 0..element.count {
            let record = || format!("{} {r}", element.name);
            src.start_record(&record)?;
            let mut xyz = [0.0f32; 3];
            // The first coordinate f32 cannot hold (axis, and the value as written, when that is
            // a finite number: an ASCII `1e39`, a binary double 1e39).
            let mut beyond: Option<(usize, String)> = None;
            for (p, property) in element.properties.iter().enumerate() {
                let what = || format!("{} {r} property `{}`", element.name, property.name());
                match *property {
                    Property::Scalar { ty, .. } => {
                        let v = src.value(ty, &what)?;
                        if is_vertex {
                            if let Some((_, axes)) = roles.vertex {
                                if let Some(k) = axes.iter().position(|&a| a == p) {
                                    xyz[k] = v.to_f32();
                                    if xyz[k].is_infinite() && beyond.is_none() {
                                        let written = match (src.written(), v) {
                                            (Some(w), _) if !super::spells_non_finite(w) => {
                                                Some(w.to_string())
                                            }
                                            (None, Value::F64(x)) if x.is_finite() => {
                                                Some(crate::text::compact(x))
                                            }
                                            _ => None,
                                        };
                                        beyond = written.map(|w| (k, w));
                                    }
                                }
                            }
                        }
                    }
                    Property::List { count, item, .. } => {
                        // List counts are integers (checked in the header).
                        let n = match src.value(count, &what)? {
                            Value::Int(n) if n >= 0 => n as u64,
                            other => {
                                return Err(invalid(
                                    path,
                                    what(),
                                    format!("list length {} is negative", other.to_f32()),
                                ))
                            }
                        };
                        let is_face = face_list == Some(p);
                        face.clear();
                        for _ in 0..n {
                            let v = src.value(item, &what)?;
                            if is_face {
                                // Face lists hold integers (checked in `roles`).
                                let i = match v {
                                    Value::Int(i) => i,
                                    Value::F32(x) => x as i64,
                                    Value::F64(x) => x as i64,
                                };
                                if i < 0 || i as u64 >= vertex_count {
                                    return Err(invalid(
                                        path,
                                        record(),
                                        format!(
                                            "vertex index {i} out of range ({vertex_count} vertices)"
                                        ),
                                    ));
                                }
                                face.push(i as u32);
                            }
                        }
                        if is_face {
                            if face.len() < 3 {
                                mesh.stats.ignored_primitives += 1;
                            }
                            for k in 1..face.len().saturating_sub(1) {
                                triangles.push([face[0], face[k], face[k + 1]]);
                            }
                        }
                    }
                }
            }
            src.end_record(&record)?;
            if is_vertex {
                if let Some((k, written)) = beyond {
                    return Err(invalid(
                        path,
                        format!("{} property `{}`", record(), ["x", "y", "z"][k]),
                        super::beyond_f32(&written),
                    ));
                }
                if let Some(k) = xyz.iter().position(|x| !x.is_finite()) {
                    return Err(invalid(
                        path,
                        record(),
                        format!(
                            "non-finite vertex coordinate {} = {}",
                            ["x", "y", "z"][k],
                            xyz[k]
                        ),
                    ));
                }
                positions.push(Vec3::from(xyz));
            }
        }
    }
    src.finish()?;
    for [a, b, c] in triangles {
        let t = Triangle::new(
            positions[a as usize],
            positions[b as usize],
            positions[c as usize],
        );
        mesh.push(t, 0);
    }
    mesh.stats.objects = 1;
    Ok(mesh)
}

/// Write `triangles` as a PLY file in `encoding`: three vertices per triangle in order (f32, so
/// binary files are bit-exact and ASCII ones hold the shortest decimal that reads back bit-exact)
/// and one `face` of three indices per triangle.
pub fn write_ply(
    path: &Path,
    triangles: &[Triangle],
    encoding: PlyEncoding,
) -> std::io::Result<()> {
    let mut w = BufWriter::new(File::create(path)?);
    let format = match encoding {
        PlyEncoding::Ascii => "ascii",
        PlyEncoding::BinaryLittleEndian => "binary_little_endian",
        PlyEncoding::BinaryBigEndian => "binary_big_endian",
    };
    write!(
        w,
        "ply\nformat {format} 1.0\ncomment {} triangles, written by siroh\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
        triangles.len(),
        3 * triangles.len(),
        triangles.len()
    )?;
    let big = encoding == PlyEncoding::BinaryBigEndian;
    let f32_bytes = |x: f32| {
        if big {
            x.to_be_bytes()
        } else {
            x.to_le_bytes()
        }
    };
    let u32_bytes = |x: u32| {
        if big {
            x.to_be_bytes()
        } else {
            x.to_le_bytes()
        }
    };
    for t in triangles {
        for v in &t.v {
            if encoding == PlyEncoding::Ascii {
                writeln!(w, "{} {} {}", v.x, v.y, v.z)?;
            } else {
                for x in v.to_array() {
                    w.write_all(&f32_bytes(x))?;
                }
            }
        }
    }
    for i in 0..triangles.len() as u32 {
        let k = 3 * i;
        if encoding == PlyEncoding::Ascii {
            writeln!(w, "3 {} {} {}", k, k + 1, k + 2)?;
        } else {
            w.write_all(&[3])?;
            for x in [k, k + 1, k + 2] {
                w.write_all(&u32_bytes(x))?;
            }
        }
    }
    w.flush()
}
