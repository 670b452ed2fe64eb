//! The depth-hole and truncation sweeps: copies of clean test scenes in which one thing is
//! degraded and everything else (the poses, the other images) is the source's.
//!
//! - **Holes**: each level drops a fraction of every instance's valid visible depth pixels (no
//!   reading, as a real sensor gives on specular, dark or thin parts), as random pixels or as
//!   contiguous blobs. The visible fraction stays the source's: a missing reading does not hide
//!   the object (the BOP toolkit's `bop19` visibility counts pixels without depth as visible);
//!   `px_count_valid` is recounted. The measured dropped fraction of every level is written to
//!   `holes_quality.json`.
//! - **Truncation**: every frame of one-object scenes is shifted in the image until the part of
//!   the object left inside the border falls in the frame's visible-fraction bin. The principal
//!   point moves by the same shift, so the pose and the pinhole projection stay exact (the frame
//!   is what a camera with that principal point renders); uncovered pixels are black with no
//!   depth. `scene_gt_info.json` is recomputed (`px_count_all` is the full silhouette, so the
//!   visible fraction falls with what the border cuts), and `truncation.json` records each
//!   frame's bin, shift and realised visible fraction.
//!
//! Units: fractions in [0, 1], shifts in pixels; masks are 0 / 255.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use bico_dataset::bop::scene::{read_scene_camera, write_scene_camera, write_scene_gt_info};
use bico_dataset::bop::{self, images, Dataset, GtInfo};
use image::{GrayImage, RgbImage};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use super::masks::SOURCE_SPLIT;
use super::masks::{link_tree, start_derived};
use super::recipe::{derive_seed, HoleKind, HoleSweep};

/// File of a hole sweep's dataset folder with the measured dropped fractions.
pub const HOLES_FILE: &str = "holes_quality.json";
/// File of the truncation dataset folder with every frame's bin and shift.
pub const TRUNCATION_FILE: &str = "truncation.json";

/// A hole sweep's split of level `k`.
pub fn holes_split(k: usize) -> String {
    format!("test_holes{k}")
}

/// One level of a hole sweep as measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoleLevel {
    /// The requested fraction.
    pub level: f64,
    /// Its split.
    pub split: String,
    /// Mean dropped fraction of the valid visible depth pixels over the instances with any.
    pub mean_dropped: Option<f64>,
    /// Largest |dropped − level| over those instances.
    pub max_deviation: Option<f64>,
    /// Instances measured.
    pub instances: usize,
}

/// `holes_quality.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoleQuality {
    /// The kind.
    pub kind: HoleKind,
    /// Every level, in recipe order.
    pub levels: Vec<HoleLevel>,
}

/// Reads `dir/holes_quality.json`.
pub fn read_holes_quality(dir: &Path) -> anyhow::Result<HoleQuality> {
    read_json(&dir.join(HOLES_FILE))
}

fn read_json<T: serde::de::DeserializeOwned>(f: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", f.display()))
}

fn write_json<T: Serialize>(f: &Path, v: &T) -> anyhow::Result<()> {
    bico_dataset::io::write_atomic(f, serde_json::to_string_pretty(v)?.as_bytes())
        .with_context(|| format!("writing {}", f.display()))
}

/// The order in which the pixels `px` (row-major indices into a `w`-wide image, all valid) are
/// dropped: dropping the first `n` drops `n` pixels, and a higher level drops a superset of a
/// lower one (the same seed gives the same order). `random`: a uniform permutation. `blobs`:
/// breadth-first regions over 4-neighbours within `px`, each of about a tenth of the pixels,
/// grown from uniformly drawn seeds.
pub fn drop_order(px: &[usize], w: usize, kind: HoleKind, seed: u64) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    match kind {
        HoleKind::Random => {
            let mut v = px.to_vec();
            for i in 0..v.len() {
                let j = rng.random_range(i..v.len());
                v.swap(i, j);
            }
            v
        }
        HoleKind::Blobs => {
            let set: std::collections::HashSet<usize> = px.iter().copied().collect();
            let mut taken = std::collections::HashSet::with_capacity(px.len());
            let blob = px.len().div_ceil(10).max(1);
            let mut pool = px.to_vec();
            let mut order = Vec::with_capacity(px.len());
            while order.len() < px.len() {
                // A seed among the pixels not yet taken (swap-remove the taken ones lazily).
                let s = loop {
                    let j = rng.random_range(0..pool.len());
                    let p = pool.swap_remove(j);
                    if !taken.contains(&p) {
                        break p;
                    }
                };
                let mut queue = std::collections::VecDeque::from([s]);
                taken.insert(s);
                let mut grown = 0;
                while let Some(p) = queue.pop_front() {
                    order.push(p);
                    grown += 1;
                    if grown >= blob {
                        // Whatever is queued goes back to the pool for later blobs.
                        for q in queue.drain(..) {
                            taken.remove(&q);
                        }
                        break;
                    }
                    let (x, y) = (p % w, p / w);
                    let mut nb = [None; 4];
                    if x > 0 {
                        nb[0] = Some(p - 1);
                    }
                    nb[1] = Some(p + 1).filter(|_| x + 1 < w);
                    if y > 0 {
                        nb[2] = Some(p - w);
                    }
                    nb[3] = Some(p + w);
                    for q in nb.into_iter().flatten() {
                        if set.contains(&q) && taken.insert(q) {
                            queue.push_back(q);
                        }
                    }
                }
            }
            order
        }
    }
}

/// Builds hole sweep `sw` into `dst` from the clean test scenes of dataset `src`: one split per
/// level whose `depth/` has the holes, `scene_gt_info.json` with `px_count_valid` recounted, and
/// `holes_quality.json`. `dst` is rebuilt from scratch.
pub fn build_holes(
    src: &Path,
    dst: &Path,
    sw: &HoleSweep,
    seed: u64,
) -> anyhow::Result<HoleQuality> {
    let ds = start_derived(src, dst)?;
    let sp = ds.split(SOURCE_SPLIT).expect("checked by start_derived");
    let levels = sw.levels();
    let mut measured: Vec<Vec<f64>> = vec![Vec::new(); levels.len()];
    for scene in sp.scenes() {
        let outs: Vec<PathBuf> = (0..levels.len())
            .map(|k| dst.join(holes_split(k)).join(format!("{:06}", scene.id())))
            .collect();
        for o in &outs {
            link_tree(scene.path(), o, &["depth"])?;
        }
        let mut infos: Vec<bop::SceneGtInfo> = vec![Default::default(); levels.len()];
        for &im in scene.frame_ids()? {
            let cam = scene.scene_camera(im)?;
            let Some(depth) = scene.depth(im)? else {
                bail!(
                    "{}: frame {im} has no depth image (the hole sweeps need depth)",
                    scene.path().display()
                );
            };
            let w = depth.width as usize;
            let info = scene
                .gt_info(im)?
                .map(<[GtInfo]>::to_vec)
                .unwrap_or_default();
            // Every instance's valid visible pixels and their drop order.
            let mut orders = Vec::new();
            for gt_id in 0..scene.gt(im)?.len() as u32 {
                let Some(m) = scene.mask_visib(im, gt_id)? else {
                    continue;
                };
                let px: Vec<usize> = m
                    .as_raw()
                    .iter()
                    .enumerate()
                    .filter(|&(i, &v)| v != 0 && depth.data[i] > 0.0)
                    .map(|(i, _)| i)
                    .collect();
                let key = format!("{}/{im}/{gt_id}", scene.id());
                let order = drop_order(&px, w, sw.kind, derive_seed(seed, &key));
                let visib = info.get(gt_id as usize).map(|i| i.visib_fract);
                orders.push((gt_id as usize, order, visib));
            }
            for (k, &level) in levels.iter().enumerate() {
                let mut d = depth.clone();
                let mut frame_info = info.clone();
                for (gt, order, visib) in &orders {
                    let n = (level * order.len() as f64).round() as usize;
                    for &p in &order[..n] {
                        d.data[p] = 0.0;
                    }
                    if visib.is_some_and(|v| v >= 0.1) && !order.is_empty() {
                        let f = n as f64 / order.len() as f64;
                        measured[k].push(f);
                    }
                    if let Some(i) = frame_info.get_mut(*gt) {
                        i.px_count_valid = i.px_count_valid.saturating_sub(n as u64);
                    }
                }
                let file = outs[k].join("depth").join(format!("{im:06}.png"));
                images::write_depth(&file, &d, cam.depth_scale)
                    .with_context(|| format!("writing {}", file.display()))?;
                infos[k].insert(im, frame_info);
            }
        }
        if scene.has_gt_info()? {
            for (k, o) in outs.iter().enumerate() {
                let f = o.join("scene_gt_info.json");
                write_scene_gt_info(&f, &infos[k])
                    .with_context(|| format!("writing {}", f.display()))?;
            }
        }
    }
    let q = HoleQuality {
        kind: sw.kind,
        levels: levels
            .iter()
            .enumerate()
            .map(|(k, &level)| {
                let m = &measured[k];
                HoleLevel {
                    level,
                    split: holes_split(k),
                    mean_dropped: (!m.is_empty()).then(|| m.iter().sum::<f64>() / m.len() as f64),
                    max_deviation: m.iter().map(|f| (f - level).abs()).reduce(f64::max),
                    instances: m.len(),
                }
            })
            .collect(),
    };
    write_json(&dst.join(HOLES_FILE), &q)?;
    Ok(q)
}

/// One truncated frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruncatedFrame {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// The target's gt_id.
    pub gt_id: u32,
    /// The bin the frame aimed at.
    pub bin: [f64; 2],
    /// The image shift, pixels (content and principal point move by it).
    pub shift_px: [i64; 2],
    /// The source frame's visible fraction (no border cut).
    pub source_visib_fract: f64,
    /// The realised visible fraction.
    pub visib_fract: f64,
}

/// `truncation.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruncationRecord {
    /// Every frame, in order.
    pub frames: Vec<TruncatedFrame>,
    /// Frames whose realised fraction fell in their bin.
    pub in_bin: usize,
}

/// Moves image content by `(dx, dy)`: `out(x, y) = img(x − dx, y − dy)`, `fill` where that
/// falls outside.
fn shift_pixels<T: Copy>(src: &[T], w: usize, h: usize, ch: usize, d: [i64; 2], fill: T) -> Vec<T> {
    let mut out = vec![fill; src.len()];
    for y in 0..h as i64 {
        let sy = y - d[1];
        if sy < 0 || sy >= h as i64 {
            continue;
        }
        for x in 0..w as i64 {
            let sx = x - d[0];
            if sx < 0 || sx >= w as i64 {
                continue;
            }
            let (o, s) = (
                (y as usize * w + x as usize) * ch,
                (sy as usize * w + sx as usize) * ch,
            );
            out[o..o + ch].copy_from_slice(&src[s..s + ch]);
        }
    }
    out
}

fn shift_mask(m: &GrayImage, d: [i64; 2]) -> GrayImage {
    let (w, h) = (m.width() as usize, m.height() as usize);
    GrayImage::from_raw(
        m.width(),
        m.height(),
        shift_pixels(m.as_raw(), w, h, 1, d, 0),
    )
    .expect("same size")
}

/// The on pixels of mask `m` (width `w`, height `h`) still inside the image after a shift of `s`
/// pixels along `dir` (0: +x, 1: −x, 2: +y, 3: −y).
fn inside_after(on: &[(i64, i64)], w: i64, h: i64, dir: u32, s: i64) -> usize {
    on.iter()
        .filter(|&&(x, y)| match dir {
            0 => x + s < w,
            1 => x - s >= 0,
            2 => y + s < h,
            _ => y - s >= 0,
        })
        .count()
}

/// The smallest shift along `dir` leaving at most `goal` of the pixels `on` inside the image
/// (the count is monotone in the shift).
fn smallest_shift(on: &[(i64, i64)], w: i64, h: i64, dir: u32, goal: f64) -> i64 {
    let (mut lo, mut hi) = (0i64, if dir < 2 { w } else { h });
    while lo < hi {
        let mid = (lo + hi) / 2;
        if (inside_after(on, w, h, dir, mid) as f64) <= goal {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    lo
}

fn shift_vec(dir: u32, s: i64) -> [i64; 2] {
    match dir {
        0 => [s, 0],
        1 => [-s, 0],
        2 => [0, s],
        _ => [0, -s],
    }
}

/// The `[x, y, w, h]` box of a mask's on pixels, or [`GtInfo::NO_BBOX`].
fn bbox(m: &GrayImage) -> [i32; 4] {
    let (mut x0, mut y0, mut x1, mut y1) = (i32::MAX, i32::MAX, -1, -1);
    for (x, y, p) in m.enumerate_pixels() {
        if p.0[0] != 0 {
            x0 = x0.min(x as i32);
            y0 = y0.min(y as i32);
            x1 = x1.max(x as i32);
            y1 = y1.max(y as i32);
        }
    }
    if x1 < 0 {
        GtInfo::NO_BBOX
    } else {
        [x0, y0, x1 - x0 + 1, y1 - y0 + 1]
    }
}

/// Builds the truncation sweep into `dst` (split `test`) from the one-object test scenes of
/// dataset `src`: frame k (in scene and image order) aims at bin `k mod bins.len()`, a target
/// fraction drawn uniformly in the bin, a direction drawn from the four image axes, and the
/// smallest shift whose in-image part of the target's visible mask is at most that fraction of
/// its full silhouette. `dst` is rebuilt from scratch.
pub fn build_truncation(
    src: &Path,
    dst: &Path,
    bins: &[[f64; 2]],
    seed: u64,
) -> anyhow::Result<TruncationRecord> {
    if bins.is_empty() {
        bail!("truncation: no bins");
    }
    let ds = start_derived(src, dst)?;
    let sp = ds.split(SOURCE_SPLIT).expect("checked by start_derived");
    let mut frames = Vec::new();
    let mut k = 0usize;
    for scene in sp.scenes() {
        let out = dst.join(SOURCE_SPLIT).join(format!("{:06}", scene.id()));
        link_tree(scene.path(), &out, &["rgb", "depth", "mask", "mask_visib"])?;
        let mut cams = read_scene_camera(&scene.path().join("scene_camera.json"))?;
        let mut infos: bop::SceneGtInfo = Default::default();
        for &im in scene.frame_ids()? {
            let bin = bins[k % bins.len()];
            k += 1;
            let mut rng =
                ChaCha8Rng::seed_from_u64(derive_seed(seed, &format!("{}/{im}", scene.id())));
            let info = scene
                .gt_info(im)?
                .map(<[GtInfo]>::to_vec)
                .with_context(|| format!("{}: no scene_gt_info.json", scene.path().display()))?;
            let n_gt = scene.gt(im)?.len();
            // The target: the instance with the most visible pixels.
            let Some(target) =
                (0..n_gt).max_by_key(|&g| info.get(g).map_or(0, |i| i.px_count_visib))
            else {
                continue;
            };
            let mv = scene.mask_visib(im, target as u32)?.with_context(|| {
                format!("{}: frame {im} has no visible mask", scene.path().display())
            })?;
            let (w, h) = (mv.width() as i64, mv.height() as i64);
            let on: Vec<(i64, i64)> = mv
                .enumerate_pixels()
                .filter(|p| p.2 .0[0] != 0)
                .map(|p| (p.0 as i64, p.1 as i64))
                .collect();
            let all = info[target].px_count_all.max(1) as f64;
            // A goal inside the bin's middle 80 %, then the shift whose in-image fraction is
            // nearest it among those in the bin, trying the drawn direction first.
            let u = 0.1 + 0.8 * rng.random::<f64>();
            let goal = bin[0] + u * (bin[1] - bin[0]);
            let first = rng.random_range(0..4u32);
            let d = (0..4u32)
                .map(|i| (first + i) % 4)
                .find_map(|dir| {
                    let s = smallest_shift(&on, w, h, dir, goal * all);
                    [s, s - 1]
                        .into_iter()
                        .filter(|&s| s >= 0)
                        .map(|s| (s, inside_after(&on, w, h, dir, s) as f64 / all))
                        .filter(|&(_, f)| super::score::BinFilter::Visib(bin).contains(Some(f)))
                        .min_by(|a, b| (a.1 - goal).abs().total_cmp(&(b.1 - goal).abs()))
                        .map(|(s, _)| shift_vec(dir, s))
                })
                // No shift lands in the bin (a silhouette coarser than the bin): the drawn
                // direction's nearest, recorded as out of its bin.
                .unwrap_or_else(|| shift_vec(first, smallest_shift(&on, w, h, first, goal * all)));
            // Images.
            let rgb = scene.rgb(im)?;
            let shifted = RgbImage::from_raw(
                rgb.width(),
                rgb.height(),
                shift_pixels(rgb.as_raw(), w as usize, h as usize, 3, d, 0),
            )
            .expect("same size");
            let rgb_src = scene.rgb_path(im).context("no rgb path")?;
            let rgb_dst = out
                .join("rgb")
                .join(rgb_src.file_name().context("rgb file name")?);
            if rgb_src.extension().is_some_and(|e| e == "png") {
                images::write_rgb_png(&rgb_dst, &shifted)?;
            } else {
                images::write_rgb_jpeg(&rgb_dst, &shifted, 95)?;
            }
            let depth = scene.depth(im)?;
            let cam = cams
                .get_mut(&im)
                .with_context(|| format!("{}: frame {im} has no camera", scene.path().display()))?;
            let depth_shifted = depth.map(|dm| bico_dataset::DepthMap {
                width: dm.width,
                height: dm.height,
                data: shift_pixels(&dm.data, w as usize, h as usize, 1, d, 0.0),
            });
            if let Some(dm) = &depth_shifted {
                let f = out.join("depth").join(format!("{im:06}.png"));
                images::write_depth(&f, dm, cam.depth_scale)?;
            }
            cam.cam_k[2] += d[0] as f64;
            cam.cam_k[5] += d[1] as f64;
            let mut frame_info = info.clone();
            for (g, gi) in frame_info.iter_mut().enumerate().take(n_gt) {
                if let Some(m) = scene.mask(im, g as u32)? {
                    let m = shift_mask(&m, d);
                    gi.px_count_valid = match &depth_shifted {
                        Some(dm) => m
                            .as_raw()
                            .iter()
                            .zip(&dm.data)
                            .filter(|(&p, &z)| p != 0 && z > 0.0)
                            .count() as u64,
                        None => gi.px_count_valid,
                    };
                    images::write_mask(&out.join("mask").join(format!("{im:06}_{g:06}.png")), &m)?;
                }
                if let Some(m) = scene.mask_visib(im, g as u32)? {
                    let m = shift_mask(&m, d);
                    gi.px_count_visib = m.as_raw().iter().filter(|&&p| p != 0).count() as u64;
                    gi.bbox_visib = bbox(&m);
                    gi.visib_fract = if gi.px_count_all > 0 {
                        gi.px_count_visib as f64 / gi.px_count_all as f64
                    } else {
                        0.0
                    };
                    images::write_mask(
                        &out.join("mask_visib").join(format!("{im:06}_{g:06}.png")),
                        &m,
                    )?;
                }
                if gi.bbox_obj != GtInfo::NO_BBOX {
                    gi.bbox_obj[0] += d[0] as i32;
                    gi.bbox_obj[1] += d[1] as i32;
                }
            }
            frames.push(TruncatedFrame {
                scene_id: scene.id(),
                im_id: im,
                gt_id: target as u32,
                bin,
                shift_px: d,
                source_visib_fract: info[target].visib_fract,
                visib_fract: frame_info[target].visib_fract,
            });
            infos.insert(im, frame_info);
        }
        let f = out.join("scene_camera.json");
        write_scene_camera(&f, &cams).with_context(|| format!("writing {}", f.display()))?;
        let f = out.join("scene_gt_info.json");
        write_scene_gt_info(&f, &infos).with_context(|| format!("writing {}", f.display()))?;
    }
    let in_bin = frames
        .iter()
        .filter(|f| super::score::BinFilter::Visib(f.bin).contains(Some(f.visib_fract)))
        .count();
    let rec = TruncationRecord { frames, in_bin };
    write_json(&dst.join(TRUNCATION_FILE), &rec)?;
    Ok(rec)
}

/// File of a noise or distance sweep's dataset folder with what each level does to the objects.
pub const NOISE_FILE: &str = "noise_quality.json";

/// What one level of a noise sweep did to the objects' pixels, measured against the same frames'
/// clean level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseLevel {
    /// The split.
    pub split: String,
    /// Root-mean-square depth change over the visible object pixels valid at both levels, mm
    /// (dominated by the few large changes at silhouettes and grazing angles).
    pub depth_rms_mm: Option<f64>,
    /// Robust standard deviation of that change, 1.4826 × its median absolute value, mm: the
    /// noise on the object's surface.
    #[serde(default)]
    pub depth_sigma_mm: Option<f64>,
    /// Fraction of the visible object pixels valid when clean that lost their reading.
    pub depth_lost: Option<f64>,
    /// Root-mean-square RGB change over the visible object pixels, 8-bit grey levels.
    pub rgb_rms: Option<f64>,
    /// Mean depth of the visible object pixels (clean), metres.
    pub mean_depth_m: Option<f64>,
}

/// `noise_quality.json`: one entry per measured split.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct NoiseQuality {
    /// The levels.
    pub levels: Vec<NoiseLevel>,
}

/// Reads `dir/noise_quality.json`.
pub fn read_noise_quality(dir: &Path) -> anyhow::Result<NoiseQuality> {
    read_json(&dir.join(NOISE_FILE))
}

/// Measures every split of `splits` of dataset `dir` against its `clean` split (the same frames)
/// over the visible object pixels, and writes `dir/noise_quality.json`.
pub fn measure_noise(dir: &Path, clean: &str, splits: &[String]) -> anyhow::Result<NoiseQuality> {
    let ds = Dataset::open(dir).with_context(|| format!("opening {}", dir.display()))?;
    let c = ds
        .split(clean)
        .with_context(|| format!("{} has no split {clean}", dir.display()))?;
    let mut q = NoiseQuality::default();
    for name in splits {
        let sp = ds
            .split(name)
            .with_context(|| format!("{} has no split {name}", dir.display()))?;
        let (mut dz2, mut nz, mut lost, mut valid, mut drgb2, mut nrgb, mut zsum) =
            (0f64, 0usize, 0usize, 0usize, 0f64, 0usize, 0f64);
        let mut abs_dz: Vec<f64> = Vec::new();
        for cs in c.scenes() {
            let Some(ns) = sp.scene(cs.id()) else {
                continue;
            };
            for &im in cs.frame_ids()? {
                let (Some(d0), Some(d1)) = (cs.depth(im)?, ns.depth(im)?) else {
                    continue;
                };
                let (r0, r1) = (cs.rgb(im)?, ns.rgb(im)?);
                for gt in 0..cs.gt(im)?.len() as u32 {
                    let Some(m) = cs.mask_visib(im, gt)? else {
                        continue;
                    };
                    for (i, _) in m.as_raw().iter().enumerate().filter(|p| *p.1 != 0) {
                        let (a, b) = (d0.data[i] as f64, d1.data[i] as f64);
                        let (p0, p1) = (
                            &r0.as_raw()[3 * i..3 * i + 3],
                            &r1.as_raw()[3 * i..3 * i + 3],
                        );
                        for ch in 0..3 {
                            drgb2 += (p0[ch] as f64 - p1[ch] as f64).powi(2);
                        }
                        nrgb += 3;
                        if a > 0.0 {
                            valid += 1;
                            zsum += a;
                            if b > 0.0 {
                                dz2 += ((a - b) * 1e3).powi(2);
                                abs_dz.push(((a - b) * 1e3).abs());
                                nz += 1;
                            } else {
                                lost += 1;
                            }
                        }
                    }
                }
            }
        }
        abs_dz.sort_by(f64::total_cmp);
        q.levels.push(NoiseLevel {
            split: name.clone(),
            depth_rms_mm: (nz > 0).then(|| (dz2 / nz as f64).sqrt()),
            depth_sigma_mm: (nz > 0).then(|| 1.4826 * abs_dz[nz / 2]),
            depth_lost: (valid > 0).then(|| lost as f64 / valid as f64),
            rgb_rms: (nrgb > 0).then(|| (drgb2 / nrgb as f64).sqrt()),
            mean_depth_m: (valid > 0).then(|| zsum / valid as f64),
        });
    }
    write_json(&dir.join(NOISE_FILE), &q)?;
    Ok(q)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 20 × 12 image whose object is a 10 × 6 rectangle with a one-pixel notch.
    fn object() -> (Vec<usize>, usize) {
        let w = 20;
        let px = (3..9)
            .flat_map(|y| (4..14).map(move |x| y * w + x))
            .filter(|&i| i != 5 * w + 8)
            .collect();
        (px, w)
    }

    #[test]
    fn drop_orders_are_permutations_of_the_object() {
        let (px, w) = object();
        for kind in [HoleKind::Random, HoleKind::Blobs] {
            for seed in 0..20 {
                let mut o = drop_order(&px, w, kind, seed);
                assert_eq!(o.len(), px.len(), "{kind:?}");
                o.sort();
                assert_eq!(o, px, "{kind:?} seed {seed}: every pixel exactly once");
            }
        }
        // The same seed, the same order; another seed, another.
        let a = drop_order(&px, w, HoleKind::Random, 1);
        assert_eq!(a, drop_order(&px, w, HoleKind::Random, 1));
        assert_ne!(a, drop_order(&px, w, HoleKind::Random, 2));
    }

    /// Whether `set` is 4-connected.
    fn connected(set: &[usize], w: usize) -> bool {
        let all: std::collections::HashSet<usize> = set.iter().copied().collect();
        let mut seen = std::collections::HashSet::from([set[0]]);
        let mut stack = vec![set[0]];
        while let Some(p) = stack.pop() {
            for q in [p.wrapping_sub(1), p + 1, p.wrapping_sub(w), p + w] {
                let adjacent = (q / w == p / w) || (q % w == p % w);
                if adjacent && all.contains(&q) && seen.insert(q) {
                    stack.push(q);
                }
            }
        }
        seen.len() == set.len()
    }

    #[test]
    fn blobs_are_contiguous_and_random_holes_are_not() {
        let (px, w) = object();
        let blob = px.len().div_ceil(10);
        let mut random_connected = 0;
        for seed in 0..20 {
            let o = drop_order(&px, w, HoleKind::Blobs, seed);
            // The first blob is one 4-connected region (later ones may be cut short by earlier
            // ones, but each grows from its seed through untaken pixels).
            assert!(connected(&o[..blob], w), "seed {seed}: {:?}", &o[..blob]);
            let r = drop_order(&px, w, HoleKind::Random, seed);
            random_connected += connected(&r[..blob], w) as usize;
        }
        assert!(
            random_connected < 5,
            "{random_connected} of 20 random sets connected"
        );
    }

    #[test]
    fn shifting_moves_content_and_fills_the_rest() {
        // 3 × 2 one-channel image.
        let src = [1, 2, 3, 4, 5, 6];
        assert_eq!(
            shift_pixels(&src, 3, 2, 1, [1, 0], 0),
            vec![0, 1, 2, 0, 4, 5]
        );
        assert_eq!(
            shift_pixels(&src, 3, 2, 1, [0, -1], 0),
            vec![4, 5, 6, 0, 0, 0]
        );
        assert_eq!(shift_pixels(&src, 3, 2, 1, [-5, 0], 9), vec![9; 6]);
        let rgb = [1, 1, 1, 2, 2, 2];
        assert_eq!(
            shift_pixels(&rgb, 2, 1, 3, [1, 0], 0),
            vec![0, 0, 0, 1, 1, 1]
        );
    }

    #[test]
    fn the_smallest_shift_leaves_at_most_the_goal_inside() {
        // A 4 × 3 block at x 2..6, y 1..4 of a 10 × 6 image: 12 pixels, 3 per column.
        let on: Vec<(i64, i64)> = (1..4).flat_map(|y| (2..6).map(move |x| (x, y))).collect();
        // Towards +x, column 5 leaves the image after a shift of 5, column 4 after 6.
        assert_eq!(inside_after(&on, 10, 6, 0, 4), 12);
        assert_eq!(inside_after(&on, 10, 6, 0, 5), 9);
        assert_eq!(smallest_shift(&on, 10, 6, 0, 9.0), 5);
        assert_eq!(smallest_shift(&on, 10, 6, 0, 8.9), 6);
        assert_eq!(smallest_shift(&on, 10, 6, 0, 12.0), 0);
        // Towards −y: row 1 leaves after 2.
        assert_eq!(smallest_shift(&on, 10, 6, 3, 8.0), 2);
        assert_eq!(smallest_shift(&on, 10, 6, 0, 0.0), 8);
    }

    #[test]
    fn boxes_of_masks() {
        let mut m = GrayImage::new(6, 4);
        assert_eq!(bbox(&m), GtInfo::NO_BBOX);
        m.put_pixel(1, 2, image::Luma([255]));
        m.put_pixel(4, 1, image::Luma([255]));
        assert_eq!(bbox(&m), [1, 1, 4, 2]);
    }
}
