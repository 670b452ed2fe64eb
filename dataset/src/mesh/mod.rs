//! Triangle meshes: loading PLY / OBJ / glTF / STL, vertex normals, surface sampling, bounds and
//! the exact diameter. Positions are in metres once loaded (the loader takes the file's unit).

use glam::{Vec2, Vec3};

/// A triangle mesh. Positions in metres, in the model frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, metres.
    pub positions: Vec<Vec3>,
    /// Triangles as indices into `positions`, counter-clockwise seen from outside.
    pub indices: Vec<[u32; 3]>,
    /// Unit vertex normals, if the file has them or they were computed.
    pub normals: Option<Vec<Vec3>>,
    /// Vertex colours, 8-bit sRGB.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Texture coordinates per vertex (u right, v up, as in PLY `texture_u/v` and OBJ `vt`).
    pub uvs: Option<Vec<Vec2>>,
    /// The texture image, if any.
    pub texture: Option<image::RgbImage>,
}
