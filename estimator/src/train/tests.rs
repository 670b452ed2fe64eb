//! Tests of the training loop on synthetic instances at toy sizes (debug-mode friendly).

use std::cell::RefCell;
use std::path::Path;

use super::*;
use crate::net::{load_checkpoint, BicoNetConfig};
use burn::tensor::Device;

/// The small topology at toy widths, without dropout (no use of burn's global RNG at all).
fn tiny() -> BicoNetConfig {
    BicoNetConfig::toy(1)
}

fn config(out: &Path, epochs: usize, seed: u64) -> FitConfig {
    FitConfig {
        net: tiny(),
        epochs,
        batch: 2,
        accum: 2,
        threads: 2,
        seed,
        base_lr: 1e-3,
        warmup_steps: 0,
        schedule: ScheduleKind::Short,
        sym_rule: SymRule::Nearest,
        val_every: 0,
        val_full: false,
        max_val: 0,
        out: out.to_path_buf(),
        start_epoch: 0,
    }
}

fn data(train: usize, val: usize) -> SyntheticData {
    SyntheticData::for_config(&tiny(), train, val, 11)
}

fn run(cfg: &FitConfig, d: &SyntheticData) -> Result<TrainSummary, TrainError> {
    fit(cfg, d, &|_| {}, &mut |_| Ok(()))
}

/// log.csv without the timing column.
fn losses(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join(LOG_CSV)).unwrap();
    let col = logs::LOG_HEADER
        .split(',')
        .position(|c| c == "seconds")
        .unwrap();
    text.lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != col)
                .map(|(_, f)| f)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

/// Runs test `name` of this binary alone in a child process with `BICO_TRAIN_CHILD` = `mode`
/// and `BICO_TRAIN_OUT` = `out`: burn's RNG is process-wide, so a run is only reproducible in a
/// process where nothing else draws random numbers (see `init`).
fn in_child(name: &str, mode: &str, out: &Path) {
    let exe = std::env::current_exe().unwrap();
    let status = std::process::Command::new(exe)
        .args(["--exact", name, "--test-threads=1", "--nocapture"])
        .env("BICO_TRAIN_CHILD", mode)
        .env("BICO_TRAIN_OUT", out)
        .status()
        .unwrap();
    assert!(status.success(), "child {mode} failed");
}

fn child() -> Option<(String, std::path::PathBuf)> {
    let mode = std::env::var("BICO_TRAIN_CHILD").ok()?;
    let out = std::env::var_os("BICO_TRAIN_OUT")?;
    Some((mode, out.into()))
}

const SAME_SEED: &str = "train::tests::same_seed_gives_identical_loss_logs";

#[test]
fn same_seed_gives_identical_loss_logs() {
    let d = data(6, 2);
    if let Some((mode, out)) = child() {
        let seed = if mode == "other" { 4 } else { 3 };
        let s = run(&config(&out, 1, seed), &d).unwrap();
        assert_eq!(s.instances, 6);
        assert_eq!(s.epochs_run, 1);
        assert!(s.last_val.is_some());
        return;
    }
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    in_child(SAME_SEED, "same", a.path());
    in_child(SAME_SEED, "same", b.path());
    in_child(SAME_SEED, "other", c.path());
    let (la, lb, lc) = (losses(a.path()), losses(b.path()), losses(c.path()));
    assert_eq!(la.len(), 1 + 2, "6 instances, 4 per step: 2 steps");
    assert_eq!(la, lb);
    assert_ne!(la, lc, "another seed must give other losses");
    for f in [BEST_CKPT, LAST_CKPT, VAL_CSV] {
        assert!(a.path().join(f).is_file(), "{f} missing");
    }
}

const RESUMED: &str = "train::tests::resumed_run_repeats_the_uninterrupted_one";

#[test]
fn resumed_run_repeats_the_uninterrupted_one() {
    let d = data(4, 2);
    if let Some((mode, out)) = child() {
        let cfg = config(&out, 2, 5);
        if mode == "straight" {
            run(&cfg, &d).unwrap();
            return;
        }
        // Interrupt after the first epoch (the hook fails), then resume from last.ckpt.
        let err = fit(&cfg, &d, &|_| {}, &mut |r| {
            if r.completed == 1 {
                Err(TrainError::Config("interrupted".into()))
            } else {
                Ok(())
            }
        })
        .unwrap_err();
        assert!(err.to_string().contains("interrupted"));
        let mut resume = cfg.clone();
        resume.start_epoch = 1;
        let s = run(&resume, &d).unwrap();
        assert_eq!((s.start_epoch, s.epochs_run), (1, 1));
        return;
    }
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    in_child(RESUMED, "straight", a.path());
    in_child(RESUMED, "resumed", b.path());
    assert_eq!(losses(a.path()).len(), 3);
    assert_eq!(losses(a.path()), losses(b.path()));
    let val = |p: &Path| {
        logs::read_val(&p.join(VAL_CSV), usize::MAX)
            .unwrap()
            .into_iter()
            .map(|v| (v.epoch, v.add_s_auc, v.add_s_mean))
            .collect::<Vec<_>>()
    };
    assert_eq!(val(a.path()), val(b.path()));
}

#[test]
fn non_finite_loss_stops_and_keeps_the_last_good_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let clean = data(4, 1);
    let cfg = config(dir.path(), 2, 8);
    let events = RefCell::new(0usize);
    fit(&cfg, &clean, &|_| *events.borrow_mut() += 1, &mut |r| {
        if r.completed == 1 {
            Err(TrainError::Config("stop".into()))
        } else {
            Ok(())
        }
    })
    .unwrap_err();
    assert!(*events.borrow() > 0);
    let last = std::fs::read(dir.path().join(LAST_CKPT)).unwrap();
    let mut poisoned = clean.clone();
    poisoned.poison = vec![2];
    let mut resume = cfg.clone();
    resume.start_epoch = 1;
    let err = run(&resume, &poisoned).unwrap_err();
    match &err {
        TrainError::NonFinite {
            epoch, instances, ..
        } => {
            assert_eq!(*epoch, 1);
            assert!(
                instances.iter().any(|l| l == "synthetic/train/2"),
                "{instances:?}"
            );
        }
        other => panic!("unexpected error {other}"),
    }
    assert!(err.to_string().contains("synthetic/train/2"), "{err}");
    assert_eq!(std::fs::read(dir.path().join(LAST_CKPT)).unwrap(), last);
    load_checkpoint(&dir.path().join(LAST_CKPT), Some(&tiny()), &Device::flex()).unwrap();
}

#[test]
fn instances_without_depth_are_skipped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = data(6, 0);
    d.no_depth = vec![1, 4];
    let s = run(&config(dir.path(), 2, 1), &d).unwrap();
    assert_eq!(s.skipped, 4);
    assert_eq!(s.instances, 8);
    // Without validation data every epoch is the best one.
    assert_eq!(s.best_epoch, Some(1));
    assert!(s.best.is_none());
}

#[test]
fn bad_options_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path(), 1, 1);
    cfg.accum = 0;
    assert!(matches!(run(&cfg, &data(2, 0)), Err(TrainError::Config(_))));
    let cfg = config(dir.path(), 1, 1);
    assert!(matches!(
        run(&cfg, &data(0, 0)),
        Err(TrainError::NoInstances)
    ));
}

/// Four ellipsoid instances, marked symmetric, validated on themselves under `rule`: the
/// PoseReg ADD-S must fall well below the untrained network's, and best.ckpt must be the best
/// validated epoch.
/// The overfit check of `rule`, run alone in a child process (`name` is the calling test):
/// whether 60 steps reach the bound depends on the initial weights, and those are the seed's
/// only where no other test draws from burn's process-wide RNG at the same time (see `init`).
fn overfits_symmetric_instances(name: &str, rule: SymRule) {
    if child().is_none() {
        let out = tempfile::tempdir().unwrap();
        in_child(name, "overfit", out.path());
        return;
    }
    const EPOCHS: usize = 60;
    let dir = tempfile::tempdir().unwrap();
    let mut d = data(4, 4);
    d.val_is_train = true;
    d.symmetric = true;
    let mut cfg = config(dir.path(), EPOCHS, 2);
    cfg.batch = 4;
    cfg.accum = 1;
    cfg.base_lr = 3e-3;
    cfg.sym_rule = rule;
    cfg.val_full = true;
    cfg.val_every = 7;
    let s = run(&cfg, &d).unwrap();
    let rows = logs::read_val(&dir.path().join(VAL_CSV), usize::MAX).unwrap();
    // One step an epoch: every epoch's end, plus nothing mid-epoch (a step is an epoch).
    assert_eq!(rows.len(), EPOCHS);
    assert!(rows.iter().all(|r| r.full.is_some()));
    assert!(rows.windows(2).all(|w| w[0].step < w[1].step));
    let first = rows[0].adds_mean;
    let best = s.best.unwrap();
    assert!(
        best.adds_mean < 0.3 * first && best.adds_mean < 0.02,
        "{rule:?}: ADD-S {first} -> {}",
        best.adds_mean
    );
    assert_eq!(Some(best.epoch), s.best_epoch);
    assert!(rows.iter().all(|r| !r.better_than(&best)));
    // For symmetric objects ADD(-S) is ADD-S, and the rotation error is symmetry-aware.
    assert_eq!(best.add_s_mean, best.adds_mean);
    assert_eq!(best.symmetric, 4);
    assert!(best.pose_reg.nonsym_add_lt_01d.is_nan());
    assert!(best.pose_reg.sym_rot_med_deg < rows[0].pose_reg.sym_rot_med_deg);
    let ck = load_checkpoint(&dir.path().join(BEST_CKPT), Some(&tiny()), &Device::flex()).unwrap();
    assert!(ck.optimizer.is_none());
}

#[test]
fn overfits_a_few_symmetric_instances_with_the_nearest_rule() {
    overfits_symmetric_instances(
        "train::tests::overfits_a_few_symmetric_instances_with_the_nearest_rule",
        SymRule::Nearest,
    );
}

#[test]
fn overfits_a_few_symmetric_instances_with_the_paper_rule() {
    overfits_symmetric_instances(
        "train::tests::overfits_a_few_symmetric_instances_with_the_paper_rule",
        SymRule::Mean,
    );
}

#[test]
fn validation_points_every_few_steps_and_at_epoch_ends() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(dir.path(), 2, 4);
    cfg.batch = 1;
    cfg.accum = 1;
    cfg.val_every = 2;
    let d = data(5, 2); // 5 steps an epoch: mid-epoch points after steps 2, 4 (and 6, 8)
    let s = run(&cfg, &d).unwrap();
    let rows = logs::read_val(&dir.path().join(VAL_CSV), usize::MAX).unwrap();
    let steps: Vec<(usize, usize)> = rows.iter().map(|r| (r.epoch, r.step)).collect();
    assert_eq!(steps, vec![(0, 2), (0, 4), (0, 5), (1, 6), (1, 8), (1, 10)]);
    // The best epoch is chosen among epoch ends only.
    assert!([5, 10].contains(&s.best.unwrap().step));
    let log = logs::read_log(&dir.path().join(LOG_CSV), usize::MAX).unwrap();
    assert_eq!(log.len(), 10);
    assert!(log
        .iter()
        .enumerate()
        .all(|(i, r)| r.step == i && r.instances == 1));
    // The learning rate of each step is the schedule's.
    let sched = LrSchedule {
        base: cfg.base_lr,
        warmup_steps: 0,
        kind: ScheduleKind::Short,
        steps_per_epoch: 5,
        epochs: 2,
    };
    for r in &log {
        assert!((r.lr - sched.rate(r.step)).abs() < 1e-12 * r.lr.max(1e-30));
    }
}
