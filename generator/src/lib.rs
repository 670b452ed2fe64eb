//! bico-generator: scenes in, rendered BOP datasets out.
//!
//! [`render`] turns a scene (meshes, poses, camera, lights) into RGB, planar depth, instance ids
//! and amodal silhouettes, on wgpu or on the CPU; [`visibility`] turns those into exact masks and
//! BOP `scene_gt_info` values; [`shapes`] holds built-in meshes; [`compose`] places objects, camera
//! and lights (and occluders aimed at a visible fraction). [`recipe`] reads a generation
//! recipe (TOML) and [`job`] runs it: compose, render, add sensor noise, write a BOP dataset
//! (sharded, resumable, deterministic whatever the thread count).
//! It depends on `bico-dataset` only, never on the estimator.

#![warn(missing_docs)]
// Library code never unwraps: a failure is a typed error (tests may unwrap).
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

pub mod compose;
pub mod job;
pub mod library;
pub mod recipe;
pub mod render;
pub mod sensor;
pub mod shapes;
pub mod visibility;

pub use bico_dataset as dataset;
