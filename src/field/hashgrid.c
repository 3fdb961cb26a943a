/* Multiresolution hash encoding: layout, references, portable kernels, threading, dispatch.
 *
 * The kernels (here, and the AVX2 / AVX-512 ones in hashgrid_avx512.c) run one level over a
 * run of samples, so that one level's table is the working set while its lookups run (the
 * tables of all levels together are usually far larger than the caches). The schedule
 * (measured on Zen 5, 2^18 samples, L x F = 16 x 2 and 8 x 4, T = 15..19):
 *  - forward: each thread takes a contiguous range of samples. The levels whose table fits
 *    in 1 MB run together over chunks of 8192 samples (the output chunk stays in L2); each
 *    larger level then runs over the whole range (its table stays in L3; 10-20 % faster than
 *    chunking it, at T = 19).
 *  - backward: each thread owns a fixed set of levels (balanced by an estimated cost) and
 *    runs its levels over chunks of 4096 samples (the d_out chunk stays in L2: 1.4x faster
 *    than level by level over all samples, which streams d_out once per level). Every table
 *    entry is accumulated by one thread in sample order: deterministic, no atomics, no
 *    barriers, results independent of the thread count and of the schedule. */
#include "field/hashgrid.h"

/* The documented arithmetic has no fused multiply-add: keep it under -ffp-contract=fast
 * (the GNU-mode default) too, so that every path stays bit-identical. */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#else
#pragma GCC optimize("fp-contract=off")
#endif

#include "core/cpu.h"

#include <math.h>
#include <omp.h>
#include <string.h>

#define P1 2654435761u
#define P2 805459861u

/* Level tables above this many bytes get software prefetch in the SIMD kernels. */
#define PREFETCH_MIN_BYTES (256u << 10)

static nrf_hashgrid_tuning tuning = {0, 0, 0, 0, 1};

enum { DEFAULT_FWD_CHUNK = 8192, DEFAULT_BWD_CHUNK = 4096 };
#define DEFAULT_FWD_BIG (1024.0 * 1024.0) /* forward: tables above this run level-major */
#define DEFAULT_BWD_GROUP 1e30            /* backward: one group */

nrf_hashgrid_tuning nrf_hashgrid_get_tuning(void) {
    return tuning;
}
void nrf_hashgrid_set_tuning(const nrf_hashgrid_tuning *t) {
    tuning = *t;
}

/* ---------------------------------------------------------------- layout --------------- */

nrf_status nrf_hashgrid_init(nrf_hashgrid *g, int n_levels, int n_feat, int log2_table,
                             int base_res, int finest_res) {
    memset(g, 0, sizeof *g);
    if (n_levels < 1 || n_levels > NRF_HASHGRID_MAX_LEVELS)
        return nrf_fail(NRF_ERR_ARG, "hash grid: n_levels %d out of range [1, %d]", n_levels,
                        NRF_HASHGRID_MAX_LEVELS);
    if (n_feat != 1 && n_feat != 2 && n_feat != 4 && n_feat != 8)
        return nrf_fail(NRF_ERR_ARG, "hash grid: n_feat %d must be 1, 2, 4 or 8", n_feat);
    if (log2_table < NRF_HASHGRID_MIN_LOG2_TABLE || log2_table > NRF_HASHGRID_MAX_LOG2_TABLE)
        return nrf_fail(NRF_ERR_ARG, "hash grid: log2_table %d out of range [%d, %d]", log2_table,
                        NRF_HASHGRID_MIN_LOG2_TABLE, NRF_HASHGRID_MAX_LOG2_TABLE);
    if (base_res < 1 || base_res > NRF_HASHGRID_MAX_RES)
        return nrf_fail(NRF_ERR_ARG, "hash grid: base_res %d out of range [1, %d]", base_res,
                        NRF_HASHGRID_MAX_RES);
    if (finest_res < base_res || finest_res > NRF_HASHGRID_MAX_RES)
        return nrf_fail(NRF_ERR_ARG, "hash grid: finest_res %d out of range [base_res %d, %d]",
                        finest_res, base_res, NRF_HASHGRID_MAX_RES);
    g->n_levels = n_levels;
    g->n_feat = n_feat;
    g->log2_table = log2_table;
    g->base_res = base_res;
    g->finest_res = finest_res;
    g->per_level_scale =
        n_levels > 1 ? exp(log((double)finest_res / base_res) / (n_levels - 1)) : 1.0;
    uint64_t tmax = (uint64_t)1 << log2_table;
    size_t off = 0;
    for (int l = 0; l < n_levels; l++) {
        double r = base_res * pow(g->per_level_scale, l);
        /* guard against b^l landing a hair below an integer (N_max itself, typically) */
        int res = (int)floor(r * (1.0 + 1e-12));
        if (res > finest_res) res = finest_res;
        if (res < 1) res = 1;
        uint64_t verts = (uint64_t)(res + 1) * (res + 1) * (res + 1);
        g->res[l] = res;
        g->dense[l] = verts <= tmax;
        uint64_t sz = (verts + 7) & ~(uint64_t)7;
        g->size[l] = (uint32_t)(sz < tmax ? sz : tmax);
        g->offset[l] = off;
        off += (size_t)g->size[l] * n_feat;
    }
    g->n_params = off;
    return NRF_OK;
}

void nrf_hashgrid_init_params(const nrf_hashgrid *g, float *params, nrf_rng *rng) {
    for (size_t i = 0; i < g->n_params; i++) params[i] = (2.0f * nrf_rng_f32(rng) - 1.0f) * 1e-4f;
}

void nrf_hashgrid_level_setup(const nrf_hashgrid *g, int l, const float *table, float *dtable,
                              int prefetch, nrf_hashgrid_level *lv) {
    lv->table = table;
    lv->dtable = dtable;
    lv->res = g->res[l];
    lv->dense = g->dense[l];
    lv->log2_feat = g->n_feat == 1 ? 0 : g->n_feat == 2 ? 1 : g->n_feat == 4 ? 2 : 3;
    lv->stride1 = (uint32_t)(g->res[l] + 1);
    lv->stride2 = lv->stride1 * lv->stride1;
    lv->mask = (uint32_t)((1u << g->log2_table) - 1);
    lv->prefetch = prefetch && (size_t)g->size[l] * g->n_feat * sizeof(float) > PREFETCH_MIN_BYTES;
}

/* ---------------------------------------------------------------- scalar core ---------- */

static inline float clamp01(float v) {
    v = v > 0.0f ? v : 0.0f;
    return v < 1.0f ? v : 1.0f;
}

/* Entry indices (times F) and weights of the 8 corners of one sample, corner c = i + 2j + 4k,
 * weight wx' * (wy' * wz'). */
static inline void corners1(const nrf_hashgrid_level *lv, const float *xp, uint32_t off[8],
                            float w[8]) {
    int c[3];
    float w1[3];
    for (int a = 0; a < 3; a++) {
        float p = clamp01(xp[a]) * (float)lv->res;
        int ci = (int)p;
        if (ci > lv->res - 1) ci = lv->res - 1;
        c[a] = ci;
        w1[a] = p - (float)ci;
    }
    float wx[2] = {1.0f - w1[0], w1[0]}, wy[2] = {1.0f - w1[1], w1[1]};
    float wz[2] = {1.0f - w1[2], w1[2]};
    for (int k = 0; k < 8; k++) {
        uint32_t i = (uint32_t)c[0] + (k & 1), j = (uint32_t)c[1] + ((k >> 1) & 1);
        uint32_t kk = (uint32_t)c[2] + (k >> 2);
        uint32_t e = lv->dense ? i + j * lv->stride1 + kk * lv->stride2
                               : ((i * 1u) ^ (j * P1) ^ (kk * P2)) & lv->mask;
        off[k] = e << lv->log2_feat;
        w[k] = wx[k & 1] * (wy[(k >> 1) & 1] * wz[k >> 2]);
    }
}

/* Forward sum order: ((c0 + c2) + (c4 + c6)) + ((c1 + c3) + (c5 + c7)), the x-pair tree the
 * SIMD kernels use. */
static inline void fwd_level_c(const int F, const nrf_hashgrid_level *lv, int n, const float *x,
                               float *out, ptrdiff_t ld) {
    const float *t = lv->table;
    for (int i = 0; i < n; i++) {
        uint32_t off[8];
        float w[8];
        corners1(lv, x + 3 * (size_t)i, off, w);
        for (int f = 0; f < F; f++) {
            float p[8];
            for (int k = 0; k < 8; k++) p[k] = t[off[k] + f] * w[k];
            out[i * ld + f] = ((p[0] + p[2]) + (p[4] + p[6])) + ((p[1] + p[3]) + (p[5] + p[7]));
        }
    }
}

/* Backward: d = d + w * g per corner, corners in order, samples in order. */
static inline void bwd_level_c(const int F, const nrf_hashgrid_level *lv, int n, const float *x,
                               const float *g, ptrdiff_t ld) {
    float *t = lv->dtable;
    for (int i = 0; i < n; i++) {
        uint32_t off[8];
        float w[8], d[8];
        corners1(lv, x + 3 * (size_t)i, off, w);
        for (int f = 0; f < F; f++) d[f] = g[i * ld + f];
        for (int k = 0; k < 8; k++)
            for (int f = 0; f < F; f++) t[off[k] + f] = t[off[k] + f] + w[k] * d[f];
    }
}

static void fwd_level_scalar(const nrf_hashgrid_level *lv, int n, const float *x, float *out,
                             int ld) {
    switch (lv->log2_feat) {
    case 0:
        fwd_level_c(1, lv, n, x, out, ld);
        break;
    case 1:
        fwd_level_c(2, lv, n, x, out, ld);
        break;
    case 2:
        fwd_level_c(4, lv, n, x, out, ld);
        break;
    default:
        fwd_level_c(8, lv, n, x, out, ld);
        break;
    }
}

static void bwd_level_scalar(const nrf_hashgrid_level *lv, int n, const float *x, const float *g,
                             int ld) {
    switch (lv->log2_feat) {
    case 0:
        bwd_level_c(1, lv, n, x, g, ld);
        break;
    case 1:
        bwd_level_c(2, lv, n, x, g, ld);
        break;
    case 2:
        bwd_level_c(4, lv, n, x, g, ld);
        break;
    default:
        bwd_level_c(8, lv, n, x, g, ld);
        break;
    }
}

/* ---------------------------------------------------------------- references ----------- */

void nrf_hashgrid_forward_ref(const nrf_hashgrid *g, const float *params, int n, const float *x,
                              float *out, int ld_out) {
    for (int i = 0; i < n; i++)
        for (int l = 0; l < g->n_levels; l++) {
            nrf_hashgrid_level lv;
            nrf_hashgrid_level_setup(g, l, params + g->offset[l], NULL, 0, &lv);
            fwd_level_scalar(&lv, 1, x + 3 * (size_t)i, out + (size_t)i * ld_out + l * g->n_feat,
                             ld_out);
        }
}

void nrf_hashgrid_backward_ref(const nrf_hashgrid *g, float *d_params, int n, const float *x,
                               const float *d_out, int ld) {
    for (int i = 0; i < n; i++)
        for (int l = 0; l < g->n_levels; l++) {
            nrf_hashgrid_level lv;
            nrf_hashgrid_level_setup(g, l, NULL, d_params + g->offset[l], 0, &lv);
            bwd_level_scalar(&lv, 1, x + 3 * (size_t)i, d_out + (size_t)i * ld + l * g->n_feat, ld);
        }
}

/* ---------------------------------------------------------------- drivers -------------- */

typedef void (*fwd_fn)(const nrf_hashgrid_level *, int, const float *, float *, int);
typedef void (*bwd_fn)(const nrf_hashgrid_level *, int, const float *, const float *, int);

/* Threads for n samples: 1 inside a parallel region or for small batches. */
static int n_threads(int n) {
    if (omp_in_parallel()) return 1;
    int t = omp_get_max_threads();
    int by_work = n / 2048;
    if (t > by_work) t = by_work;
    return t < 1 ? 1 : t;
}

static double table_bytes(const nrf_hashgrid *g, int l) {
    return (double)g->size[l] * g->n_feat * sizeof(float);
}

/* Cuts the level list lev[0..nl) into consecutive groups whose tables total at most budget
 * bytes (a level larger than the budget is a group of its own); group q is
 * lev[start[q] .. start[q + 1]). Returns the number of groups. */
static int level_groups(const nrf_hashgrid *g, const int *lev, int nl, double budget, int *start) {
    int ng = 0;
    double acc = 0;
    for (int q = 0; q < nl; q++) {
        double b = table_bytes(g, lev[q]);
        if (q == 0 || acc + b > budget) {
            start[ng++] = q;
            acc = 0;
        }
        acc += b;
    }
    start[ng] = nl;
    return ng;
}

void nrf_hashgrid_forward(const nrf_hashgrid *g, const float *params, int n, const float *x,
                          float *out, int ld_out) {
    if (n <= 0) return;
    nrf_simd_level simd = nrf_cpu_simd();
    fwd_fn fn = simd >= NRF_SIMD_AVX512 ? nrf_hashgrid_fwd_level_avx512
                : simd >= NRF_SIMD_AVX2 ? nrf_hashgrid_fwd_level_avx2
                                        : fwd_level_scalar;
    nrf_hashgrid_level lv[NRF_HASHGRID_MAX_LEVELS];
    /* small tables first, all together chunk by chunk (the output chunk stays in L2); then
     * each big table level-major over all samples (its table stays in L3) */
    double big = tuning.fwd_group_kb > 0 ? tuning.fwd_group_kb * 1024.0 : DEFAULT_FWD_BIG;
    int lev[NRF_HASHGRID_MAX_LEVELS], n_small = 0, nl = 0;
    for (int l = 0; l < g->n_levels; l++) {
        nrf_hashgrid_level_setup(g, l, params + g->offset[l], NULL, tuning.prefetch, &lv[l]);
        if (table_bytes(g, l) <= big) lev[nl++] = l;
    }
    n_small = nl;
    for (int l = 0; l < g->n_levels; l++)
        if (table_bytes(g, l) > big) lev[nl++] = l;
    int chunk = tuning.fwd_chunk > 0 ? tuning.fwd_chunk : DEFAULT_FWD_CHUNK;
    int nt = n_threads(n);
#pragma omp parallel num_threads(nt) if (nt > 1)
    {
        int t = omp_get_thread_num(), T = omp_get_num_threads();
        /* contiguous sample ranges, multiples of 16 so the SIMD blocks stay whole */
        long long per = (((long long)n + T - 1) / T + 15) & ~15LL;
        int i0 = (int)(t * per < n ? t * per : n), i1 = (int)(i0 + per < n ? i0 + per : n);
        for (int c0 = i0; c0 < i1 && n_small > 0; c0 += chunk) {
            int m = i1 - c0 < chunk ? i1 - c0 : chunk;
            for (int k = 0; k < n_small; k++)
                fn(&lv[lev[k]], m, x + 3 * (size_t)c0,
                   out + (size_t)c0 * ld_out + lev[k] * g->n_feat, ld_out);
        }
        for (int k = n_small; k < nl; k++)
            if (i1 > i0)
                fn(&lv[lev[k]], i1 - i0, x + 3 * (size_t)i0,
                   out + (size_t)i0 * ld_out + lev[k] * g->n_feat, ld_out);
    }
}

/* Estimated relative cost of a backward level pass (measured at 2^18 samples: a table that
 * stays in L2 ~1, 1 MB ~1.7, 4 MB ~2.7). */
static double level_cost(const nrf_hashgrid *g, int l) {
    double bytes = table_bytes(g, l);
    if (bytes <= 256e3) return 1.0;
    if (bytes <= 1.1e6) return 1.7;
    return 2.7;
}

/* Levels of thread t of T, ascending: greedy costliest-first onto the least loaded thread. */
static int owned_levels(const nrf_hashgrid *g, int t, int T, int *lev) {
    double load[64] = {0};
    int owner[NRF_HASHGRID_MAX_LEVELS], cnt = 0;
    for (int l = g->n_levels - 1; l >= 0; l--) {
        int best = 0;
        for (int u = 1; u < T; u++)
            if (load[u] < load[best]) best = u;
        load[best] += level_cost(g, l);
        owner[l] = best;
    }
    for (int l = 0; l < g->n_levels; l++)
        if (owner[l] == t) lev[cnt++] = l;
    return cnt;
}

void nrf_hashgrid_backward(const nrf_hashgrid *g, float *d_params, int n, const float *x,
                           const float *d_out, int ld) {
    if (n <= 0) return;
    nrf_simd_level simd = nrf_cpu_simd();
    bwd_fn fn = simd >= NRF_SIMD_AVX512 ? nrf_hashgrid_bwd_level_avx512
                : simd >= NRF_SIMD_AVX2 ? nrf_hashgrid_bwd_level_avx2
                                        : bwd_level_scalar;
    nrf_hashgrid_level lv[NRF_HASHGRID_MAX_LEVELS];
    for (int l = 0; l < g->n_levels; l++)
        nrf_hashgrid_level_setup(g, l, NULL, d_params + g->offset[l], tuning.prefetch, &lv[l]);
    int chunk = tuning.bwd_chunk > 0 ? tuning.bwd_chunk : DEFAULT_BWD_CHUNK;
    double budget = tuning.bwd_group_kb > 0 ? tuning.bwd_group_kb * 1024.0 : DEFAULT_BWD_GROUP;
    int nt = n_threads(n);
    if (nt > g->n_levels) nt = g->n_levels;
    if (nt > 64) nt = 64;
#pragma omp parallel num_threads(nt) if (nt > 1)
    {
        int t = omp_get_thread_num(), T = omp_get_num_threads();
        int lev[NRF_HASHGRID_MAX_LEVELS], start[NRF_HASHGRID_MAX_LEVELS + 1];
        int nl = owned_levels(g, t, T, lev);
        int ng = level_groups(g, lev, nl, budget, start);
        /* each level in sample order by its one owner: deterministic */
        for (int q = 0; q < ng; q++)
            for (int c0 = 0; c0 < n; c0 += chunk) {
                int m = n - c0 < chunk ? n - c0 : chunk;
                for (int k = start[q]; k < start[q + 1]; k++) {
                    int l = lev[k];
                    fn(&lv[l], m, x + 3 * (size_t)c0, d_out + (size_t)c0 * ld + l * g->n_feat, ld);
                }
            }
    }
}

int nrf_hashgrid_backward_compact(const nrf_hashgrid *g, float *d_params, int n, const float *x,
                                  const float *d_out, int ld, float *x_tmp, float *d_tmp) {
    if (n <= 0) return 0;
    int w = g->n_levels * g->n_feat;
    enum { MAXT = 64 };
    int nt = omp_in_parallel() ? 1 : omp_get_max_threads();
    if (nt > MAXT) nt = MAXT;
    int cnt[MAXT + 1] = {0};
    /* pass 1: nonzero rows per thread's contiguous range */
#pragma omp parallel num_threads(nt) if (nt > 1 && n >= 8192)
    {
        int t = omp_get_thread_num(), T = omp_get_num_threads();
        int a = (int)((long long)n * t / T), b = (int)((long long)n * (t + 1) / T), c = 0;
        for (int i = a; i < b; i++) {
            const float *r = d_out + (size_t)i * ld;
            int nz = 0;
            for (int k = 0; k < w; k++) nz |= r[k] != 0.0f;
            c += nz;
        }
        cnt[t + 1] = c;
        if (t == 0 && T < nt)
            for (int q = T; q < nt; q++) cnt[q + 1] = 0;
    }
    int total = 0;
    for (int t = 0; t < nt; t++) total += cnt[t + 1], cnt[t + 1] = total;
    if (total == 0) return 0;
    if (total > (int)(0.85 * n)) {
        nrf_hashgrid_backward(g, d_params, n, x, d_out, ld);
        return n;
    }
    /* pass 2: gather, each thread into its own slice, in order */
#pragma omp parallel num_threads(nt) if (nt > 1 && n >= 8192)
    {
        int t = omp_get_thread_num(), T = omp_get_num_threads();
        int a = (int)((long long)n * t / T), b = (int)((long long)n * (t + 1) / T);
        int o = cnt[t];
        for (int i = a; i < b; i++) {
            const float *r = d_out + (size_t)i * ld;
            int nz = 0;
            for (int k = 0; k < w; k++) nz |= r[k] != 0.0f;
            if (!nz) continue;
            memcpy(x_tmp + 3 * (size_t)o, x + 3 * (size_t)i, sizeof(float) * 3);
            memcpy(d_tmp + (size_t)o * w, r, sizeof(float) * (size_t)w);
            o++;
        }
    }
    nrf_hashgrid_backward(g, d_params, total, x_tmp, d_tmp, w);
    return total;
}

/* ---------------------------------------------------------------- input gradient ------ */

/* acc[3] += dL/dx of one level at one sample: with s_c = sum_f g_f table_c,f per corner,
 * dL/dx = res (sum over the x-pairs of (s_hi - s_lo) wy' wz'), and the same for y and z; a
 * coordinate clamped to the cube's faces (outside (0, 1)) has no gradient. */
static inline void igrad_level(const int F, const nrf_hashgrid_level *lv, const float *xp,
                               const float *g, float acc[3]) {
    uint32_t off[8];
    float w[8], s[8];
    corners1(lv, xp, off, w);
    const float *t = lv->table;
    for (int k = 0; k < 8; k++) {
        float a = 0.0f;
        for (int f = 0; f < F; f++) a += g[f] * t[off[k] + f];
        s[k] = a;
    }
    float w1[3];
    for (int a = 0; a < 3; a++) {
        float p = clamp01(xp[a]) * (float)lv->res;
        int ci = (int)p;
        if (ci > lv->res - 1) ci = lv->res - 1;
        w1[a] = p - (float)ci;
    }
    float wx[2] = {1.0f - w1[0], w1[0]}, wy[2] = {1.0f - w1[1], w1[1]};
    float wz[2] = {1.0f - w1[2], w1[2]};
    float dx = 0, dy = 0, dz = 0;
    for (int k = 0; k < 8; k += 2) /* x pairs: corners k, k + 1 */
        dx += (s[k + 1] - s[k]) * (wy[(k >> 1) & 1] * wz[k >> 2]);
    for (int k = 0; k < 8; k++)
        if (!(k & 2)) dy += (s[k + 2] - s[k]) * (wx[k & 1] * wz[k >> 2]);
    for (int k = 0; k < 4; k++) dz += (s[k + 4] - s[k]) * (wx[k & 1] * wy[(k >> 1) & 1]);
    float r = (float)lv->res;
    float d[3] = {dx * r, dy * r, dz * r};
    for (int a = 0; a < 3; a++)
        if (xp[a] > 0.0f && xp[a] < 1.0f) acc[a] += d[a];
}

/* One sample over every level, levels in order. */
static void igrad_sample(const nrf_hashgrid *g, const nrf_hashgrid_level *lv, const float *xp,
                         const float *d_out, float *d_x) {
    float acc[3] = {0, 0, 0};
    for (int l = 0; l < g->n_levels; l++) {
        const float *gl = d_out + l * g->n_feat;
        switch (lv[l].log2_feat) {
        case 0:
            igrad_level(1, &lv[l], xp, gl, acc);
            break;
        case 1:
            igrad_level(2, &lv[l], xp, gl, acc);
            break;
        case 2:
            igrad_level(4, &lv[l], xp, gl, acc);
            break;
        default:
            igrad_level(8, &lv[l], xp, gl, acc);
            break;
        }
    }
    d_x[0] = acc[0], d_x[1] = acc[1], d_x[2] = acc[2];
}

void nrf_hashgrid_input_grad_ref(const nrf_hashgrid *g, const float *params, int n, const float *x,
                                 const float *d_out, int ld, float *d_x) {
    nrf_hashgrid_level lv[NRF_HASHGRID_MAX_LEVELS];
    for (int l = 0; l < g->n_levels; l++)
        nrf_hashgrid_level_setup(g, l, params + g->offset[l], NULL, 0, &lv[l]);
    for (int i = 0; i < n; i++)
        igrad_sample(g, lv, x + 3 * (size_t)i, d_out + (size_t)i * ld, d_x + 3 * (size_t)i);
}

void nrf_hashgrid_input_grad(const nrf_hashgrid *g, const float *params, int n, const float *x,
                             const float *d_out, int ld, float *d_x) {
    if (n <= 0) return;
    nrf_hashgrid_level lv[NRF_HASHGRID_MAX_LEVELS];
    for (int l = 0; l < g->n_levels; l++)
        nrf_hashgrid_level_setup(g, l, params + g->offset[l], NULL, 0, &lv[l]);
    int nt = n_threads(n);
    /* samples are independent: any split gives the same bits */
#pragma omp parallel for schedule(static) num_threads(nt) if (nt > 1)
    for (int i = 0; i < n; i++)
        igrad_sample(g, lv, x + 3 * (size_t)i, d_out + (size_t)i * ld, d_x + 3 * (size_t)i);
}
