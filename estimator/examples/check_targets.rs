//! Diagnostic: for the first instances of a BOP split, the mean distance from each observed
//! point to the nearest GT-posed model point (a few mm when poses, depth and masks agree), and
//! the same with the rotation transposed (centimetres), per object.
//!
//! `cargo run --release -p bico-estimator --example check_targets -- DATASET [SPLIT] [COUNT]`

use bico_dataset::bop::Dataset;
use bico_estimator::sample::{
    list_instances, sample_instance, CropMode, ModelCache, SampleConfig, SceneNormals,
};
use glam::DVec3;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let root = args
        .get(1)
        .expect("usage: check_targets DATASET [SPLIT] [COUNT]");
    let split = args.get(2).map_or("train_pbr", |s| s.as_str());
    let count: usize = args.get(3).and_then(|c| c.parse().ok()).unwrap_or(40);
    let ds = Dataset::open(std::path::Path::new(root)).expect("dataset");
    let insts = list_instances(&ds, split, None).expect("instances");
    let mut objs: Vec<u32> = insts.iter().map(|i| i.obj_id).collect();
    objs.sort_unstable();
    objs.dedup();
    let models = ModelCache::load(&ds, &objs, 500, 0).expect("models");
    let cfg = SampleConfig {
        n_points: 500,
        m_points: 500,
        crop: CropMode::Fixed(64),
        augment: None,
        min_valid_points: 50,
        normals: SceneNormals::TowardsCamera,
    };
    // Constant-predictor baseline: per object, the chordal mean of the GT rotations of every
    // instance and the median angle of the instances to it.
    for &o in &objs {
        let rs: Vec<glam::DMat3> = insts
            .iter()
            .filter(|i| i.obj_id == o)
            .filter_map(|i| {
                let sc = ds.split(&i.split)?.scene(i.scene)?;
                let gt = sc.gt(i.im).ok()?.get(i.gt_id)?.pose;
                Some(gt.r)
            })
            .collect();
        if rs.is_empty() {
            continue;
        }
        let sum = rs.iter().fold(glam::DMat3::ZERO, |a, r| a + *r);
        let mean = bico_dataset::pose::project_to_so3(&(sum * (1.0 / rs.len() as f64))).unwrap();
        let mut ang: Vec<f64> = rs
            .iter()
            .map(|r| bico_dataset::pose::rotation_error_bop(&mean, r).to_degrees())
            .collect();
        ang.sort_by(f64::total_cmp);
        println!(
            "obj {o}: {} instances, median angle to the chordal-mean rotation {:.1} deg",
            rs.len(),
            ang[ang.len() / 2]
        );
    }
    for inst in insts.iter().take(count) {
        let Ok(s) = sample_instance(&ds, inst, 0, &models, &cfg, 1) else {
            println!("{inst}: skipped");
            continue;
        };
        let m = models.get(inst.obj_id).unwrap();
        let gt = s.gt.unwrap();
        let posed: Vec<DVec3> = m.points.iter().map(|p| gt.apply(p.as_dvec3())).collect();
        let tr = bico_dataset::Pose::new(gt.r.transpose(), gt.t);
        let posed_t: Vec<DVec3> = m.points.iter().map(|p| tr.apply(p.as_dvec3())).collect();
        let nn = |set: &[DVec3], p: DVec3| {
            set.iter()
                .map(|q| (*q - p).length())
                .fold(f64::INFINITY, f64::min)
        };
        let (mut a, mut b) = (0.0, 0.0);
        let n = s.scene_geo.len() / 6;
        for g in s.scene_geo.chunks_exact(6) {
            let p = DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64) + s.centroid;
            a += nn(&posed, p);
            b += nn(&posed_t, p);
        }
        println!(
            "{inst}: sym {} mean NN {:.1} mm (transposed R: {:.1} mm), centroid-t {:.1} mm",
            s.symmetric,
            1e3 * a / n as f64,
            1e3 * b / n as f64,
            1e3 * (s.centroid - gt.t).length()
        );
    }
}
