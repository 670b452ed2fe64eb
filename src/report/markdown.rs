//! The study report folder: `report.md` with every table, the plots (PNG + SVG) and links to
//! the overlay pictures, built from a [`StudyResults`] alone so it can be regenerated.
//!
//! It never runs a stage and never reads a dataset; statistics it shows come from the record,
//! except the accuracy-threshold curves, which are computed here from the stored instances.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;

use super::plots::{write_plot, LinePlot, Series, SeriesGroup};
use crate::study::breakdown::BREAKDOWN_METRICS;
use crate::study::results::{
    Breakdown, Cell, Interval, StudyResults, Sweep, TrainStep, TrainingLog, ValPoint,
};
use crate::study::stats::{threshold_curve, Metric};

/// `value [lo, hi]` with one decimal, or a dash for an empty sample.
pub fn fmt_interval(iv: &Interval) -> String {
    if iv.n == 0 {
        "–".to_string()
    } else {
        format!("{:.1} [{:.1}, {:.1}]", iv.value, iv.lo, iv.hi)
    }
}

fn cell_text(c: Option<&Cell>, m: Metric) -> String {
    match c {
        None => "–".into(),
        Some(c) => {
            let mut s = fmt_interval(m.of(&c.metrics));
            if c.metrics.n_failed > 0 {
                let _ = write!(s, " ({} failed)", c.metrics.n_failed);
            }
            s
        }
    }
}

fn pooled<'a>(sweep: &'a Sweep, variant: &str) -> Option<&'a Cell> {
    sweep.pooled.iter().find(|c| c.variant == variant)
}

/// The file stem of a sweep × metric plot.
pub fn sweep_plot_stem(sweep: &str, m: Metric) -> String {
    format!("{sweep}_{}", m.key())
}

/// The file stem of a sweep's accuracy-threshold curves.
pub fn curve_plot_stem(sweep: &str) -> String {
    format!("{sweep}_adds_threshold_curve")
}

/// The breakdown point of `variant` for `m` on `sweep`, when recorded.
fn breakdown_of<'a>(sweep: &'a Sweep, variant: &str, m: Metric) -> Option<&'a Breakdown> {
    sweep
        .breakdown
        .iter()
        .find(|b| b.variant == variant && b.metric == m.key())
}

/// A level in the sweep's units: at most two decimals, trailing zeros dropped.
fn fmt_level(x: f64) -> String {
    let s = format!("{x:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// One breakdown cell of the report's table: `level [lo, hi]` in the sweep's units, "> last"
/// for an end beyond the last level, and how many resamples never crossed.
fn breakdown_text(b: &Breakdown, last: f64) -> String {
    if b.clean <= 0.0 {
        return "no clean accuracy".into();
    }
    let beyond = format!("> {}", fmt_level(last));
    let end = |x: Option<f64>| x.map_or(beyond.clone(), fmt_level);
    let mut t = match b.level {
        Some(l) => fmt_level(l),
        None => format!("not reached ({beyond})"),
    };
    if b.resamples > 0 {
        let _ = write!(t, " [{}, {}]", end(b.lo), end(b.hi));
        if b.not_reached > 0 {
            let _ = write!(t, " ({} of {} never)", b.not_reached, b.resamples);
        }
    }
    t
}

/// The "Breakdown points" section: one table, a row per sweep and variant.
fn breakdown_section(s: &mut String, r: &StudyResults) {
    let sweeps: Vec<&Sweep> = r
        .sweeps
        .iter()
        .filter(|sw| !sw.breakdown.is_empty())
        .collect();
    if sweeps.is_empty() {
        return;
    }
    let axes: Vec<String> = sweeps
        .iter()
        .map(|sw| format!("`{}`: {}", sw.name, sw.axis))
        .collect();
    let _ = writeln!(
        s,
        "## Breakdown points\n\n\
         The level at which a variant's figure first falls to half of its value at the sweep's \
         clean (lowest) level, linearly interpolated between levels, in the sweep's axis units \
         ({}). A later recovery does not undo the first crossing; a curve that stays above half \
         at every level is \"not reached\"; without clean accuracy there is nothing to lose (the \
         record puts the level at the clean level). The interval is the 95 % percentile \
         bootstrap: the instances of every bin resampled ({} resamples), the clean value and the \
         crossing recomputed; a resample that never crosses counts as beyond the last level, \
         and their number is given. The crosses on the sweep plots mark these levels.\n\n\
         | sweep | variant | {} clean | breakdown | {} clean | breakdown |\n\
         |---|---|---:|---|---:|---|",
        axes.join("; "),
        r.bootstrap_samples,
        Metric::AdLt01d.label(),
        Metric::AddsAuc.label()
    );
    for sw in sweeps {
        let last = sw
            .bins
            .iter()
            .map(|b| b.x)
            .fold(f64::NEG_INFINITY, f64::max);
        for v in &r.variants {
            let mut row = format!("| {} | {v} |", sw.name);
            let mut any = false;
            for m in BREAKDOWN_METRICS {
                match breakdown_of(sw, v, m) {
                    Some(b) => {
                        any = true;
                        let _ = write!(row, " {:.1} | {} |", b.clean, breakdown_text(b, last));
                    }
                    None => row.push_str(" – | – |"),
                }
            }
            if any {
                let _ = writeln!(s, "{row}");
            }
        }
    }
    let _ = writeln!(s);
}

/// The plot group of a variant: bico's learned variants, the training-free and random
/// baselines, or an external estimator (any other name).
fn variant_group(v: &str) -> SeriesGroup {
    const BASELINES: [&str; 6] = [
        "icp",
        "ransac",
        "ransac-s",
        "ransac-m",
        "random",
        "random-scene",
    ];
    if BASELINES.contains(&v) {
        SeriesGroup::Baseline
    } else if crate::study::recipe::KNOWN_VARIANTS.contains(&v) {
        SeriesGroup::Learned
    } else {
        SeriesGroup::External
    }
}

fn sweep_plot(r: &StudyResults, sweep: &Sweep, m: Metric) -> LinePlot {
    let xs: Vec<f64> = sweep.bins.iter().map(|b| b.x).collect();
    let x_range = (
        xs.iter().copied().fold(f64::INFINITY, f64::min),
        xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    let series = r
        .variants
        .iter()
        .map(|v| {
            let mut points = Vec::new();
            let mut band = Vec::new();
            for b in &sweep.bins {
                if let Some(c) = StudyResults::cell(b, v) {
                    let iv = m.of(&c.metrics);
                    if iv.n > 0 {
                        points.push((b.x, iv.value));
                        band.push((b.x, iv.lo, iv.hi));
                    }
                }
            }
            // No mark without clean accuracy (the level is then the clean level by rule).
            let marks = breakdown_of(sweep, v, m)
                .filter(|b| b.clean > 0.0)
                .and_then(|b| b.level.map(|l| (l, b.half)))
                .into_iter()
                .collect();
            Series {
                name: v.clone(),
                points,
                band,
                marks,
                group: variant_group(v),
            }
        })
        .filter(|s| !s.points.is_empty())
        .collect();
    let marked = BREAKDOWN_METRICS.contains(&m) && !sweep.breakdown.is_empty();
    LinePlot {
        title: if marked {
            format!("{} vs {} (x: breakdown)", m.label(), sweep.axis)
        } else {
            format!("{} vs {}", m.label(), sweep.axis)
        },
        x_label: sweep.axis.clone(),
        y_label: m.label().to_string(),
        x_range,
        y_range: m.range(),
        series,
        legend_right: false,
        log_x: false,
    }
}

/// Thresholds of the accuracy-threshold curves: 0 to 10 cm in 2 mm steps, metres.
pub fn curve_thresholds_m() -> Vec<f64> {
    (0..=50).map(|k| k as f64 * 0.002).collect()
}

fn curve_plot(r: &StudyResults, sweep: &Sweep) -> LinePlot {
    let th = curve_thresholds_m();
    let series = r
        .variants
        .iter()
        .filter_map(|v| {
            let rows: Vec<_> = sweep
                .bins
                .iter()
                .filter_map(|b| StudyResults::cell(b, v))
                .flat_map(|c| c.instances.iter().cloned())
                .collect();
            if rows.is_empty() {
                return None;
            }
            let values = Metric::AddsAuc.values(&rows);
            Some(Series {
                name: v.clone(),
                points: threshold_curve(&values, &th)
                    .into_iter()
                    .map(|(t, a)| (t * 100.0, a))
                    .collect(),
                band: Vec::new(),
                marks: Vec::new(),
                group: variant_group(v),
            })
        })
        .collect();
    LinePlot {
        title: format!("ADD-S accuracy-threshold curve, {} (all bins)", sweep.name),
        x_label: "ADD-S threshold (cm)".into(),
        y_label: "instances below (%)".into(),
        x_range: (0.0, 10.0),
        y_range: (0.0, 100.0),
        series,
        legend_right: true,
        log_x: false,
    }
}

/// What [`write_report`] wrote, relative to the report folder.
#[derive(Debug, Clone, Default)]
pub struct ReportFiles {
    /// `report.md`.
    pub markdown: PathBuf,
    /// Plot stems (each written as `.png` and `.svg`).
    pub plots: Vec<String>,
}

/// The markdown text of the report.
pub fn render_markdown(r: &StudyResults) -> String {
    let mut s = String::new();
    title_section(&mut s, r);
    external_note(&mut s, r);
    stage_times_section(&mut s, r);
    if let Some(t) = &r.training {
        training_section(&mut s, t);
    }
    ablation_section(&mut s, r);
    breakdown_section(&mut s, r);
    per_object_section(&mut s, r);
    paired_section(&mut s, r);
    for sw in &r.sweeps {
        sweep_section(&mut s, r, sw);
    }
    if let Some(why) = &r.real_skipped {
        let _ = writeln!(s, "## Real frames (sim-to-real)\n\nNot run: {why}.\n");
    }
    s
}

/// The title and the paragraph on revision, intervals, n and seeds.
fn title_section(s: &mut String, r: &StudyResults) {
    let _ = writeln!(s, "# Robustness study: {}\n", r.name);
    let _ = writeln!(
        s,
        "Git revision `{}`. Every figure is a percentage with its 95 % percentile-bootstrap interval \
         ({} resamples) in brackets; n is the number of ground-truth instances, and an instance \
         without an estimate counts as a failure (infinite error). Seeds: {}.\n",
        r.git_rev,
        r.bootstrap_samples,
        r.seeds
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
}

/// The stage-times table, with a total row.
fn stage_times_section(s: &mut String, r: &StudyResults) {
    let _ = writeln!(
        s,
        "## Stage times\n\n| stage | seconds | note |\n|---|---:|---|"
    );
    let mut total = 0.0;
    for st in &r.stages {
        total += st.seconds;
        let _ = writeln!(
            s,
            "| {} | {:.1} | {} |",
            st.stage,
            st.seconds,
            if st.skipped {
                "skipped (already complete)"
            } else {
                ""
            }
        );
    }
    let _ = writeln!(s, "| **total** | **{total:.1}** | |\n");
}

/// Table 5 of the paper: every variant on the clean bin and pooled over each sweep, one table
/// per headline metric.
fn ablation_section(s: &mut String, r: &StudyResults) {
    let _ = writeln!(s, "## Ablation (Table 5 style)\n");
    for m in [
        Metric::AddsAuc,
        Metric::AdLt01d,
        Metric::NonsymAddLt01d,
        Metric::NonsymReMedian,
    ] {
        let mut header = format!("| variant ({}) |", m.label());
        let mut rule = "|---|".to_string();
        let clean = r
            .sweeps
            .first()
            .and_then(|sw| sw.bins.first().map(|b| (sw, b)));
        if let Some((sw, b)) = clean {
            let _ = write!(
                header,
                " {} {} (n {}) |",
                sw.name,
                b.label,
                b.cells.first().map_or(0, |c| c.metrics.n)
            );
            rule.push_str("---|");
        }
        for sw in &r.sweeps {
            let n = sw.pooled.first().map_or(0, |c| c.metrics.n);
            let _ = write!(header, " {} all (n {n}) |", sw.name);
            rule.push_str("---|");
        }
        let _ = writeln!(s, "{header}\n{rule}");
        for v in &r.variants {
            let mut row = format!("| {v} |");
            if let Some((_, b)) = clean {
                let _ = write!(row, " {} |", cell_text(StudyResults::cell(b, v), m));
            }
            for sw in &r.sweeps {
                let _ = write!(row, " {} |", cell_text(pooled(sw, v), m));
            }
            let _ = writeln!(s, "{row}");
        }
        let _ = writeln!(s);
    }
}

/// The paired-bootstrap differences between variants, or a line saying there were none.
fn paired_section(s: &mut String, r: &StudyResults) {
    let _ = writeln!(s, "## Paired significance\n");
    if r.paired.is_empty() {
        let _ = writeln!(
            s,
            "No pair of variants was evaluated on common instances.\n"
        );
        return;
    }
    let _ = writeln!(
        s,
        "Paired bootstrap of the difference on the same instances (percentage points).\n\n\
         | sweep | bin | metric | a − b | difference | 95 % interval | n | significant |\n\
         |---|---|---|---|---:|---|---:|---|"
    );
    for p in &r.paired {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} − {} | {:+.1} | [{:+.1}, {:+.1}] | {} | {} |",
            p.sweep,
            p.bin,
            p.metric,
            p.a,
            p.b,
            p.diff,
            p.lo,
            p.hi,
            p.n,
            if p.significant { "yes" } else { "no" }
        );
    }
    let _ = writeln!(s);
}

/// One sweep (or the sim-to-real section): its heading, a table per metric, the
/// threshold-curve plot and the overlay pictures.
fn sweep_section(s: &mut String, r: &StudyResults, sw: &Sweep) {
    let real = is_real(sw);
    sweep_heading(s, sw, real);
    for m in Metric::ALL {
        sweep_metric_table(s, r, sw, m, real);
    }
    bop19_table(s, r, sw);
    let stem = curve_plot_stem(&sw.name);
    let _ = writeln!(
        s,
        "### Accuracy-threshold curves\n\n![ADD-S threshold curves]({stem}.png) ([SVG]({stem}.svg))\n"
    );
    overlays_table(s, sw);
}

/// The heading of a sweep with its mask-quality table, or the sim-to-real introduction.
fn sweep_heading(s: &mut String, sw: &Sweep, real: bool) {
    if real {
        let _ = writeln!(
            s,
            "## Real frames (sim-to-real)\n\n\
             A second network, trained only on renders of these datasets' own meshes (no \
             real image in training), evaluated on their real sensor frames, one row per \
             dataset. Every instance of the split counts; the real masks are the datasets' \
             own `mask_visib`. These few frames are test fixtures, not the benchmarks' test \
             sets: the numbers do not compare to published ones.\n"
        );
    } else {
        let _ = writeln!(s, "## Sweep `{}`: {}\n", sw.name, sw.axis);
        mask_quality_table(s, sw);
    }
}

/// One metric of a sweep: its heading (with the plot, except for real frames) and a table of
/// every bin and the pooled row against every variant.
fn sweep_metric_table(s: &mut String, r: &StudyResults, sw: &Sweep, m: Metric, real: bool) {
    if real {
        let _ = writeln!(s, "### {}\n", m.label());
    } else {
        let _ = writeln!(
            s,
            "### {}\n\n![{} vs {}]({}.png) ([SVG]({}.svg))\n",
            m.label(),
            m.label(),
            sw.axis,
            sweep_plot_stem(&sw.name, m),
            sweep_plot_stem(&sw.name, m)
        );
    }
    bin_table_header(s, "n", &r.variants);
    for b in &sw.bins {
        let n = b.cells.first().map_or(0, |c| c.metrics.n);
        let mut row = format!("| {} | {} | {n} |", b.label, b.split);
        for v in &r.variants {
            let _ = write!(row, " {} |", cell_text(StudyResults::cell(b, v), m));
        }
        let _ = writeln!(s, "{row}");
    }
    let mut row = format!(
        "| **all** | | {} |",
        sw.pooled.first().map_or(0, |c| c.metrics.n)
    );
    for v in &r.variants {
        let _ = write!(row, " {} |", cell_text(pooled(sw, v), m));
    }
    let _ = writeln!(s, "{row}\n");
}

/// The BOP19 average recalls of every bin and variant (`[evaluate] bop19`), in percent:
/// `AR (VSD / MSSD / MSPD)`; nothing when the study did not compute them.
fn bop19_table(s: &mut String, r: &StudyResults, sw: &Sweep) {
    if !sw
        .bins
        .iter()
        .any(|b| b.cells.iter().any(|c| c.bop19.is_some()))
    {
        return;
    }
    let _ = writeln!(
        s,
        "### BOP19 average recall (%): AR (AR_VSD / AR_MSSD / AR_MSPD)

         The BOP Challenge 2019 protocol (`bico score --protocol bop19`, docs/scoring.md) on          the targets of each bin's instances (visible fraction >= 0.1); one target per image          and object. No interval: AR is not a mean over instances.
"
    );
    bin_table_header(s, "targets", &r.variants);
    let pct = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{:.1}", 100.0 * v));
    for b in &sw.bins {
        let targets = b
            .cells
            .iter()
            .find_map(|c| c.bop19.map(|f| f.targets))
            .unwrap_or(0);
        let mut row = format!("| {} | {} | {targets} |", b.label, b.split);
        for v in &r.variants {
            let t = StudyResults::cell(b, v)
                .and_then(|c| c.bop19)
                .map_or("–".to_string(), |f| {
                    format!(
                        "{} ({} / {} / {})",
                        pct(f.ar),
                        pct(f.ar_vsd),
                        pct(Some(f.ar_mssd)),
                        pct(Some(f.ar_mspd))
                    )
                });
            let _ = write!(row, " {t} |");
        }
        let _ = writeln!(s, "{row}");
    }
    let _ = writeln!(s);
}

/// The best, median and worst overlay of every cell of a sweep that has any; nothing when none
/// has.
fn overlays_table(s: &mut String, sw: &Sweep) {
    let with_overlays: Vec<_> = sw
        .bins
        .iter()
        .flat_map(|b| b.cells.iter().map(move |c| (b, c)))
        .filter(|(_, c)| !c.overlays.is_empty())
        .collect();
    if with_overlays.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "### Overlays\n\nGround truth green (thin axes), estimate magenta (thick axes); \
         best, median and worst ADD-S of the bin.\n\n| bin | variant | best | median | worst |\n|---|---|---|---|---|"
    );
    for (b, c) in with_overlays {
        let mut row = format!("| {} | {} |", b.label, c.variant);
        for case in ["best", "median", "worst"] {
            match c.overlays.iter().find(|o| o.case == case) {
                Some(o) => {
                    let err = o
                        .adds_m
                        .map_or("failed".to_string(), |e| format!("{:.1} mm", e * 1e3));
                    let _ = write!(row, " ![{case}]({}) {err} |", o.file);
                }
                None => row.push_str(" – |"),
            }
        }
        let _ = writeln!(s, "{row}");
    }
    let _ = writeln!(s);
}

/// Whether `sw` is the sim-to-real section (one bin per real dataset).
/// The estimators of `[[evaluate.external]]`, when the recipe has any.
fn external_note(s: &mut String, r: &StudyResults) {
    let Some(ext) = r.recipe["evaluate"]["external"].as_array() else {
        return;
    };
    let list: Vec<String> = ext
        .iter()
        .map(|e| {
            format!(
                "`{}` (`{}`)",
                e["name"].as_str().unwrap_or("?"),
                e["path"].as_str().unwrap_or("?")
            )
        })
        .collect();
    if !list.is_empty() {
        let _ = writeln!(
            s,
            "External estimators, read from BOP19 results CSVs (`{{split}}` is each study split's \
             id) and scored exactly as bico's variants: {}.\n",
            list.join(", ")
        );
    }
}

/// A mask-quality sweep's levels in physical units with the measured IoU of the given masks.
fn mask_quality_table(s: &mut String, sw: &Sweep) {
    if sw.bins.iter().all(|b| b.mask_iou.is_none()) {
        return;
    }
    let _ = writeln!(
        s,
        "Every estimator is given these masks instead of the true visible masks; scoring uses the \
         true ground truth.\n\n| level | split | mean IoU of the given mask with the true one |\n\
         |---|---|---:|"
    );
    for b in &sw.bins {
        let iou = b.mask_iou.map_or("–".to_string(), |v| format!("{v:.3}"));
        let _ = writeln!(s, "| {} | {} | {iou} |", b.label, b.split);
    }
    s.push('\n');
}

fn is_real(sw: &Sweep) -> bool {
    sw.name == crate::study::generate::REAL_SWEEP
}

/// The training plots' file stems.
pub const TRAINING_PLOTS: [&str; 3] = ["training_loss", "training_accuracy", "training_rotation"];

/// Means of `v` over consecutive windows of `w` steps, at the window's last step (+1, so the
/// first step sits at x = 1 on a log axis).
fn smoothed(steps: &[TrainStep], w: usize, f: impl Fn(&TrainStep) -> f64) -> Vec<(f64, f64)> {
    steps
        .chunks(w.max(1))
        .map(|c| {
            let m = c.iter().map(&f).sum::<f64>() / c.len() as f64;
            ((c[c.len() - 1].step + 1) as f64, m)
        })
        .collect()
}

/// The three learning-curve plots: loss terms, validation accuracy, validation rotation error.
fn training_plots(t: &TrainingLog) -> Vec<(String, LinePlot)> {
    let last = t.steps.last().map_or(1, |s| s.step + 1).max(2) as f64;
    let w = t.steps.len().div_ceil(150);
    let loss = |name: &str, f: fn(&TrainStep) -> f64| Series {
        name: name.to_string(),
        points: smoothed(&t.steps, w, f),
        band: Vec::new(),
        marks: Vec::new(),
        group: SeriesGroup::Learned,
    };
    let loss_series = vec![
        loss("total", |s| s.total),
        loss("pose (ADD), m", |s| s.pose),
        loss("BCM-S xyz, m", |s| s.bcm_s),
        loss("BCM-M xyz, m", |s| s.bcm_m),
    ];
    let y_max = loss_series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let val = |name: &str, scale: f64, f: fn(&ValPoint) -> Option<f64>| Series {
        name: name.to_string(),
        points: t
            .val
            .iter()
            .filter_map(|v| f(v).map(|y| (v.step.max(1) as f64, scale * y)))
            .collect(),
        band: Vec::new(),
        marks: Vec::new(),
        group: SeriesGroup::Learned,
    };
    let plot = |title: &str, y_label: &str, y_range: (f64, f64), series: Vec<Series>| LinePlot {
        title: title.to_string(),
        x_label: "optimiser step".into(),
        y_label: y_label.to_string(),
        x_range: (1.0, last),
        y_range,
        series: series
            .into_iter()
            .filter(|s| !s.points.is_empty())
            .collect(),
        legend_right: false,
        log_x: true,
    };
    vec![
        (
            TRAINING_PLOTS[0].to_string(),
            plot(
                "Training loss (mean per window)",
                "loss",
                (0.0, y_max),
                loss_series,
            ),
        ),
        (
            TRAINING_PLOTS[1].to_string(),
            plot(
                "Validation accuracy",
                "%",
                (0.0, 100.0),
                vec![
                    val("PoseReg ADD(-S) < 0.1 d", 100.0, |v| {
                        v.pose_reg_add_s_lt_01d
                    }),
                    val("full ADD(-S) < 0.1 d", 100.0, |v| v.full_add_s_lt_01d),
                    val("PoseReg non-sym ADD < 0.1 d", 100.0, |v| {
                        v.pose_reg_nonsym_add_lt_01d
                    }),
                    val("full non-sym ADD < 0.1 d", 100.0, |v| {
                        v.full_nonsym_add_lt_01d
                    }),
                    val("full ADD-S AUC", 1.0, |v| v.full_adds_auc),
                ],
            ),
        ),
        (
            TRAINING_PLOTS[2].to_string(),
            plot(
                "Validation rotation error, non-symmetric objects",
                "median rotation error (deg)",
                (0.0, 180.0),
                vec![
                    val("PoseReg", 1.0, |v| v.pose_reg_nonsym_re_median_deg),
                    val("full", 1.0, |v| v.full_nonsym_re_median_deg),
                ],
            ),
        ),
    ]
}

/// The clean bin's figures per object: ADD(-S) < 0.1 d for every variant, and for the
/// non-symmetric objects the median rotation error (no intervals: the counts are small).
fn per_object_section(s: &mut String, r: &StudyResults) {
    let Some((sw, b)) = r
        .sweeps
        .first()
        .and_then(|sw| sw.bins.first().map(|b| (sw, b)))
    else {
        return;
    };
    let mut objs: Vec<(u32, bool)> = b
        .cells
        .iter()
        .flat_map(|c| c.instances.iter().map(|i| (i.obj_id, i.symmetric)))
        .collect();
    objs.sort_unstable();
    objs.dedup_by_key(|o| o.0);
    if objs.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "## Per object ({} {})\n\nADD(-S) < 0.1 d in percent (ADD-S for the symmetric objects, \
         marked *), then the median rotation error in degrees for the non-symmetric ones (a \
         failure counts as 180).\n",
        sw.name, b.label
    );
    let mut header = "| object | n |".to_string();
    let mut rule = "|---|---:|".to_string();
    for v in &r.variants {
        let _ = write!(header, " {v} |");
        rule.push_str("---|");
    }
    let _ = writeln!(s, "{header}\n{rule}");
    for (obj, sym) in objs {
        let n = b.cells.first().map_or(0, |c| {
            c.instances.iter().filter(|i| i.obj_id == obj).count()
        });
        let mut row = format!("| {obj}{} | {n} |", if sym { "*" } else { "" });
        for v in &r.variants {
            let text = StudyResults::cell(b, v).map_or("–".to_string(), |c| {
                let rows: Vec<_> = c.instances.iter().filter(|i| i.obj_id == obj).collect();
                if rows.is_empty() {
                    return "–".to_string();
                }
                let hit = rows.iter().filter(|i| i.ad_rel_or_inf() < 0.1).count();
                let pct = 100.0 * hit as f64 / rows.len() as f64;
                if sym {
                    format!("{pct:.0}")
                } else {
                    let re: Vec<f64> = rows.iter().map(|i| i.re_deg.unwrap_or(180.0)).collect();
                    let med = bico_dataset::metrics::median(&re);
                    format!("{pct:.0}, {med:.0}°")
                }
            });
            let _ = write!(row, " {text} |");
        }
        let _ = writeln!(s, "{row}");
    }
    let _ = writeln!(s);
}

/// The report's "Training" section.
fn training_section(s: &mut String, t: &TrainingLog) {
    let _ = writeln!(
        s,
        "## Training\n\n{} optimiser steps at {:.1} instances/s of optimiser steps (data loading \
         and validation excluded). Validation: held-out frames of the training split, never the \
         test sweeps; percentages of those instances, rotation errors in degrees (medians over \
         the non-symmetric objects).\n",
        t.steps.len(),
        t.step_instances_per_s
    );
    for stem in TRAINING_PLOTS {
        let _ = writeln!(s, "![{stem}]({stem}.png) ([SVG]({stem}.svg))\n");
    }
    let pct = |v: Option<f64>| v.map_or("–".to_string(), |x| format!("{:.1}", 100.0 * x));
    let deg = |v: Option<f64>| v.map_or("–".to_string(), |x| format!("{x:.1}"));
    let _ = writeln!(
        s,
        "| step | epoch | n | PoseReg ADD(-S) < 0.1 d | full ADD(-S) < 0.1 d | PoseReg non-sym ADD < 0.1 d | full non-sym ADD < 0.1 d | PoseReg non-sym RE | full non-sym RE |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for v in &t.val {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            v.step,
            v.epoch,
            v.instances,
            pct(v.pose_reg_add_s_lt_01d),
            pct(v.full_add_s_lt_01d),
            pct(v.pose_reg_nonsym_add_lt_01d),
            pct(v.full_nonsym_add_lt_01d),
            deg(v.pose_reg_nonsym_re_median_deg),
            deg(v.full_nonsym_re_median_deg)
        );
    }
    let _ = writeln!(s);
}

/// Writes `report.md` and every plot into `report_dir` (created if missing).
pub fn write_report(r: &StudyResults, report_dir: &Path) -> anyhow::Result<ReportFiles> {
    std::fs::create_dir_all(report_dir)
        .with_context(|| format!("creating {}", report_dir.display()))?;
    let mut files = ReportFiles::default();
    for sw in &r.sweeps {
        // The real datasets are categories, not an axis: no line plot, tables only.
        let metrics: &[Metric] = if is_real(sw) { &[] } else { &Metric::ALL };
        for &m in metrics {
            let stem = sweep_plot_stem(&sw.name, m);
            write_plot(&sweep_plot(r, sw, m), report_dir, &stem)?;
            files.plots.push(stem);
        }
        let stem = curve_plot_stem(&sw.name);
        write_plot(&curve_plot(r, sw), report_dir, &stem)?;
        files.plots.push(stem);
    }
    if let Some(t) = &r.training {
        for (stem, plot) in training_plots(t) {
            write_plot(&plot, report_dir, &stem)?;
            files.plots.push(stem);
        }
    }
    let md = report_dir.join("report.md");
    bico_dataset::io::write_atomic(&md, render_markdown(r).as_bytes())
        .with_context(|| format!("writing {}", md.display()))?;
    files.markdown = PathBuf::from("report.md");
    Ok(files)
}

/// The header and rule of a per-bin table: `bin`, `split`, a right-aligned count column named
/// `count`, then one column per variant.
fn bin_table_header(s: &mut String, count: &str, variants: &[String]) {
    let mut header = format!("| bin | split | {count} |");
    let mut rule = "|---|---|---:|".to_string();
    for v in variants {
        let _ = write!(header, " {v} |");
        rule.push_str("---|");
    }
    let _ = writeln!(s, "{header}\n{rule}");
}
