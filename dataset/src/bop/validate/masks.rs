//! The `mask` and `mask_visib` folders: one `{im_id:06}_{gt_id:06}.png` per GT instance of each
//! frame, no extra ones, and (with `decode_masks`) of the frame's size with values 0 and 255.

use std::collections::BTreeSet;
use std::path::Path;

use super::images::find;
use super::{scene_id_of, Ctx};
use crate::bop::images;

/// (im_id, gt_id) pairs of the mask files in a folder.
pub(super) type MaskIndex = BTreeSet<(u32, u32)>;

/// The mask folders of a scene, each with its files (`None` when the folder is absent).
pub(super) type MaskFolders = Vec<(&'static str, Option<MaskIndex>)>;

/// Lists `dir` files named `{im:06}_{gt:06}.*`, as (im, gt) pairs.
fn mask_files(dir: &Path) -> MaskIndex {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let n = e.file_name().to_str()?.to_string();
            let stem = n.split('.').next()?;
            let (a, b) = stem.split_once('_')?;
            Some((scene_id_of(a)?, scene_id_of(b)?))
        })
        .collect()
}

/// Indexes `mask/` and `mask_visib/` of the scene at `dir`; a missing folder is a warning unless
/// the scene is RGB only.
pub(super) fn index_mask_folders(cx: &mut Ctx, dir: &Path, rgb_only: bool) -> MaskFolders {
    ["mask", "mask_visib"]
        .into_iter()
        .map(|f| {
            let d = dir.join(f);
            let files = d.is_dir().then(|| mask_files(&d));
            if files.is_none() && !rgb_only {
                cx.warn(&d, None, format!("no {f} folder"));
            }
            (f, files)
        })
        .collect()
}

/// The masks of frame `im` (file stem `stem`, `n` GT instances) in one mask `folder` of the
/// scene at `dir`: no gt_id beyond `n`, none missing, and each of the frame's size with values
/// 0 and 255 only (with `decode_masks`).
pub(super) fn check_frame_masks(
    cx: &mut Ctx,
    dir: &Path,
    (folder, files): (&str, &MaskIndex),
    im: u32,
    n: usize,
    frame_size: Option<(u32, u32)>,
    decode_masks: bool,
) {
    let stem = format!("{im:06}");
    let have: Vec<u32> = files
        .range((im, 0)..=(im, u32::MAX))
        .map(|&(_, g)| g)
        .collect();
    let extra: Vec<u32> = have.iter().copied().filter(|&g| g as usize >= n).collect();
    if !extra.is_empty() {
        cx.err(
            &dir.join(folder),
            Some(im.to_string()),
            format!(
                "{} {folder} files for {n} GT instances (extra gt_ids {extra:?})",
                have.len()
            ),
        );
    }
    for g in 0..n as u32 {
        let name = format!("{stem}_{g:06}");
        let Some(p) = find(dir, &[folder], &name) else {
            cx.err(
                &dir.join(format!("{folder}/{name}.png")),
                None,
                format!("mask missing ({n} GT instances in scene_gt.json)"),
            );
            continue;
        };
        if decode_masks {
            check_mask_values(cx, &p, frame_size);
        }
    }
}

/// Decodes one mask: of size `frame_size` (when known); values other than 0 and 255 are a
/// warning.
fn check_mask_values(cx: &mut Ctx, p: &Path, frame_size: Option<(u32, u32)>) {
    match images::read_mask_raw(p, frame_size) {
        Err(e) => cx.bop(&e),
        Ok(m) => {
            let (_, _, other) = images::mask_value_counts(&m);
            if other > 0 {
                cx.warn(
                    p,
                    None,
                    format!("{other} pixels have values other than 0 and 255"),
                );
            }
        }
    }
}
