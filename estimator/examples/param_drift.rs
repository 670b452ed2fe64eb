//! Diagnostic: how far training moved each parameter: ‖W − W₀‖ / ‖W₀‖ between a run's
//! `best.ckpt` and the same configuration at its seeded initialisation, per module path.
//!
//! `cargo run --release -p bico-estimator --example param_drift -- RUN`

use bico_estimator::run::load_run;
use bico_estimator::train::init::seeded_network;
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};

#[derive(Default)]
struct Collect {
    path: Vec<String>,
    out: Vec<(String, Vec<f32>)>,
}

impl ModuleVisitor for Collect {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let v: Vec<f32> = param.val().into_data().try_into_vec().unwrap_or_default();
        self.out.push((self.path.join("."), v));
    }
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let dev = Device::flex();
    let (m, net) = load_run(std::path::Path::new(&a[1]), &dev).expect("run");
    let init = seeded_network(&m.net, m.seed, &dev);
    let (mut c1, mut c0) = (Collect::default(), Collect::default());
    net.visit(&mut c1);
    init.visit(&mut c0);
    for ((name, w), (_, w0)) in c1.out.iter().zip(&c0.out) {
        let d: f64 = w
            .iter()
            .zip(w0)
            .map(|(a, b)| ((a - b) as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        let n0: f64 = w0.iter().map(|b| (*b as f64).powi(2)).sum::<f64>().sqrt();
        println!(
            "{name:40} {:>8} values  drift {:.3}  (|W0| {:.3})",
            w.len(),
            d / n0.max(1e-12),
            n0
        );
    }
}
