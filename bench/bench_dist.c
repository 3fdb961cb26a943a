/* The gradient exchange of data-parallel training (core/dist.h), timed on the ranks of a job:
 *   mpirun -np 2 build/bench_dist [--params N] [--reps R]
 * One JSON line per way of moving an N-float gradient (rank 0 prints): dense fp32 (the
 * reduce-scatter + parameter all-gather training does), and bf16 estimated as the same
 * collectives on half the bytes plus the two conversions; milliseconds per step and bytes each
 * rank sends. Run alone (one rank) it reports nothing to compare and exits 77. */
#include "core/dist.h"
#include "core/log.h"
#include "core/mem.h"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static uint16_t to_bf16(float f) {
    uint32_t u;
    memcpy(&u, &f, 4);
    return (uint16_t)((u + 0x7fffu + ((u >> 16) & 1u)) >> 16); /* round to nearest even */
}

static float from_bf16(uint16_t h) {
    uint32_t u = (uint32_t)h << 16;
    float f;
    memcpy(&f, &u, 4);
    return f;
}

int main(int argc, char **argv) {
    if (nrf_dist_init(&argc, &argv) != NRF_OK) return 2;
    size_t n = 12196496; /* the default ngp model's parameters (lego) */
    int reps = 20;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--params")) n = (size_t)atol(argv[i + 1]);
        if (!strcmp(argv[i], "--reps")) reps = atoi(argv[i + 1]);
    }
    int N = nrf_dist_size(), rank = nrf_dist_rank();
    if (N < 2) {
        fprintf(stderr, "bench_dist: run it under mpirun -np 2 (or more)\n");
        return 77;
    }
    float *g = nrf_alloc(sizeof(float) * n), *p = nrf_alloc(sizeof(float) * n);
    uint16_t *h = nrf_alloc(sizeof(uint16_t) * n);
    if (!g || !p || !h) return 2;
    for (size_t i = 0; i < n; i++) g[i] = (float)((i * 2654435761u) % 1000) * 1e-6f, p[i] = 0;
    double w[1024];
    for (int r = 0; r < N; r++) w[r] = 1.0 / N;
    const char *names[2] = {"fp32", "bf16"};
    for (int mode = 0; mode < 2; mode++) {
        size_t m = mode == 0 ? n : n / 2; /* floats on the wire */
        double ws0, s0, ws1, s1;
        nrf_dist_barrier();
        nrf_dist_traffic(&ws0, &s0);
        double t0 = nrf_now(), conv = 0;
        for (int k = 0; k < reps; k++) {
            if (mode == 1) {
                double tc = nrf_now();
#pragma omp parallel for schedule(static)
                for (size_t i = 0; i < n; i++) h[i] = to_bf16(g[i]);
                conv += nrf_now() - tc;
            }
            if (nrf_dist_reduce_scatter(mode == 0 ? g : (float *)(void *)h, m, w) != NRF_OK ||
                nrf_dist_allgather(p, m) != NRF_OK)
                return 2;
            if (mode == 1) {
                double tc = nrf_now();
                float acc = 0;
#pragma omp parallel for schedule(static) reduction(+ : acc)
                for (size_t i = 0; i < n; i++) acc += from_bf16(h[i]);
                conv += nrf_now() - tc;
                p[0] += acc * 0.0f;
            }
        }
        double dt = nrf_now() - t0;
        nrf_dist_traffic(&ws1, &s1);
        double tot[3] = {dt, conv, s1 - s0};
        nrf_dist_sum(tot, 3);
        if (rank == 0)
            printf("{\"bench\":\"dist_exchange\",\"format\":\"%s\",\"ranks\":%d,\"params\":%zu,"
                   "\"ms_per_step\":%.2f,\"conversion_ms\":%.2f,\"mb_sent_per_rank\":%.2f}\n",
                   names[mode], N, n, 1e3 * tot[0] / N / reps, 1e3 * tot[1] / N / reps,
                   tot[2] / N / reps / 1e6);
    }
    nrf_free(g);
    nrf_free(p);
    nrf_free(h);
    nrf_dist_finalize();
    return 0;
}
