//! The header: which vertex and face properties we read, and the checks that the declarations
//! make a triangle mesh. ply-rs-bw parses the header text itself.

use std::path::Path;

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{ElementDef, Header, PropertyAccess, PropertyType, ScalarType};

use super::MeshError;

/// Per-vertex slots we read. Everything else (alpha, quality, ...) is skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Slot {
    X = 0,
    Y,
    Z,
    Nx,
    Ny,
    Nz,
    R,
    G,
    B,
    U,
    V,
}
pub(super) const N_SLOTS: usize = 11;

/// The slot a vertex property feeds, by name; `None` for properties we skip.
pub(super) fn vertex_slot(name: &str) -> Option<Slot> {
    Some(match name {
        "x" => Slot::X,
        "y" => Slot::Y,
        "z" => Slot::Z,
        "nx" => Slot::Nx,
        "ny" => Slot::Ny,
        "nz" => Slot::Nz,
        "red" | "diffuse_red" => Slot::R,
        "green" | "diffuse_green" => Slot::G,
        "blue" | "diffuse_blue" => Slot::B,
        "texture_u" | "s" | "u" | "texture_s" => Slot::U,
        "texture_v" | "t" | "v" | "texture_t" => Slot::V,
        _ => return None,
    })
}

/// Which groups of vertex attributes the header declares.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct VertexLayout {
    pub(super) normals: bool,
    pub(super) colors: bool,
    pub(super) uvs: bool,
    /// Colour properties are floats (0..1) rather than integers.
    pub(super) float_colors: bool,
}

fn header_err(path: &Path, e: impl std::fmt::Display) -> MeshError {
    MeshError::parse(path, "header", e.to_string())
}

/// Parses the header with ply-rs-bw, leaving `reader` at the start of the payload.
pub(super) fn read_header(reader: &mut Reader<&[u8]>, path: &Path) -> Result<Header, MeshError> {
    Parser::<SkipRec>::new()
        .read_header(reader)
        .map_err(|e| header_err(path, e))
}

/// The file named by a `comment TextureFile name` (keyword case-insensitive), if any.
pub(super) fn texture_file(header: &Header) -> Option<String> {
    header.comments.iter().find_map(|c| {
        let c = c.trim();
        let mut it = c.splitn(2, char::is_whitespace);
        match (it.next(), it.next()) {
            (Some(k), Some(v)) if k.eq_ignore_ascii_case("TextureFile") => {
                Some(v.trim().to_string())
            }
            _ => None,
        }
    })
}

/// Checks the vertex/face declarations and returns which attributes exist.
pub(super) fn check_header(header: &Header, path: &Path) -> Result<VertexLayout, MeshError> {
    let vertex = header
        .elements
        .get("vertex")
        .ok_or_else(|| MeshError::unsupported(path, "no 'vertex' element"))?;
    let mut present = [false; N_SLOTS];
    let mut float_colors = false;
    for p in vertex.properties.values() {
        if let Some(slot) = vertex_slot(&p.name) {
            match &p.data_type {
                PropertyType::Scalar(t) => {
                    present[slot as usize] = true;
                    if matches!(slot, Slot::R | Slot::G | Slot::B) && is_float(t) {
                        float_colors = true;
                    }
                }
                PropertyType::List(..) => {
                    return Err(MeshError::unsupported(
                        path,
                        format!("vertex property '{}' is a list", p.name),
                    ))
                }
            }
        }
    }
    if !(present[Slot::X as usize] && present[Slot::Y as usize] && present[Slot::Z as usize]) {
        return Err(MeshError::unsupported(
            path,
            "vertex element lacks one of the properties x, y, z",
        ));
    }
    let all = |s: &[Slot]| s.iter().all(|&s| present[s as usize]);
    let face = header
        .elements
        .get("face")
        .ok_or_else(|| MeshError::unsupported(path, "no 'face' element"))?;
    let idx = face_index_property(face).ok_or_else(|| {
        MeshError::unsupported(
            path,
            "face element has no 'vertex_indices' or 'vertex_index' list",
        )
    })?;
    match &face.properties[idx].data_type {
        PropertyType::List(c, i) if !is_float(c) && !is_float(i) => {}
        other => {
            return Err(MeshError::unsupported(
                path,
                format!(
                    "face property '{}' must be an integer list, is {other:?}",
                    face.properties[idx].name
                ),
            ))
        }
    }
    if let Some(tc) = face.properties.get("texcoord") {
        if !matches!(&tc.data_type, PropertyType::List(c, _) if !is_float(c)) {
            return Err(MeshError::unsupported(
                path,
                "face property 'texcoord' must be a list",
            ));
        }
    }
    Ok(VertexLayout {
        normals: all(&[Slot::Nx, Slot::Ny, Slot::Nz]),
        colors: all(&[Slot::R, Slot::G, Slot::B]),
        uvs: all(&[Slot::U, Slot::V]),
        float_colors,
    })
}

/// The index of the face's corner-index list property (`vertex_indices`, else
/// `vertex_index`).
pub(super) fn face_index_property(face: &ElementDef) -> Option<usize> {
    face.properties
        .get_index_of("vertex_indices")
        .or_else(|| face.properties.get_index_of("vertex_index"))
}

fn is_float(t: &ScalarType) -> bool {
    matches!(t, ScalarType::Float | ScalarType::Double)
}

/// Skips everything (header-only parse, and elements we do not read).
pub(super) struct SkipRec;

impl PropertyAccess for SkipRec {
    fn new() -> Self {
        SkipRec
    }
}
