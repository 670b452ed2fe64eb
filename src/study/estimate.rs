//! The train and evaluate stages: `estimator::train` on the generated training set, then
//! `estimator::infer::estimate_split` of every requested variant on a test split, written as
//! BOP19 results files (one per variant). In-process; no subprocess, no network download.
//!
//! This module only translates the study recipe into the estimator's configurations; it never
//! scores (that is `super::score`).

use std::path::Path;

use anyhow::Context;
use bico_dataset::bop::{self, Dataset};
use bico_estimator::infer::{estimate_split, InferOptions, Variant};
use bico_estimator::run::load_run;
use bico_estimator::train::{train as train_network, NetSize, TrainConfig};

use super::recipe::{derive_seed, StudyRecipe};

/// Trains the study's network on `data` (split `train_pbr`) into `run_dir` (resumable: the
/// trainer continues from `run_dir/last.ckpt`).
pub fn train(s: &StudyRecipe, data: &Path, run_dir: &Path) -> anyhow::Result<()> {
    train_with(s, data, run_dir, s.train.epochs, s.train_seed())
}

/// [`train`] with the epochs and seed given (the `[real]` section's network).
pub fn train_with(
    s: &StudyRecipe,
    data: &Path,
    run_dir: &Path,
    epochs: usize,
    seed: u64,
) -> anyhow::Result<()> {
    let mut cfg = TrainConfig::new(data, run_dir);
    cfg.net = match s.train.config.as_str() {
        "paper" => NetSize::Paper,
        _ => NetSize::Small,
    };
    if s.train.points.is_some() || s.train.geo_scale.is_some() {
        let mut net = cfg.net_config(1);
        if let Some(p) = s.train.points {
            net.n_points = p;
            net.m_points = p;
            net.k_points = (p / 2).max(1);
        }
        if let Some(g) = s.train.geo_scale {
            net.geo_scale = g;
        }
        cfg.net = NetSize::Custom(Box::new(net));
    }
    cfg.epochs = epochs;
    cfg.batch = s.train.batch;
    cfg.seed = seed;
    cfg.crop = Some(s.train.crop);
    cfg.split = "train_pbr".into();
    cfg.base_lr = s.train.lr;
    cfg.warmup_steps = s.train.warmup_steps;
    cfg.schedule = s.train.schedule;
    cfg.sym_rule = s.train.sym_rule;
    cfg.val_every = s.train.val_every;
    cfg.max_val = s.train.max_val;
    cfg.threads = s.train.threads;
    let bar = indicatif::ProgressBar::hidden();
    let progress = crate::commands::train::train_progress(&bar);
    let summary = train_network(&cfg, &progress)
        .with_context(|| format!("training on {} into {}", data.display(), run_dir.display()))?;
    bar.finish_and_clear();
    eprintln!(
        "study: trained {} epochs on {} instances ({} skipped), {:.1} instances/s",
        summary.epochs_run, summary.instances, summary.skipped, summary.instances_per_s
    );
    Ok(())
}

/// The recipe's variants, parsed.
pub fn variants(s: &StudyRecipe) -> anyhow::Result<Vec<Variant>> {
    s.evaluate
        .variants
        .iter()
        .map(|v| {
            v.parse::<Variant>()
                .map_err(|e| anyhow::anyhow!("evaluate.variants: {e}"))
        })
        .collect()
}

/// Estimates every instance of `split` of dataset `dir` with every variant and writes
/// `out_dir/<variant>.csv` (BOP19 results; a failure is a missing line).
pub fn estimate(
    s: &StudyRecipe,
    dir: &Path,
    split: &str,
    run_dir: &Path,
    out_dir: &Path,
) -> anyhow::Result<()> {
    let ds = Dataset::open(dir).with_context(|| format!("opening {}", dir.display()))?;
    let opts = InferOptions {
        seed: derive_seed(s.eval_seed(), split),
        ..InferOptions::default()
    };
    let vars = variants(s)?;
    let needs_net = vars.iter().any(|v| v.method.needs_net());
    let loaded = if needs_net {
        Some(
            load_run(run_dir, &opts.device)
                .with_context(|| format!("loading {}", run_dir.display()))?,
        )
    } else {
        None
    };
    let run = loaded.as_ref().map(|(m, n)| (m, n));
    let result = estimate_split(&ds, split, run, &vars, &opts, &mut |_, _| {})
        .with_context(|| format!("estimating split {split} of {}", dir.display()))?;
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    for (name, ve) in s.evaluate.variants.iter().zip(&result.variants) {
        let f = out_dir.join(format!("{name}.csv"));
        bop::write_results(&f, &ve.estimates)
            .with_context(|| format!("writing {}", f.display()))?;
        if ve.failures > 0 {
            eprintln!(
                "study: {split}: {name}: {} of {} instances failed",
                ve.failures, result.instances
            );
        }
    }
    Ok(())
}
