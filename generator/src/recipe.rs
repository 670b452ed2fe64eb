//! Generation recipes: the TOML file that says what a dataset contains (objects, camera, frame
//! count, seed, image formats, scene composition, sensor noise, sweeps), parsed into serde types
//! and validated before anything is rendered.
//!
//! Units: lengths in metres, angles in degrees in the TOML (as in [`crate::compose`]), `cam_K` in
//! pixels, `depth_scale` in millimetres per PNG unit (BOP). Every table denies unknown keys; every
//! error names the file and the key. Checks that need the loaded meshes (camera closer than an
//! object's bounding radius, object larger than the view) are in [`Recipe::check_objects`].
//!
//! This module never renders, never writes files and never draws random numbers.

use std::path::{Path, PathBuf};

use bico_dataset::{Intrinsics, Mesh};
use serde::{Deserialize, Serialize};

use crate::compose::ComposeConfig;
use crate::sensor::{DepthNoiseModel, NoiseChain, RgbNoiseChain, RgbNoiseModel};

/// BOP's chunk size: at most this many frames per scene folder.
pub const MAX_FRAMES_PER_SCENE: u32 = 1000;

/// Errors of reading or checking a recipe. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecipeError {
    /// The file could not be read.
    #[error("{}: {source}", file.display())]
    Io {
        /// The recipe file.
        file: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The TOML is malformed, has an unknown key or a value of the wrong type (the message
    /// shows the line and the key).
    #[error("{}: {message}", file.display())]
    Toml {
        /// The recipe file.
        file: PathBuf,
        /// The parser's message, with line, column and key.
        message: String,
    },
    /// A value is impossible.
    #[error("{}: `{key}`: {problem}", file.display())]
    Field {
        /// The recipe file.
        file: PathBuf,
        /// Dotted key path, e.g. `compose.camera.distance_m` or `objects[2].scale`.
        key: String,
        /// What is wrong.
        problem: String,
    },
}

/// A whole recipe (the TOML file's top level).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    /// Short name, written into `dataset_info.json`.
    #[serde(default = "default_name")]
    pub name: String,
    /// Number of frames (per noise level).
    pub frames: u32,
    /// Seed of everything random in the run.
    #[serde(default)]
    pub seed: u64,
    /// Split folder name (BOP synthetic data uses `train_pbr`).
    #[serde(default = "default_split")]
    pub split: String,
    /// Frames per scene folder, 1..=1000 (BOP chunks of 1000).
    #[serde(default = "default_frames_per_scene")]
    pub frames_per_scene: u32,
    /// The objects that are annotated in `scene_gt` (at least one).
    pub objects: Vec<ObjectSpec>,
    /// Camera intrinsics and image size.
    #[serde(default)]
    pub camera: CameraSpec,
    /// Image formats.
    #[serde(default)]
    pub images: ImageSpec,
    /// Scene composition, passed to [`crate::compose::Composer`] as is.
    #[serde(default)]
    pub compose: ComposeConfig,
    /// Sensor noise.
    #[serde(default)]
    pub sensor: SensorSpec,
    /// Visibility rule of `scene_gt_info` / `mask_visib`.
    #[serde(default)]
    pub visibility: VisibilitySpec,
}

fn default_name() -> String {
    "bico".into()
}
fn default_split() -> String {
    "train_pbr".into()
}
fn default_frames_per_scene() -> u32 {
    MAX_FRAMES_PER_SCENE
}

/// One annotated object: a built-in name or a mesh file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// A built-in object name ([`crate::library::builtin_names`]), or a mesh path (`.ply`,
    /// `.obj`, `.gltf`, `.glb`, `.stl`; relative paths are relative to the recipe's folder).
    pub object: String,
    /// BOP obj_id; default: position in the list + 1.
    #[serde(default)]
    pub obj_id: Option<u32>,
    /// Metres per file unit for a mesh file (`0.001` for BOP models in mm), or a uniform size
    /// factor for a built-in object. Default 1.
    #[serde(default = "one")]
    pub scale: f64,
    /// Symmetries (metres), replacing the built-in ones when given.
    #[serde(default)]
    pub symmetries: Option<SymmetrySpec>,
}

fn one() -> f64 {
    1.0
}

/// Symmetries as written in a recipe: metres, model frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SymmetrySpec {
    /// Discrete symmetries, each a row-major 4×4 matrix (translation in metres).
    #[serde(default)]
    pub discrete: Vec<[f64; 16]>,
    /// Continuous symmetries.
    #[serde(default)]
    pub continuous: Vec<ContinuousSpec>,
}

/// A continuous symmetry: any rotation about `axis` through `offset_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContinuousSpec {
    /// Axis in the model frame (normalised on use).
    pub axis: [f64; 3],
    /// A point on the axis, metres.
    #[serde(default)]
    pub offset_m: [f64; 3],
}

/// Camera intrinsics (pixels) and image size. Default: a Kinect-like 640×480 camera (the LineMOD
/// K).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Row-major 3×3 `[fx, 0, cx, 0, fy, cy, 0, 0, 1]`, pixels.
    #[serde(rename = "cam_K")]
    pub cam_k: [f64; 9],
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self {
            cam_k: [
                572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0,
            ],
            width: 640,
            height: 480,
        }
    }
}

/// How the RGB image is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RgbFileFormat {
    /// Lossless PNG.
    #[default]
    Png,
    /// JPEG with [`ImageSpec::jpeg_quality`].
    Jpg,
}

/// Image formats.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImageSpec {
    /// `png` or `jpg`.
    pub rgb: RgbFileFormat,
    /// JPEG quality 1..=100 (BlenderProc uses 95).
    pub jpeg_quality: u8,
    /// Depth PNG scale, mm per unit (0.1: 0.1 mm steps up to 6.5535 m).
    pub depth_scale: f64,
    /// Also write float32 EXR depth in metres: `depth_clean_exr/` and `depth_noisy_exr/`.
    pub exr_depth: bool,
}

impl Default for ImageSpec {
    fn default() -> Self {
        Self {
            rgb: RgbFileFormat::Png,
            jpeg_quality: 95,
            depth_scale: 0.1,
            exr_depth: false,
        }
    }
}

/// Which noise chain a sweep's levels apply to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SweepTarget {
    /// Depth models only (the RGB chain keeps its own levels).
    #[default]
    Depth,
    /// RGB models only.
    Rgb,
    /// Both chains.
    Both,
}

/// Sensor noise: depth and RGB chains, and an optional sweep over their `level` knob.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    /// Depth models applied in order (`[[sensor.depth]] model = "kinect_v1"`).
    pub depth: Vec<DepthNoiseModel>,
    /// RGB models applied in order.
    pub rgb: Vec<RgbNoiseModel>,
    /// When non-empty, every frame is written once per level into split `<split>_noise<k>`,
    /// with every model's `level` set to `noise_levels[k]`, and `sweep.json` lists them.
    pub noise_levels: Vec<f64>,
    /// Which chain the sweep levels set.
    pub sweep: SweepTarget,
}

/// The visibility rule of `scene_gt_info.json` and `mask_visib/` (both always agree).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum VisibilityRule {
    /// The instance-id buffer: exact, non-overlapping visible masks (what the composer's
    /// occlusion targeting measures; the default).
    #[default]
    Exact,
    /// BOP's `calc_gt_info` δ-test ("bop19") on the clean depth: bit-compatible with the
    /// toolkit (a surface within δ behind an occluder counts as visible; masks may overlap).
    Bop,
}

/// Visibility settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisibilitySpec {
    /// `exact` (default) or `bop`.
    pub rule: VisibilityRule,
    /// δ of the BOP test, metres (15 mm default).
    pub delta_m: f64,
}

impl Default for VisibilitySpec {
    fn default() -> Self {
        Self {
            rule: VisibilityRule::Exact,
            delta_m: 0.015,
        }
    }
}

/// One output split of a run: its folder name and the noise level (None: the chains as given).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitLevel {
    /// Split folder name.
    pub split: String,
    /// The sweep level, or `None` without a sweep.
    pub level: Option<f64>,
}

impl Recipe {
    /// Reads and validates a recipe file (mesh paths are resolved against its folder).
    pub fn load(path: &Path) -> Result<Recipe, RecipeError> {
        let text = std::fs::read_to_string(path).map_err(|e| RecipeError::Io {
            file: path.to_path_buf(),
            source: e,
        })?;
        let mut r = Self::from_toml_str(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        for o in &mut r.objects {
            if crate::library::builtin(&o.object).is_none() && Path::new(&o.object).is_relative() {
                o.object = base.join(&o.object).to_string_lossy().into_owned();
            }
        }
        Ok(r)
    }

    /// Parses and validates recipe text; `file` names the source in errors. Mesh paths are
    /// kept as written.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Recipe, RecipeError> {
        let toml_err = |e: toml::de::Error| RecipeError::Toml {
            file: file.to_path_buf(),
            message: e.to_string(),
        };
        let raw: toml::Table = toml::from_str(text).map_err(toml_err)?;
        // Before the typed parse, so an unknown model key is named with its table's path.
        check_sensor_keys(&raw, file)?;
        let r: Recipe = toml::from_str(text).map_err(toml_err)?;
        r.validate(file)?;
        Ok(r)
    }

    fn field(file: &Path, key: impl Into<String>, problem: impl Into<String>) -> RecipeError {
        RecipeError::Field {
            file: file.to_path_buf(),
            key: key.into(),
            problem: problem.into(),
        }
    }

    /// Checks every value that can be checked without loading meshes; `file` names the source.
    pub fn validate(&self, file: &Path) -> Result<(), RecipeError> {
        let f = |k: &str, p: String| Self::field(file, k, p);
        if self.frames == 0 {
            return Err(f("frames", "must be at least 1".into()));
        }
        if !(1..=MAX_FRAMES_PER_SCENE).contains(&self.frames_per_scene) {
            return Err(f(
                "frames_per_scene",
                format!(
                    "must be 1..={MAX_FRAMES_PER_SCENE}, got {}",
                    self.frames_per_scene
                ),
            ));
        }
        let s = &self.split;
        if s.is_empty()
            || s.starts_with("models")
            || s.starts_with('.')
            || !s
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return Err(f(
                "split",
                format!("{s:?} is not a split folder name (letters, digits, _ and -, not models*)"),
            ));
        }
        if self.objects.is_empty() {
            return Err(f("objects", "at least one object is needed".into()));
        }
        let mut ids = std::collections::BTreeSet::new();
        for (i, o) in self.objects.iter().enumerate() {
            let id = self.obj_id(i);
            if id == 0 {
                return Err(f(&format!("objects[{i}].obj_id"), "must be ≥ 1".into()));
            }
            if !ids.insert(id) {
                return Err(f(
                    &format!("objects[{i}].obj_id"),
                    format!("obj_id {id} is used twice"),
                ));
            }
            if !(o.scale.is_finite() && o.scale > 0.0) {
                return Err(f(
                    &format!("objects[{i}].scale"),
                    format!("must be finite and > 0, got {}", o.scale),
                ));
            }
            if o.object.is_empty() {
                return Err(f(&format!("objects[{i}].object"), "is empty".into()));
            }
            if let Some(sym) = &o.symmetries {
                for (j, c) in sym.continuous.iter().enumerate() {
                    let a = glam::DVec3::from_array(c.axis);
                    if !(a.is_finite()
                        && a.length() > 1e-9
                        && c.offset_m.iter().all(|v| v.is_finite()))
                    {
                        return Err(f(
                            &format!("objects[{i}].symmetries.continuous[{j}]"),
                            "axis must be finite and non-zero, offset_m finite".into(),
                        ));
                    }
                }
                for (j, m) in sym.discrete.iter().enumerate() {
                    if bico_dataset::Pose::from_row_major_4x4(m).is_err() {
                        return Err(f(
                            &format!("objects[{i}].symmetries.discrete[{j}]"),
                            "is not a rigid 4×4 transform".into(),
                        ));
                    }
                }
            }
        }
        self.intrinsics().map_err(|e| f("camera", format!("{e}")))?;
        let c = &self.camera;
        if c.width > 8192 || c.height > 8192 {
            return Err(f(
                "camera.width",
                format!("{}×{} exceeds 8192×8192", c.width, c.height),
            ));
        }
        let im = &self.images;
        if !(1..=100).contains(&im.jpeg_quality) {
            return Err(f(
                "images.jpeg_quality",
                format!("must be 1..=100, got {}", im.jpeg_quality),
            ));
        }
        if !(im.depth_scale.is_finite() && im.depth_scale > 0.0) {
            return Err(f(
                "images.depth_scale",
                format!("must be finite and > 0, got {}", im.depth_scale),
            ));
        }
        for (k, m) in self.sensor.depth.iter().enumerate() {
            m.validate()
                .map_err(|e| f(&format!("sensor.depth[{k}].{}", e.field), e.problem))?;
        }
        for (k, m) in self.sensor.rgb.iter().enumerate() {
            m.validate()
                .map_err(|e| f(&format!("sensor.rgb[{k}].{}", e.field), e.problem))?;
        }
        for (k, l) in self.sensor.noise_levels.iter().enumerate() {
            if !(l.is_finite() && *l >= 0.0) {
                return Err(f(
                    &format!("sensor.noise_levels[{k}]"),
                    format!("must be finite and ≥ 0, got {l}"),
                ));
            }
        }
        let v = &self.visibility;
        if !(v.delta_m.is_finite() && v.delta_m >= 0.0) {
            return Err(f(
                "visibility.delta_m",
                format!("must be finite and ≥ 0, got {}", v.delta_m),
            ));
        }
        self.compose.validate().map_err(|e| RecipeError::Field {
            file: file.to_path_buf(),
            key: "compose".into(),
            problem: e.to_string(),
        })?;
        let cam = &self.compose.camera;
        if !(cam.distance_m[0].is_finite() && cam.distance_m[0] > 0.0) {
            return Err(f(
                "compose.camera.distance_m",
                format!("minimum must be > 0, got {}", cam.distance_m[0]),
            ));
        }
        Ok(())
    }

    /// Checks the recipe against the loaded object meshes (metres): the nearest camera
    /// distance must exceed every object's bounding radius (else the camera could sit inside
    /// it), and every object must fit in the view at the farthest camera distance.
    pub fn check_objects(&self, file: &Path, meshes: &[Mesh]) -> Result<(), RecipeError> {
        let k = self
            .intrinsics()
            .map_err(|e| Self::field(file, "camera", e.to_string()))?;
        let [d_min, d_max] = self.compose.camera.distance_m;
        for (i, m) in meshes.iter().enumerate() {
            let (lo, hi) = m.aabb();
            let centre = (lo + hi) * 0.5;
            let radius = m
                .positions
                .iter()
                .map(|p| p.distance(centre))
                .fold(0.0f32, f32::max) as f64;
            if d_min <= radius {
                return Err(Self::field(
                    file,
                    "compose.camera.distance_m",
                    format!(
                        "minimum {d_min} m is not beyond the bounding radius {radius:.3} m of objects[{i}] ({}): the camera could be inside it",
                        self.objects[i].object
                    ),
                ));
            }
            // Visible extent at the farthest distance, the smaller image side.
            let view = (d_max * k.width as f64 / k.fx).min(d_max * k.height as f64 / k.fy);
            if 2.0 * radius > view {
                return Err(Self::field(
                    file,
                    format!("objects[{i}]"),
                    format!(
                        "{} is {:.3} m across but the view is only {view:.3} m wide at the farthest camera distance {d_max} m",
                        self.objects[i].object,
                        2.0 * radius
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The BOP obj_id of object `i`.
    pub fn obj_id(&self, i: usize) -> u32 {
        self.objects[i].obj_id.unwrap_or(i as u32 + 1)
    }

    /// The camera as [`Intrinsics`].
    pub fn intrinsics(&self) -> Result<Intrinsics, bico_dataset::camera::CameraError> {
        Intrinsics::from_cam_k(&self.camera.cam_k, self.camera.width, self.camera.height)
    }

    /// The output splits: one per sweep level, or the base split alone.
    pub fn splits(&self) -> Vec<SplitLevel> {
        if self.sensor.noise_levels.is_empty() {
            return vec![SplitLevel {
                split: self.split.clone(),
                level: None,
            }];
        }
        self.sensor
            .noise_levels
            .iter()
            .enumerate()
            .map(|(k, &l)| SplitLevel {
                split: format!("{}_noise{k}", self.split),
                level: Some(l),
            })
            .collect()
    }

    /// The depth and RGB chains of a split level.
    pub fn chains(&self, level: Option<f64>) -> (NoiseChain, RgbNoiseChain) {
        let depth = NoiseChain::new(self.sensor.depth.clone());
        let rgb = RgbNoiseChain::new(self.sensor.rgb.clone());
        match level {
            None => (depth, rgb),
            Some(l) => {
                let l = l as f32;
                match self.sensor.sweep {
                    SweepTarget::Depth => (depth.with_level(l), rgb),
                    SweepTarget::Rgb => (depth, rgb.with_level(l)),
                    SweepTarget::Both => (depth.with_level(l), rgb.with_level(l)),
                }
            }
        }
    }

    /// The occlusion bin (visible-fraction range `[lo, hi)`) of global frame `k`: bin
    /// `k mod n` of `compose.occlusion.bins`, so every bin gets the same count (±1).
    pub fn occlusion_bin(&self, k: u64) -> Option<[f64; 2]> {
        let occ = self.compose.occlusion.as_ref()?;
        if occ.bins.is_empty() {
            return None;
        }
        Some(occ.bins[(k % occ.bins.len() as u64) as usize])
    }

    /// Number of scene folders of the run: `ceil(frames / frames_per_scene)`.
    pub fn scene_count(&self) -> u32 {
        self.frames.div_ceil(self.frames_per_scene)
    }
}

/// The sensor model structs deny unknown keys too, but serde's message lacks the table's path;
/// this finds them first by comparing each table with
/// the model serialised back.
fn check_sensor_keys(raw: &toml::Table, file: &Path) -> Result<(), RecipeError> {
    let Some(sensor) = raw.get("sensor").and_then(|v| v.as_table()) else {
        return Ok(());
    };
    // Whether `key` alone (beside `model`) is refused as an unknown field.
    fn unknown(chain: &str, t: &toml::Table, key: &str) -> bool {
        let mut one = toml::Table::new();
        for k in ["model", key] {
            if let Some(v) = t.get(k) {
                one.insert(k.into(), v.clone());
            }
        }
        let e = if chain == "depth" {
            one.try_into::<DepthNoiseModel>().err()
        } else {
            one.try_into::<RgbNoiseModel>().err()
        };
        e.is_some_and(|e| e.to_string().contains("unknown field"))
    }
    for chain in ["depth", "rgb"] {
        let Some(list) = sensor.get(chain).and_then(|v| v.as_array()) else {
            continue;
        };
        for (i, item) in list.iter().enumerate() {
            let Some(t) = item.as_table() else { continue };
            if let Some(k) = t
                .keys()
                .find(|k| k.as_str() != "model" && unknown(chain, t, k))
            {
                // The model's keys, for the message: its defaults serialised back.
                let mut m = toml::Table::new();
                if let Some(v) = t.get("model") {
                    m.insert("model".into(), v.clone());
                }
                let known: Vec<String> = if chain == "depth" {
                    m.try_into::<DepthNoiseModel>()
                        .ok()
                        .and_then(|m| toml::Table::try_from(m).ok())
                } else {
                    m.try_into::<RgbNoiseModel>()
                        .ok()
                        .and_then(|m| toml::Table::try_from(m).ok())
                }
                .map(|b| b.keys().cloned().collect())
                .unwrap_or_default();
                return Err(Recipe::field(
                    file,
                    format!("sensor.{chain}[{i}].{k}"),
                    format!(
                        "unknown key for model {:?} (known: {})",
                        t.get("model").and_then(|m| m.as_str()).unwrap_or("?"),
                        known.join(", ")
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"
frames = 4
seed = 3
[[objects]]
object = "can"
"#;

    fn parse(text: &str) -> Result<Recipe, RecipeError> {
        Recipe::from_toml_str(text, Path::new("r.toml"))
    }

    #[test]
    fn minimal_recipe_takes_defaults() {
        let r = parse(MIN).unwrap();
        assert_eq!(r.frames, 4);
        assert_eq!(r.split, "train_pbr");
        assert_eq!(r.frames_per_scene, 1000);
        assert_eq!((r.camera.width, r.camera.height), (640, 480));
        assert_eq!(r.images.depth_scale, 0.1);
        assert_eq!(r.obj_id(0), 1);
        assert_eq!(r.splits().len(), 1);
        assert_eq!(r.compose, ComposeConfig::default());
    }

    #[test]
    fn unknown_keys_are_refused_with_their_name() {
        let e = parse(&format!("{MIN}\nframs = 3\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("r.toml") && e.contains("frams"), "{e}");
        let e = parse(&format!("{MIN}\n[images]\ndepth_scal = 1.0\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("depth_scal"), "{e}");
        let e = parse(&format!(
            "{MIN}\n[[sensor.depth]]\nmodel = \"gaussian\"\nsigma = 0.002\n"
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("sensor.depth[0].sigma"), "{e}");
        let ok = parse(&format!(
            "{MIN}\n[[sensor.depth]]\nmodel = \"gaussian\"\nsigma_m = 0.002\n"
        ));
        assert!(ok.is_ok(), "{ok:?}");
    }

    #[test]
    fn impossible_values_name_the_key() {
        for (text, key) in [
            (MIN.replace("frames = 4", "frames = 0"), "`frames`"),
            (
                format!("{MIN}frames_per_scene = 1001\n"),
                "frames_per_scene",
            ),
            (format!("split = \"models\"\n{MIN}"), "split"),
            (
                format!("{MIN}[images]\ndepth_scale = 0.0\n"),
                "images.depth_scale",
            ),
            (
                format!("{MIN}[images]\njpeg_quality = 0\n"),
                "images.jpeg_quality",
            ),
            (
                format!("{MIN}[sensor]\nnoise_levels = [1.0, -1.0]\n"),
                "sensor.noise_levels[1]",
            ),
            (
                format!("{MIN}[[objects]]\nobject = \"mug\"\nobj_id = 1\n"),
                "objects[1].obj_id",
            ),
            (
                format!("{MIN}[camera]\ncam_K = [0.0,0,1,0,1,1,0,0,1]\nwidth = 64\nheight = 48\n"),
                "camera",
            ),
        ] {
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.contains(key), "{key}: {e}");
        }
        let e = parse("seed = 1\n[[objects]]\nobject = \"can\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("frames"), "{e}");
    }

    #[test]
    fn sweep_splits_and_levels() {
        let r = parse(&format!(
            "{MIN}[sensor]\nnoise_levels = [0.0, 2.0]\n[[sensor.depth]]\nmodel = \"kinect_v1\"\n"
        ))
        .unwrap();
        let s = r.splits();
        assert_eq!(s[0].split, "train_pbr_noise0");
        assert_eq!(s[1].split, "train_pbr_noise1");
        assert_eq!(s[1].level, Some(2.0));
        let (d, _) = r.chains(Some(2.0));
        assert_eq!(d.models[0].level(), 2.0);
        let (d, _) = r.chains(None);
        assert_eq!(d.models[0].level(), 1.0);
    }

    #[test]
    fn camera_inside_object_and_object_larger_than_view_are_refused() {
        let mut r = parse(MIN).unwrap();
        let big = crate::shapes::cuboid(glam::Vec3::splat(0.5));
        r.compose.camera.distance_m = [0.2, 0.4];
        let e = r
            .check_objects(Path::new("r.toml"), std::slice::from_ref(&big))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("compose.camera.distance_m") && e.contains("inside"),
            "{e}"
        );
        r.compose.camera.distance_m = [0.5, 0.6];
        let e = r
            .check_objects(Path::new("r.toml"), std::slice::from_ref(&big))
            .unwrap_err()
            .to_string();
        assert!(e.contains("objects[0]") && e.contains("view"), "{e}");
        let small = crate::shapes::cuboid(glam::Vec3::splat(0.05));
        r.check_objects(Path::new("r.toml"), &[small]).unwrap();
    }

    #[test]
    fn occlusion_bins_cycle() {
        let mut r = parse(MIN).unwrap();
        assert_eq!(r.occlusion_bin(3), None);
        r.compose.occlusion = Some(crate::compose::OcclusionSpec {
            bins: vec![[0.0, 0.5], [0.5, 1.0]],
            ..Default::default()
        });
        assert_eq!(r.occlusion_bin(0), Some([0.0, 0.5]));
        assert_eq!(r.occlusion_bin(3), Some([0.5, 1.0]));
    }

    #[test]
    fn shipped_recipes_parse_and_fit_their_objects() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes");
        let mut n = 0;
        for name in [
            "tabletop",
            "occlusion-sweep",
            "noise-sweep",
            "linemod-like",
            "ycbv-like",
        ] {
            let path = dir.join(format!("{name}.toml"));
            let r = Recipe::load(&path).unwrap_or_else(|e| panic!("{e}"));
            let meshes: Vec<Mesh> = r
                .objects
                .iter()
                .map(|o| {
                    crate::library::load_object(&o.object, o.scale)
                        .unwrap()
                        .mesh
                })
                .collect();
            r.check_objects(&path, &meshes)
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(r.name, name);
            n += 1;
        }
        assert_eq!(n, 5);
    }

    #[test]
    fn impossible_sensor_values_and_empty_bins_are_errors() {
        let cases = [
            (
                "[[sensor.depth]]\nmodel = \"gaussian\"\nsigma_m = nan\n",
                "sensor.depth[0].sigma_m",
            ),
            (
                "[[sensor.depth]]\nmodel = \"gaussian\"\nsigma_m = -0.002\n",
                "sensor.depth[0].sigma_m",
            ),
            (
                "[[sensor.depth]]\nmodel = \"kinect_v1\"\n[[sensor.depth]]\nmodel = \"kinect_v1\"\nlevel = -0.5\n",
                "sensor.depth[1].level",
            ),
            (
                "[[sensor.depth]]\nmodel = \"random_holes\"\ncentre_probability = 1.01\n",
                "sensor.depth[0].centre_probability",
            ),
            (
                "[[sensor.rgb]]\nmodel = \"gaussian_blur\"\nsigma_px = -1.0\n",
                "sensor.rgb[0].sigma_px",
            ),
            ("[compose.occlusion]\nbins = []\n", "compose.occlusion.bins"),
        ];
        for (extra, key) in cases {
            let e = parse(&format!("{MIN}{extra}")).unwrap_err().to_string();
            assert!(e.contains("r.toml") && e.contains(key), "{extra}: {e}");
        }
        let e = parse(&format!(
            "{MIN}[[sensor.depth]]\nmodel = \"kinect_v1\"\ntypo_field = 1\n"
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("r.toml") && e.contains("typo_field"), "{e}");
    }
}
