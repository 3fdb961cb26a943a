/* Renderer checks against closed forms: a constant-density slab, an opaque sphere through the
 * full two-pass (coarse + fine) sampler, and the inverse-CDF sampler's distribution. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "model/model.h"
#include "render/hier.h"
#include "render/sampler.h"
#include "render/volume.h"
#include "scene/camera.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static void test_constant_slab(void **state) {
    (void)state;
    /* sigma constant over [t0, far]: C = c (1 - e^{-sigma L}) + bg e^{-sigma L} */
    enum { N = 4096 };
    static float t[N], delta[N], sigma[N], rgb[3 * N];
    float near = 2, far = 6, sg = 0.7f, col[3] = {0.2f, 0.5f, 0.9f}, bg[3] = {1, 1, 1};
    nrf_sample_stratified(t, N, near, far, NULL);
    nrf_deltas(delta, t, N, far);
    for (int i = 0; i < N; i++) {
        sigma[i] = sg;
        memcpy(rgb + 3 * i, col, sizeof col);
    }
    float out[3], depth, acc;
    nrf_composite_forward(N, sigma, rgb, t, delta, bg, out, &depth, &acc, NULL);
    double L = far - t[0], T = exp(-sg * L);
    for (int c = 0; c < 3; c++) assert_float_equal(out[c], col[c] * (1 - T) + bg[c] * T, 1e-4);
    assert_float_equal(acc, 1 - T, 1e-4);
    /* expected depth: int t sigma e^{-sigma (t - t0)} dt over [t0, far] */
    double t0 = t[0];
    double ed = (t0 + 1 / sg) * (1 - T) - L * T;
    assert_float_equal(depth, ed, 2e-3);
}

static void test_transmittance_closed_form(void **state) {
    (void)state;
    /* two samples: exact algebra of eq. 3 */
    float sigma[2] = {1.5f, 0.25f}, delta[2] = {0.4f, 1.0f}, t[2] = {2.0f, 2.4f};
    float rgb[6] = {1, 0, 0, 0, 1, 0}, bg[3] = {0, 0, 1}, out[3], w[2], depth, acc;
    nrf_composite_forward(2, sigma, rgb, t, delta, bg, out, &depth, &acc, w);
    double a0 = 1 - exp(-0.6), a1 = 1 - exp(-0.25);
    assert_float_equal(w[0], a0, 1e-6);
    assert_float_equal(w[1], (1 - a0) * a1, 1e-6);
    assert_float_equal(out[0], a0, 1e-6);
    assert_float_equal(out[1], (1 - a0) * a1, 1e-6);
    assert_float_equal(out[2], (1 - a0) * (1 - a1), 1e-6);
    assert_float_equal(depth, 2.0 * a0 + 2.4 * (1 - a0) * a1, 1e-6);
}

static void test_pdf_sampler(void **state) {
    (void)state;
    /* weights all in bin 3 of 8 -> (almost) every sample lands in bin 3; sorted output */
    float edges[9], w[8] = {0, 0, 0, 1, 0, 0, 0, 0}, tn[256];
    for (int i = 0; i <= 8; i++) edges[i] = 2.0f + 0.5f * i;
    nrf_sample_pdf(tn, 256, edges, w, 8, NULL);
    int in = 0;
    for (int i = 0; i < 256; i++) {
        if (tn[i] >= edges[3] && tn[i] <= edges[4]) in++;
        if (i) assert_true(tn[i] >= tn[i - 1]);
    }
    assert_true(in >= 250);
    /* two equal bins share samples equally; a jittered run is still sorted and in range */
    float w2[8] = {0, 1, 0, 0, 0, 0, 1, 0};
    nrf_rng rng;
    nrf_rng_init(&rng, 1, 1);
    nrf_sample_pdf(tn, 256, edges, w2, 8, &rng);
    int b1 = 0, b6 = 0;
    for (int i = 0; i < 256; i++) {
        if (tn[i] >= edges[1] && tn[i] <= edges[2]) b1++;
        if (tn[i] >= edges[6] && tn[i] <= edges[7]) b6++;
        assert_true(tn[i] >= edges[0] && tn[i] <= edges[8]);
        if (i) assert_true(tn[i] >= tn[i - 1]);
    }
    assert_true(abs(b1 - b6) <= 4 && b1 + b6 >= 250);
}

/* ---- a mock field: an opaque sphere of radius R at the origin, colour from the normal ---- */
typedef struct {
    nrf_field base;
    float radius, density;
} sphere_field;

static void sph_destroy(nrf_field *f) {
    free(f);
}
static nrf_status sph_reserve(nrf_field *f, int n) {
    (void)f, (void)n;
    return NRF_OK;
}
static void sph_init(nrf_field *f, float *p, nrf_rng *r) {
    (void)f, (void)p, (void)r;
}
static void sph_forward(nrf_field *f, const float *p, int n, const float *x, const float *d,
                        float *sigma, float *rgb) {
    (void)p, (void)d;
    sphere_field *s = (sphere_field *)f;
    for (int i = 0; i < n; i++) {
        const float *q = x + 3 * i;
        float r = sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
        sigma[i] = r < s->radius ? s->density : 0.0f;
        rgb[3 * i] = 0.8f, rgb[3 * i + 1] = 0.3f, rgb[3 * i + 2] = 0.1f;
    }
}
static void sph_backward(nrf_field *f, const float *p, float *dp, int n, const float *ds,
                         const float *dc) {
    (void)f, (void)p, (void)dp, (void)n, (void)ds, (void)dc;
}
static const nrf_field_ops sph_ops = {"sphere",    sph_destroy,  sph_reserve, sph_init,
                                      sph_forward, sph_backward, NULL};

static void test_hier_sphere(void **state) {
    (void)state;
    sphere_field *c = calloc(1, sizeof *c), *fi = calloc(1, sizeof *fi);
    c->base.ops = fi->base.ops = &sph_ops;
    c->radius = fi->radius = 1.0f;
    c->density = fi->density = 200.0f;
    nrf_hier h;
    enum { R = 64 };
    assert_int_equal(nrf_hier_init(&h, &c->base, &fi->base, 64, 128, R, 2.0f, 6.0f), NRF_OK);
    /* rays from (0,0,4) towards points on the plane z=0, from the centre outwards */
    float o[3 * R], d[3 * R], bg[3 * R];
    for (int i = 0; i < R; i++) {
        float x = 1.6f * i / (R - 1);
        float v[3] = {x, 0, -4}, n = sqrtf(x * x + 16);
        o[3 * i] = 0, o[3 * i + 1] = 0, o[3 * i + 2] = 4;
        for (int k = 0; k < 3; k++) d[3 * i + k] = v[k] / n, bg[3 * i + k] = 1.0f;
    }
    nrf_hier_forward(&h, NULL, NULL, R, o, d, bg, 0, 0, NULL);
    for (int i = 0; i < R; i++) {
        /* closed-form ray-sphere intersection: |o + t d|^2 = 1 */
        double b = 0, cc = 16 - 1;
        for (int k = 0; k < 3; k++) b += o[3 * i + k] * d[3 * i + k];
        double disc = b * b - cc;
        if (disc > 0.02) { /* clearly hits: opaque, depth at the first hit */
            double t_hit = -b - sqrt(disc);
            assert_float_equal(h.opacity[i], 1.0, 1e-3);
            /* the coarse pass localises the surface to its bin (width 4/64); fine samples
             * refine within it, so the error is bounded by about half a coarse bin */
            assert_float_equal(h.depth[i], t_hit, 0.045);
            assert_float_equal(h.rgb_f[3 * i], 0.8, 1e-3);
        } else if (disc < -0.02) { /* clearly misses: background */
            assert_float_equal(h.opacity[i], 0.0, 1e-6);
            assert_float_equal(h.rgb_f[3 * i + 2], 1.0, 1e-6);
        }
    }
    nrf_hier_free(&h);
    free(c);
    free(fi);
}

static void test_camera_ray(void **state) {
    (void)state;
    nrf_camera cam;
    float eye[3] = {0, -4, 0}, tgt[3] = {0, 0, 0}, up[3] = {0, 0, 1};
    nrf_camera_look_at(&cam, eye, tgt, up);
    cam.fx = cam.fy = 100;
    cam.cx = 50, cam.cy = 50;
    cam.w = cam.h = 100;
    float o[3], d[3];
    nrf_camera_ray(&cam, 50, 50, o, d);
    assert_float_equal(d[0], 0, 1e-6);
    assert_float_equal(d[1], 1, 1e-6);
    assert_float_equal(d[2], 0, 1e-6);
    /* top-left corner: +y of the image is down, camera +y is world +z here */
    nrf_camera_ray(&cam, 0, 0, o, d);
    double n = sqrt(0.25 + 0.25 + 1);
    assert_float_equal(d[0], -0.5 / n, 1e-6);
    assert_float_equal(d[2], 0.5 / n, 1e-6);
    double m[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    assert_int_equal(nrf_check_rigid(m, 1e-4), NRF_OK);
    m[0] = 2;
    assert_int_not_equal(nrf_check_rigid(m, 1e-4), NRF_OK);
    m[0] = -1;
    assert_int_not_equal(nrf_check_rigid(m, 1e-4), NRF_OK);
}

/* A vanilla model with NDC rays (forward-facing captures) draws its samples over [0, 1] of NDC
 * depth along every ray, z_ndc from -1 (the near plane) to +1 (infinity), as the LLFF protocol
 * does, whatever the stored ray range (1e-4 .. 8). The model's geometry (fine) field is wrapped
 * to record the z of every sample it is given. */
static const nrf_field_ops *g_inner_ops;
static float g_zmin, g_zmax;
static void rec_forward(nrf_field *f, const float *p, int n, const float *x, const float *d,
                        float *sigma, float *rgb) {
    for (int i = 0; i < n; i++)
        g_zmin = fminf(g_zmin, x[3 * i + 2]), g_zmax = fmaxf(g_zmax, x[3 * i + 2]);
    g_inner_ops->forward(f, p, n, x, d, sigma, rgb);
}

static void test_ndc_sample_range(void **state) {
    (void)state;
    nrf_config cfg;
    nrf_config_default(&cfg, "vanilla");
    cfg.width = 16, cfg.depth = 2, cfg.n_coarse = 32, cfg.n_fine = 32;
    cfg.ndc = 1, cfg.ndc_w = 40, cfg.ndc_h = 30, cfg.ndc_f = 35;
    nrf_model m;
    enum { R = 48 };
    assert_int_equal(nrf_model_create(&m, &cfg, NRF_GEOM(1e-4f, 8.0f, NULL, R, 0), 0), NRF_OK);
    nrf_model_init_params(&m, 1);
    const float *params;
    nrf_field *fine = nrf_model_geometry_field(&m, &params);
    static nrf_field_ops rec;
    g_inner_ops = fine->ops;
    rec = *fine->ops;
    rec.forward = rec_forward;
    fine->ops = &rec;
    /* rays of an 8 x 6 camera at the origin looking down -z (the NDC training camera's frame),
     * over the whole image */
    float o[3 * R], d[3 * R], rgb[3 * R], bg[3] = {1, 1, 1};
    for (int i = 0; i < R; i++) {
        float x = ((i % 8) + 0.5f) * 5.0f - 20.0f, y = 15.0f - ((i / 8) + 0.5f) * 5.0f;
        float v[3] = {x / 35.0f, y / 35.0f, -1.0f};
        float n = sqrtf(v[0] * v[0] + v[1] * v[1] + 1.0f);
        for (int k = 0; k < 3; k++) o[3 * i + k] = 0, d[3 * i + k] = v[k] / n;
    }
    g_zmin = 1e30f, g_zmax = -1e30f;
    assert_int_equal(nrf_model_render(&m, R, o, d, bg, rgb, NULL, NULL), NRF_OK);
    /* the fine pass sees the coarse bin centres too: the first at z = -1 + 1/32, the last at
     * 1 - 1/32; nothing beyond z = +1 */
    assert_true(g_zmin >= -1.0f - 1e-4f && g_zmin <= -1.0f + 1.0f / 32 + 1e-3f);
    assert_true(g_zmax <= 1.0f + 1e-4f && g_zmax >= 1.0f - 1.0f / 32 - 1e-3f);
    fine->ops = g_inner_ops;
    nrf_model_free(&m);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_constant_slab), cmocka_unit_test(test_transmittance_closed_form),
        cmocka_unit_test(test_pdf_sampler),   cmocka_unit_test(test_hier_sphere),
        cmocka_unit_test(test_camera_ray),    cmocka_unit_test(test_ndc_sample_range),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
