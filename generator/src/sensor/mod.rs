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

use bico_dataset::{DepthMap, Intrinsics};
use glam::Vec3;
use image::RgbImage;
use serde::{Deserialize, Serialize};

mod azure;
mod distortion;
mod edge;
mod gaussian;
mod grazing;
mod holes;
mod kinect_v1;
mod multiplicative;
mod params;
mod quantisation;
mod rgb;
mod rng;
mod shadow;
mod simd;

pub use azure::AzureKinect;
pub use distortion::LowFrequencyDistortion;
pub use edge::EdgeDropout;
pub use gaussian::Gaussian;
pub use grazing::GrazingDropout;
pub use holes::RandomHoles;
pub use kinect_v1::KinectV1;
pub use multiplicative::Multiplicative;
pub use params::ParamError;
pub use quantisation::DisparityQuantisation;
pub use rgb::{
    ExposureJitter, GaussianBlur, RgbNoise, RgbNoiseChain, RgbNoiseModel, ShotNoise,
    WhiteBalanceJitter,
};
pub(crate) use rng::{mix_seed, Normals, RowNormals};
pub use shadow::ProjectorShadow;

/// Errors building a [`SensorInput`]: an image whose size differs from the camera's.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SensorError {
    /// `what` ("clean_depth", "normals", "rgb") has `got` pixels where the camera has `want`.
    #[error("sensor input {what}: {got} pixels, camera has {want}")]
    SizeMismatch {
        /// Which input.
        what: &'static str,
        /// Pixel count found.
        got: usize,
        /// Pixel count of the camera (`width × height`).
        want: usize,
    },
}

/// What a sensor model may look at: the clean render, validated to share the camera's size.
#[derive(Debug, Clone, Copy)]
pub struct SensorInput<'a> {
    clean_depth: &'a DepthMap,
    normals: Option<&'a [Vec3]>,
    rgb: Option<&'a RgbImage>,
    camera: &'a Intrinsics,
}

impl<'a> SensorInput<'a> {
    /// Clean planar depth (metres, 0 = no reading) seen through `camera`; the depth map must be
    /// `camera.width × camera.height`.
    pub fn new(clean_depth: &'a DepthMap, camera: &'a Intrinsics) -> Result<Self, SensorError> {
        let want = camera.width as usize * camera.height as usize;
        if clean_depth.width != camera.width
            || clean_depth.height != camera.height
            || clean_depth.data.len() != want
        {
            return Err(SensorError::SizeMismatch {
                what: "clean_depth",
                got: clean_depth.data.len(),
                want,
            });
        }
        Ok(Self {
            clean_depth,
            normals: None,
            rgb: None,
            camera,
        })
    }

    /// Adds camera-frame unit normals, one per pixel, row-major (zero vector = background), as
    /// in [`crate::render::Frame::normals`].
    pub fn with_normals(mut self, normals: &'a [Vec3]) -> Result<Self, SensorError> {
        let want = self.pixel_count();
        if normals.len() != want {
            return Err(SensorError::SizeMismatch {
                what: "normals",
                got: normals.len(),
                want,
            });
        }
        self.normals = Some(normals);
        Ok(self)
    }

    /// Adds the rendered 8-bit sRGB image (used by dark-surface dropout).
    pub fn with_rgb(mut self, rgb: &'a RgbImage) -> Result<Self, SensorError> {
        let want = self.pixel_count();
        let got = rgb.width() as usize * rgb.height() as usize;
        if rgb.width() != self.camera.width || rgb.height() != self.camera.height {
            return Err(SensorError::SizeMismatch {
                what: "rgb",
                got,
                want,
            });
        }
        self.rgb = Some(rgb);
        Ok(self)
    }

    /// The clean depth (planar z, metres, 0 = no reading).
    pub fn clean_depth(&self) -> &'a DepthMap {
        self.clean_depth
    }

    /// Camera-frame unit normals per pixel, if given.
    pub fn normals(&self) -> Option<&'a [Vec3]> {
        self.normals
    }

    /// The clean RGB image, if given.
    pub fn rgb(&self) -> Option<&'a RgbImage> {
        self.rgb
    }

    /// The camera intrinsics.
    pub fn camera(&self) -> &'a Intrinsics {
        self.camera
    }

    /// `width × height`.
    pub fn pixel_count(&self) -> usize {
        self.camera.width as usize * self.camera.height as usize
    }

    /// True when `depth` has this input's size (models leave other sizes untouched).
    pub fn matches(&self, depth: &DepthMap) -> bool {
        depth.width == self.camera.width
            && depth.height == self.camera.height
            && depth.data.len() == self.pixel_count()
    }

    /// Angle θ (radians, in `[0, π/2]`) between the clean surface normal at pixel `(u, v)` and
    /// the viewing ray through the pixel centre. Without normals, or for a zero normal
    /// (background), θ = 0 (fronto-parallel) is assumed.
    pub fn incidence_angle(&self, u: u32, v: u32) -> f32 {
        let Some(normals) = self.normals else {
            return 0.0;
        };
        let n = normals[v as usize * self.camera.width as usize + u as usize];
        let rx = ((u as f64 - self.camera.cx) / self.camera.fx) as f32;
        let ry = ((v as f64 - self.camera.cy) / self.camera.fy) as f32;
        angle_to_ray(n, rx, ry)
    }

    /// [`Self::incidence_angle`] of every pixel, row-major (all 0 without normals).
    pub fn incidence_angles(&self) -> Vec<f32> {
        match self.cos_incidences() {
            Some(c) => c.into_iter().map(f32::acos).collect(),
            None => vec![0.0; self.pixel_count()],
        }
    }

    /// cos θ of every pixel (1 for a zero normal), row-major; `None` without normals.
    pub(crate) fn cos_incidences(&self) -> Option<Vec<f32>> {
        use rayon::prelude::*;
        self.normals?;
        let w = self.camera.width as usize;
        let mut out = vec![0.0f32; self.pixel_count()];
        out.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(v, row)| self.cos_incidence_row(v, row));
        Some(out)
    }

    /// The viewing-ray coordinates `(x/z, y/z)` of pixel centre `(u, v)`.
    /// (Multiplies by 1/f, which loops hoist; within an ulp of [`Self::incidence_angle`]'s
    /// division.)
    #[inline(always)]
    pub(crate) fn ray_at(&self, u: usize, v: usize) -> (f32, f32) {
        let rx = ((u as f64 - self.camera.cx) * (1.0 / self.camera.fx)) as f32;
        let ry = ((v as f64 - self.camera.cy) * (1.0 / self.camera.fy)) as f32;
        (rx, ry)
    }

    /// cos θ of every pixel of row `v` into `out` (`width` values; all 1 without normals or
    /// for a zero normal).
    #[inline(always)]
    pub(crate) fn cos_incidence_row(&self, v: usize, out: &mut [f32]) {
        let w = self.camera.width as usize;
        let Some(normals) = self.normals else {
            out.fill(1.0);
            return;
        };
        let row = &normals[v * w..(v + 1) * w];
        let (_, ry) = self.ray_at(0, v);
        // Two loops that vectorise: the rays' x/z (as `ray_at` computes them), then the cosines.
        let (cx, inv_fx) = (self.camera.cx, 1.0 / self.camera.fx);
        for (u, c) in out.iter_mut().enumerate() {
            // Through i32: an i32 → f64 conversion vectorises, a usize → f64 one does not.
            *c = (((u as i32) as f64 - cx) * inv_fx) as f32;
        }
        for (c, n) in out.iter_mut().zip(row) {
            *c = cos_to_ray(*n, *c, ry);
        }
    }
}

/// |cos| of the angle between `n` and the ray `(rx, ry, 1)`, in `[0, 1]`; 1 for a zero or
/// non-finite normal. Branch-free (a select), so row loops vectorise.
#[inline(always)]
fn cos_to_ray(n: Vec3, rx: f32, ry: f32) -> f32 {
    let ray = Vec3::new(rx, ry, 1.0);
    let nn = n.length_squared() * ray.length_squared();
    let c = (n.dot(ray).abs() / nn.sqrt()).min(1.0);
    if nn > 1e-24 && nn.is_finite() {
        c
    } else {
        1.0
    }
}

/// acos on `[0, 1]`, Abramowitz & Stegun 4.4.45 (absolute error below 1e-4 rad): for noise
/// standard deviations, where the exact libm call would dominate the cost.
#[inline]
pub(crate) fn fast_acos(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    (1.0 - x).sqrt() * (1.570_728_8 + x * (-0.212_114_4 + x * (0.074_261 - 0.018_729_3 * x)))
}

/// Angle between `n` and the ray `(rx, ry, 1)`, radians in `[0, π/2]`; 0 for a zero or
/// non-finite normal.
#[inline]
fn angle_to_ray(n: Vec3, rx: f32, ry: f32) -> f32 {
    cos_to_ray(n, rx, ry).acos()
}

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

// ---------------------------------------------------------------------------------------------
// Shared helpers.

/// `f` of every element of `src` into a new vector, in parallel blocks (the copy and the page
/// faults of a fresh frame-sized buffer then use every core).
pub(crate) fn par_map_copy<T, F>(src: &[T], f: F) -> Vec<T>
where
    T: Copy + Default + Send + Sync,
    F: Fn(T) -> T + Sync,
{
    use rayon::prelude::*;
    const BLOCK: usize = 1 << 14;
    let mut out = vec![T::default(); src.len()];
    out.par_chunks_mut(BLOCK)
        .zip(src.par_chunks(BLOCK))
        .for_each(|(o, s)| {
            for (o, s) in o.iter_mut().zip(s) {
                *o = f(*s);
            }
        });
    out
}

/// True for a depth reading (finite and > 0): the bit patterns 1 ..= 0x7F7F_FFFF. One integer
/// compare and no branch, so loops over rows vectorise.
#[inline(always)]
pub(crate) fn valid(z: f32) -> bool {
    z.to_bits().wrapping_sub(1) < 0x7F7F_FFFF
}

/// `value` where `z` is a reading ([`valid`]), else 0, as a bit mask (no branch).
#[inline(always)]
pub(crate) fn where_valid(z: f32, value: f32) -> f32 {
    let keep = (valid(z) as u32).wrapping_neg();
    f32::from_bits(value.to_bits() & keep)
}

/// `z` if it is a valid reading, else 0 (noise never produces NaN or negative depth).
#[inline(always)]
pub(crate) fn sanitize(z: f32) -> f32 {
    where_valid(z, z)
}

/// True when a level knob switches its model off (0, negative or NaN).
#[inline]
pub(crate) fn off(level: f32) -> bool {
    !(level > 0.0 && level.is_finite())
}

/// Samples `src` at the sub-pixel positions `(u + dx[u], v + dy[u])` of row `v`, clamped to
/// the image, into `out`: bilinear when all four neighbours hold readings, otherwise the
/// nearest pixel (so resampling never blends a surface with "no reading" and never invents a
/// reading between holes). A vectorised pass first turns the positions into the top-left
/// index, the right and lower neighbours' indices (in `idx`, three rows of scratch) and the
/// fractions (written over `dx`, `dy`); the loads then run as a scalar loop. `dx`, `dy`, `out`
/// have the row's length.
#[inline(always)]
#[allow(unsafe_code)] // the AVX2 gather loop, behind a runtime check
pub(crate) fn sample_row(
    src: &DepthMap,
    v: usize,
    dx: &mut [f32],
    dy: &mut [f32],
    idx: &mut [u32],
    out: &mut [f32],
) {
    let (w, h) = (src.width as usize, src.height as usize);
    let (i00, rest) = idx.split_at_mut(w);
    let (i01, i10) = rest.split_at_mut(w);
    let (wm, hm) = ((w - 1) as f32, (h - 1) as f32);
    let (wi, hi) = ((w - 1) as u32, (h - 1) as u32);
    let vf = v as f32;
    // Clamped to the image (`max`/`min`, so a NaN shift samples the border instead of
    // propagating), split into the integer part and the fraction. `floor` gives ⌊x⌋ as a
    // float and an integer for x ≥ 0; the pass is written with float and integer operations
    // that have vector forms, so that it vectorises.
    #[inline(always)]
    fn pass(
        dx: &mut [f32],
        dy: &mut [f32],
        idx: (&mut [u32], &mut [u32], &mut [u32]),
        (w, wm, hm, wi, hi, vf): (u32, f32, f32, u32, u32, f32),
        floor: impl Fn(f32) -> (f32, u32),
    ) {
        let (i00, i01, i10) = idx;
        for (u, ((fx, fy), (a, (b, c)))) in dx
            .iter_mut()
            .zip(dy.iter_mut())
            .zip(i00.iter_mut().zip(i01.iter_mut().zip(i10.iter_mut())))
            .enumerate()
        {
            let x = ((u as i32) as f32 + *fx).max(0.0).min(wm);
            let y = (vf + *fy).max(0.0).min(hm);
            let ((xf, x0), (yf, y0)) = (floor(x), floor(y));
            let (x1, y1) = ((x0 + 1).min(wi), (y0 + 1).min(hi));
            *fx = x - xf;
            *fy = y - yf;
            *a = y0 * w + x0;
            *b = y0 * w + x1;
            *c = y1 * w + x0;
        }
    }
    let geometry = (w as u32, wm, hm, wi, hi, vf);
    if w.max(h) < 1 << 22 {
        // Round to nearest by adding and subtracting 2²³ (exact for 0 ≤ x < 2²²), then step
        // down where that rounded up; the integer is read off the bits of ⌊x⌋ + 2²³. No libm
        // call on baseline x86-64, and no saturating float-to-int conversion (which the
        // compiler leaves scalar).
        const M: f32 = 8_388_608.0;
        let floor = |x: f32| {
            let r = (x + M) - M;
            let f = if r > x { r - 1.0 } else { r };
            (f, (f + M).to_bits() - M.to_bits())
        };
        pass(dx, dy, (i00, i01, i10), geometry, floor);
    } else {
        // Truncation is floor for x ≥ 0.
        pass(dx, dy, (i00, i01, i10), geometry, |x| {
            let i = x as i32 as u32;
            (i as f32, i)
        });
    }
    let d = &src.data[..w * h];
    // Every index is below w·h by construction; the `min`s say so to the compiler, which then
    // drops the bounds checks and (with AVX2, see `simd`) turns the loads into gathers.
    let last = w * h - 1;
    #[allow(unused_mut)]
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    {
        if simd::has_avx2() {
            // SAFETY: the CPU supports AVX2 (checked just above).
            done = unsafe { sample_loads_avx2(d, dx, dy, i00, i01, i10, out) };
        }
    }
    for ((o, (fx, fy)), (a, (b, c))) in out[done..]
        .iter_mut()
        .zip(dx[done..].iter().zip(dy[done..].iter()))
        .zip(
            i00[done..]
                .iter()
                .zip(i01[done..].iter().zip(i10[done..].iter())),
        )
    {
        let (a, b, c) = (*a as usize, *b as usize, *c as usize);
        let e = (c + b - a).min(last);
        let (za, zb, zc, ze) = (d[a.min(last)], d[b.min(last)], d[c.min(last)], d[e]);
        let (fx, fy) = (*fx, *fy);
        let top = za + (zb - za) * fx;
        let bot = zc + (ze - zc) * fx;
        let bilinear = top + (bot - top) * fy;
        let top_near = if fx < 0.5 { za } else { zb };
        let bot_near = if fx < 0.5 { zc } else { ze };
        let nearest = if fy < 0.5 { top_near } else { bot_near };
        // `> 0` is enough here: a non-finite value that slips through is sanitised by callers.
        // Non-short-circuit `&`: a select, not a branch.
        let all = (za > 0.0) & (zb > 0.0) & (zc > 0.0) & (ze > 0.0);
        *o = if all { bilinear } else { nearest };
    }
}

/// The loads and the blend of [`sample_row`] eight pixels at a time with AVX2 gathers (the
/// compiler does not emit gathers for the plain loop on a generic x86-64 target): the same
/// operations in the same order, so the same bits. Returns how many leading pixels it did (a
/// multiple of 8; 0 when the frame is too large for 32-bit gather offsets).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)] // unaligned loads and gathers inside the slices' bounds
fn sample_loads_avx2(
    d: &[f32],
    fx: &[f32],
    fy: &[f32],
    i00: &[u32],
    i01: &[u32],
    i10: &[u32],
    out: &mut [f32],
) -> usize {
    use std::arch::x86_64::*;
    // `c + b − a` must fit in an i32 lane.
    if d.is_empty() || d.len() > 1 << 30 {
        return 0;
    }
    let n = out
        .len()
        .min(fx.len())
        .min(fy.len())
        .min(i00.len())
        .min(i01.len())
        .min(i10.len());
    let full = n / 8 * 8;
    let last = _mm256_set1_epi32(d.len() as i32 - 1);
    let (zero, half) = (_mm256_setzero_ps(), _mm256_set1_ps(0.5));
    let mut k = 0;
    while k < full {
        // SAFETY: k + 8 ≤ full ≤ every slice's length, so the unaligned loads and the store stay
        // inside their slices; every gathered index is clamped to [0, d.len() − 1] (the indices
        // are below 2³⁰, so they are non-negative as i32 and c + b − a does not overflow).
        unsafe {
            let ld = |s: &[u32]| _mm256_loadu_si256(s.as_ptr().add(k) as *const __m256i);
            let (a, b, c) = (ld(i00), ld(i01), ld(i10));
            let e = _mm256_min_epi32(_mm256_sub_epi32(_mm256_add_epi32(c, b), a), last);
            let g = |i: __m256i| _mm256_i32gather_ps::<4>(d.as_ptr(), _mm256_min_epi32(i, last));
            let (za, zb, zc, ze) = (g(a), g(b), g(c), g(e));
            let fxv = _mm256_loadu_ps(fx.as_ptr().add(k));
            let fyv = _mm256_loadu_ps(fy.as_ptr().add(k));
            let top = _mm256_add_ps(za, _mm256_mul_ps(_mm256_sub_ps(zb, za), fxv));
            let bot = _mm256_add_ps(zc, _mm256_mul_ps(_mm256_sub_ps(ze, zc), fxv));
            let bilinear = _mm256_add_ps(top, _mm256_mul_ps(_mm256_sub_ps(bot, top), fyv));
            // blendv(x, y, m) = m ? y : x.
            let left = _mm256_cmp_ps::<_CMP_LT_OQ>(fxv, half);
            let top_near = _mm256_blendv_ps(zb, za, left);
            let bot_near = _mm256_blendv_ps(ze, zc, left);
            let upper = _mm256_cmp_ps::<_CMP_LT_OQ>(fyv, half);
            let nearest = _mm256_blendv_ps(bot_near, top_near, upper);
            let pos = |z: __m256| _mm256_cmp_ps::<_CMP_GT_OQ>(z, zero);
            let all = _mm256_and_ps(
                _mm256_and_ps(pos(za), pos(zb)),
                _mm256_and_ps(pos(zc), pos(ze)),
            );
            let z = _mm256_blendv_ps(nearest, bilinear, all);
            _mm256_storeu_ps(out.as_mut_ptr().add(k), z);
        }
        k += 8;
    }
    full
}

/// Per-pixel Gaussian lateral shift followed by per-pixel noise, in one sweep: output pixel
/// `(u, v)` first takes the value of the current depth at `(u + σ·n_u, v + σ·n_v)` (see
/// [`sample_row`]) with `σ = sigma_px(q)` pixels and `n_u, n_v ~ N(0, 1)`, then, if that is
/// a reading `z`, becomes `noise(q, z, g)` (sanitised) with `g ~ N(0, 1)`. `q` is a per-pixel
/// quantity (e.g. the incidence angle) that `row_setup(v, buf)` writes for the `width` pixels
/// of row `v` before the row is processed. All draws come from row `v`'s stream of `seed`: a
/// pair per pixel for the shift, then one normal per pixel for the noise (pixels without a
/// reading draw theirs too, so every draw sits at a fixed place). Reads a snapshot of the
/// depth, so shifts do not cascade. Each stage of a row is its own loop over row buffers; all
/// but the resampling vectorise.
pub(crate) fn shift_then_noise<R, S, N>(
    depth: &mut DepthMap,
    seed: u64,
    row_setup: R,
    sigma_px: S,
    noise: N,
) where
    R: Fn(usize, &mut [f32]) + Sync,
    S: Fn(f32) -> f32 + Sync + Clone,
    N: Fn(f32, f32, f32) -> f32 + Sync + Clone,
{
    use rayon::prelude::*;
    let w = depth.width as usize;
    if w == 0 || depth.height == 0 {
        return;
    }
    // The snapshot buffer is the calling thread's, kept between calls (taken out of the cell,
    // so a nested call on this thread, e.g. from a stolen rayon task, just allocates its own).
    let mut data = SNAPSHOT.take();
    if data.len() != depth.data.len() {
        data.clear();
        data.resize(depth.data.len(), 0.0);
    }
    data.par_chunks_mut(1 << 14)
        .zip(depth.data.par_chunks(1 << 14))
        .for_each(|(o, s)| o.copy_from_slice(s));
    let src = DepthMap {
        width: depth.width,
        height: depth.height,
        data,
    };
    depth.data.par_chunks_mut(w).enumerate().for_each_init(
        || (vec![0.0f32; 4 * w], vec![0u32; 3 * w]),
        |(buf, idx), (v, row)| {
            // Local copies: what they capture then lives in registers, not behind a pointer
            // the row stores might alias, and the loops vectorise.
            let (sigma_px, noise) = (sigma_px.clone(), noise.clone());
            let (aux, rest) = buf.split_at_mut(w);
            let (du, rest) = rest.split_at_mut(w);
            let (dv, g) = rest.split_at_mut(w);
            simd::widest(
                #[inline(always)]
                || {
                    row_setup(v, aux);
                    let mut n = RowNormals::for_row(seed, v as u32);
                    n.fill_pairs(du, dv);
                    for (q, (a, b)) in aux.iter().zip(du.iter_mut().zip(dv.iter_mut())) {
                        let s = sigma_px(*q);
                        *a *= s;
                        *b *= s;
                    }
                    sample_row(&src, v, du, dv, idx, row);
                    n.fill(g);
                    for (out, (q, g)) in row.iter_mut().zip(aux.iter().zip(g.iter())) {
                        let z = *out;
                        *out = where_valid(z, sanitize(noise(*q, z, *g)));
                    }
                },
            )
        },
    );
    SNAPSHOT.set(src.data);
}

thread_local! {
    /// [`shift_then_noise`]'s copy of the frame, reused by the next call on the same thread so
    /// that a run does not fault in a fresh frame-sized buffer per model and frame.
    static SNAPSHOT: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// Replaces every valid pixel `z` by `f(z, g)` (sanitised: ≤ 0 or NaN becomes 0), `g ~ N(0, 1)`
/// from row `v`'s stream of `seed`, one per pixel (at its column's place in the stream, whether
/// or not the pixel holds a reading), in parallel over rows. Pixels without a reading become 0.
/// `f` should be branch-free arithmetic: the row loop then vectorises.
pub(crate) fn per_pixel<F>(depth: &mut DepthMap, seed: u64, f: F)
where
    F: Fn(f32, f32) -> f32 + Sync + Clone,
{
    use rayon::prelude::*;
    let w = depth.width as usize;
    if w == 0 {
        return;
    }
    depth.data.par_chunks_mut(w).enumerate().for_each_init(
        || vec![0.0f32; w],
        |g, (v, row)| {
            let f = f.clone(); // see shift_then_noise
            simd::widest(
                #[inline(always)]
                || {
                    RowNormals::for_row(seed, v as u32).fill(g);
                    for (z, g) in row.iter_mut().zip(g.iter()) {
                        *z = where_valid(*z, sanitize(f(*z, *g)));
                    }
                },
            )
        },
    );
}

/// Sets to 0 every valid pixel whose 3×3 neighbourhood (valid readings only, centre included,
/// clamped at the border) spans more than `threshold_m` metres (max − min), judged on the
/// depth as it is before any pixel is dropped.
pub(crate) fn drop_discontinuities(depth: &mut DepthMap, threshold_m: f32) {
    drop_discontinuities_or(depth, threshold_m, |_, _| {});
}

/// Rows per parallel task of [`drop_discontinuities_or`].
const EDGE_BLOCK_ROWS: usize = 16;

/// [`drop_discontinuities`], then `extra(v, row)` on each output row `v` (it may set more
/// pixels to 0). In place, without a copy of the frame: rows go in blocks of
/// [`EDGE_BLOCK_ROWS`] to parallel tasks, each task walks its rows top to bottom keeping the
/// untouched copy of the row above, and the rows just outside each block are copied before any
/// task starts. Per row a vertical then a horizontal 3-tap min/max, branch-free so it
/// vectorises.
pub(crate) fn drop_discontinuities_or<F>(depth: &mut DepthMap, threshold_m: f32, extra: F)
where
    F: Fn(usize, &mut [f32]) + Sync,
{
    use rayon::prelude::*;
    let (w, h) = (depth.width as usize, depth.height as usize);
    if w == 0 || h == 0 || depth.data.len() != w * h {
        return;
    }
    let block = EDGE_BLOCK_ROWS;
    // halo[2b] / halo[2b + 1]: the untouched rows just above / below block b (clamped).
    let blocks = h.div_ceil(block);
    let mut halo = vec![0.0f32; 2 * blocks * w];
    for (b, two) in halo.chunks_exact_mut(2 * w).enumerate() {
        let above = (b * block).saturating_sub(1);
        let below = ((b + 1) * block).min(h - 1);
        two[..w].copy_from_slice(&depth.data[above * w..][..w]);
        two[w..].copy_from_slice(&depth.data[below * w..][..w]);
    }
    depth
        .data
        .par_chunks_mut(block * w)
        .zip(halo.par_chunks(2 * w))
        .enumerate()
        .for_each_init(
            || vec![0.0f32; 4 * w],
            |buf, (b, (rows, two))| {
                simd::widest(
                    #[inline(always)]
                    || {
                        let thr = threshold_m; // a register, not a load per pixel
                        let (prev, rest) = buf.split_at_mut(w);
                        let (cur, rest) = rest.split_at_mut(w);
                        let (lo, hi) = rest.split_at_mut(w);
                        prev.copy_from_slice(&two[..w]);
                        let n = rows.len() / w;
                        for r in 0..n {
                            let v = b * block + r;
                            let (this, below) = rows[r * w..].split_at_mut(w);
                            cur.copy_from_slice(this);
                            // The row below: untouched yet inside the block, else the halo copy (the
                            // last image row is its own neighbour).
                            let next: &[f32] = if r + 1 < n {
                                &below[..w]
                            } else if v + 1 < h {
                                &two[w..]
                            } else {
                                &cur[..]
                            };
                            let above: &[f32] = if v == 0 { &cur[..] } else { &prev[..] };
                            discontinuity_row(above, cur, next, lo, hi, thr, this);
                            extra(v, &mut rows[r * w..][..w]);
                            prev.copy_from_slice(cur);
                        }
                    },
                )
            },
        );
}

/// One output row of [`drop_discontinuities_or`] from the untouched rows above (`r0`), at
/// (`r1`) and below (`r2`), with scratch rows `lo`, `hi`.
#[inline(always)]
fn discontinuity_row(
    r0: &[f32],
    r1: &[f32],
    r2: &[f32],
    lo: &mut [f32],
    hi: &mut [f32],
    threshold_m: f32,
    out: &mut [f32],
) {
    let w = r1.len();
    let low = |z: f32| if valid(z) { z } else { f32::INFINITY };
    let high = |z: f32| if valid(z) { z } else { f32::NEG_INFINITY };
    for (((l, hv), a), (b, c)) in lo
        .iter_mut()
        .zip(hi.iter_mut())
        .zip(r0)
        .zip(r1.iter().zip(r2))
    {
        *l = low(*a).min(low(*b)).min(low(*c));
        *hv = high(*a).max(high(*b)).max(high(*c));
    }
    let judge = |z: f32, mn: f32, mx: f32| {
        let keep = (!(valid(z) & (mx - mn > threshold_m)) as u32).wrapping_neg();
        f32::from_bits(z.to_bits() & keep)
    };
    // Column u spans u − 1 ..= u + 1, clamped: the ends by hand, the interior by three shifted
    // slices.
    if w == 1 {
        out[0] = judge(r1[0], lo[0], hi[0]);
        return;
    }
    out[0] = judge(r1[0], lo[0].min(lo[1]), hi[0].max(hi[1]));
    out[w - 1] = judge(
        r1[w - 1],
        lo[w - 2].min(lo[w - 1]),
        hi[w - 2].max(hi[w - 1]),
    );
    let n = w - 2;
    let (l0, l1, l2) = (&lo[..n], &lo[1..n + 1], &lo[2..]);
    let (h0, h1, h2) = (&hi[..n], &hi[1..n + 1], &hi[2..]);
    for (u, o) in out[1..w - 1].iter_mut().enumerate() {
        *o = judge(
            r1[u + 1],
            l0[u].min(l1[u]).min(l2[u]),
            h0[u].max(h1[u]).max(h2[u]),
        );
    }
}

#[cfg(test)]
pub(crate) mod test_util {
    use super::*;

    /// 64×48 camera, fx = fy = 60 (about 56° horizontal FoV).
    pub fn camera(w: u32, h: u32) -> Intrinsics {
        Intrinsics::new(
            60.0 * w as f64 / 64.0,
            60.0 * w as f64 / 64.0,
            (w as f64 - 1.0) / 2.0,
            (h as f64 - 1.0) / 2.0,
            w,
            h,
        )
        .unwrap()
    }

    /// A constant-depth fronto-parallel plane.
    pub fn plane(w: u32, h: u32, z: f32) -> DepthMap {
        DepthMap {
            width: w,
            height: h,
            data: vec![z; (w * h) as usize],
        }
    }

    /// Normals facing the camera (−z) everywhere.
    pub fn facing(w: u32, h: u32) -> Vec<Vec3> {
        vec![Vec3::new(0.0, 0.0, -1.0); (w * h) as usize]
    }

    /// Mean and (population) standard deviation of `xs`.
    pub fn mean_std(xs: &[f64]) -> (f64, f64) {
        let n = xs.len() as f64;
        let m = xs.iter().sum::<f64>() / n;
        let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
        (m, v.sqrt())
    }

    /// Residuals `noisy − clean` (f64) over pixels valid in both.
    pub fn residuals(clean: &DepthMap, noisy: &DepthMap) -> Vec<f64> {
        clean
            .data
            .iter()
            .zip(&noisy.data)
            .filter(|(c, n)| valid(**c) && valid(**n))
            .map(|(c, n)| *n as f64 - *c as f64)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::test_util::*;
    use super::*;
    use proptest::prelude::*;

    /// A scene with everything the models react to: a wall at 2.03 m, a box at 1.01 m (steps), a
    /// tilted patch (grazing normals), a hole, dark pixels.
    fn rich_scene(w: u32, h: u32) -> (DepthMap, Vec<Vec3>, RgbImage) {
        // Off the 1/8-px disparity lattice of the test camera (f·b = 4.5 m·px).
        let mut d = plane(w, h, 2.03);
        let mut n = facing(w, h);
        let mut rgb = RgbImage::from_pixel(w, h, image::Rgb([128, 128, 128]));
        for v in 0..h {
            for u in 0..w {
                let i = (v * w + u) as usize;
                if (w / 4..w / 2).contains(&u) && (h / 4..3 * h / 4).contains(&v) {
                    d.data[i] = 1.01;
                }
                if u >= 3 * w / 4 {
                    // About 84° from the pixel's viewing ray.
                    let ray = Vec3::new((u as f32 - 31.5) / 60.0, (v as f32 - 23.5) / 60.0, 1.0);
                    n[i] = (-ray + 10.0 * ray.cross(Vec3::Y)).normalize();
                }
                if u < 3 && v < 3 {
                    d.data[i] = 0.0;
                    n[i] = Vec3::ZERO;
                }
                if v >= h - 2 {
                    rgb.put_pixel(u, v, image::Rgb([5, 5, 5]));
                }
            }
        }
        (d, n, rgb)
    }

    /// The AVX2 build of the row loops (`simd`) computes the same bits as the baseline build:
    /// every depth model, the full chain at two levels, and every RGB model, on a frame whose
    /// width is not a multiple of 8 or 16 (remainders), with holes, NaN, negative and huge
    /// values among the readings, and random normals.
    #[test]
    fn avx2_and_baseline_paths_give_identical_bits() {
        if !simd::has_avx2() {
            bico_dataset::test_skip::skip(
                bico_dataset::test_skip::Need::Platform,
                "this CPU has no AVX2, so there is only the baseline path",
            );
            return;
        }
        let (w, h) = (203, 61);
        let k = camera(w, h);
        let (mut d, mut n, mut rgb) = rich_scene(w, h);
        let mut r = Normals::from_seed(77);
        for (i, z) in d.data.iter_mut().enumerate() {
            match i % 97 {
                0 => *z = f32::NAN,
                1 => *z = -1.0,
                2 => *z = 1e30,
                3 => *z = 0.0,
                _ => *z += 0.3 * r.uniform() as f32,
            }
        }
        for x in n.iter_mut().skip(5).step_by(3) {
            let (a, b) = r.normal_pair();
            *x = Vec3::new(a, b, -1.0 - r.uniform() as f32);
        }
        for p in rgb.pixels_mut() {
            *p = image::Rgb([r.next_u64() as u8, r.next_u64() as u8, r.next_u64() as u8]);
        }
        let input = SensorInput::new(&d, &k)
            .unwrap()
            .with_normals(&n)
            .unwrap()
            .with_rgb(&rgb)
            .unwrap();
        let bits = |m: &DepthMap| m.data.iter().map(|z| z.to_bits()).collect::<Vec<_>>();
        let mut chains: Vec<(String, NoiseChain)> = DepthNoiseModel::all_defaults()
            .into_iter()
            .map(|m| (m.name().to_string(), NoiseChain::new(vec![m])))
            .collect();
        for level in [1.0, 2.5] {
            let all = DepthNoiseModel::all_defaults()
                .into_iter()
                .map(|m| m.with_level(level))
                .collect();
            chains.push((format!("all at level {level}"), NoiseChain::new(all)));
        }
        for (name, chain) in &chains {
            let wide = chain.apply(&input, 5);
            let base = simd::on_baseline(|| chain.apply(&input, 5));
            assert!(bits(&wide) == bits(&base), "{name}: the two paths differ");
            // The comparison means something: the model changed the frame.
            assert!(bits(&wide) != bits(&input.clean_depth().clone()), "{name}");
        }
        for m in RgbNoiseModel::all_defaults() {
            let chain = RgbNoiseChain::new(vec![m.clone()]);
            let wide = chain.apply(&rgb, 9);
            let base = simd::on_baseline(|| chain.apply(&rgb, 9));
            assert!(wide == base, "{}: the two paths differ", m.name());
            assert!(wide != rgb, "{}", m.name());
        }
    }

    #[test]
    fn level_zero_is_identity_for_every_model() {
        let k = camera(64, 48);
        let (d, n, rgb) = rich_scene(64, 48);
        let input = SensorInput::new(&d, &k)
            .unwrap()
            .with_normals(&n)
            .unwrap()
            .with_rgb(&rgb)
            .unwrap();
        for m in DepthNoiseModel::all_defaults() {
            let name = m.name();
            let chain = NoiseChain::new(vec![m.with_level(0.0)]);
            assert!(
                chain.apply(&input, 7).data == d.data,
                "{name} changed depth at level 0"
            );
        }
        // And every model at level 4 does change something on this scene (at level 1 the
        // 64×48 frame expects only 1.5 random holes).
        for m in DepthNoiseModel::all_defaults() {
            let name = m.name();
            let chain = NoiseChain::new(vec![m.with_level(4.0)]);
            assert!(
                chain.apply(&input, 7).data != d.data,
                "{name} had no effect"
            );
        }
    }

    #[test]
    fn full_chain_keeps_clean_depth_and_is_deterministic() {
        let k = camera(64, 48);
        let (d, n, rgb) = rich_scene(64, 48);
        let before = d.clone();
        let input = SensorInput::new(&d, &k)
            .unwrap()
            .with_normals(&n)
            .unwrap()
            .with_rgb(&rgb)
            .unwrap();
        let chain = NoiseChain::new(DepthNoiseModel::all_defaults());
        let a = chain.apply(&input, 42);
        let b = chain.apply(&input, 42);
        let c = chain.apply(&input, 43);
        assert_eq!(d, before, "clean depth modified");
        let bytes = |m: &DepthMap| m.data.iter().map(|z| z.to_bits()).collect::<Vec<_>>();
        assert_eq!(bytes(&a), bytes(&b));
        assert_ne!(bytes(&a), bytes(&c));
        // Same bytes with a single-threaded pool.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let single = pool.install(|| chain.apply(&input, 42));
        assert_eq!(bytes(&a), bytes(&single));
    }

    #[test]
    fn serde_round_trip_with_defaults_filled_in() {
        let chain = NoiseChain::new(DepthNoiseModel::all_defaults());
        let s = serde_json::to_string(&chain).unwrap();
        let back: NoiseChain = serde_json::from_str(&s).unwrap();
        assert_eq!(back, chain);
        let partial: DepthNoiseModel =
            serde_json::from_str(r#"{"model": "kinect_v1", "level": 2.0}"#).unwrap();
        assert_eq!(
            partial,
            DepthNoiseModel::KinectV1(KinectV1::default().with_level(2.0))
        );
        assert!(serde_json::from_str::<DepthNoiseModel>(r#"{"model": "nope"}"#).is_err());
    }

    #[test]
    fn input_sizes_are_checked() {
        let k = camera(8, 6);
        let d = plane(8, 5, 1.0);
        assert!(matches!(
            SensorInput::new(&d, &k),
            Err(SensorError::SizeMismatch {
                what: "clean_depth",
                ..
            })
        ));
        let d = plane(8, 6, 1.0);
        let n = facing(8, 5);
        assert!(SensorInput::new(&d, &k).unwrap().with_normals(&n).is_err());
        let rgb = RgbImage::new(6, 8);
        assert!(SensorInput::new(&d, &k).unwrap().with_rgb(&rgb).is_err());
    }

    #[test]
    fn incidence_angle_uses_the_pixel_ray() {
        let k = camera(64, 48);
        let d = plane(64, 48, 1.0);
        // Normal pointing back along the ray of pixel (0, 0): θ = 0 there, not at the centre.
        let ray = Vec3::new(
            ((0.0 - k.cx) / k.fx) as f32,
            ((0.0 - k.cy) / k.fy) as f32,
            1.0,
        );
        let n = vec![-ray.normalize(); 64 * 48];
        let input = SensorInput::new(&d, &k).unwrap().with_normals(&n).unwrap();
        assert!(input.incidence_angle(0, 0) < 1e-3);
        let centre = input.incidence_angle(32, 24);
        let expect = (ray.normalize().dot(Vec3::Z)).acos();
        assert!((centre - expect).abs() < 0.02, "{centre} vs {expect}");
        let without = SensorInput::new(&d, &k).unwrap();
        assert_eq!(without.incidence_angle(0, 0), 0.0);
    }

    /// 10^6 Box–Muller samples (a quarter from `normal`, a quarter from `normal_pair`, half
    /// from the bulk row streams of 250 rows): mean 0, variance 1, kurtosis 3, and the two-sided tail
    /// probabilities at 1, 2 and 3.5 σ.
    #[test]
    fn normal_sampler_moments_and_tails() {
        let mut n = Normals::for_row(123, 4);
        let mut xs: Vec<f64> = (0..250_000).map(|_| n.normal() as f64).collect();
        for _ in 0..125_000 {
            let (a, b) = n.normal_pair();
            xs.extend([a as f64, b as f64]);
        }
        let (mut a, mut b) = (vec![0.0f32; 500], vec![0.0f32; 500]);
        let mut row = vec![0.0f32; 1000];
        for r in 0..250 {
            let mut bulk = RowNormals::for_row(124, r);
            bulk.fill_pairs(&mut a, &mut b);
            bulk.fill(&mut row);
            xs.extend(a.iter().chain(&b).chain(&row).map(|x| *x as f64));
        }
        let len = xs.len() as f64;
        let m = xs.iter().sum::<f64>() / len;
        let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / len;
        let kurt = xs.iter().map(|x| (x - m).powi(4)).sum::<f64>() / len / (var * var);
        assert!(m.abs() < 0.005, "mean {m}");
        assert!((var - 1.0).abs() < 0.006, "var {var}");
        assert!((kurt - 3.0).abs() < 0.05, "kurtosis {kurt}");
        for (t, p) in [(1.0, 0.317_310_5), (2.0, 0.045_500_26), (3.5, 4.652_6e-4)] {
            let got = xs.iter().filter(|x| x.abs() > t).count() as f64 / len;
            let se = (p * (1.0 - p) / len).sqrt();
            assert!((got - p).abs() < 5.0 * se, "P(|x| > {t}) = {got}, want {p}");
        }
    }

    #[test]
    fn fast_acos_is_within_1e_4_rad() {
        for i in 0..=10_000 {
            let x = i as f32 / 10_000.0;
            assert!((fast_acos(x) - x.acos()).abs() < 1e-4, "{x}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Any depth map (holes, NaN, negatives, huge and tiny values): every model and the
        /// full chain give finite, non-negative depth; additive/multiplicative models never
        /// create a reading where there was none.
        #[test]
        fn never_nan_negative_or_invented(
            vals in proptest::collection::vec(
                prop_oneof![
                    3 => 0.05f32..6.0,
                    1 => Just(0.0f32),
                    1 => Just(f32::NAN),
                    1 => -5.0f32..0.0,
                    1 => 1e-4f32..1e-2,
                ],
                16 * 12,
            ),
            level in 0.0f32..4.0,
            seed in any::<u64>(),
        ) {
            let k = camera(16, 12);
            let d = DepthMap { width: 16, height: 12, data: vals };
            let n = facing(16, 12);
            let input = SensorInput::new(&d, &k).unwrap().with_normals(&n).unwrap();
            let mut models = DepthNoiseModel::all_defaults();
            let all = NoiseChain::new(models.clone()).with_level(level);
            let out = all.apply(&input, seed);
            prop_assert!(out.data.iter().all(|z| z.is_finite() && *z >= 0.0));
            for m in models.drain(..) {
                let resamples = matches!(m, DepthNoiseModel::KinectV1(_) | DepthNoiseModel::AzureKinect(_));
                let name = m.name();
                let out = NoiseChain::new(vec![m.with_level(level)]).apply(&input, seed);
                for (c, o) in d.data.iter().zip(&out.data) {
                    prop_assert!(o.is_finite() && *o >= 0.0, "{}: {}", name, o);
                    if !resamples && !valid(*c) {
                        prop_assert_eq!(*o, 0.0, "{} invented a reading", name);
                    }
                }
            }
        }
    }
}
