/* A straightforward float32 C loop of the hbao-ref pipeline: the yardstick of docs/performance.md.
 *
 * Built by bench/c_baseline.py with gcc -O3 -march=native (no -ffast-math, no hand vectorisation),
 * once as is (one thread) and once with -fopenmp, which splits the row loops of the AO, of both
 * blur passes and of the half-resolution steps across threads (the `#pragma omp` lines; every
 * pixel is computed alone, so both builds give the same bits). bench/perf.py times it beside
 * hbao_ref; tests/test_c_loop.py holds it equal to hbao_ref's float32 results to float32
 * tolerance, and the OpenMP build equal to the serial one. Not used by the package.
 *
 * Everything is float (cosf, sinf, sqrtf, expf). Two formulations of the march (docs/algorithm.md):
 *
 *  - formulation 0, hbao-ref's default (HBAOParams()): the tangent of each sample's own slice,
 *    T = (n.V) D - (n.D) V, the angle bias on the angle, sin(t + b) = sin t cos b + cos t sin b;
 *  - formulation 1, the seed's (HBAOParams(angle_bias_mode="tangent", tangent="direction")): one
 *    tangent per direction, T = dx dPdu - dy dPdv, the bias on tan (tan h0 = tan t + tan b), the
 *    SDK's update (a sample counts when sin S - sin h0 > a_max).
 *
 * Both: perspective camera, the caller's per-pixel noise (rotation fraction, jitter), samples at
 * (s + 1 + jitter) * step snapped from the pixel's centre (snapping="sample"), clamp to the edge
 * (offscreen="clamp"), falloff 1 - r^2, step count min(steps, floor(R_px)). Given normals (default
 * formulation) or given dPdu, dPdv (the seed's: the per-pixel tangent basis is an input here, like
 * the normals, computed by hbao_ref.pixels.direction_tangents_at; its set-up is not timed).
 *
 * Then the separable 15x15 cross bilateral blur (relative range sigma, border "nearest"), and the
 * half-resolution pipeline: nearest valid depth of each 2x2 block (hbao_ref.downsample_depth), AO
 * at half resolution with the half camera, then the separable joint bilateral upsampling blur
 * (hbao_ref.bilateral_upsample_blur, separable=True, with its fallback). */
#include <math.h>
#include <stdlib.h>

#define PI_F 3.14159265358979323846f
/* Background texels read as this d' (= d / R): every offset to them is outside the radius. */
#define FAR_F 1e15f

static inline int valid_depth(float d) { return isfinite(d) && d > 0.0f; }

void hbao_c32(int H, int W, const float *depth, const float *normals /* H*W*3 or NULL */,
              const float *tu /* H*W*3 or NULL */, const float *tv, const float *rot, const float *jit,
              float fx, float fy, float cx, float cy, float R, int N, int steps, float bias_deg,
              int formulation, float *ao) {
    const float ax = 1.0f / fx, ay = 1.0f / fy, b = bias_deg * PI_F / 180.0f;
    const float cb = cosf(b), sb = sinf(b), tb = tanf(b), tiny = 1.17549435e-38f;
    const int seed = formulation == 1;
    #pragma omp parallel for schedule(dynamic, 1)
    for (int i = 0; i < H; i++)
        for (int j = 0; j < W; j++) {
            const int p = i * W + j;
            const float d = depth[p];
            ao[p] = 1.0f;
            if (!valid_depth(d)) continue;
            const float rpx = R * fy / d;
            int ns = (int)floorf(rpx);
            if (ns > steps) ns = steps;
            if (ns < 1) continue;
            const float dp = d / R, kx = ((float)j + 0.5f - cx) * ax, ky = ((float)i + 0.5f - cy) * ay;
            const float step = rpx / (float)(ns + 1);
            float vx = 0, vy = 0, vz = 0, nx = 0, ny = 0, nz = 0, c = 0;
            if (!seed) {
                /* view vector V = -P / |P|, P = (kx d, -ky d, -d) */
                const float X = kx * d, Y = -ky * d, Z = -d, L = sqrtf(X * X + Y * Y + Z * Z);
                vx = -X / L, vy = -Y / L, vz = -Z / L;
                nx = normals[3 * p], ny = normals[3 * p + 1], nz = normals[3 * p + 2];
                c = nx * vx + ny * vy + nz * vz;
            }
            float total = 0.0f;
            for (int k = 0; k < N; k++) {
                const float th = (2.0f * PI_F * ((float)k + rot[p])) / (float)N;
                const float dx = cosf(th) * step, dy = -sinf(th) * step;
                float h0 = 0.0f;
                int defined = 1;
                if (seed) {
                    /* T = dx dPdu + (-dy) dPdv; tan h0 = tan t + tan b */
                    const float Tx = dx * tu[3 * p] - dy * tv[3 * p];
                    const float Ty = dx * tu[3 * p + 1] - dy * tv[3 * p + 1];
                    const float Tz = dx * tu[3 * p + 2] - dy * tv[3 * p + 2];
                    const float Txy2 = Tx * Tx + Ty * Ty;
                    defined = Txy2 + Tz * Tz > 0.0f;
                    const float num = Tz + tb * sqrtf(Txy2);
                    h0 = num / sqrtf(Txy2 + num * num + tiny);
                }
                float amax = 0.0f, wao = 0.0f;
                for (int s = 0; s < ns; s++) {
                    const float m = (float)(s + 1) + jit[p];
                    int col = j + (int)floorf(m * dx + 0.5f), row = i + (int)floorf(m * dy + 0.5f);
                    col = col < 0 ? 0 : (col > W - 1 ? W - 1 : col);
                    row = row < 0 ? 0 : (row > H - 1 ? H - 1 : row);
                    const float gd = depth[row * W + col];
                    const float g = valid_depth(gd) ? gd / R : FAR_F;
                    const float dcol = (float)(col - j), drow = (float)(row - i);
                    const float Dz = dp - g, Dx = dcol * (ax * g) - kx * Dz, Dy = drow * (-ay * g) + ky * Dz;
                    const float r2 = Dx * Dx + Dy * Dy + Dz * Dz;
                    if (!(r2 < 1.0f)) continue;
                    const float sphi = Dz / sqrtf(r2 + tiny);
                    float a;
                    if (seed) {
                        if (!(r2 > 0.0f) || !defined) continue;
                        a = sphi - h0;
                    } else {
                        const float nD = nx * Dx + ny * Dy + nz * Dz;
                        const float Tx = c * Dx - nD * vx, Ty = c * Dy - nD * vy, Tz = c * Dz - nD * vz;
                        const float Txy2 = Tx * Tx + Ty * Ty, T2 = Tz * Tz + Txy2;
                        if (!(T2 > 0.0f)) continue;
                        const float inv = 1.0f / sqrtf(T2 + tiny), st = Tz * inv;
                        if (st > cb) continue;
                        a = sphi - (st * cb + sqrtf(Txy2) * inv * sb);
                    }
                    if (a > amax) {
                        wao += (1.0f - r2) * (a - amax);
                        amax = a;
                    }
                }
                total += wao;
            }
            const float A = 1.0f - total / (float)N;
            ao[p] = A < 0.0f ? 0.0f : (A > 1.0f ? 1.0f : A);
        }
}

/* One pass of the separable cross bilateral blur along rows (axis 1) or columns (axis 0):
 * num = sum w A, den = sum w B over taps t in [-r, r] (clamped to the image), with
 * w = exp(-t^2 / (2 sigma_s^2) - ((z_q - z_p) k_p)^2), k_p = 1 / (sqrt(2) sigma_r z_p). */
static void pass32(int H, int W, const float *a, const float *bw, const float *z, int r, float sigma_s,
                   float sigma_r, int axis, float *num, float *den) {
    const float is2 = 1.0f / (2.0f * sigma_s * sigma_s);
    #pragma omp parallel for schedule(dynamic, 1)
    for (int i = 0; i < H; i++)
        for (int j = 0; j < W; j++) {
            const int p = i * W + j;
            const float zp = z[p];
            if (!valid_depth(zp)) { num[p] = 0.0f; den[p] = 0.0f; continue; }
            const float kr = 1.0f / (sqrtf(2.0f) * sigma_r * zp);
            float nu = 0.0f, de = 0.0f;
            for (int t = -r; t <= r; t++) {
                int ii = axis ? i : i + t, jj = axis ? j + t : j;
                ii = ii < 0 ? 0 : (ii > H - 1 ? H - 1 : ii);
                jj = jj < 0 ? 0 : (jj > W - 1 ? W - 1 : jj);
                const int q = ii * W + jj;
                const float zq = valid_depth(z[q]) ? z[q] : 0.0f;
                const float u = (zq - zp) * kr;
                const float w = expf(-(float)(t * t) * is2 - u * u);
                nu += w * a[q];
                de += w * bw[q];
            }
            num[p] = nu;
            den[p] = de;
        }
}

/* The full-resolution blur: X pass, normalise, Y pass, normalise, clip (background: 1). */
void blur_c32(int H, int W, const float *ao, const float *z, int r, float sigma_range, float *out) {
    const size_t n = (size_t)H * W;
    float *a = malloc(sizeof(float) * n), *b = malloc(sizeof(float) * n), *nu = malloc(sizeof(float) * n),
          *de = malloc(sizeof(float) * n);
    const float sigma_s = (r + 1) / 2.0f;
    #pragma omp parallel for schedule(static)
    for (size_t p = 0; p < n; p++) {
        const int v = valid_depth(z[p]);
        b[p] = (float)v;
        a[p] = v ? (ao[p] < 0.0f ? 0.0f : (ao[p] > 1.0f ? 1.0f : ao[p])) : 0.0f;
    }
    pass32(H, W, a, b, z, r, sigma_s, sigma_range, 1, nu, de);
    #pragma omp parallel for schedule(static)
    for (size_t p = 0; p < n; p++) a[p] = b[p] > 0.0f ? nu[p] / de[p] : 0.0f;
    pass32(H, W, a, b, z, r, sigma_s, sigma_range, 0, nu, de);
    #pragma omp parallel for schedule(static)
    for (size_t p = 0; p < n; p++) {
        float o = (b[p] > 0.0f && de[p] > 0.0f) ? nu[p] / de[p] : 1.0f;
        out[p] = o < 0.0f ? 0.0f : (o > 1.0f ? 1.0f : o);
    }
    free(a), free(b), free(nu), free(de);
}

/* Half-resolution depth (and normals): the nearest valid pixel of each 2x2 block (first minimum in
 * row-major order), +inf where the whole block is background. */
void downsample_c32(int H, int W, const float *depth, const float *normals, float *dh, float *nh) {
    const int h = (H + 1) / 2, w = (W + 1) / 2;
    #pragma omp parallel for schedule(static)
    for (int a = 0; a < h; a++)
        for (int b = 0; b < w; b++) {
            float best = INFINITY;
            int bp = -1;
            for (int di = 0; di < 2; di++)
                for (int dj = 0; dj < 2; dj++) {
                    const int i = 2 * a + di, j = 2 * b + dj;
                    if (i >= H || j >= W) continue;
                    const float d = depth[i * W + j];
                    if (valid_depth(d) && d < best) best = d, bp = i * W + j;
                }
            dh[a * w + b] = best;
            for (int c = 0; c < 3; c++) nh[3 * (a * w + b) + c] = bp >= 0 ? normals[3 * bp + c] : 0.0f;
        }
}

/* The separable joint bilateral upsampling blur of half-resolution AO (hbao_ref.bilateral_upsample_blur,
 * separable=True, border "nearest", relative range sigma): X pass over the half-res row i / 2 with the
 * taps of the footprint of full-res pixel (i, j) (centres 2q + 1), sums carried; full-res Y pass. */
void upsample_c32(int H, int W, const float *ao_h, const float *zh, const float *zf, int r, float sigma_range,
                  float *out) {
    const int h = (H + 1) / 2, w = (W + 1) / 2;
    const size_t n = (size_t)H * W;
    const float sigma_s = (r + 1) / 2.0f, is2 = 1.0f / (2.0f * sigma_s * sigma_s);
    float *nx = malloc(sizeof(float) * n), *dx = malloc(sizeof(float) * n), *nu = malloc(sizeof(float) * n),
          *de = malloc(sizeof(float) * n), *b = malloc(sizeof(float) * n);
    #pragma omp parallel for schedule(dynamic, 1)
    for (int i = 0; i < H; i++)
        for (int j = 0; j < W; j++) {
            const int p = i * W + j, pj = j & 1, lo = -((r + 1 - pj) / 2), hi = (pj + r) / 2, hr = i / 2;
            const float zp = zf[p];
            b[p] = (float)valid_depth(zp);
            if (!valid_depth(zp)) { nx[p] = dx[p] = 0.0f; continue; }
            const float kr = 1.0f / (sqrtf(2.0f) * sigma_range * zp);
            float sn = 0.0f, sd = 0.0f;
            for (int k = lo; k <= hi; k++) {
                int qb = j / 2 + k;
                const float off = 2.0f * (float)qb + 1.0f - ((float)j + 0.5f); /* virtual centre */
                qb = qb < 0 ? 0 : (qb > w - 1 ? w - 1 : qb);
                const float zq = zh[hr * w + qb];
                if (!valid_depth(zq)) continue;
                const float u = (zq - zp) * kr;
                const float wt = expf(-off * off * is2 - u * u);
                const float aq = ao_h[hr * w + qb];
                sn += wt * (aq < 0.0f ? 0.0f : (aq > 1.0f ? 1.0f : aq));
                sd += wt;
            }
            nx[p] = sn, dx[p] = sd;
        }
    pass32(H, W, nx, dx, zf, r, sigma_s, sigma_range, 0, nu, de);
    #pragma omp parallel for schedule(dynamic, 1)
    for (int i = 0; i < H; i++)
        for (int j = 0; j < W; j++) {
            const int p = i * W + j;
            if (!(b[p] > 0.0f)) { out[p] = 1.0f; continue; }
            float o;
            if (de[p] > 0.0f) {
                o = nu[p] / de[p];
            } else {
                /* Fallback: the valid tap of the exact footprint with the smallest |dz|, then the
                 * smallest spatial distance, then the first in row-major offset order; 1 if none. */
                const int pi = i & 1, pj = j & 1;
                const int lo_y = -((r + 1 - pi) / 2), hi_y = (pi + r) / 2, lo_x = -((r + 1 - pj) / 2),
                          hi_x = (pj + r) / 2;
                float bdz = INFINITY, bd2 = INFINITY;
                o = 1.0f;
                for (int ky = lo_y; ky <= hi_y; ky++)
                    for (int kx = lo_x; kx <= hi_x; kx++) {
                        int qa = i / 2 + ky, qb = j / 2 + kx;
                        const float oy = 2.0f * (float)qa + 1.0f - ((float)i + 0.5f),
                                    ox = 2.0f * (float)qb + 1.0f - ((float)j + 0.5f);
                        qa = qa < 0 ? 0 : (qa > h - 1 ? h - 1 : qa);
                        qb = qb < 0 ? 0 : (qb > w - 1 ? w - 1 : qb);
                        const float zq = zh[qa * w + qb];
                        if (!valid_depth(zq)) continue;
                        const float adz = fabsf(zf[p] - zq), d2 = ox * ox + oy * oy;
                        if (adz < bdz || (adz == bdz && d2 < bd2)) {
                            bdz = adz, bd2 = d2;
                            const float aq = ao_h[qa * w + qb];
                            o = aq < 0.0f ? 0.0f : (aq > 1.0f ? 1.0f : aq);
                        }
                    }
            }
            out[p] = o < 0.0f ? 0.0f : (o > 1.0f ? 1.0f : o);
        }
    free(nx), free(dx), free(nu), free(de), free(b);
}
