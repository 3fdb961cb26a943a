/* The baked architecture: a model whose field is a baked lattice (render/baked.h), loaded from
 * the asset `nerfc export baked` writes and rendered by render/baked.c. Not trainable. */
#ifndef NRF_MODEL_ARCH_BAKED_H
#define NRF_MODEL_ARCH_BAKED_H

#include "model/model.h"
#include "render/baked.h"

#define NRF_BAKED_VERSION 1

/* m: a model made with arch "baked" (nrf_model_create); takes b over (b is zeroed). */
nrf_status nrf_baked_model_adopt(nrf_model *m, nrf_baked *b);
/* The lattice of a baked model (NULL for another architecture). */
const nrf_baked *nrf_baked_of(const nrf_model *m);

#endif
