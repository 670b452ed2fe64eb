//! Off-screen rendering of RGB-D frames with exact ground truth: one [`Renderer`] trait, the
//! same outputs per frame from three backends: wgpu; a CPU ray caster ([`CpuRenderer`]), the
//! oracle of the tests and the fallback when no GPU adapter exists; and a CPU rasterizer
//! ([`RasterRenderer`]), the fast choice on a machine without a GPU, held to the oracle by the
//! same cross-checks as wgpu.
//!
//! Conventions, shared by every backend and the rest of bico:
//! - OpenCV camera axes (x right, y down, z forward); poses map model to camera, metres.
//! - Pixel `(u, v)` has its centre at the integer coordinates `(u, v)`: a point projecting to
//!   `u = 10.0` is sampled by the centre of pixel column 10. The projection is built exactly from
//!   the intrinsics (off-centre principal point, `fx ≠ fy`); there is no near-plane drift.
//! - Depth is **planar z in metres** (never the ray distance), 0 for background.
//! - Instance ids are 1-based; 0 is background.
//! - Shading is Blinn-Phong in linear light, written as 8-bit sRGB (the formula is in
//!   [`shade`], mirrored line by line in `shader.wgsl`).
//!
//! This module never writes files and never decides what a scene contains: callers build the
//! [`RenderScene`]; the BOP writer turns [`Frame`]s into files.

use bico_dataset::{DepthMap, Intrinsics, Mesh, Pose32};
use glam::{DVec3, Vec2, Vec3};

pub mod cpu;
pub mod gpu;
pub mod raster;

pub use cpu::CpuRenderer;
pub use gpu::WgpuRenderer;
pub use raster::RasterRenderer;

/// Errors of rendering.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No wgpu adapter could be created (no driver, or none suitable).
    #[error("no wgpu adapter: {0}")]
    NoAdapter(String),
    /// A device-side failure (device lost, out of memory, validation error).
    #[error("wgpu error: {0}")]
    Gpu(String),
    /// A scene object names a mesh that was not uploaded with `set_meshes`.
    #[error("object {object} refers to mesh {mesh_index}, but only {mesh_count} meshes are set")]
    MeshIndex {
        /// Position of the object in `RenderScene::objects`.
        object: usize,
        /// The mesh index it asked for.
        mesh_index: usize,
        /// Number of meshes set.
        mesh_count: usize,
    },
    /// A mesh cannot be rendered (no triangles, an index out of range, attributes of the wrong
    /// length, a non-finite position).
    #[error("mesh {index}: {reason}")]
    BadMesh {
        /// Position of the mesh in the slice given to `set_meshes`.
        index: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// A scene value is unusable (non-finite pose, instance id 0, zero canvas scale).
    #[error("bad scene: {0}")]
    BadScene(String),
}

/// One object instance in a scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderObject {
    /// Index into the meshes given to [`Renderer::set_meshes`].
    pub mesh_index: usize,
    /// Model to camera, metres, OpenCV axes.
    pub pose: Pose32,
    /// 1-based instance id written to the id buffer (0 is background, so 0 is rejected).
    pub instance_id: u32,
}

/// A light, in the camera frame. Colours are linear RGB; there is no distance fall-off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Light {
    /// A point light at `position` (camera frame, metres).
    Point {
        /// Camera-frame position, metres.
        position: Vec3,
        /// Linear RGB colour.
        colour: [f32; 3],
        /// Scale of the colour.
        intensity: f32,
    },
    /// A directional light travelling along `direction` (camera frame, need not be unit).
    Directional {
        /// Direction the light travels in, camera frame.
        direction: Vec3,
        /// Linear RGB colour.
        colour: [f32; 3],
        /// Scale of the colour.
        intensity: f32,
    },
}

/// At most this many lights are used per frame (extra lights are ignored with a warning).
pub const MAX_LIGHTS: usize = 8;

/// Everything needed to render one frame, given meshes already set on the renderer.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderScene {
    /// Intrinsics and image size.
    pub camera: Intrinsics,
    /// Object instances.
    pub objects: Vec<RenderObject>,
    /// Lights, camera frame (at most [`MAX_LIGHTS`] are used).
    pub lights: Vec<Light>,
    /// Ambient light, linear RGB, multiplied by the albedo.
    pub ambient: [f32; 3],
    /// Specular strength (0 = matte).
    pub specular: f32,
    /// Blinn-Phong exponent.
    pub shininess: f32,
    /// Background colour, 8-bit sRGB, written exactly where no object is seen.
    pub background: [u8; 3],
    /// Whether [`Frame::normals`] is filled.
    pub normals: bool,
}

impl RenderScene {
    /// A scene with no objects, one white point light at the camera centre, ambient 0.25,
    /// specular 0.2 with shininess 32, black background and normals on.
    pub fn new(camera: Intrinsics) -> Self {
        Self {
            camera,
            objects: Vec::new(),
            lights: vec![Light::Point {
                position: Vec3::ZERO,
                colour: [1.0; 3],
                intensity: 0.8,
            }],
            ambient: [0.25; 3],
            specular: 0.2,
            shininess: 32.0,
            background: [0, 0, 0],
            normals: true,
        }
    }
}

/// One rendered frame. All images are `camera.width × camera.height`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Colour, 8-bit sRGB.
    pub rgb: image::RgbImage,
    /// Planar z in metres, 0 for background.
    pub depth: DepthMap,
    /// Instance id per pixel, 0 for background.
    pub instance: Vec<u32>,
    /// Camera-frame unit normals of the seen surface, turned towards the camera (zero vector
    /// for background). `None` when the scene asked for none. The wgpu backend stores them
    /// octahedral-packed in 2×16 bits (error below 1e-4 rad).
    pub normals: Option<Vec<Vec3>>,
}

/// One object's full (amodal) silhouette, rendered alone on an enlarged canvas.
///
/// The in-image depth is kept only over [`window`](Silhouette::window), a rectangle of the image
/// that holds every in-image silhouette pixel (an object covers a small part of the image: a
/// full-image map per object would cost more to allocate and clear than to render).
#[derive(Debug, Clone, PartialEq)]
pub struct Silhouette {
    /// Position of the object in `RenderScene::objects`.
    pub object: usize,
    /// Its instance id.
    pub instance_id: u32,
    /// Silhouette pixels on the whole `scale·W × scale·H` canvas (truncated part included).
    pub px_count_all: u64,
    /// Inclusive `[x_min, y_min, x_max, y_max]` of the canvas silhouette, shifted back to image
    /// pixel coordinates; not clipped (may be negative or past the image). `None` when empty.
    pub bbox: Option<[i64; 4]>,
    /// Image size `[W, H]`, pixels.
    pub image_size: [u32; 2],
    /// `[x0, y0, w, h]`: the image pixels `[x0, x0 + w) × [y0, y0 + h)` that [`depth`] covers;
    /// every in-image silhouette pixel lies inside (w = h = 0 when none does).
    ///
    /// [`depth`]: Silhouette::depth
    pub window: [u32; 4],
    /// Planar z in metres of the object alone over `window` (`w × h`), 0 outside its
    /// silhouette.
    pub depth: DepthMap,
}

impl Silhouette {
    /// Planar z of the object alone at image pixel `(u, v)`, metres; 0 outside its silhouette.
    pub fn depth_at(&self, u: u32, v: u32) -> f32 {
        let [x0, y0, w, h] = self.window;
        if u < x0 || v < y0 || u - x0 >= w || v - y0 >= h {
            return 0.0;
        }
        self.depth.data[((v - y0) * w + (u - x0)) as usize]
    }

    /// The in-image depth as a full `W × H` map (0 outside the silhouette).
    pub fn image_depth(&self) -> DepthMap {
        let [iw, ih] = self.image_size;
        let [x0, y0, w, _] = self.window;
        let mut out = DepthMap::zeros(iw, ih);
        if w > 0 {
            for (r, row) in self.depth.data.chunks_exact(w as usize).enumerate() {
                let start = (y0 as usize + r) * iw as usize + x0 as usize;
                out.data[start..start + w as usize].copy_from_slice(row);
            }
        }
        out
    }

    /// The in-image amodal mask (`W × H`), 255 inside, 0 outside.
    pub fn mask(&self) -> image::GrayImage {
        let d = self.image_depth();
        let data = d
            .data
            .iter()
            .map(|&z| if z > 0.0 { 255 } else { 0 })
            .collect();
        image::GrayImage::from_raw(d.width, d.height, data).expect("depth has width*height values")
    }

    /// Number of silhouette pixels inside the image.
    pub fn px_count_in_image(&self) -> u64 {
        self.depth.data.iter().filter(|&&z| z > 0.0).count() as u64
    }
}

/// A renderer: meshes are set once, then frames are rendered many times.
pub trait Renderer: Send {
    /// "wgpu (<adapter name>, <api>)" or "cpu (parry3d ray casting)".
    fn backend_name(&self) -> String;
    /// Uploads the meshes of a scene (replacing earlier ones). Objects refer to them by index.
    fn set_meshes(&mut self, meshes: &[Mesh]) -> Result<(), RenderError>;
    /// Renders colour, depth, instance ids and (if asked) normals of the whole scene.
    fn render(&mut self, scene: &RenderScene) -> Result<Frame, RenderError>;
    /// Renders each object alone on a `canvas_scale·W × canvas_scale·H` canvas whose principal
    /// point is shifted by `((scale−1)/2·W, (scale−1)/2·H)` (BOP's `calc_gt_info` uses scale 3:
    /// a shift of `(W, H)`), one [`Silhouette`] per object in scene order. `canvas_scale` must be
    /// odd so that the image sits in the canvas centre.
    fn render_silhouettes(
        &mut self,
        scene: &RenderScene,
        canvas_scale: u32,
    ) -> Result<Vec<Silhouette>, RenderError>;
    /// [`render`](Renderer::render) of the whole scene and
    /// [`render_silhouettes`](Renderer::render_silhouettes) of its first `silhouettes_of`
    /// objects (all of them when it exceeds their number), in one call: what the generator's
    /// render thread needs per frame (its annotated objects come first, distractors after).
    /// The results are those of the two calls. The default makes the two calls; the wgpu
    /// backend does it in one submission and derives the silhouettes of objects that project
    /// wholly inside the image from the main pass.
    fn render_with_silhouettes(
        &mut self,
        scene: &RenderScene,
        silhouettes_of: usize,
        canvas_scale: u32,
    ) -> Result<(Frame, Vec<Silhouette>), RenderError> {
        let frame = self.render(scene)?;
        let mut annotated = scene.clone();
        annotated.objects.truncate(silhouettes_of);
        let silhouettes = self.render_silhouettes(&annotated, canvas_scale)?;
        Ok((frame, silhouettes))
    }
    /// Seconds spent in each internal phase since the last call (then reset), in a fixed
    /// order; for profiling only (`bico bench render`). The default reports nothing.
    fn take_phase_times(&mut self) -> PhaseTimes {
        PhaseTimes::default()
    }
}

/// Wall-clock seconds accumulated per named phase, in first-seen order. A profiling aid: it
/// never changes what is rendered.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PhaseTimes {
    /// `(phase name, seconds)`.
    pub phases: Vec<(&'static str, f64)>,
}

impl PhaseTimes {
    /// Adds `secs` to phase `name` (appending it when new).
    pub fn add(&mut self, name: &'static str, secs: f64) {
        match self.phases.iter_mut().find(|(n, _)| *n == name) {
            Some((_, s)) => *s += secs,
            None => self.phases.push((name, secs)),
        }
    }

    /// Adds the time since `*t` to phase `name` and moves `*t` to now.
    pub fn lap(&mut self, name: &'static str, t: &mut std::time::Instant) {
        let now = std::time::Instant::now();
        self.add(name, (now - *t).as_secs_f64());
        *t = now;
    }
}

/// Which backend to use. [`Backend::Auto`] takes wgpu whenever an adapter exists, a software
/// one included (it then warns that [`Backend::Raster`] is faster on such a machine).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// wgpu; an error when no adapter exists.
    Wgpu,
    /// The CPU ray caster (the oracle).
    Cpu,
    /// The CPU rasterizer: the fast choice without a GPU.
    Raster,
    /// wgpu when an adapter exists, else the CPU.
    #[default]
    Auto,
}

/// Creates a renderer. With [`Backend::Auto`], falls back to the CPU when no wgpu adapter can be
/// created; which backend ran is logged with `tracing::info`.
pub fn create_renderer(backend: Backend) -> Result<Box<dyn Renderer>, RenderError> {
    let r: Box<dyn Renderer> = match backend {
        Backend::Cpu => Box::new(CpuRenderer::new()),
        Backend::Raster => Box::new(RasterRenderer::new()),
        Backend::Wgpu => Box::new(WgpuRenderer::new()?),
        Backend::Auto => match WgpuRenderer::new() {
            Ok(r) => {
                // Once a process: a study runs many jobs.
                static HINT: std::sync::Once = std::sync::Once::new();
                if r.is_software() {
                    HINT.call_once(|| {
                        tracing::warn!(
                            "{} is a software rasterizer: `--backend raster` (the CPU rasterizer) \
                         renders the same frames faster on this machine",
                            r.backend_name()
                        )
                    });
                }
                Box::new(r)
            }
            Err(e) => {
                tracing::info!("no wgpu adapter ({e}); falling back to the CPU renderer");
                Box::new(CpuRenderer::new())
            }
        },
    };
    tracing::info!("rendering with {}", r.backend_name());
    Ok(r)
}

// ---------------------------------------------------------------------------------------------
// Shared helpers: validation, regions, shading.

/// Per-mesh data every backend derives once in `set_meshes`.
#[derive(Debug, Clone)]
pub(crate) struct PreparedMesh {
    pub positions: Vec<Vec3>,
    pub indices: Vec<[u32; 3]>,
    /// Unit vertex normals (given, or area-weighted from the faces).
    pub normals: Vec<Vec3>,
    /// Linear RGB albedo per vertex (vertex colours, or grey).
    pub albedo: Vec<[f32; 3]>,
    /// Texture coordinates (u right, v up), zero when the mesh has none.
    pub uvs: Vec<Vec2>,
    /// The texture, when the mesh has one and uvs.
    pub texture: Option<image::RgbImage>,
    /// Bounding sphere in the model frame.
    pub centre: Vec3,
    pub radius: f32,
    /// Axis-aligned bounds in the model frame.
    pub min: Vec3,
    pub max: Vec3,
}

impl PreparedMesh {
    /// The 8 corners of the model-frame bounding box, in the camera frame under `pose`.
    pub(crate) fn box_corners(&self, pose: &Pose32) -> [DVec3; 8] {
        std::array::from_fn(|i| {
            let c = Vec3::new(
                if i & 1 == 0 { self.min.x } else { self.max.x },
                if i & 2 == 0 { self.min.y } else { self.max.y },
                if i & 4 == 0 { self.min.z } else { self.max.z },
            );
            pose.apply(c).as_dvec3()
        })
    }
}

/// The albedo of a mesh with neither vertex colours nor a texture (linear).
pub(crate) const DEFAULT_ALBEDO: f32 = 0.5;

pub(crate) fn prepare_mesh(index: usize, m: &Mesh) -> Result<PreparedMesh, RenderError> {
    let bad = |reason: String| RenderError::BadMesh { index, reason };
    let n = m.positions.len();
    if m.indices.is_empty() {
        return Err(bad("no triangles".into()));
    }
    if let Some(p) = m.positions.iter().position(|p| !p.is_finite()) {
        return Err(bad(format!("position {p} is not finite")));
    }
    if let Some(t) = m
        .indices
        .iter()
        .position(|t| t.iter().any(|&i| i as usize >= n))
    {
        return Err(bad(format!(
            "triangle {t} has an index past the {n} positions"
        )));
    }
    for (name, len) in [
        ("normals", m.normals.as_ref().map(|v| v.len())),
        ("colors", m.colors.as_ref().map(|v| v.len())),
        ("uvs", m.uvs.as_ref().map(|v| v.len())),
    ] {
        if let Some(len) = len {
            if len != n {
                return Err(bad(format!("{name} has {len} entries for {n} positions")));
            }
        }
    }
    let normals = match &m.normals {
        Some(ns) if ns.iter().all(|v| v.is_finite()) => ns
            .iter()
            .map(|v| v.try_normalize().unwrap_or(Vec3::Z))
            .collect(),
        _ => face_weighted_normals(&m.positions, &m.indices),
    };
    let albedo = match &m.colors {
        Some(c) => c
            .iter()
            .map(|c| {
                [
                    srgb_to_linear(c[0]),
                    srgb_to_linear(c[1]),
                    srgb_to_linear(c[2]),
                ]
            })
            .collect(),
        None => vec![[DEFAULT_ALBEDO; 3]; n],
    };
    let texture = match (&m.texture, &m.uvs) {
        (Some(t), Some(_)) if t.width() > 0 && t.height() > 0 => Some(t.clone()),
        _ => None,
    };
    let uvs = m.uvs.clone().unwrap_or_else(|| vec![Vec2::ZERO; n]);
    let used: Vec<Vec3> = m
        .indices
        .iter()
        .flatten()
        .map(|&i| m.positions[i as usize])
        .collect();
    let (min, max) = used.iter().fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(a, b), p| (a.min(*p), b.max(*p)),
    );
    let centre = (min + max) * 0.5;
    let radius = used
        .iter()
        .map(|p| p.distance(centre))
        .fold(0.0f32, f32::max);
    Ok(PreparedMesh {
        positions: m.positions.clone(),
        indices: m.indices.clone(),
        normals,
        albedo,
        uvs,
        texture,
        centre,
        radius,
        min,
        max,
    })
}

/// Welds vertices with bit-identical positions: for each vertex its welded index (welded
/// vertices numbered in order of first occurrence), and for each welded vertex the first
/// original vertex at its position.
pub(crate) fn weld_by_position(positions: &[Vec3]) -> (Vec<u32>, Vec<usize>) {
    let mut weld: std::collections::HashMap<[u32; 3], u32> =
        std::collections::HashMap::with_capacity(positions.len());
    let mut first = Vec::new();
    let ids = positions
        .iter()
        .enumerate()
        .map(|(vi, p)| {
            let next = first.len() as u32;
            let id = *weld.entry(p.to_array().map(f32::to_bits)).or_insert(next);
            if id == next {
                first.push(vi);
            }
            id
        })
        .collect();
    (ids, first)
}

/// Which side of a closed mesh's triangles faces out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Outward {
    /// Counter-clockwise (right-handed) triangles face out: positive enclosed volume.
    CounterClockwise,
    /// Clockwise triangles face out: negative enclosed volume.
    Clockwise,
}

/// The outward side of `indices` when the surface is a closed, consistently oriented manifold,
/// else `None`. Vertices are welded by exact position first (seams that duplicate a vertex for
/// its uv or normal do not open the surface); triangles with a repeated welded vertex have no
/// area and are left out. Closed, consistent and manifold means every directed edge occurs
/// exactly once and its reverse exactly once. Then, for a surface that does not pass through
/// itself, the first surface a ray from outside the enclosed volume meets faces out, so culling
/// the inward-facing triangles changes no pixel. A zero enclosed volume gives `None`.
pub(crate) fn closed_outward(positions: &[Vec3], indices: &[[u32; 3]]) -> Option<Outward> {
    use std::collections::HashMap;
    let (ids, _) = weld_by_position(positions);
    let mut edges: HashMap<(u32, u32), u32> = HashMap::with_capacity(3 * indices.len());
    let mut volume = 0.0f64;
    for t in indices {
        let w = t.map(|i| ids[i as usize]);
        if w[0] == w[1] || w[1] == w[2] || w[0] == w[2] {
            continue;
        }
        for k in 0..3 {
            *edges.entry((w[k], w[(k + 1) % 3])).or_insert(0) += 1;
        }
        let [a, b, c] = t.map(|i| positions[i as usize].as_dvec3());
        volume += a.dot(b.cross(c));
    }
    if edges.is_empty() {
        return None;
    }
    let closed = edges
        .iter()
        .all(|(&(u, v), &n)| n == 1 && edges.get(&(v, u)) == Some(&1));
    if !closed || volume == 0.0 || !volume.is_finite() {
        return None;
    }
    Some(if volume > 0.0 {
        Outward::CounterClockwise
    } else {
        Outward::Clockwise
    })
}

fn face_weighted_normals(pos: &[Vec3], idx: &[[u32; 3]]) -> Vec<Vec3> {
    let mut acc = vec![Vec3::ZERO; pos.len()];
    for t in idx {
        let [a, b, c] = t.map(|i| pos[i as usize]);
        let n = (b - a).cross(c - a); // length = twice the area: area weighting
        for &i in t {
            acc[i as usize] += n;
        }
    }
    acc.into_iter()
        .map(|v| v.try_normalize().unwrap_or(Vec3::Z))
        .collect()
}

pub(crate) fn validate_scene(scene: &RenderScene, mesh_count: usize) -> Result<(), RenderError> {
    for (i, o) in scene.objects.iter().enumerate() {
        if o.mesh_index >= mesh_count {
            return Err(RenderError::MeshIndex {
                object: i,
                mesh_index: o.mesh_index,
                mesh_count,
            });
        }
        if o.instance_id == 0 {
            return Err(RenderError::BadScene(format!(
                "object {i} has instance id 0 (reserved for background)"
            )));
        }
        if !o.pose.r.is_finite() || !o.pose.t.is_finite() || o.pose.r.determinant().abs() < 1e-6 {
            return Err(RenderError::BadScene(format!(
                "object {i} has a non-finite or singular pose"
            )));
        }
    }
    if scene.lights.len() > MAX_LIGHTS {
        tracing::warn!(
            "{} lights given; only the first {MAX_LIGHTS} are used",
            scene.lights.len()
        );
    }
    Ok(())
}

/// A pixel rectangle `[x0, x0+w) × [y0, y0+h)` of a (possibly enlarged) image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Region {
    pub x0: u32,
    pub y0: u32,
    pub w: u32,
    pub h: u32,
}

/// The canvas of `render_silhouettes`: intrinsics of the enlarged image, and the image's offset
/// on it.
pub(crate) fn canvas(
    camera: &Intrinsics,
    scale: u32,
) -> Result<(Intrinsics, u32, u32), RenderError> {
    if scale == 0 || scale.is_multiple_of(2) {
        return Err(RenderError::BadScene(format!(
            "canvas scale must be odd and positive, got {scale}"
        )));
    }
    let ox = (scale - 1) / 2 * camera.width;
    let oy = (scale - 1) / 2 * camera.height;
    let k = Intrinsics {
        cx: camera.cx + ox as f64,
        cy: camera.cy + oy as f64,
        width: camera.width * scale,
        height: camera.height * scale,
        ..*camera
    };
    Ok((k, ox, oy))
}

/// A conservative pixel region of `camera` that contains the projection of the mesh's bounding
/// box under `pose` (one pixel of margin), clipped to the image; `None` when it is empty or
/// wholly behind the camera. When a box corner is behind the near plane, the whole image.
pub(crate) fn object_region(
    camera: &Intrinsics,
    mesh: &PreparedMesh,
    pose: &Pose32,
) -> Option<Region> {
    let full = Region {
        x0: 0,
        y0: 0,
        w: camera.width,
        h: camera.height,
    };
    let (mut umin, mut vmin, mut umax, mut vmax) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    let mut all_behind = true;
    let corners = mesh.box_corners(pose);
    for p in corners {
        if p.z > 0.0 {
            all_behind = false;
        }
        if p.z < 1e-4 {
            continue;
        }
        let uv = camera.project(p)?;
        umin = umin.min(uv.x);
        vmin = vmin.min(uv.y);
        umax = umax.max(uv.x);
        vmax = vmax.max(uv.y);
    }
    if all_behind {
        return None;
    }
    // The corners are f32 values: compare as the f32 they are.
    let any_near = corners.iter().any(|p| (p.z as f32) < 1e-4);
    if any_near {
        return Some(full);
    }
    let x0 = (umin - 1.0).floor().max(0.0);
    let y0 = (vmin - 1.0).floor().max(0.0);
    let x1 = (umax + 1.0).ceil().min(camera.width as f64 - 1.0);
    let y1 = (vmax + 1.0).ceil().min(camera.height as f64 - 1.0);
    if x1 < x0 || y1 < y0 {
        return None;
    }
    Some(Region {
        x0: x0 as u32,
        y0: y0 as u32,
        w: (x1 - x0) as u32 + 1,
        h: (y1 - y0) as u32 + 1,
    })
}

/// Whether every corner of the mesh's model-frame bounding box lies more than 1e-4 m in front
/// of the near plane `near` (planar z, metres) under `pose`: then the camera centre (z = 0) is
/// outside the box, so outside the volume the mesh encloses, and the near plane cuts no part
/// of it.
pub(crate) fn box_in_front(mesh: &PreparedMesh, pose: &Pose32, near: f32) -> bool {
    mesh.box_corners(pose)
        .iter()
        .all(|p| p.z.is_finite() && p.z > near as f64 + 1e-4)
}

/// The region of `camera`'s image that holds the whole silhouette of the mesh under `pose`,
/// when there is one: the projected bounding box (8 corners, one pixel of margin), provided
/// every corner lies more than 1e-4 m in front of the near plane `near` (metres, planar z) and
/// the box lies wholly inside the image. `None` otherwise (the silhouette may leave the image,
/// or reach behind the near plane). Then the silhouette on any enlarged canvas is this region's
/// silhouette, shifted: its pixel count and box need no canvas.
pub(crate) fn region_inside_image(
    camera: &Intrinsics,
    mesh: &PreparedMesh,
    pose: &Pose32,
    near: f32,
) -> Option<Region> {
    let (mut umin, mut vmin, mut umax, mut vmax) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in mesh.box_corners(pose) {
        if !p.z.is_finite() || p.z <= near as f64 + 1e-4 {
            return None;
        }
        let uv = camera.project(p)?;
        umin = umin.min(uv.x);
        vmin = vmin.min(uv.y);
        umax = umax.max(uv.x);
        vmax = vmax.max(uv.y);
    }
    let x0 = (umin - 1.0).floor();
    let y0 = (vmin - 1.0).floor();
    let x1 = (umax + 1.0).ceil();
    let y1 = (vmax + 1.0).ceil();
    let inside = x0 >= 0.0
        && y0 >= 0.0
        && x1 <= camera.width as f64 - 1.0
        && y1 <= camera.height as f64 - 1.0;
    inside.then(|| Region {
        x0: x0 as u32,
        y0: y0 as u32,
        w: (x1 - x0) as u32 + 1,
        h: (y1 - y0) as u32 + 1,
    })
}

/// Crops a silhouette rendered on a canvas region into a [`Silhouette`].
/// `zs` holds the region's planar depths (row-major `region.w × region.h`); the canvas pixel
/// `(x, y)` is the image pixel `(x − ox, y − oy)`. The window is the region clipped to the image.
pub(crate) fn silhouette_from_region(
    object: usize,
    instance_id: u32,
    camera: &Intrinsics,
    region: Option<Region>,
    zs: &[f32],
    ox: u32,
    oy: u32,
) -> Silhouette {
    let (iw, ih) = (camera.width as i64, camera.height as i64);
    let mut window = [0u32; 4];
    if let Some(r) = region {
        let x0 = (r.x0 as i64 - ox as i64).max(0);
        let y0 = (r.y0 as i64 - oy as i64).max(0);
        let x1 = (r.x0 as i64 + r.w as i64 - ox as i64).min(iw);
        let y1 = (r.y0 as i64 + r.h as i64 - oy as i64).min(ih);
        if x1 > x0 && y1 > y0 {
            window = [x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32];
        }
    }
    let [wx0, wy0, ww, wh] = window.map(|c| c as i64);
    let mut depth = DepthMap::zeros(ww as u32, wh as u32);
    let mut count = 0u64;
    let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
    if let Some(r) = region {
        for ry in 0..r.h {
            for rx in 0..r.w {
                let z = zs[(ry * r.w + rx) as usize];
                if z <= 0.0 {
                    continue;
                }
                count += 1;
                let u = (r.x0 + rx) as i64 - ox as i64;
                let v = (r.y0 + ry) as i64 - oy as i64;
                x0 = x0.min(u);
                y0 = y0.min(v);
                x1 = x1.max(u);
                y1 = y1.max(v);
                if u >= wx0 && v >= wy0 && u < wx0 + ww && v < wy0 + wh {
                    depth.set((u - wx0) as u32, (v - wy0) as u32, z);
                }
            }
        }
    }
    Silhouette {
        object,
        instance_id,
        px_count_all: count,
        bbox: (count > 0).then_some([x0, y0, x1, y1]),
        image_size: [camera.width, camera.height],
        window,
        depth,
    }
}

/// sRGB (8-bit) to linear: the exact piecewise formula ([`srgb_to_linear_formula`]),
/// tabulated.
pub fn srgb_to_linear(c: u8) -> f32 {
    static TABLE: std::sync::LazyLock<[f32; 256]> =
        std::sync::LazyLock::new(|| std::array::from_fn(|c| srgb_to_linear_formula(c as u8)));
    TABLE[c as usize]
}

/// sRGB (8-bit) to linear, the exact piecewise formula.
fn srgb_to_linear_formula(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Buckets of the coarse table of [`linear_to_srgb`] over [0, 1].
const SRGB_BUCKETS: usize = 4096;

/// The tables of [`linear_to_srgb`]: `thresholds[k]` is the smallest `c` in [0, 1] where
/// [`linear_to_srgb_formula`] reaches `k + 1`; `coarse[i]` is its value at `i / SRGB_BUCKETS`.
struct SrgbTables {
    thresholds: [f32; 255],
    coarse: [u8; SRGB_BUCKETS + 1],
}

static SRGB_TABLES: std::sync::LazyLock<SrgbTables> = std::sync::LazyLock::new(|| {
    // The formula is non-decreasing in c, and non-negative f32 order as their bits do:
    // bisect the bits of [0, 1] for each level.
    let thresholds = std::array::from_fn(|k| {
        let level = k as u8 + 1;
        let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if linear_to_srgb_formula(f32::from_bits(mid)) >= level {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        f32::from_bits(lo)
    });
    let coarse = std::array::from_fn(|i| linear_to_srgb_formula(i as f32 / SRGB_BUCKETS as f32));
    SrgbTables { thresholds, coarse }
});

/// Linear to 8-bit sRGB, clamped, rounded to nearest (what an `Rgba8UnormSrgb` target does):
/// [`linear_to_srgb_formula`], from tables (the level at the bucket's start, then up past
/// every threshold at or below `c`; a bucket spans less than one level). The same value as the
/// formula wherever the formula is monotonic (checked densely in the tests).
pub fn linear_to_srgb(c: f32) -> u8 {
    if c.is_nan() || c <= 0.0 {
        return 0;
    }
    if c >= 1.0 {
        return 255;
    }
    let t = &*SRGB_TABLES;
    let mut level = t.coarse[(c * SRGB_BUCKETS as f32) as usize];
    while level < 255 && t.thresholds[level as usize] <= c {
        level += 1;
    }
    level
}

/// Linear to 8-bit sRGB, clamped, rounded to nearest: the formula (mirrored in the shaders).
fn linear_to_srgb_formula(c: f32) -> u8 {
    let c = c.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5).floor().clamp(0.0, 255.0) as u8
}

/// The shading formula (linear RGB): Blinn-Phong with the camera at the origin.
/// `p` camera-frame point, `n` unit normal already turned towards the camera, `albedo` linear.
/// For each light `L` (unit, towards the light) with radiance `c·intensity`:
/// `albedo·(ambient + Σ max(n·L, 0)·c) + specular·Σ [n·L > 0] max(n·H, 0)^shininess·c`,
/// `H = normalize(L + V)`, `V = normalize(−p)`. Point lights have no distance fall-off.
/// (A renderer shading many points prepares the lights once with [`ShadeLights`].)
pub fn shade(scene: &RenderScene, p: Vec3, n: Vec3, albedo: [f32; 3]) -> [f32; 3] {
    ShadeLights::new(scene).shade(p, n, albedo)
}

/// A scene's lights and material prepared once for [`shade`]: each light's radiance, and a
/// directional light's unit direction towards it (the same values [`shade`] would compute
/// per point, so the result is the same to the bit).
pub(crate) struct ShadeLights {
    lights: Vec<(ShadeLight, Vec3)>,
    ambient: Vec3,
    specular: f32,
    shininess: f32,
}

enum ShadeLight {
    /// A point light at this camera-frame position.
    At(Vec3),
    /// A directional light: the unit vector towards it.
    Towards(Vec3),
}

impl ShadeLights {
    pub(crate) fn new(scene: &RenderScene) -> Self {
        let lights = scene
            .lights
            .iter()
            .take(MAX_LIGHTS)
            .map(|light| match *light {
                Light::Point {
                    position,
                    colour,
                    intensity,
                } => (ShadeLight::At(position), Vec3::from(colour) * intensity),
                Light::Directional {
                    direction,
                    colour,
                    intensity,
                } => (
                    ShadeLight::Towards((-direction).normalize_or_zero()),
                    Vec3::from(colour) * intensity,
                ),
            })
            .collect();
        ShadeLights {
            lights,
            ambient: Vec3::from(scene.ambient),
            specular: scene.specular,
            shininess: scene.shininess,
        }
    }

    /// [`shade`] of point `p`.
    pub(crate) fn shade(&self, p: Vec3, n: Vec3, albedo: [f32; 3]) -> [f32; 3] {
        let v = (-p).normalize_or_zero();
        let mut diffuse = self.ambient;
        let mut spec = Vec3::ZERO;
        for (light, c) in &self.lights {
            let l = match *light {
                ShadeLight::At(position) => (position - p).normalize_or_zero(),
                ShadeLight::Towards(l) => l,
            };
            let ndl = n.dot(l);
            if ndl > 0.0 {
                diffuse += *c * ndl;
                let h = (l + v).normalize_or_zero();
                spec += *c * n.dot(h).max(0.0).powf(self.shininess);
            }
        }
        let out = Vec3::from(albedo) * diffuse + spec * self.specular;
        out.to_array()
    }
}

/// The 8-bit sRGB colour and the camera-frame unit normal (turned towards the camera) of the
/// surface point `pc` (camera frame) of triangle `tri` of `prep` with barycentric weights `w`:
/// interpolated normal (through the normal matrix `nm`), texture or vertex albedo, [`shade`].
/// The CPU backends' common last step.
pub(crate) fn surface_colour(
    lights: &ShadeLights,
    prep: &PreparedMesh,
    tri: [u32; 3],
    w: [f32; 3],
    pc: Vec3,
    nm: glam::Mat3,
) -> ([u8; 3], Vec3) {
    let [i0, i1, i2] = tri.map(|i| i as usize);
    let [w0, w1, w2] = w;
    let normal = prep.normals[i0] * w0 + prep.normals[i1] * w1 + prep.normals[i2] * w2;
    let mut n = (nm * normal).normalize_or_zero();
    if n.dot(-pc) < 0.0 {
        n = -n;
    }
    let albedo = if let Some(tex) = &prep.texture {
        let uv = prep.uvs[i0] * w0 + prep.uvs[i1] * w1 + prep.uvs[i2] * w2;
        sample_texture(tex, uv)
    } else {
        let al = |i: usize| Vec3::from(prep.albedo[i]);
        (al(i0) * w0 + al(i1) * w1 + al(i2) * w2).to_array()
    };
    (lights.shade(pc, n, albedo).map(linear_to_srgb), n)
}

/// Bilinear texture lookup in linear light with repeat addressing, `uv` with v up (texel row 0
/// at v = 1), texel centres at half-integers, as a GPU sampler with linear filtering does.
pub(crate) fn sample_texture(tex: &image::RgbImage, uv: Vec2) -> [f32; 3] {
    let (w, h) = (tex.width() as f32, tex.height() as f32);
    let s = uv.x * w - 0.5;
    let t = (1.0 - uv.y) * h - 0.5;
    let (s0, t0) = (s.floor(), t.floor());
    let (fs, ft) = (s - s0, t - t0);
    // Repeat addressing of a whole texel coordinate (integer arithmetic: no fmod).
    let wrap = |x: f32, n: f32| -> u32 { (x as i64).rem_euclid(n as i64) as u32 };
    let texel = |x: f32, y: f32| -> Vec3 {
        let p = tex.get_pixel(wrap(x, w), wrap(y, h)).0;
        Vec3::new(
            srgb_to_linear(p[0]),
            srgb_to_linear(p[1]),
            srgb_to_linear(p[2]),
        )
    };
    let a = texel(s0, t0).lerp(texel(s0 + 1.0, t0), fs);
    let b = texel(s0, t0 + 1.0).lerp(texel(s0 + 1.0, t0 + 1.0), fs);
    a.lerp(b, ft).to_array()
}

/// Octahedral packing of a unit vector into 2×16-bit snorm (the wgpu normals target).
pub(crate) fn oct_decode(packed: u32) -> Vec3 {
    let x = ((packed & 0xffff) as u16 as i16) as f32 / 32767.0;
    let y = ((packed >> 16) as u16 as i16) as f32 / 32767.0;
    let (x, y) = (x.max(-1.0), y.max(-1.0));
    let z = 1.0 - x.abs() - y.abs();
    let (x, y) = if z < 0.0 {
        ((1.0 - y.abs()) * x.signum(), (1.0 - x.abs()) * y.signum())
    } else {
        (x, y)
    };
    Vec3::new(x, y, z).normalize_or_zero()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_outward_tells_closed_from_open_and_inside_out() {
        for m in [
            crate::shapes::cuboid(Vec3::new(0.1, 0.2, 0.3)),
            crate::shapes::icosphere(0.05, 2),
            crate::shapes::cylinder(0.03, 0.1, 16),
        ] {
            // Every built-in shape is closed and outward (the cuboid's faces have their own
            // vertices: welding by position closes it).
            assert_eq!(
                closed_outward(&m.positions, &m.indices),
                Some(Outward::CounterClockwise)
            );
            let flipped: Vec<[u32; 3]> = m.indices.iter().map(|t| [t[0], t[2], t[1]]).collect();
            assert_eq!(
                closed_outward(&m.positions, &flipped),
                Some(Outward::Clockwise)
            );
            // One triangle missing opens it; one flipped makes it inconsistent; a repeated
            // triangle makes an edge non-manifold.
            assert_eq!(closed_outward(&m.positions, &m.indices[1..]), None);
            let mut bad = m.indices.clone();
            bad[0] = [bad[0][0], bad[0][2], bad[0][1]];
            assert_eq!(closed_outward(&m.positions, &bad), None);
            let mut twice = m.indices.clone();
            twice.push(m.indices[0]);
            assert_eq!(closed_outward(&m.positions, &twice), None);
            // Degenerate triangles (a repeated vertex) cover nothing and are ignored.
            let mut degen = m.indices.clone();
            degen.push([0, 0, 1]);
            assert!(closed_outward(&m.positions, &degen).is_some());
        }
        // A two-sided sheet has every edge both ways but encloses nothing.
        let p = [Vec3::ZERO, Vec3::X, Vec3::Y];
        assert_eq!(closed_outward(&p, &[[0, 1, 2], [0, 2, 1]]), None);
    }

    #[test]
    fn srgb_tables_equal_the_formulas() {
        for c in 0..=255u8 {
            assert_eq!(srgb_to_linear(c), srgb_to_linear_formula(c));
        }
        let check = |c: f32| {
            assert_eq!(linear_to_srgb(c), linear_to_srgb_formula(c), "c = {c:e}");
        };
        for c in [
            f32::NAN,
            f32::NEG_INFINITY,
            -1.0,
            -0.0,
            0.0,
            f32::MIN_POSITIVE,
            1e-30,
            0.003_130_8,
            0.5,
            1.0 - f32::EPSILON,
            1.0,
            2.0,
            f32::INFINITY,
        ] {
            check(c);
        }
        // Around every threshold, and densely over [0, 1].
        for &t in SRGB_TABLES.thresholds.iter() {
            let b = t.to_bits();
            for d in 0..=256u32 {
                check(f32::from_bits(b.saturating_sub(d)));
                check(f32::from_bits(b + d));
            }
        }
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..1_000_000 {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            check((rng >> 40) as f32 / (1u64 << 24) as f32);
            check(f32::from_bits((rng as u32) % 1.0f32.to_bits()));
        }
    }

    #[test]
    fn srgb_round_trip() {
        for c in 0..=255u8 {
            assert_eq!(linear_to_srgb(srgb_to_linear(c)), c);
        }
    }

    #[test]
    fn oct_decode_axes() {
        // +z packs to (0, 0); −z to (1, 1); +x to (1, 0).
        assert!((oct_decode(0) - Vec3::Z).length() < 1e-6);
        let one = 32767u32;
        assert!((oct_decode(one | (one << 16)) + Vec3::Z).length() < 1e-4);
        assert!((oct_decode(one) - Vec3::X).length() < 1e-4);
    }

    proptest::proptest! {
        /// When a region is given, it lies in the image and holds every vertex's projection
        /// with at least half a pixel to spare.
        #[test]
        fn region_inside_image_holds_every_vertex(
            x in -0.4f32..0.4, y in -0.3f32..0.3, z in 0.05f32..1.5,
            ax in -1.0f32..1.0, ay in -1.0f32..1.0, az in -1.0f32..1.0, angle in 0.0f32..6.3,
        ) {
            let k = Intrinsics::new(300.0, 310.0, 80.5, 60.2, 160, 120).unwrap();
            let mesh = crate::shapes::cuboid(Vec3::new(0.06, 0.03, 0.1));
            let prep = prepare_mesh(0, &mesh).unwrap();
            let axis = Vec3::new(ax, ay, az).normalize_or(Vec3::X);
            let pose = Pose32::new(glam::Mat3::from_axis_angle(axis, angle), Vec3::new(x, y, z));
            if let Some(r) = region_inside_image(&k, &prep, &pose, 0.01) {
                proptest::prop_assert!(r.x0 + r.w <= k.width && r.y0 + r.h <= k.height);
                for p in &prep.positions {
                    let uv = k.project(pose.apply(*p).as_dvec3()).unwrap();
                    proptest::prop_assert!(uv.x >= r.x0 as f64 + 0.5);
                    proptest::prop_assert!(uv.y >= r.y0 as f64 + 0.5);
                    proptest::prop_assert!(uv.x <= (r.x0 + r.w - 1) as f64 - 0.5);
                    proptest::prop_assert!(uv.y <= (r.y0 + r.h - 1) as f64 - 0.5);
                }
            }
        }
    }

    #[test]
    fn region_inside_image_declines_truncated_and_near_objects() {
        let k = Intrinsics::new(300.0, 310.0, 80.5, 60.2, 160, 120).unwrap();
        let prep = prepare_mesh(0, &crate::shapes::cuboid(Vec3::splat(0.05))).unwrap();
        let at = |t: Vec3| Pose32::new(glam::Mat3::IDENTITY, t);
        let centred = region_inside_image(&k, &prep, &at(Vec3::new(0.0, 0.0, 0.8)), 0.01);
        let r = centred.expect("a small centred cube is inside the image");
        // 0.05 m at 0.8 m is 18.75 px wide; plus the margin and rounding.
        assert!((19..=25).contains(&r.w), "{r:?}");
        // Crossing the left border, behind the camera, or through the near plane.
        for t in [
            Vec3::new(-0.22, 0.0, 0.8),
            Vec3::new(0.0, 0.0, -0.8),
            Vec3::new(0.0, 0.0, 0.02),
        ] {
            assert_eq!(region_inside_image(&k, &prep, &at(t), 0.01), None, "{t}");
        }
    }

    #[test]
    fn silhouette_window_is_the_region_clipped_to_the_image() {
        // A 6×4 image on a 3× canvas (offset 6, 4); a 5×3 region straddling the left border.
        let k = Intrinsics::new(10.0, 10.0, 3.0, 2.0, 6, 4).unwrap();
        let r = Region {
            x0: 3,
            y0: 5,
            w: 5,
            h: 3,
        };
        // Silhouette pixels: canvas (4, 5) (outside the image) and (7, 6), (6, 7) (inside).
        let mut zs = vec![0.0f32; 15];
        zs[1] = 0.5; // (4, 5) → image (−2, 1)
        zs[5 + 4] = 0.7; // (7, 6) → image (1, 2)
        zs[10 + 3] = 0.9; // (6, 7) → image (0, 3)
        let s = silhouette_from_region(2, 3, &k, Some(r), &zs, 6, 4);
        assert_eq!(s.window, [0, 1, 2, 3]);
        assert_eq!((s.depth.width, s.depth.height), (2, 3));
        assert_eq!(s.px_count_all, 3);
        assert_eq!(s.px_count_in_image(), 2);
        assert_eq!(s.bbox, Some([-2, 1, 1, 3]));
        assert_eq!(
            (s.depth_at(1, 2), s.depth_at(0, 3), s.depth_at(0, 1)),
            (0.7, 0.9, 0.0)
        );
        assert_eq!(s.depth_at(5, 3), 0.0);
        let full = s.image_depth();
        assert_eq!((full.width, full.height), (6, 4));
        assert_eq!((full.get(1, 2), full.get(0, 3)), (0.7, 0.9));
        assert_eq!(full.data.iter().filter(|&&z| z > 0.0).count(), 2);
        assert_eq!(s.mask().get_pixel(1, 2).0, [255]);
        // No region: an empty window.
        let e = silhouette_from_region(0, 1, &k, None, &[], 6, 4);
        assert_eq!((e.window, e.px_count_all, e.bbox), ([0; 4], 0, None));
        assert_eq!(e.image_depth().data, vec![0.0; 24]);
    }

    #[test]
    fn canvas_shift_is_w_h_for_scale_3() {
        let k = Intrinsics::new(500.0, 510.0, 300.5, 200.25, 64, 48).unwrap();
        let (c, ox, oy) = canvas(&k, 3).unwrap();
        assert_eq!((ox, oy, c.width, c.height), (64, 48, 192, 144));
        assert_eq!((c.cx, c.cy), (364.5, 248.25));
        assert!(canvas(&k, 2).is_err());
        assert!(canvas(&k, 0).is_err());
    }
}

#[cfg(test)]
mod crosscheck;
