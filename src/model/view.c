#include "model/view.h"

#include "core/mem.h"
#include "model/paths.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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

void nrf_model_orbit(const nrf_model *m, float *radius, float *elevation) {
    *radius = m->views.radius > 0 ? m->views.radius : 4.0f;
    *elevation = m->views.radius > 0 ? m->views.elevation : 0.5f;
}

void nrf_orbit_camera(const nrf_model *m, int k, int n, int w, int h, nrf_camera *cam) {
    float radius, elev;
    nrf_model_orbit(m, &radius, &elev);
    float focal = m->views.focal > 0 && m->views.w > 0 ? m->views.focal * (float)w / m->views.w
                                                       : 0.5f * w / tanf(0.5f * 0.6911112f);
    nrf_camera intr;
    memset(&intr, 0, sizeof intr);
    intr.fx = intr.fy = focal;
    intr.cx = 0.5f * w;
    intr.cy = 0.5f * h;
    intr.w = w;
    intr.h = h;
    nrf_path_orbit(k, n, radius, elev, &intr, cam);
}

void nrf_model_intrinsics(const nrf_model *m, int w, int h, nrf_camera *cam) {
    memset(cam, 0, sizeof *cam);
    cam->c2w[0] = cam->c2w[5] = cam->c2w[10] = 1;
    int bw = m->views.w > 0 ? m->views.w : 400,
        bh = m->views.w > 0 && m->views.h > 0 ? m->views.h : bw;
    float focal =
        m->views.focal > 0 && m->views.w > 0 ? m->views.focal : 0.5f * bw / tanf(0.5f * 0.6911112f);
    cam->fx = cam->fy = focal;
    cam->cx = 0.5f * bw;
    cam->cy = 0.5f * bh;
    cam->w = bw;
    cam->h = bh;
    nrf_camera_resize(cam, w, h);
}
