/* nerfstudio / instant-ngp transforms.json parser (scene/desc.h). */
#ifndef NRF_SCENE_TRANSFORMS_H
#define NRF_SCENE_TRANSFORMS_H

#include "scene/desc.h"

/* Parses DIR/transforms.json, or else DIR/transforms_{train,val,test}.json (frames keep their
 * split). Frames whose image file is missing are skipped and counted in d->n_missing. A
 * top-level "ply_file_path" (nerfstudio's sparse_pc.ply) gives the sparse points. */
nrf_status nrf_transforms_load(nrf_scene_desc *d, const char *dir);

/* Writes d as one dataset in DIR: DIR/transforms.json (per-frame intrinsics, distortion and
 * poses; file_path "images/<name of the frame's image>") and, when d has sparse points,
 * DIR/sparse_pc.ply with "ply_file_path": "sparse_pc.ply", as nerfstudio writes them. */
nrf_status nrf_transforms_write(const nrf_scene_desc *d, const char *dir);

/* Adds frame f's camera to o, one frame object of a transforms.json: fl_x, fl_y, cx, cy, w, h,
 * camera_model, k1-k4, p1, p2 and transform_matrix, as nrf_transforms_load reads them. */
struct cJSON;
void nrf_transforms_add_camera(struct cJSON *o, const nrf_frame *f);

/* 1 when the JSON file at path is in instant-ngp / nerfstudio form (intrinsics in pixels: fl_x,
 * distortion, w and h, aabb_scale, a camera_model; at the top level or in its first frame), 0 when
 * it is a Blender file (camera_angle_x only) or cannot be read. */
int nrf_transforms_is_ngp(const char *path);

#endif
