//! The command line as clap sees it: flags only, no logic.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// bico: robust 6D object pose estimation from RGB-D images.
///
/// Reads and writes BOP datasets, scores pose estimates with the published metrics, and
/// benchmarks the pose solver. Units are metres inside; BOP files keep their millimetres.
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
    /// Example: bico validate ../shared/data/lmo
    Validate {
        /// Root folder of the dataset.
        dir: PathBuf,
    },
    /// Score a BOP19 results CSV against the ground truth.
    ///
    /// Per object and overall: ADD, ADD-S and ADD(-S) AUC (YCB-Video toolbox integration to 0.1 m),
    /// ADD-S < 2 cm, ADD(-S) < 0.1 d, mean rotation and translation errors, with instance counts.
    /// A ground-truth instance with no estimate counts as a failure.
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
        /// Object ids scored with ADD-S inside ADD(-S). Default: from dataset_info.json where present
        /// (PoseCNN list for YCB-V), otherwise the objects with symmetries in models_info.json.
        #[arg(long, value_delimiter = ',')]
        symmetric: Option<Vec<u32>>,
        /// Also write every number as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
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
}
