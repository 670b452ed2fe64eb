//! Dropout at depth discontinuities (spec (d) 8, with the BlenderProc rule of (d) 5 step 3): a
//! reading is removed where the 3×3 neighbourhood's max − min exceeds a threshold. Judged on
//! the current depth (the output of earlier models in a chain), valid readings only: a surface
//! next to "no reading" is not an edge by itself. It only ever removes readings.

use super::{drop_discontinuities, off, DepthNoise, SensorInput};
use bico_dataset::DepthMap;
use serde::{Deserialize, Serialize};

/// Holes along depth discontinuities.
///
/// `level` divides the threshold: the effective threshold is `threshold_m / level` (level 2
/// drops edges half as high; level 0 drops nothing).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EdgeDropout {
    /// 3×3 max − min above which the centre reading is dropped, metres, at level 1. Default
    /// 0.8 (BlenderProc's `add_kinect_azure_noise`; there is no canonical constant, and Kinect-
    /// like edge holes at object silhouettes on a table need 0.02–0.05).
    pub threshold_m: f32,
    /// Strength knob: 0 = off, 1 = `threshold_m`.
    pub level: f32,
}

impl Default for EdgeDropout {
    fn default() -> Self {
        Self {
            threshold_m: 0.8,
            level: 1.0,
        }
    }
}

impl EdgeDropout {
    /// The same model at strength `level`.
    pub fn with_level(mut self, level: f32) -> Self {
        self.level = level;
        self
    }
}

impl DepthNoise for EdgeDropout {
    fn name(&self) -> &'static str {
        "edge_dropout"
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, _seed: u64) {
        if off(self.level) || !input.matches(depth) {
            return;
        }
        drop_discontinuities(depth, self.threshold_m / self.level);
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        /// A vertical step from z_near to z_far at column `col`: holes exactly in the two
        /// columns either side of the step when the step exceeds the threshold, none otherwise.
        #[test]
        fn holes_exactly_at_the_step(
            col in 2u32..60,
            z_near in 0.3f32..2.0,
            jump in 0.01f32..2.0,
            level in 0.5f32..3.0,
        ) {
            let (w, h) = (64, 48);
            let k = camera(w, h);
            let mut d = plane(w, h, z_near);
            for v in 0..h {
                for u in col..w {
                    d.set(u, v, z_near + jump);
                }
            }
            let input = SensorInput::new(&d, &k).unwrap();
            let mut out = d.clone();
            let m = EdgeDropout::default().with_level(level);
            m.apply(&input, &mut out, 0);
            let thr = 0.8 / level;
            let edge = jump > thr * 1.001;
            let clear = jump < thr * 0.999;
            for v in 0..h {
                for u in 0..w {
                    let at_step = u == col - 1 || u == col;
                    let o = out.get(u, v);
                    if !at_step || clear {
                        prop_assert_eq!(o, d.get(u, v));
                    } else if edge {
                        prop_assert_eq!(o, 0.0);
                    }
                }
            }
        }
    }
}
