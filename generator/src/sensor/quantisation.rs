//! Structured-light disparity quantisation as in simkinect (Handa et al. 2014, ICL-NUIM; spec
//! (d) 2 steps 2 and 4): the sensor measures disparity d = f·b/z in steps of 1/8 px, so depth
//! comes in bands z' = f·b / (round(8·f·b/z)/8) whose spacing grows as z²/(8·f·b). Optional
//! disparity noise before rounding gives the Barron & Malik 2013 form z' = c/round(c/z + η)
//! (spec (d) 3), off by default. A disparity that rounds to ≤ 0 (beyond the sensor's range) is
//! dropped to "no reading".

use super::{off, per_pixel, sanitize, where_valid, DepthNoise, SensorInput};
use bico_dataset::DepthMap;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Disparity quantisation of a projector–camera pair.
///
/// `level` scales the disparity step: the effective step is `level · subpixel_px` pixels (and
/// the disparity noise σ likewise).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisparityQuantisation {
    /// Projector–camera baseline, metres. Default 0.075 (Kinect v1, simkinect).
    pub baseline_m: f64,
    /// Focal length in pixels; `None` uses the camera's `fx`. simkinect fixes 480.
    pub focal_px: Option<f64>,
    /// Disparity step at level 1, pixels. Default 1/8.
    pub subpixel_px: f64,
    /// Standard deviation of Gaussian disparity noise added before rounding, pixels, at level
    /// 1. Default 0 (pure quantisation).
    pub disparity_sigma_px: f64,
    /// Strength knob: 0 = off, 1 = 1/8-px steps.
    pub level: f32,
}

impl Default for DisparityQuantisation {
    fn default() -> Self {
        Self {
            baseline_m: 0.075,
            focal_px: None,
            subpixel_px: 0.125,
            disparity_sigma_px: 0.0,
            level: 1.0,
        }
    }
}

impl DisparityQuantisation {
    /// The same model at strength `level`.
    pub fn with_level(mut self, level: f32) -> Self {
        self.level = level;
        self
    }

    /// The quantised depth (metres) of a reading at `z_m` through focal length `f_px`, without
    /// disparity noise; 0 when the disparity rounds to 0.
    pub fn quantise(&self, z_m: f64, f_px: f64) -> f64 {
        let fb = f_px * self.baseline_m;
        let step = self.subpixel_px * self.level as f64;
        let dq = (fb / z_m / step).round() * step;
        if dq > 0.0 {
            fb / dq
        } else {
            0.0
        }
    }
}

impl DepthNoise for DisparityQuantisation {
    fn name(&self) -> &'static str {
        "disparity_quantisation"
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, seed: u64) {
        if off(self.level)
            || !input.matches(depth)
            || !(self.subpixel_px > 0.0 && self.subpixel_px.is_finite())
        {
            return;
        }
        let f = self.focal_px.unwrap_or(input.camera().fx);
        let fb = f * self.baseline_m;
        if !(fb > 0.0 && fb.is_finite()) {
            return;
        }
        let step = self.subpixel_px * self.level as f64;
        let inv_step = 1.0 / step;
        let sigma = self.disparity_sigma_px * self.level as f64;
        // round() for x > 0 as floor(x + 0.5) without a libm call or an integer conversion
        // (both scalar on baseline x86-64): adding and removing 2^52 rounds to an integer, one
        // compare turns that into the floor (exact below 2^52; larger x saturate). x ≤ 0 gives
        // no reading. Branch-free, so the row loop vectorises.
        const TWO_52: f64 = 4_503_599_627_370_496.0;
        let quantise = move |d: f64| {
            let x = d * inv_step;
            let y = (x + 0.5).min(0.5 * TWO_52);
            let r = (y + TWO_52) - TWO_52;
            let dq = (if r > y { r - 1.0 } else { r }) * step;
            let zq = (fb / dq) as f32;
            if x > 0.0 && dq > 0.0 {
                zq
            } else {
                0.0
            }
        };
        if sigma > 0.0 {
            per_pixel(depth, seed, move |z, g| {
                quantise(fb / z as f64 + sigma * g as f64)
            });
        } else {
            // No randomness: a plain sweep the compiler can keep branch-light.
            let w = depth.width as usize;
            depth.data.par_chunks_mut(w.max(1)).for_each(|row| {
                let quantise_row = quantise; // captures in registers (see `shift_then_noise`)
                super::simd::widest(
                    #[inline(always)]
                    || {
                        for z in row.iter_mut() {
                            *z = where_valid(*z, sanitize(quantise_row(fb / *z as f64)));
                        }
                    },
                )
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;

    /// At 1, 2 and 3 m the output lies on the band lattice f·b/(k/8) and the spacing of
    /// neighbouring bands is f·b/d − f·b/(d + 1/8) ≈ z²/(8·f·b): with f = 480, b = 0.075 that
    /// is 3.47, 13.9 and 31.2 mm.
    #[test]
    fn quantisation_step_matches_formula() {
        let (w, h) = (64, 48);
        let k = camera(w, h);
        let m = DisparityQuantisation {
            focal_px: Some(480.0),
            ..Default::default()
        };
        let fb = 480.0 * 0.075;
        for (z0, step_mm) in [(1.0f64, 3.47), (2.0, 13.9), (3.0, 31.2)] {
            // A gentle ramp around z0 spanning several bands.
            let mut d = plane(w, h, 0.0);
            for v in 0..h {
                for u in 0..w {
                    let t = (v * w + u) as f64 / (w * h) as f64 - 0.5;
                    d.set(u, v, (z0 + t * 4.0 * step_mm / 1000.0) as f32);
                }
            }
            let input = SensorInput::new(&d, &k).unwrap();
            let mut out = d.clone();
            m.apply(&input, &mut out, 0);
            let mut bands: Vec<f64> = out.data.iter().map(|z| *z as f64).collect();
            for (zq, z) in bands.iter().zip(&d.data) {
                // On the lattice: 8·f·b/z' is an integer.
                let k8 = 8.0 * fb / zq;
                assert!((k8 - k8.round()).abs() < 1e-3, "{zq} not on lattice");
                // Rounded to the nearest disparity.
                let want = fb / ((8.0 * fb / *z as f64).round() / 8.0);
                assert!((zq - want).abs() < 1e-6);
            }
            bands.sort_by(|a, b| a.partial_cmp(b).unwrap());
            bands.dedup_by(|a, b| (*a - *b).abs() < 1e-7);
            assert!(bands.len() >= 3, "only {} bands", bands.len());
            let mid = bands.len() / 2;
            let spacing_mm = (bands[mid] - bands[mid - 1]) * 1000.0;
            assert!(
                (spacing_mm / step_mm - 1.0).abs() < 0.05,
                "z {z0}: band spacing {spacing_mm} mm vs {step_mm}"
            );
            // The error never exceeds half a band.
            for (zq, z) in out.data.iter().zip(&d.data) {
                assert!(((zq - z).abs() as f64) * 1000.0 <= 0.5 * step_mm * 1.05);
            }
        }
    }

    #[test]
    fn camera_focal_is_used_by_default_and_level_widens_steps() {
        let k = camera(64, 48); // fx = 60
        let m = DisparityQuantisation::default();
        let fb = 60.0 * 0.075;
        assert!((m.quantise(1.0, 60.0) - fb / ((8.0 * fb / 1.0f64).round() / 8.0)).abs() < 1e-12);
        let d = plane(64, 48, 1.01);
        let input = SensorInput::new(&d, &k).unwrap();
        let mut out = d.clone();
        m.apply(&input, &mut out, 0);
        assert!((out.data[0] as f64 - m.quantise(1.01, 60.0)).abs() < 1e-6);
        let coarse = m.clone().with_level(2.0);
        let k4 = 4.0 * fb / coarse.quantise(1.01, 60.0);
        assert!((k4 - k4.round()).abs() < 1e-9, "level 2 = 1/4 px steps");
        // Far beyond range: disparity rounds to 0, no reading.
        assert_eq!(m.quantise(1e4, 60.0), 0.0);
    }
}
