//! Sensor models: turn a clean rendered depth map (and RGB image) into what a real RGB-D camera
//! would deliver, so that sensor noise becomes an independent variable of a study.
//!
//! Every depth model implements [`DepthNoise`] and is one variant of the serde-friendly
//! [`DepthNoiseModel`] enum (`{"model": "gaussian", "sigma_m": 0.001}` in a recipe); a
//! [`NoiseChain`] applies several in order. RGB models are the same, with [`RgbNoise`],
//! [`RgbNoiseModel`] and [`RgbNoiseChain`]. Each model has one `level` knob for sweeps:
//! `0` = no effect (output bit-identical to the input), `1` = the literature default, `2` =
//! twice as strong; each model documents what `level` scales, and cites the publication its
//! formulas and constants come from.
//!
//! Conventions: depth is planar z in metres with `0` meaning "no reading"; normals are
//! camera-frame unit vectors turned towards the camera (as in [`crate::render::Frame`]); pixel
//! `(u, v)` has its centre at integer coordinates; θ is the angle between the surface normal and
//! the viewing ray.
//!
//! Guarantees, tested for every model: the clean depth is never modified (models write into a
//! copy); a pixel without a reading never gets one from additive or multiplicative noise (only
//! resampling models move existing readings); output depths are finite and `>= 0` (a reading
//! pushed to `<= 0` by noise is dropped to 0); the result is a pure function of the inputs and
//! the seed, whatever the number of rayon threads (random numbers come from per-row streams
//! keyed by `(seed, row)`, see `rng`; parallel blocks of rows have fixed sizes). This module
//! never renders, never writes files and never decides which model a study uses.
//!
//! Layout: this file holds the pipeline ([`DepthNoise`], [`DepthNoiseModel`], [`NoiseChain`]);
//! `input` what a frame gives the models ([`SensorInput`]); `rows` the row kernels the models
//! share (per-pixel noise, shift-then-noise resampling, discontinuity dropout); `simd` the
//! AVX2 instance of a row loop; `rng` the per-row random streams; one file per model, and
//! `rgb` for the RGB models.

use bico_dataset::DepthMap;
use serde::{Deserialize, Serialize};

mod azure;
mod distortion;
mod edge;
mod gaussian;
mod grazing;
mod holes;
mod input;
mod kinect_v1;
mod multiplicative;
mod params;
mod quantisation;
mod rgb;
mod rng;
mod rows;
mod shadow;
mod simd;

pub use azure::AzureKinect;
pub use distortion::LowFrequencyDistortion;
pub use edge::EdgeDropout;
pub use gaussian::Gaussian;
pub use grazing::GrazingDropout;
pub use holes::RandomHoles;
pub(crate) use input::fast_acos;
pub use input::{SensorError, SensorInput};
pub use kinect_v1::KinectV1;
pub use multiplicative::Multiplicative;
pub use params::ParamError;
pub use quantisation::DisparityQuantisation;
pub use rgb::{
    ExposureJitter, GaussianBlur, RgbNoise, RgbNoiseChain, RgbNoiseModel, ShotNoise,
    WhiteBalanceJitter,
};
pub(crate) use rng::{mix_seed, Normals, RowNormals};
pub(crate) use rows::{
    drop_discontinuities, drop_discontinuities_or, par_map_copy, per_pixel, sanitize,
    shift_then_noise, valid, where_valid,
};
pub use shadow::ProjectorShadow;

/// One depth-sensor effect. Implementations read `input` (the clean render) and the current
/// state `depth` (the output of earlier models in a chain) and modify `depth` in place; they
/// never modify the clean depth. The same `(input, depth, seed)` gives the same bytes on any
/// thread count. A `depth` whose size differs from `input`'s is left unchanged.
pub trait DepthNoise: Send + Sync {
    /// Short snake_case name (the serde tag of its [`DepthNoiseModel`] variant).
    fn name(&self) -> &'static str;
    /// Applies the effect to `depth` (metres, 0 = no reading), drawing randomness from `seed`.
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, seed: u64);
}

/// Every depth model, for recipes: `{"model": "kinect_v1", "level": 1.5}` (fields not given
/// take their defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum DepthNoiseModel {
    /// See [`Gaussian`].
    Gaussian(Gaussian),
    /// See [`Multiplicative`].
    Multiplicative(Multiplicative),
    /// See [`KinectV1`].
    KinectV1(KinectV1),
    /// See [`DisparityQuantisation`].
    DisparityQuantisation(DisparityQuantisation),
    /// See [`EdgeDropout`].
    EdgeDropout(EdgeDropout),
    /// See [`GrazingDropout`].
    GrazingDropout(GrazingDropout),
    /// See [`RandomHoles`].
    RandomHoles(RandomHoles),
    /// See [`ProjectorShadow`].
    ProjectorShadow(ProjectorShadow),
    /// See [`AzureKinect`].
    AzureKinect(AzureKinect),
    /// See [`LowFrequencyDistortion`].
    LowFrequencyDistortion(LowFrequencyDistortion),
}

impl DepthNoiseModel {
    fn inner(&self) -> &dyn DepthNoise {
        match self {
            Self::Gaussian(m) => m,
            Self::Multiplicative(m) => m,
            Self::KinectV1(m) => m,
            Self::DisparityQuantisation(m) => m,
            Self::EdgeDropout(m) => m,
            Self::GrazingDropout(m) => m,
            Self::RandomHoles(m) => m,
            Self::ProjectorShadow(m) => m,
            Self::AzureKinect(m) => m,
            Self::LowFrequencyDistortion(m) => m,
        }
    }

    /// The model's `level` knob.
    pub fn level(&self) -> f32 {
        match self {
            Self::Gaussian(m) => m.level,
            Self::Multiplicative(m) => m.level,
            Self::KinectV1(m) => m.level,
            Self::DisparityQuantisation(m) => m.level,
            Self::EdgeDropout(m) => m.level,
            Self::GrazingDropout(m) => m.level,
            Self::RandomHoles(m) => m.level,
            Self::ProjectorShadow(m) => m.level,
            Self::AzureKinect(m) => m.level,
            Self::LowFrequencyDistortion(m) => m.level,
        }
    }

    /// The same model with its `level` set to `level`.
    pub fn with_level(self, level: f32) -> Self {
        match self {
            Self::Gaussian(m) => Self::Gaussian(m.with_level(level)),
            Self::Multiplicative(m) => Self::Multiplicative(m.with_level(level)),
            Self::KinectV1(m) => Self::KinectV1(m.with_level(level)),
            Self::DisparityQuantisation(m) => Self::DisparityQuantisation(m.with_level(level)),
            Self::EdgeDropout(m) => Self::EdgeDropout(m.with_level(level)),
            Self::GrazingDropout(m) => Self::GrazingDropout(m.with_level(level)),
            Self::RandomHoles(m) => Self::RandomHoles(m.with_level(level)),
            Self::ProjectorShadow(m) => Self::ProjectorShadow(m.with_level(level)),
            Self::AzureKinect(m) => Self::AzureKinect(m.with_level(level)),
            Self::LowFrequencyDistortion(m) => Self::LowFrequencyDistortion(m.with_level(level)),
        }
    }

    /// Every model with its literature defaults (level 1), in a fixed order.
    pub fn all_defaults() -> Vec<Self> {
        vec![
            Self::Gaussian(Gaussian::default()),
            Self::Multiplicative(Multiplicative::default()),
            Self::KinectV1(KinectV1::default()),
            Self::DisparityQuantisation(DisparityQuantisation::default()),
            Self::EdgeDropout(EdgeDropout::default()),
            Self::GrazingDropout(GrazingDropout::default()),
            Self::RandomHoles(RandomHoles::default()),
            Self::ProjectorShadow(ProjectorShadow::default()),
            Self::AzureKinect(AzureKinect::default()),
            Self::LowFrequencyDistortion(LowFrequencyDistortion::default()),
        ]
    }
}

impl DepthNoise for DepthNoiseModel {
    fn name(&self) -> &'static str {
        self.inner().name()
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, seed: u64) {
        self.inner().apply(input, depth, seed)
    }
}

/// Depth models applied in order, each to the previous one's output.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NoiseChain {
    /// The models, first applied first.
    pub models: Vec<DepthNoiseModel>,
}

impl NoiseChain {
    /// A chain of `models`.
    pub fn new(models: Vec<DepthNoiseModel>) -> Self {
        Self { models }
    }

    /// The same chain with every model's `level` set to `level` (for one-knob sweeps).
    pub fn with_level(self, level: f32) -> Self {
        Self {
            models: self
                .models
                .into_iter()
                .map(|m| m.with_level(level))
                .collect(),
        }
    }

    /// The noisy copy of `input`'s clean depth. Non-finite or negative clean values are read as
    /// "no reading" (0) first. Model `i` draws from a stream derived from `(seed, i)`, so the
    /// result depends only on the inputs, the chain and `seed`.
    pub fn apply(&self, input: &SensorInput<'_>, seed: u64) -> DepthMap {
        let clean = input.clean_depth();
        let depth_data = par_map_copy(&clean.data, sanitize);
        let mut depth = DepthMap {
            width: clean.width,
            height: clean.height,
            data: depth_data,
        };
        for (i, m) in self.models.iter().enumerate() {
            m.apply(input, &mut depth, mix_seed(seed, i as u64 + 1));
        }
        depth
    }
}

/// True when a level knob switches its model off (0, negative or NaN).
#[inline]
pub(crate) fn off(level: f32) -> bool {
    !(level > 0.0 && level.is_finite())
}

#[cfg(test)]
mod test_util;
#[cfg(test)]
mod tests;
