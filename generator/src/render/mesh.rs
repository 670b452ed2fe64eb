//! Mesh preparation shared by the backends: the per-mesh data each derives once in
//! `set_meshes` ([`PreparedMesh`]), welding vertices by position, and the test that tells a
//! closed, consistently oriented surface (whose inward faces may be culled) from any other.

use super::{srgb_to_linear, RenderError};
use bico_dataset::{Mesh, Pose32};
use glam::{DVec3, Vec2, Vec3};

/// Per-mesh data every backend derives once in `set_meshes`.
#[derive(Debug, Clone)]
pub(crate) struct PreparedMesh {
    pub positions: Vec<Vec3>,
    pub indices: Vec<[u32; 3]>,
    /// Unit vertex normals (given, or area-weighted from the faces).
    pub normals: Vec<Vec3>,
    /// Linear RGB albedo per vertex (vertex colours, or grey).
    pub albedo: Vec<[f32; 3]>,
    /// Texture coordinates (u right, v up), zero when the mesh has none.
    pub uvs: Vec<Vec2>,
    /// The texture, when the mesh has one and uvs.
    pub texture: Option<image::RgbImage>,
    /// Bounding sphere in the model frame.
    pub centre: Vec3,
    pub radius: f32,
    /// Axis-aligned bounds in the model frame.
    pub min: Vec3,
    pub max: Vec3,
}

impl PreparedMesh {
    /// The 8 corners of the model-frame bounding box, in the camera frame under `pose`.
    pub(crate) fn box_corners(&self, pose: &Pose32) -> [DVec3; 8] {
        std::array::from_fn(|i| {
            let c = Vec3::new(
                if i & 1 == 0 { self.min.x } else { self.max.x },
                if i & 2 == 0 { self.min.y } else { self.max.y },
                if i & 4 == 0 { self.min.z } else { self.max.z },
            );
            pose.apply(c).as_dvec3()
        })
    }
}

/// The albedo of a mesh with neither vertex colours nor a texture (linear).
pub(crate) const DEFAULT_ALBEDO: f32 = 0.5;

/// The [`PreparedMesh`] of mesh `index` of a `set_meshes` call, once [`check_mesh`] accepts it.
pub(crate) fn prepare_mesh(index: usize, m: &Mesh) -> Result<PreparedMesh, RenderError> {
    check_mesh(index, m)?;
    let n = m.positions.len();
    let normals = match &m.normals {
        Some(ns) if ns.iter().all(|v| v.is_finite()) => ns
            .iter()
            .map(|v| v.try_normalize().unwrap_or(Vec3::Z))
            .collect(),
        _ => face_weighted_normals(&m.positions, &m.indices),
    };
    let albedo = match &m.colors {
        Some(c) => c
            .iter()
            .map(|c| {
                [
                    srgb_to_linear(c[0]),
                    srgb_to_linear(c[1]),
                    srgb_to_linear(c[2]),
                ]
            })
            .collect(),
        None => vec![[DEFAULT_ALBEDO; 3]; n],
    };
    let texture = match (&m.texture, &m.uvs) {
        (Some(t), Some(_)) if t.width() > 0 && t.height() > 0 => Some(t.clone()),
        _ => None,
    };
    let uvs = m.uvs.clone().unwrap_or_else(|| vec![Vec2::ZERO; n]);
    let (min, max, centre, radius) = bounds_of_used(m);
    Ok(PreparedMesh {
        positions: m.positions.clone(),
        indices: m.indices.clone(),
        normals,
        albedo,
        uvs,
        texture,
        centre,
        radius,
        min,
        max,
    })
}

/// Refuses a mesh no backend can render: no triangles, a non-finite position, an index past
/// the positions, or a vertex attribute whose length is not the number of positions.
fn check_mesh(index: usize, m: &Mesh) -> Result<(), RenderError> {
    let bad = |reason: String| RenderError::BadMesh { index, reason };
    let n = m.positions.len();
    if m.indices.is_empty() {
        return Err(bad("no triangles".into()));
    }
    if let Some(p) = m.positions.iter().position(|p| !p.is_finite()) {
        return Err(bad(format!("position {p} is not finite")));
    }
    if let Some(t) = m
        .indices
        .iter()
        .position(|t| t.iter().any(|&i| i as usize >= n))
    {
        return Err(bad(format!(
            "triangle {t} has an index past the {n} positions"
        )));
    }
    for (name, len) in [
        ("normals", m.normals.as_ref().map(|v| v.len())),
        ("colors", m.colors.as_ref().map(|v| v.len())),
        ("uvs", m.uvs.as_ref().map(|v| v.len())),
    ] {
        if let Some(len) = len {
            if len != n {
                return Err(bad(format!("{name} has {len} entries for {n} positions")));
            }
        }
    }
    Ok(())
}

/// The axis-aligned bounds `(min, max)` of the vertices the triangles use, and the bounding
/// sphere `(centre, radius)` about the box centre.
fn bounds_of_used(m: &Mesh) -> (Vec3, Vec3, Vec3, f32) {
    let used: Vec<Vec3> = m
        .indices
        .iter()
        .flatten()
        .map(|&i| m.positions[i as usize])
        .collect();
    let (min, max) = used.iter().fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(a, b), p| (a.min(*p), b.max(*p)),
    );
    let centre = (min + max) * 0.5;
    let radius = used
        .iter()
        .map(|p| p.distance(centre))
        .fold(0.0f32, f32::max);
    (min, max, centre, radius)
}

/// Welds vertices with bit-identical positions: for each vertex its welded index (welded
/// vertices numbered in order of first occurrence), and for each welded vertex the first
/// original vertex at its position.
pub(crate) fn weld_by_position(positions: &[Vec3]) -> (Vec<u32>, Vec<usize>) {
    let mut weld: std::collections::HashMap<[u32; 3], u32> =
        std::collections::HashMap::with_capacity(positions.len());
    let mut first = Vec::new();
    let ids = positions
        .iter()
        .enumerate()
        .map(|(vi, p)| {
            let next = first.len() as u32;
            let id = *weld.entry(p.to_array().map(f32::to_bits)).or_insert(next);
            if id == next {
                first.push(vi);
            }
            id
        })
        .collect();
    (ids, first)
}

/// Which side of a closed mesh's triangles faces out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Outward {
    /// Counter-clockwise (right-handed) triangles face out: positive enclosed volume.
    CounterClockwise,
    /// Clockwise triangles face out: negative enclosed volume.
    Clockwise,
}

/// The outward side of `indices` when the surface is a closed, consistently oriented manifold,
/// else `None`. Vertices are welded by exact position first (seams that duplicate a vertex for
/// its uv or normal do not open the surface); triangles with a repeated welded vertex have no
/// area and are left out. Closed, consistent and manifold means every directed edge occurs
/// exactly once and its reverse exactly once. Then, for a surface that does not pass through
/// itself, the first surface a ray from outside the enclosed volume meets faces out, so culling
/// the inward-facing triangles changes no pixel. A zero enclosed volume gives `None`.
pub(crate) fn closed_outward(positions: &[Vec3], indices: &[[u32; 3]]) -> Option<Outward> {
    use std::collections::HashMap;
    let (ids, _) = weld_by_position(positions);
    let mut edges: HashMap<(u32, u32), u32> = HashMap::with_capacity(3 * indices.len());
    let mut volume = 0.0f64;
    for t in indices {
        let w = t.map(|i| ids[i as usize]);
        if w[0] == w[1] || w[1] == w[2] || w[0] == w[2] {
            continue;
        }
        for k in 0..3 {
            *edges.entry((w[k], w[(k + 1) % 3])).or_insert(0) += 1;
        }
        let [a, b, c] = t.map(|i| positions[i as usize].as_dvec3());
        volume += a.dot(b.cross(c));
    }
    if edges.is_empty() {
        return None;
    }
    let closed = edges
        .iter()
        .all(|(&(u, v), &n)| n == 1 && edges.get(&(v, u)) == Some(&1));
    if !closed || volume == 0.0 || !volume.is_finite() {
        return None;
    }
    Some(if volume > 0.0 {
        Outward::CounterClockwise
    } else {
        Outward::Clockwise
    })
}

fn face_weighted_normals(pos: &[Vec3], idx: &[[u32; 3]]) -> Vec<Vec3> {
    let mut acc = vec![Vec3::ZERO; pos.len()];
    for t in idx {
        let [a, b, c] = t.map(|i| pos[i as usize]);
        let n = (b - a).cross(c - a); // length = twice the area: area weighting
        for &i in t {
            acc[i as usize] += n;
        }
    }
    acc.into_iter()
        .map(|v| v.try_normalize().unwrap_or(Vec3::Z))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_outward_tells_closed_from_open_and_inside_out() {
        for m in [
            crate::shapes::cuboid(Vec3::new(0.1, 0.2, 0.3)),
            crate::shapes::icosphere(0.05, 2),
            crate::shapes::cylinder(0.03, 0.1, 16),
        ] {
            // Every built-in shape is closed and outward (the cuboid's faces have their own
            // vertices: welding by position closes it).
            assert_eq!(
                closed_outward(&m.positions, &m.indices),
                Some(Outward::CounterClockwise)
            );
            let flipped: Vec<[u32; 3]> = m.indices.iter().map(|t| [t[0], t[2], t[1]]).collect();
            assert_eq!(
                closed_outward(&m.positions, &flipped),
                Some(Outward::Clockwise)
            );
            // One triangle missing opens it; one flipped makes it inconsistent; a repeated
            // triangle makes an edge non-manifold.
            assert_eq!(closed_outward(&m.positions, &m.indices[1..]), None);
            let mut bad = m.indices.clone();
            bad[0] = [bad[0][0], bad[0][2], bad[0][1]];
            assert_eq!(closed_outward(&m.positions, &bad), None);
            let mut twice = m.indices.clone();
            twice.push(m.indices[0]);
            assert_eq!(closed_outward(&m.positions, &twice), None);
            // Degenerate triangles (a repeated vertex) cover nothing and are ignored.
            let mut degen = m.indices.clone();
            degen.push([0, 0, 1]);
            assert!(closed_outward(&m.positions, &degen).is_some());
        }
        // A two-sided sheet has every edge both ways but encloses nothing.
        let p = [Vec3::ZERO, Vec3::X, Vec3::Y];
        assert_eq!(closed_outward(&p, &[[0, 1, 2], [0, 2, 1]]), None);
    }
}
