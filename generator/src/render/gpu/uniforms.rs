//! The uniform blocks the shaders read (frame: lights, material, camera; object: pose,
//! projection, fold region) and their writes before each submission.

use super::plan::Plan;
use super::WgpuRenderer;
use crate::render::{Light, Region, RenderScene, MAX_LIGHTS};
use bico_dataset::Intrinsics;
use bytemuck::{Pod, Zeroable};
use glam::Mat4;
use std::num::NonZeroU64;

/// Bytes between two object blocks in the object buffer (the dynamic-offset alignment).
pub(super) const OBJECT_STRIDE: u64 = 256;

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

/// The uniforms of one draw: which scene object, its projection and (fold pass) its image
/// region and the region's first word in the fold buffer.
struct Slot {
    object: usize,
    proj: [f32; 4],
    fold: Option<(Region, u32)>,
}

/// The frame uniform buffer and its bind group (group 0).
pub(super) fn frame_buffer(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
) -> (wgpu::Buffer, wgpu::BindGroup) {
    let buf = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("frame uniforms"),
        size: std::mem::size_of::<FrameU>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("frame"),
        layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: buf.as_entire_binding(),
        }],
    });
    (buf, group)
}

/// An object uniform buffer of `capacity` blocks and its bind group (group 1, one block at a
/// dynamic offset).
pub(super) fn object_buffer(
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

/// The projection coefficients (see `shaders/shader.wgsl`) that map a `tw × th` target onto
/// the region of an image with intrinsics `k` whose top-left pixel is `(x0, y0)`.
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

/// The uniform block of one light: position (w = 1) or direction (w = 0), and colour times
/// intensity.
fn light_uniform(l: &Light) -> LightU {
    match *l {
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
    }
}

/// The frame block of `scene`: near plane, material, ambient, the first [`MAX_LIGHTS`]
/// lights and the camera.
fn frame_uniform(scene: &RenderScene) -> FrameU {
    let mut lights = [LightU::zeroed(); MAX_LIGHTS];
    let n = scene.lights.len().min(MAX_LIGHTS);
    for (dst, l) in lights.iter_mut().zip(&scene.lights) {
        *dst = light_uniform(l);
    }
    FrameU {
        params: [super::NEAR, scene.specular, scene.shininess, n as f32],
        ambient: [scene.ambient[0], scene.ambient[1], scene.ambient[2], 0.0],
        lights,
        cam: [
            scene.camera.fx as f32,
            scene.camera.fy as f32,
            scene.camera.cx as f32,
            scene.camera.cy as f32,
        ],
    }
}

/// The object block of `slot`: model-view and normal matrices, instance id, texture flag,
/// fold region and projection.
fn object_uniform(scene: &RenderScene, slot: &Slot, has_texture: bool) -> ObjectU {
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
    ObjectU {
        mv: mv.to_cols_array(),
        nm: nm.to_cols_array(),
        info: [
            o.instance_id,
            has_texture as u32,
            fold_h,
            slot.object as u32 + 1,
        ],
        proj: slot.proj,
        fold,
    }
}

/// The draws of one submission: slots `0..n` are the main pass (image projection, fold
/// regions), `n + i` is atlas object `i` (its canvas region's projection).
fn slots(scene: &RenderScene, plan: &Plan) -> Vec<Slot> {
    let k = &plan.k;
    let image_proj = projection(k, 0, 0, k.width, k.height);
    let mut slots: Vec<Slot> = (0..scene.objects.len())
        .map(|i| Slot {
            object: i,
            proj: image_proj,
            fold: plan.folded.get(i).copied().flatten(),
        })
        .collect();
    slots.extend((0..plan.n_sil).map(|i| Slot {
        object: i,
        proj: plan.regions[i].map_or([0.0; 4], |r| projection(&plan.ck, r.x0, r.y0, r.w, r.h)),
        fold: None,
    }));
    slots
}

impl WgpuRenderer {
    /// Writes the object blocks of every draw of `plan`, then the frame block.
    pub(super) fn write_uniforms(&mut self, scene: &RenderScene, plan: &Plan) {
        self.write_object_uniforms(scene, &slots(scene, plan));
        self.write_frame_uniforms(scene);
    }

    /// Writes the frame uniforms (lights, material) of `scene`.
    fn write_frame_uniforms(&self, scene: &RenderScene) {
        let u = frame_uniform(scene);
        self.queue
            .write_buffer(&self.frame_buf, 0, bytemuck::bytes_of(&u));
    }

    /// Writes one object uniform block per slot (slot `j` at dynamic offset `j·OBJECT_STRIDE`),
    /// growing the object buffer to a power of two when it is too small.
    fn write_object_uniforms(&mut self, scene: &RenderScene, slots: &[Slot]) {
        let n = slots.len() as u64;
        if n > self.object_capacity {
            let cap = n.next_power_of_two();
            let (b, g) = object_buffer(&self.device, &self.layouts.object, cap);
            self.object_buf = b;
            self.object_group = g;
            self.object_capacity = cap;
        }
        let mut bytes = vec![0u8; (n * OBJECT_STRIDE) as usize];
        for (j, slot) in slots.iter().enumerate() {
            let mesh = scene.objects[slot.object].mesh_index;
            let u = object_uniform(scene, slot, self.meshes[mesh].has_texture);
            let off = j * OBJECT_STRIDE as usize;
            bytes[off..off + std::mem::size_of::<ObjectU>()]
                .copy_from_slice(bytemuck::bytes_of(&u));
        }
        if !bytes.is_empty() {
            self.queue.write_buffer(&self.object_buf, 0, &bytes);
        }
    }
}
