//! The training loop proper, independent of where instances come from: seeded shuffling,
//! micro-batches with gradient accumulation, the step schedule, the NaN guard, validation every
//! epoch, the best and last checkpoints, the CSV logs, and resuming from `RUN/last.ckpt`.
//!
//! Randomness: the initial weights come from [`super::init::seeded_network`], the epoch order
//! from ChaCha8 (seed, epoch), each instance's augmentation from a seed mixed from (seed, epoch,
//! index), and burn's global RNG (dropout) is reseeded before every step, so a run is a function
//! of its seed, and a resumed run repeats the epochs an uninterrupted one would run. This module
//! must never read datasets itself or write outside the run folder.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::Device;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::loss::LossTerms;
use crate::net::{load_checkpoint, save_checkpoint, BicoNet, BicoNetConfig};
use crate::train_step::{adam, train_step_accumulated, Batch, StepError};

use super::data::{group_by_size, stack, Item, TrainData};
use super::logs::{self, StepRow};
use super::schedule::learning_rate;
use super::validate::{evaluate_batch, InstanceErrors, ValMetrics};
use super::{TrainError, TrainEvent, TrainSummary};

pub use crate::run::{BEST_CKPT, LAST_CKPT, LOG_CSV, VAL_CSV};

/// What the loop needs besides the data.
#[derive(Debug, Clone)]
pub struct FitConfig {
    /// Network sizes (a resumed run must match the checkpoint's).
    pub net: BicoNetConfig,
    /// Total epochs of the run (the schedule is scaled to it).
    pub epochs: usize,
    /// Instances per micro-batch (forward/backward together).
    pub batch: usize,
    /// Micro-batches whose gradients are summed before each Adam step.
    pub accum: usize,
    /// Seed of everything random.
    pub seed: u64,
    /// Learning rate of the first fifth of the run (1e-4 in the reference).
    pub base_lr: f64,
    /// At most this many validation instances per epoch (evenly spread; 0 = all).
    pub max_val: usize,
    /// The run folder (created if missing).
    pub out: PathBuf,
    /// Epochs already completed (from `run.json`): resume from `last.ckpt` when > 0.
    pub start_epoch: usize,
}

/// Passed to the end-of-epoch hook (which writes `run.json`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochRecord {
    /// Epochs completed so far (the next run starts here).
    pub completed: usize,
    /// Best epoch so far (0-based).
    pub best_epoch: Option<usize>,
    /// Its validation metrics (`None` without validation data).
    pub best: Option<ValMetrics>,
}

/// splitmix64 of three words: decorrelated seeds for (seed, epoch, index).
pub fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut z = seed
        .wrapping_add(a.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add(b.wrapping_mul(0xD1B5_4A32_D192_ED03));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The order of the training instances in `epoch`: a Fisher–Yates shuffle from ChaCha8.
pub fn epoch_order(len: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, epoch as u64, 0x5348_5546));
    let mut v: Vec<usize> = (0..len).collect();
    for i in (1..len).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
    v
}

/// Evenly spread validation indices, at most `max` of them (all when `max` is 0).
fn val_indices(len: usize, max: usize) -> Vec<usize> {
    if max == 0 || len <= max {
        return (0..len).collect();
    }
    (0..max).map(|i| i * len / max).collect()
}

fn load_all<F>(indices: &[usize], load: F) -> Result<(Vec<Item>, usize), TrainError>
where
    F: Fn(usize) -> Result<Option<Item>, TrainError> + Sync,
{
    let loaded: Vec<Option<Item>> = indices
        .par_iter()
        .map(|&i| load(i))
        .collect::<Result<_, _>>()?;
    let skipped = loaded.iter().filter(|x| x.is_none()).count();
    Ok((loaded.into_iter().flatten().collect(), skipped))
}

/// Stacks the groups into micro-batches, setting the ADD-S flag of symmetric objects from
/// epoch 1 on (estimator-spec §4: epoch 0 is the warm-up with plain ADD and GT targets).
fn micro_batches(items: &[Item], groups: &[Vec<usize>], epoch: usize) -> Vec<Batch> {
    groups
        .iter()
        .filter_map(|g| {
            let parts: Vec<&Batch> = g.iter().map(|&i| &items[i].batch).collect();
            let mut b = stack(&parts)?;
            b.adds = g
                .iter()
                .flat_map(|&i| {
                    let sym = items[i].symmetric && epoch >= 1;
                    std::iter::repeat_n(sym, items[i].batch.batch)
                })
                .collect();
            Some(b)
        })
        .collect()
}

fn weighted_mean(terms: &[LossTerms], weights: &[usize]) -> LossTerms {
    let w: f32 = weights.iter().sum::<usize>().max(1) as f32;
    let mut m = LossTerms::default();
    for (t, &k) in terms.iter().zip(weights) {
        let k = k as f32 / w;
        m.total += k * t.total;
        m.pose += k * t.pose;
        m.bcm_s += k * t.bcm_s;
        m.bcm_m += k * t.bcm_m;
        m.normal_s += k * t.normal_s;
        m.normal_m += k * t.normal_m;
    }
    m
}

/// Validates `model` (inference device) on the chosen validation instances.
fn validate(
    model: &BicoNet,
    data: &dyn TrainData,
    indices: &[usize],
    batch: usize,
    epoch: usize,
    device: &Device,
) -> Result<ValMetrics, TrainError> {
    let t0 = Instant::now();
    let (items, skipped) = load_all(indices, |i| data.val_item(i))?;
    let mut errors: Vec<InstanceErrors> = Vec::with_capacity(items.len());
    for g in group_by_size(&items, batch) {
        let parts: Vec<&Batch> = g.iter().map(|&i| &items[i].batch).collect();
        let Some(b) = stack(&parts) else { continue };
        let sym: Vec<bool> = g.iter().map(|&i| items[i].symmetric).collect();
        let e = evaluate_batch(model, &b, &sym, device).map_err(|source| TrainError::Batch {
            instances: g.iter().map(|&i| items[i].label.clone()).collect(),
            source,
        })?;
        errors.extend(e);
    }
    // Skipped validation instances count as failures, as in the evaluation scripts.
    let fail = InstanceErrors {
        add: f64::INFINITY,
        adds: f64::INFINITY,
        add_s: f64::INFINITY,
    };
    errors.extend(std::iter::repeat_n(fail, skipped));
    Ok(ValMetrics::from_errors(
        epoch,
        &errors,
        skipped,
        t0.elapsed().as_secs_f64(),
    ))
}

fn best_of(rows: &[ValMetrics]) -> Option<ValMetrics> {
    rows.iter().copied().fold(None, |best, v| match best {
        Some(b) if !v.better_than(&b) => Some(b),
        _ => Some(v),
    })
}

fn ckpt_err(path: &Path) -> impl Fn(burn::store::RecordError) -> TrainError + '_ {
    move |e| TrainError::Resume {
        path: path.to_path_buf(),
        what: e.to_string(),
    }
}

/// Runs (or resumes) training of `cfg.net` on `data`, writing `best.ckpt`, `last.ckpt`,
/// `log.csv` and `val.csv` in `cfg.out`, calling `on_epoch` after each completed epoch (after the
/// files are written) and `progress` along the way.
///
/// A non-finite loss stops the run with [`TrainError::NonFinite`] naming the instances of the
/// micro-batch; the files keep the last completed epoch. Without validation instances every
/// epoch counts as the best (best.ckpt = last weights).
pub fn fit(
    cfg: &FitConfig,
    data: &dyn TrainData,
    progress: &dyn Fn(TrainEvent),
    on_epoch: &mut dyn FnMut(&EpochRecord) -> Result<(), TrainError>,
) -> Result<TrainSummary, TrainError> {
    if cfg.epochs == 0 || cfg.batch == 0 || cfg.accum == 0 {
        return Err(TrainError::Config(
            "epochs, batch and accum must be positive".into(),
        ));
    }
    cfg.net.validate().map_err(TrainError::Config)?;
    if data.train_len() == 0 {
        return Err(TrainError::NoInstances);
    }
    std::fs::create_dir_all(&cfg.out).map_err(|source| TrainError::Io {
        path: cfg.out.clone(),
        source,
    })?;
    let cpu = Device::flex();
    let ad = Device::flex().autodiff();
    let (last_path, best_path) = (cfg.out.join(LAST_CKPT), cfg.out.join(BEST_CKPT));
    let (log_path, val_path) = (cfg.out.join(LOG_CSV), cfg.out.join(VAL_CSV));

    let start = cfg.start_epoch.min(cfg.epochs);
    let (mut model, mut optim, mut log_rows, mut val_rows): (BicoNet, ModuleOptimizer, _, _) =
        if start > 0 {
            let ck = load_checkpoint(&last_path, Some(&cfg.net), &ad)?;
            // Re-wrap the stored Adam state in the reference Adam (ε = 1e-8).
            let optim = match ck.optimizer {
                Some(o) => {
                    let bytes = o.into_bytes().map_err(ckpt_err(&last_path))?;
                    adam().from_bytes(bytes).map_err(ckpt_err(&last_path))?
                }
                None => adam(),
            };
            (
                ck.model,
                optim,
                logs::read_log(&log_path, start)?,
                logs::read_val(&val_path, start)?,
            )
        } else {
            let m = super::init::seeded_network(&cfg.net, cfg.seed, &cpu)
                .to_device(&ad)
                .train();
            (m, adam(), Vec::new(), Vec::new())
        };

    let per_step = cfg.batch * cfg.accum;
    let steps = data.train_len().div_ceil(per_step);
    let val_idx = val_indices(data.val_len(), cfg.max_val);
    progress(TrainEvent::Start {
        start_epoch: start,
        epochs: cfg.epochs,
        steps_per_epoch: steps,
        train_instances: data.train_len(),
        val_instances: val_idx.len(),
    });
    let t_run = Instant::now();
    let mut summary = TrainSummary {
        start_epoch: start,
        epochs: cfg.epochs,
        ..TrainSummary::default()
    };
    let mut best = best_of(&val_rows);
    let mut best_epoch = best.map(|b| b.epoch);
    let mut step_seconds = 0.0;

    for epoch in start..cfg.epochs {
        let lr = learning_rate(cfg.base_lr, epoch, cfg.epochs);
        let order = epoch_order(data.train_len(), cfg.seed, epoch);
        let mut skipped = 0usize;
        let mut trained = 0usize;
        for (step, chunk) in order.chunks(per_step).enumerate() {
            let (items, sk) = load_all(chunk, |i| {
                data.train_item(i, mix(cfg.seed, epoch as u64 + 1, i as u64))
            })?;
            skipped += sk;
            if items.is_empty() {
                continue;
            }
            let groups = group_by_size(&items, cfg.batch);
            let micro = micro_batches(&items, &groups, epoch);
            ad.seed(mix(cfg.seed, epoch as u64 + 1, 0xD0_0000 + step as u64));
            let t0 = Instant::now();
            let (m, r) = train_step_accumulated(model, &mut optim, &micro, lr, &ad);
            model = m;
            let labels = |g: usize| -> Vec<String> {
                groups
                    .get(g)
                    .map(|g| g.iter().map(|&i| items[i].label.clone()).collect())
                    .unwrap_or_default()
            };
            let terms = match r {
                Ok(t) => t,
                Err(StepError::NonFinite { index, terms }) => {
                    logs::write(&log_path, &logs::log_csv(&log_rows))?;
                    return Err(TrainError::NonFinite {
                        epoch,
                        step,
                        instances: labels(index),
                        terms,
                    });
                }
                Err(StepError::Batch(source)) => {
                    return Err(TrainError::Batch {
                        instances: items.iter().map(|i| i.label.clone()).collect(),
                        source,
                    })
                }
                Err(StepError::Empty) => continue,
            };
            let dt = t0.elapsed().as_secs_f64();
            step_seconds += dt;
            let weights: Vec<usize> = micro.iter().map(|b| b.batch).collect();
            let row = StepRow {
                epoch,
                batch: step,
                terms: weighted_mean(&terms, &weights),
                lr,
                seconds: dt,
            };
            log_rows.push(row);
            trained += items.len();
            progress(TrainEvent::Step {
                epoch,
                step,
                steps,
                instances: items.len(),
                terms: row.terms,
                lr,
            });
        }
        summary.instances += trained;
        summary.skipped += skipped;
        summary.last_terms = log_rows.last().map(|r| r.terms);

        let eval = model.valid().to_device(&cpu);
        let val = if val_idx.is_empty() {
            None
        } else {
            Some(validate(&eval, data, &val_idx, cfg.batch, epoch, &cpu)?)
        };
        let is_best = match (val, best) {
            (None, _) => true,
            (Some(v), Some(b)) => v.better_than(&b),
            (Some(_), None) => true,
        };
        if let Some(v) = val {
            val_rows.push(v);
            summary.last_val = Some(v);
        }
        if is_best {
            best = val;
            best_epoch = Some(epoch);
            save_checkpoint(&best_path, &eval, None)?;
        }
        save_checkpoint(&last_path, &eval, Some(&optim))?;
        logs::write(&log_path, &logs::log_csv(&log_rows))?;
        logs::write(&val_path, &logs::val_csv(&val_rows))?;
        let record = EpochRecord {
            completed: epoch + 1,
            best_epoch,
            best,
        };
        on_epoch(&record)?;
        progress(TrainEvent::EpochEnd {
            epoch,
            instances: trained,
            skipped,
            val,
            best: is_best,
        });
        summary.epochs_run += 1;
    }
    summary.best_epoch = best_epoch;
    summary.best = best;
    summary.seconds = t_run.elapsed().as_secs_f64();
    summary.instances_per_s = if step_seconds > 0.0 {
        summary.instances as f64 / step_seconds
    } else {
        0.0
    };
    Ok(summary)
}
