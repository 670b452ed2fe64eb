//! The readback buffer: its layout (main-target rows, fold words, atlas regions), its growth,
//! the wait for the mapped submission, and the unpacking of the mapped bytes into the
//! [`Frame`] and the silhouettes, on rayon.

use super::pipelines::MAIN_TEXEL;
use super::plan::Plan;
use super::WgpuRenderer;
use crate::render::{
    oct_decode, silhouette_from_region, Frame, Region, RenderError, RenderScene, Silhouette,
};
use bico_dataset::DepthMap;
use glam::Vec3;
use rayon::prelude::*;

/// Bytes of a copied texture row of `bytes` bytes, padded to the copy alignment.
pub(super) fn padded_row(bytes: u32) -> u32 {
    bytes.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

fn align256(x: u64) -> u64 {
    x.div_ceil(256) * 256
}

/// Where each result of a submission lies in the readback buffer:
/// `[main target rows | fold words | atlas regions]`, each part 256-aligned.
pub(super) struct ReadbackLayout {
    /// Bytes per row of the main target's copied box.
    pub pitch: u32,
    /// Bytes of the main target's rows (0 without a frame).
    pub frame_len: u64,
    /// Offset of the fold words.
    pub fold_off: u64,
    /// Offset of each atlas region (per silhouette; 0 when not on the atlas).
    pub offsets: Vec<u64>,
    /// Bytes in use, at least 256.
    pub total: u64,
}

impl ReadbackLayout {
    /// The layout of a frame (when `want_frame`) whose box `used` is read back, `fold_words`
    /// fold words and the atlas regions `regions`.
    pub(super) fn new(
        want_frame: bool,
        used: Option<Region>,
        fold_words: u64,
        regions: &[Option<Region>],
    ) -> Self {
        let pitch = padded_row(MAIN_TEXEL * used.map_or(1, |r| r.w));
        let frame_len = match used {
            Some(r) if want_frame => pitch as u64 * r.h as u64,
            _ => 0,
        };
        let fold_off = align256(frame_len);
        let atlas_off = align256(fold_off + 4 * fold_words);
        let mut offsets = vec![0u64; regions.len()];
        let mut total = atlas_off;
        for (i, r) in regions.iter().enumerate() {
            if let Some(r) = r {
                offsets[i] = total;
                total = align256(total + padded_row(4 * r.w) as u64 * r.h as u64);
            }
        }
        Self {
            pitch,
            frame_len,
            fold_off,
            offsets,
            total: total.max(256),
        }
    }
}

/// The smallest region holding every region of `regions`, `None` when there is none.
pub(super) fn union_region(regions: &[Option<Region>]) -> Option<Region> {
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

fn words(bytes: &[u8]) -> impl Iterator<Item = u32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

/// Unpacks one row of main-target texels (`MAIN_FORMAT`, see `shaders/shader.wgsl`'s `fs`).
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

/// Silhouette `i` from the mapped readback `bytes`: from its fold words (stored as `!bits`
/// of the min-reduced z, 0 = no fragment), from its atlas region, or empty when it has
/// neither.
fn read_silhouette(bytes: &[u8], scene: &RenderScene, plan: &Plan, i: usize) -> Silhouette {
    let (k, id) = (&plan.k, scene.objects[i].instance_id);
    if let Some((r, base)) = plan.folded[i] {
        let start = (plan.layout.fold_off + 4 * base as u64) as usize;
        let zs: Vec<f32> = words(&bytes[start..][..4 * (r.w * r.h) as usize])
            .map(|v| if v == 0 { 0.0 } else { f32::from_bits(!v) })
            .collect();
        silhouette_from_region(i, id, k, Some(r), &zs, 0, 0)
    } else if let Some(r) = plan.regions[i] {
        let rp = padded_row(4 * r.w) as usize;
        let start = plan.layout.offsets[i] as usize;
        let mut zs = Vec::with_capacity((r.w * r.h) as usize);
        for y in 0..r.h as usize {
            let row = &bytes[start + y * rp..][..4 * r.w as usize];
            zs.extend(words(row).map(f32::from_bits));
        }
        silhouette_from_region(i, id, k, Some(r), &zs, plan.ox, plan.oy)
    } else {
        silhouette_from_region(i, id, k, None, &[], plan.ox, plan.oy)
    }
}

impl WgpuRenderer {
    /// Grows the readback buffer to at least `len` bytes (it never shrinks).
    pub(super) fn ensure_readback(&mut self, len: u64) {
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

    /// Waits for the submission and the readback buffer's mapping.
    pub(super) fn wait_for_gpu(&self) -> Result<(), RenderError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        Ok(())
    }

    /// Unpacks the mapped readback buffer into the frame (when the plan has one) and the
    /// silhouettes, both on rayon, then unmaps it.
    pub(super) fn unpack_readback(
        &self,
        scene: &RenderScene,
        plan: &Plan,
    ) -> Result<(Option<Frame>, Vec<Silhouette>), RenderError> {
        let (readback, _) = self.readback.as_ref().expect("ensured by the plan");
        let layout = &plan.layout;
        let out = {
            let view = readback
                .get_mapped_range(0..layout.total)
                .map_err(|e| RenderError::Gpu(e.to_string()))?;
            let bytes: &[u8] = &view;
            rayon::join(
                || {
                    plan.want_frame.then(|| {
                        let frame = &bytes[..layout.frame_len as usize];
                        unpack_frame(frame, scene, layout.pitch as usize, plan.used)
                    })
                },
                || {
                    (0..plan.n_sil)
                        .into_par_iter()
                        .map(|i| read_silhouette(bytes, scene, plan, i))
                        .collect::<Vec<_>>()
                },
            )
        };
        readback.unmap();
        Ok(out)
    }
}
