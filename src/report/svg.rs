//! Chart data and axis models shared by the charts of [`super::plot`] (drawn with `plotters`): bar
//! series, forest-plot rows, scatter points, the Pareto front, and axes with round linear ticks or
//! whole decades on a log axis with a zero floor.

/// One bar series.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// One value per group (`None`: no bar).
    pub values: Vec<Option<f64>>,
    /// Optional (min, max) per group, drawn as an error bar.
    pub range: Vec<Option<(f64, f64)>>,
}

/// One row of a forest plot: an estimate with its interval.
#[derive(Clone, Debug)]
pub struct ForestRow {
    /// Label at the left.
    pub label: String,
    /// Point estimate.
    pub value: f64,
    /// Interval (low, high); NaN where there is none (a single paired sample).
    pub ci: (f64, f64),
    /// Whether the difference is resolved (a 95 % interval that excludes 0): drawn in colour.
    pub resolved: bool,
    /// A control row (drawn hollow and grey): what "no difference" looks like.
    pub control: bool,
}

/// Round ticks for a linear axis covering `lo..=hi`: 1, 2 or 5 × 10^k apart (the finest such step
/// with at most 8 intervals),
/// from the last multiple of the step at or below `lo` to the first at or above `hi` (so the
/// caller's axis ends at the first and last tick), each labelled with the decimals its step needs.
fn linear_ticks(lo: f64, hi: f64) -> Vec<(f64, String)> {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() && hi > lo {
        (lo, hi)
    } else if lo.is_finite() {
        (lo, lo + 1.0)
    } else {
        (0.0, 1.0)
    };
    // The finest step of 1, 2 or 5 × 10^k that needs at most 8 intervals.
    let intervals = |step: f64| (hi / step).ceil() - (lo / step).floor();
    let mut step = 10f64.powf((hi - lo).log10().floor() - 2.0);
    for m in [1.0, 2.0, 5.0].iter().cycle() {
        let scaled = step * m;
        if intervals(scaled) <= 8.0 {
            step = scaled;
            break;
        }
        if *m == 5.0 {
            step *= 10.0;
        }
    }
    let (first, last) = ((lo / step).floor() as i64, (hi / step).ceil() as i64);
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let sci = !(1e-4..1e6).contains(&step);
    (first..=last)
        .map(|k| {
            let v = k as f64 * step;
            let label = if k == 0 {
                "0".to_string()
            } else if sci {
                format!("{v:.1e}")
            } else {
                format!("{v:.decimals$}")
            };
            (v, label)
        })
        .collect()
}

/// Tick positions (in axis units: the value, or its log10 on a log axis) and labels for an axis
/// spanning `ymin..=ymax`: [`linear_ticks`] on a linear axis. A log axis is labelled at whole
/// decades (every second or more when there are many), at its ends when it spans less than a
/// decade, and at `floor` ("0") when zeros sit there.
fn y_ticks(ymin: f64, ymax: f64, log_y: bool, floor: Option<f64>) -> Vec<(f64, String)> {
    if !log_y {
        return linear_ticks(ymin, ymax);
    }
    let decade = |d: f64| match d as i32 {
        k @ 0..=3 => format!("{}", 10i32.pow(k as u32)),
        k @ -2..=-1 => format!("{:.*}", (-k) as usize, 10f64.powi(k)),
        k => format!("1e{k}"),
    };
    let lo = match floor {
        Some(f) => f + 1.0,
        None => ymin.ceil(),
    };
    let hi = ymax.floor();
    let mut ticks: Vec<(f64, String)> = Vec::new();
    if hi >= lo {
        let step = ((hi - lo) / 5.0).ceil().max(1.0);
        let mut d = lo;
        while d <= hi {
            ticks.push((d, decade(d)));
            d += step;
        }
    }
    if ticks.len() < 2 {
        // Less than a decade: label the ends with their values.
        let first = floor.map_or(ymin, |f| f + 0.5 * (ymax - f));
        ticks = vec![
            (first, fmt(10f64.powf(first))),
            (ymax, fmt(10f64.powf(ymax))),
        ];
    }
    if let Some(f) = floor {
        ticks.insert(0, (f, "0".into()));
    }
    ticks
}

pub(super) fn fmt(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else if v.abs() >= 1e-3 {
        format!("{v:.3}")
    } else {
        format!("{v:.1e}")
    }
}

/// One point of a scatter plot.
#[derive(Clone, Debug)]
pub struct Point {
    /// Label drawn beside the point.
    pub label: String,
    /// x value.
    pub x: f64,
    /// y value.
    pub y: f64,
}

/// Indices of the Pareto-optimal points when a larger `x` is better and a smaller `y` is better
/// (e.g. speed against error): no other point is at least as good in both and better in one.
pub fn pareto_front(points: &[Point]) -> Vec<usize> {
    (0..points.len())
        .filter(|&i| {
            let p = &points[i];
            !points
                .iter()
                .any(|q| q.x >= p.x && q.y <= p.y && (q.x > p.x || q.y < p.y))
        })
        .collect()
}

/// One scatter-plot axis: its transform (the value, or its log10 on a log axis, where zeros and
/// negatives sit on a floor one decade below the smallest positive value, labelled "0"), its
/// range in axis units and its ticks.
pub(super) struct Axis {
    log: bool,
    floor: f64,
    pub(super) lo: f64,
    pub(super) hi: f64,
    pub(super) ticks: Vec<(f64, String)>,
}

impl Axis {
    /// An axis for `vals` (finite): a linear one starts at 0 or below and ends at round ticks
    /// ([`linear_ticks`]), with a little headroom; a log one spans the values' decades, padded.
    pub(super) fn new(vals: &[f64], log: bool) -> Axis {
        let min_pos = vals
            .iter()
            .copied()
            .filter(|&v| v > 0.0)
            .fold(f64::INFINITY, f64::min);
        let floor = if min_pos.is_finite() {
            min_pos.log10().floor() - 1.0
        } else {
            0.0
        };
        let mut ax = Axis {
            log,
            floor,
            lo: 0.0,
            hi: 1.0,
            ticks: Vec::new(),
        };
        let ts: Vec<f64> = vals.iter().map(|&v| ax.t(v)).collect();
        let (mut lo, mut hi) = (
            ts.iter().copied().fold(f64::INFINITY, f64::min),
            ts.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        );
        if !lo.is_finite() {
            (lo, hi) = (0.0, 1.0);
        }
        if !log {
            lo = lo.min(0.0);
        }
        if hi.is_nan() || hi <= lo {
            hi = lo + 1.0;
        }
        if log {
            let pad = 0.08 * (hi - lo);
            let has_floor = vals.iter().any(|&v| v <= 0.0);
            (ax.lo, ax.hi) = (lo - pad, hi + pad);
            ax.ticks = y_ticks(ax.lo, ax.hi, true, has_floor.then_some(floor));
        } else {
            ax.ticks = linear_ticks(lo, hi + 0.03 * (hi - lo));
            ax.lo = ax.ticks.first().map_or(lo, |t| t.0);
            ax.hi = ax.ticks.last().map_or(hi, |t| t.0);
        }
        ax
    }

    /// `v` in axis units.
    pub(super) fn t(&self, v: f64) -> f64 {
        if !self.log {
            v
        } else if v > 0.0 {
            v.log10()
        } else {
            self.floor
        }
    }
}

#[cfg(test)]
mod scatter_tests {
    use super::*;
    use crate::report::plot::scatter;

    /// Whether the SVG has a text element reading exactly `l` (plotters writes the text on its own
    /// line).
    fn lab(s: &str, l: &str) -> bool {
        s.contains(&format!(">{l}<")) || s.contains(&format!(">\n{l}\n<"))
    }

    #[test]
    fn pareto_front_keeps_the_undominated() {
        let p = |x: f64, y: f64| Point {
            label: format!("{x},{y}"),
            x,
            y,
        };
        let pts = vec![
            p(1.0, 1.0),
            p(2.0, 2.0),
            p(0.5, 0.5),
            p(1.0, 3.0),
            p(2.0, 1.0),
        ];
        // (2,1) dominates (1,1), (2,2), (1,3); (0.5,0.5) has the lowest error.
        assert_eq!(pareto_front(&pts), vec![2, 4]);
        let s = scatter("t", "speed", "error", &pts, false, false, true);
        assert_eq!(s.matches("<circle").count(), pts.len() + 2);
        let s = scatter(
            "t",
            "speed",
            "error",
            &[p(1.0, 0.0), p(2.0, 1e-3)],
            false,
            true,
            false,
        );
        assert!(s.contains("(log)"));
    }

    /// Linear axes get round ticks (1, 2 or 5 × 10^k apart) that cover the data, from 0; a log
    /// x axis (build speeds spanning decades) is labelled at whole decades.
    #[test]
    fn linear_ticks_are_round_and_cover_the_range() {
        for (lo, hi, want) in [
            (0.0, 58.04, vec!["0", "10", "20", "30", "40", "50", "60"]),
            (0.0, 2.05, vec!["0", "0.5", "1.0", "1.5", "2.0", "2.5"]),
            (
                0.0,
                0.0123,
                vec![
                    "0", "0.002", "0.004", "0.006", "0.008", "0.010", "0.012", "0.014",
                ],
            ),
            (-3.0, 7.0, vec!["-4", "-2", "0", "2", "4", "6", "8"]),
            (
                0.0,
                4.2e7,
                vec!["0", "1.0e7", "2.0e7", "3.0e7", "4.0e7", "5.0e7"],
            ),
        ] {
            let t = linear_ticks(lo, hi);
            let labels: Vec<&str> = t.iter().map(|(_, l)| l.as_str()).collect();
            assert_eq!(labels, want, "{lo}..{hi}");
            assert!(t[0].0 <= lo && t[t.len() - 1].0 >= hi);
        }
        // Degenerate and non-finite input still gives an axis.
        assert!(linear_ticks(5.0, 5.0).len() >= 2);
        assert!(linear_ticks(f64::NAN, f64::INFINITY).len() >= 2);
        let p = |x: f64, y: f64| Point {
            label: String::new(),
            x,
            y,
        };
        let s = scatter(
            "t",
            "builds per second",
            "error",
            &[p(0.013, 0.3), p(35.0, 1.3), p(52.0, 0.7)],
            true,
            false,
            true,
        );
        assert!(s.contains("builds per second (log)"));
        for decade in ["0.1", "1", "10"] {
            assert!(lab(&s, decade), "{decade} missing in {s}");
        }
        assert!(lab(&s, "0.5") || lab(&s, "1.0"), "round y ticks in {s}");
    }

    #[test]
    fn log_axis_labels_whole_decades_and_a_zero_floor() {
        let p = |x: f64, y: f64| Point {
            label: format!("{x},{y}"),
            x,
            y,
        };
        // Decades 1e-6 ..= 1e-1 and one zero: ticks at whole decades, the zero on a "0" floor.
        let t = y_ticks(-7.5, -0.6, true, Some(-7.0));
        let labels: Vec<&str> = t.iter().map(|(_, l)| l.as_str()).collect();
        assert_eq!(labels, ["0", "1e-6", "1e-5", "1e-4", "1e-3", "0.01", "0.1"]);
        assert!(t.iter().all(|(v, _)| v.fract() == 0.0));
        // Less than a decade and no zeros: both ends labelled by value.
        let t = y_ticks(0.1, 0.5, true, None);
        assert_eq!(t.len(), 2);
        assert_eq!(t[1].1, fmt(10f64.powf(0.5)));
        let s = scatter(
            "t",
            "speed",
            "misses",
            &[p(1.0, 0.0), p(2.0, 1e-6), p(3.0, 0.1)],
            false,
            true,
            false,
        );
        assert!(!s.contains("1e-6."), "fractional exponent in {s}");
        assert!(lab(&s, "0"), "zero floor label in {s}");
    }
}
