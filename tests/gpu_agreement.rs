//! GPU kernels against the CPU reference over trees from every metric and split search, per ray:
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
            for split in [SplitSearch::Sweep, SplitSearch::Binned { bins: 16 }] {
                let cfg = BuildConfig {
                    heuristic,
                    split,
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
                    let what = format!("{heuristic} {split} {variant:?}");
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
