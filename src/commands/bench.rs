//! `bico bench ...`: speed figures of the hot paths, printed (never asserted).

use std::process::ExitCode;

/// `bico bench solver`.
pub fn solver(reps: usize, seed: u64) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(reps > 0, "--reps must be at least 1");
    let report = bico_estimator::bench::bench_solver(reps, seed);
    println!("{report}");
    Ok(ExitCode::SUCCESS)
}
