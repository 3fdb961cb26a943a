/* Point clouds from rendered depth. */
#include "export/points.h"

#include "core/log.h"
#include "core/rng.h"
#include "model/view.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

void nrf_points_opts_default(nrf_points_opts *o) {
    memset(o, 0, sizeof *o);
    o->max_points = 1000000;
    o->min_opacity = 0.9f;
    o->orbit_views = 60;
    o->progress = 1;
}

static uint8_t to_u8(float v) {
    if (!(v > 0.0f)) return 0;
    if (v >= 1.0f) return 255;
    return (uint8_t)(v * 255.0f + 0.5f);
}

nrf_status nrf_export_points(nrf_model *m, const nrf_camera *cams, int n_cams,
                             const nrf_points_opts *o, nrf_mesh *out) {
    memset(out, 0, sizeof *out);
    int n_views = cams ? n_cams : o->orbit_views;
    size_t cap = o->max_points > 0 ? (size_t)o->max_points : 0;
    if (n_views <= 0 || cap == 0)
        return nrf_fail(NRF_ERR_ARG, "point export needs at least one view and one point");
    int ow = o->orbit_w > 0 ? o->orbit_w : (m->views.w > 0 ? m->views.w : 400);
    int oh = o->orbit_h > 0 ? o->orbit_h : (m->views.h > 0 ? m->views.h : ow);
    float *pos = malloc(sizeof(float) * 3 * cap), *dir = malloc(sizeof(float) * 3 * cap);
    float *col = malloc(sizeof(float) * 3 * cap);
    if (!pos || !dir || !col) {
        free(pos), free(dir), free(col);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu points", cap);
    }
    nrf_rng rng;
    nrf_rng_init(&rng, o->seed, 0x9017ull);
    uint64_t seen = 0;
    nrf_view_buffers vb = {0};
    const float black[3] = {0, 0, 0};
    nrf_status s = NRF_OK;
    double t0 = nrf_now();
    int shown = 0;
    for (int k = 0; k < n_views && s == NRF_OK; k++) {
        nrf_camera cam;
        memset(&cam, 0, sizeof cam);
        if (cams)
            cam = cams[k];
        else
            nrf_export_orbit_camera(m, k, n_views, ow, oh, &cam);
        s = nrf_render_view(m, &cam, black, &vb);
        if (s != NRF_OK) break;
        size_t np = (size_t)cam.w * cam.h;
        for (size_t i = 0; i < np; i++) { /* the rays in the renderer's order */
            float a = vb.topacity[i];
            if (!(a > o->min_opacity)) continue;
            size_t slot;
            if (seen < cap) {
                slot = (size_t)seen;
            } else {
                uint64_t r = ((uint64_t)nrf_rng_u32(&rng) << 32) | nrf_rng_u32(&rng);
                uint64_t j = r % (seen + 1);
                if (j >= cap) {
                    seen++;
                    continue;
                }
                slot = (size_t)j;
            }
            seen++;
            float t = vb.tdepth[i] / a;
            for (int c = 0; c < 3; c++) {
                pos[3 * slot + c] = vb.to[3 * i + c] + t * vb.td[3 * i + c];
                dir[3 * slot + c] = vb.td[3 * i + c];
                col[3 * slot + c] = vb.trgb[3 * i + c] / a;
            }
        }
        /* progress only once rendering takes a while (quick failures stay one line) */
        if (o->progress && nrf_now() - t0 > 1.0) {
            nrf_progress(!shown || k + 1 == n_views, "points: view %d/%d  %llu candidates  %.1fs",
                         k + 1, n_views, (unsigned long long)seen, nrf_now() - t0);
            shown = 1;
        }
    }
    if (shown) nrf_progress_end();
    nrf_view_buffers_free(&vb);
    size_t n = seen < cap ? (size_t)seen : cap;
    if (s == NRF_OK && n == 0)
        s = nrf_fail(NRF_ERR_STATE, "no pixel with opacity above %g in %d views", o->min_opacity,
                     n_views);
    float *nrm = NULL, *probe = NULL, *sig = NULL;
    uint8_t *rgb = NULL;
    enum { B = 8192 };
    if (s == NRF_OK) {
        nrm = malloc(sizeof(float) * 3 * n);
        rgb = malloc(3 * n);
        probe = malloc(sizeof(float) * 18 * B);
        sig = malloc(sizeof(float) * 6 * B);
        if (!nrm || !rgb || !probe || !sig)
            s = nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu points", n);
    }
    /* normals: -grad sigma by central differences, one step in front of the point: the expected
     * depth lies inside the surface's density ramp, where an ngp density is unsupervised; in
     * front of it the density rises towards the surface (lego: 89% of normals then face the
     * camera that saw the point, 81% at the point itself) */
    float ext = 0;
    for (int a = 0; a < 3; a++) ext = fmaxf(ext, m->aabb[a + 3] - m->aabb[a]);
    float h = o->normal_step > 0 ? o->normal_step : (ext > 0 ? ext : 3.0f) / 128.0f;
    for (size_t p0 = 0; p0 < n && s == NRF_OK; p0 += B) {
        int cnt = n - p0 < B ? (int)(n - p0) : B;
        for (int q = 0; q < cnt; q++)
            for (int e = 0; e < 6; e++)
                for (int c = 0; c < 3; c++)
                    probe[18 * q + 3 * e + c] = pos[3 * (p0 + q) + c] - h * dir[3 * (p0 + q) + c] +
                                                (c == e / 2 ? (e & 1 ? -h : h) : 0.0f);
        s = nrf_model_density(m, 6 * cnt, probe, sig, 0);
        for (int q = 0; q < cnt && s == NRF_OK; q++) {
            float g[3], l2 = 0;
            for (int c = 0; c < 3; c++) {
                g[c] = -(sig[6 * q + 2 * c] - sig[6 * q + 2 * c + 1]);
                l2 += g[c] * g[c];
            }
            float l = sqrtf(l2);
            float *nv = nrm + 3 * (p0 + q);
            for (int c = 0; c < 3; c++)
                nv[c] = l > 1e-20f && isfinite(l) ? g[c] / l : -dir[3 * (p0 + q) + c];
        }
    }
    free(probe), free(sig), free(dir);
    if (s != NRF_OK) {
        free(pos), free(col), free(nrm), free(rgb);
        return s;
    }
    for (size_t i = 0; i < 3 * n; i++) rgb[i] = to_u8(col[i]);
    free(col);
    if (n < cap) {
        float *shrunk = realloc(pos, sizeof(float) * 3 * n);
        if (shrunk) pos = shrunk;
    }
    out->n_verts = (int)n;
    out->pos = pos;
    out->normal = nrm;
    out->rgb = rgb;
    return NRF_OK;
}
