//! The study recipe (TOML): which objects and generator recipes make the training set, the
//! occlusion sweep, the noise sweeps, the training settings, the variants to evaluate and the
//! bootstrap size. Every table rejects unknown keys; [`StudyRecipe::validate`] names the key
//! of every impossible value. Parsing only: this module never runs a stage.
//!
//! Units: visible fractions in [0, 1], noise levels as the sensor models' `level` knob, image
//! sizes in pixels, seeds as integers.

use std::path::{Path, PathBuf};

use bico_generator::sensor::{DepthNoiseModel, RgbNoiseModel};
use serde::{Deserialize, Serialize};

/// Errors of reading or checking a recipe; they name the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum RecipeError {
    /// The file could not be read.
    #[error("reading study recipe {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// TOML syntax or a field of the wrong type / unknown key.
    #[error("study recipe {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (it names the key and line).
        message: String,
    },
    /// An impossible value.
    #[error("study recipe {path}: {key}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Dotted key path, e.g. `occlusion.bins[2]`.
        key: String,
        /// What is wrong.
        message: String,
    },
}

/// The whole recipe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyRecipe {
    /// `[study]`: name, seed, objects, camera, bootstrap.
    pub study: StudySection,
    /// `[train_data]`: the training set.
    pub train_data: TrainData,
    /// `[occlusion]`: the occlusion sweep.
    pub occlusion: OcclusionSweep,
    /// `[noise]`: the noise sweeps.
    #[serde(default)]
    pub noise: NoiseSweeps,
    /// `[masks]`: the optional mask-quality sweeps (the estimator is given a perturbed mask).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub masks: Option<MaskSweeps>,
    /// `[distance]`: the optional camera-distance sweep (a real sensor's noise and resolution).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance: Option<DistanceSweep>,
    /// `[holes]`: the optional depth-dropout sweeps (object pixels without a depth reading).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holes: Option<HoleSweeps>,
    /// `[truncation]`: the optional truncation sweep (the image border hides the target).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truncation: Option<TruncationSweep>,
    /// `[train]`: the network training.
    pub train: TrainSettings,
    /// `[evaluate]`: variants and report options.
    pub evaluate: EvaluateSettings,
    /// `[real]`: the optional sim-to-real section on real BOP datasets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub real: Option<RealSection>,
}

/// `[real]`: sim-to-real. A second network is trained only on renders of the real datasets'
/// own meshes (no real image is seen in training) and evaluated on their real frames. The
/// datasets are folders of the real-data folder given by `bico study --real-data DIR` or the
/// `BICO_REAL_DATA` environment variable; without either the section is skipped with a message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealSection {
    /// Sub-folders of the real-data folder, each a BOP dataset (`["ycbv", "lm"]`).
    pub datasets: Vec<String>,
    /// The split of each dataset that is evaluated.
    #[serde(default = "default_real_split")]
    pub split: String,
    /// Generator recipe of the synthetic training set (camera, clutter, sensor noise), relative
    /// to the study recipe's folder; its objects are replaced by every model of the datasets,
    /// and its camera is kept (the real frames' intrinsics, not `study.image`).
    pub recipe: PathBuf,
    /// Synthetic training frames.
    pub frames: usize,
    /// Training epochs; default `train.epochs`.
    #[serde(default)]
    pub epochs: Option<usize>,
}

fn default_real_split() -> String {
    "test".into()
}

/// `[study]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySection {
    /// Name shown in the report.
    pub name: String,
    /// Master seed: every stage's seed is derived from it unless given.
    pub seed: u64,
    /// Built-in object names (see `bico_generator::library::builtin_names`).
    pub objects: Vec<String>,
    /// Image width and height, pixels.
    #[serde(default = "default_image")]
    pub image: [u32; 2],
    /// Bootstrap resamples per interval.
    #[serde(default = "default_bootstrap")]
    pub bootstrap_samples: usize,
}

fn default_image() -> [u32; 2] {
    [320, 240]
}
fn default_bootstrap() -> usize {
    1000
}

/// `[train_data]`: a generator recipe and how many frames of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainData {
    /// Generator recipe, relative to the study recipe's folder.
    pub recipe: PathBuf,
    /// Frames to generate.
    pub frames: usize,
}

/// `[occlusion]`: one split per visible-fraction bin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OcclusionSweep {
    /// Generator recipe of the test scenes, relative to the study recipe's folder.
    pub recipe: PathBuf,
    /// Visible-fraction bins `[lo, hi)`, e.g. `[[0.9, 1.0], [0.7, 0.8]]` (occlusion 0–10 %, 20–30 %).
    pub bins: Vec<[f64; 2]>,
    /// Frames per bin (each frame has one target instance in the bin).
    pub frames_per_bin: usize,
}

/// `[noise]`: several sweeps, each one depth-noise model at several levels.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseSweeps {
    /// Generator recipe of the test scenes (no occlusion targeting), relative to the study
    /// recipe's folder. Required when `sweeps` is not empty.
    pub recipe: Option<PathBuf>,
    /// Frames per level (the same frames at every level, so results pair up).
    #[serde(default)]
    pub frames: usize,
    /// The sweeps.
    #[serde(default)]
    pub sweeps: Vec<NoiseSweep>,
}

/// `[[noise.sweeps]]`: one model, several levels: a depth model (`model = { ... }`) or an RGB
/// model (`rgb = { model = "gaussian_blur" }`, the colour branch of the network), exactly one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseSweep {
    /// Short name (file names, tables): `kinect_axial`.
    pub name: String,
    /// The depth model with its parameters (`{ model = "kinect_v1", lateral_base_px = 0.0 }`);
    /// its `level` is replaced by each of `levels`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<DepthNoiseModel>,
    /// The RGB model with its parameters (`{ model = "shot_noise" }`), instead of `model`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rgb: Option<RgbNoiseModel>,
    /// Levels (the model's strength knob; 0 = clean).
    pub levels: Vec<f32>,
}

/// `[distance]`: the same scenes with the camera at several distances from the objects, seen
/// through the Kinect v1 model (axial and lateral noise, then disparity quantisation) at its
/// nominal level, so that noise and resolution degrade as a real sensor's do.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistanceSweep {
    /// Generator recipe of the scenes, relative to the study recipe's folder; default
    /// `noise.recipe`. Its camera distance is replaced by each level and its sensor by the
    /// Kinect v1 chain.
    #[serde(default)]
    pub recipe: Option<PathBuf>,
    /// Frames per distance (the same scenes at every distance); default 20.
    #[serde(default = "default_mask_frames")]
    pub frames: usize,
    /// Camera distances from the point of interest, metres; default 0.4, 0.7, 1.0, 1.5, 2.0,
    /// 3.0 (the Kinect v1's working range and beyond).
    #[serde(default = "default_distances")]
    pub distances_m: Vec<f64>,
}

fn default_distances() -> Vec<f64> {
    vec![0.4, 0.7, 1.0, 1.5, 2.0, 3.0]
}

/// `[holes]`: depth dropout on the objects. Each level is a copy of clean test scenes in which a
/// fraction of every instance's valid visible depth pixels has no reading (`random` pixels, or
/// contiguous `blobs`); RGB and the masks are untouched. Without `sweeps`, both kinds run at
/// 0, 30, 60 and 90 %.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoleSweeps {
    /// Generator recipe of the clean scenes; default `noise.recipe`.
    #[serde(default)]
    pub recipe: Option<PathBuf>,
    /// Frames (the same frames at every level); default 20.
    #[serde(default = "default_mask_frames")]
    pub frames: usize,
    /// The sweeps; empty or absent: one of each kind at the default levels.
    #[serde(default)]
    pub sweeps: Vec<HoleSweep>,
}

/// `[[holes.sweeps]]`: one kind of dropout at several fractions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoleSweep {
    /// Short name; default the kind (`random`, `blobs`).
    #[serde(default)]
    pub name: Option<String>,
    /// How the dropped pixels are chosen.
    pub kind: HoleKind,
    /// Fractions of each instance's valid visible depth pixels dropped, in [0, 1); default
    /// 0, 0.3, 0.6, 0.9.
    #[serde(default)]
    pub levels: Vec<f64>,
}

/// How depth holes are placed on an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HoleKind {
    /// Pixels drawn uniformly without replacement (speckle, thin-structure dropout).
    Random,
    /// Contiguous blobs, each about a tenth of the object, grown from random seeds (specular
    /// or dark patches, IR interference).
    Blobs,
}

impl HoleKind {
    /// Recipe spelling.
    pub fn key(self) -> &'static str {
        match self {
            HoleKind::Random => "random",
            HoleKind::Blobs => "blobs",
        }
    }
}

impl HoleSweep {
    /// `name`, else the kind's.
    pub fn name(&self) -> &str {
        self.name.as_deref().unwrap_or(self.kind.key())
    }

    /// `levels`, else 0, 0.3, 0.6, 0.9.
    pub fn levels(&self) -> Vec<f64> {
        if self.levels.is_empty() {
            vec![0.0, 0.3, 0.6, 0.9]
        } else {
            self.levels.clone()
        }
    }
}

impl HoleSweeps {
    /// `sweeps`, else one `random` and one `blobs` sweep at the default levels.
    pub fn effective_sweeps(&self) -> Vec<HoleSweep> {
        if !self.sweeps.is_empty() {
            return self.sweeps.clone();
        }
        [HoleKind::Random, HoleKind::Blobs]
            .into_iter()
            .map(|kind| HoleSweep {
                name: None,
                kind,
                levels: Vec::new(),
            })
            .collect()
    }
}

/// `[truncation]`: the visible fraction set by the image border instead of by occluders. Scenes
/// of one object without distractors (so nothing stands in front of it) are shifted in the image
/// (the principal point moves with them, so the pose and the pinhole camera stay exact) until the
/// part of the object left inside the image falls in the bin; bins as the occlusion sweep's, so
/// the two kinds of missing data can be compared.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruncationSweep {
    /// Generator recipe of the scenes; default `noise.recipe` (its instance count is set to
    /// one and its distractors to none).
    #[serde(default)]
    pub recipe: Option<PathBuf>,
    /// Visible-fraction bins; default `occlusion.bins`.
    #[serde(default)]
    pub bins: Option<Vec<[f64; 2]>>,
    /// Frames per bin; default 10.
    #[serde(default = "default_truncation_frames")]
    pub frames_per_bin: usize,
}

fn default_truncation_frames() -> usize {
    10
}

impl TruncationSweep {
    /// `bins`, else the occlusion sweep's.
    pub fn effective_bins<'a>(&'a self, occlusion: &'a OcclusionSweep) -> &'a [[f64; 2]] {
        self.bins.as_deref().unwrap_or(&occlusion.bins)
    }
}

/// `[masks]`: the mask-quality sweeps. The test scenes (clean sensor, no occlusion targeting)
/// are generated once; each sweep level is a copy of them whose `mask_visib` images (what the
/// estimator reads as the segmentation) are perturbed, while the ground truth used for scoring
/// (poses, visible fractions) stays the true one. Without `sweeps`, the four default sweeps of
/// [`MaskSweeps::effective_sweeps`] run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaskSweeps {
    /// Generator recipe of the test scenes, relative to the study recipe's folder; default:
    /// `noise.recipe` (one of the two is required).
    #[serde(default)]
    pub recipe: Option<PathBuf>,
    /// Frames (the same frames at every level, so results pair up); default 20.
    #[serde(default = "default_mask_frames")]
    pub frames: usize,
    /// The sweeps; empty or absent: the defaults.
    #[serde(default)]
    pub sweeps: Vec<MaskSweep>,
}

fn default_mask_frames() -> usize {
    20
}

/// `[[masks.sweeps]]`: one kind of mask error at several levels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaskSweep {
    /// Short name (file names, tables); default: the kind (`erode`).
    #[serde(default)]
    pub name: Option<String>,
    /// What goes wrong.
    pub kind: MaskKind,
    /// Levels in the kind's unit (whole pixels for `erode`, `dilate`, `shift`; a fraction in
    /// [0, 1) for `wrong`); default: [`MaskKind::default_levels`]. Include 0 (the true mask)
    /// for a clean reference and a breakdown point.
    #[serde(default)]
    pub levels: Vec<f64>,
}

impl MaskSweep {
    /// The sweep's name: `name`, else the kind's.
    pub fn name(&self) -> &str {
        self.name.as_deref().unwrap_or(self.kind.key())
    }

    /// The levels: `levels`, else the kind's defaults.
    pub fn levels(&self) -> Vec<f64> {
        if self.levels.is_empty() {
            self.kind.default_levels().to_vec()
        } else {
            self.levels.clone()
        }
    }
}

/// The kinds of mask error a segmenter makes (`crate::study::masks` applies them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MaskKind {
    /// Erosion by a disc of radius `level` pixels (the mask misses the object's rim).
    Erode,
    /// Dilation by a disc of radius `level` pixels (the mask bleeds into the background).
    Dilate,
    /// Translation by `level` pixels along one image axis, the direction drawn per instance.
    Shift,
    /// A fraction `level` of the mask's pixels wrong: that many object pixels (a slice cut off
    /// along a random direction) are dropped and as many background pixels next to the mask are
    /// added, so the IoU with the true mask is (1 − level) / (1 + level).
    Wrong,
}

impl MaskKind {
    /// Recipe spelling.
    pub fn key(self) -> &'static str {
        match self {
            MaskKind::Erode => "erode",
            MaskKind::Dilate => "dilate",
            MaskKind::Shift => "shift",
            MaskKind::Wrong => "wrong",
        }
    }

    /// Default levels: erode and dilate 0, 2, 4, 8 px; shift 0, 4, 8, 16 px; wrong 0, 0.2,
    /// 0.4, 0.6.
    pub fn default_levels(self) -> &'static [f64] {
        match self {
            MaskKind::Erode | MaskKind::Dilate => &[0.0, 2.0, 4.0, 8.0],
            MaskKind::Shift => &[0.0, 4.0, 8.0, 16.0],
            MaskKind::Wrong => &[0.0, 0.2, 0.4, 0.6],
        }
    }

    /// Whether levels are pixels (else a fraction).
    pub fn in_pixels(self) -> bool {
        !matches!(self, MaskKind::Wrong)
    }
}

impl MaskSweeps {
    /// The sweeps that run: `sweeps`, else one of each kind (erode, dilate, shift, wrong) at
    /// its default levels.
    pub fn effective_sweeps(&self) -> Vec<MaskSweep> {
        if !self.sweeps.is_empty() {
            return self.sweeps.clone();
        }
        [
            MaskKind::Erode,
            MaskKind::Dilate,
            MaskKind::Shift,
            MaskKind::Wrong,
        ]
        .into_iter()
        .map(|kind| MaskSweep {
            name: None,
            kind,
            levels: Vec::new(),
        })
        .collect()
    }
}

/// `[train]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainSettings {
    /// Network configuration name (`small` or `paper`).
    #[serde(default = "default_config")]
    pub config: String,
    /// Epochs.
    pub epochs: usize,
    /// Square crop size, pixels.
    #[serde(default = "default_crop")]
    pub crop: u32,
    /// Batch size.
    #[serde(default = "default_batch")]
    pub batch: usize,
    /// Training seed; derived from the study seed when absent.
    pub seed: Option<u64>,
    /// Learning rate after the warm-up.
    #[serde(default = "default_lr")]
    pub lr: f64,
    /// Linear warm-up, optimiser steps.
    #[serde(default = "default_warmup")]
    pub warmup_steps: usize,
    /// Schedule shape: `cosine` (the default: a cosine decay over the whole run), `short`
    /// (constant, then a cosine decay over the last 40 %), `paper` (the reference's decays at
    /// its epochs 10/20/30/40) or `scaled`.
    #[serde(default)]
    pub schedule: bico_estimator::train::ScheduleKind,
    /// Symmetric objects: `nearest` (GT-equivalent nearest each branch's prediction) or
    /// `mean` (the paper's rule).
    #[serde(default)]
    pub sym_rule: bico_estimator::train::SymRule,
    /// Validation (and a training-log row) every this many optimiser steps, besides each
    /// epoch's end; 0 = epoch ends only.
    #[serde(default = "default_val_every")]
    pub val_every: usize,
    /// Validation instances per validation point (evenly spread; 0 = all).
    #[serde(default = "default_max_val")]
    pub max_val: usize,
    /// Parts each batch is split into, trained on parallel threads (default 2, the machine's
    /// cores; another count changes results in float rounding only).
    #[serde(default = "default_threads")]
    pub threads: usize,
    /// Scene and model points per instance, N = M (and K = N/2 loss points); default: the
    /// network configuration's (500 for `small`, 1000 for `paper`).
    #[serde(default)]
    pub points: Option<usize>,
    /// The network's length unit (`BicoNetConfig::geo_scale`: xyz enters multiplied by it,
    /// predicted coordinates leave divided by it); default: the configuration's (1).
    #[serde(default)]
    pub geo_scale: Option<f32>,
    /// A trained run folder (`bico train --out`, relative to the recipe file) to study instead
    /// of training one: the training set is not generated, the train stage does not run, and
    /// every other key of `[train]` is ignored. Its objects must include the study's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pretrained: Option<String>,
}

fn default_lr() -> f64 {
    bico_estimator::train::bop::DEFAULT_LR
}
fn default_warmup() -> usize {
    bico_estimator::train::bop::DEFAULT_WARMUP_STEPS
}
fn default_val_every() -> usize {
    50
}
fn default_max_val() -> usize {
    64
}
fn default_threads() -> usize {
    2
}

fn default_config() -> String {
    "small".into()
}
fn default_crop() -> u32 {
    64
}
fn default_batch() -> usize {
    8
}

/// `[evaluate]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluateSettings {
    /// Variant names (`pose-reg`, `bcm-s`, `bcm-m`, `bcm`, `full`, `ransac`, `icp`); the
    /// random-pose baseline is always added.
    pub variants: Vec<String>,
    /// The variant whose best/median/worst cases get overlay pictures; default `full`.
    #[serde(default = "default_overlay_variant")]
    pub overlay_variant: String,
    /// Evaluation seed; derived from the study seed when absent.
    pub seed: Option<u64>,
    /// Also score every bin and variant with the BOP19 protocol (AR_VSD, AR_MSSD, AR_MSPD and
    /// their mean AR, `bico score --protocol bop19`): a table beside the ADD-S figures. VSD
    /// renders every estimate, so this costs time; default false.
    #[serde(default)]
    pub bop19: bool,
    /// `[[evaluate.external]]`: estimators run outside bico, read from BOP19 results CSVs and
    /// scored like the variants (see `crate::study::external`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub external: Vec<ExternalEstimator>,
}

/// `[[evaluate.external]]`: one external estimator, `name = "mine"` and
/// `path = "results/mine_{split}.csv"` (relative to the study recipe's folder, or absolute;
/// `{split}` is replaced by each study split's id, e.g. `occlusion-test`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalEstimator {
    /// The name in tables and plots; it must differ from every variant.
    pub name: String,
    /// Path pattern with `{split}` exactly once.
    pub path: String,
}

fn default_overlay_variant() -> String {
    "full".into()
}

/// The variants the estimator offers (estimator::infer's names).
pub const KNOWN_VARIANTS: [&str; 12] = [
    "pose-reg", "bcm-s", "bcm-s-pr", "bcm-m", "bcm-m-pr", "bcm", "full", "full+icp", "ransac",
    "ransac-s", "ransac-m", "icp",
];

/// A stage seed derived from the master seed and a stage name (FNV-1a of the name, mixed).
pub fn derive_seed(master: u64, stage: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in stage.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    let mut z = master ^ h;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl StudyRecipe {
    /// Parses TOML text; `path` is only used in messages.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, RecipeError> {
        let r: StudyRecipe = toml::from_str(text).map_err(|e| RecipeError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        r.validate(path)?;
        Ok(r)
    }

    /// Reads and validates a recipe file.
    pub fn load(path: &Path) -> Result<Self, RecipeError> {
        let text = std::fs::read_to_string(path).map_err(|source| RecipeError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Seed of the training stage.
    pub fn train_seed(&self) -> u64 {
        self.train
            .seed
            .unwrap_or_else(|| derive_seed(self.study.seed, "train"))
    }

    /// Seed of the evaluation stage.
    pub fn eval_seed(&self) -> u64 {
        self.evaluate
            .seed
            .unwrap_or_else(|| derive_seed(self.study.seed, "evaluate"))
    }

    /// Every seed by stage name, for the record.
    pub fn seeds(&self) -> Vec<(String, u64)> {
        let mut v = vec![
            ("study".into(), self.study.seed),
            (
                "generate_train".into(),
                derive_seed(self.study.seed, "generate_train"),
            ),
            (
                "generate_occlusion".into(),
                derive_seed(self.study.seed, "generate_occlusion"),
            ),
            (
                "generate_noise".into(),
                derive_seed(self.study.seed, "generate_noise"),
            ),
            ("train".into(), self.train_seed()),
            ("evaluate".into(), self.eval_seed()),
            (
                "bootstrap".into(),
                derive_seed(self.study.seed, "bootstrap"),
            ),
        ];
        if self.real.is_some() {
            v.push((
                "generate_real".into(),
                derive_seed(self.study.seed, "generate_real"),
            ));
            v.push(("train_real".into(), self.train_real_seed()));
        }
        v
    }

    /// Seed of the sim-to-real training stage.
    pub fn train_real_seed(&self) -> u64 {
        derive_seed(self.train_seed(), "real")
    }

    /// Checks every value; the error names the key.
    ///
    /// The sections are checked in recipe order ([`Self::validate_study`] first,
    /// [`Self::validate_evaluate`] last); the first bad value is the error.
    pub fn validate(&self, path: &Path) -> Result<(), RecipeError> {
        let check = || -> Result<(), Invalid> {
            self.validate_study()?;
            self.validate_train_data()?;
            self.validate_occlusion()?;
            self.validate_real()?;
            self.validate_noise()?;
            self.validate_masks()?;
            self.validate_new_sweeps()?;
            self.validate_train()?;
            self.validate_evaluate()
        };
        check().map_err(|(key, message)| RecipeError::Invalid {
            path: path.to_path_buf(),
            key,
            message,
        })
    }

    /// `[study]`: the name, the objects (built-in, each once), the image size and the number
    /// of bootstrap samples.
    fn validate_study(&self) -> Result<(), Invalid> {
        if self.study.name.trim().is_empty() {
            return bad("study.name", "must not be empty".into());
        }
        if self.study.objects.is_empty() {
            return bad("study.objects", "needs at least one object".into());
        }
        let names = bico_generator::library::builtin_names();
        for (i, o) in self.study.objects.iter().enumerate() {
            if !names.contains(&o.as_str()) {
                return bad(
                    &format!("study.objects[{i}]"),
                    format!(
                        "{o:?} is not a built-in object (known: {})",
                        names.join(", ")
                    ),
                );
            }
            if self.study.objects[..i].contains(o) {
                return bad(
                    &format!("study.objects[{i}]"),
                    format!("{o:?} is listed twice"),
                );
            }
        }
        let [w, h] = self.study.image;
        if !(32..=4096).contains(&w) || !(32..=4096).contains(&h) {
            return bad("study.image", format!("{w}x{h} is outside 32..4096 pixels"));
        }
        if self.study.bootstrap_samples < 10 {
            return bad(
                "study.bootstrap_samples",
                format!(
                    "{} is too few for a 95 % interval (min 10)",
                    self.study.bootstrap_samples
                ),
            );
        }
        Ok(())
    }

    /// `[train_data]`: the frame count.
    fn validate_train_data(&self) -> Result<(), Invalid> {
        if self.train_data.frames == 0 {
            return bad("train_data.frames", "must be at least 1".into());
        }
        Ok(())
    }

    /// `[occlusion]`: the visible-fraction bins and the frames per bin.
    fn validate_occlusion(&self) -> Result<(), Invalid> {
        if self.occlusion.bins.is_empty() {
            return bad("occlusion.bins", "needs at least one bin".into());
        }
        for (i, [lo, hi]) in self.occlusion.bins.iter().enumerate() {
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= *lo && lo < hi && *hi <= 1.0) {
                return bad(
                    &format!("occlusion.bins[{i}]"),
                    format!("[{lo}, {hi}] is not a visible-fraction range 0 <= lo < hi <= 1"),
                );
            }
        }
        if self.occlusion.frames_per_bin == 0 {
            return bad("occlusion.frames_per_bin", "must be at least 1".into());
        }
        Ok(())
    }

    /// `[real]`, when present: the dataset folders (plain names, each once), the frame count
    /// and the epochs.
    fn validate_real(&self) -> Result<(), Invalid> {
        let Some(r) = &self.real else {
            return Ok(());
        };
        if r.datasets.is_empty() {
            return bad("real.datasets", "needs at least one dataset folder".into());
        }
        for (i, d) in r.datasets.iter().enumerate() {
            let plain = !d.is_empty()
                && d.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            if !plain {
                return bad(
                    &format!("real.datasets[{i}]"),
                    format!("{d:?} must be a plain folder name (letters, digits, _ and -)"),
                );
            }
            if r.datasets[..i].contains(d) {
                return bad(
                    &format!("real.datasets[{i}]"),
                    format!("{d:?} is listed twice"),
                );
            }
        }
        if r.frames == 0 {
            return bad("real.frames", "must be at least 1".into());
        }
        if r.epochs == Some(0) {
            return bad("real.epochs", "must be at least 1".into());
        }
        Ok(())
    }

    /// `[noise]`: the recipe and frame count a non-empty sweep list needs, then every sweep
    /// (a unique name, levels >= 0, a valid inline model).
    fn validate_noise(&self) -> Result<(), Invalid> {
        if !self.noise.sweeps.is_empty() {
            if self.noise.recipe.is_none() {
                return bad(
                    "noise.recipe",
                    "required when noise.sweeps is not empty".into(),
                );
            }
            if self.noise.frames == 0 {
                return bad("noise.frames", "must be at least 1".into());
            }
        }
        for (i, s) in self.noise.sweeps.iter().enumerate() {
            let k = format!("noise.sweeps[{i}]");
            let earlier = self.noise.sweeps[..i].iter().map(|o| o.name.as_str());
            check_sweep_name(&format!("{k}.name"), &s.name, earlier, "")?;
            if s.levels.is_empty() {
                return bad(&format!("{k}.levels"), "needs at least one level".into());
            }
            if let Some(l) = s.levels.iter().find(|l| !l.is_finite() || **l < 0.0) {
                return bad(&format!("{k}.levels"), format!("{l} is not a level >= 0"));
            }
            // Exactly one model, and its own parameters (a NaN sigma, a probability above 1).
            match (&s.model, &s.rgb) {
                (Some(m), None) => {
                    if let Err(e) = m.validate() {
                        return bad(&format!("{k}.model.{}", e.field), e.problem);
                    }
                }
                (None, Some(m)) => {
                    if let Err(e) = m.validate() {
                        return bad(&format!("{k}.rgb.{}", e.field), e.problem);
                    }
                }
                _ => {
                    return bad(
                        &k,
                        "needs exactly one of model (a depth model) and rgb (an RGB model)".into(),
                    )
                }
            }
        }
        Ok(())
    }

    /// `[masks]`, when present: a scene recipe (its own or noise's), the frame count and every
    /// effective sweep (a unique name, levels valid for its kind).
    fn validate_masks(&self) -> Result<(), Invalid> {
        let Some(m) = &self.masks else {
            return Ok(());
        };
        if m.recipe.is_none() && self.noise.recipe.is_none() {
            return bad(
                "masks.recipe",
                "required when the recipe has no noise.recipe".into(),
            );
        }
        if m.frames == 0 {
            return bad("masks.frames", "must be at least 1".into());
        }
        let sweeps = m.effective_sweeps();
        for (i, sw) in sweeps.iter().enumerate() {
            let k = format!("masks.sweeps[{i}]");
            let earlier = sweeps[..i].iter().map(|o| o.name());
            check_sweep_name(
                &format!("{k}.name"),
                sw.name(),
                earlier,
                " (give each sweep of a kind a name)",
            )?;
            validate_mask_levels(sw, &k)?;
        }
        Ok(())
    }

    /// `[distance]`, `[holes]` and `[truncation]`, when present: a scene recipe (their own or
    /// noise's), frame counts, distances, fractions and bins.
    fn validate_new_sweeps(&self) -> Result<(), Invalid> {
        let has_recipe = |own: &Option<PathBuf>| own.is_some() || self.noise.recipe.is_some();
        if let Some(d) = &self.distance {
            if !has_recipe(&d.recipe) {
                return bad("distance.recipe", "required without noise.recipe".into());
            }
            if d.frames == 0 {
                return bad("distance.frames", "must be at least 1".into());
            }
            if d.distances_m.is_empty() {
                return bad("distance.distances_m", "needs at least one distance".into());
            }
            if let Some(x) = d
                .distances_m
                .iter()
                .find(|x| !(x.is_finite() && (0.1..=20.0).contains(*x)))
            {
                return bad(
                    "distance.distances_m",
                    format!("{x} is not a distance in 0.1..20 m"),
                );
            }
        }
        if let Some(h) = &self.holes {
            if !has_recipe(&h.recipe) {
                return bad("holes.recipe", "required without noise.recipe".into());
            }
            if h.frames == 0 {
                return bad("holes.frames", "must be at least 1".into());
            }
            let sweeps = h.effective_sweeps();
            for (i, sw) in sweeps.iter().enumerate() {
                let k = format!("holes.sweeps[{i}]");
                let earlier = sweeps[..i].iter().map(|o| o.name());
                check_sweep_name(&format!("{k}.name"), sw.name(), earlier, "")?;
                if let Some(l) = sw
                    .levels()
                    .iter()
                    .find(|l| !(l.is_finite() && (0.0..1.0).contains(*l)))
                {
                    return bad(
                        &format!("{k}.levels"),
                        format!("{l} is not a fraction in [0, 1)"),
                    );
                }
            }
        }
        if let Some(t) = &self.truncation {
            if !has_recipe(&t.recipe) {
                return bad("truncation.recipe", "required without noise.recipe".into());
            }
            if t.frames_per_bin == 0 {
                return bad("truncation.frames_per_bin", "must be at least 1".into());
            }
            for (i, [lo, hi]) in t.effective_bins(&self.occlusion).iter().enumerate() {
                if !(lo.is_finite() && hi.is_finite() && 0.1 <= *lo && lo < hi && *hi <= 1.0) {
                    return bad(
                        &format!("truncation.bins[{i}]"),
                        format!("[{lo}, {hi}] is not a visible-fraction range 0.1 <= lo < hi <= 1"),
                    );
                }
            }
        }
        Ok(())
    }

    /// `[train]`: the network config, epochs, points, geometry scale, crop, batch and
    /// learning rate.
    fn validate_train(&self) -> Result<(), Invalid> {
        if !matches!(self.train.config.as_str(), "small" | "paper") {
            return bad(
                "train.config",
                format!("{:?} is not small or paper", self.train.config),
            );
        }
        if self.train.epochs == 0 {
            return bad("train.epochs", "must be at least 1".into());
        }
        if let Some(p) = self.train.points {
            if !(16..=4096).contains(&p) {
                return bad("train.points", format!("{p} is outside 16..4096"));
            }
        }
        if let Some(g) = self.train.geo_scale {
            if !(g.is_finite() && (1e-3..=1e4).contains(&g)) {
                return bad("train.geo_scale", format!("{g} is outside 0.001..10000"));
            }
        }
        if !(16..=512).contains(&self.train.crop) {
            return bad(
                "train.crop",
                format!("{} is outside 16..512 pixels", self.train.crop),
            );
        }
        if self.train.threads == 0 {
            return bad("train.threads", "must be at least 1".into());
        }
        if self.train.batch == 0 {
            return bad("train.batch", "must be at least 1".into());
        }
        if !(self.train.lr.is_finite() && self.train.lr > 0.0 && self.train.lr <= 1.0) {
            return bad(
                "train.lr",
                format!("{} is not a learning rate in (0, 1]", self.train.lr),
            );
        }
        Ok(())
    }

    /// `[evaluate]`: the variants, then the external estimators, then the overlay variant
    /// (which must be one of either).
    fn validate_evaluate(&self) -> Result<(), Invalid> {
        self.validate_variants()?;
        self.validate_externals()?;
        self.validate_overlay_variant()
    }

    /// `evaluate.variants`: at least one, each known and listed once.
    fn validate_variants(&self) -> Result<(), Invalid> {
        if self.evaluate.variants.is_empty() {
            return bad("evaluate.variants", "needs at least one variant".into());
        }
        for (i, v) in self.evaluate.variants.iter().enumerate() {
            if !KNOWN_VARIANTS.contains(&v.as_str()) {
                return bad(
                    &format!("evaluate.variants[{i}]"),
                    format!("{v:?} is not one of {}", KNOWN_VARIANTS.join(", ")),
                );
            }
            if self.evaluate.variants[..i].contains(v) {
                return bad(
                    &format!("evaluate.variants[{i}]"),
                    format!("{v:?} is listed twice"),
                );
            }
        }
        Ok(())
    }

    /// `evaluate.external`: each a plain name no variant (nor earlier external) has, and a path
    /// with `{split}` exactly once.
    fn validate_externals(&self) -> Result<(), Invalid> {
        for (i, e) in self.evaluate.external.iter().enumerate() {
            let k = format!("evaluate.external[{i}]");
            let plain = !e.name.is_empty()
                && e.name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_-+.".contains(c));
            if !plain {
                return bad(
                    &format!("{k}.name"),
                    format!("{:?} must be letters, digits, _, -, + and .", e.name),
                );
            }
            let taken = self.evaluate.variants.contains(&e.name)
                || KNOWN_VARIANTS.contains(&e.name.as_str())
                || e.name == super::results::RANDOM_VARIANT
                || e.name == super::results::RANDOM_SCENE_VARIANT
                || self.evaluate.external[..i].iter().any(|o| o.name == e.name);
            if taken {
                return bad(
                    &format!("{k}.name"),
                    format!(
                        "{:?} is already a variant or another external's name",
                        e.name
                    ),
                );
            }
            if e.path.matches("{split}").count() != 1 {
                return bad(
                    &format!("{k}.path"),
                    format!("{:?} must hold {{split}} exactly once", e.path),
                );
            }
        }
        Ok(())
    }

    /// `evaluate.overlay_variant`: one of the variants or externals.
    fn validate_overlay_variant(&self) -> Result<(), Invalid> {
        let overlay_ok = self
            .evaluate
            .variants
            .contains(&self.evaluate.overlay_variant)
            || self
                .evaluate
                .external
                .iter()
                .any(|e| e.name == self.evaluate.overlay_variant);
        if !overlay_ok {
            return bad(
                "evaluate.overlay_variant",
                format!(
                    "{:?} is not among evaluate.variants nor evaluate.external",
                    self.evaluate.overlay_variant
                ),
            );
        }
        Ok(())
    }
}

/// A bad recipe value found by [`StudyRecipe::validate`]'s section checks: its key and what is
/// wrong with it (`validate` adds the file to make the [`RecipeError::Invalid`]).
type Invalid = (String, String);

/// The error `Err(Invalid)` for `key`.
fn bad(key: &str, message: String) -> Result<(), Invalid> {
    Err((key.to_string(), message))
}

/// A sweep name at key `key`: `[A-Za-z0-9_]+` and not one of `earlier` (the names before it in
/// its list); `hint` is appended to the message of a repeated name.
fn check_sweep_name<'a>(
    key: &str,
    name: &str,
    mut earlier: impl Iterator<Item = &'a str>,
    hint: &str,
) -> Result<(), Invalid> {
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return bad(key, format!("{name:?} must be [A-Za-z0-9_]+"));
    }
    if earlier.any(|o| o == name) {
        return bad(key, format!("{name:?} is used twice{hint}"));
    }
    Ok(())
}

/// The levels of mask sweep `sw` (key `k`): each finite and >= 0, and whole pixels in 0..=64 for
/// a kind in pixels or a fraction below 1 otherwise.
fn validate_mask_levels(sw: &MaskSweep, k: &str) -> Result<(), Invalid> {
    for (j, l) in sw.levels().iter().enumerate() {
        let key = format!("{k}.levels[{j}]");
        if !l.is_finite() || *l < 0.0 {
            return bad(&key, format!("{l} is not a level >= 0"));
        }
        if sw.kind.in_pixels() && (l.fract() != 0.0 || *l > 64.0) {
            return bad(
                &key,
                format!("{l}: {} levels are whole pixels in 0..=64", sw.kind.key()),
            );
        }
        if !sw.kind.in_pixels() && *l >= 1.0 {
            return bad(&key, format!("{l}: a fraction of the mask must be < 1"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> String {
        let objs: Vec<String> = bico_generator::library::builtin_names()
            .iter()
            .take(2)
            .map(|s| format!("{s:?}"))
            .collect();
        format!(
            r#"
[study]
name = "t"
seed = 3
objects = [{}]
bootstrap_samples = 50

[train_data]
recipe = "tabletop.toml"
frames = 4

[occlusion]
recipe = "occlusion-sweep.toml"
bins = [[0.9, 1.0], [0.5, 0.6]]
frames_per_bin = 2

[noise]
recipe = "noise-sweep.toml"
frames = 2

[[noise.sweeps]]
name = "kinect_axial"
model = {{ model = "kinect_v1", lateral_base_px = 0.0, lateral_angle_px = 0.0 }}
levels = [0.0, 2.0]

[train]
epochs = 1

[evaluate]
variants = ["pose-reg", "full", "icp"]
"#,
            objs.join(", ")
        )
    }

    fn parse(text: &str) -> Result<StudyRecipe, RecipeError> {
        StudyRecipe::from_toml(text, Path::new("t.toml"))
    }

    #[test]
    fn base_recipe_parses_with_defaults() {
        let r = parse(&base()).unwrap();
        assert_eq!(r.study.image, [320, 240]);
        assert_eq!(r.train.config, "small");
        assert_eq!(r.evaluate.overlay_variant, "full");
        assert_eq!(r.noise.sweeps[0].levels, vec![0.0, 2.0]);
        match r.noise.sweeps[0].model.as_ref().expect("a depth sweep") {
            DepthNoiseModel::KinectV1(k) => {
                assert_eq!(k.lateral_base_px, 0.0);
                assert!(k.axial_base_m > 0.0);
            }
            m => panic!("wrong model {m:?}"),
        }
    }

    #[test]
    fn errors_name_the_key() {
        let cases = [
            ("frames = 4", "frames = 0", "train_data.frames"),
            ("[0.5, 0.6]", "[0.6, 0.5]", "occlusion.bins[1]"),
            ("epochs = 1", "epochs = 1\ncrop = 4", "train.crop"),
            ("epochs = 1", "epochs = 1\nlr = -0.1", "train.lr"),
            ("epochs = 1", "epochs = 1\npoints = 8", "train.points"),
            (
                "epochs = 1",
                "epochs = 1\ngeo_scale = 0.0",
                "train.geo_scale",
            ),
            (
                "epochs = 1",
                "epochs = 1\ngeo_scale = nan",
                "train.geo_scale",
            ),
            ("epochs = 1", "epochs = 1\nlr = nan", "train.lr"),
            ("epochs = 1", "epochs = 1\nthreads = 0", "train.threads"),
            ("\"icp\"]", "\"icp\", \"magic\"]", "evaluate.variants[3]"),
            (
                "levels = [0.0, 2.0]",
                "levels = [-1.0]",
                "noise.sweeps[0].levels",
            ),
            (
                "bootstrap_samples = 50",
                "bootstrap_samples = 5",
                "study.bootstrap_samples",
            ),
            // Inside the sweep's inline model table: an impossible value and a typo.
            (
                "lateral_angle_px = 0.0 }",
                "lateral_angle_px = 0.0, axial_base_m = -0.001 }",
                "noise.sweeps[0].model.axial_base_m",
            ),
            (
                "lateral_angle_px = 0.0 }",
                "lateral_angle_px = 0.0, lateral_bsae_px = 1.0 }",
                "lateral_bsae_px",
            ),
        ];
        for (from, to, key) in cases {
            let text = base().replacen(from, to, 1);
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains("t.toml"), "{key}: {e}");
        }
        let e = parse(&base().replacen("objects = [", "objects = [\"no_such_thing\", ", 1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("study.objects[0]"), "{e}");
    }

    #[test]
    fn new_sweeps_have_documented_defaults_and_checked_values() {
        let text = format!(
            "{}\n[distance]\n\n[holes]\n\n[truncation]\n\n[[noise.sweeps]]\nname = \"blur\"\n\
             rgb = {{ model = \"gaussian_blur\" }}\nlevels = [0.0, 4.0]\n",
            base()
        );
        let r = parse(&text).unwrap();
        let d = r.distance.as_ref().unwrap();
        assert_eq!((d.frames, d.distances_m.len()), (20, 6));
        assert_eq!((d.distances_m[0], d.distances_m[5]), (0.4, 3.0));
        let h = r.holes.as_ref().unwrap().effective_sweeps();
        assert_eq!(h.len(), 2);
        assert_eq!((h[0].name(), h[1].name()), ("random", "blobs"));
        assert_eq!(h[1].levels(), vec![0.0, 0.3, 0.6, 0.9]);
        let t = r.truncation.as_ref().unwrap();
        assert_eq!(t.frames_per_bin, 10);
        assert_eq!(t.effective_bins(&r.occlusion), &r.occlusion.bins[..]);
        assert!(r.noise.sweeps[1].rgb.is_some() && r.noise.sweeps[1].model.is_none());

        let cases = [
            (
                "[distance]\n",
                "[distance]\ndistances_m = [0.0]\n",
                "distance.distances_m",
            ),
            (
                "[distance]\n",
                "[distance]\nframes = 0\n",
                "distance.frames",
            ),
            (
                "[holes]\n",
                "[holes]\n[[holes.sweeps]]\nkind = \"random\"\nlevels = [0.0, 1.0]\n",
                "holes.sweeps[0].levels",
            ),
            (
                "[holes]\n",
                "[holes]\n[[holes.sweeps]]\nkind = \"speckle\"\n",
                "speckle",
            ),
            (
                "[truncation]\n",
                "[truncation]\nbins = [[0.0, 0.1]]\n",
                "truncation.bins[0]",
            ),
            (
                "rgb = { model = \"gaussian_blur\" }",
                "rgb = { model = \"gaussian_blur\", sigma_px = -1.0 }",
                "noise.sweeps[1].rgb.sigma_px",
            ),
            (
                "rgb = { model = \"gaussian_blur\" }",
                "rgb = { model = \"gaussian_blur\" }\nmodel = { model = \"kinect_v1\" }",
                "exactly one of model",
            ),
            (
                "rgb = { model = \"gaussian_blur\" }",
                "",
                "exactly one of model",
            ),
        ];
        for (from, to, key) in cases {
            let e = parse(&text.replacen(from, to, 1)).unwrap_err().to_string();
            assert!(e.contains(key), "{key}: {e}");
        }
    }

    #[test]
    fn mask_sweeps_have_documented_defaults_and_checked_levels() {
        let r = parse(&format!("{}\n[masks]\n", base())).unwrap();
        let m = r.masks.as_ref().unwrap();
        assert_eq!(m.frames, 20);
        let sw = m.effective_sweeps();
        let names: Vec<&str> = sw.iter().map(|s| s.name()).collect();
        assert_eq!(names, ["erode", "dilate", "shift", "wrong"]);
        assert_eq!(sw[0].levels(), [0.0, 2.0, 4.0, 8.0]);
        assert_eq!(sw[2].levels(), [0.0, 4.0, 8.0, 16.0]);
        assert_eq!(sw[3].levels(), [0.0, 0.2, 0.4, 0.6]);
        let one =
            "\n[masks]\nframes = 3\n[[masks.sweeps]]\nkind = \"erode\"\nlevels = [0.0, 2.0]\n";
        let r = parse(&format!("{}{one}", base())).unwrap();
        assert_eq!(r.masks.unwrap().effective_sweeps().len(), 1);
        let cases = [
            (
                "levels = [0.0, 2.0]\n",
                "levels = [0.0, 2.5]\n",
                "masks.sweeps[0].levels[1]",
            ),
            (
                "levels = [0.0, 2.0]\n",
                "levels = [-1.0]\n",
                "masks.sweeps[0].levels[0]",
            ),
            (
                "kind = \"erode\"\nlevels = [0.0, 2.0]",
                "kind = \"wrong\"\nlevels = [1.0]",
                "masks.sweeps[0].levels[0]",
            ),
            ("frames = 3", "frames = 0", "masks.frames"),
            ("kind = \"erode\"", "kind = \"blur\"", "blur"),
            (
                "levels = [0.0, 2.0]\n",
                "levels = [0.0, 2.0]\n[[masks.sweeps]]\nkind = \"erode\"\n",
                "masks.sweeps[1].name",
            ),
        ];
        for (from, to, key) in cases {
            let text = format!("{}{}", base(), one.replacen(from, to, 1));
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains("t.toml"), "{key}: {e}");
        }
        // Without any generator recipe for the scenes.
        let b = base();
        let (head, tail) = (
            &b[..b.find("[noise]").unwrap()],
            &b[b.find("[train]").unwrap()..],
        );
        let e = parse(&format!("{head}{tail}{one}"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("masks.recipe"), "{e}");
        assert!(parse(&format!(
            "{head}{tail}{}",
            one.replacen("frames = 3", "frames = 3\nrecipe = \"noise-sweep.toml\"", 1)
        ))
        .is_ok());
    }

    #[test]
    fn external_estimators_are_checked() {
        let ext = |name: &str, path: &str| {
            format!(
                "{}\n[[evaluate.external]]\nname = \"{name}\"\npath = \"{path}\"\n",
                base()
            )
        };
        let r = parse(&ext("mine", "res/mine_{split}.csv")).unwrap();
        assert_eq!(r.evaluate.external[0].name, "mine");
        let r2 = parse(&ext("mine", "res/mine_{split}.csv").replacen(
            "variants = [",
            "overlay_variant = \"mine\"\nvariants = [",
            1,
        ))
        .unwrap();
        assert_eq!(r2.evaluate.overlay_variant, "mine");
        for (name, path, key) in [
            ("icp", "a_{split}.csv", "evaluate.external[0].name"),
            ("random", "a_{split}.csv", "evaluate.external[0].name"),
            ("my method", "a_{split}.csv", "evaluate.external[0].name"),
            ("mine", "a.csv", "evaluate.external[0].path"),
            ("mine", "{split}/{split}.csv", "evaluate.external[0].path"),
        ] {
            let e = parse(&ext(name, path)).unwrap_err().to_string();
            assert!(e.contains(key), "{name} {path}: {e}");
        }
        let twice = format!(
            "{}[[evaluate.external]]\nname = \"mine\"\npath = \"b_{{split}}.csv\"\n",
            ext("mine", "a_{split}.csv")
        );
        let e = parse(&twice).unwrap_err().to_string();
        assert!(e.contains("evaluate.external[1].name"), "{e}");
    }

    #[test]
    fn unknown_keys_are_rejected() {
        let e = parse(&base().replacen("[train]", "[train]\nlearning_rate = 3", 1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("learning_rate"), "{e}");
    }

    #[test]
    fn shipped_study_recipes_are_valid() {
        let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
        for name in ["study-quick.toml", "study-full.toml"] {
            let r = StudyRecipe::load(&scenes.join(name)).unwrap_or_else(|e| panic!("{e}"));
            assert!(r.evaluate.variants.iter().any(|v| v == "full"));
            assert!(
                r.noise.sweeps.len() >= 3,
                "{name}: Kinect axial, lateral, quantisation"
            );
        }
    }

    #[test]
    fn derived_seeds_differ_by_stage_and_are_stable() {
        let r = parse(&base()).unwrap();
        let s = r.seeds();
        let mut v: Vec<u64> = s.iter().map(|x| x.1).collect();
        v.sort();
        v.dedup();
        assert_eq!(v.len(), s.len());
        assert_eq!(derive_seed(3, "train"), r.train_seed());
        assert_eq!(derive_seed(3, "train"), derive_seed(3, "train"));
    }
}
