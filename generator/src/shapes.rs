//! Built-in meshes (box, icosphere, cylinder) centred on the model origin, in metres, with
//! outward normals and counter-clockwise triangles seen from outside. Used by tests, benches and
//! recipes that name a primitive instead of a mesh file.
//!
//! This module never reads files and never randomises anything.

use bico_dataset::Mesh;
use glam::{Vec2, Vec3};

/// An axis-aligned box with side lengths `size` (metres): 24 vertices (flat faces), 12 triangles,
/// uvs per face.
pub fn cuboid(size: Vec3) -> Mesh {
    let h = size * 0.5;
    let mut m = Mesh::default();
    let mut pos = Vec::new();
    let mut nor = Vec::new();
    let mut uvs = Vec::new();
    let mut idx = Vec::new();
    // (normal, u axis, v axis): u × v = normal, so (0,0),(1,0),(1,1),(0,1) is counter-clockwise.
    let faces = [
        (Vec3::X, Vec3::Y, Vec3::Z),
        (Vec3::NEG_X, Vec3::Z, Vec3::Y),
        (Vec3::Y, Vec3::Z, Vec3::X),
        (Vec3::NEG_Y, Vec3::X, Vec3::Z),
        (Vec3::Z, Vec3::X, Vec3::Y),
        (Vec3::NEG_Z, Vec3::Y, Vec3::X),
    ];
    for (n, a, b) in faces {
        let base = pos.len() as u32;
        for (s, t) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            pos.push((n + a * s + b * t) * h);
            nor.push(n);
            uvs.push(Vec2::new((s + 1.0) * 0.5, (t + 1.0) * 0.5));
        }
        idx.push([base, base + 1, base + 2]);
        idx.push([base, base + 2, base + 3]);
    }
    m.positions = pos;
    m.normals = Some(nor);
    m.uvs = Some(uvs);
    m.indices = idx;
    m
}

/// An icosphere of `radius` metres, `subdivisions` times subdivided (20·4^s triangles), smooth
/// normals.
pub fn icosphere(radius: f32, subdivisions: u32) -> Mesh {
    let t = (1.0 + 5.0f32.sqrt()) / 2.0;
    let mut pos: Vec<Vec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
    .collect();
    let mut idx: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut mid = std::collections::HashMap::new();
        let mut next = Vec::with_capacity(idx.len() * 4);
        let mut midpoint = |a: u32, b: u32, pos: &mut Vec<Vec3>| -> u32 {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                pos.push(((pos[a as usize] + pos[b as usize]) * 0.5).normalize());
                pos.len() as u32 - 1
            })
        };
        for [a, b, c] in idx {
            let ab = midpoint(a, b, &mut pos);
            let bc = midpoint(b, c, &mut pos);
            let ca = midpoint(c, a, &mut pos);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        idx = next;
    }
    // The table above is clockwise seen from outside for this handedness: flip if needed.
    let [a, b, c] = idx[0].map(|i| pos[i as usize]);
    if (b - a).cross(c - a).dot(a + b + c) < 0.0 {
        for t in &mut idx {
            t.swap(1, 2);
        }
    }
    Mesh {
        normals: Some(pos.clone()),
        positions: pos.into_iter().map(|p| p * radius).collect(),
        indices: idx,
        ..Mesh::default()
    }
}

/// A closed cylinder along the model z axis, `radius` and `height` in metres, `segments` around
/// (at least 3): smooth side normals, flat caps.
pub fn cylinder(radius: f32, height: f32, segments: u32) -> Mesh {
    let s = segments.max(3);
    let hz = height * 0.5;
    let mut pos = Vec::new();
    let mut nor = Vec::new();
    let mut idx = Vec::new();
    for i in 0..s {
        let a = i as f32 / s as f32 * std::f32::consts::TAU;
        let d = Vec3::new(a.cos(), a.sin(), 0.0);
        pos.push(d * radius - Vec3::Z * hz);
        pos.push(d * radius + Vec3::Z * hz);
        nor.push(d);
        nor.push(d);
    }
    for i in 0..s {
        let j = (i + 1) % s;
        let (b0, t0, b1, t1) = (2 * i, 2 * i + 1, 2 * j, 2 * j + 1);
        idx.push([b0, b1, t1]);
        idx.push([b0, t1, t0]);
    }
    for (z, n) in [(hz, Vec3::Z), (-hz, Vec3::NEG_Z)] {
        let c = pos.len() as u32;
        pos.push(Vec3::new(0.0, 0.0, z));
        nor.push(n);
        let ring = pos.len() as u32;
        for i in 0..s {
            let a = i as f32 / s as f32 * std::f32::consts::TAU;
            pos.push(Vec3::new(a.cos() * radius, a.sin() * radius, z));
            nor.push(n);
        }
        for i in 0..s {
            let (p, q) = (ring + i, ring + (i + 1) % s);
            if n.z > 0.0 {
                idx.push([c, p, q]);
            } else {
                idx.push([c, q, p]);
            }
        }
    }
    Mesh {
        positions: pos,
        indices: idx,
        normals: Some(nor),
        ..Mesh::default()
    }
}

/// The same mesh with every vertex coloured `rgb` (8-bit sRGB).
pub fn coloured(mut m: Mesh, rgb: [u8; 3]) -> Mesh {
    m.colors = Some(vec![rgb; m.positions.len()]);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outward(m: &Mesh) -> bool {
        m.indices.iter().all(|t| {
            let [a, b, c] = t.map(|i| m.positions[i as usize]);
            (b - a).cross(c - a).dot(a + b + c) > 0.0
        })
    }

    #[test]
    fn shapes_are_closed_outward_and_sized() {
        let c = cuboid(Vec3::new(0.1, 0.2, 0.3));
        assert_eq!((c.positions.len(), c.indices.len()), (24, 12));
        assert!(outward(&c));
        let ext = c.positions.iter().fold(Vec3::ZERO, |a, p| a.max(p.abs()));
        assert!((ext - Vec3::new(0.05, 0.1, 0.15)).length() < 1e-6);
        let s = icosphere(0.05, 2);
        assert_eq!(s.indices.len(), 320);
        assert!(outward(&s));
        assert!(s.positions.iter().all(|p| (p.length() - 0.05).abs() < 1e-6));
        let y = cylinder(0.03, 0.1, 16);
        assert_eq!(y.indices.len(), 16 * 4);
        assert!(outward(&y));
    }
}
