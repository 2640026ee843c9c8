//! Wavefront OBJ loading through `tobj`: fan-triangulated positions (and vertex normals when asked
//! for), one object id per `o`/`g` group, materials ignored. `tobj` reports errors without a line
//! number and panics on some out-of-range indices, so every file is first scanned by
//! [`locate_problem`], which names the offending line; only a clean file reaches `tobj`.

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
    if let Some(problem) = locate_problem(path)? {
        return Err(problem);
    }
    // Materials are never loaded: a missing or broken `.mtl` cannot matter.
    let loaded = tobj::load_obj_buf(&mut BufReader::new(file), &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    });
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
/// non-finite coordinate, or a face index out of range. `Ok(None)` when no line is at fault.
pub fn locate_problem(path: &Path) -> Result<Option<SceneError>, SceneError> {
    let file = File::open(path).map_err(|source| SceneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut counts = [0usize; 3]; // v, vt, vn defined so far
    let mut reader = BufReader::new(file);
    // One line buffer for the whole file: every load runs this scan first.
    let mut line = String::new();
    let mut line_no = 0;
    loop {
        line.clear();
        let read = reader
            .read_line(&mut line)
            .map_err(|source| SceneError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        if read == 0 {
            break;
        }
        line_no += 1;
        let malformed = |message: String| {
            Ok(Some(SceneError::Malformed {
                path: path.to_path_buf(),
                line: line_no,
                message,
            }))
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
                            return malformed(format!(
                                "face vertex `{corner}` has too many fields"
                            ));
                        }
                        if field.is_empty() {
                            if k == 0 {
                                return malformed(format!(
                                    "face vertex `{corner}` has no position"
                                ));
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
                            return Ok(Some(SceneError::IndexOutOfRange {
                                path: path.to_path_buf(),
                                line: line_no,
                                index,
                                what,
                                defined: counts[k],
                            }));
                        }
                    }
                }
                continue;
            }
            _ => continue,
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
                return Ok(Some(SceneError::NonFinite {
                    path: path.to_path_buf(),
                    line: Some(line_no),
                    value: bad.to_string(),
                }));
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
    }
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
