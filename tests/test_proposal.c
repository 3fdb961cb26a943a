/* The proposal sampler (render/proposal.c) against a dense reference on an analytic unbounded
 * scene: a dense ball near the camera and solid space 60 units away, in contracted space. With
 * proposal "networks" that know the true density, 256 -> 96 -> 48 samples per ray must give the
 * colour and opacity of a quadrature with 200,000 samples per ray, and the depth to within the
 * first level's interval at that depth. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "field/field.h"
#include "render/proposal.h"
#include "render/volume.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    nrf_field base;
} scene_field;

/* A dense ball of radius 0.5 at the origin and, behind everything, solid space beyond z = -60. */
static float scene_sigma(const float *x) {
    float r = sqrtf(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    float ball = r < 0.5f ? 40.0f : 0.0f;
    float wall = x[2] < -60.0f ? 5.0f : 0.0f;
    return ball + wall;
}

static void scene_color(const float *x, float *c) {
    if (x[2] < -30.0f) {
        c[0] = 0.1f, c[1] = 0.7f, c[2] = 0.2f;
    } else {
        c[0] = 0.9f, c[1] = 0.5f + 0.4f * x[0], c[2] = 0.1f;
    }
}

static void sf_destroy(nrf_field *f) {
    free(f);
}
static nrf_status sf_reserve(nrf_field *f, int n) {
    (void)f, (void)n;
    return NRF_OK;
}
static void sf_init(nrf_field *f, float *p, nrf_rng *r) {
    (void)f, (void)p, (void)r;
}
static void sf_forward(nrf_field *f, const float *p, int n, const float *x, const float *d,
                       float *sigma, float *rgb) {
    (void)f, (void)p, (void)d;
    for (int i = 0; i < n; i++) {
        sigma[i] = scene_sigma(x + 3 * i);
        if (rgb) scene_color(x + 3 * i, rgb + 3 * i);
    }
}
static void sf_density(nrf_field *f, const float *p, int n, const float *x, float *sigma) {
    sf_forward(f, p, n, x, NULL, sigma, NULL);
}
static void sf_backward(nrf_field *f, const float *p, float *dp, int n, const float *ds,
                        const float *dc) {
    (void)f, (void)p, (void)dp, (void)n, (void)ds, (void)dc;
}
static const nrf_field_ops sf_ops = {"scene",    sf_destroy,  sf_reserve, sf_init,
                                     sf_forward, sf_backward, sf_density};

/* Dense reference: M samples even in the sampler's s, composited. */
static void dense(const nrf_proposal *p, const float *o, const float *d, const float bg[3],
                  float *rgb, float *opacity, float *depth) {
    enum { M = 200000 };
    double T = 1, c[3] = {0, 0, 0}, dep = 0;
    float ta = nrf_proposal_t_of_s(p, 0.0f);
    for (int i = 0; i < M; i++) {
        float tb = nrf_proposal_t_of_s(p, (float)(i + 1) / M);
        float tm = 0.5f * (ta + tb), x[3], col[3];
        for (int k = 0; k < 3; k++) x[k] = o[k] + tm * d[k];
        double a = 1 - exp(-(double)scene_sigma(x) * (tb - ta));
        scene_color(x, col);
        for (int k = 0; k < 3; k++) c[k] += T * a * col[k];
        dep += T * a * tm;
        T *= 1 - a;
        ta = tb;
    }
    for (int k = 0; k < 3; k++) rgb[k] = (float)(c[k] + T * bg[k]);
    *opacity = (float)(1 - T);
    *depth = (float)dep;
}

static void test_proposal_matches_dense(void **state) {
    (void)state;
    enum { R = 24 };
    scene_field *f = calloc(1, sizeof *f), *p0 = calloc(1, sizeof *p0), *p1 = calloc(1, sizeof *p1);
    f->base.ops = p0->base.ops = p1->base.ops = &sf_ops;
    nrf_field *props[2] = {&p0->base, &p1->base};
    int ns[3] = {256, 96, 48};
    nrf_proposal ps;
    const float aabb[6] = {-1, -1, -1, 1, 1, 1};
    assert_int_equal(nrf_proposal_init(&ps, &f->base, props, 2, ns, 0.05f, 200.0f, 1, aabb, R),
                     NRF_OK);
    /* rays from (0, 0, 3) fanning out: some hit the ball, the rest the wall far behind */
    float o[3 * R], d[3 * R], bg[3 * R];
    for (int r = 0; r < R; r++) {
        float x = -0.9f + 1.8f * r / (R - 1), y = 0.13f;
        float v[3] = {x, y, -3.0f}, nv = sqrtf(x * x + y * y + 9.0f);
        o[3 * r] = 0, o[3 * r + 1] = 0, o[3 * r + 2] = 3.0f;
        for (int k = 0; k < 3; k++) d[3 * r + k] = v[k] / nv, bg[3 * r + k] = 1.0f;
    }
    const float *PP[2] = {NULL, NULL};
    nrf_proposal_forward(&ps, NULL, PP, R, o, d, bg, 0, 0);
    int ball = 0, wall = 0;
    double worst = 0, worst_depth = 0;
    for (int r = 0; r < R; r++) {
        float c[3], op, dep;
        dense(&ps, o + 3 * r, d + 3 * r, bg + 3 * r, c, &op, &dep);
        for (int k = 0; k < 3; k++) {
            double e = fabs(c[k] - ps.rgb[3 * r + k]);
            if (e > worst) worst = e;
            assert_true(e < 0.02);
        }
        assert_float_equal(ps.opacity[r], op, 0.01);
        /* the first level sees densities at its midpoints only, so a surface is found to within
         * about its intervals there (grazing rays, whose chord through the ball is short, by up
         * to three): the depth bound */
        float s0 = nrf_proposal_s_of_t(&ps, dep);
        float w0 = nrf_proposal_t_of_s(&ps, s0 + 3.0f / ns[0]) - dep;
        double de = fabs(ps.depth[r] - dep) / w0;
        if (de > worst_depth) worst_depth = de;
        assert_true(de <= 1.0);
        if (dep < 5) ball++;
        if (dep > 50) wall++;
    }
    fprintf(stderr,
            "proposal vs dense: worst colour error %.4f, worst depth error %.2f of the bound, over "
            "%d rays (%d ball, %d wall)\n",
            worst, worst_depth, R, ball, wall);
    assert_true(ball >= 4 && wall >= 4); /* both surfaces were seen */
    /* inference that skips empty cells and samples outside the previous level's weights gives
     * the same picture */
    float ref[3 * R];
    memcpy(ref, ps.rgb, sizeof ref);
    assert_int_equal(nrf_proposal_build_occupancy(&ps, NULL, 64, 0.01f), NRF_OK);
    nrf_proposal_render(&ps, NULL, PP, R, o, d, bg);
    double worst_r = 0;
    for (int i = 0; i < 3 * R; i++) {
        double e = fabs(ps.rgb[i] - ref[i]);
        if (e > worst_r) worst_r = e;
    }
    fprintf(stderr, "render with skipping vs without: worst colour difference %.2g\n", worst_r);
    assert_true(worst_r < 2e-3);
    /* training mode: stratified, still close; the interlevel loss of true proposals is small */
    nrf_proposal_forward(&ps, NULL, PP, R, o, d, bg, 1, 42);
    float grad[3 * R];
    memset(grad, 0, sizeof grad);
    nrf_proposal_backward(&ps, NULL, PP, NULL, (float *const[2]){NULL, NULL}, grad, 0.002f, 1.0f);
    fprintf(stderr, "interlevel %.3g, distortion %.3g\n", ps.loss_inter, ps.loss_dist);
    assert_true(ps.loss_inter < 1e-3);
    nrf_proposal_free(&ps);
    nrf_field_destroy(&f->base);
    nrf_field_destroy(&p0->base);
    nrf_field_destroy(&p1->base);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_proposal_matches_dense),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
