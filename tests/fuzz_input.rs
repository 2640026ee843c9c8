//! Bad input (issue 6, issue 19): seeded, deterministic property tests that feed random and
//! mutated OBJ text, glTF documents (JSON and GLB) and PLY files (ASCII and binary) to the scene
//! loader (through temporary files) and random primitive boxes — NaN, infinite, huge,
//! zero-extent, inverted — to the BVH builder. Expected, for every input: no panic, no hang (each
//! case runs on a worker thread under a time limit), an error that is one clear line, and, whenever
//! a build succeeds, a valid tree whose SAH, SIROH and exact costs are all finite.
//!
//! A failing case prints its index and seed; rerun one with `SIROH_FUZZ_CASE=INDEX`.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use glam::Vec3;
use siroh::bvh::{
    build, build_triangles, BuildConfig, BvhError, Effort, Heuristic, SplitSearch, MAX_DEPTH,
};
use siroh::geom::Aabb;
use siroh::scene::{self, LoadOptions, SceneError};

/// Cases whose input was accepted (a scene loaded, a tree built), per test, so that each test can
/// show it exercised the success path too and not only the errors.
static LOADED_RANDOM: AtomicUsize = AtomicUsize::new(0);
static LOADED_MUTATED: AtomicUsize = AtomicUsize::new(0);
static LOADED_GLTF_RANDOM: AtomicUsize = AtomicUsize::new(0);
static LOADED_GLTF_MUTATED: AtomicUsize = AtomicUsize::new(0);
static LOADED_PLY_RANDOM: AtomicUsize = AtomicUsize::new(0);
static LOADED_PLY_MUTATED: AtomicUsize = AtomicUsize::new(0);
static BUILT_BOXES: AtomicUsize = AtomicUsize::new(0);

/// Time one case may take before it counts as a hang (generous: the 2 cores are shared).
const CASE_LIMIT: Duration = Duration::from_secs(30);

/// SplitMix64: small, seedable, the same on every machine.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed)
    }
    fn u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (n > 0).
    fn below(&mut self, n: u64) -> u64 {
        self.u64() % n
    }
    fn f32(&mut self) -> f32 {
        (self.u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    fn chance(&mut self, p: f32) -> bool {
        self.f32() < p
    }
    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len() as u64) as usize]
    }
}

/// Run `cases` cases of `check` (given the case index) on a worker thread, in order; fail on the
/// first case that panics, returns an error, or runs past [`CASE_LIMIT`].
fn run_cases(what: &str, cases: usize, check: fn(usize) -> Result<(), String>) {
    let only: Option<usize> = std::env::var("SIROH_FUZZ_CASE")
        .ok()
        .and_then(|s| s.parse().ok());
    let (tx, rx) = mpsc::channel::<(usize, Result<(), String>)>();
    let worker = std::thread::spawn(move || {
        for i in 0..cases {
            if only.is_some_and(|o| o != i) {
                continue;
            }
            let r = catch_unwind(AssertUnwindSafe(|| check(i)))
                .unwrap_or_else(|_| Err("panicked (message above)".to_string()));
            if tx.send((i, r)).is_err() {
                return;
            }
        }
    });
    let start = Instant::now();
    let expected = if only.is_some() { 1 } else { cases };
    let mut last = None;
    for _ in 0..expected {
        match rx.recv_timeout(CASE_LIMIT) {
            Ok((i, Ok(()))) => last = Some(i),
            Ok((i, Err(e))) => panic!("{what} case {i}: {e} (rerun with SIROH_FUZZ_CASE={i})"),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                panic!("{what}: the case after {last:?} ran longer than {CASE_LIMIT:?}: a hang")
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                panic!("{what}: the worker stopped after case {last:?}")
            }
        }
    }
    worker.join().expect("worker finished");
    eprintln!(
        "{what}: {expected} cases in {:.1} s",
        start.elapsed().as_secs_f64()
    );
}

/// A number as an OBJ file might (mis)spell it.
fn number(rng: &mut Rng, hostile: f32) -> String {
    if !rng.chance(hostile) {
        return format!("{}", (rng.f32() - 0.5) * 20.0);
    }
    match rng.below(12) {
        0..=4 => format!("{}", (rng.f32() - 0.5) * 20.0),
        5 => rng
            .pick(&["0", "-0", "1", "-1", "0.5", "1e-3", "+2"])
            .to_string(),
        6 => rng
            .pick(&[
                "1e38", "-3.4e38", "3.5e38", "1e39", "-1e300", "1e-45", "1e-40", "1e-50",
            ])
            .to_string(),
        7 => rng
            .pick(&[
                "nan", "NaN", "-nan", "inf", "-inf", "+inf", "infinity", "Infinity",
            ])
            .to_string(),
        8 => rng
            .pick(&[
                "", "-", ".", "1.2.3", "0x10", "1e", "e5", "abc", "1,5", "--1", "١",
            ])
            .to_string(),
        9 => format!("{}", rng.u64() as i64),
        10 => format!("{:e}", f32::from_bits(rng.u64() as u32)),
        _ => format!("{}", rng.below(1000)),
    }
}

/// A face index reference in one of OBJ's forms, valid or not.
fn index(rng: &mut Rng, defined: usize, hostile: f32) -> String {
    let kind = if rng.chance(hostile) {
        rng.below(8)
    } else {
        rng.below(5)
    };
    let i = match kind {
        0..=3 => (rng.below(defined.max(1) as u64) + 1) as i64,
        4 => -((rng.below(defined.max(1) as u64) + 1) as i64),
        5 => 0,
        6 => *rng.pick(&[i64::MAX, i64::MIN, 4_294_967_296, -4_294_967_297, 99_999]),
        _ => defined as i64 + 1 + rng.below(3) as i64,
    };
    if !rng.chance(hostile) {
        return i.to_string();
    }
    match rng.below(6) {
        0 => format!("{i}/{i}"),
        1 => format!("{i}//{i}"),
        2 => format!("{i}/{i}/{i}"),
        3 if rng.chance(hostile) => format!("{i}/x"),
        _ => i.to_string(),
    }
}

/// Random OBJ text: lines drawn from OBJ's statements with random arguments, each statement,
/// number and index broken with probability `hostile`.
fn random_obj(rng: &mut Rng, hostile: f32) -> Vec<u8> {
    let mut out = Vec::new();
    let mut verts = 0usize;
    let lines = rng.below(60);
    let eol: &[u8] = if rng.chance(0.2) { b"\r\n" } else { b"\n" };
    if !rng.chance(hostile) {
        out.extend_from_slice(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n");
        verts = 3;
    }
    for _ in 0..lines {
        let kind = if rng.chance(hostile) {
            rng.below(16)
        } else {
            rng.below(11)
        };
        let line = match kind {
            0..=5 => {
                verts += 1;
                let n = if rng.chance(hostile) {
                    *rng.pick(&[2, 4, 6, 0])
                } else {
                    3
                };
                let xs: Vec<String> = (0..n).map(|_| number(rng, hostile)).collect();
                format!("v {}", xs.join(" "))
            }
            6..=8 => {
                let n = if rng.chance(hostile) {
                    *rng.pick(&[1, 2, 0])
                } else {
                    *rng.pick(&[3, 3, 4, 5, 8])
                };
                let xs: Vec<String> = (0..n).map(|_| index(rng, verts, hostile)).collect();
                format!("f {}", xs.join(" "))
            }
            9 => format!(
                "vn {} {} {}",
                number(rng, hostile),
                number(rng, hostile),
                number(rng, hostile)
            ),
            10 => format!("vt {} {}", number(rng, hostile), number(rng, hostile)),
            11 => rng
                .pick(&[
                    "o thing",
                    "g group a",
                    "s off",
                    "s 1",
                    "usemtl wood",
                    "mtllib missing.mtl",
                    "mtllib ../../../../etc/passwd",
                    "# a comment",
                    "",
                    "l 1 2",
                    "p 1",
                    "v 1 2 3 \\",
                    "\\",
                    "f",
                    "v",
                ])
                .to_string(),
            12 => {
                // Printable noise.
                let n = rng.below(40);
                (0..n)
                    .map(|_| (b' ' + rng.below(95) as u8) as char)
                    .collect()
            }
            13 => {
                // Arbitrary bytes, including invalid UTF-8 and NUL.
                let n = rng.below(30) as usize;
                out.extend((0..n).map(|_| rng.u64() as u8));
                String::new()
            }
            14 => format!("f {} {} {}", verts, verts, verts), // a point triangle
            _ => format!("v {} {} {}", "1".repeat(rng.below(400) as usize), 0, 0),
        };
        out.extend_from_slice(line.as_bytes());
        out.extend_from_slice(eol);
    }
    if rng.chance(0.1) {
        out.pop(); // no final newline
    }
    out
}

/// A valid OBJ using most of the format: positions, texture coordinates, normals, every index
/// form, negative indices, a quad, a pentagon, groups, smoothing, materials.
const VALID: &str = "\
mtllib scene.mtl
# a cube corner and a roof
o box
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
v 1 0 1
v 1 1 1
v 0 1 1
vt 0 0
vt 1 0
vt 1 1
vn 0 0 -1
vn 0 0 1
vn 1 0 0
usemtl wall
s 1
f 1/1/1 3/3/1 2/2/1
f 1//1 4//1 3//1
f 5/1 6/2 7/3 8/1
g side
f -8 -7 -3 -4
f 2 3 7 6
o roof
v 0.5 0.5 1.5
f 5 6 9
f -2 -3 -1
f 6 7 9 8 5
";

/// A mutation of `base`: byte flips, insertions, deletions, duplications, truncation, line swaps.
fn mutate(rng: &mut Rng, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..1 + rng.below(6) {
        if b.is_empty() {
            b.push(b'v');
        }
        let at = rng.below(b.len() as u64) as usize;
        match rng.below(9) {
            0 => b[at] = rng.u64() as u8,
            1 => b[at] ^= 1 << rng.below(8),
            2 => b.insert(at, *rng.pick(b"-./0123456789 \nvfen#\\\0")),
            3 => {
                let end = (at + 1 + rng.below(20) as usize).min(b.len());
                b.drain(at..end);
            }
            4 => {
                let end = (at + 1 + rng.below(40) as usize).min(b.len());
                let piece = b[at..end].to_vec();
                let to = rng.below(b.len() as u64) as usize;
                b.splice(to..to, piece);
            }
            5 => b.truncate(at),
            6 => {
                let word = rng.pick(&["nan", "inf", "-1", "0", "1e39", "99999999999", "/", "//"]);
                b.splice(at..at, word.bytes());
            }
            7 => {
                let mut lines: Vec<Vec<u8>> =
                    b.split(|&c| c == b'\n').map(<[u8]>::to_vec).collect();
                let n = lines.len() as u64;
                lines.swap(rng.below(n) as usize, rng.below(n) as usize);
                b = lines.join(&b'\n');
            }
            _ => {
                if b[at].is_ascii_digit() {
                    b[at] = b'0' + rng.below(10) as u8;
                }
            }
        }
    }
    b
}

fn temp_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("siroh-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// Every metric's cost of `bvh` is finite and non-negative.
fn costs_finite(bvh: &siroh::bvh::Bvh, cfg: &BuildConfig) -> Result<(), String> {
    let st = bvh.stats(cfg);
    let costs = [st.sah_cost, st.siroh_cost, st.exact_cost];
    if costs.iter().all(|c| c.is_finite() && *c >= 0.0) {
        Ok(())
    } else {
        Err(format!("non-finite or negative cost {costs:?} ({cfg:?})"))
    }
}

/// Load `bytes` as an OBJ file and check the outcome.
fn check_obj(case: usize, bytes: &[u8], normals: bool, loaded: &AtomicUsize) -> Result<(), String> {
    check_file(case, "obj", bytes, normals, loaded)
}

/// Load `bytes` as a file `case{case}.{ext}` and check the outcome: a one-line error naming the
/// file, or a scene of finite, non-zero-area triangles that every builder turns into a valid tree.
fn check_file(
    case: usize,
    ext: &str,
    bytes: &[u8],
    normals: bool,
    loaded: &AtomicUsize,
) -> Result<(), String> {
    let path = temp_dir().join(format!("case{case}.{ext}"));
    std::fs::write(&path, bytes).map_err(|e| e.to_string())?;
    let text = if ext == "obj" || ext == "gltf" || bytes.starts_with(b"ply\nformat ascii") {
        String::from_utf8_lossy(bytes).into_owned()
    } else {
        format!(
            "{} bytes: {:02x?}",
            bytes.len(),
            &bytes[..bytes.len().min(400)]
        )
    };
    let spec = path.to_str().ok_or("temp path is not UTF-8")?;
    let r = scene::load(spec, None, LoadOptions { normals });
    let out = match r {
        Err(e) => check_error(&e, &path),
        Ok(s) => {
            let finite = s
                .triangles
                .iter()
                .all(|t| t.v.iter().all(|v| v.is_finite()));
            if !finite {
                return Err(format!("loaded a non-finite vertex from:\n{text}"));
            }
            if s.triangles.is_empty() || s.triangles.iter().any(|t| t.area() <= 0.0) {
                return Err(format!(
                    "empty scene or zero-area triangle kept from:\n{text}"
                ));
            }
            if let Some(n) = &s.normals {
                if n.len() != s.triangles.len() {
                    return Err(format!(
                        "{} normals for {} triangles",
                        n.len(),
                        s.triangles.len()
                    ));
                }
            }
            let configs = [
                BuildConfig::default(),
                BuildConfig {
                    heuristic: Heuristic::Siroh,
                    split: SplitSearch::Sweep,
                    ..Default::default()
                },
                BuildConfig {
                    heuristic: Heuristic::Exact,
                    ..Default::default()
                },
            ];
            for cfg in &configs {
                let bvh = build_triangles(&s.triangles, cfg)
                    .map_err(|e| format!("loaded scene does not build: {e}"))?;
                costs_finite(&bvh, cfg)?;
            }
            loaded.fetch_add(1, Ordering::Relaxed);
            Ok(())
        }
    };
    std::fs::remove_file(&path).ok();
    out.map_err(|e| format!("{e}\ninput:\n{text}"))
}

/// A loader error is one line naming the file.
fn check_error(e: &SceneError, path: &Path) -> Result<(), String> {
    let msg = e.to_string();
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or_default();
    if msg.trim().is_empty() || msg.contains('\n') {
        return Err(format!("error is not one line: {msg:?}"));
    }
    if !msg.contains(stem) {
        return Err(format!("error does not name the file: {msg:?}"));
    }
    Ok(())
}

// ---- glTF ----

/// A valid glTF document using most of what the loader reads: two meshes (an indexed u16 list and
/// a u8 strip; a fan; a lines primitive), a node hierarchy with matrix and TRS transforms, a
/// sparse accessor, strides, a material and a camera. The buffer is returned apart.
fn valid_gltf() -> (serde_json::Value, Vec<u8>) {
    let mut bin = Vec::new();
    // 8 cube corners (96 bytes), interleaved with 4 bytes of padding each (stride 16): 128 bytes.
    for i in 0..8u32 {
        for a in 0..3 {
            bin.extend_from_slice(&(((i >> a) & 1) as f32).to_le_bytes());
        }
        bin.extend_from_slice(&[0; 4]);
    }
    // u16 indices, 12 (24 bytes) at 128.
    for i in [0u16, 1, 3, 0, 3, 2, 4, 6, 7, 4, 7, 5] {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    // u8 strip, 6 (at 152), padded to 160.
    bin.extend_from_slice(&[1, 5, 3, 7, 2, 6, 0, 0]);
    // Sparse: one u8 index (2) at 160, one VEC3 value at 164: 176 bytes.
    bin.extend_from_slice(&[2, 0, 0, 0]);
    for x in [0.5f32, 0.5, -0.25] {
        bin.extend_from_slice(&x.to_le_bytes());
    }
    let doc = serde_json::json!({
        "asset": { "version": "2.0", "generator": "fuzz" },
        "scene": 0,
        "scenes": [{ "nodes": [0, 3] }],
        "nodes": [
            { "name": "root", "translation": [1, 2, 3], "rotation": [0, 0.38268343, 0, 0.9238795],
              "children": [1, 2] },
            { "mesh": 0, "scale": [2, 1, 0.5] },
            { "mesh": 1, "matrix": [1, 0, 0, 0, 0, 0, 1, 0, 0, -1, 0, 0, 5, 0, 0, 1],
              "camera": 0 },
            { "mesh": 0 }
        ],
        "meshes": [
            { "name": "box", "primitives": [
                { "attributes": { "POSITION": 0 }, "indices": 1, "material": 0 },
                { "attributes": { "POSITION": 0 }, "mode": 1 }
            ] },
            { "primitives": [
                { "attributes": { "POSITION": 0 }, "indices": 2, "mode": 5 },
                { "attributes": { "POSITION": 3 }, "mode": 6 }
            ] }
        ],
        "accessors": [
            { "bufferView": 0, "componentType": 5126, "count": 8, "type": "VEC3",
              "min": [0, 0, 0], "max": [1, 1, 1] },
            { "bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR" },
            { "bufferView": 2, "componentType": 5121, "count": 6, "type": "SCALAR" },
            { "bufferView": 0, "componentType": 5126, "count": 5, "type": "VEC3",
              "min": [0, 0, -0.25], "max": [1, 1, 1],
              "sparse": { "count": 1,
                "indices": { "bufferView": 3, "componentType": 5121 },
                "values": { "bufferView": 3, "byteOffset": 4 } } }
        ],
        "bufferViews": [
            { "buffer": 0, "byteOffset": 0, "byteLength": 128, "byteStride": 16 },
            { "buffer": 0, "byteOffset": 128, "byteLength": 24 },
            { "buffer": 0, "byteOffset": 152, "byteLength": 6 },
            { "buffer": 0, "byteOffset": 160, "byteLength": 16 }
        ],
        "buffers": [{ "byteLength": bin.len() }],
        "materials": [{ "name": "grey" }],
        "cameras": [{ "type": "perspective", "perspective": { "yfov": 1.0, "znear": 0.1 } }]
    });
    (doc, bin)
}

/// `doc` with `bin` as a `data:` URI (`.gltf`), or as the GLB binary chunk.
fn gltf_bytes(mut doc: serde_json::Value, bin: &[u8], glb: bool) -> Vec<u8> {
    use base64::Engine as _;
    if glb {
        return siroh::scene::gltf::glb_container(serde_json::to_vec(&doc).unwrap(), bin.to_vec());
    }
    if doc["buffers"][0].is_object() && doc["buffers"][0]["uri"].is_null() {
        let data = base64::engine::general_purpose::STANDARD.encode(bin);
        doc["buffers"][0]["uri"] = format!("data:application/octet-stream;base64,{data}").into();
    }
    serde_json::to_vec_pretty(&doc).unwrap()
}

/// A JSON number as a hostile file might hold it.
fn json_number(rng: &mut Rng, ordinary: f64) -> serde_json::Value {
    match rng.below(8) {
        0 => serde_json::json!(-1),
        1 => serde_json::json!(0),
        2 => serde_json::json!(*rng.pick(&[1e9, 4294967295.0, 1.8e19, 1e39, -1e39, 0.5])),
        3 => serde_json::json!(u64::MAX),
        4 => serde_json::json!(rng.below(300)),
        5 => serde_json::json!("7"),
        6 => serde_json::Value::Null,
        _ => serde_json::json!(ordinary),
    }
}

/// The valid document with each numeric field (and some structure) broken with probability
/// `hostile`: offsets, lengths, strides, counts, component types, indices into every array,
/// modes, transforms, node children (cycles, shared children), sparse counts; and random bytes in
/// the buffer.
fn random_gltf(rng: &mut Rng, hostile: f32) -> (serde_json::Value, Vec<u8>) {
    let (mut doc, mut bin) = valid_gltf();
    fn walk(v: &mut serde_json::Value, rng: &mut Rng, hostile: f32) {
        match v {
            serde_json::Value::Object(map) => {
                for (_, x) in map.iter_mut() {
                    walk(x, rng, hostile);
                }
                if rng.chance(hostile / 4.0) {
                    let keys: Vec<String> = map.keys().cloned().collect();
                    if !keys.is_empty() {
                        map.remove(&keys[rng.below(keys.len() as u64) as usize]);
                    }
                }
            }
            serde_json::Value::Array(a) => {
                for x in a.iter_mut() {
                    walk(x, rng, hostile);
                }
                if rng.chance(hostile / 4.0) && !a.is_empty() {
                    let k = rng.below(a.len() as u64) as usize;
                    let dup = a[k].clone();
                    a.push(dup);
                }
            }
            serde_json::Value::Number(n) if rng.chance(hostile) => {
                let ordinary = n.as_f64().unwrap_or(0.0) + rng.below(3) as f64 - 1.0;
                *v = json_number(rng, ordinary);
            }
            serde_json::Value::String(s) if rng.chance(hostile / 2.0) => {
                *s = rng
                    .pick(&["VEC2", "MAT4", "SCALAR", "VEC3", "", "x", "2.0", "1.0"])
                    .to_string();
            }
            _ => {}
        }
    }
    walk(&mut doc, rng, hostile);
    if rng.chance(hostile) {
        // Cycles and shared children.
        let n = rng.below(4) as usize;
        doc["nodes"][n]["children"] = serde_json::json!([rng.below(4), rng.below(5)]);
    }
    if rng.chance(hostile) {
        let n = rng.below(bin.len() as u64 + 1) as usize;
        bin.truncate(n);
    }
    for _ in 0..(bin.len() as f32 * hostile / 8.0) as usize {
        if !bin.is_empty() {
            let at = rng.below(bin.len() as u64) as usize;
            bin[at] = if rng.chance(0.3) {
                0xFF
            } else {
                rng.u64() as u8
            };
        }
    }
    (doc, bin)
}

#[test]
fn random_gltf_documents_never_panic_or_hang() {
    let (doc, bin) = valid_gltf();
    for glb in [false, true] {
        let path = temp_dir().join(if glb { "valid.glb" } else { "valid.gltf" });
        std::fs::write(&path, gltf_bytes(doc.clone(), &bin, glb)).unwrap();
        let m = scene::load_mesh(&path, false).unwrap();
        // Box: 4 from node 1, 4 from node 3; strip 4, fan 3; the lines primitive ignored.
        assert_eq!(m.stats.triangles_read, 15, "{glb}");
        assert_eq!(m.stats.ignored_primitives, 1);
        assert_eq!(m.stats.objects, 3);
    }
    run_cases("random glTF", 1500, |i| {
        let mut rng = Rng::new(0x617F ^ ((i as u64) << 12));
        let hostile = *rng.pick(&[0.0, 0.01, 0.03, 0.1, 0.3]);
        let (doc, bin) = random_gltf(&mut rng, hostile);
        let glb = rng.chance(0.5);
        let bytes = gltf_bytes(doc, &bin, glb);
        let ext = if glb { "glb" } else { "gltf" };
        check_file(
            200_000 + i,
            ext,
            &bytes,
            rng.chance(0.5),
            &LOADED_GLTF_RANDOM,
        )
    });
    let loaded = LOADED_GLTF_RANDOM.load(Ordering::Relaxed);
    eprintln!("random glTF: {loaded} of 1500 loaded and built");
    assert!(loaded >= 200, "only {loaded} random glTF files loaded");
}

#[test]
fn mutated_gltf_bytes_never_panic_or_hang() {
    run_cases("mutated glTF", 1500, |i| {
        let mut rng = Rng::new(0x6C7B ^ ((i as u64) << 14));
        let (doc, bin) = valid_gltf();
        let (bytes, ext) = if rng.chance(0.5) {
            (mutate(&mut rng, &gltf_bytes(doc, &bin, false)), "gltf")
        } else {
            (mutate(&mut rng, &gltf_bytes(doc, &bin, true)), "glb")
        };
        check_file(
            300_000 + i,
            ext,
            &bytes,
            rng.chance(0.5),
            &LOADED_GLTF_MUTATED,
        )
    });
    let loaded = LOADED_GLTF_MUTATED.load(Ordering::Relaxed);
    eprintln!("mutated glTF: {loaded} of 1500 loaded and built");
    assert!(loaded >= 40, "only {loaded} mutated glTF files loaded");
}

// ---- PLY ----

/// A PLY element of a random header: name, count, properties (name, type, list count type).
type PlyElement = (String, u64, Vec<(String, String, Option<String>)>);

/// Random PLY: a header of random elements and properties (the vertex and face elements usually
/// present and well typed), then data in the chosen encoding, each piece broken with probability
/// `hostile`: type names, counts (too many, too few, huge), list lengths, indices, values (NaN,
/// out of range, not numbers), truncation and trailing bytes.
fn random_ply(rng: &mut Rng, hostile: f32) -> Vec<u8> {
    let encoding = *rng.pick(&["ascii", "binary_little_endian", "binary_big_endian"]);
    let types = [
        "char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int8", "uint8",
        "int16", "uint16", "int32", "uint32", "float32", "float64",
    ];
    let n_vertices = rng.below(12) as usize;
    let n_faces = rng.below(10) as usize;
    let mut elements: Vec<PlyElement> = Vec::new();
    let float_type = |rng: &mut Rng| rng.pick(&["float", "double", "float32", "int"]).to_string();
    let mut vprops = vec![
        ("x".to_string(), float_type(rng), None),
        ("y".to_string(), float_type(rng), None),
        ("z".to_string(), float_type(rng), None),
    ];
    if rng.chance(0.3) {
        vprops.insert(0, ("red".into(), "uchar".into(), None));
    }
    if rng.chance(0.2) {
        vprops.push(("nx".into(), "float".into(), None));
    }
    elements.push(("vertex".into(), n_vertices as u64, vprops));
    let index_type = rng
        .pick(&["int", "uint", "int32", "ushort", "uchar"])
        .to_string();
    let count_type = rng.pick(&["uchar", "uint8", "int", "ushort"]).to_string();
    let fname = rng.pick(&["vertex_indices", "vertex_index"]).to_string();
    elements.push((
        "face".into(),
        n_faces as u64,
        vec![(fname, index_type, Some(count_type))],
    ));
    if rng.chance(0.3) {
        elements.insert(
            rng.below(3) as usize,
            (
                "edge".into(),
                rng.below(4),
                vec![
                    ("vertex1".into(), "int".into(), None),
                    ("vertex2".into(), "int".into(), None),
                ],
            ),
        );
    }
    if rng.chance(0.1) {
        elements.swap(0, 1);
    }
    // Break the header.
    for e in elements.iter_mut() {
        if rng.chance(hostile) {
            e.1 = *rng.pick(&[0, 1, e.1 + 1, e.1.saturating_sub(1), 1 << 40, u64::MAX]);
        }
        for p in e.2.iter_mut() {
            if rng.chance(hostile) {
                p.1 = rng.pick(&types).to_string();
            }
            if rng.chance(hostile / 2.0) {
                p.1 = rng.pick(&["integer", "", "list", "float16"]).to_string();
            }
            if rng.chance(hostile / 2.0) {
                p.2 = if p.2.is_some() {
                    None
                } else {
                    Some("uchar".into())
                };
            }
            if rng.chance(hostile / 3.0) {
                p.0 = rng.pick(&["x", "w", "vertex_indices", "y"]).to_string();
            }
        }
    }
    let eol = if rng.chance(0.2) { "\r\n" } else { "\n" };
    let mut out = String::from("ply");
    out += eol;
    let version = if rng.chance(hostile / 2.0) {
        "2.0"
    } else {
        "1.0"
    };
    out += &format!("format {encoding} {version}{eol}comment fuzz{eol}");
    for (name, count, props) in &elements {
        out += &format!("element {name} {count}{eol}");
        for (pname, ty, list) in props {
            match list {
                Some(c) => out += &format!("property list {c} {ty} {pname}{eol}"),
                None => out += &format!("property {ty} {pname}{eol}"),
            }
        }
    }
    if rng.chance(hostile / 2.0) {
        out += &format!("bogus line{eol}");
    }
    if !rng.chance(hostile / 4.0) {
        out += &format!("end_header{eol}");
    }
    let mut bytes = out.into_bytes();
    let big = encoding == "binary_big_endian";
    // Data: written for the header's types where they parse, plausible values otherwise.
    let scalar = |rng: &mut Rng, ty: &str, value: f64, bytes: &mut Vec<u8>| {
        if encoding == "ascii" {
            let text = if rng.chance(hostile / 2.0) {
                rng.pick(&["nan", "inf", "x", "1e40", "-1", "256", "1.5", ""])
                    .to_string()
            } else if ty.starts_with("float") || ty == "double" {
                format!("{value}")
            } else {
                format!("{}", value.round() as i64)
            };
            bytes.extend_from_slice(text.as_bytes());
            bytes.push(b' ');
            return;
        }
        let mut b: Vec<u8> = match ty {
            "char" | "int8" => vec![value as i8 as u8],
            "uchar" | "uint8" => vec![value as u8],
            "short" | "int16" => (value as i16).to_le_bytes().to_vec(),
            "ushort" | "uint16" => (value as u16).to_le_bytes().to_vec(),
            "int" | "int32" => (value as i32).to_le_bytes().to_vec(),
            "uint" | "uint32" => (value as u32).to_le_bytes().to_vec(),
            "double" | "float64" => value.to_le_bytes().to_vec(),
            _ => (value as f32).to_le_bytes().to_vec(),
        };
        if rng.chance(hostile / 4.0) {
            for x in b.iter_mut() {
                *x = rng.u64() as u8;
            }
        }
        if big {
            b.reverse();
        }
        bytes.extend_from_slice(&b);
    };
    for (name, count, props) in &elements {
        for _ in 0..(*count).min(64) {
            for (_, ty, list) in props {
                match list {
                    Some(c) => {
                        let n = if rng.chance(hostile) {
                            *rng.pick(&[0, 1, 2, 200, 70000])
                        } else {
                            3 + rng.below(3)
                        };
                        scalar(rng, c, n as f64, &mut bytes);
                        for _ in 0..n.min(300) {
                            let i = if rng.chance(hostile) {
                                *rng.pick(&[-1.0, n_vertices as f64, 1e9])
                            } else {
                                rng.below(n_vertices.max(1) as u64) as f64
                            };
                            scalar(rng, ty, i, &mut bytes);
                        }
                    }
                    None => {
                        let v = if name == "vertex" {
                            (rng.f32() as f64 - 0.5) * 10.0
                        } else {
                            rng.below(n_vertices.max(1) as u64) as f64
                        };
                        scalar(rng, ty, v, &mut bytes);
                    }
                }
            }
            if encoding == "ascii" {
                bytes.pop();
                bytes.extend_from_slice(eol.as_bytes());
            }
        }
    }
    if rng.chance(hostile) {
        let n = rng.below(bytes.len() as u64 + 1) as usize;
        bytes.truncate(n);
    }
    if rng.chance(hostile / 2.0) {
        bytes.extend_from_slice(b"\n1 2 3\n");
    }
    bytes
}

#[test]
fn random_ply_files_never_panic_or_hang() {
    run_cases("random PLY", 1500, |i| {
        let mut rng = Rng::new(0x9717 ^ ((i as u64) << 10));
        let hostile = *rng.pick(&[0.0, 0.0, 0.02, 0.1, 0.3]);
        let bytes = random_ply(&mut rng, hostile);
        check_file(
            400_000 + i,
            "ply",
            &bytes,
            rng.chance(0.5),
            &LOADED_PLY_RANDOM,
        )
    });
    let loaded = LOADED_PLY_RANDOM.load(Ordering::Relaxed);
    eprintln!("random PLY: {loaded} of 1500 loaded and built");
    assert!(loaded >= 200, "only {loaded} random PLY files loaded");
}

/// The first 12 triangles of the room as PLY in encoding `k` (ASCII, binary LE, binary BE).
fn base_ply(k: usize) -> &'static [u8] {
    use siroh::scene::ply::{write_ply, PlyEncoding};
    static BASES: std::sync::OnceLock<Vec<Vec<u8>>> = std::sync::OnceLock::new();
    &BASES.get_or_init(|| {
        let tris = scene::load("room", None, LoadOptions::default())
            .unwrap()
            .triangles;
        [
            PlyEncoding::Ascii,
            PlyEncoding::BinaryLittleEndian,
            PlyEncoding::BinaryBigEndian,
        ]
        .iter()
        .enumerate()
        .map(|(k, &e)| {
            let p = temp_dir().join(format!("base{k}.ply"));
            write_ply(&p, &tris[..12], e).unwrap();
            std::fs::read(&p).unwrap()
        })
        .collect()
    })[k]
}

#[test]
fn mutated_ply_files_never_panic_or_hang() {
    for k in 0..3 {
        let path = temp_dir().join(format!("valid{k}.ply"));
        std::fs::write(&path, base_ply(k)).unwrap();
        assert_eq!(scene::load_mesh(&path, false).unwrap().triangles.len(), 12);
    }
    run_cases("mutated PLY", 1500, |i| {
        let mut rng = Rng::new(0x3AB1 ^ ((i as u64) << 18));
        let base = rng.below(3) as usize;
        let bytes = mutate(&mut rng, base_ply(base));
        check_file(
            500_000 + i,
            "ply",
            &bytes,
            rng.chance(0.5),
            &LOADED_PLY_MUTATED,
        )
    });
    let loaded = LOADED_PLY_MUTATED.load(Ordering::Relaxed);
    eprintln!("mutated PLY: {loaded} of 1500 loaded and built");
    assert!(loaded >= 100, "only {loaded} mutated PLY files loaded");
}

#[test]
fn random_obj_text_never_panics_or_hangs() {
    run_cases("random OBJ", 1500, |i| {
        let mut rng = Rng::new(0x0B1 ^ ((i as u64) << 8));
        let hostile = *rng.pick(&[0.0, 0.0, 0.01, 0.05, 0.3]);
        let bytes = random_obj(&mut rng, hostile);
        check_obj(i, &bytes, rng.chance(0.5), &LOADED_RANDOM)
    });
    let loaded = LOADED_RANDOM.load(Ordering::Relaxed);
    eprintln!("random OBJ: {loaded} of 1500 loaded and built");
    assert!(
        loaded >= 50,
        "only {loaded} random files loaded: the generator is too hostile"
    );
}

#[test]
fn mutated_obj_text_never_panics_or_hangs() {
    // The unmutated file loads.
    let path = temp_dir().join("valid.obj");
    std::fs::write(&path, VALID).unwrap();
    let s = scene::load(path.to_str().unwrap(), None, LoadOptions { normals: true }).unwrap();
    assert_eq!(s.triangles.len(), 13);
    run_cases("mutated OBJ", 1500, |i| {
        let mut rng = Rng::new(0x5EED ^ ((i as u64) << 16));
        let bytes = mutate(&mut rng, VALID.as_bytes());
        check_obj(100_000 + i, &bytes, rng.chance(0.5), &LOADED_MUTATED)
    });
    let loaded = LOADED_MUTATED.load(Ordering::Relaxed);
    eprintln!("mutated OBJ: {loaded} of 1500 loaded and built");
    assert!(loaded >= 150, "only {loaded} mutated files loaded");
}

/// A random corner coordinate: ordinary, huge, tiny, or not finite.
fn coord(rng: &mut Rng) -> f32 {
    match rng.below(20) {
        0..=11 => (rng.f32() - 0.5) * 100.0,
        12 => *rng.pick(&[f32::MAX, -f32::MAX, 1e38, -1e38, 3e37]),
        13 => *rng.pick(&[1e-40, -1e-45, f32::MIN_POSITIVE, 0.0, -0.0]),
        14 => (rng.f32() - 0.5) * 1e30,
        15 => *rng.pick(&[f32::NAN, f32::INFINITY, f32::NEG_INFINITY]),
        _ => (rng.f32() - 0.5) * 1e-5,
    }
}

/// A random primitive box: ordinary, point, segment, flat, huge, or broken.
fn random_box(rng: &mut Rng, bad_rate: f32) -> Aabb {
    let mut p = || Vec3::new(coord(rng), coord(rng), coord(rng));
    let (a, b) = (p(), p());
    let ordinary = Aabb::new(a.min(b), a.max(b));
    let finite = |v: Vec3| {
        Vec3::new(
            if v.x.is_finite() { v.x } else { 1.0 },
            if v.y.is_finite() { v.y } else { 2.0 },
            if v.z.is_finite() { v.z } else { 3.0 },
        )
    };
    let (fa, fb) = (finite(a), finite(b));
    let lo = fa.min(fb);
    let hi = fa.max(fb);
    let kind = rng.below(10);
    if rng.chance(bad_rate) {
        return match kind % 3 {
            0 => ordinary,                // may hold NaN/inf
            1 => Aabb::new(hi, lo - 1.0), // inverted
            _ => Aabb::EMPTY,             // empty
        };
    }
    match kind {
        0 => Aabb::new(lo, lo),                                        // a point
        1 => Aabb::new(lo, Vec3::new(hi.x, lo.y, lo.z)),               // a segment
        2 => Aabb::new(lo, Vec3::new(hi.x, hi.y, lo.z)),               // flat
        3 => Aabb::new(Vec3::splat(-f32::MAX), Vec3::splat(f32::MAX)), // everything
        _ => Aabb::new(lo, hi),
    }
}

#[test]
fn random_boxes_never_panic_hang_or_cost_non_finite() {
    run_cases("random boxes", 600, |i| {
        let mut rng = Rng::new(0xB0C5 ^ ((i as u64) << 20));
        let size = *rng.pick(&[2, 10, 100, 400]);
        let n = 1 + rng.below(size) as usize;
        let bad_rate = *rng.pick(&[0.0, 0.0, 0.0, 0.01, 0.2]);
        let boxes: Vec<Aabb> = (0..n).map(|_| random_box(&mut rng, bad_rate)).collect();
        let heuristic = *rng.pick(&Heuristic::ALL);
        let split = if rng.chance(0.5) {
            SplitSearch::Sweep
        } else {
            SplitSearch::Binned {
                bins: *rng.pick(&[2, 3, 8, 32, 256]),
            }
        };
        let min_leaf = 1 + rng.below(4) as u32;
        let max_depth = *rng.pick(&[1, 4, 16, MAX_DEPTH]);
        // Lookahead applies to SAH and SIROH, at fewer levels than the depth cap.
        let lookahead = if matches!(heuristic, Heuristic::Sah | Heuristic::Siroh) && rng.chance(0.3)
        {
            (*rng.pick(&[1, 3, 40])).min(max_depth - 1)
        } else {
            0
        };
        let cfg = BuildConfig {
            rays: None,
            heuristic,
            split,
            ct: *rng.pick(&[0.0, 1.0, 3.0, 1e-6]),
            ci: *rng.pick(&[1.0, 0.25, 10.0]),
            min_leaf,
            max_leaf: min_leaf + rng.below(12) as u32,
            max_depth,
            optimize: rng.below(2) == 0,
            optimize_effort: *rng.pick(&[Effort::Full, Effort::Fast]),
            exact_everywhere: rng.below(4) == 0,
            lookahead,
        };
        // A box is split on its centre (min + max) / 2: a box whose sum overflows is bad too.
        let first_bad = boxes.iter().position(|b| {
            let c = (b.min + b.max) * 0.5;
            b.is_empty() || !b.min.is_finite() || !b.max.is_finite() || !c.is_finite()
        });
        match (build(&boxes, &cfg), first_bad) {
            (Ok(bvh), None) => {
                bvh.validate(&boxes)?;
                costs_finite(&bvh, &cfg)?;
                BUILT_BOXES.fetch_add(1, Ordering::Relaxed);
                Ok(())
            }
            (Err(BvhError::BadPrimitive { index, .. }), Some(bad)) if index == bad => Ok(()),
            (Err(e), bad) => Err(format!("build error {e} (first bad primitive {bad:?})")),
            (Ok(_), Some(bad)) => Err(format!("built over bad primitive {bad}: {:?}", boxes[bad])),
        }
    });
    let built = BUILT_BOXES.load(Ordering::Relaxed);
    eprintln!("random boxes: {built} of 600 built");
    assert!(built >= 300, "only {built} box sets built");
}

#[test]
fn out_of_range_build_configs_are_errors() {
    let boxes = [Aabb::new(Vec3::ZERO, Vec3::ONE); 3];
    let ok = BuildConfig::default();
    let bad = [
        BuildConfig { ct: f64::NAN, ..ok },
        BuildConfig { ct: -1.0, ..ok },
        BuildConfig { ct: 1e300, ..ok },
        BuildConfig { ct: 1e-320, ..ok },
        BuildConfig { ci: 0.0, ..ok },
        BuildConfig { ci: 1e308, ..ok },
        BuildConfig { ci: 1e-300, ..ok },
        BuildConfig {
            ci: f64::INFINITY,
            ..ok
        },
        BuildConfig { min_leaf: 0, ..ok },
        BuildConfig {
            min_leaf: 4,
            max_leaf: 3,
            ..ok
        },
        BuildConfig { max_depth: 0, ..ok },
        BuildConfig {
            lookahead: MAX_DEPTH,
            ..ok
        },
        BuildConfig {
            heuristic: Heuristic::Exact,
            lookahead: 1,
            ..ok
        },
        BuildConfig {
            max_depth: MAX_DEPTH + 1,
            ..ok
        },
        BuildConfig {
            split: SplitSearch::Binned { bins: 1 },
            ..ok
        },
        BuildConfig {
            split: SplitSearch::Binned { bins: 257 },
            ..ok
        },
    ];
    for cfg in bad {
        match build(&boxes, &cfg) {
            Err(e @ BvhError::InvalidConfig { .. }) => {
                assert!(e.to_string().contains("out of range"), "{e}")
            }
            other => panic!("{cfg:?}: {:?}", other.map(|b| b.nodes.len())),
        }
    }
}

/// Inputs of the two kinds the fuzzing found panicking the loader (before the fix in
/// `src/scene/obj.rs`), as fixed regression cases. Expected: a clear out-of-range error naming the file and line.
#[test]
fn indices_that_used_to_panic_are_clear_errors() {
    let cases = [
        // tobj multiplied this texture-coordinate index by 2 unchecked (overflow panic).
        (
            "vt_overflow",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/9223372036854775807\n",
        ),
        // `-index` of i64::MIN overflowed in the line scanner.
        (
            "neg_min",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1 2 -9223372036854775808\n",
        ),
    ];
    for (tag, text) in cases {
        let path = temp_dir().join(format!("{tag}.obj"));
        std::fs::write(&path, text).unwrap();
        let err = scene::load(path.to_str().unwrap(), None, LoadOptions::default())
            .err()
            .unwrap_or_else(|| panic!("{tag}: loaded"));
        assert!(
            matches!(err, SceneError::IndexOutOfRange { line: 5, .. }),
            "{tag}: {err:?}"
        );
        assert!(err.to_string().contains(&format!("{tag}.obj:5")), "{err}");
    }
}
