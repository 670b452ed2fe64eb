//! Summaries of a list of errors: the YCB-Video AUC, the exact area under the accuracy curve,
//! and accuracy below a threshold.
//!
//! Input errors are metres, one per GT instance; a missing estimate is `f64::INFINITY`. NaN,
//! ±∞ and negative values are failures and stay in n (the MATLAB toolbox's `isfinite` filter;
//! PVN3D's numpy code would instead turn a NaN into a NaN AUC).

/// The YCB-Video AUC upper limit, metres.
pub const YCB_AUC_MAX_M: f64 = 0.1;
/// The ADD-S accuracy threshold of DenseFusion, metres (strict `<`).
pub const ADDS_2CM_THRESHOLD_M: f64 = 0.02;

/// A usable error: finite and non-negative (anything else is a failure).
#[inline]
fn is_valid(e: f64) -> bool {
    e.is_finite() && e >= 0.0
}

/// The finite errors in `[0, max]`, sorted ascending.
fn kept_sorted(errors: &[f64], max: f64) -> Vec<f64> {
    let mut d: Vec<f64> = errors
        .iter()
        .copied()
        .filter(|e| is_valid(*e) && *e <= max)
        .collect();
    // Unstable sort: equal values are indistinguishable, so the result is the same as a stable one.
    d.sort_unstable_by(f64::total_cmp);
    d
}

/// The right-endpoint step sum of VOCap over `mrec = [0, d_1..d_K, max]`,
/// `mpre = [0, acc(1)..acc(K), acc(K)]`, times `100 / max`.
fn vocap(d: &[f64], max: f64, acc: impl Fn(usize) -> f64) -> f64 {
    let k = d.len();
    if k == 0 {
        return 0.0;
    }
    let mut sum = 0.0f64;
    let mut prev_x = 0.0f64;
    let mut y_run = 0.0f64;
    for i in 1..=k + 1 {
        let (x, y) = if i <= k {
            (d[i - 1], acc(i))
        } else {
            (max, acc(k))
        };
        // The monotone running maximum (a no-op for sorted input, kept for parity).
        y_run = y_run.max(y);
        if x != prev_x {
            sum += (x - prev_x) * y_run;
        }
        prev_x = x;
    }
    // The toolbox: `ap = sum(...) * 10` (= 1 / 0.1) and the plot scripts report 100 · ap.
    sum * (1.0 / max) * 100.0
}

/// The YCB-Video ADD(-S) AUC in **percent**, exactly as the toolbox's `plot_accuracy_keyframe.m`
/// (`VOCap`), DenseFusion's copy and PVN3D's `cal_auc`; `max` is 0.1 m ([`YCB_AUC_MAX_M`]).
///
/// Errors `> max` become ∞; sort ascending to `d_1 ≤ … ≤ d_n`, `acc_i = i/n`; keep the K finite
/// ones; `x = [0, d_1..d_K, max]`, `y = [0, acc_1..acc_K, acc_K]`, running max; the sum over
/// indices with `x_i ≠ x_{i−1}` of `(x_i − x_{i−1})·y_i`, times `100/max`. 0 when K = 0 (and for
/// an empty list).
///
/// The accuracies are double precision as in the MATLAB toolbox (`cumsum(ones)/n`). PVN3D
/// accumulates them in float32, a difference of about 1e-7 points; [`auc_ycb_pvn3d`] reproduces
/// that. The sum is sequential (numpy's is pairwise: the last bit may differ).
///
/// This is a right-endpoint rule: it exceeds [`auc_exact`] by `100·d_K/(max·n)` ∈ `[0, 100/n]`.
/// For distinct distances it equals `(100/(max·n))·(max·K − Σ_{k<K} d_k)`.
///
/// Returns NaN if `max` is not finite and positive.
pub fn auc_ycb(errors_m: &[f64], max: f64) -> f64 {
    if !(max.is_finite() && max > 0.0) {
        return f64::NAN;
    }
    let n = errors_m.len() as f64;
    let d = kept_sorted(errors_m, max);
    vocap(&d, max, |i| i as f64 / n)
}

/// [`auc_ycb`] with PVN3D's float32 accuracies (`np.cumsum(np.ones((1, n)), dtype=np.float32) /
/// n`), to reproduce PVN3D / FFB6D tables to the last digit. Percent.
pub fn auc_ycb_pvn3d(errors_m: &[f64], max: f64) -> f64 {
    if !(max.is_finite() && max > 0.0) {
        return f64::NAN;
    }
    let n = errors_m.len() as f32;
    let d = kept_sorted(errors_m, max);
    vocap(&d, max, |i| (i as f32 / n) as f64)
}

/// The exact area under the empirical accuracy curve `a(x) = #{e_i ≤ x}/n` on `[0, max]`, in
/// percent of `max`: `100/(max·n) · Σ_{e_i ≤ max} (max − e_i)`. Failures count in n. 0 for an
/// empty list, NaN if `max` is not finite and positive.
pub fn auc_exact(errors_m: &[f64], max: f64) -> f64 {
    if !(max.is_finite() && max > 0.0) {
        return f64::NAN;
    }
    if errors_m.is_empty() {
        return 0.0;
    }
    let d = kept_sorted(errors_m, max);
    // Σ (max − e)/max written as K − Σe/max, so all-zero errors give exactly 100.
    let sum: f64 = d.iter().sum();
    100.0 * (d.len() as f64 - sum / max) / errors_m.len() as f64
}

/// The fraction (in `[0, 1]`, not percent) of errors strictly below `threshold`; non-finite
/// errors are failures and count in n. 0 for an empty list.
///
/// Note that BiCo-Net's YCB-V script counts `≤ 0.02`; the toolbox and DenseFusion use `<`.
pub fn fraction_below(errors: &[f64], threshold: f64) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    let ok = errors
        .iter()
        .filter(|e| is_valid(**e) && **e < threshold)
        .count();
    ok as f64 / errors.len() as f64
}

/// DenseFusion's "ADD-S < 2 cm" accuracy, a fraction in `[0, 1]`: [`fraction_below`] at
/// 0.02 m (strict).
pub fn adds_below_2cm(errors_m: &[f64]) -> f64 {
    fraction_below(errors_m, ADDS_2CM_THRESHOLD_M)
}

/// The LineMOD / BOP `ad` accuracy: the fraction (in `[0, 1]`) of instances with
/// `error < fraction · diameter` (strict, as DenseFusion and the BOP scorer; BiCo-Net's
/// `eval_lm.py` uses `≤`). `errors_m` and `diameters_m` pair up per instance (metres); a
/// missing estimate is `f64::INFINITY`. Computed as `e < fraction · d` (DenseFusion's
/// `dis < diameter * 0.1`); BOP's `e / d < 0.1` can differ in the last bit at the boundary.
pub fn add_below_fraction_of_diameter(
    errors_m: &[f64],
    diameters_m: &[f64],
    fraction: f64,
) -> Result<f64, super::MetricsError> {
    if errors_m.len() != diameters_m.len() {
        return Err(super::MetricsError::LengthMismatch {
            a: "errors_m",
            len_a: errors_m.len(),
            b: "diameters_m",
            len_b: diameters_m.len(),
        });
    }
    if errors_m.is_empty() {
        return Ok(0.0);
    }
    let ok = errors_m
        .iter()
        .zip(diameters_m)
        .filter(|(e, d)| is_valid(**e) && **e < fraction * **d)
        .count();
    Ok(ok as f64 / errors_m.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Brute-force midpoint integration of `a(x) = #{e ≤ x}/n` on `[0, max]`, percent.
    fn brute_area(errors: &[f64], max: f64, steps: usize) -> f64 {
        let n = errors.len() as f64;
        let h = max / steps as f64;
        let mut sorted: Vec<f64> = errors.iter().copied().filter(|e| e.is_finite()).collect();
        sorted.sort_by(f64::total_cmp);
        let mut j = 0;
        let mut area = 0.0;
        for s in 0..steps {
            let x = (s as f64 + 0.5) * h;
            while j < sorted.len() && sorted[j] <= x {
                j += 1;
            }
            area += j as f64 / n * h;
        }
        100.0 * area / max
    }

    #[test]
    fn hand_computed_example() {
        // errors (m): 0.08, 0.02, ∞ (missing), 0.15 (> 0.1 → ∞), 0.05; n = 5, K = 3.
        // Sorted finite: d = [0.02, 0.05, 0.08], acc = [0.2, 0.4, 0.6].
        // Toolbox steps: (0.02−0)·0.2 + (0.05−0.02)·0.4 + (0.08−0.05)·0.6 + (0.1−0.08)·0.6
        //              = 0.004 + 0.012 + 0.018 + 0.012 = 0.046;  × 10 × 100 = 46.0 %.
        // Closed form: 100/(0.1·5) · (0.1·3 − (0.02 + 0.05)) = 200 · 0.23 = 46.0 %.
        // Exact area: 0.03·0.2 + 0.03·0.4 + 0.02·0.6 = 0.03 → 30.0 %; the gap 16 = 1000·0.08/5.
        let e = [0.08, 0.02, f64::INFINITY, 0.15, 0.05];
        assert!(
            (auc_ycb(&e, 0.1) - 46.0).abs() < 1e-9,
            "{}",
            auc_ycb(&e, 0.1)
        );
        assert!((auc_exact(&e, 0.1) - 30.0).abs() < 1e-9);
        assert!((auc_ycb_pvn3d(&e, 0.1) - 46.0).abs() < 1e-5);
        // < 2 cm: 0.02 itself is not below (strict) → 0/5; < 5.1 cm: 0.02, 0.05 → 2/5.
        assert_eq!(adds_below_2cm(&e), 0.0);
        assert!((fraction_below(&e, 0.051) - 0.4).abs() < 1e-15);
        // With a tie: [0.03, 0.03], n = 2: (0.03)·0.5 + (0.1−0.03)·1.0 = 0.085 → 85 %;
        // exact: 0.07 · 1.0 = 0.07 → 70 %; gap 15 = 1000·0.03/2.
        assert!((auc_ycb(&[0.03, 0.03], 0.1) - 85.0).abs() < 1e-9);
        assert!((auc_exact(&[0.03, 0.03], 0.1) - 70.0).abs() < 1e-9);
    }

    #[test]
    fn extremes_and_failures() {
        assert_eq!(auc_ycb(&[0.0; 7], 0.1), 100.0);
        assert_eq!(auc_exact(&[0.0; 7], 0.1), 100.0);
        assert_eq!(auc_ycb(&[0.2, f64::INFINITY, 0.1000001], 0.1), 0.0);
        assert_eq!(auc_ycb(&[], 0.1), 0.0);
        // NaN and −∞ are failures that stay in n: one perfect of three → 33.3 %.
        let e = [0.0, f64::NAN, f64::NEG_INFINITY];
        assert!((auc_ycb(&e, 0.1) - 100.0 / 3.0).abs() < 1e-9);
        assert!((fraction_below(&e, 0.02) - 1.0 / 3.0).abs() < 1e-15);
        // An error exactly at max is kept (only > max becomes ∞). Sorted [0, 0.1]: x = [0, 0,
        // 0.1, 0.1], y = [0, 0.5, 1, 1]; only i = 2 counts: 0.1 · 1.0 → 100 %, while the exact
        // area is 0.1 · 0.5 → 50 % (the right-endpoint gap at its bound 100/n).
        assert!((auc_ycb(&[0.1, 0.0], 0.1) - 100.0).abs() < 1e-12);
        assert!((auc_exact(&[0.1, 0.0], 0.1) - 50.0).abs() < 1e-12);
        assert!(auc_ycb(&[0.01], 0.0).is_nan());
        assert!(matches!(
            add_below_fraction_of_diameter(&[0.0], &[], 0.1),
            Err(crate::metrics::MetricsError::LengthMismatch { .. })
        ));
        let r = add_below_fraction_of_diameter(&[0.0099, 0.0101, f64::INFINITY], &[0.1; 3], 0.1);
        assert!((r.unwrap() - 1.0 / 3.0).abs() < 1e-15);
    }

    fn errors_strategy() -> impl Strategy<Value = Vec<f64>> {
        proptest::collection::vec(
            prop_oneof![
                8 => 0.0f64..0.12,
                1 => Just(f64::INFINITY),
                1 => Just(f64::NAN),
            ],
            1..60,
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn toolbox_vs_exact_vs_brute(e in errors_strategy()) {
            let n = e.len() as f64;
            let ycb = auc_ycb(&e, 0.1);
            let exact = auc_exact(&e, 0.1);
            let gap = ycb - exact;
            prop_assert!(gap >= -1e-9 && gap <= 100.0 / n + 1e-9, "gap {}", gap);
            let steps = 100_000;
            let brute = brute_area(&e, 0.1, steps);
            // Midpoint error: at most one step per jump, each jump 1/n high.
            let k = e.iter().filter(|x| x.is_finite() && **x <= 0.1).count() as f64;
            let tol = 100.0 * k / (n * steps as f64) + 1e-9;
            prop_assert!((brute - exact).abs() <= tol, "brute {} exact {}", brute, exact);
            prop_assert!((ycb - brute).abs() <= 100.0 / n + tol);
            prop_assert!((0.0..=100.0).contains(&ycb));
            prop_assert!((ycb - auc_ycb_pvn3d(&e, 0.1)).abs() < 1e-4);
        }

        #[test]
        fn closed_form_for_distinct(mut d in proptest::collection::btree_set(0u32..100_000, 1..50),
                                    fails in 0usize..5) {
            // Distinct errors on a grid in (0, 0.1) plus failures.
            let mut e: Vec<f64> = std::mem::take(&mut d).into_iter()
                .map(|v| (v as f64 + 0.5) * 1e-6).collect();
            let k = e.len();
            let sum_but_last: f64 = e[..k - 1].iter().sum();
            e.extend(std::iter::repeat_n(f64::INFINITY, fails));
            e.reverse();
            let n = e.len() as f64;
            let closed = 100.0 / (0.1 * n) * (0.1 * k as f64 - sum_but_last);
            prop_assert!((auc_ycb(&e, 0.1) - closed).abs() < 1e-9,
                         "{} vs {}", auc_ycb(&e, 0.1), closed);
        }

        #[test]
        fn all_above_max_is_zero(e in proptest::collection::vec(0.1000001f64..10.0, 1..30)) {
            prop_assert_eq!(auc_ycb(&e, 0.1), 0.0);
            prop_assert_eq!(auc_exact(&e, 0.1), 0.0);
        }
    }
}
