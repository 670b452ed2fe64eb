//! The scene a renderer is given and the frame it gives back: objects, lights, the rendered
//! [`Frame`] and per-object [`Silhouette`]s, the [`Renderer`] trait every backend implements,
//! and the checks every backend makes on a scene before rendering it.

use bico_dataset::{DepthMap, Intrinsics, Mesh, Pose32};
use glam::Vec3;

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

/// Checks a scene against the `mesh_count` meshes set: every object names a set mesh, has a
/// non-zero instance id and a finite, non-singular pose. More than [`MAX_LIGHTS`] lights is
/// only a warning.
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
