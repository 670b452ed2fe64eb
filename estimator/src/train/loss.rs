//! BiCo-Net's training losses (docs/estimator.md §4): the per-point ADD / ADD-S pose loss, the
//! BCM-S and BCM-M coordinate and normal terms, their weighted total, and the
//! mean-predicted-pose reference used for symmetric objects after the first epoch.
//!
//! Everything is in metres, in the centred camera frame and the model frame; rotations act on
//! column vectors (x_cam = R x_model + t), stored row-major as [B, 3, 3]. Terms are means of
//! Euclidean distances (not squared), averaged over the points and then over the batch. This
//! module must never change the network or read files.

use burn::tensor::{Bool, Int, Tensor};

use crate::net::BicoOutput;

/// Weight of both normal terms (λ of the paper).
pub const NORMAL_WEIGHT: f32 = 0.05;

/// Rows of the ADD-S nearest-neighbour search handled at once (bounds the [B, rows, K]
/// distance matrix).
const NN_CHUNK_ROWS: usize = 1 << 16;

/// The loss terms of one batch, as read back for logging.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LossTerms {
    /// L_pose + L_S,xyz + 0.05 L_S,nrm + L_M,xyz + 0.05 L_M,nrm.
    pub total: f32,
    /// Per-point ADD (or ADD-S) pose loss, m.
    pub pose: f32,
    /// BCM-S coordinate term L_S,xyz, m.
    pub bcm_s: f32,
    /// BCM-M coordinate term L_M,xyz, m.
    pub bcm_m: f32,
    /// BCM-S normal term L_S,nrm (unweighted).
    pub normal_s: f32,
    /// BCM-M normal term L_M,nrm (unweighted).
    pub normal_m: f32,
}

/// The same terms as tensors (scalars of shape [1]), `total` differentiable.
#[derive(Debug, Clone)]
pub struct LossTensors {
    /// Weighted total.
    pub total: Tensor<1>,
    /// Pose term.
    pub pose: Tensor<1>,
    /// BCM-S coordinates.
    pub bcm_s: Tensor<1>,
    /// BCM-M coordinates.
    pub bcm_m: Tensor<1>,
    /// BCM-S normals.
    pub normal_s: Tensor<1>,
    /// BCM-M normals.
    pub normal_m: Tensor<1>,
}

impl LossTensors {
    /// Reads every term back to the host.
    pub fn terms(&self) -> LossTerms {
        LossTerms {
            total: self.total.clone().into_scalar::<f32>(),
            pose: self.pose.clone().into_scalar::<f32>(),
            bcm_s: self.bcm_s.clone().into_scalar::<f32>(),
            bcm_m: self.bcm_m.clone().into_scalar::<f32>(),
            normal_s: self.normal_s.clone().into_scalar::<f32>(),
            normal_m: self.normal_m.clone().into_scalar::<f32>(),
        }
    }
}

/// Targets of one batch, all on the loss device.
#[derive(Debug, Clone)]
pub struct LossTargets {
    /// Centred scene points p_i, [B, N, 3].
    pub scene_points: Tensor<3>,
    /// Scene normals n_i, [B, N, 3].
    pub scene_normals: Tensor<3>,
    /// CAD points c_j (model frame), [B, M, 3].
    pub model_points: Tensor<3>,
    /// CAD normals ν_j, [B, M, 3].
    pub model_normals: Tensor<3>,
    /// Loss model points x_k, [B, K, 3].
    pub loss_points: Tensor<3>,
    /// GT rotation R*, [B, 3, 3].
    pub gt_rot: Tensor<3>,
    /// GT translation t* in the centred frame, [B, 3].
    pub gt_trans: Tensor<2>,
    /// Per instance: use ADD-S (symmetric object, epoch ≥ 1). Length B.
    pub adds: Vec<bool>,
    /// Reference pose of the BCM-S targets; `None` means the GT pose. Set it with
    /// [`LossTargets::with_mean_pose_reference`] for symmetric objects after epoch 0 (the
    /// paper's rule) or per branch with the nearest-equivalent rule.
    pub reference_s: Option<(Tensor<3>, Tensor<2>)>,
    /// Reference pose of the BCM-M targets; `None` means the GT pose.
    pub reference_m: Option<(Tensor<3>, Tensor<2>)>,
}

impl LossTargets {
    /// Replaces the correspondence reference pose by the detached mean predicted pose
    /// ([`mean_predicted_pose`]) for the instances with `adds` set; the GT stays for the rest.
    pub fn with_mean_pose_reference(mut self, out: &BicoOutput) -> Self {
        if !self.adds.iter().any(|&a| a) {
            return self;
        }
        let (r_bar, t_bar) = mean_predicted_pose(out, &self.scene_points);
        let device = self.gt_rot.device();
        let b = self.adds.len();
        let mask = Tensor::<1, Bool>::from_data(
            burn::tensor::TensorData::new(self.adds.clone(), [b]),
            &device,
        );
        let m3 = mask.clone().reshape([b, 1, 1]).expand([b, 3, 3]);
        let m2 = mask.reshape([b, 1]).expand([b, 3]);
        // Instances without the flag keep whatever reference they had (GT or nearest).
        let (rs, ts) = self.reference_pose(&self.reference_s);
        let (rm, tm) = self.reference_pose(&self.reference_m);
        self.reference_s = Some((
            rs.mask_where(m3.clone(), r_bar.clone()),
            ts.mask_where(m2.clone(), t_bar.clone()),
        ));
        self.reference_m = Some((rm.mask_where(m3, r_bar), tm.mask_where(m2, t_bar)));
        self
    }

    fn reference_pose(&self, which: &Option<(Tensor<3>, Tensor<2>)>) -> (Tensor<3>, Tensor<2>) {
        match which {
            Some((r, t)) => (r.clone(), t.clone()),
            None => (self.gt_rot.clone(), self.gt_trans.clone()),
        }
    }
}

/// Rotation matrices of unit quaternions (w, x, y, z): [B, N, 4] → [B, N, 3, 3] (row-major,
/// the formula of docs/estimator.md §3.5).
pub fn quat_to_matrix(q: Tensor<3>) -> Tensor<4> {
    let [b, n, _] = q.dims();
    let c = |i: usize| q.clone().narrow(2, i, 1);
    let (w, x, y, z) = (c(0), c(1), c(2), c(3));
    let two = |t: Tensor<3>| t.mul_scalar(2.0);
    let one_minus = |t: Tensor<3>| t.mul_scalar(-2.0).add_scalar(1.0);
    let entries = vec![
        one_minus(y.clone() * y.clone() + z.clone() * z.clone()),
        two(x.clone() * y.clone() - w.clone() * z.clone()),
        two(x.clone() * z.clone() + w.clone() * y.clone()),
        two(x.clone() * y.clone() + w.clone() * z.clone()),
        one_minus(x.clone() * x.clone() + z.clone() * z.clone()),
        two(y.clone() * z.clone() - w.clone() * x.clone()),
        two(x.clone() * z.clone() - w.clone() * y.clone()),
        two(y.clone() * z.clone() + w.clone() * x.clone()),
        one_minus(x.clone() * x + y.clone() * y),
    ];
    Tensor::cat(entries, 2).reshape([b, n, 3, 3])
}

/// Mean Euclidean row norm of a [B, P, 3] difference: mean over P then B, as [1]. A 1e-12
/// floor under the square root keeps the gradient finite at an exact match.
fn mean_norm(d: Tensor<3>) -> Tensor<1> {
    d.square()
        .sum_dim(2)
        .add_scalar(1e-12)
        .sqrt()
        .mean()
        .reshape([1])
}

/// The detached mean predicted pose of each instance: R̄ = (1/N) Σ R(q_i) (element-wise, not
/// re-orthonormalised), t̄ = (1/N) Σ (p_i + Δ_i). Returns ([B, 3, 3], [B, 3]).
pub fn mean_predicted_pose(out: &BicoOutput, scene_points: &Tensor<3>) -> (Tensor<3>, Tensor<2>) {
    let r = quat_to_matrix(out.pose_quat.clone().detach());
    let [b, _, _, _] = r.dims();
    let r_bar = r.mean_dim(1).reshape([b, 3, 3]);
    let t = scene_points.clone() + out.pose_trans.clone().detach();
    let t_bar = t.mean_dim(1).reshape([b, 3]);
    (r_bar, t_bar)
}

/// Per-point pose loss: for every hypothesis (R_i, t_i = p_i + Δ_i) the mean distance over the
/// K loss points between R_i x_k + t_i and R* x_k + t* (ADD) or, for instances with `adds`
/// set, its nearest transformed GT point (ADD-S: predicted → GT direction, index search
/// without gradient as the reference KNN). Mean over hypotheses and batch, as [1].
pub fn pose_loss(
    quat: Tensor<3>,
    trans: Tensor<3>,
    scene_points: Tensor<3>,
    loss_points: Tensor<3>,
    gt_rot: Tensor<3>,
    gt_trans: Tensor<2>,
    adds: &[bool],
) -> Tensor<1> {
    let [b, n, _] = quat.dims();
    let k = loss_points.dims()[1];
    let r = quat_to_matrix(quat); // [B, N, 3, 3]
    let t = scene_points + trans; // [B, N, 3]
                                  // Row form: x R^T + t.
    let x = loss_points
        .clone()
        .unsqueeze_dim::<4>(1)
        .expand([b, n, k, 3]);
    let pred = x.matmul(r.swap_dims(2, 3)) + t.unsqueeze_dim::<4>(2); // [B, N, K, 3]
    let target = loss_points.matmul(gt_rot.swap_dims(1, 2)) + gt_trans.unsqueeze_dim::<3>(1); // [B, K, 3]
    let pred = pred.reshape([b, n * k, 3]);
    let target_full = if adds.iter().any(|&a| a) {
        let idx = nearest_indices(pred.clone().detach(), target.clone().detach(), adds);
        target.gather(1, idx.unsqueeze_dim::<3>(2).expand([b, n * k, 3]))
    } else {
        target
            .unsqueeze_dim::<4>(1)
            .expand([b, n, k, 3])
            .reshape([b, n * k, 3])
    };
    mean_norm(pred - target_full)
}

/// For each row of `pred` [B, R, 3] (R = N·K, row r is loss point r mod K) the index of the
/// nearest row of `target` [B, K, 3] where `adds` is set, and r mod K elsewhere: [B, R].
fn nearest_indices(pred: Tensor<3>, target: Tensor<3>, adds: &[bool]) -> Tensor<2, Int> {
    let [b, rows, _] = pred.dims();
    let k = target.dims()[1];
    let device = pred.device();
    let t_sq = target.clone().square().sum_dim(2).reshape([b, 1, k]); // [B, 1, K]
    let t_t = target.swap_dims(1, 2); // [B, 3, K]
    let chunk = (NN_CHUNK_ROWS / b.max(1)).max(k);
    let mut parts = Vec::new();
    let mut start = 0;
    while start < rows {
        let len = chunk.min(rows - start);
        let p = pred.clone().narrow(1, start, len);
        let p_sq = p.clone().square().sum_dim(2); // [B, len, 1]
        let d2 = p_sq + t_sq.clone() - p.matmul(t_t.clone()).mul_scalar(2.0);
        parts.push(d2.argmin(2).reshape([b, len]));
        start += len;
    }
    let nn = Tensor::cat(parts, 1);
    let identity = Tensor::<1, Int>::arange(0..k as i64, &device)
        .reshape([1, 1, k])
        .expand([b, rows / k, k])
        .reshape([b, rows]);
    let mask = Tensor::<1, Bool>::from_data(
        burn::tensor::TensorData::new(adds.iter().map(|&a| !a).collect::<Vec<_>>(), [b]),
        &device,
    )
    .reshape([b, 1])
    .expand([b, rows]);
    nn.mask_where(mask, identity)
}

/// All loss terms of one batch (docs/estimator.md §4):
/// L = L_pose + L_S,xyz + 0.05·L_S,nrm + L_M,xyz + 0.05·L_M,nrm, with the correspondence
/// targets built from `targets.reference` (or the GT pose):
/// L_S,xyz = mean ‖m̂_i − R_refᵀ(p_i − t_ref)‖, L_S,nrm = mean ‖n̂_i − R_refᵀ n_i‖,
/// L_M,xyz = mean ‖ŝ_j − (R_ref c_j + t_ref)‖, L_M,nrm = mean ‖n̂ˢ_j − R_ref ν_j‖.
pub fn bico_loss(out: &BicoOutput, targets: &LossTargets) -> LossTensors {
    let pose = pose_loss(
        out.pose_quat.clone(),
        out.pose_trans.clone(),
        targets.scene_points.clone(),
        targets.loss_points.clone(),
        targets.gt_rot.clone(),
        targets.gt_trans.clone(),
        &targets.adds,
    );
    // Row vectors: R^T v  ==  v_row · R ;  R v  ==  v_row · R^T.
    let (r, t) = targets.reference_pose(&targets.reference_s);
    let t3 = t.unsqueeze_dim::<3>(1); // [B, 1, 3]
    let s_xyz = (targets.scene_points.clone() - t3).matmul(r.clone());
    let s_nrm = targets.scene_normals.clone().matmul(r);
    let (r, t) = targets.reference_pose(&targets.reference_m);
    let t3 = t.unsqueeze_dim::<3>(1);
    let m_xyz = targets
        .model_points
        .clone()
        .matmul(r.clone().swap_dims(1, 2))
        + t3;
    let m_nrm = targets.model_normals.clone().matmul(r.swap_dims(1, 2));
    let bcm_s = mean_norm(out.bcm_s_coords.clone() - s_xyz);
    let normal_s = mean_norm(out.bcm_s_normals.clone() - s_nrm);
    let bcm_m = mean_norm(out.bcm_m_coords.clone() - m_xyz);
    let normal_m = mean_norm(out.bcm_m_normals.clone() - m_nrm);
    let total = pose.clone()
        + bcm_s.clone()
        + normal_s.clone().mul_scalar(NORMAL_WEIGHT)
        + bcm_m.clone()
        + normal_m.clone().mul_scalar(NORMAL_WEIGHT);
    LossTensors {
        total,
        pose,
        bcm_s,
        bcm_m,
        normal_s,
        normal_m,
    }
}
