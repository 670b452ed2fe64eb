//! `bico study`: run a robustness study, regenerate its report, or compare two studies.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use crate::report::{compare, markdown};
use crate::study::results::StudyResults;

/// `results.json` inside a study folder, or the path itself when it is a file.
fn results_path(p: &Path) -> PathBuf {
    if p.is_dir() {
        p.join("results.json")
    } else {
        p.to_path_buf()
    }
}

/// Dispatches the forms of `bico study`.
pub fn run(
    recipe: Option<&Path>,
    out: Option<&Path>,
    report_only: Option<&Path>,
    compare_dirs: Option<&[PathBuf]>,
    export_bop: Option<&Path>,
    real_data: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    if let Some([a, b]) = compare_dirs {
        let ra = StudyResults::load(&results_path(a))?;
        let rb = StudyResults::load(&results_path(b))?;
        let c = compare::compare(&ra, &rb);
        let md = match out {
            Some(dir) => {
                let md = compare::write_comparison(&c, dir)?;
                eprintln!("wrote {0}/compare.md and {0}/compare.json", dir.display());
                md
            }
            None => compare::render_comparison(&c),
        };
        print!("{md}");
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(dir) = report_only {
        let r = StudyResults::load(&results_path(dir))?;
        let report = dir.join("report");
        markdown::write_report(&r, &report)
            .with_context(|| format!("writing the report in {}", report.display()))?;
        println!("{}", report.join("report.md").display());
        return Ok(ExitCode::SUCCESS);
    }
    let (Some(recipe), Some(out)) = (recipe, out) else {
        anyhow::bail!("bico study needs --recipe and --out (or --report-only / --compare)");
    };
    if let Some(dir) = export_bop {
        let ids = crate::study::run::export_study(recipe, out, dir, real_data)?;
        eprintln!("exported {} study splits as BOP datasets", ids.len());
        println!("{}", dir.join("README.md").display());
        return Ok(ExitCode::SUCCESS);
    }
    crate::study::run::run_study(recipe, out, real_data)?;
    println!("{}", out.join("report").join("report.md").display());
    Ok(ExitCode::SUCCESS)
}
