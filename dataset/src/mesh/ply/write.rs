//! The writer: binary little-endian PLY in the BOP layout, with the texture as a PNG beside it.

use std::path::Path;

use crate::mesh::{Mesh, MeshError};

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
    use super::super::tests::full_mesh;
    use crate::mesh::Mesh;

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
}
