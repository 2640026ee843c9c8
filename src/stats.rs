//! Paired timing statistics (issue 13): the difference between two kernels' or trees' GPU times as
//! the per-frame time ratio averaged in log space, with a 95 % confidence interval from a bootstrap
//! that resamples frames (and rounds within a frame when there is one frame; the two-stage scheme
//! is available and measured, see [`Resample`]), and the seeded position-balanced orders the timed
//! dispatches are recorded in. Pure Rust, no GPU: the bench, the
//! report recomputed from a JSON file and the unit tests share it.
//!
//! Why log ratios: a tree that is x % faster on every frame gives the same Δ on a 2 ms frame and on a
//! 200 ms one, and ln(a/b) = −ln(b/a), so Δ(A vs B) = −Δ(B vs A) exactly. Why pairs: both dispatches
//! of a frame run in one command buffer back to back, so the slow drifts of a shared, loaded machine
//! (other processes, clocks, caches) hit both alike and cancel in the ratio.

/// A small seeded generator (SplitMix64, Steele, Lea & Flood 2014): the bootstrap and the dispatch
/// orders are reproducible from the seed in the JSON.
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n` > 0; the modulo bias is below 2^-32 for the sizes used here).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller), for synthetic samples in tests.
    pub fn normal(&mut self) -> f64 {
        let u = self.unit().max(f64::MIN_POSITIVE);
        let v = self.unit();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Bootstrap resamples behind every interval (with 16 frames the expanded percentiles are ~1.4 %
/// from each end, ~55 resamples: stable to a few per cent of the interval's width).
pub const BOOTSTRAP_RESAMPLES: usize = 4000;

/// Standard normal CDF (Abramowitz & Stegun 7.1.26 for erf, |error| < 1.5e-7).
pub fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

/// The 97.5 % quantile of Student's t with `df` degrees of freedom (Cornish–Fisher expansion
/// around the normal's 1.959964; within 0.3 % of the exact value for df ≥ 3, exact in the limit).
pub fn t975(df: usize) -> f64 {
    let z: f64 = 1.959_964;
    match df {
        0 => f64::INFINITY,
        1 => 12.706_205,
        2 => 4.302_653,
        3 => 3.182_446,
        4 => 2.776_445,
        _ => {
            let d = df as f64;
            z + (z.powi(3) + z) / (4.0 * d)
                + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * d * d)
                + (3.0 * z.powi(7) + 19.0 * z.powi(5) + 17.0 * z.powi(3) - 15.0 * z)
                    / (384.0 * d * d * d)
        }
    }
}

/// The lower tail probability of the expanded percentile interval for `n` resampled units
/// (Hesterberg 2015, "What teachers should know about the bootstrap", §4.3): the plain percentile
/// interval is too narrow for small n (its variance is (n−1)/n of the true one, and it uses normal
/// rather than t quantiles), so the percentiles are taken at Φ(−√(n/(n−1)) · t_{0.975, n−1})
/// instead of 2.5 %: 1.39 % for 16 frames, 2.2 % for 100. n < 2: 2.5 %.
pub fn expanded_tail(n: usize) -> f64 {
    if n < 2 {
        return 0.025;
    }
    let nf = n as f64;
    normal_cdf(-(nf / (nf - 1.0)).sqrt() * t975(n - 1))
}

/// The fewest resampled units (frames; with one frame, its rounds) for which [`paired_delta`]'s
/// interval is taken as a 95 % interval and a difference may be called. With n units a resample
/// mean equals the smallest unit mean with probability n^−n, and the expanded percentiles
/// ([`expanded_tail`]) are at 0 % for 2 units, 7e-6 % for 3, 0.012 % for 4 and 0.095 % for 5:
/// below the first one or two atoms of the bootstrap distribution (4^−4 = 0.39 %; at 5, 5^−5 +
/// 5·5^−5 = 0.19 %), so the "interval" is the range of the unit means, which with no difference
/// excludes 0 with probability 2·0.5ⁿ (50 % for 2 units, 12.5 % for 4). From 6 on the percentile
/// (0.25 %) lies well inside the distribution (6^−6 + 6·6^−6 = 0.015 %), and 2·0.5ⁿ < 5 % first
/// there. On synthetic A/A samples (one round of n normal frames, 4000 resamples, 6000 trials:
/// `tests::few_units_coverage_probe`) the interval excluded 0 in 50 %, 24 %, 12 %, 7.9 % of
/// trials for 2 to 5 frames, 6.6 % and 6.8 % for 6 and 7, 5.5–5.8 % from 8 to 12.
pub const MIN_INTERVAL_UNITS: usize = 6;

/// A paired difference: `log_ratio` = mean over frames of the mean over rounds of
/// ln(time_tree / time_baseline), with its 95 % bootstrap interval in the same units.
///
/// In JSON, the bounds of a single paired sample (which has no interval) are `null`, read back as
/// NaN; files that hold numbers there read as before.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize)]
pub struct Delta {
    /// Mean log time ratio (negative: the tree is faster than the baseline).
    pub log_ratio: f64,
    /// 2.5th percentile of the bootstrap distribution of `log_ratio`.
    #[serde(deserialize_with = "crate::measures::nan_as_null::deserialize")]
    pub log_lo: f64,
    /// 97.5th percentile.
    #[serde(deserialize_with = "crate::measures::nan_as_null::deserialize")]
    pub log_hi: f64,
    /// Frames that contributed.
    pub frames: usize,
    /// Paired samples (frames × rounds) that contributed.
    pub samples: usize,
}

impl serde::Serialize for Delta {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        // A single paired sample has no interval: its bounds are written as null.
        let bound = |x: f64| (self.has_interval() && x.is_finite()).then_some(x);
        let mut st = s.serialize_struct("Delta", 5)?;
        st.serialize_field("log_ratio", &self.log_ratio)?;
        st.serialize_field("log_lo", &bound(self.log_lo))?;
        st.serialize_field("log_hi", &bound(self.log_hi))?;
        st.serialize_field("frames", &self.frames)?;
        st.serialize_field("samples", &self.samples)?;
        st.end()
    }
}

impl Delta {
    /// Δ FPS in per cent: exp(−log_ratio) − 1 (the geometric-mean speed-up).
    pub fn fps_pct(&self) -> f64 {
        100.0 * ((-self.log_ratio).exp() - 1.0)
    }

    /// The bootstrap interval of Δ FPS in per cent, (low, high), as computed (zero width at the
    /// point for a single paired sample; see [`Delta::ci_pct`]).
    pub fn fps_ci_pct(&self) -> (f64, f64) {
        (
            100.0 * ((-self.log_hi).exp() - 1.0),
            100.0 * ((-self.log_lo).exp() - 1.0),
        )
    }

    /// The interval of Δ FPS in per cent, `None` for a single paired sample (no measured noise:
    /// no interval, not a zero-width one).
    pub fn ci_pct(&self) -> Option<(f64, f64)> {
        self.has_interval().then(|| self.fps_ci_pct())
    }

    /// Half the width of the Δ FPS interval, in per cent (what `--target-ci` is compared with).
    pub fn half_width_pct(&self) -> f64 {
        let (lo, hi) = self.fps_ci_pct();
        0.5 * (hi - lo)
    }

    /// Whether there is an interval at all: two or more paired samples.
    pub fn has_interval(&self) -> bool {
        self.samples >= 2
    }

    /// The resampled units behind the interval: the frames, or with one frame its rounds.
    pub fn units(&self) -> usize {
        if self.frames >= 2 {
            self.frames
        } else {
            self.samples
        }
    }

    /// Whether the interval is a 95 % interval: at least [`MIN_INTERVAL_UNITS`] units.
    pub fn valid_interval(&self) -> bool {
        self.has_interval() && self.units() >= MIN_INTERVAL_UNITS
    }

    /// Whether the interval excludes 0 (a resolved difference). A single paired sample has no
    /// interval to speak of (its resampled copies all agree), and fewer than
    /// [`MIN_INTERVAL_UNITS`] units give the range of their means, not a 95 % interval: never
    /// resolved.
    pub fn resolved(&self) -> bool {
        self.valid_interval() && (self.log_lo > 0.0 || self.log_hi < 0.0)
    }

    /// The verdict where there is no 95 % interval: "one paired sample: noise not measured", or
    /// "too few frames for a 95 % interval (n = 3; ≥ 6 needed)" (with one frame: "too few rounds
    /// of one frame …").
    fn no_interval(&self) -> Option<String> {
        if !self.has_interval() {
            Some("one paired sample: noise not measured".to_string())
        } else if !self.valid_interval() {
            Some(format!(
                "too few {} for a 95 % interval (n = {}; ≥ {MIN_INTERVAL_UNITS} needed)",
                if self.frames >= 2 {
                    "frames"
                } else {
                    "rounds of one frame"
                },
                self.units()
            ))
        } else {
            None
        }
    }

    /// "faster (+x % FPS, 95 % CI a … b)", "slower (…)", "no difference resolved (±x %)", or
    /// where there is no 95 % interval, why ("one paired sample: noise not measured", "too few
    /// frames for a 95 % interval (n = 3; ≥ 6 needed)").
    pub fn verdict(&self) -> String {
        let (lo, hi) = self.fps_ci_pct();
        if let Some(v) = self.no_interval() {
            v
        } else if !self.resolved() {
            format!("no difference resolved (±{:.2} %)", self.half_width_pct())
        } else if self.log_hi < 0.0 {
            format!("faster ({:+.2} … {:+.2} %)", lo, hi)
        } else {
            format!("slower ({:+.2} … {:+.2} %)", lo, hi)
        }
    }

    /// [`Delta::verdict`] for a table that shows the interval beside it: "faster", "slower",
    /// "no difference resolved (±x %)", or why there is no 95 % interval.
    pub fn short_verdict(&self) -> String {
        if let Some(v) = self.no_interval() {
            v
        } else if !self.resolved() {
            format!("no difference resolved (±{:.2} %)", self.half_width_pct())
        } else if self.log_hi < 0.0 {
            "faster".into()
        } else {
            "slower".into()
        }
    }

    /// "+1.23 % [+0.80, +1.66]": Δ FPS with its interval, for tables; "+1.23 % [–]" for a
    /// single paired sample, which has no interval.
    pub fn cell(&self) -> String {
        match self.ci_pct() {
            Some((lo, hi)) => format!("{:+.2} % [{:+.2}, {:+.2}]", self.fps_pct(), lo, hi),
            None => format!("{:+.2} % [–]", self.fps_pct()),
        }
    }
}

/// How [`paired_delta`] resamples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resample {
    /// Frames with replacement, each drawn frame contributing the mean of all its rounds (the
    /// cluster bootstrap; Davison & Hinkley 1997, §3.8, strategy 1). What the bench uses: its
    /// intervals cover at about the nominal rate.
    Frames,
    /// Frames with replacement, then rounds with replacement within each drawn frame (the
    /// two-stage bootstrap). It counts the timing noise twice (once in the spread of the frame
    /// means, once more in the resampled rounds), so its intervals are too wide by up to √2:
    /// measured on synthetic A/A samples of 16 frames × 4 rounds, 0.65 % false calls against the
    /// nominal 5 % (`tests::coverage_probe`). Kept for comparison.
    FramesAndRounds,
}

/// The paired difference of `log_ratios[frame][round]` (ln of tree time over baseline time, one per
/// frame and round; rounds may differ in number between frames, non-finite values are dropped):
/// the mean over frames of the mean over rounds, with a 95 % interval from `resamples` bootstrap
/// resamples seeded by `seed`, drawing as many frames as there are, with replacement, and — for
/// [`Resample::FramesAndRounds`], or when there is a single frame — as many rounds within each
/// drawn frame, with replacement. Resampling frames makes the interval cover both the variation
/// between frames of the flight (a tree faster on some views and slower on others) and the timing
/// noise, which is in each frame's mean. The interval is the expanded percentile interval
/// ([`expanded_tail`], n = the frames; with one frame, its rounds), so that 16 frames of one round
/// still cover at about the nominal rate. `None` when no frame has a finite sample.
pub fn paired_delta(log_ratios: &[Vec<f64>], resamples: usize, seed: u64) -> Option<Delta> {
    paired_delta_with(log_ratios, resamples, seed, Resample::Frames)
}

/// [`paired_delta`] with an explicit resampling scheme.
pub fn paired_delta_with(
    log_ratios: &[Vec<f64>],
    resamples: usize,
    seed: u64,
    scheme: Resample,
) -> Option<Delta> {
    let frames: Vec<Vec<f64>> = log_ratios
        .iter()
        .map(|f| f.iter().copied().filter(|x| x.is_finite()).collect())
        .filter(|f: &Vec<f64>| !f.is_empty())
        .collect();
    if frames.is_empty() {
        return None;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let frame_means: Vec<f64> = frames.iter().map(|f| mean(f)).collect();
    let point = mean(&frame_means);
    let mut rng = SplitMix64(seed ^ 0xB007_5724_D00D_F00D);
    let nf = frames.len();
    let within = nf == 1 || scheme == Resample::FramesAndRounds;
    let mut stats: Vec<f64> = (0..resamples.max(1))
        .map(|_| {
            let mut sum = 0.0;
            for _ in 0..nf {
                let i = rng.below(nf);
                if within {
                    let f = &frames[i];
                    let n = f.len();
                    let mut s = 0.0;
                    for _ in 0..n {
                        s += f[rng.below(n)];
                    }
                    sum += s / n as f64;
                } else {
                    sum += frame_means[i];
                }
            }
            sum / nf as f64
        })
        .collect();
    stats.sort_by(f64::total_cmp);
    let units = if nf >= 2 { nf } else { frames[0].len() };
    let tail = expanded_tail(units);
    Some(Delta {
        log_ratio: point,
        log_lo: percentile(&stats, tail),
        log_hi: percentile(&stats, 1.0 - tail),
        frames: nf,
        samples: frames.iter().map(Vec::len).sum(),
    })
}

/// The `q` quantile of sorted `s` by linear interpolation between order statistics.
fn percentile(s: &[f64], q: f64) -> f64 {
    if s.is_empty() {
        return f64::NAN;
    }
    let x = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let (i, frac) = (x.floor() as usize, x - x.floor());
    if i + 1 < s.len() {
        s[i] + frac * (s[i + 1] - s[i])
    } else {
        s[i]
    }
}

/// The dispatch order of `m` entries for one command buffer, from a position-balancing design:
/// the rows are the `m` rotations of a seeded permutation π of `0..m` and the `m` rotations of π
/// reversed (2m rows; for `m` = 1, one). Consecutive frames of a round take consecutive rows, and
/// each block of 2m rounds walks the rows in a seeded order, so over any 2m consecutive frames (or
/// rounds of one frame) every entry sits in every position equally often, and each entry directly
/// precedes any other as often as it directly follows it (the reversal balances first-order
/// carry-over; for m ≤ 3 every ordered pair is adjacent equally often, as in a Williams design).
/// Returns `order[position] = entry`.
pub fn dispatch_order(m: usize, seed: u64, round: usize, frame: usize) -> Vec<usize> {
    if m <= 1 {
        return (0..m).collect();
    }
    let rows = 2 * m;
    // π: a seeded Fisher–Yates shuffle, the same for the whole run.
    let mut rng = SplitMix64(seed ^ 0x0DDE_12ED);
    let mut pi: Vec<usize> = (0..m).collect();
    for i in (1..m).rev() {
        pi.swap(i, rng.below(i + 1));
    }
    // The block's walk through the rows: a shuffle seeded by the block index.
    let block = round / rows;
    let mut rng = SplitMix64(seed ^ 0xB10C_0000 ^ (block as u64).wrapping_mul(0x9E37_79B9));
    let mut walk: Vec<usize> = (0..rows).collect();
    for i in (1..rows).rev() {
        walk.swap(i, rng.below(i + 1));
    }
    let row = (walk[round % rows] + frame) % rows;
    let (rot, reversed) = (row % m, row >= m);
    (0..m)
        .map(|p| {
            let j = (p + rot) % m;
            if reversed {
                pi[m - 1 - j]
            } else {
                pi[j]
            }
        })
        .collect()
}

/// Whether the last `window` values agree within `tolerance` (relative: max/min − 1), the
/// warm-up's stopping rule.
pub fn is_stable(values: &[f64], window: usize, tolerance: f64) -> bool {
    if values.len() < window.max(1) {
        return false;
    }
    let tail = &values[values.len() - window.max(1)..];
    let lo = tail.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = tail.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    lo > 0.0 && hi.is_finite() && hi / lo - 1.0 <= tolerance
}

/// Items per chunk of [`det_par_sum`].
const DET_SUM_CHUNK: usize = 4096;

/// `Σ f(item)` over `items` on the rayon pool, the same value for any thread count and schedule:
/// each fixed chunk of [`DET_SUM_CHUNK`] items is summed in order, then the chunk sums in order.
/// (Rayon's own `sum` associates by how the work was split and stolen, so two runs can differ in
/// the last bits, and a choice between two nearly equal costs then flips from run to run.)
pub fn det_par_sum<T: Sync>(items: &[T], f: impl Fn(&T) -> f64 + Sync) -> f64 {
    use rayon::prelude::*;
    let parts: Vec<f64> = items
        .par_chunks(DET_SUM_CHUNK)
        .map(|c| c.iter().map(&f).sum::<f64>())
        .collect();
    parts.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same sum, bit for bit, on pools of 1, 2, 3 and 8 threads, for values whose order
    /// matters in f64 (magnitudes 1e-8 … 1e8).
    #[test]
    fn det_par_sum_is_the_same_for_any_pool() {
        let mut rng = SplitMix64(5);
        let v: Vec<f64> = (0..100_003)
            .map(|_| (rng.unit() - 0.5) * 10f64.powf(16.0 * rng.unit() - 8.0))
            .collect();
        let sums: Vec<u64> = [1, 2, 3, 8]
            .iter()
            .map(|&t| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build()
                    .unwrap();
                pool.install(|| det_par_sum(&v, |&x| x)).to_bits()
            })
            .collect();
        assert!(sums.windows(2).all(|w| w[0] == w[1]), "{sums:?}");
    }

    /// One paired sample (one frame, one round) has a zero-width interval: never "resolved", its
    /// verdict says so, it shows no interval (`[–]`) and its bounds are null in JSON (and read
    /// back); six frames of nearly the same ratio are resolved.
    #[test]
    fn one_sample_is_not_a_resolved_difference() {
        let d = paired_delta(&[vec![0.2]], 100, 1).unwrap();
        assert_eq!(d.samples, 1);
        assert!(!d.resolved());
        assert_eq!(d.verdict(), "one paired sample: noise not measured");
        assert_eq!(d.short_verdict(), d.verdict());
        assert_eq!(d.ci_pct(), None);
        assert_eq!(d.cell(), "-18.13 % [–]");
        let v = serde_json::to_value(d).unwrap();
        assert!(v["log_lo"].is_null() && v["log_hi"].is_null(), "{v}");
        assert_eq!(v["log_ratio"], 0.2);
        let back: Delta = serde_json::from_value(v).unwrap();
        assert!(back.log_lo.is_nan() && back.log_hi.is_nan() && back.samples == 1);
        // Files written before hold the point as both bounds: still read.
        let old: Delta = serde_json::from_str(
            r#"{"log_ratio": 0.2, "log_lo": 0.2, "log_hi": 0.2, "frames": 1, "samples": 1}"#,
        )
        .unwrap();
        assert_eq!(old.log_lo, 0.2);
        let six: Vec<Vec<f64>> = (0..6).map(|i| vec![0.2 + 0.01 * i as f64]).collect();
        let d = paired_delta(&six, 100, 1).unwrap();
        assert!(d.resolved(), "{d:?}");
        assert!(d.verdict().starts_with("slower"), "{}", d.verdict());
        assert_eq!(d.short_verdict(), "slower");
        let v = serde_json::to_value(d).unwrap();
        assert_eq!(v["log_lo"].as_f64(), Some(d.log_lo));
    }

    /// Fewer than [`MIN_INTERVAL_UNITS`] frames (or rounds of one frame) give the range of their
    /// means, not a 95 % interval: with no difference it excludes 0 in 2·0.5ⁿ of runs (25 % for 3
    /// frames). No verdict is given below the threshold, whatever the data; at it, A/A samples
    /// are called a difference at about the nominal rate.
    #[test]
    fn too_few_frames_give_no_verdict() {
        let mut rng = SplitMix64(31);
        for n in 2..MIN_INTERVAL_UNITS {
            let mut excluded = 0;
            for trial in 0..200 {
                // One round of n frames, and one frame of n rounds.
                for lr in [
                    synthetic(&mut rng, n, 1, 0.0, 0.0, 0.02),
                    synthetic(&mut rng, 1, n, 0.0, 0.0, 0.02),
                ] {
                    let d = paired_delta(&lr, 1000, trial).unwrap();
                    assert_eq!(d.units(), n);
                    assert!(!d.valid_interval() && !d.resolved(), "{d:?}");
                    excluded += (d.log_lo > 0.0 || d.log_hi < 0.0) as usize;
                    let what = if lr.len() > 1 {
                        "frames"
                    } else {
                        "rounds of one frame"
                    };
                    let want = format!(
                        "too few {what} for a 95 % interval (n = {n}; ≥ {MIN_INTERVAL_UNITS} needed)"
                    );
                    assert_eq!(d.verdict(), want);
                    assert_eq!(d.short_verdict(), want);
                    // The interval is still shown (it is the spread of the frames).
                    assert!(d.ci_pct().is_some());
                }
            }
            // What the old verdicts called: about 2·0.5ⁿ of the 400 runs (at least half that).
            if n <= 4 {
                assert!(excluded << n >= 400, "n {n}: {excluded} of 400");
            }
        }
        // Even a large, consistent difference over 5 frames: no verdict.
        let five: Vec<Vec<f64>> = (0..5).map(|i| vec![0.3 + 0.01 * i as f64]).collect();
        assert!(!paired_delta(&five, 1000, 1).unwrap().resolved());
        // At the threshold: A/A false calls near 5 % (2000 trials; 6.6 % in the probe).
        let trials = 2000;
        let mut false_calls = 0;
        for trial in 0..trials {
            let lr = synthetic(&mut rng, MIN_INTERVAL_UNITS, 1, 0.0, 0.0, 0.02);
            let d = paired_delta(&lr, 1000, 7000 + trial).unwrap();
            assert!(d.valid_interval());
            false_calls += d.resolved() as usize;
        }
        assert!(
            false_calls * 100 <= 8 * trials as usize,
            "CI excluded 0 in {false_calls} of {trials} trials"
        );
    }

    /// False-call rates at 2 to 12 frames of one round (synthetic A/A samples, 4000 resamples,
    /// 6000 trials): `cargo test --release --lib few_units_coverage_probe -- --ignored
    /// --nocapture`.
    #[test]
    #[ignore]
    fn few_units_coverage_probe() {
        for n in 2..=12 {
            let mut rng = SplitMix64(41);
            let trials = 6000;
            let mut excluded = 0;
            for trial in 0..trials {
                let lr = synthetic(&mut rng, n, 1, 0.0, 0.0, 0.02);
                let d = paired_delta(&lr, BOOTSTRAP_RESAMPLES, 9000 + trial).unwrap();
                excluded += (d.log_lo > 0.0 || d.log_hi < 0.0) as usize;
            }
            println!(
                "{n} frames: interval excludes 0 in {:.2} % (2·0.5^n = {:.2} %)",
                100.0 * excluded as f64 / trials as f64,
                200.0 * 0.5f64.powi(n as i32)
            );
        }
    }

    /// Synthetic paired log ratios: a fixed `effect`, a per-frame effect of spread `frame_sd` and
    /// per-sample timing noise of spread `noise_sd`.
    fn synthetic(
        rng: &mut SplitMix64,
        frames: usize,
        rounds: usize,
        effect: f64,
        frame_sd: f64,
        noise_sd: f64,
    ) -> Vec<Vec<f64>> {
        (0..frames)
            .map(|_| {
                let f = effect + frame_sd * rng.normal();
                (0..rounds).map(|_| f + noise_sd * rng.normal()).collect()
            })
            .collect()
    }

    #[test]
    fn a_planted_one_percent_difference_is_detected() {
        // Tree 1 % faster per frame: time ratio 1/1.01; 1 % timing noise per sample, 0.3 % between
        // frames; 16 frames × 6 rounds (what a short bench gives).
        let mut rng = SplitMix64(7);
        let mut detected = 0;
        for trial in 0..20 {
            let lr = synthetic(&mut rng, 16, 6, -(1.01f64.ln()), 0.003, 0.01);
            let d = paired_delta(&lr, BOOTSTRAP_RESAMPLES, trial).unwrap();
            if d.resolved() && d.log_hi < 0.0 {
                detected += 1;
                assert!(d.verdict().starts_with("faster"), "{}", d.verdict());
            }
            let (lo, hi) = d.fps_ci_pct();
            assert!(lo < d.fps_pct() && d.fps_pct() < hi);
            assert!((d.fps_pct() - 1.0).abs() < 0.6, "{}", d.fps_pct());
        }
        assert!(detected >= 19, "detected in {detected} of 20 trials");
    }

    #[test]
    fn no_difference_is_rarely_called_one() {
        // The A/A case: no effect, the same noise. A 95 % interval should exclude 0 in about 5 % of
        // trials; the two-stage bootstrap is, if anything, conservative.
        let mut rng = SplitMix64(11);
        let trials = 200;
        let mut false_calls = 0;
        for trial in 0..trials {
            let lr = synthetic(&mut rng, 16, 4, 0.0, 0.002, 0.01);
            let d = paired_delta(&lr, 1000, 1000 + trial).unwrap();
            if d.resolved() {
                false_calls += 1;
                assert!(!d.verdict().starts_with("no difference"));
            } else {
                assert!(d.verdict().starts_with("no difference resolved (±"));
            }
        }
        assert!(
            false_calls * 100 <= 8 * trials as usize,
            "CI excluded 0 in {false_calls} of {trials} trials"
        );
    }

    #[test]
    fn delta_is_antisymmetric_and_the_point_is_the_log_mean() {
        let lr = vec![vec![0.01, 0.03], vec![0.02]];
        let d = paired_delta(&lr, 500, 1).unwrap();
        assert!((d.log_ratio - 0.5 * (0.02 + 0.02)).abs() < 1e-15);
        let neg: Vec<Vec<f64>> = lr.iter().map(|f| f.iter().map(|x| -x).collect()).collect();
        let e = paired_delta(&neg, 500, 1).unwrap();
        assert_eq!(e.log_ratio, -d.log_ratio);
        assert_eq!((d.frames, d.samples), (2, 3));
        // 2 % slower in time is about 1.96 % fewer FPS.
        assert!((d.fps_pct() - 100.0 * ((-0.02f64).exp() - 1.0)).abs() < 1e-12);
    }

    #[test]
    fn seeded_and_robust_to_bad_samples() {
        let lr = vec![
            vec![0.01, f64::NAN, 0.02],
            vec![f64::INFINITY],
            vec![-0.01, 0.0],
        ];
        let a = paired_delta(&lr, 300, 5).unwrap();
        assert_eq!(a, paired_delta(&lr, 300, 5).unwrap());
        assert_eq!(a.frames, 2);
        assert!(a.log_lo <= a.log_ratio && a.log_ratio <= a.log_hi);
        assert!(paired_delta(&[], 10, 0).is_none());
        assert!(paired_delta(&[vec![f64::NAN]], 10, 0).is_none());
        // One sample: a zero-width interval at the point (shown as none: `Delta::ci_pct`).
        let one = paired_delta(&[vec![0.5]], 10, 0).unwrap();
        assert_eq!((one.log_lo, one.log_hi), (0.5, 0.5));
        assert_eq!(one.ci_pct(), None);
    }

    #[test]
    fn dispatch_orders_balance_positions_and_neighbours() {
        for m in 1..=5 {
            let rows = (2 * m).max(1);
            for seed in [0u64, 1, 99] {
                // Any 2m consecutive frames of one round, and any block of 2m rounds of one frame.
                let mut by_frame = vec![vec![0usize; m]; m];
                let mut by_round = vec![vec![0usize; m]; m];
                let mut follows = vec![vec![0usize; m]; m];
                for k in 0..rows {
                    let o = dispatch_order(m, seed, 3, 5 + k);
                    let mut sorted = o.clone();
                    sorted.sort();
                    assert_eq!(sorted, (0..m).collect::<Vec<_>>(), "a permutation");
                    for (p, &e) in o.iter().enumerate() {
                        by_frame[e][p] += 1;
                    }
                    for w in o.windows(2) {
                        follows[w[0]][w[1]] += 1;
                    }
                    let o = dispatch_order(m, seed, rows + k, 2);
                    for (p, &e) in o.iter().enumerate() {
                        by_round[e][p] += 1;
                    }
                }
                let each = rows / m;
                for e in 0..m {
                    assert!(
                        by_frame[e].iter().all(|&c| c == each),
                        "m {m}: {by_frame:?}"
                    );
                    assert!(
                        by_round[e].iter().all(|&c| c == each),
                        "m {m}: {by_round:?}"
                    );
                    for f in 0..m {
                        if e != f {
                            assert_eq!(follows[e][f], follows[f][e], "m {m}: {follows:?}");
                        }
                    }
                }
            }
        }
        // Seeded: another seed, another permutation (for some round).
        assert!((0..6).any(|r| dispatch_order(3, 1, r, 0) != dispatch_order(3, 2, r, 0)));
    }

    #[test]
    fn small_sample_expansion() {
        assert!((normal_cdf(1.959964) - 0.975).abs() < 1e-6);
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-9);
        // Exact t quantiles: df 15 → 2.131450, df 5 → 2.570582, df 100 → 1.983972.
        for (df, exact) in [
            (15, 2.131450),
            (5, 2.570582),
            (100, 1.983972),
            (3, 3.182446),
        ] {
            assert!(
                (t975(df) / exact - 1.0).abs() < 3e-3,
                "df {df}: {}",
                t975(df)
            );
        }
        assert!(
            (expanded_tail(16) - 0.0139).abs() < 3e-4,
            "{}",
            expanded_tail(16)
        );
        assert_eq!(expanded_tail(1), 0.025);
        assert!(expanded_tail(10_000) > 0.0249);
    }

    /// One round of 16 frames (what a budget-limited bench gives on a slow device): the expanded
    /// interval keeps false calls near the nominal 5 % (1000 trials: the binomial spread of the
    /// rate is ~0.7 %, so ≤ 7 % is a real check, not luck of the seed).
    #[test]
    fn one_round_of_sixteen_frames_covers() {
        let mut rng = SplitMix64(23);
        let trials = 1000;
        let mut false_calls = 0;
        for trial in 0..trials {
            let lr = synthetic(&mut rng, 16, 1, 0.0, 0.0, 0.02);
            if paired_delta(&lr, 1000, 5000 + trial).unwrap().resolved() {
                false_calls += 1;
            }
        }
        assert!(
            false_calls * 100 <= 7 * trials as usize,
            "CI excluded 0 in {false_calls} of {trials} trials"
        );
    }

    /// False-call rates of both schemes on synthetic A/A samples (no effect), 2000 trials each:
    /// `cargo test --lib coverage_probe -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn coverage_probe() {
        for scheme in [Resample::Frames, Resample::FramesAndRounds] {
            for (frames, rounds, frame_sd) in
                [(16, 1, 0.0), (16, 4, 0.0), (16, 4, 0.01), (64, 1, 0.0)]
            {
                let mut rng = SplitMix64(23);
                let trials = 2000;
                let mut false_calls = 0;
                for trial in 0..trials {
                    let lr = synthetic(&mut rng, frames, rounds, 0.0, frame_sd, 0.02);
                    if paired_delta_with(&lr, 1000, 5000 + trial, scheme)
                        .unwrap()
                        .resolved()
                    {
                        false_calls += 1;
                    }
                }
                println!(
                    "{scheme:?} {frames}x{rounds} frame sd {frame_sd}: {false_calls} of {trials}"
                );
            }
        }
    }

    #[test]
    fn stability() {
        assert!(!is_stable(&[1.0, 1.0], 3, 0.01));
        assert!(is_stable(&[5.0, 1.0, 1.005, 0.998], 3, 0.01));
        assert!(!is_stable(&[1.0, 1.05, 1.0], 3, 0.01));
        assert!(!is_stable(&[0.0, 0.0, 0.0], 3, 0.01));
    }
}
