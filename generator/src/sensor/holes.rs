//! Random holes (spec (d) 8, parametric, no canonical constants): disc-shaped patches of "no
//! reading" at random centres, standing in for specular spots, IR interference and other
//! dropouts not explained by geometry. Every pixel is a centre independently with the same
//! probability (a Bernoulli process in row-major order), sampled by drawing the geometric gaps
//! between centres from one seeded stream: a few hundred draws per frame instead of one per
//! pixel. The pattern is fixed by the seed alone. It only ever removes readings.

use super::{off, DepthNoise, Normals, SensorInput};
use bico_dataset::DepthMap;
use serde::{Deserialize, Serialize};

/// Random disc holes.
///
/// `level` scales the centre density: the probability that a pixel is a hole centre is
/// `level · centre_probability` (capped at 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomHoles {
    /// Probability per pixel of a hole centre at level 1. Default 0.0005 (about 150 holes in a
    /// 640×480 frame).
    pub centre_probability: f64,
    /// Hole radius, pixels: pixels with (du² + dv²) ≤ r² around a centre are dropped. Default 2
    /// (13-pixel discs, about 0.6 % of the frame at level 1).
    pub radius_px: f32,
    /// Strength knob: 0 = off, 1 = `centre_probability`.
    pub level: f32,
}

impl Default for RandomHoles {
    fn default() -> Self {
        Self {
            centre_probability: 0.0005,
            radius_px: 2.0,
            level: 1.0,
        }
    }
}

impl RandomHoles {
    /// The same model at strength `level`.
    pub fn with_level(mut self, level: f32) -> Self {
        self.level = level;
        self
    }

    /// Hole centres `(u, v)` for an image of `width × height` under `seed`, row-major. Each
    /// pixel is a centre with probability `p = level · centre_probability` independently of
    /// the others: the gap before the next centre is Geometric(p), `⌊ln U / ln(1 − p)⌋`.
    pub fn centres(&self, width: u32, height: u32, seed: u64) -> Vec<(u32, u32)> {
        let p = (self.centre_probability * self.level as f64).clamp(0.0, 1.0);
        let mut out = Vec::new();
        if off(self.level) || p.is_nan() || p <= 0.0 || width == 0 {
            return out;
        }
        let total = width as u64 * height as u64;
        let ln_q = (-p).ln_1p(); // ln(1 − p) < 0; −∞ for p = 1 (every gap 0)
        let mut n = Normals::from_seed(seed);
        let mut i = 0u64;
        loop {
            // 1 − U is in (0, 1], so its log is finite and ≤ 0.
            let gap = (1.0 - n.uniform()).ln() / ln_q;
            // NaN (only from 0/−∞ at p = 1) and negative zero give 0; huge gaps saturate.
            let gap = if gap > 0.0 { gap as u64 } else { 0 };
            i = i.saturating_add(gap);
            if i >= total {
                return out;
            }
            out.push(((i % width as u64) as u32, (i / width as u64) as u32));
            i += 1;
        }
    }
}

impl DepthNoise for RandomHoles {
    fn name(&self) -> &'static str {
        "random_holes"
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, seed: u64) {
        if off(self.level) || !input.matches(depth) {
            return;
        }
        let (w, h) = (depth.width as i64, depth.height as i64);
        let r = self.radius_px.max(0.0);
        let ri = r.floor() as i64;
        let r2 = r * r;
        for (cu, cv) in self.centres(depth.width, depth.height, seed) {
            for dv in -ri..=ri {
                for du in -ri..=ri {
                    let (u, v) = (cu as i64 + du, cv as i64 + dv);
                    if u >= 0 && v >= 0 && u < w && v < h && ((du * du + dv * dv) as f32) <= r2 {
                        depth.data[(v * w + u) as usize] = 0.0;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;

    #[test]
    fn holes_are_discs_around_the_centres_and_density_scales() {
        let (w, h) = (200, 150);
        let k = camera(w, h);
        let d = plane(w, h, 1.0);
        let input = SensorInput::new(&d, &k).unwrap();
        let m = RandomHoles::default().with_level(4.0);
        let centres = m.centres(w, h, 77);
        let expect = 0.002 * (w * h) as f64;
        assert!(
            (centres.len() as f64 - expect).abs() < 4.0 * expect.sqrt(),
            "{} centres, expected about {expect}",
            centres.len()
        );
        let mut out = d.clone();
        m.apply(&input, &mut out, 77);
        for v in 0..h {
            for u in 0..w {
                let near = centres.iter().any(|(cu, cv)| {
                    let (du, dv) = (u as i64 - *cu as i64, v as i64 - *cv as i64);
                    du * du + dv * dv <= 4
                });
                assert_eq!(out.get(u, v) == 0.0, near, "({u}, {v})");
            }
        }
        assert_ne!(m.centres(w, h, 78), centres);
    }
}
