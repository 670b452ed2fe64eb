//! Diagnostic: writes what the network sees of one instance: the normalised crop mapped back
//! to 0-255 (`OUT_crop.png`), the same crop with every chosen scene point painted white
//! (`OUT_choose.png`), and prints the colour of the chosen pixels next to the colour of the
//! CAD point nearest to each scene point under the GT pose (they should agree on a textured
//! object when crop, choose and pose are consistent).
//!
//! `cargo run --release -p bico-estimator --example dump_crop -- DATASET SPLIT INDEX OUT`

use bico_dataset::bop::Dataset;
use bico_estimator::sample::{
    list_instances, sample_instance, CropMode, ModelCache, SampleConfig, SceneNormals,
};
use glam::DVec3;

const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 5 {
        eprintln!("usage: dump_crop DATASET SPLIT INDEX OUT");
        std::process::exit(2);
    }
    let ds = Dataset::open(std::path::Path::new(&a[1])).expect("dataset");
    let insts = list_instances(&ds, &a[2], None).expect("instances");
    let inst = &insts[a[3].parse::<usize>().expect("index")];
    let objs = vec![inst.obj_id];
    let models = ModelCache::load(&ds, &objs, 500, 0).expect("models");
    let cfg = SampleConfig {
        n_points: 128,
        m_points: 500,
        crop: CropMode::Fixed(64),
        augment: None,
        min_valid_points: 50,
        normals: SceneNormals::TowardsCamera,
    };
    let s = sample_instance(&ds, inst, 0, &models, &cfg, 1).expect("sample");
    let (h, w) = (s.height, s.width);
    let hw = h * w;
    let mut img = image::RgbImage::new(w as u32, h as u32);
    for i in 0..hw {
        let px: [u8; 3] = std::array::from_fn(|c| {
            ((s.image[c * hw + i] * STD[c] + MEAN[c]) * 255.0).clamp(0.0, 255.0) as u8
        });
        img.put_pixel((i % w) as u32, (i / w) as u32, image::Rgb(px));
    }
    img.save(format!("{}_crop.png", a[4])).expect("write crop");
    let mut marked = img.clone();
    for &c in &s.choose {
        let c = c as usize;
        marked.put_pixel((c % w) as u32, (c / w) as u32, image::Rgb([255, 255, 255]));
    }
    marked
        .save(format!("{}_choose.png", a[4]))
        .expect("write choose");
    let m = models.get(inst.obj_id).expect("model");
    let gt = s.gt.expect("gt");
    let inv = gt.inverse();
    let n = s.scene_geo.len() / 6;
    let mut diff = 0.0f64;
    for (i, g) in s.scene_geo.chunks_exact(6).enumerate() {
        let p = DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64) + s.centroid;
        let q = inv.apply(p).as_vec3();
        let (j, _) = m
            .points
            .iter()
            .enumerate()
            .map(|(j, c)| (j, (*c - q).length()))
            .fold((0, f32::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
        let c = s.choose[i] as usize;
        let seen: [f32; 3] =
            std::array::from_fn(|k| img.get_pixel((c % w) as u32, (c / w) as u32)[k] as f32);
        let cad: [f32; 3] = std::array::from_fn(|k| m.colours[j][k] * 255.0);
        diff += (0..3).map(|k| (seen[k] - cad[k]).abs() as f64).sum::<f64>() / 3.0;
        if i < 8 {
            println!("point {i}: pixel {seen:?} CAD {cad:?}");
        }
    }
    println!(
        "{inst}: mean |pixel − CAD colour| over {n} points: {:.1} (0-255)",
        diff / n as f64
    );
}
