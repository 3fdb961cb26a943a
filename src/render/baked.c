/* The baked renderer (render/baked.h). The lattice is marched in cell coordinates g = R u (u the
 * field's unit cube): bounded scenes step a fixed fraction of a cell and jump over empty
 * blocks to where the ray leaves them; contracted scenes grow the step with the contraction's
 * stretch. Lookups are trilinear over the 8 lattice points of a cell, which all lie in the
 * cell's block (blocks store 9^3 points: their shared faces are duplicated). */
#include "render/baked.h"

#include "core/cpu.h"
#include "core/limits.h"
#include "core/mem.h"
#include "field/sh.h"
#include "scene/space.h"

#include <immintrin.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define T512 __attribute__((target("avx512f,avx512bw,avx512vl,avx512dq,fma")))
#define RAYS_PER_TASK 64

void nrf_baked_free(nrf_baked *b) {
    nrf_free(b->index);
    nrf_free(b->atlas);
    free(b->dist);
    free(b->occ);
    b->index = NULL;
    b->atlas = NULL;
    b->dist = NULL;
    b->occ = NULL;
    b->nb = 0;
}

/* dst = the minimum of src over each block and its two neighbours along one axis. */
static void min3(const uint8_t *src, uint8_t *dst, size_t n, size_t stride, int rb) {
    for (size_t i = 0; i < n; i++) {
        int c = (int)(i / stride % (size_t)rb);
        uint8_t m = src[i];
        if (c > 0 && src[i - stride] < m) m = src[i - stride];
        if (c < rb - 1 && src[i + stride] < m) m = src[i + stride];
        dst[i] = m;
    }
}

/* Chebyshev distance in blocks to the nearest occupied block, capped at NRF_BAKED_DIST_MAX:
 * rounds of "one more than the least over the 3^3 neighbourhood" (separable). */
static void block_distance(const uint32_t *index, int rb, uint8_t *dist, uint8_t *t1, uint8_t *t2) {
    size_t n = (size_t)rb * rb * rb;
    for (size_t i = 0; i < n; i++) dist[i] = index[i] == NRF_BAKED_EMPTY ? NRF_BAKED_DIST_MAX : 0;
    for (int r = 1; r < NRF_BAKED_DIST_MAX; r++) {
        min3(dist, t1, n, 1, rb);
        min3(t1, t2, n, (size_t)rb, rb);
        min3(t2, t1, n, (size_t)rb * rb, rb);
        int changed = 0;
        for (size_t i = 0; i < n; i++)
            if (t1[i] + 1 < dist[i]) dist[i] = (uint8_t)(t1[i] + 1), changed = 1;
        if (!changed) break;
    }
}

/* Bit gx + 4 gy + 16 gz for the group of cells [2g, 2g + 2)^3 whose corners (lattice points
 * [2g, 2g + 2]^3) hold any density. */
static uint64_t block_occupancy(const uint8_t *blk) {
    uint64_t m = 0;
    for (int g = 0; g < 64; g++) {
        int gx = 2 * (g & 3), gy = 2 * (g >> 2 & 3), gz = 2 * (g >> 4), any = 0;
        for (int z = gz; z <= gz + 2 && !any; z++)
            for (int y = gy; y <= gy + 2 && !any; y++)
                for (int x = gx; x <= gx + 2; x++)
                    any |= blk[((z * NRF_BAKED_BP + y) * NRF_BAKED_BP + x) * NRF_BAKED_CH];
        if (any) m |= (uint64_t)1 << g;
    }
    return m;
}

nrf_status nrf_baked_clear_unread(nrf_baked *b) {
    enum { B = NRF_BAKED_BLOCK, P = NRF_BAKED_BP, N = NRF_BAKED_PTS };
    uint8_t *read = calloc((size_t)(b->nb > 0 ? b->nb : 1), N);
    if (!read) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
#pragma omp parallel for schedule(static)
    for (int i = 0; i < b->nb; i++) {
        const uint8_t *blk = b->atlas + (size_t)i * NRF_BAKED_BLOCK_BYTES;
        uint8_t *rd = read + (size_t)i * N;
        for (int z = 0; z < B; z++)
            for (int y = 0; y < B; y++)
                for (int x = 0; x < B; x++) {
                    int any = 0;
                    for (int j = 0; j < 8; j++)
                        any |= blk[(((z + (j >> 2)) * P + y + (j >> 1 & 1)) * P + x + (j & 1)) *
                                   NRF_BAKED_CH];
                    if (!any) continue;
                    for (int j = 0; j < 8; j++)
                        rd[((z + (j >> 2)) * P + y + (j >> 1 & 1)) * P + x + (j & 1)] = 1;
                }
    }
    /* a point on a face, edge or corner is one point of up to 8 blocks: it is read if any of
     * them reads it (the stored form keeps one copy, docs/baked.md) */
    int rb = b->res / B;
    uint32_t *cell = malloc(sizeof(uint32_t) * (size_t)(b->nb > 0 ? b->nb : 1));
    uint8_t *all = malloc((size_t)(b->nb > 0 ? b->nb : 1) * N);
    if (!cell || !all) {
        free(read), free(cell), free(all);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    }
    for (int i = 0; i < b->nb; i++) cell[i] = NRF_BAKED_EMPTY;
    for (size_t c = 0, nblk = (size_t)rb * rb * rb; c < nblk; c++)
        if (b->index[c] < (uint32_t)b->nb) cell[b->index[c]] = (uint32_t)c;
#pragma omp parallel for schedule(static)
    for (int i = 0; i < b->nb; i++) {
        if (cell[i] == NRF_BAKED_EMPTY) { /* in no index entry: no neighbours */
            memcpy(all + (size_t)i * N, read + (size_t)i * N, N);
            continue;
        }
        int bc[3] = {(int)(cell[i] % rb), (int)(cell[i] / rb % rb), (int)(cell[i] / rb / rb)};
        for (int p = 0; p < N; p++) {
            int l[3] = {p % P, p / P % P, p / (P * P)}, r = read[(size_t)i * N + p];
            /* the other blocks: per axis, the one below (local 0 -> 8) or above (8 -> 0) */
            for (int j = 1; j < 8 && !r; j++) {
                int q[3], m[3], ok = 1;
                for (int k = 0; k < 3 && ok; k++) {
                    q[k] = bc[k], m[k] = l[k];
                    if (!(j >> k & 1)) continue;
                    if (l[k] == 0 && bc[k] > 0)
                        q[k] = bc[k] - 1, m[k] = B;
                    else if (l[k] == B && bc[k] + 1 < rb)
                        q[k] = bc[k] + 1, m[k] = 0;
                    else
                        ok = 0;
                }
                if (!ok) continue;
                uint32_t o = b->index[((size_t)q[2] * rb + q[1]) * rb + q[0]];
                if (o < (uint32_t)b->nb) r = read[(size_t)o * N + (m[2] * P + m[1]) * P + m[0]];
            }
            all[(size_t)i * N + p] = (uint8_t)r;
        }
    }
    free(cell);
    free(read);
    read = all;
#pragma omp parallel for schedule(static)
    for (int i = 0; i < b->nb; i++) {
        uint8_t *blk = b->atlas + (size_t)i * NRF_BAKED_BLOCK_BYTES;
        for (int p = 0; p < N; p++)
            if (!read[(size_t)i * N + p])
                memset(blk + (size_t)p * NRF_BAKED_CH + 1, 0, NRF_BAKED_CH - 1);
    }
    free(read);
    return NRF_OK;
}

nrf_status nrf_baked_prepare(nrf_baked *b) {
    nrf_baked_set_lut(b);
    int rb = b->res / NRF_BAKED_BLOCK;
    size_t n = (size_t)rb * rb * rb;
    free(b->dist);
    free(b->occ);
    b->dist = malloc(n);
    b->occ = malloc(sizeof(uint64_t) * (size_t)(b->nb > 0 ? b->nb : 1));
    uint8_t *t1 = malloc(n), *t2 = malloc(n);
    if (!b->dist || !b->occ || !t1 || !t2) {
        free(t1), free(t2);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    }
    block_distance(b->index, rb, b->dist, t1, t2);
    free(t1), free(t2);
#pragma omp parallel for schedule(static)
    for (int i = 0; i < b->nb; i++)
        b->occ[i] = block_occupancy(b->atlas + (size_t)i * NRF_BAKED_BLOCK_BYTES);
    int lo[3] = {rb, rb, rb}, hi[3] = {-1, -1, -1};
    for (int z = 0; z < rb; z++)
        for (int y = 0; y < rb; y++)
            for (int x = 0; x < rb; x++) {
                if (b->index[((size_t)z * rb + y) * rb + x] == NRF_BAKED_EMPTY) continue;
                int c[3] = {x, y, z};
                for (int k = 0; k < 3; k++) {
                    if (c[k] < lo[k]) lo[k] = c[k];
                    if (c[k] > hi[k]) hi[k] = c[k];
                }
            }
    for (int k = 0; k < 3; k++) {
        b->occ_lo[k] = hi[k] < 0 ? 0 : (float)(lo[k] * NRF_BAKED_BLOCK);
        b->occ_hi[k] = hi[k] < 0 ? 0 : (float)((hi[k] + 1) * NRF_BAKED_BLOCK);
    }
    return NRF_OK;
}

void nrf_baked_set_lut(nrf_baked *b) {
    b->lut[0] = 0;
    for (int q = 1; q < 256; q++)
        b->lut[q] = expf(b->log_lo + (float)(q - 1) * (b->log_hi - b->log_lo) / 254.0f);
}

uint8_t nrf_baked_code(const nrf_baked *b, float sigma) {
    if (!(sigma > 0)) return 0;
    float l = logf(sigma);
    if (l < b->log_lo) return 0;
    float q = 1.0f + 254.0f * (l - b->log_lo) / (b->log_hi - b->log_lo);
    return (uint8_t)(q > 255.0f ? 255 : (int)(q + 0.5f));
}

nrf_status nrf_baked_alloc(nrf_baked *b, int res, int nb) {
    if (res < NRF_BAKED_BLOCK || res > NRF_BAKED_MAX_RES || res % NRF_BAKED_BLOCK)
        return nrf_fail(NRF_ERR_FORMAT, "baked grid of %d cells: a multiple of %d up to %d", res,
                        NRF_BAKED_BLOCK, NRF_BAKED_MAX_RES);
    size_t rb = (size_t)(res / NRF_BAKED_BLOCK), nblk = rb * rb * rb;
    if (nb < 0 || (size_t)nb > nblk)
        return nrf_fail(NRF_ERR_FORMAT, "%d baked blocks: at most %zu", nb, nblk);
    if ((double)nb * NRF_BAKED_BLOCK_BYTES > 4.0 * 1024 * 1024 * 1024)
        return nrf_fail(NRF_ERR_FORMAT, "%d baked blocks: more than 4 GiB", nb);
    nrf_baked_free(b);
    b->res = res;
    b->index = nrf_alloc(sizeof(uint32_t) * nblk);
    b->atlas = nrf_alloc(NRF_BAKED_BLOCK_BYTES * (size_t)(nb > 0 ? nb : 1));
    if (!b->index || !b->atlas) {
        nrf_baked_free(b);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for %d baked blocks", nb);
    }
    for (size_t i = 0; i < nblk; i++) b->index[i] = NRF_BAKED_EMPTY;
    b->nb = nb;
    return NRF_OK;
}

/* The cell of g, its fractions and the first byte of its corner (0,0,0); NULL when empty. */
static inline const uint8_t *cell_of(const nrf_baked *b, const float g[3], float f[3]) {
    int R = b->res, c[3];
    for (int k = 0; k < 3; k++) {
        float x = g[k] < 0 ? 0 : g[k] > (float)R ? (float)R : g[k];
        int i = (int)x;
        if (i >= R) i = R - 1;
        c[k] = i;
        f[k] = x - (float)i;
    }
    int rb = R / NRF_BAKED_BLOCK;
    uint32_t blk = b->index[((size_t)(c[2] >> 3) * rb + (size_t)(c[1] >> 3)) * rb + (c[0] >> 3)];
    if (blk == NRF_BAKED_EMPTY) return NULL;
    return b->atlas + (size_t)blk * NRF_BAKED_BLOCK_BYTES +
           ((size_t)(((c[2] & 7) * NRF_BAKED_BP + (c[1] & 7)) * NRF_BAKED_BP + (c[0] & 7))) *
               NRF_BAKED_CH;
}

#define ROW (NRF_BAKED_BP * NRF_BAKED_CH)                  /* bytes from y to y + 1 */
#define SLICE (NRF_BAKED_BP * NRF_BAKED_BP * NRF_BAKED_CH) /* from z to z + 1 */

/* sigma at the cell: 0 without reading colour when every corner is empty. */
static inline float cell_sigma(const nrf_baked *b, const uint8_t *p, const float f[3]) {
    const uint8_t *r[4] = {p, p + ROW, p + SLICE, p + SLICE + ROW};
    if (!(r[0][0] | r[0][8] | r[1][0] | r[1][8] | r[2][0] | r[2][8] | r[3][0] | r[3][8])) return 0;
    float wy[2] = {1 - f[1], f[1]}, wz[2] = {1 - f[2], f[2]}, s = 0;
    for (int j = 0; j < 4; j++) {
        float w = wy[j & 1] * wz[j >> 1];
        s += w * ((1 - f[0]) * b->lut[r[j][0]] + f[0] * b->lut[r[j][8]]);
    }
    return s;
}

/* The trilinear lookup in the cell whose corner (0,0,0) is p, at fractions f. */
static float cell_ref(const nrf_baked *b, const uint8_t *p, const float f[3], float ch[7]) {
    float s = cell_sigma(b, p, f);
    for (int c = 0; c < 7; c++) ch[c] = 0;
    if (!(s > 0)) return 0;
    for (int j = 0; j < 8; j++) {
        int dx = j & 1, dy = (j >> 1) & 1, dz = j >> 2;
        float w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
        const uint8_t *q = p + dz * SLICE + dy * ROW + dx * NRF_BAKED_CH;
        for (int c = 0; c < 7; c++) ch[c] += w * (float)q[1 + c];
    }
    for (int c = 0; c < 7; c++) ch[c] *= 1.0f / 255.0f;
    return s;
}

float nrf_baked_lookup_ref(const nrf_baked *b, const float g[3], float ch[7]) {
    float f[3];
    const uint8_t *p = cell_of(b, g, f);
    if (p) return cell_ref(b, p, f, ch);
    for (int c = 0; c < 7; c++) ch[c] = 0;
    return 0;
}

/* Two x-adjacent corners (16 bytes) per zmm, weighted [1 - fx | fx] * wy wz. */
T512 static float cell_avx512(const nrf_baked *b, const uint8_t *p, const float f[3], float ch[7]) {
    float s = cell_sigma(b, p, f);
    if (!(s > 0)) {
        for (int c = 0; c < 7; c++) ch[c] = 0;
        return 0;
    }
    __m512 wx = _mm512_insertf32x8(_mm512_set1_ps(1 - f[0]), _mm256_set1_ps(f[0]), 1);
    float wy[2] = {1 - f[1], f[1]}, wz[2] = {1 - f[2], f[2]};
    __m512 acc = _mm512_setzero_ps();
    for (int j = 0; j < 4; j++) {
        const uint8_t *q = p + (j >> 1) * SLICE + (j & 1) * ROW;
        __m512 v = _mm512_cvtepi32_ps(_mm512_cvtepu8_epi32(_mm_loadu_si128((const __m128i *)q)));
        acc = _mm512_fmadd_ps(v, _mm512_mul_ps(wx, _mm512_set1_ps(wy[j & 1] * wz[j >> 1])), acc);
    }
    __m256 h = _mm256_add_ps(_mm512_castps512_ps256(acc), _mm512_extractf32x8_ps(acc, 1));
    h = _mm256_mul_ps(h, _mm256_set1_ps(1.0f / 255.0f));
    float t[8];
    _mm256_storeu_ps(t, h);
    memcpy(ch, t + 1, sizeof(float) * 7);
    return s;
}

T512 static float lookup_avx512(const nrf_baked *b, const float g[3], float ch[7]) {
    float f[3];
    const uint8_t *p = cell_of(b, g, f);
    if (p) return cell_avx512(b, p, f, ch);
    for (int c = 0; c < 7; c++) ch[c] = 0;
    return 0;
}

float nrf_baked_lookup(const nrf_baked *b, const float g[3], float ch[7]) {
    return nrf_cpu_simd() >= NRF_SIMD_AVX512 ? lookup_avx512(b, g, ch)
                                             : nrf_baked_lookup_ref(b, g, ch);
}

/* ---- the view MLP over pixels ---- */

static inline float clamp_dif(float d) {
    return d < 1.0f / 512 ? 1.0f / 512 : d > 511.0f / 512 ? 511.0f / 512 : d;
}

enum { IN = NRF_BAKE_IN, HB = NRF_BAKE_HIDDEN };

/* 16 samples at a time, inputs transposed to [IN][16]. */
T512 static void shade16_avx512(const nrf_view_mlp *v, int n, const float *diffuse,
                                const float *feat, const float *dir, float *rgb) {
    float x[IN][16], a[3][16], r[3][16];
    memset(x, 0, sizeof x);
    for (int i = 0; i < n; i++) {
        float sh[16];
        for (int c = 0; c < 3; c++) {
            float d = clamp_dif(diffuse[3 * i + c]);
            x[c][i] = d;
            a[c][i] = logf(d / (1.0f - d));
        }
        for (int k = 0; k < NRF_BAKE_FEAT; k++) x[3 + k][i] = feat[NRF_BAKE_FEAT * i + k];
        nrf_sh4_encode(sh, 16, dir + 3 * i, 1);
        for (int k = 0; k < 16; k++) x[3 + NRF_BAKE_FEAT + k][i] = sh[k];
    }
    __m512 h0[HB], h1[HB], zero = _mm512_setzero_ps();
    for (int j = 0; j < HB; j++) h0[j] = _mm512_set1_ps(v->b0[j]);
    for (int k = 0; k < IN; k++) {
        __m512 xk = _mm512_loadu_ps(x[k]);
        for (int j = 0; j < HB; j++)
            h0[j] = _mm512_fmadd_ps(xk, _mm512_set1_ps(v->w0[k][j]), h0[j]);
    }
    for (int j = 0; j < HB; j++) h1[j] = _mm512_set1_ps(v->b1[j]);
    for (int k = 0; k < HB; k++) {
        __m512 hk = _mm512_max_ps(h0[k], zero);
        for (int j = 0; j < HB; j++)
            h1[j] = _mm512_fmadd_ps(hk, _mm512_set1_ps(v->w1[k][j]), h1[j]);
    }
    __m512 o[3];
    for (int c = 0; c < 3; c++) o[c] = _mm512_set1_ps(v->b2[c]);
    for (int k = 0; k < HB; k++) {
        __m512 hk = _mm512_max_ps(h1[k], zero);
        for (int c = 0; c < 3; c++) o[c] = _mm512_fmadd_ps(hk, _mm512_set1_ps(v->w2[k][c]), o[c]);
    }
    for (int c = 0; c < 3; c++) _mm512_storeu_ps(r[c], o[c]);
    for (int i = 0; i < n; i++)
        for (int c = 0; c < 3; c++) rgb[3 * i + c] = 1.0f / (1.0f + expf(-(a[c][i] + r[c][i])));
}

void nrf_baked_shade(const nrf_view_mlp *v, int n, const float *diffuse, const float *feat,
                     const float *dir, float *rgb) {
    if (nrf_cpu_simd() >= NRF_SIMD_AVX512) {
        for (int i0 = 0; i0 < n; i0 += 16) {
            int cnt = n - i0 < 16 ? n - i0 : 16;
            shade16_avx512(v, cnt, diffuse + 3 * i0, feat + NRF_BAKE_FEAT * i0, dir + 3 * i0,
                           rgb + 3 * i0);
        }
        return;
    }
    for (int i = 0; i < n; i++)
        nrf_view_mlp_eval(v, diffuse + 3 * i, feat + NRF_BAKE_FEAT * i, dir + 3 * i, rgb + 3 * i);
}

/* ---- marching ---- */

typedef float (*lookup_fn)(const nrf_baked *b, const float g[3], float ch[7]);

/* [t0, t1] of the ray inside the box [lo, hi] (cell coordinates g0 + t gd); 0 if none. */
static int box_range(const float g0[3], const float gd[3], const float lo[3], const float hi[3],
                     float *t0, float *t1) {
    float a = *t0, z = *t1;
    for (int k = 0; k < 3; k++) {
        if (gd[k] == 0) {
            if (g0[k] < lo[k] || g0[k] > hi[k]) return 0;
            continue;
        }
        float inv = 1.0f / gd[k], ta = (lo[k] - g0[k]) * inv, tb = (hi[k] - g0[k]) * inv;
        if (ta > tb) {
            float s = ta;
            ta = tb, tb = s;
        }
        if (ta > a) a = ta;
        if (tb < z) z = tb;
    }
    *t0 = a, *t1 = z;
    return a < z;
}

/* The 8 groups of 2^3 cells of the 4^3-cell quarter at group (0,0,0) of a block's mask. */
#define QUARTER 0x330033ull

/* A ray of the bounded march in lattice cells: g0 + t gd, samples on t (a step dt apart)
 * until t1; T (transmittance left), acc [7] (weighted colour channels), dep (weighted t). */
typedef struct {
    float g0[3], gd[3], inv[3], t, t1, dt, idt, T, acc[7], dep;
    uint32_t vis_blk; /* visibility: the atlas block of the ray's current run of samples */
    float vis_w;      /* and the weight they gave so far */
} ray_state;

/* Visibility: a sample of weight w in atlas block blk. A ray's samples in a block are one run
 * (a straight line crosses a box once), so a block's share of a pixel is the sum over its run,
 * which unlike one sample's weight does not shrink with the step. */
static inline void vis_add(uint32_t *cur, float *sum, float *wmax, uint32_t blk, float w) {
    if (blk != *cur) {
        if (*cur != NRF_BAKED_EMPTY && *sum > wmax[*cur]) wmax[*cur] = *sum;
        *cur = blk, *sum = 0;
    }
    *sum += w;
}

/* Sets up the ray from o, d (the field's space); 0 when it misses the occupied blocks. */
static int ray_begin(const nrf_baked *b, const float o[3], const float d[3], ray_state *r) {
    float R = (float)b->res, gl = 0;
    for (int k = 0; k < 3; k++) {
        float sc = R / (b->aabb[k + 3] - b->aabb[k]);
        r->g0[k] = (o[k] - b->aabb[k]) * sc;
        r->gd[k] = d[k] * sc;
        r->inv[k] = r->gd[k] != 0 ? 1.0f / r->gd[k] : 0;
        gl += r->gd[k] * r->gd[k];
    }
    r->T = 1, r->dep = 0;
    r->vis_blk = NRF_BAKED_EMPTY, r->vis_w = 0;
    for (int c = 0; c < 7; c++) r->acc[c] = 0;
    float t0 = b->near, t1 = b->far, zero[3] = {0, 0, 0}, full[3] = {R, R, R};
    /* samples sit on t0 + (k + 1/2) dt for the whole lattice box (the page's positions), but
     * start where the box of the occupied blocks begins */
    float u0 = t0, u1 = t1;
    if (!box_range(r->g0, r->gd, zero, full, &t0, &t1) ||
        !box_range(r->g0, r->gd, b->occ_lo, b->occ_hi, &u0, &u1))
        return 0;
    float dt = b->step / sqrtf(gl), ts = t0 + 0.5f * dt;
    r->dt = dt, r->idt = 1.0f / dt;
    r->t = u0 > ts ? ts + dt * ceilf((u0 - ts) / dt) : ts;
    r->t1 = u1 < t1 ? u1 : t1;
    return r->t < r->t1;
}

/* The 8 groups of 2^3 cells of the 4^3-cell quarter at group (0,0,0) of a block's mask. */
#define QUARTER 0x330033ull

/* One step of a ray; 0 once it is done. A step either samples or jumps to the first step past
 * the largest empty box around the sample: the cube of empty blocks that its block's distance
 * gives, or an empty block, quarter or group of 2^3 cells of an occupied block (its mask). */
static inline int ray_step(const nrf_baked *b, int simd, ray_state *r, float *wmax) {
    float t = r->t, R = (float)b->res;
    int Ri = b->res, rb = Ri / NRF_BAKED_BLOCK, c[3];
    float f[3];
    for (int k = 0; k < 3; k++) {
        float x = r->g0[k] + t * r->gd[k];
        x = x < 0 ? 0 : x > R ? R : x;
        int i = (int)x;
        if (i >= Ri) i = Ri - 1;
        c[k] = i;
        f[k] = x - (float)i;
    }
    size_t bi = ((size_t)(c[2] >> 3) * rb + (size_t)(c[1] >> 3)) * rb + (c[0] >> 3);
    int lo[3], size, dd = b->dist[bi];
    if (dd) { /* the cube of 2 dd - 1 empty blocks around this one */
        for (int k = 0; k < 3; k++) lo[k] = ((c[k] >> 3) - (dd - 1)) * NRF_BAKED_BLOCK;
        size = (2 * dd - 1) * NRF_BAKED_BLOCK;
    } else {
        uint32_t blk = b->index[bi];
        uint64_t m = b->occ[blk];
        int gx = c[0] >> 1 & 3, gy = c[1] >> 1 & 3, gz = c[2] >> 1 & 3;
        if (m >> (gx + 4 * gy + 16 * gz) & 1) {
            const uint8_t *p =
                b->atlas + (size_t)blk * NRF_BAKED_BLOCK_BYTES +
                ((size_t)(((c[2] & 7) * NRF_BAKED_BP + (c[1] & 7)) * NRF_BAKED_BP + (c[0] & 7))) *
                    NRF_BAKED_CH;
            float ch[7], s = simd ? cell_avx512(b, p, f, ch) : cell_ref(b, p, f, ch);
            if (s > 0) {
                float alpha = 1.0f - expf(-s * r->dt), w = r->T * alpha;
                for (int k = 0; k < 7; k++) r->acc[k] += w * ch[k];
                r->dep += w * t;
                r->T *= 1.0f - alpha;
                if (wmax) vis_add(&r->vis_blk, &r->vis_w, wmax, blk, w);
                if (r->T < NRF_BAKED_T_FLOOR) {
                    r->T = 0;
                    return 0;
                }
            }
            r->t = t + r->dt;
            return r->t < r->t1;
        }
        int sh = (gx >> 1) * 2 + (gy >> 1) * 8 + (gz >> 1) * 32;
        size = !m ? 8 : !(m & (QUARTER << sh)) ? 4 : 2;
        for (int k = 0; k < 3; k++) lo[k] = c[k] & ~(size - 1);
    }
    /* to where the ray leaves the box, on the lattice of steps */
    float te = r->t1;
    for (int k = 0; k < 3; k++) {
        if (r->gd[k] == 0) continue;
        float e = ((float)(r->gd[k] > 0 ? lo[k] + size : lo[k]) - r->g0[k]) * r->inv[k];
        if (e < te) te = e;
    }
    float x = (te - t) * r->idt;
    int k = (int)x;
    k += (float)k < x; /* ceil */
    r->t = t + r->dt * (float)(k > 1 ? k : 1);
    return r->t < r->t1;
}

#define LANES 8 /* rays marched together: independent steps overlap in the CPU */

/* n rays of a bounded scene -> T [n], acc [n][7], dep [n]; with wmax [nb], the largest
 * sample weight of each atlas block raised to the rays' weights there. */
static void march_bounded(const nrf_baked *b, int simd, int n, const float *o, const float *d,
                          float *T, float (*acc)[7], float *dep, float *wmax) {
    ray_state lane[LANES];
    int who[LANES], next = 0, live = 0;
    for (;;) {
        /* refill the free lanes; a ray that misses everything is finished at once */
        while (live < LANES && next < n) {
            int r = next++;
            if (ray_begin(b, o + 3 * (size_t)r, d + 3 * (size_t)r, &lane[live])) {
                who[live++] = r;
            } else {
                T[r] = 1, dep[r] = 0;
                for (int c = 0; c < 7; c++) acc[r][c] = 0;
            }
        }
        if (!live) break;
        for (int l = 0; l < live; l++) {
            if (ray_step(b, simd, &lane[l], wmax)) continue;
            if (wmax) vis_add(&lane[l].vis_blk, &lane[l].vis_w, wmax, NRF_BAKED_EMPTY, 0);
            int r = who[l];
            T[r] = lane[l].T, dep[r] = lane[l].dep;
            memcpy(acc[r], lane[l].acc, sizeof acc[r]);
            lane[l] = lane[--live], who[l] = who[live]; /* the last lane takes its place */
            l--;
        }
    }
}

/* Contracted space: the step in cells stays about b->step, so it grows in distance with the
 * contraction's stretch (|y|^2 outside the inner box). */
static void march_contracted(const nrf_baked *b, lookup_fn look, const float o[3], const float d[3],
                             float *T_out, float acc[7], float *depth, float *wmax) {
    float R = (float)b->res, hmin = 1e30f;
    for (int k = 0; k < 3; k++) {
        float h = 2.0f * (b->aabb[k + 3] - b->aabb[k]) / R; /* a cell of the inner box */
        if (h < hmin) hmin = h;
    }
    float T = 1, dep = 0, dt0 = b->step * hmin, vis_w = 0;
    uint32_t vis_blk = NRF_BAKED_EMPTY;
    for (int c = 0; c < 7; c++) acc[c] = 0;
    for (float t = b->near; t < b->far;) {
        float x[3] = {o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]}, u[3], m = 0;
        nrf_space_to_unit(b->aabb, 1, x, u);
        for (int k = 0; k < 3; k++) {
            float a = fabsf(4.0f * u[k] - 2.0f);
            if (a > m) m = a;
        }
        /* |y| in the world grows as 1 / (2 - m): the stretch is its square */
        float yw = m > 1.0f ? 1.0f / (2.0f - (m < NRF_CONTRACT_MAX ? m : NRF_CONTRACT_MAX)) : 1.0f;
        float dt = dt0 * yw * yw;
        float g[3] = {u[0] * R, u[1] * R, u[2] * R}, ch[7];
        float s = look(b, g, ch);
        if (s > 0) {
            float alpha = 1.0f - expf(-s * dt), w = T * alpha;
            if (wmax) {
                float f[3];
                const uint8_t *p = cell_of(b, g, f);
                vis_add(&vis_blk, &vis_w, wmax,
                        (uint32_t)((size_t)(p - b->atlas) / NRF_BAKED_BLOCK_BYTES), w);
            }
            for (int c = 0; c < 7; c++) acc[c] += w * ch[c];
            dep += w * t;
            T *= 1.0f - alpha;
            if (T < NRF_BAKED_T_FLOOR) {
                T = 0;
                break;
            }
        }
        t += dt;
    }
    if (wmax) vis_add(&vis_blk, &vis_w, wmax, NRF_BAKED_EMPTY, 0);
    *T_out = T;
    *depth = dep;
}

/* n rays of a task, marched as the lattice needs (contracted: one at a time; bounded: in
 * lanes), with each block's largest share of a ray in wmax (NULL: none). */
static void march_task(const nrf_baked *b, lookup_fn look, int simd, int n, const float *o,
                       const float *d, float *T, float (*acc)[7], float *dep, float *wmax) {
    if (b->contract)
        for (int i = 0; i < n; i++)
            march_contracted(b, look, o + 3 * (size_t)i, d + 3 * (size_t)i, &T[i], acc[i], &dep[i],
                             wmax);
    else
        march_bounded(b, simd, n, o, d, T, acc, dep, wmax);
}

nrf_status nrf_baked_render(const nrf_baked *b, int n, const float *o, const float *d,
                            const float bg[3], float *rgb, float *depth, float *opacity) {
    int simd = nrf_cpu_simd() >= NRF_SIMD_AVX512;
    lookup_fn look = simd ? lookup_avx512 : nrf_baked_lookup_ref;
    int tasks = (n + RAYS_PER_TASK - 1) / RAYS_PER_TASK;
#pragma omp parallel for schedule(dynamic, 4)
    for (int tk = 0; tk < tasks; tk++) {
        int r0 = tk * RAYS_PER_TASK, cnt = n - r0 < RAYS_PER_TASK ? n - r0 : RAYS_PER_TASK;
        float dif[3 * RAYS_PER_TASK], ft[NRF_BAKE_FEAT * RAYS_PER_TASK], dr[3 * RAYS_PER_TASK];
        float sh[3 * RAYS_PER_TASK], op[RAYS_PER_TASK];
        int idx[RAYS_PER_TASK], m = 0;
        float Tr[RAYS_PER_TASK], accr[RAYS_PER_TASK][7], depr[RAYS_PER_TASK];
        march_task(b, look, simd, cnt, o + 3 * (size_t)r0, d + 3 * (size_t)r0, Tr, accr, depr,
                   NULL);
        for (int i = 0; i < cnt; i++) {
            int r = r0 + i;
            float T = Tr[i], *acc = accr[i], dep = depr[i];
            float a = 1.0f - T;
            op[i] = a;
            if (depth) depth[r] = dep;
            if (opacity) opacity[r] = a;
            for (int c = 0; c < 3; c++) rgb[3 * (size_t)r + c] = bg[c];
            if (a < 1e-4f) continue;
            float inv = 1.0f / a;
            for (int c = 0; c < 3; c++) dif[3 * m + c] = acc[c] * inv;
            for (int k = 0; k < NRF_BAKE_FEAT; k++) ft[NRF_BAKE_FEAT * m + k] = acc[3 + k] * inv;
            memcpy(dr + 3 * m, d + 3 * (size_t)r, sizeof(float) * 3);
            idx[m++] = i;
        }
        nrf_baked_shade(&b->mlp, m, dif, ft, dr, sh);
        for (int j = 0; j < m; j++) {
            int i = idx[j];
            size_t r = (size_t)(r0 + i);
            for (int c = 0; c < 3; c++)
                rgb[3 * r + c] = op[i] * sh[3 * j + c] + (1.0f - op[i]) * bg[c];
        }
    }
    return NRF_OK;
}

nrf_status nrf_baked_visibility(const nrf_baked *b, int n, const float *o, const float *d,
                                float *wmax) {
    int simd = nrf_cpu_simd() >= NRF_SIMD_AVX512, nb = b->nb > 0 ? b->nb : 1, fail = 0;
    lookup_fn look = simd ? lookup_avx512 : nrf_baked_lookup_ref;
    int tasks = (n + RAYS_PER_TASK - 1) / RAYS_PER_TASK;
#pragma omp parallel
    {
        float *mine = calloc((size_t)nb, sizeof(float));
        if (!mine) {
#pragma omp atomic write
            fail = 1;
        }
#pragma omp for schedule(dynamic, 4)
        for (int tk = 0; tk < tasks; tk++) {
            if (!mine) continue;
            int r0 = tk * RAYS_PER_TASK, cnt = n - r0 < RAYS_PER_TASK ? n - r0 : RAYS_PER_TASK;
            float Tr[RAYS_PER_TASK], accr[RAYS_PER_TASK][7], depr[RAYS_PER_TASK];
            march_task(b, look, simd, cnt, o + 3 * (size_t)r0, d + 3 * (size_t)r0, Tr, accr, depr,
                       mine);
        }
#pragma omp critical
        for (int i = 0; mine && i < b->nb; i++)
            if (mine[i] > wmax[i]) wmax[i] = mine[i];
        free(mine);
    }
    return fail ? nrf_fail(NRF_ERR_NOMEM, "out of memory") : NRF_OK;
}
