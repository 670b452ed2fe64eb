//! The generic reader: ply-rs-bw's element parser with our own element types, for ASCII files
//! and, on request ([`PlyPath::Generic`](super::PlyPath::Generic)), binary ones.

use std::path::Path;

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{Header, Property, PropertyAccess, PropertyAccessResult};

use super::header::{vertex_slot, SkipRec, N_SLOTS};
use super::{index_u32, MeshError, RawPly};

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

pub(super) fn read_generic(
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
