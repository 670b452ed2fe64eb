//! Tests of the PLY entry points: every encoding and reader path agreeing, the texture comment,
//! and the errors of defective files; plus the meshes the stage tests share.

use std::path::Path;

use glam::{Vec2, Vec3};

use crate::mesh::{Mesh, MeshError};

/// A mesh with every attribute: a unit square (2 triangles) plus a tilted triangle.
pub(super) fn full_mesh() -> Mesh {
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
    let img = image::RgbImage::from_fn(2, 2, |x, y| image::Rgb([x as u8 * 200, y as u8 * 100, 1]));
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
    let e = Mesh::from_ply_bytes(&ascii(ok_tail, &format!("{tri}3 0 1 7\n")), 1.0, p).unwrap_err();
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
    let e = Mesh::from_ply_bytes(&ascii(ok_tail, &format!("{tri}3 0 -1 2\n")), 1.0, p).unwrap_err();
    assert!(
        matches!(e, MeshError::IndexOutOfRange { index: -1, .. }),
        "{e}"
    );
    let e = Mesh::from_ply_bytes(&ascii(ok_tail, &format!("{tri}2 0 1\n")), 1.0, p).unwrap_err();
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

/// A valid binary PLY of [`full_mesh`], in metres.
pub(super) fn valid_binary() -> Vec<u8> {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("m.ply");
    full_mesh().write_ply(&p, 1.0).unwrap();
    std::fs::read(&p).unwrap()
}
