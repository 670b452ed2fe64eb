//! Real BOP frames (LineMOD, LM-O, YCB-V in the shared data folder): every frame loads, and each
//! model placed at its GT pose lands on the real sensor depth inside `mask_visib`.
//!
//! The folder comes from `BICO_REAL_DATA`; without it the tests print a skip message.

use bico_dataset::bop::Dataset;
use bico_dataset::mesh::Mesh;

/// A z-buffer of densely sampled surface points: for each pixel the nearest sample's planar z.
/// Samples are dense enough (≥ 4 per pixel of the silhouette) that every visible pixel is hit.
fn splat_depth(
    mesh: &Mesh,
    pose: &bico_dataset::Pose,
    k: &bico_dataset::Intrinsics,
    samples: usize,
) -> Vec<f64> {
    let mut z = vec![f64::INFINITY; (k.width * k.height) as usize];
    for s in mesh.sample_surface(samples, 11) {
        let p = pose.apply(s.p.as_dvec3());
        let Some(uv) = k.project(p) else { continue };
        let (u, v) = (uv.x.round() as i64, uv.y.round() as i64);
        if k.contains(u, v) {
            let i = (v as u32 * k.width + u as u32) as usize;
            z[i] = z[i].min(p.z);
        }
    }
    z
}

#[test]
fn every_real_frame_loads_and_models_fit_the_depth() {
    let Some(root) = bico_dataset::real_data_dir() else {
        return;
    };
    let mut checked_instances = 0usize;
    for name in ["lm", "lmo", "ycbv"] {
        let ds = Dataset::open(&root.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let info = ds.models_info().expect("models_info.json");
        let mut meshes = std::collections::BTreeMap::new();
        for sp in ds.splits() {
            for scene in sp.scenes() {
                for &im_id in scene.frame_ids().unwrap() {
                    let k = scene.camera(im_id).unwrap();
                    let rgb = scene.rgb(im_id).unwrap();
                    assert_eq!((rgb.width(), rgb.height()), (k.width, k.height));
                    let depth = scene.depth(im_id).unwrap();
                    for (gt_id, g) in scene.gt(im_id).unwrap().iter().enumerate() {
                        assert!(
                            info.contains_key(&g.obj_id),
                            "{name}: obj {} unknown",
                            g.obj_id
                        );
                        let mesh = meshes
                            .entry(g.obj_id)
                            .or_insert_with(|| Mesh::load(&ds.model_path(g.obj_id), 1e-3).unwrap());
                        let pose = g.pose.projected().unwrap();
                        // The model's centre projects in front of the camera.
                        assert!(
                            pose.t.z > 0.2 && pose.t.z < 3.0,
                            "{name} {im_id}: t = {:?}",
                            pose.t
                        );
                        let Some(depth) = depth.as_ref() else {
                            continue;
                        };
                        let Some(mask) = scene.mask_visib(im_id, gt_id as u32).unwrap() else {
                            continue;
                        };
                        let z = splat_depth(mesh, &pose, &k, 400_000);
                        let mut dz: Vec<f64> = Vec::new();
                        for v in 0..k.height {
                            for u in 0..k.width {
                                let real = depth.get(u, v) as f64;
                                let i = (v * k.width + u) as usize;
                                if mask.get_pixel(u, v)[0] > 0 && real > 0.0 && z[i].is_finite() {
                                    dz.push((z[i] - real).abs());
                                }
                            }
                        }
                        assert!(
                            dz.len() > 100,
                            "{name} scene {} im {im_id} gt {gt_id}: {} pixels",
                            scene.id(),
                            dz.len()
                        );
                        dz.sort_by(f64::total_cmp);
                        let median_mm = dz[dz.len() / 2] * 1e3;
                        eprintln!(
                            "{name} scene {} im {im_id} obj {}: median |dz| {median_mm:.2} mm over {} px",
                            scene.id(),
                            g.obj_id,
                            dz.len()
                        );
                        assert!(
                            median_mm < 5.0,
                            "{name} scene {} im {im_id} obj {}: median |dz| {median_mm:.2} mm",
                            scene.id(),
                            g.obj_id
                        );
                        checked_instances += 1;
                    }
                }
            }
        }
    }
    // 1 LineMOD instance + 48 YCB-V instances have depth and masks.
    assert_eq!(checked_instances, 49);
}
