#version 430
// An independent port of HBAO+ 4.0's CoarseAO_PS.hlsl (DEPTH_LAYER_COUNT 1, reconstructed normals,
// USE_RANDOM_TEXTURE 1, no foreground/background radius, no depth threshold), written from its
// public source for hbao-ref's port tests. D3D frame as in hbao_plus_normal.frag. Drawn at
// quarter resolution once per slice 4 * oy + ox with that slice's depth layer, offset
// (ox + 0.5, oy + 0.5) and jitter (ConstantBuffers.h SetOffset/SetJitter):
//   * base = 4 floor(pos) + offset, uv = base * InvQuarterResolution / 4; P from the layer at uv;
//     N = n * 2 - 1 of the full-res normal texture at int(base) (FetchFullResViewNormal);
//   * RadiusPixels = RadiusToScreen / z (RadiusToScreen = R * 0.5 / tan(fovy/2) * H); early exit
//     with 1 below one pixel; step = (RadiusPixels / 4) / (NUM_STEPS + 1); first sample at
//     rand.z * step + 1 quarter-res texel, snapped round(t * dir) * InvQuarterResolution + uv;
//   * per sample saturate(N.V * rsqrt(V.V) - NDotVBias) * saturate(V.V * NegInvR2 + 1); the first
//     sample of each direction into SmallScaleAO, the others into LargeScaleAO;
//   * AO = (Small * SmallScaleAOAmount + Large * LargeScaleAOAmount) / (NUM_DIRECTIONS * NUM_STEPS)
//     with the amounts of ConstantBuffers.cpp (clamp(SmallScaleAO, 0, 2) * 2 / (1 - bias) and
//     clamp(LargeScaleAO, 0, 2) / (1 - bias)); output saturate(1 - 2 AO); pow in the reinterleave.
// BROKEN_NO_NDOTV_BIAS, BROKEN_HALF_RADIUS and BROKEN_NO_SMALL_SCALE_DOUBLE are deliberate bugs.
layout(binding = 0) uniform sampler2D u_layer_depth;   // quarter-res layer (R16F or R32F), point clamp
layout(binding = 1) uniform sampler2D u_normal;        // full-res packed normals
uniform vec2 u_offset;
uniform vec4 u_jitter;                                 // (cos a, sin a, r2, r3)
uniform vec2 u_uv_to_view_a;
uniform vec2 u_uv_to_view_b;
uniform float u_radius_to_screen;
uniform float u_neg_inv_r2;
uniform float u_ndotv_bias;
uniform float u_small_scale_amount;
uniform float u_large_scale_amount;
uniform vec2 u_inv_quarter_res;
layout(location = 0) out vec4 o_ao;

const float N_STEPS = 4.0;
const float N_DIRS = 8.0;
const float PI_F = 3.14159265;

vec3 eye_at(vec2 uv)
{
    float z = textureLod(u_layer_depth, uv, 0.0).x;
    return vec3((u_uv_to_view_a * uv + u_uv_to_view_b) * z, z);
}

float sample_term(vec3 p, vec3 n, vec3 s)
{
    vec3 v = s - p;
    float vv = dot(v, v);
    float cosine = dot(n, v) * inversesqrt(vv);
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
    vec3 n = texelFetch(u_normal, ivec2(base), 0).xyz * 2.0 - 1.0;

    float radius_px = u_radius_to_screen / p.z;
#ifdef BROKEN_HALF_RADIUS
    radius_px *= 0.5;
#endif
    if (radius_px < 1.0) {
        o_ao = vec4(1.0);
        return;
    }
    float step_px = (radius_px / 4.0) / (N_STEPS + 1.0);
    float small_ao = 0.0;
    float large_ao = 0.0;
    for (float k = 0.0; k < N_DIRS; k += 1.0) {
        float ang = 2.0 * PI_F / N_DIRS * k;
        vec2 base_dir = vec2(cos(ang), sin(ang));
        vec2 dir = vec2(base_dir.x * u_jitter.x - base_dir.y * u_jitter.y,
                        base_dir.x * u_jitter.y + base_dir.y * u_jitter.x);
        float t = u_jitter.z * step_px + 1.0;
        small_ao += sample_term(p, n, eye_at(round(t * dir) * u_inv_quarter_res + uv));
        t += step_px;
        for (float m = 1.0; m < N_STEPS; m += 1.0) {
            large_ao += sample_term(p, n, eye_at(round(t * dir) * u_inv_quarter_res + uv));
            t += step_px;
        }
    }
#ifdef BROKEN_NO_SMALL_SCALE_DOUBLE
    float small_amount = u_small_scale_amount * 0.5;
#else
    float small_amount = u_small_scale_amount;
#endif
    float occ = (small_ao * small_amount + large_ao * u_large_scale_amount) / (N_DIRS * N_STEPS);
    o_ao = vec4(clamp(1.0 - 2.0 * occ, 0.0, 1.0));
}
