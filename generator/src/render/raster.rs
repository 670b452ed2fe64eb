//! The CPU rasterizer: the fast backend for machines without a GPU. It rasterises every
//! triangle with exact pixel-centre coverage (edge functions in f64, evaluated in a canonical
//! vertex order so that a shared edge gives both triangles the same value with opposite signs,
//! and a tie rule that hands a pixel centre on a shared edge to exactly one of them: watertight,
//! no gaps, no double coverage), keeps the nearest planar z per pixel (the pixel-centre ray
//! meets the triangle's plane, as the ray caster computes it), then shades each seen pixel once
//! from the triangle it kept (a visibility buffer, like the wgpu backend's).
//!
//! - **Parallel and deterministic.** The frame is cut into bands of rows; each band draws the
//!   triangles whose box meets it, in scene and triangle order, so the result does not depend
//!   on the thread count. Shading runs over rows, silhouettes over objects, all on rayon.
//! - **Near plane.** Triangles crossing the near plane ([`NEAR`], the wgpu backend's) are
//!   clipped against it in the camera frame; the kept part is drawn as a fan.
//! - **Culling.** The wgpu backend's rule ([`super::closed_outward`], [`super::box_in_front`]):
//!   a closed, consistently oriented mesh wholly in front of the near plane skips its inward-
//!   facing triangles, which can never be the nearest surface.
//! - **Shading** is the CPU reference's own last step ([`super::surface_colour`]: [`super::shade`],
//!   [`super::linear_to_srgb`], [`super::shading::sample_texture`]); normals are exact f32.
//! - **Silhouettes**: each object alone, depth only, over its region of the enlarged canvas.
//!
//! It is not the oracle: the ray caster ([`super::CpuRenderer`]) is, and the cross-checks hold
//! this backend to the same agreement figures as the wgpu one.

use super::{
    box_in_front, canvas, closed_outward, object_region, prepare_mesh, region_inside_image,
    silhouette_from_region, surface_colour, validate_scene, Frame, Outward, PhaseTimes,
    PreparedMesh, Region, RenderError, RenderScene, Renderer, ShadeLights, Silhouette,
};
use bico_dataset::{DepthMap, Intrinsics, Pose32};
use glam::{DVec2, DVec3, Mat3, Vec3};
use rayon::prelude::*;

/// Near plane, metres (planar z): the wgpu backend's.
pub const NEAR: f32 = super::gpu::NEAR;

/// Rows per band of the main pass.
const BAND_ROWS: u32 = 16;

struct RasterMesh {
    prep: PreparedMesh,
    outward: Option<Outward>,
}

/// The CPU rasterizer backend (see the module doc).
pub struct RasterRenderer {
    meshes: Vec<RasterMesh>,
    cull: bool,
    times: PhaseTimes,
    /// The frame's depth and (object + 1, triangle) buffers, kept between frames so that a
    /// steady run does not fault fresh pages in every frame.
    scratch: (Vec<f32>, Vec<(u32, u32)>),
}

impl Default for RasterRenderer {
    fn default() -> Self {
        Self::new()
    }
}

/// One object of a frame in the camera frame.
struct Placed<'a> {
    mesh: &'a RasterMesh,
    /// Vertex positions, camera frame (`R·p + t` in f32).
    cam: Vec<Vec3>,
    /// Normal matrix (inverse transpose of `R`).
    nm: Mat3,
    /// `Some(outward side)` when inward-facing triangles are skipped.
    cull: Option<Outward>,
}

/// One directed edge `a → b` of a set-up triangle: its edge function `ex·x + ey·y + e0`,
/// twice the signed area of `(a, b, p)`. The coefficients come from the lexicographically
/// smaller end `lo` and `d = hi − lo`, times `sign` (−1 when `a` is the larger end), so the two
/// directions of an edge have exactly opposite coefficients and give exactly opposite values
/// at every point (IEEE rounding is symmetric), whatever rounding the value itself carries.
#[derive(Clone, Copy)]
struct Edge {
    ex: f64,
    ey: f64,
    e0: f64,
    /// [`owns_edge`]`(a, b)`.
    owns: bool,
}

impl Edge {
    fn new(a: DVec2, b: DVec2) -> Self {
        let (lo, hi, sign) = if (a.x, a.y) < (b.x, b.y) {
            (a, b, 1.0)
        } else {
            (b, a, -1.0)
        };
        let d = hi - lo;
        Edge {
            ex: -sign * d.y,
            ey: sign * d.x,
            e0: sign * (d.y * lo.x - d.x * lo.y),
            owns: owns_edge(a, b),
        }
    }

    /// The part of the edge function that is constant along row `y`.
    #[inline]
    fn row(&self, y: f64) -> f64 {
        self.ey * y + self.e0
    }

    /// Whether the pixel centre at `x` of the row with [`Self::row`] value `r` is on the
    /// triangle's side of the edge (on the edge: when the edge is owned).
    #[inline]
    fn inside(&self, x: f64, r: f64) -> bool {
        let v = self.ex * x + r;
        v > 0.0 || (v == 0.0 && self.owns)
    }

    /// The edge function at `p`.
    #[cfg(test)]
    fn at(&self, p: DVec2) -> f64 {
        self.ex * p.x + self.row(p.y)
    }
}

/// One triangle set up for one target: the edges of its screen triangle with positive
/// orientation, the pixel box it may cover (inclusive, inside the target), and the plane it
/// lies in (camera frame) as the depth of the ray through a pixel centre.
#[derive(Clone, Copy)]
struct Tri {
    e: [Edge; 3],
    x0: i32,
    y0: i32,
    x1: i32,
    y1: i32,
    /// Plane `n·p = nd` (camera frame) met by the ray through pixel centre `(u, v)`:
    /// `z = nd / (a·u + b·v + c)`, with `(a, b, c)` = `n` divided through the intrinsics.
    nd: f64,
    abc: DVec3,
    object: u32,
    tri: u32,
}

/// Twice the signed area of `(a, b, p)`.
#[inline]
fn orient(a: DVec2, b: DVec2, p: DVec2) -> f64 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Whether a pixel centre exactly on the directed edge `a → b` belongs to the triangle on its
/// left: of the two directions of an edge exactly one is accepted.
#[inline]
fn owns_edge(a: DVec2, b: DVec2) -> bool {
    let d = b - a;
    d.y > 0.0 || (d.y == 0.0 && d.x < 0.0)
}

impl Tri {
    /// Whether pixel centre `p` is covered (the test of [`draw`]'s inner loop).
    #[cfg(test)]
    fn covers(&self, p: DVec2) -> bool {
        self.e.iter().all(|e| e.inside(p.x, e.row(p.y)))
    }

    /// Planar z where the ray through pixel centre `p` meets the triangle's plane, if in
    /// front.
    #[inline]
    fn depth(&self, p: DVec2) -> Option<f64> {
        let den = self.abc.x * p.x + self.abc.y * p.y + self.abc.z;
        let z = self.nd / den;
        (z.is_finite() && z > 0.0).then_some(z)
    }
}

/// The screen position of camera-frame point `v` (in front of the camera) through `k`. The one
/// projection of the set-up: a vertex shared by two triangles gets the same position in both,
/// which watertight coverage needs.
#[inline]
fn project(k: &Intrinsics, v: DVec3) -> DVec2 {
    DVec2::new(k.fx * v.x / v.z + k.cx, k.fy * v.y / v.z + k.cy)
}

/// The camera-frame ray through pixel centre `(u, v)`, z = 1.
#[inline]
fn ray(k: &Intrinsics, u: f64, v: f64) -> DVec3 {
    DVec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0)
}

/// The pixel centres `region` holds inside the box of screen triangle `s`, inclusive, when
/// there are any.
#[inline]
fn pixel_box(s: &[DVec2; 3], region: Region) -> Option<[i32; 4]> {
    let lo = s[0].min(s[1]).min(s[2]);
    let hi = s[0].max(s[1]).max(s[2]);
    let (rx0, ry0) = (region.x0 as f64, region.y0 as f64);
    let (rx1, ry1) = (
        (region.x0 + region.w - 1) as f64,
        (region.y0 + region.h - 1) as f64,
    );
    // Clamped into the region first, so the integer conversions below are exact; `!(a <= b)`
    // also rejects NaN.
    let (lx, ly) = (lo.x.max(rx0), lo.y.max(ry0));
    let (hx, hy) = (hi.x.min(rx1), hi.y.min(ry1));
    if !(lx <= hx && ly <= hy) {
        return None;
    }
    let ceil = |v: f64| {
        let t = v as i32;
        t + (v > t as f64) as i32
    };
    let floor = |v: f64| {
        let t = v as i32;
        t - (v < t as f64) as i32
    };
    let (x0, y0, x1, y1) = (ceil(lx), ceil(ly), floor(hx), floor(hy));
    (x0 <= x1 && y0 <= y1).then_some([x0, y0, x1, y1])
}

/// Sets up triangle `tri` of `object` (camera-frame corners `q`, its plane normal
/// `n = (q1 − q0) × (q2 − q0)`, and the corners' screen positions `s` when all three lie in
/// front of the near plane) for a target seen through `k` whose pixels are `region`, pushing
/// 0 to 2 [`Tri`]s (two when the near plane cuts it).
fn setup(
    k: &Intrinsics,
    region: Region,
    (q, n): ([DVec3; 3], DVec3),
    s: Option<[DVec2; 3]>,
    (object, tri): (u32, u32),
    out: &mut Vec<Tri>,
) {
    let near = NEAR as f64;
    let nd = n.dot(q[0]);
    if n == DVec3::ZERO || !nd.is_finite() {
        return;
    }
    // n·((u − cx)/fx, (v − cy)/fy, 1) = a·u + b·v + c.
    let (a, b) = (n.x / k.fx, n.y / k.fy);
    let abc = DVec3::new(a, b, n.z - a * k.cx - b * k.cy);
    let mut push = |mut s: [DVec2; 3]| {
        let area = orient(s[0], s[1], s[2]);
        if !area.is_finite() || area == 0.0 {
            return;
        }
        if area < 0.0 {
            s.swap(1, 2);
        }
        let Some([x0, y0, x1, y1]) = pixel_box(&s, region) else {
            return;
        };
        out.push(Tri {
            e: [
                Edge::new(s[0], s[1]),
                Edge::new(s[1], s[2]),
                Edge::new(s[2], s[0]),
            ],
            x0,
            y0,
            x1,
            y1,
            nd,
            abc,
            object,
            tri,
        });
    };
    if let Some(s) = s {
        push(s);
        return;
    }
    // Sutherland-Hodgman against z >= near, then a fan over what is kept.
    let mut poly = [DVec3::ZERO; 4];
    let mut len = 0;
    for i in 0..3 {
        let (a, b) = (q[i], q[(i + 1) % 3]);
        let (ina, inb) = (a.z >= near, b.z >= near);
        if ina {
            poly[len] = a;
            len += 1;
        }
        if ina != inb {
            let t = (near - a.z) / (b.z - a.z);
            poly[len] = a + (b - a) * t;
            len += 1;
        }
    }
    for i in 1..len.saturating_sub(1) {
        push([
            project(k, poly[0]),
            project(k, poly[i]),
            project(k, poly[i + 1]),
        ]);
    }
}

impl<'a> Placed<'a> {
    fn new(mesh: &'a RasterMesh, pose: &Pose32, cull: bool) -> Self {
        let cam = mesh.prep.positions.iter().map(|p| pose.apply(*p)).collect();
        let cull = if cull && box_in_front(&mesh.prep, pose, NEAR) {
            mesh.outward
        } else {
            None
        };
        Placed {
            mesh,
            cam,
            nm: pose.r.inverse().transpose(),
            cull,
        }
    }

    /// Sets up every drawn triangle of this object (`object` = its scene index) for `k`,
    /// `region`, in triangle order.
    fn triangles(&self, k: &Intrinsics, region: Region, object: u32, out: &mut Vec<Tri>) {
        // Each vertex is projected once; those not in front of the near plane are cut.
        let near = NEAR as f64;
        let screen: Vec<Option<DVec2>> = self
            .cam
            .iter()
            .map(|v| {
                let v = v.as_dvec3();
                (v.z > near).then(|| project(k, v))
            })
            .collect();
        for (ti, t) in self.mesh.prep.indices.iter().enumerate() {
            let s = match t.map(|i| screen[i as usize]) {
                [Some(a), Some(b), Some(c)] => Some([a, b, c]),
                _ => None,
            };
            // Most triangles of a detailed model hold no pixel centre: reject them first.
            if s.is_some_and(|s| pixel_box(&s, region).is_none()) {
                continue;
            }
            let q = t.map(|i| self.cam[i as usize].as_dvec3());
            let n = (q[1] - q[0]).cross(q[2] - q[0]);
            if let Some(side) = self.cull {
                // Outward normal; the triangle faces away when it points away from the camera.
                let outward = match side {
                    Outward::CounterClockwise => n,
                    Outward::Clockwise => -n,
                };
                if outward.dot(q[0]) > 0.0 {
                    continue;
                }
            }
            setup(k, region, (q, n), s, (object, ti as u32), out);
        }
    }
}

/// Draws `tris` into a target of `w` columns whose first row is `y0` (image row) and first
/// column `x0`: per pixel the nearest planar z and, when `keys` is given, the (object + 1,
/// triangle) it came from. Ties keep the first drawn triangle.
fn draw<'t>(
    tris: impl IntoIterator<Item = &'t Tri>,
    (x0, y0, w, rows): (i32, i32, usize, i32),
    z: &mut [f32],
    mut keys: Option<&mut [(u32, u32)]>,
) {
    for t in tris {
        let ya = t.y0.max(y0);
        let yb = t.y1.min(y0 + rows - 1);
        for y in ya..=yb {
            let row = (y - y0) as usize * w;
            let yf = y as f64;
            let r = t.e.map(|e| e.row(yf));
            for x in t.x0.max(x0)..=t.x1.min(x0 + w as i32 - 1) {
                let p = DVec2::new(x as f64, yf);
                if !(t.e[0].inside(p.x, r[0])
                    && t.e[1].inside(p.x, r[1])
                    && t.e[2].inside(p.x, r[2]))
                {
                    continue;
                }
                let Some(d) = t.depth(p) else {
                    continue;
                };
                let d = d as f32;
                let i = row + (x - x0) as usize;
                if d < z[i] {
                    z[i] = d;
                    if let Some(keys) = keys.as_deref_mut() {
                        keys[i] = (t.object + 1, t.tri);
                    }
                }
            }
        }
    }
}

impl RasterRenderer {
    /// A renderer with no meshes, culling on.
    pub fn new() -> Self {
        RasterRenderer {
            meshes: Vec::new(),
            cull: true,
            times: PhaseTimes::default(),
            scratch: (Vec::new(), Vec::new()),
        }
    }

    /// Turns the culling of inward-facing triangles on or off (it changes no pixel; off is
    /// for checking exactly that). Returns the new setting.
    pub fn set_culling(&mut self, on: bool) -> bool {
        self.cull = on;
        on
    }

    fn place<'a>(&'a self, scene: &RenderScene, objects: usize) -> Vec<Placed<'a>> {
        scene.objects[..objects]
            .par_iter()
            .map(|o| Placed::new(&self.meshes[o.mesh_index], &o.pose, self.cull))
            .collect()
    }

    /// The frame, and the silhouettes of the first `silhouettes_of` objects: every object is
    /// transformed and set up for the image once, then the frame's bands and the silhouettes
    /// run side by side.
    fn frame_and_silhouettes(
        &mut self,
        scene: &RenderScene,
        silhouettes_of: usize,
        canvas_scale: u32,
    ) -> Result<(Frame, Vec<Silhouette>), RenderError> {
        let mut clock = std::time::Instant::now();
        validate_scene(scene, self.meshes.len())?;
        canvas(&scene.camera, canvas_scale)?;
        let mut scratch = std::mem::take(&mut self.scratch);
        let placed = self.place(scene, scene.objects.len());
        let tris: Vec<Vec<Tri>> = placed
            .par_iter()
            .enumerate()
            .map(|(i, p)| Self::image_tris(scene, p, i))
            .collect();
        let setup = clock.elapsed().as_secs_f64();
        clock = std::time::Instant::now();
        let n_sil = silhouettes_of.min(placed.len());
        let ((frame, phases), sils) = rayon::join(
            || Self::frame(scene, &placed, &tris, &mut scratch),
            || Self::silhouettes(scene, &placed[..n_sil], Some(&tris), canvas_scale),
        );
        drop((placed, tris));
        self.scratch = scratch;
        let both = clock.elapsed().as_secs_f64();
        self.times
            .add("raster: transform + set up (objects)", setup);
        for (name, s) in phases {
            self.times.add(name, s);
        }
        self.times
            .add("raster: frame and silhouettes side by side", both);
        Ok((frame, sils?))
    }

    /// Object `i`'s triangles set up for the image, clipped to its region there.
    fn image_tris(scene: &RenderScene, placed: &Placed, i: usize) -> Vec<Tri> {
        let k = scene.camera;
        let mut out = Vec::new();
        if let Some(r) = object_region(&k, &placed.mesh.prep, &scene.objects[i].pose) {
            placed.triangles(&k, r, i as u32, &mut out);
        }
        out
    }

    /// The frame from every object's image triangles (`tris[i]`, [`Self::image_tris`]).
    fn frame(
        scene: &RenderScene,
        placed: &[Placed],
        tris: &[Vec<Tri>],
        scratch: &mut (Vec<f32>, Vec<(u32, u32)>),
    ) -> (Frame, [(&'static str, f64); 2]) {
        let mut clock = std::time::Instant::now();
        let lap = |clock: &mut std::time::Instant| {
            let s = clock.elapsed().as_secs_f64();
            *clock = std::time::Instant::now();
            s
        };
        let (z, keys) = scratch;
        Self::draw_bands(&scene.camera, tris, z, keys);
        let raster_s = lap(&mut clock);
        let frame = Self::shade_seen(scene, placed, z, keys);
        let shade_s = lap(&mut clock);
        (
            frame,
            [
                ("raster frame: bin + coverage + depth (bands)", raster_s),
                ("raster frame: shade seen pixels (rows)", shade_s),
            ],
        )
    }

    /// The visibility buffer of the image seen through `k`: the triangles `tris` binned into
    /// bands of [`BAND_ROWS`] rows and each band drawn, leaving per pixel the nearest planar z
    /// in `z` and the `(object + 1, triangle)` that gave it in `keys` (`(0, 0)` where none).
    fn draw_bands(k: &Intrinsics, tris: &[Vec<Tri>], z: &mut Vec<f32>, keys: &mut Vec<(u32, u32)>) {
        let (w, h) = (k.width as usize, k.height as usize);
        // Bin them into bands of rows, in scene and triangle order.
        let bands = k.height.div_ceil(BAND_ROWS) as usize;
        let mut binned: Vec<Vec<&Tri>> = vec![Vec::new(); bands];
        for t in tris.iter().flatten() {
            let (b0, b1) = (t.y0 as u32 / BAND_ROWS, t.y1 as u32 / BAND_ROWS);
            for b in b0..=b1 {
                binned[b as usize].push(t);
            }
        }
        z.clear();
        z.resize(w * h, f32::INFINITY);
        keys.clear();
        keys.resize(w * h, (0, 0));
        let band_len = w * BAND_ROWS as usize;
        z.par_chunks_mut(band_len)
            .zip(keys.par_chunks_mut(band_len))
            .zip(binned.par_iter())
            .enumerate()
            .for_each(|(b, ((z, keys), tris))| {
                let rows = (z.len() / w) as i32;
                let y0 = b as i32 * BAND_ROWS as i32;
                draw(tris.iter().copied(), (0, y0, w, rows), z, Some(keys));
            });
    }

    /// The frame of the visibility buffer `z`, `keys` ([`Self::draw_bands`]): each seen pixel
    /// shaded once from the triangle it kept, the scene's background elsewhere.
    fn shade_seen(scene: &RenderScene, placed: &[Placed], z: &[f32], keys: &[(u32, u32)]) -> Frame {
        let k = scene.camera;
        let (w, h) = (k.width as usize, k.height as usize);
        // Shade each seen pixel once.
        let bg = scene.background;
        let lights = ShadeLights::new(scene);
        let mut rgb: Vec<u8> = vec![0; 3 * w * h];
        let mut depth = vec![0f32; w * h];
        let mut instance = vec![0u32; w * h];
        let mut normals = if scene.normals {
            vec![Vec3::ZERO; w * h]
        } else {
            Vec::new()
        };
        let shade_row = |v: usize,
                         c: &mut [u8],
                         d: &mut [f32],
                         ids: &mut [u32],
                         mut ns: Option<&mut [Vec3]>| {
            for u in 0..w {
                let i = v * w + u;
                let (key, tri) = keys[i];
                if key == 0 {
                    c[3 * u..3 * u + 3].copy_from_slice(&bg);
                    continue;
                }
                let o = key as usize - 1;
                let (col, n) = surface(&lights, &placed[o], tri, ray(&k, u as f64, v as f64), z[i]);
                c[3 * u..3 * u + 3].copy_from_slice(&col);
                d[u] = z[i];
                ids[u] = scene.objects[o].instance_id;
                if let Some(ns) = ns.as_deref_mut() {
                    ns[u] = n;
                }
            }
        };
        let rows = rgb
            .par_chunks_mut(3 * w)
            .zip(depth.par_chunks_mut(w))
            .zip(instance.par_chunks_mut(w))
            .enumerate();
        if scene.normals {
            rows.zip(normals.par_chunks_mut(w))
                .for_each(|((v, ((c, d), ids)), ns)| shade_row(v, c, d, ids, Some(ns)));
        } else {
            rows.for_each(|(v, ((c, d), ids))| shade_row(v, c, d, ids, None));
        }
        Frame {
            rgb: image::RgbImage::from_raw(k.width, k.height, rgb).expect("w*h*3 bytes"),
            depth: DepthMap {
                width: k.width,
                height: k.height,
                data: depth,
            },
            instance,
            normals: scene.normals.then_some(normals),
        }
    }

    /// The silhouettes of `placed` (the first objects of `scene`). An object wholly inside
    /// the image ([`region_inside_image`]) is drawn from its image triangles (`image[i]`
    /// when given, else set up here): its silhouette on any canvas is its image silhouette.
    /// Every other object is set up on the `canvas_scale` canvas.
    fn silhouettes(
        scene: &RenderScene,
        placed: &[Placed],
        image: Option<&[Vec<Tri>]>,
        canvas_scale: u32,
    ) -> Result<Vec<Silhouette>, RenderError> {
        let k = scene.camera;
        let (ck, ox, oy) = canvas(&k, canvas_scale)?;
        Ok(placed
            .par_iter()
            .enumerate()
            .map(|(i, p)| {
                let o = &scene.objects[i];
                let depth_in = |r: Region, tris: &[Tri]| {
                    let mut zs = vec![f32::INFINITY; (r.w * r.h) as usize];
                    let target = (r.x0 as i32, r.y0 as i32, r.w as usize, r.h as i32);
                    draw(tris, target, &mut zs, None);
                    for z in &mut zs {
                        if !z.is_finite() {
                            *z = 0.0;
                        }
                    }
                    zs
                };
                if let Some(r) = region_inside_image(&k, &p.mesh.prep, &o.pose, NEAR) {
                    let own;
                    let tris = match image {
                        Some(t) => &t[i],
                        None => {
                            own = Self::image_tris(scene, p, i);
                            &own
                        }
                    };
                    let zs = depth_in(r, tris);
                    return silhouette_from_region(i, o.instance_id, &k, Some(r), &zs, 0, 0);
                }
                let region = object_region(&ck, &p.mesh.prep, &o.pose);
                let mut zs = Vec::new();
                if let Some(r) = region {
                    let mut tris = Vec::new();
                    p.triangles(&ck, r, i as u32, &mut tris);
                    zs = depth_in(r, &tris);
                }
                silhouette_from_region(i, o.instance_id, &k, region, &zs, ox, oy)
            })
            .collect())
    }
}

/// Colour and camera-frame normal of triangle `tri` of `p` where the ray `d` (z = 1) meets it
/// at planar depth `z`: barycentrics of the hit, then [`surface_colour`].
fn surface(lights: &ShadeLights, p: &Placed, tri: u32, d: DVec3, z: f32) -> ([u8; 3], Vec3) {
    let prep = &p.mesh.prep;
    let t = prep.indices[tri as usize];
    let [a, b, c] = t.map(|i| p.cam[i as usize].as_dvec3());
    let pc = d * z as f64;
    // Barycentrics of the hit by areas in the triangle's plane, clamped to the triangle
    // (the coverage test put the ray inside it; clamping only absorbs rounding).
    let n = (b - a).cross(c - a);
    let nn = n.length_squared();
    let (mut w1, mut w2) = (1.0 / 3.0, 1.0 / 3.0);
    if nn > 0.0 {
        w1 = ((pc - a).cross(c - a).dot(n) / nn).clamp(0.0, 1.0);
        w2 = ((b - a).cross(pc - a).dot(n) / nn).clamp(0.0, 1.0);
        let sum = w1 + w2;
        if sum > 1.0 {
            w1 /= sum;
            w2 /= sum;
        }
    }
    let w = [(1.0 - w1 - w2) as f32, w1 as f32, w2 as f32];
    surface_colour(lights, prep, t, w, pc.as_vec3(), p.nm)
}

impl Renderer for RasterRenderer {
    fn backend_name(&self) -> String {
        "raster (CPU rasterizer)".into()
    }

    fn set_meshes(&mut self, meshes: &[bico_dataset::Mesh]) -> Result<(), RenderError> {
        self.meshes = meshes
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let prep = prepare_mesh(i, m)?;
                let outward = closed_outward(&prep.positions, &prep.indices);
                Ok(RasterMesh { prep, outward })
            })
            .collect::<Result<_, RenderError>>()?;
        Ok(())
    }

    fn render(&mut self, scene: &RenderScene) -> Result<Frame, RenderError> {
        let (frame, _) = self.frame_and_silhouettes(scene, 0, 1)?;
        Ok(frame)
    }

    fn render_silhouettes(
        &mut self,
        scene: &RenderScene,
        canvas_scale: u32,
    ) -> Result<Vec<Silhouette>, RenderError> {
        let clock = std::time::Instant::now();
        validate_scene(scene, self.meshes.len())?;
        let placed = self.place(scene, scene.objects.len());
        let out = Self::silhouettes(scene, &placed, None, canvas_scale);
        self.times
            .add("raster silhouettes", clock.elapsed().as_secs_f64());
        out
    }

    fn render_with_silhouettes(
        &mut self,
        scene: &RenderScene,
        silhouettes_of: usize,
        canvas_scale: u32,
    ) -> Result<(Frame, Vec<Silhouette>), RenderError> {
        self.frame_and_silhouettes(scene, silhouettes_of, canvas_scale)
    }

    fn take_phase_times(&mut self) -> PhaseTimes {
        std::mem::take(&mut self.times)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The corners and plane normal [`setup`] takes, from f32 camera-frame corners.
    fn corners(p: [Vec3; 3]) -> ([DVec3; 3], DVec3) {
        let q = p.map(|v| v.as_dvec3());
        (q, (q[1] - q[0]).cross(q[2] - q[0]))
    }

    /// A regular grid of `n × n` cells, each split into two triangles along a diagonal, with
    /// its vertices exactly on pixel centres (the hardest case for the tie rule) or offset.
    fn grid_tris(n: usize, origin: DVec2, step: f64, flip_every: usize) -> Vec<Tri> {
        let mut out = Vec::new();
        let v = |i: usize, j: usize| origin + DVec2::new(i as f64, j as f64) * step;
        let region = Region {
            x0: 0,
            y0: 0,
            w: 64,
            h: 64,
        };
        let mut push = |a: DVec2, b: DVec2, c: DVec2| {
            // Set up directly in screen space through a unit camera at z = 1.
            let k = Intrinsics::new(1.0, 1.0, 0.0, 0.0, 64, 64).unwrap();
            let p = [a, b, c].map(|s| Vec3::new(s.x as f32, s.y as f32, 1.0));
            let n = out.len() as u32;
            setup(&k, region, corners(p), Some([a, b, c]), (0, n), &mut out);
        };
        for i in 0..n {
            for j in 0..n {
                let (a, b, c, d) = (v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1));
                if (i + j) % flip_every.max(1) == 0 {
                    push(a, b, c);
                    push(a, c, d);
                } else {
                    push(a, b, d);
                    push(b, c, d);
                }
            }
        }
        out
    }

    #[test]
    fn edge_functions_are_exactly_antisymmetric() {
        let pts = [
            DVec2::new(0.1, 0.7),
            DVec2::new(3.3, -2.9),
            DVec2::new(1e5 + 0.3, 7.0),
            DVec2::new(-0.0, 1.0 / 3.0),
        ];
        for a in pts {
            for b in pts {
                if a == b {
                    continue;
                }
                let (ab, ba) = (Edge::new(a, b), Edge::new(b, a));
                assert_ne!(ab.owns, ba.owns, "{a} {b}");
                for p in pts.iter().map(|p| *p + DVec2::new(0.37, -1.1)) {
                    assert_eq!(ab.at(p), -ba.at(p), "{a} {b} {p}");
                    // The same sign as the plain orientation (which may round differently).
                    let o = orient(a, b, p);
                    if o.abs() > 1e-6 * (1.0 + p.length() * (b - a).length()) {
                        assert_eq!(ab.at(p) > 0.0, o > 0.0);
                    }
                }
            }
        }
    }

    #[test]
    fn shared_edges_cover_every_pixel_centre_exactly_once() {
        // Vertices on pixel centres (step 4), off them by a binary fraction, and by an
        // irrational-looking offset; diagonals in both directions.
        for (origin, step, flip) in [
            (DVec2::new(8.0, 8.0), 4.0, 1),
            (DVec2::new(8.0, 8.0), 4.0, 2),
            (DVec2::new(8.25, 7.5), 3.5, 3),
            (DVec2::new(8.3137, 7.77), 3.0719, 2),
        ] {
            let n = 10;
            let tris = grid_tris(n, origin, step, flip);
            let end = origin + DVec2::splat(n as f64 * step);
            for y in 0..64 {
                for x in 0..64 {
                    let p = DVec2::new(x as f64, y as f64);
                    let count = tris.iter().filter(|t| t.covers(p)).count();
                    let strictly_inside =
                        p.x > origin.x && p.y > origin.y && p.x < end.x && p.y < end.y;
                    if strictly_inside {
                        assert_eq!(count, 1, "pixel {p} of grid {origin} {step} {flip}");
                    } else {
                        assert!(count <= 1, "pixel {p} covered {count} times");
                    }
                }
            }
        }
    }

    #[test]
    fn near_plane_cut_keeps_the_part_in_front() {
        // A triangle from z = -1 to z = 2: only the part with z >= NEAR is set up, as at most
        // two triangles, each in the original triangle's plane.
        let k = Intrinsics::new(100.0, 100.0, 32.0, 32.0, 64, 64).unwrap();
        let region = Region {
            x0: 0,
            y0: 0,
            w: 64,
            h: 64,
        };
        let p = [
            Vec3::new(-0.5, -0.5, 2.0),
            Vec3::new(0.5, -0.5, 2.0),
            Vec3::new(0.0, 0.5, -1.0),
        ];
        let mut out = Vec::new();
        setup(&k, region, corners(p), None, (0, 0), &mut out);
        assert!(!out.is_empty() && out.len() <= 2);
        for t in &out {
            for y in t.y0..=t.y1 {
                for x in t.x0..=t.x1 {
                    let p = DVec2::new(x as f64, y as f64);
                    if t.covers(p) {
                        let z = t.depth(p).expect("in front");
                        assert!(z >= NEAR as f64 * 0.999, "z {z} at ({x}, {y})");
                    }
                }
            }
        }
        // Wholly behind the near plane: nothing.
        let behind = p.map(|v| Vec3::new(v.x, v.y, 0.005));
        let mut none = Vec::new();
        setup(&k, region, corners(behind), None, (0, 0), &mut none);
        assert!(none.is_empty());
    }
}
