//! `models/models_info.json`: per-object diameter, bounding box and symmetries, in millimetres
//! as the file has them. Conversion to metres happens in [`ModelInfo::symmetries`].

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::model::{ContinuousSymmetry, Symmetries};
use crate::pose::Pose;

use super::BopError;

/// One continuous symmetry as the file stores it: a rotation axis and a point on it (mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContinuousSymmetryMm {
    /// Rotation axis in the model frame (need not be normalised in the file).
    pub axis: [f64; 3],
    /// A point on the axis, millimetres.
    pub offset: [f64; 3],
}

/// One entry of `models_info.json` (millimetres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    /// Largest vertex-to-vertex distance, mm.
    pub diameter: f64,
    /// Axis-aligned vertex bounding box: minimum x, mm.
    pub min_x: f64,
    /// Minimum y, mm.
    pub min_y: f64,
    /// Minimum z, mm.
    pub min_z: f64,
    /// Extent along x, mm.
    pub size_x: f64,
    /// Extent along y, mm.
    pub size_y: f64,
    /// Extent along z, mm.
    pub size_z: f64,
    /// Discrete symmetries: 4×4 matrices flattened row-major, translation in mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub symmetries_discrete: Option<Vec<Vec<f64>>>,
    /// Continuous symmetries.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub symmetries_continuous: Option<Vec<ContinuousSymmetryMm>>,
}

impl ModelInfo {
    /// The symmetries in metres. `file` is only used to name the file in errors.
    pub fn symmetries(&self, file: &Path, obj_id: u32) -> Result<Symmetries, BopError> {
        let field = |f: String, problem: String| BopError::Field {
            file: file.to_path_buf(),
            field: format!("{obj_id}.{f}"),
            problem,
        };
        let mut out = Symmetries::default();
        for (i, m) in self.symmetries_discrete.iter().flatten().enumerate() {
            let arr: [f64; 16] = m.as_slice().try_into().map_err(|_| {
                field(
                    format!("symmetries_discrete[{i}]"),
                    format!("expected 16 numbers, found {}", m.len()),
                )
            })?;
            let mut p = Pose::from_row_major_4x4(&arr)
                .map_err(|e| field(format!("symmetries_discrete[{i}]"), e.to_string()))?;
            p.t *= 1e-3;
            out.discrete.push(p);
        }
        for (i, c) in self.symmetries_continuous.iter().flatten().enumerate() {
            let axis = glam::DVec3::from_array(c.axis);
            let offset = glam::DVec3::from_array(c.offset) * 1e-3;
            if !axis.is_finite() || axis.length() < 1e-12 || !offset.is_finite() {
                return Err(field(
                    format!("symmetries_continuous[{i}]"),
                    "axis must be finite and non-zero, offset finite".into(),
                ));
            }
            out.continuous.push(ContinuousSymmetry {
                axis: axis.normalize(),
                offset,
            });
        }
        Ok(out)
    }

    /// Fills the symmetry fields from metric symmetries (inverse of [`ModelInfo::symmetries`]).
    pub fn set_symmetries(&mut self, s: &Symmetries) {
        self.symmetries_discrete = if s.discrete.is_empty() {
            None
        } else {
            Some(
                s.discrete
                    .iter()
                    .map(|p| {
                        let mut mm = *p;
                        mm.t *= 1e3;
                        mm.to_row_major_4x4().to_vec()
                    })
                    .collect(),
            )
        };
        self.symmetries_continuous = if s.continuous.is_empty() {
            None
        } else {
            Some(
                s.continuous
                    .iter()
                    .map(|c| ContinuousSymmetryMm {
                        axis: c.axis.to_array(),
                        offset: (c.offset * 1e3).to_array(),
                    })
                    .collect(),
            )
        };
    }
}

/// The whole `models_info.json`: obj_id → info.
pub type ModelsInfo = BTreeMap<u32, ModelInfo>;

/// Reads `models_info.json`. Keys must be integer obj_ids.
pub fn read_models_info(path: &Path) -> Result<ModelsInfo, BopError> {
    let bytes = std::fs::read(path).map_err(|e| BopError::io(path, e))?;
    parse_models_info(path, &bytes)
}

/// Parses the bytes of a `models_info.json`; `path` only names the file in errors.
pub fn parse_models_info(path: &Path, bytes: &[u8]) -> Result<ModelsInfo, BopError> {
    let raw: BTreeMap<String, ModelInfo> =
        serde_json::from_slice(bytes).map_err(|e| BopError::Json {
            file: path.to_path_buf(),
            source: e,
        })?;
    let mut out = ModelsInfo::new();
    for (k, v) in raw {
        let id: u32 = k.parse().map_err(|_| BopError::Field {
            file: path.to_path_buf(),
            field: k.clone(),
            problem: "key is not an integer obj_id".into(),
        })?;
        if !(v.diameter.is_finite() && v.diameter > 0.0) {
            return Err(BopError::Field {
                file: path.to_path_buf(),
                field: format!("{id}.diameter"),
                problem: format!("must be finite and positive, got {}", v.diameter),
            });
        }
        // A malformed symmetry is refused here, where the file is read, so that no reader (the
        // scorer's symmetric-object list among them) treats the object as symmetric without a
        // usable symmetry.
        v.symmetries(path, id)?;
        out.insert(id, v);
    }
    Ok(out)
}

/// Writes `models_info.json` atomically, in the BOP toolkit's JSON style.
pub fn write_models_info(path: &Path, info: &ModelsInfo) -> Result<(), BopError> {
    super::json::write_json_bop_style(path, info)
}
