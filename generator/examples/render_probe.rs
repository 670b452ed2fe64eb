//! Measurement example: ms a frame of the wgpu backend on the bench scene (`job::bench`'s
//! models, camera and poses), `render()` and `render_with_silhouettes()`, after one warm-up
//! round each, then the renderer's phase profile. Prints only; never writes files.
//!
//! `cargo run --release -p bico-generator --example render_probe`. Environment: `TRIS`
//! triangles per model (default 2000, the ~20k-triangle bench scene; 0 = the full models, the
//! ~245k scene), `OBJS` objects per scene (default 10), `FRAMES` frames a round (default 40),
//! `VIS=0` forces the forward main pass instead of the visibility buffer, `CULL=0` turns
//! culling of closed meshes' inward faces off, `BACKEND=raster` measures the CPU rasterizer
//! instead (`TRIS`, `OBJS`, `FRAMES` and `CULL` apply). Besides wall time it
//! prints the process's CPU time a frame (all threads, llvmpipe's included, from
//! /proc/self/stat), which moves less than wall time when other processes load the machine.
use bico_generator::job::bench;
use bico_generator::render::{RasterRenderer, Renderer, WgpuRenderer};
use std::time::Instant;

fn env_or(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// User + system CPU seconds of this process so far (all threads), 0 where /proc is missing.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0.0))
        .collect();
    // Clock ticks of 1/100 s (Linux's USER_HZ).
    f.get(11)
        .zip(f.get(12))
        .map_or(0.0, |(u, s)| (u + s) / 100.0)
}

fn main() {
    let (meshes, _) = bench::bench_models(None).expect("bench models");
    let per = env_or("TRIS", 2000);
    let objs = env_or("OBJS", 10);
    let n = env_or("FRAMES", 40).max(1);
    let scene_meshes: Vec<_> = if per == 0 {
        meshes
    } else {
        meshes.iter().map(|m| bench::decimate(m, per)).collect()
    };
    let tris: usize = scene_meshes.iter().map(|m| m.indices.len()).sum();
    let cull_on = std::env::var("CULL").map_or(true, |v| v != "0");
    let cam = bench::bench_camera();
    let mut r: Box<dyn Renderer> = if std::env::var("BACKEND").is_ok_and(|v| v == "raster") {
        let mut r = RasterRenderer::new();
        r.set_culling(cull_on);
        println!("{}, {tris} triangles, {objs} objects", r.backend_name());
        Box::new(r)
    } else {
        let mut r = WgpuRenderer::new().expect("a wgpu adapter");
        let vis = r.set_visibility_buffer(std::env::var("VIS").map_or(true, |v| v != "0"));
        let cull = r.set_culling(cull_on);
        println!(
            "{}, {} main pass, culling {}, {tris} triangles, {objs} objects",
            r.backend_name(),
            if vis { "visibility-buffer" } else { "forward" },
            if cull { "on" } else { "off" }
        );
        if std::env::var("ALT").is_ok_and(|v| v == "cull") {
            r.set_meshes(&scene_meshes).expect("meshes");
            alternate(&mut r, &scene_meshes, cam, objs, n);
            return;
        }
        Box::new(r)
    };
    r.set_meshes(&scene_meshes).expect("meshes");
    for mode in 0..2 {
        for rep in 0..2 {
            let t = Instant::now();
            let c0 = cpu_seconds();
            let mut each = Vec::with_capacity(n);
            for i in 0..n {
                let f0 = Instant::now();
                let mut s = bench::bench_scene(&scene_meshes, cam, i);
                s.objects.truncate(objs);
                if mode == 0 {
                    std::hint::black_box(r.render(&s).expect("render"));
                } else {
                    let k = s.objects.len();
                    std::hint::black_box(r.render_with_silhouettes(&s, k, 3).expect("render"));
                }
                each.push(f0.elapsed().as_secs_f64());
            }
            each.sort_by(f64::total_cmp);
            let med = 1e3 * each[n / 2];
            let ms = 1e3 * t.elapsed().as_secs_f64() / n as f64;
            let cpu = 1e3 * (cpu_seconds() - c0) / n as f64;
            if rep == 1 {
                let name = if mode == 0 { "render" } else { "with_sil" };
                println!("{name} {ms:.2} ms, median {med:.2} ms (cpu {cpu:.1} ms)");
            }
        }
    }
    for (name, s) in r.take_phase_times().phases {
        println!("  {name} {s:.3} s");
    }
}

/// `ALT=cull`: every frame is rendered (`render_with_silhouettes`) with culling off and then
/// on, so slow drifts of a shared machine hit both alike; prints each setting's median.
fn alternate(
    r: &mut WgpuRenderer,
    meshes: &[bico_dataset::Mesh],
    cam: bico_dataset::Intrinsics,
    objs: usize,
    n: usize,
) {
    let mut times = [Vec::with_capacity(n), Vec::with_capacity(n)];
    for i in 0..n + 5 {
        let mut s = bench::bench_scene(meshes, cam, i);
        s.objects.truncate(objs);
        for (on, t) in times.iter_mut().enumerate() {
            r.set_culling(on == 1);
            let f0 = Instant::now();
            std::hint::black_box(
                r.render_with_silhouettes(&s, s.objects.len(), 3)
                    .expect("render"),
            );
            // The first five frames warm up.
            if i >= 5 {
                t.push(f0.elapsed().as_secs_f64());
            }
        }
    }
    for (on, t) in times.iter_mut().enumerate() {
        t.sort_by(f64::total_cmp);
        let q = |f: f64| 1e3 * t[((t.len() - 1) as f64 * f) as usize];
        println!(
            "with_sil, culling {}: median {:.2} ms (quartiles {:.2}-{:.2})",
            if on == 1 { "on" } else { "off" },
            q(0.5),
            q(0.25),
            q(0.75)
        );
    }
}
