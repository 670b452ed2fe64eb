//! Validation during training: the PoseReg pose of each held-out instance and its ADD, ADD-S
//! and ADD(-S) error against the ground truth, summarised per epoch.
//!
//! The pose is the **mean of the N per-point PoseReg hypotheses** (rotation matrices averaged
//! element-wise as the ensemble of estimator-spec §6.7 does, then projected to SO(3); translation
//! t̄ = mean of p_i + Δ_i). BiCo-Net has no confidence output, so there is no
//! highest-confidence choice; the point-pair branches are left to `infer` to keep this cheap.
//! Errors are measured on the instance's K loss points in the centred camera frame (equivalent
//! to the camera frame). This module must never change the network or write files.

use bico_dataset::metrics::{adds_below_2cm, auc_ycb, AddsDirection, AddsIndex, YCB_AUC_MAX_M};
use bico_dataset::pose::{mat3_from_row_major, project_to_so3, Pose};
use burn::tensor::Device;
use glam::{DMat3, DVec3, Vec3};

use crate::net::BicoNet;
use crate::train_step::Batch;

/// Errors of one validation instance, metres (∞ for a failed pose).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstanceErrors {
    /// ADD.
    pub add: f64,
    /// ADD-S (GT → estimate, the YCB-Video toolbox direction).
    pub adds: f64,
    /// ADD-S for symmetric objects, ADD otherwise.
    pub add_s: f64,
}

/// One epoch's validation summary (a row of `RUN/val.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ValMetrics {
    /// 0-based epoch.
    pub epoch: usize,
    /// Instances evaluated.
    pub instances: usize,
    /// Instances skipped for lack of usable depth.
    pub skipped: usize,
    /// ADD-S AUC (YCB-Video, up to 0.1 m), percent.
    pub adds_auc: f64,
    /// Fraction of instances with ADD-S < 2 cm, in [0, 1].
    pub adds_lt_2cm: f64,
    /// ADD(-S) AUC, percent: the model-selection criterion.
    pub add_s_auc: f64,
    /// Mean ADD(-S), metres (∞ when any pose failed).
    pub add_s_mean: f64,
    /// Mean ADD-S, metres.
    pub adds_mean: f64,
    /// Wall time of the validation, seconds.
    pub seconds: f64,
}

impl ValMetrics {
    /// Summarises per-instance errors.
    pub fn from_errors(
        epoch: usize,
        errors: &[InstanceErrors],
        skipped: usize,
        seconds: f64,
    ) -> Self {
        let adds: Vec<f64> = errors.iter().map(|e| e.adds).collect();
        let add_s: Vec<f64> = errors.iter().map(|e| e.add_s).collect();
        let mean = |v: &[f64]| {
            if v.is_empty() {
                f64::INFINITY
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        Self {
            epoch,
            instances: errors.len(),
            skipped,
            adds_auc: auc_ycb(&adds, YCB_AUC_MAX_M),
            adds_lt_2cm: adds_below_2cm(&adds),
            add_s_auc: auc_ycb(&add_s, YCB_AUC_MAX_M),
            add_s_mean: mean(&add_s),
            adds_mean: mean(&adds),
            seconds,
        }
    }

    /// True when `self` is a better validation result than `other`: higher ADD(-S) AUC, ties
    /// broken by the lower mean ADD(-S).
    pub fn better_than(&self, other: &ValMetrics) -> bool {
        if self.add_s_auc != other.add_s_auc {
            return self.add_s_auc > other.add_s_auc;
        }
        self.add_s_mean < other.add_s_mean
    }
}

/// The mean PoseReg pose of instance `b` (rotation formula of `loss::quat_to_matrix`, in f64) of a forward pass, in the centred frame:
/// `quat` [B·N·4] (w, x, y, z), `trans` [B·N·3] offsets Δ_i, `scene` [B·N·6] centred points.
/// `None` when the mean rotation is degenerate or non-finite.
pub fn mean_pose_reg(
    quat: &[f32],
    trans: &[f32],
    scene: &[f32],
    n: usize,
    b: usize,
) -> Option<Pose> {
    let mut r = DMat3::ZERO;
    let mut t = DVec3::ZERO;
    for i in 0..n {
        let q = &quat[(b * n + i) * 4..(b * n + i) * 4 + 4];
        let [w, x, y, z] = [q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64];
        let rows = [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ];
        r += mat3_from_row_major(&rows);
        let d = &trans[(b * n + i) * 3..(b * n + i) * 3 + 3];
        let p = &scene[(b * n + i) * 6..(b * n + i) * 6 + 3];
        t += DVec3::new(
            (p[0] + d[0]) as f64,
            (p[1] + d[1]) as f64,
            (p[2] + d[2]) as f64,
        );
    }
    let r = project_to_so3(&(r * (1.0 / n.max(1) as f64))).ok()?;
    let pose = Pose::new(r, t / n.max(1) as f64);
    pose.is_finite().then_some(pose)
}

/// Runs the network on `batch` (on an inference device) and returns each instance's errors.
/// `symmetric[b]` picks ADD-S for ADD(-S).
pub fn evaluate_batch(
    model: &BicoNet,
    batch: &Batch,
    symmetric: &[bool],
    device: &Device,
) -> Result<Vec<InstanceErrors>, crate::train_step::BatchError> {
    let t = batch.to_tensors(device)?;
    let out = model.forward_classes(
        t.image,
        t.choose,
        t.scene_geo,
        t.model_geo,
        t.model_rgb,
        t.classes,
    );
    let host = |x: burn::tensor::Tensor<3>| x.into_data().try_into_vec::<f32>().unwrap_or_default();
    let quat = host(out.pose_quat);
    let trans = host(out.pose_trans);
    let (n, k) = (batch.n_points, batch.k_points);
    let mut errors = Vec::with_capacity(batch.batch);
    for b in 0..batch.batch {
        let fail = InstanceErrors {
            add: f64::INFINITY,
            adds: f64::INFINITY,
            add_s: f64::INFINITY,
        };
        let rows: [f64; 9] = std::array::from_fn(|i| batch.gt_rot[b * 9 + i] as f64);
        let g = &batch.gt_trans[b * 3..b * 3 + 3];
        let gt = Pose::new(
            mat3_from_row_major(&rows),
            DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64),
        );
        let points: Vec<Vec3> = batch.loss_points[b * k * 3..(b + 1) * k * 3]
            .chunks(3)
            .map(|p| Vec3::new(p[0], p[1], p[2]))
            .collect();
        let (Some(est), Ok(index)) = (
            mean_pose_reg(&quat, &trans, &batch.scene_geo, n, b),
            AddsIndex::new(&points),
        ) else {
            errors.push(fail);
            continue;
        };
        let add = index.add(&est, &gt);
        let adds = index.adds(&est, &gt, AddsDirection::GtToEst);
        let sym = symmetric.get(b).copied().unwrap_or(false);
        let clean = |v: f64| if v.is_finite() { v } else { f64::INFINITY };
        errors.push(InstanceErrors {
            add: clean(add),
            adds: clean(adds),
            add_s: clean(if sym { adds } else { add }),
        });
    }
    Ok(errors)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_hypotheses_give_their_pose() {
        // Two points, both predicting the rotation of quaternion (cos 30°, 0, 0, sin 30°).
        let (c, s) = (30f32.to_radians().cos(), 30f32.to_radians().sin());
        let quat = [c, 0.0, 0.0, s, c, 0.0, 0.0, s];
        let scene = [0.1, 0.0, 0.0, 0.0, 0.0, 1.0, -0.1, 0.0, 0.0, 0.0, 0.0, 1.0];
        let trans = [-0.1, 0.2, 0.3, 0.1, 0.2, 0.3];
        let p = mean_pose_reg(&quat, &trans, &scene, 2, 0).unwrap();
        assert!((p.t - DVec3::new(0.0, 0.2, 0.3)).length() < 1e-6);
        let want = DMat3::from_rotation_z(60f64.to_radians());
        assert!((p.r - want).abs().to_cols_array().iter().all(|v| *v < 1e-6));
    }

    #[test]
    fn summary_and_ordering() {
        let e = |d: f64| InstanceErrors {
            add: d,
            adds: d,
            add_s: d,
        };
        let good = ValMetrics::from_errors(0, &[e(0.001), e(0.002)], 0, 0.0);
        let bad = ValMetrics::from_errors(1, &[e(0.001), e(f64::INFINITY)], 1, 0.0);
        assert!(good.better_than(&bad));
        assert!(!bad.better_than(&good));
        assert_eq!(good.adds_lt_2cm, 1.0);
        assert_eq!(bad.adds_lt_2cm, 0.5);
        assert!(bad.add_s_mean.is_infinite());
        assert!((good.add_s_mean - 0.0015).abs() < 1e-12);
    }
}
