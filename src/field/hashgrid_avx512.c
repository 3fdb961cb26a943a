/* AVX-512 and AVX2 hash-grid kernels: one level over a run of samples.
 *
 * Two stages per block of 16 samples (the AVX2 build differs only in the prep, done as two
 * halves of 8 in ymm; the per-sample stage uses 128/256-bit operations and is shared):
 *  - prep (zmm, 16 samples per vector): deinterleave and clamp x; cell and fractional position
 *    per axis; the table offsets (entry << log2 F) of the four corners (0,j,k) and the x-pair
 *    delta (corner (1,j,k) = corner (0,j,k) ^ ((cx ^ (cx+1)) & mask); dense levels: the base
 *    entry only, the rest are fixed strides); the x weights 1 - wx, wx and the four yz weights
 *    wy' * wz'. Parked in a small ring of stack blocks.
 *  - read / update (per sample): corners are handled in x-pairs: corner (0,j,k) and (1,j,k)
 *    share one vector of 2F floats [c0 | c1], weighted by [1-wx | wx] * (wy' wz'). On a dense
 *    level the pair is adjacent in memory (one load, or one read-modify-write); on a hashed
 *    level it is two loads into the two halves. On Zen 5 plain loads sustain a far higher
 *    random-access rate than vgatherdps / vgatherdpd (measured ~0.4 vs ~2 cycles per element
 *    out of L1), so there are no gathers; the kernel is bound by load throughput in cache and
 *    by the L3 / DRAM random-access rate beyond it.
 *  - where a level's table exceeds 256 KB, the corners of block b + PF_BLOCKS are prefetched
 *    (prefetcht0 / prefetchw) while block b is read, which hides most of the L3 / DRAM latency
 *    (2x at 2^19 entries).
 *
 * Arithmetic is the reference's (hashgrid.c corners1 / fwd_level_c / bwd_level_c) operation
 * for operation: weights wx' * (wy' * wz'), forward sum ((c0 + c2) + (c4 + c6)) + ((c1 + c3) +
 * (c5 + c7)), backward d = d + w * g per corner in corner order; no FMA. Results are
 * bit-identical to the portable path. */
#include "field/hashgrid.h"

/* The documented arithmetic has no fused multiply-add: keep it under -ffp-contract=fast
 * (the GNU-mode default) too, so that every path stays bit-identical. */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#else
#pragma GCC optimize("fp-contract=off")
#endif

#include <immintrin.h>
#include <string.h>

#define T512 __attribute__((target("avx512f,avx512bw,avx512vl,avx512dq,avx2,prfchw")))

/* Two adjacent floats as one 8-byte lane, without an aligned-double access (table rows are only
 * 4-byte aligned): memcpy compiles to the same movsd/movq. */
static inline __m128 ld2(const float *p) {
    double d;
    memcpy(&d, p, sizeof d);
    return _mm_castpd_ps(_mm_set_sd(d));
}
static inline __m128 ld2dup(const float *p) {
    double d;
    memcpy(&d, p, sizeof d);
    return _mm_castpd_ps(_mm_set1_pd(d));
}
static inline void st2lo(float *p, __m128 v) {
    double d = _mm_cvtsd_f64(_mm_castps_pd(v));
    memcpy(p, &d, sizeof d);
}
static inline void st2hi(float *p, __m128 v) {
    st2lo(p, _mm_movehl_ps(v, v));
}
/* AVX2 path: no prfchw (prefetch for write falls back to prefetcht0 there) */
#define T256 __attribute__((target("avx2")))
#define INLINE static inline __attribute__((always_inline))

#define P1 2654435761u
#define P2 805459861u

/* Prefetch distance in blocks of 16 samples (measured: 2 beats 1 and 4; prefetcht0 beats
 * prefetcht1 / t2 / nta), and the ring of prepared blocks (a power of two > PF_BLOCKS). */
enum { PF_BLOCKS = 2, RING = 4 };

typedef struct {
    uint32_t hx[16];        /* dense: base entry << log2 F; hashed: x-pair delta << log2 F */
    uint32_t o[4][16];      /* hashed: offsets of the corners (0, j, k), q = j + 2k */
    float wx0[16], wx1[16]; /* 1 - wx, wx */
    float wyz[4][16];       /* wy' * wz' for (j, k) = (q & 1, q >> 1) */
} blk;

typedef struct {
    const float *t;      /* table (forward) or gradient table (backward) */
    uint32_t p1, p2, p3; /* dense: pair offsets (res+1) F, (res+1)^2 F, their sum */
} kc;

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

INLINE T512 void prep512(const int DENSE, const nrf_hashgrid_level *lv, const float *x, int m,
                         blk *b) {
    __m512 px, py, pz;
    load_xyz(x, m, &px, &py, &pz);
    const __m512 scale = _mm512_set1_ps((float)lv->res);
    const __m512i rm1 = _mm512_set1_epi32(lv->res - 1);
    __m512i cx, cy, cz;
    __m512 wx, wy, wz;
    axis(px, scale, rm1, &cx, &wx);
    axis(py, scale, rm1, &cy, &wy);
    axis(pz, scale, rm1, &cz, &wz);
    const __m128i sh = _mm_cvtsi32_si128(lv->log2_feat);
    if (DENSE) {
        __m512i s1 = _mm512_set1_epi32((int)lv->stride1), s2 = _mm512_set1_epi32((int)lv->stride2);
        __m512i base = _mm512_add_epi32(
            cx, _mm512_add_epi32(_mm512_mullo_epi32(cy, s1), _mm512_mullo_epi32(cz, s2)));
        _mm512_store_si512((void *)b->hx, _mm512_sll_epi32(base, sh));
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
        /* corner (1,j,k) = corner (0,j,k) ^ ((cx ^ (cx + 1)) & mask), the same for all j, k */
        for (int q = 0; q < 4; q++) {
            __m512i h = _mm512_xor_si512(_mm512_xor_si512(cx, hy[q & 1]), hz[q >> 1]);
            _mm512_store_si512((void *)b->o[q], _mm512_sll_epi32(_mm512_and_si512(h, mask), sh));
        }
        __m512i dx = _mm512_and_si512(_mm512_xor_si512(hx[0], hx[1]), mask);
        _mm512_store_si512((void *)b->hx, _mm512_sll_epi32(dx, sh));
    }
    const __m512 one = _mm512_set1_ps(1.0f);
    __m512 wy0 = _mm512_sub_ps(one, wy), wz0 = _mm512_sub_ps(one, wz);
    _mm512_store_ps(b->wx0, _mm512_sub_ps(one, wx));
    _mm512_store_ps(b->wx1, wx);
    _mm512_store_ps(b->wyz[0], _mm512_mul_ps(wy0, wz0));
    _mm512_store_ps(b->wyz[1], _mm512_mul_ps(wy, wz0));
    _mm512_store_ps(b->wyz[2], _mm512_mul_ps(wy0, wz));
    _mm512_store_ps(b->wyz[3], _mm512_mul_ps(wy, wz));
}

/* Float offsets of the 8 corners of sample s (hashed), or of the 4 x-pairs (dense: o[2q]). */
INLINE void offsets(const int DENSE, const kc *k, const blk *b, int s, uint32_t o[8]) {
    if (DENSE) {
        uint32_t base = b->hx[s];
        o[0] = base, o[2] = base + k->p1, o[4] = base + k->p2, o[6] = base + k->p3;
        o[1] = o[3] = o[5] = o[7] = 0;
    } else {
        uint32_t dx = b->hx[s];
        for (int q = 0; q < 4; q++) o[2 * q] = b->o[q][s], o[2 * q + 1] = b->o[q][s] ^ dx;
    }
}

INLINE void prefetch_block(const int F, const int DENSE, const int WRITE, const kc *k,
                           const blk *b) {
    for (int s = 0; s < 16; s++) {
        uint32_t o[8];
        offsets(DENSE, k, b, s, o);
        for (int c = 0; c < 8; c += DENSE ? 2 : 1) {
            if (WRITE)
                __builtin_prefetch(k->t + o[c], 1, 3);
            else
                __builtin_prefetch(k->t + o[c], 0, 3);
            if (DENSE && F == 8) {
                if (WRITE)
                    __builtin_prefetch(k->t + o[c] + 8, 1, 3);
                else
                    __builtin_prefetch(k->t + o[c] + 8, 0, 3);
            }
        }
    }
}

/* ---------------------------------------------------------------- forward -------------- */

INLINE T256 void fwd_sample(const int F, const int DENSE, const kc *k, const blk *b, int s,
                            float *out) {
    uint32_t o[8];
    offsets(DENSE, k, b, s, o);
    const float *t = k->t;
    if (F == 1) {
        __m128 a = _mm_unpacklo_ps(_mm_load_ss(b->wx0 + s), _mm_load_ss(b->wx1 + s));
        __m128 p[4];
        for (int q = 0; q < 4; q++) {
            __m128 d =
                DENSE ? ld2(t + o[2 * q])
                      : _mm_unpacklo_ps(_mm_load_ss(t + o[2 * q]), _mm_load_ss(t + o[2 * q + 1]));
            p[q] = _mm_mul_ps(d, _mm_mul_ps(a, _mm_set1_ps(b->wyz[q][s])));
        }
        __m128 S = _mm_add_ps(_mm_add_ps(p[0], p[1]), _mm_add_ps(p[2], p[3]));
        _mm_store_ss(out, _mm_add_ss(S, _mm_movehdup_ps(S)));
    } else if (F == 2) {
        __m128 a = _mm_blend_ps(_mm_set1_ps(b->wx0[s]), _mm_set1_ps(b->wx1[s]), 0xC);
        __m128 p[4];
        for (int q = 0; q < 4; q++) {
            __m128 d;
            if (DENSE)
                d = _mm_loadu_ps(t + o[2 * q]);
            else
                d = _mm_loadh_pi(ld2(t + o[2 * q]), (const __m64 *)(t + o[2 * q + 1]));
            p[q] = _mm_mul_ps(d, _mm_mul_ps(a, _mm_set1_ps(b->wyz[q][s])));
        }
        __m128 S = _mm_add_ps(_mm_add_ps(p[0], p[1]), _mm_add_ps(p[2], p[3]));
        st2lo(out, _mm_add_ps(S, _mm_movehl_ps(S, S)));
    } else if (F == 4) {
        __m256 a = _mm256_blend_ps(_mm256_set1_ps(b->wx0[s]), _mm256_set1_ps(b->wx1[s]), 0xF0);
        __m256 p[4];
        for (int q = 0; q < 4; q++) {
            __m256 d;
            if (DENSE)
                d = _mm256_loadu_ps(t + o[2 * q]);
            else
                d = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(t + o[2 * q])),
                                         _mm_loadu_ps(t + o[2 * q + 1]), 1);
            p[q] = _mm256_mul_ps(d, _mm256_mul_ps(a, _mm256_set1_ps(b->wyz[q][s])));
        }
        __m256 S = _mm256_add_ps(_mm256_add_ps(p[0], p[1]), _mm256_add_ps(p[2], p[3]));
        _mm_storeu_ps(out, _mm_add_ps(_mm256_castps256_ps128(S), _mm256_extractf128_ps(S, 1)));
    } else {
        /* the pair as two ymm: [c0] and [c1] */
        __m256 a0 = _mm256_set1_ps(b->wx0[s]), a1 = _mm256_set1_ps(b->wx1[s]);
        __m256 p0[4], p1[4];
        for (int q = 0; q < 4; q++) {
            const float *d0 = t + o[2 * q], *d1 = DENSE ? d0 + 8 : t + o[2 * q + 1];
            __m256 wq = _mm256_set1_ps(b->wyz[q][s]);
            p0[q] = _mm256_mul_ps(_mm256_loadu_ps(d0), _mm256_mul_ps(a0, wq));
            p1[q] = _mm256_mul_ps(_mm256_loadu_ps(d1), _mm256_mul_ps(a1, wq));
        }
        __m256 S0 = _mm256_add_ps(_mm256_add_ps(p0[0], p0[1]), _mm256_add_ps(p0[2], p0[3]));
        __m256 S1 = _mm256_add_ps(_mm256_add_ps(p1[0], p1[1]), _mm256_add_ps(p1[2], p1[3]));
        _mm256_storeu_ps(out, _mm256_add_ps(S0, S1));
    }
}

/* ---------------------------------------------------------------- backward ------------- */

INLINE T256 void bwd_sample(const int F, const int DENSE, const kc *k, const blk *b, int s,
                            const float *g) {
    uint32_t o[8];
    offsets(DENSE, k, b, s, o);
    float *t = (float *)k->t;
    if (F == 1) {
        __m128 a = _mm_unpacklo_ps(_mm_load_ss(b->wx0 + s), _mm_load_ss(b->wx1 + s));
        __m128 G = _mm_set1_ps(*g);
        for (int q = 0; q < 4; q++) {
            __m128 u = _mm_mul_ps(_mm_mul_ps(a, _mm_set1_ps(b->wyz[q][s])), G);
            if (DENSE) {
                float *p = t + o[2 * q];
                st2lo(p, _mm_add_ps(ld2(p), u));
            } else {
                float *p0 = t + o[2 * q], *p1 = t + o[2 * q + 1];
                __m128 v = _mm_add_ps(_mm_unpacklo_ps(_mm_load_ss(p0), _mm_load_ss(p1)), u);
                _mm_store_ss(p0, v);
                _mm_store_ss(p1, _mm_movehdup_ps(v));
            }
        }
    } else if (F == 2) {
        __m128 a = _mm_blend_ps(_mm_set1_ps(b->wx0[s]), _mm_set1_ps(b->wx1[s]), 0xC);
        __m128 G = ld2dup(g);
        for (int q = 0; q < 4; q++) {
            __m128 u = _mm_mul_ps(_mm_mul_ps(a, _mm_set1_ps(b->wyz[q][s])), G);
            if (DENSE) {
                float *p = t + o[2 * q];
                _mm_storeu_ps(p, _mm_add_ps(_mm_loadu_ps(p), u));
            } else {
                float *p0 = t + o[2 * q], *p1 = t + o[2 * q + 1];
                __m128 v = _mm_loadh_pi(ld2(p0), (const __m64 *)p1);
                v = _mm_add_ps(v, u);
                st2lo(p0, v);
                st2hi(p1, v);
            }
        }
    } else if (F == 4) {
        __m256 a = _mm256_blend_ps(_mm256_set1_ps(b->wx0[s]), _mm256_set1_ps(b->wx1[s]), 0xF0);
        __m256 G = _mm256_broadcast_ps((const __m128 *)g);
        for (int q = 0; q < 4; q++) {
            __m256 u = _mm256_mul_ps(_mm256_mul_ps(a, _mm256_set1_ps(b->wyz[q][s])), G);
            if (DENSE) {
                float *p = t + o[2 * q];
                _mm256_storeu_ps(p, _mm256_add_ps(_mm256_loadu_ps(p), u));
            } else {
                float *p0 = t + o[2 * q], *p1 = t + o[2 * q + 1];
                __m256 v = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(p0)),
                                                _mm_loadu_ps(p1), 1);
                v = _mm256_add_ps(v, u);
                _mm_storeu_ps(p0, _mm256_castps256_ps128(v));
                _mm_storeu_ps(p1, _mm256_extractf128_ps(v, 1));
            }
        }
    } else {
        __m256 a0 = _mm256_set1_ps(b->wx0[s]), a1 = _mm256_set1_ps(b->wx1[s]);
        __m256 G = _mm256_loadu_ps(g);
        for (int q = 0; q < 4; q++) {
            __m256 wq = _mm256_set1_ps(b->wyz[q][s]);
            float *p0 = t + o[2 * q], *p1 = DENSE ? p0 + 8 : t + o[2 * q + 1];
            __m256 u0 = _mm256_mul_ps(_mm256_mul_ps(a0, wq), G);
            __m256 u1 = _mm256_mul_ps(_mm256_mul_ps(a1, wq), G);
            _mm256_storeu_ps(p0, _mm256_add_ps(_mm256_loadu_ps(p0), u0));
            _mm256_storeu_ps(p1, _mm256_add_ps(_mm256_loadu_ps(p1), u1));
        }
    }
}

/* ---------------------------------------------------------------- AVX2 prep ------------ */

/* The same block from two halves of 8 samples in ymm registers. */
INLINE T256 void prep256_half(const int DENSE, const nrf_hashgrid_level *lv, const float *x, int m,
                              blk *b, int h) {
    __m256 v0, v1, v2;
    if (m >= 8) {
        v0 = _mm256_loadu_ps(x);
        v1 = _mm256_loadu_ps(x + 8);
        v2 = _mm256_loadu_ps(x + 16);
    } else {
        float tmp[24] __attribute__((aligned(32)));
        for (int i = 0; i < 24; i++) tmp[i] = i < 3 * m ? x[i] : 0.0f;
        v0 = _mm256_load_ps(tmp);
        v1 = _mm256_load_ps(tmp + 8);
        v2 = _mm256_load_ps(tmp + 16);
    }
    /* blend the three registers so each lane holds a wanted element, then permute */
    __m256 X = _mm256_blend_ps(_mm256_blend_ps(v0, v1, 0x92), v2, 0x24);
    __m256 Y = _mm256_blend_ps(_mm256_blend_ps(v0, v1, 0x24), v2, 0x49);
    __m256 Z = _mm256_blend_ps(_mm256_blend_ps(v0, v1, 0x49), v2, 0x92);
    X = _mm256_permutevar8x32_ps(X, _mm256_setr_epi32(0, 3, 6, 1, 4, 7, 2, 5));
    Y = _mm256_permutevar8x32_ps(Y, _mm256_setr_epi32(1, 4, 7, 2, 5, 0, 3, 6));
    Z = _mm256_permutevar8x32_ps(Z, _mm256_setr_epi32(2, 5, 0, 3, 6, 1, 4, 7));
    const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.0f);
    const __m256 scale = _mm256_set1_ps((float)lv->res);
    const __m256i rm1 = _mm256_set1_epi32(lv->res - 1);
    __m256 P[3] = {X, Y, Z}, w[3];
    __m256i c[3];
    for (int a = 0; a < 3; a++) {
        __m256 f = _mm256_mul_ps(_mm256_min_ps(_mm256_max_ps(P[a], zero), one), scale);
        c[a] = _mm256_min_epi32(_mm256_cvttps_epi32(f), rm1);
        w[a] = _mm256_sub_ps(f, _mm256_cvtepi32_ps(c[a]));
    }
    const __m128i sh = _mm_cvtsi32_si128(lv->log2_feat);
    if (DENSE) {
        __m256i s1 = _mm256_set1_epi32((int)lv->stride1), s2 = _mm256_set1_epi32((int)lv->stride2);
        __m256i base = _mm256_add_epi32(
            c[0], _mm256_add_epi32(_mm256_mullo_epi32(c[1], s1), _mm256_mullo_epi32(c[2], s2)));
        _mm256_store_si256((__m256i *)(b->hx + 8 * h), _mm256_sll_epi32(base, sh));
    } else {
        const __m256i p1 = _mm256_set1_epi32((int)P1), p2 = _mm256_set1_epi32((int)P2);
        const __m256i mask = _mm256_set1_epi32((int)lv->mask);
        __m256i hy[2], hz[2];
        hy[0] = _mm256_mullo_epi32(c[1], p1);
        hy[1] = _mm256_add_epi32(hy[0], p1);
        hz[0] = _mm256_mullo_epi32(c[2], p2);
        hz[1] = _mm256_add_epi32(hz[0], p2);
        for (int q = 0; q < 4; q++) {
            __m256i e = _mm256_xor_si256(_mm256_xor_si256(c[0], hy[q & 1]), hz[q >> 1]);
            _mm256_store_si256((__m256i *)(b->o[q] + 8 * h),
                               _mm256_sll_epi32(_mm256_and_si256(e, mask), sh));
        }
        __m256i x1 = _mm256_add_epi32(c[0], _mm256_set1_epi32(1));
        __m256i dx = _mm256_and_si256(_mm256_xor_si256(c[0], x1), mask);
        _mm256_store_si256((__m256i *)(b->hx + 8 * h), _mm256_sll_epi32(dx, sh));
    }
    __m256 wy0 = _mm256_sub_ps(one, w[1]), wz0 = _mm256_sub_ps(one, w[2]);
    _mm256_store_ps(b->wx0 + 8 * h, _mm256_sub_ps(one, w[0]));
    _mm256_store_ps(b->wx1 + 8 * h, w[0]);
    _mm256_store_ps(b->wyz[0] + 8 * h, _mm256_mul_ps(wy0, wz0));
    _mm256_store_ps(b->wyz[1] + 8 * h, _mm256_mul_ps(w[1], wz0));
    _mm256_store_ps(b->wyz[2] + 8 * h, _mm256_mul_ps(wy0, w[2]));
    _mm256_store_ps(b->wyz[3] + 8 * h, _mm256_mul_ps(w[1], w[2]));
}

INLINE T256 void prep256(const int DENSE, const nrf_hashgrid_level *lv, const float *x, int m,
                         blk *b) {
    prep256_half(DENSE, lv, x, m, b, 0);
    prep256_half(DENSE, lv, m > 8 ? x + 24 : x, m - 8, b, 1);
}

/* ---------------------------------------------------------------- drivers -------------- */

INLINE void make_kc(const nrf_hashgrid_level *lv, const float *t, kc *k) {
    int sh = lv->log2_feat;
    k->t = t;
    k->p1 = lv->stride1 << sh;
    k->p2 = lv->stride2 << sh;
    k->p3 = k->p1 + k->p2;
}

/* BWD = 0: x -> out; BWD = 1: g -> table. io is out or d_out, at the level's first column. */
#define DEFINE_RUN(NAME, TARGET, PREP)                                                             \
    INLINE TARGET void NAME(const int F, const int DENSE, const int BWD,                           \
                            const nrf_hashgrid_level *lv, int n, const float *x, float *io,        \
                            ptrdiff_t ld) {                                                        \
        kc k;                                                                                      \
        make_kc(lv, BWD ? lv->dtable : lv->table, &k);                                             \
        blk ring[RING] __attribute__((aligned(64)));                                               \
        int nb = (n + 15) / 16;                                                                    \
        for (int b = 0; b < PF_BLOCKS && b < nb; b++) {                                            \
            int m = n - 16 * b < 16 ? n - 16 * b : 16;                                             \
            PREP(DENSE, lv, x + (size_t)48 * b, m, &ring[b]);                                      \
        }                                                                                          \
        for (int b = 0; b < nb; b++) {                                                             \
            int bn = b + PF_BLOCKS;                                                                \
            if (bn < nb) {                                                                         \
                int mn = n - 16 * bn < 16 ? n - 16 * bn : 16;                                      \
                PREP(DENSE, lv, x + (size_t)48 * bn, mn, &ring[bn % RING]);                        \
                if (lv->prefetch) prefetch_block(F, DENSE, BWD, &k, &ring[bn % RING]);             \
            }                                                                                      \
            const blk *cur = &ring[b % RING];                                                      \
            int m = n - 16 * b < 16 ? n - 16 * b : 16;                                             \
            float *row = io + (size_t)16 * b * ld;                                                 \
            if (BWD)                                                                               \
                for (int s = 0; s < m; s++) bwd_sample(F, DENSE, &k, cur, s, row + s * ld);        \
            else                                                                                   \
                for (int s = 0; s < m; s++) fwd_sample(F, DENSE, &k, cur, s, row + s * ld);        \
        }                                                                                          \
    }

DEFINE_RUN(run512, T512, prep512)
DEFINE_RUN(run256, T256, prep256)

#define DISPATCH(RUN, BWD, lv, n, x, io, ld)                                                       \
    do {                                                                                           \
        if ((lv)->dense) {                                                                         \
            switch ((lv)->log2_feat) {                                                             \
            case 0:                                                                                \
                RUN(1, 1, BWD, lv, n, x, io, ld);                                                  \
                break;                                                                             \
            case 1:                                                                                \
                RUN(2, 1, BWD, lv, n, x, io, ld);                                                  \
                break;                                                                             \
            case 2:                                                                                \
                RUN(4, 1, BWD, lv, n, x, io, ld);                                                  \
                break;                                                                             \
            default:                                                                               \
                RUN(8, 1, BWD, lv, n, x, io, ld);                                                  \
                break;                                                                             \
            }                                                                                      \
        } else {                                                                                   \
            switch ((lv)->log2_feat) {                                                             \
            case 0:                                                                                \
                RUN(1, 0, BWD, lv, n, x, io, ld);                                                  \
                break;                                                                             \
            case 1:                                                                                \
                RUN(2, 0, BWD, lv, n, x, io, ld);                                                  \
                break;                                                                             \
            case 2:                                                                                \
                RUN(4, 0, BWD, lv, n, x, io, ld);                                                  \
                break;                                                                             \
            default:                                                                               \
                RUN(8, 0, BWD, lv, n, x, io, ld);                                                  \
                break;                                                                             \
            }                                                                                      \
        }                                                                                          \
    } while (0)

T512 void nrf_hashgrid_fwd_level_avx512(const nrf_hashgrid_level *lv, int n, const float *x,
                                        float *out, int ld_out) {
    DISPATCH(run512, 0, lv, n, x, out, ld_out);
}

T512 void nrf_hashgrid_bwd_level_avx512(const nrf_hashgrid_level *lv, int n, const float *x,
                                        const float *d_out, int ld) {
    DISPATCH(run512, 1, lv, n, x, (float *)d_out, ld);
}

T256 void nrf_hashgrid_fwd_level_avx2(const nrf_hashgrid_level *lv, int n, const float *x,
                                      float *out, int ld_out) {
    DISPATCH(run256, 0, lv, n, x, out, ld_out);
}

T256 void nrf_hashgrid_bwd_level_avx2(const nrf_hashgrid_level *lv, int n, const float *x,
                                      const float *d_out, int ld) {
    DISPATCH(run256, 1, lv, n, x, (float *)d_out, ld);
}
