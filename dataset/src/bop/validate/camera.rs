//! The dataset-level `camera.json` and the intrinsics of each frame in `scene_camera.json`.

use std::path::Path;

use super::Ctx;
use crate::bop::scene::{self, CameraJson, SceneCameras};

/// Reads `camera.json` (optional) and checks its image size and intrinsics; returns it when it
/// parses.
pub(super) fn check_camera_json(cx: &mut Ctx, root: &Path) -> Option<CameraJson> {
    let cam_path = root.join("camera.json");
    if !cam_path.is_file() {
        return None;
    }
    let c = scene::read_camera_json(&cam_path)
        .map_err(|e| cx.bop(&e))
        .ok()?;
    let size = (c.width > 0 && c.height > 0).then_some((c.width, c.height));
    if size.is_none() {
        cx.err(
            &cam_path,
            Some("width".into()),
            format!("image size {}x{} is not positive", c.width, c.height),
        );
    }
    let k = [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0];
    for (field, problem) in intrinsics_problems(&k, c.depth_scale, size) {
        cx.err(&cam_path, Some(field.to_string()), problem);
    }
    Some(c)
}

/// Reads a scene's `scene_camera.json` (required): the good frames, each bad entry reported.
pub(super) fn read_scene_camera(cx: &mut Ctx, cam_p: &Path) -> SceneCameras {
    cx.read_required(cam_p)
        .and_then(|b| cx.parsed(scene::parse_scene_camera(cam_p, &b)))
        .unwrap_or_default()
}

/// The `cam_K` and `depth_scale` of frame `im` in `scene_camera.json`, against the frame's
/// image size when known.
pub(super) fn check_frame_intrinsics(
    cx: &mut Ctx,
    cam_p: &Path,
    cams: &SceneCameras,
    im: u32,
    frame_size: Option<(u32, u32)>,
) {
    if let Some(c) = cams.get(&im) {
        for (field, problem) in intrinsics_problems(&c.cam_k, c.depth_scale, frame_size) {
            cx.err(cam_p, Some(format!("{im}.{field}")), problem);
        }
    }
}

/// The problems of a BOP `cam_K` (row-major) and `depth_scale`, as (field, message): finite
/// values, positive focal lengths, no skew, `cam_K[8] = 1`, the principal point inside the image
/// of size `size` (when known), and a positive finite `depth_scale`.
fn intrinsics_problems(
    k: &[f64; 9],
    depth_scale: f64,
    size: Option<(u32, u32)>,
) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    if let Some(i) = k.iter().position(|v| !v.is_finite()) {
        out.push(("cam_K", format!("cam_K[{i}] is not finite: {k:?}")));
        return out;
    }
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    if fx <= 0.0 || fy <= 0.0 {
        out.push((
            "cam_K",
            format!("focal lengths must be positive: fx {fx}, fy {fy} (cam_K[0], cam_K[4])"),
        ));
    }
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 {
        out.push((
            "cam_K",
            format!("expected [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew), got {k:?}"),
        ));
    }
    if (k[8] - 1.0).abs() > 1e-9 {
        out.push(("cam_K", format!("cam_K[8] must be 1, got {}", k[8])));
    }
    if let Some((w, h)) = size {
        if !(0.0..=w as f64).contains(&cx) || !(0.0..=h as f64).contains(&cy) {
            out.push((
                "cam_K",
                format!("principal point ({cx}, {cy}) is outside the {w}x{h} image"),
            ));
        }
    }
    if !(depth_scale.is_finite() && depth_scale > 0.0) {
        out.push((
            "depth_scale",
            format!("{depth_scale} is not a positive number"),
        ));
    }
    out
}
