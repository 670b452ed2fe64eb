//! The robustness study (`bico study`): the recipe ([`recipe`]), the stages that generate,
//! train, evaluate and score, the result record ([`results`]), its statistics ([`stats`]) and
//! the breakdown points ([`breakdown`]).
//! It composes the library crates. Plots and the report are `crate::report`; the one drawing
//! the study does itself is the overlay pictures of the score stage (`score::write_overlays`).

pub mod breakdown;
pub mod degrade;
pub mod estimate;
pub mod external;
pub mod generate;
pub mod masks;
pub mod recipe;
pub mod results;
pub mod run;
pub mod score;
pub mod stats;
