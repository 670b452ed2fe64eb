//! The per-point output heads (docs/estimator.md §3.5): a 4-layer MLP per output, with C·n_classes
//! outputs of which the instance's class is selected (channel index obj·C + c).
//!
//! Heads only map features to raw outputs; normalisation of quaternions and normals is done by
//! the caller. This module must never read targets or compute losses.

use burn::module::Module;
use burn::nn::{LayerNorm, Linear};
use burn::tensor::{Device, Int, Tensor};

use super::points::{act, linear_local_global, norms, pp};

/// in → h0 (ReLU) → h1 (ReLU) → h2 (ReLU) → C·n_classes (linear), per point.
#[derive(Module, Debug)]
pub struct Head {
    l1: Linear,
    l2: Linear,
    l3: Linear,
    l4: Linear,
    norm: Option<Vec<LayerNorm>>,
    #[module(skip)]
    c: usize,
    #[module(skip)]
    n_classes: usize,
}

impl Head {
    /// A head reading `c_in` channels and predicting `c` values per point and class;
    /// `norm`: layer-normalise the three hidden layers.
    pub fn new(
        c_in: usize,
        hidden: [usize; 3],
        c: usize,
        n_classes: usize,
        norm: bool,
        device: &Device,
    ) -> Self {
        Self {
            norm: norms(&hidden, norm, device),
            l1: pp(c_in, hidden[0], device),
            l2: pp(hidden[0], hidden[1], device),
            l3: pp(hidden[1], hidden[2], device),
            l4: pp(hidden[2], c * n_classes, device),
            c,
            n_classes,
        }
    }

    /// `x` [B, P, c_in], `classes` [B] (0-based class index per instance) → [B, P, C].
    pub fn forward(&self, x: Tensor<3>, classes: &Tensor<1, Int>) -> Tensor<3> {
        self.rest(act(&self.norm, 0, self.l1.forward(x)), classes)
    }

    /// The same head on the input `[local, spread(global, P)]` without building it: `local`
    /// [B, P, C_l] per-point features, `global` [B, 1, C_g] pooled features with
    /// C_l + C_g = c_in (the first layer's global rows are applied once per instance).
    pub fn forward_local_global(
        &self,
        local: Tensor<3>,
        global: Tensor<3>,
        classes: &Tensor<1, Int>,
    ) -> Tensor<3> {
        let y = linear_local_global(&self.l1, local, global);
        self.rest(act(&self.norm, 0, y), classes)
    }

    /// Layers 2..4 and the class selection, from the first layer's activation.
    fn rest(&self, y: Tensor<3>, classes: &Tensor<1, Int>) -> Tensor<3> {
        let y = act(&self.norm, 1, self.l2.forward(y));
        let y = act(&self.norm, 2, self.l3.forward(y));
        let y = self.l4.forward(y);
        if self.n_classes == 1 {
            return y;
        }
        let [b, p, _] = y.dims();
        let y = y.reshape([b, p, self.n_classes, self.c]);
        let idx = classes
            .clone()
            .reshape([b, 1, 1, 1])
            .expand([b, p, 1, self.c]);
        y.gather(2, idx).reshape([b, p, self.c])
    }
}

/// Divides each row of [B, P, C] by its L2 norm (floored at 1e-12 so a zero row gives zeros,
/// not NaN; the reference divides without ε).
pub fn l2_normalise(x: Tensor<3>) -> Tensor<3> {
    let n = x.clone().square().sum_dim(2).sqrt().clamp_min(1e-12);
    x / n
}
