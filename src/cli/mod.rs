//! The `siroh` command line: one module per subcommand, each with a clap `Args` struct and a `run`.
//! Every error reaches `main` as one line and a non-zero exit.

use clap::{Parser, Subcommand};

/// Result of a subcommand: errors print as one line.
pub type CliResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

/// Vulkan compute ray tracer comparing SAH and SIROH BVHs with GPU-timed evidence.
#[derive(Parser, Debug)]
#[command(name = "siroh", version, about)]
pub struct Cli {
    /// Worker threads for the CPU work: BVH builds (subtrees and large nodes in parallel; the
    /// same tree for any count), pricing, the CPU reference; 1..=1024. Default: every core.
    #[arg(long, global = true, value_name = "N")]
    pub threads: Option<usize>,
    /// The fitted metric (`--heuristic rays`, README "The fitted metric"): about how many grid
    /// cells its field has [default: 32768].
    #[arg(long, global = true, value_name = "N")]
    pub fit_cells: Option<usize>,
    /// The fitted metric's SAH prior weight β in [0, 1] [default: 0.1].
    #[arg(long, global = true, value_name = "B")]
    pub fit_prior: Option<f64>,
    /// The fitted metric's sample: camera positions along the flight [default: 8] …
    #[arg(long, global = true, value_name = "N")]
    pub fit_frames: Option<usize>,
    /// … and primary rays per position, WxH [default: 64x48].
    #[arg(long, global = true, value_name = "WxH", allow_hyphen_values = true)]
    pub fit_size: Option<String>,
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// List Vulkan devices, the one that would be used, its limits, and validation availability.
    Info(info::InfoArgs),
    /// Load a scene, build a BVH with a metric and split search, print tree statistics.
    Build(build::BuildArgs),
    /// Trace the same rays on the GPU and the CPU reference (and a subset by f64 brute force) and
    /// compare per ray; fails on any mismatch.
    Validate(validate::ValidateArgs),
    /// Write one frame's rays of a distribution to a ray file (siroh's binary format, or .npy),
    /// or convert a ray file.
    Rays(rays::RaysArgs),
    /// Render one frame of a scene's flight on the GPU to EXR (and PNG previews).
    Render(render::RenderArgs),
    /// The paper's experiment: GPU-timed flights through each scene with SAH and SIROH trees.
    Bench(bench::BenchArgs),
    /// Recompute `siroh bench`'s tables (every Δ and its interval) from its JSON file alone.
    BenchReport(bench::BenchReportArgs),
    /// Every traversal kernel (if-if, while-while, speculative, persistent, ...) timed against the
    /// default one on the same rays and trees, interleaved, with the bench's statistics.
    Kernels(kernels::KernelsArgs),
    /// Binary and wide (4-, 8-wide) trees of every heuristic timed on the same rays, interleaved:
    /// each width against the binary kernel, SIROH against SAH at each width.
    Wide(wide::WideArgs),
    /// Speed against error of every variant, and the cost model against measured costs.
    Accuracy(accuracy::AccuracyArgs),
    /// Peers side by side: obvhs, bvh and Embree 3 against our builders, traversal and kernel
    /// (builds with the `peers` feature only).
    Compare(compare::CompareArgs),
    /// One self-contained HTML page from the JSON of bench, accuracy and compare, with render
    /// previews and cost heat maps.
    Report(report::ReportArgs),
}

pub mod accuracy;
pub mod bench;
pub mod build;
pub mod common;
pub mod compare;
pub mod info;
pub mod kernels;
pub mod rays;
pub mod render;
pub mod report;
pub mod validate;
pub mod wide;
pub mod width;

/// Most worker threads `--threads` takes (each is an OS thread with its own stack: 20,000 took
/// 24 s to start and then failed).
pub const MAX_THREADS: usize = 1024;

impl Cli {
    /// The command line as siroh parses it: clap's, with every option that takes a value
    /// accepting a negative number as that value, so that `--ct -1`, `--threads -1` or
    /// `--fit-prior -0.1` reach the same range check as `--ct=-1` (clap would otherwise read `-1`
    /// as an unknown flag); the `WxH` sizes also take any value starting with `-`.
    pub fn command_line() -> clap::Command {
        fn negatives(cmd: clap::Command) -> clap::Command {
            cmd.mut_args(|a| {
                if a.get_action().takes_values() {
                    a.allow_negative_numbers(true)
                } else {
                    a
                }
            })
            .mut_subcommands(negatives)
        }
        negatives(<Cli as clap::CommandFactory>::command())
    }

    /// Parse `args` (the program name first) with [`Cli::command_line`].
    pub fn parse_args<I, T>(args: I) -> Result<Cli, clap::Error>
    where
        I: IntoIterator<Item = T>,
        T: Into<std::ffi::OsString> + Clone,
    {
        let mut m = Self::command_line().try_get_matches_from(args)?;
        <Cli as clap::FromArgMatches>::from_arg_matches_mut(&mut m)
            .map_err(|e| e.format(&mut Self::command_line()))
    }
}

/// Parse the process arguments and run the subcommand.
pub fn run(cli: Cli) -> CliResult {
    if let Some(n) = cli.threads {
        if !(1..=MAX_THREADS).contains(&n) {
            return Err(format!(
                "--threads {n}: expected 1..={MAX_THREADS} (this machine has {} cores)",
                std::thread::available_parallelism().map_or(1, |n| n.get())
            )
            .into());
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .map_err(|e| format!("--threads {n}: {e}"))?;
    }
    if cli.fit_cells.is_some()
        || cli.fit_prior.is_some()
        || cli.fit_frames.is_some()
        || cli.fit_size.is_some()
    {
        let d = crate::fit::FitConfig::default();
        let (width, height) = match &cli.fit_size {
            Some(s) => common::parse_size(s).map_err(|e| format!("--fit-size: {e}"))?,
            None => (d.width, d.height),
        };
        let cfg = crate::fit::FitConfig {
            frames: cli.fit_frames.unwrap_or(d.frames),
            width,
            height,
            field: crate::bvh::FieldConfig {
                cells: cli.fit_cells.unwrap_or(d.field.cells),
                prior: cli.fit_prior.unwrap_or(d.field.prior),
            },
            ..d
        };
        crate::fit::set_process_config(cfg)?;
    }
    match cli.command {
        Command::Info(a) => info::run(&a),
        Command::Build(a) => build::run(&a),
        Command::Validate(a) => validate::run(&a),
        Command::Rays(a) => rays::run(&a),
        Command::Render(a) => render::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::BenchReport(a) => bench::report(&a),
        Command::Kernels(a) => kernels::run(&a),
        Command::Wide(a) => wide::run(&a),
        Command::Accuracy(a) => accuracy::run(&a),
        Command::Compare(a) => compare::run(&a),
        Command::Report(a) => report::run(&a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        Cli::parse_args(std::iter::once("siroh").chain(args.iter().copied()))
    }

    /// A negative number after an option is its value, as after `=`: it reaches the option's own
    /// check (which names the flag) instead of clap's "unexpected argument '-1'"; so does a size
    /// starting with `-`. Flags are still flags.
    #[test]
    fn negative_values_reach_the_range_checks() {
        let cli = parse(&["build", "cornell", "--ct", "-1", "--ci", "-2.5e3"]).unwrap();
        let Command::Build(b) = cli.command else {
            panic!("not build")
        };
        assert_eq!((b.ct, b.ci), (Some(-1.0), Some(-2.5e3)));
        let cli = parse(&["build", "cornell", "--fit-prior", "-0.1"]).unwrap();
        assert_eq!(cli.fit_prior, Some(-0.1));
        let rays = [
            "rays", "cornell", "--rays", "primary", "--size", "-16x16", "--out", "x.bin",
        ];
        let cli = parse(&rays).unwrap();
        let Command::Rays(r) = cli.command else {
            panic!("not rays")
        };
        assert_eq!(r.size, "-16x16");
        for args in [
            &["build", "cornell", "--threads", "-1"][..],
            &["build", "cornell", "--threads=-1"][..],
        ] {
            let e = parse(args).unwrap_err().to_string();
            assert!(
                e.starts_with("error: invalid value '-1' for '--threads <N>'"),
                "{e}"
            );
        }
        let e = parse(&["build", "cornell", "--bins", "-3"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("'--bins <BINS>'"), "{e}");
        // Not a number: still an unknown argument.
        let e = parse(&["build", "cornell", "--heuristic", "-x"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("unexpected argument '-x'"), "{e}");
        assert!(parse(&["build", "cornell", "--optimize", "--no-exact"]).is_ok());
    }
}
