//! The study's outputs: the markdown report with its tables ([`markdown`]), plots ([`plots`],
//! drawn with the built-in font of [`font`]), overlay pictures ([`overlay`]) and the comparison
//! of two studies ([`compare`]). Everything here works from a `StudyResults` record and images
//! handed in; it never runs a stage.

pub mod compare;
pub mod font;
pub mod markdown;
pub mod overlay;
pub mod plots;

#[cfg(test)]
mod tests;
