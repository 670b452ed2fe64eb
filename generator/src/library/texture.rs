//! Procedural textures for the built-in objects: a square atlas cut into rectangular regions,
//! each painted by a function of the region's local (s, t) coordinates, plus the ingredients
//! those functions use (seeded lattice noise, text-like glyph rows, stripes, logos).
//!
//! Every pattern is a pure function of the object's seed and the coordinates, so a texture is
//! the same bytes on every run. This module never reads files and never uses global randomness.

use glam::{DVec2, DVec3, Vec2};
use image::RgbImage;

/// Side of every built-in texture atlas, pixels.
pub(crate) const ATLAS: u32 = 256;

/// Colour in [0, 1]³ (sRGB, as stored).
pub(crate) type Rgb = [f64; 3];

/// A rectangle of the atlas, pixels (y down). Local coordinates (s, t) ∈ [0, 1]² map onto it
/// with a one-texel inset on every side, so bilinear sampling never reaches a neighbour region.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Region {
    pub x0: u32,
    pub y0: u32,
    pub w: u32,
    pub h: u32,
}

impl Region {
    pub const fn new(x0: u32, y0: u32, w: u32, h: u32) -> Self {
        Self { x0, y0, w, h }
    }

    /// Atlas uv (u right, v up, as `Mesh::uvs`) of local (s, t), t up.
    pub fn uv(&self, st: DVec2) -> Vec2 {
        let px = self.x0 as f64 + 1.0 + st.x * (self.w as f64 - 2.0);
        let py = self.y0 as f64 + 1.0 + (1.0 - st.y) * (self.h as f64 - 2.0);
        Vec2::new((px / ATLAS as f64) as f32, (1.0 - py / ATLAS as f64) as f32)
    }

    /// Local (s, t) of the centre of pixel (px, py); slightly outside [0, 1] in the inset.
    fn local(&self, px: u32, py: u32) -> DVec2 {
        DVec2::new(
            (px as f64 + 0.5 - self.x0 as f64 - 1.0) / (self.w as f64 - 2.0),
            1.0 - (py as f64 + 0.5 - self.y0 as f64 - 1.0) / (self.h as f64 - 2.0),
        )
    }
}

/// Paints `region` of `img` with `f(s, t)`.
pub(crate) fn paint(img: &mut RgbImage, region: Region, f: impl Fn(DVec2) -> Rgb) {
    for py in region.y0..region.y0 + region.h {
        for px in region.x0..region.x0 + region.w {
            let c = f(region.local(px, py));
            img.put_pixel(px, py, image::Rgb(c.map(to_u8)));
        }
    }
}

fn to_u8(c: f64) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// A new black atlas.
pub(crate) fn atlas() -> RgbImage {
    RgbImage::new(ATLAS, ATLAS)
}

/// FNV-1a of the object's name: its texture seed.
pub(crate) fn seed_of(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A hash of (seed, i, j, k) in [0, 1).
pub(crate) fn hash(seed: u64, i: i64, j: i64, k: i64) -> f64 {
    let mut h = mix64(seed ^ 0x9e37_79b9_7f4a_7c15);
    for v in [i, j, k] {
        h = mix64(h ^ (v as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    }
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1] on the integer lattice, trilinear with smoothstep weights.
pub(crate) fn noise3(seed: u64, p: DVec3) -> f64 {
    let f = p.floor();
    let d = p - f;
    let w = d * d * (DVec3::splat(3.0) - 2.0 * d);
    let (i, j, k) = (f.x as i64, f.y as i64, f.z as i64);
    let mut acc = 0.0;
    for (dx, wx) in [(0, 1.0 - w.x), (1, w.x)] {
        for (dy, wy) in [(0, 1.0 - w.y), (1, w.y)] {
            for (dz, wz) in [(0, 1.0 - w.z), (1, w.z)] {
                acc += wx * wy * wz * hash(seed, i + dx, j + dy, k + dz);
            }
        }
    }
    acc
}

/// Four octaves of [`noise3`], in [0, 1].
pub(crate) fn fbm3(seed: u64, p: DVec3) -> f64 {
    let mut acc = 0.0;
    let mut amp = 0.5;
    let mut q = p;
    let mut norm = 0.0;
    for o in 0..4 {
        acc += amp * noise3(seed.wrapping_add(o), q);
        norm += amp;
        amp *= 0.5;
        q *= 2.03;
    }
    acc / norm
}

/// Linear blend of two colours.
pub(crate) fn mix(a: Rgb, b: Rgb, w: f64) -> Rgb {
    let w = w.clamp(0.0, 1.0);
    [
        a[0] + (b[0] - a[0]) * w,
        a[1] + (b[1] - a[1]) * w,
        a[2] + (b[2] - a[2]) * w,
    ]
}

/// A colour scaled by `k`.
pub(crate) fn shade(c: Rgb, k: f64) -> Rgb {
    c.map(|v| v * k)
}

/// Hex `0xRRGGBB` to a colour.
pub(crate) const fn hex(v: u32) -> Rgb {
    [
        ((v >> 16) & 0xff) as f64 / 255.0,
        ((v >> 8) & 0xff) as f64 / 255.0,
        (v & 0xff) as f64 / 255.0,
    ]
}

/// Text-like rows of glyphs: true where a glyph cell is inked. A row occupies t ∈ [t0, t0 + h],
/// s ∈ [s0, s1]; each glyph is a 3 × 5 bitmap (plus a one-cell gap) drawn from the hash, some
/// glyphs are spaces. `aspect` is the region's width / height, so glyphs are not stretched.
pub(crate) fn glyph_ink(seed: u64, st: DVec2, row: (f64, f64, f64, f64), aspect: f64) -> bool {
    let (t0, h, s0, s1) = row;
    if st.y < t0 || st.y >= t0 + h || st.x < s0 || st.x >= s1 {
        return false;
    }
    let cell = h / 6.0; // 5 rows + 1 gap, in t units
    let cell_s = cell / aspect;
    let gx = ((st.x - s0) / cell_s).floor() as i64;
    let gy = ((st.y - t0) / cell).floor() as i64;
    let glyph = gx.div_euclid(4);
    let cx = gx.rem_euclid(4);
    if cx == 3 || !(0..5).contains(&gy) {
        return false;
    }
    let key = (t0 * 1000.0).round() as i64;
    if hash(seed, key, glyph, 99) < 0.18 {
        return false;
    }
    hash(seed, key, glyph, cx * 5 + gy) < 0.55
}

/// A filled disc of radius `r` around `c` in local coordinates scaled by `aspect` in s.
pub(crate) fn in_disc(st: DVec2, c: DVec2, r: f64, aspect: f64) -> bool {
    let d = DVec2::new((st.x - c.x) * aspect, st.y - c.y);
    d.length() <= r
}
