// Visibility-buffer path of the wgpu backend (gpu.rs). Compiled only when the adapter has
// PRIMITIVE_INDEX: gpu.rs builds the module from "enable primitive_index;" + shader.wgsl + this
// file, so `fr`, `ob`, `tex`, `samp`, `fold`, `clip_of`, `fold_min` and `shade_texel` come
// from shader.wgsl.
//
// 1. Visibility pass (`vs_vis*`, `fs_vis*`): positions only; each pixel keeps
//    (scene object + 1, triangle index) of its nearest fragment. The fold variant also
//    min-reduces planar z into the object's fold region, exactly as `fs_shade_fold` does.
// 2. Resolve pass (`vs_full`, `fs_resolve`), one scissored full-screen triangle per object:
//    a pixel of this object intersects its pixel-centre ray with the stored triangle (camera
//    frame), interpolates the vertex attributes with the ray's barycentrics and shades once with
//    `shade_texel`, so each pixel is shaded once instead of once per covering 4x4 block of
//    every small triangle.

// Resolve pipeline only. Group 2: the object's mesh, indices (3 a triangle) and vertices
// (11 floats a vertex: position, normal, colour, uv, the layout of gpu.rs's `Vertex`).
@group(2) @binding(2) var<storage, read> mesh_index: array<u32>;
@group(2) @binding(3) var<storage, read> mesh_vertex: array<f32>;
// Group 3: the visibility target of the frame.
@group(3) @binding(1) var vis: texture_2d<u32>;

struct VisOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) z: f32,
};

@vertex
fn vs_vis(@location(0) pos: vec3<f32>) -> @builtin(position) vec4<f32> {
    return clip_of((ob.mv * vec4<f32>(pos, 1.0)).xyz);
}

// The fold variant carries planar z for `fold_min`.
@vertex
fn vs_vis_fold(@location(0) pos: vec3<f32>) -> VisOut {
    let pc = (ob.mv * vec4<f32>(pos, 1.0)).xyz;
    var o: VisOut;
    o.clip = clip_of(pc);
    o.z = pc.z;
    return o;
}

// The visibility texel: (scene object + 1, triangle index within the object's draw).
@fragment
fn fs_vis(@builtin(primitive_index) prim: u32) -> @location(0) vec2<u32> {
    return vec2<u32>(ob.info.w, prim);
}

@fragment
fn fs_vis_fold(i: VisOut, @builtin(primitive_index) prim: u32) -> @location(0) vec2<u32> {
    fold_min(i.clip, i.z);
    return vec2<u32>(ob.info.w, prim);
}

// A triangle covering the whole target (the scissor picks the object's region).
@vertex
fn vs_full(@builtin(vertex_index) k: u32) -> @builtin(position) vec4<f32> {
    let x = f32((k << 1u) & 2u) * 2.0 - 1.0;
    let y = f32(k & 2u) * 2.0 - 1.0;
    return vec4<f32>(x, y, 0.0, 1.0);
}

struct MeshVertex {
    p: vec3<f32>,
    n: vec3<f32>,
    c: vec3<f32>,
    uv: vec2<f32>,
};

fn mesh_vertex_at(k: u32) -> MeshVertex {
    let b = 11u * k;
    var v: MeshVertex;
    v.p = vec3<f32>(mesh_vertex[b], mesh_vertex[b + 1u], mesh_vertex[b + 2u]);
    v.n = vec3<f32>(mesh_vertex[b + 3u], mesh_vertex[b + 4u], mesh_vertex[b + 5u]);
    v.c = vec3<f32>(mesh_vertex[b + 6u], mesh_vertex[b + 7u], mesh_vertex[b + 8u]);
    v.uv = vec2<f32>(mesh_vertex[b + 9u], mesh_vertex[b + 10u]);
    return v;
}

// Shades the pixels of this object (others are discarded) and writes the packed texel of
// `shade_texel`: planar z, normal, colour and uv at the pixel-centre ray's hit on the triangle.
// The stencil test (the visibility pass wrote each pixel's object key) runs before the shader,
// so other objects' pixels in the scissor box cost no texture load; the exact key test below
// still decides (keys repeat past 255 objects).
@fragment @early_depth_test(force)
fn fs_resolve(@builtin(position) fc: vec4<f32>) -> @location(0) vec4<u32> {
    let t = textureLoad(vis, vec2<i32>(fc.xy), 0);
    if t.x != ob.info.w {
        discard;
    }
    let a = mesh_vertex_at(mesh_index[3u * t.y]);
    let b = mesh_vertex_at(mesh_index[3u * t.y + 1u]);
    let c = mesh_vertex_at(mesh_index[3u * t.y + 2u]);
    let p0 = (ob.mv * vec4<f32>(a.p, 1.0)).xyz;
    let p1 = (ob.mv * vec4<f32>(b.p, 1.0)).xyz;
    let p2 = (ob.mv * vec4<f32>(c.p, 1.0)).xyz;
    // Pixel centres at integer (u, v): framebuffer x = u + 0.5. Ray through the centre, z = 1.
    let d = vec3<f32>((fc.x - 0.5 - fr.cam.z) / fr.cam.x, (fc.y - 0.5 - fr.cam.w) / fr.cam.y, 1.0);
    // Möller-Trumbore from the camera centre; barycentrics clamped to the triangle (the
    // rasteriser put the pixel centre inside it, so clamping only absorbs rounding), a
    // degenerate (edge-on) triangle falls back to its centroid.
    let e1 = p1 - p0;
    let e2 = p2 - p0;
    let pv = cross(d, e2);
    let det = dot(e1, pv);
    let s = -p0;
    let qv = cross(s, e1);
    var w1 = 1.0 / 3.0;
    var w2 = 1.0 / 3.0;
    if abs(det) > 1e-30 {
        w1 = clamp(dot(s, pv) / det, 0.0, 1.0);
        w2 = clamp(dot(d, qv) / det, 0.0, 1.0);
        let sum = w1 + w2;
        if sum > 1.0 {
            w1 = w1 / sum;
            w2 = w2 / sum;
        }
    }
    let w0 = 1.0 - w1 - w2;
    var o: VOut;
    o.clip = fc;
    o.pc = w0 * p0 + w1 * p1 + w2 * p2;
    o.n = (ob.nm * vec4<f32>(w0 * a.n + w1 * b.n + w2 * c.n, 0.0)).xyz;
    o.col = w0 * a.c + w1 * b.c + w2 * c.c;
    o.uv = w0 * a.uv + w1 * b.uv + w2 * c.uv;
    return shade_texel(o);
}
