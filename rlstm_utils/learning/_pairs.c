/* The probability probe's far-pair test (float64): which pairs rlstm_utils/surveillance/probability.py's probe
 * must compute, pair by pair, stopping at a pair's first segment that is not far.
 *
 * A surveillance kernel, not training: it lives beside _kernels.c and _imm.c only because all three are compiled
 * into one library by rlstm_utils/learning/native.py, with the portable flags (IEEE arithmetic in source order, no
 * fused multiply-add). The same operations in the same order as the NumPy test (probability._near_numpy), NaN
 * kept as NumPy keeps it (np.minimum / np.maximum propagate it; a comparison with NaN is false), so the two give
 * the same pairs (tested). */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

static double np_min(double x, double y) { return (isnan(x) || isnan(y)) ? NAN : (x < y ? x : y); }
static double np_max(double x, double y) { return (isnan(x) || isnan(y)) ? NAN : (x > y ? x : y); }

/* near[p] = 1 unless every segment of pair p lies further than z sigmas outside the minima on one axis at least:
 * horizontally, on the plane, the centres' distance at a segment's ends, less half the segment's relative motion,
 * over div (the plane's stretch with its margin; 0: none), against z times the larger of the relative position's
 * sigmas at its ends; vertically, both ends on one side and the nearer beyond min_v by z times the larger vertical
 * sigma (floored at 1 mm, as the probability floors it). pos (N, S, 3), sig_h and sig_v (N, S), pairs (P, 2), rho
 * (P) or NULL: a pair's correlation, used where > 0. */
void rlstm_pairs_near(long P, int S, const double *pos, const double *sig_h, const double *sig_v,
                      const int64_t *pairs, const double *rho, double min_h, double min_v, double z, double div,
                      unsigned char *near) {
    for (long p = 0; p < P; p++) {
        const int64_t a = pairs[2 * p], b = pairs[2 * p + 1];
        const double *pa = pos + a * S * 3, *pb = pos + b * S * 3, *sa = sig_h + a * S, *sb = sig_h + b * S;
        const double *va = sig_v + a * S, *vb = sig_v + b * S;
        const double r2 = (rho != NULL && rho[p] > 0) ? 2 * rho[p] : 0.0;
        double dx0 = 0, dy0 = 0, dist0 = 0, sh0 = 0, dz0 = 0, sv0 = 0;
        near[p] = 0;
        for (int t = 0; t < S; t++) {
            const double dx = pa[3 * t] - pb[3 * t], dy = pa[3 * t + 1] - pb[3 * t + 1];
            const double dist = sqrt(dx * dx + dy * dy);    /* hypot's within 1e-15 relative: see below */
            double vh = sa[t] * sa[t] + sb[t] * sb[t];
            if (r2 > 0) vh = vh - r2 * sa[t] * sb[t];
            const double sh = sqrt(vh);
            const double dz = pa[3 * t + 2] - pb[3 * t + 2];
            double vv = va[t] * va[t] + vb[t] * vb[t];
            if (r2 > 0) vv = vv - r2 * va[t] * vb[t];
            const double sv = np_max(sqrt(np_max(vv, 0.0)), 1e-3);
            if (t > 0) {
                const double step = sqrt((dx - dx0) * (dx - dx0) + (dy - dy0) * (dy - dy0));
                double lower = np_min(dist0, dist) - 0.5 * step;
                if (div > 0) lower = lower / div;
                const double lhs = lower - min_h, rhs = z * np_max(sh0, sh);
                /* a margin far above sqrt's error against hypot (a few ulps of the distances): outside it the
                 * test is hypot's; inside it (or with an infinity or NaN) it is done again with hypot itself */
                const double tol = 1e-12 * (fabs(dist0) + fabs(dist) + step + fabs(min_h) + fabs(rhs));
                int far_seg = lhs > rhs;
                if (!(fabs(lhs - rhs) > tol)) {
                    double exact = np_min(hypot(dx0, dy0), hypot(dx, dy)) - 0.5 * hypot(dx - dx0, dy - dy0);
                    if (div > 0) exact = exact / div;
                    far_seg = exact - min_h > rhs;
                }
                /* or vertically apart all along the segment: the two ends on one side, the nearer end
                 * further than z vertical sigmas (the larger end's, with a margin for rounding) beyond min_v */
                const int side = (dz0 > 0 && dz > 0) || (dz0 < 0 && dz < 0);
                const int far_v = side && (np_min(fabs(dz0), fabs(dz)) - min_v > z * np_max(sv0, sv) * (1 + 1e-9) + 1e-9);
                if (!far_seg && !far_v) {
                    near[p] = 1;
                    break;
                }
            }
            dx0 = dx, dy0 = dy, dist0 = dist, sh0 = sh, dz0 = dz, sv0 = sv;
        }
    }
}
