//! glTF 2.0 loading (`.gltf` JSON with external or `data:` buffers, and `.glb`) and writing.
//!
//! The `gltf` crate parses and validates the document and the GLB container; the accessors are read
//! here, with every offset, stride and count checked against the bytes that exist (the crate's own
//! reader slices and asserts, which bad files turn into panics). What is read: the scene (the
//! document's default scene, else its first, else every node that is no node's child), each node's
//! transform (matrix or translation/rotation/scale, composed down the hierarchy in f64), and every
//! primitive of every mesh a node instances: `POSITION` (float VEC3) and the optional indices
//! (unsigned byte/short/int). Triangle lists are read as they are; strips and fans are converted to
//! triangles (glTF 2.0 §3.7.2.1 orders). Points and lines primitives are skipped and counted
//! ([`super::LoadStats::ignored_primitives`]); so are materials, textures, images, samplers,
//! cameras, skins, animations, morph targets and meshes no node instances
//! ([`super::LoadStats::ignored_elements`]). Each node that instances a mesh is one object.
//!
//! Errors name the file and the element: the buffer, accessor, node or `mesh M primitive P`, with
//! the value at fault.

use std::path::{Path, PathBuf};
use std::time::Instant;

use ::gltf::accessor::{DataType, Dimensions};
use ::gltf::buffer::Source;
use ::gltf::mesh::{Mode, Semantic};
use ::gltf::scene::Transform;
use ::gltf::{Accessor, Document, Node};
use base64::Engine as _;
use glam::{DMat4, DQuat, DVec3, Vec3};

use super::{Mesh, SceneError};
use crate::geom::Triangle;

/// Most triangles one file may instance (node instancing can multiply a small file's triangles).
pub const MAX_TRIANGLES: usize = 1 << 28;

/// Most elements of an accessor without a buffer view (all zeros, then sparse values): such an
/// accessor's count is not backed by data.
const MAX_ZERO_ACCESSOR: usize = 1 << 24;

fn label(kind: &str, index: usize, name: Option<&str>) -> String {
    match name {
        Some(n) => format!(
            "{kind} {index} {:?}",
            n.chars().take(40).collect::<String>()
        ),
        None => format!("{kind} {index}"),
    }
}

/// One primitive, decoded: positions and vertex index triples.
struct Decoded {
    positions: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
}

struct Loader<'a> {
    path: &'a Path,
    doc: &'a Document,
    blob: Option<&'a [u8]>,
    /// Buffer data by buffer index, loaded on first use (`byteLength` long).
    buffers: Vec<Option<Vec<u8>>>,
}

impl<'a> Loader<'a> {
    fn err(&self, at: impl Into<String>, message: impl Into<String>) -> SceneError {
        SceneError::Invalid {
            path: self.path.to_path_buf(),
            at: at.into(),
            message: message.into(),
        }
    }

    /// The data of buffer `index`, `byteLength` bytes.
    fn buffer(&mut self, index: usize) -> Result<&[u8], SceneError> {
        if self.buffers[index].is_none() {
            let Some(buffer) = self.doc.buffers().nth(index) else {
                return Err(self.err(format!("buffer {index}"), "does not exist"));
            };
            let at = label("buffer", index, buffer.name());
            let mut data = match buffer.source() {
                Source::Bin => match self.blob {
                    Some(b) => b.to_vec(),
                    None => {
                        return Err(
                            self.err(at, "refers to the GLB binary chunk, and the file has none")
                        )
                    }
                },
                Source::Uri(uri) => self.read_uri(&at, uri)?,
            };
            let length = buffer.length();
            if data.len() < length {
                return Err(self.err(
                    at,
                    format!(
                        "byteLength is {length} but its data holds {} bytes",
                        data.len()
                    ),
                ));
            }
            data.truncate(length);
            self.buffers[index] = Some(data);
        }
        Ok(self.buffers[index].as_deref().unwrap_or_default())
    }

    fn read_uri(&self, at: &str, uri: &str) -> Result<Vec<u8>, SceneError> {
        if let Some(rest) = uri.strip_prefix("data:") {
            let Some((_, payload)) = rest.split_once(";base64,") else {
                return Err(self.err(at, "data URI is not base64 (`data:...;base64,...`)"));
            };
            let engine = base64::engine::GeneralPurpose::new(
                &base64::alphabet::STANDARD,
                base64::engine::GeneralPurposeConfig::new()
                    .with_decode_padding_mode(base64::engine::DecodePaddingMode::Indifferent),
            );
            return engine
                .decode(payload.trim_end())
                .map_err(|e| self.err(at, format!("data URI: bad base64: {e}")));
        }
        let scheme = uri.split_once(':').map(|(s, _)| s);
        if scheme.is_some_and(|s| {
            s.len() > 1
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c))
        }) {
            return Err(self.err(
                at,
                format!(
                    "URI {:?} is not a relative file path (no network access)",
                    uri.chars().take(80).collect::<String>()
                ),
            ));
        }
        let decoded = percent_decode(uri).ok_or_else(|| {
            self.err(
                at,
                format!(
                    "URI {:?} has a bad %-escape",
                    uri.chars().take(80).collect::<String>()
                ),
            )
        })?;
        // A relative reference only (RFC 3986): `join` would let an absolute path replace the
        // glTF file's folder.
        if decoded.starts_with(['/', '\\']) || Path::new(&decoded).has_root() {
            return Err(self.err(
                at,
                format!(
                    "URI {:?} is an absolute path, not a path relative to the glTF file",
                    uri.chars().take(80).collect::<String>()
                ),
            ));
        }
        let file = self
            .path
            .parent()
            .map_or_else(|| PathBuf::from(&decoded), |d| d.join(&decoded));
        std::fs::read(&file).map_err(|e| self.err(at, format!("{}: {e}", file.display())))
    }

    /// The bytes of `count` elements of `elem` bytes each of `accessor`, tightly packed, with its
    /// sparse substitutions applied. `at` names the accessor's use for messages.
    fn accessor_bytes(
        &mut self,
        accessor: &Accessor<'_>,
        elem: usize,
        at: &str,
    ) -> Result<Vec<u8>, SceneError> {
        let at = format!(
            "{at} ({})",
            label("accessor", accessor.index(), accessor.name())
        );
        let count = accessor.count();
        let path = self.path;
        let mut out = match accessor.view() {
            Some(view) => {
                let stride = view.stride().unwrap_or(elem);
                if stride < elem {
                    return Err(self.err(
                        at,
                        format!("byteStride {stride} is less than the element size {elem}"),
                    ));
                }
                let data = self.view_bytes(&view, &at)?;
                let offset = accessor.offset();
                let need = if count == 0 {
                    Some(0)
                } else {
                    (count - 1)
                        .checked_mul(stride)
                        .and_then(|x| x.checked_add(offset))
                        .and_then(|x| x.checked_add(elem))
                };
                match need {
                    Some(n) if n <= data.len() => {}
                    _ => {
                        return Err(SceneError::Invalid {
                            path: path.to_path_buf(),
                            at,
                            message: format!(
                                "{count} elements of {elem} bytes at byteOffset {offset}, \
                                 stride {stride} run past the end of its buffer view ({} bytes)",
                                data.len()
                            ),
                        })
                    }
                }
                let mut out = Vec::with_capacity(count * elem);
                for i in 0..count {
                    let s = offset + i * stride;
                    out.extend_from_slice(&data[s..s + elem]);
                }
                out
            }
            None => {
                if count > MAX_ZERO_ACCESSOR {
                    return Err(self.err(
                        at,
                        format!(
                            "{count} elements with no buffer view (at most {MAX_ZERO_ACCESSOR})"
                        ),
                    ));
                }
                vec![0; count * elem]
            }
        };
        if let Some(sparse) = accessor.sparse() {
            let n = sparse.count();
            let indices = sparse.indices();
            let index_size = indices.index_type().size();
            let index_bytes =
                self.sparse_bytes(&indices.view(), indices.offset(), n, index_size, &at)?;
            let values = sparse.values();
            let value_bytes = self.sparse_bytes(&values.view(), values.offset(), n, elem, &at)?;
            for k in 0..n {
                let b = &index_bytes[k * index_size..(k + 1) * index_size];
                let i = match index_size {
                    1 => b[0] as usize,
                    2 => u16::from_le_bytes([b[0], b[1]]) as usize,
                    _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize,
                };
                if i >= count {
                    return Err(self.err(
                        at,
                        format!("sparse index {i} (entry {k}) out of range ({count} elements)"),
                    ));
                }
                out[i * elem..(i + 1) * elem]
                    .copy_from_slice(&value_bytes[k * elem..(k + 1) * elem]);
            }
        }
        Ok(out)
    }

    fn sparse_bytes(
        &mut self,
        view: &::gltf::buffer::View<'_>,
        offset: usize,
        n: usize,
        size: usize,
        at: &str,
    ) -> Result<Vec<u8>, SceneError> {
        let path = self.path;
        let data = self.view_bytes(view, at)?;
        match n.checked_mul(size).and_then(|x| x.checked_add(offset)) {
            Some(end) if end <= data.len() => Ok(data[offset..end].to_vec()),
            _ => Err(SceneError::Invalid {
                path: path.to_path_buf(),
                at: at.to_string(),
                message: format!(
                    "{n} sparse entries of {size} bytes at byteOffset {offset} run past the end of {} ({} bytes)",
                    label("bufferView", view.index(), view.name()),
                    data.len()
                ),
            }),
        }
    }

    /// The bytes of buffer view `view`.
    fn view_bytes(
        &mut self,
        view: &::gltf::buffer::View<'_>,
        at: &str,
    ) -> Result<&[u8], SceneError> {
        let (offset, length) = (view.offset(), view.length());
        let view_label = label("bufferView", view.index(), view.name());
        let at = format!("{at}: {view_label}");
        let path = self.path.to_path_buf();
        let data = self.buffer(view.buffer().index())?;
        match offset.checked_add(length) {
            Some(end) if end <= data.len() => Ok(&data[offset..end]),
            _ => Err(SceneError::Invalid {
                path,
                at,
                message: format!(
                    "byteOffset {offset} + byteLength {length} run past the end of buffer {} ({} bytes)",
                    view.buffer().index(),
                    data.len()
                ),
            }),
        }
    }

    /// Positions and triangles of `mesh m primitive p`; `None` for a primitive that is skipped.
    /// The instance transforms of `node`'s `EXT_mesh_gpu_instancing` (translation, rotation,
    /// scale per instance, each attribute optional, all of one count), or `None` without the
    /// extension. Rotations are unit quaternions (x, y, z, w) as FLOAT or normalized BYTE/SHORT.
    fn instances(&mut self, node: &Node<'_>, at: &str) -> Result<Option<Vec<DMat4>>, SceneError> {
        let Some(ext) = node.extension_value("EXT_mesh_gpu_instancing") else {
            return Ok(None);
        };
        let at = format!("{at}: EXT_mesh_gpu_instancing");
        let Some(attrs) = ext.get("attributes").and_then(|a| a.as_object()) else {
            return Err(self.err(at, "has no `attributes` object"));
        };
        let mut count: Option<usize> = None;
        let mut columns: [Option<Vec<[f64; 4]>>; 3] = [None, None, None];
        for (k, name) in ["TRANSLATION", "ROTATION", "SCALE"].iter().enumerate() {
            let Some(v) = attrs.get(*name) else { continue };
            let what = format!("{at}: {name}");
            let index = v
                .as_u64()
                .and_then(|i| usize::try_from(i).ok())
                .ok_or_else(|| self.err(&what, format!("{v} is not an accessor index")))?;
            let doc = self.doc;
            let acc = doc.accessors().nth(index).ok_or_else(|| {
                self.err(
                    &what,
                    format!(
                        "accessor {index} out of range ({} accessors)",
                        doc.accessors().len()
                    ),
                )
            })?;
            let dims = if k == 1 {
                Dimensions::Vec4
            } else {
                Dimensions::Vec3
            };
            let n = if k == 1 { 4 } else { 3 };
            let (size, scale): (usize, Option<f64>) = match acc.data_type() {
                DataType::F32 => (4, None),
                DataType::I8 if k == 1 && acc.normalized() => (1, Some(127.0)),
                DataType::I16 if k == 1 && acc.normalized() => (2, Some(32767.0)),
                t => {
                    return Err(self.err(
                        &what,
                        format!(
                            "is {t:?}{}, not FLOAT{}",
                            if acc.normalized() { " normalized" } else { "" },
                            if k == 1 {
                                " or normalized BYTE/SHORT"
                            } else {
                                ""
                            }
                        ),
                    ))
                }
            };
            if acc.dimensions() != dims {
                return Err(self.err(&what, format!("is {:?}, not {dims:?}", acc.dimensions())));
            }
            let bytes = self.accessor_bytes(&acc, n * size, &what)?;
            let mut col = Vec::with_capacity(acc.count());
            for (i, c) in bytes.chunks_exact(n * size).enumerate() {
                let mut x = [0.0f64; 4];
                for (j, xj) in x.iter_mut().enumerate().take(n) {
                    let b = &c[j * size..(j + 1) * size];
                    *xj = match (size, scale) {
                        (4, _) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                        (1, Some(m)) => (b[0] as i8 as f64 / m).max(-1.0),
                        (_, Some(m)) => (i16::from_le_bytes([b[0], b[1]]) as f64 / m).max(-1.0),
                        _ => unreachable!("sizes are 1, 2 or 4"),
                    };
                }
                if !x.iter().all(|v| v.is_finite()) {
                    return Err(self.err(format!("{what}[{i}]"), format!("non-finite value {x:?}")));
                }
                col.push(x);
            }
            match count {
                Some(c) if c != col.len() => {
                    return Err(self.err(
                        &what,
                        format!(
                            "{} instances where the other attributes have {c}",
                            col.len()
                        ),
                    ))
                }
                _ => count = Some(col.len()),
            }
            columns[k] = Some(col);
        }
        let Some(count) = count else {
            return Err(self.err(at, "names none of TRANSLATION, ROTATION, SCALE"));
        };
        let mut out = Vec::with_capacity(count);
        for i in 0..count {
            let t = columns[0]
                .as_ref()
                .map_or(DVec3::ZERO, |c| DVec3::new(c[i][0], c[i][1], c[i][2]));
            let q = columns[1].as_ref().map_or(DQuat::IDENTITY, |c| {
                DQuat::from_xyzw(c[i][0], c[i][1], c[i][2], c[i][3])
            });
            let len = q.length();
            if !(len > 0.5 && len < 1.5) {
                return Err(self.err(
                    format!("{at}: ROTATION[{i}]"),
                    format!("{q} is not a unit quaternion (length {len})"),
                ));
            }
            let sc = columns[2]
                .as_ref()
                .map_or(DVec3::ONE, |c| DVec3::new(c[i][0], c[i][1], c[i][2]));
            out.push(DMat4::from_scale_rotation_translation(sc, q / len, t));
        }
        Ok(Some(out))
    }

    fn decode(
        &mut self,
        primitive: &::gltf::Primitive<'_>,
        at: &str,
    ) -> Result<Option<Decoded>, SceneError> {
        let mode = primitive.mode();
        if !matches!(
            mode,
            Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
        ) {
            return Ok(None);
        }
        let Some(pos) = primitive.get(&Semantic::Positions) else {
            return Ok(None);
        };
        if pos.data_type() != DataType::F32 || pos.dimensions() != Dimensions::Vec3 {
            return Err(self.err(
                format!("{at}: POSITION"),
                format!(
                    "is {:?} {:?}, not FLOAT VEC3",
                    pos.data_type(),
                    pos.dimensions()
                ),
            ));
        }
        let bytes = self.accessor_bytes(&pos, 12, &format!("{at}: POSITION"))?;
        let mut positions = Vec::with_capacity(bytes.len() / 12);
        for (i, c) in bytes.chunks_exact(12).enumerate() {
            let f = |k: usize| f32::from_le_bytes([c[k], c[k + 1], c[k + 2], c[k + 3]]);
            let v = Vec3::new(f(0), f(4), f(8));
            if !v.is_finite() {
                return Err(self.err(
                    format!("{at}: POSITION[{i}]"),
                    format!("non-finite vertex coordinate {v}"),
                ));
            }
            positions.push(v);
        }
        let n = positions.len();
        let indices: Vec<u32> = match primitive.indices() {
            None => (0..n as u32).collect(),
            Some(acc) => {
                let size = match (acc.data_type(), acc.dimensions()) {
                    (DataType::U8, Dimensions::Scalar) => 1,
                    (DataType::U16, Dimensions::Scalar) => 2,
                    (DataType::U32, Dimensions::Scalar) => 4,
                    (t, d) => {
                        return Err(self.err(
                            format!("{at}: indices"),
                            format!("are {t:?} {d:?}, not an unsigned byte, short or int SCALAR"),
                        ))
                    }
                };
                let bytes = self.accessor_bytes(&acc, size, &format!("{at}: indices"))?;
                let mut out = Vec::with_capacity(bytes.len() / size);
                for (k, b) in bytes.chunks_exact(size).enumerate() {
                    let i = match size {
                        1 => b[0] as u32,
                        2 => u16::from_le_bytes([b[0], b[1]]) as u32,
                        _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                    };
                    if i as usize >= n {
                        return Err(self.err(
                            format!("{at}: indices[{k}]"),
                            format!("vertex index {i} out of range ({n} positions)"),
                        ));
                    }
                    out.push(i);
                }
                out
            }
        };
        let m = indices.len();
        let triangles = match mode {
            Mode::Triangles => {
                if m % 3 != 0 {
                    return Err(self.err(
                        at,
                        format!("{m} vertex indices for a triangle list: not a multiple of 3"),
                    ));
                }
                indices
                    .chunks_exact(3)
                    .map(|t| [t[0], t[1], t[2]])
                    .collect()
            }
            // glTF 2.0 §3.7.2.1: strip triangle i = (i, i + 1 + i % 2, i + 2 - i % 2).
            Mode::TriangleStrip => (0..m.saturating_sub(2))
                .map(|i| [indices[i], indices[i + 1 + i % 2], indices[i + 2 - i % 2]])
                .collect(),
            // Fan triangle i = (i + 1, i + 2, 0).
            _ => (0..m.saturating_sub(2))
                .map(|i| [indices[i + 1], indices[i + 2], indices[0]])
                .collect(),
        };
        Ok(Some(Decoded {
            positions,
            triangles,
        }))
    }
}

/// Decode `%XX` escapes of a URI reference; `None` for a bad escape or non-UTF-8 result.
fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// Largest deviation of a node matrix's bottom row from (0, 0, 0, 1) that is taken as rounding in
/// the file: glTF node matrices are affine (decomposable to translation, rotation and scale).
const AFFINE_TOLERANCE: f32 = 1e-6;

/// The local transform of `node` in f64; errors for non-finite values, a zero quaternion, a
/// `matrix` beside translation, rotation or scale (glTF 2.0 allows one or the other) and a
/// `matrix` that is not affine (its bottom row is not (0, 0, 0, 1)).
fn local_transform(
    doc: &Document,
    node: &Node<'_>,
    at: &str,
    path: &Path,
) -> Result<DMat4, SceneError> {
    let bad = |message: String| SceneError::Invalid {
        path: path.to_path_buf(),
        at: at.to_string(),
        message,
    };
    let json = &doc.as_json().nodes[node.index()];
    if json.matrix.is_some() {
        let trs: Vec<&str> = [
            ("translation", json.translation.is_some()),
            ("rotation", json.rotation.is_some()),
            ("scale", json.scale.is_some()),
        ]
        .into_iter()
        .filter_map(|(name, set)| set.then_some(name))
        .collect();
        if !trs.is_empty() {
            return Err(bad(format!(
                "has both `matrix` and `{}`: a glTF node has a matrix or translation/rotation/scale, not both",
                trs.join("`, `")
            )));
        }
    }
    let m = match node.transform() {
        Transform::Matrix { matrix } => {
            // Column-major: the bottom row is the last element of each column.
            let row = [matrix[0][3], matrix[1][3], matrix[2][3], matrix[3][3]];
            let affine = row
                .iter()
                .zip([0.0, 0.0, 0.0, 1.0])
                .all(|(&x, want)| (x - want).abs() <= AFFINE_TOLERANCE);
            if !affine {
                return Err(bad(format!(
                    "matrix is not affine: its bottom row is {row:?}, not [0, 0, 0, 1] (a glTF node matrix is translation, rotation and scale)"
                )));
            }
            let cols: Vec<f64> = matrix.iter().flatten().map(|&x| x as f64).collect();
            let mut a = [0.0; 16];
            a.copy_from_slice(&cols);
            DMat4::from_cols_array(&a)
        }
        Transform::Decomposed {
            translation,
            rotation,
            scale,
        } => {
            let q = DQuat::from_xyzw(
                rotation[0] as f64,
                rotation[1] as f64,
                rotation[2] as f64,
                rotation[3] as f64,
            );
            let len = q.length();
            if !(len.is_finite() && len > 0.0) {
                return Err(bad(format!(
                    "rotation {rotation:?} is not a usable quaternion"
                )));
            }
            DMat4::from_scale_rotation_translation(
                DVec3::from(scale.map(f64::from)),
                q / len,
                DVec3::from(translation.map(f64::from)),
            )
        }
    };
    if !m.is_finite() {
        return Err(bad("non-finite transform".into()));
    }
    Ok(m)
}

/// Load a glTF 2.0 file (`.gltf` or `.glb`, told apart by the GLB magic).
pub fn load_gltf(path: &Path, want_normals: bool) -> Result<Mesh, SceneError> {
    let start = Instant::now();
    let bytes = std::fs::read(path).map_err(|source| SceneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let invalid = |at: &str, message: String| SceneError::Invalid {
        path: path.to_path_buf(),
        at: at.to_string(),
        message,
    };
    let unchecked = ::gltf::Gltf::from_slice_without_validation(&bytes).map_err(|e| {
        // One line: the JSON parser's message carries its own line and column.
        let message = e.to_string().replace(['\n', '\r'], " ");
        invalid("document", format!("not glTF 2.0: {message}"))
    })?;
    let blob = unchecked.blob;
    let root = unchecked.document.into_json();
    // glTF 2.x only: a major version that is not 2 may change what the fields mean.
    let version = &root.asset.version;
    if version.split('.').next() != Some("2") {
        return Err(invalid(
            "asset.version",
            format!("{version:?} is not a glTF 2.x version"),
        ));
    }
    // gltf-json 1.4.1's validation indexes the accessors by each POSITION attribute unchecked
    // (a panic for an out-of-range index, found by tests/fuzz_input.rs): check those first.
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            for index in primitive.attributes.values() {
                if index.value() >= root.accessors.len() {
                    return Err(invalid(
                        &format!("meshes[{m}].primitives[{p}].attributes"),
                        format!(
                            "invalid glTF: accessor {} out of range ({} accessors)",
                            index.value(),
                            root.accessors.len()
                        ),
                    ));
                }
            }
        }
    }
    let document = match Document::from_json(root) {
        Ok(d) => d,
        Err(::gltf::Error::Validation(errors)) => {
            let (p, e) = errors
                .first()
                .map(|(p, e)| (p.to_string(), e.to_string()))
                .unwrap_or_default();
            let more = if errors.len() > 1 {
                format!(" (and {} more)", errors.len() - 1)
            } else {
                String::new()
            };
            return Err(invalid(&p, format!("invalid glTF: {e}{more}")));
        }
        Err(e) => return Err(invalid("document", format!("invalid glTF: {e}"))),
    };
    let doc = &document;
    let mut loader = Loader {
        path,
        doc,
        blob: blob.as_deref(),
        buffers: vec![None; doc.buffers().len()],
    };
    let mut mesh = Mesh::new(want_normals);
    let mut ignored = doc.materials().len()
        + doc.textures().len()
        + doc.images().len()
        + doc.samplers().len()
        + doc.cameras().len()
        + doc.skins().len()
        + doc.animations().len();
    for m in doc.meshes() {
        for p in m.primitives() {
            ignored += p.morph_targets().len();
            if !matches!(
                p.mode(),
                Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
            ) {
                mesh.stats.ignored_primitives += 1;
            } else if p.get(&Semantic::Positions).is_none() {
                ignored += 1;
            }
        }
    }

    // The scene's roots: its nodes; without scenes, every node that is no node's child.
    let roots: Vec<Node<'_>> = match doc.default_scene().or_else(|| doc.scenes().next()) {
        Some(scene) => scene.nodes().collect(),
        None => {
            let mut child = vec![false; doc.nodes().len()];
            for n in doc.nodes() {
                for c in n.children() {
                    child[c.index()] = true;
                }
            }
            doc.nodes().filter(|n| !child[n.index()]).collect()
        }
    };
    let mut visited = vec![false; doc.nodes().len()];
    let mut instanced = vec![false; doc.meshes().len()];
    let mut decoded: Vec<Vec<Option<Option<Decoded>>>> = doc
        .meshes()
        .map(|m| m.primitives().map(|_| None).collect())
        .collect();
    let mut stack: Vec<(Node<'_>, DMat4)> = roots
        .into_iter()
        .rev()
        .map(|n| (n, DMat4::IDENTITY))
        .collect();
    let mut objects = 0u32;
    while let Some((node, parent)) = stack.pop() {
        let node_at = label("node", node.index(), node.name());
        if visited[node.index()] {
            return Err(invalid(
                &node_at,
                "is reached twice from the scene (a node has at most one parent, and no cycles)"
                    .into(),
            ));
        }
        visited[node.index()] = true;
        let world = parent * local_transform(&document, &node, &node_at, path)?;
        if !world.is_finite() {
            return Err(invalid(
                &node_at,
                "the composed transform is not finite".into(),
            ));
        }
        if let Some(m) = node.mesh() {
            instanced[m.index()] = true;
            // One placement of the mesh, or one per instance of EXT_mesh_gpu_instancing (each
            // instance's TRS applied before the node's world transform; glTF's extension).
            let placements: Vec<DMat4> = match loader.instances(&node, &node_at)? {
                None => vec![world],
                Some(inst) => inst.iter().map(|m| world * *m).collect(),
            };
            for world in placements {
                for p in m.primitives() {
                    let at = format!(
                        "{} primitive {}",
                        label("mesh", m.index(), m.name()),
                        p.index()
                    );
                    let slot = &mut decoded[m.index()][p.index()];
                    if slot.is_none() {
                        *slot = Some(loader.decode(&p, &at)?);
                    }
                    let Some(Some(d)) = slot.as_ref() else {
                        continue;
                    };
                    if mesh.stats.triangles_read + d.triangles.len() > MAX_TRIANGLES {
                        return Err(invalid(
                            &node_at,
                            format!(
                                "instancing {at} takes the scene past {MAX_TRIANGLES} triangles"
                            ),
                        ));
                    }
                    let world_pos = |i: u32| -> Result<Vec3, SceneError> {
                        let p = d.positions[i as usize];
                        if world == DMat4::IDENTITY {
                            return Ok(p);
                        }
                        let w = world.transform_point3(p.as_dvec3()).as_vec3();
                        if w.is_finite() {
                            Ok(w)
                        } else {
                            Err(invalid(
                                &format!("{node_at}: {at}: POSITION[{i}]"),
                                format!("transformed vertex {w} is not finite"),
                            ))
                        }
                    };
                    for &[a, b, c] in &d.triangles {
                        mesh.push(
                            Triangle::new(world_pos(a)?, world_pos(b)?, world_pos(c)?),
                            objects,
                        );
                    }
                }
                objects += 1;
            }
        }
        let children: Vec<Node<'_>> = node.children().collect();
        for c in children.into_iter().rev() {
            stack.push((c, world));
        }
    }
    ignored += instanced.iter().filter(|&&i| !i).count();
    mesh.stats.objects = objects as usize;
    mesh.stats.ignored_elements = ignored;
    mesh.stats.load_ms = start.elapsed().as_secs_f64() * 1e3;
    Ok(mesh)
}

/// Write `triangles` as glTF 2.0: one mesh of one triangle-list primitive (three unindexed vertices
/// per triangle, f32, so the file reads back bit-exact) on one node of one scene. A `.glb` path
/// gets the binary container; any other path a `.gltf` JSON file with the buffer as a base64 `data:`
/// URI.
pub fn write_gltf(path: &Path, triangles: &[Triangle]) -> std::io::Result<()> {
    let mut bin = Vec::with_capacity(triangles.len() * 36);
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for t in triangles {
        for v in &t.v {
            lo = lo.min(*v);
            hi = hi.max(*v);
            for x in v.to_array() {
                bin.extend_from_slice(&x.to_le_bytes());
            }
        }
    }
    if triangles.is_empty() {
        (lo, hi) = (Vec3::ZERO, Vec3::ZERO);
    }
    let glb = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("glb"));
    let mut buffer = serde_json::json!({ "byteLength": bin.len() });
    if !glb {
        let data = base64::engine::general_purpose::STANDARD.encode(&bin);
        buffer["uri"] = format!("data:application/octet-stream;base64,{data}").into();
    }
    let doc = serde_json::json!({
        "asset": { "version": "2.0", "generator": "siroh" },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0 }],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": 0 }, "mode": 4 }] }],
        "accessors": [{
            "bufferView": 0,
            "componentType": 5126,
            "count": triangles.len() * 3,
            "type": "VEC3",
            "min": lo.to_array(),
            "max": hi.to_array(),
        }],
        "bufferViews": [{ "buffer": 0, "byteLength": bin.len() }],
        "buffers": [buffer],
    });
    let json = serde_json::to_vec(&doc)?;
    if !glb {
        return std::fs::write(path, json);
    }
    std::fs::write(path, glb_container(json, bin))
}

/// A GLB container: header, JSON chunk (padded with spaces), BIN chunk (padded with zeros).
pub fn glb_container(mut json: Vec<u8>, mut bin: Vec<u8>) -> Vec<u8> {
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + if bin.is_empty() { 0 } else { 8 + bin.len() };
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    if !bin.is_empty() {
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
    }
    out
}
