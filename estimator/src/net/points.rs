//! Per-point encoders (DenseFusion `PoseNetFeat` with conv5, BiCo-Net `ModelFeat`) and the pooled
//! global features g^S, p^S, g^M (docs/estimator.md §3.2–§3.4).
//!
//! Every per-point layer is a `Linear` on [B, P, C] (the same function as a kernel-1 Conv1d, and
//! 2.3× faster on flex). Global features are returned pooled, [B, 1, C], and broadcast by the
//! caller. This module must never depend on the image or on point counts fixed at build time.

use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::module::linear;
use burn::tensor::{activation::relu, Device, Tensor};

use super::config::EncoderConfig;

/// A per-point linear layer (kernel-1 convolution with bias).
pub(crate) fn pp(c_in: usize, c_out: usize, device: &Device) -> Linear {
    LinearConfig::new(c_in, c_out).init(device)
}

/// Per-point layer normalisation of each hidden layer (`BicoNetConfig::norm`): one
/// [`LayerNorm`] per listed width, or none.
pub(crate) fn norms(widths: &[usize], on: bool, device: &Device) -> Option<Vec<LayerNorm>> {
    on.then(|| {
        widths
            .iter()
            .map(|&w| LayerNormConfig::new(w).init(device))
            .collect()
    })
}

/// ReLU of `x`, layer-normalised first when `norms` holds layer `i`'s normalisation.
pub(crate) fn act(norms: &Option<Vec<LayerNorm>>, i: usize, x: Tensor<3>) -> Tensor<3> {
    match norms {
        Some(n) => relu(n[i].forward(x)),
        None => relu(x),
    }
}

/// Broadcasts a pooled [B, 1, C] feature to [B, P, C] (the reference's `repeat`).
#[cfg(test)]
pub(crate) fn spread(g: Tensor<3>, p: usize) -> Tensor<3> {
    let [b, _, c] = g.dims();
    g.expand([b, p, c])
}

/// `layer` applied to the per-point concatenation `[local, spread(global, P)]` without building
/// it: `local` [B, P, C_l], `global` [B, 1, C_g], C_l + C_g = the layer's input width →
/// [B, P, out]. The weight rows of the global channels are applied once per instance
/// (W_g·g + b, [B, 1, out]) and broadcast: the same function as the concatenation, summed in
/// another order (differences at float rounding only), at C_l/(C_l + C_g) of the cost.
pub(crate) fn linear_local_global(
    layer: &Linear,
    local: Tensor<3>,
    global: Tensor<3>,
) -> Tensor<3> {
    let w = layer.weight.val();
    let [d_in, d_out] = w.dims();
    let c_l = local.dims()[2];
    let w_local = w.clone().slice([0..c_l, 0..d_out]);
    let w_global = w.slice([c_l..d_in, 0..d_out]);
    let g = linear(global, w_global, layer.bias.as_ref().map(|b| b.val()));
    linear(local, w_local, None) + g
}

/// Dense fusion of a geometry path and a colour path, then a global pooled branch and conv5.
#[derive(Module, Debug)]
pub struct PointEncoder {
    conv1: Linear,
    conv2: Linear,
    e_conv1: Linear,
    e_conv2: Linear,
    conv3: Linear,
    conv4: Linear,
    conv5: Linear,
    norm: Option<Vec<LayerNorm>>,
}

impl PointEncoder {
    /// `geo_in` geometry channels (6: xyz + normal), `col_in` colour channels (the 32-d image
    /// embedding for the scene, 3 raw RGB channels for the model); `norm`: layer-normalise
    /// every hidden layer.
    pub fn new(
        cfg: &EncoderConfig,
        geo_in: usize,
        col_in: usize,
        norm: bool,
        device: &Device,
    ) -> Self {
        let widths = [cfg.c1, cfg.c2, cfg.c1, cfg.c2, cfg.g1, cfg.g2, cfg.out];
        Self {
            norm: norms(&widths, norm, device),
            conv1: pp(geo_in, cfg.c1, device),
            conv2: pp(cfg.c1, cfg.c2, device),
            e_conv1: pp(col_in, cfg.c1, device),
            e_conv2: pp(cfg.c1, cfg.c2, device),
            conv3: pp(2 * cfg.c2, cfg.g1, device),
            conv4: pp(cfg.g1, cfg.g2, device),
            conv5: pp(cfg.fused(), cfg.out, device),
        }
    }

    /// `geo` [B, P, geo_in], `col` [B, P, col_in] → per-point feature [B, P, out].
    pub fn forward(&self, geo: Tensor<3>, col: Tensor<3>) -> Tensor<3> {
        let n = &self.norm;
        let x = act(n, 0, self.conv1.forward(geo));
        let e = act(n, 2, self.e_conv1.forward(col));
        let pf1 = Tensor::cat(vec![x.clone(), e.clone()], 2);
        let x = act(n, 1, self.conv2.forward(x));
        let e = act(n, 3, self.e_conv2.forward(e));
        let pf2 = Tensor::cat(vec![x, e], 2);
        let g = act(n, 4, self.conv3.forward(pf2.clone()));
        let g = act(n, 5, self.conv4.forward(g)).mean_dim(1);
        // conv5 on [pf1, pf2, spread(g)] with the pooled part applied once.
        let local = Tensor::cat(vec![pf1, pf2], 2);
        act(n, 6, linear_local_global(&self.conv5, local, g))
    }

    /// The literal reference formulation of [`PointEncoder::forward`] (conv5 on the explicit
    /// concatenation), kept to test the factored form against.
    #[cfg(test)]
    pub(crate) fn forward_concat(&self, geo: Tensor<3>, col: Tensor<3>) -> Tensor<3> {
        let p = geo.dims()[1];
        let n = &self.norm;
        let x = act(n, 0, self.conv1.forward(geo));
        let e = act(n, 2, self.e_conv1.forward(col));
        let pf1 = Tensor::cat(vec![x.clone(), e.clone()], 2);
        let x = act(n, 1, self.conv2.forward(x));
        let e = act(n, 3, self.e_conv2.forward(e));
        let pf2 = Tensor::cat(vec![x, e], 2);
        let g = act(n, 4, self.conv3.forward(pf2.clone()));
        let g = act(n, 5, self.conv4.forward(g)).mean_dim(1);
        let fused = Tensor::cat(vec![pf1, pf2, spread(g, p)], 2);
        act(n, 6, self.conv5.forward(fused))
    }
}

/// Two per-point layers with ReLU, then mean pooling over the points: [B, P, C] → [B, 1, C2].
#[derive(Module, Debug)]
pub struct GlobalFeat {
    l1: Linear,
    l2: Linear,
    norm: Option<Vec<LayerNorm>>,
}

impl GlobalFeat {
    /// `c_in` → widths[0] → widths[1]; `norm`: layer-normalise both layers (before pooling).
    pub fn new(c_in: usize, widths: [usize; 2], norm: bool, device: &Device) -> Self {
        Self {
            l1: pp(c_in, widths[0], device),
            l2: pp(widths[0], widths[1], device),
            norm: norms(&widths, norm, device),
        }
    }

    /// Pooled global feature [B, 1, widths[1]].
    pub fn forward(&self, f: Tensor<3>) -> Tensor<3> {
        let n = &self.norm;
        act(n, 1, self.l2.forward(act(n, 0, self.l1.forward(f)))).mean_dim(1)
    }
}
