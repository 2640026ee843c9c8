//! The GPU subcommands as a user runs them, every one under `--validation` (a validation message
//! makes the command fail): per-ray GPU = CPU agreement on every built-in scene and on Sibenik,
//! on scenes given as glTF and PLY files, on rays read from a file (validate and bench),
//! on trees read from a file (validate, render, bench),
//! a rendered golden scene whose image statistics are checked, the cost-difference map, GPU-assisted
//! validation on a small scene, and one-line errors for bad arguments.

mod common;

use std::path::{Path, PathBuf};

use exr::prelude::{read, FlatSamples, ReadChannels, ReadLayers};

#[path = "support/cli.rs"]
mod cli;
use cli::{ok, siroh};

fn tmp(name: &str) -> PathBuf {
    cli::tmp_in("cli-gpu", name)
}

fn validate(scene: &str, extra: &[&str]) {
    let mut args = vec!["validate", scene, "--validation"];
    args.extend_from_slice(extra);
    let out = ok(&siroh(&args));
    assert!(out.contains("all distributions agree"), "{out}");
    // Every distribution of both trees was checked and reported.
    for kind in ["primary", "shadow", "ao", "diffuse", "interior", "exterior"] {
        assert_eq!(
            out.lines()
                .filter(|l| l.contains(&format!(" {kind} ")))
                .count(),
            2,
            "{kind} in\n{out}"
        );
    }
}

#[test]
fn gpu_equals_cpu_on_room_and_cornell() {
    validate("room", &[]);
    validate("cornell", &[]);
    for kernel in [
        "while-while",
        "speculative",
        "persistent",
        "watertight",
        "quantized",
        "quantized-while-while",
        "quantized-persistent",
    ] {
        validate("room", &["--kernel", kernel, "--size", "64x64"]);
    }
    // Möller–Trumbore against the CPU's Möller–Trumbore (it was checked against the watertight
    // reference, and failed on every scene).
    for scene in ["room", "cornell"] {
        validate(scene, &["--kernel", "moller-trumbore", "--size", "48x48"]);
    }
}

#[test]
fn gpu_equals_cpu_on_forest() {
    validate("forest", &["--size", "96x96", "--brute", "256"]);
}

#[test]
fn gpu_equals_cpu_on_sibenik() {
    validate("sibenik", &["--size", "96x96", "--brute", "256"]);
}

#[test]
fn gpu_equals_cpu_on_sponza_conference_and_cornell_box() {
    validate("cornell-box", &["--size", "64x64", "--brute", "128"]);
    validate("sponza", &["--size", "64x64", "--brute", "128"]);
    validate(
        "conference",
        &["--size", "64x64", "--brute", "128", "--split", "binned"],
    );
}

/// The room of issue 12 (large floor triangles just below y = 0, a wall at x ≈ 0, boxes resting
/// on the floor; `scene::procedural::FloorRoom`), written as an OBJ file as a user's scene would
/// arrive, at the origin and translated by 1e5: `siroh validate` passes on it (GPU = CPU on every
/// ray, and the f64 brute force on 1024 rays per distribution).
#[test]
fn gpu_equals_cpu_and_brute_force_on_a_floor_room_obj() {
    use siroh::scene::procedural::{floor_room, FloorRoom};
    for (name, spec) in [
        ("floor-room.obj", FloorRoom::default()),
        (
            "floor-room-far.obj",
            FloorRoom {
                offset: glam::Vec3::new(1e5, 0.0, -1e5),
                ..FloorRoom::default()
            },
        ),
    ] {
        let scene = floor_room(&spec);
        let path = tmp(name);
        siroh::scene::obj::write_obj(&path, &scene.triangles, &scene.object_ids).unwrap();
        validate(
            path.to_str().unwrap(),
            &["--size", "96x96", "--brute", "1024"],
        );
    }
}

/// glTF and PLY files as SCENE arguments (issue 19): the room written as GLB, glTF and binary PLY
/// validates like the built-in room (GPU = CPU on every ray, and the f64 brute force).
#[test]
fn gpu_equals_cpu_on_gltf_and_ply_scenes() {
    use siroh::scene::ply::{write_ply, PlyEncoding};
    let room = siroh::scene::load("room", None, siroh::scene::LoadOptions::default()).unwrap();
    let (glb, gltf, ply) = (tmp("room.glb"), tmp("room.gltf"), tmp("room.ply"));
    siroh::scene::gltf::write_gltf(&glb, &room.triangles).unwrap();
    siroh::scene::gltf::write_gltf(&gltf, &room.triangles).unwrap();
    write_ply(&ply, &room.triangles, PlyEncoding::BinaryBigEndian).unwrap();
    for p in [&glb, &gltf, &ply] {
        validate(p.to_str().unwrap(), &["--size", "32x32", "--brute", "64"]);
    }
}

/// Rays from a file (issue 19): a diffuse set written by `siroh rays`, with three invalid rays
/// planted (and one with tmin < 0), traced by `siroh validate` (GPU = CPU = brute force per ray,
/// and the GPU rejects exactly the rays the file's count says, on both trees) and by `siroh bench`
/// (every frame traces the whole file), both under validation.
#[test]
fn rays_from_a_file_in_validate_and_bench() {
    use siroh::rays::file::{read_rays, write_rays};
    let written = tmp("diffuse.bin");
    ok(&siroh(&[
        "rays",
        "room",
        "--rays",
        "diffuse",
        "--size",
        "48x32",
        "--out",
        written.to_str().unwrap(),
    ]));
    let mut rays = read_rays(&written).unwrap().rays;
    let n = rays.len();
    rays[3].origin.y = f32::INFINITY;
    rays[7].dir = glam::Vec3::ZERO;
    rays[8].tmin = f32::NAN;
    rays[10].tmin = -0.5;
    let path = tmp("planted.npy");
    write_rays(&path, &rays).unwrap();
    let list = format!("primary,file:{}", path.display());
    let json = tmp("planted-validate.json");
    let out = ok(&siroh(&[
        "validate",
        "room",
        "--rays",
        &list,
        "--size",
        "48x32",
        "--brute",
        "256",
        "--validation",
        "--json",
        json.to_str().unwrap(),
    ]));
    assert!(out.contains("all distributions agree"), "{out}");
    // The JSON says how it was run and that it passed.
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["size"], "48x32");
    assert_eq!(v["frame"], 0);
    assert_eq!(v["brute_rays"], 256);
    // The default: the double-precision fallback where the device has it, named as such.
    let fp64 = v["fp64"].as_bool().unwrap();
    assert_eq!(
        v["kernel"],
        if fp64 {
            "watertight-fp64"
        } else {
            "watertight"
        }
    );
    assert_eq!(v["passed"], true);
    assert!(
        out.contains(&format!(
            "{n} rays, 3 invalid (1 non-finite, 1 zero direction, 1 NaN bound"
        )) && out.contains("1 with tmin < 0"),
        "{out}"
    );
    assert_eq!(
        out.matches("GPU rejected 3 rays as invalid, the file has 3")
            .count(),
        2,
        "{out}"
    );
    assert_eq!(
        out.lines()
            .filter(|l| l.contains(" file ") && l.contains(&format!(" {n} rays: GPU=CPU")))
            .count(),
        2,
        "{out}"
    );

    let json = tmp("file-bench.json");
    ok(&siroh(&[
        "bench",
        "room",
        "--rays",
        &list,
        "--frames",
        "2",
        "--size",
        "32x32",
        "--max-rounds",
        "1",
        "--budget-s",
        "0",
        "--build-repeat",
        "1",
        "--quiet",
        "--validation",
        "--json",
        json.to_str().unwrap(),
    ]));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["config"]["ray_file"]["rays"], n);
    assert_eq!(v["config"]["ray_file"]["invalid"], 3);
    let rows: Vec<&serde_json::Value> = v["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["rays"] == "file")
        .collect();
    assert_eq!(rows.len(), 2, "one row per tree");
    for r in rows {
        assert_eq!(r["ray_count"], 2 * n, "the whole file in each of 2 frames");
        assert_eq!(r["overflowed"], 0);
        assert!(r["gpu_ms_median"].as_f64().unwrap() > 0.0);
    }
}

#[test]
fn trees_from_a_file_in_validate_render_and_bench() {
    let tree = tmp("room-siroh.json");
    let t = tree.to_str().unwrap();
    ok(&siroh(&[
        "build",
        "room",
        "--heuristic",
        "siroh",
        "--out",
        t,
    ]));
    // validate: the file stands in for the SIROH tree, beside the SAH tree built here.
    let out = ok(&siroh(&[
        "validate",
        "room",
        "--tree",
        t,
        "--validation",
        "--size",
        "64x48",
    ]));
    assert!(out.contains("all distributions agree"), "{out}");
    assert!(out.contains("in place of the siroh tree"), "{out}");
    // render: the file's tree.
    let png = tmp("room-file.png");
    let out = ok(&siroh(&[
        "render",
        "room",
        "--tree",
        t,
        "--size",
        "32x24",
        "--png",
        png.to_str().unwrap(),
        "--validation",
    ]));
    assert!(out.contains("siroh tree"), "{out}");
    // bench: measured in place of the SIROH tree, the rows say split "file".
    let json = tmp("tree-bench.json");
    ok(&siroh(&[
        "bench",
        "room",
        "--tree",
        t,
        "--rays",
        "primary",
        "--frames",
        "2",
        "--size",
        "32x32",
        "--max-rounds",
        "1",
        "--budget-s",
        "0",
        "--build-repeat",
        "1",
        "--quiet",
        "--validation",
        "--json",
        json.to_str().unwrap(),
    ]));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["config"]["tree_file"], t);
    let splits: Vec<(String, String)> = v["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["heuristic"].as_str().unwrap().into(),
                r["split"].as_str().unwrap().into(),
            )
        })
        .collect();
    assert_eq!(
        splits,
        [
            ("sah".into(), "sweep".into()),
            ("siroh".into(), "file".into())
        ]
    );
    // A tree of another scene is one error line.
    let out = siroh(&["validate", "cornell", "--tree", t, "--validation"]);
    common::one_line_error(&out, "not a tree of scene `cornell`");
}

/// `siroh render --width 4|8|8c` traces the wide tree: the same hits and shadows as the binary
/// tree, so the same image byte for byte (the cost channel differs: it counts wide nodes), under
/// validation; a bad width and a binary kernel with a wide tree are one line each.
#[test]
fn render_traces_wide_trees() {
    let mut images = Vec::new();
    for w in ["2", "4", "8", "8c"] {
        let png = tmp(&format!("room-w{w}.png"));
        let out = ok(&siroh(&[
            "render",
            "room",
            "--width",
            w,
            "--size",
            "40x30",
            "--rays",
            "shadow,ao",
            "--ao-rays",
            "2",
            "--png",
            png.to_str().unwrap(),
            "--validation",
        ]));
        assert_eq!(out.contains("collapsed to width"), w != "2", "{out}");
        images.push(std::fs::read(&png).unwrap());
    }
    for (i, img) in images.iter().enumerate().skip(1) {
        assert!(
            img == &images[0],
            "width #{i}: the image differs from the binary tree's"
        );
    }
    common::one_line_error(
        &siroh(&["render", "room", "--width", "5", "--png", "/tmp/x.png"]),
        "--width 5",
    );
    common::one_line_error(
        &siroh(&[
            "render",
            "room",
            "--width",
            "8c",
            "--kernel",
            "speculative",
            "--png",
            "/tmp/x.png",
        ]),
        "--width 8c",
    );
}

#[test]
fn gpu_assisted_validation_on_a_small_scene() {
    validate("cornell", &["--gpu-assisted", "--size", "32x32"]);
}

fn channels(path: &Path) -> Vec<(String, FlatSamples)> {
    let img = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .from_file(path)
        .unwrap();
    img.layer_data[0]
        .channel_data
        .list
        .iter()
        .map(|c| (c.name.to_string(), c.sample_data.clone()))
        .collect()
}

fn f32s<'a>(ch: &'a [(String, FlatSamples)], name: &str) -> &'a [f32] {
    match &ch
        .iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("no channel {name}"))
        .1
    {
        FlatSamples::F32(v) => v,
        other => panic!("{name} is {other:?}"),
    }
}

fn u32s<'a>(ch: &'a [(String, FlatSamples)], name: &str) -> &'a [u32] {
    match &ch
        .iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("no channel {name}"))
        .1
    {
        FlatSamples::U32(v) => v,
        other => panic!("{name} is {other:?}"),
    }
}

/// The AO pass in batches that fit the device's storage buffers: 17 AO rays a pixel at 512×512
/// are 4.46 M rays, 142.6 MB, past lavapipe's 128 MiB maxStorageBufferRange (it failed after the
/// primary pass); every hit pixel gets its 17 rays and an ambient term in [0, 1].
#[test]
fn render_traces_more_ao_rays_than_one_buffer_holds() {
    let json = tmp("ao17.json");
    let exr = tmp("ao17.exr");
    ok(&siroh(&[
        "render",
        "cornell",
        "--rays",
        "shadow,ao",
        "--ao-rays",
        "17",
        "--out",
        exr.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--validation",
    ]));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let hits = j["primary"][0]["hit_pixels"].as_u64().unwrap();
    assert!(hits > 200_000, "{j}");
    assert_eq!(j["ao_rays"].as_u64().unwrap(), 17 * hits);
}

#[test]
fn cornell_render_has_every_channel_and_sane_statistics() {
    let exr = tmp("cornell.exr");
    let png = tmp("cornell.png");
    let json = tmp("cornell-render.json");
    let out = ok(&siroh(&[
        "render",
        "cornell",
        "--size",
        "96x64",
        "--rays",
        "shadow,ao",
        "--out",
        exr.to_str().unwrap(),
        "--png",
        png.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--validation",
    ]));
    assert!(out.contains("wrote"), "{out}");
    let ch = channels(&exr);
    let names: Vec<&str> = ch.iter().map(|(n, _)| n.as_str()).collect();
    for want in [
        "R",
        "G",
        "B",
        "Z",
        "N.X",
        "N.Y",
        "N.Z",
        "prim_id",
        "nodes_visited",
        "tris_tested",
        "cost",
        "ao",
    ] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    let n = 96 * 64;
    let (z, prim) = (f32s(&ch, "Z"), u32s(&ch, "prim_id"));
    let hits = prim.iter().filter(|&&p| p != u32::MAX).count();
    // The camera looks into the box from its open side: most pixels see a wall.
    assert!(hits > n * 6 / 10, "{hits} of {n} pixels hit");
    let (nodes, tris, cost) = (
        u32s(&ch, "nodes_visited"),
        u32s(&ch, "tris_tested"),
        f32s(&ch, "cost"),
    );
    let (nx, ny, nz) = (f32s(&ch, "N.X"), f32s(&ch, "N.Y"), f32s(&ch, "N.Z"));
    let r = f32s(&ch, "R");
    for i in 0..n {
        assert!(nodes[i] >= 1, "pixel {i}: the root is always visited");
        assert_eq!(
            cost[i],
            nodes[i] as f32 + tris[i] as f32,
            "pixel {i}: cost = C_T nodes + C_I tris with defaults 1, 1"
        );
        if prim[i] != u32::MAX {
            assert!(z[i].is_finite() && z[i] > 0.0, "pixel {i}: Z {}", z[i]);
            let len = (nx[i] * nx[i] + ny[i] * ny[i] + nz[i] * nz[i]).sqrt();
            assert!((len - 1.0).abs() < 1e-4, "pixel {i}: |N| = {len}");
            assert!(r[i].is_finite() && r[i] >= 0.0);
        } else {
            assert!(z[i].is_infinite(), "pixel {i}: a miss has Z = inf");
        }
    }
    // Lit and shadowed pixels both exist (the blocks cast shadows from the ceiling light).
    let lit = (0..n)
        .filter(|&i| prim[i] != u32::MAX && r[i] > 0.2)
        .count();
    let dark = (0..n)
        .filter(|&i| prim[i] != u32::MAX && r[i] < 0.1)
        .count();
    assert!(lit > n / 10 && dark > 0, "lit {lit}, dark {dark}");
    // AO in [0, 1] where the primary ray hit, NaN where it missed (no AO ray traced there).
    let ao = f32s(&ch, "ao");
    for i in 0..n {
        if prim[i] == u32::MAX {
            assert!(
                ao[i].is_nan(),
                "pixel {i}: a miss has ao = NaN, not {}",
                ao[i]
            );
        } else {
            assert!((0.0..=1.0).contains(&ao[i]), "pixel {i}: ao {}", ao[i]);
        }
    }
    assert!(std::fs::metadata(&png).unwrap().len() > 100);
    assert!(std::fs::metadata(tmp("cornell.cost.png")).unwrap().len() > 100);
    // The JSON summary holds what the text says and the EXR shows.
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["width"], 96);
    assert_eq!(j["height"], 64);
    assert_eq!(j["kernel"], "watertight");
    let p = &j["primary"][0];
    assert_eq!(p["heuristic"], "sah");
    assert_eq!(p["pixels"], n);
    assert_eq!(p["hit_pixels"], hits);
    let mean_cost = cost.iter().map(|&c| c as f64).sum::<f64>() / n as f64;
    assert!((p["mean_cost"].as_f64().unwrap() - mean_cost).abs() < 1e-9);
    assert!(out.contains(&format!("mean cost {mean_cost:.2}")), "{out}");
    assert!(out.contains("sah tree, kernel watertight,"), "{out}");
    assert_eq!(j["shadow_rays"], hits);
    assert_eq!(j["ao_rays"], hits * 4);
    assert!(j["binary_tree"]["nodes"].as_u64().unwrap() > 1);
    assert_eq!(j["written"].as_array().unwrap().len(), 3);
}

#[test]
fn cost_difference_map_between_two_trees() {
    let png = tmp("diff.png");
    let out = ok(&siroh(&[
        "render",
        "room",
        "--size",
        "64x64",
        "--diff-heuristics",
        "sah,siroh",
        "--png",
        png.to_str().unwrap(),
        "--validation",
    ]));
    assert!(
        out.contains("cost per primary ray: sah") && out.contains("siroh cheaper on"),
        "{out}"
    );
    assert!(std::fs::metadata(&png).unwrap().len() > 100);
}

#[test]
fn bad_arguments_are_one_clear_line() {
    common::one_line_error(
        &siroh(&["render", "room", "--size", "0x5", "--png", "/tmp/x.png"]),
        "--size",
    );
    common::one_line_error(
        &siroh(&["render", "room", "--frame", "16", "--png", "/tmp/x.png"]),
        "--frame 16",
    );
    common::one_line_error(&siroh(&["render", "room"]), "nothing to write");
    common::one_line_error(
        &siroh(&["render", "nosuchscene", "--png", "/tmp/x.png"]),
        "nosuchscene",
    );
    common::one_line_error(
        &siroh(&[
            "render",
            "room",
            "--diff-heuristics",
            "sah",
            "--png",
            "/tmp/x.png",
        ]),
        "two heuristics",
    );
    common::one_line_error(
        &siroh(&["validate", "room", "--rays", "primary,sideways"]),
        "sideways",
    );
    common::one_line_error(
        &siroh(&["validate", "room", "--heuristic", "bogus"]),
        "bogus",
    );
}

#[test]
fn accuracy_report_on_a_small_run() {
    let dir = tmp("accuracy");
    let out = ok(&siroh(&[
        "accuracy",
        "room",
        "--leak-rays",
        "20000",
        "--graze-rays",
        "4096",
        "--brute",
        "64",
        "--interior-rays",
        "4096",
        "--visit-rays",
        "4000",
        "--frames",
        "1",
        "--builds",
        "1",
        "--out",
        dir.to_str().unwrap(),
        "--validation",
    ]));
    for section in [
        "## Speed against error",
        "### triangle test",
        "### slab padding",
        "### slab padding, grazed flat boxes",
        "### metric",
        "### split search",
        "## Metric accuracy",
        "## Cost model",
    ] {
        assert!(out.contains(section), "{section} missing");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("accuracy.json")).unwrap()).unwrap();
    // How it was run: the whole command line, and the settings.
    let cmd = v["command"].as_str().unwrap();
    assert!(
        cmd.contains("--leak-rays 20000") && cmd.contains("--visit-rays 4000"),
        "{cmd}"
    );
    assert_eq!(v["settings"]["leak_rays"], 20000);
    assert_eq!(v["settings"]["frames"], 1);
    let md = std::fs::read_to_string(dir.join("accuracy.md")).unwrap();
    assert!(md.contains("--graze-rays 4096"), "{md}");
    let se = v["speed_error"].as_array().unwrap();
    // Three meshes × (2 triangle tests — f32 watertight and Möller–Trumbore — and the watertight
    // test's f64 fallback where the device has shaderFloat64, + 4 paddings) + three flat-box
    // placements × 4 paddings + 3 metrics + 5 split searches on room.
    let fallback = se
        .iter()
        .filter(|p| p["variant"] == "watertight + f64 fallback")
        .count();
    assert!(fallback == 0 || fallback == 3, "{fallback}");
    assert_eq!(se.len(), 3 * 6 + fallback + 3 * 4 + 3 + 5);
    for t in ["watertight", "Moller-Trumbore"] {
        let n = se
            .iter()
            .filter(|p| p["study"] == "triangle test" && p["variant"] == t)
            .count();
        assert_eq!(n, 3, "{t}");
    }
    for p in se {
        assert!(p["mrays_per_s"].as_f64().unwrap() > 0.0, "{p}");
        // Möller–Trumbore and the non-default paddings carry a paired Δ against the default
        // kernel with its interval (the statistics of `siroh bench`).
        let paired = |name: &str| {
            p["extra"]
                .as_array()
                .unwrap()
                .iter()
                .find(|e| e[0] == name)
                .and_then(|e| e[1].as_f64())
        };
        let compared = (p["study"] == "triangle test" && p["variant"] != "watertight")
            || (p["study"] == "slab padding"
                && !p["variant"].as_str().unwrap().ends_with("(default)"));
        match (
            paired("paired_delta_mrays_pct"),
            paired("paired_ci_lo_pct"),
            paired("paired_ci_hi_pct"),
        ) {
            (Some(x), Some(lo), Some(hi)) => {
                assert!(compared, "{p}");
                assert!(lo <= x && x <= hi, "{p}");
            }
            _ => assert!(!compared, "{p}"),
        }
        assert!(p["error"].as_f64().unwrap().is_finite(), "{p}");
        let tree_study = p["study"] == "metric" || p["study"] == "split search";
        assert_eq!(p["split"].is_string(), tree_study, "{p}");
        if p["study"] == "metric" {
            // Room is below --sweep-limit: all three metrics use the sweep.
            assert_eq!(p["split"], "sweep", "{p}");
        }
        if p["study"] == "slab padding, grazed flat boxes"
            && p["variant"].as_str().unwrap().ends_with("(default)")
        {
            assert_eq!(
                p["error"].as_f64().unwrap(),
                0.0,
                "the padded kernel culled a grazed flat box: {p}"
            );
        }
        if p["study"] == "triangle test" && p["variant"] != "Moller-Trumbore" {
            assert_eq!(
                p["error"].as_f64().unwrap(),
                0.0,
                "the watertight kernel leaked: {p}"
            );
        }
    }
    assert_eq!(v["cost_model"].as_array().unwrap().len(), 2 * 6);
    for svg in [
        "triangle_test.svg",
        "slab_padding.svg",
        "slab_padding_graze.svg",
        "metric_speed.svg",
        "metric_build.svg",
        "split_build.svg",
        "split_speed.svg",
        "cost_model.svg",
    ] {
        assert!(
            std::fs::read_to_string(dir.join(svg))
                .unwrap()
                .starts_with("<svg"),
            "{svg}"
        );
    }
}

/// `siroh wide` as a user runs it, under validation: every tree × width × distribution row, each
/// wide row with its Δ against the binary kernel and each SIROH row with its Δ against SAH (an
/// interval around the estimate), every interval's GPU ns kept, wide nodes fewer per ray than
/// binary nodes, the compressed 8-wide rows ("8c", the default widths 2,4,8,8c) with fewer node
/// bytes per triangle than the uncompressed 8-wide ones, the Markdown written; a bad width and a
/// bad heuristic are one line each.
#[test]
fn wide_times_binary_and_wide_trees_paired() {
    let (json, md) = (tmp("wide.json"), tmp("wide.md"));
    ok(&siroh(&[
        "wide",
        "room",
        "--frames",
        "2",
        "--rounds",
        "2",
        "--size",
        "32x32",
        "--rays",
        "primary,shadow",
        "--validation",
        "--json",
        json.to_str().unwrap(),
        "--md",
        md.to_str().unwrap(),
    ]));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2 * 4 * 2, "{rows:?}");
    let compressed: Vec<_> = rows.iter().filter(|r| r["compressed"] == true).collect();
    assert_eq!(compressed.len(), 2 * 2);
    for c in &compressed {
        assert_eq!(c["width"], 8);
        let plain = rows
            .iter()
            .find(|b| {
                b["width"] == 8
                    && b["compressed"] == false
                    && b["heuristic"] == c["heuristic"]
                    && b["rays"] == c["rays"]
            })
            .unwrap();
        assert!(
            c["node_bytes_per_triangle"].as_f64().unwrap()
                < plain["node_bytes_per_triangle"].as_f64().unwrap(),
            "{c}\n{plain}"
        );
    }
    let delta_ok = |d: &serde_json::Value| {
        let (lo, m, hi) = (
            d["ci_pct"][0].as_f64().unwrap(),
            d["pct"].as_f64().unwrap(),
            d["ci_pct"][1].as_f64().unwrap(),
        );
        lo <= m && m <= hi
    };
    for r in rows {
        let w = r["width"].as_u64().unwrap();
        assert_eq!(r["vs_binary"].is_null(), w == 2, "{r}");
        assert_eq!(r["vs_first_tree"].is_null(), r["heuristic"] == "sah", "{r}");
        for k in ["vs_binary", "vs_first_tree"] {
            if !r[k].is_null() {
                assert!(delta_ok(&r[k]), "{r}");
            }
        }
        assert!(r["mrays_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert_eq!(r["gpu_ns"].as_array().unwrap().len(), 2, "{r}");
        // The same tree's binary row on the same distribution visits more nodes per ray.
        if w > 2 {
            let bin = rows
                .iter()
                .find(|b| {
                    b["width"] == 2 && b["heuristic"] == r["heuristic"] && b["rays"] == r["rays"]
                })
                .unwrap();
            assert!(
                r["nodes_per_ray"].as_f64().unwrap() < bin["nodes_per_ray"].as_f64().unwrap(),
                "{r}\n{bin}"
            );
        }
    }
    let text = std::fs::read_to_string(&md).unwrap();
    assert_eq!(
        text.lines().filter(|l| l.starts_with("| room |")).count(),
        16,
        "{text}"
    );
    assert!(text.lines().any(|l| l.contains("| 8c |")), "{text}");
    let out = siroh(&["wide", "room", "--width", "3"]);
    common::one_line_error(&out, "--width 3");
    let out = siroh(&["wide", "room", "--width", "4c"]);
    common::one_line_error(&out, "--width 4c");
    let out = siroh(&["wide", "room", "--heuristic", "fast"]);
    assert!(!out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim().lines().count(),
        1
    );
}

/// `siroh validate --width 4|8|8c`: the wide kernel (uncompressed, or compressed 8-wide) equals its
/// CPU reference per ray (hits and counters) on every distribution of both trees, under
/// validation, on the room and cornell; a
/// bad width, and a binary kernel asked for with a wide tree, are one line each.
#[test]
fn validate_checks_wide_trees() {
    for scene in ["room", "cornell"] {
        for w in ["4", "8", "8c"] {
            validate(scene, &["--width", w, "--size", "48x48"]);
        }
    }
    // The wide kernels without the f64 fallback (what the bench times) and with it.
    for k in ["watertight", "watertight-fp64"] {
        validate("room", &["--width", "8c", "--kernel", k, "--size", "32x32"]);
    }
    common::one_line_error(&siroh(&["validate", "room", "--width", "16"]), "--width 16");
    common::one_line_error(
        &siroh(&[
            "validate",
            "room",
            "--width",
            "4",
            "--kernel",
            "speculative",
        ]),
        "--width 4, 8 or 8c",
    );
}

/// Issue 15 part 4 through the commands: with the test chunk limit at 8 KiB
/// (`SIROH_MAX_CHUNK_BYTES`), `validate` traces the room's split binary and compressed 8-wide
/// trees (GPU = CPU on every distribution, under validation) and `bench` times split trees with
/// rays spawned from split scene triangles; a scene needing more chunks than the kernels bind is
/// one error line naming the size, the chunks and the limit.
#[test]
fn split_arrays_through_validate_and_bench() {
    let run = |args: &[&str]| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_siroh"));
        c.args(args).env("SIROH_MAX_CHUNK_BYTES", "8192");
        if std::env::var_os("SIROH_SCENE_DIR").is_none() {
            let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes");
            c.env("SIROH_SCENE_DIR", d);
        }
        c.output().expect("run siroh")
    };
    for (width, kernel) in [
        ("2", "watertight"),
        ("2", "quantized-persistent"),
        ("8c", "watertight"),
    ] {
        let out = ok(&run(&[
            "validate",
            "room",
            "--validation",
            "--size",
            "32x32",
            "--width",
            width,
            "--kernel",
            kernel,
        ]));
        assert!(out.contains("all distributions agree"), "{out}");
        let split = out
            .lines()
            .filter(|l| l.contains("(split kernels)"))
            .count();
        // Both heuristics' binary trees, and at 8c their compressed trees too.
        let want = if width == "2" { 2 } else { 4 };
        assert_eq!(
            split, want,
            "every tree split at width {width}, {kernel}:\n{out}"
        );
        if kernel.starts_with("quantized") {
            assert_eq!(out.matches("quantized nodes").count(), 2, "{out}");
        }
    }
    let out = ok(&run(&[
        "bench",
        "room",
        "--validation",
        "--frames",
        "2",
        "--size",
        "16x16",
        "--budget-s",
        "1",
        "--rays",
        "primary,shadow,diffuse",
    ]));
    assert!(out.contains("| room | diffuse | siroh |"), "{out}");
    let out = run(&["validate", "forest:20k", "--validation", "--size", "8x8"]);
    common::one_line_error(&out, "chunks");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("SIROH_MAX_CHUNK_BYTES") && err.contains("at most 12 chunks"),
        "{err}"
    );
}
