//! The per-scene JSON files of a BOP dataset (`scene_camera.json`, `scene_gt.json`,
//! `scene_gt_info.json`, our `scene_gt_bico.json`) and the dataset-level `camera.json`, typed.
//!
//! Files keep BOP's millimetres; the typed values here hold [`Pose`]s in **metres** (conversion
//! through [`Pose::from_bop`] / [`Pose::to_bop`] only). Keys are im_ids as unpadded integer
//! strings. Every parser comes in two forms: a lenient `parse_*` that collects every per-entry
//! problem (used by validation and the fuzzer) and a strict `read_*` that fails on the first one.
//! Python's `NaN` / `Infinity` tokens are accepted by the parser so that a non-finite value is
//! reported as a field error (e.g. `867[3].cam_R_m2c`), never silently turned into a number.
//! This module must never panic on file content.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::camera::{CameraError, Intrinsics};
use crate::pose::Pose;

use super::BopError;

/// Rotations whose `max |R Rᵀ − I|` exceeds this are reported (warned about, never rejected).
/// 1e-5: YCB-V files, written with ~7 significant digits, are off by up to 2.2e-6 and are not
/// worth a warning; LM-O (9.5e-3) is.
pub const ORTHONORMALITY_TOLERANCE: f64 = 1e-5;
/// Beyond this `max |R R^T - I|` a matrix is no rotation written with too few digits but not a
/// rotation at all: `validate` reports it as an error and results files are refused.
pub const NOT_A_ROTATION: f64 = 1e-2;

/// A map keyed by im_id.
pub type FrameMap<T> = BTreeMap<u32, T>;
/// `scene_camera.json`: im_id → camera.
pub type SceneCameras = FrameMap<SceneCamera>;
/// `scene_gt.json`: im_id → instances (the list index is the gt_id).
pub type SceneGt = FrameMap<Vec<GtInstance>>;
/// `scene_gt_info.json`: im_id → per-gt_id info.
pub type SceneGtInfo = FrameMap<Vec<GtInfo>>;
/// `scene_gt_bico.json`: im_id → the occlusion target of that frame.
pub type SceneBico = FrameMap<BicoTarget>;

/// One entry of `scene_camera.json`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneCamera {
    /// `cam_K`, row-major 3×3, pixels.
    pub cam_k: [f64; 9],
    /// `depth_scale`: a depth PNG value times this is millimetres (1.0 when the file omits it).
    pub depth_scale: f64,
    /// `cam_R_w2c` / `cam_t_w2c`: world to camera, translation in **metres** (mm in the file).
    pub cam_w2c: Option<Pose>,
    /// `view_level`: icosphere subdivision level of view-sphere renders.
    pub view_level: Option<u32>,
}

impl SceneCamera {
    /// The intrinsics of this frame for an image of `width × height` pixels (the size is not in
    /// `scene_camera.json`: take it from `camera.json` or the image).
    pub fn intrinsics(&self, width: u32, height: u32) -> Result<Intrinsics, CameraError> {
        Intrinsics::from_cam_k(&self.cam_k, width, height)
    }
}

/// One ground-truth instance of `scene_gt.json`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtInstance {
    /// BOP object id.
    pub obj_id: u32,
    /// Model-to-camera pose, metres. The rotation is kept verbatim (possibly not orthonormal).
    pub pose: Pose,
}

/// One entry of `scene_gt_info.json` (pixels; boxes are `[x, y, w, h]` with inclusive indices,
/// `[-1, -1, -1, -1]` when nothing is visible).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GtInfo {
    /// Box of the full silhouette (3× canvas, not clipped to the image).
    pub bbox_obj: [i32; 4],
    /// Box of the visible mask.
    pub bbox_visib: [i32; 4],
    /// Silhouette pixels on the 3× canvas (truncated part included).
    pub px_count_all: u64,
    /// In-image silhouette pixels with valid depth.
    pub px_count_valid: u64,
    /// Visible pixels.
    pub px_count_visib: u64,
    /// `px_count_visib / px_count_all` (0 when px_count_all is 0).
    pub visib_fract: f64,
}

impl GtInfo {
    /// The box written when nothing is visible.
    pub const NO_BBOX: [i32; 4] = [-1, -1, -1, -1];
}

/// The dataset-level `camera.json` (the simulated sensor).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraJson {
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Depth PNG value × depth_scale = mm (1.0 when absent).
    #[serde(default = "one")]
    pub depth_scale: f64,
}

fn one() -> f64 {
    1.0
}

impl CameraJson {
    /// The intrinsics of this camera.
    pub fn intrinsics(&self) -> Result<Intrinsics, CameraError> {
        Intrinsics::new(self.fx, self.fy, self.cx, self.cy, self.width, self.height)
    }

    /// `camera.json` for intrinsics `k` and a depth scale (mm per PNG unit).
    pub fn from_intrinsics(k: &Intrinsics, depth_scale: f64) -> Self {
        Self {
            cx: k.cx,
            cy: k.cy,
            fx: k.fx,
            fy: k.fy,
            width: k.width,
            height: k.height,
            depth_scale,
        }
    }
}

/// Our extension `scene_gt_bico.json`: the occlusion target the generator aimed at in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BicoTarget {
    /// The gt_id of the target instance in `scene_gt[im_id]`.
    pub target_gt_id: u32,
    /// The requested visible-fraction bin `[lo, hi]`.
    pub visib_range: [f64; 2],
    /// The realised visible fraction.
    pub visib_fract: f64,
}

/// Rotation statistics of one `scene_gt.json`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GtStats {
    /// Number of instances read.
    pub instances: usize,
    /// Number of rotations with `orthonormality_error > ORTHONORMALITY_TOLERANCE`.
    pub non_orthonormal: usize,
    /// The worst one: (field such as `867[1].cam_R_m2c`, max |R Rᵀ − I|, det R).
    pub worst: Option<(String, f64, f64)>,
}

/// What a lenient parse returns: the entries that were good, and one error per bad entry
/// (bad entries are left out whole, so gt_ids of the kept frames stay right).
#[derive(Debug)]
pub struct Parsed<T> {
    /// The good entries.
    pub value: T,
    /// One error per problem found.
    pub problems: Vec<BopError>,
}

impl<T> Parsed<T> {
    fn strict(self) -> Result<T, BopError> {
        match self.problems.into_iter().next() {
            Some(e) => Err(e),
            None => Ok(self.value),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Low-level helpers

/// An f64 that also accepts JSON `null` (and thus Python's NaN/Infinity after sanitising) as NaN.
#[derive(Debug, Clone, Copy, PartialEq)]
struct F(f64);

impl Serialize for F {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(self.0)
    }
}

impl<'de> Deserialize<'de> for F {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = F;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number")
            }
            fn visit_f64<E>(self, v: f64) -> Result<F, E> {
                Ok(F(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<F, E> {
                Ok(F(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> Result<F, E> {
                Ok(F(v as f64))
            }
            fn visit_unit<E>(self) -> Result<F, E> {
                Ok(F(f64::NAN))
            }
            fn visit_none<E>(self) -> Result<F, E> {
                Ok(F(f64::NAN))
            }
        }
        d.deserialize_any(V)
    }
}

fn unf<const N: usize>(a: &[F; N]) -> [f64; N] {
    a.map(|x| x.0)
}

fn wrap<const N: usize>(a: &[f64; N]) -> [F; N] {
    a.map(F)
}

/// Replaces Python's bare `NaN`, `Infinity` and `-Infinity` tokens (outside strings) by `null`.
fn sanitize_non_finite(bytes: &[u8]) -> Cow<'_, [u8]> {
    const TOKENS: [&[u8]; 3] = [b"-Infinity", b"Infinity", b"NaN"];
    if !bytes.iter().any(|&b| b == b'N' || b == b'I') {
        return Cow::Borrowed(bytes);
    }
    let mut out = Vec::with_capacity(bytes.len());
    let (mut in_str, mut esc, mut i) = (false, false, 0);
    while i < bytes.len() {
        let b = bytes[i];
        if in_str {
            out.push(b);
            if esc {
                esc = false;
            } else if b == b'\\' {
                esc = true;
            } else if b == b'"' {
                in_str = false;
            }
            i += 1;
            continue;
        }
        if b == b'"' {
            in_str = true;
            out.push(b);
            i += 1;
            continue;
        }
        if let Some(t) = TOKENS.iter().find(|t| bytes[i..].starts_with(t)) {
            out.extend_from_slice(b"null");
            i += t.len();
            continue;
        }
        out.push(b);
        i += 1;
    }
    Cow::Owned(out)
}

/// Parses an im_id key: decimal digits only, fitting a u32.
pub fn parse_key(file: &Path, key: &str) -> Result<u32, BopError> {
    let ok = !key.is_empty() && key.bytes().all(|b| b.is_ascii_digit());
    match key.parse::<u32>() {
        Ok(v) if ok => Ok(v),
        _ => Err(BopError::Field {
            file: file.to_path_buf(),
            field: key.to_string(),
            problem: "key is not an integer id (expected an unpadded decimal string)".into(),
        }),
    }
}

fn json_err(file: &Path, e: serde_json::Error) -> BopError {
    BopError::Json {
        file: file.to_path_buf(),
        source: e,
    }
}

fn field_err(file: &Path, field: impl Into<String>, problem: impl Into<String>) -> BopError {
    BopError::Field {
        file: file.to_path_buf(),
        field: field.into(),
        problem: problem.into(),
    }
}

/// Parses a top-level object keyed by im_id, converting each entry on its own so that one bad
/// entry does not hide the others. `convert` gets the key and the entry's JSON value.
fn parse_keyed<T>(
    file: &Path,
    bytes: &[u8],
    mut convert: impl FnMut(u32, serde_json::Value, &mut Vec<BopError>) -> Option<T>,
) -> Result<Parsed<FrameMap<T>>, BopError> {
    let bytes = sanitize_non_finite(bytes);
    let raw: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes).map_err(|e| json_err(file, e))?;
    let mut value = FrameMap::new();
    let mut problems = Vec::new();
    for (k, v) in raw {
        let id = match parse_key(file, &k) {
            Ok(id) => id,
            Err(e) => {
                problems.push(e);
                continue;
            }
        };
        if let Some(t) = convert(id, v, &mut problems) {
            value.insert(id, t);
        }
    }
    Ok(Parsed { value, problems })
}

fn from_value<R: DeserializeOwned>(
    file: &Path,
    field: &str,
    v: serde_json::Value,
) -> Result<R, BopError> {
    serde_json::from_value(v).map_err(|e| field_err(file, field, e.to_string()))
}

fn check_finite(file: &Path, field: &str, v: &[f64]) -> Result<(), BopError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(field_err(file, field, format!("non-finite value in {v:?}")))
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, BopError> {
    std::fs::read(path).map_err(|e| BopError::io(path, e))
}

// ---------------------------------------------------------------------------------------------
// scene_camera.json

#[derive(Serialize, Deserialize)]
struct SceneCameraRaw {
    #[serde(rename = "cam_K")]
    cam_k: [F; 9],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    depth_scale: Option<F>,
    #[serde(rename = "cam_R_w2c", default, skip_serializing_if = "Option::is_none")]
    cam_r_w2c: Option<[F; 9]>,
    #[serde(rename = "cam_t_w2c", default, skip_serializing_if = "Option::is_none")]
    cam_t_w2c: Option<[F; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    view_level: Option<u32>,
}

fn scene_camera_from_raw(file: &Path, id: u32, r: SceneCameraRaw) -> Result<SceneCamera, BopError> {
    let cam_k = unf(&r.cam_k);
    check_finite(file, &format!("{id}.cam_K"), &cam_k)?;
    let depth_scale = r.depth_scale.map_or(1.0, |f| f.0);
    if !(depth_scale.is_finite() && depth_scale > 0.0) {
        return Err(field_err(
            file,
            format!("{id}.depth_scale"),
            format!("must be finite and positive, got {depth_scale}"),
        ));
    }
    let cam_w2c = match (r.cam_r_w2c, r.cam_t_w2c) {
        (None, None) => None,
        (Some(rr), Some(tt)) => {
            let (rr, tt) = (unf(&rr), unf(&tt));
            check_finite(file, &format!("{id}.cam_R_w2c"), &rr)?;
            check_finite(file, &format!("{id}.cam_t_w2c"), &tt)?;
            Some(
                Pose::from_bop(&rr, &tt)
                    .map_err(|e| field_err(file, format!("{id}.cam_R_w2c"), e.to_string()))?,
            )
        }
        _ => {
            return Err(field_err(
                file,
                format!("{id}.cam_R_w2c"),
                "cam_R_w2c and cam_t_w2c must be given together",
            ))
        }
    };
    Ok(SceneCamera {
        cam_k,
        depth_scale,
        cam_w2c,
        view_level: r.view_level,
    })
}

/// Parses `scene_camera.json` bytes leniently (`file` only names the file in errors). The outer
/// error is a JSON syntax error; per-entry problems are collected.
pub fn parse_scene_camera(file: &Path, bytes: &[u8]) -> Result<Parsed<SceneCameras>, BopError> {
    parse_keyed(file, bytes, |id, v, problems| {
        let r = from_value::<SceneCameraRaw>(file, &id.to_string(), v)
            .and_then(|r| scene_camera_from_raw(file, id, r));
        r.map_err(|e| problems.push(e)).ok()
    })
}

/// Reads `scene_camera.json`, failing on the first problem.
pub fn read_scene_camera(path: &Path) -> Result<SceneCameras, BopError> {
    parse_scene_camera(path, &read_bytes(path)?)?.strict()
}

/// Writes `scene_camera.json` atomically in BOP style. Non-finite values are refused.
pub fn write_scene_camera(path: &Path, cams: &SceneCameras) -> Result<(), BopError> {
    let mut raw = BTreeMap::new();
    for (&id, c) in cams {
        check_finite(path, &format!("{id}.cam_K"), &c.cam_k)?;
        if !(c.depth_scale.is_finite() && c.depth_scale > 0.0) {
            return Err(field_err(path, format!("{id}.depth_scale"), "must be > 0"));
        }
        let w2c = match &c.cam_w2c {
            Some(p) => {
                if !p.is_finite() {
                    return Err(field_err(
                        path,
                        format!("{id}.cam_R_w2c"),
                        "non-finite pose",
                    ));
                }
                Some(p.to_bop())
            }
            None => None,
        };
        raw.insert(
            id,
            SceneCameraRaw {
                cam_k: wrap(&c.cam_k),
                depth_scale: Some(F(c.depth_scale)),
                cam_r_w2c: w2c.map(|(r, _)| wrap(&r)),
                cam_t_w2c: w2c.map(|(_, t)| wrap(&t)),
                view_level: c.view_level,
            },
        );
    }
    super::json::write_json_bop_style(path, &raw)
}

// ---------------------------------------------------------------------------------------------
// scene_gt.json

#[derive(Serialize, Deserialize)]
struct GtRaw {
    #[serde(rename = "cam_R_m2c")]
    cam_r_m2c: [F; 9],
    #[serde(rename = "cam_t_m2c")]
    cam_t_m2c: [F; 3],
    obj_id: u32,
}

/// Parses `scene_gt.json` bytes leniently, with rotation statistics. A frame with any bad
/// instance is left out whole (so gt_ids stay right) and every bad instance is reported.
/// Non-orthonormal rotations are counted, not rejected (see [`read_scene_gt`] for the warning).
pub fn parse_scene_gt(file: &Path, bytes: &[u8]) -> Result<(Parsed<SceneGt>, GtStats), BopError> {
    let mut stats = GtStats::default();
    let parsed = parse_keyed(file, bytes, |id, v, problems| {
        let list: Vec<serde_json::Value> = match from_value(file, &id.to_string(), v) {
            Ok(l) => l,
            Err(e) => {
                problems.push(e);
                return None;
            }
        };
        let mut out = Vec::with_capacity(list.len());
        let mut bad = false;
        for (g, v) in list.into_iter().enumerate() {
            let raw: GtRaw = match from_value(file, &format!("{id}[{g}]"), v) {
                Ok(r) => r,
                Err(e) => {
                    problems.push(e);
                    bad = true;
                    continue;
                }
            };
            let (r, t) = (unf(&raw.cam_r_m2c), unf(&raw.cam_t_m2c));
            let mut ok = true;
            for (name, vals) in [("cam_R_m2c", &r[..]), ("cam_t_m2c", &t[..])] {
                if let Err(e) = check_finite(file, &format!("{id}[{g}].{name}"), vals) {
                    problems.push(e);
                    ok = false;
                }
            }
            if !ok {
                bad = true;
                continue;
            }
            let pose = match Pose::from_bop(&r, &t) {
                Ok(p) => p,
                Err(e) => {
                    problems.push(field_err(
                        file,
                        format!("{id}[{g}].cam_R_m2c"),
                        e.to_string(),
                    ));
                    bad = true;
                    continue;
                }
            };
            let err = pose.orthonormality_error();
            if err > ORTHONORMALITY_TOLERANCE {
                stats.non_orthonormal += 1;
                if stats.worst.as_ref().is_none_or(|w| err > w.1) {
                    stats.worst = Some((format!("{id}[{g}].cam_R_m2c"), err, pose.r.determinant()));
                }
            }
            out.push(GtInstance {
                obj_id: raw.obj_id,
                pose,
            });
        }
        if bad {
            return None;
        }
        stats.instances += out.len();
        Some(out)
    })?;
    Ok((parsed, stats))
}

/// Reads `scene_gt.json` (poses in metres), failing on the first problem. Rotations that are not
/// orthonormal are kept verbatim, with one `tracing::warn` for the whole file.
pub fn read_scene_gt(path: &Path) -> Result<SceneGt, BopError> {
    read_scene_gt_with_stats(path).map(|(gt, _)| gt)
}

/// Like [`read_scene_gt`], also returning the rotation statistics.
pub fn read_scene_gt_with_stats(path: &Path) -> Result<(SceneGt, GtStats), BopError> {
    let (parsed, stats) = parse_scene_gt(path, &read_bytes(path)?)?;
    let gt = parsed.strict()?;
    if let Some((field, err, det)) = &stats.worst {
        tracing::warn!(
            file = %path.display(),
            "{} of {} rotations are not orthonormal (max |R R^T - I| > {ORTHONORMALITY_TOLERANCE:e}); \
             worst {field}: {err:.3e}, det {det:.6}; kept verbatim",
            stats.non_orthonormal,
            stats.instances,
        );
    }
    Ok((gt, stats))
}

/// Writes `scene_gt.json` atomically in BOP style (mm). Non-finite poses are refused.
pub fn write_scene_gt(path: &Path, gt: &SceneGt) -> Result<(), BopError> {
    let mut raw: BTreeMap<u32, Vec<GtRaw>> = BTreeMap::new();
    for (&id, list) in gt {
        let mut v = Vec::with_capacity(list.len());
        for (g, inst) in list.iter().enumerate() {
            if !inst.pose.is_finite() {
                return Err(field_err(
                    path,
                    format!("{id}[{g}].cam_R_m2c"),
                    "non-finite pose",
                ));
            }
            let (r, t) = inst.pose.to_bop();
            v.push(GtRaw {
                cam_r_m2c: wrap(&r),
                cam_t_m2c: wrap(&t),
                obj_id: inst.obj_id,
            });
        }
        raw.insert(id, v);
    }
    super::json::write_json_bop_style(path, &raw)
}

// ---------------------------------------------------------------------------------------------
// scene_gt_info.json

/// Parses `scene_gt_info.json` bytes leniently.
pub fn parse_scene_gt_info(file: &Path, bytes: &[u8]) -> Result<Parsed<SceneGtInfo>, BopError> {
    parse_keyed(file, bytes, |id, v, problems| {
        let list: Vec<serde_json::Value> = match from_value(file, &id.to_string(), v) {
            Ok(l) => l,
            Err(e) => {
                problems.push(e);
                return None;
            }
        };
        let mut out = Vec::with_capacity(list.len());
        let mut bad = false;
        for (g, v) in list.into_iter().enumerate() {
            match from_value::<GtInfo>(file, &format!("{id}[{g}]"), v) {
                Ok(i) if !i.visib_fract.is_finite() => {
                    problems.push(field_err(
                        file,
                        format!("{id}[{g}].visib_fract"),
                        "not finite",
                    ));
                    bad = true;
                }
                Ok(i) => out.push(i),
                Err(e) => {
                    problems.push(e);
                    bad = true;
                }
            }
        }
        (!bad).then_some(out)
    })
}

/// Reads `scene_gt_info.json`, failing on the first problem.
pub fn read_scene_gt_info(path: &Path) -> Result<SceneGtInfo, BopError> {
    parse_scene_gt_info(path, &read_bytes(path)?)?.strict()
}

/// Writes `scene_gt_info.json` atomically in BOP style.
pub fn write_scene_gt_info(path: &Path, info: &SceneGtInfo) -> Result<(), BopError> {
    for (id, list) in info {
        for (g, i) in list.iter().enumerate() {
            if !i.visib_fract.is_finite() {
                return Err(field_err(
                    path,
                    format!("{id}[{g}].visib_fract"),
                    "not finite",
                ));
            }
        }
    }
    super::json::write_json_bop_style(path, info)
}

// ---------------------------------------------------------------------------------------------
// scene_gt_bico.json

/// Parses `scene_gt_bico.json` bytes leniently.
pub fn parse_scene_gt_bico(file: &Path, bytes: &[u8]) -> Result<Parsed<SceneBico>, BopError> {
    parse_keyed(file, bytes, |id, v, problems| {
        match from_value::<BicoTarget>(file, &id.to_string(), v) {
            Ok(b) => {
                let vals = [b.visib_range[0], b.visib_range[1], b.visib_fract];
                match check_finite(file, &format!("{id}"), &vals) {
                    Ok(()) => Some(b),
                    Err(e) => {
                        problems.push(e);
                        None
                    }
                }
            }
            Err(e) => {
                problems.push(e);
                None
            }
        }
    })
}

/// Reads `scene_gt_bico.json`, failing on the first problem.
pub fn read_scene_gt_bico(path: &Path) -> Result<SceneBico, BopError> {
    parse_scene_gt_bico(path, &read_bytes(path)?)?.strict()
}

/// Writes `scene_gt_bico.json` atomically in BOP style.
pub fn write_scene_gt_bico(path: &Path, bico: &SceneBico) -> Result<(), BopError> {
    super::json::write_json_bop_style(path, bico)
}

// ---------------------------------------------------------------------------------------------
// camera.json

/// Parses `camera.json` bytes and validates the intrinsics.
pub fn parse_camera_json(file: &Path, bytes: &[u8]) -> Result<CameraJson, BopError> {
    let bytes = sanitize_non_finite(bytes);
    let c: CameraJson = serde_json::from_slice(&bytes).map_err(|e| json_err(file, e))?;
    c.intrinsics()
        .map_err(|e| field_err(file, "fx/fy/cx/cy/width/height", e.to_string()))?;
    if !(c.depth_scale.is_finite() && c.depth_scale > 0.0) {
        return Err(field_err(
            file,
            "depth_scale",
            "must be finite and positive",
        ));
    }
    Ok(c)
}

/// Reads the dataset-level `camera.json`.
pub fn read_camera_json(path: &Path) -> Result<CameraJson, BopError> {
    parse_camera_json(path, &read_bytes(path)?)
}

/// Writes `camera.json` atomically (keys sorted, one line, as the toolkit writes it).
pub fn write_camera_json(path: &Path, cam: &CameraJson) -> Result<(), BopError> {
    super::json::write_json_bop_style(path, cam)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DMat3, DVec3};
    use proptest::prelude::*;

    fn rot(ax: f64, ay: f64, az: f64) -> DMat3 {
        DMat3::from_euler(glam::EulerRot::XYZ, ax, ay, az)
    }

    #[test]
    fn scene_camera_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene_camera.json");
        let mut m = SceneCameras::new();
        m.insert(
            3,
            SceneCamera {
                cam_k: [
                    572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0,
                ],
                depth_scale: 0.1,
                cam_w2c: None,
                view_level: None,
            },
        );
        m.insert(
            1144,
            SceneCamera {
                cam_k: [
                    1066.778, 0.0, 312.9869, 0.0, 1067.487, 241.3109, 0.0, 0.0, 1.0,
                ],
                depth_scale: 1.0,
                cam_w2c: Some(Pose::new(rot(0.1, 0.2, 0.3), DVec3::new(0.01, -0.2, 1.5))),
                view_level: Some(2),
            },
        );
        write_scene_camera(&p, &m).unwrap();
        let s = std::fs::read_to_string(&p).unwrap();
        assert!(
            s.starts_with("{\n  \"3\": {\"cam_K\": [572.4114, 0.0"),
            "{s}"
        );
        assert!(s.contains("\"cam_R_w2c\"") && s.contains("\"view_level\": 2"));
        let back = read_scene_camera(&p).unwrap();
        assert_eq!(back[&3], m[&3]);
        let (a, b) = (back[&1144].cam_w2c.unwrap(), m[&1144].cam_w2c.unwrap());
        assert_eq!(a.r, b.r);
        assert!((a.t - b.t).length() < 1e-15);
        assert_eq!(back[&1144].view_level, Some(2));
    }

    proptest! {
        #[test]
        fn scene_gt_round_trip(ax in -3.0f64..3.0, ay in -3.0f64..3.0, az in -3.0f64..3.0,
                               tx in -1.0f64..1.0, ty in -1.0f64..1.0, tz in 0.1f64..3.0,
                               id in 0u32..100_000, obj in 1u32..30) {
            let d = tempfile::tempdir().unwrap();
            let p = d.path().join("scene_gt.json");
            let pose = Pose::new(rot(ax, ay, az), DVec3::new(tx, ty, tz));
            let mut gt = SceneGt::new();
            gt.insert(id, vec![GtInstance { obj_id: obj, pose }, GtInstance { obj_id: 1, pose: Pose::IDENTITY }]);
            write_scene_gt(&p, &gt).unwrap();
            let back = read_scene_gt(&p).unwrap();
            let b = &back[&id];
            prop_assert_eq!(b.len(), 2);
            prop_assert_eq!(b[0].obj_id, obj);
            prop_assert_eq!(b[0].pose.r, pose.r);
            prop_assert!((b[0].pose.t - pose.t).length() < 1e-14);
            prop_assert_eq!(b[1].pose, Pose::IDENTITY);
        }
    }

    #[test]
    fn scene_gt_info_and_bico_and_camera_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene_gt_info.json");
        let mut info = SceneGtInfo::new();
        info.insert(
            0,
            vec![
                GtInfo {
                    bbox_obj: [331, 131, 64, 62],
                    bbox_visib: [331, 131, 64, 62],
                    px_count_all: 2286,
                    px_count_valid: 2282,
                    px_count_visib: 2243,
                    visib_fract: 0.9811898512685914,
                },
                GtInfo {
                    bbox_obj: GtInfo::NO_BBOX,
                    bbox_visib: GtInfo::NO_BBOX,
                    px_count_all: 10,
                    px_count_valid: 0,
                    px_count_visib: 0,
                    visib_fract: 0.0,
                },
            ],
        );
        write_scene_gt_info(&p, &info).unwrap();
        assert_eq!(read_scene_gt_info(&p).unwrap(), info);

        let p = d.path().join("scene_gt_bico.json");
        let mut b = SceneBico::new();
        b.insert(
            7,
            BicoTarget {
                target_gt_id: 2,
                visib_range: [0.3, 0.4],
                visib_fract: 0.3521,
            },
        );
        write_scene_gt_bico(&p, &b).unwrap();
        assert_eq!(read_scene_gt_bico(&p).unwrap(), b);

        let p = d.path().join("camera.json");
        let k = Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899, 640, 480).unwrap();
        let c = CameraJson::from_intrinsics(&k, 0.1);
        write_camera_json(&p, &c).unwrap();
        let back = read_camera_json(&p).unwrap();
        assert_eq!(back, c);
        assert_eq!(back.intrinsics().unwrap(), k);
    }

    #[test]
    fn nan_pose_names_file_and_field() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene_gt.json");
        let good = r#"{"cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,1000], "obj_id": 1}"#;
        let bad = r#"{"cam_R_m2c": [1,0,0,0,NaN,0,0,0,1], "cam_t_m2c": [0,0,1000], "obj_id": 5}"#;
        std::fs::write(
            &p,
            format!("{{\"867\": [{good}, {good}, {good}, {bad}], \"1\": [{good}]}}"),
        )
        .unwrap();
        let e = read_scene_gt(&p).unwrap_err().to_string();
        assert!(
            e.contains("scene_gt.json") && e.contains("867[3].cam_R_m2c"),
            "{e}"
        );
        // Lenient parse keeps the good frame and drops the bad one whole.
        let (parsed, _) = parse_scene_gt(&p, &std::fs::read(&p).unwrap()).unwrap();
        assert_eq!(parsed.value.keys().copied().collect::<Vec<_>>(), vec![1]);
        assert_eq!(parsed.problems.len(), 1);
    }

    #[test]
    fn nan_inside_string_is_not_rewritten() {
        let s = br#"{"a": "NaN Infinity \" NaN", "b": -Infinity}"#;
        let out = sanitize_non_finite(s);
        assert_eq!(
            std::str::from_utf8(&out).unwrap(),
            r#"{"a": "NaN Infinity \" NaN", "b": null}"#
        );
    }

    #[test]
    fn non_integer_key_names_file_and_key() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene_camera.json");
        std::fs::write(
            &p,
            r#"{"3a": {"cam_K": [1,0,1,0,1,1,0,0,1], "depth_scale": 1.0}}"#,
        )
        .unwrap();
        let e = read_scene_camera(&p).unwrap_err().to_string();
        assert!(e.contains("scene_camera.json") && e.contains("`3a`"), "{e}");
        assert!(parse_key(&p, "-1").is_err() && parse_key(&p, "").is_err());
        assert!(parse_key(&p, "+3").is_err() && parse_key(&p, "99999999999").is_err());
        assert_eq!(parse_key(&p, "1144").unwrap(), 1144);
    }

    #[test]
    fn non_orthonormal_rotation_is_counted_not_rejected() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene_gt.json");
        std::fs::write(
            &p,
            r#"{"5": [{"cam_R_m2c": [1.01,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,1], "obj_id": 2}]}"#,
        )
        .unwrap();
        let (gt, stats) = read_scene_gt_with_stats(&p).unwrap();
        assert_eq!(gt[&5][0].pose.r.x_axis.x, 1.01);
        assert_eq!(stats.non_orthonormal, 1);
        let (field, err, det) = stats.worst.unwrap();
        assert_eq!(field, "5[0].cam_R_m2c");
        assert!((err - 0.0201).abs() < 1e-12 && (det - 1.01).abs() < 1e-12);
    }

    #[test]
    fn malformed_and_missing_files_name_the_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene_gt_info.json");
        std::fs::write(&p, "{\"0\": [{\"bbox_obj\": [1,2,3]").unwrap();
        let e = read_scene_gt_info(&p).unwrap_err().to_string();
        assert!(
            e.contains("scene_gt_info.json") && e.contains("malformed"),
            "{e}"
        );
        let missing = d.path().join("nope/scene_gt.json");
        let e = read_scene_gt(&missing).unwrap_err().to_string();
        assert!(e.contains("nope/scene_gt.json"), "{e}");
        let p = d.path().join("camera.json");
        std::fs::write(
            &p,
            r#"{"cx": 1, "cy": 1, "fx": -5, "fy": 1, "width": 4, "height": 4}"#,
        )
        .unwrap();
        let e = read_camera_json(&p).unwrap_err().to_string();
        assert!(e.contains("camera.json") && e.contains("focal"), "{e}");
    }

    #[test]
    fn write_refuses_non_finite() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene_gt.json");
        let mut gt = SceneGt::new();
        gt.insert(
            2,
            vec![GtInstance {
                obj_id: 1,
                pose: Pose::new(DMat3::IDENTITY, DVec3::new(f64::NAN, 0.0, 1.0)),
            }],
        );
        let e = write_scene_gt(&p, &gt).unwrap_err().to_string();
        assert!(e.contains("2[0].cam_R_m2c"), "{e}");
        assert!(!p.exists());
    }
}
