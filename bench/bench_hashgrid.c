/* Hash-grid encoding benchmark: forward and backward at training batch size.
 *
 *   bench_hashgrid [--n N] [--threads 1,2] [--tables 15,16,17,18,19] [--configs 16x2,8x4]
 *                  [--base 16] [--finest 2048] [--time S] [--rays] [--fwd-chunk C]
 *                  [--bwd-chunk C] [--no-prefetch]
 *
 * Prints one JSON line per (kernel, L, F, T, threads) to stdout:
 *   {"kernel":"hash_fwd","levels":16,"feat":2,"log2_table":19,"threads":1,"samples_per_sec":..,
 *    "lookups_per_sec":..,"random_access_rate":..,"frac":..,"ms":..}
 * lookups_per_sec = samples/s * L * 8 (corner entries read, or updated for hash_bwd).
 * random_access_rate: independent random 8-byte loads per second from a buffer as large as
 * the parameter table, measured on the spot with the same number of threads (plain loads of
 * precomputed random indices, which on Zen 5 beat vgatherdpd); frac = lookups / that rate.
 * Samples are uniform in [0,1]^3 (the worst case for caches) or, with --rays, 128 sorted
 * samples along each of n/128 random rays through the cube (closer to NeRF training).
 * Last, one "summary" line per thread count names the (L, F, T) with the most samples/s for
 * forward + backward (1 / (1/fwd + 1/bwd)). */
#include "core/cpu.h"
#include "core/log.h"
#include "core/mem.h"
#include "core/rng.h"
#include "field/hashgrid.h"

#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static double min_time = 0.08;
static int cpu_clock = 0;

/* Wall-clock seconds, or with --cpu-time this process's CPU seconds (for 1-thread A/B runs on
 * a loaded machine: time spent preempted is not counted). */
static double clock_s(void) {
    if (!cpu_clock) return nrf_now();
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int parse_list(const char *s, int *out, int max) {
    int n = 0;
    while (*s && n < max) {
        out[n++] = atoi(s);
        const char *c = strchr(s, ',');
        if (!c) break;
        s = c + 1;
    }
    return n;
}

typedef struct {
    const nrf_hashgrid *g;
    const float *params;
    float *dparams;
    int n;
    const float *x;
    float *out;
} job;

static void run_fwd(const job *j) {
    nrf_hashgrid_forward(j->g, j->params, j->n, j->x, j->out, nrf_hashgrid_dim(j->g));
}
static void run_bwd(const job *j) {
    nrf_hashgrid_backward(j->g, j->dparams, j->n, j->x, j->out, nrf_hashgrid_dim(j->g));
}

/* Best of five rounds, each repeating for at least min_time / 5 seconds (the minimum is the
 * least disturbed by other processes on the machine). */
static double time_it(void (*f)(const job *), const job *j) {
    f(j);
    double best = 1e30;
    for (int round = 0; round < 5; round++) {
        int reps = 0;
        double t0 = clock_s(), t;
        do {
            f(j);
            reps++;
            t = clock_s() - t0;
        } while (t < min_time / 5);
        if (t / reps < best) best = t / reps;
    }
    return best;
}

/* Independent random 8-byte loads per second from buf[n8] (all threads together). */
static double random_access_rate(const double *buf, size_t n8, const uint32_t *idx, int n_idx,
                                 int threads) {
    double best = 1e30, sink = 0;
    for (int round = 0; round < 4; round++) {
        double t0 = nrf_now();
        double s = 0;
#pragma omp parallel for num_threads(threads) reduction(+ : s) schedule(static)
        for (int i = 0; i < n_idx; i += 4) {
            s += buf[idx[i]] + buf[idx[i + 1]] + buf[idx[i + 2]] + buf[idx[i + 3]];
        }
        double t = nrf_now() - t0;
        sink += s;
        if (round > 0 && t < best) best = t;
    }
    if (sink == 12345.678) printf(" ");
    (void)n8;
    return n_idx / best;
}

static void make_samples(float *x, int n, int rays, nrf_rng *r) {
    if (!rays) {
        for (int i = 0; i < 3 * n; i++) x[i] = nrf_rng_f32(r);
        return;
    }
    const int per = 128;
    for (int i0 = 0; i0 < n; i0 += per) {
        /* a chord of the unit cube: from a random point towards a random direction */
        float o[3], d[3], len = 0;
        for (int a = 0; a < 3; a++) o[a] = nrf_rng_f32(r), d[a] = nrf_rng_normal(r);
        for (int a = 0; a < 3; a++) len += d[a] * d[a];
        len = sqrtf(len);
        for (int a = 0; a < 3; a++) d[a] /= len;
        for (int k = 0; k < per && i0 + k < n; k++) {
            float t = -0.5f + (k + nrf_rng_f32(r)) / per; /* ~1 unit long, sorted */
            for (int a = 0; a < 3; a++) {
                float v = o[a] + t * d[a];
                x[3 * (i0 + k) + a] = v < 0 ? 0 : v > 1 ? 1 : v;
            }
        }
    }
}

int main(int argc, char **argv) {
    int n = 1 << 18, threads[8] = {1, 2}, nthreads = 2, tables[16] = {15, 16, 17, 18, 19};
    int ntables = 5, base = 16, finest = 2048, rays = 0;
    int cfg_l[8] = {16, 8}, cfg_f[8] = {2, 4}, ncfg = 2;
    nrf_hashgrid_tuning tu = nrf_hashgrid_get_tuning();
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : "";
        if (!strcmp(a, "--n"))
            n = atoi(v), i++;
        else if (!strcmp(a, "--threads"))
            nthreads = parse_list(v, threads, 8), i++;
        else if (!strcmp(a, "--tables"))
            ntables = parse_list(v, tables, 16), i++;
        else if (!strcmp(a, "--base"))
            base = atoi(v), i++;
        else if (!strcmp(a, "--finest"))
            finest = atoi(v), i++;
        else if (!strcmp(a, "--time"))
            min_time = atof(v), i++;
        else if (!strcmp(a, "--rays"))
            rays = 1;
        else if (!strcmp(a, "--cpu-time"))
            cpu_clock = 1;
        else if (!strcmp(a, "--fwd-chunk"))
            tu.fwd_chunk = atoi(v), i++;
        else if (!strcmp(a, "--bwd-chunk"))
            tu.bwd_chunk = atoi(v), i++;
        else if (!strcmp(a, "--fwd-group"))
            tu.fwd_group_kb = atoi(v), i++;
        else if (!strcmp(a, "--bwd-group"))
            tu.bwd_group_kb = atoi(v), i++;
        else if (!strcmp(a, "--no-prefetch"))
            tu.prefetch = 0;
        else if (!strcmp(a, "--configs")) {
            ncfg = 0;
            for (const char *s = v; *s && ncfg < 8;) {
                if (sscanf(s, "%dx%d", &cfg_l[ncfg], &cfg_f[ncfg]) == 2) ncfg++;
                const char *c = strchr(s, ',');
                if (!c) break;
                s = c + 1;
            }
            i++;
        } else {
            fprintf(stderr, "usage: bench_hashgrid [--n N] [--threads 1,2] [--tables 15,...] "
                            "[--configs LxF,...] [--base R] [--finest R] [--time S] [--rays] "
                            "[--fwd-chunk C] [--bwd-chunk C] [--fwd-group KB] [--bwd-group KB] "
                            "[--no-prefetch]\n");
            return 2;
        }
    }
    nrf_hashgrid_set_tuning(&tu);
    fprintf(stderr, "bench_hashgrid: %s, simd %s, n %d, %s samples, N_min %d, N_max %d\n",
            nrf_cpu_model(), nrf_simd_name(nrf_cpu_simd()), n, rays ? "ray" : "uniform", base,
            finest);

    nrf_rng rng;
    nrf_rng_init(&rng, 1234, 1);
    float *x = nrf_alloc((size_t)n * 3 * sizeof(float));
    const int n_idx = 1 << 22;
    uint32_t *idx = nrf_alloc((size_t)n_idx * sizeof(uint32_t));
    if (!x || !idx) return 1;
    make_samples(x, n, rays, &rng);

    double best_rate[8] = {0};
    char best_name[8][64] = {{0}};
    for (int c = 0; c < ncfg; c++)
        for (int ti = 0; ti < ntables; ti++) {
            nrf_hashgrid g;
            if (nrf_hashgrid_init(&g, cfg_l[c], cfg_f[c], tables[ti], base, finest) != NRF_OK) {
                fprintf(stderr, "bench_hashgrid: %s\n", nrf_last_error());
                return 1;
            }
            int dim = nrf_hashgrid_dim(&g);
            float *params = nrf_alloc(g.n_params * sizeof(float));
            float *dparams = nrf_alloc(g.n_params * sizeof(float));
            float *out = nrf_alloc((size_t)n * dim * sizeof(float));
            if (!params || !dparams || !out) return 1;
            nrf_hashgrid_init_params(&g, params, &rng);
            size_t n8 = g.n_params / 2;
            for (int i = 0; i < n_idx; i++) idx[i] = nrf_rng_below(&rng, (uint32_t)n8);
            job j = {&g, params, dparams, n, x, out};
            for (int k = 0; k < nthreads; k++) {
                omp_set_num_threads(threads[k]);
                double rar = random_access_rate((const double *)params, n8, idx, n_idx, threads[k]);
                double tf = time_it(run_fwd, &j);
                for (size_t i = 0; i < (size_t)n * dim; i++) out[i] = 1e-3f * (float)(i % 7);
                double tb = time_it(run_bwd, &j);
                double sec[2] = {tf, tb};
                const char *name[2] = {"hash_fwd", "hash_bwd"};
                for (int d = 0; d < 2; d++) {
                    double sps = n / sec[d], lps = sps * g.n_levels * 8;
                    printf("{\"kernel\":\"%s\",\"levels\":%d,\"feat\":%d,\"log2_table\":%d,"
                           "\"threads\":%d,\"samples_per_sec\":%.4g,\"lookups_per_sec\":%.4g,"
                           "\"random_access_rate\":%.4g,\"frac\":%.3f,\"ms\":%.3f,"
                           "\"table_mb\":%.2f}\n",
                           name[d], g.n_levels, g.n_feat, g.log2_table, threads[k], sps, lps, rar,
                           lps / rar, sec[d] * 1e3, g.n_params * 4.0 / 1048576.0);
                }
                fflush(stdout);
                double both = n / (tf + tb);
                if (both > best_rate[k]) {
                    best_rate[k] = both;
                    snprintf(best_name[k], sizeof best_name[k],
                             "\"levels\":%d,\"feat\":%d,\"log2_table\":%d", g.n_levels, g.n_feat,
                             g.log2_table);
                }
            }
            nrf_free(params);
            nrf_free(dparams);
            nrf_free(out);
        }
    for (int k = 0; k < nthreads; k++)
        printf("{\"kernel\":\"summary\",\"threads\":%d,\"best_fwd_bwd\":{%s},"
               "\"samples_per_sec\":%.4g}\n",
               threads[k], best_name[k], best_rate[k]);
    nrf_free(x);
    nrf_free(idx);
    return 0;
}
