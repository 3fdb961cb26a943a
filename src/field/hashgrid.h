/* Multiresolution hash encoding (instant-ngp, Mueller et al. 2022), forward and backward.
 *
 * Level l has resolution res[l] = floor(N_min * b^l), b = exp(ln(N_max / N_min) / (L - 1)).
 * A point x in [0,1]^3 (clamped) is looked up at pos = x * res: cell c = floor(pos) clamped to
 * [0, res-1], w = pos - c, and the 8 corners c + {0,1}^3 are blended trilinearly. A corner
 * (i,j,k) of a dense level (one with (res+1)^3 <= 2^T vertices) is entry
 * i + j (res+1) + k (res+1)^2; of a hashed level, entry
 * ((i * 1) ^ (j * 2654435761u) ^ (k * 805459861u)) & (2^T - 1). Entry e of level l holds its
 * F features at params[offset[l] + e F + f]. The output is level-major: out[i][l F + f].
 *
 * Coordinates are clamped to [0,1] (NaN counts as 0). Arithmetic, all float, corner
 * c = i + 2j + 4k: p = x * res; cell (int)p, at most res - 1; w = p - cell; corner weight
 * w_c = wx' * (wy' * wz') with wx' = 1 - wx (i = 0) or wx (i = 1); forward
 * out = ((p0 + p2) + (p4 + p6)) + ((p1 + p3) + (p5 + p7)) with p_c = table_c * w_c; backward
 * d_c = d_c + w_c * g per corner, corners in order, samples in order. Every path (portable C,
 * AVX2, AVX-512) does exactly these operations, no fused multiply-add, so all paths and all
 * thread counts give bit-identical results.
 *
 * Threading (OpenMP): forward splits samples; backward splits levels (a level's table is
 * owned by one thread and accumulated in sample order: deterministic, no atomics). Inside an
 * OpenMP parallel region, or for n < 4096, both run on the calling thread only. No allocation
 * per call, nothing kept between calls.
 * Kernels are picked at run time from nrf_cpu_simd(): AVX-512 (offsets and weights for 16
 * samples per zmm, then per-sample loads of corner x-pairs with software prefetch), AVX2 (the
 * same with ymm), or portable C. See hashgrid.c for the schedule and hashgrid_avx512.c for the
 * kernels. */
#ifndef NRF_FIELD_HASHGRID_H
#define NRF_FIELD_HASHGRID_H

#include "core/rng.h"
#include "core/status.h"

#include <stddef.h>
#include <stdint.h>

#define NRF_HASHGRID_MAX_LEVELS 32
#define NRF_HASHGRID_MIN_LOG2_TABLE 4
#define NRF_HASHGRID_MAX_LOG2_TABLE 26
#define NRF_HASHGRID_MAX_RES (1 << 20)

typedef struct {
    int n_levels, n_feat, log2_table;       /* L, F (1, 2, 4 or 8), T */
    int base_res, finest_res;               /* N_min, N_max */
    double per_level_scale;                 /* b (1 when L == 1) */
    int res[NRF_HASHGRID_MAX_LEVELS];       /* resolution of level l */
    uint32_t size[NRF_HASHGRID_MAX_LEVELS]; /* entries: min(round8((res+1)^3), 2^T) */
    int dense[NRF_HASHGRID_MAX_LEVELS];     /* 1 if directly indexed ((res+1)^3 <= 2^T) */
    size_t offset[NRF_HASHGRID_MAX_LEVELS]; /* float offset of level l's table */
    size_t n_params;                        /* total floats, sum size[l] * F */
} nrf_hashgrid;

/* Validates 1 <= L <= 32, F in {1,2,4,8}, 4 <= T <= 26, 1 <= N_min <= N_max <= 2^20. */
nrf_status nrf_hashgrid_init(nrf_hashgrid *g, int n_levels, int n_feat, int log2_table,
                             int base_res, int finest_res);

/* params[n_params] ~ U(-1e-4, 1e-4), as instant-ngp. */
void nrf_hashgrid_init_params(const nrf_hashgrid *g, float *params, nrf_rng *rng);

static inline int nrf_hashgrid_dim(const nrf_hashgrid *g) {
    return g->n_levels * g->n_feat;
}

/* x [n][3] -> out [n][ld_out] (ld_out >= L F), columns l F + f written. */
void nrf_hashgrid_forward(const nrf_hashgrid *g, const float *params, int n, const float *x,
                          float *out, int ld_out);

/* d_out [n][ld] -> d_params[n_params] += dL/dparams. */
void nrf_hashgrid_backward(const nrf_hashgrid *g, float *d_params, int n, const float *x,
                           const float *d_out, int ld);

/* nrf_hashgrid_backward that skips the samples whose gradient row (its first L F columns) is
 * all zero: when they are at least 15% of the batch, the others are gathered in order into
 * x_tmp [n][3] and d_tmp [n][L F] first. The result is bit-identical (adding a zero changes
 * nothing); samples past their ray's transmittance floor cost no table traffic. Returns the
 * samples that reached the tables. */
int nrf_hashgrid_backward_compact(const nrf_hashgrid *g, float *d_params, int n, const float *x,
                                  const float *d_out, int ld, float *x_tmp, float *d_tmp);
/* dL/dx: d_out [n][ld] (dL/d(encoding)) -> d_x [n][3] (written), the derivative of the
 * trilinear blend of every level (res times the differences of the corner values along each
 * axis); coordinates outside (0, 1), where the clamp holds them, get 0. Samples are split
 * over threads: the result does not depend on their number. For input gradients (camera
 * refinement): not on the default training path. */
void nrf_hashgrid_input_grad(const nrf_hashgrid *g, const float *params, int n, const float *x,
                             const float *d_out, int ld, float *d_x);

/* Scalar references (plain per-sample loops, serial), same arithmetic. For tests. */
void nrf_hashgrid_forward_ref(const nrf_hashgrid *g, const float *params, int n, const float *x,
                              float *out, int ld_out);
void nrf_hashgrid_backward_ref(const nrf_hashgrid *g, float *d_params, int n, const float *x,
                               const float *d_out, int ld);
void nrf_hashgrid_input_grad_ref(const nrf_hashgrid *g, const float *params, int n, const float *x,
                                 const float *d_out, int ld, float *d_x);

/* Schedule knobs, for benchmarks (0 = default; results never depend on them; not thread-safe,
 * set before use). Forward: levels whose table is at most fwd_group_kb KB (default 1024) run
 * together over chunks of fwd_chunk samples (default 8192), each larger one level-major over
 * all samples. Backward: each thread's levels are cut into consecutive groups whose tables
 * total at most bwd_group_kb KB (default: unlimited, one group), a group running over chunks
 * of bwd_chunk samples (default 4096). prefetch: software prefetch on (default) / off. */
typedef struct {
    int fwd_chunk, bwd_chunk, fwd_group_kb, bwd_group_kb, prefetch;
} nrf_hashgrid_tuning;
nrf_hashgrid_tuning nrf_hashgrid_get_tuning(void);
void nrf_hashgrid_set_tuning(const nrf_hashgrid_tuning *t);

/* ---- internal: per-level kernels shared by hashgrid.c and hashgrid_avx512.c ---- */
typedef struct {
    const float *table; /* forward: params + offset; backward: d_params + offset */
    float *dtable;
    int res, dense, log2_feat, prefetch;
    uint32_t stride1, stride2, mask; /* dense: res+1, (res+1)^2; hashed: 2^T - 1 */
} nrf_hashgrid_level;

void nrf_hashgrid_level_setup(const nrf_hashgrid *g, int l, const float *table, float *dtable,
                              int prefetch, nrf_hashgrid_level *lv);
/* Samples [0, n) of x / out / d_out (already offset to the chunk start) for one level. */
void nrf_hashgrid_fwd_level_avx512(const nrf_hashgrid_level *lv, int n, const float *x, float *out,
                                   int ld_out);
void nrf_hashgrid_bwd_level_avx512(const nrf_hashgrid_level *lv, int n, const float *x,
                                   const float *d_out, int ld);
void nrf_hashgrid_fwd_level_avx2(const nrf_hashgrid_level *lv, int n, const float *x, float *out,
                                 int ld_out);
void nrf_hashgrid_bwd_level_avx2(const nrf_hashgrid_level *lv, int n, const float *x,
                                 const float *d_out, int ld);

#endif
