//! The images of a frame: `rgb/` (or `gray/`) and `depth/`, checked from their headers (size,
//! bit depth) and, with `decode_all`, decoded in full.

use std::path::{Path, PathBuf};

use super::Ctx;
use crate::bop::images;

/// The image `{stem}.png` / `.jpg` / `.jpeg` in the first of `folders` of `dir` that has one.
pub(super) fn find(dir: &Path, folders: &[&str], stem: &str) -> Option<PathBuf> {
    folders
        .iter()
        .flat_map(|f| ["png", "jpg", "jpeg"].map(|e| dir.join(f).join(format!("{stem}.{e}"))))
        .find(|p| p.is_file())
}

fn eight_bit_rgb(c: image::ColorType) -> bool {
    use image::ColorType::*;
    matches!(c, Rgb8 | Rgba8 | L8 | La8)
}

/// Whether the scene has a `depth` folder; its absence is a warning unless the scene is
/// RGB only.
pub(super) fn check_depth_folder(cx: &mut Ctx, dir: &Path, rgb_only: bool) -> bool {
    let has_depth = dir.join("depth").is_dir();
    if !has_depth && !rgb_only {
        cx.warn(&dir.join("depth"), None, "no depth folder (RGB-only scene)");
    }
    has_depth
}

/// The RGB (or gray) image of frame `stem`: present, of the `camera.json` size `size` when
/// known, 8 bits per channel, and decodable (with `decode_all`). Returns the frame's image size:
/// `size`, else the image's own.
pub(super) fn check_rgb(
    cx: &mut Ctx,
    dir: &Path,
    stem: &str,
    size: Option<(u32, u32)>,
    decode_all: bool,
) -> Option<(u32, u32)> {
    let mut frame_size = size;
    let Some(p) = find(dir, &["rgb", "gray"], stem) else {
        cx.err(
            &dir.join(format!("rgb/{stem}.png")),
            None,
            "RGB image missing (.png or .jpg)",
        );
        return frame_size;
    };
    match images::image_header(&p) {
        Err(e) => cx.bop(&e),
        Ok((wh, c)) => {
            if let Some(s) = size {
                if s != wh {
                    cx.err(
                        &p,
                        None,
                        format!(
                            "image is {}x{} but camera.json says {}x{}",
                            wh.0, wh.1, s.0, s.1
                        ),
                    );
                }
            }
            frame_size.get_or_insert(wh);
            if !eight_bit_rgb(c) {
                cx.err(
                    &p,
                    None,
                    format!("RGB must be 8 bits per channel, is {c:?}"),
                );
            } else if decode_all {
                if let Err(e) = images::read_rgb(&p, None) {
                    cx.bop(&e);
                }
            }
        }
    }
    frame_size
}

/// The depth image of frame `stem`: present, 16-bit grayscale, of the frame's image size when
/// known, and decodable (with `decode_all`).
pub(super) fn check_depth(
    cx: &mut Ctx,
    dir: &Path,
    stem: &str,
    frame_size: Option<(u32, u32)>,
    decode_all: bool,
) {
    let Some(p) = find(dir, &["depth"], stem) else {
        cx.err(
            &dir.join(format!("depth/{stem}.png")),
            None,
            "depth missing",
        );
        return;
    };
    match images::image_header(&p) {
        Err(e) => cx.bop(&e),
        Ok((wh, c)) => {
            if c != image::ColorType::L16 {
                cx.err(
                    &p,
                    None,
                    format!("depth must be 16-bit grayscale, is {c:?}"),
                );
            }
            if let Some(s) = frame_size.filter(|s| *s != wh) {
                cx.err(
                    &p,
                    None,
                    format!(
                        "depth is {}x{} but the image size is {}x{}",
                        wh.0, wh.1, s.0, s.1
                    ),
                );
            }
            if c == image::ColorType::L16 && decode_all {
                // The scale is checked with the intrinsics; decode with 1 here.
                if let Err(e) = images::read_depth(&p, 1.0, None) {
                    cx.bop(&e);
                }
            }
        }
    }
}
