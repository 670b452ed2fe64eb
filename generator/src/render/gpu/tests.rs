use super::atlas::{shelf_pack, Placement};
use super::WgpuRenderer;
use crate::render::{Frame, Light, RenderObject, RenderScene, Renderer};
use crate::shapes;
use bico_dataset::{Intrinsics, Pose32};
use glam::{Mat3, Quat, Vec3};

proptest::proptest! {
    /// Packed rectangles lie inside their page, never overlap, and pages respect max_h.
    #[test]
    fn shelf_pack_is_disjoint_and_in_bounds(
        sizes in proptest::collection::vec((1u32..300, 1u32..300), 0..24),
    ) {
        let (page_w, max_h) = (512u32, 600u32);
        let (places, pages) = shelf_pack(&sizes, page_w, max_h);
        proptest::prop_assert_eq!(places.len(), sizes.len());
        for (i, (p, s)) in places.iter().zip(&sizes).enumerate() {
            proptest::prop_assert!(p.x + s.0 <= page_w);
            proptest::prop_assert!(p.y + s.1 <= pages[p.page]);
            proptest::prop_assert!(pages[p.page] <= max_h);
            for (q, t) in places.iter().zip(&sizes).skip(i + 1) {
                let apart = p.page != q.page
                    || p.x + s.0 <= q.x
                    || q.x + t.0 <= p.x
                    || p.y + s.1 <= q.y
                    || q.y + t.1 <= p.y;
                proptest::prop_assert!(apart, "{:?} {:?} overlap", (p, s), (q, t));
            }
        }
    }
}

#[test]
fn shelf_pack_starts_a_page_when_full() {
    let (places, pages) = shelf_pack(&[(100, 80), (100, 80), (100, 50)], 150, 100);
    assert_eq!(pages, [80, 80, 50]);
    assert_eq!(places.iter().map(|p| p.page).collect::<Vec<_>>(), [0, 1, 2]);
    let (places, pages) = shelf_pack(&[(60, 40), (60, 30), (60, 20)], 150, 100);
    assert_eq!(pages, [60]);
    assert_eq!(
        places,
        [
            Placement {
                page: 0,
                x: 0,
                y: 0
            },
            Placement {
                page: 0,
                x: 60,
                y: 0
            },
            Placement {
                page: 0,
                x: 0,
                y: 40
            },
        ]
    );
}

/// A device made the way an application makes its own: a fresh instance, the adapter that
/// `reference` runs on, the visibility buffer's features where that adapter has them and the
/// adapter's limits.
fn caller_device(reference: &WgpuRenderer) -> (wgpu::Adapter, wgpu::Device, wgpu::Queue) {
    let info = reference.device.adapter_info();
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends = wgpu::Backends::from(info.backend);
    let backends = desc.backends;
    let instance = wgpu::Instance::new(desc);
    let adapter = pollster::block_on(instance.enumerate_adapters(backends))
        .into_iter()
        .find(|a| {
            let i = a.get_info();
            (i.name, i.vendor, i.device, i.backend)
                == (info.name.clone(), info.vendor, info.device, info.backend)
        })
        .expect("the adapter of new() is listed again");
    let features = adapter
        .features()
        .intersection(WgpuRenderer::VISIBILITY_BUFFER_FEATURES);
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("caller's device"),
        required_features: features,
        required_limits: adapter.limits(),
        ..Default::default()
    }))
    .expect("a device on the adapter of new()");
    (adapter, device, queue)
}

/// Every byte of a frame: colour, depth bits, ids, normal bits.
fn frame_bytes(f: &Frame) -> Vec<u8> {
    let mut out = f.rgb.as_raw().clone();
    out.extend(f.depth.data.iter().flat_map(|z| z.to_bits().to_le_bytes()));
    out.extend(f.instance.iter().flat_map(|i| i.to_le_bytes()));
    for n in f.normals.iter().flatten() {
        out.extend(n.to_array().iter().flat_map(|c| c.to_bits().to_le_bytes()));
    }
    out
}

/// Five overlapping shapes (one textured) under two lights.
fn scene_and_meshes() -> (RenderScene, Vec<bico_dataset::Mesh>) {
    let mut textured = shapes::cuboid(Vec3::new(0.08, 0.06, 0.1));
    textured.texture = Some(image::RgbImage::from_fn(16, 16, |x, y| {
        image::Rgb([(x * 15) as u8, (y * 15) as u8, 120])
    }));
    let meshes = vec![
        shapes::coloured(shapes::cuboid(Vec3::splat(0.1)), [200, 180, 40]),
        shapes::coloured(shapes::icosphere(0.05, 3), [60, 200, 90]),
        shapes::coloured(shapes::cylinder(0.03, 0.12, 32), [150, 60, 200]),
        textured,
    ];
    let k = Intrinsics::new(410.0, 445.0, 171.3, 107.8, 320, 224).unwrap();
    let mut scene = RenderScene::new(k);
    scene.background = [12, 34, 56];
    scene.lights.push(Light::Directional {
        direction: Vec3::new(-0.2, 0.5, 1.0),
        colour: [0.6, 0.7, 1.0],
        intensity: 0.5,
    });
    for i in 0..5u32 {
        let a = i as f32;
        let t = Vec3::new(0.06 * (a - 2.0), 0.03 * (a * 1.3).sin(), 0.5 + 0.04 * a);
        let q = Quat::from_axis_angle(Vec3::new(a.sin(), a.cos(), 0.4).normalize(), 0.7 * a);
        scene.objects.push(RenderObject {
            mesh_index: i as usize % meshes.len(),
            pose: Pose32::new(Mat3::from_quat(q), t),
            instance_id: i + 1,
        });
    }
    (scene, meshes)
}

/// A renderer built on a caller-made device renders the very bytes of one from `new()`, on
/// both main-pass paths, frames and silhouettes alike.
#[test]
fn wgpu_from_device_renders_the_bytes_of_new() {
    let Some(mut own) = crate::render::crosscheck::gpu_or_skip_for("from-device check") else {
        return;
    };
    let (adapter, device, queue) = caller_device(&own);
    let mut shared = WgpuRenderer::from_device(&adapter, device.clone(), queue.clone());
    assert_eq!(shared.backend_name(), own.backend_name());
    assert_eq!(
        shared.uses_visibility_buffer(),
        own.uses_visibility_buffer()
    );
    assert_eq!(shared.folds_silhouettes(), own.folds_silhouettes());
    assert_eq!(shared.is_software(), own.is_software());
    let (scene, meshes) = scene_and_meshes();
    own.set_meshes(&meshes).unwrap();
    shared.set_meshes(&meshes).unwrap();
    for vis in [true, false] {
        assert_eq!(
            own.set_visibility_buffer(vis),
            shared.set_visibility_buffer(vis)
        );
        let a = own.render(&scene).unwrap();
        let b = shared.render(&scene).unwrap();
        let seen: std::collections::BTreeSet<u32> =
            a.instance.iter().copied().filter(|&i| i != 0).collect();
        assert!(seen.len() >= 4, "only {seen:?} visible");
        assert!(
            frame_bytes(&a) == frame_bytes(&b),
            "frames differ (vis {vis})"
        );
        let n = scene.objects.len();
        let (fa, sa) = own.render_with_silhouettes(&scene, n, 3).unwrap();
        let (fb, sb) = shared.render_with_silhouettes(&scene, n, 3).unwrap();
        assert!(
            frame_bytes(&fa) == frame_bytes(&fb),
            "frames differ (vis {vis})"
        );
        assert!(sa == sb, "silhouettes differ (vis {vis})");
    }
    // The caller's device stays the caller's: still usable beside the renderer.
    let buf = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("caller's buffer"),
        size: 256,
        usage: wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    queue.write_buffer(&buf, 0, &[7; 256]);
    queue.submit([]);
}
