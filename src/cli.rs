//! The command line as clap sees it: flags only, no logic.
//!
//! One vocabulary across subcommands: a BOP dataset folder is `--data DIR`; `--out` is always
//! a folder, and a flag that writes one file is named for it (`--csv`, `--json`); every closed
//! set of values is a [`clap::ValueEnum`] parsed here once and mapped to the library's own type
//! in one `From`. Older spellings stay accepted as hidden aliases.

use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand, ValueEnum};

/// The exit statuses, shown under `bico --help` (and in the README's CLI section).
const EXIT_STATUS: &str = "\
Exit status:
  0    success; also --help, --version, and a reader that closed the output pipe early
       (`bico inspect --data DIR | head -1`)
  1    `bico validate` found at least one error in the dataset (warnings alone give 0)
  2    any other failure: a flag or value refused by the parser (with the usage), or a
       command that failed (one `error: ...` message on stderr, with its causes)
  101  a panic, i.e. a bug in bico (Rust's status for one)";

/// bico: robust 6D object pose estimation from RGB-D images.
///
/// Generates synthetic BOP datasets (rendered scenes, depth-sensor noise, exact masks and poses),
/// trains and runs BiCo-Net and classical baselines, scores estimates with the published metrics,
/// runs robustness studies against occlusion, noise and mask quality, and benchmarks each stage.
/// Units are metres inside; BOP files keep their millimetres.
///
/// A BOP dataset folder is always `--data DIR`; `--out` is always a folder.
#[derive(Debug, Parser)]
#[command(
    name = "bico",
    version,
    about,
    long_about = None,
    propagate_version = true,
    after_help = EXIT_STATUS
)]
pub struct Cli {
    /// More log output (-v info, -vv debug). BICO_LOG=<filter> overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,

    #[command(subcommand)]
    pub command: Command,
}

/// The renderer of `bico generate` and `bico bench render`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// wgpu on a hardware adapter, else the CPU rasterizer (faster than wgpu on a software
    /// adapter such as llvmpipe).
    Auto,
    /// wgpu (an error when no adapter exists); `gpu` means the same.
    #[value(alias = "gpu")]
    Wgpu,
    /// The CPU ray-casting reference.
    Cpu,
    /// The CPU rasterizer: the fastest choice on a machine without a GPU.
    Raster,
}

impl From<BackendArg> for bico_generator::render::Backend {
    fn from(b: BackendArg) -> Self {
        use bico_generator::render::Backend;
        match b {
            BackendArg::Auto => Backend::Auto,
            BackendArg::Wgpu => Backend::Wgpu,
            BackendArg::Cpu => Backend::Cpu,
            BackendArg::Raster => Backend::Raster,
        }
    }
}

/// A named network size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum NetSizeArg {
    /// CPU-sized widths, N = M = 500.
    Small,
    /// The reference layer sizes, N = M = 1000.
    Paper,
}

impl NetSizeArg {
    /// Its name on the command line (`small`, `paper`), as the benchmarks print it.
    pub fn name(self) -> &'static str {
        match self {
            NetSizeArg::Small => "small",
            NetSizeArg::Paper => "paper",
        }
    }
}

impl From<NetSizeArg> for bico_estimator::train::NetSize {
    fn from(n: NetSizeArg) -> Self {
        use bico_estimator::train::NetSize;
        match n {
            NetSizeArg::Small => NetSize::Small,
            NetSizeArg::Paper => NetSize::Paper,
        }
    }
}

/// `bico train --config`: a named size or a network configuration JSON file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NetSpec {
    /// `small` or `paper`.
    Named(NetSizeArg),
    /// Any other value: the path of a JSON network configuration (read by the handler).
    File(PathBuf),
}

fn parse_net_spec(s: &str) -> Result<NetSpec, std::convert::Infallible> {
    Ok(match NetSizeArg::from_str(s, false) {
        Ok(n) => NetSpec::Named(n),
        Err(_) => NetSpec::File(PathBuf::from(s)),
    })
}

/// `bico train --crop`: a fixed square side or the reference's native-size boxes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CropArg {
    /// `paper`: boxes rounded up to multiples of 40 px at native size.
    Paper,
    /// A fixed square side in pixels (a positive multiple of 8).
    Side(u32),
}

fn parse_crop(s: &str) -> Result<CropArg, String> {
    if s == "paper" {
        return Ok(CropArg::Paper);
    }
    let side: u32 = s
        .parse()
        .map_err(|_| "expected a pixel size or `paper`".to_string())?;
    if side == 0 || !side.is_multiple_of(8) {
        return Err(format!("{side}: must be a positive multiple of 8"));
    }
    Ok(CropArg::Side(side))
}

/// The learning-rate schedule after the warm-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ScheduleArg {
    /// A cosine decay over the whole run, to 1 % of the rate at the last step.
    Cosine,
    /// Constant, then a cosine decay over the last 40 % of the steps.
    Short,
    /// x0.3, x0.1, x0.03, x0.01 at the reference's epochs 10, 20, 30, 40.
    Paper,
    /// The reference's five parts squeezed into --epochs.
    Scaled,
}

impl From<ScheduleArg> for bico_estimator::train::schedule::ScheduleKind {
    fn from(s: ScheduleArg) -> Self {
        use bico_estimator::train::schedule::ScheduleKind;
        match s {
            ScheduleArg::Cosine => ScheduleKind::Cosine,
            ScheduleArg::Short => ScheduleKind::Short,
            ScheduleArg::Paper => ScheduleKind::Paper,
            ScheduleArg::Scaled => ScheduleKind::Scaled,
        }
    }
}

/// How symmetric objects are supervised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SymRuleArg {
    /// Each branch against the GT-equivalent pose nearest its prediction (models_info
    /// symmetries).
    Nearest,
    /// The paper's mean-predicted-pose rule.
    Mean,
}

impl From<SymRuleArg> for bico_estimator::train::symmetry::SymRule {
    fn from(s: SymRuleArg) -> Self {
        use bico_estimator::train::symmetry::SymRule;
        match s {
            SymRuleArg::Nearest => SymRule::Nearest,
            SymRuleArg::Mean => SymRule::Mean,
        }
    }
}

/// The scoring protocol of `bico score`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Protocol {
    /// The YCB-Video toolbox's ADD(-S) figures.
    Ycbv,
    /// The BOP Challenge 2019 average recalls.
    #[value(name = "bop19")]
    Bop19,
}

/// A BOP dataset folder given as `--data DIR`, or (the older spelling, hidden) as the
/// positional argument.
#[derive(Debug, Clone, Args)]
pub struct DataDir {
    /// Root folder of the BOP dataset (the one holding models/ and the split folders).
    #[arg(
        long = "data",
        alias = "dataset",
        value_name = "DIR",
        required_unless_present = "data_positional",
        conflicts_with = "data_positional"
    )]
    data: Option<PathBuf>,
    /// The dataset folder as a positional argument (older spelling of --data).
    #[arg(value_name = "DIR", hide = true)]
    data_positional: Option<PathBuf>,
}

impl DataDir {
    /// The folder, whichever spelling gave it (clap requires exactly one).
    pub fn path(&self) -> &Path {
        self.data
            .as_deref()
            .or(self.data_positional.as_deref())
            .unwrap_or(Path::new("."))
    }
}

/// The flags of every command that runs the estimator over a split of a dataset
/// (`bico estimate`, `bico evaluate`).
#[derive(Debug, Clone, Args)]
pub struct EstimatorArgs {
    /// Training run folder (run.json + best.ckpt); not needed for `--variant icp`.
    #[arg(long, value_name = "RUN")]
    pub model: Option<PathBuf>,
    /// Root folder of the BOP dataset.
    #[arg(long = "data", alias = "dataset", value_name = "DIR")]
    pub data: PathBuf,
    /// Split to run on.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Variant(s) to run (repeatable; default: full).
    #[arg(long = "variant", value_name = "VARIANT")]
    pub variants: Vec<bico_estimator::infer::Variant>,
    /// FPS points per set Z of the point-pair branches.
    #[arg(long, default_value_t = 100)]
    pub z: usize,
    /// Seed of sampling and FPS.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// The modes of `bico study`, shown under `bico study --help`.
const STUDY_MODES: &str = "\
Modes (one per call: --recipe, --report-only and --compare exclude one another; --real-data
is read by run and export only):
  run          --recipe FILE --out DIR [--real-data DIR]
               generate, train, evaluate, score, report into DIR (finished stages skipped)
  export       --recipe FILE --out DIR --export-bop DIR [--real-data DIR]
               run only the generate stages into --out, write the test splits as BOP datasets
  report-only  --report-only DIR
               rewrite DIR/report/ from DIR/results.json
  compare      --compare A B [--out DIR]
               two studies side by side; with --out also DIR/compare.md and DIR/compare.json";

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Summarise a BOP dataset: splits, scenes, frames, objects, instances, visible fractions.
    ///
    /// Example: bico inspect --data ../shared/data/ycbv
    Inspect(InspectArgs),
    /// Check a dataset against the BOP format; lists every problem with file and field.
    ///
    /// Exit status 0 when there is no error (warnings allowed), 1 when there is any.
    ///
    /// Every RGB, depth and mask image is decoded and every model loaded, so a truncated file
    /// is caught here and not in a later evaluate or score; intrinsics (camera.json and every
    /// cam_K) must be finite, with positive focal lengths and the principal point inside the
    /// image.
    ///
    /// Example: bico validate --data ../shared/data/lmo
    Validate(ValidateArgs),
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
    /// Example: bico score --data ../shared/data/ycbv --results est_ycbv-test.csv --json scores.json
    Score(ScoreArgs),
    /// The robustness study: generate, train, evaluate every variant on the occlusion and noise
    /// sweeps, then write DIR/results.json and the report DIR/report/ (tables with bootstrap
    /// intervals, plots, overlay pictures). Finished stages are skipped on a rerun.
    ///
    /// Four modes, chosen by flags (listed at the end): run (--recipe, --out), export
    /// (--export-bop), report-only (--report-only) and compare (--compare).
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
    #[command(after_help = STUDY_MODES)]
    Study(StudyArgs),
    /// Generate a synthetic BOP dataset from a recipe (scenes/*.toml).
    ///
    /// Deterministic: the same recipe and seed give the same bytes for any --jobs and --shard.
    /// Resumable: rerun the same command after an interruption and it finishes the missing
    /// frames. Prints which renderer backend ran.
    ///
    /// Example: bico generate --recipe scenes/tabletop.toml --out out/tabletop --frames 50 --preview
    Generate(GenerateArgs),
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
    /// ransac-m, icp (no --model needed), each with an optional :parity (the paper's unprojected
    /// matrix mean), :proper (that mean projected onto SO(3)), :quaternion or :robust (geometric
    /// median, the default) averaging. Several variants write one CSV each,
    /// results_<variant>.csv.
    ///
    /// Example: bico estimate --model runs/lm --data ../shared/data/lm --csv est.csv --variant full --variant pose-reg
    Estimate(EstimateArgs),
    /// Estimate, then score like `bico score`: per object, pooled, per visible-fraction bin, and
    /// the number of failed instances (no valid depth, solver failure, unknown object).
    ///
    /// Example: bico evaluate --data ../shared/data/lm --variant icp
    Evaluate(EvaluateArgs),
    /// Speed benchmarks of the hot paths.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

/// Flags of `bico inspect`.
#[derive(Debug, Args)]
pub struct InspectArgs {
    #[command(flatten)]
    pub data: DataDir,
    /// Print the summary as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Flags of `bico validate`.
#[derive(Debug, Args)]
pub struct ValidateArgs {
    #[command(flatten)]
    pub data: DataDir,
    /// Read image headers only and do not load the models (faster; misses truncated files).
    #[arg(long)]
    pub quick: bool,
}

/// Flags of `bico score`.
#[derive(Debug, Args)]
pub struct ScoreArgs {
    /// Root folder of the dataset with the ground truth.
    #[arg(long = "data", alias = "dataset", value_name = "DIR")]
    pub data: PathBuf,
    /// BOP19 results CSV (scene_id,im_id,obj_id,score,R,t,time).
    #[arg(long, value_name = "FILE")]
    pub results: PathBuf,
    /// Split to score against.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// ycbv (YCB-Video toolbox ADD(-S) figures) or bop19 (BOP Challenge average recalls).
    #[arg(long, value_enum, default_value = "ycbv")]
    pub protocol: Protocol,
    /// bop19 only: minimum visib_fract of a GT instance to be a target.
    #[arg(long, default_value_t = 0.1)]
    pub visib_gt_min: f64,
    /// ycbv only: object ids scored with ADD-S inside ADD(-S). Default: from
    /// dataset_info.json where present (PoseCNN list for YCB-V), otherwise the objects with
    /// symmetries in models_info.json.
    #[arg(long, value_delimiter = ',')]
    pub symmetric: Option<Vec<u32>>,
    /// Also write every number as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// ycbv only: score the other estimates when some have no ground truth (they are still
    /// named on stderr and listed under `unscored` in --json) instead of refusing the file.
    #[arg(long)]
    pub ignore_unscorable: bool,
    /// bop19 only, for the toolkit comparison script: write every VSD depth render into DIR.
    #[arg(long, value_name = "DIR", hide = true)]
    pub dump_renders: Option<PathBuf>,
}

/// Flags of `bico study`: one mode per call (see [`STUDY_MODES`]). The modes stay flags (an
/// [`clap::ArgGroup`] `mode` of --report-only, --compare and --export-bop, at most one) rather
/// than subcommands, so that every committed script and results README keeps running unchanged.
#[derive(Debug, Args)]
#[command(group(
    clap::ArgGroup::new("mode")
        .args(["report_only", "compare", "export_bop"])
        .multiple(false)
))]
pub struct StudyArgs {
    /// run, export: the study recipe (TOML).
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present_any = ["report_only", "compare"],
        conflicts_with_all = ["report_only", "compare"]
    )]
    pub recipe: Option<PathBuf>,
    /// run, export: the study folder. compare: where compare.md and compare.json go (default:
    /// print only).
    #[arg(
        long,
        value_name = "DIR",
        required_unless_present_any = ["report_only", "compare"]
    )]
    pub out: Option<PathBuf>,
    /// report-only: rewrite DIR/report/ from DIR/results.json.
    #[arg(long, value_name = "DIR")]
    pub report_only: Option<PathBuf>,
    /// compare: put two studies side by side (each a study folder or its results.json).
    #[arg(long, num_args = 2, value_names = ["A", "B"])]
    pub compare: Option<Vec<PathBuf>>,
    /// export: write the study's test splits as BOP datasets into DIR (one folder per split,
    /// with a README of the layout and a results-CSV template) and stop: only the generate
    /// stages run (or are reused from --out).
    #[arg(long, value_name = "DIR", requires = "recipe")]
    pub export_bop: Option<PathBuf>,
    /// run, export: folder of real BOP datasets for the recipe's [real] sim-to-real section
    /// (default: $BICO_REAL_DATA; without either, that section is skipped with a message).
    #[arg(long, value_name = "DIR")]
    pub real_data: Option<PathBuf>,
}

/// Flags of `bico generate`.
#[derive(Debug, Clone, Args)]
pub struct GenerateArgs {
    /// The recipe (TOML).
    #[arg(long, value_name = "FILE")]
    pub recipe: PathBuf,
    /// Output dataset folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Override the recipe's frame count.
    #[arg(long)]
    pub frames: Option<u32>,
    /// Override the recipe's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Render only shard I of N (0-based): a contiguous range of scene ids. Merge shards by
    /// copying their folders into one.
    #[arg(long, value_name = "I/N", default_value = "0/1")]
    pub shard: bico_generator::job::Shard,
    /// Renderer: wgpu, cpu (the ray-casting reference), raster (the CPU rasterizer: the
    /// fastest choice on a machine without a GPU), or auto (wgpu when an adapter exists,
    /// else cpu).
    #[arg(long, value_enum, ignore_case = true, default_value = "auto")]
    pub backend: BackendArg,
    /// Threads: one renders, the others add noise, encode and write.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Also write a contact sheet of the first frames to OUT/preview.png.
    #[arg(long)]
    pub preview: bool,
}

/// Flags of `bico estimate`.
#[derive(Debug, Args)]
pub struct EstimateArgs {
    #[command(flatten)]
    pub run: EstimatorArgs,
    /// Output BOP19 results CSV (with several variants: its stem + _<variant> each).
    #[arg(long, alias = "out", value_name = "FILE")]
    pub csv: PathBuf,
}

/// Flags of `bico evaluate`.
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    #[command(flatten)]
    pub run: EstimatorArgs,
    /// Also write every score as JSON to this file (one object per variant).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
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
        #[arg(long, value_name = "DIR")]
        models: Option<PathBuf>,
        /// Frames per mode and backend.
        #[arg(long, default_value_t = 30)]
        frames: usize,
        /// Threads for the to-disk mode.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Backends: wgpu, raster, cpu, auto (comma-separated).
        #[arg(
            long,
            value_enum,
            ignore_case = true,
            value_delimiter = ',',
            default_value = "wgpu,raster,cpu"
        )]
        backends: Vec<BackendArg>,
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
        /// Network size.
        #[arg(long, value_enum, default_value = "small")]
        config: NetSizeArg,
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
        /// Network size.
        #[arg(long, value_enum, default_value = "small")]
        config: NetSizeArg,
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
        /// Round every estimated rotation entry to this many decimals first, as a results CSV
        /// written with `%.{D}f` carries it: the rotations are then orthonormal only to about
        /// 10^-D, and ADD-S takes its camera-frame candidate path (docs/scoring.md).
        #[arg(long, value_name = "D", value_parser = clap::value_parser!(u32).range(1..=15))]
        rotation_digits: Option<u32>,
    },
    /// The BOP19 protocol (`bico score --protocol bop19`: VSD renders, MSSD, MSPD, matching,
    /// average recalls) on N estimates: a 640x480 test split of 6-object scenes of the LM-O
    /// models (from --models or $BICO_REAL_DATA/lmo/models; the built-in LineMOD-like objects
    /// otherwise) is generated first (raster backend, Kinect v1 depth noise, timed apart), then
    /// one estimate per GT instance, perturbed by up to 30 degrees and 3 cm (a tenth of them far
    /// off), is scored. Prints the generation and scoring seconds.
    ///
    /// Example: BICO_REAL_DATA=../shared/data bico bench score-bop19 --estimates 10000
    ScoreBop19 {
        /// Number of estimates (one per GT instance; 6 instances a frame).
        #[arg(long, default_value_t = 10_000)]
        estimates: usize,
        /// Folder with obj_*.ply models in mm (default: $BICO_REAL_DATA/lmo/models).
        #[arg(long, value_name = "DIR")]
        models: Option<PathBuf>,
        /// Seed of the scenes and the perturbations.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Keep the generated dataset and results CSV here instead of a temporary folder (an
        /// existing complete dataset there is reused, not regenerated).
        #[arg(long, value_name = "DIR")]
        work: Option<PathBuf>,
    },
    /// The study's score stage on a finished study folder: scoring every variant on every bin,
    /// the bootstrap intervals, the pooled cells, the paired tests, the breakdown points and
    /// the overlays (drawn into a temporary folder), as `bico study` runs it; prints the
    /// seconds. The folder is only read.
    ///
    /// Example: bico bench study-score --study study-quick-out
    StudyScore {
        /// A study output folder (`bico study --out`) whose evaluate stages are complete.
        #[arg(long, value_name = "DIR")]
        study: PathBuf,
        /// Folder of the real BOP datasets for the `[real]` section (default: $BICO_REAL_DATA;
        /// without either that section is left out).
        #[arg(long, value_name = "DIR")]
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
        #[arg(long, value_name = "DIR")]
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
    #[arg(long = "data", alias = "dataset", value_name = "DIR")]
    pub data: PathBuf,
    /// Network size: small (CPU-sized widths), paper (the reference layer sizes), or the path
    /// of a JSON file with every field of a network configuration (as in a run's `run.json`
    /// `net`; its `n_classes` is replaced by the run's object count).
    #[arg(long, value_name = "small|paper|FILE", default_value = "small", value_parser = parse_net_spec)]
    pub config: NetSpec,
    /// Run folder (created; an existing run is resumed from last.ckpt).
    #[arg(long, value_name = "DIR")]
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
    #[arg(long, value_name = "PX|paper", default_value = "96", value_parser = parse_crop)]
    pub crop: CropArg,
    /// At most this many validation instances per epoch (0 = all).
    #[arg(long, default_value_t = 64)]
    pub max_val: usize,
    /// Parts each batch is split into, whose forward and backward passes run on parallel
    /// threads (another count changes results in float rounding only).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub threads: u64,
    /// Turn off training augmentation.
    #[arg(long)]
    pub no_augment: bool,
    /// Learning rate after the warm-up (the reference trains at 1e-4).
    #[arg(long, default_value_t = bico_estimator::train::bop::DEFAULT_LR)]
    pub lr: f64,
    /// Linear warm-up, optimiser steps.
    #[arg(long, default_value_t = bico_estimator::train::bop::DEFAULT_WARMUP_STEPS)]
    pub warmup_steps: usize,
    /// Schedule: cosine (a cosine decay over the whole run to 1 % of the rate), short
    /// (constant, then a cosine decay over the last 40 % of the steps), paper (x0.3, x0.1,
    /// x0.03, x0.01 at the reference's epochs 10, 20, 30, 40), scaled (the reference's five
    /// parts squeezed into --epochs). The warm-up multiplies the first steps of each.
    #[arg(long, value_enum, default_value = "cosine")]
    pub schedule: ScheduleArg,
    /// Symmetric objects: nearest (each branch against the GT-equivalent pose nearest its
    /// prediction, from models_info symmetries) or mean (the paper's mean-predicted-pose rule).
    #[arg(long, value_enum, default_value = "nearest")]
    pub sym_rule: SymRuleArg,
    /// Validate every this many optimiser steps as well as at each epoch's end (0: epoch ends).
    #[arg(long, default_value_t = 0)]
    pub val_every: usize,
    /// Validate PoseReg only (skip the point-pair branches and the ensemble).
    #[arg(long)]
    pub no_val_full: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Command, clap::Error> {
        let mut v = vec!["bico"];
        v.extend_from_slice(args);
        Cli::try_parse_from(v).map(|c| c.command)
    }

    /// The Debug text of the command of `args`; the hidden positional of inspect and validate
    /// is folded into `--data` first, so that both spellings compare equal.
    fn parsed(args: &[&str]) -> String {
        let c = parse(args).unwrap_or_else(|e| panic!("{args:?}: {e}"));
        match c {
            Command::Inspect(a) => format!("inspect {:?} json {}", a.data.path(), a.json),
            Command::Validate(a) => format!("validate {:?} quick {}", a.data.path(), a.quick),
            other => format!("{other:?}"),
        }
    }

    #[test]
    fn old_spellings_parse_to_the_same_command() {
        let same = [
            (
                &["inspect", "ds", "--json"][..],
                &["inspect", "--data", "ds", "--json"][..],
            ),
            (
                &["validate", "--quick", "ds"],
                &["validate", "--quick", "--data", "ds"],
            ),
            (
                &["validate", "--dataset", "ds"],
                &["validate", "--data", "ds"],
            ),
            (
                &["score", "--dataset", "ds", "--results", "r.csv"],
                &["score", "--data", "ds", "--results", "r.csv"],
            ),
            (
                &[
                    "estimate",
                    "--data",
                    "ds",
                    "--out",
                    "e.csv",
                    "--variant",
                    "icp",
                ],
                &[
                    "estimate",
                    "--data",
                    "ds",
                    "--csv",
                    "e.csv",
                    "--variant",
                    "icp",
                ],
            ),
            (
                &["evaluate", "--dataset", "ds", "--variant", "icp"],
                &["evaluate", "--data", "ds", "--variant", "icp"],
            ),
            (
                &["train", "--dataset", "ds", "--out", "run"],
                &["train", "--data", "ds", "--out", "run"],
            ),
            (
                &[
                    "generate",
                    "--recipe",
                    "r.toml",
                    "--out",
                    "o",
                    "--backend",
                    "gpu",
                ],
                &[
                    "generate",
                    "--recipe",
                    "r.toml",
                    "--out",
                    "o",
                    "--backend",
                    "wgpu",
                ],
            ),
            (
                &[
                    "generate",
                    "--recipe",
                    "r.toml",
                    "--out",
                    "o",
                    "--backend",
                    "RASTER",
                ],
                &[
                    "generate",
                    "--recipe",
                    "r.toml",
                    "--out",
                    "o",
                    "--backend",
                    "raster",
                ],
            ),
        ];
        for (old, new) in same {
            assert_eq!(parsed(old), parsed(new), "{old:?} vs {new:?}");
        }
    }

    #[test]
    fn defaults_are_the_old_ones() {
        let Command::Score(s) = parse(&["score", "--data", "d", "--results", "r"]).unwrap() else {
            panic!("not score")
        };
        assert_eq!(s.protocol, Protocol::Ycbv);
        let Command::Generate(g) = parse(&["generate", "--recipe", "r", "--out", "o"]).unwrap()
        else {
            panic!("not generate")
        };
        assert_eq!(g.backend, BackendArg::Auto);
        assert_eq!(g.shard, bico_generator::job::Shard::default());
        let Command::Bench {
            what: BenchWhat::Render { backends, .. },
        } = parse(&["bench", "render"]).unwrap()
        else {
            panic!("not bench render")
        };
        assert_eq!(
            backends,
            [BackendArg::Wgpu, BackendArg::Raster, BackendArg::Cpu]
        );
        for (args, want) in [
            (&["bench", "score"][..], None),
            (&["bench", "score", "--rotation-digits", "8"][..], Some(8)),
        ] {
            let Command::Bench {
                what: BenchWhat::Score {
                    rotation_digits, ..
                },
            } = parse(args).unwrap()
            else {
                panic!("not bench score")
            };
            assert_eq!(rotation_digits, want, "{args:?}");
        }
        assert!(parse(&["bench", "score", "--rotation-digits", "0"]).is_err());
        let Command::Train(t) = parse(&["train", "--data", "d", "--out", "o"]).unwrap() else {
            panic!("not train")
        };
        assert_eq!(t.config, NetSpec::Named(NetSizeArg::Small));
        assert_eq!(t.crop, CropArg::Side(96));
        assert_eq!(t.schedule, ScheduleArg::Cosine);
        assert_eq!(t.sym_rule, SymRuleArg::Nearest);
        let Command::Train(t) = parse(&[
            "train", "--data", "d", "--out", "o", "--config", "net.json", "--crop", "paper",
        ])
        .unwrap() else {
            panic!("not train")
        };
        assert_eq!(t.config, NetSpec::File("net.json".into()));
        assert_eq!(t.crop, CropArg::Paper);
    }

    #[test]
    fn a_value_outside_a_closed_set_is_refused_with_the_valid_ones() {
        let cases = [
            (
                &[
                    "score",
                    "--data",
                    "d",
                    "--results",
                    "r",
                    "--protocol",
                    "bop20",
                ][..],
                "[possible values: ycbv, bop19]",
            ),
            (
                &[
                    "generate",
                    "--recipe",
                    "r",
                    "--out",
                    "o",
                    "--backend",
                    "vulkan",
                ],
                "[possible values: auto, wgpu, cpu, raster]",
            ),
            (
                &["bench", "infer", "--config", "huge"],
                "[possible values: small, paper]",
            ),
            (
                &["train", "--data", "d", "--out", "o", "--schedule", "linear"],
                "[possible values: cosine, short, paper, scaled]",
            ),
            (
                &["train", "--data", "d", "--out", "o", "--sym-rule", "paper"],
                "[possible values: nearest, mean]",
            ),
        ];
        for (args, listed) in cases {
            let e = parse(args).expect_err("accepted");
            assert_eq!(e.kind(), clap::error::ErrorKind::InvalidValue, "{args:?}");
            let text = e.to_string();
            assert!(text.contains(listed), "{args:?}: {text}");
        }
    }

    #[test]
    fn study_modes_do_not_mix() {
        for bad in [
            &["study", "--report-only", "a", "--compare", "a", "b"][..],
            &["study", "--recipe", "r", "--out", "o", "--report-only", "a"],
            &["study", "--recipe", "r", "--compare", "a", "b"],
            &["study", "--report-only", "a", "--export-bop", "x"],
            &["study", "--export-bop", "x", "--out", "o"],
            &["study", "--out", "o"],
            &["study"],
        ] {
            assert!(parse(bad).is_err(), "{bad:?} accepted");
        }
        for good in [
            &["study", "--recipe", "r", "--out", "o"][..],
            &["study", "--recipe", "r", "--out", "o", "--export-bop", "x"],
            &["study", "--report-only", "a"],
            &["study", "--compare", "a", "b"],
            &["study", "--compare", "a", "b", "--out", "c"],
        ] {
            parse(good).unwrap_or_else(|e| panic!("{good:?}: {e}"));
        }
    }

    #[test]
    fn the_command_line_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }
}
