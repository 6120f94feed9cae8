/* A straightforward single-threaded C loop of the hbao-ref pipeline: the yardstick of issue 7
 * ("a straightforward single-threaded compiled (C, -O3) loop does the full-resolution pipeline
 * in about 1.3-1.5 s on this machine class"). Built and timed by bench/c_baseline.py, which also
 * checks that it computes what hbao_ref computes. Not used by the package.
 *
 * Same steps as tests/reference/estimator.py (docs/algorithm.md): perspective camera, given normals,
 * the caller's per-pixel noise (rotation fraction, jitter), clamp off-screen, angle bias on the
 * angle, quadratic falloff; then the separable cross bilateral blur (relative range sigma,
 * border "nearest"). Everything in double. */
#include <math.h>
#include <stdlib.h>

void hbao_c(int H, int W, const double *depth, const double *normals /* H*W*3 */, const double *rot,
            const double *jit, double fx, double fy, double cx, double cy, double R, int N, int steps,
            double bias_deg, double *ao) {
    const double ax = 1.0 / fx, ay = 1.0 / fy, cb = cos(bias_deg * M_PI / 180.0),
                 sb = sin(bias_deg * M_PI / 180.0), tiny = 2.2250738585072014e-308;
    for (int i = 0; i < H; i++)
        for (int j = 0; j < W; j++) {
            const int p = i * W + j;
            const double d = depth[p];
            ao[p] = 1.0;
            if (!(isfinite(d) && d > 0)) continue;
            const double rpx = R * fy / d;
            int ns = (int)floor(rpx);
            if (ns > steps) ns = steps;
            if (ns < 1) continue;
            const double dp = d / R, kx = (j + 0.5 - cx) * ax, ky = (i + 0.5 - cy) * ay;
            /* view vector V = -P / |P| */
            const double X = kx * d, Y = -ky * d, Z = -d, L = sqrt(X * X + Y * Y + Z * Z);
            const double vx = -X / L, vy = -Y / L, vz = -Z / L;
            const double nx = normals[3 * p], ny = normals[3 * p + 1], nz = normals[3 * p + 2];
            const double c = nx * vx + ny * vy + nz * vz, step = rpx / (ns + 1);
            double total = 0.0;
            for (int k = 0; k < N; k++) {
                const double th = 2.0 * M_PI * (k + rot[p]) / N, dx = cos(th) * step, dy = -sin(th) * step;
                double amax = 0.0, wao = 0.0;
                for (int s = 0; s < ns; s++) {
                    const double m = s + 1 + jit[p];
                    double col = j + floor(m * dx + 0.5), row = i + floor(m * dy + 0.5);
                    col = col < 0 ? 0 : (col > W - 1 ? W - 1 : col);
                    row = row < 0 ? 0 : (row > H - 1 ? H - 1 : row);
                    const double gd = depth[(int)row * W + (int)col];
                    const double g = (isfinite(gd) && gd > 0) ? gd / R : 1e300;
                    const double dcol = col - j, drow = row - i;
                    const double Dz = dp - g, Dx = dcol * ax * g - kx * Dz, Dy = -drow * ay * g + ky * Dz;
                    const double r2 = Dx * Dx + Dy * Dy + Dz * Dz;
                    if (!(r2 < 1)) continue;
                    const double sphi = Dz / sqrt(r2 + tiny);
                    const double nD = nx * Dx + ny * Dy + nz * Dz;
                    const double Tx = c * Dx - nD * vx, Ty = c * Dy - nD * vy, Tz = c * Dz - nD * vz;
                    const double Txy2 = Tx * Tx + Ty * Ty, T2 = Tz * Tz + Txy2;
                    if (!(T2 > 0)) continue;
                    const double inv = 1.0 / sqrt(T2 + tiny), st = Tz * inv;
                    if (st > cb) continue;
                    const double stb = st * cb + sqrt(Txy2) * inv * sb, a = sphi - stb;
                    if (a > amax) {
                        wao += (1.0 - r2) * (a - amax);
                        amax = a;
                    }
                }
                total += wao;
            }
            double A = 1.0 - total / N;
            ao[p] = A < 0 ? 0 : (A > 1 ? 1 : A);
        }
}

static void pass(int H, int W, const double *a, const double *z, int r, double sigma_s, double sigma_r,
                 int axis, double *out) {
    for (int i = 0; i < H; i++)
        for (int j = 0; j < W; j++) {
            const int p = i * W + j;
            const double zp = z[p];
            if (!(isfinite(zp) && zp > 0)) { out[p] = 1.0; continue; }
            const double kr = 1.0 / (sqrt(2.0) * sigma_r * zp);
            double num = 0, den = 0;
            for (int t = -r; t <= r; t++) {
                int ii = axis ? i : i + t, jj = axis ? j + t : j;
                ii = ii < 0 ? 0 : (ii > H - 1 ? H - 1 : ii);
                jj = jj < 0 ? 0 : (jj > W - 1 ? W - 1 : jj);
                const double zq = z[ii * W + jj];
                if (!(isfinite(zq) && zq > 0)) continue;
                const double u = (zq - zp) * kr;
                const double w = exp(-(double)(t * t) / (2 * sigma_s * sigma_s) - u * u);
                num += w * a[ii * W + jj];
                den += w;
            }
            out[p] = num / den;
        }
}

void blur_c(int H, int W, const double *ao, const double *z, int r, double sigma_range, double *out) {
    double *t = malloc(sizeof(double) * H * W);
    const double sigma_s = (r + 1) / 2.0;
    pass(H, W, ao, z, r, sigma_s, sigma_range, 1, t);
    pass(H, W, t, z, r, sigma_s, sigma_range, 0, out);
    for (int p = 0; p < H * W; p++) out[p] = out[p] < 0 ? 0 : (out[p] > 1 ? 1 : out[p]);
    free(t);
}
