//! The robustness study (`bico study`): the recipe ([`recipe`]), the stages that generate,
//! train, evaluate and score, the result record ([`results`]) and its statistics ([`stats`]).
//! It composes the library crates; it never draws (that is `crate::report`).

pub mod estimate;
pub mod generate;
pub mod recipe;
pub mod results;
pub mod run;
pub mod score;
pub mod stats;
