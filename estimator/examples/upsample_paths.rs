//! Times the decoder's "×2 bilinear upsample, then 3×3 conv" at the `paper` block sizes three
//! ways: burn's `interpolate` + conv (the literal form), the GEMM upsampling + conv (the direct
//! path) and the factored taps-first form (`resample::up2_conv3x3`); and the PSP priors' upsampling
//! by `interpolate` against the GEMM form. Best of 7, interleaved so both see the same load.
//! A measuring tool only: prints, asserts nothing.
//!
//! Run: `cargo run --release -p bico-estimator --example upsample_paths`

use std::time::Instant;

use bico_estimator::net::resample;
use burn::tensor::module::{conv2d, interpolate};
use burn::tensor::ops::{ConvOptions, InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Distribution, Tensor};

fn once<F: FnMut() -> Tensor<4>>(f: &mut F) -> f64 {
    let t0 = Instant::now();
    let _ = f().sum().into_scalar::<f32>();
    t0.elapsed().as_secs_f64() * 1e3
}

fn best(fs: &mut [&mut dyn FnMut() -> Tensor<4>]) -> Vec<f64> {
    let mut t = vec![f64::MAX; fs.len()];
    for f in fs.iter_mut() {
        once(f);
    }
    for _ in 0..7 {
        for (i, f) in fs.iter_mut().enumerate() {
            t[i] = t[i].min(once(f));
        }
    }
    t
}

fn up(x: Tensor<4>, out: [usize; 2], align: bool) -> Tensor<4> {
    interpolate(
        x,
        InterpolateOptions::new(InterpolateMode::Bilinear)
            .with_align_corners(align)
            .with_output_size(out),
    )
}

fn main() {
    let dev = Device::flex();
    dev.seed(1);
    let c3 = || ConvOptions::new([1, 1], [1, 1], [1, 1], 1);
    println!("block (paper, 160 px crop)        literal    direct  factored   (ms)");
    for (ci, co, h) in [(1024usize, 256usize, 20usize), (256, 64, 40), (64, 64, 80)] {
        let x = Tensor::<4>::random([1, ci, h, h], Distribution::Normal(0.0, 1.0), &dev);
        let w = Tensor::<4>::random([co, ci, 3, 3], Distribution::Normal(0.0, 0.01), &dev);
        let t = best(&mut [
            &mut || conv2d(up(x.clone(), [2 * h, 2 * h], true), w.clone(), None, c3()),
            &mut || {
                conv2d(
                    resample::bilinear(x.clone(), [2 * h, 2 * h], true),
                    w.clone(),
                    None,
                    c3(),
                )
            },
            &mut || resample::up2_conv3x3(x.clone(), w.clone(), true),
        ]);
        println!(
            "up {ci:4} -> {co:3} at {h:3} px           {:7.2}   {:7.2}   {:7.2}",
            t[0], t[1], t[2]
        );
    }
    println!("PSP prior (1024 ch) -> 20x20      interpolate  GEMM   (ms)");
    for s in [1usize, 2, 3, 6] {
        let q = Tensor::<4>::random([1, 1024, s, s], Distribution::Normal(0.0, 1.0), &dev);
        let t = best(&mut [&mut || up(q.clone(), [20, 20], false), &mut || {
            resample::bilinear(q.clone(), [20, 20], false)
        }]);
        println!(
            "  {s} x {s}                           {:7.2}  {:7.2}",
            t[0], t[1]
        );
    }
}
