//! The full inference pipeline (docs/estimator.md §6): sample → BiCo-Net forward → T_PR, BCM-S and
//! BCM-M point-pair candidates → ensemble, with every ablation variant of the paper's Table 5,
//! RANSAC on the same correspondences, and a network-free ICP baseline.
//!
//! The network runs once per instance; each requested variant reuses its outputs, and each
//! point-pair branch is computed once and shared. Poses come out model→camera in metres (the
//! centroid added back). A failed instance (no valid depth, a solver error) becomes a missing
//! estimate, counted, never a NaN pose. This module never writes files.

pub mod bench;
pub mod variant;

use std::collections::BTreeMap;
use std::time::Instant;

use burn::tensor::{Device, Tensor};
use glam::{Mat3, Quat, Vec3};

use crate::baseline::{icp, ransac, IcpConfig, RansacConfig};
use crate::dataset::bop::{Dataset, Estimate};
use crate::dataset::{Pose, Pose32};
use crate::geometry::{farthest_point_sampling, FpsStart};
use crate::net::BicoNet;
use crate::run::RunManifest;
use crate::sample::{
    list_instances, sample_instance, BatchError, InstanceRef, InstanceSample, ModelCache,
    SampleConfig, SampleError,
};
use crate::solver::{
    average_poses, branch_candidates, fps_seed, BranchConfig, BranchResult, OrientedPoint,
};
use crate::SolverError;

pub use variant::{Method, Variant, VariantParseError};

/// Settings of inference.
#[derive(Debug, Clone)]
pub struct InferOptions {
    /// FPS points per set Z (reference 100).
    pub z: usize,
    /// Point-pair branch filtering (keep 10 %).
    pub branch: BranchConfig,
    /// RANSAC settings of the `ransac*` variants.
    pub ransac: RansacConfig,
    /// ICP settings of the `icp` variant.
    pub icp: IcpConfig,
    /// Seed of sampling (per instance, mixed with its index) and of the FPS starts.
    pub seed: u64,
    /// Where the network runs.
    pub device: Device,
    /// Sampling of the `icp` variant when no run is given (N, M, crop).
    pub icp_sample: SampleConfig,
    /// Inlier distance (metres) of the confidence written as the BOP `score`: see
    /// [`InstancePose::score`].
    pub score_inlier_m: f64,
}

impl Default for InferOptions {
    fn default() -> Self {
        Self {
            z: 100,
            branch: BranchConfig::default(),
            ransac: RansacConfig::default(),
            icp: IcpConfig {
                max_correspondence_m: 0.1,
                ..IcpConfig::default()
            },
            seed: 0,
            device: Device::flex(),
            icp_sample: SampleConfig {
                n_points: 1000,
                m_points: 1000,
                crop: crate::sample::CropMode::Paper,
                augment: None,
                min_valid_points: 50,
                normals: crate::sample::SceneNormals::TowardsCamera,
            },
            score_inlier_m: 0.02,
        }
    }
}

/// Errors that stop inference (bad input); per-instance failures are counted instead.
#[derive(Debug, thiserror::Error)]
pub enum InferError {
    /// Sampling failed for a reason other than missing depth (names the file).
    #[error(transparent)]
    Sample(#[from] SampleError),
    /// A variant needs the network but no run was given.
    #[error("variant `{0}` needs a trained model (--model RUN)")]
    NeedsModel(Variant),
    /// No variant requested.
    #[error("no variant requested")]
    NoVariant,
    /// A sample's vectors do not match its sizes (a malformed sample; names the field).
    #[error("{inst}: {source}")]
    Batch {
        /// The instance.
        inst: String,
        /// What is malformed.
        source: BatchError,
    },
}

/// The network's outputs for one instance as host vectors (centred camera frame / model frame,
/// metres).
#[derive(Debug, Clone, PartialEq)]
pub struct NetOutputs {
    /// BCM-S coordinates [N, 3].
    pub bcm_s_coords: Vec<f32>,
    /// BCM-S normals [N, 3].
    pub bcm_s_normals: Vec<f32>,
    /// BCM-M coordinates [M, 3].
    pub bcm_m_coords: Vec<f32>,
    /// BCM-M normals [M, 3].
    pub bcm_m_normals: Vec<f32>,
    /// PoseReg quaternions (w, x, y, z) [N, 4].
    pub pose_quat: Vec<f32>,
    /// PoseReg translation offsets Δ_i [N, 3].
    pub pose_trans: Vec<f32>,
}

fn host(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap_or_default()
}

/// Runs the network on one sample (batch of 1, its class) on `device`; its inputs are uploaded
/// by [`InstanceSample::to_inputs`], the conversion training batches use too.
///
/// # Errors
/// A sample whose vectors do not match its sizes.
pub fn forward_sample(
    net: &BicoNet,
    s: &InstanceSample,
    device: &Device,
) -> Result<NetOutputs, BatchError> {
    let out = net.forward_inputs(s.to_inputs(device)?);
    Ok(NetOutputs {
        bcm_s_coords: host(out.bcm_s_coords),
        bcm_s_normals: host(out.bcm_s_normals),
        bcm_m_coords: host(out.bcm_m_coords),
        bcm_m_normals: host(out.bcm_m_normals),
        pose_quat: host(out.pose_quat),
        pose_trans: host(out.pose_trans),
    })
}

fn v3(v: &[f32], i: usize, stride: usize) -> Vec3 {
    Vec3::new(v[stride * i], v[stride * i + 1], v[stride * i + 2])
}

/// The correspondences and hypotheses of one instance, in the centred camera frame.
struct Parts {
    scene: Vec<OrientedPoint>,
    pred_model: Vec<OrientedPoint>,
    cad: Vec<OrientedPoint>,
    pred_scene: Vec<OrientedPoint>,
    pose_reg: Vec<Pose32>,
}

fn parts(s: &InstanceSample, o: &NetOutputs) -> Parts {
    let (n, m) = (s.n_points(), s.m_points());
    let scene: Vec<OrientedPoint> = (0..n)
        .map(|i| OrientedPoint {
            p: v3(&s.scene_geo, i, 6),
            n: Vec3::new(
                s.scene_geo[6 * i + 3],
                s.scene_geo[6 * i + 4],
                s.scene_geo[6 * i + 5],
            ),
        })
        .collect();
    let cad = (0..m)
        .map(|i| OrientedPoint {
            p: v3(&s.model_geo, i, 6),
            n: Vec3::new(
                s.model_geo[6 * i + 3],
                s.model_geo[6 * i + 4],
                s.model_geo[6 * i + 5],
            ),
        })
        .collect();
    let pred_model = (0..n)
        .map(|i| OrientedPoint {
            p: v3(&o.bcm_s_coords, i, 3),
            n: v3(&o.bcm_s_normals, i, 3),
        })
        .collect();
    let pred_scene = (0..m)
        .map(|i| OrientedPoint {
            p: v3(&o.bcm_m_coords, i, 3),
            n: v3(&o.bcm_m_normals, i, 3),
        })
        .collect();
    let pose_reg = (0..n)
        .map(|i| {
            let q = &o.pose_quat[4 * i..4 * i + 4];
            // glam's Quat is (x, y, z, w); the network's is w-first.
            let r = Mat3::from_quat(Quat::from_xyzw(q[1], q[2], q[3], q[0]).normalize());
            Pose32::new(r, scene[i].p + v3(&o.pose_trans, i, 3))
        })
        .collect();
    Parts {
        scene,
        pred_model,
        cad,
        pred_scene,
        pose_reg,
    }
}

/// One variant's estimate of one instance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstancePose {
    /// Model→camera pose, metres.
    pub pose: Pose,
    /// Seconds it took (shared work charged in full).
    pub seconds: f64,
    /// Confidence in [0, 1], written as the BOP `score`: the inlier fraction of the network's
    /// dense correspondences under the final pose — the share of the N BCM-S pairs
    /// (p_i, m̂_i) and M BCM-M pairs (ŝ_j, c_j) with ‖s − (R m + t)‖ < `score_inlier_m`
    /// (every network variant, whichever hypotheses it averaged); for `icp`, its fitness
    /// (the share of scene points with a model point within the correspondence distance).
    pub score: f64,
}

/// One variant's outcome on one instance, or the solver's error.
pub type InstanceOutcome = Result<InstancePose, SolverError>;

/// The inlier fraction of [`InstancePose::score`] for `pose` in the centred camera frame.
fn inlier_fraction(p: &Parts, pose: &Pose, tau: f64) -> f64 {
    let count = |pairs: &mut dyn Iterator<Item = (Vec3, Vec3)>| {
        pairs
            .filter(|(s, m)| (s.as_dvec3() - pose.apply(m.as_dvec3())).length() < tau)
            .count()
    };
    let s = count(&mut p.scene.iter().zip(&p.pred_model).map(|(s, m)| (s.p, m.p)));
    let m = count(&mut p.pred_scene.iter().zip(&p.cad).map(|(s, m)| (s.p, m.p)));
    let total = p.scene.len() + p.cad.len();
    if total == 0 {
        0.0
    } else {
        (s + m) as f64 / total as f64
    }
}

fn branch(
    scene: &[OrientedPoint],
    model: &[OrientedPoint],
    fps_on_model: bool,
    opts: &InferOptions,
) -> Result<BranchResult, SolverError> {
    let pts: Vec<Vec3> = if fps_on_model { model } else { scene }
        .iter()
        .map(|o| o.p)
        .collect();
    let base = if fps_on_model { 2 } else { 0 };
    let fps = |i: u64| {
        farthest_point_sampling(
            &pts,
            opts.z,
            FpsStart::Random {
                seed: fps_seed(opts.seed, base + i),
            },
        )
    };
    let (a, b) = (fps(0)?, fps(1)?);
    branch_candidates(scene, model, &a, &b, &opts.branch)
}

/// Every requested variant on one sample. `net_out` must be given when any variant needs the
/// network (else those variants fail with [`SolverError::BadConfig`]); `shared_s` is the time
/// already spent on this instance (sampling and forward), added to every variant. The
/// point-pair branches are computed at most once each and their time is charged to every
/// variant that uses them.
pub fn infer_instance(
    s: &InstanceSample,
    net_out: Option<&NetOutputs>,
    variants: &[Variant],
    opts: &InferOptions,
    shared_s: f64,
) -> Vec<InstanceOutcome> {
    infer_instance_with_geometry(s, None, net_out, variants, opts, shared_s)
}

/// [`infer_instance`] with a separate geometry sample `geo` of the same instance for the
/// network-free steps: `icp` runs on it, and `full+icp` refines on it, so neither depends on
/// the network's N and M (`None`: both use `s`). `geo` has its own centroid; poses are moved
/// between the two centred frames.
pub fn infer_instance_with_geometry(
    s: &InstanceSample,
    geo: Option<&InstanceSample>,
    net_out: Option<&NetOutputs>,
    variants: &[Variant],
    opts: &InferOptions,
    shared_s: f64,
) -> Vec<InstanceOutcome> {
    let g = geo.unwrap_or(s);
    let parts = net_out.map(|o| parts(s, o));
    let mut bcm_s: Option<(Result<Vec<Pose32>, SolverError>, f64)> = None;
    let mut bcm_m: Option<(Result<Vec<Pose32>, SolverError>, f64)> = None;
    let kept = |r: Result<BranchResult, SolverError>| {
        r.map(|b| b.kept.iter().map(|c| c.pose).collect::<Vec<_>>())
    };
    let c = s.centroid;
    let to_camera = |p: Pose| Pose::new(p.r, p.t + c);
    variants
        .iter()
        .map(|v| {
            let t0 = Instant::now();
            if v.method == Method::Icp {
                let model: Vec<Vec3> = (0..g.m_points()).map(|i| v3(&g.model_geo, i, 6)).collect();
                let scene: Vec<Vec3> = (0..g.n_points()).map(|i| v3(&g.scene_geo, i, 6)).collect();
                let r = icp(&model, None, &scene, &Pose::default(), &opts.icp)?;
                return Ok(InstancePose {
                    pose: Pose::new(r.pose.r, r.pose.t + g.centroid),
                    seconds: shared_s + t0.elapsed().as_secs_f64(),
                    score: r.fitness,
                });
            }
            let p = parts.as_ref().ok_or(SolverError::BadConfig {
                what: "variant needs the network outputs",
            })?;
            let mut extra = 0.0;
            let mut set: Vec<Pose32> = Vec::new();
            if v.method.uses_pr() {
                set.extend_from_slice(&p.pose_reg);
            }
            if v.method.uses_bcm_s() {
                let (r, secs) = bcm_s.get_or_insert_with(|| {
                    let t = Instant::now();
                    let r = kept(branch(&p.scene, &p.pred_model, false, opts));
                    (r, t.elapsed().as_secs_f64())
                });
                extra += *secs;
                set.extend_from_slice(r.as_ref().map_err(|e| e.clone())?);
            }
            if v.method.uses_bcm_m() {
                let (r, secs) = bcm_m.get_or_insert_with(|| {
                    let t = Instant::now();
                    let r = kept(branch(&p.pred_scene, &p.cad, true, opts));
                    (r, t.elapsed().as_secs_f64())
                });
                extra += *secs;
                set.extend_from_slice(r.as_ref().map_err(|e| e.clone())?);
            }
            let pose = match v.method {
                Method::Ransac | Method::RansacS | Method::RansacM => {
                    let (mut model, mut scene) = (Vec::new(), Vec::new());
                    if v.method != Method::RansacM {
                        model.extend(p.pred_model.iter().map(|o| o.p));
                        scene.extend(p.scene.iter().map(|o| o.p));
                    }
                    if v.method != Method::RansacS {
                        model.extend(p.cad.iter().map(|o| o.p));
                        scene.extend(p.pred_scene.iter().map(|o| o.p));
                    }
                    let cfg = RansacConfig {
                        seed: opts.seed,
                        ..opts.ransac
                    };
                    ransac(&model, &scene, &cfg)?.pose
                }
                Method::FullIcp => {
                    let init = average_poses(&set, v.mode)?;
                    // Into `g`'s centred frame and back: x_g = x_s + c_s − c_g.
                    let shift = s.centroid - g.centroid;
                    let init_g = Pose::new(init.r, init.t + shift);
                    refine_point_to_plane(g, &init_g, &opts.icp)
                        .map(|p| Pose::new(p.r, p.t - shift))
                        .unwrap_or(init)
                }
                _ => average_poses(&set, v.mode)?,
            };
            let score = inlier_fraction(p, &pose, opts.score_inlier_m);
            Ok(InstancePose {
                pose: to_camera(pose),
                seconds: shared_s + extra + t0.elapsed().as_secs_f64(),
                score,
            })
        })
        .collect()
}

/// The point-to-plane ICP refinement of `full+icp`: the sampled model points with their
/// normals against the observed points, from `init` (centred frame), coarse to fine: first with
/// pairs within the configured distance (the `icp` baseline's, 10 cm in a study), which can
/// still pull in a wrong axis or a centroid a few centimetres off, then within 2 cm (or the
/// configured distance if smaller). `None` when both stages fail (then the unrefined pose
/// stands).
fn refine_point_to_plane(s: &InstanceSample, init: &Pose, icp_cfg: &IcpConfig) -> Option<Pose> {
    let m = s.m_points();
    let model: Vec<Vec3> = (0..m).map(|i| v3(&s.model_geo, i, 6)).collect();
    let normals: Vec<Vec3> = (0..m)
        .map(|i| {
            Vec3::new(
                s.model_geo[6 * i + 3],
                s.model_geo[6 * i + 4],
                s.model_geo[6 * i + 5],
            )
        })
        .collect();
    let scene: Vec<Vec3> = (0..s.n_points()).map(|i| v3(&s.scene_geo, i, 6)).collect();
    let stage = |from: &Pose, max_correspondence_m: f32| {
        let cfg = IcpConfig {
            metric: crate::baseline::IcpMetric::PointToPlane,
            max_correspondence_m,
            ..*icp_cfg
        };
        icp(&model, Some(&normals), &scene, from, &cfg)
            .ok()
            .map(|r| r.pose)
            .filter(|p| p.is_finite())
    };
    let fine = icp_cfg
        .max_correspondence_m
        .min(REFINE_MAX_CORRESPONDENCE_M);
    let coarse = stage(init, icp_cfg.max_correspondence_m);
    stage(coarse.as_ref().unwrap_or(init), fine).or(coarse)
}

/// Pair distance of the fine stage of the `full+icp` refinement, metres.
pub const REFINE_MAX_CORRESPONDENCE_M: f32 = 0.02;

/// One variant's estimates over a split.
#[derive(Debug, Clone)]
pub struct VariantEstimates {
    /// The variant.
    pub variant: Variant,
    /// One estimate per instance that succeeded; `time` is the image's total (every instance
    /// of the image, this variant).
    pub estimates: Vec<Estimate>,
    /// Instances without an estimate: no valid depth, or this variant's solver failed.
    pub failures: usize,
    /// Of which solver errors, by message.
    pub solver_errors: BTreeMap<String, usize>,
}

/// The result of [`estimate_split`].
#[derive(Debug, Clone)]
pub struct SplitEstimates {
    /// GT instances of the split considered (those of the run's objects).
    pub instances: usize,
    /// Instances with no usable depth (a failure in every variant).
    pub no_valid_depth: usize,
    /// GT instances of objects the run does not know (not estimated; scored as failures).
    pub unknown_object: usize,
    /// Per requested variant, in request order.
    pub variants: Vec<VariantEstimates>,
}

fn mix(seed: u64, i: u64) -> u64 {
    seed ^ i.wrapping_mul(0xA24B_AED4_963E_E407).rotate_left(17)
}

/// The objects a split is estimated for and how their instances are sampled: the run's
/// objects and sampling (never augmented), or without a run every object of the split with
/// `opts.icp_sample`.
fn objects_and_sampling(
    run: Option<(&RunManifest, &BicoNet)>,
    all: &[InstanceRef],
    opts: &InferOptions,
) -> (Vec<u32>, SampleConfig) {
    match run {
        Some((m, _)) => (
            m.objects.clone(),
            SampleConfig {
                augment: None,
                ..m.sample.clone()
            },
        ),
        None => {
            let mut ids: Vec<u32> = all.iter().map(|i| i.obj_id).collect();
            ids.sort_unstable();
            ids.dedup();
            (ids, opts.icp_sample.clone())
        }
    }
}

/// Adds one instance's per-variant results: an estimate (its seconds added to the image's
/// total in `times`) or a failure counted by message.
fn record_results(
    out: &mut [VariantEstimates],
    times: &mut [BTreeMap<(u32, u32), f64>],
    inst: &InstanceRef,
    results: Vec<InstanceOutcome>,
) {
    for ((v, r), tm) in out.iter_mut().zip(results).zip(times.iter_mut()) {
        match r {
            Ok(r) => {
                *tm.entry((inst.scene, inst.im)).or_default() += r.seconds;
                v.estimates.push(Estimate {
                    scene_id: inst.scene,
                    im_id: inst.im,
                    obj_id: inst.obj_id,
                    score: r.score,
                    pose: r.pose,
                    time: r.seconds,
                });
            }
            Err(e) => {
                v.failures += 1;
                *v.solver_errors.entry(e.to_string()).or_default() += 1;
            }
        }
    }
}

/// Estimates every GT instance of `split` with each variant.
///
/// `run` gives the network and its manifest (objects, sampling); without it only `icp` is
/// possible and every object of the split is estimated with `opts.icp_sample`. Instances are
/// sampled without augmentation from `opts.seed` mixed with their index, the network runs
/// once per instance, and each variant's `time` column is the sum, over the image's instances,
/// of sampling + forward + the branches that variant uses + its own solve — what running the
/// variant alone would have cost, so shared work is counted in full for every variant.
/// `progress(done, total)` is called after each instance.
pub fn estimate_split(
    ds: &Dataset,
    split: &str,
    run: Option<(&RunManifest, &BicoNet)>,
    variants: &[Variant],
    opts: &InferOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<SplitEstimates, InferError> {
    if variants.is_empty() {
        return Err(InferError::NoVariant);
    }
    if run.is_none() {
        if let Some(v) = variants.iter().find(|v| v.method.needs_net()) {
            return Err(InferError::NeedsModel(*v));
        }
    }
    let all = list_instances(ds, split, None)?;
    let (objects, sample_cfg) = objects_and_sampling(run, &all, opts);
    let insts: Vec<_> = all
        .iter()
        .filter(|i| objects.contains(&i.obj_id))
        .cloned()
        .collect();
    let mut present: Vec<u32> = insts.iter().map(|i| i.obj_id).collect();
    present.sort_unstable();
    present.dedup();
    let models = ModelCache::load(ds, &present, sample_cfg.m_points, opts.seed)?;
    let needs_net = variants.iter().any(|v| v.method.needs_net());
    // With a network, `icp` and `full+icp` get their own geometry sample (`opts.icp_sample`),
    // so the training-free baseline and the refinement do not depend on the network's N.
    let geo_models =
        match run {
            Some(_) if variants.iter().any(|v| v.method.uses_own_geometry()) => Some(
                ModelCache::load(ds, &present, opts.icp_sample.m_points, opts.seed)?,
            ),
            _ => None,
        };
    let mut out: Vec<VariantEstimates> = variants
        .iter()
        .map(|&variant| VariantEstimates {
            variant,
            estimates: Vec::new(),
            failures: 0,
            solver_errors: BTreeMap::new(),
        })
        .collect();
    let mut no_valid_depth = 0;
    // Per variant, per image: accumulated seconds, to fill the `time` column at the end.
    let mut times: Vec<BTreeMap<(u32, u32), f64>> = vec![BTreeMap::new(); variants.len()];
    for (idx, inst) in insts.iter().enumerate() {
        let t0 = Instant::now();
        let class = objects
            .iter()
            .position(|&o| o == inst.obj_id)
            .unwrap_or_default();
        let sample = match sample_instance(
            ds,
            inst,
            class,
            &models,
            &sample_cfg,
            mix(opts.seed, idx as u64),
        ) {
            Ok(s) => s,
            Err(SampleError::NoValidDepth { .. }) => {
                no_valid_depth += 1;
                for v in &mut out {
                    v.failures += 1;
                }
                progress(idx + 1, insts.len());
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        let net_out = match (needs_net, run) {
            (true, Some((_, net))) => Some(forward_sample(net, &sample, &opts.device).map_err(
                |source| InferError::Batch {
                    inst: sample.inst.to_string(),
                    source,
                },
            )?),
            _ => None,
        };
        // The same instance and seed as without a network, so `icp` gives the same poses
        // with or without `--model`.
        let geo = match &geo_models {
            Some(gm) => Some(sample_instance(
                ds,
                inst,
                class,
                gm,
                &opts.icp_sample,
                mix(opts.seed, idx as u64),
            )?),
            None => None,
        };
        let shared = t0.elapsed().as_secs_f64();
        let results = infer_instance_with_geometry(
            &sample,
            geo.as_ref(),
            net_out.as_ref(),
            variants,
            opts,
            shared,
        );
        record_results(&mut out, &mut times, inst, results);
        progress(idx + 1, insts.len());
    }
    for (v, tm) in out.iter_mut().zip(&times) {
        for e in &mut v.estimates {
            e.time = tm[&(e.scene_id, e.im_id)];
        }
    }
    Ok(SplitEstimates {
        instances: insts.len(),
        no_valid_depth,
        unknown_object: all.len() - insts.len(),
        variants: out,
    })
}

#[cfg(test)]
mod tests;
