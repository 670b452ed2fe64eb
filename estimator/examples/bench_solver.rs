//! Prints the solver benchmark table (`bico bench solver` without the CLI):
//! `cargo run --release -p bico-estimator --example bench_solver [reps] [seed]`.

fn main() {
    let mut args = std::env::args().skip(1);
    let reps = args.next().and_then(|a| a.parse().ok()).unwrap_or(15);
    let seed = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    println!(
        "{}",
        bico_estimator::solver::bench::bench_solver(reps, seed)
    );
}
