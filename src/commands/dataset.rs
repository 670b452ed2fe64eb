//! `bico inspect`, `bico validate`, `bico score`: BOP datasets and results files.

use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use bico_dataset::bop::{self, Dataset};
use bico_dataset::eval;

/// `bico inspect --data DIR`.
pub fn inspect(dir: &Path, json: bool) -> anyhow::Result<ExitCode> {
    let ds = Dataset::open(dir).with_context(|| format!("opening {}", dir.display()))?;
    let summary = bop::inspect::summarize(&ds)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{summary}");
    }
    Ok(ExitCode::SUCCESS)
}

/// `bico validate --data DIR [--quick]`: exit 1 when any problem is an error. `quick` reads image
/// headers only and does not load the models.
pub fn validate(dir: &Path, quick: bool) -> anyhow::Result<ExitCode> {
    let opts = bop::validate::ValidateOptions {
        decode_masks: !quick,
        decode_all: !quick,
        results_csv: None,
    };
    let problems = bop::validate::validate_with(dir, &opts);
    let mut errors = 0usize;
    let mut warnings = 0usize;
    for p in &problems {
        match p.severity {
            bop::validate::Severity::Error => errors += 1,
            bop::validate::Severity::Warning => warnings += 1,
        }
        println!("{p}");
    }
    println!("{}: {errors} errors, {warnings} warnings", dir.display());
    Ok(if errors > 0 {
        ExitCode::from(super::EXIT_INVALID)
    } else {
        ExitCode::SUCCESS
    })
}

/// At most this many unscorable estimates are named one by one in a message.
const LIST_MAX: usize = 20;

/// `bico score` (ycbv protocol). The results are read first, so a malformed or empty file is
/// refused before any model is loaded; estimates that cannot be scored (no ground truth for
/// their image or object) are an error unless `ignore_unscorable`, and either way each is named.
pub fn score(
    dataset: &Path,
    results: &Path,
    split: &str,
    symmetric: Option<&[u32]>,
    json: Option<&Path>,
    ignore_unscorable: bool,
) -> anyhow::Result<ExitCode> {
    let rows = bop::read_results_lines(results)?;
    if rows.is_empty() {
        anyhow::bail!(
            "{}: no estimates (only the header): nothing to score; every GT instance would \
             count as a failure",
            results.display()
        );
    }
    let (lines, ests): (Vec<u64>, Vec<bop::Estimate>) = rows.into_iter().unzip();
    let ds = Dataset::open(dataset).with_context(|| format!("opening {}", dataset.display()))?;
    let mut report = eval::score_bop(&ds, split, &ests, symmetric)?;
    for u in &mut report.unscored {
        u.line = lines.get(u.index).copied();
    }
    let (bad, ignored): (Vec<&eval::Unscored>, Vec<&eval::Unscored>) = report
        .unscored
        .iter()
        .partition(|u| u.reason.is_unscorable());
    if !bad.is_empty() {
        let mut msg = format!(
            "{}: {} of {} estimates cannot be scored against split `{split}` of {}:",
            results.display(),
            bad.len(),
            ests.len(),
            dataset.display()
        );
        for u in bad.iter().take(LIST_MAX) {
            msg.push_str(&format!(
                "\n  line {}: scene_id {} im_id {} obj_id {}: {}",
                u.line.unwrap_or(0),
                u.scene_id,
                u.im_id,
                u.obj_id,
                u.reason.describe()
            ));
        }
        if bad.len() > LIST_MAX {
            msg.push_str(&format!("\n  ... and {} more", bad.len() - LIST_MAX));
        }
        if !ignore_unscorable {
            anyhow::bail!(
                "{msg}\n(wrong --split or --data? --ignore-unscorable scores the others and \
                 lists these under `unscored` in --json)"
            );
        }
        eprintln!("warning: {msg}\n(--ignore-unscorable: scored without them)");
    }
    print!("{report}");
    if !ignored.is_empty() {
        println!(
            "note: {} estimates not used: more estimates than GT instances for their image and \
             object, and lower in the order (score, then pose row)",
            ignored.len()
        );
    }
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&report)?;
        bico_dataset::io::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}
