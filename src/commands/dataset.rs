//! `bico inspect`, `bico validate`, `bico score`: BOP datasets and results files.

use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use bico_dataset::bop::{self, Dataset};
use bico_dataset::eval;

/// `bico inspect DIR`.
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

/// `bico validate DIR`: exit 1 when any problem is an error.
pub fn validate(dir: &Path) -> anyhow::Result<ExitCode> {
    let problems = bop::validate::validate(dir);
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
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `bico score`.
pub fn score(
    dataset: &Path,
    results: &Path,
    split: &str,
    symmetric: Option<&[u32]>,
    json: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    let ds = Dataset::open(dataset).with_context(|| format!("opening {}", dataset.display()))?;
    let ests = bop::read_results(results)?;
    let report = eval::score_bop(&ds, split, &ests, symmetric)?;
    print!("{report}");
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&report)?;
        bico_dataset::io::write_atomic(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}
