//! BiCo-Net in burn: image branch, scene and model encoders, global features and the six
//! per-point heads (docs/estimator.md §3), backend-agnostic (the device picks the backend at run
//! time: `Device::flex()` on the CPU, `.autodiff()` for training).
//!
//! Everything here works in the centred camera frame of §2.5 (metres) and the model frame; it
//! never adds the centroid back, never samples points and never reads files (checkpoints are in
//! [`checkpoint`]).

pub mod checkpoint;
pub mod config;
pub mod heads;
pub mod image;
pub mod points;
pub mod resample;

use burn::module::Module;
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::sample::BatchInputs;

pub use checkpoint::{load_checkpoint, save_checkpoint, Checkpoint, CheckpointError};
pub use config::{BicoNetConfig, EncoderConfig, ImageConfig, InputScale};
use heads::{l2_normalise, Head};
use image::ImageBranch;
use points::{GlobalFeat, PointEncoder};

/// What the network predicts for one batch, all per point, in metres.
#[derive(Debug, Clone)]
pub struct BicoOutput {
    /// BCM-S: each scene point's coordinates in the model frame, [B, N, 3].
    pub bcm_s_coords: Tensor<3>,
    /// BCM-S: each scene point's unit normal in the model frame, [B, N, 3].
    pub bcm_s_normals: Tensor<3>,
    /// BCM-M: each model point's coordinates in the centred camera frame, [B, M, 3].
    pub bcm_m_coords: Tensor<3>,
    /// BCM-M: each model point's unit normal in the camera frame, [B, M, 3].
    pub bcm_m_normals: Tensor<3>,
    /// PoseReg: one unit quaternion (w, x, y, z) per scene point, [B, N, 4].
    pub pose_quat: Tensor<3>,
    /// PoseReg: per-point translation offset Δ_i, [B, N, 3]; the hypothesis is t_i = p_i + Δ_i
    /// in the centred camera frame (p_i the centred scene point).
    pub pose_trans: Tensor<3>,
}

/// The whole network.
#[derive(Module, Debug)]
pub struct BicoNet {
    /// Image branch (public for per-component parameter counts).
    pub cnn: ImageBranch,
    /// Scene encoder → F^S.
    pub feat: PointEncoder,
    /// Model encoder → F^M.
    pub modelfeat: PointEncoder,
    /// g^S.
    pub global_s: GlobalFeat,
    /// p^S.
    pub pose_s: GlobalFeat,
    /// g^M.
    pub global_m: GlobalFeat,
    head_m: Head,
    head_n: Head,
    head_r: Head,
    head_t: Head,
    head_a: Head,
    head_b: Head,
    #[module(skip)]
    config: BicoNetConfig,
}

impl BicoNet {
    /// Builds the network with lazily initialised parameters (drawn from the device's RNG on
    /// first use: seed it with `device.seed(s)` for reproducible weights).
    pub fn new(config: &BicoNetConfig, device: &Device) -> Self {
        let c = config;
        let (fs, fm) = (c.scene.out, c.model.out);
        let bcm_s_in = fs + c.global_s[1];
        let pose_in = fs + c.global_m[1] + c.pose_s[1];
        let bcm_m_in = fm + c.pose_s[1];
        let k = if c.class_agnostic { 1 } else { c.n_classes };
        Self {
            cnn: ImageBranch::new(&c.image, device),
            feat: PointEncoder::new(&c.scene, 6, c.image.emb_dim, c.norm, device),
            modelfeat: PointEncoder::new(&c.model, 6, 3, c.norm, device),
            global_s: GlobalFeat::new(fs, c.global_s, c.norm, device),
            pose_s: GlobalFeat::new(fs, c.pose_s, c.norm, device),
            global_m: GlobalFeat::new(fm, c.global_m, c.norm, device),
            head_m: Head::new(bcm_s_in, c.head, 3, k, c.norm, device),
            head_n: Head::new(bcm_s_in, c.head, 3, k, c.norm, device),
            head_r: Head::new(pose_in, c.head, 4, k, c.norm, device),
            head_t: Head::new(pose_in, c.head, 3, k, c.norm, device),
            head_a: Head::new(bcm_m_in, c.head, 3, k, c.norm, device),
            head_b: Head::new(bcm_m_in, c.head, 3, k, c.norm, device),
            config: config.clone(),
        }
    }

    /// The configuration this network was built from.
    pub fn config(&self) -> &BicoNetConfig {
        &self.config
    }

    /// Parameters of the six heads together.
    pub fn head_params(&self) -> usize {
        self.head_m.num_params()
            + self.head_n.num_params()
            + self.head_r.num_params()
            + self.head_t.num_params()
            + self.head_a.num_params()
            + self.head_b.num_params()
    }

    /// Forward pass for single-class models (class 0 for every instance).
    ///
    /// `img` [B, 3, H, W] normalised crop (H, W multiples of 8); `choose` [B, N] row-major pixel
    /// indices into H·W; `scene_geo` [B, N, 6] centred xyz (m) + normal; `model_geo` [B, M, 6]
    /// CAD xyz (m) + normal; `model_rgb` [B, M, 3] in [0, 1].
    pub fn forward(
        &self,
        img: Tensor<4>,
        choose: Tensor<2, Int>,
        scene_geo: Tensor<3>,
        model_geo: Tensor<3>,
        model_rgb: Tensor<3>,
    ) -> BicoOutput {
        let b = img.dims()[0];
        let device = img.device();
        let classes = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64; b], [b]), &device);
        self.forward_classes(img, choose, scene_geo, model_geo, model_rgb, classes)
    }

    /// Forward pass on a batch's uploaded inputs ([`crate::sample::Batch::to_inputs`],
    /// [`crate::sample::InstanceSample::to_inputs`]), each instance with its class.
    pub fn forward_inputs(&self, x: BatchInputs) -> BicoOutput {
        let s = self.config.geo_scale;
        let col = gather_pixels(self.cnn.forward_seeded(x.image, x.dropout_seed), x.choose);
        let f_s = self.feat.forward(scale_xyz(x.scene_geo, s), col);
        let f_m = self
            .modelfeat
            .forward(scale_xyz(x.model_geo, s), x.model_rgb);
        let globals = self.global_features(&f_s, &f_m);
        let mut out = self.heads(f_s, f_m, globals, &x.classes);
        if s != 1.0 {
            out.bcm_s_coords = out.bcm_s_coords.div_scalar(s);
            out.bcm_m_coords = out.bcm_m_coords.div_scalar(s);
            out.pose_trans = out.pose_trans.div_scalar(s);
        }
        out
    }

    /// Forward pass selecting each instance's class in the heads: `classes` [B], 0-based,
    /// each < `n_classes`. Other inputs as in [`BicoNet::forward`].
    pub fn forward_classes(
        &self,
        img: Tensor<4>,
        choose: Tensor<2, Int>,
        scene_geo: Tensor<3>,
        model_geo: Tensor<3>,
        model_rgb: Tensor<3>,
        classes: Tensor<1, Int>,
    ) -> BicoOutput {
        self.forward_inputs(BatchInputs {
            image: img,
            choose,
            scene_geo,
            model_geo,
            model_rgb,
            classes,
            dropout_seed: None,
        })
    }

    /// The pooled global features (g^S, p^S, g^M), each [B, 1, C], from F^S [B, N, C_s] and
    /// F^M [B, M, C_m].
    pub fn global_features(&self, f_s: &Tensor<3>, f_m: &Tensor<3>) -> GlobalFeatures {
        GlobalFeatures {
            g_s: self.global_s.forward(f_s.clone()),
            p_s: self.pose_s.forward(f_s.clone()),
            g_m: self.global_m.forward(f_m.clone()),
        }
    }

    /// The six heads on `[F^S, g^S]` (BCM-S), `[F^S, g^M, p^S]` (PoseReg) and `[F^M, p^S]`
    /// (BCM-M), each pooled feature broadcast over the points. The broadcast halves are never
    /// materialised: each head's first layer applies its global weight rows once per instance
    /// (see [`Head::forward_local_global`]), the same function as the concatenation.
    pub fn heads(
        &self,
        f_s: Tensor<3>,
        f_m: Tensor<3>,
        g: GlobalFeatures,
        classes: &Tensor<1, Int>,
    ) -> BicoOutput {
        let g_r = Tensor::cat(vec![g.g_m, g.p_s.clone()], 2);
        BicoOutput {
            bcm_s_coords: self
                .head_m
                .forward_local_global(f_s.clone(), g.g_s.clone(), classes),
            bcm_s_normals: l2_normalise(self.head_n.forward_local_global(
                f_s.clone(),
                g.g_s,
                classes,
            )),
            pose_quat: l2_normalise(self.head_r.forward_local_global(
                f_s.clone(),
                g_r.clone(),
                classes,
            )),
            pose_trans: self.head_t.forward_local_global(f_s, g_r, classes),
            bcm_m_coords: self
                .head_a
                .forward_local_global(f_m.clone(), g.p_s.clone(), classes),
            bcm_m_normals: l2_normalise(self.head_b.forward_local_global(f_m, g.p_s, classes)),
        }
    }
}

/// The pooled global features of one batch, each [B, 1, C].
#[derive(Debug, Clone)]
pub struct GlobalFeatures {
    /// g^S (BCM-S context).
    pub g_s: Tensor<3>,
    /// p^S (pose feature, used by PoseReg and BCM-M).
    pub p_s: Tensor<3>,
    /// g^M (model context, used by PoseReg).
    pub g_m: Tensor<3>,
}

/// `geo` [B, P, 6] (xyz + normal) with xyz multiplied by `s` (unchanged for 1).
fn scale_xyz(geo: Tensor<3>, s: f32) -> Tensor<3> {
    if s == 1.0 {
        return geo;
    }
    let xyz = geo.clone().narrow(2, 0, 3).mul_scalar(s);
    Tensor::cat(vec![xyz, geo.narrow(2, 3, 3)], 2)
}

/// Picks each scene point's pixel embedding: `emb` [B, E, H, W], `choose` [B, N] row-major
/// pixel indices into H·W → [B, N, E].
pub fn gather_pixels(emb: Tensor<4>, choose: Tensor<2, Int>) -> Tensor<3> {
    let [b, e, h, w] = emb.dims();
    let n = choose.dims()[1];
    let emb = emb.reshape([b, e, h * w]).swap_dims(1, 2);
    let idx = choose.unsqueeze_dim::<3>(2).expand([b, n, e]);
    emb.gather(1, idx)
}

#[cfg(test)]
mod tests;
