/* The IMM filter's native path (float64): rlstm_utils/predictors/imm.py's imm_init and imm_step, window by window.
 *
 * A motion model, not training: it lives beside the training kernels (_kernels.c) only because both are compiled
 * into one library by rlstm_utils/learning/native.py, with the same portable flags (IEEE arithmetic in source
 * order). The same equations in the same order as the NumPy path (mixing centred on the combined estimate,
 * F P F^T + Q, the closed-form inverse of the 2 x 2 innovation covariance, mode probabilities in logs); only
 * the summation order inside the small matrix products may differ, so results agree to rounding (tested). */
#include <math.h>
#include <stddef.h>

#define IMM_JMAX 8
#define IMM_PI 3.14159265358979323846

static double np_sinc(double x) {              /* numpy.sinc: sin(pi x) / (pi x), 1 at 0 */
    double y = IMM_PI * (x == 0.0 ? 1.0e-20 : x);
    return sin(y) / y;
}

static void imm_window(int W, int J, const double *z, const double *tau, const double *rates,
                       const double *trans, double q, double r, double v0_std, double *x, double *P, double *mu) {
    double x0[IMM_JMAX][4], P0[IMM_JMAX][16], dd[IMM_JMAX][4], w[IMM_JMAX][IMM_JMAX], cbar[IMM_JMAX];
    double logmu[IMM_JMAX];
    for (int j = 0; j < J; j++) {              /* imm_init: at rest, every mode equally likely */
        x[j * 4 + 0] = z[0];
        x[j * 4 + 1] = z[1];
        x[j * 4 + 2] = x[j * 4 + 3] = 0.0;
        for (int a = 0; a < 16; a++) P[j * 16 + a] = 0.0;
        P[j * 16 + 0] = P[j * 16 + 5] = r * r;
        P[j * 16 + 10] = P[j * 16 + 15] = v0_std * v0_std;
        mu[j] = 1.0 / J;
    }
    for (int k = 1; k < W; k++) {
        double dt = tau[k] - tau[k - 1], ze = z[2 * k], zn = z[2 * k + 1];
        /* mixing */
        double xbar[4] = {0, 0, 0, 0};
        for (int j = 0; j < J; j++) {
            cbar[j] = 0.0;
            for (int i = 0; i < J; i++) cbar[j] += mu[i] * trans[i * J + j];
            for (int d = 0; d < 4; d++) xbar[d] += mu[j] * x[j * 4 + d];
        }
        for (int i = 0; i < J; i++) {
            for (int j = 0; j < J; j++) w[i][j] = trans[i * J + j] * mu[i] / cbar[j];
            for (int d = 0; d < 4; d++) dd[i][d] = x[i * 4 + d] - xbar[d];
        }
        for (int j = 0; j < J; j++) {
            double e[4];
            for (int d = 0; d < 4; d++) {
                double s = 0.0;
                for (int i = 0; i < J; i++) s += w[i][j] * dd[i][d];
                x0[j][d] = xbar[d] + s;
                e[d] = x0[j][d] - xbar[d];
            }
            for (int a = 0; a < 4; a++)
                for (int b = 0; b < 4; b++) {
                    double s = 0.0;
                    for (int i = 0; i < J; i++) s += w[i][j] * (P[i * 16 + a * 4 + b] + dd[i][a] * dd[i][b]);
                    P0[j][a * 4 + b] = s - e[a] * e[b];
                }
        }
        /* predict and update, mode by mode */
        double q3 = q * (dt * dt * dt) / 3, q2 = q * (dt * dt) / 2, q1 = q * dt;
        for (int j = 0; j < J; j++) {
            double a = rates[j] * dt, F[16] = {0};
            double s_w = dt * np_sinc(a / IMM_PI), sc = np_sinc(a / (2 * IMM_PI)), c_w = a * dt / 2 * (sc * sc);
            F[0] = F[5] = 1.0;
            F[2] = s_w, F[3] = -c_w, F[6] = c_w, F[7] = s_w;
            F[10] = cos(a), F[11] = -sin(a), F[14] = sin(a), F[15] = cos(a);
            double xp[4], FP[16], Pp[16];
            for (int u = 0; u < 4; u++) {
                double s = 0.0;
                for (int b = 0; b < 4; b++) s += F[u * 4 + b] * x0[j][b];
                xp[u] = s;
            }
            for (int u = 0; u < 4; u++)
                for (int b = 0; b < 4; b++) {
                    double s = 0.0;
                    for (int c = 0; c < 4; c++) s += F[u * 4 + c] * P0[j][c * 4 + b];
                    FP[u * 4 + b] = s;
                }
            for (int u = 0; u < 4; u++)
                for (int b = 0; b < 4; b++) {
                    double s = 0.0;
                    for (int c = 0; c < 4; c++) s += FP[u * 4 + c] * F[b * 4 + c];
                    Pp[u * 4 + b] = s;
                }
            for (int i = 0; i < 2; i++) {       /* + Q(dt), white-noise acceleration per axis */
                Pp[i * 5] += q3;
                Pp[(i + 2) * 5] += q1;
                Pp[i * 4 + i + 2] += q2;
                Pp[(i + 2) * 4 + i] += q2;
            }
            double y0 = ze - xp[0], y1 = zn - xp[1];
            double S00 = Pp[0] + r * r, S01 = Pp[1], S10 = Pp[4], S11 = Pp[5] + r * r;
            double det = S00 * S11 - S01 * S10;
            double I00 = S11 / det, I01 = -S01 / det, I10 = -S10 / det, I11 = S00 / det;
            double K[8];
            for (int u = 0; u < 4; u++) {
                K[u * 2] = Pp[u * 4] * I00 + Pp[u * 4 + 1] * I10;
                K[u * 2 + 1] = Pp[u * 4] * I01 + Pp[u * 4 + 1] * I11;
            }
            double *xj = x + j * 4, *Pj = P + j * 16;
            for (int u = 0; u < 4; u++) xj[u] = xp[u] + (K[u * 2] * y0 + K[u * 2 + 1] * y1);
            for (int u = 0; u < 4; u++)
                for (int b = 0; b < 4; b++) Pj[u * 4 + b] = Pp[u * 4 + b] - (K[u * 2] * Pp[b] + K[u * 2 + 1] * Pp[4 + b]);
            double quad = y0 * (I00 * y0 + I01 * y1) + y1 * (I10 * y0 + I11 * y1);
            double loglik = -0.5 * quad - 0.5 * log(det) - log(2 * IMM_PI);
            logmu[j] = log(cbar[j]) + loglik;
        }
        double top = logmu[0], total = 0.0;
        for (int j = 1; j < J; j++) top = logmu[j] > top ? logmu[j] : top;
        for (int j = 0; j < J; j++) total += (mu[j] = exp(logmu[j] - top));
        for (int j = 0; j < J; j++) mu[j] /= total;
    }
}

/* imm_filter over M windows: z (M, W, 2), tau (M, W) -> x (M, J, 4), P (M, J, 4, 4), mu (M, J). */
int rlstm_imm_filter(int M, int W, int J, const double *z, const double *tau, const double *rates,
                     const double *trans, double q, double r, double v0_std, double *x, double *P, double *mu,
                     int n_threads) {
    if (J < 1 || J > IMM_JMAX) return 1;
#pragma omp parallel for schedule(static) num_threads(n_threads)
    for (int m = 0; m < M; m++)
        imm_window(W, J, z + (size_t)m * W * 2, tau + (size_t)m * W, rates, trans, q, r, v0_std,
                   x + (size_t)m * J * 4, P + (size_t)m * J * 16, mu + (size_t)m * J);
    return 0;
}
