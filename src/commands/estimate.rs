//! `bico estimate` and `bico evaluate`: run the estimator over a split, write BOP19 CSVs, and
//! score them as `bico score` does.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use bico_dataset::bop::{self, Dataset};
use bico_dataset::eval;
use bico_estimator::infer::{estimate_split, InferOptions, SplitEstimates, Variant};
use bico_estimator::run::load_run;

use crate::cli::EstimatorArgs;

fn run_estimates(a: &EstimatorArgs) -> anyhow::Result<(Dataset, SplitEstimates)> {
    let ds = Dataset::open(&a.data).with_context(|| format!("opening {}", a.data.display()))?;
    let variants: Vec<Variant> = if a.variants.is_empty() {
        vec![Variant::default()]
    } else {
        a.variants.to_vec()
    };
    let opts = InferOptions {
        z: a.z,
        seed: a.seed,
        ..InferOptions::default()
    };
    let needs_net = variants.iter().any(|v| v.method.needs_net());
    let run = match (a.model.as_deref(), needs_net) {
        (Some(dir), true) => Some(
            load_run(dir, &opts.device)
                .with_context(|| format!("loading run {}", dir.display()))?,
        ),
        (None, true) => {
            anyhow::bail!("variants other than `icp` need a trained model: pass --model RUN")
        }
        _ => None,
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} instances ({eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let res = estimate_split(
        &ds,
        &a.split,
        run.as_ref().map(|(m, n)| (m, n)),
        &variants,
        &opts,
        &mut |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        },
    )?;
    bar.finish_and_clear();
    Ok((ds, res))
}

fn print_failures(res: &SplitEstimates) {
    println!(
        "{} instances ({} without valid depth; {} of objects the run does not know, not estimated)",
        res.instances, res.no_valid_depth, res.unknown_object
    );
    for v in &res.variants {
        println!(
            "{}: {} estimates, {} failed",
            v.variant,
            v.estimates.len(),
            v.failures
        );
        for (msg, n) in &v.solver_errors {
            println!("    {n} × {msg}");
        }
    }
}

/// The CSV path of `variant`: `out` (the `--csv` flag) itself for a single variant, else `out`'s stem with
/// `_<variant>` appended (`results.csv` → `results_full.csv`).
pub fn csv_path(out: &Path, variant: &Variant, several: bool) -> PathBuf {
    if !several {
        return out.to_path_buf();
    }
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "results".into());
    let ext = out
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_else(|| "csv".into());
    out.with_file_name(format!("{stem}_{}.{ext}", variant.file_stem()))
}

/// `bico estimate`.
pub fn estimate(a: &EstimatorArgs, out: &Path) -> anyhow::Result<ExitCode> {
    let (_, res) = run_estimates(a)?;
    let several = res.variants.len() > 1;
    for v in &res.variants {
        let path = csv_path(out, &v.variant, several);
        bop::write_results(&path, &v.estimates)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {} ({} estimates)", path.display(), v.estimates.len());
    }
    print_failures(&res);
    Ok(ExitCode::SUCCESS)
}

/// `bico evaluate`: estimate, then score every variant per object and per visibility bin.
pub fn evaluate(a: &EstimatorArgs, json: Option<&Path>) -> anyhow::Result<ExitCode> {
    let (ds, res) = run_estimates(a)?;
    let mut all = serde_json::Map::new();
    for v in &res.variants {
        let report = eval::score_bop(&ds, &a.split, &v.estimates, None)?;
        println!("== variant {} ==", v.variant);
        print!("{report}");
        if !report.per_visib_bin.is_empty() {
            println!("per visible fraction:");
            for (lo, hi, s) in &report.per_visib_bin {
                println!(
                    "  [{lo:.1}, {hi:.1}) n {:>5}  ADD-S AUC {:>6.2}  ADD(-S) AUC {:>6.2}  <2cm {:>6.2} %",
                    s.n, s.adds_auc, s.ad_auc, s.adds_lt_2cm
                );
            }
        }
        println!(
            "failed instances: {} of {}",
            v.failures + res.unknown_object,
            res.instances + res.unknown_object
        );
        all.insert(v.variant.to_string(), serde_json::to_value(&report)?);
    }
    print_failures(&res);
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&serde_json::Value::Object(all))?;
        bico_dataset::io::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_csv_per_variant_when_several() {
        let v: Variant = "bcm-s:parity".parse().unwrap();
        assert_eq!(
            csv_path(Path::new("out/results.csv"), &v, true),
            PathBuf::from("out/results_bcm-s_parity.csv")
        );
        assert_eq!(
            csv_path(Path::new("out/results.csv"), &v, false),
            PathBuf::from("out/results.csv")
        );
    }
}
