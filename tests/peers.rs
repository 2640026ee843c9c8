//! The peers of `siroh compare` (issue 7). With the `peers` feature: the obvhs and bvh trees,
//! converted to our layout, pass our `validate()` and trace to the brute force's hits and to our own
//! tree's; Embree's hits agree with ours; degenerate input is an error, not a panic; the command runs
//! end to end under validation. Without it: `siroh compare` says so in one line.

use std::process::{Command, Output};

fn siroh(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_siroh"))
        .args(args)
        .output()
        .expect("run siroh")
}

#[cfg(not(feature = "peers"))]
#[test]
fn compare_without_the_feature_is_one_line() {
    let out = siroh(&["compare", "room", "--frames", "1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("built without the peers feature"), "{err}");
}

#[cfg(feature = "peers")]
mod with_peers {
    use super::siroh;

    use glam::Vec3;
    use siroh::agreement::{compare, compare_abs, DEFAULT_REL_TOL};
    use siroh::bvh::{self, Bvh};
    use siroh::constants::NO_HIT;
    use siroh::geom::{Ray, Triangle};
    use siroh::layout::GpuHit;
    use siroh::peers::compare::{our_config, EMBREE_ABS_TOL_PER_DIAGONAL, EMBREE_REL_TOL};
    use siroh::peers::{bvh_crate, embree, embree_builder, obvhs_peer};
    use siroh::rays;
    use siroh::scene::{self, LoadOptions, Scene};
    use siroh::trace::{brute_closest_f64, trace_closest_all, triangles_of};

    fn room() -> Scene {
        scene::load("room", None, LoadOptions::default()).expect("built-in room")
    }

    /// Primary rays of frame 0 at 48×48 and 2304 interior rays: every kind of hit the room has.
    fn test_rays(s: &Scene) -> Vec<Ray> {
        let mut r = rays::primary(&s.camera(0, 4), 48, 48);
        r.extend(rays::interior(&s.bounds(), 48 * 48, 7));
        r
    }

    fn hits(flat: &siroh::layout::FlatBvh, rays: &[Ray]) -> Vec<GpuHit> {
        trace_closest_all(flat, rays)
            .iter()
            .map(|r| r.hit)
            .collect()
    }

    /// Every peer tree over `s`, converted.
    fn peer_trees(s: &Scene) -> Vec<(String, Bvh)> {
        let boxes = s.boxes();
        let mut out = Vec::new();
        let input = obvhs_peer::input(&boxes);
        for p in obvhs_peer::Preset::ALL {
            let (t, ms) = obvhs_peer::build(&input, p);
            out.push((
                format!("obvhs {p}"),
                obvhs_peer::to_bvh(&t, boxes.len(), ms).expect("convert obvhs"),
            ));
        }
        let mut shapes = bvh_crate::input(&boxes);
        for par in [false, true] {
            let (t, ms) = bvh_crate::build(&mut shapes, par);
            out.push((
                format!("bvh parallel={par}"),
                bvh_crate::to_bvh(&t, &shapes, ms).expect("convert bvh"),
            ));
        }
        let dev = embree::Device::new(Some(1)).expect("Embree device");
        let input = embree_builder::input(&boxes);
        for q in [
            embree_builder::Quality::Low,
            embree_builder::Quality::Medium,
        ] {
            let b =
                embree_builder::build(&dev, &input, &Default::default(), q).expect("rtcBuildBVH");
            out.push((
                format!("embree builder {}", q.name()),
                b.to_bvh().expect("convert embree"),
            ));
        }
        out
    }

    /// Embree's binned SAH builder, given our cost model, builds a tree of our kind: leaves within
    /// our bounds, every primitive once, and a SAH cost within 10 % of our binned SAH tree's (the
    /// same greedy criterion; bins, ties and the fallback for a node too big for a leaf differ:
    /// Embree takes its best split where we split at the median, 5 % dearer at C_T = 8 on the room). A traversal cost of C_T = 8
    /// makes fewer, larger leaves: the arguments reach the builder.
    #[test]
    fn embree_builder_uses_our_cost_model() {
        let dev = embree::Device::new(Some(1)).expect("Embree device");
        for name in ["room", "forest:20k"] {
            let s = scene::load(name, None, LoadOptions::default()).unwrap();
            let boxes = s.boxes();
            let input = embree_builder::input(&boxes);
            let mut leaves = Vec::new();
            for ct in [1.0, 8.0] {
                let cfg = bvh::BuildConfig {
                    ct,
                    ..Default::default()
                };
                let e = embree_builder::build(&dev, &input, &cfg, embree_builder::Quality::Medium)
                    .unwrap()
                    .to_bvh()
                    .unwrap();
                e.validate(&boxes)
                    .unwrap_or_else(|err| panic!("{name}: {err}"));
                let es = e.stats(&cfg);
                assert!(
                    es.leaf_size_histogram.len() <= cfg.max_leaf as usize + 1,
                    "{name}"
                );
                assert!(es.max_depth <= cfg.max_depth, "{name}");
                let ours = bvh::build(&boxes, &cfg).unwrap().stats(&cfg);
                let r = es.sah_cost / ours.sah_cost;
                assert!(
                    (0.9..1.1).contains(&r),
                    "{name} C_T {ct}: Embree's SAH cost {} against ours {} ({r})",
                    es.sah_cost,
                    ours.sah_cost
                );
                leaves.push(es.leaves);
            }
            assert!(
                leaves[1] < leaves[0],
                "{name}: C_T = 8 should make fewer leaves: {leaves:?}"
            );
        }
        // A depth cap the input cannot meet: Embree's error, one line, no tree.
        let room = room();
        let boxes = room.boxes();
        let shallow = bvh::BuildConfig {
            max_depth: 3,
            ..Default::default()
        };
        let err = embree_builder::build(
            &dev,
            &embree_builder::input(&boxes),
            &shallow,
            embree_builder::Quality::Medium,
        )
        .err()
        .expect("a depth cap of 3 over 1,200 triangles cannot hold");
        assert!(err.starts_with("Embree") && !err.contains('\n'), "{err}");
        // One primitive: a one-leaf tree.
        let one = [siroh::geom::Aabb::new(glam::Vec3::ZERO, glam::Vec3::ONE)];
        let t = embree_builder::build(
            &dev,
            &embree_builder::input(&one),
            &Default::default(),
            embree_builder::Quality::Medium,
        )
        .unwrap()
        .to_bvh()
        .unwrap();
        t.validate(&one).unwrap();
        assert_eq!(t.nodes.len(), 1);
        let err = embree_builder::build(
            &dev,
            &embree_builder::input(&[]),
            &Default::default(),
            embree_builder::Quality::Medium,
        )
        .err()
        .expect("no primitives is an error");
        assert!(err.contains("0 primitives"), "{err}");
    }

    #[test]
    fn converted_peer_trees_validate_and_trace_like_brute_force_and_ours() {
        let s = room();
        let boxes = s.boxes();
        let rays = test_rays(&s);
        let ours = bvh::build(
            &boxes,
            &our_config(bvh::Heuristic::Sah, bvh::SplitSearch::Sweep, None),
        )
        .unwrap()
        .flatten(&s.triangles);
        let ours_hits = hits(&ours, &rays);
        let tris = triangles_of(&ours);
        let brute: Vec<GpuHit> = rays
            .iter()
            .map(|r| brute_closest_f64(&tris, r).to_gpu_hit())
            .collect();
        assert!(
            brute.iter().filter(|h| h.prim_id != NO_HIT).count() > rays.len() / 2,
            "the test rays should mostly hit"
        );
        let diag = s.bounds().extent().as_dvec3().length();
        for (name, tree) in peer_trees(&s) {
            tree.validate(&boxes)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let st = tree.stats(&Default::default());
            assert!(st.sah_cost.is_finite() && st.sah_cost > 0.0, "{name}");
            let flat = tree.flatten(&s.triangles);
            let res = trace_closest_all(&flat, &rays);
            assert!(res.iter().all(|r| r.flags == 0), "{name}: stack overflow");
            let h: Vec<GpuHit> = res.iter().map(|r| r.hit).collect();
            // Same f32 test over a different tree: identical answers up to equal-t ties.
            let a = compare(&h, &ours_hits, DEFAULT_REL_TOL);
            assert_eq!(a.mismatches, 0, "{name} vs our tree: {:?}", a.worst);
            let b = compare_abs(&h, &brute, 1e-4, 1e-5 * diag);
            assert!(
                b.mismatches * 1000 <= b.rays,
                "{name} vs brute force: {} of {} differ: {:?}",
                b.mismatches,
                b.rays,
                b.worst
            );
        }
    }

    #[test]
    fn embree_agrees_with_our_traversal() {
        let s = room();
        let rays = test_rays(&s);
        let boxes = s.boxes();
        let ours = bvh::build(&boxes, &Default::default())
            .unwrap()
            .flatten(&s.triangles);
        let ours_hits = hits(&ours, &rays);
        let diag = s.bounds().extent().as_dvec3().length();
        for threads in [Some(1), None] {
            let dev = embree::Device::new(threads).expect("Embree device");
            assert!(!dev.properties().backface_culling);
            let scene = embree::Scene::build(&dev, &s.triangles).expect("Embree scene");
            assert!(scene.commit_ms >= 0.0);
            for (call, h) in [
                ("rtcIntersect1", embree::intersect1_all(&scene, &rays)),
                (
                    "rtcIntersect8",
                    embree::intersect8_all(&scene, &rays, false),
                ),
                (
                    "rtcIntersect8 coherent",
                    embree::intersect8_all(&scene, &rays, true),
                ),
            ] {
                let a = compare_abs(
                    &h,
                    &ours_hits,
                    EMBREE_REL_TOL,
                    EMBREE_ABS_TOL_PER_DIAGONAL * diag,
                );
                assert!(
                    a.mismatches * 1000 <= a.rays && a.agree * 100 >= a.rays * 99,
                    "{call}: {} agree, {} ties, {} mismatches of {}: {:?}",
                    a.agree,
                    a.ties,
                    a.mismatches,
                    a.rays,
                    a.worst
                );
            }
        }
    }

    #[test]
    fn one_triangle_and_empty_input() {
        let tri = vec![Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y)];
        let boxes: Vec<_> = tri.iter().map(|t| t.bounds()).collect();
        let ray = Ray::new(Vec3::new(0.2, 0.2, 1.0), -Vec3::Z, 0.0, f32::INFINITY);
        let (t, ms) = obvhs_peer::build(&obvhs_peer::input(&boxes), obvhs_peer::Preset::Medium);
        let o = obvhs_peer::to_bvh(&t, 1, ms).unwrap();
        let mut shapes = bvh_crate::input(&boxes);
        let (t, ms) = bvh_crate::build(&mut shapes, false);
        let b = bvh_crate::to_bvh(&t, &shapes, ms).unwrap();
        for tree in [o, b] {
            tree.validate(&boxes).unwrap();
            let h = trace_closest_all(&tree.flatten(&tri), &[ray]);
            assert_eq!(h[0].hit.prim_id, 0);
            assert!((h[0].hit.t - 1.0).abs() < 1e-6);
        }
        let dev = embree::Device::new(Some(1)).unwrap();
        let scene = embree::Scene::build(&dev, &tri).unwrap();
        let h = scene.intersect1(&ray);
        assert_eq!(h.prim_id, 0);
        assert!((h.t - 1.0).abs() < 1e-6);
        let miss = scene.intersect1(&Ray::new(Vec3::new(5.0, 5.0, 1.0), -Vec3::Z, 0.0, 10.0));
        assert_eq!(miss.prim_id, NO_HIT);
        let err = embree::Scene::build(&dev, &[])
            .err()
            .expect("empty scene is an error");
        assert!(err.contains("0 triangles"), "{err}");
        // The bvh crate builds nothing from nothing; the converter says so.
        let (t, ms) = bvh_crate::build(&mut [], false);
        assert!(bvh_crate::to_bvh(&t, &[], ms).is_err());
    }

    #[test]
    fn compare_runs_end_to_end_under_validation() {
        let dir = std::env::temp_dir().join(format!("siroh-compare-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (json, md) = (dir.join("c.json"), dir.join("c.md"));
        let out = siroh(&[
            "compare",
            "room",
            "--frames",
            "1",
            "--size",
            "32x32",
            "--repeat",
            "1",
            "--build-repeat",
            "1",
            "--width",
            "4,8c",
            "--kernel",
            "quantized-persistent",
            "--validation",
            "--quiet",
            "--json",
            json.to_str().unwrap(),
            "--md",
            md.to_str().unwrap(),
        ]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let sc = &v["scenes"][0];
        assert_eq!(sc["scene"], "room");
        assert_eq!(v["config"]["kernel"], "quantized-persistent");
        // 12 ours (6 greedy — SAH, SIROH and the fitted metric, binned and sweep — on one thread
        // and on all, 6 optimized on one: the full, fast and single efforts) + 3 obvhs presets ×
        // 2 + bvh × 2 + Embree's scene × 2 + Embree's builder API × 2; 17 binary trees, all valid.
        let builds = sc["builds"].as_array().unwrap();
        assert_eq!(builds.len(), 30);
        let ours_all = builds
            .iter()
            .filter(|b| b["family"] == "ours" && b["threads"].as_u64().unwrap() > 1)
            .count();
        assert_eq!(
            ours_all,
            if rayon::current_num_threads() > 1 {
                6
            } else {
                0
            },
            "{builds:?}"
        );
        let trees = sc["trees"].as_array().unwrap();
        assert_eq!(trees.len(), 17);
        assert!(trees.iter().all(|t| t["validate"] == "ok"), "{trees:?}");
        assert!(
            trees
                .iter()
                .any(|t| t["tree"] == "embree builder binned SAH (binary, our costs)"),
            "{trees:?}"
        );
        // Each optimized tree is cheaper under its own metric than the greedy sweep tree.
        let cost = |name: &str, field: &str| {
            trees
                .iter()
                .find(|t| t["tree"] == name)
                .unwrap_or_else(|| panic!("no tree {name}: {trees:?}"))[field]
                .as_f64()
                .unwrap()
        };
        for (m, field) in [("SAH", "sah_cost"), ("SIROH", "siroh_cost")] {
            let greedy = cost(&format!("ours sweep {m}"), field);
            for effort in ["", " (fast)", " (single)"] {
                let optimized = cost(&format!("ours sweep {m} optimized{effort}"), field);
                assert!(optimized < greedy, "{m}{effort}: {optimized} vs {greedy}");
            }
        }
        // Every tree has its EPO and ray-set cost, on the same ray sample.
        let count = trees[0]["measures"]["ray_set"][0]["ray_count"].clone();
        for t in trees {
            let m = &t["measures"];
            assert!(m["epo"]["epo"].as_f64().unwrap() >= 0.0, "{t}");
            assert!(m["ray_set_cost"].as_f64().unwrap() > 0.0, "{t}");
            assert_eq!(m["ray_set"].as_array().unwrap().len(), 4);
            assert_eq!(m["ray_set"][0]["ray_count"], count);
        }
        // 17 trees × 3 distributions and (`--width 4,8c`) our sweep SAH and SIROH trees at 4 and
        // 8c wide, none with a hit differing from the reference tree's; the wide rows visit
        // fewer (wide) nodes than their binary trees.
        let q = sc["quality"].as_array().unwrap();
        assert_eq!(q.len(), 51 + 2 * 2 * 3);
        assert!(q.iter().all(|r| r["vs_reference"]["mismatches"] == 0));
        for m in ["SAH", "SIROH"] {
            for w in ["4", "8c"] {
                let name = format!("ours sweep {m} {w}-wide");
                for r in q.iter().filter(|r| r["tree"] == name.as_str()) {
                    let bin = q
                        .iter()
                        .find(|b| b["tree"] == format!("ours sweep {m}") && b["rays"] == r["rays"])
                        .unwrap();
                    assert!(
                        r["nodes_per_ray"].as_f64().unwrap()
                            < bin["nodes_per_ray"].as_f64().unwrap(),
                        "{r}\n{bin}"
                    );
                }
                assert_eq!(
                    q.iter().filter(|r| r["tree"] == name.as_str()).count(),
                    3,
                    "{name}"
                );
            }
        }
        // 2 CPU + 2 Embree + 2 Vulkan binary + 4 Vulkan wide (SAH and SIROH at 4 and 8c) variants
        // × 3 distributions, every one timed and agreeing.
        let sp = sc["speed"].as_array().unwrap();
        assert_eq!(sp.len(), 30);
        for m in ["SAH", "SIROH"] {
            for w in ["4", "8c"] {
                let name = format!("ours Vulkan sweep {m} {w}-wide");
                assert_eq!(
                    sp.iter().filter(|r| r["variant"] == name.as_str()).count(),
                    3,
                    "{name}: {sp:?}"
                );
            }
        }
        for r in sp {
            assert!(r["mrays_per_s"].as_f64().unwrap() > 0.0, "{r}");
            // Every round's time, and (but for Embree's rtcIntersect1 itself) the paired Δ
            // against rtcIntersect1 with an interval around it.
            assert!(!r["samples_ms"].as_array().unwrap().is_empty(), "{r}");
            if r["variant"] != "Embree rtcIntersect1" {
                let d = &r["vs_embree1"];
                let m = d["log_ratio"].as_f64().unwrap();
                if d["samples"] == 1 {
                    // One paired sample (`--repeat 1`, one frame) has no interval: null bounds.
                    assert!(d["log_lo"].is_null() && d["log_hi"].is_null(), "{r}");
                } else {
                    let (lo, hi) = (d["log_lo"].as_f64().unwrap(), d["log_hi"].as_f64().unwrap());
                    assert!(lo <= m && m <= hi, "{r}");
                }
            }
            let a = &r["vs_reference"];
            let (n, bad) = (
                a["rays"].as_u64().unwrap(),
                a["mismatches"].as_u64().unwrap(),
            );
            assert!(n > 0 && bad * 1000 <= n, "{r}");
        }
        // The quantized kernel (`--kernel quantized-persistent`) finds the exact tree's closest
        // hits: no mismatch at all on the binary rows.
        let binary: Vec<_> = sp
            .iter()
            .filter(|r| {
                let v = r["variant"].as_str().unwrap();
                v.starts_with("ours Vulkan") && !v.ends_with("-wide")
            })
            .collect();
        assert_eq!(binary.len(), 6, "{sp:?}");
        assert!(
            binary.iter().all(|r| r["vs_reference"]["mismatches"] == 0),
            "{binary:?}"
        );
        let text = std::fs::read_to_string(&md).unwrap();
        assert!(text.contains("### Targets of issue 7"), "{text}");
        assert!(
            text.contains("binary kernel quantized-persistent (`--kernel`)"),
            "{text}"
        );
        assert!(text.contains("### Targets of issue 15"), "{text}");
        assert!(text.contains("Embree's builder API, 1 thread"), "{text}");
        assert!(text.contains("| EPO | ray-set cost |"), "{text}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn compare_bad_input_is_one_line() {
        for args in [
            &["compare", "no-such-scene"][..],
            &["compare", "room", "--rays", "shadow", "--no-gpu"][..],
            &["compare", "room", "--frames", "0"][..],
            &["compare", "room", "--width", "3", "--no-gpu"][..],
            &["compare", "room", "--kernel", "persistent", "--no-gpu"][..],
            &["compare", "room", "--kernel", "no-such-kernel"][..],
        ] {
            let out = siroh(args);
            assert!(!out.status.success(), "{args:?}");
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
            assert!(!err.contains("panicked"), "{err}");
        }
    }
}
