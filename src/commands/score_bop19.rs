//! `bico score --protocol bop19`: the BOP Challenge 2019 evaluation (AR_VSD, AR_MSSD, AR_MSPD,
//! AR) on a BOP dataset and a BOP19 results CSV, with bico's own rasterizer rendering the depth
//! that VSD compares. The protocol itself (targets, matching, recall, averages) lives in
//! `bico_dataset::eval::bop19`; this file reads the files, in millimetres as the toolkit
//! reads them, and renders. Conventions and sources: docs/scoring.md.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use bico_dataset::bop::{Dataset, Split};
use bico_dataset::camera::Intrinsics;
use bico_dataset::eval::bop19::{
    self, Bop19Est, Bop19Gt, Bop19Params, EstErrors, ImageWork, Target,
};
use bico_dataset::metrics::{mspd_f64, mssd_f64};
use bico_dataset::model::{ContinuousSymmetry, Symmetries};
use bico_dataset::pose::Pose;
use bico_generator::render::{raster::RasterRenderer, RenderObject, RenderScene, Renderer};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// What scoring needs of one object, in mm.
struct ModelMm {
    /// Vertices of the model file, mm (the toolkit's `models[obj_id]["pts"]`).
    points: Vec<DVec3>,
    diameter: f64,
    /// `misc.get_symmetry_transformations` of the models_info entry, mm.
    symmetries: Vec<Pose>,
    /// Index into the renderer's meshes.
    mesh_index: usize,
}

/// Options of the BOP19 scorer.
pub struct Bop19Options<'a> {
    /// Minimum visible fraction of a target.
    pub visib_gt_min: f64,
    /// Write every depth render here (raw little-endian f32 mm + index.jsonl), for the oracle
    /// script only.
    pub dump_renders: Option<&'a Path>,
}

fn mat_row_major(v: &[f64]) -> anyhow::Result<DMat3> {
    anyhow::ensure!(
        v.len() == 9,
        "expected 9 rotation numbers, found {}",
        v.len()
    );
    Ok(DMat3::from_cols_array(&[
        v[0], v[3], v[6], v[1], v[4], v[7], v[2], v[5], v[8],
    ]))
}

fn vec3(v: &[f64]) -> anyhow::Result<DVec3> {
    anyhow::ensure!(
        v.len() == 3,
        "expected 3 translation numbers, found {}",
        v.len()
    );
    Ok(DVec3::new(v[0], v[1], v[2]))
}

/// The results CSV as the toolkit's `inout.load_bop_results` reads it: numbers verbatim (mm).
fn read_results_mm(path: &Path) -> anyhow::Result<Vec<Bop19Est>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty()
            || (i == 0 && line.contains("scene_id,im_id,obj_id,score,R,t,time"))
        {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        anyhow::ensure!(
            f.len() == 7,
            "{}:{}: expected 7 comma-separated fields",
            path.display(),
            i + 1
        );
        let nums = |s: &str| -> anyhow::Result<Vec<f64>> {
            s.split_whitespace()
                .map(|x| {
                    x.parse::<f64>()
                        .with_context(|| format!("{}:{}: `{x}`", path.display(), i + 1))
                })
                .collect()
        };
        out.push(Bop19Est {
            scene_id: f[0].trim().parse()?,
            im_id: f[1].trim().parse()?,
            obj_id: f[2].trim().parse()?,
            score: f[3].trim().parse()?,
            pose: Pose::new(mat_row_major(&nums(f[4])?)?, vec3(&nums(f[5])?)?),
        });
    }
    Ok(out)
}

#[derive(serde::Deserialize)]
#[allow(non_snake_case)]
struct RawGt {
    cam_R_m2c: Vec<f64>,
    cam_t_m2c: Vec<f64>,
    obj_id: u32,
}

/// The symmetry set of a models_info entry in mm, as `misc.get_symmetry_transformations`.
fn symmetries_mm(info: &bico_dataset::bop::ModelInfo, step: f64) -> anyhow::Result<Vec<Pose>> {
    let mut s = Symmetries::default();
    for m in info.symmetries_discrete.iter().flatten() {
        let arr: [f64; 16] = m
            .as_slice()
            .try_into()
            .map_err(|_| anyhow::anyhow!("a discrete symmetry needs 16 numbers"))?;
        s.discrete.push(Pose::from_row_major_4x4(&arr)?);
    }
    for c in info.symmetries_continuous.iter().flatten() {
        // transform.rotation_matrix normalises the axis.
        s.continuous.push(ContinuousSymmetry {
            axis: DVec3::from_array(c.axis).normalize(),
            offset: DVec3::from_array(c.offset),
        });
    }
    Ok(s.transformations_bop(step))
}

/// Per image: camera, and the test depth (mm, as the toolkit: f32(value) × f32(depth_scale)).
struct ImageData {
    k: Intrinsics,
    depth_png: Option<PathBuf>,
    depth_scale: f64,
}

fn load_depth_mm(path: &Path, depth_scale: f64) -> anyhow::Result<Vec<f64>> {
    let img = image::open(path)
        .with_context(|| format!("reading {}", path.display()))?
        .into_luma16();
    let s = depth_scale as f32;
    Ok(img
        .as_raw()
        .iter()
        .map(|&v| (v as f32 * s) as f64)
        .collect())
}

/// The ground truth of a split, in mm, and what scoring needs of each of its images.
struct SplitGtMm {
    gts: Vec<Bop19Gt>,
    images: BTreeMap<(u32, u32), ImageData>,
    /// GT instances without a `scene_gt_info.json` entry (their `visib_fract` taken as 1).
    n_without_visib: usize,
}

/// The (object id → model, in mm) table and the renderer's meshes (metres) it indexes into.
type Models = (BTreeMap<u32, ModelMm>, Vec<bico_dataset::mesh::Mesh>);

/// `bico score --protocol bop19`.
pub fn score(
    dataset: &Path,
    results: &Path,
    split: &str,
    opts: &Bop19Options<'_>,
    json: Option<&Path>,
) -> anyhow::Result<std::process::ExitCode> {
    let t0 = std::time::Instant::now();
    let params = Bop19Params {
        visib_gt_min: opts.visib_gt_min,
        ..Bop19Params::default()
    };
    let (scorer, ds) = SplitScorer::open(dataset, split, params)?;
    let ests = read_results_mm(results)?;
    let targets = read_targets(&ds, split, &scorer.gt.gts, &scorer.params)?;
    let dump = open_dump(opts.dump_renders)?;
    let (recalls, works) = scorer.recalls(&ests, &targets, true, dump.as_ref())?;
    let report = bop19::report(
        scorer.params.clone(),
        recalls.vsd,
        recalls.mssd,
        recalls.mspd,
        &works,
        ests.len(),
        scorer.gt.n_without_visib,
    );
    print_report(&report, t0, recalls.t_points, recalls.t_vsd);
    if let Some(path) = json {
        write_json_report(&report, path)?;
    }
    Ok(std::process::ExitCode::SUCCESS)
}

/// The three average recalls of one set of estimates, with the seconds each part took.
struct Recalls {
    /// None when VSD was not asked for or the split has no depth.
    vsd: Option<bop19::AverageRecall>,
    mssd: bop19::AverageRecall,
    mspd: bop19::AverageRecall,
    /// Seconds of MSSD and MSPD (errors and recalls).
    t_points: f64,
    /// Seconds of VSD (renders, errors and recalls).
    t_vsd: f64,
}

/// Every GT instance of the split (`scene_gt.json`, with `visib_fract` from
/// `scene_gt_info.json`, 1 where it has none) and every image's camera and depth file.
fn read_split_gt_mm(sp: &Split) -> anyhow::Result<SplitGtMm> {
    let mut gts = Vec::new();
    let mut images: BTreeMap<(u32, u32), ImageData> = BTreeMap::new();
    let mut n_without_visib = 0usize;
    for scene in sp.scenes() {
        let gt_path = scene.path().join("scene_gt.json");
        let raw: BTreeMap<String, Vec<RawGt>> = serde_json::from_slice(
            &std::fs::read(&gt_path).with_context(|| format!("reading {}", gt_path.display()))?,
        )
        .with_context(|| format!("parsing {}", gt_path.display()))?;
        let raw: BTreeMap<u32, Vec<RawGt>> = raw
            .into_iter()
            .map(|(k, v)| Ok((k.parse::<u32>()?, v)))
            .collect::<anyhow::Result<_>>()?;
        for &im_id in scene.frame_ids()? {
            let info = scene.gt_info(im_id)?;
            let list = raw.get(&im_id).map(Vec::as_slice).unwrap_or_default();
            for (gt_id, g) in list.iter().enumerate() {
                let visib = info.and_then(|i| i.get(gt_id)).map(|i| i.visib_fract);
                if visib.is_none() {
                    n_without_visib += 1;
                }
                gts.push(Bop19Gt {
                    scene_id: scene.id(),
                    im_id,
                    gt_id: gt_id as u32,
                    obj_id: g.obj_id,
                    pose: Pose::new(mat_row_major(&g.cam_R_m2c)?, vec3(&g.cam_t_m2c)?),
                    visib_fract: visib.unwrap_or(1.0),
                });
            }
            images.insert(
                (scene.id(), im_id),
                ImageData {
                    k: scene.camera(im_id)?,
                    depth_png: scene.depth_path(im_id),
                    depth_scale: scene.scene_camera(im_id)?.depth_scale,
                },
            );
        }
    }
    Ok(SplitGtMm {
        gts,
        images,
        n_without_visib,
    })
}

/// The targets of the split: `{split}_targets_bop19.json` when the dataset has one, otherwise
/// every GT instance visible enough.
fn read_targets(
    ds: &Dataset,
    split: &str,
    gts: &[Bop19Gt],
    params: &Bop19Params,
) -> anyhow::Result<Vec<Target>> {
    let targets_path = ds.root().join(format!("{split}_targets_bop19.json"));
    Ok(if targets_path.is_file() {
        serde_json::from_slice(&std::fs::read(&targets_path)?)
            .with_context(|| format!("parsing {}", targets_path.display()))?
    } else {
        bop19::enumerate_targets(gts, params.visib_gt_min)
    })
}

/// Every object with a GT instance: vertices in mm (as the toolkit's load_ply), diameter and
/// symmetries from models_info.json, and its mesh in metres for the renderer. `dataset` is the
/// path as given, for the messages.
fn load_models_mm(
    ds: &Dataset,
    dataset: &Path,
    gts: &[Bop19Gt],
    params: &Bop19Params,
) -> anyhow::Result<Models> {
    let obj_ids: std::collections::BTreeSet<u32> = gts.iter().map(|g| g.obj_id).collect();
    let mut models = BTreeMap::new();
    let mut meshes = Vec::new();
    let infos = ds
        .models_info()
        .with_context(|| format!("{}: no models_info.json", dataset.display()))?;
    for id in obj_ids {
        let info = infos
            .get(&id)
            .with_context(|| format!("obj_id {id} is not in models_info.json"))?;
        let path = ds.model_path(id);
        let mesh_mm = bico_dataset::mesh::Mesh::load(&path, 1.0)
            .with_context(|| format!("loading {}", path.display()))?;
        let points = mesh_mm.positions.iter().map(|p| p.as_dvec3()).collect();
        let mut mesh_m = mesh_mm;
        for p in &mut mesh_m.positions {
            *p *= 1e-3;
        }
        meshes.push(mesh_m);
        models.insert(
            id,
            ModelMm {
                points,
                diameter: info.diameter,
                symmetries: symmetries_mm(info, params.max_sym_disc_step)?,
                mesh_index: meshes.len() - 1,
            },
        );
    }
    Ok((models, meshes))
}

/// MSSD of every image (mm, +inf when ‖t̂ − t̄‖ ≥ diameter; then / diameter).
fn mssd_errors(works: &[ImageWork<'_>], models: &BTreeMap<u32, ModelMm>) -> Vec<Vec<EstErrors>> {
    works
        .par_iter()
        .map(|w| {
            bop19::image_errors(w, |e, g| {
                let m = &models[&g.obj_id];
                let v = if (e.pose.t - g.pose.t).length() < m.diameter {
                    mssd_f64(&m.points, &m.symmetries, &e.pose, &g.pose)
                } else {
                    f64::INFINITY
                };
                vec![v / m.diameter]
            })
        })
        .collect()
}

/// MSPD of every image (px × 640 / width).
fn mspd_errors(
    works: &[ImageWork<'_>],
    models: &BTreeMap<u32, ModelMm>,
    images: &BTreeMap<(u32, u32), ImageData>,
) -> Vec<Vec<EstErrors>> {
    let width_factor = |w: &ImageWork<'_>| 640.0 / images[&(w.scene_id, w.im_id)].k.width as f64;
    works
        .par_iter()
        .map(|w| {
            let k = images[&(w.scene_id, w.im_id)].k;
            let factor = width_factor(w);
            bop19::image_errors(w, |e, g| {
                let m = &models[&g.obj_id];
                vec![factor * mspd_f64(&m.points, &m.symmetries, &k, &e.pose, &g.pose)]
            })
        })
        .collect()
}

/// The render dump of `--dump-renders`: the folder created, its `index.jsonl` opened.
fn open_dump(dir: Option<&Path>) -> anyhow::Result<Option<Dump>> {
    let dump = dir.map(|d| -> anyhow::Result<_> {
        std::fs::create_dir_all(d)?;
        Ok(std::sync::Mutex::new((
            std::fs::File::create(d.join("index.jsonl"))?,
            0usize,
            d.to_path_buf(),
        )))
    });
    dump.transpose()
}

/// VSD of every image, rendering each estimate and GT pose; `None` (VSD not scored) unless
/// every scored image has a depth image.
fn vsd_errors(
    works: &[ImageWork<'_>],
    images: &BTreeMap<(u32, u32), ImageData>,
    models: &BTreeMap<u32, ModelMm>,
    meshes: &[bico_dataset::mesh::Mesh],
    params: &Bop19Params,
    dump: Option<&Dump>,
) -> anyhow::Result<Option<Vec<Vec<EstErrors>>>> {
    let has_depth = !works.is_empty()
        && works
            .iter()
            .all(|w| images[&(w.scene_id, w.im_id)].depth_png.is_some());
    if !has_depth {
        return Ok(None);
    }
    let r: anyhow::Result<Vec<Vec<EstErrors>>> = works
        .par_iter()
        .map_init(
            || {
                let mut r = RasterRenderer::new();
                let ok = r.set_meshes(meshes);
                (r, ok)
            },
            |(ren, ok), w| {
                if let Err(e) = ok {
                    anyhow::bail!("renderer: {e}");
                }
                vsd_image(
                    w,
                    &images[&(w.scene_id, w.im_id)],
                    models,
                    params,
                    ren,
                    dump,
                )
            },
        )
        .collect();
    Ok(Some(r?))
}

/// Prints the report and the timing line.
fn print_report(report: &bop19::Bop19Report, t0: std::time::Instant, t_pts: f64, t_vsd: f64) {
    print!("{report}");
    println!(
        "time: {:.2} s (MSSD+MSPD {:.2} s, VSD renders and errors {:.2} s, {} threads)",
        t0.elapsed().as_secs_f64(),
        t_pts,
        t_vsd,
        rayon::current_num_threads()
    );
}

/// Writes the report as pretty JSON to `path` (atomically) and says so.
fn write_json_report(report: &bop19::Bop19Report, path: &Path) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(report)?;
    bico_dataset::io::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}

type Dump = std::sync::Mutex<(std::fs::File, usize, PathBuf)>;

/// Renders one object alone: its distance image (mm) over the window of the image it covers,
/// from the depth in mm as f32, as a GL depth buffer would hold it (0 outside the silhouette).
/// The dump, when asked for, gets the full image's depth.
fn render_dist_mm(
    ren: &mut RasterRenderer,
    k: &Intrinsics,
    mesh_index: usize,
    obj_id: u32,
    pose_mm: &Pose,
    dump: Option<&Dump>,
) -> anyhow::Result<bop19::DistWindow> {
    let mut scene = RenderScene::new(*k);
    scene.normals = false;
    let mut p = *pose_mm;
    p.t *= 1e-3;
    scene.objects.push(RenderObject {
        mesh_index,
        pose: p.to_f32(),
        instance_id: 1,
    });
    let sil = ren
        .render_silhouettes(&scene, 1)
        .map_err(|e| anyhow::anyhow!("render: {e}"))?;
    let s = &sil[0];
    let mm = |z: f32| f64::from((z as f64 * 1e3) as f32);
    if let Some(dump) = dump {
        let full: Vec<f32> = s.image_depth().data.iter().map(|&z| mm(z) as f32).collect();
        write_dump(dump, &full, obj_id, pose_mm, k)?;
    }
    let depth: Vec<f64> = s.depth.data.iter().map(|&z| mm(z)).collect();
    Ok(bop19::DistWindow::from_depth(&depth, k, s.window))
}

/// Appends one full-image depth render (mm) to the dump.
fn write_dump(
    dump: &Dump,
    mm: &[f32],
    obj_id: u32,
    pose_mm: &Pose,
    k: &Intrinsics,
) -> anyhow::Result<()> {
    let mut g = dump.lock().map_err(|_| anyhow::anyhow!("dump lock"))?;
    let n = g.1;
    g.1 += 1;
    let file = g.2.join(format!("{n:06}.f32"));
    let bytes: Vec<u8> = mm.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&file, bytes).with_context(|| format!("writing {}", file.display()))?;
    let r = pose_mm.r;
    let line = serde_json::json!({
        "obj_id": obj_id,
        "R": [r.x_axis.x, r.y_axis.x, r.z_axis.x, r.x_axis.y, r.y_axis.y, r.z_axis.y, r.x_axis.z, r.y_axis.z, r.z_axis.z],
        "t": pose_mm.t.to_array(),
        "file": format!("{n:06}.f32"),
        "width": k.width,
        "height": k.height,
    });
    writeln!(g.0, "{line}")?;
    Ok(())
}

fn vsd_image(
    w: &ImageWork<'_>,
    im: &ImageData,
    models: &BTreeMap<u32, ModelMm>,
    params: &Bop19Params,
    ren: &mut RasterRenderer,
    dump: Option<&Dump>,
) -> anyhow::Result<Vec<EstErrors>> {
    let depth = load_depth_mm(im.depth_png.as_ref().expect("checked"), im.depth_scale)?;
    anyhow::ensure!(
        depth.len() == (im.k.width * im.k.height) as usize,
        "depth image size differs from the camera's"
    );
    let dist_test = bop19::depth_to_dist(&depth, &im.k);
    let mut gt_dist: BTreeMap<usize, bop19::DistWindow> = BTreeMap::new();
    let mut out = Vec::new();
    for (obj_id, list) in &w.chosen {
        let m = &models[obj_id];
        for c in list {
            let mut est_dist: Option<bop19::DistWindow> = None;
            let mut errors = Vec::new();
            for (gi, g) in w.gts.iter().enumerate() {
                if g.obj_id != *obj_id {
                    continue;
                }
                let overlap =
                    bop19::sphere_projections_overlap(0.5 * m.diameter, c.est.pose.t, g.pose.t);
                let e = if !overlap {
                    vec![1.0; params.vsd_taus.len()]
                } else {
                    if est_dist.is_none() {
                        est_dist = Some(render_dist_mm(
                            ren,
                            &im.k,
                            m.mesh_index,
                            *obj_id,
                            &c.est.pose,
                            dump,
                        )?);
                    }
                    let gd =
                        match gt_dist.entry(gi) {
                            std::collections::btree_map::Entry::Occupied(o) => o.into_mut(),
                            std::collections::btree_map::Entry::Vacant(v) => v.insert(
                                render_dist_mm(ren, &im.k, m.mesh_index, *obj_id, &g.pose, dump)?,
                            ),
                        };
                    bop19::vsd_windowed(
                        &dist_test,
                        im.k.width,
                        est_dist.as_ref().expect("set above"),
                        gd,
                        params.vsd_delta_mm,
                        &params.vsd_taus,
                        m.diameter,
                        true,
                    )
                };
                errors.push((gi, e));
            }
            out.push(EstErrors {
                obj_id: *obj_id,
                est_id: c.est_id,
                score: c.est.score,
                errors,
            });
        }
    }
    Ok(out)
}

pub use crate::study::results::Bop19Figures as SplitAr;

/// A split read once (ground truth in mm, models, symmetries, meshes), to score several sets of
/// estimates and several subsets of its targets, as the study does per variant and bin.
pub struct SplitScorer {
    gt: SplitGtMm,
    models: BTreeMap<u32, ModelMm>,
    meshes: Vec<bico_dataset::mesh::Mesh>,
    params: Bop19Params,
}

impl SplitScorer {
    /// Reads split `split` of the dataset at `dataset` (its targets are enumerated from the
    /// ground truth with `visib_fract ≥ 0.1`, the BOP19 default).
    pub fn new(dataset: &Path, split: &str) -> anyhow::Result<Self> {
        Ok(Self::open(dataset, split, Bop19Params::default())?.0)
    }

    /// The scorer of split `split` with `params`, and the dataset it opened.
    fn open(dataset: &Path, split: &str, params: Bop19Params) -> anyhow::Result<(Self, Dataset)> {
        let ds =
            Dataset::open(dataset).with_context(|| format!("opening {}", dataset.display()))?;
        let sp = ds
            .split(split)
            .with_context(|| format!("{}: no split `{split}`", dataset.display()))?;
        let gt = read_split_gt_mm(sp)?;
        let (models, meshes) = load_models_mm(&ds, dataset, &gt.gts, &params)?;
        Ok((
            Self {
                gt,
                models,
                meshes,
                params,
            },
            ds,
        ))
    }

    /// Matches `ests` (mm) to `targets` and computes the average recalls (VSD only when
    /// `vsd`); the images' work lists too, for the report.
    fn recalls<'a>(
        &'a self,
        ests: &'a [Bop19Est],
        targets: &[Target],
        vsd: bool,
        dump: Option<&Dump>,
    ) -> anyhow::Result<(Recalls, Vec<ImageWork<'a>>)> {
        let t0 = std::time::Instant::now();
        let works = bop19::plan(&self.gt.gts, ests, targets);
        let mssd = bop19::average_recall(
            &works,
            &mssd_errors(&works, &self.models),
            &bop19::single_grid(&self.params.mssd_thresholds),
        );
        let mspd = bop19::average_recall(
            &works,
            &mspd_errors(&works, &self.models, &self.gt.images),
            &bop19::single_grid(&self.params.mspd_thresholds),
        );
        let t_points = t0.elapsed().as_secs_f64();
        let vsd = if vsd {
            vsd_errors(
                &works,
                &self.gt.images,
                &self.models,
                &self.meshes,
                &self.params,
                dump,
            )?
            .map(|e| bop19::average_recall(&works, &e, &bop19::vsd_grid(&self.params)))
        } else {
            None
        };
        let recalls = Recalls {
            vsd,
            mssd,
            mspd,
            t_points,
            t_vsd: t0.elapsed().as_secs_f64() - t_points,
        };
        Ok((recalls, works))
    }

    /// The average recalls of `ests` (poses in metres, as bico's estimates) over the targets of
    /// the GT instances whose visible fraction passes `keep` (and BOP's ≥ 0.1); VSD only when
    /// `vsd`. A target is an (image, object) pair, as in the toolkit: an image with two
    /// instances of one object, only one of them kept, asks for one.
    pub fn ar(
        &self,
        ests: &[bico_dataset::bop::Estimate],
        keep: &(dyn Fn(f64) -> bool + Sync),
        vsd: bool,
    ) -> anyhow::Result<SplitAr> {
        let kept: Vec<Bop19Gt> = self
            .gt
            .gts
            .iter()
            .filter(|g| keep(g.visib_fract))
            .cloned()
            .collect();
        let targets = bop19::enumerate_targets(&kept, self.params.visib_gt_min);
        let ests_mm: Vec<Bop19Est> = ests
            .iter()
            .map(|e| {
                let mut pose = e.pose;
                pose.t *= 1e3;
                Bop19Est {
                    scene_id: e.scene_id,
                    im_id: e.im_id,
                    obj_id: e.obj_id,
                    score: e.score,
                    pose,
                }
            })
            .collect();
        let (r, _) = self.recalls(&ests_mm, &targets, vsd, None)?;
        let (vsd, mssd, mspd) = (r.vsd, r.mssd, r.mspd);
        let ar_vsd = vsd.as_ref().map(|v| v.ar);
        Ok(SplitAr {
            ar_vsd,
            ar_mssd: mssd.ar,
            ar_mspd: mspd.ar,
            ar: ar_vsd.map(|v| bop19::np_mean(&[v, mssd.ar, mspd.ar])),
            targets: mssd.targets,
        })
    }
}
