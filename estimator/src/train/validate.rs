//! Validation during training: the PoseReg pose (and, when asked, the full pipeline's pose) of
//! each held-out instance and its ADD, ADD-S, ADD(-S) and rotation errors against the ground
//! truth, summarised per validation point (every `val_every` steps and at each epoch's end),
//! split symmetric / non-symmetric. The full pipeline is `crate::infer`'s (validation is the
//! one place where training calls inference).
//!
//! The pose is the **mean of the N per-point PoseReg hypotheses** (rotation matrices averaged
//! element-wise as the ensemble of docs/estimator.md §6.7 does, then projected to SO(3); translation
//! t̄ = mean of p_i + Δ_i). BiCo-Net has no confidence output, so there is no
//! highest-confidence choice.
//! Errors are measured on the instance's K loss points in the centred camera frame (equivalent
//! to the camera frame). This module must never change the network or write files.

use bico_dataset::metrics::{
    adds_below_2cm, auc_ycb, median, AddsDirection, AddsIndex, YCB_AUC_MAX_M,
};
use bico_dataset::pose::{
    mat3_from_row_major, project_to_so3, rotation_error_bop, unit_quat_wxyz_to_rows, Pose,
};
use burn::tensor::Device;
use glam::{DMat3, DVec3, Vec3};

use crate::infer::{infer_instance, InferOptions, Method, NetOutputs, Variant};
use crate::net::BicoNet;
use crate::sample::Batch;
use crate::sample::{InstanceRef, InstanceSample};

use super::symmetry::symmetric_rotation_error_deg;

/// Errors of one validation instance, metres (∞ for a failed pose).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstanceErrors {
    /// ADD.
    pub add: f64,
    /// ADD-S (GT → estimate, the YCB-Video toolbox direction).
    pub adds: f64,
    /// ADD-S for symmetric objects, ADD otherwise.
    pub add_s: f64,
    /// Rotation error in degrees, against the nearest symmetric equivalent for symmetric
    /// objects (180 for a failed pose).
    pub rot_deg: f64,
    /// The object is symmetric.
    pub symmetric: bool,
    /// The object's diameter, metres.
    pub diameter: f64,
}

impl InstanceErrors {
    /// A failed pose of an object with these properties.
    pub fn failed(symmetric: bool, diameter: f64) -> Self {
        Self {
            add: f64::INFINITY,
            adds: f64::INFINITY,
            add_s: f64::INFINITY,
            rot_deg: 180.0,
            symmetric,
            diameter,
        }
    }
}

/// The accuracy figures of one estimator (PoseReg or the full pipeline) on the validation
/// instances.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Accuracy {
    /// ADD-S AUC (YCB-Video, up to 0.1 m), percent.
    pub adds_auc: f64,
    /// ADD(-S) < 0.1 d over every instance, in [0, 1].
    pub add_s_lt_01d: f64,
    /// ADD < 0.1 d over the non-symmetric instances, in [0, 1] (NaN without any).
    pub nonsym_add_lt_01d: f64,
    /// Median rotation error of the non-symmetric instances, degrees (NaN without any).
    pub nonsym_rot_med_deg: f64,
    /// Median symmetry-aware rotation error of the symmetric instances, degrees (NaN without
    /// any).
    pub sym_rot_med_deg: f64,
}

fn fraction(v: impl Iterator<Item = bool>) -> f64 {
    let (mut hit, mut n) = (0usize, 0usize);
    for b in v {
        n += 1;
        hit += b as usize;
    }
    if n == 0 {
        f64::NAN
    } else {
        hit as f64 / n as f64
    }
}

impl Accuracy {
    /// Summarises per-instance errors.
    pub fn from_errors(errors: &[InstanceErrors]) -> Self {
        let adds: Vec<f64> = errors.iter().map(|e| e.adds).collect();
        let nonsym = || errors.iter().filter(|e| !e.symmetric);
        Self {
            adds_auc: auc_ycb(&adds, YCB_AUC_MAX_M),
            add_s_lt_01d: fraction(errors.iter().map(|e| e.add_s < 0.1 * e.diameter)),
            nonsym_add_lt_01d: fraction(nonsym().map(|e| e.add < 0.1 * e.diameter)),
            nonsym_rot_med_deg: median(&nonsym().map(|e| e.rot_deg).collect::<Vec<_>>()),
            sym_rot_med_deg: median(
                &errors
                    .iter()
                    .filter(|e| e.symmetric)
                    .map(|e| e.rot_deg)
                    .collect::<Vec<_>>(),
            ),
        }
    }
}

/// One validation summary (a row of `RUN/val.csv`): at an epoch's end or every `val_every`
/// optimiser steps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ValMetrics {
    /// 0-based epoch.
    pub epoch: usize,
    /// Optimiser steps taken before this validation (over the whole run).
    pub step: usize,
    /// Instances evaluated.
    pub instances: usize,
    /// Symmetric instances among them.
    pub symmetric: usize,
    /// Instances skipped for lack of usable depth.
    pub skipped: usize,
    /// PoseReg: ADD-S AUC (YCB-Video, up to 0.1 m), percent.
    pub adds_auc: f64,
    /// PoseReg: fraction of instances with ADD-S < 2 cm, in [0, 1].
    pub adds_lt_2cm: f64,
    /// PoseReg: ADD(-S) AUC, percent: the model-selection criterion.
    pub add_s_auc: f64,
    /// PoseReg: mean ADD(-S), metres (∞ when any pose failed).
    pub add_s_mean: f64,
    /// PoseReg: mean ADD-S, metres.
    pub adds_mean: f64,
    /// PoseReg: the 0.1 d and rotation figures.
    pub pose_reg: Accuracy,
    /// The full pipeline (PoseReg ∪ BCM-S ∪ BCM-M point pairs, averaged); `None` when it was
    /// not run.
    pub full: Option<Accuracy>,
    /// Wall time of the validation, seconds.
    pub seconds: f64,
}

impl ValMetrics {
    /// Summarises per-instance errors of PoseReg (and of the full pipeline when given).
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
            step: 0,
            instances: errors.len(),
            symmetric: errors.iter().filter(|e| e.symmetric).count(),
            skipped,
            adds_auc: auc_ycb(&adds, YCB_AUC_MAX_M),
            adds_lt_2cm: adds_below_2cm(&adds),
            add_s_auc: auc_ycb(&add_s, YCB_AUC_MAX_M),
            add_s_mean: mean(&add_s),
            adds_mean: mean(&adds),
            pose_reg: Accuracy::from_errors(errors),
            full: None,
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
        r += mat3_from_row_major(&unit_quat_wxyz_to_rows([w, x, y, z]));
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

fn gt_pose(batch: &Batch, b: usize) -> Pose {
    let rows: [f64; 9] = std::array::from_fn(|i| batch.gt_rot[b * 9 + i] as f64);
    let g = &batch.gt_trans[b * 3..b * 3 + 3];
    Pose::new(
        mat3_from_row_major(&rows),
        DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64),
    )
}

/// The errors of `est` for instance `b` of `batch` (centred frame).
fn errors_of(
    est: Option<&Pose>,
    batch: &Batch,
    b: usize,
    symmetric: bool,
    diameter: f64,
) -> InstanceErrors {
    let k = batch.k_points;
    let fail = InstanceErrors::failed(symmetric, diameter);
    let gt = gt_pose(batch, b);
    let points: Vec<Vec3> = batch.loss_points[b * k * 3..(b + 1) * k * 3]
        .chunks(3)
        .map(|p| Vec3::new(p[0], p[1], p[2]))
        .collect();
    let (Some(est), Ok(index)) = (est, AddsIndex::new(&points)) else {
        return fail;
    };
    let add = index.add(est, &gt);
    let adds = index.adds(est, &gt, AddsDirection::GtToEst);
    let empty = Vec::new();
    let set = batch.symmetries.get(b).map_or(&empty, |s| s.as_ref());
    let rot = if symmetric {
        symmetric_rotation_error_deg(&est.r, &gt, set)
    } else {
        rotation_error_bop(&est.r, &gt.r).to_degrees()
    };
    let clean = |v: f64| if v.is_finite() { v } else { f64::INFINITY };
    InstanceErrors {
        add: clean(add),
        adds: clean(adds),
        add_s: clean(if symmetric { adds } else { add }),
        rot_deg: if rot.is_finite() { rot } else { 180.0 },
        symmetric,
        diameter,
    }
}

/// Instance `b` of `batch` as an inference sample in the centred frame (centroid 0).
fn sample_of(batch: &Batch, b: usize, symmetric: bool, diameter: f64) -> InstanceSample {
    let (n, m, k, hw) = (
        batch.n_points,
        batch.m_points,
        batch.k_points,
        batch.height * batch.width,
    );
    InstanceSample {
        inst: InstanceRef {
            split: "val".into(),
            scene: 0,
            im: 0,
            gt_id: b,
            obj_id: 0,
        },
        class: batch.classes[b] as usize,
        height: batch.height,
        width: batch.width,
        image: batch.image[b * 3 * hw..(b + 1) * 3 * hw].to_vec(),
        choose: batch.choose[b * n..(b + 1) * n].to_vec(),
        scene_geo: batch.scene_geo[b * n * 6..(b + 1) * n * 6].to_vec(),
        centroid: DVec3::ZERO,
        model_geo: batch.model_geo[b * m * 6..(b + 1) * m * 6].to_vec(),
        model_rgb: batch.model_rgb[b * m * 3..(b + 1) * m * 3].to_vec(),
        loss_points: batch.loss_points[b * k * 3..(b + 1) * k * 3].to_vec(),
        gt: Some(gt_pose(batch, b)),
        symmetric,
        symmetries: batch.symmetries[b].clone(),
        diameter,
        valid_points: n,
    }
}

/// Runs the network on `batch` (on an inference device) and returns each instance's errors
/// for PoseReg and, when `full` is given, for the full pipeline (its point-pair branches with
/// those options). `symmetric[b]` picks ADD-S for ADD(-S); `diameter[b]` is the object's.
pub fn evaluate_batch(
    model: &BicoNet,
    batch: &Batch,
    symmetric: &[bool],
    diameter: &[f64],
    full: Option<&InferOptions>,
    device: &Device,
) -> Result<(Vec<InstanceErrors>, Vec<InstanceErrors>), crate::sample::BatchError> {
    let out = model.forward_inputs(batch.to_inputs(device)?);
    let host = |x: burn::tensor::Tensor<3>| x.into_data().try_into_vec::<f32>().unwrap_or_default();
    let quat = host(out.pose_quat);
    let trans = host(out.pose_trans);
    let (n, m) = (batch.n_points, batch.m_points);
    let mut pr = Vec::with_capacity(batch.batch);
    let mut fl = Vec::new();
    let outs = full.map(|_| {
        (
            host(out.bcm_s_coords),
            host(out.bcm_s_normals),
            host(out.bcm_m_coords),
            host(out.bcm_m_normals),
        )
    });
    for b in 0..batch.batch {
        let sym = symmetric.get(b).copied().unwrap_or(false);
        let d = diameter.get(b).copied().unwrap_or(f64::NAN);
        let est = mean_pose_reg(&quat, &trans, &batch.scene_geo, n, b);
        pr.push(errors_of(est.as_ref(), batch, b, sym, d));
        if let (Some(opts), Some((sc, sn, mc, mn))) = (full, outs.as_ref()) {
            let no = NetOutputs {
                bcm_s_coords: sc[b * n * 3..(b + 1) * n * 3].to_vec(),
                bcm_s_normals: sn[b * n * 3..(b + 1) * n * 3].to_vec(),
                bcm_m_coords: mc[b * m * 3..(b + 1) * m * 3].to_vec(),
                bcm_m_normals: mn[b * m * 3..(b + 1) * m * 3].to_vec(),
                pose_quat: quat[b * n * 4..(b + 1) * n * 4].to_vec(),
                pose_trans: trans[b * n * 3..(b + 1) * n * 3].to_vec(),
            };
            let s = sample_of(batch, b, sym, d);
            let r = infer_instance(&s, Some(&no), &[Variant::new(Method::Full)], opts, 0.0);
            let est = r.into_iter().next().and_then(|r| r.ok()).map(|p| p.pose);
            fl.push(errors_of(est.as_ref(), batch, b, sym, d));
        }
    }
    Ok((pr, fl))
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
            rot_deg: if d < 0.01 { 2.0 } else { 90.0 },
            symmetric: false,
            diameter: 0.1,
        };
        let good = ValMetrics::from_errors(0, &[e(0.001), e(0.002)], 0, 0.0);
        let bad = ValMetrics::from_errors(1, &[e(0.001), e(f64::INFINITY)], 1, 0.0);
        assert!(good.better_than(&bad));
        assert!(!bad.better_than(&good));
        assert_eq!(good.adds_lt_2cm, 1.0);
        assert_eq!(bad.adds_lt_2cm, 0.5);
        assert!(bad.add_s_mean.is_infinite());
        assert!((good.add_s_mean - 0.0015).abs() < 1e-12);
        assert_eq!(good.pose_reg.nonsym_add_lt_01d, 1.0);
        assert_eq!(bad.pose_reg.nonsym_add_lt_01d, 0.5);
        assert_eq!(good.pose_reg.nonsym_rot_med_deg, 2.0);
        assert_eq!(bad.pose_reg.nonsym_rot_med_deg, 46.0);
        assert!(good.pose_reg.sym_rot_med_deg.is_nan());
    }
}
