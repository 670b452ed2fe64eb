//! Writing a BOP dataset frame by frame: images straight to disk, per-scene JSON files
//! accumulated in memory and flushed atomically.
//!
//! Scene JSONs (`scene_camera.json`, `scene_gt.json`, `scene_gt_info.json`, `scene_gt_bico.json`)
//! are rewritten whole on [`DatasetWriter::finish_scene`], [`DatasetWriter::flush`],
//! [`DatasetWriter::finish`], every [`DatasetWriter::set_flush_every`] frames, and (best effort)
//! on drop. An interrupted run therefore leaves whole files, and a resumed run reopens a scene by
//! reading its existing JSONs and continues. Inputs are in metres; files get millimetres.
//! Every frame is checked for consistency (sizes, counts, finite poses) before anything is
//! written. This module never reads images.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use image::{GrayImage, RgbImage};

use crate::camera::{DepthMap, Intrinsics};
use crate::pose::Pose;

use super::images::{self, DepthWriteStats, RgbFormat};
use super::scene::{
    self, BicoTarget, CameraJson, GtInfo, GtInstance, SceneBico, SceneCamera, SceneCameras,
    SceneGt, SceneGtInfo,
};
use super::{BopError, ModelsInfo};

/// Default number of frames between automatic flushes of the scene JSONs.
pub const DEFAULT_FLUSH_EVERY: usize = 100;

/// Everything written for one frame. Poses in metres, depth in metres.
#[derive(Debug, Clone)]
pub struct FrameData<'a> {
    /// Intrinsics (cam_K and the image size every image must have).
    pub camera: Intrinsics,
    /// Depth PNG scale: mm per unit (BlenderProc uses 0.1).
    pub depth_scale: f64,
    /// Optional world-to-camera pose (`cam_R_w2c`, `cam_t_w2c`).
    pub cam_w2c: Option<Pose>,
    /// Instances; the index is the gt_id.
    pub gt: Vec<GtInstance>,
    /// One entry per instance, or empty for no `scene_gt_info`.
    pub gt_info: Vec<GtInfo>,
    /// The colour image.
    pub rgb: &'a RgbImage,
    /// How to store it.
    pub rgb_format: RgbFormat,
    /// Optional depth (metres).
    pub depth: Option<&'a DepthMap>,
    /// Full-silhouette masks, one per instance, or empty for none.
    pub masks: Vec<GrayImage>,
    /// Visible masks, one per instance, or empty for none.
    pub masks_visib: Vec<GrayImage>,
    /// Optional occlusion target (our `scene_gt_bico.json`).
    pub bico: Option<BicoTarget>,
}

#[derive(Debug, Default)]
struct SceneBuf {
    dir: PathBuf,
    cameras: SceneCameras,
    gt: SceneGt,
    gt_info: SceneGtInfo,
    bico: SceneBico,
    dirty: bool,
}

impl SceneBuf {
    /// Opens a scene buffer, reading the scene's existing JSON files (resume).
    fn open(dir: PathBuf) -> Result<Self, BopError> {
        let mut b = SceneBuf {
            dir,
            ..Default::default()
        };
        let p = b.dir.join("scene_camera.json");
        if p.is_file() {
            b.cameras = scene::read_scene_camera(&p)?;
        }
        let p = b.dir.join("scene_gt.json");
        if p.is_file() {
            b.gt = scene::read_scene_gt(&p)?;
        }
        let p = b.dir.join("scene_gt_info.json");
        if p.is_file() {
            b.gt_info = scene::read_scene_gt_info(&p)?;
        }
        let p = b.dir.join("scene_gt_bico.json");
        if p.is_file() {
            b.bico = scene::read_scene_gt_bico(&p)?;
        }
        Ok(b)
    }

    fn flush(&mut self) -> Result<(), BopError> {
        if !self.dirty {
            return Ok(());
        }
        scene::write_scene_camera(&self.dir.join("scene_camera.json"), &self.cameras)?;
        scene::write_scene_gt(&self.dir.join("scene_gt.json"), &self.gt)?;
        if self.gt_info.values().any(|v| !v.is_empty()) {
            scene::write_scene_gt_info(&self.dir.join("scene_gt_info.json"), &self.gt_info)?;
        }
        if !self.bico.is_empty() {
            scene::write_scene_gt_bico(&self.dir.join("scene_gt_bico.json"), &self.bico)?;
        }
        self.dirty = false;
        Ok(())
    }
}

/// Writes one split of a BOP dataset.
#[derive(Debug)]
pub struct DatasetWriter {
    root: PathBuf,
    split_dir: PathBuf,
    scenes: BTreeMap<u32, SceneBuf>,
    flush_every: usize,
    since_flush: usize,
}

fn field(file: PathBuf, field: String, problem: String) -> BopError {
    BopError::Field {
        file,
        field,
        problem,
    }
}

impl DatasetWriter {
    /// A writer for split `split` (e.g. `train_pbr`) of the dataset at `root`. Folders are
    /// created; existing scenes are reopened (their JSONs read) when first written to.
    pub fn create(root: &Path, split: &str) -> Result<Self, BopError> {
        if split.is_empty() || split.contains(['/', '\\']) || split.starts_with("models") {
            return Err(field(
                root.to_path_buf(),
                "split".into(),
                format!("invalid split name {split:?}"),
            ));
        }
        let split_dir = root.join(split);
        std::fs::create_dir_all(&split_dir).map_err(|e| BopError::io(&split_dir, e))?;
        Ok(Self {
            root: root.to_path_buf(),
            split_dir,
            scenes: BTreeMap::new(),
            flush_every: DEFAULT_FLUSH_EVERY,
            since_flush: 0,
        })
    }

    /// Flush the scene JSONs every `n` frames (at least 1).
    pub fn set_flush_every(&mut self, n: usize) {
        self.flush_every = n.max(1);
    }

    /// The folder of scene `scene_id` in this split.
    pub fn scene_dir(&self, scene_id: u32) -> PathBuf {
        self.split_dir.join(format!("{scene_id:06}"))
    }

    fn check(dir: &Path, im_id: u32, f: &FrameData) -> Result<(), BopError> {
        let want = (f.camera.width, f.camera.height);
        let size_err = |what: String, got: (u32, u32)| BopError::Image {
            file: dir.join(what),
            problem: format!(
                "image is {}x{} but the camera is {}x{}",
                got.0, got.1, want.0, want.1
            ),
        };
        if f.rgb.dimensions() != want {
            return Err(size_err(
                format!("rgb/{im_id:06}.{}", f.rgb_format.extension()),
                f.rgb.dimensions(),
            ));
        }
        if let Some(d) = f.depth {
            if (d.width, d.height) != want {
                return Err(size_err(
                    format!("depth/{im_id:06}.png"),
                    (d.width, d.height),
                ));
            }
        }
        let n = f.gt.len();
        let gt_file = dir.join("scene_gt.json");
        for (name, len) in [
            ("masks", f.masks.len()),
            ("masks_visib", f.masks_visib.len()),
            ("gt_info", f.gt_info.len()),
        ] {
            if len != 0 && len != n {
                return Err(field(
                    gt_file.clone(),
                    format!("{im_id}"),
                    format!("{len} {name} for {n} GT instances"),
                ));
            }
        }
        for (folder, list) in [("mask", &f.masks), ("mask_visib", &f.masks_visib)] {
            for (g, m) in list.iter().enumerate() {
                if m.dimensions() != want {
                    return Err(size_err(
                        format!("{folder}/{im_id:06}_{g:06}.png"),
                        m.dimensions(),
                    ));
                }
            }
        }
        for (g, inst) in f.gt.iter().enumerate() {
            if !inst.pose.is_finite() {
                return Err(field(
                    gt_file.clone(),
                    format!("{im_id}[{g}].cam_R_m2c"),
                    "non-finite pose".into(),
                ));
            }
        }
        if let Some(p) = &f.cam_w2c {
            if !p.is_finite() {
                return Err(field(
                    dir.join("scene_camera.json"),
                    format!("{im_id}.cam_R_w2c"),
                    "non-finite pose".into(),
                ));
            }
        }
        if !(f.depth_scale.is_finite() && f.depth_scale > 0.0) {
            return Err(field(
                dir.join("scene_camera.json"),
                format!("{im_id}.depth_scale"),
                format!("must be finite and positive, got {}", f.depth_scale),
            ));
        }
        if let Some(b) = &f.bico {
            if b.target_gt_id as usize >= n {
                return Err(field(
                    dir.join("scene_gt_bico.json"),
                    format!("{im_id}.target_gt_id"),
                    format!("{} is not a gt_id of {n} instances", b.target_gt_id),
                ));
            }
        }
        Ok(())
    }

    /// Writes the images of frame `im_id` of scene `scene_id` and records its annotations (the
    /// JSONs are flushed later). Rewriting an existing im_id replaces it. Returns what the depth
    /// conversion had to clamp (all zero without depth).
    pub fn write_frame(
        &mut self,
        scene_id: u32,
        im_id: u32,
        frame: FrameData<'_>,
    ) -> Result<DepthWriteStats, BopError> {
        let dir = self.scene_dir(scene_id);
        Self::check(&dir, im_id, &frame)?;
        let buf = match self.scenes.entry(scene_id) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => e.insert(SceneBuf::open(dir.clone())?),
        };
        let stem = format!("{im_id:06}");
        images::write_rgb(
            &dir.join(format!("rgb/{stem}.{}", frame.rgb_format.extension())),
            frame.rgb,
            frame.rgb_format,
        )?;
        let stats = match frame.depth {
            Some(d) => {
                images::write_depth(&dir.join(format!("depth/{stem}.png")), d, frame.depth_scale)?
            }
            None => DepthWriteStats::default(),
        };
        for (folder, list) in [("mask", &frame.masks), ("mask_visib", &frame.masks_visib)] {
            for (g, m) in list.iter().enumerate() {
                images::write_mask(&dir.join(format!("{folder}/{stem}_{g:06}.png")), m)?;
            }
        }
        buf.cameras.insert(
            im_id,
            SceneCamera {
                cam_k: frame.camera.to_cam_k(),
                depth_scale: frame.depth_scale,
                cam_w2c: frame.cam_w2c,
                view_level: None,
            },
        );
        if frame.gt_info.len() == frame.gt.len() {
            buf.gt_info.insert(im_id, frame.gt_info);
        } else {
            buf.gt_info.remove(&im_id);
        }
        buf.gt.insert(im_id, frame.gt);
        match frame.bico {
            Some(b) => buf.bico.insert(im_id, b),
            None => buf.bico.remove(&im_id),
        };
        buf.dirty = true;
        self.since_flush += 1;
        if self.since_flush >= self.flush_every {
            self.flush()?;
        }
        Ok(stats)
    }

    /// Flushes the JSONs of scene `scene_id` and forgets its buffer (a later frame of the same
    /// scene reopens it from disk).
    pub fn finish_scene(&mut self, scene_id: u32) -> Result<(), BopError> {
        if let Some(mut b) = self.scenes.remove(&scene_id) {
            b.flush()?;
        }
        Ok(())
    }

    /// Flushes the JSONs of every scene with unwritten frames.
    pub fn flush(&mut self) -> Result<(), BopError> {
        for b in self.scenes.values_mut() {
            b.flush()?;
        }
        self.since_flush = 0;
        Ok(())
    }

    /// Flushes everything and closes the writer.
    pub fn finish(mut self) -> Result<(), BopError> {
        self.flush()?;
        self.scenes.clear();
        Ok(())
    }

    /// Writes the dataset-level `camera.json`.
    pub fn write_camera_json(&self, cam: &CameraJson) -> Result<(), BopError> {
        scene::write_camera_json(&self.root.join("camera.json"), cam)
    }

    /// Writes `models/models_info.json`.
    pub fn write_models_info(&self, info: &ModelsInfo) -> Result<(), BopError> {
        super::write_models_info(&self.root.join("models/models_info.json"), info)
    }
}

impl Drop for DatasetWriter {
    fn drop(&mut self) {
        for b in self.scenes.values_mut() {
            if let Err(e) = b.flush() {
                tracing::warn!("flushing scene JSONs on drop failed: {e}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bop::reader::Dataset;
    use glam::{DMat3, DVec3};

    fn k() -> Intrinsics {
        Intrinsics::new(50.0, 51.0, 15.5, 11.5, 32, 24).unwrap()
    }

    fn frame<'a>(rgb: &'a RgbImage, depth: &'a DepthMap, n: usize) -> FrameData<'a> {
        let gt = (0..n)
            .map(|i| GtInstance {
                obj_id: i as u32 + 1,
                pose: Pose::new(
                    DMat3::from_rotation_z(0.3 * i as f64),
                    DVec3::new(0.01 * i as f64, -0.02, 0.8),
                ),
            })
            .collect();
        let mut m = GrayImage::new(32, 24);
        m.put_pixel(3, 4, image::Luma([255]));
        FrameData {
            camera: k(),
            depth_scale: 0.1,
            cam_w2c: Some(Pose::from_translation(DVec3::new(0.0, 0.0, 1.0))),
            gt,
            gt_info: vec![
                GtInfo {
                    bbox_obj: [3, 4, 0, 0],
                    bbox_visib: [3, 4, 0, 0],
                    px_count_all: 1,
                    px_count_valid: 1,
                    px_count_visib: 1,
                    visib_fract: 1.0,
                };
                n
            ],
            rgb,
            rgb_format: RgbFormat::Png,
            depth: Some(depth),
            masks: vec![m.clone(); n],
            masks_visib: vec![m; n],
            bico: (n > 0).then_some(BicoTarget {
                target_gt_id: 0,
                visib_range: [0.5, 0.6],
                visib_fract: 0.55,
            }),
        }
    }

    #[test]
    fn written_dataset_reads_back() {
        let d = tempfile::tempdir().unwrap();
        let rgb = RgbImage::from_pixel(32, 24, image::Rgb([10, 20, 30]));
        let mut depth = DepthMap::zeros(32, 24);
        depth.set(3, 4, 0.8123);
        let mut w = DatasetWriter::create(d.path(), "train_pbr").unwrap();
        w.write_camera_json(&CameraJson::from_intrinsics(&k(), 0.1))
            .unwrap();
        w.write_frame(0, 0, frame(&rgb, &depth, 2)).unwrap();
        w.write_frame(0, 1, frame(&rgb, &depth, 1)).unwrap();
        let mut f = frame(&rgb, &depth, 3);
        f.rgb_format = RgbFormat::Jpeg(95);
        w.write_frame(1, 7, f).unwrap();
        w.finish().unwrap();
        let sc = d.path().join("train_pbr/000000");
        for name in [
            "scene_camera.json",
            "scene_gt.json",
            "scene_gt_info.json",
            "scene_gt_bico.json",
            "rgb/000000.png",
            "depth/000001.png",
            "mask/000000_000001.png",
            "mask_visib/000001_000000.png",
        ] {
            assert!(sc.join(name).is_file(), "{name}");
        }
        let ds = Dataset::open(d.path()).unwrap();
        let s0 = ds.split("train_pbr").unwrap().scene(0).unwrap();
        assert_eq!(s0.frame_ids().unwrap(), &[0, 1]);
        assert_eq!(s0.gt(0).unwrap().len(), 2);
        assert_eq!(s0.camera(1).unwrap(), k());
        let z = s0.depth(0).unwrap().unwrap().get(3, 4);
        assert!((z - 0.8123).abs() < 0.5e-4 + 1e-6, "{z}");
        assert_eq!(s0.rgb(0).unwrap(), rgb);
        assert_eq!(s0.bico(0).unwrap().unwrap().visib_fract, 0.55);
        let s1 = ds.split("train_pbr").unwrap().scene(1).unwrap();
        assert!(s1.rgb_path(7).unwrap().extension().unwrap() == "jpg");
        assert_eq!(s1.mask(7, 2).unwrap().unwrap().get_pixel(3, 4).0, [255]);
    }

    #[test]
    fn resume_keeps_earlier_frames_and_periodic_flush_writes() {
        let d = tempfile::tempdir().unwrap();
        let rgb = RgbImage::new(32, 24);
        let depth = DepthMap::zeros(32, 24);
        {
            let mut w = DatasetWriter::create(d.path(), "train_pbr").unwrap();
            w.set_flush_every(1);
            w.write_frame(3, 0, frame(&rgb, &depth, 1)).unwrap();
            // Flushed after one frame, before any finish.
            let gt = scene::read_scene_gt(&w.scene_dir(3).join("scene_gt.json")).unwrap();
            assert_eq!(gt.len(), 1);
            std::mem::forget(w); // simulate a crash: no drop, no finish
        }
        let mut w = DatasetWriter::create(d.path(), "train_pbr").unwrap();
        w.write_frame(3, 1, frame(&rgb, &depth, 2)).unwrap();
        w.finish_scene(3).unwrap();
        let gt = scene::read_scene_gt(&d.path().join("train_pbr/000003/scene_gt.json")).unwrap();
        assert_eq!(gt.keys().copied().collect::<Vec<_>>(), vec![0, 1]);
        assert_eq!(gt[&1].len(), 2);
    }

    #[test]
    fn inconsistent_frames_are_refused_before_writing() {
        let d = tempfile::tempdir().unwrap();
        let rgb = RgbImage::new(32, 24);
        let depth = DepthMap::zeros(32, 24);
        let mut w = DatasetWriter::create(d.path(), "test").unwrap();
        let mut f = frame(&rgb, &depth, 2);
        f.masks.pop();
        let e = w.write_frame(0, 5, f).unwrap_err().to_string();
        assert!(
            e.contains("scene_gt.json") && e.contains("1 masks for 2"),
            "{e}"
        );
        let mut f = frame(&rgb, &depth, 2);
        f.masks_visib[1] = GrayImage::new(8, 8);
        let e = w.write_frame(0, 5, f).unwrap_err().to_string();
        assert!(
            e.contains("mask_visib/000005_000001.png") && e.contains("8x8"),
            "{e}"
        );
        let mut f = frame(&rgb, &depth, 1);
        f.gt[0].pose.t.x = f64::NAN;
        let e = w.write_frame(0, 5, f).unwrap_err().to_string();
        assert!(e.contains("5[0].cam_R_m2c"), "{e}");
        assert!(!d.path().join("test/000000/rgb/000005.png").exists());
        assert!(DatasetWriter::create(d.path(), "models").is_err());
    }
}
