//! Scene tests: OBJ error handling, the real scenes against PROVENANCE.md, manifests, procedural
//! scenes and flights.

use std::path::{Path, PathBuf};

use super::*;

/// A fresh temporary directory for one test.
fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("siroh-scene-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_obj(tag: &str, text: &str) -> PathBuf {
    let path = temp_dir(tag).join(format!("{tag}.obj"));
    std::fs::write(&path, text).unwrap();
    path
}

const QUAD: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";

#[test]
fn obj_quad_is_fan_triangulated() {
    let path = write_obj("quad", QUAD);
    let mesh = obj::load_obj(&path, true).unwrap();
    assert_eq!(mesh.triangles.len(), 2);
    assert_eq!(mesh.stats.triangles_read, 2);
    assert_eq!(mesh.stats.zero_area_dropped, 0);
    let total: f64 = mesh.triangles.iter().map(|t| t.area()).sum();
    assert!((total - 1.0).abs() < 1e-12);
    // No `vn` in the file: normals fall back to the geometric normal (+z).
    let normals = mesh.normals.unwrap();
    assert!(normals
        .iter()
        .flatten()
        .all(|n| (*n - Vec3::Z).length() < 1e-6));
}

/// A UTF-8 byte-order mark is skipped (the first line is still read); comments and names that
/// are not UTF-8 are read lossily; any other line that is not UTF-8 is an error naming it;
/// polylines (`l`, of any length) and points (`p`) are skipped and counted, never triangulated,
/// and the lines after them keep their numbers.
#[test]
fn obj_byte_order_mark_non_utf8_text_polylines_and_points() {
    let dir = temp_dir("bytes");
    let load = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        obj::load_obj(&p, false)
    };
    let mut bom = b"\xEF\xBB\xBF".to_vec();
    bom.extend_from_slice(QUAD.as_bytes());
    let m = load("bom.obj", &bom).unwrap();
    let plain = load("plain.obj", QUAD.as_bytes()).unwrap();
    assert_eq!(
        m.triangles, plain.triangles,
        "BOM: the first vertex is kept"
    );
    let named = b"# caf\xE9\no gr\xFCn\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\ng \xFF\nf 1 2 3 4\n";
    let m = load("latin1.obj", named).unwrap();
    assert_eq!(m.triangles, plain.triangles);
    let e = load("bad.obj", b"v 0 0 0\nv 1 0 0\nv 0 1\xE9 0\nf 1 2 3\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bad.obj:3:") && e.contains("not UTF-8") && e.contains("0xE9"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "{e}");
    let lines = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nl 1 2 3 4\nl 1 2\np 1 2 3\nf 1 2 3\nf 1 2 9\n";
    let e = load("lines.obj", lines.as_bytes()).unwrap_err().to_string();
    assert!(e.contains("lines.obj:9:") && e.contains("index 9"), "{e}");
    let m = load("lines-ok.obj", lines.replace("f 1 2 9\n", "").as_bytes()).unwrap();
    assert_eq!(m.triangles.len(), 1, "the face alone");
    assert_eq!(
        m.stats.ignored_primitives, 3,
        "two polylines and a point element"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// What is not triangle geometry is skipped and counted, never silently: faces of one or two
/// vertices (as PLY's), free-form statements, and lines whose keyword is no OBJ statement (a typo
/// such as `vv`: counted with its line, since it shifts every later index). Upper-case keywords
/// and a byte-order mark after the file's start are one clear error naming the line.
#[test]
fn obj_short_faces_and_unknown_statements_are_counted() {
    let dir = temp_dir("counted");
    let load = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        obj::load_obj(&p, false)
    };
    let m = load(
        "f2c.obj",
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2\nfoo bar\nvv 1 2 3\nf 3\n",
    )
    .unwrap();
    assert_eq!(m.triangles.len(), 1);
    assert_eq!(m.stats.ignored_primitives, 2, "f 1 2 and f 3");
    assert_eq!(m.stats.unknown_statements, 2, "foo and vv");
    assert_eq!(m.stats.first_unknown_line, Some(6));
    let m = load(
        "freeform.obj",
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nvp 0.5\ncstype bspline\ndeg 3\ncurv 0 1 1 2 3\nparm u 0 1\nend\nf 1 2 3\n",
    )
    .unwrap();
    assert_eq!(m.triangles.len(), 1);
    assert_eq!(m.stats.ignored_primitives, 1, "curv");
    assert_eq!(m.stats.ignored_elements, 5, "vp, cstype, deg, parm, end");
    assert_eq!(m.stats.unknown_statements, 0);
    // Nothing but a two-vertex face: "no triangles" says what was skipped.
    let p = dir.join("f2only.obj");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\nvv 0 0 0\n").unwrap();
    let e = super::load(p.to_str().unwrap(), None, LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "scene `f2only` has no triangles (0 read, 0 zero-area dropped; 1 non-triangle primitives ignored, 1 unknown statement(s) skipped (the first on line 5))"
    );
    for (name, text, expect) in [
        (
            "upper.obj",
            "V 0 0 0\nV 1 0 0\nV 0 1 0\nF 1 2 3\n",
            "upper.obj:1: malformed line: `V` is not an OBJ statement: keywords are lower case (`v`)",
        ),
        (
            "upperf.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nFace 1 2 3\nF 1 2 3\n",
            "upperf.obj:5: malformed line: `F` is not an OBJ statement",
        ),
        (
            "doublebom.obj",
            "\u{feff}\u{feff}v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
            "doublebom.obj:1: malformed line: a byte-order mark (U+FEFF) where only the file's first bytes may hold one",
        ),
        (
            "laterbom.obj",
            "v 0 0 0\n\u{feff}v 1 0 0\nv 0 1 0\nf 1 2 3\n",
            "laterbom.obj:2: malformed line: a byte-order mark",
        ),
    ] {
        let e = load(name, text).unwrap_err().to_string();
        assert!(e.starts_with(&dir.join(name).display().to_string()), "{e}");
        assert!(e.contains(expect), "{e}");
        assert!(!e.contains('\n'), "{e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// OBJ as the format allows it reads as the plain file does: comments after a statement's values,
/// `\` line continuations, and lines ended by a lone CR (classic Mac OS) or CRLF; line numbers in
/// errors stay those of the file. Names and comments do not continue (a path may end in `\`).
#[test]
fn obj_inline_comments_continuations_and_cr_line_ends() {
    let dir = temp_dir("variants");
    let load = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        obj::load_obj(&p, false)
    };
    let plain = load("plain.obj", QUAD).unwrap();
    for (name, text) in [
        (
            "inline.obj",
            "v 0 0 0 # origin\nv 1 0 0#x\nv 1 1 0\t# corner\nv 0 1 0\nf 1 2 3 4 # the quad\n",
        ),
        (
            "continued.obj",
            "v 0 0 \\\n0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 \\\n 2 \\  \n3 4\n",
        ),
        ("cr.obj", "v 0 0 0\rv 1 0 0\rv 1 1 0\rv 0 1 0\rf 1 2 3 4\r"),
        (
            "crlf.obj",
            "v 0 0 0\r\nv 1 0 0\r\nv 1 1 0\r\nv 0 1 0\r\nf 1 2 3 4\r\n",
        ),
        (
            "named.obj",
            &format!("o part#1 \\\nmtllib C:\\models\\\n{QUAD}"),
        ),
        ("comment.obj", &format!("# a comment ends with \\\n{QUAD}")),
        // A no-break space separates words as tobj reads them (Unicode white space).
        ("nbsp.obj", &QUAD.replacen("v 0", "v\u{a0}0", 1)),
    ] {
        let m = load(name, text).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(m.triangles, plain.triangles, "{name}");
        assert_eq!(m.stats.unknown_statements, 0, "{name}");
    }
    // Line numbers after continued lines and lone CRs are the file's.
    for (name, text, line) in [
        ("cont-err.obj", "v 0 0 \\\n0\nv 1 0 0\nv 1 x 0\n", 4),
        ("cr-err.obj", "v 0 0 0\rv 1 0 0\rv 1 1 0\rf 1 2 7\r", 4),
        (
            "mixed-err.obj",
            "v 0 0 0\r\nv 1 0 0\rv 1 1 0\nf 1 2 \\\r\n9\n",
            4,
        ),
    ] {
        let e = load(name, text).unwrap_err().to_string();
        assert!(e.contains(&format!("{name}:{line}:")), "{e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Input quoted in an error has its control characters escaped (a NUL byte once went to the
/// terminal raw).
#[test]
fn obj_errors_escape_control_characters() {
    let path = write_obj("nul", "v 0 0 0\nv 1 0 0\0\nv 0 1 0\nf 1 2 3\n");
    let e = obj::load_obj(&path, false).unwrap_err().to_string();
    assert!(
        e.ends_with("nul.obj:2: malformed line: `0\\0` is not a number"),
        "{e}"
    );
    assert!(!e.chars().any(|c| c.is_control()), "{e:?}");
    let path = write_obj("esc", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 \x1b[31m3\n");
    let e = obj::load_obj(&path, false).unwrap_err().to_string();
    assert!(e.contains("`\\x1b[31m3` is not an integer"), "{e}");
}

/// A finite coordinate beyond f32's range is named as written, with the reason, not as "inf";
/// NaN and infinities written as such stay "non-finite".
#[test]
fn obj_coordinates_beyond_f32_are_named_as_written() {
    let path = write_obj("big39", "v 0 0 0\nv 1e39 0 0\nv 0 1 0\nf 1 2 3\n");
    let e = obj::load_obj(&path, false).unwrap_err().to_string();
    assert!(
        e.ends_with("big39.obj:2: vertex coordinate `1e39` is beyond f32's range (±3.4e38); siroh traces coordinates within ±2^36 (6.9e10): rescale the mesh"),
        "{e}"
    );
    let path = write_obj("weight", "v 0 0 0\nv 1 0 0 0\nv 0 1 0\nf 1 2 3\n");
    let e = obj::load_obj(&path, false).unwrap_err().to_string();
    assert!(
        e.contains("weight.obj:2") && e.contains("bad vertex weight `0`"),
        "{e}"
    );
    let path = write_obj("infinity", "v 0 0 0\nv 1 -Infinity 0\nv 0 1 0\nf 1 2 3\n");
    let e = obj::load_obj(&path, false).unwrap_err().to_string();
    assert!(
        e.ends_with("infinity.obj:2: non-finite vertex coordinate -inf"),
        "{e}"
    );
}

/// `v x y z w`: the weight of rational curves means nothing for a polygon's vertex, which is
/// x, y, z as written (tobj alone divides by w: a file written with w = 2 came out at half size).
#[test]
fn obj_vertex_weights_leave_the_coordinates_as_written() {
    let path = write_obj(
        "weights2",
        "v 0 0 0 2.0\nv 6 0 0 2\nv 0 4 0 0.5\nv 6 4 0 1e-39\nf 1 2 3\nf 2 4 3\n",
    );
    let m = obj::load_obj(&path, false).unwrap();
    assert_eq!(m.triangles.len(), 2);
    let mut max = Vec3::splat(f32::NEG_INFINITY);
    for t in &m.triangles {
        for v in t.v {
            max = max.max(v);
        }
    }
    assert_eq!(max, Vec3::new(6.0, 4.0, 0.0));
    assert_eq!(
        m.triangles[0].v,
        [
            Vec3::ZERO,
            Vec3::new(6.0, 0.0, 0.0),
            Vec3::new(0.0, 4.0, 0.0)
        ]
    );
    // Vertex colours (not modelled) on some vertices only: read, not refused.
    let path = write_obj("somecolours", "v 0 0 0 1 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    let m = obj::load_obj(&path, false).unwrap();
    assert_eq!(m.triangles.len(), 1);
    assert_eq!(m.triangles[0].v[1], Vec3::new(1.0, 0.0, 0.0));
}

#[test]
fn obj_missing_file_names_the_file() {
    let path = temp_dir("missing").join("nope.obj");
    let err = obj::load_obj(&path, false).unwrap_err();
    assert!(matches!(err, SceneError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("nope.obj"), "{err}");
}

#[test]
fn obj_malformed_lines_give_file_and_line() {
    let cases = [
        ("badvertex", "v 0 0 0\nv 1 0 0\nv 1 x 0\nf 1 2 3\n", 3),
        ("shortvertex", "v 0 0 0\nv 1 0\nv 1 1 0\nf 1 2 3\n", 2),
        ("badface", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 three\n", 4),
    ];
    for (tag, text, line) in cases {
        let path = write_obj(tag, text);
        let err = obj::load_obj(&path, false).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, SceneError::Malformed { line: l, .. } if l == line),
            "{tag}: {err:?}"
        );
        assert!(msg.contains(&format!("{tag}.obj:{line}:")), "{tag}: {msg}");
    }
}

#[test]
fn obj_index_out_of_range_gives_line_and_index() {
    for (tag, face, index) in [
        ("oob", "f 1 2 9", 9),
        ("oobneg", "f -1 -2 -7", -7),
        ("oobzero", "f 0 1 2", 0),
    ] {
        let path = write_obj(
            tag,
            &format!("# header\nv 0 0 0\nv 1 0 0\nv 1 1 0\n{face}\n"),
        );
        let err = obj::load_obj(&path, false).unwrap_err();
        match &err {
            SceneError::IndexOutOfRange {
                line,
                index: i,
                defined,
                ..
            } => {
                assert_eq!((*line, *i, *defined), (5, index, 3), "{tag}");
            }
            other => panic!("{tag}: expected IndexOutOfRange, got {other:?}"),
        }
        assert!(err.to_string().contains(&format!("{tag}.obj:5:")), "{err}");
    }
}

#[test]
fn obj_non_finite_coordinates_are_errors() {
    for (tag, value) in [("nan", "nan"), ("inf", "inf"), ("neginf", "-inf")] {
        let path = write_obj(tag, &format!("v 0 0 0\nv 1 {value} 0\nv 1 1 0\nf 1 2 3\n"));
        let err = obj::load_obj(&path, false).unwrap_err();
        assert!(
            matches!(err, SceneError::NonFinite { line: Some(2), .. }),
            "{tag}: {err:?}"
        );
        assert!(err.to_string().contains(&format!("{tag}.obj:2:")), "{err}");
    }
}

#[test]
fn obj_missing_mtl_is_fine() {
    let path = write_obj(
        "nomtl",
        &format!("mtllib does-not-exist.mtl\nusemtl red\n{QUAD}"),
    );
    let mesh = obj::load_obj(&path, false).unwrap();
    assert_eq!(mesh.triangles.len(), 2);
}

#[test]
fn obj_groups_become_object_ids() {
    let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\ng a\nf 1 2 3\ng b\nf 1 3 4\n";
    let mesh = obj::load_obj(&write_obj("groups", text), false).unwrap();
    assert_eq!(mesh.object_ids.to_vec(), vec![0, 1]);
    assert_eq!(mesh.stats.objects, 2);
}

#[test]
fn object_ids_are_runs_that_read_back_as_given() {
    // Repeated, alternating and returning ids, and an empty sequence.
    let given = [3u32, 3, 3, 0, 7, 7, 0, 3, 3, 3, 3, u32::MAX, u32::MAX];
    let ids: ObjectIds = given.iter().copied().collect();
    assert_eq!(ids.len(), given.len());
    assert_eq!(ids.runs(), 6);
    assert_eq!(ids.to_vec(), given);
    for (i, &g) in given.iter().enumerate() {
        assert_eq!(ids.get(i), Some(g), "triangle {i}");
    }
    assert_eq!(ids.get(given.len()), None);
    let mut ids = ids;
    ids.clear();
    assert!(ids.is_empty() && ids.get(0).is_none() && ids.iter().next().is_none());
    // One run for a whole object: storage per object, not per triangle.
    let one: ObjectIds = std::iter::repeat_n(5, 100_000).collect();
    assert_eq!(
        (one.runs(), one.len(), one.get(99_999)),
        (1, 100_000, Some(5))
    );
}

#[test]
fn obj_zero_area_triangles_are_dropped_and_counted() {
    // Triangle 2 is collinear, triangle 3 repeats a vertex; both have zero area in f64.
    let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\nf 3 3 1\n";
    let mesh = obj::load_obj(&write_obj("zeroarea", text), false).unwrap();
    assert_eq!(mesh.triangles.len(), 1);
    assert_eq!(mesh.stats.triangles_read, 3);
    assert_eq!(mesh.stats.zero_area_dropped, 2);
}

/// Triangles that collapse because f32 cannot resolve them far from the origin are reported with
/// the cause (their magnitude and f32's spacing there); triangles degenerate in the file are not.
#[test]
fn zero_area_from_f32_rounding_far_from_the_origin_is_named() {
    let scene = |tag: &str, offset: f64| {
        // A 200 × 200 floor and ten 0.3-wide triangles on it, all moved by `offset`.
        let mut text = String::new();
        let mut v = |x: f64, y: f64, z: f64| {
            text += &format!("v {} {} {}\n", x + offset, y + offset, z + offset)
        };
        v(-100.0, 0.0, -100.0);
        v(100.0, 0.0, -100.0);
        v(100.0, 0.0, 100.0);
        for i in 0..10 {
            let x = i as f64 * 7.0 - 30.0;
            v(x, 1.0, 0.0);
            v(x + 0.3, 1.0, 0.0);
            v(x, 1.3, 0.1);
        }
        let mut faces = String::from("f 1 2 3\n");
        for i in 0..10 {
            let k = 4 + 3 * i;
            faces += &format!("f {k} {} {}\n", k + 1, k + 2);
        }
        write_obj(tag, &(text + &faces))
    };
    let load = |p: &Path| super::load(p.to_str().unwrap(), None, LoadOptions::default());
    let near = load(&scene("near", 0.0)).unwrap();
    assert_eq!(near.stats.zero_area_dropped, 0);
    let far = load(&scene("far", 1e7)).unwrap();
    assert_eq!(far.stats.zero_area_dropped, 10, "the small ones collapse");
    let note = far.stats.notes(&far.bounds());
    assert!(
        note.contains("f32 rounding: the dropped triangles lie up to 1.00e7 from the origin, where f32 coordinates are 1 apart"),
        "{note}"
    );
    let e = load(&scene("farther", 3e9)).unwrap_err().to_string();
    assert!(
        e.starts_with("scene `farther` has no triangles (11 read, 11 zero-area dropped; f32 rounding: the dropped triangles lie up to 3.00e9 from the origin, where f32 coordinates are 256 apart"),
        "{e}"
    );
    // Degenerate in the file (collinear, near the origin): no such note.
    let flat = write_obj(
        "collinear",
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n",
    );
    let s = load(&flat).unwrap();
    assert_eq!(s.stats.zero_area_dropped, 1);
    assert_eq!(s.stats.notes(&s.bounds()), "");
}

#[test]
fn empty_scene_is_an_error() {
    let degenerate = write_obj("allzero", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n");
    let err = load(degenerate.to_str().unwrap(), None, LoadOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            SceneError::Empty {
                read: 1,
                dropped: 1,
                ..
            }
        ),
        "{err:?}"
    );
    let nothing = write_obj("nothing", "# no faces\nv 0 0 0\n");
    let err = load(nothing.to_str().unwrap(), None, LoadOptions::default()).unwrap_err();
    assert!(matches!(err, SceneError::Empty { read: 0, .. }), "{err:?}");
}

#[test]
fn unknown_scene_lists_valid_names() {
    let err = load("no-such-scene", None, LoadOptions::default()).unwrap_err();
    let msg = err.to_string();
    for name in [
        "room",
        "forest",
        "cornell",
        "sponza",
        "sibenik",
        "conference",
        "cornell-box",
    ] {
        assert!(msg.contains(name), "{msg}");
    }
    assert!(!msg.contains('\n'));
}

#[test]
fn catalog_lists_builtins_and_manifests() {
    let names: Vec<String> = catalog().into_iter().map(|e| e.name).collect();
    assert_eq!(
        names,
        [
            "room",
            "forest",
            "cornell",
            "sponza",
            "sibenik",
            "conference",
            "cornell-box"
        ]
    );
    let entries = catalog();
    assert!(entries
        .iter()
        .filter(|e| e.builtin)
        .all(|e| e.available(None)));
    assert!(entries
        .iter()
        .filter(|e| !e.builtin)
        .all(|e| e.mesh.is_some() && !e.available(None)));
}

#[test]
fn bundled_manifests_parse() {
    for (name, _) in manifest::BUNDLED {
        let m = Manifest::bundled(name).unwrap().unwrap();
        assert!(m.flight.as_ref().unwrap().keys.len() >= 4, "{name}");
        assert!(m.mesh.is_relative(), "{name}");
        assert_eq!(m.up, Vec3::Y, "{name}");
    }
}

/// Only `mesh` is required: without `up` the world is Y up, without `[light]` and `[[flight]]`
/// the scene gets the bare mesh's default light and flight (the flight with `camera.vfov_deg`);
/// a keyframe looking at its own position is an error naming it. Before: `up`, `light`, `camera`
/// and `flight` were each "missing", one error per run.
#[test]
fn a_minimal_manifest_gets_the_bare_mesh_defaults() {
    let dir = std::env::temp_dir().join(format!("siroh-manifest-min-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("quad.obj"),
        "v 0 0 0\nv 4 0 0\nv 4 2 1\nv 0 2 1\nf 1 2 3 4\n",
    )
    .unwrap();
    let bare = super::load(
        dir.join("quad.obj").to_str().unwrap(),
        None,
        LoadOptions::default(),
    )
    .unwrap();
    let toml = dir.join("min.toml");
    std::fs::write(&toml, "mesh = \"quad.obj\"\n").unwrap();
    // The mesh beside the manifest is found even where a scene directory is set.
    let s = super::load(
        toml.to_str().unwrap(),
        Some(Path::new("/nonexistent")),
        LoadOptions::default(),
    )
    .unwrap();
    assert_eq!(s.triangles, bare.triangles);
    assert_eq!(s.up, Vec3::Y);
    assert_eq!(s.light, bare.light);
    assert_eq!(s.flight, bare.flight);
    std::fs::write(
        &toml,
        "mesh = \"quad.obj\"\nup = \"z\"\n[camera]\nvfov_deg = 40.0\n",
    )
    .unwrap();
    let s = super::load(toml.to_str().unwrap(), None, LoadOptions::default()).unwrap();
    assert_eq!(s.up, Vec3::Z);
    assert_eq!(s.flight.vfov_deg, 40.0);
    assert_eq!(s.light, default_light(&s.bounds(), Vec3::Z));
    let text = "mesh = \"quad.obj\"\n[[flight]]\nposition = [1.0, 1.0, 1.0]\nlook_at = [2.0, 1.0, 1.0]\n[[flight]]\nposition = [1.0, 1.0, 3.0]\nlook_at = [1.0, 1.0, 3.0]\n";
    let e = Manifest::parse("t", Path::new("t.toml"), text)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("key `flight[1].look_at`") && e.contains("the camera has no view direction"),
        "{e}"
    );
}

#[test]
fn manifest_errors_name_file_and_key() {
    let good = manifest::BUNDLED[0].1;
    let origin = Path::new("scenes/test.toml");
    let cases = [
        // A misspelt key is named as unknown (not ignored, and not reported as the one missing).
        (good.replace("mesh =", "meshh ="), "meshh"),
        (good.replace("scale =", "scal ="), "scal"),
        (
            good.replacen("look_at =", "look_att =", 1),
            "flight[0].look_att",
        ),
        (good.replace("vfov_deg =", "fov ="), "camera.fov"),
        (good.replace("up = \"y\"", "up = \"w\""), "up"),
        (
            good.replace("vfov_deg = 60.0", "vfov_deg = \"wide\""),
            "camera.vfov_deg",
        ),
        (
            good.replacen("look_at = [", "look_at = [1.0, ", 1),
            "flight[0].look_at",
        ),
        (
            good.replace("[light]\nposition", "[light]\nplace"),
            "light.place",
        ),
        (
            good.replace("[light]\nposition", "[light]\nintensity = 2.0\nposition")
                .replacen("intensity = 2.0", "intensityy = 2.0", 1),
            "light.intensityy",
        ),
    ];
    for (text, key) in cases {
        let err = Manifest::parse("test", origin, &text).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(&err, SceneError::Manifest { key: k, .. } if k == key),
            "{key}: {err:?}"
        );
        assert!(
            msg.contains("scenes/test.toml") && msg.contains(key),
            "{msg}"
        );
    }
    // A quoted value has its control characters escaped.
    let err = Manifest::parse(
        "test",
        origin,
        &good.replace("up = \"y\"", "up = \"y\\u0000\""),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.ends_with("key `up`: `y\\0` is not one of x, y, z"),
        "{err}"
    );
    // A scale beyond f32 is named as written (not "inf is not finite").
    let huge: Vec<&str> = good
        .lines()
        .map(|l| {
            if l.starts_with("scale =") {
                "scale = 1e40"
            } else {
                l
            }
        })
        .collect();
    assert!(huge.contains(&"scale = 1e40"));
    let err = Manifest::parse("test", origin, &huge.join("\n"))
        .unwrap_err()
        .to_string();
    assert!(
        err.ends_with("key `scale`: 1e40 is beyond f32's range (±3.4e38)"),
        "{err}"
    );
    let err = Manifest::parse("test", origin, "mesh = \n").unwrap_err();
    assert!(
        matches!(err, SceneError::ManifestSyntax { line: Some(1), .. }),
        "{err:?}"
    );
}

#[test]
fn manifest_mesh_errors_say_where_and_how_to_fix() {
    let m = Manifest::bundled("sponza").unwrap().unwrap();
    let dir = temp_dir("no-meshes");
    let msg = load_manifest(&m, Some(&dir), LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains(&dir.join("sponza/sponza.obj").display().to_string()),
        "{msg}"
    );
    let msg = SceneError::NoSceneDir {
        name: m.name.clone(),
        mesh: m.mesh.clone(),
    }
    .to_string();
    assert!(
        msg.contains("--scene-dir")
            && msg.contains("$SIROH_SCENE_DIR")
            && msg.contains("sponza/sponza.obj"),
        "{msg}"
    );
}

/// The real scenes' directory: `$SIROH_SCENE_DIR`, else `<CARGO_MANIFEST_DIR>/../shared/scenes`;
/// panics (fails the test) when neither exists, never skips.
fn real_scene_dir() -> PathBuf {
    if let Some(dir) = scene_dir(None) {
        return dir;
    }
    let fallback = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes");
    assert!(
        fallback.is_dir(),
        "real scenes not found: set ${SCENE_DIR_ENV} (tried {})",
        fallback.display()
    );
    fallback
}

/// Triangle counts after fan triangulation, zero-area ones included, from
/// `shared/scenes/PROVENANCE.md`.
const PROVENANCE: &[(&str, usize)] = &[
    ("sponza", 66_450),
    ("sibenik", 75_284),
    ("conference", 331_179),
    ("cornell-box", 36),
];

#[test]
fn real_scenes_match_provenance_and_flights_stay_inside() {
    let dir = real_scene_dir();
    for &(name, count) in PROVENANCE {
        let scene = load(name, Some(&dir), LoadOptions::default()).unwrap();
        assert_eq!(scene.stats.triangles_read, count, "{name}: triangles read");
        assert_eq!(
            scene.triangles.len() + scene.stats.zero_area_dropped,
            count,
            "{name}"
        );
        assert_eq!(scene.triangles.len(), scene.object_ids.len());
        let bounds = scene.bounds();
        for (i, key) in scene.flight.keys.iter().enumerate() {
            let p = Aabb::new(key.position, key.position);
            assert!(
                bounds.contains_box(&p),
                "{name}: keyframe {i} {:?} outside {bounds:?}",
                key.position
            );
        }
        // Between keyframes too (the spline may bulge).
        for k in 0..64 {
            let p = scene.camera(k, 64).position;
            assert!(
                bounds.contains_box(&Aabb::new(p, p)),
                "{name}: frame {k} {p:?} outside"
            );
        }
    }
}

/// Zero-area triangles dropped per real scene (definition: `LoadStats::zero_area_dropped`, an
/// exactly zero f64 cross product of the f32 vertices). Measured 2026-12-12 with an independent
/// OBJ reader (fan triangulation, Python): Sponza 6 under every definition tried (f32 vertices,
/// f64-parsed vertices, exact rational arithmetic on the decimals). Sibenik 7 here, against the 8
/// of `shared/scenes/PROVENANCE.md`: 8 is the count with the coordinates parsed as f64, and 11
/// triangles are exactly collinear in the file's decimals; rounding to f32 moves some of them
/// off the line. Cornell box 0 under every definition (none of its 36 triangles is even nearly
/// degenerate: the sine between two edges is above 1e-6 in all), so PROVENANCE.md's
/// "(8 zero-area)" is not true of this file. Conference
/// 0 (also after the manifest's scale of 0.003 in f32).
const ZERO_AREA: &[(&str, usize)] = &[
    ("sponza", 6),
    ("sibenik", 7),
    ("conference", 0),
    ("cornell-box", 0),
];

#[test]
fn real_scenes_zero_area_counts() {
    let dir = real_scene_dir();
    for &(name, zero) in ZERO_AREA {
        let scene = load(name, Some(&dir), LoadOptions::default()).unwrap();
        assert_eq!(scene.stats.zero_area_dropped, zero, "{name}");
        assert!(scene.triangles.iter().all(|t| t.area() > 0.0), "{name}");
    }
}

/// FNV-1a over every vertex's bits and object id.
fn geometry_hash(scene: &Scene) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut feed = |x: u32| {
        for b in x.to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3);
        }
    };
    for (t, id) in scene.triangles.iter().zip(scene.object_ids.iter()) {
        for v in t.v {
            feed(v.x.to_bits());
            feed(v.y.to_bits());
            feed(v.z.to_bits());
        }
        feed(id);
    }
    h
}

#[test]
fn procedural_scenes_are_deterministic_with_intended_counts() {
    let expected = [
        ("room", procedural::ROOM_TRIANGLES),
        ("forest", procedural::FOREST_TRIANGLES),
        ("cornell", procedural::CORNELL_TRIANGLES),
    ];
    for (name, count) in expected {
        let a = load(name, None, LoadOptions::default()).unwrap();
        let b = load(name, None, LoadOptions { normals: true }).unwrap();
        assert_eq!(a.triangles.len(), count, "{name}");
        assert_eq!(geometry_hash(&a), geometry_hash(&b), "{name}");
        assert_eq!(b.normals.as_ref().map(Vec::len), Some(count));
        assert_eq!(a.stats.zero_area_dropped, 0, "{name}");
        let bounds = a.bounds();
        for k in 0..64 {
            let p = a.camera(k, 64).position;
            assert!(
                bounds.contains_box(&Aabb::new(p, p)),
                "{name}: frame {k} {p:?} outside {bounds:?}"
            );
        }
    }
    assert!((900..=1300).contains(&procedural::ROOM_TRIANGLES));
    assert!((150_000..=200_000).contains(&procedural::FOREST_TRIANGLES));
}

#[test]
fn flights_are_closed_and_smooth() {
    for name in ["room", "forest", "cornell"] {
        let scene = load(name, None, LoadOptions::default()).unwrap();
        let f = &scene.flight;
        for n in [1, 7, 100] {
            assert_eq!(f.frame(0, n), f.frame(n, n), "{name}");
        }
        // Frame 0 is the first keyframe.
        assert!((f.frame(0, 10).position - f.keys[0].position).length() < 1e-5);
        // Smooth: with many frames, consecutive positions are close everywhere, including across
        // the loop's seam.
        let n = 2000;
        let diag = scene.bounds().extent().length();
        let max_step = (0..n)
            .map(|k| f.frame(k, n).position.distance(f.frame(k + 1, n).position))
            .fold(0.0f32, f32::max);
        assert!(max_step < diag * 0.01, "{name}: step {max_step}");
    }
}

#[test]
fn flight_interpolates_keyframes() {
    let keys: Vec<Keyframe> = [Vec3::ZERO, Vec3::X, Vec3::new(1.0, 0.0, 1.0), Vec3::Z]
        .into_iter()
        .map(|p| Keyframe {
            position: p,
            look_at: p + Vec3::Y,
        })
        .collect();
    let f = Flight::new(keys.clone(), Vec3::Y, 60.0);
    // Equal chords: key i is at u = i/4.
    for (i, key) in keys.iter().enumerate() {
        let c = f.at(i as f64 / 4.0);
        assert!(
            (c.position - key.position).length() < 1e-5,
            "key {i}: {c:?}"
        );
    }
}

#[test]
fn camera_basis_is_orthonormal_even_when_degenerate() {
    let cams = [
        Camera {
            position: Vec3::ZERO,
            look_at: Vec3::NEG_Z,
            up: Vec3::Y,
            vfov_deg: 60.0,
        },
        Camera {
            position: Vec3::ZERO,
            look_at: Vec3::Y,
            up: Vec3::Y,
            vfov_deg: 60.0,
        },
        Camera {
            position: Vec3::ONE,
            look_at: Vec3::ONE,
            up: Vec3::Y,
            vfov_deg: 60.0,
        },
    ];
    for c in cams {
        let (f, r, u) = c.basis();
        for v in [f, r, u] {
            assert!((v.length() - 1.0).abs() < 1e-5, "{c:?}");
        }
        assert!(f.dot(r).abs() < 1e-5 && f.dot(u).abs() < 1e-5 && r.dot(u).abs() < 1e-5);
    }
}

/// Scenes past the range the kernels' f32 ray tests certify (coordinates beyond ±2^36, or a
/// largest extent under 2^-32) are one error naming the value; scenes just inside load.
#[test]
fn scene_outside_the_certified_range_is_rejected() {
    let dir = std::env::temp_dir().join(format!("siroh-range-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("v -3e38 0 0\nv 3e38 0 0\nv 0 1 0\nf 1 2 3\n", Some("-3e38")),
        (
            "v 1e13 0 0\nv 1e13 1 0\nv 1e13 0 1\nf 1 2 3\n",
            Some("1e13"),
        ),
        ("v 0 0 0\nv 1e20 0 0\nv 0 1e20 0\nf 1 2 3\n", Some("1e20")),
        // One f32 step past 2^36: every digit, beside the limit's.
        (
            "v 68719484928 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n",
            Some("(= 68719484928, beyond 2^36 = 68719476736)"),
        ),
        (
            "v 0 0 0\nv 1e-38 0 0\nv 0 1e-38 0\nf 1 2 3\n",
            Some("largest extent is 1e-38"),
        ),
        ("v 5 5 5\nv 5 5 5.000001\nv 5 5.000001 5\nf 1 2 3\n", None),
        ("v 6e10 0 0\nv 6e10 1 0\nv 6e10 0 1\nf 1 2 3\n", None),
        ("v 0 0 0\nv 1e-9 0 0\nv 0 1e-9 0\nf 1 2 3\n", None),
    ];
    for (k, (obj, want)) in cases.iter().enumerate() {
        let p = dir.join(format!("range{k}.obj"));
        std::fs::write(&p, obj).unwrap();
        let r = crate::scene::load(p.to_str().unwrap(), None, Default::default());
        match want {
            Some(value) => {
                let e = r
                    .err()
                    .unwrap_or_else(|| panic!("{obj} loaded"))
                    .to_string();
                assert!(e.contains(value) && e.contains("rescale"), "{e}");
                assert_eq!(e.lines().count(), 1, "{e}");
            }
            None => {
                r.unwrap_or_else(|e| panic!("{obj}: {e}"));
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `forest:N` has exactly N triangles (the forest's own, tiled and translated, the last tile cut),
/// any suffix spelling of the same N gives the same scene, and a bad N is one error naming it.
#[test]
fn sized_forest_has_exactly_n_triangles() {
    let base = super::procedural::build("forest", LoadOptions::default()).unwrap();
    let n = base.triangles.len() + 1234;
    let s = super::load(&format!("forest:{n}"), None, LoadOptions::default()).unwrap();
    assert_eq!(s.triangles.len(), n);
    assert_eq!(s.object_ids.len(), n);
    assert_eq!(s.triangles[..base.triangles.len()], base.triangles[..]);
    let t = &s.triangles[base.triangles.len()];
    assert_eq!(
        t.v[0],
        base.triangles[0].v[0] + glam::Vec3::new(40.0, 0.0, 0.0)
    );
    // Objects are those that contribute a triangle: forest:1 has one (it once said 322).
    let distinct = |s: &Scene| {
        let mut ids = s.object_ids.to_vec();
        ids.sort_unstable();
        ids.dedup();
        ids.len()
    };
    for spec in ["forest:1".to_string(), format!("forest:{n}")] {
        let s = super::load(&spec, None, LoadOptions::default()).unwrap();
        assert_eq!(s.stats.objects, distinct(&s), "{spec}");
    }
    assert_eq!(
        super::load("forest:1", None, LoadOptions::default())
            .unwrap()
            .stats
            .objects,
        1
    );
    let a = super::load("forest:200k", None, LoadOptions::default()).unwrap();
    let b = super::load("forest:200000", None, LoadOptions::default()).unwrap();
    assert_eq!(a.triangles, b.triangles);
    for bad in [
        "forest:",
        "forest:abc",
        "forest:0",
        "forest:-5",
        "forest:1e9",
        "forest:inf",
        "forest:0.5",
        "forest:1.5k5",
        "forest:2.0001k",
    ] {
        let e = super::load(bad, None, LoadOptions::default())
            .err()
            .unwrap_or_else(|| panic!("{bad} loaded"))
            .to_string();
        assert!(e.contains(bad), "{bad}: {e}");
    }
}
