/* nerfstudio / instant-ngp transforms.json parser (scene/desc.h). */
#ifndef NRF_SCENE_TRANSFORMS_H
#define NRF_SCENE_TRANSFORMS_H

#include "scene/desc.h"

/* Parses DIR/transforms.json, or else DIR/transforms_{train,val,test}.json (frames keep their
 * split). Frames whose image file is missing are skipped and counted in d->n_missing. */
nrf_status nrf_transforms_load(nrf_scene_desc *d, const char *dir);

#endif
