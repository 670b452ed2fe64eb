//! Average point-distance errors: ADD, ADD-S (exact nearest neighbours), ADD(-S), and the BOP
//! `ad` error.
//!
//! ADD-S is looked up in a **model frame**: `min_y ‖(R̄x + t̄) − (R̂y + t̂)‖ = min_y ‖x' − y‖` with
//! `x' = R̂ᵀ(R̄x + t̄ − t̂)`, which holds exactly when R̂ is orthonormal. So one index over the
//! untransformed model points ([`AddsIndex`]) serves every estimate of that model. Rotations read
//! from files are orthonormal only to their digits (YCB-Video ground truth to about 2e-6), and
//! there the identity is off by as much: for such a target the index's candidates (every point
//! within a factor of the model-frame nearest distance that bounds the distortion) are scored by
//! their camera-frame distance, which is what the BOP toolkit and DenseFusion compute.
//!
//! This module must never approximate a nearest neighbour: every ADD-S equals the exhaustive f64
//! computation ([`adds_brute_force`]) up to the rounding of a sum.

use glam::{DMat3, DVec3, Vec3};

use super::nn::{spatial_order, NnIndex};
use super::MetricsError;
use crate::pose::{orthonormality_error, Pose};

/// YCB-Video symmetric objects under the BOP convention (1-based obj_ids): 002_master_chef_can,
/// 024_bowl, 025_mug, 036_wood_block, 040_large_marker, 051_large_clamp, 052_extra_large_clamp,
/// 061_foam_brick.
pub const YCBV_BOP_SYMMETRIC_OBJ_IDS: [u32; 8] = [1, 13, 14, 16, 18, 19, 20, 21];
/// YCB-Video symmetric objects under the PoseCNN / DenseFusion / PVN3D ADD(-S) convention
/// (1-based obj_ids; PVN3D's `ycb_sym_cls_ids`): bowl, wood block, both clamps, foam brick.
pub const YCBV_POSECNN_SYMMETRIC_OBJ_IDS: [u32; 5] = [13, 16, 19, 20, 21];
/// LineMOD symmetric objects (BOP `symmetric_obj_ids`): 3 bowl, 7 cup, 10 eggbox, 11 glue.
/// DenseFusion / BiCo-Net / PVN3D treat only 10 and 11 as symmetric on LM.
pub const LM_SYMMETRIC_OBJ_IDS: [u32; 4] = [3, 7, 10, 11];
/// LineMOD-Occluded symmetric objects: 10 eggbox, 11 glue.
pub const LMO_SYMMETRIC_OBJ_IDS: [u32; 2] = [10, 11];

/// Up to this [`orthonormality_error`] (rounding of an exact rotation) the model-frame distance is
/// taken as it is; above it, each candidate's camera-frame distance is computed (see the module
/// doc), and where the distortion exceeds what the index's candidate lists cover (about 1e-5;
/// e.g. LM-O ground truth with det ≈ 1.014) the camera-frame path builds a tree over the posed
/// points for the call.
pub const ORTHONORMALITY_TOLERANCE: f64 = 1e-12;

/// The factor by which `r` can stretch one distance relative to another: `σ_max / σ_min` of `r`,
/// bounded from `E = r rᵀ − I` (σ² lies within `1 ± ‖E‖₂`, and `‖E‖₂ ≤ 3 max|E_ij|`), with a
/// rounding margin. `None` when the bound exceeds [`nn::MAX_FACTOR`](super::nn::MAX_FACTOR).
fn distortion_factor(r: &DMat3) -> Option<f64> {
    let e = 3.0 * orthonormality_error(r);
    // NaN fails this test too.
    if e.is_nan() || e >= 0.5 {
        return None;
    }
    let f = ((1.0 + e) / (1.0 - e)).sqrt() * (1.0 + 1e-12);
    (f <= super::nn::MAX_FACTOR).then_some(f)
}

/// True when `obj_id` is in `symmetric_ids` (one of the `*_SYMMETRIC_OBJ_IDS` lists).
pub fn is_symmetric_in(symmetric_ids: &[u32], obj_id: u32) -> bool {
    symmetric_ids.contains(&obj_id)
}

/// Which point set is queried against which in ADD-S.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AddsDirection {
    /// For each GT-posed point, the nearest estimate-posed point: the YCB-Video toolbox
    /// (`KDTreeSearcher` on the estimate), PVN3D's `cal_adds_dis` and the BOP `adi`. Default.
    #[default]
    GtToEst,
    /// For each estimate-posed point, the nearest GT-posed point: DenseFusion / BiCo-Net
    /// `eval_*.py` (their custom KNN).
    EstToGt,
}

/// ADD: mean over the model points `x` of `‖(R̂x + t̂) − (R̄x + t̄)‖`, metres, in f64.
///
/// `points` are model-frame metres. Returns NaN for an empty point set (a failure for every
/// summary function). The rotations are used as given (no projection).
pub fn add(points: &[Vec3], est: &Pose, gt: &Pose) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    let sum: f64 = points
        .iter()
        .map(|p| {
            let x = p.as_dvec3();
            (est.apply(x) - gt.apply(x)).length()
        })
        .sum();
    sum / points.len() as f64
}

/// The largest point displacement `max_x ‖(R̂x + t̂) − (R̄x + t̄)‖`, metres: MSSD with the
/// identity as the only symmetry. NaN for an empty point set.
pub fn max_distance(points: &[Vec3], est: &Pose, gt: &Pose) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    points
        .iter()
        .map(|p| {
            let x = p.as_dvec3();
            (est.apply(x) - gt.apply(x)).length_squared()
        })
        .fold(0.0f64, f64::max)
        .sqrt()
}

/// ADD-S by exhaustive search, f64, camera frame: the reference that [`AddsIndex`] is tested
/// against. O(n²): use it only for small point sets. NaN for an empty point set.
pub fn adds_brute_force(points: &[Vec3], est: &Pose, gt: &Pose, dir: AddsDirection) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    let (from, to) = match dir {
        AddsDirection::GtToEst => (gt, est),
        AddsDirection::EstToGt => (est, gt),
    };
    let targets: Vec<DVec3> = points.iter().map(|p| to.apply(p.as_dvec3())).collect();
    let sum: f64 = points
        .iter()
        .map(|p| {
            let q = from.apply(p.as_dvec3());
            targets
                .iter()
                .map(|y| (q - *y).length_squared())
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .sum();
    sum / points.len() as f64
}

/// An exact nearest-neighbour index over one model's untransformed points, built once and reused
/// for every estimate of that model (what scoring many estimates uses). `Send + Sync`: share it
/// across threads.
///
/// Queries are answered from a uniform grid of precomputed candidate lists (one short f64 scan
/// per query), or, outside the grid, by a k-d tree whose f32 answer is re-examined in f64. Both
/// give the exhaustive f64 nearest distance, so ADD-S equals [`adds_brute_force`] up to the
/// rounding of the sum (the model-frame mapping and the summation order differ).
///
/// The points are stored in a spatial (Morton) order, not the input order: means over them are
/// unaffected, and consecutive queries then touch neighbouring cells.
#[derive(Debug)]
pub struct AddsIndex {
    nn: NnIndex,
}

fn check_points(points: &[DVec3]) -> Result<(), MetricsError> {
    if points.is_empty() {
        return Err(MetricsError::EmptyPoints { what: "points" });
    }
    if let Some(index) = points.iter().position(|p| !p.is_finite()) {
        return Err(MetricsError::NonFinitePoint {
            what: "points",
            index,
        });
    }
    Ok(())
}

impl AddsIndex {
    /// Builds the index over model-frame points (metres): a k-d tree and a candidate grid (about
    /// a few tens of bytes per grid cell; a few megabytes for 2,620 points). Fails on an empty
    /// set or a non-finite coordinate.
    pub fn new(points: &[Vec3]) -> Result<Self, MetricsError> {
        let dpoints: Vec<DVec3> = points.iter().map(|p| p.as_dvec3()).collect();
        Self::from_f64(&dpoints)
    }

    /// [`Self::new`] over f64 points (metres): what scoring uses, so that a model in millimetres
    /// is scaled to metres exactly rather than by an f32 `1e-3` (see
    /// [`crate::eval::metric_points`]).
    pub fn from_f64(dpoints: &[DVec3]) -> Result<Self, MetricsError> {
        Self::from_f64_with(dpoints, true)
    }

    /// [`Self::from_f64`], with the nearest-neighbour grid only when `with_grid`: without it
    /// every query goes to the k-d tree, which costs more per query but nothing to build (worth
    /// it for an index that answers few queries). The points keep the same order, so every
    /// error is the same bit for bit either way.
    pub fn from_f64_with(dpoints: &[DVec3], with_grid: bool) -> Result<Self, MetricsError> {
        check_points(dpoints)?;
        let order = spatial_order(dpoints);
        let sorted = order.iter().map(|&i| dpoints[i]).collect();
        Ok(Self {
            nn: NnIndex::new(sorted, with_grid)?,
        })
    }

    /// Whether queries can use the nearest-neighbour grid.
    pub fn has_grid(&self) -> bool {
        self.nn.has_grid()
    }

    /// The tree alone, for a single query (the grid would cost more than it saves).
    fn new_tree_only(points: &[Vec3]) -> Result<Self, MetricsError> {
        let dpoints: Vec<DVec3> = points.iter().map(|p| p.as_dvec3()).collect();
        check_points(&dpoints)?;
        Ok(Self {
            nn: NnIndex::new(dpoints, false)?,
        })
    }

    /// Number of model points.
    pub fn len(&self) -> usize {
        self.nn.points().len()
    }

    /// Always false (construction rejects an empty set); present for API symmetry with `len`.
    pub fn is_empty(&self) -> bool {
        self.nn.points().is_empty()
    }

    /// The model points, metres, f64, in the index's spatial order (not the input order).
    pub fn points(&self) -> &[DVec3] {
        self.nn.points()
    }

    /// ADD over the indexed points, metres (see [`add`]).
    pub fn add(&self, est: &Pose, gt: &Pose) -> f64 {
        let points = self.points();
        let sum: f64 = points
            .iter()
            .map(|x| (est.apply(*x) - gt.apply(*x)).length())
            .sum();
        sum / points.len() as f64
    }

    /// ADD-S, metres: the mean over the source-posed points of the distance to the nearest
    /// target-posed point; `GtToEst` takes the GT as the source (YCB-Video toolbox).
    ///
    /// Frames: the source points are mapped into the *target's* model frame,
    /// `x' = R_t⁻¹(R_s x + t_s − t_t)`, and queried against the prebuilt index. Where the target
    /// rotation R_t is orthonormal to rounding ([`ORTHONORMALITY_TOLERANCE`]) the model-frame
    /// distance is the answer (the source rotation may be anything). Otherwise the nearest point
    /// is taken by the camera-frame distance `‖(R_s x + t_s) − (R_t y + t_t)‖` among the index's
    /// candidates around x', which hold it whenever R_t is orthonormal to about 1e-5 (real
    /// ground truth and estimates read from a CSV); beyond that (e.g. LM-O ground truth with
    /// det ≈ 1.014 as the target of `EstToGt`) a tree over the target-posed points is built for
    /// this call. Either way raw non-orthonormal matrices give the number that DenseFusion's and
    /// the BOP toolkit's camera-frame code give. Returns NaN if a pose is non-finite.
    pub fn adds(&self, est: &Pose, gt: &Pose, dir: AddsDirection) -> f64 {
        self.add_and_adds(est, gt, dir).1
    }

    /// ADD and ADD-S (direction `dir`) in one pass over the points, metres: `(add, adds)`, equal
    /// to [`AddsIndex::add`] and [`AddsIndex::adds`]. Both NaN if a pose is non-finite.
    pub fn add_and_adds(&self, est: &Pose, gt: &Pose, dir: AddsDirection) -> (f64, f64) {
        if !est.is_finite() || !gt.is_finite() {
            return (f64::NAN, f64::NAN);
        }
        let (source, target) = match dir {
            AddsDirection::GtToEst => (gt, est),
            AddsDirection::EstToGt => (est, gt),
        };
        let points = self.points();
        let n = points.len() as f64;
        if orthonormality_error(&target.r) > ORTHONORMALITY_TOLERANCE {
            return match distortion_factor(&target.r) {
                Some(factor) => self.add_and_adds_near_orthonormal(est, gt, source, target, factor),
                None => (self.add(est, gt), self.adds_camera_frame(source, target)),
            };
        }
        let rt: DMat3 = target.r.transpose();
        let a = rt * source.r;
        let b = rt * (source.t - target.t);
        let dr = est.r - gt.r;
        let dt = est.t - gt.t;
        let (mut sum_add, mut sum_adds) = (0.0f64, 0.0f64);
        for x in points {
            sum_add += (dr * *x + dt).length();
            sum_adds += self.nn.nearest_sq(a * *x + b).sqrt();
        }
        (sum_add / n, sum_adds / n)
    }

    /// [`Self::add_and_adds`] for a target rotation that is orthonormal only to `factor`
    /// ([`distortion_factor`]): candidates by the model frame, distances in the camera frame.
    fn add_and_adds_near_orthonormal(
        &self,
        est: &Pose,
        gt: &Pose,
        source: &Pose,
        target: &Pose,
        factor: f64,
    ) -> (f64, f64) {
        let inv = target.r.inverse();
        let points = self.points();
        let n = points.len() as f64;
        let dr = est.r - gt.r;
        let dt = est.t - gt.t;
        let mut scratch = Vec::new();
        let (mut sum_add, mut sum_adds) = (0.0f64, 0.0f64);
        for x in points {
            sum_add += (dr * *x + dt).length();
            let p = source.apply(*x);
            let q = inv * (p - target.t);
            let d_sq = self.nn.nearest_sq_by(
                q,
                factor,
                |y| (p - target.apply(y)).length_squared(),
                &mut scratch,
            );
            sum_adds += d_sq.sqrt();
        }
        (sum_add / n, sum_adds / n)
    }

    fn adds_camera_frame(&self, source: &Pose, target: &Pose) -> f64 {
        let points = self.points();
        let posed: Vec<DVec3> = points.iter().map(|x| target.apply(*x)).collect();
        let Ok(nn) = NnIndex::new(posed, false) else {
            return f64::NAN;
        };
        let sum: f64 = points
            .iter()
            .map(|x| nn.nearest_sq_tree(source.apply(*x)).sqrt())
            .sum();
        sum / points.len() as f64
    }

    /// ADD(-S): ADD-S in direction `dir` when `symmetric`, ADD otherwise, metres.
    pub fn add_or_adds(&self, symmetric: bool, est: &Pose, gt: &Pose, dir: AddsDirection) -> f64 {
        if symmetric {
            self.adds(est, gt, dir)
        } else {
            self.add(est, gt)
        }
    }
}

/// ADD-S, metres, building the tree for this one call (see [`AddsIndex::adds`] for the frames and
/// the non-orthonormal fallback). For many estimates of one model build an [`AddsIndex`] once.
/// NaN for an empty point set or a non-finite point.
pub fn adds(points: &[Vec3], est: &Pose, gt: &Pose, dir: AddsDirection) -> f64 {
    match AddsIndex::new_tree_only(points) {
        Ok(index) => index.adds(est, gt, dir),
        Err(_) => f64::NAN,
    }
}

/// ADD(-S), metres: ADD-S (direction `dir`) when `symmetric`, ADD otherwise. Decide `symmetric`
/// with [`is_symmetric_in`] and the list of the convention being reproduced.
pub fn add_or_adds(
    symmetric: bool,
    points: &[Vec3],
    est: &Pose,
    gt: &Pose,
    dir: AddsDirection,
) -> f64 {
    if symmetric {
        adds(points, est, gt, dir)
    } else {
        add(points, est, gt)
    }
}

/// The BOP toolkit's `ad` error, metres: ADI (ADD-S, GT → estimate) for symmetric objects, ADD
/// otherwise, and `+∞` when the bounding spheres do not overlap (`‖t̂ − t̄‖ ≥ diameter`), the
/// shortcut of `eval_calc_errors.py`. The scorer then divides by the diameter and thresholds at
/// 0.1 (use [`super::add_below_fraction_of_diameter`]).
pub fn ad_bop(index: &AddsIndex, diameter: f64, symmetric: bool, est: &Pose, gt: &Pose) -> f64 {
    if (est.t - gt.t).length() >= diameter {
        return f64::INFINITY;
    }
    index.add_or_adds(symmetric, est, gt, AddsDirection::GtToEst)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    pub(crate) fn random_cloud(n: usize, seed: u64, scale: f32) -> Vec<Vec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                Vec3::new(
                    rng.random_range(-scale..scale),
                    rng.random_range(-scale..scale),
                    rng.random_range(-scale..scale),
                )
            })
            .collect()
    }

    /// `n` points on a can-like cylinder surface (r = 5 cm, h = 14 cm), metres.
    pub(crate) fn can_cloud(n: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let a: f32 = rng.random_range(0.0..std::f32::consts::TAU);
                let z: f32 = rng.random_range(-0.07..0.07);
                Vec3::new(0.05 * a.cos(), 0.05 * a.sin(), z)
            })
            .collect()
    }

    fn rot_strategy() -> impl Strategy<Value = DMat3> {
        (
            -1.0f64..1.0,
            -1.0f64..1.0,
            -1.0f64..1.0,
            0.0f64..std::f64::consts::PI,
        )
            .prop_filter("axis non-zero", |(x, y, z, _)| x * x + y * y + z * z > 1e-3)
            .prop_map(|(x, y, z, a)| DMat3::from_axis_angle(DVec3::new(x, y, z).normalize(), a))
    }

    pub(crate) fn pose_strategy() -> impl Strategy<Value = Pose> {
        (rot_strategy(), -0.3f64..0.3, -0.3f64..0.3, 0.3f64..1.5)
            .prop_map(|(r, x, y, z)| Pose::new(r, DVec3::new(x, y, z)))
    }

    /// A regular k-gon prism about the axis (0,0,1) through `offset`: several rings, each closed
    /// under rotation by 2π/k, so the point set is exactly symmetric (up to f32 rounding).
    fn prism(k: usize, offset: DVec3) -> Vec<Vec3> {
        let mut pts = Vec::new();
        let rings = [(0.05, -0.04, 0.1), (0.03, 0.0, 0.7), (0.045, 0.035, 1.9)];
        for (r, z, phase) in rings {
            for i in 0..k {
                let a = phase + 2.0 * std::f64::consts::PI * i as f64 / k as f64;
                pts.push((offset + DVec3::new(r * a.cos(), r * a.sin(), z)).as_vec3());
            }
        }
        pts
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn zero_at_ground_truth(gt in pose_strategy(), seed in 0u64..1000) {
            let pts = random_cloud(200, seed, 0.1);
            prop_assert!(add(&pts, &gt, &gt) == 0.0);
            prop_assert!(adds(&pts, &gt, &gt, AddsDirection::GtToEst) < 1e-9);
            prop_assert!(adds(&pts, &gt, &gt, AddsDirection::EstToGt) < 1e-9);
            prop_assert!(max_distance(&pts, &gt, &gt) == 0.0);
        }

        #[test]
        fn adds_at_most_add(gt in pose_strategy(), est in pose_strategy(), seed in 0u64..1000) {
            let pts = random_cloud(300, seed, 0.08);
            let a = add(&pts, &est, &gt);
            for dir in [AddsDirection::GtToEst, AddsDirection::EstToGt] {
                let s = adds(&pts, &est, &gt, dir);
                prop_assert!(s <= a + 1e-9, "ADD-S {} > ADD {}", s, a);
            }
            prop_assert!(a <= max_distance(&pts, &est, &gt) + 1e-12);
        }

        #[test]
        fn index_matches_brute_force(gt in pose_strategy(), est in pose_strategy(),
                                     seed in 0u64..1000, n in 1usize..400) {
            let pts = random_cloud(n, seed, 0.1);
            let index = AddsIndex::new(&pts).unwrap();
            for dir in [AddsDirection::GtToEst, AddsDirection::EstToGt] {
                let fast = index.adds(&est, &gt, dir);
                let slow = adds_brute_force(&pts, &est, &gt, dir);
                // Exact up to rounding: only the frame of the subtraction and the sum order differ.
                prop_assert!((fast - slow).abs() < 1e-12, "{:?}: {} vs {}", dir, fast, slow);
                prop_assert!((adds(&pts, &est, &gt, dir) - slow).abs() < 1e-12);
                let (a, s) = index.add_and_adds(&est, &gt, dir);
                prop_assert!((s - fast).abs() < 1e-15 && (a - index.add(&est, &gt)).abs() < 1e-15);
            }
            prop_assert!((index.add(&est, &gt) - add(&pts, &est, &gt)).abs() < 1e-12);
        }

        /// Near-correct estimates (the common case in scoring: queries land in the grid) on a
        /// surface sample like a YCB-Video `points.xyz` (1,000 points to keep the O(n²)
        /// reference fast).
        #[test]
        fn index_matches_brute_force_near_gt(gt in pose_strategy(), seed in 0u64..1000,
                                             angle in 0.0f64..0.3,
                                             off in proptest::array::uniform3(-0.03f64..0.03)) {
            let pts = can_cloud(1000, seed);
            let delta = Pose::from_axis_angle(DVec3::new(0.3, -0.5, 0.8), angle);
            let mut est = gt.compose(&delta);
            est.t += DVec3::from_array(off);
            let index = AddsIndex::new(&pts).unwrap();
            for dir in [AddsDirection::GtToEst, AddsDirection::EstToGt] {
                let fast = index.adds(&est, &gt, dir);
                let slow = adds_brute_force(&pts, &est, &gt, dir);
                prop_assert!((fast - slow).abs() < 1e-12, "{:?}: {} vs {}", dir, fast, slow);
            }
        }

        /// A target rotation orthonormal only to its digits (as real ground truth and CSV
        /// estimates are, to about 1e-6) gives the camera-frame ADD-S of the raw matrices, not the
        /// model-frame value, which is off by about as much.
        #[test]
        fn nearly_orthonormal_target_is_exact(gt in pose_strategy(), est in pose_strategy(),
                                              seed in 0u64..1000,
                                              e in proptest::array::uniform9(-1.5e-7f64..1.5e-7),
                                              scale in prop_oneof![Just(1.0f64), Just(20.0)]) {
            // Entries off by up to 1.5e-7 (an orthonormality error under 1e-6, where the
            // model-frame shortcut alone was taken before) or 3e-6.
            let pts = random_cloud(150, seed, 0.1);
            let bend = crate::pose::mat3_from_row_major(&e) * scale;
            let index = AddsIndex::new(&pts).unwrap();
            for dir in [AddsDirection::GtToEst, AddsDirection::EstToGt] {
                let (mut e2, mut g2) = (est, gt);
                match dir {
                    AddsDirection::GtToEst => e2.r = est.r + bend,
                    AddsDirection::EstToGt => g2.r = gt.r + bend,
                }
                let fast = index.adds(&e2, &g2, dir);
                let slow = adds_brute_force(&pts, &e2, &g2, dir);
                prop_assert!((fast - slow).abs() <= 1e-15 * (1.0 + slow) * 150.0,
                             "{:?}: {} vs {}", dir, fast, slow);
            }
        }

        /// A non-orthonormal *source* rotation keeps the fast model-frame path (only the target
        /// is inverted) and still equals brute force on the raw matrices.
        #[test]
        fn non_orthonormal_source_stays_exact(gt in pose_strategy(), est in pose_strategy(),
                                              seed in 0u64..1000,
                                              e in proptest::array::uniform9(-0.02f64..0.02)) {
            let pts = random_cloud(150, seed, 0.1);
            let mut bent_gt = gt;
            bent_gt.r = gt.r * 1.014 + crate::pose::mat3_from_row_major(&e);
            let index = AddsIndex::new(&pts).unwrap();
            let fast = index.adds(&est, &bent_gt, AddsDirection::GtToEst);
            let slow = adds_brute_force(&pts, &est, &bent_gt, AddsDirection::GtToEst);
            prop_assert!((fast - slow).abs() < 1e-12, "{} vs {}", fast, slow);
        }

        #[test]
        fn non_orthonormal_takes_exact_path(gt in pose_strategy(), est in pose_strategy(),
                                            seed in 0u64..1000,
                                            e in proptest::array::uniform9(-0.02f64..0.02)) {
            // A sheared, scaled "rotation" as in LM-O GT: the model-frame trick would be wrong,
            // the camera-frame path must still agree with brute force on the raw matrices.
            let pts = random_cloud(150, seed, 0.1);
            let mut bent_est = est;
            bent_est.r = est.r * 1.01 + crate::pose::mat3_from_row_major(&e);
            let mut bent_gt = gt;
            bent_gt.r = gt.r * 0.99 - crate::pose::mat3_from_row_major(&e);
            let index = AddsIndex::new(&pts).unwrap();
            for dir in [AddsDirection::GtToEst, AddsDirection::EstToGt] {
                let fast = index.adds(&bent_est, &bent_gt, dir);
                let slow = adds_brute_force(&pts, &bent_est, &bent_gt, dir);
                prop_assert!((fast - slow).abs() < 1e-12, "{:?}: {} vs {}", dir, fast, slow);
                let (a, s) = index.add_and_adds(&bent_est, &bent_gt, dir);
                prop_assert!(s == fast && (a - add(&pts, &bent_est, &bent_gt)).abs() < 1e-12);
            }
        }

        #[test]
        fn adds_invariant_under_model_symmetry(gt in pose_strategy(), est in pose_strategy(),
                                               k in 3usize..12, m in 1usize..11,
                                               ox in -0.02f64..0.02, oy in -0.02f64..0.02) {
            let offset = DVec3::new(ox, oy, 0.0);
            let pts = prism(k, offset);
            let r = DMat3::from_rotation_z(2.0 * std::f64::consts::PI * (m % k) as f64 / k as f64);
            let sym = Pose::new(r, offset - r * offset);
            let est_sym = est.compose(&sym);
            let index = AddsIndex::new(&pts).unwrap();
            for dir in [AddsDirection::GtToEst, AddsDirection::EstToGt] {
                let a = index.adds(&est, &gt, dir);
                let b = index.adds(&est_sym, &gt, dir);
                prop_assert!((a - b).abs() < 1e-6, "{:?}: {} vs {}", dir, a, b);
            }
            // ... and ADD-S of GT∘S against GT is zero, while ADD is not (for m ≠ 0 mod k).
            let gt_sym = gt.compose(&sym);
            prop_assert!(index.adds(&gt_sym, &gt, AddsDirection::GtToEst) < 1e-6);
            if m % k != 0 {
                prop_assert!(index.add(&gt_sym, &gt) > 1e-3);
            }
        }
    }

    #[test]
    fn add_of_a_pure_translation_is_its_length() {
        let pts = random_cloud(50, 3, 0.1);
        let gt = Pose::from_translation(DVec3::new(0.0, 0.0, 1.0));
        let est = Pose::from_translation(DVec3::new(0.003, -0.004, 1.0));
        assert!((add(&pts, &est, &gt) - 0.005).abs() < 1e-15);
        assert!((max_distance(&pts, &est, &gt) - 0.005).abs() < 1e-15);
        // Two points: ADD-S of a shift that swaps them is 0, ADD is their distance.
        let two = [Vec3::new(-0.01, 0.0, 0.0), Vec3::new(0.01, 0.0, 0.0)];
        let swap = Pose::from_translation(DVec3::new(0.02, 0.0, 1.0));
        assert!((add(&two, &swap, &gt) - 0.02).abs() < 1e-12);
        // GT→est: GT points at ±0.01, est points at 0.01, 0.03: distances 0.02 and 0.
        assert!((adds(&two, &swap, &gt, AddsDirection::GtToEst) - 0.01).abs() < 1e-9);
        assert!((adds(&two, &swap, &gt, AddsDirection::EstToGt) - 0.01).abs() < 1e-9);
    }

    #[test]
    fn directions_differ_on_asymmetric_sets() {
        // A cloud and a shifted pose: GT→est and est→GT averages are in general different, so
        // the direction argument is wired through (not silently ignored).
        let mut pts = random_cloud(60, 9, 0.05);
        pts.push(Vec3::new(0.3, 0.0, 0.0));
        let gt = Pose::from_translation(DVec3::new(0.0, 0.0, 1.0));
        let est = Pose::new(DMat3::from_rotation_y(0.4), DVec3::new(0.01, 0.0, 1.02));
        let a = adds(&pts, &est, &gt, AddsDirection::GtToEst);
        let b = adds(&pts, &est, &gt, AddsDirection::EstToGt);
        assert!((a - adds_brute_force(&pts, &est, &gt, AddsDirection::GtToEst)).abs() < 1e-9);
        assert!((b - adds_brute_force(&pts, &est, &gt, AddsDirection::EstToGt)).abs() < 1e-9);
        assert!((a - b).abs() > 1e-5, "{a} vs {b}");
    }

    #[test]
    fn bad_point_sets() {
        assert!(matches!(
            AddsIndex::new(&[]),
            Err(MetricsError::EmptyPoints { .. })
        ));
        assert!(matches!(
            AddsIndex::new(&[Vec3::ZERO, Vec3::new(f32::NAN, 0.0, 0.0)]),
            Err(MetricsError::NonFinitePoint { index: 1, .. })
        ));
        let p = Pose::IDENTITY;
        assert!(add(&[], &p, &p).is_nan());
        assert!(adds(&[], &p, &p, AddsDirection::GtToEst).is_nan());
        let bad = Pose::from_translation(DVec3::new(f64::NAN, 0.0, 0.0));
        assert!(adds(&[Vec3::ZERO], &bad, &p, AddsDirection::GtToEst).is_nan());
        fn assert_sync<T: Send + Sync>() {}
        assert_sync::<AddsIndex>();
    }

    #[test]
    fn symmetric_lists_and_ad_shortcut() {
        assert!(is_symmetric_in(&YCBV_BOP_SYMMETRIC_OBJ_IDS, 1));
        assert!(!is_symmetric_in(&YCBV_POSECNN_SYMMETRIC_OBJ_IDS, 1));
        assert!(is_symmetric_in(&LMO_SYMMETRIC_OBJ_IDS, 11));
        assert!(!is_symmetric_in(&LM_SYMMETRIC_OBJ_IDS, 1));
        let pts = random_cloud(40, 1, 0.05);
        let index = AddsIndex::new(&pts).unwrap();
        let gt = Pose::from_translation(DVec3::new(0.0, 0.0, 1.0));
        let far = Pose::from_translation(DVec3::new(0.1, 0.0, 1.0));
        assert_eq!(ad_bop(&index, 0.1, false, &far, &gt), f64::INFINITY);
        assert!((ad_bop(&index, 0.1001, false, &far, &gt) - 0.1).abs() < 1e-12);
    }
}
