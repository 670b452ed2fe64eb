//! Diagnostic: is the colour path alive? For the first instances of a split, the image
//! embedding of a trained run (its `best.ckpt`) and of the same configuration at its seeded
//! initialisation: the spread of each embedding channel over the chosen pixels (mean over
//! channels), and how many channels are constant.
//!
//! `cargo run --release -p bico-estimator --example probe_emb -- RUN DATASET SPLIT [COUNT]`

use bico_dataset::bop::Dataset;
use bico_estimator::net::{gather_pixels, BicoNet};
use bico_estimator::run::load_run;
use bico_estimator::sample::{list_instances, sample_instance, ModelCache, SampleConfig};
use bico_estimator::train::init::seeded_network;
use burn::tensor::{Device, Int, Tensor, TensorData};

fn stats(net: &BicoNet, s: &bico_estimator::sample::InstanceSample, dev: &Device) -> (f64, usize) {
    let (h, w, n) = (s.height, s.width, s.n_points());
    let img = Tensor::<4>::from_data(TensorData::new(s.image.clone(), [1, 3, h, w]), dev);
    let choose = Tensor::<2, Int>::from_data(TensorData::new(s.choose.clone(), [1, n]), dev);
    let col = gather_pixels(net.cnn.forward(img), choose); // [1, N, E]
    let e = col.dims()[2];
    let v: Vec<f32> = col.into_data().try_into_vec().unwrap_or_default();
    let (mut sum_sd, mut dead) = (0.0, 0);
    for c in 0..e {
        let xs: Vec<f64> = (0..n).map(|i| v[i * e + c] as f64).collect();
        let m = xs.iter().sum::<f64>() / n as f64;
        let sd = (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64).sqrt();
        sum_sd += sd;
        if sd < 1e-6 {
            dead += 1;
        }
    }
    (sum_sd / e as f64, dead)
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 4 {
        eprintln!("usage: probe_emb RUN DATASET SPLIT [COUNT]");
        std::process::exit(2);
    }
    let dev = Device::flex();
    let (m, net) = load_run(std::path::Path::new(&a[1]), &dev).expect("run");
    let init = seeded_network(&m.net, m.seed, &dev);
    let ds = Dataset::open(std::path::Path::new(&a[2])).expect("dataset");
    let insts = list_instances(&ds, &a[3], Some(&m.objects)).expect("instances");
    let count: usize = a.get(4).and_then(|c| c.parse().ok()).unwrap_or(8);
    let models = ModelCache::load(&ds, &m.objects, m.net.m_points, 0).expect("models");
    let cfg = SampleConfig {
        augment: None,
        ..m.sample.clone()
    };
    for inst in insts.iter().take(count) {
        let Ok(s) = sample_instance(&ds, inst, 0, &models, &cfg, 1) else {
            continue;
        };
        let (sd, dead) = stats(&net, &s, &dev);
        let (sd0, dead0) = stats(&init, &s, &dev);
        println!(
            "{inst}: trained: channel sd over points {sd:.4}, {dead} constant; init: {sd0:.4}, {dead0} constant"
        );
    }
}
