//! The learning-rate schedule of BiCo-Net's `train.py` (estimator-spec §5), scaled to any epoch
//! count: Adam at 1e-4, multiplied by 0.3, 0.1, 0.03 and 0.01 from the 2nd, 3rd, 4th and 5th
//! fifth of the run (epochs 10, 20, 30, 40 of 50). This module only computes numbers; it must
//! never touch the optimiser or the network.

/// The multipliers of the five equal parts of the run.
pub const LR_MULTIPLIERS: [f64; 5] = [1.0, 0.3, 0.1, 0.03, 0.01];

/// The learning-rate multiplier of 0-based `epoch` in a run of `epochs` epochs: part
/// ⌊5·epoch / epochs⌋ of [`LR_MULTIPLIERS`], so 50 epochs decay at 10, 20, 30 and 40 exactly as
/// the reference, and 10 epochs at 2, 4, 6, 8. Epochs past the end keep the last multiplier.
pub fn lr_multiplier(epoch: usize, epochs: usize) -> f64 {
    if epochs == 0 {
        return LR_MULTIPLIERS[0];
    }
    let part = (LR_MULTIPLIERS.len() * epoch) / epochs;
    LR_MULTIPLIERS[part.min(LR_MULTIPLIERS.len() - 1)]
}

/// The learning rate of `epoch`: `base · lr_multiplier(epoch, epochs)`.
pub fn learning_rate(base: f64, epoch: usize, epochs: usize) -> f64 {
    base * lr_multiplier(epoch, epochs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn fifty_epochs_match_the_reference_table() {
        let want = |e: usize| match e {
            0..=9 => 1e-4,
            10..=19 => 3e-5,
            20..=29 => 1e-5,
            30..=39 => 3e-6,
            _ => 1e-6,
        };
        for e in 0..50 {
            let got = learning_rate(1e-4, e, 50);
            assert!(
                (got - want(e)).abs() < 1e-12 * want(e).max(1.0),
                "epoch {e}: {got}"
            );
        }
    }

    #[test]
    fn short_runs_start_at_the_base_rate() {
        assert_eq!(lr_multiplier(0, 1), 1.0);
        assert_eq!(lr_multiplier(0, 3), 1.0);
        assert_eq!(lr_multiplier(1, 3), 0.3);
        assert_eq!(lr_multiplier(2, 3), 0.03);
        assert_eq!(lr_multiplier(9, 10), 0.01);
        assert_eq!(lr_multiplier(20, 10), 0.01);
    }

    proptest! {
        #[test]
        fn never_increases(epochs in 1usize..200, e in 0usize..199) {
            prop_assert!(lr_multiplier(e + 1, epochs) <= lr_multiplier(e, epochs));
        }
    }
}
