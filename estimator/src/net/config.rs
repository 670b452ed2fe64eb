//! The BiCo-Net layer-size configuration, saved inside every checkpoint.
//!
//! `paper()` reproduces the reference layer sizes of docs/estimator.md §3; `small()` keeps the same
//! topology at reduced widths so that a training step fits this CPU. This module only describes
//! sizes: it must never allocate tensors or depend on a backend.

use serde::{Deserialize, Serialize};

use crate::sample::{CropMode, SampleConfig, SceneNormals};

/// Which value range the image branch's first convolution sees (docs/estimator.md §2.8). Samples
/// always carry the crop as (x/255 − μ)/σ ([`crate::sample::normalise`]); the network maps it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputScale {
    /// (x/255 − μ)/σ, about −2.1..2.6: what checkpoints written before this setting existed
    /// were trained on (a stored configuration without the field reads as this).
    Unit,
    /// The reference DenseFusion / BiCo-Net training input: (x − μ)/σ on the 0–255 values,
    /// about −2.1..1136.
    Reference,
}

impl InputScale {
    fn legacy() -> Self {
        InputScale::Unit
    }
}

/// Widths of the image branch (ResNet trunk without batch norm, PSP module, decoder).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageConfig {
    /// Output channels of the 7×7 stride-2 stem (64 in the paper).
    pub stem: usize,
    /// Output channels of ResNet layers 1..4 (64, 128, 256, 512).
    pub widths: [usize; 4],
    /// BasicBlocks per layer (2, 2, 2, 2 for ResNet-18). Blocks after the first of layers 3
    /// and 4 use dilation 2 and 4.
    pub blocks: [usize; 4],
    /// Pooled sizes of the PSP priors (1, 2, 3, 6).
    pub psp_sizes: Vec<usize>,
    /// Output channels of the PSP bottleneck (1024).
    pub psp_out: usize,
    /// Output channels of the three ×2 upsampling stages (256, 64, 64).
    pub up: [usize; 3],
    /// Per-pixel embedding dimension (32).
    pub emb_dim: usize,
    /// Channel-wise dropout (Dropout2d 0.3 / 0.15 / 0.15) in training.
    pub dropout: bool,
    /// Input value range: `paper` uses the reference's (§2.8, inputs up to about 1136 into a
    /// network without batch norm), `small` the unit range, which trains stably at the small
    /// widths and short schedules this CPU allows; absent in old checkpoints:
    /// [`InputScale::Unit`].
    #[serde(default = "InputScale::legacy")]
    pub input_scale: InputScale,
    /// Standardise each embedding channel over the crop's pixels (zero mean, unit variance
    /// per instance) after the final 1×1 conv. Without batch norm and on unit-range inputs the
    /// raw embedding barely varies across pixels at initialisation (a spread about 1/300 of
    /// the geometry's), so the colour path starts nearly silent; the reference instead feeds
    /// 0–255 inputs. False in `paper` and in checkpoints written before this setting.
    #[serde(default)]
    pub emb_norm: bool,
}

/// Widths of a DenseFusion-style per-point encoder (`PoseNetFeat` / `ModelFeat`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EncoderConfig {
    /// First per-point layer of each path (64).
    pub c1: usize,
    /// Second per-point layer of each path (128).
    pub c2: usize,
    /// First layer of the pooled global branch (512).
    pub g1: usize,
    /// Second layer of the pooled global branch, the global width (1024).
    pub g2: usize,
    /// Output width after the fusion layer conv5 (512): F^S / F^M.
    pub out: usize,
}

impl EncoderConfig {
    /// Width of the fused per-point feature before conv5: 2·c1 + 2·c2 + g2 (1408 in the paper).
    pub fn fused(&self) -> usize {
        2 * self.c1 + 2 * self.c2 + self.g2
    }
}

/// The whole network's sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BicoNetConfig {
    /// Scene points N per instance (1000 in the paper).
    pub n_points: usize,
    /// Model (CAD) points M per instance (1000 in the paper). The pooling here averages over
    /// whatever count is passed, so M may differ from N.
    pub m_points: usize,
    /// Loss model points K (500).
    pub k_points: usize,
    /// Nominal square crop side in pixels (a multiple of 8): what batches are built at in fixed
    /// mode. The network itself accepts any H, W that are multiples of 8.
    pub crop: usize,
    /// Number of object classes; every head has C·n_classes outputs and selects the instance's
    /// class (21 YCB-V, 13 LineMOD, 8 LM-O, 1 for a single-object model).
    pub n_classes: usize,
    /// Image branch.
    pub image: ImageConfig,
    /// Scene encoder (geometry xyz + normal, 6 channels; colour = image embedding).
    pub scene: EncoderConfig,
    /// Model encoder (geometry xyz + normal, 6 channels; colour = raw RGB, 3 channels).
    pub model: EncoderConfig,
    /// g^S: two per-point layers then mean pooling (512, 1024).
    pub global_s: [usize; 2],
    /// p^S, the pose feature (512, 1024).
    pub pose_s: [usize; 2],
    /// g^M (512, 512: the code's 512, not the figure's 1024).
    pub global_m: [usize; 2],
    /// Hidden widths of every head's 4-layer MLP (1024, 512, 128).
    pub head: [usize; 3],
    /// Length unit of the network's geometry: scene and CAD xyz enter multiplied by it, and
    /// the predicted coordinates and translation offsets come out divided by it, so the loss
    /// and every caller stay in metres. 1 (metres, the reference's) for `paper` and for
    /// checkpoints written before this setting existed.
    #[serde(default = "unit_geo_scale")]
    pub geo_scale: f32,
    /// One set of output rows shared by every class instead of `n_classes` sets (the heads
    /// then learn from the whole batch, and the object enters through the model encoder's
    /// features alone). False for `paper` and for checkpoints written before this setting.
    #[serde(default)]
    pub class_agnostic: bool,
    /// Layer-normalise every hidden per-point layer of the encoders, the pooled branches and
    /// the heads (before each ReLU). The reference has no normalisation; false for `paper`
    /// and for checkpoints written before this setting.
    #[serde(default)]
    pub norm: bool,
}

fn unit_geo_scale() -> f32 {
    1.0
}

/// The `small` network's [`BicoNetConfig::geo_scale`]: xyz in units of 1/30 m, so an object's
/// centred points span about ±1 instead of ±0.03 and are not drowned by the unit normals and the
/// biases of the first layer. Chosen by a measured sweep over 1, 10, 30 and 100 (`docs/training.md`,
/// "Third round").
pub const SMALL_GEO_SCALE: f32 = 30.0;

impl BicoNetConfig {
    /// The reference layer sizes (docs/estimator.md §3) for `n_classes` objects: about 36.36 M
    /// parameters at 21 classes.
    pub fn paper(n_classes: usize) -> Self {
        Self {
            n_points: 1000,
            m_points: 1000,
            k_points: 500,
            crop: 160,
            n_classes,
            image: ImageConfig {
                stem: 64,
                widths: [64, 128, 256, 512],
                blocks: [2, 2, 2, 2],
                psp_sizes: vec![1, 2, 3, 6],
                psp_out: 1024,
                up: [256, 64, 64],
                emb_dim: 32,
                dropout: true,
                input_scale: InputScale::Reference,
                emb_norm: false,
            },
            scene: EncoderConfig {
                c1: 64,
                c2: 128,
                g1: 512,
                g2: 1024,
                out: 512,
            },
            model: EncoderConfig {
                c1: 64,
                c2: 128,
                g1: 512,
                g2: 1024,
                out: 512,
            },
            global_s: [512, 1024],
            pose_s: [512, 1024],
            global_m: [512, 512],
            head: [1024, 512, 128],
            geo_scale: 1.0,
            class_agnostic: false,
            norm: false,
        }
    }

    /// The small topology at toy widths (N = 48, M = 40, K = 24, 16 px crops), for debug-mode
    /// tests and smoke runs only: it trains in milliseconds and learns little.
    pub fn toy(n_classes: usize) -> Self {
        let mut c = Self::small(n_classes);
        c.n_points = 48;
        c.m_points = 40;
        c.k_points = 24;
        c.crop = 16;
        c.image.stem = 8;
        c.image.widths = [8, 8, 16, 16];
        c.image.psp_out = 16;
        c.image.up = [16, 8, 8];
        c.image.emb_dim = 8;
        c.image.dropout = false;
        let enc = EncoderConfig {
            c1: 8,
            c2: 16,
            g1: 32,
            g2: 64,
            out: 32,
        };
        c.scene = enc.clone();
        c.model = enc;
        c.global_s = [32, 64];
        c.pose_s = [32, 64];
        c.global_m = [32, 32];
        c.head = [64, 32, 16];
        // Metres: the unit tests' step counts and rates were set for it (at 30 the outputs'
        // first steps are 30 times smaller in metres, so a 30-step overfit needs more steps).
        c.geo_scale = 1.0;
        c
    }

    /// The same topology at about 1/8 of the widths (1/4 for the image stem), one BasicBlock
    /// per ResNet layer, N = M = 500, K = 250, 80 px crops: trains a batch of 8 in about a
    /// second or less on a 2-core CPU.
    pub fn small(n_classes: usize) -> Self {
        Self {
            n_points: 500,
            m_points: 500,
            k_points: 250,
            crop: 80,
            n_classes,
            image: ImageConfig {
                stem: 16,
                widths: [16, 32, 48, 64],
                blocks: [1, 1, 1, 1],
                psp_sizes: vec![1, 2, 3, 6],
                psp_out: 128,
                up: [64, 32, 32],
                emb_dim: 32,
                dropout: true,
                // A deliberate deviation from the reference (see InputScale): the CPU-sized
                // network trains on unit-range inputs; `paper` keeps the reference scale.
                input_scale: InputScale::Unit,
                emb_norm: false,
            },
            scene: EncoderConfig {
                c1: 32,
                c2: 64,
                g1: 128,
                g2: 256,
                out: 128,
            },
            model: EncoderConfig {
                c1: 32,
                c2: 64,
                g1: 128,
                g2: 256,
                out: 128,
            },
            global_s: [128, 256],
            pose_s: [128, 256],
            global_m: [128, 128],
            head: [256, 128, 64],
            geo_scale: SMALL_GEO_SCALE,
            class_agnostic: false,
            norm: false,
        }
    }

    /// Checks the sizes for consistency; returns a description of the first problem.
    pub fn validate(&self) -> Result<(), String> {
        if self.n_points == 0 || self.m_points == 0 || self.k_points == 0 {
            return Err("n_points, m_points and k_points must be positive".into());
        }
        if self.crop == 0 || !self.crop.is_multiple_of(8) {
            return Err(format!(
                "crop {} must be a positive multiple of 8",
                self.crop
            ));
        }
        if self.n_classes == 0 {
            return Err("n_classes must be positive".into());
        }
        if self.image.psp_sizes.is_empty() || self.image.psp_sizes.contains(&0) {
            return Err("psp_sizes must be non-empty and positive".into());
        }
        if !(self.geo_scale.is_finite() && self.geo_scale > 0.0) {
            return Err(format!("geo_scale {} must be positive", self.geo_scale));
        }
        if self.image.blocks.contains(&0) {
            return Err("every ResNet layer needs at least one block".into());
        }
        Ok(())
    }
}

/// Kept beside the network configuration: the sampler reads no network type.
impl SampleConfig {
    /// The evaluation configuration matching a network: its N, M and fixed crop side, no
    /// augmentation, at least 50 valid pixels (the reference's YCB threshold).
    pub fn for_net(net: &BicoNetConfig) -> Self {
        Self {
            n_points: net.n_points,
            m_points: net.m_points,
            crop: CropMode::Fixed(net.crop as u32),
            augment: None,
            min_valid_points: 50,
            normals: SceneNormals::TowardsCamera,
        }
    }
}
