//! Speed of the BOP19 results CSV reader and of scene_gt.json parsing.

use std::hint::black_box;
use std::path::Path;

use bico_dataset::bop::results::{parse_results, results_to_string, Estimate};
use bico_dataset::bop::scene::{parse_scene_gt, GtInstance};
use bico_dataset::Pose;
use criterion::{criterion_group, criterion_main, Criterion};
use glam::{DMat3, DVec3};

fn estimates(n: usize) -> Vec<Estimate> {
    (0..n)
        .map(|i| Estimate {
            scene_id: (i / 1000) as u32,
            im_id: (i % 1000) as u32,
            obj_id: (i % 21) as u32 + 1,
            score: (i as f64 * 0.618).fract(),
            pose: Pose::new(
                DMat3::from_euler(glam::EulerRot::XYZ, i as f64 * 0.1, 0.2, 0.3),
                DVec3::new(0.01 * (i % 7) as f64, -0.05, 0.8 + 1e-4 * i as f64),
            ),
            time: 0.25,
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let text = results_to_string(&estimates(100_000));
    c.bench_function("read_results 100k rows", |b| {
        b.iter(|| parse_results(Path::new("r.csv"), black_box(text.as_bytes())).unwrap())
    });
    let mut gt = std::collections::BTreeMap::new();
    for (i, e) in estimates(1000).iter().enumerate() {
        gt.insert(
            i as u32,
            vec![
                GtInstance {
                    obj_id: e.obj_id,
                    pose: e.pose
                };
                10
            ],
        );
    }
    let json = bico_dataset::bop::json::to_bop_style_string(&{
        // Through the writer's file format: write and read the bytes back.
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene_gt.json");
        bico_dataset::bop::scene::write_scene_gt(&p, &gt).unwrap();
        serde_json::from_slice::<serde_json::Value>(&std::fs::read(&p).unwrap()).unwrap()
    })
    .unwrap();
    c.bench_function("parse_scene_gt 1000 frames x 10", |b| {
        b.iter(|| parse_scene_gt(Path::new("scene_gt.json"), black_box(json.as_bytes())).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
