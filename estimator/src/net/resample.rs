//! Bilinear resampling as matrix products, and the decoder's "upsample ×2 then 3×3 conv" as
//! matrix products at the input size.
//!
//! Bilinear resampling is separable and linear: out = A_h · X · A_wᵀ per channel, with A the
//! 1-D interpolation matrices. Written as two GEMMs it runs on the backend's fastest kernel
//! (flex's own `interpolate` is a scalar loop, ~15 ns per output value here) and autodiff gets
//! its backward for free. The weights follow PyTorch's `F.interpolate(mode="bilinear")` for both
//! `align_corners` settings, the same as burn's `interpolate`, which the tests compare against.
//!
//! This module only resamples and convolves feature maps: it must never hold parameters (the
//! caller passes its convolution's weight) or change what a layer computes (only how).

use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Tensor, TensorData};

/// Row-major [n_out, n_in] matrix of 1-D linear interpolation from `n_in` to `n_out` samples,
/// PyTorch's convention: with `align_corners` the end samples coincide (src = i·(n_in−1)/(n_out−1));
/// without, pixel centres are mapped (src = (i + ½)·n_in/n_out − ½, clamped at 0), the upper
/// neighbour clamped at the last sample.
pub fn linear_weights(n_in: usize, n_out: usize, align_corners: bool) -> Vec<f32> {
    let mut a = vec![0f32; n_out * n_in];
    if n_in == 0 {
        return a;
    }
    let ratio = if align_corners {
        (n_in as f64 - 1.0) / (n_out.max(1) - 1).max(1) as f64
    } else {
        n_in as f64 / n_out as f64
    };
    for i in 0..n_out {
        let src = if align_corners {
            i as f64 * ratio
        } else {
            (i as f64 + 0.5) * ratio - 0.5
        };
        let lo = src.floor().max(0.0) as usize;
        let lo = lo.min(n_in - 1);
        let hi = (lo + 1).min(n_in - 1);
        let f = (src - lo as f64).clamp(0.0, 1.0) as f32;
        a[i * n_in + lo] += 1.0 - f;
        a[i * n_in + hi] += f;
    }
    a
}

fn matrix(data: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data, [rows, cols]), device)
}

/// Transposes a row-major [rows, cols] matrix.
fn transposed(a: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0f32; a.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = a[r * cols + c];
        }
    }
    t
}

/// Bilinear resampling of `x` [B, C, H, W] to [B, C, out_h, out_w], as two GEMMs (along W, then
/// along H as a matrix product broadcast over B·C).
pub fn bilinear(x: Tensor<4>, out: [usize; 2], align_corners: bool) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    let [oh, ow] = out;
    let device = x.device();
    let aw_t = matrix(
        transposed(&linear_weights(w, ow, align_corners), ow, w),
        w,
        ow,
        &device,
    );
    let ah = matrix(linear_weights(h, oh, align_corners), oh, h, &device);
    let y = x.reshape([b * c * h, w]).matmul(aw_t); // [B·C·H, OW]
    let y = ah.unsqueeze::<3>().matmul(y.reshape([b * c, h, ow])); // [B·C, OH, OW]
    y.reshape([b, c, oh, ow])
}

/// Multiply-adds of [`bilinear`] on [B = 1, C, H, W] → [C, OH, OW].
pub fn bilinear_macs(c: usize, h: usize, w: usize, oh: usize, ow: usize) -> usize {
    c * h * w * ow + c * oh * h * ow
}

/// `conv3×3(up(x))` with zero padding 1 and no bias, where `up` is the ×2 bilinear upsampling
/// (`align_corners` as given), computed at the input size: `x` [B, C_in, h, w], `weight`
/// [C_out, C_in, 3, 3] → [B, C_out, 2h, 2w].
///
/// Upsampling is per channel and linear, so conv(up(x)) = Σ_k shift_k(up(W_k x)) over the nine
/// taps k = (kh, kw). The taps are applied at the input size as one 1×1 conv to 9·C_out
/// channels; a shifted upsampling is again a matrix (A with its rows moved by the tap offset,
/// zero rows where the shift leaves the image), so the three kw taps of a row collapse into one
/// GEMM along w against the stacked [A_w⁽⁰⁾ A_w⁽¹⁾ A_w⁽²⁾]ᵀ, and the three kh taps into one GEMM
/// along h. The same function as the literal form, float rounding aside.
pub fn up2_conv3x3(x: Tensor<4>, weight: Tensor<4>, align_corners: bool) -> Tensor<4> {
    let [b, c_in, h, w] = x.dims();
    let c_out = weight.dims()[0];
    let (oh, ow) = (2 * h, 2 * w);
    let device = x.device();
    // [C_out, C_in, 3, 3] → [3 (kh), 3 (kw), C_out, C_in] → [9·C_out, C_in, 1, 1].
    let w9 = weight
        .permute([2, 3, 0, 1])
        .reshape([9 * c_out, c_in, 1, 1]);
    let y = conv2d(x, w9, None, ConvOptions::new([1, 1], [0, 0], [1, 1], 1));
    // Along w: [B, kh, kw, C_out, h, w] → [B, kh, C_out, h, kw, w] → rows of 3w.
    let y = y
        .reshape([b * 3, 3, c_out, h, w])
        .permute([0, 2, 3, 1, 4])
        .reshape([b * 3 * c_out * h, 3 * w]);
    let wcat = matrix(
        stacked_shifts(w, ow, align_corners, true),
        3 * w,
        ow,
        &device,
    );
    let z = y.matmul(wcat); // [B·kh·C_out·h, OW]
                            // Along h: [B, kh, C_out, h, OW] → [B, C_out, kh, h, OW] → [B·C_out, 3h, OW].
    let z = z
        .reshape([b, 3, c_out, h, ow])
        .permute([0, 2, 1, 3, 4])
        .reshape([b * c_out, 3 * h, ow]);
    let hcat = matrix(
        stacked_shifts(h, oh, align_corners, false),
        oh,
        3 * h,
        &device,
    );
    hcat.unsqueeze::<3>().matmul(z).reshape([b, c_out, oh, ow])
}

/// Multiply-adds of [`up2_conv3x3`] on one instance.
pub fn up2_conv3x3_macs(c_in: usize, c_out: usize, h: usize, w: usize) -> usize {
    let (oh, ow) = (2 * h, 2 * w);
    9 * c_out * c_in * h * w + 3 * c_out * h * 3 * w * ow + c_out * oh * 3 * h * ow
}

/// The three shifted upsampling matrices of one axis side by side. Tap k ∈ {0, 1, 2} reads
/// output position o + k − 1 of the upsampled signal, so its matrix is A with row o taken from
/// row o + k − 1 (zero outside). `transpose_for_rhs`: the [3·n_in, n_out] right-hand factor
/// (row k·n_in + j, column o); otherwise the [n_out, 3·n_in] left-hand factor.
fn stacked_shifts(
    n_in: usize,
    n_out: usize,
    align_corners: bool,
    transpose_for_rhs: bool,
) -> Vec<f32> {
    let a = linear_weights(n_in, n_out, align_corners);
    let mut m = vec![0f32; 3 * n_in * n_out];
    for k in 0..3 {
        for o in 0..n_out {
            let Some(src) = (o + k).checked_sub(1).filter(|&s| s < n_out) else {
                continue;
            };
            for j in 0..n_in {
                let v = a[src * n_in + j];
                if transpose_for_rhs {
                    m[(k * n_in + j) * n_out + o] = v;
                } else {
                    m[o * 3 * n_in + k * n_in + j] = v;
                }
            }
        }
    }
    m
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::tensor::module::interpolate;
    use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
    use burn::tensor::Distribution;

    /// Largest |a − b| over the largest |b| (floored at 1e-6), for same-shape tensors; shared
    /// with the image branch's tests.
    pub(crate) fn max_rel_diff(a: Tensor<4>, b: Tensor<4>) -> f32 {
        assert_eq!(a.dims(), b.dims());
        let a = a.into_data().try_into_vec::<f32>().unwrap();
        let b = b.into_data().try_into_vec::<f32>().unwrap();
        let scale = b.iter().fold(1e-6f32, |m, v| m.max(v.abs()));
        a.iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs() / scale)
            .fold(0.0, f32::max)
    }

    fn reference_up(x: Tensor<4>, out: [usize; 2], align_corners: bool) -> Tensor<4> {
        interpolate(
            x,
            InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_align_corners(align_corners)
                .with_output_size(out),
        )
    }

    #[test]
    fn weights_rows_sum_to_one_and_ends_align() {
        for (n_in, n_out) in [(1, 4), (2, 4), (5, 10), (6, 20), (7, 3)] {
            for align in [false, true] {
                let a = linear_weights(n_in, n_out, align);
                for r in 0..n_out {
                    let s: f32 = a[r * n_in..(r + 1) * n_in].iter().sum();
                    assert!((s - 1.0).abs() < 1e-6, "{n_in}->{n_out} row {r}: {s}");
                }
                if align && n_out > 1 {
                    assert_eq!(a[0], 1.0);
                    assert_eq!(a[n_out * n_in - 1], 1.0);
                }
            }
        }
    }

    #[test]
    fn gemm_bilinear_equals_burn_interpolate() {
        let device = Device::flex();
        device.seed(11);
        let x = Tensor::<4>::random([2, 5, 6, 7], Distribution::Normal(0.0, 1.0), &device);
        for out in [[12, 14], [20, 9], [6, 7], [1, 3]] {
            for align in [false, true] {
                let d = max_rel_diff(
                    bilinear(x.clone(), out, align),
                    reference_up(x.clone(), out, align),
                );
                assert!(d < 1e-5, "{out:?} align {align}: relative difference {d}");
            }
        }
        // The PSP case: a pooled 1×1 or 2×2 prior to the feature size.
        let p = Tensor::<4>::random([1, 3, 1, 1], Distribution::Normal(0.0, 1.0), &device);
        let d = max_rel_diff(
            bilinear(p.clone(), [5, 4], false),
            reference_up(p, [5, 4], false),
        );
        assert!(d < 1e-6, "1×1 prior: {d}");
    }

    #[test]
    fn factored_up_conv_equals_upsample_then_conv() {
        let device = Device::flex();
        device.seed(12);
        for (c_in, c_out, h, w) in [(6, 4, 5, 7), (3, 8, 1, 2), (4, 2, 8, 3)] {
            let x = Tensor::<4>::random([2, c_in, h, w], Distribution::Normal(0.0, 1.0), &device);
            let wt =
                Tensor::<4>::random([c_out, c_in, 3, 3], Distribution::Normal(0.0, 1.0), &device);
            for align in [false, true] {
                let want = conv2d(
                    reference_up(x.clone(), [2 * h, 2 * w], align),
                    wt.clone(),
                    None,
                    ConvOptions::new([1, 1], [1, 1], [1, 1], 1),
                );
                let d = max_rel_diff(up2_conv3x3(x.clone(), wt.clone(), align), want);
                assert!(d < 1e-5, "{c_in}->{c_out} {h}x{w} align {align}: {d}");
            }
        }
    }

    #[test]
    fn factored_up_conv_has_the_same_gradient() {
        let device = Device::flex().autodiff();
        device.seed(13);
        let x = Tensor::<4>::random([1, 3, 4, 5], Distribution::Normal(0.0, 1.0), &device)
            .require_grad();
        let wt = Tensor::<4>::random([2, 3, 3, 3], Distribution::Normal(0.0, 1.0), &device)
            .require_grad();
        let g_fact = up2_conv3x3(x.clone(), wt.clone(), true)
            .square()
            .sum()
            .backward();
        let g_ref = conv2d(
            reference_up(x.clone(), [8, 10], true),
            wt.clone(),
            None,
            ConvOptions::new([1, 1], [1, 1], [1, 1], 1),
        )
        .square()
        .sum()
        .backward();
        let gx = |g: &_| x.grad(g).expect("x grad");
        let gw = |g: &_| wt.grad(g).expect("w grad");
        assert!(max_rel_diff(gx(&g_fact), gx(&g_ref)) < 1e-4);
        assert!(max_rel_diff(gw(&g_fact), gw(&g_ref)) < 1e-4);
    }
}
