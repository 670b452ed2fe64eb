//! Grazing-angle dropout (spec (d) 8): a structured-light or ToF sensor returns nothing where
//! the surface is seen nearly edge-on, θ > θ_max (Nguyen et al.'s σ_z diverges as θ → 90°;
//! typical choices 70–85°). θ comes from the clean normals of [`SensorInput`]; **without
//! normals nothing is dropped** (θ = 0 is assumed, as everywhere in this module).

use super::{off, DepthNoise, SensorInput};
use bico_dataset::DepthMap;
use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f32::consts::FRAC_PI_2;

/// Holes where the viewing angle is too steep.
///
/// `level` widens the dropped band of angles: readings with
/// `θ > π/2 − level·(π/2 − theta_max_rad)` are dropped (level 1: θ > 80°, level 2: θ > 70°,
/// level 0: nothing).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GrazingDropout {
    /// Largest incidence angle kept at level 1, radians. Default 80° (1.3963 rad).
    pub theta_max_rad: f32,
    /// Strength knob: 0 = off, 1 = `theta_max_rad`.
    pub level: f32,
}

impl Default for GrazingDropout {
    fn default() -> Self {
        Self {
            theta_max_rad: 80f32.to_radians(),
            level: 1.0,
        }
    }
}

impl GrazingDropout {
    /// The same model at strength `level`.
    pub fn with_level(mut self, level: f32) -> Self {
        self.level = level;
        self
    }

    /// The angle (radians) above which readings are dropped at this level.
    pub fn threshold_rad(&self) -> f32 {
        FRAC_PI_2 - self.level * (FRAC_PI_2 - self.theta_max_rad)
    }
}

impl DepthNoise for GrazingDropout {
    fn name(&self) -> &'static str {
        "grazing_dropout"
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, _seed: u64) {
        if off(self.level) || !input.matches(depth) || input.normals().is_none() {
            return;
        }
        // θ > thr  ⇔  cos θ < cos thr (θ, thr in [0, π/2]); a threshold < 0 drops every
        // reading. With cos θ = |n·r| / (|n|·|r|) and cos thr > 0 the test needs no root or
        // division: (n·r)² < cos² thr · |n|²·|r|² (a zero normal, cos θ = 1, is never dropped).
        let thr = self.threshold_rad();
        let Some(normals) = input.normals() else {
            return;
        };
        if thr < 0.0 {
            depth.data.fill(0.0);
            return;
        }
        let cos_thr = thr.cos();
        if cos_thr <= 0.0 {
            return;
        }
        let c2 = cos_thr * cos_thr;
        let w = depth.width as usize;
        // x/z of each column's ray, once (the rows share them); the loop is branch-free.
        let rxs: Vec<f32> = (0..w).map(|u| input.ray_at(u, 0).0).collect();
        depth
            .data
            .par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(v, row)| {
                let c2_row = c2; // a register, not a load per pixel
                let (_, ry) = input.ray_at(0, v);
                super::simd::widest(
                    #[inline(always)]
                    || {
                        for ((z, n), rx) in row.iter_mut().zip(&normals[v * w..]).zip(&rxs) {
                            let ray = Vec3::new(*rx, ry, 1.0);
                            let nn = n.length_squared() * ray.length_squared();
                            let d = n.dot(ray);
                            let drop = (nn > 1e-24) & (nn < f32::INFINITY) & (d * d < c2_row * nn);
                            *z = if drop { 0.0 } else { *z };
                        }
                    },
                )
            });
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        /// Random normals: a reading is dropped exactly when its θ exceeds the threshold.
        #[test]
        fn holes_only_at_grazing_normals(
            normals in proptest::collection::vec(
                (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..-0.01), 16 * 12),
            level in 0.2f32..3.0,
        ) {
            let k = camera(16, 12);
            let d = plane(16, 12, 1.2);
            let n: Vec<Vec3> = normals.iter().map(|(x, y, z)| Vec3::new(*x, *y, *z).normalize()).collect();
            let input = SensorInput::new(&d, &k).unwrap().with_normals(&n).unwrap();
            let m = GrazingDropout::default().with_level(level);
            let mut out = d.clone();
            m.apply(&input, &mut out, 0);
            for v in 0..12 {
                for u in 0..16 {
                    let theta = input.incidence_angle(u, v);
                    let o = out.get(u, v);
                    if (theta - m.threshold_rad()).abs() > 1e-4 {
                        prop_assert_eq!(o == 0.0, theta > m.threshold_rad(), "θ {}", theta);
                    }
                }
            }
        }
    }

    #[test]
    fn default_threshold_is_80_degrees_and_no_normals_is_noop() {
        let m = GrazingDropout::default();
        assert!((m.threshold_rad().to_degrees() - 80.0).abs() < 1e-3);
        assert!((m.clone().with_level(2.0).threshold_rad().to_degrees() - 70.0).abs() < 1e-3);
        let k = camera(16, 12);
        let d = plane(16, 12, 1.0);
        let input = SensorInput::new(&d, &k).unwrap();
        let mut out = d.clone();
        m.apply(&input, &mut out, 0);
        assert_eq!(out, d);
    }
}
