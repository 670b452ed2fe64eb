//! `bico study`: run a robustness study, regenerate its report, or compare two studies.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use crate::cli::StudyArgs;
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

/// The mode of one `bico study` call, read from its flags (clap has already refused any mix of
/// two modes and any missing flag of the chosen one).
#[derive(Debug, PartialEq, Eq)]
pub enum StudyMode<'a> {
    /// `--recipe FILE --out DIR`: run (or resume) the study.
    Run {
        recipe: &'a Path,
        out: &'a Path,
        real_data: Option<&'a Path>,
    },
    /// `--recipe FILE --out DIR --export-bop DIR`: the generate stages, then the BOP export.
    Export {
        recipe: &'a Path,
        out: &'a Path,
        export: &'a Path,
        real_data: Option<&'a Path>,
    },
    /// `--report-only DIR`.
    ReportOnly { dir: &'a Path },
    /// `--compare A B [--out DIR]`.
    Compare {
        a: &'a Path,
        b: &'a Path,
        out: Option<&'a Path>,
    },
}

impl StudyArgs {
    /// Which of the four modes these flags ask for.
    pub fn mode(&self) -> anyhow::Result<StudyMode<'_>> {
        if let Some(v) = &self.compare {
            let [a, b] = v.as_slice() else {
                anyhow::bail!("--compare takes two studies");
            };
            return Ok(StudyMode::Compare {
                a,
                b,
                out: self.out.as_deref(),
            });
        }
        if let Some(dir) = &self.report_only {
            return Ok(StudyMode::ReportOnly { dir });
        }
        let (Some(recipe), Some(out)) = (self.recipe.as_deref(), self.out.as_deref()) else {
            anyhow::bail!("bico study needs --recipe and --out (or --report-only / --compare)");
        };
        let real_data = self.real_data.as_deref();
        Ok(match self.export_bop.as_deref() {
            Some(export) => StudyMode::Export {
                recipe,
                out,
                export,
                real_data,
            },
            None => StudyMode::Run {
                recipe,
                out,
                real_data,
            },
        })
    }
}

/// Runs `bico study` in the mode its flags name.
pub fn run(args: &StudyArgs) -> anyhow::Result<ExitCode> {
    match args.mode()? {
        StudyMode::Compare { a, b, out } => {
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
        }
        StudyMode::ReportOnly { dir } => {
            let r = StudyResults::load(&results_path(dir))?;
            let report = dir.join("report");
            markdown::write_report(&r, &report)
                .with_context(|| format!("writing the report in {}", report.display()))?;
            println!("{}", report.join("report.md").display());
        }
        StudyMode::Export {
            recipe,
            out,
            export,
            real_data,
        } => {
            let ids = crate::study::run::export_study(recipe, out, export, real_data)?;
            eprintln!("exported {} study splits as BOP datasets", ids.len());
            println!("{}", export.join("README.md").display());
        }
        StudyMode::Run {
            recipe,
            out,
            real_data,
        } => {
            crate::study::run::run_study(recipe, out, real_data)?;
            println!("{}", out.join("report").join("report.md").display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, Command};
    use clap::Parser;

    fn with_mode(args: &[&str], check: impl FnOnce(StudyMode<'_>)) {
        let mut v = vec!["bico", "study"];
        v.extend_from_slice(args);
        let Command::Study(a) = Cli::try_parse_from(v).unwrap().command else {
            panic!("not study")
        };
        check(a.mode().unwrap());
    }

    #[test]
    fn the_flags_name_one_mode() {
        let p = Path::new;
        with_mode(&["--recipe", "r", "--out", "o"], |m| {
            assert_eq!(
                m,
                StudyMode::Run {
                    recipe: p("r"),
                    out: p("o"),
                    real_data: None
                }
            )
        });
        with_mode(
            &[
                "--recipe",
                "r",
                "--out",
                "o",
                "--export-bop",
                "x",
                "--real-data",
                "d",
            ],
            |m| {
                assert_eq!(
                    m,
                    StudyMode::Export {
                        recipe: p("r"),
                        out: p("o"),
                        export: p("x"),
                        real_data: Some(p("d"))
                    }
                )
            },
        );
        with_mode(&["--report-only", "s"], |m| {
            assert_eq!(m, StudyMode::ReportOnly { dir: p("s") })
        });
        with_mode(&["--compare", "a", "b"], |m| {
            assert_eq!(
                m,
                StudyMode::Compare {
                    a: p("a"),
                    b: p("b"),
                    out: None
                }
            )
        });
    }
}
