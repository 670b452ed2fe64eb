//! Rigid transforms, rotations and quaternions: the pose language of bico.
//!
//! A [`Pose`] maps model coordinates to camera coordinates, `x_cam = R x_model + t`, with `t` in
//! **metres** and OpenCV camera axes (x right, y down, z forward). Millimetres never appear here:
//! [`Pose::from_bop`] and [`Pose::to_bop`] are the only doors to the BOP file convention.
//!
//! Precision: poses, rotation averaging and projection to SO(3) are computed in **f64** (a pose is
//! small and these are the numbers that metrics and files see). Hot loops over many points
//! (rendering, the solver, the network) use the **f32** [`Pose32`], obtained with [`Pose::to_f32`].
//!
//! This module must never silently turn a non-finite input into a pose: functions that can see
//! user data return a [`PoseError`].

use glam::{DMat3, DQuat, DVec3, Mat3, Vec3};
use nalgebra::{Matrix3, Matrix4, SymmetricEigen};

/// Errors of pose construction and rotation averaging.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum PoseError {
    /// A rotation or translation entry is NaN or infinite.
    #[error("pose has a non-finite entry ({what})")]
    NonFinite {
        /// Which part was non-finite: "R" or "t".
        what: &'static str,
    },
    /// An average of zero rotations was asked for.
    #[error("cannot average an empty set of rotations")]
    Empty,
    /// The weights of a weighted average are unusable (negative, non-finite or all zero).
    #[error("rotation-average weights must be finite, non-negative and not all zero")]
    BadWeights,
    /// A matrix is too far from a rotation to be projected meaningfully (e.g. rank-deficient).
    #[error("matrix is degenerate (rank < 2); it cannot be projected to SO(3)")]
    Degenerate,
}

/// A rigid transform in f64: rotation `r` (ideally in SO(3)) and translation `t` in metres.
///
/// `r` is kept exactly as given: a pose read from a file whose rotation is slightly
/// non-orthonormal (LM-O has det up to 1.014) stays that way until [`Pose::projected`] is called,
/// so that metrics can be computed on the published numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rotation, model to camera.
    pub r: DMat3,
    /// Translation in metres.
    pub t: DVec3,
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose {
        r: DMat3::IDENTITY,
        t: DVec3::ZERO,
    };

    /// A pose from a rotation and a translation (metres). No check is made; see [`Pose::try_new`].
    pub fn new(r: DMat3, t: DVec3) -> Self {
        Self { r, t }
    }

    /// A pose from a rotation and a translation (metres), rejecting NaN and infinite entries.
    pub fn try_new(r: DMat3, t: DVec3) -> Result<Self, PoseError> {
        if !r.is_finite() {
            return Err(PoseError::NonFinite { what: "R" });
        }
        if !t.is_finite() {
            return Err(PoseError::NonFinite { what: "t" });
        }
        Ok(Self { r, t })
    }

    /// A pure translation (metres).
    pub fn from_translation(t: DVec3) -> Self {
        Self {
            r: DMat3::IDENTITY,
            t,
        }
    }

    /// A pure rotation about `axis` (need not be normalised) by `angle` radians.
    pub fn from_axis_angle(axis: DVec3, angle: f64) -> Self {
        Self {
            r: DMat3::from_axis_angle(axis.normalize(), angle),
            t: DVec3::ZERO,
        }
    }

    /// `self ∘ other`: first apply `other`, then `self`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }

    /// The inverse transform. Uses the transpose, so it is exact only for rotations in SO(3);
    /// call [`Pose::projected`] first for a near-rotation.
    pub fn inverse(&self) -> Pose {
        let rt = self.r.transpose();
        Pose {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// Applies the transform to a point: `R p + t`.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.r * p + self.t
    }

    /// Applies the rotation only (for directions and normals).
    pub fn rotate(&self, v: DVec3) -> DVec3 {
        self.r * v
    }

    /// True when every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.r.is_finite() && self.t.is_finite()
    }

    /// Max-norm of `R Rᵀ − I`: 0 for an exact rotation.
    pub fn orthonormality_error(&self) -> f64 {
        orthonormality_error(&self.r)
    }

    /// The same pose with its rotation replaced by the nearest rotation in SO(3) (Frobenius norm).
    pub fn projected(&self) -> Result<Pose, PoseError> {
        Ok(Pose {
            r: project_to_so3(&self.r)?,
            t: self.t,
        })
    }

    /// The f32 copy used by hot loops.
    pub fn to_f32(&self) -> Pose32 {
        Pose32 {
            r: self.r.as_mat3(),
            t: self.t.as_vec3(),
        }
    }

    /// A pose from the BOP file convention: `r_row_major` is `cam_R_m2c` (9 numbers, row-major),
    /// `t_mm` is `cam_t_m2c` in millimetres. The rotation is kept verbatim (not projected).
    /// The millimetres are divided by 1000 (correctly rounded, unlike a product with the inexact
    /// `1e-3`), so that [`Pose::to_bop`] gives back the very numbers [`Pose::to_bop`] wrote: a
    /// writer that reads a scene's JSON and rewrites it (a resumed generation run) keeps its bytes.
    ///
    /// ```
    /// use bico_dataset::Pose;
    ///
    /// // One `scene_gt.json` entry: a quarter turn about z, half a metre ahead.
    /// let r = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    /// let p = Pose::from_bop(&r, &[10.0, -20.0, 500.0]).unwrap();
    /// assert!((p.t - glam::DVec3::new(0.01, -0.02, 0.5)).length() < 1e-12);
    /// // x of the model points along y of the camera.
    /// let y = p.rotate(glam::DVec3::X);
    /// assert!((y - glam::DVec3::Y).length() < 1e-12);
    /// assert_eq!(p.to_bop().1, [10.0, -20.0, 500.0]);
    /// ```
    pub fn from_bop(r_row_major: &[f64; 9], t_mm: &[f64; 3]) -> Result<Pose, PoseError> {
        let r = mat3_from_row_major(r_row_major);
        let t = DVec3::from_array(*t_mm) / 1e3;
        Pose::try_new(r, t)
    }

    /// The BOP file convention: (`cam_R_m2c` row-major, `cam_t_m2c` in millimetres).
    pub fn to_bop(&self) -> ([f64; 9], [f64; 3]) {
        (mat3_to_row_major(&self.r), (self.t * 1e3).to_array())
    }

    /// The 4×4 homogeneous matrix, row-major, translation in metres.
    pub fn to_row_major_4x4(&self) -> [f64; 16] {
        let r = mat3_to_row_major(&self.r);
        [
            r[0], r[1], r[2], self.t.x, r[3], r[4], r[5], self.t.y, r[6], r[7], r[8], self.t.z,
            0.0, 0.0, 0.0, 1.0,
        ]
    }

    /// From a 4×4 homogeneous matrix, row-major, translation in metres. The last row is ignored.
    pub fn from_row_major_4x4(m: &[f64; 16]) -> Result<Pose, PoseError> {
        let r = mat3_from_row_major(&[m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]]);
        Pose::try_new(r, DVec3::new(m[3], m[7], m[11]))
    }
}

impl std::ops::Mul for Pose {
    type Output = Pose;
    fn mul(self, rhs: Pose) -> Pose {
        self.compose(&rhs)
    }
}

/// An f32 rigid transform for hot loops over points. Same convention as [`Pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose32 {
    /// Rotation.
    pub r: Mat3,
    /// Translation in metres.
    pub t: Vec3,
}

impl Default for Pose32 {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose32 {
    /// The identity transform.
    pub const IDENTITY: Pose32 = Pose32 {
        r: Mat3::IDENTITY,
        t: Vec3::ZERO,
    };

    /// A pose from an f32 rotation and translation (metres).
    pub fn new(r: Mat3, t: Vec3) -> Self {
        Self { r, t }
    }

    /// `R p + t`.
    #[inline]
    pub fn apply(&self, p: Vec3) -> Vec3 {
        self.r * p + self.t
    }

    /// `self ∘ other`.
    pub fn compose(&self, other: &Pose32) -> Pose32 {
        Pose32 {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }

    /// Inverse via the transpose (exact for rotations).
    pub fn inverse(&self) -> Pose32 {
        let rt = self.r.transpose();
        Pose32 {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// The f64 copy.
    pub fn to_f64(&self) -> Pose {
        Pose {
            r: self.r.as_dmat3(),
            t: self.t.as_dvec3(),
        }
    }

    /// True when every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.r.is_finite() && self.t.is_finite()
    }
}

/// A 3×3 matrix from 9 numbers in row-major order (the BOP and OpenCV layout).
pub fn mat3_from_row_major(m: &[f64; 9]) -> DMat3 {
    // glam is column-major: transpose the row-major array read as columns.
    DMat3::from_cols_array(m).transpose()
}

/// The 9 numbers of a 3×3 matrix in row-major order.
pub fn mat3_to_row_major(m: &DMat3) -> [f64; 9] {
    m.transpose().to_cols_array()
}

/// Max-norm of `M Mᵀ − I`.
pub fn orthonormality_error(m: &DMat3) -> f64 {
    let e = *m * m.transpose() - DMat3::IDENTITY;
    e.to_cols_array()
        .iter()
        .fold(0.0f64, |acc, v| acc.max(v.abs()))
}

fn to_na(m: &DMat3) -> Matrix3<f64> {
    Matrix3::from_column_slice(&m.to_cols_array())
}

fn from_na(m: &Matrix3<f64>) -> DMat3 {
    DMat3::from_cols_slice(m.as_slice())
}

/// The rotation nearest to `m` in the Frobenius norm: `U diag(1, 1, det(U Vᵀ)) Vᵀ` from the SVD
/// `m = U Σ Vᵀ`. Works for any matrix of rank ≥ 2; returns [`PoseError::Degenerate`] below that
/// and [`PoseError::NonFinite`] for NaN input.
pub fn project_to_so3(m: &DMat3) -> Result<DMat3, PoseError> {
    if !m.is_finite() {
        return Err(PoseError::NonFinite { what: "R" });
    }
    let svd = to_na(m).svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(PoseError::Degenerate);
    };
    let mut s = svd.singular_values;
    s.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
    if s[1].is_nan() || s[1] <= 1e-12 * s[0].max(1e-300) {
        return Err(PoseError::Degenerate);
    }
    let d = (u * v_t).determinant().signum();
    let corr = Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d));
    Ok(from_na(&(u * corr * v_t)))
}

/// The geodesic distance between two rotations in radians, in [0, π]: the angle of `Aᵀ B`.
/// Computed with `atan2(sin, cos)` so it stays accurate near 0 and π.
pub fn geodesic_angle(a: &DMat3, b: &DMat3) -> f64 {
    let m = a.transpose() * *b;
    let cos = (m.x_axis.x + m.y_axis.y + m.z_axis.z - 1.0) * 0.5;
    // The vee of the skew part, 2 sin(θ) · axis.
    let w = DVec3::new(
        m.y_axis.z - m.z_axis.y,
        m.z_axis.x - m.x_axis.z,
        m.x_axis.y - m.y_axis.x,
    );
    let sin = 0.5 * w.length();
    sin.atan2(cos)
}

/// The BOP toolkit's rotation error `arccos(clamp((tr(R̂ R̄⁻¹) − 1) / 2, −1, 1))`, in radians.
/// Kept separate from [`geodesic_angle`] so scores match the toolkit to the digit: like the
/// toolkit it uses the matrix inverse, not the transpose, which differs for the slightly
/// non-orthonormal ground truth of LM-O.
pub fn rotation_error_bop(r_est: &DMat3, r_gt: &DMat3) -> f64 {
    let m = *r_est * r_gt.inverse();
    let tr = m.x_axis.x + m.y_axis.y + m.z_axis.z;
    ((tr - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
}

/// A unit quaternion `[w, x, y, z]` (w first) of a rotation. `r` is projected to SO(3) first, so
/// a near-rotation gives the quaternion of its nearest rotation. The sign is chosen with w ≥ 0.
pub fn quat_wxyz_from_matrix(r: &DMat3) -> Result<[f64; 4], PoseError> {
    let r = project_to_so3(r)?;
    let q = DQuat::from_mat3(&r).normalize();
    let q = if q.w < 0.0 { -q } else { q };
    Ok([q.w, q.x, q.y, q.z])
}

/// The row-major rotation matrix of a unit quaternion `[w, x, y, z]` (w first), by the closed
/// form. The quaternion is not normalised: a non-unit one gives a scaled, non-orthogonal matrix
/// (callers that average such matrices project the mean to SO(3) themselves). See
/// [`matrix_from_quat_wxyz`] for a checked conversion that normalises.
pub fn unit_quat_wxyz_to_rows(q: [f64; 4]) -> [f64; 9] {
    let [w, x, y, z] = q;
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ]
}

/// The rotation of a quaternion `[w, x, y, z]`; the quaternion is normalised first.
pub fn matrix_from_quat_wxyz(q: &[f64; 4]) -> Result<DMat3, PoseError> {
    let v = DQuat::from_xyzw(q[1], q[2], q[3], q[0]);
    let n = v.length();
    if !n.is_finite() || n < 1e-12 {
        return Err(PoseError::NonFinite { what: "R" });
    }
    Ok(DMat3::from_quat(v / n))
}

fn check_weights(n: usize, weights: Option<&[f64]>) -> Result<Vec<f64>, PoseError> {
    if n == 0 {
        return Err(PoseError::Empty);
    }
    match weights {
        None => Ok(vec![1.0; n]),
        Some(w) => {
            if w.len() != n || w.iter().any(|x| !x.is_finite() || *x < 0.0) {
                return Err(PoseError::BadWeights);
            }
            if w.iter().sum::<f64>() <= 0.0 {
                return Err(PoseError::BadWeights);
            }
            Ok(w.to_vec())
        }
    }
}

/// The chordal L2 mean of rotations: the (weighted) element-wise mean matrix projected to SO(3).
/// This minimises Σ wᵢ ‖R − Rᵢ‖²_F over SO(3).
pub fn chordal_mean(rotations: &[DMat3], weights: Option<&[f64]>) -> Result<DMat3, PoseError> {
    let w = check_weights(rotations.len(), weights)?;
    let mut sum = DMat3::ZERO;
    for (r, wi) in rotations.iter().zip(&w) {
        if !r.is_finite() {
            return Err(PoseError::NonFinite { what: "R" });
        }
        sum += *r * *wi;
    }
    project_to_so3(&sum)
}

/// The quaternion eigenvector mean (Markley et al. 2007): the eigenvector of the largest
/// eigenvalue of Σ wᵢ qᵢ qᵢᵀ. Insensitive to the sign of each qᵢ.
pub fn quaternion_mean(rotations: &[DMat3], weights: Option<&[f64]>) -> Result<DMat3, PoseError> {
    let w = check_weights(rotations.len(), weights)?;
    let mut acc = Matrix4::<f64>::zeros();
    for (r, wi) in rotations.iter().zip(&w) {
        let q = quat_wxyz_from_matrix(r)?;
        let v = nalgebra::Vector4::new(q[0], q[1], q[2], q[3]);
        acc += v * v.transpose() * *wi;
    }
    let eig = SymmetricEigen::new(acc);
    let (imax, _) =
        eig.eigenvalues
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |best, (i, &v)| {
                if v > best.1 {
                    (i, v)
                } else {
                    best
                }
            });
    let e = eig.eigenvectors.column(imax);
    matrix_from_quat_wxyz(&[e[0], e[1], e[2], e[3]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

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

    fn pose_strategy() -> impl Strategy<Value = Pose> {
        (rot_strategy(), -2.0f64..2.0, -2.0f64..2.0, 0.1f64..3.0)
            .prop_map(|(r, x, y, z)| Pose::new(r, DVec3::new(x, y, z)))
    }

    fn close(a: &DMat3, b: &DMat3, tol: f64) -> bool {
        a.abs_diff_eq(*b, tol)
    }

    proptest! {
        #[test]
        fn bop_millimetres_written_read_and_rewritten_are_the_same_numbers(
            p in pose_strategy(), e in -6i32..2
        ) {
            let p = Pose::new(p.r, p.t * 10f64.powi(e));
            let (r, t) = p.to_bop();
            let back = Pose::from_bop(&r, &t).unwrap();
            prop_assert_eq!(back.to_bop(), (r, t));
        }

        #[test]
        fn inverse_composes_to_identity(p in pose_strategy()) {
            let i = p.compose(&p.inverse());
            prop_assert!(close(&i.r, &DMat3::IDENTITY, 1e-12));
            prop_assert!(i.t.length() < 1e-12);
        }

        #[test]
        fn compose_is_apply_twice(a in pose_strategy(), b in pose_strategy(),
                                  x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0) {
            let p = DVec3::new(x, y, z);
            let lhs = (a * b).apply(p);
            let rhs = a.apply(b.apply(p));
            prop_assert!((lhs - rhs).length() < 1e-12);
        }

        #[test]
        fn quaternion_round_trip(r in rot_strategy()) {
            let q = quat_wxyz_from_matrix(&r).unwrap();
            prop_assert!((q[0]*q[0] + q[1]*q[1] + q[2]*q[2] + q[3]*q[3] - 1.0).abs() < 1e-12);
            prop_assert!(q[0] >= 0.0);
            let back = matrix_from_quat_wxyz(&q).unwrap();
            prop_assert!(close(&back, &r, 1e-10));
            // The closed form of a unit quaternion is the same rotation.
            let rows = mat3_from_row_major(&unit_quat_wxyz_to_rows(q));
            prop_assert!(close(&rows, &r, 1e-10));
        }

        #[test]
        fn geodesic_matches_construction(r in rot_strategy(), x in -1.0f64..1.0, y in -1.0f64..1.0,
                                         z in -1.0f64..1.0, a in 0.0f64..3.1) {
            prop_assume!(x * x + y * y + z * z > 1e-3);
            let d = DMat3::from_axis_angle(DVec3::new(x, y, z).normalize(), a);
            let g = geodesic_angle(&r, &(r * d));
            prop_assert!((g - a).abs() < 1e-9, "{} vs {}", g, a);
            prop_assert!((rotation_error_bop(&(r * d), &r) - a).abs() < 1e-6);
        }

        #[test]
        fn projection_is_identity_on_rotations(r in rot_strategy()) {
            prop_assert!(close(&project_to_so3(&r).unwrap(), &r, 1e-12));
        }

        #[test]
        fn projection_of_perturbed_is_rotation(r in rot_strategy(),
                                               e in proptest::array::uniform9(-0.02f64..0.02)) {
            let m = r + mat3_from_row_major(&e);
            let p = project_to_so3(&m).unwrap();
            prop_assert!(orthonormality_error(&p) < 1e-12);
            prop_assert!((p.determinant() - 1.0).abs() < 1e-12);
            // The nearest rotation is no farther from m than r is.
            let dist = |a: DMat3| (a - m).to_cols_array().iter().map(|v| v * v).sum::<f64>();
            prop_assert!(dist(p) <= dist(r) + 1e-12);
        }

        #[test]
        fn bop_round_trip(p in pose_strategy()) {
            let (r, t) = p.to_bop();
            let back = Pose::from_bop(&r, &t).unwrap();
            prop_assert!(close(&back.r, &p.r, 1e-15));
            prop_assert!((back.t - p.t).length() < 1e-12);
        }

        #[test]
        fn means_of_one_cluster(r in rot_strategy(), seed in 0u64..1000) {
            // Rotations spread by ≤ 5° around r: both means land within 5° of r, and
            // the mean of identical rotations is exact.
            let mut rots = Vec::new();
            let mut s = seed;
            for _ in 0..7 {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let ax = DVec3::new(((s >> 11) % 1000) as f64 - 500.0, ((s >> 23) % 1000) as f64 - 500.0,
                                    ((s >> 37) % 1000) as f64 - 499.5).normalize();
                rots.push(r * DMat3::from_axis_angle(ax, 5f64.to_radians()));
            }
            let c = chordal_mean(&rots, None).unwrap();
            let q = quaternion_mean(&rots, None).unwrap();
            prop_assert!(geodesic_angle(&c, &r) <= 5f64.to_radians() + 1e-9);
            prop_assert!(geodesic_angle(&q, &r) <= 5f64.to_radians() + 1e-9);
            prop_assert!(close(&chordal_mean(&[r, r, r], None).unwrap(), &r, 1e-12));
            prop_assert!(close(&quaternion_mean(&[r, r], None).unwrap(), &r, 1e-10));
        }
    }

    #[test]
    fn row_major_layout() {
        let m = mat3_from_row_major(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        // Row 0 is (1, 2, 3): m * e_x is the first column (1, 4, 7).
        assert_eq!(m * DVec3::X, DVec3::new(1.0, 4.0, 7.0));
        assert_eq!(
            mat3_to_row_major(&m),
            [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
        );
    }

    #[test]
    fn bad_input_is_typed() {
        assert_eq!(
            Pose::from_bop(&[f64::NAN; 9], &[0.0; 3]),
            Err(PoseError::NonFinite { what: "R" })
        );
        assert_eq!(
            Pose::from_bop(
                &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                &[f64::INFINITY; 3]
            ),
            Err(PoseError::NonFinite { what: "t" })
        );
        assert_eq!(chordal_mean(&[], None), Err(PoseError::Empty));
        assert_eq!(
            chordal_mean(&[DMat3::IDENTITY], Some(&[-1.0])),
            Err(PoseError::BadWeights)
        );
        assert_eq!(project_to_so3(&DMat3::ZERO), Err(PoseError::Degenerate));
    }

    #[test]
    fn lmo_like_rotation_projects() {
        // det ≈ 1.0137, as LM-O frame 867 obj 5: a scaled rotation plus shear.
        let r = DMat3::from_axis_angle(DVec3::new(0.3, -0.5, 0.8).normalize(), 1.1);
        let m = r * 1.0045 + mat3_from_row_major(&[0.0, 0.004, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!((m.determinant() - 1.0).abs() > 0.01);
        let p = project_to_so3(&m).unwrap();
        assert!(orthonormality_error(&p) < 1e-12);
        assert!(geodesic_angle(&p, &r) < 0.01);
    }
}
