//! Symmetry-aware maximum errors (BOP MSSD, MSPD) and the rotation / translation errors.
//!
//! Follows `bop_toolkit_lib/pose_error.py` (`mssd`, `mspd`, `re`, `te`) and the shortcut of
//! `eval_calc_errors.py`; distances in metres, MSPD in pixels, RE in degrees.

use glam::{DVec2, DVec3, Vec3};

use crate::camera::Intrinsics;
use crate::model::{ObjectModel, BOP_MAX_SYM_DISC_STEP};
use crate::pose::{rotation_error_bop, Pose};

/// Which discretised symmetry set 𝒮 the symmetric errors minimise over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SymmetrySet {
    /// [`crate::Symmetries::transformations_bop`]: exactly the BOP toolkit's set (since its 2022
    /// fix it contains the identity, so MSSD at the GT is 0). Default.
    #[default]
    Bop,
    /// [`crate::Symmetries::transformations`]: the same set (the name predates the toolkit fix).
    WithIdentity,
    /// [`crate::Symmetries::transformations_bop_pre2022`]: the toolkit's set before 2022, without
    /// the identity step of a continuous symmetry.
    BopPre2022,
}

/// Options of [`mssd`] and [`mspd`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SymmetricErrorOptions {
    /// `max_sym_disc_step`, a fraction of the diameter (BOP: 0.01, i.e. 314 rotations).
    pub max_sym_disc_step: f64,
    /// Which symmetry set.
    pub set: SymmetrySet,
    /// MSSD is `+∞` when `‖t̂ − t̄‖ ≥ diameter` (BOP `eval_calc_errors.py` applies this to
    /// `ad`, `add`, `adi` and `mssd`, not to `mspd`). Default true.
    pub sphere_shortcut: bool,
}

impl Default for SymmetricErrorOptions {
    fn default() -> Self {
        Self {
            max_sym_disc_step: BOP_MAX_SYM_DISC_STEP,
            set: SymmetrySet::Bop,
            sphere_shortcut: true,
        }
    }
}

/// The symmetry set 𝒮 of `model` under `opts` (model-frame transforms `x ↦ R_S x + t_S`).
/// Cache it when scoring many estimates and call the `*_with_symmetries` functions.
pub fn symmetry_set(model: &ObjectModel, opts: &SymmetricErrorOptions) -> Vec<Pose> {
    match opts.set {
        SymmetrySet::Bop => model.symmetries.transformations_bop(opts.max_sym_disc_step),
        SymmetrySet::WithIdentity => model.symmetries.transformations(opts.max_sym_disc_step),
        SymmetrySet::BopPre2022 => model
            .symmetries
            .transformations_bop_pre2022(opts.max_sym_disc_step),
    }
}

/// BOP MSSD, metres: `min_{S∈𝒮} max_x ‖(R̂x + t̂) − (R̄(R_S x + t_S) + t̄)‖` over `model.points`,
/// with 𝒮 from `opts` (default: the BOP toolkit's set at step 0.01) and, by default, `+∞` when
/// `‖t̂ − t̄‖ ≥ model.diameter` (the toolkit's sphere-overlap shortcut).
pub fn mssd(model: &ObjectModel, est: &Pose, gt: &Pose, opts: &SymmetricErrorOptions) -> f64 {
    if opts.sphere_shortcut && (est.t - gt.t).length() >= model.diameter {
        return f64::INFINITY;
    }
    mssd_with_symmetries(&model.points, &symmetry_set(model, opts), est, gt)
}

/// MSSD over an explicit symmetry set (model-frame transforms), metres, no shortcut.
///
/// The symmetric GT pose is `(R̄R_S, R̄t_S + t̄)` as in the toolkit. Candidates are scanned in
/// order and a candidate is abandoned as soon as its running maximum reaches the best maximum
/// so far: the result is exactly the minimum of the full maxima. `+∞` for an empty set, NaN
/// for an empty point set or a non-finite pose.
pub fn mssd_with_symmetries(points: &[Vec3], symmetries: &[Pose], est: &Pose, gt: &Pose) -> f64 {
    let model: Vec<DVec3> = points.iter().map(|p| p.as_dvec3()).collect();
    mssd_f64(&model, symmetries, est, gt)
}

/// [`mssd_with_symmetries`] on f64 points, in whatever unit the points and translations share
/// (the BOP19 scorer passes millimetres, as the toolkit computes).
pub fn mssd_f64(model: &[DVec3], symmetries: &[Pose], est: &Pose, gt: &Pose) -> f64 {
    if model.is_empty() || !est.is_finite() || !gt.is_finite() {
        return f64::NAN;
    }
    let posed: Vec<DVec3> = model.iter().map(|x| est.apply(*x)).collect();
    let mut best_sq = f64::INFINITY;
    for s in symmetries {
        let g = gt.compose(s);
        let mut worst = 0.0f64;
        for (x, p) in model.iter().zip(&posed) {
            let d = (*p - g.apply(*x)).length_squared();
            if d > worst {
                worst = d;
                if worst >= best_sq {
                    break;
                }
            }
        }
        if worst < best_sq {
            best_sq = worst;
        }
    }
    best_sq.sqrt()
}

/// Pinhole projection as the BOP toolkit's `misc.project_pts`: no check of `z > 0`.
#[inline]
fn project_bop(k: &Intrinsics, p: DVec3) -> DVec2 {
    DVec2::new(
        (k.fx * p.x + k.cx * p.z) / p.z,
        (k.fy * p.y + k.cy * p.z) / p.z,
    )
}

/// BOP MSPD in **pixels**, as `pose_error.mspd` returns it (the value in the errors files):
/// `min_{S∈𝒮} max_x ‖π(K, P̂x) − π(K, P̄Sx)‖`. No sphere shortcut (the toolkit has none for
/// MSPD). The scorer multiplies by 640 / image width before thresholding: see [`mspd_scored`].
pub fn mspd(
    model: &ObjectModel,
    k: &Intrinsics,
    est: &Pose,
    gt: &Pose,
    opts: &SymmetricErrorOptions,
) -> f64 {
    mspd_with_symmetries(&model.points, &symmetry_set(model, opts), k, est, gt)
}

/// MSPD (pixels) over an explicit symmetry set. Projection follows the toolkit, with no
/// `z > 0` test; a non-finite projection (a point at z = 0) makes that candidate `+∞`. Early
/// exit as in [`mssd_with_symmetries`]. NaN for an empty point set or a non-finite pose.
pub fn mspd_with_symmetries(
    points: &[Vec3],
    symmetries: &[Pose],
    k: &Intrinsics,
    est: &Pose,
    gt: &Pose,
) -> f64 {
    let model: Vec<DVec3> = points.iter().map(|p| p.as_dvec3()).collect();
    mspd_f64(&model, symmetries, k, est, gt)
}

/// [`mspd_with_symmetries`] on f64 points (pixels; points and translations in one unit).
pub fn mspd_f64(
    model: &[DVec3],
    symmetries: &[Pose],
    k: &Intrinsics,
    est: &Pose,
    gt: &Pose,
) -> f64 {
    if model.is_empty() || !est.is_finite() || !gt.is_finite() {
        return f64::NAN;
    }
    let proj: Vec<DVec2> = model
        .iter()
        .map(|x| project_bop(k, est.apply(*x)))
        .collect();
    let mut best_sq = f64::INFINITY;
    for s in symmetries {
        let g = gt.compose(s);
        let mut worst = 0.0f64;
        for (x, u) in model.iter().zip(&proj) {
            let d = (*u - project_bop(k, g.apply(*x))).length_squared();
            let d = if d.is_nan() { f64::INFINITY } else { d };
            if d > worst {
                worst = d;
                if worst >= best_sq {
                    break;
                }
            }
        }
        if worst < best_sq {
            best_sq = worst;
        }
    }
    best_sq.sqrt()
}

/// The factor `640 / width` that BOP's `eval_calc_scores.py` applies to MSPD errors before
/// comparing them with the thresholds 5 … 50 px.
pub fn bop_mspd_scale(k: &Intrinsics) -> f64 {
    640.0 / k.width as f64
}

/// MSPD as BOP's scorer thresholds it: [`mspd`] × [`bop_mspd_scale`] (pixels of a 640-wide
/// image).
pub fn mspd_scored(
    model: &ObjectModel,
    k: &Intrinsics,
    est: &Pose,
    gt: &Pose,
    opts: &SymmetricErrorOptions,
) -> f64 {
    mspd(model, k, est, gt, opts) * bop_mspd_scale(k)
}

/// BOP rotation error in **degrees**, exactly as `pose_error.re`:
/// `180 · arccos(clamp(½(tr(R̂ R̄⁻¹) − 1), −1, 1)) / π`, on the rotations as given.
///
/// The toolkit uses the matrix **inverse** of R̄, not its transpose: the two differ for the
/// slightly non-orthonormal GT rotations of LM-O, and only the inverse gives RE(R̄, R̄) = 0 there.
/// The toolkit's inverse form, [`rotation_error_bop`], in degrees.
/// NaN when R̄ is singular or a matrix is non-finite.
pub fn rotation_error_deg(est: &Pose, gt: &Pose) -> f64 {
    let det = gt.r.determinant();
    if det == 0.0 || !det.is_finite() || !est.r.is_finite() {
        return f64::NAN;
    }
    rotation_error_bop(&est.r, &gt.r).to_degrees()
}

/// Translation error `‖t̂ − t̄‖`, metres (BOP's `te` is the same in mm).
pub fn translation_error(est: &Pose, gt: &Pose) -> f64 {
    (est.t - gt.t).length()
}

/// `(RE in degrees, TE in metres)`; BOP's `rete` thresholds are 5° and 5 cm (0.05 m).
pub fn re_te(est: &Pose, gt: &Pose) -> (f64, f64) {
    (rotation_error_deg(est, gt), translation_error(est, gt))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Mesh;
    use crate::metrics::distance::tests::{pose_strategy, random_cloud};
    use crate::metrics::max_distance;
    use crate::model::{ContinuousSymmetry, Symmetries};
    use glam::DMat3;
    use proptest::prelude::*;

    fn brute_min_max(points: &[Vec3], syms: &[Pose], est: &Pose, gt: &Pose) -> f64 {
        syms.iter()
            .map(|s| max_distance(points, est, &gt.compose(s)))
            .fold(f64::INFINITY, f64::min)
    }

    fn model_with(points: Vec<Vec3>, symmetries: Symmetries, diameter: f64) -> ObjectModel {
        ObjectModel {
            obj_id: 1,
            mesh: Mesh::default(),
            diameter,
            symmetries,
            points,
        }
    }

    /// A box-like model with the discrete symmetries of a rectangular box about its centre:
    /// rotations by π about x, y and z.
    fn box_symmetries() -> Symmetries {
        Symmetries {
            discrete: vec![
                Pose::from_axis_angle(DVec3::X, std::f64::consts::PI),
                Pose::from_axis_angle(DVec3::Y, std::f64::consts::PI),
                Pose::from_axis_angle(DVec3::Z, std::f64::consts::PI),
            ],
            continuous: vec![],
        }
    }

    fn test_camera() -> Intrinsics {
        Intrinsics::new(1066.778, 1067.487, 312.9869, 241.3109, 640, 480).unwrap()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        #[test]
        fn mssd_zero_at_symmetric_gt(gt in pose_strategy(), seed in 0u64..1000, j in 0usize..4) {
            let m = model_with(random_cloud(200, seed, 0.05), box_symmetries(), 0.2);
            let opts = SymmetricErrorOptions::default();
            let syms = symmetry_set(&m, &opts);
            prop_assert_eq!(syms.len(), 4);
            let est = gt.compose(&syms[j]);
            prop_assert!(mssd(&m, &est, &gt, &opts) < 1e-9);
            prop_assert!(mspd(&m, &test_camera(), &est, &gt, &opts) < 1e-6);
        }

        #[test]
        fn mssd_bounded_by_max_add_and_matches_brute(gt in pose_strategy(), est in pose_strategy(),
                                                    seed in 0u64..1000, cont in proptest::bool::ANY) {
            let pts = random_cloud(120, seed, 0.05);
            let syms = if cont {
                Symmetries { discrete: vec![], continuous: vec![ContinuousSymmetry {
                    axis: DVec3::new(0.0, 0.6, 0.8), offset: DVec3::new(0.01, 0.0, 0.0) }] }
            } else {
                box_symmetries()
            };
            let m = model_with(pts.clone(), syms, 0.2);
            let opts = SymmetricErrorOptions { set: SymmetrySet::WithIdentity,
                                               sphere_shortcut: false, max_sym_disc_step: 0.05 };
            let set = symmetry_set(&m, &opts);
            let e = mssd(&m, &est, &gt, &opts);
            prop_assert!(e <= max_distance(&pts, &est, &gt) + 1e-12);
            prop_assert_eq!(e, brute_min_max(&pts, &set, &est, &gt));
            let bop = SymmetricErrorOptions { sphere_shortcut: false, ..Default::default() };
            let e_bop = mssd(&m, &est, &gt, &bop);
            prop_assert_eq!(e_bop, brute_min_max(&pts, &symmetry_set(&m, &bop), &est, &gt));
        }

        #[test]
        fn mspd_matches_brute(gt in pose_strategy(), est in pose_strategy(), seed in 0u64..1000) {
            let pts = random_cloud(80, seed, 0.05);
            let m = model_with(pts.clone(), box_symmetries(), 0.2);
            let k = test_camera();
            let opts = SymmetricErrorOptions::default();
            let brute = symmetry_set(&m, &opts).iter().map(|s| {
                let g = gt.compose(s);
                pts.iter().map(|p| {
                    let x = p.as_dvec3();
                    (project_bop(&k, est.apply(x)) - project_bop(&k, g.apply(x))).length()
                }).fold(0.0f64, f64::max)
            }).fold(f64::INFINITY, f64::min);
            let e = mspd(&m, &k, &est, &gt, &opts);
            prop_assert!((e - brute).abs() <= 1e-12 * brute.max(1.0), "{} vs {}", e, brute);
        }
    }

    #[test]
    fn continuous_symmetry_bop_set_and_shortcut() {
        // A ring about z: any rotation about z is a symmetry of the infinite set; with the
        // pre-2022 BOP set (no identity) the GT itself scores one step's chord, with the
        // current set 0, and a rotation about the axis by a multiple of the step also 0.
        let pts: Vec<Vec3> = (0..64)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 64.0;
                Vec3::new(0.05 * a.cos() as f32, 0.05 * a.sin() as f32, 0.0)
            })
            .collect();
        let syms = Symmetries {
            discrete: vec![],
            continuous: vec![ContinuousSymmetry {
                axis: DVec3::Z,
                offset: DVec3::ZERO,
            }],
        };
        let m = model_with(pts, syms, 0.1);
        let gt = Pose::new(DMat3::from_rotation_x(0.3), DVec3::new(0.0, 0.0, 0.8));
        let bop = SymmetricErrorOptions::default();
        let step = std::f64::consts::TAU / 315.0;
        let chord = 2.0 * 0.05 * (step / 2.0).sin();
        let pre = SymmetricErrorOptions {
            set: SymmetrySet::BopPre2022,
            ..bop
        };
        let e = mssd(&m, &gt, &gt, &pre);
        assert!(e > 0.0 && (e - chord).abs() < 1e-7, "{e} vs {chord}");
        assert_eq!(mssd(&m, &gt, &gt, &bop), 0.0);
        let spun = gt.compose(&Pose::from_axis_angle(DVec3::Z, 7.0 * step));
        assert!(mssd(&m, &spun, &gt, &bop) < 1e-9);
        assert!(mspd(&m, &test_camera(), &spun, &gt, &bop) < 1e-6);
        let with_id = SymmetricErrorOptions {
            set: SymmetrySet::WithIdentity,
            ..bop
        };
        assert_eq!(mssd(&m, &gt, &gt, &with_id), 0.0);
        // The sphere shortcut: ‖Δt‖ = d → +∞; just below → finite.
        let far = Pose::new(gt.r, gt.t + DVec3::new(0.1, 0.0, 0.0));
        assert_eq!(mssd(&m, &far, &gt, &bop), f64::INFINITY);
        let near = Pose::new(gt.r, gt.t + DVec3::new(0.0999, 0.0, 0.0));
        assert!(mssd(&m, &near, &gt, &bop).is_finite());
        let off = SymmetricErrorOptions {
            sphere_shortcut: false,
            ..with_id
        };
        assert!((mssd(&m, &far, &gt, &off) - 0.1).abs() < 1e-9);
    }

    #[test]
    fn mspd_scale_and_re_te() {
        let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 1280, 720).unwrap();
        assert_eq!(bop_mspd_scale(&k), 0.5);
        let pts = vec![Vec3::new(0.0, 0.0, 0.0)];
        let m = model_with(pts, Symmetries::default(), 0.1);
        let gt = Pose::from_translation(DVec3::new(0.0, 0.0, 1.0));
        // A 2 mm shift along x at 1 m: 500 · 0.002 = 1 px raw, 0.5 px scored.
        let est = Pose::from_translation(DVec3::new(0.002, 0.0, 1.0));
        let opts = SymmetricErrorOptions::default();
        assert!((mspd(&m, &k, &est, &gt, &opts) - 1.0).abs() < 1e-9);
        assert!((mspd_scored(&m, &k, &est, &gt, &opts) - 0.5).abs() < 1e-9);
        let rot = Pose::new(
            DMat3::from_rotation_y(10f64.to_radians()),
            DVec3::new(0.03, 0.04, 1.0),
        );
        let (re, te) = re_te(&rot, &gt);
        assert!((re - 10.0).abs() < 1e-9);
        assert!((re.to_radians() - crate::pose::rotation_error_bop(&rot.r, &gt.r)).abs() < 1e-12);
        // A non-orthonormal GT (det ≈ 0.987, LM-O has 0.986 … 1.014): the inverse form gives 0
        // at the GT, the transpose form ½(‖R‖²_F − 1) does not (for det > 1 it clamps to 0).
        let bent = Pose::new(
            DMat3::from_rotation_z(0.7) * 0.9955
                + crate::pose::mat3_from_row_major(&[
                    0.0, 0.004, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                ]),
            gt.t,
        );
        assert!(rotation_error_deg(&bent, &bent) < 1e-5);
        // pose::rotation_error_bop is the same inverse form (the transpose form would give > 0.1°).
        assert!(crate::pose::rotation_error_bop(&bent.r, &bent.r).to_degrees() < 1e-5);
        let transpose_form = {
            let m = bent.r * bent.r.transpose();
            (0.5 * (m.x_axis.x + m.y_axis.y + m.z_axis.z - 1.0))
                .clamp(-1.0, 1.0)
                .acos()
        };
        assert!(transpose_form.to_degrees() > 0.1);
        let singular = Pose::new(DMat3::ZERO, gt.t);
        assert!(rotation_error_deg(&gt, &singular).is_nan());
        assert!((te - 0.05).abs() < 1e-15);
        assert!(mssd_with_symmetries(&[], &[Pose::IDENTITY], &gt, &gt).is_nan());
        assert_eq!(
            mssd_with_symmetries(&[Vec3::ZERO], &[], &gt, &gt),
            f64::INFINITY
        );
    }
}
