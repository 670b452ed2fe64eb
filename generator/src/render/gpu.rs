//! The wgpu backend: headless, no window, one device per renderer. Pipelines are built once in
//! [`WgpuRenderer::new`], meshes are uploaded once per scene in `set_meshes`, render targets are
//! cached by size, so a frame costs uniform writes, one render pass and the readback.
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
    proj: [f32; 4],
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
        let size = wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        };
        let texture = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("mesh texture"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8UnormSrgb,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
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
        let size = wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        };
        let make = |format, usage| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: Some("target"),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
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

    /// Writes the frame uniforms for a region of an image with intrinsics `k`.
    fn write_frame_uniforms(
        &self,
        scene: &RenderScene,
        k: &Intrinsics,
        region: Region,
        tw: u32,
        th: u32,
    ) {
        // Region pixel (x, y) is image pixel (x0 + x, y0 + y): shift the principal point, then
        // NDC x = 2(u + 0.5)/W − 1, NDC y = 1 − 2(v + 0.5)/H with u = fx·x/z + cx.
        let cx = k.cx - region.x0 as f64;
        let cy = k.cy - region.y0 as f64;
        let (w, h) = (tw as f64, th as f64);
        let proj = [
            (2.0 * k.fx / w) as f32,
            (2.0 * (cx + 0.5) / w - 1.0) as f32,
            (-2.0 * k.fy / h) as f32,
            (1.0 - 2.0 * (cy + 0.5) / h) as f32,
        ];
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
            proj,
            params: [NEAR, scene.specular, scene.shininess, n as f32],
            ambient: [scene.ambient[0], scene.ambient[1], scene.ambient[2], 0.0],
            lights,
        };
        self.queue
            .write_buffer(&self.frame_buf, 0, bytemuck::bytes_of(&u));
    }

    fn write_object_uniforms(&mut self, scene: &RenderScene) {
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
            };
            let off = i * OBJECT_STRIDE as usize;
            bytes[off..off + std::mem::size_of::<ObjectU>()]
                .copy_from_slice(bytemuck::bytes_of(&u));
        }
        if !bytes.is_empty() {
            self.queue.write_buffer(&self.object_buf, 0, &bytes);
        }
    }

    /// Encodes one pass over `objects` into the targets of size `(tw, th)` and reads back the
    /// `rw × rh` top-left part of the listed targets (0 colour, 1 z, 2 id, 3 normals).
    fn draw_and_read(
        &self,
        objects: &[usize],
        scene: &RenderScene,
        (tw, th): (u32, u32),
        (rw, rh): (u32, u32),
        silhouette: bool,
        read: &[usize],
    ) -> Result<Vec<Vec<u8>>, RenderError> {
        let t = &self.targets[&(tw, th)];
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
            let colour_attachments: Vec<_> = if silhouette {
                vec![att(&t.z, wgpu::Color::TRANSPARENT)]
            } else {
                vec![
                    att(&t.colour, clear_colour),
                    att(&t.z, wgpu::Color::TRANSPARENT),
                    att(&t.id, wgpu::Color::TRANSPARENT),
                    att(&t.n, wgpu::Color::TRANSPARENT),
                ]
            };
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
            pass.set_pipeline(if silhouette {
                &self.silhouette_pipeline
            } else {
                &self.pipeline
            });
            pass.set_bind_group(0, &self.frame_group, &[]);
            for &i in objects {
                let o = &scene.objects[i];
                let m = &self.meshes[o.mesh_index];
                pass.set_bind_group(1, &self.object_group, &[(i as u64 * OBJECT_STRIDE) as u32]);
                pass.set_bind_group(2, &m.texture_group, &[]);
                pass.set_vertex_buffer(0, m.vertices.slice(..));
                pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..m.index_count, 0, 0..1);
            }
        }
        let pitch = padded_row(4 * rw);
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
                        rows_per_image: Some(rh),
                    },
                },
                wgpu::Extent3d {
                    width: rw,
                    height: rh,
                    depth_or_array_layers: 1,
                },
            );
        }
        self.queue.submit([enc.finish()]);
        let len = pitch as u64 * rh as u64;
        for &k in read {
            t.readback[k].map_async(wgpu::MapMode::Read, 0..len, |_| {});
        }
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        let mut out = Vec::with_capacity(read.len());
        for &k in read {
            let buf = &t.readback[k];
            {
                let view = buf
                    .get_mapped_range(0..len)
                    .map_err(|e| RenderError::Gpu(e.to_string()))?;
                let mut tight = Vec::with_capacity((4 * rw * rh) as usize);
                for row in view.chunks_exact(pitch as usize) {
                    tight.extend_from_slice(&row[..(4 * rw) as usize]);
                }
                out.push(tight);
            }
            buf.unmap();
        }
        Ok(out)
    }
}

fn words(bytes: &[u8]) -> impl Iterator<Item = u32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

/// Target sizes are rounded up so that silhouettes of varying size reuse a few target sets.
fn round_target(x: u32, limit: u32) -> u32 {
    (x.div_ceil(128) * 128).min(limit.max(x))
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
        validate_scene(scene, self.meshes.len())?;
        let k = scene.camera;
        let (w, h) = (k.width, k.height);
        self.ensure_targets(w, h)?;
        self.write_object_uniforms(scene);
        let full = Region { x0: 0, y0: 0, w, h };
        self.write_frame_uniforms(scene, &k, full, w, h);
        let all: Vec<usize> = (0..scene.objects.len()).collect();
        let read: &[usize] = if scene.normals {
            &[0, 1, 2, 3]
        } else {
            &[0, 1, 2]
        };
        let bufs = self.draw_and_read(&all, scene, (w, h), (w, h), false, read)?;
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
        validate_scene(scene, self.meshes.len())?;
        let (ck, ox, oy) = canvas(&scene.camera, canvas_scale)?;
        self.write_object_uniforms(scene);
        let limit = self.device.limits().max_texture_dimension_2d;
        let mut out = Vec::with_capacity(scene.objects.len());
        for (i, o) in scene.objects.iter().enumerate() {
            let region = object_region(&ck, &self.meshes[o.mesh_index].prep, &o.pose);
            let zs: Vec<f32> = match region {
                None => Vec::new(),
                Some(r) => {
                    let (tw, th) = (round_target(r.w, limit), round_target(r.h, limit));
                    self.ensure_targets(tw, th)?;
                    self.write_frame_uniforms(scene, &ck, r, tw, th);
                    let bufs = self.draw_and_read(&[i], scene, (tw, th), (r.w, r.h), true, &[1])?;
                    words(&bufs[0]).map(f32::from_bits).collect()
                }
            };
            out.push(silhouette_from_region(
                i,
                o.instance_id,
                &scene.camera,
                region,
                &zs,
                ox,
                oy,
            ));
        }
        Ok(out)
    }
}
