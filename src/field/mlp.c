/* Dense layers on row-major batches.
 *
 * Two paths:
 *  - GEMM path (nrf_dense_forward_gemm / nrf_dense_backward_gemm): nrf_sgemm, then separate
 *    passes for bias + activation, the activation derivative and the bias column sums. Used for
 *    K > 128 or M > 128 (the vanilla field's 256-wide layers) and at the AVX2 level (whose gemm
 *    kernels beat the portable small-shape code).
 *  - Small-shape path (K <= 128 and M <= 128: the instant-ngp MLPs, run on 2^18..2^19 rows).
 *    Fused per block of rows, W read in place (row-major; it sits in L1):
 *      forward:  register-tiled micro-kernel (MR rows x NV zmm of outputs, X broadcast), bias
 *                and activation applied on the store. Narrow outputs (the rgb head, M = 3):
 *                per output column, 16 rows' dot products along K, summed by a transpose tree.
 *      backward: per sub-block of BWD_SUB rows (L2-resident): activation derivative written
 *                back into dY + db column sums, then dX = dY W^T (the forward kernel on a
 *                transposed copy of W, made once per call), then dW += X^T dY into a per-chunk
 *                partial (register tiles along M, or along K for narrow M). The partials (fixed
 *                chunks of BWD_CHUNK rows) are added in chunk order, so dW and db are
 *                bit-identical for any thread count.
 *    The streamed operands (X, dY, Y) are software-prefetched a few dozen rows ahead: these
 *    layers are as much memory- as compute-bound, and the hardware prefetchers alone leave the
 *    DRAM reads mostly serialised with the arithmetic.
 *    Each SIMD kernel has a plain-C twin (NRF_SIMD=scalar, CPUs without AVX2); they agree to
 *    float rounding, not bit for bit.
 * Both paths run on omp_get_max_threads() threads from serial code and on the calling thread
 * alone inside a parallel region. Scratch (transposed W, partial sums) is per calling thread,
 * grown on demand and kept, so steady-state calls allocate nothing. */
#include "field/mlp.h"

#include "core/cpu.h"
#include "core/exp512.h"
#include "core/mem.h"
#include "field/gemm.h"

#include <immintrin.h>
#include <math.h>
#include <omp.h>
#include <stdint.h>
#include <string.h>

#define SMALL_MAX 128  /* small path: K <= SMALL_MAX and M <= SMALL_MAX */
#define FWD_BLOCK 192  /* forward rows per work unit (a multiple of every row tile) */
#define BWD_CHUNK 4096 /* backward rows per dW/db partial: fixes the summation order */
#define BWD_SUB 128    /* backward rows per fused sub-block (its dY, X, dX rows stay in L2) */
/* Software prefetch distances (rows ahead) for the streamed operands (measured on Zen 5: up to
 * 1.7x on the memory-bound layers, e.g. the 64 -> 16 and 64 -> 3 forwards). */
#define FWD_PF_TILE 24   /* forward tile kernel, X rows */
#define FWD_PF_NARROW 32 /* forward narrow kernel, X rows */
#define BWD_PF 32        /* backward: dY and Y rows (activation pass), X rows (dW pass) */

/* ================================================================ GEMM path ========== */

void nrf_dense_forward_gemm(float *Y, int ldy, const float *X, int ldx, const float *W,
                            const float *b, int n, int k, int m, nrf_act act) {
    /* X [n][k] . W [k][m] + b -> Y [n][m] */
    nrf_sgemm(0, 0, n, m, k, 1.0f, X, ldx, W, m, 0.0f, Y, ldy);
#pragma omp parallel for schedule(static) if (n >= 2048)
    for (int i = 0; i < n; i++) {
        float *y = Y + (size_t)i * ldy;
        if (act == NRF_ACT_RELU)
            for (int j = 0; j < m; j++) {
                float v = y[j] + b[j];
                y[j] = v > 0.0f ? v : 0.0f;
            }
        else if (act == NRF_ACT_SIGMOID)
            for (int j = 0; j < m; j++) y[j] = 1.0f / (1.0f + expf(-(y[j] + b[j])));
        else
            for (int j = 0; j < m; j++) y[j] += b[j];
    }
}

/* db[j] += sum_i dY[i][j], summed in fixed row blocks so the result is thread-count independent. */
static void colsum_add(float *db, const float *dY, int ld, int n, int m) {
    enum { JB = 16 };
    int nb = (m + JB - 1) / JB;
#pragma omp parallel for schedule(static) if (n >= 2048)
    for (int bj = 0; bj < nb; bj++) {
        int j0 = bj * JB, j1 = j0 + JB < m ? j0 + JB : m;
        float acc[JB];
        memset(acc, 0, sizeof acc);
        for (int i = 0; i < n; i++) {
            const float *r = dY + (size_t)i * ld;
            for (int j = j0; j < j1; j++) acc[j - j0] += r[j];
        }
        for (int j = j0; j < j1; j++) db[j] += acc[j - j0];
    }
}

void nrf_dense_backward_gemm(float *dX, int lddx, int k_dx, float *dW, float *db, float *dY,
                             int lddy, const float *Y, int ldy, const float *X, int ldx,
                             const float *W, int n, int k, int m, nrf_act act) {
    /* dY [n][m] (post-act grad) -> pre-act grad; dW [k][m] += X^T dY; dX [n][k_dx] = dY W^T */
    if (act != NRF_ACT_NONE) {
#pragma omp parallel for schedule(static) if (n >= 2048)
        for (int i = 0; i < n; i++) {
            float *g = dY + (size_t)i * lddy;
            const float *y = Y + (size_t)i * ldy;
            if (act == NRF_ACT_RELU)
                for (int j = 0; j < m; j++) g[j] = y[j] > 0.0f ? g[j] : 0.0f;
            else
                for (int j = 0; j < m; j++) g[j] *= y[j] * (1.0f - y[j]);
        }
    }
    nrf_sgemm(1, 0, k, m, n, 1.0f, X, ldx, dY, lddy, 1.0f, dW, m);
    colsum_add(db, dY, lddy, n, m);
    if (dX) nrf_sgemm(0, 1, n, k_dx, m, 1.0f, dY, lddy, W, m, 0.0f, dX, lddx);
}

/* ================================================================ scratch ============ */

enum { TL_WT = 0, TL_PART = 1, TL_SLOTS = 2 };
static _Thread_local nrf_scratch tl_buf[TL_SLOTS];

/* The calling thread's scratch slot, at least n floats (contents undefined); NULL on OOM. */
static float *tl_get(int slot, size_t n) {
    return nrf_scratch_reserve(&tl_buf[slot], n);
}

void nrf_dense_release_buffers(void) {
    for (int i = 0; i < TL_SLOTS; i++) nrf_scratch_release(&tl_buf[i]);
}

/* out [cols][rows] = in [rows][cols] (ld ldi) */
static void transpose(float *out, const float *in, int ldi, int rows, int cols) {
    for (int r = 0; r < rows; r++)
        for (int c = 0; c < cols; c++) out[(size_t)c * rows + r] = in[(size_t)r * ldi + c];
}

/* ================================================================ shape decisions ==== */

/* Forward of an [n][K] x [K][M] product: the 16-row dot-product kernel (needs W^T) rather
 * than the register tile, when M is narrow enough that the tile's lanes would mostly idle.
 * Rough instruction counts per row: tile ~ 2K (broadcast + fma per k), narrow ~ M per-column
 * dot products over ceil(K/16) vectors plus the reduction tree and the scattered stores. */
static int fwd_narrow_better(int K, int M) {
    if (M >= 16) return 0;
    int nkv = (K + 15) / 16;
    return 16 * M * (2 * nkv + 2) + 45 * M < 16 * 2 * K;
}

/* dW layout for the AVX-512 kernel: vectors along M (P[k][j], "a": broadcasts from X rows) or
 * along K (P[j][k], "b": broadcasts from dY rows, X rows loaded whole), whichever gives the wider
 * register tile (up to 4 vectors); "a" on a tie. With M = 16 or 3 and K = 64, "b" also reads X
 * rows front to back, which the hardware prefetchers follow far better than "a"'s strided passes.
 */
static int dw_transposed(int K, int M) {
    int nv_a = (M + 15) / 16, nv_b = (K + 15) / 16;
    return (nv_b < 4 ? nv_b : 4) > (nv_a < 4 ? nv_a : 4);
}

/* ================================================================ scalar kernels ===== */

static inline float act_scalar(float v, nrf_act act) {
    if (act == NRF_ACT_RELU) return v > 0.0f ? v : 0.0f;
    if (act == NRF_ACT_SIGMOID) return 1.0f / (1.0f + expf(-v));
    return v;
}

/* y [rows][M] (ldy) = act(a [rows][K] (lda) . b [K][M] (ldb) + bias) (bias may be NULL) */
static void fwd_rows_scalar(int rows, int K, int M, const float *a, ptrdiff_t lda, const float *b,
                            ptrdiff_t ldb, const float *bias, nrf_act act, float *y,
                            ptrdiff_t ldy) {
    float acc[SMALL_MAX];
    for (int r = 0; r < rows; r++) {
        const float *ar = a + r * lda;
        for (int j = 0; j < M; j++) acc[j] = 0.0f;
        for (int k = 0; k < K; k++) {
            float av = ar[k];
            const float *bk = b + k * ldb;
            for (int j = 0; j < M; j++) acc[j] += av * bk[j];
        }
        float *yr = y + r * ldy;
        for (int j = 0; j < M; j++) yr[j] = act_scalar(acc[j] + (bias ? bias[j] : 0.0f), act);
    }
}

/* g [rows][M] (dL/dy) -> dL/d(pre-activation) in place, using y; db [M] += column sums */
static void act_db_scalar(int rows, int M, float *g, ptrdiff_t ldg, const float *y, ptrdiff_t ldy,
                          nrf_act act, float *db) {
    for (int r = 0; r < rows; r++) {
        float *gr = g + r * ldg;
        const float *yr = y + r * ldy;
        if (act == NRF_ACT_RELU)
            for (int j = 0; j < M; j++) gr[j] = yr[j] > 0.0f ? gr[j] : 0.0f;
        else if (act == NRF_ACT_SIGMOID)
            for (int j = 0; j < M; j++) gr[j] *= yr[j] * (1.0f - yr[j]);
        for (int j = 0; j < M; j++) db[j] += gr[j];
    }
}

/* p [KB][MV] (ldp) += sum_r bs[r][i] * vs[r][v] */
static void dw_scalar(int rows, int KB, int MV, const float *bs, ptrdiff_t ldb, const float *vs,
                      ptrdiff_t ldv, float *p, ptrdiff_t ldp) {
    for (int r = 0; r < rows; r++) {
        const float *br = bs + r * ldb, *vr = vs + r * ldv;
        for (int i = 0; i < KB; i++) {
            float bv = br[i];
            float *pi = p + i * ldp;
            for (int v = 0; v < MV; v++) pi[v] += bv * vr[v];
        }
    }
}

/* ================================================================ AVX-512 kernels ==== */

#define T512 __attribute__((target("avx512f,avx512bw,avx512vl,avx512dq,fma")))
#define INLINE static inline __attribute__((always_inline))

/* The address `floats` floats past p, for prefetching: it may lie past the end of p's array
 * (prefetches never fault), so it is formed without pointer arithmetic. */
INLINE const char *ahead(const float *p, ptrdiff_t floats) {
    return (const char *)((uintptr_t)p + (uintptr_t)(floats * (ptrdiff_t)sizeof(float)));
}

INLINE T512 __mmask16 tail_mask(int w) {
    return w >= 16 ? (__mmask16)0xFFFF : (__mmask16)((1u << (w > 0 ? w : 0)) - 1);
}

INLINE T512 __m512 act512(__m512 v, nrf_act act) {
    if (act == NRF_ACT_RELU) return _mm512_max_ps(v, _mm512_setzero_ps());
    if (act == NRF_ACT_SIGMOID) {
        __m512 one = _mm512_set1_ps(1.0f);
        __m512 e = nrf_exp512(_mm512_sub_ps(_mm512_setzero_ps(), v));
        return _mm512_div_ps(one, _mm512_add_ps(one, e));
    }
    return v;
}

/* One tile of the forward product: rows i < mr (rows past mr alias the last one and are not
 * stored), columns of NV vectors (the last masked by lm):
 *   y[i][j] = act(sum_k a[i][k] * b[k][j] + bias[j]),  fma chain in ascending k.
 * Meanwhile prefetches npf (<= K) cache lines from pf, one per k step. */
INLINE T512 void fwd_tile(const int NV, const int MR, int mr, int K, const float *a, ptrdiff_t lda,
                          const float *b, ptrdiff_t ldb, __mmask16 lm, const float *bias,
                          nrf_act act, float *y, ptrdiff_t ldy, const char *pf, int npf) {
    /* acc[i * NV + j]; at most 24 accumulators (a fixed-size array the compiler keeps in
     * registers once the loops over the constant NV and MR are unrolled) */
    if (K < 1) __builtin_unreachable(); /* (keeps acc in registers) K = 0 is handled by callers */
    __m512 acc[24];
    const float *ar[8];
#pragma GCC unroll 8
    for (int i = 0; i < MR; i++) {
        ar[i] = a + (i < mr ? i : mr - 1) * lda;
#pragma GCC unroll 4
        for (int j = 0; j < NV; j++) acc[i * NV + j] = _mm512_setzero_ps();
    }
    /* k steps; the first npf of them also prefetch a line each (two loops, so the common one
     * carries no prefetch bookkeeping) */
#define FWD_KSTEP(k)                                                                               \
    do {                                                                                           \
        const float *bk = b + (k)*ldb;                                                             \
        __m512 bv[4];                                                                              \
        _Pragma("GCC unroll 4") for (int j = 0; j < NV - 1; j++) bv[j] =                           \
            _mm512_loadu_ps(bk + 16 * j);                                                          \
        bv[NV - 1] = _mm512_maskz_loadu_ps(lm, bk + 16 * (NV - 1));                                \
        _Pragma("GCC unroll 8") for (int i = 0; i < MR; i++) {                                     \
            __m512 av = _mm512_set1_ps(ar[i][k]);                                                  \
            _Pragma("GCC unroll 4") for (int j = 0; j < NV; j++) acc[i * NV + j] =                 \
                _mm512_fmadd_ps(av, bv[j], acc[i * NV + j]);                                       \
        }                                                                                          \
    } while (0)
    int kp = npf < K ? npf : K, k = 0;
    for (; k < kp; k++) {
        _mm_prefetch(pf + 64 * k, _MM_HINT_T0);
        FWD_KSTEP(k);
    }
#pragma GCC unroll 2
    for (; k < K; k++) FWD_KSTEP(k);
#undef FWD_KSTEP
    __m512 bb[4];
#pragma GCC unroll 4
    for (int j = 0; j < NV; j++)
        bb[j] = bias ? _mm512_maskz_loadu_ps(j < NV - 1 ? (__mmask16)0xFFFF : lm, bias + 16 * j)
                     : _mm512_setzero_ps();
#pragma GCC unroll 8
    for (int i = 0; i < MR; i++) {
        if (i >= mr) break;
        float *yr = y + i * ldy;
#pragma GCC unroll 4
        for (int j = 0; j < NV; j++) {
            __m512 v = act512(_mm512_add_ps(acc[i * NV + j], bb[j]), act);
            if (j < NV - 1)
                _mm512_storeu_ps(yr + 16 * j, v);
            else
                _mm512_mask_storeu_ps(yr + 16 * (NV - 1), lm, v);
        }
    }
}

/* One tile of a sum over rows: p[i][v] += sum_r bs[r][i] * vs[r][v] for i < mi (tile rows
 * past mi alias the last one, not stored), v over NV vectors (the last masked by lm); one fma
 * chain per element, in ascending r. */
INLINE T512 void dw_tile(const int NV, const int MR, int mi, int rows, const float *bs,
                         ptrdiff_t ldb, const float *vs, ptrdiff_t ldv, __mmask16 lm, float *p,
                         ptrdiff_t ldp) {
    if (rows < 1) __builtin_unreachable();
    __m512 acc[24]; /* acc[i * NV + j], as in fwd_tile */
    int off[8];
#pragma GCC unroll 8
    for (int i = 0; i < MR; i++) {
        off[i] = i < mi ? i : mi - 1;
        const float *pi = p + off[i] * ldp;
#pragma GCC unroll 4
        for (int j = 0; j < NV - 1; j++) acc[i * NV + j] = _mm512_loadu_ps(pi + 16 * j);
        acc[i * NV + NV - 1] = _mm512_maskz_loadu_ps(lm, pi + 16 * (NV - 1));
    }
#pragma GCC unroll 2
    for (int r = 0; r < rows; r++) {
        const float *vr = vs + r * ldv, *br = bs + r * ldb;
        __m512 vv[4];
#pragma GCC unroll 4
        for (int j = 0; j < NV - 1; j++) vv[j] = _mm512_loadu_ps(vr + 16 * j);
        vv[NV - 1] = _mm512_maskz_loadu_ps(lm, vr + 16 * (NV - 1));
#pragma GCC unroll 8
        for (int i = 0; i < MR; i++) {
            __m512 bv = _mm512_set1_ps(br[off[i]]);
#pragma GCC unroll 4
            for (int j = 0; j < NV; j++)
                acc[i * NV + j] = _mm512_fmadd_ps(bv, vv[j], acc[i * NV + j]);
        }
    }
#pragma GCC unroll 8
    for (int i = 0; i < MR; i++) {
        if (i >= mi) break;
        float *pi = p + i * ldp;
#pragma GCC unroll 4
        for (int j = 0; j < NV - 1; j++) _mm512_storeu_ps(pi + 16 * j, acc[i * NV + j]);
        _mm512_mask_storeu_ps(pi + 16 * (NV - 1), lm, acc[i * NV + NV - 1]);
    }
}

/* Tile shapes: NV vectors x MR rows (at most 24 accumulators and 8 row pointers), plus a
 * half-height variant for the tails. */
#define MR_4 6
#define MR_3 8
#define MR_2 8
#define MR_1 8

#define INST(NV, MR, SFX)                                                                          \
    static T512 void fwd_k##NV##SFX(int mr, int K, const float *a, ptrdiff_t lda, const float *b,  \
                                    ptrdiff_t ldb, __mmask16 lm, const float *bias, nrf_act act,   \
                                    float *y, ptrdiff_t ldy, const char *pf, int npf) {            \
        fwd_tile(NV, MR, mr, K, a, lda, b, ldb, lm, bias, act, y, ldy, pf, npf);                   \
    }                                                                                              \
    static T512 void dw_k##NV##SFX(int mi, int rows, const float *bs, ptrdiff_t ldb,               \
                                   const float *vs, ptrdiff_t ldv, __mmask16 lm, float *p,         \
                                   ptrdiff_t ldp) {                                                \
        dw_tile(NV, MR, mi, rows, bs, ldb, vs, ldv, lm, p, ldp);                                   \
    }
INST(4, MR_4, )
INST(4, MR_4 / 2, h)
INST(3, MR_3, )
INST(3, MR_3 / 2, h)
INST(2, MR_2, )
INST(2, MR_2 / 2, h)
INST(1, MR_1, )
INST(1, MR_1 / 2, h)
#undef INST

/* Lane i of the result = horizontal sum of v[i] (a fixed tree: halves, quarters, pairs). */
INLINE T512 __m512 reduce16(__m512 v[16]) {
    __m512 w[8], x[4], y[2];
    for (int i = 0; i < 8; i++)
        w[i] = _mm512_add_ps(_mm512_shuffle_f32x4(v[i], v[i + 8], 0x44),
                             _mm512_shuffle_f32x4(v[i], v[i + 8], 0xEE));
    for (int i = 0; i < 4; i++)
        x[i] = _mm512_add_ps(_mm512_shuffle_f32x4(w[i], w[i + 4], 0x88),
                             _mm512_shuffle_f32x4(w[i], w[i + 4], 0xDD));
    for (int i = 0; i < 2; i++) {
        __m512d a = _mm512_castps_pd(x[i]), b = _mm512_castps_pd(x[i + 2]);
        y[i] = _mm512_add_ps(_mm512_castpd_ps(_mm512_unpacklo_pd(a, b)),
                             _mm512_castpd_ps(_mm512_unpackhi_pd(a, b)));
    }
    __m512 z = _mm512_add_ps(_mm512_shuffle_ps(y[0], y[1], _MM_SHUFFLE(2, 0, 2, 0)),
                             _mm512_shuffle_ps(y[0], y[1], _MM_SHUFFLE(3, 1, 3, 1)));
    /* z holds v[0], v[2], v[1], v[3], v[8], v[10], v[9], v[11], v[4], ... : undo that order */
    const __m512i perm = _mm512_setr_epi32(0, 2, 1, 3, 8, 10, 9, 11, 4, 6, 5, 7, 12, 14, 13, 15);
    return _mm512_permutexvar_ps(perm, z);
}

/* Narrow forward (M < 16) on up to 16 rows: y[i][c] = act(a[i] . bt[c] + bias[c]), each row's
 * dot product accumulated lane-wise along K (lane l: k = l mod 16) then summed by reduce16. */
static T512 void fwd_narrow16(int rows, int K, int M, const float *a, ptrdiff_t lda,
                              const float *bt, ptrdiff_t ldbt, const float *bias, nrf_act act,
                              float *y, ptrdiff_t ldy) {
    const float *ar[16];
    for (int i = 0; i < 16; i++) ar[i] = a + (i < rows ? i : rows - 1) * lda;
    int nfull = K / 16;
    __mmask16 km = tail_mask(K - 16 * nfull);
    _Alignas(64) float out[16][16];
    for (int c = 0; c < M; c++) {
        const float *w = bt + c * ldbt;
        __m512 p[16];
        for (int i = 0; i < 16; i++) p[i] = _mm512_setzero_ps();
        for (int kv = 0; kv < nfull; kv++) {
            __m512 wv = _mm512_loadu_ps(w + 16 * kv);
            for (int i = 0; i < 16; i++)
                p[i] = _mm512_fmadd_ps(_mm512_loadu_ps(ar[i] + 16 * kv), wv, p[i]);
        }
        if (km) {
            __m512 wv = _mm512_maskz_loadu_ps(km, w + 16 * nfull);
            for (int i = 0; i < 16; i++)
                p[i] = _mm512_fmadd_ps(_mm512_maskz_loadu_ps(km, ar[i] + 16 * nfull), wv, p[i]);
        }
        __m512 s = _mm512_add_ps(reduce16(p), _mm512_set1_ps(bias ? bias[c] : 0.0f));
        _mm512_store_ps(out[c], act512(s, act));
    }
    for (int i = 0; i < rows; i++)
        for (int c = 0; c < M; c++) y[i * ldy + c] = out[c][i];
}

/* fwd_rows_scalar's AVX-512 twin; with bt (= b^T, [M][K], ldbt) the narrow kernel is used.
 * pf_rows > 0: prefetches the rows of a that far ahead. */
static T512 void fwd_rows_avx512(int rows, int K, int M, const float *a, ptrdiff_t lda,
                                 const float *b, ptrdiff_t ldb, const float *bt, ptrdiff_t ldbt,
                                 const float *bias, nrf_act act, float *y, ptrdiff_t ldy,
                                 int pf_rows) {
    if (bt) {
        for (int r = 0; r < rows; r += 16) {
            if (pf_rows) {
                const char *pf = ahead(a, (r + pf_rows) * lda);
                for (int l = 0; l < (int)((16 * lda * 4 + 63) / 64); l++)
                    _mm_prefetch(pf + 64 * l, _MM_HINT_T0);
            }
            fwd_narrow16(rows - r < 16 ? rows - r : 16, K, M, a + r * lda, lda, bt, ldbt, bias, act,
                         y + r * ldy, ldy);
        }
        return;
    }
    for (int j0 = 0; j0 < M; j0 += 64) {
        int w = M - j0 < 64 ? M - j0 : 64, nv = (w + 15) / 16;
        __mmask16 lm = tail_mask(w - 16 * (nv - 1));
        const float *bj = b + j0, *biasj = bias ? bias + j0 : NULL;
        float *yj = y + j0;
#define FWD_LOOP(NV, MR)                                                                           \
    for (int r = 0; r < rows; r += MR) {                                                           \
        int mr = rows - r < MR ? rows - r : MR;                                                    \
        int npf = pf_rows && j0 == 0 ? (int)((MR * lda * 4 + 63) / 64) : 0;                        \
        const char *pf = ahead(a, (r + pf_rows) * lda);                                            \
        if (mr <= MR / 2)                                                                          \
            fwd_k##NV##h(mr, K, a + r * lda, lda, bj, ldb, lm, biasj, act, yj + r * ldy, ldy, pf,  \
                         npf);                                                                     \
        else                                                                                       \
            fwd_k##NV(mr, K, a + r * lda, lda, bj, ldb, lm, biasj, act, yj + r * ldy, ldy, pf,     \
                      npf);                                                                        \
    }
        switch (nv) {
        case 4:
            FWD_LOOP(4, MR_4)
            break;
        case 3:
            FWD_LOOP(3, MR_3)
            break;
        case 2:
            FWD_LOOP(2, MR_2)
            break;
        default:
            FWD_LOOP(1, MR_1)
            break;
        }
#undef FWD_LOOP
    }
}

/* dw_scalar's AVX-512 twin. */
static T512 void dw_avx512(int rows, int KB, int MV, const float *bs, ptrdiff_t ldb,
                           const float *vs, ptrdiff_t ldv, float *p, ptrdiff_t ldp) {
    for (int v0 = 0; v0 < MV; v0 += 64) {
        int w = MV - v0 < 64 ? MV - v0 : 64, nv = (w + 15) / 16;
        __mmask16 lm = tail_mask(w - 16 * (nv - 1));
        const float *vj = vs + v0;
        float *pj = p + v0;
#define DW_LOOP(NV, MR)                                                                            \
    for (int i = 0; i < KB; i += MR) {                                                             \
        int mi = KB - i < MR ? KB - i : MR;                                                        \
        if (mi <= MR / 2)                                                                          \
            dw_k##NV##h(mi, rows, bs + i, ldb, vj, ldv, lm, pj + i * ldp, ldp);                    \
        else                                                                                       \
            dw_k##NV(mi, rows, bs + i, ldb, vj, ldv, lm, pj + i * ldp, ldp);                       \
    }
        switch (nv) {
        case 4:
            DW_LOOP(4, MR_4)
            break;
        case 3:
            DW_LOOP(3, MR_3)
            break;
        case 2:
            DW_LOOP(2, MR_2)
            break;
        default:
            DW_LOOP(1, MR_1)
            break;
        }
#undef DW_LOOP
    }
}

/* act_db_scalar's AVX-512 twin (same arithmetic per element; db summed in the same order), for
 * rows of NV vectors (the last masked by lm), row by row so dY and Y stream in order; pfd > 0
 * prefetches their rows that far ahead, and xlines lines of the X rows the dW pass reads next. */
INLINE T512 void act_db_body(const int NV, int rows, __mmask16 lm, float *g, ptrdiff_t ldg,
                             const float *y, ptrdiff_t ldy, nrf_act act, float *db, int pfd,
                             const float *x, ptrdiff_t ldx, int xlines) {
    const __m512 zero = _mm512_setzero_ps(), one = _mm512_set1_ps(1.0f);
    __m512 acc[8];
#pragma GCC unroll 8
    for (int j = 0; j < NV; j++)
        acc[j] = _mm512_maskz_loadu_ps(j < NV - 1 ? (__mmask16)0xFFFF : lm, db + 16 * j);
    for (int r = 0; r < rows; r++) {
        float *gr = g + r * ldg;
        const float *yr = y + r * ldy;
        if (pfd) {
#pragma GCC unroll 8
            for (int j = 0; j < NV; j++) {
                _mm_prefetch(ahead(gr, pfd * ldg + 16 * j), _MM_HINT_T0);
                if (act != NRF_ACT_NONE) _mm_prefetch(ahead(yr, pfd * ldy + 16 * j), _MM_HINT_T0);
            }
            const char *xr = ahead(x, (r + pfd) * ldx);
            for (int l = 0; l < xlines; l++) _mm_prefetch(xr + 64 * l, _MM_HINT_T0);
        }
#pragma GCC unroll 8
        for (int j = 0; j < NV; j++) {
            __mmask16 m = j < NV - 1 ? (__mmask16)0xFFFF : lm;
            __m512 gv = _mm512_maskz_loadu_ps(m, gr + 16 * j);
            if (act != NRF_ACT_NONE) {
                __m512 yv = _mm512_maskz_loadu_ps(m, yr + 16 * j);
                if (act == NRF_ACT_RELU)
                    gv = _mm512_maskz_mov_ps(_mm512_cmp_ps_mask(yv, zero, _CMP_GT_OQ), gv);
                else
                    gv = _mm512_mul_ps(gv, _mm512_mul_ps(yv, _mm512_sub_ps(one, yv)));
                _mm512_mask_storeu_ps(gr + 16 * j, m, gv);
            }
            acc[j] = _mm512_add_ps(acc[j], gv);
        }
    }
#pragma GCC unroll 8
    for (int j = 0; j < NV; j++)
        _mm512_mask_storeu_ps(db + 16 * j, j < NV - 1 ? (__mmask16)0xFFFF : lm, acc[j]);
}

#define ACT_DB_INST(NV, ACT, SFX)                                                                  \
    static T512 void act_db_##NV##SFX(int rows, __mmask16 lm, float *g, ptrdiff_t ldg,             \
                                      const float *y, ptrdiff_t ldy, float *db, int pfd,           \
                                      const float *x, ptrdiff_t ldx, int xl) {                     \
        act_db_body(NV, rows, lm, g, ldg, y, ldy, ACT, db, pfd, x, ldx, xl);                       \
    }
#define ACT_DB_INST3(NV)                                                                           \
    ACT_DB_INST(NV, NRF_ACT_NONE, n)                                                               \
    ACT_DB_INST(NV, NRF_ACT_RELU, r) ACT_DB_INST(NV, NRF_ACT_SIGMOID, s)
ACT_DB_INST3(1)
ACT_DB_INST3(2)
ACT_DB_INST3(3)
ACT_DB_INST3(4)
ACT_DB_INST3(5)
ACT_DB_INST3(6)
ACT_DB_INST3(7)
ACT_DB_INST3(8)
#undef ACT_DB_INST3
#undef ACT_DB_INST

typedef void (*act_db_fn)(int, __mmask16, float *, ptrdiff_t, const float *, ptrdiff_t, float *,
                          int, const float *, ptrdiff_t, int);
#define ACT_DB_ROW(NV)                                                                             \
    { act_db_##NV##n, act_db_##NV##r, act_db_##NV##s }
static const act_db_fn act_db_tab[8][3] = {ACT_DB_ROW(1), ACT_DB_ROW(2), ACT_DB_ROW(3),
                                           ACT_DB_ROW(4), ACT_DB_ROW(5), ACT_DB_ROW(6),
                                           ACT_DB_ROW(7), ACT_DB_ROW(8)};
#undef ACT_DB_ROW

static void act_db_avx512(int rows, int M, float *g, ptrdiff_t ldg, const float *y, ptrdiff_t ldy,
                          nrf_act act, float *db, int pfd, const float *x, ptrdiff_t ldx, int K) {
    int nv = (M + 15) / 16, w = M - 16 * (nv - 1);
    int ai = act == NRF_ACT_RELU ? 1 : act == NRF_ACT_SIGMOID ? 2 : 0;
    __mmask16 lm = (__mmask16)(w >= 16 ? 0xFFFF : (1u << w) - 1);
    act_db_tab[nv - 1][ai](rows, lm, g, ldg, y, ldy, db, pfd, x, ldx, pfd ? (K * 4 + 63) / 64 : 0);
}

/* ================================================================ small-shape path === */

static int small_path(int k, int m) {
    return k <= SMALL_MAX && m <= SMALL_MAX && nrf_cpu_simd() != NRF_SIMD_AVX2;
}

static int want_threads(int units) {
    return units > 1 && !omp_in_parallel() && omp_get_max_threads() > 1;
}

void nrf_dense_forward(float *Y, int ldy, const float *X, int ldx, const float *W, const float *b,
                       int n, int k, int m, nrf_act act) {
    if (n <= 0 || m <= 0) return;
    if (k < 0) k = 0;
    if (!small_path(k, m)) {
        nrf_dense_forward_gemm(Y, ldy, X, ldx, W, b, n, k, m, act);
        return;
    }
    int avx = nrf_cpu_simd() == NRF_SIMD_AVX512 && k > 0; /* (K = 0: Y = act(b), portable) */
    float *Wt = NULL;
    if (avx && fwd_narrow_better(k, m)) {
        Wt = tl_get(TL_WT, (size_t)k * m);
        if (Wt) transpose(Wt, W, m, k, m); /* else: the tile kernel, which needs no scratch */
    }
    /* software prefetch of X rows ahead: a clear gain where reading X dominates (K >= M), a small
     * loss where writing Y does */
    int pf_rows = Wt ? FWD_PF_NARROW : k >= m ? FWD_PF_TILE : 0;
    int nblk = (n + FWD_BLOCK - 1) / FWD_BLOCK;
#pragma omp parallel for schedule(static) if (want_threads(nblk))
    for (int blk = 0; blk < nblk; blk++) {
        int r0 = blk * FWD_BLOCK, rows = n - r0 < FWD_BLOCK ? n - r0 : FWD_BLOCK;
        const float *x = X + (size_t)r0 * ldx;
        float *y = Y + (size_t)r0 * ldy;
        if (avx)
            fwd_rows_avx512(rows, k, m, x, ldx, W, m, Wt, k, b, act, y, ldy, pf_rows);
        else
            fwd_rows_scalar(rows, k, m, x, ldx, W, m, b, act, y, ldy);
    }
}

void nrf_dense_backward(float *dX, int lddx, int k_dx, float *dW, float *db, float *dY, int lddy,
                        const float *Y, int ldy, const float *X, int ldx, const float *W, int n,
                        int k, int m, nrf_act act) {
    if (n <= 0 || m <= 0) return;
    if (k < 0) k = 0;
    if (k_dx > k) k_dx = k;
    if (!dX || k_dx <= 0) dX = NULL, k_dx = 0;
    if (!small_path(k, m)) {
        nrf_dense_backward_gemm(dX, lddx, k_dx, dW, db, dY, lddy, Y, ldy, X, ldx, W, n, k, m, act);
        return;
    }
    int avx = nrf_cpu_simd() == NRF_SIMD_AVX512;
    /* dX = G . W^T: the forward kernels with b = W^T [m][k_dx] (narrow: bt = W itself) */
    float *Wt = NULL;
    int dx_narrow = 0;
    if (dX) {
        dx_narrow = avx && fwd_narrow_better(m, k_dx);
        if (!dx_narrow) {
            Wt = tl_get(TL_WT, (size_t)m * k_dx);
            if (Wt) transpose(Wt, W, m, k_dx, m);
        }
    }
    /* per chunk: dW partial ([k][m], or [m][k] when transposed) then db partial [m] */
    int tr = avx && dw_transposed(k, m);
    size_t db_off = nrf_pad_floats((size_t)k * m), stride = db_off + nrf_pad_floats((size_t)m);
    int nch = (n + BWD_CHUNK - 1) / BWD_CHUNK;
    float *part = tl_get(TL_PART, (size_t)nch * stride);
    if (!part || (dX && !dx_narrow && !Wt)) {
        nrf_dense_backward_gemm(dX, lddx, k_dx, dW, db, dY, lddy, Y, ldy, X, ldx, W, n, k, m, act);
        return;
    }
#pragma omp parallel if (want_threads(nch))
    {
#pragma omp for schedule(static)
        for (int c = 0; c < nch; c++) {
            float *pw = part + (size_t)c * stride, *pb = pw + db_off;
            memset(pw, 0, stride * sizeof(float));
            int r1 = c * BWD_CHUNK + BWD_CHUNK < n ? c * BWD_CHUNK + BWD_CHUNK : n;
            for (int r = c * BWD_CHUNK; r < r1; r += BWD_SUB) {
                int rows = r1 - r < BWD_SUB ? r1 - r : BWD_SUB;
                float *g = dY + (size_t)r * lddy;
                const float *y = Y + (size_t)r * ldy, *x = X + (size_t)r * ldx;
                if (avx) {
                    act_db_avx512(rows, m, g, lddy, y, ldy, act, pb, BWD_PF, x, ldx, k);
                    if (dX)
                        fwd_rows_avx512(rows, m, k_dx, g, lddy, Wt, k_dx, dx_narrow ? W : NULL, m,
                                        NULL, NRF_ACT_NONE, dX + (size_t)r * lddx, lddx, 0);
                    if (tr)
                        dw_avx512(rows, m, k, g, lddy, x, ldx, pw, k);
                    else
                        dw_avx512(rows, k, m, x, ldx, g, lddy, pw, m);
                } else {
                    act_db_scalar(rows, m, g, lddy, y, ldy, act, pb);
                    if (dX)
                        fwd_rows_scalar(rows, m, k_dx, g, lddy, Wt, k_dx, NULL, NRF_ACT_NONE,
                                        dX + (size_t)r * lddx, lddx);
                    dw_scalar(rows, k, m, x, ldx, g, lddy, pw, m);
                }
            }
        }
        /* dW row i (i == k: db) += the chunks' partials, added in chunk order */
#pragma omp for schedule(static)
        for (int i = 0; i <= k; i++) {
            float acc[SMALL_MAX];
            for (int j = 0; j < m; j++) acc[j] = 0.0f;
            for (int c = 0; c < nch; c++) {
                const float *pc = part + (size_t)c * stride;
                if (i == k)
                    for (int j = 0; j < m; j++) acc[j] += pc[db_off + j];
                else if (tr)
                    for (int j = 0; j < m; j++) acc[j] += pc[(size_t)j * k + i];
                else
                    for (int j = 0; j < m; j++) acc[j] += pc[(size_t)i * m + j];
            }
            float *out = i == k ? db : dW + (size_t)i * m;
            for (int j = 0; j < m; j++) out[j] += acc[j];
        }
    }
}

void nrf_dense_init(float *W, float *b, int k, int m, nrf_rng *rng) {
    float s = 1.0f / sqrtf((float)k);
    for (int i = 0; i < k * m; i++) W[i] = (2.0f * nrf_rng_f32(rng) - 1.0f) * s;
    for (int j = 0; j < m; j++) b[j] = (2.0f * nrf_rng_f32(rng) - 1.0f) * s;
}
