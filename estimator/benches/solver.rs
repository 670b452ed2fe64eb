//! Criterion benchmarks of the solver's stages on the reference workload (Z = 100,
//! N = M = 1000): FPS, normals, one branch with and without early rejection, the whole
//! BiCo-Net inference rule, and the RANSAC baseline. Seeded; measures only.

use bico_estimator::baseline::{ransac, RansacConfig};
use bico_estimator::geometry::{estimate_normals, farthest_point_sampling, FpsStart, NormalParams};
use bico_estimator::solver::bench::workload;
use bico_estimator::solver::{
    branch_candidates, solve_bico, AveragingMode, BicoPrediction, BranchConfig, OrientedPoint,
    SolverConfig,
};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn solver(c: &mut Criterion) {
    let w = workload(7, 1000);
    let normals = estimate_normals(&w.scene_p, &NormalParams::default())
        .unwrap()
        .normals;
    let scene: Vec<OrientedPoint> = w
        .scene_p
        .iter()
        .zip(&normals)
        .map(|(&p, &n)| OrientedPoint { p, n })
        .collect();
    let a = farthest_point_sampling(&w.scene_p, 100, FpsStart::Random { seed: 1 }).unwrap();
    let b = farthest_point_sampling(&w.scene_p, 100, FpsStart::Random { seed: 2 }).unwrap();

    let mut g = c.benchmark_group("solver");
    g.sample_size(30);
    g.bench_function("fps_z100_n1000", |bch| {
        bch.iter(|| {
            farthest_point_sampling(black_box(&w.scene_p), 100, FpsStart::Random { seed: 3 })
        })
    });
    g.bench_function("normals_n1000", |bch| {
        bch.iter(|| estimate_normals(black_box(&w.scene_p), &NormalParams::default()))
    });
    for early in [true, false] {
        let cfg = BranchConfig {
            early_rejection: early,
            ..Default::default()
        };
        let name = if early {
            "branch_bcm_s_early_rejection"
        } else {
            "branch_bcm_s_exhaustive"
        };
        g.bench_function(name, |bch| {
            bch.iter(|| branch_candidates(black_box(&scene), &w.pred_model, &a, &b, &cfg))
        });
    }
    let pred = BicoPrediction {
        scene: &scene,
        pred_model: &w.pred_model,
        cad: &w.cad,
        pred_scene: &w.pred_scene,
        pose_reg: &w.pose_reg,
    };
    for (name, early) in [
        ("bico_both_branches_early", true),
        ("bico_both_branches_exhaustive", false),
    ] {
        let cfg = SolverConfig {
            mode: AveragingMode::Parity,
            branch: BranchConfig {
                early_rejection: early,
                ..Default::default()
            },
            ..Default::default()
        };
        g.bench_function(name, |bch| bch.iter(|| solve_bico(black_box(&pred), &cfg)));
    }
    let mp: Vec<_> = w.pred_model.iter().map(|o| o.p).collect();
    g.bench_function("ransac_1000_iters_n1000", |bch| {
        bch.iter(|| {
            ransac(
                black_box(&mp),
                &w.scene_p,
                &RansacConfig {
                    inlier_threshold_m: 0.005,
                    ..Default::default()
                },
            )
        })
    });
    g.finish();
}

criterion_group!(benches, solver);
criterion_main!(benches);
