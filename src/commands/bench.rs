//! `bico bench ...`: speed figures of the hot paths, printed (never asserted).

use std::process::ExitCode;

use crate::cli::{BackendArg, NetSizeArg};

/// `bico bench solver`.
pub fn solver(reps: usize, seed: u64) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(reps > 0, "--reps must be at least 1");
    let report = bico_estimator::solver::bench::bench_solver(reps, seed);
    println!("{report}");
    Ok(ExitCode::SUCCESS)
}

/// The benchmarks' network of one class for a named size.
fn net_config(size: NetSizeArg) -> bico_estimator::net::BicoNetConfig {
    use bico_estimator::net::BicoNetConfig;
    match size {
        NetSizeArg::Small => BicoNetConfig::small(1),
        NetSizeArg::Paper => BicoNetConfig::paper(1),
    }
}

/// `bico bench infer`: ms per instance of the forward, the solver and both, and peak RSS.
pub fn infer(config: NetSizeArg, reps: usize, seed: u64) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(reps > 0, "--reps must be at least 1");
    let c = net_config(config);
    println!(
        "{}",
        bico_estimator::infer::bench::bench_infer(&c, config.name(), reps, seed)
    );
    Ok(ExitCode::SUCCESS)
}

/// `bico bench train`: ms per Adam step, training instances/s and peak RSS.
pub fn train(
    config: NetSizeArg,
    batch: usize,
    steps: usize,
    seed: u64,
) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        batch > 0 && steps > 0,
        "--batch and --steps must be at least 1"
    );
    let c = net_config(config);
    let r = bico_estimator::train::bench::bench_train(&c, config.name(), batch, steps, seed)
        .map_err(|e| anyhow::anyhow!("training step failed: {e}"))?;
    println!("{r}");
    Ok(ExitCode::SUCCESS)
}

/// `bico bench train-loop`: the study's training loop on `frames` freshly generated frames of
/// `recipe`'s training set, `epochs` epochs; prints the whole loop's and the steps' instances/s
/// and the peak RSS.
pub fn train_loop(
    recipe: &std::path::Path,
    frames: usize,
    epochs: usize,
) -> anyhow::Result<ExitCode> {
    use crate::study::recipe::StudyRecipe;
    anyhow::ensure!(
        frames > 0 && epochs > 0,
        "--frames and --epochs must be at least 1"
    );
    let mut s = StudyRecipe::load(recipe)?;
    s.train.epochs = epochs;
    let work = std::env::temp_dir().join(format!("bico-train-loop-{}", std::process::id()));
    let r = train_loop_in(&s, recipe, frames, epochs, &work);
    let _ = std::fs::remove_dir_all(&work);
    r
}

fn train_loop_in(
    s: &crate::study::recipe::StudyRecipe,
    recipe: &std::path::Path,
    frames: usize,
    epochs: usize,
    work: &std::path::Path,
) -> anyhow::Result<ExitCode> {
    use crate::study::{estimate, generate};
    let mut t = generate::targets(s, recipe, &work.join("data"))?
        .into_iter()
        .find(|t| t.name == "train")
        .ok_or_else(|| anyhow::anyhow!("{}: no training set", recipe.display()))?;
    t.recipe.frames = frames as u32;
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    let t_gen = std::time::Instant::now();
    generate::run_target(&t, jobs)?;
    let gen_s = t_gen.elapsed().as_secs_f64();
    let run = work.join("run");
    let t0 = std::time::Instant::now();
    estimate::train(s, &t.dir, &run)?;
    let wall = t0.elapsed().as_secs_f64();
    let log = crate::study::run::training_log(&run)?.unwrap_or_default();
    let instances: usize = log.steps.iter().map(|r| r.instances).sum();
    println!(
        "train loop ({}, {frames} frames generated in {gen_s:.1} s, {epochs} epochs, {} steps, {} validation points): \
         {:.1} instances/s over the whole loop (sampling, steps, validation, checkpoints), \
         {:.1} instances/s in optimiser steps; peak RSS {:.0} MiB",
        recipe.display(),
        log.steps.len(),
        log.val.len(),
        instances as f64 / wall,
        log.step_instances_per_s,
        bico_dataset::io::peak_rss_mib().unwrap_or(f64::NAN)
    );
    Ok(ExitCode::SUCCESS)
}

/// `bico bench score`: the time of matching and scoring `n` estimates; with `rotation_digits`,
/// every estimated rotation entry is rounded to that many decimals first.
pub fn score(n: usize, seed: u64, rotation_digits: Option<u32>) -> anyhow::Result<ExitCode> {
    use bico_dataset::eval;

    anyhow::ensure!(n > 0, "--estimates must be at least 1");
    let (models, gts, mut ests) = eval::synthetic_workload(n, seed)?;
    if let Some(d) = rotation_digits {
        let scale = 10f64.powi(d as i32);
        let mut worst = 0.0f64;
        for e in &mut ests {
            let r = e
                .pose
                .r
                .to_cols_array()
                .map(|x| (x * scale).round() / scale);
            e.pose.r = glam::DMat3::from_cols_array(&r);
            worst = worst.max(e.pose.orthonormality_error());
        }
        println!("rotations rounded to {d} decimals: max |R R^T - I| = {worst:.2e}");
    }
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

/// `bico bench study-score`: the time of the study's score stage on the finished study in
/// `dir` (its recipe from `study_recipe.json`), overlays drawn into a temporary folder.
pub fn study_score(
    dir: &std::path::Path,
    real_data: Option<&std::path::Path>,
) -> anyhow::Result<ExitCode> {
    use crate::study::{generate, recipe::StudyRecipe, run};
    use anyhow::Context;
    let file = dir.join("study_recipe.json");
    let text =
        std::fs::read_to_string(&file).with_context(|| format!("reading {}", file.display()))?;
    let s: StudyRecipe = serde_json::from_str(&text)
        .with_context(|| format!("parsing {} as a study recipe", file.display()))?;
    let tmp = std::env::temp_dir().join(format!("bico-bench-study-score-{}", std::process::id()));
    let paths = run::StudyPaths {
        report: tmp.clone(),
        ..run::StudyPaths::new(dir)
    };
    let mut bins = generate::test_bins(&s, &paths.data);
    if let (Some(_), Some(root)) = (&s.real, run::real_data_root(real_data)) {
        let real = generate::real_datasets(&s, &root)?;
        bins.extend(generate::real_bins(&s, &real));
    }
    let t0 = std::time::Instant::now();
    let r = run::collect(&s, &bins, &paths);
    let secs = t0.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&tmp);
    let r = r?;
    let cells: usize = r.sweeps.iter().map(|sw| sw.bins.len()).sum::<usize>() * r.variants.len();
    println!(
        "study score stage of {} ({} bins x {} variants = {cells} cells, {} resamples, {} paired \
         tests, {} breakdown points, {} threads)",
        dir.display(),
        r.sweeps.iter().map(|sw| sw.bins.len()).sum::<usize>(),
        r.variants.len(),
        r.bootstrap_samples,
        r.paired.len(),
        r.sweeps.iter().map(|sw| sw.breakdown.len()).sum::<usize>(),
        rayon::current_num_threads()
    );
    println!("study score seconds: {secs:.3}");
    Ok(ExitCode::SUCCESS)
}

/// `bico bench render`: render-only and to-disk frames/s of the generator per backend.
pub fn render(
    models: Option<&std::path::Path>,
    frames: usize,
    jobs: usize,
    backends: &[BackendArg],
) -> anyhow::Result<ExitCode> {
    use bico_generator::job::bench;
    anyhow::ensure!(frames > 0, "--frames must be at least 1");
    let backends: Vec<bico_generator::render::Backend> =
        backends.iter().map(|&b| b.into()).collect();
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
