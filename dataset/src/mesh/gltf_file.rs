//! glTF 2.0 loading (`.gltf` and `.glb`) through the gltf crate: the default scene's triangle
//! primitives, flattened with their node transforms into one mesh.
//!
//! This module must never recurse without bound on a malicious node graph (depth and visit
//! limits), and never panic on a malformed file.

use std::path::Path;

use glam::{Mat3, Mat4, Vec2, Vec3};

use super::{finish_mesh, guard_parser, Mesh, MeshError};

/// Deepest node nesting followed, and most node visits (a DAG can repeat subtrees).
const MAX_DEPTH: usize = 128;
const MAX_VISITS: usize = 1_000_000;

pub(crate) fn load_gltf(path: &Path, scale: f32) -> Result<Mesh, MeshError> {
    guard_parser(path, "glTF", || {
        let bytes = std::fs::read(path).map_err(|e| MeshError::io(path, e))?;
        precheck(&bytes, path, true)?;
        let imported = gltf::import(path).map_err(|e| import_err(path, e))?;
        build(imported, scale, path)
    })
}

pub(crate) fn from_gltf_bytes(bytes: &[u8], scale: f32, path: &Path) -> Result<Mesh, MeshError> {
    guard_parser(path, "glTF", || {
        precheck(bytes, path, false)?;
        let imported = gltf::import_slice(bytes).map_err(|e| import_err(path, e))?;
        build(imported, scale, path)
    })
}

/// What the gltf crate's own checks miss, before its import runs: a primitive whose POSITION
/// accessor does not exist (gltf-json 1.4's validation indexes it unchecked and panics), and,
/// for a file on disk (`files`), a missing external buffer or image, which is named (the
/// import's I/O error would only name the `.gltf`). A document that does not even parse is
/// left to the import, which reports it.
fn precheck(bytes: &[u8], path: &Path, files: bool) -> Result<(), MeshError> {
    // A GLB header whose total length is below the header's own 12 bytes makes gltf 1.4
    // subtract with overflow (a panic where overflow checks are on; found by fuzzing).
    if let Some(len) = bytes
        .strip_prefix(b"glTF")
        .and_then(|b| b.get(4..8))
        .map(|l| u32::from_le_bytes([l[0], l[1], l[2], l[3]]))
    {
        if len < 12 {
            return Err(MeshError::parse(
                path,
                "GLB header",
                format!("total length {len} is shorter than the 12-byte header"),
            ));
        }
    }
    let Ok(g) = gltf::Gltf::from_slice_without_validation(bytes) else {
        return Ok(());
    };
    let root = g.document.into_json();
    let n = root.accessors.len();
    for (i, m) in root.meshes.iter().enumerate() {
        for (j, p) in m.primitives.iter().enumerate() {
            let pos = p
                .attributes
                .get(&gltf::json::validation::Checked::Valid(
                    gltf::json::mesh::Semantic::Positions,
                ))
                .map(|a| a.value());
            if let Some(a) = pos.filter(|&a| a >= n) {
                return Err(MeshError::parse(
                    path,
                    "glTF document",
                    format!(
                        "meshes[{i}].primitives[{j}].attributes.POSITION: accessor {a} does not \
                         exist ({n} accessors)"
                    ),
                ));
            }
        }
    }
    if files {
        let dir = path.parent().unwrap_or(Path::new(""));
        let uris = root.buffers.iter().filter_map(|b| b.uri.as_deref());
        let images = root.images.iter().filter_map(|im| im.uri.as_deref());
        for uri in uris.chain(images) {
            if uri.starts_with("data:") {
                continue;
            }
            let file = dir.join(uri);
            if !file.is_file() {
                return Err(MeshError::io(
                    &file,
                    std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        format!("referenced by {} is missing", path.display()),
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn import_err(path: &Path, e: gltf::Error) -> MeshError {
    match e {
        gltf::Error::Io(io) => MeshError::io(path, io),
        other => MeshError::parse(path, "glTF document", other.to_string()),
    }
}

type Import = (
    gltf::Document,
    Vec<gltf::buffer::Data>,
    Vec<gltf::image::Data>,
);

struct Acc {
    mesh: Mesh,
    normals: Vec<Vec3>,
    uvs: Vec<Vec2>,
    colors: Vec<[u8; 3]>,
    all_normals: bool,
    all_uvs: bool,
    all_colors: bool,
    texture_image: Option<usize>,
    visits: usize,
}

fn build((doc, buffers, images): Import, scale: f32, path: &Path) -> Result<Mesh, MeshError> {
    let scene = doc
        .default_scene()
        .or_else(|| doc.scenes().next())
        .ok_or_else(|| MeshError::Empty {
            path: path.to_path_buf(),
            vertices: 0,
            triangles: 0,
        })?;
    let mut acc = Acc {
        mesh: Mesh::default(),
        normals: Vec::new(),
        uvs: Vec::new(),
        colors: Vec::new(),
        all_normals: true,
        all_uvs: true,
        all_colors: true,
        texture_image: None,
        visits: 0,
    };
    for node in scene.nodes() {
        visit(&node, Mat4::IDENTITY, 0, &buffers, &mut acc, path)?;
    }
    let Acc {
        mut mesh,
        normals,
        uvs,
        colors,
        all_normals,
        all_uvs,
        all_colors,
        texture_image,
        ..
    } = acc;
    let any = !mesh.positions.is_empty();
    mesh.normals = (any && all_normals).then_some(normals);
    mesh.uvs = (any && all_uvs).then_some(uvs);
    mesh.colors = (any && all_colors).then_some(colors);
    if let Some(i) = texture_image {
        let data = images.get(i).ok_or_else(|| {
            MeshError::parse(
                path,
                format!("image {i}"),
                "base-colour texture image is missing",
            )
        })?;
        mesh.texture = Some(to_rgb(data).ok_or_else(|| MeshError::Texture {
            path: path.to_path_buf(),
            texture: format!("<glTF image {i}>").into(),
            message: format!(
                "cannot convert {:?} pixels ({}x{})",
                data.format, data.width, data.height
            ),
        })?);
    }
    finish_mesh(mesh, scale, path)
}

fn visit(
    node: &gltf::Node,
    parent: Mat4,
    depth: usize,
    buffers: &[gltf::buffer::Data],
    acc: &mut Acc,
    path: &Path,
) -> Result<(), MeshError> {
    acc.visits += 1;
    if depth > MAX_DEPTH || acc.visits > MAX_VISITS {
        return Err(MeshError::unsupported(
            path,
            format!("node hierarchy deeper than {MAX_DEPTH} or larger than {MAX_VISITS} visits (a cycle?)"),
        ));
    }
    let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
    if let Some(m) = node.mesh() {
        for prim in m.primitives() {
            add_primitive(&prim, world, m.index(), buffers, acc, path)?;
        }
    }
    for child in node.children() {
        visit(&child, world, depth + 1, buffers, acc, path)?;
    }
    Ok(())
}

fn add_primitive(
    prim: &gltf::Primitive,
    world: Mat4,
    mesh_index: usize,
    buffers: &[gltf::buffer::Data],
    acc: &mut Acc,
    path: &Path,
) -> Result<(), MeshError> {
    let loc = format!("mesh {mesh_index}, primitive {}", prim.index());
    if prim.mode() != gltf::mesh::Mode::Triangles {
        return Err(MeshError::unsupported(
            path,
            format!(
                "{loc}: primitive mode {:?} (only TRIANGLES is supported)",
                prim.mode()
            ),
        ));
    }
    check_accessor_types(prim, &loc, path)?;
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let positions: Vec<Vec3> = reader
        .read_positions()
        .ok_or_else(|| MeshError::unsupported(path, format!("{loc}: no POSITION attribute")))?
        .map(Vec3::from)
        .collect();
    let n = positions.len();
    let base = acc.mesh.positions.len();
    let indices: Vec<u32> = match reader.read_indices() {
        Some(ix) => ix.into_u32().collect(),
        None => (0..n as u32).collect(),
    };
    if !indices.len().is_multiple_of(3) {
        return Err(MeshError::parse(
            path,
            loc,
            format!("{} indices is not a multiple of 3", indices.len()),
        ));
    }
    let flip = Mat3::from_mat4(world).determinant() < 0.0;
    let first_tri = acc.mesh.indices.len();
    for (k, t) in indices.chunks_exact(3).enumerate() {
        for &i in t {
            if i as usize >= n {
                return Err(MeshError::IndexOutOfRange {
                    path: path.to_path_buf(),
                    face: first_tri + k,
                    index: i as i64,
                    vertex_count: n,
                });
            }
        }
        let b = base as u32;
        acc.mesh.indices.push(if flip {
            [t[0] + b, t[2] + b, t[1] + b]
        } else {
            [t[0] + b, t[1] + b, t[2] + b]
        });
    }
    acc.mesh
        .positions
        .extend(positions.iter().map(|&p| world.transform_point3(p)));

    let normal_m = Mat3::from_mat4(world).inverse().transpose();
    match reader.read_normals() {
        Some(it) if acc.all_normals => {
            let ns: Vec<Vec3> = it
                .map(|v| (normal_m * Vec3::from(v)).normalize_or_zero())
                .collect();
            if ns.len() == n {
                acc.normals.extend(ns);
            } else {
                acc.all_normals = false;
            }
        }
        _ => acc.all_normals = false,
    }
    match reader.read_tex_coords(0) {
        Some(it) if acc.all_uvs => {
            let uv: Vec<Vec2> = it.into_f32().map(|[u, v]| Vec2::new(u, 1.0 - v)).collect();
            if uv.len() == n {
                acc.uvs.extend(uv);
            } else {
                acc.all_uvs = false;
            }
        }
        _ => acc.all_uvs = false,
    }
    match reader.read_colors(0) {
        Some(it) if acc.all_colors => {
            let c: Vec<[u8; 3]> = it.into_rgb_u8().collect();
            if c.len() == n {
                acc.colors.extend(c);
            } else {
                acc.all_colors = false;
            }
        }
        _ => acc.all_colors = false,
    }
    if acc.texture_image.is_none() {
        if let Some(info) = prim
            .material()
            .pbr_metallic_roughness()
            .base_color_texture()
        {
            acc.texture_image = Some(info.texture().source().index());
        }
    }
    Ok(())
}

/// Converts decoded glTF image data (any of its formats) to 8-bit RGB.
fn to_rgb(d: &gltf::image::Data) -> Option<image::RgbImage> {
    use gltf::image::Format as F;
    use image::DynamicImage as D;
    let (w, h) = (d.width, d.height);
    let px = d.pixels.clone();
    let u16s = || -> Vec<u16> {
        d.pixels
            .chunks_exact(2)
            .map(|c| u16::from_ne_bytes([c[0], c[1]]))
            .collect()
    };
    let f32s = || -> Vec<f32> {
        d.pixels
            .chunks_exact(4)
            .map(|c| f32::from_ne_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let img = match d.format {
        F::R8 => D::ImageLuma8(image::ImageBuffer::from_raw(w, h, px)?),
        F::R8G8 => D::ImageLumaA8(image::ImageBuffer::from_raw(w, h, px)?),
        F::R8G8B8 => D::ImageRgb8(image::ImageBuffer::from_raw(w, h, px)?),
        F::R8G8B8A8 => D::ImageRgba8(image::ImageBuffer::from_raw(w, h, px)?),
        F::R16 => D::ImageLuma16(image::ImageBuffer::from_raw(w, h, u16s())?),
        F::R16G16 => D::ImageLumaA16(image::ImageBuffer::from_raw(w, h, u16s())?),
        F::R16G16B16 => D::ImageRgb16(image::ImageBuffer::from_raw(w, h, u16s())?),
        F::R16G16B16A16 => D::ImageRgba16(image::ImageBuffer::from_raw(w, h, u16s())?),
        F::R32G32B32FLOAT => D::ImageRgb32F(image::ImageBuffer::from_raw(w, h, f32s())?),
        F::R32G32B32A32FLOAT => D::ImageRgba32F(image::ImageBuffer::from_raw(w, h, f32s())?),
    };
    Some(img.to_rgb8())
}

/// The accessor types the glTF 2.0 specification allows for what is read here (mesh
/// primitive attributes and indices): POSITION and NORMAL a float VEC3, TEXCOORD_0 a VEC2 of
/// float or normalised unsigned byte or short, COLOR_0 a VEC3 or VEC4 of the same, indices a
/// SCALAR of unsigned byte, short or int. The gltf crate's readers assume them (an index
/// accessor of another component type reaches an `unreachable!`, a VEC3 TEXCOORD a debug
/// assertion, or is read with the wrong size in release; found by the fuzzer) and its
/// validation does not check all of them, so another type is refused here, naming the
/// accessor.
fn check_accessor_types(
    prim: &gltf::Primitive<'_>,
    loc: &str,
    path: &Path,
) -> Result<(), MeshError> {
    use gltf::accessor::{DataType as T, Dimensions as D};
    use gltf::Semantic;
    const COLOUR_TYPES: &[T] = &[T::F32, T::U8, T::U16];
    type Check<'a> = (
        Option<gltf::Accessor<'a>>,
        &'static str,
        &'static [D],
        &'static [T],
    );
    let checks: [Check<'_>; 5] = [
        (
            prim.get(&Semantic::Positions),
            "POSITION",
            &[D::Vec3],
            &[T::F32],
        ),
        (
            prim.get(&Semantic::Normals),
            "NORMAL",
            &[D::Vec3],
            &[T::F32],
        ),
        (
            prim.get(&Semantic::TexCoords(0)),
            "TEXCOORD_0",
            &[D::Vec2],
            COLOUR_TYPES,
        ),
        (
            prim.get(&Semantic::Colors(0)),
            "COLOR_0",
            &[D::Vec3, D::Vec4],
            COLOUR_TYPES,
        ),
        (
            prim.indices(),
            "indices",
            &[D::Scalar],
            &[T::U8, T::U16, T::U32],
        ),
    ];
    for (accessor, what, dims, types) in checks {
        let Some(a) = accessor else { continue };
        // glTF: count ≥ 1, and a buffer view's byteStride holds at least one element (the
        // crate's reader computes `count - 1` and assumes the stride: found by the fuzzer).
        let stride = a.view().and_then(|v| v.stride());
        if a.count() == 0 || stride.is_some_and(|st| st < a.size()) {
            return Err(MeshError::parse(
                path,
                loc,
                format!(
                    "{what} accessor {}: count {} and byteStride {stride:?} for {}-byte elements; \
                     glTF requires count >= 1 and a stride of at least one element",
                    a.index(),
                    a.count(),
                    a.size()
                ),
            ));
        }
        if !dims.contains(&a.dimensions()) || !types.contains(&a.data_type()) {
            return Err(MeshError::parse(
                path,
                loc,
                format!(
                    "{what} accessor {} is {:?} {:?}; glTF allows {:?} of {:?}",
                    a.index(),
                    a.data_type(),
                    a.dimensions(),
                    dims,
                    types
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A glTF JSON with one embedded (data-URI) buffer holding a triangle's positions, normals,
    /// uvs and u16 indices, placed under a node with a translation and a 2x scale.
    fn triangle_gltf(mode: u32, extra_node_scale: f32) -> String {
        let pos: [f32; 9] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let nrm: [f32; 9] = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
        let uv: [f32; 6] = [0.0, 0.0, 1.0, 0.0, 0.0, 0.25];
        let idx: [u16; 4] = [0, 1, 2, 0]; // 3 indices + padding
        let mut bytes = Vec::new();
        for x in pos.iter().chain(&nrm).chain(&uv) {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
        for i in idx {
            bytes.extend_from_slice(&i.to_le_bytes());
        }
        let b64 = base64_encode(&bytes);
        format!(
            r#"{{
  "asset": {{"version": "2.0"}},
  "scene": 0,
  "scenes": [{{"nodes": [0]}}],
  "nodes": [{{"translation": [1, 2, 3], "children": [1]}}, {{"scale": [2, 2, {extra_node_scale}], "mesh": 0}}],
  "meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2}}, "indices": 3, "mode": {mode}}}]}}],
  "buffers": [{{"byteLength": {len}, "uri": "data:application/octet-stream;base64,{b64}"}}],
  "bufferViews": [
    {{"buffer": 0, "byteOffset": 0, "byteLength": 36}},
    {{"buffer": 0, "byteOffset": 36, "byteLength": 36}},
    {{"buffer": 0, "byteOffset": 72, "byteLength": 24}},
    {{"buffer": 0, "byteOffset": 96, "byteLength": 6}}
  ],
  "accessors": [
    {{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]}},
    {{"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"}},
    {{"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC2"}},
    {{"bufferView": 3, "componentType": 5123, "count": 3, "type": "SCALAR"}}
  ]
}}"#,
            len = bytes.len()
        )
    }

    fn base64_encode(b: &[u8]) -> String {
        const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut s = String::new();
        for c in b.chunks(3) {
            let n = (c[0] as u32) << 16
                | (*c.get(1).unwrap_or(&0) as u32) << 8
                | *c.get(2).unwrap_or(&0) as u32;
            for k in 0..4 {
                if k <= c.len() {
                    s.push(T[(n >> (18 - 6 * k) & 63) as usize] as char);
                } else {
                    s.push('=');
                }
            }
        }
        s
    }

    #[test]
    fn gltf_triangle_with_node_transforms() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("tri.GLTF");
        std::fs::write(&p, triangle_gltf(4, 2.0)).unwrap();
        let m = Mesh::load(&p, 0.5).unwrap();
        assert_eq!(m.indices, vec![[0, 1, 2]]);
        // (world = T(1,2,3) * S(2)) then scale 0.5 to metres.
        assert_eq!(m.positions[0], Vec3::new(0.5, 1.0, 1.5));
        assert_eq!(m.positions[1], Vec3::new(1.5, 1.0, 1.5));
        assert_eq!(m.positions[2], Vec3::new(0.5, 2.0, 1.5));
        assert_eq!(m.normals.as_ref().unwrap()[1], Vec3::Z);
        assert_eq!(
            m.uvs.as_ref().unwrap()[2],
            Vec2::new(0.0, 0.75),
            "v flipped up"
        );
        assert!(m.colors.is_none() && m.texture.is_none());
    }

    #[test]
    fn gltf_mirroring_transform_flips_winding() {
        let m = Mesh::from_gltf_bytes(triangle_gltf(4, -2.0).as_bytes(), 1.0, Path::new("m.gltf"))
            .unwrap();
        assert_eq!(m.indices, vec![[0, 2, 1]]);
        // The inverse transpose of diag(2,2,-2) maps +z normals to -z.
        assert!((m.normals.as_ref().unwrap()[0] - -Vec3::Z).length() < 1e-6);
    }

    #[test]
    fn gltf_non_triangle_mode_and_garbage_are_errors() {
        let e = Mesh::from_gltf_bytes(triangle_gltf(1, 2.0).as_bytes(), 1.0, Path::new("l.gltf"))
            .unwrap_err();
        assert!(matches!(e, MeshError::Unsupported { .. }), "{e}");
        let good = triangle_gltf(4, 2.0);
        for cut in (0..good.len()).step_by(7) {
            assert!(
                Mesh::from_gltf_bytes(&good.as_bytes()[..cut], 1.0, Path::new("t.gltf")).is_err()
            );
        }
        assert!(Mesh::from_gltf_bytes(b"glTF\x02\0\0\0garbage", 1.0, Path::new("g.glb")).is_err());
    }

    /// Inputs that made the gltf crate panic (found by the catalogue test and the fuzzer).
    #[test]
    fn gltf_inputs_that_made_the_parser_panic_are_errors() {
        // A POSITION accessor that does not exist (gltf-json indexes it unchecked).
        let bad = triangle_gltf(4, 2.0).replace("\"POSITION\": 0", "\"POSITION\": 7");
        let e = Mesh::from_gltf_bytes(bad.as_bytes(), 1.0, Path::new("a.gltf")).unwrap_err();
        assert!(e.to_string().contains("accessor 7 does not exist"), "{e}");
        // A GLB whose header gives a total length below 12 bytes (overflowing subtraction).
        let mut glb = b"glTF\x02\0\0\0\0\0\0\0".to_vec();
        glb.extend_from_slice(b"\xe4\x03\0\0JSON{}");
        let e = Mesh::from_gltf_bytes(&glb, 1.0, Path::new("b.glb")).unwrap_err();
        assert!(e.to_string().contains("total length 0"), "{e}");
        // Indices through a float VEC2 accessor (the fuzzer, 2026-12-25: `unreachable!` in the
        // gltf crate's index reader; `fuzz/seeds/gltf/indices_float_vec2.gltf`), and a POSITION
        // accessor that is not a float VEC3 (refused by the crate's validation).
        let bad = triangle_gltf(4, 2.0).replace("\"indices\": 3", "\"indices\": 2");
        let e = Mesh::from_gltf_bytes(bad.as_bytes(), 1.0, Path::new("c.gltf")).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("c.gltf") && msg.contains("indices accessor 2 is F32 Vec2"),
            "{msg}"
        );
        // Texture coordinates through a VEC3 accessor (the fuzzer: a debug assertion in the
        // crate's reader, a misread in release; `fuzz/seeds/gltf/texcoord_vec3.gltf`).
        let bad = triangle_gltf(4, 2.0).replace("\"TEXCOORD_0\": 2", "\"TEXCOORD_0\": 1");
        let e = Mesh::from_gltf_bytes(bad.as_bytes(), 1.0, Path::new("t.gltf")).unwrap_err();
        assert!(
            e.to_string().contains("TEXCOORD_0 accessor 1 is F32 Vec3"),
            "{e}"
        );
        // An accessor of count 0 (the fuzzer: `count - 1` overflowed in the crate's reader;
        // `fuzz/seeds/gltf/normal_count_0.gltf`).
        let bad = triangle_gltf(4, 2.0).replace(
            "{\"bufferView\": 1, \"componentType\": 5126, \"count\": 3,",
            "{\"bufferView\": 1, \"componentType\": 5126, \"count\": 0,",
        );
        assert_ne!(bad, triangle_gltf(4, 2.0));
        let e = Mesh::from_gltf_bytes(bad.as_bytes(), 1.0, Path::new("n.gltf")).unwrap_err();
        assert!(e.to_string().contains("NORMAL accessor 1: count 0"), "{e}");
        // (with the min and max that glTF validation asks of a POSITION accessor)
        let bad = triangle_gltf(4, 2.0)
            .replace("\"POSITION\": 0", "\"POSITION\": 2")
            .replace(
                "\"type\": \"VEC2\"}",
                "\"type\": \"VEC2\", \"min\": [0, 0], \"max\": [1, 1]}",
            );
        let e = Mesh::from_gltf_bytes(bad.as_bytes(), 1.0, Path::new("d.gltf")).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("d.gltf") && msg.contains("POSITION"), "{msg}");
    }
}
