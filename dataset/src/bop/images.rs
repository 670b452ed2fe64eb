//! Reading and writing the images of a BOP scene: RGB (PNG or JPEG), 16-bit depth PNGs and 8-bit
//! masks.
//!
//! Depth leaves this module in **metres** ([`DepthMap`]): a PNG value `v` is `v · depth_scale` mm.
//! Writers are atomic (encode in memory, then [`crate::io::write_atomic`]). Every error names the
//! file; a size check names both sizes. This module must never panic on file content, and never
//! silently accept an 8-bit image as depth.

use std::path::Path;

use image::{DynamicImage, GrayImage, ImageBuffer, ImageDecoder, Luma, RgbImage};

use crate::camera::DepthMap;

use super::BopError;

/// BlenderProc's JPEG quality, our default.
pub const DEFAULT_JPEG_QUALITY: u8 = 95;

/// How an RGB image is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RgbFormat {
    /// Lossless PNG (`.png`).
    Png,
    /// JPEG with a quality in 1..=100 (`.jpg`).
    Jpeg(u8),
}

impl Default for RgbFormat {
    fn default() -> Self {
        RgbFormat::Jpeg(DEFAULT_JPEG_QUALITY)
    }
}

impl RgbFormat {
    /// The file extension, without the dot.
    pub fn extension(&self) -> &'static str {
        match self {
            RgbFormat::Png => "png",
            RgbFormat::Jpeg(_) => "jpg",
        }
    }
}

/// What writing a depth PNG had to change.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DepthWriteStats {
    /// Pixels whose value exceeded 65535 units and were clamped to 65535.
    pub clamped: usize,
    /// Pixels that were NaN, infinite or negative and were written as 0 (no reading).
    pub invalid: usize,
}

fn img_err(file: &Path, problem: impl Into<String>) -> BopError {
    BopError::Image {
        file: file.to_path_buf(),
        problem: problem.into(),
    }
}

fn check_size(file: &Path, got: (u32, u32), expected: Option<(u32, u32)>) -> Result<(), BopError> {
    match expected {
        Some(e) if e != got => Err(img_err(
            file,
            format!(
                "image is {}x{} but {}x{} was expected",
                got.0, got.1, e.0, e.1
            ),
        )),
        _ => Ok(()),
    }
}

/// The size and colour type from an image header, without decoding the pixels.
pub fn image_header(path: &Path) -> Result<((u32, u32), image::ColorType), BopError> {
    let dec = image::ImageReader::open(path)
        .map_err(|e| BopError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| BopError::io(path, e))?
        .into_decoder()
        .map_err(|e| img_err(path, format!("unreadable image header: {e}")))?;
    Ok((dec.dimensions(), dec.color_type()))
}

fn decode(path: &Path) -> Result<DynamicImage, BopError> {
    let bytes = std::fs::read(path).map_err(|e| BopError::io(path, e))?;
    image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| BopError::io(path, e))?
        .decode()
        .map_err(|e| {
            img_err(
                path,
                format!("cannot decode image (truncated or corrupt?): {e}"),
            )
        })
}

/// Reads an RGB image (PNG or JPEG, 8 bits per channel). Grayscale and RGBA images are converted
/// (alpha dropped). With `expected = Some((width, height))` another size is an error.
pub fn read_rgb(path: &Path, expected: Option<(u32, u32)>) -> Result<RgbImage, BopError> {
    let img = decode(path)?;
    check_size(path, (img.width(), img.height()), expected)?;
    match img {
        DynamicImage::ImageRgb8(i) => Ok(i),
        DynamicImage::ImageLuma8(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageRgba8(_) => Ok(img.to_rgb8()),
        other => Err(img_err(
            path,
            format!(
                "RGB image must have 8 bits per channel, found {:?}",
                other.color()
            ),
        )),
    }
}

/// Reads a 16-bit grayscale depth PNG into planar depth in **metres**:
/// `z = value · depth_scale · 1e-3` (0 stays 0, no reading). Any other bit depth is an error.
pub fn read_depth(
    path: &Path,
    depth_scale: f64,
    expected: Option<(u32, u32)>,
) -> Result<DepthMap, BopError> {
    if !(depth_scale.is_finite() && depth_scale > 0.0) {
        return Err(img_err(path, format!("invalid depth_scale {depth_scale}")));
    }
    let img = decode(path)?;
    check_size(path, (img.width(), img.height()), expected)?;
    let DynamicImage::ImageLuma16(buf) = img else {
        return Err(img_err(
            path,
            format!(
                "depth must be a 16-bit grayscale PNG, found {:?}",
                img.color()
            ),
        ));
    };
    let s = depth_scale * 1e-3;
    Ok(DepthMap {
        width: buf.width(),
        height: buf.height(),
        data: buf
            .as_raw()
            .iter()
            .map(|&v| (v as f64 * s) as f32)
            .collect(),
    })
}

/// Reads an 8-bit mask. Any non-zero value counts as inside: the result holds only 0 and 255.
/// Use [`mask_value_counts`] on the raw file to check it really had only 0 and 255.
pub fn read_mask(path: &Path, expected: Option<(u32, u32)>) -> Result<GrayImage, BopError> {
    let mut m = read_mask_raw(path, expected)?;
    for p in m.iter_mut() {
        if *p != 0 {
            *p = 255;
        }
    }
    Ok(m)
}

/// Reads an 8-bit mask with its values untouched (8-bit gray, or gray + alpha with alpha dropped).
pub fn read_mask_raw(path: &Path, expected: Option<(u32, u32)>) -> Result<GrayImage, BopError> {
    let img = decode(path)?;
    check_size(path, (img.width(), img.height()), expected)?;
    match img {
        DynamicImage::ImageLuma8(m) => Ok(m),
        DynamicImage::ImageLumaA8(_) => Ok(img.to_luma8()),
        other => Err(img_err(
            path,
            format!(
                "mask must be an 8-bit grayscale PNG, found {:?}",
                other.color()
            ),
        )),
    }
}

/// Counts of (0, 255, other) values in a raw mask.
pub fn mask_value_counts(m: &GrayImage) -> (usize, usize, usize) {
    let (mut z, mut f, mut o) = (0, 0, 0);
    for &p in m.as_raw() {
        match p {
            0 => z += 1,
            255 => f += 1,
            _ => o += 1,
        }
    }
    (z, f, o)
}

fn encode_png<P, C>(path: &Path, img: &ImageBuffer<P, C>) -> Result<Vec<u8>, BopError>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut buf = Vec::new();
    img.write_with_encoder(image::codecs::png::PngEncoder::new(&mut buf))
        .map_err(|e| img_err(path, format!("PNG encoding failed: {e}")))?;
    Ok(buf)
}

fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), BopError> {
    crate::io::write_atomic(path, bytes).map_err(|e| BopError::io(path, e))
}

/// Writes an RGB image as PNG, atomically.
pub fn write_rgb_png(path: &Path, img: &RgbImage) -> Result<(), BopError> {
    write_bytes(path, &encode_png(path, img)?)
}

/// Writes an RGB image as JPEG with `quality` (1..=100; BlenderProc uses 95), atomically.
pub fn write_rgb_jpeg(path: &Path, img: &RgbImage, quality: u8) -> Result<(), BopError> {
    if !(1..=100).contains(&quality) {
        return Err(img_err(
            path,
            format!("JPEG quality must be 1..=100, got {quality}"),
        ));
    }
    let mut buf = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, quality)
        .encode_image(img)
        .map_err(|e| img_err(path, format!("JPEG encoding failed: {e}")))?;
    write_bytes(path, &buf)
}

/// Writes an RGB image in `format`, atomically. The caller picks the extension
/// ([`RgbFormat::extension`]).
pub fn write_rgb(path: &Path, img: &RgbImage, format: RgbFormat) -> Result<(), BopError> {
    match format {
        RgbFormat::Png => write_rgb_png(path, img),
        RgbFormat::Jpeg(q) => write_rgb_jpeg(path, img, q),
    }
}

/// Converts depth in metres to 16-bit BOP units: `round(z_mm / depth_scale)`, clamped at 65535;
/// non-finite and negative values become 0 (no reading).
pub fn depth_to_u16(depth: &DepthMap, depth_scale: f64) -> (Vec<u16>, DepthWriteStats) {
    let mut stats = DepthWriteStats::default();
    let k = 1e3 / depth_scale;
    let data = depth
        .data
        .iter()
        .map(|&z| {
            let z = z as f64;
            if !z.is_finite() || z < 0.0 {
                stats.invalid += 1;
                return 0;
            }
            let v = (z * k).round();
            if v > 65535.0 {
                stats.clamped += 1;
                65535
            } else {
                v as u16
            }
        })
        .collect();
    (data, stats)
}

/// Writes depth (metres) as a 16-bit PNG with `depth_scale` mm per unit, atomically. Returns how
/// many pixels were clamped or invalid, and warns (`tracing`) when any were clamped.
pub fn write_depth(
    path: &Path,
    depth: &DepthMap,
    depth_scale: f64,
) -> Result<DepthWriteStats, BopError> {
    if !(depth_scale.is_finite() && depth_scale > 0.0) {
        return Err(img_err(path, format!("invalid depth_scale {depth_scale}")));
    }
    if depth.data.len() != depth.width as usize * depth.height as usize {
        return Err(img_err(
            path,
            "depth map data length does not match its size",
        ));
    }
    let (data, stats) = depth_to_u16(depth, depth_scale);
    let buf: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_raw(depth.width, depth.height, data)
            .ok_or_else(|| img_err(path, "depth buffer size mismatch"))?;
    write_bytes(path, &encode_png(path, &buf)?)?;
    if stats.clamped > 0 {
        tracing::warn!(
            file = %path.display(),
            "{} depth pixels exceeded 65535 units (depth_scale {depth_scale} mm) and were clamped",
            stats.clamped
        );
    }
    Ok(stats)
}

/// Writes an 8-bit mask PNG (values should be 0 and 255), atomically.
pub fn write_mask(path: &Path, mask: &GrayImage) -> Result<(), BopError> {
    write_bytes(path, &encode_png(path, mask)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_rgb(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([
                (x * 7 % 256) as u8,
                (y * 13 % 256) as u8,
                ((x + y) * 3 % 256) as u8,
            ])
        })
    }

    #[test]
    fn rgb_png_exact_and_jpeg_approximate() {
        let d = tempfile::tempdir().unwrap();
        let img = test_rgb(32, 24);
        let p = d.path().join("rgb/000001.png");
        write_rgb(&p, &img, RgbFormat::Png).unwrap();
        assert_eq!(read_rgb(&p, Some((32, 24))).unwrap(), img);

        // A smooth image so that JPEG's error is small.
        let smooth = RgbImage::from_fn(32, 24, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5) as u8, 128])
        });
        let p = d.path().join("rgb/000001.jpg");
        write_rgb(&p, &smooth, RgbFormat::default()).unwrap();
        let back = read_rgb(&p, Some((32, 24))).unwrap();
        let mean_abs: f64 = back
            .as_raw()
            .iter()
            .zip(smooth.as_raw())
            .map(|(a, b)| (*a as f64 - *b as f64).abs())
            .sum::<f64>()
            / back.as_raw().len() as f64;
        assert!(mean_abs < 3.0, "mean abs error {mean_abs}");
        assert!(write_rgb_jpeg(&p, &smooth, 0).is_err());
    }

    #[test]
    fn gray_and_rgba_are_converted() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("g.png");
        let g = GrayImage::from_fn(5, 4, |x, _| Luma([(x * 50) as u8]));
        write_mask(&p, &g).unwrap();
        let rgb = read_rgb(&p, None).unwrap();
        assert_eq!(rgb.get_pixel(2, 1).0, [100, 100, 100]);
        let p = d.path().join("a.png");
        let a = image::RgbaImage::from_pixel(3, 3, image::Rgba([1, 2, 3, 4]));
        a.save(&p).unwrap();
        assert_eq!(read_rgb(&p, None).unwrap().get_pixel(0, 0).0, [1, 2, 3]);
    }

    #[test]
    fn depth_round_trip_exact_to_depth_scale() {
        let d = tempfile::tempdir().unwrap();
        for scale in [0.1, 1.0] {
            let mut dm = DepthMap::zeros(7, 5);
            for (i, z) in dm.data.iter_mut().enumerate() {
                *z = 0.3 + i as f32 * 0.0123;
            }
            dm.data[0] = 0.0;
            dm.data[1] = f32::NAN;
            dm.data[2] = -1.0;
            dm.data[3] = 1e4; // beyond 65535 units
            let p = d.path().join(format!("depth_{scale}.png"));
            let stats = write_depth(&p, &dm, scale).unwrap();
            assert_eq!(
                stats,
                DepthWriteStats {
                    clamped: 1,
                    invalid: 2
                }
            );
            let back = read_depth(&p, scale, Some((7, 5))).unwrap();
            assert_eq!(back.data[0..3], [0.0, 0.0, 0.0]);
            assert!((back.data[3] as f64 - 65535.0 * scale * 1e-3).abs() < 1e-5);
            for i in 4..dm.data.len() {
                let err = (back.data[i] as f64 - dm.data[i] as f64).abs();
                // Half a unit of quantisation, plus f32 rounding.
                assert!(err <= 0.5 * scale * 1e-3 + 1e-6, "{i}: {err}");
            }
            // Exact: the stored units come back as the same units.
            let (u1, _) = depth_to_u16(&back, scale);
            let (u0, _) = depth_to_u16(&dm, scale);
            assert_eq!(u1[3..], u0[3..]);
        }
    }

    #[test]
    fn masks_round_trip_and_normalise() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("mask/000000_000001.png");
        let mut m = GrayImage::new(6, 4);
        m.put_pixel(1, 1, Luma([255]));
        m.put_pixel(2, 1, Luma([7]));
        write_mask(&p, &m).unwrap();
        let raw = read_mask_raw(&p, Some((6, 4))).unwrap();
        assert_eq!(raw, m);
        assert_eq!(mask_value_counts(&raw), (22, 1, 1));
        let norm = read_mask(&p, Some((6, 4))).unwrap();
        assert_eq!(norm.get_pixel(2, 1).0, [255]);
        assert_eq!(mask_value_counts(&norm), (22, 2, 0));
    }

    #[test]
    fn bad_images_name_the_file() {
        let d = tempfile::tempdir().unwrap();
        // Truncated PNG.
        let p = d.path().join("000003.png");
        write_rgb_png(&p, &test_rgb(40, 30)).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_rgb(&p, None).unwrap_err().to_string();
        assert!(e.contains("000003.png") && e.contains("decode"), "{e}");
        // 8-bit depth PNG.
        let p = d.path().join("depth8.png");
        write_mask(&p, &GrayImage::new(4, 4)).unwrap();
        let e = read_depth(&p, 1.0, None).unwrap_err().to_string();
        assert!(e.contains("depth8.png") && e.contains("16-bit"), "{e}");
        // Wrong-size mask.
        let p = d.path().join("000000_000000.png");
        write_mask(&p, &GrayImage::new(4, 3)).unwrap();
        let e = read_mask(&p, Some((640, 480))).unwrap_err().to_string();
        assert!(
            e.contains("000000_000000.png") && e.contains("4x3") && e.contains("640x480"),
            "{e}"
        );
        // Missing file.
        let e = read_mask(&d.path().join("missing.png"), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.png"), "{e}");
        // A 16-bit image is not a mask.
        let p = d.path().join("m16.png");
        write_depth(&p, &DepthMap::zeros(2, 2), 1.0).unwrap();
        assert!(read_mask(&p, None)
            .unwrap_err()
            .to_string()
            .contains("8-bit"));
    }
}
