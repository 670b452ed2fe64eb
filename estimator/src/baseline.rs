//! Classical, non-learned pose estimators used as references: Kabsch/Umeyama least squares,
//! RANSAC over 3-point minimal sets, and point-to-point / point-to-plane ICP.
//!
//! Poses map model coordinates to scene (camera) coordinates, `x_s = R x_m + t`, metres. All
//! accumulation is in f64; the returned rotations are always in SO(3) (reflections are
//! corrected). Randomness (RANSAC samples) comes only from the configured seed, and the result
//! does not depend on the thread count. Degenerate input (fewer than 3 points, collinear or
//! coincident points, NaN) gives a [`SolverError`], never a NaN pose.

use glam::{DMat3, DVec3, Vec3};
use nalgebra::{Matrix3, Matrix6, Vector6};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::dataset::Pose;
use crate::geometry::{check_finite, normalized_normals, KnnIndex};
use crate::SolverError;

/// The rigid transform minimising `Σ wᵢ ‖dstᵢ − (R srcᵢ + t)‖²` (Kabsch/Umeyama without
/// scale): `src` in the model frame, `dst` in the scene frame, metres. `weights` default to
/// one each and must be finite, non-negative and not all zero. The rotation is
/// `V diag(1, 1, d) Uᵀ` from the SVD of the cross-covariance `H = U Σ Vᵀ`, with
/// `d = sign det(V Uᵀ)`, so a reflection is never returned. Errors: fewer than 3 points,
/// unequal lengths, NaN, bad weights, or points whose weighted spread has rank < 2 (coincident
/// or collinear: the rotation is undetermined).
pub fn kabsch(src: &[Vec3], dst: &[Vec3], weights: Option<&[f64]>) -> Result<Pose, SolverError> {
    if src.len() != dst.len() {
        return Err(SolverError::LengthMismatch {
            what: "Kabsch source vs destination",
            left: src.len(),
            right: dst.len(),
        });
    }
    if src.len() < 3 {
        return Err(SolverError::TooFewPoints {
            what: "Kabsch points",
            got: src.len(),
            need: 3,
        });
    }
    check_finite("Kabsch source", src)?;
    check_finite("Kabsch destination", dst)?;
    if let Some(w) = weights {
        if w.len() != src.len() {
            return Err(SolverError::LengthMismatch {
                what: "Kabsch weights",
                left: w.len(),
                right: src.len(),
            });
        }
        if let Some(index) = w.iter().position(|x| !x.is_finite() || *x < 0.0) {
            return Err(SolverError::NonFinite {
                what: "Kabsch weights (finite, ≥ 0)",
                index,
            });
        }
    }
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let wsum: f64 = (0..src.len()).map(w).sum();
    if wsum.is_nan() || wsum <= 0.0 {
        return Err(SolverError::Degenerate {
            what: "Kabsch weights",
            why: "all weights are zero",
        });
    }
    let mut cs = DVec3::ZERO;
    let mut cd = DVec3::ZERO;
    for i in 0..src.len() {
        cs += src[i].as_dvec3() * w(i);
        cd += dst[i].as_dvec3() * w(i);
    }
    cs /= wsum;
    cd /= wsum;
    let mut h = Matrix3::<f64>::zeros();
    let mut cov_s = Matrix3::<f64>::zeros();
    for i in 0..src.len() {
        let a = src[i].as_dvec3() - cs;
        let b = dst[i].as_dvec3() - cd;
        let av = nalgebra::Vector3::new(a.x, a.y, a.z);
        let bv = nalgebra::Vector3::new(b.x, b.y, b.z);
        h += av * bv.transpose() * w(i);
        cov_s += av * av.transpose() * w(i);
    }
    // Rank of the source spread: coincident (rank 0) or collinear (rank 1) points.
    let mut ev: Vec<f64> = cov_s.symmetric_eigenvalues().iter().copied().collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    if ev[0].is_nan() || ev[0] <= 1e-18 || ev[1].is_nan() || ev[1] <= 1e-10 * ev[0] {
        return Err(SolverError::Degenerate {
            what: "Kabsch source points",
            why: "coincident or collinear",
        });
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(SolverError::Degenerate {
            what: "Kabsch cross-covariance",
            why: "SVD failed",
        });
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d)) * u.transpose();
    let r = DMat3::from_cols_slice(r.as_slice());
    let t = cd - r * cs;
    Pose::try_new(r, t).map_err(SolverError::from)
}

/// Settings of [`ransac`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacConfig {
    /// Number of 3-point hypotheses.
    pub iterations: usize,
    /// A correspondence is an inlier when its residual ‖s − (R m + t)‖ is below this (metres).
    pub inlier_threshold_m: f32,
    /// Seed of the sampler (`ChaCha8Rng::seed_from_u64`).
    pub seed: u64,
    /// Minimal sets whose triangle has a smaller area (m²) on either side are skipped.
    pub min_triangle_area_m2: f32,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            iterations: 1000,
            inlier_threshold_m: 0.01,
            seed: 0,
            min_triangle_area_m2: 1e-6,
        }
    }
}

/// The answer of [`ransac`].
#[derive(Debug, Clone, PartialEq)]
pub struct RansacResult {
    /// Least-squares refit on the inliers of the best hypothesis, model to scene.
    pub pose: Pose,
    /// Indices of the inliers of `pose` (after the refit).
    pub inliers: Vec<usize>,
    /// Hypotheses actually evaluated (degenerate samples are skipped).
    pub hypotheses: usize,
}

fn inliers_of(pose: &Pose, model: &[Vec3], scene: &[Vec3], thr: f64) -> (Vec<usize>, f64) {
    let mut idx = Vec::new();
    let mut sum = 0.0;
    for (i, (m, s)) in model.iter().zip(scene).enumerate() {
        let e = (s.as_dvec3() - pose.apply(m.as_dvec3())).length();
        if e < thr {
            idx.push(i);
            sum += e;
        }
    }
    (idx, sum)
}

/// RANSAC over correspondences `model[k] ↔ scene[k]`: `cfg.iterations` minimal sets of 3
/// distinct indices drawn from the seeded sampler, each solved by [`kabsch`]; the hypothesis
/// with the most inliers wins (ties: smaller inlier residual sum, then earlier draw), and the
/// pose is refit by least squares on its inliers (the refit is repeated until the inlier set
/// stops changing, at most 5 times). Hypotheses are scored in parallel; the samples are drawn
/// sequentially first, so the result does not depend on the thread count.
pub fn ransac(
    model: &[Vec3],
    scene: &[Vec3],
    cfg: &RansacConfig,
) -> Result<RansacResult, SolverError> {
    if model.len() != scene.len() {
        return Err(SolverError::LengthMismatch {
            what: "RANSAC model vs scene",
            left: model.len(),
            right: scene.len(),
        });
    }
    let n = model.len();
    if n < 3 {
        return Err(SolverError::TooFewPoints {
            what: "RANSAC correspondences",
            got: n,
            need: 3,
        });
    }
    check_finite("RANSAC model", model)?;
    check_finite("RANSAC scene", scene)?;
    if cfg.iterations == 0 || cfg.inlier_threshold_m.is_nan() || cfg.inlier_threshold_m <= 0.0 {
        return Err(SolverError::BadConfig {
            what: "RANSAC needs iterations ≥ 1 and a positive threshold",
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let samples: Vec<[usize; 3]> = (0..cfg.iterations)
        .map(|_| {
            let i = rng.random_range(0..n);
            let mut j = rng.random_range(0..n - 1);
            if j >= i {
                j += 1;
            }
            let mut k = rng.random_range(0..n - 2);
            let (lo, hi) = (i.min(j), i.max(j));
            if k >= lo {
                k += 1;
            }
            if k >= hi {
                k += 1;
            }
            [i, j, k]
        })
        .collect();
    let area =
        |p: &[Vec3], s: &[usize; 3]| 0.5 * (p[s[1]] - p[s[0]]).cross(p[s[2]] - p[s[0]]).length();
    let thr = cfg.inlier_threshold_m as f64;
    let best = samples
        .par_iter()
        .enumerate()
        .filter_map(|(it, s)| {
            if area(model, s) < cfg.min_triangle_area_m2
                || area(scene, s) < cfg.min_triangle_area_m2
            {
                return None;
            }
            let m = [model[s[0]], model[s[1]], model[s[2]]];
            let d = [scene[s[0]], scene[s[1]], scene[s[2]]];
            let pose = kabsch(&m, &d, None).ok()?;
            let (inl, sum) = inliers_of(&pose, model, scene, thr);
            Some((inl.len(), sum, it, pose))
        })
        .collect::<Vec<_>>();
    let hypotheses = best.len();
    let Some((_, _, _, mut pose)) = best
        .into_iter()
        .max_by(|a, b| a.0.cmp(&b.0).then(b.1.total_cmp(&a.1)).then(b.2.cmp(&a.2)))
    else {
        return Err(SolverError::Degenerate {
            what: "RANSAC samples",
            why: "every minimal set was degenerate",
        });
    };
    let (mut inl, _) = inliers_of(&pose, model, scene, thr);
    for _ in 0..5 {
        if inl.len() < 3 {
            break;
        }
        let m: Vec<Vec3> = inl.iter().map(|&i| model[i]).collect();
        let s: Vec<Vec3> = inl.iter().map(|&i| scene[i]).collect();
        let Ok(refit) = kabsch(&m, &s, None) else {
            break;
        };
        let (new_inl, _) = inliers_of(&refit, model, scene, thr);
        pose = refit;
        if new_inl == inl {
            break;
        }
        inl = new_inl;
    }
    Ok(RansacResult {
        pose,
        inliers: inl,
        hypotheses,
    })
}

/// The ICP error metric.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IcpMetric {
    /// Σ ‖s − (R m + t)‖², solved in closed form by [`kabsch`] each iteration.
    PointToPoint,
    /// Σ ((R m + t − s) · R n_m)² with the model normals, linearised (small-angle) and solved
    /// as a 6×6 least-squares system each iteration.
    PointToPlane,
}

/// Settings of [`icp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpConfig {
    /// Error metric.
    pub metric: IcpMetric,
    /// Maximum number of iterations.
    pub max_iterations: usize,
    /// Pairs farther apart than this (metres) are ignored.
    pub max_correspondence_m: f32,
    /// Converged when an iteration moves the pose by less than this rotation (radians) and
    /// translation (metres).
    pub tolerance_rad: f64,
    /// See `tolerance_rad`.
    pub tolerance_m: f64,
}

impl Default for IcpConfig {
    fn default() -> Self {
        Self {
            metric: IcpMetric::PointToPoint,
            max_iterations: 60,
            max_correspondence_m: 0.05,
            tolerance_rad: 1e-6,
            tolerance_m: 1e-7,
        }
    }
}

/// The answer of [`icp`].
#[derive(Debug, Clone, PartialEq)]
pub struct IcpResult {
    /// The refined pose, model to scene.
    pub pose: Pose,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the step fell below the tolerances.
    pub converged: bool,
    /// RMS distance (metres) of the pairs used in the last iteration.
    pub rmse_m: f64,
    /// Fraction of scene points that had a model point within the correspondence distance.
    pub fitness: f64,
}

/// ICP of scene points against a model point set (with normals for point-to-plane), from
/// `init` (model to scene). A kiddo tree is built over the model points; each iteration maps
/// every scene point into the model frame with the current pose, takes its nearest model point
/// within `max_correspondence_m`, and solves for the pose. Errors: bad or too few points, no
/// normals for point-to-plane, fewer than 3 pairs within the distance, a singular system.
pub fn icp(
    model: &[Vec3],
    model_normals: Option<&[Vec3]>,
    scene: &[Vec3],
    init: &Pose,
    cfg: &IcpConfig,
) -> Result<IcpResult, SolverError> {
    if model.len() < 3 || scene.len() < 3 {
        return Err(SolverError::TooFewPoints {
            what: if model.len() < 3 {
                "ICP model"
            } else {
                "ICP scene"
            },
            got: model.len().min(scene.len()),
            need: 3,
        });
    }
    check_finite("ICP scene", scene)?;
    if !init.is_finite() {
        return Err(SolverError::NonFinite {
            what: "ICP initial pose",
            index: 0,
        });
    }
    let normals = match (cfg.metric, model_normals) {
        (IcpMetric::PointToPlane, None) => {
            return Err(SolverError::BadConfig {
                what: "point-to-plane ICP needs model normals",
            })
        }
        (IcpMetric::PointToPlane, Some(n)) => {
            if n.len() != model.len() {
                return Err(SolverError::LengthMismatch {
                    what: "ICP model normals",
                    left: n.len(),
                    right: model.len(),
                });
            }
            normalized_normals("ICP model normals", n)?
        }
        _ => Vec::new(),
    };
    let tree = KnnIndex::new("ICP model", model)?;
    let mut pose = init.projected()?;
    let mut converged = false;
    let mut iterations = 0;
    let mut rmse = f64::NAN;
    let mut fitness = 0.0;
    for _ in 0..cfg.max_iterations {
        iterations += 1;
        let inv = pose.inverse();
        let pairs: Vec<(usize, usize, f64)> = scene
            .par_iter()
            .enumerate()
            .filter_map(|(i, s)| {
                let q = inv.apply(s.as_dvec3()).as_vec3();
                let (j, d) = tree.nearest(q);
                (d <= cfg.max_correspondence_m).then_some((i, j, d as f64))
            })
            .collect();
        if pairs.len() < 3 {
            return Err(SolverError::TooFewPoints {
                what: "ICP pairs within the correspondence distance",
                got: pairs.len(),
                need: 3,
            });
        }
        fitness = pairs.len() as f64 / scene.len() as f64;
        rmse = (pairs.iter().map(|p| p.2 * p.2).sum::<f64>() / pairs.len() as f64).sqrt();
        let new_pose = match cfg.metric {
            IcpMetric::PointToPoint => {
                let m: Vec<Vec3> = pairs.iter().map(|p| model[p.1]).collect();
                let s: Vec<Vec3> = pairs.iter().map(|p| scene[p.0]).collect();
                kabsch(&m, &s, None)?
            }
            IcpMetric::PointToPlane => {
                let mut a = Matrix6::<f64>::zeros();
                let mut b = Vector6::<f64>::zeros();
                for &(i, j, _) in &pairs {
                    let mp = pose.apply(model[j].as_dvec3());
                    let np = pose.rotate(normals[j].as_dvec3());
                    let c = mp.cross(np);
                    let row = Vector6::new(c.x, c.y, c.z, np.x, np.y, np.z);
                    let r = (scene[i].as_dvec3() - mp).dot(np);
                    a += row * row.transpose();
                    b += row * r;
                }
                let Some(x) = a.cholesky().map(|c| c.solve(&b)) else {
                    return Err(SolverError::Degenerate {
                        what: "point-to-plane ICP",
                        why: "normal equations are singular (e.g. a single plane)",
                    });
                };
                let w = DVec3::new(x[0], x[1], x[2]);
                let dr = if w.length() > 0.0 {
                    DMat3::from_axis_angle(w.normalize(), w.length())
                } else {
                    DMat3::IDENTITY
                };
                let step = Pose::new(dr, DVec3::new(x[3], x[4], x[5]));
                step.compose(&pose).projected()?
            }
        };
        let dr = crate::dataset::pose::geodesic_angle(&pose.r, &new_pose.r);
        let dt = (new_pose.t - pose.t).length();
        pose = new_pose;
        if dr < cfg.tolerance_rad && dt < cfg.tolerance_m {
            converged = true;
            break;
        }
    }
    Ok(IcpResult {
        pose,
        iterations,
        converged,
        rmse_m: rmse,
        fitness,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::pose::geodesic_angle;
    use crate::solver::tests::{box_surface, gauss, random_pose};
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn kabsch_is_exact_on_exact_data(seed in 0u64..100_000, n in 3usize..60) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let truth = random_pose(&mut rng).to_f64();
            let src: Vec<Vec3> = (0..n).map(|_| Vec3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * 0.05).collect();
            let dst: Vec<Vec3> = src.iter().map(|p| truth.apply(p.as_dvec3()).as_vec3()).collect();
            let w: Vec<f64> = (0..n).map(|_| rng.random_range(0.1..2.0)).collect();
            for weights in [None, Some(w.as_slice())] {
                let est = kabsch(&src, &dst, weights).unwrap();
                prop_assert!(geodesic_angle(&est.r, &truth.r) < 1e-5);
                prop_assert!((est.t - truth.t).length() < 1e-6);
                prop_assert!((est.r.determinant() - 1.0).abs() < 1e-12);
            }
            // A mirrored destination: still a proper rotation, never a reflection.
            let mirrored: Vec<Vec3> = dst.iter().map(|p| Vec3::new(-p.x, p.y, p.z)).collect();
            let est = kabsch(&src, &mirrored, None).unwrap();
            prop_assert!((est.r.determinant() - 1.0).abs() < 1e-12);
            prop_assert!(est.orthonormality_error() < 1e-12);
        }
    }

    #[test]
    fn kabsch_rejects_degenerate_input() {
        let p = [Vec3::ZERO, Vec3::X, Vec3::Y];
        assert!(matches!(
            kabsch(&p[..2], &p[..2], None),
            Err(SolverError::TooFewPoints { .. })
        ));
        let same = [Vec3::ONE; 5];
        assert!(matches!(
            kabsch(&same, &same, None),
            Err(SolverError::Degenerate { .. })
        ));
        let line: Vec<Vec3> = (0..5).map(|i| Vec3::X * i as f32).collect();
        assert!(matches!(
            kabsch(&line, &line, None),
            Err(SolverError::Degenerate { .. })
        ));
        let nan = [Vec3::ZERO, Vec3::X, Vec3::NAN];
        assert!(matches!(
            kabsch(&p, &nan, None),
            Err(SolverError::NonFinite { index: 2, .. })
        ));
        assert!(kabsch(&p, &p, Some(&[0.0, 0.0, 0.0])).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(8))]
        #[test]
        fn ransac_recovers_the_pose_with_half_outliers(seed in 0u64..100_000) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let truth = random_pose(&mut rng).to_f64();
            let model: Vec<Vec3> = box_surface(&mut rng, 200).iter().map(|o| o.p).collect();
            let scene: Vec<Vec3> = model
                .iter()
                .enumerate()
                .map(|(i, m)| {
                    if i % 2 == 0 {
                        truth.t.as_vec3() + Vec3::new(rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2))
                    } else {
                        truth.apply(m.as_dvec3()).as_vec3() + Vec3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * 5e-4
                    }
                })
                .collect();
            let cfg = RansacConfig { iterations: 300, inlier_threshold_m: 0.003, seed, ..Default::default() };
            let r = ransac(&model, &scene, &cfg).unwrap();
            prop_assert!(geodesic_angle(&r.pose.r, &truth.r).to_degrees() < 0.5);
            prop_assert!((r.pose.t - truth.t).length() < 1e-3);
            prop_assert!(r.inliers.len() >= 95 && r.inliers.len() <= 110, "{}", r.inliers.len());
            // Least squares on everything is far off.
            let ls = kabsch(&model, &scene, None).unwrap();
            prop_assert!(geodesic_angle(&ls.r, &truth.r).to_degrees() > 2.0 || (ls.t - truth.t).length() > 0.01);
            prop_assert_eq!(ransac(&model, &scene, &cfg).unwrap(), r);
        }
    }

    /// Test-only minimal reader of an ASCII PLY's vertex lines (`x y z nx ny nz ...`, mm),
    /// returning points and normals in metres. The real mesh loader lives in bico-dataset.
    fn read_ascii_ply_vertices_for_test(path: &std::path::Path) -> (Vec<Vec3>, Vec<Vec3>) {
        let text = std::fs::read_to_string(path).expect("read test PLY");
        let mut lines = text.lines();
        let mut count = 0usize;
        for l in lines.by_ref() {
            if let Some(rest) = l.strip_prefix("element vertex ") {
                count = rest.trim().parse().expect("vertex count");
            }
            if l.trim() == "end_header" {
                break;
            }
        }
        let mut pts = Vec::with_capacity(count);
        let mut nrm = Vec::with_capacity(count);
        for l in lines.take(count) {
            let v: Vec<f32> = l
                .split_whitespace()
                .take(6)
                .map(|x| x.parse().unwrap())
                .collect();
            pts.push(Vec3::new(v[0], v[1], v[2]) * 1e-3);
            nrm.push(Vec3::new(v[3], v[4], v[5]));
        }
        (pts, nrm)
    }

    #[test]
    fn icp_converges_on_a_real_lmo_model() {
        let Some(root) = bico_dataset::real_data_dir() else {
            return;
        };
        let path = std::path::Path::new(&root).join("lmo/models/obj_000005.ply");
        let (pts, nrm) = read_ascii_ply_vertices_for_test(&path);
        assert!(pts.len() > 1000, "{} vertices", pts.len());
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let truth = Pose::new(
            DMat3::from_euler(glam::EulerRot::XYZ, 0.4, -1.1, 2.0),
            DVec3::new(0.05, -0.03, 0.8),
        );
        // Scene: 1500 random vertices under the true pose with 0.5 mm noise.
        let scene: Vec<Vec3> = (0..1500)
            .map(|_| {
                let p = pts[rng.random_range(0..pts.len())];
                let e = Vec3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * 5e-4;
                truth.apply(p.as_dvec3()).as_vec3() + e
            })
            .collect();
        // Start 10° and 2 cm off.
        let off = Pose::new(
            DMat3::from_axis_angle(DVec3::new(1.0, 2.0, -1.0).normalize(), 10f64.to_radians()),
            DVec3::new(0.02, 0.0, 0.0),
        );
        let init = Pose::new(off.r * truth.r, truth.t + off.t);
        for metric in [IcpMetric::PointToPoint, IcpMetric::PointToPlane] {
            let cfg = IcpConfig {
                metric,
                ..Default::default()
            };
            let r = icp(&pts, Some(&nrm), &scene, &init, &cfg).unwrap();
            let er = geodesic_angle(&r.pose.r, &truth.r).to_degrees();
            let et = (r.pose.t - truth.t).length();
            assert!(
                er < 1.0 && et < 0.002,
                "{metric:?}: {er} deg, {et} m, {r:?}"
            );
            assert!(r.fitness > 0.99);
        }
        // Point-to-plane without normals is a typed error.
        let cfg = IcpConfig {
            metric: IcpMetric::PointToPlane,
            ..Default::default()
        };
        assert!(matches!(
            icp(&pts, None, &scene, &init, &cfg),
            Err(SolverError::BadConfig { .. })
        ));
    }
}
