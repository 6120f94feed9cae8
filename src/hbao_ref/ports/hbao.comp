#version 430
// HBAO, the sampled estimator of hbao-ref (docs/algorithm.md, steps 1-8), as a GLSL compute shader.
// One invocation per pixel, float32 throughout. Conventions: docs/conventions.md.
//
// Inputs
//   u_depth   R32F  (W x H)   linear eye depth d = -Z_eye; texelFetch(ivec2(col, row)) is depth[row, col]
//                             (numpy row-major upload, row 0 = top row of the picture; no flips anywhere).
//   u_normals RGBA32F (W x H) given eye-space normals (xyz), read only when u_has_normals != 0.
//   u_noise   RG32F (w x h)   noise tile: .r rotation fraction u, .g jitter s; pixel (i, j) reads
//                             texel (i % h, j % w). A 1x1 zero texture means noise "none".
// Output
//   ao[row * W + col]         ambient accessibility A in [0, 1] (SSBO, binding 0).
//
// Design notes (see docs/glsl_port.md): every difference of eye-space points is formed from the
// depth difference and the integer texel offset, never by subtracting two unprojected positions,
// so that float32 keeps ~1e-7 relative accuracy in D = S - P and in the min_diff tangents; the
// sample position is split into the pixel's integer index plus floor(0.5 + offset), which is
// floor(x) of the continuous position without rounding x itself to float32.

layout(local_size_x = 8, local_size_y = 8) in;

layout(std430, binding = 0) writeonly buffer OutAO { float ao[]; };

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
uniform int   u_quadratic;      // 1: W(r) = 1 - r^2; 0: W = 1
uniform int   u_clamp;          // 1: off-screen samples clamp to the edge texel; 0: skipped
uniform float u_max_radius_px;  // projected-radius cap in pixels (min(max_radius_px, 1e15))
uniform int   u_has_bg_depth;   // 1: depth >= u_bg_depth is background
uniform float u_bg_depth;
uniform int   u_has_normals;    // 1: u_normals holds given normals

const float TINY = 1.17549435e-38;   // float32 smallest normal (the reference's finfo(dtype).tiny)
const float TWO_PI = 6.28318530717958647692;
const float MAX_RADIUS_PX = 1e15;
const float MIN_NORMAL_LENGTH = 1e-6;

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

// Unprojection coefficients: X = (x - cx)(ax d + bx), Y = -(y - cy)(ay d + by).
vec4 unproj_coef() {
    if (u_ortho != 0) return vec4(0.0, 1.0 / u_cam.x, 0.0, 1.0 / u_cam.y);
    return vec4(1.0 / u_cam.x, 0.0, 1.0 / u_cam.y, 0.0);
}

// Eye-space position of pixel centre (col, row) at depth d (step 1).
vec3 unproject(ivec2 p, float d) {
    vec4 c = unproj_coef();
    float x = float(p.x) + 0.5, y = float(p.y) + 0.5;
    return vec3((x - u_cam.z) * (c.x * d + c.y), -(y - u_cam.w) * (c.z * d + c.w), -d);
}

// Q - P for the texel q = p + off with depth dq, P at texel p with depth dp, without cancellation:
//   X_q - X_p = off.x (ax dq + bx) + (x_p - cx) ax (dq - dp), likewise Y (negated), Z = -(dq - dp).
vec3 eye_diff(ivec2 p, float dp, ivec2 off, float dq) {
    vec4 c = unproj_coef();
    float dd = dq - dp;
    float x = float(p.x) + 0.5 - u_cam.z, y = float(p.y) + 0.5 - u_cam.w;
    return vec3(float(off.x) * (c.x * dq + c.y) + x * c.x * dd,
                -(float(off.y) * (c.z * dq + c.w) + y * c.z * dd),
                -dd);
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

// SDK min_diff along one axis: V1 = P[+step] - P, V2 = P - P[-step]; V1 only if strictly shorter.
// Neighbours outside the image or in the background are not used. ok = false when neither exists.
vec3 min_diff(ivec2 p, float dp, ivec2 stp, out bool ok) {
    ivec2 a = p + stp, b = p - stp;
    bool oka = all(greaterThanEqual(a, ivec2(0))) && all(lessThan(a, u_size));
    bool okb = all(greaterThanEqual(b, ivec2(0))) && all(lessThan(b, u_size));
    vec3 v1 = vec3(0.0), v2 = vec3(0.0);
    if (oka) { float da = depth_at(a); oka = !is_background(da); if (oka) v1 = eye_diff(p, dp, stp, da); }
    if (okb) { float db = depth_at(b); okb = !is_background(db); if (okb) v2 = -eye_diff(p, dp, -stp, db); }
    ok = oka || okb;
    if (oka && okb) return dot(v1, v1) < dot(v2, v2) ? v1 : v2;
    return oka ? v1 : v2;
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

// ------------------------------------------------------------------ the estimator

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);   // (col, row)
    if (p.x >= u_size.x || p.y >= u_size.y) return;
    int out_index = p.y * u_size.x + p.x;

    float dp = depth_at(p);
    if (is_background(dp)) { ao[out_index] = 1.0; return; }

    // Step 3: projected radius, step count.
    float rpx;
    if (u_ortho != 0) {
        rpx = u_radius * u_cam.y;
    } else {
        float rf = u_radius * u_cam.y;
        rpx = rf / max(dp, rf / MAX_RADIUS_PX);
    }
    rpx = min(rpx, u_max_radius_px);
    if (rpx < 1.0) { ao[out_index] = 1.0; return; }
    int nsteps = int(min(float(u_steps), floor(rpx)));
    float step_px = rpx / float(nsteps + 1);

    // Steps 1-2: P and its normal.
    vec3 P = unproject(p, dp);
    vec3 V = view_vector(P);
    vec3 n = used_normal(p, dp, V);
    float nV = dot(n, V);

    // Step 4: rotation and jitter.
    ivec2 ns = textureSize(u_noise, 0);
    vec2 rs = texelFetch(u_noise, ivec2(p.x % ns.x, p.y % ns.y), 0).rg;
    float rot = rs.r, jit = rs.g;

    float inv_r = 1.0 / u_radius;
    float total = 0.0;
    for (int k = 0; k < u_directions; ++k) {
        float theta = (TWO_PI * (float(k) + rot)) / float(u_directions);
        vec2 dir = vec2(cos(theta), -sin(theta));    // screen step (dx, dy), y down
        float a_max = 0.0, wao = 0.0;
        for (int m = 0; m < nsteps; ++m) {
            float dist = (float(m + 1) + jit) * step_px;
            // Step 6.1: snap. floor(j + 0.5 + dist dx) = j + floor(0.5 + dist dx) exactly.
            ivec2 q = p + ivec2(floor(vec2(0.5) + dist * dir));
            // Step 7: off-screen.
            bool inside = all(greaterThanEqual(q, ivec2(0))) && all(lessThan(q, u_size));
            if (!inside) {
                if (u_clamp == 0) continue;
                q = clamp(q, ivec2(0), u_size - ivec2(1));
            }
            float dq = depth_at(q);
            if (is_background(dq)) continue;          // background never occludes
            // |D'.z| >= 1 means r >= 1: skip before anything can overflow.
            if (!(abs(dq - dp) * inv_r < 1.0)) continue;
            vec3 D = eye_diff(p, dp, q - p, dq) * inv_r;   // D' = (S - P) / R
            float r2 = dot(D, D);
            if (!(r2 < 1.0) || !(r2 > TINY)) continue;
            float sin_phi = D.z / sqrt(r2);
            // Step 5: tangent in the sample's slice span(V, D): T = (n.V) D - (n.D) V; bias added to the angle.
            vec3 T = nV * D - dot(n, D) * V;
            float T2 = dot(T, T);
            if (!(T2 > 0.0)) continue;
            float inv_T = 1.0 / sqrt(T2);
            float sin_t = T.z * inv_T;
            float cos_t = length(T.xy) * inv_T;
            float sin_tb = sin_t > u_cos_bias ? 1.0 : sin_t * u_cos_bias + cos_t * u_sin_bias;
            float a = sin_phi - sin_tb;
            // Step 6.4: per-sample attenuation recurrence.
            if (a > a_max) {
                float w = u_quadratic != 0 ? 1.0 - r2 : 1.0;
                wao += w * (a - a_max);
                a_max = a;
            }
        }
        total += wao;
    }
    ao[out_index] = clamp(1.0 - total / float(u_directions), 0.0, 1.0);
}
