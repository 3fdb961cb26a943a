/* AVX-512 hash-grid kernels for one level over a run of samples.
 *
 * Per block of 16 samples the coordinates are deinterleaved and clamped, and the 8 corner
 * table offsets and trilinear weights are computed in zmm registers and parked in two small
 * stack arrays. The table is then read per (sample, corner) with one scalar / xmm / ymm load
 * of the entry's F floats: on Zen 5 plain loads sustain a higher random-access rate than
 * vgatherdps / vgatherdpd (measured: ~1.5-2.5x in L1/L2, and they keep more misses in flight
 * out of L3 and DRAM), so gathers are used only for F = 1. Where a level's table is larger
 * than the L2, the offsets of block b + 1 are computed, and prefetched, before block b is
 * read, which hides most of the L3 / DRAM latency.
 *
 * Arithmetic is the reference's, operation for operation (mul then add, no FMA), so results
 * are bit-identical to the portable path. */
#include "field/hashgrid.h"

#include <immintrin.h>

#define T512 __attribute__((target("avx512f,avx512bw,avx512vl,avx512dq,prfchw")))
#define INLINE static inline __attribute__((always_inline))

#define P1 2654435761u
#define P2 805459861u

typedef struct {
    int32_t off[8][16]; /* float offsets into the level's table */
    float w[8][16];     /* trilinear weights */
} block_buf;

/* x [m][3] (m <= 16) -> clamped x, y, z of 16 lanes (lanes >= m are 0). */
INLINE T512 void load_xyz(const float *x, int m, __m512 *px, __m512 *py, __m512 *pz) {
    __m512 v0, v1, v2;
    if (m >= 16) {
        v0 = _mm512_loadu_ps(x);
        v1 = _mm512_loadu_ps(x + 16);
        v2 = _mm512_loadu_ps(x + 32);
    } else {
        int k = 3 * m;
        int k0 = k < 16 ? k : 16, k1 = k - 16 < 0 ? 0 : (k - 16 < 16 ? k - 16 : 16);
        int k2 = k - 32 < 0 ? 0 : k - 32;
        v0 = _mm512_maskz_loadu_ps((__mmask16)((1u << k0) - 1), x);
        v1 = _mm512_maskz_loadu_ps((__mmask16)((1u << k1) - 1), x + 16);
        v2 = _mm512_maskz_loadu_ps((__mmask16)((1u << k2) - 1), x + 32);
    }
    const __m512i ix = _mm512_setr_epi32(0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30, 0, 0, 0, 0, 0);
    const __m512i jx = _mm512_setr_epi32(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 4, 7, 10, 13);
    const __m512i iy = _mm512_setr_epi32(1, 4, 7, 10, 13, 16, 19, 22, 25, 28, 31, 0, 0, 0, 0, 0);
    const __m512i jy = _mm512_setr_epi32(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 2, 5, 8, 11, 14);
    const __m512i iz = _mm512_setr_epi32(2, 5, 8, 11, 14, 17, 20, 23, 26, 29, 0, 0, 0, 0, 0, 0);
    const __m512i jz = _mm512_setr_epi32(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 3, 6, 9, 12, 15);
    __m512 X = _mm512_permutex2var_ps(v0, ix, v1);
    __m512 Y = _mm512_permutex2var_ps(v0, iy, v1);
    __m512 Z = _mm512_permutex2var_ps(v0, iz, v1);
    X = _mm512_mask_permutexvar_ps(X, (__mmask16)0xF800, jx, v2);
    Y = _mm512_mask_permutexvar_ps(Y, (__mmask16)0xF800, jy, v2);
    Z = _mm512_mask_permutexvar_ps(Z, (__mmask16)0xFC00, jz, v2);
    const __m512 zero = _mm512_setzero_ps(), one = _mm512_set1_ps(1.0f);
    /* max(v, 0) returns 0 for NaN, like the reference's v > 0 ? v : 0 */
    *px = _mm512_min_ps(_mm512_max_ps(X, zero), one);
    *py = _mm512_min_ps(_mm512_max_ps(Y, zero), one);
    *pz = _mm512_min_ps(_mm512_max_ps(Z, zero), one);
}

INLINE T512 void axis(__m512 p, __m512 scale, __m512i rm1, __m512i *c, __m512 *w) {
    __m512 f = _mm512_mul_ps(p, scale);
    __m512i ci = _mm512_min_epi32(_mm512_cvttps_epi32(f), rm1);
    *c = ci;
    *w = _mm512_sub_ps(f, _mm512_cvtepi32_ps(ci));
}

/* Offsets (in floats, entry << log2 F) and weights of the 8 corners of 16 samples. */
INLINE T512 void corners(const nrf_hashgrid_level *lv, __m512 px, __m512 py, __m512 pz,
                         __m512i off[8], __m512 w[8]) {
    const __m512 scale = _mm512_set1_ps((float)lv->res);
    const __m512i rm1 = _mm512_set1_epi32(lv->res - 1);
    __m512i cx, cy, cz;
    __m512 wx1, wy1, wz1;
    axis(px, scale, rm1, &cx, &wx1);
    axis(py, scale, rm1, &cy, &wy1);
    axis(pz, scale, rm1, &cz, &wz1);
    const __m128i sh = _mm_cvtsi32_si128(lv->log2_feat);
    if (lv->dense) {
        __m512i s1 = _mm512_set1_epi32((int)lv->stride1), s2 = _mm512_set1_epi32((int)lv->stride2);
        __m512i b = _mm512_add_epi32(
            cx, _mm512_add_epi32(_mm512_mullo_epi32(cy, s1), _mm512_mullo_epi32(cz, s2)));
        b = _mm512_sll_epi32(b, sh);
        __m512i d1 = _mm512_sll_epi32(_mm512_set1_epi32(1), sh);
        __m512i dy = _mm512_sll_epi32(s1, sh), dz = _mm512_sll_epi32(s2, sh);
        off[0] = b;
        off[1] = _mm512_add_epi32(b, d1);
        off[2] = _mm512_add_epi32(b, dy);
        off[3] = _mm512_add_epi32(off[2], d1);
        for (int c = 0; c < 4; c++) off[4 + c] = _mm512_add_epi32(off[c], dz);
    } else {
        const __m512i p1 = _mm512_set1_epi32((int)P1), p2 = _mm512_set1_epi32((int)P2);
        const __m512i mask = _mm512_set1_epi32((int)lv->mask);
        __m512i hx[2], hy[2], hz[2];
        hx[0] = cx;
        hx[1] = _mm512_add_epi32(cx, _mm512_set1_epi32(1));
        hy[0] = _mm512_mullo_epi32(cy, p1);
        hy[1] = _mm512_add_epi32(hy[0], p1);
        hz[0] = _mm512_mullo_epi32(cz, p2);
        hz[1] = _mm512_add_epi32(hz[0], p2);
        for (int c = 0; c < 8; c++) {
            __m512i h = _mm512_xor_si512(_mm512_xor_si512(hx[c & 1], hy[(c >> 1) & 1]), hz[c >> 2]);
            off[c] = _mm512_sll_epi32(_mm512_and_si512(h, mask), sh);
        }
    }
    const __m512 one = _mm512_set1_ps(1.0f);
    __m512 wx[2] = {_mm512_sub_ps(one, wx1), wx1}, wy[2] = {_mm512_sub_ps(one, wy1), wy1};
    __m512 wz[2] = {_mm512_sub_ps(one, wz1), wz1};
    for (int c = 0; c < 4; c++) {
        __m512 wxy = _mm512_mul_ps(wx[c & 1], wy[c >> 1]);
        w[c] = _mm512_mul_ps(wxy, wz[0]);
        w[c + 4] = _mm512_mul_ps(wxy, wz[1]);
    }
}

INLINE T512 void prep_block(const nrf_hashgrid_level *lv, const float *x, int m, block_buf *bb,
                            const float *pf_base, int pf_write) {
    __m512 px, py, pz;
    __m512i off[8];
    __m512 w[8];
    load_xyz(x, m, &px, &py, &pz);
    corners(lv, px, py, pz, off, w);
    for (int c = 0; c < 8; c++) {
        _mm512_store_si512((void *)bb->off[c], off[c]);
        _mm512_store_ps(bb->w[c], w[c]);
    }
    if (pf_base) {
        for (int c = 0; c < 8; c++)
            for (int s = 0; s < m; s++) {
                if (pf_write)
                    __builtin_prefetch(pf_base + bb->off[c][s], 1, 3);
                else
                    __builtin_prefetch(pf_base + bb->off[c][s], 0, 3);
            }
    }
}

/* ---------------------------------------------------------------- forward -------------- */

INLINE T512 void fwd_read(const int F, const float *t, const block_buf *bb, int m, float *out,
                          ptrdiff_t ld) {
    if (F == 1) {
        for (int s = 0; s < m; s++) {
            float acc = t[bb->off[0][s]] * bb->w[0][s];
            for (int c = 1; c < 8; c++) acc = acc + t[bb->off[c][s]] * bb->w[c][s];
            out[s * ld] = acc;
        }
    } else if (F == 2) {
        for (int s = 0; s < m; s++) {
            __m128 acc = _mm_mul_ps(_mm_castpd_ps(_mm_load_sd((const double *)(t + bb->off[0][s]))),
                                    _mm_set1_ps(bb->w[0][s]));
            for (int c = 1; c < 8; c++) {
                __m128 v = _mm_castpd_ps(_mm_load_sd((const double *)(t + bb->off[c][s])));
                acc = _mm_add_ps(acc, _mm_mul_ps(v, _mm_set1_ps(bb->w[c][s])));
            }
            _mm_store_sd((double *)(out + s * ld), _mm_castps_pd(acc));
        }
    } else if (F == 4) {
        for (int s = 0; s < m; s++) {
            __m128 acc = _mm_mul_ps(_mm_loadu_ps(t + bb->off[0][s]), _mm_set1_ps(bb->w[0][s]));
            for (int c = 1; c < 8; c++)
                acc = _mm_add_ps(
                    acc, _mm_mul_ps(_mm_loadu_ps(t + bb->off[c][s]), _mm_set1_ps(bb->w[c][s])));
            _mm_storeu_ps(out + s * ld, acc);
        }
    } else {
        for (int s = 0; s < m; s++) {
            __m256 acc =
                _mm256_mul_ps(_mm256_loadu_ps(t + bb->off[0][s]), _mm256_set1_ps(bb->w[0][s]));
            for (int c = 1; c < 8; c++)
                acc = _mm256_add_ps(acc, _mm256_mul_ps(_mm256_loadu_ps(t + bb->off[c][s]),
                                                       _mm256_set1_ps(bb->w[c][s])));
            _mm256_storeu_ps(out + s * ld, acc);
        }
    }
}

INLINE T512 void fwd_run(const int F, const nrf_hashgrid_level *lv, int n, const float *x,
                         float *out, ptrdiff_t ld) {
    const float *t = lv->table;
    const float *pf = lv->prefetch ? t : 0;
    block_buf bb[2] __attribute__((aligned(64)));
    int cur = 0;
    int m0 = n < 16 ? n : 16;
    prep_block(lv, x, m0, &bb[0], 0, 0);
    for (int i = 0; i < n; i += 16) {
        int m = n - i < 16 ? n - i : 16;
        if (i + 16 < n) {
            int mn = n - i - 16 < 16 ? n - i - 16 : 16;
            prep_block(lv, x + 3 * (i + 16), mn, &bb[cur ^ 1], pf, 0);
        }
        fwd_read(F, t, &bb[cur], m, out + i * ld, ld);
        cur ^= 1;
    }
}

T512 void nrf_hashgrid_fwd_level_avx512(const nrf_hashgrid_level *lv, int n, const float *x,
                                        float *out, int ld_out) {
    switch (lv->log2_feat) {
    case 0:
        fwd_run(1, lv, n, x, out, ld_out);
        break;
    case 1:
        fwd_run(2, lv, n, x, out, ld_out);
        break;
    case 2:
        fwd_run(4, lv, n, x, out, ld_out);
        break;
    default:
        fwd_run(8, lv, n, x, out, ld_out);
        break;
    }
}

/* ---------------------------------------------------------------- backward ------------- */

INLINE T512 void bwd_write(const int F, float *t, const block_buf *bb, int m, const float *g,
                           ptrdiff_t ld) {
    if (F == 1) {
        for (int s = 0; s < m; s++) {
            float d = g[s * ld];
            for (int c = 0; c < 8; c++) {
                float *p = t + bb->off[c][s];
                *p = *p + bb->w[c][s] * d;
            }
        }
    } else if (F == 2) {
        for (int s = 0; s < m; s++) {
            __m128 d = _mm_castpd_ps(_mm_load_sd((const double *)(g + s * ld)));
            for (int c = 0; c < 8; c++) {
                double *p = (double *)(t + bb->off[c][s]);
                __m128 v = _mm_castpd_ps(_mm_load_sd(p));
                v = _mm_add_ps(v, _mm_mul_ps(_mm_set1_ps(bb->w[c][s]), d));
                _mm_store_sd(p, _mm_castps_pd(v));
            }
        }
    } else if (F == 4) {
        for (int s = 0; s < m; s++) {
            __m128 d = _mm_loadu_ps(g + s * ld);
            for (int c = 0; c < 8; c++) {
                float *p = t + bb->off[c][s];
                _mm_storeu_ps(p,
                              _mm_add_ps(_mm_loadu_ps(p), _mm_mul_ps(_mm_set1_ps(bb->w[c][s]), d)));
            }
        }
    } else {
        for (int s = 0; s < m; s++) {
            __m256 d = _mm256_loadu_ps(g + s * ld);
            for (int c = 0; c < 8; c++) {
                float *p = t + bb->off[c][s];
                _mm256_storeu_ps(p, _mm256_add_ps(_mm256_loadu_ps(p),
                                                  _mm256_mul_ps(_mm256_set1_ps(bb->w[c][s]), d)));
            }
        }
    }
}

INLINE T512 void bwd_run(const int F, const nrf_hashgrid_level *lv, int n, const float *x,
                         const float *g, ptrdiff_t ld) {
    float *t = lv->dtable;
    const float *pf = lv->prefetch ? t : 0;
    block_buf bb[2] __attribute__((aligned(64)));
    int cur = 0;
    int m0 = n < 16 ? n : 16;
    prep_block(lv, x, m0, &bb[0], 0, 1);
    for (int i = 0; i < n; i += 16) {
        int m = n - i < 16 ? n - i : 16;
        if (i + 16 < n) {
            int mn = n - i - 16 < 16 ? n - i - 16 : 16;
            prep_block(lv, x + 3 * (i + 16), mn, &bb[cur ^ 1], pf, 1);
        }
        bwd_write(F, t, &bb[cur], m, g + i * ld, ld);
        cur ^= 1;
    }
}

T512 void nrf_hashgrid_bwd_level_avx512(const nrf_hashgrid_level *lv, int n, const float *x,
                                        const float *d_out, int ld) {
    switch (lv->log2_feat) {
    case 0:
        bwd_run(1, lv, n, x, d_out, ld);
        break;
    case 1:
        bwd_run(2, lv, n, x, d_out, ld);
        break;
    case 2:
        bwd_run(4, lv, n, x, d_out, ld);
        break;
    default:
        bwd_run(8, lv, n, x, d_out, ld);
        break;
    }
}
