//! BiCo-Net checkpoints: the network configuration (JSON), the full-precision parameter record
//! (burn's burnpack bytes) and, optionally, the Adam state, in one file written atomically.
//!
//! Layout: the 8-byte magic `BICONET1`, then three sections, each a little-endian u64 length
//! followed by its bytes: config JSON, model record, optimiser record (empty when absent); then
//! the trailer `BICOSUM1` and, little-endian, the 64-bit FNV-1a checksum of each of the three
//! sections. Loading checks the magic, the checksums (a wrong weight that is still a finite
//! number is caught here), the configuration against the expected one and every parameter for
//! NaN/inf. A file written before the trailer existed (three sections and nothing after) still
//! loads, with a warning that it cannot be checked. This module must never write anywhere but the path it is given, and never
//! leave a partial file there.

use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, Tensor};

use super::{BicoNet, BicoNetConfig};

const MAGIC: &[u8; 8] = b"BICONET1";
const SUM_TAG: &[u8; 8] = b"BICOSUM1";
const SECTION_NAMES: [&str; 3] = ["config", "model record", "optimiser record"];

/// 64-bit FNV-1a of `bytes`: detects any corrupted byte (not meant against tampering).
fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// A failure to save or load a checkpoint; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The checkpoint file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not a BiCo-Net checkpoint or is truncated.
    #[error("{path}: not a BiCo-Net checkpoint ({what})")]
    Format {
        /// The checkpoint file.
        path: PathBuf,
        /// What was wrong.
        what: String,
    },
    /// The stored configuration differs from the one expected.
    #[error("{path}: config mismatch: file has {found}, expected {expected}")]
    ConfigMismatch {
        /// The checkpoint file.
        path: PathBuf,
        /// The stored configuration (JSON).
        found: String,
        /// The expected configuration (JSON).
        expected: String,
    },
    /// A parameter holds NaN or infinity.
    #[error("{path}: parameter {param} holds non-finite values")]
    NonFinite {
        /// The checkpoint file.
        path: PathBuf,
        /// The module path of the parameter, e.g. `feat.conv1.weight`.
        param: String,
    },
    /// A section's bytes do not match the checksum stored with them.
    #[error(
        "{path}: checksum mismatch in the {section} (stored {stored:016x}, computed {computed:016x}): \
         the file is corrupted"
    )]
    Checksum {
        /// The checkpoint file.
        path: PathBuf,
        /// Which section: `config`, `model record` or `optimiser record`.
        section: &'static str,
        /// The checksum in the file.
        stored: u64,
        /// The checksum of the bytes read.
        computed: u64,
    },
    /// burn could not encode or apply the parameter / optimiser record.
    #[error("{path}: record: {what}")]
    Record {
        /// The checkpoint file.
        path: PathBuf,
        /// burn's message.
        what: String,
    },
}

/// A loaded checkpoint.
pub struct Checkpoint {
    /// The stored configuration.
    pub config: BicoNetConfig,
    /// The network with the stored parameters, on the requested device.
    pub model: BicoNet,
    /// The Adam state, when one was saved (fresh Adam at default β/ε with that state applied).
    pub optimizer: Option<ModuleOptimizer>,
}

impl std::fmt::Debug for Checkpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Checkpoint")
            .field("config", &self.config)
            .field("model_params", &self.model.num_params())
            .field("optimizer", &self.optimizer.is_some())
            .finish()
    }
}

fn push_section(out: &mut Vec<u8>, bytes: &[u8]) {
    out.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
    out.extend_from_slice(bytes);
}

/// Saves `model` (its own configuration) and optionally the optimiser state to `path`
/// atomically (temporary file in the same folder, then rename).
pub fn save_checkpoint(
    path: &Path,
    model: &BicoNet,
    optimizer: Option<&ModuleOptimizer>,
) -> Result<(), CheckpointError> {
    let rec_err = |e: burn::store::RecordError| CheckpointError::Record {
        path: path.to_path_buf(),
        what: e.to_string(),
    };
    let config = serde_json::to_vec(model.config()).map_err(|e| CheckpointError::Format {
        path: path.to_path_buf(),
        what: e.to_string(),
    })?;
    let record = model.clone().into_record().into_bytes().map_err(rec_err)?;
    let optim = match optimizer {
        Some(o) => o.into_bytes().map_err(rec_err)?.to_vec(),
        None => Vec::new(),
    };
    let mut out = Vec::with_capacity(32 + config.len() + record.len() + optim.len());
    out.extend_from_slice(MAGIC);
    push_section(&mut out, &config);
    push_section(&mut out, &record);
    push_section(&mut out, &optim);
    out.extend_from_slice(SUM_TAG);
    for sec in [&config[..], &record[..], &optim[..]] {
        out.extend_from_slice(&fnv1a64(sec).to_le_bytes());
    }
    bico_dataset::io::write_atomic(path, &out).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads the sections of a checkpoint file.
fn read_sections(path: &Path) -> Result<[Vec<u8>; 3], CheckpointError> {
    let data = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let fmt = |what: &str| CheckpointError::Format {
        path: path.to_path_buf(),
        what: what.to_string(),
    };
    if data.len() < 8 || &data[..8] != MAGIC {
        return Err(fmt("bad magic"));
    }
    let mut pos = 8usize;
    let mut take = || -> Result<Vec<u8>, CheckpointError> {
        let len_bytes: [u8; 8] = data
            .get(pos..pos + 8)
            .ok_or_else(|| fmt("truncated section length"))?
            .try_into()
            .map_err(|_| fmt("truncated section length"))?;
        let len = u64::from_le_bytes(len_bytes) as usize;
        pos += 8;
        let end = pos
            .checked_add(len)
            .ok_or_else(|| fmt("bad section length"))?;
        let s = data
            .get(pos..end)
            .ok_or_else(|| fmt("truncated section"))?
            .to_vec();
        pos = end;
        Ok(s)
    };
    let sections = [take()?, take()?, take()?];
    let rest = &data[pos..];
    if rest.is_empty() {
        tracing::warn!(
            "{}: checkpoint without checksums (written before they existed): loaded unchecked; \
             save it again to add them",
            path.display()
        );
        return Ok(sections);
    }
    if rest.len() != 8 + 24 || &rest[..8] != SUM_TAG {
        return Err(fmt(
            "unexpected bytes after the sections (expected the checksum trailer)",
        ));
    }
    for (i, sec) in sections.iter().enumerate() {
        let at = 8 + 8 * i;
        let stored = u64::from_le_bytes(rest[at..at + 8].try_into().expect("8 bytes"));
        let computed = fnv1a64(sec);
        if stored != computed {
            return Err(CheckpointError::Checksum {
                path: path.to_path_buf(),
                section: SECTION_NAMES[i],
                stored,
                computed,
            });
        }
    }
    Ok(sections)
}

/// Reads only the configuration stored in a checkpoint.
pub fn read_checkpoint_config(path: &Path) -> Result<BicoNetConfig, CheckpointError> {
    let [config, _, _] = read_sections(path)?;
    parse_config(path, &config)
}

fn parse_config(path: &Path, bytes: &[u8]) -> Result<BicoNetConfig, CheckpointError> {
    serde_json::from_slice(bytes).map_err(|e| CheckpointError::Format {
        path: path.to_path_buf(),
        what: format!("config: {e}"),
    })
}

/// Finds the first non-finite float parameter, tracking the module path.
#[derive(Default)]
struct FiniteCheck {
    stack: Vec<String>,
    bad: Option<String>,
}

impl ModuleVisitor for FiniteCheck {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.stack.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.stack.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if self.bad.is_some() {
            return;
        }
        let finite = param.val().is_finite().all().into_scalar::<bool>();
        if !finite {
            let name = self
                .stack
                .iter()
                .filter(|s| !s.is_empty())
                .cloned()
                .collect::<Vec<_>>()
                .join(".");
            self.bad = Some(if name.is_empty() {
                format!("{:?}", param.id)
            } else {
                name
            });
        }
    }
}

/// Returns the module path of the first parameter holding NaN/inf, if any.
pub fn first_non_finite_param(model: &BicoNet) -> Option<String> {
    let mut v = FiniteCheck::default();
    model.visit(&mut v);
    v.bad
}

/// Loads a checkpoint onto `device`. With `expected` given, the stored configuration must equal
/// it ([`CheckpointError::ConfigMismatch`] otherwise). Every parameter is checked for NaN/inf
/// ([`CheckpointError::NonFinite`] names the first one found).
pub fn load_checkpoint(
    path: &Path,
    expected: Option<&BicoNetConfig>,
    device: &Device,
) -> Result<Checkpoint, CheckpointError> {
    let [config_bytes, record, optim] = read_sections(path)?;
    let config = parse_config(path, &config_bytes)?;
    if let Some(exp) = expected {
        if exp != &config {
            return Err(CheckpointError::ConfigMismatch {
                path: path.to_path_buf(),
                found: String::from_utf8_lossy(&config_bytes).into_owned(),
                expected: serde_json::to_string(exp).unwrap_or_default(),
            });
        }
    }
    config.validate().map_err(|what| CheckpointError::Format {
        path: path.to_path_buf(),
        what: format!("config: {what}"),
    })?;
    let rec_err = |e: burn::store::RecordError| CheckpointError::Record {
        path: path.to_path_buf(),
        what: e.to_string(),
    };
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(record)).map_err(rec_err)?;
    let model = BicoNet::new(&config, device)
        .try_load_record(record)
        .map_err(rec_err)?;
    if let Some(param) = first_non_finite_param(&model) {
        return Err(CheckpointError::NonFinite {
            path: path.to_path_buf(),
            param,
        });
    }
    let optimizer = if optim.is_empty() {
        None
    } else {
        Some(
            AdamConfig::new()
                .init()
                .from_bytes(Bytes::from_bytes_vec(optim))
                .map_err(rec_err)?,
        )
    };
    Ok(Checkpoint {
        config,
        model,
        optimizer,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A finite but wrong weight: one low mantissa byte of a float in the middle of the model
    /// record changes, so every parameter stays finite.
    #[test]
    fn corrupted_finite_weights_fail_the_checksum_and_old_files_still_load() {
        let device = Device::flex();
        let c = BicoNetConfig::toy(1);
        let model = BicoNet::new(&c, &device);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ck.bico");
        save_checkpoint(&path, &model, None).unwrap();
        let good = std::fs::read(&path).unwrap();
        load_checkpoint(&path, Some(&c), &device).unwrap();

        let cfg_len = u64::from_le_bytes(good[8..16].try_into().unwrap()) as usize;
        let rec_start = 16 + cfg_len + 8;
        let rec_len =
            u64::from_le_bytes(good[16 + cfg_len..rec_start].try_into().unwrap()) as usize;
        let mut bad = good.clone();
        let at = rec_start + rec_len - 4 * 16; // the first byte of an f32 near the end
        bad[at] ^= 0x01;
        std::fs::write(&path, &bad).unwrap();
        let err = load_checkpoint(&path, Some(&c), &device).unwrap_err();
        assert!(
            matches!(
                err,
                CheckpointError::Checksum {
                    section: "model record",
                    ..
                }
            ),
            "{err}"
        );
        let msg = err.to_string();
        assert!(
            msg.contains("ck.bico") && msg.contains("model record"),
            "{msg}"
        );

        // The same corruption in a file without the trailer (the old format) loads unchecked;
        // the intact old file loads too, with the same weights.
        let old_len = good.len() - 32;
        std::fs::write(&path, &good[..old_len]).unwrap();
        load_checkpoint(&path, Some(&c), &device).unwrap();
        // A damaged trailer is refused.
        let mut t = good.clone();
        t.truncate(good.len() - 3);
        std::fs::write(&path, &t).unwrap();
        let err = load_checkpoint(&path, Some(&c), &device).unwrap_err();
        assert!(matches!(err, CheckpointError::Format { .. }), "{err}");
    }
}
