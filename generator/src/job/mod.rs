//! A generation run: a [`Recipe`] in, a BOP dataset on disk out.
//!
//! Per frame: [`Composer::compose`] (with the renderer when an occlusion bin is targeted),
//! render the clean frame and the 3×-canvas silhouettes of the annotated objects (on the one
//! render thread), then on the worker threads: visibility on the **clean** depth, sensor noise
//! per split level, masks, `scene_gt_info`, and [`DatasetWriter::write_frame`].
//!
//! Guarantees:
//! - **Deterministic**: every random choice of frame `k` derives from `(recipe seed, k)`
//!   ([`frame::frame_seed`]), so the files are byte-identical whatever `--jobs` or `--shard`.
//! - **Sharded**: shard `I/N` renders a contiguous range of scene ids ([`Shard::scenes`]);
//!   merging shards is copying their folders into one.
//! - **Resumable**: a manifest ([`manifest`]) lists the frames whose images and scene JSONs are
//!   on disk; a rerun into the same folder renders only the others (rewriting any half-written
//!   frame whole, and removing the `.bico-tmp-*` temporaries a kill left). Finished frames are
//!   committed (scene JSONs flushed, then the manifest appended) at a scene's end, at most
//!   [`COMMIT_INTERVAL`] after the previous commit, and once [`COMMIT_FRAMES`] frames are
//!   pending (more in long scenes), so a run killed every few seconds still makes progress.
//! - **Refusal touches nothing**: the folder's resume identity ([`identity`]: recipe, seed,
//!   frame count, shard, backend, mesh and texture hashes) is checked before anything is
//!   written; a rerun that differs is refused with what differs, and leaves every file as it
//!   was. So is a folder holding dataset files without a resume header.
//! - **Occlusion targets**: frame `k` of a recipe with `compose.occlusion` aims at bin
//!   `k mod n`; a composition that misses the bin is retried with a derived seed (at most
//!   [`MAX_COMPOSE_ATTEMPTS`] times, counted in [`JobSummary`]); a frame outside its bin is never
//!   written.
//! - IO errors (a full disk) stop the run with the path named; what was flushed stays valid.
//!
//! This module never chooses object poses itself: placement is the composer's.

pub mod bench;
mod frame;
pub mod identity;
pub mod manifest;
pub mod preview;

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Mutex};

use bico_dataset::bop::{self, CameraJson, DatasetInfo, DatasetWriter, GtInstance};
use bico_dataset::{Intrinsics, Mesh, Symmetries};

pub use frame::{frame_seed, mix_seed, write_exr};
use frame::{FrameCtx, Rendered};
use identity::Identity;
use manifest::Manifest;

use crate::compose::{ComposeError, ComposeObject, Composer};
use crate::library::{self, LibraryError};
use crate::recipe::{Recipe, RecipeError, SplitLevel};
use crate::render::{self, Backend, RenderError, Renderer};

/// Compositions tried per occlusion-targeted frame before the run stops with an error.
pub const MAX_COMPOSE_ATTEMPTS: u32 = 12;

/// Pending finished frames that trigger a commit (scene JSONs flushed, then the manifest
/// appended). In a long scene the bound grows to an eighth of the frames the scene has so far,
/// so that rewriting its JSONs stays a small fraction of the data written.
pub const COMMIT_FRAMES: usize = 8;

/// Longest wall time between commits while frames keep finishing.
pub const COMMIT_INTERVAL: std::time::Duration = std::time::Duration::from_secs(2);

/// With other shards writing into the same folder, temporaries in the shared folders (root,
/// `models/`, `.bico_job/`) are removed only when at least this old: a younger one may be
/// another shard's write in flight.
const SHARED_TMP_MIN_AGE: std::time::Duration = std::time::Duration::from_secs(600);

/// The frames pending that trigger a commit after frame `im_id` of a scene.
fn commit_frames(im_id: u64) -> usize {
    COMMIT_FRAMES.max((im_id / 8) as usize)
}

/// Errors of a run. File errors name the path.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// The recipe is invalid.
    #[error(transparent)]
    Recipe(#[from] RecipeError),
    /// An object could not be loaded.
    #[error(transparent)]
    Library(#[from] LibraryError),
    /// The composer refused the configuration or failed.
    #[error("compose: {0}")]
    Compose(String),
    /// The renderer failed.
    #[error("render: {0}")]
    Render(#[from] RenderError),
    /// Writing the dataset failed (names the file).
    #[error(transparent)]
    Bop(#[from] bop::BopError),
    /// A file operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The output folder belongs to another run (nothing was written).
    #[error("{}: {problem}", path.display())]
    Mismatch {
        /// The manifest header, or the folder.
        path: PathBuf,
        /// What differs.
        problem: String,
    },
    /// A frame's data were inconsistent.
    #[error("frame {k}: {problem}")]
    Frame {
        /// Global frame index.
        k: u64,
        /// What went wrong.
        problem: String,
    },
    /// No composition reached the frame's occlusion bin.
    #[error(
        "frame {k}: no composition reached visible fraction [{}, {}) in {attempts} attempts; widen the bin or raise compose.occlusion.max_renders",
        bin[0], bin[1]
    )]
    TargetNotReached {
        /// Global frame index.
        k: u64,
        /// The bin.
        bin: [f64; 2],
        /// Compositions tried.
        attempts: u32,
    },
    /// A `--shard` value is malformed.
    #[error("shard `{0}`: expected I/N with 0 <= I < N")]
    BadShard(String),
    /// A worker thread panicked while holding a lock.
    #[error("a worker thread panicked")]
    Poisoned,
}

/// One shard of a run: `index` of `count` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// 0-based shard index.
    pub index: u32,
    /// Number of shards (≥ 1).
    pub count: u32,
}

impl Default for Shard {
    fn default() -> Self {
        Self { index: 0, count: 1 }
    }
}

impl std::str::FromStr for Shard {
    type Err = JobError;
    fn from_str(s: &str) -> Result<Self, JobError> {
        let bad = || JobError::BadShard(s.to_string());
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (u32, u32) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// The contiguous scene ids of this shard out of `total` scenes: `[I·S/N, (I+1)·S/N)`.
    /// Shards partition `0..total`.
    pub fn scenes(&self, total: u32) -> Range<u32> {
        let (i, n, s) = (self.index as u64, self.count as u64, total as u64);
        (i * s / n) as u32..((i + 1) * s / n) as u32
    }
}

/// How to run a recipe.
#[derive(Debug, Clone)]
pub struct JobOptions {
    /// Dataset root folder (created).
    pub out: PathBuf,
    /// Which scenes to render.
    pub shard: Shard,
    /// Renderer backend.
    pub backend: Backend,
    /// Threads: 1 = everything on the calling thread; J ≥ 2 = one render thread plus J − 1
    /// encoding/writing threads, and a rayon pool of J threads for the per-pixel loops.
    pub jobs: usize,
    /// Testing aid: stop abruptly (no final flush, as if killed) after rendering this many
    /// frames.
    #[doc(hidden)]
    pub stop_after: Option<usize>,
}

impl JobOptions {
    /// Options for `out` with one shard, the automatic backend and one thread.
    pub fn new(out: &Path) -> Self {
        Self {
            out: out.to_path_buf(),
            shard: Shard::default(),
            backend: Backend::Auto,
            jobs: 1,
            stop_after: None,
        }
    }
}

/// Progress of a run, reported after every finished frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Frames of this shard finished (including those of earlier runs).
    pub done: u64,
    /// Frames of this shard.
    pub total: u64,
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct JobSummary {
    /// The renderer that ran (`Renderer::backend_name`).
    pub backend: String,
    /// The splits written.
    pub splits: Vec<SplitLevel>,
    /// Scene ids of this shard.
    pub scenes: Range<u32>,
    /// Frames of this shard.
    pub frames_in_shard: u64,
    /// Frames found finished by an earlier run and skipped.
    pub frames_skipped: u64,
    /// Frames rendered and written by this run.
    pub frames_written: u64,
    /// Frames with an occlusion target.
    pub occlusion_frames: u64,
    /// Extra compositions needed because one missed its bin.
    pub occlusion_retries: u64,
    /// Renders the composer used for occlusion targeting (sum over accepted compositions).
    pub compose_renders: u64,
    /// Depth pixels clamped at 65535 units.
    pub depth_clamped: u64,
    /// Wall time, seconds.
    pub seconds: f64,
    /// True when `stop_after` ended the run early.
    pub interrupted: bool,
}

/// Objects of a recipe, loaded: `(obj_id, mesh in metres, symmetries)`.
pub fn load_objects(recipe: &Recipe) -> Result<Vec<(u32, Mesh, Symmetries)>, JobError> {
    let mut out = Vec::with_capacity(recipe.objects.len());
    for (i, o) in recipe.objects.iter().enumerate() {
        let obj = library::load_object(&o.object, o.scale)?;
        let sym = match &o.symmetries {
            None => obj.symmetries,
            Some(s) => Symmetries {
                discrete: s
                    .discrete
                    .iter()
                    .filter_map(|m| bico_dataset::Pose::from_row_major_4x4(m).ok())
                    .collect(),
                continuous: s
                    .continuous
                    .iter()
                    .map(|c| bico_dataset::model::ContinuousSymmetry {
                        axis: glam::DVec3::from_array(c.axis).normalize(),
                        offset: glam::DVec3::from_array(c.offset_m),
                    })
                    .collect(),
            },
        };
        out.push((recipe.obj_id(i), obj.mesh, sym));
    }
    Ok(out)
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> JobError + '_ {
    move |source| JobError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn write_json(path: &Path, v: &impl serde::Serialize) -> Result<(), JobError> {
    let mut text = serde_json::to_string_pretty(v).map_err(|e| JobError::Frame {
        k: 0,
        problem: format!("{}: {e}", path.display()),
    })?;
    text.push('\n');
    bico_dataset::io::write_atomic(path, text.as_bytes()).map_err(io_err(path))
}

/// Dataset-level files: models/, camera.json, dataset_info.json and (with a sweep) sweep.json.
fn write_dataset_files(
    recipe: &Recipe,
    out: &Path,
    objects: &[(u32, Mesh, Symmetries)],
) -> Result<(), JobError> {
    let list: Vec<(u32, &Mesh, &Symmetries)> = objects.iter().map(|(i, m, s)| (*i, m, s)).collect();
    library::write_models(out, &list)?;
    let k = recipe
        .intrinsics()
        .map_err(|e| JobError::Compose(e.to_string()))?;
    bop::scene::write_camera_json(
        &out.join("camera.json"),
        &CameraJson::from_intrinsics(&k, recipe.images.depth_scale),
    )?;
    let mut info = DatasetInfo {
        name: Some(recipe.name.clone()),
        obj_ids: Some(objects.iter().map(|o| o.0).collect()),
        symmetric_obj_ids: Some(
            objects
                .iter()
                .filter(|o| !o.2.is_empty())
                .map(|o| o.0)
                .collect(),
        ),
        ..Default::default()
    };
    info.extra.insert(
        "generator".into(),
        serde_json::json!({ "tool": "bico generate", "seed": recipe.seed, "frames": recipe.frames }),
    );
    info.extra.insert(
        "recipe".into(),
        serde_json::to_value(recipe).unwrap_or(serde_json::Value::Null),
    );
    write_json(&out.join("dataset_info.json"), &info)?;
    if !recipe.sensor.noise_levels.is_empty() {
        write_json(
            &out.join("sweep.json"),
            &serde_json::json!({
                "base_split": recipe.split,
                "sweep": recipe.sensor.sweep,
                "splits": recipe.splits(),
            }),
        )?;
    }
    Ok(())
}

/// Refuses an output folder before anything is written into it: when another shard's header
/// there differs from `identity` (beyond the shard), or when, with no header at all, the folder
/// holds dataset files (another dataset, which `write_dataset_files` would overwrite). Returns
/// whether other shards share the folder.
fn check_folder(
    out: &Path,
    shard_name: &str,
    identity: &Identity,
    splits: &[SplitLevel],
) -> Result<bool, JobError> {
    let others = manifest::other_headers(out, shard_name)?;
    for h in &others {
        manifest::check_header(h, identity, false)?;
    }
    if others.is_empty() && !manifest::header_path(out, shard_name).is_file() {
        let names = ["camera.json", "dataset_info.json", "sweep.json", "models"]
            .into_iter()
            .chain(splits.iter().map(|s| s.split.as_str()));
        let found: Vec<String> = names
            .filter(|n| out.join(n).exists())
            .map(|n| format!("`{n}`"))
            .collect();
        if !found.is_empty() {
            return Err(JobError::Mismatch {
                path: out.to_path_buf(),
                problem: format!(
                    "holds {} but no resume header of `bico generate` (.bico_job/{shard_name}.json): it is another dataset, which this run would overwrite; use a new --out, or delete the folder to start over",
                    found.join(", ")
                ),
            });
        }
    }
    Ok(!others.is_empty())
}

/// Removes the `.bico-tmp-*` files an interrupted run of this job left (a kill during an atomic
/// write): every one in this shard's scene folders (no other shard writes there), and in the
/// shared folders (root, `models/`, `.bico_job/`) every one, or with other shards in the folder
/// only those older than [`SHARED_TMP_MIN_AGE`]. Nothing else is touched. Returns the count.
fn remove_stale_temporaries(
    out: &Path,
    splits: &[SplitLevel],
    scenes: Range<u32>,
    shared: bool,
) -> Result<usize, JobError> {
    let rm = |dir: &Path, recursive: bool, age: std::time::Duration| {
        bico_dataset::io::remove_temporaries(dir, recursive, age)
            .map(|v| v.len())
            .map_err(io_err(dir))
    };
    let mut n = 0;
    for s in splits {
        for id in scenes.clone() {
            let dir = out.join(&s.split).join(format!("{id:06}"));
            n += rm(&dir, true, std::time::Duration::ZERO)?;
        }
    }
    let age = if shared {
        SHARED_TMP_MIN_AGE
    } else {
        std::time::Duration::ZERO
    };
    for dir in [
        out.to_path_buf(),
        out.join("models"),
        manifest::job_dir(out),
    ] {
        n += rm(&dir, false, age)?;
    }
    Ok(n)
}

/// Bookkeeping shared by the workers: manifest, commit batching, per-scene completion.
struct Book {
    manifest: Manifest,
    pending: Vec<u64>,
    remaining: BTreeMap<u32, u32>,
    written: u64,
    clamped: u64,
    total: u64,
    /// Frames per scene.
    fps: u64,
    last_commit: std::time::Instant,
}

impl Book {
    /// Records finished frame `k` of `scene`; commits (flushes the writers, then appends the
    /// pending frames to the manifest) when the scene is complete, when [`commit_frames`]
    /// frames are pending, or when the last commit is [`COMMIT_INTERVAL`] old.
    fn finished(
        &mut self,
        k: u64,
        scene: u32,
        clamped: usize,
        writers: &[Mutex<DatasetWriter>],
    ) -> Result<Progress, JobError> {
        self.pending.push(k);
        self.written += 1;
        self.clamped += clamped as u64;
        let left = self.remaining.entry(scene).or_insert(1);
        *left = left.saturating_sub(1);
        let scene_done = *left == 0;
        let due = scene_done
            || self.pending.len() >= commit_frames(k % self.fps.max(1))
            || self.last_commit.elapsed() >= COMMIT_INTERVAL;
        if due {
            for w in writers {
                let mut w = w.lock().map_err(|_| JobError::Poisoned)?;
                if scene_done {
                    w.finish_scene(scene)?;
                }
                w.flush()?;
            }
            let p = std::mem::take(&mut self.pending);
            self.manifest.append(&p)?;
            self.last_commit = std::time::Instant::now();
        }
        Ok(Progress {
            done: self.manifest.len() as u64 + self.pending.len() as u64,
            total: self.total,
        })
    }
}

/// Runs `recipe` (read from `recipe_file`, named in errors) into `opts.out`. `progress` is
/// called after every finished frame, from any thread.
pub fn run(
    recipe: &Recipe,
    recipe_file: &Path,
    opts: &JobOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<JobSummary, JobError> {
    let t0 = std::time::Instant::now();
    let Setup {
        objects,
        cam,
        composer,
        all_meshes,
        mut renderer,
        backend,
        identity,
    } = setup(recipe, recipe_file, opts)?;

    // The folder is checked before anything is written into it: a refused run changes nothing.
    let splits = recipe.splits();
    let scenes = opts.shard.scenes(recipe.scene_count());
    let shard_name = format!("shard-{}-of-{}", opts.shard.index, opts.shard.count);
    let manifest = open_output(&opts.out, &shard_name, &identity, &splits, &scenes)?;
    write_dataset_files(recipe, &opts.out, &objects)?;

    let FramePlan {
        fps,
        frames,
        todo,
        skipped,
        remaining,
    } = plan_frames(recipe, &scenes, &manifest);
    let writers = create_writers(&opts.out, &splits)?;
    let ctx = frame_ctx(recipe, cam, &splits, all_meshes);
    let book = Mutex::new(Book {
        manifest,
        pending: Vec::new(),
        remaining,
        written: 0,
        clamped: 0,
        total: frames.len() as u64,
        fps,
        last_commit: std::time::Instant::now(),
    });
    let (first_err, stats) = render_frames(
        recipe,
        opts,
        &composer,
        renderer.as_mut(),
        &ctx,
        &writers,
        &book,
        &todo,
        progress,
    )?;
    let interrupted = opts.stop_after.is_some_and(|n| n < todo.len());
    let mut book = book.into_inner().map_err(|_| JobError::Poisoned)?;
    if interrupted && first_err.is_none() {
        // Simulated kill: nothing more is flushed or recorded.
        std::mem::forget(writers);
        return Ok(summary(
            backend, splits, scenes, &frames, skipped, &book, &stats, t0, true,
        ));
    }
    // Flush what was written (also after an error: those frames are whole and recorded).
    let flush_err = finish_writers(writers);
    if flush_err.is_none() {
        let p = std::mem::take(&mut book.pending);
        book.manifest.append(&p)?;
        book.manifest.compact()?;
    }
    if let Some(e) = first_err.or(flush_err) {
        return Err(e);
    }
    Ok(summary(
        backend, splits, scenes, &frames, skipped, &book, &stats, t0, false,
    ))
}

/// What a run builds before it touches the output folder: the objects, the camera, the
/// composer, the meshes it renders, the renderer holding them, and the resume identity.
struct Setup {
    /// The recipe's objects: id, mesh and symmetries.
    objects: Vec<(u32, Mesh, Symmetries)>,
    /// The recipe's camera intrinsics.
    cam: Intrinsics,
    /// The composer placing the objects, distractors and occluders.
    composer: Composer,
    /// Every mesh the composer places (the objects first), as given to the renderer.
    all_meshes: Vec<Mesh>,
    /// The renderer, its meshes set.
    renderer: Box<dyn Renderer>,
    /// The renderer's backend name.
    backend: String,
    /// The resume identity of this run's shard.
    identity: Identity,
}

/// Validates `recipe`, loads and checks its objects, and builds the composer, the renderer
/// (with every mesh set) and the resume identity.
fn setup(recipe: &Recipe, recipe_file: &Path, opts: &JobOptions) -> Result<Setup, JobError> {
    recipe.validate(recipe_file)?;
    let objects = load_objects(recipe)?;
    let meshes: Vec<Mesh> = objects.iter().map(|o| o.1.clone()).collect();
    recipe.check_objects(recipe_file, &meshes)?;
    let cam = recipe
        .intrinsics()
        .map_err(|e| JobError::Compose(e.to_string()))?;
    let compose_objects: Vec<ComposeObject<'_>> = objects
        .iter()
        .map(|(id, m, _)| ComposeObject {
            mesh: m,
            obj_id: *id,
        })
        .collect();
    let composer = Composer::new(&recipe.compose, &compose_objects)
        .map_err(|e| JobError::Compose(e.to_string()))?;
    let all_meshes = composer.meshes();
    let mut renderer = render::create_renderer(opts.backend)?;
    renderer.set_meshes(&all_meshes)?;
    let backend = renderer.backend_name();
    let object_meshes: Vec<(u32, &Mesh)> = objects.iter().map(|(id, m, _)| (*id, m)).collect();
    let identity = Identity::new(
        recipe,
        opts.shard,
        &backend,
        &object_meshes,
        &all_meshes[objects.len()..],
    )?;
    Ok(Setup {
        objects,
        cam,
        composer,
        all_meshes,
        renderer,
        backend,
        identity,
    })
}

/// Creates the output folder `out`, checks it ([`check_folder`]), opens this shard's manifest
/// (warning when the folder predates the identity check) and removes the temporaries of an
/// interrupted run ([`remove_stale_temporaries`]).
fn open_output(
    out: &Path,
    shard_name: &str,
    identity: &Identity,
    splits: &[SplitLevel],
    scenes: &Range<u32>,
) -> Result<Manifest, JobError> {
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    let shared = check_folder(out, shard_name, identity, splits)?;
    let manifest = Manifest::open(out, shard_name, identity)?;
    if manifest.predates_identity() {
        tracing::warn!(
            "{}: this folder predates the resume identity check: only its recipe and shard were compared; \
             its backend and mesh contents were not recorded, so resume it only with the same ones",
            manifest::header_path(out, shard_name).display()
        );
    }
    let removed = remove_stale_temporaries(out, splits, scenes.clone(), shared)?;
    if removed > 0 {
        tracing::info!("removed {removed} temporary files of an interrupted run");
    }
    Ok(manifest)
}

/// The frames of a shard and those of them still to render.
struct FramePlan {
    /// Frames per scene.
    fps: u64,
    /// Every global frame index of the shard, in order.
    frames: Vec<u64>,
    /// The frames not finished earlier, in order.
    todo: Vec<u64>,
    /// How many frames were finished earlier.
    skipped: u64,
    /// Frames to render per scene id.
    remaining: BTreeMap<u32, u32>,
}

/// Frames of the shard's `scenes`, minus those `manifest` lists as finished earlier.
fn plan_frames(recipe: &Recipe, scenes: &Range<u32>, manifest: &Manifest) -> FramePlan {
    let fps = recipe.frames_per_scene as u64;
    let frames: Vec<u64> =
        (scenes.start as u64 * fps..(scenes.end as u64 * fps).min(recipe.frames as u64)).collect();
    let todo: Vec<u64> = frames
        .iter()
        .copied()
        .filter(|&k| !manifest.is_done(k))
        .collect();
    let skipped = (frames.len() - todo.len()) as u64;
    let mut remaining = BTreeMap::new();
    for &k in &todo {
        *remaining.entry((k / fps) as u32).or_insert(0u32) += 1;
    }
    FramePlan {
        fps,
        frames,
        todo,
        skipped,
        remaining,
    }
}

/// One dataset writer per output split, flushed only when [`Book`] commits.
fn create_writers(
    out: &Path,
    splits: &[SplitLevel],
) -> Result<Vec<Mutex<DatasetWriter>>, JobError> {
    splits
        .iter()
        .map(|s| {
            let mut w = DatasetWriter::create(out, &s.split)?;
            w.set_flush_every(usize::MAX);
            Ok(Mutex::new(w))
        })
        .collect::<Result<_, JobError>>()
}

/// What the workers need of `recipe` to finish a frame into every split.
fn frame_ctx(
    recipe: &Recipe,
    cam: Intrinsics,
    splits: &[SplitLevel],
    meshes: Vec<Mesh>,
) -> FrameCtx {
    FrameCtx {
        camera: cam,
        images: recipe.images.clone(),
        rule: recipe.visibility.rule,
        delta_m: recipe.visibility.delta_m as f32,
        chains: splits.iter().map(|s| recipe.chains(s.level)).collect(),
        seed: recipe.seed,
        meshes,
    }
}

/// Renders the first `opts.stop_after` frames of `todo` (all without it) through [`pipeline`]
/// on `opts.jobs` threads, writing and recording each in `book`. Returns the pipeline's first
/// error and the render counts; fails only when the thread pool cannot be built.
#[allow(clippy::too_many_arguments)]
fn render_frames(
    recipe: &Recipe,
    opts: &JobOptions,
    composer: &Composer,
    renderer: &mut dyn Renderer,
    ctx: &FrameCtx,
    writers: &[Mutex<DatasetWriter>],
    book: &Mutex<Book>,
    todo: &[u64],
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(Option<JobError>, RenderStats), JobError> {
    let needs_normals = !recipe.sensor.depth.is_empty();
    let mut stats = RenderStats::default();
    let limit = opts.stop_after.unwrap_or(usize::MAX);
    let jobs = opts.jobs.max(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| JobError::Compose(format!("thread pool: {e}")))?;

    let process = |item: Rendered| -> Result<(), JobError> {
        let clamped = pool.install(|| frame::write_frame(ctx, &item, writers))?;
        let p = book.lock().map_err(|_| JobError::Poisoned)?.finished(
            item.k,
            item.scene_id,
            clamped,
            writers,
        )?;
        progress(p);
        Ok(())
    };
    let mut render_one = |k: u64| -> Result<Rendered, JobError> {
        pool.install(|| {
            render_frame(
                recipe,
                composer,
                &mut *renderer,
                ctx,
                k,
                needs_normals,
                &mut stats,
            )
        })
    };

    let first_err = pipeline(
        &todo[..todo.len().min(limit)],
        jobs,
        &mut render_one,
        &process,
    );
    Ok((first_err, stats))
}

/// Finishes (flushes) every writer, also after a failed one; returns the first error.
fn finish_writers(writers: Vec<Mutex<DatasetWriter>>) -> Option<JobError> {
    let mut flush_err = None;
    for w in writers {
        match w.into_inner() {
            Ok(w) => {
                if let Err(e) = w.finish() {
                    flush_err.get_or_insert(JobError::from(e));
                }
            }
            Err(_) => {
                flush_err.get_or_insert(JobError::Poisoned);
            }
        }
    }
    flush_err
}

/// Renders `todo` in order on the calling thread and processes each frame: inline when
/// `jobs == 1`, else on `jobs − 1` worker threads fed through a bounded channel. Returns the
/// first error; after one, rendering stops and queued frames are dropped.
pub(crate) fn pipeline(
    todo: &[u64],
    jobs: usize,
    render_one: &mut dyn FnMut(u64) -> Result<Rendered, JobError>,
    process: &(dyn Fn(Rendered) -> Result<(), JobError> + Sync),
) -> Option<JobError> {
    if jobs <= 1 {
        for &k in todo {
            if let Err(e) = render_one(k).and_then(process) {
                return Some(e);
            }
        }
        return None;
    }
    let failed = AtomicBool::new(false);
    let errors: Mutex<Vec<JobError>> = Mutex::new(Vec::new());
    let (tx, rx) = mpsc::sync_channel::<Rendered>(2 * jobs);
    let rx = Mutex::new(rx);
    let mut first_err = None;
    std::thread::scope(|s| {
        for _ in 0..jobs - 1 {
            s.spawn(|| loop {
                let item = match rx.lock() {
                    Ok(r) => r.recv(),
                    Err(_) => break,
                };
                let Ok(item) = item else { break };
                if failed.load(Ordering::SeqCst) {
                    continue; // drain the channel
                }
                if let Err(e) = process(item) {
                    failed.store(true, Ordering::SeqCst);
                    if let Ok(mut v) = errors.lock() {
                        v.push(e);
                    }
                }
            });
        }
        for &k in todo {
            if failed.load(Ordering::SeqCst) {
                break;
            }
            match render_one(k) {
                Ok(item) => {
                    if tx.send(item).is_err() {
                        break;
                    }
                }
                Err(e) => {
                    failed.store(true, Ordering::SeqCst);
                    first_err = Some(e);
                    break;
                }
            }
        }
        drop(tx);
    });
    first_err.or_else(|| {
        errors
            .into_inner()
            .ok()
            .and_then(|mut v| v.drain(..).next())
    })
}

/// The run's [`JobSummary`] from its shard, frame plan, book and render counts.
#[allow(clippy::too_many_arguments)]
fn summary(
    backend: String,
    splits: Vec<SplitLevel>,
    scenes: Range<u32>,
    frames: &[u64],
    skipped: u64,
    book: &Book,
    stats: &RenderStats,
    t0: std::time::Instant,
    interrupted: bool,
) -> JobSummary {
    JobSummary {
        backend,
        splits,
        scenes,
        frames_in_shard: frames.len() as u64,
        frames_skipped: skipped,
        frames_written: book.written,
        occlusion_frames: stats.occlusion_frames,
        occlusion_retries: stats.retries,
        compose_renders: stats.renders,
        depth_clamped: book.clamped,
        seconds: t0.elapsed().as_secs_f64(),
        interrupted,
    }
}

#[derive(Debug, Default)]
struct RenderStats {
    occlusion_frames: u64,
    retries: u64,
    renders: u64,
}

/// Composes and renders global frame `k` (on the render thread).
fn render_frame(
    recipe: &Recipe,
    composer: &Composer,
    renderer: &mut dyn Renderer,
    ctx: &FrameCtx,
    k: u64,
    needs_normals: bool,
    stats: &mut RenderStats,
) -> Result<Rendered, JobError> {
    let fs = frame_seed(recipe.seed, k);
    let bin = recipe.occlusion_bin(k);
    let fps = recipe.frames_per_scene as u64;
    if bin.is_some() {
        stats.occlusion_frames += 1;
    }
    for attempt in 0..MAX_COMPOSE_ATTEMPTS {
        let seed = mix_seed(fs, 0xC0DE + attempt as u64);
        let composed = match composer.compose(
            &ctx.camera,
            seed,
            bin,
            if bin.is_some() {
                Some(&mut *renderer)
            } else {
                None
            },
        ) {
            Ok(c) => c,
            Err(ComposeError::TargetNotReached { .. }) => {
                stats.retries += 1;
                continue;
            }
            Err(e) => return Err(JobError::Compose(e.to_string())),
        };
        let n = composed
            .placed
            .iter()
            .take_while(|p| p.obj_id.is_some())
            .count();
        let gt: Vec<GtInstance> = composed.placed[..n]
            .iter()
            .map(|p| GtInstance {
                obj_id: p.obj_id.unwrap_or(0),
                pose: p.pose,
            })
            .collect();
        let mut scene = composed.render_scene(&ctx.camera);
        scene.normals = needs_normals;
        let (frame, silhouettes) = renderer.render_with_silhouettes(&scene, n, 3)?;
        let mut annot_scene = scene;
        annot_scene.objects.truncate(n);
        let mut r = Rendered {
            k,
            scene_id: (k / fps) as u32,
            im_id: (k % fps) as u32,
            annot_scene,
            gt,
            cam_w2c: Some(composed.cam_w2c),
            target: None,
            frame,
            silhouettes,
        };
        let (Some(bin), Some(t)) = (bin, composed.target.as_ref()) else {
            return Ok(r);
        };
        // Check the bin with the job's own visibility rule before accepting the frame.
        let g = t.gt_id;
        if g >= n {
            return Err(JobError::Frame {
                k,
                problem: format!("target gt_id {g} is not among the {n} annotated objects"),
            });
        }
        let visib = target_visib(ctx, &r, g)?;
        let in_bin = visib >= bin[0] && (visib < bin[1] || (bin[1] >= 1.0 && visib <= 1.0));
        if in_bin {
            stats.renders += t.renders as u64;
            r.target = Some((g, bin, visib));
            return Ok(r);
        }
        stats.retries += 1;
    }
    Err(JobError::TargetNotReached {
        k,
        bin: bin.unwrap_or([0.0, 1.0]),
        attempts: MAX_COMPOSE_ATTEMPTS,
    })
}

/// The visible fraction of annotated instance `g` of a rendered frame, by the recipe's rule.
fn target_visib(ctx: &FrameCtx, r: &Rendered, g: usize) -> Result<f64, JobError> {
    let mut one = r.annot_scene.clone();
    one.objects = vec![r.annot_scene.objects[g]];
    let sil = vec![r.silhouettes[g].clone()];
    let opts = crate::visibility::VisibilityOptions {
        delta: ctx.delta_m,
        surface_samples: 0,
        seed: 0,
    };
    let v = crate::visibility::compute_visibility(
        &one,
        &ctx.meshes,
        &r.frame,
        &sil,
        &r.frame.depth,
        &opts,
    )
    .map_err(|e| JobError::Frame {
        k: r.k,
        problem: e.to_string(),
    })?;
    Ok(frame::chosen(&v[0], ctx.rule).visib_fract)
}

#[cfg(test)]
mod tests;
