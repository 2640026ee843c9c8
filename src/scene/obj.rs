//! Wavefront OBJ loading through `tobj`: fan-triangulated positions (and vertex normals when asked
//! for), one object id per `o`/`g` group, materials ignored. `tobj` reports errors without a line
//! number and panics on some out-of-range indices, so every file is first scanned by
//! [`locate_problem`], which names the offending line; only a clean file reaches `tobj`. The scan
//! reads bytes: a UTF-8 byte-order mark is skipped, a comment or a name (`o`, `g`, `s`, `usemtl`,
//! `mtllib`) that is not UTF-8 is read with its bad bytes replaced, any other line that is not
//! UTF-8 is an error naming it, and `l` (polyline) and `p` (point) elements are skipped and counted
//! ([`super::LoadStats::ignored_primitives`]; `tobj` would triangulate a polyline of three or more
//! vertices). Where any of that applies, `tobj` reads the cleaned text, else the file itself.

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
                mesh.stats.zero_area_dropped += 1;
                continue;
            }
            mesh.triangles.push(t);
            mesh.object_ids.push(object as u32);
            if let Some(normals) = mesh.normals.as_mut() {
                let geometric = t.normal().normalize_or_zero();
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
    /// No byte-order mark, no non-UTF-8 comment or name, no `l` or `p` element: `tobj` may read
    /// the file itself.
    clean: bool,
    /// `l` and `p` elements skipped.
    skipped: usize,
}

/// The keywords whose rest of line is a comment or a name: read lossily when not UTF-8.
fn is_text_line(keyword: &[u8]) -> bool {
    keyword.first() == Some(&b'#') || matches!(keyword, b"o" | b"g" | b"s" | b"usemtl" | b"mtllib")
}

/// The scan of [`locate_problem`] over `reader`; with `out`, the cleaned text `tobj` reads (every
/// line kept in place, so line numbers stay those of the file: a skipped element becomes an empty
/// line).
fn scan_lines(
    path: &Path,
    mut reader: impl BufRead,
    mut out: Option<&mut String>,
) -> Result<Scan, SceneError> {
    let mut scan = Scan {
        problem: None,
        clean: true,
        skipped: 0,
    };
    // v, vt, vn defined so far.
    let mut counts = [0usize; 3];
    // One line buffer for the whole file: every load runs this scan first.
    let mut bytes = Vec::new();
    let mut lossy;
    let mut line_no = 0;
    loop {
        bytes.clear();
        let read = reader
            .read_until(b'\n', &mut bytes)
            .map_err(|source| SceneError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        if read == 0 {
            break;
        }
        line_no += 1;
        let mut raw: &[u8] = &bytes;
        if line_no == 1 {
            if let Some(rest) = raw.strip_prefix(b"\xEF\xBB\xBF") {
                raw = rest;
                scan.clean = false;
            }
        }
        let keyword = raw
            .split(|b| b.is_ascii_whitespace())
            .find(|w| !w.is_empty())
            .unwrap_or_default();
        let line: &str = match std::str::from_utf8(raw) {
            Ok(line) => line,
            Err(_) if is_text_line(keyword) => {
                scan.clean = false;
                lossy = String::from_utf8_lossy(raw).into_owned();
                &lossy
            }
            Err(e) => {
                scan.problem = Some(SceneError::Malformed {
                    path: path.to_path_buf(),
                    line: line_no,
                    message: format!(
                        "not UTF-8 text (byte 0x{:02X} at column {})",
                        raw[e.valid_up_to()],
                        e.valid_up_to() + 1
                    ),
                });
                return Ok(scan);
            }
        };
        if matches!(keyword, b"l" | b"p") {
            scan.clean = false;
            scan.skipped += 1;
            if let Some(out) = out.as_deref_mut() {
                out.push('\n');
            }
            continue;
        }
        if let Some(out) = out.as_deref_mut() {
            out.push_str(line);
            if !line.ends_with('\n') {
                out.push('\n');
            }
        }
        if let Some(problem) = check_line(path, line_no, line, &mut counts) {
            scan.problem = Some(problem);
            return Ok(scan);
        }
    }
    Ok(scan)
}

/// One line of [`scan_lines`]: the problem with it, if any; counts the `v`/`vt`/`vn` it defines.
fn check_line(
    path: &Path,
    line_no: usize,
    line: &str,
    counts: &mut [usize; 3],
) -> Option<SceneError> {
    let malformed = |message: String| {
        Some(SceneError::Malformed {
            path: path.to_path_buf(),
            line: line_no,
            message,
        })
    };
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
            for corner in corners {
                for (k, field) in corner.split('/').enumerate() {
                    if k > 2 {
                        return malformed(format!("face vertex `{corner}` has too many fields"));
                    }
                    if field.is_empty() {
                        if k == 0 {
                            return malformed(format!("face vertex `{corner}` has no position"));
                        }
                        continue;
                    }
                    let Ok(index) = field.parse::<i64>() else {
                        return malformed(format!("face index `{field}` is not an integer"));
                    };
                    let defined = counts[k] as i64;
                    // `unsigned_abs`: `-i64::MIN` overflows.
                    let ok = (index > 0 && index <= defined)
                        || (index < 0 && index.unsigned_abs() <= defined as u64);
                    if !ok {
                        let what = ["vertex", "texture coordinate", "normal"][k];
                        return Some(SceneError::IndexOutOfRange {
                            path: path.to_path_buf(),
                            line: line_no,
                            index,
                            what,
                            defined: counts[k],
                        });
                    }
                }
            }
            return None;
        }
        _ => return None,
    };
    let mut values = Vec::with_capacity(needed);
    for word in words.by_ref().take(needed) {
        match word.parse::<f32>() {
            Ok(x) => values.push(x),
            Err(_) => return malformed(format!("`{word}` is not a number")),
        }
    }
    if values.len() < needed {
        return malformed(format!(
            "`{}` needs {needed} numbers, found {}",
            keyword.unwrap_or_default(),
            values.len()
        ));
    }
    if slot == 0 {
        if let Some(bad) = values.iter().find(|x| !x.is_finite()) {
            return Some(SceneError::NonFinite {
                path: path.to_path_buf(),
                line: Some(line_no),
                value: bad.to_string(),
            });
        }
        // An optional w (or three colour values) may follow; w = 0 is malformed.
        let rest: Vec<&str> = words.collect();
        if rest.len() == 1 {
            match rest[0].parse::<f32>() {
                Ok(w) if w != 0.0 && w.is_finite() => {}
                _ => return malformed(format!("bad vertex weight `{}`", rest[0])),
            }
        } else if rest.len() == 2 || rest.len() > 3 {
            return malformed(format!("vertex has {} trailing values", rest.len()));
        }
    }
    counts[slot] += 1;
    None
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
