/* Rendering whole camera views from a model, with buffers reused across views. */
#ifndef NRF_MODEL_VIEW_H
#define NRF_MODEL_VIEW_H

#include "model/model.h"

#include <stdint.h>

typedef struct {
    int cap;      /* pixels */
    float *o, *d; /* ray buffers [cap][3] */
    float *rgb;   /* [cap][3] */
    float *depth, *opacity;
} nrf_view_buffers;

void nrf_view_buffers_free(nrf_view_buffers *vb);
/* Renders cam into vb->rgb/depth/opacity (row-major, top row first). */
nrf_status nrf_render_view(nrf_model *m, const nrf_camera *cam, const float bg[3],
                           nrf_view_buffers *vb);
/* Orbit camera k of n around the +z axis at the training cameras' mean radius and elevation. */
void nrf_orbit_camera(const nrf_model *m, int k, int n, int w, int h, nrf_camera *cam);
/* Intrinsics of the training cameras (m->views; 400x400 with the Blender field of view when the
 * model has none) rescaled to w x h (w or h <= 0: keep the aspect ratio; both: training size).
 * Centred principal point, pinhole; c2w is left as identity. */
void nrf_model_intrinsics(const nrf_model *m, int w, int h, nrf_camera *cam);
/* The model's orbit radius and elevation (radians): the training cameras' mean (4 and 0.5 when
 * the model has no view statistics). */
void nrf_model_orbit(const nrf_model *m, float *radius, float *elevation);
/* float RGB [w*h*3] in [0,1] -> 8-bit RGB PNG (atomic). */
nrf_status nrf_write_rgb_png(const char *path, const float *rgb, int w, int h);
/* Depth [w*h] -> 8-bit grey PNG, near..far mapped to 255..0 (near is bright), masked by
 * opacity (transparent pixels black). */
nrf_status nrf_write_depth_png(const char *path, const float *depth, const float *opacity, int w,
                               int h, float near, float far);

/* Depth outputs of `nerfc render --depth`. The depth of a pixel is the expected ray distance
 * of its visible part, depth / opacity (metric, docs/conventions.md); pixels with opacity <= 0.5
 * have none. */
#define NRF_DEPTH_OPACITY_MIN 0.5f
/* World units per 16-bit step so that 0..far fits: far / 65535. */
float nrf_depth16_scale(float far);
/* 16-bit grey PNG: value = round(depth / scale) clamped to 1..65535; 0 = no depth (atomic). */
nrf_status nrf_write_depth16_png(const char *path, const float *depth, const float *opacity, int w,
                                 int h, float scale);
/* The sidecar for the 16-bit depth PNGs: {"scale_m_per_unit": scale, "near": near, "far": far,
 * "invalid": 0, "depth": "ray_distance", "opacity_min": 0.5} (atomic). */
nrf_status nrf_write_depth_scale_json(const char *path, float scale, float near, float far);
/* 8-bit RGB preview: the turbo colormap of inverse depth, near (warm) .. far (cool), no-depth
 * pixels black (atomic). */
nrf_status nrf_write_depth_preview_png(const char *path, const float *depth, const float *opacity,
                                       int w, int h, float near, float far);
/* Opacity [w*h] in [0,1] -> 8-bit grey PNG (atomic). */
nrf_status nrf_write_opacity_png(const char *path, const float *opacity, int w, int h);
/* Google's turbo colormap (polynomial fit), v clamped to [0,1] -> 8-bit RGB. */
void nrf_turbo(float v, uint8_t rgb[3]);

#endif
