//! `bico bench overfit`: the issue-6 overfitting check at full size, as a benchmark. It
//! generates a few frames of one built-in object (one instance a frame, no distractors, no
//! occlusion targeting, the tabletop recipe's camera and sensor noise), trains the `small`
//! network on them with validation on the same instances, and reports the wall time and epoch
//! at which the mean ADD-S first falls under the goal (1 cm by default).
//!
//! One training run of `--epochs` epochs, so the step schedule spans the whole run (training in
//! resumed chunks would restart the schedule's arithmetic at every chunk and leave the rate at
//! 1 % of the base after the first few); the run is not cut short at the goal, whose first
//! epoch is read from the per-epoch validation. One instance per step (the default) gives the few
//! instances many optimiser steps per epoch.
//!
//! This is a capacity check (can the network fit what it sees), never a generalisation result;
//! it prints figures and never asserts a timing.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use bico_estimator::train::{train, NetSize, TrainConfig, TrainEvent, ValMetrics, ValSource};
use bico_generator::job::{self, JobOptions};
use bico_generator::recipe::{ObjectSpec, Recipe};

/// Settings of the overfit benchmark.
#[derive(Debug, Clone)]
pub struct OverfitArgs {
    /// Built-in object name.
    pub object: String,
    /// Generated frames (one instance each).
    pub frames: u32,
    /// Epochs of the run (the learning-rate schedule spans them).
    pub epochs: usize,
    /// Instances per optimiser step.
    pub batch: usize,
    /// Base learning rate.
    pub lr: f64,
    /// Goal on the mean ADD-S, metres.
    pub goal_m: f64,
    /// Work folder, kept (default: a folder under the system temp folder, deleted at the end).
    pub work: Option<PathBuf>,
    /// Seed of the generated frames and of training.
    pub seed: u64,
}

fn tabletop() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/tabletop.toml")
}

/// Runs the benchmark and prints one line per check and a final summary line.
pub fn run(a: &OverfitArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(a.frames > 0, "--frames must be at least 1");
    anyhow::ensure!(
        a.epochs > 0 && a.batch > 0,
        "--epochs and --batch must be at least 1"
    );
    anyhow::ensure!(
        a.lr.is_finite() && a.lr > 0.0,
        "--lr must be a positive number, not {}",
        a.lr
    );
    let (work, remove) = match &a.work {
        Some(w) => (w.clone(), false),
        None => (
            std::env::temp_dir().join(format!("bico-overfit-{}", std::process::id())),
            true,
        ),
    };
    let result = run_in(a, &work, true);
    if remove {
        let _ = std::fs::remove_dir_all(&work);
    }
    let o = result?;
    if let Some(b) = &o.best {
        println!(
            "overfit: best epoch {}: mean ADD(-S) {:.4} m (ADD for a non-symmetric object), ADD-S {:.4} m, \
             ADD(-S) < 0.1 d {:.0} %, median rotation error {:.1} deg (symmetric: {:.1}), ADD-S AUC {:.1}, \
             {:.0} s, {:.1} instances/s",
            b.epoch + 1,
            b.add_s_mean,
            b.adds_mean,
            100.0 * b.pose_reg.add_s_lt_01d,
            b.pose_reg.nonsym_rot_med_deg,
            b.pose_reg.sym_rot_med_deg,
            b.adds_auc,
            o.seconds,
            o.instances_per_s
        );
    }
    match o.first_hit {
        Some((epoch, secs, adds)) => println!(
            "overfit: ADD-S {adds:.4} m < {:.3} m first at epoch {epoch} after {secs:.0} s of training ({:.1} instances/s)",
            a.goal_m, o.instances_per_s
        ),
        None => println!(
            "overfit: ADD-S goal {:.3} m not reached in {} epochs ({:.0} s)",
            a.goal_m, a.epochs, o.seconds
        ),
    }
    Ok(ExitCode::SUCCESS)
}

/// What one overfitting run reached.
#[derive(Debug, Clone)]
struct Outcome {
    /// (1-based epoch, seconds of training, mean ADD-S) of the first epoch under the goal.
    first_hit: Option<(usize, f64, f64)>,
    /// The best validated epoch.
    best: Option<ValMetrics>,
    /// Training wall time, seconds.
    seconds: f64,
    /// Training throughput.
    instances_per_s: f64,
}

/// Generates the frames into `work/data` and trains into `work/run`; prints a line every ten
/// epochs when `verbose`.
fn run_in(a: &OverfitArgs, work: &Path, verbose: bool) -> anyhow::Result<Outcome> {
    let file = tabletop();
    let mut r = Recipe::load(&file).with_context(|| format!("loading {}", file.display()))?;
    r.objects = vec![ObjectSpec {
        object: a.object.clone(),
        obj_id: Some(1),
        scale: 1.0,
        symmetries: None,
    }];
    r.frames = a.frames;
    r.seed = a.seed;
    r.split = "train_pbr".into();
    r.compose.instances = [1, 1];
    r.compose.distractors = [0, 0];
    r.compose.occlusion = None;
    r.sensor.noise_levels.clear();
    let data = work.join("data");
    let t_gen = Instant::now();
    let mut opts = JobOptions::new(&data);
    opts.jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    job::run(&r, &file, &opts, &|_| {})
        .with_context(|| format!("generating {} frames into {}", a.frames, data.display()))?;
    if verbose {
        println!(
            "overfit: {} frames of {} generated in {:.1} s",
            a.frames,
            a.object,
            t_gen.elapsed().as_secs_f64()
        );
    }

    let mut cfg = TrainConfig::new(&data, work.join("run"));
    cfg.net = NetSize::Small;
    cfg.split = "train_pbr".into();
    cfg.val = ValSource::Training;
    cfg.crop = Some(64);
    cfg.augment = false;
    cfg.batch = a.batch;
    cfg.base_lr = a.lr;
    cfg.epochs = a.epochs;
    cfg.seed = a.seed;
    // Judged on PoseReg (ADD and rotation error); the point-pair branches would only slow
    // every epoch's validation.
    cfg.val_full = false;
    let first_hit: RefCell<Option<(usize, f64, f64)>> = RefCell::new(None);
    let t0 = Instant::now();
    let progress = |e: TrainEvent| {
        if let TrainEvent::EpochEnd {
            epoch,
            val: Some(v),
            ..
        } = e
        {
            let secs = t0.elapsed().as_secs_f64();
            if verbose && epoch % 10 == 9 {
                println!(
                    "overfit: epoch {}: mean ADD {:.4} m (ADD-S {:.4} m, met by a random rotation on \
                     a mug), ADD < 0.1 d {:.0} %, median rotation error {:.1} deg, {secs:.0} s",
                    epoch + 1,
                    v.add_s_mean,
                    v.adds_mean,
                    100.0 * v.pose_reg.add_s_lt_01d,
                    v.pose_reg.nonsym_rot_med_deg
                );
            }
            let mut hit = first_hit.borrow_mut();
            if hit.is_none() && v.adds_mean < a.goal_m {
                *hit = Some((epoch + 1, secs, v.adds_mean));
            }
        }
    };
    let s = train(&cfg, &progress).with_context(|| format!("training on {}", data.display()))?;
    let first_hit = *first_hit.borrow();
    Ok(Outcome {
        first_hit,
        best: s.best,
        seconds: t0.elapsed().as_secs_f64(),
        instances_per_s: s.instances_per_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The issue-6 overfitting check at CI size: the `small` network on 4 generated frames of
    /// the mug, one instance per optimiser step, validated on themselves, must bring the mean
    /// PoseReg ADD-S under 1 cm. `bico bench overfit` runs the full-size version (8 frames).
    #[test]
    fn small_network_overfits_a_few_generated_frames_to_under_a_centimetre() {
        let work = tempfile::tempdir().unwrap();
        let a = OverfitArgs {
            object: "mug".into(),
            frames: 4,
            epochs: EPOCHS,
            batch: 1,
            lr: 1e-3,
            goal_m: 0.01,
            work: None,
            seed: 3,
        };
        let o = run_in(&a, work.path(), false).unwrap();
        let best = o.best.expect("validated every epoch");
        eprintln!("overfit test: {o:?}");
        assert!(
            o.first_hit.is_some(),
            "mean ADD-S still {:.4} m at the best of {EPOCHS} epochs",
            best.adds_mean
        );
        assert!(best.adds_mean < 0.01, "best mean ADD-S {}", best.adds_mean);
    }

    const EPOCHS: usize = 200;
}
