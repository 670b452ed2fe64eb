//! Percentile-bootstrap confidence intervals for a statistic of per-instance errors, and the
//! paired bootstrap for comparing two variants evaluated on the same instances.
//!
//! Deterministic: resample `r` draws its indices from `ChaCha8Rng::seed_from_u64(seed)` on
//! stream `r`, so the result depends on the seed only, not on the thread count (resamples run
//! in parallel with rayon).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::MetricsError;

/// Result of [`paired_bootstrap_diff`]; all values in the statistic's unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairedBootstrap {
    /// `stat(a) − stat(b)` on the full samples (for a mean statistic: the mean difference).
    pub diff: f64,
    /// The mean of the resampled differences.
    pub mean_resampled: f64,
    /// 2.5 % percentile of the resampled differences.
    pub lo: f64,
    /// 97.5 % percentile of the resampled differences.
    pub hi: f64,
    /// True when the 95 % interval excludes 0 (`lo > 0` or `hi < 0`).
    pub significant: bool,
}

fn resample_indices(n: usize, seed: u64, r: usize, out: &mut Vec<usize>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(r as u64);
    out.clear();
    out.extend((0..n).map(|_| rng.random_range(0..n)));
}

/// Percentile with linear interpolation between order statistics (numpy's default
/// `method="linear"`), `q` in [0, 1], on sorted data.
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

fn interval(mut stats: Vec<f64>) -> (f64, f64) {
    // NaN statistics sort last (total order) and so only ever widen the upper end.
    stats.sort_by(f64::total_cmp);
    (
        percentile_sorted(&stats, 0.025),
        percentile_sorted(&stats, 0.975),
    )
}

/// The 95 % percentile-bootstrap interval `(lo, hi)` of `stat` over `values`: `n_resamples`
/// resamples of `values.len()` draws with replacement, the 2.5 % and 97.5 % percentiles of the
/// resampled statistics (linear interpolation). Deterministic for a seed. Errors on an empty
/// sample or `n_resamples == 0`.
///
/// Pass a statistic such as `|e| auc_ycb(e, 0.1)` or `adds_below_2cm`; failures must already be
/// in `values` as `f64::INFINITY`.
pub fn bootstrap_ci<F>(
    values: &[f64],
    stat: F,
    n_resamples: usize,
    seed: u64,
) -> Result<(f64, f64), MetricsError>
where
    F: Fn(&[f64]) -> f64 + Sync,
{
    if values.is_empty() {
        return Err(MetricsError::EmptySample { what: "values" });
    }
    if n_resamples == 0 {
        return Err(MetricsError::EmptySample {
            what: "n_resamples",
        });
    }
    let n = values.len();
    let stats: Vec<f64> = (0..n_resamples)
        .into_par_iter()
        .map_init(
            || (Vec::with_capacity(n), Vec::with_capacity(n)),
            |(idx, buf), r| {
                resample_indices(n, seed, r, idx);
                buf.clear();
                buf.extend(idx.iter().map(|&i| values[i]));
                stat(buf)
            },
        )
        .collect();
    Ok(interval(stats))
}

/// Paired bootstrap of `stat(a) − stat(b)` where `a[i]` and `b[i]` are two variants' errors on
/// the same instance `i`: each resample draws one index set and applies it to both. Returns the
/// full-sample difference, the 95 % percentile interval and whether it excludes 0.
/// Deterministic for a seed. Errors when the lengths differ, the samples are empty or
/// `n_resamples == 0`.
pub fn paired_bootstrap_diff<F>(
    a: &[f64],
    b: &[f64],
    stat: F,
    n_resamples: usize,
    seed: u64,
) -> Result<PairedBootstrap, MetricsError>
where
    F: Fn(&[f64]) -> f64 + Sync,
{
    if a.len() != b.len() {
        return Err(MetricsError::LengthMismatch {
            a: "a",
            len_a: a.len(),
            b: "b",
            len_b: b.len(),
        });
    }
    if a.is_empty() {
        return Err(MetricsError::EmptySample { what: "a, b" });
    }
    if n_resamples == 0 {
        return Err(MetricsError::EmptySample {
            what: "n_resamples",
        });
    }
    let n = a.len();
    let diffs: Vec<f64> = (0..n_resamples)
        .into_par_iter()
        .map_init(
            || {
                (
                    Vec::with_capacity(n),
                    Vec::with_capacity(n),
                    Vec::with_capacity(n),
                )
            },
            |(idx, ba, bb), r| {
                resample_indices(n, seed, r, idx);
                ba.clear();
                bb.clear();
                ba.extend(idx.iter().map(|&i| a[i]));
                bb.extend(idx.iter().map(|&i| b[i]));
                stat(ba) - stat(bb)
            },
        )
        .collect();
    let mean_resampled = diffs.iter().sum::<f64>() / diffs.len() as f64;
    let (lo, hi) = interval(diffs);
    Ok(PairedBootstrap {
        diff: stat(a) - stat(b),
        mean_resampled,
        lo,
        hi,
        significant: lo > 0.0 || hi < 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{adds_below_2cm, auc_ycb};
    use proptest::prelude::*;

    fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len() as f64
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        #[test]
        fn ci_contains_full_sample_mean_and_is_deterministic(
            v in proptest::collection::vec(0.0f64..0.1, 10..80), seed in 0u64..1_000_000) {
            let (lo, hi) = bootstrap_ci(&v, mean, 300, seed).unwrap();
            let m = mean(&v);
            prop_assert!(lo <= m + 1e-12 && m <= hi + 1e-12, "{} not in [{}, {}]", m, lo, hi);
            prop_assert!(lo <= hi);
            prop_assert_eq!(bootstrap_ci(&v, mean, 300, seed).unwrap(), (lo, hi));
        }
    }

    #[test]
    fn same_seed_same_interval_any_thread_count() {
        let v: Vec<f64> = (0..200).map(|i| ((i * 37) % 101) as f64 * 1e-3).collect();
        let stat = |e: &[f64]| auc_ycb(e, 0.1);
        let a = bootstrap_ci(&v, stat, 200, 7).unwrap();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let b = one.install(|| bootstrap_ci(&v, stat, 200, 7).unwrap());
        assert_eq!(a, b);
        let c = bootstrap_ci(&v, stat, 200, 8).unwrap();
        assert_ne!(a, c);
        let full = stat(&v);
        assert!(a.0 <= full && full <= a.1, "{full} not in {a:?}");
    }

    #[test]
    fn paired_difference() {
        let a: Vec<f64> = (0..150).map(|i| ((i * 13) % 47) as f64 * 1e-3).collect();
        let same = paired_bootstrap_diff(&a, &a, mean, 200, 1).unwrap();
        assert_eq!(
            (same.diff, same.lo, same.hi, same.significant),
            (0.0, 0.0, 0.0, false)
        );
        // b is a shifted by 1 cm on every instance: a clearly better (smaller) than b.
        let b: Vec<f64> = a.iter().map(|e| e + 0.01).collect();
        let d = paired_bootstrap_diff(&a, &b, mean, 200, 1).unwrap();
        assert!((d.diff + 0.01).abs() < 1e-12);
        assert!(d.significant && d.hi < 0.0);
        assert!((d.mean_resampled + 0.01).abs() < 1e-9);
        // A non-mean statistic: the paired interval contains the full-sample difference.
        let p = paired_bootstrap_diff(&a, &b, adds_below_2cm, 300, 2).unwrap();
        assert!(p.lo <= p.diff && p.diff <= p.hi, "{p:?}");
        assert!(matches!(
            paired_bootstrap_diff(&a, &b[1..], mean, 10, 0),
            Err(MetricsError::LengthMismatch { .. })
        ));
        assert!(bootstrap_ci(&[], mean, 10, 0).is_err());
        assert!(bootstrap_ci(&[1.0], mean, 0, 0).is_err());
    }
}
