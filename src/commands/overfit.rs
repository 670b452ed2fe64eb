//! `bico bench overfit`: the issue-6 overfitting check at full size, as a benchmark. It
//! generates a few frames of one built-in object (one instance a frame, no distractors, no
//! occlusion targeting, the tabletop recipe's camera and sensor noise), trains the `small`
//! network on them with validation on the same instances, and reports the wall time and epoch
//! at which the mean ADD-S first falls under the goal (1 cm by default).
//!
//! This is a capacity check (can the network fit what it sees), never a generalisation result;
//! it prints figures and never asserts a timing.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use bico_estimator::train::{train, NetSize, TrainConfig, TrainEvent, ValSource};
use bico_generator::job::{self, JobOptions};
use bico_generator::recipe::{ObjectSpec, Recipe};

/// Settings of the overfit benchmark.
#[derive(Debug, Clone)]
pub struct OverfitArgs {
    /// Built-in object name.
    pub object: String,
    /// Generated frames (one instance each).
    pub frames: u32,
    /// Give up after this many epochs.
    pub max_epochs: usize,
    /// Epochs per training call between checks (resumed from last.ckpt).
    pub chunk: usize,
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
        a.chunk > 0 && a.max_epochs > 0,
        "--chunk and --max-epochs must be at least 1"
    );
    let (work, remove) = match &a.work {
        Some(w) => (w.clone(), false),
        None => (
            std::env::temp_dir().join(format!("bico-overfit-{}", std::process::id())),
            true,
        ),
    };
    let result = run_in(a, &work);
    if remove {
        let _ = std::fs::remove_dir_all(&work);
    }
    result
}

fn run_in(a: &OverfitArgs, work: &Path) -> anyhow::Result<ExitCode> {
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
    println!(
        "overfit: {} frames of {} generated in {:.1} s",
        a.frames,
        a.object,
        t_gen.elapsed().as_secs_f64()
    );

    let mut cfg = TrainConfig::new(&data, work.join("run"));
    cfg.net = NetSize::Small;
    cfg.split = "train_pbr".into();
    cfg.val = ValSource::Training;
    cfg.crop = Some(64);
    cfg.augment = false;
    cfg.batch = (a.frames as usize).clamp(1, 8);
    cfg.base_lr = 1e-3;
    cfg.seed = a.seed;
    let first_hit: RefCell<Option<(usize, f64, f64)>> = RefCell::new(None);
    let t0 = Instant::now();
    let progress = |e: TrainEvent| {
        if let TrainEvent::EpochEnd {
            epoch,
            val: Some(v),
            ..
        } = e
        {
            let mut hit = first_hit.borrow_mut();
            if hit.is_none() && v.adds_mean < a.goal_m {
                *hit = Some((epoch, t0.elapsed().as_secs_f64(), v.adds_mean));
            }
        }
    };
    let mut epochs = 0;
    let mut rate = 0.0;
    while epochs < a.max_epochs && first_hit.borrow().is_none() {
        epochs = (epochs + a.chunk).min(a.max_epochs);
        cfg.epochs = epochs;
        let s =
            train(&cfg, &progress).with_context(|| format!("training on {}", data.display()))?;
        rate = s.instances_per_s;
        if let Some(b) = &s.best {
            println!(
                "overfit: epoch {epochs}: best mean ADD-S {:.4} m, ADD-S AUC {:.1}, {:.0} s, {:.1} instances/s",
                b.adds_mean,
                b.adds_auc,
                t0.elapsed().as_secs_f64(),
                rate
            );
        }
    }
    match *first_hit.borrow() {
        Some((epoch, secs, adds)) => println!(
            "overfit: ADD-S {:.4} m < {:.3} m at epoch {epoch} after {secs:.0} s of training ({rate:.1} instances/s)",
            adds, a.goal_m
        ),
        None => println!(
            "overfit: ADD-S goal {:.3} m not reached in {epochs} epochs ({:.0} s)",
            a.goal_m,
            t0.elapsed().as_secs_f64()
        ),
    }
    Ok(ExitCode::SUCCESS)
}
