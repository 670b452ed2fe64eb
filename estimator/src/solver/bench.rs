//! The solver benchmark behind `bico bench solver`: BiCo-Net's inference geometry on one
//! synthetic instance of the reference size (Z = 100, N = M = 1000: 2 × ~9,900 candidates
//! scored over 1000 correspondences, filtering and ensemble included, plus the four FPS runs and
//! the scene normals), timed per stage, with and without the exact early rejection.
//!
//! The instance is generated from the seed (a box-shaped object, 1 mm / 2 mm noise, 20 %
//! outlier predictions, 1000 PoseReg hypotheses), so runs are comparable. This module only
//! measures; it never asserts timings (tests do not call it with large sizes).

use glam::{Mat3, Quat, Vec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt;
use std::time::Instant;

use super::candidates::{prepare, run_branch};
use super::{average_poses, fps_seed, spread, AveragingMode, BranchConfig, OrientedPoint};
use crate::dataset::pose::{geodesic_angle, project_to_so3};
use crate::dataset::Pose32;
use crate::geometry::{estimate_normals, farthest_point_sampling, FpsStart, NormalParams};

/// Per-stage medians in milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StageTimes {
    /// The four FPS runs (A_S, B_S, A_M, B_M).
    pub fps_ms: f64,
    /// PCA normals of the N scene points.
    pub normals_ms: f64,
    /// BCM-S: candidates, scoring, filtering.
    pub bcm_s_ms: f64,
    /// BCM-M: candidates, scoring, filtering.
    pub bcm_m_ms: f64,
    /// Ensemble of T_PR ∪ T_BCM-S ∪ T_BCM-M (parity mean) and its spread.
    pub ensemble_ms: f64,
    /// Everything above, timed as one (median of the per-rep totals).
    pub total_ms: f64,
}

/// The result of [`bench_solver`].
#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    /// Repetitions measured.
    pub reps: usize,
    /// FPS samples per set.
    pub z: usize,
    /// Correspondences per branch (N = M).
    pub n: usize,
    /// Rayon threads used.
    pub threads: usize,
    /// Median of the four FPS runs, ms (early rejection on).
    pub fps_ms: f64,
    /// Median normals, ms.
    pub normals_ms: f64,
    /// Median BCM-S branch, ms.
    pub bcm_s_ms: f64,
    /// Median BCM-M branch, ms.
    pub bcm_m_ms: f64,
    /// Median ensemble, ms.
    pub ensemble_ms: f64,
    /// Median total, ms: the figure of the last line.
    pub total_ms: f64,
    /// The same stages with the early rejection off (exhaustive scoring).
    pub exhaustive: StageTimes,
    /// Fraction of candidates abandoned early (both branches).
    pub rejected_fraction: f64,
    /// Rotation error (degrees) and translation error (metres) of the ensemble pose.
    pub error_deg_m: (f64, f64),
}

/// Gaussian sample by Box–Muller (synthetic workloads and tests).
pub(crate) fn gauss(rng: &mut ChaCha8Rng) -> f32 {
    let u: f32 = rng.random::<f32>().max(1e-7);
    let v: f32 = rng.random();
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f32::consts::PI * v).cos()
}

fn gvec(rng: &mut ChaCha8Rng) -> Vec3 {
    Vec3::new(gauss(rng), gauss(rng), gauss(rng))
}

/// Points on a 10 × 8 × 6 cm box surface with their outward normals (model frame).
pub(crate) fn box_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<OrientedPoint> {
    let h = Vec3::new(0.05, 0.04, 0.03);
    (0..n)
        .map(|_| {
            let face = rng.random_range(0..6usize);
            let ax = face % 3;
            let sign = if face < 3 { 1.0 } else { -1.0 };
            let mut p = Vec3::new(
                rng.random_range(-h.x..h.x),
                rng.random_range(-h.y..h.y),
                rng.random_range(-h.z..h.z),
            );
            p[ax] = sign * h[ax];
            let mut n = Vec3::ZERO;
            n[ax] = sign;
            OrientedPoint { p, n }
        })
        .collect()
}

/// One synthetic BiCo-Net instance (frames as in [`crate::solver::BicoPrediction`]).
#[derive(Debug, Clone)]
pub struct Workload {
    /// The true pose, model to (centred) camera.
    pub truth: Pose32,
    /// Observed scene points (1 mm noise), without normals.
    pub scene_p: Vec<Vec3>,
    /// BCM-S predictions, one per scene point (2 mm noise, 20 % outliers).
    pub pred_model: Vec<OrientedPoint>,
    /// CAD points with normals.
    pub cad: Vec<OrientedPoint>,
    /// BCM-M predictions, one per CAD point (2 mm noise, 20 % outliers).
    pub pred_scene: Vec<OrientedPoint>,
    /// PoseReg hypotheses (≈1.7° and 5 mm noise).
    pub pose_reg: Vec<Pose32>,
}

/// The benchmark's synthetic instance with N = M = `n`, generated from `seed`.
pub fn workload(seed: u64, n: usize) -> Workload {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let truth = Pose32::new(
        Mat3::from_quat(Quat::from_axis_angle(gvec(&mut rng).normalize(), 1.3)),
        Vec3::new(0.01, -0.02, 0.03),
    );
    let outlier = |rng: &mut ChaCha8Rng| rng.random::<f32>() < 0.2;
    let obs = box_points(&mut rng, n);
    let scene_p: Vec<Vec3> = obs
        .iter()
        .map(|o| truth.apply(o.p) + gvec(&mut rng) * 1e-3)
        .collect();
    let pred_model = obs
        .iter()
        .map(|o| {
            if outlier(&mut rng) {
                OrientedPoint {
                    p: gvec(&mut rng) * 0.05,
                    n: gvec(&mut rng),
                }
            } else {
                OrientedPoint {
                    p: o.p + gvec(&mut rng) * 2e-3,
                    n: o.n + gvec(&mut rng) * 0.1,
                }
            }
        })
        .collect();
    let cad = box_points(&mut rng, n);
    let pred_scene = cad
        .iter()
        .map(|c| {
            if outlier(&mut rng) {
                OrientedPoint {
                    p: truth.t + gvec(&mut rng) * 0.05,
                    n: gvec(&mut rng),
                }
            } else {
                OrientedPoint {
                    p: truth.apply(c.p) + gvec(&mut rng) * 2e-3,
                    n: truth.r * c.n + gvec(&mut rng) * 0.1,
                }
            }
        })
        .collect();
    let pose_reg = (0..n)
        .map(|_| {
            let d = Mat3::from_quat(Quat::from_scaled_axis(gvec(&mut rng) * 0.03));
            Pose32::new(d * truth.r, truth.t + gvec(&mut rng) * 5e-3)
        })
        .collect();
    Workload {
        truth,
        scene_p,
        pred_model,
        cad,
        pred_scene,
        pose_reg,
    }
}

struct RepTimes {
    t: [f64; 6],
    rejected: usize,
    scored: usize,
    err: (f64, f64),
}

fn run_once(inst: &Workload, z: usize, seed: u64, early: bool) -> RepTimes {
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let start = Instant::now();
    let t0 = Instant::now();
    let sp = &inst.scene_p;
    let cp: Vec<Vec3> = inst.cad.iter().map(|c| c.p).collect();
    let fps = |p: &[Vec3], i| {
        farthest_point_sampling(
            p,
            z,
            FpsStart::Random {
                seed: fps_seed(seed, i),
            },
        )
        .expect("bench FPS")
    };
    let (a_s, b_s, a_m, b_m) = (fps(sp, 0), fps(sp, 1), fps(&cp, 2), fps(&cp, 3));
    let fps_ms = ms(t0);
    let t0 = Instant::now();
    let normals = estimate_normals(sp, &NormalParams::default())
        .expect("bench normals")
        .normals;
    let normals_ms = ms(t0);
    let cfg = BranchConfig {
        early_rejection: early,
        ..Default::default()
    };
    let t0 = Instant::now();
    let scene: Vec<OrientedPoint> = sp
        .iter()
        .zip(&normals)
        .map(|(&p, &n)| OrientedPoint { p, n })
        .collect();
    let ps = prepare(&scene, &inst.pred_model).expect("bench BCM-S input");
    let bs = run_branch(&ps, &a_s, &b_s, &cfg).expect("bench BCM-S");
    let bcm_s_ms = ms(t0);
    let t0 = Instant::now();
    let pm = prepare(&inst.pred_scene, &inst.cad).expect("bench BCM-M input");
    let bm = run_branch(&pm, &a_m, &b_m, &cfg).expect("bench BCM-M");
    let bcm_m_ms = ms(t0);
    let t0 = Instant::now();
    let all: Vec<Pose32> = inst
        .pose_reg
        .iter()
        .copied()
        .chain(bs.kept.iter().map(|c| c.pose))
        .chain(bm.kept.iter().map(|c| c.pose))
        .collect();
    let pose = average_poses(&all, AveragingMode::Parity).expect("bench ensemble");
    let _spread = spread(&all, &pose).expect("bench spread");
    let ensemble_ms = ms(t0);
    let total = ms(start);
    let r = project_to_so3(&pose.r).expect("bench projection");
    RepTimes {
        t: [fps_ms, normals_ms, bcm_s_ms, bcm_m_ms, ensemble_ms, total],
        rejected: bs.rejected_early + bm.rejected_early,
        scored: bs.n_valid + bm.n_valid,
        err: (
            geodesic_angle(&r, &inst.truth.r.as_dmat3()).to_degrees(),
            pose.t.distance(inst.truth.t.as_dvec3()),
        ),
    }
}

fn medians(reps: &[RepTimes]) -> StageTimes {
    let med = |k: usize| {
        let mut v: Vec<f64> = reps.iter().map(|r| r.t[k]).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        let m = v.len() / 2;
        if v.len() % 2 == 1 {
            v[m]
        } else {
            0.5 * (v[m - 1] + v[m])
        }
    };
    StageTimes {
        fps_ms: med(0),
        normals_ms: med(1),
        bcm_s_ms: med(2),
        bcm_m_ms: med(3),
        ensemble_ms: med(4),
        total_ms: med(5),
    }
}

/// Runs the solver workload (Z = 100, N = M = 1000) `reps` times (at least 1; one warm-up run
/// first) with early rejection on and off, and returns per-stage medians in milliseconds.
/// `seed` fixes the synthetic instance and the FPS starts.
pub fn bench_solver(reps: usize, seed: u64) -> BenchReport {
    bench_solver_sized(reps, seed, 100, 1000)
}

/// [`bench_solver`] with another Z and N = M (for quick checks).
pub fn bench_solver_sized(reps: usize, seed: u64, z: usize, n: usize) -> BenchReport {
    let reps = reps.max(1);
    let inst = workload(seed, n);
    let _ = run_once(&inst, z, seed, true);
    let mut fast = Vec::with_capacity(reps);
    let mut slow = Vec::with_capacity(reps);
    for rep in 0..reps {
        let s = seed.wrapping_add(rep as u64);
        fast.push(run_once(&inst, z, s, true));
        slow.push(run_once(&inst, z, s, false));
    }
    let f = medians(&fast);
    let rejected: usize = fast.iter().map(|r| r.rejected).sum();
    let scored: usize = fast.iter().map(|r| r.scored).sum();
    BenchReport {
        reps,
        z,
        n,
        threads: rayon::current_num_threads(),
        fps_ms: f.fps_ms,
        normals_ms: f.normals_ms,
        bcm_s_ms: f.bcm_s_ms,
        bcm_m_ms: f.bcm_m_ms,
        ensemble_ms: f.ensemble_ms,
        total_ms: f.total_ms,
        exhaustive: medians(&slow),
        rejected_fraction: rejected as f64 / scored.max(1) as f64,
        error_deg_m: fast[0].err,
    }
}

impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let e = &self.exhaustive;
        writeln!(
            f,
            "solver bench: Z = {}, N = M = {}, {} reps, {} threads (median ms)",
            self.z, self.n, self.reps, self.threads
        )?;
        writeln!(
            f,
            "{:<12} {:>16} {:>12}",
            "stage", "early rejection", "exhaustive"
        )?;
        let rows = [
            ("fps (4 runs)", self.fps_ms, e.fps_ms),
            ("normals", self.normals_ms, e.normals_ms),
            ("bcm_s", self.bcm_s_ms, e.bcm_s_ms),
            ("bcm_m", self.bcm_m_ms, e.bcm_m_ms),
            ("ensemble", self.ensemble_ms, e.ensemble_ms),
            ("total", self.total_ms, e.total_ms),
        ];
        for (name, a, b) in rows {
            writeln!(f, "{name:<12} {a:>16.2} {b:>12.2}")?;
        }
        writeln!(
            f,
            "candidates rejected early: {:.1} %; ensemble error {:.3} deg, {:.2} mm",
            self.rejected_fraction * 100.0,
            self.error_deg_m.0,
            self.error_deg_m.1 * 1e3
        )?;
        write!(f, "solver median ms (both branches): {:.2}", self.total_ms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_bench_runs_and_reports() {
        let r = bench_solver_sized(1, 3, 20, 120);
        let s = r.to_string();
        let last = s.lines().last().unwrap();
        assert!(
            last.starts_with("solver median ms (both branches): "),
            "{last}"
        );
        let v: f64 = last.rsplit(' ').next().unwrap().parse().unwrap();
        assert!(v >= 0.0 && v.is_finite());
        // The synthetic instance is solvable: the ensemble lands near the truth.
        assert!(
            r.error_deg_m.0 < 5.0 && r.error_deg_m.1 < 0.01,
            "{:?}",
            r.error_deg_m
        );
    }
}
