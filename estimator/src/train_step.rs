//! One optimisation step of BiCo-Net: host batch → tensors → forward → §4 loss → backward →
//! Adam (estimator-spec §5), with gradient accumulation over micro-batches.
//!
//! A [`Batch`] is plain host data (f32 / i64 vectors with their sizes) so that data loading stays
//! free of burn. This module must never choose the learning-rate schedule, shuffle data or
//! write files: the trainer does.

use burn::optim::{AdamConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Int, Tensor, TensorData};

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
        let checks: [(&'static str, usize, usize); 11] = [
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
            reference: None,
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

/// Forward and loss of one uploaded batch; the correspondence targets use the mean predicted
/// pose for the instances with `adds` set.
pub fn forward_loss(model: &BicoNet, t: &BatchTensors) -> (BicoOutput, LossTensors) {
    let out = model.forward_classes(
        t.image.clone(),
        t.choose.clone(),
        t.scene_geo.clone(),
        t.model_geo.clone(),
        t.model_rgb.clone(),
        t.classes.clone(),
    );
    let targets = t.targets.clone().with_mean_pose_reference(&out);
    let loss = bico_loss(&out, &targets);
    (out, loss)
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
/// `Device::flex().autodiff()`). On a non-finite loss no step is taken and the unchanged model
/// comes back with the error.
pub fn train_step(
    model: BicoNet,
    optim: &mut ModuleOptimizer,
    batch: &Batch,
    lr: f64,
    device: &Device,
) -> (BicoNet, Result<LossTerms, StepError>) {
    let (model, r) = train_step_accumulated(model, optim, std::slice::from_ref(batch), lr, device);
    (model, r.map(|v| v[0]))
}

/// One Adam step on gradients summed over `micro` micro-batches (the reference sums the
/// gradients of 8 frames before each step). Returns the terms of each micro-batch. On a
/// malformed batch or a non-finite loss no step is taken.
pub fn train_step_accumulated(
    model: BicoNet,
    optim: &mut ModuleOptimizer,
    micro: &[Batch],
    lr: f64,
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
        let (_, loss) = forward_loss(&model, &t);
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
