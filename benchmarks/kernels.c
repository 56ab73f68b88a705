/* Two small kernels that bound what a CPU renderer can reach on this machine, compiled by the
 * harness twice (cc -O3 -fopenmp with no -march, as the extension is built, and with
 * -march=native, the instructions tspvol's eight-lane march selects at run time) and called
 * through ctypes.
 *
 * stream_*: memory bandwidth in the manner of McCalpin's STREAM (read, copy, triad) over
 * arrays much larger than the caches.
 *
 * march: a plain orthographic ray march doing the work of one tspvol reference frame and
 * nothing more: the same rays and global sample positions (t_k = k * dt from the image plane,
 * kept inside the closed box [0, n - 1]), trilinear interpolation, a classification table,
 * front-to-back compositing and early termination. Its image is checked against tspvol's,
 * so its samples per second are for the same work.
 */
#include <math.h>
#include <stdint.h>
#include <omp.h>

double stream_read(const double *a, int64_t n, int threads) {
    double sum = 0.0;
#pragma omp parallel for simd num_threads(threads) reduction(+ : sum) schedule(static)
    for (int64_t i = 0; i < n; i++) sum += a[i];
    return sum;
}

void stream_copy(double *restrict c, const double *restrict a, int64_t n, int threads) {
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int64_t i = 0; i < n; i++) c[i] = a[i];
}

void stream_triad(double *restrict a, const double *restrict b, const double *restrict c, double s, int64_t n,
                  int threads) {
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int64_t i = 0; i < n; i++) a[i] = b[i] + s * c[i];
}

/* Ray parameter interval [t0, t1] where o + t d lies in [0, hi] on one axis; returns 0 if none. */
static int slab(double o, double d, double hi, double *t0, double *t1) {
    if (d == 0.0) return o >= 0.0 && o <= hi;
    double a = (0.0 - o) / d, b = (hi - o) / d;
    if (a > b) { double s = a; a = b; b = s; }
    if (a > *t0) *t0 = a;
    if (b < *t1) *t1 = b;
    return *t0 <= *t1;
}

/* table: n_table entries of (r, g, b, a), colour premultiplied by the step-corrected opacity a,
 * for values lo + (hi - lo) * i / (n_table - 1), interpolated linearly. cam: image-plane centre,
 * right, up (unit), forward (unit); half: half the view width and height. Returns the samples. */
int64_t march(const float *vol, int nx, int ny, int nz, const float *table, int n_table, double lo, double hi,
              const double *cam, double half_w, double half_h, double dt, int width, int height,
              double termination, float *image, int threads) {
    const double *pos = cam, *right = cam + 3, *up = cam + 6, *fwd = cam + 9;
    const float scale = (float)((n_table - 1) / (hi - lo));
    const int64_t sx = 1, sy = nx, sz = (int64_t)nx * ny;
    int64_t samples = 0;
#pragma omp parallel for num_threads(threads) reduction(+ : samples) schedule(dynamic, 1)
    for (int y = 0; y < height; y++) {
        for (int x = 0; x < width; x++) {
            double u = (2.0 * (x + 0.5) / width - 1.0) * half_w, v = (1.0 - 2.0 * (y + 0.5) / height) * half_h;
            float o[3], d[3];
            for (int a = 0; a < 3; a++) {
                o[a] = (float)(pos[a] + u * right[a] + v * up[a]);
                d[a] = (float)fwd[a];
            }
            float r = 0, g = 0, b = 0, acc = 0;
            double t0 = 0.0, t1 = INFINITY;
            if (slab(o[0], d[0], nx - 1, &t0, &t1) && slab(o[1], d[1], ny - 1, &t0, &t1) &&
                slab(o[2], d[2], nz - 1, &t0, &t1)) {
                int64_t k0 = (int64_t)ceil(t0 / dt), k1 = (int64_t)floor(t1 / dt);
                for (int64_t k = k0; k <= k1; k++) {
                    float t = (float)(k * dt);
                    float px = o[0] + t * d[0], py = o[1] + t * d[1], pz = o[2] + t * d[2];
                    if (px < 0 || py < 0 || pz < 0 || px > nx - 1 || py > ny - 1 || pz > nz - 1) continue;
                    int ix = (int)px, iy = (int)py, iz = (int)pz;
                    if (ix > nx - 2) ix = nx - 2;
                    if (iy > ny - 2) iy = ny - 2;
                    if (iz > nz - 2) iz = nz - 2;
                    float fx = px - ix, fy = py - iy, fz = pz - iz;
                    const float *c = vol + ix * sx + iy * sy + iz * sz;
                    float c00 = c[0] + fx * (c[sx] - c[0]);
                    float c10 = c[sy] + fx * (c[sy + sx] - c[sy]);
                    float c01 = c[sz] + fx * (c[sz + sx] - c[sz]);
                    float c11 = c[sz + sy] + fx * (c[sz + sy + sx] - c[sz + sy]);
                    float c0 = c00 + fy * (c10 - c00), c1 = c01 + fy * (c11 - c01);
                    float value = c0 + fz * (c1 - c0);
                    samples++;
                    float w = (value - (float)lo) * scale;
                    if (w < 0) w = 0;
                    if (w > n_table - 1) w = n_table - 1;
                    int i = (int)w;
                    if (i > n_table - 2) i = n_table - 2;
                    float f = w - i;
                    const float *e = table + 4 * i;
                    float sa = e[3] + f * (e[7] - e[3]);
                    if (sa <= 0.0f) continue;
                    float rest = 1.0f - acc;
                    r += rest * (e[0] + f * (e[4] - e[0]));
                    g += rest * (e[1] + f * (e[5] - e[1]));
                    b += rest * (e[2] + f * (e[6] - e[2]));
                    acc += rest * sa;
                    if (acc >= termination) break;
                }
            }
            float *p = image + 4 * ((int64_t)y * width + x);
            p[0] = r, p[1] = g, p[2] = b, p[3] = acc;
        }
    }
    return samples;
}
