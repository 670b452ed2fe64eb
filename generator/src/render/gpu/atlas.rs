//! The silhouette atlas: one target (planar z as `u32` bits, and its depth test), grown on
//! demand, into whose pages the objects' canvas regions are shelf-packed.

use super::pipelines::{DEPTH_FORMAT, UINT_FORMAT};
use super::targets::texture_2d;
use super::WgpuRenderer;
use crate::render::Region;

/// The silhouette atlas (planar z as u32 bits, and the depth test), grown on demand.
pub(super) struct Atlas {
    pub w: u32,
    pub h: u32,
    pub z_tex: wgpu::Texture,
    pub z: wgpu::TextureView,
    pub depth: wgpu::TextureView,
}

/// Where one object's canvas region sits in the atlas.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Placement {
    pub page: usize,
    pub x: u32,
    pub y: u32,
}

/// Shelf packing of rectangles `(w, h)` into pages `page_w` wide and at most `max_h` tall
/// (every rectangle must fit in one page). Tallest first (ties by index), left to right, a new
/// shelf when a row is full, a new page when a shelf would pass `max_h`. Returns each
/// rectangle's placement (in input order) and each page's used height. Deterministic.
pub(super) fn shelf_pack(
    sizes: &[(u32, u32)],
    page_w: u32,
    max_h: u32,
) -> (Vec<Placement>, Vec<u32>) {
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

impl WgpuRenderer {
    /// Packs the atlas regions (`None`: not on the atlas) into pages at most `limit` texels
    /// on a side and grows the atlas to hold them. Returns each region's placement and each
    /// page's used height; both empty when no region goes on the atlas.
    pub(super) fn pack_atlas(
        &mut self,
        regions: &[Option<Region>],
        limit: u32,
    ) -> (Vec<Placement>, Vec<u32>) {
        if !regions.iter().any(|r| r.is_some()) {
            return (Vec::new(), Vec::new());
        }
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
        (places, pages)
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
}
