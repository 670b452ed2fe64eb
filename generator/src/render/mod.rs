//! Off-screen rendering of RGB-D frames with exact ground truth: one [`Renderer`] trait, the
//! same outputs per frame from three backends: wgpu; a CPU ray caster ([`CpuRenderer`]), the
//! oracle of the tests and the fallback when no GPU adapter exists; and a CPU rasterizer
//! ([`RasterRenderer`]), the fast choice on a machine without a GPU, held to the oracle by the
//! same cross-checks as wgpu.
//!
//! Conventions, shared by every backend and the rest of bico:
//! - OpenCV camera axes (x right, y down, z forward); poses map model to camera, metres.
//! - Pixel `(u, v)` has its centre at the integer coordinates `(u, v)`: a point projecting to
//!   `u = 10.0` is sampled by the centre of pixel column 10. The projection is built exactly from
//!   the intrinsics (off-centre principal point, `fx ≠ fy`); there is no near-plane drift.
//! - Depth is **planar z in metres** (never the ray distance), 0 for background.
//! - Instance ids are 1-based; 0 is background.
//! - Shading is Blinn-Phong in linear light, written as 8-bit sRGB (the formula is in
//!   [`shade`], mirrored line by line in `shaders/shader.wgsl`).
//!
//! This module never writes files and never decides what a scene contains: callers build the
//! [`RenderScene`]; the BOP writer turns [`Frame`]s into files.
//!
//! Layout: `scene` (the scene and frame types, the [`Renderer`] trait, scene validation),
//! `mesh` (what every backend derives from a mesh once: `PreparedMesh`, welding, closedness),
//! `region` (pixel regions of the image and the silhouette canvas), `shading` (sRGB, the shading
//! formula, texture sampling); `cpu`, `raster` and `gpu` are the backends. Everything the
//! backends and the rest of the crate use is re-exported here.

pub mod cpu;
pub mod gpu;
mod mesh;
pub mod raster;
mod region;
mod scene;
mod shading;

pub use cpu::CpuRenderer;
pub use gpu::WgpuRenderer;
pub use raster::RasterRenderer;

pub use scene::{
    Frame, Light, PhaseTimes, RenderError, RenderObject, RenderScene, Renderer, Silhouette,
    MAX_LIGHTS,
};
pub use shading::{linear_to_srgb, shade, srgb_to_linear};

// Used by `job::bench::decimate` only.
#[cfg(feature = "decimate")]
pub(crate) use mesh::weld_by_position;
pub(crate) use mesh::{closed_outward, prepare_mesh, Outward, PreparedMesh};
pub(crate) use region::{
    box_in_front, canvas, object_region, region_inside_image, silhouette_from_region, Region,
};
pub(crate) use scene::validate_scene;
pub(crate) use shading::{oct_decode, surface_colour, ShadeLights};
// Used by the library tests only.
#[cfg(test)]
pub(crate) use shading::sample_texture;

/// Which backend to use. [`Backend::Auto`] takes wgpu whenever an adapter exists, a software
/// one included (it then warns that [`Backend::Raster`] is faster on such a machine).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// wgpu; an error when no adapter exists.
    Wgpu,
    /// The CPU ray caster (the oracle).
    Cpu,
    /// The CPU rasterizer: the fast choice without a GPU.
    Raster,
    /// wgpu when an adapter exists, else the CPU.
    #[default]
    Auto,
}

/// Creates a renderer. With [`Backend::Auto`], falls back to the CPU when no wgpu adapter can be
/// created; which backend ran is logged with `tracing::info`.
pub fn create_renderer(backend: Backend) -> Result<Box<dyn Renderer>, RenderError> {
    let r: Box<dyn Renderer> = match backend {
        Backend::Cpu => Box::new(CpuRenderer::new()),
        Backend::Raster => Box::new(RasterRenderer::new()),
        Backend::Wgpu => Box::new(WgpuRenderer::new()?),
        Backend::Auto => match WgpuRenderer::new() {
            Ok(r) => {
                // Once a process: a study runs many jobs.
                static HINT: std::sync::Once = std::sync::Once::new();
                if r.is_software() {
                    HINT.call_once(|| {
                        tracing::warn!(
                            "{} is a software rasterizer: `--backend raster` (the CPU rasterizer) \
                         renders the same frames faster on this machine",
                            r.backend_name()
                        )
                    });
                }
                Box::new(r)
            }
            Err(e) => {
                tracing::info!("no wgpu adapter ({e}); falling back to the CPU renderer");
                Box::new(CpuRenderer::new())
            }
        },
    };
    tracing::info!("rendering with {}", r.backend_name());
    Ok(r)
}

#[cfg(test)]
mod crosscheck;
