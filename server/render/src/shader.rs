//! The snapshot shader: positions already in the world (or clip space for overlays), one
//! directional sun with a Blinn–Phong lobe whose width follows the roughness, a sky/ground
//! hemisphere ambient; metals tint their highlight. `params.y < 0` draws the colour unlit.

/// WGSL source.
pub const WGSL: &str = r"
struct Uniforms {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    light: vec4<f32>,
};
@group(0) @binding(0) var<uniform> u: Uniforms;

struct VsIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
    @location(3) params: vec2<f32>,
};
struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
    @location(3) params: vec2<f32>,
};

@vertex
fn vs(v: VsIn) -> VsOut {
    var o: VsOut;
    o.clip = u.view_proj * vec4<f32>(v.position, 1.0);
    o.world = v.position;
    o.normal = v.normal;
    o.color = v.color;
    o.params = v.params;
    return o;
}

@fragment
fn fs(i: VsOut) -> @location(0) vec4<f32> {
    if (i.params.y < 0.0) {
        return i.color;
    }
    let n = normalize(i.normal);
    let l = normalize(-u.light.xyz);
    let v = normalize(u.eye.xyz - i.world);
    let h = normalize(l + v);
    let metallic = clamp(i.params.x, 0.0, 1.0);
    let roughness = clamp(i.params.y, 0.04, 1.0);
    let base = i.color.rgb;
    let sun = max(dot(n, l), 0.0);
    let shininess = 2.0 / (roughness * roughness * roughness * roughness) + 2.0;
    let lobe = pow(max(dot(n, h), 0.0), shininess) * (shininess + 8.0) / 25.0;
    let f0 = mix(vec3<f32>(0.04), base, metallic);
    let specular = f0 * lobe * sun;
    let diffuse = base * (1.0 - metallic) * sun;
    let hemisphere = mix(vec3<f32>(0.18, 0.16, 0.13), vec3<f32>(0.45, 0.52, 0.62), 0.5 + 0.5 * n.z);
    let ambient = hemisphere * mix(base, f0, metallic * 0.6) * 0.9;
    return vec4<f32>(diffuse * 1.1 + specular + ambient, i.color.a);
}
";
