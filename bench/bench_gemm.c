/* GEMM benchmark: the three dense-layer products of the NeRF MLP, ours vs OpenBLAS (when the
 * build found it: NRF_HAVE_OPENBLAS; nerfc itself never links it).
 *
 *   bench_gemm [--batch N] [--threads 1,2] [--shapes KxM,...] [--time S] [--noblas]
 *
 * Layer shapes KxM (inputs x outputs), default the vanilla NeRF set 256x256, 63x256, 319x256,
 * 283x128, 256x257, 128x3, 256x1; per shape and thread count the forward Y = X.W, dX = dY.W^T
 * and dW += X^T.dY at batch N (default 16384). Each timing is the best of five rounds of
 * --time / 5 seconds (default 0.2 s per timing, ~30 s for everything); the machine is shared,
 * so rerun when numbers look noisy.
 *
 * Prints one JSON line per (kernel, use, shape, threads) to stdout:
 *   {"kernel":"nrf_sgemm","shape":"fwd N=16384 K=256 M=256","threads":1,"gflops":..,
 *    "frac_peak":..,"ms":..,"max_rel_err":..}
 * frac_peak = gflops / (threads * NRF_PEAK_GFLOPS_PER_CORE), default 200 (Zen 5, 2 x 512-bit
 * FMA at ~3.1 GHz). max_rel_err is against OpenBLAS, relative to the largest |C| (without OpenBLAS:
 * against a plain double-precision product, and no "openblas" lines). */
#include "core/cpu.h"
#include "core/log.h"
#include "core/mem.h"
#include "core/rng.h"
#include "field/gemm.h"

#ifdef NRF_HAVE_OPENBLAS
#include <cblas.h>
#endif
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct {
    int k, m;
} layer;

static double peak_per_core = 200.0;
static double min_time = 0.2;

typedef void (*gemm_fn)(int, int, int, int, int, float, const float *, int, const float *, int,
                        float, float *, int);

#ifdef NRF_HAVE_OPENBLAS
static void blas_gemm(int ta, int tb, int M, int N, int K, float alpha, const float *A, int lda,
                      const float *B, int ldb, float beta, float *C, int ldc) {
    cblas_sgemm(CblasRowMajor, ta ? CblasTrans : CblasNoTrans, tb ? CblasTrans : CblasNoTrans, M, N,
                K, alpha, A, lda, B, ldb, beta, C, ldc);
}
#define HAVE_BLAS 1
#else
/* The accuracy reference without OpenBLAS: C = alpha op(A) op(B) + beta C in double. */
static void blas_gemm(int ta, int tb, int M, int N, int K, float alpha, const float *A, int lda,
                      const float *B, int ldb, float beta, float *C, int ldc) {
#pragma omp parallel for schedule(static)
    for (int i = 0; i < M; i++)
        for (int j = 0; j < N; j++) {
            double acc = 0;
            for (int k = 0; k < K; k++)
                acc += (double)(ta ? A[(size_t)k * lda + i] : A[(size_t)i * lda + k]) *
                       (double)(tb ? B[(size_t)j * ldb + k] : B[(size_t)k * ldb + j]);
            float *c = &C[(size_t)i * ldc + j];
            *c = (float)(alpha * acc + (beta != 0.0f ? (double)beta * *c : 0.0));
        }
}
static void openblas_set_num_threads(int t) {
    (void)t;
}
#define HAVE_BLAS 0
#endif

typedef struct {
    int ta, tb, M, N, K;
    const float *A;
    int lda;
    const float *B;
    int ldb;
    float beta;
    float *C;
    int ldc;
} call;

/* Best of five timed rounds, each repeating the call for at least min_time / 5 seconds. */
static double time_call(gemm_fn f, const call *c) {
    /* let the other library's spinning worker threads go to sleep first */
    struct timespec ts = {0, 100 * 1000 * 1000};
    nanosleep(&ts, NULL);
    f(c->ta, c->tb, c->M, c->N, c->K, 1.0f, c->A, c->lda, c->B, c->ldb, c->beta, c->C, c->ldc);
    double best = 1e30;
    for (int round = 0; round < 5; round++) {
        int reps = 0;
        double t0 = nrf_now(), t;
        do {
            f(c->ta, c->tb, c->M, c->N, c->K, 1.0f, c->A, c->lda, c->B, c->ldb, c->beta, c->C,
              c->ldc);
            reps++;
            t = nrf_now() - t0;
        } while (t < min_time / 5);
        if (t / reps < best) best = t / reps;
    }
    return best;
}

static void fill(float *p, size_t n, nrf_rng *r) {
    for (size_t i = 0; i < n; i++) p[i] = 2.0f * nrf_rng_f32(r) - 1.0f;
}

static double max_rel(const float *a, const float *b, size_t n) {
    double mx = 0, d = 0;
    for (size_t i = 0; i < n; i++) {
        if (fabs(b[i]) > mx) mx = fabs(b[i]);
        if (fabs(a[i] - b[i]) > d) d = fabs(a[i] - b[i]);
    }
    return mx > 0 ? d / mx : d;
}

int main(int argc, char **argv) {
    int batch = 16384;
    int threads[8] = {1, 2}, nthreads = 2;
    layer layers[32] = {{256, 256}, {63, 256}, {319, 256}, {283, 128},
                        {256, 257}, {128, 3},  {256, 1}};
    int nlayers = 7;
    int do_blas = HAVE_BLAS;
    const char *pk = getenv("NRF_PEAK_GFLOPS_PER_CORE");
    if (pk) peak_per_core = atof(pk);
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--batch") && i + 1 < argc)
            batch = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--time") && i + 1 < argc)
            min_time = atof(argv[++i]);
        else if (!strcmp(argv[i], "--noblas"))
            do_blas = 0;
        else if (!strcmp(argv[i], "--threads") && i + 1 < argc) {
            nthreads = 0;
            for (char *s = strtok(argv[++i], ","); s && nthreads < 8; s = strtok(NULL, ","))
                threads[nthreads++] = atoi(s);
        } else if (!strcmp(argv[i], "--shapes") && i + 1 < argc) {
            nlayers = 0;
            for (char *s = strtok(argv[++i], ","); s && nlayers < 32; s = strtok(NULL, ",")) {
                if (sscanf(s, "%dx%d", &layers[nlayers].k, &layers[nlayers].m) == 2) nlayers++;
            }
        } else {
            fprintf(stderr,
                    "usage: bench_gemm [--batch N] [--threads 1,2] [--shapes KxM,...] [--time S] "
                    "[--noblas]\n");
            return 2;
        }
    }
    fprintf(stderr, "cpu: %s, simd %s\n", nrf_cpu_model(), nrf_simd_name(nrf_cpu_simd()));
    fprintf(stderr, "accuracy reference: %s\n",
            HAVE_BLAS ? "OpenBLAS" : "double-precision loop (built without OpenBLAS)");

    int kmax = 0, mmax = 0;
    for (int l = 0; l < nlayers; l++) {
        if (layers[l].k > kmax) kmax = layers[l].k;
        if (layers[l].m > mmax) mmax = layers[l].m;
    }
    size_t n = (size_t)batch;
    float *X = nrf_alloc(n * kmax * 4), *W = nrf_alloc((size_t)kmax * mmax * 4);
    float *Y = nrf_alloc(n * mmax * 4), *dY = nrf_alloc(n * mmax * 4);
    float *dX = nrf_alloc(n * kmax * 4), *dW = nrf_alloc((size_t)kmax * mmax * 4);
    float *ref = nrf_alloc((n > (size_t)kmax ? n : (size_t)kmax) * (kmax > mmax ? kmax : mmax) * 4);
    if (!X || !W || !Y || !dY || !dX || !dW || !ref) {
        fprintf(stderr, "out of memory\n");
        return 1;
    }
    nrf_rng rng;
    nrf_rng_init(&rng, 1, 1);
    fill(X, n * kmax, &rng);
    fill(W, (size_t)kmax * mmax, &rng);
    fill(dY, n * mmax, &rng);

    for (int l = 0; l < nlayers; l++) {
        int K = layers[l].k, M = layers[l].m;
        call uses[3] = {
            {0, 0, batch, M, K, X, K, W, M, 0.0f, Y, M},   /* fwd */
            {0, 1, batch, K, M, dY, M, W, M, 0.0f, dX, K}, /* dX */
            {1, 0, K, M, batch, X, K, dY, M, 1.0f, dW, M}, /* dW */
        };
        const char *names[3] = {"fwd", "dX", "dW"};
        for (int u = 0; u < 3; u++) {
            call *c = &uses[u];
            size_t csz = (size_t)c->M * c->ldc;
            char shape[96];
            snprintf(shape, sizeof shape, "%s N=%d K=%d M=%d", names[u], batch, K, M);
            double flops = 2.0 * c->M * c->N * c->K;
            /* accuracy vs OpenBLAS (beta = 0 so repeated timing calls do not matter) */
            double err = 0;
            {
                call z = *c;
                z.beta = 0.0f;
                blas_gemm(z.ta, z.tb, z.M, z.N, z.K, 1.0f, z.A, z.lda, z.B, z.ldb, 0.0f, ref,
                          z.ldc);
                nrf_sgemm(z.ta, z.tb, z.M, z.N, z.K, 1.0f, z.A, z.lda, z.B, z.ldb, 0.0f, z.C,
                          z.ldc);
                err = max_rel(z.C, ref, csz);
            }
            for (int ti = 0; ti < nthreads; ti++) {
                int t = threads[ti];
                struct {
                    const char *name;
                    gemm_fn f;
                    double err;
                    int on;
                } ks[2] = {{"nrf_sgemm", nrf_sgemm, err, 1}, {"openblas", blas_gemm, 0.0, do_blas}};
                for (int q = 0; q < 2; q++) {
                    if (!ks[q].on) continue;
                    omp_set_num_threads(t);
                    openblas_set_num_threads(t);
                    double s = time_call(ks[q].f, c);
                    double gf = flops / s * 1e-9;
                    printf("{\"kernel\":\"%s\",\"shape\":\"%s\",\"threads\":%d,\"gflops\":%.1f,"
                           "\"frac_peak\":%.3f,\"ms\":%.3f,\"max_rel_err\":%.2e}\n",
                           ks[q].name, shape, t, gf, gf / (peak_per_core * t), s * 1e3, ks[q].err);
                    fflush(stdout);
                }
            }
        }
    }
    nrf_free(X);
    nrf_free(W);
    nrf_free(Y);
    nrf_free(dY);
    nrf_free(dX);
    nrf_free(dW);
    nrf_free(ref);
    return 0;
}
