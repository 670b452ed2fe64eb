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

use super::loss::LossTerms;
use super::step::{adam, train_step_planned, StepError, StepPlan};
use super::symmetry::SymRule;
use crate::infer::InferOptions;
use crate::net::{load_checkpoint, save_checkpoint, BicoNet, BicoNetConfig};
use crate::sample::Batch;

use super::data::{group_by_size, stack, Item, TrainData};
use super::logs::{self, StepRow};
use super::schedule::{LrSchedule, ScheduleKind};
use super::validate::{evaluate_batch, Accuracy, InstanceErrors, ValMetrics};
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
    /// Each micro-batch is split into this many parts whose forward and backward passes run
    /// on parallel threads, each part's loss weighted by its share, so the step follows the
    /// gradient of the micro-batch's mean loss whatever the count (up to float rounding);
    /// 1 runs it whole.
    pub threads: usize,
    /// Seed of everything random.
    pub seed: u64,
    /// Learning rate after the warm-up (1e-4 in the reference).
    pub base_lr: f64,
    /// Linear warm-up steps.
    pub warmup_steps: usize,
    /// The shape of the learning-rate schedule.
    pub schedule: ScheduleKind,
    /// How symmetric objects are supervised.
    pub sym_rule: SymRule,
    /// Validate every this many optimiser steps too (0: at each epoch's end only).
    pub val_every: usize,
    /// Validate the full pipeline (point-pair branches and ensemble) too, not only PoseReg.
    pub val_full: bool,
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
/// epoch 1 on (docs/estimator.md §4: epoch 0 is the warm-up with plain ADD and GT targets) under
/// the paper's rule; under the nearest rule only symmetric objects without a symmetry set get
/// it (they fall back to the paper's rule).
fn micro_batches(items: &[Item], groups: &[Vec<usize>], epoch: usize, rule: SymRule) -> Vec<Batch> {
    groups
        .iter()
        .filter_map(|g| {
            let parts: Vec<&Batch> = g.iter().map(|&i| &items[i].batch).collect();
            let mut b = stack(&parts)?;
            b.adds = g
                .iter()
                .flat_map(|&i| {
                    let it = &items[i];
                    let has_set = it.batch.symmetries.iter().all(|s| s.len() > 1);
                    let paper = rule == SymRule::Mean || !has_set;
                    let sym = it.symmetric && epoch >= 1 && paper;
                    std::iter::repeat_n(sym, it.batch.batch)
                })
                .collect();
            Some(b)
        })
        .collect()
}

/// Splits each group into `parts` contiguous parts of near-equal size, with each part's share
/// of its group as its loss weight (no weights when `parts` is 1: the groups run whole).
fn split_groups(groups: Vec<Vec<usize>>, parts: usize) -> (Vec<Vec<usize>>, Vec<f32>) {
    if parts <= 1 {
        return (groups, Vec::new());
    }
    let mut out = Vec::new();
    let mut weights = Vec::new();
    for g in groups {
        let size = g.len().div_ceil(parts).max(1);
        for c in g.chunks(size) {
            weights.push(c.len() as f32 / g.len() as f32);
            out.push(c.to_vec());
        }
    }
    (out, weights)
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

/// The validation instances, loaded once for the whole run (they are never augmented) and
/// stacked into batches, with the count of skipped ones.
struct ValSet {
    batches: Vec<ValBatch>,
    skipped: usize,
}

/// A validation batch with its instances' symmetric flags, diameters and labels.
type ValBatch = (Batch, Vec<bool>, Vec<f64>, Vec<String>);

fn load_val(data: &dyn TrainData, indices: &[usize], batch: usize) -> Result<ValSet, TrainError> {
    let (items, skipped) = load_all(indices, |i| data.val_item(i))?;
    let mut batches = Vec::new();
    for g in group_by_size(&items, batch) {
        let parts: Vec<&Batch> = g.iter().map(|&i| &items[i].batch).collect();
        let Some(b) = stack(&parts) else { continue };
        let sym: Vec<bool> = g.iter().map(|&i| items[i].symmetric).collect();
        let dia: Vec<f64> = g.iter().map(|&i| items[i].diameter).collect();
        let labels = g.iter().map(|&i| items[i].label.clone()).collect();
        batches.push((b, sym, dia, labels));
    }
    Ok(ValSet { batches, skipped })
}

/// Validates `model` (inference device) on the validation set.
fn validate(
    model: &BicoNet,
    val: &ValSet,
    epoch: usize,
    full: bool,
    seed: u64,
    device: &Device,
) -> Result<ValMetrics, TrainError> {
    let t0 = Instant::now();
    let mut errors: Vec<InstanceErrors> = Vec::new();
    let mut full_errors: Vec<InstanceErrors> = Vec::new();
    let opts = InferOptions {
        seed: mix(seed, 0x7A1_F011, 0),
        device: device.clone(),
        ..InferOptions::default()
    };
    for (b, sym, dia, labels) in &val.batches {
        let (e, f) = evaluate_batch(model, b, sym, dia, full.then_some(&opts), device).map_err(
            |source| TrainError::Batch {
                instances: labels.clone(),
                source,
            },
        )?;
        errors.extend(e);
        full_errors.extend(f);
    }
    // Skipped validation instances count as failures, as in the evaluation scripts (of
    // unknown symmetry: they count in the pooled figures only).
    let fail = InstanceErrors::failed(false, f64::NAN);
    errors.extend(std::iter::repeat_n(fail, val.skipped));
    let mut v = ValMetrics::from_errors(epoch, &errors, val.skipped, 0.0);
    if full {
        full_errors.extend(std::iter::repeat_n(fail, val.skipped));
        v.full = Some(Accuracy::from_errors(&full_errors));
    }
    v.seconds = t0.elapsed().as_secs_f64();
    Ok(v)
}

/// The best epoch-end validation (mid-epoch points have no checkpoint, so they never count).
fn best_of(rows: &[ValMetrics], steps_per_epoch: usize) -> Option<ValMetrics> {
    let end = |v: &ValMetrics| v.step == (v.epoch + 1) * steps_per_epoch;
    rows.iter()
        .copied()
        .filter(end)
        .fold(None, |best, v| match best {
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
    check_config(cfg, data)?;
    let run = Loop::new(cfg, data, progress)?;
    let start = cfg.start_epoch.min(cfg.epochs);
    let (mut model, mut hist) = run.open(start)?;
    progress(TrainEvent::Start {
        start_epoch: start,
        epochs: cfg.epochs,
        steps_per_epoch: run.steps,
        train_instances: data.train_len(),
        val_instances: run.val_instances,
    });
    let t_run = Instant::now();
    let mut summary = TrainSummary {
        start_epoch: start,
        epochs: cfg.epochs,
        ..TrainSummary::default()
    };
    let mut best = Best {
        val: best_of(&hist.val_rows, run.steps),
        epoch: None,
    };
    best.epoch = best.val.map(|b| b.epoch);
    let mut step_seconds = 0.0;
    for epoch in start..cfg.epochs {
        let (m, counts) = run.train_epoch(model, &mut hist, epoch)?;
        model = m;
        step_seconds += counts.step_seconds;
        summary.instances += counts.trained;
        summary.skipped += counts.skipped;
        summary.last_terms = hist.log_rows.last().map(|r| r.terms);
        let val = run.finish_epoch(&model, &mut hist, &mut best, epoch, counts, on_epoch)?;
        if val.is_some() {
            summary.last_val = val;
        }
        summary.epochs_run += 1;
    }
    summary.best_epoch = best.epoch;
    summary.best = best.val;
    summary.seconds = t_run.elapsed().as_secs_f64();
    summary.instances_per_s = if step_seconds > 0.0 {
        summary.instances as f64 / step_seconds
    } else {
        0.0
    };
    Ok(summary)
}

/// Refuses a configuration or a data source the loop cannot run, and creates the run folder.
fn check_config(cfg: &FitConfig, data: &dyn TrainData) -> Result<(), TrainError> {
    if cfg.epochs == 0 || cfg.batch == 0 || cfg.accum == 0 || cfg.threads == 0 {
        return Err(TrainError::Config(
            "epochs, batch, accum and threads must be positive".into(),
        ));
    }
    cfg.net.validate().map_err(TrainError::Config)?;
    if data.train_len() == 0 {
        return Err(TrainError::NoInstances);
    }
    std::fs::create_dir_all(&cfg.out).map_err(|source| TrainError::Io {
        path: cfg.out.clone(),
        source,
    })
}

/// What the run has written so far besides the weights: the optimiser state and both logs.
struct History {
    optim: ModuleOptimizer,
    log_rows: Vec<StepRow>,
    val_rows: Vec<ValMetrics>,
}

/// The best epoch-end validation so far and its epoch.
struct Best {
    val: Option<ValMetrics>,
    epoch: Option<usize>,
}

/// What one epoch's steps did.
#[derive(Debug, Clone, Copy, Default)]
struct EpochCounts {
    trained: usize,
    skipped: usize,
    step_seconds: f64,
}

/// The fixed parts of a run: its configuration, data, schedule, validation set and files.
struct Loop<'a> {
    cfg: &'a FitConfig,
    data: &'a dyn TrainData,
    progress: &'a dyn Fn(TrainEvent),
    /// Optimiser steps per epoch.
    steps: usize,
    schedule: LrSchedule,
    val_set: ValSet,
    val_instances: usize,
    cpu: Device,
    ad: Device,
    last_path: PathBuf,
    best_path: PathBuf,
    log_path: PathBuf,
    val_path: PathBuf,
}

impl<'a> Loop<'a> {
    /// Builds the schedule and loads the validation set (once for the whole run).
    fn new(
        cfg: &'a FitConfig,
        data: &'a dyn TrainData,
        progress: &'a dyn Fn(TrainEvent),
    ) -> Result<Self, TrainError> {
        let per_step = cfg.batch * cfg.accum;
        let steps = data.train_len().div_ceil(per_step);
        let schedule = LrSchedule {
            base: cfg.base_lr,
            warmup_steps: cfg.warmup_steps,
            kind: cfg.schedule,
            steps_per_epoch: steps,
            epochs: cfg.epochs,
        };
        schedule.validate().map_err(TrainError::Config)?;
        let val_idx = val_indices(data.val_len(), cfg.max_val);
        let val_set = load_val(data, &val_idx, cfg.batch)?;
        Ok(Self {
            cfg,
            data,
            progress,
            steps,
            schedule,
            val_set,
            val_instances: val_idx.len(),
            cpu: Device::flex(),
            ad: Device::flex().autodiff(),
            last_path: cfg.out.join(LAST_CKPT),
            best_path: cfg.out.join(BEST_CKPT),
            log_path: cfg.out.join(LOG_CSV),
            val_path: cfg.out.join(VAL_CSV),
        })
    }

    /// The seeded initial network and a fresh Adam, or, resuming after `start` epochs, the
    /// weights, Adam state and logs of `last.ckpt`.
    fn open(&self, start: usize) -> Result<(BicoNet, History), TrainError> {
        if start == 0 {
            let m = super::init::seeded_network(&self.cfg.net, self.cfg.seed, &self.cpu)
                .to_device(&self.ad)
                .train();
            let hist = History {
                optim: adam(),
                log_rows: Vec::new(),
                val_rows: Vec::new(),
            };
            return Ok((m, hist));
        }
        let ck = load_checkpoint(&self.last_path, Some(&self.cfg.net), &self.ad)?;
        // Re-wrap the stored Adam state in the reference Adam (ε = 1e-8).
        let optim = match ck.optimizer {
            Some(o) => {
                let bytes = o.into_bytes().map_err(ckpt_err(&self.last_path))?;
                adam()
                    .from_bytes(bytes)
                    .map_err(ckpt_err(&self.last_path))?
            }
            None => adam(),
        };
        let hist = History {
            optim,
            log_rows: logs::read_log(&self.log_path, start)?,
            val_rows: logs::read_val(&self.val_path, start)?,
        };
        Ok((ck.model, hist))
    }

    /// Validates `model` after `global` steps; returns the metrics (step set) and the
    /// inference copy of the weights.
    fn validate_at(
        &self,
        model: &BicoNet,
        epoch: usize,
        global: usize,
    ) -> Result<(ValMetrics, BicoNet), TrainError> {
        let eval = model.valid().to_device(&self.cpu);
        let mut v = validate(
            &eval,
            &self.val_set,
            epoch,
            self.cfg.val_full,
            self.cfg.seed,
            &self.cpu,
        )?;
        v.step = global;
        Ok((v, eval))
    }

    /// Writes both logs as they stand.
    fn write_logs(&self, hist: &History) -> Result<(), TrainError> {
        logs::write(&self.log_path, &logs::log_csv(&hist.log_rows))?;
        logs::write(&self.val_path, &logs::val_csv(&hist.val_rows))
    }

    /// The steps of one epoch. The next step's instances load on another thread while this
    /// step trains (loading is a function of the seed alone, so the overlap never changes a
    /// result). The model moves through each step and comes back at the end.
    fn train_epoch(
        &self,
        model: BicoNet,
        hist: &mut History,
        epoch: usize,
    ) -> Result<(BicoNet, EpochCounts), TrainError> {
        let cfg = self.cfg;
        let order = epoch_order(self.data.train_len(), cfg.seed, epoch);
        let chunks: Vec<&[usize]> = order.chunks(cfg.batch * cfg.accum).collect();
        let data = self.data;
        let load = |c: &[usize]| {
            load_all(c, |i| {
                data.train_item(i, mix(cfg.seed, epoch as u64 + 1, i as u64))
            })
        };
        let load = &load;
        std::thread::scope(|sc| {
            let mut model = model;
            let mut counts = EpochCounts::default();
            let mut pending = chunks.first().map(|&c| sc.spawn(move || load(c)));
            for step in 0..chunks.len() {
                let loaded = match pending.take() {
                    Some(h) => h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)),
                    None => load(chunks[step]),
                };
                pending = chunks.get(step + 1).map(|&c| sc.spawn(move || load(c)));
                let (items, sk) = loaded?;
                counts.skipped += sk;
                if items.is_empty() {
                    continue;
                }
                let (m, row) = self.train_step(model, hist, &items, epoch, step)?;
                model = m;
                let Some(row) = row else { continue };
                counts.step_seconds += row.seconds;
                counts.trained += items.len();
                hist.log_rows.push(row);
                (self.progress)(TrainEvent::Step {
                    epoch,
                    step,
                    steps: self.steps,
                    instances: items.len(),
                    terms: row.terms,
                    lr: row.lr,
                });
                self.mid_epoch_validation(&model, hist, epoch, step)?;
            }
            Ok((model, counts))
        })
    }

    /// One optimiser step on the loaded instances: their micro-batches, the step's seed for
    /// burn's RNG, the accumulated step, and its log row (`None` when no micro-batch could be
    /// formed). A non-finite loss writes the log so far and names the micro-batch's instances.
    fn train_step(
        &self,
        model: BicoNet,
        hist: &mut History,
        items: &[Item],
        epoch: usize,
        step: usize,
    ) -> Result<(BicoNet, Option<StepRow>), TrainError> {
        let cfg = self.cfg;
        let global = epoch * self.steps + step;
        let lr = self.schedule.rate(global);
        let (groups, weights) = split_groups(group_by_size(items, cfg.batch), cfg.threads);
        let micro = micro_batches(items, &groups, epoch, cfg.sym_rule);
        let step_seed = mix(cfg.seed, epoch as u64 + 1, 0xD0_0000 + step as u64);
        self.ad.seed(step_seed);
        let plan = StepPlan {
            weights,
            dropout_seed: Some(step_seed),
            parallel: cfg.threads > 1,
        };
        let t0 = Instant::now();
        let (model, r) = train_step_planned(
            model,
            &mut hist.optim,
            &micro,
            lr,
            cfg.sym_rule,
            &self.ad,
            &plan,
        );
        let terms = match r {
            Ok(t) => t,
            Err(StepError::NonFinite { index, terms }) => {
                logs::write(&self.log_path, &logs::log_csv(&hist.log_rows))?;
                let instances = groups
                    .get(index)
                    .map(|g| g.iter().map(|&i| items[i].label.clone()).collect())
                    .unwrap_or_default();
                return Err(TrainError::NonFinite {
                    epoch,
                    step,
                    instances,
                    terms,
                });
            }
            Err(StepError::Batch(source)) => {
                return Err(TrainError::Batch {
                    instances: items.iter().map(|i| i.label.clone()).collect(),
                    source,
                })
            }
            Err(StepError::Empty) => return Ok((model, None)),
        };
        let weights: Vec<usize> = micro.iter().map(|b| b.batch).collect();
        let row = StepRow {
            epoch,
            batch: step,
            step: global,
            terms: weighted_mean(&terms, &weights),
            lr,
            seconds: t0.elapsed().as_secs_f64(),
            instances: items.len(),
        };
        Ok((model, Some(row)))
    }

    /// A mid-epoch validation point every `val_every` steps (the epoch's end has its own),
    /// with both logs written so a long epoch can be watched; a resume keeps only the rows of
    /// completed epochs (`logs::read_log`).
    fn mid_epoch_validation(
        &self,
        model: &BicoNet,
        hist: &mut History,
        epoch: usize,
        step: usize,
    ) -> Result<(), TrainError> {
        let done = epoch * self.steps + step + 1;
        let every = self.cfg.val_every;
        if every == 0
            || self.val_set.batches.is_empty()
            || !done.is_multiple_of(every)
            || step + 1 >= self.steps
        {
            return Ok(());
        }
        let (v, _) = self.validate_at(model, epoch, done)?;
        hist.val_rows.push(v);
        (self.progress)(TrainEvent::Validation { val: v });
        self.write_logs(hist)
    }

    /// The epoch's end: validation, the best and last checkpoints, both logs, the hook and
    /// the progress event. Returns the epoch's validation (`None` without validation data).
    fn finish_epoch(
        &self,
        model: &BicoNet,
        hist: &mut History,
        best: &mut Best,
        epoch: usize,
        counts: EpochCounts,
        on_epoch: &mut dyn FnMut(&EpochRecord) -> Result<(), TrainError>,
    ) -> Result<Option<ValMetrics>, TrainError> {
        let (val, eval) = if self.val_set.batches.is_empty() && self.val_set.skipped == 0 {
            (None, model.valid().to_device(&self.cpu))
        } else {
            let (v, eval) = self.validate_at(model, epoch, (epoch + 1) * self.steps)?;
            (Some(v), eval)
        };
        let is_best = match (val, best.val) {
            (Some(v), Some(b)) => v.better_than(&b),
            _ => true,
        };
        if let Some(v) = val {
            hist.val_rows.push(v);
        }
        if is_best {
            best.val = val;
            best.epoch = Some(epoch);
            save_checkpoint(&self.best_path, &eval, None)?;
        }
        save_checkpoint(&self.last_path, &eval, Some(&hist.optim))?;
        self.write_logs(hist)?;
        on_epoch(&EpochRecord {
            completed: epoch + 1,
            best_epoch: best.epoch,
            best: best.val,
        })?;
        (self.progress)(TrainEvent::EpochEnd {
            epoch,
            instances: counts.trained,
            skipped: counts.skipped,
            val,
            best: is_best,
        });
        Ok(val)
    }
}
