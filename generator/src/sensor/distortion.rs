//! A smooth, low-frequency multiplicative distortion field: the systematic (spatially
//! correlated, depth-proportional) error of real depth cameras — lens and projector
//! calibration residue, ToF multi-path, the "wavy" bias of Redwood's 80×80 distortion grid
//! (spec (d) 4 step 3) — that BiCo-Net's robustness targets (issue 4 item 4). bico's own
//! parametric form, no literature constants: z' = z·(1 + a·F(u, v)) with
//! F = √(2/K)·Σ_k cos(2π(α_k·u/W + β_k·v/H) + φ_k), K cosines with random frequencies
//! α_k, β_k uniform in [−c, c] cycles per image and random phases, so F has unit RMS on
//! average and a ≈ the RMS relative bias. The field is a pure function of its seed: with
//! `field_seed` set it is the same for every frame (one "sensor"), otherwise it follows the
//! frame seed. It never creates readings; a reading pushed to ≤ 0 is dropped.

use super::{mix_seed, off, sanitize, where_valid, DepthNoise, Normals, SensorInput};
use bico_dataset::DepthMap;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Low-frequency depth-proportional bias field.
///
/// `level` scales the amplitude: the effective amplitude is `level · amplitude_rel`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LowFrequencyDistortion {
    /// RMS relative bias at level 1 (dimensionless). Default 0.005 (0.5 %).
    pub amplitude_rel: f32,
    /// Number of cosine components K. Default 4.
    pub components: u32,
    /// Largest frequency, cycles per image width/height. Default 1.5.
    pub max_cycles: f32,
    /// Seed of the field; `None` derives it from the frame seed. Default `None`.
    pub field_seed: Option<u64>,
    /// Strength knob: 0 = off, 1 = `amplitude_rel`.
    pub level: f32,
}

impl Default for LowFrequencyDistortion {
    fn default() -> Self {
        Self {
            amplitude_rel: 0.005,
            components: 4,
            max_cycles: 1.5,
            field_seed: None,
            level: 1.0,
        }
    }
}

impl LowFrequencyDistortion {
    /// The same model at strength `level`.
    pub fn with_level(mut self, level: f32) -> Self {
        self.level = level;
        self
    }

    /// The unit-RMS field F (dimensionless), `width × height` row-major, for the frame seed
    /// `seed` (ignored when `field_seed` is set).
    pub fn field(&self, width: u32, height: u32, seed: u64) -> Vec<f32> {
        let t = FieldTables::new(self, width, height, seed);
        let w = width as usize;
        let mut out = vec![0.0f32; w * height as usize];
        out.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(v, row)| t.row(v, row));
        out
    }
}

/// cos(A + B) = cos A cos B − sin A sin B with A along u, B along v: per-axis tables, so a
/// field row costs 2K multiply-adds per pixel and no trigonometry.
struct FieldTables {
    k: usize,
    w: usize,
    h: usize,
    cu: Vec<f32>,
    su: Vec<f32>,
    cv: Vec<f32>,
    sv: Vec<f32>,
}

impl FieldTables {
    fn new(m: &LowFrequencyDistortion, width: u32, height: u32, seed: u64) -> Self {
        let (w, h) = (width as usize, height as usize);
        let k = m.components.max(1) as usize;
        let mut n = Normals::from_seed(mix_seed(m.field_seed.unwrap_or(seed), 0xD157));
        let c = m.max_cycles.max(0.0) as f64;
        let scale = (2.0 / k as f64).sqrt();
        // f32 tables: the field's amplitude is a few per mille of z, f32 is ample.
        let mut t = Self {
            k,
            w,
            h,
            cu: vec![0.0; k * w],
            su: vec![0.0; k * w],
            cv: vec![0.0; k * h],
            sv: vec![0.0; k * h],
        };
        for j in 0..k {
            let a = (2.0 * n.uniform() - 1.0) * c;
            let b = (2.0 * n.uniform() - 1.0) * c;
            let phi = n.uniform() * TAU;
            for u in 0..w {
                let x = TAU * a * u as f64 / w as f64 + phi;
                t.cu[j * w + u] = (scale * x.cos()) as f32;
                t.su[j * w + u] = (scale * x.sin()) as f32;
            }
            for v in 0..h {
                let y = TAU * b * v as f64 / h as f64;
                t.cv[j * h + v] = y.cos() as f32;
                t.sv[j * h + v] = y.sin() as f32;
            }
        }
        t
    }

    /// Field row `v` into `out` (`w` values).
    #[inline(always)]
    fn row(&self, v: usize, out: &mut [f32]) {
        out.fill(0.0);
        for j in 0..self.k {
            let (cv, sv) = (self.cv[j * self.h + v], self.sv[j * self.h + v]);
            let cu = &self.cu[j * self.w..][..self.w];
            let su = &self.su[j * self.w..][..self.w];
            for ((o, c), s) in out.iter_mut().zip(cu).zip(su) {
                *o += c * cv - s * sv;
            }
        }
    }
}

impl DepthNoise for LowFrequencyDistortion {
    fn name(&self) -> &'static str {
        "low_frequency_distortion"
    }
    fn apply(&self, input: &SensorInput<'_>, depth: &mut DepthMap, seed: u64) {
        if off(self.level) || !input.matches(depth) {
            return;
        }
        let t = FieldTables::new(self, depth.width, depth.height, seed);
        let a = self.level * self.amplitude_rel;
        let w = depth.width as usize;
        depth
            .data
            .par_chunks_mut(w.max(1))
            .enumerate()
            .for_each_init(
                || vec![0.0f32; w],
                |f, (v, row)| {
                    let amp = a; // a register, not a load per pixel
                    super::simd::widest(
                        #[inline(always)]
                        || {
                            t.row(v, f);
                            for (z, fv) in row.iter_mut().zip(f.iter()) {
                                *z = where_valid(*z, sanitize(*z * (1.0 + amp * fv)));
                            }
                        },
                    )
                },
            );
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;

    #[test]
    fn field_is_smooth_seeded_and_scaled() {
        let (w, h) = (64, 48);
        let m = LowFrequencyDistortion::default();
        let f = m.field(w, h, 1);
        assert_eq!(f, m.field(w, h, 1));
        assert_ne!(f, m.field(w, h, 2));
        // Smooth: neighbouring pixels differ by at most 2π·c·√(2K)/W.
        let bound = (TAU * 1.5 * (8.0f64).sqrt() / 64.0) as f32 + 1e-6;
        for v in 0..h as usize {
            for u in 1..w as usize {
                assert!((f[v * 64 + u] - f[v * 64 + u - 1]).abs() <= bound);
            }
        }
        // A fixed field seed makes it independent of the frame seed.
        let fixed = LowFrequencyDistortion {
            field_seed: Some(5),
            ..Default::default()
        };
        assert_eq!(fixed.field(w, h, 1), fixed.field(w, h, 2));
        // Unit RMS on average over many fields.
        let mut ms = 0.0;
        for s in 0..200 {
            ms += m.field(w, h, s).iter().map(|x| (x * x) as f64).sum::<f64>() / (w * h) as f64;
        }
        let rms = (ms / 200.0).sqrt();
        assert!((rms - 1.0).abs() < 0.1, "{rms}");

        // The depth is z·(1 + a·F) exactly where defined.
        let k = camera(w, h);
        let d = plane(w, h, 2.0);
        let input = SensorInput::new(&d, &k).unwrap();
        let mut out = d.clone();
        m.clone().with_level(2.0).apply(&input, &mut out, 1);
        for (o, fv) in out.data.iter().zip(&f) {
            assert!((o - 2.0 * (1.0 + 0.01 * fv)).abs() < 1e-6);
        }
    }
}
