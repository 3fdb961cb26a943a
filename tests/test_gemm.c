/* nrf_sgemm vs the scalar reference: every transpose combination, odd shapes, padded leading
 * dimensions, alpha/beta variants, each SIMD level the CPU has; and bit-identical results for
 * any thread count. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/cpu.h"
#include "core/rng.h"
#include "field/gemm.h"

#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    int M, N, K;
} shape;

static float *fvec(size_t n) {
    float *p = malloc((n ? n : 1) * sizeof(float));
    assert_non_null(p);
    return p;
}

static void fill(float *p, size_t n, nrf_rng *r) {
    for (size_t i = 0; i < n; i++) p[i] = 2.0f * nrf_rng_f32(r) - 1.0f;
}

typedef struct {
    int ta, tb, M, N, K, lda, ldb, ldc;
    float alpha, beta;
    float *A, *B, *C0;
    size_t asz, bsz, csz;
} problem;

static void make_problem(problem *p, int ta, int tb, int M, int N, int K, int pad, float alpha,
                         float beta, nrf_rng *r) {
    memset(p, 0, sizeof *p);
    p->ta = ta, p->tb = tb, p->M = M, p->N = N, p->K = K;
    p->alpha = alpha, p->beta = beta;
    p->lda = (ta ? M : K) + pad;
    p->ldb = (tb ? K : N) + pad * 2;
    p->ldc = N + pad * 3;
    p->asz = (size_t)(ta ? K : M) * p->lda;
    p->bsz = (size_t)(tb ? N : K) * p->ldb;
    p->csz = (size_t)M * p->ldc;
    p->A = fvec(p->asz);
    p->B = fvec(p->bsz);
    p->C0 = fvec(p->csz);
    fill(p->A, p->asz, r);
    fill(p->B, p->bsz, r);
    if (beta == 0.0f)
        for (size_t i = 0; i < p->csz; i++) p->C0[i] = NAN;
    else
        fill(p->C0, p->csz, r);
}

static void free_problem(problem *p) {
    free(p->A);
    free(p->B);
    free(p->C0);
}

static float *run(const problem *p, int use_ref) {
    float *C = fvec(p->csz);
    memcpy(C, p->C0, p->csz * sizeof(float));
    (use_ref ? nrf_sgemm_ref : nrf_sgemm)(p->ta, p->tb, p->M, p->N, p->K, p->alpha, p->A, p->lda,
                                          p->B, p->ldb, p->beta, C, p->ldc);
    return C;
}

/* |got - ref| <= tol * (|alpha| sum_k |a||b| + |beta c0|) per element; padding untouched. */
static void check_close(const problem *p, const float *got, const float *ref, double tol) {
    for (int i = 0; i < p->M; i++) {
        for (int j = 0; j < p->N; j++) {
            double s = 0;
            for (int k = 0; k < p->K; k++) {
                float a = p->ta ? p->A[(size_t)k * p->lda + i] : p->A[(size_t)i * p->lda + k];
                float b = p->tb ? p->B[(size_t)j * p->ldb + k] : p->B[(size_t)k * p->ldb + j];
                s += fabs((double)a * b);
            }
            size_t o = (size_t)i * p->ldc + j;
            double bound = fabs(p->alpha) * s + (p->beta != 0.0f ? fabs(p->beta * p->C0[o]) : 0);
            double err = fabs((double)got[o] - ref[o]);
            if (!(err <= tol * bound + 1e-30)) {
                print_error("ta=%d tb=%d M=%d N=%d K=%d alpha=%g beta=%g C[%d][%d]=%.9g ref=%.9g "
                            "bound=%g simd=%s\n",
                            p->ta, p->tb, p->M, p->N, p->K, p->alpha, p->beta, i, j, got[o], ref[o],
                            bound, nrf_simd_name(nrf_cpu_simd()));
                fail();
            }
        }
        for (int j = p->N; j < p->ldc; j++) {
            size_t o = (size_t)i * p->ldc + j;
            if (memcmp(&got[o], &p->C0[o], sizeof(float)) != 0) {
                print_error("padding of C[%d] overwritten at column %d\n", i, j);
                fail();
            }
        }
    }
}

static int max_level(void) {
    nrf_cpu_force_simd(-1);
    return (int)nrf_cpu_simd();
}

static const shape shapes[] = {
    {1, 1, 1},      {3, 5, 7},      {17, 63, 255}, {63, 256, 319}, {257, 3, 256}, {256, 257, 17},
    {6, 64, 128},   {7, 65, 129},   {319, 1, 283}, {1, 300, 257},  {12, 128, 63}, {100, 129, 600},
    {31, 47, 2100}, {70, 40, 5000}, {255, 17, 3},  {5, 1, 1000},   {64, 16, 1},   {13, 80, 300},
};

static const float alphas[] = {1.0f, 0.5f, -1.5f, 2.0f};
static const float betas[] = {0.0f, 1.0f, 0.25f, -1.0f};

static void test_vs_reference(void **state) {
    (void)state;
    int top = max_level();
    nrf_rng r;
    nrf_rng_init(&r, 42, 7);
    for (int level = 0; level <= top; level++) {
        nrf_cpu_force_simd(level);
        int v = 0;
        for (size_t s = 0; s < sizeof shapes / sizeof shapes[0]; s++)
            for (int t = 0; t < 4; t++, v++) {
                const shape *sh = &shapes[s];
                problem p;
                int pad = (v % 3 == 0) ? 0 : (v % 3 == 1 ? 1 : 13);
                make_problem(&p, t & 1, t >> 1, sh->M, sh->N, sh->K, pad, alphas[v % 4],
                             betas[(v / 4 + v) % 4], &r);
                float *got = run(&p, 0), *ref = run(&p, 1);
                check_close(&p, got, ref, 4e-6 * (8 + sqrt((double)sh->K)));
                free(got);
                free(ref);
                free_problem(&p);
            }
    }
    nrf_cpu_force_simd(-1);
}

/* The MLP's three uses at modest batch, plus both blocking paths, bitwise across threads. */
static void test_thread_count_invariance(void **state) {
    (void)state;
    int top = max_level();
    nrf_rng r;
    nrf_rng_init(&r, 3, 3);
    const struct {
        int ta, tb, M, N, K;
        float beta;
    } cases[] = {
        {0, 0, 1500, 256, 319, 0.0f}, /* forward */
        {0, 1, 1500, 283, 256, 0.0f}, /* dX */
        {1, 0, 256, 257, 3000, 1.0f}, /* dW */
        {1, 0, 63, 256, 2500, 1.0f},  /* dW, first layer */
        {1, 0, 256, 3, 4000, 1.0f},   /* dW, narrow C: split by rows */
        {0, 0, 999, 1, 256, 0.5f},    /* density head */
        {1, 1, 300, 700, 900, 0.0f},  /* large B, both transposed */
    };
    int saved = omp_get_max_threads();
    for (int level = 0; level <= top; level++) {
        nrf_cpu_force_simd(level);
        for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
            if (level == 0 && cases[c].M * cases[c].N * (double)cases[c].K > 3e8) continue;
            problem p;
            make_problem(&p, cases[c].ta, cases[c].tb, cases[c].M, cases[c].N, cases[c].K,
                         (int)c % 2, 1.0f, cases[c].beta, &r);
            omp_set_num_threads(1);
            float *c1 = run(&p, 0);
            for (int nt = 2; nt <= 3; nt++) {
                omp_set_num_threads(nt);
                float *cn = run(&p, 0);
                if (memcmp(c1, cn, p.csz * sizeof(float)) != 0) {
                    print_error("case %zu level %d: %d threads differ from 1\n", c, level, nt);
                    fail();
                }
                free(cn);
            }
            /* called from inside a parallel region: runs single-threaded, same bits */
            float *cp = fvec(p.csz);
            memcpy(cp, p.C0, p.csz * sizeof(float));
            omp_set_num_threads(2);
#pragma omp parallel
            {
#pragma omp single
                nrf_sgemm(p.ta, p.tb, p.M, p.N, p.K, p.alpha, p.A, p.lda, p.B, p.ldb, p.beta, cp,
                          p.ldc);
            }
            assert_memory_equal(c1, cp, p.csz * sizeof(float));
            free(cp);
            free(c1);
            free_problem(&p);
        }
    }
    omp_set_num_threads(saved);
    nrf_cpu_force_simd(-1);
}

/* Several threads each running their own product concurrently. */
static void test_concurrent_calls(void **state) {
    (void)state;
    enum { T = 4, M = 300, N = 256, K = 283 };
    nrf_rng r;
    nrf_rng_init(&r, 5, 5);
    problem p[T];
    float *want[T], *got[T];
    for (int t = 0; t < T; t++) {
        make_problem(&p[t], t & 1, t >> 1, M, N, K, t, 1.0f, 0.0f, &r);
        want[t] = run(&p[t], 0);
        got[t] = fvec(p[t].csz);
    }
#pragma omp parallel for num_threads(T) schedule(static, 1)
    for (int t = 0; t < T; t++)
        nrf_sgemm(p[t].ta, p[t].tb, M, N, K, 1.0f, p[t].A, p[t].lda, p[t].B, p[t].ldb, 0.0f, got[t],
                  p[t].ldc);
    for (int t = 0; t < T; t++) {
        for (int i = 0; i < M; i++)
            assert_memory_equal(want[t] + (size_t)i * p[t].ldc, got[t] + (size_t)i * p[t].ldc,
                                N * sizeof(float));
        free(want[t]);
        free(got[t]);
        free_problem(&p[t]);
    }
}

static void test_degenerate(void **state) {
    (void)state;
    float A[4] = {1, 2, 3, 4}, B[4] = {5, 6, 7, 8};
    float C[4] = {1, 2, 3, 4};
    /* K = 0: C = beta * C */
    nrf_sgemm(0, 0, 2, 2, 0, 1.0f, A, 2, B, 2, 2.0f, C, 2);
    assert_true(C[0] == 2 && C[1] == 4 && C[2] == 6 && C[3] == 8);
    /* alpha = 0, beta = 0: zeros even over NaN */
    for (int i = 0; i < 4; i++) C[i] = NAN;
    nrf_sgemm(0, 0, 2, 2, 2, 0.0f, A, 2, B, 2, 0.0f, C, 2);
    for (int i = 0; i < 4; i++) assert_true(C[i] == 0.0f);
    /* M = 0 / N = 0: nothing touched */
    C[0] = 9;
    nrf_sgemm(0, 0, 0, 2, 2, 1.0f, A, 2, B, 2, 0.0f, C, 2);
    nrf_sgemm(0, 0, 2, 0, 2, 1.0f, A, 2, B, 2, 0.0f, C, 2);
    assert_true(C[0] == 9);
    /* 2x2 exact */
    nrf_sgemm(0, 0, 2, 2, 2, 1.0f, A, 2, B, 2, 0.0f, C, 2);
    assert_true(C[0] == 19 && C[1] == 22 && C[2] == 43 && C[3] == 50);
    nrf_sgemm(1, 1, 2, 2, 2, 1.0f, A, 2, B, 2, 0.0f, C, 2);
    /* A^T = [1 3; 2 4], B^T = [5 7; 6 8] */
    assert_true(C[0] == 23 && C[1] == 31 && C[2] == 34 && C[3] == 46);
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
        cmocka_unit_test(test_degenerate),
        cmocka_unit_test(test_vs_reference),
        cmocka_unit_test(test_thread_count_invariance),
        cmocka_unit_test(test_concurrent_calls),
        cmocka_unit_test(test_every_simd_level),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
