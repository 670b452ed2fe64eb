//! Candidate generation and filtering for one matching branch (docs/estimator.md §6.6): Φ over all pairs of
//! two FPS index sets, each candidate scored by the mean residual over all correspondences,
//! the best fraction kept.
//!
//! The scoring is streamed: no candidate × point buffer exists. Correspondences are stored as
//! structure-of-arrays f32 and processed 8 lanes at a time (AVX2 when the CPU has it, chosen at
//! run time; plain arithmetic, no fused multiply-add, so every code path gives bit-identical
//! scores). Candidates are spread over rayon. The optional early rejection is exact: it never
//! changes the kept set (see [`BranchConfig::early_rejection`]). This module must never keep a
//! NaN-scored candidate or depend on thread timing for its result.

use glam::{Mat3, Vec3};
use rayon::prelude::*;
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicU32, AtomicUsize, Ordering};
use std::sync::Mutex;

use super::ppf::{canonical_rotation, pair_is_degenerate, pair_pose_with};
use super::OrientedPoint;
use crate::dataset::Pose32;
use crate::SolverError;

/// Points per block: the unit of the early-rejection check and of the padding.
const BLOCK: usize = 64;
/// Candidate pairs per rayon task.
const PAIRS_PER_TASK: usize = 128;

/// Settings of one branch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BranchConfig {
    /// Fraction of the valid pairs kept, in (0, 1]: ⌊fraction · N_valid⌋, at least 1
    /// (reference: 0.1).
    pub keep_fraction: f32,
    /// Abandon a candidate once its partial residual sum exceeds the current k-th best total.
    /// Residuals are non-negative and f32 addition is monotone, so the partial sum never
    /// exceeds the final one; the bound is always the k-th best of candidates already fully
    /// scored. A rejected candidate therefore has k strictly better ones and the kept set is
    /// exactly the exhaustive one (tested). To make the bound tight early, the k candidates
    /// with the lowest residual sum over the first 64 correspondences are scored first.
    pub early_rejection: bool,
    /// Drop pairs that are degenerate by [`super::ppf::pair_is_degenerate`] (lever arm below
    /// `min_lever_m`) before counting N_valid. The reference keeps them (false).
    pub drop_degenerate_pairs: bool,
    /// Lever arm in metres for `drop_degenerate_pairs`.
    pub min_lever_m: f32,
}

impl Default for BranchConfig {
    fn default() -> Self {
        Self {
            keep_fraction: 0.1,
            early_rejection: true,
            drop_degenerate_pairs: false,
            min_lever_m: 1e-4,
        }
    }
}

/// One kept candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoredCandidate {
    /// Model side to scene side, `x_s = R x_m + t` (metres).
    pub pose: Pose32,
    /// Mean residual ‖s_k − (R m_k + t)‖ over all correspondences, metres.
    pub score: f32,
    /// The pair (reference index from A, second index from B) into the correspondences.
    pub pair: (u32, u32),
}

/// The outcome of one branch.
#[derive(Debug, Clone, PartialEq)]
pub struct BranchResult {
    /// Kept candidates, best (lowest score) first; ties by pair order.
    pub kept: Vec<ScoredCandidate>,
    /// Number of pairs formed (same index skipped, degenerate ones if dropped).
    pub n_valid: usize,
    /// Candidates abandoned by the early rejection before their full score.
    pub rejected_early: usize,
}

/// Correspondences as structure of arrays (f32) for the scoring kernel, zero-padded to a
/// multiple of the block size (padding is masked out of every sum).
#[derive(Debug, Clone, Default)]
pub struct Soa {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    len: usize,
}

impl Soa {
    /// From points.
    pub fn new(p: impl Iterator<Item = Vec3>) -> Self {
        let mut s = Soa::default();
        for v in p {
            s.x.push(v.x);
            s.y.push(v.y);
            s.z.push(v.z);
        }
        s.len = s.x.len();
        let padded = s.len.div_ceil(BLOCK) * BLOCK;
        s.x.resize(padded, 0.0);
        s.y.resize(padded, 0.0);
        s.z.resize(padded, 0.0);
        s
    }

    /// Number of points (without padding).
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The first `n` points (all if fewer).
    pub fn prefix(&self, n: usize) -> Soa {
        let n = n.min(self.len);
        Soa::new((0..n).map(|i| Vec3::new(self.x[i], self.y[i], self.z[i])))
    }
}

/// Fixed-order sum of the block accumulators (the same order on every call).
#[inline(always)]
fn hsum(a: &[f32; BLOCK]) -> f32 {
    let mut t = [0.0f32; 8];
    for k in 0..BLOCK / 8 {
        for l in 0..8 {
            t[l] += a[k * 8 + l];
        }
    }
    ((t[0] + t[1]) + (t[2] + t[3])) + ((t[4] + t[5]) + (t[6] + t[7]))
}

/// Adds the residuals of one block of points to the per-position accumulators.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn block<const MASK: bool>(
    acc: &mut [f32; BLOCK],
    r: &[f32; 9],
    t: &[f32; 3],
    sx: &[f32; BLOCK],
    sy: &[f32; BLOCK],
    sz: &[f32; BLOCK],
    mx: &[f32; BLOCK],
    my: &[f32; BLOCK],
    mz: &[f32; BLOCK],
    valid: usize,
) {
    for j in 0..BLOCK {
        let px = r[0] * mx[j] + r[1] * my[j] + r[2] * mz[j] + t[0];
        let py = r[3] * mx[j] + r[4] * my[j] + r[5] * mz[j] + t[1];
        let pz = r[6] * mx[j] + r[7] * my[j] + r[8] * mz[j] + t[2];
        let dx = sx[j] - px;
        let dy = sy[j] - py;
        let dz = sz[j] - pz;
        let e = (dx * dx + dy * dy + dz * dz).sqrt();
        acc[j] += if MASK && j >= valid { 0.0 } else { e };
    }
}

/// Sum of residuals ‖s_k − (R m_k + t)‖; `None` as soon as a partial sum exceeds `bound`.
#[inline(always)]
fn residual_sum_impl(r: &[f32; 9], t: &[f32; 3], s: &Soa, m: &Soa, bound: f32) -> Option<f32> {
    let (sx, _) = s.x.as_chunks::<BLOCK>();
    let (sy, _) = s.y.as_chunks::<BLOCK>();
    let (sz, _) = s.z.as_chunks::<BLOCK>();
    let (mx, _) = m.x.as_chunks::<BLOCK>();
    let (my, _) = m.y.as_chunks::<BLOCK>();
    let (mz, _) = m.z.as_chunks::<BLOCK>();
    let nb = sx.len().min(mx.len());
    let full = s.len / BLOCK;
    let mut acc = [0.0f32; BLOCK];
    for b in 0..nb {
        if b < full {
            block::<false>(
                &mut acc, r, t, &sx[b], &sy[b], &sz[b], &mx[b], &my[b], &mz[b], BLOCK,
            );
            if hsum(&acc) > bound {
                return None;
            }
        } else {
            let valid = s.len - b * BLOCK;
            block::<true>(
                &mut acc, r, t, &sx[b], &sy[b], &sz[b], &mx[b], &my[b], &mz[b], valid,
            );
        }
    }
    let total = hsum(&acc);
    if total > bound || total.is_nan() {
        None
    } else {
        Some(total)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn residual_sum_avx2(r: &[f32; 9], t: &[f32; 3], s: &Soa, m: &Soa, bound: f32) -> Option<f32> {
    residual_sum_impl(r, t, s, m, bound)
}

/// Residual sum with the widest kernel the CPU supports (identical results on every path).
#[inline]
#[allow(unsafe_code)] // calls the AVX2 instance behind a runtime check
fn residual_sum(pose: &Pose32, s: &Soa, m: &Soa, bound: f32) -> Option<f32> {
    let rr = pose.r.transpose().to_cols_array(); // row-major
    let t = pose.t.to_array();
    #[cfg(target_arch = "x86_64")]
    {
        if crate::dataset::simd::avx2() {
            // SAFETY: `crate::dataset::simd::avx2()` returned true just above, so the CPU supports
            // AVX2, the only requirement of the `target_feature(enable = "avx2")` function.
            return unsafe { residual_sum_avx2(&rr, &t, s, m, bound) };
        }
    }
    residual_sum_impl(&rr, &t, s, m, bound)
}

/// Mean residual (metres) of `pose` over the correspondences `scene[k] ↔ model[k]`:
/// `(1/N) Σ ‖s_k − (R m_k + t)‖`, with the solver's kernel. NaN when empty.
pub fn mean_residual(pose: &Pose32, scene: &Soa, model: &Soa) -> f32 {
    match residual_sum(pose, scene, model, f32::INFINITY) {
        Some(s) => s / scene.len() as f32,
        None => f32::NAN,
    }
}

/// Validated, normalised inputs of a branch.
pub(crate) struct Prepared {
    pub scene_p: Vec<Vec3>,
    pub scene_n: Vec<Vec3>,
    pub model_p: Vec<Vec3>,
    pub model_n: Vec<Vec3>,
    pub scene: Soa,
    pub model: Soa,
}

/// Checks the correspondences (equal lengths ≥ 3, finite, non-zero normals, not all coincident
/// on either side) and normalises the normals.
pub(crate) fn prepare(
    scene: &[OrientedPoint],
    model: &[OrientedPoint],
) -> Result<Prepared, SolverError> {
    if scene.len() != model.len() {
        return Err(SolverError::LengthMismatch {
            what: "scene vs model correspondences",
            left: scene.len(),
            right: model.len(),
        });
    }
    if scene.len() < 3 {
        return Err(SolverError::TooFewPoints {
            what: "correspondences",
            got: scene.len(),
            need: 3,
        });
    }
    let split = |what_p: &'static str, what_n: &'static str, v: &[OrientedPoint]| {
        let p: Vec<Vec3> = v.iter().map(|o| o.p).collect();
        crate::geometry::check_finite(what_p, &p)?;
        let n: Vec<Vec3> = v.iter().map(|o| o.n).collect();
        let n = crate::geometry::normalized_normals(what_n, &n)?;
        let extent = p.iter().map(|q| q.distance(p[0])).fold(0.0f32, f32::max);
        if extent.is_nan() || extent <= 1e-9 {
            return Err(SolverError::Degenerate {
                what: what_p,
                why: "all points coincide",
            });
        }
        Ok::<_, SolverError>((p, n))
    };
    let (scene_p, scene_n) = split("scene points", "scene normals", scene)?;
    let (model_p, model_n) = split("model points", "model normals", model)?;
    Ok(Prepared {
        scene: Soa::new(scene_p.iter().copied()),
        model: Soa::new(model_p.iter().copied()),
        scene_p,
        scene_n,
        model_p,
        model_n,
    })
}

/// Candidate generation, scoring and filtering for one branch on validated input.
pub(crate) fn run_branch(
    prep: &Prepared,
    a: &[u32],
    b: &[u32],
    cfg: &BranchConfig,
) -> Result<BranchResult, SolverError> {
    if !(cfg.keep_fraction > 0.0 && cfg.keep_fraction <= 1.0) {
        return Err(SolverError::BadConfig {
            what: "keep_fraction must be in (0, 1]",
        });
    }
    let n = prep.scene_p.len();
    if a.iter().chain(b).any(|&i| i as usize >= n) {
        return Err(SolverError::BadConfig {
            what: "FPS index out of range",
        });
    }
    // Canonical rotations of the reference points, both sides.
    let rg: Vec<(Mat3, Mat3)> = a
        .iter()
        .map(|&i| {
            (
                canonical_rotation(prep.scene_n[i as usize]),
                canonical_rotation(prep.model_n[i as usize]),
            )
        })
        .collect();
    let pairs = candidate_pairs(prep, a, b, cfg);
    let n_valid = pairs.len();
    if n_valid == 0 {
        return Err(SolverError::NoCandidates {
            what: "point pairs",
        });
    }
    let k = ((cfg.keep_fraction as f64 * n_valid as f64).floor() as usize).clamp(1, n_valid);
    let pose_of = |&(ia, rb): &(u32, u32)| {
        let ra = a[ia as usize] as usize;
        let rb = rb as usize;
        let (rgs, rgm) = &rg[ia as usize];
        pair_pose_with(
            rgs,
            prep.scene_p[ra],
            prep.scene_p[rb],
            rgm,
            prep.model_p[ra],
            prep.model_p[rb],
        )
    };
    let (best, rejected_early) = k_best(prep, &pairs, k, cfg.early_rejection, &pose_of);
    let inv_n = 1.0 / n as f32;
    let kept = best
        .into_iter()
        .map(|(bits, idx)| {
            let pr = &pairs[idx as usize];
            ScoredCandidate {
                pose: pose_of(pr),
                score: f32::from_bits(bits) * inv_n,
                pair: (a[pr.0 as usize], pr.1),
            }
        })
        .collect();
    Ok(BranchResult {
        kept,
        n_valid,
        rejected_early,
    })
}

/// Every (reference, second) point pair of the branch as (index into `a`, index of the second
/// point), skipping a point paired with itself and, when configured, degenerate pairs.
fn candidate_pairs(prep: &Prepared, a: &[u32], b: &[u32], cfg: &BranchConfig) -> Vec<(u32, u32)> {
    let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(a.len() * b.len());
    for (ia, &ra) in a.iter().enumerate() {
        for &rb in b {
            if ra == rb {
                continue;
            }
            if cfg.drop_degenerate_pairs {
                let (ra_, rb_) = (ra as usize, rb as usize);
                if pair_is_degenerate(
                    prep.scene_p[ra_],
                    prep.scene_n[ra_],
                    prep.scene_p[rb_],
                    prep.model_p[ra_],
                    prep.model_n[ra_],
                    prep.model_p[rb_],
                    cfg.min_lever_m,
                ) {
                    continue;
                }
            }
            pairs.push((ia as u32, rb));
        }
    }
    pairs
}

/// The `k` candidates of least residual sum as (sum bits, pair index), ascending, and how many
/// were rejected early. Sums are non-negative f32, so their bits order as the values.
fn k_best<F>(
    prep: &Prepared,
    pairs: &[(u32, u32)],
    k: usize,
    early_rejection: bool,
    pose_of: &F,
) -> (Vec<(u32, u32)>, usize)
where
    F: Fn(&(u32, u32)) -> Pose32 + Sync,
{
    let n_valid = pairs.len();
    // Max-heap of the k best.
    let heap: Mutex<BinaryHeap<(u32, u32)>> = Mutex::new(BinaryHeap::with_capacity(k + 1));
    let bound = AtomicU32::new(f32::INFINITY.to_bits());
    let rejected = AtomicUsize::new(0);
    let score_all = |idx: &[u32]| {
        idx.par_chunks(PAIRS_PER_TASK).for_each(|chunk| {
            let mut survivors: Vec<(u32, u32)> = Vec::with_capacity(chunk.len());
            let mut rej = 0usize;
            for &ci in chunk {
                let pose = pose_of(&pairs[ci as usize]);
                let bd = if early_rejection {
                    f32::from_bits(bound.load(Ordering::Relaxed))
                } else {
                    f32::INFINITY
                };
                match residual_sum(&pose, &prep.scene, &prep.model, bd) {
                    Some(s) => survivors.push((s.to_bits(), ci)),
                    None => rej += 1,
                }
            }
            rejected.fetch_add(rej, Ordering::Relaxed);
            let mut h = heap.lock().unwrap_or_else(|e| e.into_inner());
            for s in survivors {
                if h.len() < k {
                    h.push(s);
                } else if let Some(&top) = h.peek() {
                    if s < top {
                        h.pop();
                        h.push(s);
                    }
                }
            }
            if h.len() == k {
                if let Some(&(top, _)) = h.peek() {
                    bound.fetch_min(top, Ordering::Relaxed);
                }
            }
        });
    };
    let all: Vec<u32> = (0..n_valid as u32).collect();
    if early_rejection && k < n_valid {
        // Warm start for a tight bound: rank all candidates by their residual sum over the
        // first block of points, score the k most promising fully, then the rest with the
        // bound. The order only affects speed, never the kept set.
        let head_s = prep.scene.prefix(BLOCK);
        let head_m = prep.model.prefix(BLOCK);
        let mut pre: Vec<(u32, u32)> = all
            .par_iter()
            .map(|&ci| {
                let pose = pose_of(&pairs[ci as usize]);
                let s = residual_sum(&pose, &head_s, &head_m, f32::INFINITY);
                (s.unwrap_or(f32::INFINITY).to_bits(), ci)
            })
            .collect();
        pre.select_nth_unstable(k - 1);
        let (first, rest) = pre.split_at(k);
        let first: Vec<u32> = first.iter().map(|p| p.1).collect();
        let rest: Vec<u32> = rest.iter().map(|p| p.1).collect();
        score_all(&first);
        score_all(&rest);
    } else {
        score_all(&all);
    }
    let mut best = heap
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_vec();
    best.sort_unstable();
    (best, rejected.into_inner())
}

/// One branch from raw correspondences: `scene[k] ↔ model[k]` (scene side in the scene frame,
/// model side in the model frame, metres), reference indices `a` and second indices `b` (e.g.
/// two FPS runs). Returns the kept candidates, best first.
pub fn branch_candidates(
    scene: &[OrientedPoint],
    model: &[OrientedPoint],
    a: &[u32],
    b: &[u32],
    cfg: &BranchConfig,
) -> Result<BranchResult, SolverError> {
    let prep = prepare(scene, model)?;
    run_branch(&prep, a, b, cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Quat;
    use proptest::prelude::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Random correspondences: exact under `truth` except for a fraction of outliers.
    fn data(seed: u64, n: usize, outliers: f32) -> (Vec<OrientedPoint>, Vec<OrientedPoint>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut v = || Vec3::new(rng.random::<f32>(), rng.random(), rng.random()) - 0.5;
        let truth = Pose32::new(
            Mat3::from_quat(Quat::from_axis_angle(v().normalize(), 1.0)),
            Vec3::new(0.05, -0.02, 0.7),
        );
        let mut scene = Vec::new();
        let mut model = Vec::new();
        for i in 0..n {
            let m = v() * 0.1;
            let nm = v().normalize();
            let (s, ns) = if (i as f32) < outliers * n as f32 {
                (v() * 0.2, v().normalize())
            } else {
                (truth.apply(m), truth.r * nm)
            };
            scene.push(OrientedPoint { p: s, n: ns });
            model.push(OrientedPoint { p: m, n: nm });
        }
        (scene, model)
    }

    #[test]
    fn kernel_matches_naive_f64() {
        let (scene, model) = data(1, 203, 0.3);
        let prep = prepare(&scene, &model).unwrap();
        let pose = Pose32::new(Mat3::from_rotation_z(0.3), Vec3::new(0.1, 0.0, 0.5));
        let got = mean_residual(&pose, &prep.scene, &prep.model) as f64;
        let want = scene
            .iter()
            .zip(&model)
            .map(|(s, m)| (s.p.as_dvec3() - pose.to_f64().apply(m.p.as_dvec3())).length())
            .sum::<f64>()
            / 203.0;
        assert!((got - want).abs() < 1e-6 * want.max(1.0), "{got} vs {want}");
    }

    /// The AVX2 instance of the kernel gives the same bits as the baseline one: residual sums
    /// (complete, and abandoned at a bound) over a length that is not a multiple of the block,
    /// and a whole branch's kept candidates.
    #[test]
    fn avx2_and_baseline_paths_give_identical_bits() {
        use crate::dataset::simd;
        if !simd::cpu_has_avx2() {
            crate::dataset::test_skip::skip(
                crate::dataset::test_skip::Need::Platform,
                "this CPU has no AVX2, so there is only the baseline path",
            );
            return;
        }
        let (scene, model) = data(2, 203, 0.3);
        let prep = prepare(&scene, &model).unwrap();
        let bits = |s: Option<f32>| s.map(f32::to_bits);
        for k in 0..8 {
            let pose = Pose32::new(
                Mat3::from_rotation_z(0.4 * k as f32) * Mat3::from_rotation_x(0.1 * k as f32),
                Vec3::new(0.02 * k as f32, -0.01, 0.6),
            );
            let total = residual_sum(&pose, &prep.scene, &prep.model, f32::INFINITY);
            assert!(total.is_some_and(|t| t > 0.0));
            for bound in [f32::INFINITY, total.unwrap(), 0.5 * total.unwrap()] {
                let wide = residual_sum(&pose, &prep.scene, &prep.model, bound);
                let base =
                    simd::on_baseline(|| residual_sum(&pose, &prep.scene, &prep.model, bound));
                assert_eq!(bits(wide), bits(base), "pose {k}, bound {bound}");
            }
        }
        let a: Vec<u32> = (0..203).step_by(5).collect();
        let b: Vec<u32> = (0..203).step_by(7).collect();
        let cfg = BranchConfig::default();
        let wide = branch_candidates(&scene, &model, &a, &b, &cfg).unwrap();
        let base = simd::on_baseline(|| branch_candidates(&scene, &model, &a, &b, &cfg)).unwrap();
        assert_eq!(wide.n_valid, base.n_valid);
        assert_eq!(wide.kept.len(), base.kept.len());
        for (w, b) in wide.kept.iter().zip(&base.kept) {
            assert_eq!((w.pair, w.score.to_bits()), (b.pair, b.score.to_bits()));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn early_rejection_keeps_exactly_the_exhaustive_set(
            seed in 0u64..1000, n in 20usize..150, outl in 0.0f32..0.6, frac in 0.02f32..0.5
        ) {
            let (scene, model) = data(seed, n, outl);
            let a: Vec<u32> = (0..n as u32).step_by(3).collect();
            let b: Vec<u32> = (0..n as u32).step_by(2).collect();
            let cfg = BranchConfig { keep_fraction: frac, ..Default::default() };
            let fast = branch_candidates(&scene, &model, &a, &b, &cfg).unwrap();
            let slow = branch_candidates(&scene, &model, &a, &b, &BranchConfig { early_rejection: false, ..cfg }).unwrap();
            prop_assert_eq!(slow.rejected_early, 0);
            prop_assert_eq!(fast.n_valid, slow.n_valid);
            prop_assert_eq!(&fast.kept, &slow.kept);
            prop_assert_eq!(fast.kept.len(), ((frac as f64 * fast.n_valid as f64).floor() as usize).max(1));
            // Kept = the k lowest of all scores, sorted.
            for w in fast.kept.windows(2) {
                prop_assert!(w[0].score <= w[1].score);
            }
        }
    }

    #[test]
    fn pairs_skip_equal_indices_and_count_valid() {
        let (scene, model) = data(5, 30, 0.0);
        let a: Vec<u32> = (0..10).collect();
        let b: Vec<u32> = (5..15).collect();
        let r = branch_candidates(&scene, &model, &a, &b, &BranchConfig::default()).unwrap();
        assert_eq!(r.n_valid, 100 - 5);
        assert_eq!(r.kept.len(), 9);
        // Exact data: every kept candidate is the truth, residual ~0.
        assert!(r.kept.iter().all(|c| c.score < 1e-5));
        let all_same = branch_candidates(&scene, &model, &a, &a, &BranchConfig::default());
        assert_eq!(all_same.unwrap().n_valid, 90);
        let one = branch_candidates(&scene, &model, &[3], &[3], &BranchConfig::default());
        assert!(matches!(one, Err(SolverError::NoCandidates { .. })));
    }
}
