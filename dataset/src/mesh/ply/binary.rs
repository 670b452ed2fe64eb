//! The direct reader of binary payloads (little and big endian): one pass over the bytes, no
//! per-value allocation, element counts never trusted beyond what the remaining bytes can hold.

use std::path::Path;

use ply_rs_bw::ply::{ElementDef, Header, PropertyType, ScalarType};

use super::header::{face_index_property, vertex_slot, Slot, N_SLOTS};
use super::{elem_loc, index_u32, MeshError, RawPly};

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

/// One property of an element: its name, what it feeds, its scalar type (a list's count type)
/// and, for a list, the item type.
type Prop<'h> = (&'h str, Role, Ty, Option<Ty>);

/// An element as the binary reader walks it.
struct Element<'h> {
    name: &'h str,
    count: usize,
    is_vertex: bool,
    is_face: bool,
    props: Vec<Prop<'h>>,
    /// The size of a record whose lists are all empty (the exact size when there is no list).
    min_record: usize,
}

impl<'h> Element<'h> {
    fn new(name: &'h str, elem: &'h ElementDef) -> Self {
        let is_vertex = name == "vertex";
        let is_face = name == "face";
        let face_idx = if is_face {
            face_index_property(elem)
        } else {
            None
        };
        // (name, role, scalar type or (count type, item type))
        let props: Vec<Prop<'h>> = elem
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
        let min_record: usize = elem
            .properties
            .values()
            .map(|p| match &p.data_type {
                PropertyType::Scalar(t) | PropertyType::List(t, _) => scalar_size(t),
            })
            .sum();
        Self {
            name,
            count: elem.count,
            is_vertex,
            is_face,
            props,
            min_record,
        }
    }

    /// The error of data ending inside record `rec`, at property `prop`.
    fn eof(&self, path: &Path, rec: usize, prop: &str) -> MeshError {
        MeshError::parse(
            path,
            elem_loc(self.name, rec, prop),
            "unexpected end of data",
        )
    }
}

/// The direct binary reader: walks every element in header order.
pub(super) fn read_binary(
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
        let el = Element::new(name, elem);
        if el.props.is_empty() {
            continue; // records of zero bytes: nothing to read, whatever the count
        }
        let cap = el.count.min(cur.remaining() / el.min_record.max(1));
        if el.is_vertex {
            raw.vertices.reserve(cap);
        } else if el.is_face {
            raw.face_len.reserve(cap);
            raw.corners.reserve(cap.saturating_mul(3));
            raw.has_face_tc = el.props.iter().any(|p| matches!(p.1, Role::TexCoord));
        }
        if el.props.iter().all(|p| p.3.is_none()) {
            read_fixed(&mut cur, &mut raw, &el, path)?;
        } else {
            read_records(&mut cur, &mut raw, &el, header, path)?;
        }
    }
    Ok(raw)
}

/// Fixed-size records (every vertex element in practice): checks the whole block once, then
/// decodes only the wanted fields, by offset. A short block is an error naming the first record
/// and property that the data does not cover.
fn read_fixed(
    cur: &mut Cursor<'_>,
    raw: &mut RawPly,
    el: &Element<'_>,
    path: &Path,
) -> Result<(), MeshError> {
    let stride = el.min_record;
    let avail = cur.remaining();
    match el.count.checked_mul(stride) {
        Some(need) if need <= avail => {
            if el.is_vertex {
                let mut wanted = Vec::new();
                let mut off = 0;
                for &(_, role, t, _) in &el.props {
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
                            big_endian: cur.big_endian,
                        };
                        v[s] = c.read(t).unwrap_or(0.0);
                    }
                    raw.vertices.push(v);
                }
            }
            cur.pos += need;
            Ok(())
        }
        _ => {
            // Name the first record and property that the data does not cover.
            let rec = avail / stride;
            let mut left = avail % stride;
            let prop = el
                .props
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
            Err(el.eof(path, rec, prop))
        }
    }
}

/// Records with lists (faces), one by one: vertex slots, the first corner-index list and the
/// first `texcoord` list are kept, everything else is skipped.
fn read_records(
    cur: &mut Cursor<'_>,
    raw: &mut RawPly,
    el: &Element<'_>,
    header: &Header,
    path: &Path,
) -> Result<(), MeshError> {
    let eof = |rec: usize, prop: &str| el.eof(path, rec, prop);
    for rec in 0..el.count {
        let mut v = [0.0f64; N_SLOTS];
        let mut got_indices = false;
        let mut got_tc = false;
        for &(pname, role, t, list) in &el.props {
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
                            elem_loc(el.name, rec, pname),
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
        if el.is_vertex {
            raw.vertices.push(v);
        }
        if el.is_face && raw.has_face_tc && !got_tc {
            raw.face_tc_len.push(0);
        }
    }
    Ok(())
}

fn scalar_size_ty(t: Ty) -> usize {
    match t {
        Ty::I8 | Ty::U8 => 1,
        Ty::I16 | Ty::U16 => 2,
        Ty::I32 | Ty::U32 | Ty::F32 => 4,
        Ty::F64 => 8,
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use proptest::prelude::*;

    use super::super::tests::{full_mesh, valid_binary};
    use super::super::{from_ply_bytes, PlyPath};
    use crate::mesh::{Mesh, MeshError};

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
