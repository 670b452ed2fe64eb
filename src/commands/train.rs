//! `bico train`: flags → [`TrainConfig`], a progress bar, the summary.

use std::process::ExitCode;

use anyhow::{bail, Context};
use bico_estimator::train::{train, NetSize, TrainConfig, TrainEvent, ValSource};
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::{CropArg, NetSpec, TrainArgs};

/// Builds the library configuration from the flags.
pub fn config(a: &TrainArgs) -> anyhow::Result<TrainConfig> {
    let mut c = TrainConfig::new(&a.data, &a.out);
    c.net = net_size(&a.config)?;
    c.epochs = a.epochs;
    c.batch = a.batch;
    c.accum = a.accum;
    c.seed = a.seed;
    c.split = a.split.clone();
    c.val = match (&a.val_split, a.val_fraction) {
        (Some(s), _) => ValSource::Split(s.clone()),
        (None, Some(f)) => ValSource::Fraction(f),
        (None, None) => ValSource::Fraction(0.1),
    };
    c.objects = a.objects.clone();
    c.crop = match a.crop {
        CropArg::Paper => None,
        CropArg::Side(s) => Some(s),
    };
    c.max_val = a.max_val;
    c.threads = a.threads as usize;
    c.augment = !a.no_augment;
    c.base_lr = a.lr;
    c.warmup_steps = a.warmup_steps;
    c.schedule = a.schedule.into();
    c.sym_rule = a.sym_rule.into();
    c.val_every = a.val_every;
    c.val_full = !a.no_val_full;
    if !(c.base_lr.is_finite() && c.base_lr > 0.0 && c.base_lr <= 1.0) {
        bail!("--lr {}: must be in (0, 1]", c.base_lr);
    }
    Ok(c)
}

/// `small`, `paper`, or a JSON network configuration file (read and checked here).
pub fn net_size(spec: &NetSpec) -> anyhow::Result<NetSize> {
    match spec {
        NetSpec::Named(n) => Ok((*n).into()),
        NetSpec::File(p) => {
            if !p.is_file() {
                bail!(
                    "--config {}: expected small, paper or a network configuration JSON file",
                    p.display()
                );
            }
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading network configuration {}", p.display()))?;
            let net: bico_estimator::net::BicoNetConfig = serde_json::from_str(&text)
                .with_context(|| format!("{}: not a network configuration", p.display()))?;
            net.validate()
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
            Ok(NetSize::Custom(Box::new(net)))
        }
    }
}

/// `bico train ...`.
pub fn run(a: &TrainArgs) -> anyhow::Result<ExitCode> {
    let cfg = config(a)?;
    let bar = ProgressBar::hidden();
    let progress = train_progress(&bar);
    let summary = train(&cfg, &progress)?;
    bar.finish_and_clear();
    println!(
        "{}: {} epochs run ({}..{}), {} instances at {:.1} instances/s, {} skipped; best epoch {}",
        cfg.out.display(),
        summary.epochs_run,
        summary.start_epoch,
        summary.epochs,
        summary.instances,
        summary.instances_per_s,
        summary.skipped,
        summary
            .best_epoch
            .map_or("-".to_string(), |e| e.to_string())
    );
    Ok(ExitCode::SUCCESS)
}

/// One line of validation figures: PoseReg's and the full pipeline's ADD(-S) < 0.1 d, the
/// non-symmetric ADD < 0.1 d and median rotation error, and the ADD-S AUC.
pub fn val_line(v: &bico_estimator::train::ValMetrics) -> String {
    let acc = |a: &bico_estimator::train::validate::Accuracy| {
        format!(
            "ADD(-S)<0.1d {:.1}%, non-sym ADD<0.1d {:.1}%, rot med {:.1} deg (sym {:.1}), ADD-S AUC {:.1}",
            100.0 * a.add_s_lt_01d,
            100.0 * a.nonsym_add_lt_01d,
            a.nonsym_rot_med_deg,
            a.sym_rot_med_deg,
            a.adds_auc
        )
    };
    let mut s = format!("val PoseReg {}", acc(&v.pose_reg));
    if let Some(f) = &v.full {
        s.push_str(&format!("; full {}", acc(f)));
    }
    s
}

/// A progress reporter for [`train`]: a step bar with the running loss, and one line per epoch
/// with the validation figures. The bar stays hidden until training starts.
pub fn train_progress(bar: &ProgressBar) -> impl Fn(TrainEvent) + '_ {
    move |e: TrainEvent| match e {
        TrainEvent::Start {
            start_epoch,
            epochs,
            steps_per_epoch,
            train_instances,
            val_instances,
        } => {
            let total = (epochs.saturating_sub(start_epoch) * steps_per_epoch) as u64;
            bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            bar.set_length(total);
            bar.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:30}] {pos}/{len} steps, eta {eta} {msg}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            bar.println(format!(
            "training on {train_instances} instances, validating on {val_instances}; epochs {start_epoch}..{epochs}, {steps_per_epoch} steps each"
        ));
        }
        TrainEvent::Step {
            epoch, terms, lr, ..
        } => {
            bar.inc(1);
            bar.set_message(format!(
                "epoch {epoch} loss {:.4} (pose {:.4}) lr {lr:.1e}",
                terms.total, terms.pose
            ));
        }
        TrainEvent::Validation { val } => {
            bar.println(format!("step {}: {}", val.step, val_line(&val)));
        }
        TrainEvent::EpochEnd {
            epoch,
            instances,
            skipped,
            val,
            best,
        } => {
            let v = match val {
                Some(v) => val_line(&v),
                None => "no validation".into(),
            };
            bar.println(format!(
                "epoch {epoch}: {instances} instances ({skipped} skipped, no depth); {v}{}",
                if best { " *best*" } else { "" }
            ));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, Command};
    use clap::Parser;

    fn args(extra: &[&str]) -> anyhow::Result<TrainConfig> {
        let mut v = vec!["bico", "train", "--data", "ds", "--out", "run"];
        v.extend_from_slice(extra);
        let cli = Cli::try_parse_from(v)?;
        match cli.command {
            Command::Train(a) => config(&a),
            _ => anyhow::bail!("not train"),
        }
    }

    #[test]
    fn flags_become_the_library_config() {
        let c = args(&[]).unwrap();
        assert_eq!(c.net, NetSize::Small);
        assert_eq!(c.crop, Some(96));
        assert_eq!(c.val, ValSource::Fraction(0.1));
        assert_eq!((c.epochs, c.batch, c.accum), (50, 8, 1));
        let c = args(&[
            "--config",
            "paper",
            "--epochs",
            "3",
            "--batch",
            "1",
            "--accum",
            "8",
            "--seed",
            "4",
            "--val-split",
            "val",
            "--objects",
            "1,5",
            "--crop",
            "paper",
            "--no-augment",
        ])
        .unwrap();
        assert_eq!(c.net, NetSize::Paper);
        assert_eq!((c.epochs, c.batch, c.accum, c.seed), (3, 1, 8, 4));
        assert_eq!(c.val, ValSource::Split("val".into()));
        assert_eq!(c.objects, Some(vec![1, 5]));
        assert_eq!(c.crop, None);
        assert!(!c.augment);
        assert_eq!(
            args(&["--val-fraction", "0.25"]).unwrap().val,
            ValSource::Fraction(0.25)
        );
    }

    #[test]
    fn bad_flags_are_refused() {
        assert!(args(&["--crop", "60"]).is_err());
        assert!(args(&["--crop", "big"]).is_err());
        assert!(args(&["--config", "huge"]).is_err());
        assert!(args(&["--val-split", "val", "--val-fraction", "0.2"]).is_err());
    }

    #[test]
    fn a_network_configuration_file_is_a_custom_size() {
        let dir = tempfile::tempdir().unwrap();
        let mut net = bico_estimator::net::BicoNetConfig::small(3);
        net.n_points = 128;
        net.class_agnostic = true;
        let good = dir.path().join("net.json");
        std::fs::write(&good, serde_json::to_string(&net).unwrap()).unwrap();
        let c = args(&["--config", good.to_str().unwrap()]).unwrap();
        assert_eq!(c.net, NetSize::Custom(Box::new(net.clone())));
        // n_classes comes from the run's objects, the crop from --crop.
        let built = c.net_config(5);
        assert_eq!((built.n_classes, built.n_points, built.crop), (5, 128, 96));

        let broken = dir.path().join("broken.json");
        std::fs::write(&broken, "{\"n_points\": 12").unwrap();
        let e = format!(
            "{:#}",
            args(&["--config", broken.to_str().unwrap()]).unwrap_err()
        );
        assert!(e.contains("broken.json"), "{e}");
        net.crop = 30;
        let bad = dir.path().join("bad.json");
        std::fs::write(&bad, serde_json::to_string(&net).unwrap()).unwrap();
        let e = format!(
            "{:#}",
            args(&["--config", bad.to_str().unwrap()]).unwrap_err()
        );
        assert!(e.contains("bad.json") && e.contains("multiple of 8"), "{e}");
    }
}
