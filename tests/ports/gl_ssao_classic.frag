#version 430
// An independent port of nvpro-samples/gl_ssao's classic HBAO pass (hbao.frag.glsl built with
// AO_DEINTERLEAVED 0), written from its public source for hbao-ref's port tests. GL frame: uv and
// gl_FragCoord with row 0 at the bottom, view space (x right, y up, z = +linear depth).
//   * positions: uv * projInfo.xy + projInfo.zw, times the depth unless orthographic (UVToView);
//   * normal: minus the normalised cross product of the shorter one-sided differences, the
//     neighbours fetched at uv +- one texel (ReconstructNormal, MinDiff with a strict "<");
//   * radius: RadiusToScreen / z px (RadiusToScreen = R * 0.5 * projScale on the host), step =
//     radius / (NUM_STEPS + 1), first sample at rand.z * step + 1 px, every sample snapped from the
//     pixel with round(), fetched clamp-to-edge and unprojected at its own (possibly off-screen) uv;
//   * per sample clamp(N.V/|V| - NDotVBias, 0, 1) * clamp(1 - |V|^2 / R^2, 0, 1);
//   * AO * AOMultiplier / (NUM_DIRECTIONS * NUM_STEPS), clamp(1 - 2 AO, 0, 1), pow(., PowExponent);
//   * noise: a 4x4 (cos a, sin a, rand, 0) texture tiled over gl_FragCoord (repeat, nearest).
// BROKEN_NO_NDOTV_BIAS and BROKEN_FULL_RADIUS are deliberate bugs for negative controls.
in vec2 v_uv;
layout(binding = 0) uniform sampler2D u_depth;    // linear depth, R32F, clamp-to-edge, nearest
layout(binding = 1) uniform sampler2D u_random;   // 4x4 RGBA16_SNORM, repeat, nearest
uniform vec4 u_proj_info;
uniform int u_proj_ortho;
uniform float u_radius_to_screen;
uniform float u_neg_inv_r2;
uniform float u_ndotv_bias;
uniform float u_ao_multiplier;
uniform float u_pow_exponent;
uniform vec2 u_inv_full_res;
layout(location = 0) out vec4 o_ao;               // (AO, z): the AO_BLUR output pair

const float N_STEPS = 4.0;
const float N_DIRS = 8.0;
const float TWO_PI = 6.2831853;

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
    vec2 uv = v_uv;
    vec3 p = eye_at(uv);
    vec3 dx = shorter_side(p, eye_at(uv + vec2(u_inv_full_res.x, 0.0)), eye_at(uv - vec2(u_inv_full_res.x, 0.0)));
    vec3 dy = shorter_side(p, eye_at(uv + vec2(0.0, u_inv_full_res.y)), eye_at(uv - vec2(0.0, u_inv_full_res.y)));
    vec3 n = -normalize(cross(dx, dy));

    float radius_px = u_radius_to_screen / (u_proj_ortho != 0 ? 1.0 : p.z);
#ifdef BROKEN_FULL_RADIUS
    radius_px *= 2.0;
#endif
    vec4 rnd = textureLod(u_random, gl_FragCoord.xy / 4.0, 0.0);
    float step_px = radius_px / (N_STEPS + 1.0);
    float occ = 0.0;
    for (float k = 0.0; k < N_DIRS; k += 1.0) {
        float ang = TWO_PI / N_DIRS * k;
        vec2 base_dir = vec2(cos(ang), sin(ang));
        vec2 dir = vec2(base_dir.x * rnd.x - base_dir.y * rnd.y, base_dir.x * rnd.y + base_dir.y * rnd.x);
        float t = rnd.z * step_px + 1.0;
        for (float m = 0.0; m < N_STEPS; m += 1.0) {
            vec2 suv = round(t * dir) * u_inv_full_res + uv;
            occ += sample_term(p, n, eye_at(suv));
            t += step_px;
        }
    }
    occ *= u_ao_multiplier / (N_DIRS * N_STEPS);
    float a = clamp(1.0 - 2.0 * occ, 0.0, 1.0);
    o_ao = vec4(pow(a, u_pow_exponent), p.z, 0.0, 0.0);
}
