//! Kinect v1 axial and lateral noise after Nguyen, Izadi & Lovell, "Modeling Kinect Sensor
//! Noise for Improved 3D Reconstruction and Tracking" (3DIMPVT 2012), with the constants used
//! in the V4R and rotors_simulator code (spec (d) 1):
//! - lateral: σ_L[px] = 0.8 + 0.035·θ/(π/2 − θ), applied as a per-pixel shift of the sampling
//!   position by N(0, σ_L²) in u and in v (so σ_L[m] = σ_L[px]·z/f_x);
//! - axial: σ_z = 0.0012 + 0.0019·(z − 0.4)² metres for θ ≤ π/3, plus
//!   0.0001·θ²/(√z·(π/2 − θ)²) for θ > π/3; applied as z += σ_z·N(0, 1).
//!
//! θ is the angle between the clean surface normal at the output pixel and its viewing ray,
//! clamped to `theta_clamp_rad` (both formulas diverge at 90°; real sensors drop those pixels,
//! see [`super::GrazingDropout`]). **Without normals θ = 0 is assumed everywhere**
//! (fronto-parallel: σ_L = 0.8 px, σ_z from the quadratic term only).

use super::{fast_acos, off, shift_then_noise, DepthNoise, SensorInput};
use bico_dataset::DepthMap;
use serde::{Deserialize, Serialize};
use std::f32::consts::FRAC_PI_2;

/// Nguyen et al. 2012 Kinect v1 noise: lateral shift then axial Gaussian noise.
///
/// `level` scales both standard deviations (σ_L and σ_z) linearly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KinectV1 {
    /// Lateral σ at θ = 0, pixels. Default 0.8.
    pub lateral_base_px: f32,
    /// Lateral angular coefficient, pixels. Default 0.035.
    pub lateral_angle_px: f32,
    /// Axial constant term, metres. Default 0.0012.
    pub axial_base_m: f32,
    /// Axial quadratic coefficient, 1/metres (σ += c·(z − z0)²). Default 0.0019.
    pub axial_quadratic_per_m: f32,
    /// Depth of the quadratic's minimum, metres. Default 0.4.
    pub axial_offset_m: f32,
    /// Coefficient of the steep-angle axial term (θ > π/3), metres^1.5. Default 0.0001.
    pub axial_angle_m: f32,
    /// θ is clamped to this many radians before the formulas. Default 85° (1.4835 rad).
    pub theta_clamp_rad: f32,
    /// Strength knob: 0 = off, 1 = Nguyen's σ values.
    pub level: f32,
}

impl Default for KinectV1 {
    fn default() -> Self {
        Self {
            lateral_base_px: 0.8,
            lateral_angle_px: 0.035,
            axial_base_m: 0.0012,
            axial_quadratic_per_m: 0.0019,
            axial_offset_m: 0.4,
            axial_angle_m: 0.0001,
            theta_clamp_rad: 85f32.to_radians(),
            level: 1.0,
        }
    }
}

impl KinectV1 {
    /// The same model at strength `level`.
    pub fn with_level(mut self, level: f32) -> Self {
        self.level = level;
        self
    }

    #[inline]
    fn clamp_theta(&self, theta_rad: f32) -> f32 {
        theta_rad.clamp(0.0, self.theta_clamp_rad.clamp(0.0, FRAC_PI_2 - 1e-3))
    }

    /// Lateral σ in pixels at incidence angle `theta_rad`, level 1.
    #[inline]
    pub fn lateral_sigma_px(&self, theta_rad: f32) -> f32 {
        let t = self.clamp_theta(theta_rad);
        self.lateral_base_px + self.lateral_angle_px * t / (FRAC_PI_2 - t)
    }

    /// Axial σ in metres at depth `z_m` and incidence angle `theta_rad`, level 1.
    #[inline]
    pub fn axial_sigma_m(&self, z_m: f32, theta_rad: f32) -> f32 {
        let t = self.clamp_theta(theta_rad);
        let dz = z_m - self.axial_offset_m;
        let s = self.axial_base_m + self.axial_quadratic_per_m * dz * dz;
        // Both branches are cheap and finite (g ≥ 1e-3): computed always, selected, so row
        // loops stay branch-free.
        let g = FRAC_PI_2 - t;
        let steep = self.axial_angle_m * t * t / (z_m.max(1e-6).sqrt() * g * g);
        if t > std::f32::consts::FRAC_PI_3 {
            s + steep
        } else {
            s
        }
    }
}

impl DepthNoise for KinectV1 {
    fn name(&self) -> &'static str {
        "kinect_v1"
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, seed: u64) {
        if off(self.level) || !input.matches(depth) {
            return;
        }
        let l = self.level;
        // A by-value copy for the per-pixel closures, so that they are self-contained.
        let (m, m2) = (self.clone(), self.clone());
        // One sweep: per row, θ from the normals (fast acos, error < 1e-4 rad; 0 without
        // normals), then per pixel the lateral shift and the axial noise at the shifted depth.
        shift_then_noise(
            depth,
            seed,
            #[inline(always)]
            |v, theta| {
                input.cos_incidence_row(v, theta);
                for t in theta.iter_mut() {
                    *t = self.clamp_theta(fast_acos(*t));
                }
            },
            move |theta| l * m.lateral_sigma_px(theta),
            move |theta, z, g| z + l * m2.axial_sigma_m(z, theta) * g,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;
    use glam::Vec3;

    #[test]
    fn formula_reproduces_the_published_values() {
        let m = KinectV1::default();
        for (z, want) in [(1.0, 0.00188), (2.0, 0.00606), (3.0, 0.0140)] {
            let s = m.axial_sigma_m(z, 0.5);
            assert!((s - want).abs() / want < 0.005, "{z}: {s}");
        }
        assert!((m.lateral_sigma_px(0.0) - 0.8).abs() < 1e-6);
        // Steep angles add noise; it grows towards 90°.
        assert!(m.axial_sigma_m(1.0, 1.3) > m.axial_sigma_m(1.0, 1.0));
        assert!(m.lateral_sigma_px(1.3) > m.lateral_sigma_px(0.5));
    }

    /// Flat fronto-parallel plane (lateral shifts move nothing): the empirical std of the
    /// axial noise over 10^5 pixels is Nguyen's σ_z within 3 %.
    #[test]
    fn empirical_axial_std_on_a_flat_plane() {
        let (w, h) = (400, 250);
        let k = camera(w, h);
        let n = facing(w, h);
        for (z, want) in [(1.0f32, 0.001884f64), (2.0, 0.006064), (3.0, 0.014044)] {
            let d = plane(w, h, z);
            let input = SensorInput::new(&d, &k).unwrap().with_normals(&n).unwrap();
            let mut out = d.clone();
            KinectV1::default().apply(&input, &mut out, 11);
            let r = residuals(&d, &out);
            assert_eq!(r.len(), (w * h) as usize);
            let (_, std) = mean_std(&r);
            assert!((std / want - 1.0).abs() < 0.03, "z {z}: {std} vs {want}");
        }
    }

    /// The lateral shift on a horizontal depth ramp z = a + b·u turns into depth noise of
    /// std b·σ_L (bilinear resampling); checks σ_L = 0.8 px at θ = 0 and the angle formula.
    #[test]
    fn empirical_lateral_shift_std() {
        let (w, h) = (400, 250);
        let k = camera(w, h);
        let b = 0.001f32; // metres per pixel
        let mut d = plane(w, h, 0.0);
        for v in 0..h {
            for u in 0..w {
                d.set(u, v, 1.0 + b * u as f32);
            }
        }
        let m = KinectV1 {
            axial_base_m: 0.0,
            axial_quadratic_per_m: 0.0,
            axial_angle_m: 0.0,
            ..KinectV1::default()
        };
        // θ = 0 (no normals) and θ = 50° from normals tilted about the y axis relative to the
        // pixel ray (approximately: use the centre ray; the formula's slope is gentle there).
        let tilted: Vec<Vec3> = vec![Vec3::new(0.766, 0.0, -0.643); (w * h) as usize];
        for normals in [None, Some(&tilted)] {
            let mut input = SensorInput::new(&d, &k).unwrap();
            if let Some(n) = normals {
                input = input.with_normals(n).unwrap();
            }
            let mut out = d.clone();
            m.apply(&input, &mut out, 5);
            // Interior only (no clamping at the border).
            let mut r = Vec::new();
            let mut want = Vec::new();
            for v in 4..h - 4 {
                for u in 4..w - 4 {
                    r.push((out.get(u, v) - d.get(u, v)) as f64);
                    want.push(m.lateral_sigma_px(input.incidence_angle(u, v)) as f64);
                }
            }
            let (_, std) = mean_std(&r);
            let want_rms = (want.iter().map(|s| s * s).sum::<f64>() / want.len() as f64).sqrt();
            let want_std = b as f64 * want_rms;
            assert!((std / want_std - 1.0).abs() < 0.03, "{std} vs {want_std}");
        }
    }

    #[test]
    fn grazing_normals_are_noisier() {
        let (w, h) = (64, 48);
        let k = camera(w, h);
        let d = plane(w, h, 1.0);
        let steep = vec![Vec3::new(0.985, 0.0, -0.174); (w * h) as usize]; // ~80°
        let flat = facing(w, h);
        let std_of = |n: &[Vec3]| {
            let input = SensorInput::new(&d, &k).unwrap().with_normals(n).unwrap();
            let mut out = d.clone();
            KinectV1::default().apply(&input, &mut out, 2);
            mean_std(&residuals(&d, &out)).1
        };
        assert!(std_of(&steep) > 3.0 * std_of(&flat));
    }
}
