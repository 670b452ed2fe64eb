//! Feeds arbitrary text to the study recipe parser (`bico study --recipe`): TOML syntax, the
//! typed parse (unknown keys refused) and `StudyRecipe::validate`, including the inline noise
//! models of the sweeps. It must return `Ok` or a `RecipeError`, never panic.
//!
//! The parser lives in the `bico` binary crate, which has no library target; its module is
//! self-contained apart from two names of `results` (below; otherwise `bico_generator`, serde,
//! thiserror and toml), so it is compiled into this target from its source file.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

#[allow(dead_code)]
#[path = "../../src/study/recipe.rs"]
mod recipe;

/// What `recipe.rs` takes from its sibling module `src/study/results.rs`: the names of the
/// random baselines the study adds (an external estimator may not take them). That module
/// needs the whole study, so its two names are restated here.
mod results {
    pub const RANDOM_VARIANT: &str = "random";
    pub const RANDOM_SCENE_VARIANT: &str = "random-scene";
}

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(r) = recipe::StudyRecipe::from_toml(text, Path::new("fuzz.toml")) {
            let _ = r.seeds();
        }
    }
});
