#version 430
// An independent port of nvpro-samples/gl_ssao's viewnormal.frag.glsl: the reconstructed normal
// (strict-"<" MinDiff, neighbours at uv +- one texel), packed N * 0.5 + 0.5 (the host stores RGBA8).
in vec2 v_uv;
layout(binding = 0) uniform sampler2D u_depth;
uniform vec4 u_proj_info;
uniform int u_proj_ortho;
uniform vec2 u_inv_full_res;
layout(location = 0) out vec4 o_normal;

vec3 eye_at(vec2 uv)
{
    float z = textureLod(u_depth, uv, 0.0).x;
    vec2 xy = uv * u_proj_info.xy + u_proj_info.zw;
    return vec3(u_proj_ortho != 0 ? xy : xy * z, z);
}

vec3 shorter_side(vec3 p, vec3 ahead, vec3 behind)
{
    vec3 fwd = ahead - p;
    vec3 back = p - behind;
    return dot(fwd, fwd) < dot(back, back) ? fwd : back;
}

void main()
{
    vec3 p = eye_at(v_uv);
    vec3 dx = shorter_side(p, eye_at(v_uv + vec2(u_inv_full_res.x, 0.0)), eye_at(v_uv - vec2(u_inv_full_res.x, 0.0)));
    vec3 dy = shorter_side(p, eye_at(v_uv + vec2(0.0, u_inv_full_res.y)), eye_at(v_uv - vec2(0.0, u_inv_full_res.y)));
    o_normal = vec4(normalize(cross(dx, dy)) * 0.5 + 0.5, 0.0);
}
