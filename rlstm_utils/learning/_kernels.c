/* Native training loop for the ensembles of rlstm_utils.learning.models.
 *
 * One call runs n_steps Adam iterations for every copy: for copy e and step s
 * the window starts at row starts[s*E + e] of `data` (rows of I floats):
 * W input rows, then HZ target rows. Forward, the backward pass through time
 * written out by hand, and Adam, all per copy; copies are independent, so
 * they run in parallel (OpenMP) and each keeps its weights in cache.
 *
 * Layouts follow rlstm_utils.learning.models (PyTorch's): a copy's parameters are one
 * row of P floats, in the order of Ensemble.param_spec(). LSTM and BiLSTM copies go in
 * blocks of LANES (16 with AVX-512, 8 with AVX, else 4) across SIMD lanes (lanes_*, below): the same
 * arithmetic per copy, each vector operation over LANES copies (GCC/Clang vector types, so the
 * accumulators stay in registers); the rest (E % LANES) copy by copy. The Python side
 * (rlstm_utils/learning/native.py) checks this against autograd in the tests.
 */
#define _POSIX_C_SOURCE 200112L
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#define FLUSH_DENORMALS() _mm_setcsr(_mm_getcsr() | 0x8040) /* FTZ + DAZ, as tiny weights slow x86 */
#else
#define FLUSH_DENORMALS()
#endif

enum { MLP = 0, RNN = 1, LSTM = 2, BILSTM = 3 };

/* Two builds (rlstm_utils/learning/native.py). The default, portable one (no -ffast-math, -ffp-contract=off) gives
 * the same bits on any x86-64 machine for any thread count: every float operation is IEEE-rounded in
 * source order, every multiply-add that the code writes as fmaf / vfma is fused (rounded once, one
 * instruction with FMA hardware, libm's exact fmaf without it), the only reductions run sequentially, and
 * exp/tanh are written out below (no libm, whose expf differs between versions and CPUs). RLSTM_FAST
 * (opt-in, -ffast-math -march=native) uses libm in the copy-by-copy path and lets the compiler
 * reassociate sums there: faster for the MLP, results depend on the machine. */
#if defined(RLSTM_FAST) && !defined(__FMA__) && !defined(__aarch64__)
#define fmaf(a, b, c) ((a) * (b) + (c))          /* fast build, no FMA hardware: no software fmaf */
#endif

/* exp's clamps and polynomial (rl_exp, v_expn) */
#define EXP_LO (-87.0f)
#define EXP_HI 88.0f
#define EXP_C6 0.001381461275741458f
#define EXP_C5 0.008368710055947304f
#define EXP_C4 0.04166838899254799f
#define EXP_C3 0.1666652113199234f
#define EXP_C2 0.4999999403953552f

#ifdef RLSTM_FAST
#define EXPF expf
#define TANHF tanhf
#define SIMD_SUM _Pragma("omp simd reduction(+ : s)")
#else
#define SIMD_SUM
/* exp(x) = 2^n exp(r), x = n ln2 + r, |r| <= ln2 / 2 (Cody-Waite split of ln2), exp(r) by a degree-6
 * polynomial (minimax for relative error, fitted in float64: 6.2e-8 relative on the reduced range, as
 * accurate as the degree-7 Taylor series it replaced), evaluated with fused multiply-adds. About 1 ulp;
 * NaN stays NaN (the guards rely on it). lanes_* use the same steps on vectors (v_expn, below). */
static inline float rl_exp(float x) {
    x = x < EXP_LO ? EXP_LO : x;
    x = x > EXP_HI ? EXP_HI : x;
    float t = fmaf(x, 1.44269504088896341f, 12582912.0f); /* 1.5 * 2^23: rounds x / ln2 to an integer n */
    float n = t - 12582912.0f;
    float r = fmaf(-n, 0.693145751953125f, x);        /* ln2, high part */
    r = fmaf(-n, 1.428606765330187e-06f, r);          /* ln2, low part */
    float p = EXP_C6;
    p = fmaf(p, r, EXP_C5);
    p = fmaf(p, r, EXP_C4);
    p = fmaf(p, r, EXP_C3);
    p = fmaf(p, r, EXP_C2);
    p = fmaf(p, r, 1.0f);
    p = fmaf(p, r, 1.0f);
    uint32_t u, e;
    memcpy(&u, &t, sizeof u);
    e = (u + (127u - 0x4B400000u)) << 23;            /* the bits of t are 0x4B400000 + n: 2^n */
    float scale;
    memcpy(&scale, &e, sizeof scale);
    return p * scale;
}
/* tanh(x) = 2 sigmoid(2x) - 1: one division, no sign logic; absolute error ~1e-7 near 0 */
static inline float rl_tanh(float x) { return fmaf(2.0f, 1.0f / (1.0f + rl_exp(-2.0f * x)), -1.0f); }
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
        for (int k = 0; k < K; k++) s = fmaf(wo[k], x[k], s);
        y[o] = s + (b ? b[o] : 0.0f);
    }
}

/* dense for the MLP's layers: eight partial sums (k mod 8) added in a fixed tree, so the products
 * fill vector lanes without reassociation that depends on the machine */
typedef float v8 __attribute__((vector_size(8 * sizeof(float))));
static void dense8(const float *w, const float *b, const float *x, int O, int K, float *y) {
    for (int o = 0; o < O; o++) {
        const float *wo = w + (size_t)o * K;
        v8 acc = {0};
        int k = 0;
        for (; k + 8 <= K; k += 8) {
            v8 wv, xv;
            memcpy(&wv, wo + k, sizeof wv);
            memcpy(&xv, x + k, sizeof xv);
            for (int l = 0; l < 8; l++) acc[l] = fmaf(wv[l], xv[l], acc[l]);
        }
        float s = ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]));
        for (; k < K; k++) s = fmaf(wo[k], x[k], s);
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
        for (int k = 0; k < K; k++) dwo[k] = fmaf(d, x[k], dwo[k]);
        if (db) db[o] += d;
        if (dx) {
#pragma omp simd
            for (int k = 0; k < K; k++) dx[k] = fmaf(d, wo[k], dx[k]);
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
            for (int g = 0; g < G; g++) a[g] = fmaf(row[g], xk, a[g]);
        }
        for (int k = 0; k < (t > 0 ? H : 0); k++) {   /* h_{-1} = 0: no recurrent products at step 0 */
            float hk = hp[k];
            const float *restrict row = wT + k * G;
#pragma omp simd
            for (int g = 0; g < G; g++) a[g] = fmaf(row[g], hk, a[g]);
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
            c[j] = fmaf(a[H + j], cp[j], a[j] * a[2 * H + j]);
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
            for (int g = 0; g < G; g++) gihT[k * G + g] = fmaf(dg[g], xk, gihT[k * G + g]);
        }
        if (t == 0) break;                      /* h_{-1} = 0, and dh_{-1} is not needed */
        memset(dhn, 0, sizeof(float) * H);
        for (int g = 0; g < G; g++) {
            float d = dg[g];
            float *restrict gw = gw_hh + g * H;
            const float *restrict w = w_hh + g * H;
#pragma omp simd
            for (int k = 0; k < H; k++) {
                gw[k] = fmaf(d, hp[k], gw[k]);
                dhn[k] = fmaf(d, w[k], dhn[k]);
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
            for (int k = 0; k < I; k++) s = fmaf(w_ih[g * I + k], xt[k], s);
            h[g] = s;
        }
        for (int k = 0; k < H; k++) {
            float hk = hp[k];
#pragma omp simd
            for (int g = 0; g < H; g++) h[g] = fmaf(wT[k * H + g], hk, h[g]);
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
            for (int k = 0; k < I; k++) gw_ih[g * I + k] = fmaf(d, xt[k], gw_ih[g * I + k]);
#pragma omp simd
            for (int k = 0; k < H; k++) {
                gw_hh[g * H + k] = fmaf(d, hp[k], gw_hh[g * H + k]);
                dhn[k] = fmaf(d, w_hh[g * H + k], dhn[k]);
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
        loss = fmaf(r, r, loss);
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
        dense8(w0, b0, x, Wd, K0, h1);
        for (int k = 0; k < Wd; k++) h1[k] = h1[k] > 0 ? h1[k] : 0;
        dense8(w1, b1, h1, Wd, Wd, h2);
        for (int k = 0; k < Wd; k++) h2[k] = h2[k] > 0 ? h2[k] : 0;
        dense8(w2, b2, h2, Wd, Wd, h3);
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
    float a = lr / bc1, ibc2 = 1.0f / bc2;
#pragma omp simd
    for (int k = 0; k < P; k++) {
        m[k] = fmaf(g[k] - m[k], 1.0f - b1, m[k]);
        v[k] = fmaf(v[k], b2, (1.0f - b2) * g[k] * g[k]);
        p[k] -= a * m[k] / fmaf(sqrtf(v[k]), ibc2, eps);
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

/* ---- LSTM and BiLSTM with copies across SIMD lanes ----------------------------------------------------
 * A block of LANES copies is trained together: every array holds LANES values per element, one per copy
 * (params[k * LANES + l] is parameter k of copy l of the block), so each line below is one vector operation
 * over copies, with no reduction across lanes. Each copy's arithmetic is the scalar path's (loss_grad
 * with arch LSTM or BILSTM, guard_step, adam), operation for operation in the same order: the same bits (tested:
 * a copy trained in a block equals the copy trained alone). Weights, Adam state and gradients stay in
 * this layout for the whole call. */
#if defined(__AVX512F__)
#define LANES 16                                /* one zmm register */
#elif defined(__AVX__)
#define LANES 8                                 /* one ymm register */
#else
#define LANES 4                                 /* SSE2, NEON */
#endif
#define LANES_MIN ((LANES + 2) / 3)             /* the fewest copies worth a block of their own */

typedef struct {
    float *p, *m, *v, *g;                   /* P x LANES */
    float *x, *y;                           /* window inputs W x I x LANES, targets O x LANES */
    float *acts, *cs, *hs, *tcs;            /* saved forward state, x LANES */
    float *dc, *dh, *hcat, *dgs, *out, *dy, *loss, *ss, *scale; /* scratch; dgs: W x G gate derivatives */
    int *ok;
} lanes_ws;

typedef float vec __attribute__((vector_size(LANES * sizeof(float)))); /* one value per copy of the block */

/* a * b + c rounded once, lane by lane: the fmaf of the scalar path, one instruction where the CPU has it */
static inline vec vfma(vec a, vec b, vec c) {
#if LANES == 16
    return (vec)_mm512_fmadd_ps((__m512)a, (__m512)b, (__m512)c);
#elif LANES == 8 && defined(__FMA__)
    return (vec)_mm256_fmadd_ps((__m256)a, (__m256)b, (__m256)c);
#elif LANES == 4 && defined(__FMA__) && (defined(__x86_64__) || defined(__i386__))
    return (vec)_mm_fmadd_ps((__m128)a, (__m128)b, (__m128)c);
#else
    vec r;
    for (int l = 0; l < LANES; l++) r[l] = fmaf(a[l], b[l], c[l]);
    return r;
#endif
}

/* Lane-wise max(c, x) and min(c, x) that keep a NaN x (x86's max/min return their second operand when
 * either is NaN): the clamps of rl_exp, two instructions instead of compares and blends. */
static inline vec vclamp_lo(vec c, vec x) {
#if LANES == 16
    return (vec)_mm512_max_ps((__m512)c, (__m512)x);
#elif LANES == 8
    return (vec)_mm256_max_ps((__m256)c, (__m256)x);
#elif defined(__x86_64__) || defined(__i386__)
    return (vec)_mm_max_ps((__m128)c, (__m128)x);
#else
    vec r;
    for (int l = 0; l < LANES; l++) r[l] = x[l] < c[l] ? c[l] : x[l];
    return r;
#endif
}
static inline vec vclamp_hi(vec c, vec x) {
#if LANES == 16
    return (vec)_mm512_min_ps((__m512)c, (__m512)x);
#elif LANES == 8
    return (vec)_mm256_min_ps((__m256)c, (__m256)x);
#elif defined(__x86_64__) || defined(__i386__)
    return (vec)_mm_min_ps((__m128)c, (__m128)x);
#else
    vec r;
    for (int l = 0; l < LANES; l++) r[l] = x[l] > c[l] ? c[l] : x[l];
    return r;
#endif
}

typedef uint32_t uvec __attribute__((vector_size(LANES * sizeof(uint32_t))));
/* lanes_step's parts are inlined into it, so that a shape given as constants there unrolls them */
#define INLINE inline __attribute__((always_inline))

/* rl_exp, operation for operation, on n <= 4 vectors of LANES values, stage by stage: with n = 4, four
 * independent chains are in flight (the polynomial alone is six dependent multiply-adds) */
static INLINE void v_expn(vec *x, int n) {
    const vec zero = {0};
    vec t[4], m[4], r[4], p[4];
    for (int i = 0; i < n; i++) x[i] = vclamp_lo(zero + EXP_LO, x[i]);
    for (int i = 0; i < n; i++) x[i] = vclamp_hi(zero + EXP_HI, x[i]);
    for (int i = 0; i < n; i++) t[i] = vfma(x[i], zero + 1.44269504088896341f, zero + 12582912.0f);
    for (int i = 0; i < n; i++) m[i] = t[i] - 12582912.0f;
    for (int i = 0; i < n; i++) r[i] = vfma(-m[i], zero + 0.693145751953125f, x[i]);
    for (int i = 0; i < n; i++) r[i] = vfma(-m[i], zero + 1.428606765330187e-06f, r[i]);
    for (int i = 0; i < n; i++) p[i] = vfma(zero + EXP_C6, r[i], zero + EXP_C5);
    for (int i = 0; i < n; i++) p[i] = vfma(p[i], r[i], zero + EXP_C4);
    for (int i = 0; i < n; i++) p[i] = vfma(p[i], r[i], zero + EXP_C3);
    for (int i = 0; i < n; i++) p[i] = vfma(p[i], r[i], zero + EXP_C2);
    for (int i = 0; i < n; i++) p[i] = vfma(p[i], r[i], zero + 1.0f);
    for (int i = 0; i < n; i++) p[i] = vfma(p[i], r[i], zero + 1.0f);
    for (int i = 0; i < n; i++) x[i] = p[i] * (vec)(((uvec)t[i] + (127u - 0x4B400000u)) << 23);
}
/* y = sigmoid(a) and y = tanh(a) = 2 sigmoid(2a) - 1 of n <= 4 vectors (y may be a) */
static INLINE void v_sigmn(const vec *a, vec *y, int n) {
    vec x[4];
    for (int i = 0; i < n; i++) x[i] = -a[i];
    v_expn(x, n);
    for (int i = 0; i < n; i++) y[i] = 1.0f / (1.0f + x[i]);
}
static INLINE void v_tanhn(const vec *a, vec *y, int n) {
    const vec zero = {0};
    vec x[4];
    for (int i = 0; i < n; i++) x[i] = -2.0f * a[i];
    v_expn(x, n);
    for (int i = 0; i < n; i++) y[i] = vfma(zero + 2.0f, 1.0f / (1.0f + x[i]), zero - 1.0f);
}
/* The gates i, f, g, o of hidden units j .. j + n - 1 (n <= 4) activated in place: act holds the 4H gates */
static INLINE void lstm_gates(vec *act, int H, int j, int n) {
    v_sigmn(act + j, act + j, n);
    v_sigmn(act + H + j, act + H + j, n);
    v_tanhn(act + 2 * H + j, act + 2 * H + j, n);
    v_sigmn(act + 3 * H + j, act + 3 * H + j, n);
}

/* a[r] += sum_k w[r * K + k] v[k], r = 0..7: eight rows of one weight matrix, each v[k] loaded once
 * (inlined, so a[] lives in registers) */
static inline void rows8(vec *restrict a, const vec *restrict w, int K, const vec *restrict v) {
    for (int k = 0; k < K; k++) {
        vec x = v[k];
        for (int r = 0; r < 8; r++) a[r] = vfma(w[(size_t)r * K + k], x, a[r]);
    }
}

/* The saved forward state of one LSTM core of a block (x LANES): gate activations, cell and hidden states,
 * tanh of the cells. */
typedef struct {
    vec *acts, *cs, *hs, *tcs;
} lanes_core;

/* One LSTM core over the window (reverse: read backwards, as lstm_fwd); p: its w_ih, w_hh, b_ih, b_hh. */
static INLINE void lanes_fwd(const vec *p, const vec *X, int I, int H, int W, int reverse, lanes_core *st) {
    int G = 4 * H;
    const vec *w_ih = p, *w_hh = w_ih + (size_t)G * I, *b_ih = w_hh + (size_t)G * H, *b_hh = b_ih + G;
    vec *acts = st->acts, *cs = st->cs, *hs = st->hs, *tcs = st->tcs;
    const vec zero = {0};
    for (int k = 0; k < H; k++) cs[k] = hs[k] = zero;
    /* the inputs' part of every step's pre-activations first, a = (b_ih + b_hh) + sum_k w_ih x_k, gate by gate
     * over the W steps (a gate's weights stay in registers), into acts */
    for (int q = 0; q < G; q++) {
        const vec *wi = w_ih + (size_t)q * I;
        vec b = b_ih[q] + b_hh[q];
        for (int t = 0; t < W; t++) {
            const vec *xt = X + (size_t)(reverse ? W - 1 - t : t) * I;
            vec acc = b;
            for (int k = 0; k < I; k++) acc = vfma(wi[k], xt[k], acc);
            acts[(size_t)t * G + q] = acc;
        }
    }
    /* then the recurrence: a += sum_k w_hh h_k, in the scalar path's order; eight gates at a time, so each h_k
     * loaded serves eight products */
    for (int t = 0; t < W; t++) {
        const vec *hp = hs + (size_t)t * H, *cp = cs + (size_t)t * H;
        vec *act = acts + (size_t)t * G;
        /* h_{-1} = 0, so step 0 has no recurrent products: w * 0 + a is a for finite w, and a zero of either sign
         * activates to the same value (the scalar path skips them too, so a lane with non-finite weights agrees) */
        int q = t == 0 ? G : 0;
        for (; q + 8 <= G; q += 8) {
            const vec *wh = w_hh + (size_t)q * H;
            vec a[8];
            for (int r = 0; r < 8; r++) a[r] = act[q + r];
            rows8(a, wh, H, hp);
            for (int r = 0; r < 8; r++) act[q + r] = a[r];
        }
        for (; q < G; q++) {                    /* G = 4H: the rest when H is odd */
            vec acc = act[q];
            for (int k = 0; k < H; k++) acc = vfma(w_hh[(size_t)q * H + k], hp[k], acc);
            act[q] = acc;
        }
        vec *c = cs + (size_t)(t + 1) * H, *h = hs + (size_t)(t + 1) * H, *tc = tcs + (size_t)t * H;
        int j4 = H - H % 4;                     /* four hidden units at a time, the last H % 4 one by one */
        for (int j = 0; j < j4; j += 4) lstm_gates(act, H, j, 4);
        for (int j = j4; j < H; j++) lstm_gates(act, H, j, 1);
        for (int j = 0; j < H; j++) c[j] = vfma(act[H + j], cp[j], act[j] * act[2 * H + j]);
        for (int j = 0; j < j4; j += 4) v_tanhn(c + j, tc + j, 4);
        for (int j = j4; j < H; j++) v_tanhn(c + j, tc + j, 1);
        for (int j = 0; j < H; j++) h[j] = act[3 * H + j] * tc[j];
    }
}

/* The head: out = fw h + fb over K inputs, the loss (mean squared error over O), its gradients (gfw, gfb)
 * and dh = fw^T dy (K), as head() and dense_back() of the scalar path. */
static INLINE void lanes_head(const vec *fw, const vec *fb, const vec *hW, const vec *Y, int O, int K, vec *gfw,
                              vec *gfb, vec *dh, vec *out, vec *dy, vec *loss) {
    const vec zero = {0};
    for (int o = 0; o < O; o++) {
        vec acc = zero;
        for (int k = 0; k < K; k++) acc = vfma(fw[o * K + k], hW[k], acc);
        out[o] = acc + fb[o];
    }
    vec l2 = zero;
    for (int o = 0; o < O; o++) {
        vec r = out[o] - Y[o];
        l2 = vfma(r, r, l2);
        dy[o] = 2.0f * r / (float)O;
    }
    loss[0] = l2 / (float)O;
    for (int k = 0; k < K; k++) dh[k] = zero;
    for (int o = 0; o < O; o++) {
        vec d = dy[o];
        for (int k = 0; k < K; k++) {
            gfw[o * K + k] = vfma(d, hW[k], zero);
            dh[k] = vfma(d, fw[o * K + k], dh[k]);
        }
        gfb[o] = zero + d;
    }
}

/* Backpropagation through time of one core, from dh (H, overwritten) at its last step: its gradients g
 * (gw_ih, gw_hh, gb_ih, gb_hh), as lstm_bwd. dc (H) and dgs (W x G) are scratch. */
static INLINE void lanes_bwd(const vec *p, vec *g, const vec *X, int I, int H, int W, int reverse,
                             const lanes_core *st, vec *dh, vec *dc, vec *dgs) {
    int G = 4 * H;
    const vec *w_hh = p + (size_t)G * I;
    vec *gw_ih = g, *gw_hh = gw_ih + (size_t)G * I, *gb_ih = gw_hh + (size_t)G * H, *gb_hh = gb_ih + G;
    const vec *acts = st->acts, *cs = st->cs, *hs = st->hs, *tcs = st->tcs;
    const vec zero = {0};
    /* backward through time: the gate derivatives of every step (dgs, W x G: gate q of step t at t * G + q, so
     * that each step's are written and read contiguously), dh_{t-1} = sum_q dg_q w_hh[q]
     * summed over q in the scalar path's order, eight k at a time */
    for (int k = 0; k < H; k++) dc[k] = zero;
    for (int t = W - 1; t >= 0; t--) {
        const vec *a = acts + (size_t)t * G, *tc = tcs + (size_t)t * H, *cp = cs + (size_t)t * H;
        for (int j = 0; j < H; j++) {
            vec ai = a[j], af = a[H + j], ag = a[2 * H + j], ao = a[3 * H + j], tcj = tc[j], dhj = dh[j];
            vec dcj = dc[j] + dhj * ao * (1.0f - tcj * tcj);
            dgs[(size_t)t * G + 3 * H + j] = dhj * tcj * ao * (1.0f - ao);
            dgs[(size_t)t * G + j] = dcj * ag * ai * (1.0f - ai);
            dgs[(size_t)t * G + H + j] = dcj * cp[j] * af * (1.0f - af);
            dgs[(size_t)t * G + 2 * H + j] = dcj * ai * (1.0f - ag * ag);
            dc[j] = dcj * af;
        }
        if (t == 0) break;                      /* dh_{-1} is not needed */
        int k = 0;
        for (; k + 8 <= H; k += 8) {
            vec a0 = zero, a1 = zero, a2 = zero, a3 = zero, a4 = zero, a5 = zero, a6 = zero, a7 = zero;
            for (int q = 0; q < G; q++) {
                vec d = dgs[(size_t)t * G + q];
                const vec *wq = w_hh + (size_t)q * H + k;
                a0 = vfma(d, wq[0], a0);
                a1 = vfma(d, wq[1], a1);
                a2 = vfma(d, wq[2], a2);
                a3 = vfma(d, wq[3], a3);
                a4 = vfma(d, wq[4], a4);
                a5 = vfma(d, wq[5], a5);
                a6 = vfma(d, wq[6], a6);
                a7 = vfma(d, wq[7], a7);
            }
            dh[k] = a0;
            dh[k + 1] = a1;
            dh[k + 2] = a2;
            dh[k + 3] = a3;
            dh[k + 4] = a4;
            dh[k + 5] = a5;
            dh[k + 6] = a6;
            dh[k + 7] = a7;
        }
        for (; k < H; k++) {
            vec acc = zero;
            for (int q = 0; q < G; q++) acc = vfma(dgs[(size_t)t * G + q], w_hh[(size_t)q * H + k], acc);
            dh[k] = acc;
        }
    }
    /* weight gradients: sums over t = W-1 .. 0 (the scalar path's order), in registers */
    int q0 = 0;
    for (; q0 + 4 <= G; q0 += 4) {               /* biases and input weights: four gates at a time */
        const vec *d0 = dgs + q0, *d1 = d0 + 1, *d2 = d1 + 1, *d3 = d2 + 1;
        vec a0 = zero, a1 = zero, a2 = zero, a3 = zero;
        for (int t = W - 1; t >= 0; t--) {
            a0 += d0[(size_t)t * G];
            a1 += d1[(size_t)t * G];
            a2 += d2[(size_t)t * G];
            a3 += d3[(size_t)t * G];
        }
        gb_ih[q0] = gb_hh[q0] = zero + a0;
        gb_ih[q0 + 1] = gb_hh[q0 + 1] = zero + a1;
        gb_ih[q0 + 2] = gb_hh[q0 + 2] = zero + a2;
        gb_ih[q0 + 3] = gb_hh[q0 + 3] = zero + a3;
        for (int k = 0; k < I; k++) {
            a0 = a1 = a2 = a3 = zero;
            for (int t = W - 1; t >= 0; t--) {
                vec x = X[(size_t)(reverse ? W - 1 - t : t) * I + k];
                a0 = vfma(d0[(size_t)t * G], x, a0);
                a1 = vfma(d1[(size_t)t * G], x, a1);
                a2 = vfma(d2[(size_t)t * G], x, a2);
                a3 = vfma(d3[(size_t)t * G], x, a3);
            }
            gw_ih[(size_t)q0 * I + k] = zero + a0;
            gw_ih[(size_t)(q0 + 1) * I + k] = zero + a1;
            gw_ih[(size_t)(q0 + 2) * I + k] = zero + a2;
            gw_ih[(size_t)(q0 + 3) * I + k] = zero + a3;
        }
    }
    for (int q = 0; q < G; q++) {
        const vec *d = dgs + q;
        vec acc;
        int k = 0;
        for (; k + 8 <= H; k += 8) {
            vec a0 = zero, a1 = zero, a2 = zero, a3 = zero, a4 = zero, a5 = zero, a6 = zero, a7 = zero;
            for (int t = W - 1; t >= 1; t--) {  /* t = 0: h_{-1} = 0 */
                vec dt = d[(size_t)t * G];
                const vec *ht = hs + (size_t)t * H + k;
                a0 = vfma(dt, ht[0], a0);
                a1 = vfma(dt, ht[1], a1);
                a2 = vfma(dt, ht[2], a2);
                a3 = vfma(dt, ht[3], a3);
                a4 = vfma(dt, ht[4], a4);
                a5 = vfma(dt, ht[5], a5);
                a6 = vfma(dt, ht[6], a6);
                a7 = vfma(dt, ht[7], a7);
            }
            vec *gq = gw_hh + (size_t)q * H + k;
            gq[0] = zero + a0;
            gq[1] = zero + a1;
            gq[2] = zero + a2;
            gq[3] = zero + a3;
            gq[4] = zero + a4;
            gq[5] = zero + a5;
            gq[6] = zero + a6;
            gq[7] = zero + a7;
        }
        for (; k < H; k++) {
            acc = zero;
            for (int t = W - 1; t >= 1; t--) acc = vfma(d[(size_t)t * G], hs[(size_t)t * H + k], acc);
            gw_hh[(size_t)q * H + k] = zero + acc;
        }
    }
}

/* One step of a block: loss and gradients of every lane's window (w->x, w->y). LSTM: one core and a head
 * on its last hidden state; BiLSTM: a forward and a reverse core, the head on both (as loss_grad). */
static INLINE void lanes_step_shape(lanes_ws *w, int bi, int I, int H, int W, int O) {
    int G = 4 * H, np = G * I + G * H + 2 * G, K = bi ? 2 * H : H;
    const vec *p = (const vec *)w->p, *X = (const vec *)w->x, *fw = p + (size_t)(bi + 1) * np, *fb = fw + (size_t)O * K;
    vec *g = (vec *)w->g, *gfw = g + (size_t)(bi + 1) * np, *gfb = gfw + (size_t)O * K, *dh = (vec *)w->dh,
        *hcat = (vec *)w->hcat;
    lanes_core st[2];
    for (int c = 0; c <= bi; c++) {
        st[c].acts = (vec *)w->acts + (size_t)c * W * G;
        st[c].cs = (vec *)w->cs + (size_t)c * (W + 1) * H;
        st[c].hs = (vec *)w->hs + (size_t)c * (W + 1) * H;
        st[c].tcs = (vec *)w->tcs + (size_t)c * W * H;
        lanes_fwd(p + (size_t)c * np, X, I, H, W, c, &st[c]);
        for (int k = 0; k < H; k++) hcat[c * H + k] = st[c].hs[(size_t)W * H + k];
    }
    lanes_head(fw, fb, hcat, (const vec *)w->y, O, K, gfw, gfb, dh, (vec *)w->out, (vec *)w->dy, (vec *)w->loss);
    for (int c = 0; c <= bi; c++)
        lanes_bwd(p + (size_t)c * np, g + (size_t)c * np, X, I, H, W, c, &st[c], dh + (size_t)c * H, (vec *)w->dc,
                  (vec *)w->dgs);
}

/* One step of a block. The shapes the project trains (hidden 16, windows of 15 points and 2 to predict, 3, 4
 * or 7 inputs: RLSTM, its time-aware and residual variants; LSTM or BiLSTM) are compiled with their sizes as
 * constants, so that the compiler unrolls the loops over them: the same operations in the same order, a few
 * per cent faster. Any other shape runs the general code. */
static void lanes_step(lanes_ws *w, int bi, int I, int H, int W, int O) {
#define SHAPE(I_)                                                                                                \
    if (I == I_ && H == 16 && W == 15 && O == 2 * I_) {                                                          \
        if (bi)                                                                                                  \
            lanes_step_shape(w, 1, I_, 16, 15, 2 * I_);                                                          \
        else                                                                                                     \
            lanes_step_shape(w, 0, I_, 16, 15, 2 * I_);                                                          \
        return;                                                                                                  \
    }
    SHAPE(3)
    SHAPE(4)
    SHAPE(7)
#undef SHAPE
    lanes_step_shape(w, bi, I, H, W, O);
}

/* guard_step and adam of the scalar path, per lane; lanes with ok[l] == 0 keep their state. */
static void lanes_update(lanes_ws *w, int P, float lr, float b1, float b2, float eps, long step, float clip,
                         int *bad) {
    float *g = w->g, *ss = w->ss, *scale = w->scale;
    int *ok = w->ok;
    for (int l = 0; l < LANES; l++) ok[l] = 1;
    if (clip > 0.0f) {
        for (int l = 0; l < LANES; l++) ss[l] = 0.0f;
        for (int k = 0; k < P; k++)
#pragma omp simd
            for (int l = 0; l < LANES; l++) ss[l] += g[k * LANES + l] * g[k * LANES + l];
        for (int l = 0; l < LANES; l++) {
            if (bad[l] || !finite_bits(w->loss[l]) || !finite_bits(ss[l])) {
                bad[l] = 1;
                ok[l] = 0;
            }
            scale[l] = ss[l] > clip * clip ? clip / sqrtf(ss[l]) : 1.0f;   /* x 1.0f: exact */
        }
        for (int k = 0; k < P; k++)
#pragma omp simd
            for (int l = 0; l < LANES; l++) g[k * LANES + l] *= scale[l];
    }
#ifdef RLSTM_FAST
    float bc1 = 1.0f - powf(b1, (float)step), bc2 = sqrtf(1.0f - powf(b2, (float)step));
#else
    float bc1 = 1.0f - pow_int(b1, step), bc2 = sqrtf(1.0f - pow_int(b2, step));
#endif
    float a = lr / bc1, ibc2 = 1.0f / bc2;
    int all_ok = 1;
    for (int l = 0; l < LANES; l++) all_ok &= ok[l];
    float *p = w->p, *m = w->m, *v = w->v;
    if (all_ok) {                               /* the common case: every lane updates, one flat loop */
#pragma omp simd
        for (size_t i = 0; i < (size_t)P * LANES; i++) {
            float mk = fmaf(g[i] - m[i], 1.0f - b1, m[i]);
            float vk = fmaf(v[i], b2, (1.0f - b2) * g[i] * g[i]);
            p[i] = p[i] - a * mk / fmaf(sqrtf(vk), ibc2, eps);
            m[i] = mk;
            v[i] = vk;
        }
        return;
    }
    for (int k = 0; k < P; k++)
#pragma omp simd
        for (int l = 0; l < LANES; l++) {
            size_t i = (size_t)k * LANES + l;
            float mk = fmaf(g[i] - m[i], 1.0f - b1, m[i]);
            float vk = fmaf(v[i], b2, (1.0f - b2) * g[i] * g[i]);
            float pk = p[i] - a * mk / fmaf(sqrtf(vk), ibc2, eps);
            m[i] = ok[l] ? mk : m[i];
            v[i] = ok[l] ? vk : v[i];
            p[i] = ok[l] ? pk : p[i];
        }
}

/* n_steps iterations of the copies e0 .. min(e0 + LANES, E) - 1. A last block of fewer than LANES copies
 * fills its other lanes with copies of its first (computed, never written back: lanes are independent, so
 * the real copies' bits do not change). Returns 1 when out of memory. */
static int lanes_block(int bi, int e0, int E, int P, float *params, float *m, float *v, long step0,
                       const float *data, const int64_t *starts, int n_steps, int I, int H, int W, int HZ, float lr,
                       float b1, float b2, float eps, float *losses, float clip, int *bad) {
    int O = HZ * I, G = 4 * H, C = bi + 1;     /* C: LSTM cores (2: BiLSTM) */
    size_t n = (size_t)LANES * (4 * (size_t)P + (size_t)W * I + O + C * ((size_t)W * G + 2 * (size_t)(W + 1) * H +
                                (size_t)W * H) + H + 2 * (size_t)C * H + (size_t)W * G + O + O + 3) + LANES;
    float *buf = NULL;
    if (posix_memalign((void **)&buf, 64, sizeof(float) * n)) return 1;
    lanes_ws w;
    w.p = buf;
    w.m = w.p + (size_t)P * LANES;
    w.v = w.m + (size_t)P * LANES;
    w.g = w.v + (size_t)P * LANES;
    w.x = w.g + (size_t)P * LANES;
    w.y = w.x + (size_t)W * I * LANES;
    w.acts = w.y + (size_t)O * LANES;
    w.cs = w.acts + (size_t)C * W * G * LANES;
    w.hs = w.cs + (size_t)C * (W + 1) * H * LANES;
    w.tcs = w.hs + (size_t)C * (W + 1) * H * LANES;
    w.dc = w.tcs + (size_t)C * W * H * LANES;
    w.dh = w.dc + (size_t)H * LANES;
    w.hcat = w.dh + (size_t)C * H * LANES;
    w.dgs = w.hcat + (size_t)C * H * LANES;
    w.out = w.dgs + (size_t)W * G * LANES;
    w.dy = w.out + (size_t)O * LANES;
    w.loss = w.dy + (size_t)O * LANES;
    w.ss = w.loss + LANES;
    w.scale = w.ss + LANES;
    w.ok = (int *)(w.scale + LANES);
    int nl = E - e0 < LANES ? E - e0 : LANES, lane[LANES], badl[LANES];   /* lane[l]: the copy in lane l */
    for (int l = 0; l < LANES; l++) {
        lane[l] = e0 + (l < nl ? l : 0);
        badl[l] = bad ? bad[lane[l]] : 0;
    }
    for (int l = 0; l < LANES; l++)
        for (int k = 0; k < P; k++) {
            size_t src = (size_t)lane[l] * P + k, dst = (size_t)k * LANES + l;
            w.p[dst] = params[src];
            w.m[dst] = m[src];
            w.v[dst] = v[src];
        }
    for (int s = 0; s < n_steps; s++) {
        for (int l = 0; l < LANES; l++) {
            const float *x = data + (size_t)starts[(size_t)s * E + lane[l]] * I;
            for (int k = 0; k < W * I; k++) w.x[(size_t)k * LANES + l] = x[k];
            for (int k = 0; k < O; k++) w.y[(size_t)k * LANES + l] = x[(size_t)W * I + k];
        }
        lanes_step(&w, bi, I, H, W, O);
        for (int l = 0; l < nl; l++) losses[(size_t)s * E + e0 + l] = w.loss[l];
        lanes_update(&w, P, lr, b1, b2, eps, step0 + s + 1, clip, bad ? badl : NULL);
    }
    for (int l = 0; l < nl; l++) {
        if (bad) bad[e0 + l] = badl[l];
        for (int k = 0; k < P; k++) {
            size_t dst = (size_t)(e0 + l) * P + k, src = (size_t)k * LANES + l;
            params[dst] = w.p[src];
            m[dst] = w.m[src];
            v[dst] = w.v[src];
        }
    }
    free(buf);
    return 0;
}

int rlstm_train(int arch, int E, int P, float *params, float *m, float *v, long step0,
                const float *data, const int64_t *starts, int n_steps, int I, int H, int W, int HZ,
                float lr, float b1, float b2, float eps, float *losses, int n_threads, float clip, int *bad) {
    int O = HZ * I;
    size_t buf_size = 64 * 2 + 256 * 4 + (H + 2 * I + 2) * 4 * H + 2 * (W * 4 * H + 3 * (W + 1) * H + W * I) +
                      4 * H + 1024;
    int failed = 0;
    /* LSTM, BiLSTM: blocks of LANES copies across SIMD lanes; the remaining E % LANES copies in one more block when
     * they are at least LANES_MIN (a block costs about as much as three copies alone: 8 lanes, AVX2),
     * else one by one below */
#ifdef RLSTM_NO_LANES   /* the copy-by-copy path only (for measurements) */
    int n_blocks = 0, e_rest = 0;
#else
    int lanes = arch == LSTM || arch == BILSTM;
    int n_blocks = lanes ? E / LANES : 0;
    if (lanes && E % LANES >= LANES_MIN) n_blocks++;
    int e_rest = n_blocks * LANES < E ? n_blocks * LANES : E;
#endif
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
    for (int b = 0; b < n_blocks; b++) {
        FLUSH_DENORMALS();
        if (lanes_block(arch == BILSTM, b * LANES, E, P, params, m, v, step0, data, starts, n_steps, I, H, W, HZ, lr,
                        b1, b2, eps, losses, clip, bad))
            failed = 1;
    }
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
    for (int e = e_rest; e < E; e++) {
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
