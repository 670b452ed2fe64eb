//! Shader modules, bind-group layouts and render pipelines, all built once when the renderer
//! is made, and the formats of the targets they draw into.

use bytemuck::{Pod, Zeroable};

/// The main target: sRGB colour, z bits, instance id, normal per texel.
pub(super) const MAIN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Uint;
/// Bytes per texel of [`MAIN_FORMAT`].
pub(super) const MAIN_TEXEL: u32 = 16;
/// The visibility target: (scene object + 1, triangle index), 0 = background.
pub(super) const VIS_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Uint;
/// The silhouette atlas: planar z bits.
pub(super) const UINT_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
pub(super) const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// The visibility pass's depth test (the same f32 depth) plus a stencil key per pixel
/// ([`stencil_key`](super::passes::stencil_key)) that lets the resolve skip other objects'
/// pixels before shading.
pub(super) const VIS_DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32FloatStencil8;

/// One vertex of an uploaded mesh (model frame).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct Vertex {
    pub pos: [f32; 3],
    pub nor: [f32; 3],
    pub col: [f32; 3],
    pub uv: [f32; 2],
}

/// The forward pipelines' vertex attributes: position, normal, colour, uv.
const VERTEX_ATTRIBUTES: [wgpu::VertexAttribute; 4] =
    wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x3, 3 => Float32x2];
/// The visibility pass's vertex attributes: the position only.
const POSITION_ATTRIBUTES: [wgpu::VertexAttribute; 1] = wgpu::vertex_attr_array![0 => Float32x3];

/// A geometry pipeline in two variants: `[0]` rasterises every triangle, `[1]` culls the
/// inward-facing ones (for closed meshes seen from outside; see
/// [`WgpuRenderer::culls`](super::WgpuRenderer::culls)).
pub(super) type Culled = [wgpu::RenderPipeline; 2];

/// The bind-group layouts shared by the forward and visibility-buffer pipelines.
pub(super) struct Layouts {
    /// Group 0: the frame uniforms.
    pub frame: wgpu::BindGroupLayout,
    /// Group 1: one object's uniforms, at a dynamic offset.
    pub object: wgpu::BindGroupLayout,
    /// Group 2 of the forward pass: the mesh's texture and sampler.
    pub texture: wgpu::BindGroupLayout,
    /// Group 3 of the fold pipelines: the fold storage buffer.
    pub fold: wgpu::BindGroupLayout,
}

impl Layouts {
    pub(super) fn new(device: &wgpu::Device) -> Self {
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
        let layout = |label: &str, entries: &[wgpu::BindGroupLayoutEntry]| {
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(label),
                entries,
            })
        };
        let fold_entry = wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: false },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        Self {
            frame: layout("frame", &[uniform_entry(false)]),
            object: layout("object", &[uniform_entry(true)]),
            texture: layout("texture", &texture_entries()),
            fold: layout("fold", &[fold_entry]),
        }
    }

    /// The geometry passes' pipeline layout: frame, object, texture, and `group3` (the fold
    /// buffer, for the fold pipelines).
    fn geometry(
        &self,
        device: &wgpu::Device,
        group3: Option<&wgpu::BindGroupLayout>,
    ) -> wgpu::PipelineLayout {
        device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("bico layout"),
            bind_group_layouts: &[
                Some(&self.frame),
                Some(&self.object),
                Some(&self.texture),
                group3,
            ],
            immediate_size: 0,
        })
    }
}

/// The forward path's pipelines (`shaders/shader.wgsl`).
pub(super) struct ForwardPipelines {
    /// Shades every fragment into the main target.
    pub main: Culled,
    /// Writes planar z into the silhouette atlas.
    pub silhouette: Culled,
    /// The main pass plus the fold's atomic silhouette write; `None` without fragment storage
    /// writes.
    pub fold: Option<Culled>,
}

impl ForwardPipelines {
    pub(super) fn new(device: &wgpu::Device, layouts: &Layouts, fold_ok: bool) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("bico shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../shaders/shader.wgsl").into()),
        });
        let layout = layouts.geometry(device, None);
        let make = |entry: &str, layout: &wgpu::PipelineLayout, format| {
            [false, true].map(|cull| forward_pipeline(device, &shader, entry, layout, format, cull))
        };
        Self {
            main: make("fs", &layout, MAIN_FORMAT),
            silhouette: make("fs_depth", &layout, UINT_FORMAT),
            fold: fold_ok.then(|| {
                make(
                    "fs_shade_fold",
                    &layouts.geometry(device, Some(&layouts.fold)),
                    MAIN_FORMAT,
                )
            }),
        }
    }
}

/// The visibility-buffer path's pipelines and layouts (see the module doc).
pub(super) struct VisPipelines {
    /// Position-only pass writing (object + 1, triangle).
    pub raster: Culled,
    /// The same with the fold's atomic silhouette write; `None` without fragment storage writes.
    pub raster_fold: Option<Culled>,
    /// One scissored full-screen triangle per object: ray-triangle hit and shading.
    pub resolve: wgpu::RenderPipeline,
    pub mesh_layout: wgpu::BindGroupLayout,
    pub target_layout: wgpu::BindGroupLayout,
}

impl VisPipelines {
    pub(super) fn new(device: &wgpu::Device, layouts: &Layouts, fold_ok: bool) -> Self {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("bico visibility-buffer shader"),
            source: wgpu::ShaderSource::Wgsl(
                format!(
                    "enable primitive_index;\n{}\n{}",
                    include_str!("../shaders/shader.wgsl"),
                    include_str!("../shaders/visbuf.wgsl")
                )
                .into(),
            ),
        });
        let raster = |vs: &str, fs: &str, layout: &wgpu::PipelineLayout| {
            [false, true].map(|cull| vis_raster_pipeline(device, &module, vs, fs, layout, cull))
        };
        let mesh_layout = resolve_mesh_layout(device);
        let target_layout = resolve_target_layout(device);
        let resolve_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("resolve layout"),
            bind_group_layouts: &[
                Some(&layouts.frame),
                Some(&layouts.object),
                Some(&mesh_layout),
                Some(&target_layout),
            ],
            immediate_size: 0,
        });
        Self {
            raster: raster("vs_vis", "fs_vis", &layouts.geometry(device, None)),
            raster_fold: fold_ok.then(|| {
                raster(
                    "vs_vis_fold",
                    "fs_vis_fold",
                    &layouts.geometry(device, Some(&layouts.fold)),
                )
            }),
            resolve: resolve_pipeline(device, &module, &resolve_layout),
            mesh_layout,
            target_layout,
        }
    }
}

/// Culling variants keep the outward side, counter-clockwise in the model frame (as
/// uploaded): the OpenCV camera frame (y down) and the projection's y flip together keep that
/// winding counter-clockwise in normalized device coordinates, wgpu's front face.
fn primitive(cull: bool) -> wgpu::PrimitiveState {
    wgpu::PrimitiveState {
        topology: wgpu::PrimitiveTopology::TriangleList,
        front_face: wgpu::FrontFace::Ccw,
        cull_mode: cull.then_some(wgpu::Face::Back),
        ..Default::default()
    }
}

/// An unblended colour target of `format` writing every channel.
fn color_target(format: wgpu::TextureFormat) -> wgpu::ColorTargetState {
    wgpu::ColorTargetState {
        format,
        blend: None,
        write_mask: wgpu::ColorWrites::ALL,
    }
}

/// The same stencil test and operations on both faces; failing fragments keep the stencil.
fn stencil(
    compare: wgpu::CompareFunction,
    pass_op: wgpu::StencilOperation,
    write_mask: u32,
) -> wgpu::StencilState {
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
}

/// A forward geometry pipeline: vertex shader `vs`, fragment shader `entry` into a `format`
/// target, the reverse-z depth test, inward faces culled when `cull`.
fn forward_pipeline(
    device: &wgpu::Device,
    shader: &wgpu::ShaderModule,
    entry: &str,
    layout: &wgpu::PipelineLayout,
    format: wgpu::TextureFormat,
    cull: bool,
) -> wgpu::RenderPipeline {
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(entry),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some("vs"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &VERTEX_ATTRIBUTES,
            })],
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
            module: shader,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            targets: &[Some(color_target(format))],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// A position-only pipeline of the visibility pass (`vs`, `fs`) into the visibility target.
fn vis_raster_pipeline(
    device: &wgpu::Device,
    module: &wgpu::ShaderModule,
    vs: &str,
    fs: &str,
    layout: &wgpu::PipelineLayout,
    cull: bool,
) -> wgpu::RenderPipeline {
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(fs),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module,
            entry_point: Some(vs),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &POSITION_ATTRIBUTES,
            })],
        },
        primitive: primitive(cull),
        // The forward depth test, and the object's key into the stencil where the fragment
        // passes it.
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
            module,
            entry_point: Some(fs),
            compilation_options: Default::default(),
            targets: &[Some(color_target(VIS_FORMAT))],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// The resolve pipeline: a full-screen triangle whose fragments shade the pixels keyed with
/// the drawn object.
fn resolve_pipeline(
    device: &wgpu::Device,
    module: &wgpu::ShaderModule,
    layout: &wgpu::PipelineLayout,
) -> wgpu::RenderPipeline {
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("fs_resolve"),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module,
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
            module,
            entry_point: Some("fs_resolve"),
            compilation_options: Default::default(),
            targets: &[Some(color_target(MAIN_FORMAT))],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// The resolve's group 2: the texture and sampler at the forward pass's bindings, plus the
/// mesh's index (2) and vertex (3) buffers as read-only storage.
fn resolve_mesh_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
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
    let [texture_a, texture_b] = texture_entries();
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("resolve mesh"),
        entries: &[texture_a, texture_b, storage(2), storage(3)],
    })
}

/// The resolve's group 3: the visibility target, read as a `u32` texture.
fn resolve_target_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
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
