//! Report, plots and comparison on a synthetic study record (no dataset, no network).

use super::compare::{compare, write_comparison};
use super::markdown::{curve_plot_stem, sweep_plot_stem, write_report};
use crate::study::breakdown::sweep_breakdowns;
use crate::study::results::*;
use crate::study::stats::{
    make_cell_with_resamples, paired_test, pooled_cell, tests::synthetic_rows, Metric,
};

/// A study with an occlusion sweep of 3 bins and a noise sweep of 2 levels, 3 variants whose
/// errors grow with the bin, every 9th instance of the worst variant a failure.
pub fn synthetic_results(seed_salt: u64) -> StudyResults {
    let variants = ["full", "pose-reg", RANDOM_VARIANT];
    let mut sweeps = Vec::new();
    for (name, axis, xs) in [
        ("occlusion", "occlusion (%)", vec![5.0, 35.0, 65.0]),
        ("noise_kinect_v1", "noise level", vec![0.0, 2.0]),
    ] {
        let mut boots = Vec::new();
        let bins: Vec<BinResult> = xs
            .iter()
            .enumerate()
            .map(|(k, &x)| {
                let (cells, bin_boots): (Vec<Cell>, Vec<_>) = variants
                    .iter()
                    .enumerate()
                    .map(|(vi, v)| {
                        let centre = 0.004 * (1.0 + k as f64) * (1.0 + 3.0 * vi as f64);
                        let fail = if vi == 2 { 9 } else { 0 };
                        make_cell_with_resamples(
                            v,
                            synthetic_rows(24, centre, fail, seed_salt + vi as u64),
                            100,
                            7,
                        )
                    })
                    .unzip();
                boots.push(bin_boots);
                BinResult {
                    label: format!("bin {k}"),
                    x,
                    split: format!("test_{name}_{k}"),
                    cells,
                    mask_iou: None,
                }
            })
            .collect();
        let pooled = variants
            .iter()
            .map(|v| {
                let cells: Vec<&Cell> = bins
                    .iter()
                    .filter_map(|b| StudyResults::cell(b, v))
                    .collect();
                pooled_cell(v, &cells, 100, 7)
            })
            .collect();
        let mut sweep = Sweep {
            name: name.into(),
            axis: axis.into(),
            bins,
            pooled,
            breakdown: Vec::new(),
        };
        let names: Vec<String> = variants.iter().map(|v| v.to_string()).collect();
        sweep.breakdown = sweep_breakdowns(&sweep, &names, &boots);
        sweeps.push(sweep);
    }
    let b0 = &sweeps[0].bins[0];
    let paired = vec![paired_test(
        "occlusion",
        &b0.label,
        Metric::AddsAuc,
        "full",
        &StudyResults::cell(b0, "full").unwrap().instances,
        "pose-reg",
        &StudyResults::cell(b0, "pose-reg").unwrap().instances,
        100,
        3,
    )
    .unwrap()];
    StudyResults {
        schema: SCHEMA_VERSION,
        name: "synthetic".into(),
        git_rev: "unknown".into(),
        recipe: serde_json::json!({"study": {"seed": 1, "name": "synthetic"}}),
        seeds: vec![("study".into(), 1)],
        stages: vec![StageTime {
            stage: "train".into(),
            seconds: 12.5,
            skipped: false,
        }],
        variants: variants.iter().map(|s| s.to_string()).collect(),
        bootstrap_samples: 100,
        sweeps,
        paired,
        real_skipped: None,
        training: None,
    }
}

#[test]
fn synthetic_record_is_finite_and_round_trips_through_json() {
    let r = synthetic_results(0);
    assert!(
        r.non_finite_numbers().is_empty(),
        "{:?}",
        r.non_finite_numbers()
    );
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("results.json");
    r.save(&p).unwrap();
    let back = StudyResults::load(&p).unwrap();
    assert_eq!(back, r);
    // A failure is stored as null, never as a non-finite number.
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.contains("\"adds_m\": null"));
    assert!(!text.contains("inf") && !text.contains("NaN"));
}

#[test]
fn non_finite_numbers_are_reported_by_place() {
    let mut r = synthetic_results(0);
    r.sweeps[0].bins[1].cells[0].metrics.adds_auc.hi = f64::NAN;
    r.stages[0].seconds = f64::INFINITY;
    let bad = r.non_finite_numbers();
    assert_eq!(bad.len(), 2, "{bad:?}");
    assert!(bad
        .iter()
        .any(|b| b.contains("occlusion.bin 1.full.adds_auc.hi")));
}

#[test]
fn report_writes_markdown_and_decodable_plots() {
    let r = synthetic_results(0);
    let dir = tempfile::tempdir().unwrap();
    let files = write_report(&r, dir.path()).unwrap();
    assert_eq!(files.plots.len(), 2 * (Metric::ALL.len() + 1));
    for stem in &files.plots {
        let png = image::open(dir.path().join(format!("{stem}.png"))).unwrap();
        assert!(png.width() > 100 && png.height() > 100);
        let svg = std::fs::read_to_string(dir.path().join(format!("{stem}.svg"))).unwrap();
        assert!(svg.contains("</svg>"));
    }
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    for needle in [
        "## Ablation",
        "## Paired significance",
        "full − pose-reg",
        "## Stage times",
        "| train | 12.5 |",
        &format!("{}.png", sweep_plot_stem("occlusion", Metric::AddsAuc)),
        &format!("{}.png", curve_plot_stem("noise_kinect_v1")),
        "failed)",
        "## Per object (occlusion",
        "non-symmetric ADD < 0.1 d (%)",
        "non-symmetric median rotation error (deg)",
    ] {
        assert!(md.contains(needle), "missing {needle:?}");
    }
    // The clean bin's ADD-S AUC of the full variant appears with its interval.
    let c = StudyResults::cell(&r.sweeps[0].bins[0], "full").unwrap();
    let iv = c.metrics.adds_auc;
    let shown = format!("{:.1} [{:.1}, {:.1}]", iv.value, iv.lo, iv.hi);
    assert!(md.contains(&shown), "{shown}");
}

#[test]
fn breakdown_points_reach_the_report_and_an_old_record_still_loads() {
    let mut r = synthetic_results(0);
    // 3 variants x 2 metrics per sweep, each with the study's 100 resamples.
    for sw in &r.sweeps {
        assert_eq!(sw.breakdown.len(), 6, "{}", sw.name);
        assert!(sw.breakdown.iter().all(|b| b.resamples == 100));
    }
    // Hand-set records, one of each kind, on the occlusion sweep (levels 5 to 65).
    let b = &mut r.sweeps[0].breakdown;
    b[0] = Breakdown {
        variant: "full".into(),
        metric: "ad_lt_01d".into(),
        clean: 80.0,
        half: 40.0,
        level: Some(20.0),
        lo: Some(12.5),
        hi: None,
        resamples: 100,
        not_reached: 30,
    };
    b[1] = Breakdown {
        variant: "full".into(),
        metric: "adds_auc".into(),
        clean: 90.0,
        half: 45.0,
        level: None,
        lo: Some(40.0),
        hi: None,
        resamples: 100,
        not_reached: 90,
    };
    b[2].clean = 0.0;
    b[2].half = 0.0;
    let dir = tempfile::tempdir().unwrap();
    write_report(&r, dir.path()).unwrap();
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("## Breakdown points"));
    assert!(
        md.contains(
            "| occlusion | full | 80.0 | 20 [12.5, > 65] (30 of 100 never) | 90.0 | \
             not reached (> 65) [40, > 65] (90 of 100 never) |"
        ),
        "{md}"
    );
    assert!(md.contains("| occlusion | pose-reg |") && md.contains("no clean accuracy"));
    // The plot marks the crossing: the title says so and the SVG holds the ring of the mark.
    let svg = std::fs::read_to_string(dir.path().join(format!(
        "{}.svg",
        sweep_plot_stem("occlusion", Metric::AdLt01d)
    )))
    .unwrap();
    assert!(svg.contains("(x: breakdown)") && svg.contains("r=\"10\""));
    // The record round-trips, and a results.json written before breakdown points loads.
    let p = dir.path().join("results.json");
    r.save(&p).unwrap();
    assert_eq!(StudyResults::load(&p).unwrap(), r);
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    for sw in v["sweeps"].as_array_mut().unwrap() {
        sw.as_object_mut().unwrap().remove("breakdown");
    }
    std::fs::write(&p, v.to_string()).unwrap();
    let old = StudyResults::load(&p).unwrap();
    assert!(old.sweeps.iter().all(|sw| sw.breakdown.is_empty()));
}

#[test]
fn comparing_a_study_with_itself_gives_zero_differences() {
    let r = synthetic_results(0);
    let c = compare(&r, &r);
    assert!(c.recipe_differences.is_empty());
    // 2 sweeps: (3 + 1) and (2 + 1) bins, 3 variants, every metric.
    assert_eq!(c.rows.len(), (4 + 3) * 3 * Metric::ALL.len());
    assert!(c.rows.iter().all(|row| row.diff == 0.0 && !row.disjoint));
}

#[test]
fn comparing_two_different_studies_shows_the_change() {
    let a = synthetic_results(0);
    let mut b = synthetic_results(0);
    b.recipe = serde_json::json!({"study": {"seed": 2, "name": "synthetic"}});
    for sw in &mut b.sweeps {
        for bin in &mut sw.bins {
            for c in &mut bin.cells {
                c.metrics.adds_auc.value += 10.0;
                c.metrics.adds_auc.lo += 10.0;
                c.metrics.adds_auc.hi += 10.0;
            }
        }
    }
    let c = compare(&a, &b);
    assert_eq!(c.recipe_differences, vec!["study.seed".to_string()]);
    let auc: Vec<_> = c
        .rows
        .iter()
        .filter(|r| r.metric == "adds_auc" && r.bin != "all")
        .collect();
    assert!(!auc.is_empty());
    assert!(auc.iter().all(|r| (r.diff - 10.0).abs() < 1e-9));
    let dir = tempfile::tempdir().unwrap();
    let md = write_comparison(&c, dir.path()).unwrap();
    assert!(md.contains("study.seed"));
    assert!(dir.path().join("compare.json").exists());
}

#[test]
fn training_section_has_learning_curves_on_a_log_axis() {
    let mut r = synthetic_results(0);
    let steps: Vec<TrainStep> = (0..400)
        .map(|i| TrainStep {
            step: i,
            epoch: i / 100,
            total: 0.5 / (1.0 + i as f64 * 0.01),
            pose: 0.1,
            bcm_s: 0.05,
            bcm_m: 0.05,
            normal_s: 1.0,
            normal_m: 1.0,
            lr: 1e-3,
            seconds: 0.4,
            instances: 8,
        })
        .collect();
    let val: Vec<ValPoint> = [50usize, 100, 200, 400]
        .iter()
        .map(|&s| ValPoint {
            step: s,
            epoch: (s - 1) / 100,
            instances: 64,
            pose_reg_add_s_lt_01d: Some(s as f64 / 1000.0),
            pose_reg_nonsym_add_lt_01d: Some(s as f64 / 2000.0),
            pose_reg_nonsym_re_median_deg: Some(120.0 - s as f64 / 10.0),
            pose_reg_adds_auc: Some(70.0),
            full_add_s_lt_01d: Some(s as f64 / 800.0),
            full_nonsym_add_lt_01d: None,
            full_nonsym_re_median_deg: Some(100.0),
            full_adds_auc: Some(75.0),
        })
        .collect();
    r.training = Some(TrainingLog {
        steps,
        val,
        step_instances_per_s: 20.0,
    });
    let dir = tempfile::tempdir().unwrap();
    let files = write_report(&r, dir.path()).unwrap();
    for stem in super::markdown::TRAINING_PLOTS {
        assert!(files.plots.iter().any(|p| p == stem), "{stem}");
        let png = image::open(dir.path().join(format!("{stem}.png"))).unwrap();
        assert!(png.width() > 100);
        let svg = std::fs::read_to_string(dir.path().join(format!("{stem}.svg"))).unwrap();
        // Log-scale ticks: 1, 10 and 100 steps are labelled.
        assert!(svg.contains("(log scale)"), "{stem}");
    }
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("## Training"));
    assert!(md.contains("400 optimiser steps at 20.0 instances/s"));
    // The last validation point's row: PoseReg 40.0 %, full 50.0 %, full non-sym "–".
    assert!(
        md.contains("| 400 | 3 | 64 | 40.0 | 50.0 | 20.0 | – | 80.0 | 100.0 |"),
        "{md}"
    );
    // It survives results.json.
    let p = dir.path().join("results.json");
    r.save(&p).unwrap();
    assert_eq!(StudyResults::load(&p).unwrap().training, r.training);
}
