#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/rng.h"
#include "eval/metrics.h"

#include <math.h>
#include <stdlib.h>

static float *alloc_img(int w, int h) {
    float *p = malloc(sizeof(float) * (size_t)w * (size_t)h * 3);
    assert_non_null(p);
    return p;
}

static float *random_img(int w, int h, uint64_t seed) {
    float *p = alloc_img(w, h);
    nrf_rng r;
    nrf_rng_init(&r, seed, 1);
    for (int i = 0; i < w * h * 3; i++) p[i] = nrf_rng_f32(&r);
    return p;
}

/* A smooth image (so SSIM is meaningful) plus optional Gaussian noise, clamped to [0,1]. */
static float *smooth_img(int w, int h, double noise, uint64_t seed) {
    float *p = alloc_img(w, h);
    nrf_rng r;
    nrf_rng_init(&r, seed, 7);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            for (int c = 0; c < 3; c++) {
                double v = 0.5 + 0.3 * sin(0.21 * x + 0.9 * c) * cos(0.17 * y - 0.4 * c);
                v += noise * nrf_rng_normal(&r);
                if (v < 0) v = 0;
                if (v > 1) v = 1;
                p[((size_t)y * w + x) * 3 + c] = (float)v;
            }
    return p;
}

/* Direct (non-separable) SSIM with a k x k window, in double: the reference. */
static double naive_ssim(const float *a, const float *b, int w, int h, int k) {
    double g[32], gs = 0;
    for (int t = 0; t < k; t++) {
        double u = (t - (k - 1) / 2) / 1.5;
        g[t] = exp(-0.5 * u * u);
        gs += g[t];
    }
    for (int t = 0; t < k; t++) g[t] /= gs;
    const double c1 = 0.01 * 0.01, c2 = 0.03 * 0.03;
    double total = 0;
    int count = 0;
    for (int c = 0; c < 3; c++)
        for (int y = 0; y + k <= h; y++)
            for (int x = 0; x + k <= w; x++) {
                double mx = 0, my = 0, mxx = 0, myy = 0, mxy = 0;
                for (int i = 0; i < k; i++)
                    for (int j = 0; j < k; j++) {
                        double wt = g[i] * g[j];
                        double va = a[((size_t)(y + i) * w + x + j) * 3 + c];
                        double vb = b[((size_t)(y + i) * w + x + j) * 3 + c];
                        mx += wt * va;
                        my += wt * vb;
                        mxx += wt * va * va;
                        myy += wt * vb * vb;
                        mxy += wt * va * vb;
                    }
                double s00 = fmax(0, mxx - mx * mx), s11 = fmax(0, myy - my * my);
                double s01 = mxy - mx * my, lim = sqrt(s00 * s11);
                if (fabs(s01) > lim) s01 = s01 < 0 ? -lim : lim;
                total += (2 * mx * my + c1) * (2 * s01 + c2) /
                         ((mx * mx + my * my + c1) * (s00 + s11 + c2));
                count++;
            }
    return total / count;
}

static void test_psnr_known_mse(void **state) {
    (void)state;
    int w = 13, h = 7;
    float *a = alloc_img(w, h), *b = alloc_img(w, h);
    /* Offset 0.125 is exact in float: MSE = 1/64 exactly. */
    for (int i = 0; i < w * h * 3; i++) {
        a[i] = 0.25f + 0.5f * (float)(i % 2);
        b[i] = a[i] - 0.125f;
    }
    assert_true(nrf_mse(a, b, w, h) == 1.0 / 64.0);
    assert_true(fabs(nrf_psnr(a, b, w, h) - 10.0 * log10(64.0)) < 1e-12);
    /* Offset 0.1 -> 20 dB (0.1 is not exact in float, hence the tolerance). */
    for (int i = 0; i < w * h * 3; i++) {
        a[i] = 0.5f;
        b[i] = 0.6f;
    }
    assert_true(fabs(nrf_psnr(a, b, w, h) - 20.0) < 1e-5);
    /* Mixed signs of the error. */
    for (int i = 0; i < w * h * 3; i++) b[i] = a[i] + ((i % 3) ? 0.25f : -0.25f);
    assert_true(fabs(nrf_psnr(a, b, w, h) - 10.0 * log10(16.0)) < 1e-12);
    /* Identical images: documented cap. */
    assert_true(nrf_psnr(a, a, w, h) == NRF_PSNR_MAX);
    assert_true(nrf_mse(a, a, w, h) == 0.0);
    free(a);
    free(b);
}

static void test_ssim_identity(void **state) {
    (void)state;
    float *a = random_img(40, 30, 1);
    assert_true(fabs(nrf_ssim(a, a, 40, 30) - 1.0) < 1e-12);
    float *s = smooth_img(64, 48, 0, 2);
    assert_true(fabs(nrf_ssim(s, s, 64, 48) - 1.0) < 1e-12);
    free(a);
    free(s);
}

static void test_ssim_decreases_with_noise(void **state) {
    (void)state;
    int w = 64, h = 48;
    float *clean = smooth_img(w, h, 0, 3);
    double noise[] = {0.005, 0.02, 0.05, 0.1, 0.2};
    double prev = 1.0;
    for (size_t i = 0; i < sizeof noise / sizeof noise[0]; i++) {
        float *n = smooth_img(w, h, noise[i], 4);
        double s = nrf_ssim(clean, n, w, h);
        assert_true(s < prev);
        assert_true(s > -1.0 && s <= 1.0);
        prev = s;
        free(n);
    }
    assert_true(prev < 0.9);
    free(clean);
}

static void test_ssim_constant_closed_form(void **state) {
    (void)state;
    int w = 20, h = 16;
    float *a = alloc_img(w, h), *b = alloc_img(w, h);
    const float pairs[][2] = {{0.5f, 0.6f}, {0.2f, 0.9f}, {0.0f, 1.0f}, {0.75f, 0.75f}};
    for (size_t p = 0; p < sizeof pairs / sizeof pairs[0]; p++) {
        for (int i = 0; i < w * h * 3; i++) {
            a[i] = pairs[p][0];
            b[i] = pairs[p][1];
        }
        double ma = pairs[p][0], mb = pairs[p][1], c1 = 1e-4;
        double expect = (2 * ma * mb + c1) / (ma * ma + mb * mb + c1);
        assert_true(fabs(nrf_ssim(a, b, w, h) - expect) < 1e-12);
    }
    free(a);
    free(b);
}

static void test_ssim_matches_naive(void **state) {
    (void)state;
    /* Random and noisy-smooth images, including sizes below the 11-pixel window. */
    const int sizes[][2] = {{23, 17}, {11, 11}, {12, 30}, {9, 14}, {14, 6}, {5, 5}, {1, 8}, {2, 2}};
    for (size_t s = 0; s < sizeof sizes / sizeof sizes[0]; s++) {
        int w = sizes[s][0], h = sizes[s][1];
        float *a = random_img(w, h, 10 + s), *b = random_img(w, h, 100 + s);
        int k = nrf_ssim_window(w, h);
        assert_true(k % 2 == 1 && k <= 11 && k <= w && k <= h);
        double got = nrf_ssim(a, b, w, h), ref = naive_ssim(a, b, w, h, k);
        assert_true(fabs(got - ref) < 1e-9);
        free(a);
        free(b);
    }
    float *a = smooth_img(31, 27, 0.05, 5), *b = smooth_img(31, 27, 0.1, 6);
    assert_true(fabs(nrf_ssim(a, b, 31, 27) - naive_ssim(a, b, 31, 27, 11)) < 1e-9);
    free(a);
    free(b);
}

static void test_ssim_window_sizes(void **state) {
    (void)state;
    assert_int_equal(nrf_ssim_window(800, 800), 11);
    assert_int_equal(nrf_ssim_window(11, 400), 11);
    assert_int_equal(nrf_ssim_window(10, 400), 9);
    assert_int_equal(nrf_ssim_window(400, 8), 7);
    assert_int_equal(nrf_ssim_window(2, 2), 1);
    assert_int_equal(nrf_ssim_window(1, 1), 1);
}

static void test_symmetry(void **state) {
    (void)state;
    int w = 37, h = 29;
    float *a = smooth_img(w, h, 0.03, 8), *b = random_img(w, h, 9);
    assert_true(nrf_ssim(a, b, w, h) == nrf_ssim(b, a, w, h));
    assert_true(nrf_psnr(a, b, w, h) == nrf_psnr(b, a, w, h));
    assert_true(nrf_mse(a, b, w, h) == nrf_mse(b, a, w, h));
    free(a);
    free(b);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_psnr_known_mse),
        cmocka_unit_test(test_ssim_identity),
        cmocka_unit_test(test_ssim_decreases_with_noise),
        cmocka_unit_test(test_ssim_constant_closed_form),
        cmocka_unit_test(test_ssim_matches_naive),
        cmocka_unit_test(test_ssim_window_sizes),
        cmocka_unit_test(test_symmetry),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
