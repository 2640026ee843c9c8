//! glTF and PLY loading: the same triangles from every format, what each reads and skips, and one
//! error naming the file and the element for each kind of bad input.

use std::path::{Path, PathBuf};

use base64::Engine as _;
use glam::Vec3;
use serde_json::json;

use super::ply::{write_ply, PlyEncoding};
use super::*;
use crate::geom::Triangle;

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("siroh-formats-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn bits(t: &[Triangle]) -> Vec<[u32; 9]> {
    t.iter()
        .map(|t| {
            let mut b = [0; 9];
            for (k, v) in t.v.iter().enumerate() {
                for a in 0..3 {
                    b[3 * k + a] = v[a].to_bits();
                }
            }
            b
        })
        .collect()
}

/// The room's triangles plus hard values: −0, denormals, huge and tiny coordinates, a zero-area
/// triangle (dropped by every loader) and one made zero-area only by f32 rounding.
fn hard_triangles() -> Vec<Triangle> {
    let mut t = procedural::build("room", LoadOptions::default())
        .unwrap()
        .triangles;
    let v = Vec3::new;
    t.push(Triangle::new(
        v(-0.0, 0.0, -0.0),
        v(1.0, -0.0, 0.0),
        v(0.0, 1.0, -0.0),
    ));
    t.push(Triangle::new(
        v(1e-40, 0.0, 0.0),
        v(0.0, 1e-42, 0.0),
        v(0.0, 0.0, 1e-39),
    ));
    t.push(Triangle::new(
        v(3e38, 0.0, 0.0),
        v(0.0, -3e38, 0.0),
        v(0.0, 0.0, 1e-7),
    ));
    t.push(Triangle::new(
        v(0.1, 0.2, 0.3),
        v(0.1, 0.2, 0.3),
        v(7.0, 8.0, 9.0),
    ));
    t.push(Triangle::new(
        v(1.0, 1.0, 1.0),
        v(2.0, 2.0, 2.0),
        v(3.0, 3.0, 3.0),
    ));
    t.push(Triangle::new(
        v(1e5 + 0.1, 0.3, -7.7),
        v(1e5, 1e-3, 2.5),
        v(-1e5, 0.7, 1.0 / 3.0),
    ));
    t
}

#[test]
fn the_same_scene_as_obj_gltf_glb_and_ply_loads_to_identical_triangles() {
    let tris = hard_triangles();
    let dir = temp_dir("same");
    let obj_path = dir.join("s.obj");
    obj::write_obj(
        &obj_path,
        &tris,
        &std::iter::repeat_n(0, tris.len()).collect(),
    )
    .unwrap();
    let reference = load_mesh(&obj_path, false).unwrap();
    assert_eq!(reference.stats.triangles_read, tris.len());
    assert_eq!(reference.stats.zero_area_dropped, 2);
    let kept: Vec<Triangle> = tris.iter().copied().filter(|t| t.area() > 0.0).collect();
    assert_eq!(bits(&reference.triangles), bits(&kept), "OBJ round trip");
    let mut paths = vec![dir.join("s.gltf"), dir.join("s.glb")];
    super::gltf::write_gltf(&paths[0], &tris).unwrap();
    super::gltf::write_gltf(&paths[1], &tris).unwrap();
    for (name, enc) in [
        ("s.ascii.ply", PlyEncoding::Ascii),
        ("s.le.ply", PlyEncoding::BinaryLittleEndian),
        ("s.be.ply", PlyEncoding::BinaryBigEndian),
    ] {
        let p = dir.join(name);
        write_ply(&p, &tris, enc).unwrap();
        paths.push(p);
    }
    for p in &paths {
        let m = load_mesh(p, true).unwrap();
        assert_eq!(
            bits(&m.triangles),
            bits(&reference.triangles),
            "{}",
            p.display()
        );
        assert_eq!(m.stats.triangles_read, reference.stats.triangles_read);
        assert_eq!(m.stats.zero_area_dropped, reference.stats.zero_area_dropped);
        assert_eq!(m.normals.as_ref().map(Vec::len), Some(m.triangles.len()));
        assert_eq!(
            (m.stats.ignored_primitives, m.stats.ignored_elements),
            (0, 0)
        );
        // As a SCENE argument the ±3e38 triangle is past the range the kernels certify: one
        // error naming it, whatever the format (`scene::MAX_COORD`).
        let e = load(p.to_str().unwrap(), None, LoadOptions::default()).unwrap_err();
        assert!(
            matches!(&e, SceneError::OutOfRange { what, .. } if what.contains("3e38")),
            "{}: {e}",
            p.display()
        );
        // Without it, the scene loads with the bare-file defaults.
        let in_range: Vec<Triangle> = reference
            .triangles
            .iter()
            .copied()
            .filter(|t| t.v.iter().all(|v| v.abs().max_element() < 1e30))
            .collect();
        let q = p.with_file_name(format!(
            "in-range-{}",
            p.file_name().unwrap().to_string_lossy()
        ));
        match MeshFormat::of(p) {
            MeshFormat::Obj => unreachable!("OBJ is the reference, not in `paths`"),
            MeshFormat::Gltf => super::gltf::write_gltf(&q, &in_range).unwrap(),
            MeshFormat::Ply => write_ply(&q, &in_range, PlyEncoding::BinaryBigEndian).unwrap(),
        }
        let s = load(q.to_str().unwrap(), None, LoadOptions::default()).unwrap();
        assert_eq!(bits(&s.triangles), bits(&in_range));
        assert_eq!(s.source, SceneSource::File(q.clone()));
    }
}

#[test]
fn a_manifest_may_name_a_gltf_or_ply_mesh() {
    let dir = temp_dir("manifest");
    let tris = procedural::build("room", LoadOptions::default())
        .unwrap()
        .triangles;
    for mesh in ["m.glb", "m.ply"] {
        if mesh.ends_with("glb") {
            super::gltf::write_gltf(&dir.join(mesh), &tris).unwrap();
        } else {
            write_ply(&dir.join(mesh), &tris, PlyEncoding::BinaryLittleEndian).unwrap();
        }
        let text = format!(
            "mesh = \"{mesh}\"\nup = \"y\"\nscale = 2.0\n[light]\nposition = [0.0, 1.0, 0.0]\n\
             [camera]\nvfov_deg = 50.0\n[[flight]]\nposition = [0.0, 1.0, 2.0]\nlook_at = [0.0, 0.0, 0.0]\n\
             [[flight]]\nposition = [1.0, 1.0, 2.0]\nlook_at = [0.0, 0.0, 0.0]\n"
        );
        let manifest = dir.join(format!("{mesh}.toml"));
        std::fs::write(&manifest, text).unwrap();
        let s = load(
            manifest.to_str().unwrap(),
            Some(&dir),
            LoadOptions::default(),
        )
        .unwrap();
        let direct = load_mesh(&dir.join(mesh), false).unwrap();
        assert_eq!(s.triangles.len(), direct.triangles.len(), "{mesh}");
        assert_eq!(
            s.triangles[0].v[1],
            direct.triangles[0].v[1] * 2.0,
            "{mesh}: scaled"
        );
    }
}

// ---- PLY ----

fn ply(tag: &str, bytes: &[u8]) -> PathBuf {
    let p = temp_dir("ply").join(format!("{tag}.ply"));
    std::fs::write(&p, bytes).unwrap();
    p
}

const PLY_QUAD: &str = "ply\r\nformat ascii 1.0\r\ncomment a quad, a line and a point\r\n\
element vertex 4\r\nproperty double x\r\nproperty float y\r\nproperty int z\r\n\
property uchar red\r\nelement face 3\r\nproperty list uchar int vertex_index\r\n\
element edge 2\r\nproperty int vertex1\r\nproperty int vertex2\r\nend_header\r\n\
0 0 0 255\r\n1 0 0 0\r\n1 1 0 7\r\n0 1 0 1\r\n4 0 1 2 3\r\n2 0 1\r\n1 3\r\n0 1\r\n1 2\r\n";

#[test]
fn ply_ascii_polygons_are_fan_triangulated_and_the_rest_counted() {
    let m = load_mesh(&ply("quad", PLY_QUAD.as_bytes()), false).unwrap();
    assert_eq!(m.triangles.len(), 2);
    assert_eq!(
        m.triangles[1].v,
        [Vec3::ZERO, Vec3::new(1.0, 1.0, 0.0), Vec3::Y]
    );
    assert_eq!(m.stats.ignored_primitives, 2, "the line and the point");
    assert_eq!(m.stats.ignored_elements, 2, "the edge records");
    assert_eq!(m.stats.objects, 1);
}

/// A binary PLY of the quad, in either byte order, with a leading uchar property and a
/// `vertex_indices` list counted by ushort.
fn binary_quad(big: bool, faces: &[&[i32]], vertex_count: usize) -> Vec<u8> {
    let mut b = format!(
        "ply\nformat binary_{}_endian 1.0\nelement vertex {vertex_count}\nproperty uchar flag\n\
         property float x\nproperty float y\nproperty float z\nelement face {}\n\
         property list ushort int vertex_indices\nend_header\n",
        if big { "big" } else { "little" },
        faces.len()
    )
    .into_bytes();
    let f = |x: f32| {
        if big {
            x.to_be_bytes()
        } else {
            x.to_le_bytes()
        }
    };
    for v in [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
    ] {
        b.push(9);
        for x in v {
            b.extend_from_slice(&f(x));
        }
    }
    for face in faces {
        let n = face.len() as u16;
        b.extend_from_slice(&if big {
            n.to_be_bytes()
        } else {
            n.to_le_bytes()
        });
        for &i in *face {
            b.extend_from_slice(&if big {
                i.to_be_bytes()
            } else {
                i.to_le_bytes()
            });
        }
    }
    b
}

#[test]
fn ply_binary_in_both_byte_orders() {
    for big in [false, true] {
        let m = load_mesh(&ply("bin", &binary_quad(big, &[&[0, 1, 2, 3]], 4)), false).unwrap();
        assert_eq!(m.triangles.len(), 2, "big endian {big}");
        assert_eq!(m.triangles[0].v[2], Vec3::new(1.0, 1.0, 0.0));
    }
}

/// Load `bytes` as `tag.ply`; the error must be one line naming the file and contain `expect`.
fn ply_error(tag: &str, bytes: &[u8], expect: &str) {
    let err = load_mesh(&ply(tag, bytes), false).unwrap_err();
    let msg = err.to_string();
    assert!(!msg.contains('\n'), "{tag}: {msg:?}");
    assert!(msg.contains(&format!("{tag}.ply")), "{tag}: {msg}");
    assert!(msg.contains(expect), "{tag}: expected {expect:?} in {msg}");
}

#[test]
fn ply_errors_name_the_file_and_the_line_or_element() {
    let q = PLY_QUAD;
    ply_error(
        "magic",
        b"plx\nformat ascii 1.0\nend_header\n",
        ":1: malformed line",
    );
    ply_error(
        "noend",
        b"ply\nformat ascii 1.0\nelement vertex 1\n",
        "no `end_header`",
    );
    ply_error(
        "format",
        q.replace("ascii 1.0", "ascii 2.0").as_bytes(),
        ":2: malformed line: format version `2.0`",
    );
    ply_error(
        "type",
        q.replace("property int z", "property integer z").as_bytes(),
        ":7: malformed line: unknown property type `integer`",
    );
    ply_error(
        "nox",
        q.replace("property double x", "property double w")
            .as_bytes(),
        "element `vertex` has no property `x`",
    );
    ply_error(
        "floatindex",
        q.replace("uchar int vertex_index", "uchar float vertex_index")
            .as_bytes(),
        "not a list of integers",
    );
    ply_error(
        "badvalue",
        q.replace("1 1 0 7", "1 one 0 7").as_bytes(),
        ":17: malformed line: vertex 2 property `y`: `one` is not a number",
    );
    ply_error(
        "range",
        q.replace("1 0 0 0", "1 0 0 256").as_bytes(),
        ":16: malformed line: vertex 1 property `red`: `256` is not in the range 0..=255",
    );
    ply_error(
        "short",
        q.replace("0 1 0 1", "0 1 0").as_bytes(),
        ":18: malformed line: vertex 3 property `red`: the line ends",
    );
    ply_error(
        "long",
        q.replace("2 0 1\r\n", "2 0 1 5\r\n").as_bytes(),
        ":20: malformed line: face 1: 1 value(s) after the end",
    );
    ply_error(
        "index",
        q.replace("4 0 1 2 3", "4 0 1 2 4").as_bytes(),
        "face 0: vertex index 4 out of range (4 vertices)",
    );
    ply_error(
        "negindex",
        q.replace("4 0 1 2 3", "4 0 -1 2 3").as_bytes(),
        "face 0: vertex index -1 out of range",
    );
    ply_error(
        "nan",
        q.replace("1 1 0 7", "1 nan 0 7").as_bytes(),
        "vertex 2: non-finite vertex coordinate y = NaN",
    );
    // Finite as written but beyond f32: named with the number written, not as "inf" (ASCII
    // float and double properties, a binary double).
    ply_error(
        "overflow",
        q.replace("1 1 0 7", "1e300 1 0 7").as_bytes(),
        "vertex 2 property `x`: vertex coordinate `1e300` is beyond f32's range (±3.4e38)",
    );
    ply_error(
        "overflow32",
        q.replace("1 1 0 7", "1 1e39 0 7").as_bytes(),
        "vertex 2 property `y`: vertex coordinate `1e39` is beyond f32's range (±3.4e38)",
    );
    ply_error(
        "inf",
        q.replace("1 1 0 7", "1 -inf 0 7").as_bytes(),
        "vertex 2: non-finite vertex coordinate y = -inf",
    );
    let mut doubles =
        b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty double x\n\
property double y\nproperty double z\nend_header\n"
            .to_vec();
    for x in [0.0f64, -1e39, 0.0] {
        doubles.extend_from_slice(&x.to_le_bytes());
    }
    ply_error(
        "overflow64",
        &doubles,
        "vertex 0 property `y`: vertex coordinate `-1e39` is beyond f32's range",
    );
    ply_error(
        "fewer",
        q.replace("1 2\r\n", "").as_bytes(),
        "edge 1: the file ends",
    );
    ply_error(
        "more",
        format!("{q}5 5\r\n").as_bytes(),
        "data after the last element",
    );
    // Binary offsets name the byte of the file, then of the data after the header.
    let header_len = |b: &[u8]| b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let mut truncated = binary_quad(false, &[&[0, 1, 2, 3]], 4);
    let header = header_len(&truncated);
    truncated.truncate(truncated.len() - 2);
    ply_error(
        "truncated",
        &truncated,
        &format!(
            "face 0 property `vertex_indices`: the file ends at byte {} (data byte {}) inside this record",
            truncated.len(),
            truncated.len() - header
        ),
    );
    let mut trailing = binary_quad(true, &[&[0, 1, 2, 3]], 4);
    let header = header_len(&trailing);
    trailing.push(0);
    ply_error(
        "trailing",
        &trailing,
        &format!(
            "data: 1 bytes after the last element, from byte {} (data byte {}):",
            trailing.len() - 1,
            trailing.len() - 1 - header
        ),
    );
    ply_error(
        "bigcount",
        &binary_quad(false, &[&[0, 1, 2]], 1 << 40),
        "vertex 5 property `x`: the file ends",
    );
    ply_error(
        "binindex",
        &binary_quad(false, &[&[0, 1, 2], &[3, 2, 9]], 4),
        "face 1: vertex index 9 out of range",
    );
}

// ---- glTF ----

/// A glTF document with `bin` as its one buffer (a data URI, unless the document names its own
/// buffer URI), written to `tag.gltf`.
fn gltf_file(tag: &str, mut doc: serde_json::Value, bin: &[u8]) -> PathBuf {
    let data = base64::engine::general_purpose::STANDARD.encode(bin);
    doc["asset"] = json!({ "version": "2.0" });
    if doc["buffers"].is_null() {
        doc["buffers"] = json!([{ "byteLength": bin.len() }]);
    }
    if doc["buffers"][0]["uri"].is_null() {
        doc["buffers"][0]["uri"] = format!("data:application/octet-stream;base64,{data}").into();
    }
    let p = temp_dir("gltf").join(format!("{tag}.gltf"));
    std::fs::write(&p, serde_json::to_vec(&doc).unwrap()).unwrap();
    p
}

/// Unit square corners (f32 LE), then u16 indices 0 1 2, 0 2 3 (one quad as two triangles).
fn square_bin() -> Vec<u8> {
    let mut b = Vec::new();
    for v in [
        [0f32, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
    ] {
        for x in v {
            b.extend_from_slice(&x.to_le_bytes());
        }
    }
    for i in [0u16, 1, 2, 0, 2, 3] {
        b.extend_from_slice(&i.to_le_bytes());
    }
    b
}

/// Views and accessors of [`square_bin`]: accessor 0 positions, 1 the six indices.
fn square_doc() -> serde_json::Value {
    json!({
        "bufferViews": [
            { "buffer": 0, "byteOffset": 0, "byteLength": 48 },
            { "buffer": 0, "byteOffset": 48, "byteLength": 12 }
        ],
        "accessors": [
            { "bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
              "min": [0, 0, 0], "max": [1, 1, 0] },
            { "bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR" }
        ],
        "meshes": [
            { "name": "square", "primitives": [
                { "attributes": { "POSITION": 0 }, "indices": 1 },
                { "attributes": { "POSITION": 0 }, "mode": 1 },
                { "attributes": { "POSITION": 0 }, "indices": 1, "mode": 5 },
                { "attributes": { "POSITION": 0 }, "mode": 6 }
            ] },
            { "primitives": [{ "attributes": { "POSITION": 0 }, "mode": 0 }] }
        ],
        "materials": [{ "name": "unused" }],
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [
            { "translation": [10, 0, 0], "children": [1] },
            { "name": "child", "mesh": 0, "scale": [2, 2, 2],
              "rotation": [0, 0, std::f64::consts::FRAC_1_SQRT_2, std::f64::consts::FRAC_1_SQRT_2] }
        ]
    })
}

#[test]
fn gltf_node_transforms_compose_and_strips_and_fans_become_triangles() {
    let m = load_mesh(&gltf_file("square", square_doc(), &square_bin()), false).unwrap();
    // Indexed list: 2; strip of the 6 indices 0 1 2 0 2 3: 4, (0 1 2), (1 0 2), (2 0 2), (0 3 2),
    // the third zero-area; fan of the 4 corners: 2.
    assert_eq!(m.stats.triangles_read, 8);
    assert_eq!(m.stats.zero_area_dropped, 1);
    assert_eq!(m.triangles.len(), 7);
    assert_eq!(
        m.stats.ignored_primitives, 2,
        "the lines and the points primitive"
    );
    // The material and mesh 1 (instanced by no node).
    assert_eq!(m.stats.ignored_elements, 2);
    assert_eq!(m.stats.objects, 1);
    // Corner (1, 1, 0): scaled by 2, turned 90° about z, moved by 10 in x: (8, 2, 0).
    let c = m.triangles[0].v[2];
    assert!((c - Vec3::new(8.0, 2.0, 0.0)).length() < 1e-5, "{c}");
    // Strip triangle 1 is (1, 0, 2) (glTF's order for odd i); fan triangle 0 is (1, 2, 0).
    let corner = |x: f32, y: f32| Vec3::new(10.0 - 2.0 * y, 2.0 * x, 0.0);
    let close = |got: [Vec3; 3], want: [Vec3; 3]| {
        for (g, w) in got.iter().zip(want) {
            assert!((*g - w).length() < 1e-5, "{got:?} vs {want:?}");
        }
    };
    close(
        m.triangles[3].v,
        [corner(1.0, 0.0), corner(0.0, 0.0), corner(1.0, 1.0)],
    );
    close(
        m.triangles[5].v,
        [corner(1.0, 0.0), corner(1.0, 1.0), corner(0.0, 0.0)],
    );
}

/// `EXT_mesh_gpu_instancing`: the mesh placed once per instance, each instance's translation,
/// rotation (FLOAT or normalized SHORT) and scale applied before the node's transform, one object
/// per instance; bad instance data is one error naming it. Before: one copy, silently.
#[test]
fn gltf_gpu_instancing_places_every_instance() {
    let mut bin = square_bin();
    let t_off = bin.len();
    // Translations (0,0,0), (5,0,0), (10,0,0); rotations: identity, 90° about z, identity.
    for v in [[0f32, 0.0, 0.0], [5.0, 0.0, 0.0], [10.0, 0.0, 0.0]] {
        for x in v {
            bin.extend_from_slice(&x.to_le_bytes());
        }
    }
    let r_off = bin.len();
    let h = (32767.0 * std::f64::consts::FRAC_1_SQRT_2).round() as i16;
    for q in [[0i16, 0, 0, 32767], [0, 0, h, h], [0, 0, 0, 32767]] {
        for x in q {
            bin.extend_from_slice(&x.to_le_bytes());
        }
    }
    let mut doc = square_doc();
    let mut views = doc["bufferViews"].as_array().unwrap().clone();
    views.push(json!({ "buffer": 0, "byteOffset": t_off, "byteLength": 36 }));
    views.push(json!({ "buffer": 0, "byteOffset": r_off, "byteLength": 24 }));
    doc["bufferViews"] = json!(views);
    let mut accs = doc["accessors"].as_array().unwrap().clone();
    accs.push(json!({ "bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC3" }));
    accs.push(json!({ "bufferView": 3, "componentType": 5122, "normalized": true, "count": 3, "type": "VEC4" }));
    doc["accessors"] = json!(accs);
    doc["meshes"] = json!([{ "primitives": [{ "attributes": { "POSITION": 0 }, "indices": 1 }] }]);
    doc["materials"] = json!([]);
    doc["nodes"] = json!([{ "mesh": 0, "translation": [0, 0, 7],
        "extensions": { "EXT_mesh_gpu_instancing": { "attributes": { "TRANSLATION": 2, "ROTATION": 3 } } } }]);
    doc["extensionsUsed"] = json!(["EXT_mesh_gpu_instancing"]);
    let m = load_mesh(&gltf_file("instanced", doc.clone(), &bin), false).unwrap();
    assert_eq!(m.triangles.len(), 6);
    assert_eq!(m.stats.objects, 3);
    let bounds = m
        .triangles
        .iter()
        .fold(crate::geom::Aabb::EMPTY, |b, t| b.union(t.bounds()));
    // The unit squares at x = 0 and 10, the turned one at x = 5 spans x 4..5, y 0..1; all at z 7.
    assert!(
        (bounds.min - Vec3::new(0.0, 0.0, 7.0)).length() < 1e-4,
        "{bounds:?}"
    );
    assert!(
        (bounds.max - Vec3::new(11.0, 1.0, 7.0)).length() < 1e-4,
        "{bounds:?}"
    );
    let turned = m.triangles[2].v;
    assert!(
        turned
            .iter()
            .any(|v| (*v - Vec3::new(4.0, 1.0, 7.0)).length() < 1e-4),
        "{turned:?}"
    );
    // Counts that disagree, and a rotation that is not VEC4: one error naming them.
    let mut bad = doc.clone();
    bad["accessors"][3]["count"] = json!(2);
    gltf_error(
        &gltf_file("instanced-count", bad, &bin),
        "EXT_mesh_gpu_instancing: ROTATION",
    );
    let mut bad = doc;
    bad["nodes"][0]["extensions"]["EXT_mesh_gpu_instancing"]["attributes"] =
        json!({ "ROTATION": 2 });
    gltf_error(&gltf_file("instanced-vec3", bad, &bin), "ROTATION");
}

#[test]
fn gltf_without_scenes_uses_every_root_node_and_reads_external_and_sparse_buffers() {
    let dir = temp_dir("gltf-ext");
    std::fs::write(dir.join("data file.bin"), square_bin()).unwrap();
    let doc = json!({
        "asset": { "version": "2.0" },
        "buffers": [{ "byteLength": 60, "uri": "data%20file.bin" }],
        "bufferViews": [
            { "buffer": 0, "byteOffset": 0, "byteLength": 48 },
            { "buffer": 0, "byteOffset": 48, "byteLength": 12 }
        ],
        "accessors": [
            { "bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
              "min": [0, 0, 0], "max": [1, 1, 0],
              "sparse": { "count": 1,
                "indices": { "bufferView": 1, "componentType": 5123, "byteOffset": 2 },
                "values": { "bufferView": 0, "byteOffset": 0 } } },
            { "bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR" }
        ],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": 0 }, "indices": 1 }] }],
        "nodes": [{ "mesh": 0 }, { "mesh": 0, "matrix": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,5,1] }]
    });
    let p = dir.join("ext.gltf");
    std::fs::write(&p, serde_json::to_vec(&doc).unwrap()).unwrap();
    let m = load_mesh(&p, false).unwrap();
    // Sparse: 2 bytes into the index view is index value 1, set to position 0's value, so corner 1
    // becomes (0, 0, 0) and the first triangle (0, 1, 2) has zero area, in both instances.
    assert_eq!(m.stats.triangles_read, 4);
    assert_eq!(m.stats.zero_area_dropped, 2);
    assert_eq!(m.stats.objects, 2);
    assert_eq!(m.object_ids.to_vec(), vec![0, 1]);
    assert_eq!(m.triangles[1].v[0].z, 5.0, "the matrix node");
}

/// Load `path`; the error must be one line naming the file and contain `expect`.
fn gltf_error(path: &Path, expect: &str) {
    let err = load_mesh(path, false).unwrap_err();
    let msg = err.to_string();
    assert!(!msg.contains('\n'), "{msg:?}");
    let name = path.file_name().unwrap().to_str().unwrap();
    assert!(msg.contains(name), "{msg}");
    assert!(msg.contains(expect), "expected {expect:?} in {msg}");
}

#[test]
fn gltf_errors_name_the_file_and_the_element() {
    let bin = square_bin();
    let with = |tag: &str, f: &dyn Fn(&mut serde_json::Value)| {
        let mut d = square_doc();
        f(&mut d);
        gltf_file(tag, d, &bin)
    };
    gltf_error(
        &with("index", &|d| {
            d["accessors"][1]["componentType"] = json!(5125)
        }),
        "mesh 0 \"square\" primitive 0: indices (accessor 1): 6 elements of 4 bytes",
    );
    let mut big_index = bin.clone();
    big_index[50] = 9;
    gltf_error(
        &gltf_file("oob", square_doc(), &big_index),
        "mesh 0 \"square\" primitive 0: indices[1]: vertex index 9 out of range (4 positions)",
    );
    let mut nan = bin.clone();
    nan[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
    gltf_error(
        &gltf_file("nan", square_doc(), &nan),
        "POSITION[1]: non-finite vertex coordinate",
    );
    gltf_error(
        &with("stride", &|d| d["bufferViews"][0]["byteStride"] = json!(16)),
        "POSITION (accessor 0): 4 elements of 12 bytes at byteOffset 0, stride 16 run past",
    );
    gltf_error(
        &with("type", &|d| {
            d["accessors"][0]["componentType"] = json!(5123)
        }),
        "POSITION: is U16 Vec3, not FLOAT VEC3",
    );
    gltf_error(
        &with("view", &|d| d["bufferViews"][1]["byteLength"] = json!(400)),
        "bufferView 1: byteOffset 48 + byteLength 400 run past the end of buffer 0 (60 bytes)",
    );
    gltf_error(
        &with("length", &|d| d["buffers"] = json!([{ "byteLength": 64 }])),
        "buffer 0: byteLength is 64 but its data holds 60 bytes",
    );
    gltf_error(
        &with("cycle", &|d| d["nodes"][1]["children"] = json!([0])),
        "is reached twice from the scene",
    );
    gltf_error(
        &with("quat", &|d| d["nodes"][1]["rotation"] = json!([0, 0, 0, 0])),
        "node 1 \"child\": rotation [0.0, 0.0, 0.0, 0.0] is not a usable quaternion",
    );
    // Node transforms glTF forbids: a matrix that is not affine, a matrix beside TRS.
    gltf_error(
        &with("projective", &|d| {
            d["nodes"][1] = json!({ "name": "child", "mesh": 0,
                "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0] })
        }),
        "node 1 \"child\": matrix is not affine: its bottom row is [0.0, 0.0, 0.0, 0.0], not [0, 0, 0, 1]",
    );
    gltf_error(
        &with("perspective", &|d| {
            d["nodes"][0] = json!({ "children": [1],
                "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, -1, 0, 0, 0, 1] })
        }),
        "matrix is not affine: its bottom row is [0.0, 0.0, -1.0, 1.0]",
    );
    gltf_error(
        &with("both", &|d| {
            d["nodes"][1]["matrix"] = json!([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 5, 1]);
        }),
        "node 1 \"child\": has both `matrix` and `rotation`, `scale`: a glTF node has a matrix or translation/rotation/scale, not both",
    );
    gltf_error(
        &with("both-t", &|d| {
            d["nodes"][0]["matrix"] = json!([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 5, 1]);
        }),
        "node 0: has both `matrix` and `translation`",
    );
    gltf_error(
        &with("huge", &|d| {
            d["nodes"][0]["scale"] = json!([1e38, 1e38, 1e38]);
            d["nodes"][1]["scale"] = json!([1e38, 1e38, 1e38]);
        }),
        "transformed vertex",
    );
    gltf_error(
        &with("badref", &|d| {
            d["meshes"][0]["primitives"][0]["indices"] = json!(7)
        }),
        "invalid glTF: Index out of bounds",
    );
    gltf_error(
        &with(
            "http",
            &|d| d["buffers"] = json!([{ "byteLength": 60, "uri": "https://example.com/a.bin" }]),
        ),
        "buffer 0: URI \"https://example.com/a.bin\" is not a relative file path",
    );
    // `gltf_file` writes version 2.0: set it after.
    let p = with("version", &|_| {});
    let mut doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    doc["asset"]["version"] = json!("3.0");
    std::fs::write(&p, serde_json::to_vec(&doc).unwrap()).unwrap();
    gltf_error(&p, "asset.version: \"3.0\" is not a glTF 2.x version");
    gltf_error(
        &with("absolute", &|d| {
            d["buffers"] = json!([{ "byteLength": 60, "uri": "/etc/passwd" }])
        }),
        "buffer 0: URI \"/etc/passwd\" is an absolute path",
    );
    gltf_error(
        &with("absolute-escaped", &|d| {
            d["buffers"] = json!([{ "byteLength": 60, "uri": "%2Fetc%2Fpasswd" }])
        }),
        "is an absolute path",
    );
    gltf_error(
        &with("missing", &|d| {
            d["buffers"] = json!([{ "byteLength": 60, "uri": "gone.bin" }])
        }),
        "gone.bin: No such file",
    );
    gltf_error(
        &with("required", &|d| d["extensionsRequired"] = json!(["KHR_draco_mesh_compression"])),
        "extensionsRequired[0] = \"KHR_draco_mesh_compression\": invalid glTF: Unsupported extension",
    );
    let p = temp_dir("gltf").join("json.gltf");
    std::fs::write(&p, b"{\"asset\": {\"version\": \"2.0\"}, \n\"nodes\": [}").unwrap();
    gltf_error(&p, "document: not glTF 2.0:");
    // A GLB whose buffer is the (absent) binary chunk.
    let mut doc = square_doc();
    doc["asset"] = json!({ "version": "2.0" });
    doc["buffers"] = json!([{ "byteLength": 60 }]);
    let p = temp_dir("gltf").join("nobin.glb");
    std::fs::write(
        &p,
        super::gltf::glb_container(serde_json::to_vec(&doc).unwrap(), Vec::new()),
    )
    .unwrap();
    gltf_error(
        &p,
        "buffer 0: refers to the GLB binary chunk, and the file has none",
    );
    let mut glb = super::gltf::glb_container(serde_json::to_vec(&doc).unwrap(), bin.clone());
    glb.truncate(glb.len() - 10);
    let p = temp_dir("gltf").join("short.glb");
    std::fs::write(&p, glb).unwrap();
    gltf_error(&p, "document: not glTF 2.0:");
}
