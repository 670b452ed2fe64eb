//! bico-generator: scenes in, rendered BOP datasets out.
//!
//! Thin for now: the renderer, composer and sensor models arrive with the generator issues.
//! It depends on `bico-dataset` only, never on the estimator.

pub use bico_dataset as dataset;
