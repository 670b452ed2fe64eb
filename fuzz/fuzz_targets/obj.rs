//! Feeds arbitrary bytes to the Wavefront OBJ loader from memory. The loader must return `Ok` or
//! a `MeshError` and never panic; a loaded mesh must satisfy the invariants every loader
//! promises (`Mesh::validate`).
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // A folder that does not exist: an `mtllib` line then only warns (as documented).
    let name = Path::new("/nonexistent-bico-fuzz/fuzz.obj");
    if let Ok(mesh) = bico_dataset::Mesh::from_obj_bytes(data, 1e-3, name) {
        mesh.validate().expect("a loaded mesh must validate");
    }
});
