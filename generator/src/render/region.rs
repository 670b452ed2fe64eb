//! Pixel regions of the image or of the enlarged silhouette canvas: the canvas itself, the
//! region an object's bounding box projects to, whether that box lies wholly in front of the
//! near plane or inside the image, and the crop of a region's depths into a [`Silhouette`].

use super::{PreparedMesh, RenderError, Silhouette};
use bico_dataset::{DepthMap, Intrinsics, Pose32};

/// A pixel rectangle `[x0, x0+w) × [y0, y0+h)` of a (possibly enlarged) image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Region {
    pub x0: u32,
    pub y0: u32,
    pub w: u32,
    pub h: u32,
}

/// The canvas of `render_silhouettes`: intrinsics of the enlarged image, and the image's offset
/// on it.
pub(crate) fn canvas(
    camera: &Intrinsics,
    scale: u32,
) -> Result<(Intrinsics, u32, u32), RenderError> {
    if scale == 0 || scale.is_multiple_of(2) {
        return Err(RenderError::BadScene(format!(
            "canvas scale must be odd and positive, got {scale}"
        )));
    }
    let ox = (scale - 1) / 2 * camera.width;
    let oy = (scale - 1) / 2 * camera.height;
    let k = Intrinsics {
        cx: camera.cx + ox as f64,
        cy: camera.cy + oy as f64,
        width: camera.width * scale,
        height: camera.height * scale,
        ..*camera
    };
    Ok((k, ox, oy))
}

/// A conservative pixel region of `camera` that contains the projection of the mesh's bounding
/// box under `pose` (one pixel of margin), clipped to the image; `None` when it is empty or
/// wholly behind the camera. When a box corner is behind the near plane, the whole image.
pub(crate) fn object_region(
    camera: &Intrinsics,
    mesh: &PreparedMesh,
    pose: &Pose32,
) -> Option<Region> {
    let full = Region {
        x0: 0,
        y0: 0,
        w: camera.width,
        h: camera.height,
    };
    let (mut umin, mut vmin, mut umax, mut vmax) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    let mut all_behind = true;
    let corners = mesh.box_corners(pose);
    for p in corners {
        if p.z > 0.0 {
            all_behind = false;
        }
        if p.z < 1e-4 {
            continue;
        }
        let uv = camera.project(p)?;
        umin = umin.min(uv.x);
        vmin = vmin.min(uv.y);
        umax = umax.max(uv.x);
        vmax = vmax.max(uv.y);
    }
    if all_behind {
        return None;
    }
    // The corners are f32 values: compare as the f32 they are.
    let any_near = corners.iter().any(|p| (p.z as f32) < 1e-4);
    if any_near {
        return Some(full);
    }
    let x0 = (umin - 1.0).floor().max(0.0);
    let y0 = (vmin - 1.0).floor().max(0.0);
    let x1 = (umax + 1.0).ceil().min(camera.width as f64 - 1.0);
    let y1 = (vmax + 1.0).ceil().min(camera.height as f64 - 1.0);
    if x1 < x0 || y1 < y0 {
        return None;
    }
    Some(Region {
        x0: x0 as u32,
        y0: y0 as u32,
        w: (x1 - x0) as u32 + 1,
        h: (y1 - y0) as u32 + 1,
    })
}

/// Whether every corner of the mesh's model-frame bounding box lies more than 1e-4 m in front
/// of the near plane `near` (planar z, metres) under `pose`: then the camera centre (z = 0) is
/// outside the box, so outside the volume the mesh encloses, and the near plane cuts no part
/// of it.
pub(crate) fn box_in_front(mesh: &PreparedMesh, pose: &Pose32, near: f32) -> bool {
    mesh.box_corners(pose)
        .iter()
        .all(|p| p.z.is_finite() && p.z > near as f64 + 1e-4)
}

/// The region of `camera`'s image that holds the whole silhouette of the mesh under `pose`,
/// when there is one: the projected bounding box (8 corners, one pixel of margin), provided
/// every corner lies more than 1e-4 m in front of the near plane `near` (metres, planar z) and
/// the box lies wholly inside the image. `None` otherwise (the silhouette may leave the image,
/// or reach behind the near plane). Then the silhouette on any enlarged canvas is this region's
/// silhouette, shifted: its pixel count and box need no canvas.
pub(crate) fn region_inside_image(
    camera: &Intrinsics,
    mesh: &PreparedMesh,
    pose: &Pose32,
    near: f32,
) -> Option<Region> {
    let (mut umin, mut vmin, mut umax, mut vmax) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in mesh.box_corners(pose) {
        if !p.z.is_finite() || p.z <= near as f64 + 1e-4 {
            return None;
        }
        let uv = camera.project(p)?;
        umin = umin.min(uv.x);
        vmin = vmin.min(uv.y);
        umax = umax.max(uv.x);
        vmax = vmax.max(uv.y);
    }
    let x0 = (umin - 1.0).floor();
    let y0 = (vmin - 1.0).floor();
    let x1 = (umax + 1.0).ceil();
    let y1 = (vmax + 1.0).ceil();
    let inside = x0 >= 0.0
        && y0 >= 0.0
        && x1 <= camera.width as f64 - 1.0
        && y1 <= camera.height as f64 - 1.0;
    inside.then(|| Region {
        x0: x0 as u32,
        y0: y0 as u32,
        w: (x1 - x0) as u32 + 1,
        h: (y1 - y0) as u32 + 1,
    })
}

/// Crops a silhouette rendered on a canvas region into a [`Silhouette`].
/// `zs` holds the region's planar depths (row-major `region.w × region.h`); the canvas pixel
/// `(x, y)` is the image pixel `(x − ox, y − oy)`. The window is the region clipped to the image.
pub(crate) fn silhouette_from_region(
    object: usize,
    instance_id: u32,
    camera: &Intrinsics,
    region: Option<Region>,
    zs: &[f32],
    ox: u32,
    oy: u32,
) -> Silhouette {
    let (iw, ih) = (camera.width as i64, camera.height as i64);
    let mut window = [0u32; 4];
    if let Some(r) = region {
        let x0 = (r.x0 as i64 - ox as i64).max(0);
        let y0 = (r.y0 as i64 - oy as i64).max(0);
        let x1 = (r.x0 as i64 + r.w as i64 - ox as i64).min(iw);
        let y1 = (r.y0 as i64 + r.h as i64 - oy as i64).min(ih);
        if x1 > x0 && y1 > y0 {
            window = [x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32];
        }
    }
    let [wx0, wy0, ww, wh] = window.map(|c| c as i64);
    let mut depth = DepthMap::zeros(ww as u32, wh as u32);
    let mut count = 0u64;
    let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
    if let Some(r) = region {
        for ry in 0..r.h {
            for rx in 0..r.w {
                let z = zs[(ry * r.w + rx) as usize];
                if z <= 0.0 {
                    continue;
                }
                count += 1;
                let u = (r.x0 + rx) as i64 - ox as i64;
                let v = (r.y0 + ry) as i64 - oy as i64;
                x0 = x0.min(u);
                y0 = y0.min(v);
                x1 = x1.max(u);
                y1 = y1.max(v);
                if u >= wx0 && v >= wy0 && u < wx0 + ww && v < wy0 + wh {
                    depth.set((u - wx0) as u32, (v - wy0) as u32, z);
                }
            }
        }
    }
    Silhouette {
        object,
        instance_id,
        px_count_all: count,
        bbox: (count > 0).then_some([x0, y0, x1, y1]),
        image_size: [camera.width, camera.height],
        window,
        depth,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::prepare_mesh;
    use glam::Vec3;

    proptest::proptest! {
        /// When a region is given, it lies in the image and holds every vertex's projection
        /// with at least half a pixel to spare.
        #[test]
        fn region_inside_image_holds_every_vertex(
            x in -0.4f32..0.4, y in -0.3f32..0.3, z in 0.05f32..1.5,
            ax in -1.0f32..1.0, ay in -1.0f32..1.0, az in -1.0f32..1.0, angle in 0.0f32..6.3,
        ) {
            let k = Intrinsics::new(300.0, 310.0, 80.5, 60.2, 160, 120).unwrap();
            let mesh = crate::shapes::cuboid(Vec3::new(0.06, 0.03, 0.1));
            let prep = prepare_mesh(0, &mesh).unwrap();
            let axis = Vec3::new(ax, ay, az).normalize_or(Vec3::X);
            let pose = Pose32::new(glam::Mat3::from_axis_angle(axis, angle), Vec3::new(x, y, z));
            if let Some(r) = region_inside_image(&k, &prep, &pose, 0.01) {
                proptest::prop_assert!(r.x0 + r.w <= k.width && r.y0 + r.h <= k.height);
                for p in &prep.positions {
                    let uv = k.project(pose.apply(*p).as_dvec3()).unwrap();
                    proptest::prop_assert!(uv.x >= r.x0 as f64 + 0.5);
                    proptest::prop_assert!(uv.y >= r.y0 as f64 + 0.5);
                    proptest::prop_assert!(uv.x <= (r.x0 + r.w - 1) as f64 - 0.5);
                    proptest::prop_assert!(uv.y <= (r.y0 + r.h - 1) as f64 - 0.5);
                }
            }
        }
    }

    #[test]
    fn region_inside_image_declines_truncated_and_near_objects() {
        let k = Intrinsics::new(300.0, 310.0, 80.5, 60.2, 160, 120).unwrap();
        let prep = prepare_mesh(0, &crate::shapes::cuboid(Vec3::splat(0.05))).unwrap();
        let at = |t: Vec3| Pose32::new(glam::Mat3::IDENTITY, t);
        let centred = region_inside_image(&k, &prep, &at(Vec3::new(0.0, 0.0, 0.8)), 0.01);
        let r = centred.expect("a small centred cube is inside the image");
        // 0.05 m at 0.8 m is 18.75 px wide; plus the margin and rounding.
        assert!((19..=25).contains(&r.w), "{r:?}");
        // Crossing the left border, behind the camera, or through the near plane.
        for t in [
            Vec3::new(-0.22, 0.0, 0.8),
            Vec3::new(0.0, 0.0, -0.8),
            Vec3::new(0.0, 0.0, 0.02),
        ] {
            assert_eq!(region_inside_image(&k, &prep, &at(t), 0.01), None, "{t}");
        }
    }

    #[test]
    fn silhouette_window_is_the_region_clipped_to_the_image() {
        // A 6×4 image on a 3× canvas (offset 6, 4); a 5×3 region straddling the left border.
        let k = Intrinsics::new(10.0, 10.0, 3.0, 2.0, 6, 4).unwrap();
        let r = Region {
            x0: 3,
            y0: 5,
            w: 5,
            h: 3,
        };
        // Silhouette pixels: canvas (4, 5) (outside the image) and (7, 6), (6, 7) (inside).
        let mut zs = vec![0.0f32; 15];
        zs[1] = 0.5; // (4, 5) → image (−2, 1)
        zs[5 + 4] = 0.7; // (7, 6) → image (1, 2)
        zs[10 + 3] = 0.9; // (6, 7) → image (0, 3)
        let s = silhouette_from_region(2, 3, &k, Some(r), &zs, 6, 4);
        assert_eq!(s.window, [0, 1, 2, 3]);
        assert_eq!((s.depth.width, s.depth.height), (2, 3));
        assert_eq!(s.px_count_all, 3);
        assert_eq!(s.px_count_in_image(), 2);
        assert_eq!(s.bbox, Some([-2, 1, 1, 3]));
        assert_eq!(
            (s.depth_at(1, 2), s.depth_at(0, 3), s.depth_at(0, 1)),
            (0.7, 0.9, 0.0)
        );
        assert_eq!(s.depth_at(5, 3), 0.0);
        let full = s.image_depth();
        assert_eq!((full.width, full.height), (6, 4));
        assert_eq!((full.get(1, 2), full.get(0, 3)), (0.7, 0.9));
        assert_eq!(full.data.iter().filter(|&&z| z > 0.0).count(), 2);
        assert_eq!(s.mask().get_pixel(1, 2).0, [255]);
        // No region: an empty window.
        let e = silhouette_from_region(0, 1, &k, None, &[], 6, 4);
        assert_eq!((e.window, e.px_count_all, e.bbox), ([0; 4], 0, None));
        assert_eq!(e.image_depth().data, vec![0.0; 24]);
    }

    #[test]
    fn canvas_shift_is_w_h_for_scale_3() {
        let k = Intrinsics::new(500.0, 510.0, 300.5, 200.25, 64, 48).unwrap();
        let (c, ox, oy) = canvas(&k, 3).unwrap();
        assert_eq!((ox, oy, c.width, c.height), (64, 48, 192, 144));
        assert_eq!((c.cx, c.cy), (364.5, 248.25));
        assert!(canvas(&k, 2).is_err());
        assert!(canvas(&k, 0).is_err());
    }
}
