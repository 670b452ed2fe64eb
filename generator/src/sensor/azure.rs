//! The Azure-Kinect-like depth model of BlenderProc's `add_kinect_azure_noise` (after
//! Tölgyessy et al., "Evaluation of the Azure Kinect and Its Comparison to Kinect V1 and
//! Kinect V2", Sensors 21(2):413, 2021), spec (d) 5, in its order:
//! 1. Gaussian pixel shifts, σ = 0.25 px in u and v (bilinear resampling where all four
//!    neighbours hold readings, else nearest; clamped to the image);
//! 2. additive noise z += (0.0005 + max(z − 0.5, 0)·0.001)·N(0, 1) metres (1.0 mm at 1 m,
//!    3.0 mm at 3 m; BlenderProc's comment says 3.6 mm at 3 m, the formula gives 3.0);
//! 3. discontinuity holes: z = 0 where the 3×3 max − min of the noisy depth exceeds 0.8 m
//!    (valid readings only);
//! 4. dark-surface dropout: z = 0 where grey(RGB) < 15 of 255, with grey = 0.299 R + 0.587 G +
//!    0.114 B of the 8-bit sRGB values (OpenCV's RGB→grey). **Skipped when the input has no
//!    RGB image.**

use super::{drop_discontinuities_or, off, shift_then_noise, DepthNoise, SensorInput};
use bico_dataset::DepthMap;
use serde::{Deserialize, Serialize};

/// BlenderProc's Azure Kinect model.
///
/// `level` scales the shift σ and the additive σ, divides the discontinuity threshold and
/// scales the dark threshold (`grey < level · dark_grey_threshold`); level 0 changes nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AzureKinect {
    /// Pixel-shift standard deviation, pixels. Default 0.25.
    pub shift_sigma_px: f32,
    /// Additive σ at and below `slope_start_m`, metres. Default 0.0005.
    pub sigma_base_m: f32,
    /// Growth of the additive σ per metre beyond `slope_start_m` (m/m). Default 0.001.
    pub sigma_slope: f32,
    /// Depth where the σ starts growing, metres. Default 0.5.
    pub slope_start_m: f32,
    /// 3×3 max − min above which the centre is dropped, metres. Default 0.8.
    pub discontinuity_m: f32,
    /// Grey level (0–255) below which a reading is dropped. Default 15.
    pub dark_grey_threshold: f32,
    /// Strength knob: 0 = off, 1 = BlenderProc's values.
    pub level: f32,
}

impl Default for AzureKinect {
    fn default() -> Self {
        Self {
            shift_sigma_px: 0.25,
            sigma_base_m: 0.0005,
            sigma_slope: 0.001,
            slope_start_m: 0.5,
            discontinuity_m: 0.8,
            dark_grey_threshold: 15.0,
            level: 1.0,
        }
    }
}

impl AzureKinect {
    /// The same model at strength `level`.
    pub fn with_level(mut self, level: f32) -> Self {
        self.level = level;
        self
    }

    /// Additive σ in metres at depth `z_m`, level 1.
    #[inline]
    pub fn sigma_m(&self, z_m: f32) -> f32 {
        self.sigma_base_m + (z_m - self.slope_start_m).max(0.0) * self.sigma_slope
    }
}

impl DepthNoise for AzureKinect {
    fn name(&self) -> &'static str {
        "azure_kinect"
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, seed: u64) {
        if off(self.level) || !input.matches(depth) {
            return;
        }
        let l = self.level;
        let shift = l * self.shift_sigma_px;
        let m = self.clone(); // by value into the per-pixel closures
                              // Steps 1 and 2 in one sweep, steps 3 and 4 in another.
        shift_then_noise(
            depth,
            seed,
            |_, _| {},
            move |_| shift,
            move |_, z, g| z + l * m.sigma_m(z) * g,
        );
        let thr = l * self.dark_grey_threshold;
        let rgb = input.rgb().map(|im| im.as_raw().as_slice());
        let w = depth.width as usize;
        drop_discontinuities_or(depth, self.discontinuity_m / l, |v, row| {
            let Some(px) = rgb else {
                return;
            };
            let thr_row = thr; // a register, not a load per pixel
            for (z, p) in row
                .iter_mut()
                .zip(px[3 * w * v..3 * w * (v + 1)].chunks_exact(3))
            {
                let grey = 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
                *z = if grey < thr_row { 0.0 } else { *z };
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;
    use image::RgbImage;

    #[test]
    fn additive_sigma_matches_formula() {
        let m = AzureKinect::default();
        assert!((m.sigma_m(1.0) - 0.001).abs() < 1e-7);
        assert!((m.sigma_m(3.0) - 0.003).abs() < 1e-7);
        assert!((m.sigma_m(0.3) - 0.0005).abs() < 1e-7);
        let (w, h) = (400, 250);
        let k = camera(w, h);
        for z in [1.0f32, 3.0] {
            let d = plane(w, h, z);
            let input = SensorInput::new(&d, &k).unwrap();
            let mut out = d.clone();
            m.apply(&input, &mut out, 4);
            let (_, std) = mean_std(&residuals(&d, &out));
            let want = m.sigma_m(z) as f64;
            assert!((std / want - 1.0).abs() < 0.03, "z {z}: {std} vs {want}");
        }
    }

    #[test]
    fn dark_pixels_and_big_steps_become_holes() {
        let (w, h) = (64, 48);
        let k = camera(w, h);
        let mut d = plane(w, h, 1.0);
        for v in 0..h {
            for u in 32..w {
                d.set(u, v, 2.5);
            }
        }
        let mut rgb = RgbImage::from_pixel(w, h, image::Rgb([200, 180, 160]));
        for u in 0..w {
            rgb.put_pixel(u, 40, image::Rgb([10, 12, 20]));
        }
        let input = SensorInput::new(&d, &k).unwrap().with_rgb(&rgb).unwrap();
        let mut out = d.clone();
        AzureKinect::default().apply(&input, &mut out, 1);
        for v in 0..h {
            for u in 0..w {
                let o = out.get(u, v);
                if v == 40 {
                    assert_eq!(o, 0.0);
                } else if (u as i32 - 31).abs() > 3 && (u as i32 - 32).abs() > 3 {
                    // Far from the step (beyond any 0.25-px shift): still a reading.
                    assert!(o > 0.9, "({u}, {v}) = {o}");
                }
            }
        }
        // The step columns are holes in most rows.
        let holes = (0..h)
            .filter(|v| *v != 40 && out.get(31, *v) == 0.0)
            .count();
        assert!(holes as u32 > h / 2, "{holes}");
    }
}
