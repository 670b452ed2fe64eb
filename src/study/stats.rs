//! Turning per-instance errors into the study's statistics: the three accuracy figures with
//! 95 % percentile-bootstrap intervals, and paired bootstrap tests between variants.
//!
//! Deterministic for a seed (the bootstrap draws from `ChaCha8Rng` streams, see
//! `bico_dataset::metrics::bootstrap`). Never reads or writes files.

use bico_dataset::metrics::{auc_ycb, fraction_below, median, ADDS_2CM_THRESHOLD_M, YCB_AUC_MAX_M};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::results::{Cell, CellMetrics, InstanceResult, Interval, PairedTest};

/// A metric over a list of per-instance values (failures as infinity), in percent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// ADD-S AUC to 10 cm.
    AddsAuc,
    /// ADD-S < 2 cm.
    AddsLt2cm,
    /// ADD(-S) < 0.1 diameter.
    AdLt01d,
    /// ADD < 0.1 diameter, non-symmetric objects alone.
    NonsymAddLt01d,
    /// Median rotation error of the non-symmetric objects, degrees (a failure counts as 180).
    NonsymReMedian,
}

impl Metric {
    /// All of them, in report order.
    pub const ALL: [Metric; 5] = [
        Metric::AddsAuc,
        Metric::AddsLt2cm,
        Metric::AdLt01d,
        Metric::NonsymAddLt01d,
        Metric::NonsymReMedian,
    ];

    /// The plot's y range: percent, or degrees for the rotation error.
    pub fn range(self) -> (f64, f64) {
        match self {
            Metric::NonsymReMedian => (0.0, 180.0),
            _ => (0.0, 100.0),
        }
    }

    /// Key used in results.json and file names.
    pub fn key(self) -> &'static str {
        match self {
            Metric::AddsAuc => "adds_auc",
            Metric::AddsLt2cm => "adds_lt_2cm",
            Metric::AdLt01d => "ad_lt_01d",
            Metric::NonsymAddLt01d => "nonsym_add_lt_01d",
            Metric::NonsymReMedian => "nonsym_re_median",
        }
    }

    /// Human label.
    pub fn label(self) -> &'static str {
        match self {
            Metric::AddsAuc => "ADD-S AUC (%)",
            Metric::AddsLt2cm => "ADD-S < 2 cm (%)",
            Metric::AdLt01d => "ADD(-S) < 0.1 d (%)",
            Metric::NonsymAddLt01d => "non-symmetric ADD < 0.1 d (%)",
            Metric::NonsymReMedian => "non-symmetric median rotation error (deg)",
        }
    }

    /// The per-instance values this metric is a statistic of.
    pub fn values(self, rows: &[InstanceResult]) -> Vec<f64> {
        match self {
            Metric::AddsAuc | Metric::AddsLt2cm => rows.iter().map(|r| r.adds_or_inf()).collect(),
            Metric::AdLt01d => rows.iter().map(|r| r.ad_rel_or_inf()).collect(),
            Metric::NonsymAddLt01d => rows
                .iter()
                .filter(|r| !r.symmetric)
                .map(|r| r.ad_rel_or_inf())
                .collect(),
            Metric::NonsymReMedian => rows
                .iter()
                .filter(|r| !r.symmetric)
                .map(|r| r.re_deg.unwrap_or(180.0))
                .collect(),
        }
    }

    /// The statistic of [`Metric::values`], percent.
    pub fn stat(self, values: &[f64]) -> f64 {
        match self {
            Metric::AddsAuc => auc_ycb(values, YCB_AUC_MAX_M),
            Metric::AddsLt2cm => 100.0 * fraction_below(values, ADDS_2CM_THRESHOLD_M),
            Metric::AdLt01d | Metric::NonsymAddLt01d => 100.0 * fraction_below(values, 0.1),
            Metric::NonsymReMedian => median(values),
        }
    }

    /// The interval of this metric in `m`.
    pub fn of(self, m: &CellMetrics) -> &Interval {
        match self {
            Metric::AddsAuc => &m.adds_auc,
            Metric::AddsLt2cm => &m.adds_lt_2cm,
            Metric::AdLt01d => &m.ad_lt_01d,
            Metric::NonsymAddLt01d => &m.nonsym_add_lt_01d,
            Metric::NonsymReMedian => &m.nonsym_re_median_deg,
        }
    }
}

/// The draws of bootstrap resample `r` of a sample of `n` as counts per index: the same indices
/// as `bico_dataset::metrics::bootstrap` draws (`ChaCha8Rng::seed_from_u64(seed)` on stream
/// `r`, `n` uniform draws in `0..n`), so every interval equals the library's
/// `bootstrap_ci` / `paired_bootstrap_diff` to the bit (tested below).
fn resample_counts(n: usize, seed: u64, r: usize, counts: &mut Vec<u32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(r as u64);
    counts.clear();
    counts.resize(n, 0);
    for _ in 0..n {
        counts[rng.random_range(0..n)] += 1;
    }
}

/// A sample prepared for resampling: the values and the permutation that sorts them
/// (`f64::total_cmp`). A resample is written out in sorted order, so the statistic's own sort
/// (the AUC's, the median's) finds sorted input and takes linear time; every statistic here
/// depends only on the multiset of values, so the result is the same as on the drawn order.
struct SortedSample<'a> {
    values: &'a [f64],
    order: Vec<usize>,
}

impl<'a> SortedSample<'a> {
    fn new(values: &'a [f64]) -> Self {
        let mut order: Vec<usize> = (0..values.len()).collect();
        order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
        Self { values, order }
    }

    /// The resample with `counts[i]` copies of value `i`, in ascending order, into `out`.
    fn write(&self, counts: &[u32], out: &mut Vec<f64>) {
        out.clear();
        for &i in &self.order {
            for _ in 0..counts[i] {
                out.push(self.values[i]);
            }
        }
    }
}

/// The 2.5 % and 97.5 % percentiles of `stats` with linear interpolation between order
/// statistics (numpy's default), as the library's bootstrap intervals: NaNs sort last.
fn percentile_interval(stats: &[f64]) -> (f64, f64) {
    let mut sorted = stats.to_vec();
    sorted.sort_by(f64::total_cmp);
    (
        percentile_sorted(&sorted, 0.025),
        percentile_sorted(&sorted, 0.975),
    )
}

/// Percentile `q` in [0, 1] of sorted data, linear interpolation (numpy `method="linear"`).
fn percentile_sorted(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let frac = pos - lo as f64;
    if lo == hi {
        sorted[lo]
    } else {
        sorted[lo] + (sorted[hi] - sorted[lo]) * frac
    }
}

/// The statistic of `metric` on each of `resamples` bootstrap resamples of `values` (index `r`
/// is resample `r`), in parallel; deterministic for a seed whatever the thread count.
pub fn resampled_stats(metric: Metric, values: &[f64], resamples: usize, seed: u64) -> Vec<f64> {
    let sample = SortedSample::new(values);
    (0..resamples)
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::with_capacity(values.len())),
            |(counts, buf), r| {
                resample_counts(values.len(), seed, r, counts);
                sample.write(counts, buf);
                metric.stat(buf)
            },
        )
        .collect()
}

/// `metric`'s interval on `rows` and its resampled statistics (empty for an empty sample).
fn interval(
    metric: Metric,
    rows: &[InstanceResult],
    resamples: usize,
    seed: u64,
) -> (Interval, Vec<f64>) {
    let values = metric.values(rows);
    if values.is_empty() {
        // An empty cell: zeros with n = 0, which the report prints as a dash.
        let empty = Interval {
            value: 0.0,
            lo: 0.0,
            hi: 0.0,
            n: 0,
        };
        return (empty, Vec::new());
    }
    let value = metric.stat(&values);
    let stats = resampled_stats(metric, &values, resamples.max(1), seed);
    let (lo, hi) = percentile_interval(&stats);
    let iv = Interval {
        value,
        lo,
        hi,
        n: values.len(),
    };
    (iv, stats)
}

/// The bootstrap statistics behind a cell's intervals that the breakdown points reuse:
/// resample `r` of each list is the cell's resample `r` (empty for an empty sample).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CellResamples {
    /// ADD-S AUC of every resample.
    pub adds_auc: Vec<f64>,
    /// ADD(-S) < 0.1 d of every resample.
    pub ad_lt_01d: Vec<f64>,
}

impl CellResamples {
    /// The resampled statistics of `metric`, for the metrics kept (`None` for the others).
    pub fn of(&self, metric: Metric) -> Option<&[f64]> {
        match metric {
            Metric::AddsAuc => Some(&self.adds_auc),
            Metric::AdLt01d => Some(&self.ad_lt_01d),
            _ => None,
        }
    }
}

/// The summary of `rows` (one variant on one bin) with `resamples` bootstrap resamples, and the
/// resampled statistics the breakdown points need.
pub fn cell_metrics_with_resamples(
    rows: &[InstanceResult],
    resamples: usize,
    seed: u64,
) -> (CellMetrics, CellResamples) {
    let matched: Vec<f64> = rows.iter().filter_map(|r| r.adds_m).collect();
    let median_adds_m = (!matched.is_empty()).then(|| median(&matched));
    let (adds_auc, auc_stats) = interval(Metric::AddsAuc, rows, resamples, seed);
    let (ad_lt_01d, ad_stats) = interval(Metric::AdLt01d, rows, resamples, seed ^ 0x01d);
    let m = CellMetrics {
        n: rows.len(),
        n_failed: rows.iter().filter(|r| r.adds_m.is_none()).count(),
        adds_auc,
        adds_lt_2cm: interval(Metric::AddsLt2cm, rows, resamples, seed ^ 0x2c).0,
        ad_lt_01d,
        nonsym_add_lt_01d: interval(Metric::NonsymAddLt01d, rows, resamples, seed ^ 0x4d01).0,
        nonsym_re_median_deg: interval(Metric::NonsymReMedian, rows, resamples, seed ^ 0x8e).0,
        median_adds_m,
    };
    let r = CellResamples {
        adds_auc: auc_stats,
        ad_lt_01d: ad_stats,
    };
    (m, r)
}

/// The summary of `rows` (one variant on one bin) with `resamples` bootstrap resamples.
#[cfg(test)]
pub fn cell_metrics(rows: &[InstanceResult], resamples: usize, seed: u64) -> CellMetrics {
    cell_metrics_with_resamples(rows, resamples, seed).0
}

/// A cell holding `rows` (sorted by scene, image, gt id so variants pair up).
pub fn make_cell(variant: &str, rows: Vec<InstanceResult>, resamples: usize, seed: u64) -> Cell {
    make_cell_with_resamples(variant, rows, resamples, seed).0
}

/// [`make_cell`] with the resampled statistics of its intervals (for the breakdown points).
pub fn make_cell_with_resamples(
    variant: &str,
    mut rows: Vec<InstanceResult>,
    resamples: usize,
    seed: u64,
) -> (Cell, CellResamples) {
    rows.sort_by_key(|r| (r.scene_id, r.im_id, r.gt_id));
    let (metrics, boot) = cell_metrics_with_resamples(&rows, resamples, seed);
    let cell = Cell {
        variant: variant.to_string(),
        metrics,
        instances: rows,
        overlays: Vec::new(),
        bop19: None,
    };
    (cell, boot)
}

/// A cell pooling several cells' instances; the returned cell keeps no instance list.
pub fn pooled_cell(variant: &str, cells: &[&Cell], resamples: usize, seed: u64) -> Cell {
    let rows: Vec<InstanceResult> = cells
        .iter()
        .flat_map(|c| c.instances.iter().cloned())
        .collect();
    let mut c = make_cell(variant, rows, resamples, seed);
    c.instances.clear();
    c
}

/// Identifies the instance a row belongs to, for pairing two variants.
fn key(r: &InstanceResult) -> (u32, u32, u32) {
    (r.scene_id, r.im_id, r.gt_id)
}

/// Paired bootstrap of `metric(a) − metric(b)` over the instances both lists have (matched by
/// scene, image and gt id). `None` when they share none. With fewer than
/// [`MIN_PAIRED_N`] shared instances the interval is still reported but never called
/// significant: a bootstrap of a handful of pairs has a degenerate interval.
#[allow(clippy::too_many_arguments)]
pub fn paired_test(
    sweep: &str,
    bin: &str,
    metric: Metric,
    a_name: &str,
    a: &[InstanceResult],
    b_name: &str,
    b: &[InstanceResult],
    resamples: usize,
    seed: u64,
) -> Option<PairedTest> {
    let b_by_key: std::collections::BTreeMap<_, _> = b.iter().map(|r| (key(r), r)).collect();
    let (ra, rb): (Vec<InstanceResult>, Vec<InstanceResult>) = a
        .iter()
        .filter_map(|ra| b_by_key.get(&key(ra)).map(|rb| (ra.clone(), (*rb).clone())))
        .unzip();
    if ra.is_empty() {
        return None;
    }
    let va = metric.values(&ra);
    let vb = metric.values(&rb);
    let (diff, lo, hi) = paired_diff(metric, &va, &vb, resamples.max(1), seed)?;
    Some(PairedTest {
        sweep: sweep.to_string(),
        bin: bin.to_string(),
        metric: metric.key().to_string(),
        a: a_name.to_string(),
        b: b_name.to_string(),
        n: ra.len(),
        diff,
        lo,
        hi,
        significant: (lo > 0.0 || hi < 0.0) && ra.len() >= MIN_PAIRED_N,
    })
}

/// `(stat(a) − stat(b), lo, hi)`: the paired bootstrap of `bico_dataset`'s
/// `paired_bootstrap_diff` (the same resamples, the same numbers), each resample written out in
/// sorted order as in [`resampled_stats`]. `None` for empty or unequal samples.
fn paired_diff(
    metric: Metric,
    a: &[f64],
    b: &[f64],
    resamples: usize,
    seed: u64,
) -> Option<(f64, f64, f64)> {
    if a.len() != b.len() || a.is_empty() || resamples == 0 {
        return None;
    }
    let (sa, sb) = (SortedSample::new(a), SortedSample::new(b));
    let diffs: Vec<f64> = (0..resamples)
        .into_par_iter()
        .map_init(
            || {
                (
                    Vec::new(),
                    Vec::with_capacity(a.len()),
                    Vec::with_capacity(b.len()),
                )
            },
            |(counts, ba, bb), r| {
                resample_counts(a.len(), seed, r, counts);
                sa.write(counts, ba);
                sb.write(counts, bb);
                metric.stat(ba) - metric.stat(bb)
            },
        )
        .collect();
    let (lo, hi) = percentile_interval(&diffs);
    Some((metric.stat(a) - metric.stat(b), lo, hi))
}

/// The fewest shared instances for which a paired difference may be called significant.
pub const MIN_PAIRED_N: usize = 10;

/// The accuracy-threshold curve: for each threshold (metres), the percentage of `values`
/// (failures infinite) below it.
pub fn threshold_curve(values: &[f64], thresholds_m: &[f64]) -> Vec<(f64, f64)> {
    thresholds_m
        .iter()
        .map(|&t| (t, 100.0 * fraction_below(values, t)))
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Synthetic instances: ADD-S drawn around `centre_m` with a spread, every `fail_every`-th a failure.
    pub fn synthetic_rows(
        n: usize,
        centre_m: f64,
        fail_every: usize,
        salt: u64,
    ) -> Vec<InstanceResult> {
        (0..n)
            .map(|i| {
                // A cheap deterministic pseudo-random spread (no RNG needed for fixtures).
                let h = ((i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ salt) >> 40;
                let jitter = (h as f64 / (1u64 << 24) as f64) * 2.0 - 1.0;
                let e = (centre_m * (1.0 + 0.8 * jitter)).max(1e-4);
                let failed = fail_every > 0 && i % fail_every == fail_every - 1;
                InstanceResult {
                    scene_id: 0,
                    im_id: i as u32,
                    gt_id: 0,
                    obj_id: 1 + (i % 3) as u32,
                    visib_fract: Some(0.5),
                    adds_m: (!failed).then_some(e),
                    ad_m: (!failed).then_some(e * 1.5),
                    diameter_m: 0.1,
                    symmetric: i % 3 == 0,
                    re_deg: (!failed).then_some(100.0 * e),
                }
            })
            .collect()
    }

    #[test]
    fn cell_metrics_are_finite_and_bracket_the_value() {
        let rows = synthetic_rows(40, 0.015, 7, 1);
        let m = cell_metrics(&rows, 200, 3);
        assert_eq!(m.n, 40);
        assert_eq!(m.n_failed, 5);
        for iv in [m.adds_auc, m.adds_lt_2cm, m.ad_lt_01d] {
            assert!(iv.value.is_finite() && iv.lo.is_finite() && iv.hi.is_finite());
            assert!(
                iv.lo <= iv.value + 1e-9 && iv.value <= iv.hi + 1e-9,
                "{iv:?}"
            );
            assert!((0.0..=100.0).contains(&iv.value));
            assert_eq!(iv.n, 40);
        }
        // 5 of 40 failed: at most 87.5 % can be below any threshold.
        assert!(m.adds_lt_2cm.value <= 87.5 + 1e-9);
        assert!(m.median_adds_m.unwrap() > 0.0);
        // The non-symmetric figures count the rows of objects 2 and 3 only (obj 1 + i % 3 with
        // i % 3 == 0 symmetric): 26 of 40.
        let nonsym: Vec<&InstanceResult> = rows.iter().filter(|r| !r.symmetric).collect();
        assert_eq!(m.nonsym_add_lt_01d.n, nonsym.len());
        assert_eq!(m.nonsym_re_median_deg.n, nonsym.len());
        let below = nonsym.iter().filter(|r| r.ad_rel_or_inf() < 0.1).count();
        let want = 100.0 * below as f64 / nonsym.len() as f64;
        assert!((m.nonsym_add_lt_01d.value - want).abs() < 1e-9);
        let mut re: Vec<f64> = nonsym.iter().map(|r| r.re_deg.unwrap_or(180.0)).collect();
        re.sort_by(f64::total_cmp);
        let k = re.len();
        let med = if k % 2 == 1 {
            re[k / 2]
        } else {
            0.5 * (re[k / 2 - 1] + re[k / 2])
        };
        assert!((m.nonsym_re_median_deg.value - med).abs() < 1e-9);
        let iv = m.nonsym_re_median_deg;
        assert!(
            iv.lo <= iv.value + 1e-9 && iv.value <= iv.hi + 1e-9,
            "{iv:?}"
        );
    }

    #[test]
    fn empty_cell_has_zero_count_and_no_median() {
        let m = cell_metrics(&[], 100, 1);
        assert_eq!(m.n, 0);
        assert_eq!(m.adds_auc.n, 0);
        assert!(m.median_adds_m.is_none());
    }

    #[test]
    fn paired_test_detects_a_clear_difference_and_not_a_self_difference() {
        let good = synthetic_rows(60, 0.005, 0, 1);
        let bad = synthetic_rows(60, 0.05, 0, 2);
        let p = paired_test(
            "s",
            "all",
            Metric::AddsAuc,
            "good",
            &good,
            "bad",
            &bad,
            300,
            5,
        )
        .unwrap();
        assert_eq!(p.n, 60);
        assert!(p.diff > 20.0, "{p:?}");
        assert!(p.significant && p.lo > 0.0);
        let same =
            paired_test("s", "all", Metric::AddsAuc, "a", &good, "b", &good, 300, 5).unwrap();
        assert_eq!(same.diff, 0.0);
        assert!(!same.significant);
    }

    #[test]
    fn a_handful_of_pairs_is_never_significant() {
        // One pair, one estimate under 2 cm and one far over it: the bootstrap interval collapses to the point, which
        // excludes 0, but one instance says nothing about the variants.
        let good = synthetic_rows(1, 0.005, 0, 1);
        let bad = synthetic_rows(1, 0.5, 0, 2);
        let p = paired_test("s", "x", Metric::AddsLt2cm, "g", &good, "b", &bad, 100, 3).unwrap();
        assert_eq!((p.n, p.diff), (1, 100.0));
        assert!(p.lo > 0.0 && !p.significant, "{p:?}");
        let good = synthetic_rows(MIN_PAIRED_N, 0.005, 0, 1);
        let bad = synthetic_rows(MIN_PAIRED_N, 0.5, 0, 2);
        let p = paired_test("s", "x", Metric::AddsLt2cm, "g", &good, "b", &bad, 100, 3).unwrap();
        assert!(p.significant, "{p:?}");
    }

    #[test]
    fn paired_test_pairs_by_instance_not_by_position() {
        let a = synthetic_rows(10, 0.01, 0, 1);
        let mut b = a.clone();
        b.reverse();
        let p = paired_test("s", "all", Metric::AddsLt2cm, "a", &a, "b", &b, 50, 1).unwrap();
        assert_eq!(p.diff, 0.0);
        assert_eq!(p.lo, 0.0);
        assert_eq!(p.hi, 0.0);
        let disjoint: Vec<InstanceResult> = a
            .iter()
            .map(|r| InstanceResult {
                scene_id: 9,
                ..r.clone()
            })
            .collect();
        assert!(paired_test("s", "all", Metric::AddsAuc, "a", &a, "b", &disjoint, 50, 1).is_none());
    }

    #[test]
    fn threshold_curve_is_monotone_and_ends_at_the_success_rate() {
        let rows = synthetic_rows(30, 0.02, 10, 4);
        let v = Metric::AddsAuc.values(&rows);
        let th: Vec<f64> = (0..=20).map(|k| k as f64 * 0.005).collect();
        let c = threshold_curve(&v, &th);
        assert!(c.windows(2).all(|w| w[0].1 <= w[1].1));
        assert_eq!(c[0].1, 0.0);
        assert!((c.last().unwrap().1 - 90.0).abs() < 1e-9);
    }

    /// The study's bootstrap (counts, sorted resamples) gives the library's intervals to the bit,
    /// for every metric, with failures, ties and several seeds and sizes.
    #[test]
    fn bootstrap_equals_the_library_bit_for_bit() {
        use bico_dataset::metrics::{bootstrap_ci, paired_bootstrap_diff};
        for (n, seed) in [(1, 3), (7, 11), (40, 5), (133, 99)] {
            let mut a = synthetic_rows(n, 0.012, 5, seed);
            // Ties: a few identical errors.
            for r in a.iter_mut().step_by(4) {
                r.adds_m = r.adds_m.map(|_| 0.01);
            }
            let b = synthetic_rows(n, 0.03, 3, seed + 1);
            for m in Metric::ALL {
                let v = m.values(&a);
                if v.is_empty() {
                    continue;
                }
                let (iv, stats) = interval(m, &a, 150, seed);
                let want = bootstrap_ci(&v, |x| m.stat(x), 150, seed).unwrap();
                assert_eq!(
                    (iv.lo.to_bits(), iv.hi.to_bits()),
                    (want.0.to_bits(), want.1.to_bits()),
                    "{m:?} n {n}"
                );
                assert_eq!(stats.len(), 150);
                let vb = m.values(&b);
                let got = paired_diff(m, &v, &vb, 150, seed).unwrap();
                let want = paired_bootstrap_diff(&v, &vb, |x| m.stat(x), 150, seed).unwrap();
                assert_eq!(
                    (got.0.to_bits(), got.1.to_bits(), got.2.to_bits()),
                    (want.diff.to_bits(), want.lo.to_bits(), want.hi.to_bits()),
                    "{m:?} n {n}"
                );
            }
        }
    }

    #[test]
    fn same_seed_same_intervals() {
        let rows = synthetic_rows(25, 0.01, 5, 9);
        assert_eq!(cell_metrics(&rows, 100, 42), cell_metrics(&rows, 100, 42));
    }
}
