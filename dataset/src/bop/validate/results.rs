//! A BOP19 results CSV: parse errors, per-image times, and obj_ids and frames against the
//! dataset.

use std::collections::BTreeSet;
use std::path::Path;

use super::{Ctx, Problem};
use crate::bop::{results, ModelsInfo};

/// Checks a results CSV: parse errors, time per image equal within 1 ms (error), unknown obj_ids
/// (error, when `models_info` is given) and (scene_id, im_id) pairs not among `frames` (warning).
pub fn validate_results(
    path: &Path,
    models_info: Option<&ModelsInfo>,
    frames: Option<&BTreeSet<(u32, u32)>>,
) -> Vec<Problem> {
    let mut cx = Ctx { out: Vec::new() };
    let est = match results::read_results(path) {
        Ok(e) => e,
        Err(e) => {
            cx.bop(&e);
            return cx.out;
        }
    };
    for t in results::check_times(&est) {
        cx.err(
            path,
            Some(format!("scene {} im {}", t.scene_id, t.im_id)),
            format!(
                "time differs between estimates of one image by more than 1 ms ({} .. {} s)",
                t.min, t.max
            ),
        );
    }
    let mut unknown_obj = BTreeSet::new();
    let mut unknown_frame = BTreeSet::new();
    for e in &est {
        if models_info.is_some_and(|m| !m.contains_key(&e.obj_id)) {
            unknown_obj.insert(e.obj_id);
        }
        if frames.is_some_and(|f| !f.contains(&(e.scene_id, e.im_id))) {
            unknown_frame.insert((e.scene_id, e.im_id));
        }
    }
    for id in unknown_obj {
        cx.err(
            path,
            Some("obj_id".into()),
            format!("obj_id {id} is not in models_info.json"),
        );
    }
    for (s, i) in unknown_frame {
        cx.warn(
            path,
            Some(format!("scene {s} im {i}")),
            "estimate for an image that is not in the dataset",
        );
    }
    cx.out
}
