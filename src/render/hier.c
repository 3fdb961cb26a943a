#include "render/hier.h"

#include "core/mem.h"
#include "render/sampler.h"
#include "render/volume.h"

#include <math.h>
#include <string.h>

void nrf_hier_free(nrf_hier *h) {
    float **bufs[] = {&h->rgb_c,   &h->rgb_f, &h->depth,   &h->opacity, &h->t_c,
                      &h->delta_c, &h->xyz_c, &h->dir_c,   &h->sig_c,   &h->col_c,
                      &h->w_c,     &h->t_f,   &h->delta_f, &h->xyz_f,   &h->dir_f,
                      &h->sig_f,   &h->col_f, &h->bg,      &h->d_sig,   &h->d_col};
    for (size_t i = 0; i < sizeof bufs / sizeof *bufs; i++) {
        nrf_free(*bufs[i]);
        *bufs[i] = NULL;
    }
}

nrf_status nrf_hier_init(nrf_hier *h, nrf_field *coarse, nrf_field *fine, int n_coarse, int n_fine,
                         int max_rays, float near, float far) {
    memset(h, 0, sizeof *h);
    if (n_coarse < 2 || n_coarse > 4096 || n_fine < 0 || n_fine > 4096 || max_rays < 1)
        return nrf_fail(NRF_ERR_ARG, "renderer: bad sample counts (%d coarse, %d fine)", n_coarse,
                        n_fine);
    h->coarse = coarse;
    h->fine = n_fine > 0 ? fine : NULL;
    h->n_coarse = n_coarse;
    h->n_fine = h->fine ? n_fine : 0;
    h->max_rays = max_rays;
    h->near = near;
    h->far = far;
    size_t R = (size_t)max_rays, Sc = R * n_coarse, Sf = R * (n_coarse + h->n_fine);
    size_t Smax = Sf > Sc ? Sf : Sc;
    int ok = 1;
#define H_ALLOC(p, count) ok &= ((p) = nrf_alloc(sizeof(float) * (count))) != NULL
    H_ALLOC(h->rgb_c, R * 3);
    H_ALLOC(h->rgb_f, R * 3);
    H_ALLOC(h->depth, R);
    H_ALLOC(h->opacity, R);
    H_ALLOC(h->bg, R * 3);
    H_ALLOC(h->t_c, Sc);
    H_ALLOC(h->delta_c, Sc);
    H_ALLOC(h->xyz_c, Sc * 3);
    H_ALLOC(h->dir_c, Sc * 3);
    H_ALLOC(h->sig_c, Sc);
    H_ALLOC(h->col_c, Sc * 3);
    H_ALLOC(h->w_c, Sc);
    if (h->fine) {
        H_ALLOC(h->t_f, Sf);
        H_ALLOC(h->delta_f, Sf);
        H_ALLOC(h->xyz_f, Sf * 3);
        H_ALLOC(h->dir_f, Sf * 3);
        H_ALLOC(h->sig_f, Sf);
        H_ALLOC(h->col_f, Sf * 3);
    }
    H_ALLOC(h->d_sig, Smax);
    H_ALLOC(h->d_col, Smax * 3);
#undef H_ALLOC
    if (!ok) {
        nrf_hier_free(h);
        return nrf_fail(NRF_ERR_NOMEM, "renderer: out of memory for %d rays", max_rays);
    }
    nrf_status s = coarse->ops->reserve(coarse, (int)Sc);
    if (s == NRF_OK && h->fine) s = h->fine->ops->reserve(h->fine, (int)Sf);
    if (s != NRF_OK) nrf_hier_free(h);
    return s;
}

/* The ray's sample range: [near, far], or for NDC rays (unit d, origin o on the near plane) the
 * segment up to z = +1 (infinity), t in [0, (1 - o_z) / d_z]. */
static void ray_range(const nrf_hier *h, const float *o, const float *d, float *t0, float *t1) {
    *t0 = h->near, *t1 = h->far;
    if (!h->ndc) return;
    float dz = d[2] > 1e-6f ? d[2] : 1e-6f, tf = (1.0f - o[2]) / dz;
    *t0 = 0.0f;
    *t1 = tf > 1e-6f && isfinite(tf) ? tf : 1e-6f;
}

static void place_samples(float *xyz, float *dir, const float *t, int ns, const float *o,
                          const float *d) {
    for (int j = 0; j < ns; j++) {
        for (int c = 0; c < 3; c++) {
            xyz[3 * j + c] = o[c] + t[j] * d[c];
            dir[3 * j + c] = d[c];
        }
    }
}

void nrf_hier_forward(nrf_hier *h, const float *p_coarse, const float *p_fine, int n,
                      const float *o, const float *d, const float *bg, int jitter, uint64_t seed,
                      const uint64_t *ray_ids) {
    /* n rays -> rgb_c, rgb_f, depth, opacity [n] */
    NRF_ASSERT(n <= h->max_rays);
    int Nc = h->n_coarse, Nf = h->n_fine, Nt = Nc + Nf;
    h->last_n = n;
    memcpy(h->bg, bg, sizeof(float) * 3 * (size_t)n);
#pragma omp parallel for schedule(static)
    for (int r = 0; r < n; r++) {
        nrf_rng rng;
        nrf_rng_init(&rng, seed, ray_ids ? ray_ids[r] : (uint64_t)r);
        float *t = h->t_c + (size_t)r * Nc, t0, t1;
        ray_range(h, o + 3 * r, d + 3 * r, &t0, &t1);
        nrf_sample_stratified(t, Nc, t0, t1, jitter ? &rng : NULL);
        nrf_deltas(h->delta_c + (size_t)r * Nc, t, Nc, t1);
        place_samples(h->xyz_c + (size_t)r * Nc * 3, h->dir_c + (size_t)r * Nc * 3, t, Nc,
                      o + 3 * r, d + 3 * r);
    }
    h->coarse->ops->forward(h->coarse, p_coarse, n * Nc, h->xyz_c, h->dir_c, h->sig_c, h->col_c);
#pragma omp parallel for schedule(static)
    for (int r = 0; r < n; r++) {
        size_t off = (size_t)r * Nc;
        nrf_composite_forward(Nc, h->sig_c + off, h->col_c + off * 3, h->t_c + off,
                              h->delta_c + off, bg + 3 * r, h->rgb_c + 3 * r, h->depth + r,
                              h->opacity + r, h->w_c + off);
    }
    if (!h->fine) {
        memcpy(h->rgb_f, h->rgb_c, sizeof(float) * 3 * (size_t)n);
        return;
    }
#pragma omp parallel for schedule(static)
    for (int r = 0; r < n; r++) {
        nrf_rng rng;
        nrf_rng_init(&rng, seed ^ 0x9E3779B97F4A7C15ull, ray_ids ? ray_ids[r] : (uint64_t)r);
        float edges[4097], tnew[4096], t0, t1;
        ray_range(h, o + 3 * r, d + 3 * r, &t0, &t1);
        float step = (t1 - t0) / (float)Nc;
        for (int j = 0; j <= Nc; j++) edges[j] = t0 + step * (float)j;
        nrf_sample_pdf(tnew, Nf, edges, h->w_c + (size_t)r * Nc, Nc, jitter ? &rng : NULL);
        float *t = h->t_f + (size_t)r * Nt;
        nrf_merge_sorted(t, h->t_c + (size_t)r * Nc, Nc, tnew, Nf);
        nrf_deltas(h->delta_f + (size_t)r * Nt, t, Nt, t1);
        place_samples(h->xyz_f + (size_t)r * Nt * 3, h->dir_f + (size_t)r * Nt * 3, t, Nt,
                      o + 3 * r, d + 3 * r);
    }
    h->fine->ops->forward(h->fine, p_fine, n * Nt, h->xyz_f, h->dir_f, h->sig_f, h->col_f);
#pragma omp parallel for schedule(static)
    for (int r = 0; r < n; r++) {
        size_t off = (size_t)r * Nt;
        nrf_composite_forward(Nt, h->sig_f + off, h->col_f + off * 3, h->t_f + off,
                              h->delta_f + off, bg + 3 * r, h->rgb_f + 3 * r, h->depth + r,
                              h->opacity + r, NULL);
    }
}

void nrf_hier_backward(nrf_hier *h, const float *p_coarse, const float *p_fine, float *dp_coarse,
                       float *dp_fine, const float *d_coarse, const float *d_fine) {
    /* d_coarse, d_fine [n][3] -> parameter gradients (added) */
    int n = h->last_n, Nc = h->n_coarse, Nt = Nc + h->n_fine;
    if (h->fine) {
#pragma omp parallel for schedule(static)
        for (int r = 0; r < n; r++) {
            size_t off = (size_t)r * Nt;
            nrf_composite_backward(Nt, h->sig_f + off, h->col_f + off * 3, h->delta_f + off,
                                   h->bg + 3 * r, d_fine + 3 * r, h->d_sig + off,
                                   h->d_col + off * 3);
        }
        h->fine->ops->backward(h->fine, p_fine, dp_fine, n * Nt, h->d_sig, h->d_col);
    }
#pragma omp parallel for schedule(static)
    for (int r = 0; r < n; r++) {
        size_t off = (size_t)r * Nc;
        nrf_composite_backward(Nc, h->sig_c + off, h->col_c + off * 3, h->delta_c + off,
                               h->bg + 3 * r, d_coarse + 3 * r, h->d_sig + off, h->d_col + off * 3);
    }
    h->coarse->ops->backward(h->coarse, p_coarse, dp_coarse, n * Nc, h->d_sig, h->d_col);
}
