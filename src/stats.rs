//! Paired timing statistics (issue 13): the difference between two kernels' or trees' GPU times as
//! the per-frame time ratio averaged in log space, with a 95 % confidence interval from a two-stage
//! bootstrap (frames resampled, then rounds within each resampled frame), and the seeded
//! position-balanced orders the timed dispatches are recorded in. Pure Rust, no GPU: the bench, the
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

/// Bootstrap resamples behind every interval (the 2.5 % and 97.5 % percentiles of 2000 resampled
/// means are each ~50 resamples from the end: stable to a few per cent of the interval's width).
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// A paired difference: `log_ratio` = mean over frames of the mean over rounds of
/// ln(time_tree / time_baseline), with its 95 % bootstrap interval in the same units.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Delta {
    /// Mean log time ratio (negative: the tree is faster than the baseline).
    pub log_ratio: f64,
    /// 2.5th percentile of the bootstrap distribution of `log_ratio`.
    pub log_lo: f64,
    /// 97.5th percentile.
    pub log_hi: f64,
    /// Frames that contributed.
    pub frames: usize,
    /// Paired samples (frames × rounds) that contributed.
    pub samples: usize,
}

impl Delta {
    /// Δ FPS in per cent: exp(−log_ratio) − 1 (the geometric-mean speed-up).
    pub fn fps_pct(&self) -> f64 {
        100.0 * ((-self.log_ratio).exp() - 1.0)
    }

    /// The 95 % interval of Δ FPS in per cent, (low, high).
    pub fn fps_ci_pct(&self) -> (f64, f64) {
        (
            100.0 * ((-self.log_hi).exp() - 1.0),
            100.0 * ((-self.log_lo).exp() - 1.0),
        )
    }

    /// Half the width of the Δ FPS interval, in per cent (what `--target-ci` is compared with).
    pub fn half_width_pct(&self) -> f64 {
        let (lo, hi) = self.fps_ci_pct();
        0.5 * (hi - lo)
    }

    /// Whether the interval excludes 0 (a resolved difference).
    pub fn resolved(&self) -> bool {
        self.log_lo > 0.0 || self.log_hi < 0.0
    }

    /// "faster (+x % FPS, 95 % CI a … b)", "slower (…)" or "no difference resolved (±x %)".
    pub fn verdict(&self) -> String {
        let (lo, hi) = self.fps_ci_pct();
        if !self.resolved() {
            format!("no difference resolved (±{:.2} %)", self.half_width_pct())
        } else if self.log_hi < 0.0 {
            format!("faster ({:+.2} … {:+.2} %)", lo, hi)
        } else {
            format!("slower ({:+.2} … {:+.2} %)", lo, hi)
        }
    }

    /// "+1.23 % [+0.80, +1.66]": Δ FPS with its interval, for tables.
    pub fn cell(&self) -> String {
        let (lo, hi) = self.fps_ci_pct();
        format!("{:+.2} % [{:+.2}, {:+.2}]", self.fps_pct(), lo, hi)
    }
}

/// The paired difference of `log_ratios[frame][round]` (ln of tree time over baseline time, one per
/// frame and round; rounds may differ in number between frames, non-finite values are dropped),
/// with a 95 % interval from a two-stage bootstrap of `resamples` resamples seeded by `seed`: draw
/// as many frames as there are, with replacement; within each drawn frame draw as many of its rounds,
/// with replacement; the statistic is the mean over drawn frames of the mean over drawn rounds.
/// Resampling frames makes the interval cover the variation between frames of the flight (a tree
/// faster on some views and slower on others), resampling rounds the timing noise. `None` when no
/// frame has a finite sample.
pub fn paired_delta(log_ratios: &[Vec<f64>], resamples: usize, seed: u64) -> Option<Delta> {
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
    let mut stats: Vec<f64> = (0..resamples.max(1))
        .map(|_| {
            let mut sum = 0.0;
            for _ in 0..nf {
                let f = &frames[rng.below(nf)];
                let n = f.len();
                let mut s = 0.0;
                for _ in 0..n {
                    s += f[rng.below(n)];
                }
                sum += s / n as f64;
            }
            sum / nf as f64
        })
        .collect();
    stats.sort_by(f64::total_cmp);
    Some(Delta {
        log_ratio: point,
        log_lo: percentile(&stats, 0.025),
        log_hi: percentile(&stats, 0.975),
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

#[cfg(test)]
mod tests {
    use super::*;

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
        // One sample: a zero-width interval at the point.
        let one = paired_delta(&[vec![0.5]], 10, 0).unwrap();
        assert_eq!((one.log_lo, one.log_hi), (0.5, 0.5));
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
    fn stability() {
        assert!(!is_stable(&[1.0, 1.0], 3, 0.01));
        assert!(is_stable(&[5.0, 1.0, 1.005, 0.998], 3, 0.01));
        assert!(!is_stable(&[1.0, 1.05, 1.0], 3, 0.01));
        assert!(!is_stable(&[0.0, 0.0, 0.0], 3, 0.01));
    }
}
