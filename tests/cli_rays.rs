//! `siroh rays` and ray files as a user meets them (no GPU needed): every generated distribution
//! written in both formats reads back bit for bit as the rays `siroh validate` traces; a file
//! converts between the formats unchanged; bad files and bad `--rays` lists are one clear line.

mod common;

use std::path::{Path, PathBuf};

use siroh::bvh::Heuristic;
use siroh::cli::common::build_tree;
use siroh::frame::{self, FrameSpec};
use siroh::geom::Ray;
use siroh::layout::GpuHit;
use siroh::rays::file::{read_rays, write_rays, RayFileFormat};
use siroh::rays::RayKind;
use siroh::scene::{self, LoadOptions};

#[path = "support/cli.rs"]
mod cli;
use cli::{ok, siroh};

fn tmp(name: &str) -> PathBuf {
    cli::tmp_in("cli-rays", name)
}

fn bits(r: &[Ray]) -> Vec<[u32; 8]> {
    r.iter()
        .map(|r| {
            [
                r.origin.x, r.origin.y, r.origin.z, r.tmin, r.dir.x, r.dir.y, r.dir.z, r.tmax,
            ]
            .map(f32::to_bits)
        })
        .collect()
}

/// The rays of `kind` for frame 3 of 16 at 24×16 of the room, as `siroh validate` makes them
/// (secondaries from the SAH tree's CPU primary hits).
fn expected(kind: RayKind) -> Vec<Ray> {
    expected_seeded(kind, frame::DEFAULT_SEED)
}

/// [`expected`] with the generated sets seeded from `seed` (`frame::generate_seeded`).
fn expected_seeded(kind: RayKind, seed: u32) -> Vec<Ray> {
    let scene = scene::load("room", None, LoadOptions::default()).unwrap();
    let spec = FrameSpec {
        frame: 3,
        frames: 16,
        width: 24,
        height: 16,
    };
    let primary = frame::primary(&scene, &spec);
    let cfg = siroh::bvh::BuildConfig {
        heuristic: Heuristic::Sah,
        ..Default::default()
    };
    let built = build_tree(&scene, &cfg).unwrap();
    let hits: Vec<GpuHit> = siroh::trace::trace_closest_all(&built.flat, &primary)
        .iter()
        .map(|r| r.hit)
        .collect();
    frame::generate_seeded(
        seed,
        kind,
        &scene,
        &scene.bounds(),
        &spec,
        &primary,
        &hits,
        frame::DEFAULT_AO_RAYS,
    )
    .rays
}

/// `--seed` seeds the generated sets as `siroh bench --seed` does (`frame::seed_with`): the
/// interior rays of seed 7 are `frame::generate_seeded(7, …)`'s and differ from the default's;
/// the JSON names the frame, size and seed.
#[test]
fn seed_makes_the_generated_sets_of_bench_seed() {
    let want = expected_seeded(RayKind::Interior, 7);
    let path = tmp("interior-seed7.bin");
    let json = tmp("interior-seed7.json");
    ok(&siroh(&[
        "rays",
        "room",
        "--rays",
        "interior",
        "--size",
        "24x16",
        "--frame",
        "3",
        "--seed",
        "7",
        "--out",
        path.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]));
    let got = read_rays(&path).unwrap().rays;
    assert_eq!(bits(&got), bits(&want));
    assert_ne!(bits(&got), bits(&expected(RayKind::Interior)));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["seed"], 7);
    assert_eq!(j["frame"], 3);
    assert_eq!(j["size"], "24x16");
    assert!(j["spawned_from"].is_null());
}

#[test]
fn every_distribution_round_trips_through_both_formats_bit_exact() {
    for kind in RayKind::ALL {
        let want = expected(kind);
        assert!(!want.is_empty(), "{kind}");
        for ext in ["bin", "npy"] {
            let path = tmp(&format!("{kind}.{ext}"));
            let out = ok(&siroh(&[
                "rays",
                "room",
                "--rays",
                kind.name(),
                "--size",
                "24x16",
                "--frame",
                "3",
                "--out",
                path.to_str().unwrap(),
            ]));
            assert!(
                out.contains(&format!("{} {kind} rays", want.len())),
                "{out}"
            );
            let f = read_rays(&path).unwrap();
            let format = if ext == "npy" {
                RayFileFormat::Npy
            } else {
                RayFileFormat::Binary
            };
            assert_eq!(f.format, format);
            assert_eq!(bits(&f.rays), bits(&want), "{kind} .{ext}");
            assert_eq!(f.invalid.count, 0, "{kind}");
        }
        // A conversion changes nothing.
        let converted = tmp(&format!("{kind}.converted.bin"));
        let npy = tmp(&format!("{kind}.npy"));
        ok(&siroh(&[
            "rays",
            "room",
            "--rays",
            &format!("file:{}", npy.display()),
            "--out",
            converted.to_str().unwrap(),
        ]));
        assert_eq!(
            std::fs::read(&converted).unwrap(),
            std::fs::read(tmp(&format!("{kind}.bin"))).unwrap()
        );
    }
}

#[test]
fn invalid_rays_are_kept_counted_and_reported() {
    let mut rays = expected(RayKind::Interior);
    let n = rays.len();
    rays[5].origin.x = f32::NAN;
    rays[9].dir = glam::Vec3::ZERO;
    rays[11].tmin = 2.0;
    rays[11].tmax = 1.0;
    rays[12].tmin = -1.0;
    let path = tmp("planted.npy");
    write_rays(&path, &rays).unwrap();
    let back = read_rays(&path).unwrap();
    assert_eq!(bits(&back.rays), bits(&rays), "kept in place, bit for bit");
    assert_eq!(
        (
            back.invalid.count,
            back.invalid.first,
            back.invalid.negative_tmin
        ),
        (3, Some(5), 1)
    );
    let out = ok(&siroh(&[
        "rays",
        "room",
        "--rays",
        &format!("file:{}", path.display()),
        "--out",
        tmp("planted.bin").to_str().unwrap(),
        "--json",
        tmp("planted.json").to_str().unwrap(),
    ]));
    assert!(
        out.contains(&format!(
            "{n} rays of {} written to",
            path.display()
        )) && out.contains("3 invalid (1 non-finite, 1 zero direction, 1 NaN bound or tmin > tmax; first: ray 5)")
            && out.contains("1 with tmin < 0"),
        "{out}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp("planted.json")).unwrap()).unwrap();
    assert_eq!(json["invalid"]["count"], 3);
    assert_eq!(json["ray_count"], n);
}

fn write(name: &str, bytes: &[u8]) -> String {
    let p = tmp(name);
    std::fs::write(&p, bytes).unwrap();
    p.display().to_string()
}

#[test]
fn bad_ray_files_and_lists_are_one_clear_line() {
    let good = siroh::rays::file::encode_binary(&expected(RayKind::Primary)[..10]);
    let npy = siroh::rays::file::encode_npy(&expected(RayKind::Primary)[..10]);
    let mut wrong_dtype = npy.clone();
    let at = wrong_dtype.windows(3).position(|w| w == b"<f4").unwrap();
    wrong_dtype[at + 2] = b'8';
    let cases: Vec<(String, &str)> = vec![
        (
            write("short.bin", &good[..good.len() - 3]),
            "header says 10 rays (352 bytes with the header), but the file has 349 bytes",
        ),
        (
            write("magic.bin", b"PLY\nformat"),
            "neither a siroh ray file",
        ),
        (
            write("dtype.npy", &wrong_dtype),
            ".npy dtype '<f8' is not '<f4'",
        ),
        (
            tmp("absent.bin").display().to_string(),
            "absent.bin: No such file",
        ),
    ];
    for (path, expect) in &cases {
        let list = format!("file:{path}");
        // The file is read before any GPU work: validate and bench fail the same way.
        for cmd in ["rays", "validate", "bench"] {
            let mut args = vec![cmd, "room", "--rays", &list];
            if cmd == "rays" {
                args.extend(["--out", "/tmp/unused.bin"]);
            }
            let out = siroh(&args);
            common::one_line_error(&out, expect);
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(stderr.contains(Path::new(path).file_name().unwrap().to_str().unwrap()));
        }
    }
    let empty = write("empty.bin", &siroh::rays::file::encode_binary(&[]));
    common::one_line_error(
        &siroh(&["validate", "room", "--rays", &format!("file:{empty}")]),
        "holds 0 rays",
    );
    common::one_line_error(
        &siroh(&["validate", "room", "--rays", "primary,file:"]),
        "`file:` needs a path",
    );
    common::one_line_error(
        &siroh(&["bench", "room", "--rays", "file:a,file:b"]),
        "names `file:` twice",
    );
    common::one_line_error(
        &siroh(&[
            "rays",
            "room",
            "--rays",
            "primary,ao",
            "--out",
            "/tmp/x.bin",
        ]),
        "name exactly one distribution",
    );
    common::one_line_error(
        &siroh(&[
            "render",
            "room",
            "--rays",
            "file:x.bin",
            "--png",
            "/tmp/x.png",
        ]),
        "unknown ray distribution `file:x.bin`",
    );
}

/// Values past what the machine can hold are one clear line before any work: `--ao-rays` outside
/// 1..=64 (4294967295 once aborted on an allocation failure, 0 silently acted as 1), a frame of
/// more AO rays than a batch holds, and `--threads` past 1024 (100000 once hung starting threads).
#[test]
fn bounded_counts_are_one_clear_line() {
    for bad in ["0", "65", "4294967295"] {
        for cmd in ["rays", "render", "bench"] {
            let mut args = vec![cmd, "room", "--ao-rays", bad];
            if cmd == "rays" {
                args.extend(["--rays", "ao", "--out", "/tmp/unused.bin"]);
            }
            common::one_line_error(&siroh(&args), "expected a whole number 1..=64");
        }
    }
    common::one_line_error(
        &siroh(&[
            "rays",
            "room",
            "--rays",
            "ao",
            "--size",
            "8192x8192",
            "--ao-rays",
            "64",
            "--out",
            "/tmp/unused.bin",
        ]),
        "AO rays a frame, more than",
    );
    for bad in ["0", "1025", "100000"] {
        common::one_line_error(
            &siroh(&["build", "room", "--no-measures", "--threads", bad]),
            "expected 1..=1024",
        );
    }
    // `--out` into a missing directory: made before the work, as for every other output
    // (`common::check_outputs`); an output in a path through a file is one line before any work.
    let missing = tmp("no-such-dir");
    let _ = std::fs::remove_dir_all(&missing);
    let out = missing.join("x.bin");
    let primary_to = |path: &std::path::Path| {
        siroh(&[
            "rays",
            "room",
            "--rays",
            "primary",
            "--size",
            "8x8",
            "--out",
            path.to_str().unwrap(),
        ])
    };
    let done = primary_to(&out);
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    assert!(out.is_file());
    common::one_line_error(&primary_to(&out.join("y.bin")), "is not a directory");
    // A negative value after a space is the option's value, as after `=`: the same range error
    // naming the flag or field, not clap's "unexpected argument '-1'".
    for (flag, value, expect) in [
        ("--ct", "-1", "ct = -1"),
        ("--ci", "-1", "ci = -1"),
        ("--threads", "-1", "'--threads <N>'"),
        ("--fit-prior", "-0.1", "prior = -0.1"),
        ("--bins", "-3", "'--bins <BINS>'"),
    ] {
        let spaced = siroh(&["build", "room", "--no-measures", flag, value]);
        common::one_line_error(&spaced, expect);
        let joined = siroh(&["build", "room", "--no-measures", &format!("{flag}={value}")]);
        assert_eq!(spaced.stderr, joined.stderr);
        assert_eq!(spaced.status.code(), joined.status.code());
    }
    common::one_line_error(
        &siroh(&[
            "rays",
            "room",
            "--rays",
            "primary",
            "--size",
            "-16x16",
            "--out",
            "/tmp/unused.bin",
        ]),
        "--size \"-16x16\"",
    );
    // Tree options are checked where no tree is built too.
    for (flag, value) in [("--bins", "0"), ("--ct", "nan"), ("--ci", "0")] {
        common::one_line_error(
            &siroh(&[
                "rays",
                "room",
                "--rays",
                "primary",
                "--split",
                "binned",
                flag,
                value,
                "--out",
                "/tmp/unused.bin",
            ]),
            "",
        );
    }
    // In range, the same commands run.
    let out = tmp("ao64.bin");
    ok(&siroh(&[
        "rays",
        "room",
        "--rays",
        "ao",
        "--size",
        "8x8",
        "--ao-rays",
        "64",
        "--out",
        out.to_str().unwrap(),
    ]));
    ok(&siroh(&[
        "build",
        "room",
        "--no-measures",
        "--threads",
        "3",
    ]));
}

/// An error line quoting input stays one printable line: control characters in a scene name, a
/// mesh line or an argument are escaped (a NUL once reached the terminal raw).
#[test]
fn control_characters_in_quoted_input_are_escaped() {
    let obj = tmp("nul.obj");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\0\nv 0 1 0\nf 1 2 3\n").unwrap();
    for (args, expect) in [
        (
            vec!["build".to_string(), obj.to_str().unwrap().to_string()],
            "nul.obj:2: malformed line: `0\\0` is not a number".to_string(),
        ),
        (
            vec!["build".to_string(), "no\u{1b}[2Jsuch\nscene".to_string()],
            "unknown scene `no\\x1b[2Jsuch\\nscene`".to_string(),
        ),
    ] {
        let out = siroh(&args.iter().map(String::as_str).collect::<Vec<_>>());
        common::one_line_error(&out, &expect);
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert!(
            !stderr.trim_end().chars().any(|c| c.is_control()),
            "{stderr:?}"
        );
    }
}
