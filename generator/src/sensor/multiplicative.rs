//! Multiplicative (depth-proportional) Gaussian noise, z' = z·(1 + level·σ_rel·N(0, 1)), spec
//! (d) 7. No standard default exists; σ_rel is exposed. Readings pushed to ≤ 0 are dropped.

use super::{off, per_pixel, DepthNoise, SensorInput};
use bico_dataset::DepthMap;
use serde::{Deserialize, Serialize};

/// Depth-proportional Gaussian noise.
///
/// `level` scales σ_rel: the effective relative standard deviation is `level · sigma_rel`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Multiplicative {
    /// Relative standard deviation (dimensionless) at level 1. Default 0.001 (0.1 %, i.e. 1 mm
    /// at 1 m; spec (d) 7 gives no canonical value).
    pub sigma_rel: f32,
    /// Strength knob: 0 = off, 1 = `sigma_rel`.
    pub level: f32,
}

impl Default for Multiplicative {
    fn default() -> Self {
        Self {
            sigma_rel: 0.001,
            level: 1.0,
        }
    }
}

impl Multiplicative {
    /// The same model at strength `level`.
    pub fn with_level(mut self, level: f32) -> Self {
        self.level = level;
        self
    }
}

impl DepthNoise for Multiplicative {
    fn name(&self) -> &'static str {
        "multiplicative"
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, seed: u64) {
        if off(self.level) || !input.matches(depth) {
            return;
        }
        let s = self.level * self.sigma_rel;
        per_pixel(depth, seed, move |z, g| z * (1.0 + s * g));
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;

    #[test]
    fn empirical_relative_std_matches() {
        let (w, h) = (400, 250);
        let k = camera(w, h);
        for z in [0.5f32, 2.0, 4.0] {
            let d = plane(w, h, z);
            let input = SensorInput::new(&d, &k).unwrap();
            let mut out = d.clone();
            Multiplicative::default()
                .with_level(2.0)
                .apply(&input, &mut out, 9);
            let (_, std) = mean_std(&residuals(&d, &out));
            let want = 0.002 * z as f64;
            assert!((std / want - 1.0).abs() < 0.02, "z {z}: {std} vs {want}");
        }
    }
}
