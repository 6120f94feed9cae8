#version 430
// HBAO, the sampled estimator of hbao-ref (docs/algorithm.md, steps 1-8), as a GLSL compute shader.
// One invocation per pixel, float32 throughout. Conventions: docs/conventions.md. Every switch of
// HBAOParams is a uniform (docs/algorithm.md, "Port conventions"; the SDK lines they follow are cited
// there): angle_bias_mode, tangent, snapping, offscreen (clamp/skip/edge_depth), step_count, sky_depth,
// contrast; and the N.V estimator of the HBAO+ lineage (docs/algorithm.md, "The N.V estimator", N1-N6):
// estimator, ndotv_bias, power, march_radius_scale, step_count "fixed", march_start, deinterleave,
// small_scale_ao, large_scale_ao.
//
// Inputs
//   u_depth   R32F  (W x H)   linear eye depth d = -Z_eye; texelFetch(ivec2(col, row)) is depth[row, col]
//                             (numpy row-major upload, row 0 = top row of the picture; no flips anywhere).
//   u_normals RGBA32F (W x H) given eye-space normals (xyz), read only when u_has_normals != 0.
//   u_noise   RG32F (w x h)   noise tile: .r rotation fraction u, .g jitter s; pixel (i, j) reads
//                             texel (i % h, j % w). A 1x1 zero texture means noise "none".
// Output
//   ao[row * W + col]         ambient accessibility A in [0, 1] (SSBO, binding 0).
//   stages[...]               with u_dump != 0 (SSBO, binding 1), per pixel 10 + N floats: positions xyz,
//                             normals xyz, radius_px, steps, rotation, jitter, wao_0 .. wao_{N-1}
//                             (docs/stages.md meanings; NaN positions/normals at background). With the
//                             N.V estimator radius_px is the march radius R_m (full-resolution pixels),
//                             steps its n and wao_k the undivided weighted sum of direction k's terms.
//
// Design notes (see docs/glsl_port.md): every difference of eye-space points is formed from the
// depth difference and the integer texel offset, never by subtracting two unprojected positions,
// so that float32 keeps ~1e-7 relative accuracy in D = S - P and in the min_diff tangents; the
// sample position is split into the pixel's integer index plus floor(0.5 + offset), which is
// floor(x) of the continuous position without rounding x itself to float32.
//
// Deliberate bugs, for the negative controls of tests/test_glsl_port.py and docs/porting.md (compile
// with the #define after #version): BUG_ANGLE_CLAMP (angle_bias_mode "angle": tan(t + bias) without the
// SDK's min(t + bias, pi/2) clamp), BUG_EDGE_CLAMP (the edge texel of an off-screen fetch clamped one
// texel short, to size - 2), BUG_NO_BIAS (the angle bias left out), BUG_FLIP_Y (tangent "direction":
// the step's screen y, which points down, used as the v of dPdv, which points up: T = dx dPdu + dy dPdv).

layout(local_size_x = 8, local_size_y = 8) in;

layout(std430, binding = 0) writeonly buffer OutAO { float ao[]; };
layout(std430, binding = 1) writeonly buffer OutStages { float stages[]; };

uniform sampler2D u_depth;
uniform sampler2D u_normals;
uniform sampler2D u_noise;

uniform ivec2 u_size;           // (W, H)
uniform vec4  u_cam;            // (fx, fy, cx, cy)
uniform int   u_ortho;          // 1: orthographic
uniform float u_radius;         // eye-space R
uniform int   u_directions;     // N
uniform int   u_steps;          // maximum samples per direction
uniform float u_cos_bias;       // cos(angle bias)
uniform float u_sin_bias;       // sin(angle bias)
uniform float u_tan_bias;       // tan(angle bias)
uniform int   u_bias_tangent;   // angle_bias_mode: 0 "angle", 1 "tangent" (tan h0 = tan t + tan bias)
uniform int   u_tangent_dir;    // tangent: 0 "slice", 1 "direction" (one tangent per direction, SDK update)
uniform int   u_snap_step;      // snapping: 0 "sample", 1 "step" (round(jitter step dir) + m round(step dir))
uniform int   u_quadratic;      // 1: W(r) = 1 - r^2; 0: W = 1
uniform int   u_offscreen;      // 0 "skip", 1 "clamp" (the edge texel's own point), 2 "edge_depth"
uniform int   u_sdk_steps;      // step_count: 0 "floor", 1 "sdk"
uniform float u_max_radius_px;  // "floor": projected-radius cap in pixels (min(max_radius_px, 1e15))
uniform int   u_has_max_radius; // "sdk": 1 when max_radius_px is set ...
uniform float u_max_radius;     // ... and its value (cuts the step count, the SDK's MaxRadiusPixels)
uniform int   u_has_bg_depth;   // 1: depth >= u_bg_depth is background
uniform float u_bg_depth;
uniform int   u_has_sky;        // 1: background texels read as geometry at u_sky_depth (sky_depth)
uniform float u_sky_depth;
uniform float u_contrast;       // output clamp(1 - contrast (1 - A), 0, 1)
uniform int   u_has_normals;    // 1: u_normals holds given normals
uniform int   u_dump;           // 1: write the stages buffer
uniform int   u_ndotv;          // estimator: 0 "horizon", 1 "ndotv"
uniform float u_ndotv_bias;     // ndotv_bias (HBAO+'s NDotVBias)
uniform float u_power;          // power: A ** power, last
uniform float u_march_scale;    // march_radius_scale: R_m = scale * R_px
uniform int   u_fixed_steps;    // step_count "fixed": always u_steps samples, no cut, no early out
uniform int   u_march_pixel;    // march_start: 0 "step" (m + 1 + s) step, 1 "pixel" 1 + (m + s) step
uniform int   u_grid;           // deinterleave: 1, or 4 (the march on the pixel's quarter-resolution layer)
uniform int   u_has_small_scale;// 1: small_scale_ao set (the first sample weighs 2 u_small_scale)
uniform float u_small_scale;
uniform float u_large_scale;    // large_scale_ao: the weight of samples 2..n

const float TINY = 1.17549435e-38;   // float32 smallest normal (the reference's finfo(dtype).tiny)
const float TWO_PI = 6.28318530717958647692;
const float HALF_PI = 1.57079632679489661923;
const float MAX_RADIUS_PX = 1e15;
const float MIN_NORMAL_LENGTH = 1e-6;

const float Y_SIGN = -1.0;           // eye space: y up, screen rows down
#ifdef BUG_FLIP_Y
const float V_SIGN = 1.0;            // the bug: the step's screen y (down) taken as the tangent's v (up)
#else
const float V_SIGN = -1.0;           // T = dx dPdu + dy_up dPdv, dy_up = -dy
#endif

float pos_inf() { return uintBitsToFloat(0x7F800000u); }
float qnan() { return uintBitsToFloat(0x7FC00000u); }

// ------------------------------------------------------------------ depth, background, geometry

bool non_finite(float v) {
    // Exponent all ones: +-inf or NaN. Tested on the bits so no compiler assumption about NaN applies.
    return (floatBitsToUint(v) & 0x7F800000u) == 0x7F800000u;
}

bool is_background(float d) {
    if (non_finite(d) || !(d > 0.0)) return true;
    return u_has_bg_depth != 0 && d >= u_bg_depth;
}

float depth_at(ivec2 t) { return texelFetch(u_depth, t, 0).r; }  // t = (col, row)

bool inside(ivec2 q) { return all(greaterThanEqual(q, ivec2(0))) && all(lessThan(q, u_size)); }

ivec2 edge_texel(ivec2 q) {
#ifdef BUG_EDGE_CLAMP
    return clamp(q, ivec2(0), u_size - ivec2(2));   // the bug: one texel short of the edge
#else
    return clamp(q, ivec2(0), u_size - ivec2(1));
#endif
}

// What a fetch of texel q sees (hbao_ref/reference/estimator.py, _fetch): inside the image its depth
// (background: sky_depth, or not usable); outside, with offscreen "edge_depth", the depth of the
// clamped edge texel (q keeps its own off-screen centre for the unprojection); else not usable.
bool fetch_depth(ivec2 q, out float dq) {
    if (!inside(q)) {
        if (u_offscreen != 2) { dq = 0.0; return false; }
        q = edge_texel(q);
    }
    dq = depth_at(q);
    if (is_background(dq)) {
        if (u_has_sky == 0) return false;
        dq = u_sky_depth;
    }
    return true;
}

// Unprojection coefficients: X = (x - cx)(ax d + bx), Y = -(y - cy)(ay d + by).
vec4 unproj_coef() {
    if (u_ortho != 0) return vec4(0.0, 1.0 / u_cam.x, 0.0, 1.0 / u_cam.y);
    return vec4(1.0 / u_cam.x, 0.0, 1.0 / u_cam.y, 0.0);
}

// Eye-space position of pixel centre (col, row) at depth d (step 1).
vec3 unproject(ivec2 p, float d) {
    vec4 c = unproj_coef();
    float x = float(p.x) + 0.5, y = float(p.y) + 0.5;
    return vec3((x - u_cam.z) * (c.x * d + c.y), Y_SIGN * (y - u_cam.w) * (c.z * d + c.w), -d);
}

// Q - P for the texel q = p + off with depth dq, P at texel p with depth dp, without cancellation:
//   X_q - X_p = off.x (ax dq + bx) + (x_p - cx) ax (dq - dp), likewise Y (negated), Z = -(dq - dp).
vec3 eye_diff(ivec2 p, float dp, ivec2 off, float dq) {
    vec4 c = unproj_coef();
    float dd = dq - dp;
    float x = float(p.x) + 0.5 - u_cam.z, y = float(p.y) + 0.5 - u_cam.w;
    return vec3(float(off.x) * (c.x * dq + c.y) + x * c.x * dd,
                Y_SIGN * (float(off.y) * (c.z * dq + c.w) + y * c.z * dd),
                -dd);
}

// Q - P where Q is the point of the tangent plane (normal n through P) on the view ray of texel
// p + off (the SDK's tangent_eye_pos; reference _plane_point); ok = false when the ray does not face
// the plane. Rays: Q(t) = b_q + t dir_q with dir = ((x - cx) ax, -(y - cy) ay, -1), b = ((x - cx) bx,
// -(y - cy) by, 0); so Q - P = off_b + (t - dp) dir_p + t off_ray, t - dp = -(n.off_b + dp n.off_ray) / (n.dir_q),
// free of cancellation.
vec3 plane_diff(ivec2 p, float dp, ivec2 off, vec3 n, out bool ok) {
    vec4 c = unproj_coef();
    float x = float(p.x) + 0.5 - u_cam.z, y = float(p.y) + 0.5 - u_cam.w;
    vec3 dir_p = vec3(x * c.x, Y_SIGN * y * c.z, -1.0);
    vec3 off_ray = vec3(float(off.x) * c.x, Y_SIGN * float(off.y) * c.z, 0.0);
    vec3 off_b = vec3(float(off.x) * c.y, Y_SIGN * float(off.y) * c.w, 0.0);
    float A = dot(n, dir_p + off_ray);
    ok = A < 0.0;
    if (!ok) return vec3(0.0);
    float tdp = -(dot(n, off_b) + dp * dot(n, off_ray)) / A;
    return off_b + tdp * dir_p + (dp + tdp) * off_ray;
}

vec3 view_vector(vec3 P) {
    if (u_ortho != 0) return vec3(0.0, 0.0, 1.0);
    float l = length(P);
    if (!(l > 0.0) || non_finite(l)) return vec3(0.0, 0.0, 1.0);
    return -P / l;
}

// Normalise v; ok = false when its length is zero or not finite (geometry._normalise).
vec3 unit_or(vec3 v, out bool ok) {
    float m = max(abs(v.x), max(abs(v.y), abs(v.z)));
    ok = m > 0.0 && !non_finite(m);
    if (!ok) return vec3(0.0);
    vec3 s = v / m;               // scaled first: no overflow or underflow in the squares
    float l = sqrt(dot(s, s));
    return s / l;
}

// The SDK's min_diff of two candidate one-sided differences: the shorter, V1 only if strictly shorter.
vec3 pick_min(vec3 v1, bool ok1, vec3 v2, bool ok2, out bool ok) {
    ok = ok1 || ok2;
    if (ok1 && ok2) return dot(v1, v1) < dot(v2, v2) ? v1 : v2;
    return ok1 ? v1 : v2;
}

// SDK min_diff along one axis: V1 = P[+step] - P, V2 = P - P[-step]; neighbours as fetch_depth sees
// them (outside the image or in the background unused, except by edge_depth and sky_depth).
vec3 min_diff(ivec2 p, float dp, ivec2 stp, out bool ok) {
    float da, db;
    bool oka = fetch_depth(p + stp, da), okb = fetch_depth(p - stp, db);
    vec3 v1 = oka ? eye_diff(p, dp, stp, da) : vec3(0.0);
    vec3 v2 = okb ? -eye_diff(p, dp, -stp, db) : vec3(0.0);
    return pick_min(v1, oka, v2, okb, ok);
}

// min_diff of the tangent-plane points (plane_diff) along one axis.
vec3 plane_min_diff(ivec2 p, float dp, ivec2 stp, vec3 n, out bool ok) {
    bool oka, okb;
    vec3 v1 = plane_diff(p, dp, stp, n, oka);
    vec3 v2 = -plane_diff(p, dp, -stp, n, okb);
    return pick_min(v1, oka, v2, okb, ok);
}

// Reconstructed face normal (step 2; geometry.reconstruct_normals), facing the camera.
vec3 reconstruct_normal(ivec2 p, float dp, vec3 V) {
    bool ok_u, ok_v, ok_n, ok_t, ok_m;
    vec3 tu = min_diff(p, dp, ivec2(1, 0), ok_u);     // dP/dx: toward increasing column
    vec3 tv = min_diff(p, dp, ivec2(0, -1), ok_v);    // dP/dy_up: toward decreasing row (up)
    vec3 n = vec3(0.0);
    ok_n = false;
    if (ok_u && ok_v) {
        bool a, b;
        vec3 uu = unit_or(tu, a), vv = unit_or(tv, b);   // scale-free: same direction as tu x tv
        n = unit_or(cross(uu, vv), ok_n);
        ok_n = ok_n && a && b;
    }
    if (!ok_n) {
        vec3 t = unit_or(ok_u ? tu : tv, ok_t);
        ok_t = ok_t && (ok_u || ok_v);
        vec3 m = unit_or(V - dot(V, t) * t, ok_m);
        n = (ok_t && ok_m) ? m : V;
    }
    if (dot(n, V) < 0.0) n = -n;
    return n;
}

// The normal used (step 2): a given one cleaned by the documented rule, else reconstructed.
vec3 used_normal(ivec2 p, float dp, vec3 V) {
    if (u_has_normals != 0) {
        vec3 g = texelFetch(u_normals, p, 0).xyz;
        bool finite = !(non_finite(g.x) || non_finite(g.y) || non_finite(g.z));
        if (finite) {
            float m = max(abs(g.x), max(abs(g.y), abs(g.z)));
            vec3 s = m > 0.0 ? g / m : vec3(0.0);
            float l = m * sqrt(dot(s, s));   // |g| without overflow
            if (m > 0.0 && !non_finite(l) && l >= MIN_NORMAL_LENGTH) {
                vec3 n = s / sqrt(dot(s, s));
                if (dot(n, V) < 0.0) n = -n;
                return n;
            }
        }
    }
    return reconstruct_normal(p, dp, V);
}

// tangent="direction": the SDK's tangent basis dPdu (per texel right), dPdv (per texel up), from
// min_diff (reference direction_tangents). Given normals: the neighbours are the tangent-plane points
// on their rays where the ray faces the plane, else the fetched points; reconstructed normals: the
// fetched points, an axis without any taking the tangent-plane points of the normal used.
void direction_tangents(ivec2 p, float dp, vec3 n, out vec3 tu, out bool ok_u, out vec3 tv, out bool ok_v) {
    ivec2 offs[4] = ivec2[4](ivec2(1, 0), ivec2(-1, 0), ivec2(0, -1), ivec2(0, 1));
    vec3 dpl[4], dft[4];
    bool okpl[4], okft[4];
    for (int a = 0; a < 4; ++a) {
        dpl[a] = plane_diff(p, dp, offs[a], n, okpl[a]);
        float dq;
        okft[a] = fetch_depth(p + offs[a], dq);
        dft[a] = okft[a] ? eye_diff(p, dp, offs[a], dq) : vec3(0.0);
    }
    if (u_has_normals != 0) {
        vec3 nb[4];
        bool okn[4];
        for (int a = 0; a < 4; ++a) { okn[a] = okpl[a] || okft[a]; nb[a] = okpl[a] ? dpl[a] : dft[a]; }
        tu = pick_min(nb[0], okn[0], -nb[1], okn[1], ok_u);
        tv = pick_min(nb[2], okn[2], -nb[3], okn[3], ok_v);
    } else {
        tu = pick_min(dft[0], okft[0], -dft[1], okft[1], ok_u);
        tv = pick_min(dft[2], okft[2], -dft[3], okft[3], ok_v);
        if (!ok_u) tu = pick_min(dpl[0], okpl[0], -dpl[1], okpl[1], ok_u);
        if (!ok_v) tv = pick_min(dpl[2], okpl[2], -dpl[3], okpl[3], ok_v);
    }
}

// The biased horizon started at the tangent of elevation t (sin t, cos t >= 0), by angle_bias_mode
// (reference biased_horizon): returns (tan h0, sin h0). "angle": h0 = min(t + bias, 90 deg), 90 deg
// giving sin h0 = 1 and tan h0 = +inf exactly; "tangent": tan h0 = tan t + tan(bias).
vec2 biased_horizon(float sin_t, float cos_t) {
    float bias_s = u_sin_bias, bias_c = u_cos_bias, bias_t = u_tan_bias;
#ifdef BUG_NO_BIAS
    bias_s = 0.0; bias_c = 1.0; bias_t = 0.0;
#endif
    if (u_bias_tangent == 0) {
        float s = sin_t * bias_c + cos_t * bias_s;
        float c = cos_t * bias_c - sin_t * bias_s;
#ifdef BUG_ANGLE_CLAMP
        return vec2(s / c, s);   // the bug: tan(t + bias) without the SDK's min(t + bias, pi/2)
#endif
        if (sin_t >= bias_c) return vec2(pos_inf(), 1.0);
        return vec2(c > 0.0 ? s / c : (s > 0.0 ? pos_inf() : -pos_inf()), s);
    }
    float num = sin_t + bias_t * cos_t;   // tan h0 = num / cos_t
    float s = num / sqrt(num * num + cos_t * cos_t);
    return vec2(cos_t > 0.0 ? num / cos_t : (num > 0.0 ? pos_inf() : -pos_inf()), s);
}

// Round half away from zero (the SDK's round in snap_uv_offset; GLSL's round() leaves .5 open).
vec2 round_away(vec2 v) { return sign(v) * floor(abs(v) + vec2(0.5)); }

// The texel of sample m (0-based) of direction dir, by the snapping switch.
ivec2 sample_texel(ivec2 p, int m, float jit, float step_px, vec2 dir, vec2 jstep, vec2 sstep) {
    if (u_snap_step != 0) return p + ivec2(jstep + float(m + 1) * sstep);
    float dist = (float(m + 1) + jit) * step_px;
    // floor(j + 0.5 + dist dx) = j + floor(0.5 + dist dx) exactly.
    return p + ivec2(floor(vec2(0.5) + dist * dir));
}

// The depth a sample at texel q reads (false: the sample is ignored), by the off-screen rule (step 7).
bool sample_depth(inout ivec2 q, out float dq) {
    if (!inside(q)) {
        if (u_offscreen == 0) { dq = 0.0; return false; }
        if (u_offscreen == 1) q = clamp(q, ivec2(0), u_size - ivec2(1));   // the edge texel's own point
    }
    return fetch_depth(q, dq);   // "edge_depth": q keeps its off-screen centre, the edge texel's depth
}

void dump(int out_index, vec3 P, vec3 n, float rpx, float nsteps, float rot, float jit) {
    if (u_dump == 0) return;
    int b = out_index * (10 + u_directions);
    stages[b + 0] = P.x; stages[b + 1] = P.y; stages[b + 2] = P.z;
    stages[b + 3] = n.x; stages[b + 4] = n.y; stages[b + 5] = n.z;
    stages[b + 6] = rpx; stages[b + 7] = nsteps; stages[b + 8] = rot; stages[b + 9] = jit;
    for (int k = 0; k < u_directions; ++k) stages[b + 10 + k] = 0.0;
}

// ------------------------------------------------------------------ the N.V estimator (HBAO+ lineage)

// The texel a sample of the layer march reads (N5): the layer of pixel p holds the full-resolution
// texels a + g q (a = p mod g); q outside the layer is clamped inside it.
ivec2 layer_clamp(ivec2 p, ivec2 q) {
    ivec2 a = p % u_grid;
    ivec2 count = (u_size - a + ivec2(u_grid - 1)) / u_grid;   // ceil((size - a) / g) texels in the layer
    ivec2 qi = (q - a) / u_grid;   // exact, negatives included: q - a is a multiple of g
    return a + u_grid * clamp(qi, ivec2(0), count - ivec2(1));
}

// Depth a sample at texel q of pixel p's march reads (false: the term is 0), by the off-screen rule (N5).
bool ndotv_sample_depth(ivec2 p, inout ivec2 q, out float dq) {
    if (!inside(q)) {
        if (u_offscreen == 0) { dq = 0.0; return false; }
        ivec2 c = layer_clamp(p, q);
        if (u_offscreen == 1) q = c;                           // the layer-clamped texel's own point
        dq = depth_at(c);                                       // "edge_depth": q keeps its own centre
        if (is_background(dq)) {
            if (u_has_sky == 0) return false;
            dq = u_sky_depth;
        }
        return true;
    }
    return fetch_depth(q, dq);
}

void ndotv_main(ivec2 p, int out_index, float dp, vec3 P, vec3 n, float rpx_raw, float rot, float jit) {
    // N2: the march radius, clamped by max_radius_px ("floor", "fixed"), on the layer grid.
    float rm = u_march_scale * rpx_raw;
    float g = float(u_grid);
    if (u_sdk_steps == 0) rm = min(rm, u_max_radius_px);
    float rg = rm / g;
    // N3: the step count and step length in grid texels.
    int nsteps;
    float step_g;
    if (u_fixed_steps != 0) {
        nsteps = u_steps;
        step_g = rg / float(u_steps + 1);
    } else if (u_sdk_steps == 0) {
        nsteps = rg < 1.0 ? 0 : int(min(float(u_steps), floor(rg)));
        step_g = rg / float(nsteps + 1);
    } else {
        float mg = u_max_radius / g;
        float fn = min(float(u_steps), rg);
        step_g = rg / (fn + 1.0);
        if (u_has_max_radius != 0 && mg / step_g < fn) {
            fn = max(floor(mg / step_g + jit), 1.0);
            step_g = mg / fn;
        }
        nsteps = rg <= 1.0 ? 0 : int(floor(fn));
    }
    dump(out_index, P, n, rm, float(nsteps), rot, jit);
    if (nsteps == 0) { ao[out_index] = 1.0; return; }

    float inv_r = 1.0 / u_radius;
    float bias = u_ndotv_bias;
    float total = 0.0;
    for (int k = 0; k < u_directions; ++k) {
        float theta = (TWO_PI * (float(k) + rot)) / float(u_directions);
        vec2 dir = vec2(cos(theta), -sin(theta));    // screen step (dx, dy), y down
        float wao = 0.0;
        for (int m = 0; m < nsteps; ++m) {
            // N4: each sample snapped on its own from the pixel, the texel containing the point.
            float t = u_march_pixel != 0 ? 1.0 + (float(m) + jit) * step_g : (float(m + 1) + jit) * step_g;
            ivec2 q = p + u_grid * ivec2(floor(vec2(0.5) + t * dir));
            float dq;
            if (!ndotv_sample_depth(p, q, dq)) continue;
            if (!(abs(dq - dp) * inv_r < 1.0)) continue;   // |V| >= R: W = 0
            vec3 D = eye_diff(p, dp, q - p, dq) * inv_r;   // V / R
            float r2 = dot(D, D);
            if (!(r2 < 1.0) || !(r2 > 0.0)) continue;       // beyond R, or V = 0: the term is 0
            float c = dot(n, D) / sqrt(r2);
            float w = u_quadratic != 0 ? 1.0 - r2 : 1.0;
            float wm = u_has_small_scale == 0 ? 1.0 : (m == 0 ? 2.0 * u_small_scale : u_large_scale);
            wao += wm * clamp(c - bias, 0.0, 1.0) * w;
        }
        if (u_dump != 0) stages[out_index * (10 + u_directions) + 10 + k] = wao;
        total += wao;
    }
    // N6: the mean over every sample, over (1 - bias), then 1 - 2 contrast AO, then the power.
    float occ = total / float(u_directions * nsteps) / (1.0 - bias);
    float a = clamp(1.0 - 2.0 * u_contrast * occ, 0.0, 1.0);
    ao[out_index] = a > 0.0 ? pow(a, u_power) : 0.0;
}

// ------------------------------------------------------------------ the estimator

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);   // (col, row)
    if (p.x >= u_size.x || p.y >= u_size.y) return;
    int out_index = p.y * u_size.x + p.x;

    // Step 4 (read first: the SDK's step count takes the jitter): rotation and jitter.
    ivec2 ns = textureSize(u_noise, 0);
    ivec2 np = (u_ndotv != 0 && u_grid > 1) ? p % u_grid : p;   // N5: a layer's pixels share the texel of (i mod 4, j mod 4)
    vec2 rs = texelFetch(u_noise, ivec2(np.x % ns.x, np.y % ns.y), 0).rg;
    float rot = rs.r, jit = rs.g;

    float dp = depth_at(p);
    if (is_background(dp)) {
        ao[out_index] = 1.0;
        dump(out_index, vec3(qnan()), vec3(qnan()), 0.0, 0.0, rot, jit);
        return;
    }

    // Steps 1-2: P and its normal.
    vec3 P = unproject(p, dp);
    vec3 V = view_vector(P);
    vec3 n = used_normal(p, dp, V);
    float nV = dot(n, V);

    // Step 3: projected radius, step count.
    float rpx;
    if (u_ortho != 0) {
        rpx = u_radius * u_cam.y;
    } else {
        float rf = u_radius * u_cam.y;
        rpx = rf / max(dp, rf / MAX_RADIUS_PX);
    }
    if (u_ndotv != 0) { ndotv_main(p, out_index, dp, P, n, rpx, rot, jit); return; }
    int nsteps;
    float step_px;
    if (u_sdk_steps == 0) {
        rpx = min(rpx, u_max_radius_px);
        nsteps = rpx < 1.0 ? 0 : int(min(float(u_steps), floor(rpx)));
        step_px = rpx / float(nsteps + 1);
    } else {
        // The SDK's ComputeSteps: n = min(steps, R_px) unfloored, step = R_px / (n + 1), cut by MaxRadiusPixels.
        float fn = min(float(u_steps), rpx);
        step_px = rpx / (fn + 1.0);
        if (u_has_max_radius != 0 && u_max_radius / step_px < fn) {
            fn = max(floor(u_max_radius / step_px + jit), 1.0);
            step_px = u_max_radius / fn;
        }
        nsteps = rpx <= 1.0 ? 0 : int(floor(fn));
    }
    dump(out_index, P, n, rpx, float(nsteps), rot, jit);
    if (nsteps == 0) { ao[out_index] = 1.0; return; }

    vec3 tu = vec3(0.0), tv = vec3(0.0);
    bool ok_u = false, ok_v = false;
    if (u_tangent_dir != 0) direction_tangents(p, dp, n, tu, ok_u, tv, ok_v);

    float inv_r = 1.0 / u_radius;
    float total = 0.0;
    for (int k = 0; k < u_directions; ++k) {
        float theta = (TWO_PI * (float(k) + rot)) / float(u_directions);
        vec2 dir = vec2(cos(theta), -sin(theta));    // screen step (dx, dy), y down
        vec2 jstep = round_away(jit * step_px * dir), sstep = round_away(step_px * dir);
        float wao = 0.0;
        if (u_tangent_dir != 0) {
            // The SDK's normal mode: one tangent per direction, the update on raw elevations.
            vec2 u = u_snap_step != 0 ? sstep : step_px * dir;
            vec3 T = (ok_u ? u.x * tu : vec3(0.0)) + (ok_v ? V_SIGN * u.y * tv : vec3(0.0));
            float Txy = length(T.xy);
            if (Txy == 0.0 && T.z == 0.0) continue;   // no tangent: no sample rises
            float Tl = length(T);
            vec2 h = biased_horizon(T.z / Tl, Txy / Tl);
            float tan_h = h.x, sin_h = h.y;
            for (int m = 0; m < nsteps; ++m) {
                ivec2 q = sample_texel(p, m, jit, step_px, dir, jstep, sstep);
                float dq;
                if (!sample_depth(q, dq)) continue;
                if (!(abs(dq - dp) * inv_r < 1.0)) continue;
                vec3 D = eye_diff(p, dp, q - p, dq) * inv_r;   // D' = (S - P) / R
                float r2 = dot(D, D);
                if (!(r2 < 1.0) || !(r2 > TINY)) continue;
                float Dxy = length(D.xy);
                float tan_S = Dxy > 0.0 ? D.z / Dxy : (D.z > 0.0 ? pos_inf() : -pos_inf());
                if (tan_S > tan_h) {
                    float sin_S = D.z / sqrt(r2);
                    float w = u_quadratic != 0 ? 1.0 - r2 : 1.0;
                    wao += w * (sin_S - sin_h);
                    tan_h = tan_S;
                    sin_h = sin_S;
                }
            }
        } else {
            float a_max = 0.0;
            for (int m = 0; m < nsteps; ++m) {
                ivec2 q = sample_texel(p, m, jit, step_px, dir, jstep, sstep);
                float dq;
                if (!sample_depth(q, dq)) continue;
                // |D'.z| >= 1 means r >= 1: skip before anything can overflow.
                if (!(abs(dq - dp) * inv_r < 1.0)) continue;
                vec3 D = eye_diff(p, dp, q - p, dq) * inv_r;   // D' = (S - P) / R
                float r2 = dot(D, D);
                if (!(r2 < 1.0) || !(r2 > TINY)) continue;
                float sin_phi = D.z / sqrt(r2);
                // Step 5: tangent in the sample's slice span(V, D): T = (n.V) D - (n.D) V, then the bias.
                vec3 T = nV * D - dot(n, D) * V;
                float T2 = dot(T, T);
                if (!(T2 > 0.0)) continue;
                float inv_T = 1.0 / sqrt(T2);
                float sin_tb = biased_horizon(T.z * inv_T, length(T.xy) * inv_T).y;
                float a = sin_phi - sin_tb;
                // Step 6.4: per-sample attenuation recurrence.
                if (a > a_max) {
                    float w = u_quadratic != 0 ? 1.0 - r2 : 1.0;
                    wao += w * (a - a_max);
                    a_max = a;
                }
            }
        }
        if (u_dump != 0) stages[out_index * (10 + u_directions) + 10 + k] = wao;
        total += wao;
    }
    ao[out_index] = clamp(1.0 - u_contrast * (total / float(u_directions)), 0.0, 1.0);
}
