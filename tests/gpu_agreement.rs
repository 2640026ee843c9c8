//! GPU kernels against the CPU reference over trees from every metric and split search (and the
//! optimized trees), per ray:
//! the same primitive (or an equal-t tie) AND the same nodes-visited / triangles-tested counts,
//! since both run the same algorithm with the same float arithmetic.

mod common;

use siroh::agreement::{compare, DEFAULT_REL_TOL};
use siroh::bvh::{build_triangles, BuildConfig, Heuristic, SplitSearch};
use siroh::geom::{Aabb, Ray, Triangle};
use siroh::gpu::trace::{DeviceTree, RayBatch, Tracer, Variant};
use siroh::gpu::Gpu;
use siroh::layout::{FlatBvh, GpuHit, GpuRay};
use siroh::trace::{trace_any_all, trace_closest_all};

use common::Lcg;

fn scene(rng: &mut Lcg, n: usize) -> Vec<Triangle> {
    (0..n)
        .map(|_| {
            let c = rng.v() * 20.0;
            Triangle::new(c, c + (rng.v() - 0.5) * 2.0, c + (rng.v() - 0.5) * 2.0)
        })
        .collect()
}

fn rays(rng: &mut Lcg, n: usize, b: &Aabb) -> Vec<Ray> {
    let (c, r) = (b.center(), b.extent().length() * 0.5);
    (0..n)
        .map(|i| {
            if i % 2 == 0 {
                // interior: origin in the box, any direction; every other one reaching behind
                // its origin (tmin < 0: boxes behind it are entered, README "Ray files")
                let o = b.min + (b.max - b.min) * rng.v();
                let tmin = if i % 4 == 2 { -8.0 * rng.v().x } else { 0.0 };
                Ray::new(o, rng.dir(), tmin, f32::INFINITY)
            } else {
                // exterior: origin on the bounding sphere, aimed at a point in the box
                let o = c + rng.dir() * r;
                let target = b.min + (b.max - b.min) * rng.v();
                Ray::new(o, (target - o).normalize(), 0.0, f32::INFINITY)
            }
        })
        .collect()
}

fn gpu_trace(
    gpu: &Gpu,
    tracer: &Tracer,
    flat: &FlatBvh,
    rays: &[Ray],
    v: Variant,
) -> (Vec<GpuHit>, Vec<[u32; 2]>) {
    let q = v.quantized.then(|| siroh::qbvh::quantize(flat).unwrap());
    let tree = DeviceTree::upload_quantized(gpu, "tree", flat, q.as_ref()).unwrap();
    let gr: Vec<GpuRay> = rays
        .iter()
        .map(|r| GpuRay {
            origin: r.origin.to_array(),
            tmin: r.tmin,
            dir: r.dir.to_array(),
            tmax: r.tmax,
        })
        .collect();
    let mut batch = RayBatch::new(gpu, gr.len() as u32).unwrap();
    batch.upload(gpu, &gr).unwrap();
    let set = tracer.bind(&tree, &batch).unwrap();
    let (_, status) = tracer.trace(gpu, &set, &batch, v).unwrap();
    assert_eq!(status.overflowed, 0);
    assert_eq!(status.invalid, 0);
    (batch.hits(gpu).unwrap(), batch.counters(gpu).unwrap())
}

#[test]
fn gpu_equals_cpu_per_ray_for_every_metric_and_split() {
    common::validated(|gpu| {
        let mut rng = Lcg(2024);
        let tris = scene(&mut rng, 3000);
        let bounds = tris.iter().fold(Aabb::EMPTY, |b, t| b.union(t.bounds()));
        let rays = rays(&mut rng, 20_000, &bounds);
        let tracer = Tracer::new(gpu, &[Variant::closest(true), Variant::any(true)], 2).unwrap();
        // The rule of `siroh validate`: counters bit-identical where the device divides like the
        // CPU, else differing on at most COUNTER_MAX_DIFF_FRACTION of the rays.
        let probe = siroh::gpu::rounding::probe_division(gpu).unwrap();
        let allowed = if probe.exact() {
            0
        } else {
            (siroh::cli::validate::COUNTER_MAX_DIFF_FRACTION * rays.len() as f64) as usize
        };
        for heuristic in [Heuristic::Sah, Heuristic::Siroh, Heuristic::Exact] {
            for (split, optimize) in [
                (SplitSearch::Sweep, false),
                (SplitSearch::Binned { bins: 16 }, false),
                (SplitSearch::Sweep, true),
            ] {
                let cfg = BuildConfig {
                    heuristic,
                    split,
                    optimize,
                    ..Default::default()
                };
                let flat = build_triangles(&tris, &cfg).unwrap().flatten(&tris);
                for (variant, cpu) in [
                    (Variant::closest(true), trace_closest_all(&flat, &rays)),
                    (Variant::any(true), trace_any_all(&flat, &rays)),
                ] {
                    let (hits, counters) = gpu_trace(gpu, &tracer, &flat, &rays, variant);
                    let cpu_hits: Vec<GpuHit> = cpu.iter().map(|r| r.hit).collect();
                    let a = compare(&hits, &cpu_hits, DEFAULT_REL_TOL);
                    let what = format!("{heuristic} {split} optimize {optimize} {variant:?}");
                    assert_eq!(a.mismatches, 0, "{what}: {a:?}");
                    assert!(a.agree > rays.len() * 99 / 100, "{what}: {a:?}");
                    let hits_n = hits
                        .iter()
                        .filter(|h| h.prim_id != siroh::constants::NO_HIT)
                        .count();
                    assert!(hits_n > rays.len() / 4, "{what}: only {hits_n} hits");
                    let differing = (0..rays.len())
                        .filter(|&i| counters[i] != [cpu[i].nodes_visited, cpu[i].tris_tested])
                        .collect::<Vec<_>>();
                    assert!(
                        differing.len() <= allowed,
                        "{what}: {} rays with different counters ({allowed} allowed, {probe:?}), first {:?}: gpu {:?} cpu {:?}",
                        differing.len(),
                        differing[0],
                        counters[differing[0]],
                        (
                            cpu[differing[0]].nodes_visited,
                            cpu[differing[0]].tris_tested
                        )
                    );
                }
            }
        }
    });
}

/// Every traversal loop (`--kernel` while-while, speculative, persistent, and the quantized
/// kernels' if-if, while-while and persistent loops, whose reference traverses the tree with the
/// decoded boxes) against its CPU
/// reference (`Loop::reference`), per ray, closest and any hit: the same primitive and t bit for
/// bit (any hit: the same hit/miss), and the same counters where the device divides like the CPU
/// (else within `siroh validate`'s bound). The timed variants (no counters) return the same hits.
/// Persistent threads are also dispatched several times back to back, alone and interleaved with
/// if-if dispatches, in one command buffer (`trace_paired_variants`): every ray is still traced.
#[test]
fn every_traversal_loop_equals_its_cpu_reference() {
    use siroh::gpu::trace::{KernelChoice, Query};
    use siroh::trace::trace_all_with;
    common::validated(|gpu| {
        let mut rng = Lcg(77);
        let tris = scene(&mut rng, 3000);
        let bounds = tris.iter().fold(Aabb::EMPTY, |b, t| b.union(t.bounds()));
        // Not a multiple of the workgroup size, and more batches than persistent workgroups on
        // lavapipe would need.
        let rays = rays(&mut rng, 30_011, &bounds);
        let probe = siroh::gpu::rounding::probe_division(gpu).unwrap();
        let allowed = if probe.exact() {
            0
        } else {
            (siroh::cli::validate::COUNTER_MAX_DIFF_FRACTION * rays.len() as f64) as usize
        };
        let kernels = [
            KernelChoice::WhileWhile,
            KernelChoice::Speculative,
            KernelChoice::Persistent,
            KernelChoice::Quantized,
            KernelChoice::QuantizedWhileWhile,
            KernelChoice::QuantizedPersistent,
        ];
        let mut variants = Vec::new();
        for k in kernels {
            for q in [Query::Closest, Query::Any] {
                variants.push(k.variant(q, true));
                variants.push(k.variant(q, false));
            }
        }
        variants.push(Variant::closest(false));
        let tracer = Tracer::with_fp64(gpu, &variants, 8, false).unwrap();
        for heuristic in [Heuristic::Sah, Heuristic::Siroh] {
            let cfg = BuildConfig {
                heuristic,
                ..Default::default()
            };
            let flat = build_triangles(&tris, &cfg).unwrap().flatten(&tris);
            let quantized = siroh::qbvh::quantize(&flat).unwrap();
            let exact_cpu = trace_all_with(&flat, &rays, false, siroh::trace::Traversal::Ordered);
            for k in kernels {
                for q in [Query::Closest, Query::Any] {
                    let any = q == Query::Any;
                    let what = format!("{heuristic} {k} {q:?}");
                    let traversal = k.traversal().reference();
                    let cpu = if k.quantized() {
                        quantized.reference(
                            &rays,
                            any,
                            traversal,
                            siroh::trace::TriTest::WatertightFp64,
                        )
                    } else {
                        trace_all_with(&flat, &rays, any, traversal)
                    };
                    if k.quantized() && !any {
                        // Conservative boxes: the exact tree's closest hits, at most a few more
                        // nodes per ray, never fewer; no more triangles than on the exact tree
                        // plus what the extra nodes reach (leaves entered through exact boxes).
                        for (i, (c, e)) in cpu.iter().zip(&exact_cpu).enumerate() {
                            assert_eq!(
                                (c.hit.prim_id, c.hit.t.to_bits()),
                                (e.hit.prim_id, e.hit.t.to_bits()),
                                "{what} decoded tree ray {i}"
                            );
                        }
                        let sum = |v: &[siroh::trace::TraceResult]| {
                            v.iter().map(|c| u64::from(c.nodes_visited)).sum::<u64>()
                        };
                        let (qn, en) = (sum(&cpu), sum(&exact_cpu));
                        assert!(
                            qn >= en && (qn as f64) < 1.3 * en as f64,
                            "{what}: {qn} nodes on the decoded tree against {en}"
                        );
                    }
                    let (hits, counters) =
                        gpu_trace(gpu, &tracer, &flat, &rays, k.variant(q, true));
                    let (timed, _) = gpu_trace(gpu, &tracer, &flat, &rays, k.variant(q, false));
                    let mut differing = 0;
                    let mut check = common::HitCheck::new(probe.exact());
                    for (i, c) in cpu.iter().enumerate() {
                        for (h, label) in [(&hits[i], "counting"), (&timed[i], "timed")] {
                            let at = || format!("{what} {label} ray {i}");
                            if any {
                                check.any(h.prim_id != siroh::constants::NO_HIT, c.is_hit(), at);
                            } else {
                                check.closest(h, &c.hit, at);
                            }
                        }
                        differing += usize::from(counters[i] != [c.nodes_visited, c.tris_tested]);
                    }
                    check.finish(&what);
                    assert!(
                        differing <= allowed,
                        "{what}: {differing} rays with other counters"
                    );
                    let n_hits = cpu.iter().filter(|c| c.is_hit()).count();
                    assert!(n_hits > rays.len() / 4, "{what}: only {n_hits} hits");
                }
            }
            // Persistent dispatches back to back and interleaved with if-if in one submission.
            let tree = DeviceTree::upload(gpu, "tree", &flat).unwrap();
            let gr: Vec<GpuRay> = rays.iter().map(|&r| r.into()).collect();
            let mut batch = RayBatch::new(gpu, gr.len() as u32).unwrap();
            batch.upload(gpu, &gr).unwrap();
            let set = tracer.bind(&tree, &batch).unwrap();
            let cpu = trace_all_with(&flat, &rays, false, siroh::trace::Traversal::Ordered);
            let pers = KernelChoice::Persistent.variant(Query::Closest, false);
            let entries = [(&set, Variant::closest(false)), (&set, pers), (&set, pers)];
            for order in [[0usize, 1, 2], [1, 0, 2], [2, 1, 0]] {
                let (ns, status) = tracer
                    .trace_paired_variants(gpu, &entries, &order, &batch, 3)
                    .unwrap();
                assert_eq!((status.overflowed, status.invalid), (0, 0));
                assert!(ns.iter().all(|&t| t > 0.0), "{ns:?}");
                // The last dispatch recorded wrote the hits: whichever it was, all must match.
                let hits = batch.hits(gpu).unwrap();
                let mut check = common::HitCheck::new(probe.exact());
                for (i, c) in cpu.iter().enumerate() {
                    check.closest(&hits[i], &c.hit, || {
                        format!("{heuristic} paired {order:?} ray {i}")
                    });
                }
                check.finish(&format!("{heuristic} paired {order:?}"));
            }
        }
    });
}

/// The wide kernels (`glsl/trace_wide.comp`, widths 4 and 8; `glsl/trace_cwbvh.comp`, compressed
/// 8-wide, "8c") against their CPU references (`trace::wide`, `trace::cwbvh`), per ray, closest
/// and any hit, with counters and without, over the wide collapses of SAH, SIROH and optimized
/// trees (the compressed one at leaves of ≤ 3 and, split, of ≤ 8), on interior rays and rays
/// from the bounding sphere, under validation: the same primitive (or an
/// equal-t tie) and the same wide nodes visited / triangles tested where the device divides like
/// the CPU (else within `siroh validate`'s bound); the timed variant returns the counting one's
/// hits; no ray overflows the stack.
#[test]
fn wide_kernels_equal_the_wide_cpu_reference() {
    use siroh::bvh::collapse;
    use siroh::cwbvh::{compressed_config, CwBvh};
    use siroh::gpu::trace::Query;
    use siroh::gpu::wide::{DeviceWideTree, WideTracer, WideVariant};
    use siroh::trace::cwbvh::trace_cw_all;
    use siroh::trace::wide::{trace_wide_all, FlatWide, WideTrace};
    enum Tree {
        Plain(FlatWide),
        Compressed(CwBvh),
    }
    common::validated(|gpu| {
        let mut rng = Lcg(808);
        let tris = scene(&mut rng, 3000);
        let bounds = tris.iter().fold(Aabb::EMPTY, |b, t| b.union(t.bounds()));
        let rays = rays(&mut rng, 20_000, &bounds);
        let mut batch = RayBatch::new(gpu, rays.len() as u32).unwrap();
        batch.upload(gpu, &siroh::rays::to_gpu(&rays)).unwrap();
        let mut variants = Vec::new();
        for (width, compressed) in [(4, false), (8, false), (8, true)] {
            for query in [Query::Closest, Query::Any] {
                for counters in [true, false] {
                    variants.push(WideVariant {
                        width,
                        query,
                        counters,
                        compressed,
                    });
                }
            }
        }
        let tracer = WideTracer::new(gpu, &variants, 2).unwrap();
        let probe = siroh::gpu::rounding::probe_division(gpu).unwrap();
        let allowed = if probe.exact() {
            0
        } else {
            (siroh::cli::validate::COUNTER_MAX_DIFF_FRACTION * rays.len() as f64) as usize
        };
        for (heuristic, optimize) in [
            (Heuristic::Sah, false),
            (Heuristic::Siroh, false),
            (Heuristic::Siroh, true),
        ] {
            let cfg = BuildConfig {
                heuristic,
                split: SplitSearch::Sweep,
                optimize,
                ..Default::default()
            };
            let bin = build_triangles(&tris, &cfg).unwrap();
            for (width, compressed, max_leaf) in
                [(4, false, 8), (8, false, 8), (8, true, 3), (8, true, 8)]
            {
                let tree = if compressed {
                    let c = BuildConfig { max_leaf, ..cfg };
                    let wide = collapse(&bin, width, &compressed_config(&c)).unwrap();
                    let cw = CwBvh::new(&wide, &tris).unwrap();
                    cw.validate().unwrap();
                    Tree::Compressed(cw)
                } else {
                    Tree::Plain(FlatWide::new(&collapse(&bin, width, &cfg).unwrap(), &tris))
                };
                let dev = match &tree {
                    Tree::Plain(f) => DeviceWideTree::upload(gpu, "wide", f).unwrap(),
                    Tree::Compressed(c) => DeviceWideTree::upload_compressed(gpu, "cw", c).unwrap(),
                };
                let set = tracer.bind(&dev, &batch).unwrap();
                for query in [Query::Closest, Query::Any] {
                    let cpu: Vec<WideTrace> = match &tree {
                        Tree::Plain(f) => trace_wide_all(f, &rays, query == Query::Any),
                        Tree::Compressed(c) => trace_cw_all(c, &rays, query == Query::Any),
                    };
                    let cpu_hits: Vec<GpuHit> = cpu.iter().map(|r| r.result.hit).collect();
                    let what = format!(
                        "{heuristic} optimize {optimize} width {width} compressed {compressed} \
                         leaf {max_leaf} {query:?}"
                    );
                    let mut counted = None;
                    for counters in [true, false] {
                        let v = WideVariant {
                            width,
                            query,
                            counters,
                            compressed,
                        };
                        let (_, status) = tracer.trace(gpu, &set, &batch, v).unwrap();
                        assert_eq!(status.overflowed, 0, "{what}");
                        assert_eq!(status.invalid, 0, "{what}");
                        let hits = batch.hits(gpu).unwrap();
                        let a = compare(&hits, &cpu_hits, DEFAULT_REL_TOL);
                        assert_eq!(a.mismatches, 0, "{what} counters {counters}: {a:?}");
                        assert!(a.agree > rays.len() * 99 / 100, "{what}: {a:?}");
                        if counters {
                            let c = batch.counters(gpu).unwrap();
                            let differing = (0..rays.len())
                                .filter(|&i| {
                                    c[i] != [cpu[i].result.nodes_visited, cpu[i].result.tris_tested]
                                })
                                .count();
                            assert!(
                                differing <= allowed,
                                "{what}: {differing} rays' counters differ"
                            );
                            counted = Some(hits);
                        } else {
                            assert_eq!(Some(hits), counted, "{what}: timed hits differ");
                        }
                    }
                    let n = cpu_hits
                        .iter()
                        .filter(|h| h.prim_id != siroh::constants::NO_HIT)
                        .count();
                    assert!(n > rays.len() / 4, "{what}: only {n} hits");
                }
            }
        }
    });
}

/// Everything one run of the split test traced: per kernel, per ray, the hits and counters.
struct SplitRun {
    /// (what, hits, counters) of every binary and wide kernel variant.
    traced: Vec<(String, Vec<GpuHit>, Vec<[u32; 2]>)>,
    /// (what, rays) of every distribution the spawn kernel made from the primary hits.
    spawned: Vec<(String, Vec<GpuRay>)>,
}

/// Trace the room through every kernel variant on `gpu`: binary (watertight f32 and, where the
/// device has it, fp64; Möller–Trumbore; while-while, speculative, persistent; closest and any hit,
/// counting and timed), 4- and 8-wide, compressed 8-wide (closest and any, counting and timed), and
/// spawn every secondary distribution from the GPU's primary hits. `split`: the device's chunk limit
/// is small, so every tree's nodes and triangles and the scene triangles must be in several chunks.
fn split_run(gpu: &Gpu, split: bool) -> SplitRun {
    use siroh::bvh::collapse;
    use siroh::cwbvh::{compressed_config, CwBvh};
    use siroh::gpu::spawn::{SecondaryRaygen, SpawnSpec};
    use siroh::gpu::trace::{KernelChoice, PrimaryRaygen, Query};
    use siroh::gpu::wide::{DeviceWideTree, WideTracer, WideVariant};
    use siroh::rays::RayKind;
    use siroh::trace::wide::FlatWide;
    let scene = siroh::scene::load("room", None, Default::default()).unwrap();
    let tris = &scene.triangles;
    let bounds = scene.bounds();
    let mut rng = Lcg(4242);
    let rays = rays(&mut rng, 6_001, &bounds);
    let gr = siroh::rays::to_gpu(&rays);
    let mut batch = RayBatch::new(gpu, gr.len() as u32).unwrap();
    batch.upload(gpu, &gr).unwrap();
    let mut traced = Vec::new();
    let chunked = |what: String, (n, t): (u32, u32)| {
        if split {
            assert!(n >= 3 && t >= 3, "{what}: {n} node and {t} triangle chunks");
        } else {
            assert_eq!((n, t), (1, 1), "{what}");
        }
    };

    let cfg = BuildConfig::default();
    let bin = build_triangles(tris, &cfg).unwrap();
    let flat = bin.flatten(tris);
    let quantized = siroh::qbvh::quantize(&flat).unwrap();
    let tree = DeviceTree::upload_quantized(gpu, "room", &flat, Some(&quantized)).unwrap();
    chunked(
        "binary".into(),
        (tree.nodes.plan.chunks, tree.triangles.plan.chunks),
    );
    let qnodes = tree.qnodes.as_ref().unwrap();
    chunked(
        "quantized".into(),
        (qnodes.plan.chunks, tree.triangles.plan.chunks),
    );
    let mut variants = Vec::new();
    for k in [
        KernelChoice::Watertight,
        KernelChoice::MollerTrumbore,
        KernelChoice::WhileWhile,
        KernelChoice::Speculative,
        KernelChoice::Persistent,
        KernelChoice::Quantized,
        KernelChoice::QuantizedPersistent,
    ] {
        for q in [Query::Closest, Query::Any] {
            for counters in [true, false] {
                variants.push(k.variant(q, counters));
            }
        }
    }
    let mut fp64s = vec![false];
    if gpu.info().shader_float64 {
        fp64s.push(true);
    }
    for fp64 in fp64s {
        let tracer = Tracer::with_fp64(gpu, &variants, 2, fp64).unwrap();
        let set = tracer.bind(&tree, &batch).unwrap();
        for &v in &variants {
            let (_, status) = tracer.trace(gpu, &set, &batch, v).unwrap();
            assert_eq!((status.overflowed, status.invalid), (0, 0), "{v:?}");
            let counters = if v.counters {
                batch.counters(gpu).unwrap()
            } else {
                Vec::new()
            };
            let name = tracer.kernel_name(v);
            traced.push((format!("trace/{name}"), batch.hits(gpu).unwrap(), counters));
        }
    }

    let mut wide_variants = Vec::new();
    for (width, compressed) in [(4, false), (8, false), (8, true)] {
        for query in [Query::Closest, Query::Any] {
            for counters in [true, false] {
                wide_variants.push(WideVariant {
                    width,
                    query,
                    counters,
                    compressed,
                });
            }
        }
    }
    let wtracer = WideTracer::new(gpu, &wide_variants, 2).unwrap();
    for (width, compressed) in [(4, false), (8, false), (8, true)] {
        let dev = if compressed {
            let c = compressed_config(&cfg);
            let cw = CwBvh::new(&collapse(&bin, 8, &c).unwrap(), tris).unwrap();
            DeviceWideTree::upload_compressed(gpu, "cw", &cw).unwrap()
        } else {
            let wide = FlatWide::new(&collapse(&bin, width, &cfg).unwrap(), tris);
            DeviceWideTree::upload(gpu, "wide", &wide).unwrap()
        };
        chunked(
            format!("width {width} compressed {compressed}"),
            (dev.nodes.plan.chunks, dev.triangles.plan.chunks),
        );
        let set = wtracer.bind(&dev, &batch).unwrap();
        for v in wide_variants
            .iter()
            .filter(|v| v.width == width && v.compressed == compressed)
        {
            let (_, status) = wtracer.trace(gpu, &set, &batch, *v).unwrap();
            assert_eq!((status.overflowed, status.invalid), (0, 0), "{v:?}");
            let counters = if v.counters {
                batch.counters(gpu).unwrap()
            } else {
                Vec::new()
            };
            let name = wtracer.kernel_name(*v);
            traced.push((format!("wide/{name}"), batch.hits(gpu).unwrap(), counters));
        }
    }

    // Spawn: primary rays and hits on the GPU (the split binary kernel), then every distribution.
    let (w, h) = (48u32, 32u32);
    let tracer = Tracer::new(gpu, &[Variant::closest(false)], 2).unwrap();
    let raygen = PrimaryRaygen::new(gpu).unwrap();
    let mut primary = RayBatch::new(gpu, w * h).unwrap();
    let rg = raygen.bind(&primary).unwrap();
    raygen
        .generate(gpu, &rg, &mut primary, &scene.camera(2, 16), w, h)
        .unwrap();
    let set = tracer.bind(&tree, &primary).unwrap();
    tracer
        .trace(gpu, &set, &primary, Variant::closest(false))
        .unwrap();
    let k = 3;
    let spawner = SecondaryRaygen::new(gpu, tris, w * h).unwrap();
    assert_eq!(spawner.scene_triangles().is_split(), split);
    let mut out = RayBatch::new(gpu, w * h * k).unwrap();
    let sset = spawner.bind(&primary, &out).unwrap();
    let mut spawned = Vec::new();
    for kind in [
        RayKind::Shadow,
        RayKind::Diffuse,
        RayKind::Ao,
        RayKind::Interior,
        RayKind::Exterior,
    ] {
        let spec = SpawnSpec {
            kind,
            light: scene.light.position,
            seed: 77,
            ao_rays: k,
            ao_distance: siroh::rays::default_ao_distance(&bounds),
            bounds,
            count: w * h,
        };
        let n = spawner
            .generate(gpu, &sset, &primary, &mut out, &spec)
            .unwrap();
        assert!(n as usize > (w * h) as usize / 2, "{kind}: {n} rays");
        spawned.push((kind.to_string(), out.rays(gpu).unwrap()));
    }
    SplitRun { traced, spawned }
}

/// Issue 15 part 4: arrays larger than a descriptor can span are split into chunks, each its own
/// buffer and binding, and read by the `_split` kernel variants. With a test chunk limit of 8 KiB
/// (`GpuOptions::max_chunk_bytes`) the room's binary, 4-wide, 8-wide and compressed trees and its
/// scene triangles span 3–10 chunks each; every kernel variant (binary loops and tests, wide,
/// compressed, spawn) then returns, per ray and bit for bit, the hits and counters of the unsplit
/// run (and the spawn kernel the same rays), and the watertight kernels the CPU reference's.
#[test]
fn split_kernels_equal_the_unsplit_kernels_and_the_cpu() {
    let plain = common::validated(|gpu| split_run(gpu, false));
    let mut opts = common::options(false);
    opts.max_chunk_bytes = Some(8192);
    let split = common::validated_with(opts, |gpu| split_run(gpu, true));
    assert_eq!(plain.traced.len(), split.traced.len());
    for ((what, hits, counters), (what2, hits2, counters2)) in
        plain.traced.iter().zip(&split.traced)
    {
        assert_eq!(what, what2);
        let n_hits = hits
            .iter()
            .filter(|h| h.prim_id != siroh::constants::NO_HIT)
            .count();
        assert!(n_hits > hits.len() / 4, "{what}: only {n_hits} hits");
        for i in 0..hits.len() {
            let key = |h: &GpuHit| (h.prim_id, h.t.to_bits(), h.u.to_bits(), h.v.to_bits());
            assert_eq!(key(&hits[i]), key(&hits2[i]), "{what} split: ray {i}");
        }
        assert_eq!(counters, counters2, "{what} split: counters");
    }
    assert_eq!(plain.spawned.len(), 5);
    for ((what, rays), (_, rays2)) in plain.spawned.iter().zip(&split.spawned) {
        let bits = |r: &GpuRay| bytemuck::bytes_of(r).to_vec();
        assert_eq!(rays.len(), rays2.len(), "{what}");
        for i in 0..rays.len() {
            assert_eq!(
                bits(&rays[i]),
                bits(&rays2[i]),
                "spawned {what} split: ray {i}"
            );
        }
    }
    // The split watertight kernels against the CPU reference (the unsplit ones are checked
    // against it by the tests above; lavapipe divides like the CPU, so counters match exactly).
    let scene = siroh::scene::load("room", None, Default::default()).unwrap();
    let flat = build_triangles(&scene.triangles, &BuildConfig::default())
        .unwrap()
        .flatten(&scene.triangles);
    let quantized = siroh::qbvh::quantize(&flat).unwrap();
    let rays = rays(&mut Lcg(4242), 6_001, &scene.bounds());
    let exact = common::validated(|gpu| siroh::gpu::rounding::probe_division(gpu).unwrap().exact());
    let mut checked = 0;
    for (what, hits, counters) in &split.traced {
        let Some(name) = what.strip_prefix("trace/") else {
            continue;
        };
        if name.contains("mt") {
            continue;
        }
        let any = name.starts_with("any");
        let traversal = if name.contains("spec") {
            siroh::trace::Traversal::Speculative
        } else {
            siroh::trace::Traversal::Ordered
        };
        // The quantized kernels (`q` in the name) against their own reference.
        let cpu = if name.split('_').any(|p| p == "q") {
            quantized.reference(&rays, any, traversal, siroh::trace::TriTest::WatertightFp64)
        } else {
            siroh::trace::trace_all_with(&flat, &rays, any, traversal)
        };
        let mut check = common::HitCheck::new(exact);
        for (i, c) in cpu.iter().enumerate() {
            if any {
                check.any(
                    hits[i].prim_id != siroh::constants::NO_HIT,
                    c.is_hit(),
                    || format!("{what} {i}"),
                );
            } else {
                check.closest(&hits[i], &c.hit, || format!("{what} ray {i}"));
            }
            if exact && !counters.is_empty() {
                assert_eq!(
                    counters[i],
                    [c.nodes_visited, c.tris_tested],
                    "{what} ray {i}"
                );
            }
        }
        check.finish(what);
        checked += 1;
    }
    assert!(checked >= 24, "{checked} kernels checked against the CPU");
}

/// A closed UV sphere of `rings` × `segments` quads (jittered radius), centred at `c`, its
/// vertices rounded to f32 there; and rays from points inside it aimed exactly at its vertices
/// and at its edges' midpoints (where the watertight test's edge functions round to 0 and the
/// f64 fallback decides).
fn closed_sphere_and_edge_rays(rng: &mut Lcg, c: glam::DVec3, r: f64) -> (Vec<Triangle>, Vec<Ray>) {
    use glam::{DVec3, Vec3};
    let (rings, segments) = (12usize, 24usize);
    let mut vert = vec![(c + DVec3::new(0.0, r, 0.0)).as_vec3()];
    for i in 1..rings {
        let th = std::f64::consts::PI * i as f64 / rings as f64;
        for j in 0..segments {
            let ph = std::f64::consts::TAU * j as f64 / segments as f64;
            let rr = r * (1.0 + 0.05 * f64::from(rng.f()));
            let p = DVec3::new(th.sin() * ph.cos(), th.cos(), th.sin() * ph.sin()) * rr;
            vert.push((c + p).as_vec3());
        }
    }
    vert.push((c - DVec3::new(0.0, r, 0.0)).as_vec3());
    let at = |i: usize, j: usize| 1 + (i - 1) * segments + j % segments;
    let last = vert.len() - 1;
    let mut tris = Vec::new();
    for j in 0..segments {
        tris.push(Triangle::new(vert[0], vert[at(1, j + 1)], vert[at(1, j)]));
        tris.push(Triangle::new(
            vert[last],
            vert[at(rings - 1, j)],
            vert[at(rings - 1, j + 1)],
        ));
        for i in 1..rings - 1 {
            let (a, b, cc, d) = (at(i, j), at(i, j + 1), at(i + 1, j + 1), at(i + 1, j));
            tris.push(Triangle::new(vert[a], vert[b], vert[cc]));
            tris.push(Triangle::new(vert[a], vert[cc], vert[d]));
        }
    }
    let mut targets: Vec<Vec3> = vert.clone();
    for t in &tris {
        for (p, q) in [(t.v[0], t.v[1]), (t.v[1], t.v[2]), (t.v[2], t.v[0])] {
            targets.push((p + q) * 0.5);
        }
    }
    let mut rays = Vec::new();
    for o in [c.as_vec3(), (c + DVec3::splat(0.25 * r)).as_vec3()] {
        for &t in &targets {
            rays.push(Ray::new(o, t - o, 0.0, f32::INFINITY));
        }
    }
    (tris, rays)
}

/// Per ray: the GPU's hit equals the CPU reference's (closest: primitive and t to the bit; any:
/// whether it hit), and its counters too on all but `rays / 100` rays where the device does not
/// divide like the CPU (`exact`: on every ray).
fn same_hits_and_counters<'a>(
    hits: &[GpuHit],
    counters: &[[u32; 2]],
    cpu: impl Iterator<Item = &'a siroh::trace::TraceResult>,
    any: bool,
    exact: bool,
    what: &str,
) {
    let mut other_counters = 0;
    let mut check = common::HitCheck::new(exact);
    for (i, c) in cpu.enumerate() {
        if any {
            check.any(
                hits[i].prim_id != siroh::constants::NO_HIT,
                c.is_hit(),
                || format!("{what}: ray {i}"),
            );
        } else {
            check.closest(&hits[i], &c.hit, || format!("{what}: ray {i}"));
        }
        other_counters += usize::from(counters[i] != [c.nodes_visited, c.tris_tested]);
    }
    check.finish(what);
    let allowed = if exact { 0 } else { hits.len() / 100 };
    assert!(
        other_counters <= allowed,
        "{what}: {other_counters} rays with other counters"
    );
}

/// Each triangle test the kernels build — watertight without the f64 fallback (what `bench` and
/// every traversal loop time), watertight with it, and Möller–Trumbore — equals the CPU reference
/// of the same test (`trace::TriTest`) per ray: the same hit (t to the bit) and, where the device
/// divides like the CPU, the same counters, on rays aimed exactly at the shared edges and vertices
/// of closed meshes at the origin and 1.5e5 and 1e7 from it. `siroh validate --kernel
/// watertight|moller-trumbore` compared the f32 and Möller–Trumbore kernels with the f64-fallback
/// watertight reference and failed on such rays (and on every scene for Möller–Trumbore).
#[test]
fn every_triangle_test_equals_the_cpu_reference_of_that_test() {
    use siroh::cli::width::{WideTree, Width};
    use siroh::gpu::trace::{KernelChoice, Query};
    use siroh::gpu::wide::WideTracer;
    use siroh::trace::{trace_all_ref, Traversal, TriTest};
    common::validated(|gpu| {
        let exact = siroh::gpu::rounding::probe_division(gpu).unwrap().exact();
        let fp64_device = gpu.info().shader_float64;
        let kernels = [
            (KernelChoice::Watertight, false),
            (KernelChoice::MollerTrumbore, false),
            (KernelChoice::WhileWhile, false),
            (KernelChoice::WatertightFp64, true),
        ];
        let mut rng = Lcg(5);
        let (mut refs_differ, mut rays_traced) = (0, 0);
        for (c, r) in [
            (glam::DVec3::ZERO, 1.0),
            (glam::DVec3::new(1.5e5, 1e3, -2e5), 40.0),
            (glam::DVec3::splat(1e7), 400.0),
        ] {
            let (tris, rays) = closed_sphere_and_edge_rays(&mut rng, c, r);
            let flat = build_triangles(&tris, &BuildConfig::default())
                .unwrap()
                .flatten(&tris);
            let with_fp64 = trace_all_ref(
                &flat,
                &rays,
                false,
                Traversal::Ordered,
                TriTest::WatertightFp64,
            );
            let f32_only =
                trace_all_ref(&flat, &rays, false, Traversal::Ordered, TriTest::Watertight);
            refs_differ += with_fp64
                .iter()
                .zip(&f32_only)
                .filter(|(a, b)| a != b)
                .count();
            rays_traced += rays.len();
            // Closed: every ray from inside hits, under each watertight reference.
            assert!(f32_only.iter().all(|h| h.is_hit()), "a hole at {c}");
            assert!(with_fp64.iter().all(|h| h.is_hit()), "a hole at {c}");
            for (k, fp64) in kernels {
                if fp64 && !fp64_device {
                    continue;
                }
                for q in [Query::Closest, Query::Any] {
                    let any = q == Query::Any;
                    let tracer = Tracer::with_fp64(gpu, &[k.variant(q, true)], 2, fp64).unwrap();
                    let (hits, counters) =
                        gpu_trace(gpu, &tracer, &flat, &rays, k.variant(q, true));
                    let cpu = trace_all_ref(
                        &flat,
                        &rays,
                        any,
                        k.traversal().reference(),
                        k.reference_test(fp64),
                    );
                    let what = format!("{k} {q:?}, sphere at {c}");
                    same_hits_and_counters(&hits, &counters, cpu.iter(), any, exact, &what);
                }
            }
            // The wide kernels (4-wide and compressed 8-wide), built with and without the
            // fallback, against the wide references of the same test.
            let boxes: Vec<Aabb> = tris.iter().map(|t| t.bounds()).collect();
            let bin = build_triangles(&tris, &BuildConfig::default()).unwrap();
            let mut batch = RayBatch::new(gpu, rays.len() as u32).unwrap();
            batch.upload(gpu, &siroh::rays::to_gpu(&rays)).unwrap();
            for width in [Width::W4, Width::Cw8] {
                let wt = WideTree::build(
                    "sphere",
                    &bin,
                    &BuildConfig::default(),
                    &boxes,
                    &tris,
                    width,
                )
                .unwrap();
                let dev = wt.upload(gpu, "wide").unwrap();
                for fp64 in [false, true] {
                    if fp64 && !fp64_device {
                        continue;
                    }
                    let test = if fp64 {
                        TriTest::WatertightFp64
                    } else {
                        TriTest::Watertight
                    };
                    for q in [Query::Closest, Query::Any] {
                        let v = width.variant(q, true);
                        let tracer = WideTracer::with_fp64(gpu, &[v], 2, fp64).unwrap();
                        let set = tracer.bind(&dev, &batch).unwrap();
                        let (_, status) = tracer.trace(gpu, &set, &batch, v).unwrap();
                        assert_eq!((status.overflowed, status.invalid), (0, 0));
                        let (hits, counters) =
                            (batch.hits(gpu).unwrap(), batch.counters(gpu).unwrap());
                        let cpu = wt.trace_all_with(&rays, q == Query::Any, test);
                        let what = format!("{width} fp64 {fp64} {q:?}, sphere at {c}");
                        same_hits_and_counters(
                            &hits,
                            &counters,
                            cpu.iter().map(|w| &w.result),
                            q == Query::Any,
                            exact,
                            &what,
                        );
                    }
                }
            }
        }
        // The case is exercised: the two watertight references part on some of these rays.
        println!(
            "f32-only and f64-fallback references differ on {refs_differ} of {rays_traced} rays"
        );
        assert!(refs_differ > 0, "no ray where the f64 fallback decides");
    });
}

/// A traversal the device ends early is an error, never a silent result: 40,000 coincident
/// triangles (every box the same, so a ray through them visits every node and tests every
/// triangle: ~45,000 loop passes) through every binary loop and the wide kernels, closest and any
/// hit, by rays through the triangle and rays through its box beside it (clean misses). Each
/// dispatch either returns the CPU reference's hits, or fails with `TraversalCutShort` — what
/// lavapipe, which leaves an invocation's loops after 65,535 iterations in all, does here (the
/// kernels then returned misses with capped counters, and `render`, `bench` published them).
#[test]
fn a_traversal_the_device_cuts_short_is_an_error_not_a_silent_result() {
    use glam::Vec3;
    use siroh::bvh::collapse;
    use siroh::cwbvh::{compressed_config, CwBvh};
    use siroh::gpu::trace::{Loop, Query};
    use siroh::gpu::wide::{DeviceWideTree, WideTracer, WideVariant};
    use siroh::gpu::Error;
    use siroh::trace::cwbvh::trace_cw_all;
    use siroh::trace::wide::{trace_wide_all, FlatWide};
    use siroh::trace::TraceResult;
    common::validated(|gpu| {
        let t = Triangle::new(
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        );
        let tris = vec![t; 40_000];
        let cfg = BuildConfig::default();
        let bin = build_triangles(&tris, &cfg).unwrap();
        let flat = bin.flatten(&tris);
        // Through the triangle, and through its box's empty corner (x + y > 1).
        let rays: Vec<Ray> = [(0.25, 0.25), (0.9, 0.9), (0.1, 0.5), (0.7, 0.8)]
            .iter()
            .map(|&(x, y)| Ray::new(Vec3::new(x, y, -1.0), Vec3::Z, 0.0, f32::INFINITY))
            .collect();
        let mut batch = RayBatch::new(gpu, rays.len() as u32).unwrap();
        batch.upload(gpu, &siroh::rays::to_gpu(&rays)).unwrap();
        let mut outcomes = Vec::new();
        let mut check = |what: String,
                         got: siroh::gpu::Result<Vec<GpuHit>>,
                         cpu: &mut dyn Iterator<Item = GpuHit>,
                         any: bool| {
            match got {
                Ok(hits) => {
                    for (i, c) in cpu.enumerate() {
                        if any {
                            assert_eq!(
                                hits[i].prim_id == NO_HIT,
                                c.prim_id == NO_HIT,
                                "{what} {i}"
                            );
                        } else {
                            assert_eq!(
                                (hits[i].prim_id, hits[i].t.to_bits()),
                                (c.prim_id, c.t.to_bits()),
                                "{what} {i}"
                            );
                        }
                    }
                    outcomes.push(format!("{what}: complete"));
                }
                Err(Error::TraversalCutShort {
                    traversals,
                    rays: n,
                }) => {
                    assert!(traversals > 0 && n == 4, "{what}: {traversals} of {n}");
                    outcomes.push(format!("{what}: cut short ({traversals})"));
                }
                Err(e) => panic!("{what}: {e}"),
            }
        };
        use siroh::constants::NO_HIT;
        let tree = DeviceTree::upload(gpu, "coincident", &flat).unwrap();
        for traversal in [
            Loop::IfIf,
            Loop::WhileWhile,
            Loop::Speculative,
            Loop::Persistent,
        ] {
            for query in [Query::Closest, Query::Any] {
                let v = Variant {
                    query,
                    traversal,
                    ..Variant::closest(true)
                };
                let tracer = Tracer::with_fp64(gpu, &[v], 2, false).unwrap();
                let set = tracer.bind(&tree, &batch).unwrap();
                let got = tracer
                    .trace(gpu, &set, &batch, v)
                    .map(|_| batch.hits(gpu).unwrap());
                let cpu: Vec<TraceResult> = if query == Query::Any {
                    trace_any_all(&flat, &rays)
                } else {
                    trace_closest_all(&flat, &rays)
                };
                check(
                    format!("{traversal:?} {query:?}"),
                    got,
                    &mut cpu.iter().map(|r| r.hit),
                    query == Query::Any,
                );
            }
        }
        for (width, compressed) in [(4, false), (8, true)] {
            let variants: Vec<WideVariant> = [Query::Closest, Query::Any]
                .map(|query| WideVariant {
                    width,
                    query,
                    counters: true,
                    compressed,
                })
                .to_vec();
            let tracer = WideTracer::with_fp64(gpu, &variants, 2, false).unwrap();
            let (dev, cpu_closest, cpu_any) = if compressed {
                let wide = collapse(&bin, width, &compressed_config(&cfg)).unwrap();
                let cw = CwBvh::new(&wide, &tris).unwrap();
                (
                    DeviceWideTree::upload_compressed(gpu, "cw", &cw).unwrap(),
                    trace_cw_all(&cw, &rays, false),
                    trace_cw_all(&cw, &rays, true),
                )
            } else {
                let f = FlatWide::new(&collapse(&bin, width, &cfg).unwrap(), &tris);
                (
                    DeviceWideTree::upload(gpu, "wide", &f).unwrap(),
                    trace_wide_all(&f, &rays, false),
                    trace_wide_all(&f, &rays, true),
                )
            };
            let set = tracer.bind(&dev, &batch).unwrap();
            for v in variants {
                let got = tracer
                    .trace(gpu, &set, &batch, v)
                    .map(|_| batch.hits(gpu).unwrap());
                let cpu = if v.query == Query::Any {
                    &cpu_any
                } else {
                    &cpu_closest
                };
                check(
                    format!("width {width} compressed {compressed} {:?}", v.query),
                    got,
                    &mut cpu.iter().map(|r| r.result.hit),
                    v.query == Query::Any,
                );
            }
        }
        eprintln!("{}", outcomes.join("\n"));
    });
}

/// The hit comparison of every test above on a device that does not divide like the CPU
/// (`common::HitCheck`, not exercised by lavapipe, which does): t a few ULP off and equal-t ties
/// pass, a different hit counts against the allowance, too many fail; on an exact device one ULP
/// fails at once.
#[test]
fn hit_check_tolerates_division_error_only_where_the_probe_found_it() {
    use siroh::constants::NO_HIT;
    let hit = |prim_id: u32, t: f32| GpuHit {
        t,
        prim_id,
        u: 0.25,
        v: 0.5,
    };
    let ulps = |t: f32, k: u32| f32::from_bits(t.to_bits() + k);
    let mut c = common::HitCheck::new(false);
    for i in 0..2000u32 {
        let t = 1.0 + i as f32 * 0.37;
        c.closest(&hit(i, ulps(t, 3)), &hit(i, t), || format!("ray {i}"));
        c.closest(&hit(i + 1, t), &hit(i, ulps(t, 1)), || format!("tie {i}"));
        c.any(true, true, || format!("any {i}"));
    }
    // Two rays hit other triangles at another distance, or nothing: 2 of 6002 ≤ 6 allowed.
    c.closest(&hit(7, 2.0), &hit(8, 3.0), || "other".into());
    c.any(false, true, || "miss".into());
    c.finish("inexact, within the allowance");
    let r = std::panic::catch_unwind(|| {
        let mut c = common::HitCheck::new(false);
        for i in 0..100 {
            c.closest(&hit(NO_HIT, f32::INFINITY), &hit(i, 1.0), || format!("{i}"));
        }
        c.finish("inexact, every ray off");
    });
    assert!(r.is_err(), "100 of 100 rays off must fail");
    let r = std::panic::catch_unwind(|| {
        let mut c = common::HitCheck::new(true);
        c.closest(&hit(3, ulps(1.5, 1)), &hit(3, 1.5), || "one ULP".into());
    });
    assert!(r.is_err(), "an exact device must match bit for bit");
    assert!(!common::HitCheck::new(false).exact());
}
