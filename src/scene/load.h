/* Dataset loading for every supported capture format (Blender, transforms.json, COLMAP,
 * LLFF): format detection, scene normalisation, train/test split, images and masks. */
#ifndef NRF_SCENE_LOAD_H
#define NRF_SCENE_LOAD_H

#include "scene/dataset.h"

#include <stddef.h>

/* Picks the format of DIR (or checks `want` when given and not "auto"); logs which one was
 * chosen when several are present. */
nrf_status nrf_detect_format(const char *dir, const char *want, char *out, size_t cap);

/* Loads the split o->split ("train", "val", "test" or "all") of the capture in DIR. Blender
 * datasets load as they are; the other formats are normalised (mean up vector to +z, centred
 * on the focus of the optical axes or the sparse points, scaled so the cameras sit 2.7 units
 * from the centre) and, unless o->bounded, marked unbounded. */
nrf_status nrf_dataset_load(nrf_dataset *ds, const char *dir, const nrf_load_opts *o);

#endif
