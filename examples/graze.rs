//! The slab-padding stress case on the CPU reference (issue 6): for each placement of the grazed
//! flat boxes and each padding, the false misses by box culling (rays that the f64 brute force and
//! the box-free f32 watertight test both hit and the traversal misses), broken down by what the ray
//! was aimed at (flat quad or thin-slab face, edge or corner) and by grazing angle. The GPU side of
//! the same study is in `siroh accuracy`; the GPU kernel and this reference agree per ray there.
//!
//!     cargo run --release --example graze -- [RAYS]      (default 65536 per placement)

use siroh::accuracy::graze::{self, Aim, FalseMisses, References};
use siroh::bvh::{build_triangles, BuildConfig};
use siroh::constants::NO_HIT;
use siroh::trace::TriTest;

/// A named subset of the rays, by what they were aimed at.
type Group = (&'static str, fn(&Aim) -> bool);

fn main() {
    let n: usize = match std::env::args().nth(1).map(|a| a.parse()) {
        None => 1 << 16,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            eprintln!("graze: RAYS must be a positive integer");
            std::process::exit(2);
        }
    };
    let groups: [Group; 8] = [
        ("all", |_| true),
        ("flat quads", |a| a.flat_box),
        ("thin-slab faces", |a| !a.flat_box),
        ("corners", |a| a.corner),
        ("θ < 1e-3", |a| a.theta < 1e-3),
        ("1e-3 ≤ θ < 1e-1", |a| (1e-3..1e-1).contains(&a.theta)),
        ("θ ≥ 1e-1", |a| a.theta >= 1e-1),
        ("nudge 0 ulps", |a| a.nudge == 0),
    ];
    println!("{n} rays per placement (seeds as in `siroh accuracy`). Cells: false misses by box culling / rays the f64 brute force hits in the group.\n");
    let pads = graze::paddings();
    print!("| placement | padding |");
    for (g, _) in &groups {
        print!(" {g} |");
    }
    println!();
    println!("|---|---|{}", "---|".repeat(groups.len()));
    for (k, (name, center, size)) in graze::placements().into_iter().enumerate() {
        let case = graze::graze_case(&name, center, size, n, 2000 + k as u32);
        let tree = match build_triangles(&case.triangles, &BuildConfig::default()) {
            Ok(b) => b.flatten(&case.triangles),
            Err(e) => {
                eprintln!("graze: {e}");
                std::process::exit(1);
            }
        };
        let refs = References::new(&tree, &case.rays, TriTest::Watertight);
        for (label, _, factor) in &pads {
            let hit: Vec<bool> = case
                .rays
                .iter()
                .map(|r| graze::reach(&tree, r, *factor, TriTest::Watertight).prim_id != NO_HIT)
                .collect();
            print!("| {name} | {label} |");
            for (_, keep) in &groups {
                let idx: Vec<usize> = (0..case.rays.len())
                    .filter(|&i| keep(&case.aims[i]))
                    .collect();
                let sub = References {
                    f64_hit: idx.iter().map(|&i| refs.f64_hit[i]).collect(),
                    f32_hit: idx.iter().map(|&i| refs.f32_hit[i]).collect(),
                };
                let h: Vec<bool> = idx.iter().map(|&i| hit[i]).collect();
                let f = FalseMisses::count(&h, &sub);
                print!(" {} / {} |", f.vs_f64_culled, f.f64_hits);
            }
            println!();
        }
    }
}
