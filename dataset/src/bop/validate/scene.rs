//! One scene folder: reads its annotation files, then walks every frame through the checks of
//! each file kind, in a fixed order (frame listing, RGB, depth, intrinsics, obj_ids, masks,
//! `scene_gt_info`, `scene_gt_bico`).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::masks::{self, MaskFolders};
use super::{camera, gt, images, Ctx, ValidateOptions};
use crate::bop::scene::{SceneBico, SceneCameras, SceneGt, SceneGtInfo};
use crate::bop::ModelsInfo;

/// A scene's annotation files, with what could be read of each.
struct SceneFiles {
    cam_p: PathBuf,
    gt_p: PathBuf,
    info_p: PathBuf,
    bico_p: PathBuf,
    cams: SceneCameras,
    gt: SceneGt,
    /// Frames with a bad `scene_gt.json` entry (already reported).
    bad_gt_frames: BTreeSet<u32>,
    gt_info: Option<SceneGtInfo>,
    bico: Option<SceneBico>,
}

impl SceneFiles {
    /// Reads `scene_camera.json`, `scene_gt.json`, `scene_gt_info.json` and
    /// `scene_gt_bico.json` of the scene at `dir`, in that order, reporting their problems.
    fn read(cx: &mut Ctx, dir: &Path, rgb_only: bool) -> Self {
        let cam_p = dir.join("scene_camera.json");
        let gt_p = dir.join("scene_gt.json");
        let info_p = dir.join("scene_gt_info.json");
        let bico_p = dir.join("scene_gt_bico.json");
        let cams = camera::read_scene_camera(cx, &cam_p);
        let (gt, bad_gt_frames) = gt::read_scene_gt(cx, &gt_p);
        let gt_info = gt::read_scene_gt_info(cx, &info_p, rgb_only);
        let bico = gt::read_scene_gt_bico(cx, &bico_p);
        Self {
            cam_p,
            gt_p,
            info_p,
            bico_p,
            cams,
            gt,
            bad_gt_frames,
            gt_info,
            bico,
        }
    }

    /// Every frame id any of `scene_gt.json` and `scene_camera.json` mentions, sorted.
    fn frame_ids(&self) -> Vec<u32> {
        let mut frames: Vec<u32> = self
            .gt
            .keys()
            .chain(self.cams.keys())
            .chain(self.bad_gt_frames.iter())
            .copied()
            .collect();
        frames.sort_unstable();
        frames.dedup();
        frames
    }

    /// A frame must be in both `scene_camera.json` and `scene_gt.json`: missing from the first
    /// is an error, from the second a warning.
    fn check_frame_listed(&self, cx: &mut Ctx, im: u32) {
        if !self.cams.contains_key(&im) && self.gt.contains_key(&im) {
            cx.err(
                &self.cam_p,
                Some(im.to_string()),
                "frame is in scene_gt.json but not in scene_camera.json",
            );
        }
        if !self.gt.contains_key(&im) && !self.bad_gt_frames.contains(&im) {
            cx.warn(
                &self.gt_p,
                Some(im.to_string()),
                "frame is in scene_camera.json but has no ground truth",
            );
        }
    }
}

/// What the checks of every frame of one scene share.
struct SceneCheck<'a> {
    dir: &'a Path,
    /// The image size of `camera.json`, when known.
    size: Option<(u32, u32)>,
    models_info: Option<&'a ModelsInfo>,
    opts: &'a ValidateOptions,
    files: SceneFiles,
    has_depth: bool,
    mask_dirs: MaskFolders,
}

/// Validates one scene; returns its frame ids.
pub(super) fn validate_scene(
    cx: &mut Ctx,
    dir: &Path,
    size: Option<(u32, u32)>,
    models_info: Option<&ModelsInfo>,
    rgb_only: bool,
    opts: &ValidateOptions,
) -> Vec<u32> {
    let files = SceneFiles::read(cx, dir, rgb_only);
    let frames = files.frame_ids();
    let has_depth = images::check_depth_folder(cx, dir, rgb_only);
    let mask_dirs = masks::index_mask_folders(cx, dir, rgb_only);
    let s = SceneCheck {
        dir,
        size,
        models_info,
        opts,
        files,
        has_depth,
        mask_dirs,
    };
    for &im in &frames {
        s.check_frame(cx, im);
    }
    let f = &s.files;
    if let Some(info) = &f.gt_info {
        gt::check_extra_gt_info_frames(cx, &f.info_p, info, &f.gt, &f.bad_gt_frames);
    }
    frames
}

impl SceneCheck<'_> {
    /// Every check of frame `im`, in order.
    fn check_frame(&self, cx: &mut Ctx, im: u32) {
        let (dir, f, opts) = (self.dir, &self.files, self.opts);
        let stem = format!("{im:06}");
        f.check_frame_listed(cx, im);
        let frame_size = images::check_rgb(cx, dir, &stem, self.size, opts.decode_all);
        if self.has_depth {
            images::check_depth(cx, dir, &stem, frame_size, opts.decode_all);
        }
        camera::check_frame_intrinsics(cx, &f.cam_p, &f.cams, im, frame_size);
        let Some(insts) = f.gt.get(&im) else { return };
        let n = insts.len();
        gt::check_obj_ids(cx, &f.gt_p, im, insts, self.models_info);
        for (folder, files) in &self.mask_dirs {
            let Some(files) = files else { continue };
            masks::check_frame_masks(
                cx,
                dir,
                (folder, files),
                im,
                n,
                frame_size,
                opts.decode_masks,
            );
        }
        if let Some(info) = &f.gt_info {
            gt::check_frame_gt_info(cx, &f.info_p, info, im, n);
        }
        if let Some(bico) = &f.bico {
            gt::check_frame_bico(cx, &f.bico_p, bico, im, n);
        }
    }
}
