//! Point-cloud geometry for the estimator: k-nearest-neighbour search, PCA normals with Open3D's
//! hybrid-search semantics, and farthest-point sampling.
//!
//! Everything is in metres, in whatever frame the caller's points are in (camera frame, centred
//! camera frame or model frame); nothing here changes frames. Randomness (the FPS start, the
//! padding duplicates) comes only from an explicit seed. This module must never return a NaN
//! normal or index: degenerate neighbourhoods get the documented fallback normal and bad input a
//! [`SolverError`].

use glam::{DVec3, Vec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::num::NonZeroUsize;

use crate::SolverError;

/// Returns an error naming `what` and the index of the first non-finite point.
pub fn check_finite(what: &'static str, points: &[Vec3]) -> Result<(), SolverError> {
    match points.iter().position(|p| !p.is_finite()) {
        Some(index) => Err(SolverError::NonFinite { what, index }),
        None => Ok(()),
    }
}

/// Unit copies of `normals`; a NaN/infinite entry or a normal shorter than 1e-6 is an error.
pub fn normalized_normals(what: &'static str, normals: &[Vec3]) -> Result<Vec<Vec3>, SolverError> {
    normals
        .iter()
        .enumerate()
        .map(|(index, n)| {
            if !n.is_finite() {
                return Err(SolverError::NonFinite { what, index });
            }
            let l = n.length();
            if l < 1e-6 {
                return Err(SolverError::ZeroNormal { what, index });
            }
            Ok(*n / l)
        })
        .collect()
}

/// A static k-d tree (kiddo [`ImmutableKdTree`]) over a point set, for exact nearest-neighbour
/// queries. Distances returned are Euclidean, in the points' unit (metres).
pub struct KnnIndex {
    tree: ImmutableKdTree<f32, 3>,
    len: usize,
}

impl KnnIndex {
    /// Builds the tree. `what` names the point set in errors. Fails on an empty or non-finite
    /// point set.
    pub fn new(what: &'static str, points: &[Vec3]) -> Result<Self, SolverError> {
        if points.is_empty() {
            return Err(SolverError::TooFewPoints {
                what,
                got: 0,
                need: 1,
            });
        }
        check_finite(what, points)?;
        let arr: Vec<[f32; 3]> = points.iter().map(|p| p.to_array()).collect();
        let tree = ImmutableKdTree::new_from_slice(&arr).map_err(|e| SolverError::Tree {
            what,
            why: format!("{e:?}"),
        })?;
        Ok(Self {
            tree,
            len: points.len(),
        })
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: an index is never built over zero points.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest indexed point to `q`: (index, Euclidean distance in metres).
    pub fn nearest(&self, q: Vec3) -> (usize, f32) {
        let r = self
            .tree
            .query(&q.to_array())
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        (r.item as usize, r.distance.max(0.0).sqrt())
    }

    /// At most `k` nearest indexed points within `radius` (inclusive) of `q`, nearest first, as
    /// (index, Euclidean distance in metres). A query point that is itself indexed is included.
    pub fn nearest_n_within(&self, q: Vec3, k: usize, radius: f32) -> Vec<(usize, f32)> {
        let Some(k) = NonZeroUsize::new(k) else {
            return Vec::new();
        };
        self.tree
            .query(&q.to_array())
            .nearest_n::<SquaredEuclidean<f32>>(k)
            .within(radius * radius)
            .execute()
            .into_iter()
            .map(|r| (r.item as usize, r.distance.max(0.0).sqrt()))
            .collect()
    }

    /// The `k` nearest indexed points (fewer if the set is smaller), nearest first.
    pub fn nearest_n(&self, q: Vec3, k: usize) -> Vec<(usize, f32)> {
        self.nearest_n_within(q, k, f32::MAX.sqrt())
    }
}

/// How the sign of each PCA normal is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NormalOrientation {
    /// No orientation step, as BiCo-Net's Open3D call: the sign is a deterministic function of
    /// the neighbourhood covariance (the eigenvector construction below). A trained network
    /// learns this convention, so the training and inference code must use the same one.
    AsComputed,
    /// Flip each normal so that `n · (viewpoint − p) ≥ 0` (it faces the viewpoint). Use
    /// `Vec3::ZERO` for camera-frame points and `−c̄` for centred points (docs/estimator.md §2.5).
    TowardsViewpoint(Vec3),
}

/// Parameters of [`estimate_normals`]: Open3D's `KDTreeSearchParamHybrid`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalParams {
    /// Search radius in metres (BiCo-Net: 0.02).
    pub radius: f32,
    /// At most this many nearest neighbours inside the radius, the point itself included
    /// (BiCo-Net: 30).
    pub max_nn: usize,
    /// The sign convention.
    pub orientation: NormalOrientation,
}

impl Default for NormalParams {
    fn default() -> Self {
        Self {
            radius: 0.02,
            max_nn: 30,
            orientation: NormalOrientation::AsComputed,
        }
    }
}

/// Normals with the number of points that got the fallback.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalField {
    /// One unit normal per input point.
    pub normals: Vec<Vec3>,
    /// How many points got the fallback normal (fewer than 3 neighbours or a degenerate
    /// covariance).
    pub fallbacks: usize,
}

/// The fallback normal for fewer than 3 neighbours or a degenerate covariance: +z, as Open3D
/// (docs/estimator.md §2.5). The orientation step is applied to it like to any other normal.
pub const FALLBACK_NORMAL: Vec3 = Vec3::Z;

/// PCA normals with Open3D's hybrid search: for each point, its at most `max_nn` nearest
/// neighbours within `radius` (itself included); the normal is the unit eigenvector of the
/// smallest eigenvalue of their covariance (computed in f64).
///
/// Eigenvector construction (fixes the [`NormalOrientation::AsComputed`] sign): the covariance
/// is scaled by its largest entry, λ_min is found in closed form (trigonometric solution), and
/// the normal is the largest of the three pairwise cross products of the rows of `C − λ_min I`,
/// normalised — the construction of Open3D's `FastEigen3x3`, though not guaranteed bit-identical
/// to Open3D 0.9. Fallback [`FALLBACK_NORMAL`] when there are fewer than 3 neighbours, when the
/// covariance is zero or isotropic, or when λ_min is a repeated eigenvalue (λ_mid − λ_min ≤
/// 1e-6 λ_max: collinear neighbours), i.e. whenever the plane is not determined.
pub fn estimate_normals(
    points: &[Vec3],
    params: &NormalParams,
) -> Result<NormalField, SolverError> {
    if !(params.radius.is_finite() && params.radius > 0.0) || params.max_nn == 0 {
        return Err(SolverError::BadConfig {
            what: "normal radius must be > 0 and max_nn ≥ 1",
        });
    }
    let index = KnnIndex::new("normal points", points)?;
    let res: Vec<(Vec3, bool)> = points
        .par_iter()
        .map(|&p| {
            let nb = index.nearest_n_within(p, params.max_nn, params.radius);
            let n = if nb.len() < 3 {
                None
            } else {
                covariance_normal(nb.iter().map(|&(i, _)| points[i]))
            };
            let fell_back = n.is_none();
            let mut n = n.unwrap_or(FALLBACK_NORMAL);
            if let NormalOrientation::TowardsViewpoint(v) = params.orientation {
                if n.dot(v - p) < 0.0 {
                    n = -n;
                }
            }
            (n, fell_back)
        })
        .collect();
    let fallbacks = res.iter().filter(|r| r.1).count();
    Ok(NormalField {
        normals: res.into_iter().map(|r| r.0).collect(),
        fallbacks,
    })
}

/// The PCA normal of a neighbourhood, or None when the plane is undetermined.
fn covariance_normal(pts: impl Iterator<Item = Vec3> + Clone) -> Option<Vec3> {
    let mut n = 0.0f64;
    let mut mean = DVec3::ZERO;
    for p in pts.clone() {
        mean += p.as_dvec3();
        n += 1.0;
    }
    mean /= n;
    let mut c = [[0.0f64; 3]; 3];
    for p in pts {
        let d = (p.as_dvec3() - mean).to_array();
        for i in 0..3 {
            for j in 0..3 {
                c[i][j] += d[i] * d[j];
            }
        }
    }
    smallest_eigenvector(c).map(|v| v.as_vec3())
}

/// Unit eigenvector of the smallest eigenvalue of a symmetric 3×3 matrix (see
/// [`estimate_normals`] for the construction), or None when it is not unique.
pub(crate) fn smallest_eigenvector(c: [[f64; 3]; 3]) -> Option<DVec3> {
    let scale = c.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let a: Vec<[f64; 3]> = c.iter().map(|r| r.map(|v| v / scale)).collect();
    let p1 = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
    let q = (a[0][0] + a[1][1] + a[2][2]) / 3.0;
    let p2 = (a[0][0] - q).powi(2) + (a[1][1] - q).powi(2) + (a[2][2] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p < 1e-12 {
        return None; // isotropic: every direction is an eigenvector
    }
    let b = |i: usize, j: usize| (a[i][j] - if i == j { q } else { 0.0 }) / p;
    let det_b = b(0, 0) * (b(1, 1) * b(2, 2) - b(1, 2) * b(2, 1))
        - b(0, 1) * (b(1, 0) * b(2, 2) - b(1, 2) * b(2, 0))
        + b(0, 2) * (b(1, 0) * b(2, 1) - b(1, 1) * b(2, 0));
    let r = (det_b * 0.5).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let lambda_max = q + 2.0 * p * phi.cos();
    let lambda_min = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    let lambda_mid = 3.0 * q - lambda_max - lambda_min;
    // A repeated smallest eigenvalue (collinear points): the plane is undetermined. The closed
    // form is accurate to ~1e-8 relative near repeated roots, hence the 1e-6 gap test.
    if lambda_mid.is_nan() || lambda_mid - lambda_min <= 1e-6 * lambda_max.abs() {
        return None;
    }
    let row = |i: usize| {
        DVec3::new(
            a[i][0] - if i == 0 { lambda_min } else { 0.0 },
            a[i][1] - if i == 1 { lambda_min } else { 0.0 },
            a[i][2] - if i == 2 { lambda_min } else { 0.0 },
        )
    };
    let (r0, r1, r2) = (row(0), row(1), row(2));
    let cands = [r0.cross(r1), r0.cross(r2), r1.cross(r2)];
    let best = cands.iter().copied().fold(DVec3::ZERO, |m, v| {
        if v.length_squared() > m.length_squared() {
            v
        } else {
            m
        }
    });
    let l2 = best.length_squared();
    // Rows are O(1) after scaling; a tiny cross product means rank(C − λI) < 2: λ_min repeated.
    if l2.is_nan() || l2 <= 1e-20 {
        return None;
    }
    Some(best / l2.sqrt())
}

/// Where farthest-point sampling starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FpsStart {
    /// A start index drawn uniformly from `ChaCha8Rng::seed_from_u64(seed)`, as the reference
    /// (which uses an unseeded random start). The same generator then draws any padding.
    Random {
        /// The seed.
        seed: u64,
    },
    /// A fixed start index; `pad_seed` seeds the padding duplicates (only used when fewer
    /// points than requested are given).
    Index {
        /// The first sampled index.
        index: usize,
        /// Seed of the padding draw.
        pad_seed: u64,
    },
}

/// Greedy farthest-point sampling of `z` indices into `points` (squared Euclidean distances):
/// each next index is the point farthest from all chosen ones (ties: the lowest index).
///
/// With fewer than `z` points, all points are sampled in FPS order and the rest is padded with
/// random duplicate indices drawn uniformly from the seeded generator, as the reference does.
/// Errors: no points, a non-finite point, `z == 0`, or a start index out of range.
pub fn farthest_point_sampling(
    points: &[Vec3],
    z: usize,
    start: FpsStart,
) -> Result<Vec<u32>, SolverError> {
    let n = points.len();
    if n == 0 {
        return Err(SolverError::TooFewPoints {
            what: "FPS points",
            got: 0,
            need: 1,
        });
    }
    if z == 0 {
        return Err(SolverError::BadConfig {
            what: "FPS sample count must be ≥ 1",
        });
    }
    check_finite("FPS points", points)?;
    let (first, mut rng) = match start {
        FpsStart::Random { seed } => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (rng.random_range(0..n), rng)
        }
        FpsStart::Index { index, pad_seed } => {
            if index >= n {
                return Err(SolverError::BadConfig {
                    what: "FPS start index out of range",
                });
            }
            (index, ChaCha8Rng::seed_from_u64(pad_seed))
        }
    };
    let xs: Vec<f32> = points.iter().map(|p| p.x).collect();
    let ys: Vec<f32> = points.iter().map(|p| p.y).collect();
    let zs: Vec<f32> = points.iter().map(|p| p.z).collect();
    let mut dist = vec![f32::INFINITY; n];
    let mut out = Vec::with_capacity(z);
    let mut cur = first;
    for step in 0..z.min(n) {
        out.push(cur as u32);
        if step + 1 == z.min(n) {
            break;
        }
        let (cx, cy, cz) = (xs[cur], ys[cur], zs[cur]);
        for i in 0..n {
            let dx = xs[i] - cx;
            let dy = ys[i] - cy;
            let dz = zs[i] - cz;
            let d = dx * dx + dy * dy + dz * dz;
            if d < dist[i] {
                dist[i] = d;
            }
        }
        let mut best = 0usize;
        let mut best_d = f32::NEG_INFINITY;
        for (i, &d) in dist.iter().enumerate() {
            if d > best_d {
                best_d = d;
                best = i;
            }
        }
        cur = best;
    }
    while out.len() < z {
        out.push(rng.random_range(0..n) as u32);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn plane_points(nrm: Vec3, count: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let u = nrm.any_orthonormal_vector();
        let v = nrm.cross(u);
        (0..count)
            .map(|_| {
                let a: f32 = rng.random_range(-0.02..0.02);
                let b: f32 = rng.random_range(-0.02..0.02);
                Vec3::new(0.1, -0.05, 0.5) + u * a + v * b
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn plane_normals_are_the_plane_normal(
            x in -1.0f32..1.0, y in -1.0f32..1.0, zc in -1.0f32..1.0, seed in 0u64..1000
        ) {
            let nrm = Vec3::new(x, y, zc);
            prop_assume!(nrm.length() > 0.1);
            let nrm = nrm.normalize();
            let pts = plane_points(nrm, 200, seed);
            let f = estimate_normals(&pts, &NormalParams::default()).unwrap();
            for n in &f.normals {
                prop_assert!((n.length() - 1.0).abs() < 1e-5);
                if *n != FALLBACK_NORMAL {
                    prop_assert!(n.dot(nrm).abs() > 0.9999, "n {n} vs {nrm}");
                }
            }
            prop_assert!(f.fallbacks < 10);
            let o = NormalParams { orientation: NormalOrientation::TowardsViewpoint(Vec3::ZERO), ..Default::default() };
            let f = estimate_normals(&pts, &o).unwrap();
            for (p, n) in pts.iter().zip(&f.normals) {
                prop_assert!(n.dot(-*p) >= 0.0);
            }
        }

        #[test]
        fn smallest_eigenvector_is_an_eigenvector(
            a in -1.0f64..1.0, b in -1.0f64..1.0, c in -1.0f64..1.0,
            d in -1.0f64..1.0, e in -1.0f64..1.0, f in -1.0f64..1.0,
        ) {
            let m = [[a, b, c], [b, d, e], [c, e, f]];
            let eig = nalgebra::SymmetricEigen::new(nalgebra::Matrix3::new(a, b, c, b, d, e, c, e, f));
            let mut ev: Vec<f64> = eig.eigenvalues.iter().copied().collect();
            ev.sort_by(|x, y| x.total_cmp(y));
            prop_assume!(ev[1] - ev[0] > 1e-3);
            let v = smallest_eigenvector(m).unwrap();
            let mv = DVec3::new(
                a * v.x + b * v.y + c * v.z,
                b * v.x + d * v.y + e * v.z,
                c * v.x + e * v.y + f * v.z,
            );
            prop_assert!((mv - v * ev[0]).length() < 1e-6, "{mv} vs {}", v * ev[0]);
        }
    }

    #[test]
    fn sparse_and_collinear_points_fall_back() {
        // Points 1 m apart: no neighbour inside 2 cm.
        let pts: Vec<Vec3> = (0..5).map(|i| Vec3::new(i as f32, 0.0, 1.0)).collect();
        let f = estimate_normals(&pts, &NormalParams::default()).unwrap();
        assert_eq!(f.fallbacks, 5);
        assert!(f.normals.iter().all(|n| *n == FALLBACK_NORMAL));
        // Collinear points inside the radius: the plane is undetermined.
        let pts: Vec<Vec3> = (0..10)
            .map(|i| Vec3::new(i as f32 * 1e-3, 0.0, 1.0))
            .collect();
        let o = NormalParams {
            orientation: NormalOrientation::TowardsViewpoint(Vec3::ZERO),
            ..Default::default()
        };
        let f = estimate_normals(&pts, &o).unwrap();
        assert_eq!(f.fallbacks, 10);
        assert!(f.normals.iter().all(|n| *n == -FALLBACK_NORMAL));
    }

    #[test]
    fn normals_reject_bad_input() {
        assert!(matches!(
            estimate_normals(&[], &NormalParams::default()),
            Err(SolverError::TooFewPoints { .. })
        ));
        assert!(matches!(
            estimate_normals(&[Vec3::ZERO, Vec3::NAN], &NormalParams::default()),
            Err(SolverError::NonFinite { index: 1, .. })
        ));
    }

    #[test]
    fn knn_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pts: Vec<Vec3> = (0..300)
            .map(|_| Vec3::new(rng.random(), rng.random(), rng.random()) * 0.1)
            .collect();
        let idx = KnnIndex::new("pts", &pts).unwrap();
        for q in pts.iter().take(20) {
            let q = *q + Vec3::splat(0.001);
            let mut bf: Vec<(usize, f32)> = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, p.distance(q)))
                .collect();
            bf.sort_by(|a, b| a.1.total_cmp(&b.1));
            let got = idx.nearest_n_within(q, 30, 0.02);
            let want: Vec<_> = bf.iter().filter(|x| x.1 <= 0.02).take(30).collect();
            assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(want) {
                assert!((g.1 - w.1).abs() < 1e-6);
            }
            let (i, d) = idx.nearest(q);
            assert_eq!(i, bf[0].0);
            assert!((d - bf[0].1).abs() < 1e-6);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn fps_is_greedy_farthest(seed in 0u64..10_000, n in 5usize..80, z in 1usize..40) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let pts: Vec<Vec3> = (0..n).map(|_| Vec3::new(rng.random(), rng.random(), rng.random())).collect();
            let s = farthest_point_sampling(&pts, z, FpsStart::Random { seed }).unwrap();
            prop_assert_eq!(s.len(), z);
            prop_assert_eq!(&s, &farthest_point_sampling(&pts, z, FpsStart::Random { seed }).unwrap());
            // Distinct while there are enough points; then padding duplicates.
            let mut u = s.clone();
            u.sort_unstable();
            u.dedup();
            prop_assert_eq!(u.len(), z.min(n));
            // Greedy property: each chosen point (before padding) maximises the distance to the
            // previously chosen set.
            for k in 1..z.min(n) {
                let d = |i: usize| s[..k].iter().map(|&j| pts[i].distance_squared(pts[j as usize])).fold(f32::INFINITY, f32::min);
                let chosen = d(s[k] as usize);
                let best = (0..n).map(d).fold(0.0f32, f32::max);
                prop_assert!(chosen >= best);
            }
            let f = farthest_point_sampling(&pts, z, FpsStart::Index { index: n - 1, pad_seed: 1 }).unwrap();
            prop_assert_eq!(f[0] as usize, n - 1);
        }
    }

    #[test]
    fn fps_rejects_bad_input() {
        assert!(farthest_point_sampling(&[], 3, FpsStart::Random { seed: 0 }).is_err());
        assert!(farthest_point_sampling(&[Vec3::ZERO], 0, FpsStart::Random { seed: 0 }).is_err());
        assert!(farthest_point_sampling(
            &[Vec3::ZERO],
            2,
            FpsStart::Index {
                index: 1,
                pad_seed: 0
            }
        )
        .is_err());
    }
}
