//! bico-dataset: the shared language of bico.
//!
//! Poses ([`pose`]), cameras ([`camera`]), meshes ([`mesh`]), object models ([`model`]), the BOP
//! format ([`bop`]) and pose-error metrics ([`metrics`]). Units are metres and radians
//! everywhere; millimetres exist only inside [`bop`], where files are read and written.
//! Poses map model to camera, `x_cam = R x_model + t`, with OpenCV camera axes.
//!
//! This crate depends on no other crate of bico.

#![warn(missing_docs)]
// Library code never unwraps: a failure is a typed error (tests may unwrap).
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod bop;
pub mod camera;
pub mod eval;
pub mod io;
pub mod mesh;
pub mod metrics;
pub mod model;
pub mod pose;
pub mod simd;

pub use camera::{DepthMap, Intrinsics};
pub use mesh::Mesh;
pub use model::{ObjectModel, Symmetries};
pub use pose::{Pose, Pose32};

/// The folder of real BOP datasets that `BICO_REAL_DATA` names (the real-data tests and
/// benchmarks read it), or `None`, after [`test_skip::skip`] (a message, or a panic where
/// `BICO_REQUIRE` lists `real-data`), when it is unset.
pub fn real_data_dir() -> Option<std::path::PathBuf> {
    match std::env::var_os("BICO_REAL_DATA").filter(|v| !v.is_empty()) {
        Some(p) => Some(std::path::PathBuf::from(p)),
        None => {
            test_skip::skip(
                test_skip::Need::RealData,
                "set BICO_REAL_DATA to the shared data folder",
            );
            None
        }
    }
}

/// Test skips that a CI run can forbid.
///
/// A test whose prerequisite is missing (the real frames of `BICO_REAL_DATA`, a wgpu adapter,
/// a feature of the CPU or kernel) calls [`skip`] and returns, so that `cargo test` works on
/// any machine. Where the variable `BICO_REQUIRE` lists the prerequisite's kind
/// (comma-separated: `real-data`, `wgpu`, `platform`, or `all`), the same call panics instead:
/// `.ci/run` lists the kinds it has provided, so a green CI run proves those tests ran.
pub mod test_skip {
    /// The variable that turns skips into failures.
    pub const REQUIRE_VAR: &str = "BICO_REQUIRE";

    /// What a skipping test lacks.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Need {
        /// The real BOP datasets of `BICO_REAL_DATA` (or a file in them).
        RealData,
        /// A wgpu adapter (a software Vulkan driver suffices).
        Wgpu,
        /// A CPU, kernel or driver feature a test cannot assume (AVX2, user namespaces, an
        /// optional adapter feature).
        Platform,
    }

    impl Need {
        /// The kind's name in `BICO_REQUIRE`.
        pub fn name(self) -> &'static str {
            match self {
                Need::RealData => "real-data",
                Need::Wgpu => "wgpu",
                Need::Platform => "platform",
            }
        }
    }

    /// Whether `BICO_REQUIRE` forbids skipping for lack of `need`.
    pub fn required(need: Need) -> bool {
        std::env::var(REQUIRE_VAR).is_ok_and(|v| {
            v.split(',')
                .map(str::trim)
                .any(|k| k == "all" || k == need.name())
        })
    }

    /// Reports a skipped test on stderr (`skipped: why`), or panics with `why` where
    /// [`required`] says the prerequisite must be there.
    #[track_caller]
    pub fn skip(need: Need, why: &str) {
        if required(need) {
            panic!(
                "{REQUIRE_VAR} lists `{}`, but this test would skip: {why}",
                need.name()
            );
        }
        eprintln!("skipped: {why}");
    }
}
