//! bico-estimator: BOP datasets in, poses out.
//!
//! The pose geometry ([`geometry`]: k-NN, normals, farthest-point sampling), the point-pair
//! solver with its candidate filtering and ensemble ([`solver`]), and classical baselines
//! ([`baseline`]: Kabsch, RANSAC, ICP), plus the solver benchmark ([`bench`]). Units are metres
//! and radians; poses map model to camera (`x_cam = R x_model + t`). It depends on
//! `bico-dataset` only, never on the generator, and it never panics on user data: bad input
//! gives a typed [`SolverError`], never a NaN pose.

#![warn(missing_docs)]

pub use bico_dataset as dataset;

pub mod baseline;
pub mod bench;
pub mod error;
pub mod geometry;
pub mod infer;
pub mod loss;
pub mod net;
pub mod run;
pub mod sample;
pub mod solver;
pub mod train;
pub mod train_step;

pub use error::SolverError;
pub use solver::{solve_correspondences, OrientedPoint, SolveResult, SolverConfig};
