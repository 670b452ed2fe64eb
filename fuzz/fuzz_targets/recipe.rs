//! Feeds arbitrary text to the generation recipe parser (`bico generate --recipe`): TOML syntax,
//! the typed parse with its unknown-key checks, and `Recipe::validate`. It must return `Ok` or a
//! `RecipeError`, never panic.
#![no_main]

use std::path::Path;

use bico_generator::recipe::Recipe;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // `bico generate` reads the file with `read_to_string`: text that is not UTF-8 never
    // reaches the parser.
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = Recipe::from_toml_str(text, Path::new("fuzz.toml"));
    }
});
