//! A contact sheet of generated frames, read back from the dataset on disk: one row per frame
//! with the RGB image, the depth as a colour map (near = warm, far = cool, no reading = black)
//! and the visible masks, each instance in its own colour over a dimmed RGB.
//!
//! This module only reads the dataset and writes the one PNG it is asked to.

use std::path::Path;

use bico_dataset::bop::Dataset;
use image::{imageops, Rgb, RgbImage};

use super::JobError;

/// Tile width in the sheet, pixels (tiles keep the image's aspect ratio).
const TILE_W: u32 = 256;

/// Writes `path` (PNG) showing up to `max_frames` frames of the first scene of `split` in the
/// dataset at `root`. Returns the number of frames shown.
pub fn write_preview(
    root: &Path,
    split: &str,
    max_frames: usize,
    path: &Path,
) -> Result<usize, JobError> {
    let ds = Dataset::open(root)?;
    let Some(sp) = ds.split(split) else {
        return Err(JobError::Frame {
            k: 0,
            problem: format!("{}: no split {split}", root.display()),
        });
    };
    let Some(scene) = sp.scenes().first() else {
        return Ok(0);
    };
    let ids: Vec<u32> = scene
        .frame_ids()?
        .iter()
        .copied()
        .take(max_frames)
        .collect();
    let mut rows: Vec<[RgbImage; 3]> = Vec::new();
    for &im in &ids {
        let rgb = scene.rgb(im)?;
        let (w, h) = rgb.dimensions();
        let depth = scene.depth(im)?;
        let mut dimg = RgbImage::new(w, h);
        if let Some(d) = depth {
            let valid: Vec<f32> = d.data.iter().copied().filter(|z| *z > 0.0).collect();
            let lo = valid.iter().copied().fold(f32::MAX, f32::min);
            let hi = valid.iter().copied().fold(f32::MIN, f32::max);
            for (i, z) in d.data.iter().enumerate() {
                if *z > 0.0 {
                    let t = if hi > lo { (z - lo) / (hi - lo) } else { 0.5 };
                    dimg.put_pixel(i as u32 % w, i as u32 / w, colour_map(t));
                }
            }
        }
        let mut mimg = RgbImage::from_fn(w, h, |x, y| {
            let p = rgb.get_pixel(x, y).0;
            Rgb([p[0] / 3, p[1] / 3, p[2] / 3])
        });
        let n = scene.gt(im)?.len();
        for g in 0..n {
            if let Some(m) = scene.mask_visib(im, g as u32)? {
                let c = instance_colour(g);
                for (x, y, p) in m.enumerate_pixels() {
                    if p.0[0] > 127 {
                        mimg.put_pixel(x, y, c);
                    }
                }
            }
        }
        rows.push([rgb, dimg, mimg]);
    }
    let Some(first) = rows.first() else {
        return Ok(0);
    };
    let (w, h) = first[0].dimensions();
    let th = (TILE_W as f64 * h as f64 / w as f64).round().max(1.0) as u32;
    let mut sheet = RgbImage::from_pixel(
        3 * TILE_W + 4,
        rows.len() as u32 * (th + 2) + 2,
        Rgb([255; 3]),
    );
    for (r, tiles) in rows.iter().enumerate() {
        for (c, t) in tiles.iter().enumerate() {
            let small = imageops::resize(t, TILE_W, th, imageops::FilterType::Triangle);
            imageops::replace(
                &mut sheet,
                &small,
                (c as u32 * (TILE_W + 1) + 1) as i64,
                (r as u32 * (th + 2) + 1) as i64,
            );
        }
    }
    let mut buf = Vec::new();
    sheet
        .write_with_encoder(image::codecs::png::PngEncoder::new(&mut buf))
        .map_err(|e| JobError::Frame {
            k: 0,
            problem: format!("{}: PNG encoding failed: {e}", path.display()),
        })?;
    bico_dataset::io::write_atomic(path, &buf).map_err(|source| JobError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(rows.len())
}

/// A warm-to-cool ramp: `t = 0` red, `0.5` green, `1` blue.
fn colour_map(t: f32) -> Rgb<u8> {
    let t = t.clamp(0.0, 1.0);
    let r = (1.0 - 2.0 * t).max(0.0);
    let g = 1.0 - (2.0 * t - 1.0).abs();
    let b = (2.0 * t - 1.0).max(0.0);
    Rgb([(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8])
}

/// A distinct colour per gt_id (golden-angle hues).
fn instance_colour(g: usize) -> Rgb<u8> {
    let h = (g as f32 * 137.508) % 360.0;
    let x = 1.0 - ((h / 60.0) % 2.0 - 1.0).abs();
    let (r, gg, b) = match (h / 60.0) as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    Rgb([(r * 255.0) as u8, (gg * 255.0) as u8, (b * 255.0) as u8])
}
