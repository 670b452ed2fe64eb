//! Assembly of the payload into a mesh in file units: attributes, per-face uv splitting, fan
//! triangulation.

use std::collections::HashMap;
use std::path::Path;

use glam::{Vec2, Vec3};

use super::header::{VertexLayout, N_SLOTS};
use super::{elem_loc, Mesh, MeshError, RawPly};

fn colour_u8(x: f64, float: bool) -> u8 {
    let x = if float { x * 255.0 } else { x };
    if x.is_nan() {
        0
    } else {
        x.round().clamp(0.0, 255.0) as u8
    }
}

/// Builds the mesh in file units (no scaling, no validation yet).
pub(super) fn assemble(raw: RawPly, layout: VertexLayout, path: &Path) -> Result<Mesh, MeshError> {
    let nv = raw.vertices.len();
    let mut mesh = vertex_attributes(&raw.vertices, layout, raw.has_face_tc, path)?;
    drop(raw.vertices);

    // uv assigned from a face texcoord, per vertex; and (vertex, uv bits) -> split copy.
    let mut uv_assigned = vec![false; if raw.has_face_tc { nv } else { 0 }];
    let mut splits: HashMap<(u32, u32, u32), u32> = HashMap::new();

    let mut indices = Vec::with_capacity(raw.corners.len().saturating_sub(2 * raw.face_len.len()));
    let mut start = 0usize;
    let mut tc_start = 0usize;
    let mut poly: Vec<u32> = Vec::with_capacity(8);
    for (f, &k) in raw.face_len.iter().enumerate() {
        let k = k as usize;
        let corners = &raw.corners[start..start + k];
        start += k;
        if k < 3 {
            return Err(MeshError::unsupported(
                path,
                format!("face {f} has {k} vertices; at least 3 are needed"),
            ));
        }
        for &i in corners {
            if i as usize >= nv {
                return Err(MeshError::IndexOutOfRange {
                    path: path.to_path_buf(),
                    face: f,
                    index: i as i64,
                    vertex_count: nv,
                });
            }
        }
        poly.clear();
        poly.extend_from_slice(corners);
        if raw.has_face_tc {
            let m = raw.face_tc_len[f] as usize;
            let tc = &raw.face_tc[tc_start..tc_start + m];
            tc_start += m;
            if m != 0 && m != 2 * k {
                return Err(MeshError::parse(
                    path,
                    elem_loc("face", f, "texcoord"),
                    format!(
                        "{m} texture coordinates for a face of {k} vertices (expected {})",
                        2 * k
                    ),
                ));
            }
            if m == 2 * k {
                apply_face_uvs(&mut mesh, &mut poly, tc, &mut uv_assigned, &mut splits);
            }
        }
        for j in 1..k - 1 {
            indices.push([poly[0], poly[j], poly[j + 1]]);
        }
    }
    mesh.indices = indices;
    Ok(mesh)
}

/// The per-vertex attributes, as a mesh without faces: positions (non-finite is an error), and
/// normals, colours and uvs where `layout` has them (uvs also, zero, for per-face `texcoord`).
fn vertex_attributes(
    vertices: &[[f64; N_SLOTS]],
    layout: VertexLayout,
    has_face_tc: bool,
    path: &Path,
) -> Result<Mesh, MeshError> {
    let mut positions = Vec::with_capacity(vertices.len());
    for (i, v) in vertices.iter().enumerate() {
        let p = Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32);
        if !p.is_finite() {
            return Err(MeshError::NonFinite {
                path: path.to_path_buf(),
                vertex: i,
            });
        }
        positions.push(p);
    }
    let normals = layout.normals.then(|| {
        vertices
            .iter()
            .map(|v| Vec3::new(v[3] as f32, v[4] as f32, v[5] as f32))
            .collect::<Vec<_>>()
    });
    let colors = layout.colors.then(|| {
        vertices
            .iter()
            .map(|v| {
                [
                    colour_u8(v[6], layout.float_colors),
                    colour_u8(v[7], layout.float_colors),
                    colour_u8(v[8], layout.float_colors),
                ]
            })
            .collect::<Vec<_>>()
    });
    let uvs = (layout.uvs || has_face_tc).then(|| {
        vertices
            .iter()
            .map(|v| {
                if layout.uvs {
                    Vec2::new(v[9] as f32, v[10] as f32)
                } else {
                    Vec2::ZERO
                }
            })
            .collect::<Vec<_>>()
    });
    Ok(Mesh {
        positions,
        indices: Vec::new(),
        normals,
        colors,
        uvs,
        texture: None,
    })
}

/// Gives the corners `poly` of one face their uvs from its `texcoord` list `tc` (u, v per
/// corner): a vertex takes the first uv it is used with; a further distinct uv goes to a copy
/// of the vertex (one copy per (vertex, uv), kept in `splits`), and the corner is redirected.
fn apply_face_uvs(
    mesh: &mut Mesh,
    poly: &mut [u32],
    tc: &[f32],
    uv_assigned: &mut [bool],
    splits: &mut HashMap<(u32, u32, u32), u32>,
) {
    let Mesh {
        positions,
        normals,
        colors,
        uvs,
        ..
    } = mesh;
    let uvs = uvs.as_mut().expect("uvs exist when faces have texcoords");
    for (c, slot) in poly.iter_mut().enumerate() {
        let uv = Vec2::new(tc[2 * c], tc[2 * c + 1]);
        let vi = *slot as usize;
        if !uv_assigned[vi] {
            uv_assigned[vi] = true;
            uvs[vi] = uv;
        } else if uvs[vi].to_array().map(f32::to_bits) != uv.to_array().map(f32::to_bits) {
            let key = (*slot, uv.x.to_bits(), uv.y.to_bits());
            let new = *splits.entry(key).or_insert_with(|| {
                let n = positions.len() as u32;
                positions.push(positions[vi]);
                if let Some(ns) = normals.as_mut() {
                    ns.push(ns[vi]);
                }
                if let Some(cs) = colors.as_mut() {
                    cs.push(cs[vi]);
                }
                uvs.push(uv);
                n
            });
            *slot = new;
        }
    }
}
