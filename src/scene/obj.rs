//! Wavefront OBJ loading through `tobj`: fan-triangulated positions (and vertex normals when asked
//! for), one object id per `o`/`g` group, materials ignored. `tobj` reports errors without a line
//! number and panics on some out-of-range indices, so every file is first scanned by
//! [`locate_problem`], which names the offending line; only a clean file reaches `tobj`. The scan
//! reads bytes: a UTF-8 byte-order mark is skipped, a comment or a name (`o`, `g`, `s`, `usemtl`,
//! `mtllib`) that is not UTF-8 is read with its bad bytes replaced, any other line that is not
//! UTF-8 is an error naming it, and `l` (polyline) and `p` (point) elements are skipped and counted
//! ([`super::LoadStats::ignored_primitives`]; `tobj` would triangulate a polyline of three or more
//! vertices), as are faces of one or two vertices, the other OBJ statements siroh does not read
//! and lines whose keyword is no OBJ statement ([`super::LoadStats::unknown_statements`]; an
//! upper-case keyword is an error). Lines may end at a lone CR, continue after a `\`, and carry a
//! comment after their values ([`scan_lines`]). Where any of that applies, `tobj` reads the
//! cleaned text, else the file itself.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::time::Instant;

use glam::Vec3;

use super::{Mesh, SceneError};
use crate::geom::Triangle;

/// Triangles read from one OBJ file (the mesh type every loader returns).
pub type ObjMesh = Mesh;

/// Load `path`. With `want_normals`, vertex normals are kept (see [`ObjMesh::normals`]).
pub fn load_obj(path: &Path, want_normals: bool) -> Result<Mesh, SceneError> {
    let start = Instant::now();
    let file = File::open(path).map_err(|source| SceneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ignore_points: true,
        ignore_lines: true,
    };
    // Check every line first: tobj 4.0.5 multiplies an out-of-range texture-coordinate or normal
    // index unchecked (an overflow panic in builds with overflow checks, a wrapped index without),
    // so such a file must never reach it.
    let scan = scan_lines(path, BufReader::new(file), None)?;
    if let Some(problem) = scan.problem {
        return Err(problem);
    }
    // Materials are never loaded: a missing or broken `.mtl` cannot matter.
    let load_mtl = |_: &Path| Err(tobj::LoadError::OpenFileFailed);
    let file = File::open(path).map_err(|source| SceneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let loaded = if scan.clean {
        tobj::load_obj_buf(&mut BufReader::new(file), &options, load_mtl)
    } else {
        let mut text = String::new();
        scan_lines(path, BufReader::new(file), Some(&mut text))?;
        tobj::load_obj_buf(&mut text.as_bytes(), &options, load_mtl)
    };
    let models = match loaded {
        Ok((models, _materials)) => models,
        Err(e) => {
            return Err(locate_problem(path)?.unwrap_or_else(|| SceneError::Parse {
                path: path.to_path_buf(),
                message: e.to_string(),
            }))
        }
    };

    let mut mesh = Mesh {
        normals: want_normals.then(Vec::new),
        ..Mesh::default()
    };
    mesh.stats.ignored_primitives = scan.skipped;
    mesh.stats.ignored_elements = scan.elements;
    mesh.stats.unknown_statements = scan.unknown;
    mesh.stats.first_unknown_line = scan.first_unknown;
    for (object, model) in models.iter().enumerate() {
        let m = &model.mesh;
        let position = |i: u32| -> Vec3 {
            let i = i as usize * 3;
            Vec3::new(m.positions[i], m.positions[i + 1], m.positions[i + 2])
        };
        if let Some(bad) = m.positions.iter().find(|x| !x.is_finite()) {
            let bad = *bad;
            return Err(
                locate_problem(path)?.unwrap_or_else(|| SceneError::NonFinite {
                    path: path.to_path_buf(),
                    line: None,
                    value: bad.to_string(),
                }),
            );
        }
        let has_normals = !m.normals.is_empty();
        for tri in m.indices.chunks_exact(3) {
            mesh.stats.triangles_read += 1;
            let t = Triangle::new(position(tri[0]), position(tri[1]), position(tri[2]));
            // Zero area: the cross product of the f32 vertices, computed in f64, is exactly 0
            // (see `LoadStats::zero_area_dropped`); the manifest's scale comes later.
            if t.area() == 0.0 {
                mesh.stats.drop_zero_area(&t);
                continue;
            }
            mesh.triangles.push(t);
            mesh.object_ids.push(object as u32);
            if let Some(normals) = mesh.normals.as_mut() {
                let geometric = t.unit_normal();
                let n = |i: u32| -> Vec3 {
                    let i = i as usize * 3;
                    if has_normals && i + 2 < m.normals.len() {
                        Vec3::new(m.normals[i], m.normals[i + 1], m.normals[i + 2])
                    } else {
                        geometric
                    }
                };
                normals.push([n(tri[0]), n(tri[1]), n(tri[2])]);
            }
        }
    }
    mesh.stats.objects = models.len();
    mesh.stats.load_ms = start.elapsed().as_secs_f64() * 1e3;
    Ok(mesh)
}

/// Scan `path` line by line with OBJ's rules (indices are 1-based, negative ones relative to the
/// vertices defined so far) and return the first problem found: a malformed `v`/`vn`/`vt`/`f` line, a
/// non-finite coordinate, a face index out of range, or a line that is not UTF-8 text (comments and
/// names excepted, see the module docs). `Ok(None)` when no line is at fault.
pub fn locate_problem(path: &Path) -> Result<Option<SceneError>, SceneError> {
    let file = File::open(path).map_err(|source| SceneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(scan_lines(path, BufReader::new(file), None)?.problem)
}

/// What [`scan_lines`] found.
struct Scan {
    /// The first line at fault, if any (the scan stops there).
    problem: Option<SceneError>,
    /// No byte-order mark, no non-UTF-8 comment or name, no `l` or `p` element, no lone CR line
    /// end, no continued line and no comment after a statement: `tobj` may read the file itself.
    clean: bool,
    /// `l` and `p` elements, faces of one or two vertices, and free-form curves and surfaces
    /// (`curv`, `curv2`, `surf`) skipped ([`super::LoadStats::ignored_primitives`]).
    skipped: usize,
    /// Other OBJ statements siroh does not read, skipped ([`super::LoadStats::ignored_elements`]).
    elements: usize,
    /// Lines whose keyword is no OBJ statement ([`super::LoadStats::unknown_statements`]).
    unknown: usize,
    /// The first of them.
    first_unknown: Option<usize>,
}

/// The keywords whose rest of line is a comment or a name: read lossily when not UTF-8, and a `#`
/// in them is part of the name.
fn is_text_line(keyword: &[u8]) -> bool {
    keyword.first() == Some(&b'#') || matches!(keyword, b"o" | b"g" | b"s" | b"usemtl" | b"mtllib")
}

/// OBJ statements that are neither triangle geometry nor names (Wavefront's OBJ specification,
/// version 3.0): free-form geometry and its parameters, merging groups, display and rendering
/// attributes, and the commands `call` and `csh`. Skipped and counted; `curv`, `curv2` and `surf`
/// as primitives, the rest as elements.
const OTHER_STATEMENTS: &[&str] = &[
    "vp",
    "cstype",
    "deg",
    "bmat",
    "step",
    "curv",
    "curv2",
    "surf",
    "parm",
    "trim",
    "hole",
    "scrv",
    "sp",
    "end",
    "con",
    "mg",
    "bevel",
    "c_interp",
    "d_interp",
    "lod",
    "maplib",
    "usemap",
    "shadow_obj",
    "trace_obj",
    "ctech",
    "stech",
    "call",
    "csh",
];

/// The scan of [`locate_problem`] over `reader`; with `out`, the cleaned text `tobj` reads (every
/// line kept in place, so line numbers stay those of the file: a skipped element becomes an empty
/// line, a continued line one joined line and an empty line per continuation).
///
/// Lines end at LF, CRLF or a lone CR (classic Mac OS files). A line whose last character other
/// than white space is `\` continues on the next (OBJ's line continuation), except a comment or
/// a name (`o`, `g`, `s`, `usemtl`, `mtllib`: a path may end in `\`). A `#` starts a comment, at
/// the start of a line or after a statement's values (not in a name).
fn scan_lines(
    path: &Path,
    mut reader: impl BufRead,
    mut out: Option<&mut String>,
) -> Result<Scan, SceneError> {
    let mut scan = Scan {
        problem: None,
        clean: true,
        skipped: 0,
        elements: 0,
        unknown: 0,
        first_unknown: None,
    };
    // v, vt, vn defined so far.
    let mut counts = [0usize; 3];
    // One buffer of read bytes and one of the logical line for the whole file: every load runs
    // this scan first.
    let mut chunk = Vec::new();
    let mut logical: Vec<u8> = Vec::new();
    // First line and number of continuations of `logical`.
    let (mut first, mut continued) = (0, 0);
    let mut line_no = 0;
    loop {
        chunk.clear();
        let read = reader
            .read_until(b'\n', &mut chunk)
            .map_err(|source| SceneError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        if read == 0 {
            break;
        }
        let mut body: &[u8] = &chunk;
        body = body.strip_suffix(b"\n").unwrap_or(body);
        body = body.strip_suffix(b"\r").unwrap_or(body);
        // Lone CRs end lines too (tobj splits at LF only). `contains` is a memchr: most lines
        // have none, and are not split.
        let has_cr = body.contains(&b'\r');
        if has_cr {
            scan.clean = false;
        }
        let mut rest = Some(body);
        while let Some(r) = rest {
            let mut physical = r;
            rest = None;
            if has_cr {
                if let Some(i) = r.iter().position(|&b| b == b'\r') {
                    (physical, rest) = (&r[..i], Some(&r[i + 1..]));
                }
            }
            line_no += 1;
            if line_no == 1 {
                if let Some(rest) = physical.strip_prefix(b"\xEF\xBB\xBF") {
                    physical = rest;
                    scan.clean = false;
                }
            }
            let joining = continued > 0;
            if joining {
                logical.push(b' ');
                logical.extend_from_slice(physical);
            } else {
                first = line_no;
            }
            // The line so far: the physical line itself unless it continues an earlier one (the
            // common case copies nothing).
            let line: &[u8] = if joining { &logical } else { physical };
            let trimmed = line.trim_ascii_end();
            if trimmed.ends_with(b"\\") && !is_text_line(keyword_of(line)) {
                let keep = trimmed.len() - 1;
                if !joining {
                    logical.clear();
                    logical.extend_from_slice(physical);
                }
                logical.truncate(keep);
                continued += 1;
                scan.clean = false;
                continue;
            }
            let done = scan_line(
                path,
                first,
                line,
                &mut scan,
                &mut counts,
                out.as_deref_mut(),
            );
            if let Some(out) = out.as_deref_mut() {
                out.extend(std::iter::repeat_n('\n', continued));
            }
            continued = 0;
            logical.clear();
            if !done {
                return Ok(scan);
            }
        }
    }
    if continued > 0 {
        // The last line continued into the end of the file.
        let line = std::mem::take(&mut logical);
        if scan_line(
            path,
            first,
            &line,
            &mut scan,
            &mut counts,
            out.as_deref_mut(),
        ) {
            if let Some(out) = out {
                out.extend(std::iter::repeat_n('\n', continued));
            }
        }
    }
    Ok(scan)
}

/// The first word of `raw` (split at ASCII white space), empty for a blank line.
fn keyword_of(raw: &[u8]) -> &[u8] {
    let start = raw
        .iter()
        .position(|b| !b.is_ascii_whitespace())
        .unwrap_or(raw.len());
    let word = &raw[start..];
    let end = word
        .iter()
        .position(u8::is_ascii_whitespace)
        .unwrap_or(word.len());
    &word[..end]
}

/// One logical line of [`scan_lines`] (`line_no`: its first line): counts what it skips, writes
/// what `tobj` reads to `out` (one line) and checks it; false when it is at fault (the problem is
/// in `scan`).
fn scan_line(
    path: &Path,
    line_no: usize,
    raw: &[u8],
    scan: &mut Scan,
    counts: &mut [usize; 3],
    out: Option<&mut String>,
) -> bool {
    let fail = |scan: &mut Scan, message: String| {
        scan.problem = Some(SceneError::Malformed {
            path: path.to_path_buf(),
            line: line_no,
            message,
        });
        false
    };
    let keyword = keyword_of(raw);
    if keyword.starts_with(b"\xEF\xBB\xBF") {
        return fail(
            scan,
            "a byte-order mark (U+FEFF) where only the file's first bytes may hold one".into(),
        );
    }
    let lossy;
    let mut line: &str = match std::str::from_utf8(raw) {
        Ok(line) => line,
        Err(_) if is_text_line(keyword) => {
            scan.clean = false;
            lossy = String::from_utf8_lossy(raw).into_owned();
            &lossy
        }
        Err(e) => {
            return fail(
                scan,
                format!(
                    "not UTF-8 text (byte 0x{:02X} at column {})",
                    raw[e.valid_up_to()],
                    e.valid_up_to() + 1
                ),
            )
        }
    };
    // The keyword as tobj splits it (at Unicode white space): the ASCII split's, unless that holds
    // other bytes (a no-break space, say, which may separate it).
    let mut keyword: &str = match std::str::from_utf8(keyword) {
        Ok(k) if k.is_ascii() => k,
        _ => line.split_whitespace().next().unwrap_or_default(),
    };
    // `contains` is a memchr: most lines have no `#`.
    if !is_text_line(keyword.as_bytes()) && raw.contains(&b'#') {
        if let Some(hash) = line.find('#') {
            // A comment after a statement's values.
            line = &line[..hash];
            scan.clean = false;
            keyword = line.split_whitespace().next().unwrap_or_default();
        }
    }
    let write = |text: &str| {
        if let Some(out) = out {
            out.push_str(text);
            out.push('\n');
        }
    };
    match keyword {
        "l" | "p" => {
            scan.clean = false;
            scan.skipped += 1;
            write("");
            return true;
        }
        "v" | "vt" | "vn" | "f" => {}
        "" | "o" | "g" | "s" | "usemtl" | "mtllib" => {
            write(line);
            return true;
        }
        k if k.starts_with('#') => {
            write(line);
            return true;
        }
        k if OTHER_STATEMENTS.contains(&k) => {
            if matches!(k, "curv" | "curv2" | "surf") {
                scan.skipped += 1;
            } else {
                scan.elements += 1;
            }
            write(line);
            return true;
        }
        k if matches!(
            k.to_ascii_lowercase().as_str(),
            "v" | "vt" | "vn" | "f" | "l" | "p" | "o" | "g" | "s"
        ) =>
        {
            return fail(
                scan,
                format!(
                    "`{}` is not an OBJ statement: keywords are lower case (`{}`)",
                    k,
                    k.to_ascii_lowercase()
                ),
            );
        }
        _ => {
            scan.unknown += 1;
            scan.first_unknown.get_or_insert(line_no);
            write(line);
            return true;
        }
    }
    let tokens: Vec<&str> = if keyword == "v" {
        line.split_whitespace().collect()
    } else {
        Vec::new()
    };
    if tokens.len() == 5 || tokens.len() == 7 {
        // `v x y z w`: w weighs the control points of rational curves and surfaces and means
        // nothing for a polygon's vertex; the vertex is x, y, z as written (as Blender, Assimp
        // and tinyobjloader read it), where tobj would divide by w. w is still checked below.
        // `v x y z r g b`: vertex colours, which siroh does not model (and tobj refuses a file
        // that gives them for some vertices only).
        scan.clean = false;
        write(&tokens[..4].join(" "));
    } else {
        write(line);
    }
    match check_line(path, line_no, line, counts) {
        Err(problem) => {
            scan.problem = Some(problem);
            false
        }
        Ok(Some(corners)) if corners < 3 => {
            // A face of one or two vertices: tobj drops it (a point or a line).
            scan.skipped += 1;
            true
        }
        Ok(_) => true,
    }
}

/// One `v`, `vt`, `vn` or `f` line of [`scan_lines`] (comments removed): the problem with it, if
/// any; counts the `v`/`vt`/`vn` it defines. `Ok(Some(n))`: a face of `n` vertices.
fn check_line(
    path: &Path,
    line_no: usize,
    line: &str,
    counts: &mut [usize; 3],
) -> Result<Option<usize>, SceneError> {
    let malformed = |message: String| {
        Err(SceneError::Malformed {
            path: path.to_path_buf(),
            line: line_no,
            message,
        })
    };
    // Input quoted in a message, control characters escaped.
    let q = crate::text::escape_control;
    let mut words = line.split_whitespace();
    let keyword = words.next();
    let (slot, needed) = match keyword {
        Some("v") => (0, 3),
        Some("vt") => (1, 2),
        Some("vn") => (2, 3),
        Some("f") => {
            let mut corners = words.peekable();
            if corners.peek().is_none() {
                return malformed("face without vertices".into());
            }
            let mut n = 0;
            for corner in corners {
                n += 1;
                for (k, field) in corner.split('/').enumerate() {
                    if k > 2 {
                        return malformed(format!(
                            "face vertex `{}` has too many fields",
                            q(corner)
                        ));
                    }
                    if field.is_empty() {
                        if k == 0 {
                            return malformed(format!(
                                "face vertex `{}` has no position",
                                q(corner)
                            ));
                        }
                        continue;
                    }
                    let Ok(index) = field.parse::<i64>() else {
                        return malformed(format!("face index `{}` is not an integer", q(field)));
                    };
                    let defined = counts[k] as i64;
                    // `unsigned_abs`: `-i64::MIN` overflows.
                    let ok = (index > 0 && index <= defined)
                        || (index < 0 && index.unsigned_abs() <= defined as u64);
                    if !ok {
                        let what = ["vertex", "texture coordinate", "normal"][k];
                        return Err(SceneError::IndexOutOfRange {
                            path: path.to_path_buf(),
                            line: line_no,
                            index,
                            what,
                            defined: counts[k],
                        });
                    }
                }
            }
            return Ok(Some(n));
        }
        _ => return Ok(None),
    };
    // The values as parsed and as written (no allocation: every `v` line comes here).
    let (mut values, mut written, mut found) = ([0f32; 3], [""; 3], 0);
    for word in words.by_ref().take(needed) {
        match word.parse::<f32>() {
            Ok(x) => {
                (values[found], written[found]) = (x, word);
                found += 1;
            }
            Err(_) => return malformed(format!("`{}` is not a number", q(word))),
        }
    }
    if found < needed {
        return malformed(format!(
            "`{}` needs {needed} numbers, found {found}",
            keyword.unwrap_or_default(),
        ));
    }
    let values = &values[..needed];
    if slot == 0 {
        if let Some(k) = values.iter().position(|x| !x.is_finite()) {
            if !super::spells_non_finite(written[k]) {
                // A finite number that f32 cannot hold.
                return Err(SceneError::BadValue {
                    path: path.to_path_buf(),
                    line: line_no,
                    message: super::beyond_f32(written[k]),
                });
            }
            return Err(SceneError::NonFinite {
                path: path.to_path_buf(),
                line: Some(line_no),
                value: values[k].to_string(),
            });
        }
        // An optional w (or three colour values) may follow; w = 0 is malformed.
        let mut rest = [""; 4];
        let mut n = 0;
        for w in words {
            if n < 4 {
                rest[n] = w;
            }
            n += 1;
        }
        if n == 1 {
            match rest[0].parse::<f32>() {
                // Ignored (see scan_line), but it must be a weight.
                Ok(w) if w != 0.0 && w.is_finite() => {}
                _ => return malformed(format!("bad vertex weight `{}`", q(rest[0]))),
            }
        } else if n == 2 || n > 3 {
            return malformed(format!("vertex has {n} trailing values"));
        }
    }
    counts[slot] += 1;
    Ok(None)
}

/// Write `triangles` as an OBJ file: three `v` lines (shortest round-trip decimal, so the file reads
/// back bit-exact) and one `f` line per triangle, a `g part<id>` line where the object id changes.
pub fn write_obj(
    path: &Path,
    triangles: &[Triangle],
    object_ids: &super::ObjectIds,
) -> std::io::Result<()> {
    use std::io::Write;
    let mut w = std::io::BufWriter::new(File::create(path)?);
    writeln!(w, "# {} triangles, written by siroh", triangles.len())?;
    let mut group = None;
    let ids = object_ids.iter().chain(std::iter::repeat(0));
    for ((i, t), id) in triangles.iter().enumerate().zip(ids) {
        if group != Some(id) {
            writeln!(w, "g part{id}")?;
            group = Some(id);
        }
        for v in &t.v {
            writeln!(w, "v {} {} {}", v.x, v.y, v.z)?;
        }
        let k = 3 * i + 1;
        writeln!(w, "f {} {} {}", k, k + 1, k + 2)?;
    }
    w.flush()
}
