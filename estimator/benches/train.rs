//! Training throughput on the flex CPU backend: Adam steps of the `small` network at batch 8
//! (crops 64 and 96 px, N = M = 500, K = 250) in instances per second, a whole `fit` epoch over
//! synthetic instances (loading, stacking, logging and validation included), and one step of the
//! `paper` network (one instance, N = M = 1000, 160 px). Prints peak resident memory (VmHWM).

use std::time::{Duration, Instant};

use bico_estimator::net::{BicoNet, BicoNetConfig};
use bico_estimator::sample::Batch;
use bico_estimator::train::step::{adam, train_step, BASE_LR};
use bico_estimator::train::{fit, FitConfig, SyntheticData};
use burn::module::Module;
use burn::tensor::Device;
use criterion::{criterion_group, criterion_main, Criterion};

fn vm_hwm_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn small(crop: usize) -> BicoNetConfig {
    let mut c = BicoNetConfig::small(1);
    c.crop = crop;
    c
}

fn bench_steps(c: &mut Criterion, cfg: &BicoNetConfig, batch: usize, name: &str) {
    let ad = Device::flex().autodiff();
    let b = Batch::synthetic(
        batch,
        cfg.crop,
        cfg.crop,
        cfg.n_points,
        cfg.m_points,
        cfg.k_points,
        1,
    );
    let mut model = Some(BicoNet::new(cfg, &Device::flex()).to_device(&ad).train());
    let mut optim = adam();
    // Warm-up (lazy parameter initialisation, first allocation).
    let (m, r) = train_step(model.take().unwrap(), &mut optim, &b, BASE_LR, &ad);
    r.unwrap();
    model = Some(m);
    let mut g = c.benchmark_group("train");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(20));
    g.bench_function(name, |bench| {
        bench.iter_custom(|iters| {
            let t0 = Instant::now();
            for _ in 0..iters {
                let (m, r) = train_step(model.take().unwrap(), &mut optim, &b, BASE_LR, &ad);
                r.unwrap();
                model = Some(m);
            }
            t0.elapsed()
        })
    });
    g.finish();
    let reps = 5;
    let t0 = Instant::now();
    for _ in 0..reps {
        let (m, r) = train_step(model.take().unwrap(), &mut optim, &b, BASE_LR, &ad);
        r.unwrap();
        model = Some(m);
    }
    let s = t0.elapsed().as_secs_f64() / reps as f64;
    println!(
        "{name}: {:.0} ms a step, {:.1} instances/s, VmHWM {:.0} MB",
        s * 1e3,
        batch as f64 / s,
        vm_hwm_mb().unwrap_or(f64::NAN)
    );
}

fn bench_fit_epoch(cfg: &BicoNetConfig) {
    let dir = tempfile::tempdir().unwrap();
    let data = SyntheticData::for_config(cfg, 64, 16, 3);
    let fc = FitConfig {
        net: cfg.clone(),
        epochs: 1,
        batch: 8,
        accum: 1,
        threads: 2,
        seed: 1,
        base_lr: BASE_LR,
        warmup_steps: 0,
        schedule: bico_estimator::train::ScheduleKind::Short,
        sym_rule: bico_estimator::train::SymRule::Nearest,
        val_every: 0,
        val_full: false,
        max_val: 0,
        out: dir.path().to_path_buf(),
        start_epoch: 0,
    };
    let t0 = Instant::now();
    let s = fit(&fc, &data, &|_| {}, &mut |_| Ok(())).unwrap();
    println!(
        "fit, small crop {}: 64 instances + 16 validated in {:.1} s wall; {:.1} instances/s in steps, {:.1} instances/s wall",
        cfg.crop,
        t0.elapsed().as_secs_f64(),
        s.instances_per_s,
        64.0 / t0.elapsed().as_secs_f64()
    );
}

fn paper_step() {
    let cfg = BicoNetConfig::paper(1);
    let ad = Device::flex().autodiff();
    let b = Batch::synthetic(
        1,
        cfg.crop,
        cfg.crop,
        cfg.n_points,
        cfg.m_points,
        cfg.k_points,
        2,
    );
    let model = BicoNet::new(&cfg, &Device::flex()).to_device(&ad).train();
    let mut optim = adam();
    let t0 = Instant::now();
    let (model, r) = train_step(model, &mut optim, &b, BASE_LR, &ad);
    r.unwrap();
    let first = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let (_, r) = train_step(model, &mut optim, &b, BASE_LR, &ad);
    r.unwrap();
    println!(
        "paper, 1 instance, N=M=1000, 160x160: first step {:.2} s, second {:.2} s, VmHWM {:.0} MB",
        first,
        t0.elapsed().as_secs_f64(),
        vm_hwm_mb().unwrap_or(f64::NAN)
    );
}

fn bench(c: &mut Criterion) {
    bench_steps(c, &small(64), 8, "small_b8_crop64");
    bench_steps(c, &small(96), 8, "small_b8_crop96");
    bench_fit_epoch(&small(64));
    paper_step();
}

criterion_group!(benches, bench);
criterion_main!(benches);
