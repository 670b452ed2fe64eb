// bico renderer: exact pinhole projection from cam_K, one packed integer target per frame
// (sRGB colour, planar z bits, instance id, octahedral normal), Blinn-Phong in linear light.
// The shading mirrors `render::shade` and the sRGB encoding `render::linear_to_srgb` (mod.rs)
// line by line. For a folded object (`fs_shade_fold`) the main pass also writes the object's
// own nearest planar z into its image region of a storage buffer with an atomic, occluded
// fragments included.

struct LightU {
    // xyz: position (w = 1, point light) or travel direction (w = 0, directional), camera frame.
    v: vec4<f32>,
    // rgb: colour × intensity (linear).
    c: vec4<f32>,
};

struct FrameU {
    // near, specular, shininess, light count.
    params: vec4<f32>,
    ambient: vec4<f32>,
    lights: array<LightU, 8>,
    // The image's fx, fy, cx, cy (pixels): the visibility-buffer resolve casts pixel rays.
    cam: vec4<f32>,
};

struct ObjectU {
    mv: mat4x4<f32>,
    nm: mat4x4<f32>,
    // instance id, has texture, fold region height (0: not folded), scene object + 1 (the
    // visibility buffer's object key).
    info: vec4<u32>,
    // x_clip = proj.x * x + proj.y * z; y_clip = proj.z * y + proj.w * z (OpenCV camera frame),
    // per object so that each silhouette can have its own viewport region.
    proj: vec4<f32>,
    // Folded objects only: image region x0, y0, width, and the region's first word in `fold`.
    fold: vec4<u32>,
};

@group(0) @binding(0) var<uniform> fr: FrameU;
@group(1) @binding(0) var<uniform> ob: ObjectU;
@group(2) @binding(0) var tex: texture_2d<f32>;
@group(2) @binding(1) var samp: sampler;
// Fold pipelines only (group 3): per object region, !bits(z) of the nearest fragment
// (atomicMax of the complement = min z; 0 = no fragment).
@group(3) @binding(0) var<storage, read_write> fold: array<atomic<u32>>;

struct VIn {
    @location(0) pos: vec3<f32>,
    @location(1) nor: vec3<f32>,
    @location(2) col: vec3<f32>,
    @location(3) uv: vec2<f32>,
};

struct VOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) pc: vec3<f32>,
    @location(1) n: vec3<f32>,
    @location(2) col: vec3<f32>,
    @location(3) uv: vec2<f32>,
};

// The clip position of camera-frame point `pc`. Reverse z with an infinite far plane:
// depth = near / z, clipped at z < near. Shared by every vertex shader so that all paths
// rasterise the same pixels with the same depths.
fn clip_of(pc: vec3<f32>) -> vec4<f32> {
    return vec4<f32>(
        ob.proj.x * pc.x + ob.proj.y * pc.z,
        ob.proj.z * pc.y + ob.proj.w * pc.z,
        fr.params.x,
        pc.z,
    );
}

@vertex
fn vs(i: VIn) -> VOut {
    let pc = (ob.mv * vec4<f32>(i.pos, 1.0)).xyz;
    var o: VOut;
    o.clip = clip_of(pc);
    o.pc = pc;
    o.n = (ob.nm * vec4<f32>(i.nor, 0.0)).xyz;
    o.col = i.col;
    o.uv = i.uv;
    return o;
}

fn sign_nz(x: f32) -> f32 {
    return select(-1.0, 1.0, x >= 0.0);
}

// Octahedral encoding into 2×16-bit snorm; decoded by `render::oct_decode`.
fn oct_encode(n: vec3<f32>) -> u32 {
    var p = n.xy / (abs(n.x) + abs(n.y) + abs(n.z));
    if n.z < 0.0 {
        p = (vec2<f32>(1.0) - abs(p.yx)) * vec2<f32>(sign_nz(p.x), sign_nz(p.y));
    }
    return pack2x16snorm(p);
}

// Linear to 8-bit sRGB, clamped, rounded to nearest: `render::linear_to_srgb`.
fn srgb8(c: f32) -> u32 {
    let x = clamp(c, 0.0, 1.0);
    var s: f32;
    if x <= 0.0031308 {
        s = x * 12.92;
    } else {
        s = 1.055 * pow(x, 1.0 / 2.4) - 0.055;
    }
    return u32(clamp(floor(s * 255.0 + 0.5), 0.0, 255.0));
}

// The packed texel: x = sRGB r | g << 8 | b << 16, y = planar z bits, z = instance id,
// w = octahedral normal.
fn shade_texel(i: VOut) -> vec4<u32> {
    var n = normalize(i.n);
    if dot(n, -i.pc) < 0.0 {
        n = -n;
    }
    var albedo = i.col;
    if ob.info.y != 0u {
        albedo = textureSampleLevel(tex, samp, vec2<f32>(i.uv.x, 1.0 - i.uv.y), 0.0).rgb;
    }
    let v = normalize(-i.pc);
    var diffuse = fr.ambient.rgb;
    var spec = vec3<f32>(0.0);
    let count = u32(fr.params.w);
    for (var k = 0u; k < count; k++) {
        let lt = fr.lights[k];
        var l: vec3<f32>;
        if lt.v.w > 0.5 {
            l = normalize(lt.v.xyz - i.pc);
        } else {
            l = normalize(-lt.v.xyz);
        }
        let ndl = dot(n, l);
        if ndl > 0.0 {
            diffuse += lt.c.rgb * ndl;
            let h = normalize(l + v);
            spec += lt.c.rgb * pow(max(dot(n, h), 0.0), fr.params.z);
        }
    }
    let c = albedo * diffuse + spec * fr.params.y;
    let rgb = srgb8(c.r) | (srgb8(c.g) << 8u) | (srgb8(c.b) << 16u);
    return vec4<u32>(rgb, bitcast<u32>(i.pc.z), ob.info.x, oct_encode(n));
}

@fragment
fn fs(i: VOut) -> @location(0) vec4<u32> {
    return shade_texel(i);
}

// Min-reduces a fragment's planar z into the object's fold region (height 0: no region);
// `clip` is the fragment's @builtin(position).
fn fold_min(clip: vec4<f32>, z: f32) {
    let px = u32(clip.x);
    let py = u32(clip.y);
    let r = ob.fold;
    if px >= r.x && py >= r.y && px - r.x < r.z && py - r.y < ob.info.z {
        atomicMax(&fold[r.w + (py - r.y) * r.z + (px - r.x)], ~bitcast<u32>(z));
    }
}

// The main pass for a folded object: shading, and (the storage write turns the early depth
// test off, so occluded fragments run too) the object's own nearest z into its region.
@fragment
fn fs_shade_fold(i: VOut) -> @location(0) vec4<u32> {
    fold_min(i.clip, i.pc.z);
    return shade_texel(i);
}

// Silhouette pass: planar z only.
@fragment
fn fs_depth(i: VOut) -> @location(0) u32 {
    return bitcast<u32>(i.pc.z);
}
