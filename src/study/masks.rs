//! The mask-quality sweeps: what a real segmenter gets wrong, applied to the ground-truth
//! visible masks the estimator is given. Each level of a sweep is a copy of the clean test split
//! whose `mask_visib/` images are perturbed (eroded, dilated, shifted or partly wrong); every
//! other file (RGB, depth, `scene_gt.json`, `scene_gt_info.json`, the models) is the source's,
//! hard-linked where the file system allows, so scoring still reads the true ground truth.
//! The measured IoU of each given mask with the true one is written to `mask_quality.json`.
//!
//! Units: levels in pixels (erode, dilate, shift: a disc radius or a translation) or a fraction
//! of the mask's pixels (wrong). Masks are 0 (background) / 255 (object).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use anyhow::Context;
use bico_dataset::bop::Dataset;
use image::GrayImage;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::recipe::{derive_seed, MaskKind, MaskSweep};

/// The source split of every mask sweep: the clean test scenes.
pub const SOURCE_SPLIT: &str = "test";

/// File of a mask sweep's dataset folder with the measured IoU of every level.
pub const QUALITY_FILE: &str = "mask_quality.json";

/// A sweep's split of level `k`.
pub fn level_split(k: usize) -> String {
    format!("test_mask{k}")
}

/// One level of a mask sweep as measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelQuality {
    /// The level (pixels or fraction).
    pub level: f64,
    /// Its split.
    pub split: String,
    /// Mean IoU of the given mask with the true one over the scored instances (visible
    /// fraction >= 0.1 with a non-empty true mask); absent when there is none.
    pub mean_iou: Option<f64>,
    /// Smallest such IoU.
    pub min_iou: Option<f64>,
    /// Instances measured.
    pub instances: usize,
    /// Of them, instances whose given mask is empty (eroded away or shifted out of the image).
    pub empty_given: usize,
}

/// `mask_quality.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepQuality {
    /// The kind (`erode`, ...).
    pub kind: MaskKind,
    /// Every level, in recipe order.
    pub levels: Vec<LevelQuality>,
}

/// Reads `dir/mask_quality.json`.
pub fn read_quality(dir: &Path) -> anyhow::Result<SweepQuality> {
    let f = dir.join(QUALITY_FILE);
    let text = std::fs::read_to_string(&f).with_context(|| format!("reading {}", f.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", f.display()))
}

/// A binary mask: `w * h` flags, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    /// Width, pixels.
    pub w: usize,
    /// Height, pixels.
    pub h: usize,
    /// Row-major flags.
    pub on: Vec<bool>,
}

impl Mask {
    /// From a 0/255 image (any non-zero pixel is on).
    pub fn from_image(img: &GrayImage) -> Self {
        Self {
            w: img.width() as usize,
            h: img.height() as usize,
            on: img.as_raw().iter().map(|&p| p != 0).collect(),
        }
    }

    /// As a 0/255 image.
    pub fn to_image(&self) -> GrayImage {
        let raw = self.on.iter().map(|&b| if b { 255 } else { 0 }).collect();
        GrayImage::from_raw(self.w as u32, self.h as u32, raw).expect("w * h pixels")
    }

    /// Pixels on.
    pub fn count(&self) -> usize {
        self.on.iter().filter(|&&b| b).count()
    }

    fn get(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.w
            && (y as usize) < self.h
            && self.on[y as usize * self.w + x as usize]
    }

    fn empty_like(&self) -> Self {
        Self {
            w: self.w,
            h: self.h,
            on: vec![false; self.w * self.h],
        }
    }
}

/// Intersection over union of two masks of the same size; `None` when both are empty.
pub fn iou(a: &Mask, b: &Mask) -> Option<f64> {
    assert_eq!((a.w, a.h), (b.w, b.h), "masks of different sizes");
    let (mut inter, mut union) = (0usize, 0usize);
    for (&x, &y) in a.on.iter().zip(&b.on) {
        inter += (x && y) as usize;
        union += (x || y) as usize;
    }
    (union > 0).then(|| inter as f64 / union as f64)
}

/// Offsets of the disc of radius `r` pixels (Euclidean, `dx² + dy² <= r²`).
fn disc(r: i64) -> Vec<(i64, i64)> {
    (-r..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
        .filter(|(dx, dy)| dx * dx + dy * dy <= r * r)
        .collect()
}

/// Erosion by the disc of radius `r`: a pixel stays when every pixel within `r` of it is on
/// (outside the image counts as off).
pub fn erode(m: &Mask, r: u32) -> Mask {
    if r == 0 {
        return m.clone();
    }
    let d = disc(r as i64);
    let mut out = m.empty_like();
    for y in 0..m.h {
        for x in 0..m.w {
            let i = y * m.w + x;
            out.on[i] = m.on[i] && d.iter().all(|(dx, dy)| m.get(x as i64 + dx, y as i64 + dy));
        }
    }
    out
}

/// Dilation by the disc of radius `r`: every pixel within `r` of an on pixel is on. (Only the
/// on pixels with an off 4-neighbour are stamped: the nearest on pixel of an off pixel is one.)
pub fn dilate(m: &Mask, r: u32) -> Mask {
    let mut out = m.clone();
    if r == 0 {
        return out;
    }
    let d = disc(r as i64);
    for y in 0..m.h as i64 {
        for x in 0..m.w as i64 {
            if !m.get(x, y) {
                continue;
            }
            let rim = !(m.get(x - 1, y) && m.get(x + 1, y) && m.get(x, y - 1) && m.get(x, y + 1));
            if !rim {
                continue;
            }
            for (dx, dy) in &d {
                let (u, v) = (x + dx, y + dy);
                if u >= 0 && v >= 0 && (u as usize) < m.w && (v as usize) < m.h {
                    out.on[v as usize * m.w + u as usize] = true;
                }
            }
        }
    }
    out
}

/// Translation by `(dx, dy)` pixels; what leaves the image is lost.
pub fn shift(m: &Mask, dx: i64, dy: i64) -> Mask {
    let mut out = m.empty_like();
    for y in 0..m.h as i64 {
        for x in 0..m.w as i64 {
            if m.get(x - dx, y - dy) {
                out.on[y as usize * m.w + x as usize] = true;
            }
        }
    }
    out
}

/// A fraction `f` of the mask's pixels wrong: `n = round(f |M|)` on pixels with the largest
/// projection on the direction `angle` (a slice cut off one side) are dropped, and the `n` off
/// pixels nearest the mask (4-connected steps, ties broken towards the opposite side) are added.
/// The IoU with the true mask is then `(|M| − n) / (|M| + n)`, i.e. `(1 − f) / (1 + f)` (fewer
/// pixels are added only when the image has fewer than `n` off pixels).
pub fn wrong(m: &Mask, f: f64, angle: f64) -> Mask {
    let total = m.count();
    let n = (f * total as f64).round() as usize;
    if n == 0 {
        return m.clone();
    }
    let (c, s) = (angle.cos(), angle.sin());
    let proj = |i: usize| (i % m.w) as f64 * c + (i / m.w) as f64 * s;
    let mut on: Vec<usize> = (0..m.on.len()).filter(|&i| m.on[i]).collect();
    on.sort_by(|&a, &b| proj(b).total_cmp(&proj(a)).then(a.cmp(&b)));
    let mut out = m.clone();
    for &i in &on[..n.min(on.len())] {
        out.on[i] = false;
    }
    // Multi-source breadth-first distance from the true mask over the off pixels.
    let mut dist = vec![usize::MAX; m.on.len()];
    let mut queue: VecDeque<usize> = VecDeque::new();
    for &i in &on {
        dist[i] = 0;
        queue.push_back(i);
    }
    let mut ring: Vec<usize> = Vec::new();
    while let Some(i) = queue.pop_front() {
        let (x, y) = (i % m.w, i / m.w);
        let mut push = |j: usize| {
            if dist[j] == usize::MAX {
                dist[j] = dist[i] + 1;
                ring.push(j);
                queue.push_back(j);
            }
        };
        if x > 0 {
            push(i - 1);
        }
        if x + 1 < m.w {
            push(i + 1);
        }
        if y > 0 {
            push(i - m.w);
        }
        if y + 1 < m.h {
            push(i + m.w);
        }
    }
    ring.sort_by(|&a, &b| {
        dist[a]
            .cmp(&dist[b])
            .then(proj(a).total_cmp(&proj(b)))
            .then(a.cmp(&b))
    });
    for &i in ring.iter().take(n) {
        out.on[i] = true;
    }
    out
}

/// The mask an estimator is given for `kind` at `level`, with the instance's own random draw
/// (shift direction, cut direction) from `seed`: the same instance gets the same direction at
/// every level, so its masks worsen monotonically along the sweep.
pub fn perturb(m: &Mask, kind: MaskKind, level: f64, seed: u64) -> Mask {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    match kind {
        MaskKind::Erode => erode(m, level as u32),
        MaskKind::Dilate => dilate(m, level as u32),
        MaskKind::Shift => {
            let l = level as i64;
            match rng.random_range(0..4u32) {
                0 => shift(m, l, 0),
                1 => shift(m, -l, 0),
                2 => shift(m, 0, l),
                _ => shift(m, 0, -l),
            }
        }
        MaskKind::Wrong => {
            let angle = rng.random::<f64>() * std::f64::consts::TAU;
            wrong(m, level, angle)
        }
    }
}

/// Hard-links (or copies where links fail) every file under `src` into `dst`, skipping
/// sub-folders named in `skip`.
pub(super) fn link_tree(src: &Path, dst: &Path, skip: &[&str]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dst).with_context(|| format!("creating {}", dst.display()))?;
    for entry in std::fs::read_dir(src).with_context(|| format!("reading {}", src.display()))? {
        let entry = entry.with_context(|| format!("reading {}", src.display()))?;
        let name = entry.file_name();
        let (from, to) = (entry.path(), dst.join(&name));
        if from.is_dir() {
            if !skip.iter().any(|s| name == *s) {
                link_tree(&from, &to, &[])?;
            }
        } else if std::fs::hard_link(&from, &to).is_err() {
            std::fs::copy(&from, &to)
                .with_context(|| format!("copying {} to {}", from.display(), to.display()))?;
        }
    }
    Ok(())
}

/// Links the root files of dataset `src` (camera, models info, dataset info) and its
/// `models*` folders into `dst`, which is created; the splits are left to the caller.
pub(super) fn link_root(src: &Path, dst: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dst).with_context(|| format!("creating {}", dst.display()))?;
    for entry in std::fs::read_dir(src).with_context(|| format!("reading {}", src.display()))? {
        let entry = entry?;
        let (from, to) = (entry.path(), dst.join(entry.file_name()));
        if from.is_dir() {
            if entry.file_name().to_string_lossy().starts_with("models") {
                link_tree(&from, &to, &[])?;
            }
        } else if std::fs::hard_link(&from, &to).is_err() {
            std::fs::copy(&from, &to).with_context(|| format!("copying {}", from.display()))?;
        }
    }
    Ok(())
}

/// Starts a dataset derived from the clean test scenes of `src` (a mask, hole or truncation
/// sweep): `dst` is removed if it exists, `src` is opened and must have [`SOURCE_SPLIT`], and its
/// root files and models are linked into `dst`. Returns the opened source.
pub(super) fn start_derived(src: &Path, dst: &Path) -> anyhow::Result<Dataset> {
    if dst.exists() {
        std::fs::remove_dir_all(dst).with_context(|| format!("removing {}", dst.display()))?;
    }
    let ds = Dataset::open(src).with_context(|| format!("opening {}", src.display()))?;
    if ds.split(SOURCE_SPLIT).is_none() {
        anyhow::bail!("{} has no split {SOURCE_SPLIT}", src.display());
    }
    link_root(src, dst)?;
    Ok(ds)
}

/// Builds mask sweep `sw` into `dst` from the clean test scenes of the dataset `src`: the
/// dataset's root files, then one split per level whose `mask_visib/` is perturbed, and
/// `mask_quality.json`. `dst` is rebuilt from scratch.
pub fn build_sweep(
    src: &Path,
    dst: &Path,
    sw: &MaskSweep,
    seed: u64,
) -> anyhow::Result<SweepQuality> {
    let ds = start_derived(src, dst)?;
    let sp = ds.split(SOURCE_SPLIT).expect("checked by start_derived");
    let mut levels = Vec::new();
    for (k, &level) in sw.levels().iter().enumerate() {
        let split = level_split(k);
        let mut ious: Vec<f64> = Vec::new();
        let mut empty_given = 0usize;
        for scene in sp.scenes() {
            let out_scene: PathBuf = dst.join(&split).join(format!("{:06}", scene.id()));
            link_tree(scene.path(), &out_scene, &["mask_visib"])?;
            let mask_dir = out_scene.join("mask_visib");
            std::fs::create_dir_all(&mask_dir)
                .with_context(|| format!("creating {}", mask_dir.display()))?;
            for &im in scene.frame_ids()? {
                let info = scene.gt_info(im)?;
                for gt_id in 0..scene.gt(im)?.len() as u32 {
                    let Some(img) = scene.mask_visib(im, gt_id)? else {
                        continue;
                    };
                    let truth = Mask::from_image(&img);
                    let key = format!("{}/{im}/{gt_id}", scene.id());
                    let given = perturb(&truth, sw.kind, level, derive_seed(seed, &key));
                    let file = mask_dir.join(format!("{im:06}_{gt_id:06}.png"));
                    given
                        .to_image()
                        .save(&file)
                        .with_context(|| format!("writing {}", file.display()))?;
                    let visib = info
                        .and_then(|i| i.get(gt_id as usize))
                        .map(|i| i.visib_fract);
                    if visib.is_some_and(|v| v >= 0.1) && truth.count() > 0 {
                        ious.push(iou(&truth, &given).unwrap_or(0.0));
                        empty_given += (given.count() == 0) as usize;
                    }
                }
            }
        }
        let n = ious.len();
        levels.push(LevelQuality {
            level,
            split,
            mean_iou: (n > 0).then(|| ious.iter().sum::<f64>() / n as f64),
            min_iou: ious.iter().copied().reduce(f64::min),
            instances: n,
            empty_given,
        });
    }
    let q = SweepQuality {
        kind: sw.kind,
        levels,
    };
    let f = dst.join(QUALITY_FILE);
    bico_dataset::io::write_atomic(&f, serde_json::to_string_pretty(&q)?.as_bytes())
        .with_context(|| format!("writing {}", f.display()))?;
    Ok(q)
}

/// The report's statement of a level in physical units.
pub fn level_label(kind: MaskKind, level: f64) -> String {
    match kind {
        MaskKind::Erode => format!("eroded {level:.0} px"),
        MaskKind::Dilate => format!("dilated {level:.0} px"),
        MaskKind::Shift => format!("shifted {level:.0} px"),
        MaskKind::Wrong => format!("{:.0} % wrong", 100.0 * level),
    }
}

/// The axis of a sweep of `kind` (x is pixels, or percent for `wrong`).
pub fn axis(kind: MaskKind) -> String {
    match kind {
        MaskKind::Erode => "mask erosion radius, px".into(),
        MaskKind::Dilate => "mask dilation radius, px".into(),
        MaskKind::Shift => "mask shift, px".into(),
        MaskKind::Wrong => "mask pixels wrong (dropped and as many added), %".into(),
    }
}

/// The axis position of `level`.
pub fn axis_x(kind: MaskKind, level: f64) -> f64 {
    if kind.in_pixels() {
        level
    } else {
        100.0 * level
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(w: usize, h: usize, x0: usize, y0: usize, rw: usize, rh: usize) -> Mask {
        let mut m = Mask {
            w,
            h,
            on: vec![false; w * h],
        };
        for y in y0..y0 + rh {
            for x in x0..x0 + rw {
                m.on[y * w + x] = true;
            }
        }
        m
    }

    /// A blob that is not a rectangle: a disc with a notch.
    fn blob() -> Mask {
        let mut m = Mask {
            w: 80,
            h: 60,
            on: vec![false; 80 * 60],
        };
        for y in 0..60i64 {
            for x in 0..80i64 {
                let inside = (x - 40).pow(2) + (y - 30).pow(2) <= 20 * 20;
                let notch = x > 45 && (y - 30).abs() < 4;
                m.on[y as usize * 80 + x as usize] = inside && !notch;
            }
        }
        m
    }

    /// Brute force: the squared distance from every pixel to the nearest on pixel of `m`.
    fn dist2_map(m: &Mask) -> Vec<i64> {
        let on: Vec<(i64, i64)> = (0..m.on.len())
            .filter(|&i| m.on[i])
            .map(|i| ((i % m.w) as i64, (i / m.w) as i64))
            .collect();
        (0..m.on.len())
            .map(|i| {
                let (x, y) = ((i % m.w) as i64, (i / m.w) as i64);
                on.iter()
                    .map(|(u, v)| (u - x).pow(2) + (v - y).pow(2))
                    .min()
                    .unwrap_or(i64::MAX)
            })
            .collect()
    }

    #[test]
    fn erosion_and_dilation_of_a_rectangle_have_the_iou_the_radius_says() {
        let m = rect(100, 80, 20, 15, 40, 30);
        let dist = dist2_map(&m);
        for r in [1u32, 2, 4, 8] {
            let e = erode(&m, r);
            let ri = r as usize;
            // A disc erosion of an axis-aligned rectangle is the rectangle shrunk by r a side.
            assert_eq!(e, rect(100, 80, 20 + ri, 15 + ri, 40 - 2 * ri, 30 - 2 * ri));
            let want = ((40 - 2 * ri) * (30 - 2 * ri)) as f64 / (40.0 * 30.0);
            assert!((iou(&m, &e).unwrap() - want).abs() < 1e-12, "erode {r}");
        }
        // Dilation of one pixel is the lattice disc; of the rectangle, the rectangle grown by r
        // a side less what the rounded corners leave out.
        let dot = rect(40, 40, 20, 20, 1, 1);
        assert_eq!(dilate(&dot, 3).count(), disc(3).len());
        for r in [1u32, 2, 4, 8] {
            let d = dilate(&m, r);
            // Every pixel of the dilation is within r of the mask, every other pixel beyond.
            for y in 0..80i64 {
                for x in 0..100i64 {
                    let near = dist[(y * 100 + x) as usize] <= (r * r) as i64;
                    assert_eq!(d.get(x, y), near, "dilate {r} at ({x}, {y})");
                }
            }
            // Its area lies between the rectangle with its four side strips of width r and the
            // rectangle grown by r on every side (the rounded corners in between).
            let rf = r as f64;
            let (least, most) = (
                1200.0 + 2.0 * rf * 70.0,
                (40.0 + 2.0 * rf) * (30.0 + 2.0 * rf),
            );
            let got = iou(&m, &d).unwrap();
            assert!(
                got <= 1200.0 / least + 1e-12 && got >= 1200.0 / most - 1e-12,
                "dilate {r}: {got}"
            );
        }
    }

    #[test]
    fn erosion_and_dilation_match_their_definitions_on_a_blob() {
        let m = blob();
        let inv = Mask {
            on: m.on.iter().map(|b| !b).collect(),
            ..m.clone()
        };
        let (dist, dist_off) = (dist2_map(&m), dist2_map(&inv));
        for r in [1u32, 3, 5] {
            let (e, d) = (erode(&m, r), dilate(&m, r));
            for y in 0..m.h as i64 {
                for x in 0..m.w as i64 {
                    let rr = (r * r) as i64;
                    let i = y as usize * m.w + x as usize;
                    assert_eq!(d.get(x, y), dist[i] <= rr, "dilate {r}");
                    // Kept by the erosion: on, and no off pixel (the border is off) within r.
                    let border =
                        x.min(y).min(m.w as i64 - 1 - x).min(m.h as i64 - 1 - y) < r as i64;
                    let keep = m.get(x, y) && !border && dist_off[i] > rr;
                    assert_eq!(e.get(x, y), keep, "erode {r} at ({x}, {y})");
                }
            }
            assert!(e.count() < m.count() && d.count() > m.count());
        }
    }

    #[test]
    fn a_shift_moves_every_pixel_by_the_level() {
        let m = rect(100, 80, 20, 15, 40, 30);
        for l in [1usize, 4, 16] {
            let s = shift(&m, l as i64, 0);
            assert_eq!(s, rect(100, 80, 20 + l, 15, 40, 30));
            let want = ((40 - l) * 30) as f64 / ((40 + l) * 30) as f64;
            assert!((iou(&m, &s).unwrap() - want).abs() < 1e-12);
        }
        // Through perturb: one of the four axis directions, the same at every level.
        let b = blob();
        for seed in 0..8 {
            let s4 = perturb(&b, MaskKind::Shift, 4.0, seed);
            let s8 = perturb(&b, MaskKind::Shift, 8.0, seed);
            let found = [(4, 0), (-4, 0), (0, 4), (0, -4)]
                .into_iter()
                .find(|&(dx, dy)| shift(&b, dx, dy) == s4)
                .expect("an axis shift by 4 px");
            assert_eq!(shift(&b, 2 * found.0, 2 * found.1), s8);
        }
        // Out of the image: lost.
        assert_eq!(shift(&m, 200, 0).count(), 0);
    }

    #[test]
    fn a_wrong_fraction_gives_the_iou_it_says() {
        for m in [blob(), rect(100, 80, 0, 0, 30, 20)] {
            let total = m.count();
            let dist = dist2_map(&m);
            for f in [0.05, 0.2, 0.4, 0.6, 0.9] {
                for seed in 0..4 {
                    let g = perturb(&m, MaskKind::Wrong, f, seed);
                    let n = (f * total as f64).round() as usize;
                    // As many pixels as the truth, n of them wrong.
                    assert_eq!(g.count(), total, "f {f}");
                    let inter = m.on.iter().zip(&g.on).filter(|(a, b)| **a && **b).count();
                    assert_eq!(inter, total - n);
                    let want = (1.0 - f) / (1.0 + f);
                    let got = iou(&m, &g).unwrap();
                    assert!(
                        (got - want).abs() < 2.0 / total as f64,
                        "f {f}: {got} vs {want}"
                    );
                    // The added pixels touch the mask's surroundings, not far-away background.
                    let far =
                        g.on.iter()
                            .enumerate()
                            .filter(|(i, &b)| b && !m.on[*i])
                            .map(|(i, _)| dist[i])
                            .max()
                            .unwrap();
                    assert!(far <= 30 * 30, "f {f}: an added pixel {far} px² away");
                }
            }
        }
        assert_eq!(perturb(&blob(), MaskKind::Wrong, 0.0, 1), blob());
    }

    #[test]
    fn level_zero_is_the_true_mask_and_images_round_trip() {
        let b = blob();
        for kind in [
            MaskKind::Erode,
            MaskKind::Dilate,
            MaskKind::Shift,
            MaskKind::Wrong,
        ] {
            assert_eq!(perturb(&b, kind, 0.0, 9), b, "{kind:?}");
        }
        assert_eq!(Mask::from_image(&b.to_image()), b);
        assert_eq!(iou(&b, &b), Some(1.0));
        assert_eq!(iou(&b.empty_like(), &b.empty_like()), None);
    }
}
