//! A BOP instance → the network's inputs (docs/estimator.md §2): crop, chosen pixels, centred
//! points with normals, model points with normals and colours, loss points and targets, with
//! optional training augmentation; [`collate`] stacks samples into a [`Batch`].
//!
//! Metres everywhere; poses map model to camera. The mask is the instance's `mask_visib` (GT
//! masks stand in for a detector, as the paper's given segmentations). Every random choice
//! comes from the `seed` argument (one ChaCha8 stream, fixed draw order): same seed, same
//! sample. This module only reads the dataset; it never writes files and never panics on user
//! data: a missing file or field is a [`SampleError`] that names it.

pub mod augment;
pub mod batch;
pub mod crop;
pub mod models;

use std::path::PathBuf;

use glam::{DVec3, Vec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dataset::bop::{BopError, Dataset};
use crate::dataset::mesh::MeshError;
use crate::dataset::{DepthMap, Intrinsics, Pose};
use crate::geometry::{estimate_normals, NormalOrientation, NormalParams};
use crate::SolverError;

pub use augment::Augment;
pub use batch::{Batch, BatchError, BatchInputs};
pub use crop::{PixelBox, Window};
pub use models::{CachedModel, ModelCache};

/// ImageNet channel means (RGB, on the 0–1 scale).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations.
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// How the crop is taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CropMode {
    /// The reference: the box's sides rounded up to multiples of 40 px, native resolution (no
    /// resize), so crop sizes vary and batches hold one instance (or equal-size ones).
    Paper,
    /// A square around the box resized to s × s pixels (s a multiple of 8), so any instances
    /// can be batched.
    Fixed(u32),
}

/// How an instance is turned into network inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleConfig {
    /// Scene points N (wrap-padded when fewer valid pixels exist).
    pub n_points: usize,
    /// Model points M per sample.
    pub m_points: usize,
    /// Crop mode.
    pub crop: CropMode,
    /// Training augmentation; `None` at evaluation.
    pub augment: Option<Augment>,
    /// Fewer valid pixels (mask ∧ depth > 0) than this is [`SampleError::NoValidDepth`]
    /// (at least 1 is always required).
    pub min_valid_points: usize,
    /// Sign convention of the scene normals; a network must be run with the convention it
    /// was trained with (runs written before this setting read as
    /// [`SceneNormals::AsComputed`]).
    #[serde(default)]
    pub normals: SceneNormals,
}

/// How the sign of each estimated scene normal is chosen (docs/estimator.md §2.5 and
/// `docs/training.md`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneNormals {
    /// The reference's: no orientation step, the sign falls out of the eigenvector
    /// construction, so it flips with the surface's direction in the camera frame and the
    /// BCM-S normal target `R*ᵀ n` carries the same arbitrary sign.
    #[default]
    AsComputed,
    /// Every normal faces the camera (`n · (camera − p) ≥ 0`), as a visible surface's outward
    /// normal does: the input is a continuous function of the surface and the BCM-S normal
    /// target is the model's outward normal.
    TowardsCamera,
}

impl SceneNormals {
    /// The PCA normal orientation for points centred on `centroid` (camera-frame metres).
    pub fn orientation(self, centroid: DVec3) -> NormalOrientation {
        match self {
            SceneNormals::AsComputed => NormalOrientation::AsComputed,
            SceneNormals::TowardsCamera => NormalOrientation::TowardsViewpoint(-centroid.as_vec3()),
        }
    }
}

impl std::str::FromStr for SceneNormals {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "as_computed" | "as-computed" => Ok(SceneNormals::AsComputed),
            "towards_camera" | "towards-camera" => Ok(SceneNormals::TowardsCamera),
            _ => Err(format!(
                "scene normals `{s}`: expected towards_camera or as_computed"
            )),
        }
    }
}

/// Which instance: a (split, scene, image, gt_id) of a BOP dataset and its object.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct InstanceRef {
    /// Split folder name (`test`, `train_pbr`, ...).
    pub split: String,
    /// Scene id.
    pub scene: u32,
    /// Image id.
    pub im: u32,
    /// Index into `scene_gt[im]`.
    pub gt_id: usize,
    /// BOP object id.
    pub obj_id: u32,
}

impl std::fmt::Display for InstanceRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}/{:06} im {} gt {} (obj {})",
            self.split, self.scene, self.im, self.gt_id, self.obj_id
        )
    }
}

/// Errors of sampling and collating. Every variant names the file or the instance.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    /// Reading the dataset failed (the error names the file and field).
    #[error(transparent)]
    Bop(#[from] BopError),
    /// Loading a model mesh failed (names the file).
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// The dataset has no such split.
    #[error("{}: no split `{split}`", dataset.display())]
    NoSplit {
        /// Dataset root.
        dataset: PathBuf,
        /// Requested split.
        split: String,
    },
    /// The split has no such scene.
    #[error("{}: no scene {scene:06} in split `{split}`", dataset.display())]
    NoScene {
        /// Dataset root.
        dataset: PathBuf,
        /// Split.
        split: String,
        /// Scene id.
        scene: u32,
    },
    /// `gt_id` is not in `scene_gt.json`, or its obj_id differs from the reference's.
    #[error("{}: {inst}: no such ground-truth instance", file.display())]
    NoGt {
        /// The scene_gt.json file.
        file: PathBuf,
        /// The instance.
        inst: InstanceRef,
    },
    /// The instance has no `mask_visib` (nor `mask`) image.
    #[error("{}: missing mask for {inst}", file.display())]
    NoMask {
        /// The expected mask file.
        file: PathBuf,
        /// The instance.
        inst: InstanceRef,
    },
    /// No depth image, or fewer valid masked depth pixels than `min_valid_points` (training
    /// skips the instance, evaluation counts a failure).
    #[error("{inst}: {found} valid depth pixels inside the mask and crop, {need} needed")]
    NoValidDepth {
        /// The instance.
        inst: InstanceRef,
        /// Valid masked depth pixels found (0 without a depth image or mask pixels).
        found: usize,
        /// The minimum asked for.
        need: usize,
    },
    /// The object is not in the model cache.
    #[error("obj {obj_id} is not in the model cache")]
    UnknownObject {
        /// The object.
        obj_id: u32,
    },
    /// A model mesh has no triangle of non-zero area.
    #[error("model of obj {obj_id} has no surface to sample")]
    EmptyModel {
        /// The object.
        obj_id: u32,
    },
    /// Image and mask/depth sizes disagree.
    #[error("{}: {problem}", file.display())]
    Size {
        /// The offending file.
        file: PathBuf,
        /// What differs.
        problem: String,
    },
    /// The geometry (normals, k-d tree) failed.
    #[error("{inst}: {source}")]
    Geometry {
        /// The instance (or a description).
        inst: String,
        /// The error.
        #[source]
        source: SolverError,
    },
    /// Samples cannot be stacked: a field differs between them or a target is missing.
    #[error("collate: {0}")]
    Collate(String),
}

impl From<SolverError> for SampleError {
    fn from(source: SolverError) -> Self {
        SampleError::Geometry {
            inst: "model points".into(),
            source,
        }
    }
}

/// One instance ready for the network. Row-major vectors; metres.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceSample {
    /// The instance.
    pub inst: InstanceRef,
    /// Index of obj_id in the run's object list.
    pub class: usize,
    /// Crop height H (multiple of 8).
    pub height: usize,
    /// Crop width W (multiple of 8).
    pub width: usize,
    /// Normalised crop, [3, H, W] (x/255 then ImageNet mean/std).
    pub image: Vec<f32>,
    /// Crop pixel index of each scene point, [N] (< H·W).
    pub choose: Vec<i64>,
    /// Centred scene xyz + normal, [N, 6].
    pub scene_geo: Vec<f32>,
    /// c̄: the mean of the N points (duplicates included), metres, camera frame; add it back to
    /// translations.
    pub centroid: DVec3,
    /// CAD xyz + normal in the model frame, [M, 6].
    pub model_geo: Vec<f32>,
    /// CAD RGB in [0, 1], [M, 3].
    pub model_rgb: Vec<f32>,
    /// Loss points x_k in the model frame, [K, 3].
    pub loss_points: Vec<f32>,
    /// GT model→camera pose (un-centred, rotation verbatim), when the dataset has one.
    pub gt: Option<Pose>,
    /// The object is symmetric (ADD-S).
    pub symmetric: bool,
    /// The object's symmetry set, identity first (empty without symmetries; shared).
    pub symmetries: std::sync::Arc<Vec<crate::dataset::pose::Pose>>,
    /// The object's diameter, metres (for the 0.1 d thresholds).
    pub diameter: f64,
    /// Valid masked depth pixels before choosing N (after occluder pasting).
    pub valid_points: usize,
}

impl InstanceSample {
    /// Scene points N.
    pub fn n_points(&self) -> usize {
        self.choose.len()
    }

    /// Model points M.
    pub fn m_points(&self) -> usize {
        self.model_rgb.len() / 3
    }

    /// Loss points K.
    pub fn k_points(&self) -> usize {
        self.loss_points.len() / 3
    }
}

impl InstanceSample {
    /// A geometrically consistent synthetic instance, for tests and benchmarks: M CAD points
    /// on an ellipsoid of semi-axes (6, 4, 2.5) cm (model frame, outward normals, random
    /// colours); the N observed points are CAD points posed by `truth` (model→camera,
    /// metres), centred, with the posed normals; random image values and pixel indices.
    /// Same seed, same sample.
    pub fn synthetic(
        truth: &Pose,
        (height, width): (usize, usize),
        (n, m, k): (usize, usize, usize),
        seed: u64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let axes = Vec3::new(0.06, 0.04, 0.025);
        let model: Vec<(Vec3, Vec3)> = (0..m.max(1))
            .map(|_| {
                let d = Vec3::new(
                    augment::gauss(&mut rng),
                    augment::gauss(&mut rng),
                    augment::gauss(&mut rng),
                )
                .normalize_or(Vec3::X);
                let p = d * axes;
                let g = (p / (axes * axes)).normalize_or(Vec3::Z);
                (p, g)
            })
            .collect();
        let t32 = truth.to_f32();
        let posed: Vec<(DVec3, Vec3)> = (0..n)
            .map(|i| {
                let (p, g) = model[i % model.len()];
                (t32.apply(p).as_dvec3(), (t32.r * g).normalize_or(Vec3::Z))
            })
            .collect();
        let centroid = posed.iter().map(|p| p.0).sum::<DVec3>() / n.max(1) as f64;
        let mut scene_geo = Vec::with_capacity(n * 6);
        for (p, g) in &posed {
            let c = (*p - centroid).as_vec3();
            scene_geo.extend_from_slice(&[c.x, c.y, c.z, g.x, g.y, g.z]);
        }
        let hw = (height * width).max(1) as i64;
        let mut choose: Vec<i64> = (0..n).map(|_| rng.random_range(0..hw)).collect();
        choose.sort_unstable();
        Self {
            inst: InstanceRef {
                split: "synthetic".into(),
                scene: 0,
                im: 0,
                gt_id: 0,
                obj_id: 1,
            },
            class: 0,
            height,
            width,
            image: (0..3 * height * width)
                .map(|_| rng.random_range(-2.0f32..2.0))
                .collect(),
            choose,
            scene_geo,
            centroid,
            model_geo: model
                .iter()
                .flat_map(|(p, g)| [p.x, p.y, p.z, g.x, g.y, g.z])
                .collect(),
            model_rgb: (0..3 * model.len()).map(|_| rng.random::<f32>()).collect(),
            loss_points: (0..k)
                .flat_map(|i| {
                    let p = model[i % model.len()].0;
                    [p.x, p.y, p.z]
                })
                .collect(),
            gt: Some(*truth),
            symmetric: false,
            symmetries: std::sync::Arc::new(Vec::new()),
            diameter: 0.12,
            valid_points: n,
        }
    }
}

/// Every GT instance of `split` (scenes, images and gt_ids ascending), restricted to `obj_ids`
/// when given.
pub fn list_instances(
    ds: &Dataset,
    split: &str,
    obj_ids: Option<&[u32]>,
) -> Result<Vec<InstanceRef>, SampleError> {
    let sp = ds.split(split).ok_or_else(|| SampleError::NoSplit {
        dataset: ds.root().to_path_buf(),
        split: split.to_string(),
    })?;
    let mut out = Vec::new();
    for sc in sp.scenes() {
        for &im in sc.frame_ids()? {
            for (gt_id, g) in sc.gt(im)?.iter().enumerate() {
                if obj_ids.is_none_or(|ids| ids.contains(&g.obj_id)) {
                    out.push(InstanceRef {
                        split: split.to_string(),
                        scene: sc.id(),
                        im,
                        gt_id,
                        obj_id: g.obj_id,
                    });
                }
            }
        }
    }
    Ok(out)
}

/// A valid pixel: source coordinates, crop index, depth (m).
#[derive(Debug, Clone, Copy)]
struct ValidPixel {
    u: u32,
    v: u32,
    idx: usize,
    z: f32,
}

/// Bilinear sample of an interleaved RGB image at fractional (x, y); zero outside.
fn bilinear(rgb: &image::RgbImage, x: f32, y: f32) -> [f32; 3] {
    let (w, h) = (rgb.width() as i64, rgb.height() as i64);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let mut out = [0.0f32; 3];
    for (dy, wy) in [(0i64, 1.0 - fy), (1, fy)] {
        for (dx, wx) in [(0i64, 1.0 - fx), (1, fx)] {
            let (xi, yi) = (x0 as i64 + dx, y0 as i64 + dy);
            let wgt = wx * wy;
            if wgt == 0.0 || xi < 0 || yi < 0 || xi >= w || yi >= h {
                continue;
            }
            let p = rgb.get_pixel(xi as u32, yi as u32).0;
            for c in 0..3 {
                out[c] += wgt * p[c] as f32;
            }
        }
    }
    out
}

/// The crop as interleaved RGB on the 0–255 scale, [H·W·3], source pixels at `offset`.
fn crop_rgb(rgb: &image::RgbImage, win: &Window, offset: (f32, f32)) -> Vec<f32> {
    let mut out = Vec::with_capacity(win.out_h * win.out_w * 3);
    for r in 0..win.out_h {
        for c in 0..win.out_w {
            let (x, y) = win.source_of(r, c);
            let (x, y) = (x + offset.0, y + offset.1);
            let p = if win.is_identity_scale() {
                let (xi, yi) = (x.round() as i64, y.round() as i64);
                if xi < 0 || yi < 0 || xi >= rgb.width() as i64 || yi >= rgb.height() as i64 {
                    [0.0; 3]
                } else {
                    rgb.get_pixel(xi as u32, yi as u32).0.map(|v| v as f32)
                }
            } else {
                bilinear(rgb, x, y)
            };
            out.extend_from_slice(&p);
        }
    }
    out
}

/// Which crop pixels show the mask (nearest source pixel).
fn crop_mask(mask: &image::GrayImage, win: &Window) -> Vec<bool> {
    let mut out = Vec::with_capacity(win.out_h * win.out_w);
    for r in 0..win.out_h {
        for c in 0..win.out_w {
            let (x, y) = win.source_of(r, c);
            let (xi, yi) = (x.round() as i64, y.round() as i64);
            out.push(
                xi >= 0
                    && yi >= 0
                    && xi < mask.width() as i64
                    && yi < mask.height() as i64
                    && mask.get_pixel(xi as u32, yi as u32)[0] != 0,
            );
        }
    }
    out
}

/// Chooses N of `count` items: N uniformly without replacement in ascending order when
/// there are more, else the wrap padding 0, 1, …, count−1, 0, 1, … (docs/estimator.md §2.4).
pub fn choose_indices(count: usize, n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    if count == 0 {
        return Vec::new();
    }
    if count > n {
        let mut idx = rand::seq::index::sample(rng, count, n).into_vec();
        idx.sort_unstable();
        idx
    } else {
        (0..n).map(|i| i % count).collect()
    }
}

/// The files of one instance's frame, read and checked against the camera's size.
struct FrameData {
    k: Intrinsics,
    depth: DepthMap,
    mask: image::GrayImage,
    rgb: image::RgbImage,
    gt: Pose,
}

/// Reads `inst`'s ground-truth pose, intrinsics, depth, visible mask (else the amodal one) and
/// RGB, and checks that every image has the camera's size.
fn read_frame(
    ds: &Dataset,
    inst: &InstanceRef,
    cfg: &SampleConfig,
) -> Result<FrameData, SampleError> {
    let sc = ds
        .split(&inst.split)
        .ok_or_else(|| SampleError::NoSplit {
            dataset: ds.root().to_path_buf(),
            split: inst.split.clone(),
        })?
        .scene(inst.scene)
        .ok_or_else(|| SampleError::NoScene {
            dataset: ds.root().to_path_buf(),
            split: inst.split.clone(),
            scene: inst.scene,
        })?;
    let gts = sc.gt(inst.im)?;
    let gt = match gts.get(inst.gt_id) {
        Some(g) if g.obj_id == inst.obj_id => g.pose,
        _ => {
            return Err(SampleError::NoGt {
                file: sc.path().join("scene_gt.json"),
                inst: inst.clone(),
            })
        }
    };
    let k = sc.camera(inst.im)?;
    let Some(depth) = sc.depth(inst.im)? else {
        return Err(SampleError::NoValidDepth {
            inst: inst.clone(),
            found: 0,
            need: cfg.min_valid_points.max(1),
        });
    };
    let gt_id = inst.gt_id as u32;
    let mask = match sc.mask_visib(inst.im, gt_id)? {
        Some(m) => m,
        None => sc
            .mask(inst.im, gt_id)?
            .ok_or_else(|| SampleError::NoMask {
                file: sc
                    .path()
                    .join(format!("mask_visib/{:06}_{:06}.png", inst.im, gt_id)),
                inst: inst.clone(),
            })?,
    };
    let rgb = sc.rgb(inst.im)?;
    let (w, h) = (k.width, k.height);
    for (what, dims, file) in [
        ("depth", (depth.width, depth.height), sc.depth_path(inst.im)),
        (
            "mask",
            mask.dimensions(),
            sc.mask_visib_path(inst.im, gt_id),
        ),
        ("rgb", rgb.dimensions(), sc.rgb_path(inst.im)),
    ] {
        if dims != (w, h) {
            return Err(SampleError::Size {
                file: file.unwrap_or_else(|| sc.path().to_path_buf()),
                problem: format!("{what} is {}×{}, the camera {w}×{h}", dims.0, dims.1),
            });
        }
    }
    Ok(FrameData {
        k,
        depth,
        mask,
        rgb,
        gt,
    })
}

/// The valid pixels (inside the mask, finite positive depth) of the crop window, row-major.
fn valid_pixels(f: &FrameData, win: &crop::Window) -> Vec<ValidPixel> {
    let (w, h) = (f.k.width as i64, f.k.height as i64);
    let mut valid = Vec::new();
    let (v0, v1) = (win.top.max(0), (win.top + win.src_h).min(h));
    let (u0, u1) = (win.left.max(0), (win.left + win.src_w).min(w));
    for v in v0..v1 {
        for u in u0..u1 {
            let (uu, vv) = (u as u32, v as u32);
            if f.mask.get_pixel(uu, vv)[0] == 0 {
                continue;
            }
            let z = f.depth.get(uu, vv);
            if z.is_finite() && z > 0.0 {
                if let Some(idx) = win.index_of(u, v) {
                    valid.push(ValidPixel {
                        u: uu,
                        v: vv,
                        idx,
                        z,
                    });
                }
            }
        }
    }
    valid
}

/// The crop window from the mask's box (what a detector would give), jittered when
/// augmenting, and its valid pixels.
fn crop_window(
    f: &FrameData,
    inst: &InstanceRef,
    cfg: &SampleConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(crop::Window, Vec<ValidPixel>), SampleError> {
    let (w, h) = (f.k.width, f.k.height);
    let need = cfg.min_valid_points.max(1);
    let Some(box0) = crop::mask_box(f.mask.as_raw(), w as usize) else {
        return Err(SampleError::NoValidDepth {
            inst: inst.clone(),
            found: 0,
            need,
        });
    };
    let mut bbox = box0;
    if let Some(a) = &cfg.augment {
        bbox = augment::jitter_box(bbox, a.box_noise_px, rng);
    }
    let mut win = crop::window(&cfg.crop, bbox, w, h);
    let mut valid = valid_pixels(f, &win);
    if valid.len() < need && bbox != box0 {
        // The box noise pushed the window off a small object: an instance that is usable
        // without the noise is never thrown away (the same seed still gives the same sample).
        win = crop::window(&cfg.crop, box0, w, h);
        valid = valid_pixels(f, &win);
    }
    Ok((win, valid))
}

/// A random offset of up to half the image size, for pasting another part of the frame.
fn paste_offset(w: u32, h: u32, rng: &mut ChaCha8Rng) -> (f32, f32) {
    (
        rng.random_range(-(w as f32)..w as f32) * 0.5,
        rng.random_range(-(h as f32)..h as f32) * 0.5,
    )
}

/// The augmentations that edit the crop `img`: another part of the frame as background, a
/// pasted occluder (kept only if enough of the object stays visible; its pixels leave
/// `valid`), colour jitter and pixel noise.
fn augment_crop(
    f: &FrameData,
    win: &crop::Window,
    a: &Augment,
    need: usize,
    img: &mut [f32],
    valid: &mut Vec<ValidPixel>,
    rng: &mut ChaCha8Rng,
) {
    let (w, h) = (f.k.width, f.k.height);
    if rng.random::<f32>() < a.background_prob {
        let mask_c = crop_mask(&f.mask, win);
        let off = paste_offset(w, h, rng);
        let other = crop_rgb(&f.rgb, win, off);
        for (i, &m) in mask_c.iter().enumerate() {
            if !m {
                img[3 * i..3 * i + 3].copy_from_slice(&other[3 * i..3 * i + 3]);
            }
        }
    }
    if rng.random::<f32>() < a.occluder_prob {
        let rect = augment::occluder_rect(win.out_h, win.out_w, a.occluder_max_fraction, rng);
        let off = paste_offset(w, h, rng);
        let kept: Vec<ValidPixel> = valid
            .iter()
            .copied()
            .filter(|p| !rect.contains(p.idx / win.out_w, p.idx % win.out_w))
            .collect();
        // As the reference: keep the occluder only if enough of the object stays visible.
        if kept.len() >= need {
            let other = crop_rgb(&f.rgb, win, off);
            for r in rect.r0..rect.r1 {
                for c in rect.c0..rect.c1 {
                    let i = r * win.out_w + c;
                    img[3 * i..3 * i + 3].copy_from_slice(&other[3 * i..3 * i + 3]);
                }
            }
            *valid = kept;
        }
    }
    augment::colour_jitter(img, a, rng);
    augment::pixel_noise(img, a.pixel_noise, rng);
}

/// N of the valid pixels back-projected with the full-image intrinsics (noised when
/// augmenting) and centred: their centroid, the [N, 6] xyz + normal rows and the crop indices.
fn scene_points(
    f: &FrameData,
    valid: &[ValidPixel],
    inst: &InstanceRef,
    cfg: &SampleConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(DVec3, Vec<f32>, Vec<i64>), SampleError> {
    let chosen = choose_indices(valid.len(), cfg.n_points, rng);
    let mut pts: Vec<DVec3> = chosen
        .iter()
        .map(|&i| {
            let p = valid[i];
            f.k.back_project(p.u as f64, p.v as f64, p.z as f64)
        })
        .collect();
    if let Some(a) = &cfg.augment {
        if a.point_noise_m > 0.0 {
            for p in &mut pts {
                let s = a.point_noise_m as f64;
                *p += DVec3::new(
                    augment::gauss(rng) as f64,
                    augment::gauss(rng) as f64,
                    augment::gauss(rng) as f64,
                ) * s;
            }
        }
    }
    let centroid = pts.iter().copied().sum::<DVec3>() / pts.len() as f64;
    let centred: Vec<Vec3> = pts.iter().map(|p| (*p - centroid).as_vec3()).collect();
    let params = NormalParams {
        orientation: cfg.normals.orientation(centroid),
        ..NormalParams::default()
    };
    let normals = estimate_normals(&centred, &params).map_err(|source| SampleError::Geometry {
        inst: inst.to_string(),
        source,
    })?;
    let mut scene_geo = Vec::with_capacity(centred.len() * 6);
    for (p, n) in centred.iter().zip(&normals.normals) {
        scene_geo.extend_from_slice(&[p.x, p.y, p.z, n.x, n.y, n.z]);
    }
    let choose: Vec<i64> = chosen.iter().map(|&i| valid[i].idx as i64).collect();
    Ok((centroid, scene_geo, choose))
}

/// M model points drawn from the pool without replacement: the [M, 6] xyz + normal rows and
/// the [M, 3] colours.
fn model_points(model: &CachedModel, m: usize, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
    let mi = choose_indices(model.points.len(), m, rng);
    let mut model_geo = Vec::with_capacity(m * 6);
    let mut model_rgb = Vec::with_capacity(m * 3);
    for &i in &mi {
        let (p, n) = (model.points[i], model.normals[i]);
        model_geo.extend_from_slice(&[p.x, p.y, p.z, n.x, n.y, n.z]);
        model_rgb.extend_from_slice(&model.colours[i]);
    }
    (model_geo, model_rgb)
}

/// Builds the network inputs of `inst` (class index `class`) with `cfg`, drawing every random
/// choice from `seed`. See the module docs; errors name the file or the instance.
pub fn sample_instance(
    ds: &Dataset,
    inst: &InstanceRef,
    class: usize,
    models: &ModelCache,
    cfg: &SampleConfig,
    seed: u64,
) -> Result<InstanceSample, SampleError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let model = models.get(inst.obj_id).ok_or(SampleError::UnknownObject {
        obj_id: inst.obj_id,
    })?;
    let frame = read_frame(ds, inst, cfg)?;
    let need = cfg.min_valid_points.max(1);
    let (win, mut valid) = crop_window(&frame, inst, cfg, &mut rng)?;
    let mut img = crop_rgb(&frame.rgb, &win, (0.0, 0.0));
    if let Some(a) = &cfg.augment {
        augment_crop(&frame, &win, a, need, &mut img, &mut valid, &mut rng);
    }
    if valid.len() < need {
        return Err(SampleError::NoValidDepth {
            inst: inst.clone(),
            found: valid.len(),
            need,
        });
    }
    let (centroid, scene_geo, choose) = scene_points(&frame, &valid, inst, cfg, &mut rng)?;
    let (model_geo, model_rgb) = model_points(model, cfg.m_points, &mut rng);
    let loss_points: Vec<f32> = model
        .loss_points
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();

    Ok(InstanceSample {
        inst: inst.clone(),
        class,
        height: win.out_h,
        width: win.out_w,
        image: normalise(&img, win.out_h, win.out_w),
        choose,
        scene_geo,
        centroid,
        model_geo,
        model_rgb,
        loss_points,
        gt: Some(frame.gt),
        symmetric: model.symmetric,
        symmetries: model.symmetries.clone(),
        diameter: model.diameter,
        valid_points: valid.len(),
    })
}

/// Interleaved 0–255 RGB [H·W·3] → planar [3, H, W], x/255 then ImageNet mean/std.
///
/// Samples always carry this scale. The reference skips the /255 (its inputs reach ≈ 1136,
/// docs/estimator.md §2.8): a network whose `ImageConfig::input_scale` is `Reference` (the default of new
/// configurations) maps this crop to that range itself, exactly; older checkpoints (`Unit`)
/// take it as it is.
pub fn normalise(rgb: &[f32], h: usize, w: usize) -> Vec<f32> {
    let hw = h * w;
    let mut out = vec![0.0f32; 3 * hw];
    for i in 0..hw {
        for c in 0..3 {
            out[c * hw + i] = (rgb[3 * i + c] / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
        }
    }
    out
}

/// Stacks samples of equal crop size and equal N, M, K into a [`Batch`] (B = number of
/// samples). Targets: R* row-major (projected to SO(3) when the file's rotation is not
/// orthonormal) and t* − c̄ (the centred frame Batch expects); `adds` is false for every
/// instance (the trainer sets it for symmetric objects from epoch 1).
pub fn collate(samples: &[InstanceSample]) -> Result<Batch, SampleError> {
    let first = samples
        .first()
        .ok_or_else(|| SampleError::Collate("no samples".into()))?;
    let (h, w, n, m, k) = (
        first.height,
        first.width,
        first.n_points(),
        first.m_points(),
        first.k_points(),
    );
    let b = samples.len();
    let mut batch = Batch {
        batch: b,
        height: h,
        width: w,
        n_points: n,
        m_points: m,
        k_points: k,
        image: Vec::with_capacity(b * 3 * h * w),
        choose: Vec::with_capacity(b * n),
        scene_geo: Vec::with_capacity(b * n * 6),
        model_geo: Vec::with_capacity(b * m * 6),
        model_rgb: Vec::with_capacity(b * m * 3),
        loss_points: Vec::with_capacity(b * k * 3),
        gt_rot: Vec::with_capacity(b * 9),
        gt_trans: Vec::with_capacity(b * 3),
        classes: Vec::with_capacity(b),
        adds: vec![false; b],
        symmetries: Vec::with_capacity(b),
    };
    for s in samples {
        let dims = (s.height, s.width, s.n_points(), s.m_points(), s.k_points());
        if dims != (h, w, n, m, k) {
            return Err(SampleError::Collate(format!(
                "{}: (H, W, N, M, K) = {dims:?}, first sample {:?}",
                s.inst,
                (h, w, n, m, k)
            )));
        }
        let gt =
            s.gt.ok_or_else(|| SampleError::Collate(format!("{}: no ground truth", s.inst)))?;
        let r = if gt.orthonormality_error() > 1e-6 {
            gt.projected().map(|p| p.r).unwrap_or(gt.r)
        } else {
            gt.r
        };
        let rows = crate::dataset::pose::mat3_to_row_major(&r);
        batch.gt_rot.extend(rows.iter().map(|&v| v as f32));
        let t = gt.t - s.centroid;
        batch
            .gt_trans
            .extend_from_slice(&[t.x as f32, t.y as f32, t.z as f32]);
        batch.image.extend_from_slice(&s.image);
        batch.choose.extend_from_slice(&s.choose);
        batch.scene_geo.extend_from_slice(&s.scene_geo);
        batch.model_geo.extend_from_slice(&s.model_geo);
        batch.model_rgb.extend_from_slice(&s.model_rgb);
        batch.loss_points.extend_from_slice(&s.loss_points);
        batch.classes.push(s.class as i64);
        batch.symmetries.push(s.symmetries.clone());
    }
    batch
        .validate()
        .map_err(|e| SampleError::Collate(e.to_string()))?;
    Ok(batch)
}

#[cfg(test)]
pub(crate) mod tests;
