//! Additive white Gaussian depth noise, z' = z + level·σ·N(0, 1): the simplest baseline (spec
//! (d) 7 lists no canonical σ for it, as for the multiplicative model). It never creates a
//! reading where there is none and drops a reading pushed to ≤ 0.

use super::{off, per_pixel, DepthNoise, SensorInput};
use bico_dataset::DepthMap;
use serde::{Deserialize, Serialize};

/// Additive Gaussian noise with a depth-independent standard deviation.
///
/// `level` scales σ: the effective standard deviation is `level · sigma_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Gaussian {
    /// Standard deviation in metres at level 1. Default 0.001 (1 mm, the Azure model's value at
    /// 1 m, spec (d) 5; there is no literature default for a plain Gaussian).
    pub sigma_m: f32,
    /// Strength knob: 0 = off, 1 = `sigma_m`.
    pub level: f32,
}

impl Default for Gaussian {
    fn default() -> Self {
        Self {
            sigma_m: 0.001,
            level: 1.0,
        }
    }
}

impl Gaussian {
    /// The same model at strength `level`.
    pub fn with_level(mut self, level: f32) -> Self {
        self.level = level;
        self
    }
}

impl DepthNoise for Gaussian {
    fn name(&self) -> &'static str {
        "gaussian"
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, seed: u64) {
        if off(self.level) || !input.matches(depth) {
            return;
        }
        let s = self.level * self.sigma_m;
        per_pixel(depth, seed, move |z, g| z + s * g);
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::NoiseChain;
    use super::*;

    #[test]
    fn empirical_std_matches_sigma() {
        let (w, h) = (400, 250); // 10^5 samples
        let k = camera(w, h);
        let d = plane(w, h, 1.5);
        let input = SensorInput::new(&d, &k).unwrap();
        for level in [1.0f32, 2.5] {
            let m = Gaussian::default().with_level(level);
            let out =
                NoiseChain::new(vec![super::super::DepthNoiseModel::Gaussian(m)]).apply(&input, 3);
            let (mean, std) = mean_std(&residuals(&d, &out));
            let want = 0.001 * level as f64;
            assert!(
                (std / want - 1.0).abs() < 0.02,
                "level {level}: {std} vs {want}"
            );
            assert!(mean.abs() < 4.0 * want / (1e5f64).sqrt(), "bias {mean}");
        }
    }

    #[test]
    fn holes_stay_holes() {
        let k = camera(16, 12);
        let mut d = plane(16, 12, 1.0);
        d.data[5] = 0.0;
        let input = SensorInput::new(&d, &k).unwrap();
        let mut out = d.clone();
        Gaussian::default()
            .with_level(3.0)
            .apply(&input, &mut out, 1);
        assert_eq!(out.data[5], 0.0);
        assert!(out.data.iter().enumerate().all(|(i, z)| i == 5 || *z > 0.9));
    }
}
