//! Scenes: mesh files (OBJ, glTF 2.0, PLY), manifests in `scenes/`, and built-in procedural scenes,
//! each with one point light and a closed camera flight. Only what the kernels and the CLI need is
//! modelled: geometry, optional vertex normals, the light and the flight (no materials, no
//! textures).
//!
//! A SCENE argument ([`load`]) is, in this order: a built-in name ([`procedural::BUILTINS`]), a
//! bundled manifest name ([`manifest::BUNDLED`]), or a path to a mesh file (`.obj`, `.gltf`,
//! `.glb`, `.ply`; [`MeshFormat::of`]) or a `.toml` manifest.
//!
//! Every mesh loader gives the same guarantees ([`Mesh`]): triangles only (polygons
//! fan-triangulated), zero-area triangles dropped and counted, what is not triangle geometry
//! skipped and counted, and any bad input (malformed, out of range, non-finite) an error of one line
//! naming the file and the line or element at fault.

pub mod flight;
pub mod gltf;
pub mod manifest;
pub mod obj;
pub mod ply;
pub mod procedural;

use std::path::{Path, PathBuf};

use glam::Vec3;
use serde::Serialize;
use thiserror::Error;

pub use flight::{Camera, Flight, Keyframe};
pub use manifest::Manifest;

use crate::geom::{Aabb, Triangle};

/// Largest vertex coordinate magnitude a scene may have (2^36): the watertight test's certificate
/// multiplies three coordinate differences (up to a few scene extents once ray origins outside
/// the scene are counted), which stays far below f32's overflow (2^128) up to here and overflows
/// near 1e13 (tried: 1e12 traced right, 1e13 gave GPU/CPU mismatches and misses).
pub const MAX_COORD: f32 = (1u64 << 36) as f32;

/// Least largest-axis extent a scene may have (2^-32): products of three coordinate differences
/// times the certificate's γ constants (~2^-22) stay normal f32 numbers (≥ 2^-126) down to about
/// here; below, they are subnormal (flushed to zero on some GPUs) and the binned builder's bin
/// scale overflows.
pub const MIN_EXTENT: f32 = 1.0 / (1u64 << 32) as f32;

// `SceneError::OutOfRange`'s message states both limits in words: it must change with them.
const _: () = assert!(MAX_COORD == 68_719_476_736.0 && MIN_EXTENT == 2.328_306_4e-10);

/// Environment variable naming the directory that holds the real scenes' meshes.
pub const SCENE_DIR_ENV: &str = "SIROH_SCENE_DIR";

/// Everything that can go wrong loading a scene. Messages name the file, line, key or value.
#[derive(Debug, Error)]
pub enum SceneError {
    /// A file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A line of an OBJ file is not valid OBJ.
    #[error("{}:{line}: malformed line: {message}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A face refers to a vertex (or normal, texture coordinate) that does not exist.
    #[error("{}:{line}: face {what} index {index} out of range ({defined} defined so far)", path.display())]
    IndexOutOfRange {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The index as written (1-based, negative = relative).
        index: i64,
        /// "vertex", "normal" or "texture coordinate".
        what: &'static str,
        /// How many of them the file had defined before that line.
        defined: usize,
    },
    /// A value of an OBJ line is well-formed but unusable (a vertex coordinate beyond f32's range,
    /// a weight that makes one infinite).
    #[error("{}:{line}: {message}", path.display())]
    BadValue {
        /// The file.
        path: PathBuf,
        /// 1-based line number (the first line of a continued one).
        line: usize,
        /// What is wrong, with the value as written.
        message: String,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("{}{}: non-finite vertex coordinate {value}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// 1-based line number, where found.
        line: Option<usize>,
        /// The value as parsed.
        value: String,
    },
    /// A glTF or PLY file is not valid: `at` names the element (a buffer, accessor, node, mesh
    /// primitive, or a PLY element record and property).
    #[error("{}: {at}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The element at fault, e.g. `mesh 0 ("body") primitive 1: indices` or `face 17`.
        at: String,
        /// What is wrong.
        message: String,
    },
    /// `tobj` rejected the file and no single line could be blamed.
    #[error("{}: cannot parse OBJ: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// `tobj`'s message.
        message: String,
    },
    /// No triangle is left (after zero-area ones were dropped).
    #[error("scene `{name}` has no triangles ({read} read, {dropped} zero-area dropped{note})")]
    Empty {
        /// Scene name or path.
        name: String,
        /// Triangles read.
        read: usize,
        /// Zero-area triangles dropped.
        dropped: usize,
        /// What else loading skipped, and why the triangles may have collapsed
        /// ([`LoadStats::notes`]), each after "; " (empty when nothing was).
        note: String,
    },
    /// A manifest is not valid TOML.
    #[error("{}{}: invalid TOML: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    ManifestSyntax {
        /// The manifest.
        path: PathBuf,
        /// 1-based line of the error, where known.
        line: Option<usize>,
        /// The parser's message.
        message: String,
    },
    /// A manifest key is missing or has a bad value.
    #[error("{}: key `{key}`: {message}", path.display())]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// The dotted key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A manifest's mesh needs a scene directory and none was given.
    #[error("scene `{name}` needs its mesh {}: pass --scene-dir DIR or set ${SCENE_DIR_ENV}", mesh.display())]
    NoSceneDir {
        /// Scene name.
        name: String,
        /// The mesh path relative to the scene directory.
        mesh: PathBuf,
    },
    /// The scene lies outside the range the kernels' f32 arithmetic certifies ([`MAX_COORD`],
    /// [`MIN_EXTENT`]): past it products overflow or underflow and hits go silently wrong.
    #[error("scene `{name}`: {what}; siroh traces scenes whose coordinates lie within ±2^36 (6.9e10) and whose largest extent is at least 2^-32 (2.3e-10), where its f32 ray tests are certified: rescale the mesh (a manifest's `scale`)")]
    OutOfRange {
        /// Scene name.
        name: String,
        /// What is out of range, with the value.
        what: String,
    },
    /// A sized built-in (`forest:N`) with a bad size.
    #[error("scene `{spec}`: {message}")]
    BadSize {
        /// The argument.
        spec: String,
        /// What is wrong.
        message: String,
    },
    /// A SCENE argument that is neither a built-in, a manifest, nor an existing file.
    #[error("unknown scene `{spec}`: not a file; valid names: {valid}")]
    Unknown {
        /// The argument.
        spec: String,
        /// Comma-separated valid names.
        valid: String,
    },
}

/// A point light.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PointLight {
    /// Position (world units).
    pub position: Vec3,
    /// Radiant intensity (arbitrary units; shading scales by it).
    pub intensity: f32,
}

/// What loading read and dropped (printed by the CLI).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LoadStats {
    /// Triangles read after fan triangulation, zero-area ones included.
    pub triangles_read: usize,
    /// Zero-area triangles that were dropped: those whose edge cross product, computed in f64
    /// from the f32 vertex coordinates the OBJ reader gives (before the manifest's scale), is
    /// exactly zero ([`crate::geom::Triangle::area`] = 0). This is not the count of triangles
    /// collinear in the file's decimal coordinates: rounding them to f32 makes some exactly
    /// collinear triples non-collinear and others collinear (Sibenik: 11 exactly collinear in
    /// the decimals, 8 with the decimals parsed as f64, 7 here).
    pub zero_area_dropped: usize,
    /// Objects read: OBJ `o`/`g` groups, glTF node instances of a mesh, 1 for a PLY file.
    pub objects: usize,
    /// Primitives or faces skipped because they are not triangles: glTF primitives of mode points
    /// or lines (strips and fans are triangulated), PLY and OBJ faces with fewer than three
    /// vertices, OBJ polylines (`l`), points (`p`) and free-form curves and surfaces (`curv`,
    /// `curv2`, `surf`).
    #[serde(default)]
    pub ignored_primitives: usize,
    /// Other elements skipped: glTF materials, textures, images, samplers, cameras, skins,
    /// animations, morph targets, primitives without positions and meshes no node of the scene
    /// instances; PLY records of elements other than `vertex` and `face`; the other OBJ statements
    /// siroh does not read (free-form parameters such as `vp`, `cstype`, `parm`, display and
    /// rendering attributes, `call`, `csh`), not names, groups and material references.
    #[serde(default)]
    pub ignored_elements: usize,
    /// OBJ lines whose keyword is no OBJ statement (a typo such as `vv`, another program's
    /// extension): skipped and counted, the first's line in `first_unknown_line`.
    #[serde(default)]
    pub unknown_statements: usize,
    /// The line of the first of `unknown_statements`.
    #[serde(default)]
    pub first_unknown_line: Option<usize>,
    /// The box of the zero-area triangles dropped (empty when none), for
    /// [`LoadStats::precision_note`].
    #[serde(skip)]
    pub dropped_bounds: Aabb,
    /// Wall time to read and triangulate, milliseconds.
    pub load_ms: f64,
}

/// Where f32 rounding, not the file, makes triangles collapse: when the dropped triangles'
/// coordinates reach more than this many times the scene's extent (their f32 spacing is then more
/// than 2^-16 of it; centred scenes are near 2^-24).
const FAR_FROM_ORIGIN: f32 = 128.0;

impl LoadStats {
    /// Count triangle `t`, of zero area, as read and dropped ([`LoadStats::zero_area_dropped`]).
    pub fn drop_zero_area(&mut self, t: &Triangle) {
        self.zero_area_dropped += 1;
        self.dropped_bounds = self.dropped_bounds.union(t.bounds());
    }

    /// Why the zero-area triangles may have collapsed, when the cause is likely f32 rounding far
    /// from the origin rather than the file: the dropped triangles lie up to M from the origin,
    /// more than [`FAR_FROM_ORIGIN`] times the extent of everything read (`kept`: the box of the
    /// triangles kept), where f32 coordinates are spaced 2^(⌊log2 M⌋ − 23) apart.
    pub fn precision_note(&self, kept: &Aabb) -> Option<String> {
        let b = self.dropped_bounds;
        if self.zero_area_dropped == 0 || b.is_empty() {
            return None;
        }
        let m = b.min.abs().max(b.max.abs()).max_element();
        let all = b.union(*kept);
        let extent = (all.max - all.min).max_element();
        if !(m.is_finite() && m > FAR_FROM_ORIGIN * extent) {
            return None;
        }
        let spacing = 2f64.powi(m.log2().floor() as i32 - 23);
        let spacing = if spacing >= 1.0 {
            format!("{spacing}")
        } else {
            format!("{spacing:.2e}")
        };
        Some(format!(
            "f32 rounding: the dropped triangles lie up to {m:.2e} from the origin, where f32 coordinates are {spacing} apart, so triangles smaller than that collapse; move the mesh nearer the origin"
        ))
    }

    /// What loading skipped besides zero-area triangles, and [`LoadStats::precision_note`], each
    /// after ", " (empty when there is nothing to say): for the build summary and
    /// [`SceneError::Empty`].
    pub fn notes(&self, kept: &Aabb) -> String {
        let mut s = String::new();
        if self.ignored_primitives > 0 {
            s += &format!(
                ", {} non-triangle primitives ignored",
                self.ignored_primitives
            );
        }
        if self.ignored_elements > 0 {
            s += &format!(
                ", {} other elements ignored (not geometry: materials, cameras, free-form parameters, unused meshes, ...)",
                self.ignored_elements
            );
        }
        if self.unknown_statements > 0 {
            s += &format!(", {} unknown statement(s) skipped", self.unknown_statements);
            if let Some(line) = self.first_unknown_line {
                s += &format!(" (the first on line {line})");
            }
        }
        if let Some(n) = self.precision_note(kept) {
            s += ", ";
            s += &n;
        }
        s
    }
}

/// Whether `word` spells an infinity or a NaN (`inf`, `infinity`, `nan`, any case, a sign
/// allowed) rather than a finite number too large for f32 (`1e39`), which parses to infinity too.
pub fn spells_non_finite(word: &str) -> bool {
    let w = word.trim_start_matches(['+', '-']).to_ascii_lowercase();
    matches!(w.as_str(), "inf" | "infinity" | "nan")
}

/// The message for a vertex coordinate written as `written`: a finite number, beyond f32's
/// range (±3.4e38).
pub fn beyond_f32(written: &str) -> String {
    format!(
        "vertex coordinate `{}` is beyond f32's range (±3.4e38); siroh traces coordinates within ±2^36 (6.9e10): rescale the mesh",
        crate::text::escape_control(written)
    )
}

/// Where a scene came from.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum SceneSource {
    /// A built-in procedural scene.
    Builtin,
    /// A manifest (its origin) and the mesh file it names.
    Manifest {
        /// The manifest.
        manifest: PathBuf,
        /// The mesh file read.
        mesh: PathBuf,
    },
    /// A bare mesh file (default light and flight).
    File(PathBuf),
}

/// A loaded scene.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Name (built-in or manifest name, or the mesh file's stem).
    pub name: String,
    /// Where it came from.
    pub source: SceneSource,
    /// Triangles (zero-area ones dropped); the index is the primitive id.
    pub triangles: Vec<Triangle>,
    /// Per triangle: object (OBJ group, glTF node, or procedural part) id.
    pub object_ids: ObjectIds,
    /// Per triangle, per vertex normals, only when [`LoadOptions::normals`] asked for them.
    pub normals: Option<Vec<[Vec3; 3]>>,
    /// The point light.
    pub light: PointLight,
    /// The camera flight.
    pub flight: Flight,
    /// World up (unit axis).
    pub up: Vec3,
    /// Load statistics.
    pub stats: LoadStats,
}

impl Scene {
    /// Bounding box of all triangles (the scene box S of the metrics).
    pub fn bounds(&self) -> Aabb {
        self.triangles
            .iter()
            .fold(Aabb::EMPTY, |b, t| b.union(t.bounds()))
    }

    /// Per-triangle boxes, what the BVH builders take (each triangle is split on its box centre).
    pub fn boxes(&self) -> Vec<Aabb> {
        self.triangles.iter().map(|t| t.bounds()).collect()
    }

    /// Camera of frame `k` of `n` over the flight.
    pub fn camera(&self, k: usize, n: usize) -> Camera {
        self.flight.frame(k, n)
    }
}

/// Loading options.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LoadOptions {
    /// Keep vertex normals (OBJ `vn`, or geometric normals where absent; glTF and PLY files:
    /// geometric normals).
    pub normals: bool,
}

/// The object id of every triangle, stored as runs: the triangles of an object are consecutive
/// in every loader's output, so a scene holds a few bytes per object instead of four per triangle
/// (on 16 M triangles, 64 MB of the build's peak). Any sequence is representable; one whose ids
/// change at every triangle costs eight bytes per triangle.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ObjectIds {
    /// First triangle of each run, increasing (the first is 0).
    starts: Vec<u32>,
    /// Id of each run (neighbours differ).
    ids: Vec<u32>,
    /// Number of triangles.
    len: usize,
}

impl ObjectIds {
    /// An empty sequence.
    pub fn new() -> ObjectIds {
        ObjectIds::default()
    }

    /// Appends the id of the next triangle.
    pub fn push(&mut self, id: u32) {
        if self.ids.last() != Some(&id) {
            self.starts.push(self.len as u32);
            self.ids.push(id);
        }
        self.len += 1;
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Number of runs (consecutive triangles of one id).
    pub fn runs(&self) -> usize {
        self.ids.len()
    }

    /// The id of triangle `i`, `None` past the end.
    pub fn get(&self, i: usize) -> Option<u32> {
        if i >= self.len {
            return None;
        }
        let run = self.starts.partition_point(|&s| s as usize <= i) - 1;
        Some(self.ids[run])
    }

    /// Removes every id.
    pub fn clear(&mut self) {
        self.starts.clear();
        self.ids.clear();
        self.len = 0;
    }

    /// The ids, one per triangle, in order.
    pub fn iter(&self) -> impl Iterator<Item = u32> + '_ {
        self.ids.iter().enumerate().flat_map(move |(r, &id)| {
            let end = self.starts.get(r + 1).map_or(self.len, |&e| e as usize);
            std::iter::repeat_n(id, end - self.starts[r] as usize)
        })
    }

    /// Every id, one per triangle.
    pub fn to_vec(&self) -> Vec<u32> {
        self.iter().collect()
    }
}

impl FromIterator<u32> for ObjectIds {
    fn from_iter<I: IntoIterator<Item = u32>>(iter: I) -> ObjectIds {
        let mut o = ObjectIds::new();
        o.extend(iter);
        o
    }
}

impl Extend<u32> for ObjectIds {
    fn extend<I: IntoIterator<Item = u32>>(&mut self, iter: I) {
        for id in iter {
            self.push(id);
        }
    }
}

/// Triangles read from one mesh file, zero-area ones already dropped.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// Triangles with non-zero area, in file order.
    pub triangles: Vec<Triangle>,
    /// Per triangle: index of the object it came from ([`LoadStats::objects`]).
    pub object_ids: ObjectIds,
    /// Per triangle, per vertex: the file's vertex normal (OBJ), or the normalised geometric normal.
    /// `None` unless requested.
    pub normals: Option<Vec<[Vec3; 3]>>,
    /// What was read and dropped.
    pub stats: LoadStats,
}

impl Mesh {
    /// An empty mesh, with normals when `want_normals`.
    pub fn new(want_normals: bool) -> Mesh {
        Mesh {
            normals: want_normals.then(Vec::new),
            ..Mesh::default()
        }
    }

    /// Count triangle `t` of object `object` as read and keep it unless its area is zero (the
    /// f64 cross product of its f32 vertices is exactly 0, [`LoadStats::zero_area_dropped`]);
    /// normals, where kept, are the geometric normal.
    pub fn push(&mut self, t: Triangle, object: u32) {
        self.stats.triangles_read += 1;
        if t.area() == 0.0 {
            self.stats.drop_zero_area(&t);
            return;
        }
        self.triangles.push(t);
        self.object_ids.push(object);
        if let Some(normals) = self.normals.as_mut() {
            normals.push([t.unit_normal(); 3]);
        }
    }
}

/// The mesh file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ ([`obj`]).
    Obj,
    /// glTF 2.0, JSON (`.gltf`) or binary (`.glb`) ([`gltf`]).
    Gltf,
    /// PLY, ASCII or binary ([`ply`]).
    Ply,
}

impl MeshFormat {
    /// The format of `path` by its extension (case-insensitive): `.gltf`/`.glb`, `.ply`, and OBJ
    /// for anything else (`.obj` or none).
    pub fn of(path: &Path) -> MeshFormat {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "gltf" | "glb" => MeshFormat::Gltf,
            "ply" => MeshFormat::Ply,
            _ => MeshFormat::Obj,
        }
    }
}

/// Load the mesh file `path` in the format its extension names ([`MeshFormat::of`]).
pub fn load_mesh(path: &Path, want_normals: bool) -> Result<Mesh, SceneError> {
    match MeshFormat::of(path) {
        MeshFormat::Obj => obj::load_obj(path, want_normals),
        MeshFormat::Gltf => gltf::load_gltf(path, want_normals),
        MeshFormat::Ply => ply::load_ply(path, want_normals),
    }
}

/// The scene directory: `explicit` if given, else `$SIROH_SCENE_DIR` if set and non-empty.
pub fn scene_dir(explicit: Option<&Path>) -> Option<PathBuf> {
    explicit.map(Path::to_path_buf).or_else(|| {
        std::env::var_os(SCENE_DIR_ENV)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    })
}

/// One entry of [`catalog`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CatalogEntry {
    /// Name to pass as SCENE.
    pub name: String,
    /// True for built-in procedural scenes (always available).
    pub builtin: bool,
    /// For a manifest: its mesh, relative to the scene directory.
    pub mesh: Option<PathBuf>,
}

impl CatalogEntry {
    /// True when the scene can be loaded: built-in, or its mesh exists under `scene_dir`.
    pub fn available(&self, scene_dir: Option<&Path>) -> bool {
        match (&self.mesh, scene_dir) {
            (None, _) => self.builtin,
            (Some(mesh), Some(dir)) => dir.join(mesh).is_file(),
            (Some(_), None) => false,
        }
    }
}

/// Every built-in scene and every bundled manifest (whether or not its mesh is present).
pub fn catalog() -> Vec<CatalogEntry> {
    let builtins = procedural::BUILTINS.iter().map(|name| CatalogEntry {
        name: name.to_string(),
        builtin: true,
        mesh: None,
    });
    let manifests = manifest::BUNDLED.iter().map(|(name, _)| CatalogEntry {
        name: name.to_string(),
        builtin: false,
        mesh: Manifest::bundled(name).and_then(|m| m.ok()).map(|m| m.mesh),
    });
    builtins.chain(manifests).collect()
}

/// Load a scene from a SCENE argument (see the module docs). `scene_dir` overrides
/// `$SIROH_SCENE_DIR` for manifests. An empty scene is an error.
pub fn load(
    spec: &str,
    scene_dir_arg: Option<&Path>,
    opts: LoadOptions,
) -> Result<Scene, SceneError> {
    let scene = if let Some(sized) = procedural::build_sized(spec, opts) {
        sized.map_err(|message| SceneError::BadSize {
            spec: spec.to_string(),
            message,
        })?
    } else if let Some(scene) = procedural::build(spec, opts) {
        scene
    } else if let Some(manifest) = Manifest::bundled(spec) {
        load_manifest(&manifest?, scene_dir_arg, opts)?
    } else {
        let path = Path::new(spec);
        if !path.is_file() {
            let valid: Vec<String> = catalog().into_iter().map(|e| e.name).collect();
            return Err(SceneError::Unknown {
                spec: spec.to_string(),
                valid: format!(
                    "{}, forest:N (the forest tiled to N triangles, e.g. forest:4M) (or a path to an .obj, .gltf, .glb, .ply or .toml file)",
                    valid.join(", ")
                ),
            });
        }
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("toml"))
        {
            let manifest = Manifest::from_file(path)?;
            // A manifest file on disk names its mesh relative to its own folder where the mesh
            // is there, else to the scene directory (a copy of a bundled manifest).
            let own = path.parent().map(Path::to_path_buf).unwrap_or_default();
            let dir = if own.join(&manifest.mesh).is_file() {
                Some(own)
            } else {
                scene_dir(scene_dir_arg).or(Some(own))
            };
            load_manifest(&manifest, dir.as_deref(), opts)?
        } else {
            load_mesh_scene(path, opts)?
        }
    };
    if let Some(what) = out_of_range(&scene.triangles) {
        return Err(SceneError::OutOfRange {
            name: scene.name,
            what,
        });
    }
    if scene.triangles.is_empty() {
        let note = scene.stats.notes(&Aabb::EMPTY).replacen(", ", "; ", 1);
        return Err(SceneError::Empty {
            name: scene.name,
            read: scene.stats.triangles_read,
            dropped: scene.stats.zero_area_dropped,
            note,
        });
    }
    Ok(scene)
}

/// What puts `triangles` outside [`MAX_COORD`] and [`MIN_EXTENT`], if anything (an empty list is
/// in range: it is refused as empty).
pub fn out_of_range(triangles: &[Triangle]) -> Option<String> {
    let b = triangles
        .iter()
        .fold(Aabb::EMPTY, |b, t| b.union(t.bounds()));
    if b.min.abs().max(b.max.abs()).max_element() > MAX_COORD {
        // The first vertex past it, for the message.
        for (i, t) in triangles.iter().enumerate() {
            for v in &t.v {
                if let Some(c) = v.to_array().into_iter().find(|c| c.abs() > MAX_COORD) {
                    // Near the limit with every digit: 6.8719485e10 alone reads as below the
                    // 6.9e10 printed beside it, though it is 68719484928 > 2^36.
                    let exact = if c.abs() < 2.0 * MAX_COORD {
                        format!(
                            " (= {}, beyond 2^36 = {})",
                            f64::from(c),
                            f64::from(MAX_COORD)
                        )
                    } else {
                        String::new()
                    };
                    return Some(format!("vertex coordinate {c:e}{exact} of triangle {i}"));
                }
            }
        }
    }
    let extent = (b.max - b.min).max_element();
    (!triangles.is_empty() && extent < MIN_EXTENT)
        .then(|| format!("its largest extent is {extent:e}"))
}

/// Load a manifest's mesh from `scene_dir` (or `$SIROH_SCENE_DIR`) and apply its scale.
pub fn load_manifest(
    m: &Manifest,
    scene_dir_arg: Option<&Path>,
    opts: LoadOptions,
) -> Result<Scene, SceneError> {
    let dir = scene_dir(scene_dir_arg).ok_or_else(|| SceneError::NoSceneDir {
        name: m.name.clone(),
        mesh: m.mesh.clone(),
    })?;
    let mesh_path = dir.join(&m.mesh);
    let mut mesh = load_mesh(&mesh_path, opts.normals)?;
    if m.scale != 1.0 {
        for (i, t) in mesh.triangles.iter_mut().enumerate() {
            for v in &mut t.v {
                // In f64: a product beyond f32 is named with the numbers the user wrote.
                for c in v.to_array() {
                    let scaled = c as f64 * m.scale as f64;
                    if scaled.abs() > MAX_COORD as f64 {
                        return Err(SceneError::OutOfRange {
                            name: m.name.clone(),
                            what: format!(
                                "vertex coordinate {} of triangle {i} times the manifest's scale {} is {}",
                                crate::text::compact(c as f64),
                                crate::text::compact(m.scale as f64),
                                crate::text::compact(scaled)
                            ),
                        });
                    }
                }
                *v *= m.scale;
            }
        }
        let d = &mut mesh.stats.dropped_bounds;
        if !d.is_empty() {
            (d.min, d.max) = (d.min * m.scale, d.max * m.scale);
        }
    }
    let bounds = mesh
        .triangles
        .iter()
        .fold(Aabb::EMPTY, |b, t| b.union(t.bounds()));
    Ok(Scene {
        name: m.name.clone(),
        source: SceneSource::Manifest {
            manifest: m.origin.clone(),
            mesh: mesh_path,
        },
        triangles: mesh.triangles,
        object_ids: mesh.object_ids,
        normals: mesh.normals,
        light: m.light.unwrap_or_else(|| default_light(&bounds, m.up)),
        flight: m.flight.clone().unwrap_or_else(|| Flight {
            vfov_deg: m.vfov_deg,
            ..default_flight(&bounds, m.up)
        }),
        up: m.up,
        stats: mesh.stats,
    })
}

/// Load a bare mesh file (any [`MeshFormat`]) with a default light and flight
/// ([`default_light`], [`default_flight`]), Y up.
pub fn load_mesh_scene(path: &Path, opts: LoadOptions) -> Result<Scene, SceneError> {
    let mesh = load_mesh(path, opts.normals)?;
    let bounds = mesh
        .triangles
        .iter()
        .fold(Aabb::EMPTY, |b, t| b.union(t.bounds()));
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    Ok(Scene {
        name,
        source: SceneSource::File(path.to_path_buf()),
        triangles: mesh.triangles,
        object_ids: mesh.object_ids,
        normals: mesh.normals,
        light: default_light(&bounds, Vec3::Y),
        flight: default_flight(&bounds, Vec3::Y),
        up: Vec3::Y,
        stats: mesh.stats,
    })
}

/// A box at most this thin on an axis, relative to its largest extent, is a *flat* scene for the
/// default light and flight ([`flat_axis`]): a floor, a wall, a terrain of little relief.
pub const FLAT_SCENE_REL: f32 = 0.01;

/// A flat scene longer than this many times its width in its plane is flown along
/// ([`default_flight`]).
pub const STRIP_ASPECT: f32 = 4.0;

/// The thinnest axis of `bounds` when it is flat ([`FLAT_SCENE_REL`]), else `None` (also for an
/// empty box).
pub fn flat_axis(bounds: &Aabb) -> Option<usize> {
    if bounds.is_empty() {
        return None;
    }
    let e = bounds.extent();
    let k = (0..3)
        .min_by(|&i, &j| e[i].total_cmp(&e[j]))
        .expect("three axes");
    (e[k] <= FLAT_SCENE_REL * e.max_element() && e.max_element() > 0.0).then_some(k)
}

/// Light for a scene without a manifest: at the box centre, raised to 90% of its height along `up`;
/// for a flat scene ([`flat_axis`]) above its plane on the positive side of the thin axis, at 0.4
/// of the largest extent (inside a flat box it would lie in the plane, every shadow ray grazing).
pub fn default_light(bounds: &Aabb, up: Vec3) -> PointLight {
    if bounds.is_empty() {
        return PointLight {
            position: Vec3::ZERO,
            intensity: 1.0,
        };
    }
    let c = bounds.center();
    if let Some(k) = flat_axis(bounds) {
        let n = Vec3::AXES[k];
        let e = bounds.extent();
        return PointLight {
            position: c + n * (0.5 * e[k] + 0.4 * e.max_element()),
            intensity: 1.0,
        };
    }
    let h = bounds.extent().dot(up.abs());
    PointLight {
        position: c + up * (0.4 * h),
        intensity: 1.0,
    }
}

/// Flight for a scene without a manifest: an ellipse of half the box's horizontal half-extents around
/// its centre, looking at the centre, at a 60° vertical field of view (Y up assumed by the caller).
/// A flat scene ([`flat_axis`]) is seen from outside its plane instead (an ellipse in its plane
/// would look along it and see nothing): the same ellipse over the two other axes, lifted to
/// 0.6 of the largest extent on the positive side of the thin axis, each camera looking at the
/// plane's point opposite it (half its offset across the centre), at most 32° off the normal. A
/// flat scene more than [`STRIP_ASPECT`] times longer than wide in its plane (a road, a strip, a
/// line of objects) would be a sub-pixel sliver from that height: it is flown along instead, at
/// 0.6 of its width above its centre line, out and back along it (from −0.4 to +0.4 of its
/// length), each camera looking 30° ahead of straight down.
pub fn default_flight(bounds: &Aabb, up: Vec3) -> Flight {
    let (c, e) = if bounds.is_empty() {
        (Vec3::ZERO, Vec3::ONE)
    } else {
        // Thin axes are widened to a thousandth of the longest one, relative to the scene's
        // size (an absolute 1e-3 put the cameras of a scene smaller than that outside it).
        let ext = bounds.extent();
        (
            bounds.center(),
            ext.max(Vec3::splat((1e-3 * ext.max_element()).max(MIN_EXTENT))),
        )
    };
    if let Some(k) = flat_axis(bounds) {
        let n = Vec3::AXES[k];
        let (a, b) = (Vec3::AXES[(k + 1) % 3], Vec3::AXES[(k + 2) % 3]);
        let ext = bounds.extent();
        let (long, wide) = if ext.dot(a) >= ext.dot(b) {
            (a, b)
        } else {
            (b, a)
        };
        let (length, width) = (ext.dot(long), ext.dot(wide));
        if length > STRIP_ASPECT * width {
            let lift = n * (0.5 * ext[k] + 0.6 * width);
            // Out along +long and back along the same line: every key, and so every point of
            // the spline between them, lies on the centre line (keys off it by a fraction of the
            // width would swing the spline sideways by more than the width at the turns, the
            // segments being thousands of widths long). The turns are between keys 5 % of the
            // length apart: repeated keys make the spline's knot spacing vanish, and its f32
            // evaluation lost hundreds of units there.
            let keys = [
                (-0.4f32, 1.0f32),
                (0.0, 1.0),
                (0.4, 1.0),
                (0.35, -1.0),
                (0.0, -1.0),
                (-0.35, -1.0),
            ]
            .into_iter()
            .map(|(s, way)| {
                let along = long * (s * length);
                Keyframe {
                    position: c + along + lift,
                    look_at: c + along + long * (way * 0.35 * width),
                }
            })
            .collect();
            return Flight::new(keys, up, 60.0);
        }
        let lift = n * (0.5 * ext[k] + 0.6 * ext.max_element());
        let keys = (0..6)
            .map(|i| {
                let phi = i as f32 / 6.0 * std::f32::consts::TAU;
                let offset =
                    a * (0.25 * ext.dot(a) * phi.cos()) + b * (0.25 * ext.dot(b) * phi.sin());
                Keyframe {
                    position: c + offset + lift,
                    look_at: c - offset * 0.5,
                }
            })
            .collect();
        return Flight::new(keys, up, 60.0);
    }
    let (a, b) = (up.any_orthonormal_pair().0, up.any_orthonormal_pair().1);
    let keys = (0..6)
        .map(|i| {
            let phi = i as f32 / 6.0 * std::f32::consts::TAU;
            let offset =
                a * (0.25 * e.dot(a.abs()) * phi.cos()) + b * (0.25 * e.dot(b.abs()) * phi.sin());
            Keyframe {
                position: c + offset,
                look_at: c - offset * 0.5,
            }
        })
        .collect();
    Flight::new(keys, up, 60.0)
}

#[cfg(test)]
mod format_tests;
#[cfg(test)]
mod tests;
