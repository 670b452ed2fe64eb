//! Scoring pose estimates against ground truth: matching estimates to GT instances, the
//! per-instance errors (ADD, ADD-S, ADD(-S), rotation and translation errors) and their summaries
//! per object and pooled (ADD/ADD-S/ADD(-S) AUC, ADD-S < 2 cm, ADD(-S) < 0.1 d).
//!
//! Matching follows BOP19: per (scene, image, object), estimates are taken in order of decreasing
//! score and each takes the not-yet-matched GT instance with the lowest ADD(-S) error; at most as
//! many estimates as GT instances are used. A GT instance left without an estimate gets infinite
//! errors, so it counts as a failure in every summary and stays in the sample count.
//!
//! Everything here is in metres and degrees only where a name says so. The scoring itself works
//! on records that callers hand it ([`crate::bop`] converts files to records); the one place it
//! reads files is [`metric_points`], which loads an object's metric point set (a YCB-Video
//! `points.xyz` or the model's vertices, millimetres on disk, metres here).

pub mod bop19;

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::Serialize;

use crate::metrics::{
    self, auc_ycb, fraction_below, re_te, AddsDirection, AddsIndex, ADDS_2CM_THRESHOLD_M,
    YCB_AUC_MAX_M,
};
use crate::pose::Pose;

/// One ground-truth instance.
#[derive(Debug, Clone, PartialEq)]
pub struct GtRecord {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Position of the instance in the image's `scene_gt` list.
    pub gt_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Model-to-camera pose, metres.
    pub pose: Pose,
    /// Visible fraction from `scene_gt_info`, when known.
    pub visib_fract: Option<f64>,
}

/// One estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct EstRecord {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Confidence; higher is matched first.
    pub score: f64,
    /// Model-to-camera pose, metres.
    pub pose: Pose,
}

/// What scoring needs to know about one object.
#[derive(Debug)]
pub struct EvalModel {
    /// Diameter, metres.
    pub diameter: f64,
    /// Scored with ADD-S inside ADD(-S).
    pub symmetric: bool,
    /// The metric point set with its k-d tree.
    pub index: AddsIndex,
}

/// Errors of one GT instance. Infinite when it has no estimate.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct InstanceErrors {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// GT index within the image.
    pub gt_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Visible fraction, when known.
    pub visib_fract: Option<f64>,
    /// Whether an estimate was matched.
    pub matched: bool,
    /// ADD, metres.
    pub add: f64,
    /// ADD-S (GT → estimate nearest neighbours), metres.
    pub adds: f64,
    /// ADD(-S): ADD-S for symmetric objects, ADD otherwise, metres.
    pub ad: f64,
    /// Rotation error, degrees.
    pub re_deg: f64,
    /// Translation error, metres.
    pub te_m: f64,
}

/// Errors of scoring.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EvalError {
    /// A GT instance's object has no model.
    #[error("obj_id {0} appears in the ground truth but has no model")]
    UnknownObject(u32),
    /// A non-finite GT pose.
    #[error("ground truth pose of scene {scene_id} image {im_id} gt {gt_id} is not finite")]
    NonFiniteGt {
        /// Scene id.
        scene_id: u32,
        /// Image id.
        im_id: u32,
        /// GT index.
        gt_id: u32,
    },
}

/// Why an estimate was not used by [`score`].
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum UnscoredReason {
    /// Its (scene, image) has no ground truth in the split.
    NoGtImage,
    /// Its image has ground truth, but no instance of its object.
    NoGtObject,
    /// Its pose is not finite.
    NonFinitePose,
    /// Its (scene, image, object) has more estimates than GT instances and it came after the
    /// first `n_gt` in the [`estimate_order`]: ignored by the protocol.
    BeyondGtCount,
}

impl UnscoredReason {
    /// True when the estimate cannot be scored at all (as opposed to ignored by the protocol).
    pub fn is_unscorable(self) -> bool {
        !matches!(self, UnscoredReason::BeyondGtCount)
    }

    /// A short human description.
    pub fn describe(self) -> &'static str {
        match self {
            UnscoredReason::NoGtImage => "no ground truth for this scene_id and im_id",
            UnscoredReason::NoGtObject => "no GT instance of this obj_id in the image",
            UnscoredReason::NonFinitePose => "non-finite pose",
            UnscoredReason::BeyondGtCount => {
                "more estimates than GT instances for this image and object; lower in the order"
            }
        }
    }
}

/// An estimate that [`score`] did not use, with its position in the caller's slice.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Unscored {
    /// Index into the estimates given to [`score`] (file order for `bico score`).
    pub index: usize,
    /// The line of the results file, where the caller knows it ([`score`] leaves it `None`).
    pub line: Option<u64>,
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Why.
    pub reason: UnscoredReason,
}

/// The order in which the estimates of one (scene, image, object) take GT instances: decreasing
/// score, and among equal scores the lexicographically smallest pose first, comparing the BOP
/// row (the 9 numbers of R row-major, then the 3 of t) number by number. The result depends on
/// the estimates only, never on their order in the file.
pub fn estimate_order(a: &EstRecord, b: &EstRecord) -> std::cmp::Ordering {
    b.score.total_cmp(&a.score).then_with(|| {
        let key = |e: &EstRecord| {
            let mut k = [0.0; 12];
            k[..9].copy_from_slice(&crate::pose::mat3_to_row_major(&e.pose.r));
            k[9..].copy_from_slice(&e.pose.t.to_array());
            k
        };
        let (ka, kb) = (key(a), key(b));
        ka.iter()
            .zip(&kb)
            .map(|(x, y)| x.total_cmp(y))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
    })
}

/// What matching needs of one object: its diameter, whether it is symmetric, and its point
/// index (absent for an object none of whose GT instances has an estimate: its instances are
/// all failures without any distance computed).
struct ObjRef<'a> {
    diameter: f64,
    symmetric: bool,
    index: Option<&'a AddsIndex>,
}

type ObjRefs<'a> = BTreeMap<u32, ObjRef<'a>>;

fn obj_refs(models: &BTreeMap<u32, EvalModel>) -> ObjRefs<'_> {
    models
        .iter()
        .map(|(id, m)| {
            (
                *id,
                ObjRef {
                    diameter: m.diameter,
                    symmetric: m.symmetric,
                    index: Some(&m.index),
                },
            )
        })
        .collect()
}

/// Matches estimates to GT and computes every instance's errors.
///
/// Estimates with a non-finite pose, or for an object with no model, never match (their GT
/// counts as a failure). The output is sorted by (scene, image, gt_id). [`score`] also lists
/// the estimates that were not used.
pub fn instance_errors(
    gts: &[GtRecord],
    ests: &[EstRecord],
    models: &BTreeMap<u32, EvalModel>,
) -> Result<Vec<InstanceErrors>, EvalError> {
    Ok(instance_errors_impl(gts, ests, &obj_refs(models))?.0)
}

fn instance_errors_impl(
    gts: &[GtRecord],
    ests: &[EstRecord],
    models: &ObjRefs<'_>,
) -> Result<(Vec<InstanceErrors>, Vec<Unscored>), EvalError> {
    type Key = (u32, u32, u32);
    type Group<'a> = (Vec<&'a GtRecord>, Vec<(usize, &'a EstRecord)>);
    let mut groups: BTreeMap<Key, Group<'_>> = BTreeMap::new();
    let mut images = std::collections::BTreeSet::new();
    for g in gts {
        if !models.contains_key(&g.obj_id) {
            return Err(EvalError::UnknownObject(g.obj_id));
        }
        if !g.pose.is_finite() {
            return Err(EvalError::NonFiniteGt {
                scene_id: g.scene_id,
                im_id: g.im_id,
                gt_id: g.gt_id,
            });
        }
        images.insert((g.scene_id, g.im_id));
        groups
            .entry((g.scene_id, g.im_id, g.obj_id))
            .or_default()
            .0
            .push(g);
    }
    let mut unscored = Vec::new();
    for (index, e) in ests.iter().enumerate() {
        let reason = match groups.get_mut(&(e.scene_id, e.im_id, e.obj_id)) {
            Some(group) if e.pose.is_finite() => {
                group.1.push((index, e));
                continue;
            }
            Some(_) => UnscoredReason::NonFinitePose,
            None if images.contains(&(e.scene_id, e.im_id)) => UnscoredReason::NoGtObject,
            None => UnscoredReason::NoGtImage,
        };
        unscored.push(Unscored {
            index,
            line: None,
            scene_id: e.scene_id,
            im_id: e.im_id,
            obj_id: e.obj_id,
            reason,
        });
    }
    // Work through the groups object by object: each model's index (a few megabytes) then
    // stays in cache while its estimates are scored, instead of every consecutive group pulling
    // another model's index from memory. The output is sorted below, so the order is unchanged.
    let mut groups: Vec<_> = groups.into_iter().collect();
    groups.sort_by_key(|((scene, im, obj), _)| (*obj, *scene, *im));
    let matched: Vec<(Vec<InstanceErrors>, Vec<Unscored>)> = groups
        .par_iter()
        .map(|(_, (g, e))| match_group(g, e, models))
        .collect();
    let mut out = Vec::with_capacity(gts.len());
    for (rows, dropped) in matched {
        out.extend(rows);
        unscored.extend(dropped);
    }
    out.sort_by_key(|r| (r.scene_id, r.im_id, r.gt_id));
    unscored.sort_by_key(|u| u.index);
    Ok((out, unscored))
}

fn match_group(
    gts: &[&GtRecord],
    ests: &[(usize, &EstRecord)],
    models: &ObjRefs<'_>,
) -> (Vec<InstanceErrors>, Vec<Unscored>) {
    let model = &models[&gts[0].obj_id];
    let mut ests: Vec<(usize, &EstRecord)> = ests.to_vec();
    // Decreasing score, ties by the pose: independent of the file order.
    ests.sort_by(|a, b| estimate_order(a.1, b.1).then(a.0.cmp(&b.0)));
    let unused = |(index, e): (usize, &EstRecord), reason| Unscored {
        index,
        line: None,
        scene_id: e.scene_id,
        im_id: e.im_id,
        obj_id: e.obj_id,
        reason,
    };
    let mut dropped: Vec<Unscored> = ests
        .split_off(ests.len().min(gts.len()))
        .into_iter()
        .map(|e| unused(e, UnscoredReason::BeyondGtCount))
        .collect();
    let mut result: Vec<Option<InstanceErrors>> = vec![None; gts.len()];
    match model.index {
        // Only objects without any estimate lack an index; keep the estimates accounted for.
        None => dropped.extend(
            ests.drain(..)
                .map(|e| unused(e, UnscoredReason::NoGtObject)),
        ),
        Some(index) => {
            for (_, e) in ests {
                let mut best: Option<(usize, f64, f64, f64)> = None;
                for (i, g) in gts.iter().enumerate() {
                    if result[i].is_some() {
                        continue;
                    }
                    let (add, adds) = index.add_and_adds(&e.pose, &g.pose, AddsDirection::GtToEst);
                    let ad = if model.symmetric { adds } else { add };
                    if best.is_none_or(|b| ad < b.3) {
                        best = Some((i, add, adds, ad));
                    }
                }
                if let Some((i, add, adds, ad)) = best {
                    let g = gts[i];
                    let (re, te) = re_te(&e.pose, &g.pose);
                    result[i] = Some(InstanceErrors {
                        scene_id: g.scene_id,
                        im_id: g.im_id,
                        gt_id: g.gt_id,
                        obj_id: g.obj_id,
                        visib_fract: g.visib_fract,
                        matched: true,
                        add,
                        adds,
                        ad,
                        re_deg: re,
                        te_m: te,
                    });
                }
            }
        }
    }
    let rows = result
        .into_iter()
        .zip(gts)
        .map(|(r, g)| {
            r.unwrap_or(InstanceErrors {
                scene_id: g.scene_id,
                im_id: g.im_id,
                gt_id: g.gt_id,
                obj_id: g.obj_id,
                visib_fract: g.visib_fract,
                matched: false,
                add: f64::INFINITY,
                adds: f64::INFINITY,
                ad: f64::INFINITY,
                re_deg: f64::INFINITY,
                te_m: f64::INFINITY,
            })
        })
        .collect();
    (rows, dropped)
}

/// Accuracy summary of a set of instances.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// Number of GT instances (failures included).
    pub n: usize,
    /// Number with a matched estimate.
    pub n_matched: usize,
    /// ADD AUC (YCB-Video toolbox, to 0.1 m), percent.
    pub add_auc: f64,
    /// ADD-S AUC, percent.
    pub adds_auc: f64,
    /// ADD(-S) AUC, percent.
    pub ad_auc: f64,
    /// Fraction with ADD-S < 2 cm, percent.
    pub adds_lt_2cm: f64,
    /// Fraction with ADD(-S) < 0.1 × diameter, percent.
    pub ad_lt_01d: f64,
    /// Median rotation error over matched instances, degrees (NaN when none matched).
    pub median_re_deg: f64,
    /// Median translation error over matched instances, metres (NaN when none matched).
    pub median_te_m: f64,
}

/// Summarises instances; `diameter` gives each instance's object diameter in metres.
pub fn summarize(rows: &[&InstanceErrors], diameter: impl Fn(u32) -> f64) -> Summary {
    let col = |f: fn(&InstanceErrors) -> f64| rows.iter().map(|r| f(r)).collect::<Vec<f64>>();
    let adds = col(|r| r.adds);
    let ad = col(|r| r.ad);
    let n = rows.len();
    let ad_ok = rows
        .iter()
        .filter(|r| r.ad < 0.1 * diameter(r.obj_id))
        .count();
    let matched: Vec<&&InstanceErrors> = rows.iter().filter(|r| r.matched).collect();
    let pct = |x: f64| 100.0 * x;
    Summary {
        n,
        n_matched: matched.len(),
        add_auc: auc_ycb(&col(|r| r.add), YCB_AUC_MAX_M),
        adds_auc: auc_ycb(&adds, YCB_AUC_MAX_M),
        ad_auc: auc_ycb(&ad, YCB_AUC_MAX_M),
        adds_lt_2cm: pct(fraction_below(&adds, ADDS_2CM_THRESHOLD_M)),
        ad_lt_01d: if n == 0 {
            0.0
        } else {
            pct(ad_ok as f64 / n as f64)
        },
        median_re_deg: crate::metrics::median(
            &matched.iter().map(|r| r.re_deg).collect::<Vec<_>>(),
        ),
        median_te_m: crate::metrics::median(&matched.iter().map(|r| r.te_m).collect::<Vec<_>>()),
    }
}

/// Scores per object and pooled over all instances (PoseCNN's "ALL", not a mean over objects).
#[derive(Debug, Clone, Serialize)]
pub struct ScoreReport {
    /// Per object id.
    pub per_object: BTreeMap<u32, Summary>,
    /// Pooled over every instance.
    pub overall: Summary,
    /// Per visible-fraction bin `[0.1 k, 0.1 (k + 1))` (the last bin includes 1.0), for instances
    /// whose visible fraction is known.
    pub per_visib_bin: Vec<(f64, f64, Summary)>,
    /// Object ids scored with ADD-S inside ADD(-S).
    pub symmetric_obj_ids: Vec<u32>,
    /// Every instance's errors.
    pub instances: Vec<InstanceErrors>,
    /// Every estimate that was not used, in input order: those that cannot be scored (no GT,
    /// non-finite pose; see [`UnscoredReason::is_unscorable`]) and those the protocol ignores
    /// (more estimates than GT instances).
    pub unscored: Vec<Unscored>,
}

/// Matches, computes errors and summarises.
pub fn score(
    gts: &[GtRecord],
    ests: &[EstRecord],
    models: &BTreeMap<u32, EvalModel>,
) -> Result<ScoreReport, EvalError> {
    score_impl(gts, ests, &obj_refs(models))
}

fn score_impl(
    gts: &[GtRecord],
    ests: &[EstRecord],
    models: &ObjRefs<'_>,
) -> Result<ScoreReport, EvalError> {
    let (instances, unscored) = instance_errors_impl(gts, ests, models)?;
    let diam = |id: u32| models.get(&id).map_or(f64::NAN, |m| m.diameter);
    let mut by_obj: BTreeMap<u32, Vec<&InstanceErrors>> = BTreeMap::new();
    for r in &instances {
        by_obj.entry(r.obj_id).or_default().push(r);
    }
    let per_object = by_obj
        .iter()
        .map(|(id, rows)| (*id, summarize(rows, diam)))
        .collect();
    let all: Vec<&InstanceErrors> = instances.iter().collect();
    let overall = summarize(&all, diam);
    let mut per_visib_bin = Vec::new();
    for k in 0..10 {
        let lo = k as f64 / 10.0;
        let hi = (k + 1) as f64 / 10.0;
        let rows: Vec<&InstanceErrors> = instances
            .iter()
            .filter(|r| {
                r.visib_fract
                    .is_some_and(|v| v >= lo && (v < hi || (k == 9 && v <= 1.0)))
            })
            .collect();
        if !rows.is_empty() {
            per_visib_bin.push((lo, hi, summarize(&rows, diam)));
        }
    }
    Ok(ScoreReport {
        per_object,
        overall,
        per_visib_bin,
        symmetric_obj_ids: models
            .iter()
            .filter(|(_, m)| m.symmetric)
            .map(|(id, _)| *id)
            .collect(),
        instances,
        unscored,
    })
}

impl std::fmt::Display for ScoreReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{:>7} {:>6} {:>7} {:>8} {:>8} {:>9} {:>9} {:>11} {:>8} {:>8}",
            "obj_id",
            "n",
            "matched",
            "ADD AUC",
            "ADD-S AUC",
            "ADD(-S)AUC",
            "<2cm %",
            "<0.1d %",
            "RE° med",
            "TE mm"
        )?;
        let line = |f: &mut std::fmt::Formatter<'_>, name: String, s: &Summary| {
            writeln!(
                f,
                "{:>7} {:>6} {:>7} {:>8.2} {:>9.2} {:>10.2} {:>9.2} {:>11.2} {:>8.2} {:>8.2}",
                name,
                s.n,
                s.n_matched,
                s.add_auc,
                s.adds_auc,
                s.ad_auc,
                s.adds_lt_2cm,
                s.ad_lt_01d,
                s.median_re_deg,
                s.median_te_m * 1e3
            )
        };
        for (id, s) in &self.per_object {
            let sym = if self.symmetric_obj_ids.contains(id) {
                "*"
            } else {
                ""
            };
            line(f, format!("{id}{sym}"), s)?;
        }
        line(f, "ALL".into(), &self.overall)?;
        writeln!(
            f,
            "(* = symmetric: ADD-S inside ADD(-S); AUC: YCB-Video toolbox to 0.1 m; ALL pools instances)"
        )
    }
}

/// Convenience: the metric point set's index for a model, as scoring needs it.
pub fn eval_model(
    points: &[glam::DVec3],
    diameter: f64,
    symmetric: bool,
) -> Result<EvalModel, metrics::MetricsError> {
    eval_model_with(points, diameter, symmetric, true)
}

/// [`eval_model`], with the nearest-neighbour grid only when `with_grid` (see
/// [`AddsIndex::from_f64_with`]: the same errors, bit for bit, either way).
pub fn eval_model_with(
    points: &[glam::DVec3],
    diameter: f64,
    symmetric: bool,
    with_grid: bool,
) -> Result<EvalModel, metrics::MetricsError> {
    Ok(EvalModel {
        diameter,
        symmetric,
        index: AddsIndex::from_f64_with(points, with_grid)?,
    })
}

impl EvalModel {
    /// Whether its ADD-S queries can use the nearest-neighbour grid.
    pub fn has_grid(&self) -> bool {
        self.index.has_grid()
    }
}

/// Errors of scoring a BOP dataset.
#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    /// Reading the dataset failed.
    #[error(transparent)]
    Bop(#[from] crate::bop::BopError),
    /// A model could not be loaded.
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    /// A metric point set is unusable.
    #[error("{file}: {source}")]
    Metrics {
        /// The model or point file.
        file: String,
        /// What is wrong.
        #[source]
        source: metrics::MetricsError,
    },
    /// Matching failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// The split does not exist.
    #[error("{root}: no split `{split}` (found: {found})")]
    NoSplit {
        /// Dataset root.
        root: String,
        /// The split asked for.
        split: String,
        /// The splits present.
        found: String,
    },
    /// An object of the ground truth is not in models_info.json.
    #[error("{file}: obj_id {obj_id} appears in the ground truth but not in models_info.json")]
    UnknownObject {
        /// models_info.json path.
        file: String,
        /// The object.
        obj_id: u32,
    },
}

/// The symmetric-object list used inside ADD(-S) when the caller gives none: the PoseCNN list of
/// `dataset_info.json` (the YCB-Video convention), else its `symmetric_obj_ids`, else its BOP
/// list, else every object with a symmetry in `models_info.json`.
pub fn default_symmetric_ids(ds: &crate::bop::Dataset) -> Vec<u32> {
    if let Some(info) = ds.dataset_info() {
        if let Some(ids) = [
            &info.symmetric_obj_ids_posecnn,
            &info.symmetric_obj_ids,
            &info.symmetric_obj_ids_bop,
        ]
        .into_iter()
        .flatten()
        .next()
        {
            return ids.clone();
        }
    }
    ds.models_info()
        .map(|mi| {
            mi.iter()
                .filter(|(_, m)| {
                    m.symmetries_discrete
                        .as_ref()
                        .is_some_and(|v| !v.is_empty())
                        || m.symmetries_continuous
                            .as_ref()
                            .is_some_and(|v| !v.is_empty())
                })
                .map(|(id, _)| *id)
                .collect()
        })
        .unwrap_or_default()
}

/// Maximum number of lines of a YCB-Video `points.xyz` used, as the toolbox does.
pub const YCB_POINTS_XYZ_LINES: usize = 2620;

/// The metric point set of an object, metres, f64: `models/obj_{id:06}_points.xyz` (first 2620
/// points, the YCB-Video toolbox set) when present, else the model's vertices (the BOP
/// convention). Millimetres become metres by an f64 `1e-3` applied to the numbers as read (an f32
/// `1e-3` would make every point 4.75e-8 too long), as the BOP toolkit scales in float64.
pub fn metric_points(
    ds: &crate::bop::Dataset,
    obj_id: u32,
) -> Result<Vec<glam::DVec3>, ScoreError> {
    let model = ds.model_path(obj_id);
    let xyz = model.with_file_name(format!("obj_{obj_id:06}_points.xyz"));
    if xyz.is_file() {
        let mut pts =
            metrics::read_xyz_f64(&xyz, metrics::MM_TO_M).map_err(|e| ScoreError::Metrics {
                file: xyz.display().to_string(),
                source: e,
            })?;
        pts.truncate(YCB_POINTS_XYZ_LINES);
        return Ok(pts);
    }
    Ok(crate::mesh::Mesh::load(&model, 1.0)?
        .positions
        .iter()
        .map(|p| p.as_dvec3() * metrics::MM_TO_M)
        .collect())
}

/// Scores BOP19 estimates against the ground truth of `split` of a BOP dataset.
///
/// `symmetric` lists the objects scored with ADD-S inside ADD(-S); `None` takes them from the
/// dataset ([`default_symmetric_ids`]).
///
/// ```
/// use bico_dataset::bop::{self, Dataset};
/// use bico_dataset::eval::score_bop;
/// # use bico_dataset::bop::{DatasetWriter, FrameData, GtInstance, ModelInfo, ModelsInfo};
/// # use bico_dataset::{Intrinsics, Mesh, Pose};
/// # use glam::{DVec3, Vec3};
/// # let tmp = tempfile::tempdir()?;
/// # let root = tmp.path();
/// # // The smallest dataset: one object (a 5 cm tetrahedron), one frame of split `test`, the
/// # // object 0.5 m in front of the camera.
/// # let mut w = DatasetWriter::create(root, "test")?;
/// # let tetra = Mesh {
/// #     positions: vec![Vec3::ZERO, Vec3::X * 0.05, Vec3::Y * 0.05, Vec3::Z * 0.05],
/// #     indices: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
/// #     ..Default::default()
/// # };
/// # tetra.write_ply(&root.join("models/obj_000001.ply"), 1e-3)?;
/// # let info = ModelInfo {
/// #     diameter: 50.0 * 2f64.sqrt(),
/// #     min_x: 0.0, min_y: 0.0, min_z: 0.0, size_x: 50.0, size_y: 50.0, size_z: 50.0,
/// #     symmetries_discrete: None, symmetries_continuous: None,
/// # };
/// # w.write_models_info(&ModelsInfo::from([(1, info)]))?;
/// # let gt = GtInstance { obj_id: 1, pose: Pose::from_translation(DVec3::new(0.0, 0.0, 0.5)) };
/// # let frame = FrameData {
/// #     camera: Intrinsics::new(40.0, 40.0, 8.0, 8.0, 16, 16)?,
/// #     depth_scale: 1.0, cam_w2c: None, gt: vec![gt], gt_info: vec![],
/// #     rgb: &image::RgbImage::new(16, 16), rgb_format: bop::RgbFormat::Png, depth: None,
/// #     masks: vec![], masks_visib: vec![], bico: None,
/// # };
/// # w.write_frame(0, 0, frame)?;
/// # w.finish()?;
/// // A dataset whose test split has object 1 at 0.5 m in image 0 of scene 0, and a results CSV
/// // (rotation row-major, translation in mm) estimating it 2 mm off along x.
/// let ds = Dataset::open(root)?;
/// let csv = root.join("mine_ds-test.csv");
/// let line = "0,0,1,0.9,1 0 0 0 1 0 0 0 1,2 0 500,0.1";
/// std::fs::write(&csv, format!("{}\n{line}\n", bop::results::RESULTS_HEADER))?;
/// let estimates = bop::read_results(&csv)?;
/// let report = score_bop(&ds, "test", &estimates, None)?;
/// assert_eq!((report.overall.n, report.overall.n_matched), (1, 1));
/// assert!((report.overall.median_te_m - 0.002).abs() < 1e-9);
/// assert_eq!(report.overall.ad_lt_01d, 100.0); // 2 mm is under 0.1 × the 71 mm diameter
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn score_bop(
    ds: &crate::bop::Dataset,
    split: &str,
    estimates: &[crate::bop::Estimate],
    symmetric: Option<&[u32]>,
) -> Result<ScoreReport, ScoreError> {
    let sp = ds.split(split).ok_or_else(|| ScoreError::NoSplit {
        root: ds.root().display().to_string(),
        split: split.to_string(),
        found: ds
            .splits()
            .iter()
            .map(|s| s.name().to_string())
            .collect::<Vec<_>>()
            .join(", "),
    })?;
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
    let sym: Vec<u32> = match symmetric {
        Some(s) => s.to_vec(),
        None => default_symmetric_ids(ds),
    };
    let ests: Vec<EstRecord> = estimates
        .iter()
        .map(|e| EstRecord {
            scene_id: e.scene_id,
            im_id: e.im_id,
            obj_id: e.obj_id,
            score: e.score,
            pose: e.pose,
        })
        .collect();
    // Only objects with an estimate that can meet one of their GT instances need the metric
    // points and their index (about half a CPU-second per model to build); the instances of
    // the other objects are failures whatever the points are.
    let gt_keys: std::collections::BTreeSet<(u32, u32, u32)> = gts
        .iter()
        .map(|g| (g.scene_id, g.im_id, g.obj_id))
        .collect();
    let needed: std::collections::BTreeSet<u32> = ests
        .iter()
        .filter(|e| e.pose.is_finite() && gt_keys.contains(&(e.scene_id, e.im_id, e.obj_id)))
        .map(|e| e.obj_id)
        .collect();
    let obj_ids: std::collections::BTreeSet<u32> = gts.iter().map(|g| g.obj_id).collect();
    let mut diameters = BTreeMap::new();
    for &id in &obj_ids {
        let diameter_mm = ds
            .models_info()
            .and_then(|mi| mi.get(&id))
            .map(|m| m.diameter)
            .ok_or_else(|| ScoreError::UnknownObject {
                file: ds.models_info_path().display().to_string(),
                obj_id: id,
            })?;
        diameters.insert(id, diameter_mm * 1e-3);
    }
    let loaded: Vec<(u32, EvalModel)> = needed
        .par_iter()
        .map(|&id| -> Result<(u32, EvalModel), ScoreError> {
            let pts = metric_points(ds, id)?;
            let m = eval_model(&pts, diameters[&id], sym.contains(&id)).map_err(|e| {
                ScoreError::Metrics {
                    file: ds.model_path(id).display().to_string(),
                    source: e,
                }
            })?;
            Ok((id, m))
        })
        .collect::<Result<_, _>>()?;
    let loaded: BTreeMap<u32, EvalModel> = loaded.into_iter().collect();
    let refs: ObjRefs<'_> = obj_ids
        .iter()
        .map(|&id| {
            (
                id,
                ObjRef {
                    diameter: diameters[&id],
                    symmetric: sym.contains(&id),
                    index: loaded.get(&id).map(|m| &m.index),
                },
            )
        })
        .collect();
    Ok(score_impl(&gts, &ests, &refs)?)
}

/// Models, ground truth and estimates of a synthetic scoring workload.
pub type ScoreWorkload = (BTreeMap<u32, EvalModel>, Vec<GtRecord>, Vec<EstRecord>);

/// The synthetic scoring workload of `bico bench score` and the score criterion bench: 10
/// objects of 2,620 points in a 10 cm cube (every third one symmetric), `n` GT instances with
/// one estimate each, within about 0.1 rad and 2 cm of the truth. Deterministic in `seed`; reads
/// no file. For benchmarks only.
pub fn synthetic_workload(
    n: usize,
    seed: u64,
) -> Result<ScoreWorkload, crate::metrics::MetricsError> {
    // A small deterministic generator keeps the workload independent of any RNG crate version.
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let n_obj = 10u32;
    let mut models = BTreeMap::new();
    for id in 1..=n_obj {
        let pts: Vec<glam::DVec3> = (0..2620)
            .map(|_| {
                glam::Vec3::new(next() as f32, next() as f32, next() as f32).as_dvec3() * 0.1 - 0.05
            })
            .collect();
        models.insert(id, eval_model(&pts, 0.17, id % 3 == 0)?);
    }
    let mut gts = Vec::with_capacity(n);
    let mut ests = Vec::with_capacity(n);
    for i in 0..n {
        let obj_id = 1 + (i as u32 % n_obj);
        let axis = glam::DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
        let gt = Pose::new(
            glam::DMat3::from_axis_angle(axis.normalize(), next() * 3.0),
            glam::DVec3::new(next() - 0.5, next() - 0.5, 0.5 + next()),
        );
        let off = Pose::from_axis_angle(glam::DVec3::new(next(), next(), 1.0), 0.1 * next());
        let mut est = gt.compose(&off);
        est.t += glam::DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * 0.04;
        let (scene_id, im_id) = ((i / 10_000) as u32, (i / n_obj as usize) as u32);
        gts.push(GtRecord {
            scene_id,
            im_id,
            gt_id: i as u32 % n_obj,
            obj_id,
            pose: gt,
            visib_fract: Some(next()),
        });
        ests.push(EstRecord {
            scene_id,
            im_id,
            obj_id,
            score: next(),
            pose: est,
        });
    }
    Ok((models, gts, ests))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn cube_points() -> Vec<DVec3> {
        let mut v = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                for k in 0..5 {
                    v.push(DVec3::new(i as f64, j as f64, k as f64) * 0.01 - 0.02);
                }
            }
        }
        v
    }

    fn gt(im: u32, gt_id: u32, obj: u32, x: f64) -> GtRecord {
        GtRecord {
            scene_id: 1,
            im_id: im,
            gt_id,
            obj_id: obj,
            pose: Pose::from_translation(DVec3::new(x, 0.0, 1.0)),
            visib_fract: Some(0.95),
        }
    }

    fn est(im: u32, obj: u32, x: f64, score: f64) -> EstRecord {
        EstRecord {
            scene_id: 1,
            im_id: im,
            obj_id: obj,
            score,
            pose: Pose::from_translation(DVec3::new(x, 0.0, 1.0)),
        }
    }

    #[test]
    fn metric_points_scale_millimetres_in_f64() {
        // A model in millimetres: every metric point is the number as read times an f64 1e-3,
        // not the f32 product (123.456 mm × 1e-3f32 is off by about 4.75e-8 relative).
        let tmp = tempfile::tempdir().unwrap();
        let models = tmp.path().join("models");
        std::fs::create_dir_all(&models).unwrap();
        let mm = [
            [123.456f32, -7.25, 0.1],
            [0.0, 88.8, -31.7],
            [5.5, 5.5, 200.125],
        ];
        let mut ply = String::from(
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
             property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n",
        );
        for v in mm {
            ply += &format!("{} {} {}\n", v[0], v[1], v[2]);
        }
        ply += "3 0 1 2\n";
        std::fs::write(models.join("obj_000001.ply"), ply).unwrap();
        let ds = crate::bop::Dataset::open(tmp.path()).unwrap();
        let pts = metric_points(&ds, 1).unwrap();
        assert_eq!(pts.len(), 3);
        for (p, v) in pts.iter().zip(mm) {
            let want = DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64) * 1e-3;
            assert_eq!(*p, want);
        }
        let f32_way = (123.456f32 * 1e-3f32) as f64;
        assert_ne!(pts[0].x, f32_way, "the f32 product differs");
    }

    fn models() -> BTreeMap<u32, EvalModel> {
        let mut m = BTreeMap::new();
        m.insert(1, eval_model(&cube_points(), 0.07, false).unwrap());
        m.insert(2, eval_model(&cube_points(), 0.07, true).unwrap());
        m
    }

    #[test]
    fn synthetic_workload_is_deterministic_and_sized() {
        let (m, g, e) = synthetic_workload(50, 7).unwrap();
        let (_, g2, e2) = synthetic_workload(50, 7).unwrap();
        assert_eq!((m.len(), g.len(), e.len()), (10, 50, 50));
        assert!(g.iter().zip(&g2).all(|(a, b)| a.pose == b.pose));
        assert!(e.iter().zip(&e2).all(|(a, b)| a.pose == b.pose));
        let (_, g3, _) = synthetic_workload(50, 8).unwrap();
        assert!(g.iter().zip(&g3).any(|(a, b)| a.pose != b.pose));
    }

    #[test]
    fn matching_and_failures() {
        let gts = vec![
            gt(0, 0, 1, 0.0),
            gt(0, 1, 1, 0.3),
            gt(0, 2, 2, 0.0),
            gt(1, 0, 1, 0.0),
        ];
        // Two estimates for obj 1 in image 0: the higher-scored one is near GT 1.
        let ests = vec![
            est(0, 1, 0.001, 0.5),
            est(0, 1, 0.301, 0.9),
            est(0, 1, 0.0, 0.1), // a third estimate: more than GT instances, ignored
            est(0, 2, 0.005, 1.0),
            est(9, 1, 0.0, 1.0), // an image with no GT: ignored
        ];
        let r = score(&gts, &ests, &models()).unwrap();
        assert_eq!(r.instances.len(), 4);
        let i0 = &r.instances[0];
        assert!(i0.matched && (i0.add - 0.001).abs() < 1e-9);
        let i1 = &r.instances[1];
        assert!(i1.matched && (i1.add - 0.001).abs() < 1e-9);
        assert!((r.instances[2].adds - 0.005).abs() < 1e-6);
        let missing = &r.instances[3];
        assert!(!missing.matched && missing.add.is_infinite());
        assert_eq!(r.overall.n, 4);
        assert_eq!(r.overall.n_matched, 3);
        // 3 of 4 below 2 cm; the missing one fails.
        assert!((r.overall.adds_lt_2cm - 75.0).abs() < 1e-9);
        assert!((r.overall.ad_lt_01d - 75.0).abs() < 1e-9);
        assert_eq!(r.per_object[&1].n, 3);
        assert_eq!(r.symmetric_obj_ids, vec![2]);
        assert!(r.to_string().contains("ALL"));
    }

    #[test]
    fn unknown_object_is_an_error() {
        let gts = vec![gt(0, 0, 5, 0.0)];
        assert_eq!(
            score(&gts, &[], &models()).unwrap_err(),
            EvalError::UnknownObject(5)
        );
    }

    #[test]
    fn perfect_estimates_score_100() {
        let gts: Vec<_> = (0..20).map(|i| gt(i, 0, 1, 0.01 * i as f64)).collect();
        let ests: Vec<_> = (0..20).map(|i| est(i, 1, 0.01 * i as f64, 1.0)).collect();
        let r = score(&gts, &ests, &models()).unwrap();
        assert!((r.overall.adds_auc - 100.0).abs() < 1e-9);
        assert!((r.overall.ad_lt_01d - 100.0).abs() < 1e-9);
        assert_eq!(r.per_visib_bin.len(), 1);
    }

    #[test]
    fn equal_scores_are_ordered_by_pose_not_by_row() {
        // One GT, two estimates of equal score: one exact, one 5 cm off. Whatever the row
        // order, the same one (the smaller pose row: x = 0.0 < 0.05) takes the GT.
        let gts = vec![gt(0, 0, 1, 0.0)];
        let a = est(0, 1, 0.0, 0.7);
        let b = est(0, 1, 0.05, 0.7);
        let r1 = score(&gts, &[a.clone(), b.clone()], &models()).unwrap();
        let r2 = score(&gts, &[b.clone(), a.clone()], &models()).unwrap();
        assert_eq!(r1.instances, r2.instances);
        assert!(r1.instances[0].add < 1e-12, "{:?}", r1.instances[0]);
        assert_eq!(estimate_order(&a, &b), std::cmp::Ordering::Less);
        // The unused one is listed, by its own position.
        assert_eq!(r1.unscored.len(), 1);
        assert_eq!(
            (r1.unscored[0].index, r1.unscored[0].reason),
            (1, UnscoredReason::BeyondGtCount)
        );
        assert_eq!(r2.unscored[0].index, 0);
    }

    #[test]
    fn estimates_without_ground_truth_are_listed() {
        let gts = vec![gt(0, 0, 1, 0.0)];
        let mut nan = est(0, 1, 0.0, 0.1);
        nan.pose.t.x = f64::NAN;
        let ests = vec![
            est(0, 1, 0.0, 1.0),
            est(0, 2, 0.0, 1.0), // object 2 is not in image 0
            est(5, 1, 0.0, 1.0), // no image 5
            nan,
        ];
        let r = score(&gts, &ests, &models()).unwrap();
        let got: Vec<(usize, UnscoredReason)> =
            r.unscored.iter().map(|u| (u.index, u.reason)).collect();
        assert_eq!(
            got,
            vec![
                (1, UnscoredReason::NoGtObject),
                (2, UnscoredReason::NoGtImage),
                (3, UnscoredReason::NonFinitePose)
            ]
        );
        assert!(r.unscored.iter().all(|u| u.reason.is_unscorable()));
    }

    #[test]
    fn nan_estimate_never_matches() {
        let gts = vec![gt(0, 0, 1, 0.0)];
        let mut e = est(0, 1, 0.0, 1.0);
        e.pose.t.x = f64::NAN;
        let r = score(&gts, &[e], &models()).unwrap();
        assert!(!r.instances[0].matched);
        assert_eq!(r.overall.adds_auc, 0.0);
    }
}
