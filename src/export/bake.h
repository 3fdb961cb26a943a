/* Baking a model with the bake-friendly colour head (train --bakeable) into a block-sparse
 * lattice (render/baked.h, docs/baked.md). */
#ifndef NRF_EXPORT_BAKE_H
#define NRF_EXPORT_BAKE_H

#include "model/model.h"
#include "render/baked.h"
#include "scene/camera.h"
#include "scene/dataset.h"

typedef struct {
    int res;         /* lattice cells per side (a multiple of 8; 0: nrf_bake_default_res) */
    float step;      /* march step in cells the asset is rendered with (1) */
    float min_alpha; /* density below this opacity over one step is empty space (0.01), or
                        below the model's occupancy-grid threshold where that is lower */
    /* visibility culling: with ncams cameras (the training views, in the model's frame) and
     * cull > 0, blocks that give no pixel ray of those cameras a share of at least cull of its
     * colour (the sum of the weights T alpha of its samples in the block) are dropped; with the
     * fit's teacher views (below), their cameras' rays count too */
    float cull;
    const nrf_camera *cams;
    int ncams;
    /* the fit (export/bake_fit.h): with fit_ds (the training views with their pixels, in the
     * model's frame) and fit_seconds > 0, the colour channels and the view MLP are fitted to
     * those pixels composited on fit_bg after the rest of the bake */
    const nrf_dataset *fit_ds;
    double fit_seconds;
    float fit_bg[3];
    /* and to the model's own renders of views between the training cameras (one per training
     * view, about as many pixels as the training views hold, at most 2^21), drawn with this
     * probability (0: the training pixels alone; < 0: 0.5 for unbounded scenes, whose training
     * views leave much of the space seen from few directions, 0 for bounded ones, whose
     * training pixels are better targets than the model's renders: cup +0.87 dB, fox +0.08,
     * lego -0.24 at 0.5, BENCHMARKS.md) */
    float fit_teacher;
    /* the fit's smoothness prior (nrf_bake_fit_opts.smooth; < 0: the scene's, 1e-3 for
     * unbounded scenes, whose held-out views the free colours of points few rays constrain
     * speckle, 0 for bounded ones) */
    float fit_smooth;
    /* 1: the fit also fits the density of the points that hold some (nrf_bake_fit_opts.density:
     * the lattice's trilinear density blurs the field's surfaces, and the colours alone cannot
     * undo it); 0: the density stays as baked */
    int fit_density;
} nrf_bake_opts;

/* The lattice's cells per side by default: 640 for a bounded scene, 400 for an unbounded one,
 * whose held-out views the finer lattice loses to the free colours of points few training rays
 * constrain. 400 gives the worst of the unbounded captures measured the smallest gap to its
 * neural model (cup -0.95 dB, fox -0.60; at 480 -1.05 to -1.17 and -0.37 to -0.40, the same mean),
 * with a smaller asset and a faster frame (BENCHMARKS.md) */
static inline int nrf_bake_default_res(int contract) {
    return contract ? 400 : 640;
}

/* export baked's defaults: the scene's res, step 1.25, min_alpha 0.01, cull 0.1, a fit of 180 s on
 * white with the scene's share of teacher views (no cameras or views: the caller's) */
void nrf_bake_opts_default(nrf_bake_opts *o);

/* The density outside the model's occupancy grid (the cells its renderer never samples) counts
 * as empty. Occupied blocks from density queries on a lattice twice as coarse (dilated by one
 * coarse cell), then density, diffuse colour and features at every lattice point of those blocks,
 * quantised to 8 bits; blocks left without density are dropped, and with cameras those the
 * cameras do not see (cull). out is allocated here. */
nrf_status nrf_bake(const nrf_model *m, const nrf_bake_opts *o, nrf_baked *out);

#endif
