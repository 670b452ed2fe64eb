//! Feeds arbitrary bytes to the PLY loader from memory. The loader must return `Ok` or a
//! `MeshError` and never panic, hang or allocate without bound. A loaded mesh must satisfy the
//! invariants every loader promises.
//!
//! Run with `cargo fuzz run ply` from the repository root (needs cargo-fuzz and nightly).
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // A name in a folder that does not exist: a `TextureFile` comment then fails cleanly.
    let name = Path::new("/nonexistent-bico-fuzz/fuzz.ply");
    if let Ok(mesh) = bico_dataset::Mesh::from_ply_bytes(data, 1e-3, name) {
        mesh.validate().expect("a loaded mesh must validate");
    }
    let _ = bico_dataset::Mesh::from_ply_bytes_generic(data, 1e-3, name);
});
