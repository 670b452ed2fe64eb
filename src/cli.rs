//! The command line as clap sees it: flags only, no logic.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// bico: robust 6D object pose estimation from RGB-D images.
///
/// Generates synthetic BOP datasets (rendered scenes, depth-sensor noise, exact masks and poses),
/// trains and runs BiCo-Net and classical baselines, scores estimates with the published metrics,
/// runs robustness studies against occlusion, noise and mask quality, and benchmarks each stage.
/// Units are metres inside; BOP files keep their millimetres.
#[derive(Debug, Parser)]
#[command(name = "bico", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// More log output (-v info, -vv debug). BICO_LOG=<filter> overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,

    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Summarise a BOP dataset: splits, scenes, frames, objects, instances, visible fractions.
    ///
    /// Example: bico inspect ../shared/data/ycbv
    Inspect {
        /// Root folder of the dataset (the one holding models/ and the split folders).
        dir: PathBuf,
        /// Print the summary as JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Check a dataset against the BOP format; lists every problem with file and field.
    ///
    /// Exit status 0 when there is no error (warnings allowed), 1 when there is any.
    ///
    /// Every RGB, depth and mask image is decoded and every model loaded, so a truncated file
    /// is caught here and not in a later evaluate or score; intrinsics (camera.json and every
    /// cam_K) must be finite, with positive focal lengths and the principal point inside the
    /// image.
    ///
    /// Example: bico validate ../shared/data/lmo
    Validate {
        /// Root folder of the dataset.
        dir: PathBuf,
        /// Read image headers only and do not load the models (faster; misses truncated files).
        #[arg(long)]
        quick: bool,
    },
    /// Score a BOP19 results CSV against the ground truth.
    ///
    /// --protocol ycbv (default): the YCB-Video toolbox convention (PoseCNN, RSS 2018). Per
    /// object and pooled over instances: ADD, ADD-S and ADD(-S) AUC (integrated to 0.1 m),
    /// ADD-S < 2 cm, ADD(-S) < 0.1 d, median rotation and translation errors of the matched
    /// estimates, with instance counts. Every GT instance is scored (no visibility filter); per
    /// image and object the estimates in decreasing score each take the unmatched GT with the
    /// lowest ADD(-S); a GT instance with no estimate counts as a failure. Estimates of equal
    /// score are ordered by their pose, the lexicographically smallest BOP row (R row-major,
    /// then t) first, so the result never depends on the order of the rows. An estimate with no
    /// ground truth (its image is not in the split, or its object not in the image) is an error
    /// naming its line, unless --ignore-unscorable. Estimates beyond the number of GT instances
    /// are not used and are counted. An empty file, or one with only the header, is refused;
    /// `time` must be >= 0 or -1 (unknown).
    ///
    /// --protocol bop19: the BOP Challenge 2019 evaluation (the toolkit's eval_bop19_pose.py):
    /// targets with visib_fract >= --visib-gt-min, at most inst_count estimates per target,
    /// matching per error threshold, recall per threshold, and AR_VSD (bico's rasterizer
    /// renders the depth), AR_MSSD, AR_MSPD and AR, per object and overall. See docs/scoring.md.
    ///
    /// Example: bico score --dataset ../shared/data/ycbv --results est_ycbv-test.csv --json scores.json
    Score {
        /// Root folder of the dataset with the ground truth.
        #[arg(long)]
        dataset: PathBuf,
        /// BOP19 results CSV (scene_id,im_id,obj_id,score,R,t,time).
        #[arg(long)]
        results: PathBuf,
        /// Split to score against.
        #[arg(long, default_value = "test")]
        split: String,
        /// ycbv (YCB-Video toolbox ADD(-S) figures) or bop19 (BOP Challenge average recalls).
        #[arg(long, default_value = "ycbv", value_parser = ["ycbv", "bop19"])]
        protocol: String,
        /// bop19 only: minimum visib_fract of a GT instance to be a target.
        #[arg(long, default_value_t = 0.1)]
        visib_gt_min: f64,
        /// ycbv only: object ids scored with ADD-S inside ADD(-S). Default: from
        /// dataset_info.json where present (PoseCNN list for YCB-V), otherwise the objects with
        /// symmetries in models_info.json.
        #[arg(long, value_delimiter = ',')]
        symmetric: Option<Vec<u32>>,
        /// Also write every number as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// ycbv only: score the other estimates when some have no ground truth (they are still
        /// named on stderr and listed under `unscored` in --json) instead of refusing the file.
        #[arg(long)]
        ignore_unscorable: bool,
        /// bop19 only, for the toolkit comparison script: write every VSD depth render here.
        #[arg(long, hide = true)]
        dump_renders: Option<PathBuf>,
    },
    /// The robustness study: generate, train, evaluate every variant on the occlusion and noise
    /// sweeps, then write DIR/results.json and the report DIR/report/ (tables with bootstrap
    /// intervals, plots, overlay pictures). Finished stages are skipped on a rerun.
    ///
    /// Bring your own estimator: `--export-bop DIR` writes every test split as a BOP dataset
    /// (DIR/<split id>/, each with a README, test_targets_bop19.json, a BOP19 results-CSV
    /// template and bico's own estimates where evaluated) after running only the generate
    /// stages; the recipe's [[evaluate.external]] entries (name = "mine",
    /// path = "results/mine_{split}.csv") then score your CSVs like bico's variants. Adding or
    /// changing them in an existing study folder reruns only the score and report stages.
    /// See docs/study.md.
    ///
    /// Example: bico study --recipe scenes/study-quick.toml --out study-out
    ///          bico study --report-only study-out
    ///          bico study --compare study-a study-b --out cmp
    ///          bico study --recipe scenes/study-quick.toml --out study-out --export-bop bop-export
    Study {
        /// The study recipe (TOML).
        #[arg(long, required_unless_present_any = ["report_only", "compare"])]
        recipe: Option<PathBuf>,
        /// Output folder (for --compare: where compare.md and compare.json go; default: print only).
        #[arg(long, required_unless_present_any = ["report_only", "compare"])]
        out: Option<PathBuf>,
        /// Only rewrite DIR/report/ from DIR/results.json.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["recipe", "compare"])]
        report_only: Option<PathBuf>,
        /// Put two studies side by side (each a study folder or its results.json).
        #[arg(long, num_args = 2, value_names = ["A", "B"], conflicts_with = "recipe")]
        compare: Option<Vec<PathBuf>>,
        /// Export the study's test splits as BOP datasets into DIR (one folder per split, with
        /// a README of the layout and a results-CSV template) and stop: only the generate
        /// stages run (or are reused from --out).
        #[arg(long, value_name = "DIR", requires = "recipe", conflicts_with_all = ["report_only", "compare"])]
        export_bop: Option<PathBuf>,
        /// Folder of real BOP datasets for the recipe's [real] sim-to-real section (default:
        /// $BICO_REAL_DATA; without either, that section is skipped with a message).
        #[arg(long, value_name = "DIR")]
        real_data: Option<PathBuf>,
    },
    /// Generate a synthetic BOP dataset from a recipe (scenes/*.toml).
    ///
    /// Deterministic: the same recipe and seed give the same bytes for any --jobs and --shard.
    /// Resumable: rerun the same command after an interruption and it finishes the missing
    /// frames. Prints which renderer backend ran.
    ///
    /// Example: bico generate --recipe scenes/tabletop.toml --out out/tabletop --frames 50 --preview
    Generate {
        /// The recipe (TOML).
        #[arg(long)]
        recipe: PathBuf,
        /// Output dataset folder.
        #[arg(long)]
        out: PathBuf,
        /// Override the recipe's frame count.
        #[arg(long)]
        frames: Option<u32>,
        /// Override the recipe's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Render only shard I of N (0-based): a contiguous range of scene ids. Merge shards by
        /// copying their folders into one.
        #[arg(long, default_value = "0/1")]
        shard: String,
        /// Renderer: wgpu, cpu (the ray-casting reference), raster (the CPU rasterizer: the
        /// fastest choice on a machine without a GPU), or auto (wgpu when an adapter exists,
        /// else cpu).
        #[arg(long, default_value = "auto")]
        backend: String,
        /// Threads: one renders, the others add noise, encode and write.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Also write a contact sheet of the first frames to OUT/preview.png.
        #[arg(long)]
        preview: bool,
    },
    /// Train BiCo-Net on a BOP dataset; resumes when RUN already holds a run.
    ///
    /// Writes RUN/run.json, RUN/best.ckpt (best validation ADD(-S) AUC of the PoseReg pose),
    /// RUN/last.ckpt (weights + Adam state, every epoch), RUN/log.csv (every loss term per step)
    /// and RUN/val.csv (per epoch). Validation uses a held-out split or a held-out fraction of the
    /// training split's scenes, never a test split.
    ///
    /// Example: bico train --data out/ds --config small --out runs/small --epochs 20 --crop 64
    Train(TrainArgs),
    /// Estimate the pose of every GT instance of a split and write BOP19 results CSVs.
    ///
    /// Masks are the dataset's mask_visib (GT masks stand in for a detector). Variants:
    /// pose-reg, bcm-s, bcm-s-pr, bcm-m, bcm-m-pr, bcm, full (default), ransac, ransac-s,
    /// ransac-m, icp (no --model needed), each with an optional :parity, :proper, :quaternion or
    /// :robust averaging. Several variants write one CSV each, results_<variant>.csv.
    ///
    /// Example: bico estimate --model runs/lm --data ../shared/data/lm --out est.csv --variant full --variant pose-reg
    Estimate {
        /// Training run folder (run.json + best.ckpt); not needed for `--variant icp`.
        #[arg(long)]
        model: Option<PathBuf>,
        /// Root folder of the BOP dataset.
        #[arg(long)]
        data: PathBuf,
        /// Split to estimate.
        #[arg(long, default_value = "test")]
        split: String,
        /// Output CSV (with several variants: its stem + _<variant>).
        #[arg(long)]
        out: PathBuf,
        /// Variant(s) to run (repeatable).
        #[arg(long = "variant")]
        variants: Vec<bico_estimator::infer::Variant>,
        /// FPS points per set Z of the point-pair branches.
        #[arg(long, default_value_t = 100)]
        z: usize,
        /// Seed of sampling and FPS.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Estimate, then score like `bico score`: per object, pooled, per visible-fraction bin, and
    /// the number of failed instances (no valid depth, solver failure, unknown object).
    ///
    /// Example: bico evaluate --data ../shared/data/lm --variant icp
    Evaluate {
        /// Training run folder; not needed for `--variant icp`.
        #[arg(long)]
        model: Option<PathBuf>,
        /// Root folder of the BOP dataset.
        #[arg(long)]
        data: PathBuf,
        /// Split to evaluate.
        #[arg(long, default_value = "test")]
        split: String,
        /// Variant(s) to run (repeatable).
        #[arg(long = "variant")]
        variants: Vec<bico_estimator::infer::Variant>,
        /// FPS points per set Z.
        #[arg(long, default_value_t = 100)]
        z: usize,
        /// Seed of sampling and FPS.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also write every score as JSON here (one object per variant).
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Speed benchmarks of the hot paths.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(Debug, Subcommand)]
pub enum BenchWhat {
    /// The generator's frame path: 640x480 RGB + depth + masks of a 10-object scene of real models
    /// (LM-O / YCB-V from BICO_REAL_DATA or --models; built-in objects otherwise), render-only and
    /// written-to-disk frames/s for each backend (wgpu, raster and cpu).
    ///
    /// Example: BICO_REAL_DATA=../shared/data bico bench render --frames 50
    Render {
        /// Folder with obj_*.ply models in mm (default: $BICO_REAL_DATA/{lmo,ycbv}/models).
        #[arg(long)]
        models: Option<PathBuf>,
        /// Frames per mode and backend.
        #[arg(long, default_value_t = 30)]
        frames: usize,
        /// Threads for the to-disk mode.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Backends: wgpu, raster, cpu (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "wgpu,raster,cpu")]
        backends: Vec<String>,
    },
    /// The point-pair solver: Z = 100, N = M = 1000, both branches, filtering and ensemble.
    ///
    /// The last line printed is the median milliseconds of both branches together.
    ///
    /// Example: bico bench solver --reps 50
    Solver {
        /// Repetitions (the median is reported).
        #[arg(long, default_value_t = 30)]
        reps: usize,
        /// Seed of the synthetic workload.
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
    /// BiCo-Net inference on the flex CPU backend, one synthetic instance with a freshly
    /// initialised network: forward, both point-pair branches (Z = 100) and the `full` ensemble,
    /// in ms per instance, and the peak resident memory (VmHWM).
    ///
    /// Example: bico bench infer --config paper --reps 5
    Infer {
        /// Network size: small or paper.
        #[arg(long, default_value = "small", value_parser = ["small", "paper"])]
        config: String,
        /// Repetitions (medians are reported).
        #[arg(long, default_value_t = 10)]
        reps: usize,
        /// Seed of the weights and the synthetic instance.
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
    /// BiCo-Net training on the flex CPU backend: Adam steps on one synthetic batch, in ms per
    /// step and training instances per second, and the peak resident memory (VmHWM).
    ///
    /// Example: bico bench train --config small --batch 8 --steps 5
    Train {
        /// Network size: small or paper.
        #[arg(long, default_value = "small", value_parser = ["small", "paper"])]
        config: String,
        /// Instances per step.
        #[arg(long, default_value_t = 8)]
        batch: usize,
        /// Steps measured after one warm-up step (the median is reported).
        #[arg(long, default_value_t = 5)]
        steps: usize,
        /// Seed of the weights and the synthetic batch.
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
    /// Scoring: match and score N synthetic estimates (10 objects of 2620 metric points, one
    /// estimate per GT instance, a few centimetres off), as `bico score` does after reading files.
    ///
    /// Example: bico bench score --estimates 100000
    Score {
        /// Number of GT instances, each with one estimate.
        #[arg(long, default_value_t = 100_000)]
        estimates: usize,
        /// Seed of the synthetic workload.
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
    /// The study's score stage on a finished study folder: scoring every variant on every bin,
    /// the bootstrap intervals, the pooled cells, the paired tests, the breakdown points and
    /// the overlays (drawn into a temporary folder), as `bico study` runs it; prints the
    /// seconds. The folder is only read.
    ///
    /// Example: bico bench study-score --study study-quick-out
    StudyScore {
        /// A study output folder (`bico study --out`) whose evaluate stages are complete.
        #[arg(long)]
        study: PathBuf,
        /// Folder of the real BOP datasets for the `[real]` section (default: $BICO_REAL_DATA;
        /// without either that section is left out).
        #[arg(long)]
        real_data: Option<PathBuf>,
    },
    /// The study's own training loop (instance sampling from disk, symmetric objects, the
    /// validation points, checkpoints) on a freshly generated training set of a study recipe:
    /// instances/s of the whole loop and of the optimiser steps alone, and peak RSS.
    ///
    /// Example: bico bench train-loop --recipe scenes/study-quick.toml --frames 80 --epochs 1
    TrainLoop {
        /// Study recipe whose training data, objects, image size and `[train]` section are used.
        #[arg(long, default_value = "scenes/study-quick.toml")]
        recipe: PathBuf,
        /// Training frames to generate.
        #[arg(long, default_value_t = 80)]
        frames: usize,
        /// Epochs to train.
        #[arg(long, default_value_t = 1)]
        epochs: usize,
    },
    /// The overfitting check at full size: the small network on a few generated frames of one
    /// built-in object (validated on themselves) until the mean ADD-S falls under the goal;
    /// prints the epoch and wall time at which it did.
    ///
    /// Example: bico bench overfit --frames 8 --object mug
    Overfit {
        /// Built-in object.
        #[arg(long, default_value = "mug")]
        object: String,
        /// Generated frames, one instance each.
        #[arg(long, default_value_t = 8)]
        frames: u32,
        /// Epochs of the run; the learning-rate schedule spans them all.
        #[arg(long, default_value_t = 200)]
        epochs: usize,
        /// Instances per optimiser step.
        #[arg(long, default_value_t = 1)]
        batch: usize,
        /// Base learning rate.
        #[arg(long, default_value_t = 1e-3)]
        lr: f64,
        /// Goal on the mean ADD-S, metres.
        #[arg(long, default_value_t = 0.01)]
        goal_m: f64,
        /// Work folder to keep (default: a temporary folder, deleted at the end).
        #[arg(long)]
        work: Option<PathBuf>,
        /// Seed of the frames and of training.
        #[arg(long, default_value_t = 3)]
        seed: u64,
    },
}

/// Flags of `bico train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Root folder of the BOP dataset.
    #[arg(long)]
    pub data: PathBuf,
    /// Network size: small (CPU-sized widths), paper (the reference layer sizes), or the path
    /// of a JSON file with every field of a network configuration (as in a run's `run.json`
    /// `net`; its `n_classes` is replaced by the run's object count).
    #[arg(long, default_value = "small")]
    pub config: String,
    /// Run folder (created; an existing run is resumed from last.ckpt).
    #[arg(long)]
    pub out: PathBuf,
    /// Total epochs (the schedule's warm-up, plateau and decay are laid over all of them).
    #[arg(long, default_value_t = 50)]
    pub epochs: usize,
    /// Instances per micro-batch.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Micro-batches whose gradients are summed before each Adam step.
    #[arg(long, default_value_t = 1)]
    pub accum: usize,
    /// Seed of everything random.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training split.
    #[arg(long, default_value = "train_pbr")]
    pub split: String,
    /// Validation split (not a test split).
    #[arg(long, conflicts_with = "val_fraction")]
    pub val_split: Option<String>,
    /// Fraction of the training split's scenes held out for validation (default 0.1).
    #[arg(long)]
    pub val_fraction: Option<f64>,
    /// Object ids to train on (comma-separated; default: every object with instances).
    #[arg(long, value_delimiter = ',')]
    pub objects: Option<Vec<u32>>,
    /// Crop: a fixed square side in pixels (multiple of 8, e.g. 64 or 96) or "paper"
    /// (boxes rounded up to multiples of 40 px at native size, one instance per micro-batch).
    #[arg(long, default_value = "96")]
    pub crop: String,
    /// At most this many validation instances per epoch (0 = all).
    #[arg(long, default_value_t = 64)]
    pub max_val: usize,
    /// Turn off training augmentation.
    #[arg(long)]
    pub no_augment: bool,
    /// Learning rate after the warm-up (the reference trains at 1e-4).
    #[arg(long, default_value_t = bico_estimator::train::bop::DEFAULT_LR)]
    pub lr: f64,
    /// Linear warm-up, optimiser steps.
    #[arg(long, default_value_t = bico_estimator::train::bop::DEFAULT_WARMUP_STEPS)]
    pub warmup_steps: usize,
    /// Schedule after the warm-up: short (constant, then a cosine decay over the last 40 % of
    /// the steps), paper (x0.3, x0.1, x0.03, x0.01 at the reference's epochs 10, 20, 30, 40),
    /// scaled (the reference's five parts squeezed into --epochs).
    #[arg(long, default_value = "short", value_parser = ["short", "paper", "scaled"])]
    pub schedule: String,
    /// Symmetric objects: nearest (each branch against the GT-equivalent pose nearest its
    /// prediction, from models_info symmetries) or mean (the paper's mean-predicted-pose rule).
    #[arg(long, default_value = "nearest", value_parser = ["nearest", "mean"])]
    pub sym_rule: String,
    /// Validate every this many optimiser steps as well as at each epoch's end (0: epoch ends).
    #[arg(long, default_value_t = 0)]
    pub val_every: usize,
    /// Validate PoseReg only (skip the point-pair branches and the ensemble).
    #[arg(long)]
    pub no_val_full: bool,
}
