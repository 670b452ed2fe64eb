//! A training run folder `RUN/`: its manifest `run.json` and the best / last checkpoints.
//!
//! Layout: `run.json` ([`RunManifest`]), `best.ckpt` (the best-validation network,
//! `net::save_checkpoint`), `last.ckpt` (+ optimiser state) for resuming, `log.csv` and
//! `val.csv` (written by the trainer). This module only reads and (atomically) writes the
//! manifest and loads checkpoints; it never trains, and every error names the file.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::net::{load_checkpoint, BicoNet, BicoNetConfig, CheckpointError};
use crate::sample::SampleConfig;

/// The manifest file name inside a run folder.
pub const MANIFEST_FILE: &str = "run.json";
/// The best-validation checkpoint.
pub const BEST_CKPT: &str = "best.ckpt";
/// The most recent checkpoint (with optimiser state) for resuming.
pub const LAST_CKPT: &str = "last.ckpt";
/// Per-batch training log.
pub const LOG_CSV: &str = "log.csv";
/// Per-epoch validation log.
pub const VAL_CSV: &str = "val.csv";

/// What a run is: network sizes, sampling, the object list (class order) and progress.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunManifest {
    /// Network layer sizes (also stored in each checkpoint; checked on load).
    pub net: BicoNetConfig,
    /// How instances were sampled in training (evaluation uses it without augmentation).
    pub sample: SampleConfig,
    /// BOP obj_ids in class order: class i of the network is `objects[i]`.
    pub objects: Vec<u32>,
    /// The training dataset folder.
    pub dataset: PathBuf,
    /// Training split name.
    pub split_train: String,
    /// Validation split name.
    pub split_val: String,
    /// The run's seed.
    pub seed: u64,
    /// Epochs completed.
    pub epoch: usize,
    /// Epoch of `best.ckpt`, once one exists.
    #[serde(default)]
    pub best_epoch: Option<usize>,
    /// Validation ADD-S AUC (%) of `best.ckpt`.
    #[serde(default)]
    pub best_val_adds: Option<f64>,
}

impl RunManifest {
    /// The class index of `obj_id`, or `None` when the run does not know the object.
    pub fn class_of(&self, obj_id: u32) -> Option<usize> {
        self.objects.iter().position(|&o| o == obj_id)
    }
}

/// Errors of reading or writing a run folder; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Reading or writing failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// `run.json` is malformed.
    #[error("{}: malformed run manifest: {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's error (line and column).
        #[source]
        source: serde_json::Error,
    },
    /// A field is inconsistent.
    #[error("{}: field `{field}`: {problem}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// The field.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
    /// The checkpoint could not be loaded (names the file).
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

/// Reads and checks `dir/run.json` (objects non-empty and matching `net.n_classes`, net sizes
/// valid).
pub fn read_manifest(dir: &Path) -> Result<RunManifest, RunError> {
    let path = dir.join(MANIFEST_FILE);
    let bytes = std::fs::read(&path).map_err(|source| RunError::Io {
        path: path.clone(),
        source,
    })?;
    let m: RunManifest = serde_json::from_slice(&bytes).map_err(|source| RunError::Json {
        path: path.clone(),
        source,
    })?;
    if m.objects.is_empty() || m.objects.len() != m.net.n_classes {
        return Err(RunError::Field {
            path,
            field: "objects",
            problem: format!(
                "{} objects but net.n_classes = {}",
                m.objects.len(),
                m.net.n_classes
            ),
        });
    }
    m.net.validate().map_err(|problem| RunError::Field {
        path: path.clone(),
        field: "net",
        problem,
    })?;
    Ok(m)
}

/// Loads a run: the manifest and `best.ckpt` on `device` (its configuration must equal the
/// manifest's `net`).
pub fn load_run(dir: &Path, device: &Device) -> Result<(RunManifest, BicoNet), RunError> {
    let m = read_manifest(dir)?;
    let ck = load_checkpoint(&dir.join(BEST_CKPT), Some(&m.net), device)?;
    Ok((m, ck.model))
}

/// Writes `dir/run.json` atomically (pretty JSON), creating `dir` if needed.
pub fn save_manifest(dir: &Path, m: &RunManifest) -> Result<(), RunError> {
    let path = dir.join(MANIFEST_FILE);
    std::fs::create_dir_all(dir).map_err(|source| RunError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let text = serde_json::to_vec_pretty(m).map_err(|source| RunError::Json {
        path: path.clone(),
        source,
    })?;
    crate::dataset::io::write_atomic(&path, &text).map_err(|source| RunError::Io { path, source })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::{Augment, CropMode};

    fn manifest() -> RunManifest {
        RunManifest {
            net: BicoNetConfig::small(2),
            sample: SampleConfig {
                n_points: 500,
                m_points: 500,
                crop: CropMode::Fixed(80),
                augment: Some(Augment::default()),
                min_valid_points: 50,
                normals: crate::sample::SceneNormals::TowardsCamera,
            },
            objects: vec![5, 9],
            dataset: PathBuf::from("data/x"),
            split_train: "train".into(),
            split_val: "test".into(),
            seed: 3,
            epoch: 2,
            best_epoch: Some(1),
            best_val_adds: Some(42.5),
        }
    }

    #[test]
    fn manifest_round_trips_and_checks_objects() {
        let dir = tempfile::tempdir().unwrap();
        let m = manifest();
        save_manifest(dir.path(), &m).unwrap();
        let back = read_manifest(dir.path()).unwrap();
        assert_eq!(back, m);
        assert_eq!(back.class_of(9), Some(1));
        assert_eq!(back.class_of(1), None);
        let mut bad = m.clone();
        bad.objects = vec![5];
        save_manifest(dir.path(), &bad).unwrap();
        let e = read_manifest(dir.path()).unwrap_err();
        assert!(e.to_string().contains("run.json"), "{e}");
    }

    #[test]
    fn missing_run_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let e = load_run(dir.path(), &Device::flex()).unwrap_err();
        assert!(e.to_string().contains("run.json"), "{e}");
    }

    #[test]
    fn load_run_reads_best_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let device = Device::flex();
        let m = manifest();
        let net = BicoNet::new(&m.net, &device);
        crate::net::save_checkpoint(&dir.path().join(BEST_CKPT), &net, None).unwrap();
        save_manifest(dir.path(), &m).unwrap();
        let (back, loaded) = load_run(dir.path(), &device).unwrap();
        assert_eq!(back, m);
        assert_eq!(loaded.config(), &m.net);
    }
}
