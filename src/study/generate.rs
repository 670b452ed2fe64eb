//! The generate stage: the study's training set and test sweeps as generator recipes, run
//! in-process with `generator::job`. The study's objects, image size and derived seeds replace
//! those of the referenced generator recipes; nothing else of them is changed.
//!
//! This module never places objects or renders itself: the job and its composer do.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use bico_generator::job::{self, JobOptions};
use bico_generator::recipe::{ObjectSpec, Recipe, SweepTarget};
use bico_generator::sensor::{DepthNoiseModel, DisparityQuantisation, KinectV1};

use super::degrade;
use super::masks;
use super::recipe::{derive_seed, StudyRecipe};
use super::score::BinFilter;

/// One generator run of the study.
#[derive(Debug, Clone)]
pub struct GenTarget {
    /// Stage name (`train`, `occlusion`, `noise_kinect_axial`).
    pub name: String,
    /// The generator recipe, with the study's overrides applied.
    pub recipe: Recipe,
    /// The file it came from (named in errors).
    pub file: PathBuf,
    /// Dataset folder.
    pub dir: PathBuf,
}

/// One evaluated bin: a split of a generated dataset and which of its instances count.
#[derive(Debug, Clone)]
pub struct TestBin {
    /// Sweep name.
    pub sweep: String,
    /// Bin label.
    pub label: String,
    /// Axis position.
    pub x: f64,
    /// Dataset folder.
    pub dir: PathBuf,
    /// Split name.
    pub split: String,
    /// Instances of the split in this bin.
    pub filter: BinFilter,
    /// Mask-quality sweeps: the measured mean IoU of the given masks with the true ones (from
    /// the sweep's `mask_quality.json`, once built).
    pub mask_iou: Option<f64>,
}

fn load_base(study_file: &Path, rel: &Path, key: &str) -> anyhow::Result<(Recipe, PathBuf)> {
    let file = study_file.parent().unwrap_or(Path::new(".")).join(rel);
    let r = Recipe::load(&file)
        .with_context(|| format!("{}: {key} = {}", study_file.display(), rel.display()))?;
    Ok((r, file))
}

fn apply_study(r: &mut Recipe, s: &StudyRecipe, seed_stage: &str, frames: usize, split: &str) {
    r.objects = s
        .study
        .objects
        .iter()
        .enumerate()
        .map(|(i, name)| ObjectSpec {
            object: name.clone(),
            obj_id: Some(i as u32 + 1),
            scale: 1.0,
            symmetries: None,
        })
        .collect();
    let [w, h] = s.study.image;
    let sx = w as f64 / r.camera.width as f64;
    let sy = h as f64 / r.camera.height as f64;
    let k = &mut r.camera.cam_k;
    k[0] *= sx;
    k[2] *= sx;
    k[4] *= sy;
    k[5] *= sy;
    r.camera.width = w;
    r.camera.height = h;
    r.frames = frames as u32;
    r.seed = derive_seed(s.study.seed, seed_stage);
    r.split = split.to_string();
    r.name = format!("{}-{seed_stage}", s.study.name);
}

/// The generator runs of a study, in order: training set, occlusion sweep, noise sweeps.
pub fn targets(
    s: &StudyRecipe,
    study_file: &Path,
    data_dir: &Path,
) -> anyhow::Result<Vec<GenTarget>> {
    let mut out = Vec::new();
    let (mut r, file) = load_base(study_file, &s.train_data.recipe, "train_data.recipe")?;
    apply_study(
        &mut r,
        s,
        "generate_train",
        s.train_data.frames,
        "train_pbr",
    );
    r.sensor.noise_levels.clear();
    out.push(GenTarget {
        name: "train".into(),
        recipe: r,
        file,
        dir: data_dir.join("train"),
    });

    let (mut r, file) = load_base(study_file, &s.occlusion.recipe, "occlusion.recipe")?;
    let n_bins = s.occlusion.bins.len();
    apply_study(
        &mut r,
        s,
        "generate_occlusion",
        n_bins * s.occlusion.frames_per_bin,
        "test",
    );
    r.sensor.noise_levels.clear();
    match r.compose.occlusion.as_mut() {
        Some(o) => o.bins = s.occlusion.bins.clone(),
        None => bail!(
            "{}: occlusion.recipe {} has no [compose.occlusion] table",
            study_file.display(),
            file.display()
        ),
    }
    out.push(GenTarget {
        name: "occlusion".into(),
        recipe: r,
        file,
        dir: data_dir.join("occlusion"),
    });

    if let Some(rel) = &s.noise.recipe {
        for sw in &s.noise.sweeps {
            let (mut r, file) = load_base(study_file, rel, "noise.recipe")?;
            // The same seed for every noise sweep: the same scenes under each model.
            apply_study(&mut r, s, "generate_noise", s.noise.frames, "test");
            r.compose.occlusion = None;
            r.sensor.depth = sw.model.iter().cloned().collect();
            r.sensor.rgb = sw.rgb.iter().cloned().collect();
            r.sensor.noise_levels = sw.levels.iter().map(|&l| l as f64).collect();
            r.sensor.sweep = if sw.rgb.is_some() {
                SweepTarget::Rgb
            } else {
                SweepTarget::Depth
            };
            out.push(GenTarget {
                name: format!("noise_{}", sw.name),
                recipe: r,
                file,
                dir: data_dir.join(format!("noise_{}", sw.name)),
            });
        }
    }
    if let Some(d) = &s.distance {
        let rel = d
            .recipe
            .as_ref()
            .or(s.noise.recipe.as_ref())
            .context("distance.recipe: required without noise.recipe")?;
        for (k, &dist) in d.distances_m.iter().enumerate() {
            let (mut r, file) = load_base(study_file, rel, "distance.recipe")?;
            // The same seed at every distance: the same scenes, only the camera moves.
            apply_study(&mut r, s, "generate_distance", d.frames, "test");
            r.compose.occlusion = None;
            r.compose.camera.distance_m = [dist, dist];
            r.sensor.depth = vec![
                DepthNoiseModel::KinectV1(KinectV1::default()),
                DepthNoiseModel::DisparityQuantisation(DisparityQuantisation::default()),
            ];
            r.sensor.rgb.clear();
            // Level 0 (clean, to measure the noise against) and the sensor's nominal level 1.
            r.sensor.noise_levels = vec![0.0, 1.0];
            r.sensor.sweep = SweepTarget::Depth;
            out.push(GenTarget {
                name: format!("distance{k}"),
                recipe: r,
                file,
                dir: distance_dir(data_dir, k),
            });
        }
    }
    if let Some(h) = &s.holes {
        let rel = h
            .recipe
            .as_ref()
            .or(s.noise.recipe.as_ref())
            .context("holes.recipe: required without noise.recipe")?;
        let (mut r, file) = load_base(study_file, rel, "holes.recipe")?;
        apply_study(&mut r, s, "generate_holes", h.frames, degrade::SOURCE_SPLIT);
        clean_sensor(&mut r);
        out.push(GenTarget {
            name: "holes".into(),
            recipe: r,
            file,
            dir: data_dir.join("holes"),
        });
    }
    if let Some(t) = &s.truncation {
        let rel = t
            .recipe
            .as_ref()
            .or(s.noise.recipe.as_ref())
            .context("truncation.recipe: required without noise.recipe")?;
        let (mut r, file) = load_base(study_file, rel, "truncation.recipe")?;
        let frames = t.effective_bins(&s.occlusion).len() * t.frames_per_bin;
        apply_study(
            &mut r,
            s,
            "generate_truncation",
            frames,
            degrade::SOURCE_SPLIT,
        );
        clean_sensor(&mut r);
        // One object and nothing else: only the border can hide it.
        r.compose.instances = [1, 1];
        r.compose.distractors = [0, 0];
        out.push(GenTarget {
            name: "truncation_source".into(),
            recipe: r,
            file,
            dir: truncation_source_dir(data_dir),
        });
    }
    if let Some(m) = &s.masks {
        let rel = m
            .recipe
            .as_ref()
            .or(s.noise.recipe.as_ref())
            .context("masks.recipe: required without noise.recipe")?;
        let (mut r, file) = load_base(study_file, rel, "masks.recipe")?;
        apply_study(&mut r, s, "generate_masks", m.frames, masks::SOURCE_SPLIT);
        // Clean sensor: the masks are the only thing that degrades along these sweeps.
        r.compose.occlusion = None;
        r.sensor.depth.clear();
        r.sensor.rgb.clear();
        r.sensor.noise_levels.clear();
        out.push(GenTarget {
            name: "masks".into(),
            recipe: r,
            file,
            dir: mask_source_dir(data_dir),
        });
    }
    Ok(out)
}

/// No sensor model and no occlusion targeting: the degradation of a derived sweep is the only one.
fn clean_sensor(r: &mut Recipe) {
    r.compose.occlusion = None;
    r.sensor.depth.clear();
    r.sensor.rgb.clear();
    r.sensor.noise_levels.clear();
}

/// The dataset folder of distance level `k`.
pub fn distance_dir(data_dir: &Path, k: usize) -> PathBuf {
    data_dir.join(format!("distance{k}"))
}

/// The dataset folder of the one-object scenes the truncation sweep shifts.
pub fn truncation_source_dir(data_dir: &Path) -> PathBuf {
    data_dir.join("truncation_source")
}

/// The dataset folder of the truncation sweep.
pub fn truncation_dir(data_dir: &Path) -> PathBuf {
    data_dir.join("truncation")
}

/// The dataset folder of hole sweep `name`.
pub fn holes_dir(data_dir: &Path, name: &str) -> PathBuf {
    data_dir.join(holes_sweep_name(name))
}

/// The sweep (and dataset folder) name of hole sweep `name`.
pub fn holes_sweep_name(name: &str) -> String {
    format!("holes_{name}")
}

/// The label of a noise level in physical units, from the sweep's measured
/// `noise_quality.json` when there is one.
fn noise_label(
    q: Option<&degrade::NoiseQuality>,
    split: &str,
    prefix: &str,
    with_depth: bool,
) -> String {
    let Some(l) = q.and_then(|q| q.levels.iter().find(|l| l.split == split)) else {
        return prefix.to_string();
    };
    let mut parts = Vec::new();
    if let (Some(sig), Some(rms)) = (l.depth_sigma_mm, l.depth_rms_mm.filter(|z| *z > 0.0)) {
        parts.push(format!("depth σ {sig:.1} mm, RMS {rms:.0} mm"));
    }
    if let Some(f) = l.depth_lost.filter(|f| *f >= 0.005) {
        parts.push(format!("{:.0} % lost", 100.0 * f));
    }
    if let Some(g) = l.rgb_rms.filter(|g| *g > 0.0) {
        parts.push(format!("RGB {g:.1} grey RMS"));
    }
    if let Some(z) = l.mean_depth_m.filter(|_| !parts.is_empty() && with_depth) {
        parts.push(format!("at {z:.2} m"));
    }
    if parts.is_empty() {
        prefix.to_string()
    } else {
        format!("{prefix} ({})", parts.join(", "))
    }
}

/// The axis position of a noise level in physical units, from the sweep's measured
/// `noise_quality.json`: the robust depth σ on the objects (mm) of a depth sweep, the RMS RGB
/// change (grey levels) of an RGB sweep; `None` without the measurement.
fn noise_x(q: Option<&degrade::NoiseQuality>, split: &str, rgb: bool) -> Option<f64> {
    let l = q?.levels.iter().find(|l| l.split == split)?;
    if rgb {
        l.rgb_rms
    } else {
        l.depth_sigma_mm
    }
}

/// The evaluated bins of a study, in report order.
pub fn test_bins(s: &StudyRecipe, data_dir: &Path) -> Vec<TestBin> {
    let mut out = Vec::new();
    for &[lo, hi] in &s.occlusion.bins {
        out.push(TestBin {
            sweep: "occlusion".into(),
            label: format!("{:.0}-{:.0} %", 100.0 * (1.0 - hi), 100.0 * (1.0 - lo)),
            x: 100.0 * (1.0 - 0.5 * (lo + hi)),
            dir: data_dir.join("occlusion"),
            split: "test".into(),
            filter: BinFilter::Visib([lo, hi]),
            mask_iou: None,
        });
    }
    for sw in &s.noise.sweeps {
        let dir = data_dir.join(format!("noise_{}", sw.name));
        let q = degrade::read_noise_quality(&dir).ok();
        for (k, &l) in sw.levels.iter().enumerate() {
            let split = format!("test_noise{k}");
            out.push(TestBin {
                sweep: format!("noise_{}", sw.name),
                x: noise_x(q.as_ref(), &split, sw.rgb.is_some()).unwrap_or(l as f64),
                label: noise_label(
                    q.as_ref(),
                    &format!("test_noise{k}"),
                    &format!("level {l}"),
                    sw.model.is_some(),
                ),
                dir: data_dir.join(format!("noise_{}", sw.name)),
                split: format!("test_noise{k}"),
                filter: BinFilter::All,
                mask_iou: None,
            });
        }
    }
    if let Some(d) = &s.distance {
        for (k, &dist) in d.distances_m.iter().enumerate() {
            let dir = distance_dir(data_dir, k);
            let q = degrade::read_noise_quality(&dir).ok();
            out.push(TestBin {
                sweep: DISTANCE_SWEEP.into(),
                label: noise_label(q.as_ref(), "test_noise1", &format!("{dist} m"), false),
                x: dist,
                dir,
                split: "test_noise1".into(),
                filter: BinFilter::All,
                mask_iou: None,
            });
        }
    }
    for sw in s.holes.iter().flat_map(|h| h.effective_sweeps()) {
        let dir = holes_dir(data_dir, sw.name());
        let q = degrade::read_holes_quality(&dir).ok();
        for (k, l) in sw.levels().into_iter().enumerate() {
            let measured = q
                .as_ref()
                .and_then(|q| q.levels.get(k))
                .and_then(|q| q.mean_dropped);
            out.push(TestBin {
                sweep: holes_sweep_name(sw.name()),
                label: match measured {
                    Some(m) => format!("{:.0} % dropped (measured {:.1} %)", 100.0 * l, 100.0 * m),
                    None => format!("{:.0} % dropped", 100.0 * l),
                },
                x: 100.0 * l,
                dir: dir.clone(),
                split: degrade::holes_split(k),
                filter: BinFilter::All,
                mask_iou: None,
            });
        }
    }
    if let Some(t) = &s.truncation {
        for &[lo, hi] in t.effective_bins(&s.occlusion) {
            out.push(TestBin {
                sweep: TRUNCATION_SWEEP.into(),
                label: format!("{:.0}-{:.0} %", 100.0 * (1.0 - hi), 100.0 * (1.0 - lo)),
                x: 100.0 * (1.0 - 0.5 * (lo + hi)),
                dir: truncation_dir(data_dir),
                split: degrade::SOURCE_SPLIT.into(),
                filter: BinFilter::Visib([lo, hi]),
                mask_iou: None,
            });
        }
    }
    for sw in s.masks.iter().flat_map(|m| m.effective_sweeps()) {
        let dir = mask_sweep_dir(data_dir, sw.name());
        let quality = masks::read_quality(&dir).ok();
        for (k, l) in sw.levels().into_iter().enumerate() {
            out.push(TestBin {
                sweep: mask_sweep_name(sw.name()),
                label: masks::level_label(sw.kind, l),
                x: masks::axis_x(sw.kind, l),
                dir: dir.clone(),
                split: masks::level_split(k),
                filter: BinFilter::All,
                mask_iou: quality
                    .as_ref()
                    .and_then(|q| q.levels.get(k))
                    .and_then(|q| q.mean_iou),
            });
        }
    }
    out
}

/// The dataset folder of the clean scenes of the mask-quality sweeps.
pub fn mask_source_dir(data_dir: &Path) -> PathBuf {
    data_dir.join("masks")
}

/// The dataset folder of mask-quality sweep `name` (one split per level).
pub fn mask_sweep_dir(data_dir: &Path, name: &str) -> PathBuf {
    data_dir.join(mask_sweep_name(name))
}

/// The sweep (and dataset folder) name of mask-quality sweep `name`.
pub fn mask_sweep_name(name: &str) -> String {
    format!("mask_{name}")
}

/// Axis label of a sweep of study `s`.
pub fn sweep_axis(s: &StudyRecipe, sweep: &str, data_dir: &Path) -> String {
    let mask = s
        .masks
        .iter()
        .flat_map(|m| m.effective_sweeps())
        .find(|m| mask_sweep_name(m.name()) == sweep);
    if let Some(m) = mask {
        masks::axis(m.kind)
    } else if sweep == "occlusion" {
        "occlusion (1 - visib_fract), %".into()
    } else if sweep == TRUNCATION_SWEEP {
        "truncation by the image border (1 - visib_fract), %".into()
    } else if sweep == DISTANCE_SWEEP {
        "camera distance (Kinect v1 noise), m".into()
    } else if let Some(kind) = sweep.strip_prefix("holes_") {
        format!("object depth pixels dropped ({kind}), %")
    } else if sweep == REAL_SWEEP {
        "real dataset (sim-to-real)".into()
    } else {
        let name = sweep.trim_start_matches("noise_");
        let measured = data_dir.join(sweep).join(degrade::NOISE_FILE).is_file();
        match s.noise.sweeps.iter().find(|n| n.name == name) {
            Some(n) if measured && n.rgb.is_some() => {
                format!("{name}: RGB change on the objects, RMS (grey levels)")
            }
            Some(_) if measured => format!("{name}: depth noise on the objects, robust σ (mm)"),
            _ => format!("{name} level"),
        }
    }
}

/// Runs one generator target (resumable: the job skips frames already on disk).
pub fn run_target(t: &GenTarget, jobs: usize) -> anyhow::Result<job::JobSummary> {
    let mut opts = JobOptions::new(&t.dir);
    opts.jobs = jobs.max(1);
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} frames  {per_sec}  eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let progress = |p: job::Progress| {
        bar.set_length(p.total);
        bar.set_position(p.done);
    };
    let summary = job::run(&t.recipe, &t.file, &opts, &progress)
        .with_context(|| format!("generating {} into {}", t.name, t.dir.display()))?;
    bar.finish_and_clear();
    Ok(summary)
}

/// The real datasets of the `[real]` section under `real_root`, each checked to be a BOP
/// dataset with a models folder and the evaluated split.
pub fn real_datasets(
    s: &StudyRecipe,
    real_root: &Path,
) -> anyhow::Result<Vec<(String, PathBuf, bico_dataset::bop::Dataset)>> {
    let Some(r) = &s.real else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for name in &r.datasets {
        let dir = real_root.join(name);
        let ds = bico_dataset::bop::Dataset::open(&dir).with_context(|| {
            format!(
                "real.datasets: {name}: opening {} (is --real-data / BICO_REAL_DATA the shared data folder?)",
                dir.display()
            )
        })?;
        if ds.models_info().is_none_or(|m| m.is_empty()) {
            bail!(
                "real.datasets: {name}: {} lists no model",
                ds.models_info_path().display()
            );
        }
        if ds.split(&r.split).is_none() {
            bail!(
                "real.datasets: {name}: {} has no split {:?}",
                dir.display(),
                r.split
            );
        }
        out.push((name.clone(), dir, ds));
    }
    Ok(out)
}

/// The synthetic training set of the `[real]` section: the section's generator recipe with its
/// objects replaced by every model of the real datasets (by path, mm → m; obj_ids renumbered
/// 1, 2, ... because ids of different datasets collide; the network is object-agnostic), its
/// own camera kept, and the study's derived seed.
pub fn real_target(
    s: &StudyRecipe,
    study_file: &Path,
    real: &[(String, PathBuf, bico_dataset::bop::Dataset)],
    data_dir: &Path,
) -> anyhow::Result<Option<GenTarget>> {
    let Some(rs) = &s.real else {
        return Ok(None);
    };
    let (mut r, file) = load_base(study_file, &rs.recipe, "real.recipe")?;
    let mut objects = Vec::new();
    for (_, _, ds) in real {
        for &obj_id in ds.models_info().map(|m| m.keys()).into_iter().flatten() {
            let mesh = ds.model_path(obj_id);
            objects.push(ObjectSpec {
                object: mesh.to_string_lossy().into_owned(),
                obj_id: Some(objects.len() as u32 + 1),
                scale: 0.001,
                symmetries: None,
            });
        }
    }
    r.objects = objects;
    r.frames = rs.frames as u32;
    r.seed = derive_seed(s.study.seed, "generate_real");
    r.split = "train_pbr".into();
    r.name = format!("{}-generate_real", s.study.name);
    r.sensor.noise_levels.clear();
    r.compose.occlusion = None;
    Ok(Some(GenTarget {
        name: "real_train".into(),
        recipe: r,
        file,
        dir: data_dir.join("real_train"),
    }))
}

/// The evaluated bins of the `[real]` section: one per real dataset, every instance of the split.
pub fn real_bins(
    s: &StudyRecipe,
    real: &[(String, PathBuf, bico_dataset::bop::Dataset)],
) -> Vec<TestBin> {
    let Some(rs) = &s.real else {
        return Vec::new();
    };
    real.iter()
        .enumerate()
        .map(|(i, (name, dir, _))| TestBin {
            sweep: REAL_SWEEP.into(),
            label: name.clone(),
            x: i as f64,
            dir: dir.clone(),
            split: rs.split.clone(),
            filter: BinFilter::All,
            mask_iou: None,
        })
        .collect()
}

/// Name of the camera-distance sweep.
pub const DISTANCE_SWEEP: &str = "distance";
/// Name of the truncation sweep.
pub const TRUNCATION_SWEEP: &str = "truncation";

/// Name of the sim-to-real "sweep" (one bin per real dataset; not an axis).
pub const REAL_SWEEP: &str = "real";
