//! Wavefront OBJ loading through tobj: triangulated, single-indexed, all objects merged.
//!
//! This module must never fail a load because of a missing MTL file or texture image (only a
//! tracing warning), and never panic on a malformed OBJ.

use std::io::{BufRead, Read};
use std::path::Path;

use glam::{Vec2, Vec3};

use super::{finish_mesh, guard_parser, load_texture, Mesh, MeshError};

/// An in-memory reader that counts the lines it has handed out, so that a tobj error can be
/// placed (tobj's errors carry no position).
struct CountingReader<'a> {
    rest: &'a [u8],
    lines: usize,
}

impl Read for CountingReader<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = buf.len().min(self.rest.len());
        buf[..n].copy_from_slice(&self.rest[..n]);
        self.consume(n);
        Ok(n)
    }
}

impl BufRead for CountingReader<'_> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        Ok(self.rest)
    }
    fn consume(&mut self, amt: usize) {
        let amt = amt.min(self.rest.len());
        self.lines += self.rest[..amt].iter().filter(|&&b| b == b'\n').count();
        self.rest = &self.rest[amt..];
    }
}

/// Refuses a face index that points outside the positions, texture coordinates or normals the
/// file declares, naming the line: 0, a relative (negative) index reaching before the first
/// element declared so far, or a positive one beyond the file's count. tobj turns such an index
/// into a huge offset and overflows on it (found by the fuzzer, 2026-12-25), so it must not get
/// there. Tokens that are not integers are left to tobj's own errors.
fn check_face_indices(bytes: &[u8], path: &Path) -> Result<(), MeshError> {
    const KINDS: [&str; 3] = ["positions", "texture coordinates", "normals"];
    let kind_of = |tag: &str| match tag {
        "v" => Some(0),
        "vt" => Some(1),
        "vn" => Some(2),
        _ => None,
    };
    let lines = || bytes.split(|&b| b == b'\n').map(String::from_utf8_lossy);
    let mut total = [0usize; 3];
    for line in lines() {
        if let Some(k) = line.split_whitespace().next().and_then(kind_of) {
            total[k] += 1;
        }
    }
    let mut so_far = [0usize; 3];
    for (n, line) in lines().enumerate() {
        let mut tokens = line.split_whitespace();
        match tokens.next() {
            Some("f") => {}
            Some(tag) => {
                if let Some(k) = kind_of(tag) {
                    so_far[k] += 1;
                }
                continue;
            }
            None => continue,
        }
        for token in tokens {
            for (k, part) in token.split('/').enumerate().take(3) {
                let Ok(x) = part.parse::<i64>() else {
                    continue;
                };
                let ok = if x < 0 {
                    x.unsigned_abs() <= so_far[k] as u64
                } else {
                    x >= 1 && x as u64 <= total[k] as u64
                };
                if !ok {
                    let (count, when) = if x < 0 {
                        (so_far[k], " before this line")
                    } else {
                        (total[k], "")
                    };
                    return Err(MeshError::parse(
                        path,
                        format!("line {}", n + 1),
                        format!(
                            "face index {x} of the {} is out of range ({count} declared{when}; \
                             indices are 1-based, negative ones relative)",
                            KINDS[k]
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

pub(crate) fn from_obj_bytes(bytes: &[u8], scale: f32, path: &Path) -> Result<Mesh, MeshError> {
    check_face_indices(bytes, path)?;
    guard_parser(path, "OBJ", || {
        let dir = path.parent().unwrap_or(Path::new("")).to_path_buf();
        // `..Default::default()` covers fields that tobj's optional features add.
        #[allow(clippy::needless_update)]
        let opts = tobj::LoadOptions {
            triangulate: true,
            single_index: true,
            ignore_points: true,
            ignore_lines: true,
            ..Default::default()
        };
        let mut rd = CountingReader {
            rest: bytes,
            lines: 0,
        };
        let result = tobj::load_obj_buf(&mut rd, &opts, |mtl: &Path| {
            let full = dir.join(mtl);
            let r = tobj::load_mtl(&full);
            if let Err(e) = &r {
                tracing::warn!(
                    "{}: material library {}: {e}; loading without it",
                    path.display(),
                    full.display()
                );
            }
            r
        });
        let (models, materials) = result.map_err(|e| {
            MeshError::parse(path, format!("line {}", rd.lines.max(1)), e.to_string())
        })?;
        let materials = materials.unwrap_or_default();

        let all = |f: &dyn Fn(&tobj::Mesh) -> bool| {
            !models.is_empty() && models.iter().all(|m| f(&m.mesh))
        };
        let has_normals = all(&|m| !m.normals.is_empty() && m.normals.len() == m.positions.len());
        let has_uvs =
            all(&|m| !m.texcoords.is_empty() && m.texcoords.len() / 2 == m.positions.len() / 3);
        let has_colors =
            all(&|m| !m.vertex_color.is_empty() && m.vertex_color.len() == m.positions.len());

        let mut mesh = Mesh::default();
        let mut normals = Vec::new();
        let mut uvs = Vec::new();
        let mut colors = Vec::new();
        let mut used_materials = Vec::new();
        let mut tri_base = 0usize;
        for model in &models {
            let m = &model.mesh;
            let base = mesh.positions.len();
            let nv = m.positions.len() / 3;
            mesh.positions.extend(
                m.positions
                    .chunks_exact(3)
                    .map(|c| Vec3::new(c[0], c[1], c[2])),
            );
            if has_normals {
                normals.extend(
                    m.normals
                        .chunks_exact(3)
                        .map(|c| Vec3::new(c[0], c[1], c[2])),
                );
            }
            if has_uvs {
                uvs.extend(m.texcoords.chunks_exact(2).map(|c| Vec2::new(c[0], c[1])));
            }
            if has_colors {
                let q = |x: f32| (x * 255.0).round().clamp(0.0, 255.0) as u8;
                colors.extend(
                    m.vertex_color
                        .chunks_exact(3)
                        .map(|c| [q(c[0]), q(c[1]), q(c[2])]),
                );
            }
            for (k, t) in m.indices.chunks_exact(3).enumerate() {
                for &i in t {
                    if i as usize >= nv {
                        return Err(MeshError::IndexOutOfRange {
                            path: path.to_path_buf(),
                            face: tri_base + k,
                            index: i as i64,
                            vertex_count: nv,
                        });
                    }
                }
                let off = base as u32;
                mesh.indices.push([t[0] + off, t[1] + off, t[2] + off]);
            }
            tri_base += m.indices.len() / 3;
            if let Some(id) = m.material_id {
                used_materials.push(id);
            }
        }
        mesh.normals = has_normals.then_some(normals);
        mesh.uvs = has_uvs.then_some(uvs);
        mesh.colors = has_colors.then_some(colors);

        let textures: Vec<&str> = used_materials
            .iter()
            .filter_map(|&id| materials.get(id)?.diffuse_texture.as_deref())
            .filter(|t| !t.trim().is_empty())
            .collect();
        if let Some(first) = textures.first() {
            if textures.iter().any(|t| t != first) {
                tracing::warn!(
                    "{}: several diffuse textures; using only {first}",
                    path.display()
                );
            }
            match load_texture(path, &dir.join(first.trim())) {
                Ok(img) => mesh.texture = Some(img),
                Err(e) => tracing::warn!("{e}; loading without a texture"),
            }
        }
        finish_mesh(mesh, scale, path)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const QUAD_OBJ: &str = "\
mtllib quad.mtl
o first
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1
usemtl mat
f 1/1/1 2/2/1 3/3/1 4/4/1
o second
v 0 0 1
v 1 0 1
v 0 1 1
vt 0 0
vt 1 0
vt 0 1
vn 0 0 1
f 5/5/2 6/6/2 7/7/2
";

    #[test]
    fn obj_quad_and_triangle_merge_with_texture() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("quad.obj"), QUAD_OBJ).unwrap();
        std::fs::write(
            d.path().join("quad.mtl"),
            "newmtl mat\nKd 1 1 1\nmap_Kd tex.png\n",
        )
        .unwrap();
        let img =
            image::RgbImage::from_fn(4, 2, |x, y| image::Rgb([x as u8 * 10, y as u8 * 100, 7]));
        img.save(d.path().join("tex.png")).unwrap();
        let m = Mesh::load(&d.path().join("quad.obj"), 0.5).unwrap();
        assert_eq!(m.positions.len(), 7);
        assert_eq!(m.indices.len(), 3, "quad fan-triangulated + one triangle");
        assert_eq!(m.positions[2], Vec3::new(0.5, 0.5, 0.0));
        assert_eq!(m.uvs.as_ref().unwrap()[2], Vec2::new(1.0, 1.0));
        assert_eq!(m.normals.as_ref().unwrap()[6], Vec3::Z);
        assert_eq!(m.texture.as_ref().unwrap(), &img);
        // The second object's indices are offset past the first's 4 vertices.
        assert!(m.indices[2].iter().all(|&i| i >= 4));
        assert!((m.surface_area() - 0.25 - 0.125).abs() < 1e-6);
    }

    #[test]
    fn obj_missing_mtl_is_only_a_warning() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("quad.obj");
        std::fs::write(&p, QUAD_OBJ).unwrap();
        let m = Mesh::load_obj(&p, 1.0).unwrap();
        assert!(m.texture.is_none());
        assert_eq!(m.indices.len(), 3);
    }

    #[test]
    fn obj_malformed_inputs_are_errors() {
        let p = Path::new("bad.obj");
        let bad_num = "v 0 0 0\nv 1 0 0\nv 0 1 zz\nf 1 2 3\n";
        match Mesh::from_obj_bytes(bad_num.as_bytes(), 1.0, p).unwrap_err() {
            MeshError::Parse { location, .. } => assert_eq!(location, "line 3"),
            e => panic!("{e}"),
        }
        let out_of_range = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n";
        assert!(Mesh::from_obj_bytes(out_of_range.as_bytes(), 1.0, p).is_err());
        let no_faces = "v 0 0 0\nv 1 0 0\n";
        assert!(matches!(
            Mesh::from_obj_bytes(no_faces.as_bytes(), 1.0, p),
            Err(MeshError::Empty { .. })
        ));
        assert!(Mesh::from_obj_bytes(b"", 1.0, p).is_err());
        let nan = "v 0 0 0\nv 1 0 0\nv 0 1 nan\nf 1 2 3\n";
        assert!(Mesh::from_obj_bytes(nan.as_bytes(), 1.0, p).is_err());
        // Truncations of a valid file never panic.
        for cut in 0..QUAD_OBJ.len() {
            let _ = Mesh::from_obj_bytes(&QUAD_OBJ.as_bytes()[..cut], 1.0, p);
        }
    }

    /// Face indices outside what the file declares are refused with their line before tobj
    /// sees them (a relative normal index before the first normal made it overflow: the
    /// fuzzer, `fuzz/seeds/obj/relative_index_before_first.obj`). Valid relative and forward
    /// indices still load.
    #[test]
    fn obj_face_indices_out_of_range_name_the_line() {
        let p = Path::new("idx.obj");
        let base = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\n";
        for (face, want) in [
            ("f 1//1 2//1 3//-22\n", "face index -22 of the normals"),
            ("f 1 2 0\n", "face index 0 of the positions"),
            ("f 1 2 4\n", "face index 4 of the positions"),
            ("f 1/1 2/1 3/1\n", "face index 1 of the texture coordinates"),
            ("f 1 2 -4\n", "face index -4 of the positions"),
        ] {
            let text = format!("{base}{face}");
            match Mesh::from_obj_bytes(text.as_bytes(), 1.0, p).unwrap_err() {
                MeshError::Parse {
                    location, message, ..
                } => {
                    assert_eq!(location, "line 5", "{face}");
                    assert!(message.contains(want), "{face}: {message}");
                }
                e => panic!("{face}: {e}"),
            }
        }
        let ok = format!("{base}f -3//1 -2//-1 -1//1\n");
        assert_eq!(
            Mesh::from_obj_bytes(ok.as_bytes(), 1.0, p)
                .unwrap()
                .indices
                .len(),
            1
        );
        // A face before the vertices it names (positive indices count the whole file).
        let forward = "f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n";
        assert!(Mesh::from_obj_bytes(forward.as_bytes(), 1.0, p).is_ok());
    }
}
