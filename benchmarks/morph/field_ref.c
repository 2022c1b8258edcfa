/* Plain C reference of the Beier-Neely field (docs/spec/morph-2d.md, b = 2 path and general b),
 * the same formulas as the NumPy and Numba versions: per-line affine constants, rows split
 * between pthreads, line loop outside, a vectorisable pixel loop inside (one sqrt and one
 * divide per pixel-line). Built by run.py with: gcc -O3 -march=native -fno-math-errno
 * (-fno-math-errno only lets gcc vectorise sqrtf; inputs are never negative).
 * No wrap_x / pixel scale: the benchmark workload needs neither. */
#include <math.h>
#include <pthread.h>
#include <stdlib.h>

typedef struct {
    int h, w, n;
    const float *c; /* per line: ax ay a0 vx vy v0 L dxx dxy dx0 dyx dyy dy0 lp = 14 floats */
    float a, b;
    float *out;
    int y0, y1;
} job_t;

static void *run(void *arg) {
    job_t *j = (job_t *)arg;
    int w = j->w;
    float *restrict sw = malloc(sizeof(float) * w), *restrict sx = malloc(sizeof(float) * w);
    float *restrict sy = malloc(sizeof(float) * w), *restrict xs = malloc(sizeof(float) * w);
    for (int x = 0; x < w; x++) xs[x] = (float)x;
    int b2 = j->b == 2.0f;
    for (int y = j->y0; y < j->y1; y++) {
        float yf = (float)y;
        for (int x = 0; x < w; x++) sw[x] = sx[x] = sy[x] = 0.0f;
        for (int i = 0; i < j->n; i++) {
            const float *c = j->c + 14 * i;
            float ar = c[1] * yf + c[2], vr = c[4] * yf + c[5], L = c[6];
            float dxr = c[8] * yf + c[9], dyr = c[11] * yf + c[12], lp = c[13];
            float ax = c[0], vx = c[3], dxx = c[7], dyx = c[10], A = j->a, B = j->b;
            if (b2) {
                for (int x = 0; x < w; x++) {
                    float al = ax * xs[x] + ar, v = vx * xs[x] + vr;
                    float e0 = -al, e1 = al - L;
                    float e = e0 > e1 ? e0 : e1;
                    e = e > 0.0f ? e : 0.0f;
                    float den = A + sqrtf(v * v + e * e);
                    float t = lp / den, wt = t * t;
                    sw[x] += wt;
                    sx[x] += wt * (dxx * xs[x] + dxr);
                    sy[x] += wt * (dyx * xs[x] + dyr);
                }
            } else {
                for (int x = 0; x < w; x++) {
                    float al = ax * xs[x] + ar, v = vx * xs[x] + vr;
                    float e0 = -al, e1 = al - L;
                    float e = e0 > e1 ? e0 : e1;
                    e = e > 0.0f ? e : 0.0f;
                    float den = A + sqrtf(v * v + e * e);
                    float wt = powf(lp / den, B);
                    sw[x] += wt;
                    sx[x] += wt * (dxx * xs[x] + dxr);
                    sy[x] += wt * (dyx * xs[x] + dyr);
                }
            }
        }
        float *o = j->out + (size_t)2 * w * y;
        for (int x = 0; x < w; x++) {
            o[2 * x] = xs[x] + sx[x] / sw[x];
            o[2 * x + 1] = yf + sy[x] / sw[x];
        }
    }
    free(sw); free(sx); free(sy); free(xs);
    return NULL;
}

/* consts: n x 14 floats (see job_t); out: h * w * 2 floats. */
int field_ref(int h, int w, int n, const float *consts, float a, float b, int threads, float *out) {
    if (threads < 1) threads = 1;
    if (threads > 64) threads = 64;
    pthread_t tid[64];
    job_t jobs[64];
    for (int t = 0; t < threads; t++) {
        jobs[t] = (job_t){h, w, n, consts, a, b, out, h * t / threads, h * (t + 1) / threads};
        pthread_create(&tid[t], NULL, run, &jobs[t]);
    }
    for (int t = 0; t < threads; t++) pthread_join(tid[t], NULL);
    return 0;
}
