/* Rendering whole camera views from a model, with buffers reused across views. */
#ifndef NRF_MODEL_VIEW_H
#define NRF_MODEL_VIEW_H

#include "model/model.h"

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
/* float RGB [w*h*3] in [0,1] -> 8-bit RGB PNG (atomic). */
nrf_status nrf_write_rgb_png(const char *path, const float *rgb, int w, int h);
/* Depth [w*h] -> 8-bit grey PNG, near..far mapped to 255..0 (near is bright), masked by
 * opacity (transparent pixels black). */
nrf_status nrf_write_depth_png(const char *path, const float *depth, const float *opacity, int w,
                               int h, float near, float far);

#endif
