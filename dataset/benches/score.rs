//! Criterion bench of scoring (matching + ADD + ADD-S + summaries) on the synthetic workload of
//! `bico bench score`: 10 objects of 2,620 points in a 10 cm cube, every third one symmetric,
//! estimates within ~0.1 rad and ~2 cm of their GT. Seeded; no data files are read.

use std::collections::BTreeMap;
use std::hint::black_box;

use bico_dataset::eval::{self, EstRecord, EvalModel, GtRecord};
use bico_dataset::metrics::AddsDirection;
use bico_dataset::Pose;
use criterion::{criterion_group, criterion_main, Criterion};
use glam::{DMat3, DVec3, Vec3};

type Workload = (BTreeMap<u32, EvalModel>, Vec<GtRecord>, Vec<EstRecord>);

/// The same generator as `src/commands/bench.rs`, so figures are comparable.
fn workload(n: usize, seed: u64) -> Workload {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let n_obj = 10u32;
    let mut models = BTreeMap::new();
    for id in 1..=n_obj {
        let pts: Vec<Vec3> = (0..2620)
            .map(|_| Vec3::new(next() as f32, next() as f32, next() as f32) * 0.1 - 0.05)
            .collect();
        models.insert(id, eval::eval_model(&pts, 0.17, id % 3 == 0).unwrap());
    }
    let mut gts = Vec::with_capacity(n);
    let mut ests = Vec::with_capacity(n);
    for i in 0..n {
        let obj_id = 1 + (i as u32 % n_obj);
        let axis = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
        let gt = Pose::new(
            DMat3::from_axis_angle(axis.normalize(), next() * 3.0),
            DVec3::new(next() - 0.5, next() - 0.5, 0.5 + next()),
        );
        let off = Pose::from_axis_angle(DVec3::new(next(), next(), 1.0), 0.1 * next());
        let mut est = gt.compose(&off);
        est.t += DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * 0.04;
        let (scene_id, im_id) = ((i / 10_000) as u32, (i / n_obj as usize) as u32);
        gts.push(GtRecord {
            scene_id,
            im_id,
            gt_id: i as u32 % n_obj,
            obj_id,
            pose: gt,
            visib_fract: Some(next()),
        });
        ests.push(EstRecord {
            scene_id,
            im_id,
            obj_id,
            score: next(),
            pose: est,
        });
    }
    (models, gts, ests)
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("score");
    g.sample_size(10);
    g.bench_function("eval_model_2620_build", |b| {
        let pts: Vec<Vec3> = (0..2620)
            .map(|i| {
                let f = i as f32;
                Vec3::new(
                    (f * 0.618).fract(),
                    (f * 0.377).fract(),
                    (f * 0.291).fract(),
                ) * 0.1
            })
            .collect();
        b.iter(|| eval::eval_model(black_box(&pts), 0.17, false).unwrap())
    });
    let (models, gts, ests) = workload(2_000, 1);
    g.bench_function("score_2000_estimates", |b| {
        b.iter(|| eval::score(black_box(&gts), &ests, &models).unwrap())
    });
    // Where the time goes: matching + errors without the summaries, and ADD + ADD-S alone (the
    // workload has one GT and one estimate per image and object, so one call per estimate).
    g.bench_function("instance_errors_2000_estimates", |b| {
        b.iter(|| eval::instance_errors(black_box(&gts), &ests, &models).unwrap())
    });
    g.bench_function("add_and_adds_2000_pairs", |b| {
        b.iter(|| {
            gts.iter()
                .zip(&ests)
                .map(|(g, e)| {
                    models[&g.obj_id]
                        .index
                        .add_and_adds(&e.pose, &g.pose, AddsDirection::GtToEst)
                        .1
                })
                .sum::<f64>()
        })
    });
    // The full `bico bench score --estimates 100000` workload (what the 10 s target is
    // about); run alone with `cargo bench -p bico-dataset --bench score -- score_100000`.
    // Built on first use, so that filtering it out costs nothing.
    let big = std::cell::OnceCell::new();
    g.bench_function("score_100000_estimates", |b| {
        let (models, gts, ests) = big.get_or_init(|| workload(100_000, 7)); // the CLI defaults
        b.iter(|| eval::score(black_box(gts), ests, models).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
