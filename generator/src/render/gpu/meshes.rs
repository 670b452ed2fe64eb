//! Mesh upload: vertex and index buffers (outward side counter-clockwise for closed meshes),
//! the mesh texture and the bind groups that draw it.

use super::pipelines::Vertex;
use super::targets::texture_2d;
use super::WgpuRenderer;
use crate::render::{closed_outward, prepare_mesh, Outward, PreparedMesh, RenderError};
use wgpu::util::DeviceExt;

/// One uploaded mesh.
pub(super) struct GpuMesh {
    pub vertices: wgpu::Buffer,
    pub indices: wgpu::Buffer,
    pub index_count: u32,
    pub texture_group: wgpu::BindGroup,
    /// The resolve pass's group 2 (texture, sampler, index and vertex storage), when the
    /// device has the visibility-buffer path.
    pub resolve_group: Option<wgpu::BindGroup>,
    pub has_texture: bool,
    /// The surface is closed and consistently oriented ([`closed_outward`]); its index buffer
    /// is uploaded with the outward side counter-clockwise.
    pub closed: bool,
    pub prep: PreparedMesh,
}

/// The sampler of mesh textures: repeating, bilinear.
pub(super) fn texture_sampler(device: &wgpu::Device) -> wgpu::Sampler {
    device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("texture sampler"),
        address_mode_u: wgpu::AddressMode::Repeat,
        address_mode_v: wgpu::AddressMode::Repeat,
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        ..Default::default()
    })
}

/// The triangles to upload: the outward side counter-clockwise (the culling pipelines' front
/// face); the triangle order, and so `primitive_index`, stays.
fn upload_indices(prep: &PreparedMesh, outward: Option<Outward>) -> Vec<[u32; 3]> {
    match outward {
        Some(Outward::Clockwise) => prep.indices.iter().map(|t| [t[0], t[2], t[1]]).collect(),
        _ => prep.indices.clone(),
    }
}

/// The vertices of a prepared mesh in the vertex buffer's layout.
fn upload_vertices(prep: &PreparedMesh) -> Vec<Vertex> {
    (0..prep.positions.len())
        .map(|k| Vertex {
            pos: prep.positions[k].to_array(),
            nor: prep.normals[k].to_array(),
            col: prep.albedo[k],
            uv: prep.uvs[k].to_array(),
        })
        .collect()
}

impl WgpuRenderer {
    /// Prepares mesh `i` and uploads it.
    pub(super) fn upload_mesh(
        &self,
        i: usize,
        m: &bico_dataset::Mesh,
    ) -> Result<GpuMesh, RenderError> {
        // The visibility buffer's resolve reads the index and vertex buffers as storage.
        let storage = if self.vis.is_some() {
            wgpu::BufferUsages::STORAGE
        } else {
            wgpu::BufferUsages::empty()
        };
        let prep = prepare_mesh(i, m)?;
        let outward = closed_outward(&prep.positions, &prep.indices);
        let vertices = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("vertices"),
                contents: bytemuck::cast_slice(&upload_vertices(&prep)),
                usage: wgpu::BufferUsages::VERTEX | storage,
            });
        let indices = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("indices"),
                contents: bytemuck::cast_slice(&upload_indices(&prep, outward)),
                usage: wgpu::BufferUsages::INDEX | storage,
            });
        let (texture_group, view) = self.texture_group(prep.texture.as_ref());
        let resolve_group = self.resolve_group(&view, &indices, &vertices);
        Ok(GpuMesh {
            vertices,
            indices,
            index_count: prep.indices.len() as u32 * 3,
            texture_group,
            resolve_group,
            has_texture: prep.texture.is_some(),
            closed: outward.is_some(),
            prep,
        })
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
            layout: &self.layouts.texture,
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

    /// The resolve pass's group 2 of a mesh (texture `view`, the sampler, `indices` and
    /// `vertices` as storage), `None` without the visibility-buffer path.
    fn resolve_group(
        &self,
        view: &wgpu::TextureView,
        indices: &wgpu::Buffer,
        vertices: &wgpu::Buffer,
    ) -> Option<wgpu::BindGroup> {
        let v = self.vis.as_ref()?;
        Some(self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("resolve mesh"),
            layout: &v.mesh_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(view),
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
        }))
    }
}
