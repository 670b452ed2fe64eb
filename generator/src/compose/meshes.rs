//! The composer's own meshes: support planes (plain or with a procedural texture), bin walls,
//! distractor primitives and occluder primitives, all in metres, built once per run.
//!
//! Every mesh is a pure function of the configuration (variant colours and textures come from a
//! fixed seed and the variant index); this module never samples per-frame randomness.

use super::config::{BackgroundSpec, SupportStyle};
use crate::shapes;
use bico_dataset::Mesh;
use glam::{Vec2, Vec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Seed of the per-run support-plane variants (fixed: meshes do not depend on frame seeds).
const VARIANT_SEED: u64 = 0x05ee_d0f7_ab1e;

/// Thickness of bin walls, metres.
pub const WALL_THICKNESS_M: f64 = 0.01;

fn lerp_colour(rng: &mut ChaCha8Rng, range: [[u8; 3]; 2]) -> [u8; 3] {
    let mut c = [0u8; 3];
    for i in 0..3 {
        let (lo, hi) = (range[0][i] as f64, range[1][i] as f64);
        c[i] = (lo + rng.random::<f64>() * (hi - lo)).round() as u8;
    }
    c
}

/// A square plane of side `side_m` at z = 0, normal +z, uvs tiled every `tile_m`.
fn plane(side_m: f32, tile_m: f32) -> Mesh {
    let h = side_m * 0.5;
    let reps = side_m / tile_m;
    let positions = vec![
        Vec3::new(-h, -h, 0.0),
        Vec3::new(h, -h, 0.0),
        Vec3::new(h, h, 0.0),
        Vec3::new(-h, h, 0.0),
    ];
    let uvs = vec![
        Vec2::new(0.0, 0.0),
        Vec2::new(reps, 0.0),
        Vec2::new(reps, reps),
        Vec2::new(0.0, reps),
    ];
    Mesh {
        positions,
        indices: vec![[0, 1, 2], [0, 2, 3]],
        normals: Some(vec![Vec3::Z; 4]),
        uvs: Some(uvs),
        ..Mesh::default()
    }
}

/// Smooth value noise on a `cells`-periodic lattice, in [0, 1].
fn value_noise(lattice: &[f64], cells: usize, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let at = |i: i64, j: i64| {
        let c = cells as i64;
        lattice[(i.rem_euclid(c) * c + j.rem_euclid(c)) as usize]
    };
    let (i, j) = (x0 as i64, y0 as i64);
    let a = at(i, j) + (at(i + 1, j) - at(i, j)) * s(fx);
    let b = at(i, j + 1) + (at(i + 1, j + 1) - at(i, j + 1)) * s(fx);
    a + (b - a) * s(fy)
}

/// A tileable procedural texture: 2×2 checker cells of two colours, modulated by value noise.
fn texture(rng: &mut ChaCha8Rng, a: [u8; 3], b: [u8; 3], px: u32) -> image::RgbImage {
    let cells = 8usize;
    let lattice: Vec<f64> = (0..cells * cells).map(|_| rng.random::<f64>()).collect();
    let mut img = image::RgbImage::new(px, px);
    for y in 0..px {
        for x in 0..px {
            let (u, v) = (x as f64 / px as f64, y as f64 / px as f64);
            let checker = ((u * 2.0).floor() as i64 + (v * 2.0).floor() as i64) % 2 == 0;
            let n = value_noise(&lattice, cells, u * cells as f64, v * cells as f64);
            let base = if checker { a } else { b };
            let f = 0.75 + 0.5 * n;
            let c = base.map(|c| (c as f64 * f).clamp(0.0, 255.0) as u8);
            img.put_pixel(x, y, image::Rgb(c));
        }
    }
    img
}

/// The support-plane variants (`spec.variants` meshes of side `side_m`).
pub fn support_planes(spec: &BackgroundSpec, side_m: f64) -> Vec<Mesh> {
    let mut rng = ChaCha8Rng::seed_from_u64(VARIANT_SEED);
    (0..spec.variants)
        .map(|_| {
            let mut m = plane(side_m as f32, spec.tile_m as f32);
            let a = lerp_colour(&mut rng, spec.support_colour);
            match spec.style {
                SupportStyle::Plain => {
                    m.uvs = None;
                    m.colors = Some(vec![a; 4]);
                }
                SupportStyle::Texture => {
                    let b = lerp_colour(&mut rng, spec.support_colour);
                    m.texture = Some(texture(&mut rng, a, b, 64));
                }
            }
            m
        })
        .collect()
}

/// Appends `b` to `a` (one mesh, indices shifted; attributes kept only when both have them).
fn append(a: &mut Mesh, b: &Mesh) {
    let base = a.positions.len() as u32;
    a.positions.extend_from_slice(&b.positions);
    a.indices
        .extend(b.indices.iter().map(|t| t.map(|i| i + base)));
    match (&mut a.normals, &b.normals) {
        (Some(x), Some(y)) => x.extend_from_slice(y),
        _ => a.normals = None,
    }
    match (&mut a.colors, &b.colors) {
        (Some(x), Some(y)) => x.extend_from_slice(y),
        _ => a.colors = None,
    }
    a.uvs = None;
}

/// The four walls of a bin, `(half-extents, centre)` in the world frame, metres.
pub fn wall_boxes(inner_m: [f64; 2], height_m: f64) -> Vec<(glam::DVec3, glam::DVec3)> {
    let t = WALL_THICKNESS_M;
    let (hx, hy, hz) = (inner_m[0] / 2.0, inner_m[1] / 2.0, height_m / 2.0);
    vec![
        (
            glam::DVec3::new(t / 2.0, hy + t, hz),
            glam::DVec3::new(hx + t / 2.0, 0.0, hz),
        ),
        (
            glam::DVec3::new(t / 2.0, hy + t, hz),
            glam::DVec3::new(-hx - t / 2.0, 0.0, hz),
        ),
        (
            glam::DVec3::new(hx, t / 2.0, hz),
            glam::DVec3::new(0.0, hy + t / 2.0, hz),
        ),
        (
            glam::DVec3::new(hx, t / 2.0, hz),
            glam::DVec3::new(0.0, -hy - t / 2.0, hz),
        ),
    ]
}

/// The bin walls as one mesh in the world frame (its pose is the world-to-camera transform).
pub fn bin_walls(inner_m: [f64; 2], height_m: f64, colour: [u8; 3]) -> Mesh {
    let mut out = Mesh {
        normals: Some(Vec::new()),
        colors: Some(Vec::new()),
        ..Mesh::default()
    };
    for (half, centre) in wall_boxes(inner_m, height_m) {
        let mut b = shapes::coloured(shapes::cuboid((half * 2.0).as_vec3()), colour);
        for p in &mut b.positions {
            *p += centre.as_vec3();
        }
        append(&mut out, &b);
    }
    out
}

/// The distractor primitives (coloured boxes, cylinders and a sphere of everyday sizes).
pub fn distractors() -> Vec<Mesh> {
    vec![
        shapes::coloured(shapes::cuboid(Vec3::new(0.06, 0.04, 0.10)), [200, 60, 50]),
        shapes::coloured(shapes::cuboid(Vec3::new(0.09, 0.09, 0.03)), [50, 120, 200]),
        shapes::coloured(shapes::cylinder(0.03, 0.10, 16), [230, 200, 60]),
        shapes::coloured(shapes::cylinder(0.05, 0.04, 16), [70, 170, 80]),
        shapes::coloured(shapes::icosphere(0.035, 2), [180, 90, 200]),
        shapes::coloured(shapes::cuboid(Vec3::new(0.12, 0.05, 0.05)), [240, 240, 235]),
    ]
}

/// Side (or diameter) of the smallest occluder, metres; each next one doubles it.
pub const OCCLUDER_BASE_M: f64 = 0.02;
/// Occluder sizes per shape.
pub const OCCLUDER_SIZES: usize = 6;

/// Occluder primitives: thin square plates and discs facing the model's −z (the composer turns
/// their face towards the camera), sides `OCCLUDER_BASE_M · 2^k`, thickness a tenth of that.
/// Returned as `(mesh, side_m, thickness_m)`, plates first.
pub fn occluders() -> Vec<(Mesh, f64, f64)> {
    let mut out = Vec::new();
    let palette = [[120, 110, 100], [90, 100, 130]];
    for (shape, colour) in palette.iter().enumerate() {
        for k in 0..OCCLUDER_SIZES {
            let side = OCCLUDER_BASE_M * (1 << k) as f64;
            let th = side / 10.0;
            let m = if shape == 0 {
                shapes::cuboid(Vec3::new(side as f32, side as f32, th as f32))
            } else {
                shapes::cylinder(side as f32 / 2.0, th as f32, 24)
            };
            out.push((shapes::coloured(m, *colour), side, th));
        }
    }
    out
}
