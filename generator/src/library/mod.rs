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
//! count (across platforms only as far as their libm `sin`/`cos` agree). This module never reads or writes files and never draws unseeded randomness.
//! Loading meshes from files by path is not available here yet (it needs `Mesh::load` in
//! `bico-dataset`); [`load_object`] accepts built-in names only.

mod build;
mod objects;
mod texture;

use bico_dataset::{Mesh, ObjectModel, Symmetries};

/// A built-in object: its stable name, mesh (metres, model frame) and symmetries.
#[derive(Debug, Clone)]
pub struct BuiltinObject {
    /// Stable snake_case name (as in [`builtin_names`]).
    pub name: &'static str,
    /// Closed, outward-oriented triangle mesh with unit vertex normals, uvs and a texture.
    pub mesh: Mesh,
    /// Symmetries of geometry and texture together, metres.
    pub symmetries: Symmetries,
}

/// Errors of the object library.
#[derive(Debug, thiserror::Error)]
pub enum LibraryError {
    /// The spec is not a built-in name (and file loading is not available).
    #[error(
        "object `{spec}` is not a built-in object (known: {known}); loading mesh files by path is not available yet"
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

/// An object by spec: a built-in name, scaled uniformly by `scale` (1.0 = real size). The
/// positions and every symmetry's translation and axis offset scale with it.
pub fn load_object(spec: &str, scale: f64) -> Result<BuiltinObject, LibraryError> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(LibraryError::BadScale {
            spec: spec.to_string(),
            scale,
        });
    }
    let mut obj = builtin(spec).ok_or_else(|| unknown(spec))?;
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
