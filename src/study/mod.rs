//! The robustness study (`bico study`): the recipe ([`recipe`]), the stages that generate,
//! train, evaluate and score, the result record ([`results`]) and its statistics ([`stats`]).
//! It composes the library crates; it never draws (that is `crate::report`).
//!
//! Pending wiring: `run.rs` (stage orchestration, resumability, results collection),
//! `generate.rs` (generator::job/recipe) and `estimate.rs` (estimator::train/infer/run) are
//! written and were built and run end to end against the genjob/compose/infer/train branches
//! merged locally; they are not compiled here until those modules are in main. To enable:
//! add `pub mod estimate; pub mod generate; pub mod run;` below, call
//! `crate::study::run::run_study(recipe, out)` in `commands::study::run`, drop the
//! `#[allow(dead_code)]` on the modules in main.rs, and remove the `#[ignore]` of tests/study.rs.

pub mod recipe;
pub mod results;
pub mod score;
pub mod stats;
