//! One thin function per subcommand: parse arguments into library calls, report, return the
//! exit status.

mod bench;
mod dataset;
mod estimate;
mod generate;
mod overfit;
mod score_bop19;
mod study;
pub(crate) mod train;

use std::process::ExitCode;

use crate::cli::{BenchWhat, Command};

/// Runs a parsed command.
pub fn run(cmd: Command) -> anyhow::Result<ExitCode> {
    match cmd {
        Command::Inspect { dir, json } => dataset::inspect(&dir, json),
        Command::Validate { dir, quick } => dataset::validate(&dir, quick),
        Command::Score {
            dataset,
            results,
            split,
            protocol,
            visib_gt_min,
            symmetric,
            json,
            dump_renders,
            ignore_unscorable,
        } => match protocol.as_str() {
            "bop19" => score_bop19::score(
                &dataset,
                &results,
                &split,
                &score_bop19::Bop19Options {
                    visib_gt_min,
                    dump_renders: dump_renders.as_deref(),
                },
                json.as_deref(),
            ),
            _ => dataset::score(
                &dataset,
                &results,
                &split,
                symmetric.as_deref(),
                json.as_deref(),
                ignore_unscorable,
            ),
        },
        Command::Study {
            recipe,
            out,
            report_only,
            compare,
            export_bop,
            real_data,
        } => study::run(
            recipe.as_deref(),
            out.as_deref(),
            report_only.as_deref(),
            compare.as_deref(),
            export_bop.as_deref(),
            real_data.as_deref(),
        ),
        Command::Generate {
            recipe,
            out,
            frames,
            seed,
            shard,
            backend,
            jobs,
            preview,
        } => generate::generate(&generate::GenerateArgs {
            recipe,
            out,
            frames,
            seed,
            shard,
            backend,
            jobs,
            preview,
        }),
        Command::Train(args) => train::run(&args),
        Command::Estimate {
            model,
            data,
            split,
            out,
            variants,
            z,
            seed,
        } => estimate::estimate(
            &estimate::EstimateArgs {
                model: model.as_deref(),
                data: &data,
                split: &split,
                variants: &variants,
                z,
                seed,
            },
            &out,
        ),
        Command::Evaluate {
            model,
            data,
            split,
            variants,
            z,
            seed,
            json,
        } => estimate::evaluate(
            &estimate::EstimateArgs {
                model: model.as_deref(),
                data: &data,
                split: &split,
                variants: &variants,
                z,
                seed,
            },
            json.as_deref(),
        ),
        Command::Bench { what } => match what {
            BenchWhat::Render {
                models,
                frames,
                jobs,
                backends,
            } => bench::render(models.as_deref(), frames, jobs, &backends),
            BenchWhat::Solver { reps, seed } => bench::solver(reps, seed),
            BenchWhat::Score { estimates, seed } => bench::score(estimates, seed),
            BenchWhat::StudyScore { study, real_data } => {
                bench::study_score(&study, real_data.as_deref())
            }
            BenchWhat::Overfit {
                object,
                frames,
                epochs,
                batch,
                lr,
                goal_m,
                work,
                seed,
            } => overfit::run(&overfit::OverfitArgs {
                object,
                frames,
                epochs,
                batch,
                lr,
                goal_m,
                work,
                seed,
            }),
            BenchWhat::Infer { config, reps, seed } => bench::infer(&config, reps, seed),
            BenchWhat::Train {
                config,
                batch,
                steps,
                seed,
            } => bench::train(&config, batch, steps, seed),
            BenchWhat::TrainLoop {
                recipe,
                frames,
                epochs,
            } => bench::train_loop(&recipe, frames, epochs),
        },
    }
}
