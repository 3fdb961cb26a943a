/* The baked renderer (render/baked.h; the march: docs/baked.md, "Rendering"). The lattice is
 * marched in cell coordinates g = R u (u the field's unit cube): bounded scenes step a fixed
 * fraction of a cell, contracted scenes grow the step with the contraction's stretch along the
 * ray (in closed form, piece by piece); both jump over the empty boxes of the acceleration
 * structures (block distances, group masks) to the first sample past them, exactly where the
 * ray leaves them (for contracted space: planes and quadrics in t). Lookups are trilinear over
 * the 8 lattice points of a cell, which all lie in the cell's block (blocks store 9^3 points:
 * their shared faces are duplicated). The scalar march (eight rays interleaved per thread) is
 * the reference of the AVX-512 one (sixteen rays per vector). */
#include "render/baked.h"

#include "core/cpu.h"
#include "core/exp512.h"
#include "core/limits.h"
#include "core/mem.h"
#include "field/sh.h"
#include "scene/space.h"

#include <immintrin.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define T512 __attribute__((target("avx512f,avx512bw,avx512vl,avx512dq,fma")))
#define RAYS_PER_TASK 512

void nrf_baked_ray_in(const nrf_baked *b, float o[3], float d[3]) {
    float tf;
    if (b->ndc) nrf_ndc_ray(b->ndc_whf[0], b->ndc_whf[1], b->ndc_whf[2], 1.0f, o, d, &tf);
}

void nrf_baked_free(nrf_baked *b) {
    nrf_free(b->index);
    nrf_free(b->atlas);
    free(b->dist);
    free(b->occ);
    free(b->info);
    b->index = NULL;
    b->atlas = NULL;
    b->dist = NULL;
    b->occ = NULL;
    b->info = NULL;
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

nrf_status nrf_baked_block_cells(const nrf_baked *b, uint32_t **cell) {
    enum { BL = NRF_BAKED_BLOCK };
    int rb = b->res / BL;
    uint32_t *c = malloc(sizeof(uint32_t) * (size_t)(b->nb > 0 ? b->nb : 1));
    if (!c) return nrf_fail(NRF_ERR_NOMEM, "out of memory for %d blocks", b->nb);
    for (int i = 0; i < b->nb; i++) c[i] = NRF_BAKED_EMPTY;
    for (size_t k = 0, nblk = (size_t)rb * rb * rb; k < nblk; k++)
        if (b->index[k] < (uint32_t)b->nb) c[b->index[k]] = (uint32_t)k;
    *cell = c;
    return NRF_OK;
}

int nrf_baked_other_copy(const nrf_baked *b, const int bc[3], const int l[3], int j, uint32_t *o,
                         int *p) {
    enum { P = NRF_BAKED_BP, BL = NRF_BAKED_BLOCK };
    int rb = b->res / BL, q[3], mm[3];
    for (int k = 0; k < 3; k++) {
        q[k] = bc[k], mm[k] = l[k];
        if (!(j >> k & 1)) continue;
        if (l[k] == 0 && bc[k] > 0)
            q[k] = bc[k] - 1, mm[k] = BL;
        else if (l[k] == BL && bc[k] + 1 < rb)
            q[k] = bc[k] + 1, mm[k] = 0;
        else
            return 0;
    }
    *o = b->index[((size_t)q[2] * rb + q[1]) * rb + q[0]];
    if (*o >= (uint32_t)b->nb) return 0;
    *p = (mm[2] * P + mm[1]) * P + mm[0];
    return 1;
}

nrf_status nrf_baked_read_points(const nrf_baked *b, const uint32_t *cell, uint8_t **read) {
    enum { N = NRF_BAKED_PTS, P = NRF_BAKED_BP, BL = NRF_BAKED_BLOCK };
    size_t npts = (size_t)(b->nb > 0 ? b->nb : 1) * N;
    uint8_t *own = calloc(npts, 1), *all = calloc(npts, 1);
    if (!own || !all) {
        free(own), free(all);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu lattice points", npts);
    }
#pragma omp parallel for schedule(static)
    for (int i = 0; i < b->nb; i++) {
        const uint8_t *blk = b->atlas + (size_t)i * NRF_BAKED_BLOCK_BYTES;
        uint8_t *nd = own + (size_t)i * N;
        for (int z = 0; z < BL; z++)
            for (int y = 0; y < BL; y++)
                for (int x = 0; x < BL; x++) {
                    int any = 0;
                    for (int j = 0; j < 8; j++)
                        any |= blk[(((z + (j >> 2)) * P + y + (j >> 1 & 1)) * P + x + (j & 1)) *
                                   NRF_BAKED_CH];
                    if (!any) continue;
                    for (int j = 0; j < 8; j++)
                        nd[((z + (j >> 2)) * P + y + (j >> 1 & 1)) * P + x + (j & 1)] = 1;
                }
    }
    int rb = b->res / BL;
#pragma omp parallel for schedule(static)
    for (int i = 0; i < b->nb; i++) {
        int bc[3] = {0, 0, 0};
        if (cell[i] != NRF_BAKED_EMPTY) nrf_baked_cell_of_block(cell, rb, i, bc);
        for (int p = 0; p < N; p++) {
            int r = own[(size_t)i * N + p];
            int l[3] = {p % P, p / P % P, p / (P * P)};
            for (int j = 1; j < 8 && !r && cell[i] != NRF_BAKED_EMPTY; j++) {
                uint32_t ob;
                int op;
                if (nrf_baked_other_copy(b, bc, l, j, &ob, &op)) r = own[(size_t)ob * N + op];
            }
            all[(size_t)i * N + p] = (uint8_t)r;
        }
    }
    free(own);
    *read = all;
    return NRF_OK;
}

nrf_status nrf_baked_clear_unread(nrf_baked *b) {
    uint32_t *cell = NULL;
    uint8_t *read = NULL;
    NRF_TRY(nrf_baked_block_cells(b, &cell));
    nrf_status s = nrf_baked_read_points(b, cell, &read);
    free(cell);
    if (s != NRF_OK) return s;
#pragma omp parallel for schedule(static)
    for (int i = 0; i < b->nb; i++) {
        uint8_t *blk = b->atlas + (size_t)i * NRF_BAKED_BLOCK_BYTES;
        for (int p = 0; p < NRF_BAKED_PTS; p++)
            if (!read[(size_t)i * NRF_BAKED_PTS + p])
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
    free(b->info);
    b->dist = malloc(n);
    b->occ = malloc(sizeof(uint64_t) * (size_t)(b->nb > 0 ? b->nb : 1));
    b->info = malloc(sizeof(uint32_t) * n);
    uint8_t *t1 = malloc(n), *t2 = malloc(n);
    if (!b->dist || !b->occ || !b->info || !t1 || !t2) {
        free(t1), free(t2);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    }
    block_distance(b->index, rb, b->dist, t1, t2);
    free(t1), free(t2);
    for (size_t i = 0; i < n; i++)
        b->info[i] = b->dist[i] ? NRF_BAKED_FAR | b->dist[i] : b->index[i];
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
    size_t q = nrf_baked_cell_point(b, g, f);
    return q == NRF_BAKED_NO_POINT ? NULL : b->atlas + q * NRF_BAKED_CH;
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

#define INLINE static inline __attribute__((always_inline))

/* The 8 groups of 2^3 cells of the 4^3-cell quarter at group (0,0,0) of a block's mask. */
#define QUARTER 0x330033ull
#define LANES 8 /* rays of a thread marched together: independent steps overlap in the CPU */

/* Visibility: a sample of weight w in atlas block blk. A ray's samples in a block are one run
 * (a straight line crosses a box once; a contracted ray crosses a block's box once too, the
 * contraction keeping the order along each axis), so a block's share of a pixel is the sum
 * over its run, which unlike one sample's weight does not shrink with the step. */
static inline void vis_add(uint32_t *cur, float *sum, float *wmax, uint32_t blk, float w) {
    if (blk != *cur) {
        if (*cur != NRF_BAKED_EMPTY && *sum > wmax[*cur]) wmax[*cur] = *sum;
        *cur = blk, *sum = 0;
    }
    *sum += w;
}

/* What a ray carries: transmittance left, weighted colour channels and t, visibility. */
typedef struct {
    float T, acc[7], dep;
    uint32_t vis_blk; /* visibility: the atlas block of the ray's current run of samples */
    float vis_w;      /* and the weight they gave so far */
} ray_acc;

static inline void acc_begin(ray_acc *a) {
    a->T = 1, a->dep = 0;
    for (int c = 0; c < 7; c++) a->acc[c] = 0;
    a->vis_blk = NRF_BAKED_EMPTY, a->vis_w = 0;
}

/* The largest empty box of cells around cell c of block bi that the acceleration structures
 * give: the cube of 2 dist - 1 blocks around an empty block, or in an occupied block an empty
 * block, quarter (4^3 cells) or group (2^3 cells) from its mask. Returns its side in cells
 * (corner lo [3]), or 0 when the cell's group holds density: then *blk is the atlas block. */
INLINE int empty_box(const nrf_baked *b, size_t bi, const int c[3], uint32_t *blk, int lo[3]) {
    uint32_t in = b->info[bi];
    if (in & NRF_BAKED_FAR) {
        int dd = (int)(in & 0xff);
        for (int k = 0; k < 3; k++) lo[k] = ((c[k] >> 3) - (dd - 1)) * NRF_BAKED_BLOCK;
        return (2 * dd - 1) * NRF_BAKED_BLOCK;
    }
    *blk = in;
    uint64_t m = b->occ[*blk];
    int gx = c[0] >> 1 & 3, gy = c[1] >> 1 & 3, gz = c[2] >> 1 & 3;
    if (m >> (gx + 4 * gy + 16 * gz) & 1) return 0;
    int sh = (gx >> 1) * 2 + (gy >> 1) * 8 + (gz >> 1) * 32;
    int size = !m ? 8 : !(m & (QUARTER << sh)) ? 4 : 2;
    for (int k = 0; k < 3; k++) lo[k] = c[k] & ~(size - 1);
    return size;
}

/* The first byte of corner (0,0,0) of cell c in atlas block blk. */
INLINE const uint8_t *cell_ptr(const nrf_baked *b, uint32_t blk, const int c[3]) {
    return b->atlas + (size_t)blk * NRF_BAKED_BLOCK_BYTES +
           ((size_t)(((c[2] & 7) * NRF_BAKED_BP + (c[1] & 7)) * NRF_BAKED_BP + (c[0] & 7))) *
               NRF_BAKED_CH;
}

/* A sample at t of the cell at p (fractions f), a step dt wide, into the ray; 0 once the ray's
 * transmittance has fallen below the floor (its T is then 0). */
INLINE int sample_into(const nrf_baked *b, int simd, ray_acc *a, const uint8_t *p, const float f[3],
                       float t, float dt, uint32_t blk, float *wmax) {
    float ch[7], s = simd ? cell_avx512(b, p, f, ch) : cell_ref(b, p, f, ch);
    if (!(s > 0)) return 1;
    float alpha = 1.0f - expf(-s * dt), w = a->T * alpha;
    for (int k = 0; k < 7; k++) a->acc[k] += w * ch[k];
    a->dep += w * t;
    a->T *= 1.0f - alpha;
    if (wmax) vis_add(&a->vis_blk, &a->vis_w, wmax, blk, w);
    if (a->T < NRF_BAKED_T_FLOOR) {
        a->T = 0;
        return 0;
    }
    return 1;
}

/* ---- bounded scenes: the lattice is the aabb, rays are straight in cells ---- */

/* A ray in lattice cells, g0 + t gd; sample j at t = ts + j dt (ts half a step past the entry
 * into the lattice box), the samples from j on before j1 still to march. */
typedef struct {
    float g0[3], gd[3], inv[3], ts, dt, idt, tend;
    int j, j1;
    ray_acc a;
} bray;

/* Sets up the ray from o, d (the field's space); 0 when it misses the occupied blocks. */
static int bray_begin(const nrf_baked *b, const float o[3], const float d[3], bray *r) {
    float R = (float)b->res, gl = 0, t0 = b->near, t1 = b->far, u0 = t0, u1 = t1;
    for (int k = 0; k < 3; k++) {
        float sc = R / (b->aabb[k + 3] - b->aabb[k]);
        float g0 = (o[k] - b->aabb[k]) * sc, gd = d[k] * sc;
        r->g0[k] = g0, r->gd[k] = gd;
        gl += gd * gd;
        if (gd == 0) {
            r->inv[k] = 0;
            if (g0 < 0 || g0 > R || g0 < b->occ_lo[k] || g0 > b->occ_hi[k]) return 0;
            continue;
        }
        float inv = 1.0f / gd, ta = -g0 * inv, tb = (R - g0) * inv;
        float ua = (b->occ_lo[k] - g0) * inv, ub = (b->occ_hi[k] - g0) * inv;
        r->inv[k] = inv;
        if (inv < 0) {
            float x = ta;
            ta = tb, tb = x, x = ua, ua = ub, ub = x;
        }
        t0 = ta > t0 ? ta : t0, t1 = tb < t1 ? tb : t1;
        u0 = ua > u0 ? ua : u0, u1 = ub < u1 ? ub : u1;
    }
    if (!(t0 < t1) || !(u0 < u1)) return 0;
    /* samples sit on ts + j dt for the whole lattice box (the page's positions), but start
     * where the box of the occupied blocks begins */
    float len = sqrtf(gl), dt = b->step / len, idt = len / b->step, ts = t0 + 0.5f * dt;
    float end = u1 < t1 ? u1 : t1;
    r->ts = ts, r->dt = dt, r->idt = idt;
    r->j = u0 > ts ? (int)ceilf((u0 - ts) * idt) : 0;
    r->j1 = end > ts ? (int)ceilf((end - ts) * idt) : 0;
    r->tend = end;
    acc_begin(&r->a);
    return r->j < r->j1;
}

/* One step of a ray; 0 once it is done. A step either samples or jumps to the first step past
 * the largest empty box around the sample (empty_box). */
INLINE int bray_step(const nrf_baked *b, int simd, bray *r, float *wmax) {
    float t = r->ts + (float)r->j * r->dt, g[3], f[3];
    int c[3], lo[3];
    for (int k = 0; k < 3; k++) g[k] = r->g0[k] + t * r->gd[k];
    size_t bi = nrf_baked_cell_at(b->res, g, c, f);
    uint32_t blk = 0;
    int size = empty_box(b, bi, c, &blk, lo);
    if (!size) {
        if (!sample_into(b, simd, &r->a, cell_ptr(b, blk, c), f, t, r->dt, blk, wmax)) return 0;
        return ++r->j < r->j1;
    }
    /* to the first step past where the ray leaves the box */
    float te = r->tend;
    for (int k = 0; k < 3; k++) {
        if (r->gd[k] == 0) continue;
        float e = ((float)(r->gd[k] > 0 ? lo[k] + size : lo[k]) - r->g0[k]) * r->inv[k];
        te = e < te ? e : te;
    }
    if (!(te < r->tend)) return 0;
    int jn = (int)ceilf((te - r->ts) * r->idt);
    r->j = jn > r->j ? jn : r->j + 1;
    return r->j < r->j1;
}

/* ---- contracted scenes: the lattice is contracted space (scene/space.h) ----
 *
 * With y = (x - centre) / half-size the point in inner-box units, a ray is y(t) = y0 + t e and
 * the stretch of the contraction along it rho(t) = max(1, |y(t)|_inf), the upper envelope of
 * seven lines (1 and +-y_k): piecewise linear, its slope growing from piece to piece. Samples
 * sit where k(t) = j + 1/2, k(t) the integral of 1 / (dt0 rho^2) from near: a step of about
 * `step` inner-box cells times rho^2 (the contraction's radial stretch), in closed form on each
 * piece (rho = rp + al (t - tp), k(tp) = kp):
 *   k(t) = kp + (t - tp) / (dt0 rp rho(t)),  t(k) = tp + dt0 rp^2 (k - kp) / (1 - dt0 al rp (k -
 * kp)). Within a piece one axis a dominates (or none: the inner box), where the contracted point is
 * c_a = sign (2 - 1/w), c_b = (2 w - 1) y_b / w^2 (w = |y_a| = rho): a ray leaves a box of
 * contracted space where w crosses a bound or one of four quadratics in t crosses zero, which is
 * solved exactly, so a skip over an empty box lands on the first sample past it. */

#define CTR_PIECES 7 /* the lines of the envelope: 6 = the constant 1, 2 a + (sign < 0) = +-y_a */

typedef struct {
    float y0[3], e[3], ie[3], dt0, t1; /* ie: 1 / e (inf where e is 0) */
    float tp, te, rp, al, kp;          /* the current piece of rho on [tp, te] */
    int pf;                            /* its line */
    int j;                             /* the sample at t, k = j + 1/2 */
    float t;
    ray_acc a;
} cray;

INLINE float cline(const cray *r, int f, float t) {
    if (f == 6) return 1.0f;
    float v = r->y0[f >> 1] + t * r->e[f >> 1];
    return f & 1 ? -v : v;
}
INLINE float cslope(const cray *r, int f) {
    if (f == 6) return 0.0f;
    return f & 1 ? -r->e[f >> 1] : r->e[f >> 1];
}

/* The piece from t on: the highest line at t among those steeper than slope s0 (all when
 * first), the steeper of two within rounding; it ends where a steeper line overtakes it. */
static void cpiece(cray *r, float t, float s0, int first) {
    int best = -1;
    float bv = 0, bs = 0;
    for (int f = 0; f < CTR_PIECES; f++) {
        float s = cslope(r, f), v = cline(r, f, t);
        if (!first && !(s > s0)) continue;
        float tol = 1e-6f * (fabsf(v) > 1 ? fabsf(v) : 1);
        if (best < 0 || v > bv + tol || (v >= bv - tol && s > bs)) best = f, bv = v, bs = s;
    }
    float te = INFINITY;
    if (best < 0) { /* rounding left no steeper line: the last piece */
        best = r->pf, bs = cslope(r, best), bv = cline(r, best, t);
    } else {
        for (int f = 0; f < CTR_PIECES; f++) {
            float s = cslope(r, f);
            if (!(s > bs)) continue;
            float gap = bv - cline(r, f, t), x = t + (gap > 0 ? gap : 0) / (s - bs);
            te = x < te ? x : te;
        }
    }
    r->pf = best, r->tp = t, r->te = te, r->rp = bv > 1 ? bv : 1, r->al = bs;
}

static void cadvance(cray *r) {
    float dtp = r->te - r->tp, rho = r->rp + r->al * dtp;
    r->kp += dtp / (r->dt0 * r->rp * rho);
    cpiece(r, r->te, r->al, 0);
}

/* t of k (advancing the pieces); INFINITY when no piece reaches it. */
INLINE float ct_of(cray *r, float k) {
    for (;;) {
        float dk = k - r->kp, den = 1.0f - r->dt0 * r->al * r->rp * dk;
        if (den > 0) {
            float t = r->tp + r->dt0 * r->rp * r->rp * dk / den;
            if (t <= r->te) return t;
        }
        if (!(r->te < r->t1)) return INFINITY;
        cadvance(r);
    }
}

/* The contracted point of y (in [-2, 2]^3) in cells of the lattice. */
INLINE void ctr_cells(float R, const float y[3], float g[3]) {
    float m = fabsf(y[0]);
    m = fabsf(y[1]) > m ? fabsf(y[1]) : m;
    m = fabsf(y[2]) > m ? fabsf(y[2]) : m;
    float s = m > 1.0f ? (2.0f * m - 1.0f) / (m * m) : 1.0f, q = 0.25f * R;
    for (int k = 0; k < 3; k++) g[k] = (y[k] * s + 2.0f) * q;
}

/* First tau >= 0 where A tau^2 + B tau + C (C <= 0: inside) becomes positive; INFINITY if
 * never. */
INLINE float first_root(float A, float B, float C) {
    if (!(C < 0)) return 0;
    float disc = B * B - 4.0f * A * C;
    if (B > 0) return disc < 0 ? INFINITY : -2.0f * C / (B + sqrtf(disc));
    return A > 0 ? (sqrtf(disc) - B) / (2.0f * A) : INFINITY;
}

/* Where, from t on, the ray leaves the box [lo, hi] of contracted space (each in [-2, 2]), on
 * the current piece; INFINITY if not on it. */
static float cpiece_exit(const cray *r, float t, const float lo[3], const float hi[3]) {
    float y[3], x = INFINITY;
    for (int k = 0; k < 3; k++) y[k] = r->y0[k] + t * r->e[k];
    if (r->pf == 6) { /* inside the inner box: the identity */
        for (int k = 0; k < 3; k++) {
            float e = r->e[k], tau = e > 0   ? (hi[k] - y[k]) * r->ie[k]
                                     : e < 0 ? (lo[k] - y[k]) * r->ie[k]
                                             : x;
            x = tau < x ? tau : x;
        }
        return t + (x > 0 ? x : 0);
    }
    int a = r->pf >> 1;
    float sg = r->pf & 1 ? -1.0f : 1.0f, w = sg * y[a], al = sg * r->e[a];
    w = w > 1 ? w : 1;
    /* c_a = sg (2 - 1/w) in [lo_a, hi_a]: w between two bounds */
    float pl = sg > 0 ? lo[a] : -hi[a], ph = sg > 0 ? hi[a] : -lo[a];
    float ial = sg * r->ie[a]; /* 1 / al */
    if (al > 0 && ph < 2.0f) x = (1.0f / (2.0f - ph) - w) * ial;
    if (al < 0 && pl > 1.0f) x = (1.0f / (2.0f - pl) - w) * ial;
    for (int b = 0; b < 3; b++) {
        if (b == a) continue;
        float yb = y[b], eb = r->e[b], w1 = 2.0f * w - 1.0f;
        if (hi[b] < 2.0f) { /* (2w - 1) y_b - hi w^2 <= 0 */
            float H = hi[b], C = w1 * yb - H * w * w,
                  B = w1 * eb + 2.0f * al * yb - 2.0f * H * w * al,
                  A = 2.0f * al * eb - H * al * al, tau = first_root(A, B, C);
            x = tau < x ? tau : x;
        }
        if (lo[b] > -2.0f) { /* lo w^2 - (2w - 1) y_b <= 0 */
            float L = lo[b], C = L * w * w - w1 * yb,
                  B = 2.0f * L * w * al - w1 * eb - 2.0f * al * yb,
                  A = L * al * al - 2.0f * al * eb, tau = first_root(A, B, C);
            x = tau < x ? tau : x;
        }
    }
    return t + (x > 0 ? x : 0);
}

/* Where the ray, at t inside the lattice box [lo, lo + size]^3 (cells), leaves it, a little
 * early rather than late (rounding); the pieces advance up to there. */
static float cexit(cray *r, float t, float R, const int lo[3], int size) {
    float L[3], H[3], s = 4.0f / R;
    for (int k = 0; k < 3; k++) {
        int a = lo[k] > 0 ? lo[k] : 0, z = lo[k] + size < (int)R ? lo[k] + size : (int)R;
        L[k] = a == 0 ? -2.0f : (float)a * s - 2.0f;
        H[k] = z == (int)R ? 2.0f : (float)z * s - 2.0f;
    }
    for (;;) {
        float x = cpiece_exit(r, t, L, H);
        if (x <= r->te) return t + (x - t) * (1.0f - 1e-4f);
        if (!(r->te < r->t1)) return INFINITY;
        t = r->te;
        cadvance(r);
    }
}

static int cray_begin(const nrf_baked *b, const float o[3], const float d[3], cray *r) {
    float hmin = 1e30f;
    for (int k = 0; k < 3; k++) {
        float h = 0.5f * (b->aabb[k + 3] - b->aabb[k]);
        r->y0[k] = (o[k] - (b->aabb[k] + h)) / h;
        r->e[k] = d[k] / h;
        r->ie[k] = h / d[k];
        hmin = h < hmin ? h : hmin;
    }
    /* a step of `step` cells of the inner box (half the lattice spans it) at rho = 1 */
    r->dt0 = b->step * 4.0f * hmin / (float)b->res;
    r->t1 = b->far;
    r->kp = 0, r->pf = 6;
    cpiece(r, b->near, 0, 1);
    r->j = 0;
    r->t = ct_of(r, 0.5f);
    acc_begin(&r->a);
    return r->t < r->t1;
}

INLINE int cray_step(const nrf_baked *b, int simd, cray *r, float *wmax) {
    float t = r->t, R = (float)b->res, y[3], g[3], f[3];
    int c[3], lo[3];
    for (int k = 0; k < 3; k++) y[k] = r->y0[k] + t * r->e[k];
    ctr_cells(R, y, g);
    size_t bi = nrf_baked_cell_at(b->res, g, c, f);
    uint32_t blk = 0;
    int size = empty_box(b, bi, c, &blk, lo);
    if (!size) {
        float rho = r->rp + r->al * (t - r->tp);
        if (!sample_into(b, simd, &r->a, cell_ptr(b, blk, c), f, t, r->dt0 * rho * rho, blk, wmax))
            return 0;
        r->j++;
    } else {
        float x = cexit(r, t, R, lo, size);
        if (!(x < r->t1)) return 0;
        float k = r->kp + (x - r->tp) / (r->dt0 * r->rp * (r->rp + r->al * (x - r->tp)));
        int jn = (int)ceilf(k - 0.5f);
        r->j = jn > r->j ? jn : r->j + 1;
    }
    r->t = ct_of(r, (float)r->j + 0.5f);
    return r->t < r->t1;
}

/* ---- one ray, its samples visited ---- */

void nrf_baked_march(const nrf_baked *b, const float o[3], const float d[3], int skip,
                     nrf_baked_visit visit, void *ctx) {
    float R = (float)b->res, g[3], f[3];
    int c[3], lo[3];
    uint32_t blk = 0;
    if (b->contract) {
        cray r;
        if (!cray_begin(b, o, d, &r)) return;
        while (r.t < r.t1) {
            float y[3];
            for (int k = 0; k < 3; k++) y[k] = r.y0[k] + r.t * r.e[k];
            ctr_cells(R, y, g);
            size_t bi = nrf_baked_cell_at(b->res, g, c, f);
            int size = skip ? empty_box(b, bi, c, &blk, lo) : 0;
            if (!size) {
                float rho = r.rp + r.al * (r.t - r.tp);
                if (!visit(ctx, r.t, r.dt0 * rho * rho, g)) return;
                r.j++;
            } else {
                float x = cexit(&r, r.t, R, lo, size);
                if (!(x < r.t1)) return;
                float k = r.kp + (x - r.tp) / (r.dt0 * r.rp * (r.rp + r.al * (x - r.tp)));
                int jn = (int)ceilf(k - 0.5f);
                r.j = jn > r.j ? jn : r.j + 1;
            }
            r.t = ct_of(&r, (float)r.j + 0.5f);
        }
        return;
    }
    bray r;
    if (skip) {
        if (!bray_begin(b, o, d, &r)) return;
    } else { /* every step of the lattice box, ignoring the box of the occupied blocks */
        nrf_baked all = *b;
        for (int k = 0; k < 3; k++) all.occ_lo[k] = 0, all.occ_hi[k] = R;
        if (!bray_begin(&all, o, d, &r)) return;
    }
    while (r.j < r.j1) {
        float t = r.ts + (float)r.j * r.dt;
        for (int k = 0; k < 3; k++) g[k] = r.g0[k] + t * r.gd[k];
        size_t bi = nrf_baked_cell_at(b->res, g, c, f);
        int size = skip ? empty_box(b, bi, c, &blk, lo) : 0;
        if (!size) {
            if (!visit(ctx, t, r.dt, g)) return;
            r.j++;
            continue;
        }
        float te = r.tend;
        for (int k = 0; k < 3; k++) {
            if (r.gd[k] == 0) continue;
            float e = ((float)(r.gd[k] > 0 ? lo[k] + size : lo[k]) - r.g0[k]) * r.inv[k];
            te = e < te ? e : te;
        }
        if (!(te < r.tend)) return;
        int jn = (int)ceilf((te - r.ts) * r.idt);
        r.j = jn > r.j ? jn : r.j + 1;
    }
}

/* ---- rays in lanes ---- */

static inline void ray_out(const ray_acc *a, float *wmax, float *T, float acc[7], float *dep) {
    if (wmax) {
        uint32_t cur = a->vis_blk;
        float sum = a->vis_w;
        vis_add(&cur, &sum, wmax, NRF_BAKED_EMPTY, 0);
    }
    *T = a->T, *dep = a->dep;
    memcpy(acc, a->acc, sizeof(float) * 7);
}

/* n rays -> T [n], acc [n][7], dep [n]; with wmax [nb], each atlas block's largest share of a
 * ray's colour raised to the rays' shares there. LANES rays at a time, step by step, a finished
 * ray's lane taking the next ray. */
#define MARCH_LANES(RAY, BEGIN, STEP)                                                              \
    do {                                                                                           \
        RAY lane[LANES];                                                                           \
        int who[LANES], next = 0, live = 0;                                                        \
        for (int l = 0; l < LANES; l++) who[l] = -1;                                               \
        for (;;) {                                                                                 \
            for (int l = 0; l < LANES; l++) {                                                      \
                if (who[l] >= 0 && STEP(b, simd, &lane[l], wmax)) continue;                        \
                if (who[l] >= 0) {                                                                 \
                    int r = who[l];                                                                \
                    ray_out(&lane[l].a, wmax, &T[r], acc[r], &dep[r]);                             \
                    who[l] = -1, live--;                                                           \
                }                                                                                  \
                while (next < n) { /* a ray that misses everything is finished at once */          \
                    int r = next++;                                                                \
                    if (BEGIN(b, o + 3 * (size_t)r, d + 3 * (size_t)r, &lane[l])) {                \
                        who[l] = r, live++;                                                        \
                        break;                                                                     \
                    }                                                                              \
                    T[r] = 1, dep[r] = 0;                                                          \
                    for (int c = 0; c < 7; c++) acc[r][c] = 0;                                     \
                }                                                                                  \
            }                                                                                      \
            if (!live && next >= n) break;                                                         \
        }                                                                                          \
    } while (0)

static inline __attribute__((always_inline)) void march_task_t(const nrf_baked *b, int simd, int n,
                                                               const float *o, const float *d,
                                                               float *T, float (*acc)[7],
                                                               float *dep, float *wmax) {
    if (b->contract)
        MARCH_LANES(cray, cray_begin, cray_step);
    else
        MARCH_LANES(bray, bray_begin, bray_step);
}

static void march_task_ref(const nrf_baked *b, int n, const float *o, const float *d, float *T,
                           float (*acc)[7], float *dep, float *wmax) {
    march_task_t(b, 0, n, o, d, T, acc, dep, wmax);
}

/* ---- AVX-512: sixteen rays per vector ----
 *
 * The same marches as bray_step and cray_step (their scalar reference), sixteen rays at a time:
 * a lane's position, cell, block, empty box, skip and next sample are computed for all lanes in
 * vectors; the trilinear lookups of the lanes that sample read their cells one lane at a time
 * (gathers cost more than the loads here), and the compositing is vectorised again. A finished
 * ray's lane takes the next ray. */

#define PL 16
#define CMP(a, b, op) _mm512_cmp_ps_mask(a, b, op)
#define MCMP(m, a, b, op) _mm512_mask_cmp_ps_mask(m, a, b, op)

typedef struct {
    float T[PL], dep[PL];
    int who[PL], j[PL];
    uint32_t vis_blk[PL];
    float vis_w[PL];
    float acc[PL][8]; /* [0]: unused, [1..7] the channels (cell8's layout) */
} pack_acc;

/* cell_avx512 into out [8] (out [1..7]: the channels): sigma, 0 (out untouched) when empty. */
T512 static inline float cell8_avx512(const nrf_baked *b, const uint8_t *p, const float f[3],
                                      float out[8]) {
    float s = cell_sigma(b, p, f);
    if (!(s > 0)) return 0;
    __m512 wx = _mm512_insertf32x8(_mm512_set1_ps(1 - f[0]), _mm256_set1_ps(f[0]), 1);
    float wy[2] = {1 - f[1], f[1]}, wz[2] = {1 - f[2], f[2]};
    __m512 acc = _mm512_setzero_ps();
    for (int j = 0; j < 4; j++) {
        const uint8_t *q = p + (j >> 1) * SLICE + (j & 1) * ROW;
        __m512 v = _mm512_cvtepi32_ps(_mm512_cvtepu8_epi32(_mm_loadu_si128((const __m128i *)q)));
        acc = _mm512_fmadd_ps(v, _mm512_mul_ps(wx, _mm512_set1_ps(wy[j & 1] * wz[j >> 1])), acc);
    }
    __m256 h = _mm256_add_ps(_mm512_castps512_ps256(acc), _mm512_extractf32x8_ps(acc, 1));
    _mm256_storeu_ps(out, _mm256_mul_ps(h, _mm256_set1_ps(1.0f / 255.0f)));
    return s;
}

/* The cells of lattice positions g [3] (lanes m): c [3], fractions f [3], block index. */
T512 static inline __m512i cells16(const nrf_baked *b, const __m512 g[3], __m512i c[3],
                                   __m512 f[3]) {
    __m512 R = _mm512_set1_ps((float)b->res);
    __m512i Rm1 = _mm512_set1_epi32(b->res - 1), rb = _mm512_set1_epi32(b->res / NRF_BAKED_BLOCK);
    for (int k = 0; k < 3; k++) {
        __m512 x = _mm512_min_ps(_mm512_max_ps(g[k], _mm512_setzero_ps()), R);
        c[k] = _mm512_min_epi32(_mm512_cvttps_epi32(x), Rm1);
        f[k] = _mm512_sub_ps(x, _mm512_cvtepi32_ps(c[k]));
    }
    __m512i bz = _mm512_srli_epi32(c[2], 3), by = _mm512_srli_epi32(c[1], 3),
            bx = _mm512_srli_epi32(c[0], 3);
    return _mm512_add_epi32(
        _mm512_mullo_epi32(_mm512_add_epi32(_mm512_mullo_epi32(bz, rb), by), rb), bx);
}

/* empty_box for the lanes m: returns the lanes whose group holds density (*blk their atlas
 * block); the others get their box corner lo [3] and side. The index of a block is read only
 * where its distance is 0. */
T512 static inline __mmask16 boxes16(const nrf_baked *b, __mmask16 m, __m512i bi,
                                     const __m512i c[3], __m512i *blk, __m512i lo[3], __m512i *size,
                                     __mmask16 *inblk) {
    __m512i in =
        _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), m, bi, (const int *)b->info, 4);
    __m512i dd = _mm512_and_si512(in, _mm512_set1_epi32(0xff));
    __mmask16 occ = _mm512_mask_cmpgt_epi32_mask(m, in, _mm512_set1_epi32(-1)); /* top bit clear */
    *inblk = occ;
    *blk = in;
    __m512i b2 = _mm512_slli_epi32(*blk, 1), one = _mm512_set1_epi32(1);
    __m512i mlo =
        _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), occ, b2, (const int *)b->occ, 4);
    __m512i mhi = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), occ,
                                              _mm512_add_epi32(b2, one), (const int *)b->occ, 4);
    __m512i g[3];
    for (int k = 0; k < 3; k++)
        g[k] = _mm512_and_si512(_mm512_srli_epi32(c[k], 1), _mm512_set1_epi32(3));
    __m512i bit = _mm512_add_epi32(
        g[0], _mm512_add_epi32(_mm512_slli_epi32(g[1], 2), _mm512_slli_epi32(g[2], 4)));
    __m512i b31 = _mm512_and_si512(bit, _mm512_set1_epi32(31));
    __mmask16 hiw = _mm512_cmpge_epi32_mask(bit, _mm512_set1_epi32(32));
    __m512i word = _mm512_mask_blend_epi32(hiw, mlo, mhi);
    __mmask16 set = _mm512_mask_test_epi32_mask(occ, _mm512_srlv_epi32(word, b31), one);
    /* quarters: QUARTER << sh, sh = (gx >> 1) 2 + (gy >> 1) 8 + (gz >> 1) 32 */
    __m512i sh =
        _mm512_add_epi32(_mm512_slli_epi32(_mm512_srli_epi32(g[0], 1), 1),
                         _mm512_add_epi32(_mm512_slli_epi32(_mm512_srli_epi32(g[1], 1), 3),
                                          _mm512_slli_epi32(_mm512_srli_epi32(g[2], 1), 5)));
    __mmask16 qhi = _mm512_cmpge_epi32_mask(sh, _mm512_set1_epi32(32));
    __m512i qw = _mm512_mask_blend_epi32(qhi, mlo, mhi);
    __m512i qm = _mm512_sllv_epi32(_mm512_set1_epi32((int)QUARTER),
                                   _mm512_and_si512(sh, _mm512_set1_epi32(31)));
    __mmask16 none = _mm512_cmpeq_epi32_mask(_mm512_or_si512(mlo, mhi), _mm512_setzero_si512());
    __mmask16 qempty = _mm512_testn_epi32_mask(qw, qm);
    __m512i sz = _mm512_mask_blend_epi32(qempty, _mm512_set1_epi32(2), _mm512_set1_epi32(4));
    sz = _mm512_mask_blend_epi32(none, sz, _mm512_set1_epi32(8));
    /* empty blocks: the cube of 2 dd - 1 blocks */
    __mmask16 eb = m & ~occ;
    __m512i dm1 = _mm512_sub_epi32(dd, one);
    sz = _mm512_mask_mov_epi32(sz, eb, _mm512_slli_epi32(_mm512_add_epi32(dm1, dd), 3));
    __m512i notm = _mm512_sub_epi32(_mm512_setzero_si512(), sz); /* ~(size - 1) */
    for (int k = 0; k < 3; k++) {
        __m512i lb = _mm512_slli_epi32(_mm512_sub_epi32(_mm512_srli_epi32(c[k], 3), dm1), 3);
        lo[k] = _mm512_mask_blend_epi32(eb, _mm512_and_si512(c[k], notm), lb);
    }
    *size = sz;
    return set;
}

/* The lanes s sample their cells: sigma (0 where every corner is empty) and channels into
 * P->... via ch [PL][8]; returns sigma. */
T512 static inline __m512 lookups16(const nrf_baked *b, __mmask16 s, __m512i blk,
                                    const __m512i c[3], const __m512 f[3], float (*ch)[8]) {
    int32_t bl[PL], cx[PL], cy[PL], cz[PL];
    float fx[PL], fy[PL], fz[PL], sg[PL];
    _mm512_storeu_si512(bl, blk);
    _mm512_storeu_si512(cx, c[0]), _mm512_storeu_si512(cy, c[1]), _mm512_storeu_si512(cz, c[2]);
    _mm512_storeu_ps(fx, f[0]), _mm512_storeu_ps(fy, f[1]), _mm512_storeu_ps(fz, f[2]);
    _mm512_storeu_ps(sg, _mm512_setzero_ps());
    const uint8_t *ps[PL];
    for (unsigned m = s; m; m &= m - 1) { /* the lanes' cells on their way first */
        int l = __builtin_ctz(m), cc[3] = {cx[l], cy[l], cz[l]};
        const uint8_t *p = ps[l] = cell_ptr(b, (uint32_t)bl[l], cc);
        for (int r = 0; r < 4; r++) {
            const uint8_t *q = p + (r >> 1) * SLICE + (r & 1) * ROW;
            __builtin_prefetch(q), __builtin_prefetch(q + 15);
        }
    }
    for (unsigned m = s; m; m &= m - 1) {
        int l = __builtin_ctz(m);
        float ff[3] = {fx[l], fy[l], fz[l]};
        sg[l] = cell8_avx512(b, ps[l], ff, ch[l]);
    }
    return _mm512_loadu_ps(sg);
}

/* Composites the lanes s's samples (sigma sg, steps dt, at t, channels ch) into P; returns the
 * lanes whose rays are done (transmittance below the floor). */
T512 static inline __mmask16 composite16(pack_acc *P, __mmask16 s, __m512 sg, __m512 dt, __m512 t,
                                         float (*ch)[8], __m512i blk, float *wmax) {
    __mmask16 h = MCMP(s, sg, _mm512_setzero_ps(), _CMP_GT_OQ);
    if (!h) return 0;
    __m512 T = _mm512_loadu_ps(P->T), one = _mm512_set1_ps(1.0f);
    __m512 e = nrf_exp512(_mm512_mul_ps(_mm512_sub_ps(_mm512_setzero_ps(), sg), dt));
    __m512 alpha = _mm512_sub_ps(one, e), w = _mm512_mul_ps(T, alpha);
    _mm512_storeu_ps(P->dep, _mm512_mask3_fmadd_ps(w, t, _mm512_loadu_ps(P->dep), h));
    T = _mm512_mask_mul_ps(T, h, T, _mm512_sub_ps(one, alpha));
    __mmask16 done = MCMP(h, T, _mm512_set1_ps(NRF_BAKED_T_FLOOR), _CMP_LT_OQ);
    T = _mm512_mask_mov_ps(T, done, _mm512_setzero_ps());
    _mm512_storeu_ps(P->T, T);
    float ws[PL];
    uint32_t bl[PL];
    _mm512_storeu_ps(ws, w);
    _mm512_storeu_si512(bl, blk);
    for (unsigned m = h; m; m &= m - 1) {
        int l = __builtin_ctz(m);
        __m256 a = _mm256_loadu_ps(P->acc[l]);
        _mm256_storeu_ps(P->acc[l],
                         _mm256_fmadd_ps(_mm256_set1_ps(ws[l]), _mm256_loadu_ps(ch[l]), a));
        if (wmax) vis_add(&P->vis_blk[l], &P->vis_w[l], wmax, bl[l], ws[l]);
    }
    return done;
}

/* A finished lane: its ray's results out. */
static void pack_out(pack_acc *P, int l, float *wmax, float *T, float (*acc)[7], float *dep) {
    int r = P->who[l];
    if (wmax) vis_add(&P->vis_blk[l], &P->vis_w[l], wmax, NRF_BAKED_EMPTY, 0);
    T[r] = P->T[l], dep[r] = P->dep[l];
    memcpy(acc[r], P->acc[l] + 1, sizeof(float) * 7);
    P->who[l] = -1;
}

static void pack_begin(pack_acc *P, int l, int r, const ray_acc *a, int j) {
    P->who[l] = r, P->j[l] = j;
    P->T[l] = a->T, P->dep[l] = 0;
    memset(P->acc[l], 0, sizeof P->acc[l]);
    P->vis_blk[l] = NRF_BAKED_EMPTY, P->vis_w[l] = 0;
}

static inline void miss_out(int r, float *T, float (*acc)[7], float *dep) {
    T[r] = 1, dep[r] = 0;
    for (int c = 0; c < 7; c++) acc[r][c] = 0;
}

/* bounded, 16 rays at a time */
typedef struct {
    pack_acc a;
    float g0[3][PL], gd[3][PL], inv[3][PL], ts[PL], dt[PL], idt[PL], tend[PL];
    int j1[PL];
} bpack;

/* Rays set up sixteen at a time, those that meet the occupied blocks kept in order for the
 * lanes that come free (the others are finished at once). */
typedef struct {
    float g0[3][PL], gd[3][PL], inv[3][PL], ts[PL], dt[PL], idt[PL], tend[PL];
    int j[PL], j1[PL], r[PL], n, at;
} bqueue;

/* bray_begin for rays r0 .. r0 + cnt - 1 (cnt <= 16) */
T512 static void bprep16(const nrf_baked *b, const float *o, const float *d, int r0, int cnt,
                         bqueue *Q, float *T, float (*acc)[7], float *dep) {
    __mmask16 m = (__mmask16)(cnt >= PL ? 0xffff : (1u << cnt) - 1), ok = m;
    __m512i idx =
        _mm512_mullo_epi32(_mm512_set_epi32(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0),
                           _mm512_set1_epi32(3));
    float Rf = (float)b->res;
    __m512 R = _mm512_set1_ps(Rf), zero = _mm512_setzero_ps(), gl = zero;
    __m512 t0 = _mm512_set1_ps(b->near), t1 = _mm512_set1_ps(b->far), u0 = t0, u1 = t1;
    __m512 g0[3], gd[3], inv[3];
    for (int k = 0; k < 3; k++) {
        float sc = Rf / (b->aabb[k + 3] - b->aabb[k]);
        __m512 ov = _mm512_mask_i32gather_ps(zero, m, idx, o + 3 * (size_t)r0 + k, 4);
        __m512 dv = _mm512_mask_i32gather_ps(zero, m, idx, d + 3 * (size_t)r0 + k, 4);
        g0[k] = _mm512_mul_ps(_mm512_sub_ps(ov, _mm512_set1_ps(b->aabb[k])), _mm512_set1_ps(sc));
        gd[k] = _mm512_mul_ps(dv, _mm512_set1_ps(sc));
        gl = _mm512_fmadd_ps(gd[k], gd[k], gl);
        __mmask16 z = _mm512_cmpeq_ps_mask(gd[k], zero);
        __m512 lo = _mm512_set1_ps(b->occ_lo[k]), hi = _mm512_set1_ps(b->occ_hi[k]);
        ok &= ~(z & (CMP(g0[k], zero, _CMP_LT_OQ) | CMP(g0[k], R, _CMP_GT_OQ) |
                     CMP(g0[k], lo, _CMP_LT_OQ) | CMP(g0[k], hi, _CMP_GT_OQ)));
        inv[k] = _mm512_maskz_div_ps((__mmask16)~z, _mm512_set1_ps(1.0f), gd[k]);
        __m512 ta = _mm512_mul_ps(_mm512_sub_ps(zero, g0[k]), inv[k]);
        __m512 tb = _mm512_mul_ps(_mm512_sub_ps(R, g0[k]), inv[k]);
        __m512 ua = _mm512_mul_ps(_mm512_sub_ps(lo, g0[k]), inv[k]);
        __m512 ub = _mm512_mul_ps(_mm512_sub_ps(hi, g0[k]), inv[k]);
        __mmask16 neg = CMP(inv[k], zero, _CMP_LT_OQ), nz = (__mmask16)~z;
        __m512 x = ta;
        ta = _mm512_mask_mov_ps(ta, neg, tb), tb = _mm512_mask_mov_ps(tb, neg, x);
        x = ua, ua = _mm512_mask_mov_ps(ua, neg, ub), ub = _mm512_mask_mov_ps(ub, neg, x);
        t0 = _mm512_mask_max_ps(t0, nz, ta, t0), t1 = _mm512_mask_min_ps(t1, nz, tb, t1);
        u0 = _mm512_mask_max_ps(u0, nz, ua, u0), u1 = _mm512_mask_min_ps(u1, nz, ub, u1);
    }
    ok &= CMP(t0, t1, _CMP_LT_OQ) & CMP(u0, u1, _CMP_LT_OQ);
    __m512 len = _mm512_sqrt_ps(gl), st = _mm512_set1_ps(b->step);
    __m512 dt = _mm512_div_ps(st, len), idt = _mm512_div_ps(len, st);
    __m512 ts = _mm512_fmadd_ps(_mm512_set1_ps(0.5f), dt, t0), end = _mm512_min_ps(u1, t1);
    const int up = _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC;
    __m512i j = _mm512_maskz_cvttps_epi32(
        CMP(u0, ts, _CMP_GT_OQ),
        _mm512_roundscale_ps(_mm512_mul_ps(_mm512_sub_ps(u0, ts), idt), up));
    __m512i j1 = _mm512_maskz_cvttps_epi32(
        CMP(end, ts, _CMP_GT_OQ),
        _mm512_roundscale_ps(_mm512_mul_ps(_mm512_sub_ps(end, ts), idt), up));
    ok &= _mm512_cmplt_epi32_mask(j, j1);
    for (unsigned w = m & ~ok; w; w &= w - 1) miss_out(r0 + __builtin_ctz(w), T, acc, dep);
    for (int k = 0; k < 3; k++) {
        _mm512_mask_compressstoreu_ps(Q->g0[k], ok, g0[k]);
        _mm512_mask_compressstoreu_ps(Q->gd[k], ok, gd[k]);
        _mm512_mask_compressstoreu_ps(Q->inv[k], ok, inv[k]);
    }
    _mm512_mask_compressstoreu_ps(Q->ts, ok, ts), _mm512_mask_compressstoreu_ps(Q->dt, ok, dt);
    _mm512_mask_compressstoreu_ps(Q->idt, ok, idt), _mm512_mask_compressstoreu_ps(Q->tend, ok, end);
    _mm512_mask_compressstoreu_epi32(Q->j, ok, j), _mm512_mask_compressstoreu_epi32(Q->j1, ok, j1);
    _mm512_mask_compressstoreu_epi32(
        Q->r, ok,
        _mm512_add_epi32(_mm512_set1_epi32(r0),
                         _mm512_set_epi32(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0)));
    Q->n = __builtin_popcount(ok), Q->at = 0;
}

/* lane l takes the next ray that meets the occupied blocks; 0 when none is left */
T512 static int bpack_fill(const nrf_baked *b, bpack *P, bqueue *Q, int l, int *next, int n,
                           const float *o, const float *d, float *T, float (*acc)[7], float *dep) {
    while (Q->at == Q->n) {
        if (*next >= n) return 0;
        int cnt = n - *next < PL ? n - *next : PL;
        bprep16(b, o, d, *next, cnt, Q, T, acc, dep);
        *next += cnt;
    }
    int q = Q->at++;
    for (int k = 0; k < 3; k++)
        P->g0[k][l] = Q->g0[k][q], P->gd[k][l] = Q->gd[k][q], P->inv[k][l] = Q->inv[k][q];
    P->ts[l] = Q->ts[q], P->dt[l] = Q->dt[q], P->idt[l] = Q->idt[q], P->tend[l] = Q->tend[q];
    P->j1[l] = Q->j1[q];
    ray_acc a;
    acc_begin(&a);
    pack_begin(&P->a, l, Q->r[q], &a, Q->j[q]);
    return 1;
}

T512 static void march_bounded_avx512(const nrf_baked *b, int n, const float *o, const float *d,
                                      float *T, float (*acc)[7], float *dep, float *wmax) {
    bpack P;
    bqueue Q;
    Q.n = Q.at = 0;
    float ch[PL][8];
    int next = 0;
    __mmask16 live = 0;
    for (int l = 0; l < PL; l++) {
        P.a.who[l] = -1;
        if (bpack_fill(b, &P, &Q, l, &next, n, o, d, T, acc, dep)) live |= (__mmask16)(1u << l);
    }
    while (live) {
        __m512i j = _mm512_loadu_si512(P.a.j);
        __m512 t =
            _mm512_fmadd_ps(_mm512_cvtepi32_ps(j), _mm512_loadu_ps(P.dt), _mm512_loadu_ps(P.ts));
        __m512 g[3], f[3];
        __m512i c[3], lo[3], blk, size;
        for (int k = 0; k < 3; k++)
            g[k] = _mm512_fmadd_ps(t, _mm512_loadu_ps(P.gd[k]), _mm512_loadu_ps(P.g0[k]));
        __m512i bi = cells16(b, g, c, f);
        __mmask16 inblk, s = boxes16(b, live, bi, c, &blk, lo, &size, &inblk), k = live & ~s,
                         done = 0;
        __m512i one = _mm512_set1_epi32(1), j1 = _mm512_loadu_si512(P.j1);
        if (s) {
            __m512 sg = lookups16(b, s, blk, c, f, ch);
            done |= composite16(&P.a, s, sg, _mm512_loadu_ps(P.dt), t, ch, blk, wmax);
            j = _mm512_mask_add_epi32(j, s, j, one);
        }
        if (k) { /* to the first step past where the ray leaves its box */
            __m512 te = _mm512_loadu_ps(P.tend), inf = _mm512_set1_ps(INFINITY);
            __m512 x = te;
            for (int a = 0; a < 3; a++) {
                __m512 gd = _mm512_loadu_ps(P.gd[a]);
                __mmask16 pos = CMP(gd, _mm512_setzero_ps(), _CMP_GT_OQ),
                          nz = _mm512_cmpneq_ps_mask(gd, _mm512_setzero_ps());
                __m512i face = _mm512_mask_add_epi32(lo[a], pos, lo[a], size);
                __m512 e =
                    _mm512_mul_ps(_mm512_sub_ps(_mm512_cvtepi32_ps(face), _mm512_loadu_ps(P.g0[a])),
                                  _mm512_loadu_ps(P.inv[a]));
                x = _mm512_min_ps(x, _mm512_mask_mov_ps(inf, nz, e));
            }
            __mmask16 over = MCMP(k, x, te, _CMP_NLT_UQ); /* past the end: done */
            done |= over;
            k &= ~over;
            __m512 q =
                _mm512_mul_ps(_mm512_sub_ps(x, _mm512_loadu_ps(P.ts)), _mm512_loadu_ps(P.idt));
            __m512i jn = _mm512_cvttps_epi32(
                _mm512_roundscale_ps(q, _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC));
            j = _mm512_mask_max_epi32(j, k, jn, _mm512_add_epi32(j, one));
        }
        done |= _mm512_mask_cmpge_epi32_mask(live & ~done, j, j1);
        _mm512_storeu_si512(P.a.j, j);
        for (unsigned m = done; m; m &= m - 1) {
            int l = __builtin_ctz(m);
            pack_out(&P.a, l, wmax, T, acc, dep);
            live &= (__mmask16) ~(1u << l);
            if (bpack_fill(b, &P, &Q, l, &next, n, o, d, T, acc, dep)) live |= (__mmask16)(1u << l);
        }
    }
}

/* contracted, 16 rays at a time */
typedef struct {
    pack_acc a;
    float y0[3][PL], e[3][PL], ie[3][PL], t[PL], tp[PL], te[PL], rp[PL], al[PL], kp[PL];
    int pf[PL];
} cpack;

/* The lanes' piece of rho and their place on it, in vectors. */
typedef struct {
    __m512 y0[3], e[3], ie[3], tp, te, rp, al, kp;
    __m512i pf;
} cvec;

/* line f (a scalar for every lane) at t, and its slope */
T512 static inline __m512 cline16(const cvec *v, int f, __m512 t) {
    if (f == 6) return _mm512_set1_ps(1.0f);
    __m512 x = _mm512_fmadd_ps(t, v->e[f >> 1], v->y0[f >> 1]);
    return f & 1 ? _mm512_sub_ps(_mm512_setzero_ps(), x) : x;
}
T512 static inline __m512 cslope16(const cvec *v, int f) {
    if (f == 6) return _mm512_setzero_ps();
    return f & 1 ? _mm512_sub_ps(_mm512_setzero_ps(), v->e[f >> 1]) : v->e[f >> 1];
}

/* cpiece for the lanes m, from t on, steeper than s0 */
T512 static void cpiece16(cvec *v, __mmask16 m, __m512 t, __m512 s0, int first) {
    __m512i best = _mm512_set1_epi32(-1);
    __m512 bv = _mm512_setzero_ps(), bs = _mm512_setzero_ps(), one = _mm512_set1_ps(1.0f);
    __mmask16 have = 0;
    for (int f = 0; f < CTR_PIECES; f++) {
        __m512 s = cslope16(v, f), x = cline16(v, f, t);
        __mmask16 cand = first ? m : MCMP(m, s, s0, _CMP_GT_OQ);
        __m512 tol = _mm512_mul_ps(_mm512_set1_ps(1e-6f), _mm512_max_ps(_mm512_abs_ps(x), one));
        __mmask16 take =
            cand & (~have | CMP(x, _mm512_add_ps(bv, tol), _CMP_GT_OQ) |
                    (CMP(x, _mm512_sub_ps(bv, tol), _CMP_GE_OQ) & CMP(s, bs, _CMP_GT_OQ)));
        best = _mm512_mask_mov_epi32(best, take, _mm512_set1_epi32(f));
        bv = _mm512_mask_mov_ps(bv, take, x);
        bs = _mm512_mask_mov_ps(bs, take, s);
        have |= take;
    }
    __mmask16 none = m & ~have;
    if (none) { /* keep the line: the last piece */
        int pf[PL];
        float bvs[PL], bss[PL], ts[PL];
        _mm512_storeu_si512(pf, v->pf), _mm512_storeu_ps(bvs, bv), _mm512_storeu_ps(bss, bs);
        _mm512_storeu_ps(ts, t);
        int bst[PL];
        _mm512_storeu_si512(bst, best);
        for (unsigned q = none; q; q &= q - 1) {
            int l = __builtin_ctz(q), fl = pf[l];
            float e = fl == 6 ? 0 : v->e[fl >> 1][l],
                  y = fl == 6 ? 1 : v->y0[fl >> 1][l] + ts[l] * e;
            bst[l] = fl, bss[l] = fl & 1 && fl != 6 ? -e : e, bvs[l] = fl & 1 && fl != 6 ? -y : y;
        }
        best = _mm512_loadu_si512(bst), bv = _mm512_loadu_ps(bvs), bs = _mm512_loadu_ps(bss);
    }
    __m512 te = _mm512_set1_ps(INFINITY);
    for (int f = 0; f < CTR_PIECES; f++) {
        __m512 s = cslope16(v, f);
        __mmask16 st = MCMP(have, s, bs, _CMP_GT_OQ);
        if (!st) continue;
        __m512 gap = _mm512_max_ps(_mm512_sub_ps(bv, cline16(v, f, t)), _mm512_setzero_ps());
        __m512 x = _mm512_add_ps(t, _mm512_div_ps(gap, _mm512_sub_ps(s, bs)));
        te = _mm512_mask_min_ps(te, st, te, x);
    }
    v->pf = _mm512_mask_mov_epi32(v->pf, m, best);
    v->tp = _mm512_mask_mov_ps(v->tp, m, t);
    v->te = _mm512_mask_mov_ps(v->te, m, te);
    v->rp = _mm512_mask_mov_ps(v->rp, m, _mm512_max_ps(bv, one));
    v->al = _mm512_mask_mov_ps(v->al, m, bs);
}

T512 static inline void cadvance16(cvec *v, __mmask16 m, __m512 dt0) {
    __m512 dtp = _mm512_sub_ps(v->te, v->tp), rho = _mm512_fmadd_ps(v->al, dtp, v->rp);
    v->kp = _mm512_mask_add_ps(v->kp, m, v->kp,
                               _mm512_div_ps(dtp, _mm512_mul_ps(_mm512_mul_ps(dt0, v->rp), rho)));
    cpiece16(v, m, v->te, v->al, 0);
}

/* ct_of for the lanes m: t of k (INFINITY where no piece reaches it) */
T512 static __m512 ct16(cvec *v, __mmask16 m, __m512 k, __m512 dt0, __m512 t1) {
    __m512 res = _mm512_set1_ps(INFINITY), one = _mm512_set1_ps(1.0f);
    while (m) {
        __m512 dk = _mm512_sub_ps(k, v->kp);
        __m512 den = _mm512_fnmadd_ps(_mm512_mul_ps(_mm512_mul_ps(dt0, v->al), v->rp), dk, one);
        __m512 t = _mm512_add_ps(
            v->tp,
            _mm512_div_ps(_mm512_mul_ps(_mm512_mul_ps(_mm512_mul_ps(dt0, v->rp), v->rp), dk), den));
        __mmask16 ok = MCMP(m, den, _mm512_setzero_ps(), _CMP_GT_OQ) & CMP(t, v->te, _CMP_LE_OQ);
        res = _mm512_mask_mov_ps(res, ok, t);
        m &= ~ok;
        m &= CMP(v->te, t1, _CMP_LT_OQ); /* the others: no piece reaches k */
        if (m) cadvance16(v, m, dt0);
    }
    return res;
}

typedef struct {
    float y0[3][PL], e[3][PL], ie[3][PL], t[PL], tp[PL], te[PL], rp[PL], al[PL], kp[PL];
    int pf[PL], r[PL], n, at;
} cqueue;

/* cray_begin for rays r0 .. r0 + cnt - 1 (cnt <= 16) */
T512 static void cprep16(const nrf_baked *b, const float *o, const float *d, int r0, int cnt,
                         cqueue *Q, float *T, float (*acc)[7], float *dep) {
    __mmask16 m = (__mmask16)(cnt >= PL ? 0xffff : (1u << cnt) - 1);
    __m512i iota = _mm512_set_epi32(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0);
    __m512i idx = _mm512_mullo_epi32(iota, _mm512_set1_epi32(3));
    __m512 zero = _mm512_setzero_ps();
    float hmin = 1e30f;
    cvec v;
    for (int k = 0; k < 3; k++) {
        float h = 0.5f * (b->aabb[k + 3] - b->aabb[k]);
        __m512 ov = _mm512_mask_i32gather_ps(zero, m, idx, o + 3 * (size_t)r0 + k, 4);
        __m512 dv = _mm512_mask_i32gather_ps(zero, m, idx, d + 3 * (size_t)r0 + k, 4);
        __m512 hv = _mm512_set1_ps(h);
        v.y0[k] = _mm512_div_ps(_mm512_sub_ps(ov, _mm512_set1_ps(b->aabb[k] + h)), hv);
        v.e[k] = _mm512_div_ps(dv, hv);
        v.ie[k] = _mm512_div_ps(hv, dv);
        hmin = h < hmin ? h : hmin;
    }
    __m512 dt0 = _mm512_set1_ps(b->step * 4.0f * hmin / (float)b->res), t1 = _mm512_set1_ps(b->far);
    v.kp = zero, v.pf = _mm512_set1_epi32(6);
    v.tp = v.te = v.rp = v.al = zero;
    cpiece16(&v, m, _mm512_set1_ps(b->near), zero, 1);
    __m512 t = ct16(&v, m, _mm512_set1_ps(0.5f), dt0, t1);
    __mmask16 ok = MCMP(m, t, t1, _CMP_LT_OQ);
    for (unsigned w = m & ~ok; w; w &= w - 1) miss_out(r0 + __builtin_ctz(w), T, acc, dep);
    for (int k = 0; k < 3; k++) {
        _mm512_mask_compressstoreu_ps(Q->y0[k], ok, v.y0[k]);
        _mm512_mask_compressstoreu_ps(Q->e[k], ok, v.e[k]);
        _mm512_mask_compressstoreu_ps(Q->ie[k], ok, v.ie[k]);
    }
    _mm512_mask_compressstoreu_ps(Q->t, ok, t), _mm512_mask_compressstoreu_ps(Q->tp, ok, v.tp);
    _mm512_mask_compressstoreu_ps(Q->te, ok, v.te), _mm512_mask_compressstoreu_ps(Q->rp, ok, v.rp);
    _mm512_mask_compressstoreu_ps(Q->al, ok, v.al), _mm512_mask_compressstoreu_ps(Q->kp, ok, v.kp);
    _mm512_mask_compressstoreu_epi32(Q->pf, ok, v.pf);
    _mm512_mask_compressstoreu_epi32(Q->r, ok, _mm512_add_epi32(_mm512_set1_epi32(r0), iota));
    Q->n = __builtin_popcount(ok), Q->at = 0;
}

T512 static int cpack_fill(const nrf_baked *b, cpack *P, cqueue *Q, int l, int *next, int n,
                           const float *o, const float *d, float *T, float (*acc)[7], float *dep) {
    while (Q->at == Q->n) {
        if (*next >= n) return 0;
        int cnt = n - *next < PL ? n - *next : PL;
        cprep16(b, o, d, *next, cnt, Q, T, acc, dep);
        *next += cnt;
    }
    int q = Q->at++;
    for (int k = 0; k < 3; k++)
        P->y0[k][l] = Q->y0[k][q], P->e[k][l] = Q->e[k][q], P->ie[k][l] = Q->ie[k][q];
    P->t[l] = Q->t[q], P->tp[l] = Q->tp[q], P->te[l] = Q->te[q], P->rp[l] = Q->rp[q];
    P->al[l] = Q->al[q], P->kp[l] = Q->kp[q], P->pf[l] = Q->pf[q];
    ray_acc a;
    acc_begin(&a);
    pack_begin(&P->a, l, Q->r[q], &a, 0);
    return 1;
}

T512 static inline __m512 first_root16(__m512 A, __m512 B, __m512 C) {
    __m512 zero = _mm512_setzero_ps(), inf = _mm512_set1_ps(INFINITY);
    __m512 disc = _mm512_fnmadd_ps(_mm512_mul_ps(_mm512_set1_ps(4.0f), A), C, _mm512_mul_ps(B, B));
    __m512 sq = _mm512_sqrt_ps(_mm512_max_ps(disc, zero));
    __mmask16 bp = CMP(B, zero, _CMP_GT_OQ);
    /* B > 0: -2C / (B + sq), else (sq - B) / 2A: one division */
    __m512 num =
        _mm512_mask_blend_ps(bp, _mm512_sub_ps(sq, B), _mm512_mul_ps(_mm512_set1_ps(-2.0f), C));
    __m512 den = _mm512_mask_blend_ps(bp, _mm512_add_ps(A, A), _mm512_add_ps(B, sq));
    __m512 r = _mm512_div_ps(num, den);
    __mmask16 never = (bp & CMP(disc, zero, _CMP_LT_OQ)) | (~bp & CMP(A, zero, _CMP_NGT_UQ));
    r = _mm512_mask_mov_ps(r, never, inf);
    return _mm512_mask_mov_ps(zero, CMP(C, zero, _CMP_LT_OQ), r);
}

/* cpiece_exit for every lane: from t on, the exit from the box [L, H] of contracted space on the
 * lane's current piece */
T512 static __m512 cexit16_piece(const cvec *v, __m512 t, const __m512 L[3], const __m512 H[3]) {
    __m512 zero = _mm512_setzero_ps(), inf = _mm512_set1_ps(INFINITY), one = _mm512_set1_ps(1.0f),
           two = _mm512_set1_ps(2.0f);
    __m512 y[3];
    for (int k = 0; k < 3; k++) y[k] = _mm512_fmadd_ps(t, v->e[k], v->y0[k]);
    __mmask16 in = _mm512_cmpeq_epi32_mask(v->pf, _mm512_set1_epi32(6));
    __m512 x = inf, xi = inf;
    if (in) { /* the identity */
        for (int k = 0; k < 3; k++) {
            __m512 e = v->e[k];
            __mmask16 pos = CMP(e, zero, _CMP_GT_OQ), neg = CMP(e, zero, _CMP_LT_OQ);
            __m512 tau =
                _mm512_mul_ps(_mm512_sub_ps(_mm512_mask_blend_ps(pos, L[k], H[k]), y[k]), v->ie[k]);
            xi = _mm512_mask_min_ps(xi, pos | neg, xi, tau);
        }
    }
    __mmask16 out = ~in;
    if (out) {
        __m512i a = _mm512_srli_epi32(v->pf, 1);
        __mmask16 neg = _mm512_test_epi32_mask(v->pf, _mm512_set1_epi32(1)), ax[3];
        for (int k = 0; k < 3; k++) ax[k] = _mm512_cmpeq_epi32_mask(a, _mm512_set1_epi32(k));
        __m512 ya = y[0], ea = v->e[0], iea = v->ie[0], La = L[0], Ha = H[0];
        for (int k = 1; k < 3; k++) {
            ya = _mm512_mask_mov_ps(ya, ax[k], y[k]), ea = _mm512_mask_mov_ps(ea, ax[k], v->e[k]);
            iea = _mm512_mask_mov_ps(iea, ax[k], v->ie[k]);
            La = _mm512_mask_mov_ps(La, ax[k], L[k]), Ha = _mm512_mask_mov_ps(Ha, ax[k], H[k]);
        }
        __m512 sg = _mm512_mask_mov_ps(one, neg, _mm512_set1_ps(-1.0f));
        __m512 w = _mm512_max_ps(_mm512_mul_ps(sg, ya), one), al = _mm512_mul_ps(sg, ea);
        __m512 pl = _mm512_mask_blend_ps(neg, La, _mm512_sub_ps(zero, Ha));
        __m512 ph = _mm512_mask_blend_ps(neg, Ha, _mm512_sub_ps(zero, La));
        __mmask16 up = CMP(al, zero, _CMP_GT_OQ) & CMP(ph, two, _CMP_LT_OQ);
        __mmask16 dn = CMP(al, zero, _CMP_LT_OQ) & CMP(pl, one, _CMP_GT_OQ);
        __m512 wb = _mm512_div_ps(one, _mm512_sub_ps(two, _mm512_mask_blend_ps(dn, ph, pl)));
        x = _mm512_mask_mul_ps(x, up | dn, _mm512_sub_ps(wb, w), _mm512_mul_ps(sg, iea));
        __m512 w1 = _mm512_fmsub_ps(two, w, one), ww = _mm512_mul_ps(w, w);
        for (int bb = 0; bb < 3; bb++) {
            __mmask16 other = out & ~ax[bb];
            __m512 yb = y[bb], eb = v->e[bb], Hb = H[bb], Lb = L[bb];
            __mmask16 hm = other & CMP(Hb, two, _CMP_LT_OQ);
            if (hm) { /* (2w - 1) y_b - H w^2 <= 0 */
                __m512 C = _mm512_fnmadd_ps(Hb, ww, _mm512_mul_ps(w1, yb));
                __m512 B = _mm512_fmadd_ps(
                    w1, eb, _mm512_mul_ps(_mm512_mul_ps(two, al), _mm512_fnmadd_ps(Hb, w, yb)));
                __m512 A = _mm512_mul_ps(al, _mm512_fnmadd_ps(Hb, al, _mm512_mul_ps(two, eb)));
                x = _mm512_mask_min_ps(x, hm, x, first_root16(A, B, C));
            }
            __mmask16 lm = other & CMP(Lb, _mm512_set1_ps(-2.0f), _CMP_GT_OQ);
            if (lm) { /* L w^2 - (2w - 1) y_b <= 0 */
                __m512 C = _mm512_fmsub_ps(Lb, ww, _mm512_mul_ps(w1, yb));
                __m512 B = _mm512_fmsub_ps(_mm512_mul_ps(two, al), _mm512_fmsub_ps(Lb, w, yb),
                                           _mm512_mul_ps(w1, eb));
                __m512 A = _mm512_mul_ps(al, _mm512_fmsub_ps(Lb, al, _mm512_mul_ps(two, eb)));
                x = _mm512_mask_min_ps(x, lm, x, first_root16(A, B, C));
            }
        }
    }
    x = _mm512_mask_mov_ps(x, in, xi);
    return _mm512_add_ps(t, _mm512_max_ps(x, zero));
}

T512 static void march_contracted_avx512(const nrf_baked *b, int n, const float *o, const float *d,
                                         float *T, float (*acc)[7], float *dep, float *wmax) {
    cpack P;
    cqueue Q;
    Q.n = Q.at = 0;
    float ch[PL][8], hmin = 1e30f, Rf = (float)b->res;
    for (int k = 0; k < 3; k++) {
        float h = 0.5f * (b->aabb[k + 3] - b->aabb[k]);
        hmin = h < hmin ? h : hmin;
    }
    __m512 dt0 = _mm512_set1_ps(b->step * 4.0f * hmin / Rf), t1 = _mm512_set1_ps(b->far);
    __m512 q = _mm512_set1_ps(0.25f * Rf), one = _mm512_set1_ps(1.0f), two = _mm512_set1_ps(2.0f),
           sc = _mm512_set1_ps(4.0f / Rf);
    int next = 0;
    __mmask16 live = 0;
    for (int l = 0; l < PL; l++) {
        P.a.who[l] = -1;
        if (cpack_fill(b, &P, &Q, l, &next, n, o, d, T, acc, dep)) live |= (__mmask16)(1u << l);
    }
    while (live) {
        cvec v;
        for (int k = 0; k < 3; k++)
            v.y0[k] = _mm512_loadu_ps(P.y0[k]), v.e[k] = _mm512_loadu_ps(P.e[k]),
            v.ie[k] = _mm512_loadu_ps(P.ie[k]);
        v.tp = _mm512_loadu_ps(P.tp), v.te = _mm512_loadu_ps(P.te), v.rp = _mm512_loadu_ps(P.rp);
        v.al = _mm512_loadu_ps(P.al), v.kp = _mm512_loadu_ps(P.kp), v.pf = _mm512_loadu_si512(P.pf);
        __m512 t = _mm512_loadu_ps(P.t), y[3], g[3], f[3];
        __m512i j = _mm512_loadu_si512(P.a.j), c[3], lo[3], blk, size, oi = _mm512_set1_epi32(1);
        for (int k = 0; k < 3; k++) y[k] = _mm512_fmadd_ps(t, v.e[k], v.y0[k]);
        /* ctr_cells */
        __m512 m = _mm512_max_ps(_mm512_abs_ps(y[0]),
                                 _mm512_max_ps(_mm512_abs_ps(y[1]), _mm512_abs_ps(y[2])));
        __m512 s = _mm512_div_ps(_mm512_fmsub_ps(two, m, one), _mm512_mul_ps(m, m));
        s = _mm512_mask_mov_ps(one, CMP(m, one, _CMP_GT_OQ), s);
        for (int k = 0; k < 3; k++) g[k] = _mm512_mul_ps(_mm512_fmadd_ps(y[k], s, two), q);
        __m512i bi = cells16(b, g, c, f);
        __mmask16 inblk, sm = boxes16(b, live, bi, c, &blk, lo, &size, &inblk), km = live & ~sm,
                         done = 0;
        if (sm) {
            __m512 sg = lookups16(b, sm, blk, c, f, ch);
            __m512 rho = _mm512_fmadd_ps(v.al, _mm512_sub_ps(t, v.tp), v.rp);
            __m512 dt = _mm512_mul_ps(_mm512_mul_ps(dt0, rho), rho);
            done |= composite16(&P.a, sm, sg, dt, t, ch, blk, wmax);
            j = _mm512_mask_add_epi32(j, sm, j, oi);
        }
        if (km) { /* cexit: the box in contracted space, then along the pieces */
            __m512 L[3], H[3];
            __m512i Ri = _mm512_set1_epi32(b->res);
            for (int k = 0; k < 3; k++) {
                __m512i a = _mm512_max_epi32(lo[k], _mm512_setzero_si512());
                __m512i z = _mm512_min_epi32(_mm512_add_epi32(lo[k], size), Ri);
                L[k] = _mm512_mask_mov_ps(_mm512_fmsub_ps(_mm512_cvtepi32_ps(a), sc, two),
                                          _mm512_cmpeq_epi32_mask(a, _mm512_setzero_si512()),
                                          _mm512_set1_ps(-2.0f));
                H[k] = _mm512_mask_mov_ps(_mm512_fmsub_ps(_mm512_cvtepi32_ps(z), sc, two),
                                          _mm512_cmpeq_epi32_mask(z, Ri), two);
            }
            /* an exit past the piece's end stops there: the lane goes on from the first sample
             * of the next piece (the same samples as cexit's, one round later) */
            __m512 xe = cexit16_piece(&v, t, L, H);
            __m512 x = _mm512_fmadd_ps(_mm512_sub_ps(xe, t), _mm512_set1_ps(1.0f - 1e-4f), t);
            x = _mm512_mask_mov_ps(x, CMP(xe, v.te, _CMP_GT_OQ), v.te);
            __mmask16 over = MCMP(km, x, t1, _CMP_NLT_UQ);
            done |= over;
            km &= ~over;
            __m512 dx = _mm512_sub_ps(x, v.tp);
            __m512 k = _mm512_add_ps(
                v.kp, _mm512_div_ps(dx, _mm512_mul_ps(_mm512_mul_ps(dt0, v.rp),
                                                      _mm512_fmadd_ps(v.al, dx, v.rp))));
            __m512i jn = _mm512_cvttps_epi32(_mm512_roundscale_ps(
                _mm512_sub_ps(k, _mm512_set1_ps(0.5f)), _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC));
            j = _mm512_mask_max_epi32(j, km, jn, _mm512_add_epi32(j, oi));
        }
        __mmask16 go = live & ~done;
        __m512 tn =
            ct16(&v, go, _mm512_add_ps(_mm512_cvtepi32_ps(j), _mm512_set1_ps(0.5f)), dt0, t1);
        done |= MCMP(go, tn, t1, _CMP_NLT_UQ);

        _mm512_storeu_ps(P.t, tn);
        _mm512_storeu_si512(P.a.j, j);
        _mm512_storeu_ps(P.tp, v.tp), _mm512_storeu_ps(P.te, v.te), _mm512_storeu_ps(P.rp, v.rp);
        _mm512_storeu_ps(P.al, v.al), _mm512_storeu_ps(P.kp, v.kp), _mm512_storeu_si512(P.pf, v.pf);
        for (unsigned mm = done; mm; mm &= mm - 1) {
            int l = __builtin_ctz(mm);
            pack_out(&P.a, l, wmax, T, acc, dep);
            live &= (__mmask16) ~(1u << l);
            if (cpack_fill(b, &P, &Q, l, &next, n, o, d, T, acc, dep)) live |= (__mmask16)(1u << l);
        }
    }
}

/* n rays of a task, with each block's largest share of a ray in wmax (NULL: none). */
static void march_task(const nrf_baked *b, int simd, int n, const float *o, const float *d,
                       float *T, float (*acc)[7], float *dep, float *wmax) {
    if (!simd)
        march_task_ref(b, n, o, d, T, acc, dep, wmax);
    else if (b->contract)
        march_contracted_avx512(b, n, o, d, T, acc, dep, wmax);
    else
        march_bounded_avx512(b, n, o, d, T, acc, dep, wmax);
}

nrf_status nrf_baked_render(const nrf_baked *b, int n, const float *o, const float *d,
                            const float bg[3], float *rgb, float *depth, float *opacity) {
    int simd = nrf_cpu_simd() >= NRF_SIMD_AVX512;
    int tasks = (n + RAYS_PER_TASK - 1) / RAYS_PER_TASK;
#pragma omp parallel for schedule(dynamic, 4)
    for (int tk = 0; tk < tasks; tk++) {
        int r0 = tk * RAYS_PER_TASK, cnt = n - r0 < RAYS_PER_TASK ? n - r0 : RAYS_PER_TASK;
        float dif[3 * RAYS_PER_TASK], ft[NRF_BAKE_FEAT * RAYS_PER_TASK], dr[3 * RAYS_PER_TASK];
        float sh[3 * RAYS_PER_TASK], op[RAYS_PER_TASK];
        int idx[RAYS_PER_TASK], m = 0;
        float Tr[RAYS_PER_TASK], accr[RAYS_PER_TASK][7], depr[RAYS_PER_TASK];
        march_task(b, simd, cnt, o + 3 * (size_t)r0, d + 3 * (size_t)r0, Tr, accr, depr, NULL);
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
            march_task(b, simd, cnt, o + 3 * (size_t)r0, d + 3 * (size_t)r0, Tr, accr, depr, mine);
        }
#pragma omp critical
        for (int i = 0; mine && i < b->nb; i++)
            if (mine[i] > wmax[i]) wmax[i] = mine[i];
        free(mine);
    }
    return fail ? nrf_fail(NRF_ERR_NOMEM, "out of memory") : NRF_OK;
}
