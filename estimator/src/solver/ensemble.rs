//! The ensemble (docs/estimator.md §6.7): one pose from the union of candidate sets (T_PR ∪ T_BCM-S ∪
//! T_BCM-M), with a choice of averaging, and the spread of the candidates around it.
//!
//! Accumulation is in f64. Only [`AveragingMode::Parity`] may return a rotation that is not in
//! SO(3) (on purpose: the reference's ADD numbers come from that matrix); every other mode
//! returns a proper rotation. This module never returns a NaN pose: an empty or non-finite set
//! is an error.

use glam::{DMat3, DVec3};

use crate::dataset::pose::{chordal_mean, geodesic_angle, project_to_so3, quaternion_mean};
use crate::dataset::{Pose, Pose32};
use crate::SolverError;

/// How candidate poses are averaged. Translations are averaged the same way in every mode
/// except [`AveragingMode::Robust`] (arithmetic mean).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AveragingMode {
    /// The reference: element-wise mean of the rotation matrices, **not projected** (the result
    /// is in general not a rotation), and the mean translation.
    Parity,
    /// Chordal L2 mean: the element-wise mean projected to SO(3) by SVD
    /// (`bico_dataset::pose::chordal_mean`), and the mean translation.
    Proper,
    /// Markley's quaternion eigenvector mean (`bico_dataset::pose::quaternion_mean`), and the
    /// mean translation.
    ProperQuaternion,
    /// Geometric medians (Weiszfeld iterations, started from the means): the rotation is the
    /// point of R⁹ minimising Σ‖R − Rᵢ‖_F (chordal L1), projected to SO(3); the translation
    /// minimises Σ‖t − tᵢ‖. Breakdown point 50 %: fewer than half of the candidates, however
    /// wrong, cannot move it arbitrarily far. At most 100 iterations, stopping when a step moves
    /// less than 1e-12; distances are floored at 1e-12 to avoid division by zero.
    ///
    /// The default: when one branch has learned an object's rotation and another has not
    /// (BCM-S against BCM-M on the quick study's drill), the means land between the two,
    /// the median stays with the majority that agrees. Measured on the quick study's clean
    /// bin, the same network and three sampling seeds: `full` ADD(-S) < 0.1 d 38.8-44.1 % with
    /// `Proper`, 50.0-50.6 % with `Robust`; non-symmetric ADD < 0.1 d 8.9-12.9 % against
    /// 17.8-22.8 % (docs/estimator.md §6.7).
    #[default]
    Robust,
}

/// The spread of candidates around a centre pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    /// Median geodesic angle (degrees) between each candidate's rotation and the centre's
    /// rotation (projected to SO(3) first).
    pub rotation_deg: f64,
    /// Median distance (metres) between each candidate's translation and the centre's.
    pub translation_m: f64,
    /// Number of candidates.
    pub count: usize,
}

fn check(poses: &[Pose32]) -> Result<(), SolverError> {
    if poses.is_empty() {
        return Err(SolverError::NoCandidates { what: "ensemble" });
    }
    if let Some(index) = poses.iter().position(|p| !p.is_finite()) {
        return Err(SolverError::NonFinite {
            what: "candidate poses",
            index,
        });
    }
    Ok(())
}

fn mean_t(poses: &[Pose32]) -> DVec3 {
    poses.iter().map(|p| p.t.as_dvec3()).sum::<DVec3>() / poses.len() as f64
}

fn frob(m: &DMat3) -> f64 {
    m.to_cols_array().iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Weiszfeld iterations for the geometric median in a vector space.
fn weiszfeld<T: Copy>(
    items: &[T],
    start: T,
    dist: impl Fn(&T, &T) -> f64,
    combine: impl Fn(&[T], &[f64]) -> T,
) -> T {
    let mut x = start;
    let mut w = vec![0.0; items.len()];
    for _ in 0..100 {
        for (wi, it) in w.iter_mut().zip(items) {
            *wi = 1.0 / dist(&x, it).max(1e-12);
        }
        let nx = combine(items, &w);
        let step = dist(&nx, &x);
        x = nx;
        if step < 1e-12 {
            break;
        }
    }
    x
}

/// Averages candidate poses (model to scene, metres) with `mode`.
pub fn average_poses(poses: &[Pose32], mode: AveragingMode) -> Result<Pose, SolverError> {
    check(poses)?;
    let rots: Vec<DMat3> = poses.iter().map(|p| p.r.as_dmat3()).collect();
    let n = poses.len() as f64;
    let pose = match mode {
        AveragingMode::Parity => {
            let r = rots.iter().fold(DMat3::ZERO, |a, r| a + *r) * (1.0 / n);
            Pose::new(r, mean_t(poses))
        }
        AveragingMode::Proper => Pose::new(chordal_mean(&rots, None)?, mean_t(poses)),
        AveragingMode::ProperQuaternion => Pose::new(quaternion_mean(&rots, None)?, mean_t(poses)),
        AveragingMode::Robust => {
            let mean_r = rots.iter().fold(DMat3::ZERO, |a, r| a + *r) * (1.0 / n);
            let r = weiszfeld(
                &rots,
                mean_r,
                |a, b| frob(&(*a - *b)),
                |it, w| {
                    let ws: f64 = w.iter().sum();
                    it.iter()
                        .zip(w)
                        .fold(DMat3::ZERO, |a, (r, wi)| a + *r * *wi)
                        * (1.0 / ws)
                },
            );
            let ts: Vec<DVec3> = poses.iter().map(|p| p.t.as_dvec3()).collect();
            let t = weiszfeld(
                &ts,
                mean_t(poses),
                |a, b| a.distance(*b),
                |it, w| {
                    let ws: f64 = w.iter().sum();
                    it.iter()
                        .zip(w)
                        .fold(DVec3::ZERO, |a, (t, wi)| a + *t * *wi)
                        / ws
                },
            );
            Pose::new(project_to_so3(&r)?, t)
        }
    };
    Pose::try_new(pose.r, pose.t).map_err(SolverError::from)
}

/// The spread of `poses` around `centre` (whose rotation is projected to SO(3) first).
pub fn spread(poses: &[Pose32], centre: &Pose) -> Result<Spread, SolverError> {
    check(poses)?;
    let rc = project_to_so3(&centre.r)?;
    let rot: Vec<f64> = poses
        .iter()
        .map(|p| geodesic_angle(&rc, &p.r.as_dmat3()).to_degrees())
        .collect();
    let tr: Vec<f64> = poses
        .iter()
        .map(|p| p.t.as_dvec3().distance(centre.t))
        .collect();
    Ok(Spread {
        rotation_deg: bico_dataset::metrics::median(&rot),
        translation_m: bico_dataset::metrics::median(&tr),
        count: poses.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Mat3, Quat, Vec3};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn noisy(seed: u64, n: usize, deg: f32, bad: usize) -> (Pose32, Vec<Pose32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let truth = Pose32::new(Mat3::from_rotation_y(0.7), Vec3::new(0.0, 0.1, 0.6));
        let mut v = || Vec3::new(rng.random::<f32>(), rng.random(), rng.random()) - 0.5;
        let mut out = Vec::new();
        for i in 0..n {
            if i < bad {
                // Gross outliers that agree with each other: 90° about one axis, 20 cm off.
                let d = Mat3::from_quat(Quat::from_axis_angle(Vec3::X, 1.57));
                out.push(Pose32::new(d * truth.r, truth.t + Vec3::new(0.2, 0.0, 0.0)));
            } else {
                let ax = v().normalize();
                let d = Mat3::from_quat(Quat::from_axis_angle(ax, deg.to_radians() * 0.5));
                out.push(Pose32::new(d * truth.r, truth.t + v() * 0.002));
            }
        }
        (truth, out)
    }

    #[test]
    fn modes_agree_on_clean_sets_and_parity_is_unprojected() {
        let (truth, c) = noisy(1, 200, 4.0, 0);
        for mode in [
            AveragingMode::Parity,
            AveragingMode::Proper,
            AveragingMode::ProperQuaternion,
            AveragingMode::Robust,
        ] {
            let p = average_poses(&c, mode).unwrap();
            let r = project_to_so3(&p.r).unwrap();
            assert!(
                geodesic_angle(&r, &truth.r.as_dmat3()).to_degrees() < 0.5,
                "{mode:?}"
            );
            assert!(p.t.distance(truth.t.as_dvec3()) < 5e-4, "{mode:?}");
            if mode == AveragingMode::Parity {
                assert!(p.orthonormality_error() > 1e-5);
                let direct = c.iter().fold(DMat3::ZERO, |a, q| a + q.r.as_dmat3()) / 200.0;
                assert!(frob(&(direct - p.r)) < 1e-12);
            } else {
                assert!(p.orthonormality_error() < 1e-9);
            }
        }
    }

    #[test]
    fn robust_mode_resists_a_minority_of_gross_outliers() {
        let (truth, c) = noisy(2, 200, 2.0, 60);
        let robust = average_poses(&c, AveragingMode::Robust).unwrap();
        let proper = average_poses(&c, AveragingMode::Proper).unwrap();
        let err = |p: &Pose| geodesic_angle(&p.r, &truth.r.as_dmat3()).to_degrees();
        assert!(err(&robust) < 1.0, "robust {}", err(&robust));
        assert!(err(&proper) > 5.0, "proper {}", err(&proper));
        assert!(robust.t.distance(truth.t.as_dvec3()) < 0.01);
        assert!(proper.t.distance(truth.t.as_dvec3()) > 0.05);
        let s = spread(&c, &robust).unwrap();
        assert_eq!(s.count, 200);
        assert!(s.rotation_deg > 0.1 && s.rotation_deg < 3.0);
    }

    #[test]
    fn empty_and_nan_sets_are_errors() {
        assert!(matches!(
            average_poses(&[], AveragingMode::Proper),
            Err(SolverError::NoCandidates { .. })
        ));
        let bad = [Pose32::new(Mat3::IDENTITY, Vec3::NAN)];
        assert!(matches!(
            average_poses(&bad, AveragingMode::Parity),
            Err(SolverError::NonFinite { .. })
        ));
    }
}
