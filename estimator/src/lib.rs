//! bico-estimator: BiCo-Net (IJCAI 2022, "Regress Globally, Match Locally") on BOP datasets:
//! instances in, poses out.
//!
//! The modules follow the data path, each importing only those before it (no import cycle):
//!
//! 1. [`geometry`]: k-NN, normals, farthest-point sampling.
//! 2. [`sample`]: one instance of a BOP frame → crop, scene and model points, targets
//!    ([`sample::InstanceSample`]), and the host [`sample::Batch`] of several.
//! 3. [`solver`] and [`baseline`]: the point-pair pose solver with its candidate filtering and
//!    ensemble; Kabsch, RANSAC and ICP.
//! 4. [`net`]: the network (image, point and pose branches, BCM-S / BCM-M heads), its
//!    configuration and checkpoints.
//! 5. [`run`]: a trained run's folder (manifest, checkpoints, logs), read by inference and
//!    written by training.
//! 6. [`infer`]: a run (or none, for the baselines) applied to a split, per method variant.
//! 7. [`train`]: losses ([`train::loss`]), the optimiser step ([`train::step`]), the schedule,
//!    the symmetric-object rules, validation (which runs [`infer`]) and the trainer.
//!
//! The figures behind `bico bench solver | infer | train` are measured beside what they measure:
//! [`solver::bench`], [`infer::bench`], [`train::bench`].
//!
//! Units are metres and radians; poses map model to camera (`x_cam = R x_model + t`). It
//! depends on `bico-dataset` only, never on the generator, and it never panics on user data:
//! bad input gives a typed error, never a NaN pose.

#![warn(missing_docs)]
// Library code never unwraps: a failure is a typed error (tests may unwrap).
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub use bico_dataset as dataset;

pub mod baseline;
pub mod error;
pub mod geometry;
pub mod infer;
pub mod net;
pub mod run;
pub mod sample;
pub mod solver;
pub mod train;

pub use error::SolverError;
pub use solver::{solve_correspondences, OrientedPoint, SolveResult, SolverConfig};
