//! Test helpers of the sensor models: a test camera, constant planes, camera-facing normals
//! and residual statistics.

use bico_dataset::{DepthMap, Intrinsics};
use glam::Vec3;

use super::valid;

/// 64×48 camera, fx = fy = 60 (about 56° horizontal FoV).
pub fn camera(w: u32, h: u32) -> Intrinsics {
    Intrinsics::new(
        60.0 * w as f64 / 64.0,
        60.0 * w as f64 / 64.0,
        (w as f64 - 1.0) / 2.0,
        (h as f64 - 1.0) / 2.0,
        w,
        h,
    )
    .unwrap()
}

/// A constant-depth fronto-parallel plane.
pub fn plane(w: u32, h: u32, z: f32) -> DepthMap {
    DepthMap {
        width: w,
        height: h,
        data: vec![z; (w * h) as usize],
    }
}

/// Normals facing the camera (−z) everywhere.
pub fn facing(w: u32, h: u32) -> Vec<Vec3> {
    vec![Vec3::new(0.0, 0.0, -1.0); (w * h) as usize]
}

/// Mean and (population) standard deviation of `xs`.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, v.sqrt())
}

/// Residuals `noisy − clean` (f64) over pixels valid in both.
pub fn residuals(clean: &DepthMap, noisy: &DepthMap) -> Vec<f64> {
    clean
        .data
        .iter()
        .zip(&noisy.data)
        .filter(|(c, n)| valid(**c) && valid(**n))
        .map(|(c, n)| *n as f64 - *c as f64)
        .collect()
}
