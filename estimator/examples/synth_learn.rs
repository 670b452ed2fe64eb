//! Diagnostic: how many optimiser steps the network needs to learn an orientation in the easiest
//! setting there is: fresh synthetic batches (`Batch::synthetic`: an ellipsoid of semi-axes
//! 5, 4, 3 cm, its whole posed surface as the scene, a random image, so geometry only), its
//! D2 symmetry handled by the nearest-equivalent rule, Adam with a 100-step warm-up. Prints the
//! mean loss terms every 100 steps; the "predict the centre" values are about pose 3.8 cm and
//! BCM-S 3.4 cm (docs/training.md quotes a run). A measuring tool: asserts nothing.
//!
//! `cargo run --release -p bico-estimator --example synth_learn -- NET.json STEPS LR`
//! (NET.json: a network configuration, e.g. a run's `run.json` `net` with `n_classes` 1).
use bico_estimator::sample::Batch;
use bico_estimator::train::data::ellipsoid_symmetries;
use bico_estimator::train::init::seeded_network;
use bico_estimator::train::step::{adam, train_step_accumulated};
use bico_estimator::train::SymRule;
use burn::module::Module;
use burn::tensor::Device;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let net: bico_estimator::net::BicoNetConfig =
        serde_json::from_str(&std::fs::read_to_string(&a[1]).unwrap()).unwrap();
    let steps: usize = a[2].parse().unwrap();
    let lr: f64 = a[3].parse().unwrap();
    let dev = Device::flex();
    let ad = dev.clone().autodiff();
    let mut model = seeded_network(&net, 1, &dev).to_device(&ad).train();
    let mut opt = adam();
    let (mut acc, mut cnt) = ([0.0f64; 5], 0);
    for s in 0..steps {
        let mut b = Batch::synthetic(
            8,
            net.crop,
            net.crop,
            net.n_points,
            net.m_points,
            net.k_points,
            1000 + s as u64,
        );
        b.symmetries = vec![ellipsoid_symmetries(); 8];
        let warm = ((s + 1) as f64 / 100.0).min(1.0);
        let (m, r) =
            train_step_accumulated(model, &mut opt, &[b], lr * warm, SymRule::Nearest, &ad);
        model = m;
        let t = r.unwrap()[0];
        acc[0] += t.pose as f64;
        acc[1] += t.bcm_s as f64;
        acc[2] += t.bcm_m as f64;
        acc[3] += t.normal_s as f64;
        acc[4] += t.normal_m as f64;
        cnt += 1;
        if (s + 1) % 100 == 0 {
            let c = cnt as f64;
            println!(
                "step {}: pose {:.4} bcm_s {:.4} bcm_m {:.4} ns {:.3} nm {:.3}",
                s + 1,
                acc[0] / c,
                acc[1] / c,
                acc[2] / c,
                acc[3] / c,
                acc[4] / c
            );
            acc = [0.0; 5];
            cnt = 0;
        }
    }
}
