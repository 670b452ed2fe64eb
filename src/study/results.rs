//! The study's result record, `results.json`: every number the report shows, with the exact
//! configuration, the seeds and the git revision, so a report can be regenerated from it alone
//! and two studies can be compared.
//!
//! Everything in it is finite: a failed estimate is an absent error (`null`), never an infinity,
//! and a statistic of an empty sample is not written. This module only holds data and its
//! (de)serialisation; it never runs a stage and never reads a dataset.

use std::path::Path;

use anyhow::Context;
use serde::{Deserialize, Serialize};

/// Version of the `results.json` layout.
pub const SCHEMA_VERSION: u32 = 1;

/// The name of the random-rotation baseline the study always adds: a uniformly random rotation
/// at the centroid of the instance's observed points (it knows where the object is).
pub const RANDOM_VARIANT: &str = "random";

/// The name of the uninformed random-pose baseline the study always adds: a uniformly random
/// rotation at a random valid depth point of the frame (it knows neither position nor
/// orientation).
pub const RANDOM_SCENE_VARIANT: &str = "random-scene";

/// The whole record of a study run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyResults {
    /// [`SCHEMA_VERSION`] at writing time.
    pub schema: u32,
    /// Study name from the recipe.
    pub name: String,
    /// `git rev-parse HEAD` of the code that ran, or "unknown".
    pub git_rev: String,
    /// The recipe as parsed, defaults filled in (the exact configuration).
    pub recipe: serde_json::Value,
    /// Every seed used, by stage.
    pub seeds: Vec<(String, u64)>,
    /// Wall time of every stage, in run order.
    pub stages: Vec<StageTime>,
    /// Variant names in display order (the random baseline included).
    pub variants: Vec<String>,
    /// Bootstrap resamples behind every interval.
    pub bootstrap_samples: usize,
    /// The sweeps (occlusion, one per noise model).
    pub sweeps: Vec<Sweep>,
    /// Paired significance tests.
    pub paired: Vec<PairedTest>,
    /// Why the recipe's `[real]` section was not run, when it was not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub real_skipped: Option<String>,
    /// The training run's learning curves (from `OUT/run/log.csv` and `val.csv`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training: Option<TrainingLog>,
}

/// The learning curves of the study's network: every optimiser step's loss terms and rate,
/// and every validation point (PoseReg and the full pipeline on held-out training frames).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct TrainingLog {
    /// One row per optimiser step.
    pub steps: Vec<TrainStep>,
    /// One row per validation point (every `val_every` steps and each epoch's end).
    pub val: Vec<ValPoint>,
    /// Instances per second of optimiser steps (loading and validation excluded).
    pub step_instances_per_s: f64,
}

/// One optimiser step of [`TrainingLog`]; losses in metres (the normal terms unitless).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainStep {
    /// 0-based step over the run.
    pub step: usize,
    /// 0-based epoch.
    pub epoch: usize,
    /// Weighted total loss.
    pub total: f64,
    /// PoseReg (ADD) term.
    pub pose: f64,
    /// BCM-S coordinate term.
    pub bcm_s: f64,
    /// BCM-M coordinate term.
    pub bcm_m: f64,
    /// BCM-S normal term.
    pub normal_s: f64,
    /// BCM-M normal term.
    pub normal_m: f64,
    /// Learning rate.
    pub lr: f64,
    /// Step wall time, seconds.
    pub seconds: f64,
    /// Instances in the step.
    pub instances: usize,
}

/// One validation point of [`TrainingLog`]. Fractions in [0, 1], angles in degrees; a figure
/// without instances (e.g. no non-symmetric object) is absent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValPoint {
    /// Optimiser steps before it.
    pub step: usize,
    /// 0-based epoch.
    pub epoch: usize,
    /// Validation instances.
    pub instances: usize,
    /// PoseReg: ADD(-S) < 0.1 d.
    pub pose_reg_add_s_lt_01d: Option<f64>,
    /// PoseReg: ADD < 0.1 d, non-symmetric objects.
    pub pose_reg_nonsym_add_lt_01d: Option<f64>,
    /// PoseReg: median rotation error, non-symmetric objects.
    pub pose_reg_nonsym_re_median_deg: Option<f64>,
    /// PoseReg: ADD-S AUC, percent.
    pub pose_reg_adds_auc: Option<f64>,
    /// Full pipeline: ADD(-S) < 0.1 d.
    pub full_add_s_lt_01d: Option<f64>,
    /// Full pipeline: ADD < 0.1 d, non-symmetric objects.
    pub full_nonsym_add_lt_01d: Option<f64>,
    /// Full pipeline: median rotation error, non-symmetric objects.
    pub full_nonsym_re_median_deg: Option<f64>,
    /// Full pipeline: ADD-S AUC, percent.
    pub full_adds_auc: Option<f64>,
}

/// Time of one stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    /// Stage name (generate:train, train, evaluate:occlusion, ...).
    pub stage: String,
    /// Wall time, seconds (0 when skipped).
    pub seconds: f64,
    /// True when its output existed and was complete, so it was not rerun.
    pub skipped: bool,
}

/// One sweep: a list of bins along one axis, each evaluated for every variant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sweep {
    /// Short name used in file names (`occlusion`, `noise_kinect_v1`).
    pub name: String,
    /// Axis label for tables and plots (`occlusion (1 - visib_fract), %`).
    pub axis: String,
    /// The bins, in axis order.
    pub bins: Vec<BinResult>,
    /// Every variant pooled over all bins of the sweep.
    pub pooled: Vec<Cell>,
    /// Where each variant's ADD(-S) < 0.1 d and ADD-S AUC fall to half of their clean value
    /// (variant-major, then metric); empty for the sim-to-real section, which is no axis.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub breakdown: Vec<Breakdown>,
}

/// A breakdown point: the level (in the sweep's axis units) at which one variant's accuracy
/// figure first falls to half of its value at the clean level, linearly interpolated between
/// levels, with its bootstrap interval (the rule: `crate::study::breakdown`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Breakdown {
    /// Variant name.
    pub variant: String,
    /// Metric key (`ad_lt_01d`, `adds_auc`).
    pub metric: String,
    /// The figure at the clean level (the sweep's lowest x), percent.
    pub clean: f64,
    /// Half of it: the level at which the curve reaches this is the breakdown point.
    pub half: f64,
    /// The breakdown level; absent when the curve stays above `half` at every level.
    pub level: Option<f64>,
    /// 2.5 % bootstrap percentile of the level; absent when it lies among the resamples that
    /// never cross (beyond the last level).
    pub lo: Option<f64>,
    /// 97.5 % bootstrap percentile; absent as `lo`.
    pub hi: Option<f64>,
    /// Bootstrap resamples behind the interval.
    pub resamples: usize,
    /// Resamples whose curve never fell to half of its own clean value.
    pub not_reached: usize,
}

/// One bin of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BinResult {
    /// Label, e.g. `10-20 %` or `level 1.5`.
    pub label: String,
    /// Position on the axis (bin centre or noise level).
    pub x: f64,
    /// The dataset split it was evaluated on.
    pub split: String,
    /// One cell per variant, in [`StudyResults::variants`] order.
    pub cells: Vec<Cell>,
    /// Mask-quality sweeps: the mean IoU of the masks the estimators were given with the true
    /// visible masks (scored instances).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask_iou: Option<f64>,
}

/// One variant on one bin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Variant name.
    pub variant: String,
    /// Summary statistics with intervals.
    pub metrics: CellMetrics,
    /// Per-instance errors (empty in pooled cells: they are the union of the bins').
    pub instances: Vec<InstanceResult>,
    /// Overlay pictures written for this cell (best, median, worst).
    pub overlays: Vec<Overlay>,
    /// The BOP19 average recalls of the bin's targets, when the recipe asks for them
    /// (`[evaluate] bop19 = true`; not in pooled cells).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bop19: Option<Bop19Figures>,
}

/// The BOP19 average recalls of one variant on one bin (fractions in [0, 1], as the BOP
/// toolkit prints them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bop19Figures {
    /// AR_VSD (None without depth images).
    pub ar_vsd: Option<f64>,
    /// AR_MSSD.
    pub ar_mssd: f64,
    /// AR_MSPD.
    pub ar_mspd: f64,
    /// The mean of the three (None without AR_VSD).
    pub ar: Option<f64>,
    /// Targets scored.
    pub targets: usize,
}

/// The summary statistics of one cell; percentages with 95 % bootstrap intervals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellMetrics {
    /// GT instances (failures included).
    pub n: usize,
    /// Instances without an estimate (no depth, solver error).
    pub n_failed: usize,
    /// ADD-S AUC (YCB-Video, to 10 cm), percent.
    pub adds_auc: Interval,
    /// ADD-S < 2 cm, percent.
    pub adds_lt_2cm: Interval,
    /// ADD(-S) < 0.1 diameter, percent.
    pub ad_lt_01d: Interval,
    /// ADD < 0.1 diameter of the non-symmetric objects alone, percent (n = 0 without any).
    #[serde(default)]
    pub nonsym_add_lt_01d: Interval,
    /// Median rotation error of the non-symmetric objects, degrees (a failure counts as 180).
    #[serde(default)]
    pub nonsym_re_median_deg: Interval,
    /// Median ADD-S of matched instances, metres (absent when none matched).
    pub median_adds_m: Option<f64>,
}

/// A statistic with its 95 % percentile-bootstrap interval and sample count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Interval {
    /// The statistic on the full sample.
    pub value: f64,
    /// 2.5 % bootstrap percentile.
    pub lo: f64,
    /// 97.5 % bootstrap percentile.
    pub hi: f64,
    /// Sample count.
    pub n: usize,
}

/// One GT instance's errors under one variant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceResult {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// GT index in the image.
    pub gt_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Visible fraction (BOP, clean depth), when known.
    pub visib_fract: Option<f64>,
    /// ADD-S, metres; `None` when the variant gave no estimate.
    pub adds_m: Option<f64>,
    /// ADD(-S), metres; `None` when the variant gave no estimate.
    pub ad_m: Option<f64>,
    /// Object diameter, metres.
    pub diameter_m: f64,
    /// The object is symmetric (ADD-S inside ADD(-S)); its rotation error is then not counted.
    #[serde(default)]
    pub symmetric: bool,
    /// Rotation error, degrees; `None` when the variant gave no estimate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub re_deg: Option<f64>,
}

impl InstanceResult {
    /// ADD-S in metres with a failure as infinity (what the metrics functions expect).
    pub fn adds_or_inf(&self) -> f64 {
        self.adds_m.unwrap_or(f64::INFINITY)
    }
    /// ADD(-S) divided by the diameter, failure as infinity.
    pub fn ad_rel_or_inf(&self) -> f64 {
        self.ad_m.map_or(f64::INFINITY, |a| a / self.diameter_m)
    }
}

/// One overlay picture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Overlay {
    /// `best`, `median` or `worst` (by this variant's ADD-S in the bin).
    pub case: String,
    /// PNG path relative to the report folder.
    pub file: String,
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// GT index.
    pub gt_id: u32,
    /// ADD-S of the shown estimate, metres (absent for a failure).
    pub adds_m: Option<f64>,
}

/// A paired bootstrap test of `a − b` on the same instances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairedTest {
    /// Sweep name.
    pub sweep: String,
    /// Bin label, or `all` for the pooled sweep.
    pub bin: String,
    /// Metric (`adds_auc`, `adds_lt_2cm`).
    pub metric: String,
    /// First variant.
    pub a: String,
    /// Second variant.
    pub b: String,
    /// Paired instances.
    pub n: usize,
    /// `stat(a) − stat(b)`, percentage points.
    pub diff: f64,
    /// 2.5 % percentile of the resampled differences.
    pub lo: f64,
    /// 97.5 % percentile.
    pub hi: f64,
    /// True when the interval excludes zero.
    pub significant: bool,
}

impl StudyResults {
    /// Reads `results.json`.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let r: StudyResults = serde_json::from_str(&text)
            .with_context(|| format!("parsing {} as study results", path.display()))?;
        if r.schema != SCHEMA_VERSION {
            anyhow::bail!(
                "{}: field schema is {}, this build reads {}",
                path.display(),
                r.schema,
                SCHEMA_VERSION
            );
        }
        Ok(r)
    }

    /// Writes `results.json` atomically, pretty-printed.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let text = serde_json::to_string_pretty(self)?;
        bico_dataset::io::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))
    }

    /// The cell of `variant` in `bin`, if evaluated.
    pub fn cell<'a>(bin: &'a BinResult, variant: &str) -> Option<&'a Cell> {
        bin.cells.iter().find(|c| c.variant == variant)
    }

    /// Every number in the record that is not finite, named by its place (empty when all are).
    /// serde_json would silently write NaN or an infinity as `null`, so this is checked on the
    /// typed record before saving.
    pub fn non_finite_numbers(&self) -> Vec<String> {
        let mut bad = Vec::new();
        let mut check = |place: String, x: f64| {
            if !x.is_finite() {
                bad.push(format!("{place} = {x}"));
            }
        };
        for s in &self.stages {
            check(format!("stages.{}.seconds", s.stage), s.seconds);
        }
        for sw in &self.sweeps {
            let cells = sw
                .bins
                .iter()
                .flat_map(|b| {
                    b.cells
                        .iter()
                        .map(move |c| (format!("{}.{}.{}", sw.name, b.label, c.variant), c))
                })
                .chain(
                    sw.pooled
                        .iter()
                        .map(|c| (format!("{}.all.{}", sw.name, c.variant), c)),
                );
            for (place, c) in cells {
                let m = &c.metrics;
                for (name, iv) in [
                    ("adds_auc", &m.adds_auc),
                    ("adds_lt_2cm", &m.adds_lt_2cm),
                    ("ad_lt_01d", &m.ad_lt_01d),
                ] {
                    check(format!("{place}.{name}.value"), iv.value);
                    check(format!("{place}.{name}.lo"), iv.lo);
                    check(format!("{place}.{name}.hi"), iv.hi);
                }
                if let Some(x) = m.median_adds_m {
                    check(format!("{place}.median_adds_m"), x);
                }
                for i in &c.instances {
                    let at = format!("{place}.instance({},{},{})", i.scene_id, i.im_id, i.gt_id);
                    for x in [i.adds_m, i.ad_m, i.visib_fract].into_iter().flatten() {
                        check(at.clone(), x);
                    }
                    check(format!("{at}.diameter_m"), i.diameter_m);
                }
            }
            for b in &sw.bins {
                check(format!("{}.{}.x", sw.name, b.label), b.x);
            }
            for b in &sw.breakdown {
                let place = format!("{}.breakdown.{}.{}", sw.name, b.variant, b.metric);
                check(format!("{place}.clean"), b.clean);
                check(format!("{place}.half"), b.half);
                for x in [b.level, b.lo, b.hi].into_iter().flatten() {
                    check(format!("{place}.level"), x);
                }
            }
        }
        for p in &self.paired {
            let place = format!("paired.{}.{}.{}.{}-{}", p.sweep, p.bin, p.metric, p.a, p.b);
            check(format!("{place}.diff"), p.diff);
            check(format!("{place}.lo"), p.lo);
            check(format!("{place}.hi"), p.hi);
        }
        bad
    }
}
