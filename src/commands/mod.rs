//! One thin function per subcommand: parse arguments into library calls, report, return the
//! exit status.

mod bench;
mod dataset;
mod estimate;
mod generate;
mod overfit;
pub(crate) mod score_bop19;
mod study;
pub(crate) mod train;

use std::process::ExitCode;

use crate::cli::{BenchWhat, Command, Protocol};

/// Exit status of `bico validate` when the dataset has at least one error.
pub const EXIT_INVALID: u8 = 1;

/// Exit status of any failed command (the error is printed on stderr); clap's own usage errors
/// exit with the same status.
pub const EXIT_ERROR: u8 = 2;

/// Runs a parsed command.
pub fn run(cmd: Command) -> anyhow::Result<ExitCode> {
    match cmd {
        Command::Inspect(a) => dataset::inspect(a.data.path(), a.json),
        Command::Validate(a) => dataset::validate(a.data.path(), a.quick),
        Command::Score(a) => match a.protocol {
            Protocol::Bop19 => score_bop19::score(
                &a.data,
                &a.results,
                &a.split,
                &score_bop19::Bop19Options {
                    visib_gt_min: a.visib_gt_min,
                    dump_renders: a.dump_renders.as_deref(),
                },
                a.json.as_deref(),
            ),
            Protocol::Ycbv => dataset::score(
                &a.data,
                &a.results,
                &a.split,
                a.symmetric.as_deref(),
                a.json.as_deref(),
                a.ignore_unscorable,
            ),
        },
        Command::Study(a) => study::run(&a),
        Command::Generate(a) => generate::generate(&a),
        Command::Train(a) => train::run(&a),
        Command::Estimate(a) => estimate::estimate(&a.run, &a.csv),
        Command::Evaluate(a) => estimate::evaluate(&a.run, a.json.as_deref()),
        Command::Bench { what } => match what {
            BenchWhat::Render {
                models,
                frames,
                jobs,
                backends,
            } => bench::render(models.as_deref(), frames, jobs, &backends),
            BenchWhat::Solver { reps, seed } => bench::solver(reps, seed),
            BenchWhat::Score {
                estimates,
                seed,
                rotation_digits,
            } => bench::score(estimates, seed, rotation_digits),
            BenchWhat::ScoreBop19 {
                estimates,
                models,
                seed,
                work,
            } => bench::score_bop19(estimates, models.as_deref(), seed, work.as_deref()),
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
            BenchWhat::Infer { config, reps, seed } => bench::infer(config, reps, seed),
            BenchWhat::Train {
                config,
                batch,
                steps,
                seed,
            } => bench::train(config, batch, steps, seed),
            BenchWhat::TrainLoop {
                recipe,
                frames,
                epochs,
            } => bench::train_loop(&recipe, frames, epochs),
        },
    }
}
