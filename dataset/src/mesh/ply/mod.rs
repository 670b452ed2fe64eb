//! PLY reading and writing. The header is always parsed by ply-rs-bw. Binary payloads are read
//! by a direct byte reader here (one pass, no per-value allocation); ASCII payloads, and binary
//! ones on request ([`PlyPath::Generic`]), go through ply-rs-bw's element parser. Both paths
//! fill the same [`RawPly`], which [`assemble`] turns into a [`Mesh`].
//!
//! This module must never panic or allocate unboundedly on a malformed file: a header's element
//! counts are never trusted for preallocation beyond what the remaining bytes can hold.
//!
//! One file per stage: [`header`] checks the declarations ply-rs-bw parsed and says which
//! vertex attributes exist; [`binary`] is the direct reader of binary payloads; [`generic`]
//! reads any encoding through ply-rs-bw's element parser; [`assemble`] turns the payload into a
//! mesh in file units (attributes, per-face uv splitting, fan triangulation); [`write`] is the
//! binary little-endian writer behind [`Mesh::write_ply`]. This file holds the entry point
//! that chains them and what the readers share.

use std::path::Path;

use ply_rs_bw::parser::Reader;
use ply_rs_bw::ply::{Encoding, Header};

use super::{finish_mesh, guard_parser, load_texture, Mesh, MeshError};

mod assemble;
mod binary;
mod generic;
mod header;
mod write;

pub(crate) use write::write_ply;

use header::N_SLOTS;

/// Which payload reader to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PlyPath {
    /// The direct reader for binary files, ply-rs-bw for ASCII.
    Auto,
    /// ply-rs-bw for every encoding.
    Generic,
}

/// The payload in file units, before triangulation.
#[derive(Debug, Default)]
struct RawPly {
    /// One `[f64; N_SLOTS]` per vertex, indexed by [`Slot`](header::Slot).
    vertices: Vec<[f64; N_SLOTS]>,
    /// Polygon corner indices, all faces concatenated.
    corners: Vec<u32>,
    /// Number of corners of each face.
    face_len: Vec<u32>,
    /// Per-face `texcoord` lists (u, v pairs), concatenated; `face_tc_len[i]` floats per face.
    face_tc: Vec<f32>,
    face_tc_len: Vec<u32>,
    has_face_tc: bool,
}

fn elem_loc(elem: &str, record: usize, prop: &str) -> String {
    format!("element '{elem}' #{record}, property '{prop}'")
}

/// Parses a PLY held in memory: header, payload (by the reader `which` picks for the file's
/// encoding), assembly, the `TextureFile` texture (resolved against the folder of `path`), then
/// scaling and validation.
pub(crate) fn from_ply_bytes(
    bytes: &[u8],
    scale: f32,
    path: &Path,
    which: PlyPath,
) -> Result<Mesh, MeshError> {
    guard_parser(path, "PLY", || {
        let mut reader = Reader::new(bytes);
        let header = header::read_header(&mut reader, path)?;
        let layout = header::check_header(&header, path)?;
        let raw = match (header.encoding, which) {
            (Encoding::Ascii, _) | (_, PlyPath::Generic) => {
                generic::read_generic(&mut reader, &header, path)?
            }
            (Encoding::BinaryLittleEndian, PlyPath::Auto) => {
                binary::read_binary(reader.into_inner(), &header, false, path)?
            }
            (Encoding::BinaryBigEndian, PlyPath::Auto) => {
                binary::read_binary(reader.into_inner(), &header, true, path)?
            }
        };
        let texture_name = header::texture_file(&header);
        let mut mesh = assemble::assemble(raw, layout, path)?;
        if let Some(name) = texture_name.filter(|n| !n.is_empty()) {
            let dir = path.parent().unwrap_or(Path::new(""));
            mesh.texture = Some(load_texture(path, &dir.join(name))?);
        }
        finish_mesh(mesh, scale, path)
    })
}

fn vertex_count(header: &Header) -> usize {
    header.elements.get("vertex").map_or(0, |e| e.count)
}

/// A face index as u32; negative or too large values are reported with the face number.
fn index_u32(i: i64, face: usize, header: &Header, path: &Path) -> Result<u32, MeshError> {
    u32::try_from(i).map_err(|_| MeshError::IndexOutOfRange {
        path: path.to_path_buf(),
        face,
        index: i,
        vertex_count: vertex_count(header),
    })
}

#[cfg(test)]
mod tests;
