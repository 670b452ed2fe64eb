//! Training on a BOP dataset: the [`TrainConfig`] of `bico train` and of the study, the
//! instance lists (training split, validation split or held-out scenes), the [`TrainData`]
//! implementation over `estimator::sample`, the run manifest, and [`train`] itself.
//!
//! Validation never reads a split whose name starts with `test`. With `ValSource::Fraction`
//! whole scenes of the training split are held out (a seeded choice); a training split with a
//! single scene falls back to holding out a fraction of its images (logged). This module must
//! never write outside the run folder or touch the dataset.

use std::path::PathBuf;

use bico_dataset::bop::Dataset;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::symmetry::SymRule;
use crate::net::BicoNetConfig;
use crate::run::{read_manifest, save_manifest, RunManifest, MANIFEST_FILE};
use crate::sample::{
    collate, list_instances, sample_instance, Augment, CropMode, InstanceRef, ModelCache,
    SampleConfig, SampleError, SceneNormals,
};

use super::schedule::ScheduleKind;

/// The default learning rate after the warm-up (the reference's is 1e-4: see
/// `docs/training.md` for the sweep that chose this one for short CPU runs).
pub const DEFAULT_LR: f64 = 1e-3;

/// The default warm-up, optimiser steps.
pub const DEFAULT_WARMUP_STEPS: usize = 100;

use super::data::{Item, TrainData};
use super::fit::{fit, mix, EpochRecord, FitConfig, LAST_CKPT};
use super::{TrainError, TrainEvent, TrainSummary};

/// The network sizes to train.
#[derive(Debug, Clone, PartialEq)]
pub enum NetSize {
    /// [`BicoNetConfig::small`]: CPU-sized widths, N = M = 500.
    Small,
    /// [`BicoNetConfig::paper`]: the reference layer sizes, N = M = 1000.
    Paper,
    /// Explicit sizes (`n_classes` is replaced by the run's object count).
    Custom(Box<BicoNetConfig>),
}

/// Where validation instances come from.
#[derive(Debug, Clone, PartialEq)]
pub enum ValSource {
    /// A whole split of the same dataset (not a test split).
    Split(String),
    /// This fraction (0, 1) of the training split's scenes, held out of training.
    Fraction(f64),
    /// The training instances themselves (an overfitting check only: model selection on
    /// training data says nothing about generalisation).
    Training,
}

/// Everything `bico train` takes. Build it with [`TrainConfig::new`] and change fields.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainConfig {
    /// BOP dataset root.
    pub data: PathBuf,
    /// Run folder (an existing run there is resumed).
    pub out: PathBuf,
    /// Network sizes.
    pub net: NetSize,
    /// Total epochs (default 50, the reference's).
    pub epochs: usize,
    /// Instances per micro-batch (default 8).
    pub batch: usize,
    /// Micro-batches per Adam step (default 1).
    pub accum: usize,
    /// Parts each micro-batch is split into, trained on parallel threads (default 2; see
    /// [`FitConfig::threads`]); another count changes results in float rounding only.
    pub threads: usize,
    /// Seed of everything random (default 0).
    pub seed: u64,
    /// Training split (default `train_pbr`).
    pub split: String,
    /// Validation instances (default: 10 % of the training scenes).
    pub val: ValSource,
    /// Objects to train on, in class order (default: every object of the training split).
    pub objects: Option<Vec<u32>>,
    /// `Some(s)`: square crops resized to s px (a multiple of 8; default 96); `None`: the
    /// paper's native-size crops (variable sizes, so micro-batches hold equal-size instances).
    pub crop: Option<u32>,
    /// Training augmentation (default on, paper-like strengths).
    pub augment: bool,
    /// At most this many validation instances per epoch, evenly spread (default 64; 0 = all).
    pub max_val: usize,
    /// Learning rate after the warm-up (default [`DEFAULT_LR`]).
    pub base_lr: f64,
    /// Linear warm-up steps (default [`DEFAULT_WARMUP_STEPS`]).
    pub warmup_steps: usize,
    /// Schedule shape (default [`ScheduleKind::Cosine`]).
    pub schedule: ScheduleKind,
    /// Symmetric-object rule (default [`SymRule::Nearest`]).
    pub sym_rule: SymRule,
    /// Validate every this many optimiser steps as well as at each epoch's end (default 0:
    /// epoch ends only).
    pub val_every: usize,
    /// Validate the full pipeline too (default true).
    pub val_full: bool,
    /// Fewer valid depth pixels than this and an instance is skipped (default 50).
    pub min_valid_points: usize,
    /// Scene-normal sign convention (default [`SceneNormals::TowardsCamera`]; the reference's
    /// is [`SceneNormals::AsComputed`], see `docs/training.md`).
    pub scene_normals: SceneNormals,
}

impl TrainConfig {
    /// The defaults above for `data` → `out`.
    pub fn new(data: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        Self {
            data: data.into(),
            out: out.into(),
            net: NetSize::Small,
            epochs: 50,
            batch: 8,
            accum: 1,
            threads: 2,
            seed: 0,
            split: "train_pbr".into(),
            val: ValSource::Fraction(0.1),
            objects: None,
            crop: Some(96),
            augment: true,
            max_val: 64,
            base_lr: DEFAULT_LR,
            warmup_steps: DEFAULT_WARMUP_STEPS,
            schedule: ScheduleKind::default(),
            sym_rule: SymRule::Nearest,
            val_every: 0,
            val_full: true,
            min_valid_points: 50,
            scene_normals: SceneNormals::TowardsCamera,
        }
    }

    /// The network configuration for `n_classes` objects (fixed crops set its nominal crop).
    pub fn net_config(&self, n_classes: usize) -> BicoNetConfig {
        let mut c = match &self.net {
            NetSize::Small => BicoNetConfig::small(n_classes),
            NetSize::Paper => BicoNetConfig::paper(n_classes),
            NetSize::Custom(c) => (**c).clone(),
        };
        c.n_classes = n_classes;
        if let Some(s) = self.crop {
            c.crop = s as usize;
        }
        c
    }
}

/// BOP instances for training and validation.
struct BopData {
    ds: Dataset,
    train: Vec<(InstanceRef, usize)>,
    val: Vec<(InstanceRef, usize)>,
    models: ModelCache,
    train_cfg: SampleConfig,
    val_cfg: SampleConfig,
    seed: u64,
}

impl BopData {
    fn item(
        &self,
        inst: &InstanceRef,
        class: usize,
        cfg: &SampleConfig,
        seed: u64,
    ) -> Result<Option<Item>, TrainError> {
        match sample_instance(&self.ds, inst, class, &self.models, cfg, seed) {
            Ok(s) => {
                let (symmetric, diameter) = (s.symmetric, s.diameter);
                let batch = collate(std::slice::from_ref(&s))?;
                Ok(Some(Item {
                    batch,
                    label: inst.to_string(),
                    symmetric,
                    diameter,
                }))
            }
            Err(e @ SampleError::NoValidDepth { .. }) => {
                // Counted by the trainer; the reason per instance at debug level.
                tracing::debug!("skipped: {e}");
                Ok(None)
            }
            Err(e) => Err(e.into()),
        }
    }
}

impl TrainData for BopData {
    fn train_len(&self) -> usize {
        self.train.len()
    }
    fn val_len(&self) -> usize {
        self.val.len()
    }
    fn train_item(&self, index: usize, seed: u64) -> Result<Option<Item>, TrainError> {
        let (inst, class) = &self.train[index];
        self.item(inst, *class, &self.train_cfg, seed)
    }
    fn val_item(&self, index: usize) -> Result<Option<Item>, TrainError> {
        let (inst, class) = &self.val[index];
        // The same points every epoch: a fixed seed per instance.
        self.item(
            inst,
            *class,
            &self.val_cfg,
            mix(self.seed, 0x7A1, index as u64),
        )
    }
}

/// Splits `insts` into (train, held-out) by whole scenes: round(fraction · scenes) of them,
/// at least one, chosen with `seed`. One scene only: by images instead.
fn hold_out(
    insts: Vec<InstanceRef>,
    fraction: f64,
    seed: u64,
) -> Result<(Vec<InstanceRef>, Vec<InstanceRef>), TrainError> {
    if !(fraction > 0.0 && fraction < 1.0) {
        return Err(TrainError::Config(format!(
            "validation fraction {fraction} must be in (0, 1)"
        )));
    }
    let mut scenes: Vec<u32> = insts.iter().map(|i| i.scene).collect();
    scenes.sort_unstable();
    scenes.dedup();
    // Whole scenes when there are enough of them for the fraction (at 0.1, ten scenes: with
    // two, one held-out scene would be half the data); images otherwise.
    let by_scene = scenes.len() >= 2 && scenes.len() as f64 * fraction >= 1.0;
    if !by_scene {
        tracing::warn!(
            "{} scene(s) in the training split, too few to hold out {:.0} % of them whole: \
             holding out that fraction of the images",
            scenes.len(),
            fraction * 100.0
        );
    }
    let key = |i: &InstanceRef| (i.scene, if by_scene { 0 } else { i.im });
    let mut keys: Vec<(u32, u32)> = insts.iter().map(&key).collect();
    keys.sort_unstable();
    keys.dedup();
    if keys.len() < 2 {
        return Err(TrainError::Config(
            "the training split has a single image: give a validation split".into(),
        ));
    }
    let take = ((fraction * keys.len() as f64).round() as usize).clamp(1, keys.len() - 1);
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, 0x4F1D, 0));
    for i in (1..keys.len()).rev() {
        let j = rng.random_range(0..=i);
        keys.swap(i, j);
    }
    let held: Vec<(u32, u32)> = keys[..take].to_vec();
    let (val, train): (Vec<_>, Vec<_>) = insts.into_iter().partition(|i| held.contains(&key(i)));
    Ok((train, val))
}

/// Trains (or resumes) BiCo-Net as `cfg` says, writing the run folder `cfg.out`:
/// `run.json` (rewritten after every epoch), `best.ckpt`, `last.ckpt`, `log.csv`, `val.csv`.
///
/// Resuming: when `cfg.out/run.json` exists, its network, objects and seed must equal this
/// configuration's; training continues at its `epoch` from `last.ckpt` with the stored Adam
/// state (burn saves it), up to `cfg.epochs`. `progress` receives every [`TrainEvent`].
/// Lengths are metres; poses model → camera.
pub fn train(cfg: &TrainConfig, progress: &dyn Fn(TrainEvent)) -> Result<TrainSummary, TrainError> {
    let ds = Dataset::open(&cfg.data).map_err(SampleError::from)?;
    let all = list_instances(&ds, &cfg.split, cfg.objects.as_deref())?;
    let objects: Vec<u32> = match &cfg.objects {
        Some(o) => o.clone(),
        None => {
            let mut o: Vec<u32> = all.iter().map(|i| i.obj_id).collect();
            o.sort_unstable();
            o.dedup();
            o
        }
    };
    if objects.is_empty() {
        return Err(TrainError::NoInstances);
    }
    let (train_insts, val_insts, split_val) = match &cfg.val {
        ValSource::Split(name) => {
            if name.to_ascii_lowercase().starts_with("test") {
                return Err(TrainError::Config(format!(
                    "validation split `{name}` is a test split: hold out training scenes instead"
                )));
            }
            if name == &cfg.split {
                return Err(TrainError::Config(format!(
                    "validation split `{name}` is the training split: use a fraction"
                )));
            }
            let v = list_instances(&ds, name, Some(&objects))?;
            (all, v, name.clone())
        }
        ValSource::Fraction(f) => {
            let (t, v) = hold_out(all, *f, cfg.seed)?;
            (t, v, cfg.split.clone())
        }
        ValSource::Training => (all.clone(), all, cfg.split.clone()),
    };
    let class = |i: InstanceRef| {
        let c = objects.iter().position(|&o| o == i.obj_id).unwrap_or(0);
        (i, c)
    };
    let train_list: Vec<(InstanceRef, usize)> = train_insts.into_iter().map(class).collect();
    let val_list: Vec<(InstanceRef, usize)> = val_insts.into_iter().map(class).collect();

    let net = cfg.net_config(objects.len());
    let crop = match cfg.crop {
        Some(s) => CropMode::Fixed(s),
        None => CropMode::Paper,
    };
    let train_cfg = SampleConfig {
        n_points: net.n_points,
        m_points: net.m_points,
        crop,
        augment: cfg.augment.then(Augment::default),
        min_valid_points: cfg.min_valid_points,
        normals: cfg.scene_normals,
    };
    let val_cfg = SampleConfig {
        augment: None,
        ..train_cfg.clone()
    };
    let models = ModelCache::load(&ds, &objects, net.m_points, cfg.seed)?;
    let mut manifest = RunManifest {
        net: net.clone(),
        sample: train_cfg.clone(),
        objects: objects.clone(),
        dataset: cfg.data.clone(),
        split_train: cfg.split.clone(),
        split_val,
        seed: cfg.seed,
        epoch: 0,
        best_epoch: None,
        best_val_adds: None,
    };
    let mut start = 0;
    if cfg.out.join(MANIFEST_FILE).is_file() {
        let old = read_manifest(&cfg.out)?;
        let path = cfg.out.join(MANIFEST_FILE);
        let mismatch = |field: &str| {
            TrainError::Config(format!(
                "{}: the run there has a different `{field}`: choose another --out",
                path.display()
            ))
        };
        // A run begun before `input_scale` existed reads as `Unit` and keeps that scale.
        if old.net.image.input_scale != manifest.net.image.input_scale {
            let mut same = manifest.net.clone();
            same.image.input_scale = old.net.image.input_scale;
            if same == old.net {
                manifest.net = same;
            }
        }
        if old.net != manifest.net {
            return Err(mismatch("net"));
        }
        if old.objects != manifest.objects {
            return Err(mismatch("objects"));
        }
        if old.seed != manifest.seed {
            return Err(mismatch("seed"));
        }
        if old.epoch > 0 && !cfg.out.join(LAST_CKPT).is_file() {
            return Err(TrainError::Config(format!(
                "{}: epoch {} recorded but {LAST_CKPT} is missing",
                path.display(),
                old.epoch
            )));
        }
        start = old.epoch;
        manifest.best_epoch = old.best_epoch;
        manifest.best_val_adds = old.best_val_adds;
    }
    manifest.epoch = start;
    save_manifest(&cfg.out, &manifest)?;

    let data = BopData {
        ds,
        train: train_list,
        val: val_list,
        models,
        train_cfg,
        val_cfg,
        seed: cfg.seed,
    };
    let fc = FitConfig {
        net: manifest.net.clone(),
        epochs: cfg.epochs,
        batch: cfg.batch,
        accum: cfg.accum,
        threads: cfg.threads,
        seed: cfg.seed,
        base_lr: cfg.base_lr,
        warmup_steps: cfg.warmup_steps,
        schedule: cfg.schedule,
        sym_rule: cfg.sym_rule,
        val_every: cfg.val_every,
        val_full: cfg.val_full,
        max_val: cfg.max_val,
        out: cfg.out.clone(),
        start_epoch: start,
    };
    let out = cfg.out.clone();
    fit(&fc, &data, progress, &mut |r: &EpochRecord| {
        manifest.epoch = r.completed;
        manifest.best_epoch = r.best_epoch;
        manifest.best_val_adds = r.best.map(|b| b.adds_auc);
        save_manifest(&out, &manifest).map_err(TrainError::from)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inst(scene: u32, im: u32) -> InstanceRef {
        InstanceRef {
            split: "train_pbr".into(),
            scene,
            im,
            gt_id: 0,
            obj_id: 1,
        }
    }

    #[test]
    fn hold_out_keeps_scenes_whole_and_is_seeded() {
        let all: Vec<InstanceRef> = (0..5)
            .flat_map(|s| (0..3).map(move |i| inst(s, i)))
            .collect();
        let (t, v) = hold_out(all.clone(), 0.4, 7).unwrap();
        assert_eq!(t.len() + v.len(), all.len());
        let scenes = |x: &[InstanceRef]| {
            let mut s: Vec<u32> = x.iter().map(|i| i.scene).collect();
            s.dedup();
            s
        };
        let (ts, vs) = (scenes(&t), scenes(&v));
        assert_eq!(vs.len(), 2);
        assert!(ts.iter().all(|s| !vs.contains(s)), "{ts:?} / {vs:?}");
        assert_eq!(hold_out(all.clone(), 0.4, 7).unwrap(), (t, v));
        // One scene: images are held out instead.
        let one: Vec<InstanceRef> = (0..10).map(|i| inst(3, i)).collect();
        let (t, v) = hold_out(one, 0.2, 1).unwrap();
        assert_eq!((t.len(), v.len()), (8, 2));
        // Two scenes at 10 %: images of both, not one whole scene (half the data).
        let two: Vec<InstanceRef> = (0..2)
            .flat_map(|s| (0..10).map(move |i| inst(s, i)))
            .collect();
        let (t, v) = hold_out(two, 0.1, 3).unwrap();
        assert_eq!((t.len(), v.len()), (18, 2));
        assert!(matches!(hold_out(all, 1.0, 1), Err(TrainError::Config(_))));
        assert!(matches!(
            hold_out(vec![inst(0, 0)], 0.5, 1),
            Err(TrainError::Config(_))
        ));
    }

    fn toy_net() -> BicoNetConfig {
        let mut c = BicoNetConfig::toy(1);
        c.n_points = 64;
        c.m_points = 48;
        c.crop = BicoNetConfig::small(1).crop;
        c
    }

    #[test]
    fn real_frames_train_resume_and_refuse_test_validation() {
        let Some(root) = bico_dataset::real_data_dir() else {
            return;
        };
        let out = tempfile::tempdir().unwrap();
        // YCB-V obj 5 appears in scenes 1, 2 and 50 (two frames each): one scene is held out.
        let mut cfg = TrainConfig::new(root.join("ycbv"), out.path());
        cfg.net = NetSize::Custom(Box::new(toy_net()));
        cfg.split = "test".into();
        cfg.val = ValSource::Fraction(0.34);
        cfg.objects = Some(vec![5]);
        cfg.crop = Some(16);
        cfg.epochs = 2;
        cfg.batch = 2;
        let s = train(&cfg, &|_| {}).unwrap();
        assert_eq!((s.start_epoch, s.epochs_run), (0, 2));
        assert_eq!(s.instances + s.skipped, 2 * 4);
        let m = read_manifest(out.path()).unwrap();
        assert_eq!(m.epoch, 2);
        assert_eq!(m.objects, vec![5]);
        assert!(m.best_epoch.is_some() && m.best_val_adds.is_some());
        for f in ["best.ckpt", "last.ckpt", "log.csv", "val.csv"] {
            assert!(out.path().join(f).is_file(), "{f}");
        }
        // Resume: two more epochs of a four-epoch run.
        cfg.epochs = 4;
        let s = train(&cfg, &|_| {}).unwrap();
        assert_eq!((s.start_epoch, s.epochs_run), (2, 2));
        assert_eq!(read_manifest(out.path()).unwrap().epoch, 4);
        // Another seed on the same run folder is refused, naming run.json.
        let mut other = cfg.clone();
        other.seed = 9;
        let err = train(&other, &|_| {}).unwrap_err().to_string();
        assert!(err.contains("run.json") && err.contains("seed"), "{err}");
        // A test split is never used for validation.
        let mut bad = cfg.clone();
        bad.out = out.path().join("other");
        bad.val = ValSource::Split("test".into());
        assert!(matches!(train(&bad, &|_| {}), Err(TrainError::Config(_))));
    }

    /// The issue-6 check at full size: the `small` network overfits the six real frames of
    /// YCB-V obj 5 (validated on themselves) to ADD-S < 1 cm. Slow (minutes, release):
    /// `BICO_REAL_DATA=... cargo test --release -p bico-estimator overfits_real -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn overfits_real_frames_with_the_small_network() {
        let Some(root) = bico_dataset::real_data_dir() else {
            return;
        };
        let out = tempfile::tempdir().unwrap();
        let mut cfg = TrainConfig::new(root.join("ycbv"), out.path());
        cfg.split = "test".into();
        cfg.val = ValSource::Training;
        cfg.objects = Some(vec![5]);
        cfg.crop = Some(64);
        cfg.augment = false;
        cfg.epochs = std::env::var("BICO_OVERFIT_EPOCHS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(150);
        // One instance per Adam step: six frames need many steps, not big batches.
        cfg.batch = 1;
        cfg.base_lr = 1e-3;
        let t0 = std::time::Instant::now();
        let s = train(&cfg, &|e| {
            if let TrainEvent::EpochEnd {
                epoch,
                val: Some(v),
                ..
            } = e
            {
                if epoch % 10 == 0 {
                    eprintln!(
                        "epoch {epoch}: ADD-S mean {:.4} m, AUC {:.1}",
                        v.adds_mean, v.adds_auc
                    );
                }
            }
        })
        .unwrap();
        let best = s.best.unwrap();
        eprintln!(
            "best epoch {:?}: ADD-S {:.4} m, ADD {:.4} m in {:.0} s ({:.1} instances/s)",
            s.best_epoch,
            best.adds_mean,
            best.add_s_mean,
            t0.elapsed().as_secs_f64(),
            s.instances_per_s
        );
        assert!(best.adds_mean < 0.01, "ADD-S {}", best.adds_mean);
    }
}
