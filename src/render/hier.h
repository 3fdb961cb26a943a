/* The NeRF paper's two-pass renderer: stratified samples through a coarse field, then samples
 * drawn from the coarse weights and evaluated (with the coarse ones) by a fine field. */
#ifndef NRF_RENDER_HIER_H
#define NRF_RENDER_HIER_H

#include "core/rng.h"
#include "field/field.h"

typedef struct {
    nrf_field *coarse, *fine; /* fine may be NULL (coarse only) */
    int n_coarse, n_fine, max_rays;
    float near, far;
    int ndc; /* 1: the rays are NDC rays starting on the near plane (scene/space.h); each ray is
                sampled over its whole NDC depth, from z = -1 to z = +1 (LLFF's t in [0, 1] of
                the unnormalised NDC direction), and near/far are not used */
    /* per-ray outputs of the last forward */
    float *rgb_c, *rgb_f, *depth, *opacity; /* [max_rays][3], [3], [1], [1] */
    /* per-sample scratch */
    float *t_c, *delta_c, *xyz_c, *dir_c, *sig_c, *col_c, *w_c;
    float *t_f, *delta_f, *xyz_f, *dir_f, *sig_f, *col_f;
    float *bg; /* [max_rays][3] of the last forward */
    float *d_sig, *d_col;
    int last_n;
} nrf_hier;

nrf_status nrf_hier_init(nrf_hier *h, nrf_field *coarse, nrf_field *fine, int n_coarse, int n_fine,
                         int max_rays, float near, float far);
void nrf_hier_free(nrf_hier *h);

/* Renders n rays (o, d [n][3] unit, bg [n][3]); jitter: stratified random samples seeded per ray
 * from (seed, ray_ids[i]) — otherwise deterministic bin centres. Results in h->rgb_c/rgb_f/... */
void nrf_hier_forward(nrf_hier *h, const float *p_coarse, const float *p_fine, int n,
                      const float *o, const float *d, const float *bg, int jitter, uint64_t seed,
                      const uint64_t *ray_ids);

/* Adds parameter gradients for the last forward given dL/d(colour) per ray for the coarse and
 * fine outputs ([n][3] each; d_fine ignored without a fine field). */
void nrf_hier_backward(nrf_hier *h, const float *p_coarse, const float *p_fine, float *dp_coarse,
                       float *dp_fine, const float *d_coarse, const float *d_fine);

#endif
