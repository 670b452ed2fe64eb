//! The ground truth of a scene: `scene_gt.json` (poses, obj_ids), `scene_gt_info.json`
//! (visibility and boxes) and our `scene_gt_bico.json` (the generator's occlusion target).

use std::collections::BTreeSet;
use std::path::Path;

use super::Ctx;
use crate::bop::scene::{self, GtInfo, GtInstance, SceneBico, SceneGt, SceneGtInfo};
use crate::bop::{BopError, ModelsInfo};

/// Reads a scene's `scene_gt.json` (required): the good frames, and the ids of frames that had
/// a bad entry (each reported). Rotations that are not orthonormal are summarised in one
/// problem: a warning, or an error when the worst is not a rotation at all.
pub(super) fn read_scene_gt(cx: &mut Ctx, gt_p: &Path) -> (SceneGt, BTreeSet<u32>) {
    let mut gt = SceneGt::new();
    let mut bad_gt_frames = BTreeSet::new();
    let Some(b) = cx.read_required(gt_p) else {
        return (gt, bad_gt_frames);
    };
    match scene::parse_scene_gt(gt_p, &b) {
        Ok((p, stats)) => {
            for e in &p.problems {
                if let BopError::Field { field, .. } = e {
                    if let Some(k) = field.split(['[', '.']).next() {
                        if let Ok(id) = k.parse::<u32>() {
                            bad_gt_frames.insert(id);
                        }
                    }
                }
                cx.bop(e);
            }
            gt = p.value;
            if let Some((field, err, det)) = stats.worst {
                let message = format!(
                    "{} of {} rotations are not orthonormal (tolerance {:e}); worst: \
                     max |R R^T - I| = {err:.3e}, det = {det:.6}",
                    stats.non_orthonormal,
                    stats.instances,
                    scene::ORTHONORMALITY_TOLERANCE
                );
                // Beyond printing precision: not a rotation at all (an error, not a warning).
                if err > scene::NOT_A_ROTATION || det <= 0.0 {
                    cx.err(gt_p, Some(field), message);
                } else {
                    cx.warn(gt_p, Some(field), message);
                }
            }
        }
        Err(e) => cx.bop(&e),
    }
    (gt, bad_gt_frames)
}

/// Every obj_id of frame `im` must be in `models_info.json` (when there is one).
pub(super) fn check_obj_ids(
    cx: &mut Ctx,
    gt_p: &Path,
    im: u32,
    insts: &[GtInstance],
    models_info: Option<&ModelsInfo>,
) {
    for (g, inst) in insts.iter().enumerate() {
        if models_info.is_some_and(|m| !m.contains_key(&inst.obj_id)) {
            cx.err(
                gt_p,
                Some(format!("{im}[{g}].obj_id")),
                format!("obj_id {} is not in models_info.json", inst.obj_id),
            );
        }
    }
}

/// Reads a scene's `scene_gt_info.json` when there is one; its absence is a warning unless the
/// scene is RGB only.
pub(super) fn read_scene_gt_info(
    cx: &mut Ctx,
    info_p: &Path,
    rgb_only: bool,
) -> Option<SceneGtInfo> {
    if info_p.is_file() {
        cx.parsed(
            std::fs::read(info_p)
                .map_err(|e| BopError::io(info_p, e))
                .and_then(|b| scene::parse_scene_gt_info(info_p, &b)),
        )
    } else {
        if !rgb_only {
            cx.warn(info_p, None, "no scene_gt_info.json");
        }
        None
    }
}

/// The `scene_gt_info.json` entry of frame `im`, which has `n` GT instances: present, one
/// entry per instance, each possible.
pub(super) fn check_frame_gt_info(
    cx: &mut Ctx,
    info_p: &Path,
    info: &SceneGtInfo,
    im: u32,
    n: usize,
) {
    match info.get(&im) {
        None => cx.err(
            info_p,
            Some(im.to_string()),
            "frame is in scene_gt.json but not in scene_gt_info.json",
        ),
        Some(list) if list.len() != n => cx.err(
            info_p,
            Some(im.to_string()),
            format!("{} entries for {n} GT instances", list.len()),
        ),
        Some(list) => {
            for (g, i) in list.iter().enumerate() {
                check_gt_info(cx, info_p, im, g, i);
            }
        }
    }
}

/// One instance's `scene_gt_info` values: `visib_fract` in [0, 1], boxes `[-1, -1, -1, -1]`
/// exactly when nothing is visible and of non-negative size otherwise, and no more valid than
/// total pixels.
fn check_gt_info(cx: &mut Ctx, file: &Path, im: u32, g: usize, i: &GtInfo) {
    let field = |f: &str| Some(format!("{im}[{g}].{f}"));
    if !(0.0..=1.0).contains(&i.visib_fract) {
        cx.err(
            file,
            field("visib_fract"),
            format!("{} is outside [0, 1]", i.visib_fract),
        );
    }
    let none = i.px_count_visib == 0;
    for (name, b) in [("bbox_visib", i.bbox_visib), ("bbox_obj", i.bbox_obj)] {
        let is_none = b == GtInfo::NO_BBOX;
        if none && !is_none {
            cx.err(
                file,
                field(name),
                format!("px_count_visib is 0 but {name} is {b:?}, not [-1, -1, -1, -1]"),
            );
        } else if !none && is_none {
            cx.err(
                file,
                field(name),
                format!(
                    "{name} is [-1, -1, -1, -1] but px_count_visib is {}",
                    i.px_count_visib
                ),
            );
        } else if !is_none && (b[2] < 0 || b[3] < 0) {
            cx.err(file, field(name), format!("negative width or height {b:?}"));
        }
    }
    if i.px_count_valid > i.px_count_all {
        cx.err(
            file,
            field("px_count_valid"),
            format!(
                "px_count_valid {} exceeds px_count_all {}",
                i.px_count_valid, i.px_count_all
            ),
        );
    }
}

/// Frames of `scene_gt_info.json` that `scene_gt.json` lacks (frames whose `scene_gt` entry
/// was bad are not counted again).
pub(super) fn check_extra_gt_info_frames(
    cx: &mut Ctx,
    info_p: &Path,
    info: &SceneGtInfo,
    gt: &SceneGt,
    bad_gt_frames: &BTreeSet<u32>,
) {
    let extra: Vec<u32> = info
        .keys()
        .filter(|k| !gt.contains_key(k) && !bad_gt_frames.contains(k))
        .copied()
        .collect();
    if !extra.is_empty() {
        cx.err(
            info_p,
            None,
            format!("frames {extra:?} are not in scene_gt.json"),
        );
    }
}

/// Reads a scene's `scene_gt_bico.json` when there is one.
pub(super) fn read_scene_gt_bico(cx: &mut Ctx, bico_p: &Path) -> Option<SceneBico> {
    if bico_p.is_file() {
        cx.parsed(
            std::fs::read(bico_p)
                .map_err(|e| BopError::io(bico_p, e))
                .and_then(|b| scene::parse_scene_gt_bico(bico_p, &b)),
        )
    } else {
        None
    }
}

/// The `scene_gt_bico.json` entry of frame `im` (when there is one), which has `n` GT
/// instances: a valid target gt_id, a range within [0, 1] and a visible fraction in [0, 1].
pub(super) fn check_frame_bico(cx: &mut Ctx, bico_p: &Path, bico: &SceneBico, im: u32, n: usize) {
    let Some(b) = bico.get(&im) else { return };
    if b.target_gt_id as usize >= n {
        cx.err(
            bico_p,
            Some(format!("{im}.target_gt_id")),
            format!("{} is not a gt_id ({n} instances)", b.target_gt_id),
        );
    }
    let [lo, hi] = b.visib_range;
    if !(0.0 <= lo && lo <= hi && hi <= 1.0) {
        cx.err(
            bico_p,
            Some(format!("{im}.visib_range")),
            format!("[{lo}, {hi}] is not a range within [0, 1]"),
        );
    }
    if !(0.0..=1.0).contains(&b.visib_fract) {
        cx.err(
            bico_p,
            Some(format!("{im}.visib_fract")),
            format!("{} is outside [0, 1]", b.visib_fract),
        );
    }
}
