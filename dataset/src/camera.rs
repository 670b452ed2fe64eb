//! Pinhole cameras: intrinsics from a BOP `cam_K`, projection, back-projection, and turning a
//! (masked) depth image into a point cloud.
//!
//! Conventions: OpenCV axes (x right, y down, z forward), depth is **planar z in metres** (not
//! ray distance), and pixel `(u, v)` has its centre at the integer coordinates `(u, v)`, as in
//! OpenCV and the BOP toolkit's renderer: the pixel in column `u`, row `v` covers
//! `[u − 0.5, u + 0.5) × [v − 0.5, v + 0.5)`.
//!
//! This module never reads files; [`crate::bop`] does that.

use glam::{DVec2, DVec3, Vec3};

/// Errors of camera construction and depth conversion.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum CameraError {
    /// An intrinsic is not finite, or a focal length is not positive.
    #[error("invalid intrinsics: {0}")]
    Invalid(String),
    /// An image does not have the camera's size.
    #[error("image is {got_w}×{got_h} but the camera is {want_w}×{want_h}")]
    SizeMismatch {
        /// Width of the image given.
        got_w: u32,
        /// Height of the image given.
        got_h: u32,
        /// Camera width.
        want_w: u32,
        /// Camera height.
        want_h: u32,
    },
}

/// Pinhole intrinsics in pixels, with the image size. No skew and no distortion (BOP has none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Intrinsics from values, validated (finite, positive focal lengths, non-zero size).
    pub fn new(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    ) -> Result<Self, CameraError> {
        let k = Self {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
        };
        k.validate()?;
        Ok(k)
    }

    /// Intrinsics from a BOP `cam_K` (row-major 3×3: `[fx, 0, cx, 0, fy, cy, 0, 0, 1]`) and the
    /// image size. A non-zero skew entry is rejected, since BOP and every consumer here assume none.
    pub fn from_cam_k(k: &[f64; 9], width: u32, height: u32) -> Result<Self, CameraError> {
        if k[1].abs() > 1e-9 || k[3].abs() > 1e-9 || k[6].abs() > 1e-9 || k[7].abs() > 1e-9 {
            return Err(CameraError::Invalid(format!(
                "cam_K has skew or a non-standard layout: {k:?}"
            )));
        }
        if (k[8] - 1.0).abs() > 1e-9 {
            return Err(CameraError::Invalid(format!(
                "cam_K[8] must be 1, got {}",
                k[8]
            )));
        }
        Self::new(k[0], k[4], k[2], k[5], width, height)
    }

    /// The BOP `cam_K`, row-major.
    pub fn to_cam_k(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    fn validate(&self) -> Result<(), CameraError> {
        for (name, v) in [
            ("fx", self.fx),
            ("fy", self.fy),
            ("cx", self.cx),
            ("cy", self.cy),
        ] {
            if !v.is_finite() {
                return Err(CameraError::Invalid(format!("{name} is not finite")));
            }
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(CameraError::Invalid(format!(
                "focal lengths must be positive (fx {}, fy {})",
                self.fx, self.fy
            )));
        }
        if self.width == 0 || self.height == 0 {
            return Err(CameraError::Invalid("image size must be non-zero".into()));
        }
        Ok(())
    }

    /// Projects a camera-frame point (metres) to pixel coordinates. `None` when z ≤ 0.
    pub fn project(&self, p: DVec3) -> Option<DVec2> {
        if p.z <= 0.0 || !p.is_finite() {
            return None;
        }
        Some(DVec2::new(
            self.fx * p.x / p.z + self.cx,
            self.fy * p.y / p.z + self.cy,
        ))
    }

    /// The camera-frame point (metres) seen at pixel `(u, v)` with planar depth `z` (metres).
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> DVec3 {
        DVec3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    /// The factor that turns planar depth at pixel `(u, v)` into distance from the camera centre:
    /// `distance = z · ray_length_factor(u, v)`.
    pub fn ray_length_factor(&self, u: f64, v: f64) -> f64 {
        let x = (u - self.cx) / self.fx;
        let y = (v - self.cy) / self.fy;
        (1.0 + x * x + y * y).sqrt()
    }

    /// True when the pixel `(u, v)` (integer coordinates) lies inside the image.
    pub fn contains(&self, u: i64, v: i64) -> bool {
        u >= 0 && v >= 0 && (u as u64) < self.width as u64 && (v as u64) < self.height as u64
    }
}

/// A depth image: planar z in metres, row-major, 0 where there is no reading.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width × height` values, row-major, metres; 0 means no reading.
    pub data: Vec<f32>,
}

impl DepthMap {
    /// A depth map with no readings.
    pub fn zeros(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width as usize * height as usize],
        }
    }

    /// Depth at `(u, v)` in metres (0 = no reading).
    #[inline]
    pub fn get(&self, u: u32, v: u32) -> f32 {
        self.data[v as usize * self.width as usize + u as usize]
    }

    /// Sets the depth at `(u, v)` in metres.
    #[inline]
    pub fn set(&mut self, u: u32, v: u32, z: f32) {
        let w = self.width as usize;
        self.data[v as usize * w + u as usize] = z;
    }

    /// Number of pixels with a reading (finite and > 0).
    pub fn valid_count(&self) -> usize {
        self.data
            .iter()
            .filter(|z| z.is_finite() && **z > 0.0)
            .count()
    }
}

/// One back-projected depth pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudPoint {
    /// Pixel column.
    pub u: u32,
    /// Pixel row.
    pub v: u32,
    /// Camera-frame position in metres.
    pub p: Vec3,
}

/// Back-projects every pixel with a reading (finite, > 0) into a camera-frame point cloud, in
/// row-major pixel order. With `mask`, only pixels whose mask value is non-zero are used.
/// Both images must have the camera's size.
pub fn depth_to_points(
    k: &Intrinsics,
    depth: &DepthMap,
    mask: Option<&image::GrayImage>,
) -> Result<Vec<CloudPoint>, CameraError> {
    if depth.width != k.width || depth.height != k.height {
        return Err(CameraError::SizeMismatch {
            got_w: depth.width,
            got_h: depth.height,
            want_w: k.width,
            want_h: k.height,
        });
    }
    if let Some(m) = mask {
        if m.width() != k.width || m.height() != k.height {
            return Err(CameraError::SizeMismatch {
                got_w: m.width(),
                got_h: m.height(),
                want_w: k.width,
                want_h: k.height,
            });
        }
    }
    let mut out = Vec::new();
    for v in 0..depth.height {
        for u in 0..depth.width {
            if let Some(m) = mask {
                if m.get_pixel(u, v)[0] == 0 {
                    continue;
                }
            }
            let z = depth.get(u, v);
            if !(z.is_finite() && z > 0.0) {
                continue;
            }
            let p = k.back_project(u as f64, v as f64, z as f64).as_vec3();
            out.push(CloudPoint { u, v, p });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn lm_k() -> Intrinsics {
        Intrinsics::from_cam_k(
            &[
                572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0,
            ],
            640,
            480,
        )
        .unwrap()
    }

    proptest! {
        #[test]
        fn project_back_project_round_trip(x in -0.5f64..0.5, y in -0.5f64..0.5, z in 0.1f64..3.0) {
            let k = lm_k();
            let p = DVec3::new(x, y, z);
            let uv = k.project(p).unwrap();
            let back = k.back_project(uv.x, uv.y, z);
            prop_assert!((back - p).length() < 1e-12);
            let dist = z * k.ray_length_factor(uv.x, uv.y);
            prop_assert!((dist - p.length()).abs() < 1e-12);
        }
    }

    #[test]
    fn cam_k_round_trip_and_validation() {
        let k = lm_k();
        assert_eq!(Intrinsics::from_cam_k(&k.to_cam_k(), 640, 480).unwrap(), k);
        assert!(
            Intrinsics::from_cam_k(&[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0], 4, 4).is_err()
        );
        assert!(
            Intrinsics::from_cam_k(&[1.0, 0.5, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0], 4, 4).is_err()
        );
        assert!(Intrinsics::new(f64::NAN, 1.0, 1.0, 1.0, 4, 4).is_err());
        assert!(k.project(DVec3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn masked_cloud() {
        let k = Intrinsics::new(100.0, 100.0, 1.5, 1.0, 4, 3).unwrap();
        let mut d = DepthMap::zeros(4, 3);
        d.set(1, 1, 2.0);
        d.set(2, 1, 1.0);
        d.set(3, 2, f32::NAN);
        let all = depth_to_points(&k, &d, None).unwrap();
        assert_eq!(all.len(), 2);
        assert_eq!(all[0].p, Vec3::new(-0.01, 0.0, 2.0));
        let mut m = image::GrayImage::new(4, 3);
        m.put_pixel(2, 1, image::Luma([255]));
        let masked = depth_to_points(&k, &d, Some(&m)).unwrap();
        assert_eq!(masked.len(), 1);
        assert_eq!((masked[0].u, masked[0].v), (2, 1));
        let wrong = image::GrayImage::new(3, 3);
        assert!(matches!(
            depth_to_points(&k, &d, Some(&wrong)),
            Err(CameraError::SizeMismatch { .. })
        ));
    }
}
