//! `models/models_info.json` and the models it lists (`obj_NNNNNN.ply`, and the optional
//! `obj_NNNNNN_points.xyz` metric point sets).

use std::path::Path;

use super::{strip_path, Ctx};
use crate::bop::{ModelInfo, ModelsInfo};

/// Reads `models/models_info.json` and checks each object it lists; returns it when it parses.
/// Its absence is a warning (obj_ids then go unchecked).
pub(super) fn check_models(cx: &mut Ctx, root: &Path, decode_all: bool) -> Option<ModelsInfo> {
    let mi_path = root.join("models/models_info.json");
    if !mi_path.is_file() {
        cx.warn(
            &mi_path,
            None,
            "no models_info.json: obj_ids cannot be checked",
        );
        return None;
    }
    match crate::bop::read_models_info(&mi_path) {
        Ok(mi) => {
            for (&id, info) in &mi {
                check_object(cx, root, &mi_path, id, info, decode_all);
            }
            Some(mi)
        }
        Err(e) => {
            cx.bop(&e);
            None
        }
    }
}

/// One object of `models_info.json`: its symmetries parse, its model exists (and loads, with
/// `decode_all`), and its `_points.xyz`, when present, reads (with `decode_all`).
fn check_object(
    cx: &mut Ctx,
    root: &Path,
    mi_path: &Path,
    id: u32,
    info: &ModelInfo,
    decode_all: bool,
) {
    if let Err(e) = info.symmetries(mi_path, id) {
        cx.bop(&e);
    }
    let ply = root.join(format!("models/obj_{id:06}.ply"));
    if !ply.is_file() {
        cx.err(&ply, None, format!("model of obj_id {id} is missing"));
    } else if decode_all {
        check_model(cx, &ply);
    }
    let xyz = root.join(format!("models/obj_{id:06}_points.xyz"));
    if decode_all && xyz.is_file() {
        if let Err(e) = crate::metrics::read_xyz(&xyz, crate::metrics::MM_TO_M) {
            cx.err(&xyz, None, strip_path(&xyz, &e.to_string()));
        }
    }
}

/// Loads a model as scoring and training do; a parse error, a truncated file or an empty mesh is
/// an error.
fn check_model(cx: &mut Ctx, ply: &Path) {
    if let Err(e) = crate::mesh::Mesh::load(ply, 1e-3) {
        cx.err(ply, None, strip_path(ply, &e.to_string()));
    }
}
