//! A training or validation batch in host memory ([`Batch`]): plain f32 / i64 vectors with
//! their sizes, so that data loading stays free of the network and of the loss. Its upload
//! gives the network's inputs ([`Batch::to_inputs`]); the trainer adds the loss targets
//! (`train::step`).

use std::sync::Arc;

use burn::tensor::{Device, Int, Tensor, TensorData};

use super::InstanceSample;
use crate::dataset::pose::{unit_quat_wxyz_to_rows, Pose};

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
    /// ([`crate::sample::models::training_set`]); empty for an object without symmetries.
    /// Used by [`crate::train::SymRule::Nearest`]. [B].
    pub symmetries: Vec<Arc<Vec<Pose>>>,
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

/// The network's inputs of a batch, on one device.
#[derive(Debug, Clone)]
pub struct BatchInputs {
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
    /// Seed of the image branch's dropout masks in training (`None`: the device's RNG).
    pub dropout_seed: Option<u64>,
}

/// The host vectors the network reads, with their sizes: those of a [`Batch`] or of one
/// [`InstanceSample`] (a batch of one). Both check and upload through it, so the network's
/// inputs are converted in one place.
struct HostInputs<'a> {
    batch: usize,
    height: usize,
    width: usize,
    n_points: usize,
    m_points: usize,
    image: &'a [f32],
    choose: &'a [i64],
    scene_geo: &'a [f32],
    model_geo: &'a [f32],
    model_rgb: &'a [f32],
    classes: &'a [i64],
}

/// The first `(field, found, expected)` whose lengths differ, as an error.
fn first_mismatch(checks: &[(&'static str, usize, usize)]) -> Result<(), BatchError> {
    match checks.iter().find(|(_, found, expected)| found != expected) {
        Some(&(field, found, expected)) => Err(BatchError {
            field,
            found,
            expected,
        }),
        None => Ok(()),
    }
}

impl HostInputs<'_> {
    /// The input vectors' lengths against the sizes.
    fn lengths(&self) -> [(&'static str, usize, usize); 5] {
        let (b, n, m) = (self.batch, self.n_points, self.m_points);
        [
            ("image", self.image.len(), b * 3 * self.height * self.width),
            ("choose", self.choose.len(), b * n),
            ("scene_geo", self.scene_geo.len(), b * n * 6),
            ("model_geo", self.model_geo.len(), b * m * 6),
            ("model_rgb", self.model_rgb.len(), b * m * 3),
        ]
    }

    /// Every pixel index inside the crop.
    fn check_choose(&self) -> Result<(), BatchError> {
        let hw = (self.height * self.width) as i64;
        match self.choose.iter().find(|&&c| c < 0 || c >= hw) {
            Some(&bad) => Err(BatchError {
                field: "choose",
                found: bad.max(0) as usize,
                expected: hw as usize,
            }),
            None => Ok(()),
        }
    }

    /// Uploads the inputs to `device` (the caller has checked them).
    fn upload(&self, device: &Device) -> BatchInputs {
        let (b, n, m) = (self.batch, self.n_points, self.m_points);
        let f3 = |v: &[f32], s: [usize; 3]| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), s), device)
        };
        BatchInputs {
            image: Tensor::<4>::from_data(
                TensorData::new(self.image.to_vec(), [b, 3, self.height, self.width]),
                device,
            ),
            choose: Tensor::<2, Int>::from_data(
                TensorData::new(self.choose.to_vec(), [b, n]),
                device,
            ),
            scene_geo: f3(self.scene_geo, [b, n, 6]),
            model_geo: f3(self.model_geo, [b, m, 6]),
            model_rgb: f3(self.model_rgb, [b, m, 3]),
            classes: Tensor::<1, Int>::from_data(
                TensorData::new(self.classes.to_vec(), [b]),
                device,
            ),
            dropout_seed: None,
        }
    }
}

impl Batch {
    fn host_inputs(&self) -> HostInputs<'_> {
        HostInputs {
            batch: self.batch,
            height: self.height,
            width: self.width,
            n_points: self.n_points,
            m_points: self.m_points,
            image: &self.image,
            choose: &self.choose,
            scene_geo: &self.scene_geo,
            model_geo: &self.model_geo,
            model_rgb: &self.model_rgb,
            classes: &self.classes,
        }
    }

    /// Checks every vector length against the sizes, and every pixel index against the crop.
    pub fn validate(&self) -> Result<(), BatchError> {
        let (b, k) = (self.batch, self.k_points);
        let x = self.host_inputs();
        let [image, choose, scene_geo, model_geo, model_rgb] = x.lengths();
        first_mismatch(&[
            image,
            choose,
            scene_geo,
            model_geo,
            model_rgb,
            ("loss_points", self.loss_points.len(), b * k * 3),
            ("gt_rot", self.gt_rot.len(), b * 9),
            ("gt_trans", self.gt_trans.len(), b * 3),
            ("classes", self.classes.len(), b),
            ("adds", self.adds.len(), b),
            ("symmetries", self.symmetries.len(), b),
            ("batch", b.min(1), 1),
        ])?;
        x.check_choose()
    }

    /// Uploads the network's inputs to `device` (validating the batch first).
    pub fn to_inputs(&self, device: &Device) -> Result<BatchInputs, BatchError> {
        self.validate()?;
        Ok(self.host_inputs().upload(device))
    }
}

impl InstanceSample {
    /// Uploads this sample's network inputs to `device` as a batch of one (its class),
    /// checked and converted as [`Batch::to_inputs`] does.
    pub fn to_inputs(&self, device: &Device) -> Result<BatchInputs, BatchError> {
        let classes = [self.class as i64];
        let x = HostInputs {
            batch: 1,
            height: self.height,
            width: self.width,
            n_points: self.n_points(),
            m_points: self.m_points(),
            image: &self.image,
            choose: &self.choose,
            scene_geo: &self.scene_geo,
            model_geo: &self.model_geo,
            model_rgb: &self.model_rgb,
            classes: &classes,
        };
        first_mismatch(&x.lengths())?;
        x.check_choose()?;
        Ok(x.upload(device))
    }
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
            let r = unit_quat_wxyz_to_rows(std::array::from_fn(|j| (q[j] / ql) as f64))
                .map(|v| v as f32);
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
