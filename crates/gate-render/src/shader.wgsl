// Scene shader: world-space triangles, one camera per draw (the instance
// index selects its matrix), Lambert lighting (ambient + one directional light), procedural
// warehouse textures, then the image disturbances (hue shift, brightness).

struct View {
    view_proj: mat4x4<f32>,
};

struct Globals {
    // xyz: unit direction *towards* the light; w: ambient term.
    light: vec4<f32>,
    // x: brightness scale, y: hue shift (fraction of the wheel),
    // z: diffuse term, w: unused.
    params: vec4<f32>,
};

@group(0) @binding(0) var<storage, read> views: array<View>;
@group(0) @binding(1) var<uniform> globals: Globals;

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec3<f32>,
    @location(3) @interpolate(flat) material: u32,
};

@vertex
fn vs_main(
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec3<f32>,
    @location(3) material: u32,
    @builtin(instance_index) view_index: u32,
) -> VsOut {
    var out: VsOut;
    out.clip = views[view_index].view_proj * vec4<f32>(position, 1.0);
    out.world = position;
    out.normal = normal;
    out.color = color;
    out.material = material;
    return out;
}

// Integer hash of a cell index to [0, 1] (cheaper than sin() on llvmpipe).
fn hash2(p: vec2<f32>) -> f32 {
    let q = vec2<i32>(p);
    var h = u32(q.x) * 374761393u + u32(q.y) * 668265263u;
    h = (h ^ (h >> 13u)) * 1274126177u;
    h = h ^ (h >> 16u);
    return f32(h & 0xffffu) / 65535.0;
}

// Dark seams where `x` crosses a multiple of `period`.
fn seam(x: f32, period: f32, width: f32) -> f32 {
    let f = fract(x / period);
    return select(1.0, 0.55, f < width / period || f > 1.0 - width / period);
}

fn texture(material: u32, p: vec3<f32>, n: vec3<f32>) -> f32 {
    switch material {
        case 1u: {
            // Floor: 1 m tiles of varying shade with grout lines.
            let tile = floor(p.xy);
            let shade = 0.7 + 0.3 * hash2(tile);
            return shade * seam(p.x, 1.0, 0.03) * seam(p.y, 1.0, 0.03);
        }
        case 2u: {
            // Walls: 2 m panels, a dark skirting band and a mid stripe.
            let along = select(p.x, p.y, abs(n.x) > 0.5);
            let panel = floor(along / 2.0);
            var shade = 0.75 + 0.25 * hash2(vec2<f32>(panel, n.x + 2.0 * n.y));
            if p.z < 0.4 { shade = shade * 0.5; }
            if p.z > 2.8 && p.z < 3.1 { shade = shade * 0.65; }
            return shade * seam(along, 2.0, 0.05);
        }
        case 3u: {
            // Ceiling: beams every 3 m.
            return seam(p.x, 3.0, 0.25) * seam(p.y, 5.0, 0.2);
        }
        default: {
            return 1.0;
        }
    }
}

fn rgb_to_hsv(c: vec3<f32>) -> vec3<f32> {
    let mx = max(c.r, max(c.g, c.b));
    let mn = min(c.r, min(c.g, c.b));
    let d = mx - mn;
    var h = 0.0;
    if d > 1e-6 {
        if mx == c.r {
            h = (c.g - c.b) / d;
            if h < 0.0 { h = h + 6.0; }
        } else if mx == c.g {
            h = (c.b - c.r) / d + 2.0;
        } else {
            h = (c.r - c.g) / d + 4.0;
        }
        h = h / 6.0;
    }
    let s = select(0.0, d / mx, mx > 1e-6);
    return vec3<f32>(h, s, mx);
}

fn hsv_to_rgb(hsv: vec3<f32>) -> vec3<f32> {
    let h = fract(hsv.x) * 6.0;
    let s = hsv.y;
    let v = hsv.z;
    let c = v * s;
    let x = c * (1.0 - abs(h - 2.0 * floor(h / 2.0) - 1.0));
    let m = v - c;
    var rgb = vec3<f32>(0.0);
    if h < 1.0 { rgb = vec3<f32>(c, x, 0.0); }
    else if h < 2.0 { rgb = vec3<f32>(x, c, 0.0); }
    else if h < 3.0 { rgb = vec3<f32>(0.0, c, x); }
    else if h < 4.0 { rgb = vec3<f32>(0.0, x, c); }
    else if h < 5.0 { rgb = vec3<f32>(x, 0.0, c); }
    else { rgb = vec3<f32>(c, 0.0, x); }
    return rgb + vec3<f32>(m);
}

// Lit, textured colour, before the image disturbances.
fn shade(in: VsOut) -> vec3<f32> {
    let n = normalize(in.normal);
    let lambert = max(dot(n, globals.light.xyz), 0.0);
    let light = globals.light.w + globals.params.z * lambert;
    return clamp(in.color * texture(in.material, in.world, n) * light, vec3<f32>(0.0), vec3<f32>(1.0));
}

// Without a hue shift (the renderer picks this pipeline when it is 0).
@fragment
fn fs_main(in: VsOut) -> @location(0) vec4<f32> {
    let c = clamp(shade(in) * globals.params.x, vec3<f32>(0.0), vec3<f32>(1.0));
    return vec4<f32>(c, 1.0);
}

// With a hue shift of `globals.params.y`, then the brightness.
@fragment
fn fs_hue(in: VsOut) -> @location(0) vec4<f32> {
    var hsv = rgb_to_hsv(shade(in));
    hsv.x = hsv.x + globals.params.y;
    let c = clamp(hsv_to_rgb(hsv) * globals.params.x, vec3<f32>(0.0), vec3<f32>(1.0));
    return vec4<f32>(c, 1.0);
}
