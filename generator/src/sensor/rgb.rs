//! RGB sensor effects for the colour branch: shot noise, optical blur, exposure jitter and
//! white-balance jitter, each with one `level` knob (0 = identity), seeded, chainable through
//! [`RgbNoiseChain`]. Images are 8-bit sRGB; gains are applied in linear light (through
//! [`crate::render::srgb_to_linear`] / [`crate::render::linear_to_srgb`]), shot noise and blur
//! on the 8-bit values. Outputs are always rounded and clamped to 0..=255. No literature fixes
//! these defaults; they are moderate values for 8-bit RGB-D cameras. Never changes the size.

use super::{mix_seed, off, Normals, RowNormals};
use crate::render::{linear_to_srgb, srgb_to_linear};
use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// One RGB effect, applied in place to an 8-bit sRGB image with randomness from `seed`.
pub trait RgbNoise: Send + Sync {
    /// Short snake_case name (the serde tag of its [`RgbNoiseModel`] variant).
    fn name(&self) -> &'static str;
    /// Applies the effect in place.
    fn apply(&self, rgb: &mut RgbImage, seed: u64);
}

/// Photon shot noise, approximated as Gaussian with variance proportional to the value:
/// I' = I + level·√(k·I)·N(0, 1), per channel and pixel (k in grey levels).
///
/// `level` scales the standard deviation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShotNoise {
    /// Variance per grey level, k (σ² = k·I, both in 8-bit units). Default 0.25 (σ ≈ 5.6 at
    /// I = 128, about a 1000-electron full well).
    pub variance_per_level: f32,
    /// Strength knob: 0 = off.
    pub level: f32,
}

impl Default for ShotNoise {
    fn default() -> Self {
        Self {
            variance_per_level: 0.25,
            level: 1.0,
        }
    }
}

/// Isotropic Gaussian blur (defocus, motion-free optics), separable, clamp-to-edge borders,
/// kernel radius ⌈3σ⌉.
///
/// `level` scales σ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaussianBlur {
    /// Standard deviation, pixels. Default 0.8.
    pub sigma_px: f32,
    /// Strength knob: 0 = off.
    pub level: f32,
}

impl Default for GaussianBlur {
    fn default() -> Self {
        Self {
            sigma_px: 0.8,
            level: 1.0,
        }
    }
}

/// Exposure jitter: one gain g = 2^(level·σ·N(0, 1)) for the whole frame, in linear light.
///
/// `level` scales σ (stops).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExposureJitter {
    /// Standard deviation of the exposure change, stops (log2 of the gain). Default 0.25.
    pub sigma_stops: f32,
    /// Strength knob: 0 = off.
    pub level: f32,
}

impl Default for ExposureJitter {
    fn default() -> Self {
        Self {
            sigma_stops: 0.25,
            level: 1.0,
        }
    }
}

/// White-balance jitter: per-channel gains g_c = exp(level·σ·N_c(0, 1)), one set per frame,
/// in linear light.
///
/// `level` scales σ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WhiteBalanceJitter {
    /// Standard deviation of each channel's log gain. Default 0.05 (about ±5 %).
    pub sigma_log_gain: f32,
    /// Strength knob: 0 = off.
    pub level: f32,
}

impl Default for WhiteBalanceJitter {
    fn default() -> Self {
        Self {
            sigma_log_gain: 0.05,
            level: 1.0,
        }
    }
}

macro_rules! with_level {
    ($($t:ty),*) => {$(
        impl $t {
            /// The same model at strength `level`.
            pub fn with_level(mut self, level: f32) -> Self {
                self.level = level;
                self
            }
        }
    )*};
}
with_level!(ShotNoise, GaussianBlur, ExposureJitter, WhiteBalanceJitter);

impl RgbNoise for ShotNoise {
    fn name(&self) -> &'static str {
        "shot_noise"
    }
    fn apply(&self, rgb: &mut RgbImage, seed: u64) {
        if off(self.level) || rgb.width() == 0 {
            return;
        }
        let k = self.variance_per_level.max(0.0);
        let l = self.level;
        let stride = rgb.width() as usize * 3;
        rgb.par_chunks_mut(stride).enumerate().for_each_init(
            || vec![0.0f32; stride],
            |g, (v, row)| {
                let (kv, lv) = (k, l); // registers, not loads per value
                super::simd::widest(
                    #[inline(always)]
                    || {
                        RowNormals::for_row(seed, v as u32).fill(g);
                        for (c, g) in row.iter_mut().zip(g.iter()) {
                            let x = *c as f32;
                            *c = round_u8(x + lv * (kv * x).sqrt() * g);
                        }
                    },
                )
            },
        );
    }
}

impl RgbNoise for GaussianBlur {
    fn name(&self) -> &'static str {
        "gaussian_blur"
    }
    fn apply(&self, rgb: &mut RgbImage, _seed: u64) {
        let s = self.level * self.sigma_px;
        if off(self.level) || !(s > 0.0 && s.is_finite()) || rgb.width() == 0 || rgb.height() == 0 {
            return;
        }
        let r = (3.0 * s).ceil() as i64;
        let mut kernel: Vec<f32> = (-r..=r)
            .map(|i| (-(i * i) as f32 / (2.0 * s * s)).exp())
            .collect();
        let total: f32 = kernel.iter().sum();
        kernel.iter_mut().for_each(|x| *x /= total);
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let r = r as usize;
        let stride = 3 * w;
        // Blocks of output rows; each task blurs the rows its block needs (clamped, r above and
        // below) horizontally into its own buffer, then blurs that vertically into the image,
        // in place: the r rows outside each block are copied before any task starts.
        let block = BLUR_BLOCK_ROWS;
        let blocks = h.div_ceil(block);
        let mut halo = vec![0u8; blocks * 2 * r * stride];
        for (b, hb) in halo.chunks_exact_mut((2 * r * stride).max(1)).enumerate() {
            let (v0, n) = (b * block, block.min(h - b * block));
            for (i, row) in hb.chunks_exact_mut(stride).enumerate() {
                let y = if i < r {
                    (v0 + i).saturating_sub(r)
                } else {
                    (v0 + n + i - r).min(h - 1)
                };
                row.copy_from_slice(&rgb.as_raw()[y * stride..][..stride]);
            }
        }
        let halo = &halo;
        rgb.par_chunks_mut(block * stride)
            .enumerate()
            .for_each_init(
                || {
                    (
                        vec![0.0f32; (w + 2 * r) * 3],
                        vec![0.0f32; (block + 2 * r) * stride],
                        vec![0.0f32; stride],
                    )
                },
                |(pad, hrows, acc), (b, out)| {
                    super::simd::widest(
                        #[inline(always)]
                        || {
                            let n = out.len() / stride;
                            let hb = &halo[b * 2 * r * stride..][..2 * r * stride];
                            // Horizontal pass: band row i is image row v0 + i − r, clamped (the block's
                            // own rows are still untouched here).
                            for (i, hrow) in
                                hrows.chunks_exact_mut(stride).take(n + 2 * r).enumerate()
                            {
                                let row: &[u8] = if i < r {
                                    &hb[i * stride..][..stride]
                                } else if i < n + r {
                                    &out[(i - r) * stride..][..stride]
                                } else {
                                    &hb[(i - n) * stride..][..stride]
                                };
                                let (left, rest) = pad.split_at_mut(3 * r);
                                let (mid, right) = rest.split_at_mut(stride);
                                for (p, c) in mid.iter_mut().zip(row) {
                                    *p = *c as f32;
                                }
                                for (l, rr) in
                                    left.chunks_exact_mut(3).zip(right.chunks_exact_mut(3))
                                {
                                    for ch in 0..3 {
                                        l[ch] = row[ch] as f32;
                                        rr[ch] = row[stride - 3 + ch] as f32;
                                    }
                                }
                                hrow.fill(0.0);
                                for (j, kv) in kernel.iter().enumerate() {
                                    let kv = *kv;
                                    for (o, p) in hrow.iter_mut().zip(&pad[j * 3..j * 3 + stride]) {
                                        *o += kv * p;
                                    }
                                }
                            }
                            // Vertical pass, one output row at a time.
                            for (i, o) in out.chunks_exact_mut(stride).enumerate() {
                                let rows = &hrows[i * stride..(i + 2 * r + 1) * stride];
                                vertical_row(rows, &kernel, acc, o);
                            }
                        },
                    )
                },
            );
    }
}

/// Rows per parallel task of [`GaussianBlur`].
const BLUR_BLOCK_ROWS: usize = 32;

/// One output row of the vertical blur: `rows` holds the `kernel.len()` horizontally blurred
/// rows centred on it (each `out.len()` values); the weighted sum (accumulated in `acc`, one
/// row of scratch) is rounded and clamped to 0..=255.
#[inline(always)]
fn vertical_row(rows: &[f32], kernel: &[f32], acc: &mut [f32], out: &mut [u8]) {
    let stride = out.len();
    let acc = &mut acc[..stride];
    acc.fill(0.0);
    for (j, kv) in kernel.iter().enumerate() {
        let kv = *kv;
        for (a, p) in acc.iter_mut().zip(&rows[j * stride..][..stride]) {
            *a += kv * p;
        }
    }
    for (o, a) in out.iter_mut().zip(acc.iter()) {
        *o = round_u8(*a);
    }
}

/// `x` clamped to 0..=255 and rounded half up, without a float-to-int conversion (scalar
/// and slow on baseline x86-64): adding 2²³ leaves the integer nearest `x + 0.5` in the low
/// mantissa bits; one compare turns that into the floor of `x + 0.5`. Branch-free.
#[inline(always)]
fn round_u8(x: f32) -> u8 {
    const TWO_23: f32 = 8_388_608.0;
    let y = x.clamp(0.0, 255.0) + 0.5; // [0.5, 255.5]
    let t = y + TWO_23;
    let floor = t.to_bits().wrapping_sub((t - TWO_23 > y) as u32);
    floor as u8
}

/// Multiplies channel `c` by `gains[c]` in linear light, through a 256-entry table per channel.
fn apply_linear_gains(rgb: &mut RgbImage, gains: [f32; 3]) {
    let lut: Vec<[u8; 256]> = gains
        .iter()
        .map(|g| {
            let mut t = [0u8; 256];
            for (i, e) in t.iter_mut().enumerate() {
                *e = linear_to_srgb(srgb_to_linear(i as u8) * g);
            }
            t
        })
        .collect();
    let w = rgb.width() as usize;
    rgb.par_chunks_mut((3 * w).max(3)).for_each(|row| {
        for p in row.chunks_exact_mut(3) {
            for ch in 0..3 {
                p[ch] = lut[ch][p[ch] as usize];
            }
        }
    });
}

impl RgbNoise for ExposureJitter {
    fn name(&self) -> &'static str {
        "exposure_jitter"
    }
    fn apply(&self, rgb: &mut RgbImage, seed: u64) {
        if off(self.level) {
            return;
        }
        let mut n = Normals::for_row(seed, 0);
        let g = 2f32.powf(self.level * self.sigma_stops * n.normal());
        apply_linear_gains(rgb, [g; 3]);
    }
}

impl RgbNoise for WhiteBalanceJitter {
    fn name(&self) -> &'static str {
        "white_balance_jitter"
    }
    fn apply(&self, rgb: &mut RgbImage, seed: u64) {
        if off(self.level) {
            return;
        }
        let mut n = Normals::for_row(seed, 0);
        let s = self.level * self.sigma_log_gain;
        let gains = [
            (s * n.normal()).exp(),
            (s * n.normal()).exp(),
            (s * n.normal()).exp(),
        ];
        apply_linear_gains(rgb, gains);
    }
}

/// Every RGB model, for recipes: `{"model": "gaussian_blur", "sigma_px": 1.2}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum RgbNoiseModel {
    /// See [`ShotNoise`].
    ShotNoise(ShotNoise),
    /// See [`GaussianBlur`].
    GaussianBlur(GaussianBlur),
    /// See [`ExposureJitter`].
    ExposureJitter(ExposureJitter),
    /// See [`WhiteBalanceJitter`].
    WhiteBalanceJitter(WhiteBalanceJitter),
}

impl RgbNoiseModel {
    fn inner(&self) -> &dyn RgbNoise {
        match self {
            Self::ShotNoise(m) => m,
            Self::GaussianBlur(m) => m,
            Self::ExposureJitter(m) => m,
            Self::WhiteBalanceJitter(m) => m,
        }
    }

    /// The same model with its `level` set to `level`.
    pub fn with_level(self, level: f32) -> Self {
        match self {
            Self::ShotNoise(m) => Self::ShotNoise(m.with_level(level)),
            Self::GaussianBlur(m) => Self::GaussianBlur(m.with_level(level)),
            Self::ExposureJitter(m) => Self::ExposureJitter(m.with_level(level)),
            Self::WhiteBalanceJitter(m) => Self::WhiteBalanceJitter(m.with_level(level)),
        }
    }

    /// Every RGB model with its defaults (level 1), in a fixed order.
    pub fn all_defaults() -> Vec<Self> {
        vec![
            Self::ShotNoise(ShotNoise::default()),
            Self::GaussianBlur(GaussianBlur::default()),
            Self::ExposureJitter(ExposureJitter::default()),
            Self::WhiteBalanceJitter(WhiteBalanceJitter::default()),
        ]
    }
}

impl RgbNoise for RgbNoiseModel {
    fn name(&self) -> &'static str {
        self.inner().name()
    }
    fn apply(&self, rgb: &mut RgbImage, seed: u64) {
        self.inner().apply(rgb, seed)
    }
}

/// RGB models applied in order.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RgbNoiseChain {
    /// The models, first applied first.
    pub models: Vec<RgbNoiseModel>,
}

impl RgbNoiseChain {
    /// A chain of `models`.
    pub fn new(models: Vec<RgbNoiseModel>) -> Self {
        Self { models }
    }

    /// The same chain with every model's `level` set to `level`.
    pub fn with_level(self, level: f32) -> Self {
        Self {
            models: self
                .models
                .into_iter()
                .map(|m| m.with_level(level))
                .collect(),
        }
    }

    /// The noisy copy of `rgb` (the input is untouched); model `i` draws from `(seed, i)`.
    pub fn apply(&self, rgb: &RgbImage, seed: u64) -> RgbImage {
        let copy = super::par_map_copy(rgb.as_raw(), |c| c);
        let mut out =
            RgbImage::from_raw(rgb.width(), rgb.height(), copy).unwrap_or_else(|| rgb.clone());
        for (i, m) in self.models.iter().enumerate() {
            m.apply(&mut out, mix_seed(seed, 0x5247_4200 + i as u64));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pattern(w: u32, h: u32, seed: u64) -> RgbImage {
        let mut n = Normals::for_row(seed, 0);
        RgbImage::from_fn(w, h, |_, _| {
            image::Rgb([
                (n.uniform() * 256.0) as u8,
                (n.uniform() * 256.0) as u8,
                (n.uniform() * 256.0) as u8,
            ])
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(16))]
        #[test]
        fn level_zero_identity_and_determinism(img_seed in any::<u64>(), seed in any::<u64>(), level in 0.1f32..5.0) {
            let img = pattern(24, 16, img_seed);
            for m in RgbNoiseModel::all_defaults() {
                let name = m.name();
                let zero = RgbNoiseChain::new(vec![m.clone().with_level(0.0)]);
                prop_assert_eq!(zero.apply(&img, seed), img.clone(), "{}", name);
                let c = RgbNoiseChain::new(vec![m.with_level(level)]);
                prop_assert_eq!(c.apply(&img, seed), c.apply(&img, seed), "{}", name);
            }
            // u8 output is in 0..=255 by type; the chain also keeps the size.
            let all = RgbNoiseChain::new(RgbNoiseModel::all_defaults()).with_level(level);
            let out = all.apply(&img, seed);
            prop_assert_eq!(out.dimensions(), img.dimensions());
            prop_assert_ne!(out, img);
        }
    }

    #[test]
    fn shot_noise_variance_is_proportional_to_intensity() {
        for i in [16u8, 64, 144] {
            let img = RgbImage::from_pixel(200, 170, image::Rgb([i; 3]));
            let out = RgbNoiseChain::new(vec![RgbNoiseModel::ShotNoise(ShotNoise::default())])
                .apply(&img, 3);
            let xs: Vec<f64> = out.as_raw().iter().map(|c| *c as f64).collect();
            let m = xs.iter().sum::<f64>() / xs.len() as f64;
            let var = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / xs.len() as f64;
            // Rounding to integers adds 1/12.
            let want = 0.25 * i as f64 + 1.0 / 12.0;
            assert!(
                (var / want - 1.0).abs() < 0.05,
                "I {i}: var {var} vs {want}"
            );
            assert!((m - i as f64).abs() < 0.1);
        }
    }

    #[test]
    fn round_u8_is_clamped_round_half_up() {
        for i in -4000..=30000 {
            let x = i as f32 * 0.01;
            let want = (x.clamp(0.0, 255.0) + 0.5).floor() as u8;
            assert_eq!(round_u8(x), want, "{x}");
        }
        for (x, want) in [(254.5f32, 255u8), (0.5, 1), (1e9, 255), (-1e9, 0)] {
            assert_eq!(round_u8(x), want, "{x}");
        }
    }

    #[test]
    fn blur_preserves_constants_and_spreads_a_point() {
        let flat = RgbImage::from_pixel(16, 12, image::Rgb([90, 30, 200]));
        let b = GaussianBlur::default();
        let mut f = flat.clone();
        b.apply(&mut f, 0);
        assert_eq!(f, flat);
        let mut dot = RgbImage::new(17, 17);
        dot.put_pixel(8, 8, image::Rgb([255, 255, 255]));
        b.apply(&mut dot, 0);
        let c = dot.get_pixel(8, 8).0[0];
        let side = dot.get_pixel(9, 8).0[0];
        let far = dot.get_pixel(8, 13).0[0];
        assert!(
            c < 255 && side > 0 && side < c && far == 0,
            "{c} {side} {far}"
        );
        // Symmetric.
        assert_eq!(dot.get_pixel(7, 8), dot.get_pixel(9, 8));
        assert_eq!(dot.get_pixel(8, 7), dot.get_pixel(8, 9));
    }

    #[test]
    fn gains_move_channels_the_right_way() {
        let img = RgbImage::from_pixel(8, 8, image::Rgb([100, 100, 100]));
        let mut seen_up = false;
        let mut seen_down = false;
        for seed in 0..20 {
            let out = RgbNoiseChain::new(vec![RgbNoiseModel::ExposureJitter(
                ExposureJitter::default(),
            )])
            .apply(&img, seed);
            let p = out.get_pixel(3, 3).0;
            assert!(p[0] == p[1] && p[1] == p[2], "exposure is grey");
            assert!(out.pixels().all(|q| q.0 == p), "one gain per frame");
            seen_up |= p[0] > 100;
            seen_down |= p[0] < 100;
        }
        assert!(seen_up && seen_down);
        let wb = RgbNoiseChain::new(vec![RgbNoiseModel::WhiteBalanceJitter(
            WhiteBalanceJitter::default().with_level(3.0),
        )])
        .apply(&img, 1);
        let p = wb.get_pixel(0, 0).0;
        assert!(p[0] != p[1] || p[1] != p[2], "channels differ: {p:?}");
    }
}
