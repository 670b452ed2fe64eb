//! Feeds arbitrary bytes to the `models_info.json` parser, then turns every entry's symmetries
//! into metric ones. Both must return `Ok` or a `BopError`, never panic.
#![no_main]

use std::path::Path;

use bico_dataset::bop::parse_models_info;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let f = Path::new("models_info.json");
    if let Ok(info) = parse_models_info(f, data) {
        for (id, m) in &info {
            assert!(m.diameter.is_finite() && m.diameter > 0.0);
            if let Ok(s) = m.symmetries(f, *id) {
                for c in &s.continuous {
                    assert!(c.axis.is_finite() && c.offset.is_finite());
                }
            }
        }
    }
});
