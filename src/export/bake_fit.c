/* Lattice points of the bake and the fit of its colours to the training views
 * (export/bake_fit.h). */
#include "export/bake_fit.h"

#include "core/cpu.h"
#include "core/log.h"
#include "core/mem.h"
#include "core/rng.h"
#include "field/sh.h"
#include "scene/camera.h"

#include <immintrin.h>
#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

enum { N = NRF_BAKED_PTS, P = NRF_BAKED_BP, BL = NRF_BAKED_BLOCK };

#define T512 __attribute__((target("avx512f,avx512bw,avx512vl,avx512dq")))

/* ---- marching for the fit ---- */

#define MAX_SAMPLES NRF_BAKE_MAX_SAMPLES
#define CHUNK 256 /* rays per task */
#define RUN 512   /* points of the lazy passes' runs */
typedef nrf_bake_sample fit_sample;

/* The samples of one ray, as the renderers' march (nrf_baked_march) visits them. */
typedef struct {
    const nrf_baked *b;
    const uint8_t *sig;  /* the density code of every flat point, or NULL: the atlas's */
    const uint32_t *map; /* with sc: a flat point's fitted point (the samples hold those) */
    const float *sc;     /* the fitted points' densities (NULL: the codes') */
    fit_sample *smp;
    int n, max;
    float T;
} fit_ray;

static int fit_visit(void *ctx, float t, float dt, const float g[3]) {
    (void)t;
    fit_ray *r = ctx;
    const nrf_baked *b = r->b;
    float f[3];
    size_t base = nrf_baked_cell_point(b, g, f);
    if (base == NRF_BAKED_NO_POINT) return 1;
    float s = 0, tw[8];
    uint32_t pt[8];
    const uint8_t *sig = r->sig ? r->sig : b->atlas;
    const size_t stride = r->sig ? 1 : NRF_BAKED_CH;
    for (int j = 0; j < 8; j++) {
        pt[j] = (uint32_t)(base + (size_t)(((j >> 2) * P + (j >> 1 & 1)) * P + (j & 1)));
        tw[j] = ((j & 1) ? f[0] : 1 - f[0]) * ((j >> 1 & 1) ? f[1] : 1 - f[1]) *
                ((j >> 2) ? f[2] : 1 - f[2]);
        if (r->sc) { /* the fitted point in place of the flat one: ray_grad needs no map */
            uint32_t id = r->map[pt[j]];
            s += id == NRF_BAKED_EMPTY ? 0.0f : tw[j] * r->sc[id];
            pt[j] = id;
        } else {
            s += tw[j] * b->lut[sig[(size_t)pt[j] * stride]];
        }
    }
    if (!(s > 0)) return 1;
    float alpha = 1.0f - expf(-s * dt);
    fit_sample *q = &r->smp[r->n++];
    q->w = r->T * alpha;
    q->T = r->T, q->dt = dt, q->alpha = alpha;
    memcpy(q->pt, pt, sizeof pt);
    memcpy(q->tw, tw, sizeof tw);
    r->T *= 1.0f - alpha;
    if (r->T < NRF_BAKED_T_FLOOR) {
        r->T = 0;
        return 0;
    }
    return r->n < r->max;
}

static int fit_march(const nrf_baked *b, const uint8_t *sig, const uint32_t *map, const float *sc,
                     const float o[3], const float d[3], fit_sample *smp, int max, float *T_out) {
    fit_ray r = {b, sig, map, sc, smp, 0, max, 1.0f};
    if (max > 0) nrf_baked_march(b, o, d, 1, fit_visit, &r);
    *T_out = r.T;
    return r.n;
}

int nrf_bake_march(const nrf_baked *b, const float o[3], const float d[3], fit_sample *smp, int max,
                   float *T_out) {
    return fit_march(b, NULL, NULL, NULL, o, d, smp, max, T_out);
}

/* ---- the fit ---- */

enum { IN = NRF_BAKE_IN, HB = NRF_BAKE_HIDDEN, NMLP = (int)(sizeof(nrf_view_mlp) / sizeof(float)) };

static inline float sigm(float x) {
    return 1.0f / (1.0f + expf(-x));
}

/* One ray's loss and gradients: v [nc][7] the channels, map the compact id of every flat
 * point, sc [nc] the fitted densities (NULL: the codes', not fitted); adds to g [nc][7], gd
 * [nc] (with sc: d loss / d log density) and gm [NMLP]; returns the squared error summed over
 * RGB. */
static float ray_grad(const nrf_baked *b, const uint8_t *sig, const float *v, const uint32_t *map,
                      const float *sc, const nrf_view_mlp *mlp, const float o[3], const float d[3],
                      const float gt[3], const float bg[3], fit_sample *smp, float *g, float *gd,
                      uint8_t *touched, nrf_view_mlp *gm, long *n_samples) {
    float T;
    int n = fit_march(b, sig, sc ? map : NULL, sc, o, d, smp, MAX_SAMPLES, &T);
    *n_samples += n;
    float A = 1.0f - T, acc[7] = {0};
    /* the corners' compact ids in place of their flat points, their values and gradients on
     * their way from memory before the first is read (the pairs along x are neighbours) */
    if (!sc)
        for (int s = 0; s < n; s++)
            for (int j = 0; j < 8; j += 2) __builtin_prefetch(map + smp[s].pt[j]);
    for (int s = 0; s < n; s++)
        for (int j = 0; j < 8; j++) {
            uint32_t id = sc ? smp[s].pt[j] : map[smp[s].pt[j]]; /* (the march's own, with sc) */
            smp[s].pt[j] = id;
            if (!(j & 1)) { /* the pair's 14 floats (an address, not an access: may pass the end) */
                uintptr_t pv = (uintptr_t)(v + 7 * (size_t)id),
                          pg = (uintptr_t)(g + 7 * (size_t)id);
                __builtin_prefetch((const void *)pv), __builtin_prefetch((const void *)(pv + 52));
                __builtin_prefetch((const void *)pg, 1);
                __builtin_prefetch((const void *)(pg + 52), 1);
            }
        }
    for (int s = 0; s < n; s++)
        for (int j = 0; j < 8; j++) {
            const float *vv = v + 7 * (size_t)smp[s].pt[j];
            float w = smp[s].w * smp[s].tw[j];
            for (int c = 0; c < 7; c++) acc[c] += w * vv[c];
        }
    if (A < 1e-4f) {
        float e = 0;
        for (int c = 0; c < 3; c++) e += (bg[c] - gt[c]) * (bg[c] - gt[c]);
        return e;
    }
    float inv = 1.0f / A, x[IN], a[3], h0[HB], h1[HB], rgb[3];
    int clamped[3];
    for (int c = 0; c < 3; c++) {
        float D = acc[c] * inv;
        clamped[c] = D < 1.0f / 512 || D > 511.0f / 512;
        D = D < 1.0f / 512 ? 1.0f / 512 : D > 511.0f / 512 ? 511.0f / 512 : D;
        x[c] = D;
        a[c] = logf(D / (1.0f - D));
    }
    for (int k = 0; k < NRF_BAKE_FEAT; k++) x[3 + k] = acc[3 + k] * inv;
    nrf_sh4_encode(x + 3 + NRF_BAKE_FEAT, 16, d, 1);
    for (int j = 0; j < HB; j++) h0[j] = mlp->b0[j];
    for (int k = 0; k < IN; k++)
        for (int j = 0; j < HB; j++) h0[j] += x[k] * mlp->w0[k][j];
    for (int j = 0; j < HB; j++) h1[j] = mlp->b1[j];
    for (int k = 0; k < HB; k++) {
        float h = h0[k] > 0 ? h0[k] : 0;
        for (int j = 0; j < HB; j++) h1[j] += h * mlp->w1[k][j];
    }
    float dz[3], dpx[3], e = 0;
    for (int c = 0; c < 3; c++) {
        float r = mlp->b2[c];
        for (int k = 0; k < HB; k++) r += (h1[k] > 0 ? h1[k] : 0) * mlp->w2[k][c];
        rgb[c] = sigm(a[c] + r);
        float px = A * rgb[c] + (1.0f - A) * bg[c], diff = px - gt[c];
        e += diff * diff;
        dpx[c] = 2.0f * diff;
        dz[c] = dpx[c] * A * rgb[c] * (1.0f - rgb[c]);
    }
    /* the view MLP's backward */
    float dh1[HB], dh0[HB], dx[IN];
    for (int k = 0; k < HB; k++) {
        float h = h1[k] > 0 ? h1[k] : 0, s = 0;
        for (int c = 0; c < 3; c++) {
            gm->w2[k][c] += h * dz[c];
            s += mlp->w2[k][c] * dz[c];
        }
        dh1[k] = h1[k] > 0 ? s : 0;
    }
    for (int c = 0; c < 3; c++) gm->b2[c] += dz[c];
    for (int k = 0; k < HB; k++) {
        float h = h0[k] > 0 ? h0[k] : 0, s = 0;
        for (int j = 0; j < HB; j++) {
            gm->w1[k][j] += h * dh1[j];
            s += mlp->w1[k][j] * dh1[j];
        }
        dh0[k] = h0[k] > 0 ? s : 0;
    }
    for (int j = 0; j < HB; j++) gm->b1[j] += dh1[j], gm->b0[j] += dh0[j];
    for (int k = 0; k < IN; k++) {
        float s = 0;
        for (int j = 0; j < HB; j++) {
            gm->w0[k][j] += x[k] * dh0[j];
            s += mlp->w0[k][j] * dh0[j];
        }
        dx[k] = s;
    }
    float dacc[7];
    for (int c = 0; c < 3; c++)
        dacc[c] = clamped[c] ? 0 : (dz[c] / (x[c] * (1.0f - x[c])) + dx[c]) * inv;
    for (int k = 0; k < NRF_BAKE_FEAT; k++) dacc[3 + k] = dx[3 + k] * inv;
    for (int s = 0; s < n; s++)
        for (int j = 0; j < 8; j++) {
            uint32_t id = smp[s].pt[j];
            float *gg = g + 7 * (size_t)id, w = smp[s].w * smp[s].tw[j];
            for (int c = 0; c < 7; c++) gg[c] += w * dacc[c];
            touched[id] = 1;
        }
    if (sc) {
        /* the pixel is A rgb(acc / A) + (1 - A) bg with acc = sum w_s c_s, A = sum w_s: dL/dw_s
         * = dacc . c_s + dL/dA; w_s = T_s alpha_s, so dL/dsigma_s = dt_s (T_{s+1} G_s - sum over
         * the later samples of w_k G_k), and each corner's log density gets its trilinear
         * share times its density */
        float dA = 0, tail = 0;
        if (T > 0) { /* a ray stopped at the transmittance floor has A = 1 whatever its samples */
            for (int c = 0; c < 3; c++) dA += dpx[c] * (rgb[c] - bg[c]);
            for (int c = 0; c < 7; c++) dA -= dacc[c] * acc[c] * inv;
        }
        for (int s = n - 1; s >= 0; s--) {
            float cs[7] = {0, 0, 0, 0, 0, 0, 0}, G = dA;
            for (int j = 0; j < 8; j++) {
                const float *vv = v + 7 * (size_t)smp[s].pt[j];
                for (int c = 0; c < 7; c++) cs[c] += smp[s].tw[j] * vv[c];
            }
            for (int c = 0; c < 7; c++) G += dacc[c] * cs[c];
            float ds = smp[s].dt * (smp[s].T * (1.0f - smp[s].alpha) * G - tail);
            tail += smp[s].w * G;
            for (int j = 0; j < 8; j++) {
                uint32_t id = smp[s].pt[j];
                gd[id] += ds * smp[s].tw[j] * sc[id];
            }
        }
    }
    return e;
}

float nrf_bake_ray_loss(const nrf_baked *b, const uint32_t *map, const float *v, const float *sc,
                        const nrf_view_mlp *mlp, const float o[3], const float d[3],
                        const float gt[3], const float bg[3], float *g, float *gd,
                        uint8_t *touched) {
    fit_sample *smp = malloc(sizeof(fit_sample) * MAX_SAMPLES);
    if (!smp) return NAN;
    nrf_view_mlp gm;
    memset(&gm, 0, sizeof gm);
    long ns = 0;
    float e = ray_grad(b, NULL, v, map, sc, mlp, o, d, gt, bg, smp, g, gd, touched, &gm, &ns);
    free(smp);
    return e;
}

static inline void adam(float *p, float *m, float *v, float g, float lr, float bc1, float bc2) {
    *m = 0.9f * *m + 0.1f * g;
    *v = 0.99f * *v + 0.01f * g * g;
    *p -= lr * (*m / bc1) / (sqrtf(*v / bc2) + 1e-8f);
}

/* The two cache lines a point's 7 floats may span, on their way (for writing). */
static inline void prefetch7(const float *p) {
    __builtin_prefetch(p, 1), __builtin_prefetch(p + 6, 1);
}

/* Whether points e0 .. e0 + 7 were touched by any of the nt threads this step: byte i of the
 * result for point e0 + i (the flags of each thread ncp apart). */
static inline uint64_t touched8(const uint8_t *touched, size_t ncp, int nt, size_t e0) {
    uint64_t any = 0;
    for (int t = 0; t < nt; t++) {
        uint64_t w;
        memcpy(&w, touched + ncp * (size_t)t + e0, 8);
        any |= w;
    }
    return any;
}

/* Adam on the 7 channels of point e (values v, moments m1 m2), its gradient the sum of the nt
 * threads' (nv apart, zeroed here), the value clamped to [0, 1]. */
static void adam7_ref(float *v, float *m1, float *m2, float *g, size_t nv, int nt, size_t e,
                      float lr, float bc1, float bc2) {
    for (int c = 0; c < 7; c++) {
        size_t q = 7 * e + c;
        float gg = 0;
        for (int t = 0; t < nt; t++) gg += g[nv * (size_t)t + q], g[nv * (size_t)t + q] = 0;
        adam(&v[q], &m1[q], &m2[q], gg, lr, bc1, bc2);
        v[q] = v[q] < 0 ? 0 : v[q] > 1 ? 1 : v[q];
    }
}

/* adam7_ref with the channels in one vector: the same operations in the same order (no fused
 * multiply-adds), so the same bits. */
T512 static void adam7_avx512(float *v, float *m1, float *m2, float *g, size_t nv, int nt, size_t e,
                              float lr, float bc1, float bc2) {
    const __mmask8 k = 0x7f;
    const __m256 zero = _mm256_setzero_ps();
    float *pv = v + 7 * e, *pm = m1 + 7 * e, *ps = m2 + 7 * e;
    __m256 gg = zero;
    for (int t = 0; t < nt; t++) {
        float *pg = g + nv * (size_t)t + 7 * e;
        gg = _mm256_add_ps(gg, _mm256_maskz_loadu_ps(k, pg));
        _mm256_mask_storeu_ps(pg, k, zero);
    }
    __m256 m = _mm256_add_ps(_mm256_mul_ps(_mm256_set1_ps(0.9f), _mm256_maskz_loadu_ps(k, pm)),
                             _mm256_mul_ps(_mm256_set1_ps(0.1f), gg));
    __m256 s2 = _mm256_add_ps(_mm256_mul_ps(_mm256_set1_ps(0.99f), _mm256_maskz_loadu_ps(k, ps)),
                              _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(0.01f), gg), gg));
    __m256 num = _mm256_mul_ps(_mm256_set1_ps(lr), _mm256_div_ps(m, _mm256_set1_ps(bc1)));
    __m256 den = _mm256_add_ps(_mm256_sqrt_ps(_mm256_div_ps(s2, _mm256_set1_ps(bc2))),
                               _mm256_set1_ps(1e-8f));
    __m256 p = _mm256_sub_ps(_mm256_maskz_loadu_ps(k, pv), _mm256_div_ps(num, den));
    p = _mm256_mask_mov_ps(p, _mm256_cmp_ps_mask(p, zero, _CMP_LT_OQ), zero);
    p = _mm256_mask_mov_ps(p, _mm256_cmp_ps_mask(p, _mm256_set1_ps(1.0f), _CMP_GT_OQ),
                           _mm256_set1_ps(1.0f));
    _mm256_mask_storeu_ps(pm, k, m);
    _mm256_mask_storeu_ps(ps, k, s2);
    _mm256_mask_storeu_ps(pv, k, p);
}

void nrf_bake_adam7(int simd, float *v, float *m1, float *m2, float *g, size_t nv, int nt, size_t e,
                    float lr, float bc1, float bc2) {
    if (simd)
        adam7_avx512(v, m1, m2, g, nv, nt, e, lr, bc1, bc2);
    else
        adam7_ref(v, m1, m2, g, nv, nt, e, lr, bc1, bc2);
}

/* The smoothness prior's pull on point e (flat index f of its canonical copy): sm times the
 * sum of its differences from its lattice neighbours within the block, added to g [e][7]. */
static void prior7_ref(const float *v, const uint32_t *map, size_t f, size_t e, float sm,
                       float *g) {
    const int stride[3] = {1, P, P * P};
    int p = (int)(f % N), l[3] = {p % P, p / P % P, p / (P * P)};
    float lap[7] = {0, 0, 0, 0, 0, 0, 0};
    const float *ve = v + 7 * e;
    for (int k = 0; k < 3; k++)
        for (int sd = -1; sd <= 1; sd += 2) {
            if (sd < 0 ? l[k] == 0 : l[k] == P - 1) continue;
            uint32_t q = map[(size_t)((ptrdiff_t)f + sd * stride[k])];
            if (q == NRF_BAKED_EMPTY) continue;
            const float *vq = v + 7 * (size_t)q;
            for (int c = 0; c < 7; c++) lap[c] += ve[c] - vq[c];
        }
    for (int c = 0; c < 7; c++) g[7 * e + c] += sm * lap[c];
}

/* prior7_ref with the channels in one vector, the same operations in the same order. */
T512 static void prior7_avx512(const float *v, const uint32_t *map, size_t f, size_t e, float sm,
                               float *g) {
    const int stride[3] = {1, P, P * P};
    const __mmask8 m = 0x7f;
    int p = (int)(f % N), l[3] = {p % P, p / P % P, p / (P * P)};
    __m256 lap = _mm256_setzero_ps(), ve = _mm256_maskz_loadu_ps(m, v + 7 * e);
    for (int k = 0; k < 3; k++)
        for (int sd = -1; sd <= 1; sd += 2) {
            if (sd < 0 ? l[k] == 0 : l[k] == P - 1) continue;
            uint32_t q = map[(size_t)((ptrdiff_t)f + sd * stride[k])];
            if (q == NRF_BAKED_EMPTY) continue;
            lap =
                _mm256_add_ps(lap, _mm256_sub_ps(ve, _mm256_maskz_loadu_ps(m, v + 7 * (size_t)q)));
        }
    float *pg = g + 7 * e;
    _mm256_mask_storeu_ps(
        pg, m, _mm256_add_ps(_mm256_maskz_loadu_ps(m, pg), _mm256_mul_ps(_mm256_set1_ps(sm), lap)));
}

void nrf_bake_prior7(int simd, const float *v, const uint32_t *map, size_t f, size_t e, float sm,
                     float *g) {
    if (simd)
        prior7_avx512(v, map, f, e, sm, g);
    else
        prior7_ref(v, map, f, e, sm, g);
}

/* The lattice's side of a step: values v, moments m1 m2 [nc][7] (nv floats), the nt threads'
 * gradients g (nv floats apart) and touched flags (ncp apart: nc rounded up to 8), the map of
 * flat points to fitted ones (npts) and each fitted point's flat index. */
typedef struct {
    float *v, *m1, *m2, *g;
    size_t nv, ncp, npts;
    int nt, simd;
    uint8_t *touched;
    const uint32_t *map;
    const uint32_t *flat; /* NULL without the prior */
    /* the density's fit (sc NULL: none): log densities th, their moments d1 d2 and densities sc
     * [nc] (a point without density: th -INFINITY, sc 0, left so), the threads' gradients gd
     * (ncp apart), the log densities' range (the codes' with one code's room below) */
    float *th, *d1, *d2, *sc, *gd;
    float th_lo, th_hi;
} fit_state;

/* Adam on fitted point e's log density (the gradient the sum of the threads', zeroed). */
static void adam_density(const fit_state *fs, size_t e, float lr, float bc1, float bc2) {
    float gg = 0;
    for (int t = 0; t < fs->nt; t++)
        gg += fs->gd[fs->ncp * (size_t)t + e], fs->gd[fs->ncp * (size_t)t + e] = 0;
    if (!(fs->sc[e] > 0)) return;
    adam(&fs->th[e], &fs->d1[e], &fs->d2[e], gg, lr, bc1, bc2);
    fs->th[e] = fs->th[e] < fs->th_lo ? fs->th_lo : fs->th[e] > fs->th_hi ? fs->th_hi : fs->th[e];
    fs->sc[e] = expf(fs->th[e]);
}

enum { PASS_PRIOR, PASS_ADAM };

/* The touched points, RUN at a time, in each thread's share of the runs: the smoothness prior
 * at weight sm into thread 0's gradients (PASS_PRIOR), or Adam at lr (PASS_ADAM, clearing the
 * flags). The points of the next run are found and what they read fetched while a run is
 * processed (cup, 45 s fits: 20 % fewer seconds per step for the two passes). */
static void fit_pass(const fit_state *fs, int pass, float sm, float lr, float bc1, float bc2) {
    const size_t ncp = fs->ncp, nv = fs->nv;
    const int nt = fs->nt;
    float *v = fs->v, *g = fs->g;
#pragma omp parallel
    {
        uint32_t ids[2][RUN];
        int cnt[2] = {0, 0}, cur = 0, nth = omp_get_num_threads(), me = omp_get_thread_num();
        size_t runs = (ncp + RUN - 1) / RUN, r0 = runs * (size_t)me / (size_t)nth,
               r1 = runs * (size_t)(me + 1) / (size_t)nth;
        for (size_t r = r0; r <= r1; r++) {
            int nx = 0;
            for (size_t e0 = r * RUN; r < r1 && e0 < (r + 1) * RUN && e0 < ncp; e0 += 8) {
                uint64_t any = touched8(fs->touched, ncp, nt, e0);
                if (!any) continue;
                if (pass == PASS_ADAM)
                    for (int t = 0; t < nt; t++) memset(fs->touched + ncp * t + e0, 0, 8);
                for (size_t e = e0; any; any >>= 8, e++) {
                    if (!(any & 0xff)) continue;
                    ids[cur ^ 1][nx++] = (uint32_t)e;
                    for (int t = 0; t < (pass == PASS_ADAM ? nt : 1); t++)
                        prefetch7(g + nv * (size_t)t + 7 * e);
                    prefetch7(v + 7 * e);
                    if (pass == PASS_ADAM) {
                        prefetch7(fs->m1 + 7 * e), prefetch7(fs->m2 + 7 * e);
                    } else { /* the rows of the neighbours' ids */
                        static const ptrdiff_t off[5] = {-P * P, -P, 0, P, P * P};
                        for (int k = 0; k < 5; k++) {
                            ptrdiff_t f = (ptrdiff_t)fs->flat[e] + off[k];
                            if (f >= 0 && f < (ptrdiff_t)fs->npts) __builtin_prefetch(fs->map + f);
                        }
                    }
                }
            }
            for (int i = 0; i < cnt[cur]; i++) {
                size_t e = ids[cur][i];
                if (pass == PASS_ADAM) {
                    nrf_bake_adam7(fs->simd, v, fs->m1, fs->m2, g, nv, nt, e, lr, bc1, bc2);
                    if (fs->sc) adam_density(fs, e, lr, bc1, bc2);
                } else
                    nrf_bake_prior7(fs->simd, v, fs->map, fs->flat[e], e, sm, g);
            }
            cur ^= 1, cnt[cur] = nx;
        }
    }
}

/* The image of concatenated pixel u: first [k] <= u < first [k + 1] (n images). */
static int find_image(const size_t *first, int n, size_t u) {
    int lo = 0, hi = n - 1;
    while (lo < hi) {
        int mid = (lo + hi + 1) / 2;
        if (first[mid] <= u)
            lo = mid;
        else
            hi = mid - 1;
    }
    return lo;
}

nrf_status nrf_bake_fit(nrf_baked *b, const nrf_bake_fit_opts *o) {
    const nrf_dataset *ds = o->ds;
    if (!ds || ds->n <= 0 || !ds->pixels || b->nb <= 0) return NRF_OK;
    NRF_TRY(nrf_baked_prepare(b));
    uint32_t *cell = NULL;
    uint8_t *need = NULL;
    NRF_TRY(nrf_baked_block_cells(b, &cell));
    nrf_status st = nrf_baked_read_points(b, cell, &need);
    if (st != NRF_OK) {
        free(cell);
        return st;
    }
    size_t npts = (size_t)b->nb * N;
    uint32_t *map = malloc(sizeof(uint32_t) * npts);
    if (!map) {
        free(cell), free(need);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu lattice points", npts);
    }
    /* the canonical copy of a point: the smallest flat index among its copies */
    int rb = b->res / BL;
#pragma omp parallel for schedule(static)
    for (int i = 0; i < b->nb; i++) {
        int bc[3] = {0, 0, 0};
        if (cell[i] != NRF_BAKED_EMPTY) nrf_baked_cell_of_block(cell, rb, i, bc);
        for (int p = 0; p < N; p++) {
            size_t f = (size_t)i * N + p, best = f;
            int l[3] = {p % P, p / P % P, p / (P * P)};
            for (int j = 1; j < 8 && cell[i] != NRF_BAKED_EMPTY; j++) {
                uint32_t ob;
                int op;
                if (!nrf_baked_other_copy(b, bc, l, j, &ob, &op)) continue;
                size_t q = (size_t)ob * N + op;
                if (q < best) best = q;
            }
            map[f] = (uint32_t)best;
        }
    }
    free(cell);
    uint32_t nc = 0;
    for (size_t f = 0; f < npts; f++) {
        if (!need[f]) {
            map[f] = NRF_BAKED_EMPTY;
            continue;
        }
        map[f] = map[f] == f ? nc++ : map[map[f]];
    }
    /* need's bytes from here on: the density code of every flat point, which the fit's march
     * reads in an eighth of the atlas's memory (cup: 11 MB against 88) */
    uint8_t *sig = need;
    for (size_t f = 0; f < npts; f++) sig[f] = b->atlas[f * NRF_BAKED_CH];
    /* the flat index of each fitted point's canonical copy (its neighbours, for the prior) */
    uint32_t *flat = o->smooth > 0 ? malloc(sizeof(uint32_t) * ((size_t)nc + 1)) : NULL;
    if (o->smooth > 0 && !flat) {
        free(map), free(need);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for %u lattice points", nc);
    }
    if (flat) {
        uint32_t k = 0;
        for (size_t f = 0; f < npts; f++)
            if (map[f] == k) flat[k++] = (uint32_t)f;
    }
    int nt = omp_get_max_threads();
    size_t nv = (size_t)nc * 7;
    float *v = nrf_alloc(sizeof(float) * nv), *m1 = nrf_alloc(sizeof(float) * nv),
          *m2 = nrf_alloc(sizeof(float) * nv), *g = nrf_alloc(sizeof(float) * nv * (size_t)nt);
    fit_sample *smp = nrf_alloc(sizeof(fit_sample) * MAX_SAMPLES * (size_t)nt);
    nrf_view_mlp *gm = calloc((size_t)nt, sizeof(nrf_view_mlp));
    /* each thread's flags of the points it touched this step, ncp apart (nc rounded up to 8:
     * the update reads them 8 at a time) */
    size_t ncp = ((size_t)nc + 7) & ~(size_t)7;
    uint8_t *touched = calloc(ncp * (size_t)nt + 8, 1);
    if (!v || !m1 || !m2 || !g || !smp || !gm || !touched) {
        nrf_free(v), nrf_free(m1), nrf_free(m2), nrf_free(g), nrf_free(smp), free(gm), free(map),
            free(need), free(touched), free(flat);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory fitting %u lattice points", nc);
    }
    memset(m1, 0, sizeof(float) * nv);
    memset(m2, 0, sizeof(float) * nv);
    memset(g, 0, sizeof(float) * nv * (size_t)nt);
    for (size_t f = 0; f < npts; f++) {
        if (map[f] == NRF_BAKED_EMPTY) continue;
        const uint8_t *e = b->atlas + f * NRF_BAKED_CH;
        float *vv = v + 7 * (size_t)map[f];
        for (int c = 0; c < 7; c++)
            vv[c] = o->init_mlp && c >= 3 ? 0.5f : (float)e[1 + c] * (1.0f / 255.0f);
    }
    nrf_view_mlp mlp = b->mlp, mm1, mm2;
    memset(&mm1, 0, sizeof mm1);
    memset(&mm2, 0, sizeof mm2);
    nrf_rng rng;
    nrf_rng_init(&rng, o->seed, 977);
    if (o->init_mlp) {
        memset(&mlp, 0, sizeof mlp);
        float s0 = sqrtf(6.0f / (IN + HB)), s1 = sqrtf(6.0f / (HB + HB));
        for (int k = 0; k < IN; k++)
            for (int j = 0; j < HB; j++) mlp.w0[k][j] = s0 * (2 * nrf_rng_f32(&rng) - 1);
        for (int k = 0; k < HB; k++)
            for (int j = 0; j < HB; j++) mlp.w1[k][j] = s1 * (2 * nrf_rng_f32(&rng) - 1);
        for (int j = 0; j < HB; j++) mlp.b0[j] = mlp.b1[j] = 0.01f;
    }
    /* pixels: image k holds [first[k], first[k + 1]) of the concatenated pixel index */
    size_t *first = malloc(sizeof(size_t) * (size_t)(ds->n + 1));
    if (!first) {
        nrf_free(v), nrf_free(m1), nrf_free(m2), nrf_free(g), nrf_free(smp), free(gm), free(map),
            free(need), free(touched), free(flat);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    }
    first[0] = 0;
    for (int k = 0; k < ds->n; k++) first[k + 1] = first[k] + (size_t)ds->cams[k].w * ds->cams[k].h;
    size_t total = first[ds->n];
    size_t *tfirst = calloc((size_t)(o->ntcams > 0 ? o->ntcams : 0) + 1, sizeof(size_t));
    if (!tfirst) {
        nrf_free(v), nrf_free(m1), nrf_free(m2), nrf_free(g), nrf_free(smp), free(gm), free(map),
            free(need), free(touched), free(first), free(flat);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    }
    for (int k = 0; k < o->ntcams; k++)
        tfirst[k + 1] = tfirst[k] + (size_t)o->tcams[k].w * o->tcams[k].h;
    size_t ttotal = o->ntcams > 0 && o->trgb ? tfirst[o->ntcams] : 0;
    uint32_t tshare = ttotal > 0 ? (uint32_t)(o->teacher_share * 4294967295.0) : 0;
    /* 8192 rays a batch by default: the fit gains with the number of its updates more than
     * with their rays (cup 26.48 / 26.80 / 26.91 / 27.00 / 27.05 dB at 64 / 32 / 16 / 8 / 4
     * thousand in the same 180 s, fox 29.65 -> 29.68 and lego 32.64 -> 32.93 from 32 to 8
     * thousand; BENCHMARKS.md) */
    int B = o->rays > 0 ? o->rays : 1 << 13, chunks = (B + CHUNK - 1) / CHUNK;
    double t0 = nrf_now(), err0 = -1, err_last = 0;
    int step = 0;
    long samples = 0, rays_done = 0;
    float *gm_f = (float *)gm;
    double t_grad = 0, t_adam = 0;
    const int simd = nrf_cpu_simd() >= NRF_SIMD_AVX512; /* the update's path */
    /* the density's fit: each fitted point's log density from its code (the canonical copy's) */
    float *th = NULL, *d1 = NULL, *d2 = NULL, *sc = NULL, *gd = NULL;
    if (o->density) {
        th = nrf_alloc(sizeof(float) * ncp), d1 = nrf_alloc(sizeof(float) * ncp);
        d2 = nrf_alloc(sizeof(float) * ncp), sc = nrf_alloc(sizeof(float) * ncp);
        gd = nrf_alloc(sizeof(float) * ncp * (size_t)nt);
        if (!th || !d1 || !d2 || !sc || !gd) {
            nrf_free(th), nrf_free(d1), nrf_free(d2), nrf_free(sc), nrf_free(gd);
            nrf_free(v), nrf_free(m1), nrf_free(m2), nrf_free(g), nrf_free(smp), free(gm),
                free(map), free(need), free(touched), free(first), free(tfirst), free(flat);
            return nrf_fail(NRF_ERR_NOMEM, "out of memory fitting %u lattice points' density", nc);
        }
        memset(d1, 0, sizeof(float) * ncp), memset(d2, 0, sizeof(float) * ncp);
        memset(gd, 0, sizeof(float) * ncp * (size_t)nt);
        for (size_t e = 0; e < ncp; e++) th[e] = -INFINITY, sc[e] = 0;
        for (size_t f = 0; f < npts; f++) {
            uint32_t e = map[f];
            if (e == NRF_BAKED_EMPTY || sc[e] > 0) continue;
            float sg = b->lut[sig[f]];
            if (sg > 0) sc[e] = sg, th[e] = logf(sg);
        }
    }
    const float code_log = (b->log_hi - b->log_lo) / 254.0f;
    const fit_state fs = {v,        m1,  m2,   g,  nv, ncp, npts, nt, simd,
                          touched,  map, flat, th, d1, d2,  sc,   gd, b->log_lo - code_log,
                          b->log_hi};
    while (nrf_now() - t0 < o->seconds && (o->steps <= 0 || step < o->steps)) {
        double err = 0, t_step = nrf_now();
        long ns = 0, nr = 0;
#pragma omp parallel for schedule(static) reduction(+ : err, ns, nr)
        for (int ch = 0; ch < chunks; ch++) {
            /* random training pixels (tiles of neighbouring pixels run faster, for the cache,
             * but fit worse in the same time: 27.78 dB on the fox with 4 x 4 tiles against
             * 28.33 with single pixels, 60 s) */
            int tid = omp_get_thread_num();
            nrf_rng r;
            nrf_rng_init(&r, o->seed + (uint64_t)step * 1000003u, (uint64_t)ch);
            float *gt_ = g + nv * (size_t)tid;
            for (int i = 0; i < CHUNK && ch * CHUNK + i < B; i++) {
                float gtc[3], oo[3], dd[3];
                if (tshare && nrf_rng_u32(&r) < tshare) { /* a teacher pixel */
                    size_t u =
                        (size_t)(((uint64_t)nrf_rng_u32(&r) << 32 | nrf_rng_u32(&r)) % ttotal);
                    int k = find_image(tfirst, o->ntcams, u), w = o->tcams[k].w;
                    size_t q = u - tfirst[k];
                    memcpy(gtc, o->trgb + 3 * u, sizeof gtc);
                    nrf_camera_ray(&o->tcams[k], (float)(q % (size_t)w) + 0.5f,
                                   (float)(q / (size_t)w) + 0.5f, oo, dd);
                } else {
                    size_t u =
                        (size_t)(((uint64_t)nrf_rng_u32(&r) << 32 | nrf_rng_u32(&r)) % total);
                    int k = find_image(first, ds->n, u), w = ds->cams[k].w;
                    size_t q = u - first[k];
                    int x = (int)(q % (size_t)w), y = (int)(q / (size_t)w);
                    if (ds->mask && !ds->mask[ds->offset[k] / 4 + q]) continue;
                    nrf_dataset_pixel(ds, k, x, y, o->bg, gtc);
                    nrf_camera_ray(&ds->cams[k], (float)x + 0.5f, (float)y + 0.5f, oo, dd);
                }
                nrf_baked_ray_in(b, oo, dd);
                err +=
                    ray_grad(b, sig, v, map, sc, &mlp, oo, dd, gtc, o->bg, smp + MAX_SAMPLES * tid,
                             gt_, gd ? gd + ncp * tid : NULL, touched + ncp * tid, &gm[tid], &ns);
                nr++;
            }
        }
        err /= 3.0 * (double)(nr > 0 ? nr : 1);
        samples += ns, rays_done += nr;
        double tg = nrf_now();
        t_grad += tg - t_step;
        if (err0 < 0) err0 = err;
        err_last = err;
        step++;
        double frac = o->steps > 0 ? (double)step / o->steps : (nrf_now() - t0) / o->seconds;
        float decay = (float)pow(0.1, frac > 1 ? 1 : frac);
        float lr = (o->lr > 0 ? o->lr : 1e-2f) * decay,
              lrm = (o->lr_mlp > 0 ? o->lr_mlp : 2e-3f) * decay;
        float bc1 = 1.0f - powf(0.9f, (float)step), bc2 = 1.0f - powf(0.99f, (float)step);
        if (flat && step % 2 == 0) {
            /* the prior's pull of each touched point, into thread 0's gradients: on every
             * second batch at twice the weight, the same pull for half the passes (cup 26.80
             * dB against 26.73 on every batch, fox 29.62 against 29.60) */
            fit_pass(&fs, PASS_PRIOR, 2.0f * o->smooth, 0, 0, 0);
        }
        /* lazily: only the points this step touched */
        fit_pass(&fs, PASS_ADAM, 0, lr, bc1, bc2);
        float *mp = (float *)&mlp, *a1 = (float *)&mm1, *a2 = (float *)&mm2;
        for (int e = 0; e < NMLP; e++) {
            float gg = 0;
            for (int t = 0; t < nt; t++)
                gg += gm_f[(size_t)t * NMLP + e], gm_f[(size_t)t * NMLP + e] = 0;
            adam(&mp[e], &a1[e], &a2[e], gg, lrm, bc1, bc2);
        }
        t_adam += nrf_now() - tg;
    }
    for (size_t f = 0; f < npts; f++) {
        if (map[f] == NRF_BAKED_EMPTY) continue;
        uint8_t *e = b->atlas + f * NRF_BAKED_CH;
        const float *vv = v + 7 * (size_t)map[f];
        for (int c = 0; c < 7; c++) e[1 + c] = (uint8_t)(vv[c] * 255.0f + 0.5f);
        if (sc && sc[map[f]] > 0) e[0] = nrf_baked_code(b, sc[map[f]]);
    }
    const int fitted_density = sc != NULL;
    nrf_free(th), nrf_free(d1), nrf_free(d2), nrf_free(sc), nrf_free(gd);
    b->mlp = mlp;
    nrf_log("bake: fitted the colours%s of %u lattice points and the view MLP to the training "
            "views in %d steps of %d rays (%.1fs: %.1fs rays, %.1fs updates; %.1f samples per "
            "ray): training PSNR %.2f -> %.2f dB",
            fitted_density ? " and density" : "", nc, step, B, nrf_now() - t0, t_grad, t_adam,
            rays_done ? (double)samples / (double)rays_done : 0.0,
            err0 > 0 ? -10 * log10(err0) : 0.0, err_last > 0 ? -10 * log10(err_last) : 0.0);
    nrf_free(v), nrf_free(m1), nrf_free(m2), nrf_free(g), nrf_free(smp), free(gm), free(map),
        free(need), free(first), free(tfirst), free(touched), free(flat);
    return NRF_OK;
}
