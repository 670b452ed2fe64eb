//! Overlay pictures: the ground-truth and the estimated model outline and axes drawn on the RGB
//! frame, cropped around the object and enlarged, with a caption.
//!
//! Model points are projected with the frame's intrinsics (metres, model-to-camera poses,
//! OpenCV axes); the outline is the boundary of the splatted projection. Colours: ground truth
//! green, estimate magenta; axes x red, y green, z blue (estimate thick, ground truth thin).
//! This module draws only: it never reads a dataset and never scores.

use std::path::Path;

use anyhow::Context;
use bico_dataset::{Intrinsics, Pose};
use glam::DVec3;
use image::{Rgb, RgbImage};

use super::font;

/// Colour of the ground-truth outline.
pub const GT_COLOUR: [u8; 3] = [40, 230, 40];
/// Colour of the estimate's outline.
pub const EST_COLOUR: [u8; 3] = [255, 0, 220];

/// What one overlay shows.
pub struct OverlayInput<'a> {
    /// The frame's colour image.
    pub rgb: &'a RgbImage,
    /// Its intrinsics (the image size must match `rgb`).
    pub camera: &'a Intrinsics,
    /// Model points in the model frame, metres.
    pub model_points: &'a [DVec3],
    /// Object diameter, metres (axis length is half of it).
    pub diameter_m: f64,
    /// Ground-truth pose, model to camera.
    pub gt: &'a Pose,
    /// Estimated pose, model to camera (`None` for a failure: only the ground truth is drawn).
    pub est: Option<&'a Pose>,
    /// Caption printed in the top-left corner.
    pub caption: &'a str,
}

/// A pixel transform from the original image to the cropped, enlarged picture.
#[derive(Clone, Copy)]
struct View {
    x0: f64,
    y0: f64,
    scale: f64,
    w: u32,
    h: u32,
}

impl View {
    fn map(&self, p: glam::DVec2) -> (f64, f64) {
        ((p.x - self.x0) * self.scale, (p.y - self.y0) * self.scale)
    }
}

fn projections(input: &OverlayInput<'_>, pose: &Pose) -> Vec<glam::DVec2> {
    input
        .model_points
        .iter()
        .filter_map(|&p| input.camera.project(pose.apply(p)))
        .collect()
}

fn choose_view(rgb: &RgbImage, pts: &[glam::DVec2]) -> View {
    let (w, h) = rgb.dimensions();
    let inside: Vec<_> = pts
        .iter()
        .filter(|p| p.x >= 0.0 && p.y >= 0.0 && p.x < w as f64 && p.y < h as f64)
        .collect();
    let (mut x0, mut y0, mut x1, mut y1) = (0.0, 0.0, w as f64, h as f64);
    if !inside.is_empty() {
        x0 = inside.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
        y0 = inside.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
        x1 = inside.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max);
        y1 = inside.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
        let margin = 0.25 * (x1 - x0).max(y1 - y0) + 8.0;
        x0 = (x0 - margin).max(0.0).floor();
        y0 = (y0 - margin).max(0.0).floor();
        x1 = (x1 + margin).min(w as f64).ceil();
        y1 = (y1 + margin).min(h as f64).ceil();
    }
    let cw = (x1 - x0).max(1.0);
    let ch = (y1 - y0).max(1.0);
    // Integer enlargement (nearest neighbour) to about 320 px on the long side, at most 6x.
    let scale = (320.0 / cw.max(ch)).floor().clamp(1.0, 6.0);
    View {
        x0,
        y0,
        scale,
        w: (cw * scale) as u32,
        h: (ch * scale) as u32,
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

/// Draws a line `thickness` pixels wide (a square brush along a DDA walk).
fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), thickness: i64, c: [u8; 3]) {
    if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
        return;
    }
    let steps = (b.0 - a.0)
        .abs()
        .max((b.1 - a.1).abs())
        .ceil()
        .min(10_000.0) as i64;
    let r = thickness / 2;
    for k in 0..=steps.max(1) {
        let t = k as f64 / steps.max(1) as f64;
        let x = (a.0 + t * (b.0 - a.0)).round() as i64;
        let y = (a.1 + t * (b.1 - a.1)).round() as i64;
        for dy in -r..=(thickness - 1 - r) {
            for dx in -r..=(thickness - 1 - r) {
                put(img, x + dx, y + dy, c);
            }
        }
    }
}

/// The outline of the splatted projection: mask pixels with a 4-neighbour outside the mask.
fn outline(view: &View, pts: &[glam::DVec2], splat: i64) -> Vec<(i64, i64)> {
    let (w, h) = (view.w as i64, view.h as i64);
    let mut mask = vec![false; (w * h) as usize];
    for p in pts {
        let (x, y) = view.map(*p);
        let (x, y) = (x.round() as i64, y.round() as i64);
        for dy in -splat..=splat {
            for dx in -splat..=splat {
                let (u, v) = (x + dx, y + dy);
                if u >= 0 && v >= 0 && u < w && v < h {
                    mask[(v * w + u) as usize] = true;
                }
            }
        }
    }
    let at = |u: i64, v: i64| u >= 0 && v >= 0 && u < w && v < h && mask[(v * w + u) as usize];
    let mut out = Vec::new();
    for v in 0..h {
        for u in 0..w {
            if at(u, v) && !(at(u - 1, v) && at(u + 1, v) && at(u, v - 1) && at(u, v + 1)) {
                out.push((u, v));
            }
        }
    }
    out
}

fn draw_axes(img: &mut RgbImage, input: &OverlayInput<'_>, view: &View, pose: &Pose, thick: i64) {
    let len = 0.5 * input.diameter_m;
    let Some(o) = input.camera.project(pose.t) else {
        return;
    };
    let o = view.map(o);
    for (axis, c) in [
        (DVec3::X, [230, 30, 30]),
        (DVec3::Y, [30, 200, 30]),
        (DVec3::Z, [40, 90, 255]),
    ] {
        if let Some(e) = input.camera.project(pose.apply(axis * len)) {
            line(img, o, view.map(e), thick, c);
        }
    }
}

fn caption(img: &mut RgbImage, text: &str) {
    let size = 9.0;
    let (tw, th) = font::text_size(text, size);
    for y in 0..(th + 4).min(img.height()) {
        for x in 0..(tw + 4).min(img.width()) {
            let p = img.get_pixel_mut(x, y);
            for ch in p.0.iter_mut() {
                *ch /= 3;
            }
        }
    }
    font::rasterize(text, size, |x, y| {
        put(img, x as i64 + 2, y as i64 + 2, [255, 255, 255]);
    });
}

/// Draws the overlay. The picture is the region around the ground truth and the estimate,
/// enlarged by an integer factor; the result is never empty.
pub fn draw_overlay(input: &OverlayInput<'_>) -> RgbImage {
    let gt_px = projections(input, input.gt);
    let est_px = input.est.map(|e| projections(input, e)).unwrap_or_default();
    let all: Vec<_> = gt_px.iter().chain(est_px.iter()).copied().collect();
    let view = choose_view(input.rgb, &all);
    let mut img = RgbImage::from_fn(view.w.max(1), view.h.max(1), |x, y| {
        let sx = (view.x0 + x as f64 / view.scale) as u32;
        let sy = (view.y0 + y as f64 / view.scale) as u32;
        let p = input.rgb.get_pixel(
            sx.min(input.rgb.width() - 1),
            sy.min(input.rgb.height() - 1),
        );
        // Dim the photo a little so the drawing stands out.
        Rgb(p.0.map(|c| (c as u16 * 3 / 4) as u8))
    });
    let splat = (view.scale as i64).max(1);
    for (px, colour) in [(&gt_px, GT_COLOUR), (&est_px, EST_COLOUR)] {
        for (u, v) in outline(&view, px, splat) {
            put(&mut img, u, v, colour);
        }
    }
    draw_axes(&mut img, input, &view, input.gt, 1);
    if let Some(e) = input.est {
        draw_axes(&mut img, input, &view, e, 3);
    }
    caption(&mut img, input.caption);
    img
}

/// Encodes `img` as PNG and writes it atomically.
pub fn save_png(img: &RgbImage, path: &Path) -> anyhow::Result<()> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .with_context(|| format!("encoding {}", path.display()))?;
    bico_dataset::io::write_atomic(path, &out.into_inner())
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat3;

    fn cube_points() -> Vec<DVec3> {
        let mut p = Vec::new();
        for i in 0..=10 {
            for j in 0..=10 {
                let (a, b) = (i as f64 / 10.0 - 0.5, j as f64 / 10.0 - 0.5);
                for q in [
                    DVec3::new(a, b, 0.5),
                    DVec3::new(a, b, -0.5),
                    DVec3::new(a, 0.5, b),
                    DVec3::new(a, -0.5, b),
                    DVec3::new(0.5, a, b),
                    DVec3::new(-0.5, a, b),
                ] {
                    p.push(q * 0.05);
                }
            }
        }
        p
    }

    fn count(img: &RgbImage, c: [u8; 3]) -> usize {
        img.pixels().filter(|p| p.0 == c).count()
    }

    #[test]
    fn outlines_of_both_poses_appear_in_their_colours() {
        let camera = Intrinsics::new(200.0, 200.0, 80.0, 60.0, 160, 120).unwrap();
        let rgb = RgbImage::from_pixel(160, 120, Rgb([100, 100, 100]));
        let pts = cube_points();
        let gt = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.5));
        let est = Pose::new(DMat3::from_rotation_y(0.4), DVec3::new(0.02, 0.0, 0.5));
        let img = draw_overlay(&OverlayInput {
            rgb: &rgb,
            camera: &camera,
            model_points: &pts,
            diameter_m: 0.087,
            gt: &gt,
            est: Some(&est),
            caption: "BEST ADD-S 4.1 MM",
        });
        assert!(img.width() >= 160, "enlarged: {}", img.width());
        assert!(count(&img, GT_COLOUR) > 50);
        assert!(count(&img, EST_COLOUR) > 50);
        // The caption is white text.
        assert!(count(&img, [255, 255, 255]) > 20);
    }

    #[test]
    fn a_failure_draws_only_the_ground_truth_and_never_panics_off_screen() {
        let camera = Intrinsics::new(200.0, 200.0, 80.0, 60.0, 160, 120).unwrap();
        let rgb = RgbImage::from_pixel(160, 120, Rgb([10, 10, 10]));
        let pts = cube_points();
        let gt = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.5));
        let img = draw_overlay(&OverlayInput {
            rgb: &rgb,
            camera: &camera,
            model_points: &pts,
            diameter_m: 0.087,
            gt: &gt,
            est: None,
            caption: "FAILED",
        });
        assert!(count(&img, GT_COLOUR) > 50);
        assert_eq!(count(&img, EST_COLOUR), 0);
        // Behind the camera: nothing projects, the whole frame is shown.
        let behind = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, -1.0));
        let img = draw_overlay(&OverlayInput {
            rgb: &rgb,
            camera: &camera,
            model_points: &pts,
            diameter_m: 0.087,
            gt: &behind,
            est: Some(&behind),
            caption: "",
        });
        assert_eq!(count(&img, GT_COLOUR), 0);
        assert!(img.width() >= 160);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("o.png");
        save_png(&img, &path).unwrap();
        assert_eq!(image::open(&path).unwrap().width(), img.width());
    }
}
