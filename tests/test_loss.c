/* The losses on ray weights (render/loss.c) against brute force and finite differences. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/rng.h"
#include "render/loss.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

enum { N = 24, NP = 17 };

static void weights_of(int n, const double *sigma, const float *delta, double *w) {
    double T = 1;
    for (int i = 0; i < n; i++) {
        double a = 1 - exp(-sigma[i] * delta[i]);
        w[i] = T * a;
        T *= 1 - a;
    }
}

static void sorted_edges(nrf_rng *r, int n, float *s) {
    s[0] = 0.05f * nrf_rng_f32(r);
    for (int i = 1; i <= n; i++) s[i] = s[i - 1] + 0.01f + 0.08f * nrf_rng_f32(r);
    for (int i = 0; i <= n; i++) s[i] /= s[n] * 1.01f;
}

/* dL/dsigma from nrf_weights_backward against central differences of L = sum_i c_i w_i. */
static void test_weights_backward_fd(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 5, 1);
    float sigma[N], delta[N], c[N], ds[N];
    double sd[N], w[N];
    for (int i = 0; i < N; i++) {
        sigma[i] = 3.0f * nrf_rng_f32(&r);
        delta[i] = 0.02f + 0.2f * nrf_rng_f32(&r);
        c[i] = nrf_rng_f32(&r) - 0.5f;
        ds[i] = 0.25f; /* accumulates: starts from a known value */
    }
    nrf_weights_backward(N, sigma, delta, c, ds);
    for (int k = 0; k < N; k++) {
        double h = 1e-5, lp = 0, lm = 0;
        for (int i = 0; i < N; i++) sd[i] = sigma[i];
        sd[k] += h;
        weights_of(N, sd, delta, w);
        for (int i = 0; i < N; i++) lp += c[i] * w[i];
        sd[k] -= 2 * h;
        weights_of(N, sd, delta, w);
        for (int i = 0; i < N; i++) lm += c[i] * w[i];
        double fd = (lp - lm) / (2 * h);
        assert_float_equal(ds[k] - 0.25f, fd, 1e-5 + 1e-4 * fabs(fd));
    }
}

static double distortion_brute(int n, const float *s, const double *w) {
    double L = 0;
    for (int i = 0; i < n; i++) {
        double mi = 0.5 * (s[i] + s[i + 1]);
        for (int j = 0; j < n; j++) L += w[i] * w[j] * fabs(mi - 0.5 * (s[j] + s[j + 1]));
        L += w[i] * w[i] * (s[i + 1] - s[i]) / 3.0;
    }
    return L;
}

static void test_distortion(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 6, 1);
    float s[N + 1], w[N], g[N];
    double wd[N];
    for (int trial = 0; trial < 8; trial++) {
        sorted_edges(&r, N, s);
        for (int i = 0; i < N; i++) w[i] = nrf_rng_f32(&r) / N, wd[i] = w[i];
        double L = nrf_distortion_loss(N, s, w, g);
        assert_float_equal(L, distortion_brute(N, s, wd), 1e-6);
        assert_float_equal(nrf_distortion_loss(N, s, w, NULL), L, 1e-12);
        for (int k = 0; k < N; k++) {
            double h = 1e-4;
            wd[k] = w[k] + h;
            double lp = distortion_brute(N, s, wd);
            wd[k] = w[k] - h;
            double lm = distortion_brute(N, s, wd);
            wd[k] = w[k];
            assert_float_equal(g[k], (lp - lm) / (2 * h), 1e-5);
        }
    }
    /* the interval form (midpoints and widths) agrees with the edge form on touching intervals,
     * and with brute force on intervals with gaps */
    float mid[N], wid[N], g2[N];
    for (int i = 0; i < N; i++) mid[i] = 0.5f * (s[i] + s[i + 1]), wid[i] = s[i + 1] - s[i];
    assert_float_equal(nrf_distortion_loss_iv(N, mid, wid, w, g2), nrf_distortion_loss(N, s, w, g),
                       1e-9);
    for (int i = 0; i < N; i++) assert_float_equal(g2[i], g[i], 1e-6);
    for (int i = 0; i < N; i++) wid[i] *= 0.5f; /* gaps between the intervals */
    double brute = 0;
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) brute += (double)w[i] * w[j] * fabs((double)mid[i] - mid[j]);
        brute += (double)w[i] * w[i] * wid[i] / 3.0;
    }
    assert_float_equal(nrf_distortion_loss_iv(N, mid, wid, w, NULL), brute, 1e-6);
    /* all weight in one interval: only the interval term, w^2 ds / 3 */
    memset(w, 0, sizeof w);
    w[3] = 1.0f;
    assert_float_equal(nrf_distortion_loss(N, s, w, NULL), (s[4] - s[3]) / 3.0, 1e-7);
}

/* nerfstudio's outer(): searchsorted(side=right) on the proposal edges, clamped. */
static double interlevel_brute(int n, const float *s, const double *w, int np, const float *sp,
                               const double *wp) {
    double L = 0;
    for (int j = 0; j < n; j++) {
        int lo = 0, hi = 0;
        for (int m = 0; m <= np; m++) lo += sp[m] <= s[j], hi += sp[m] <= s[j + 1];
        lo -= 1;
        lo = lo < 0 ? 0 : lo > np - 1 ? np - 1 : lo;
        hi = hi < 0 ? 0 : hi > np - 1 ? np - 1 : hi;
        double outer = 0;
        for (int m = lo; m <= hi; m++) outer += wp[m];
        double e = w[j] - outer;
        if (e > 0) L += e * e / (w[j] + 1e-7);
    }
    return L;
}

static void test_interlevel(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 7, 1);
    float s[N + 1], sp[NP + 1], w[N], wp[NP], gp[NP];
    double wd[N], wpd[NP];
    int checked = 0;
    for (int trial = 0; trial < 20; trial++) {
        sorted_edges(&r, N, s);
        sorted_edges(&r, NP, sp);
        for (int i = 0; i < N; i++) w[i] = 0.2f * nrf_rng_f32(&r), wd[i] = w[i];
        for (int i = 0; i < NP; i++) wp[i] = 0.1f * nrf_rng_f32(&r), wpd[i] = wp[i];
        double L = nrf_interlevel_loss(N, s, w, NP, sp, wp, gp);
        double Lb = interlevel_brute(N, s, wd, NP, sp, wpd);
        assert_float_equal(L, Lb, 1e-6 + 1e-6 * Lb);
        if (L > 0) checked++;
        for (int k = 0; k < NP; k++) {
            double h = 1e-5;
            wpd[k] = wp[k] + h;
            double lp = interlevel_brute(N, s, wd, NP, sp, wpd);
            wpd[k] = wp[k] - h;
            double lm = interlevel_brute(N, s, wd, NP, sp, wpd);
            wpd[k] = wp[k];
            assert_float_equal(gp[k], (lp - lm) / (2 * h), 1e-3 + 1e-3 * fabs(gp[k]));
        }
    }
    assert_true(checked > 10); /* the bound was violated, so the gradient was not all zero */
    /* a proposal that puts weight 1 everywhere bounds any weights: no loss */
    for (int i = 0; i < NP; i++) wp[i] = 1.0f;
    assert_float_equal(nrf_interlevel_loss(N, s, w, NP, sp, wp, NULL), 0.0, 0.0);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_weights_backward_fd),
        cmocka_unit_test(test_distortion),
        cmocka_unit_test(test_interlevel),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
