//! The training-step benchmark behind `bico bench train`: Adam steps of a freshly initialised
//! network on one synthetic batch, with the process's peak memory. It only measures; it never
//! asserts timings.

use std::fmt;
use std::time::Instant;

use crate::dataset::io::peak_rss_mib;
use crate::dataset::metrics::median;
use crate::infer::bench::fmt_mib;

/// The result of [`bench_train`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrainBenchReport {
    /// Configuration name.
    pub config: String,
    /// N, M, crop side.
    pub sizes: (usize, usize, usize),
    /// Instances per step.
    pub batch: usize,
    /// Steps measured (after one warm-up step).
    pub steps: usize,
    /// Rayon threads.
    pub threads: usize,
    /// Median milliseconds per Adam step (forward, loss, backward, update).
    pub step_ms: f64,
    /// Peak resident memory of the process (MiB), when known.
    pub peak_rss_mib: Option<f64>,
}

impl TrainBenchReport {
    /// Training instances per second at the median step time.
    pub fn instances_per_s(&self) -> f64 {
        self.batch as f64 * 1e3 / self.step_ms
    }
}

impl fmt::Display for TrainBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (n, m, crop) = self.sizes;
        writeln!(
            f,
            "training, `{}` (N={n} M={m} crop={crop}px), batch {}, {} threads, median of {} Adam steps:",
            self.config, self.batch, self.threads, self.steps
        )?;
        writeln!(f, "  step      {:8.1} ms", self.step_ms)?;
        writeln!(f, "  peak RSS  {}", fmt_mib(self.peak_rss_mib))?;
        write!(f, "training instances/s: {:.2}", self.instances_per_s())
    }
}

/// Times `steps` Adam steps (after a warm-up) of a freshly initialised `config` network on the
/// flex autodiff device, on one synthetic batch of `batch` instances.
///
/// # Errors
/// A step that fails (non-finite loss or gradients) is returned as its message.
pub fn bench_train(
    config: &crate::net::BicoNetConfig,
    name: &str,
    batch: usize,
    steps: usize,
    seed: u64,
) -> Result<TrainBenchReport, String> {
    use crate::sample::Batch;
    use crate::train::step::{adam, train_step, BASE_LR};
    use burn::module::Module;
    use burn::tensor::Device;

    let ad = Device::flex().autodiff();
    let c = config;
    let b = Batch::synthetic(
        batch.max(1),
        c.crop,
        c.crop,
        c.n_points,
        c.m_points,
        c.k_points,
        seed,
    );
    let mut model = crate::train::init::seeded_network(c, seed, &Device::flex())
        .to_device(&ad)
        .train();
    let mut optim = adam();
    let steps = steps.max(1);
    let mut times = Vec::with_capacity(steps);
    for i in 0..=steps {
        let t = Instant::now();
        let (m, r) = train_step(model, &mut optim, &b, BASE_LR, &ad);
        model = m;
        r.map_err(|e| e.to_string())?;
        if i > 0 {
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(TrainBenchReport {
        config: name.into(),
        sizes: (c.n_points, c.m_points, c.crop),
        batch: batch.max(1),
        steps,
        threads: rayon::current_num_threads(),
        step_ms: median(&times),
        peak_rss_mib: peak_rss_mib(),
    })
}
