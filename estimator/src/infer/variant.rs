//! The ablation variants of the paper's Table 5 (and the baselines) as names the command line
//! accepts: `method[:mode]`, e.g. `full`, `bcm-s-pr`, `full:parity`.
//!
//! This module only names and parses variants; it never computes a pose.

use std::fmt;
use std::str::FromStr;

use crate::solver::AveragingMode;

/// Which candidate sets make the pose (docs/estimator.md §1a ablation), or which baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// `pose-reg`: the mean of the N PoseReg hypotheses T_PR only.
    PoseReg,
    /// `bcm-s`: the kept BCM-S point-pair candidates only.
    BcmS,
    /// `bcm-s-pr`: BCM-S candidates ensembled with T_PR.
    BcmSPr,
    /// `bcm-m`: the kept BCM-M point-pair candidates only.
    BcmM,
    /// `bcm-m-pr`: BCM-M candidates ensembled with T_PR.
    BcmMPr,
    /// `bcm`: both BCM branches, without T_PR.
    Bcm,
    /// `full` (default): T_PR ∪ T_BCM-S ∪ T_BCM-M, the paper's final pose.
    Full,
    /// `full+icp`: the `full` pose refined by point-to-plane ICP of the model points (with
    /// their normals) to the observed points, coarse to fine (the `icp` pair distance, then
    /// 2 cm), what a practitioner runs after a network (the
    /// paper's predecessors refine with ICP). The refinement samples its own points
    /// (`InferOptions::icp_sample`, 1,000 by default), not the network's N and M.
    FullIcp,
    /// `ransac`: least-squares RANSAC (Kabsch on 3-point sets) on the BCM-S and BCM-M
    /// correspondences together, instead of point pairs.
    Ransac,
    /// `ransac-s`: RANSAC on the BCM-S correspondences only.
    RansacS,
    /// `ransac-m`: RANSAC on the BCM-M correspondences only.
    RansacM,
    /// `icp`: no network: point-to-point ICP of the sampled model points to the observed
    /// points, started at the observed centroid with the identity rotation. It samples its
    /// own points (`InferOptions::icp_sample`), with or without a network run, so the
    /// baseline does not change with the network's N and M.
    Icp,
}

impl Method {
    /// Every method, in documentation order.
    pub const ALL: [Method; 12] = [
        Method::PoseReg,
        Method::BcmS,
        Method::BcmSPr,
        Method::BcmM,
        Method::BcmMPr,
        Method::Bcm,
        Method::Full,
        Method::FullIcp,
        Method::Ransac,
        Method::RansacS,
        Method::RansacM,
        Method::Icp,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Method::PoseReg => "pose-reg",
            Method::BcmS => "bcm-s",
            Method::BcmSPr => "bcm-s-pr",
            Method::BcmM => "bcm-m",
            Method::BcmMPr => "bcm-m-pr",
            Method::Bcm => "bcm",
            Method::Full => "full",
            Method::FullIcp => "full+icp",
            Method::Ransac => "ransac",
            Method::RansacS => "ransac-s",
            Method::RansacM => "ransac-m",
            Method::Icp => "icp",
        }
    }

    /// True when the method needs the network's outputs.
    pub fn needs_net(self) -> bool {
        self != Method::Icp
    }

    /// True when it runs on the instance's own geometry sample (`InferOptions::icp_sample`)
    /// beside the network's: `icp`, and the refinement step of `full+icp`.
    pub fn uses_own_geometry(self) -> bool {
        matches!(self, Method::Icp | Method::FullIcp)
    }

    /// True when it uses T_PR.
    pub fn uses_pr(self) -> bool {
        matches!(
            self,
            Method::PoseReg | Method::BcmSPr | Method::BcmMPr | Method::Full | Method::FullIcp
        )
    }

    /// True when it uses the BCM-S point-pair branch.
    pub fn uses_bcm_s(self) -> bool {
        matches!(
            self,
            Method::BcmS | Method::BcmSPr | Method::Bcm | Method::Full | Method::FullIcp
        )
    }

    /// True when it uses the BCM-M point-pair branch.
    pub fn uses_bcm_m(self) -> bool {
        matches!(
            self,
            Method::BcmM | Method::BcmMPr | Method::Bcm | Method::Full | Method::FullIcp
        )
    }
}

/// A method with the averaging mode of its ensemble (ignored by RANSAC and ICP).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Variant {
    /// Which candidate sets / baseline.
    pub method: Method,
    /// How the candidates are averaged (default [`AveragingMode::Robust`], the geometric
    /// median).
    pub mode: AveragingMode,
}

impl Default for Variant {
    fn default() -> Self {
        Self {
            method: Method::Full,
            mode: AveragingMode::default(),
        }
    }
}

impl Variant {
    /// A variant with the default averaging.
    pub fn new(method: Method) -> Self {
        Self {
            method,
            mode: AveragingMode::default(),
        }
    }

    /// A file-name-safe form: `full`, `full_parity`.
    pub fn file_stem(&self) -> String {
        self.to_string().replace(':', "_")
    }
}

/// The name of an averaging mode: `parity`, `proper`, `quaternion`, `robust`.
pub fn mode_name(m: AveragingMode) -> &'static str {
    match m {
        AveragingMode::Parity => "parity",
        AveragingMode::Proper => "proper",
        AveragingMode::ProperQuaternion => "quaternion",
        AveragingMode::Robust => "robust",
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.mode == AveragingMode::default() {
            f.write_str(self.method.name())
        } else {
            write!(f, "{}:{}", self.method.name(), mode_name(self.mode))
        }
    }
}

/// An unknown variant or averaging name (the message lists the valid ones).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown variant `{given}`: expected one of {} with an optional :parity, :proper, :quaternion or :robust (the default) averaging", Method::ALL.map(|m| m.name()).join(", "))]
pub struct VariantParseError {
    /// What was given.
    pub given: String,
}

impl FromStr for Variant {
    type Err = VariantParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || VariantParseError {
            given: s.to_string(),
        };
        let (m, mode) = match s.split_once(':') {
            Some((m, mode)) => (m, Some(mode)),
            None => (s, None),
        };
        let method = Method::ALL
            .into_iter()
            .find(|x| x.name() == m.trim().to_ascii_lowercase())
            .ok_or_else(err)?;
        let mode = match mode.map(|x| x.trim().to_ascii_lowercase()).as_deref() {
            None => AveragingMode::default(),
            Some("proper") => AveragingMode::Proper,
            Some("parity") => AveragingMode::Parity,
            Some("quaternion") => AveragingMode::ProperQuaternion,
            Some("robust") => AveragingMode::Robust,
            Some(_) => return Err(err()),
        };
        Ok(Variant { method, mode })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for m in Method::ALL {
            for mode in [
                AveragingMode::Parity,
                AveragingMode::Proper,
                AveragingMode::ProperQuaternion,
                AveragingMode::Robust,
            ] {
                let v = Variant { method: m, mode };
                assert_eq!(v.to_string().parse::<Variant>().unwrap(), v);
            }
        }
        assert_eq!("full".parse::<Variant>().unwrap(), Variant::default());
        assert_eq!(
            "bcm-m:parity".parse::<Variant>().unwrap().file_stem(),
            "bcm-m_parity"
        );
        let e = "nope".parse::<Variant>().unwrap_err();
        assert!(e.to_string().contains("pose-reg"));
        assert!("full:median".parse::<Variant>().is_err());
    }
}
