/* Hash-grid encoding: layout, exactness at grid vertices, trilinear interpolation against a
 * naive double implementation (clamping, points at 0 and 1), gradient check against finite
 * differences, SIMD vs scalar agreement, thread-count and chunking invariance. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/cpu.h"
#include "core/rng.h"
#include "field/hashgrid.h"

#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

static float *fvec(size_t n) {
    float *p = calloc(n ? n : 1, sizeof(float));
    assert_non_null(p);
    return p;
}

static void fill(float *p, size_t n, nrf_rng *r) {
    for (size_t i = 0; i < n; i++) p[i] = 2.0f * nrf_rng_f32(r) - 1.0f;
}

/* Forces SIMD level s if the CPU (and NRF_SIMD) has it; 0 if not. */
static int use_simd(int s) {
    nrf_cpu_force_simd(-1);
    if (s > (int)nrf_cpu_simd()) return 0;
    nrf_cpu_force_simd(s);
    return 1;
}

/* ---------------------------------------------------------------- naive double model ---- */

/* Entry index of vertex (i, j, k) of level l, straight from the spec. */
static uint32_t vertex_entry(const nrf_hashgrid *g, int l, uint32_t i, uint32_t j, uint32_t k) {
    uint32_t r1 = (uint32_t)g->res[l] + 1;
    if (g->dense[l]) return i + j * r1 + k * r1 * r1;
    return ((i * 1u) ^ (j * 2654435761u) ^ (k * 805459861u)) & ((1u << g->log2_table) - 1);
}

/* Feature f of level l at x; the position x * res is rounded to float as the library
 * specifies, everything after it is double. */
static double naive(const nrf_hashgrid *g, const double *params, int l, int f, const float *x) {
    int c[3];
    double w[3];
    for (int a = 0; a < 3; a++) {
        float v = x[a];
        v = v > 0.0f ? v : 0.0f; /* NaN -> 0 */
        v = v < 1.0f ? v : 1.0f;
        float p = v * (float)g->res[l];
        int ci = (int)floor(p);
        if (ci > g->res[l] - 1) ci = g->res[l] - 1;
        c[a] = ci;
        w[a] = (double)p - ci;
    }
    double s = 0;
    for (int k = 0; k < 8; k++) {
        int di = k & 1, dj = (k >> 1) & 1, dk = k >> 2;
        double wt = (di ? w[0] : 1 - w[0]) * (dj ? w[1] : 1 - w[1]) * (dk ? w[2] : 1 - w[2]);
        uint32_t e =
            vertex_entry(g, l, (uint32_t)(c[0] + di), (uint32_t)(c[1] + dj), (uint32_t)(c[2] + dk));
        s += wt * params[g->offset[l] + (size_t)e * g->n_feat + f];
    }
    return s;
}

/* ---------------------------------------------------------------- (1) layout ---------- */

static void test_layout(void **state) {
    (void)state;
    nrf_hashgrid g;
    assert_int_equal(nrf_hashgrid_init(&g, 2, 2, 10, 4, 16), NRF_OK);
    assert_int_equal(g.res[0], 4);
    assert_int_equal(g.res[1], 16);
    assert_int_equal(g.dense[0], 1); /* 5^3 = 125 <= 1024 */
    assert_int_equal(g.dense[1], 0); /* 17^3 > 1024 */
    assert_int_equal(g.size[0], 128);
    assert_int_equal(g.size[1], 1024);
    assert_int_equal(g.offset[0], 0);
    assert_int_equal(g.offset[1], 256);
    assert_int_equal(g.n_params, 256 + 2048);
    assert_int_equal(nrf_hashgrid_dim(&g), 4);

    int cfg[][5] = {{16, 2, 19, 16, 2048}, {8, 4, 17, 16, 1024},  {12, 1, 14, 2, 300},
                    {1, 8, 12, 10, 10},    {32, 2, 22, 16, 8192}, {3, 4, 8, 1, 3}};
    for (size_t t = 0; t < sizeof cfg / sizeof cfg[0]; t++) {
        int L = cfg[t][0], F = cfg[t][1], T = cfg[t][2], nmin = cfg[t][3], nmax = cfg[t][4];
        assert_int_equal(nrf_hashgrid_init(&g, L, F, T, nmin, nmax), NRF_OK);
        double b = L > 1 ? exp(log((double)nmax / nmin) / (L - 1)) : 1.0;
        assert_true(fabs(g.per_level_scale - b) < 1e-12);
        size_t off = 0;
        for (int l = 0; l < L; l++) {
            double r = nmin * pow(b, l);
            /* floor, but exact integers (N_min, N_max) must not drop by one */
            int want = (int)floor(r + 1e-9);
            assert_int_equal(g.res[l], want);
            uint64_t v = (uint64_t)(want + 1) * (want + 1) * (want + 1);
            assert_int_equal(g.dense[l], v <= (1ull << T));
            uint64_t sz = (v + 7) / 8 * 8;
            if (sz > (1ull << T)) sz = 1ull << T;
            assert_int_equal(g.size[l], sz);
            assert_int_equal(g.size[l] % 8, 0);
            assert_int_equal(g.offset[l], off);
            off += (size_t)sz * F;
        }
        assert_int_equal(g.res[0], nmin);
        assert_int_equal(g.res[L - 1], nmax);
        assert_int_equal(g.n_params, off);
    }

    /* argument validation */
    assert_int_equal(nrf_hashgrid_init(&g, 0, 2, 19, 16, 2048), NRF_ERR_ARG);
    assert_non_null(strstr(nrf_last_error(), "n_levels"));
    assert_int_equal(nrf_hashgrid_init(&g, 33, 2, 19, 16, 2048), NRF_ERR_ARG);
    assert_int_equal(nrf_hashgrid_init(&g, 16, 3, 19, 16, 2048), NRF_ERR_ARG);
    assert_non_null(strstr(nrf_last_error(), "n_feat"));
    assert_int_equal(nrf_hashgrid_init(&g, 16, 2, 3, 16, 2048), NRF_ERR_ARG);
    assert_int_equal(nrf_hashgrid_init(&g, 16, 2, 27, 16, 2048), NRF_ERR_ARG);
    assert_non_null(strstr(nrf_last_error(), "log2_table"));
    assert_int_equal(nrf_hashgrid_init(&g, 16, 2, 19, 0, 2048), NRF_ERR_ARG);
    assert_int_equal(nrf_hashgrid_init(&g, 16, 2, 19, 64, 32), NRF_ERR_ARG);
    assert_non_null(strstr(nrf_last_error(), "finest_res"));

    /* init_params: U(-1e-4, 1e-4), not all equal */
    assert_int_equal(nrf_hashgrid_init(&g, 4, 2, 10, 4, 32), NRF_OK);
    float *p = fvec(g.n_params);
    nrf_rng r;
    nrf_rng_init(&r, 7, 1);
    nrf_hashgrid_init_params(&g, p, &r);
    float mn = 1, mx = -1;
    for (size_t i = 0; i < g.n_params; i++) mn = fminf(mn, p[i]), mx = fmaxf(mx, p[i]);
    assert_true(mn >= -1e-4f && mx <= 1e-4f && mx - mn > 1e-4f);
    free(p);
}

/* ---------------------------------------------------------------- (2) forward ---------- */

static void check_vertices(const nrf_hashgrid *g, nrf_rng *r) {
    int L = g->n_levels, F = g->n_feat, D = L * F;
    float *p = fvec(g->n_params);
    fill(p, g->n_params, r);
    enum { NV = 200 };
    float x[NV * 3], out[NV * 64], ref[NV * 64];
    int lev[NV];
    uint32_t vid[NV][3];
    for (int i = 0; i < NV; i++) {
        int l = (int)nrf_rng_below(r, (uint32_t)L);
        lev[i] = l;
        for (int a = 0; a < 3; a++) {
            /* include the faces 0 and res */
            uint32_t v = i < 8 ? ((i >> a) & 1) * (uint32_t)g->res[l]
                               : nrf_rng_below(r, (uint32_t)g->res[l] + 1);
            float xv = (float)v / (float)g->res[l];
            while ((float)(xv * (float)g->res[l]) != (float)v) { /* not exact: pick another */
                v = nrf_rng_below(r, (uint32_t)g->res[l] + 1);
                xv = (float)v / (float)g->res[l];
            }
            vid[i][a] = v;
            x[3 * i + a] = xv;
        }
    }
    for (int simd = 0; simd < 3; simd++) {
        if (!use_simd(simd)) continue;
        nrf_hashgrid_forward(g, p, NV, x, out, D);
        nrf_hashgrid_forward_ref(g, p, NV, x, ref, D);
        for (int i = 0; i < NV; i++) {
            int l = lev[i];
            uint32_t e = vertex_entry(g, l, vid[i][0], vid[i][1], vid[i][2]);
            for (int f = 0; f < F; f++) {
                float want = p[g->offset[l] + (size_t)e * F + f];
                if (out[i * D + l * F + f] != want)
                    print_error("simd %d i %d l %d f %d v %u %u %u x %g %g %g: %g vs %g ref %g\n",
                                simd, i, l, f, vid[i][0], vid[i][1], vid[i][2], x[3 * i],
                                x[3 * i + 1], x[3 * i + 2], out[i * D + l * F + f], want,
                                ref[i * D + l * F + f]);
                assert_true(out[i * D + l * F + f] == want);
                assert_true(ref[i * D + l * F + f] == want);
            }
        }
    }
    nrf_cpu_force_simd(-1);
    free(p);
}

static void test_vertices(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 11, 2);
    nrf_hashgrid g;
    /* powers of two: every level at once, plus odd resolutions, dense and hashed */
    assert_int_equal(nrf_hashgrid_init(&g, 6, 2, 12, 4, 128), NRF_OK);
    check_vertices(&g, &r);
    assert_int_equal(nrf_hashgrid_init(&g, 7, 4, 11, 3, 97), NRF_OK);
    check_vertices(&g, &r);
    assert_int_equal(nrf_hashgrid_init(&g, 5, 1, 10, 5, 61), NRF_OK);
    check_vertices(&g, &r);
    assert_int_equal(nrf_hashgrid_init(&g, 4, 8, 9, 2, 40), NRF_OK);
    check_vertices(&g, &r);
}

static void check_trilinear(const nrf_hashgrid *g, nrf_rng *r) {
    int L = g->n_levels, F = g->n_feat, D = L * F, ld = D + 3;
    float *p = fvec(g->n_params);
    double *pd = malloc(g->n_params * sizeof(double));
    assert_non_null(pd);
    fill(p, g->n_params, r);
    for (size_t i = 0; i < g->n_params; i++) pd[i] = p[i];
    const float special[] = {0.0f,   1e-7f, 1e-30f, 0.5f, 0.99999994f, 1.0f,     1.0000001f, -0.0f,
                             -1e-3f, -0.5f, 1.5f,   1e3f, -INFINITY,   INFINITY, NAN};
    const int ns = sizeof special / sizeof special[0];
    int n = 300 + ns * 3;
    float *x = fvec((size_t)n * 3), *out = fvec((size_t)n * ld);
    for (int i = 0; i < n * 3; i++) x[i] = 1.4f * nrf_rng_f32(r) - 0.2f;
    for (int i = 0; i < ns * 3; i++) x[300 * 3 + i * 3 + i % 3] = special[i / 3];
    for (int i = 0; i < ns; i++) /* all three coordinates special together */
        for (int a = 0; a < 3; a++) x[(300 + i) * 3 + a] = special[(i + a) % ns];
    for (int simd = 0; simd < 3; simd++) {
        if (!use_simd(simd)) continue;
        for (size_t i = 0; i < (size_t)n * ld; i++) out[i] = -7.0f;
        nrf_hashgrid_forward(g, p, n, x, out, ld);
        for (int i = 0; i < n; i++) {
            for (int l = 0; l < L; l++)
                for (int f = 0; f < F; f++) {
                    double want = naive(g, pd, l, f, x + 3 * i);
                    float got = out[(size_t)i * ld + l * F + f];
                    if (!(fabs(got - want) <= 2e-6)) {
                        print_error("i %d (%g %g %g) level %d feat %d: got %.9g want %.9g\n", i,
                                    x[3 * i], x[3 * i + 1], x[3 * i + 2], l, f, got, want);
                        fail();
                    }
                }
            for (int c = D; c < ld; c++) assert_true(out[(size_t)i * ld + c] == -7.0f);
        }
    }
    nrf_cpu_force_simd(-1);
    /* linearity in the params: forward(a p + q) = a forward(p) + forward(q) */
    float *q = fvec(g->n_params), *s = fvec(g->n_params);
    float *o1 = fvec((size_t)n * ld), *o2 = fvec((size_t)n * ld);
    fill(q, g->n_params, r);
    for (size_t i = 0; i < g->n_params; i++) s[i] = 0.5f * p[i] + q[i];
    nrf_hashgrid_forward(g, q, n, x, o1, ld);
    nrf_hashgrid_forward(g, s, n, x, o2, ld);
    for (int i = 0; i < n; i++)
        for (int c = 0; c < D; c++) {
            size_t k = (size_t)i * ld + c;
            assert_true(fabsf(o2[k] - (0.5f * out[k] + o1[k])) < 1e-5f);
        }
    free(q), free(s), free(o1), free(o2);
    free(p), free(pd), free(x), free(out);
}

static void test_trilinear(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 12, 3);
    nrf_hashgrid g;
    int cfg[][5] = {{8, 2, 12, 4, 200},
                    {5, 4, 10, 3, 60},
                    {4, 1, 11, 7, 300},
                    {3, 8, 9, 2, 17},
                    {1, 2, 14, 1, 1}};
    for (size_t t = 0; t < sizeof cfg / sizeof cfg[0]; t++) {
        assert_int_equal(
            nrf_hashgrid_init(&g, cfg[t][0], cfg[t][1], cfg[t][2], cfg[t][3], cfg[t][4]), NRF_OK);
        check_trilinear(&g, &r);
    }
}

/* ---------------------------------------------------------------- (3) gradient -------- */

static double loss(const nrf_hashgrid *g, const double *pd, int n, const float *x, const float *R) {
    int L = g->n_levels, F = g->n_feat;
    double s = 0;
    for (int i = 0; i < n; i++)
        for (int l = 0; l < L; l++)
            for (int f = 0; f < F; f++)
                s += R[i * L * F + l * F + f] * naive(g, pd, l, f, x + 3 * i);
    return s;
}

static void test_gradient(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 13, 4);
    int cfg[][5] = {{3, 2, 9, 3, 16}, {2, 4, 8, 2, 9}, {2, 1, 7, 5, 11}};
    for (size_t t = 0; t < sizeof cfg / sizeof cfg[0]; t++) {
        nrf_hashgrid g;
        assert_int_equal(
            nrf_hashgrid_init(&g, cfg[t][0], cfg[t][1], cfg[t][2], cfg[t][3], cfg[t][4]), NRF_OK);
        int L = g.n_levels, D = nrf_hashgrid_dim(&g), n = 24;
        float *x = fvec((size_t)n * 3), *R = fvec((size_t)n * D), *dp = fvec(g.n_params);
        double *pd = malloc(g.n_params * sizeof(double));
        assert_non_null(pd);
        for (size_t i = 0; i < g.n_params; i++) pd[i] = 2.0 * nrf_rng_f32(&r) - 1.0;
        for (int i = 0; i < n; i++) {
            int ok;
            do { /* fractional parts in [0.05, 0.95] at every level */
                ok = 1;
                for (int a = 0; a < 3; a++) x[3 * i + a] = nrf_rng_f32(&r);
                for (int l = 0; l < L; l++)
                    for (int a = 0; a < 3; a++) {
                        float p = x[3 * i + a] * (float)g.res[l];
                        float fr = p - floorf(p);
                        if (fr < 0.05f || fr > 0.95f) ok = 0;
                    }
            } while (!ok);
        }
        fill(R, (size_t)n * D, &r);
        for (int simd = 0; simd < 3; simd++) {
            if (!use_simd(simd)) continue;
            memset(dp, 0, g.n_params * sizeof(float));
            nrf_hashgrid_backward(&g, dp, n, x, R, D);
            const double h = 1e-3;
            for (size_t j = 0; j < g.n_params; j++) {
                double keep = pd[j];
                pd[j] = keep + h;
                double lp = loss(&g, pd, n, x, R);
                pd[j] = keep - h;
                double lm = loss(&g, pd, n, x, R);
                pd[j] = keep;
                double fd = (lp - lm) / (2 * h);
                if (!(fabs(fd - dp[j]) <= 1e-5 * (1 + fabs(fd)))) {
                    print_error("cfg %zu param %zu: backward %.9g fd %.9g\n", t, j, dp[j], fd);
                    fail();
                }
            }
        }
        nrf_cpu_force_simd(-1);
        free(x), free(R), free(dp), free(pd);
    }
}

/* ---------------------------------------------------------------- (4) SIMD vs scalar --- */

static void random_points(float *x, int n, nrf_rng *r) {
    for (int i = 0; i < 3 * n; i++) x[i] = 1.2f * nrf_rng_f32(r) - 0.1f;
}

static void test_simd_vs_scalar(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 14, 5);
    nrf_cpu_force_simd(-1);
    int best = (int)nrf_cpu_simd();
    int cfg[][5] = {{16, 2, 14, 16, 2048},
                    {8, 4, 13, 16, 1024},
                    {6, 1, 12, 4, 500},
                    {4, 8, 10, 3, 90},
                    {3, 2, 20, 8, 64}};
    for (size_t t = 0; t < sizeof cfg / sizeof cfg[0]; t++) {
        nrf_hashgrid g;
        assert_int_equal(
            nrf_hashgrid_init(&g, cfg[t][0], cfg[t][1], cfg[t][2], cfg[t][3], cfg[t][4]), NRF_OK);
        int D = nrf_hashgrid_dim(&g), ld = D + 5;
        const int ns[] = {1, 15, 17, 1000 + 37};
        for (size_t k = 0; k < sizeof ns / sizeof ns[0]; k++) {
            int n = ns[k];
            float *p = fvec(g.n_params), *x = fvec((size_t)n * 3), *dout = fvec((size_t)n * ld);
            float *o0 = fvec((size_t)n * ld), *o1 = fvec((size_t)n * ld);
            float *d0 = fvec(g.n_params), *d1 = fvec(g.n_params);
            fill(p, g.n_params, &r);
            random_points(x, n, &r);
            fill(dout, (size_t)n * ld, &r);
            nrf_hashgrid_forward_ref(&g, p, n, x, o0, ld);
            nrf_hashgrid_backward_ref(&g, d0, n, x, dout, ld);
            for (int simd = 0; simd <= best; simd++) {
                nrf_cpu_force_simd(simd);
                memset(o1, 0, (size_t)n * ld * sizeof(float));
                memset(d1, 0, g.n_params * sizeof(float));
                nrf_hashgrid_forward(&g, p, n, x, o1, ld);
                nrf_hashgrid_backward(&g, d1, n, x, dout, ld);
                for (size_t i = 0; i < (size_t)n * ld; i++)
                    assert_true(fabsf(o1[i] - o0[i]) <= 1e-6f);
                for (size_t i = 0; i < g.n_params; i++)
                    assert_true(fabsf(d1[i] - d0[i]) <= 1e-6f * (1 + fabsf(d0[i])));
                /* documented: same operations in the same order on every path */
                assert_memory_equal(o1, o0, (size_t)n * ld * sizeof(float));
                assert_memory_equal(d1, d0, g.n_params * sizeof(float));
            }
            nrf_cpu_force_simd(-1);
            free(p), free(x), free(dout), free(o0), free(o1), free(d0), free(d1);
        }
    }
}

/* ---------------------------------------------------------------- (5) threads --------- */

static void test_threads(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 15, 6);
    nrf_hashgrid g;
    /* 2^16 entries x 2 floats: the bigger levels take the prefetching kernels */
    assert_int_equal(nrf_hashgrid_init(&g, 16, 2, 16, 16, 2048), NRF_OK);
    int D = nrf_hashgrid_dim(&g), n = 3 * 4096 + 5;
    float *p = fvec(g.n_params), *x = fvec((size_t)n * 3), *dout = fvec((size_t)n * D);
    float *o[4], *d[4];
    for (int k = 0; k < 4; k++) o[k] = fvec((size_t)n * D), d[k] = fvec(g.n_params);
    fill(p, g.n_params, &r);
    random_points(x, n, &r);
    /* clustered samples: many consecutive updates of the same entries */
    for (int i = 0; i < n / 2; i++)
        for (int a = 0; a < 3; a++) x[3 * i + a] = 0.3f + 0.01f * x[3 * i + a];
    fill(dout, (size_t)n * D, &r);
    int maxt = omp_get_max_threads();
    nrf_hashgrid_tuning keep = nrf_hashgrid_get_tuning();
    for (int simd = 0; simd < 3; simd++) {
        if (!use_simd(simd)) continue;
        for (int k = 0; k < 4; k++) {
            nrf_hashgrid_tuning tu = keep;
            if (k == 1) tu.fwd_group_kb = 1, tu.bwd_group_kb = 1; /* level by level */
            if (k == 2) {
                tu.fwd_chunk = 1000, tu.bwd_chunk = 777, tu.prefetch = 0;
                tu.fwd_group_kb = 100, tu.bwd_group_kb = 600;
            }
            nrf_hashgrid_set_tuning(&tu);
            omp_set_num_threads(k == 0 ? 1 : 2);
            memset(d[k], 0, g.n_params * sizeof(float));
            if (k == 3) {
#pragma omp parallel num_threads(2)
                {
#pragma omp single
                    {
                        nrf_hashgrid_forward(&g, p, n, x, o[k], D);
                        nrf_hashgrid_backward(&g, d[k], n, x, dout, D);
                    }
                }
            } else {
                nrf_hashgrid_forward(&g, p, n, x, o[k], D);
                nrf_hashgrid_backward(&g, d[k], n, x, dout, D);
            }
        }
        nrf_hashgrid_set_tuning(&keep);
        for (int k = 1; k < 4; k++) {
            assert_memory_equal(o[k], o[0], (size_t)n * D * sizeof(float));
            assert_memory_equal(d[k], d[0], g.n_params * sizeof(float));
        }
    }
    nrf_cpu_force_simd(-1);
    omp_set_num_threads(maxt);
    for (int k = 0; k < 4; k++) free(o[k]), free(d[k]);
    free(p), free(x), free(dout);
}

/* The cases above test every SIMD level the CPU has; say so when that leaves one out. */
static void test_every_simd_level(void **state) {
    (void)state;
    nrf_cpu_force_simd(-1);
    if (nrf_cpu_simd() < NRF_SIMD_AVX512)
        NRF_SKIP("the AVX-512 kernels were not tested: this CPU (or NRF_SIMD) stops at %s",
                 nrf_simd_name(nrf_cpu_simd()));
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_layout),           cmocka_unit_test(test_vertices),
        cmocka_unit_test(test_trilinear),        cmocka_unit_test(test_gradient),
        cmocka_unit_test(test_simd_vs_scalar),   cmocka_unit_test(test_threads),
        cmocka_unit_test(test_every_simd_level),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
