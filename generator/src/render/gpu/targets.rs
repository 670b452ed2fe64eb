//! What the passes draw into: the frame's render targets (cached by size) and the fold
//! storage buffer (grown on demand).

use super::pipelines::{DEPTH_FORMAT, MAIN_FORMAT, VIS_DEPTH_FORMAT, VIS_FORMAT};
use super::WgpuRenderer;
use crate::render::RenderError;

/// Render targets of one size.
pub(super) struct Targets {
    pub texture: wgpu::Texture,
    pub main: wgpu::TextureView,
    pub depth: wgpu::TextureView,
    /// The visibility target's view, the resolve pass's group 3 and the depth-stencil view,
    /// when the device has the visibility-buffer path.
    pub vis: Option<(wgpu::TextureView, wgpu::BindGroup, wgpu::TextureView)>,
}

/// A single-sample, single-mip 2D texture of `w`×`h` texels.
pub(super) fn texture_2d(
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

impl WgpuRenderer {
    /// Makes the render targets of a `w × h` frame unless they exist; fails when the device
    /// cannot hold them.
    pub(super) fn ensure_targets(&mut self, w: u32, h: u32) -> Result<(), RenderError> {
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

    /// Grows the fold storage buffer to at least `len` bytes (it never shrinks).
    pub(super) fn ensure_fold(&mut self, len: u64) {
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
            layout: &self.layouts.fold,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: buf.as_entire_binding(),
            }],
        });
        self.fold = Some((buf, group, len));
    }
}
