/* AVX2 GEMM micro-kernel: a 6 x 16 tile of C in 12 ymm accumulators (the classic Haswell
 * shape); A broadcast in place from op(A), B from packed panels of 16. */
#include "field/gemm_kernels.h"

#include <immintrin.h>

#define T2 __attribute__((target("avx2,fma")))
#define INLINE static inline __attribute__((always_inline))

enum { MR = 6, NR = 16 };

static const int32_t mask_tab[16] = {-1, -1, -1, -1, -1, -1, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0};

INLINE T2 __m256i tail_mask(int r) { /* first r of 8 lanes, 0 <= r <= 8 */
    return _mm256_loadu_si256((const __m256i *)(mask_tab + 8 - r));
}

INLINE T2 void body(const int NV, const int TA, const int FULL, int kc, const float *a,
                    ptrdiff_t lda, const float *bp, float *c, ptrdiff_t ldc, int mr, int nr,
                    float alpha, float beta) {
    if (kc < 1) __builtin_unreachable(); /* the driver never calls with an empty K block */
    /* two named accumulator arrays (not one 2-D array): GCC keeps these in registers */
    __m256 c0[MR], c1[MR];
    for (int i = 0; i < MR; i++) c0[i] = c1[i] = _mm256_setzero_ps();
    const float *ar[MR];
    ptrdiff_t rs = TA ? 1 : lda, cs = TA ? lda : 1;
    for (int i = 0; i < MR; i++) ar[i] = a + (FULL || i < mr ? i : mr - 1) * rs;
    for (int k = 0; k < kc; k++) {
        __m256 b0 = _mm256_load_ps(bp + (size_t)k * NR), b1 = b0;
        if (NV > 1) b1 = _mm256_load_ps(bp + (size_t)k * NR + 8);
        for (int i = 0; i < MR; i++) {
            __m256 av = _mm256_broadcast_ss(ar[i] + k * cs);
            c0[i] = _mm256_fmadd_ps(av, b0, c0[i]);
            if (NV > 1) c1[i] = _mm256_fmadd_ps(av, b1, c1[i]);
        }
    }
    /* Park the accumulators in memory once: without this GCC keeps a spilled copy in sync on
     * every loop iteration (12 extra stores per k) to free registers for the epilogue. */
    float t[MR][16] __attribute__((aligned(32)));
    for (int i = 0; i < MR; i++) {
        _mm256_store_ps(t[i], c0[i]);
        if (NV > 1) _mm256_store_ps(t[i] + 8, c1[i]);
    }
    int rem = nr - 8 * (NV - 1);
    __m256i lm = tail_mask(rem >= 8 ? 8 : rem);
    __m256 va = _mm256_set1_ps(alpha), vb = _mm256_set1_ps(beta);
#pragma GCC unroll 8
    for (int i = 0; i < MR; i++) {
        if (!FULL && i >= mr) continue;
        float *cr = c + i * ldc;
#pragma GCC unroll 4
        for (int j = 0; j < NV; j++) {
            __m256 acc = _mm256_load_ps(t[i] + 8 * j), v;
            if (j < NV - 1 || rem >= 8) {
                if (beta == 0.0f)
                    v = _mm256_mul_ps(acc, va);
                else
                    v = _mm256_fmadd_ps(acc, va, _mm256_mul_ps(_mm256_loadu_ps(cr + 8 * j), vb));
                _mm256_storeu_ps(cr + 8 * j, v);
            } else {
                if (beta == 0.0f)
                    v = _mm256_mul_ps(acc, va);
                else
                    v = _mm256_fmadd_ps(acc, va,
                                        _mm256_mul_ps(_mm256_maskload_ps(cr + 8 * j, lm), vb));
                _mm256_maskstore_ps(cr + 8 * j, lm, v);
            }
        }
    }
}

INLINE T2 void dispatch(const int TA, int kc, const float *a, ptrdiff_t lda, const float *bp,
                        float *c, ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    if (nr > 8) {
        if (mr == MR)
            body(2, TA, 1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
        else
            body(2, TA, 0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
    } else {
        if (mr == MR)
            body(1, TA, 1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
        else
            body(1, TA, 0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
    }
}

T2 static void kern_n(int kc, const float *a, ptrdiff_t lda, const float *bp, float *c,
                      ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    dispatch(0, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
}

T2 static void kern_t(int kc, const float *a, ptrdiff_t lda, const float *bp, float *c,
                      ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    dispatch(1, kc, a, lda, bp, c, ldc, mr, nr, alpha, beta);
}

static const nrf_gemm_arch arch = {
    .mr = MR,
    .nr = NR,
    .kc_max = 256,
    .mc = 96,
    .nc = 256,
    .kern_n = kern_n,
    .kern_t = kern_t,
    .pack = nrf_gemm_pack_generic,
};

const nrf_gemm_arch *nrf_gemm_arch_avx2(void) {
    return &arch;
}
