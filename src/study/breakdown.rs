//! Breakdown points: for one sweep and one variant, the level at which an accuracy figure falls
//! to half of its clean value, with a bootstrap interval.
//!
//! The rule, for a curve `(x_0, y_0), …, (x_k, y_k)` with the levels in increasing `x` and the
//! first one the clean level:
//! - the target is `h = y_0 / 2`;
//! - the breakdown level is the **first** `x` at which the curve, linearly interpolated between
//!   consecutive levels, reaches `h` (`y ≤ h`): for the first `i ≥ 1` with `y_i ≤ h`,
//!   `x_{i−1} + (x_i − x_{i−1})·(y_{i−1} − h)/(y_{i−1} − y_i)` (so `y_i = h` gives `x_i`);
//! - a later recovery above `h` (a non-monotone curve) does not undo the first crossing;
//! - a curve whose clean value is 0 (nothing to lose) breaks at `x_0`;
//! - a curve that stays above `h` at every level is "not reached" (`None`).
//!
//! The interval resamples the instances of every bin independently (bootstrap resample `r` of
//! each bin is the one behind that bin's own interval, see [`super::stats::CellResamples`]),
//! recomputes the clean value, the target and the crossing of each resampled curve, and takes
//! the 2.5 % and 97.5 % percentiles (linear interpolation between order statistics) with a
//! resample that never crosses counted as beyond every level (+∞): an end of the interval that
//! lands on such resamples is "beyond the last level" (`None`). How many resamples never crossed
//! is reported beside it.
//!
//! Pure functions on numbers: nothing here reads a file or draws.

use super::results::{Breakdown, Sweep};
use super::stats::{CellResamples, Metric};

/// The metrics whose breakdown points the study reports.
pub const BREAKDOWN_METRICS: [Metric; 2] = [Metric::AdLt01d, Metric::AddsAuc];

/// The first level at which `curve` (levels in increasing x, the first the clean one) reaches
/// half of its first value, linearly interpolated; `None` when it never does (see the module
/// documentation for the rule). `None` for an empty curve.
pub fn half_crossing(curve: &[(f64, f64)]) -> Option<f64> {
    let &(x0, y0) = curve.first()?;
    let h = 0.5 * y0;
    if y0 <= h {
        // y0 ≤ 0: no clean accuracy to lose.
        return Some(x0);
    }
    curve.windows(2).find_map(|w| {
        let ((xa, ya), (xb, yb)) = (w[0], w[1]);
        // ya > h here: every earlier level stayed above the target.
        (yb <= h).then(|| xa + (xb - xa) * (ya - h) / (ya - yb))
    })
}

/// The 2.5 % and 97.5 % percentiles of `levels` (linear interpolation between order
/// statistics), `None` (never crossed) counting as +∞: an end that involves such a level is
/// `None`. `(None, None)` for no levels.
pub fn level_interval(levels: &[Option<f64>]) -> (Option<f64>, Option<f64>) {
    if levels.is_empty() {
        return (None, None);
    }
    let mut sorted: Vec<f64> = levels.iter().map(|l| l.unwrap_or(f64::INFINITY)).collect();
    sorted.sort_by(f64::total_cmp);
    let pct = |q: f64| {
        let pos = q * (sorted.len() - 1) as f64;
        let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
        let (a, b) = (sorted[lo], sorted[hi]);
        if !a.is_finite() || !b.is_finite() {
            None
        } else if lo == hi {
            Some(a)
        } else {
            Some(a + (b - a) * (pos - lo as f64))
        }
    };
    (pct(0.025), pct(0.975))
}

/// The breakdown point of one variant on one sweep for `metric`. `bins` are the sweep's bins as
/// `(x, value, resampled values)` of the variant's cells that have instances, in any order
/// (they are sorted by x here, the lowest being the clean level); every resample list has the
/// same length. `None` when there is no bin.
pub fn breakdown(variant: &str, metric: Metric, bins: &[(f64, f64, &[f64])]) -> Option<Breakdown> {
    let mut bins: Vec<(f64, f64, &[f64])> = bins.to_vec();
    bins.sort_by(|a, b| a.0.total_cmp(&b.0));
    let curve: Vec<(f64, f64)> = bins.iter().map(|b| (b.0, b.1)).collect();
    let clean = curve.first()?.1;
    let resamples = bins.iter().map(|b| b.2.len()).min().unwrap_or(0);
    let levels: Vec<Option<f64>> = (0..resamples)
        .map(|r| {
            let c: Vec<(f64, f64)> = bins.iter().map(|b| (b.0, b.2[r])).collect();
            half_crossing(&c)
        })
        .collect();
    let (lo, hi) = level_interval(&levels);
    Some(Breakdown {
        variant: variant.to_string(),
        metric: metric.key().to_string(),
        clean,
        half: 0.5 * clean,
        level: half_crossing(&curve),
        lo,
        hi,
        resamples,
        not_reached: levels.iter().filter(|l| l.is_none()).count(),
    })
}

/// Every breakdown point of `sweep` (variant-major, then [`BREAKDOWN_METRICS`] order):
/// `resamples[k][v]` are the resampled statistics of bin `k`'s cell of `variants[v]`.
pub fn sweep_breakdowns(
    sweep: &Sweep,
    variants: &[String],
    resamples: &[Vec<CellResamples>],
) -> Vec<Breakdown> {
    let mut out = Vec::new();
    for (vi, v) in variants.iter().enumerate() {
        for m in BREAKDOWN_METRICS {
            let bins: Vec<(f64, f64, &[f64])> = sweep
                .bins
                .iter()
                .zip(resamples)
                .filter_map(|(b, boots)| {
                    let c = b.cells.get(vi).filter(|c| c.variant == *v)?;
                    let iv = m.of(&c.metrics);
                    let stats = boots.get(vi)?.of(m)?;
                    (iv.n > 0).then_some((b.x, iv.value, stats))
                })
                .collect();
            out.extend(breakdown(v, m, &bins));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Option<f64>, b: f64) -> bool {
        a.is_some_and(|a| (a - b).abs() < 1e-12)
    }

    #[test]
    fn crossing_between_two_levels_is_interpolated() {
        // Clean 80, target 40: between x = 2 (60) and x = 4 (20), a quarter of the way down
        // from 60 to 20 per 10 points: 60 − 40 = 20 of 40, so x = 2 + 2 · 0.5 = 3.
        let c = [(0.0, 80.0), (2.0, 60.0), (4.0, 20.0), (6.0, 10.0)];
        assert!(close(half_crossing(&c), 3.0));
        // Uneven spacing: 90 → 50 → 30 at x = 5, 15, 35; target 45, between 15 and 35:
        // (50 − 45)/(50 − 30) = 1/4 of 20, x = 20.
        let c = [(5.0, 90.0), (15.0, 50.0), (35.0, 30.0)];
        assert!(close(half_crossing(&c), 20.0));
    }

    #[test]
    fn never_crossing_is_none() {
        let c = [(0.0, 80.0), (1.0, 70.0), (2.0, 41.0)];
        assert_eq!(half_crossing(&c), None);
        assert_eq!(half_crossing(&[(0.0, 50.0)]), None);
        assert_eq!(half_crossing(&[]), None);
    }

    #[test]
    fn crossing_at_the_first_level() {
        // Exactly half at the first level after clean: that level.
        assert!(close(
            half_crossing(&[(0.0, 60.0), (1.0, 30.0), (2.0, 0.0)]),
            1.0
        ));
        // Below half at the first level: between the clean level and it, 80 → 0 reaches 40
        // half way.
        assert!(close(half_crossing(&[(0.0, 80.0), (1.0, 0.0)]), 0.5));
        // No clean accuracy: broken at the clean level.
        assert!(close(half_crossing(&[(0.0, 0.0), (1.0, 0.0)]), 0.0));
    }

    #[test]
    fn non_monotone_curves_take_the_first_crossing() {
        // 100 → 30 between x = 0 and 1 reaches the target 50 at x = 50/70; the curve comes back
        // to 90 at x = 2 and falls again at x = 3, but the first crossing counts.
        let c = [(0.0, 100.0), (1.0, 30.0), (2.0, 90.0), (3.0, 10.0)];
        assert!(close(half_crossing(&c), 50.0 / 70.0));
        // A rise before the fall: 40 → 60 → 10, target 20; crossing between x = 1 (60) and
        // x = 2 (10): 1 + 40/50.
        let c = [(0.0, 40.0), (1.0, 60.0), (2.0, 10.0)];
        assert!(close(half_crossing(&c), 1.8));
    }

    #[test]
    fn interval_counts_never_crossing_resamples_as_beyond_the_sweep() {
        let all: Vec<Option<f64>> = (0..=100).map(|k| Some(k as f64)).collect();
        let (lo, hi) = level_interval(&all);
        assert!(close(lo, 2.5) && close(hi, 97.5));
        // 10 of 101 never cross: the upper end lies among them.
        let mut some = all.clone();
        for l in some.iter_mut().skip(91) {
            *l = None;
        }
        let (lo, hi) = level_interval(&some);
        assert!(close(lo, 2.5) && hi.is_none());
        assert_eq!(level_interval(&[None, None]), (None, None));
        assert_eq!(level_interval(&[]), (None, None));
    }

    #[test]
    fn breakdown_sorts_bins_and_bootstraps_the_crossing() {
        // Bins given out of order; three resamples: one crosses at 3 like the estimate, one
        // at 1.5 (steeper), one never (flat).
        let r0: &[f64] = &[80.0, 80.0, 100.0];
        let r2: &[f64] = &[60.0, 10.0, 90.0];
        let r4: &[f64] = &[20.0, 10.0, 80.0];
        let b = breakdown(
            "v",
            Metric::AdLt01d,
            &[(4.0, 20.0, r4), (0.0, 80.0, r0), (2.0, 60.0, r2)],
        )
        .unwrap();
        assert_eq!((b.clean, b.half), (80.0, 40.0));
        assert!(close(b.level, 3.0));
        assert_eq!((b.resamples, b.not_reached), (3, 1));
        // Sorted resampled levels: 80/70 (80 → 10 over x = 0..2 reaches 40 at 2·40/70), 3 and
        // +∞: the 2.5 % point interpolates between the first two, the 97.5 % one involves +∞.
        let first = 2.0 * 40.0 / 70.0;
        assert!(close(b.lo, first + (3.0 - first) * 0.05));
        assert!(b.hi.is_none());
        assert_eq!(b.metric, "ad_lt_01d");
        assert!(breakdown("v", Metric::AddsAuc, &[]).is_none());
    }
}
