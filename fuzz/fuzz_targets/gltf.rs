//! Feeds arbitrary bytes to the glTF 2.0 loader (`.gltf` JSON with data-URI buffers, or `.glb`)
//! from memory. The loader must return `Ok` or a `MeshError` and never panic, recurse without
//! bound or allocate without bound; a loaded mesh must pass `Mesh::validate`.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let name = Path::new("/nonexistent-bico-fuzz/fuzz.gltf");
    if let Ok(mesh) = bico_dataset::Mesh::from_gltf_bytes(data, 1.0, name) {
        mesh.validate().expect("a loaded mesh must validate");
    }
});
