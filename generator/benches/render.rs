//! Render throughput: 640×480, 20 objects (~19k triangles), every backend, frames per second
//! (criterion's "elements/s" with one element per frame); and the `bico bench render` scene (10
//! real LM-O / YCB-V models from `BICO_REAL_DATA`, ~200k triangles, built-ins without it),
//! frame + 3×-canvas silhouettes. Run: `cargo bench -p bico-generator --bench render`.

use bico_dataset::{Intrinsics, Pose32};
use bico_generator::render::{
    CpuRenderer, Light, RasterRenderer, RenderObject, RenderScene, Renderer, WgpuRenderer,
};
use bico_generator::shapes;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::{Mat3, Vec3};

fn scene() -> (Vec<bico_dataset::Mesh>, RenderScene) {
    let meshes = vec![
        shapes::coloured(shapes::icosphere(0.04, 3), [200, 120, 60]),
        shapes::coloured(shapes::cylinder(0.03, 0.1, 160), [60, 140, 200]),
    ];
    let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0, 640, 480).unwrap();
    let mut s = RenderScene::new(k);
    s.lights.push(Light::Directional {
        direction: Vec3::new(0.3, 0.5, 1.0),
        colour: [1.0; 3],
        intensity: 0.5,
    });
    for i in 0..20u32 {
        let (gx, gy) = ((i % 5) as f32 - 2.0, (i / 5) as f32 - 1.5);
        let z = 0.8 + 0.05 * (i % 3) as f32;
        s.objects.push(RenderObject {
            mesh_index: (i % 2) as usize,
            pose: Pose32::new(
                Mat3::from_rotation_x(0.3 * i as f32),
                Vec3::new(gx * 0.09, gy * 0.09, z),
            ),
            instance_id: i + 1,
        });
    }
    let tris: usize = s
        .objects
        .iter()
        .map(|o| meshes[o.mesh_index].indices.len())
        .sum();
    eprintln!("bench scene: 20 objects, {tris} triangles, 640×480");
    (meshes, s)
}

fn bench(c: &mut Criterion) {
    let (meshes, s) = scene();
    let mut backends: Vec<(String, Box<dyn Renderer>)> = vec![
        ("cpu".into(), Box::new(CpuRenderer::new())),
        ("raster".into(), Box::new(RasterRenderer::new())),
    ];
    match WgpuRenderer::new() {
        Ok(r) => {
            eprintln!("wgpu adapter: {}", r.backend_name());
            backends.push(("wgpu".into(), Box::new(r)));
        }
        Err(e) => eprintln!("no wgpu adapter ({e}); benching the CPU backends only"),
    }
    let mut g = c.benchmark_group("render_640x480_20obj");
    g.throughput(Throughput::Elements(1));
    g.sample_size(10);
    for (name, r) in backends.iter_mut() {
        r.set_meshes(&meshes).unwrap();
        g.bench_function(format!("{name}/frame"), |b| {
            b.iter(|| r.render(&s).unwrap())
        });
        g.bench_function(format!("{name}/silhouettes_3x"), |b| {
            b.iter(|| r.render_silhouettes(&s, 3).unwrap())
        });
    }
    g.finish();

    let (real, from) = bico_generator::job::bench::bench_models(None).unwrap();
    let k = bico_generator::job::bench::bench_camera();
    let tris: usize = real.iter().map(|m| m.indices.len()).sum();
    eprintln!(
        "bench scene 2: {} objects, {tris} triangles ({from})",
        real.len()
    );
    let mut g = c.benchmark_group("render_640x480_10real");
    g.throughput(Throughput::Elements(1));
    g.sample_size(10);
    for (name, r) in backends.iter_mut() {
        r.set_meshes(&real).unwrap();
        let mut i = 0;
        g.bench_function(format!("{name}/frame_and_silhouettes"), |b| {
            b.iter(|| {
                i += 1;
                let s = bico_generator::job::bench::bench_scene(&real, k, i);
                r.render(&s).unwrap();
                r.render_silhouettes(&s, 3).unwrap()
            })
        });
    }
    g.finish();

    // The `bico bench render` figures (render-only and written-to-disk frames/s), printed once.
    let tmp = tempfile::tempdir().unwrap();
    let frames = std::env::var("BICO_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    match bico_generator::job::bench::bench_render(
        None,
        k,
        frames,
        2,
        tmp.path(),
        &[
            bico_generator::render::Backend::Wgpu,
            bico_generator::render::Backend::Cpu,
        ],
    ) {
        Ok(rep) => eprintln!("bico bench render:\n{rep}"),
        Err(e) => eprintln!("bico bench render failed: {e}"),
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
