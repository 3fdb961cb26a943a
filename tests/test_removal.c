/* Object removal: depth maps in (16-bit PNG and .npy, round trip through the loaders, hostile
 * files refused with one line naming them), the masked-region metrics against a direct
 * computation, the masked pixels filled from the other frames' depth against the scene without
 * the object, and the removal scene end to end (the full method against a masked NeRF inside
 * the masks of the test views). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/log.h"
#include "core/rng.h"
#include "eval/metrics.h"
#include "io/image.h"
#include "scene/extras.h"
#include "scene/load.h"
#include "scene/synth.h"
#include "train/removal.h"

#include <cjson/cJSON.h>
#include <ftw.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* the end-to-end case's floor outside the masks: well under what 400 steps give (a 30-step
 * run at 48x48 already gives 14 dB) */
#define OUTSIDE_FLOOR 25.8 /* measured 26.80 and 26.82 dB on 2026-12-24 */

static char g_dir[256];

static int rm_cb(const char *path, const struct stat *sb, int flag, struct FTW *ftw) {
    (void)sb, (void)flag, (void)ftw;
    return remove(path);
}

static int setup(void **state) {
    (void)state;
    snprintf(g_dir, sizeof g_dir, "/tmp/nrf_test_removal_XXXXXX");
    return mkdtemp(g_dir) ? 0 : -1;
}

static int teardown(void **state) {
    (void)state;
    nftw(g_dir, rm_cb, 16, FTW_DEPTH | FTW_PHYS);
    return 0;
}

static void path_in(char *out, size_t cap, const char *name) {
    snprintf(out, cap, "%s/%s", g_dir, name);
}

static void write_text(const char *path, const char *text) {
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    fputs(text, f);
    fclose(f);
}

/* A float32 .npy of shape (h, w) (or (h, w, 1) with three). */
static void write_npy(const char *path, const float *v, int w, int h, int three) {
    char hdr[128];
    int n =
        snprintf(hdr, sizeof hdr, "{'descr': '<f4', 'fortran_order': False, 'shape': (%d, %d%s), }",
                 h, w, three ? ", 1" : "");
    int total = 10 + n + 1, pad = (64 - total % 64) % 64;
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    unsigned char magic[10] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, 0, 0};
    uint16_t hl = (uint16_t)(n + pad + 1);
    magic[8] = (unsigned char)(hl & 0xff), magic[9] = (unsigned char)(hl >> 8);
    fwrite(magic, 1, 10, f);
    fwrite(hdr, 1, (size_t)n, f);
    for (int i = 0; i < pad; i++) fputc(' ', f);
    fputc('\n', f);
    fwrite(v, sizeof(float), (size_t)w * h, f);
    fclose(f);
}

static nrf_camera test_camera(int w, int h) {
    nrf_camera c;
    memset(&c, 0, sizeof c);
    c.c2w[0] = c.c2w[5] = c.c2w[10] = 1;
    c.fx = c.fy = 0.8f * w;
    c.cx = 0.5f * w, c.cy = 0.5f * h;
    c.w = w, c.h = h;
    return c;
}

/* z-depth in, ray distance out: t = z unit scale |(x, y, 1)|, exactly, for both file kinds;
 * a file twice the view's size is block-averaged over its valid values. */
static void test_depth_roundtrip(void **state) {
    (void)state;
    const int w = 12, h = 8;
    nrf_camera cam = test_camera(w, h);
    uint16_t *u = malloc(sizeof(uint16_t) * 4 * w * h);
    float *z = malloc(sizeof(float) * w * h), *t = malloc(sizeof(float) * w * h);
    for (int i = 0; i < w * h; i++) u[i] = (uint16_t)(1000 + 37 * i), z[i] = 0.5f + 0.01f * i;
    u[5] = 0; /* no depth */
    char png[512], npy[512];
    path_in(png, sizeof png, "d.png");
    path_in(npy, sizeof npy, "d.npy");
    assert_int_equal(nrf_image_write_png16(png, u, w, h, 1), NRF_OK);
    write_npy(npy, z, w, h, 0);
    assert_int_equal(nrf_depth_read(png, 1e-3, &cam, 2.0, t), NRF_OK);
    double worst = 0;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            int i = y * w + x;
            double want =
                u[i] ? u[i] * 1e-3 * 2.0 * nrf_camera_ray_len(&cam, x + 0.5f, y + 0.5f) : 0.0;
            worst = fmax(worst, fabs(t[i] - want));
        }
    assert_true(worst < 1e-5);
    assert_int_equal(nrf_depth_read(npy, 1.0, &cam, 1.0, t), NRF_OK);
    for (int i = 0; i < w * h; i++) {
        double want = z[i] * nrf_camera_ray_len(&cam, i % w + 0.5f, i / w + 0.5f);
        assert_true(fabs(t[i] - want) < 1e-5);
    }
    /* a 2x file: each view pixel is the mean of its 2x2 block's valid values */
    for (int y = 0; y < 2 * h; y++)
        for (int x = 0; x < 2 * w; x++) u[y * 2 * w + x] = (uint16_t)(2000 + (x % 2) * 100);
    u[0] = 0; /* one of four missing: the mean of the other three */
    assert_int_equal(nrf_image_write_png16(png, u, 2 * w, 2 * h, 1), NRF_OK);
    assert_int_equal(nrf_depth_read(png, 1e-3, &cam, 1.0, t), NRF_OK);
    float l0 = nrf_camera_ray_len(&cam, 0.5f, 0.5f), l1 = nrf_camera_ray_len(&cam, 1.5f, 0.5f);
    assert_true(fabs(t[0] - (2100 + 2000 + 2100) / 3.0 * 1e-3 * l0) < 1e-5);
    assert_true(fabs(t[1] - 2.05 * l1) < 1e-5);
    free(u);
    free(z);
    free(t);
}

/* Hostile depth files: each refused with an error naming the file. */
static void test_depth_hostile(void **state) {
    (void)state;
    const int w = 8, h = 6;
    nrf_camera cam = test_camera(w, h);
    float t[48];
    char p[512];
    uint16_t u[4 * 48] = {0};
    struct {
        const char *name, *why;
    } cases[] = {{"wrong_size.png", "depth map is"},
                 {"rgb.png", "greyscale"},
                 {"text.png", "not a PNG"},
                 {"trunc.png", "corrupt PNG"},
                 {"cube.npy", "shape"},
                 {"missing.png", "cannot open"}};
    path_in(p, sizeof p, "wrong_size.png");
    assert_int_equal(nrf_image_write_png16(p, u, w + 3, h, 1), NRF_OK);
    path_in(p, sizeof p, "rgb.png");
    nrf_image rgb;
    assert_int_equal(nrf_image_alloc(&rgb, w, h, 3), NRF_OK);
    memset(rgb.data, 7, (size_t)w * h * 3);
    assert_int_equal(nrf_image_write_png(p, &rgb), NRF_OK);
    nrf_image_free(&rgb);
    path_in(p, sizeof p, "text.png");
    write_text(p, "this is not an image");
    path_in(p, sizeof p, "trunc.png");
    assert_int_equal(nrf_image_write_png16(p, u, w, h, 1), NRF_OK);
    assert_int_equal(truncate(p, 60), 0);
    path_in(p, sizeof p, "cube.npy");
    float v[3 * 48] = {0};
    write_npy(p, v, w, h, 0);
    { /* rewrite the shape as (h, w, 3) with the matching payload */
        char hdr[128];
        int n = snprintf(hdr, sizeof hdr,
                         "{'descr': '<f4', 'fortran_order': False, 'shape': (%d, %d, 3), }", h, w);
        int pad = (64 - (10 + n + 1) % 64) % 64;
        FILE *f = fopen(p, "wb");
        unsigned char magic[10] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, 0, 0};
        magic[8] = (unsigned char)((n + pad + 1) & 0xff);
        fwrite(magic, 1, 10, f);
        fwrite(hdr, 1, (size_t)n, f);
        for (int i = 0; i < pad; i++) fputc(' ', f);
        fputc('\n', f);
        fwrite(v, sizeof(float), 3 * 48, f);
        fclose(f);
    }
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++) {
        path_in(p, sizeof p, cases[i].name);
        nrf_status st = nrf_depth_read(p, 1e-3, &cam, 1.0, t);
        fprintf(stderr, "%s: %s\n", cases[i].name, nrf_last_error());
        assert_int_not_equal(st, NRF_OK);
        assert_non_null(strstr(nrf_last_error(), cases[i].name));
        assert_non_null(strstr(nrf_last_error(), cases[i].why));
    }
}

/* A Blender-style dataset whose frames name depth maps: loaded, converted; a bad
 * depth_unit_scale_factor or a missing file is one line naming the file. */
static void test_depth_in_transforms(void **state) {
    (void)state;
    char dir[512], p[600];
    path_in(dir, sizeof dir, "scene");
    assert_int_equal(nrf_mkdirs(dir), NRF_OK);
    nrf_image im;
    assert_int_equal(nrf_image_alloc(&im, 16, 16, 4), NRF_OK);
    memset(im.data, 200, 16 * 16 * 4);
    snprintf(p, sizeof p, "%s/a.png", dir);
    assert_int_equal(nrf_image_write_png(p, &im), NRF_OK);
    nrf_image_free(&im);
    uint16_t u[256];
    for (int i = 0; i < 256; i++) u[i] = 3000;
    snprintf(p, sizeof p, "%s/a_depth.png", dir);
    assert_int_equal(nrf_image_write_png16(p, u, 16, 16, 1), NRF_OK);
    const char *frame = "\"frames\": [{\"file_path\": \"a.png\", \"depth_file_path\": "
                        "\"a_depth.png\", \"transform_matrix\": [[1,0,0,0],[0,1,0,0],[0,0,1,4],"
                        "[0,0,0,1]]}]}";
    char json[1024];
    snprintf(json, sizeof json, "{\"camera_angle_x\": 0.7, \"depth_unit_scale_factor\": 0.001, %s",
             frame);
    snprintf(p, sizeof p, "%s/transforms_train.json", dir);
    write_text(p, json);
    snprintf(p, sizeof p, "%s/transforms_test.json", dir);
    write_text(p, json);
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    nrf_dataset ds;
    assert_int_equal(nrf_dataset_load(&ds, dir, &lo), NRF_OK);
    assert_non_null(ds.depth);
    float want = 3.0f * nrf_camera_ray_len(&ds.cams[0], 3.5f, 9.5f);
    assert_true(fabsf(ds.depth[9 * 16 + 3] - want) < 1e-5f);
    nrf_dataset_free(&ds);
    /* bad unit */
    snprintf(json, sizeof json, "{\"camera_angle_x\": 0.7, \"depth_unit_scale_factor\": -1, %s",
             frame);
    snprintf(p, sizeof p, "%s/transforms_train.json", dir);
    write_text(p, json);
    assert_int_not_equal(nrf_dataset_load(&ds, dir, &lo), NRF_OK);
    fprintf(stderr, "bad unit: %s\n", nrf_last_error());
    assert_non_null(strstr(nrf_last_error(), "transforms_train.json"));
    assert_non_null(strstr(nrf_last_error(), "depth_unit_scale_factor"));
    /* a depth file that is not there */
    snprintf(json, sizeof json,
             "{\"camera_angle_x\": 0.7, \"frames\": [{\"file_path\": \"a.png\", "
             "\"depth_file_path\": \"gone.png\", \"transform_matrix\": [[1,0,0,0],[0,1,0,0],"
             "[0,0,1,4],[0,0,0,1]]}]}");
    write_text(p, json);
    assert_int_not_equal(nrf_dataset_load(&ds, dir, &lo), NRF_OK);
    fprintf(stderr, "missing: %s\n", nrf_last_error());
    assert_non_null(strstr(nrf_last_error(), "gone.png"));
}

/* PSNR and SSIM inside a region against direct computations: PSNR from the selected pixels'
 * MSE, SSIM as the mean of a brute-force (non-separable) SSIM map over the selected centres. */
static void test_region_metrics(void **state) {
    (void)state;
    const int w = 23, h = 19;
    float a[23 * 19 * 3], b[23 * 19 * 3];
    uint8_t sel[23 * 19], all[23 * 19];
    nrf_rng rng;
    nrf_rng_init(&rng, 5, 1);
    for (int i = 0; i < w * h * 3; i++) {
        a[i] = nrf_rng_f32(&rng);
        b[i] = 0.7f * a[i] + 0.3f * nrf_rng_f32(&rng);
    }
    for (int i = 0; i < w * h; i++)
        sel[i] = (i % w - 11) * (i % w - 11) + (i / w - 9) * (i / w - 9) < 30, all[i] = 1;
    double se = 0;
    int cnt = 0;
    for (int i = 0; i < w * h; i++)
        if (sel[i])
            for (int c = 0; c < 3; c++)
                se += (a[3 * i + c] - b[3 * i + c]) * (double)(a[3 * i + c] - b[3 * i + c]), cnt++;
    double want_psnr = 10 * log10(cnt / se);
    assert_true(fabs(nrf_psnr_region(a, b, w, h, sel) - want_psnr) < 1e-9);
    assert_true(fabs(nrf_psnr_region(a, b, w, h, all) - nrf_psnr(a, b, w, h)) < 1e-9);
    assert_true(fabs(nrf_ssim_region(a, b, w, h, all) - nrf_ssim(a, b, w, h)) < 1e-12);
    /* brute force */
    const int k = 11, r = 5;
    double g[11], gs = 0;
    for (int t = 0; t < k; t++) g[t] = exp(-0.5 * ((t - r) / 1.5) * ((t - r) / 1.5)), gs += g[t];
    double total = 0;
    int n = 0;
    for (int c = 0; c < 3; c++)
        for (int y = r; y < h - r; y++)
            for (int x = r; x < w - r; x++) {
                if (!sel[y * w + x]) continue;
                double mx = 0, my = 0, mxx = 0, myy = 0, mxy = 0;
                for (int dy = -r; dy <= r; dy++)
                    for (int dx = -r; dx <= r; dx++) {
                        double wt = g[dy + r] * g[dx + r] / (gs * gs);
                        double va = a[3 * ((y + dy) * w + x + dx) + c],
                               vb = b[3 * ((y + dy) * w + x + dx) + c];
                        mx += wt * va, my += wt * vb, mxx += wt * va * va, myy += wt * vb * vb,
                            mxy += wt * va * vb;
                    }
                double s00 = fmax(0, mxx - mx * mx), s11 = fmax(0, myy - my * my),
                       s01 = mxy - mx * my;
                double c1 = 1e-4, c2 = 9e-4;
                total += (2 * mx * my + c1) * (2 * s01 + c2) /
                         ((mx * mx + my * my + c1) * (s00 + s11 + c2));
                n++;
            }
    double got = nrf_ssim_region(a, b, w, h, sel);
    fprintf(stderr, "region SSIM %.9f, brute force %.9f over %d positions\n", got, total / n, n);
    assert_true(fabs(got - total / n) < 1e-9);
    memset(sel, 0, sizeof sel);
    assert_true(isnan(nrf_psnr_region(a, b, w, h, sel)));
}

/* PSNR (composited on white) of the premultiplied RGBA a against b over the pixels sel marks. */
static double psnr_sel(const uint8_t *a, const uint8_t *b, const uint8_t *sel, size_t n) {
    double se = 0;
    size_t cnt = 0;
    for (size_t i = 0; i < n; i++) {
        if (!sel[i]) continue;
        for (int c = 0; c < 3; c++) {
            double x = (a[4 * i + c] + 255 - a[4 * i + 3]) / 255.0;
            double y = (b[4 * i + c] + 255 - b[4 * i + 3]) / 255.0;
            se += (x - y) * (x - y);
        }
        cnt += 3;
    }
    return cnt ? -10 * log10(se / (double)cnt) : NAN;
}

/* The masked pixels that other frames see (train/removal.c seen_fill), on the removal scene at
 * 64x64 with 24 training views: filled from the other frames' depth, they match the training
 * views rendered without the column far better than PatchMatch's fill of the same pixels, and the
 * cache gives them back as made. */
static void test_reprojection(void **state) {
    (void)state;
    char with[512], without[512], run[512];
    path_in(with, sizeof with, "rp_with");
    path_in(without, sizeof without, "rp_without");
    path_in(run, sizeof run, "rp_run");
    nrf_synth_opts so = nrf_test_synth_opts(64, 24, 0, 1);
    so.arc_deg = 100;
    so.extra_object = 1;
    assert_int_equal(nrf_test_synth_write(with, &so), 0);
    so.extra_object = 2;
    assert_int_equal(nrf_test_synth_write(without, &so), 0);
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = "train";
    nrf_dataset ds, truth;
    assert_int_equal(nrf_dataset_load(&ds, with, &lo), NRF_OK);
    assert_int_equal(nrf_dataset_load(&truth, without, &lo), NRF_OK);
    assert_int_equal(ds.n_pixels, truth.n_pixels);
    nrf_supervision sup;
    memset(&sup, 0, sizeof sup);
    sup.remove_masked = 1;
    sup.filter_rounds = -1;
    nrf_removal a, b, c;
    assert_int_equal(nrf_removal_init(&a, &ds, &sup, run), NRF_OK);
    assert_non_null(a.seen);
    size_t np = ds.n_pixels, nh = 0, ns = 0;
    for (size_t i = 0; i < np; i++) nh += a.hole[i] != 0, ns += a.seen[i] != 0;
    /* again from the cache: the same fill */
    assert_int_equal(nrf_removal_init(&c, &ds, &sup, run), NRF_OK);
    assert_memory_equal(a.seen, c.seen, np);
    assert_memory_equal(a.inp, c.inp, np * 4);
    nrf_removal_free(&c);
    sup.no_reproject = 1;
    char run2[600];
    snprintf(run2, sizeof run2, "%s_2d", run);
    assert_int_equal(nrf_removal_init(&b, &ds, &sup, run2), NRF_OK);
    assert_null(b.seen);
    double ps = psnr_sel(a.inp, truth.pixels, a.seen, np);
    double pb = psnr_sel(b.inp, truth.pixels, a.seen, np);
    fprintf(stderr,
            "reprojection: %.1f%% of the %zu masked pixels seen by other frames; there %.2f dB "
            "against the scene without the column (PatchMatch alone %.2f dB)\n",
            100.0 * (double)ns / (double)nh, nh, ps, pb);
    assert_true(ns * 100 > nh * 52); /* measured 57.7% of the 6106 masked pixels on 2026-12-24 */
    assert_true(ps > 20.2);          /* measured 21.21 dB on 2026-12-24 */
    assert_true(ps > pb + 8.2);      /* measured +9.11 dB (PatchMatch alone 12.10) on 2026-12-24 */
    nrf_removal_free(&a);
    nrf_removal_free(&b);
    nrf_dataset_free(&ds);
    nrf_dataset_free(&truth);
}

/* The removal scene end to end at 64x64 (nerfc demo --removal, masked NeRF and the full method, a
 * fixed step count): the scene's column covers 5-15% of the training pixels, both variants train
 * and are scored inside and outside the masks: the full method must beat the masked NeRF inside
 * the masks, as it does on the 400x400 benchmark (BENCHMARKS.md: 21.24 against 16.28 dB). */
static void test_removal_end_to_end(void **state) {
    (void)state;
    const char *nerfc = getenv("NRF_NERFC");
    if (!nerfc || !nrf_file_exists(nerfc)) NRF_SKIP("NRF_NERFC (the nerfc binary) is not set");
    char out[512], cmd[2048], js[600];
    path_in(out, sizeof out, "demo");
    snprintf(cmd, sizeof cmd,
             "'%s' demo --removal --out '%s' --side 64 --views 30 --test-views 6 --steps 400 "
             "--variants 5 > '%s.log' 2>&1",
             nerfc, out, out);
    int rc = system(cmd);
    assert_int_equal(rc, 0);
    snprintf(js, sizeof js, "%s/removal.json", out);
    cJSON *root = NULL;
    assert_int_equal(nrf_read_json(js, 1 << 20, &root), NRF_OK);
    cJSON *mk = cJSON_GetObjectItemCaseSensitive(root, "masked");
    cJSON *fu = cJSON_GetObjectItemCaseSensitive(root, "full");
    double cover = cJSON_GetObjectItemCaseSensitive(root, "object_pixel_fraction")->valuedouble;
    double pm = cJSON_GetObjectItemCaseSensitive(mk, "psnr_mask")->valuedouble;
    double pf = cJSON_GetObjectItemCaseSensitive(fu, "psnr_mask")->valuedouble;
    double om = cJSON_GetObjectItemCaseSensitive(mk, "psnr_outside")->valuedouble;
    double of = cJSON_GetObjectItemCaseSensitive(fu, "psnr_outside")->valuedouble;
    fprintf(stderr,
            "removal 64x64: column %.1f%% of the pixels; inside the masks masked %.2f dB, "
            "full %.2f dB; outside %.2f / %.2f dB\n",
            100 * cover, pm, pf, om, of);
    assert_true(cover > 0.04 && cover < 0.15);
    /* measured on 2026-12-24: inside the masks masked 18.15 dB, full 18.39 dB; outside 26.80 and
     * 26.82 dB */
    assert_true(pf > pm + 0.12); /* the full method's gain inside the masks: +0.24 dB */
    assert_true(pf > 17.39 && pm > 17.15);
    assert_true(om > OUTSIDE_FLOOR && of > OUTSIDE_FLOOR);
    cJSON_Delete(root);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_depth_roundtrip),     cmocka_unit_test(test_depth_hostile),
        cmocka_unit_test(test_depth_in_transforms), cmocka_unit_test(test_region_metrics),
        cmocka_unit_test(test_reprojection),        cmocka_unit_test(test_removal_end_to_end),
    };
    return nrf_run_tests(tests, setup, teardown);
}
