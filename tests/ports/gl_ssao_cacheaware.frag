#version 430
// An independent port of nvpro-samples/gl_ssao's cache-aware HBAO pass (hbao.frag.glsl built with
// AO_DEINTERLEAVED 1, AO_LAYERED 0: one draw per layer), written from its public source for
// hbao-ref's port tests. Drawn at quarter resolution into layer 4 * oy + ox (GL frame, row 0 at
// the bottom), with that layer's depth texture, offset (ox + 0.5, oy + 0.5) and jitter:
//   * the pixel: base = 4 floor(gl_FragCoord) + offset (full-res pixel centre), uv = base *
//     InvQuarterResolution / 4; P unprojected at uv from the layer's depth; N = -(n * 2 - 1) of the
//     full-res view-normal texture at ivec2(base);
//   * radius RadiusToScreen / z, divided by 4 (quarter-res texels), step = radius / (NUM_STEPS + 1),
//     first sample at rand.z * step + 1 texel, snapped round(t * dir) * InvQuarterResolution + uv,
//     fetched from the layer (clamp-to-edge, nearest) and unprojected at that uv;
//   * the same per-sample term, normalisation and pow as the classic pass; one jitter per layer.
// BROKEN_NO_NDOTV_BIAS and BROKEN_FULL_RADIUS are deliberate bugs for negative controls.
layout(binding = 0) uniform sampler2D u_layer_depth;   // quarter-res R32F, clamp-to-edge, nearest
layout(binding = 1) uniform sampler2D u_view_normal;   // full-res packed normals
uniform vec2 u_offset;
uniform vec4 u_jitter;                                 // (cos a, sin a, rand, 0)
uniform vec4 u_proj_info;
uniform int u_proj_ortho;
uniform float u_radius_to_screen;
uniform float u_neg_inv_r2;
uniform float u_ndotv_bias;
uniform float u_ao_multiplier;
uniform float u_pow_exponent;
uniform vec2 u_inv_quarter_res;
layout(location = 0) out vec4 o_ao;

const float N_STEPS = 4.0;
const float N_DIRS = 8.0;
const float TWO_PI = 6.2831853;

vec3 eye_at(vec2 uv)
{
    float z = textureLod(u_layer_depth, uv, 0.0).x;
    vec2 xy = uv * u_proj_info.xy + u_proj_info.zw;
    return vec3(u_proj_ortho != 0 ? xy : xy * z, z);
}

float sample_term(vec3 p, vec3 n, vec3 s)
{
    vec3 v = s - p;
    float vv = dot(v, v);
    float cosine = dot(n, v) * (1.0 / sqrt(vv));
#ifdef BROKEN_NO_NDOTV_BIAS
    float bias = 0.0;
#else
    float bias = u_ndotv_bias;
#endif
    return clamp(cosine - bias, 0.0, 1.0) * clamp(vv * u_neg_inv_r2 + 1.0, 0.0, 1.0);
}

void main()
{
    vec2 base = floor(gl_FragCoord.xy) * 4.0 + u_offset;
    vec2 uv = base * (u_inv_quarter_res / 4.0);
    vec3 p = eye_at(uv);
    vec3 n = -(texelFetch(u_view_normal, ivec2(base), 0).xyz * 2.0 - 1.0);

    float radius_px = u_radius_to_screen / (u_proj_ortho != 0 ? 1.0 : p.z);
#ifdef BROKEN_FULL_RADIUS
    radius_px *= 2.0;
#endif
    radius_px /= 4.0;
    float step_px = radius_px / (N_STEPS + 1.0);
    float occ = 0.0;
    for (float k = 0.0; k < N_DIRS; k += 1.0) {
        float ang = TWO_PI / N_DIRS * k;
        vec2 base_dir = vec2(cos(ang), sin(ang));
        vec2 dir = vec2(base_dir.x * u_jitter.x - base_dir.y * u_jitter.y,
                        base_dir.x * u_jitter.y + base_dir.y * u_jitter.x);
        float t = u_jitter.z * step_px + 1.0;
        for (float m = 0.0; m < N_STEPS; m += 1.0) {
            vec2 suv = round(t * dir) * u_inv_quarter_res + uv;
            occ += sample_term(p, n, eye_at(suv));
            t += step_px;
        }
    }
    occ *= u_ao_multiplier / (N_DIRS * N_STEPS);
    float a = clamp(1.0 - 2.0 * occ, 0.0, 1.0);
    o_ao = vec4(pow(a, u_pow_exponent), p.z, 0.0, 0.0);
}
