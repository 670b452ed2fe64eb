//! One optimisation step of BiCo-Net: host batch → tensors → forward → §4 loss → backward →
//! Adam (docs/estimator.md §5), with gradient accumulation over micro-batches.
//!
//! The host [`Batch`] comes from `sample`; this module adds its loss targets. It must never
//! choose the learning-rate schedule, shuffle data or write files: the trainer does.

use bico_dataset::pose::Pose;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use glam::{DVec3, Vec3};

use super::loss::{bico_loss, LossTargets, LossTensors, LossTerms};
use super::symmetry::SymRule;
use crate::net::{BicoNet, BicoOutput};
use crate::sample::{Batch, BatchError, BatchInputs};

/// The learning rate of the reference training (Adam, epochs 0–9).
pub const BASE_LR: f64 = 1e-4;

/// The batch converted to tensors on one device: the network's inputs and the loss targets.
#[derive(Debug, Clone)]
pub struct BatchTensors {
    /// The network's inputs ([`Batch::to_inputs`]).
    pub inputs: BatchInputs,
    /// Loss targets (reference pose = GT).
    pub targets: LossTargets,
}

impl Batch {
    /// Uploads the batch to `device` (validating it first): the network's inputs
    /// ([`Batch::to_inputs`]) and the loss targets (reference pose = GT). Callers that need no
    /// targets (validation, inference) upload the inputs only.
    pub fn to_tensors(&self, device: &Device) -> Result<BatchTensors, BatchError> {
        let x = self.to_inputs(device)?;
        let (b, k) = (self.batch, self.k_points);
        let f3 = |v: &[f32], s: [usize; 3]| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), s), device)
        };
        let targets = LossTargets {
            scene_points: x.scene_geo.clone().narrow(2, 0, 3),
            scene_normals: x.scene_geo.clone().narrow(2, 3, 3),
            model_points: x.model_geo.clone().narrow(2, 0, 3),
            model_normals: x.model_geo.clone().narrow(2, 3, 3),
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
        Ok(BatchTensors { inputs: x, targets })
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
    let out = model.forward_inputs(t.inputs.clone());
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
    use super::symmetry::{nearest_for_model_coords, nearest_for_scene_coords, nearest_to_pose};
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
        if let Some(est) = super::validate::mean_pose_reg(&quat, &trans, &host.scene_geo, n, i) {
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
    train_step_planned(model, optim, micro, lr, rule, device, &StepPlan::default())
}

/// How the micro-batches of one optimiser step are run.
#[derive(Debug, Clone, Default)]
pub struct StepPlan {
    /// Factor on each micro-batch's loss before its backward pass (empty: 1 for each, the
    /// reference's summed gradients). A batch split into parts weighted by their share of it
    /// gives the gradient of the whole batch's mean loss.
    pub weights: Vec<f32>,
    /// Seed of the dropout masks (micro-batch `i` draws from a seed mixed with `i`); `None`:
    /// the device's global RNG.
    pub dropout_seed: Option<u64>,
    /// Run the micro-batches' forward and backward passes on parallel threads (one each).
    /// Results do not depend on it when `dropout_seed` is set.
    pub parallel: bool,
}

/// [`train_step_accumulated`] run as `plan` says: gradients of every micro-batch (weighted,
/// possibly on parallel threads) are summed in micro-batch order, then one Adam step.
pub fn train_step_planned(
    model: BicoNet,
    optim: &mut ModuleOptimizer,
    micro: &[Batch],
    lr: f64,
    rule: SymRule,
    device: &Device,
    plan: &StepPlan,
) -> (BicoNet, Result<Vec<LossTerms>, StepError>) {
    if micro.is_empty() {
        return (model, Err(StepError::Empty));
    }
    let one = |model: &BicoNet,
               index: usize,
               batch: &Batch|
     -> Result<(LossTerms, GradientsParams), StepError> {
        let mut t = batch.to_tensors(device)?;
        t.inputs.dropout_seed = plan
            .dropout_seed
            .map(|s| s ^ (index as u64 + 1).wrapping_mul(0xA076_1D64_78BD_642F));
        let (_, loss) = forward_loss(model, &t, batch, rule);
        let terms = loss.terms();
        if !finite(&terms) {
            return Err(StepError::NonFinite { index, terms });
        }
        let total = match plan.weights.get(index) {
            Some(&w) if w != 1.0 => loss.total.mul_scalar(w),
            _ => loss.total,
        };
        Ok((terms, GradientsParams::from_grads(total.backward(), model)))
    };
    let results: Vec<Result<(LossTerms, GradientsParams), StepError>> =
        if plan.parallel && micro.len() > 1 {
            let (one, shared) = (&one, &model);
            std::thread::scope(|sc| {
                // Each thread works on a fork of the weights: its own autodiff graph with the
                // same parameter ids (burn's graphs deadlock when two threads run backward
                // passes through shared parameter nodes), so the gradients still accumulate
                // onto the model's parameters.
                let handles: Vec<_> = micro
                    .iter()
                    .enumerate()
                    .map(|(i, b)| sc.spawn(move || one(&shared.clone().fork(device), i, b)))
                    .collect();
                handles
                    .into_iter()
                    .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                    .collect()
            })
        } else {
            let mut v = Vec::with_capacity(micro.len());
            for (i, b) in micro.iter().enumerate() {
                let r = one(&model, i, b);
                let failed = r.is_err();
                v.push(r);
                if failed {
                    break;
                }
            }
            v
        };
    let mut acc = GradientsAccumulator::<BicoNet>::new();
    let mut all = Vec::with_capacity(micro.len());
    for r in results {
        match r {
            Ok((terms, grads)) => {
                acc.accumulate(&model, grads);
                all.push(terms);
            }
            Err(e) => return (model, Err(e)),
        }
    }
    let model = optim.step(lr, model, acc.grads());
    (model, Ok(all))
}
