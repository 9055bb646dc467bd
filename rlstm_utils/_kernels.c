/* Native training loop for the ensembles of rlstm_utils.models.
 *
 * One call runs n_steps Adam iterations for every copy: for copy e and step s
 * the window starts at row starts[s*E + e] of `data` (rows of I floats):
 * W input rows, then HZ target rows. Forward, the backward pass through time
 * written out by hand, and Adam, all per copy; copies are independent, so
 * they run in parallel (OpenMP) and each keeps its weights in cache.
 *
 * Layouts follow rlstm_utils.models (PyTorch's): a copy's parameters are one
 * row of P floats, in the order of Ensemble.param_spec(). The Python side
 * (rlstm_utils/native.py) checks this against autograd in the tests.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__x86_64__) || defined(__i386__)
#include <xmmintrin.h>
#define FLUSH_DENORMALS() _mm_setcsr(_mm_getcsr() | 0x8040) /* FTZ + DAZ, as tiny weights slow x86 */
#else
#define FLUSH_DENORMALS()
#endif

enum { MLP = 0, RNN = 1, LSTM = 2, BILSTM = 3 };

/* Two builds (rlstm_utils/native.py). The default, portable one (no -ffast-math, -ffp-contract=off) gives
 * the same bits on any x86-64 machine for any thread count: every float operation is IEEE-rounded in
 * source order, the only reductions run sequentially, and exp/tanh are written out below with +, -, *, /
 * only (no libm, whose expf differs between versions and CPUs). RLSTM_FAST (opt-in, -ffast-math
 * -march=native) uses libm and lets the compiler reassociate sums: faster, results depend on the machine. */
#ifdef RLSTM_FAST
#define EXPF expf
#define TANHF tanhf
#define SIMD_SUM _Pragma("omp simd reduction(+ : s)")
#else
#define SIMD_SUM
/* exp(x) = 2^n exp(r), x = n ln2 + r, |r| <= ln2 / 2 (Cody-Waite split of ln2), exp(r) by its Taylor
 * series to r^7 (truncation < 6e-9 relative). About 1 ulp; NaN stays NaN (the guards rely on it). */
static inline float rl_exp(float x) {
    x = x < -87.0f ? -87.0f : x;
    x = x > 88.0f ? 88.0f : x;
    float t = x * 1.44269504088896341f + 12582912.0f; /* 1.5 * 2^23: rounds x / ln2 to an integer n */
    float n = t - 12582912.0f;
    float r = x - n * 0.693145751953125f;             /* ln2, high part (exact product) */
    r = r - n * 1.428606765330187e-06f;                /* ln2, low part */
    float p = 1.0f / 5040.0f;
    p = p * r + 1.0f / 720.0f;
    p = p * r + 1.0f / 120.0f;
    p = p * r + 1.0f / 24.0f;
    p = p * r + 1.0f / 6.0f;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    uint32_t u, e;
    memcpy(&u, &t, sizeof u);
    e = (u + (127u - 0x4B400000u)) << 23;            /* the bits of t are 0x4B400000 + n: 2^n */
    float scale;
    memcpy(&scale, &e, sizeof scale);
    return p * scale;
}
static inline float rl_tanh(float x) {
    float ax = x < 0.0f ? -x : x, e = rl_exp(-2.0f * ax), t = (1.0f - e) / (1.0f + e);
    return x < 0.0f ? -t : t;
}
#define EXPF rl_exp
#define TANHF rl_tanh
#endif

static inline float sigm(float x) { return 1.0f / (1.0f + EXPF(-x)); }

/* y[o] = b[o] + sum_k w[o*K + k] x[k]  (w: O x K, PyTorch layout) */
static void dense(const float *w, const float *b, const float *x, int O, int K, float *y) {
    for (int o = 0; o < O; o++) {
        float s = 0.0f;
        const float *wo = w + (size_t)o * K;
        SIMD_SUM
        for (int k = 0; k < K; k++) s += wo[k] * x[k];
        y[o] = s + (b ? b[o] : 0.0f);
    }
}

/* dw[o,k] += dy[o] x[k]; db[o] += dy[o]; dx[k] += sum_o dy[o] w[o,k] (dx may be NULL) */
static void dense_back(const float *w, const float *x, const float *dy, int O, int K,
                       float *dw, float *db, float *dx) {
    for (int o = 0; o < O; o++) {
        float d = dy[o];
        float *dwo = dw + (size_t)o * K;
        const float *wo = w + (size_t)o * K;
#pragma omp simd
        for (int k = 0; k < K; k++) dwo[k] += d * x[k];
        if (db) db[o] += d;
        if (dx) {
#pragma omp simd
            for (int k = 0; k < K; k++) dx[k] += d * wo[k];
        }
    }
}

typedef struct {
    int I, H, W;
    float *acts, *cs, *hs, *tcs, *xs; /* saved forward state */
} core_ws;

/* LSTM over the window (reverse: read it backwards). Gate order i, f, g, o.
 * wT (scratch, (H + I + 1) x 4H): the weights transposed once per iteration so
 * that every inner loop runs over the 4H gates, contiguous, in SIMD lanes. */
static void lstm_fwd(const float *p, const float *x, core_ws *ws, int reverse, float *restrict wT) {
    int I = ws->I, H = ws->H, W = ws->W, G = 4 * H;
    const float *w_ih = p, *w_hh = p + G * I, *b_ih = w_hh + G * H, *b_hh = b_ih + G;
    float *bsum = wT + (H + I) * G;
    for (int g = 0; g < G; g++) {
        for (int k = 0; k < H; k++) wT[k * G + g] = w_hh[g * H + k];
        for (int k = 0; k < I; k++) wT[(H + k) * G + g] = w_ih[g * I + k];
        bsum[g] = b_ih[g] + b_hh[g];
    }
    memset(ws->cs, 0, sizeof(float) * H);
    memset(ws->hs, 0, sizeof(float) * H);
    for (int t = 0; t < W; t++) {
        const float *xt = x + (size_t)(reverse ? W - 1 - t : t) * I;
        memcpy(ws->xs + t * I, xt, sizeof(float) * I);
        float *restrict a = ws->acts + t * G;
        const float *hp = ws->hs + t * H, *cp = ws->cs + t * H;
        memcpy(a, bsum, sizeof(float) * G);
        for (int k = 0; k < I; k++) {
            float xk = xt[k];
            const float *restrict row = wT + (H + k) * G;
#pragma omp simd
            for (int g = 0; g < G; g++) a[g] += row[g] * xk;
        }
        for (int k = 0; k < H; k++) {
            float hk = hp[k];
            const float *restrict row = wT + k * G;
#pragma omp simd
            for (int g = 0; g < G; g++) a[g] += row[g] * hk;
        }
#pragma omp simd
        for (int j = 0; j < H; j++) {
            a[j] = sigm(a[j]);
            a[H + j] = sigm(a[H + j]);
            a[2 * H + j] = TANHF(a[2 * H + j]);
            a[3 * H + j] = sigm(a[3 * H + j]);
        }
        float *restrict c = ws->cs + (t + 1) * H, *restrict h = ws->hs + (t + 1) * H, *restrict tc = ws->tcs + t * H;
#pragma omp simd
        for (int j = 0; j < H; j++) {
            c[j] = a[H + j] * cp[j] + a[j] * a[2 * H + j];
            tc[j] = TANHF(c[j]);
            h[j] = a[3 * H + j] * tc[j];
        }
    }
}

/* Backpropagation through time; dh (H) in, gradients accumulated into gp.
 * scratch: at least (I + 1) x 4H floats. */
static void lstm_bwd(const float *p, core_ws *ws, float *restrict dh, float *restrict gp, float *restrict dc,
                     float *restrict dg, float *restrict dhn, float *restrict scratch) {
    int I = ws->I, H = ws->H, W = ws->W, G = 4 * H;
    const float *w_hh = p + G * I;
    float *gw_ih = gp, *gw_hh = gp + G * I, *gb_ih = gw_hh + G * H, *gb_hh = gb_ih + G;
    float *restrict gihT = scratch, *restrict gb = scratch + I * G;   /* I x G, then G */
    memset(scratch, 0, sizeof(float) * (I + 1) * G);
    memset(dc, 0, sizeof(float) * H);
    for (int t = W - 1; t >= 0; t--) {
        const float *a = ws->acts + t * G, *tc = ws->tcs + t * H, *cp = ws->cs + t * H;
        const float *hp = ws->hs + t * H, *xt = ws->xs + t * I;
#pragma omp simd
        for (int j = 0; j < H; j++) {
            float ai = a[j], af = a[H + j], ag = a[2 * H + j], ao = a[3 * H + j];
            float dcj = dc[j] + dh[j] * ao * (1.0f - tc[j] * tc[j]);
            dg[3 * H + j] = dh[j] * tc[j] * ao * (1.0f - ao);
            dg[j] = dcj * ag * ai * (1.0f - ai);
            dg[H + j] = dcj * cp[j] * af * (1.0f - af);
            dg[2 * H + j] = dcj * ai * (1.0f - ag * ag);
            dc[j] = dcj * af;
        }
#pragma omp simd
        for (int g = 0; g < G; g++) gb[g] += dg[g];
        for (int k = 0; k < I; k++) {
            float xk = xt[k];
#pragma omp simd
            for (int g = 0; g < G; g++) gihT[k * G + g] += dg[g] * xk;
        }
        memset(dhn, 0, sizeof(float) * H);
        for (int g = 0; g < G; g++) {
            float d = dg[g];
            float *restrict gw = gw_hh + g * H;
            const float *restrict w = w_hh + g * H;
#pragma omp simd
            for (int k = 0; k < H; k++) {
                gw[k] += d * hp[k];
                dhn[k] += d * w[k];
            }
        }
        memcpy(dh, dhn, sizeof(float) * H);
    }
    for (int g = 0; g < G; g++) {
        gb_ih[g] += gb[g];
        gb_hh[g] += gb[g];
        for (int k = 0; k < I; k++) gw_ih[g * I + k] += gihT[k * G + g];
    }
}

static void rnn_fwd(const float *p, const float *x, core_ws *ws, float *wT) {
    int I = ws->I, H = ws->H, W = ws->W;
    const float *w_ih = p, *w_hh = p + H * I, *b_ih = w_hh + H * H, *b_hh = b_ih + H;
    for (int g = 0; g < H; g++)
        for (int k = 0; k < H; k++) wT[k * H + g] = w_hh[g * H + k];
    memset(ws->hs, 0, sizeof(float) * H);
    for (int t = 0; t < W; t++) {
        const float *xt = x + (size_t)t * I, *hp = ws->hs + t * H;
        memcpy(ws->xs + t * I, xt, sizeof(float) * I);
        float *h = ws->hs + (t + 1) * H;
        for (int g = 0; g < H; g++) {
            float s = b_ih[g] + b_hh[g];
            for (int k = 0; k < I; k++) s += w_ih[g * I + k] * xt[k];
            h[g] = s;
        }
        for (int k = 0; k < H; k++) {
            float hk = hp[k];
#pragma omp simd
            for (int g = 0; g < H; g++) h[g] += wT[k * H + g] * hk;
        }
        for (int g = 0; g < H; g++) h[g] = TANHF(h[g]);
    }
}

static void rnn_bwd(const float *p, core_ws *ws, float *dh, float *gp, float *dpre, float *dhn) {
    int I = ws->I, H = ws->H, W = ws->W;
    const float *w_hh = p + H * I;
    float *gw_ih = gp, *gw_hh = gp + H * I, *gb_ih = gw_hh + H * H, *gb_hh = gb_ih + H;
    for (int t = W - 1; t >= 0; t--) {
        const float *h = ws->hs + (t + 1) * H, *hp = ws->hs + t * H, *xt = ws->xs + t * I;
        for (int j = 0; j < H; j++) dpre[j] = dh[j] * (1.0f - h[j] * h[j]);
        memset(dhn, 0, sizeof(float) * H);
        for (int g = 0; g < H; g++) {
            float d = dpre[g];
            gb_ih[g] += d;
            gb_hh[g] += d;
            for (int k = 0; k < I; k++) gw_ih[g * I + k] += d * xt[k];
#pragma omp simd
            for (int k = 0; k < H; k++) {
                gw_hh[g * H + k] += d * hp[k];
                dhn[k] += d * w_hh[g * H + k];
            }
        }
        memcpy(dh, dhn, sizeof(float) * H);
    }
}

/* Head + loss alpha: y = fc_w h + fc_b; returns mean squared error, writes dh. */
static float head(const float *fw, const float *fb, const float *h, int O, int K, const float *target,
                  float *gfw, float *gfb, float *dh, float *y, float *dy) {
    dense(fw, fb, h, O, K, y);
    float loss = 0.0f;
    for (int o = 0; o < O; o++) {
        float r = y[o] - target[o];
        loss += r * r;
        dy[o] = 2.0f * r / O;
    }
    memset(dh, 0, sizeof(float) * K);
    dense_back(fw, h, dy, O, K, gfw, gfb, dh);
    return loss / O;
}

/* One copy: loss and gradient (gp zeroed here) of one window. */
static float loss_grad(int arch, const float *p, float *gp, int P, const float *x, const float *target,
                       int I, int H, int W, int O, float *buf) {
    memset(gp, 0, sizeof(float) * P);
    float *y = buf, *dy = y + 64, *dh = dy + 64, *tmp1 = dh + 256, *tmp2 = tmp1 + 256, *tmp3 = tmp2 + 256;
    float *wT = tmp3 + 256;                     /* (H + I + 1) x 4H */
    float *scratch = wT + (H + I + 1) * 4 * H;  /* (I + 1) x 4H */
    float *rest = scratch + (I + 1) * 4 * H;
    if (arch == MLP) {
        int K0 = W * I, Wd = 100;
        const float *w0 = p, *b0 = w0 + Wd * K0, *w1 = b0 + Wd, *b1 = w1 + Wd * Wd, *w2 = b1 + Wd,
                    *b2 = w2 + Wd * Wd, *fw = b2 + Wd, *fb = fw + O * Wd;
        float *g0 = gp, *gb0 = g0 + Wd * K0, *g1 = gb0 + Wd, *gb1 = g1 + Wd * Wd, *g2 = gb1 + Wd,
              *gb2 = g2 + Wd * Wd, *gfw = gb2 + Wd, *gfb = gfw + O * Wd;
        float *h1 = rest, *h2 = h1 + Wd, *h3 = h2 + Wd, *d3 = h3 + Wd, *d2 = d3 + Wd, *d1 = d2 + Wd;
        dense(w0, b0, x, Wd, K0, h1);
        for (int k = 0; k < Wd; k++) h1[k] = h1[k] > 0 ? h1[k] : 0;
        dense(w1, b1, h1, Wd, Wd, h2);
        for (int k = 0; k < Wd; k++) h2[k] = h2[k] > 0 ? h2[k] : 0;
        dense(w2, b2, h2, Wd, Wd, h3);
        for (int k = 0; k < Wd; k++) h3[k] = h3[k] > 0 ? h3[k] : 0;
        float loss = head(fw, fb, h3, O, Wd, target, gfw, gfb, d3, y, dy);
        for (int k = 0; k < Wd; k++) d3[k] *= h3[k] > 0;
        memset(d2, 0, sizeof(float) * Wd);
        dense_back(w2, h2, d3, Wd, Wd, g2, gb2, d2);
        for (int k = 0; k < Wd; k++) d2[k] *= h2[k] > 0;
        memset(d1, 0, sizeof(float) * Wd);
        dense_back(w1, h1, d2, Wd, Wd, g1, gb1, d1);
        for (int k = 0; k < Wd; k++) d1[k] *= h1[k] > 0;
        dense_back(w0, x, d1, Wd, K0, g0, gb0, NULL);
        return loss;
    }
    core_ws a = {I, H, W, rest, 0, 0, 0, 0};
    a.cs = a.acts + W * 4 * H;
    a.hs = a.cs + (W + 1) * H;
    a.tcs = a.hs + (W + 1) * H;
    a.xs = a.tcs + W * H;
    if (arch == RNN) {
        int np = H * I + H * H + 2 * H;
        rnn_fwd(p, x, &a, wT);
        float loss = head(p + np, p + np + O * H, a.hs + W * H, O, H, target, gp + np, gp + np + O * H, dh, y, dy);
        rnn_bwd(p, &a, dh, gp, tmp1, tmp2);
        return loss;
    }
    int np = 4 * H * I + 4 * H * H + 8 * H;
    if (arch == LSTM) {
        lstm_fwd(p, x, &a, 0, wT);
        float loss = head(p + np, p + np + O * H, a.hs + W * H, O, H, target, gp + np, gp + np + O * H, dh, y, dy);
        lstm_bwd(p, &a, dh, gp, tmp1, tmp3, tmp2, scratch);
        return loss;
    }
    /* BILSTM: forward core, reverse core, head on [h_fwd, h_rev] */
    core_ws b = a;
    b.acts = a.xs + W * I;
    b.cs = b.acts + W * 4 * H;
    b.hs = b.cs + (W + 1) * H;
    b.tcs = b.hs + (W + 1) * H;
    b.xs = b.tcs + W * H;
    float *hcat = b.xs + W * I;
    lstm_fwd(p, x, &a, 0, wT);
    lstm_fwd(p + np, x, &b, 1, wT);
    memcpy(hcat, a.hs + W * H, sizeof(float) * H);
    memcpy(hcat + H, b.hs + W * H, sizeof(float) * H);
    const float *fw = p + 2 * np;
    float loss = head(fw, fw + O * 2 * H, hcat, O, 2 * H, target, gp + 2 * np, gp + 2 * np + O * 2 * H, dh, y, dy);
    float *dh_rev = tmp1 + 128;
    memcpy(dh_rev, dh + H, sizeof(float) * H);
    lstm_bwd(p, &a, dh, gp, tmp1, tmp3, tmp2, scratch);
    lstm_bwd(p + np, &b, dh_rev, gp + np, tmp1, tmp3, tmp2, scratch);
    return loss;
}

#ifndef RLSTM_FAST
/* b^n by squaring in double, rounded once to float: the same everywhere (libm's powf is not). */
static float pow_int(float b, long n) {
    double r = 1.0, x = b;
    for (; n > 0; n >>= 1, x *= x)
        if (n & 1) r *= x;
    return (float)r;
}
#endif

static void adam(float *p, float *m, float *v, const float *g, int P, float lr, float b1, float b2,
                 float eps, long step) {
#ifdef RLSTM_FAST
    float bc1 = 1.0f - powf(b1, (float)step), bc2 = sqrtf(1.0f - powf(b2, (float)step));
#else
    float bc1 = 1.0f - pow_int(b1, step), bc2 = sqrtf(1.0f - pow_int(b2, step));
#endif
    float a = lr / bc1;
#pragma omp simd
    for (int k = 0; k < P; k++) {
        m[k] += (g[k] - m[k]) * (1.0f - b1);
        v[k] = v[k] * b2 + (1.0f - b2) * g[k] * g[k];
        p[k] -= a * m[k] / (sqrtf(v[k]) / bc2 + eps);
    }
}

/* The exported entry point. Returns 0 on success. */
/* Finite without relying on isfinite(): -ffast-math lets the compiler assume it is always true. */
static inline int finite_bits(float x) {
    uint32_t u;
    memcpy(&u, &x, sizeof u);
    return (u & 0x7f800000u) != 0x7f800000u;
}

/* Guards (clip > 0): the gradient of a copy is scaled to norm <= clip before Adam; a copy whose
 * loss or gradient is not finite skips its update from then on and is flagged in bad[e], for the
 * caller to reset. clip <= 0 runs the unguarded loop, bit for bit as before. */
static int guard_step(float *g, int P, float loss, float clip) {
    float ss = 0.0f;
    for (int k = 0; k < P; k++) ss += g[k] * g[k];
    if (!finite_bits(loss) || !finite_bits(ss)) return 1;
    if (ss > clip * clip) {
        float scale = clip / sqrtf(ss);
        for (int k = 0; k < P; k++) g[k] *= scale;
    }
    return 0;
}

int rlstm_train(int arch, int E, int P, float *params, float *m, float *v, long step0,
                const float *data, const int64_t *starts, int n_steps, int I, int H, int W, int HZ,
                float lr, float b1, float b2, float eps, float *losses, int n_threads, float clip, int *bad) {
    int O = HZ * I;
    size_t buf_size = 64 * 2 + 256 * 4 + (H + 2 * I + 2) * 4 * H + 2 * (W * 4 * H + 3 * (W + 1) * H + W * I) +
                      4 * H + 1024;
    int failed = 0;
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
    for (int e = 0; e < E; e++) {
        FLUSH_DENORMALS();
        float *g = (float *)malloc(sizeof(float) * P), *buf = (float *)malloc(sizeof(float) * buf_size);
        if (!g || !buf) {
            failed = 1;
        } else {
            float *pe = params + (size_t)e * P, *me = m + (size_t)e * P, *ve = v + (size_t)e * P;
            for (int s = 0; s < n_steps; s++) {
                const float *x = data + (size_t)starts[(size_t)s * E + e] * I;
                float loss = loss_grad(arch, pe, g, P, x, x + (size_t)W * I, I, H, W, O, buf);
                losses[(size_t)s * E + e] = loss;
                if (clip > 0.0f && (bad[e] || guard_step(g, P, loss, clip))) {
                    bad[e] = 1;
                    continue;
                }
                adam(pe, me, ve, g, P, lr, b1, b2, eps, step0 + s + 1);
            }
        }
        free(g);
        free(buf);
    }
    return failed;
}

/* Loss and gradient of one window per copy, no update (for the agreement tests). */
int rlstm_grad(int arch, int E, int P, const float *params, float *grads, const float *data,
               const int64_t *starts, int I, int H, int W, int HZ, float *losses) {
    int O = HZ * I;
    size_t buf_size = 64 * 2 + 256 * 4 + (H + 2 * I + 2) * 4 * H + 2 * (W * 4 * H + 3 * (W + 1) * H + W * I) +
                      4 * H + 1024;
    float *buf = (float *)malloc(sizeof(float) * buf_size);
    if (!buf) return 1;
    for (int e = 0; e < E; e++) {
        const float *x = data + (size_t)starts[e] * I;
        losses[e] = loss_grad(arch, params + (size_t)e * P, grads + (size_t)e * P, P, x, x + (size_t)W * I,
                              I, H, W, O, buf);
    }
    free(buf);
    return 0;
}
