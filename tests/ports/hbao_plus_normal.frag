#version 430
// An independent port of HBAO+'s ReconstructNormal_PS.hlsl (ReconstructNormal_Common.hlsl):
// D3D frame (uv = (x + 0.5) / W with row 0 at the top, the textures uploaded top row first, so
// gl_FragCoord.y counts rows downwards), view space x right, y up, z = +linear depth:
// UVToView(uv, z) = (uv * UVToViewA + UVToViewB) * z, (z), UVToViewA = (2 tan(fovx/2),
// -2 tan(fovy/2)), UVToViewB = (-tan(fovx/2), tan(fovy/2)); strict-"<" MinDiff; output
// N * 0.5 + 0.5 (the host's render target is RGBA8_UNORM).
in vec2 v_uv;
layout(binding = 0) uniform sampler2D u_depth;   // full-res view depth, point clamp
uniform vec2 u_uv_to_view_a;
uniform vec2 u_uv_to_view_b;
uniform vec2 u_inv_full_res;
layout(location = 0) out vec4 o_normal;

vec3 eye_at(vec2 uv)
{
    float z = textureLod(u_depth, uv, 0.0).x;
    return vec3((u_uv_to_view_a * uv + u_uv_to_view_b) * z, z);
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
