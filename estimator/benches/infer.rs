//! End-to-end inference speed on the flex CPU backend, per instance: the `small` network's
//! forward on a synthetic instance, both point-pair branches (Z = 100), and the ensemble
//! (`full`); the forward alone; the branches alone; and one `paper` forward (N = M = 1000,
//! 160×160 crop). Figures are printed by criterion, never asserted.

use std::hint::black_box;

use bico_estimator::dataset::Pose;
use bico_estimator::infer::{forward_sample, infer_instance, InferOptions, Method, Variant};
use bico_estimator::net::{BicoNet, BicoNetConfig};
use bico_estimator::sample::InstanceSample;
use burn::tensor::Device;
use criterion::{criterion_group, criterion_main, Criterion};
use glam::DVec3;

fn truth() -> Pose {
    let r = Pose::from_axis_angle(DVec3::new(0.2, 0.9, -0.4).normalize(), 1.0).r;
    Pose::new(r, DVec3::new(0.03, -0.02, 0.7))
}

fn bench(c: &mut Criterion) {
    let dev = Device::flex();
    dev.seed(1);
    let small = BicoNetConfig::small(1);
    let net = BicoNet::new(&small, &dev);
    let s = InstanceSample::synthetic(
        &truth(),
        (small.crop, small.crop),
        (small.n_points, small.m_points, small.k_points),
        3,
    );
    let opts = InferOptions::default();
    let full = [Variant::new(Method::Full)];
    // Warm-up: lazy parameter initialisation.
    let out = forward_sample(&net, &s, &dev).unwrap();
    let mut g = c.benchmark_group("infer");
    g.sample_size(20);
    g.bench_function("small_end_to_end_full", |b| {
        b.iter(|| {
            let o = forward_sample(&net, &s, &dev).unwrap();
            black_box(infer_instance(&s, Some(&o), &full, &opts, 0.0))
        })
    });
    g.bench_function("small_forward", |b| {
        b.iter(|| black_box(forward_sample(&net, &s, &dev).unwrap()))
    });
    g.bench_function("branches_and_ensemble_n500", |b| {
        b.iter(|| black_box(infer_instance(&s, Some(&out), &full, &opts, 0.0)))
    });
    g.finish();

    let paper = BicoNetConfig::paper(1);
    let pnet = BicoNet::new(&paper, &dev);
    let ps = InstanceSample::synthetic(
        &truth(),
        (paper.crop, paper.crop),
        (paper.n_points, paper.m_points, paper.k_points),
        4,
    );
    black_box(forward_sample(&pnet, &ps, &dev).unwrap());
    let mut g = c.benchmark_group("infer_paper");
    g.sample_size(10);
    g.bench_function("paper_forward_n1000_160px", |b| {
        b.iter(|| black_box(forward_sample(&pnet, &ps, &dev).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
