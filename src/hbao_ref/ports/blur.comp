#version 430
// Cross bilateral blur of an AO image guided by linear eye depth: the GLSL port of
// hbao_ref.blur.cross_bilateral_blur (full resolution). One invocation per output pixel, float32.
//
//   w(p, q) = exp(-|q - p|^2 / (2 sigma_s^2) - t^2),  t = (z_q - z_p) k(p),  k = 1 / (sqrt(2) sigma_r(p))
//   A'(p)   = sum_q w a_q / sum_q w b_q,  a_q = valid_q ? clamp(A_q, 0, 1) : 0,  b_q = valid_q
//
// sigma_r(p) = sigma_range * z_p ("relative") or sigma_range ("absolute"); no range term when
// u_use_range == 0 (sigma_range = inf). Border "nearest" repeats the edge texel (value, depth,
// validity); "skip" drops taps outside the image. u_mode: 0 = X pass (writes the normalised pass
// value, 0 at background), 1 = Y pass over that, 2 = the exact (2r+1)^2 filter; modes 1 and 2
// write the final result (1 at background and wherever the weight sum is 0, clamped to [0, 1]).
// Depth and AO are numpy row-major uploads: texelFetch(ivec2(col, row)) is image[row, col].
//
// Geometry terms (docs/blur.md, "Geometry terms"), off unless set:
//   u_use_normal: w *= pow(clamp(dot(n_p, n_q), 0, 1), u_normal_power)   (SVGF's normal weight)
//   u_use_plane:  t = e k, e = (z_q - z_p) + z_q (hx ox + hy oy) + (gx ox + gy oy), the tap's distance
//                 to the centre's tangent plane n_p . (P_q - P_p) / A_p, A_p = n_p . dP/dd (|A_p| >= 1e-6),
//                 (ox, oy) the offset to the texel read (the edge one beyond the border),
//                 hx = nx ax / A, hy = -ny ay / A, gx = nx bx / A, gy = -ny by / A with the camera's
//                 X = (x - cx)(ax d + bx), Y = -(y - cy)(ay d + by).
// Normals: unit eye-space, RGB32F, 0 at background (normalised on the host).

layout(local_size_x = 8, local_size_y = 8) in;

layout(std430, binding = 0) writeonly buffer OutAO { float result[]; };

uniform sampler2D u_ao;        // R32F input AO (mode 0, 2) or the X-pass output (mode 1)
uniform sampler2D u_depth;     // R32F linear eye depth
uniform ivec2 u_size;          // (W, H)
uniform int   u_mode;
uniform int   u_radius;        // r
uniform float u_inv_two_sigma2;  // 1 / (2 sigma_s^2)
uniform int   u_use_range;
uniform int   u_relative;
uniform float u_sigma_range;
uniform int   u_nearest;       // 1: border "nearest"; 0: "skip"
uniform int   u_has_bg_depth;
uniform float u_bg_depth;
uniform sampler2D u_normals;   // RGB32F unit eye-space normals (geometry terms only)
uniform int   u_use_normal;
uniform float u_normal_power;
uniform int   u_use_plane;
uniform vec2  u_c;             // (cx, cy)
uniform vec4  u_unproject;     // (ax, bx, ay, by)

const float TINY = 1.17549435e-38;
const float SIGMA_MAX = 3.40282347e38 / 1e3;   // the reference clamps sigma_r to [tiny, max / 1000]
const float T_MAX = 40.0;                      // exp(-40^2) is 0 in float32: clamping t changes no weight

bool valid_depth(float d) {
    if ((floatBitsToUint(d) & 0x7F800000u) == 0x7F800000u || !(d > 0.0)) return false;
    return u_has_bg_depth == 0 || d < u_bg_depth;
}

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    if (p.x >= u_size.x || p.y >= u_size.y) return;
    int idx = p.y * u_size.x + p.x;
    float zp = texelFetch(u_depth, p, 0).r;
    bool vp = valid_depth(zp);
    if (!vp) { result[idx] = u_mode == 0 ? 0.0 : 1.0; return; }

    float k = 0.0;
    if (u_use_range != 0) {
        float s = u_relative != 0 ? zp * u_sigma_range : u_sigma_range;
        s = clamp(s, TINY, SIGMA_MAX);
        k = 1.0 / (1.41421356237309505 * s);
    }

    vec3 np_ = vec3(0.0);
    float hx = 0.0, hy = 0.0, gx = 0.0, gy = 0.0;
    if (u_use_normal != 0 || u_use_plane != 0) np_ = texelFetch(u_normals, p, 0).rgb;
    if (u_use_plane != 0) {
        vec2 xy = vec2(p) + 0.5;
        float a = np_.x * (xy.x - u_c.x) * u_unproject.x - np_.y * (xy.y - u_c.y) * u_unproject.z - np_.z;
        if (abs(a) < 1e-6) a = a > 0.0 ? 1e-6 : -1e-6;
        hx = np_.x * u_unproject.x / a;  hy = -np_.y * u_unproject.z / a;
        gx = np_.x * u_unproject.y / a;  gy = -np_.y * u_unproject.w / a;
    }

    int r = u_radius;
    ivec2 lo = ivec2(-r), hi = ivec2(r);
    if (u_mode == 0) { lo.y = 0; hi.y = 0; }
    if (u_mode == 1) { lo.x = 0; hi.x = 0; }
    float num = 0.0, den = 0.0;
    for (int dy = lo.y; dy <= hi.y; ++dy) {
        for (int dx = lo.x; dx <= hi.x; ++dx) {
            ivec2 q = p + ivec2(dx, dy);
            bool inside = all(greaterThanEqual(q, ivec2(0))) && all(lessThan(q, u_size));
            if (!inside) {
                if (u_nearest == 0) continue;
                q = clamp(q, ivec2(0), u_size - ivec2(1));
            }
            float zq = texelFetch(u_depth, q, 0).r;
            if (!valid_depth(zq)) continue;          // b_q = 0
            float ln_w = -float(dx * dx + dy * dy) * u_inv_two_sigma2;
            if (u_use_range != 0) {
                float e = zq - zp;
                if (u_use_plane != 0) {
                    vec2 o = vec2(q - p);                // to the texel read
                    e += zq * (hx * o.x + hy * o.y) + (gx * o.x + gy * o.y);
                }
                float t = clamp(e * k, -T_MAX, T_MAX);
                ln_w -= t * t;
            }
            float w = exp(ln_w);
            if (u_use_normal != 0) {
                float c = clamp(dot(np_, texelFetch(u_normals, q, 0).rgb), 0.0, 1.0);
                w *= pow(c, u_normal_power);
            }
            float a = texelFetch(u_ao, q, 0).r;
            if (u_mode != 1) a = clamp(a, 0.0, 1.0);   // the X-pass output is already in [0, 1]
            num += w * a;
            den += w;
        }
    }
    if (u_mode == 0) {
        result[idx] = num / den;                     // den >= 1: the centre tap has weight exp(0)
    } else {
        result[idx] = den > 0.0 ? clamp(num / den, 0.0, 1.0) : 1.0;
    }
}
