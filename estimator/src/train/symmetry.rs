//! The nearest-equivalent rule for symmetric objects: every ground-truth pose of a symmetric
//! object stands for a set of equally correct poses `gt ∘ S` (S a model-frame symmetry
//! transform from `models_info.json`, discrete or a discretised continuous one, identity
//! included). Instead of the paper's detached mean predicted pose, each branch is supervised
//! against the equivalent that is nearest to what that branch predicts now:
//!
//! - PoseReg: the equivalent nearest the mean PoseReg pose (projected onto SO(3)), measured as
//!   the mean distance of the posed loss points (ADD between the two poses);
//! - BCM-S: the equivalent whose model-frame coordinates of the observed points
//!   `(gt ∘ S)⁻¹ p_i = S⁻¹ (gt⁻¹ p_i)` are nearest the predicted ones;
//! - BCM-M: the equivalent whose camera-frame coordinates of the CAD points
//!   `(gt ∘ S) c_j` are nearest the predicted ones.
//!
//! Each choice is the minimum of that branch's own loss over the symmetry set, so the targets
//! never contradict the geometry and need no warm-up. Everything here is host arithmetic on
//! small point subsets; it must never touch tensors or files.

use bico_dataset::pose::Pose;
use glam::{DMat3, DVec3, Vec3};
use serde::{Deserialize, Serialize};

pub use crate::sample::models::training_set;

/// At most this many points enter a choice (evenly strided): enough to tell equivalents apart,
/// cheap for the 315 rotations of a continuous symmetry.
pub const SELECT_POINTS: usize = 96;

fn stride(len: usize) -> usize {
    len.div_ceil(SELECT_POINTS).max(1)
}

/// The index of the `S` in `set` with the smallest Σ ‖S a − b‖ over `pairs` (a, b) (0 for a set
/// of one or none). Every choice below is this minimisation on its own pairs.
fn nearest_in_set(set: &[Pose], pairs: &[(DVec3, DVec3)]) -> usize {
    let mut best = (0, f64::INFINITY);
    for (i, s) in set.iter().enumerate() {
        let c: f64 = pairs.iter().map(|(a, b)| (s.apply(*a) - *b).length()).sum();
        if c < best.1 {
            best = (i, c);
        }
    }
    best.0
}

/// Up to [`SELECT_POINTS`] evenly strided pairs of `(a, b)` from two parallel point lists.
fn strided_pairs(
    a: &[Vec3],
    b: &[Vec3],
    f: impl Fn(DVec3, DVec3) -> (DVec3, DVec3),
) -> Vec<(DVec3, DVec3)> {
    a.iter()
        .zip(b)
        .step_by(stride(a.len()))
        .map(|(x, y)| f(x.as_dvec3(), y.as_dvec3()))
        .collect()
}

/// The index into `set` of the equivalent `gt ∘ S` nearest `est`: the smallest mean distance
/// between `est x` and `(gt ∘ S) x` over up to [`SELECT_POINTS`] evenly strided `points`
/// (model frame), like every choice here. 0 for an empty set.
pub fn nearest_to_pose(gt: &Pose, set: &[Pose], est: &Pose, points: &[Vec3]) -> usize {
    if set.len() <= 1 {
        return 0;
    }
    // In the model frame: ‖S x − (A x + b)‖ with A = Rᵀ R̂, b = Rᵀ (t̂ − t).
    let a = gt.r.transpose() * est.r;
    let b = gt.r.transpose() * (est.t - gt.t);
    nearest_in_set(set, &strided_pairs(points, points, |x, _| (x, a * x + b)))
}

/// The index into `set` whose BCM-S targets `S⁻¹ (gt⁻¹ p_i)` are nearest the predicted model
/// coordinates `pred[i]` of the observed points `scene[i]` (both centred camera frame /
/// model frame, metres).
pub fn nearest_for_model_coords(gt: &Pose, set: &[Pose], scene: &[Vec3], pred: &[Vec3]) -> usize {
    if set.len() <= 1 {
        return 0;
    }
    let inv = gt.inverse();
    // ‖S⁻¹ y − m‖ = ‖S m − y‖ for a rigid S, with y = gt⁻¹ p.
    nearest_in_set(set, &strided_pairs(scene, pred, |p, m| (m, inv.apply(p))))
}

/// The index into `set` whose BCM-M targets `(gt ∘ S) c_j` are nearest the predicted camera
/// coordinates `pred[j]` of the CAD points `model[j]`.
pub fn nearest_for_scene_coords(gt: &Pose, set: &[Pose], model: &[Vec3], pred: &[Vec3]) -> usize {
    if set.len() <= 1 {
        return 0;
    }
    let inv = gt.inverse();
    // ‖gt (S c) − s‖ = ‖S c − gt⁻¹ s‖.
    nearest_in_set(set, &strided_pairs(model, pred, |c, s| (c, inv.apply(s))))
}

/// The smallest rotation error (degrees) of `est` against any equivalent `gt ∘ S` of `set`
/// (the plain error for an empty set).
pub fn symmetric_rotation_error_deg(est: &DMat3, gt: &Pose, set: &[Pose]) -> f64 {
    let err = |r: &DMat3| bico_dataset::pose::rotation_error_bop(est, r).to_degrees();
    if set.is_empty() {
        return err(&gt.r);
    }
    set.iter()
        .map(|s| err(&(gt.r * s.r)))
        .fold(f64::INFINITY, f64::min)
}

/// How symmetric objects are supervised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SymRule {
    /// The paper's rule: plain ADD and GT targets in the first epoch, then the ADD-S pose loss
    /// and the detached mean predicted pose (not projected) as the correspondence reference.
    Mean,
    /// Every branch against the ground-truth-equivalent pose nearest its current prediction,
    /// from the object's symmetry set, from the first step on
    /// ([`crate::train::symmetry`]). Objects flagged symmetric without a symmetry set fall
    /// back to the paper's rule.
    #[default]
    Nearest,
}

impl SymRule {
    /// The names accepted by [`std::str::FromStr`].
    pub const NAMES: [&'static str; 2] = ["mean", "nearest"];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            SymRule::Mean => "mean",
            SymRule::Nearest => "nearest",
        }
    }
}

impl std::str::FromStr for SymRule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "mean" | "paper" => Ok(SymRule::Mean),
            "nearest" => Ok(SymRule::Nearest),
            other => Err(format!(
                "unknown symmetric rule `{other}` (expected mean or nearest)"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::models::is_identity;
    use bico_dataset::model::ContinuousSymmetry;
    use bico_dataset::Symmetries;
    use proptest::prelude::*;

    fn cloud() -> Vec<Vec3> {
        // An asymmetric-looking cloud; the symmetry sets below are imposed on it.
        (0..200)
            .map(|i| {
                let f = i as f32;
                Vec3::new(
                    0.03 * (f * 0.37).sin(),
                    0.02 * (f * 0.91).cos(),
                    0.05 * ((f * 0.13).sin() - 0.2),
                )
            })
            .collect()
    }

    fn rot(axis: DVec3, deg: f64) -> DMat3 {
        DMat3::from_axis_angle(axis.normalize(), deg.to_radians())
    }

    fn discrete() -> Symmetries {
        // A box: 180° about z and about x, with an offset centre.
        let c = DVec3::new(0.0, 0.0, 0.01);
        let s = |r: DMat3| Pose::new(r, c - r * c);
        Symmetries {
            discrete: vec![
                s(rot(DVec3::Z, 180.0)),
                s(rot(DVec3::X, 180.0)),
                s(rot(DVec3::Y, 180.0)),
            ],
            continuous: vec![],
        }
    }

    fn continuous() -> Symmetries {
        Symmetries {
            discrete: vec![],
            continuous: vec![ContinuousSymmetry {
                axis: DVec3::Z,
                offset: DVec3::new(0.002, -0.001, 0.0),
            }],
        }
    }

    #[test]
    fn the_set_starts_with_the_identity() {
        assert!(training_set(&Symmetries::default()).is_empty());
        let d = training_set(&discrete());
        assert_eq!(d.len(), 4);
        assert!(is_identity(&d[0]));
        let c = training_set(&continuous());
        assert_eq!(c.len(), 315);
        assert!(is_identity(&c[0]));
    }

    fn check_picks(sym: Symmetries, which: usize, axis: [f64; 3], deg: f64, t: [f64; 3]) {
        let set = training_set(&sym);
        let which = which % set.len();
        let pts = cloud();
        let gt = Pose::new(rot(DVec3::from(axis), deg), DVec3::from(t));
        // The estimate is the equivalent `which`, slightly perturbed.
        let wobble = Pose::new(rot(DVec3::new(0.3, -0.2, 1.0), 0.2), DVec3::splat(2e-4));
        let est = wobble.compose(&gt.compose(&set[which]));
        let want = gt.compose(&set[which]);
        let got = gt.compose(&set[nearest_to_pose(&gt, &set, &est, &pts)]);
        // Over the strided points the choice is made on (`SELECT_POINTS` of the 200): on all
        // 200 a neighbouring step 1.14° away can be nearer by a hair.
        let d = |a: &Pose| {
            pts.iter()
                .step_by(stride(pts.len()))
                .map(|p| (a.apply(p.as_dvec3()) - est.apply(p.as_dvec3())).length())
                .sum::<f64>()
        };
        // The choice is at least as near as the equivalent we built the estimate from.
        assert!(d(&got) <= d(&want) + 1e-9, "{} > {}", d(&got), d(&want));
        // BCM-S: predicted model coordinates of the posed scene points under `est`.
        let scene: Vec<Vec3> = pts
            .iter()
            .map(|p| want.apply(p.as_dvec3()).as_vec3())
            .collect();
        let pred_m: Vec<Vec3> = pts.to_vec();
        let i = nearest_for_model_coords(&gt, &set, &scene, &pred_m);
        let cost = |j: usize| {
            let inv = gt.compose(&set[j]).inverse();
            scene
                .iter()
                .zip(&pred_m)
                .map(|(p, m)| (inv.apply(p.as_dvec3()) - m.as_dvec3()).length())
                .sum::<f64>()
        };
        assert!(
            cost(i) <= cost(which) + 1e-6,
            "{} > {}",
            cost(i),
            cost(which)
        );
        // BCM-M: the predicted camera coordinates of the CAD points are the posed ones.
        let pred_s: Vec<Vec3> = scene.clone();
        let j = nearest_for_scene_coords(&gt, &set, &pts, &pred_s);
        let cost_m = |j: usize| {
            let p = gt.compose(&set[j]);
            pts.iter()
                .zip(&pred_s)
                .map(|(c, s)| (p.apply(c.as_dvec3()) - s.as_dvec3()).length())
                .sum::<f64>()
        };
        assert!(cost_m(j) <= cost_m(which) + 1e-6);
        // The symmetric rotation error of the chosen equivalent is 0 (to the precision of
        // acos near 1: about 1e-8 rad).
        let e = symmetric_rotation_error_deg(&want.r, &gt, &set);
        assert!(e < 1e-4, "{e}");
    }

    proptest! {
        #[test]
        fn picks_the_nearest_discrete_equivalent(
            which in 0usize..4, ax in prop::array::uniform3(-1.0f64..1.0), deg in -180.0f64..180.0,
            t in prop::array::uniform3(-0.2f64..0.2),
        ) {
            prop_assume!(DVec3::from(ax).length() > 0.1);
            check_picks(discrete(), which, ax, deg, t);
        }

        #[test]
        fn picks_the_nearest_continuous_equivalent(
            which in 0usize..315, ax in prop::array::uniform3(-1.0f64..1.0), deg in -180.0f64..180.0,
            t in prop::array::uniform3(-0.2f64..0.2),
        ) {
            prop_assume!(DVec3::from(ax).length() > 0.1);
            check_picks(continuous(), which, ax, deg, t);
        }
    }

    #[test]
    fn the_exact_equivalent_is_recovered_without_noise() {
        let set = training_set(&discrete());
        let pts = cloud();
        let gt = Pose::new(
            rot(DVec3::new(1.0, 2.0, 0.5), 70.0),
            DVec3::new(0.1, 0.0, 0.6),
        );
        for (k, s) in set.iter().enumerate() {
            let est = gt.compose(s);
            assert_eq!(nearest_to_pose(&gt, &set, &est, &pts), k);
        }
    }
}
