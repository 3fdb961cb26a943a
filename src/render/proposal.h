/* Proposal sampling (mip-NeRF 360, nerfacto): each ray is cut into ns[0] intervals spread
 * evenly in a normalised distance s in [0, 1]; a small density field (a proposal network) is
 * evaluated at their midpoints and its weights resampled (inverse CDF, with padding) into
 * ns[1] intervals for the next proposal network, and so on, until the ns[levels] intervals at
 * which the radiance field itself is evaluated and composited. Every ray costs the same: the
 * field sees exactly ns[levels] samples (nerfacto: 256 -> 96 -> 48).
 *
 * s is the ray distance t mapped by g(t) = t (bounded scenes) or g(t) = t/2 for t < 1 and
 * 1 - 1/(2t) beyond (unbounded: even in distance up to 1, in disparity past it), normalised
 * so that near -> 0 and far -> 1. The proposal networks learn from the interlevel loss (their
 * weights must bound the field's), the field from the colour loss and the distortion loss;
 * sample positions carry no gradient. */
#ifndef NRF_RENDER_PROPOSAL_H
#define NRF_RENDER_PROPOSAL_H

#include "core/status.h"
#include "field/field.h"

#include <stdint.h>

#define NRF_PROP_MAX_LEVELS 2
#define NRF_PROP_STAGES 7
extern const char *const nrf_proposal_stage_names[NRF_PROP_STAGES];

typedef struct {
    int levels;                           /* proposal networks, 1 or 2 */
    int ns[NRF_PROP_MAX_LEVELS + 1];      /* intervals per ray at each level (last: the field) */
    nrf_field *prop[NRF_PROP_MAX_LEVELS]; /* density fields */
    nrf_field *field;                     /* the radiance field */
    float near, far, g0, g1;
    int contract;
    int max_rays;
    float anneal; /* exponent on proposal weights before resampling (0: uniform, 1: as is) */
    float pad;    /* histogram padding added to the weights (0.01) */
    /* per level l: edges s [R][ns+1], midpoints t [R][ns], lengths delta, sigma, weights w,
     * and dL/dsigma */
    float *s[NRF_PROP_MAX_LEVELS + 1], *t[NRF_PROP_MAX_LEVELS + 1];
    float *delta[NRF_PROP_MAX_LEVELS + 1], *sigma[NRF_PROP_MAX_LEVELS + 1];
    float *w[NRF_PROP_MAX_LEVELS + 1], *d_sig[NRF_PROP_MAX_LEVELS + 1];
    float *xyz, *dir;                  /* sample positions of the level being evaluated */
    float *xyz_c, *sig_c;              /* inference: the samples kept, gathered */
    float *col, *d_col;                /* the field's colours [R ns_f][3] and their gradient */
    float *rgb, *depth, *opacity, *bg; /* per ray */
    float *scratch;                    /* [threads][stride] */
    int threads, stride;
    int n_rays;
    /* last training batch: mean losses */
    double loss_dist, loss_inter;
    /* rendering: an occupancy bitfield of the first proposal network over the unit cube of the
     * field's coordinates (occ_res^3 cells; NULL until built), and the sample indices kept */
    uint8_t *occ;
    int occ_res;
    float aabb[6];
    int *keep;
    /* seconds per stage, accumulated over training batches (see nrf_proposal_stage_names) */
    double stage_s[NRF_PROP_STAGES];
} nrf_proposal;

/* prop[levels] density fields and the radiance field; ns[levels + 1] intervals per ray. */
nrf_status nrf_proposal_init(nrf_proposal *p, nrf_field *field, nrf_field *const *prop, int levels,
                             const int *ns, float near, float far, int contract,
                             const float aabb[6], int max_rays);

void nrf_proposal_free(nrf_proposal *p);

/* Samples and evaluates n <= max_rays rays (o, d unit [n][3], bg [n][3]): colours in p->rgb
 * (depth, opacity too). P: the field's parameters, PP[l] each proposal network's. train: keeps
 * what backward needs and jitters with seed (stratified); otherwise midpoints, no jitter. */
void nrf_proposal_forward(nrf_proposal *p, const float *P, const float *const *PP, int n,
                          const float *o, const float *d, const float *bg, int train,
                          uint64_t seed);

/* Backward of the last training forward: d_rgb [n][3] (dL/dcolour), the distortion loss with
 * weight w_dist (mean over rays) and the interlevel loss with weight w_inter (mean over rays
 * and field intervals) -> gradients added to dP (field) and dPP[l]; sets loss_dist and
 * loss_inter (unweighted means). */
void nrf_proposal_backward(nrf_proposal *p, const float *P, const float *const *PP, float *dP,
                           float *const *dPP, const float *d_rgb, float w_dist, float w_inter);

/* Inference with the same samples as nrf_proposal_forward(train = 0), evaluating only what can
 * matter: a first-level sample only in a cell the occupancy bitfield marks (built with
 * nrf_proposal_build_occupancy), a later-level sample only where the previous level's weights
 * over its interval reach 1e-4 (the interlevel loss trains them to bound the next level's;
 * past a surface they vanish). The others count as empty. Colours in p->rgb. */
void nrf_proposal_render(nrf_proposal *p, const float *P, const float *const *PP, int n,
                         const float *o, const float *d, const float bg[3]);

/* Marks the cells (res^3 over the field's unit cube, res a multiple of 8) where the first
 * proposal network's density at one of 8 points of the cell (at 1/4 and 3/4 of each side), or
 * of a neighbouring cell, exceeds threshold. */
nrf_status nrf_proposal_build_occupancy(nrf_proposal *p, const float *P0, int res, float threshold);

/* The normalised distance s of ray distance t, and back. */
float nrf_proposal_s_of_t(const nrf_proposal *p, float t);
float nrf_proposal_t_of_s(const nrf_proposal *p, float s);

#endif
