//! A lazy, read-only view of a BOP dataset folder: splits, scenes, frames, annotations and images.
//!
//! [`Dataset::open`] reads only the dataset-level files (`models/models_info.json`,
//! `camera.json`, `dataset_info.json`) and lists folders. A scene's JSON files are read the first
//! time the scene is touched (cached in a [`OnceLock`]); images are read only on demand. So a
//! 100k-frame dataset opens in milliseconds. Everything returned is in metres (poses, depth);
//! millimetres stay in the files. Meshes are not loaded here: [`Dataset::model_path`] gives the
//! path. This module never writes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use image::{GrayImage, RgbImage};
use serde::{Deserialize, Serialize};

use crate::camera::{DepthMap, Intrinsics};
use crate::model::Symmetries;

use super::images;
use super::scene::{
    self, BicoTarget, CameraJson, GtInfo, GtInstance, GtStats, SceneBico, SceneCamera,
    SceneCameras, SceneGt, SceneGtInfo,
};
use super::{BopError, ModelsInfo};

/// The optional `dataset_info.json` of the shared test data (a loose description; every field
/// optional, unknown fields kept in `extra`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    /// Human-readable name.
    #[serde(default)]
    pub name: Option<String>,
    /// Object ids present.
    #[serde(default)]
    pub obj_ids: Option<Vec<u32>>,
    /// Symmetric objects (LM-O style).
    #[serde(default)]
    pub symmetric_obj_ids: Option<Vec<u32>>,
    /// Symmetric objects according to BOP (YCB-V style).
    #[serde(default)]
    pub symmetric_obj_ids_bop: Option<Vec<u32>>,
    /// Symmetric objects according to PoseCNN (YCB-V style).
    #[serde(default)]
    pub symmetric_obj_ids_posecnn: Option<Vec<u32>>,
    /// Per-scene notes keyed by `split/scene` (e.g. `test/000002`).
    #[serde(default)]
    pub scenes: Option<BTreeMap<String, DatasetInfoScene>>,
    /// Every other field, as JSON.
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// One scene entry of `dataset_info.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfoScene {
    /// The scene has RGB only (no depth, no masks).
    #[serde(default)]
    pub rgb_only: Option<bool>,
    /// Every other field, as JSON.
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

impl DatasetInfo {
    /// Every symmetric id listed under any of the `symmetric_obj_ids*` keys, sorted, deduplicated.
    pub fn symmetric_ids(&self) -> Vec<u32> {
        let mut v: Vec<u32> = [
            &self.symmetric_obj_ids,
            &self.symmetric_obj_ids_bop,
            &self.symmetric_obj_ids_posecnn,
        ]
        .into_iter()
        .flatten()
        .flatten()
        .copied()
        .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// True when `dataset_info.json` declares `split/scene` (e.g. `test/000002`) RGB only.
    pub fn is_rgb_only(&self, split: &str, scene_id: u32) -> bool {
        self.scenes
            .as_ref()
            .and_then(|s| s.get(&format!("{split}/{scene_id:06}")))
            .and_then(|s| s.rgb_only)
            .unwrap_or(false)
    }
}

/// An opened BOP dataset folder.
#[derive(Debug)]
pub struct Dataset {
    root: PathBuf,
    models_info: Option<ModelsInfo>,
    camera: Option<CameraJson>,
    dataset_info: Option<DatasetInfo>,
    splits: Vec<Split>,
}

/// One split folder (`test`, `train_pbr`, ...) holding 6-digit scene folders.
#[derive(Debug)]
pub struct Split {
    name: String,
    path: PathBuf,
    scenes: Vec<Scene>,
}

/// One scene folder. Its JSON files are read on first use.
#[derive(Debug)]
pub struct Scene {
    split: String,
    scene_id: u32,
    path: PathBuf,
    /// Image size from the dataset's `camera.json`, when there is one.
    camera_size: Option<(u32, u32)>,
    state: OnceLock<SceneState>,
}

#[derive(Debug)]
struct SceneState {
    cameras: SceneCameras,
    gt: SceneGt,
    gt_info: Option<SceneGtInfo>,
    bico: Option<SceneBico>,
    frame_ids: Vec<u32>,
    stats: GtStats,
}

fn is_scene_dir_name(name: &str) -> Option<u32> {
    (name.len() == 6 && name.bytes().all(|b| b.is_ascii_digit()))
        .then(|| name.parse().ok())
        .flatten()
}

fn read_dir_sorted(dir: &Path) -> Result<Vec<(String, PathBuf)>, BopError> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| BopError::io(dir, e))? {
        let e = e.map_err(|e| BopError::io(dir, e))?;
        if e.path().is_dir() {
            if let Some(n) = e.file_name().to_str() {
                out.push((n.to_string(), e.path()));
            }
        }
    }
    out.sort();
    Ok(out)
}

impl Dataset {
    /// Opens a dataset folder: reads `models/models_info.json`, `camera.json` and
    /// `dataset_info.json` when present, and lists the splits (folders other than `models*`
    /// that contain 6-digit scene folders) and their scenes. No scene file or image is read.
    ///
    /// # Examples
    ///
    /// A one-frame scene written by hand, then read back: the files hold millimetres, the
    /// reader gives metres.
    ///
    /// ```
    /// use bico_dataset::bop::Dataset;
    ///
    /// let root = tempfile::tempdir()?;
    /// let scene = root.path().join("test/000001");
    /// std::fs::create_dir_all(&scene)?;
    /// std::fs::write(
    ///     scene.join("scene_gt.json"),
    ///     r#"{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [10, -20, 700], "obj_id": 5}]}"#,
    /// )?;
    /// std::fs::write(
    ///     scene.join("scene_camera.json"),
    ///     r#"{"0": {"cam_K": [572.4, 0, 325.3, 0, 573.6, 242.0, 0, 0, 1], "depth_scale": 0.1}}"#,
    /// )?;
    ///
    /// let ds = Dataset::open(root.path())?;
    /// let scene = ds.split("test").and_then(|s| s.scene(1)).expect("scene 1 of split test");
    /// assert_eq!(scene.frame_ids()?, &[0]);
    /// let gt = &scene.gt(0)?[0];
    /// assert_eq!(gt.obj_id, 5);
    /// assert!((gt.pose.t.z - 0.7).abs() < 1e-12);
    /// assert_eq!(scene.scene_camera(0)?.depth_scale, 0.1);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn open(root: &Path) -> Result<Dataset, BopError> {
        if !root.is_dir() {
            return Err(BopError::io(
                root,
                std::io::Error::new(std::io::ErrorKind::NotFound, "dataset folder not found"),
            ));
        }
        let mi = root.join("models/models_info.json");
        let models_info = if mi.is_file() {
            Some(super::read_models_info(&mi)?)
        } else {
            None
        };
        let cj = root.join("camera.json");
        let camera = if cj.is_file() {
            Some(scene::read_camera_json(&cj)?)
        } else {
            None
        };
        let di = root.join("dataset_info.json");
        let dataset_info = if di.is_file() {
            Some(super::json::read_json::<DatasetInfo>(&di)?)
        } else {
            None
        };
        let camera_size = camera.map(|c| (c.width, c.height));
        let mut splits = Vec::new();
        for (name, path) in read_dir_sorted(root)? {
            if name.starts_with("models") || name.starts_with('.') {
                continue;
            }
            let scenes: Vec<Scene> = read_dir_sorted(&path)?
                .into_iter()
                .filter_map(|(n, p)| {
                    is_scene_dir_name(&n).map(|id| Scene {
                        split: name.clone(),
                        scene_id: id,
                        path: p,
                        camera_size,
                        state: OnceLock::new(),
                    })
                })
                .collect();
            if !scenes.is_empty() {
                splits.push(Split { name, path, scenes });
            }
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            models_info,
            camera,
            dataset_info,
            splits,
        })
    }

    /// The dataset folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The splits, sorted by name.
    pub fn splits(&self) -> &[Split] {
        &self.splits
    }

    /// The split called `name`.
    pub fn split(&self, name: &str) -> Option<&Split> {
        self.splits.iter().find(|s| s.name == name)
    }

    /// `models/models_info.json` (mm), when the dataset has a models folder.
    pub fn models_info(&self) -> Option<&ModelsInfo> {
        self.models_info.as_ref()
    }

    /// The path of `models/models_info.json` (whether or not it exists).
    pub fn models_info_path(&self) -> PathBuf {
        self.root.join("models/models_info.json")
    }

    /// The dataset-level `camera.json`, when present.
    pub fn camera(&self) -> Option<&CameraJson> {
        self.camera.as_ref()
    }

    /// The optional `dataset_info.json`.
    pub fn dataset_info(&self) -> Option<&DatasetInfo> {
        self.dataset_info.as_ref()
    }

    /// The path of the mesh of `obj_id`: `models/obj_{obj_id:06}.ply` (not checked to exist).
    pub fn model_path(&self, obj_id: u32) -> PathBuf {
        self.root.join(format!("models/obj_{obj_id:06}.ply"))
    }

    /// The symmetries (metres) of `obj_id` from `models_info.json`. Errors when the dataset has
    /// no models_info or the object is not in it.
    pub fn info_symmetries(&self, obj_id: u32) -> Result<Symmetries, BopError> {
        let path = self.models_info_path();
        let info = self
            .models_info
            .as_ref()
            .ok_or_else(|| {
                BopError::io(
                    &path,
                    std::io::Error::new(std::io::ErrorKind::NotFound, "no models_info.json"),
                )
            })?
            .get(&obj_id)
            .ok_or_else(|| BopError::Field {
                file: path.clone(),
                field: obj_id.to_string(),
                problem: "unknown obj_id".into(),
            })?;
        info.symmetries(&path, obj_id)
    }

    /// Every scene of every split.
    pub fn scenes(&self) -> impl Iterator<Item = &Scene> {
        self.splits.iter().flat_map(|s| s.scenes.iter())
    }
}

impl Split {
    /// The split name (`test`, `train_pbr`, ...).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The split folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The scenes, sorted by id.
    pub fn scenes(&self) -> &[Scene] {
        &self.scenes
    }

    /// The scene with id `scene_id`.
    pub fn scene(&self, scene_id: u32) -> Option<&Scene> {
        self.scenes.iter().find(|s| s.scene_id == scene_id)
    }
}

impl SceneState {
    fn load(dir: &Path) -> Result<SceneState, BopError> {
        let cam_p = dir.join("scene_camera.json");
        let gt_p = dir.join("scene_gt.json");
        if !cam_p.is_file() && !gt_p.is_file() {
            return Err(BopError::io(
                &gt_p,
                std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "neither scene_gt.json nor scene_camera.json exists",
                ),
            ));
        }
        let cameras = if cam_p.is_file() {
            scene::read_scene_camera(&cam_p)?
        } else {
            SceneCameras::new()
        };
        let (gt, stats) = if gt_p.is_file() {
            scene::read_scene_gt_with_stats(&gt_p)?
        } else {
            (SceneGt::new(), GtStats::default())
        };
        let info_p = dir.join("scene_gt_info.json");
        let gt_info = if info_p.is_file() {
            Some(scene::read_scene_gt_info(&info_p)?)
        } else {
            None
        };
        let bico_p = dir.join("scene_gt_bico.json");
        let bico = if bico_p.is_file() {
            Some(scene::read_scene_gt_bico(&bico_p)?)
        } else {
            None
        };
        let mut frame_ids: Vec<u32> = gt.keys().chain(cameras.keys()).copied().collect();
        frame_ids.sort_unstable();
        frame_ids.dedup();
        Ok(SceneState {
            cameras,
            gt,
            gt_info,
            bico,
            frame_ids,
            stats,
        })
    }
}

fn find_image(dir: &Path, folders: &[&str], stem: &str) -> Option<PathBuf> {
    for f in folders {
        for ext in ["png", "jpg", "jpeg"] {
            let p = dir.join(f).join(format!("{stem}.{ext}"));
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

impl Scene {
    /// The scene id.
    pub fn id(&self) -> u32 {
        self.scene_id
    }

    /// The name of the split it belongs to.
    pub fn split_name(&self) -> &str {
        &self.split
    }

    /// The scene folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn state(&self) -> Result<&SceneState, BopError> {
        if let Some(s) = self.state.get() {
            return Ok(s);
        }
        let s = SceneState::load(&self.path)?;
        // If another thread won the race, its (identical) state is kept and ours dropped.
        Ok(self.state.get_or_init(|| s))
    }

    fn no_frame(&self, im_id: u32) -> BopError {
        BopError::Field {
            file: self.path.join("scene_gt.json"),
            field: im_id.to_string(),
            problem: "no such frame in scene_gt.json or scene_camera.json".into(),
        }
    }

    fn check_frame(&self, im_id: u32) -> Result<&SceneState, BopError> {
        let s = self.state()?;
        if s.frame_ids.binary_search(&im_id).is_err() {
            return Err(self.no_frame(im_id));
        }
        Ok(s)
    }

    /// The im_ids of the scene (keys of `scene_gt.json` and `scene_camera.json`), sorted.
    /// Reads the scene's JSON files on first call.
    pub fn frame_ids(&self) -> Result<&[u32], BopError> {
        Ok(&self.state()?.frame_ids)
    }

    /// The `scene_camera.json` entry of `im_id`.
    pub fn scene_camera(&self, im_id: u32) -> Result<&SceneCamera, BopError> {
        let s = self.check_frame(im_id)?;
        s.cameras.get(&im_id).ok_or_else(|| BopError::Field {
            file: self.path.join("scene_camera.json"),
            field: im_id.to_string(),
            problem: "frame missing from scene_camera.json".into(),
        })
    }

    /// The image size of `im_id`: from `camera.json` when the dataset has one, else from the
    /// header of the RGB (or depth) image.
    pub fn image_size(&self, im_id: u32) -> Result<(u32, u32), BopError> {
        if let Some(s) = self.camera_size {
            return Ok(s);
        }
        let p = self
            .rgb_path(im_id)
            .or_else(|| self.depth_path(im_id))
            .ok_or_else(|| BopError::Image {
                file: self.path.join(format!("rgb/{im_id:06}.png")),
                problem: "no rgb or depth image to take the image size from".into(),
            })?;
        images::image_header(&p).map(|(wh, _)| wh)
    }

    /// The intrinsics of `im_id` (cam_K from `scene_camera.json`, size from [`Scene::image_size`]).
    pub fn camera(&self, im_id: u32) -> Result<Intrinsics, BopError> {
        let c = *self.scene_camera(im_id)?;
        let (w, h) = self.image_size(im_id)?;
        c.intrinsics(w, h).map_err(|e| BopError::Field {
            file: self.path.join("scene_camera.json"),
            field: format!("{im_id}.cam_K"),
            problem: e.to_string(),
        })
    }

    /// The ground-truth instances of `im_id` (index = gt_id), poses in metres. A frame listed only
    /// in `scene_camera.json` has none.
    pub fn gt(&self, im_id: u32) -> Result<&[GtInstance], BopError> {
        let s = self.check_frame(im_id)?;
        Ok(s.gt.get(&im_id).map_or(&[][..], |v| v.as_slice()))
    }

    /// The `scene_gt_info.json` entries of `im_id`, or `None` when the scene has no such file
    /// (or the frame is not in it).
    pub fn gt_info(&self, im_id: u32) -> Result<Option<&[GtInfo]>, BopError> {
        let s = self.check_frame(im_id)?;
        Ok(s.gt_info
            .as_ref()
            .and_then(|m| m.get(&im_id))
            .map(|v| v.as_slice()))
    }

    /// The `scene_gt_bico.json` entry of `im_id`, when present.
    pub fn bico(&self, im_id: u32) -> Result<Option<&BicoTarget>, BopError> {
        let s = self.check_frame(im_id)?;
        Ok(s.bico.as_ref().and_then(|m| m.get(&im_id)))
    }

    /// Rotation statistics of `scene_gt.json` (non-orthonormal count and worst case).
    pub fn gt_stats(&self) -> Result<&GtStats, BopError> {
        Ok(&self.state()?.stats)
    }

    /// True when the scene has `scene_gt_info.json`.
    pub fn has_gt_info(&self) -> Result<bool, BopError> {
        Ok(self.state()?.gt_info.is_some())
    }

    /// The RGB image file of `im_id` (`rgb/` then `gray/`; `.png` then `.jpg`), if it exists.
    pub fn rgb_path(&self, im_id: u32) -> Option<PathBuf> {
        find_image(&self.path, &["rgb", "gray"], &format!("{im_id:06}"))
    }

    /// The depth file of `im_id`, if it exists.
    pub fn depth_path(&self, im_id: u32) -> Option<PathBuf> {
        find_image(&self.path, &["depth"], &format!("{im_id:06}"))
    }

    /// The full-silhouette mask file of instance `gt_id` of `im_id`, if it exists.
    pub fn mask_path(&self, im_id: u32, gt_id: u32) -> Option<PathBuf> {
        find_image(&self.path, &["mask"], &format!("{im_id:06}_{gt_id:06}"))
    }

    /// The visible mask file of instance `gt_id` of `im_id`, if it exists.
    pub fn mask_visib_path(&self, im_id: u32, gt_id: u32) -> Option<PathBuf> {
        find_image(
            &self.path,
            &["mask_visib"],
            &format!("{im_id:06}_{gt_id:06}"),
        )
    }

    /// Reads the RGB image of `im_id` (checked against `camera.json`'s size when present).
    pub fn rgb(&self, im_id: u32) -> Result<RgbImage, BopError> {
        let p = self.rgb_path(im_id).ok_or_else(|| {
            BopError::io(
                &self.path.join(format!("rgb/{im_id:06}.png")),
                std::io::Error::new(std::io::ErrorKind::NotFound, "no .png or .jpg RGB image"),
            )
        })?;
        images::read_rgb(&p, self.camera_size)
    }

    /// Reads the depth of `im_id` in metres, using the frame's `depth_scale`. `Ok(None)` when the
    /// scene has no depth image for this frame (e.g. LM-O, RGB only).
    pub fn depth(&self, im_id: u32) -> Result<Option<DepthMap>, BopError> {
        let scale = self.scene_camera(im_id)?.depth_scale;
        match self.depth_path(im_id) {
            None => Ok(None),
            Some(p) => images::read_depth(&p, scale, self.camera_size).map(Some),
        }
    }

    /// Reads the full-silhouette mask (0/255) of instance `gt_id`; `Ok(None)` when absent.
    pub fn mask(&self, im_id: u32, gt_id: u32) -> Result<Option<GrayImage>, BopError> {
        self.mask_path(im_id, gt_id)
            .map(|p| images::read_mask(&p, self.camera_size))
            .transpose()
    }

    /// Reads the visible mask (0/255) of instance `gt_id`; `Ok(None)` when absent.
    pub fn mask_visib(&self, im_id: u32, gt_id: u32) -> Result<Option<GrayImage>, BopError> {
        self.mask_visib_path(im_id, gt_id)
            .map(|p| images::read_mask(&p, self.camera_size))
            .transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn real_lm_opens() {
        let Some(root) = crate::real_data_dir() else {
            return;
        };
        let ds = Dataset::open(&root.join("lm")).unwrap();
        assert_eq!(ds.splits().len(), 1);
        let sc = ds.split("test").unwrap().scene(6).unwrap();
        assert_eq!(sc.frame_ids().unwrap(), &[0]);
        let gt = sc.gt(0).unwrap();
        assert_eq!(gt.len(), 1);
        assert_eq!(gt[0].obj_id, 6);
        assert!((gt[0].pose.t.z - 1.050777778).abs() < 1e-12);
        let k = sc.camera(0).unwrap();
        assert_eq!((k.width, k.height, k.fx), (640, 480, 572.4114));
        let info = sc.gt_info(0).unwrap().unwrap();
        assert_eq!(info[0].px_count_visib, 2243);
        let depth = sc.depth(0).unwrap().unwrap();
        assert_eq!((depth.width, depth.height), (640, 480));
        let m = sc.mask_visib(0, 0).unwrap().unwrap();
        let on = m.as_raw().iter().filter(|&&v| v == 255).count();
        assert_eq!(on, 2243);
        // Depth near the cat centre is about 1.05 m.
        let (u, v) = (331 + 32, 131 + 31);
        let z = depth.get(u, v);
        assert!((0.9..1.2).contains(&z), "depth {z}");
        assert!(ds.model_path(6).is_file());
        assert!(ds.info_symmetries(6).unwrap().is_empty());
        assert!(ds.info_symmetries(99).is_err());
        assert!(sc.gt(5).unwrap_err().to_string().contains("scene_gt.json"));
    }

    #[test]
    fn real_lmo_opens_rgb_only_with_warning_path() {
        let Some(root) = crate::real_data_dir() else {
            return;
        };
        let ds = Dataset::open(&root.join("lmo")).unwrap();
        let sc = ds.split("test").unwrap().scene(2).unwrap();
        assert_eq!(sc.frame_ids().unwrap(), &[3, 224, 494, 691, 867, 1144]);
        assert_eq!(sc.gt(3).unwrap().len(), 8);
        assert_eq!(sc.gt(691).unwrap().len(), 6);
        assert_eq!(sc.gt(867).unwrap().len(), 7);
        let stats = sc.gt_stats().unwrap();
        assert!(stats.non_orthonormal > 0, "{stats:?}");
        let (field, err, det) = stats.worst.clone().unwrap();
        assert!(field.starts_with("867["), "{field}");
        assert!(
            (err - 9.5e-3).abs() < 5e-4 && (det - 1.0137).abs() < 1e-3,
            "{err} {det}"
        );
        assert!(sc.depth(3).unwrap().is_none());
        assert!(sc.mask(3, 0).unwrap().is_none());
        assert!(sc.gt_info(3).unwrap().is_none());
        // No camera.json: the size comes from the image header.
        let k = sc.camera(3).unwrap();
        assert_eq!((k.width, k.height), (640, 480));
        let rgb = sc.rgb(3).unwrap();
        assert_eq!(rgb.dimensions(), (640, 480));
        let info = ds.dataset_info().unwrap();
        assert_eq!(info.symmetric_ids(), vec![10, 11]);
        assert!(info.is_rgb_only("test", 2));
        assert_eq!(ds.models_info().unwrap().len(), 8);
    }

    #[test]
    fn real_ycbv_opens() {
        let Some(root) = crate::real_data_dir() else {
            return;
        };
        let ds = Dataset::open(&root.join("ycbv")).unwrap();
        let split = ds.split("test").unwrap();
        assert_eq!(split.scenes().len(), 6);
        let mut frames = 0;
        for sc in split.scenes() {
            frames += sc.frame_ids().unwrap().len();
            for &im in sc.frame_ids().unwrap() {
                let n = sc.gt(im).unwrap().len();
                assert_eq!(sc.gt_info(im).unwrap().unwrap().len(), n);
                assert_eq!(sc.scene_camera(im).unwrap().depth_scale, 0.1);
            }
        }
        assert_eq!(frames, 11);
        let sc = split.scene(0).unwrap();
        let d = sc.depth(1).unwrap().unwrap();
        let valid: Vec<f32> = d.data.iter().copied().filter(|&z| z > 0.0).collect();
        assert!(!valid.is_empty());
        // YCB-V depth: metres within a tabletop range.
        let mean = valid.iter().map(|&z| z as f64).sum::<f64>() / valid.len() as f64;
        assert!((0.3..3.0).contains(&mean), "mean depth {mean}");
        assert_eq!(
            sc.gt(1)
                .unwrap()
                .iter()
                .map(|g| g.obj_id)
                .collect::<Vec<_>>(),
            vec![8, 14, 21]
        );
        let sym = ds.dataset_info().unwrap().symmetric_ids();
        assert!(sym.contains(&13) && sym.contains(&1));
    }

    #[test]
    fn open_missing_folder_names_it() {
        let d = tempfile::tempdir().unwrap();
        let e = Dataset::open(&d.path().join("nope"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope"), "{e}");
    }
}
