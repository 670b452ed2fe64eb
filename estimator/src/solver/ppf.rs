//! The point-pair pose Φ of docs/estimator.md §6.3–6.5: one oriented reference point plus one second point
//! on each side fixes a rigid transform.
//!
//! f32 throughout (it runs ~20,000 times per instance). The functions here are total: for any
//! finite input with unit reference normals they return a finite rotation, even for degenerate
//! pairs (see [`pair_is_degenerate`] for the rule); callers that must reject such pairs check it
//! first. This module never sees correspondences or scores.

use glam::{Mat3, Vec3};

use crate::dataset::Pose32;

/// The canonical-frame rotation R_g of a unit normal `n` (docs/estimator.md §6.3): the right-handed
/// Rodrigues rotation about `n × e_x = (0, n_z, −n_y)` by `arccos(n_x)`, which maps `n` to
/// `+e_x`. When the axis is exactly zero (`n = ±e_x`), the axis `(0, 1, 0)` is used.
///
/// The angle is taken as `atan2(‖axis‖, n_x)`, equal to the clamped `arccos(n_x)` for a unit
/// normal but accurate near 0 and π and never NaN. `n` is normalised here; a zero normal gives
/// the identity (callers validate normals before).
#[inline]
pub fn canonical_rotation(n: Vec3) -> Mat3 {
    let l = n.length();
    let n = if l > 0.0 { n / l } else { Vec3::X };
    let s = n.y.hypot(n.z);
    let (ky, kz) = if s > 0.0 {
        (n.z / s, -n.y / s)
    } else {
        (1.0, 0.0)
    };
    // cos and sin of the angle, renormalised so that c² + s² = 1 exactly enough.
    let h = n.x.hypot(s);
    let (c, s) = (n.x / h, s / h);
    let v = 1.0 - c;
    // Rows of R = c I + s [k]× + (1 − c) k kᵀ with k = (0, ky, kz).
    let r0 = Vec3::new(c, -s * kz, s * ky);
    let r1 = Vec3::new(s * kz, c + v * ky * ky, v * ky * kz);
    let r2 = Vec3::new(-s * ky, v * ky * kz, c + v * kz * kz);
    Mat3::from_cols(r0, r1, r2).transpose()
}

/// T_g(p, n) as a pose: `x ↦ R_g (x − p)`, sending `p` to the origin and `n` to `+x`.
pub fn align_to_x(p: Vec3, n: Vec3) -> Pose32 {
    let r = canonical_rotation(n);
    Pose32::new(r, -(r * p))
}

/// α (docs/estimator.md §6.4) from the canonical rotation `r_g` of the reference normal: with
/// `(x', y', z') = R_g (p_i − p_r)`, `α = atan2(−z', y')`, the rotation about +x that brings the
/// second point into the half-plane z = 0, y > 0. A second point on the normal's line gives
/// `atan2(±0, ±0)` ∈ {0, ±π}, finite.
#[inline]
pub fn alpha_with(r_g: &Mat3, p_r: Vec3, p_i: Vec3) -> f32 {
    let d = p_i - p_r;
    // Rows 1 and 2 of R_g are columns of its transpose: y' = R_g.row(1)·d.
    let y = r_g.row(1).dot(d);
    let z = r_g.row(2).dot(d);
    (-z).atan2(y)
}

/// α(p_r, n_r, p_i) of docs/estimator.md §6.4 (computes R_g of `n_r`).
pub fn alpha(p_r: Vec3, n_r: Vec3, p_i: Vec3) -> f32 {
    alpha_with(&canonical_rotation(n_r), p_r, p_i)
}

/// R_x(θ) = [[1, 0, 0], [0, cos θ, −sin θ], [0, sin θ, cos θ]].
#[inline]
pub fn rot_x(theta: f32) -> Mat3 {
    let (s, c) = theta.sin_cos();
    Mat3::from_cols(Vec3::X, Vec3::new(0.0, c, s), Vec3::new(0.0, -s, c))
}

/// Wraps an angle difference into [−π, π].
#[inline]
pub fn wrap_pi(a: f32) -> f32 {
    use std::f32::consts::PI;
    if a > PI {
        a - 2.0 * PI
    } else if a < -PI {
        a + 2.0 * PI
    } else {
        a
    }
}

/// Φ from precomputed canonical rotations (the hot-loop form of [`pair_pose`]).
#[inline]
pub fn pair_pose_with(
    rg_s: &Mat3,
    s_r: Vec3,
    s_i: Vec3,
    rg_m: &Mat3,
    m_r: Vec3,
    m_i: Vec3,
) -> Pose32 {
    let a_m = alpha_with(rg_m, m_r, m_i);
    let a_s = alpha_with(rg_s, s_r, s_i);
    let r = rg_s.transpose() * rot_x(wrap_pi(a_m - a_s)) * *rg_m;
    // T_g(s)⁻¹ = [R_gsᵀ | s_r], so t = s_r − R m_r.
    Pose32::new(r, s_r - r * m_r)
}

/// The point-pair pose Φ (docs/estimator.md §6.5): `T = T_g(s_r, n_s)⁻¹ · R_x(Δα) · T_g(m_r, n_m)` with
/// `Δα = α_m − α_s` wrapped into [−π, π]. T maps model-side coordinates to scene-side ones,
/// `x_s = R x_m + t` (metres). The second points' normals are not used.
///
/// With exact correspondences and a non-degenerate pair (see [`pair_is_degenerate`]), T is the
/// true transform. Degenerate pairs still give a finite rotation (α of a second point on the
/// normal's line is 0 or ±π) that maps the reference point and normal correctly but whose
/// rotation about the normal is arbitrary.
pub fn pair_pose(s_r: Vec3, n_s: Vec3, s_i: Vec3, m_r: Vec3, n_m: Vec3, m_i: Vec3) -> Pose32 {
    pair_pose_with(
        &canonical_rotation(n_s),
        s_r,
        s_i,
        &canonical_rotation(n_m),
        m_r,
        m_i,
    )
}

/// Distance (metres) of `p_i` from the line through `p_r` along the unit normal `n_r`: the
/// lever arm that fixes α. Zero for coincident points and for a second point on the normal line.
#[inline]
pub fn perpendicular_distance(p_r: Vec3, n_r: Vec3, p_i: Vec3) -> f32 {
    let d = p_i - p_r;
    let n = n_r.normalize_or_zero();
    (d - n * d.dot(n)).length()
}

/// The degenerate-pair rule: a pair is degenerate when, on either side, the second point lies
/// within `min_lever` metres of the reference normal's line (this covers coincident points).
/// Its α is then undefined and the rotation about the normal arbitrary. The reference does not
/// test this (docs/estimator.md §6.6: such candidates are scored and usually ranked low); the solver keeps
/// them unless `drop_degenerate_pairs` is set.
pub fn pair_is_degenerate(
    s_r: Vec3,
    n_s: Vec3,
    s_i: Vec3,
    m_r: Vec3,
    n_m: Vec3,
    m_i: Vec3,
    min_lever: f32,
) -> bool {
    !(perpendicular_distance(s_r, n_s, s_i) >= min_lever
        && perpendicular_distance(m_r, n_m, m_i) >= min_lever)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Quat;
    use proptest::prelude::*;

    fn unit() -> impl Strategy<Value = Vec3> {
        (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0)
            .prop_filter("non-zero", |(x, y, z)| Vec3::new(*x, *y, *z).length() > 0.1)
            .prop_map(|(x, y, z)| Vec3::new(x, y, z).normalize())
    }

    fn point() -> impl Strategy<Value = Vec3> {
        (-0.1f32..0.1, -0.1f32..0.1, -0.1f32..0.1).prop_map(|(x, y, z)| Vec3::new(x, y, z))
    }

    fn rigid() -> impl Strategy<Value = Pose32> {
        (
            unit(),
            -std::f32::consts::PI..std::f32::consts::PI,
            -0.3f32..0.3,
            -0.3f32..0.3,
            0.3f32..1.5,
        )
            .prop_map(|(ax, ang, x, y, z)| {
                Pose32::new(
                    Mat3::from_quat(Quat::from_axis_angle(ax, ang)),
                    Vec3::new(x, y, z),
                )
            })
    }

    fn max_abs(m: Mat3) -> f32 {
        m.to_cols_array().iter().fold(0.0f32, |a, v| a.max(v.abs()))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        #[test]
        fn canonical_rotation_maps_normal_to_x(n in unit()) {
            let r = canonical_rotation(n);
            prop_assert!((r * n - Vec3::X).length() < 1e-6);
            prop_assert!(max_abs(r * r.transpose() - Mat3::IDENTITY) < 1e-6);
            prop_assert!((r.determinant() - 1.0).abs() < 1e-6);
        }

        #[test]
        fn phi_recovers_the_transform(
            t in rigid(), m_r in point(), m_i in point(), n_m in unit(),
        ) {
            prop_assume!(perpendicular_distance(m_r, n_m, m_i) > 0.005);
            let s_r = t.apply(m_r);
            let s_i = t.apply(m_i);
            let n_s = t.r * n_m;
            let est = pair_pose(s_r, n_s, s_i, m_r, n_m, m_i);
            prop_assert!(max_abs(est.r - t.r) < 1e-4, "R {:?} vs {:?}", est.r, t.r);
            prop_assert!((est.t - t.t).abs().max_element() < 1e-4, "t {} vs {}", est.t, t.t);
            // Exchanging the sides gives the inverse.
            let inv = pair_pose(m_r, n_m, m_i, s_r, n_s, s_i);
            let ti = t.inverse();
            prop_assert!(max_abs(inv.r - ti.r) < 1e-4);
            prop_assert!((inv.t - ti.t).abs().max_element() < 1e-4);
            prop_assert!(!pair_is_degenerate(s_r, n_s, s_i, m_r, n_m, m_i, 0.004));
        }

        #[test]
        fn degenerate_pairs_stay_finite_and_fix_the_reference(
            t in rigid(), m_r in point(), n_m in unit(), k in -0.1f32..0.1,
        ) {
            // Second point on the reference normal's line (k = 0: coincident).
            let m_i = m_r + n_m * k;
            let s_r = t.apply(m_r);
            let n_s = t.r * n_m;
            let s_i = t.apply(m_i);
            prop_assert!(pair_is_degenerate(s_r, n_s, s_i, m_r, n_m, m_i, 1e-3));
            let est = pair_pose(s_r, n_s, s_i, m_r, n_m, m_i);
            prop_assert!(est.is_finite());
            prop_assert!((est.apply(m_r) - s_r).length() < 1e-5);
            prop_assert!((est.r * n_m - n_s).length() < 1e-4);
        }
    }

    #[test]
    fn canonical_rotation_at_the_poles_and_alpha_convention() {
        assert!(max_abs(canonical_rotation(Vec3::X) - Mat3::IDENTITY) < 1e-7);
        let r = canonical_rotation(-Vec3::X);
        assert!((r * -Vec3::X - Vec3::X).length() < 1e-7);
        assert!((r.determinant() - 1.0).abs() < 1e-7);
        // Second point along +y of the canonical frame: α = 0; along −z: α = +π/2.
        assert_eq!(alpha(Vec3::ZERO, Vec3::X, Vec3::Y), 0.0);
        assert!((alpha(Vec3::ZERO, Vec3::X, -Vec3::Z) - std::f32::consts::FRAC_PI_2).abs() < 1e-7);
        // R_x(α) brings the point into z = 0, y > 0.
        let p = Vec3::new(0.3, -0.2, 0.7);
        let a = alpha(Vec3::ZERO, Vec3::X, p);
        let q = rot_x(a) * p;
        assert!(q.z.abs() < 1e-6 && q.y > 0.0);
    }
}
