//! Fuzz target: every BOP JSON and CSV parser of `bico_dataset::bop` on arbitrary bytes.
//! The parsers must return `Ok` or `Err`, never panic, whatever the input.

#![no_main]

use std::path::Path;

use bico_dataset::bop::{results, scene};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let f = Path::new("fuzz.json");
    let _ = scene::parse_scene_camera(f, data);
    let _ = scene::parse_scene_gt(f, data);
    let _ = scene::parse_scene_gt_info(f, data);
    let _ = scene::parse_scene_gt_bico(f, data);
    let _ = scene::parse_camera_json(f, data);
    let _ = results::parse_results(Path::new("fuzz.csv"), data);
});
