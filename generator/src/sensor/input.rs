//! What a frame gives the sensor models: [`SensorInput`], the clean render (depth, optional
//! normals and RGB) validated against the camera's size, with the viewing-ray geometry the
//! models derive from it (incidence angles and their cosines, per pixel or per row), and
//! [`SensorError`] for inputs of the wrong size. Nothing here draws random numbers or changes
//! a depth map.

use bico_dataset::{DepthMap, Intrinsics};
use glam::Vec3;
use image::RgbImage;

/// Errors building a [`SensorInput`]: an image whose size differs from the camera's.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SensorError {
    /// `what` ("clean_depth", "normals", "rgb") has `got` pixels where the camera has `want`.
    #[error("sensor input {what}: {got} pixels, camera has {want}")]
    SizeMismatch {
        /// Which input.
        what: &'static str,
        /// Pixel count found.
        got: usize,
        /// Pixel count of the camera (`width × height`).
        want: usize,
    },
}

/// What a sensor model may look at: the clean render, validated to share the camera's size.
#[derive(Debug, Clone, Copy)]
pub struct SensorInput<'a> {
    clean_depth: &'a DepthMap,
    normals: Option<&'a [Vec3]>,
    rgb: Option<&'a RgbImage>,
    camera: &'a Intrinsics,
}

impl<'a> SensorInput<'a> {
    /// Clean planar depth (metres, 0 = no reading) seen through `camera`; the depth map must be
    /// `camera.width × camera.height`.
    pub fn new(clean_depth: &'a DepthMap, camera: &'a Intrinsics) -> Result<Self, SensorError> {
        let want = camera.width as usize * camera.height as usize;
        if clean_depth.width != camera.width
            || clean_depth.height != camera.height
            || clean_depth.data.len() != want
        {
            return Err(SensorError::SizeMismatch {
                what: "clean_depth",
                got: clean_depth.data.len(),
                want,
            });
        }
        Ok(Self {
            clean_depth,
            normals: None,
            rgb: None,
            camera,
        })
    }

    /// Adds camera-frame unit normals, one per pixel, row-major (zero vector = background), as
    /// in [`crate::render::Frame::normals`].
    pub fn with_normals(mut self, normals: &'a [Vec3]) -> Result<Self, SensorError> {
        let want = self.pixel_count();
        if normals.len() != want {
            return Err(SensorError::SizeMismatch {
                what: "normals",
                got: normals.len(),
                want,
            });
        }
        self.normals = Some(normals);
        Ok(self)
    }

    /// Adds the rendered 8-bit sRGB image (used by dark-surface dropout).
    pub fn with_rgb(mut self, rgb: &'a RgbImage) -> Result<Self, SensorError> {
        let want = self.pixel_count();
        let got = rgb.width() as usize * rgb.height() as usize;
        if rgb.width() != self.camera.width || rgb.height() != self.camera.height {
            return Err(SensorError::SizeMismatch {
                what: "rgb",
                got,
                want,
            });
        }
        self.rgb = Some(rgb);
        Ok(self)
    }

    /// The clean depth (planar z, metres, 0 = no reading).
    pub fn clean_depth(&self) -> &'a DepthMap {
        self.clean_depth
    }

    /// Camera-frame unit normals per pixel, if given.
    pub fn normals(&self) -> Option<&'a [Vec3]> {
        self.normals
    }

    /// The clean RGB image, if given.
    pub fn rgb(&self) -> Option<&'a RgbImage> {
        self.rgb
    }

    /// The camera intrinsics.
    pub fn camera(&self) -> &'a Intrinsics {
        self.camera
    }

    /// `width × height`.
    pub fn pixel_count(&self) -> usize {
        self.camera.width as usize * self.camera.height as usize
    }

    /// True when `depth` has this input's size (models leave other sizes untouched).
    pub fn matches(&self, depth: &DepthMap) -> bool {
        depth.width == self.camera.width
            && depth.height == self.camera.height
            && depth.data.len() == self.pixel_count()
    }

    /// Angle θ (radians, in `[0, π/2]`) between the clean surface normal at pixel `(u, v)` and
    /// the viewing ray through the pixel centre. Without normals, or for a zero normal
    /// (background), θ = 0 (fronto-parallel) is assumed.
    pub fn incidence_angle(&self, u: u32, v: u32) -> f32 {
        let Some(normals) = self.normals else {
            return 0.0;
        };
        let n = normals[v as usize * self.camera.width as usize + u as usize];
        let rx = ((u as f64 - self.camera.cx) / self.camera.fx) as f32;
        let ry = ((v as f64 - self.camera.cy) / self.camera.fy) as f32;
        angle_to_ray(n, rx, ry)
    }

    /// [`Self::incidence_angle`] of every pixel, row-major (all 0 without normals).
    pub fn incidence_angles(&self) -> Vec<f32> {
        match self.cos_incidences() {
            Some(c) => c.into_iter().map(f32::acos).collect(),
            None => vec![0.0; self.pixel_count()],
        }
    }

    /// cos θ of every pixel (1 for a zero normal), row-major; `None` without normals.
    pub(crate) fn cos_incidences(&self) -> Option<Vec<f32>> {
        use rayon::prelude::*;
        self.normals?;
        let w = self.camera.width as usize;
        let mut out = vec![0.0f32; self.pixel_count()];
        out.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(v, row)| self.cos_incidence_row(v, row));
        Some(out)
    }

    /// The viewing-ray coordinates `(x/z, y/z)` of pixel centre `(u, v)`.
    /// (Multiplies by 1/f, which loops hoist; within an ulp of [`Self::incidence_angle`]'s
    /// division.)
    #[inline(always)]
    pub(crate) fn ray_at(&self, u: usize, v: usize) -> (f32, f32) {
        let rx = ((u as f64 - self.camera.cx) * (1.0 / self.camera.fx)) as f32;
        let ry = ((v as f64 - self.camera.cy) * (1.0 / self.camera.fy)) as f32;
        (rx, ry)
    }

    /// cos θ of every pixel of row `v` into `out` (`width` values; all 1 without normals or
    /// for a zero normal).
    #[inline(always)]
    pub(crate) fn cos_incidence_row(&self, v: usize, out: &mut [f32]) {
        let w = self.camera.width as usize;
        let Some(normals) = self.normals else {
            out.fill(1.0);
            return;
        };
        let row = &normals[v * w..(v + 1) * w];
        let (_, ry) = self.ray_at(0, v);
        // Two loops that vectorise: the rays' x/z (as `ray_at` computes them), then the cosines.
        let (cx, inv_fx) = (self.camera.cx, 1.0 / self.camera.fx);
        for (u, c) in out.iter_mut().enumerate() {
            // Through i32: an i32 → f64 conversion vectorises, a usize → f64 one does not.
            *c = (((u as i32) as f64 - cx) * inv_fx) as f32;
        }
        for (c, n) in out.iter_mut().zip(row) {
            *c = cos_to_ray(*n, *c, ry);
        }
    }
}

/// |cos| of the angle between `n` and the ray `(rx, ry, 1)`, in `[0, 1]`; 1 for a zero or
/// non-finite normal. Branch-free (a select), so row loops vectorise.
#[inline(always)]
fn cos_to_ray(n: Vec3, rx: f32, ry: f32) -> f32 {
    let ray = Vec3::new(rx, ry, 1.0);
    let nn = n.length_squared() * ray.length_squared();
    let c = (n.dot(ray).abs() / nn.sqrt()).min(1.0);
    if nn > 1e-24 && nn.is_finite() {
        c
    } else {
        1.0
    }
}

/// acos on `[0, 1]`, Abramowitz & Stegun 4.4.45 (absolute error below 1e-4 rad): for noise
/// standard deviations, where the exact libm call would dominate the cost.
#[inline]
pub(crate) fn fast_acos(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    (1.0 - x).sqrt() * (1.570_728_8 + x * (-0.212_114_4 + x * (0.074_261 - 0.018_729_3 * x)))
}

/// Angle between `n` and the ray `(rx, ry, 1)`, radians in `[0, π/2]`; 0 for a zero or
/// non-finite normal.
#[inline]
fn angle_to_ray(n: Vec3, rx: f32, ry: f32) -> f32 {
    cos_to_ray(n, rx, ry).acos()
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;

    #[test]
    fn input_sizes_are_checked() {
        let k = camera(8, 6);
        let d = plane(8, 5, 1.0);
        assert!(matches!(
            SensorInput::new(&d, &k),
            Err(SensorError::SizeMismatch {
                what: "clean_depth",
                ..
            })
        ));
        let d = plane(8, 6, 1.0);
        let n = facing(8, 5);
        assert!(SensorInput::new(&d, &k).unwrap().with_normals(&n).is_err());
        let rgb = RgbImage::new(6, 8);
        assert!(SensorInput::new(&d, &k).unwrap().with_rgb(&rgb).is_err());
    }

    #[test]
    fn incidence_angle_uses_the_pixel_ray() {
        let k = camera(64, 48);
        let d = plane(64, 48, 1.0);
        // Normal pointing back along the ray of pixel (0, 0): θ = 0 there, not at the centre.
        let ray = Vec3::new(
            ((0.0 - k.cx) / k.fx) as f32,
            ((0.0 - k.cy) / k.fy) as f32,
            1.0,
        );
        let n = vec![-ray.normalize(); 64 * 48];
        let input = SensorInput::new(&d, &k).unwrap().with_normals(&n).unwrap();
        assert!(input.incidence_angle(0, 0) < 1e-3);
        let centre = input.incidence_angle(32, 24);
        let expect = (ray.normalize().dot(Vec3::Z)).acos();
        assert!((centre - expect).abs() < 0.02, "{centre} vs {expect}");
        let without = SensorInput::new(&d, &k).unwrap();
        assert_eq!(without.incidence_angle(0, 0), 0.0);
    }

    #[test]
    fn fast_acos_is_within_1e_4_rad() {
        for i in 0..=10_000 {
            let x = i as f32 / 10_000.0;
            assert!((fast_acos(x) - x.acos()).abs() < 1e-4, "{x}");
        }
    }
}
