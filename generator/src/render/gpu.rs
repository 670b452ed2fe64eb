//! The wgpu backend: headless, no window, one device per renderer. Pipelines are built once in
//! [`WgpuRenderer::new`], meshes are uploaded once per scene in `set_meshes`, render targets are
//! cached by size, so a frame costs uniform writes, one render pass and the readback.
//!
//! Silhouettes: every object's region of the enlarged canvas is shelf-packed into one atlas
//! target; all objects are drawn in ONE pass (each with its own viewport, scissor and
//! region projection; regions are disjoint, so one depth buffer serves all), copied into one
//! readback buffer and mapped once. The atlas and its readback buffer only grow, so a steady
//! run allocates no GPU memory per frame.
//!
//! Targets (MSAA off, so masks are exact): `Rgba8UnormSrgb` colour, planar z as the bits of an
//! f32 in an `R32Uint` target (the GL backend can neither copy a depth texture nor render to
//! `R32Float`; on Vulkan this is bit-identical), an `R32Uint` instance id, normals octahedral-
//! packed in an `R32Uint`, and a reverse-z `Depth32Float` depth test (infinite far plane).
//! The projection is built exactly from the intrinsics with pixel centres at integer (u, v).
//!
//! This module must never decide visibility on its own: it only rasterises; `visibility` reads
//! the buffers.

use super::{
    canvas, object_region, oct_decode, prepare_mesh, silhouette_from_region, srgb_to_linear,
    validate_scene, Frame, Light, PreparedMesh, Region, RenderError, RenderScene, Renderer,
    Silhouette, MAX_LIGHTS,
};
use bico_dataset::{DepthMap, Intrinsics};
use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Vec3};
use std::collections::HashMap;
use std::num::NonZeroU64;

/// Near plane of the reverse-z depth test, metres (there is no far plane).
pub const NEAR: f32 = 0.01;

const OBJECT_STRIDE: u64 = 256;
const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const UINT_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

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
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ObjectU {
    mv: [f32; 16],
    nm: [f32; 16],
    info: [u32; 4],
    proj: [f32; 4],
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
    has_texture: bool,
    prep: PreparedMesh,
}

/// Render targets of one size.
struct Targets {
    colour: wgpu::TextureView,
    z: wgpu::TextureView,
    id: wgpu::TextureView,
    n: wgpu::TextureView,
    depth: wgpu::TextureView,
    textures: [wgpu::Texture; 4], // colour, z, id, n
    readback: [wgpu::Buffer; 4],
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

/// The wgpu renderer.
pub struct WgpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    name: String,
    pipeline: wgpu::RenderPipeline,
    silhouette_pipeline: wgpu::RenderPipeline,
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
    sil_readback: Option<(wgpu::Buffer, u64)>,
    times: super::PhaseTimes,
}

fn padded_row(bytes: u32) -> u32 {
    bytes.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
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
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("bico renderer"),
            required_features: wgpu::Features::empty(),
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
            entries: &[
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
            ],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("bico layout"),
            bind_group_layouts: &[
                Some(&frame_layout),
                Some(&object_layout),
                Some(&texture_layout),
            ],
            immediate_size: 0,
        });
        let vertex_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x3, 3 => Float32x2],
        };
        let make = |entry: &str, targets: &[Option<wgpu::ColorTargetState>]| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(entry),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some("vs"),
                    compilation_options: Default::default(),
                    buffers: &[Some(vertex_layout.clone())],
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    cull_mode: None,
                    ..Default::default()
                },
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
                    targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let uint_target = Some(wgpu::ColorTargetState {
            format: UINT_FORMAT,
            blend: None,
            write_mask: wgpu::ColorWrites::ALL,
        });
        let pipeline = make(
            "fs",
            &[
                Some(wgpu::ColorTargetState {
                    format: COLOUR_FORMAT,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                }),
                uint_target.clone(),
                uint_target.clone(),
                uint_target.clone(),
            ],
        );
        let silhouette_pipeline = make("fs_depth", &[uint_target]);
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
        let (object_buf, object_group) = Self::object_buffer(&device, &object_layout, 16);
        Ok(Self {
            device,
            queue,
            name,
            pipeline,
            silhouette_pipeline,
            frame_buf,
            frame_group,
            object_layout,
            object_buf,
            object_group,
            object_capacity: 16,
            texture_layout,
            sampler,
            meshes: Vec::new(),
            targets: HashMap::new(),
            atlas: None,
            sil_readback: None,
            times: Default::default(),
        })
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

    fn texture_group(&self, tex: Option<&image::RgbImage>) -> wgpu::BindGroup {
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
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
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
        })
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
        let rw = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let textures = [
            make(COLOUR_FORMAT, rw),
            make(UINT_FORMAT, rw),
            make(UINT_FORMAT, rw),
            make(UINT_FORMAT, rw),
        ];
        let depth = make(DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let readback = std::array::from_fn(|_| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                size: padded_row(4 * w) as u64 * h as u64,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        });
        let view = |t: &wgpu::Texture| t.create_view(&Default::default());
        let t = Targets {
            colour: view(&textures[0]),
            z: view(&textures[1]),
            id: view(&textures[2]),
            n: view(&textures[3]),
            depth: view(&depth),
            textures,
            readback,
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
        };
        self.queue
            .write_buffer(&self.frame_buf, 0, bytemuck::bytes_of(&u));
    }

    /// Writes the object uniforms of `scene`, object `i` with projection `projs[i]`.
    fn write_object_uniforms(&mut self, scene: &RenderScene, projs: &[[f32; 4]]) {
        let n = scene.objects.len() as u64;
        if n > self.object_capacity {
            let cap = n.next_power_of_two();
            let (b, g) = Self::object_buffer(&self.device, &self.object_layout, cap);
            self.object_buf = b;
            self.object_group = g;
            self.object_capacity = cap;
        }
        let mut bytes = vec![0u8; (n * OBJECT_STRIDE) as usize];
        for (i, o) in scene.objects.iter().enumerate() {
            let r = o.pose.r;
            let mv = Mat4::from_cols(
                r.x_axis.extend(0.0),
                r.y_axis.extend(0.0),
                r.z_axis.extend(0.0),
                o.pose.t.extend(1.0),
            );
            let nm = Mat4::from_mat3(r.inverse().transpose());
            let u = ObjectU {
                mv: mv.to_cols_array(),
                nm: nm.to_cols_array(),
                info: [
                    o.instance_id,
                    self.meshes[o.mesh_index].has_texture as u32,
                    0,
                    0,
                ],
                proj: projs[i],
            };
            let off = i * OBJECT_STRIDE as usize;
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

    /// Grows the silhouette readback buffer to at least `len` bytes (it never shrinks).
    fn ensure_sil_readback(&mut self, len: u64) {
        if self.sil_readback.as_ref().is_some_and(|(_, l)| *l >= len) {
            return;
        }
        let len = len.next_power_of_two().max(1 << 16);
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("silhouette readback"),
            size: len,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.sil_readback = Some((buf, len));
    }

    /// Encodes the main pass over all objects into the `(w, h)` targets and reads back the
    /// listed targets (0 colour, 1 z, 2 id, 3 normals), tightly packed.
    fn draw_frame(
        &mut self,
        scene: &RenderScene,
        (w, h): (u32, u32),
        read: &[usize],
    ) -> Result<Vec<Vec<u8>>, RenderError> {
        let mut clock = std::time::Instant::now();
        let t = &self.targets[&(w, h)];
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        {
            let bg = scene.background;
            let clear_colour = wgpu::Color {
                r: srgb_to_linear(bg[0]) as f64,
                g: srgb_to_linear(bg[1]) as f64,
                b: srgb_to_linear(bg[2]) as f64,
                a: 1.0,
            };
            let att = |view, c| {
                Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(c),
                        store: wgpu::StoreOp::Store,
                    },
                })
            };
            let colour_attachments = [
                att(&t.colour, clear_colour),
                att(&t.z, wgpu::Color::TRANSPARENT),
                att(&t.id, wgpu::Color::TRANSPARENT),
                att(&t.n, wgpu::Color::TRANSPARENT),
            ];
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("frame pass"),
                color_attachments: &colour_attachments,
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &t.depth,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(0.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.frame_group, &[]);
            for (i, o) in scene.objects.iter().enumerate() {
                let m = &self.meshes[o.mesh_index];
                pass.set_bind_group(1, &self.object_group, &[(i as u64 * OBJECT_STRIDE) as u32]);
                pass.set_bind_group(2, &m.texture_group, &[]);
                pass.set_vertex_buffer(0, m.vertices.slice(..));
                pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..m.index_count, 0, 0..1);
            }
        }
        let pitch = padded_row(4 * w);
        for &k in read {
            enc.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture: &t.textures[k],
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: &t.readback[k],
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(pitch),
                        rows_per_image: Some(h),
                    },
                },
                wgpu::Extent3d {
                    width: w,
                    height: h,
                    depth_or_array_layers: 1,
                },
            );
        }
        self.queue.submit([enc.finish()]);
        let len = pitch as u64 * h as u64;
        for &k in read {
            t.readback[k].map_async(wgpu::MapMode::Read, 0..len, |_| {});
        }
        self.times.lap("frame: encode + submit", &mut clock);
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        self.times
            .lap("frame: GPU wait (raster + copy)", &mut clock);
        let mut out = Vec::with_capacity(read.len());
        for &k in read {
            let buf = &t.readback[k];
            {
                let view = buf
                    .get_mapped_range(0..len)
                    .map_err(|e| RenderError::Gpu(e.to_string()))?;
                let mut tight = Vec::with_capacity((4 * w * h) as usize);
                for row in view.chunks_exact(pitch as usize) {
                    tight.extend_from_slice(&row[..(4 * w) as usize]);
                }
                out.push(tight);
            }
            buf.unmap();
        }
        self.times.lap("frame: map + copy out", &mut clock);
        Ok(out)
    }

    /// Draws the objects of atlas page `page` (each alone in its region, one pass), copies
    /// each region into the readback buffer and returns each drawn object's planar depths
    /// (row-major `region.w × region.h`) as `(object, depths)`.
    fn draw_silhouette_page(
        &mut self,
        scene: &RenderScene,
        regions: &[Option<Region>],
        places: &[Placement],
        page: usize,
    ) -> Result<Vec<(usize, Vec<f32>)>, RenderError> {
        let mut clock = std::time::Instant::now();
        let on_page: Vec<usize> = (0..regions.len())
            .filter(|&i| regions[i].is_some() && places[i].page == page)
            .collect();
        // Byte offset of each object's rows in the readback buffer (256-aligned).
        let mut offsets = Vec::with_capacity(on_page.len());
        let mut total = 0u64;
        for &i in &on_page {
            let r = regions[i].expect("filtered");
            offsets.push(total);
            let len = padded_row(4 * r.w) as u64 * r.h as u64;
            total += len.div_ceil(256) * 256;
        }
        self.ensure_sil_readback(total.max(256));
        let atlas = self.atlas.as_ref().expect("ensured by the caller");
        let (readback, _) = self.sil_readback.as_ref().expect("ensured above");
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("silhouettes"),
            });
        {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("silhouette pass"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &atlas.z,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &atlas.depth,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(0.0),
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.silhouette_pipeline);
            pass.set_bind_group(0, &self.frame_group, &[]);
            for &i in &on_page {
                let (r, p) = (regions[i].expect("filtered"), places[i]);
                let m = &self.meshes[scene.objects[i].mesh_index];
                pass.set_viewport(p.x as f32, p.y as f32, r.w as f32, r.h as f32, 0.0, 1.0);
                pass.set_scissor_rect(p.x, p.y, r.w, r.h);
                pass.set_bind_group(1, &self.object_group, &[(i as u64 * OBJECT_STRIDE) as u32]);
                pass.set_bind_group(2, &m.texture_group, &[]);
                pass.set_vertex_buffer(0, m.vertices.slice(..));
                pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..m.index_count, 0, 0..1);
            }
        }
        for (&i, &off) in on_page.iter().zip(&offsets) {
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
                        offset: off,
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
        self.queue.submit([enc.finish()]);
        let total = total.max(256);
        readback.map_async(wgpu::MapMode::Read, 0..total, |_| {});
        self.times.lap("silhouettes: encode + submit", &mut clock);
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        self.times
            .lap("silhouettes: GPU wait (raster + copy)", &mut clock);
        let mut out = Vec::with_capacity(on_page.len());
        {
            let view = readback
                .get_mapped_range(0..total)
                .map_err(|e| RenderError::Gpu(e.to_string()))?;
            for (&i, &off) in on_page.iter().zip(&offsets) {
                let r = regions[i].expect("filtered");
                let pitch = padded_row(4 * r.w) as usize;
                let mut zs = Vec::with_capacity((r.w * r.h) as usize);
                for y in 0..r.h as usize {
                    let row = &view[off as usize + y * pitch..][..4 * r.w as usize];
                    zs.extend(words(row).map(f32::from_bits));
                }
                out.push((i, zs));
            }
        }
        readback.unmap();
        self.times.lap("silhouettes: map + copy out", &mut clock);
        Ok(out)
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

impl Renderer for WgpuRenderer {
    fn backend_name(&self) -> String {
        self.name.clone()
    }

    fn set_meshes(&mut self, meshes: &[bico_dataset::Mesh]) -> Result<(), RenderError> {
        use wgpu::util::DeviceExt;
        let mut out = Vec::with_capacity(meshes.len());
        for (i, m) in meshes.iter().enumerate() {
            let prep = prepare_mesh(i, m)?;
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
                    usage: wgpu::BufferUsages::VERTEX,
                });
            let indices = self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("indices"),
                    contents: bytemuck::cast_slice(&prep.indices),
                    usage: wgpu::BufferUsages::INDEX,
                });
            let texture_group = self.texture_group(prep.texture.as_ref());
            out.push(GpuMesh {
                vertices,
                indices,
                index_count: prep.indices.len() as u32 * 3,
                texture_group,
                has_texture: prep.texture.is_some(),
                prep,
            });
        }
        self.meshes = out;
        Ok(())
    }

    fn render(&mut self, scene: &RenderScene) -> Result<Frame, RenderError> {
        let mut clock = std::time::Instant::now();
        validate_scene(scene, self.meshes.len())?;
        let k = scene.camera;
        let (w, h) = (k.width, k.height);
        self.ensure_targets(w, h)?;
        let proj = projection(&k, 0, 0, w, h);
        self.write_object_uniforms(scene, &vec![proj; scene.objects.len()]);
        self.write_frame_uniforms(scene);
        let read: &[usize] = if scene.normals {
            &[0, 1, 2, 3]
        } else {
            &[0, 1, 2]
        };
        self.times.lap("frame: uniforms", &mut clock);
        let bufs = self.draw_frame(scene, (w, h), read)?;
        clock = std::time::Instant::now();
        let instance: Vec<u32> = words(&bufs[2]).collect();
        let depth: Vec<f32> = words(&bufs[1]).map(f32::from_bits).collect();
        let bg = scene.background;
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        for (px, &id) in bufs[0].chunks_exact(4).zip(&instance) {
            if id == 0 {
                rgb.extend_from_slice(&bg);
            } else {
                rgb.extend_from_slice(&px[..3]);
            }
        }
        let normals = scene.normals.then(|| {
            words(&bufs[3])
                .zip(&instance)
                .map(|(p, &id)| if id == 0 { Vec3::ZERO } else { oct_decode(p) })
                .collect()
        });
        self.times.lap("frame: unpack", &mut clock);
        Ok(Frame {
            rgb: image::RgbImage::from_raw(w, h, rgb).expect("w*h*3 bytes"),
            depth: DepthMap {
                width: w,
                height: h,
                data: depth,
            },
            instance,
            normals,
        })
    }

    fn render_silhouettes(
        &mut self,
        scene: &RenderScene,
        canvas_scale: u32,
    ) -> Result<Vec<Silhouette>, RenderError> {
        let mut clock = std::time::Instant::now();
        validate_scene(scene, self.meshes.len())?;
        let (ck, ox, oy) = canvas(&scene.camera, canvas_scale)?;
        let limit = self.device.limits().max_texture_dimension_2d;
        if ck.width > limit || ck.height > limit {
            return Err(RenderError::BadScene(format!(
                "silhouette canvas {}×{} exceeds the adapter's limit {limit}",
                ck.width, ck.height
            )));
        }
        let regions: Vec<Option<Region>> = scene
            .objects
            .iter()
            .map(|o| object_region(&ck, &self.meshes[o.mesh_index].prep, &o.pose))
            .collect();
        let sizes: Vec<(u32, u32)> = regions
            .iter()
            .map(|r| r.map_or((0, 0), |r| (r.w, r.h)))
            .collect();
        // A narrow atlas keeps the per-frame clear small; once grown, its width is used whole.
        let widest = sizes.iter().map(|s| s.0).max().unwrap_or(0);
        let page_w = widest
            .max(512)
            .max(self.atlas.as_ref().map_or(0, |a| a.w))
            .min(limit);
        let (places, pages) = shelf_pack(&sizes, page_w, limit);
        let tallest = pages.iter().copied().max().unwrap_or(1).max(1);
        // Round the atlas up so that a run's varying scenes settle on one size.
        self.ensure_atlas(page_w, (tallest.div_ceil(256) * 256).min(limit));
        let projs: Vec<[f32; 4]> = regions
            .iter()
            .map(|r| r.map_or([0.0; 4], |r| projection(&ck, r.x0, r.y0, r.w, r.h)))
            .collect();
        self.write_object_uniforms(scene, &projs);
        self.write_frame_uniforms(scene);
        self.times
            .lap("silhouettes: regions + pack + uniforms", &mut clock);
        let mut depths: Vec<Vec<f32>> = vec![Vec::new(); scene.objects.len()];
        for page in 0..pages.len() {
            for (i, zs) in self.draw_silhouette_page(scene, &regions, &places, page)? {
                depths[i] = zs;
            }
        }
        clock = std::time::Instant::now();
        let out = scene
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| {
                silhouette_from_region(
                    i,
                    o.instance_id,
                    &scene.camera,
                    regions[i],
                    &depths[i],
                    ox,
                    oy,
                )
            })
            .collect();
        self.times
            .lap("silhouettes: crop to image + count + bbox", &mut clock);
        Ok(out)
    }

    fn take_phase_times(&mut self) -> super::PhaseTimes {
        std::mem::take(&mut self.times)
    }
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
