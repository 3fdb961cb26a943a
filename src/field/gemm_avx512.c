/* AVX-512 GEMM micro-kernel: a 6 x 64 tile of C in 24 zmm accumulators. Per k step it loads
 * four B vectors from the packed panel and broadcasts six A values straight from op(A):
 * 24 FMAs against 10 loads (about 90% of FMA peak on Zen 5). Also the narrow-C kernels
 * (N <= 4) and the B packing. */
#include "field/gemm_kernels.h"

#include <immintrin.h>
#include <string.h>

#define T512 __attribute__((target("avx512f,avx512bw,avx512vl,avx512dq,fma")))
#define INLINE static inline __attribute__((always_inline))

enum { MR = 6, NR = 64 };

/* The first n of 16 lanes (n clamped to 0..16). */
INLINE __mmask16 mask_n(int n) {
    return n >= 16 ? (__mmask16)0xFFFF : n <= 0 ? (__mmask16)0 : (__mmask16)((1u << n) - 1);
}

INLINE T512 void body(const int NV, const int TA, const int FULL, int kc, const float *a,
                      ptrdiff_t lda, const float *bp, float *c, ptrdiff_t ldc, int mr, int nr,
                      float alpha, float beta) {
    if (kc < 1) __builtin_unreachable(); /* the driver never calls with an empty K block */
    __m512 acc[MR][4];
    for (int i = 0; i < MR; i++)
        for (int j = 0; j < NV; j++) acc[i][j] = _mm512_setzero_ps();
    if (!TA) {
        /* A(i, k) = a[i * lda + k]; rows past mr alias the last valid row (never stored). */
        const float *ar[MR];
        for (int i = 0; i < MR; i++) ar[i] = a + (FULL || i < mr ? i : mr - 1) * lda;
#pragma GCC unroll 2
        for (int k = 0; k < kc; k++) {
            __m512 b[4];
            for (int j = 0; j < NV; j++) b[j] = _mm512_load_ps(bp + (size_t)k * NR + 16 * j);
            for (int i = 0; i < MR; i++) {
                __m512 av = _mm512_set1_ps(ar[i][k]);
                for (int j = 0; j < NV; j++) acc[i][j] = _mm512_fmadd_ps(av, b[j], acc[i][j]);
            }
        }
    } else {
        /* A(i, k) = a[k * lda + i] */
        int off[MR];
        for (int i = 0; i < MR; i++) off[i] = FULL || i < mr ? i : mr - 1;
#pragma GCC unroll 2
        for (int k = 0; k < kc; k++) {
            const float *ak = a + (size_t)k * lda;
            __m512 b[4];
            for (int j = 0; j < NV; j++) b[j] = _mm512_load_ps(bp + (size_t)k * NR + 16 * j);
            for (int i = 0; i < MR; i++) {
                __m512 av = _mm512_set1_ps(ak[off[i]]);
                for (int j = 0; j < NV; j++) acc[i][j] = _mm512_fmadd_ps(av, b[j], acc[i][j]);
            }
        }
    }
    int rem = nr - 16 * (NV - 1);
    __mmask16 lm = mask_n(rem);
    __m512 va = _mm512_set1_ps(alpha), vb = _mm512_set1_ps(beta);
#pragma GCC unroll 8
    for (int i = 0; i < MR; i++) {
        if (!FULL && i >= mr) continue;
        float *cr = c + i * ldc;
#pragma GCC unroll 4
        for (int j = 0; j < NV; j++) {
            __m512 v;
            if (j < NV - 1) {
                if (beta == 0.0f)
                    v = _mm512_mul_ps(acc[i][j], va);
                else
                    v = _mm512_fmadd_ps(acc[i][j], va,
                                        _mm512_mul_ps(_mm512_loadu_ps(cr + 16 * j), vb));
                _mm512_storeu_ps(cr + 16 * j, v);
            } else {
                if (beta == 0.0f)
                    v = _mm512_mul_ps(acc[i][j], va);
                else
                    v = _mm512_fmadd_ps(acc[i][j], va,
                                        _mm512_mul_ps(_mm512_maskz_loadu_ps(lm, cr + 16 * j), vb));
                _mm512_mask_storeu_ps(cr + 16 * j, lm, v);
            }
        }
    }
}

/* Picks the instance for the tile's width (vectors of 16 columns) and completeness. */
INLINE T512 void dispatch(const int TA, int kc, const float *a, ptrdiff_t lda, const float *bp,
                          float *c, ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    int full = mr == MR;
    switch ((nr + 15) >> 4) {
    case 4:
        if (full)
            body(4, TA, 1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
        else
            body(4, TA, 0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
        break;
    case 3:
        if (full)
            body(3, TA, 1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
        else
            body(3, TA, 0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
        break;
    case 2:
        if (full)
            body(2, TA, 1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
        else
            body(2, TA, 0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
        break;
    default:
        if (full)
            body(1, TA, 1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
        else
            body(1, TA, 0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
        break;
    }
}

T512 static void kern_n(int kc, const float *a, ptrdiff_t lda, const float *bp, float *c,
                        ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    dispatch(0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
}

T512 static void kern_t(int kc, const float *a, ptrdiff_t lda, const float *bp, float *c,
                        ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    dispatch(1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
}

/* Packs op(B) panels; the non-transposed case (the dW path packs B on every K block) copies
 * with full-width vector moves. */
T512 static void pack512(int transB, const float *B, ptrdiff_t ldb, int k0, int kc, int n0, int nc,
                         int nr, float *out) {
    if (transB || nr != NR) {
        nrf_gemm_pack_generic(transB, B, ldb, k0, kc, n0, nc, nr, out);
        return;
    }
    int np = (nc + NR - 1) / NR;
    for (int p = 0; p < np; p++) {
        float *o = out + (size_t)p * kc * NR;
        const float *s = B + (size_t)k0 * ldb + n0 + p * NR;
        int w = nc - p * NR < NR ? nc - p * NR : NR;
        if (w == NR) {
            for (int k = 0; k < kc; k++, s += ldb, o += NR) {
                __m512 x0 = _mm512_loadu_ps(s), x1 = _mm512_loadu_ps(s + 16);
                __m512 x2 = _mm512_loadu_ps(s + 32), x3 = _mm512_loadu_ps(s + 48);
                _mm512_store_ps(o, x0);
                _mm512_store_ps(o + 16, x1);
                _mm512_store_ps(o + 32, x2);
                _mm512_store_ps(o + 48, x3);
            }
        } else {
            for (int k = 0; k < kc; k++, s += ldb, o += NR)
                for (int j = 0; j < NR; j += 16) {
                    __mmask16 m = mask_n(w - j);
                    _mm512_store_ps(o + j, _mm512_maskz_loadu_ps(m, s + j));
                }
        }
    }
}

/* ---------------------------------------------------------------- narrow C ----------- */

INLINE float out1(float s, float *c, float alpha, float beta) {
    return beta == 0.0f ? s * alpha : s * alpha + *c * beta;
}

/* RR rows x NN columns of C by dot products over K. */
INLINE T512 void dot_body(const int NN, const int RR, int K, const float *A, ptrdiff_t lda,
                          const float *bt, ptrdiff_t ldbt, float *C, ptrdiff_t ldc, float alpha,
                          float beta) {
    __m512 acc[8][4];
    for (int r = 0; r < RR; r++)
        for (int j = 0; j < NN; j++) acc[r][j] = _mm512_setzero_ps();
    int k = 0;
    for (; k + 16 <= K; k += 16) {
        __m512 b[4];
        for (int j = 0; j < NN; j++) b[j] = _mm512_load_ps(bt + j * ldbt + k);
        for (int r = 0; r < RR; r++) {
            __m512 a = _mm512_loadu_ps(A + r * lda + k);
            for (int j = 0; j < NN; j++) acc[r][j] = _mm512_fmadd_ps(a, b[j], acc[r][j]);
        }
    }
    if (k < K) {
        __mmask16 m = mask_n(K - k);
        __m512 b[4];
        for (int j = 0; j < NN; j++) b[j] = _mm512_load_ps(bt + j * ldbt + k);
        for (int r = 0; r < RR; r++) {
            __m512 a = _mm512_maskz_loadu_ps(m, A + r * lda + k);
            for (int j = 0; j < NN; j++) acc[r][j] = _mm512_fmadd_ps(a, b[j], acc[r][j]);
        }
    }
    for (int r = 0; r < RR; r++)
        for (int j = 0; j < NN; j++) {
            float *c = C + r * ldc + j;
            *c = out1(_mm512_reduce_add_ps(acc[r][j]), c, alpha, beta);
        }
}

#define DOT_ROWS(NN, RR)                                                                           \
    do {                                                                                           \
        int i = 0;                                                                                 \
        for (; i + RR <= rows; i += RR)                                                            \
            dot_body(NN, RR, K, A + i * lda, lda, bt, ldbt, C + i * ldc, ldc, alpha, beta);        \
        for (; i < rows; i++)                                                                      \
            dot_body(NN, 1, K, A + i * lda, lda, bt, ldbt, C + i * ldc, ldc, alpha, beta);         \
    } while (0)

T512 static void dot512(int rows, int N, int K, const float *A, ptrdiff_t lda, const float *bt,
                        ptrdiff_t ldbt, float *C, ptrdiff_t ldc, float alpha, float beta) {
    switch (N) {
    case 1:
        DOT_ROWS(1, 8);
        break;
    case 2:
        DOT_ROWS(2, 4);
        break;
    case 3:
        DOT_ROWS(3, 4);
        break;
    default:
        DOT_ROWS(4, 4);
        break;
    }
}

/* VV x 16 columns of op(A) = A^T (the last vector masked by lm) times NN columns of op(B).
 * K is summed in fixed blocks of MVEC_KB (fma chain in registers), added up in order. */
enum { MVEC_KB = 256 };

INLINE T512 void mvec_body(const int NN, const int VV, int K, const float *A, ptrdiff_t lda,
                           int transB, const float *B, ptrdiff_t ldb, float *C, ptrdiff_t ldc,
                           int rows, float alpha, float beta) {
    float t[4][8 * 16] __attribute__((aligned(64)));
    __mmask16 lm = mask_n(rows - 16 * (VV - 1));
    ptrdiff_t bk = transB ? 1 : ldb, bj = transB ? ldb : 1;
    for (int k0 = 0; k0 < K; k0 += MVEC_KB) {
        int k1 = K - k0 < MVEC_KB ? K : k0 + MVEC_KB;
        __m512 acc[8][4];
        for (int v = 0; v < VV; v++)
            for (int j = 0; j < NN; j++) acc[v][j] = _mm512_setzero_ps();
        for (int k = k0; k < k1; k++) {
            const float *ar = A + (size_t)k * lda;
            const float *br = B + k * bk;
            __m512 a[8];
            for (int v = 0; v < VV; v++)
                a[v] = v < VV - 1 ? _mm512_loadu_ps(ar + 16 * v)
                                  : _mm512_maskz_loadu_ps(lm, ar + 16 * v);
            for (int j = 0; j < NN; j++) {
                __m512 b = _mm512_set1_ps(br[j * bj]);
                for (int v = 0; v < VV; v++) acc[v][j] = _mm512_fmadd_ps(a[v], b, acc[v][j]);
            }
        }
        for (int v = 0; v < VV; v++)
            for (int j = 0; j < NN; j++) {
                float *tp = &t[j][16 * v];
                _mm512_store_ps(tp,
                                k0 == 0 ? acc[v][j] : _mm512_add_ps(_mm512_load_ps(tp), acc[v][j]));
            }
    }
    for (int i = 0; i < rows; i++)
        for (int j = 0; j < NN; j++) {
            float *c = C + i * ldc + j;
            *c = out1(t[j][i], c, alpha, beta);
        }
}

#define MVEC_COLS(NN, VV)                                                                          \
    do {                                                                                           \
        int i = 0;                                                                                 \
        for (; i + 16 * VV <= rows; i += 16 * VV)                                                  \
            mvec_body(NN, VV, K, A + i, lda, transB, B, ldb, C + i * ldc, ldc, 16 * VV, alpha,     \
                      beta);                                                                       \
        for (; i < rows; i += 16)                                                                  \
            mvec_body(NN, 1, K, A + i, lda, transB, B, ldb, C + i * ldc, ldc,                      \
                      rows - i < 16 ? rows - i : 16, alpha, beta);                                 \
    } while (0)

T512 static void mvec512(int rows, int N, int K, const float *A, ptrdiff_t lda, int transB,
                         const float *B, ptrdiff_t ldb, float *C, ptrdiff_t ldc, float alpha,
                         float beta) {
    switch (N) {
    case 1:
        MVEC_COLS(1, 8);
        break;
    case 2:
        MVEC_COLS(2, 8);
        break;
    case 3:
        MVEC_COLS(3, 6);
        break;
    default:
        MVEC_COLS(4, 5);
        break;
    }
}

static const nrf_gemm_arch arch = {
    .mr = MR,
    .nr = NR,
    .kc_max = 128,
    .mc = 96,
    .nc = 256,
    .kern_n = kern_n,
    .kern_t = kern_t,
    .pack = pack512,
    .dot = dot512,
    .mvec = mvec512,
};

const nrf_gemm_arch *nrf_gemm_arch_avx512(void) {
    return &arch;
}
