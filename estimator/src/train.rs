//! Training BiCo-Net (the paper's §3.4 losses, its training set-up): the loop ([`fit`]) over
//! any [`TrainData`], with Adam, a per-step learning-rate schedule with warm-up
//! ([`schedule`]: the reference's step decays, or a warm-up / constant / cosine schedule for
//! short CPU runs), gradient accumulation, two rules for symmetric objects, validation of
//! PoseReg and the full pipeline every `val_every` steps and at every epoch's end
//! ([`validate`]), `RUN/best.ckpt` chosen on epoch-end validation, `RUN/last.ckpt` (weights and
//! Adam state) for resuming, and the CSV logs ([`logs`]).
//!
//! Symmetric objects ([`SymRule`]):
//! - `nearest` (default): from the first step, each branch is supervised against the
//!   ground-truth-equivalent pose (from the `models_info.json` symmetries) nearest its current
//!   prediction ([`symmetry`]);
//! - `mean`: the reference `loss.py` rule: from the second epoch (index 1) on, the pose loss is
//!   ADD-S and the BCM-S / BCM-M targets are built from the detached mean predicted pose
//!   R̄ = (1/N) Σ R(q_i) (element-wise, not re-orthonormalised), t̄ = (1/N) Σ (p_i + Δ_i).
//!
//! This module must never read the test split for validation, never draw an unseeded random
//! number, and never leave a partial file in the run folder.

pub mod bench;
pub mod bop;
pub mod data;
pub mod fit;
pub mod init;
pub mod logs;
pub mod loss;
pub mod schedule;
pub mod step;
pub mod symmetry;
pub mod validate;

use std::path::PathBuf;

pub use bop::{train, NetSize, TrainConfig, ValSource};
pub use data::{Item, SyntheticData, TrainData};
pub use fit::{fit, EpochRecord, FitConfig, BEST_CKPT, LAST_CKPT, LOG_CSV, VAL_CSV};
pub use schedule::{learning_rate, lr_multiplier, LrSchedule, ScheduleKind};
pub use symmetry::SymRule;
pub use validate::ValMetrics;

use crate::net::CheckpointError;
use crate::sample::BatchError;
use loss::LossTerms;

/// What the trainer reports while it runs (for a progress bar or the study's log).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrainEvent {
    /// Before the first step.
    Start {
        /// First epoch to run (> 0 when resuming).
        start_epoch: usize,
        /// Total epochs.
        epochs: usize,
        /// Optimiser steps per epoch.
        steps_per_epoch: usize,
        /// Training instances.
        train_instances: usize,
        /// Validation instances used per epoch.
        val_instances: usize,
    },
    /// After each optimiser step.
    Step {
        /// 0-based epoch.
        epoch: usize,
        /// 0-based step within the epoch.
        step: usize,
        /// Steps in the epoch.
        steps: usize,
        /// Instances in this step (skipped ones excluded).
        instances: usize,
        /// Instance-weighted mean loss terms of the step.
        terms: LossTerms,
        /// Learning rate.
        lr: f64,
    },
    /// After a mid-epoch validation point (every `val_every` steps).
    Validation {
        /// Its summary.
        val: ValMetrics,
    },
    /// After each epoch's validation and checkpoints.
    EpochEnd {
        /// 0-based epoch.
        epoch: usize,
        /// Instances trained on.
        instances: usize,
        /// Instances skipped for lack of usable depth.
        skipped: usize,
        /// Validation summary (`None` without validation data).
        val: Option<ValMetrics>,
        /// This epoch became `best.ckpt`.
        best: bool,
    },
}

/// The outcome of a (possibly resumed) run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrainSummary {
    /// First epoch run in this call.
    pub start_epoch: usize,
    /// Total epochs of the run.
    pub epochs: usize,
    /// Epochs run in this call.
    pub epochs_run: usize,
    /// Instances trained on in this call (counting repeats over epochs).
    pub instances: usize,
    /// Training instances skipped for lack of usable depth, over all epochs of this call.
    pub skipped: usize,
    /// Best epoch (0-based) over the whole run.
    pub best_epoch: Option<usize>,
    /// Its validation metrics.
    pub best: Option<ValMetrics>,
    /// Validation of the last epoch run.
    pub last_val: Option<ValMetrics>,
    /// Loss terms of the last step.
    pub last_terms: Option<LossTerms>,
    /// Wall time of this call, seconds.
    pub seconds: f64,
    /// Training throughput: instances per second of optimiser steps (loading and validation
    /// excluded).
    pub instances_per_s: f64,
}

/// A failed or stopped training run. Every variant names the file or the instances.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A log file of the run folder could not be parsed (on resume).
    #[error("{path}: line {line}: {what}")]
    Log {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What was wrong.
        what: String,
    },
    /// Saving or loading a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The stored optimiser state could not be re-applied on resume.
    #[error("{path}: optimiser state: {what}")]
    Resume {
        /// The checkpoint.
        path: PathBuf,
        /// burn's message.
        what: String,
    },
    /// The loss became NaN or infinite; the run folder keeps the last completed epoch.
    #[error("non-finite loss at epoch {epoch}, step {step}, instances [{}]: {terms:?}", instances.join(", "))]
    NonFinite {
        /// 0-based epoch.
        epoch: usize,
        /// 0-based step within the epoch.
        step: usize,
        /// The instances of the offending micro-batch (split/scene/image/gt ids).
        instances: Vec<String>,
        /// The terms read back.
        terms: LossTerms,
    },
    /// A malformed batch (a data-source bug).
    #[error("batch of [{}]: {source}", instances.join(", "))]
    Batch {
        /// Its instances.
        instances: Vec<String>,
        /// What was wrong.
        source: BatchError,
    },
    /// An invalid option.
    #[error("training config: {0}")]
    Config(String),
    /// No training instance to train on.
    #[error("no training instances")]
    NoInstances,
    /// Sampling an instance failed (names the file or the instance).
    #[error(transparent)]
    Sample(#[from] crate::sample::SampleError),
    /// Reading or writing `run.json` failed (names the file).
    #[error(transparent)]
    Run(#[from] crate::run::RunError),
}

#[cfg(test)]
mod tests;
