//! Scene composition speed and occlusion-targeting cost. Run:
//! `cargo bench -p bico-generator --bench compose`.
//!
//! 1. `compose/tabletop_15`: one 15-object tabletop frame (12 annotated instances of 10 built-in library objects
//!    + 3 distractors), no rendering (target < 50 ms).
//! 2. Occlusion targeting: 5 frames in each visible-fraction bin [0, 0.1), …, [0.9, 1.0] with
//!    the CPU renderer at 320×240; prints the histogram of full-scene renders per converged frame
//!    and their mean (target ≤ 10), then times one targeted frame.

use bico_dataset::{Intrinsics, Mesh};
use bico_generator::compose::{
    ComposeConfig, ComposeError, ComposeObject, Composer, OcclusionSpec, Placement,
};
use bico_generator::library;
use bico_generator::render::{CpuRenderer, Renderer};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn objects() -> Vec<Mesh> {
    [
        "cracker_box",
        "sugar_box",
        "soup_can",
        "tuna_can",
        "mug",
        "bowl",
        "bottle",
        "drill",
        "wood_block",
        "foam_brick",
    ]
    .iter()
    .map(|n| library::builtin(n).expect("built-in object").mesh)
    .collect()
}

fn composer(meshes: &[Mesh], cfg: &ComposeConfig) -> Composer {
    let objs: Vec<ComposeObject> = meshes
        .iter()
        .enumerate()
        .map(|(i, m)| ComposeObject {
            mesh: m,
            obj_id: i as u32 + 1,
        })
        .collect();
    Composer::new(cfg, &objs).expect("composer")
}

fn bench(c: &mut Criterion) {
    let meshes = objects();
    let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0, 640, 480).unwrap();
    let table = ComposeConfig {
        placement: Placement::Table {
            extent_m: [0.7, 0.6],
        },
        instances: [12, 12],
        distractors: [3, 3],
        ..ComposeConfig::default()
    };
    let comp = composer(&meshes, &table);
    let ok: Vec<usize> = (1..=20u64)
        .filter_map(|s| comp.compose(&k, s, None, None).ok())
        .map(|s| s.placed.len() - 1)
        .collect();
    eprintln!(
        "tabletop: {}/20 seeds composed; {:.1} placed objects on average (12 annotated + up to 3 distractors)",
        ok.len(),
        ok.iter().sum::<usize>() as f64 / ok.len().max(1) as f64
    );
    let mut g = c.benchmark_group("compose");
    let mut seed = 0u64;
    g.bench_function("tabletop_15", |b| {
        b.iter(|| {
            seed += 1;
            black_box(comp.compose(&k, seed, None, None))
        })
    });

    let occ_cfg = ComposeConfig {
        instances: [3, 6],
        distractors: [0, 3],
        occlusion: Some(OcclusionSpec::default()),
        ..ComposeConfig::default()
    };
    let occ = composer(&meshes, &occ_cfg);
    let small = Intrinsics::new(286.2, 286.8, 159.5, 119.5, 320, 240).unwrap();
    let mut r = CpuRenderer::new();
    r.set_meshes(&occ.meshes()).unwrap();
    let mut hist = [0usize; 11];
    let (mut converged, mut failed, mut total_renders) = (0usize, 0usize, 0usize);
    let t0 = std::time::Instant::now();
    for bin in 0..10 {
        let range = [bin as f64 / 10.0, (bin + 1) as f64 / 10.0];
        for f in 0..5u64 {
            match occ.compose(&small, 1000 * bin + f, Some(range), Some(&mut r)) {
                Ok(s) => {
                    let n = s.target.expect("target").renders;
                    hist[n.min(10)] += 1;
                    converged += 1;
                    total_renders += n;
                }
                Err(ComposeError::TargetNotReached { renders, .. }) => {
                    failed += 1;
                    total_renders += renders;
                }
                Err(e) => panic!("{e}"),
            }
        }
    }
    eprintln!(
        "occlusion targeting, 50 frames over bins [0,0.1)..[0.9,1.0], CPU 320x240: \
         {converged} converged, {failed} not reached; mean renders per converged frame {:.2}; \
         all renders incl. failures {total_renders}; {:.1} ms per frame",
        hist.iter().enumerate().map(|(n, c)| n * c).sum::<usize>() as f64 / converged.max(1) as f64,
        t0.elapsed().as_secs_f64() * 1e3 / 50.0
    );
    for (n, c) in hist.iter().enumerate().skip(1) {
        eprintln!("  renders {n:>2}: {c:>3} {}", "#".repeat(*c));
    }
    g.sample_size(10);
    let mut seed = 0u64;
    g.bench_function("occlusion_target_0.4-0.5_cpu_320x240", |b| {
        b.iter(|| {
            seed += 1;
            black_box(
                occ.compose(&small, seed, Some([0.4, 0.5]), Some(&mut r))
                    .ok(),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
