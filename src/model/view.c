#include "model/view.h"

#include "core/mem.h"
#include "core/fs.h"
#include "io/image.h"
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

float nrf_depth16_scale(float far) {
    return (far > 0 ? far : 1.0f) / 65535.0f;
}

/* Depth of the visible part of pixel i, or -1 when it has none. */
static float pixel_depth(const float *depth, const float *opacity, size_t i) {
    float a = opacity[i];
    if (!(a > NRF_DEPTH_OPACITY_MIN)) return -1.0f;
    float z = depth[i] / a;
    return z > 0 ? z : 0.0f;
}

nrf_status nrf_write_depth16_png(const char *path, const float *depth, const float *opacity, int w,
                                 int h, float scale) {
    size_t n = (size_t)w * h;
    uint16_t *v = malloc(sizeof(uint16_t) * (n ? n : 1));
    if (!v) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
    for (size_t i = 0; i < n; i++) {
        float z = pixel_depth(depth, opacity, i);
        if (z < 0) {
            v[i] = 0;
            continue;
        }
        double q = floor((double)z / scale + 0.5);
        v[i] = (uint16_t)(q < 1 ? 1 : q > 65535 ? 65535 : q);
    }
    nrf_status s = nrf_image_write_png16(path, v, w, h, 1);
    free(v);
    return s;
}

nrf_status nrf_write_depth_scale_json(const char *path, float scale, float near, float far) {
    char buf[512];
    int n = snprintf(buf, sizeof buf,
                     "{\"scale_m_per_unit\": %.9g, \"near\": %.9g, \"far\": %.9g, \"invalid\": 0, "
                     "\"depth\": \"ray_distance\", \"opacity_min\": %g}\n",
                     scale, near, far, NRF_DEPTH_OPACITY_MIN);
    return nrf_write_file_atomic(path, buf, (size_t)n);
}

void nrf_turbo(float v, uint8_t rgb[3]) {
    /* Turbo (Anton Mikhailov) as fitted by Ruofei Du, Google, Apache-2.0 */
    static const double k4[3][4] = {{0.13572138, 4.61539260, -42.66032258, 132.13108234},
                                    {0.09140261, 2.19418839, 4.84296658, -14.18503333},
                                    {0.10667330, 12.64194608, -60.58204836, 110.36276771}};
    static const double k2[3][2] = {
        {-152.94239396, 59.28637943}, {4.27729857, 2.82956604}, {-89.90310912, 27.34824973}};
    double x = v > 0 ? (v < 1 ? v : 1) : 0, x2 = x * x, x3 = x2 * x, x4 = x2 * x2, x5 = x4 * x;
    for (int c = 0; c < 3; c++) {
        double r =
            k4[c][0] + k4[c][1] * x + k4[c][2] * x2 + k4[c][3] * x3 + k2[c][0] * x4 + k2[c][1] * x5;
        rgb[c] = r <= 0 ? 0 : r >= 1 ? 255 : (uint8_t)(r * 255.0 + 0.5);
    }
}

nrf_status nrf_write_depth_preview_png(const char *path, const float *depth, const float *opacity,
                                       int w, int h, float near, float far) {
    nrf_image img;
    NRF_TRY(nrf_image_alloc(&img, w, h, 3));
    float n0 = near > 1e-6f ? near : 1e-6f, f0 = far > n0 ? far : 2 * n0;
    float inv_n = 1.0f / n0, inv_f = 1.0f / f0;
    for (size_t i = 0; i < (size_t)w * h; i++) {
        float z = pixel_depth(depth, opacity, i);
        uint8_t *px = img.data + 3 * i;
        if (z < 0) {
            px[0] = px[1] = px[2] = 0;
            continue;
        }
        float t = (1.0f / (z > n0 ? z : n0) - inv_f) / (inv_n - inv_f);
        nrf_turbo(t, px);
    }
    nrf_status s = nrf_image_write_png(path, &img);
    nrf_image_free(&img);
    return s;
}

nrf_status nrf_write_opacity_png(const char *path, const float *opacity, int w, int h) {
    nrf_image img;
    NRF_TRY(nrf_image_alloc(&img, w, h, 1));
    for (size_t i = 0; i < (size_t)w * h; i++) img.data[i] = to_u8(opacity[i]);
    nrf_status s = nrf_image_write_png(path, &img);
    nrf_image_free(&img);
    return s;
}
