//! Arguments and steps shared by the GPU subcommands (render, validate, bench): scene and tree
//! options, device options, building a tree, opening the GPU, checking validation messages.

use std::path::PathBuf;

use crate::bvh::{self, BuildConfig, Heuristic, SplitSearch, TreeStats};
use crate::gpu::{Gpu, GpuOptions};
use crate::layout::FlatBvh;
use crate::rays::RayKind;
use crate::scene::{self, LoadOptions, Scene};

/// Error type of the subcommands.
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// How trees are built.
#[derive(clap::Args, Debug, Clone)]
pub struct TreeOpts {
    /// Split search: sweep (every centroid boundary) or binned.
    #[arg(long, default_value = "sweep")]
    pub split: SplitSearch,
    /// Bins per axis for --split binned.
    #[arg(long)]
    pub bins: Option<u32>,
    /// Traversal cost C_T of an inner node: 0 or in [1e-6, 1e6] (default 1).
    #[arg(long)]
    pub ct: Option<f64>,
    /// Intersection cost C_I of one triangle, in [1e-6, 1e6] (default 1).
    #[arg(long)]
    pub ci: Option<f64>,
    /// Optimize every tree after the top-down build, under the metric it was built with
    /// (treelet restructuring with leaf collapse, and reinsertion; see README "Commands"):
    /// `--optimize` (= `--optimize=full`) the cheapest trees, `--optimize=fast` most of the gain
    /// in a few times the greedy build's time.
    #[arg(long, value_name = "EFFORT", num_args = 0..=1, require_equals = true, default_missing_value = "full")]
    pub optimize: Option<bvh::Effort>,
    /// Greedy build with lookahead at this many top levels: at each node there the split of the
    /// cheapest, under the tree's metric, of the greedy subtrees of its own proxy and of SAH's
    /// and SIROH's (not for the exact metric; README "Commands").
    #[arg(long, default_value_t = 0)]
    pub lookahead: u32,
    /// Directory holding the real scenes' meshes (default: $SIROH_SCENE_DIR).
    #[arg(long)]
    pub scene_dir: Option<PathBuf>,
}

impl TreeOpts {
    /// The builder configuration for `heuristic`.
    pub fn config(&self, heuristic: Heuristic) -> Result<BuildConfig, BoxError> {
        let d = BuildConfig::default();
        let split = match (self.split, self.bins) {
            (SplitSearch::Binned { .. }, Some(bins)) => SplitSearch::Binned { bins },
            (SplitSearch::Sweep, Some(_)) => {
                return Err("--bins applies to --split binned only".into())
            }
            (s, None) => s,
        };
        let cfg = BuildConfig {
            heuristic,
            split,
            ct: self.ct.unwrap_or(d.ct),
            ci: self.ci.unwrap_or(d.ci),
            optimize: self.optimize.is_some(),
            optimize_effort: self.optimize.unwrap_or_default(),
            lookahead: self.lookahead,
            ..d
        };
        cfg.check()?;
        Ok(cfg)
    }

    /// Load `spec`.
    pub fn load(&self, spec: &str) -> Result<Scene, BoxError> {
        Ok(scene::load(
            spec,
            self.scene_dir.as_deref(),
            LoadOptions::default(),
        )?)
    }

    /// The scenes named on the command line, loaded; none named: every catalogue scene available
    /// here (under `--scene-dir`) that `default` accepts by name. All are loaded before any work, so
    /// a bad name fails first; a scene named twice, or two whose names (a mesh's file stem) would
    /// label the same rows, is an error.
    pub fn load_named_or(
        &self,
        named: &[String],
        default: impl Fn(&str) -> bool,
    ) -> Result<Vec<Scene>, BoxError> {
        let names: Vec<String> = if named.is_empty() {
            let dir = scene::scene_dir(self.scene_dir.as_deref());
            scene::catalog()
                .into_iter()
                .filter(|e| default(&e.name) && e.available(dir.as_deref()))
                .map(|e| e.name)
                .collect()
        } else {
            named.to_vec()
        };
        no_duplicates("scenes", &names)?;
        let scenes: Vec<Scene> = names
            .iter()
            .map(|n| self.load(n))
            .collect::<Result<_, _>>()?;
        // Rows, tables and plots are keyed by the scene's name (a mesh's file stem).
        for (i, s) in scenes.iter().enumerate() {
            if let Some(j) = scenes[..i].iter().position(|o| o.name == s.name) {
                return Err(format!(
                    "scenes {} and {} would both be labelled `{}` in every table; rename one",
                    names[j], names[i], s.name
                )
                .into());
            }
        }
        Ok(scenes)
    }
}

/// Device options.
#[derive(clap::Args, Debug, Clone)]
pub struct GpuOpts {
    /// Vulkan device: an index (a number is always an index) or a name substring (see `siroh info`).
    #[arg(long)]
    pub device: Option<String>,
    /// Run under the Khronos validation layer (with synchronization validation); any error or
    /// warning message makes the command fail.
    #[arg(long)]
    pub validation: bool,
    /// Also enable GPU-assisted validation (slow).
    #[arg(long)]
    pub gpu_assisted: bool,
}

impl GpuOpts {
    /// Open the device.
    pub fn open(&self) -> Result<Gpu, BoxError> {
        Ok(Gpu::new(&GpuOptions {
            validation: self.validation,
            gpu_assisted: self.gpu_assisted,
            device: self.device.clone(),
            ..Default::default()
        })?)
    }
}

/// The failure messages of a run (`failures`, see [`crate::gpu::validation::MessageLog::failures`])
/// split into those that fail it and those only printed: under the validation layer every one
/// fails; without it, a message of the loader or a driver about itself (type GENERAL, e.g. a second
/// driver manifest whose library is missing, an implicit layer that cannot load) says nothing of
/// this run's results and is only printed.
pub fn fatal_messages(
    failures: Vec<crate::gpu::validation::Message>,
    validation: bool,
) -> (
    Vec<crate::gpu::validation::Message>,
    Vec<crate::gpu::validation::Message>,
) {
    if validation {
        (failures, Vec::new())
    } else {
        failures.into_iter().partition(|m| !m.general)
    }
}

/// Fail if the validation layer reported anything (call after the work, before returning
/// success); without `--validation`, the loader's and drivers' own messages are printed instead
/// ([`fatal_messages`]).
pub fn check_validation(gpu: &Gpu) -> Result<(), BoxError> {
    let (f, printed) = fatal_messages(gpu.log().failures(), gpu.validation());
    for m in &printed {
        eprintln!("warning: a Vulkan loader or driver message (fatal only with --validation): {m}");
    }
    if f.is_empty() {
        Ok(())
    } else {
        Err(format!("{} validation message(s); first: {}", f.len(), f[0]).into())
    }
}

/// A tree built for a scene, checked, priced, and flattened.
pub struct BuiltTree {
    /// The configuration.
    pub cfg: BuildConfig,
    /// Statistics under every metric.
    pub stats: TreeStats,
    /// What the GPU and the CPU reference traverse.
    pub flat: FlatBvh,
    /// The builder's tree (what `--width` collapses).
    pub tree: bvh::Bvh,
}

/// Build `scene`'s tree with `cfg` (validated before use).
pub fn build_tree(scene: &Scene, cfg: &BuildConfig) -> Result<BuiltTree, BoxError> {
    let cfg = &crate::fit::with_field(scene, cfg)?;
    let boxes = scene.boxes();
    let tree = build_bvh(&scene.name, &boxes, cfg)?;
    tree.validate(&boxes).map_err(|e| {
        format!(
            "scene `{}`: the {} tree is invalid: {e}",
            scene.name, cfg.heuristic
        )
    })?;
    let stats = tree.stats(cfg);
    let flat = tree.flatten(&scene.triangles);
    Ok(BuiltTree {
        cfg: *cfg,
        stats,
        flat,
        tree,
    })
}

/// Read the tree file `path` (`--tree`) and check that it is a tree of the scene `name` whose
/// triangle boxes are `boxes` ([`bvh::treefile::check_for_scene`]: primitive count, `validate()`).
pub fn read_tree_file(
    name: &str,
    boxes: &[crate::geom::Aabb],
    path: &std::path::Path,
) -> Result<bvh::treefile::TreeFile, BoxError> {
    let file = bvh::treefile::read(path)?;
    bvh::treefile::check_for_scene(&file, path, name, boxes)?;
    Ok(file)
}

/// A `--tree FILE` (bench, validate, render): read and checked as a tree before any scene is
/// loaded; it takes the place of the tree siroh would build for its heuristic.
pub struct TreeArg {
    /// The file as named on the command line.
    pub path: std::path::PathBuf,
    /// What it holds.
    pub file: bvh::treefile::TreeFile,
}

/// Which tree a command traced, for its JSON (a reader can trace "passed" or a figure back to the
/// tree checked): read from a file (its path; the build settings are not recorded in it), or
/// built with these settings.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TreeUsed {
    pub heuristic: Heuristic,
    /// The tree file, when the tree was read from one (then the fields below are null).
    pub tree_file: Option<String>,
    /// "sweep" or "binned N".
    pub split: Option<String>,
    /// The optimizer's effort, when the tree was optimized.
    pub optimize: Option<crate::bvh::Effort>,
    /// Top levels built with lookahead (0: none).
    pub lookahead: Option<u32>,
}

impl TreeUsed {
    /// The tree of `cfg`, or `file`'s where it stands in for `cfg.heuristic`.
    pub fn new(cfg: &crate::bvh::BuildConfig, file: Option<&TreeArg>) -> TreeUsed {
        match file.filter(|f| f.file.heuristic == cfg.heuristic) {
            Some(f) => TreeUsed {
                heuristic: cfg.heuristic,
                tree_file: Some(f.path.display().to_string()),
                split: None,
                optimize: None,
                lookahead: None,
            },
            None => TreeUsed {
                heuristic: cfg.heuristic,
                tree_file: None,
                split: Some(crate::accuracy::speed_error::split_label(cfg.split)),
                optimize: cfg.optimize.then_some(cfg.optimize_effort),
                lookahead: Some(cfg.lookahead),
            },
        }
    }
}

impl TreeArg {
    /// Read `path`, if given.
    pub fn read(path: Option<&std::path::Path>) -> Result<Option<TreeArg>, BoxError> {
        path.map(|p| {
            Ok(TreeArg {
                path: p.to_path_buf(),
                file: bvh::treefile::read(p)?,
            })
        })
        .transpose()
    }

    /// `heuristics`, with the file's heuristic appended when it is not among them.
    pub fn add_heuristic(this: Option<&TreeArg>, mut heuristics: Vec<Heuristic>) -> Vec<Heuristic> {
        if let Some(t) = this {
            if !heuristics.contains(&t.file.heuristic) {
                heuristics.push(t.file.heuristic);
            }
        }
        heuristics
    }

    /// The line that says which tree the file replaces.
    pub fn describe(&self) -> String {
        format!(
            "tree from {}: {} nodes over {} primitives, in place of the {} tree",
            self.path.display(),
            self.file.bvh.nodes.len(),
            self.file.bvh.prim_order.len(),
            self.file.heuristic
        )
    }

    /// The file's tree as a [`BuiltTree`] of `scene`, after [`bvh::treefile::check_for_scene`];
    /// costs from `base`, its `build_ms` 0.
    pub fn built(&self, scene: &Scene, base: &BuildConfig) -> Result<BuiltTree, BoxError> {
        let boxes = scene.boxes();
        bvh::treefile::check_for_scene(&self.file, &self.path, &scene.name, &boxes)?;
        let cfg = BuildConfig {
            heuristic: self.file.heuristic,
            ..*base
        };
        Ok(BuiltTree {
            cfg,
            stats: self.file.bvh.stats(&cfg),
            flat: self.file.bvh.flatten(&scene.triangles),
            tree: self.file.bvh.clone(),
        })
    }
}

/// The tree of `cfg.heuristic` for `scene`: the `--tree` file's when it stands in for that
/// heuristic, else built by [`build_tree`].
pub fn tree_or_file(
    scene: &Scene,
    cfg: &BuildConfig,
    file: Option<&TreeArg>,
) -> Result<BuiltTree, BoxError> {
    match file {
        Some(t) if t.file.heuristic == cfg.heuristic => t.built(scene, cfg),
        _ => build_tree(scene, cfg),
    }
}

/// [`bvh::build`], and when `cfg.optimize` is set a progress bar on stderr over the optimizer's
/// passes and one line per pass with the tree's cost under its metric.
pub fn build_bvh(
    scene: &str,
    boxes: &[crate::geom::Aabb],
    cfg: &BuildConfig,
) -> Result<bvh::Bvh, BoxError> {
    if !cfg.optimize {
        return Ok(bvh::build(boxes, cfg)?);
    }
    let max = bvh::OptimizeConfig::default().max_passes;
    let bar = indicatif::ProgressBar::new(u64::from(max)).with_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:20}] pass {pos}/{len} {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(format!("optimizing {scene}"));
    let mut prev: Option<(bvh::Heuristic, f64)> = None;
    let tree = bvh::build_with_progress(boxes, cfg, &mut |r| {
        let gain = match prev {
            Some((h, c)) if h == r.heuristic && r.pass > 1 => {
                format!(" ({:+.3} %)", 100.0 * (r.cost - c) / c)
            }
            _ => String::new(),
        };
        prev = Some((r.heuristic, r.cost));
        bar.set_position(u64::from(r.pass));
        bar.set_message(format!("{} cost {:.4}", r.heuristic, r.cost));
        bar.suspend(|| {
            eprintln!(
                "optimize {scene} {} from the greedy {} tree: pass {}: cost {:.6}{gain}, {}/{} treelets rewritten, {}/{} nodes reinserted, {:.0} ms ({:.0} treelets)",
                r.heuristic, r.start, r.pass, r.cost, r.rewritten, r.treelets, r.moved, r.tried, r.ms, r.treelet_ms
            )
        });
    })?;
    bar.finish_and_clear();
    if let Some(first) = tree.optimize.first() {
        eprintln!(
            "optimize {scene} {}: kept the tree from the greedy {} tree, in {} stage(s), {:.0} ms in all:",
            cfg.heuristic,
            first.start.map_or("?", |h| h.name()),
            tree.optimize.len(),
            tree.build_ms
        );
    }
    for (i, rep) in tree.optimize.iter().enumerate() {
        let last = rep.passes.last().map_or(rep.initial_cost, |p| p.cost);
        eprintln!(
            "  stage {}: under {}: cost {:.6} -> {:.6} ({:+.3} %) in {} passes, {:.0} ms",
            i + 1,
            rep.heuristic.map_or("?", |h| h.name()),
            rep.initial_cost,
            last,
            100.0 * (last - rep.initial_cost) / rep.initial_cost,
            rep.passes.len(),
            rep.ms
        );
    }
    Ok(tree)
}

/// `path` made absolute (against the current directory) with `.` and `..` removed lexically, its
/// longest existing ancestor resolved through symbolic links: two spellings of one file compare
/// equal.
fn normalized(path: &std::path::Path) -> std::path::PathBuf {
    use std::path::{Component, PathBuf};
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().unwrap_or_default().join(path)
    };
    let mut clean = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                clean.pop();
            }
            other => clean.push(other),
        }
    }
    let mut existing = clean.clone();
    let mut rest = Vec::new();
    while !existing.exists() {
        match existing.file_name() {
            Some(n) => rest.push(n.to_os_string()),
            None => break,
        }
        existing.pop();
    }
    let mut out = std::fs::canonicalize(&existing).unwrap_or(existing);
    for n in rest.iter().rev() {
        out.push(n);
    }
    out
}

/// Whether a file can be created in directory `dir` (which exists): a probe file made and removed.
fn probe_dir(dir: &std::path::Path) -> std::io::Result<()> {
    let probe = dir.join(format!(".siroh-write-check-{}", std::process::id()));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)?;
    std::fs::remove_file(&probe)
}

/// Whether `path` (which need not exist) can be made: its nearest existing ancestor is a
/// directory that takes a new file.
fn creatable(flag: &str, path: &std::path::Path) -> Result<(), BoxError> {
    let mut anc = normalized(path);
    anc.pop();
    while !anc.exists() && anc.pop() {}
    if !anc.is_dir() {
        return Err(format!(
            "{flag} {}: {} is not a directory",
            path.display(),
            anc.display()
        )
        .into());
    }
    probe_dir(&anc).map_err(|e| {
        format!(
            "{flag} {}: cannot write in {}: {e}",
            path.display(),
            anc.display()
        )
        .into()
    })
}

/// An image output whose name must end in `.EXT` (any case): `--out x.png` for an EXR would give
/// a file every viewer opens as the wrong format.
pub fn check_extension(
    flag: &str,
    path: Option<&std::path::Path>,
    ext: &str,
) -> Result<(), BoxError> {
    let Some(path) = path else { return Ok(()) };
    let ok = path
        .extension()
        .is_some_and(|e| e.to_string_lossy().eq_ignore_ascii_case(ext));
    if ok {
        Ok(())
    } else {
        Err(format!(
            "{flag} {}: the file is written as {}; give it a name ending in .{ext}",
            path.display(),
            ext.to_ascii_uppercase()
        )
        .into())
    }
}

/// Check every output of a command before its work starts, so that a long run is not lost to an
/// output it cannot write at the end: `files` (flag, path) must be creatable files — not a
/// directory, in a directory that exists or can be created (it is, here) and takes a new file —
/// and name different files (through symbolic links); a device or a pipe is accepted as it is
/// (written in place, `crate::outfile`); `dirs` (flag, path) must be directories or creatable as
/// one. One error line naming the flag and the path.
pub fn check_outputs(
    files: &[(&str, Option<&std::path::Path>)],
    dirs: &[(&str, Option<&std::path::Path>)],
) -> Result<(), BoxError> {
    let mut seen: Vec<(&str, std::path::PathBuf)> = Vec::new();
    for &(flag, path) in files {
        let Some(path) = path else { continue };
        let shown = path.display();
        if path.as_os_str().is_empty() {
            return Err(format!("{flag}: an empty path").into());
        }
        if path.is_dir() {
            return Err(format!("{flag} {shown}: is a directory, not a file").into());
        }
        if path.file_name().is_none() {
            return Err(format!("{flag} {shown}: not a file name").into());
        }
        // A device or a pipe (`/dev/null`, `/dev/stdout`, a named pipe) is written in place
        // (`crate::outfile`); opening a pipe here would wait for its reader.
        if crate::outfile::is_special(path) {
            continue;
        }
        // The file a symbolic link names is the one replaced, in its own folder.
        let target = crate::outfile::resolved(path).map_err(|e| format!("{flag} {shown}: {e}"))?;
        creatable(flag, &target)?;
        // Its directory made now (every writer then finds it).
        if let Some(parent) = target.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .map_err(|e| format!("{flag} {shown}: {}: {e}", parent.display()))?;
        }
        if target.exists() {
            std::fs::OpenOptions::new()
                .append(true)
                .open(&target)
                .map_err(|e| format!("{flag} {shown}: {e}"))?;
        }
        let norm = normalized(&target);
        if let Some((other, _)) = seen.iter().find(|(_, p)| *p == norm) {
            return Err(format!(
                "{other} and {flag} name the same file {shown}: one would overwrite the other"
            )
            .into());
        }
        seen.push((flag, norm));
    }
    for &(flag, dir) in dirs {
        let Some(dir) = dir else { continue };
        let shown = dir.display();
        if dir.exists() {
            if !dir.is_dir() {
                return Err(format!("{flag} {shown}: exists and is not a directory").into());
            }
            probe_dir(dir).map_err(|e| format!("{flag} {shown}: cannot write in it: {e}"))?;
        } else {
            creatable(flag, dir)?;
        }
    }
    Ok(())
}

/// An error naming the first item of `flag`'s list given twice (it would be built, traced and
/// timed twice, and its rows repeated).
pub fn no_duplicates<T: PartialEq + std::fmt::Display>(
    flag: &str,
    items: &[T],
) -> Result<(), BoxError> {
    for (i, x) in items.iter().enumerate() {
        if items[..i].contains(x) {
            return Err(format!("{flag}: {x} is named twice").into());
        }
    }
    Ok(())
}

/// Write `text` to the output `path` ([`crate::outfile`]: never a partial file there, folders
/// made, links written through); errors name the path.
pub fn write_file(path: &std::path::Path, text: &str) -> Result<(), BoxError> {
    crate::outfile::write_bytes(path, text.as_bytes())
        .map_err(|e| format!("{}: {e}", path.display()).into())
}

/// Check `--frame K --frames N`: N > 0 and K < N.
pub fn check_frame(frame: usize, frames: usize) -> Result<(), BoxError> {
    if frames == 0 || frame >= frames {
        return Err(format!("--frame {frame} must be below --frames {frames} (> 0)").into());
    }
    Ok(())
}

/// Parse `WxH`.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("--size {s:?}: expected WIDTHxHEIGHT, e.g. 512x512, each 1..=8192");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    );
    if w == 0 || h == 0 || w > 8192 || h > 8192 {
        return Err(bad());
    }
    Ok((w, h))
}

/// Most AO rays per hit (`--ao-rays`).
pub const MAX_AO_RAYS: u32 = 64;

/// Most AO rays in one frame (2^27: 4 GiB of rays).
pub const MAX_AO_FRAME_RAYS: u64 = 1 << 27;

/// `--ao-rays`: 1..=[`MAX_AO_RAYS`].
pub fn parse_ao_rays(s: &str) -> Result<u32, String> {
    let bad = || format!("--ao-rays {s:?}: expected a whole number 1..={MAX_AO_RAYS}");
    let k: u32 = s.trim().parse().map_err(|_| bad())?;
    if !(1..=MAX_AO_RAYS).contains(&k) {
        return Err(bad());
    }
    Ok(k)
}

/// Refuses a frame whose AO rays (one set per pixel at most) would pass [`MAX_AO_FRAME_RAYS`].
pub fn check_ao_frame(width: u32, height: u32, ao_rays: u32) -> Result<(), String> {
    let n = u64::from(width) * u64::from(height) * u64::from(ao_rays);
    if n > MAX_AO_FRAME_RAYS {
        return Err(format!(
            "--size {width}x{height} with --ao-rays {ao_rays}: up to {n} AO rays a frame, more than {MAX_AO_FRAME_RAYS}; lower either"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Without the validation layer the loader's and drivers' own (GENERAL) messages are printed,
    /// not fatal; validation messages and the runtime's own (allocator leaks) fail either way; with
    /// the layer every message fails.
    #[test]
    fn loader_messages_fail_a_run_only_under_validation() {
        use crate::gpu::validation::Message;
        let m = |id: &str, general: bool| Message {
            severity: "warning",
            id: id.into(),
            text: String::new(),
            general,
        };
        let all = || {
            vec![
                m("Loader Message", true),
                m("VUID-x", false),
                m("siroh-allocator-leak", false),
            ]
        };
        let (fatal, printed) = fatal_messages(all(), false);
        assert_eq!(
            fatal.iter().map(|x| x.id.as_str()).collect::<Vec<_>>(),
            ["VUID-x", "siroh-allocator-leak"]
        );
        assert_eq!(printed.len(), 1);
        assert_eq!(printed[0].id, "Loader Message");
        let (fatal, printed) = fatal_messages(all(), true);
        assert_eq!((fatal.len(), printed.len()), (3, 0));
    }

    #[test]
    fn ao_rays_are_bounded() {
        assert_eq!(parse_ao_rays("4"), Ok(4));
        assert_eq!(parse_ao_rays("64"), Ok(64));
        for bad in ["0", "65", "4294967295", "-1", "nan", ""] {
            let e = parse_ao_rays(bad).unwrap_err();
            assert!(e.contains("--ao-rays") && e.contains("1..=64"), "{e}");
        }
        assert!(check_ao_frame(1024, 1024, 64).is_ok());
        let e = check_ao_frame(8192, 8192, 4).unwrap_err();
        assert!(e.contains("8192x8192") && e.contains("--ao-rays 4"), "{e}");
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("siroh-atomic-{}", std::process::id()));
        let p = dir.join("sub").join("out.json");
        write_file(&p, "one").unwrap();
        write_file(&p, "two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("out.json")]);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn sizes() {
        assert_eq!(parse_size("512x256"), Ok((512, 256)));
        assert_eq!(parse_size("64X64"), Ok((64, 64)));
        for bad in ["", "512", "0x5", "5x0", "axb", "9000x10", "-1x3"] {
            assert!(parse_size(bad).is_err(), "{bad}");
        }
    }
}

/// The options of the paired timing subcommands (`siroh kernels`, `siroh wide`): the rays, trees,
/// frames and rounds of one run, and where its rows go.
#[derive(clap::Args, Debug, Clone)]
pub struct PairedOpts {
    /// Distributions.
    #[arg(long, default_value = "primary,shadow,diffuse,interior")]
    pub rays: String,
    /// Trees (comma-separated heuristics); the first is the baseline where trees are compared.
    #[arg(long, default_value = "sah,siroh")]
    pub heuristic: String,
    /// Frames of the flight (each a paired unit).
    #[arg(long, default_value_t = 8)]
    pub frames: usize,
    /// Timed rounds per frame (dispatch orders rotate between rounds).
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// Image size of a frame.
    #[arg(long, allow_hyphen_values = true, default_value = "256x256")]
    pub size: String,
    /// Seed of the dispatch orders and the bootstrap (the ray sets are the bench's defaults).
    #[arg(long, default_value_t = crate::frame::DEFAULT_SEED)]
    pub seed: u32,
    /// Write the rows (with every interval's GPU ns) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the table as Markdown.
    #[arg(long)]
    pub md: Option<PathBuf>,
}

/// What [`PairedOpts::parse`] gives: the distributions, the heuristics, the frame size.
pub type PairedRun = (Vec<RayKind>, Vec<Heuristic>, (u32, u32));

impl PairedOpts {
    /// Writes `--json` (when given): the device, the run's frames, rounds, size and seed, and
    /// `rows` (every interval's GPU ns in them).
    pub fn write_json<R: serde::Serialize>(
        &self,
        device: &crate::gpu::DeviceInfo,
        rows: &[R],
    ) -> Result<(), BoxError> {
        let Some(path) = &self.json else {
            return Ok(());
        };
        #[derive(serde::Serialize)]
        struct Report<'a, R> {
            device: &'a crate::gpu::DeviceInfo,
            frames: usize,
            rounds: usize,
            size: &'a str,
            seed: u32,
            rows: &'a [R],
        }
        let text = serde_json::to_string_pretty(&Report {
            device,
            frames: self.frames,
            rounds: self.rounds,
            size: &self.size,
            seed: self.seed,
            rows,
        })?;
        crate::cli::common::write_file(path, &(text + "\n"))?;
        Ok(())
    }

    /// The warning for a run whose Δ intervals cannot be 95 % intervals: fewer than
    /// [`crate::stats::MIN_INTERVAL_UNITS`] frames, or one frame of fewer rounds (its rounds are
    /// then the resampled units). Such Δs get no faster/slower verdict.
    pub fn few_units_warning(&self) -> Option<String> {
        let need = crate::stats::MIN_INTERVAL_UNITS;
        if (2..need).contains(&self.frames) {
            Some(format!(
                "warning: --frames {}: too few frames for a 95 % interval (≥ {need} needed): no Δ gets a faster/slower verdict",
                self.frames
            ))
        } else if self.frames == 1 && self.rounds < need {
            Some(format!(
                "warning: --frames 1 --rounds {}: the intervals of one frame resample its rounds, too few for a 95 % interval (≥ {need} needed): no Δ gets a faster/slower verdict",
                self.rounds
            ))
        } else {
            None
        }
    }

    /// The distributions, the heuristics and the frame size, checked (frames and rounds ≥ 1).
    pub fn parse(&self) -> Result<PairedRun, BoxError> {
        let kinds = RayKind::parse_list(&self.rays)?;
        let heuristics: Vec<Heuristic> = self
            .heuristic
            .split(',')
            .map(|h| h.trim().parse())
            .collect::<Result<_, _>>()?;
        no_duplicates("--heuristic", &heuristics)?;
        no_duplicates("--rays", &kinds)?;
        let size = parse_size(&self.size)?;
        if self.frames == 0 || self.rounds == 0 {
            return Err("--frames and --rounds must be at least 1".into());
        }
        Ok((kinds, heuristics, size))
    }
}

/// One frame of a paired run's flight: its spec, its primary rays and their closest hits in the
/// reference tree (which seed every spawned distribution).
pub struct FlightFrame {
    /// Which frame.
    pub spec: crate::frame::FrameSpec,
    /// Its primary rays.
    pub primary: Vec<crate::geom::Ray>,
    /// Their closest hits in the reference tree (CPU reference).
    pub hits: Vec<crate::layout::GpuHit>,
    /// The scene's box (what interior and exterior rays are drawn in).
    pub bounds: crate::geom::Aabb,
}

impl PairedOpts {
    /// The `--frames` frames of `scene`'s flight at `size`, primaries traced in `reference`.
    pub fn flight(&self, scene: &Scene, reference: &FlatBvh, size: (u32, u32)) -> Vec<FlightFrame> {
        let bounds = scene.bounds();
        (0..self.frames)
            .map(|f| {
                let spec = crate::frame::FrameSpec {
                    frame: f,
                    frames: self.frames,
                    width: size.0,
                    height: size.1,
                };
                let primary = crate::frame::primary(scene, &spec);
                let hits = crate::trace::trace_closest_all(reference, &primary)
                    .iter()
                    .map(|r| r.hit)
                    .collect();
                FlightFrame {
                    spec,
                    primary,
                    hits,
                    bounds,
                }
            })
            .collect()
    }
}

impl FlightFrame {
    /// This frame's rays of `kind` uploaded into a new batch with their count, or `None` when the
    /// frame spawns none.
    pub fn batch(
        &self,
        gpu: &Gpu,
        scene: &Scene,
        kind: RayKind,
    ) -> Result<Option<(crate::gpu::trace::RayBatch, usize)>, BoxError> {
        let fr = crate::frame::generate(
            kind,
            scene,
            &self.bounds,
            &self.spec,
            &self.primary,
            &self.hits,
            crate::frame::DEFAULT_AO_RAYS,
        );
        if fr.rays.is_empty() {
            return Ok(None);
        }
        let mut batch = crate::gpu::trace::RayBatch::new(gpu, fr.rays.len() as u32)?;
        batch.upload(gpu, &crate::rays::to_gpu(&fr.rays))?;
        Ok(Some((batch, fr.rays.len())))
    }
}

/// `flat` on the device for the binary kernel `kernel`, with its quantized nodes where the kernel
/// reads them ([`crate::gpu::trace::DeviceTree::upload_for`]); `what` names the tree in an error.
pub fn upload_binary(
    gpu: &Gpu,
    kernel: crate::gpu::trace::KernelChoice,
    name: &str,
    flat: &FlatBvh,
    what: &str,
) -> Result<
    (
        crate::gpu::trace::DeviceTree,
        Option<crate::qbvh::QuantizedBvh>,
    ),
    BoxError,
> {
    crate::gpu::trace::DeviceTree::upload_for(gpu, kernel, name, flat)
        .map_err(|e| format!("{what}: {e}").into())
}
