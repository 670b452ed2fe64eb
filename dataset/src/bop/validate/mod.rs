//! Validation of a BOP dataset folder (and optionally a results CSV): lists **every** problem,
//! never stopping at the first, each with the file, the field where there is one, and a severity.
//!
//! Errors are what breaks the BOP toolkit or our readers (missing or malformed files, frames
//! without camera or image, wrong bit depth or size, mask counts, unknown obj_ids, non-finite
//! poses, impossible `scene_gt_info` values, inconsistent result times). Warnings are what real
//! datasets legitimately have (LM-O's non-orthonormal rotations, RGB-only scenes, mask values
//! other than 0/255). Scenes that `dataset_info.json` declares `rgb_only` get no warning for
//! lacking depth, masks or `scene_gt_info.json`. This module only reads, and never panics on
//! file content.
//!
//! Each kind of file has its own check, in its own submodule: `camera.json` and the per-frame
//! intrinsics of `scene_camera.json` in `camera`, `models_info.json` and the models in
//! `models`, `scene_gt.json`, `scene_gt_info.json` and `scene_gt_bico.json` in `gt`, the RGB
//! (or gray) and depth images in `images`, the `mask` / `mask_visib` folders in `masks`, and a
//! results CSV in `results`. `scene` walks the frames of one scene through those checks; this
//! file holds the problem types, the public entry points and the walk over the splits. The
//! problems come out in a fixed order: dataset-level files, then each scene (split and scene
//! folders sorted by name, frames by id), then the results CSV.

use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};

use super::reader::DatasetInfo;
use super::scene::Parsed;
use super::{BopError, ModelsInfo};

mod camera;
mod gt;
mod images;
mod masks;
mod models;
mod results;
mod scene;

pub use results::validate_results;

/// How bad a problem is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub enum Severity {
    /// Breaks readers or the BOP toolkit.
    Error,
    /// Suspicious but legitimate in published datasets.
    Warning,
}

/// One problem found by [`validate`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Problem {
    /// Error or warning.
    pub severity: Severity,
    /// The file concerned.
    pub file: PathBuf,
    /// The field, as a dotted path (e.g. `867[3].cam_R_m2c`), or a CSV line (`line 12`).
    pub field: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let sev = match self.severity {
            Severity::Error => "error",
            Severity::Warning => "warning",
        };
        write!(f, "{sev}: {}", self.file.display())?;
        if let Some(field) = &self.field {
            write!(f, ": `{field}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

/// What [`validate_with`] checks.
#[derive(Debug, Clone)]
pub struct ValidateOptions {
    /// Decode every mask to check its size and values. Slower on big datasets.
    pub decode_masks: bool,
    /// Decode every RGB and depth image and load every model (`models/obj_*.ply` and
    /// `obj_*_points.xyz`), so a truncated or corrupt file is an error here rather than in a
    /// later `evaluate` or `score`. Off (`bico validate --quick`), images are checked from their
    /// headers and models only for existence.
    pub decode_all: bool,
    /// A results CSV to check as well.
    pub results_csv: Option<PathBuf>,
}

impl Default for ValidateOptions {
    fn default() -> Self {
        Self {
            decode_masks: true,
            decode_all: true,
            results_csv: None,
        }
    }
}

/// True when any problem is an error.
pub fn has_errors(problems: &[Problem]) -> bool {
    problems.iter().any(|p| p.severity == Severity::Error)
}

impl Problem {
    fn new(severity: Severity, file: &Path, field: Option<String>, message: String) -> Self {
        Self {
            severity,
            file: file.to_path_buf(),
            field,
            message,
        }
    }

    /// A problem from a reader error.
    pub fn from_error(severity: Severity, e: &BopError) -> Self {
        match e {
            BopError::Io { file, source } => Self::new(severity, file, None, source.to_string()),
            BopError::Json { file, source } => {
                Self::new(severity, file, None, format!("malformed JSON: {source}"))
            }
            BopError::Field {
                file,
                field,
                problem,
            } => Self::new(severity, file, Some(field.clone()), problem.clone()),
            BopError::Image { file, problem } => Self::new(severity, file, None, problem.clone()),
            BopError::Csv {
                file,
                line,
                problem,
            } => Self::new(
                severity,
                file,
                Some(format!("line {line}")),
                problem.clone(),
            ),
        }
    }
}

/// The problems found so far, in the order they are reported.
struct Ctx {
    out: Vec<Problem>,
}

impl Ctx {
    fn err(&mut self, file: &Path, field: Option<String>, message: impl Into<String>) {
        self.out
            .push(Problem::new(Severity::Error, file, field, message.into()));
    }
    fn warn(&mut self, file: &Path, field: Option<String>, message: impl Into<String>) {
        self.out
            .push(Problem::new(Severity::Warning, file, field, message.into()));
    }
    fn bop(&mut self, e: &BopError) {
        self.out.push(Problem::from_error(Severity::Error, e));
    }

    /// The bytes of a file a scene must have; a missing or unreadable one is an error.
    fn read_required(&mut self, p: &Path) -> Option<Vec<u8>> {
        std::fs::read(p)
            .map_err(|e| self.err(p, None, format!("missing or unreadable: {e}")))
            .ok()
    }

    /// The good entries of a lenient parse, each bad entry reported; a parse that failed as a
    /// whole is reported and gives `None`.
    fn parsed<T>(&mut self, r: Result<Parsed<T>, BopError>) -> Option<T> {
        match r {
            Ok(p) => {
                p.problems.iter().for_each(|e| self.bop(e));
                Some(p.value)
            }
            Err(e) => {
                self.bop(&e);
                None
            }
        }
    }
}

/// Validates the dataset at `root` with [`ValidateOptions::default`] (masks decoded, no CSV).
pub fn validate(root: &Path) -> Vec<Problem> {
    validate_with(root, &ValidateOptions::default())
}

fn subdirs(dir: &Path) -> Vec<(String, PathBuf)> {
    let mut v: Vec<(String, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().is_dir())
        .filter_map(|e| Some((e.file_name().to_str()?.to_string(), e.path())))
        .collect();
    v.sort();
    v
}

fn scene_id_of(name: &str) -> Option<u32> {
    (name.len() == 6 && name.bytes().all(|b| b.is_ascii_digit()))
        .then(|| name.parse().ok())
        .flatten()
}

/// `message` without a leading `path: ` (mesh and metric errors name their file themselves).
fn strip_path(path: &Path, message: &str) -> String {
    let prefix = format!("{}: ", path.display());
    message.strip_prefix(&prefix).unwrap_or(message).to_string()
}

/// Validates the dataset at `root`, listing every problem found.
pub fn validate_with(root: &Path, opts: &ValidateOptions) -> Vec<Problem> {
    let mut cx = Ctx { out: Vec::new() };
    if !check_root(&mut cx, root) {
        return cx.out;
    }
    let models_info = models::check_models(&mut cx, root, opts.decode_all);
    let camera = camera::check_camera_json(&mut cx, root);
    let info = check_dataset_info(&mut cx, root);
    let size = camera.map(|c| (c.width, c.height));
    let known_frames = check_scenes(&mut cx, root, &info, size, models_info.as_ref(), opts);
    if let Some(csv) = &opts.results_csv {
        cx.out.extend(validate_results(
            csv,
            models_info.as_ref(),
            Some(&known_frames),
        ));
    }
    cx.out
}

/// The dataset root must be a folder; false (with the error reported) when it is not.
fn check_root(cx: &mut Ctx, root: &Path) -> bool {
    if root.is_dir() {
        return true;
    }
    let what = if root.exists() {
        "is not a directory (the dataset root is the folder holding models/ and the splits)"
    } else {
        "dataset folder does not exist"
    };
    cx.err(root, None, what);
    false
}

/// The optional `dataset_info.json` (which scenes are RGB only); malformed is an error.
fn check_dataset_info(cx: &mut Ctx, root: &Path) -> DatasetInfo {
    let di_path = root.join("dataset_info.json");
    if di_path.is_file() {
        super::json::read_json(&di_path)
            .map_err(|e| cx.bop(&e))
            .unwrap_or_default()
    } else {
        DatasetInfo::default()
    }
}

/// Validates every scene folder (`split/NNNNNN`, splits other than `models*` and hidden
/// folders) and returns the (scene_id, im_id) pairs found; no scene at all is an error.
fn check_scenes(
    cx: &mut Ctx,
    root: &Path,
    info: &DatasetInfo,
    size: Option<(u32, u32)>,
    models_info: Option<&ModelsInfo>,
    opts: &ValidateOptions,
) -> BTreeSet<(u32, u32)> {
    let mut n_scenes = 0;
    let mut known_frames: BTreeSet<(u32, u32)> = BTreeSet::new();
    for (split, split_dir) in subdirs(root) {
        if split.starts_with("models") || split.starts_with('.') {
            continue;
        }
        for (name, dir) in subdirs(&split_dir) {
            let Some(scene_id) = scene_id_of(&name) else {
                continue;
            };
            n_scenes += 1;
            let rgb_only = info.is_rgb_only(&split, scene_id);
            let frames = scene::validate_scene(cx, &dir, size, models_info, rgb_only, opts);
            known_frames.extend(frames.into_iter().map(|im| (scene_id, im)));
        }
    }
    if n_scenes == 0 {
        cx.err(
            root,
            None,
            "no split folder with 6-digit scene folders (e.g. test/000001)",
        );
    }
    known_frames
}

#[cfg(test)]
mod tests;
