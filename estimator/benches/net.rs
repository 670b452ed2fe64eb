//! BiCo-Net speed on the flex CPU backend: `small` config forward (batch 8, inference device)
//! and one Adam training step (batch 8, autodiff device); prints parameter counts of `small`
//! and `paper`, and times one `paper` forward for one instance at N = M = 1000, 160×160.

use std::hint::black_box;
use std::time::{Duration, Instant};

use bico_estimator::net::{BicoNet, BicoNetConfig};
use bico_estimator::sample::Batch;
use bico_estimator::train::step::{adam, train_step, BASE_LR};
use burn::module::Module;
use burn::tensor::Device;
use criterion::{criterion_group, criterion_main, Criterion};

fn batch_for(c: &BicoNetConfig, b: usize) -> Batch {
    Batch::synthetic(b, c.crop, c.crop, c.n_points, c.m_points, c.k_points, 42)
}

fn forward(model: &BicoNet, batch: &Batch, device: &Device) -> f32 {
    let x = batch.to_inputs(device).unwrap();
    let out = model.forward_inputs(x);
    // Read back to force the computation.
    out.pose_quat.sum().into_scalar::<f32>() + out.bcm_m_coords.sum().into_scalar::<f32>()
}

fn bench(c: &mut Criterion) {
    let small = BicoNetConfig::small(1);
    let paper = BicoNetConfig::paper(21);
    let dev = Device::flex();
    let ad = Device::flex().autodiff();
    println!(
        "params: small(1 class) {} , paper(21 classes) {} , paper(1 class) {}",
        BicoNet::new(&small, &dev).num_params(),
        BicoNet::new(&paper, &dev).num_params(),
        BicoNet::new(&BicoNetConfig::paper(1), &dev).num_params()
    );

    // One-off timing of the paper forward (one instance, N = M = 1000, 160×160 crop).
    let paper1 = BicoNetConfig::paper(1);
    let pm = BicoNet::new(&paper1, &dev);
    let pb = batch_for(&paper1, 1);
    forward(&pm, &pb, &dev); // warm-up (parameter initialisation)
    let reps = 5;
    let t0 = Instant::now();
    for _ in 0..reps {
        black_box(forward(&pm, &pb, &dev));
    }
    println!(
        "paper forward, 1 instance, N=M=1000, 160x160: {:.1} ms (mean of {reps})",
        t0.elapsed().as_secs_f64() * 1e3 / reps as f64
    );
    drop(pm);

    let batch = batch_for(&small, 8);
    let model = BicoNet::new(&small, &dev);
    forward(&model, &batch, &dev);
    let mut g = c.benchmark_group("net_small_b8");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(10));
    g.bench_function("forward", |b| {
        b.iter(|| black_box(forward(&model, &batch, &dev)))
    });
    let mut train_model = Some(BicoNet::new(&small, &ad));
    let mut optim = adam();
    g.bench_function("train_step", |b| {
        b.iter(|| {
            let (m, r) = train_step(
                train_model.take().unwrap(),
                &mut optim,
                &batch,
                BASE_LR,
                &ad,
            );
            train_model = Some(m);
            black_box(r.unwrap().total)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
