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
                // interior: origin in the box, any direction
                Ray::new(
                    b.min + (b.max - b.min) * rng.v(),
                    rng.dir(),
                    0.0,
                    f32::INFINITY,
                )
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
    let tree = DeviceTree::upload(gpu, "tree", flat).unwrap();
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

/// Every traversal loop (`--kernel` while-while, speculative, persistent) against its CPU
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
            for k in kernels {
                for q in [Query::Closest, Query::Any] {
                    let any = q == Query::Any;
                    let what = format!("{heuristic} {k} {q:?}");
                    let cpu = trace_all_with(&flat, &rays, any, k.traversal().reference());
                    let (hits, counters) =
                        gpu_trace(gpu, &tracer, &flat, &rays, k.variant(q, true));
                    let (timed, _) = gpu_trace(gpu, &tracer, &flat, &rays, k.variant(q, false));
                    let mut differing = 0;
                    for (i, c) in cpu.iter().enumerate() {
                        for (h, label) in [(&hits[i], "counting"), (&timed[i], "timed")] {
                            if any {
                                assert_eq!(
                                    h.prim_id == siroh::constants::NO_HIT,
                                    !c.is_hit(),
                                    "{what} {label} ray {i}"
                                );
                            } else {
                                assert_eq!(
                                    (h.prim_id, h.t.to_bits()),
                                    (c.hit.prim_id, c.hit.t.to_bits()),
                                    "{what} {label} ray {i}"
                                );
                            }
                        }
                        differing += usize::from(counters[i] != [c.nodes_visited, c.tris_tested]);
                    }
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
                for (i, c) in cpu.iter().enumerate() {
                    assert_eq!(
                        (hits[i].prim_id, hits[i].t.to_bits()),
                        (c.hit.prim_id, c.hit.t.to_bits()),
                        "{heuristic} paired {order:?} ray {i}"
                    );
                }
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
