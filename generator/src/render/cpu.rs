//! The CPU reference renderer: one parry3d ray per pixel centre, nearest hit over all objects
//! (rays are moved into each object's model frame; a bounding-sphere test rejects most objects
//! before the BVH is touched), rayon over rows. It is the oracle of the wgpu backend in tests and
//! the fallback when no GPU adapter exists.
//!
//! Depth is exact planar z: the camera ray direction has z = 1, so the ray parameter of a hit
//! is its z. Colour uses [`super::shade`], the formula the shader mirrors. This module must never
//! approximate geometry (no rasterisation shortcuts): it is the ground truth.

use super::{
    canvas, object_region, prepare_mesh, silhouette_from_region, validate_scene, Frame,
    PreparedMesh, Region, RenderError, RenderScene, Renderer, ShadeLights, Silhouette,
};
use bico_dataset::{DepthMap, Intrinsics};
use glam::{Mat3, Vec3};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;
use rayon::prelude::*;

struct CpuMesh {
    prep: PreparedMesh,
    tri: TriMesh,
}

/// The CPU ray-casting renderer.
///
/// # Example
///
/// A built-in sphere of radius 5 cm half a metre in front of the camera:
///
/// ```
/// use bico_generator::dataset::{Intrinsics, Pose32};
/// use bico_generator::render::{CpuRenderer, RenderObject, RenderScene, Renderer};
/// use bico_generator::shapes::icosphere;
/// use glam::{Mat3, Vec3};
///
/// let mut r = CpuRenderer::new();
/// r.set_meshes(&[icosphere(0.05, 3)]).unwrap();
/// let camera = Intrinsics::new(100.0, 100.0, 31.5, 23.5, 64, 48).unwrap();
/// let mut scene = RenderScene::new(camera);
/// scene.objects.push(RenderObject {
///     mesh_index: 0,
///     pose: Pose32::new(Mat3::IDENTITY, Vec3::new(0.0, 0.0, 0.5)),
///     instance_id: 1,
/// });
/// let frame = r.render(&scene).unwrap();
/// // The centre pixel sees the sphere's near side, 45 cm away (to the mesh's faceting).
/// assert!((frame.depth.get(32, 24) - 0.45).abs() < 2e-3);
/// assert_eq!(frame.instance[24 * 64 + 32], 1);
/// assert_eq!(frame.depth.get(0, 0), 0.0);
/// ```
#[derive(Default)]
pub struct CpuRenderer {
    meshes: Vec<CpuMesh>,
    times: super::PhaseTimes,
}

/// One object of a frame, moved into the form the ray loop wants.
struct Placed<'a> {
    mesh: &'a CpuMesh,
    /// Camera → model rotation (inverse of R, exact for non-orthonormal R too).
    r_inv: Mat3,
    /// Camera origin in the model frame.
    origin_m: Vec3,
    /// Normal matrix, model → camera (inverse transpose of R).
    normal_m: Mat3,
    t: Vec3,
    centre: Vec3,
    radius: f32,
    instance_id: u32,
    region: Option<Region>,
}

#[derive(Clone, Copy)]
struct Hit {
    z: f32,
    object: usize,
    triangle: u32,
}

impl CpuRenderer {
    /// A renderer with no meshes.
    pub fn new() -> Self {
        Self::default()
    }

    fn place<'a>(
        &'a self,
        scene: &RenderScene,
        camera: &Intrinsics,
        only: Option<usize>,
    ) -> Vec<Placed<'a>> {
        scene
            .objects
            .iter()
            .enumerate()
            .filter(|(i, _)| only.is_none_or(|o| o == *i))
            .map(|(_, o)| {
                let mesh = &self.meshes[o.mesh_index];
                let r = o.pose.r;
                let r_inv = r.inverse();
                // Largest stretch of R bounds the radius for a non-orthonormal rotation.
                let stretch = r
                    .x_axis
                    .length()
                    .max(r.y_axis.length())
                    .max(r.z_axis.length());
                Placed {
                    mesh,
                    r_inv,
                    origin_m: r_inv * (-o.pose.t),
                    normal_m: r_inv.transpose(),
                    t: o.pose.t,
                    centre: o.pose.apply(mesh.prep.centre),
                    radius: mesh.prep.radius * stretch * 1.0001 + 1e-6,
                    instance_id: o.instance_id,
                    region: object_region(camera, &mesh.prep, &o.pose),
                }
            })
            .collect()
    }

    /// Nearest hit along the camera ray with direction `d` (z = 1) over the objects whose region
    /// covers pixel `(u, v)`.
    fn trace(placed: &[Placed], d: Vec3, u: u32, v: u32) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let dn = d.normalize();
        let dlen = d.length();
        for (k, p) in placed.iter().enumerate() {
            let Some(r) = p.region else { continue };
            if u < r.x0 || v < r.y0 || u >= r.x0 + r.w || v >= r.y0 + r.h {
                continue;
            }
            // Ray-sphere rejection (distance along the unit ray, then to z by /|d|).
            let along = p.centre.dot(dn);
            let perp2 = p.centre.length_squared() - along * along;
            if perp2 > p.radius * p.radius {
                continue;
            }
            let near_z = (along - p.radius) / dlen;
            let max_z = best.map_or(f32::MAX, |b| b.z);
            if near_z > max_z {
                continue;
            }
            let ray = Ray::new(p.origin_m, p.r_inv * d);
            if let Some(hit) = p.mesh.tri.cast_local_ray_and_get_normal(&ray, max_z, false) {
                if hit.time_of_impact > 0.0 && best.is_none_or(|b| hit.time_of_impact < b.z) {
                    best = Some(Hit {
                        z: hit.time_of_impact,
                        object: k,
                        triangle: hit.subshape,
                    });
                }
            }
        }
        best
    }

    /// Colour and camera-frame normal of a hit.
    fn surface(lights: &ShadeLights, p: &Placed, d: Vec3, hit: &Hit) -> ([u8; 3], Vec3) {
        let prep = &p.mesh.prep;
        let tri = prep.indices[hit.triangle as usize];
        let [a, b, c] = tri.map(|i| prep.positions[i as usize]);
        let pc = d * hit.z; // camera-frame hit point
        let pm = p.r_inv * (pc - p.t);
        let (w0, w1, w2) = barycentric(a, b, c, pm);
        super::surface_colour(lights, prep, tri, [w0, w1, w2], pc, p.normal_m)
    }
}

/// One rendered row: colour bytes, depths, ids, normals.
type Row = (Vec<u8>, Vec<f32>, Vec<u32>, Vec<Vec3>);

/// Barycentric weights of `p` (on or near the plane of `abc`).
fn barycentric(a: Vec3, b: Vec3, c: Vec3, p: Vec3) -> (f32, f32, f32) {
    let (e0, e1, e2) = (b - a, c - a, p - a);
    let (d00, d01, d11) = (e0.dot(e0), e0.dot(e1), e1.dot(e1));
    let (d20, d21) = (e2.dot(e0), e2.dot(e1));
    let den = d00 * d11 - d01 * d01;
    if den.abs() < f32::MIN_POSITIVE {
        return (1.0, 0.0, 0.0);
    }
    let v = (d11 * d20 - d01 * d21) / den;
    let w = (d00 * d21 - d01 * d20) / den;
    (1.0 - v - w, v, w)
}

fn ray_dir(k: &Intrinsics, u: u32, v: u32) -> Vec3 {
    Vec3::new(
        ((u as f64 - k.cx) / k.fx) as f32,
        ((v as f64 - k.cy) / k.fy) as f32,
        1.0,
    )
}

impl Renderer for CpuRenderer {
    fn backend_name(&self) -> String {
        "cpu (parry3d ray casting)".into()
    }

    fn set_meshes(&mut self, meshes: &[bico_dataset::Mesh]) -> Result<(), RenderError> {
        self.meshes = meshes
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let prep = prepare_mesh(i, m)?;
                let tri =
                    TriMesh::new(prep.positions.clone(), prep.indices.clone()).map_err(|e| {
                        RenderError::BadMesh {
                            index: i,
                            reason: format!("parry3d rejected it: {e}"),
                        }
                    })?;
                Ok(CpuMesh { prep, tri })
            })
            .collect::<Result<_, RenderError>>()?;
        Ok(())
    }

    fn render(&mut self, scene: &RenderScene) -> Result<Frame, RenderError> {
        let mut clock = std::time::Instant::now();
        validate_scene(scene, self.meshes.len())?;
        let k = scene.camera;
        let placed = self.place(scene, &k, None);
        let (w, h) = (k.width as usize, k.height as usize);
        let want_normals = scene.normals;
        let bg = scene.background;
        let lights = ShadeLights::new(scene);
        // One row per task: (rgb, depth, ids, normals) of that row.
        let rows: Vec<Row> = (0..k.height)
            .into_par_iter()
            .map(|v| {
                let mut rgb = Vec::with_capacity(w * 3);
                let mut zs = vec![0.0f32; w];
                let mut ids = vec![0u32; w];
                let mut ns = if want_normals {
                    vec![Vec3::ZERO; w]
                } else {
                    Vec::new()
                };
                for u in 0..k.width {
                    let d = ray_dir(&k, u, v);
                    match Self::trace(&placed, d, u, v) {
                        Some(hit) => {
                            let p = &placed[hit.object];
                            let (c, n) = Self::surface(&lights, p, d, &hit);
                            rgb.extend_from_slice(&c);
                            zs[u as usize] = hit.z;
                            ids[u as usize] = p.instance_id;
                            if want_normals {
                                ns[u as usize] = n;
                            }
                        }
                        None => rgb.extend_from_slice(&bg),
                    }
                }
                (rgb, zs, ids, ns)
            })
            .collect();
        drop(placed);
        self.times.lap("frame: ray casting + shading", &mut clock);
        let mut rgb = Vec::with_capacity(w * h * 3);
        let mut depth = Vec::with_capacity(w * h);
        let mut instance = Vec::with_capacity(w * h);
        let mut normals = Vec::with_capacity(if want_normals { w * h } else { 0 });
        for (c, z, i, n) in rows {
            rgb.extend(c);
            depth.extend(z);
            instance.extend(i);
            normals.extend(n);
        }
        self.times.lap("frame: assemble rows", &mut clock);
        Ok(Frame {
            rgb: image::RgbImage::from_raw(k.width, k.height, rgb)
                .expect("rows hold width*3 bytes"),
            depth: DepthMap {
                width: k.width,
                height: k.height,
                data: depth,
            },
            instance,
            normals: want_normals.then_some(normals),
        })
    }

    fn render_silhouettes(
        &mut self,
        scene: &RenderScene,
        canvas_scale: u32,
    ) -> Result<Vec<Silhouette>, RenderError> {
        let clock = std::time::Instant::now();
        validate_scene(scene, self.meshes.len())?;
        let (ck, ox, oy) = canvas(&scene.camera, canvas_scale)?;
        let out: Result<Vec<Silhouette>, RenderError> = (0..scene.objects.len())
            .map(|i| {
                let placed = self.place(scene, &ck, Some(i));
                let region = placed[0].region;
                let zs: Vec<f32> = match region {
                    None => Vec::new(),
                    Some(r) => (0..r.h)
                        .into_par_iter()
                        .flat_map_iter(|ry| {
                            let placed = &placed;
                            (0..r.w).map(move |rx| {
                                let (u, v) = (r.x0 + rx, r.y0 + ry);
                                Self::trace(placed, ray_dir(&ck, u, v), u, v).map_or(0.0, |h| h.z)
                            })
                        })
                        .collect(),
                };
                Ok(silhouette_from_region(
                    i,
                    scene.objects[i].instance_id,
                    &scene.camera,
                    region,
                    &zs,
                    ox,
                    oy,
                ))
            })
            .collect();
        self.times.add(
            "silhouettes: ray casting in each box + crop",
            clock.elapsed().as_secs_f64(),
        );
        out
    }

    fn take_phase_times(&mut self) -> super::PhaseTimes {
        std::mem::take(&mut self.times)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Light, RenderObject};
    use crate::shapes;
    use bico_dataset::Pose32;

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        /// A fronto-parallel box face is seen exactly on the pixels whose centres fall inside
        /// the projection of its corners, at its exact planar depth, for any intrinsics: by
        /// the ray caster and by the rasterizer.
        #[test]
        fn face_coverage_follows_the_intrinsics(
            fx in 80.0f64..400.0, fy in 80.0f64..400.0, cx in 5.0f64..35.0, cy in 5.0f64..25.0,
            x in -0.05f32..0.05, y in -0.05f32..0.05, z in 0.5f32..1.5,
        ) {
            let k = Intrinsics::new(fx, fy, cx, cy, 40, 30).unwrap();
            let mut scene = RenderScene::new(k);
            scene.normals = false;
            scene.objects.push(RenderObject {
                mesh_index: 0,
                pose: Pose32::new(Mat3::IDENTITY, Vec3::new(x, y, z)),
                instance_id: 1,
            });
            for mut r in backends() {
                r.set_meshes(&[shapes::cuboid(Vec3::new(0.06, 0.04, 0.02))]).unwrap();
                let f = r.render(&scene).unwrap();
                let zf = (z - 0.01) as f64;
                let (u0, u1) = (fx * (x as f64 - 0.03) / zf + cx, fx * (x as f64 + 0.03) / zf + cx);
                let (v0, v1) = (fy * (y as f64 - 0.02) / zf + cy, fy * (y as f64 + 0.02) / zf + cy);
                let zb = (z + 0.01) as f64;
                let (ub0, ub1) = (fx * (x as f64 - 0.03) / zb + cx, fx * (x as f64 + 0.03) / zb + cx);
                let (vb0, vb1) = (fy * (y as f64 - 0.02) / zb + cy, fy * (y as f64 + 0.02) / zb + cy);
                for v in 0..30u32 {
                    for u in 0..40u32 {
                        let (uf, vf) = (u as f64, v as f64);
                        let margin = 1e-3;
                        let inside = uf > u0 + margin && uf < u1 - margin && vf > v0 + margin && vf < v1 - margin;
                        // The silhouette is the hull of the front and back faces' projections.
                        let outside = uf < u0.min(ub0) - margin
                            || uf > u1.max(ub1) + margin
                            || vf < v0.min(vb0) - margin
                            || vf > v1.max(vb1) + margin;
                        let i = (v * 40 + u) as usize;
                        if inside {
                            proptest::prop_assert_eq!(f.instance[i], 1);
                            proptest::prop_assert!((f.depth.data[i] as f64 - zf).abs() < 1e-5);
                        } else if outside {
                            proptest::prop_assert_eq!(f.instance[i], 0);
                        }
                    }
                }
            }
        }
    }

    /// The ray caster (the oracle) and the rasterizer, which both tests here hold to the same
    /// exact figures.
    fn backends() -> [Box<dyn Renderer>; 2] {
        [
            Box::new(CpuRenderer::new()),
            Box::new(crate::render::RasterRenderer::new()),
        ]
    }

    #[test]
    fn cube_face_depth_and_projection_are_exact() {
        // A 0.2 m cube at z = 1 m: its front face is the plane z = 0.9, seen exactly where
        // the projection of its corners says, with an off-centre principal point and fx ≠ fy.
        let k = Intrinsics::new(400.0, 300.0, 37.3, 20.6, 80, 60).unwrap();
        let mut scene = RenderScene::new(k);
        scene.objects.push(RenderObject {
            mesh_index: 0,
            pose: Pose32::new(Mat3::IDENTITY, Vec3::new(0.0, 0.0, 1.0)),
            instance_id: 7,
        });
        scene.lights = vec![Light::Directional {
            direction: Vec3::Z,
            colour: [1.0; 3],
            intensity: 1.0,
        }];
        for mut r in backends() {
            r.set_meshes(&[shapes::cuboid(Vec3::splat(0.2))]).unwrap();
            let name = r.backend_name();
            let f = r.render(&scene).unwrap();
            // Front face corners project to u = 400·(±0.1)/0.9 + 37.3 = 37.3 ± 44.44.
            let (u0, u1) = (37.3 - 44.444, 37.3 + 44.444);
            let (v0, v1) = (20.6 - 33.333, 20.6 + 33.333);
            for v in 0..60u32 {
                for u in 0..80u32 {
                    let inside =
                        (u as f64) > u0 && (u as f64) < u1 && (v as f64) > v0 && (v as f64) < v1;
                    let i = (v * 80 + u) as usize;
                    assert_eq!(f.instance[i] == 7, inside, "{name}: pixel ({u}, {v})");
                    if inside {
                        assert!((f.depth.data[i] - 0.9).abs() < 1e-5);
                        let n = f.normals.as_ref().unwrap()[i];
                        assert!((n - Vec3::NEG_Z).length() < 1e-5);
                    } else {
                        assert_eq!(f.depth.data[i], 0.0);
                    }
                }
            }
            // The silhouette on the 3× canvas keeps the truncated part: the box spans
            // u ∈ (−7.1, 81.7) (the front face is the widest), so bbox_obj is unclipped.
            let s = r.render_silhouettes(&scene, 3).unwrap();
            let b = s[0].bbox.unwrap();
            assert_eq!(b, [-7, -12, 81, 53]);
            assert!(s[0].px_count_all > s[0].px_count_in_image());
            assert_eq!(
                s[0].px_count_in_image(),
                f.instance.iter().filter(|&&i| i == 7).count() as u64
            );
        }
    }
}
