/* The instant-ngp renderer: rays march with a fixed step through the occupied cells of an
 * occupancy grid; only those samples reach the field (compacted, ray by ray). Both training
 * and inference march in rounds and stop a ray once its transmittance falls below a floor;
 * training finds those samples from the density alone, then evaluates them in full for the
 * backward pass. */
#ifndef NRF_RENDER_MARCH_H
#define NRF_RENDER_MARCH_H

#include "field/appearance.h"
#include "field/field.h"
#include "render/occgrid.h"

typedef struct {
    nrf_field *field;
    nrf_occgrid grid;
    float near, far, dt, t_floor;
    float cone, dt_max; /* cone > 0: steps grow as clamp(t * cone, dt, dt_max) */
    int max_per_ray, max_rays, max_samples;
    /* per ray (last training forward) */
    int *ray_off, *ray_cnt, *ray_live;
    int compact;   /* training: only the samples before the transmittance floor (found from
                    * the density in rounds) are evaluated in full; 0: every sample is */
    int n_marched; /* field samples of the last training forward: the density rounds' */
    int n_dropped; /* rays of the last training forward left without samples (capacity) */
    /* a rank's share of a training batch split over a job: the index of its first ray (the
     * jitter streams) and the whole batch's rays (the capacity rule; 0: all rays are here) */
    uint64_t ray0;
    int n_all, *cnt_all; /* cnt_all [max_rays]: the whole batch's sample counts */
    int strict; /* 1: a training forward that would drop rays evaluates nothing, returns -1 */
    int n_live; /* of those, samples before their ray's transmittance floor */
    float *rgb, *depth, *opacity, *bg, *d_ray;
    /* per sample */
    float *t, *xyz, *dir, *sigma, *col, *delta, *d_sig, *d_col;
    int n_rays, n_samples;
    /* inference state */
    float *s_t, *s_T;
    int *alive;
    float *scratch; /* [threads][max_per_ray] for the counting pass */
    int scratch_threads;
    int inf_cap;
    /* distortion loss (mip-NeRF 360) on the weights of the training rays, with this weight
     * (0: off), in the normalised distance s of render/proposal.h; its last mean value */
    float w_dist;
    double loss_dist;
    /* occlusion regulariser (FreeNeRF): the rendering weight of training samples nearer than
     * occ_range to their ray's origin (the camera), times w_occ (0: off); its last mean value */
    float w_occ, occ_range;
    double loss_occ;
    /* dL/d(expected ray distance) [n_rays] of the last training forward, added by the backward
     * (a depth loss); NULL: none */
    const float *d_depth;
    /* the view-independent colour of a field that has one (diffuse_feat > 0): with diffuse_on,
     * the training forward also composites it per ray into rgb_dif [n][3] (same background),
     * and the backward adds the gradient d_ray_dif [n][3] (dL/d composited diffuse; NULL: none) */
    int diffuse_on;
    float *rgb_dif, *dif, *d_dif; /* [max_rays][3], [max_samples][3] x 2 (allocated on first use) */
    const float *d_ray_dif;
    float *dscratch; /* [threads][4 max_per_ray] */
    /* input gradients (camera refinement; see nrf_march_input_grads) */
    int input_grads;
    float *d_xyz, *d_dir; /* [max_samples][3] */
    nrf_field_aux aux;
    /* per-image appearance (a field with cond_dim > 0, field/appearance.h): the code table
     * (NULL: the field's zero code), the images of the training rays (set before each training
     * forward; NULL: the render code) and the per-sample codes and their gradients */
    nrf_appearance *app;
    const int *cam;
    float *cond, *d_cond; /* [max_samples][cond_dim] */
} nrf_march;

/* contract: the grid covers all of space in contracted coordinates around the inner box aabb
 * (scene/space.h); rays then run from near to far. */
nrf_status nrf_march_init(nrf_march *m, nrf_field *f, const float aabb[6], int grid_res,
                          int contract, float near, float far, float dt, float cone, int max_rays,
                          int max_samples);
void nrf_march_free(nrf_march *m);

/* Marches n rays (o, d unit, bg [n][3]) with per-ray jitter from seed, evaluates the field and
 * composites; per-ray colours in m->rgb. Rays beyond the sample capacity get no samples. With
 * m->compact, the march stops each ray at its transmittance floor (rounds of density-only
 * samples) and only the samples before it (m->n_samples) are evaluated for the backward pass.
 * Returns the number of field samples (the density rounds' with m->compact). */
int nrf_march_forward_train(nrf_march *m, const float *P, int n, const float *o, const float *d,
                            const float *bg, uint64_t seed);
/* Adds parameter gradients given dL/d(colour) [n][3] for the last training forward (and the
 * codes' gradients, with m->app). dP NULL (only with m->app): the field frozen, only the render
 * code's gradient (m->app->d_code) is added to. */
void nrf_march_backward(nrf_march *m, const float *P, float *dP, const float *d_rgb);

/* Allocates the diffuse buffers on first use and sets diffuse_on (0 where the field has no
 * view-independent colour). */
nrf_status nrf_march_diffuse(nrf_march *m, int on);

/* on = 1: the training forward and backward that follow keep what the field needs for input
 * gradients, and nrf_march_backward_rays can write dL/d(ray origin, direction); allocates its
 * per-sample buffers on first use. on = 0 (the default): the plain path. */
nrf_status nrf_march_input_grads(nrf_march *m, int on);
/* nrf_march_backward, plus (with input gradients on) dL/do and dL/dd [n_rays][3] of every ray
 * (either may be NULL; rays with no samples get 0): the field's dL/dxyz and dL/ddir of the
 * samples xyz = o + t d, dir = d, summed along the ray with t held constant. */
void nrf_march_backward_rays(nrf_march *m, const float *P, float *dP, const float *d_rgb,
                             float *d_o, float *d_d);
/* The sums of nrf_march_backward_rays, for any sampler: ray r owns the samples
 * [off[r], off[r] + cnt[r]) at distances t; d_o[r] = sum_s d_xyz[s] and
 * d_d[r] = sum_s (t_s d_xyz[s] + d_dir[s]) (d_xyz or d_dir NULL: taken as 0; outputs NULL:
 * skipped). Samples in order: deterministic. */
void nrf_rays_input_grads(int n, const int *off, const int *cnt, const float *t, const float *d_xyz,
                          const float *d_dir, float *d_o, float *d_d);

/* Inference: n rays on a constant background -> rgb [n][3], depth [n], opacity [n]. */
nrf_status nrf_march_render(nrf_march *m, const float *P, int n, const float *o, const float *d,
                            const float bg[3], float *rgb, float *depth, float *opacity);

#endif
