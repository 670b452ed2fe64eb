// bico renderer: exact pinhole projection from cam_K, planar z and instance ids as integer
// targets, Blinn-Phong in linear light. The shading mirrors `render::shade` (mod.rs) line by line.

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
};

struct ObjectU {
    mv: mat4x4<f32>,
    nm: mat4x4<f32>,
    // instance id, has texture, unused, unused.
    info: vec4<u32>,
    // x_clip = proj.x * x + proj.y * z; y_clip = proj.z * y + proj.w * z (OpenCV camera frame),
    // per object so that each silhouette can have its own viewport region.
    proj: vec4<f32>,
};

@group(0) @binding(0) var<uniform> fr: FrameU;
@group(1) @binding(0) var<uniform> ob: ObjectU;
@group(2) @binding(0) var tex: texture_2d<f32>;
@group(2) @binding(1) var samp: sampler;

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

@vertex
fn vs(i: VIn) -> VOut {
    let pc = (ob.mv * vec4<f32>(i.pos, 1.0)).xyz;
    var o: VOut;
    // Reverse z with an infinite far plane: depth = near / z, clipped at z < near.
    o.clip = vec4<f32>(
        ob.proj.x * pc.x + ob.proj.y * pc.z,
        ob.proj.z * pc.y + ob.proj.w * pc.z,
        fr.params.x,
        pc.z,
    );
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

struct FOut {
    @location(0) colour: vec4<f32>,
    @location(1) z: u32,
    @location(2) id: u32,
    @location(3) n: u32,
};

@fragment
fn fs(i: VOut) -> FOut {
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
    var o: FOut;
    o.colour = vec4<f32>(albedo * diffuse + spec * fr.params.y, 1.0);
    o.z = bitcast<u32>(i.pc.z);
    o.id = ob.info.x;
    o.n = oct_encode(n);
    return o;
}

// Silhouette pass: planar z only.
@fragment
fn fs_depth(i: VOut) -> @location(0) u32 {
    return bitcast<u32>(i.pc.z);
}
