//! bico-estimator: BOP datasets in, poses out.
//!
//! The pose geometry (k-NN, normals, farthest-point sampling), the point-pair solver with its
//! candidate filtering and ensemble, and classical baselines (Kabsch, RANSAC, ICP). It depends
//! on `bico-dataset` only, never on the generator.

pub use bico_dataset as dataset;

pub mod loss;
pub mod net;
pub mod train_step;
