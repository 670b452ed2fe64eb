//! The BOP dataset layout: reading and writing it, and the BOP19 results CSV.
//!
//! This is the only place where millimetres exist: every type outside this module is in metres.
//! Readers are lazy (a dataset of 100k frames is indexed, not loaded) and every error names the
//! file and the field. Writers are atomic per file.

use std::path::{Path, PathBuf};

pub mod images;
pub mod inspect;
pub mod json;
pub mod models_info;
pub mod reader;
pub mod results;
pub mod scene;
pub mod validate;
pub mod writer;

pub use images::{DepthWriteStats, RgbFormat};
pub use inspect::{summarize, Summary};
pub use reader::{Dataset, DatasetInfo, Scene, Split};
pub use results::{read_results, read_results_lines, write_results, Estimate};
pub use scene::{
    BicoTarget, CameraJson, GtInfo, GtInstance, GtStats, SceneBico, SceneCamera, SceneCameras,
    SceneGt, SceneGtInfo,
};
pub use validate::{validate, Problem, Severity};
pub use writer::{DatasetWriter, FrameData};

pub use models_info::{
    parse_models_info, read_models_info, write_models_info, ContinuousSymmetryMm, ModelInfo,
    ModelsInfo,
};

/// Errors of reading, writing and validating BOP datasets. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum BopError {
    /// A file could not be read or written.
    #[error("{}: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A JSON file is malformed or has the wrong shape.
    #[error("{}: malformed JSON: {source}", file.display())]
    Json {
        /// The file.
        file: PathBuf,
        /// The parser's error (with line and column).
        #[source]
        source: serde_json::Error,
    },
    /// A field has a bad value.
    #[error("{}: field `{field}`: {problem}", file.display())]
    Field {
        /// The file.
        file: PathBuf,
        /// The field, as a dotted path (e.g. `3.cam_K` or `17[2].cam_R_m2c`).
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// An image is unreadable or has the wrong size or format.
    #[error("{}: {problem}", file.display())]
    Image {
        /// The file.
        file: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A row of a results CSV is malformed.
    #[error("{}: line {line}: {problem}", file.display())]
    Csv {
        /// The file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        problem: String,
    },
}

impl BopError {
    /// An I/O error on `file`.
    pub fn io(file: &Path, source: std::io::Error) -> Self {
        BopError::Io {
            file: file.to_path_buf(),
            source,
        }
    }
}
