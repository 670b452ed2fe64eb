//! BiCo-Net's point-pair solver (docs/estimator.md §6): Φ from pairs of oriented correspondences, candidate
//! generation over FPS pairs, filtering by mean residual, and the ensemble.
//!
//! Two entry points: [`solve_correspondences`] for a user who has correspondences with normals
//! and no network ("give me the pose and the candidates' spread"), and [`solve_bico`], the full
//! inference rule over the network's three outputs (T_PR ∪ T_BCM-S ∪ T_BCM-M). Poses map the
//! model side to the scene side, `x_s = R x_m + t`, metres. Every random choice (the four FPS
//! starts) comes from `SolverConfig::seed`. Bad input gives a [`SolverError`], never a NaN
//! pose; this module never touches files or the network.

pub mod bench;
pub mod candidates;
pub mod ensemble;
pub mod ppf;

use glam::Vec3;

pub use candidates::{branch_candidates, BranchConfig, BranchResult, ScoredCandidate};
pub use ensemble::{average_poses, spread, AveragingMode, Spread};

use crate::dataset::{Pose, Pose32};
use crate::geometry::{farthest_point_sampling, FpsStart};
use crate::SolverError;

/// A point with its normal, in metres (the normal need not be unit; it is normalised, and a
/// zero or NaN normal is an error).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedPoint {
    /// Position, metres.
    pub p: Vec3,
    /// Normal direction.
    pub n: Vec3,
}

/// Settings of the solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverConfig {
    /// FPS samples per set (reference: 100): Z² pairs per branch.
    pub z: usize,
    /// Branch filtering (keep fraction 0.1, early rejection, degenerate pairs).
    pub branch: BranchConfig,
    /// How the kept candidates are averaged.
    pub mode: AveragingMode,
    /// Seed of the FPS starts: run i (0: A_S, 1: B_S, 2: A_M, 3: B_M) uses `fps_seed(seed, i)`.
    pub seed: u64,
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            z: 100,
            branch: BranchConfig::default(),
            mode: AveragingMode::default(),
            seed: 0,
        }
    }
}

/// The seed of FPS run `i` (0: A_S, 1: B_S, 2: A_M, 3: B_M) derived from the solver seed.
pub fn fps_seed(seed: u64, i: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(i.wrapping_mul(0xD1B5_4A32_D192_ED03))
        ^ 0x5851_F42D_4C95_7F2D
}

/// The answer of [`solve_correspondences`].
#[derive(Debug, Clone, PartialEq)]
pub struct SolveResult {
    /// The averaged pose, model side to scene side (f64; not in SO(3) in `Parity` mode).
    pub pose: Pose,
    /// The kept candidates' spread around `pose` (rotation in degrees, translation in metres,
    /// number kept).
    pub spread: Spread,
    /// Mean residual (metres) of the best candidate.
    pub best_score_m: f32,
    /// Pairs formed.
    pub n_valid: usize,
    /// Candidates abandoned early (0 without early rejection). Depends on thread timing; the
    /// kept set and the pose do not.
    pub rejected_early: usize,
}

/// The pose from correspondences with normals, without the network: `scene[k] ↔ model[k]`
/// (scene frame and model frame, metres). Two FPS runs over the scene points give the sets A
/// and B; Φ over their pairs gives the candidates, the best `keep_fraction` by mean residual
/// are kept and averaged with `cfg.mode`.
///
/// Errors: fewer than 3 correspondences, unequal lengths, NaN coordinates, zero/NaN normals,
/// all points coincident on one side, a bad configuration.
///
/// # Example
///
/// Exact correspondences of an ellipsoid's points and normals give back its pose:
///
/// ```
/// use bico_estimator::{solve_correspondences, OrientedPoint, SolverConfig};
/// use glam::{Mat3, Vec3};
///
/// let r = Mat3::from_rotation_y(0.7) * Mat3::from_rotation_x(-0.4);
/// let t = Vec3::new(0.05, -0.02, 0.6);
/// let axes = Vec3::new(0.05, 0.04, 0.03);
/// let (mut model, mut scene) = (Vec::new(), Vec::new());
/// for i in 1..200 {
///     let (a, b) = (i as f32 * 2.4, i as f32 / 200.0 * std::f32::consts::PI);
///     let p = Vec3::new(b.sin() * a.cos(), b.sin() * a.sin(), b.cos()) * axes;
///     let n = (p / (axes * axes)).normalize();
///     model.push(OrientedPoint { p, n });
///     scene.push(OrientedPoint { p: r * p + t, n: r * n });
/// }
/// let cfg = SolverConfig { z: 20, ..SolverConfig::default() };
/// let sol = solve_correspondences(&scene, &model, &cfg).unwrap();
/// assert!((sol.pose.t - t.as_dvec3()).length() < 1e-3);
/// assert!(sol.best_score_m < 1e-3);
/// ```
pub fn solve_correspondences(
    scene: &[OrientedPoint],
    model: &[OrientedPoint],
    cfg: &SolverConfig,
) -> Result<SolveResult, SolverError> {
    let prep = candidates::prepare(scene, model)?;
    let a = farthest_point_sampling(
        &prep.scene_p,
        cfg.z,
        FpsStart::Random {
            seed: fps_seed(cfg.seed, 0),
        },
    )?;
    let b = farthest_point_sampling(
        &prep.scene_p,
        cfg.z,
        FpsStart::Random {
            seed: fps_seed(cfg.seed, 1),
        },
    )?;
    let br = candidates::run_branch(&prep, &a, &b, &cfg.branch)?;
    let poses: Vec<Pose32> = br.kept.iter().map(|c| c.pose).collect();
    let pose = average_poses(&poses, cfg.mode)?;
    Ok(SolveResult {
        spread: spread(&poses, &pose)?,
        pose,
        best_score_m: br.kept[0].score,
        n_valid: br.n_valid,
        rejected_early: br.rejected_early,
    })
}

/// The network's outputs for one instance, in BiCo-Net's frames: scene side in the centred
/// camera frame, model side in the model frame, metres.
#[derive(Debug, Clone, Copy)]
pub struct BicoPrediction<'a> {
    /// Observed points with their estimated normals (N).
    pub scene: &'a [OrientedPoint],
    /// BCM-S: predicted model coordinates and normals, one per scene point (N).
    pub pred_model: &'a [OrientedPoint],
    /// Sampled CAD points with their normals (M).
    pub cad: &'a [OrientedPoint],
    /// BCM-M: predicted scene coordinates and normals, one per CAD point (M).
    pub pred_scene: &'a [OrientedPoint],
    /// PoseReg: per-point pose hypotheses T_PR (may be empty), used unfiltered.
    pub pose_reg: &'a [Pose32],
}

/// The answer of [`solve_bico`].
#[derive(Debug, Clone, PartialEq)]
pub struct BicoResult {
    /// The ensemble pose in the frame of the scene side (add c̄ for camera coordinates).
    pub pose: Pose,
    /// BCM-S branch (FPS over the observed points).
    pub bcm_s: BranchResult,
    /// BCM-M branch (FPS over the CAD points).
    pub bcm_m: BranchResult,
    /// Spread of the whole ensemble (T_PR ∪ kept BCM-S ∪ kept BCM-M) around `pose`.
    pub spread: Spread,
}

/// BiCo-Net inference (docs/estimator.md §6.6–6.7): both matching branches, each from two FPS runs of
/// `cfg.z` points (BCM-S over the observed points, BCM-M over the CAD points), filtered, then
/// the ensemble of T_PR ∪ T_BCM-S ∪ T_BCM-M averaged with `cfg.mode` (`Parity` reproduces
/// the reference).
pub fn solve_bico(
    pred: &BicoPrediction<'_>,
    cfg: &SolverConfig,
) -> Result<BicoResult, SolverError> {
    let s = candidates::prepare(pred.scene, pred.pred_model)?;
    let m = candidates::prepare(pred.pred_scene, pred.cad)?;
    let fps = |pts: &[Vec3], i| {
        farthest_point_sampling(
            pts,
            cfg.z,
            FpsStart::Random {
                seed: fps_seed(cfg.seed, i),
            },
        )
    };
    let (a_s, b_s) = (fps(&s.scene_p, 0)?, fps(&s.scene_p, 1)?);
    let (a_m, b_m) = (fps(&m.model_p, 2)?, fps(&m.model_p, 3)?);
    let bcm_s = candidates::run_branch(&s, &a_s, &b_s, &cfg.branch)?;
    let bcm_m = candidates::run_branch(&m, &a_m, &b_m, &cfg.branch)?;
    let all: Vec<Pose32> = pred
        .pose_reg
        .iter()
        .copied()
        .chain(bcm_s.kept.iter().map(|c| c.pose))
        .chain(bcm_m.kept.iter().map(|c| c.pose))
        .collect();
    let pose = average_poses(&all, cfg.mode)?;
    Ok(BicoResult {
        spread: spread(&all, &pose)?,
        pose,
        bcm_s,
        bcm_m,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::dataset::pose::{geodesic_angle, project_to_so3};
    use glam::{Mat3, Quat};
    use proptest::prelude::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    pub(crate) use super::bench::{box_points as box_surface, gauss};

    pub(crate) fn random_pose(rng: &mut ChaCha8Rng) -> Pose32 {
        let ax = Vec3::new(gauss(rng), gauss(rng), gauss(rng)).normalize();
        Pose32::new(
            Mat3::from_quat(Quat::from_axis_angle(ax, rng.random_range(-3.0..3.0))),
            Vec3::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                rng.random_range(0.5..1.0),
            ),
        )
    }

    /// Correspondences (scene, model) under `truth`, shaped like BCM-S: the scene side is the
    /// observed object surface (exact, FPS runs over it); the model side is a prediction with
    /// position noise σ (m) per axis and normal noise σ / 2 cm (rad per axis, the error of a 2 cm
    /// PCA patch), and a fraction `outliers` replaced by random points (±10 cm cube) with random
    /// normals. `swap` exchanges the roles (BCM-M: exact model side, predicted scene side);
    /// `centre` offsets the box (and the outlier cube) in the model frame.
    pub(crate) fn correspondences(
        rng: &mut ChaCha8Rng,
        truth: &Pose32,
        n: usize,
        sigma: f32,
        outliers: f32,
    ) -> (Vec<OrientedPoint>, Vec<OrientedPoint>) {
        correspondences_sided(rng, truth, n, sigma, outliers, false, Vec3::ZERO)
    }

    pub(crate) fn correspondences_sided(
        rng: &mut ChaCha8Rng,
        truth: &Pose32,
        n: usize,
        sigma: f32,
        outliers: f32,
        swap: bool,
        centre: Vec3,
    ) -> (Vec<OrientedPoint>, Vec<OrientedPoint>) {
        let mut exact = box_surface(rng, n);
        for o in &mut exact {
            o.p += centre;
        }
        let n_out = (outliers * n as f32).round() as usize;
        let g = |rng: &mut ChaCha8Rng| Vec3::new(gauss(rng), gauss(rng), gauss(rng));
        let predicted: Vec<OrientedPoint> = exact
            .iter()
            .enumerate()
            .map(|(i, m)| {
                if i < n_out {
                    let p = centre
                        + Vec3::new(
                            rng.random_range(-0.1..0.1),
                            rng.random_range(-0.1..0.1),
                            rng.random_range(-0.1..0.1),
                        );
                    OrientedPoint {
                        p,
                        n: g(rng).normalize(),
                    }
                } else {
                    OrientedPoint {
                        p: m.p + g(rng) * sigma,
                        n: (m.n + g(rng) * (sigma / 0.02)).normalize(),
                    }
                }
            })
            .collect();
        let to_scene = |o: &OrientedPoint| OrientedPoint {
            p: truth.apply(o.p),
            n: truth.r * o.n,
        };
        if swap {
            // Exact model side; predicted scene side (noise and outliers in the scene frame).
            (predicted.iter().map(to_scene).collect(), exact)
        } else {
            (exact.iter().map(to_scene).collect(), predicted)
        }
    }

    pub(crate) fn errors(p: &Pose, truth: &Pose32) -> (f64, f64) {
        let r = project_to_so3(&p.r).unwrap();
        (
            geodesic_angle(&r, &truth.r.as_dmat3()),
            p.t.distance(truth.t.as_dvec3()),
        )
    }

    fn small_cfg(mode: AveragingMode, seed: u64) -> SolverConfig {
        SolverConfig {
            z: 40,
            mode,
            seed,
            ..Default::default()
        }
    }

    /// The `extent` of the noise bound: the box model's largest half-length (metres).
    const EXTENT: f64 = 0.05;
    /// Bound constants of `filtered_error_grows_at_most_linearly_with_noise`: rotation error
    /// ≤ 1e-4 + C_ROT·σ/extent (rad), translation error ≤ 1e-4 + C_T·σ (m), for σ ∈ [0, 5 mm]
    /// (Z = 40, N = 300, keep 10 %, Proper mode). Measured worst over 40 seeds × σ ∈ {1, 2.5,
    /// 5} mm: 1.16 and 0.91; the constants leave margin for other seeds.
    const C_ROT: f64 = 2.0;
    const C_T: f64 = 1.5;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(6))]
        #[test]
        fn filtered_error_grows_at_most_linearly_with_noise(seed in 0u64..10_000) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let truth = random_pose(&mut rng);
            for sigma_mm in [0.0f32, 1.0, 2.5, 5.0] {
                let sigma = sigma_mm * 1e-3;
                let (scene, model) = correspondences(&mut rng, &truth, 300, sigma, 0.0);
                let r = solve_correspondences(&scene, &model, &small_cfg(AveragingMode::Proper, seed)).unwrap();
                let (er, et) = errors(&r.pose, &truth);
                let s = sigma as f64;
                prop_assert!(er <= 1e-4 + C_ROT * s / EXTENT, "σ {sigma_mm} mm: rot {er} rad");
                prop_assert!(et <= 1e-4 + C_T * s, "σ {sigma_mm} mm: trans {et} m");
            }
        }

        #[test]
        fn filtered_ensemble_survives_30_percent_outliers(seed in 0u64..10_000) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let truth = random_pose(&mut rng);
            // An object off-centre in its model frame (as many CAD models are): uniformly random
            // outlier predictions then bias the unfiltered mean.
            let centre = Vec3::new(0.04, 0.03, 0.02);
            let (scene, model) = correspondences_sided(&mut rng, &truth, 300, 0.001, 0.3, false, centre);
            let r = solve_correspondences(&scene, &model, &small_cfg(AveragingMode::Proper, seed)).unwrap();
            let (er, et) = errors(&r.pose, &truth);
            prop_assert!(er.to_degrees() < 2.0 && et < 0.01, "filtered: {} deg, {et} m", er.to_degrees());
            // The plain mean of all candidates (keep everything) does not.
            let mut all = small_cfg(AveragingMode::Proper, seed);
            all.branch.keep_fraction = 1.0;
            let r = solve_correspondences(&scene, &model, &all).unwrap();
            let (er, et) = errors(&r.pose, &truth);
            prop_assert!(er.to_degrees() > 2.0 || et > 0.01, "plain mean: {} deg, {et} m", er.to_degrees());
        }
    }

    #[test]
    fn exact_data_gives_the_exact_pose_in_every_mode() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let truth = random_pose(&mut rng);
        let (scene, model) = correspondences(&mut rng, &truth, 200, 0.0, 0.0);
        for mode in [
            AveragingMode::Parity,
            AveragingMode::Proper,
            AveragingMode::ProperQuaternion,
            AveragingMode::Robust,
        ] {
            let r = solve_correspondences(&scene, &model, &small_cfg(mode, 1)).unwrap();
            let (er, et) = errors(&r.pose, &truth);
            assert!(er < 1e-4 && et < 1e-4, "{mode:?}: {er} {et}");
            assert!(r.spread.rotation_deg < 0.01 && r.spread.translation_m < 1e-4);
            assert_eq!(r.spread.count, r.n_valid / 10);
        }
    }

    #[test]
    fn bico_ensemble_combines_three_sets() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let truth = random_pose(&mut rng);
        let (scene, pred_model) = correspondences(&mut rng, &truth, 200, 0.001, 0.2);
        // BCM-M: predicted scene points for CAD points: same generator, roles as the reference.
        let (pred_scene, cad) =
            correspondences_sided(&mut rng, &truth, 200, 0.001, 0.2, true, Vec3::ZERO);
        let pr: Vec<Pose32> = (0..200)
            .map(|_| {
                let d = Mat3::from_rotation_z(gauss(&mut rng) * 0.01);
                Pose32::new(d * truth.r, truth.t + Vec3::splat(gauss(&mut rng) * 0.002))
            })
            .collect();
        let pred = BicoPrediction {
            scene: &scene,
            pred_model: &pred_model,
            cad: &cad,
            pred_scene: &pred_scene,
            pose_reg: &pr,
        };
        let cfg = small_cfg(AveragingMode::Parity, 2);
        let r = solve_bico(&pred, &cfg).unwrap();
        assert_eq!(
            r.spread.count,
            200 + r.bcm_s.kept.len() + r.bcm_m.kept.len()
        );
        let (er, et) = errors(&r.pose, &truth);
        assert!(
            er.to_degrees() < 2.0 && et < 0.01,
            "{} {et}",
            er.to_degrees()
        );
        assert!(r.pose.orthonormality_error() > 0.0);
        // Same seed, same answer (the early-rejection count alone depends on thread timing).
        let again = solve_bico(&pred, &cfg).unwrap();
        assert_eq!(again.pose, r.pose);
        assert_eq!(again.bcm_s.kept, r.bcm_s.kept);
        assert_eq!(again.bcm_m.kept, r.bcm_m.kept);
    }

    #[test]
    fn bad_input_gives_typed_errors() {
        let op = |x: f32, y: f32| OrientedPoint {
            p: Vec3::new(x, y, 0.5),
            n: Vec3::Z,
        };
        let cfg = SolverConfig::default();
        let two = [op(0.0, 0.0), op(0.1, 0.0)];
        assert!(matches!(
            solve_correspondences(&two, &two, &cfg),
            Err(SolverError::TooFewPoints { got: 2, .. })
        ));
        let same = [op(0.1, 0.1); 10];
        let ok: Vec<_> = (0..10)
            .map(|i| op(i as f32 * 0.01, (i * i) as f32 * 0.003))
            .collect();
        assert!(matches!(
            solve_correspondences(&same, &ok, &cfg),
            Err(SolverError::Degenerate { .. })
        ));
        let mut nan = ok.clone();
        nan[3].p.y = f32::NAN;
        assert!(matches!(
            solve_correspondences(&ok, &nan, &cfg),
            Err(SolverError::NonFinite { index: 3, .. })
        ));
        let mut zero_n = ok.clone();
        zero_n[4].n = Vec3::ZERO;
        assert!(matches!(
            solve_correspondences(&zero_n, &ok, &cfg),
            Err(SolverError::ZeroNormal { index: 4, .. })
        ));
        let mut nan_n = ok.clone();
        nan_n[5].n = Vec3::new(f32::NAN, 0.0, 1.0);
        assert!(matches!(
            solve_correspondences(&nan_n, &ok, &cfg),
            Err(SolverError::NonFinite { index: 5, .. })
        ));
        assert!(matches!(
            solve_correspondences(&ok, &ok[..9], &cfg),
            Err(SolverError::LengthMismatch { .. })
        ));
        let bad_cfg = SolverConfig {
            branch: BranchConfig {
                keep_fraction: 0.0,
                ..Default::default()
            },
            ..cfg
        };
        assert!(matches!(
            solve_correspondences(&ok, &ok, &bad_cfg),
            Err(SolverError::BadConfig { .. })
        ));
        // Valid but tiny input still gives a finite pose.
        let r = solve_correspondences(&ok, &ok, &cfg).unwrap();
        assert!(r.pose.is_finite());
    }
}
