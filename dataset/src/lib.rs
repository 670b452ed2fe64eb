//! bico-dataset: the shared language of bico.
//!
//! Poses ([`pose`]), cameras ([`camera`]), meshes ([`mesh`]), object models ([`model`]), the BOP
//! format ([`bop`]) and pose-error metrics ([`metrics`]). Units are metres and radians
//! everywhere; millimetres exist only inside [`bop`], where files are read and written.
//! Poses map model to camera, `x_cam = R x_model + t`, with OpenCV camera axes.
//!
//! This crate depends on no other crate of bico.

#![warn(missing_docs)]

pub mod bop;
pub mod camera;
pub mod eval;
pub mod io;
pub mod mesh;
pub mod metrics;
pub mod model;
pub mod pose;

pub use camera::{DepthMap, Intrinsics};
pub use mesh::Mesh;
pub use model::{ObjectModel, Symmetries};
pub use pose::{Pose, Pose32};
