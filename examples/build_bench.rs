//! Build-time and CPU-traversal benchmark of the BVH builders, on one thread and on all.
//!
//!     SIROH_SCENE_DIR=../shared/scenes cargo run --release --example build_bench -- \
//!         [--repeat N] [--rays N] [--threads N] [--no-exact] [--exact-sweep] [--bins-table] [SCENE ...]
//!
//! The five fast variants (SAH and SIROH, binned and sweep, and binned exact where it matters —
//! `exact-n` in the tables, issue 15 part 3) are built on a one-thread pool and on a pool of
//! `--threads` threads (default: every core), interleaved; the speed-up, the SIROH/SAH and the
//! exact-where-needed/SIROH time ratios are printed as paired geometric means with 95 % bootstrap intervals, and a tree
//! that differs between the two pools is an error (the builder is deterministic).
//! SCENE is a folder name under `$SIROH_SCENE_DIR` (default: sibenik sponza conference). Variants
//! are run interleaved, `--repeat` times each after one warm-up; medians with min and max are
//! printed next to every tree's cost under all three metrics. Builds with every plane priced
//! exactly (`exact` in the tables: `--exact-everywhere`) run once (they are slow), and not with
//! `--no-exact`; sweep + exact (where it matters, `exact-n`, and everywhere) only with
//! `--exact-sweep`. Traversal: random interior rays (origins
//! uniform in the scene box, directions uniform), closest hit, on all cores and on one thread.
//! `--bins-table` prints, instead, bin count against build time and tree cost (SAH and SIROH).
//! `--check-filter` checks, instead, that binned SIROH through its f32 filter builds the tree the
//! all-f64 search builds (`siroh::bvh::build_unfiltered`), bit for bit, at 4, 8, 32 and 256 bins.
//! `--one METRIC:SPLIT` (for example `sah:binned`, `siroh:sweep`) builds that variant once (on one
//! thread, or on `--threads N` when given) and
//! prints its time and costs, nothing else: the mode to run under
//! `valgrind --tool=callgrind --toggle-collect='siroh::bvh::build::build*'` for instruction counts.
//! With `--repeat N` as well it then builds N more times and prints their median, min and max (the
//! first build is the warm-up).
//! `--optimize-speed` times, instead, the fast optimizer (`--optimize=fast`, issue 16 part 4) on
//! one thread: binned SAH and SIROH greedy builds and their fast-optimized trees, interleaved
//! `--repeat` times; each time over the binned SAH build's (the target: ≤ 5×) as a paired
//! ratio with its 95 % interval, and every tree's cost; with `--full` also one full-effort
//! optimization of each (`--optimize`), for the share of its gain the fast one reaches.

#[path = "../tests/bvh_support/obj.rs"]
mod obj;

use std::time::Instant;

use siroh::bvh::{build, BuildConfig, Bvh, Heuristic, SplitSearch};
use siroh::geom::{Aabb, Ray};
use siroh::trace::{trace_closest, trace_closest_all};

struct Args {
    repeat: usize,
    rays: usize,
    exact: bool,
    exact_sweep: bool,
    bins_table: bool,
    check_filter: bool,
    optimize_speed: bool,
    full: bool,
    one: Option<String>,
    /// Threads of the "all threads" pool (default: every core).
    threads: Option<usize>,
    /// Timed builds after the first with `--one` (`--repeat` given there; 0 = the one build).
    one_repeat: usize,
    scenes: Vec<String>,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        repeat: 5,
        rays: 1_000_000,
        exact: true,
        exact_sweep: false,
        bins_table: false,
        check_filter: false,
        optimize_speed: false,
        full: false,
        one: None,
        threads: None,
        one_repeat: 0,
        scenes: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(s) = it.next() {
        match s.as_str() {
            "--threads" => {
                let v = it.next().ok_or("--threads needs a value")?;
                let n: usize = v
                    .parse()
                    .map_err(|_| format!("--threads: bad number {v:?}"))?;
                if n == 0 {
                    return Err("--threads must be at least 1".into());
                }
                a.threads = Some(n);
            }
            "--repeat" | "--rays" => {
                let v = it.next().ok_or(format!("{s} needs a value"))?;
                let n: usize = v.parse().map_err(|_| format!("{s}: bad number {v:?}"))?;
                if s == "--repeat" {
                    a.repeat = n.max(1);
                    a.one_repeat = n;
                } else {
                    a.rays = n;
                }
            }
            "--no-exact" => a.exact = false,
            "--exact-sweep" => a.exact_sweep = true,
            "--bins-table" => a.bins_table = true,
            "--check-filter" => a.check_filter = true,
            "--optimize-speed" => a.optimize_speed = true,
            "--full" => a.full = true,
            "--one" => a.one = Some(it.next().ok_or("--one needs METRIC:SPLIT")?),
            _ if s.starts_with("--") => return Err(format!("unknown option {s}")),
            _ => a.scenes.push(s),
        }
    }
    if a.scenes.is_empty() {
        a.scenes = ["sibenik", "sponza", "conference"]
            .map(String::from)
            .to_vec();
    }
    Ok(a)
}

fn stats_ms(v: &mut [f64]) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0], v[v.len() - 1])
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    // One thread, and all threads (`--threads`), for the builds timed against each other; one
    // thread for the rest.
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build();
    let Ok(one) = one else {
        eprintln!("error: cannot create a one-thread pool");
        std::process::exit(1);
    };
    let threads = args.threads.unwrap_or_else(rayon::current_num_threads);
    let Ok(all) = rayon::ThreadPoolBuilder::new().num_threads(threads).build() else {
        eprintln!("error: cannot create a pool of {threads} threads");
        std::process::exit(1);
    };
    println!("threads available: {}", rayon::current_num_threads());
    for scene in &args.scenes {
        if let Err(e) = run_scene(scene, &args, &one, &all) {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}

/// A variant's name in the tables: the metric, `exact-n` for the exact metric where it matters
/// (not `exact_everywhere`).
fn label(c: &BuildConfig) -> &'static str {
    match (c.heuristic, c.split) {
        (Heuristic::Exact, _) if !c.exact_everywhere => "exact-n",
        (h, _) => h.name(),
    }
}

fn cfg(h: Heuristic, split: SplitSearch) -> BuildConfig {
    BuildConfig {
        heuristic: h,
        split,
        ..BuildConfig::default()
    }
}

fn run_scene(
    scene: &str,
    args: &Args,
    one: &rayon::ThreadPool,
    all: &rayon::ThreadPool,
) -> Result<(), String> {
    let path = obj::scene_path(scene)?;
    let tris = obj::load_obj(&path)?;
    // Zero-area triangles are kept (the builder handles them); the scene module will drop them.
    let boxes: Vec<Aabb> = tris.iter().map(|t| t.bounds()).collect();
    println!(
        "\n== {scene}: {} triangles ({})",
        tris.len(),
        path.display()
    );
    if args.bins_table {
        return bins_table(&boxes, args, one);
    }
    if args.check_filter {
        return check_filter(&boxes, one);
    }
    if args.optimize_speed {
        return optimize_speed(&boxes, args, one);
    }
    if let Some(v) = &args.one {
        return build_one(
            &boxes,
            v,
            args.one_repeat,
            if args.threads.is_some() { all } else { one },
        );
    }
    let binned = SplitSearch::Binned { bins: 32 };
    let fast = [
        cfg(Heuristic::Sah, binned),
        cfg(Heuristic::Siroh, binned),
        cfg(Heuristic::Sah, SplitSearch::Sweep),
        cfg(Heuristic::Siroh, SplitSearch::Sweep),
        // The exact metric where it matters (binned, issue 15 part 3).
        cfg(Heuristic::Exact, binned),
    ];
    // Every variant on one thread and on all, interleaved: per repeat, each variant once on each
    // pool, the pools' order alternating between repeats and the variants' order reversed on
    // every other repeat.
    let mut times = vec![Vec::new(); fast.len()];
    let mut times_all = vec![Vec::new(); fast.len()];
    let mut trees: Vec<Option<Bvh>> = vec![None; fast.len()];
    let err = |e: siroh::bvh::BvhError| format!("{scene}: {e}");
    let timed = |pool: &rayon::ThreadPool, c: &BuildConfig| {
        pool.install(|| {
            let t = Instant::now();
            build(&boxes, c).map(|b| (b, t.elapsed().as_secs_f64() * 1e3))
        })
    };
    // Warm-up.
    timed(one, &fast[0]).map_err(err)?;
    timed(all, &fast[0]).map_err(err)?;
    for r in 0..args.repeat {
        for j in 0..fast.len() {
            let k = if r % 2 == 0 { j } else { fast.len() - 1 - j };
            let pools: [(&rayon::ThreadPool, bool); 2] = if (r + j) % 2 == 0 {
                [(one, false), (all, true)]
            } else {
                [(all, true), (one, false)]
            };
            for (pool, is_all) in pools {
                let (b, ms) = timed(pool, &fast[k]).map_err(err)?;
                if is_all {
                    if let Some(t) = &trees[k] {
                        if t.nodes != b.nodes || t.prim_order != b.prim_order {
                            return Err(format!(
                                "{scene}: {} {}: the tree on {} threads differs from one thread's",
                                fast[k].heuristic.name(),
                                fast[k].split.name(),
                                all.current_num_threads()
                            ));
                        }
                    }
                    times_all[k].push(ms);
                } else {
                    times[k].push(ms);
                    trees[k] = Some(b);
                }
            }
        }
    }
    // Paired ratios with the bench's bootstrap interval (one "frame", the repeats as rounds).
    let ratio = |num: &[f64], den: &[f64]| {
        let lr: Vec<f64> = num.iter().zip(den).map(|(a, b)| (a / b).ln()).collect();
        siroh::stats::paired_delta(&[lr], 4000, 1)
    };
    let ratio_cell = |d: Option<siroh::stats::Delta>| match d {
        Some(d) => format!(
            "{:.3} [{:.3}, {:.3}]",
            d.log_ratio.exp(),
            d.log_lo.exp(),
            d.log_hi.exp()
        ),
        None => "-".into(),
    };
    println!(
        "threads: one against all ({}), {} interleaved repeats; speed-up = one-thread time / all-threads time, median of per-repeat ratios' geometric mean with 95 % CI",
        all.current_num_threads(),
        args.repeat
    );
    for (k, c) in fast.iter().enumerate() {
        let (mut a, mut b) = (times[k].clone(), times_all[k].clone());
        let s = ratio(&times[k], &times_all[k]);
        println!(
            "  {:<7} {:<7} one thread {:>8.1} ms, all threads {:>8.1} ms, speed-up {}",
            label(c),
            c.split.name(),
            stats_ms(&mut a).0,
            stats_ms(&mut b).0,
            ratio_cell(s)
        );
    }
    println!(
        "  SIROH/SAH time ratio (paired, same split search): binned one thread {}, all threads {}; sweep one thread {}, all threads {}",
        ratio_cell(ratio(&times[1], &times[0])),
        ratio_cell(ratio(&times_all[1], &times_all[0])),
        ratio_cell(ratio(&times[3], &times[2])),
        ratio_cell(ratio(&times_all[3], &times_all[2])),
    );
    println!(
        "  exact-where-needed/SIROH time ratio (paired, binned): one thread {}, all threads {}",
        ratio_cell(ratio(&times[4], &times[1])),
        ratio_cell(ratio(&times_all[4], &times_all[1])),
    );
    let mut rows: Vec<(BuildConfig, (f64, f64, f64), Bvh)> = Vec::new();
    for ((c, mut t), b) in fast.iter().zip(times).zip(trees) {
        let b = b.ok_or("no tree")?;
        rows.push((*c, stats_ms(&mut t), b));
    }
    let mut slow = Vec::new();
    if args.exact {
        slow.push(BuildConfig {
            exact_everywhere: true,
            ..cfg(Heuristic::Exact, binned)
        });
    }
    if args.exact_sweep {
        slow.push(cfg(Heuristic::Exact, SplitSearch::Sweep));
        slow.push(BuildConfig {
            exact_everywhere: true,
            ..cfg(Heuristic::Exact, SplitSearch::Sweep)
        });
    }
    for c in slow {
        let b = one.install(|| {
            let t = Instant::now();
            build(&boxes, &c).map(|b| (b, t.elapsed().as_secs_f64() * 1e3))
        });
        let (b, ms) = b.map_err(err)?;
        rows.push((c, (ms, ms, ms), b));
    }
    println!(
        "{:<7} {:<7} {:>10} {:>10} {:>10} {:>8} {:>8} {:>7} {:>5} {:>10} {:>10} {:>10}",
        "metric",
        "split",
        "build_ms",
        "min",
        "max",
        "Mtris/s",
        "nodes",
        "leaves",
        "depth",
        "sah_cost",
        "siroh_cost",
        "exact_cost"
    );
    let def = BuildConfig::default();
    for (c, (med, lo, hi), b) in &rows {
        let st = b.stats(&def);
        println!(
            "{:<7} {:<7} {:>10.1} {:>10.1} {:>10.1} {:>8.2} {:>8} {:>7} {:>5} {:>10.4} {:>10.4} {:>10.4}",
            label(c),
            c.split.name(),
            med,
            lo,
            hi,
            tris.len() as f64 / med / 1e3,
            st.nodes,
            st.leaves,
            st.max_depth,
            st.sah_cost,
            st.siroh_cost,
            st.exact_cost
        );
    }
    // Cost of one visit-probability evaluation, over the SAH tree's node boxes (one thread); the
    // exact metric over an evenly strided sample of at most 20,000 of them (every depth), with and
    // without its small-node expansion.
    let node_boxes: Vec<Aabb> = rows[0].2.nodes.iter().map(|n| n.bounds).collect();
    let stride = node_boxes.len().div_ceil(20_000).max(1);
    let sample: Vec<Aabb> = node_boxes.iter().step_by(stride).copied().collect();
    let mut line = String::from("metric evaluation, ns per call over the SAH tree's nodes:");
    let scene_box = siroh::bvh::Box3::from(&rows[0].2.scene);
    let unexpanded =
        |b: &Aabb| siroh::bvh::p_exact_unexpanded(&siroh::bvh::Box3::from(b), &scene_box);
    let mut time = |name: &str, boxes: &[Aabb], p: &dyn Fn(&Aabb) -> f64| {
        let t = Instant::now();
        let mut acc = 0.0;
        for b in boxes {
            acc += p(std::hint::black_box(b));
        }
        std::hint::black_box(acc);
        line += &format!(
            " {name} {:.1}",
            t.elapsed().as_secs_f64() * 1e9 / boxes.len() as f64
        );
    };
    for h in Heuristic::ALL {
        let metric = siroh::bvh::Metric::new(h, &rows[0].2.scene);
        let boxes = if h == Heuristic::Exact {
            &sample
        } else {
            &node_boxes
        };
        time(h.name(), boxes, &|b| metric.visit_probability(b));
    }
    time("exact-unexpanded", &sample, &unexpanded);
    println!("{line}");
    let m = |k: usize| rows[k].1 .0;
    println!(
        "ratios: SIROH/SAH binned {:.3}, SIROH/SAH sweep {:.3}, sweep/binned SAH {:.2}, sweep/binned SIROH {:.2}",
        m(1) / m(0),
        m(3) / m(2),
        m(2) / m(0),
        m(3) / m(1)
    );
    if args.rays > 0 {
        let b = rows[0].2.scene;
        let mut s = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let rays: Vec<Ray> = (0..args.rays)
            .map(|_| {
                let o = b.min + (b.max - b.min) * glam::Vec3::new(next(), next(), next());
                let z = 2.0 * next() - 1.0;
                let phi = std::f32::consts::TAU * next();
                let r = (1.0 - z * z).max(0.0).sqrt();
                Ray::new(
                    o,
                    glam::Vec3::new(r * phi.cos(), r * phi.sin(), z),
                    0.0,
                    f32::INFINITY,
                )
            })
            .collect();
        println!(
            "CPU traversal, {} random interior rays, closest hit:",
            rays.len()
        );
        for (c, _, bvh) in rows.iter().take(2) {
            let flat = bvh.flatten(&tris);
            trace_closest_all(&flat, &rays[..rays.len().min(10_000)]);
            let mut all = Vec::new();
            let mut res = Vec::new();
            for _ in 0..3 {
                let t = Instant::now();
                res = trace_closest_all(&flat, &rays);
                all.push(t.elapsed().as_secs_f64());
            }
            let (med, _, _) = stats_ms(&mut all);
            let n1 = rays.len().min(200_000);
            let t = Instant::now();
            let mut hits1 = 0usize;
            for r in &rays[..n1] {
                hits1 += trace_closest(&flat, r).is_hit() as usize;
            }
            let one_s = t.elapsed().as_secs_f64();
            let nodes: u64 = res.iter().map(|r| r.nodes_visited as u64).sum();
            let tested: u64 = res.iter().map(|r| r.tris_tested as u64).sum();
            let hits = res.iter().filter(|r| r.is_hit()).count();
            println!(
                "  {:<6} {:<7} {:>7.2} Mrays/s all threads, {:>6.2} Mrays/s one thread, {:>6.1} nodes/ray, {:>6.1} tris/ray, hit rate {:.3} ({hits1} of {n1} on one thread)",
                c.heuristic.name(),
                c.split.name(),
                rays.len() as f64 / med / 1e6,
                n1 as f64 / one_s / 1e6,
                nodes as f64 / rays.len() as f64,
                tested as f64 / rays.len() as f64,
                hits as f64 / rays.len() as f64
            );
        }
    }
    Ok(())
}

/// `--check-filter`: binned SIROH with and without its f32 filter, compared bit for bit.
fn check_filter(boxes: &[Aabb], pool: &rayon::ThreadPool) -> Result<(), String> {
    let bits = |t: &Bvh| {
        let mut v: Vec<u32> = Vec::with_capacity(t.nodes.len() * 9 + t.prim_order.len());
        for n in &t.nodes {
            v.extend(n.bounds.min.to_array().map(f32::to_bits));
            v.extend(n.bounds.max.to_array().map(f32::to_bits));
            match n.kind {
                siroh::bvh::NodeKind::Leaf { first, count } => v.extend([0, first, count]),
                siroh::bvh::NodeKind::Inner { left, right } => v.extend([1, left, right]),
            }
        }
        v.extend(&t.prim_order);
        v
    };
    for bins in [4, 8, 32, 256] {
        let c = cfg(Heuristic::Siroh, SplitSearch::Binned { bins });
        let (fast, exact) = pool.install(|| {
            let t = Instant::now();
            let fast = build(boxes, &c).map(|b| (b, t.elapsed().as_secs_f64() * 1e3));
            let t = Instant::now();
            let exact = siroh::bvh::build_unfiltered(boxes, &c)
                .map(|b| (b, t.elapsed().as_secs_f64() * 1e3));
            (fast, exact)
        });
        let ((fast, fast_ms), (exact, exact_ms)) = (
            fast.map_err(|e| e.to_string())?,
            exact.map_err(|e| e.to_string())?,
        );
        let same = bits(&fast) == bits(&exact);
        println!(
            "  siroh binned {bins:>3} bins: filtered {fast_ms:.1} ms, f64 {exact_ms:.1} ms, {} nodes: {}",
            fast.nodes.len(),
            if same { "the same tree, bit for bit" } else { "TREES DIFFER" }
        );
        if !same {
            return Err(format!(
                "{bins} bins: the filtered tree differs from the f64 one"
            ));
        }
    }
    Ok(())
}

/// Bin count against build time (median of `--repeat`, one thread) and tree cost.
fn bins_table(boxes: &[Aabb], args: &Args, one: &rayon::ThreadPool) -> Result<(), String> {
    let def = BuildConfig::default();
    println!(
        "{:<7} {:<12} {:>10} {:>10} {:>10}",
        "metric", "split", "build_ms", "sah_cost", "siroh_cost"
    );
    let splits = [4, 8, 16, 32, 64, 128, 256]
        .map(|bins| SplitSearch::Binned { bins })
        .into_iter()
        .chain([SplitSearch::Sweep]);
    for split in splits {
        for h in [Heuristic::Sah, Heuristic::Siroh] {
            let c = cfg(h, split);
            let mut ms = Vec::new();
            let mut tree = None;
            for _ in 0..args.repeat {
                let b = one
                    .install(|| build(boxes, &c))
                    .map_err(|e| e.to_string())?;
                ms.push(b.build_ms);
                tree = Some(b);
            }
            let b = tree.ok_or("no tree")?;
            let name = match split {
                SplitSearch::Binned { bins } => format!("binned {bins}"),
                SplitSearch::Sweep => "sweep".to_string(),
            };
            println!(
                "{:<7} {:<12} {:>10.1} {:>10.4} {:>10.4}",
                h.name(),
                name,
                stats_ms(&mut ms).0,
                b.cost(Heuristic::Sah, &def),
                b.cost(Heuristic::Siroh, &def)
            );
        }
    }
    Ok(())
}

/// `--one METRIC:SPLIT`: one build of one variant, its time and costs.
fn build_one(
    boxes: &[Aabb],
    variant: &str,
    repeat: usize,
    one: &rayon::ThreadPool,
) -> Result<(), String> {
    let (m, s) = variant
        .split_once(':')
        .ok_or(format!("--one {variant:?}: expected METRIC:SPLIT"))?;
    let h = Heuristic::ALL
        .into_iter()
        .find(|h| h.name() == m)
        .ok_or(format!("--one: unknown metric {m:?}"))?;
    let split = match s {
        "binned" => SplitSearch::Binned { bins: 32 },
        "sweep" => SplitSearch::Sweep,
        _ => return Err(format!("--one: unknown split {s:?} (binned or sweep)")),
    };
    let c = cfg(h, split);
    let b = one
        .install(|| build(boxes, &c))
        .map_err(|e| e.to_string())?;
    if repeat > 0 {
        // The first build above is the warm-up.
        let mut t = Vec::with_capacity(repeat);
        for _ in 0..repeat {
            let b = one
                .install(|| build(boxes, &c))
                .map_err(|e| e.to_string())?;
            t.push(b.build_ms);
        }
        let (med, min, max) = stats_ms(&mut t);
        println!(
            "{} {}: build ms median {med:.1} min {min:.1} max {max:.1} of {repeat}",
            h.name(),
            s
        );
    }
    let def = BuildConfig::default();
    println!(
        "{} {}: {:.1} ms, {} nodes, sah_cost {:.4}, siroh_cost {:.4}",
        h.name(),
        s,
        b.build_ms,
        b.nodes.len(),
        b.cost(Heuristic::Sah, &def),
        b.cost(Heuristic::Siroh, &def)
    );
    Ok(())
}

/// `--optimize-speed`: the fast optimizer's time against the binned SAH build (see the module
/// docs).
fn optimize_speed(boxes: &[Aabb], args: &Args, one: &rayon::ThreadPool) -> Result<(), String> {
    use siroh::bvh::Effort;
    let binned = SplitSearch::Binned { bins: 32 };
    let opt = |h: Heuristic, effort: Effort| BuildConfig {
        optimize: true,
        optimize_effort: effort,
        ..cfg(h, binned)
    };
    let variants = [
        ("sah binned", cfg(Heuristic::Sah, binned)),
        ("siroh binned", cfg(Heuristic::Siroh, binned)),
        ("sah fast-optimized", opt(Heuristic::Sah, Effort::Fast)),
        ("siroh fast-optimized", opt(Heuristic::Siroh, Effort::Fast)),
    ];
    let timed = |c: &BuildConfig| {
        one.install(|| {
            let t = Instant::now();
            build(boxes, c).map(|b| (b, t.elapsed().as_secs_f64() * 1e3))
        })
    };
    let err = |e: siroh::bvh::BvhError| e.to_string();
    timed(&variants[0].1).map_err(err)?;
    let mut times = vec![Vec::new(); variants.len()];
    let mut costs = vec![0.0; variants.len()];
    for r in 0..args.repeat {
        for j in 0..variants.len() {
            let k = if r % 2 == 0 {
                j
            } else {
                variants.len() - 1 - j
            };
            let (b, ms) = timed(&variants[k].1).map_err(err)?;
            times[k].push(ms);
            costs[k] = b.cost(variants[k].1.heuristic, &variants[k].1);
        }
    }
    let ratio = |num: &[f64], den: &[f64]| {
        let lr: Vec<f64> = num.iter().zip(den).map(|(a, b)| (a / b).ln()).collect();
        siroh::stats::paired_delta(&[lr], 4000, 1).map_or("-".to_string(), |d| {
            format!(
                "{:.2} [{:.2}, {:.2}]",
                d.log_ratio.exp(),
                d.log_lo.exp(),
                d.log_hi.exp()
            )
        })
    };
    println!(
        "one thread, {} interleaved repeats; time / binned SAH build time: paired geometric mean with 95 % CI",
        args.repeat
    );
    for (k, (name, c)) in variants.iter().enumerate() {
        let (med, lo, hi) = stats_ms(&mut times[k].clone());
        println!(
            "  {name:<21} {med:>9.1} ms ({lo:.1}–{hi:.1}), / sah binned {}, {} cost {:.4}",
            ratio(&times[k], &times[0]),
            c.heuristic.name(),
            costs[k]
        );
    }
    for h in [0usize, 1] {
        let (greedy, fast) = (costs[h], costs[h + 2]);
        let name = variants[h].1.heuristic.name();
        if args.full {
            let (b, ms) = timed(&opt(variants[h].1.heuristic, Effort::Full)).map_err(err)?;
            let full = b.cost(variants[h].1.heuristic, &variants[h].1);
            println!(
                "  {name}: greedy {greedy:.4}, fast {fast:.4} ({:+.3} %), full {full:.4} ({:+.3} %, one build: {ms:.0} ms); the fast one reaches {:.1} % of the full one's gain",
                (fast / greedy - 1.0) * 100.0,
                (full / greedy - 1.0) * 100.0,
                (greedy - fast) / (greedy - full) * 100.0
            );
        } else {
            println!(
                "  {name}: greedy {greedy:.4}, fast {fast:.4} ({:+.3} %)",
                (fast / greedy - 1.0) * 100.0
            );
        }
    }
    Ok(())
}
