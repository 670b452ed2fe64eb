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

use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};

use super::images;
use super::reader::DatasetInfo;
use super::results;
use super::scene::{self, GtInfo, SceneCameras, SceneGt};
use super::{BopError, ModelsInfo};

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

/// Validates the dataset at `root`, listing every problem found.
pub fn validate_with(root: &Path, opts: &ValidateOptions) -> Vec<Problem> {
    let mut cx = Ctx { out: Vec::new() };
    if !root.is_dir() {
        let what = if root.exists() {
            "is not a directory (the dataset root is the folder holding models/ and the splits)"
        } else {
            "dataset folder does not exist"
        };
        cx.err(root, None, what);
        return cx.out;
    }
    // Dataset-level files.
    let mi_path = root.join("models/models_info.json");
    let models_info: Option<ModelsInfo> = if mi_path.is_file() {
        match super::read_models_info(&mi_path) {
            Ok(mi) => {
                for (&id, info) in &mi {
                    if let Err(e) = info.symmetries(&mi_path, id) {
                        cx.bop(&e);
                    }
                    let ply = root.join(format!("models/obj_{id:06}.ply"));
                    if !ply.is_file() {
                        cx.err(&ply, None, format!("model of obj_id {id} is missing"));
                    } else if opts.decode_all {
                        check_model(&mut cx, &ply);
                    }
                    let xyz = root.join(format!("models/obj_{id:06}_points.xyz"));
                    if opts.decode_all && xyz.is_file() {
                        if let Err(e) = crate::metrics::read_xyz(&xyz, crate::metrics::MM_TO_M) {
                            cx.err(&xyz, None, strip_path(&xyz, &e.to_string()));
                        }
                    }
                }
                Some(mi)
            }
            Err(e) => {
                cx.bop(&e);
                None
            }
        }
    } else {
        cx.warn(
            &mi_path,
            None,
            "no models_info.json: obj_ids cannot be checked",
        );
        None
    };
    let cam_path = root.join("camera.json");
    let camera = if cam_path.is_file() {
        scene::read_camera_json(&cam_path)
            .map_err(|e| cx.bop(&e))
            .ok()
    } else {
        None
    };
    if let Some(c) = &camera {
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
    }
    let di_path = root.join("dataset_info.json");
    let info: DatasetInfo = if di_path.is_file() {
        super::json::read_json(&di_path)
            .map_err(|e| cx.bop(&e))
            .unwrap_or_default()
    } else {
        DatasetInfo::default()
    };
    let size = camera.map(|c| (c.width, c.height));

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
            let frames = validate_scene(&mut cx, &dir, size, models_info.as_ref(), rgb_only, opts);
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
    if let Some(csv) = &opts.results_csv {
        cx.out.extend(validate_results(
            csv,
            models_info.as_ref(),
            Some(&known_frames),
        ));
    }
    cx.out
}

/// Checks a results CSV: parse errors, time per image equal within 1 ms (error), unknown obj_ids
/// (error, when `models_info` is given) and (scene_id, im_id) pairs not among `frames` (warning).
pub fn validate_results(
    path: &Path,
    models_info: Option<&ModelsInfo>,
    frames: Option<&BTreeSet<(u32, u32)>>,
) -> Vec<Problem> {
    let mut cx = Ctx { out: Vec::new() };
    let est = match results::read_results(path) {
        Ok(e) => e,
        Err(e) => {
            cx.bop(&e);
            return cx.out;
        }
    };
    for t in results::check_times(&est) {
        cx.err(
            path,
            Some(format!("scene {} im {}", t.scene_id, t.im_id)),
            format!(
                "time differs between estimates of one image by more than 1 ms ({} .. {} s)",
                t.min, t.max
            ),
        );
    }
    let mut unknown_obj = BTreeSet::new();
    let mut unknown_frame = BTreeSet::new();
    for e in &est {
        if models_info.is_some_and(|m| !m.contains_key(&e.obj_id)) {
            unknown_obj.insert(e.obj_id);
        }
        if frames.is_some_and(|f| !f.contains(&(e.scene_id, e.im_id))) {
            unknown_frame.insert((e.scene_id, e.im_id));
        }
    }
    for id in unknown_obj {
        cx.err(
            path,
            Some("obj_id".into()),
            format!("obj_id {id} is not in models_info.json"),
        );
    }
    for (s, i) in unknown_frame {
        cx.warn(
            path,
            Some(format!("scene {s} im {i}")),
            "estimate for an image that is not in the dataset",
        );
    }
    cx.out
}

/// (im_id, gt_id) pairs of the mask files in a folder.
type MaskIndex = BTreeSet<(u32, u32)>;

/// Lists `dir` files named `{im:06}_{gt:06}.*`, as (im, gt) pairs.
fn mask_files(dir: &Path) -> MaskIndex {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let n = e.file_name().to_str()?.to_string();
            let stem = n.split('.').next()?;
            let (a, b) = stem.split_once('_')?;
            Some((scene_id_of(a)?, scene_id_of(b)?))
        })
        .collect()
}

fn find(dir: &Path, folders: &[&str], stem: &str) -> Option<PathBuf> {
    folders
        .iter()
        .flat_map(|f| ["png", "jpg", "jpeg"].map(|e| dir.join(f).join(format!("{stem}.{e}"))))
        .find(|p| p.is_file())
}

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

/// `message` without a leading `path: ` (mesh and metric errors name their file themselves).
fn strip_path(path: &Path, message: &str) -> String {
    let prefix = format!("{}: ", path.display());
    message.strip_prefix(&prefix).unwrap_or(message).to_string()
}

/// Loads a model as scoring and training do; a parse error, a truncated file or an empty mesh is
/// an error.
fn check_model(cx: &mut Ctx, ply: &Path) {
    if let Err(e) = crate::mesh::Mesh::load(ply, 1e-3) {
        cx.err(ply, None, strip_path(ply, &e.to_string()));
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

fn eight_bit_rgb(c: image::ColorType) -> bool {
    use image::ColorType::*;
    matches!(c, Rgb8 | Rgba8 | L8 | La8)
}

/// Validates one scene; returns its frame ids.
fn validate_scene(
    cx: &mut Ctx,
    dir: &Path,
    size: Option<(u32, u32)>,
    models_info: Option<&ModelsInfo>,
    rgb_only: bool,
    opts: &ValidateOptions,
) -> Vec<u32> {
    let decode_masks = opts.decode_masks;
    let cam_p = dir.join("scene_camera.json");
    let gt_p = dir.join("scene_gt.json");
    let info_p = dir.join("scene_gt_info.json");
    let bico_p = dir.join("scene_gt_bico.json");

    let read = |p: &Path, cx: &mut Ctx| -> Option<Vec<u8>> {
        std::fs::read(p)
            .map_err(|e| cx.err(p, None, format!("missing or unreadable: {e}")))
            .ok()
    };
    let mut cams = SceneCameras::new();
    if let Some(b) = read(&cam_p, cx) {
        match scene::parse_scene_camera(&cam_p, &b) {
            Ok(p) => {
                p.problems.iter().for_each(|e| cx.bop(e));
                cams = p.value;
            }
            Err(e) => cx.bop(&e),
        }
    }
    let mut gt = SceneGt::new();
    let mut bad_gt_frames = BTreeSet::new();
    if let Some(b) = read(&gt_p, cx) {
        match scene::parse_scene_gt(&gt_p, &b) {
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
                        cx.err(&gt_p, Some(field), message);
                    } else {
                        cx.warn(&gt_p, Some(field), message);
                    }
                }
            }
            Err(e) => cx.bop(&e),
        }
    }
    let gt_info = if info_p.is_file() {
        match std::fs::read(&info_p)
            .map_err(|e| BopError::io(&info_p, e))
            .and_then(|b| scene::parse_scene_gt_info(&info_p, &b))
        {
            Ok(p) => {
                p.problems.iter().for_each(|e| cx.bop(e));
                Some(p.value)
            }
            Err(e) => {
                cx.bop(&e);
                None
            }
        }
    } else {
        if !rgb_only {
            cx.warn(&info_p, None, "no scene_gt_info.json");
        }
        None
    };
    let bico = if bico_p.is_file() {
        match std::fs::read(&bico_p)
            .map_err(|e| BopError::io(&bico_p, e))
            .and_then(|b| scene::parse_scene_gt_bico(&bico_p, &b))
        {
            Ok(p) => {
                p.problems.iter().for_each(|e| cx.bop(e));
                Some(p.value)
            }
            Err(e) => {
                cx.bop(&e);
                None
            }
        }
    } else {
        None
    };

    let mut frames: Vec<u32> = gt
        .keys()
        .chain(cams.keys())
        .chain(bad_gt_frames.iter())
        .copied()
        .collect();
    frames.sort_unstable();
    frames.dedup();

    let has_depth = dir.join("depth").is_dir();
    if !has_depth && !rgb_only {
        cx.warn(&dir.join("depth"), None, "no depth folder (RGB-only scene)");
    }
    let mask_dirs: Vec<(&str, Option<MaskIndex>)> = ["mask", "mask_visib"]
        .into_iter()
        .map(|f| {
            let d = dir.join(f);
            let files = d.is_dir().then(|| mask_files(&d));
            if files.is_none() && !rgb_only {
                cx.warn(&d, None, format!("no {f} folder"));
            }
            (f, files)
        })
        .collect();

    for &im in &frames {
        let stem = format!("{im:06}");
        if !cams.contains_key(&im) && gt.contains_key(&im) {
            cx.err(
                &cam_p,
                Some(im.to_string()),
                "frame is in scene_gt.json but not in scene_camera.json",
            );
        }
        if !gt.contains_key(&im) && !bad_gt_frames.contains(&im) {
            cx.warn(
                &gt_p,
                Some(im.to_string()),
                "frame is in scene_camera.json but has no ground truth",
            );
        }
        // RGB.
        let mut frame_size = size;
        match find(dir, &["rgb", "gray"], &stem) {
            None => cx.err(
                &dir.join(format!("rgb/{stem}.png")),
                None,
                "RGB image missing (.png or .jpg)",
            ),
            Some(p) => match images::image_header(&p) {
                Err(e) => cx.bop(&e),
                Ok((wh, c)) => {
                    if let Some(s) = size {
                        if s != wh {
                            cx.err(
                                &p,
                                None,
                                format!(
                                    "image is {}x{} but camera.json says {}x{}",
                                    wh.0, wh.1, s.0, s.1
                                ),
                            );
                        }
                    }
                    frame_size.get_or_insert(wh);
                    if !eight_bit_rgb(c) {
                        cx.err(
                            &p,
                            None,
                            format!("RGB must be 8 bits per channel, is {c:?}"),
                        );
                    } else if opts.decode_all {
                        if let Err(e) = images::read_rgb(&p, None) {
                            cx.bop(&e);
                        }
                    }
                }
            },
        }
        // Depth.
        if has_depth {
            match find(dir, &["depth"], &stem) {
                None => cx.err(
                    &dir.join(format!("depth/{stem}.png")),
                    None,
                    "depth missing",
                ),
                Some(p) => match images::image_header(&p) {
                    Err(e) => cx.bop(&e),
                    Ok((wh, c)) => {
                        if c != image::ColorType::L16 {
                            cx.err(
                                &p,
                                None,
                                format!("depth must be 16-bit grayscale, is {c:?}"),
                            );
                        }
                        if let Some(s) = frame_size.filter(|s| *s != wh) {
                            cx.err(
                                &p,
                                None,
                                format!(
                                    "depth is {}x{} but the image size is {}x{}",
                                    wh.0, wh.1, s.0, s.1
                                ),
                            );
                        }
                        if c == image::ColorType::L16 && opts.decode_all {
                            // The scale is checked with the intrinsics; decode with 1 here.
                            if let Err(e) = images::read_depth(&p, 1.0, None) {
                                cx.bop(&e);
                            }
                        }
                    }
                },
            }
        }
        if let Some(c) = cams.get(&im) {
            for (field, problem) in intrinsics_problems(&c.cam_k, c.depth_scale, frame_size) {
                cx.err(&cam_p, Some(format!("{im}.{field}")), problem);
            }
        }
        let Some(insts) = gt.get(&im) else { continue };
        let n = insts.len();
        for (g, inst) in insts.iter().enumerate() {
            if models_info.is_some_and(|m| !m.contains_key(&inst.obj_id)) {
                cx.err(
                    &gt_p,
                    Some(format!("{im}[{g}].obj_id")),
                    format!("obj_id {} is not in models_info.json", inst.obj_id),
                );
            }
        }
        // Masks.
        for (folder, files) in &mask_dirs {
            let Some(files) = files else { continue };
            let have: Vec<u32> = files
                .range((im, 0)..=(im, u32::MAX))
                .map(|&(_, g)| g)
                .collect();
            let extra: Vec<u32> = have.iter().copied().filter(|&g| g as usize >= n).collect();
            if !extra.is_empty() {
                cx.err(
                    &dir.join(folder),
                    Some(im.to_string()),
                    format!(
                        "{} {folder} files for {n} GT instances (extra gt_ids {extra:?})",
                        have.len()
                    ),
                );
            }
            for g in 0..n as u32 {
                let name = format!("{stem}_{g:06}");
                let Some(p) = find(dir, &[folder], &name) else {
                    cx.err(
                        &dir.join(format!("{folder}/{name}.png")),
                        None,
                        format!("mask missing ({n} GT instances in scene_gt.json)"),
                    );
                    continue;
                };
                if decode_masks {
                    match images::read_mask_raw(&p, frame_size) {
                        Err(e) => cx.bop(&e),
                        Ok(m) => {
                            let (_, _, other) = images::mask_value_counts(&m);
                            if other > 0 {
                                cx.warn(
                                    &p,
                                    None,
                                    format!("{other} pixels have values other than 0 and 255"),
                                );
                            }
                        }
                    }
                }
            }
        }
        // scene_gt_info.
        if let Some(info) = &gt_info {
            match info.get(&im) {
                None => cx.err(
                    &info_p,
                    Some(im.to_string()),
                    "frame is in scene_gt.json but not in scene_gt_info.json",
                ),
                Some(list) if list.len() != n => cx.err(
                    &info_p,
                    Some(im.to_string()),
                    format!("{} entries for {n} GT instances", list.len()),
                ),
                Some(list) => {
                    for (g, i) in list.iter().enumerate() {
                        check_gt_info(cx, &info_p, im, g, i);
                    }
                }
            }
        }
        if let Some(b) = bico.as_ref().and_then(|b| b.get(&im)) {
            if b.target_gt_id as usize >= n {
                cx.err(
                    &bico_p,
                    Some(format!("{im}.target_gt_id")),
                    format!("{} is not a gt_id ({n} instances)", b.target_gt_id),
                );
            }
            let [lo, hi] = b.visib_range;
            if !(0.0 <= lo && lo <= hi && hi <= 1.0) {
                cx.err(
                    &bico_p,
                    Some(format!("{im}.visib_range")),
                    format!("[{lo}, {hi}] is not a range within [0, 1]"),
                );
            }
            if !(0.0..=1.0).contains(&b.visib_fract) {
                cx.err(
                    &bico_p,
                    Some(format!("{im}.visib_fract")),
                    format!("{} is outside [0, 1]", b.visib_fract),
                );
            }
        }
    }
    if let Some(info) = &gt_info {
        let extra: Vec<u32> = info
            .keys()
            .filter(|k| !gt.contains_key(k) && !bad_gt_frames.contains(k))
            .copied()
            .collect();
        if !extra.is_empty() {
            cx.err(
                &info_p,
                None,
                format!("frames {extra:?} are not in scene_gt.json"),
            );
        }
    }
    frames
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bop::images::RgbFormat;
    use crate::bop::scene::{CameraJson, GtInstance};
    use crate::bop::writer::{DatasetWriter, FrameData};
    use crate::bop::{ModelInfo, ModelsInfo};
    use crate::camera::{DepthMap, Intrinsics};
    use crate::pose::Pose;
    use glam::DVec3;
    use image::{GrayImage, RgbImage};

    /// Replaces the last occurrence (frame 1 of the generated scene).
    fn rreplace(s: &str, from: &str, to: &str) -> String {
        let i = s.rfind(from).unwrap();
        format!("{}{to}{}", &s[..i], &s[i + from.len()..])
    }

    fn errors(p: &[Problem]) -> Vec<&Problem> {
        p.iter().filter(|p| p.severity == Severity::Error).collect()
    }

    /// A small valid dataset: 2 frames, obj 1 and 2, depth and masks.
    fn make(root: &Path) {
        let k = Intrinsics::new(40.0, 40.0, 7.5, 5.5, 16, 12).unwrap();
        let mut w = DatasetWriter::create(root, "test").unwrap();
        w.write_camera_json(&CameraJson::from_intrinsics(&k, 1.0))
            .unwrap();
        let mut mi = ModelsInfo::new();
        for id in [1, 2] {
            mi.insert(
                id,
                ModelInfo {
                    diameter: 100.0,
                    min_x: -50.0,
                    min_y: -50.0,
                    min_z: -50.0,
                    size_x: 100.0,
                    size_y: 100.0,
                    size_z: 100.0,
                    symmetries_discrete: None,
                    symmetries_continuous: None,
                },
            );
            std::fs::create_dir_all(root.join("models")).unwrap();
            let tetra = crate::mesh::Mesh {
                positions: vec![
                    glam::Vec3::ZERO,
                    glam::Vec3::X * 50.0,
                    glam::Vec3::Y * 50.0,
                    glam::Vec3::Z * 50.0,
                ],
                indices: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
                ..Default::default()
            };
            tetra
                .write_ply(&root.join(format!("models/obj_{id:06}.ply")), 1.0)
                .unwrap();
        }
        w.write_models_info(&mi).unwrap();
        let rgb = RgbImage::new(16, 12);
        let depth = DepthMap::zeros(16, 12);
        let mut m = GrayImage::new(16, 12);
        m.put_pixel(2, 3, image::Luma([255]));
        for im in [0, 1] {
            let gt = vec![
                GtInstance {
                    obj_id: 1,
                    pose: Pose::from_translation(DVec3::new(0.0, 0.0, 1.0)),
                },
                GtInstance {
                    obj_id: 2,
                    pose: Pose::from_translation(DVec3::new(0.1, 0.0, 1.0)),
                },
            ];
            let info = GtInfo {
                bbox_obj: [2, 3, 0, 0],
                bbox_visib: [2, 3, 0, 0],
                px_count_all: 1,
                px_count_valid: 0,
                px_count_visib: 1,
                visib_fract: 1.0,
            };
            w.write_frame(
                0,
                im,
                FrameData {
                    camera: k,
                    depth_scale: 1.0,
                    cam_w2c: None,
                    gt,
                    gt_info: vec![info; 2],
                    rgb: &rgb,
                    rgb_format: RgbFormat::Png,
                    depth: Some(&depth),
                    masks: vec![m.clone(); 2],
                    masks_visib: vec![m.clone(); 2],
                    bico: None,
                },
            )
            .unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn generated_dataset_is_clean() {
        let d = tempfile::tempdir().unwrap();
        make(d.path());
        let p = validate(d.path());
        assert!(p.is_empty(), "{p:#?}");
    }

    #[test]
    fn every_problem_is_listed() {
        let d = tempfile::tempdir().unwrap();
        make(d.path());
        let sc = d.path().join("test/000000");
        // 1. unknown obj_id and a NaN pose in another frame.
        let gt = std::fs::read_to_string(sc.join("scene_gt.json")).unwrap();
        let gt = rreplace(&gt, "\"obj_id\": 2", "\"obj_id\": 7");
        let gt = gt.replacen("[1.0, 0.0, 0.0, 0.0, 1.0", "[NaN, 0.0, 0.0, 0.0, 1.0", 1);
        std::fs::write(sc.join("scene_gt.json"), gt).unwrap();
        // 2. 8-bit depth.
        images::write_mask(&sc.join("depth/000001.png"), &GrayImage::new(16, 12)).unwrap();
        // 3. wrong-size mask, a mask value 7, an extra mask, a missing mask.
        images::write_mask(&sc.join("mask/000001_000000.png"), &GrayImage::new(5, 5)).unwrap();
        let mut m = GrayImage::new(16, 12);
        m.put_pixel(0, 0, image::Luma([7]));
        images::write_mask(&sc.join("mask_visib/000001_000000.png"), &m).unwrap();
        images::write_mask(&sc.join("mask_visib/000001_000005.png"), &m).unwrap();
        std::fs::remove_file(sc.join("mask_visib/000001_000001.png")).unwrap();
        // 4. missing rgb, bad gt_info.
        std::fs::remove_file(sc.join("rgb/000000.png")).unwrap();
        let info = std::fs::read_to_string(sc.join("scene_gt_info.json")).unwrap();
        let info = rreplace(&info, "\"visib_fract\": 1.0", "\"visib_fract\": 1.5");
        let info = rreplace(&info, "\"px_count_visib\": 1", "\"px_count_visib\": 0");
        std::fs::write(sc.join("scene_gt_info.json"), info).unwrap();
        // 5. a results CSV with inconsistent times.
        let csv = d.path().join("m_x-test.csv");
        std::fs::write(
            &csv,
            format!(
                "{}\n0,1,1,0.9,1 0 0 0 1 0 0 0 1,0 0 1000,0.5\n0,1,2,0.8,1 0 0 0 1 0 0 0 1,0 0 1000,0.6\n",
                results::RESULTS_HEADER
            ),
        )
        .unwrap();
        let p = validate_with(
            d.path(),
            &ValidateOptions {
                decode_masks: true,
                decode_all: true,
                results_csv: Some(csv),
            },
        );
        let text: Vec<String> = p.iter().map(|p| p.to_string()).collect();
        let has = |s: &[&str]| text.iter().any(|t| s.iter().all(|x| t.contains(x)));
        assert!(
            has(&["error", "scene_gt.json", "`0[0].cam_R_m2c`", "non-finite"]),
            "{text:#?}"
        );
        assert!(
            has(&["error", "scene_gt.json", "`1[1].obj_id`", "obj_id 7"]),
            "{text:#?}"
        );
        assert!(has(&["error", "depth/000001.png", "16-bit"]), "{text:#?}");
        assert!(
            has(&["error", "mask/000001_000000.png", "5x5", "16x12"]),
            "{text:#?}"
        );
        assert!(has(&[
            "warning",
            "mask_visib/000001_000000.png",
            "other than 0 and 255"
        ]));
        assert!(
            has(&["error", "mask_visib", "extra gt_ids [5]"]),
            "{text:#?}"
        );
        assert!(
            has(&["error", "mask_visib/000001_000001.png", "missing"]),
            "{text:#?}"
        );
        assert!(has(&["error", "rgb/000000.png", "missing"]), "{text:#?}");
        assert!(
            has(&["error", "scene_gt_info.json", "visib_fract", "1.5"]),
            "{text:#?}"
        );
        assert!(has(&[
            "error",
            "scene_gt_info.json",
            "bbox_visib",
            "px_count_visib is 0"
        ]));
        assert!(has(&["error", "m_x-test.csv", "1 ms"]), "{text:#?}");
    }

    #[test]
    fn malformed_json_and_missing_files() {
        let d = tempfile::tempdir().unwrap();
        make(d.path());
        let sc = d.path().join("test/000000");
        std::fs::write(sc.join("scene_camera.json"), "{\"0\": {").unwrap();
        std::fs::remove_file(d.path().join("models/obj_000002.ply")).unwrap();
        let p = validate(d.path());
        let text: Vec<String> = p.iter().map(|p| p.to_string()).collect();
        assert!(text
            .iter()
            .any(|t| t.contains("scene_camera.json") && t.contains("malformed")));
        assert!(text
            .iter()
            .any(|t| t.contains("obj_000002.ply") && t.contains("missing")));
        // Frames of scene_gt now lack a camera entry.
        assert!(text
            .iter()
            .any(|t| t.contains("scene_camera.json") && t.contains("not in scene_camera.json")));
        let e = validate(&d.path().join("nothing"));
        assert_eq!(e.len(), 1);
        assert!(e[0].file.ends_with("nothing"));
    }

    #[test]
    fn truncated_files_and_impossible_intrinsics_are_errors() {
        let d = tempfile::tempdir().unwrap();
        make(d.path());
        let sc = d.path().join("test/000000");
        let truncate = |p: &Path| {
            let b = std::fs::read(p).unwrap();
            std::fs::write(p, &b[..b.len() * 2 / 3]).unwrap();
        };
        truncate(&sc.join("depth/000001.png"));
        truncate(&sc.join("rgb/000000.png"));
        truncate(&d.path().join("models/obj_000002.ply"));
        let cam = std::fs::read_to_string(sc.join("scene_camera.json")).unwrap();
        let cam = rreplace(&cam, "40.0", "0.0");
        let cam = cam.replacen("7.5", "700.5", 1);
        std::fs::write(sc.join("scene_camera.json"), cam).unwrap();
        let p = validate(d.path());
        let text: Vec<String> = p.iter().map(|p| p.to_string()).collect();
        let has = |s: &[&str]| text.iter().any(|t| s.iter().all(|x| t.contains(x)));
        assert!(has(&["error", "depth/000001.png", "decode"]), "{text:#?}");
        assert!(has(&["error", "rgb/000000.png", "decode"]), "{text:#?}");
        assert!(has(&["error", "models/obj_000002.ply"]), "{text:#?}");
        assert!(
            has(&["error", "scene_camera.json", "`1.cam_K`", "focal lengths"]),
            "{text:#?}"
        );
        assert!(
            has(&["error", "scene_camera.json", "`0.cam_K`", "principal point"]),
            "{text:#?}"
        );
        // --quick reads headers only: the truncated files pass, the intrinsics still do not.
        let q = validate_with(
            d.path(),
            &ValidateOptions {
                decode_masks: false,
                decode_all: false,
                results_csv: None,
            },
        );
        let qt: Vec<String> = q.iter().map(|p| p.to_string()).collect();
        assert!(!qt.iter().any(|t| t.contains("decode")), "{qt:#?}");
        assert!(qt.iter().any(|t| t.contains("focal lengths")), "{qt:#?}");
    }

    #[test]
    fn real_data_has_no_errors() {
        let Some(root) = crate::real_data_dir() else {
            return;
        };
        for name in ["lm", "lmo", "ycbv"] {
            let p = validate(&root.join(name));
            assert!(errors(&p).is_empty(), "{name}: {:#?}", errors(&p));
            if name == "lmo" {
                let w: Vec<_> = p
                    .iter()
                    .filter(|p| p.message.contains("orthonormal"))
                    .collect();
                assert_eq!(w.len(), 1, "{p:#?}");
                assert!(w[0].message.contains("det = 1.01"), "{}", w[0].message);
            }
        }
    }
}
