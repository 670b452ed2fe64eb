//! One optimisation step of BiCo-Net: host batch → tensors → forward → §4 loss → backward →
//! Adam (estimator-spec §5), with gradient accumulation over micro-batches.
//!
//! A [`Batch`] is plain host data (f32 / i64 vectors with their sizes) so that data loading stays
//! free of burn. This module must never choose the learning-rate schedule, shuffle data or
//! write files: the trainer does.

use std::sync::Arc;

use bico_dataset::pose::Pose;
use burn::optim::{AdamConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Int, Tensor, TensorData};
use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};

use crate::loss::{bico_loss, LossTargets, LossTensors, LossTerms};
use crate::net::{BicoNet, BicoOutput};

/// The learning rate of the reference training (Adam, epochs 0–9).
pub const BASE_LR: f64 = 1e-4;

/// A batch of B instances in host memory. Every vector is row-major with the stated shape;
/// lengths in metres, all points centred as in estimator-spec §2.5.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Instances B.
    pub batch: usize,
    /// Crop height (multiple of 8).
    pub height: usize,
    /// Crop width (multiple of 8).
    pub width: usize,
    /// Scene points N.
    pub n_points: usize,
    /// Model points M.
    pub m_points: usize,
    /// Loss model points K.
    pub k_points: usize,
    /// Normalised crop, [B, 3, H, W].
    pub image: Vec<f32>,
    /// Pixel index of each scene point into the crop (row-major, < H·W), [B, N].
    pub choose: Vec<i64>,
    /// Centred scene xyz + normal, [B, N, 6].
    pub scene_geo: Vec<f32>,
    /// CAD xyz + normal (model frame), [B, M, 6].
    pub model_geo: Vec<f32>,
    /// CAD RGB in [0, 1], [B, M, 3].
    pub model_rgb: Vec<f32>,
    /// Loss model points x_k (model frame), [B, K, 3].
    pub loss_points: Vec<f32>,
    /// GT rotation R* row-major, [B, 3, 3].
    pub gt_rot: Vec<f32>,
    /// GT translation t* in the centred frame, [B, 3].
    pub gt_trans: Vec<f32>,
    /// Class index per instance (0-based, < n_classes), [B].
    pub classes: Vec<i64>,
    /// Per instance: ADD-S pose loss and mean-predicted-pose correspondence targets (set it for
    /// symmetric objects from epoch 1 on), [B].
    pub adds: Vec<bool>,
    /// Per instance: the model-frame symmetry set of its object, identity first
    /// ([`crate::train::symmetry::training_set`]); empty for an object without symmetries.
    /// Used by [`SymRule::Nearest`]. [B].
    pub symmetries: Vec<Arc<Vec<Pose>>>,
}

/// How symmetric objects are supervised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SymRule {
    /// The paper's rule: plain ADD and GT targets in the first epoch, then the ADD-S pose loss
    /// and the detached mean predicted pose (not projected) as the correspondence reference.
    Mean,
    /// Every branch against the ground-truth-equivalent pose nearest its current prediction,
    /// from the object's symmetry set, from the first step on
    /// ([`crate::train::symmetry`]). Objects flagged symmetric without a symmetry set fall
    /// back to the paper's rule.
    #[default]
    Nearest,
}

impl SymRule {
    /// The names accepted by [`std::str::FromStr`].
    pub const NAMES: [&'static str; 2] = ["mean", "nearest"];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            SymRule::Mean => "mean",
            SymRule::Nearest => "nearest",
        }
    }
}

impl std::str::FromStr for SymRule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "mean" | "paper" => Ok(SymRule::Mean),
            "nearest" => Ok(SymRule::Nearest),
            other => Err(format!(
                "unknown symmetric rule `{other}` (expected mean or nearest)"
            )),
        }
    }
}

/// A malformed batch: a vector whose length does not match the stated sizes.
#[derive(Debug, thiserror::Error)]
#[error("batch field {field}: {found} values, expected {expected}")]
pub struct BatchError {
    /// The field name.
    pub field: &'static str,
    /// Its length.
    pub found: usize,
    /// The length the sizes imply.
    pub expected: usize,
}

/// The batch converted to tensors on one device.
#[derive(Debug, Clone)]
pub struct BatchTensors {
    /// [B, 3, H, W].
    pub image: Tensor<4>,
    /// [B, N].
    pub choose: Tensor<2, Int>,
    /// [B, N, 6].
    pub scene_geo: Tensor<3>,
    /// [B, M, 6].
    pub model_geo: Tensor<3>,
    /// [B, M, 3].
    pub model_rgb: Tensor<3>,
    /// [B].
    pub classes: Tensor<1, Int>,
    /// Loss targets (reference pose = GT).
    pub targets: LossTargets,
}

impl Batch {
    /// Checks every vector length against the sizes.
    pub fn validate(&self) -> Result<(), BatchError> {
        let (b, n, m, k) = (self.batch, self.n_points, self.m_points, self.k_points);
        let checks: [(&'static str, usize, usize); 12] = [
            ("image", self.image.len(), b * 3 * self.height * self.width),
            ("choose", self.choose.len(), b * n),
            ("scene_geo", self.scene_geo.len(), b * n * 6),
            ("model_geo", self.model_geo.len(), b * m * 6),
            ("model_rgb", self.model_rgb.len(), b * m * 3),
            ("loss_points", self.loss_points.len(), b * k * 3),
            ("gt_rot", self.gt_rot.len(), b * 9),
            ("gt_trans", self.gt_trans.len(), b * 3),
            ("classes", self.classes.len(), b),
            ("adds", self.adds.len(), b),
            ("symmetries", self.symmetries.len(), b),
            ("batch", b.min(1), 1),
        ];
        for (field, found, expected) in checks {
            if found != expected {
                return Err(BatchError {
                    field,
                    found,
                    expected,
                });
            }
        }
        let hw = (self.height * self.width) as i64;
        if let Some(&bad) = self.choose.iter().find(|&&c| c < 0 || c >= hw) {
            return Err(BatchError {
                field: "choose",
                found: bad.max(0) as usize,
                expected: hw as usize,
            });
        }
        Ok(())
    }

    /// Uploads the batch to `device` (validating it first).
    pub fn to_tensors(&self, device: &Device) -> Result<BatchTensors, BatchError> {
        self.validate()?;
        let (b, n, m, k) = (self.batch, self.n_points, self.m_points, self.k_points);
        let f3 = |v: &[f32], s: [usize; 3]| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), s), device)
        };
        let scene_geo = f3(&self.scene_geo, [b, n, 6]);
        let model_geo = f3(&self.model_geo, [b, m, 6]);
        let targets = LossTargets {
            scene_points: scene_geo.clone().narrow(2, 0, 3),
            scene_normals: scene_geo.clone().narrow(2, 3, 3),
            model_points: model_geo.clone().narrow(2, 0, 3),
            model_normals: model_geo.clone().narrow(2, 3, 3),
            loss_points: f3(&self.loss_points, [b, k, 3]),
            gt_rot: f3(&self.gt_rot, [b, 3, 3]),
            gt_trans: Tensor::<2>::from_data(
                TensorData::new(self.gt_trans.clone(), [b, 3]),
                device,
            ),
            adds: self.adds.clone(),
            reference_s: None,
            reference_m: None,
        };
        Ok(BatchTensors {
            image: Tensor::<4>::from_data(
                TensorData::new(self.image.clone(), [b, 3, self.height, self.width]),
                device,
            ),
            choose: Tensor::<2, Int>::from_data(
                TensorData::new(self.choose.clone(), [b, n]),
                device,
            ),
            scene_geo,
            model_geo,
            model_rgb: f3(&self.model_rgb, [b, m, 3]),
            classes: Tensor::<1, Int>::from_data(
                TensorData::new(self.classes.clone(), [b]),
                device,
            ),
            targets,
        })
    }
}

/// Adam as in the reference (PyTorch defaults: β = (0.9, 0.999), ε = 1e-8, no weight decay).
pub fn adam() -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(1e-8).init()
}

/// Forward and loss of one uploaded batch (`host` is the batch it was uploaded from) under
/// `rule`: with [`SymRule::Nearest`] the pose target and the BCM-S / BCM-M references of
/// instances with a symmetry set are the nearest equivalents of their GT; instances with
/// `adds` set get the mean-predicted-pose reference (the paper's rule).
pub fn forward_loss(
    model: &BicoNet,
    t: &BatchTensors,
    host: &Batch,
    rule: SymRule,
) -> (BicoOutput, LossTensors) {
    let out = model.forward_classes(
        t.image.clone(),
        t.choose.clone(),
        t.scene_geo.clone(),
        t.model_geo.clone(),
        t.model_rgb.clone(),
        t.classes.clone(),
    );
    let mut targets = t.targets.clone();
    if rule == SymRule::Nearest && host.symmetries.iter().any(|s| s.len() > 1) {
        targets = nearest_targets(targets, &out, host);
    }
    let targets = targets.with_mean_pose_reference(&out);
    let loss = bico_loss(&out, &targets);
    (out, loss)
}

fn host_vec(t: Tensor<3>) -> Vec<f32> {
    t.detach()
        .into_data()
        .try_into_vec::<f32>()
        .unwrap_or_default()
}

fn points(v: &[f32], stride: usize, count: usize) -> Vec<Vec3> {
    (0..count)
        .map(|i| Vec3::new(v[stride * i], v[stride * i + 1], v[stride * i + 2]))
        .collect()
}

fn pose_rows(p: &Pose) -> ([f32; 9], [f32; 3]) {
    let r = p.r.transpose(); // glam is column-major: rows of R are columns of Rᵀ
    let a = r.to_cols_array();
    (
        std::array::from_fn(|i| a[i] as f32),
        [p.t.x as f32, p.t.y as f32, p.t.z as f32],
    )
}

/// The nearest-equivalent pose target and references of every instance with a symmetry set
/// ([`crate::train::symmetry`]), chosen from the detached outputs.
fn nearest_targets(mut targets: LossTargets, out: &BicoOutput, host: &Batch) -> LossTargets {
    use crate::train::symmetry::{
        nearest_for_model_coords, nearest_for_scene_coords, nearest_to_pose,
    };
    let (b, n, m, k) = (host.batch, host.n_points, host.m_points, host.k_points);
    let quat = host_vec(out.pose_quat.clone());
    let trans = host_vec(out.pose_trans.clone());
    let pred_m = host_vec(out.bcm_s_coords.clone());
    let pred_s = host_vec(out.bcm_m_coords.clone());
    let (mut pose_r, mut pose_t) = (host.gt_rot.clone(), host.gt_trans.clone());
    let (mut s_r, mut s_t) = (host.gt_rot.clone(), host.gt_trans.clone());
    let (mut m_r, mut m_t) = (host.gt_rot.clone(), host.gt_trans.clone());
    for i in 0..b {
        let set = &host.symmetries[i];
        if set.len() <= 1 || quat.len() < b * n * 4 {
            continue;
        }
        let rows: [f64; 9] = std::array::from_fn(|j| host.gt_rot[9 * i + j] as f64);
        let g = &host.gt_trans[3 * i..3 * i + 3];
        let gt = Pose::new(
            bico_dataset::pose::mat3_from_row_major(&rows),
            DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64),
        );
        let scene = points(&host.scene_geo[i * n * 6..(i + 1) * n * 6], 6, n);
        let model = points(&host.model_geo[i * m * 6..(i + 1) * m * 6], 6, m);
        let loss_pts = points(&host.loss_points[i * k * 3..(i + 1) * k * 3], 3, k);
        let write = |r: &mut Vec<f32>, t: &mut Vec<f32>, s: &Pose| {
            let (rr, tt) = pose_rows(&gt.compose(s));
            r[9 * i..9 * i + 9].copy_from_slice(&rr);
            t[3 * i..3 * i + 3].copy_from_slice(&tt);
        };
        if let Some(est) =
            crate::train::validate::mean_pose_reg(&quat, &trans, &host.scene_geo, n, i)
        {
            let j = nearest_to_pose(&gt, set, &est, &loss_pts);
            write(&mut pose_r, &mut pose_t, &set[j]);
        }
        let pm = points(&pred_m[i * n * 3..(i + 1) * n * 3], 3, n);
        let j = nearest_for_model_coords(&gt, set, &scene, &pm);
        write(&mut s_r, &mut s_t, &set[j]);
        let ps = points(&pred_s[i * m * 3..(i + 1) * m * 3], 3, m);
        let j = nearest_for_scene_coords(&gt, set, &model, &ps);
        write(&mut m_r, &mut m_t, &set[j]);
    }
    let device = targets.gt_rot.device();
    let r3 = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [b, 3, 3]), &device);
    let t2 = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [b, 3]), &device);
    targets.gt_rot = r3(pose_r);
    targets.gt_trans = t2(pose_t);
    targets.reference_s = Some((r3(s_r), t2(s_t)));
    targets.reference_m = Some((r3(m_r), t2(m_t)));
    targets
}

/// A failed training step.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// The batch is malformed.
    #[error(transparent)]
    Batch(#[from] BatchError),
    /// The loss is NaN or infinite (the model is returned unchanged inside the error's owner).
    #[error("non-finite loss in micro-batch {index}: {terms:?}")]
    NonFinite {
        /// Index of the micro-batch.
        index: usize,
        /// The terms read back.
        terms: LossTerms,
    },
    /// No micro-batch was given.
    #[error("no micro-batch given")]
    Empty,
}

fn finite(t: &LossTerms) -> bool {
    [t.total, t.pose, t.bcm_s, t.bcm_m, t.normal_s, t.normal_m]
        .iter()
        .all(|v| v.is_finite())
}

/// One Adam step on one batch at learning rate `lr`, on `device` (an autodiff device, e.g.
/// `Device::flex().autodiff()`), symmetric objects under [`SymRule::Nearest`]. On a non-finite
/// loss no step is taken and the unchanged model comes back with the error.
pub fn train_step(
    model: BicoNet,
    optim: &mut ModuleOptimizer,
    batch: &Batch,
    lr: f64,
    device: &Device,
) -> (BicoNet, Result<LossTerms, StepError>) {
    let (model, r) = train_step_accumulated(
        model,
        optim,
        std::slice::from_ref(batch),
        lr,
        SymRule::Nearest,
        device,
    );
    (model, r.map(|v| v[0]))
}

/// One Adam step on gradients summed over `micro` micro-batches (the reference sums the
/// gradients of 8 frames before each step), symmetric objects under `rule`. Returns the terms
/// of each micro-batch. On a malformed batch or a non-finite loss no step is taken.
pub fn train_step_accumulated(
    model: BicoNet,
    optim: &mut ModuleOptimizer,
    micro: &[Batch],
    lr: f64,
    rule: SymRule,
    device: &Device,
) -> (BicoNet, Result<Vec<LossTerms>, StepError>) {
    if micro.is_empty() {
        return (model, Err(StepError::Empty));
    }
    let mut acc = GradientsAccumulator::<BicoNet>::new();
    let mut all = Vec::with_capacity(micro.len());
    for (index, batch) in micro.iter().enumerate() {
        let t = match batch.to_tensors(device) {
            Ok(t) => t,
            Err(e) => return (model, Err(e.into())),
        };
        let (_, loss) = forward_loss(&model, &t, batch, rule);
        let terms = loss.terms();
        if !finite(&terms) {
            return (model, Err(StepError::NonFinite { index, terms }));
        }
        let grads = GradientsParams::from_grads(loss.total.backward(), &model);
        acc.accumulate(&model, grads);
        all.push(terms);
    }
    let model = optim.step(lr, model, acc.grads());
    (model, Ok(all))
}

/// Rotation matrix (row-major) of a unit quaternion (w, x, y, z).
fn quat_rows(q: [f32; 4]) -> [f32; 9] {
    let [w, x, y, z] = q;
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ]
}

impl Batch {
    /// A random but geometrically consistent batch, for tests and benchmarks: CAD points on an
    /// ellipsoid of semi-axes (5, 4, 3) cm with outward normals, a random GT pose per instance,
    /// scene points = the posed CAD points (centred, so t* is relative to their centroid) with
    /// the posed normals, random image values and pixel indices. Same `seed`, same batch.
    #[allow(clippy::too_many_arguments)]
    pub fn synthetic(
        batch: usize,
        height: usize,
        width: usize,
        n_points: usize,
        m_points: usize,
        k_points: usize,
        seed: u64,
    ) -> Self {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let hw = height * width;
        let mut out = Batch {
            batch,
            height,
            width,
            n_points,
            m_points,
            k_points,
            image: (0..batch * 3 * hw)
                .map(|_| rng.random_range(-2.0f32..2.0))
                .collect(),
            choose: Vec::with_capacity(batch * n_points),
            scene_geo: Vec::with_capacity(batch * n_points * 6),
            model_geo: Vec::with_capacity(batch * m_points * 6),
            model_rgb: (0..batch * m_points * 3)
                .map(|_| rng.random::<f32>())
                .collect(),
            loss_points: Vec::with_capacity(batch * k_points * 3),
            gt_rot: Vec::with_capacity(batch * 9),
            gt_trans: Vec::with_capacity(batch * 3),
            classes: vec![0; batch],
            adds: vec![false; batch],
            symmetries: (0..batch).map(|_| Arc::new(Vec::new())).collect(),
        };
        let axes = [0.05f32, 0.04, 0.03];
        for _ in 0..batch {
            let mut model = Vec::with_capacity(m_points);
            for _ in 0..m_points {
                let d: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0f32..1.0));
                let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-6);
                let u = [d[0] / l, d[1] / l, d[2] / l];
                let p = [u[0] * axes[0], u[1] * axes[1], u[2] * axes[2]];
                let g = [
                    p[0] / (axes[0] * axes[0]),
                    p[1] / (axes[1] * axes[1]),
                    p[2] / (axes[2] * axes[2]),
                ];
                let gl = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                model.push((p, [g[0] / gl, g[1] / gl, g[2] / gl]));
            }
            let q: [f32; 4] = std::array::from_fn(|_| rng.random_range(-1.0f32..1.0));
            let ql = (q.iter().map(|v| v * v).sum::<f32>()).sqrt().max(1e-6);
            let r = quat_rows([q[0] / ql, q[1] / ql, q[2] / ql, q[3] / ql]);
            let t: [f32; 3] = std::array::from_fn(|_| rng.random_range(-0.1f32..0.1));
            let rot = |v: [f32; 3]| -> [f32; 3] {
                std::array::from_fn(|i| r[3 * i] * v[0] + r[3 * i + 1] * v[1] + r[3 * i + 2] * v[2])
            };
            let scene: Vec<([f32; 3], [f32; 3])> = (0..n_points)
                .map(|i| {
                    let (p, nrm) = model[i % m_points];
                    let rp = rot(p);
                    ([rp[0] + t[0], rp[1] + t[1], rp[2] + t[2]], rot(nrm))
                })
                .collect();
            let c: [f32; 3] = std::array::from_fn(|d| {
                scene.iter().map(|s| s.0[d]).sum::<f32>() / n_points as f32
            });
            for (p, nrm) in &scene {
                out.scene_geo
                    .extend_from_slice(&[p[0] - c[0], p[1] - c[1], p[2] - c[2]]);
                out.scene_geo.extend_from_slice(nrm);
            }
            for (p, nrm) in &model {
                out.model_geo.extend_from_slice(p);
                out.model_geo.extend_from_slice(nrm);
            }
            for i in 0..k_points {
                out.loss_points.extend_from_slice(&model[i % m_points].0);
            }
            out.gt_rot.extend_from_slice(&r);
            out.gt_trans
                .extend_from_slice(&[t[0] - c[0], t[1] - c[1], t[2] - c[2]]);
            let mut ch: Vec<i64> = (0..n_points)
                .map(|_| rng.random_range(0..hw as i64))
                .collect();
            ch.sort_unstable();
            out.choose.extend_from_slice(&ch);
        }
        out
    }
}
