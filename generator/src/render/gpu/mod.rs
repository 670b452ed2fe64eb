//! The wgpu backend: headless, no window, one device per renderer (acquired by
//! [`WgpuRenderer::new`], or the caller's, passed to [`WgpuRenderer::from_device`]). Pipelines
//! are built once when the renderer is made, meshes are uploaded once per scene in
//! `set_meshes`, render targets are cached by size, so a frame costs uniform writes, ONE
//! submission and ONE mapped readback.
//!
//! Frame target (MSAA off, so masks are exact): one `Rgba32Uint` target whose texel packs the
//! 8-bit sRGB colour (encoded in the shader, the formula of `linear_to_srgb`), the bits of the
//! f32 planar z, the instance id and the octahedral normal (2×16 snorm), plus a reverse-z
//! `Depth32Float` depth test (infinite far plane). One target means one clear, one copy and one
//! readback; only the box around every object's (conservative) region is copied, since the
//! rest keeps the clear value, the background. The unpacking into a [`Frame`] runs on rayon
//! over rows, straight from the mapped buffer. The projection is built exactly from the
//! intrinsics with pixel centres at integer (u, v).
//!
//! Two paths fill that target, with the same texel layout, the same rasterisation (one
//! `clip_of` in the shaders) and the same draw order, so ids, masks and depth ties agree:
//! - **Visibility buffer** (the default when the device has `Features::PRIMITIVE_INDEX`,
//!   `DEPTH32FLOAT_STENCIL8` and `SHADER_EARLY_DEPTH_TEST` and at least two storage buffers per
//!   shader stage; `shaders/visbuf.wgsl`): a position-only pass writes (scene object + 1,
//!   triangle index) of the nearest fragment into an `Rg32Uint` target under the same depth
//!   test (f32 depth), and the object's key into the stencil; then a resolve pass draws, per
//!   object, one full-screen triangle scissored to the object's projected box with an early
//!   stencil test against that key. Its fragment shader keeps the pixels whose key is that
//!   object's, reads the triangle from the mesh's index and vertex buffers (bound as
//!   read-only storage), intersects the pixel-centre ray with it in the camera frame (as the CPU
//!   backend does) and shades once per pixel with the forward formula. On llvmpipe small
//!   triangles then no longer pay the shading of whole 4×4 blocks each: `render` of the 20k
//!   bench scene costs 25-35 % less, the bench's render-only rate rose by about 13 %. The
//!   shader module is built from `enable primitive_index;`, `shaders/shader.wgsl` and
//!   `shaders/visbuf.wgsl` only on such devices (the directive fails to parse elsewhere).
//! - **Forward** (every other device, or after [`WgpuRenderer::set_visibility_buffer`]`(false)`):
//!   one pass that shades every fragment.
//!
//! `render`, `render_with_silhouettes` and the job all take the same path.
//!
//! **Culling.** A mesh whose surface is a closed, consistently oriented manifold
//! ([`closed_outward`](crate::render::closed_outward), checked once in `set_meshes`; its index
//! buffer is uploaded with the outward side counter-clockwise) is drawn with its inward faces
//! culled whenever its bounding box lies wholly in front of the near plane
//! ([`WgpuRenderer::culls`]): the camera is then outside the volume and no near-plane cut
//! opens it, so an inward face is never the nearest surface and dropping it changes neither
//! the frame nor the silhouettes (checked pixel by pixel on shapes, real models and the bench
//! models, both paths: `wgpu_culling_changes_no_pixel`). It halves the triangles llvmpipe sets
//! up and rasterises for such objects; other meshes, objects through the near plane, and
//! `set_culling(false)` draw every triangle.
//!
//! Silhouettes, two paths with the same results:
//! - **Fold** ([`Renderer::render_with_silhouettes`] only): an object whose projected bounding
//!   box (one pixel of margin, every corner in front of the near plane) lies wholly inside the
//!   image has its whole amodal silhouette inside the image. The main pass draws such an object
//!   with a second pipeline whose fragment shader shades as usual and also min-reduces planar
//!   z with an atomic into the object's own region of a storage buffer (regions packed one
//!   after the other). A fragment shader with storage writes runs before the depth test, for
//!   occluded fragments too, so each object's unoccluded silhouette depth comes out of the one
//!   pass with no second geometry pass (on llvmpipe this beat drawing the folded objects again
//!   with a depth-test-free atomic-only pipeline, and the atlas, on both bench scenes). On the
//!   visibility-buffer path the position-only pass carries the same atomic write. Used
//!   when the adapter writes storage buffers from fragment shaders
//!   (`FRAGMENT_WRITABLE_STORAGE`); else everything takes the atlas path.
//! - **Atlas** (every other object, and [`Renderer::render_silhouettes`]): each object's region
//!   of the enlarged canvas is shelf-packed into one atlas target; all objects of a page are
//!   drawn in one pass (each with its own viewport, scissor and region projection; regions are
//!   disjoint, so one depth buffer serves all). Pages are encoded into the same submission.
//!
//! The atlas, the storage buffer and the readback buffer only grow, so a steady run allocates
//! no GPU memory per frame.
//!
//! One concept per file: `context` (adapter and device acquisition, what they support),
//! `pipelines` (shader modules, bind-group layouts, pipelines, target formats), `uniforms`
//! (the uniform blocks and their writes), `meshes` (mesh upload), `targets` (render targets,
//! the fold storage buffer), `atlas` (the silhouette atlas and its shelf packer), `plan` (what
//! one submission draws and where its results land), `passes` (command encoding), `readback`
//! (mapping the readback buffer and unpacking it into the [`Frame`] and silhouettes).
//!
//! Rules: this module must never decide visibility on its own: it only rasterises;
//! `visibility` reads the buffers. Every path draws the objects in scene order (the order
//! decides depth ties). One call is one submission and one mapped readback; GPU resources grow
//! on demand and are never made per frame.

mod atlas;
mod context;
mod meshes;
mod passes;
mod pipelines;
mod plan;
mod readback;
mod targets;
mod uniforms;

#[cfg(test)]
mod tests;

use super::{box_in_front, Frame, RenderError, RenderObject, RenderScene, Renderer, Silhouette};
use atlas::Atlas;
use context::Capabilities;
use meshes::GpuMesh;
use pipelines::{ForwardPipelines, Layouts, VisPipelines};
use std::collections::HashMap;
use targets::Targets;

/// Near plane of the reverse-z depth test, metres (there is no far plane).
pub const NEAR: f32 = 0.01;

/// Phase names of one submission (`PhaseTimes` wants static strings).
struct PhaseNames {
    plan: &'static str,
    encode: &'static str,
    wait: &'static str,
    unpack: &'static str,
}

const FRAME_PHASES: PhaseNames = PhaseNames {
    plan: "render: plan + uniforms",
    encode: "render: encode + submit",
    wait: "render: GPU wait (raster, fold, atlas, copies)",
    unpack: "render: unpack frame + silhouettes (rayon)",
};

const SIL_PHASES: PhaseNames = PhaseNames {
    plan: "silhouettes: regions + pack + uniforms",
    encode: "silhouettes: encode + submit",
    wait: "silhouettes: GPU wait (raster + copy)",
    unpack: "silhouettes: crop to image + count + bbox (rayon)",
};

/// The wgpu renderer.
pub struct WgpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    name: String,
    layouts: Layouts,
    forward: ForwardPipelines,
    /// `None` when the device lacks what the visibility-buffer path needs.
    vis: Option<VisPipelines>,
    /// Whether frames take the visibility-buffer path (only when `vis` is there).
    use_vis: bool,
    /// Whether closed meshes seen from outside are drawn with inward faces culled.
    cull: bool,
    /// The fold storage buffer, its bind group and its size in bytes (grown on demand).
    fold: Option<(wgpu::Buffer, wgpu::BindGroup, u64)>,
    frame_buf: wgpu::Buffer,
    frame_group: wgpu::BindGroup,
    object_buf: wgpu::Buffer,
    object_group: wgpu::BindGroup,
    object_capacity: u64,
    sampler: wgpu::Sampler,
    meshes: Vec<GpuMesh>,
    targets: HashMap<(u32, u32), Targets>,
    atlas: Option<Atlas>,
    /// The one readback buffer of a submission and its size in bytes (grown on demand).
    readback: Option<(wgpu::Buffer, u64)>,
    times: super::PhaseTimes,
    /// The adapter is a software rasterizer (llvmpipe, WARP, SwiftShader).
    software: bool,
}

impl WgpuRenderer {
    /// The optional device features of the visibility-buffer main pass (see the module doc).
    /// A device given to [`WgpuRenderer::from_device`] takes that path only when it was created
    /// with all of them (and allows at least two storage buffers per shader stage); otherwise
    /// frames take the forward pass.
    pub const VISIBILITY_BUFFER_FEATURES: wgpu::Features = context::VIS_FEATURES;

    /// Creates a device on the first adapter wgpu offers (`WGPU_BACKEND=vulkan|gl` forces a
    /// backend), with [`Self::VISIBILITY_BUFFER_FEATURES`] where the adapter has them and the
    /// adapter's own limits, then builds the renderer on it as
    /// [`WgpuRenderer::from_device`] does. Fails with [`RenderError::NoAdapter`] when there is
    /// no adapter or the device cannot be created.
    pub fn new() -> Result<Self, RenderError> {
        let adapter = context::request_adapter()?;
        let (device, queue) = context::request_device(&adapter)?;
        Ok(Self::from_device(&adapter, device, queue))
    }

    /// The adapter [`Self::new`] would take, without creating a device: its backend name
    /// (`wgpu (adapter, backend)`) and whether it rasterises in software (llvmpipe, WARP,
    /// SwiftShader). `None` when wgpu offers no adapter. Probed once a process and cached, as
    /// [`Backend::Auto`](crate::render::Backend::Auto) asks for every renderer it creates.
    pub fn probe_adapter() -> Option<(String, bool)> {
        static PROBE: std::sync::OnceLock<Option<(String, bool)>> = std::sync::OnceLock::new();
        PROBE
            .get_or_init(|| {
                let adapter = context::request_adapter().ok()?;
                let info = adapter.get_info();
                Some((
                    context::adapter_name(&info),
                    info.device_type == wgpu::DeviceType::Cpu,
                ))
            })
            .clone()
    }

    /// Builds the renderer on a device the caller already has, e.g. an application's own, so
    /// that the renderer and the application share one device and its memory. `device` and
    /// `queue` must come from `adapter` (wgpu's handles are reference-counted: pass clones to
    /// keep using them). Nothing is acquired; the renderer reads off them:
    /// - the backend name and whether the adapter is a software rasterizer, from `adapter`;
    /// - the silhouette fold, when `adapter` writes storage buffers from fragment shaders
    ///   (`DownlevelFlags::FRAGMENT_WRITABLE_STORAGE`) and the device allows a storage buffer
    ///   per shader stage;
    /// - the visibility-buffer main pass, when the device was created with
    ///   [`Self::VISIBILITY_BUFFER_FEATURES`] and allows two storage buffers per stage;
    /// - the largest target, the device's `max_texture_dimension_2d` (larger scenes fail with
    ///   [`RenderError::BadScene`]).
    ///
    /// A device made as [`WgpuRenderer::new`] makes its own (those features where the adapter
    /// has them, `required_limits: adapter.limits()`) renders the same bytes as `new()`.
    pub fn from_device(adapter: &wgpu::Adapter, device: wgpu::Device, queue: wgpu::Queue) -> Self {
        let caps = Capabilities::of(adapter, &device);
        let name = caps.name;
        let layouts = Layouts::new(&device);
        let forward = ForwardPipelines::new(&device, &layouts, caps.fold);
        if forward.fold.is_none() {
            tracing::info!("{name}: no fragment-shader storage writes; silhouettes use the atlas");
        }
        let vis = caps
            .vis
            .then(|| VisPipelines::new(&device, &layouts, caps.fold));
        tracing::info!(
            "{name}: main pass {}",
            if vis.is_some() {
                "visibility buffer"
            } else {
                "forward (the adapter lacks a feature the visibility buffer needs)"
            }
        );
        let (frame_buf, frame_group) = uniforms::frame_buffer(&device, &layouts.frame);
        let sampler = meshes::texture_sampler(&device);
        let object_capacity = 32;
        let (object_buf, object_group) =
            uniforms::object_buffer(&device, &layouts.object, object_capacity);
        Self {
            device,
            queue,
            name,
            layouts,
            forward,
            use_vis: vis.is_some(),
            cull: true,
            vis,
            fold: None,
            frame_buf,
            frame_group,
            object_buf,
            object_group,
            object_capacity,
            sampler,
            meshes: Vec::new(),
            targets: HashMap::new(),
            atlas: None,
            readback: None,
            times: Default::default(),
            software: caps.software,
        }
    }

    /// Whether [`Renderer::render_with_silhouettes`] folds the silhouettes of objects wholly
    /// inside the image into the main pass (the adapter writes storage buffers from fragment
    /// shaders); when false every silhouette takes the atlas path.
    pub fn folds_silhouettes(&self) -> bool {
        self.forward.fold.is_some()
    }

    /// Chooses the main pass: the visibility buffer (`on`, where the adapter allows it) or
    /// forward shading. Returns whether the visibility buffer is now in use. Both give the same
    /// ids, masks and silhouettes; depth, colour and normals agree to rounding.
    pub fn set_visibility_buffer(&mut self, on: bool) -> bool {
        self.use_vis = on && self.vis.is_some();
        self.use_vis
    }

    /// Whether frames take the visibility-buffer path (see the module doc).
    /// Turns culling of inward-facing triangles on (the default) or off; returns the new
    /// setting. It applies to the objects [`Self::culls`] accepts, on every path (forward,
    /// visibility buffer, fold and atlas silhouettes), and changes no pixel of them: it only
    /// skips triangles that can never be the nearest surface. Off is for checking exactly that.
    pub fn set_culling(&mut self, on: bool) -> bool {
        self.cull = on;
        self.cull
    }

    /// Whether object `o` is drawn with inward faces culled: culling is on, its mesh is closed
    /// and consistently oriented ([`closed_outward`](crate::render::closed_outward)), and its
    /// model-frame bounding box lies wholly in front of the near plane, so the camera is
    /// outside the enclosed volume and no clipped-open cut shows the inside. For a surface that
    /// does not pass through itself into an inverted pocket, the nearest surface along every
    /// pixel ray is then an outward face.
    pub(crate) fn culls(&self, o: &RenderObject) -> bool {
        let m = &self.meshes[o.mesh_index];
        self.cull && m.closed && box_in_front(&m.prep, &o.pose, NEAR)
    }

    /// Whether the adapter is a software rasterizer on the CPU (where the
    /// [`super::RasterRenderer`] is faster).
    pub fn is_software(&self) -> bool {
        self.software
    }

    /// Whether frames go through the visibility-buffer main pass (see
    /// [`WgpuRenderer::set_visibility_buffer`]) rather than the forward pass.
    pub fn uses_visibility_buffer(&self) -> bool {
        self.use_vis
    }

    /// One submission: the main pass of the whole scene (when `want_frame`), and the
    /// silhouettes of the first `n_sil` objects on a `canvas_scale` canvas, folded into the
    /// main pass where `fold` allows and the object lies wholly inside the image, through the
    /// atlas otherwise. Everything is copied into one readback buffer, mapped once and
    /// unpacked on rayon.
    fn render_impl(
        &mut self,
        scene: &RenderScene,
        want_frame: bool,
        n_sil: usize,
        canvas_scale: u32,
        fold: bool,
    ) -> Result<(Option<Frame>, Vec<Silhouette>), RenderError> {
        let names = if want_frame {
            &FRAME_PHASES
        } else {
            &SIL_PHASES
        };
        let mut clock = std::time::Instant::now();
        let plan = self.plan(scene, want_frame, n_sil, canvas_scale, fold)?;
        self.write_uniforms(scene, &plan);
        self.times.lap(names.plan, &mut clock);
        self.encode_and_submit(scene, &plan);
        self.times.lap(names.encode, &mut clock);
        self.wait_for_gpu()?;
        self.times.lap(names.wait, &mut clock);
        let out = self.unpack_readback(scene, &plan)?;
        self.times.lap(names.unpack, &mut clock);
        Ok(out)
    }
}

impl Renderer for WgpuRenderer {
    fn backend_name(&self) -> String {
        self.name.clone()
    }

    fn set_meshes(&mut self, meshes: &[bico_dataset::Mesh]) -> Result<(), RenderError> {
        let uploaded = meshes
            .iter()
            .enumerate()
            .map(|(i, m)| self.upload_mesh(i, m))
            .collect::<Result<Vec<_>, _>>()?;
        self.meshes = uploaded;
        Ok(())
    }

    fn render(&mut self, scene: &RenderScene) -> Result<Frame, RenderError> {
        let (frame, _) = self.render_impl(scene, true, 0, 1, false)?;
        Ok(frame.expect("asked for a frame"))
    }

    fn render_silhouettes(
        &mut self,
        scene: &RenderScene,
        canvas_scale: u32,
    ) -> Result<Vec<Silhouette>, RenderError> {
        let n = scene.objects.len();
        Ok(self.render_impl(scene, false, n, canvas_scale, false)?.1)
    }

    fn render_with_silhouettes(
        &mut self,
        scene: &RenderScene,
        silhouettes_of: usize,
        canvas_scale: u32,
    ) -> Result<(Frame, Vec<Silhouette>), RenderError> {
        let (frame, sils) = self.render_impl(scene, true, silhouettes_of, canvas_scale, true)?;
        Ok((frame.expect("asked for a frame"), sils))
    }

    fn take_phase_times(&mut self) -> super::PhaseTimes {
        std::mem::take(&mut self.times)
    }
}
