//! Criterion benches of the pose metrics at YCB-Video sizes: ADD-S over 2,620 points (with and
//! without a prebuilt index, near and far from the GT), ADD, MSSD with a continuous symmetry (314 rotations) and the AUC
//! over 100k errors. Synthetic, seeded point clouds: no data files are read.

use std::hint::black_box;

use bico_dataset::metrics::{
    add, adds, auc_ycb, mssd, AddsDirection, AddsIndex, SymmetricErrorOptions,
};
use bico_dataset::model::ContinuousSymmetry;
use bico_dataset::{Mesh, ObjectModel, Pose, Symmetries};
use criterion::{criterion_group, criterion_main, Criterion};
use glam::{DMat3, DVec3, Vec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// 2,620 points on a can-like cylinder surface (r = 5 cm, h = 14 cm), metres.
fn can_points(n: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let a: f32 = rng.random_range(0.0..std::f32::consts::TAU);
            let z: f32 = rng.random_range(-0.07..0.07);
            Vec3::new(0.05 * a.cos(), 0.05 * a.sin(), z)
        })
        .collect()
}

fn poses() -> (Pose, Pose) {
    let gt = Pose::new(
        DMat3::from_euler(glam::EulerRot::XYZ, 0.4, -1.1, 2.0),
        DVec3::new(0.05, -0.02, 0.9),
    );
    let est = Pose::new(
        gt.r * DMat3::from_axis_angle(DVec3::new(0.2, 0.9, -0.4).normalize(), 0.1),
        gt.t + DVec3::new(0.004, -0.006, 0.01),
    );
    (est, gt)
}

fn bench(c: &mut Criterion) {
    let pts = can_points(2620, 1);
    let (est, gt) = poses();
    c.bench_function("adds_2620_build_and_query", |b| {
        b.iter(|| adds(black_box(&pts), &est, &gt, AddsDirection::GtToEst))
    });
    let index = AddsIndex::new(&pts).unwrap();
    c.bench_function("adds_2620_prebuilt_index", |b| {
        b.iter(|| black_box(&index).adds(&est, &gt, AddsDirection::GtToEst))
    });
    c.bench_function("add_and_adds_2620_prebuilt_index", |b| {
        b.iter(|| black_box(&index).add_and_adds(&est, &gt, AddsDirection::GtToEst))
    });
    // An estimate 30 cm off: every query falls outside the grid (the k-d tree path).
    let mut far = est;
    far.t.x += 0.3;
    c.bench_function("adds_2620_prebuilt_index_far_estimate", |b| {
        b.iter(|| black_box(&index).adds(&far, &gt, AddsDirection::GtToEst))
    });
    c.bench_function("add_2620", |b| b.iter(|| add(black_box(&pts), &est, &gt)));

    let model = ObjectModel {
        obj_id: 1,
        mesh: Mesh::default(),
        diameter: 0.172,
        symmetries: Symmetries {
            discrete: vec![],
            continuous: vec![ContinuousSymmetry {
                axis: DVec3::Z,
                offset: DVec3::ZERO,
            }],
        },
        points: pts.clone(),
    };
    let opts = SymmetricErrorOptions::default();
    c.bench_function("mssd_2620_continuous_314", |b| {
        b.iter(|| mssd(black_box(&model), &est, &gt, &opts))
    });

    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let errors: Vec<f64> = (0..100_000)
        .map(|i| {
            if i % 50 == 0 {
                f64::INFINITY
            } else {
                rng.random_range(0.0..0.15)
            }
        })
        .collect();
    c.bench_function("auc_ycb_100k", |b| {
        b.iter(|| auc_ycb(black_box(&errors), 0.1))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
