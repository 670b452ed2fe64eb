//! STL loading (binary and ASCII) through stl_io, with vertices merged by bit-identical position.
//!
//! This module must never panic on a malformed file. A binary STL whose 80-byte header happens
//! to start with `solid` (some exporters write that) is retried as binary when the ASCII parse
//! fails and the size matches the binary layout exactly.

use std::collections::HashMap;
use std::path::Path;

use glam::Vec3;

use super::{finish_mesh, guard_parser, Mesh, MeshError};

pub(crate) fn from_stl_bytes(bytes: &[u8], scale: f32, path: &Path) -> Result<Mesh, MeshError> {
    guard_parser(path, "STL", || {
        let mesh = match stl_io::read_stl(&mut std::io::Cursor::new(bytes)) {
            Ok(m) => {
                let positions = m.vertices.iter().map(|v| Vec3::from(v.0)).collect();
                let mut indices = Vec::with_capacity(m.faces.len());
                for (f, t) in m.faces.iter().enumerate() {
                    let mut tri = [0u32; 3];
                    for (k, &i) in t.vertices.iter().enumerate() {
                        tri[k] = u32::try_from(i).map_err(|_| MeshError::IndexOutOfRange {
                            path: path.to_path_buf(),
                            face: f,
                            index: i as i64,
                            vertex_count: m.vertices.len(),
                        })?;
                    }
                    indices.push(tri);
                }
                Mesh {
                    positions,
                    indices,
                    ..Default::default()
                }
            }
            Err(e) => match binary_fallback(bytes) {
                Some(m) if bytes.starts_with(b"solid") => m,
                _ => return Err(MeshError::parse(path, "STL", e.to_string())),
            },
        };
        finish_mesh(mesh, scale, path)
    })
}

/// Reads a binary STL whose size is exactly `84 + 50 n`, merging bit-identical vertices.
fn binary_fallback(bytes: &[u8]) -> Option<Mesh> {
    let n = u32::from_le_bytes(bytes.get(80..84)?.try_into().ok()?) as usize;
    if bytes.len() != 84usize.checked_add(n.checked_mul(50)?)? {
        return None;
    }
    let mut map: HashMap<[u32; 3], u32> = HashMap::new();
    let mut mesh = Mesh::default();
    for rec in bytes[84..].chunks_exact(50) {
        let f = |o: usize| f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]);
        let mut tri = [0u32; 3];
        for (k, slot) in tri.iter_mut().enumerate() {
            let o = 12 + 12 * k;
            let p = [f(o), f(o + 4), f(o + 8)];
            *slot = *map.entry(p.map(f32::to_bits)).or_insert_with(|| {
                mesh.positions.push(Vec3::from(p));
                mesh.positions.len() as u32 - 1
            });
        }
        mesh.indices.push(tri);
    }
    Some(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ASCII: &str = "solid t
facet normal 0 0 1
 outer loop
  vertex 0 0 0
  vertex 1 0 0
  vertex 0 1 0
 endloop
endfacet
facet normal 0 0 1
 outer loop
  vertex 1 0 0
  vertex 1 1 0
  vertex 0 1 0
 endloop
endfacet
endsolid t
";

    fn binary(header: &[u8]) -> Vec<u8> {
        let mut b = vec![0u8; 80];
        b[..header.len()].copy_from_slice(header);
        b.extend_from_slice(&2u32.to_le_bytes());
        let tris = [
            [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        ];
        for t in tris {
            for x in [0.0f32, 0.0, 1.0] {
                b.extend_from_slice(&x.to_le_bytes());
            }
            for v in t {
                for x in v {
                    b.extend_from_slice(&x.to_le_bytes());
                }
            }
            b.extend_from_slice(&[0, 0]);
        }
        b
    }

    #[test]
    fn stl_ascii_and_binary_dedup_to_a_square() {
        let d = tempfile::tempdir().unwrap();
        for (name, bytes) in [
            ("a.stl", ASCII.as_bytes().to_vec()),
            ("b.STL", binary(b"binary")),
            ("c.stl", binary(b"solid but binary")),
        ] {
            let p = d.path().join(name);
            std::fs::write(&p, &bytes).unwrap();
            let m = Mesh::load(&p, 2.0).unwrap();
            assert_eq!(m.positions.len(), 4, "{name}");
            assert_eq!(m.indices.len(), 2, "{name}");
            assert!((m.surface_area() - 4.0).abs() < 1e-6, "{name}");
            assert!(m.normals.is_none());
        }
    }

    #[test]
    fn stl_malformed_is_an_error() {
        let p = Path::new("x.stl");
        let b = binary(b"binary");
        for cut in 0..b.len() {
            assert!(
                Mesh::from_stl_bytes(&b[..cut], 1.0, p).is_err(),
                "cut {cut}"
            );
        }
        for cut in (0..ASCII.len() - 10).step_by(5) {
            let _ = Mesh::from_stl_bytes(&ASCII.as_bytes()[..cut], 1.0, p);
        }
        assert!(Mesh::from_stl_bytes(b"solid x\nfacet normal a b c\n", 1.0, p).is_err());
    }
}
