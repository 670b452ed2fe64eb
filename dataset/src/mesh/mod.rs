//! Triangle meshes: loading PLY / OBJ / glTF / STL, writing binary PLY, vertex normals, surface
//! sampling, bounds and the exact diameter. Positions are in metres once loaded: every loader
//! takes `scale`, the number of metres per file unit (BOP models are in mm: `scale = 1e-3`).
//!
//! This module must never panic on the content of a file: every loader returns a typed
//! [`MeshError`] naming the file and, where the format allows it, the element, property, line,
//! face or vertex at fault. Every mesh a loader returns has passed [`Mesh::validate`] and has at
//! least one vertex and one triangle. It must never silently change units: the only unit
//! conversion is the explicit `scale`.

use std::path::{Path, PathBuf};

use glam::{Vec2, Vec3};

use crate::pose::Pose32;

mod diameter;
mod gltf_file;
mod obj;
mod ply;
mod sample;
mod stl;

pub use sample::SurfaceSample;

/// Errors of mesh loading, writing and validation. Every variant names the file (`path`; an
/// in-memory mesh that was never a file shows as `<in-memory mesh>`).
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file (or a file it refers to) could not be read or written.
    #[error("{}: I/O error: {source}", path.display())]
    Io {
        /// The file being read or written.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is malformed.
    #[error("{}: parse error at {location}: {message}", path.display())]
    Parse {
        /// The mesh file.
        path: PathBuf,
        /// Where: a PLY element/property (`element 'vertex' #12, property 'z'`), an OBJ line
        /// (`line 17`), or the part of the format (`header`, `glTF document`).
        location: String,
        /// What is wrong.
        message: String,
    },
    /// The file is well formed but uses something this loader cannot turn into a triangle mesh
    /// (a face with fewer than 3 vertices, no x/y/z, a non-triangle glTF primitive, an unknown
    /// extension...).
    #[error("{}: unsupported: {what}", path.display())]
    Unsupported {
        /// The mesh file.
        path: PathBuf,
        /// What is unsupported.
        what: String,
    },
    /// A face refers to a vertex that does not exist.
    #[error("{}: face {face} refers to vertex {index}, but there are {vertex_count} vertices", path.display())]
    IndexOutOfRange {
        /// The mesh file.
        path: PathBuf,
        /// The face, numbered as in the file (for PLY the face element index, before
        /// triangulation; for the other formats the triangle index after triangulation).
        face: usize,
        /// The offending index as written in the file.
        index: i64,
        /// The number of vertices.
        vertex_count: usize,
    },
    /// A vertex position is NaN or infinite (after scaling to metres).
    #[error("{}: vertex {vertex} has a non-finite coordinate", path.display())]
    NonFinite {
        /// The mesh file.
        path: PathBuf,
        /// The vertex index.
        vertex: usize,
    },
    /// A per-vertex attribute does not have one entry per vertex.
    #[error("{}: attribute '{attribute}' has {len} entries for {vertex_count} vertices", path.display())]
    AttributeLength {
        /// The mesh file.
        path: PathBuf,
        /// "normals", "colors" or "uvs".
        attribute: &'static str,
        /// Its length.
        len: usize,
        /// The number of vertices.
        vertex_count: usize,
    },
    /// The mesh has no vertices or no triangles.
    #[error("{}: empty mesh ({vertices} vertices, {triangles} triangles)", path.display())]
    Empty {
        /// The mesh file.
        path: PathBuf,
        /// Vertex count.
        vertices: usize,
        /// Triangle count.
        triangles: usize,
    },
    /// A texture image the mesh refers to is missing or cannot be decoded.
    #[error("{}: texture {}: {message}", path.display(), texture.display())]
    Texture {
        /// The mesh file.
        path: PathBuf,
        /// The texture file (resolved against the mesh's folder).
        texture: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// The name used in errors about a mesh that has no file.
pub(crate) fn in_memory_name() -> PathBuf {
    PathBuf::from("<in-memory mesh>")
}

impl MeshError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        MeshError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub(crate) fn parse(
        path: &Path,
        location: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        MeshError::Parse {
            path: path.to_path_buf(),
            location: location.into(),
            message: message.into(),
        }
    }

    pub(crate) fn unsupported(path: &Path, what: impl Into<String>) -> Self {
        MeshError::Unsupported {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }
}

/// Runs a third-party parser, turning a panic inside it into a [`MeshError::Parse`] so that a
/// malformed file can never take the process down. (Under a fuzzer, whose panic hook aborts,
/// such panics are still reported.)
pub(crate) fn guard_parser<T>(
    path: &Path,
    what: &str,
    f: impl FnOnce() -> Result<T, MeshError>,
) -> Result<T, MeshError> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(_) => Err(MeshError::parse(
            path,
            what,
            "the parser panicked on this input",
        )),
    }
}

/// Loads a texture image (any format the `image` crate is built for) as 8-bit RGB.
pub(crate) fn load_texture(mesh_path: &Path, texture: &Path) -> Result<image::RgbImage, MeshError> {
    let bytes = std::fs::read(texture).map_err(|e| MeshError::Texture {
        path: mesh_path.to_path_buf(),
        texture: texture.to_path_buf(),
        message: e.to_string(),
    })?;
    let img = image::load_from_memory(&bytes).map_err(|e| MeshError::Texture {
        path: mesh_path.to_path_buf(),
        texture: texture.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(img.to_rgb8())
}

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

impl Mesh {
    /// Loads a mesh, choosing the loader from the extension (case-insensitive): `.ply`, `.obj`,
    /// `.gltf`, `.glb`, `.stl`. `scale` is metres per file unit (`1e-3` for BOP models in mm).
    ///
    /// ```
    /// use bico_dataset::Mesh;
    ///
    /// // One triangle in millimetres, as BOP models are, written as an ASCII PLY.
    /// let dir = std::env::temp_dir().join(format!("bico-mesh-doc-{}", std::process::id()));
    /// std::fs::create_dir_all(&dir)?;
    /// let path = dir.join("obj_000001.ply");
    /// std::fs::write(
    ///     &path,
    ///     "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
    ///      property float z\nelement face 1\nproperty list uchar int vertex_indices\n\
    ///      end_header\n0 0 0\n100 0 0\n0 100 0\n3 0 1 2\n",
    /// )?;
    /// let mesh = Mesh::load(&path, 1e-3)?; // 1e-3 m per file unit: 100 mm is 0.1 m
    /// assert_eq!(mesh.indices, vec![[0, 1, 2]]);
    /// assert!((mesh.positions[1].x - 0.1).abs() < 1e-6);
    /// std::fs::remove_dir_all(&dir)?;
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn load(path: &Path, scale: f32) -> Result<Mesh, MeshError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "ply" => Self::load_ply(path, scale),
            "obj" => Self::load_obj(path, scale),
            "gltf" | "glb" => Self::load_gltf(path, scale),
            "stl" => Self::load_stl(path, scale),
            _ => Err(MeshError::unsupported(
                path,
                format!("unknown mesh extension '{ext}' (expected ply, obj, gltf, glb or stl)"),
            )),
        }
    }

    /// Loads a PLY file (ASCII or binary little/big endian). `scale` is metres per file unit.
    ///
    /// Reads vertex `x y z` (any scalar type), optional `nx ny nz`, `red green blue` (alpha is
    /// ignored; integer colours are clamped to 0..=255, float colours are read as 0..1),
    /// `texture_u texture_v` (or `s t`, `u v`, `texture_s texture_t`), faces from
    /// `vertex_indices` or `vertex_index` with any integer count/item type, and per-face
    /// `texcoord` lists. Polygons are fan-triangulated (`v0 vi vi+1`). Per-face texture
    /// coordinates are turned into per-vertex ones by giving each vertex the first uv it is
    /// used with and splitting a copy of the vertex for each further distinct uv. A
    /// `comment TextureFile name.png` loads that texture relative to the PLY's folder; a missing
    /// texture is an error naming it. Normals that are zero or non-finite are replaced by the
    /// area-weighted normal of the adjacent faces.
    ///
    /// Binary files are read by a direct byte reader (ply-rs-bw parses the header); ASCII files
    /// go through ply-rs-bw's element parser.
    pub fn load_ply(path: &Path, scale: f32) -> Result<Mesh, MeshError> {
        let bytes = std::fs::read(path).map_err(|e| MeshError::io(path, e))?;
        Self::from_ply_bytes(&bytes, scale, path)
    }

    /// Parses a PLY file held in memory; see [`Mesh::load_ply`]. `name_for_errors` names the file
    /// in errors, and a `TextureFile` comment is resolved against its folder.
    pub fn from_ply_bytes(
        bytes: &[u8],
        scale: f32,
        name_for_errors: &Path,
    ) -> Result<Mesh, MeshError> {
        ply::from_ply_bytes(bytes, scale, name_for_errors, ply::PlyPath::Auto)
    }

    /// As [`Mesh::from_ply_bytes`] but always through ply-rs-bw's generic element parser, also
    /// for binary files. For benchmarks and cross-checks of the fast binary reader.
    #[doc(hidden)]
    pub fn from_ply_bytes_generic(
        bytes: &[u8],
        scale: f32,
        name_for_errors: &Path,
    ) -> Result<Mesh, MeshError> {
        ply::from_ply_bytes(bytes, scale, name_for_errors, ply::PlyPath::Generic)
    }

    /// Loads a Wavefront OBJ with tobj: polygons triangulated, one index for all attributes (a
    /// vertex is split where its normal or uv differ between faces), all objects/groups merged
    /// into one mesh. Normals, uvs and vertex colours are kept only if every object has them.
    /// The MTL `map_Kd` of the first material used that has one is loaded as the texture,
    /// relative to the OBJ's folder. A missing MTL file or texture image is only a tracing
    /// warning (the mesh loads without a texture). `scale` is metres per file unit.
    pub fn load_obj(path: &Path, scale: f32) -> Result<Mesh, MeshError> {
        let bytes = std::fs::read(path).map_err(|e| MeshError::io(path, e))?;
        obj::from_obj_bytes(&bytes, scale, path)
    }

    /// Parses an OBJ held in memory; see [`Mesh::load_obj`]. `mtllib` and textures are resolved
    /// against the folder of `name_for_errors`.
    pub fn from_obj_bytes(
        bytes: &[u8],
        scale: f32,
        name_for_errors: &Path,
    ) -> Result<Mesh, MeshError> {
        obj::from_obj_bytes(bytes, scale, name_for_errors)
    }

    /// Loads a glTF 2.0 file (`.gltf` with embedded or relative-file buffers, or `.glb`). All
    /// mesh primitives of the default scene (the first scene if none is marked default) are
    /// merged, each with its node's world transform applied (normals by the inverse
    /// transpose; winding flipped under a mirroring transform). Reads POSITION, NORMAL,
    /// TEXCOORD_0 (v flipped to point up: `v = 1 - v_gltf`), COLOR_0 (as 8-bit RGB) and the
    /// base-colour texture of the first primitive material that has one. An attribute is kept
    /// only if every primitive has it. Only the TRIANGLES mode is supported; any other
    /// primitive mode is an error. `scale` is metres per file unit (glTF is metres: 1.0).
    pub fn load_gltf(path: &Path, scale: f32) -> Result<Mesh, MeshError> {
        gltf_file::load_gltf(path, scale)
    }

    /// Parses a `.glb` or a self-contained `.gltf` (data-URI buffers) held in memory; see
    /// [`Mesh::load_gltf`].
    pub fn from_gltf_bytes(
        bytes: &[u8],
        scale: f32,
        name_for_errors: &Path,
    ) -> Result<Mesh, MeshError> {
        gltf_file::from_gltf_bytes(bytes, scale, name_for_errors)
    }

    /// Loads an STL file (binary or ASCII) with stl_io; vertices with bit-identical positions are
    /// merged. The facet normals are not kept (call [`Mesh::ensure_normals`]). `scale` is metres
    /// per file unit.
    pub fn load_stl(path: &Path, scale: f32) -> Result<Mesh, MeshError> {
        let bytes = std::fs::read(path).map_err(|e| MeshError::io(path, e))?;
        stl::from_stl_bytes(&bytes, scale, path)
    }

    /// Parses an STL held in memory; see [`Mesh::load_stl`].
    pub fn from_stl_bytes(
        bytes: &[u8],
        scale: f32,
        name_for_errors: &Path,
    ) -> Result<Mesh, MeshError> {
        stl::from_stl_bytes(bytes, scale, name_for_errors)
    }

    /// Writes the mesh as a binary little-endian PLY, atomically. `scale_out` is metres per
    /// file unit, as for the loaders: `write_ply(p, 1e-3)` writes millimetres, and
    /// `load_ply(p, 1e-3)` reads them back. Vertices: `x y z` float, then `nx ny nz`,
    /// `red green blue` (uchar) and `texture_u texture_v` when present; faces:
    /// `property list uchar int vertex_indices` (the BOP layout). A texture is written as a PNG
    /// beside the PLY (same stem, `.png`) and referenced by `comment TextureFile`.
    pub fn write_ply(&self, path: &Path, scale_out: f32) -> Result<(), MeshError> {
        ply::write_ply(self, path, scale_out)
    }

    /// Recomputes unit vertex normals: the sum of the (area-weighted, unnormalised) normals of
    /// the adjacent faces, normalised. A vertex with no adjacent face of non-zero area (or whose
    /// face normals cancel) gets `+z`.
    pub fn compute_vertex_normals(&mut self) {
        self.normals = Some(area_weighted_normals(&self.positions, &self.indices));
    }

    /// Computes vertex normals only if the mesh has none.
    pub fn ensure_normals(&mut self) {
        if self.normals.is_none() {
            self.compute_vertex_normals();
        }
    }

    /// Axis-aligned bounds `(min, max)` of the vertices, metres. An empty mesh gives
    /// `(Vec3::ZERO, Vec3::ZERO)`.
    pub fn aabb(&self) -> (Vec3, Vec3) {
        if self.positions.is_empty() {
            return (Vec3::ZERO, Vec3::ZERO);
        }
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for &p in &self.positions {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        (lo, hi)
    }

    /// The exact maximum vertex-to-vertex distance (the BOP `diameter`), metres. 0 for fewer
    /// than two vertices. Computed in f64 and exact (no sampling, no hull approximation): see
    /// the `diameter` submodule for the pruning scheme; near-spherical clouds, where every
    /// vertex has an almost-antipodal partner, are the slow case.
    pub fn diameter(&self) -> f32 {
        diameter::diameter(&self.positions) as f32
    }

    /// Total triangle area, square metres (f64 accumulation).
    pub fn surface_area(&self) -> f64 {
        self.indices
            .iter()
            .map(|t| triangle_area_f64(&self.positions, t))
            .sum()
    }

    /// `n` points sampled uniformly on the surface (triangles chosen with probability ∝ area,
    /// uniform barycentric coordinates). The normal is the interpolated vertex normal when the
    /// mesh has normals (the face normal where the interpolation cancels), else the face normal;
    /// always unit length. Deterministic for a seed (ChaCha8). An empty mesh, or one whose
    /// total area is zero, returns an empty vector. Indices must be in range (as in every
    /// loaded mesh).
    pub fn sample_surface(&self, n: usize, seed: u64) -> Vec<SurfaceSample> {
        sample::sample_surface(self, n, seed)
    }

    /// Applies `pose` to positions (`R p + t`) and normals (`R n`, renormalised).
    pub fn transform(&mut self, pose: &Pose32) {
        for p in &mut self.positions {
            *p = pose.apply(*p);
        }
        if let Some(ns) = &mut self.normals {
            for n in ns {
                *n = (pose.r * *n).normalize_or(Vec3::Z);
            }
        }
    }

    /// Checks the invariants every loader guarantees: at least one vertex and one triangle,
    /// every index in range, every position finite, and `normals`/`colors`/`uvs` (when present)
    /// one entry per vertex. Errors name `<in-memory mesh>`; see [`Mesh::validate_named`].
    pub fn validate(&self) -> Result<(), MeshError> {
        self.validate_named(&in_memory_name())
    }

    /// [`Mesh::validate`], with errors naming `path`.
    pub fn validate_named(&self, path: &Path) -> Result<(), MeshError> {
        let nv = self.positions.len();
        if nv == 0 || self.indices.is_empty() {
            return Err(MeshError::Empty {
                path: path.to_path_buf(),
                vertices: nv,
                triangles: self.indices.len(),
            });
        }
        if let Some(i) = self.positions.iter().position(|p| !p.is_finite()) {
            return Err(MeshError::NonFinite {
                path: path.to_path_buf(),
                vertex: i,
            });
        }
        for (f, tri) in self.indices.iter().enumerate() {
            for &i in tri {
                if i as usize >= nv {
                    return Err(MeshError::IndexOutOfRange {
                        path: path.to_path_buf(),
                        face: f,
                        index: i as i64,
                        vertex_count: nv,
                    });
                }
            }
        }
        let check = |attribute: &'static str, len: Option<usize>| match len {
            Some(len) if len != nv => Err(MeshError::AttributeLength {
                path: path.to_path_buf(),
                attribute,
                len,
                vertex_count: nv,
            }),
            _ => Ok(()),
        };
        check("normals", self.normals.as_ref().map(Vec::len))?;
        check("colors", self.colors.as_ref().map(Vec::len))?;
        check("uvs", self.uvs.as_ref().map(Vec::len))?;
        Ok(())
    }
}

/// Twice-area-weighted vertex normals (the cross product of two edges is area-weighted by
/// construction), normalised; `+z` where the sum vanishes. Accumulated in f64.
pub(crate) fn area_weighted_normals(positions: &[Vec3], indices: &[[u32; 3]]) -> Vec<Vec3> {
    let mut acc = vec![glam::DVec3::ZERO; positions.len()];
    for t in indices {
        let (Some(a), Some(b), Some(c)) = (
            positions.get(t[0] as usize),
            positions.get(t[1] as usize),
            positions.get(t[2] as usize),
        ) else {
            continue;
        };
        let n = (b.as_dvec3() - a.as_dvec3()).cross(c.as_dvec3() - a.as_dvec3());
        for &i in t {
            acc[i as usize] += n;
        }
    }
    acc.into_iter()
        .map(|n| {
            let len = n.length();
            if len > 0.0 && len.is_finite() {
                (n / len).as_vec3()
            } else {
                Vec3::Z
            }
        })
        .collect()
}

/// Area of one triangle in f64 (0 for an out-of-range index).
pub(crate) fn triangle_area_f64(positions: &[Vec3], t: &[u32; 3]) -> f64 {
    let (Some(a), Some(b), Some(c)) = (
        positions.get(t[0] as usize),
        positions.get(t[1] as usize),
        positions.get(t[2] as usize),
    ) else {
        return 0.0;
    };
    0.5 * (b.as_dvec3() - a.as_dvec3())
        .cross(c.as_dvec3() - a.as_dvec3())
        .length()
}

/// Builds the final mesh from positions in file units: scales to metres, checks finiteness,
/// and validates. Shared by the loaders.
pub(crate) fn finish_mesh(mut mesh: Mesh, scale: f32, path: &Path) -> Result<Mesh, MeshError> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(MeshError::unsupported(
            path,
            format!("scale must be finite and positive, got {scale}"),
        ));
    }
    if scale != 1.0 {
        for p in &mut mesh.positions {
            *p *= scale;
        }
    }
    // Normals: unit length; zero or non-finite ones are replaced by area-weighted face normals.
    if let Some(ns) = &mut mesh.normals {
        let mut bad = false;
        for n in ns.iter_mut() {
            let len = n.length();
            if len.is_finite() && len > 0.0 {
                // Already-unit normals stay bit-identical (so write/load round-trips exactly).
                if (len - 1.0).abs() > 1e-6 {
                    *n /= len;
                }
            } else {
                bad = true;
                *n = Vec3::ZERO;
            }
        }
        if bad {
            let computed = area_weighted_normals(&mesh.positions, &mesh.indices);
            for (n, c) in ns.iter_mut().zip(computed) {
                if *n == Vec3::ZERO {
                    *n = c;
                }
            }
        }
    }
    mesh.validate_named(path)?;
    Ok(mesh)
}

#[cfg(test)]
pub(crate) mod test_util {
    use super::*;

    /// A unit cube [0,1]^3 with 8 shared vertices and 12 outward CCW triangles.
    pub fn unit_cube() -> Mesh {
        let positions = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(1.0, 0.0, 1.0),
            Vec3::new(1.0, 1.0, 1.0),
            Vec3::new(0.0, 1.0, 1.0),
        ];
        let indices = vec![
            [0, 2, 1],
            [0, 3, 2], // z = 0, normal -z
            [4, 5, 6],
            [4, 6, 7], // z = 1, +z
            [0, 1, 5],
            [0, 5, 4], // y = 0, -y
            [3, 7, 6],
            [3, 6, 2], // y = 1, +y
            [0, 4, 7],
            [0, 7, 3], // x = 0, -x
            [1, 2, 6],
            [1, 6, 5], // x = 1, +x
        ];
        Mesh {
            positions,
            indices,
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::test_util::unit_cube;
    use super::*;
    use glam::Mat3;

    #[test]
    fn cube_normals_point_outward_along_diagonals() {
        let mut m = unit_cube();
        m.compute_vertex_normals();
        let ns = m.normals.as_ref().unwrap();
        let centre = Vec3::splat(0.5);
        for (p, n) in m.positions.iter().zip(ns) {
            assert!((n.length() - 1.0).abs() < 1e-6);
            // Each corner touches 3 faces; the area-weighted sum points along the diagonal
            // (up to the triangulation's uneven split, which weights faces by their triangles).
            let outward = (*p - centre).normalize();
            assert!(n.dot(outward) > 0.8, "normal {n} at {p} not outward");
            for k in 0..3 {
                assert_eq!(n[k].signum(), outward[k].signum(), "{n} vs {outward}");
            }
        }
    }

    #[test]
    fn degenerate_vertices_get_plus_z_and_ensure_keeps_existing() {
        let mut m = Mesh {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::X * 2.0, Vec3::new(5.0, 5.0, 5.0)],
            indices: vec![[0, 1, 2]],
            ..Default::default()
        };
        m.compute_vertex_normals();
        assert_eq!(m.normals.as_ref().unwrap(), &vec![Vec3::Z; 4]);
        let custom = vec![Vec3::X; 4];
        m.normals = Some(custom.clone());
        m.ensure_normals();
        assert_eq!(m.normals.as_ref().unwrap(), &custom);
    }

    #[test]
    fn aabb_area_and_transform() {
        let mut m = unit_cube();
        assert_eq!(m.aabb(), (Vec3::ZERO, Vec3::ONE));
        assert!((m.surface_area() - 6.0).abs() < 1e-12);
        m.compute_vertex_normals();
        let before = m.normals.clone().unwrap();
        let pose = Pose32::new(
            Mat3::from_rotation_z(std::f32::consts::FRAC_PI_2),
            Vec3::new(1.0, 2.0, 3.0),
        );
        m.transform(&pose);
        let (lo, hi) = m.aabb();
        assert!(
            (lo - Vec3::new(0.0, 2.0, 3.0)).abs().max_element() < 1e-6,
            "{lo}"
        );
        assert!(
            (hi - Vec3::new(1.0, 3.0, 4.0)).abs().max_element() < 1e-6,
            "{hi}"
        );
        for (a, b) in before.iter().zip(m.normals.as_ref().unwrap()) {
            assert!((pose.r * *a - *b).length() < 1e-6);
        }
        assert!((m.surface_area() - 6.0).abs() < 1e-5);
    }

    #[test]
    fn validate_reports_each_defect() {
        let good = unit_cube();
        good.validate().unwrap();
        let mut m = good.clone();
        m.indices[3][1] = 8;
        assert!(matches!(
            m.validate(),
            Err(MeshError::IndexOutOfRange {
                face: 3,
                index: 8,
                vertex_count: 8,
                ..
            })
        ));
        let mut m = good.clone();
        m.positions[5].y = f32::NAN;
        assert!(matches!(
            m.validate(),
            Err(MeshError::NonFinite { vertex: 5, .. })
        ));
        let mut m = good.clone();
        m.colors = Some(vec![[0; 3]; 7]);
        assert!(matches!(
            m.validate(),
            Err(MeshError::AttributeLength {
                attribute: "colors",
                len: 7,
                ..
            })
        ));
        let mut m = good.clone();
        m.indices.clear();
        assert!(matches!(
            m.validate(),
            Err(MeshError::Empty { triangles: 0, .. })
        ));
    }

    #[test]
    fn load_rejects_unknown_extension_and_missing_file() {
        let e = Mesh::load(Path::new("/nonexistent/a.xyz"), 1.0).unwrap_err();
        assert!(matches!(e, MeshError::Unsupported { .. }), "{e}");
        let e = Mesh::load(Path::new("/nonexistent/a.PLY"), 1.0).unwrap_err();
        match e {
            MeshError::Io { path, .. } => assert_eq!(path, Path::new("/nonexistent/a.PLY")),
            other => panic!("{other}"),
        }
    }

    fn models_info(dir: &Path) -> serde_json::Map<String, serde_json::Value> {
        let text = std::fs::read_to_string(dir.join("models_info.json")).unwrap();
        serde_json::from_str(&text).unwrap()
    }

    #[test]
    fn real_lmo_models_load_and_diameters_match() {
        let Some(root) = crate::real_data_dir() else {
            return;
        };
        let dir = root.join("lmo/models");
        let info = models_info(&dir);
        assert_eq!(info.len(), 8);
        for (id, entry) in &info {
            let p = dir.join(format!("obj_{:06}.ply", id.parse::<u32>().unwrap()));
            let m = Mesh::load(&p, 1e-3).unwrap();
            assert!(
                m.positions.len() > 1000 && m.positions.len() < 100_000,
                "{}",
                p.display()
            );
            assert!(m.indices.len() > m.positions.len());
            assert!(m.normals.is_some() && m.colors.is_some() && m.uvs.is_none());
            let expected = entry["diameter"].as_f64().unwrap() * 1e-3;
            let got = m.diameter() as f64;
            assert!(
                (got - expected).abs() <= 1e-4 * expected,
                "{}: {got} vs {expected}",
                p.display()
            );
            // Bounding box agrees with models_info (mm).
            let (lo, _) = m.aabb();
            let min_x = entry["min_x"].as_f64().unwrap() * 1e-3;
            assert!((lo.x as f64 - min_x).abs() < 1e-6, "{}", p.display());
            // Sampling on a real model gives points inside its box.
            let (lo, hi) = m.aabb();
            for s in m.sample_surface(200, 1) {
                assert!(s.p.cmpge(lo - 1e-6).all() && s.p.cmple(hi + 1e-6).all());
            }
        }
    }

    #[test]
    fn real_ycbv_models_load() {
        let Some(root) = crate::real_data_dir() else {
            return;
        };
        let dir = root.join("ycbv/models");
        let info = models_info(&dir);
        assert_eq!(info.len(), 17);
        for (id, entry) in &info {
            let p = dir.join(format!("obj_{:06}.ply", id.parse::<u32>().unwrap()));
            let m = Mesh::load_ply(&p, 1e-3).unwrap();
            assert!(
                m.positions.len() > 1000 && m.positions.len() < 1_000_000,
                "{}",
                p.display()
            );
            assert!(m.normals.is_some() && m.colors.is_none());
            let expected = entry["diameter"].as_f64().unwrap() * 1e-3;
            let got = m.diameter() as f64;
            assert!(
                (got - expected).abs() <= 1e-3 * expected,
                "{}: {got} vs {expected}",
                p.display()
            );
        }
    }
}
