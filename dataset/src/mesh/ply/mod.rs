//! PLY reading and writing. The header is always parsed by ply-rs-bw. Binary payloads are read
//! by a direct byte reader here (one pass, no per-value allocation); ASCII payloads, and binary
//! ones on request ([`PlyPath::Generic`]), go through ply-rs-bw's element parser. Both paths
//! fill the same [`RawPly`], which [`assemble`] turns into a [`Mesh`].
//!
//! This module must never panic or allocate unboundedly on a malformed file: a header's element
//! counts are never trusted for preallocation beyond what the remaining bytes can hold.

use std::collections::HashMap;
use std::path::Path;

use glam::{Vec2, Vec3};
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    ElementDef, Encoding, Header, Property, PropertyAccess, PropertyAccessResult, PropertyType,
    ScalarType,
};

use super::{finish_mesh, guard_parser, load_texture, Mesh, MeshError};

/// Which payload reader to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PlyPath {
    /// The direct reader for binary files, ply-rs-bw for ASCII.
    Auto,
    /// ply-rs-bw for every encoding.
    Generic,
}

/// Per-vertex slots we read. Everything else (alpha, quality, ...) is skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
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
const N_SLOTS: usize = 11;

fn vertex_slot(name: &str) -> Option<Slot> {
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
struct VertexLayout {
    normals: bool,
    colors: bool,
    uvs: bool,
    /// Colour properties are floats (0..1) rather than integers.
    float_colors: bool,
}

/// The payload in file units, before triangulation.
#[derive(Debug, Default)]
struct RawPly {
    /// One `[f64; N_SLOTS]` per vertex, indexed by [`Slot`].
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

fn header_err(path: &Path, e: impl std::fmt::Display) -> MeshError {
    MeshError::parse(path, "header", e.to_string())
}

pub(crate) fn from_ply_bytes(
    bytes: &[u8],
    scale: f32,
    path: &Path,
    which: PlyPath,
) -> Result<Mesh, MeshError> {
    guard_parser(path, "PLY", || {
        let mut reader = Reader::new(bytes);
        let header = Parser::<SkipRec>::new()
            .read_header(&mut reader)
            .map_err(|e| header_err(path, e))?;
        let layout = check_header(&header, path)?;
        let raw = match (header.encoding, which) {
            (Encoding::Ascii, _) | (_, PlyPath::Generic) => {
                read_generic(&mut reader, &header, path)?
            }
            (Encoding::BinaryLittleEndian, PlyPath::Auto) => {
                read_binary(reader.into_inner(), &header, false, path)?
            }
            (Encoding::BinaryBigEndian, PlyPath::Auto) => {
                read_binary(reader.into_inner(), &header, true, path)?
            }
        };
        let texture_name = header.comments.iter().find_map(|c| {
            let c = c.trim();
            let mut it = c.splitn(2, char::is_whitespace);
            match (it.next(), it.next()) {
                (Some(k), Some(v)) if k.eq_ignore_ascii_case("TextureFile") => {
                    Some(v.trim().to_string())
                }
                _ => None,
            }
        });
        let mut mesh = assemble(raw, layout, path)?;
        if let Some(name) = texture_name.filter(|n| !n.is_empty()) {
            let dir = path.parent().unwrap_or(Path::new(""));
            mesh.texture = Some(load_texture(path, &dir.join(name))?);
        }
        finish_mesh(mesh, scale, path)
    })
}

/// Checks the vertex/face declarations and returns which attributes exist.
fn check_header(header: &Header, path: &Path) -> Result<VertexLayout, MeshError> {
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

fn face_index_property(face: &ElementDef) -> Option<usize> {
    face.properties
        .get_index_of("vertex_indices")
        .or_else(|| face.properties.get_index_of("vertex_index"))
}

fn is_float(t: &ScalarType) -> bool {
    matches!(t, ScalarType::Float | ScalarType::Double)
}

fn scalar_size(t: &ScalarType) -> usize {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// Compact property kinds for the binary reader.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl From<&ScalarType> for Ty {
    fn from(t: &ScalarType) -> Self {
        match t {
            ScalarType::Char => Ty::I8,
            ScalarType::UChar => Ty::U8,
            ScalarType::Short => Ty::I16,
            ScalarType::UShort => Ty::U16,
            ScalarType::Int => Ty::I32,
            ScalarType::UInt => Ty::U32,
            ScalarType::Float => Ty::F32,
            ScalarType::Double => Ty::F64,
        }
    }
}

/// A little cursor over the binary payload.
struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
    big_endian: bool,
}

impl Cursor<'_> {
    #[inline]
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let end = self.pos.checked_add(N)?;
        let s = self.bytes.get(self.pos..end)?;
        self.pos = end;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        if self.big_endian {
            a.reverse();
        }
        Some(a)
    }

    /// Reads one scalar as f64 (exact for every PLY type).
    #[inline]
    fn read(&mut self, t: Ty) -> Option<f64> {
        Some(match t {
            Ty::I8 => i8::from_le_bytes(self.take::<1>()?) as f64,
            Ty::U8 => u8::from_le_bytes(self.take::<1>()?) as f64,
            Ty::I16 => i16::from_le_bytes(self.take::<2>()?) as f64,
            Ty::U16 => u16::from_le_bytes(self.take::<2>()?) as f64,
            Ty::I32 => i32::from_le_bytes(self.take::<4>()?) as f64,
            Ty::U32 => u32::from_le_bytes(self.take::<4>()?) as f64,
            Ty::F32 => f32::from_le_bytes(self.take::<4>()?) as f64,
            Ty::F64 => f64::from_le_bytes(self.take::<8>()?),
        })
    }

    /// Reads one integer (list counts and indices).
    #[inline]
    fn read_int(&mut self, t: Ty) -> Option<i64> {
        Some(match t {
            Ty::I8 => i8::from_le_bytes(self.take::<1>()?) as i64,
            Ty::U8 => u8::from_le_bytes(self.take::<1>()?) as i64,
            Ty::I16 => i16::from_le_bytes(self.take::<2>()?) as i64,
            Ty::U16 => u16::from_le_bytes(self.take::<2>()?) as i64,
            Ty::I32 => i32::from_le_bytes(self.take::<4>()?) as i64,
            Ty::U32 => u32::from_le_bytes(self.take::<4>()?) as i64,
            // Never called for floats: the header check rejects float counts and indices.
            Ty::F32 => f32::from_le_bytes(self.take::<4>()?) as i64,
            Ty::F64 => f64::from_le_bytes(self.take::<8>()?) as i64,
        })
    }

    fn remaining(&self) -> usize {
        self.bytes.len().saturating_sub(self.pos)
    }
}

/// What a property of the element being read feeds.
#[derive(Debug, Clone, Copy)]
enum Role {
    Skip,
    Vertex(Slot),
    Indices,
    TexCoord,
}

/// The direct binary reader: walks every element in header order.
fn read_binary(
    payload: &[u8],
    header: &Header,
    big_endian: bool,
    path: &Path,
) -> Result<RawPly, MeshError> {
    let mut cur = Cursor {
        bytes: payload,
        pos: 0,
        big_endian,
    };
    let mut raw = RawPly::default();
    for (name, elem) in &header.elements {
        let is_vertex = name == "vertex";
        let is_face = name == "face";
        let face_idx = if is_face {
            face_index_property(elem)
        } else {
            None
        };
        // (name, role, scalar type or (count type, item type))
        let props: Vec<(&str, Role, Ty, Option<Ty>)> = elem
            .properties
            .values()
            .enumerate()
            .map(|(k, p)| {
                let role = if is_vertex {
                    vertex_slot(&p.name).map_or(Role::Skip, Role::Vertex)
                } else if is_face && Some(k) == face_idx {
                    Role::Indices
                } else if is_face && p.name == "texcoord" {
                    Role::TexCoord
                } else {
                    Role::Skip
                };
                match &p.data_type {
                    PropertyType::Scalar(t) => (p.name.as_str(), role, Ty::from(t), None),
                    PropertyType::List(c, t) => {
                        (p.name.as_str(), role, Ty::from(c), Some(Ty::from(t)))
                    }
                }
            })
            .collect();
        if props.is_empty() {
            continue; // records of zero bytes: nothing to read, whatever the count
        }
        let min_record: usize = elem
            .properties
            .values()
            .map(|p| match &p.data_type {
                PropertyType::Scalar(t) | PropertyType::List(t, _) => scalar_size(t),
            })
            .sum();
        let cap = elem.count.min(cur.remaining() / min_record.max(1));
        if is_vertex {
            raw.vertices.reserve(cap);
        } else if is_face {
            raw.face_len.reserve(cap);
            raw.corners.reserve(cap.saturating_mul(3));
            raw.has_face_tc = props.iter().any(|p| matches!(p.1, Role::TexCoord));
        }
        let eof = |rec: usize, prop: &str| {
            MeshError::parse(path, elem_loc(name, rec, prop), "unexpected end of data")
        };
        if props.iter().all(|p| p.3.is_none()) {
            // Fixed-size records (every vertex element in practice): check the whole block once,
            // then decode only the wanted fields, by offset.
            let stride = min_record;
            let avail = cur.remaining();
            match elem.count.checked_mul(stride) {
                Some(need) if need <= avail => {
                    if is_vertex {
                        let mut wanted = Vec::new();
                        let mut off = 0;
                        for &(_, role, t, _) in &props {
                            if let Role::Vertex(s) = role {
                                wanted.push((off, t, s as usize));
                            }
                            off += scalar_size_ty(t);
                        }
                        let block = &cur.bytes[cur.pos..cur.pos + need];
                        for rec in block.chunks_exact(stride) {
                            let mut v = [0.0f64; N_SLOTS];
                            for &(off, t, s) in &wanted {
                                let mut c = Cursor {
                                    bytes: rec,
                                    pos: off,
                                    big_endian,
                                };
                                v[s] = c.read(t).unwrap_or(0.0);
                            }
                            raw.vertices.push(v);
                        }
                    }
                    cur.pos += need;
                    continue;
                }
                _ => {
                    // Name the first record and property that the data does not cover.
                    let rec = avail / stride;
                    let mut left = avail % stride;
                    let prop = props
                        .iter()
                        .find(|p| {
                            let sz = scalar_size_ty(p.2);
                            if left < sz {
                                true
                            } else {
                                left -= sz;
                                false
                            }
                        })
                        .map_or("?", |p| p.0);
                    return Err(eof(rec, prop));
                }
            }
        }
        for rec in 0..elem.count {
            let mut v = [0.0f64; N_SLOTS];
            let mut got_indices = false;
            let mut got_tc = false;
            for &(pname, role, t, list) in &props {
                match list {
                    None => {
                        let x = cur.read(t).ok_or_else(|| eof(rec, pname))?;
                        if let Role::Vertex(s) = role {
                            v[s as usize] = x;
                        }
                    }
                    Some(item) => {
                        let n = cur.read_int(t).ok_or_else(|| eof(rec, pname))?;
                        if n < 0 {
                            return Err(MeshError::parse(
                                path,
                                elem_loc(name, rec, pname),
                                format!("negative list length {n}"),
                            ));
                        }
                        let n = n as usize;
                        if n.saturating_mul(scalar_size_ty(item)) > cur.remaining() {
                            return Err(eof(rec, pname));
                        }
                        match role {
                            Role::Indices if !got_indices => {
                                got_indices = true;
                                for _ in 0..n {
                                    let i = cur.read_int(item).ok_or_else(|| eof(rec, pname))?;
                                    raw.corners.push(index_u32(i, rec, header, path)?);
                                }
                                raw.face_len.push(n as u32);
                            }
                            Role::TexCoord if !got_tc => {
                                got_tc = true;
                                for _ in 0..n {
                                    let x = cur.read(item).ok_or_else(|| eof(rec, pname))?;
                                    raw.face_tc.push(x as f32);
                                }
                                raw.face_tc_len.push(n as u32);
                            }
                            _ => cur.pos += n * scalar_size_ty(item),
                        }
                    }
                }
            }
            if is_vertex {
                raw.vertices.push(v);
            }
            if is_face && raw.has_face_tc && !got_tc {
                raw.face_tc_len.push(0);
            }
        }
    }
    Ok(raw)
}

fn scalar_size_ty(t: Ty) -> usize {
    match t {
        Ty::I8 | Ty::U8 => 1,
        Ty::I16 | Ty::U16 => 2,
        Ty::I32 | Ty::U32 | Ty::F32 => 4,
        Ty::F64 => 8,
    }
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

// ---------------------------------------------------------------------------------------------
// Generic path: ply-rs-bw's element parser with our own element types.

/// Skips everything (header-only parse, and elements we do not read).
struct SkipRec;

impl PropertyAccess for SkipRec {
    fn new() -> Self {
        SkipRec
    }
}

struct VertexRec {
    v: [f64; N_SLOTS],
}

fn scalar_f64(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(x) => x as f64,
        Property::UChar(x) => x as f64,
        Property::Short(x) => x as f64,
        Property::UShort(x) => x as f64,
        Property::Int(x) => x as f64,
        Property::UInt(x) => x as f64,
        Property::Float(x) => x as f64,
        Property::Double(x) => x,
        _ => return None,
    })
}

impl PropertyAccess for VertexRec {
    fn new() -> Self {
        VertexRec { v: [0.0; N_SLOTS] }
    }
    fn set_property(&mut self, name: &str, p: Property) -> PropertyAccessResult {
        match vertex_slot(name) {
            Some(s) => match scalar_f64(&p) {
                Some(x) => {
                    self.v[s as usize] = x;
                    PropertyAccessResult::Set
                }
                None => PropertyAccessResult::UnsupportedType,
            },
            None => PropertyAccessResult::Ignored,
        }
    }
}

#[derive(Default)]
struct FaceRec {
    indices: Option<Vec<i64>>,
    tc: Option<Vec<f32>>,
}

fn int_list(p: &Property) -> Option<Vec<i64>> {
    Some(match p {
        Property::ListChar(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUChar(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListShort(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUShort(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListInt(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUInt(v) => v.iter().map(|&x| x as i64).collect(),
        _ => return None,
    })
}

fn float_list(p: &Property) -> Option<Vec<f32>> {
    Some(match p {
        Property::ListChar(v) => v.iter().map(|&x| x as f32).collect(),
        Property::ListUChar(v) => v.iter().map(|&x| x as f32).collect(),
        Property::ListShort(v) => v.iter().map(|&x| x as f32).collect(),
        Property::ListUShort(v) => v.iter().map(|&x| x as f32).collect(),
        Property::ListInt(v) => v.iter().map(|&x| x as f32).collect(),
        Property::ListUInt(v) => v.iter().map(|&x| x as f32).collect(),
        Property::ListFloat(v) => v.clone(),
        Property::ListDouble(v) => v.iter().map(|&x| x as f32).collect(),
        _ => return None,
    })
}

impl PropertyAccess for FaceRec {
    fn new() -> Self {
        FaceRec::default()
    }
    fn set_property(&mut self, name: &str, p: Property) -> PropertyAccessResult {
        match name {
            "vertex_indices" | "vertex_index" if self.indices.is_none() => match int_list(&p) {
                Some(l) => {
                    self.indices = Some(l);
                    PropertyAccessResult::Set
                }
                None => PropertyAccessResult::UnsupportedType,
            },
            "texcoord" => match float_list(&p) {
                Some(l) => {
                    self.tc = Some(l);
                    PropertyAccessResult::Set
                }
                None => PropertyAccessResult::UnsupportedType,
            },
            _ => PropertyAccessResult::Ignored,
        }
    }
}

fn read_generic(
    reader: &mut Reader<&[u8]>,
    header: &Header,
    path: &Path,
) -> Result<RawPly, MeshError> {
    let mut raw = RawPly::default();
    let loc = |name: &str| format!("element '{name}'");
    for (name, elem) in &header.elements {
        match name.as_str() {
            "vertex" => {
                let recs = Parser::<VertexRec>::new()
                    .read_payload_for_element(reader, elem, header)
                    .map_err(|e| MeshError::parse(path, loc(name), e.to_string()))?;
                raw.vertices = recs.into_iter().map(|r| r.v).collect();
            }
            "face" => {
                let recs = Parser::<FaceRec>::new()
                    .read_payload_for_element(reader, elem, header)
                    .map_err(|e| MeshError::parse(path, loc(name), e.to_string()))?;
                raw.has_face_tc = elem.properties.contains_key("texcoord");
                raw.face_len.reserve(recs.len());
                for (f, r) in recs.into_iter().enumerate() {
                    let idx = r.indices.unwrap_or_default();
                    raw.face_len.push(idx.len() as u32);
                    for i in idx {
                        raw.corners.push(index_u32(i, f, header, path)?);
                    }
                    if raw.has_face_tc {
                        let tc = r.tc.unwrap_or_default();
                        raw.face_tc_len.push(tc.len() as u32);
                        raw.face_tc.extend(tc);
                    }
                }
            }
            _ => {
                Parser::<SkipRec>::new()
                    .read_payload_for_element(reader, elem, header)
                    .map_err(|e| MeshError::parse(path, loc(name), e.to_string()))?;
            }
        }
    }
    Ok(raw)
}

// ---------------------------------------------------------------------------------------------
// Assembly: attributes, per-face uv splitting, fan triangulation.

fn colour_u8(x: f64, float: bool) -> u8 {
    let x = if float { x * 255.0 } else { x };
    if x.is_nan() {
        0
    } else {
        x.round().clamp(0.0, 255.0) as u8
    }
}

/// Builds the mesh in file units (no scaling, no validation yet).
fn assemble(raw: RawPly, layout: VertexLayout, path: &Path) -> Result<Mesh, MeshError> {
    let nv = raw.vertices.len();
    let mut positions = Vec::with_capacity(nv);
    for (i, v) in raw.vertices.iter().enumerate() {
        let p = Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32);
        if !p.is_finite() {
            return Err(MeshError::NonFinite {
                path: path.to_path_buf(),
                vertex: i,
            });
        }
        positions.push(p);
    }
    let mut normals = layout.normals.then(|| {
        raw.vertices
            .iter()
            .map(|v| Vec3::new(v[3] as f32, v[4] as f32, v[5] as f32))
            .collect::<Vec<_>>()
    });
    let mut colors = layout.colors.then(|| {
        raw.vertices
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
    let mut uvs = (layout.uvs || raw.has_face_tc).then(|| {
        raw.vertices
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
                let uvs = uvs.as_mut().expect("uvs exist when faces have texcoords");
                for (c, slot) in poly.iter_mut().enumerate() {
                    let uv = Vec2::new(tc[2 * c], tc[2 * c + 1]);
                    let vi = *slot as usize;
                    if !uv_assigned[vi] {
                        uv_assigned[vi] = true;
                        uvs[vi] = uv;
                    } else if uvs[vi].to_array().map(f32::to_bits)
                        != uv.to_array().map(f32::to_bits)
                    {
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
        }
        for j in 1..k - 1 {
            indices.push([poly[0], poly[j], poly[j + 1]]);
        }
    }
    Ok(Mesh {
        positions,
        indices,
        normals,
        colors,
        uvs,
        texture: None,
    })
}

// ---------------------------------------------------------------------------------------------
// Writer.

pub(crate) fn write_ply(mesh: &Mesh, path: &Path, scale_out: f32) -> Result<(), MeshError> {
    mesh.validate_named(path)?;
    if !(scale_out.is_finite() && scale_out > 0.0) {
        return Err(MeshError::unsupported(
            path,
            format!("scale_out must be finite and positive, got {scale_out}"),
        ));
    }
    let inv = 1.0 / scale_out;
    let nv = mesh.positions.len();
    let mut header =
        String::from("ply\nformat binary_little_endian 1.0\ncomment written by bico\n");
    let texture_path = mesh.texture.as_ref().map(|_| path.with_extension("png"));
    if let Some(tp) = &texture_path {
        let name = tp
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| MeshError::unsupported(path, "the PLY file name is not valid UTF-8"))?;
        header.push_str(&format!("comment TextureFile {name}\n"));
    }
    header.push_str(&format!(
        "element vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
    ));
    if mesh.normals.is_some() {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if mesh.colors.is_some() {
        header.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    if mesh.uvs.is_some() {
        header.push_str("property float texture_u\nproperty float texture_v\n");
    }
    header.push_str(&format!(
        "element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.indices.len()
    ));
    let stride = 12
        + if mesh.normals.is_some() { 12 } else { 0 }
        + if mesh.colors.is_some() { 3 } else { 0 }
        + if mesh.uvs.is_some() { 8 } else { 0 };
    let mut buf = Vec::with_capacity(header.len() + nv * stride + mesh.indices.len() * 13);
    buf.extend_from_slice(header.as_bytes());
    let f = |buf: &mut Vec<u8>, x: f32| buf.extend_from_slice(&x.to_le_bytes());
    for i in 0..nv {
        let p = mesh.positions[i] * inv;
        f(&mut buf, p.x);
        f(&mut buf, p.y);
        f(&mut buf, p.z);
        if let Some(ns) = &mesh.normals {
            f(&mut buf, ns[i].x);
            f(&mut buf, ns[i].y);
            f(&mut buf, ns[i].z);
        }
        if let Some(cs) = &mesh.colors {
            buf.extend_from_slice(&cs[i]);
        }
        if let Some(uv) = &mesh.uvs {
            f(&mut buf, uv[i].x);
            f(&mut buf, uv[i].y);
        }
    }
    for t in &mesh.indices {
        buf.push(3);
        for &i in t {
            // validate() guarantees i < nv; nv beyond i32::MAX is not representable in PLY int.
            let i = i32::try_from(i)
                .map_err(|_| MeshError::unsupported(path, "more than 2^31 vertices"))?;
            buf.extend_from_slice(&i.to_le_bytes());
        }
    }
    if let (Some(img), Some(tp)) = (&mesh.texture, &texture_path) {
        let mut png = Vec::new();
        image::DynamicImage::ImageRgb8(img.clone())
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| MeshError::Texture {
                path: path.to_path_buf(),
                texture: tp.clone(),
                message: e.to_string(),
            })?;
        crate::io::write_atomic(tp, &png).map_err(|e| MeshError::io(tp, e))?;
    }
    crate::io::write_atomic(path, &buf).map_err(|e| MeshError::io(path, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A mesh with every attribute: a unit square (2 triangles) plus a tilted triangle.
    fn full_mesh() -> Mesh {
        let positions = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.1, 0.0, 0.0),
            Vec3::new(0.1, 0.1, 0.0),
            Vec3::new(0.0, 0.1, 0.0),
            Vec3::new(0.05, 0.05, 0.2),
        ];
        let mut m = Mesh {
            positions,
            indices: vec![[0, 1, 2], [0, 2, 3], [0, 1, 4]],
            colors: Some(vec![
                [255, 0, 0],
                [0, 255, 0],
                [0, 0, 255],
                [1, 2, 3],
                [200, 100, 50],
            ]),
            uvs: Some(vec![
                Vec2::new(0.0, 0.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(1.0, 1.0),
                Vec2::new(0.0, 1.0),
                Vec2::new(0.5, 0.25),
            ]),
            ..Default::default()
        };
        m.compute_vertex_normals();
        m
    }

    fn assert_close(a: &Mesh, b: &Mesh) {
        assert_eq!(a.indices, b.indices);
        assert_eq!(a.positions.len(), b.positions.len());
        for (p, q) in a.positions.iter().zip(&b.positions) {
            assert!((*p - *q).length() < 1e-6, "{p} vs {q}");
        }
        assert_eq!(a.normals, b.normals);
        assert_eq!(a.colors, b.colors);
        assert_eq!(a.uvs, b.uvs);
        assert_eq!(a.texture, b.texture);
    }

    #[test]
    fn ply_round_trip_with_and_without_attributes() {
        let d = tempfile::tempdir().unwrap();
        let full = full_mesh();
        let mut variants = vec![full.clone()];
        let mut bare = full.clone();
        bare.normals = None;
        bare.colors = None;
        bare.uvs = None;
        variants.push(bare);
        let mut only_colors = full.clone();
        only_colors.normals = None;
        only_colors.uvs = None;
        variants.push(only_colors);
        let mut textured = full.clone();
        textured.texture = Some(image::RgbImage::from_fn(3, 5, |x, y| {
            image::Rgb([x as u8, y as u8, 9])
        }));
        variants.push(textured);
        for (k, m) in variants.iter().enumerate() {
            let p = d.path().join(format!("sub/obj_{k:06}.ply"));
            m.write_ply(&p, 1e-3).unwrap();
            let back = Mesh::load_ply(&p, 1e-3).unwrap();
            assert_close(m, &back);
            // The generic (ply-rs-bw) reader agrees with the fast binary reader.
            let bytes = std::fs::read(&p).unwrap();
            let generic = Mesh::from_ply_bytes_generic(&bytes, 1e-3, &p).unwrap();
            assert_eq!(generic, back);
            // Millimetres on disk, BOP layout.
            let header = String::from_utf8_lossy(
                &bytes[..bytes.windows(10).position(|w| w == b"end_header").unwrap()],
            )
            .to_string();
            assert!(
                header.contains("property list uchar int vertex_indices"),
                "{header}"
            );
            assert_eq!(
                m.texture.is_some(),
                header.contains(&format!("comment TextureFile obj_{k:06}.png"))
            );
        }
        // Values on disk are in file units: 0.1 m -> 100 mm.
        let p = d.path().join("sub/obj_000000.ply");
        let mm = Mesh::load_ply(&p, 1.0).unwrap();
        assert!((mm.positions[1].x - 100.0).abs() < 1e-4);
    }

    /// The same small mesh in a chosen encoding, with double xyz, alpha, an extra element,
    /// ushort/uint face lists, a quad, and per-face texcoords.
    fn odd_ply(encoding: &str) -> Vec<u8> {
        let verts: [([f64; 3], [f32; 3], [u8; 4]); 5] = [
            ([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [10, 20, 30, 255]),
            ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [11, 21, 31, 255]),
            ([1.0, 1.0, 0.0], [0.0, 0.0, 1.0], [12, 22, 32, 0]),
            ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [13, 23, 33, 7]),
            ([0.5, 0.5, 1.0], [0.0, 0.0, 0.0], [14, 24, 34, 255]), // zero normal: repaired
        ];
        let faces: [(&[u32], &[f32]); 2] = [
            (&[0, 1, 2, 3], &[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0]),
            (&[0, 1, 4], &[0.5, 0.5, 1.0, 0.0, 0.5, 1.0]), // vertex 0 with another uv: split
        ];
        let mut out = format!(
            "ply\nformat {encoding} 1.0\ncomment test\nelement vertex 5\nproperty double x\nproperty double y\nproperty double z\n\
             property float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n\
             element edge 1\nproperty int vertex1\nproperty list uchar int extra\n\
             element face 2\nproperty list ushort uint vertex_indices\nproperty list uchar float texcoord\nend_header\n"
        )
        .into_bytes();
        let be = encoding == "binary_big_endian";
        macro_rules! put {
            ($x:expr) => {
                if encoding == "ascii" {
                    out.extend_from_slice(format!("{} ", $x).as_bytes());
                } else if be {
                    out.extend_from_slice(&$x.to_be_bytes());
                } else {
                    out.extend_from_slice(&$x.to_le_bytes());
                }
            };
        }
        let nl = |out: &mut Vec<u8>| {
            if encoding == "ascii" {
                out.push(b'\n');
            }
        };
        for (p, n, c) in verts {
            for x in p {
                put!(x);
            }
            for x in n {
                put!(x);
            }
            for x in c {
                put!(x);
            }
            nl(&mut out);
        }
        put!(7i32);
        put!(2u8);
        put!(1i32);
        put!(2i32);
        nl(&mut out);
        for (ix, tc) in faces {
            put!(ix.len() as u16);
            for &i in ix {
                put!(i);
            }
            put!(tc.len() as u8);
            for &t in tc {
                put!(t);
            }
            nl(&mut out);
        }
        out
    }

    #[test]
    fn ply_encodings_and_paths_agree() {
        let p = Path::new("odd.ply");
        let reference = Mesh::from_ply_bytes(&odd_ply("ascii"), 2.0, p).unwrap();
        for enc in ["ascii", "binary_little_endian", "binary_big_endian"] {
            let bytes = odd_ply(enc);
            let fast = Mesh::from_ply_bytes(&bytes, 2.0, p).unwrap();
            let generic = Mesh::from_ply_bytes_generic(&bytes, 2.0, p).unwrap();
            assert_eq!(fast, reference, "{enc}");
            assert_eq!(generic, reference, "{enc} generic");
        }
        let m = reference;
        // Quad fanned into 2 triangles, plus 1; vertex 0 split for its second uv.
        assert_eq!(m.indices, vec![[0, 1, 2], [0, 2, 3], [5, 1, 4]]);
        assert_eq!(m.positions.len(), 6);
        assert_eq!(m.positions[5], Vec3::ZERO);
        assert_eq!(m.positions[2], Vec3::new(2.0, 2.0, 0.0));
        let uvs = m.uvs.as_ref().unwrap();
        assert_eq!(uvs[0], Vec2::new(0.0, 0.0));
        assert_eq!(uvs[5], Vec2::new(0.5, 0.5));
        assert_eq!(uvs[4], Vec2::new(0.5, 1.0));
        let colors = m.colors.as_ref().unwrap();
        assert_eq!(colors[3], [13, 23, 33]);
        assert_eq!(colors[5], colors[0]);
        let ns = m.normals.as_ref().unwrap();
        assert!(
            (ns[4].length() - 1.0).abs() < 1e-6,
            "zero normal repaired: {}",
            ns[4]
        );
        assert_eq!(ns[0], Vec3::Z);
    }

    #[test]
    fn ply_texture_comment_loads_or_names_missing_file() {
        let d = tempfile::tempdir().unwrap();
        let mut m = full_mesh();
        let img =
            image::RgbImage::from_fn(2, 2, |x, y| image::Rgb([x as u8 * 200, y as u8 * 100, 1]));
        m.texture = Some(img.clone());
        let p = d.path().join("t.ply");
        m.write_ply(&p, 1.0).unwrap();
        assert_eq!(Mesh::load(&p, 1.0).unwrap().texture.unwrap(), img);
        std::fs::remove_file(d.path().join("t.png")).unwrap();
        match Mesh::load_ply(&p, 1.0).unwrap_err() {
            MeshError::Texture { texture, path, .. } => {
                assert_eq!(texture, d.path().join("t.png"));
                assert_eq!(path, p);
            }
            e => panic!("{e}"),
        }
    }

    fn ascii(header_tail: &str, body: &str) -> Vec<u8> {
        format!(
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n{header_tail}end_header\n{body}"
        )
        .into_bytes()
    }

    #[test]
    fn ply_defects_give_specific_errors() {
        let p = Path::new("bad.ply");
        let ok_tail = "property float z\nelement face 1\nproperty list uchar int vertex_indices\n";
        let tri = "0 0 0\n1 0 0\n0 1 0\n";
        Mesh::from_ply_bytes(&ascii(ok_tail, &format!("{tri}3 0 1 2\n")), 1.0, p).unwrap();
        let e =
            Mesh::from_ply_bytes(&ascii(ok_tail, &format!("{tri}3 0 1 7\n")), 1.0, p).unwrap_err();
        assert!(
            matches!(
                e,
                MeshError::IndexOutOfRange {
                    face: 0,
                    index: 7,
                    vertex_count: 3,
                    ..
                }
            ),
            "{e}"
        );
        let e =
            Mesh::from_ply_bytes(&ascii(ok_tail, &format!("{tri}3 0 -1 2\n")), 1.0, p).unwrap_err();
        assert!(
            matches!(e, MeshError::IndexOutOfRange { index: -1, .. }),
            "{e}"
        );
        let e =
            Mesh::from_ply_bytes(&ascii(ok_tail, &format!("{tri}2 0 1\n")), 1.0, p).unwrap_err();
        assert!(matches!(e, MeshError::Unsupported { .. }), "{e}");
        // ply-rs-bw's ASCII grammar has no "nan": a parse error; an f32 overflow reads as inf.
        let e = Mesh::from_ply_bytes(&ascii(ok_tail, "0 0 0\n1 0 0\n0 1 nan\n3 0 1 2\n"), 1.0, p)
            .unwrap_err();
        assert!(matches!(e, MeshError::Parse { .. }), "{e}");
        let e = Mesh::from_ply_bytes(&ascii(ok_tail, "0 0 0\n1 0 0\n0 1 1e39\n3 0 1 2\n"), 1.0, p)
            .unwrap_err();
        assert!(matches!(e, MeshError::NonFinite { vertex: 2, .. }), "{e}");
        // A NaN in a binary file.
        let mut b = valid_binary();
        let end = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        b[end + 35 * 3 + 4..end + 35 * 3 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
        let e = Mesh::from_ply_bytes(&b, 1.0, p).unwrap_err();
        assert!(matches!(e, MeshError::NonFinite { vertex: 3, .. }), "{e}");
        let e = Mesh::from_ply_bytes(&ascii(ok_tail, "0 0 0\n1 0 0\n0 1 x\n3 0 1 2\n"), 1.0, p)
            .unwrap_err();
        match e {
            MeshError::Parse { location, .. } => assert!(location.contains("vertex"), "{location}"),
            e => panic!("{e}"),
        }
        let no_z = "element face 1\nproperty list uchar int vertex_indices\n";
        let e = Mesh::from_ply_bytes(&ascii(no_z, "0 0\n1 0\n0 1\n3 0 1 2\n"), 1.0, p).unwrap_err();
        assert!(matches!(e, MeshError::Unsupported { .. }), "{e}");
        let e = Mesh::from_ply_bytes(&ascii("property float z\n", tri), 1.0, p).unwrap_err();
        assert!(
            matches!(e, MeshError::Unsupported { .. }),
            "no face element: {e}"
        );
        let empty = "property float z\nelement face 0\nproperty list uchar int vertex_indices\n";
        let e = Mesh::from_ply_bytes(&ascii(empty, tri), 1.0, p).unwrap_err();
        assert!(matches!(e, MeshError::Empty { triangles: 0, .. }), "{e}");
        assert!(Mesh::from_ply_bytes(b"", 1.0, p).is_err());
        assert!(Mesh::from_ply_bytes(b"obj\n", 1.0, p).is_err());
    }

    #[test]
    fn binary_truncation_names_element_and_property() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.ply");
        full_mesh().write_ply(&p, 1.0).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let end = bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        // Cut inside vertex #1 (stride 12+12+3+8 = 35 bytes): at byte 35 + 5, in property 'y'.
        match Mesh::from_ply_bytes(&bytes[..end + 35 + 5], 1.0, &p).unwrap_err() {
            MeshError::Parse { location, .. } => {
                assert_eq!(location, "element 'vertex' #1, property 'y'")
            }
            e => panic!("{e}"),
        }
        // A huge declared count with no data is an error, not an allocation failure.
        let s = String::from_utf8_lossy(&bytes[..end])
            .replace("element face 3", "element face 4000000000000");
        let mut huge = s.into_bytes();
        huge.extend_from_slice(&bytes[end..]);
        assert!(Mesh::from_ply_bytes(&huge, 1.0, &p).is_err());
    }

    fn valid_binary() -> Vec<u8> {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.ply");
        full_mesh().write_ply(&p, 1.0).unwrap();
        std::fs::read(&p).unwrap()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// Every strict prefix of a valid binary PLY is an error (and never a panic).
        #[test]
        fn truncated_binary_ply_is_an_error(frac in 0.0f64..1.0) {
            let bytes = valid_binary();
            let cut = ((bytes.len() as f64) * frac) as usize;
            prop_assert!(cut < bytes.len());
            for which in [PlyPath::Auto, PlyPath::Generic] {
                prop_assert!(from_ply_bytes(&bytes[..cut], 1.0, Path::new("t.ply"), which).is_err());
            }
        }

        /// Corrupted bytes anywhere give Ok or Err, never a panic; the two paths agree on
        /// whether the file loads.
        #[test]
        fn corrupted_binary_ply_never_panics(pos in 0usize..10_000, val in any::<u8>(), n in 1usize..4) {
            let mut bytes = valid_binary();
            for k in 0..n {
                let i = (pos + 37 * k) % bytes.len();
                bytes[i] = val;
            }
            let a = from_ply_bytes(&bytes, 1.0, Path::new("c.ply"), PlyPath::Auto);
            let b = from_ply_bytes(&bytes, 1.0, Path::new("c.ply"), PlyPath::Generic);
            if let (Ok(a), Ok(b)) = (&a, &b) {
                prop_assert_eq!(a, b);
            }
        }
    }
}
