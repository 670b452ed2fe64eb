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

/// Which backend to use. [`Backend::Auto`] takes wgpu on a hardware adapter and the CPU
/// rasterizer otherwise: where the only adapter is a software one (llvmpipe), the rasterizer
/// renders the same frames several times faster than wgpu on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// wgpu; an error when no adapter exists.
    Wgpu,
    /// The CPU ray caster (the oracle).
    Cpu,
    /// The CPU rasterizer: the fast choice without a GPU.
    Raster,
    /// wgpu on a hardware adapter, else the CPU rasterizer.
    #[default]
    Auto,
}

/// What [`Backend::Auto`] resolves to, given the adapter wgpu offers (its name and whether it
/// is a software rasterizer, as [`WgpuRenderer::probe_adapter`] reports), and why.
fn resolve_auto(adapter: Option<&(String, bool)>) -> (Backend, String) {
    match adapter {
        Some((name, false)) => (Backend::Wgpu, format!("hardware adapter {name}")),
        Some((name, true)) => (
            Backend::Raster,
            format!(
                "{name} is a software rasterizer, and the CPU rasterizer renders the same \
                 frames faster (`--backend wgpu` forces wgpu)"
            ),
        ),
        None => (Backend::Raster, "no wgpu adapter".to_string()),
    }
}

/// Creates a renderer. [`Backend::Auto`] resolves as [`Backend`] says (the adapter is probed
/// once a process; a hardware adapter whose device cannot be created falls back to the
/// rasterizer with a warning); which backend ran, and why for auto, is logged with
/// `tracing::info`.
pub fn create_renderer(backend: Backend) -> Result<Box<dyn Renderer>, RenderError> {
    let r: Box<dyn Renderer> = match backend {
        Backend::Cpu => Box::new(CpuRenderer::new()),
        Backend::Raster => Box::new(RasterRenderer::new()),
        Backend::Wgpu => Box::new(WgpuRenderer::new()?),
        Backend::Auto => {
            let (chosen, why) = resolve_auto(WgpuRenderer::probe_adapter().as_ref());
            // Once a process: a study creates many renderers.
            static WHY: std::sync::Once = std::sync::Once::new();
            WHY.call_once(|| tracing::info!("backend auto: {why}"));
            match chosen {
                Backend::Wgpu => match WgpuRenderer::new() {
                    Ok(r) => Box::new(r),
                    Err(e) => {
                        tracing::warn!("{e}; rendering with the CPU rasterizer instead");
                        Box::new(RasterRenderer::new())
                    }
                },
                _ => Box::new(RasterRenderer::new()),
            }
        }
    };
    tracing::info!("rendering with {}", r.backend_name());
    Ok(r)
}

#[cfg(test)]
mod backend_tests {
    use super::*;

    #[test]
    fn auto_takes_wgpu_only_on_a_hardware_adapter() {
        let hw = ("wgpu (NVIDIA H100, Vulkan)".to_string(), false);
        let sw = (
            "wgpu (llvmpipe (LLVM 15.0.7, 256 bits), Vulkan)".to_string(),
            true,
        );
        assert_eq!(resolve_auto(Some(&hw)).0, Backend::Wgpu);
        let (b, why) = resolve_auto(Some(&sw));
        assert_eq!(b, Backend::Raster);
        assert!(why.contains("llvmpipe"), "{why}");
        assert_eq!(resolve_auto(None).0, Backend::Raster);
    }

    #[test]
    fn auto_renders_on_this_machine() {
        // Whatever the machine offers, auto gives a renderer whose name matches the rule.
        let r = create_renderer(Backend::Auto).unwrap();
        let name = r.backend_name();
        match WgpuRenderer::probe_adapter() {
            Some((_, false)) => assert!(name.starts_with("wgpu"), "{name}"),
            _ => assert_eq!(name, RasterRenderer::new().backend_name()),
        }
    }
}

#[cfg(test)]
mod crosscheck;
