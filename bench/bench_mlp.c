/* Dense-layer benchmark: the instant-ngp MLP layers, GEMM path vs the fused small-shape path.
 *
 *   bench_mlp [--n N] [--threads 1,2] [--reps R] [--shapes KxM,...] [--path gemm|small|both]
 *             [--cpu-time]
 *
 * Default shapes are the ngp field's layers (K x M, activation, dX columns):
 *   d0 32x64 relu (dX 32), d1 64x16 none (dX 64), c0 32x64 relu (dX 16), c1 64x64 relu (dX 64),
 *   c2 64x3 sigmoid (dX 64);  --shapes KxM,... uses relu and dX = K.
 * Per (shape, threads): forward and backward of both paths at n rows (default 262144), best of
 * R calls (default 7), the two paths' calls interleaved (the machine is shared: rerun when numbers
 * look noisy; --cpu-time times by process CPU time / threads, which ignores time spent
 * descheduled). One JSON line per
 * timing on stdout:
 *   {"kernel":"dense_fwd","path":"gemm"|"small","K":..,"M":..,"act":"relu","k_dx":..,
 *    "n":262144,"threads":..,"ms":..,"gflops":..,"frac_peak":..}
 * and one {"kernel":...,"speedup":..} line per pair. FLOPs: forward 2nKM, backward
 * 2nKM (dW) + 2n k_dx M (dX). frac_peak is against an FMA loop measured on the spot with the
 * same thread count (peak_gflops in the first line). */
#include "core/log.h"
#include "core/mem.h"
#include "core/rng.h"
#include "field/mlp.h"

#include <immintrin.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct {
    int k, m, k_dx;
    nrf_act act;
} layer;

static const char *act_name(nrf_act a) {
    return a == NRF_ACT_RELU ? "relu" : a == NRF_ACT_SIGMOID ? "sigmoid" : "none";
}

/* 12 independent fma chains per thread: the machine's fp32 FMA throughput. */
__attribute__((target("avx512f,fma"), noinline)) static float fma_loop(long iters) {
    __m512 a[12];
    const __m512 b = _mm512_set1_ps(0.999999f), c = _mm512_set1_ps(1e-7f);
    for (int i = 0; i < 12; i++) a[i] = _mm512_set1_ps((float)i);
    for (long it = 0; it < iters; it++)
        for (int i = 0; i < 12; i++) a[i] = _mm512_fmadd_ps(a[i], b, c);
    __m512 s = a[0];
    for (int i = 1; i < 12; i++) s = _mm512_add_ps(s, a[i]);
    return _mm512_reduce_add_ps(s);
}

static double peak_gflops(int threads) {
    long iters = 2 * 1000 * 1000;
    double best = 0;
    volatile float sink = 0;
    for (int round = 0; round < 20; round++) {
        double t0 = nrf_now();
        float s = 0;
#pragma omp parallel num_threads(threads) reduction(+ : s)
        s += fma_loop(iters);
        double t = nrf_now() - t0;
        sink += s;
        double g = (double)threads * iters * 12 * 16 * 2 / t * 1e-9;
        if (g > best) best = g;
    }
    (void)sink;
    return best;
}

/* Seconds: wall clock, or (--cpu-time) the process's CPU time divided by the thread count, which
 * leaves out time the threads spent descheduled on a busy machine. */
static int use_cpu_time = 0, cur_threads = 1;
static double clock_s(void) {
    if (!use_cpu_time) return nrf_now();
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (ts.tv_sec + ts.tv_nsec * 1e-9) / cur_threads;
}

static void fill(float *p, size_t n, nrf_rng *r) {
    for (size_t i = 0; i < n; i++) p[i] = 2.0f * nrf_rng_f32(r) - 1.0f;
}

typedef struct {
    int n;
    const layer *L;
    float *X, *W, *b, *Y, *dY, *dY0, *dW, *db, *dX;
} bufs;

static void call_fwd(const bufs *B, int gemm) {
    const layer *L = B->L;
    (gemm ? nrf_dense_forward_gemm : nrf_dense_forward)(B->Y, L->m, B->X, L->k, B->W, B->b, B->n,
                                                        L->k, L->m, L->act);
}

static void call_bwd(const bufs *B, int gemm) {
    const layer *L = B->L;
    (gemm ? nrf_dense_backward_gemm : nrf_dense_backward)(B->dX, L->k, L->k_dx, B->dW, B->db, B->dY,
                                                          L->m, B->Y, L->m, B->X, L->k, B->W, B->n,
                                                          L->k, L->m, L->act);
}

/* Best-of-reps times of both paths (t[0]: gemm, t[1]: small; a path not in `paths` is skipped),
 * the two interleaved call by call so that load from other processes hits both alike. The
 * first call of each warms up (page faults, scratch buffers). */
static void time_pair(const bufs *B, int bwd, int reps, int paths, double t[2]) {
    t[0] = t[1] = 1e30;
    for (int r = 0; r <= reps; r++)
        for (int p = 0; p < 2; p++) {
            if (!(paths & (1 << p))) continue;
            /* dY is overwritten in place: restore it (untimed) */
            if (bwd) memcpy(B->dY, B->dY0, sizeof(float) * (size_t)B->n * B->L->m);
            double t0 = clock_s();
            if (bwd)
                call_bwd(B, p == 0);
            else
                call_fwd(B, p == 0);
            double dt = clock_s() - t0;
            if (r > 0 && dt < t[p]) t[p] = dt;
        }
}

static void report(const char *kernel, const char *path, const layer *L, int n, int threads,
                   double t, double flops, double peak) {
    double g = flops / t * 1e-9;
    printf("{\"kernel\":\"%s\",\"path\":\"%s\",\"K\":%d,\"M\":%d,\"act\":\"%s\",\"k_dx\":%d,"
           "\"n\":%d,\"threads\":%d,\"ms\":%.3f,\"gflops\":%.2f,\"frac_peak\":%.3f}\n",
           kernel, path, L->k, L->m, act_name(L->act), L->k_dx, n, threads, t * 1e3, g, g / peak);
}

int main(int argc, char **argv) {
    int n = 262144, reps = 7, paths = 3;
    int threads[8] = {1, 2}, nthreads = 2;
    layer layers[32] = {{32, 64, 32, NRF_ACT_RELU},
                        {64, 16, 64, NRF_ACT_NONE},
                        {32, 64, 16, NRF_ACT_RELU},
                        {64, 64, 64, NRF_ACT_RELU},
                        {64, 3, 64, NRF_ACT_SIGMOID}};
    int nlayers = 5;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--n") && i + 1 < argc)
            n = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--cpu-time"))
            use_cpu_time = 1;
        else if (!strcmp(argv[i], "--path") && i + 1 < argc) {
            const char *v = argv[++i];
            paths = !strcmp(v, "gemm") ? 1 : !strcmp(v, "small") ? 2 : 3;
        } else if (!strcmp(argv[i], "--reps") && i + 1 < argc)
            reps = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--threads") && i + 1 < argc) {
            nthreads = 0;
            for (char *s = strtok(argv[++i], ","); s && nthreads < 8; s = strtok(NULL, ","))
                threads[nthreads++] = atoi(s);
        } else if (!strcmp(argv[i], "--shapes") && i + 1 < argc) {
            nlayers = 0;
            for (char *s = strtok(argv[++i], ","); s && nlayers < 32; s = strtok(NULL, ",")) {
                layer *L = &layers[nlayers];
                if (sscanf(s, "%dx%d", &L->k, &L->m) == 2 && L->k > 0 && L->m > 0) {
                    L->k_dx = L->k, L->act = NRF_ACT_RELU;
                    nlayers++;
                }
            }
        } else {
            fprintf(stderr, "usage: bench_mlp [--n N] [--threads 1,2] [--reps R] "
                            "[--shapes KxM,...] [--path gemm|small|both] [--cpu-time]\n");
            return 2;
        }
    }
    if (n < 1 || reps < 1) return 2;
    int kmax = 1, mmax = 1;
    for (int i = 0; i < nlayers; i++) {
        if (layers[i].k > kmax) kmax = layers[i].k;
        if (layers[i].m > mmax) mmax = layers[i].m;
    }
    size_t nx = (size_t)n * kmax, ny = (size_t)n * mmax;
    bufs B = {.n = n};
    B.X = nrf_alloc(nx * 4), B.dX = nrf_alloc(nx * 4), B.Y = nrf_alloc(ny * 4);
    B.dY = nrf_alloc(ny * 4), B.dY0 = nrf_alloc(ny * 4);
    B.W = nrf_alloc((size_t)kmax * mmax * 4), B.dW = nrf_alloc((size_t)kmax * mmax * 4);
    B.b = nrf_alloc((size_t)mmax * 4), B.db = nrf_alloc((size_t)mmax * 4);
    if (!B.X || !B.dX || !B.Y || !B.dY || !B.dY0 || !B.W || !B.dW || !B.b || !B.db) {
        fprintf(stderr, "bench_mlp: out of memory\n");
        return 1;
    }
    nrf_rng rng;
    nrf_rng_init(&rng, 1, 1);
    fill(B.X, nx, &rng);
    fill(B.dY0, ny, &rng);
    for (int ti = 0; ti < nthreads; ti++) {
        int T = threads[ti];
        omp_set_num_threads(T);
        cur_threads = T;
        double peak = peak_gflops(T);
        printf("{\"peak_gflops\":%.1f,\"threads\":%d}\n", peak, T);
        for (int li = 0; li < nlayers; li++) {
            const layer *L = &layers[li];
            B.L = L;
            nrf_dense_init(B.W, B.b, L->k, L->m, &rng);
            memset(B.dW, 0, (size_t)L->k * L->m * 4);
            memset(B.db, 0, (size_t)L->m * 4);
            double ff = 2.0 * n * L->k * L->m, fb = ff + 2.0 * n * L->k_dx * L->m;
            double tf[2], tb[2];
            time_pair(&B, 0, reps, paths, tf);
            time_pair(&B, 1, reps, paths, tb); /* reads the forward output Y */
            static const char *pname[2] = {"gemm", "small"};
            for (int p = 0; p < 2; p++)
                if (paths & (1 << p)) report("dense_fwd", pname[p], L, n, T, tf[p], ff, peak);
            for (int p = 0; p < 2; p++)
                if (paths & (1 << p)) report("dense_bwd", pname[p], L, n, T, tb[p], fb, peak);
            if (paths == 3) {
                printf("{\"kernel\":\"dense_fwd\",\"K\":%d,\"M\":%d,\"threads\":%d,"
                       "\"speedup\":%.2f}\n",
                       L->k, L->m, T, tf[0] / tf[1]);
                printf("{\"kernel\":\"dense_bwd\",\"K\":%d,\"M\":%d,\"threads\":%d,"
                       "\"speedup\":%.2f}\n",
                       L->k, L->m, T, tb[0] / tb[1]);
            }
            fflush(stdout);
        }
    }
    return 0;
}
