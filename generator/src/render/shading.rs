//! Shading shared by the backends and mirrored in the shaders: sRGB conversions (exact
//! formulas, tabulated), the Blinn-Phong formula ([`shade`]), the CPU backends' colour of a
//! surface point, bilinear texture sampling and the octahedral normal decoding of the wgpu
//! normals target.

use super::{Light, PreparedMesh, RenderScene, MAX_LIGHTS};
use glam::{Vec2, Vec3};

/// sRGB (8-bit) to linear: the exact piecewise formula ([`srgb_to_linear_formula`]),
/// tabulated.
pub fn srgb_to_linear(c: u8) -> f32 {
    static TABLE: std::sync::LazyLock<[f32; 256]> =
        std::sync::LazyLock::new(|| std::array::from_fn(|c| srgb_to_linear_formula(c as u8)));
    TABLE[c as usize]
}

/// sRGB (8-bit) to linear, the exact piecewise formula.
fn srgb_to_linear_formula(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Buckets of the coarse table of [`linear_to_srgb`] over [0, 1].
const SRGB_BUCKETS: usize = 4096;

/// The tables of [`linear_to_srgb`]: `thresholds[k]` is the smallest `c` in [0, 1] where
/// [`linear_to_srgb_formula`] reaches `k + 1`; `coarse[i]` is its value at `i / SRGB_BUCKETS`.
struct SrgbTables {
    thresholds: [f32; 255],
    coarse: [u8; SRGB_BUCKETS + 1],
}

static SRGB_TABLES: std::sync::LazyLock<SrgbTables> = std::sync::LazyLock::new(|| {
    // The formula is non-decreasing in c, and non-negative f32 order as their bits do:
    // bisect the bits of [0, 1] for each level.
    let thresholds = std::array::from_fn(|k| {
        let level = k as u8 + 1;
        let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if linear_to_srgb_formula(f32::from_bits(mid)) >= level {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        f32::from_bits(lo)
    });
    let coarse = std::array::from_fn(|i| linear_to_srgb_formula(i as f32 / SRGB_BUCKETS as f32));
    SrgbTables { thresholds, coarse }
});

/// Linear to 8-bit sRGB, clamped, rounded to nearest (what an `Rgba8UnormSrgb` target does):
/// [`linear_to_srgb_formula`], from tables (the level at the bucket's start, then up past
/// every threshold at or below `c`; a bucket spans less than one level). The same value as the
/// formula wherever the formula is monotonic (checked densely in the tests).
pub fn linear_to_srgb(c: f32) -> u8 {
    if c.is_nan() || c <= 0.0 {
        return 0;
    }
    if c >= 1.0 {
        return 255;
    }
    let t = &*SRGB_TABLES;
    let mut level = t.coarse[(c * SRGB_BUCKETS as f32) as usize];
    while level < 255 && t.thresholds[level as usize] <= c {
        level += 1;
    }
    level
}

/// Linear to 8-bit sRGB, clamped, rounded to nearest: the formula (mirrored in the shaders).
fn linear_to_srgb_formula(c: f32) -> u8 {
    let c = c.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5).floor().clamp(0.0, 255.0) as u8
}

/// The shading formula (linear RGB): Blinn-Phong with the camera at the origin.
/// `p` camera-frame point, `n` unit normal already turned towards the camera, `albedo` linear.
/// For each light `L` (unit, towards the light) with radiance `c·intensity`:
/// `albedo·(ambient + Σ max(n·L, 0)·c) + specular·Σ [n·L > 0] max(n·H, 0)^shininess·c`,
/// `H = normalize(L + V)`, `V = normalize(−p)`. Point lights have no distance fall-off.
/// (A renderer shading many points prepares the lights once with [`ShadeLights`].)
pub fn shade(scene: &RenderScene, p: Vec3, n: Vec3, albedo: [f32; 3]) -> [f32; 3] {
    ShadeLights::new(scene).shade(p, n, albedo)
}

/// A scene's lights and material prepared once for [`shade`]: each light's radiance, and a
/// directional light's unit direction towards it (the same values [`shade`] would compute
/// per point, so the result is the same to the bit).
pub(crate) struct ShadeLights {
    lights: Vec<(ShadeLight, Vec3)>,
    ambient: Vec3,
    specular: f32,
    shininess: f32,
}

enum ShadeLight {
    /// A point light at this camera-frame position.
    At(Vec3),
    /// A directional light: the unit vector towards it.
    Towards(Vec3),
}

impl ShadeLights {
    pub(crate) fn new(scene: &RenderScene) -> Self {
        let lights = scene
            .lights
            .iter()
            .take(MAX_LIGHTS)
            .map(|light| match *light {
                Light::Point {
                    position,
                    colour,
                    intensity,
                } => (ShadeLight::At(position), Vec3::from(colour) * intensity),
                Light::Directional {
                    direction,
                    colour,
                    intensity,
                } => (
                    ShadeLight::Towards((-direction).normalize_or_zero()),
                    Vec3::from(colour) * intensity,
                ),
            })
            .collect();
        ShadeLights {
            lights,
            ambient: Vec3::from(scene.ambient),
            specular: scene.specular,
            shininess: scene.shininess,
        }
    }

    /// [`shade`] of point `p`.
    pub(crate) fn shade(&self, p: Vec3, n: Vec3, albedo: [f32; 3]) -> [f32; 3] {
        let v = (-p).normalize_or_zero();
        let mut diffuse = self.ambient;
        let mut spec = Vec3::ZERO;
        for (light, c) in &self.lights {
            let l = match *light {
                ShadeLight::At(position) => (position - p).normalize_or_zero(),
                ShadeLight::Towards(l) => l,
            };
            let ndl = n.dot(l);
            if ndl > 0.0 {
                diffuse += *c * ndl;
                let h = (l + v).normalize_or_zero();
                spec += *c * n.dot(h).max(0.0).powf(self.shininess);
            }
        }
        let out = Vec3::from(albedo) * diffuse + spec * self.specular;
        out.to_array()
    }
}

/// The 8-bit sRGB colour and the camera-frame unit normal (turned towards the camera) of the
/// surface point `pc` (camera frame) of triangle `tri` of `prep` with barycentric weights `w`:
/// interpolated normal (through the normal matrix `nm`), texture or vertex albedo, [`shade`].
/// The CPU backends' common last step.
pub(crate) fn surface_colour(
    lights: &ShadeLights,
    prep: &PreparedMesh,
    tri: [u32; 3],
    w: [f32; 3],
    pc: Vec3,
    nm: glam::Mat3,
) -> ([u8; 3], Vec3) {
    let [i0, i1, i2] = tri.map(|i| i as usize);
    let [w0, w1, w2] = w;
    let normal = prep.normals[i0] * w0 + prep.normals[i1] * w1 + prep.normals[i2] * w2;
    let mut n = (nm * normal).normalize_or_zero();
    if n.dot(-pc) < 0.0 {
        n = -n;
    }
    let albedo = if let Some(tex) = &prep.texture {
        let uv = prep.uvs[i0] * w0 + prep.uvs[i1] * w1 + prep.uvs[i2] * w2;
        sample_texture(tex, uv)
    } else {
        let al = |i: usize| Vec3::from(prep.albedo[i]);
        (al(i0) * w0 + al(i1) * w1 + al(i2) * w2).to_array()
    };
    (lights.shade(pc, n, albedo).map(linear_to_srgb), n)
}

/// Bilinear texture lookup in linear light with repeat addressing, `uv` with v up (texel row 0
/// at v = 1), texel centres at half-integers, as a GPU sampler with linear filtering does.
pub(crate) fn sample_texture(tex: &image::RgbImage, uv: Vec2) -> [f32; 3] {
    let (w, h) = (tex.width() as f32, tex.height() as f32);
    let s = uv.x * w - 0.5;
    let t = (1.0 - uv.y) * h - 0.5;
    let (s0, t0) = (s.floor(), t.floor());
    let (fs, ft) = (s - s0, t - t0);
    // Repeat addressing of a whole texel coordinate (integer arithmetic: no fmod).
    let wrap = |x: f32, n: f32| -> u32 { (x as i64).rem_euclid(n as i64) as u32 };
    let texel = |x: f32, y: f32| -> Vec3 {
        let p = tex.get_pixel(wrap(x, w), wrap(y, h)).0;
        Vec3::new(
            srgb_to_linear(p[0]),
            srgb_to_linear(p[1]),
            srgb_to_linear(p[2]),
        )
    };
    let a = texel(s0, t0).lerp(texel(s0 + 1.0, t0), fs);
    let b = texel(s0, t0 + 1.0).lerp(texel(s0 + 1.0, t0 + 1.0), fs);
    a.lerp(b, ft).to_array()
}

/// Octahedral packing of a unit vector into 2×16-bit snorm (the wgpu normals target).
pub(crate) fn oct_decode(packed: u32) -> Vec3 {
    let x = ((packed & 0xffff) as u16 as i16) as f32 / 32767.0;
    let y = ((packed >> 16) as u16 as i16) as f32 / 32767.0;
    let (x, y) = (x.max(-1.0), y.max(-1.0));
    let z = 1.0 - x.abs() - y.abs();
    let (x, y) = if z < 0.0 {
        ((1.0 - y.abs()) * x.signum(), (1.0 - x.abs()) * y.signum())
    } else {
        (x, y)
    };
    Vec3::new(x, y, z).normalize_or_zero()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_tables_equal_the_formulas() {
        for c in 0..=255u8 {
            assert_eq!(srgb_to_linear(c), srgb_to_linear_formula(c));
        }
        let check = |c: f32| {
            assert_eq!(linear_to_srgb(c), linear_to_srgb_formula(c), "c = {c:e}");
        };
        for c in [
            f32::NAN,
            f32::NEG_INFINITY,
            -1.0,
            -0.0,
            0.0,
            f32::MIN_POSITIVE,
            1e-30,
            0.003_130_8,
            0.5,
            1.0 - f32::EPSILON,
            1.0,
            2.0,
            f32::INFINITY,
        ] {
            check(c);
        }
        // Around every threshold, and densely over [0, 1].
        for &t in SRGB_TABLES.thresholds.iter() {
            let b = t.to_bits();
            for d in 0..=256u32 {
                check(f32::from_bits(b.saturating_sub(d)));
                check(f32::from_bits(b + d));
            }
        }
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..1_000_000 {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            check((rng >> 40) as f32 / (1u64 << 24) as f32);
            check(f32::from_bits((rng as u32) % 1.0f32.to_bits()));
        }
    }

    #[test]
    fn srgb_round_trip() {
        for c in 0..=255u8 {
            assert_eq!(linear_to_srgb(srgb_to_linear(c)), c);
        }
    }

    #[test]
    fn oct_decode_axes() {
        // +z packs to (0, 0); −z to (1, 1); +x to (1, 0).
        assert!((oct_decode(0) - Vec3::Z).length() < 1e-6);
        let one = 32767u32;
        assert!((oct_decode(one | (one << 16)) + Vec3::Z).length() < 1e-4);
        assert!((oct_decode(one) - Vec3::X).length() < 1e-4);
    }
}
