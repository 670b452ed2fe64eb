//! Running a study: generate → train → evaluate → score → report, each finished stage skipped
//! on a rerun into the same folder.
//!
//! Layout of the output folder `OUT`:
//! - `study_recipe.json`: the parsed recipe; a rerun with a different recipe is refused;
//! - `data/<name>/`: the generated BOP datasets (train, occlusion, noise_<sweep>, masks) and each
//!   mask-quality sweep's copy of `masks` with perturbed masks (mask_<sweep>, `super::masks`);
//! - `run/`: the training run (estimator::run layout); `run_real/`: the sim-to-real network;
//! - `estimates/<dataset>/<split>/<variant>.csv`: BOP19 results of every variant;
//! - `stages/<stage>.json`: written when a stage completed (its wall time); its presence skips it;
//! - `results.json` and `report/`.
//!
//! Everything random is seeded from the recipe, so two runs give the same numbers (timings
//! aside). This module orchestrates; it never computes a metric or draws a plot itself.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use bico_dataset::bop::{self, Dataset};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::breakdown;
use super::degrade;
use super::estimate;
use super::external;
use super::generate::{self, TestBin};
use super::masks;
use super::recipe::{derive_seed, StudyRecipe};
use super::results::*;
use super::score::{random_baselines, write_overlays, RandomBaselines, Scorer};
use super::stats::{make_cell_with_resamples, paired_test, pooled_cell, CellResamples, Metric};

/// The folders of a study run.
#[derive(Debug, Clone)]
pub struct StudyPaths {
    /// `OUT`.
    pub root: PathBuf,
    /// `OUT/data`.
    pub data: PathBuf,
    /// `OUT/run`.
    pub run: PathBuf,
    /// `OUT/run_real`: the sim-to-real network of the `[real]` section.
    pub run_real: PathBuf,
    /// `OUT/report`.
    pub report: PathBuf,
}

impl StudyPaths {
    /// The layout under `root`.
    pub fn new(root: &Path) -> Self {
        Self {
            root: root.to_path_buf(),
            data: root.join("data"),
            run: root.join("run"),
            run_real: root.join("run_real"),
            report: root.join("report"),
        }
    }

    /// Folder of the estimates of `split` of dataset `dir`.
    pub fn estimates(&self, dir: &Path, split: &str) -> PathBuf {
        let name = dir
            .file_name()
            .map_or("data".into(), |n| n.to_string_lossy().into_owned());
        self.root.join("estimates").join(name).join(split)
    }

    fn marker(&self, stage: &str) -> PathBuf {
        self.root.join("stages").join(format!("{stage}.json"))
    }
}

#[derive(Serialize, Deserialize)]
struct Marker {
    seconds: f64,
}

/// Runs `f` unless the stage's marker exists; records its time either way.
fn stage(
    paths: &StudyPaths,
    name: &str,
    times: &mut Vec<StageTime>,
    f: impl FnOnce() -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let marker = paths.marker(name);
    if let Ok(text) = std::fs::read_to_string(&marker) {
        if let Ok(m) = serde_json::from_str::<Marker>(&text) {
            eprintln!("study: {name}: already complete, skipped");
            times.push(StageTime {
                stage: name.to_string(),
                seconds: m.seconds,
                skipped: true,
            });
            return Ok(());
        }
    }
    eprintln!("study: {name} ...");
    let t0 = Instant::now();
    f().with_context(|| format!("study stage {name}"))?;
    let seconds = t0.elapsed().as_secs_f64();
    eprintln!("study: {name}: {seconds:.1} s");
    if let Some(dir) = marker.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    bico_dataset::io::write_atomic(
        &marker,
        serde_json::to_string(&Marker { seconds })?.as_bytes(),
    )
    .with_context(|| format!("writing {}", marker.display()))?;
    times.push(StageTime {
        stage: name.to_string(),
        seconds,
        skipped: false,
    });
    Ok(())
}

/// `git rev-parse HEAD` in the current folder, or "unknown".
pub fn git_revision() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// The recipe without what only the score and report stages read (`evaluate.external`,
/// `evaluate.overlay_variant`): two recipes equal in this form share every earlier stage.
fn stage_recipe(s: &StudyRecipe) -> anyhow::Result<serde_json::Value> {
    let mut v = serde_json::to_value(s)?;
    if let Some(e) = v.get_mut("evaluate").and_then(|e| e.as_object_mut()) {
        e.remove("external");
        e.remove("overlay_variant");
        e.remove("bop19");
    }
    Ok(v)
}

/// Records the recipe in `OUT/study_recipe.json`; a folder holding a study of another recipe is
/// refused, except that external estimators, the overlay variant and `bop19` may change (they
/// only affect the score and report stages, which always run).
fn guard_recipe(paths: &StudyPaths, s: &StudyRecipe) -> anyhow::Result<()> {
    std::fs::create_dir_all(&paths.root)
        .with_context(|| format!("creating {}", paths.root.display()))?;
    let file = paths.root.join("study_recipe.json");
    let text = serde_json::to_string_pretty(s)?;
    if let Ok(old) = std::fs::read_to_string(&file) {
        if old == text {
            return Ok(());
        }
        let same = serde_json::from_str::<StudyRecipe>(&old)
            .ok()
            .map(|o| stage_recipe(&o))
            .transpose()?
            .is_some_and(|o| o == stage_recipe(s).unwrap_or_default());
        if !same {
            bail!(
                "{} holds a study with another recipe; use a new --out folder (or delete it); \
                 only [[evaluate.external]], evaluate.overlay_variant and evaluate.bop19 may change \
                 in place",
                paths.root.display()
            );
        }
    }
    bico_dataset::io::write_atomic(&file, text.as_bytes())
        .with_context(|| format!("writing {}", file.display()))
}

/// Loads the recipe (external paths made absolute) and guards the output folder.
fn open_study(recipe_file: &Path, paths: &StudyPaths) -> anyhow::Result<StudyRecipe> {
    let mut s = StudyRecipe::load(recipe_file)?;
    external::resolve_paths(&mut s, recipe_file);
    // Every generator recipe the study names is loaded (and refused) before anything is written
    // into the output folder.
    generate::targets(&s, recipe_file, &paths.data)?;
    if let Some(dir) = &s.train.pretrained {
        check_pretrained(&s, Path::new(dir))
            .with_context(|| format!("{}: train.pretrained", recipe_file.display()))?;
    }
    guard_recipe(paths, &s)?;
    Ok(s)
}

/// The run folder whose network the study evaluates: `[train] pretrained`, else `OUT/run`.
fn study_run(s: &StudyRecipe, paths: &StudyPaths) -> PathBuf {
    s.train
        .pretrained
        .as_ref()
        .map_or_else(|| paths.run.clone(), PathBuf::from)
}

/// A pretrained run must hold a readable manifest whose objects include every object of the
/// study (the built-in objects get the ids 1, 2, ... in the order of `[study] objects`).
fn check_pretrained(s: &StudyRecipe, dir: &Path) -> anyhow::Result<()> {
    let m = bico_estimator::run::read_manifest(dir)
        .with_context(|| format!("reading the run {}", dir.display()))?;
    let best = dir.join(bico_estimator::run::BEST_CKPT);
    if !best.is_file() {
        bail!(
            "{} has no {}",
            dir.display(),
            bico_estimator::run::BEST_CKPT
        );
    }
    let missing: Vec<u32> = (1..=s.study.objects.len() as u32)
        .filter(|id| !m.objects.contains(id))
        .collect();
    if !missing.is_empty() {
        bail!(
            "the run {} was trained on objects {:?}; the study's objects {:?} need ids 1..={}, \
             missing {missing:?}",
            dir.display(),
            m.objects,
            s.study.objects,
            s.study.objects.len()
        );
    }
    Ok(())
}

/// The generate stages: the generator targets, then every mask-quality sweep's perturbed copy.
fn generate_all(
    s: &StudyRecipe,
    recipe_file: &Path,
    paths: &StudyPaths,
    jobs: usize,
    times: &mut Vec<StageTime>,
) -> anyhow::Result<()> {
    for t in generate::targets(s, recipe_file, &paths.data)? {
        if t.name == "train" && s.train.pretrained.is_some() {
            continue;
        }
        stage(paths, &format!("generate_{}", t.name), times, || {
            generate::run_target(&t, jobs)?;
            // Noise and distance sweeps: what each level does to the objects, in physical units.
            let levels = t.recipe.sensor.noise_levels.len();
            if levels > 1 && (t.name.starts_with("noise_") || t.name.starts_with("distance")) {
                let splits: Vec<String> = (0..levels).map(|k| format!("test_noise{k}")).collect();
                let q = degrade::measure_noise(&t.dir, "test_noise0", &splits)?;
                for l in &q.levels {
                    eprintln!(
                        "study: {}: {}: depth change σ {} mm (robust), {} mm RMS, {} of the \
                         object pixels lost, RGB change {} grey levels RMS, mean object depth {} m",
                        t.name,
                        l.split,
                        l.depth_sigma_mm.map_or("-".into(), |v| format!("{v:.2}")),
                        l.depth_rms_mm.map_or("-".into(), |v| format!("{v:.2}")),
                        l.depth_lost
                            .map_or("-".into(), |v| format!("{:.1} %", 100.0 * v)),
                        l.rgb_rms.map_or("-".into(), |v| format!("{v:.1}")),
                        l.mean_depth_m.map_or("-".into(), |v| format!("{v:.2}")),
                    );
                }
            }
            Ok(())
        })?;
    }
    for sw in s.holes.iter().flat_map(|h| h.effective_sweeps()) {
        let name = generate::holes_sweep_name(sw.name());
        stage(paths, &format!("generate_{name}"), times, || {
            let seed = derive_seed(s.study.seed, &format!("holes/{}", sw.name()));
            let q = degrade::build_holes(
                &paths.data.join("holes"),
                &generate::holes_dir(&paths.data, sw.name()),
                &sw,
                seed,
            )?;
            for l in &q.levels {
                eprintln!(
                    "study: {name}: {:.0} % requested: {} dropped on average over {} instances \
                     (largest deviation {})",
                    100.0 * l.level,
                    l.mean_dropped
                        .map_or("-".into(), |v| format!("{:.1} %", 100.0 * v)),
                    l.instances,
                    l.max_deviation
                        .map_or("-".into(), |v| format!("{:.2} %", 100.0 * v)),
                );
            }
            Ok(())
        })?;
    }
    if let Some(t) = &s.truncation {
        stage(paths, "generate_truncation", times, || {
            let rec = degrade::build_truncation(
                &generate::truncation_source_dir(&paths.data),
                &generate::truncation_dir(&paths.data),
                t.effective_bins(&s.occlusion),
                derive_seed(s.study.seed, "truncation"),
            )?;
            eprintln!(
                "study: truncation: {} of {} frames' targets in their bin",
                rec.in_bin,
                rec.frames.len()
            );
            Ok(())
        })?;
    }
    for sw in s.masks.iter().flat_map(|m| m.effective_sweeps()) {
        let name = generate::mask_sweep_name(sw.name());
        stage(paths, &format!("generate_{name}"), times, || {
            let seed = derive_seed(s.study.seed, &format!("masks/{}", sw.name()));
            let q = masks::build_sweep(
                &generate::mask_source_dir(&paths.data),
                &generate::mask_sweep_dir(&paths.data, sw.name()),
                &sw,
                seed,
            )?;
            for l in &q.levels {
                eprintln!(
                    "study: {name}: {}: mean IoU with the true mask {} over {} instances ({} \
                     given masks empty)",
                    masks::level_label(sw.kind, l.level),
                    l.mean_iou.map_or("-".into(), |v| format!("{v:.3}")),
                    l.instances,
                    l.empty_given
                );
            }
            Ok(())
        })?;
    }
    Ok(())
}

/// `bico study --export-bop DIR`: runs (or reuses) the generate stages into `out` and writes
/// every test split as a BOP dataset under `export` (see [`external::export_bop`]); the real
/// datasets of a `[real]` section are included when the real-data folder is given. Returns the
/// split ids.
pub fn export_study(
    recipe_file: &Path,
    out: &Path,
    export: &Path,
    real_data: Option<&Path>,
) -> anyhow::Result<Vec<String>> {
    let paths = StudyPaths::new(out);
    let s = open_study(recipe_file, &paths)?;
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut times = Vec::new();
    generate_all(&s, recipe_file, &paths, jobs, &mut times)?;
    let mut bins = generate::test_bins(&s, &paths.data);
    if let (Some(_), Some(root)) = (&s.real, real_data_root(real_data)) {
        let real = generate::real_datasets(&s, &root)?;
        bins.extend(generate::real_bins(&s, &real));
    }
    external::export_bop(
        &s,
        &bins,
        &|d: &Path, sp: &str| paths.estimates(d, sp),
        export,
    )
}

/// The real-data folder of the `[real]` section: `flag`, else `$BICO_REAL_DATA`; `None` (the
/// section is skipped, with a message) when neither is given.
pub fn real_data_root(flag: Option<&Path>) -> Option<PathBuf> {
    flag.map(Path::to_path_buf).or_else(|| {
        std::env::var_os("BICO_REAL_DATA")
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    })
}

/// Runs (or resumes) the whole study and writes `OUT/results.json` and `OUT/report/`.
/// `real_data` is the folder of the real BOP datasets for the `[real]` section (see
/// [`real_data_root`]).
pub fn run_study(
    recipe_file: &Path,
    out: &Path,
    real_data: Option<&Path>,
) -> anyhow::Result<StudyResults> {
    let paths = StudyPaths::new(out);
    let s = open_study(recipe_file, &paths)?;
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut times = Vec::new();
    generate_all(&s, recipe_file, &paths, jobs, &mut times)?;
    let run = study_run(&s, &paths);
    if s.train.pretrained.is_some() {
        eprintln!(
            "study: train: skipped, the network of {} is studied",
            run.display()
        );
    } else {
        stage(&paths, "train", &mut times, || {
            estimate::train(&s, &paths.data.join("train"), &paths.run)
        })?;
    }
    let mut bins = generate::test_bins(&s, &paths.data);
    let real_root = s.real.as_ref().and_then(|_| real_data_root(real_data));
    let mut real_skipped = None;
    match (&s.real, &real_root) {
        (Some(rs), Some(root)) => {
            let real = generate::real_datasets(&s, root)?;
            if let Some(t) = generate::real_target(&s, recipe_file, &real, &paths.data)? {
                stage(&paths, "generate_real_train", &mut times, || {
                    generate::run_target(&t, jobs).map(|_| ())
                })?;
                let epochs = rs.epochs.unwrap_or(s.train.epochs);
                stage(&paths, "train_real", &mut times, || {
                    estimate::train_with(&s, &t.dir, &paths.run_real, epochs, s.train_real_seed())
                })?;
            }
            bins.extend(generate::real_bins(&s, &real));
        }
        (Some(_), None) => {
            let why = "the [real] sim-to-real section was skipped: give --real-data DIR or set \
                       BICO_REAL_DATA to the folder of real BOP datasets";
            eprintln!("study: {why}");
            real_skipped = Some(why.to_string());
        }
        _ => {}
    }
    let mut splits: Vec<(PathBuf, String)> = bins
        .iter()
        .map(|b| (b.dir.clone(), b.split.clone()))
        .collect();
    splits.dedup();
    for (dir, split) in &splits {
        let name = format!(
            "evaluate_{}_{split}",
            dir.file_name()
                .map_or("data".into(), |n| n.to_string_lossy())
        );
        let est_dir = paths.estimates(dir, split);
        let is_real = bins
            .iter()
            .any(|b| b.sweep == generate::REAL_SWEEP && b.dir == *dir);
        let run_dir = if is_real { &paths.run_real } else { &run };
        stage(&paths, &name, &mut times, || {
            estimate::estimate(&s, dir, split, run_dir, &est_dir)
        })?;
    }
    eprintln!("study: score ...");
    let t0 = Instant::now();
    let mut results = collect(&s, &bins, &paths)?;
    let seconds = t0.elapsed().as_secs_f64();
    eprintln!("study: score: {seconds:.1} s");
    times.push(StageTime {
        stage: "score".into(),
        seconds,
        skipped: false,
    });
    results.stages = times;
    results.real_skipped = real_skipped;
    results.training = training_log(&run)?;
    let t0 = Instant::now();
    crate::report::markdown::write_report(&results, &paths.report)?;
    results.stages.push(StageTime {
        stage: "report".into(),
        seconds: t0.elapsed().as_secs_f64(),
        skipped: false,
    });
    // The report's stage table then includes its own time.
    crate::report::markdown::write_report(&results, &paths.report)?;
    let bad = results.non_finite_numbers();
    if !bad.is_empty() {
        bail!("the study produced non-finite numbers: {}", bad.join("; "));
    }
    results.save(&paths.root.join("results.json"))?;
    Ok(results)
}

/// Scores every variant on every bin, adds the random baseline, pools, tests and draws overlays.
///
/// Each (dataset, split, variant) is scored once, with one metric index per object shared by
/// every split and variant, and by every dataset with the same model ([`Scorer`]); a bin only
/// filters its split's rows (the occlusion bins share one split). The statistics (every interval a
/// bootstrap over the stored per-instance errors) and the paired tests then run in parallel.
/// The numbers do not depend on the thread count.
pub fn collect(
    s: &StudyRecipe,
    bins: &[TestBin],
    paths: &StudyPaths,
) -> anyhow::Result<StudyResults> {
    let seeds = s.seeds();
    let seed_of = |k: &str| seeds.iter().find(|x| x.0 == k).map_or(0, |x| x.1);
    let (variants, externals) = study_variants(s);
    let c = Collect {
        s,
        bins,
        paths,
        variants,
        b_n: s.study.bootstrap_samples,
        boot: seed_of("bootstrap"),
    };

    let datasets = open_datasets(bins)?;
    check_external_splits(s, bins)?;
    let t = Instant::now();
    let scored = c.score_splits(&datasets)?;
    let t_match = t.elapsed().as_secs_f64();
    let split_of = |tb: &TestBin| &scored[&(tb.dir.clone(), tb.split.clone())];
    let jobs = grid(bins.len(), c.variants.len());
    let t = Instant::now();
    let mut cells = c.bin_cells(&jobs, &split_of);
    let t_cells = t.elapsed().as_secs_f64();
    if s.evaluate.bop19 {
        c.add_bop19(&jobs, &mut cells, &datasets)?;
    }
    let t = Instant::now();
    c.add_overlays(&jobs, &mut cells, &datasets, &split_of)?;
    let t_overlays = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (mut sweeps, boots) = c.group_sweeps(cells);
    c.add_pooled(&mut sweeps, &boots);
    let t_pooled = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let pairs = comparison_pairs(&c.variants, &externals);
    let paired = c.paired_tests(&sweeps, &pairs);
    eprintln!(
        "study: score: estimates and errors {t_match:.1} s, bin cells {t_cells:.1} s, overlays \
         {t_overlays:.1} s, pooled cells {t_pooled:.1} s, paired tests {:.1} s",
        t.elapsed().as_secs_f64()
    );
    Ok(StudyResults {
        schema: SCHEMA_VERSION,
        name: s.study.name.clone(),
        git_rev: git_revision(),
        recipe: serde_json::to_value(s)?,
        seeds,
        stages: Vec::new(),
        variants: c.variants,
        bootstrap_samples: c.b_n,
        sweeps,
        paired,
        real_skipped: None,
        training: None,
    })
}

/// The study's variants in result order (the recipe's, its externals, then the two random
/// baselines), and the externals' names alone.
fn study_variants(s: &StudyRecipe) -> (Vec<String>, Vec<String>) {
    let mut variants = s.evaluate.variants.clone();
    let externals: Vec<String> = s.evaluate.external.iter().map(|e| e.name.clone()).collect();
    variants.extend(externals.iter().cloned());
    variants.push(RANDOM_VARIANT.to_string());
    variants.push(RANDOM_SCENE_VARIANT.to_string());
    (variants, externals)
}

/// Every dataset a bin reads, opened once.
fn open_datasets(bins: &[TestBin]) -> anyhow::Result<BTreeMap<PathBuf, Dataset>> {
    let mut datasets: BTreeMap<PathBuf, Dataset> = BTreeMap::new();
    for tb in bins {
        if !datasets.contains_key(&tb.dir) {
            let ds =
                Dataset::open(&tb.dir).with_context(|| format!("opening {}", tb.dir.display()))?;
            datasets.insert(tb.dir.clone(), ds);
        }
    }
    Ok(datasets)
}

/// Refuses an external estimator that names a split the study does not have.
fn check_external_splits(s: &StudyRecipe, bins: &[TestBin]) -> anyhow::Result<()> {
    let known: std::collections::BTreeSet<String> = external::study_splits(bins)
        .into_iter()
        .map(|x| x.2)
        .collect();
    for e in &s.evaluate.external {
        external::check_unknown_splits(e, &known)?;
    }
    Ok(())
}

/// Every (outer, variant) index pair, outer-major: the order of the cells of a bin list (or
/// of the pooled cells of a sweep list) with `n_variants` variants each.
fn grid(n_outer: usize, n_variants: usize) -> Vec<(usize, usize)> {
    (0..n_outer)
        .flat_map(|o| (0..n_variants).map(move |vi| (o, vi)))
        .collect()
}

/// What every step of [`collect`] reads: the recipe, the bins, the folders, the variants (in
/// result order), the bootstrap sample count and the bootstrap seed.
struct Collect<'a> {
    s: &'a StudyRecipe,
    bins: &'a [TestBin],
    paths: &'a StudyPaths,
    variants: Vec<String>,
    b_n: usize,
    boot: u64,
}

impl Collect<'_> {
    /// Every split's rows, per variant (in `variants` order), and the overlay variant's
    /// estimates; each (dataset, split) scored once, its variants in parallel.
    fn score_splits(
        &self,
        datasets: &BTreeMap<PathBuf, Dataset>,
    ) -> anyhow::Result<BTreeMap<(PathBuf, String), SplitScores>> {
        let (s, variants) = (self.s, &self.variants);
        let random_seed = derive_seed(s.eval_seed(), "random");
        let mut scored: BTreeMap<(PathBuf, String), SplitScores> = BTreeMap::new();
        let mut scorer = Scorer::new();
        for (dir, ds) in datasets {
            for tb in self.bins.iter().filter(|b| b.dir == *dir) {
                let key = (dir.clone(), tb.split.clone());
                if scored.contains_key(&key) {
                    continue;
                }
                let gts = scorer
                    .split(ds, &tb.split, variants.len())
                    .with_context(|| format!("scoring split {} of {}", tb.split, dir.display()))?;
                let scorer = &scorer;
                let baselines = random_baselines(ds, &tb.split, random_seed)?;
                let per_variant: Vec<(Vec<InstanceResult>, Option<Vec<bop::Estimate>>)> = variants
                    .par_iter()
                    .map(|v| -> anyhow::Result<_> {
                        let ests = self.estimates_of(ds, dir, &tb.split, v, &baselines)?;
                        let rows = scorer.rows(&gts, &ests).with_context(|| {
                            format!("scoring {v} on split {} of {}", tb.split, dir.display())
                        })?;
                        let keep = (*v == s.evaluate.overlay_variant).then_some(ests);
                        Ok((rows, keep))
                    })
                    .collect::<anyhow::Result<_>>()?;
                let overlay_ests = per_variant.iter().find_map(|p| p.1.clone());
                scored.insert(
                    key,
                    SplitScores {
                        rows: per_variant.into_iter().map(|p| p.0).collect(),
                        overlay_ests,
                    },
                );
            }
        }
        eprintln!(
            "study: score: {} splits x {} variants matched, {} metric indices built",
            scored.len(),
            variants.len(),
            scorer.indices_built()
        );
        Ok(scored)
    }

    /// The estimates of variant `v` on `split` of dataset `ds` (folder `dir`): the random
    /// baselines taken from `baselines` (the split's), an external estimator's CSV read and
    /// checked, bico's own CSV read.
    fn estimates_of(
        &self,
        ds: &Dataset,
        dir: &Path,
        split: &str,
        v: &str,
        baselines: &RandomBaselines,
    ) -> anyhow::Result<Vec<bop::Estimate>> {
        let s = self.s;
        if v == RANDOM_VARIANT {
            Ok(baselines.random.clone())
        } else if v == RANDOM_SCENE_VARIANT {
            Ok(baselines.random_scene.clone())
        } else if let Some(e) = s.evaluate.external.iter().find(|e| e.name == v) {
            let f = external::results_file(e, &external::split_id(dir, split));
            external::read_external(&f, ds, split, v)
        } else {
            let f = self.paths.estimates(dir, split).join(format!("{v}.csv"));
            bop::read_results(&f).with_context(|| format!("reading {}", f.display()))
        }
    }

    /// `[evaluate] bop19`: the BOP19 average recalls of every (bin, variant) cell of `jobs`
    /// (each split read once; a bin scores the targets of its instances).
    fn add_bop19(
        &self,
        jobs: &[(usize, usize)],
        cells: &mut [(Cell, CellResamples)],
        datasets: &BTreeMap<PathBuf, Dataset>,
    ) -> anyhow::Result<()> {
        let t0 = Instant::now();
        let random_seed = derive_seed(self.s.eval_seed(), "random");
        let mut splits: Vec<(PathBuf, String)> = self
            .bins
            .iter()
            .map(|b| (b.dir.clone(), b.split.clone()))
            .collect();
        splits.sort();
        splits.dedup();
        for (dir, split) in &splits {
            let scorer = crate::commands::score_bop19::SplitScorer::new(dir, split)
                .with_context(|| format!("BOP19 scoring of split {split} of {}", dir.display()))?;
            let baselines = random_baselines(&datasets[dir], split, random_seed)?;
            for (vi, v) in self.variants.iter().enumerate() {
                let ests = self.estimates_of(&datasets[dir], dir, split, v, &baselines)?;
                for (k, &(bi, vj)) in jobs.iter().enumerate() {
                    let tb = &self.bins[bi];
                    if vj != vi || tb.dir != *dir || tb.split != *split {
                        continue;
                    }
                    let keep = |visib: f64| tb.filter.contains(Some(visib));
                    let f = scorer.ar(&ests, &keep, true).with_context(|| {
                        format!("BOP19 scoring of {v} on split {split} of {}", dir.display())
                    })?;
                    cells[k].0.bop19 = Some(f);
                }
            }
        }
        eprintln!(
            "study: score: BOP19 average recalls of {} splits x {} variants in {:.1} s",
            splits.len(),
            self.variants.len(),
            t0.elapsed().as_secs_f64()
        );
        Ok(())
    }

    /// One cell per (bin, variant) of `jobs` ([`grid`] of the bins), in parallel: the bin's
    /// rows of its split and their bootstrap resamples.
    fn bin_cells<'s>(
        &self,
        jobs: &[(usize, usize)],
        split_of: &(dyn Fn(&TestBin) -> &'s SplitScores + Sync),
    ) -> Vec<(Cell, CellResamples)> {
        jobs.par_iter()
            .map(|&(bi, vi)| {
                let tb = &self.bins[bi];
                let bin_seed = derive_seed(self.boot, &format!("{}/{}", tb.sweep, tb.label));
                // The rows' visible fractions are the split's (finite JSON numbers), so filtering
                // them here keeps the instances a filter on the raw errors kept.
                let rows: Vec<InstanceResult> = split_of(tb).rows[vi]
                    .iter()
                    .filter(|r| tb.filter.contains(r.visib_fract))
                    .cloned()
                    .collect();
                make_cell_with_resamples(&self.variants[vi], rows, self.b_n, bin_seed)
            })
            .collect()
    }

    /// Draws the overlay pictures of the overlay variant's cells (in parallel) and stores them
    /// in those cells.
    fn add_overlays<'s>(
        &self,
        jobs: &[(usize, usize)],
        cells: &mut [(Cell, CellResamples)],
        datasets: &BTreeMap<PathBuf, Dataset>,
        split_of: &(dyn Fn(&TestBin) -> &'s SplitScores + Sync),
    ) -> anyhow::Result<()> {
        let overlay_jobs: Vec<usize> = jobs
            .iter()
            .enumerate()
            .filter(|(_, &(_, vi))| self.variants[vi] == self.s.evaluate.overlay_variant)
            .map(|(k, _)| k)
            .collect();
        let cells_ref = &*cells;
        let overlays: Vec<(usize, Vec<Overlay>)> = overlay_jobs
            .par_iter()
            .map(|&k| -> anyhow::Result<_> {
                let (bi, vi) = jobs[k];
                let (tb, v) = (&self.bins[bi], &self.variants[vi]);
                let stem = format!(
                    "{}_{}_{v}",
                    tb.sweep,
                    tb.label.replace(|c: char| !c.is_ascii_alphanumeric(), "")
                );
                let ests = split_of(tb).overlay_ests.as_deref().unwrap_or_default();
                let o = write_overlays(
                    &datasets[&tb.dir],
                    &tb.split,
                    &cells_ref[k].0.instances,
                    ests,
                    &self.paths.report,
                    &stem,
                    v,
                )?;
                Ok((k, o))
            })
            .collect::<anyhow::Result<_>>()?;
        for (k, o) in overlays {
            cells[k].0.overlays = o;
        }
        Ok(())
    }

    /// Groups the cells (in [`grid`] order of the bins) into sweeps, in the bins' order of first
    /// appearance, with each bin's resamples grouped alike (per sweep, per bin, per variant).
    fn group_sweeps(
        &self,
        cells: Vec<(Cell, CellResamples)>,
    ) -> (Vec<Sweep>, Vec<Vec<Vec<CellResamples>>>) {
        let mut sweeps: Vec<Sweep> = Vec::new();
        let mut boots: Vec<Vec<Vec<CellResamples>>> = Vec::new();
        let mut cells = cells.into_iter();
        for tb in self.bins {
            let (bin_cells, bin_boots): (Vec<Cell>, Vec<CellResamples>) =
                cells.by_ref().take(self.variants.len()).unzip();
            let bin = BinResult {
                label: tb.label.clone(),
                x: tb.x,
                split: tb.split.clone(),
                cells: bin_cells,
                mask_iou: tb.mask_iou,
            };
            match sweeps.iter().position(|sw| sw.name == tb.sweep) {
                Some(i) => {
                    sweeps[i].bins.push(bin);
                    boots[i].push(bin_boots);
                }
                None => {
                    sweeps.push(Sweep {
                        name: tb.sweep.clone(),
                        axis: generate::sweep_axis(self.s, &tb.sweep, &self.paths.data),
                        bins: vec![bin],
                        pooled: Vec::new(),
                        breakdown: Vec::new(),
                    });
                    boots.push(vec![bin_boots]);
                }
            }
        }
        (sweeps, boots)
    }

    /// Fills each sweep's pooled cells, one per variant (computed in parallel), and its
    /// breakdown points (none for the real datasets).
    fn add_pooled(&self, sweeps: &mut [Sweep], boots: &[Vec<Vec<CellResamples>>]) {
        let variants = &self.variants;
        let pool_jobs = grid(sweeps.len(), variants.len());
        let pooled: Vec<Cell> = pool_jobs
            .par_iter()
            .map(|&(si, vi)| {
                let sw = &sweeps[si];
                let pool_seed = derive_seed(self.boot, &format!("{}/all", sw.name));
                let cells: Vec<&Cell> = sw
                    .bins
                    .iter()
                    .filter_map(|b| StudyResults::cell(b, &variants[vi]))
                    .collect();
                pooled_cell(&variants[vi], &cells, self.b_n, pool_seed)
            })
            .collect();
        let mut pooled = pooled.into_iter();
        for (sw, boots) in sweeps.iter_mut().zip(boots) {
            sw.pooled = pooled.by_ref().take(variants.len()).collect();
            // The real datasets are categories, not an axis: no breakdown point.
            if sw.name != generate::REAL_SWEEP {
                sw.breakdown = breakdown::sweep_breakdowns(sw, variants, boots);
            }
        }
    }

    /// Paired tests: every (sweep, pair, bin or all, metric), in parallel, kept in that order.
    fn paired_tests(&self, sweeps: &[Sweep], pairs: &[(String, String)]) -> Vec<PairedTest> {
        let mut tests: Vec<(usize, usize, Option<usize>, Metric)> = Vec::new();
        for (si, sw) in sweeps.iter().enumerate() {
            for pi in 0..pairs.len() {
                for bin in (0..sw.bins.len()).map(Some).chain(std::iter::once(None)) {
                    for m in [Metric::AddsAuc, Metric::AddsLt2cm, Metric::AdLt01d] {
                        tests.push((si, pi, bin, m));
                    }
                }
            }
        }
        tests
            .par_iter()
            .filter_map(|&(si, pi, bin, m)| {
                let sw = &sweeps[si];
                let (a, b) = &pairs[pi];
                let rows_of = |v: &str| -> Vec<InstanceResult> {
                    match bin {
                        Some(k) => StudyResults::cell(&sw.bins[k], v)
                            .map(|c| c.instances.clone())
                            .unwrap_or_default(),
                        None => sw
                            .bins
                            .iter()
                            .filter_map(|bin| StudyResults::cell(bin, v))
                            .flat_map(|c| c.instances.iter().cloned())
                            .collect(),
                    }
                };
                let label = bin.map_or("all".to_string(), |k| sw.bins[k].label.clone());
                let seed = derive_seed(
                    self.boot,
                    &format!("paired/{}/{label}/{a}/{b}/{}", sw.name, m.key()),
                );
                paired_test(
                    &sw.name,
                    &label,
                    m,
                    a,
                    &rows_of(a),
                    b,
                    &rows_of(b),
                    self.b_n,
                    seed,
                )
            })
            .collect()
    }
}

/// One split's scoring: every variant's rows (all GT instances of the split, in the study's
/// variant order) and the overlay variant's estimates.
struct SplitScores {
    rows: Vec<Vec<InstanceResult>>,
    overlay_ests: Option<Vec<bop::Estimate>>,
}

/// The learning curves of the run folder `run` (`None` when it has no logs).
pub fn training_log(run: &Path) -> anyhow::Result<Option<TrainingLog>> {
    use bico_estimator::train::logs::{read_log, read_val};
    let (log, val) = (
        run.join(bico_estimator::train::LOG_CSV),
        run.join(bico_estimator::train::VAL_CSV),
    );
    if !log.is_file() {
        return Ok(None);
    }
    let steps = read_log(&log, usize::MAX)?;
    let vals = if val.is_file() {
        read_val(&val, usize::MAX)?
    } else {
        Vec::new()
    };
    let fin = |v: f64| v.is_finite().then_some(v);
    let secs: f64 = steps.iter().map(|r| r.seconds).sum();
    let inst: usize = steps.iter().map(|r| r.instances).sum();
    Ok(Some(TrainingLog {
        steps: steps
            .iter()
            .map(|r| TrainStep {
                step: r.step,
                epoch: r.epoch,
                total: r.terms.total as f64,
                pose: r.terms.pose as f64,
                bcm_s: r.terms.bcm_s as f64,
                bcm_m: r.terms.bcm_m as f64,
                normal_s: r.terms.normal_s as f64,
                normal_m: r.terms.normal_m as f64,
                lr: r.lr,
                seconds: r.seconds,
                instances: r.instances,
            })
            .filter(|s| {
                [s.total, s.pose, s.bcm_s, s.bcm_m, s.normal_s, s.normal_m]
                    .iter()
                    .all(|v| v.is_finite())
            })
            .collect(),
        val: vals
            .iter()
            .map(|v| ValPoint {
                step: v.step,
                epoch: v.epoch,
                instances: v.instances,
                pose_reg_add_s_lt_01d: fin(v.pose_reg.add_s_lt_01d),
                pose_reg_nonsym_add_lt_01d: fin(v.pose_reg.nonsym_add_lt_01d),
                pose_reg_nonsym_re_median_deg: fin(v.pose_reg.nonsym_rot_med_deg),
                pose_reg_adds_auc: fin(v.pose_reg.adds_auc),
                full_add_s_lt_01d: v.full.and_then(|f| fin(f.add_s_lt_01d)),
                full_nonsym_add_lt_01d: v.full.and_then(|f| fin(f.nonsym_add_lt_01d)),
                full_nonsym_re_median_deg: v.full.and_then(|f| fin(f.nonsym_rot_med_deg)),
                full_adds_auc: v.full.and_then(|f| fin(f.adds_auc)),
            })
            .collect(),
        step_instances_per_s: if secs > 0.0 { inst as f64 / secs } else { 0.0 },
    }))
}

/// The paired tests the report shows: the ensemble against PoseReg alone, point pairs against
/// RANSAC on the same correspondences, the ensemble against the classical ICP baseline and
/// both random baselines, and `full+icp` against `full` and `icp`, for the variants that were
/// evaluated.
pub fn comparison_pairs(variants: &[String], externals: &[String]) -> Vec<(String, String)> {
    let has = |v: &str| variants.iter().any(|x| x == v);
    let pp = ["bcm", "bcm-s", "bcm-m"].into_iter().find(|v| has(v));
    let mut out = Vec::new();
    if has("full") && has("pose-reg") {
        out.push(("full".to_string(), "pose-reg".to_string()));
    }
    if let (Some(p), true) = (pp, has("ransac")) {
        out.push((p.to_string(), "ransac".to_string()));
    }
    if has("full") && has("icp") {
        out.push(("full".to_string(), "icp".to_string()));
    }
    // The refinement against what it refines and against the training-free ICP.
    for other in ["full", "icp"] {
        if has("full+icp") && has(other) {
            out.push(("full+icp".to_string(), other.to_string()));
        }
    }
    for baseline in [RANDOM_VARIANT, RANDOM_SCENE_VARIANT] {
        if has("full") && has(baseline) {
            out.push(("full".to_string(), baseline.to_string()));
        }
    }
    // Each external estimator against bico's ensemble, its refinement, the classical ICP
    // baseline and the centroid-anchored random pose.
    for e in externals {
        for other in ["full", "full+icp", "icp", RANDOM_VARIANT] {
            if has(e) && has(other) {
                out.push((e.clone(), other.to_string()));
            }
        }
    }
    out
}
