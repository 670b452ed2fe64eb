//! Learning-rate schedules, per optimiser step.
//!
//! - [`ScheduleKind::Paper`]: the reference `train.py` schedule in the reference's own epochs:
//!   the base rate, multiplied by 0.3, 0.1, 0.03 and 0.01 from epochs 10, 20, 30 and 40 on
//!   (the paper trains 50 epochs). A faithful run uses it with the reference's epoch count; a
//!   5-epoch run with it never leaves the base rate.
//! - [`ScheduleKind::Cosine`] (the default): a cosine decay over the whole run, from the base
//!   rate at step 0 to [`SHORT_FINAL_FRACTION`] of it at the last step (the warm-up multiplies
//!   its first steps). On the quick study it scored as `short` does, within the spread of
//!   training seeds (docs/training.md, "Fifth round"), with no plateau fraction to choose.
//! - [`ScheduleKind::Short`]: the base rate after the warm-up, constant until
//!   [`SHORT_DECAY_START`] of the run's steps, then a cosine decay to
//!   [`SHORT_FINAL_FRACTION`] of the base rate at the last step.
//! - [`ScheduleKind::Scaled`]: the reference's five parts squeezed into the run's epoch count
//!   (what bico did before the other two existed): kept for comparisons only.
//!
//! Every schedule starts with a linear warm-up over `warmup_steps` optimiser steps (from
//! 1/warmup_steps of the rate to the full rate). This module only computes numbers; it must
//! never touch the optimiser or the network.

use serde::{Deserialize, Serialize};

/// The multipliers of the reference schedule, from epochs 0, 10, 20, 30 and 40.
pub const LR_MULTIPLIERS: [f64; 5] = [1.0, 0.3, 0.1, 0.03, 0.01];

/// Epochs of the reference between two decays of [`LR_MULTIPLIERS`].
pub const PAPER_EPOCHS_PER_PART: usize = 10;

/// Fraction of the run's steps after which [`ScheduleKind::Short`] starts decaying.
pub const SHORT_DECAY_START: f64 = 0.6;

/// [`ScheduleKind::Short`] and [`ScheduleKind::Cosine`] end at this fraction of the base rate.
pub const SHORT_FINAL_FRACTION: f64 = 0.01;

/// Which schedule (`[train] schedule` of a study recipe, `bico train --schedule`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ScheduleKind {
    /// The reference's step decays at its epochs 10, 20, 30, 40.
    Paper,
    /// Warm-up, then a cosine decay over the whole run.
    #[default]
    Cosine,
    /// Warm-up, constant, cosine decay over the last 40 % of the steps.
    Short,
    /// The reference's five parts scaled to the run's epoch count.
    Scaled,
}

impl ScheduleKind {
    /// The names accepted by [`std::str::FromStr`].
    pub const NAMES: [&'static str; 4] = ["paper", "cosine", "short", "scaled"];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            ScheduleKind::Paper => "paper",
            ScheduleKind::Cosine => "cosine",
            ScheduleKind::Short => "short",
            ScheduleKind::Scaled => "scaled",
        }
    }
}

impl std::str::FromStr for ScheduleKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "paper" => Ok(ScheduleKind::Paper),
            "cosine" => Ok(ScheduleKind::Cosine),
            "short" => Ok(ScheduleKind::Short),
            "scaled" => Ok(ScheduleKind::Scaled),
            other => Err(format!(
                "unknown schedule `{other}` (expected one of {})",
                Self::NAMES.join(", ")
            )),
        }
    }
}

/// A schedule bound to one run's length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LrSchedule {
    /// The rate after the warm-up (the reference: 1e-4).
    pub base: f64,
    /// Linear warm-up steps (0: none).
    pub warmup_steps: usize,
    /// The shape after the warm-up.
    pub kind: ScheduleKind,
    /// Optimiser steps in one epoch (at least 1).
    pub steps_per_epoch: usize,
    /// Epochs of the run.
    pub epochs: usize,
}

impl LrSchedule {
    /// Checks the numbers; returns what is wrong.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.base.is_finite() && self.base > 0.0) {
            return Err(format!("lr {} must be a positive number", self.base));
        }
        if self.base > 1.0 {
            return Err(format!("lr {} is above 1: not a learning rate", self.base));
        }
        Ok(())
    }

    /// Steps of the whole run.
    pub fn total_steps(&self) -> usize {
        self.steps_per_epoch.max(1) * self.epochs
    }

    /// The rate of 0-based optimiser step `step` (counted over the whole run).
    pub fn rate(&self, step: usize) -> f64 {
        let spe = self.steps_per_epoch.max(1);
        let epoch = step / spe;
        let shape = match self.kind {
            ScheduleKind::Paper => paper_multiplier(epoch),
            ScheduleKind::Scaled => lr_multiplier(epoch, self.epochs),
            ScheduleKind::Cosine => decay_multiplier(step, self.total_steps(), 0.0),
            ScheduleKind::Short => short_multiplier(step, self.total_steps()),
        };
        let warm = if self.warmup_steps > 0 && step < self.warmup_steps {
            (step + 1) as f64 / self.warmup_steps as f64
        } else {
            1.0
        };
        self.base * shape * warm
    }
}

/// The reference multiplier of 0-based `epoch` in the reference's epochs: 1 before epoch 10,
/// 0.3 from 10, 0.1 from 20, 0.03 from 30, 0.01 from 40 on.
pub fn paper_multiplier(epoch: usize) -> f64 {
    LR_MULTIPLIERS[(epoch / PAPER_EPOCHS_PER_PART).min(LR_MULTIPLIERS.len() - 1)]
}

/// The multiplier of [`ScheduleKind::Short`] at `step` of `total`: 1 until
/// [`SHORT_DECAY_START`]·total, then the cosine of [`decay_multiplier`].
pub fn short_multiplier(step: usize, total: usize) -> f64 {
    decay_multiplier(step, total, SHORT_DECAY_START)
}

/// 1 until step ⌊`start`·total⌋, then ½(1 + cos π u) scaled to end at
/// [`SHORT_FINAL_FRACTION`] on the last step (u from 0 to 1 over the decay). `start` 0 is
/// [`ScheduleKind::Cosine`].
pub fn decay_multiplier(step: usize, total: usize, start: f64) -> f64 {
    if total <= 1 {
        return 1.0;
    }
    let start = (start * total as f64).floor() as usize;
    if step < start {
        return 1.0;
    }
    let last = total - 1;
    if last <= start {
        return 1.0;
    }
    let u = ((step.min(last) - start) as f64 / (last - start) as f64).clamp(0.0, 1.0);
    let c = 0.5 * (1.0 + (std::f64::consts::PI * u).cos());
    SHORT_FINAL_FRACTION + (1.0 - SHORT_FINAL_FRACTION) * c
}

/// The multiplier of [`ScheduleKind::Scaled`]: part ⌊5·epoch / epochs⌋ of [`LR_MULTIPLIERS`],
/// so 50 epochs decay at 10, 20, 30 and 40 exactly as the reference, and 10 epochs at 2, 4,
/// 6, 8. Epochs past the end keep the last multiplier.
pub fn lr_multiplier(epoch: usize, epochs: usize) -> f64 {
    if epochs == 0 {
        return LR_MULTIPLIERS[0];
    }
    let part = (LR_MULTIPLIERS.len() * epoch) / epochs;
    LR_MULTIPLIERS[part.min(LR_MULTIPLIERS.len() - 1)]
}

/// The rate of `epoch` under [`ScheduleKind::Scaled`]: `base · lr_multiplier(epoch, epochs)`.
pub fn learning_rate(base: f64, epoch: usize, epochs: usize) -> f64 {
    base * lr_multiplier(epoch, epochs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sched(kind: ScheduleKind, warmup: usize, spe: usize, epochs: usize) -> LrSchedule {
        LrSchedule {
            base: 1e-3,
            warmup_steps: warmup,
            kind,
            steps_per_epoch: spe,
            epochs,
        }
    }

    #[test]
    fn paper_schedule_follows_the_reference_epochs() {
        let want = |e: usize| match e {
            0..=9 => 1e-4,
            10..=19 => 3e-5,
            20..=29 => 1e-5,
            30..=39 => 3e-6,
            _ => 1e-6,
        };
        // 7 steps an epoch, 50 epochs, no warm-up: the rate of every step is its epoch's.
        let s = LrSchedule {
            base: 1e-4,
            ..sched(ScheduleKind::Paper, 0, 7, 50)
        };
        for step in 0..s.total_steps() {
            let e = step / 7;
            assert!((s.rate(step) - want(e)).abs() < 1e-15, "step {step}");
        }
        // A short run with the paper schedule stays at the base rate: the reference's epochs.
        let short = LrSchedule {
            base: 1e-4,
            ..sched(ScheduleKind::Paper, 0, 100, 5)
        };
        assert_eq!(short.rate(499), 1e-4);
    }

    #[test]
    fn scaled_schedule_matches_the_old_table() {
        for e in 0..50 {
            let got = learning_rate(1e-4, e, 50);
            assert!(
                (got - 1e-4 * paper_multiplier(e)).abs() < 1e-15,
                "epoch {e}"
            );
        }
        assert_eq!(lr_multiplier(1, 3), 0.3);
        assert_eq!(lr_multiplier(2, 3), 0.03);
        assert_eq!(lr_multiplier(9, 10), 0.01);
        assert_eq!(lr_multiplier(20, 10), 0.01);
    }

    #[test]
    fn warm_up_is_linear_then_reaches_the_base() {
        let s = sched(ScheduleKind::Short, 10, 100, 10);
        assert!((s.rate(0) - 1e-4).abs() < 1e-15);
        assert!((s.rate(4) - 5e-4).abs() < 1e-15);
        assert_eq!(s.rate(9), 1e-3);
        assert_eq!(s.rate(10), 1e-3);
        // The warm-up multiplies the paper shape too.
        let p = sched(ScheduleKind::Paper, 4, 1, 50);
        assert!((p.rate(1) - 0.5e-3).abs() < 1e-15);
    }

    #[test]
    fn short_schedule_is_constant_then_decays_to_the_floor() {
        let s = sched(ScheduleKind::Short, 0, 100, 10); // 1000 steps, decay from step 600
        assert_eq!(s.rate(0), 1e-3);
        assert_eq!(s.rate(599), 1e-3);
        assert_eq!(s.rate(600), 1e-3);
        let mid = s.rate(600 + 999 / 2 - 300);
        assert!(mid < 1e-3 && mid > 1e-5, "{mid}");
        assert!((s.rate(999) - 1e-5).abs() < 1e-15);
        // Halfway through the decay: halfway between the base and the floor.
        let half = short_multiplier(600 + 200 - 1, 1000);
        let u = (799.0 - 600.0) / 399.0;
        let want = 0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * u).cos());
        assert!((half - want).abs() < 1e-12);
        assert_eq!(short_multiplier(0, 1), 1.0);
    }

    #[test]
    fn cosine_schedule_decays_from_the_first_step_to_the_floor() {
        let s = sched(ScheduleKind::Cosine, 0, 100, 10); // 1000 steps
        assert_eq!(s.rate(0), 1e-3);
        assert!(s.rate(1) < 1e-3);
        // Halfway: halfway between the base and the floor.
        let half = s.rate(999 / 2) / 1e-3;
        let u = (999 / 2) as f64 / 999.0;
        let want = 0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * u).cos());
        assert!((half - want).abs() < 1e-12, "{half} {want}");
        assert!((half - 0.505).abs() < 0.01, "{half}");
        assert!((s.rate(999) - 1e-5).abs() < 1e-15);
        // Past the end it stays at the floor; the warm-up multiplies the first steps.
        assert!((s.rate(5000) - 1e-5).abs() < 1e-15);
        let w = sched(ScheduleKind::Cosine, 10, 100, 10);
        assert!((w.rate(4) - 5e-4 * decay_multiplier(4, 1000, 0.0)).abs() < 1e-15);
        assert_eq!(ScheduleKind::default(), ScheduleKind::Cosine);
    }

    #[test]
    fn names_round_trip_and_bad_numbers_are_refused() {
        for n in ScheduleKind::NAMES {
            assert_eq!(n.parse::<ScheduleKind>().unwrap().name(), n);
        }
        assert!("linear".parse::<ScheduleKind>().is_err());
        for bad in [0.0, -1e-3, f64::NAN, 2.0] {
            let s = LrSchedule {
                base: bad,
                ..sched(ScheduleKind::Short, 0, 1, 1)
            };
            assert!(s.validate().is_err(), "{bad}");
        }
    }

    proptest! {
        #[test]
        fn after_the_warm_up_rates_never_increase(
            kind in prop_oneof![Just(ScheduleKind::Paper), Just(ScheduleKind::Cosine), Just(ScheduleKind::Short), Just(ScheduleKind::Scaled)],
            warm in 0usize..50, spe in 1usize..40, epochs in 1usize..60, step in 0usize..2000,
        ) {
            let s = sched(kind, warm, spe, epochs);
            let r = s.rate(step);
            prop_assert!(r > 0.0 && r <= 1e-3 + 1e-18);
            if step >= warm {
                prop_assert!(s.rate(step + 1) <= r + 1e-18);
            }
        }
    }
}
