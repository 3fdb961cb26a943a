/* Gradient checks: each hand-written backward against central finite differences of a
 * double-precision reference forward (written here, independently of the library). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/rng.h"
#include "field/field.h"
#include "field/mlp.h"
#include "render/volume.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static double urand(nrf_rng *r, double lo, double hi) {
    return lo + (hi - lo) * nrf_rng_f32(r);
}

/* ---- frequency encoding: closed form ---- */
static void test_freq_encoding(void **state) {
    (void)state;
    float x[6] = {0.3f, -1.2f, 0.7f, 1.5f, 0.0f, -0.01f};
    float out[2 * 63];
    nrf_freq_encode(out, 63, x, 2, 10);
    for (int s = 0; s < 2; s++)
        for (int c = 0; c < 3; c++) {
            assert_float_equal(out[s * 63 + c], x[s * 3 + c], 0);
            for (int l = 0; l < 10; l++) {
                double v = ldexp((double)x[s * 3 + c], l);
                assert_float_equal(out[s * 63 + 3 + 6 * l + c], sin(v), 2e-5);
                assert_float_equal(out[s * 63 + 6 + 6 * l + c], cos(v), 2e-5);
            }
        }
    assert_int_equal(nrf_freq_encode_dim(10), 63);
    assert_int_equal(nrf_freq_encode_dim(4), 27);
}

/* ---- dense layer ---- */
static double act_d(double v, nrf_act a) {
    if (a == NRF_ACT_RELU) return v > 0 ? v : 0;
    if (a == NRF_ACT_SIGMOID) return 1.0 / (1.0 + exp(-v));
    return v;
}

/* L = sum_ij R[i][j] * act(X W + b)[i][j] in double */
static double dense_loss(const double *X, const double *W, const double *b, const double *R, int n,
                         int k, int m, nrf_act a) {
    double L = 0;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < m; j++) {
            double v = b[j];
            for (int q = 0; q < k; q++) v += X[i * k + q] * W[q * m + j];
            L += R[i * m + j] * act_d(v, a);
        }
    return L;
}

static void check_dense(nrf_act a) {
    enum { N = 7, K = 5, M = 6 };
    nrf_rng rng;
    nrf_rng_init(&rng, 42, 7);
    double X[N * K], W[K * M], b[M], R[N * M];
    float Xf[N * K], Wf[K * M], bf[M], Y[N * M], dY[N * M], dW[K * M] = {0}, db[M] = {0}, dX[N * K];
    for (int i = 0; i < N * K; i++) X[i] = Xf[i] = (float)urand(&rng, -1, 1), X[i] = Xf[i];
    for (int i = 0; i < K * M; i++) Wf[i] = (float)urand(&rng, -1, 1), W[i] = Wf[i];
    for (int i = 0; i < M; i++) bf[i] = (float)urand(&rng, -0.5, 0.5), b[i] = bf[i];
    for (int i = 0; i < N * M; i++) R[i] = urand(&rng, -1, 1);
    nrf_dense_forward(Y, M, Xf, K, Wf, bf, N, K, M, a);
    /* forward agrees with the double reference */
    for (int i = 0; i < N; i++)
        for (int j = 0; j < M; j++) {
            double v = b[j];
            for (int q = 0; q < K; q++) v += X[i * K + q] * W[q * M + j];
            assert_float_equal(Y[i * M + j], act_d(v, a), 1e-5);
        }
    for (int i = 0; i < N * M; i++) dY[i] = (float)R[i];
    nrf_dense_backward(dX, K, K, dW, db, dY, M, Y, M, Xf, K, Wf, N, K, M, a);
    const double h = 1e-6;
    for (int i = 0; i < K * M; i++) {
        double s = W[i];
        W[i] = s + h;
        double lp = dense_loss(X, W, b, R, N, K, M, a);
        W[i] = s - h;
        double lm = dense_loss(X, W, b, R, N, K, M, a);
        W[i] = s;
        assert_float_equal(dW[i], (lp - lm) / (2 * h), 1e-4);
    }
    for (int i = 0; i < M; i++) {
        double s = b[i];
        b[i] = s + h;
        double lp = dense_loss(X, W, b, R, N, K, M, a);
        b[i] = s - h;
        double lm = dense_loss(X, W, b, R, N, K, M, a);
        b[i] = s;
        assert_float_equal(db[i], (lp - lm) / (2 * h), 1e-4);
    }
    for (int i = 0; i < N * K; i++) {
        double s = X[i];
        X[i] = s + h;
        double lp = dense_loss(X, W, b, R, N, K, M, a);
        X[i] = s - h;
        double lm = dense_loss(X, W, b, R, N, K, M, a);
        X[i] = s;
        assert_float_equal(dX[i], (lp - lm) / (2 * h), 1e-4);
    }
}

static void test_dense_none(void **s) {
    (void)s, check_dense(NRF_ACT_NONE);
}
static void test_dense_relu(void **s) {
    (void)s, check_dense(NRF_ACT_RELU);
}
static void test_dense_sigmoid(void **s) {
    (void)s, check_dense(NRF_ACT_SIGMOID);
}

/* ---- compositing ---- */
static void composite_d(int n, const double *sigma, const double *rgb, const double *delta,
                        const double *bg, double out[3]) {
    double T = 1;
    out[0] = out[1] = out[2] = 0;
    for (int i = 0; i < n; i++) {
        double a = 1 - exp(-sigma[i] * delta[i]);
        for (int c = 0; c < 3; c++) out[c] += T * a * rgb[3 * i + c];
        T *= 1 - a;
    }
    for (int c = 0; c < 3; c++) out[c] += T * bg[c];
}

static void test_composite_grad(void **state) {
    (void)state;
    enum { N = 24 };
    nrf_rng rng;
    nrf_rng_init(&rng, 3, 3);
    double sigma[N], rgb[3 * N], delta[N], t[N], bg[3] = {0.2, 0.9, 0.5}, g[3] = {0.7, -1.1, 0.4};
    float sf[N], cf[3 * N], df[N], tf[N], bgf[3], gf[3], out[3], dep, acc, w[N];
    double tt = 2.0;
    for (int i = 0; i < N; i++) {
        sigma[i] = urand(&rng, 0, 3);
        delta[i] = urand(&rng, 0.02, 0.2);
        t[i] = tt;
        tt += delta[i];
        sf[i] = (float)sigma[i], sigma[i] = sf[i];
        df[i] = (float)delta[i], delta[i] = df[i];
        tf[i] = (float)t[i];
    }
    for (int i = 0; i < 3 * N; i++) cf[i] = (float)urand(&rng, 0, 1), rgb[i] = cf[i];
    for (int c = 0; c < 3; c++) bgf[c] = (float)bg[c], gf[c] = (float)g[c];
    nrf_composite_forward(N, sf, cf, tf, df, bgf, out, &dep, &acc, w);
    double ref[3];
    composite_d(N, sigma, rgb, delta, bg, ref);
    double wsum = 0;
    for (int i = 0; i < N; i++) wsum += w[i];
    for (int c = 0; c < 3; c++) assert_float_equal(out[c], ref[c], 1e-5);
    assert_float_equal(acc, wsum, 1e-5);
    float d_sigma[N], d_rgb[3 * N];
    nrf_composite_backward(N, sf, cf, df, bgf, gf, d_sigma, d_rgb);
    const double h = 1e-6;
    for (int i = 0; i < N; i++) {
        double s = sigma[i], p[3], m[3];
        sigma[i] = s + h;
        composite_d(N, sigma, rgb, delta, bg, p);
        sigma[i] = s - h;
        composite_d(N, sigma, rgb, delta, bg, m);
        sigma[i] = s;
        double fd = 0;
        for (int c = 0; c < 3; c++) fd += g[c] * (p[c] - m[c]) / (2 * h);
        assert_float_equal(d_sigma[i], fd, 1e-5);
        for (int c = 0; c < 3; c++) {
            double sc = rgb[3 * i + c];
            rgb[3 * i + c] = sc + h;
            composite_d(N, sigma, rgb, delta, bg, p);
            rgb[3 * i + c] = sc - h;
            composite_d(N, sigma, rgb, delta, bg, m);
            rgb[3 * i + c] = sc;
            double fdc = 0;
            for (int q = 0; q < 3; q++) fdc += g[q] * (p[q] - m[q]) / (2 * h);
            assert_float_equal(d_rgb[3 * i + c], fdc, 1e-5);
        }
    }
}

/* ---- the whole vanilla field, against an independent double implementation ---- */
typedef struct {
    int W, D, fx, fd, ex, ed;
} van_shape;

static void pe_d(double *out, const double *x, int L) {
    for (int c = 0; c < 3; c++) out[c] = x[c];
    for (int l = 0; l < L; l++)
        for (int c = 0; c < 3; c++) {
            out[3 + 6 * l + c] = sin(ldexp(x[c], l));
            out[6 + 6 * l + c] = cos(ldexp(x[c], l));
        }
}

/* dense on one row: out[m] = act(in[k] . W[k][m] + b), params consumed from *p */
static void row_dense(double *out, const double *in, int k, int m, const double **p, nrf_act a) {
    const double *Wp = *p, *b = *p + (size_t)k * m;
    for (int j = 0; j < m; j++) {
        double v = b[j];
        for (int q = 0; q < k; q++) v += in[q] * Wp[q * m + j];
        out[j] = act_d(v, a);
    }
    *p += (size_t)k * m + m;
}

/* sigma and rgb of one sample; the layout follows the documented parameter order. */
static void vanilla_d(const van_shape *s, const double *P, const double *x, const double *d,
                      double *sigma, double rgb[3]) {
    double enc[63], encd[27], h[512], h2[512], viewin[512], hv[256];
    pe_d(enc, x, s->fx);
    pe_d(encd, d, s->fd);
    const double *p = P;
    memcpy(h, enc, sizeof(double) * s->ex);
    int k = s->ex;
    for (int i = 0; i < s->D; i++) {
        row_dense(h2, h, k, s->W, &p, NRF_ACT_RELU);
        k = s->W;
        memcpy(h, h2, sizeof(double) * s->W);
        if (i == 4 && s->D > 5) {
            memcpy(h + s->W, enc, sizeof(double) * s->ex); /* skip: [h, PE(x)] */
            k = s->W + s->ex;
        }
    }
    double sr;
    row_dense(&sr, h, s->W, 1, &p, NRF_ACT_RELU);
    *sigma = sr;
    row_dense(viewin, h, s->W, s->W, &p, NRF_ACT_NONE);
    memcpy(viewin + s->W, encd, sizeof(double) * s->ed);
    row_dense(hv, viewin, s->W + s->ed, s->W / 2, &p, NRF_ACT_RELU);
    row_dense(rgb, hv, s->W / 2, 3, &p, NRF_ACT_SIGMOID);
}

static double vanilla_loss(const van_shape *s, const double *P, int n, const double *x,
                           const double *d, const double *rs, const double *rc) {
    double L = 0;
    for (int i = 0; i < n; i++) {
        double sg, c[3];
        vanilla_d(s, P, x + 3 * i, d + 3 * i, &sg, c);
        L += rs[i] * sg + rc[3 * i] * c[0] + rc[3 * i + 1] * c[1] + rc[3 * i + 2] * c[2];
    }
    return L;
}

static void test_vanilla_field_grad(void **state) {
    (void)state;
    van_shape s = {16, 8, 10, 4, 63, 27};
    nrf_field *f = nrf_vanilla_create(s.W, s.D, s.fx, s.fd);
    assert_non_null(f);
    enum { N = 5 };
    assert_int_equal(f->ops->reserve(f, N), NRF_OK);
    size_t np = f->n_params;
    float *P = calloc(np, sizeof(float)), *dP = calloc(np, sizeof(float));
    double *Pd = calloc(np, sizeof(double));
    nrf_rng rng;
    nrf_rng_init(&rng, 11, 0);
    f->ops->init_params(f, P, &rng);
    /* positive biases keep most ReLUs active, so the check exercises every layer */
    for (size_t i = 0; i < np; i++) Pd[i] = P[i];
    float x[3 * N], d[3 * N], sigma[N], rgb[3 * N], ds[N], dc[3 * N];
    double xd[3 * N], dd[3 * N], rs[N], rc[3 * N];
    for (int i = 0; i < N; i++) {
        double v[3] = {urand(&rng, -1, 1), urand(&rng, -1, 1), urand(&rng, -1, 1)};
        double nv = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        for (int c = 0; c < 3; c++) {
            x[3 * i + c] = (float)urand(&rng, -1.2, 1.2), xd[3 * i + c] = x[3 * i + c];
            d[3 * i + c] = (float)(v[c] / nv), dd[3 * i + c] = d[3 * i + c];
        }
        rs[i] = urand(&rng, -1, 1);
        ds[i] = (float)rs[i];
        for (int c = 0; c < 3; c++)
            rc[3 * i + c] = urand(&rng, -1, 1), dc[3 * i + c] = (float)rc[3 * i + c];
    }
    f->ops->forward(f, P, N, x, d, sigma, rgb);
    for (int i = 0; i < N; i++) {
        double sg, c[3];
        vanilla_d(&s, Pd, xd + 3 * i, dd + 3 * i, &sg, c);
        assert_float_equal(sigma[i], sg, 1e-4);
        for (int q = 0; q < 3; q++) assert_float_equal(rgb[3 * i + q], c[q], 1e-5);
    }
    f->ops->backward(f, P, dP, N, ds, dc);
    /* check a spread of parameters covering every layer */
    const double h = 1e-6;
    int checked = 0;
    double max_err = 0;
    for (size_t i = 0; i < np; i += 1 + np / 600) {
        double sv = Pd[i];
        Pd[i] = sv + h;
        double lp = vanilla_loss(&s, Pd, N, xd, dd, rs, rc);
        Pd[i] = sv - h;
        double lm = vanilla_loss(&s, Pd, N, xd, dd, rs, rc);
        Pd[i] = sv;
        double fd = (lp - lm) / (2 * h);
        double err = fabs(dP[i] - fd) / (1e-3 + fabs(fd));
        if (err > max_err) max_err = err;
        checked++;
    }
    assert_true(checked > 300);
    assert_true(max_err < 2e-3);
    /* the last parameters (rgb bias) must be exact too */
    for (size_t i = np - 3; i < np; i++) {
        double sv = Pd[i];
        Pd[i] = sv + h;
        double lp = vanilla_loss(&s, Pd, N, xd, dd, rs, rc);
        Pd[i] = sv - h;
        double lm = vanilla_loss(&s, Pd, N, xd, dd, rs, rc);
        Pd[i] = sv;
        assert_float_equal(dP[i], (lp - lm) / (2 * h), 1e-4);
    }
    free(P);
    free(dP);
    free(Pd);
    nrf_field_destroy(f);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_freq_encoding),  cmocka_unit_test(test_dense_none),
        cmocka_unit_test(test_dense_relu),     cmocka_unit_test(test_dense_sigmoid),
        cmocka_unit_test(test_composite_grad), cmocka_unit_test(test_vanilla_field_grad),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
