//! Scoring one test split for the study: estimates in, per-instance errors of the instances in a
//! bin out; the random-pose baseline; the overlay pictures of a bin's best, median and worst
//! case. Reads the dataset (ground truth, models, RGB); never runs the estimator.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use anyhow::Context;
use bico_dataset::bop::{Dataset, Estimate};
use bico_dataset::eval::{self, EstRecord, EvalModel, GtRecord, InstanceErrors};
use bico_dataset::Pose;
use glam::{DMat3, DQuat, DVec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::recipe::derive_seed;
use super::results::{InstanceResult, Overlay};
use crate::report::overlay::{draw_overlay, save_png, OverlayInput};

/// Which instances of a split belong to a bin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BinFilter {
    /// Every GT instance with a visible fraction of at least 0.1 (BOP's target rule).
    All,
    /// Instances with visible fraction in `[lo, hi)` (`hi ≥ 1` includes 1).
    Visib([f64; 2]),
}

impl BinFilter {
    /// Whether an instance with visible fraction `v` (None: unknown) is in the bin.
    pub fn contains(&self, v: Option<f64>) -> bool {
        match (self, v) {
            (BinFilter::All, None) => true,
            (BinFilter::All, Some(v)) => v >= 0.1,
            (BinFilter::Visib(_), None) => false,
            (BinFilter::Visib([lo, hi]), Some(v)) => {
                v >= *lo && (v < *hi || (*hi >= 1.0 && v <= 1.0))
            }
        }
    }
}

/// Object diameters in metres from `models_info.json`.
pub fn diameters_m(ds: &Dataset) -> BTreeMap<u32, f64> {
    ds.models_info()
        .map(|mi| mi.iter().map(|(id, m)| (*id, m.diameter * 1e-3)).collect())
        .unwrap_or_default()
}

/// What an object's metric index is built from; two datasets whose object has the same key
/// (bit for bit) share one index.
#[derive(Debug, Clone, PartialEq)]
struct ModelKey {
    /// The metric points, as `f64` bits.
    points: Vec<[u64; 3]>,
    /// Diameter from `models_info.json`, millimetres (as bits).
    diameter_mm: u64,
    /// Scored with ADD-S inside ADD(-S).
    symmetric: bool,
}

/// One split's ground truth as scoring records, with its dataset's conventions (symmetric
/// objects, diameters); from [`Scorer::split`].
#[derive(Debug, Clone, PartialEq)]
pub struct SplitGt {
    /// The GT instances, as [`eval::score_bop`] reads them.
    pub gts: Vec<GtRecord>,
    sym: Vec<u32>,
    diam: BTreeMap<u32, f64>,
    root: String,
}

/// The scoring state of a study, built once and shared by every dataset, split, variant and
/// bin scored with it: each object's metric index (its point set with the k-d tree and the
/// nearest-neighbour grid, the costly part). An index is built on first need and kept for every
/// later dataset whose object has the same metric points, diameter and symmetry flag (the study's
/// generated datasets all carry the same built-in models); an object that differs is rebuilt.
/// [`eval::score_bop`] rebuilds every index on every call; the rows are the same (see the test
/// `scorer_rows_equal_score_bop`).
///
/// The grid of an index costs about as much to build as [`GRID_MIN_ESTIMATES`] estimates save
/// with it, so an object gets its grid only once that many estimates are announced for it (GT
/// instances × estimates per instance, summed over the splits scored with it); before, its
/// queries go to the k-d tree. Both give the same errors bit for bit. (A real split with one
/// LineMOD instance of 15,736 points scored for 14 variants: 3.4 s with the grid, under 0.1 s
/// without.)
#[derive(Default)]
pub struct Scorer {
    models: BTreeMap<u32, EvalModel>,
    keys: BTreeMap<u32, ModelKey>,
    /// Estimates announced per object (since its index last changed key).
    uses: BTreeMap<u32, usize>,
    /// Indices built, for the record.
    built: usize,
}

/// Estimates of one object after which its index gets the nearest-neighbour grid: a grid has
/// about 48 cells per model point, each costing a few tree queries to fill, against a saving
/// of a fraction of a tree query per point of every estimate.
pub const GRID_MIN_ESTIMATES: usize = 240;

impl Scorer {
    /// A scorer with no index yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// How many metric indices were built so far.
    pub fn indices_built(&self) -> usize {
        self.built
    }

    /// The ground truth of `split` of `ds` (as [`eval::score_bop`] reads it), after making the
    /// index of every object in it that of `ds` (built in parallel where missing or different,
    /// or where the grid is now due: `per_instance` is the number of estimate sets, e.g. of
    /// variants, that will be scored against each GT instance of the split).
    /// The rows of this split must be computed before the next dataset's `split` call.
    pub fn split(
        &mut self,
        ds: &Dataset,
        split: &str,
        per_instance: usize,
    ) -> anyhow::Result<SplitGt> {
        let root = ds.root().display().to_string();
        let sp = ds
            .split(split)
            .with_context(|| format!("{root} has no split {split}"))?;
        let mut gts = Vec::new();
        for scene in sp.scenes() {
            for &im_id in scene.frame_ids()? {
                let info = scene.gt_info(im_id)?;
                for (gt_id, g) in scene.gt(im_id)?.iter().enumerate() {
                    gts.push(GtRecord {
                        scene_id: scene.id(),
                        im_id,
                        gt_id: gt_id as u32,
                        obj_id: g.obj_id,
                        pose: g.pose,
                        visib_fract: info.and_then(|i| i.get(gt_id)).map(|i| i.visib_fract),
                    });
                }
            }
        }
        let sym = eval::default_symmetric_ids(ds);
        let ids: BTreeSet<u32> = gts.iter().map(|g| g.obj_id).collect();
        let keys: Vec<(u32, ModelKey, Vec<glam::DVec3>)> = ids
            .into_par_iter()
            .map(|id| -> anyhow::Result<_> {
                let diameter_mm = ds
                    .models_info()
                    .and_then(|mi| mi.get(&id))
                    .map(|m| m.diameter)
                    .with_context(|| {
                        format!(
                            "{}: obj_id {id} appears in the ground truth of split {split} but \
                             not in models_info.json",
                            ds.models_info_path().display()
                        )
                    })?;
                let pts = eval::metric_points(ds, id)
                    .with_context(|| format!("metric points of obj_id {id} of {root}"))?;
                let key = ModelKey {
                    points: pts.iter().map(|p| p.to_array().map(f64::to_bits)).collect(),
                    diameter_mm: diameter_mm.to_bits(),
                    symmetric: sym.contains(&id),
                };
                Ok((id, key, pts))
            })
            .collect::<anyhow::Result<_>>()?;
        let mut stale: Vec<(u32, ModelKey, Vec<glam::DVec3>, bool)> = Vec::new();
        for (id, key, pts) in keys {
            let same = self.keys.get(&id) == Some(&key);
            if !same {
                self.uses.remove(&id);
            }
            let n = gts.iter().filter(|g| g.obj_id == id).count();
            let uses = self.uses.entry(id).or_default();
            *uses += n * per_instance;
            let grid = *uses >= GRID_MIN_ESTIMATES;
            let has_grid = self.models.get(&id).is_some_and(EvalModel::has_grid);
            if !same || (grid && !has_grid) {
                stale.push((id, key, pts, grid));
            }
        }
        let built: Vec<(u32, ModelKey, EvalModel)> = stale
            .into_par_iter()
            .map(|(id, key, pts, grid)| -> anyhow::Result<_> {
                let diameter_m = f64::from_bits(key.diameter_mm) * 1e-3;
                let m = eval::eval_model_with(&pts, diameter_m, key.symmetric, grid)
                    .with_context(|| format!("{}", ds.model_path(id).display()))?;
                Ok((id, key, m))
            })
            .collect::<anyhow::Result<_>>()?;
        self.built += built.len();
        for (id, key, m) in built {
            self.keys.insert(id, key);
            self.models.insert(id, m);
        }
        Ok(SplitGt {
            gts,
            sym,
            diam: diameters_m(ds),
            root,
        })
    }

    /// Matches `ests` to the split's ground truth and gives every GT instance's row, sorted by
    /// (scene, image, gt id); a bin keeps the rows its filter contains.
    pub fn rows(&self, split: &SplitGt, ests: &[Estimate]) -> anyhow::Result<Vec<InstanceResult>> {
        let ests: Vec<EstRecord> = ests
            .iter()
            .map(|e| EstRecord {
                scene_id: e.scene_id,
                im_id: e.im_id,
                obj_id: e.obj_id,
                score: e.score,
                pose: e.pose,
            })
            .collect();
        let errors = eval::instance_errors(&split.gts, &ests, &self.models)
            .with_context(|| format!("scoring {}", split.root))?;
        Ok(errors
            .iter()
            .map(|r| to_row(r, &split.diam, &split.sym))
            .collect())
    }
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn to_row(r: &InstanceErrors, diam: &BTreeMap<u32, f64>, sym: &[u32]) -> InstanceResult {
    let ok = r.matched;
    InstanceResult {
        scene_id: r.scene_id,
        im_id: r.im_id,
        gt_id: r.gt_id,
        obj_id: r.obj_id,
        visib_fract: r.visib_fract.and_then(finite),
        adds_m: if ok { finite(r.adds) } else { None },
        ad_m: if ok { finite(r.ad) } else { None },
        diameter_m: diam.get(&r.obj_id).copied().unwrap_or(0.0),
        symmetric: sym.contains(&r.obj_id),
        re_deg: if ok { finite(r.re_deg) } else { None },
    }
}

/// A uniformly random rotation (Shoemake's method) from `rng`.
pub fn random_rotation(rng: &mut ChaCha8Rng) -> DMat3 {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let tau = std::f64::consts::TAU;
    let q = DQuat::from_xyzw(
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
        b * (tau * u3).cos(),
    )
    .normalize();
    DMat3::from_quat(q)
}

/// The centroid (camera frame, metres) of the observed depth points inside an instance's
/// visible mask: what a segmentation alone tells about where the object is.
fn observed_centroid(
    depth: &bico_dataset::DepthMap,
    mask: &image::GrayImage,
    camera: &bico_dataset::Intrinsics,
) -> Option<DVec3> {
    let mut sum = DVec3::ZERO;
    let mut n = 0usize;
    for (u, v, p) in mask.enumerate_pixels() {
        if p.0[0] == 0 || u >= depth.width || v >= depth.height {
            continue;
        }
        let z = depth.get(u, v) as f64;
        if z > 0.0 && z.is_finite() {
            sum += camera.back_project(u as f64, v as f64, z);
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

/// Both random baselines of a split, one estimate per GT instance each; an instance's pose
/// depends only on `(seed, scene, image, gt id)`.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomBaselines {
    /// The random-pose baseline (`random`): a uniformly random rotation placed at the centroid
    /// of the instance's observed depth points (its visible mask), or at the ground-truth
    /// translation when it has no valid depth. It knows where the object is (as a segmentation
    /// does) but guesses the orientation.
    pub random: Vec<Estimate>,
    /// The uninformed random-pose baseline (`random-scene`): a uniformly random rotation placed
    /// at a uniformly random valid depth point of the whole frame (back-projected), so it knows
    /// neither where the object is nor how it is turned: a pose drawn from the scene, not from
    /// the object. A frame without valid depth falls back to the ground-truth translation (then
    /// it is the `random` rule).
    pub random_scene: Vec<Estimate>,
}

/// Both random baselines of `split` in one pass: each depth image is read once, the images in
/// parallel; the estimates in the order of the split's scenes, images and GT ids.
pub fn random_baselines(ds: &Dataset, split: &str, seed: u64) -> anyhow::Result<RandomBaselines> {
    let sp = ds
        .split(split)
        .with_context(|| format!("{} has no split {split}", ds.root().display()))?;
    let mut images = Vec::new();
    for scene in sp.scenes() {
        for &im in scene.frame_ids()? {
            images.push((scene, im));
        }
    }
    let per_image: Vec<(Vec<Estimate>, Vec<Estimate>)> = images
        .par_iter()
        .map(|&(scene, im)| image_baselines(scene, im, seed))
        .collect::<anyhow::Result<_>>()?;
    let mut out = RandomBaselines {
        random: Vec::new(),
        random_scene: Vec::new(),
    };
    for (r, rs) in per_image {
        out.random.extend(r);
        out.random_scene.extend(rs);
    }
    Ok(out)
}

/// The two random baselines' estimates of one image, from one read of its depth.
fn image_baselines(
    scene: &bico_dataset::bop::Scene,
    im: u32,
    seed: u64,
) -> anyhow::Result<(Vec<Estimate>, Vec<Estimate>)> {
    let depth = scene.depth(im)?;
    let camera = scene.camera(im)?;
    // The frame's valid depth pixels (row-major indices), for `random-scene`.
    let valid: Vec<u32> = depth
        .as_ref()
        .map(|d| {
            d.data
                .iter()
                .enumerate()
                .filter(|(_, &z)| z > 0.0 && z.is_finite())
                .map(|(i, _)| i as u32)
                .collect()
        })
        .unwrap_or_default();
    let (mut random, mut random_scene) = (Vec::new(), Vec::new());
    for (gt_id, g) in scene.gt(im)?.iter().enumerate() {
        let estimate = |pose| Estimate {
            scene_id: scene.id(),
            im_id: im,
            obj_id: g.obj_id,
            score: 1.0,
            pose,
            time: -1.0,
        };
        let key = format!("{}/{}/{}", scene.id(), im, gt_id);
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, &key));
        let t = match (&depth, scene.mask_visib(im, gt_id as u32)?) {
            (Some(d), Some(m)) => observed_centroid(d, &m, &camera),
            _ => None,
        }
        .unwrap_or(g.pose.t);
        random.push(estimate(Pose::new(random_rotation(&mut rng), t)));

        let key = format!("scene/{}/{}/{}", scene.id(), im, gt_id);
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, &key));
        let r = random_rotation(&mut rng);
        let t = match &depth {
            Some(d) if !valid.is_empty() => {
                let i = valid[rng.random_range(0..valid.len())];
                let (u, v) = (i % d.width, i / d.width);
                camera.back_project(u as f64, v as f64, d.get(u, v) as f64)
            }
            _ => g.pose.t,
        };
        random_scene.push(estimate(Pose::new(r, t)));
    }
    Ok((random, random_scene))
}

/// The best, median and worst rows by ADD-S (failures are worst), as `(case, row)`.
pub fn pick_cases(rows: &[InstanceResult]) -> Vec<(&'static str, &InstanceResult)> {
    if rows.is_empty() {
        return Vec::new();
    }
    let mut sorted: Vec<&InstanceResult> = rows.iter().collect();
    sorted.sort_by(|a, b| {
        a.adds_or_inf()
            .total_cmp(&b.adds_or_inf())
            .then((a.scene_id, a.im_id, a.gt_id).cmp(&(b.scene_id, b.im_id, b.gt_id)))
    });
    let n = sorted.len();
    vec![
        ("best", sorted[0]),
        ("median", sorted[(n - 1) / 2]),
        ("worst", sorted[n - 1]),
    ]
}

/// Draws the overlays of `rows` (one variant on one bin) into `report_dir/overlays/` and
/// returns their records. `stem` prefixes the file names.
pub fn write_overlays(
    ds: &Dataset,
    split: &str,
    rows: &[InstanceResult],
    ests: &[Estimate],
    report_dir: &Path,
    stem: &str,
    variant: &str,
) -> anyhow::Result<Vec<Overlay>> {
    let dir = report_dir.join("overlays");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let sp = ds
        .split(split)
        .with_context(|| format!("{} has no split {split}", ds.root().display()))?;
    let mut out = Vec::new();
    let mut points_cache: BTreeMap<u32, Vec<DVec3>> = BTreeMap::new();
    for (case, row) in pick_cases(rows) {
        let scene = sp
            .scene(row.scene_id)
            .with_context(|| format!("split {split} has no scene {}", row.scene_id))?;
        let gt = scene.gt(row.im_id)?[row.gt_id as usize].pose;
        // The estimate shown: of this image and object, the one nearest the ground truth.
        let est = row.adds_m.and_then(|_| {
            ests.iter()
                .filter(|e| {
                    e.scene_id == row.scene_id && e.im_id == row.im_id && e.obj_id == row.obj_id
                })
                .min_by(|a, b| {
                    (a.pose.t - gt.t)
                        .length()
                        .total_cmp(&(b.pose.t - gt.t).length())
                })
                .map(|e| e.pose)
        });
        if let std::collections::btree_map::Entry::Vacant(v) = points_cache.entry(row.obj_id) {
            v.insert(eval::metric_points(ds, row.obj_id)?);
        }
        let rgb = scene.rgb(row.im_id)?;
        let camera = scene.camera(row.im_id)?;
        let caption = format!(
            "{variant} {case}: {}",
            row.adds_m
                .map_or("FAILED".to_string(), |e| format!("ADD-S {:.1} MM", e * 1e3))
        );
        let img = draw_overlay(&OverlayInput {
            rgb: &rgb,
            camera: &camera,
            model_points: &points_cache[&row.obj_id],
            diameter_m: row.diameter_m,
            gt: &gt,
            est: est.as_ref(),
            caption: &caption,
        });
        let file = format!("overlays/{stem}_{case}.png");
        save_png(&img, &report_dir.join(&file))?;
        out.push(Overlay {
            case: case.to_string(),
            file,
            scene_id: row.scene_id,
            im_id: row.im_id,
            gt_id: row.gt_id,
            adds_m: row.adds_m,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::stats::tests::synthetic_rows;

    /// The shared scorer gives the rows of the one-call `score_bop` path (the study's former
    /// scoring: score the split, keep a bin's instances by their raw visible fraction, convert),
    /// for every bin filter, with estimates that miss some instances and double others.
    #[test]
    fn scorer_rows_equal_score_bop() {
        let Some(root) = bico_dataset::real_data_dir() else {
            return;
        };
        let ds = Dataset::open(&root.join("ycbv")).unwrap();
        let mut ests = random_baselines(&ds, "test", 3).unwrap().random;
        let extra: Vec<Estimate> = ests
            .iter()
            .step_by(3)
            .map(|e| Estimate {
                score: 0.5,
                pose: Pose::new(e.pose.r, e.pose.t + DVec3::new(0.01, 0.0, 0.0)),
                ..*e
            })
            .collect();
        ests.retain(|e| e.im_id % 4 != 1);
        ests.extend(extra);
        let diam = diameters_m(&ds);
        let sym = eval::default_symmetric_ids(&ds);
        let report = eval::score_bop(&ds, "test", &ests, None).unwrap();
        // First with too few estimates announced for a grid (tree-only indices), then with
        // enough (the grid built): the same rows bit for bit, and those of score_bop.
        let mut scorer = Scorer::new();
        let split = scorer.split(&ds, "test", 1).unwrap();
        let built = scorer.indices_built();
        assert!(built > 0);
        assert!(scorer.models.values().all(|m| !m.has_grid()));
        let rows = scorer.rows(&split, &ests).unwrap();
        // A second read of the split reuses every index and gives the same records.
        assert_eq!(scorer.split(&ds, "test", 0).unwrap(), split);
        assert_eq!(scorer.indices_built(), built);
        assert_eq!(
            scorer.split(&ds, "test", GRID_MIN_ESTIMATES).unwrap(),
            split
        );
        assert_eq!(scorer.indices_built(), 2 * built);
        assert!(scorer.models.values().all(|m| m.has_grid()));
        assert_eq!(scorer.rows(&split, &ests).unwrap(), rows);
        for filter in [
            BinFilter::All,
            BinFilter::Visib([0.0, 0.5]),
            BinFilter::Visib([0.5, 1.0]),
        ] {
            let want: Vec<InstanceResult> = report
                .instances
                .iter()
                .filter(|r| filter.contains(r.visib_fract))
                .map(|r| to_row(r, &diam, &sym))
                .collect();
            let got: Vec<InstanceResult> = rows
                .iter()
                .filter(|r| filter.contains(r.visib_fract))
                .cloned()
                .collect();
            assert!(!want.is_empty());
            assert_eq!(got, want, "{filter:?}");
        }
        assert!(
            rows.iter().any(|r| r.adds_m.is_none()),
            "some instances missed"
        );
    }

    #[test]
    fn bin_filter_edges() {
        let b = BinFilter::Visib([0.8, 0.9]);
        assert!(b.contains(Some(0.8)) && !b.contains(Some(0.9)) && !b.contains(None));
        let top = BinFilter::Visib([0.9, 1.0]);
        assert!(top.contains(Some(1.0)));
        assert!(BinFilter::All.contains(Some(0.1)) && !BinFilter::All.contains(Some(0.05)));
    }

    #[test]
    fn random_rotations_are_orthonormal_and_spread_out() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut mean_trace = 0.0;
        for _ in 0..2000 {
            let r = random_rotation(&mut rng);
            assert!(bico_dataset::pose::orthonormality_error(&r) < 1e-9);
            assert!((r.determinant() - 1.0).abs() < 1e-9);
            mean_trace += (r.x_axis.x + r.y_axis.y + r.z_axis.z) / 2000.0;
        }
        // Uniform on SO(3): E[R] = 0, so E[trace] = 0 (a fixed rotation would give 3).
        assert!(mean_trace.abs() < 0.1, "{mean_trace}");
    }

    #[test]
    fn cases_are_ordered_and_failures_are_worst() {
        let rows = synthetic_rows(11, 0.01, 4, 3);
        let c = pick_cases(&rows);
        assert_eq!(c.len(), 3);
        assert!(c[0].1.adds_or_inf() <= c[1].1.adds_or_inf());
        assert!(c[2].1.adds_m.is_none());
        assert!(pick_cases(&[]).is_empty());
    }
}
