//! The BOP Challenge 2019 protocol (the one the BOP leaderboards use for 6D localisation):
//! targets and the visibility filter, the per-target estimate limit, the per-threshold greedy
//! matching, recall, and the average recalls AR_VSD, AR_MSSD, AR_MSPD and AR.
//!
//! Follows the BOP toolkit's `scripts/eval_bop19_pose.py`, `eval_calc_errors.py`,
//! `eval_calc_scores.py`, `bop_toolkit_lib/pose_matching.py`, `score.py`, `pose_error.py` and
//! `visibility.py` (Hodaň et al., "BOP: Benchmark for 6D Object Pose Estimation", ECCV 2018;
//! "BOP Challenge 2020 on 6D Object Localization", ECCVW 2020). Every convention and where it
//! comes from is listed in `docs/scoring.md`.
//!
//! Unlike the rest of the crate this module works in **millimetres**, as the toolkit does, so
//! that the divisions by the diameter and the threshold comparisons see the same numbers. It
//! reads no file and renders nothing: the pose errors come from callers (MSSD and MSPD from
//! [`crate::metrics::mssd_f64`] / [`crate::metrics::mspd_f64`], VSD from [`vsd_from_dist`] on
//! depth the caller renders).

use std::collections::BTreeMap;

use serde::Serialize;

use crate::camera::Intrinsics;
use crate::pose::Pose;

/// `start + i · step` for `i = 0 … count − 1`: how `numpy.arange(start, stop, step)` fills its
/// values, so `bop19_grid(0.05, 0.05, 10)` is bit-identical to the toolkit's
/// `np.arange(0.05, 0.51, 0.05)` (0.15000000000000002 included).
pub fn bop19_grid(start: f64, step: f64, count: usize) -> Vec<f64> {
    (0..count).map(|i| start + i as f64 * step).collect()
}

/// Parameters of the BOP19 evaluation (defaults: `eval_bop19_pose.py`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Bop19Params {
    /// A GT instance is a target only when its `visib_fract` is at least this
    /// (`enumerate_test_targets.py`, `min_visib_fract` 0.1).
    pub visib_gt_min: f64,
    /// `max_sym_disc_step` of the continuous-symmetry discretisation (0.01).
    pub max_sym_disc_step: f64,
    /// VSD misalignment tolerance δ, mm (15 for every BOP core dataset but ITODD's 5).
    pub vsd_delta_mm: f64,
    /// VSD τ values, fractions of the diameter (0.05 … 0.5 step 0.05).
    pub vsd_taus: Vec<f64>,
    /// VSD correctness thresholds θ (0.05 … 0.5 step 0.05).
    pub vsd_thresholds: Vec<f64>,
    /// MSSD thresholds, fractions of the diameter (0.05 … 0.5 step 0.05).
    pub mssd_thresholds: Vec<f64>,
    /// MSPD thresholds, pixels of a 640-wide image (5 … 50 step 5).
    pub mspd_thresholds: Vec<f64>,
}

impl Default for Bop19Params {
    fn default() -> Self {
        let frac = bop19_grid(0.05, 0.05, 10);
        Self {
            visib_gt_min: 0.1,
            max_sym_disc_step: crate::model::BOP_MAX_SYM_DISC_STEP,
            vsd_delta_mm: 15.0,
            vsd_taus: frac.clone(),
            vsd_thresholds: frac.clone(),
            mssd_thresholds: frac,
            mspd_thresholds: bop19_grid(5.0, 5.0, 10),
        }
    }
}

/// One GT instance, pose in **mm**.
#[derive(Debug, Clone, PartialEq)]
pub struct Bop19Gt {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Index in the image's `scene_gt` list.
    pub gt_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Model-to-camera pose, mm, rotation verbatim.
    pub pose: Pose,
    /// `visib_fract` of `scene_gt_info.json`.
    pub visib_fract: f64,
}

/// One estimate, pose in **mm**.
#[derive(Debug, Clone, PartialEq)]
pub struct Bop19Est {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Confidence.
    pub score: f64,
    /// Model-to-camera pose, mm.
    pub pose: Pose,
}

/// An estimation target of `test_targets_bop19.json`: `inst_count` instances of `obj_id` to
/// find in one image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Target {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Number of instances to find.
    pub inst_count: u32,
}

/// The targets as `enumerate_test_targets.py` writes them: per image and object, the number of
/// GT instances with `visib_fract ≥ visib_gt_min`; objects with none are no target.
pub fn enumerate_targets(gts: &[Bop19Gt], visib_gt_min: f64) -> Vec<Target> {
    let mut counts: BTreeMap<(u32, u32, u32), u32> = BTreeMap::new();
    for g in gts {
        if g.visib_fract >= visib_gt_min {
            *counts.entry((g.scene_id, g.im_id, g.obj_id)).or_default() += 1;
        }
    }
    counts
        .into_iter()
        .map(|((scene_id, im_id, obj_id), inst_count)| Target {
            scene_id,
            im_id,
            obj_id,
            inst_count,
        })
        .collect()
}

/// Which GT instances of one image count (`eval_calc_scores.py` with `visib_gt_min = -1`, as
/// `eval_bop19_pose.py` runs it): per target object, its `inst_count` most visible instances
/// (decreasing `visib_fract`, ties in `gt_id` order); every instance of a non-target object is
/// invalid. `im_gts` is the image's GT list in `gt_id` order.
pub fn valid_gt_mask(im_gts: &[&Bop19Gt], im_targets: &BTreeMap<u32, u32>) -> Vec<bool> {
    let mut order: Vec<usize> = (0..im_gts.len()).collect();
    // Stable sort, as Python's `sorted(..., reverse=True)`: equal keys keep their order.
    order.sort_by(|&a, &b| im_gts[b].visib_fract.total_cmp(&im_gts[a].visib_fract));
    let mut to_add = im_targets.clone();
    let mut valid = vec![false; im_gts.len()];
    for i in order {
        if let Some(n) = to_add.get_mut(&im_gts[i].obj_id) {
            if *n > 0 {
                valid[i] = true;
                *n -= 1;
            }
        }
    }
    valid
}

/// One estimate chosen for a target: its index among the image's estimates of that object in
/// file order (the toolkit's `est_id`) and the estimate.
#[derive(Debug, Clone, Copy)]
pub struct Chosen<'a> {
    /// Position among the estimates of this (scene, image, object), file order.
    pub est_id: usize,
    /// The estimate.
    pub est: &'a Bop19Est,
}

/// The work of one image: its GT, which GT counts, and the estimates evaluated per object.
#[derive(Debug, Clone)]
pub struct ImageWork<'a> {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Every GT instance of the image, `gt_id` order.
    pub gts: Vec<&'a Bop19Gt>,
    /// [`valid_gt_mask`] of `gts`.
    pub valid: Vec<bool>,
    /// Per target object (increasing obj_id): the estimates kept, in decreasing score (ties in
    /// file order), at most `inst_count` of them (`n_top = -1`).
    pub chosen: Vec<(u32, Vec<Chosen<'a>>)>,
}

/// Groups GT and estimates per image and applies the targets, the visibility rule and the
/// per-target estimate limit. `targets`: the dataset's `test_targets_bop19.json` when it has
/// one, else [`enumerate_targets`]. Images without a target are left out, as in the toolkit.
pub fn plan<'a>(
    gts: &'a [Bop19Gt],
    ests: &'a [Bop19Est],
    targets: &[Target],
) -> Vec<ImageWork<'a>> {
    let mut im_targets: BTreeMap<(u32, u32), BTreeMap<u32, u32>> = BTreeMap::new();
    for t in targets {
        im_targets
            .entry((t.scene_id, t.im_id))
            .or_default()
            .insert(t.obj_id, t.inst_count);
    }
    let mut im_gts: BTreeMap<(u32, u32), Vec<&Bop19Gt>> = BTreeMap::new();
    for g in gts {
        im_gts.entry((g.scene_id, g.im_id)).or_default().push(g);
    }
    let mut im_ests: BTreeMap<(u32, u32, u32), Vec<&Bop19Est>> = BTreeMap::new();
    for e in ests {
        im_ests
            .entry((e.scene_id, e.im_id, e.obj_id))
            .or_default()
            .push(e);
    }
    let mut out = Vec::new();
    for ((scene_id, im_id), objs) in &im_targets {
        let Some(g) = im_gts.get_mut(&(*scene_id, *im_id)) else {
            continue;
        };
        g.sort_by_key(|x| x.gt_id);
        let valid = valid_gt_mask(g, objs);
        let mut chosen = Vec::new();
        for (&obj_id, &inst_count) in objs {
            let mut list: Vec<Chosen> = im_ests
                .get(&(*scene_id, *im_id, obj_id))
                .map(|v| {
                    v.iter()
                        .enumerate()
                        .map(|(est_id, est)| Chosen { est_id, est })
                        .collect()
                })
                .unwrap_or_default();
            // Decreasing score, stable (Python's sorted with reverse=True keeps equal keys in
            // order).
            list.sort_by(|a, b| b.est.score.total_cmp(&a.est.score));
            list.truncate(inst_count as usize);
            chosen.push((obj_id, list));
        }
        out.push(ImageWork {
            scene_id: *scene_id,
            im_id: *im_id,
            gts: g.clone(),
            valid,
            chosen,
        });
    }
    out
}

/// The errors of one evaluated estimate w.r.t. every GT instance of its object in the image,
/// already normalised as the scorer thresholds them (MSSD / diameter, MSPD × 640 / width, VSD
/// as is). One value per threshold family member: 1 for MSSD and MSPD, one per τ for VSD.
#[derive(Debug, Clone, PartialEq)]
pub struct EstErrors {
    /// Object id.
    pub obj_id: u32,
    /// The toolkit's `est_id`.
    pub est_id: usize,
    /// Confidence.
    pub score: f64,
    /// `(index into ImageWork::gts, values)` for each GT of the same object, `gt_id` order.
    pub errors: Vec<(usize, Vec<f64>)>,
}

/// Computes every chosen estimate's errors in one image with `f(est, gt) -> values`.
pub fn image_errors<F>(work: &ImageWork<'_>, mut f: F) -> Vec<EstErrors>
where
    F: FnMut(&Bop19Est, &Bop19Gt) -> Vec<f64>,
{
    let mut out = Vec::new();
    for (obj_id, list) in &work.chosen {
        for c in list {
            let errors = work
                .gts
                .iter()
                .enumerate()
                .filter(|(_, g)| g.obj_id == *obj_id)
                .map(|(i, g)| (i, f(c.est, g)))
                .collect();
            out.push(EstErrors {
                obj_id: *obj_id,
                est_id: c.est_id,
                score: c.est.score,
                errors,
            });
        }
    }
    out
}

/// `pose_matching.match_poses` for one image and threshold: estimates in decreasing score
/// (stable), each takes the valid, not yet matched GT of its object with the smallest error
/// **strictly below** `threshold` (`value` selects the τ for VSD). Returns, per GT of the image,
/// the matched estimate's `est_id`.
pub fn match_image(
    work: &ImageWork<'_>,
    errs: &[EstErrors],
    value: usize,
    threshold: f64,
) -> Vec<Option<usize>> {
    let mut matched: Vec<Option<usize>> = vec![None; work.gts.len()];
    let mut by_obj: BTreeMap<u32, Vec<&EstErrors>> = BTreeMap::new();
    for e in errs {
        by_obj.entry(e.obj_id).or_default().push(e);
    }
    for (_, mut list) in by_obj {
        list.sort_by(|a, b| b.score.total_cmp(&a.score));
        for e in list {
            let mut best: Option<usize> = None;
            let mut best_err = threshold;
            for (gi, vals) in &e.errors {
                if work.valid[*gi] && matched[*gi].is_none() && vals[value] < best_err {
                    best = Some(*gi);
                    best_err = vals[value];
                }
            }
            if let Some(gi) = best {
                matched[gi] = Some(e.est_id);
            }
        }
    }
    matched
}

/// True positives and targets, overall and per object.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RecallCounts {
    /// Valid GT instances matched.
    pub tp: usize,
    /// Valid GT instances.
    pub targets: usize,
    /// Per object: `(tp, targets)`.
    pub per_object: BTreeMap<u32, (usize, usize)>,
}

impl RecallCounts {
    /// `tp / targets` (`score.calc_recall`: 0 when there is no target).
    pub fn recall(&self) -> f64 {
        recall(self.tp, self.targets)
    }
}

/// `score.calc_recall`: `tp / targets`, 0 for no target.
pub fn recall(tp: usize, targets: usize) -> f64 {
    if targets == 0 {
        0.0
    } else {
        tp as f64 / targets as f64
    }
}

/// `score.calc_localization_scores` with `n_top = -1` for one threshold: every valid GT is a
/// target, a matched valid GT a true positive.
pub fn recall_counts(
    works: &[ImageWork<'_>],
    errs: &[Vec<EstErrors>],
    value: usize,
    threshold: f64,
) -> RecallCounts {
    let mut c = RecallCounts::default();
    for (w, e) in works.iter().zip(errs) {
        let m = match_image(w, e, value, threshold);
        for (i, g) in w.gts.iter().enumerate() {
            if !w.valid[i] {
                continue;
            }
            let entry = c.per_object.entry(g.obj_id).or_default();
            entry.1 += 1;
            c.targets += 1;
            if m[i].is_some() {
                entry.0 += 1;
                c.tp += 1;
            }
        }
    }
    c
}

/// The recalls of one error function over its threshold grid and their mean.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AverageRecall {
    /// The mean of `recalls` (the toolkit's `np.mean(recalls)`).
    pub ar: f64,
    /// Recall per threshold (VSD: τ-major, the toolkit's order: for each τ, every θ).
    pub recalls: Vec<f64>,
    /// Per object: the mean over thresholds of its recall.
    pub per_object: BTreeMap<u32, f64>,
    /// Valid GT instances (targets).
    pub targets: usize,
}

/// `np.mean(v)`: numpy's pairwise sum (for up to 128 values: eight running sums combined as
/// `((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))`, then the remainder in order; fewer
/// than eight values in order), divided by the count. Bit-identical to the toolkit's mean of
/// its 10 or 100 recalls. NaN for none.
pub fn np_mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    np_pairwise_sum(v) / v.len() as f64
}

fn np_pairwise_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut res = 0.0;
        for x in a {
            res += x;
        }
        res
    } else if n <= 128 {
        let mut r = [0.0f64; 8];
        r.copy_from_slice(&a[..8]);
        let mut i = 8;
        while i < n - n % 8 {
            for j in 0..8 {
                r[j] += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        while i < n {
            res += a[i];
            i += 1;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        np_pairwise_sum(&a[..n2]) + np_pairwise_sum(&a[n2..])
    }
}

fn mean(v: &[f64]) -> f64 {
    np_mean(v)
}

/// Recalls over `(value, threshold)` pairs and their average.
pub fn average_recall(
    works: &[ImageWork<'_>],
    errs: &[Vec<EstErrors>],
    grid: &[(usize, f64)],
) -> AverageRecall {
    let counts: Vec<RecallCounts> = grid
        .iter()
        .map(|&(v, th)| recall_counts(works, errs, v, th))
        .collect();
    let recalls: Vec<f64> = counts.iter().map(RecallCounts::recall).collect();
    let mut per_object = BTreeMap::new();
    if let Some(first) = counts.first() {
        for obj in first.per_object.keys() {
            let r: Vec<f64> = counts
                .iter()
                .map(|c| {
                    let (tp, n) = c.per_object.get(obj).copied().unwrap_or_default();
                    recall(tp, n)
                })
                .collect();
            per_object.insert(*obj, mean(&r));
        }
    }
    AverageRecall {
        ar: mean(&recalls),
        recalls,
        per_object,
        targets: counts.first().map_or(0, |c| c.targets),
    }
}

/// The `(value, threshold)` grid of VSD: for each τ (value index), every θ.
pub fn vsd_grid(p: &Bop19Params) -> Vec<(usize, f64)> {
    (0..p.vsd_taus.len())
        .flat_map(|t| p.vsd_thresholds.iter().map(move |&th| (t, th)))
        .collect()
}

/// The grid of a single-valued error (MSSD, MSPD).
pub fn single_grid(thresholds: &[f64]) -> Vec<(usize, f64)> {
    thresholds.iter().map(|&th| (0, th)).collect()
}

/// `misc.overlapping_sphere_projections`: whether the projections of two spheres of `radius`
/// centred at `p1` and `p2` (camera frame) overlap, approximately; false when a centre has
/// z = 0. VSD is 1 for every τ when they do not.
pub fn sphere_projections_overlap(radius: f64, p1: glam::DVec3, p2: glam::DVec3) -> bool {
    if p1.z == 0.0 || p2.z == 0.0 {
        return false;
    }
    let a = glam::DVec2::new(p1.x / p1.z, p1.y / p1.z);
    let b = glam::DVec2::new(p2.x / p2.z, p2.y / p2.z);
    (a - b).length() < radius * (1.0 / p1.z + 1.0 / p2.z)
}

/// `misc.depth_im_to_dist_im_fast`: distance from the camera centre of each pixel's 3D point,
/// `√((x̄ d)² + (ȳ d)² + d²)` with `x̄ = (u − cx) / fx`, `ȳ = (v − cy) / fy` at integer pixel
/// coordinates; 0 stays 0. `depth` is row-major `k.width × k.height`, in mm.
pub fn depth_to_dist(depth: &[f64], k: &Intrinsics) -> Vec<f64> {
    DistWindow::from_depth(depth, k, [0, 0, k.width, k.height]).dist
}

/// A distance image (mm) over the pixels `[x0, x0 + w) × [y0, y0 + h)` of an image, 0 outside:
/// an object rendered alone is zero outside its window, so VSD needs no more of it.
#[derive(Debug, Clone, PartialEq)]
pub struct DistWindow {
    /// `[x0, y0, w, h]` in image pixels.
    pub window: [u32; 4],
    /// Row-major `w × h` distances, mm.
    pub dist: Vec<f64>,
}

impl DistWindow {
    /// [`depth_to_dist`] of `depth` (row-major over `window`, mm), at the window's own image
    /// pixel coordinates: every value is bit for bit the full image's at that pixel.
    pub fn from_depth(depth: &[f64], k: &Intrinsics, window: [u32; 4]) -> Self {
        let [x0, y0, w, _] = window;
        let w = w.max(1) as usize;
        let dist = depth
            .iter()
            .enumerate()
            .map(|(i, &d)| {
                let xs = ((x0 as usize + i % w) as f64 - k.cx) / k.fx;
                let ys = ((y0 as usize + i / w) as f64 - k.cy) / k.fy;
                ((xs * d).powi(2) + (ys * d).powi(2) + d * d).sqrt()
            })
            .collect();
        Self { window, dist }
    }

    /// The distance at image pixel `(u, v)`, 0 outside the window.
    fn at(&self, u: u32, v: u32) -> f64 {
        let [x0, y0, w, h] = self.window;
        if u < x0 || v < y0 || u - x0 >= w || v - y0 >= h {
            return 0.0;
        }
        self.dist[((v - y0) * w + (u - x0)) as usize]
    }
}

/// VSD (`pose_error.vsd`, step cost, `visib_mode = 'bop19'`) from the three distance images
/// (test, estimate rendered alone, GT rendered alone; same size, mm), for every τ.
///
/// * GT visibility: `dist_gt > 0` and (`f32(dist_gt) − f32(dist_test) ≤ δ` or `dist_test = 0`);
///   the difference is taken in f32, as `visibility._estimate_visib_mask` casts.
/// * Estimate visibility: the same test on `dist_est`, or (visible in the GT and
///   `dist_est > 0`) — ECCVW 2016, eq. 14.
/// * `e_τ = (#{p ∈ V̂ ∩ V̄ : |dist_gt − dist_est| / diameter ≥ τ} + |V̂ ∪ V̄| − |V̂ ∩ V̄|) / |V̂ ∪ V̄|`,
///   1 when the union is empty. With `normalized_by_diameter` false the division is skipped.
pub fn vsd_from_dist(
    dist_test: &[f64],
    dist_est: &[f64],
    dist_gt: &[f64],
    delta: f64,
    taus: &[f64],
    diameter: f64,
    normalized_by_diameter: bool,
) -> Vec<f64> {
    let pixels = dist_test
        .iter()
        .zip(dist_est)
        .zip(dist_gt)
        .map(|((&t, &e), &g)| (t, e, g));
    vsd_of_pixels(pixels, delta, taus, diameter, normalized_by_diameter)
}

/// [`vsd_from_dist`] with the two renders as windows of the test image (`dist_test`, row-major,
/// `width` wide): only the pixels of the windows' bounding rectangle are visited, since outside
/// both renders are 0 and no pixel is visible in either. The same figures as
/// [`vsd_from_dist`] on the full images.
#[allow(clippy::too_many_arguments)] // vsd_from_dist's seven, with the test image's width
pub fn vsd_windowed(
    dist_test: &[f64],
    width: u32,
    est: &DistWindow,
    gt: &DistWindow,
    delta: f64,
    taus: &[f64],
    diameter: f64,
    normalized_by_diameter: bool,
) -> Vec<f64> {
    let height = if width == 0 {
        0
    } else {
        (dist_test.len() / width as usize) as u32
    };
    let span = |w: &DistWindow| {
        let [x0, y0, ww, hh] = w.window;
        (ww > 0 && hh > 0).then(|| [x0, y0, (x0 + ww).min(width), (y0 + hh).min(height)])
    };
    let rect = match (span(est), span(gt)) {
        (Some(a), Some(b)) => [
            a[0].min(b[0]),
            a[1].min(b[1]),
            a[2].max(b[2]),
            a[3].max(b[3]),
        ],
        (Some(a), None) | (None, Some(a)) => a,
        (None, None) => [0, 0, 0, 0],
    };
    let [x0, y0, x1, y1] = rect;
    let pixels = (y0..y1).flat_map(|v| {
        (x0..x1).map(move |u| {
            let t = dist_test[(v * width + u) as usize];
            (t, est.at(u, v), gt.at(u, v))
        })
    });
    vsd_of_pixels(pixels, delta, taus, diameter, normalized_by_diameter)
}

/// The VSD of (test, estimate, GT) distance triples, one per pixel, in any order.
fn vsd_of_pixels(
    pixels: impl Iterator<Item = (f64, f64, f64)>,
    delta: f64,
    taus: &[f64],
    diameter: f64,
    normalized_by_diameter: bool,
) -> Vec<f64> {
    let mut union = 0usize;
    let mut inter = 0usize;
    let mut dists = Vec::new();
    let visible = |model: f64, test: f64| {
        model > 0.0 && ((model as f32 - test as f32) as f64 <= delta || test == 0.0)
    };
    for (t, e, g) in pixels {
        let vg = visible(g, t);
        let ve = visible(e, t) || (vg && e > 0.0);
        if vg || ve {
            union += 1;
        }
        if vg && ve {
            inter += 1;
            let d = (g - e).abs();
            dists.push(if normalized_by_diameter {
                d / diameter
            } else {
                d
            });
        }
    }
    if union == 0 {
        return vec![1.0; taus.len()];
    }
    let comp = union - inter;
    taus.iter()
        .map(|&tau| {
            let cost = dists.iter().filter(|&&d| d >= tau).count();
            (cost + comp) as f64 / union as f64
        })
        .collect()
}

/// The result of a BOP19 evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Bop19Report {
    /// The parameters used.
    pub params: Bop19Params,
    /// AR_VSD (None when the split has no depth).
    pub vsd: Option<AverageRecall>,
    /// AR_MSSD.
    pub mssd: AverageRecall,
    /// AR_MSPD.
    pub mspd: AverageRecall,
    /// `(AR_VSD + AR_MSSD + AR_MSPD) / 3`, None without VSD.
    pub ar: Option<f64>,
    /// Per object: the mean of its three per-object average recalls (None without VSD).
    pub ar_per_object: BTreeMap<u32, Option<f64>>,
    /// GT instances in the scored images.
    pub n_gt: usize,
    /// Targets (valid GT instances).
    pub n_targets: usize,
    /// Estimates in the results file.
    pub n_estimates: usize,
    /// Estimates evaluated (after the per-target limit).
    pub n_estimates_used: usize,
    /// GT instances whose `visib_fract` was unknown (no `scene_gt_info.json`) and taken as 1.
    pub n_gt_without_visib: usize,
}

/// Assembles the report from the three average recalls.
#[allow(clippy::too_many_arguments)]
pub fn report(
    params: Bop19Params,
    vsd: Option<AverageRecall>,
    mssd: AverageRecall,
    mspd: AverageRecall,
    works: &[ImageWork<'_>],
    n_estimates: usize,
    n_gt_without_visib: usize,
) -> Bop19Report {
    let ar = vsd.as_ref().map(|v| mean(&[v.ar, mssd.ar, mspd.ar]));
    let ar_per_object = mssd
        .per_object
        .iter()
        .map(|(obj, m)| {
            let s = mspd.per_object.get(obj).copied().unwrap_or(0.0);
            let v = vsd
                .as_ref()
                .map(|v| mean(&[v.per_object.get(obj).copied().unwrap_or(0.0), *m, s]));
            (*obj, v)
        })
        .collect();
    Bop19Report {
        params,
        n_targets: mssd.targets,
        vsd,
        mssd,
        mspd,
        ar,
        ar_per_object,
        n_gt: works.iter().map(|w| w.gts.len()).sum(),
        n_estimates,
        n_estimates_used: works
            .iter()
            .flat_map(|w| w.chosen.iter().map(|(_, c)| c.len()))
            .sum(),
        n_gt_without_visib,
    }
}

impl std::fmt::Display for Bop19Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let pct = |x: f64| 100.0 * x;
        let opt = |x: Option<f64>| x.map_or("    -".to_string(), |v| format!("{:>7.2}", pct(v)));
        writeln!(
            f,
            "{:>7} {:>7} {:>7} {:>7} {:>7}",
            "obj_id", "AR", "AR_VSD", "AR_MSSD", "AR_MSPD"
        )?;
        for (obj, ar) in &self.ar_per_object {
            writeln!(
                f,
                "{:>7} {} {} {:>7.2} {:>7.2}",
                obj,
                opt(*ar),
                opt(self.vsd.as_ref().map(|v| v.per_object[obj])),
                pct(self.mssd.per_object[obj]),
                pct(self.mspd.per_object.get(obj).copied().unwrap_or(0.0)),
            )?;
        }
        writeln!(
            f,
            "{:>7} {} {} {:>7.2} {:>7.2}",
            "ALL",
            opt(self.ar),
            opt(self.vsd.as_ref().map(|v| v.ar)),
            pct(self.mssd.ar),
            pct(self.mspd.ar),
        )?;
        writeln!(
            f,
            "(BOP19 protocol, percent: {} targets of {} GT instances (visib_fract >= {}), {} of {} estimates evaluated; ALL pools targets, per-object rows average each object's recalls)",
            self.n_targets, self.n_gt, self.params.visib_gt_min, self.n_estimates_used, self.n_estimates
        )?;
        if self.vsd.is_none() {
            writeln!(f, "(no depth images: AR_VSD and AR not computed)")?;
        }
        if self.n_gt_without_visib > 0 {
            writeln!(
                f,
                "(warning: {} GT instances have no scene_gt_info.json; their visib_fract was taken as 1)",
                self.n_gt_without_visib
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
