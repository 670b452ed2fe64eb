//! Where the trainer's instances come from: the [`TrainData`] trait (one training or validation
//! instance at a time, as a one-instance [`Batch`]), stacking instances into micro-batches, and a
//! synthetic source for tests and benchmarks.
//!
//! Every instance is addressed by its index and drawn with an explicit seed, so the order in
//! which threads load them never changes a result. This module must never shuffle, step the
//! optimiser or write files: the loop in `fit` does.

use crate::sample::Batch;

use super::TrainError;

/// One loaded instance.
#[derive(Debug, Clone)]
pub struct Item {
    /// The instance as a batch of one (centred frame, metres; targets as [`Batch`] expects).
    pub batch: Batch,
    /// Who it is, for error messages and logs, e.g. `train_pbr/000001/000004/gt2/obj5`.
    pub label: String,
    /// Symmetric object: ADD-S pose loss and mean-predicted-pose targets from epoch 1 on.
    pub symmetric: bool,
    /// The object's diameter, metres (the 0.1 d thresholds of validation).
    pub diameter: f64,
}

/// A source of training and validation instances. `Sync`: instances are loaded in parallel.
pub trait TrainData: Sync {
    /// Number of training instances.
    fn train_len(&self) -> usize;
    /// Number of validation instances (0: no validation).
    fn val_len(&self) -> usize;
    /// Training instance `index`, augmented with `seed` (same seed, same instance).
    /// `Ok(None)` for an instance with no usable depth: the trainer skips and counts it.
    fn train_item(&self, index: usize, seed: u64) -> Result<Option<Item>, TrainError>;
    /// Validation instance `index`, never augmented. `Ok(None)` as for training.
    fn val_item(&self, index: usize) -> Result<Option<Item>, TrainError>;
}

/// Stacks one-instance (or larger) batches of equal sizes into one batch. Returns `None` when
/// `parts` is empty or the sizes (crop, N, M, K) differ.
pub fn stack(parts: &[&Batch]) -> Option<Batch> {
    let first = *parts.first()?;
    let same = |b: &Batch| {
        (b.height, b.width, b.n_points, b.m_points, b.k_points)
            == (
                first.height,
                first.width,
                first.n_points,
                first.m_points,
                first.k_points,
            )
    };
    if !parts.iter().all(|b| same(b)) {
        return None;
    }
    let mut out = Batch {
        batch: 0,
        height: first.height,
        width: first.width,
        n_points: first.n_points,
        m_points: first.m_points,
        k_points: first.k_points,
        image: Vec::new(),
        choose: Vec::new(),
        scene_geo: Vec::new(),
        model_geo: Vec::new(),
        model_rgb: Vec::new(),
        loss_points: Vec::new(),
        gt_rot: Vec::new(),
        gt_trans: Vec::new(),
        classes: Vec::new(),
        adds: Vec::new(),
        symmetries: Vec::new(),
    };
    for b in parts {
        out.batch += b.batch;
        out.image.extend_from_slice(&b.image);
        out.choose.extend_from_slice(&b.choose);
        out.scene_geo.extend_from_slice(&b.scene_geo);
        out.model_geo.extend_from_slice(&b.model_geo);
        out.model_rgb.extend_from_slice(&b.model_rgb);
        out.loss_points.extend_from_slice(&b.loss_points);
        out.gt_rot.extend_from_slice(&b.gt_rot);
        out.gt_trans.extend_from_slice(&b.gt_trans);
        out.classes.extend_from_slice(&b.classes);
        out.adds.extend_from_slice(&b.adds);
        out.symmetries.extend_from_slice(&b.symmetries);
    }
    Some(out)
}

/// Groups items into micro-batches of at most `batch` instances of equal sizes, keeping their
/// order (a fixed crop gives full micro-batches; the paper's variable crops give smaller ones).
pub fn group_by_size(items: &[Item], batch: usize) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let key = |b: &Batch| (b.height, b.width, b.n_points, b.m_points, b.k_points);
    for (i, it) in items.iter().enumerate() {
        let k = key(&it.batch);
        match groups
            .iter_mut()
            .find(|g| g.len() < batch.max(1) && key(&items[g[0]].batch) == k)
        {
            Some(g) => g.push(i),
            None => groups.push(vec![i]),
        }
    }
    groups
}

/// The diameter of [`Batch::synthetic`]'s ellipsoid (semi-axes 5, 4, 3 cm), metres.
pub const SYNTHETIC_DIAMETER: f64 = 0.1;

/// The symmetry set of [`Batch::synthetic`]'s ellipsoid: the identity and the half-turns
/// about its three axes.
pub fn ellipsoid_symmetries() -> std::sync::Arc<Vec<bico_dataset::Pose>> {
    use bico_dataset::Pose;
    use glam::{DMat3, DVec3};
    let half = |a: DVec3| Pose::new(DMat3::from_axis_angle(a, std::f64::consts::PI), DVec3::ZERO);
    std::sync::Arc::new(vec![
        Pose::IDENTITY,
        half(DVec3::X),
        half(DVec3::Y),
        half(DVec3::Z),
    ])
}

/// Synthetic instances ([`Batch::synthetic`]: an ellipsoid seen from a random pose), a fixed set
/// of `train` training and `val` validation instances, for tests and benchmarks. Instance `i`
/// is the same whatever the augmentation seed (no augmentation); indices listed in
/// `no_depth` come back as `Ok(None)`, and those in `poison` carry NaN scene points.
#[derive(Debug, Clone)]
pub struct SyntheticData {
    /// Training instances.
    pub train: usize,
    /// Validation instances.
    pub val: usize,
    /// Crop side (multiple of 8).
    pub crop: usize,
    /// Scene points N.
    pub n_points: usize,
    /// Model points M.
    pub m_points: usize,
    /// Loss points K.
    pub k_points: usize,
    /// Seed of the set.
    pub seed: u64,
    /// Validation instances equal the first training ones (for overfitting checks).
    pub val_is_train: bool,
    /// Training indices that have no usable depth.
    pub no_depth: Vec<usize>,
    /// Training indices whose scene points are NaN.
    pub poison: Vec<usize>,
    /// Mark every instance symmetric (ADD-S and mean-pose targets from epoch 1; the ellipsoid
    /// is symmetric under half turns about its axes).
    pub symmetric: bool,
}

impl SyntheticData {
    /// A set sized for `config` (its crop, N, M, K).
    pub fn for_config(
        config: &crate::net::BicoNetConfig,
        train: usize,
        val: usize,
        seed: u64,
    ) -> Self {
        Self {
            train,
            val,
            crop: config.crop,
            n_points: config.n_points,
            m_points: config.m_points,
            k_points: config.k_points,
            seed,
            val_is_train: false,
            no_depth: Vec::new(),
            poison: Vec::new(),
            symmetric: false,
        }
    }

    fn make(&self, seed: u64) -> Batch {
        let mut b = Batch::synthetic(
            1,
            self.crop,
            self.crop,
            self.n_points,
            self.m_points,
            self.k_points,
            seed,
        );
        if self.symmetric {
            b.symmetries = vec![ellipsoid_symmetries()];
        }
        b
    }
}

impl TrainData for SyntheticData {
    fn train_len(&self) -> usize {
        self.train
    }
    fn val_len(&self) -> usize {
        self.val
    }
    fn train_item(&self, index: usize, _seed: u64) -> Result<Option<Item>, TrainError> {
        if self.no_depth.contains(&index) {
            return Ok(None);
        }
        let mut batch = self.make(self.seed.wrapping_mul(1_000_003).wrapping_add(index as u64));
        if self.poison.contains(&index) {
            batch.scene_geo.iter_mut().for_each(|v| *v = f32::NAN);
        }
        Ok(Some(Item {
            batch,
            label: format!("synthetic/train/{index}"),
            symmetric: self.symmetric,
            diameter: SYNTHETIC_DIAMETER,
        }))
    }
    fn val_item(&self, index: usize) -> Result<Option<Item>, TrainError> {
        if self.val_is_train {
            return self.train_item(index % self.train.max(1), 0);
        }
        let batch = self.make(
            self.seed
                .wrapping_mul(1_000_003)
                .wrapping_add(0x8000_0000 + index as u64),
        );
        Ok(Some(Item {
            batch,
            label: format!("synthetic/val/{index}"),
            symmetric: self.symmetric,
            diameter: SYNTHETIC_DIAMETER,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stack_concatenates_and_validates() {
        let a = Batch::synthetic(1, 8, 8, 10, 12, 5, 1);
        let b = Batch::synthetic(2, 8, 8, 10, 12, 5, 2);
        let s = stack(&[&a, &b]).unwrap();
        assert_eq!(s.batch, 3);
        s.validate().unwrap();
        assert_eq!(&s.gt_rot[..9], &a.gt_rot[..]);
        assert_eq!(&s.gt_rot[9..], &b.gt_rot[..]);
        let c = Batch::synthetic(1, 16, 16, 10, 12, 5, 3);
        assert!(stack(&[&a, &c]).is_none());
        assert!(stack(&[]).is_none());
    }

    #[test]
    fn groups_respect_sizes_and_limit() {
        let item = |crop: usize, seed: u64| Item {
            batch: Batch::synthetic(1, crop, crop, 4, 4, 2, seed),
            label: String::new(),
            symmetric: false,
            diameter: 0.1,
        };
        let items = vec![item(8, 0), item(16, 1), item(8, 2), item(8, 3), item(16, 4)];
        let g = group_by_size(&items, 2);
        assert_eq!(g, vec![vec![0, 2], vec![1, 4], vec![3]]);
    }
}
