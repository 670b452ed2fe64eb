//! Built-in procedural objects, so that a study runs without downloading a model set: boxes of
//! several aspect ratios, cans, a mug, a bowl, a bottle, a clamp, a drill, a spatula, a wood
//! block and a foam brick, each a closed textured triangle mesh in metres at real-object scale,
//! origin at the centre of its bounding box (BOP convention), +z up for upright objects, with
//! its symmetries annotated as `bico_dataset::model::Symmetries`.
//!
//! Symmetries consider appearance, as BOP annotates them: a transformation is listed only if it
//! maps the surface onto itself **and** preserves the texture (the `objects` submodule says how
//! each symmetric object's texture is built to have exactly its symmetry).
//!
//! Every object is a pure function of its name: the same bytes on every run and any thread
//! count (across platforms only as far as their libm `sin`/`cos` agree). Apart from those two
//! functions this module never reads or writes files, and it never draws unseeded randomness.
//! [`load_object`] also accepts a mesh file path (read with `Mesh::load`, the only file access
//! here), and [`write_models`] writes a BOP `models/` folder (PLY in mm and `models_info.json`).

mod build;
mod objects;
mod texture;

use bico_dataset::{Mesh, ObjectModel, Symmetries};

/// A built-in object: its stable name, mesh (metres, model frame) and symmetries.
#[derive(Debug, Clone)]
pub struct BuiltinObject {
    /// Stable snake_case name (as in [`builtin_names`]); `"file"` for a mesh loaded from a path.
    pub name: &'static str,
    /// Closed, outward-oriented triangle mesh with unit vertex normals, uvs and a texture.
    pub mesh: Mesh,
    /// Symmetries of geometry and texture together, metres.
    pub symmetries: Symmetries,
}

/// Errors of the object library.
#[derive(Debug, thiserror::Error)]
pub enum LibraryError {
    /// The spec is neither a built-in name nor a path with a mesh extension.
    #[error(
        "object `{spec}` is not a built-in object (known: {known}) nor a mesh file (.ply, .obj, .gltf, .glb, .stl)"
    )]
    UnknownObject {
        /// The spec as given.
        spec: String,
        /// The built-in names, comma-separated.
        known: String,
    },
    /// The scale factor is not a finite positive number.
    #[error("object `{spec}`: scale {scale} must be finite and > 0")]
    BadScale {
        /// The spec as given.
        spec: String,
        /// The scale as given.
        scale: f64,
    },
    /// A mesh file could not be loaded (the error names the file).
    #[error("object `{spec}`: {source}")]
    Mesh {
        /// The spec as given.
        spec: String,
        /// The loader's error.
        #[source]
        source: bico_dataset::mesh::MeshError,
    },
    /// Writing the models folder failed (the error names the file).
    #[error("{0}")]
    Write(String),
}

/// The names of all built-in objects, in a fixed order.
pub fn builtin_names() -> &'static [&'static str] {
    objects::NAMES
}

/// The built-in object called `name`, or `None` if there is no such object. Deterministic.
pub fn builtin(name: &str) -> Option<BuiltinObject> {
    let name = *objects::NAMES.iter().find(|n| **n == name)?;
    let (mesh, symmetries) = objects::build(name)?;
    Some(BuiltinObject {
        name,
        mesh,
        symmetries,
    })
}

/// The built-in object `name` as an [`ObjectModel`] with BOP id `obj_id`: diameter (metres) is
/// the exact largest vertex-to-vertex distance, metric points are the mesh vertices.
pub fn builtin_model(name: &str, obj_id: u32) -> Result<ObjectModel, LibraryError> {
    let obj = builtin(name).ok_or_else(|| unknown(name))?;
    Ok(object_model(obj, obj_id))
}

/// An [`ObjectModel`] from a loaded object, diameter computed exactly (metres).
pub fn object_model(obj: BuiltinObject, obj_id: u32) -> ObjectModel {
    let d = diameter(&obj.mesh);
    ObjectModel::from_mesh(obj_id, obj.mesh, d, obj.symmetries)
}

/// An object by spec: a built-in name, scaled uniformly by `scale` (1.0 = real size; the
/// positions and every symmetry's translation and axis offset scale with it), or a path to a
/// mesh file (`.ply`, `.obj`, `.gltf`, `.glb`, `.stl`), where `scale` is metres per file unit
/// (`1e-3` for BOP models in mm). A loaded mesh has no symmetries (the caller adds them) and
/// gets area-weighted vertex normals when the file has none; its `name` is `"file"`.
pub fn load_object(spec: &str, scale: f64) -> Result<BuiltinObject, LibraryError> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(LibraryError::BadScale {
            spec: spec.to_string(),
            scale,
        });
    }
    let Some(mut obj) = builtin(spec) else {
        return load_mesh_file(spec, scale);
    };
    if scale != 1.0 {
        let s32 = scale as f32;
        for p in &mut obj.mesh.positions {
            *p *= s32;
        }
        for d in &mut obj.symmetries.discrete {
            d.t *= scale;
        }
        for c in &mut obj.symmetries.continuous {
            c.offset *= scale;
        }
    }
    Ok(obj)
}

fn load_mesh_file(spec: &str, scale: f64) -> Result<BuiltinObject, LibraryError> {
    let path = std::path::Path::new(spec);
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    if !["ply", "obj", "gltf", "glb", "stl"].contains(&ext.as_str()) {
        return Err(unknown(spec));
    }
    let mut mesh = Mesh::load(path, scale as f32).map_err(|source| LibraryError::Mesh {
        spec: spec.to_string(),
        source,
    })?;
    mesh.ensure_normals();
    Ok(BuiltinObject {
        name: "file",
        mesh,
        symmetries: Symmetries::default(),
    })
}

/// Writes a BOP `models/` folder under `root`: `models/obj_{id:06}.ply` (binary PLY in mm, with
/// its texture PNG beside it when the mesh has one) and `models/models_info.json` (diameter,
/// bounding box min and size in mm, and the symmetries). `objects` are `(obj_id, mesh in
/// metres, symmetries in metres)`. Every file is written atomically.
pub fn write_models(
    root: &std::path::Path,
    objects: &[(u32, &Mesh, &Symmetries)],
) -> Result<bico_dataset::bop::ModelsInfo, LibraryError> {
    use bico_dataset::bop::{ModelInfo, ModelsInfo};
    let mut info = ModelsInfo::new();
    for &(id, mesh, sym) in objects {
        let ply = root.join(format!("models/obj_{id:06}.ply"));
        mesh.write_ply(&ply, 1e-3)
            .map_err(|e| LibraryError::Write(e.to_string()))?;
        let (lo, hi) = mesh.aabb();
        let (lo, size) = (lo.as_dvec3() * 1e3, (hi - lo).as_dvec3() * 1e3);
        let mut mi = ModelInfo {
            diameter: diameter(mesh) * 1e3,
            min_x: lo.x,
            min_y: lo.y,
            min_z: lo.z,
            size_x: size.x,
            size_y: size.y,
            size_z: size.z,
            symmetries_discrete: None,
            symmetries_continuous: None,
        };
        mi.set_symmetries(sym);
        info.insert(id, mi);
    }
    let path = root.join("models/models_info.json");
    bico_dataset::bop::write_models_info(&path, &info)
        .map_err(|e| LibraryError::Write(e.to_string()))?;
    Ok(info)
}

fn unknown(spec: &str) -> LibraryError {
    LibraryError::UnknownObject {
        spec: spec.to_string(),
        known: objects::NAMES.join(", "),
    }
}

/// The exact diameter of a mesh: the largest distance between two vertices, metres
/// ([`Mesh::diameter`], exact, computed in f64).
pub fn diameter(mesh: &Mesh) -> f64 {
    f64::from(mesh.diameter())
}

#[cfg(test)]
mod tests;
