//! Command encoding of one submission: the main pass (forward, or visibility buffer plus
//! resolve), the atlas pages, and the copies of every result into the readback buffer.

use super::pipelines::{Culled, VisPipelines};
use super::plan::Plan;
use super::readback::padded_row;
use super::uniforms::OBJECT_STRIDE;
use super::WgpuRenderer;
use crate::render::{Region, RenderScene};

/// The stencil key of scene object `i` (1..=255, 0 = background). Keys repeat past 255
/// objects; the resolve shader's exact key test then sorts those pixels out.
pub(super) fn stencil_key(i: usize) -> u32 {
    (i % 255) as u32 + 1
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

/// Copies the `w × h` texels of `texture` at `(x, y)` into `buffer` at `offset`, rows
/// `bytes_per_row` apart.
fn copy_texels(
    enc: &mut wgpu::CommandEncoder,
    texture: &wgpu::Texture,
    (x, y): (u32, u32),
    (w, h): (u32, u32),
    buffer: &wgpu::Buffer,
    offset: u64,
    bytes_per_row: u32,
) {
    enc.copy_texture_to_buffer(
        wgpu::TexelCopyTextureInfo {
            texture,
            mip_level: 0,
            origin: wgpu::Origin3d { x, y, z: 0 },
            aspect: wgpu::TextureAspect::All,
        },
        wgpu::TexelCopyBufferInfo {
            buffer,
            layout: wgpu::TexelCopyBufferLayout {
                offset,
                bytes_per_row: Some(bytes_per_row),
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

impl WgpuRenderer {
    /// Encodes everything `plan` draws into one command buffer, submits it and asks for the
    /// readback buffer's mapping: the fold buffer's clear, the main pass and the copy of its
    /// used box, the fold buffer's copy, then each atlas page.
    pub(super) fn encode_and_submit(&self, scene: &RenderScene, plan: &Plan) {
        let (readback, _) = self.readback.as_ref().expect("ensured by the plan");
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        let fold_bytes = 4 * plan.fold_words;
        if fold_bytes > 0 {
            let (buf, _, _) = self.fold.as_ref().expect("ensured by the plan");
            enc.clear_buffer(buf, 0, Some(fold_bytes));
        }
        if plan.want_frame {
            self.encode_frame(&mut enc, scene, plan, readback);
        }
        if fold_bytes > 0 {
            let (buf, _, _) = self.fold.as_ref().expect("ensured by the plan");
            enc.copy_buffer_to_buffer(buf, 0, readback, plan.layout.fold_off, fold_bytes);
        }
        for page in 0..plan.pages.len() {
            self.encode_atlas_page(&mut enc, scene, plan, page);
        }
        self.queue.submit([enc.finish()]);
        readback.map_async(wgpu::MapMode::Read, 0..plan.layout.total, |_| {});
    }

    /// Encodes the main pass into the frame target (through the visibility buffer and its
    /// resolve when the plan says so) and the copy of its used box to the start of `readback`.
    fn encode_frame(
        &self,
        enc: &mut wgpu::CommandEncoder,
        scene: &RenderScene,
        plan: &Plan,
        readback: &wgpu::Buffer,
    ) {
        let t = &self.targets[&(plan.k.width, plan.k.height)];
        match (self.vis.as_ref(), &t.vis) {
            (Some(v), Some((vis_view, vis_group, vis_depth))) if plan.vis => {
                let pipes = (&v.raster, v.raster_fold.as_ref());
                let depth = DepthUse::ClearedStencil(vis_depth);
                self.encode_main_pass(enc, scene, vis_view, depth, &plan.folded, pipes);
                self.encode_resolve_pass(
                    enc,
                    scene,
                    v,
                    (&t.main, vis_depth),
                    vis_group,
                    &plan.shade_regions,
                );
            }
            _ => {
                let pipes = (&self.forward.main, self.forward.fold.as_ref());
                let depth = DepthUse::Cleared(&t.depth);
                self.encode_main_pass(enc, scene, &t.main, depth, &plan.folded, pipes);
            }
        }
        if let Some(u) = plan.used {
            let pitch = plan.layout.pitch;
            copy_texels(
                enc,
                &t.texture,
                (u.x0, u.y0),
                (u.w, u.h),
                readback,
                0,
                pitch,
            );
        }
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
    /// slot `n + i`, `n` the scene's object count), then the copy of each region into the
    /// readback buffer at its offset in the plan's layout.
    fn encode_atlas_page(
        &self,
        enc: &mut wgpu::CommandEncoder,
        scene: &RenderScene,
        plan: &Plan,
        page: usize,
    ) {
        let (regions, places) = (&plan.regions, &plan.places);
        let slot0 = scene.objects.len();
        let on_page: Vec<usize> = (0..regions.len())
            .filter(|&i| regions[i].is_some() && places[i].page == page)
            .collect();
        let atlas = self.atlas.as_ref().expect("ensured by the plan");
        let (readback, _) = self.readback.as_ref().expect("ensured by the plan");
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
                    pass.set_pipeline(&self.forward.silhouette[cull as usize]);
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
            let offset = plan.layout.offsets[i];
            let row = padded_row(4 * r.w);
            copy_texels(
                enc,
                &atlas.z_tex,
                (p.x, p.y),
                (r.w, r.h),
                readback,
                offset,
                row,
            );
        }
    }
}
