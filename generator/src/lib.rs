//! bico-generator: scenes in, rendered BOP datasets out.
//!
//! [`render`] turns a scene (meshes, poses, camera, lights) into RGB, planar depth, instance ids
//! and amodal silhouettes, on wgpu or on the CPU; [`visibility`] turns those into exact masks and
//! BOP `scene_gt_info` values; [`shapes`] holds built-in meshes.
//! It depends on `bico-dataset` only, never on the estimator.

pub mod compose;
pub mod library;
pub mod render;
pub mod sensor;
pub mod shapes;
pub mod visibility;

pub use bico_dataset as dataset;
