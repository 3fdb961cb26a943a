/* The error map (instant-ngp): a coarse grid of cells over every training image holding a
 * moving average of the squared colour error of the rays drawn there; a share of each batch's
 * pixels is drawn in proportion to it (a cell, then a pixel of it uniformly), the rest
 * uniformly, so training spends more rays where the model is still wrong. */
#ifndef NRF_TRAIN_ERRMAP_H
#define NRF_TRAIN_ERRMAP_H

#include "core/rng.h"
#include "core/status.h"
#include "scene/dataset.h"

#include <stddef.h>

#define NRF_ERRMAP_CELL 16 /* pixels per cell side */

typedef struct {
    const nrf_dataset *ds;
    int *gw;      /* cells per row of each image [n] */
    size_t *off;  /* first cell of each image [n + 1] */
    float *e;     /* the moving average per cell [total] */
    double *cdf;  /* running sums of e [total] (rebuilt by nrf_errmap_rebuild) */
    size_t total; /* cells */
} nrf_errmap;

/* No cell has an error yet (such cells weigh as an error of 1 until a ray reaches them). */
nrf_status nrf_errmap_init(nrf_errmap *em, const nrf_dataset *ds);
void nrf_errmap_free(nrf_errmap *em);
/* A pixel (view k, x, y) drawn in proportion to the cells' errors (3 draws of rng). */
void nrf_errmap_draw(const nrf_errmap *em, nrf_rng *rng, int *k, int *x, int *y);
/* A ray of view k through pixel (x, y) had squared colour error e2. */
void nrf_errmap_add(nrf_errmap *em, int k, int x, int y, float e2);
/* The draws follow the errors added so far. */
void nrf_errmap_rebuild(nrf_errmap *em);

#endif
