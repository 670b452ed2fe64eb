//! One rendered frame turned into files: visibility on the clean depth, sensor noise per split
//! level, masks, `scene_gt_info`, optional EXR depth, then [`DatasetWriter::write_frame`].
//!
//! Runs on the worker threads; it never renders and never decides what a scene contains.
//! Masks and depth PNGs are encoded and written (atomically, with the dataset crate's own
//! encoders, so the bytes are those the writer would produce) on scoped threads **outside** the
//! writer's lock; only the colour image and the JSON records go through the locked
//! [`DatasetWriter`], so several workers encode at once.

use std::path::Path;

use bico_dataset::bop::{
    self, BicoTarget, DatasetWriter, FrameData, GtInfo, GtInstance, RgbFormat,
};
use bico_dataset::{DepthMap, Intrinsics, Mesh, Pose};

use super::JobError;
use crate::recipe::{ImageSpec, RgbFileFormat, VisibilityRule};
use crate::render::{Frame, RenderScene, Silhouette};
use crate::sensor::{NoiseChain, RgbNoiseChain, SensorInput};
use crate::visibility::{self, GtInfoValues, VisibilityOptions};

/// Most threads one frame's unlocked file writes (masks) use.
const WRITE_THREADS: usize = 16;

/// Everything the render thread hands to a worker for one frame.
#[derive(Debug)]
pub(crate) struct Rendered {
    /// Global frame index.
    pub k: u64,
    pub scene_id: u32,
    pub im_id: u32,
    /// The annotated objects only (instance ids `1..=n`, same as in the full render).
    pub annot_scene: RenderScene,
    /// Poses and obj_ids of the annotated objects, gt_id order.
    pub gt: Vec<GtInstance>,
    pub cam_w2c: Option<Pose>,
    /// `(gt_id, [lo, hi), visib_fract)` of an occlusion target.
    pub target: Option<(usize, [f64; 2], f64)>,
    /// The clean render of the whole scene.
    pub frame: Frame,
    /// `render_silhouettes(annot_scene, 3)`.
    pub silhouettes: Vec<Silhouette>,
}

/// Read-only settings shared by every worker.
pub(crate) struct FrameCtx {
    pub camera: Intrinsics,
    pub images: ImageSpec,
    pub rule: VisibilityRule,
    pub delta_m: f32,
    /// One per output split: its noise chains.
    pub chains: Vec<(NoiseChain, RgbNoiseChain)>,
    /// Seed of the run.
    pub seed: u64,
    pub meshes: Vec<Mesh>,
}

/// SplitMix64 of `seed` and `salt`: decorrelated, reproducible sub-seeds.
pub fn mix_seed(seed: u64, salt: u64) -> u64 {
    let mut z = seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of global frame `k` of a run seeded `seed`.
pub fn frame_seed(seed: u64, k: u64) -> u64 {
    mix_seed(seed, k.wrapping_add(1))
}

pub(crate) fn visibility_of(
    ctx: &FrameCtx,
    r: &Rendered,
) -> Result<Vec<visibility::InstanceVisibility>, JobError> {
    let opts = VisibilityOptions {
        delta: ctx.delta_m,
        surface_samples: 0,
        seed: 0,
    };
    visibility::compute_visibility(
        &r.annot_scene,
        &ctx.meshes,
        &r.frame,
        &r.silhouettes,
        &r.frame.depth,
        &opts,
    )
    .map_err(|e| JobError::Frame {
        k: r.k,
        problem: e.to_string(),
    })
}

/// The visible fraction of instance `gt_id` under `rule` (clean depth).
pub(crate) fn chosen(v: &visibility::InstanceVisibility, rule: VisibilityRule) -> GtInfoValues {
    match rule {
        VisibilityRule::Bop => v.gt_info_bop,
        VisibilityRule::Exact => v.gt_info,
    }
}

fn to_gt_info(v: GtInfoValues) -> GtInfo {
    let b = |x: [i64; 4]| x.map(|c| c.clamp(i32::MIN as i64, i32::MAX as i64) as i32);
    GtInfo {
        bbox_obj: b(v.bbox_obj),
        bbox_visib: b(v.bbox_visib),
        px_count_all: v.px_count_all,
        px_count_valid: v.px_count_valid,
        px_count_visib: v.px_count_visib,
        visib_fract: v.visib_fract,
    }
}

/// Writes frame `r` into every split writer (`writers[i]` gets `ctx.chains[i]`). Returns the
/// number of depth pixels clamped at 65535 units.
pub(crate) fn write_frame(
    ctx: &FrameCtx,
    r: &Rendered,
    writers: &[std::sync::Mutex<DatasetWriter>],
) -> Result<usize, JobError> {
    let vis = visibility_of(ctx, r)?;
    let gt_info: Vec<GtInfo> = vis
        .iter()
        .map(|v| to_gt_info(chosen(v, ctx.rule)))
        .collect();
    let masks: Vec<image::GrayImage> = vis.iter().map(|v| v.mask.clone()).collect();
    let masks_visib: Vec<image::GrayImage> = vis
        .into_iter()
        .map(|v| match ctx.rule {
            VisibilityRule::Bop => v.mask_visib_bop,
            VisibilityRule::Exact => v.mask_visib,
        })
        .collect();
    let bico = r.target.map(|(g, range, _)| BicoTarget {
        target_gt_id: g as u32,
        visib_range: range,
        visib_fract: gt_info[g].visib_fract,
    });
    let fs = frame_seed(ctx.seed, r.k);
    let (depth_seed, rgb_seed) = (mix_seed(fs, 0xD0), mix_seed(fs, 0xD1));
    let input = SensorInput::new(&r.frame.depth, &ctx.camera)
        .and_then(|i| i.with_rgb(&r.frame.rgb))
        .and_then(|i| match &r.frame.normals {
            Some(n) => i.with_normals(n),
            None => Ok(i),
        })
        .map_err(|e| JobError::Frame {
            k: r.k,
            problem: e.to_string(),
        })?;
    let rgb_format = match ctx.images.rgb {
        RgbFileFormat::Png => RgbFormat::Png,
        RgbFileFormat::Jpg => RgbFormat::Jpeg(ctx.images.jpeg_quality),
    };
    let mut clamped = 0;
    let stem = format!("{:06}", r.im_id);
    for (i, (dchain, rchain)) in ctx.chains.iter().enumerate() {
        let depth: DepthMap = dchain.apply(&input, depth_seed);
        let rgb = rchain.apply(&r.frame.rgb, rgb_seed);
        let dir = writers[i]
            .lock()
            .map_err(|_| JobError::Poisoned)?
            .scene_dir(r.scene_id);
        // Unlocked: depth, masks (and EXRs), encoded and written in parallel.
        let files: Vec<(std::path::PathBuf, &image::GrayImage)> = masks
            .iter()
            .enumerate()
            .map(|(g, m)| (dir.join(format!("mask/{stem}_{g:06}.png")), m))
            .chain(
                masks_visib
                    .iter()
                    .enumerate()
                    .map(|(g, m)| (dir.join(format!("mask_visib/{stem}_{g:06}.png")), m)),
            )
            .collect();
        // File writes end in an fsync each: waiting, not computing, so they run on scoped
        // threads (at most WRITE_THREADS) rather than on the rayon pool.
        let depth_path = dir.join(format!("depth/{stem}.png"));
        let (masks_done, depth_done, exr_done) = std::thread::scope(|sc| {
            let stride = WRITE_THREADS.min(files.len()).max(1);
            let handles: Vec<_> = (0..stride)
                .map(|t| {
                    let files = &files;
                    sc.spawn(move || {
                        files
                            .iter()
                            .skip(t)
                            .step_by(stride)
                            .try_for_each(|(p, m)| bop::images::write_mask(p, m))
                    })
                })
                .collect();
            let exr = sc.spawn(|| -> Result<(), JobError> {
                if ctx.images.exr_depth {
                    write_exr(
                        &dir.join(format!("depth_clean_exr/{stem}.exr")),
                        &r.frame.depth,
                    )?;
                    write_exr(&dir.join(format!("depth_noisy_exr/{stem}.exr")), &depth)?;
                }
                Ok(())
            });
            let depth_done = bop::images::write_depth(&depth_path, &depth, ctx.images.depth_scale);
            let masks_done = handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                .collect::<Result<Vec<()>, _>>();
            let exr_done = exr.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
            (masks_done, depth_done, exr_done)
        });
        masks_done?;
        exr_done?;
        clamped += depth_done?.clamped;
        // Locked: the colour image and the scene JSON records.
        let data = FrameData {
            camera: ctx.camera,
            depth_scale: ctx.images.depth_scale,
            cam_w2c: r.cam_w2c,
            gt: r.gt.clone(),
            gt_info: gt_info.clone(),
            rgb: &rgb,
            rgb_format,
            depth: None,
            masks: Vec::new(),
            masks_visib: Vec::new(),
            bico,
        };
        let mut w = writers[i].lock().map_err(|_| JobError::Poisoned)?;
        w.write_frame(r.scene_id, r.im_id, data)?;
    }
    Ok(clamped)
}

/// Writes planar depth in metres as a one-channel (`Z`) float32 OpenEXR, atomically.
pub fn write_exr(path: &Path, depth: &DepthMap) -> Result<(), JobError> {
    use exr::prelude::*;
    let w = depth.width as usize;
    let channels = SpecificChannels::build()
        .with_channel("Z")
        .with_pixel_fn(|p: Vec2<usize>| (depth.data[p.1 * w + p.0],));
    let image = Image::from_channels((w, depth.height as usize), channels);
    let mut buf = std::io::Cursor::new(Vec::new());
    image
        .write()
        .non_parallel()
        .to_buffered(&mut buf)
        .map_err(|e| JobError::Frame {
            k: 0,
            problem: format!("{}: EXR encoding failed: {e}", path.display()),
        })?;
    bico_dataset::io::write_atomic(path, buf.get_ref()).map_err(|source| JobError::Io {
        path: path.to_path_buf(),
        source,
    })
}
