//! Projector shadow of a structured-light sensor (spec (d) 8): pixels the camera sees but the
//! projector, offset by a baseline b along the camera's x axis, cannot light, get no reading.
//!
//! The projector is modelled as a second pinhole with the camera's intrinsics and orientation,
//! centred at (b, 0, 0) in the camera frame. A camera pixel (u, v) with clean depth z maps to
//! the projector pixel u_p = u − f_x·b/z on the same row v (a pure x-baseline keeps rows), so
//! the z-test in the projector's view is a per-row scan: with b > 0 a point is lit only if no
//! point to its right in the camera image reaches a projector column u_p' ≤ u_p (such a point is
//! nearer along the same projector ray). Scanning right to left and keeping the running minimum
//! of u_p marks the shadows; for b < 0 the scan runs the other way. The shadow is cast from the
//! **clean** depth (it is geometry, independent of earlier noise) and applied to the current
//! depth. Shadow width behind an occluding edge: f_x·b·(1/z_near − 1/z_far) pixels, on the
//! side of the object away from the projector (left for b > 0, as on a Kinect v1).

use super::{off, valid, DepthNoise, SensorInput};
use bico_dataset::DepthMap;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Structured-light projector shadows.
///
/// `level` scales the baseline: the effective baseline is `level · baseline_m` (shadow widths
/// scale with it; level 0 casts none).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProjectorShadow {
    /// Projector position along the camera's +x axis, metres (negative: to the left). Default
    /// 0.075 (Kinect v1, as in simkinect).
    pub baseline_m: f64,
    /// Also drop pixels whose projector column falls outside the image (projector field of view
    /// equal to the camera's). Default false.
    pub clip_to_projector_view: bool,
    /// Strength knob: 0 = off, 1 = `baseline_m`.
    pub level: f32,
}

impl Default for ProjectorShadow {
    fn default() -> Self {
        Self {
            baseline_m: 0.075,
            clip_to_projector_view: false,
            level: 1.0,
        }
    }
}

impl ProjectorShadow {
    /// The same model at strength `level`.
    pub fn with_level(mut self, level: f32) -> Self {
        self.level = level;
        self
    }

    /// The shadow mask (true = the projector cannot light the pixel) of `input`'s clean depth.
    /// Pixels without a clean reading are never shadowed.
    pub fn mask(&self, input: &SensorInput<'_>) -> Vec<bool> {
        let d = input.clean_depth();
        let w = d.width as usize;
        let mut mask = vec![false; d.data.len()];
        if let Some(fb) = self.fx_baseline(input) {
            mask.par_chunks_mut(w.max(1))
                .zip(d.data.par_chunks(w.max(1)))
                .for_each_init(
                    || vec![0.0f64; w],
                    |cols, (out, row)| self.scan_row(row, fb, cols, |u| out[u] = true),
                );
        }
        mask
    }

    /// `f_x · b` in metre-pixels, `None` when no shadow is cast.
    fn fx_baseline(&self, input: &SensorInput<'_>) -> Option<f64> {
        let b = self.baseline_m * self.level as f64;
        if off(self.level) || b == 0.0 || !b.is_finite() {
            return None;
        }
        Some(input.camera().fx * b)
    }

    /// Calls `shadow(u)` for every shadowed column of one clean-depth row (`fb = f_x·b`),
    /// with `cols` as scratch (the row's length).
    #[inline]
    fn scan_row(&self, row: &[f32], fb: f64, cols: &mut [f64], mut shadow: impl FnMut(usize)) {
        const EPS_PX: f64 = 1e-6;
        let w = row.len();
        // The projector column of every pixel first, in a loop that vectorises (the scan below
        // is serial); pixels without a reading get a value the scan never reads.
        super::simd::widest(
            #[inline(always)]
            || {
                for (u, (c, z)) in cols.iter_mut().zip(row).enumerate() {
                    *c = (u as i32) as f64 - fb / *z as f64;
                }
            },
        );
        // Work in a mirrored column index for b < 0 so one scan serves both signs.
        let mut best = f64::INFINITY;
        for step in 0..w {
            let u = if fb > 0.0 { w - 1 - step } else { step };
            let z = row[u];
            if !valid(z) {
                continue;
            }
            // Projector column, mirrored for b < 0 so "occluded" is always "greater".
            let up = cols[u];
            let key = if fb > 0.0 { up } else { -up };
            if key > best + EPS_PX
                || (self.clip_to_projector_view && (up < -0.5 || up > w as f64 - 0.5))
            {
                shadow(u);
            }
            if key <= best + EPS_PX {
                best = best.min(key);
            }
        }
    }
}

impl DepthNoise for ProjectorShadow {
    fn name(&self) -> &'static str {
        "projector_shadow"
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, _seed: u64) {
        if off(self.level) || !input.matches(depth) {
            return;
        }
        let Some(fb) = self.fx_baseline(input) else {
            return;
        };
        let w = depth.width as usize;
        depth
            .data
            .par_chunks_mut(w.max(1))
            .zip(input.clean_depth().data.par_chunks(w.max(1)))
            .for_each_init(
                || vec![0.0f64; w],
                |cols, (out, row)| self.scan_row(row, fb, cols, |u| out[u] = 0.0),
            );
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;
    use proptest::prelude::*;

    /// A box at z_box in front of a wall at z_wall: the shadow is a band of
    /// f_x·b·(1/z_box − 1/z_wall) pixels on the wall, left of the box for b > 0, right of it
    /// for b < 0; nothing else is shadowed.
    fn check(
        col0: u32,
        col1: u32,
        z_box: f32,
        z_wall: f32,
        baseline: f64,
    ) -> Result<(), TestCaseError> {
        let (w, h) = (64, 48);
        let k = camera(w, h);
        let mut d = plane(w, h, z_wall);
        for v in 10..30 {
            for u in col0..col1 {
                d.set(u, v, z_box);
            }
        }
        let input = SensorInput::new(&d, &k).unwrap();
        let m = ProjectorShadow {
            baseline_m: baseline,
            ..Default::default()
        };
        let mut out = d.clone();
        m.apply(&input, &mut out, 0);
        let width = k.fx * baseline.abs() * (1.0 / z_box as f64 - 1.0 / z_wall as f64);
        for v in 0..h {
            for u in 0..w {
                let in_box = (col0..col1).contains(&u) && (10..30).contains(&v);
                let o = out.get(u, v);
                if in_box || !(10..30).contains(&v) {
                    prop_assert_eq!(o, d.get(u, v), "({}, {}) not in a shadow row", u, v);
                    continue;
                }
                // Distance in pixels from the box edge on the side away from the projector.
                let dist = if baseline > 0.0 {
                    col0 as f64 - u as f64
                } else {
                    u as f64 - (col1 as f64 - 1.0)
                };
                let expect = dist > 0.0 && dist <= width;
                if (dist - width).abs() > 1e-3 {
                    prop_assert_eq!(
                        o == 0.0,
                        expect,
                        "({}, {}) dist {} width {}",
                        u,
                        v,
                        dist,
                        width
                    );
                }
            }
        }
        Ok(())
    }

    #[test]
    fn shadow_on_the_left_of_a_box_for_projector_on_the_right() {
        // fx = 60, b = 0.075, box at 0.5 m, wall 1.6 m: 6.19 px of shadow left of the box.
        check(30, 40, 0.5, 1.6, 0.075).unwrap();
        let k = camera(64, 48);
        let mut d = plane(64, 48, 1.6);
        for v in 10..30 {
            for u in 30..40 {
                d.set(u, v, 0.5);
            }
        }
        let input = SensorInput::new(&d, &k).unwrap();
        let mask = ProjectorShadow::default().mask(&input);
        let row: Vec<bool> = (0..64).map(|u| mask[20 * 64 + u]).collect();
        assert!(row[24..30].iter().all(|s| *s), "{row:?}");
        assert!(!row[23] && row[30..].iter().all(|s| !*s));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn shadow_width_and_side(
            col0 in 16u32..40,
            len in 2u32..12,
            z_box in 0.3f32..1.0,
            gap in 0.1f32..2.0,
            right in any::<bool>(),
        ) {
            let b = if right { 0.075 } else { -0.075 };
            check(col0, col0 + len, z_box, z_box + gap, b)?;
        }
    }

    #[test]
    fn slanted_plane_casts_no_shadow() {
        let k = camera(64, 48);
        let mut d = plane(64, 48, 0.0);
        for v in 0..48 {
            for u in 0..64 {
                d.set(u, v, 0.6 + 0.02 * u as f32);
            }
        }
        let input = SensorInput::new(&d, &k).unwrap();
        assert!(ProjectorShadow::default().mask(&input).iter().all(|s| !s));
        let clip = ProjectorShadow {
            clip_to_projector_view: true,
            ..Default::default()
        };
        // fx·b/z ≈ 7.5 px at 0.6 m: the leftmost columns are outside the projector's view.
        assert!(clip.mask(&input)[0]);
        assert!(!clip.mask(&input)[63]);
    }
}
