//! The wgpu backend: headless, no window, one device per renderer. Pipelines are built once in
//! [`WgpuRenderer::new`], meshes are uploaded once per scene in `set_meshes`, render targets are
//! cached by size, so a frame costs uniform writes, ONE submission and ONE mapped readback.
//!
//! Frame target (MSAA off, so masks are exact): one `Rgba32Uint` target whose texel packs the
//! 8-bit sRGB colour (encoded in the shader, the formula of `linear_to_srgb`), the bits of the
//! f32 planar z, the instance id and the octahedral normal (2×16 snorm), plus a reverse-z
//! `Depth32Float` depth test (infinite far plane). One target means one clear, one copy and one
//! readback; only the box around every object's (conservative) region is copied, since the
//! rest keeps the clear value, the background. The unpacking into a [`Frame`] runs on rayon
//! over rows, straight from the mapped buffer. The projection is built exactly from the intrinsics with pixel centres at integer
//! (u, v).
//!
//! Two paths fill that target, with the same texel layout, the same rasterisation (one
//! `clip_of` in the shaders) and the same draw order, so ids, masks and depth ties agree:
//! - **Visibility buffer** (the default when the adapter has `Features::PRIMITIVE_INDEX`,
//!   `DEPTH32FLOAT_STENCIL8` and `SHADER_EARLY_DEPTH_TEST` and at least two storage buffers per
//!   shader stage; `visbuf.wgsl`): a position-only pass writes (scene object + 1, triangle
//!   index) of the nearest fragment into an `Rg32Uint` target under the same depth test (f32
//!   depth), and the object's key into the stencil; then a resolve pass draws, per object, one
//!   full-screen triangle scissored to the object's projected box with an early stencil test
//!   against that key. Its fragment shader keeps the pixels whose key is that object's, reads the triangle from the mesh's index and vertex buffers (bound as
//!   read-only storage), intersects the pixel-centre ray with it in the camera frame (as the CPU
//!   backend does) and shades once per pixel with the forward formula. On llvmpipe small
//!   triangles then no longer pay the shading of whole 4×4 blocks each: `render` of the 20k
//!   bench scene costs 25-35 % less, the bench's render-only rate rose by about 13 %. The shader module is built from `enable primitive_index;`, `shader.wgsl`
//!   and `visbuf.wgsl` only on such adapters (the directive fails to parse elsewhere).
//! - **Forward** (every other adapter, or after [`WgpuRenderer::set_visibility_buffer`]`(false)`):
//!   one pass that shades every fragment.
//!
//! `render`, `render_with_silhouettes` and the job all take the same path.
//!
//! **Culling.** A mesh whose surface is a closed, consistently oriented manifold
//! ([`closed_outward`], checked once in `set_meshes`; its index buffer is uploaded with the
//! outward side counter-clockwise) is drawn with its inward faces culled whenever its bounding
//! box lies wholly in front of the near plane ([`WgpuRenderer::culls`]): the camera is then
//! outside the volume and no near-plane cut opens it, so an inward face is never the nearest
//! surface and dropping it changes neither the frame nor the silhouettes (checked pixel by
//! pixel on shapes, real models and the bench models, both paths: `wgpu_culling_changes_no_pixel`).
//! It halves the triangles llvmpipe sets up and rasterises for such objects; other meshes,
//! objects through the near plane, and `set_culling(false)` draw every triangle.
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
//! This module must never decide visibility on its own: it only rasterises; `visibility` reads
//! the buffers.

use super::{
    box_in_front, canvas, closed_outward, object_region, oct_decode, prepare_mesh,
    region_inside_image, silhouette_from_region, validate_scene, Frame, Light, Outward,
    PreparedMesh, Region, RenderError, RenderScene, Renderer, Silhouette, MAX_LIGHTS,
};
use bico_dataset::{DepthMap, Intrinsics};
use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Vec3};
use rayon::prelude::*;
use std::collections::HashMap;
use std::num::NonZeroU64;

/// Near plane of the reverse-z depth test, metres (there is no far plane).
pub const NEAR: f32 = 0.01;

const OBJECT_STRIDE: u64 = 256;
/// The main target: sRGB colour, z bits, instance id, normal per texel.
const MAIN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Uint;
/// Bytes per texel of [`MAIN_FORMAT`].
const MAIN_TEXEL: u32 = 16;
/// The visibility target: (scene object + 1, triangle index), 0 = background.
const VIS_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Uint;
/// The silhouette atlas: planar z bits.
const UINT_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// The visibility pass's depth test (the same f32 depth) plus a stencil key per pixel
/// ([`stencil_key`]) that lets the resolve skip other objects' pixels before shading.
const VIS_DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32FloatStencil8;

/// The stencil key of scene object `i` (1..=255, 0 = background). Keys repeat past 255
/// objects; the resolve shader's exact key test then sorts those pixels out.
fn stencil_key(i: usize) -> u32 {
    (i % 255) as u32 + 1
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LightU {
    v: [f32; 4],
    c: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct FrameU {
    params: [f32; 4],
    ambient: [f32; 4],
    lights: [LightU; MAX_LIGHTS],
    /// fx, fy, cx, cy of the image (pixels).
    cam: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ObjectU {
    mv: [f32; 16],
    nm: [f32; 16],
    info: [u32; 4],
    proj: [f32; 4],
    fold: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Vertex {
    pos: [f32; 3],
    nor: [f32; 3],
    col: [f32; 3],
    uv: [f32; 2],
}

struct GpuMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
    texture_group: wgpu::BindGroup,
    /// The resolve pass's group 2 (texture, sampler, index and vertex storage), when the
    /// adapter has the visibility-buffer path.
    resolve_group: Option<wgpu::BindGroup>,
    has_texture: bool,
    /// The surface is closed and consistently oriented ([`closed_outward`]); its index buffer
    /// is uploaded with the outward side counter-clockwise.
    closed: bool,
    prep: PreparedMesh,
}

/// Render targets of one size.
struct Targets {
    texture: wgpu::Texture,
    main: wgpu::TextureView,
    depth: wgpu::TextureView,
    /// The visibility target's view, the resolve pass's group 3 and the depth-stencil view,
    /// when the adapter has the visibility-buffer path.
    vis: Option<(wgpu::TextureView, wgpu::BindGroup, wgpu::TextureView)>,
}

/// A geometry pipeline in two variants: `[0]` rasterises every triangle, `[1]` culls the
/// inward-facing ones (for closed meshes seen from outside; see [`WgpuRenderer::culls`]).
type Culled = [wgpu::RenderPipeline; 2];

/// The visibility-buffer path's pipelines and layouts (see the module doc).
struct VisPipelines {
    /// Position-only pass writing (object + 1, triangle).
    raster: Culled,
    /// The same with the fold's atomic silhouette write; `None` without fragment storage writes.
    raster_fold: Option<Culled>,
    /// One scissored full-screen triangle per object: ray-triangle hit and shading.
    resolve: wgpu::RenderPipeline,
    mesh_layout: wgpu::BindGroupLayout,
    target_layout: wgpu::BindGroupLayout,
}

/// The silhouette atlas (planar z as u32 bits, and the depth test), grown on demand.
struct Atlas {
    w: u32,
    h: u32,
    z_tex: wgpu::Texture,
    z: wgpu::TextureView,
    depth: wgpu::TextureView,
}

/// Where one object's canvas region sits in the atlas.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Placement {
    page: usize,
    x: u32,
    y: u32,
}

/// Shelf packing of rectangles `(w, h)` into pages `page_w` wide and at most `max_h` tall
/// (every rectangle must fit in one page). Tallest first (ties by index), left to right, a new
/// shelf when a row is full, a new page when a shelf would pass `max_h`. Returns each
/// rectangle's placement (in input order) and each page's used height. Deterministic.
fn shelf_pack(sizes: &[(u32, u32)], page_w: u32, max_h: u32) -> (Vec<Placement>, Vec<u32>) {
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| (std::cmp::Reverse(sizes[i].1), i));
    let mut out = vec![
        Placement {
            page: 0,
            x: 0,
            y: 0
        };
        sizes.len()
    ];
    let mut pages = vec![0u32];
    let (mut x, mut shelf_y, mut shelf_h) = (0u32, 0u32, 0u32);
    for i in order {
        let (w, h) = sizes[i];
        if x + w > page_w {
            shelf_y += shelf_h;
            x = 0;
            shelf_h = 0;
        }
        if shelf_y + h > max_h {
            pages.push(0);
            shelf_y = 0;
            x = 0;
            shelf_h = 0;
        }
        let page = pages.len() - 1;
        out[i] = Placement {
            page,
            x,
            y: shelf_y,
        };
        x += w;
        shelf_h = shelf_h.max(h);
        pages[page] = pages[page].max(shelf_y + h);
    }
    (out, pages)
}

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

/// The uniforms of one draw: which scene object, its projection and (fold pass) its image
/// region and the region's first word in the fold buffer.
struct Slot {
    object: usize,
    proj: [f32; 4],
    fold: Option<(Region, u32)>,
}

/// The wgpu renderer.
pub struct WgpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    name: String,
    pipeline: Culled,
    silhouette_pipeline: Culled,
    /// `None` when the adapter cannot write storage buffers from fragment shaders.
    fold_pipeline: Option<Culled>,
    fold_layout: wgpu::BindGroupLayout,
    /// `None` when the adapter lacks what the visibility-buffer path needs.
    vis: Option<VisPipelines>,
    /// Whether frames take the visibility-buffer path (only when `vis` is there).
    use_vis: bool,
    /// Whether closed meshes seen from outside are drawn with inward faces culled.
    cull: bool,
    /// The fold storage buffer, its bind group and its size in bytes (grown on demand).
    fold: Option<(wgpu::Buffer, wgpu::BindGroup, u64)>,
    frame_buf: wgpu::Buffer,
    frame_group: wgpu::BindGroup,
    object_layout: wgpu::BindGroupLayout,
    object_buf: wgpu::Buffer,
    object_group: wgpu::BindGroup,
    object_capacity: u64,
    texture_layout: wgpu::BindGroupLayout,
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

fn padded_row(bytes: u32) -> u32 {
    bytes.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

fn align256(x: u64) -> u64 {
    x.div_ceil(256) * 256
}

impl WgpuRenderer {
    /// Creates a device on the first adapter wgpu offers (`WGPU_BACKEND=vulkan|gl` forces a
    /// backend). Fails with [`RenderError::NoAdapter`] when there is none.
    pub fn new() -> Result<Self, RenderError> {
        // Vulkan / Metal / DX12 first; GL (EGL) only when none of those has an adapter.
        // `WGPU_BACKEND=vulkan|gl` overrides the choice. On a headless machine Mesa's drivers
        // print "XDG_RUNTIME_DIR is invalid or not set" to stderr: harmless (no window system
        // is used), silenced by pointing XDG_RUNTIME_DIR at a 0700 folder.
        let request = |backends: wgpu::Backends| {
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
            if wgpu::Backends::from_env().is_none() {
                desc.backends = backends;
            }
            let instance = wgpu::Instance::new(desc);
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: false,
                compatible_surface: None,
                apply_limit_buckets: false,
            }))
        };
        let adapter = match request(wgpu::Backends::PRIMARY) {
            Ok(a) => a,
            Err(_) if wgpu::Backends::from_env().is_none() => {
                request(wgpu::Backends::GL).map_err(|e| RenderError::NoAdapter(e.to_string()))?
            }
            Err(e) => return Err(RenderError::NoAdapter(e.to_string())),
        };
        let info = adapter.get_info();
        let name = format!("wgpu ({}, {:?})", info.name, info.backend);
        let software = info.device_type == wgpu::DeviceType::Cpu;
        let fold_ok = adapter
            .get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::FRAGMENT_WRITABLE_STORAGE)
            && adapter.limits().max_storage_buffers_per_shader_stage >= 1;
        // The visibility buffer reads the mesh's index and vertex buffers from the fragment
        // shader (two read-only storage buffers), keys pixels by primitive index, and skips
        // other objects' pixels in the resolve with an early stencil test.
        let vis_features = wgpu::Features::PRIMITIVE_INDEX
            | wgpu::Features::DEPTH32FLOAT_STENCIL8
            | wgpu::Features::SHADER_EARLY_DEPTH_TEST;
        let vis_ok = adapter.features().contains(vis_features)
            && adapter.limits().max_storage_buffers_per_shader_stage >= 2;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("bico renderer"),
            required_features: if vis_ok {
                vis_features
            } else {
                wgpu::Features::empty()
            },
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|e| RenderError::NoAdapter(format!("{name}: {e}")))?;

        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("bico shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let uniform_entry = |dynamic: bool| wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: dynamic,
                min_binding_size: None,
            },
            count: None,
        };
        let frame_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("frame"),
            entries: &[uniform_entry(false)],
        });
        let object_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("object"),
            entries: &[uniform_entry(true)],
        });
        let texture_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("texture"),
            entries: &texture_entries(),
        });
        let fold_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("fold"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: false },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let pipeline_layout = |group3: Option<&wgpu::BindGroupLayout>| {
            device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("bico layout"),
                bind_group_layouts: &[
                    Some(&frame_layout),
                    Some(&object_layout),
                    Some(&texture_layout),
                    group3,
                ],
                immediate_size: 0,
            })
        };
        let layout = pipeline_layout(None);
        // Culling variants keep the outward side, counter-clockwise in the model frame (as
        // uploaded): the OpenCV camera frame (y down) and the projection's y flip together keep
        // that winding counter-clockwise in normalized device coordinates, wgpu's front face.
        let primitive = |cull: bool| wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            front_face: wgpu::FrontFace::Ccw,
            cull_mode: cull.then_some(wgpu::Face::Back),
            ..Default::default()
        };
        let vertex_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x3, 3 => Float32x2],
        };
        let make1 = |entry: &str,
                     layout: &wgpu::PipelineLayout,
                     target: &wgpu::ColorTargetState,
                     cull: bool| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(entry),
                layout: Some(layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some("vs"),
                    compilation_options: Default::default(),
                    buffers: &[Some(vertex_layout.clone())],
                },
                primitive: primitive(cull),
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Greater),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    targets: &[Some(target.clone())],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let make = |entry: &str, layout: &wgpu::PipelineLayout, target: wgpu::ColorTargetState| {
            [false, true].map(|cull| make1(entry, layout, &target, cull))
        };
        let target = |format, write_mask| wgpu::ColorTargetState {
            format,
            blend: None,
            write_mask,
        };
        let pipeline = make("fs", &layout, target(MAIN_FORMAT, wgpu::ColorWrites::ALL));
        let silhouette_pipeline = make(
            "fs_depth",
            &layout,
            target(UINT_FORMAT, wgpu::ColorWrites::ALL),
        );
        let fold_pipeline = fold_ok.then(|| {
            make(
                "fs_shade_fold",
                &pipeline_layout(Some(&fold_layout)),
                target(MAIN_FORMAT, wgpu::ColorWrites::ALL),
            )
        });
        if fold_pipeline.is_none() {
            tracing::info!("{name}: no fragment-shader storage writes; silhouettes use the atlas");
        }
        let vis = vis_ok.then(|| {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("bico visibility-buffer shader"),
                source: wgpu::ShaderSource::Wgsl(
                    format!(
                        "enable primitive_index;\n{}\n{}",
                        include_str!("shader.wgsl"),
                        include_str!("visbuf.wgsl")
                    )
                    .into(),
                ),
            });
            let position_layout = wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3],
            };
            let stencil = |compare, pass_op, write_mask| {
                let face = wgpu::StencilFaceState {
                    compare,
                    fail_op: wgpu::StencilOperation::Keep,
                    depth_fail_op: wgpu::StencilOperation::Keep,
                    pass_op,
                };
                wgpu::StencilState {
                    front: face,
                    back: face,
                    read_mask: 0xff,
                    write_mask,
                }
            };
            let raster1 = |vs: &str, fs: &str, layout: &wgpu::PipelineLayout, cull: bool| {
                device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                    label: Some(fs),
                    layout: Some(layout),
                    vertex: wgpu::VertexState {
                        module: &module,
                        entry_point: Some(vs),
                        compilation_options: Default::default(),
                        buffers: &[Some(position_layout.clone())],
                    },
                    primitive: primitive(cull),
                    // The forward depth test, and the object's key into the stencil where
                    // the fragment passes it.
                    depth_stencil: Some(wgpu::DepthStencilState {
                        format: VIS_DEPTH_FORMAT,
                        depth_write_enabled: Some(true),
                        depth_compare: Some(wgpu::CompareFunction::Greater),
                        stencil: stencil(
                            wgpu::CompareFunction::Always,
                            wgpu::StencilOperation::Replace,
                            0xff,
                        ),
                        bias: Default::default(),
                    }),
                    multisample: wgpu::MultisampleState::default(),
                    fragment: Some(wgpu::FragmentState {
                        module: &module,
                        entry_point: Some(fs),
                        compilation_options: Default::default(),
                        targets: &[Some(target(VIS_FORMAT, wgpu::ColorWrites::ALL))],
                    }),
                    multiview_mask: None,
                    cache: None,
                })
            };
            let raster = |vs: &str, fs: &str, layout: &wgpu::PipelineLayout| {
                [false, true].map(|cull| raster1(vs, fs, layout, cull))
            };
            let storage = |binding: u32| wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: true },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            };
            // The texture and sampler at the forward pass's bindings, plus the mesh buffers.
            let [texture_a, texture_b] = texture_entries();
            let mesh_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("resolve mesh"),
                entries: &[texture_a, texture_b, storage(2), storage(3)],
            });
            let target_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("resolve target"),
                entries: &[wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Uint,
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                }],
            });
            let resolve_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("resolve layout"),
                bind_group_layouts: &[
                    Some(&frame_layout),
                    Some(&object_layout),
                    Some(&mesh_layout),
                    Some(&target_layout),
                ],
                immediate_size: 0,
            });
            let resolve = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("fs_resolve"),
                layout: Some(&resolve_layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some("vs_full"),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    cull_mode: None,
                    ..Default::default()
                },
                // Only the pixels whose stencil holds the object's key reach the shader
                // (`@early_depth_test(force)`); depth and stencil are read only.
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: VIS_DEPTH_FORMAT,
                    depth_write_enabled: Some(false),
                    depth_compare: Some(wgpu::CompareFunction::Always),
                    stencil: stencil(
                        wgpu::CompareFunction::Equal,
                        wgpu::StencilOperation::Keep,
                        0,
                    ),
                    bias: Default::default(),
                }),
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some("fs_resolve"),
                    compilation_options: Default::default(),
                    targets: &[Some(target(MAIN_FORMAT, wgpu::ColorWrites::ALL))],
                }),
                multiview_mask: None,
                cache: None,
            });
            VisPipelines {
                raster: raster("vs_vis", "fs_vis", &layout),
                raster_fold: fold_ok.then(|| {
                    raster(
                        "vs_vis_fold",
                        "fs_vis_fold",
                        &pipeline_layout(Some(&fold_layout)),
                    )
                }),
                resolve,
                mesh_layout,
                target_layout,
            }
        });
        tracing::info!(
            "{name}: main pass {}",
            if vis.is_some() {
                "visibility buffer"
            } else {
                "forward (the adapter lacks a feature the visibility buffer needs)"
            }
        );
        let frame_buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame uniforms"),
            size: std::mem::size_of::<FrameU>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let frame_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("frame"),
            layout: &frame_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: frame_buf.as_entire_binding(),
            }],
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("texture sampler"),
            address_mode_u: wgpu::AddressMode::Repeat,
            address_mode_v: wgpu::AddressMode::Repeat,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        let (object_buf, object_group) = Self::object_buffer(&device, &object_layout, 32);
        Ok(Self {
            device,
            queue,
            name,
            pipeline,
            silhouette_pipeline,
            fold_pipeline,
            fold_layout,
            use_vis: vis.is_some(),
            cull: true,
            vis,
            fold: None,
            frame_buf,
            frame_group,
            object_layout,
            object_buf,
            object_group,
            object_capacity: 32,
            texture_layout,
            sampler,
            meshes: Vec::new(),
            targets: HashMap::new(),
            atlas: None,
            readback: None,
            times: Default::default(),
            software,
        })
    }

    /// Whether [`Renderer::render_with_silhouettes`] folds the silhouettes of objects wholly
    /// inside the image into the main pass (the adapter writes storage buffers from fragment
    /// shaders); when false every silhouette takes the atlas path.
    pub fn folds_silhouettes(&self) -> bool {
        self.fold_pipeline.is_some()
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
    /// and consistently oriented ([`closed_outward`]), and its model-frame bounding box lies
    /// wholly in front of the near plane, so the camera is outside the enclosed volume and no
    /// clipped-open cut shows the inside. For a surface that does not pass through itself into
    /// an inverted pocket, the nearest surface along every pixel ray is then an outward face.
    pub(crate) fn culls(&self, o: &super::RenderObject) -> bool {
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

    fn object_buffer(
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        capacity: u64,
    ) -> (wgpu::Buffer, wgpu::BindGroup) {
        let buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("object uniforms"),
            size: capacity * OBJECT_STRIDE,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("object"),
            layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &buf,
                    offset: 0,
                    size: NonZeroU64::new(std::mem::size_of::<ObjectU>() as u64),
                }),
            }],
        });
        (buf, group)
    }

    /// The forward pass's texture group of a mesh texture (white 1×1 without one) and the view.
    fn texture_group(&self, tex: Option<&image::RgbImage>) -> (wgpu::BindGroup, wgpu::TextureView) {
        let (w, h, rgba): (u32, u32, Vec<u8>) = match tex {
            Some(t) => (
                t.width(),
                t.height(),
                t.pixels().flat_map(|p| [p[0], p[1], p[2], 255]).collect(),
            ),
            None => (1, 1, vec![255; 4]),
        };
        let texture = texture_2d(
            &self.device,
            "mesh texture",
            w,
            h,
            wgpu::TextureFormat::Rgba8UnormSrgb,
            wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        );
        let size = texture.size();
        self.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            &rgba,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(4 * w),
                rows_per_image: Some(h),
            },
            size,
        );
        let view = texture.create_view(&Default::default());
        let group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("mesh texture"),
            layout: &self.texture_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&view),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::Sampler(&self.sampler),
                },
            ],
        });
        (group, view)
    }

    fn ensure_targets(&mut self, w: u32, h: u32) -> Result<(), RenderError> {
        if self.targets.contains_key(&(w, h)) {
            return Ok(());
        }
        let max = self.device.limits().max_texture_dimension_2d;
        if w > max || h > max {
            return Err(RenderError::BadScene(format!(
                "render target {w}×{h} exceeds the adapter's limit {max}"
            )));
        }
        let make = |format, usage| texture_2d(&self.device, "target", w, h, format, usage);
        let texture = make(
            MAIN_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = make(DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let vis = self.vis.as_ref().map(|v| {
            let view = make(
                VIS_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            )
            .create_view(&Default::default());
            let group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("resolve target"),
                layout: &v.target_layout,
                entries: &[wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&view),
                }],
            });
            let depth = make(VIS_DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT)
                .create_view(&Default::default());
            (view, group, depth)
        });
        let t = Targets {
            main: texture.create_view(&Default::default()),
            depth: depth.create_view(&Default::default()),
            texture,
            vis,
        };
        self.targets.insert((w, h), t);
        Ok(())
    }

    /// Writes the frame uniforms (lights, material) of `scene`.
    fn write_frame_uniforms(&self, scene: &RenderScene) {
        let mut lights = [LightU::zeroed(); MAX_LIGHTS];
        let n = scene.lights.len().min(MAX_LIGHTS);
        for (dst, l) in lights.iter_mut().zip(&scene.lights) {
            *dst = match *l {
                Light::Point {
                    position,
                    colour,
                    intensity,
                } => LightU {
                    v: [position.x, position.y, position.z, 1.0],
                    c: [
                        colour[0] * intensity,
                        colour[1] * intensity,
                        colour[2] * intensity,
                        0.0,
                    ],
                },
                Light::Directional {
                    direction,
                    colour,
                    intensity,
                } => LightU {
                    v: [direction.x, direction.y, direction.z, 0.0],
                    c: [
                        colour[0] * intensity,
                        colour[1] * intensity,
                        colour[2] * intensity,
                        0.0,
                    ],
                },
            };
        }
        let u = FrameU {
            params: [NEAR, scene.specular, scene.shininess, n as f32],
            ambient: [scene.ambient[0], scene.ambient[1], scene.ambient[2], 0.0],
            lights,
            cam: [
                scene.camera.fx as f32,
                scene.camera.fy as f32,
                scene.camera.cx as f32,
                scene.camera.cy as f32,
            ],
        };
        self.queue
            .write_buffer(&self.frame_buf, 0, bytemuck::bytes_of(&u));
    }

    /// Writes one object uniform block per slot (slot `j` at dynamic offset `j·OBJECT_STRIDE`).
    fn write_object_uniforms(&mut self, scene: &RenderScene, slots: &[Slot]) {
        let n = slots.len() as u64;
        if n > self.object_capacity {
            let cap = n.next_power_of_two();
            let (b, g) = Self::object_buffer(&self.device, &self.object_layout, cap);
            self.object_buf = b;
            self.object_group = g;
            self.object_capacity = cap;
        }
        let mut bytes = vec![0u8; (n * OBJECT_STRIDE) as usize];
        for (j, slot) in slots.iter().enumerate() {
            let o = &scene.objects[slot.object];
            let r = o.pose.r;
            let mv = Mat4::from_cols(
                r.x_axis.extend(0.0),
                r.y_axis.extend(0.0),
                r.z_axis.extend(0.0),
                o.pose.t.extend(1.0),
            );
            let nm = Mat4::from_mat3(r.inverse().transpose());
            let (fold, fold_h) = match slot.fold {
                Some((g, base)) => ([g.x0, g.y0, g.w, base], g.h),
                None => ([0; 4], 0),
            };
            let u = ObjectU {
                mv: mv.to_cols_array(),
                nm: nm.to_cols_array(),
                info: [
                    o.instance_id,
                    self.meshes[o.mesh_index].has_texture as u32,
                    fold_h,
                    slot.object as u32 + 1,
                ],
                proj: slot.proj,
                fold,
            };
            let off = j * OBJECT_STRIDE as usize;
            bytes[off..off + std::mem::size_of::<ObjectU>()]
                .copy_from_slice(bytemuck::bytes_of(&u));
        }
        if !bytes.is_empty() {
            self.queue.write_buffer(&self.object_buf, 0, &bytes);
        }
    }

    /// Grows the silhouette atlas to at least `w × h` (it never shrinks).
    fn ensure_atlas(&mut self, w: u32, h: u32) {
        if let Some(a) = &self.atlas {
            if a.w >= w && a.h >= h {
                return;
            }
        }
        let (w, h) = match &self.atlas {
            Some(a) => (a.w.max(w), a.h.max(h)),
            None => (w, h),
        };
        let make =
            |format, usage| texture_2d(&self.device, "silhouette atlas", w, h, format, usage);
        let z_tex = make(
            UINT_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = make(DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
        self.atlas = Some(Atlas {
            w,
            h,
            z: z_tex.create_view(&Default::default()),
            depth: depth.create_view(&Default::default()),
            z_tex,
        });
    }

    /// Grows the readback buffer to at least `len` bytes (it never shrinks).
    fn ensure_readback(&mut self, len: u64) {
        if self.readback.as_ref().is_some_and(|(_, l)| *l >= len) {
            return;
        }
        let len = len.next_power_of_two().max(1 << 16);
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: len,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.readback = Some((buf, len));
    }

    /// Grows the fold storage buffer to at least `len` bytes (it never shrinks).
    fn ensure_fold(&mut self, len: u64) {
        if self.fold.as_ref().is_some_and(|(_, _, l)| *l >= len) {
            return;
        }
        let len = len.next_power_of_two().max(1 << 16);
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("silhouette fold"),
            size: len,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("silhouette fold"),
            layout: &self.fold_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: buf.as_entire_binding(),
            }],
        });
        self.fold = Some((buf, group, len));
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
        validate_scene(scene, self.meshes.len())?;
        let k = scene.camera;
        let (w, h) = (k.width, k.height);
        let n = scene.objects.len();
        let n_sil = n_sil.min(n);
        let limit = self.device.limits().max_texture_dimension_2d;
        if want_frame {
            self.ensure_targets(w, h)?;
        }
        let (ck, ox, oy) = canvas(&k, canvas_scale)?;
        if n_sil > 0 && (ck.width > limit || ck.height > limit) {
            return Err(RenderError::BadScene(format!(
                "silhouette canvas {}×{} exceeds the adapter's limit {limit}",
                ck.width, ck.height
            )));
        }
        // Fold where the object's silhouette lies wholly inside the image, else the atlas.
        let fold = fold && want_frame && self.fold_pipeline.is_some();
        let mut folded: Vec<Option<(Region, u32)>> = vec![None; n_sil];
        let mut regions: Vec<Option<Region>> = vec![None; n_sil];
        let mut fold_words = 0u64;
        for i in 0..n_sil {
            let o = &scene.objects[i];
            let prep = &self.meshes[o.mesh_index].prep;
            match fold
                .then(|| region_inside_image(&k, prep, &o.pose, NEAR))
                .flatten()
            {
                Some(r) => {
                    folded[i] = Some((r, fold_words as u32));
                    fold_words += r.w as u64 * r.h as u64;
                }
                None => regions[i] = object_region(&ck, prep, &o.pose),
            }
        }
        let sizes: Vec<(u32, u32)> = regions
            .iter()
            .map(|r| r.map_or((0, 0), |r| (r.w, r.h)))
            .collect();
        let on_atlas = regions.iter().any(|r| r.is_some());
        let (places, pages) = if on_atlas {
            // A narrow atlas keeps the per-frame clear small; once grown, its width is used
            // whole.
            let widest = sizes.iter().map(|s| s.0).max().unwrap_or(0);
            let page_w = widest
                .max(512)
                .max(self.atlas.as_ref().map_or(0, |a| a.w))
                .min(limit);
            let (places, pages) = shelf_pack(&sizes, page_w, limit);
            let tallest = pages.iter().copied().max().unwrap_or(1).max(1);
            // Round the atlas up so that a run's varying scenes settle on one size.
            self.ensure_atlas(page_w, (tallest.div_ceil(256) * 256).min(limit));
            (places, pages)
        } else {
            (Vec::new(), Vec::new())
        };
        // The visibility buffer's resolve: each object's projected box in the image.
        let vis = want_frame && self.use_vis;
        let shade_regions: Vec<Option<Region>> = if want_frame {
            scene
                .objects
                .iter()
                .map(|o| object_region(&k, &self.meshes[o.mesh_index].prep, &o.pose))
                .collect()
        } else {
            Vec::new()
        };
        // Only the box around every object's region is read back: outside it the frame target
        // keeps its clear value, the background (the regions are conservative).
        let used = union_region(&shade_regions);
        // Readback layout: [main target rows | fold words | atlas regions], 256-aligned.
        let pitch = padded_row(MAIN_TEXEL * used.map_or(1, |r| r.w));
        let frame_len = match used {
            Some(r) if want_frame => pitch as u64 * r.h as u64,
            _ => 0,
        };
        let fold_off = align256(frame_len);
        let atlas_off = align256(fold_off + 4 * fold_words);
        let mut offsets = vec![0u64; n_sil];
        let mut total = atlas_off;
        for (i, r) in regions.iter().enumerate() {
            if let Some(r) = r {
                offsets[i] = total;
                total = align256(total + padded_row(4 * r.w) as u64 * r.h as u64);
            }
        }
        let total = total.max(256);
        self.ensure_readback(total);
        if fold_words > 0 {
            self.ensure_fold(4 * fold_words);
        }
        // Slots 0..n: the main pass (image projection, fold regions); n + i: atlas object i.
        let image_proj = projection(&k, 0, 0, w, h);
        let mut slots: Vec<Slot> = (0..n)
            .map(|i| Slot {
                object: i,
                proj: image_proj,
                fold: folded.get(i).copied().flatten(),
            })
            .collect();
        slots.extend((0..n_sil).map(|i| Slot {
            object: i,
            proj: regions[i].map_or([0.0; 4], |r| projection(&ck, r.x0, r.y0, r.w, r.h)),
            fold: None,
        }));
        self.write_object_uniforms(scene, &slots);
        self.write_frame_uniforms(scene);
        self.times.lap(names.plan, &mut clock);

        let (readback, _) = self.readback.as_ref().expect("ensured above");
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        if fold_words > 0 {
            let (buf, _, _) = self.fold.as_ref().expect("ensured above");
            enc.clear_buffer(buf, 0, Some(4 * fold_words));
        }
        if want_frame {
            let t = &self.targets[&(w, h)];
            match (self.vis.as_ref(), &t.vis) {
                (Some(v), Some((vis_view, vis_group, vis_depth))) if vis => {
                    let pipes = (&v.raster, v.raster_fold.as_ref());
                    let depth = DepthUse::ClearedStencil(vis_depth);
                    self.encode_main_pass(&mut enc, scene, vis_view, depth, &folded, pipes);
                    self.encode_resolve_pass(
                        &mut enc,
                        scene,
                        v,
                        (&t.main, vis_depth),
                        vis_group,
                        &shade_regions,
                    );
                }
                _ => {
                    let pipes = (&self.pipeline, self.fold_pipeline.as_ref());
                    let depth = DepthUse::Cleared(&t.depth);
                    self.encode_main_pass(&mut enc, scene, &t.main, depth, &folded, pipes);
                }
            }
            if let Some(u) = used {
                enc.copy_texture_to_buffer(
                    wgpu::TexelCopyTextureInfo {
                        texture: &t.texture,
                        mip_level: 0,
                        origin: wgpu::Origin3d {
                            x: u.x0,
                            y: u.y0,
                            z: 0,
                        },
                        aspect: wgpu::TextureAspect::All,
                    },
                    wgpu::TexelCopyBufferInfo {
                        buffer: readback,
                        layout: wgpu::TexelCopyBufferLayout {
                            offset: 0,
                            bytes_per_row: Some(pitch),
                            rows_per_image: Some(u.h),
                        },
                    },
                    wgpu::Extent3d {
                        width: u.w,
                        height: u.h,
                        depth_or_array_layers: 1,
                    },
                );
            }
        }
        if fold_words > 0 {
            let (buf, _, _) = self.fold.as_ref().expect("ensured above");
            enc.copy_buffer_to_buffer(buf, 0, readback, fold_off, 4 * fold_words);
        }
        for page in 0..pages.len() {
            self.encode_atlas_page(&mut enc, scene, &regions, &places, page, n, &offsets);
        }
        self.queue.submit([enc.finish()]);
        readback.map_async(wgpu::MapMode::Read, 0..total, |_| {});
        self.times.lap(names.encode, &mut clock);
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        self.times.lap(names.wait, &mut clock);

        let (frame, sils) = {
            let view = readback
                .get_mapped_range(0..total)
                .map_err(|e| RenderError::Gpu(e.to_string()))?;
            let bytes: &[u8] = &view;
            let sil = |i: usize| -> Silhouette {
                let id = scene.objects[i].instance_id;
                if let Some((r, base)) = folded[i] {
                    let start = (fold_off + 4 * base as u64) as usize;
                    let zs: Vec<f32> = words(&bytes[start..][..4 * (r.w * r.h) as usize])
                        .map(|v| if v == 0 { 0.0 } else { f32::from_bits(!v) })
                        .collect();
                    silhouette_from_region(i, id, &k, Some(r), &zs, 0, 0)
                } else if let Some(r) = regions[i] {
                    let rp = padded_row(4 * r.w) as usize;
                    let start = offsets[i] as usize;
                    let mut zs = Vec::with_capacity((r.w * r.h) as usize);
                    for y in 0..r.h as usize {
                        let row = &bytes[start + y * rp..][..4 * r.w as usize];
                        zs.extend(words(row).map(f32::from_bits));
                    }
                    silhouette_from_region(i, id, &k, Some(r), &zs, ox, oy)
                } else {
                    silhouette_from_region(i, id, &k, None, &[], ox, oy)
                }
            };
            rayon::join(
                || {
                    want_frame.then(|| {
                        unpack_frame(&bytes[..frame_len as usize], scene, pitch as usize, used)
                    })
                },
                || (0..n_sil).into_par_iter().map(sil).collect::<Vec<_>>(),
            )
        };
        readback.unmap();
        self.times.lap(names.unpack, &mut clock);
        Ok((frame, sils))
    }

    /// Encodes the main pass into `color`: every object, those of `folded` with `pipes.1`
    /// (the pass plus the atomic silhouette write), the others with `pipes.0`. The forward
    /// pipelines shade into the frame target, the visibility ones key the visibility target.
    fn encode_main_pass(
        &self,
        enc: &mut wgpu::CommandEncoder,
        scene: &RenderScene,
        color: &wgpu::TextureView,
        depth: DepthUse<'_>,
        folded: &[Option<(Region, u32)>],
        pipes: (&Culled, Option<&Culled>),
    ) {
        let mut pass = begin_cleared_pass(enc, "frame pass", color, depth);
        // Folded objects are drawn with the fold pipeline, the others with the plain one, in
        // scene order (the order decides depth ties, so the frame equals `render`'s).
        let shade_fold = match (pipes.1, &self.fold) {
            (Some(p), Some((_, g, _))) if folded.iter().any(|f| f.is_some()) => {
                pass.set_bind_group(3, g, &[]);
                Some(p)
            }
            _ => None,
        };
        pass.set_bind_group(0, &self.frame_group, &[]);
        let mut current = None;
        for (i, o) in scene.objects.iter().enumerate() {
            let fold_it = shade_fold.is_some() && folded.get(i).is_some_and(|f| f.is_some());
            let cull = self.culls(o);
            if current != Some((fold_it, cull)) {
                let pair = match shade_fold {
                    Some(p) if fold_it => p,
                    _ => pipes.0,
                };
                pass.set_pipeline(&pair[cull as usize]);
                current = Some((fold_it, cull));
            }
            let m = &self.meshes[o.mesh_index];
            // (Used by the visibility pipelines only.)
            pass.set_stencil_reference(stencil_key(i));
            pass.set_bind_group(1, &self.object_group, &[(i as u64 * OBJECT_STRIDE) as u32]);
            pass.set_bind_group(2, &m.texture_group, &[]);
            pass.set_vertex_buffer(0, m.vertices.slice(..));
            pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..m.index_count, 0, 0..1);
        }
    }

    /// Encodes the visibility buffer's resolve into the frame target `color` (cleared to zero,
    /// the background): per object with a box in `regions`, one full-screen triangle
    /// scissored to it, which shades the pixels keyed with that object (`target.1`: the
    /// visibility pass's stencil keys).
    fn encode_resolve_pass(
        &self,
        enc: &mut wgpu::CommandEncoder,
        scene: &RenderScene,
        v: &VisPipelines,
        target: (&wgpu::TextureView, &wgpu::TextureView),
        vis_group: &wgpu::BindGroup,
        regions: &[Option<Region>],
    ) {
        let depth = DepthUse::StencilTest(target.1);
        let mut pass = begin_cleared_pass(enc, "resolve pass", target.0, depth);
        pass.set_pipeline(&v.resolve);
        pass.set_bind_group(0, &self.frame_group, &[]);
        pass.set_bind_group(3, vis_group, &[]);
        for (i, o) in scene.objects.iter().enumerate() {
            let m = &self.meshes[o.mesh_index];
            let (Some(r), Some(g)) = (regions[i], &m.resolve_group) else {
                continue;
            };
            pass.set_scissor_rect(r.x0, r.y0, r.w, r.h);
            pass.set_stencil_reference(stencil_key(i));
            pass.set_bind_group(1, &self.object_group, &[(i as u64 * OBJECT_STRIDE) as u32]);
            pass.set_bind_group(2, g, &[]);
            pass.draw(0..3, 0..1);
        }
    }

    /// Encodes atlas page `page`: the objects placed on it, each alone in its region (uniform
    /// slot `slot0 + i`), then the copy of each region into the readback buffer at
    /// `offsets[i]`.
    #[allow(clippy::too_many_arguments)]
    fn encode_atlas_page(
        &self,
        enc: &mut wgpu::CommandEncoder,
        scene: &RenderScene,
        regions: &[Option<Region>],
        places: &[Placement],
        page: usize,
        slot0: usize,
        offsets: &[u64],
    ) {
        let on_page: Vec<usize> = (0..regions.len())
            .filter(|&i| regions[i].is_some() && places[i].page == page)
            .collect();
        let atlas = self.atlas.as_ref().expect("ensured by the caller");
        let (readback, _) = self.readback.as_ref().expect("ensured by the caller");
        {
            let mut pass = begin_cleared_pass(
                enc,
                "silhouette pass",
                &atlas.z,
                DepthUse::Cleared(&atlas.depth),
            );
            pass.set_bind_group(0, &self.frame_group, &[]);
            let mut current = None;
            for &i in &on_page {
                let (r, p) = (regions[i].expect("filtered"), places[i]);
                let cull = self.culls(&scene.objects[i]);
                if current != Some(cull) {
                    pass.set_pipeline(&self.silhouette_pipeline[cull as usize]);
                    current = Some(cull);
                }
                let m = &self.meshes[scene.objects[i].mesh_index];
                let slot = (slot0 + i) as u64 * OBJECT_STRIDE;
                pass.set_viewport(p.x as f32, p.y as f32, r.w as f32, r.h as f32, 0.0, 1.0);
                pass.set_scissor_rect(p.x, p.y, r.w, r.h);
                pass.set_bind_group(1, &self.object_group, &[slot as u32]);
                pass.set_bind_group(2, &m.texture_group, &[]);
                pass.set_vertex_buffer(0, m.vertices.slice(..));
                pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..m.index_count, 0, 0..1);
            }
        }
        for &i in &on_page {
            let (r, p) = (regions[i].expect("filtered"), places[i]);
            enc.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture: &atlas.z_tex,
                    mip_level: 0,
                    origin: wgpu::Origin3d {
                        x: p.x,
                        y: p.y,
                        z: 0,
                    },
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: offsets[i],
                        bytes_per_row: Some(padded_row(4 * r.w)),
                        rows_per_image: Some(r.h),
                    },
                },
                wgpu::Extent3d {
                    width: r.w,
                    height: r.h,
                    depth_or_array_layers: 1,
                },
            );
        }
    }
}

/// The projection coefficients (see `shader.wgsl`) that map a `tw × th` target onto the region
/// of an image with intrinsics `k` whose top-left pixel is `(x0, y0)`.
fn projection(k: &Intrinsics, x0: u32, y0: u32, tw: u32, th: u32) -> [f32; 4] {
    // Region pixel (x, y) is image pixel (x0 + x, y0 + y): shift the principal point, then
    // NDC x = 2(u + 0.5)/W − 1, NDC y = 1 − 2(v + 0.5)/H with u = fx·x/z + cx.
    let cx = k.cx - x0 as f64;
    let cy = k.cy - y0 as f64;
    let (w, h) = (tw as f64, th as f64);
    [
        (2.0 * k.fx / w) as f32,
        (2.0 * (cx + 0.5) / w - 1.0) as f32,
        (-2.0 * k.fy / h) as f32,
        (1.0 - 2.0 * (cy + 0.5) / h) as f32,
    ]
}

fn words(bytes: &[u8]) -> impl Iterator<Item = u32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

/// Unpacks one row of main-target texels (`MAIN_FORMAT`, see `shader.wgsl`'s `fs`).
fn unpack_row(
    texels: &[u8],
    background: [u8; 3],
    rgb: &mut [u8],
    depth: &mut [f32],
    instance: &mut [u32],
    mut normals: Option<&mut [Vec3]>,
) {
    for (x, t) in texels.chunks_exact(MAIN_TEXEL as usize).enumerate() {
        let word =
            |j: usize| u32::from_le_bytes([t[4 * j], t[4 * j + 1], t[4 * j + 2], t[4 * j + 3]]);
        let id = word(2);
        instance[x] = id;
        depth[x] = f32::from_bits(word(1));
        let c = if id == 0 {
            background
        } else {
            let p = word(0);
            [p as u8, (p >> 8) as u8, (p >> 16) as u8]
        };
        rgb[3 * x..3 * x + 3].copy_from_slice(&c);
        if let Some(n) = normals.as_deref_mut() {
            if id != 0 {
                n[x] = oct_decode(word(3));
            }
        }
    }
}

/// The smallest region holding every region of `regions`, `None` when there is none.
fn union_region(regions: &[Option<Region>]) -> Option<Region> {
    regions
        .iter()
        .flatten()
        .fold(None, |acc: Option<Region>, r| {
            Some(match acc {
                None => *r,
                Some(a) => {
                    let (x0, y0) = (a.x0.min(r.x0), a.y0.min(r.y0));
                    let x1 = (a.x0 + a.w).max(r.x0 + r.w);
                    let y1 = (a.y0 + a.h).max(r.y0 + r.h);
                    Region {
                        x0,
                        y0,
                        w: x1 - x0,
                        h: y1 - y0,
                    }
                }
            })
        })
}

/// The [`Frame`] of the mapped main target: `bytes` holds region `used` of it (`pitch` bytes
/// per row), rows unpacked on rayon; every pixel outside `used` is background (the scene's
/// background colour, depth 0, id 0 and a zero normal), as are background pixels inside it.
fn unpack_frame(bytes: &[u8], scene: &RenderScene, pitch: usize, used: Option<Region>) -> Frame {
    let (w, h) = (scene.camera.width, scene.camera.height);
    let (wu, n) = (w as usize, w as usize * h as usize);
    let bg = scene.background;
    let mut rgb: Vec<u8> = bg.iter().copied().cycle().take(3 * n).collect();
    let mut depth = vec![0f32; n];
    let mut instance = vec![0u32; n];
    let mut normals = if scene.normals {
        vec![Vec3::ZERO; n]
    } else {
        Vec::new()
    };
    if let Some(u) = used {
        let (x0, x1) = (u.x0 as usize, (u.x0 + u.w) as usize);
        let skip = u.y0 as usize;
        let row_len = MAIN_TEXEL as usize * u.w as usize;
        let rows = rgb
            .par_chunks_mut(3 * wu.max(1))
            .zip(depth.par_chunks_mut(wu.max(1)))
            .zip(instance.par_chunks_mut(wu.max(1)))
            .skip(skip)
            .take(u.h as usize)
            .enumerate();
        if scene.normals {
            rows.zip(
                normals
                    .par_chunks_mut(wu.max(1))
                    .skip(skip)
                    .take(u.h as usize),
            )
            .for_each(|((y, ((c, z), id)), nr)| {
                let t = &bytes[y * pitch..][..row_len];
                let (c, z, id) = (&mut c[3 * x0..3 * x1], &mut z[x0..x1], &mut id[x0..x1]);
                unpack_row(t, bg, c, z, id, Some(&mut nr[x0..x1]));
            });
        } else {
            rows.for_each(|(y, ((c, z), id))| {
                let t = &bytes[y * pitch..][..row_len];
                let (c, z, id) = (&mut c[3 * x0..3 * x1], &mut z[x0..x1], &mut id[x0..x1]);
                unpack_row(t, bg, c, z, id, None);
            });
        }
    }
    Frame {
        rgb: image::RgbImage::from_raw(w, h, rgb).expect("w*h*3 bytes"),
        depth: DepthMap {
            width: w,
            height: h,
            data: depth,
        },
        instance,
        normals: scene.normals.then_some(normals),
    }
}

impl Renderer for WgpuRenderer {
    fn backend_name(&self) -> String {
        self.name.clone()
    }

    fn set_meshes(&mut self, meshes: &[bico_dataset::Mesh]) -> Result<(), RenderError> {
        use wgpu::util::DeviceExt;
        let mut out = Vec::with_capacity(meshes.len());
        // The visibility buffer's resolve reads the index and vertex buffers as storage.
        let storage = if self.vis.is_some() {
            wgpu::BufferUsages::STORAGE
        } else {
            wgpu::BufferUsages::empty()
        };
        for (i, m) in meshes.iter().enumerate() {
            let prep = prepare_mesh(i, m)?;
            let outward = closed_outward(&prep.positions, &prep.indices);
            // Upload the outward side counter-clockwise (the culling pipelines' front face);
            // the triangle order, and so `primitive_index`, stays.
            let gpu_indices: Vec<[u32; 3]> = match outward {
                Some(Outward::Clockwise) => {
                    prep.indices.iter().map(|t| [t[0], t[2], t[1]]).collect()
                }
                _ => prep.indices.clone(),
            };
            let verts: Vec<Vertex> = (0..prep.positions.len())
                .map(|k| Vertex {
                    pos: prep.positions[k].to_array(),
                    nor: prep.normals[k].to_array(),
                    col: prep.albedo[k],
                    uv: prep.uvs[k].to_array(),
                })
                .collect();
            let vertices = self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("vertices"),
                    contents: bytemuck::cast_slice(&verts),
                    usage: wgpu::BufferUsages::VERTEX | storage,
                });
            let indices = self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("indices"),
                    contents: bytemuck::cast_slice(&gpu_indices),
                    usage: wgpu::BufferUsages::INDEX | storage,
                });
            let (texture_group, view) = self.texture_group(prep.texture.as_ref());
            let resolve_group = self.vis.as_ref().map(|v| {
                self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("resolve mesh"),
                    layout: &v.mesh_layout,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: wgpu::BindingResource::TextureView(&view),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: wgpu::BindingResource::Sampler(&self.sampler),
                        },
                        wgpu::BindGroupEntry {
                            binding: 2,
                            resource: indices.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 3,
                            resource: vertices.as_entire_binding(),
                        },
                    ],
                })
            });
            out.push(GpuMesh {
                vertices,
                indices,
                index_count: prep.indices.len() as u32 * 3,
                texture_group,
                resolve_group,
                has_texture: prep.texture.is_some(),
                closed: outward.is_some(),
                prep,
            });
        }
        self.meshes = out;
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

/// What a pass does with its depth(-stencil) attachment.
#[derive(Clone, Copy)]
enum DepthUse<'a> {
    /// Reverse-z depth cleared to 0 (far), discarded after the pass.
    Cleared(&'a wgpu::TextureView),
    /// The same, and the stencil cleared to 0 and kept (the visibility pass).
    ClearedStencil(&'a wgpu::TextureView),
    /// Depth and stencil read only (the resolve's stencil test).
    StencilTest(&'a wgpu::TextureView),
}

/// A render pass that clears `color` to zero and keeps it, with its depth attachment used as
/// `depth` says: the main, visibility, resolve and silhouette passes.
fn begin_cleared_pass<'e>(
    enc: &'e mut wgpu::CommandEncoder,
    label: &str,
    color: &wgpu::TextureView,
    depth: DepthUse<'_>,
) -> wgpu::RenderPass<'e> {
    let cleared_depth = Some(wgpu::Operations {
        load: wgpu::LoadOp::Clear(0.0),
        store: wgpu::StoreOp::Discard,
    });
    let (view, depth_ops, stencil_ops) = match depth {
        DepthUse::Cleared(v) => (v, cleared_depth, None),
        DepthUse::ClearedStencil(v) => (
            v,
            cleared_depth,
            Some(wgpu::Operations {
                load: wgpu::LoadOp::Clear(0),
                store: wgpu::StoreOp::Store,
            }),
        ),
        DepthUse::StencilTest(v) => (v, None, None),
    };
    enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: color,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                store: wgpu::StoreOp::Store,
            },
        })],
        depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
            view,
            depth_ops,
            stencil_ops,
        }),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
}

/// Group 2 of the forward pass (and bindings 0 and 1 of the resolve's group 2): the mesh's
/// texture and its filtering sampler, both read by fragment shaders.
fn texture_entries() -> [wgpu::BindGroupLayoutEntry; 2] {
    [
        wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Texture {
                sample_type: wgpu::TextureSampleType::Float { filterable: true },
                view_dimension: wgpu::TextureViewDimension::D2,
                multisampled: false,
            },
            count: None,
        },
        wgpu::BindGroupLayoutEntry {
            binding: 1,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
            count: None,
        },
    ]
}

/// A single-sample, single-mip 2D texture of `w`×`h` texels.
fn texture_2d(
    device: &wgpu::Device,
    label: &str,
    w: u32,
    h: u32,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest::proptest! {
        /// Packed rectangles lie inside their page, never overlap, and pages respect max_h.
        #[test]
        fn shelf_pack_is_disjoint_and_in_bounds(
            sizes in proptest::collection::vec((1u32..300, 1u32..300), 0..24),
        ) {
            let (page_w, max_h) = (512u32, 600u32);
            let (places, pages) = shelf_pack(&sizes, page_w, max_h);
            proptest::prop_assert_eq!(places.len(), sizes.len());
            for (i, (p, s)) in places.iter().zip(&sizes).enumerate() {
                proptest::prop_assert!(p.x + s.0 <= page_w);
                proptest::prop_assert!(p.y + s.1 <= pages[p.page]);
                proptest::prop_assert!(pages[p.page] <= max_h);
                for (q, t) in places.iter().zip(&sizes).skip(i + 1) {
                    let apart = p.page != q.page
                        || p.x + s.0 <= q.x
                        || q.x + t.0 <= p.x
                        || p.y + s.1 <= q.y
                        || q.y + t.1 <= p.y;
                    proptest::prop_assert!(apart, "{:?} {:?} overlap", (p, s), (q, t));
                }
            }
        }
    }

    #[test]
    fn shelf_pack_starts_a_page_when_full() {
        let (places, pages) = shelf_pack(&[(100, 80), (100, 80), (100, 50)], 150, 100);
        assert_eq!(pages, [80, 80, 50]);
        assert_eq!(places.iter().map(|p| p.page).collect::<Vec<_>>(), [0, 1, 2]);
        let (places, pages) = shelf_pack(&[(60, 40), (60, 30), (60, 20)], 150, 100);
        assert_eq!(pages, [60]);
        assert_eq!(
            places,
            [
                Placement {
                    page: 0,
                    x: 0,
                    y: 0
                },
                Placement {
                    page: 0,
                    x: 60,
                    y: 0
                },
                Placement {
                    page: 0,
                    x: 0,
                    y: 40
                },
            ]
        );
    }
}
