/* AVX512_BF16 GEMM: inputs rounded to bfloat16 (round to nearest even, VCVTNE2PS2BF16),
 * products accumulated in fp32 by VDPBF16PS. K is taken in pairs: a packed B panel holds, per
 * pair q, 64 words (B(2q, j), B(2q+1, j)); a packed A micro-panel holds, per pair, 6 words
 * (A(i, 2q), A(i, 2q+1)); an odd tail pairs with zero. The tile is the fp32 one (6 x 64 in
 * 24 zmm), each instruction doing two k steps. Every element goes through the same
 * conversion and the same fixed pair / block order, so results do not depend on threads. */
#include "field/gemm_kernels.h"

#include <immintrin.h>
#include <string.h>

#define TBF __attribute__((target("avx512f,avx512bw,avx512vl,avx512dq,avx512bf16,fma")))
#define INLINE static inline __attribute__((always_inline))

enum { MR = 6, NR = 64 };

static const int16_t ilv_idx[32]
    __attribute__((aligned(64))) = {0, 16, 1, 17, 2,  18, 3,  19, 4,  20, 5,  21, 6,  22, 7,  23,
                                    8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31};

/* 6 x 16 -> 16 x 6 transpose of 32-bit words: output vector o, lane e is word f = 16 o + e
 * = (pair f / 6, row f % 6); taken from the row pair (0,1), (2,3) or (4,5) by one
 * permute each and two blends. */
static const int32_t tr_idx[6][16] __attribute__((aligned(64))) = {
    {0, 16, 0, 16, 0, 16, 1, 17, 1, 17, 1, 17, 2, 18, 2, 18},
    {2, 18, 3, 19, 3, 19, 3, 19, 4, 20, 4, 20, 4, 20, 5, 21},
    {5, 21, 5, 21, 6, 22, 6, 22, 6, 22, 7, 23, 7, 23, 7, 23},
    {8, 24, 8, 24, 8, 24, 9, 25, 9, 25, 9, 25, 10, 26, 10, 26},
    {10, 26, 11, 27, 11, 27, 11, 27, 12, 28, 12, 28, 12, 28, 13, 29},
    {13, 29, 13, 29, 14, 30, 14, 30, 14, 30, 15, 31, 15, 31, 15, 31},
};
static const uint16_t tr_m23[6] = {0xc30c, 0xc30, 0x30c3, 0xc30c, 0xc30, 0x30c3};
static const uint16_t tr_m45[6] = {0xc30, 0x30c3, 0xc30c, 0xc30, 0x30c3, 0xc30c};

/* word j = (bf16(lo[j]), bf16(hi[j])) */
INLINE TBF __m512i cvt_pair(__m512 lo, __m512 hi) {
    __m512i t = (__m512i)_mm512_cvtne2ps_pbh(hi, lo);
    return _mm512_permutexvar_epi16(_mm512_load_si512(ilv_idx), t);
}

INLINE __mmask16 mask_n(int n) {
    return n >= 16 ? (__mmask16)0xFFFF : n <= 0 ? (__mmask16)0 : (__mmask16)((1u << n) - 1);
}

TBF static void pack_b(int transB, const float *B, ptrdiff_t ldb, int k0, int kc, int n0, int nc,
                       int nr, float *out) {
    (void)nr;
    int np = (nc + NR - 1) / NR, kp = (kc + 1) / 2;
    for (int p = 0; p < np; p++) {
        int32_t *o = (int32_t *)(out + (size_t)p * kc * NR);
        int j0 = n0 + p * NR, w = nc - p * NR < NR ? nc - p * NR : NR;
        if (!transB) {
            for (int q = 0; q < kp; q++) {
                const float *r0 = B + (size_t)(k0 + 2 * q) * ldb + j0;
                int has1 = 2 * q + 1 < kc;
                for (int c = 0; c < 4; c++) {
                    __mmask16 m = mask_n(w - 16 * c);
                    __m512 x0 = _mm512_maskz_loadu_ps(m, r0 + 16 * c);
                    __m512 x1 =
                        has1 ? _mm512_maskz_loadu_ps(m, r0 + ldb + 16 * c) : _mm512_setzero_ps();
                    _mm512_store_si512(o + (size_t)q * NR + 16 * c, cvt_pair(x0, x1));
                }
            }
        } else {
            /* op(B)(k, j) = B[j * ldb + k]: transpose 32 k at a time through a small tile */
            float t[32][NR] __attribute__((aligned(64)));
            for (int kk = 0; kk < kc; kk += 32) {
                int kn = kc - kk < 32 ? kc - kk : 32;
                memset(t, 0, sizeof t);
                for (int j = 0; j < w; j++) {
                    const float *s = B + (size_t)(j0 + j) * ldb + k0 + kk;
                    for (int k = 0; k < kn; k++) t[k][j] = s[k];
                }
                for (int q = 0; q < (kn + 1) / 2; q++)
                    for (int c = 0; c < 4; c++)
                        _mm512_store_si512(o + (size_t)(kk / 2 + q) * NR + 16 * c,
                                           cvt_pair(_mm512_load_ps(&t[2 * q][16 * c]),
                                                    _mm512_load_ps(&t[2 * q + 1][16 * c])));
            }
        }
    }
}

TBF static void pack_a(int transA, const float *A, ptrdiff_t lda, int i0, int mc, int k0, int kc,
                       float *out) {
    int kp = (kc + 1) / 2;
    size_t ps = nrf_gemm_apanel_floats(kc, MR);
    for (int ir = 0; ir < mc; ir += MR) {
        int mr = mc - ir < MR ? mc - ir : MR;
        int32_t *o = (int32_t *)(out + ps * (size_t)(ir / MR));
        if (transA) {
            /* op(A)(i, k) = A[k * lda + i]: two k rows give the pairs of 6 columns at once */
            __mmask16 m = mask_n(mr);
            for (int q = 0; q < kp; q++) {
                const float *r0 = A + (size_t)(k0 + 2 * q) * lda + i0 + ir;
                __m512 x0 = _mm512_maskz_loadu_ps(m, r0);
                __m512 x1 =
                    2 * q + 1 < kc ? _mm512_maskz_loadu_ps(m, r0 + lda) : _mm512_setzero_ps();
                _mm512_mask_storeu_epi32(o + (size_t)q * MR, (__mmask16)0x3F, cvt_pair(x0, x1));
            }
        } else {
            /* rows of A: 32 consecutive k convert to 16 pairs; transpose 6 x 16 words */
            const float *r[MR];
            for (int i = 0; i < MR; i++)
                r[i] = A + (size_t)(i0 + ir + (i < mr ? i : mr - 1)) * lda + k0;
            for (int kk = 0; kk < kc; kk += 32) {
                __m512i t[MR];
                __mmask16 mlo = mask_n(kc - kk), mhi = mask_n(kc - kk - 16);
                for (int i = 0; i < MR; i++) {
                    __m512 lo = _mm512_maskz_loadu_ps(mlo, r[i] + kk);
                    __m512 hi = _mm512_maskz_loadu_ps(mhi, r[i] + kk + 16);
                    t[i] = i < mr ? (__m512i)_mm512_cvtne2ps_pbh(hi, lo) : _mm512_setzero_si512();
                }
                int nq = kp - kk / 2 < 16 ? kp - kk / 2 : 16;
                int32_t *oo = o + (size_t)(kk / 2) * MR;
                for (int v = 0; v < MR; v++) {
                    __m512i ix = _mm512_load_si512(tr_idx[v]);
                    __m512i x = _mm512_permutex2var_epi32(t[0], ix, t[1]);
                    x = _mm512_mask_blend_epi32(tr_m23[v], x,
                                                _mm512_permutex2var_epi32(t[2], ix, t[3]));
                    x = _mm512_mask_blend_epi32(tr_m45[v], x,
                                                _mm512_permutex2var_epi32(t[4], ix, t[5]));
                    _mm512_mask_storeu_epi32(oo + 16 * v, mask_n(nq * MR - 16 * v), x);
                }
            }
        }
    }
}

INLINE TBF void body(const int NV, const int FULL, int kc, const float *a, const float *bp,
                     float *c, ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    if (kc < 1) __builtin_unreachable();
    const int32_t *ap = (const int32_t *)a;
    int kp = (kc + 1) / 2;
    __m512 acc[MR][4];
    for (int i = 0; i < MR; i++)
        for (int j = 0; j < NV; j++) acc[i][j] = _mm512_setzero_ps();
    for (int q = 0; q < kp; q++) {
        __m512bh b[4];
        for (int j = 0; j < NV; j++)
            b[j] = (__m512bh)_mm512_load_si512(bp + (size_t)q * NR + 16 * j);
        for (int i = 0; i < MR; i++) {
            __m512bh av = (__m512bh)_mm512_set1_epi32(ap[q * MR + i]);
            for (int j = 0; j < NV; j++) acc[i][j] = _mm512_dpbf16_ps(acc[i][j], av, b[j]);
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
            __mmask16 m = j < NV - 1 ? (__mmask16)0xFFFF : lm;
            __m512 v;
            if (beta == 0.0f)
                v = _mm512_mul_ps(acc[i][j], va);
            else
                v = _mm512_fmadd_ps(acc[i][j], va,
                                    _mm512_mul_ps(_mm512_maskz_loadu_ps(m, cr + 16 * j), vb));
            _mm512_mask_storeu_ps(cr + 16 * j, m, v);
        }
    }
}

TBF static void kern(int kc, const float *a, ptrdiff_t lda, const float *bp, float *c,
                     ptrdiff_t ldc, int mr, int nr, float alpha, float beta) {
    (void)lda;
    switch ((nr + 15) >> 4) {
    case 4:
        if (mr == MR)
            body(4, 1, kc, a, bp, c, ldc, mr, nr, alpha, beta);
        else
            body(4, 0, kc, a, bp, c, ldc, mr, nr, alpha, beta);
        break;
    case 3:
        body(3, 0, kc, a, bp, c, ldc, mr, nr, alpha, beta);
        break;
    case 2:
        body(2, 0, kc, a, bp, c, ldc, mr, nr, alpha, beta);
        break;
    default:
        body(1, 0, kc, a, bp, c, ldc, mr, nr, alpha, beta);
        break;
    }
}

static const nrf_gemm_arch arch = {
    .mr = MR,
    .nr = NR,
    .kc_max = 256,
    .mc = 96,
    .nc = 256,
    .kpair = 1,
    .kern_n = kern,
    .kern_t = kern,
    .pack = pack_b,
    .pack_a = pack_a,
};

const nrf_gemm_arch *nrf_gemm_arch_bf16(void) {
    return &arch;
}
