//! Training-time augmentation of one crop (docs/estimator.md §2.7): colour jitter, bounding-box
//! noise, occluder pasting, background replacement, RGB and point noise.
//!
//! Every draw comes from the caller's seeded generator, in a fixed order, so the same seed
//! gives the same sample on any thread count. The crop is interleaved RGB on the 0–255 scale
//! (H·W·3). This module never touches depth values (occluded pixels simply drop out of the
//! point set, as in the reference) and never reads files.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Augmentation strengths. `Default` is paper-like: torchvision `ColorJitter(0.2, 0.2, 0.2,
/// 0.05)`, LineMOD box noise ±20 px, YCB-style occluder pasting and background replacement,
/// RGB noise σ = 7 (0–255), and a small point jitter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Augment {
    /// Brightness factor drawn from [1 − b, 1 + b].
    pub brightness: f32,
    /// Contrast factor drawn from [1 − c, 1 + c] (blend with the crop's mean grey).
    pub contrast: f32,
    /// Saturation factor drawn from [1 − s, 1 + s] (blend with each pixel's grey).
    pub saturation: f32,
    /// Hue shift drawn from [−h, h] turns (rotation about the grey axis).
    pub hue: f32,
    /// Each of the box's x, y, w, h gets a uniform integer in [−n, n) pixels.
    pub box_noise_px: u32,
    /// Probability of pasting one occluder (a patch copied from elsewhere in the same image)
    /// over the crop; the object's pixels under it leave the point set.
    pub occluder_prob: f32,
    /// Largest occluder side as a fraction of the crop side.
    pub occluder_max_fraction: f32,
    /// Probability of replacing the crop's background (pixels outside the mask) with a patch
    /// of the same image at a random offset.
    pub background_prob: f32,
    /// σ of i.i.d. Gaussian RGB noise on the 0–255 scale.
    pub pixel_noise: f32,
    /// σ of i.i.d. Gaussian noise added to each back-projected point, metres per axis.
    pub point_noise_m: f32,
}

impl Default for Augment {
    fn default() -> Self {
        Self {
            brightness: 0.2,
            contrast: 0.2,
            saturation: 0.2,
            hue: 0.05,
            box_noise_px: 20,
            occluder_prob: 0.3,
            occluder_max_fraction: 0.5,
            background_prob: 0.3,
            pixel_noise: 7.0,
            point_noise_m: 0.001,
        }
    }
}

/// A standard normal draw (Box–Muller on two uniforms).
pub fn gauss(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random::<f32>().max(1e-7);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

fn factor(rng: &mut ChaCha8Rng, s: f32) -> f32 {
    if s > 0.0 {
        rng.random_range(1.0 - s..1.0 + s).max(0.0)
    } else {
        1.0
    }
}

fn grey(p: [f32; 3]) -> f32 {
    0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]
}

/// Colour jitter in place: brightness, contrast, saturation, hue (in that order, as drawn),
/// clamped to [0, 255].
pub fn colour_jitter(rgb: &mut [f32], a: &Augment, rng: &mut ChaCha8Rng) {
    let b = factor(rng, a.brightness);
    let c = factor(rng, a.contrast);
    let s = factor(rng, a.saturation);
    let h = if a.hue > 0.0 {
        rng.random_range(-a.hue..a.hue)
    } else {
        0.0
    };
    let px = rgb.len() / 3;
    if px == 0 {
        return;
    }
    let mean = rgb
        .chunks_exact(3)
        .map(|p| grey([p[0], p[1], p[2]]) * b)
        .sum::<f32>()
        / px as f32;
    // Hue: rotation by 2πh about the grey axis (1, 1, 1)/√3 (Rodrigues).
    let (sin, cos) = (std::f32::consts::TAU * h).sin_cos();
    let k = (1.0 - cos) / 3.0;
    let r3 = sin / 3f32.sqrt();
    let m = [
        [cos + k, k - r3, k + r3],
        [k + r3, cos + k, k - r3],
        [k - r3, k + r3, cos + k],
    ];
    for p in rgb.chunks_exact_mut(3) {
        let mut q = [p[0] * b, p[1] * b, p[2] * b];
        for v in &mut q {
            *v = mean + (*v - mean) * c;
        }
        let g = grey(q);
        for v in &mut q {
            *v = g + (*v - g) * s;
        }
        for (i, out) in p.iter_mut().enumerate() {
            let v = m[i][0] * q[0] + m[i][1] * q[1] + m[i][2] * q[2];
            *out = v.clamp(0.0, 255.0);
        }
    }
}

/// Adds i.i.d. Gaussian noise of σ = `sigma` (0–255 scale) to every channel, clamped.
pub fn pixel_noise(rgb: &mut [f32], sigma: f32, rng: &mut ChaCha8Rng) {
    if sigma <= 0.0 {
        return;
    }
    for v in rgb.iter_mut() {
        *v = (*v + sigma * gauss(rng)).clamp(0.0, 255.0);
    }
}

/// Box noise: each of `[x, y, w, h]` moves by a uniform integer in [−n, n); w and h stay ≥ 1.
pub fn jitter_box(b: [i64; 4], n: u32, rng: &mut ChaCha8Rng) -> [i64; 4] {
    if n == 0 {
        return b;
    }
    let n = n as i64;
    let mut d = [0i64; 4];
    for v in &mut d {
        *v = rng.random_range(-n..n);
    }
    [
        b[0] + d[0],
        b[1] + d[1],
        (b[2] + d[2]).max(1),
        (b[3] + d[3]).max(1),
    ]
}

/// An axis-aligned rectangle in crop pixels: rows `[r0, r1)`, columns `[c0, c1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    /// First row.
    pub r0: usize,
    /// Row past the end.
    pub r1: usize,
    /// First column.
    pub c0: usize,
    /// Column past the end.
    pub c1: usize,
}

impl Rect {
    /// True when crop pixel (r, c) is inside.
    pub fn contains(&self, r: usize, c: usize) -> bool {
        r >= self.r0 && r < self.r1 && c >= self.c0 && c < self.c1
    }
}

/// A random occluder rectangle in an `h × w` crop: sides uniform in [1/8, max_fraction] of the
/// crop side, placed uniformly.
pub fn occluder_rect(h: usize, w: usize, max_fraction: f32, rng: &mut ChaCha8Rng) -> Rect {
    let f = max_fraction.clamp(0.125, 1.0);
    let rh = ((rng.random_range(0.125..=f) * h as f32) as usize).clamp(1, h);
    let rw = ((rng.random_range(0.125..=f) * w as f32) as usize).clamp(1, w);
    let r0 = rng.random_range(0..=h - rh);
    let c0 = rng.random_range(0..=w - rw);
    Rect {
        r0,
        r1: r0 + rh,
        c0,
        c1: c0 + rw,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn jitter_is_seeded_bounded_and_changes_colours() {
        let base: Vec<f32> = (0..300).map(|i| (i * 7 % 256) as f32).collect();
        let a = Augment::default();
        let mut x = base.clone();
        let mut y = base.clone();
        colour_jitter(&mut x, &a, &mut ChaCha8Rng::seed_from_u64(3));
        colour_jitter(&mut y, &a, &mut ChaCha8Rng::seed_from_u64(3));
        assert_eq!(x, y);
        assert!(x.iter().all(|v| (0.0..=255.0).contains(v)));
        assert_ne!(x, base);
    }

    #[test]
    fn zero_strengths_leave_colours_alone() {
        let base: Vec<f32> = (0..300).map(|i| (i * 7 % 256) as f32).collect();
        let a = Augment {
            brightness: 0.0,
            contrast: 0.0,
            saturation: 0.0,
            hue: 0.0,
            ..Augment::default()
        };
        let mut x = base.clone();
        colour_jitter(&mut x, &a, &mut ChaCha8Rng::seed_from_u64(1));
        for (p, q) in x.iter().zip(&base) {
            assert!((p - q).abs() < 1e-3, "{p} vs {q}");
        }
    }

    #[test]
    fn gauss_has_unit_moments() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let v: Vec<f32> = (0..20000).map(|_| gauss(&mut rng)).collect();
        let m = v.iter().sum::<f32>() / v.len() as f32;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f32>() / v.len() as f32;
        assert!(m.abs() < 0.03 && (var - 1.0).abs() < 0.05, "{m} {var}");
    }

    #[test]
    fn occluder_fits_the_crop() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..200 {
            let r = occluder_rect(40, 56, 0.5, &mut rng);
            assert!(r.r1 <= 40 && r.c1 <= 56 && r.r0 < r.r1 && r.c0 < r.c1);
        }
    }
}
