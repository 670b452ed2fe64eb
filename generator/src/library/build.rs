//! Geometry building blocks for the built-in objects: boxes, solids of revolution and swept tube
//! arcs, each a closed part with outward normals, counter-clockwise triangles seen from outside
//! and local texture coordinates in [0, 1]², plus the assembly that places parts into one mesh
//! and one texture atlas and puts the origin at the centre of the bounding box.
//!
//! Everything is built in f64 and converted to f32 once, at the end. This module never reads
//! files and never draws random numbers.

use bico_dataset::Mesh;
use glam::{DMat3, DVec2, DVec3, Vec2};

use super::texture::Region;

/// One closed piece of an object. `uvs` are local to the part's atlas region: (s, t) in [0, 1]²,
/// t up.
#[derive(Debug, Clone, Default)]
pub(crate) struct Part {
    pub positions: Vec<DVec3>,
    pub normals: Vec<DVec3>,
    pub uvs: Vec<DVec2>,
    pub indices: Vec<[u32; 3]>,
}

impl Part {
    /// The part rotated by `r`, then translated by `t` (metres).
    pub fn transformed(mut self, r: DMat3, t: DVec3) -> Self {
        for p in &mut self.positions {
            *p = r * *p + t;
        }
        for n in &mut self.normals {
            *n = (r * *n).normalize();
        }
        self
    }

    /// The part translated by `t` (metres).
    pub fn translated(self, t: DVec3) -> Self {
        self.transformed(DMat3::IDENTITY, t)
    }

    /// Appends `other` (same region).
    pub fn append(&mut self, other: Part) {
        let base = self.positions.len() as u32;
        self.positions.extend(other.positions);
        self.normals.extend(other.normals);
        self.uvs.extend(other.uvs);
        self.indices
            .extend(other.indices.iter().map(|t| t.map(|i| i + base)));
    }
}

/// The faces of an axis-aligned box with side lengths `size` (metres), centred on the origin,
/// in the order +X, −X, +Y, −Y, +Z, −Z, each a regular grid of cells at most `cell` metres
/// wide (the same divisions along an axis on every face, so edges match and the vertices are
/// as symmetric as the box). Face point for local (s, t):
/// `(n + a (2s − 1) + b (2t − 1)) ⊙ size / 2` with (n, a, b) as in [`BOX_FACES`].
pub(crate) fn box_faces(size: DVec3, cell: f64) -> Vec<Part> {
    let h = size * 0.5;
    let divisions = |axis: DVec3| ((axis * size).length() / cell).ceil().max(1.0) as u32;
    BOX_FACES
        .iter()
        .map(|&(n, a, b)| {
            let (na, nb) = (divisions(a), divisions(b));
            let mut p = Part::default();
            for j in 0..=nb {
                for i in 0..=na {
                    let st = DVec2::new(i as f64 / na as f64, j as f64 / nb as f64);
                    p.positions.push(box_face_point(h, (n, a, b), st));
                    p.normals.push(n);
                    p.uvs.push(st);
                }
            }
            let at = |i: u32, j: u32| j * (na + 1) + i;
            for j in 0..nb {
                for i in 0..na {
                    let (v00, v10, v11, v01) =
                        (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
                    p.indices.push([v00, v10, v11]);
                    p.indices.push([v00, v11, v01]);
                }
            }
            p
        })
        .collect()
}

/// (normal, s axis, t axis) of each box face; s × t = normal, so the corner order
/// (0,0), (1,0), (1,1), (0,1) is counter-clockwise seen from outside.
pub(crate) const BOX_FACES: [(DVec3, DVec3, DVec3); 6] = [
    (DVec3::X, DVec3::Y, DVec3::Z),
    (DVec3::NEG_X, DVec3::Z, DVec3::Y),
    (DVec3::Y, DVec3::Z, DVec3::X),
    (DVec3::NEG_Y, DVec3::X, DVec3::Z),
    (DVec3::Z, DVec3::X, DVec3::Y),
    (DVec3::NEG_Z, DVec3::Y, DVec3::X),
];

/// The point of a box face (half sizes `h`) at local (s, t).
pub(crate) fn box_face_point(h: DVec3, face: (DVec3, DVec3, DVec3), st: DVec2) -> DVec3 {
    let (n, a, b) = face;
    (n + a * (2.0 * st.x - 1.0) + b * (2.0 * st.y - 1.0)) * h
}

/// A whole box as one part (cells at most `cell` metres): every face uses the full local square.
pub(crate) fn box_part(size: DVec3, cell: f64) -> Part {
    let mut out = Part::default();
    for f in box_faces(size, cell) {
        out.append(f);
    }
    out
}

/// A solid of revolution about +z. `runs` are smooth polylines of (r, z) points (metres), one
/// after the other, traversed from the bottom over the outside to the top so that the solid lies
/// to the left (outward normal (dz, −dr)); consecutive runs share their end point and meet at a
/// crease. Points with r = 0 are poles. `segments` vertices around (the seam is duplicated for
/// the texture). Local uv: s = angle / 2π, t = arc length along the whole profile / its length.
pub(crate) fn revolve(runs: &[Vec<DVec2>], segments: u32) -> Part {
    let total: f64 = runs
        .iter()
        .map(|r| r.windows(2).map(|w| (w[1] - w[0]).length()).sum::<f64>())
        .sum();
    let mut part = Part::default();
    let mut acc = 0.0;
    let ring = segments as usize + 1;
    for run in runs {
        let seg_normal = |k: usize| {
            let d = run[k + 1] - run[k];
            DVec2::new(d.y, -d.x).normalize()
        };
        let n = run.len();
        let mut prev: Option<(usize, bool)> = None;
        for (k, p) in run.iter().enumerate() {
            let mut nrm = if k == 0 {
                seg_normal(0)
            } else if k == n - 1 {
                seg_normal(n - 2)
            } else {
                (seg_normal(k - 1) + seg_normal(k)).normalize()
            };
            let pole = p.x.abs() < 1e-12;
            if pole {
                nrm = DVec2::new(0.0, nrm.y.signum());
            }
            if k > 0 {
                acc += (run[k] - run[k - 1]).length();
            }
            let t = acc / total;
            let start = part.positions.len();
            for j in 0..ring {
                let a = std::f64::consts::TAU * (j % segments as usize) as f64 / segments as f64;
                let (s, c) = a.sin_cos();
                part.positions.push(DVec3::new(p.x * c, p.x * s, p.y));
                part.normals.push(DVec3::new(nrm.x * c, nrm.x * s, nrm.y));
                part.uvs.push(DVec2::new(j as f64 / segments as f64, t));
            }
            if let Some((ps, ppole)) = prev {
                for j in 0..segments as usize {
                    let a = (ps + j) as u32;
                    let b = (ps + j + 1) as u32;
                    let c = (start + j + 1) as u32;
                    let d = (start + j) as u32;
                    if !ppole {
                        part.indices.push([a, b, c]);
                    }
                    if !pole {
                        part.indices.push([a, c, d]);
                    }
                }
            }
            prev = Some((start, pole));
        }
    }
    part
}

/// A closed tube of radius `minor` swept along a circular arc of radius `major` about `centre`
/// in the plane spanned by the unit vectors `e1`, `e2` (orthogonal), from angle `a0` to `a1`
/// (radians, a1 > a0, measured from e1 towards e2), with flat end caps. Local uv: s along the
/// arc, t around the tube.
#[allow(clippy::too_many_arguments)]
pub(crate) fn tube_arc(
    centre: DVec3,
    e1: DVec3,
    e2: DVec3,
    major: f64,
    minor: f64,
    (a0, a1): (f64, f64),
    n_along: u32,
    n_around: u32,
) -> Part {
    let e3 = e1.cross(e2);
    let mut part = Part::default();
    let ring = n_around as usize + 1;
    let frame = |phi: f64| {
        let (s, c) = phi.sin_cos();
        let n1 = e1 * c + e2 * s;
        let tangent = -e1 * s + e2 * c;
        (centre + n1 * major, n1, tangent)
    };
    let around =
        |j: usize| std::f64::consts::TAU * (j % n_around as usize) as f64 / n_around as f64;
    for i in 0..=n_along as usize {
        let phi = a0 + (a1 - a0) * i as f64 / n_along as f64;
        let (p, n1, _) = frame(phi);
        for j in 0..ring {
            let (s, c) = around(j).sin_cos();
            let m = n1 * c + e3 * s;
            part.positions.push(p + m * minor);
            part.normals.push(m);
            part.uvs.push(DVec2::new(
                i as f64 / n_along as f64,
                j as f64 / n_around as f64,
            ));
        }
        if i > 0 {
            let (p0, p1) = ((i - 1) * ring, i * ring);
            for j in 0..n_around as usize {
                let a = (p0 + j) as u32;
                let b = (p1 + j) as u32;
                let c = (p1 + j + 1) as u32;
                let d = (p0 + j + 1) as u32;
                part.indices.push([a, b, c]);
                part.indices.push([a, c, d]);
            }
        }
    }
    for (phi, sign, s_uv) in [(a0, -1.0, 0.0), (a1, 1.0, 1.0)] {
        let (p, n1, tangent) = frame(phi);
        let normal = tangent * sign;
        let c = part.positions.len() as u32;
        part.positions.push(p);
        part.normals.push(normal);
        part.uvs.push(DVec2::new(s_uv, 0.5));
        for j in 0..n_around as usize {
            let (s, co) = around(j).sin_cos();
            part.positions.push(p + (n1 * co + e3 * s) * minor);
            part.normals.push(normal);
            part.uvs.push(DVec2::new(s_uv, 0.5));
        }
        for j in 0..n_around {
            let q0 = c + 1 + j;
            let q1 = c + 1 + (j + 1) % n_around;
            // The ring turns from n1 towards e3, i.e. about n1 × e3 = −tangent.
            if sign < 0.0 {
                part.indices.push([c, q0, q1]);
            } else {
                part.indices.push([c, q1, q0]);
            }
        }
    }
    part
}

/// Parts placed into one mesh, each part's local uvs mapped into its atlas region.
#[derive(Debug, Default)]
pub(crate) struct Assembly {
    positions: Vec<DVec3>,
    normals: Vec<DVec3>,
    uvs: Vec<Vec2>,
    indices: Vec<[u32; 3]>,
}

impl Assembly {
    /// Adds `part`, its uvs mapped into `region` of the atlas.
    pub fn add(&mut self, part: Part, region: Region) {
        let base = self.positions.len() as u32;
        self.positions.extend(part.positions);
        self.normals.extend(part.normals);
        self.uvs.extend(part.uvs.iter().map(|&st| region.uv(st)));
        self.indices
            .extend(part.indices.iter().map(|t| t.map(|i| i + base)));
    }

    /// The mesh, translated so that the centre of its bounding box is the origin, with the
    /// texture attached. Returns the mesh and the translation applied (metres).
    pub fn finish(self, texture: image::RgbImage) -> (Mesh, DVec3) {
        let (lo, hi) = self.positions.iter().fold(
            (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN)),
            |(a, b), p| (a.min(*p), b.max(*p)),
        );
        let shift = -(lo + hi) * 0.5;
        let mesh = Mesh {
            positions: self
                .positions
                .iter()
                .map(|p| (*p + shift).as_vec3())
                .collect(),
            indices: self.indices,
            normals: Some(
                self.normals
                    .iter()
                    .map(|n| n.normalize().as_vec3().normalize())
                    .collect(),
            ),
            colors: None,
            uvs: Some(self.uvs),
            texture: Some(texture),
        };
        (mesh, shift)
    }
}
