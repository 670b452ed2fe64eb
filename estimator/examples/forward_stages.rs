//! Stage-by-stage timing of one BiCo-Net forward (batch 1) on the flex CPU backend: ResNet trunk,
//! PSP, decoder, pixel gather, the two point encoders, the pooled global features and the six
//! heads, for the `paper` (N = M = 1000, 160×160) and `small` configurations.
//!
//! flex runs eagerly, so each stage's time is measured around its call; the sum is checked
//! against a whole `forward_classes`. A measuring tool only: prints, asserts nothing.
//!
//! Run: `cargo run --release -p bico-estimator --example forward_stages [reps]`

use std::time::Instant;

use bico_estimator::net::{gather_pixels, BicoNet, BicoNetConfig};
use bico_estimator::sample::Batch;
use burn::tensor::{Device, Tensor};

fn sync<const D: usize>(t: &Tensor<D>) {
    // Reading one value back; flex is eager, so this only guards against lazy work.
    let _ = t.clone().sum().into_scalar::<f32>();
}

fn stages(name: &str, c: &BicoNetConfig, reps: usize, dev: &Device) {
    dev.seed(7);
    let net = BicoNet::new(c, dev);
    let batch = Batch::synthetic(1, c.crop, c.crop, c.n_points, c.m_points, c.k_points, 3);
    let labels = [
        "trunk",
        "psp",
        "decoder",
        "gather",
        "scene enc",
        "model enc",
        "globals",
        "heads",
    ];
    let mut acc = vec![0.0f64; labels.len()];
    let mut whole = 0.0;
    for rep in 0..=reps {
        let t = batch.to_inputs(dev).expect("synthetic batch");
        let mut times = Vec::with_capacity(labels.len());
        let mut lap = Instant::now();
        let mut mark = |times: &mut Vec<f64>| {
            times.push(lap.elapsed().as_secs_f64() * 1e3);
            lap = Instant::now();
        };
        let img = net.cnn.scale_input(t.image.clone());
        let f = net.cnn.trunk.forward(img);
        sync(&f);
        mark(&mut times);
        let p = net.cnn.psp.forward(f);
        sync(&p);
        mark(&mut times);
        let emb = net.cnn.decode(p);
        sync(&emb);
        mark(&mut times);
        let col = gather_pixels(emb, t.choose.clone());
        sync(&col);
        mark(&mut times);
        let f_s = net.feat.forward(t.scene_geo.clone(), col);
        sync(&f_s);
        mark(&mut times);
        let f_m = net
            .modelfeat
            .forward(t.model_geo.clone(), t.model_rgb.clone());
        sync(&f_m);
        mark(&mut times);
        let g = net.global_features(&f_s, &f_m);
        sync(&g.p_s);
        mark(&mut times);
        let out = net.heads(f_s, f_m, g, &t.classes);
        sync(&out.pose_quat);
        mark(&mut times);
        let t0 = Instant::now();
        let o = net.forward_classes(
            t.image,
            t.choose,
            t.scene_geo,
            t.model_geo,
            t.model_rgb,
            t.classes,
        );
        sync(&o.pose_quat);
        let w = t0.elapsed().as_secs_f64() * 1e3;
        if rep > 0 {
            // rep 0 is the warm-up (lazy parameter initialisation).
            for (a, t) in acc.iter_mut().zip(&times) {
                *a += t / reps as f64;
            }
            whole += w / reps as f64;
        }
    }
    println!(
        "{name}: N={} M={} crop={}px, mean of {reps}",
        c.n_points, c.m_points, c.crop
    );
    for (l, a) in labels.iter().zip(&acc) {
        println!("  {l:<10} {a:8.1} ms");
    }
    println!(
        "  {:<10} {:8.1} ms (whole forward_classes: {whole:.1} ms)",
        "sum",
        acc.iter().sum::<f64>()
    );
}

fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    println!(
        "rayon threads: {}; load: {}",
        rayon::current_num_threads(),
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
    );
    let dev = Device::flex();
    stages("paper", &BicoNetConfig::paper(1), reps, &dev);
    stages("small", &BicoNetConfig::small(1), reps, &dev);
}
