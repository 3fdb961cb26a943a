#include "model/view.h"

#include "core/mem.h"
#include "model/paths.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void nrf_view_buffers_free(nrf_view_buffers *vb) {
    nrf_free(vb->rgb);
    nrf_free(vb->depth);
    nrf_free(vb->opacity);
    nrf_free(vb->to);
    nrf_free(vb->td);
    nrf_free(vb->trgb);
    nrf_free(vb->tdepth);
    nrf_free(vb->topacity);
    nrf_free(vb->pix);
    nrf_free(vb->xy);
    vb->xy = NULL, vb->xy_ok = 0;
    vb->rgb = vb->depth = vb->opacity = NULL;
    vb->to = vb->td = vb->trgb = vb->tdepth = vb->topacity = NULL;
    vb->pix = NULL;
    vb->cap = vb->tw = vb->th = 0;
}

/* The same intrinsics and lens (the pose may differ). */
static int same_intrinsics(const nrf_camera *a, const nrf_camera *b) {
    return a->w == b->w && a->h == b->h && a->model == b->model && a->fx == b->fx &&
           a->fy == b->fy && a->cx == b->cx && a->cy == b->cy && !memcmp(a->k, b->k, sizeof a->k) &&
           !memcmp(a->p, b->p, sizeof a->p);
}

/* Tiles of 32x16 pixels (a renderer's task of 512 rays) in row-major order, each in 4x4 blocks
 * (a 16-ray vector), pixels past the image's edges left out: pix[i] is ray i's pixel. */
#define TILE_W 32
#define TILE_H 16
static void tile_order(int w, int h, int32_t *pix) {
    size_t i = 0;
    for (int ty = 0; ty < h; ty += TILE_H)
        for (int tx = 0; tx < w; tx += TILE_W)
            for (int by = ty; by < ty + TILE_H && by < h; by += 4)
                for (int bx = tx; bx < tx + TILE_W && bx < w; bx += 4)
                    for (int y = by; y < by + 4 && y < h; y++)
                        for (int x = bx; x < bx + 4 && x < w; x++)
                            pix[i++] = (int32_t)((size_t)y * (size_t)w + (size_t)x);
}

nrf_status nrf_render_view(nrf_model *m, const nrf_camera *cam, const float bg[3],
                           nrf_view_buffers *vb) {
    size_t n = (size_t)cam->w * cam->h;
    if (n > (size_t)vb->cap) {
        nrf_view_buffers_free(vb);
        vb->rgb = nrf_alloc(sizeof(float) * 3 * n);
        vb->depth = nrf_alloc(sizeof(float) * n);
        vb->opacity = nrf_alloc(sizeof(float) * n);
        vb->to = nrf_alloc(sizeof(float) * 3 * n);
        vb->td = nrf_alloc(sizeof(float) * 3 * n);
        vb->trgb = nrf_alloc(sizeof(float) * 3 * n);
        vb->tdepth = nrf_alloc(sizeof(float) * n);
        vb->topacity = nrf_alloc(sizeof(float) * n);
        vb->pix = nrf_alloc(sizeof(int32_t) * n);
        vb->xy = nrf_alloc(sizeof(float) * 2 * n);
        if (!vb->rgb || !vb->depth || !vb->opacity || !vb->to || !vb->td || !vb->trgb ||
            !vb->tdepth || !vb->topacity || !vb->pix || !vb->xy) {
            nrf_view_buffers_free(vb);
            return nrf_fail(NRF_ERR_NOMEM, "out of memory rendering a %dx%d view", cam->w, cam->h);
        }
        vb->cap = (int)n;
        vb->tw = vb->th = 0;
    }
    if (vb->tw != cam->w || vb->th != cam->h) {
        tile_order(cam->w, cam->h, vb->pix);
        vb->tw = cam->w, vb->th = cam->h;
        vb->xy_ok = 0;
    }
    int w = cam->w;
    if (cam->model) { /* the undistorted image-plane points, once per set of intrinsics */
        if (!vb->xy_ok || !same_intrinsics(&vb->xy_cam, cam)) {
#pragma omp parallel for schedule(static)
            for (size_t i = 0; i < n; i++) {
                int32_t p = vb->pix[i];
                nrf_camera_plane(cam, (float)(p % w) + 0.5f, (float)(p / w) + 0.5f, vb->xy + 2 * i);
            }
            vb->xy_cam = *cam, vb->xy_ok = 1;
        }
#pragma omp parallel for schedule(static)
        for (size_t i = 0; i < n; i++)
            nrf_camera_ray_plane(cam, vb->xy + 2 * i, vb->to + 3 * i, vb->td + 3 * i);
    } else {
#pragma omp parallel for schedule(static)
        for (size_t i = 0; i < n; i++) {
            int32_t p = vb->pix[i];
            nrf_camera_ray(cam, (float)(p % w) + 0.5f, (float)(p / w) + 0.5f, vb->to + 3 * i,
                           vb->td + 3 * i);
        }
    }
    nrf_model_render(m, (int)n, vb->to, vb->td, bg, vb->trgb, vb->tdepth, vb->topacity);
#pragma omp parallel for schedule(static)
    for (size_t i = 0; i < n; i++) {
        size_t p = (size_t)vb->pix[i];
        memcpy(vb->rgb + 3 * p, vb->trgb + 3 * i, sizeof(float) * 3);
        vb->depth[p] = vb->tdepth[i];
        vb->opacity[p] = vb->topacity[i];
    }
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
