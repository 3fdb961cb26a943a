/* The scene frame: the similarity that takes a capture's own (input) coordinates to the
 * normalised frame a model is trained in (scene/load.c), x_model = s R x_input + t, stored as the
 * row-major 3x4 [s R | t]. A model keeps it (docs/format.md, "scene.frame") so eval, render and
 * export bring dataset cameras into the model frame with it, and give their outputs back in
 * input coordinates. */
#ifndef NRF_SCENE_FRAME_H
#define NRF_SCENE_FRAME_H

#include "core/status.h"

void nrf_frame_identity(float f[12]);
/* NRF_OK when f is finite and s R with s > 0 and R a rotation (within 1e-4); else
 * NRF_ERR_FORMAT with a message (no file name). */
nrf_status nrf_frame_check(const float f[12]);
/* s: the scale of the similarity. */
double nrf_frame_scale(const float f[12]);
void nrf_frame_inverse(const float f[12], float inv[12]);
/* out = a after b (x -> a(b(x))). out may alias a or b. */
void nrf_frame_compose(const float a[12], const float b[12], float out[12]);
/* A point, a direction (rotated only, length kept) and a camera-to-world pose (rotation R rot,
 * centre s R c + t: the camera stays rigid), in place. */
void nrf_frame_point(const float f[12], float p[3]);
void nrf_frame_dir(const float f[12], float d[3]);
void nrf_frame_pose(const float f[12], float c2w[12]);

/* nerfstudio's dataparser_transforms.json: "transform" (3x4 or 4x4 rows, a rigid transform)
 * and "scale"; nerfstudio's normalised coordinates are x_ns = scale (T x_input). Fills f with
 * that similarity (input -> nerfstudio). Errors name the file and the key. */
nrf_status nrf_dataparser_read(const char *path, float f[12]);

#endif
