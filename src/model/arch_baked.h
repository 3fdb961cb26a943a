/* The baked architecture: a model whose field is a baked lattice (render/baked.h), loaded from
 * the asset `nerfc export baked` writes and rendered by render/baked.c. Not trainable. */
#ifndef NRF_MODEL_ARCH_BAKED_H
#define NRF_MODEL_ARCH_BAKED_H

#include "model/model.h"
#include "render/baked.h"

/* 2: the atlas planar (one plane per byte of a point) and deflated (bake.atlas_z); 1: the
 * atlas as it is in memory (bake.atlas), still read */
#define NRF_BAKED_VERSION 2

/* m: a model made with arch "baked" (nrf_model_create); takes b over (b is zeroed). */
nrf_status nrf_baked_model_adopt(nrf_model *m, nrf_baked *b);
/* Makes bm a baked model of the lattice b baked from m: it keeps m's scene (frame, training
 * views, range, box, step count and training folder) and loading options; takes b over (b is
 * zeroed, also on failure, when it is freed). nrf_model_free(bm) after NRF_OK. */
nrf_status nrf_baked_model_from(nrf_model *bm, const nrf_model *m, nrf_baked *b);
/* The lattice of a baked model (NULL for another architecture). */
const nrf_baked *nrf_baked_of(const nrf_model *m);

#endif
