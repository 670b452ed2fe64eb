//! Visibility of each instance in a rendered frame, three ways, all recorded:
//! 1. **exact**: the visible mask is the instance's pixels in the id buffer (intersected with its
//!    amodal silhouette), so visible masks never overlap; `scene_gt_info` values follow BOP's
//!    `calc_gt_info` rules with this mask as the visible one;
//! 2. **BOP δ-test** ("bop19" mode): a silhouette pixel is visible when its distance is within δ
//!    of the depth image's distance, or the depth image has no reading there — bit-compatible
//!    with the toolkit, overlaps and all;
//! 3. **surface points**: the fraction of area-uniform surface samples facing the camera that
//!    project inside the image and pass a z-test against the clean depth within δ (a pixel with
//!    no depth passes: nothing is in front there).
//!
//! Box format (BOP): `[x_min, y_min, x_max − x_min, y_max − y_min]` with inclusive pixel indices;
//! `[-1, -1, -1, -1]` for both boxes when no pixel is visible. `bbox_obj` comes from the
//! enlarged canvas and is not clipped. This module never renders: it reads a [`Frame`] and the
//! [`Silhouette`]s of the same scene.

use crate::render::{Frame, RenderScene, Silhouette};
use bico_dataset::{DepthMap, Intrinsics, Mesh};
use glam::{DVec3, Vec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Errors of visibility computation.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum VisibilityError {
    /// Two inputs disagree in size or count.
    #[error("mismatch: {0}")]
    Mismatch(String),
    /// An option is unusable.
    #[error("bad option {name}: {reason}")]
    BadOption {
        /// The option's name.
        name: &'static str,
        /// Why.
        reason: String,
    },
}

/// BOP `scene_gt_info` values of one instance (pixels; boxes in image coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtInfoValues {
    /// Amodal box from the enlarged canvas, unclipped; `[-1; 4]` when nothing is visible.
    pub bbox_obj: [i64; 4],
    /// Box of the visible mask; `[-1; 4]` when nothing is visible.
    pub bbox_visib: [i64; 4],
    /// Silhouette pixels on the enlarged canvas (truncated part included).
    pub px_count_all: u64,
    /// In-image silhouette pixels where the depth image has a reading (> 0).
    pub px_count_valid: u64,
    /// Visible pixels.
    pub px_count_visib: u64,
    /// `px_count_visib / px_count_all`, 0 when `px_count_all` is 0.
    pub visib_fract: f64,
}

/// Options of [`compute_visibility`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisibilityOptions {
    /// δ of the BOP test and of the surface-point z-test, metres (BOP default 15 mm; 5 mm for
    /// ITODD).
    pub delta: f32,
    /// Surface samples per instance (0 disables the surface measure).
    pub surface_samples: usize,
    /// Seed of the surface sampling (each instance derives its own stream from it).
    pub seed: u64,
}

impl Default for VisibilityOptions {
    fn default() -> Self {
        Self {
            delta: 0.015,
            surface_samples: 2000,
            seed: 0,
        }
    }
}

/// The surface-point occlusion measure of one instance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceVisibility {
    /// Samples drawn on the whole surface.
    pub samples: usize,
    /// Samples whose face looks towards the camera (inside the image or not).
    pub front_facing: usize,
    /// Samples that face the camera, project inside the image and pass the z-test.
    pub visible: usize,
    /// `visible / front_facing` (0 when nothing faces the camera): 1 for an unoccluded,
    /// untruncated object.
    pub visib_fract: f64,
}

/// All visibility results of one instance.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceVisibility {
    /// Position of the object in the scene.
    pub object: usize,
    /// Its instance id.
    pub instance_id: u32,
    /// In-image amodal mask (255 inside), BOP `mask/`.
    pub mask: image::GrayImage,
    /// Exact visible mask from the id buffer (255 visible), no overlaps between instances.
    pub mask_visib: image::GrayImage,
    /// `scene_gt_info` with the exact visible mask.
    pub gt_info: GtInfoValues,
    /// The BOP δ-test visible mask ("bop19").
    pub mask_visib_bop: image::GrayImage,
    /// `scene_gt_info` as `calc_gt_info.py` computes it ("bop19", δ).
    pub gt_info_bop: GtInfoValues,
    /// The surface-point measure (`None` when `surface_samples` is 0).
    pub surface: Option<SurfaceVisibility>,
}

/// Visibility of every instance of `scene`.
///
/// - `frame`: the clean render of the scene (its id buffer and depth).
/// - `silhouettes`: `render_silhouettes(scene, 3)` of the same scene, in scene order.
/// - `depth`: the depth image the counts refer to (BOP computes them on the dataset's depth
///   image; pass `&frame.depth` for the clean depth): `px_count_valid` and the δ-test use it.
/// - `meshes`: the meshes the scene's `mesh_index` refers to (for surface sampling).
pub fn compute_visibility(
    scene: &RenderScene,
    meshes: &[Mesh],
    frame: &Frame,
    silhouettes: &[Silhouette],
    depth: &DepthMap,
    opts: &VisibilityOptions,
) -> Result<Vec<InstanceVisibility>, VisibilityError> {
    let k = &scene.camera;
    let (w, h) = (k.width, k.height);
    let n = w as usize * h as usize;
    if frame.instance.len() != n || frame.depth.data.len() != n || depth.data.len() != n {
        return Err(VisibilityError::Mismatch(format!(
            "frame or depth image is not {w}×{h}"
        )));
    }
    if silhouettes.len() != scene.objects.len() {
        return Err(VisibilityError::Mismatch(format!(
            "{} silhouettes for {} objects",
            silhouettes.len(),
            scene.objects.len()
        )));
    }
    if !(opts.delta.is_finite() && opts.delta >= 0.0) {
        return Err(VisibilityError::BadOption {
            name: "delta",
            reason: format!("must be finite and ≥ 0, got {}", opts.delta),
        });
    }
    let mut out = Vec::with_capacity(silhouettes.len());
    for (i, sil) in silhouettes.iter().enumerate() {
        let obj = &scene.objects[i];
        let [wx0, wy0, ww, wh] = sil.window;
        if sil.image_size != [w, h]
            || wx0 as u64 + ww as u64 > w as u64
            || wy0 as u64 + wh as u64 > h as u64
            || sil.depth.data.len() != ww as usize * wh as usize
        {
            return Err(VisibilityError::Mismatch(format!(
                "silhouette {i} is not of a {w}×{h} image or its window is inconsistent"
            )));
        }
        let mut mask = vec![0u8; n];
        let mut vis = vec![0u8; n];
        let mut vis_bop = vec![0u8; n];
        let mut valid = 0u64;
        // Every in-image silhouette pixel lies in the canvas box clipped to the image and in
        // the silhouette's window: only their intersection is scanned (the result is the same
        // as scanning the whole image).
        let window = in_image_box(sil.bbox, w, h).and_then(|[x0, y0, x1, y1]| {
            let (wx0, wy0) = (wx0 as usize, wy0 as usize);
            let (wx1, wy1) = (wx0 + ww as usize, wy0 + wh as usize);
            let b = [
                x0.max(wx0),
                y0.max(wy0),
                x1.min(wx1.max(1) - 1),
                y1.min(wy1.max(1) - 1),
            ];
            (ww > 0 && wh > 0 && b[0] <= b[2] && b[1] <= b[3]).then_some(b)
        });
        if let Some([x0, y0, x1, y1]) = window {
            for y in y0..=y1 {
                let srow = &sil.depth.data[(y - wy0 as usize) * ww as usize..][..ww as usize];
                for x in x0..=x1 {
                    let p = y * w as usize + x;
                    let zs = srow[x - wx0 as usize];
                    if zs <= 0.0 {
                        continue;
                    }
                    mask[p] = 255;
                    let zt = depth.data[p];
                    let has = zt.is_finite() && zt > 0.0;
                    if has {
                        valid += 1;
                    }
                    if frame.instance[p] == obj.instance_id {
                        vis[p] = 255;
                    }
                    // bop19: D̄ − D_test ≤ δ, or no reading. Distances, not planar z.
                    if !has
                        || (zs - zt) * k.ray_length_factor(x as f64, y as f64) as f32 <= opts.delta
                    {
                        vis_bop[p] = 255;
                    }
                }
            }
        }
        let gt_info = gt_info_values(sil, valid, &vis, w, window);
        let gt_info_bop = gt_info_values(sil, valid, &vis_bop, w, window);
        let surface = (opts.surface_samples > 0).then(|| {
            let mesh = &meshes[obj.mesh_index];
            surface_visibility(k, mesh, obj, &frame.depth, opts, i)
        });
        let img = |d: Vec<u8>| image::GrayImage::from_raw(w, h, d).expect("w*h bytes");
        out.push(InstanceVisibility {
            object: i,
            instance_id: obj.instance_id,
            mask: img(mask),
            mask_visib: img(vis),
            gt_info,
            mask_visib_bop: img(vis_bop),
            gt_info_bop,
            surface: surface.transpose()?,
        });
    }
    Ok(out)
}

fn bop_box(b: [i64; 4]) -> [i64; 4] {
    [b[0], b[1], b[2] - b[0], b[3] - b[1]]
}

/// The inclusive in-image part `[x0, y0, x1, y1]` of a canvas box, `None` when disjoint.
fn in_image_box(bbox: Option<[i64; 4]>, w: u32, h: u32) -> Option<[usize; 4]> {
    let [x0, y0, x1, y1] = bbox?;
    let (x0, y0) = (x0.max(0), y0.max(0));
    let (x1, y1) = (x1.min(w as i64 - 1), y1.min(h as i64 - 1));
    (x0 <= x1 && y0 <= y1).then(|| [x0, y0, x1, y1].map(|c| c as usize))
}

/// `vis` is zero outside `window` (the silhouette's in-image box).
fn gt_info_values(
    sil: &Silhouette,
    valid: u64,
    vis: &[u8],
    w: u32,
    window: Option<[usize; 4]>,
) -> GtInfoValues {
    let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
    let mut count = 0u64;
    if let Some([wx0, wy0, wx1, wy1]) = window {
        for y in wy0..=wy1 {
            let row = &vis[y * w as usize..][..w as usize];
            for (x, &m) in row.iter().enumerate().take(wx1 + 1).skip(wx0) {
                if m == 0 {
                    continue;
                }
                count += 1;
                let (x, y) = (x as i64, y as i64);
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
    }
    let none = [-1i64; 4];
    let (bbox_obj, bbox_visib) = match (count > 0, sil.bbox) {
        (true, Some(b)) => (bop_box(b), bop_box([x0, y0, x1, y1])),
        _ => (none, none),
    };
    GtInfoValues {
        bbox_obj,
        bbox_visib,
        px_count_all: sil.px_count_all,
        px_count_valid: valid,
        px_count_visib: count,
        visib_fract: if sil.px_count_all > 0 {
            count as f64 / sil.px_count_all as f64
        } else {
            0.0
        },
    }
}

/// Area-weighted uniform samples on a mesh's surface with their face normals (model frame).
/// Deterministic for a given `rng` state.
pub fn sample_surface(mesh: &Mesh, count: usize, rng: &mut ChaCha8Rng) -> Vec<(Vec3, Vec3)> {
    let mut cum = Vec::with_capacity(mesh.indices.len());
    let mut total = 0.0f64;
    for t in &mesh.indices {
        let [a, b, c] = t.map(|i| mesh.positions[i as usize].as_dvec3());
        total += (b - a).cross(c - a).length() * 0.5;
        cum.push(total);
    }
    if total <= 0.0 || count == 0 {
        return Vec::new();
    }
    (0..count)
        .map(|_| {
            let x: f64 = rng.random::<f64>() * total;
            let ti = cum.partition_point(|&c| c <= x).min(cum.len() - 1);
            let [a, b, c] = mesh.indices[ti].map(|i| mesh.positions[i as usize].as_dvec3());
            let (r1, r2): (f64, f64) = (rng.random(), rng.random());
            let s = r1.sqrt();
            let p: DVec3 = a * (1.0 - s) + b * (s * (1.0 - r2)) + c * (s * r2);
            let n = (b - a).cross(c - a).normalize_or_zero();
            (p.as_vec3(), n.as_vec3())
        })
        .collect()
}

fn surface_visibility(
    k: &Intrinsics,
    mesh: &Mesh,
    obj: &crate::render::RenderObject,
    clean: &DepthMap,
    opts: &VisibilityOptions,
    index: usize,
) -> Result<SurfaceVisibility, VisibilityError> {
    let stream = opts.seed ^ (index as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut rng = ChaCha8Rng::seed_from_u64(stream);
    let samples = sample_surface(mesh, opts.surface_samples, &mut rng);
    let normal_m = obj.pose.r.inverse().transpose();
    let (mut front, mut visible) = (0usize, 0usize);
    for (pm, nm) in &samples {
        let p = obj.pose.apply(*pm);
        let n = normal_m * *nm;
        if p.z <= 0.0 || n.dot(-p) <= 0.0 {
            continue;
        }
        front += 1;
        let Some(uv) = k.project(p.as_dvec3()) else {
            continue;
        };
        let (u, v) = (uv.x.round() as i64, uv.y.round() as i64);
        if !k.contains(u, v) {
            continue;
        }
        let z = clean.get(u as u32, v as u32);
        // Background (no reading) means nothing is in front along that ray, as in BOP's rule;
        // it keeps samples on the limb that round to a pixel just outside the silhouette.
        if z <= 0.0 || p.z - z <= opts.delta {
            visible += 1;
        }
    }
    Ok(SurfaceVisibility {
        samples: samples.len(),
        front_facing: front,
        visible,
        visib_fract: if front > 0 {
            visible as f64 / front as f64
        } else {
            0.0
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{CpuRenderer, RenderObject, Renderer};
    use crate::shapes;
    use bico_dataset::Pose32;
    use glam::Mat3;

    /// A: a large cube; B: a sphere in front of A; C: a cube hidden behind A; D: a cube cut by
    /// the left image border.
    fn scene() -> (RenderScene, Vec<Mesh>) {
        let k = Intrinsics::new(200.0, 190.0, 83.5, 57.25, 160, 120).unwrap();
        let meshes = vec![shapes::cuboid(Vec3::splat(0.2)), shapes::icosphere(0.05, 2)];
        let mut s = RenderScene::new(k);
        let obj = |m, t: Vec3, id| RenderObject {
            mesh_index: m,
            pose: Pose32::new(Mat3::from_rotation_y(0.3), t),
            instance_id: id,
        };
        s.objects = vec![
            obj(0, Vec3::new(0.0, 0.0, 1.2), 1),
            obj(1, Vec3::new(0.08, 0.05, 0.8), 2),
            obj(0, Vec3::new(0.0, 0.0, 2.0), 3),
            obj(0, Vec3::new(-0.5, -0.1, 1.0), 4),
        ];
        (s, meshes)
    }

    #[test]
    fn exact_masks_gt_info_and_bop_rule() {
        let (s, meshes) = scene();
        let mut r = CpuRenderer::new();
        r.set_meshes(&meshes).unwrap();
        let f = r.render(&s).unwrap();
        let sil = r.render_silhouettes(&s, 3).unwrap();
        let opts = VisibilityOptions::default();
        let v = compute_visibility(&s, &meshes, &f, &sil, &f.depth, &opts).unwrap();
        // Visible masks never overlap and cover the foreground exactly.
        let n = f.instance.len();
        let mut cover = vec![0u8; n];
        for iv in &v {
            for (c, &m) in cover.iter_mut().zip(iv.mask_visib.as_raw()) {
                *c += (m > 0) as u8;
            }
        }
        for (p, (&c, &id)) in cover.iter().zip(&f.instance).enumerate() {
            assert_eq!(c, (id != 0) as u8, "pixel {p}");
        }
        let (a, b, c, d) = (&v[0].gt_info, &v[1].gt_info, &v[2].gt_info, &v[3].gt_info);
        // B is in front and inside the image: fully visible.
        assert_eq!(b.px_count_visib, b.px_count_all);
        assert_eq!(b.visib_fract, 1.0);
        assert_eq!(b.bbox_obj, b.bbox_visib);
        // A is partly occluded by B.
        assert!(a.visib_fract > 0.5 && a.visib_fract < 1.0, "{a:?}");
        // C is hidden: no visible pixel, BOP's -1 boxes.
        assert_eq!((c.px_count_visib, c.visib_fract), (0, 0.0));
        assert_eq!((c.bbox_obj, c.bbox_visib), ([-1; 4], [-1; 4]));
        assert!(c.px_count_all > 0 && c.px_count_valid > 0);
        // D is truncated: bbox_obj starts left of the image and is not clipped.
        assert!(d.bbox_obj[0] < 0 && d.bbox_visib[0] == 0, "{d:?}");
        assert!(d.px_count_all > sil[3].px_count_in_image());
        assert!(d.visib_fract < 1.0 && d.visib_fract > 0.0);
        // Box format: [x, y, w, h] with inclusive indices.
        let mb = &v[1].mask_visib;
        let xs: Vec<u32> = mb
            .enumerate_pixels()
            .filter(|p| p.2[0] > 0)
            .map(|p| p.0)
            .collect();
        assert_eq!(
            b.bbox_visib[2],
            (*xs.iter().max().unwrap() - *xs.iter().min().unwrap()) as i64
        );
        // With the clean depth, objects 2 cm or more apart: the δ-test equals the exact rule.
        for iv in &v {
            assert_eq!(iv.gt_info_bop, iv.gt_info, "instance {}", iv.instance_id);
            assert_eq!(iv.mask_visib_bop, iv.mask_visib);
            assert_eq!(iv.mask, sil[iv.object].mask());
        }
        // Surface points: B fully seen, C not at all, A in between.
        let sf = |i: usize| v[i].surface.unwrap().visib_fract;
        assert!(sf(1) > 0.95, "{:?}", v[1].surface);
        assert!(sf(2) < 0.02, "{:?}", v[2].surface);
        assert!(sf(0) > 0.5 && sf(0) < 0.99, "{:?}", v[0].surface);
        // Deterministic for a seed.
        let again = compute_visibility(&s, &meshes, &f, &sil, &f.depth, &opts).unwrap();
        assert_eq!(again, v);
    }

    #[test]
    fn missing_depth_counts_as_visible_in_bop19_but_not_valid() {
        let (s, meshes) = scene();
        let mut r = CpuRenderer::new();
        r.set_meshes(&meshes).unwrap();
        let f = r.render(&s).unwrap();
        let sil = r.render_silhouettes(&s, 3).unwrap();
        // Knock out the depth in the middle rows.
        let mut holes = f.depth.clone();
        let w = holes.width as usize;
        for z in holes.data[50 * w..60 * w].iter_mut() {
            *z = 0.0;
        }
        let opts = VisibilityOptions {
            surface_samples: 0,
            ..Default::default()
        };
        let clean = compute_visibility(&s, &meshes, &f, &sil, &f.depth, &opts).unwrap();
        let v = compute_visibility(&s, &meshes, &f, &sil, &holes, &opts).unwrap();
        // C (hidden behind A) becomes visible where the depth is missing (bop19 rule).
        let hidden = &v[2];
        let in_band = (50..60)
            .flat_map(|y| (0..w as u32).map(move |x| (x, y)))
            .filter(|&(x, y)| sil[2].depth_at(x, y) > 0.0)
            .count() as u64;
        assert!(in_band > 0);
        assert_eq!(hidden.gt_info_bop.px_count_visib, in_band);
        assert_eq!(hidden.gt_info.px_count_visib, 0);
        assert_eq!(
            hidden.gt_info.px_count_valid,
            clean[2].gt_info.px_count_valid - in_band
        );
        assert!(v[2].surface.is_none());
        // Bad inputs are errors, not panics.
        let bad = VisibilityOptions {
            delta: f32::NAN,
            ..opts
        };
        assert!(compute_visibility(&s, &meshes, &f, &sil, &f.depth, &bad).is_err());
        assert!(compute_visibility(&s, &meshes, &f, &sil[..2], &f.depth, &opts).is_err());
    }
}
