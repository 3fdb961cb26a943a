/* AVX-512 GEMM micro-kernel: a 6 x 64 tile of C in 24 zmm accumulators. Per k step it loads
 * four B vectors from the packed panel and broadcasts six A values straight from op(A)
 * (embedded-broadcast FMAs), 24 FMAs against 10 loads. */
#include "field/gemm_kernels.h"

#include <immintrin.h>
#include <string.h>

#define T512 __attribute__((target("avx512f,avx512bw,avx512vl,avx512dq,fma")))
#define INLINE static inline __attribute__((always_inline))

enum { MR = 6, NR = 64 };

INLINE T512 void body(const int NV, const int TA, const int FULL, int kc, const float *a,
                      ptrdiff_t lda, const float *bp, float *c, ptrdiff_t ldc, int mr, int nr,
                      float alpha, float beta) {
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
    __mmask16 lm = rem >= 16 ? (__mmask16)0xFFFF : (__mmask16)((1u << rem) - 1);
    __m512 va = _mm512_set1_ps(alpha), vb = _mm512_set1_ps(beta);
    for (int i = 0; i < MR; i++) {
        if (!FULL && i >= mr) break;
        float *cr = c + i * ldc;
        for (int j = 0; j < NV; j++) {
            __m512 v;
            if (j < NV - 1) {
                if (beta == 0.0f) v = _mm512_mul_ps(acc[i][j], va);
                else v = _mm512_fmadd_ps(acc[i][j], va, _mm512_mul_ps(_mm512_loadu_ps(cr + 16 * j), vb));
                _mm512_storeu_ps(cr + 16 * j, v);
            } else {
                if (beta == 0.0f) v = _mm512_mul_ps(acc[i][j], va);
                else
                    v = _mm512_fmadd_ps(acc[i][j], va,
                                        _mm512_mul_ps(_mm512_maskz_loadu_ps(lm, cr + 16 * j), vb));
                _mm512_mask_storeu_ps(cr + 16 * j, lm, v);
            }
        }
    }
}

#define KERN_CASES(TA)                                                                             \
    switch ((nr + 15) >> 4) {                                                                      \
    case 4:                                                                                        \
        if (mr == MR) body(4, TA, 1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);                 \
        else body(4, TA, 0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);                          \
        break;                                                                                     \
    case 3:                                                                                        \
        if (mr == MR) body(3, TA, 1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);                 \
        else body(3, TA, 0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);                          \
        break;                                                                                     \
    case 2:                                                                                        \
        if (mr == MR) body(2, TA, 1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);                 \
        else body(2, TA, 0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);                          \
        break;                                                                                     \
    default:                                                                                       \
        if (mr == MR) body(1, TA, 1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);                 \
        else body(1, TA, 0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);                          \
        break;                                                                                     \
    }

T512 static void kern_n(int kc, const float *a, ptrdiff_t lda, const float *bp, float *c,
                        ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    KERN_CASES(0)
}

T512 static void kern_t(int kc, const float *a, ptrdiff_t lda, const float *bp, float *c,
                        ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    KERN_CASES(1)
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
                    int r = w - j;
                    __mmask16 m = r >= 16 ? (__mmask16)0xFFFF
                                  : r <= 0 ? (__mmask16)0
                                           : (__mmask16)((1u << r) - 1);
                    _mm512_store_ps(o + j, _mm512_maskz_loadu_ps(m, s + j));
                }
        }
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
};

const nrf_gemm_arch *nrf_gemm_arch_avx512(void) { return &arch; }
