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

/// The recipe of `bico bench score-bop19`'s test split: 6-object scenes of `objects` (mesh
/// paths in mm, or built-in names) through the LineMOD Kinect v1 camera with its depth noise.
fn bop19_bench_recipe(objects: &[String], frames: u32, seed: u64) -> String {
    let mut s = format!(
        "name = \"bench-bop19\"\nframes = {frames}\nseed = {seed}\nsplit = \"test\"\n\n\
         [camera]\ncam_K = [572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0]\n\
         width = 640\nheight = 480\n\n"
    );
    for o in objects {
        if o.ends_with(".ply") {
            s.push_str(&format!("[[objects]]\nobject = {o:?}\nscale = 0.001\n"));
        } else {
            s.push_str(&format!("[[objects]]\nobject = {o:?}\n"));
        }
    }
    s.push_str(
        "\n[images]\nrgb = \"jpg\"\ndepth_scale = 1.0\n\n[compose]\ninstances = [6, 6]\n\
         distractors = [0, 0]\n\n[compose.placement]\nmode = \"table\"\nextent_m = [0.5, 0.5]\n\n\
         [compose.camera]\ndistance_m = [0.65, 1.3]\n\
         elevation_deg = [20.0, 70.0]\nazimuth_deg = [0.0, 360.0]\nroll_deg = [-10.0, 10.0]\n\
         look_at_jitter_m = 0.05\n\n[[sensor.depth]]\nmodel = \"kinect_v1\"\n",
    );
    s
}

/// `bico bench score-bop19`: generates (or reuses, under `work`) a test split of 6-object
/// LM-O scenes, perturbs its ground truth into `n` estimates and times
/// `bico score --protocol bop19` on them.
pub fn score_bop19(
    n: usize,
    models: Option<&std::path::Path>,
    seed: u64,
    work: Option<&std::path::Path>,
) -> anyhow::Result<ExitCode> {
    use anyhow::Context;

    anyhow::ensure!(n > 0, "--estimates must be at least 1");
    let models = models.map(std::path::Path::to_path_buf).or_else(|| {
        std::env::var_os("BICO_REAL_DATA").map(|r| std::path::PathBuf::from(r).join("lmo/models"))
    });
    let mut objects: Vec<String> = Vec::new();
    if let Some(dir) = &models {
        let dir = std::fs::canonicalize(dir).with_context(|| format!("{}", dir.display()))?;
        for e in std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))? {
            let p = e?.path();
            let name = p.file_name().and_then(|f| f.to_str()).unwrap_or_default();
            if name.starts_with("obj_") && name.ends_with(".ply") {
                objects.push(p.display().to_string());
            }
        }
        objects.sort();
        anyhow::ensure!(
            !objects.is_empty(),
            "{}: no obj_*.ply models",
            dir.display()
        );
        println!(
            "models: {} LM-O-style meshes from {}",
            objects.len(),
            dir.display()
        );
    } else {
        eprintln!(
            "note: no --models and no BICO_REAL_DATA; using the built-in LineMOD-like objects"
        );
        objects = ["drill", "mug", "clamp", "bottle", "spatula", "wood_block"]
            .map(String::from)
            .to_vec();
    }
    let (work, remove) = match work {
        Some(w) => (w.to_path_buf(), false),
        None => (
            std::env::temp_dir().join(format!("bico-bench-bop19-{}", std::process::id())),
            true,
        ),
    };
    let out = score_bop19_in(n, &objects, seed, &work);
    if remove {
        let _ = std::fs::remove_dir_all(&work);
    }
    out
}

/// [`score_bop19`] in the folder `work`.
fn score_bop19_in(
    n: usize,
    objects: &[String],
    seed: u64,
    work: &std::path::Path,
) -> anyhow::Result<ExitCode> {
    use anyhow::Context;
    use bico_dataset::bop::{Dataset, Estimate};
    use bico_dataset::Pose;
    use glam::{DMat3, DVec3};
    use rand::{RngExt, SeedableRng};

    std::fs::create_dir_all(work).with_context(|| format!("creating {}", work.display()))?;
    let frames = n.div_ceil(6) as u32;
    let recipe_path = work.join("bench-bop19.toml");
    bico_dataset::io::write_atomic(
        &recipe_path,
        bop19_bench_recipe(objects, frames, seed).as_bytes(),
    )?;
    let recipe = bico_generator::recipe::Recipe::load(&recipe_path)?;
    let data = work.join("data");
    let t_gen = std::time::Instant::now();
    let opts = bico_generator::job::JobOptions {
        backend: bico_generator::render::Backend::Raster,
        jobs: 2,
        ..bico_generator::job::JobOptions::new(&data)
    };
    let bar = indicatif::ProgressBar::new(0);
    let progress = |p: bico_generator::job::Progress| {
        bar.set_length(p.total);
        bar.set_position(p.done);
    };
    let summary = bico_generator::job::run(&recipe, &recipe_path, &opts, &progress)
        .with_context(|| format!("generating the bench split into {}", data.display()))?;
    bar.finish_and_clear();
    println!(
        "generated {} frames ({} new) in {:.1} s with {}",
        summary.frames_in_shard,
        summary.frames_written,
        t_gen.elapsed().as_secs_f64(),
        summary.backend
    );

    // One estimate per GT instance: a rotation error up to 30° about a random axis and an
    // offset up to 3 cm; one in ten 20-40 cm off (no VSD render: the spheres do not overlap).
    let ds = Dataset::open(&data).with_context(|| format!("opening {}", data.display()))?;
    let sp = ds
        .split("test")
        .context("the generated dataset has no test split")?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let unit = |rng: &mut rand_chacha::ChaCha8Rng| loop {
        let v = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let l = v.length();
        if l > 1e-3 && l <= 1.0 {
            return v / l;
        }
    };
    let mut ests = Vec::new();
    'scenes: for scene in sp.scenes() {
        for &im_id in scene.frame_ids()? {
            for g in scene.gt(im_id)?.iter() {
                if ests.len() == n {
                    break 'scenes;
                }
                let angle = rng.random_range(0.0..30f64).to_radians();
                let r = DMat3::from_axis_angle(unit(&mut rng), angle) * g.pose.r;
                let off = if rng.random_bool(0.1) {
                    rng.random_range(0.2..0.4)
                } else {
                    rng.random_range(0.0..0.03)
                };
                let t = g.pose.t + unit(&mut rng) * off;
                ests.push(Estimate {
                    scene_id: scene.id(),
                    im_id,
                    obj_id: g.obj_id,
                    score: rng.random_range(0.0..1.0),
                    pose: Pose::new(r, t),
                    time: -1.0,
                });
            }
        }
    }
    let csv = work.join("bench-bop19_test.csv");
    bico_dataset::bop::write_results(&csv, &ests)?;
    println!("{} estimates written to {}", ests.len(), csv.display());
    let t0 = std::time::Instant::now();
    super::score_bop19::score(
        &data,
        &csv,
        "test",
        &super::score_bop19::Bop19Options {
            visib_gt_min: 0.1,
            dump_renders: None,
        },
        None,
    )?;
    println!(
        "bop19 score seconds: {:.3} ({} estimates, {} threads)",
        t0.elapsed().as_secs_f64(),
        ests.len(),
        rayon::current_num_threads()
    );
    Ok(ExitCode::SUCCESS)
}
