/* The 2D inpainters on analytic images with a known fill: the harmonic fill reproduces a linear
 * ramp (and an inverse-depth plane) exactly; the patch inpainter continues a stripe pattern
 * across a hole (it copies whole patches of the pattern) and stays close on a smooth gradient. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "inpaint/inpaint.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define W 96
#define H 80

/* A disk hole of radius rad at (cx, cy). */
static uint8_t *disk(int cx, int cy, int rad) {
    uint8_t *m = calloc(W * H, 1);
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++)
            m[y * W + x] = (x - cx) * (x - cx) + (y - cy) * (y - cy) <= rad * rad;
    return m;
}

static double ramp(int x, int y, int ch) {
    return 0.2 + 0.004 * x + 0.003 * y + 0.1 * ch;
}

/* period-8 vertical stripes, two channels in antiphase */
static double stripes(int x, int y, int ch) {
    (void)y;
    double v = (x / 4) % 2 ? 0.8 : 0.2;
    return ch ? 1.0 - v : v;
}

/* Fills img from f, poisons the hole, inpaints, returns the RMS error inside the hole. */
static double run(double (*f)(int, int, int), const uint8_t *hole, int c, int patch) {
    float *img = malloc(sizeof(float) * W * H * c);
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++)
            for (int ch = 0; ch < c; ch++)
                img[(y * W + x) * c + ch] = hole[y * W + x] ? 5.0f : (float)f(x, y, ch);
    nrf_status st;
    if (patch) {
        nrf_inpaint_opts o;
        nrf_inpaint_opts_default(&o);
        o.coarse_side = 20;
        st = nrf_inpaint_patch(img, hole, W, H, c, &o);
    } else {
        st = nrf_inpaint_smooth(img, hole, W, H, c);
    }
    assert_int_equal(st, NRF_OK);
    double se = 0, outside = 0;
    size_t n = 0;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++)
            for (int ch = 0; ch < c; ch++) {
                double e = img[(y * W + x) * c + ch] - f(x, y, ch);
                if (hole[y * W + x])
                    se += e * e, n++;
                else
                    outside += fabs(e) > 1e-6;
            }
    assert_true(outside == 0); /* known pixels untouched */
    free(img);
    return sqrt(se / (double)n);
}

static void test_smooth_ramp_exact(void **state) {
    (void)state;
    uint8_t *hole = disk(40, 35, 18);
    double e = run(ramp, hole, 3, 0);
    fprintf(stderr, "harmonic fill of a ramp: RMS %.2e inside the hole\n", e);
    assert_true(e < 1e-4); /* 2026-12-18: about 1e-6 */
    free(hole);
}

static void test_smooth_inverse_depth_plane(void **state) {
    (void)state;
    /* z of a tilted plane seen by a pinhole: 1/z is affine in the pixel coordinates */
    uint8_t *hole = disk(50, 40, 20);
    float *inv = malloc(sizeof(float) * W * H);
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            double z = 1.0 / (0.25 + 0.001 * x + 0.002 * y);
            inv[y * W + x] = hole[y * W + x] ? 0.0f : (float)(1.0 / z);
        }
    assert_int_equal(nrf_inpaint_smooth(inv, hole, W, H, 1), NRF_OK);
    double worst = 0;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            double z = 1.0 / (0.25 + 0.001 * x + 0.002 * y), e = fabs(1.0 / inv[y * W + x] - z);
            if (e / z > worst) worst = e / z;
        }
    fprintf(stderr, "plane depth through inverse depth: worst relative error %.2e\n", worst);
    assert_true(worst < 1e-4);
    free(inv);
    free(hole);
}

static void test_patch_stripes(void **state) {
    (void)state;
    uint8_t *hole = disk(48, 40, 12);
    double e_patch = run(stripes, hole, 2, 1), e_smooth = run(stripes, hole, 2, 0);
    fprintf(stderr, "stripes (contrast 0.6): RMS in the hole %.2e patch, %.4f harmonic\n", e_patch,
            e_smooth);
    /* 2026-12-18: figures printed above; the harmonic fill blurs the stripes to grey (~0.3) */
    assert_true(e_patch < 0.1);
    assert_true(e_patch < 0.5 * e_smooth);
    free(hole);
}

static void test_patch_gradient(void **state) {
    (void)state;
    uint8_t *hole = disk(44, 38, 14);
    double e = run(ramp, hole, 3, 1);
    fprintf(stderr, "patch fill of a ramp: RMS %.2e inside the hole\n", e);
    assert_true(e < 0.05); /* a ramp step is 0.004 per pixel: copies of nearby patches */
    free(hole);
}

static void test_bad_input(void **state) {
    (void)state;
    float img[16] = {0};
    uint8_t all[16];
    memset(all, 1, sizeof all);
    assert_int_not_equal(nrf_inpaint_smooth(img, all, 4, 4, 1), NRF_OK);
    assert_int_not_equal(nrf_inpaint_patch(img, all, 4, 4, 1, NULL), NRF_OK);
    assert_int_not_equal(nrf_inpaint_patch(img, all, 4, 4, 5, NULL), NRF_OK);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_smooth_ramp_exact), cmocka_unit_test(test_smooth_inverse_depth_plane),
        cmocka_unit_test(test_patch_stripes),     cmocka_unit_test(test_patch_gradient),
        cmocka_unit_test(test_bad_input),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
