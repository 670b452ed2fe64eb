//! `bico bench ...`: speed figures of the hot paths, printed (never asserted).

use std::process::ExitCode;

/// `bico bench solver`.
pub fn solver(reps: usize, seed: u64) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(reps > 0, "--reps must be at least 1");
    let report = bico_estimator::bench::bench_solver(reps, seed);
    println!("{report}");
    Ok(ExitCode::SUCCESS)
}

fn net_config(name: &str) -> anyhow::Result<bico_estimator::net::BicoNetConfig> {
    use bico_estimator::net::BicoNetConfig;
    match name {
        "small" => Ok(BicoNetConfig::small(1)),
        "paper" => Ok(BicoNetConfig::paper(1)),
        other => anyhow::bail!("--config {other}: expected small or paper"),
    }
}

/// `bico bench infer`: ms per instance of the forward, the solver and both, and peak RSS.
pub fn infer(config: &str, reps: usize, seed: u64) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(reps > 0, "--reps must be at least 1");
    let c = net_config(config)?;
    println!(
        "{}",
        bico_estimator::bench::bench_infer(&c, config, reps, seed)
    );
    Ok(ExitCode::SUCCESS)
}

/// `bico bench train`: ms per Adam step, training instances/s and peak RSS.
pub fn train(config: &str, batch: usize, steps: usize, seed: u64) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        batch > 0 && steps > 0,
        "--batch and --steps must be at least 1"
    );
    let c = net_config(config)?;
    let r = bico_estimator::bench::bench_train(&c, config, batch, steps, seed)
        .map_err(|e| anyhow::anyhow!("training step failed: {e}"))?;
    println!("{r}");
    Ok(ExitCode::SUCCESS)
}

/// `bico bench score`: the time of matching and scoring `n` estimates.
pub fn score(n: usize, seed: u64) -> anyhow::Result<ExitCode> {
    use bico_dataset::eval;

    anyhow::ensure!(n > 0, "--estimates must be at least 1");
    let (models, gts, ests) = eval::synthetic_workload(n, seed)?;
    let t0 = std::time::Instant::now();
    let report = eval::score(&gts, &ests, &models)?;
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "scored {} estimates ({} threads): ADD-S AUC {:.2}, ADD(-S) < 0.1 d {:.2} %",
        report.overall.n,
        rayon::current_num_threads(),
        report.overall.adds_auc,
        report.overall.ad_lt_01d
    );
    println!("score seconds: {secs:.3}");
    Ok(ExitCode::SUCCESS)
}

/// `bico bench render`: render-only and to-disk frames/s of the generator per backend.
pub fn render(
    models: Option<&std::path::Path>,
    frames: usize,
    jobs: usize,
    backends: &[String],
) -> anyhow::Result<ExitCode> {
    use bico_generator::job::bench;
    anyhow::ensure!(frames > 0, "--frames must be at least 1");
    let backends = backends
        .iter()
        .map(|b| super::generate::parse_backend(b))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let (_, from) = bench::bench_models(models)?;
    if from.starts_with("built-in") {
        eprintln!("note: no real models found; falling back to {from}");
    }
    let tmp = std::env::temp_dir().join(format!("bico-bench-render-{}", std::process::id()));
    let report = bench::bench_render(models, bench::bench_camera(), frames, jobs, &tmp, &backends);
    let _ = std::fs::remove_dir_all(&tmp);
    print!("{}", report?);
    Ok(ExitCode::SUCCESS)
}
