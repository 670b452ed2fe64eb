//! Sensor-noise throughput on a 640×480 frame (a box on a tilted wall, normals and RGB given):
//! each depth model at its defaults, the full depth chain, and each RGB model and the RGB chain.
//! Run: `cargo bench -p bico-generator --bench sensor` (wall-clock time). With
//! `BICO_BENCH_CPU_TIME=1` the figures are instead the CPU time the whole process spent on the
//! work (summed over its threads from `/proc/self/task/*/schedstat`, Linux only), which stays
//! meaningful on a machine shared with other jobs; with `RAYON_NUM_THREADS=1` that is the cost
//! on one core.

use bico_dataset::{DepthMap, Intrinsics};
use bico_generator::sensor::{
    DepthNoise, DepthNoiseModel, NoiseChain, RgbNoise, RgbNoiseChain, RgbNoiseModel, SensorInput,
};
use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::Vec3;
use image::RgbImage;

fn frame() -> (Intrinsics, DepthMap, Vec<Vec3>, RgbImage) {
    let (w, h) = (640u32, 480u32);
    let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0, w, h).unwrap();
    let mut d = DepthMap::zeros(w, h);
    let mut n = vec![Vec3::ZERO; (w * h) as usize];
    let mut rgb = RgbImage::new(w, h);
    for v in 0..h {
        for u in 0..w {
            let i = (v * w + u) as usize;
            let (z, normal) = if (200..420).contains(&u) && (150..330).contains(&v) {
                (0.8, Vec3::new(0.0, 0.0, -1.0))
            } else {
                (1.2 + 0.001 * u as f32, Vec3::new(-0.5, 0.0, -0.866))
            };
            if v > 470 {
                continue; // a band with no reading
            }
            d.data[i] = z;
            n[i] = normal;
            let c = ((u / 16 + v / 16) % 2 * 150 + 50) as u8;
            rgb.put_pixel(u, v, image::Rgb([c, c / 2 + 10, 255 - c]));
        }
    }
    (k, d, n, rgb)
}

/// On-CPU nanoseconds of every thread of this process so far (0 where `/proc` is missing).
fn process_cpu_ns() -> u64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0;
    };
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum()
}

/// Criterion measurement: process CPU time (all threads), nanoseconds.
struct CpuTime;

/// Shows CPU nanoseconds as milliseconds.
struct CpuFormatter;

impl ValueFormatter for CpuFormatter {
    fn scale_values(&self, _typical: f64, values: &mut [f64]) -> &'static str {
        values.iter_mut().for_each(|v| *v /= 1e6);
        "ms cpu"
    }
    fn scale_throughputs(
        &self,
        _typical: f64,
        _t: &Throughput,
        values: &mut [f64],
    ) -> &'static str {
        values.iter_mut().for_each(|v| *v /= 1e6);
        "ms cpu"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

impl Measurement for CpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        process_cpu_ns()
    }
    fn end(&self, start: u64) -> u64 {
        process_cpu_ns().saturating_sub(start)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &CpuFormatter
    }
}

fn cpu_mode() -> bool {
    std::env::var_os("BICO_BENCH_CPU_TIME").is_some_and(|v| v != "0")
}

fn wall(c: &mut Criterion<WallTime>) {
    if !cpu_mode() {
        bench(c);
    }
}

fn cpu(c: &mut Criterion<CpuTime>) {
    if cpu_mode() {
        bench(c);
    }
}

fn bench<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let (k, d, n, rgb) = frame();
    let input = SensorInput::new(&d, &k)
        .unwrap()
        .with_normals(&n)
        .unwrap()
        .with_rgb(&rgb)
        .unwrap();
    let mut g = c.benchmark_group("sensor_640x480");
    g.sample_size(20);
    let empty = NoiseChain::default();
    g.bench_function("baseline_copy", |b| b.iter(|| empty.apply(&input, 1)));
    for m in DepthNoiseModel::all_defaults() {
        g.bench_function(m.name(), |b| {
            b.iter(|| NoiseChain::new(vec![m.clone()]).apply(&input, 1))
        });
    }
    let chain = NoiseChain::new(DepthNoiseModel::all_defaults());
    g.bench_function("depth_chain_all", |b| b.iter(|| chain.apply(&input, 1)));
    let kinect = NoiseChain::new(vec![
        DepthNoiseModel::KinectV1(Default::default()),
        DepthNoiseModel::DisparityQuantisation(Default::default()),
        DepthNoiseModel::ProjectorShadow(Default::default()),
        DepthNoiseModel::GrazingDropout(Default::default()),
    ]);
    g.bench_function("depth_chain_kinect_v1", |b| {
        b.iter(|| kinect.apply(&input, 1))
    });
    for m in RgbNoiseModel::all_defaults() {
        g.bench_function(format!("rgb_{}", m.name()), |b| {
            b.iter(|| RgbNoiseChain::new(vec![m.clone()]).apply(&rgb, 1))
        });
    }
    let rgb_chain = RgbNoiseChain::new(RgbNoiseModel::all_defaults());
    g.bench_function("rgb_chain_all", |b| b.iter(|| rgb_chain.apply(&rgb, 1)));
    g.finish();
}

criterion_group!(benches, wall);
criterion_group! {
    name = cpu_benches;
    config = Criterion::default().with_measurement(CpuTime);
    targets = cpu
}
criterion_main!(benches, cpu_benches);
