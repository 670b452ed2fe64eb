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

/// The folder of real BOP datasets that `BICO_REAL_DATA` names (the real-data tests and
/// benchmarks read it), or `None`, after printing the skip message, when it is unset.
pub fn real_data_dir() -> Option<std::path::PathBuf> {
    match std::env::var_os("BICO_REAL_DATA") {
        Some(p) => Some(std::path::PathBuf::from(p)),
        None => {
            eprintln!("skipped: set BICO_REAL_DATA to the shared data folder");
            None
        }
    }
}
