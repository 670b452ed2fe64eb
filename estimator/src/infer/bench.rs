//! The inference benchmark behind `bico bench infer`: one synthetic instance through a freshly
//! initialised network and the `full` variant's point-pair branches and ensemble, timed per
//! stage, with the process's peak memory. It only measures; it never asserts timings.

use std::fmt;
use std::time::Instant;

use crate::dataset::io::peak_rss_mib;
use crate::dataset::metrics::median;
use crate::dataset::Pose;

/// The result of [`bench_infer`]: medians per instance, ms, and the peak memory.
#[derive(Debug, Clone, PartialEq)]
pub struct InferBenchReport {
    /// Configuration name (`small` or `paper`).
    pub config: String,
    /// N, M, crop side.
    pub sizes: (usize, usize, usize),
    /// Repetitions measured (after one warm-up).
    pub reps: usize,
    /// Rayon threads.
    pub threads: usize,
    /// Network forward on the inference device (host tensors in and out).
    pub forward_ms: f64,
    /// Both point-pair branches (Z = 100) and the ensemble of the `full` variant.
    pub solver_ms: f64,
    /// Forward + branches + ensemble, timed as one.
    pub end_to_end_ms: f64,
    /// Peak resident memory of the process (MiB), when known.
    pub peak_rss_mib: Option<f64>,
}

impl fmt::Display for InferBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (n, m, crop) = self.sizes;
        writeln!(
            f,
            "inference, `{}` (N={n} M={m} crop={crop}px, Z=100, full), {} threads, median of {}:",
            self.config, self.threads, self.reps
        )?;
        writeln!(f, "  forward            {:8.1} ms", self.forward_ms)?;
        writeln!(f, "  branches+ensemble  {:8.1} ms", self.solver_ms)?;
        writeln!(f, "  peak RSS           {}", fmt_mib(self.peak_rss_mib))?;
        write!(
            f,
            "end-to-end ms/instance: {:.1} ({:.2} instances/s)",
            self.end_to_end_ms,
            1e3 / self.end_to_end_ms
        )
    }
}

pub(crate) fn fmt_mib(v: Option<f64>) -> String {
    v.map_or("unknown".into(), |v| format!("{v:.0} MiB"))
}

/// Times inference of one synthetic instance with a freshly initialised network of `config`
/// (seeded from `seed`) on the flex CPU device: forward, the `full` variant's branches and
/// ensemble, and both together, `reps` times each after a warm-up.
pub fn bench_infer(
    config: &crate::net::BicoNetConfig,
    name: &str,
    reps: usize,
    seed: u64,
) -> InferBenchReport {
    use crate::infer::{forward_sample, infer_instance, InferOptions, Method, Variant};
    use crate::sample::InstanceSample;
    use burn::tensor::Device;

    let dev = Device::flex();
    dev.seed(seed);
    let net = crate::net::BicoNet::new(config, &dev);
    let truth = Pose::from_axis_angle(glam::DVec3::new(0.2, 0.9, -0.4).normalize(), 1.0);
    let truth = Pose::new(truth.r, glam::DVec3::new(0.03, -0.02, 0.7));
    let s = InstanceSample::synthetic(
        &truth,
        (config.crop, config.crop),
        (config.n_points, config.m_points, config.k_points),
        seed,
    );
    let opts = InferOptions::default();
    let full = [Variant::new(Method::Full)];
    let out = forward_sample(&net, &s, &dev).expect("synthetic sample"); // warm-up: lazy parameter initialisation
    let _ = infer_instance(&s, Some(&out), &full, &opts, 0.0);
    let time = |f: &mut dyn FnMut()| {
        let t = Instant::now();
        f();
        t.elapsed().as_secs_f64() * 1e3
    };
    let reps = reps.max(1);
    let mut fwd = Vec::with_capacity(reps);
    let mut sol = Vec::with_capacity(reps);
    let mut e2e = Vec::with_capacity(reps);
    for _ in 0..reps {
        fwd.push(time(&mut || {
            std::hint::black_box(forward_sample(&net, &s, &dev).expect("synthetic sample"));
        }));
        sol.push(time(&mut || {
            std::hint::black_box(infer_instance(&s, Some(&out), &full, &opts, 0.0));
        }));
        e2e.push(time(&mut || {
            let o = forward_sample(&net, &s, &dev).expect("synthetic sample");
            std::hint::black_box(infer_instance(&s, Some(&o), &full, &opts, 0.0));
        }));
    }
    InferBenchReport {
        config: name.into(),
        sizes: (config.n_points, config.m_points, config.crop),
        reps,
        threads: rayon::current_num_threads(),
        forward_ms: median(&fwd),
        solver_ms: median(&sol),
        end_to_end_ms: median(&e2e),
        peak_rss_mib: peak_rss_mib(),
    }
}
