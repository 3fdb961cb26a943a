#include "render/loss.h"

#include <math.h>
#include <stddef.h>

void nrf_weights_backward(int n, const float *sigma, const float *delta, const float *g,
                          float *d_sigma) {
    /* dL/dsigma_k = delta_k (T_{k+1} g_k - sum_{i>k} g_i w_i); T and w from a forward pass,
     * the suffix sum from the back */
    double T = 1.0;
    double tail = 0.0; /* sum_i g_i w_i over all i */
    for (int i = 0; i < n; i++) {
        double e = exp(-(double)sigma[i] * delta[i]);
        tail += (double)g[i] * T * (1.0 - e);
        T *= e;
    }
    T = 1.0;
    for (int k = 0; k < n; k++) {
        double e = exp(-(double)sigma[k] * delta[k]);
        double w = T * (1.0 - e), Tn = T * e;
        tail -= (double)g[k] * w; /* now sum over i > k */
        d_sigma[k] += (float)(delta[k] * (Tn * g[k] - tail));
        T = Tn;
    }
}

/* Interval i of a ray: from the edges s when given, else from midpoints and widths. */
static inline void interval_at(const float *s, const float *mid, const float *width, int i,
                               double *m, double *ds) {
    if (s) {
        *m = 0.5 * ((double)s[i] + s[i + 1]);
        *ds = (double)s[i + 1] - s[i];
    } else {
        *m = mid[i];
        *ds = width[i];
    }
}

/* The distortion loss on either form of intervals: the pairwise term
 * 2 sum_i w_i (m_i W_<i - S_<i) with prefix sums W, S; gradient
 * dL/dw_k = 2 sum_j w_j |m_k - m_j| + 2/3 w_k ds_k. */
static double distortion(int n, const float *s, const float *mid, const float *width,
                         const float *w, float *g) {
    double W = 0, S = 0, pair = 0, uni = 0;
    for (int i = 0; i < n; i++) {
        double m, ds;
        interval_at(s, mid, width, i, &m, &ds);
        pair += 2.0 * w[i] * (m * W - S);
        W += w[i];
        S += (double)w[i] * m;
        uni += (double)w[i] * w[i] * ds / 3.0;
    }
    if (g) {
        double Wall = W, Sall = S;
        W = 0, S = 0;
        for (int k = 0; k < n; k++) {
            double m, ds;
            interval_at(s, mid, width, k, &m, &ds);
            double Wa = Wall - W - w[k], Sa = Sall - S - (double)w[k] * m; /* j > k */
            g[k] = (float)(2.0 * ((m * W - S) + (Sa - m * Wa)) + 2.0 / 3.0 * w[k] * ds);
            W += w[k];
            S += (double)w[k] * m;
        }
    }
    return pair + uni;
}

double nrf_distortion_loss(int n, const float *s, const float *w, float *g) {
    return distortion(n, s, NULL, NULL, w, g);
}

double nrf_interlevel_loss(int n, const float *s, const float *w, int np, const float *sp,
                           const float *wp, float *gp) {
    double loss = 0;
    if (gp)
        for (int m = 0; m < np; m++) gp[m] = 0.0f;
    nrf_outer_walk it;
    nrf_outer_begin(&it);
    /* gp accumulates the gradient of outer_j over m in [lo_j, hi_j] as a difference array,
     * prefix-summed at the end */
    for (int j = 0; j < n; j++) {
        int lo, hi;
        double outer = nrf_outer_next(&it, s[j], s[j + 1], np, sp, wp, &lo, &hi);
        double r = (double)w[j] - outer;
        if (r > 0) {
            loss += r * r / ((double)w[j] + 1e-7);
            if (gp) {
                float gj = (float)(-2.0 * r / ((double)w[j] + 1e-7));
                gp[lo] += gj;
                if (hi + 1 < np) gp[hi + 1] -= gj;
            }
        }
    }
    if (gp)
        for (int m = 1; m < np; m++) gp[m] += gp[m - 1];
    return loss;
}

double nrf_distortion_loss_iv(int n, const float *mid, const float *width, const float *w,
                              float *g) {
    return distortion(n, NULL, mid, width, w, g);
}
