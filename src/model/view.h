/* Rendering whole camera views from a model, with buffers reused across views. */
#ifndef NRF_MODEL_VIEW_H
#define NRF_MODEL_VIEW_H

#include "io/image.h" /* the PNG writers of rendered views */
#include "model/model.h"

#include <stdint.h>

typedef struct {
    int cap;                /* pixels */
    float *rgb;             /* [cap][3], row-major, top row first */
    float *depth, *opacity; /* [cap] */
    /* The rays and their results in the order the renderer takes them: tiles of neighbouring
     * pixels (a task's rays then share what their marches bring into the caches). pix [i] is
     * ray i's pixel (y w + x); tw x th the view the order was made for. */
    float *to, *td; /* ray origins and directions [cap][3] */
    float *trgb, *tdepth, *topacity;
    int32_t *pix;
    int tw, th;
    /* For a camera with lens distortion: the undistorted image-plane point (x, y) of every ray
     * in pix's order, kept for the intrinsics in xy_cam (xy_ok): a view's rays are then a
     * rotation, not an iterative undistortion per pixel */
    float *xy;
    nrf_camera xy_cam;
    int xy_ok;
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
#endif
