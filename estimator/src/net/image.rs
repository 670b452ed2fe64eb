//! The image branch: PSPNet on a batch-norm-free dilated ResNet-18, and the upsampling decoder
//! to a per-pixel embedding (docs/estimator.md §3.1).
//!
//! Input is a normalised crop [B, 3, H, W] with H and W multiples of 8; output is
//! [B, emb_dim, H, W]. This module computes features only: it must never gather points, touch
//! geometry or read files.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Initializer, PRelu, PReluConfig, PaddingConfig2d};
use burn::tensor::module::{adaptive_avg_pool2d, conv2d, max_pool2d};
use burn::tensor::ops::{ConvOptions, MaxPoolOptions};
use burn::tensor::{activation::relu, Device, Distribution, Tensor, TensorData};
#[cfg(test)]
use burn::tensor::{
    module::interpolate,
    ops::{InterpolateMode, InterpolateOptions},
};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{ImageConfig, InputScale};
use super::resample;
use crate::sample::{IMAGENET_MEAN, IMAGENET_STD};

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
/// `prob` and the rest scaled by 1/(1−prob). Active only on an autodiff device. With a seed the
/// mask is drawn on the host from ChaCha8 (so micro-batches trained on separate threads draw
/// reproducible masks); without one from the device's global RNG.
#[derive(Module, Debug)]
pub struct Dropout2d {
    /// Drop probability; 0 disables the layer.
    pub prob: f64,
}

impl Dropout2d {
    /// Applies the dropout to [B, C, H, W].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.forward_seeded(x, None)
    }

    /// Applies the dropout to [B, C, H, W], the mask from `seed` when given.
    pub fn forward_seeded(&self, x: Tensor<4>, seed: Option<u64>) -> Tensor<4> {
        if self.prob <= 0.0 || !x.device().is_autodiff() {
            return x;
        }
        let [b, c, _, _] = x.dims();
        let keep = 1.0 - self.prob;
        let mask = match seed {
            Some(seed) => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let v: Vec<f32> = (0..b * c)
                    .map(|_| f32::from(u8::from(rng.random::<f64>() < keep)))
                    .collect();
                Tensor::<4>::from_data(TensorData::new(v, [b, c, 1, 1]), &x.device())
            }
            None => Tensor::<4>::random([b, c, 1, 1], Distribution::Bernoulli(keep), &x.device()),
        };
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

    /// [B, 3, H, W] → [B, widths[3], H/8, W/8].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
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

    /// [B, C, h, w] → [B, psp_out, h, w].
    ///
    /// The bottleneck is linear and bilinear upsampling acts on each channel alone, so the
    /// bottleneck's weight block of each prior is applied at the pooled size (≤ 6×6) and the
    /// result upsampled: the same function as upsampling the priors, concatenating and
    /// convolving (float rounding aside), without the 1×1 convolution over the
    /// (sizes + 1)·C-channel concatenation at full size.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [_, c, h, w] = x.dims();
        let wb = self.bottleneck.weight.val();
        let c_out = wb.dims()[0];
        let block = |i: usize| wb.clone().slice([0..c_out, i * c..(i + 1) * c, 0..1, 0..1]);
        let k = self.sizes.len();
        let one = || ConvOptions::new([1, 1], [0, 0], [1, 1], 1);
        let mut y = conv2d(
            x.clone(),
            block(k),
            self.bottleneck.bias.as_ref().map(|b| b.val()),
            one(),
        );
        for (i, (&s, stage)) in self.sizes.iter().zip(&self.stages).enumerate() {
            let p = stage.forward(adaptive_avg_pool2d(x.clone(), [s, s]));
            let q = conv2d(p, block(i), None, one());
            y = y + resample::bilinear(q, [h, w], false);
        }
        relu(y)
    }

    /// The literal formulation (upsample the priors, concatenate, 1×1 bottleneck), kept to
    /// test [`Psp::forward`] against.
    #[cfg(test)]
    pub(crate) fn forward_concat(&self, x: Tensor<4>) -> Tensor<4> {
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

    /// Whether [`UpBlock::forward`] uses [`resample::up2_conv3x3`] (the taps applied at the
    /// input size) rather than upsampling first and convolving at the output size: whichever
    /// costs less, counting multiply-adds with the 3×3 convolution's weighted 3/2 (flex's
    /// im2col convolution reaches about 2/3 of a plain GEMM's rate here: 24.6 ms for the direct
    /// 64 → 64 block at 160 px against 18.7 ms factored, `examples/upsample_paths.rs`). In `paper` all
    /// three blocks take the factored path; the choice changes only the speed, never the
    /// function.
    fn taps_first(&self, h: usize, w: usize) -> bool {
        let [c_out, c_in, _, _] = self.conv.weight.shape().dims();
        let conv = 9 * c_in * c_out * 4 * h * w;
        let direct = conv + conv / 2 + resample::bilinear_macs(c_in, h, w, 2 * h, 2 * w);
        resample::up2_conv3x3_macs(c_in, c_out, h, w) < direct
    }

    /// ×2 upsampling, 3×3 conv (padding 1, bias), PReLU, in the cheaper of the two exact forms
    /// (see [`UpBlock::taps_first`]).
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [_, _, h, w] = x.dims();
        let y = if self.taps_first(h, w) {
            let y = resample::up2_conv3x3(x, self.conv.weight.val(), true);
            match &self.conv.bias {
                Some(bias) => {
                    let c_out = bias.dims()[0];
                    y + bias.val().reshape([1, c_out, 1, 1])
                }
                None => y,
            }
        } else {
            self.conv
                .forward(resample::bilinear(x, [2 * h, 2 * w], true))
        };
        self.act.forward(y)
    }

    /// The literal formulation (burn's `interpolate`, then the 3×3 convolution), kept to test
    /// [`UpBlock::forward`] against.
    #[cfg(test)]
    fn forward_direct(&self, x: Tensor<4>) -> Tensor<4> {
        let [_, _, h, w] = x.dims();
        let up = interpolate(
            x,
            InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_align_corners(true)
                .with_output_size([2 * h, 2 * w]),
        );
        self.act.forward(self.conv.forward(up))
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
    #[module(skip)]
    input_scale: InputScale,
    #[module(skip)]
    emb_norm: bool,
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
            input_scale: cfg.input_scale,
            emb_norm: cfg.emb_norm,
        }
    }

    /// Parameters of the decoder (three up blocks and the final 1×1 conv).
    pub fn decoder_params(&self) -> usize {
        self.up_1.num_params()
            + self.up_2.num_params()
            + self.up_3.num_params()
            + self.final_conv.num_params()
    }

    /// Forward: `img` [B, 3, H, W] (the crop normalised as in
    /// [`crate::sample::normalise`]), H and W multiples of 8 → [B, emb_dim, H, W].
    pub fn forward(&self, img: Tensor<4>) -> Tensor<4> {
        self.forward_seeded(img, None)
    }

    /// [`ImageBranch::forward`] with the dropout masks drawn from `dropout_seed` when given.
    pub fn forward_seeded(&self, img: Tensor<4>, dropout_seed: Option<u64>) -> Tensor<4> {
        let f = self.trunk.forward(self.scale_input(img));
        self.decode_seeded(self.psp.forward(f), dropout_seed)
    }

    /// The crop as the first convolution sees it: unchanged for [`InputScale::Unit`]; for
    /// [`InputScale::Reference`] the reference's (x − μ)/σ on 0–255 values, obtained from the
    /// sample's (x/255 − μ)/σ as 255·u + 254·μ/σ per channel.
    pub fn scale_input(&self, img: Tensor<4>) -> Tensor<4> {
        match self.input_scale {
            InputScale::Unit => img,
            InputScale::Reference => {
                let off: Vec<f32> = (0..3)
                    .map(|c| 254.0 * IMAGENET_MEAN[c] / IMAGENET_STD[c])
                    .collect();
                let off = Tensor::<4>::from_data(TensorData::new(off, [1, 3, 1, 1]), &img.device());
                img.mul_scalar(255.0) + off
            }
        }
    }

    /// The decoder: dropout, three ×2 up blocks and the final 1×1 conv, from the PSP output
    /// [B, psp_out, H/8, W/8] → [B, emb_dim, H, W].
    pub fn decode(&self, p: Tensor<4>) -> Tensor<4> {
        self.decode_seeded(p, None)
    }

    /// [`ImageBranch::decode`] with the three dropout masks drawn from `seed` when given.
    fn decode_seeded(&self, p: Tensor<4>, seed: Option<u64>) -> Tensor<4> {
        let nth = |k: u64| seed.map(|s| s ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let p = self.drop_1.forward_seeded(p, nth(1));
        let p = self.up_1.forward(p);
        let p = self.drop_2.forward_seeded(p, nth(2));
        let p = self.up_2.forward(p);
        let p = self.drop_2.forward_seeded(p, nth(3));
        let p = self.up_3.forward(p);
        let e = self.final_conv.forward(p);
        if self.emb_norm {
            standardise_channels(e)
        } else {
            e
        }
    }
}

/// Each channel of [B, C, H, W] minus its mean over the H·W pixels, divided by its standard
/// deviation there (ε = 1e-5 under the square root): instance normalisation without affine
/// parameters.
pub fn standardise_channels(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    let flat = x.reshape([b, c, h * w]);
    let mean = flat.clone().mean_dim(2);
    let centred = flat - mean;
    let var = centred.clone().square().mean_dim(2);
    (centred / var.add_scalar(1e-5).sqrt()).reshape([b, c, h, w])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::resample::tests::max_rel_diff;

    #[test]
    fn up_blocks_equal_upsample_then_conv_on_both_paths() {
        let device = Device::flex();
        device.seed(3);
        // (C_in, C_out, h, w, factored?): odd sizes check the borders.
        for (c_in, c_out, h, w, factored) in [(64, 4, 5, 7, true), (2, 3, 40, 38, false)] {
            let block = UpBlock::new(c_in, c_out, &device);
            assert_eq!(
                block.taps_first(h, w),
                factored,
                "{c_in}->{c_out} at {h}x{w}"
            );
            let x = Tensor::<4>::random([2, c_in, h, w], Distribution::Normal(0.0, 1.0), &device);
            let d = max_rel_diff(block.forward(x.clone()), block.forward_direct(x));
            assert!(d < 1e-5, "{c_in}->{c_out}: relative difference {d}");
        }
    }

    #[test]
    fn paper_decoder_factors_every_block() {
        let device = Device::flex();
        let cfg = crate::net::BicoNetConfig::paper(1).image;
        let b = ImageBranch::new(&cfg, &device);
        // 160 px crop: the PSP output is 20×20.
        assert!(b.up_1.taps_first(20, 20));
        assert!(b.up_2.taps_first(40, 40));
        assert!(b.up_3.taps_first(80, 80));
    }

    #[test]
    fn factored_psp_equals_upsample_concat_bottleneck() {
        let device = Device::flex();
        device.seed(4);
        let psp = Psp::new(12, &[1, 2, 3, 6], 20, &device);
        let x = Tensor::<4>::random([2, 12, 7, 9], Distribution::Uniform(0.0, 2.0), &device);
        let d = max_rel_diff(psp.forward(x.clone()), psp.forward_concat(x));
        assert!(d < 1e-5, "relative difference {d}");
    }
}
