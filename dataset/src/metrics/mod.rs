//! Pose-error metrics: ADD, ADD-S, ADD(-S), the YCB-Video AUC, accuracy rates, RE/TE, MSSD, MSPD,
//! and bootstrap confidence intervals for comparing them.
//!
//! Everything is in **metres** and **radians** (a name ending in `_deg` says degrees, `_px`
//! pixels). Poses map model to camera (`x_cam = R x + t`); errors are computed in f64 and follow
//! the published conventions to the digit where one exists (the YCB-Video toolbox for the AUC and
//! ADD-S direction, the BOP toolkit for RE, MSSD, MSPD and the symmetry set). Where the reference
//! implementations disagree, the choice is stated on the function.
//!
//! Missing estimates: a ground-truth instance with no estimate is passed to the summary functions
//! ([`auc_ycb`], [`fraction_below`], …) as `f64::INFINITY`. Every summary treats a non-finite (or
//! negative) error as a failure **and keeps it in n**.
//!
//! This module must never read or write dataset files (only [`read_xyz`], the YCB-Video point-set
//! reader that BOP lacks), never draw an unseeded random number, and never panic on user data.

mod auc;
mod bootstrap;
mod distance;
mod nn;
mod symmetric;
mod xyz;

pub use auc::{
    add_below_fraction_of_diameter, adds_below_2cm, auc_exact, auc_ycb, auc_ycb_pvn3d,
    fraction_below, ADDS_2CM_THRESHOLD_M, YCB_AUC_MAX_M,
};
pub use bootstrap::{bootstrap_ci, paired_bootstrap_diff, PairedBootstrap};
pub use distance::{
    ad_bop, add, add_or_adds, adds, adds_brute_force, is_symmetric_in, max_distance, AddsDirection,
    AddsIndex, LMO_SYMMETRIC_OBJ_IDS, LM_SYMMETRIC_OBJ_IDS, ORTHONORMALITY_TOLERANCE,
    YCBV_BOP_SYMMETRIC_OBJ_IDS, YCBV_POSECNN_SYMMETRIC_OBJ_IDS,
};
pub use symmetric::{
    bop_mspd_scale, mspd, mspd_f64, mspd_scored, mspd_with_symmetries, mssd, mssd_f64,
    mssd_with_symmetries, re_te, rotation_error_deg, symmetry_set, translation_error,
    SymmetricErrorOptions, SymmetrySet,
};
pub use xyz::{read_xyz, read_xyz_f64, MM_TO_M};

/// The median of `values` (the mean of the two middle ones for an even count); NaN for none.
/// NaNs sort last (`f64::total_cmp`).
///
/// ```
/// use bico_dataset::metrics::median;
/// assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
/// assert_eq!(median(&[4.0, 1.0]), 2.5);
/// assert!(median(&[]).is_nan());
/// ```
pub fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

use std::path::PathBuf;

/// Errors of the metrics module.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A line of a point file is not three finite numbers.
    #[error("{path}, line {line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A point set is empty where at least one point is needed.
    #[error("the point set `{what}` is empty")]
    EmptyPoints {
        /// Which argument.
        what: &'static str,
    },
    /// A point has a NaN or infinite coordinate.
    #[error("point {index} of `{what}` has a non-finite coordinate")]
    NonFinitePoint {
        /// Which argument.
        what: &'static str,
        /// Index of the point.
        index: usize,
    },
    /// Two slices that must pair up have different lengths.
    #[error("`{a}` has {len_a} entries but `{b}` has {len_b}")]
    LengthMismatch {
        /// First argument.
        a: &'static str,
        /// Its length.
        len_a: usize,
        /// Second argument.
        b: &'static str,
        /// Its length.
        len_b: usize,
    },
    /// A sample to resample is empty, or zero resamples were asked for.
    #[error("bootstrap needs a non-empty sample and at least one resample ({what})")]
    EmptySample {
        /// What was empty.
        what: &'static str,
    },
    /// The k-d tree could not be built.
    #[error("k-d tree construction failed: {0}")]
    Tree(String),
}
