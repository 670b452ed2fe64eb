//! Adapter and device acquisition for [`WgpuRenderer::new`](super::WgpuRenderer::new), and
//! what the renderer reads off an adapter and its device: its name, whether it rasterises in
//! software, and which optional paths (fold, visibility buffer) it can take.

use crate::render::RenderError;

/// The features of the visibility-buffer path: it reads the mesh's index and vertex buffers
/// from the fragment shader (two read-only storage buffers), keys pixels by primitive index,
/// and skips other objects' pixels in the resolve with an early stencil test.
pub(super) const VIS_FEATURES: wgpu::Features = wgpu::Features::PRIMITIVE_INDEX
    .union(wgpu::Features::DEPTH32FLOAT_STENCIL8)
    .union(wgpu::Features::SHADER_EARLY_DEPTH_TEST);

/// What the renderer takes from its adapter and device.
pub(super) struct Capabilities {
    /// The backend name, `wgpu (adapter, backend)`.
    pub name: String,
    /// The adapter is a software rasterizer (llvmpipe, WARP, SwiftShader).
    pub software: bool,
    /// Fragment shaders may write storage buffers: the silhouette fold.
    pub fold: bool,
    /// The device has what the visibility-buffer path needs.
    pub vis: bool,
}

impl Capabilities {
    /// The capabilities of `device`, created from `adapter`.
    pub(super) fn of(adapter: &wgpu::Adapter, device: &wgpu::Device) -> Self {
        let info = adapter.get_info();
        let limits = device.limits();
        let fold = adapter
            .get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::FRAGMENT_WRITABLE_STORAGE)
            && limits.max_storage_buffers_per_shader_stage >= 1;
        Self {
            name: adapter_name(&info),
            software: info.device_type == wgpu::DeviceType::Cpu,
            fold,
            vis: vis_supported(device.features(), &limits),
        }
    }
}

/// The renderer's backend name for an adapter.
pub(super) fn adapter_name(info: &wgpu::AdapterInfo) -> String {
    format!("wgpu ({}, {:?})", info.name, info.backend)
}

/// Whether `features` and `limits` (an adapter's or a device's) allow the visibility buffer.
fn vis_supported(features: wgpu::Features, limits: &wgpu::Limits) -> bool {
    features.contains(VIS_FEATURES) && limits.max_storage_buffers_per_shader_stage >= 2
}

/// The first adapter wgpu offers: Vulkan / Metal / DX12 first, GL (EGL) only when none of
/// those has an adapter. `WGPU_BACKEND=vulkan|gl` overrides the choice. On a headless machine
/// Mesa's drivers print "XDG_RUNTIME_DIR is invalid or not set" to stderr: harmless (no window
/// system is used), silenced by pointing XDG_RUNTIME_DIR at a 0700 folder.
pub(super) fn request_adapter() -> Result<wgpu::Adapter, RenderError> {
    let request = |backends: wgpu::Backends| {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        if wgpu::Backends::from_env().is_none() {
            desc.backends = backends;
        }
        let instance = wgpu::Instance::new(desc);
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
    };
    match request(wgpu::Backends::PRIMARY) {
        Ok(a) => Ok(a),
        Err(_) if wgpu::Backends::from_env().is_none() => {
            request(wgpu::Backends::GL).map_err(|e| RenderError::NoAdapter(e.to_string()))
        }
        Err(e) => Err(RenderError::NoAdapter(e.to_string())),
    }
}

/// A device on `adapter` with the visibility buffer's features where the adapter has them,
/// and the adapter's own limits.
pub(super) fn request_device(
    adapter: &wgpu::Adapter,
) -> Result<(wgpu::Device, wgpu::Queue), RenderError> {
    let vis_ok = vis_supported(adapter.features(), &adapter.limits());
    pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("bico renderer"),
        required_features: if vis_ok {
            VIS_FEATURES
        } else {
            wgpu::Features::empty()
        },
        required_limits: adapter.limits(),
        ..Default::default()
    }))
    .map_err(|e| {
        let name = adapter_name(&adapter.get_info());
        RenderError::NoAdapter(format!("{name}: {e}"))
    })
}
