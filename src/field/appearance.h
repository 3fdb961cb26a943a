/* Per-image appearance codes (NeRF-W, nerfacto): a learned code of `dim` floats per training
 * image conditions the colour head of a field with cond_dim = dim (nrf_field_aux.cond), so
 * exposure and white balance that change from photo to photo go into the codes instead of the
 * scene. The table [n_images][dim] is a range of the model's parameters, [offset, offset +
 * n_images * dim), in a param group of its own: Adam, checkpoints, rollback and the model file
 * cover it with the rest.
 *
 * An architecture on such a field (the ngp one, a proposal-sampled one) uses it the same way:
 *   create:     nrf_appearance_init(&a, dim, n_images, offset_after_the_fields, max_rays);
 *               n_params += nrf_appearance_params(&a); a param group {a.offset, params(&a)}
 *   init:       nrf_appearance_init_params(&a, params, rng)
 *   forward:    nrf_appearance_fill(&a, params, cam, n_rays, ray_off, ray_cnt, cond), then the
 *               field's forward with f->aux->cond = cond
 *   backward:   the field's backward with f->aux->d_cond = d_cond, then
 *               nrf_appearance_scatter(&a, d_params, cam, n_rays, ray_off, ray_cnt, d_cond)
 * where ray r owns the samples [ray_off[r], ray_off[r] + ray_cnt[r]) of cond and d_cond.
 *
 * A ray of image cam[r] in [0, n_images) takes that image's code; cam == NULL (rendering) or
 * an index outside the table takes the render code: the mean of the table, or the code given
 * to nrf_appearance_set_code (a code fitted to a held-out image). The gradient of the render
 * code goes to a->d_code (the fit of eval --appearance-fit), not to the table. */
#ifndef NRF_FIELD_APPEARANCE_H
#define NRF_FIELD_APPEARANCE_H

#include "core/rng.h"
#include "core/status.h"

#include <stddef.h>

#define NRF_APPEARANCE_MAX_DIM 64
/* Standard deviation of the initial codes (small: the mean code starts among the codes). */
#define NRF_APPEARANCE_INIT_STD 0.01f

typedef struct {
    int dim;       /* floats per code (0: no codes; every call is then a no-op) */
    int n_images;  /* codes in the table */
    size_t offset; /* the table's first value in the model's parameters */
    int has_code;  /* 1: `code` is the render code (nrf_appearance_set_code); 0: the mean */
    float code[NRF_APPEARANCE_MAX_DIM];
    float d_code[NRF_APPEARANCE_MAX_DIM]; /* dL/d(render code), added to by scatter */
    float *ray_sum;                       /* [ray_cap][dim] scratch of scatter */
    int ray_cap;
} nrf_appearance;

/* A table of n_images codes of dim floats at params + offset, for batches of up to max_rays
 * rays. dim in [1, NRF_APPEARANCE_MAX_DIM], n_images >= 1. */
nrf_status nrf_appearance_init(nrf_appearance *a, int dim, int n_images, size_t offset,
                               int max_rays);
void nrf_appearance_free(nrf_appearance *a);
/* Parameters of the table: n_images * dim (0 for a zeroed struct). */
size_t nrf_appearance_params(const nrf_appearance *a);
/* Codes ~ N(0, NRF_APPEARANCE_INIT_STD^2). */
void nrf_appearance_init_params(const nrf_appearance *a, float *params, nrf_rng *rng);
/* The mean of the table's codes, in a fixed order -> code [dim]. */
void nrf_appearance_mean(const nrf_appearance *a, const float *params, float *code);
/* The code rays without an image take -> code [dim]. */
void nrf_appearance_render_code(const nrf_appearance *a, const float *params, float *code);
/* code [dim] becomes the render code; NULL: back to the mean of the table. */
void nrf_appearance_set_code(nrf_appearance *a, const float *code);
/* cond [samples][dim]: every sample of ray r gets the code of image cam[r] (see above). */
void nrf_appearance_fill(const nrf_appearance *a, const float *params, const int *cam, int n_rays,
                         const int *ray_off, const int *ray_cnt, float *cond);
/* d_cond [samples][dim] -> the gradients of the codes: summed per ray (samples in order), then
 * added per image in ray order, so the result does not depend on the thread count. Rays of an
 * image add to d_params + offset (skipped when d_params is NULL), the others to a->d_code. */
void nrf_appearance_scatter(nrf_appearance *a, float *d_params, const int *cam, int n_rays,
                            const int *ray_off, const int *ray_cnt, const float *d_cond);

#endif
