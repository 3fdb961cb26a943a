#include "model/view.h"

#include "core/mem.h"
#include "io/image.h"

#include <math.h>
#include <stdlib.h>

void nrf_view_buffers_free(nrf_view_buffers *vb) {
    nrf_free(vb->o);
    nrf_free(vb->d);
    nrf_free(vb->rgb);
    nrf_free(vb->depth);
    nrf_free(vb->opacity);
    vb->o = vb->d = vb->rgb = vb->depth = vb->opacity = NULL;
    vb->cap = 0;
}

nrf_status nrf_render_view(nrf_model *m, const nrf_camera *cam, const float bg[3],
                           nrf_view_buffers *vb) {
    size_t n = (size_t)cam->w * cam->h;
    if (n > (size_t)vb->cap) {
        nrf_view_buffers_free(vb);
        vb->o = nrf_alloc(sizeof(float) * 3 * n);
        vb->d = nrf_alloc(sizeof(float) * 3 * n);
        vb->rgb = nrf_alloc(sizeof(float) * 3 * n);
        vb->depth = nrf_alloc(sizeof(float) * n);
        vb->opacity = nrf_alloc(sizeof(float) * n);
        if (!vb->o || !vb->d || !vb->rgb || !vb->depth || !vb->opacity) {
            nrf_view_buffers_free(vb);
            return nrf_fail(NRF_ERR_NOMEM, "out of memory rendering a %dx%d view", cam->w, cam->h);
        }
        vb->cap = (int)n;
    }
#pragma omp parallel for schedule(static)
    for (int y = 0; y < cam->h; y++)
        for (int x = 0; x < cam->w; x++) {
            size_t i = (size_t)y * cam->w + x;
            nrf_camera_ray(cam, (float)x + 0.5f, (float)y + 0.5f, vb->o + 3 * i, vb->d + 3 * i);
        }
    nrf_model_render(m, (int)n, vb->o, vb->d, bg, vb->rgb, vb->depth, vb->opacity);
    return NRF_OK;
}

void nrf_orbit_camera(const nrf_model *m, int k, int n, int w, int h, nrf_camera *cam) {
    float radius = m->views.radius > 0 ? m->views.radius : 4.0f;
    float elev = m->views.radius > 0 ? m->views.elevation : 0.5f;
    float az = 2.0f * (float)M_PI * (float)k / (float)(n > 0 ? n : 1);
    float eye[3] = {radius * cosf(elev) * cosf(az), radius * cosf(elev) * sinf(az),
                    radius * sinf(elev)};
    float target[3] = {0, 0, 0}, up[3] = {0, 0, 1};
    nrf_camera_look_at(cam, eye, target, up);
    float focal = m->views.focal > 0 && m->views.w > 0 ? m->views.focal * (float)w / m->views.w
                                                       : 0.5f * w / tanf(0.5f * 0.6911112f);
    cam->fx = cam->fy = focal;
    cam->cx = 0.5f * w;
    cam->cy = 0.5f * h;
    cam->w = w;
    cam->h = h;
}

static uint8_t to_u8(float v) {
    if (!(v > 0.0f)) return 0;
    if (v >= 1.0f) return 255;
    return (uint8_t)(v * 255.0f + 0.5f);
}

nrf_status nrf_write_rgb_png(const char *path, const float *rgb, int w, int h) {
    nrf_image img;
    NRF_TRY(nrf_image_alloc(&img, w, h, 3));
    for (size_t i = 0; i < (size_t)w * h * 3; i++) img.data[i] = to_u8(rgb[i]);
    nrf_status s = nrf_image_write_png(path, &img);
    nrf_image_free(&img);
    return s;
}

nrf_status nrf_write_depth_png(const char *path, const float *depth, const float *opacity, int w,
                               int h, float near, float far) {
    nrf_image img;
    NRF_TRY(nrf_image_alloc(&img, w, h, 1));
    for (size_t i = 0; i < (size_t)w * h; i++) {
        float a = opacity[i];
        /* expected depth of the visible part, normalised by opacity */
        float z = a > 1e-4f ? depth[i] / a : far;
        float v = 1.0f - (z - near) / (far - near);
        img.data[i] = a > 0.5f ? to_u8(v) : 0;
    }
    nrf_status s = nrf_image_write_png(path, &img);
    nrf_image_free(&img);
    return s;
}
