//! The whole pipeline, one step of each stage, through the crates' public APIs: a frame
//! generated (composed, rendered on the CPU rasteriser, sensor noise, BOP files written), an
//! instance sampled from it, an Adam step of the `small` network, an inference of the `full`
//! variant, and the estimates scored. Run: `cargo bench --bench pipeline`.
//!
//! The per-crate benchmarks (`cargo bench -p bico-generator | -p bico-estimator | -p
//! bico-dataset`) time each stage's parts at the reference sizes; this one shows what a user
//! pays per stage end to end, on the same data. Criterion prints the figures; nothing is
//! asserted about them.

use std::hint::black_box;
use std::path::Path;

use bico_dataset::bop::{Dataset, Estimate};
use bico_dataset::eval::score_bop;
use bico_estimator::infer::{forward_sample, infer_instance, InferOptions, Variant};
use bico_estimator::net::BicoNetConfig;
use bico_estimator::sample::{
    collate, list_instances, sample_instance, InstanceRef, ModelCache, SampleConfig,
};
use bico_estimator::train::init::seeded_network;
use bico_estimator::train::step::{adam, train_step, BASE_LR};
use bico_generator::job::{self, JobOptions};
use bico_generator::recipe::Recipe;
use bico_generator::render::Backend;
use burn::module::Module;
use burn::tensor::Device;
use criterion::{criterion_group, criterion_main, Criterion};

/// One test frame of two built-in objects on a table, Kinect v1 depth noise, 320 × 240.
const RECIPE: &str = r#"
name = "pipeline-bench"
frames = 1
seed = 3
split = "test"

[[objects]]
object = "mug"
[[objects]]
object = "drill"

[camera]
cam_K = [286.2, 0.0, 162.6, 0.0, 286.8, 121.0, 0.0, 0.0, 1.0]
width = 320
height = 240

[compose]
instances = [2, 2]
distractors = [0, 0]

[compose.placement]
mode = "table"
extent_m = [0.4, 0.4]

[compose.camera]
distance_m = [0.6, 0.8]
elevation_deg = [40.0, 70.0]

[[sensor.depth]]
model = "kinect_v1"
"#;

fn recipe() -> Recipe {
    Recipe::from_toml_str(RECIPE, Path::new("benches/pipeline.rs")).expect("the bench recipe")
}

/// Generates the recipe's frame into `out` (a fresh folder each call).
fn generate(recipe: &Recipe, out: &Path) {
    let opts = JobOptions {
        backend: Backend::Raster,
        jobs: 1,
        ..JobOptions::new(out)
    };
    job::run(recipe, Path::new("benches/pipeline.rs"), &opts, &|_| {}).expect("generate");
}

fn bench(c: &mut Criterion) {
    let recipe = recipe();
    let tmp = tempfile::tempdir().expect("temporary folder");
    let mut g = c.benchmark_group("pipeline");
    g.sample_size(10);

    let mut run = 0usize;
    g.bench_function("generate_frame", |b| {
        b.iter(|| {
            run += 1;
            generate(&recipe, &tmp.path().join(format!("gen-{run}")));
        })
    });
    let data = tmp.path().join("data");
    generate(&recipe, &data);
    let ds = Dataset::open(&data).expect("the generated dataset");
    let insts: Vec<InstanceRef> = list_instances(&ds, "test", None).expect("instances");
    let obj_ids: Vec<u32> = {
        let mut v: Vec<u32> = insts.iter().map(|i| i.obj_id).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let net_cfg = BicoNetConfig::small(obj_ids.len());
    let cfg = SampleConfig::for_net(&net_cfg);
    let models = ModelCache::load(&ds, &obj_ids, net_cfg.m_points, 0).expect("models");
    let class = |i: &InstanceRef| obj_ids.iter().position(|&o| o == i.obj_id).unwrap_or(0);

    g.bench_function("sample_instance", |b| {
        b.iter(|| {
            black_box(sample_instance(
                &ds,
                &insts[0],
                class(&insts[0]),
                &models,
                &cfg,
                1,
            ))
        })
    });
    let samples: Vec<_> = insts
        .iter()
        .enumerate()
        .map(|(k, i)| sample_instance(&ds, i, class(i), &models, &cfg, k as u64).expect("sample"))
        .collect();

    let batch = collate(&samples).expect("batch");
    let ad = Device::flex().autodiff();
    let mut model = Some(
        seeded_network(&net_cfg, 0, &Device::flex())
            .to_device(&ad)
            .train(),
    );
    let mut optim = adam();
    g.bench_function("train_step", |b| {
        b.iter(|| {
            let (m, r) = train_step(
                model.take().expect("model"),
                &mut optim,
                &batch,
                BASE_LR,
                &ad,
            );
            model = Some(m);
            black_box(r.expect("finite step"));
        })
    });

    let dev = Device::flex();
    let net = seeded_network(&net_cfg, 0, &dev);
    let opts = InferOptions::default();
    let full: Variant = "full".parse().expect("variant");
    let infer = |s| {
        let out = forward_sample(&net, s, &dev).expect("sample");
        infer_instance(s, Some(&out), std::slice::from_ref(&full), &opts, 0.0)
    };
    g.bench_function("infer_full", |b| b.iter(|| black_box(infer(&samples[0]))));

    let estimates: Vec<Estimate> = samples
        .iter()
        .zip(&insts)
        .filter_map(|(s, i)| {
            let p = infer(s).pop()?.ok()?;
            Some(Estimate {
                scene_id: i.scene,
                im_id: i.im,
                obj_id: i.obj_id,
                score: p.score,
                pose: p.pose,
                time: p.seconds,
            })
        })
        .collect();
    g.bench_function("score", |b| {
        b.iter(|| black_box(score_bop(&ds, "test", &estimates, None).expect("score")))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
