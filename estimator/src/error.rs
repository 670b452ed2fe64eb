//! The typed errors of the estimator's geometry, solver and baselines.
//!
//! Every public function that sees user data returns [`SolverError`] instead of panicking or
//! producing a NaN pose. Each variant names the input (`what`) and, where it applies, the index.

use bico_dataset::pose::PoseError;

/// Errors of the geometry, the point-pair solver and the baselines.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SolverError {
    /// Fewer points than the method needs.
    #[error("{what}: {got} points given, at least {need} needed")]
    TooFewPoints {
        /// Which input.
        what: &'static str,
        /// How many were given.
        got: usize,
        /// How many are needed.
        need: usize,
    },
    /// Two inputs that must have the same length do not.
    #[error("{what}: lengths differ ({left} vs {right})")]
    LengthMismatch {
        /// Which pair of inputs.
        what: &'static str,
        /// Length of the first.
        left: usize,
        /// Length of the second.
        right: usize,
    },
    /// A coordinate, normal or weight is NaN or infinite.
    #[error("{what}[{index}] is not finite")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Index of the offending element.
        index: usize,
    },
    /// A normal has (near-)zero length and cannot be normalised.
    #[error("{what}[{index}] is a zero normal")]
    ZeroNormal {
        /// Which input.
        what: &'static str,
        /// Index of the offending element.
        index: usize,
    },
    /// The configuration is unusable (e.g. keep fraction outside (0, 1], Z = 0).
    #[error("bad configuration: {what}")]
    BadConfig {
        /// What is wrong.
        what: &'static str,
    },
    /// The points do not determine a pose: all coincident, collinear, or a singular system.
    #[error("{what}: degenerate configuration ({why})")]
    Degenerate {
        /// Which input or stage.
        what: &'static str,
        /// Why.
        why: &'static str,
    },
    /// No candidate pose survived (e.g. every pair was dropped as degenerate).
    #[error("{what}: no candidate pose")]
    NoCandidates {
        /// Which stage.
        what: &'static str,
    },
    /// The k-d tree could not be built.
    #[error("k-d tree over {what}: {why}")]
    Tree {
        /// Which point set.
        what: &'static str,
        /// The library's message.
        why: String,
    },
    /// Rotation averaging or projection failed.
    #[error("pose averaging: {0}")]
    Pose(#[from] PoseError),
}
