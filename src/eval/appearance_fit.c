#include "eval/appearance_fit.h"

#include "core/mem.h"
#include "train/adam.h"

#include <math.h>
#include <string.h>

void nrf_fit_opts_default(nrf_fit_opts *o) {
    o->iterations = 64;
    o->rays = 1024;
    o->lr = 0.02;
    o->seed = 0;
}

void nrf_image_columns(float *dst, const float *src, int w, int h, int x0) {
    int cw = w - x0;
    for (int y = 0; y < h; y++)
        memcpy(dst + 3 * (size_t)y * cw, src + 3 * ((size_t)y * w + x0), sizeof(float) * 3 * cw);
}

nrf_status nrf_appearance_fit(nrf_model *m, const nrf_camera *cam, const float *gt,
                              const float bg[3], int view, const nrf_fit_opts *o, double *mse) {
    nrf_appearance *app = nrf_model_appearance(m);
    if (mse) *mse = NAN;
    if (!app) return NRF_OK;
    if (!m->ops->code_batch)
        return nrf_fail(NRF_ERR_STATE, "the %s architecture cannot fit appearance codes",
                        m->ops->name);
    int half = nrf_fit_split(cam->w), R = o->rays, D = app->dim;
    if (half < 1 || cam->h < 1 || R < 1)
        return nrf_fail(NRF_ERR_ARG, "a %dx%d view has no left half to fit a code to", cam->w,
                        cam->h);
    float *buf = nrf_alloc(sizeof(float) * 12 * (size_t)R);
    if (!buf) return nrf_fail(NRF_ERR_NOMEM, "out of memory for %d rays", R);
    float *ro = buf, *rd = buf + 3 * (size_t)R, *tg = buf + 6 * (size_t)R,
          *rb = buf + 9 * (size_t)R;
    float code[NRF_APPEARANCE_MAX_DIM], am[NRF_APPEARANCE_MAX_DIM] = {0},
                                        av[NRF_APPEARANCE_MAX_DIM] = {0};
    nrf_appearance_mean(app, m->params, code);
    nrf_appearance_set_code(app, code);
    nrf_rng rng;
    nrf_rng_init(&rng, o->seed, 0xf17c0de0000ull + (uint64_t)view);
    double last = NAN;
    for (int it = 0; it < o->iterations; it++) {
        for (int i = 0; i < R; i++) {
            int x = (int)nrf_rng_below(&rng, (uint32_t)half);
            int y = (int)nrf_rng_below(&rng, (uint32_t)cam->h);
            nrf_camera_ray(cam, (float)x + 0.5f, (float)y + 0.5f, ro + 3 * i, rd + 3 * i);
            memcpy(tg + 3 * i, gt + 3 * ((size_t)y * cam->w + x), sizeof(float) * 3);
            memcpy(rb + 3 * i, bg, sizeof(float) * 3);
        }
        nrf_model_map_rays(m, R, ro, rd);
        memset(app->d_code, 0, sizeof app->d_code);
        nrf_ray_batch b;
        memset(&b, 0, sizeof b);
        b.n = R, b.o = ro, b.d = rd, b.target = tg, b.bg = rb;
        b.seed = o->seed * 1000003ull + (uint64_t)view * 7919ull + (uint64_t)it;
        double e = m->ops->code_batch(m, &b);
        int ok = isfinite(e);
        for (int k = 0; k < D && ok; k++) ok = isfinite(app->d_code[k]);
        if (!ok) continue; /* a step with a non-finite loss leaves the code as it was */
        last = e;
        nrf_adam_update(code, am, av, app->d_code, (size_t)D, o->lr, 0.9, 0.999, 1e-8, 0.0, it + 1);
        nrf_appearance_set_code(app, code);
    }
    nrf_free(buf);
    if (mse) *mse = last;
    return NRF_OK;
}
