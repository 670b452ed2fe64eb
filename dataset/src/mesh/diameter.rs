//! The exact diameter of a point set (max pairwise distance, the BOP `diameter`), without the
//! O(n²) scan on realistic shapes.
//!
//! Scheme (all distances squared, in f64 from the f32 coordinates, so the result is bit-for-bit
//! the one a brute-force f64 scan gives):
//! 1. A lower bound `L` from farthest-point sweeps (start at the point farthest from the box
//!    centre, jump to the farthest point, repeat) and from the extreme points along each axis.
//! 2. Candidate pruning: a point `p` can only be an end of a pair longer than `L` if its
//!    farthest possible partner is. Partners are bounded by the bounding box of the current
//!    candidates (the farthest box corner from `p`) and by their bounding sphere
//!    (`|p - c| + R`). Both ends of a longer pair survive every round, since each end is a
//!    candidate bounding the other; rounds repeat while they remove points. A relative margin
//!    of 1e-12 keeps every point the bounds' rounding could misjudge.
//! 3. The survivors are compared pairwise (rayon over rows; the maximum does not depend on the
//!    split, so the result is the same for any thread count).
//!
//! This module must never return an approximation: any pruning must be provably safe.
//! Near-spherical clouds, where almost every point has a partner at distance ≈ `L`, keep most
//! points and fall back to the quadratic scan.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// Prune only what the bounds exclude by more than this relative margin (on squared lengths).
const MARGIN: f64 = 1e-12;

/// The exact max pairwise distance of `points` (in their unit); 0 for fewer than two points.
pub(crate) fn diameter(points: &[Vec3]) -> f64 {
    if points.len() < 2 {
        return 0.0;
    }
    let pts: Vec<DVec3> = points.iter().map(|p| p.as_dvec3()).collect();
    let mut best2 = lower_bound2(&pts);
    let mut cand: Vec<DVec3> = pts;
    loop {
        let (lo, hi) = bounds(&cand);
        let c = (lo + hi) * 0.5;
        let r = cand
            .iter()
            .map(|p| p.distance_squared(c))
            .fold(0.0f64, f64::max)
            .sqrt();
        let keep = best2 * (1.0 - MARGIN);
        let before = cand.len();
        cand.retain(|&p| {
            let corner = DVec3::new(
                if p.x - lo.x > hi.x - p.x { lo.x } else { hi.x },
                if p.y - lo.y > hi.y - p.y { lo.y } else { hi.y },
                if p.z - lo.z > hi.z - p.z { lo.z } else { hi.z },
            );
            let ub_box = p.distance_squared(corner);
            let s = p.distance(c) + r;
            let ub2 = ub_box.min(s * s * (1.0 + MARGIN));
            ub2 >= keep
        });
        if cand.len() < 2 || cand.len() == before {
            break;
        }
    }
    if cand.len() >= 2 {
        best2 = best2.max(brute_force2(&cand));
    }
    best2.sqrt()
}

fn bounds(pts: &[DVec3]) -> (DVec3, DVec3) {
    pts.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), &p| (lo.min(p), hi.max(p)),
    )
}

/// Index and squared distance of the point farthest from `q`.
fn farthest(pts: &[DVec3], q: DVec3) -> (usize, f64) {
    pts.iter()
        .enumerate()
        .map(|(i, p)| (i, p.distance_squared(q)))
        .fold((0, -1.0), |a, b| if b.1 > a.1 { b } else { a })
}

/// A squared distance realised by an actual pair of points.
fn lower_bound2(pts: &[DVec3]) -> f64 {
    let (lo, hi) = bounds(pts);
    let mut best = 0.0f64;
    // Axis extremes.
    for k in 0..3 {
        let imin = pts
            .iter()
            .enumerate()
            .fold(0, |a, (i, p)| if p[k] < pts[a][k] { i } else { a });
        let imax = pts
            .iter()
            .enumerate()
            .fold(0, |a, (i, p)| if p[k] > pts[a][k] { i } else { a });
        best = best.max(pts[imin].distance_squared(pts[imax]));
    }
    // Farthest-point sweeps.
    let (mut a, _) = farthest(pts, (lo + hi) * 0.5);
    let mut prev = usize::MAX;
    for _ in 0..6 {
        let (b, d2) = farthest(pts, pts[a]);
        best = best.max(d2);
        if b == prev {
            break; // settled on a pair
        }
        prev = a;
        a = b;
    }
    best
}

/// Max squared pairwise distance by exhaustive comparison (parallel over rows).
pub(crate) fn brute_force2(pts: &[DVec3]) -> f64 {
    let xs: Vec<f64> = pts.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = pts.iter().map(|p| p.y).collect();
    let zs: Vec<f64> = pts.iter().map(|p| p.z).collect();
    (0..pts.len())
        .into_par_iter()
        .with_min_len(64)
        .map(|i| {
            let (x, y, z) = (xs[i], ys[i], zs[i]);
            let mut m = 0.0f64;
            for j in i + 1..pts.len() {
                let dx = xs[j] - x;
                let dy = ys[j] - y;
                let dz = zs[j] - z;
                m = m.max(dx * dx + dy * dy + dz * dz);
            }
            m
        })
        .reduce(|| 0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(points: &[Vec3]) -> f64 {
        let mut m = 0.0f64;
        for (i, a) in points.iter().enumerate() {
            for b in &points[i + 1..] {
                m = m.max(a.as_dvec3().distance_squared(b.as_dvec3()));
            }
        }
        m.sqrt()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Random clouds, also with repeated points and flat or spherical shapes, give exactly
        /// the brute-force value.
        #[test]
        fn diameter_equals_brute_force(
            raw in prop::collection::vec((-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), 0..300),
            shape in 0u8..4,
            dup in 0usize..5,
        ) {
            let mut pts: Vec<Vec3> = raw.iter().map(|&(x, y, z)| {
                let p = Vec3::new(x, y, z);
                match shape {
                    0 => p,
                    1 => Vec3::new(x * 50.0, y, z * 0.01),          // elongated, flat
                    2 => p.normalize_or_zero() * 0.3,               // on a sphere: worst case
                    _ => Vec3::new(x.round(), y.round(), z.round()), // a lattice, many ties
                }
            }).collect();
            for k in 0..dup.min(pts.len()) {
                let p = pts[k];
                pts.push(p);
            }
            prop_assert_eq!(diameter(&pts), brute(&pts));
        }
    }

    #[test]
    fn trivial_sets() {
        assert_eq!(diameter(&[]), 0.0);
        assert_eq!(diameter(&[Vec3::ONE]), 0.0);
        assert_eq!(diameter(&[Vec3::ONE; 5]), 0.0);
        assert_eq!(diameter(&[Vec3::ZERO, Vec3::new(3.0, 4.0, 0.0)]), 5.0);
    }

    #[test]
    fn larger_ellipsoid_matches_brute_force() {
        // 3000 points on an irregular ellipsoid: exercises the pruning rounds.
        let mut pts = Vec::new();
        for i in 0..3000u32 {
            let t = i as f32 * 0.618_034 * std::f32::consts::TAU;
            let zc = 1.0 - 2.0 * (i as f32 + 0.5) / 3000.0;
            let r = (1.0 - zc * zc).sqrt();
            pts.push(Vec3::new(
                3.0 * r * t.cos(),
                1.5 * r * t.sin() + 0.1 * zc,
                0.7 * zc,
            ));
        }
        assert_eq!(diameter(&pts), brute(&pts));
    }
}
