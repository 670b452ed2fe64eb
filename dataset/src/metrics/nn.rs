//! Exact nearest-neighbour distances for ADD-S: a uniform cell grid with precomputed candidate
//! lists over a fixed point set, backed by a k-d tree for queries the grid does not cover.
//!
//! For every cell of a padded grid around the points, the candidate list holds every point that
//! lies within [`MAX_FACTOR`] times the nearest distance of *some* query inside that cell (a
//! conservative superset, proved with the cell's corners, with a rounding margin): the nearest
//! point, and every point a slightly distorted metric could prefer to it (see
//! [`NnIndex::nearest_sq_by`]). A query then scans one short list in f64 and
//! returns exactly the minimum that an exhaustive f64 scan would find. Queries outside the grid,
//! or in a cell whose list would be too long (far from every point), go to the k-d tree: an f32
//! search of the two nearest neighbours; the winner's neighbourhood is re-examined in f64
//! unless the runner-up is farther than the f32 rounding can explain, so that path is exact too.
//!
//! This module must never approximate (every path returns the exhaustive f64 minimum up to the
//! rounding of one distance), never allocate per query on the grid path, and never panic on
//! finite input. Non-finite queries are the caller's business (they return NaN or garbage, never
//! a panic).

use glam::DVec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use super::MetricsError;

type Tree = ImmutableKdTree<f32, 3>;

/// Longest candidate list stored; a cell that would need more is left to the tree.
const MAX_CANDIDATES: usize = 96;
/// Grid cell edge as a fraction of the mean point spacing of the bounding box.
const CELL_FACTOR: f64 = 0.6;
/// Padding of the grid on every side, as a fraction of the bounding-box diagonal.
const PAD_FRACTION: f64 = 0.25;
/// Point sets up to this size store 16-bit candidate indices.
const U16_MAX_POINTS: usize = 1 << 16;
/// Upper bound on the number of grid cells (memory: ~4 bytes per cell plus the lists).
const MAX_CELLS: usize = 1 << 21;
/// At most this many grid cells per point.
const CELLS_PER_POINT: usize = 48;
/// Candidate lists hold every point within this factor of a query's nearest distance, so that
/// [`NnIndex::nearest_sq_by`] is exact for metrics that distort Euclidean distances by at most
/// this factor (a target rotation orthonormal to about 1e-4; real ground truth is to about 2e-6).
pub(crate) const MAX_FACTOR: f64 = 1.0 + 1e-4;

/// A point set with an exact nearest-neighbour query. `Send + Sync`.
#[derive(Debug)]
pub(crate) struct NnIndex {
    points: Vec<DVec3>,
    tree: Tree,
    /// Largest |coordinate| of any point: scales the f32 error margin of the tree path.
    max_abs: f64,
    grid: Option<CellGrid>,
}

#[derive(Debug)]
struct CellGrid {
    origin: DVec3,
    #[cfg_attr(not(test), allow(dead_code))] // read by the tests
    h: f64,
    inv_h: f64,
    dims: [usize; 3],
    /// Per cell (x fastest), plus one: cell `c`'s list is `cand[starts[c]..starts[c + 1]]`;
    /// an empty list means "ask the tree".
    starts: Vec<u32>,
    cand: Cands,
}

/// The candidate lists, as point indices: 16-bit when the set has at most 65,536 points (the
/// usual case: it halves the memory that every query's cache misses pull in).
#[derive(Debug)]
enum Cands {
    U16(Vec<u16>),
    U32(Vec<u32>),
}

impl Cands {
    #[cfg(test)]
    fn len(&self) -> usize {
        match self {
            Cands::U16(v) => v.len(),
            Cands::U32(v) => v.len(),
        }
    }
}

/// A stored point index.
trait PointIndex: Copy {
    fn get(self) -> usize;
}

impl PointIndex for u16 {
    #[inline]
    fn get(self) -> usize {
        self as usize
    }
}

impl PointIndex for u32 {
    #[inline]
    fn get(self) -> usize {
        self as usize
    }
}

/// `min dist_sq(points[i])` over the listed indices (`+∞` for an empty list).
#[inline]
fn scan<I: PointIndex>(points: &[DVec3], list: &[I], dist_sq: impl Fn(DVec3) -> f64) -> f64 {
    let mut best = f64::INFINITY;
    for &i in list {
        best = best.min(dist_sq(points[i.get()]));
    }
    best
}

impl NnIndex {
    /// Builds the tree, and the candidate grid when `with_grid`. `points` must be non-empty and
    /// finite (the caller checks and reports which one is not).
    pub(crate) fn new(points: Vec<DVec3>, with_grid: bool) -> Result<Self, MetricsError> {
        let coords: Vec<[f32; 3]> = points.iter().map(|p| p.as_vec3().to_array()).collect();
        let tree = Tree::new_from_slice(&coords).map_err(|e| MetricsError::Tree(e.to_string()))?;
        let max_abs = points
            .iter()
            .map(|p| p.abs().max_element())
            .fold(0.0f64, f64::max);
        let mut index = Self {
            points,
            tree,
            max_abs,
            grid: None,
        };
        if with_grid {
            index.grid = index.build_grid(U16_MAX_POINTS);
        }
        Ok(index)
    }

    /// Whether the candidate grid was built (queries inside it skip the tree).
    pub(crate) fn has_grid(&self) -> bool {
        self.grid.is_some()
    }

    pub(crate) fn points(&self) -> &[DVec3] {
        &self.points
    }

    /// The grid cell holding `q` and its candidate list `cand[s..e]`, or `None` where the tree
    /// must answer: outside the grid (NaN included) or in a cell whose list was too long.
    #[inline]
    fn cell_list(&self, q: DVec3) -> Option<(&Cands, usize, usize)> {
        let g = self.grid.as_ref()?;
        let f = (q - g.origin) * g.inv_h;
        // Written so that NaN fails the test and goes to the tree.
        let inside = f.x >= 0.0
            && f.y >= 0.0
            && f.z >= 0.0
            && f.x < g.dims[0] as f64
            && f.y < g.dims[1] as f64
            && f.z < g.dims[2] as f64;
        if !inside {
            return None;
        }
        let c = f.x as usize + g.dims[0] * (f.y as usize + g.dims[1] * f.z as usize);
        let (s, e) = (g.starts[c] as usize, g.starts[c + 1] as usize);
        (s < e).then_some((&g.cand, s, e))
    }

    /// `min dist_sq(y)` over the candidates `cand[s..e]`.
    #[inline]
    fn scan_list(&self, cand: &Cands, s: usize, e: usize, dist_sq: impl Fn(DVec3) -> f64) -> f64 {
        match cand {
            Cands::U16(v) => scan(&self.points, &v[s..e], dist_sq),
            Cands::U32(v) => scan(&self.points, &v[s..e], dist_sq),
        }
    }

    /// Squared distance from `q` to the nearest point, exactly as an exhaustive f64 scan of
    /// `min ‖q − y‖²` finds it.
    #[inline]
    pub(crate) fn nearest_sq(&self, q: DVec3) -> f64 {
        match self.cell_list(q) {
            Some((cand, s, e)) => self.scan_list(cand, s, e, |y| (q - y).length_squared()),
            None => self.nearest_sq_tree(q),
        }
    }

    /// The tree path: the two f32 nearest neighbours; when the second is farther than the first
    /// by more than the f32 rounding can explain, the first is the f64 nearest too; otherwise
    /// an f64 re-examination of every point the f32 rounding could have hidden behind it.
    pub(crate) fn nearest_sq_tree(&self, q: DVec3) -> f64 {
        let q32 = q.as_vec3().to_array();
        let two = self
            .tree
            .query(&q32)
            .nearest_n::<SquaredEuclidean<f32>>(std::num::NonZeroUsize::MIN.saturating_add(1))
            .execute();
        let (first, second) = match two.as_slice() {
            [a] => (a, None),
            [a, b] if a.distance <= b.distance => (a, Some(b)),
            [a, b] => (b, Some(a)),
            _ => unreachable!("a non-empty tree answers at least one neighbour"),
        };
        let d0_sq = (q - self.points[first.item as usize]).length_squared();
        let d0 = d0_sq.sqrt();
        // |f32 distance − f64 distance| ≤ rounding of q, of the points and of the f32 sum:
        // far below 1e-6 of the coordinate scale.
        let margin = 1e-6 * (1.0 + q.abs().max_element() + self.max_abs + d0);
        // Every other point's f32 distance is at least the second's, so its f64 distance is at
        // least that less the margin; the first's f64 distance is d0.
        let other_min = second.map_or(f64::INFINITY, |b| (b.distance as f64).sqrt() - margin);
        if other_min > d0 + 2.0 * margin {
            return d0_sq;
        }
        let r = (d0 + 2.0 * margin) as f32;
        let mut best = d0_sq;
        for n in self
            .tree
            .query(&q32)
            .within::<SquaredEuclidean<f32>>(r * r)
            .unsorted()
            .execute()
        {
            best = best.min((q - self.points[n.item as usize]).length_squared());
        }
        best
    }

    /// `min dist_sq(y)` over the points y within `factor` (at most [`MAX_FACTOR`]) times the
    /// Euclidean nearest distance of `q`, for a `dist_sq` that is the squared distance under a
    /// metric with `‖q − y‖ / factor ≤ d(y) ≤ factor · ‖q − y‖` up to a common scale (the
    /// camera-frame distance of a nearly orthonormal target rotation): the metric's nearest
    /// point is then among them, so the result is that metric's exact minimum. The grid path
    /// scans the cell's list (a superset, see the module doc); the tree path collects the points
    /// within `factor` times the exact nearest distance.
    pub(crate) fn nearest_sq_by(
        &self,
        q: DVec3,
        factor: f64,
        dist_sq: impl Fn(DVec3) -> f64,
        scratch: &mut Vec<u32>,
    ) -> f64 {
        debug_assert!((1.0..=MAX_FACTOR).contains(&factor), "{factor}");
        if let Some((cand, s, e)) = self.cell_list(q) {
            return self.scan_list(cand, s, e, dist_sq);
        }
        let d0 = self.nearest_sq_tree(q).sqrt();
        self.within(q, factor * d0, scratch);
        scratch.iter().fold(f64::INFINITY, |b, &i| {
            b.min(dist_sq(self.points[i as usize]))
        })
    }

    /// All points within `radius` (f64, inclusive, plus a rounding margin) of `c`.
    fn within(&self, c: DVec3, radius: f64, out: &mut Vec<u32>) {
        let margin = 1e-6 * (1.0 + c.abs().max_element() + self.max_abs + radius);
        let r = (radius + 2.0 * margin) as f32;
        out.clear();
        for n in self
            .tree
            .query(&c.as_vec3().to_array())
            .within::<SquaredEuclidean<f32>>(r * r)
            .unsorted()
            .execute()
        {
            out.push(n.item);
        }
    }

    /// The candidate grid; lists hold 16-bit indices when there are at most `max_u16_points`.
    fn build_grid(&self, max_u16_points: usize) -> Option<CellGrid> {
        let n = self.points.len();
        if n > u32::MAX as usize / 2 {
            return None;
        }
        let lo = self.points.iter().fold(DVec3::INFINITY, |a, p| a.min(*p));
        let hi = self
            .points
            .iter()
            .fold(DVec3::NEG_INFINITY, |a, p| a.max(*p));
        let ext = hi - lo;
        let diag = ext.length();
        if !diag.is_finite() || diag <= 0.0 {
            return None; // a single point (or all equal): the tree is as fast.
        }
        let pad = PAD_FRACTION * diag;
        // Flat sets: give each axis at least 1 % of the diagonal for the spacing estimate.
        let e = ext.max(DVec3::splat(0.01 * diag));
        let spacing = (e.x * e.y * e.z / n as f64).cbrt();
        let full = ext + DVec3::splat(2.0 * pad);
        let budget = MAX_CELLS.min(CELLS_PER_POINT * n).max(1);
        let mut h = CELL_FACTOR * spacing;
        let count = |h: f64| (full / h).ceil().max(DVec3::ONE);
        while {
            let c = count(h);
            c.x * c.y * c.z > budget as f64
        } {
            h *= 1.25;
        }
        let c = count(h);
        let dims = [c.x as usize, c.y as usize, c.z as usize];
        let origin = lo - DVec3::splat(pad);
        let ncells = dims[0] * dims[1] * dims[2];
        let lists: Vec<Option<Vec<u32>>> = (0..ncells)
            .into_par_iter()
            .map_init(
                || (Vec::new(), Vec::new()),
                |(scratch, keep), c| {
                    let (i, j, k) = (
                        c % dims[0],
                        (c / dims[0]) % dims[1],
                        c / (dims[0] * dims[1]),
                    );
                    let cell_lo = origin + DVec3::new(i as f64, j as f64, k as f64) * h;
                    self.cell_candidates(cell_lo, h, scratch, keep)
                },
            )
            .collect();
        let mut starts = Vec::with_capacity(ncells + 1);
        let mut flat: Vec<u32> = Vec::new();
        starts.push(0);
        for l in lists {
            if let Some(l) = l {
                flat.extend_from_slice(&l);
            }
            starts.push(u32::try_from(flat.len()).ok()?);
        }
        let cand = if n <= max_u16_points.min(U16_MAX_POINTS) {
            Cands::U16(flat.iter().map(|&i| i as u16).collect())
        } else {
            Cands::U32(flat)
        };
        Some(CellGrid {
            origin,
            h,
            inv_h: 1.0 / h,
            dims,
            starts,
            cand,
        })
    }

    /// Every point that is the nearest point of some query in the box `[lo, lo + h]³`, or `None`
    /// when there are more than [`MAX_CANDIDATES`].
    fn cell_candidates(
        &self,
        lo: DVec3,
        h: f64,
        scratch: &mut Vec<u32>,
        keep: &mut Vec<(u32, f64)>,
    ) -> Option<Vec<u32>> {
        let hi = lo + DVec3::splat(h);
        let centre = lo + DVec3::splat(0.5 * h);
        let half_diag = 0.5 * h * 3f64.sqrt();
        let mindist_sq = |y: DVec3| (lo - y).max(y - hi).max(DVec3::ZERO).length_squared();
        let maxdist_sq = |y: DVec3| (y - lo).abs().max((y - hi).abs()).length_squared();
        // Any point bounds the nearest distance of every query in the box by its farthest corner.
        let z0 = self
            .tree
            .query(&centre.as_vec3().to_array())
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute()
            .item as usize;
        let u0 = maxdist_sq(self.points[z0]).sqrt();
        // Every query in the box has a nearest distance d ≤ u0; a point within MAX_FACTOR · d of
        // it lies within MAX_FACTOR · u0 of the box, hence within that plus half_diag of its
        // centre.
        let k = MAX_FACTOR;
        self.within(centre, k * u0 + half_diag, scratch);
        let tol = 1e-9 * (1.0 + h + centre.abs().max_element() + u0);
        keep.clear();
        let mut u_sq = u0 * u0;
        for &i in scratch.iter() {
            let y = self.points[i as usize];
            let m = mindist_sq(y);
            if m.sqrt() <= k * u0 + tol {
                keep.push((i, m));
                u_sq = u_sq.min(maxdist_sq(y));
            }
        }
        let u = k * u_sq.sqrt() + tol;
        keep.retain(|&(_, m)| m.sqrt() <= u);
        // Drop points y that a close competitor z beats by the factor at every corner,
        // ‖c − y‖² > k²‖c − z‖²: then everywhere in the box, as ‖q − y‖² − k²‖q − z‖² is
        // concave in q (k ≥ 1) and takes its minimum over the box at a corner.
        let mut best: Vec<(f64, u32)> = keep
            .iter()
            .map(|&(i, _)| ((self.points[i as usize] - centre).length_squared(), i))
            .collect();
        best.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let champions: Vec<DVec3> = best
            .iter()
            .take(4)
            .map(|&(_, i)| self.points[i as usize])
            .collect();
        let corners: [DVec3; 8] = std::array::from_fn(|c| {
            DVec3::new(
                if c & 1 == 0 { lo.x } else { hi.x },
                if c & 2 == 0 { lo.y } else { hi.y },
                if c & 4 == 0 { lo.z } else { hi.z },
            )
        });
        let tol_sq = tol * (2.0 * u + tol);
        let k_sq = k * k;
        let mut out: Vec<u32> = Vec::with_capacity(best.len());
        for &(_, i) in &best {
            let y = self.points[i as usize];
            let beaten = champions.iter().any(|z| {
                *z != y
                    && corners.iter().all(|c| {
                        k_sq * (*c - *z).length_squared() + tol_sq < (*c - y).length_squared()
                    })
            });
            if !beaten {
                out.push(i);
            }
        }
        if out.len() > MAX_CANDIDATES {
            return None;
        }
        out.sort_unstable();
        Some(out)
    }

    /// Number of grid cells and stored candidates (for tests and benches).
    #[cfg(test)]
    pub(crate) fn grid_stats(&self) -> Option<(usize, usize, usize)> {
        self.grid.as_ref().map(|g| {
            let ncells = g.starts.len() - 1;
            let empty = g.starts.windows(2).filter(|w| w[0] == w[1]).count();
            (ncells, empty, g.cand.len())
        })
    }
}

/// The order in which to store points so that consecutive queries (the posed points themselves)
/// hit nearby cells: Morton order of a 2¹⁰-per-axis quantisation of the bounding box.
pub(crate) fn spatial_order(points: &[DVec3]) -> Vec<usize> {
    let lo = points.iter().fold(DVec3::INFINITY, |a, p| a.min(*p));
    let hi = points.iter().fold(DVec3::NEG_INFINITY, |a, p| a.max(*p));
    let scale = (hi - lo).max_element();
    let inv = if scale > 0.0 { 1023.0 / scale } else { 0.0 };
    let spread = |v: u64| {
        let mut x = v & 0x3ff;
        x = (x | (x << 16)) & 0x0300_00ff;
        x = (x | (x << 8)) & 0x0300_f00f;
        x = (x | (x << 4)) & 0x030c_30c3;
        (x | (x << 2)) & 0x0924_9249
    };
    let key = |p: &DVec3| {
        let f = (*p - lo) * inv;
        spread(f.x as u64) | (spread(f.y as u64) << 1) | (spread(f.z as u64) << 2)
    };
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by_key(|&i| (key(&points[i]), i));
    order
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(points: &[DVec3], q: DVec3) -> f64 {
        points
            .iter()
            .map(|y| (q - *y).length_squared())
            .fold(f64::INFINITY, f64::min)
    }

    fn cloud(n: usize, seed: u64, surface: bool) -> Vec<DVec3> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let p = DVec3::new(
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.07..0.07),
                );
                if surface {
                    // A can: points on a cylinder of radius 5 cm.
                    let a = p.x.atan2(p.y);
                    DVec3::new(0.05 * a.cos(), 0.05 * a.sin(), p.z)
                } else {
                    p
                }
                .as_vec3()
                .as_dvec3()
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Grid and tree answers equal the exhaustive minimum bit for bit, for queries inside
        /// the cloud, in the padding and far outside the grid.
        #[test]
        fn grid_and_tree_equal_brute_force(seed in 0u64..10_000, n in 1usize..600,
                                           surface in any::<bool>(), spread in 0.01f64..0.6) {
            let pts = cloud(n, seed, surface);
            let index = NnIndex::new(pts.clone(), true).unwrap();
            let queries = cloud(300, seed ^ 0x5eed, false);
            for (k, q) in queries.iter().enumerate() {
                let q = *q * (spread / 0.05) * (1.0 + k as f64 / 100.0);
                let want = brute(&pts, q);
                prop_assert_eq!(index.nearest_sq(q), want, "grid, query {:?}", q);
                prop_assert_eq!(index.nearest_sq_tree(q), want, "tree, query {:?}", q);
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Under a metric distorted by up to MAX_FACTOR (a nearly orthonormal matrix `a`), the
        /// grid and tree paths of `nearest_sq_by` return the exhaustive minimum of that metric.
        #[test]
        fn distorted_metric_equals_brute_force(seed in 0u64..10_000, n in 2usize..600,
                                               surface in any::<bool>(), spread in 0.01f64..0.6,
                                               e in proptest::array::uniform9(-1.5e-5f64..1.5e-5)) {
            let pts = cloud(n, seed, surface);
            let index = NnIndex::new(pts.clone(), true).unwrap();
            let a = glam::DMat3::from_cols_array(&e) + glam::DMat3::IDENTITY;
            // σ_max / σ_min of `a` is at most (1 + ‖E‖)/(1 − ‖E‖) with ‖E‖ ≤ 3 × 1.5e-5.
            let factor = (1.0 + 4.5e-5) / (1.0 - 4.5e-5);
            prop_assert!(factor <= MAX_FACTOR);
            let metric = |q: DVec3, y: DVec3| (a * (q - y)).length_squared();
            let queries = cloud(200, seed ^ 0xd157, false);
            let mut scratch = Vec::new();
            for (k, q) in queries.iter().enumerate() {
                let q = *q * (spread / 0.05) * (1.0 + k as f64 / 100.0);
                let want = pts.iter().map(|y| metric(q, *y)).fold(f64::INFINITY, f64::min);
                let got = index.nearest_sq_by(q, factor, |y| metric(q, y), &mut scratch);
                prop_assert_eq!(got, want, "query {:?}", q);
            }
        }
    }

    #[test]
    fn near_ties_need_the_wider_lists() {
        // Two points whose Euclidean distances to the query differ by 1e-6 relative: a
        // distortion of 2e-6 makes the farther one the nearest, and it must be in the list.
        let q = DVec3::new(0.0, 0.0, 0.0);
        let pts = vec![
            DVec3::new(0.010, 0.0, 0.0),
            DVec3::new(0.0, 0.010 * (1.0 + 1e-6), 0.0),
            DVec3::new(0.05, 0.05, 0.05),
            DVec3::new(-0.05, 0.04, -0.03),
        ];
        let index = NnIndex::new(pts.clone(), true).unwrap();
        let a = glam::DMat3::from_diagonal(DVec3::new(1.0 + 2e-6, 1.0, 1.0));
        let metric = |y: DVec3| (a * (q - y)).length_squared();
        let got = index.nearest_sq_by(q, 1.0 + 1e-5, metric, &mut Vec::new());
        assert_eq!(got, metric(pts[1]));
        assert!(metric(pts[1]) < metric(pts[0]));
        assert_eq!(index.nearest_sq(q), (q - pts[0]).length_squared());
    }

    #[test]
    fn queries_on_points_and_cell_boundaries() {
        let pts = cloud(500, 7, true);
        let index = NnIndex::new(pts.clone(), true).unwrap();
        let g = index.grid.as_ref().expect("a 3-D cloud gets a grid");
        // Exactly on points, and on the grid's cell corners (the rounding edge of cell lookup).
        for p in &pts {
            assert_eq!(index.nearest_sq(*p), 0.0);
        }
        for k in 0..g.dims[2] {
            for i in (0..g.dims[0]).step_by(3) {
                let q = g.origin
                    + DVec3::new(i as f64, (i + k) as f64 % g.dims[1] as f64, k as f64) * g.h;
                assert_eq!(index.nearest_sq(q), brute(&pts, q), "{q:?}");
            }
        }
        let (cells, empty, cand) = index.grid_stats().unwrap();
        assert!(empty < cells, "some cells must have lists");
        assert!(cand >= cells - empty, "every non-empty list has a point");
    }

    #[test]
    fn lattice_ties_equal_brute_force() {
        // A regular lattice: queries at lattice-cube centres and edge midpoints have 8 or 4
        // equidistant nearest points.
        let mut pts = Vec::new();
        for i in 0..8 {
            for j in 0..8 {
                for k in 0..6 {
                    pts.push(DVec3::new(i as f64, j as f64, k as f64) * 0.01);
                }
            }
        }
        let index = NnIndex::new(pts.clone(), true).unwrap();
        assert!(index.grid.is_some());
        for i in -2..10 {
            for j in -2..10 {
                for k in -2..8 {
                    for off in [DVec3::splat(0.5), DVec3::new(0.5, 0.0, 0.5), DVec3::ZERO] {
                        let q = (DVec3::new(i as f64, j as f64, k as f64) + off) * 0.01;
                        assert_eq!(index.nearest_sq(q), brute(&pts, q), "{q:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn u32_index_lists_equal_brute_force() {
        // The 32-bit list path (used above 65,536 points), forced on a small set.
        let pts = cloud(400, 11, true);
        let mut index = NnIndex::new(pts.clone(), false).unwrap();
        index.grid = index.build_grid(0);
        assert!(matches!(
            index.grid.as_ref().map(|g| &g.cand),
            Some(Cands::U32(_))
        ));
        let small = NnIndex::new(pts.clone(), true).unwrap();
        assert!(matches!(
            small.grid.as_ref().map(|g| &g.cand),
            Some(Cands::U16(_))
        ));
        for q in cloud(300, 12, false) {
            let q = q * 1.5;
            assert_eq!(small.nearest_sq(q), brute(&pts, q), "{q:?}");
            assert_eq!(index.nearest_sq(q), brute(&pts, q), "{q:?}");
        }
    }

    #[test]
    fn degenerate_sets() {
        // One point, and collinear points: flat bounding boxes must not break the grid.
        let one = vec![DVec3::new(0.01, 0.02, 0.03)];
        let index = NnIndex::new(one.clone(), true).unwrap();
        let q = DVec3::new(0.3, -0.2, 0.9);
        assert_eq!(index.nearest_sq(q), brute(&one, q));
        let line: Vec<DVec3> = (0..50)
            .map(|i| DVec3::new(i as f64 * 1e-3, 0.0, 0.0))
            .collect();
        let index = NnIndex::new(line.clone(), true).unwrap();
        for k in 0..40 {
            let q = DVec3::new(k as f64 * 1.7e-3 - 0.01, 0.001 * (k % 5) as f64, -0.002);
            assert_eq!(index.nearest_sq(q), brute(&line, q));
        }
    }

    #[test]
    fn spatial_order_is_a_permutation() {
        let pts = cloud(300, 3, false);
        let mut o = spatial_order(&pts);
        o.sort_unstable();
        assert_eq!(o, (0..300).collect::<Vec<_>>());
        assert_eq!(spatial_order(&[DVec3::ONE]), vec![0]);
    }
}
