//! The image branch: PSPNet on a batch-norm-free dilated ResNet-18, and the upsampling decoder
//! to a per-pixel embedding (estimator-spec §3.1).
//!
//! Input is a normalised crop [B, 3, H, W] with H and W multiples of 8; output is
//! [B, emb_dim, H, W]. This module computes features only: it must never gather points, touch
//! geometry or read files.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Initializer, PRelu, PReluConfig, PaddingConfig2d};
use burn::tensor::module::{adaptive_avg_pool2d, interpolate, max_pool2d};
use burn::tensor::ops::{InterpolateMode, InterpolateOptions, MaxPoolOptions};
use burn::tensor::{activation::relu, Device, Distribution, Tensor};

use super::config::ImageConfig;

/// He (fan-out) normal initialisation N(0, √(2/(k·k·C_out))) of the reference ResNet convs.
fn he_fan_out(k: usize, c_out: usize) -> Initializer {
    Initializer::Normal {
        mean: 0.0,
        std: (2.0 / (k * k * c_out) as f64).sqrt(),
    }
}

/// A bias-free ResNet convolution with symmetric padding `dilation·(k−1)/2`.
fn resnet_conv(
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    dilation: usize,
    device: &Device,
) -> Conv2d {
    let pad = dilation * (k - 1) / 2;
    Conv2dConfig::new([c_in, c_out], [k, k])
        .with_stride([stride, stride])
        .with_dilation([dilation, dilation])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(false)
        .with_initializer(he_fan_out(k, c_out))
        .init(device)
}

/// Channel-wise dropout (PyTorch's Dropout2d): whole feature maps are zeroed with probability
/// `prob` and the rest scaled by 1/(1−prob). Active only on an autodiff device.
#[derive(Module, Debug)]
pub struct Dropout2d {
    /// Drop probability; 0 disables the layer.
    pub prob: f64,
}

impl Dropout2d {
    /// Applies the dropout to [B, C, H, W].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        if self.prob <= 0.0 || !x.device().is_autodiff() {
            return x;
        }
        let [b, c, _, _] = x.dims();
        let keep = 1.0 - self.prob;
        let mask = Tensor::<4>::random([b, c, 1, 1], Distribution::Bernoulli(keep), &x.device());
        x * mask.mul_scalar(1.0 / keep)
    }
}

/// A ResNet BasicBlock without batch norm: conv3×3 → ReLU → conv3×3, plus the (1×1 conv)
/// shortcut, then ReLU.
#[derive(Module, Debug)]
pub struct BasicBlock {
    conv1: Conv2d,
    conv2: Conv2d,
    downsample: Option<Conv2d>,
}

impl BasicBlock {
    fn new(c_in: usize, c_out: usize, stride: usize, dilation: usize, device: &Device) -> Self {
        let downsample =
            (stride != 1 || c_in != c_out).then(|| resnet_conv(c_in, c_out, 1, stride, 1, device));
        Self {
            conv1: resnet_conv(c_in, c_out, 3, stride, dilation, device),
            conv2: resnet_conv(c_out, c_out, 3, 1, dilation, device),
            downsample,
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let residual = match &self.downsample {
            Some(d) => d.forward(x.clone()),
            None => x.clone(),
        };
        let y = relu(self.conv1.forward(x));
        relu(self.conv2.forward(y) + residual)
    }
}

/// One ResNet layer: its blocks in order.
#[derive(Module, Debug)]
pub struct ResLayer {
    blocks: Vec<BasicBlock>,
}

impl ResLayer {
    /// `dilation` applies to the blocks after the first (the first is dilation 1, as in the
    /// reference `_make_layer`).
    fn new(
        c_in: usize,
        c_out: usize,
        n: usize,
        stride: usize,
        dilation: usize,
        device: &Device,
    ) -> Self {
        let mut blocks = vec![BasicBlock::new(c_in, c_out, stride, 1, device)];
        for _ in 1..n {
            blocks.push(BasicBlock::new(c_out, c_out, 1, dilation, device));
        }
        Self { blocks }
    }

    fn forward(&self, mut x: Tensor<4>) -> Tensor<4> {
        for b in &self.blocks {
            x = b.forward(x);
        }
        x
    }
}

/// The dilated ResNet-18 trunk: output at H/8 with `widths[3]` channels.
#[derive(Module, Debug)]
pub struct ResnetTrunk {
    conv1: Conv2d,
    layer1: ResLayer,
    layer2: ResLayer,
    layer3: ResLayer,
    layer4: ResLayer,
}

impl ResnetTrunk {
    fn new(cfg: &ImageConfig, device: &Device) -> Self {
        let w = cfg.widths;
        let b = cfg.blocks;
        Self {
            conv1: resnet_conv(3, cfg.stem, 7, 2, 1, device),
            layer1: ResLayer::new(cfg.stem, w[0], b[0], 1, 1, device),
            layer2: ResLayer::new(w[0], w[1], b[1], 2, 1, device),
            layer3: ResLayer::new(w[1], w[2], b[2], 1, 2, device),
            layer4: ResLayer::new(w[2], w[3], b[3], 1, 4, device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = relu(self.conv1.forward(x));
        let x = max_pool2d(
            x,
            MaxPoolOptions::new([3, 3])
                .with_stride([2, 2])
                .with_padding([1, 1]),
        );
        let x = self.layer1.forward(x);
        let x = self.layer2.forward(x);
        let x = self.layer3.forward(x);
        self.layer4.forward(x)
    }
}

/// The pyramid pooling module: priors at each pooled size, upsampled (align_corners = false),
/// concatenated with the input, then a 1×1 bottleneck with bias and ReLU.
#[derive(Module, Debug)]
pub struct Psp {
    #[module(skip)]
    sizes: Vec<usize>,
    stages: Vec<Conv2d>,
    bottleneck: Conv2d,
}

impl Psp {
    fn new(c_in: usize, sizes: &[usize], c_out: usize, device: &Device) -> Self {
        let stages = sizes
            .iter()
            .map(|_| {
                Conv2dConfig::new([c_in, c_in], [1, 1])
                    .with_bias(false)
                    .init(device)
            })
            .collect();
        Self {
            sizes: sizes.to_vec(),
            stages,
            bottleneck: Conv2dConfig::new([c_in * (sizes.len() + 1), c_out], [1, 1]).init(device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [_, _, h, w] = x.dims();
        let mut priors: Vec<Tensor<4>> = self
            .sizes
            .iter()
            .zip(&self.stages)
            .map(|(&s, conv)| {
                let p = conv.forward(adaptive_avg_pool2d(x.clone(), [s, s]));
                interpolate(
                    p,
                    InterpolateOptions::new(InterpolateMode::Bilinear)
                        .with_align_corners(false)
                        .with_output_size([h, w]),
                )
            })
            .collect();
        priors.push(x);
        relu(self.bottleneck.forward(Tensor::cat(priors, 1)))
    }
}

/// ×2 bilinear upsampling (align_corners = true), 3×3 conv with bias, PReLU.
#[derive(Module, Debug)]
pub struct UpBlock {
    conv: Conv2d,
    act: PRelu,
}

impl UpBlock {
    fn new(c_in: usize, c_out: usize, device: &Device) -> Self {
        Self {
            conv: Conv2dConfig::new([c_in, c_out], [3, 3])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
            act: PReluConfig::new().init(device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [_, _, h, w] = x.dims();
        let x = interpolate(
            x,
            InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_align_corners(true)
                .with_output_size([2 * h, 2 * w]),
        );
        self.act.forward(self.conv.forward(x))
    }
}

/// The whole image branch ("ModifiedResnet"): [B, 3, H, W] → [B, emb_dim, H, W].
#[derive(Module, Debug)]
pub struct ImageBranch {
    /// Trunk, exposed for per-component parameter counts.
    pub trunk: ResnetTrunk,
    /// PSP module.
    pub psp: Psp,
    up_1: UpBlock,
    up_2: UpBlock,
    up_3: UpBlock,
    final_conv: Conv2d,
    drop_1: Dropout2d,
    drop_2: Dropout2d,
}

impl ImageBranch {
    /// Builds the branch with lazily initialised parameters.
    pub fn new(cfg: &ImageConfig, device: &Device) -> Self {
        let (p1, p2) = if cfg.dropout { (0.3, 0.15) } else { (0.0, 0.0) };
        Self {
            trunk: ResnetTrunk::new(cfg, device),
            psp: Psp::new(cfg.widths[3], &cfg.psp_sizes, cfg.psp_out, device),
            up_1: UpBlock::new(cfg.psp_out, cfg.up[0], device),
            up_2: UpBlock::new(cfg.up[0], cfg.up[1], device),
            up_3: UpBlock::new(cfg.up[1], cfg.up[2], device),
            final_conv: Conv2dConfig::new([cfg.up[2], cfg.emb_dim], [1, 1]).init(device),
            drop_1: Dropout2d { prob: p1 },
            drop_2: Dropout2d { prob: p2 },
        }
    }

    /// Parameters of the decoder (three up blocks and the final 1×1 conv).
    pub fn decoder_params(&self) -> usize {
        self.up_1.num_params()
            + self.up_2.num_params()
            + self.up_3.num_params()
            + self.final_conv.num_params()
    }

    /// Forward: `img` [B, 3, H, W], H and W multiples of 8 → [B, emb_dim, H, W].
    pub fn forward(&self, img: Tensor<4>) -> Tensor<4> {
        let f = self.trunk.forward(img);
        let p = self.psp.forward(f);
        let p = self.drop_1.forward(p);
        let p = self.up_1.forward(p);
        let p = self.drop_2.forward(p);
        let p = self.up_2.forward(p);
        let p = self.drop_2.forward(p);
        let p = self.up_3.forward(p);
        self.final_conv.forward(p)
    }
}
