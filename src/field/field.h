/* The field interface: F(x, d) -> (sigma, rgb) for a batch of samples.
 * A field owns its scratch (sized by reserve) and keeps what backward needs from the last
 * forward. Parameters live outside, in the model's single allocation, so the optimiser is one
 * loop and a second backend can implement the same table. */
#ifndef NRF_FIELD_FIELD_H
#define NRF_FIELD_FIELD_H

#include "core/rng.h"
#include "core/status.h"

#include <stddef.h>

typedef struct nrf_field nrf_field;

/* Optional inputs and input gradients of a field call, for fields that have them (cond_dim > 0:
 * per-image appearance; input_grads: camera refinement). The caller points f->aux at one for
 * the forward and the backward that follows it and back to NULL afterwards; NULL means no
 * conditioning (the field's zero code) and no input gradients. */
typedef struct {
    const float *cond;    /* forward: [n][cond_dim] per-sample conditioning, or NULL */
    float *d_cond;        /* backward: dL/dcond [n][cond_dim] is written, or NULL */
    float *d_xyz, *d_dir; /* backward: dL/dxyz, dL/ddir [n][3] are written, or NULL */
    /* fields with a view-independent colour (nrf_field.diffuse_feat > 0, the bake-friendly
     * head): forward writes diffuse [n][3] in [0,1] and feat [n][diffuse_feat] in [0,1] where
     * non-NULL; backward adds d_diffuse [n][3] (dL/ddiffuse, or NULL) to the parameters'
     * gradient on top of the colour's */
    float *diffuse, *feat;
    const float *d_diffuse;
} nrf_field_aux;

typedef struct {
    const char *name;
    void (*destroy)(nrf_field *f);
    /* Prepares scratch for batches of up to n samples (allocates once; no-op if large enough). */
    nrf_status (*reserve)(nrf_field *f, int n);
    void (*init_params)(nrf_field *f, float *params, nrf_rng *rng);
    /* xyz [n][3], dir [n][3] (unit) -> sigma [n] (>= 0), rgb [n][3] in [0,1]. */
    void (*forward)(nrf_field *f, const float *params, int n, const float *xyz, const float *dir,
                    float *sigma, float *rgb);
    /* Adds dL/dparams for the batch of the last forward, given dL/dsigma [n], dL/drgb [n][3]. */
    void (*backward)(nrf_field *f, const float *params, float *d_params, int n,
                     const float *d_sigma, const float *d_rgb);
    /* Density only (no colour, nothing kept for backward); NULL: use forward. */
    void (*density)(nrf_field *f, const float *params, int n, const float *xyz, float *sigma);
} nrf_field_ops;

struct nrf_field {
    const nrf_field_ops *ops;
    size_t n_params;
    int cond_dim;             /* width of the conditioning input (0: none) */
    int input_grads;          /* 1: backward can write d_xyz and d_dir */
    const nrf_field_aux *aux; /* see nrf_field_aux; NULL between calls */
    int diffuse_feat;         /* > 0: a view-independent diffuse colour and this many features
                                 decoded with the direction (nrf_field_aux.diffuse, .feat) */
};

static inline void nrf_field_destroy(nrf_field *f) {
    if (f) f->ops->destroy(f);
}

/* Frequency (positional) encoding, as in the NeRF paper's code:
 * out = [x, sin(2^0 x), cos(2^0 x), ..., sin(2^(L-1) x), cos(2^(L-1) x)], each block 3 wide.
 * out has 3 + 6 L values per sample. */
void nrf_freq_encode(float *restrict out, int ld_out, const float *restrict x, int n, int n_freq);
static inline int nrf_freq_encode_dim(int n_freq) {
    return 3 + 6 * n_freq;
}

/* Vanilla NeRF field (Mildenhall et al. 2020): PE(L=10) position, PE(L=4) direction,
 * 8 x 256 ReLU with a skip after the 4th, sigma head, 256 feature + direction -> 128 -> RGB. */
nrf_field *nrf_vanilla_create(int width, int depth, int n_freq_xyz, int n_freq_dir);

/* Hash-grid field (instant-ngp): multiresolution hash encoding of the position normalised to
 * the aabb, density MLP (L*F -> hidden -> 16, first output is log-density), colour MLP
 * (16 + SH4(d) [+ cond] -> hidden -> hidden -> RGB). With cond_dim > 0 the colour MLP also reads
 * f->aux->cond [n][cond_dim] (per-image appearance, field/appearance.h; no aux or no cond: a zero
 * code), and backward writes f->aux->d_cond when asked; backward then also takes d_params NULL:
 * the field frozen, only d_cond is computed (through the colour MLP alone). */
typedef struct {
    int n_levels, n_feat, log2_table, base_res, finest_res;
    int hidden;    /* 64 */
    float aabb[6]; /* min xyz, max xyz of the region the grid covers */
    int contract;  /* 1: aabb is the inner box of a contracted unbounded space (scene/space.h) */
    int cond_dim;  /* conditioning inputs of the colour MLP (0: none; at most 64) */
    int bakeable;  /* 1: the bake-friendly colour head (below) */
} nrf_ngp_shape;
nrf_field *nrf_ngp_create(const nrf_ngp_shape *s);
/* The bake-friendly colour head (bakeable = 1; SNeRG's deferred shading): the density MLP gives
 * log-density, diffuse logits a [3] and feature logits [NRF_BAKE_FEAT]; diffuse = sigmoid(a)
 * and feat = sigmoid(.) depend on the position only, and a view MLP of NRF_BAKE_HIDDEN units
 * reads [diffuse | feat | SH4(d) | cond] -> ReLU -> ReLU -> r [3] (linear), colour =
 * sigmoid(a + r). A baked asset stores sigma, diffuse and feat per voxel and runs the view MLP
 * once per pixel on the composited values (nrf_ngp_view_mlp). */
#define NRF_BAKE_FEAT 4
#define NRF_BAKE_HIDDEN 16
#define NRF_BAKE_IN (3 + NRF_BAKE_FEAT + 16) /* view MLP inputs without conditioning */
typedef struct {
    float w0[NRF_BAKE_IN][NRF_BAKE_HIDDEN], b0[NRF_BAKE_HIDDEN];
    float w1[NRF_BAKE_HIDDEN][NRF_BAKE_HIDDEN], b1[NRF_BAKE_HIDDEN];
    float w2[NRF_BAKE_HIDDEN][3], b2[3];
} nrf_view_mlp;
/* The view MLP of a bakeable ngp field with parameters P; cond [cond_dim] (or NULL: zero) is
 * folded into the first bias. NRF_ERR_ARG for a field without the head. */
nrf_status nrf_ngp_view_mlp(const nrf_field *f, const float *P, const float *cond,
                            nrf_view_mlp *out);
/* The view MLP on one composited sample: diffuse [3], feat [NRF_BAKE_FEAT], unit dir [3] ->
 * rgb [3] = sigmoid(logit(diffuse) + r) (diffuse clamped to [1/512, 1 - 1/512]). */
void nrf_view_mlp_eval(const nrf_view_mlp *v, const float *diffuse, const float *feat,
                       const float *dir, float *rgb);
/* Parameter ranges for per-group optimiser settings: [0, grid_params) is the hash table. */
size_t nrf_ngp_grid_params(const nrf_field *f);
/* Coarse-to-fine (BARF): level l of the encoding is weighted by
 * (1 - cos(pi clamp(alpha - l, 0, 1))) / 2 in the calls that follow; alpha <= 0 or >= the
 * number of levels: off (the plain encoding). */
void nrf_ngp_set_level_window(nrf_field *f, double alpha);

/* Density-only hash-grid field (a proposal network: hash encoding -> hidden ReLU -> sigma). */
typedef struct {
    int n_levels, n_feat, log2_table, base_res, finest_res;
    int hidden;    /* 16 */
    float aabb[6]; /* as nrf_ngp_shape */
    int contract;
} nrf_density_shape;
nrf_field *nrf_density_field_create(const nrf_density_shape *s);

#endif
