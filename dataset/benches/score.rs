//! Criterion bench of scoring (matching + ADD + ADD-S + summaries) on the synthetic workload of
//! `bico bench score`: 10 objects of 2,620 points in a 10 cm cube, every third one symmetric,
//! estimates within ~0.1 rad and ~2 cm of their GT. Seeded; no data files are read.

use std::hint::black_box;

use bico_dataset::eval;
use bico_dataset::metrics::AddsDirection;
use criterion::{criterion_group, criterion_main, Criterion};
use glam::{DVec3, Vec3};

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("score");
    g.sample_size(10);
    g.bench_function("eval_model_2620_build", |b| {
        let pts: Vec<DVec3> = (0..2620)
            .map(|i| {
                let f = i as f32;
                Vec3::new(
                    (f * 0.618).fract(),
                    (f * 0.377).fract(),
                    (f * 0.291).fract(),
                )
                .as_dvec3()
                    * 0.1
            })
            .collect();
        b.iter(|| eval::eval_model(black_box(&pts), 0.17, false).unwrap())
    });
    let (models, gts, ests) = eval::synthetic_workload(2_000, 1).unwrap();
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
        let (models, gts, ests) = big.get_or_init(|| eval::synthetic_workload(100_000, 7).unwrap()); // the CLI defaults
        b.iter(|| eval::score(black_box(gts), ests, models).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
