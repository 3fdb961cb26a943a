/* Dense layers: the small-shape path (K, M <= 128) and the GEMM path against naive double
 * loops, for every activation, the instant-ngp shapes and odd ones, padded leading dimensions;
 * scalar vs AVX-512 kernels; bit-identical results for 1 and 2 threads. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/cpu.h"
#include "core/rng.h"
#include "field/mlp.h"

#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

#define TOL 1e-5
#define PAD_VAL 12345.0f /* sentinel in the padding columns: must survive every call */

typedef struct {
    int k, m;
} shape;

static const shape small_shapes[] = {{32, 64},   {64, 16},  {64, 64}, {64, 3},  {5, 7},
                                     {128, 128}, {100, 80}, {17, 33}, {128, 3}, {3, 64}};
static const int ns[] = {1, 37, 4097};
static const nrf_act acts[] = {NRF_ACT_NONE, NRF_ACT_RELU, NRF_ACT_SIGMOID};

static float *fvec(size_t n) {
    float *p = malloc((n ? n : 1) * sizeof(float));
    assert_non_null(p);
    return p;
}

static void fill(float *p, size_t n, float scale, nrf_rng *r) {
    for (size_t i = 0; i < n; i++) p[i] = (2.0f * nrf_rng_f32(r) - 1.0f) * scale;
}

static float *copy(const float *p, size_t n) {
    float *q = fvec(n);
    memcpy(q, p, n * sizeof(float));
    return q;
}

/* A layer problem with padded leading dimensions (the padding holds PAD_VAL). */
typedef struct {
    int n, k, m, k_dx, ldx, ldy, lddy, lddx;
    nrf_act act;
    float *X, *W, *b, *Y, *dY0, *dW0, *db0;
} problem;

static void make_problem(problem *p, int n, int k, int m, int k_dx, nrf_act act, int pad,
                         nrf_rng *r) {
    memset(p, 0, sizeof *p);
    p->n = n, p->k = k, p->m = m, p->k_dx = k_dx, p->act = act;
    p->ldx = k + pad, p->ldy = m + 2 * pad, p->lddy = m + pad, p->lddx = k_dx + 3 * pad;
    p->X = fvec((size_t)n * p->ldx);
    for (size_t i = 0; i < (size_t)n * p->ldx; i++)
        p->X[i] = (int)(i % p->ldx) < k ? 2.0f * nrf_rng_f32(r) - 1.0f : PAD_VAL;
    p->W = fvec((size_t)k * m);
    p->b = fvec(m);
    nrf_dense_init(p->W, p->b, k, m, r);
    /* the activated outputs, as the backward pass sees them */
    p->Y = fvec((size_t)n * p->ldy);
    p->dY0 = fvec((size_t)n * p->lddy);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < p->ldy; j++) {
            float v = 2.0f * nrf_rng_f32(r) - 1.0f;
            if (act == NRF_ACT_SIGMOID) v = 0.5f + 0.49f * v;
            if (act == NRF_ACT_RELU && v < 0.0f) v = 0.0f;
            p->Y[(size_t)i * p->ldy + j] = j < m ? v : PAD_VAL;
        }
        for (int j = 0; j < p->lddy; j++)
            p->dY0[(size_t)i * p->lddy + j] = j < m ? 2.0f * nrf_rng_f32(r) - 1.0f : PAD_VAL;
    }
    p->dW0 = fvec((size_t)k * m);
    p->db0 = fvec(m);
    fill(p->dW0, (size_t)k * m, 0.5f, r);
    fill(p->db0, m, 0.5f, r);
}

static void free_problem(problem *p) {
    free(p->X), free(p->W), free(p->b), free(p->Y), free(p->dY0), free(p->dW0), free(p->db0);
}

typedef struct {
    float *Y, *dY, *dW, *db, *dX;
} result;

static void run(const problem *p, result *o, int do_fwd, int do_bwd, int with_dx, int gemm) {
    memset(o, 0, sizeof *o);
    if (do_fwd) {
        o->Y = fvec((size_t)p->n * p->ldy);
        for (size_t i = 0; i < (size_t)p->n * p->ldy; i++) o->Y[i] = PAD_VAL;
        (gemm ? nrf_dense_forward_gemm : nrf_dense_forward)(o->Y, p->ldy, p->X, p->ldx, p->W, p->b,
                                                            p->n, p->k, p->m, p->act);
    }
    if (do_bwd) {
        o->dY = copy(p->dY0, (size_t)p->n * p->lddy);
        o->dW = copy(p->dW0, (size_t)p->k * p->m);
        o->db = copy(p->db0, p->m);
        if (with_dx) {
            o->dX = fvec((size_t)p->n * p->lddx);
            for (size_t i = 0; i < (size_t)p->n * p->lddx; i++) o->dX[i] = PAD_VAL;
        }
        (gemm ? nrf_dense_backward_gemm
              : nrf_dense_backward)(o->dX, p->lddx, p->k_dx, o->dW, o->db, o->dY, p->lddy, p->Y,
                                    p->ldy, p->X, p->ldx, p->W, p->n, p->k, p->m, p->act);
    }
}

static void free_result(result *o) {
    free(o->Y), free(o->dY), free(o->dW), free(o->db), free(o->dX);
}

/* |got - want| <= TOL * scale for each element (scale: the sum of |terms| of the exact value,
 * the natural size of float summation error), and padding columns untouched. */
static void check(const char *what, const float *got, const double *want, const double *scale,
                  int rows, int cols, int ld) {
    for (int i = 0; i < rows; i++) {
        for (int j = 0; j < ld; j++) {
            float g = got[(size_t)i * ld + j];
            if (j >= cols) {
                if (g != PAD_VAL) fail_msg("%s: padding [%d][%d] overwritten (%g)", what, i, j, g);
                continue;
            }
            double w = want[(size_t)i * cols + j], s = scale[(size_t)i * cols + j];
            if (!(fabs(g - w) <= TOL * (s > 1e-30 ? s : 1e-30)))
                fail_msg("%s: [%d][%d] = %.9g, want %.9g (scale %g)", what, i, j, g, w, s);
        }
    }
}

static double dact(nrf_act act, double y) {
    if (act == NRF_ACT_RELU) return y > 0.0 ? 1.0 : 0.0;
    if (act == NRF_ACT_SIGMOID) return y * (1.0 - y);
    return 1.0;
}

/* Naive double forward and backward, checked against the float results o. */
static void check_naive(const problem *p, const result *o) {
    int n = p->n, k = p->k, m = p->m;
    if (o->Y) {
        double *w = calloc((size_t)n * m, sizeof(double)), *s = calloc((size_t)n * m, 8);
        assert_non_null(w), assert_non_null(s);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < m; j++) {
                double z = p->b[j], a = fabs(p->b[j]);
                for (int q = 0; q < k; q++) {
                    double t = (double)p->X[(size_t)i * p->ldx + q] * p->W[(size_t)q * m + j];
                    z += t, a += fabs(t);
                }
                if (p->act == NRF_ACT_RELU) z = z > 0 ? z : 0;
                if (p->act == NRF_ACT_SIGMOID) z = 1.0 / (1.0 + exp(-z)), a *= 0.25;
                w[(size_t)i * m + j] = z, s[(size_t)i * m + j] = a + fabs(z);
            }
        check("Y", o->Y, w, s, n, m, p->ldy);
        free(w), free(s);
    }
    if (o->dY) {
        double *G = calloc((size_t)n * m, 8), *Gs = calloc((size_t)n * m, 8);
        assert_non_null(G), assert_non_null(Gs);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < m; j++) {
                double g =
                    p->dY0[(size_t)i * p->lddy + j] * dact(p->act, p->Y[(size_t)i * p->ldy + j]);
                G[(size_t)i * m + j] = g, Gs[(size_t)i * m + j] = fabs(g) + 1e-30;
            }
        check("dY (in place)", o->dY, G, Gs, n, m, p->lddy);
        double *dW = calloc((size_t)k * m, 8), *dWs = calloc((size_t)k * m, 8);
        double *db = calloc(m, 8), *dbs = calloc(m, 8);
        assert_non_null(dW), assert_non_null(dWs), assert_non_null(db), assert_non_null(dbs);
        for (size_t e = 0; e < (size_t)k * m; e++) dW[e] = p->dW0[e], dWs[e] = fabs(p->dW0[e]);
        for (int i = 0; i < n; i++)
            for (int q = 0; q < k; q++) {
                double x = p->X[(size_t)i * p->ldx + q];
                const double *g = G + (size_t)i * m;
                double *w = dW + (size_t)q * m, *ws = dWs + (size_t)q * m;
                for (int j = 0; j < m; j++) w[j] += x * g[j], ws[j] += fabs(x * g[j]);
            }
        for (int j = 0; j < m; j++) {
            double s = p->db0[j], a = fabs(s);
            for (int i = 0; i < n; i++) s += G[(size_t)i * m + j], a += fabs(G[(size_t)i * m + j]);
            db[j] = s, dbs[j] = a;
        }
        check("dW", o->dW, dW, dWs, k, m, m);
        check("db", o->db, db, dbs, 1, m, m);
        if (o->dX) {
            int kd = p->k_dx;
            double *dX = calloc((size_t)n * (kd ? kd : 1), 8),
                   *dXs = calloc((size_t)n * (kd ? kd : 1), 8);
            assert_non_null(dX), assert_non_null(dXs);
            for (int i = 0; i < n; i++)
                for (int c = 0; c < kd; c++) {
                    double s = 0, a = 0;
                    for (int j = 0; j < m; j++) {
                        double t = G[(size_t)i * m + j] * p->W[(size_t)c * m + j];
                        s += t, a += fabs(t);
                    }
                    dX[(size_t)i * kd + c] = s, dXs[(size_t)i * kd + c] = a;
                }
            check("dX", o->dX, dX, dXs, n, kd, p->lddx);
            free(dX), free(dXs);
        }
        free(G), free(Gs), free(dW), free(dWs), free(db), free(dbs);
    }
}

/* Two float results within TOL of each other, relative to the element's magnitude plus the
 * array's largest (sums with cancellation carry absolute errors of the operands' size). */
static void close_to(const char *what, const float *a, const float *b, size_t len) {
    if (!a || !b) return;
    double mx = 1e-30;
    for (size_t i = 0; i < len; i++)
        if (fabs(b[i]) != PAD_VAL && fabs(b[i]) > mx) mx = fabs(b[i]);
    for (size_t i = 0; i < len; i++) {
        double s = fabs(a[i]) > fabs(b[i]) ? fabs(a[i]) : fabs(b[i]);
        if (!(fabs((double)a[i] - b[i]) <= TOL * (s + mx)))
            fail_msg("%s: [%zu] %.9g vs %.9g", what, i, a[i], b[i]);
    }
}

static void same_bits(const char *what, const float *a, const float *b, size_t len) {
    if (!a || !b) return;
    if (memcmp(a, b, len * sizeof(float)))
        for (size_t i = 0; i < len; i++)
            if (memcmp(a + i, b + i, sizeof(float)))
                fail_msg("%s: [%zu] %.9g vs %.9g (not bit-identical)", what, i, a[i], b[i]);
}

static void same_all(const problem *p, const result *a, const result *b,
                     void (*cmp)(const char *, const float *, const float *, size_t)) {
    cmp("Y", a->Y, b->Y, (size_t)p->n * p->ldy);
    cmp("dY", a->dY, b->dY, (size_t)p->n * p->lddy);
    cmp("dW", a->dW, b->dW, (size_t)p->k * p->m);
    cmp("db", a->db, b->db, p->m);
    cmp("dX", a->dX, b->dX, (size_t)p->n * p->lddx);
}

static int have_avx512(void) {
    nrf_cpu_force_simd(-1);
    return nrf_cpu_simd() == NRF_SIMD_AVX512;
}

/* Every small shape x activation x n: the dispatched path vs naive double. */
static void test_small_vs_naive(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 7, 1);
    nrf_cpu_force_simd(-1);
    for (size_t s = 0; s < sizeof small_shapes / sizeof *small_shapes; s++)
        for (size_t a = 0; a < 3; a++)
            for (size_t ni = 0; ni < 3; ni++) {
                shape sh = small_shapes[s];
                if (ns[ni] > 100 && a != s % 3) continue; /* long batch: one act per shape */
                problem p;
                int k_dx = (int)(s + a + ni) % 3 == 0 ? sh.k : (sh.k + 1) / 2;
                make_problem(&p, ns[ni], sh.k, sh.m, k_dx, acts[a], (int)(s % 3), &r);
                result o;
                run(&p, &o, 1, 1, 1, 0);
                check_naive(&p, &o);
                free_result(&o);
                free_problem(&p);
            }
}

/* Saturating sigmoid (pre-activations in the hundreds) and NaN propagation. */
static void test_sigmoid_extremes(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 14, 1);
    int levels[2] = {NRF_SIMD_SCALAR, have_avx512() ? NRF_SIMD_AVX512 : NRF_SIMD_SCALAR};
    const shape sh[] = {{64, 64}, {64, 3}, {5, 7}};
    for (int l = 0; l < 2; l++)
        for (int s = 0; s < 3; s++) {
            problem p;
            make_problem(&p, 300, sh[s].k, sh[s].m, sh[s].k, NRF_ACT_SIGMOID, 0, &r);
            for (size_t i = 0; i < (size_t)300 * p.ldx; i++) p.X[i] *= 300.0f;
            nrf_cpu_force_simd(levels[l]);
            result o;
            run(&p, &o, 1, 0, 0, 0);
            check_naive(&p, &o);
            free_result(&o);
            p.X[5 * p.ldx + 1] = NAN;
            run(&p, &o, 1, 0, 0, 0);
            nrf_cpu_force_simd(-1);
            for (int j = 0; j < p.m; j++) assert_true(isnan(o.Y[5 * p.ldy + j]));
            assert_false(isnan(o.Y[4 * p.ldy]));
            free_result(&o);
            free_problem(&p);
        }
}

/* dX == NULL: dY, dW and db as before, nothing else touched. */
static void test_no_dx(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 8, 1);
    nrf_cpu_force_simd(-1);
    const shape sh[] = {{32, 64}, {64, 3}, {5, 7}};
    for (int s = 0; s < 3; s++) {
        problem p;
        make_problem(&p, 4097, sh[s].k, sh[s].m, sh[s].k, NRF_ACT_RELU, 1, &r);
        result o;
        run(&p, &o, 0, 1, 0, 0);
        check_naive(&p, &o);
        free_result(&o);
        free_problem(&p);
    }
}

/* The portable kernels vs the AVX-512 ones (where the CPU has them), and each vs naive. */
static void test_scalar_vs_avx512(void **state) {
    (void)state;
    if (!have_avx512()) NRF_SKIP("scalar vs AVX-512: this CPU has no AVX-512");
    nrf_rng r;
    nrf_rng_init(&r, 9, 1);
    for (size_t s = 0; s < sizeof small_shapes / sizeof *small_shapes; s++)
        for (size_t a = 0; a < 3; a++) {
            shape sh = small_shapes[s];
            int n = a == s % 3 ? 4097 : 203;
            problem p;
            make_problem(&p, n, sh.k, sh.m, sh.k - (int)a, acts[a], 1, &r);
            result o_s, o_v;
            nrf_cpu_force_simd(NRF_SIMD_SCALAR);
            run(&p, &o_s, 1, 1, 1, 0);
            nrf_cpu_force_simd(NRF_SIMD_AVX512);
            run(&p, &o_v, 1, 1, 1, 0);
            nrf_cpu_force_simd(-1);
            if (n < 1000) check_naive(&p, &o_s);
            same_all(&p, &o_s, &o_v, close_to);
            free_result(&o_s), free_result(&o_v);
            free_problem(&p);
        }
}

/* 1 vs 2 threads: bit-identical, at every SIMD level. */
static void test_threads_bitwise(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 10, 1);
    const shape sh[] = {{32, 64}, {64, 16}, {64, 64}, {64, 3}, {5, 7}, {100, 80}};
    int levels[2] = {NRF_SIMD_SCALAR, have_avx512() ? NRF_SIMD_AVX512 : NRF_SIMD_SCALAR};
    int saved = omp_get_max_threads();
    for (int l = 0; l < 2; l++)
        for (int s = 0; s < 6; s++) {
            problem p;
            int n = s % 2 ? 3 * 4096 + 5 : 4097 + 512;
            make_problem(&p, n, sh[s].k, sh[s].m, sh[s].k, acts[s % 3], s % 2, &r);
            result o1, o2;
            nrf_cpu_force_simd(levels[l]);
            omp_set_num_threads(1);
            run(&p, &o1, 1, 1, 1, 0);
            omp_set_num_threads(2);
            run(&p, &o2, 1, 1, 1, 0);
            nrf_cpu_force_simd(-1);
            same_all(&p, &o1, &o2, same_bits);
            free_result(&o1), free_result(&o2);
            free_problem(&p);
        }
    omp_set_num_threads(saved);
}

/* Called inside a parallel region: each thread runs its own layer, same results as serial. */
static void test_inside_parallel(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 11, 1);
    problem p[2];
    make_problem(&p[0], 5000, 32, 64, 16, NRF_ACT_RELU, 0, &r);
    make_problem(&p[1], 3000, 64, 3, 64, NRF_ACT_SIGMOID, 0, &r);
    result ser[2], par[2];
    for (int i = 0; i < 2; i++) run(&p[i], &ser[i], 1, 1, 1, 0);
#pragma omp parallel for num_threads(2) schedule(static)
    for (int i = 0; i < 2; i++) run(&p[i], &par[i], 1, 1, 1, 0);
    for (int i = 0; i < 2; i++) {
        same_all(&p[i], &ser[i], &par[i], same_bits);
        free_result(&ser[i]), free_result(&par[i]);
        free_problem(&p[i]);
    }
}

/* K = M = 256 (and M > 128) still take the GEMM path: identical to nrf_dense_*_gemm, and
 * correct. */
static void test_large_uses_gemm(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 12, 1);
    nrf_cpu_force_simd(-1);
    const shape sh[] = {{256, 256}, {64, 129}};
    for (int s = 0; s < 2; s++) {
        problem p;
        make_problem(&p, 300, sh[s].k, sh[s].m, sh[s].k, NRF_ACT_RELU, 0, &r);
        result o, og;
        run(&p, &o, 1, 1, 1, 0);
        run(&p, &og, 1, 1, 1, 1);
        same_all(&p, &o, &og, same_bits);
        check_naive(&p, &o);
        free_result(&o), free_result(&og);
        free_problem(&p);
    }
}

/* The small path and the GEMM path agree (same maths, different summation order). */
static void test_small_vs_gemm(void **state) {
    (void)state;
    nrf_rng r;
    nrf_rng_init(&r, 13, 1);
    nrf_cpu_force_simd(-1);
    for (int s = 0; s < 4; s++) {
        problem p;
        make_problem(&p, 2000, small_shapes[s].k, small_shapes[s].m, small_shapes[s].k, acts[s % 3],
                     0, &r);
        result o, og;
        run(&p, &o, 1, 1, 1, 0);
        run(&p, &og, 1, 1, 1, 1);
        same_all(&p, &o, &og, close_to);
        free_result(&o), free_result(&og);
        free_problem(&p);
    }
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_small_vs_naive),   cmocka_unit_test(test_no_dx),
        cmocka_unit_test(test_sigmoid_extremes), cmocka_unit_test(test_scalar_vs_avx512),
        cmocka_unit_test(test_threads_bitwise),  cmocka_unit_test(test_inside_parallel),
        cmocka_unit_test(test_large_uses_gemm),  cmocka_unit_test(test_small_vs_gemm),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
