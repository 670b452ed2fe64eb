//! The renderer against reality: every real LineMOD, LM-O and YCB-V frame of the shared data
//! folder (`BICO_REAL_DATA`) rendered at its GT poses and its own cam_K, each backend's depth
//! against the real sensor depth inside each instance's `mask_visib`. The models, the poses and
//! the camera are exact where the median |Δz| per object is a few millimetres (sensor noise and
//! the models' own error); a wrong projection, axis or unit gives centimetres.
//!
//! Without `BICO_REAL_DATA` the test prints a skip message; without a wgpu adapter it checks the
//! CPU backends only.

use std::collections::BTreeMap;

use bico_dataset::bop::Dataset;
use bico_dataset::mesh::Mesh;
use bico_generator::render::{
    CpuRenderer, RasterRenderer, RenderObject, RenderScene, Renderer, WgpuRenderer,
};

/// Per checked instance: (frame name, obj_id, pixels compared, median |Δz| in mm, fraction of
/// the real visible mask the render gives to that instance).
type Check = (String, u32, usize, f64, f64);

fn check_backend(root: &std::path::Path, r: &mut dyn Renderer) -> Vec<Check> {
    let mut out = Vec::new();
    for name in ["lm", "lmo", "ycbv"] {
        let ds = Dataset::open(&root.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut meshes: BTreeMap<u32, Mesh> = BTreeMap::new();
        for sp in ds.splits() {
            for scene in sp.scenes() {
                for &im_id in scene.frame_ids().unwrap() {
                    let k = scene.camera(im_id).unwrap();
                    let gts = scene.gt(im_id).unwrap();
                    // One mesh slot per GT instance (a frame shows each object at most a few
                    // times; uploading per frame keeps the test simple).
                    let mut frame_meshes = Vec::new();
                    let mut rs = RenderScene::new(k);
                    for (gi, g) in gts.iter().enumerate() {
                        let mesh = meshes
                            .entry(g.obj_id)
                            .or_insert_with(|| Mesh::load(&ds.model_path(g.obj_id), 1e-3).unwrap());
                        frame_meshes.push(mesh.clone());
                        rs.objects.push(RenderObject {
                            mesh_index: gi,
                            pose: g.pose.projected().unwrap().to_f32(),
                            instance_id: gi as u32 + 1,
                        });
                    }
                    let Some(depth) = scene.depth(im_id).unwrap() else {
                        continue;
                    };
                    r.set_meshes(&frame_meshes).unwrap();
                    let f = r.render(&rs).unwrap();
                    for (gi, g) in gts.iter().enumerate() {
                        let Some(mask) = scene.mask_visib(im_id, gi as u32).unwrap() else {
                            continue;
                        };
                        let id = gi as u32 + 1;
                        let (mut dz, mut in_mask, mut ours) = (Vec::new(), 0usize, 0usize);
                        for v in 0..k.height {
                            for u in 0..k.width {
                                if mask.get_pixel(u, v)[0] == 0 {
                                    continue;
                                }
                                in_mask += 1;
                                let i = (v * k.width + u) as usize;
                                if f.instance[i] != id {
                                    continue;
                                }
                                ours += 1;
                                let real = depth.get(u, v) as f64;
                                if real > 0.0 {
                                    dz.push((f.depth.data[i] as f64 - real).abs());
                                }
                            }
                        }
                        dz.sort_by(f64::total_cmp);
                        let median = dz.get(dz.len() / 2).map_or(f64::NAN, |m| m * 1e3);
                        let frame = format!("{name} scene {} im {im_id}", scene.id());
                        let covered = ours as f64 / in_mask.max(1) as f64;
                        out.push((frame, g.obj_id, dz.len(), median, covered));
                    }
                }
            }
        }
    }
    out
}

fn assert_checks(backend: &str, checks: &[Check]) {
    // 1 LineMOD instance + 48 YCB-V instances have depth and masks.
    assert_eq!(checks.len(), 49, "{backend}: instances checked");
    for (frame, obj, n, median, covered) in checks {
        eprintln!(
            "{backend}: {frame} obj {obj}: median |dz| {median:.2} mm over {n} px, \
             {:.1} % of mask_visib rendered as this instance",
            100.0 * covered
        );
        assert!(*n > 100, "{backend}: {frame} obj {obj}: only {n} pixels");
        assert!(
            *median < 5.0,
            "{backend}: {frame} obj {obj}: median |dz| {median:.2} mm"
        );
        // The render must also see the object where the annotation does.
        assert!(
            *covered > 0.8,
            "{backend}: {frame} obj {obj}: the render covers {:.1} % of mask_visib",
            100.0 * covered
        );
    }
}

#[test]
fn rendered_depth_matches_the_real_sensor_depth() {
    let Some(root) = bico_dataset::real_data_dir() else {
        return;
    };
    let mut backends: Vec<Box<dyn Renderer>> = vec![Box::new(RasterRenderer::new())];
    match WgpuRenderer::new() {
        Ok(r) => backends.push(Box::new(r)),
        Err(e) => bico_dataset::test_skip::skip(
            bico_dataset::test_skip::Need::Wgpu,
            &format!("the wgpu backend: no adapter ({e}); the CPU backends only"),
        ),
    }
    backends.push(Box::new(CpuRenderer::new()));
    for mut r in backends {
        let name = r.backend_name();
        let checks = check_backend(&root, r.as_mut());
        assert_checks(&name, &checks);
    }
}
