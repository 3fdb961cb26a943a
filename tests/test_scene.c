/* Real-capture loading: transforms.json parsing (global and per-frame intrinsics, distortion,
 * missing images, masks), format detection, scene normalisation, hold-out split, downscale and
 * images_N folders, distortion inversion, and broken files. Every fixture is written by the
 * test into a mkdtemp folder that is removed at the end. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/status.h"
#include "io/image.h"
#include "scene/camera.h"
#include "scene/load.h"
#include "scene/space.h"
#include "scene/transforms.h"

#include <ftw.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#pragma GCC diagnostic ignored "-Wformat-truncation"

static char g_dir[4096];

static int rm_cb(const char *path, const struct stat *sb, int flag, struct FTW *ftw) {
    (void)sb;
    (void)flag;
    (void)ftw;
    return remove(path);
}

static int setup_dir(void **state) {
    (void)state;
    const char *base = getenv("TMPDIR");
    snprintf(g_dir, sizeof g_dir, "%s/nrf_scene_XXXXXX", base && *base ? base : "/tmp");
    return mkdtemp(g_dir) ? 0 : -1;
}

static int teardown_dir(void **state) {
    (void)state;
    return nftw(g_dir, rm_cb, 16, FTW_DEPTH | FTW_PHYS);
}

static void subdir(char *out, size_t cap, const char *name) {
    snprintf(out, cap, "%s/%s", g_dir, name);
    mkdir(out, 0755);
}

static void write_text(const char *dir, const char *name, const char *text) {
    char p[4200];
    snprintf(p, sizeof p, "%s/%s", dir, name);
    FILE *f = fopen(p, "wb");
    assert_non_null(f);
    fputs(text, f);
    fclose(f);
}

static void write_image(const char *dir, const char *name, int w, int h, int c, uint8_t v) {
    char p[4200];
    snprintf(p, sizeof p, "%s/%s", dir, name);
    nrf_image img;
    assert_int_equal(nrf_image_alloc(&img, w, h, c), NRF_OK);
    for (size_t i = 0; i < (size_t)w * h * c; i++) img.data[i] = (uint8_t)(v + i % 7);
    assert_int_equal(nrf_image_write_png(p, &img), NRF_OK);
    nrf_image_free(&img);
}

/* A camera on a circle of radius r around (cx0, cy0, cz0) at height z, looking at the centre,
 * with world up +y (so normalisation has to rotate it to +z). Writes "[[..],..]". */
static void look_matrix(char *out, size_t cap, double az, double r, double c0[3]) {
    double eye[3] = {c0[0] + r * cos(az), c0[1] + 0.3 * r, c0[2] + r * sin(az)};
    double z[3] = {eye[0] - c0[0], eye[1] - c0[1], eye[2] - c0[2]}; /* backwards */
    double n = sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
    for (int k = 0; k < 3; k++) z[k] /= n;
    double up[3] = {0, 1, 0};
    double x[3] = {up[1] * z[2] - up[2] * z[1], up[2] * z[0] - up[0] * z[2],
                   up[0] * z[1] - up[1] * z[0]};
    n = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    for (int k = 0; k < 3; k++) x[k] /= n;
    double y[3] = {z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]};
    snprintf(out, cap,
             "[[%.17g,%.17g,%.17g,%.17g],[%.17g,%.17g,%.17g,%.17g],[%.17g,%.17g,%.17g,%.17g],[0,0,"
             "0,1]]",
             x[0], y[0], z[0], eye[0], x[1], y[1], z[1], eye[1], x[2], y[2], z[2], eye[2]);
}

/* n frames of 32x24 around centre c0 at radius r; frame `missing` has no image file. */
static void write_capture(const char *dir, int n, int missing, const char *extra_top, double c0[3],
                          double r) {
    char imgdir[4200];
    snprintf(imgdir, sizeof imgdir, "%s/images", dir);
    mkdir(imgdir, 0755);
    size_t cap = 200000;
    char *js = malloc(cap);
    assert_non_null(js);
    int o = snprintf(js, cap,
                     "{\"fl_x\": 30, \"fl_y\": 31, \"cx\": 16, \"cy\": 12, \"w\": 32, \"h\": 24, "
                     "\"k1\": 0.05, \"k2\": -0.01, \"p1\": 0.001, \"p2\": -0.002%s, \"frames\": [",
                     extra_top);
    for (int i = 0; i < n; i++) {
        char name[64], m[1024];
        snprintf(name, sizeof name, "%04d.png", i);
        if (i != missing) write_image(imgdir, name, 32, 24, 3, (uint8_t)(10 * i));
        look_matrix(m, sizeof m, 2 * M_PI * i / n, r, c0);
        o += snprintf(js + o, cap - o,
                      "%s{\"file_path\": \"images/%s\", \"transform_matrix\": %s%s}", i ? "," : "",
                      name, m, i == 2 ? ", \"fl_x\": 40" : "");
    }
    snprintf(js + o, cap - o, "]}");
    write_text(dir, "transforms.json", js);
    free(js);
}

static void test_transforms_parse(void **state) {
    (void)state;
    char dir[4200];
    subdir(dir, sizeof dir, "parse");
    double c0[3] = {5, -2, 1};
    write_capture(dir, 10, 3, ", \"aabb_scale\": 4", c0, 3.0);
    nrf_scene_desc d;
    assert_int_equal(nrf_transforms_load(&d, dir), NRF_OK);
    assert_int_equal(d.n, 9);
    assert_int_equal(d.n_missing, 1);
    assert_true(d.has_aabb_scale && d.aabb_scale == 4);
    assert_int_equal(d.frames[0].model, NRF_CAM_OPENCV);
    assert_true(fabs(d.frames[0].fx - 30) < 1e-12 && fabs(d.frames[0].fy - 31) < 1e-12);
    assert_true(fabs(d.frames[2].fx - 40) < 1e-12); /* per-frame override */
    assert_true(fabs(d.frames[0].k[0] - 0.05) < 1e-12 && fabs(d.frames[0].p[1] + 0.002) < 1e-12);
    assert_int_equal(d.frames[0].w, 32);
    nrf_scene_desc_free(&d);
}

static void test_normalise_and_split(void **state) {
    (void)state;
    char dir[4200];
    subdir(dir, sizeof dir, "norm");
    double c0[3] = {5, -2, 1};
    write_capture(dir, 16, -1, "", c0, 3.0);
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    nrf_dataset tr, te;
    assert_int_equal(nrf_dataset_load(&tr, dir, &o), NRF_OK);
    o.split = "test";
    assert_int_equal(nrf_dataset_load(&te, dir, &o), NRF_OK);
    /* every 8th frame (0 and 8) held out */
    assert_int_equal(tr.n, 14);
    assert_int_equal(te.n, 2);
    assert_true(tr.unbounded);
    /* cameras: mean distance 2.7 from the origin, all looking at it, up is +z */
    double dist = 0;
    for (int i = 0; i < tr.n; i++) {
        const float *m = tr.cams[i].c2w;
        double p[3] = {m[3], m[7], m[11]};
        double r = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
        dist += r / tr.n;
        /* the -z axis points at the centre */
        double dot = -(m[2] * -p[0] + m[6] * -p[1] + m[10] * -p[2]) / r;
        assert_true(dot > 0.999);
        assert_true(m[9] > 0.9); /* camera up (y column) has a large +z component */
    }
    assert_true(fabs(dist - 2.7) < 1e-3);
    /* the test frames are frames 0 and 8: opposite each other */
    const float *a = te.cams[0].c2w, *b = te.cams[1].c2w;
    assert_true(a[3] * b[3] + a[7] * b[7] < 0);
    nrf_dataset_free(&tr);
    nrf_dataset_free(&te);
}

/* A capture in instant-ngp's form whose only pose file is transforms_train.json: read as a real
 * capture (its distortion and aabb_scale kept, contracted), every 8th view held out, with
 * --format transforms or detected; a Blender-form transforms_train.json alone is still a
 * Blender scene, with every 8th view held out too. The views keep their image names. */
static void test_lone_transforms_train(void **state) {
    (void)state;
    char dir[4200], a[4400], b[4400];
    subdir(dir, sizeof dir, "lone");
    double c0[3] = {5, -2, 1};
    write_capture(dir, 16, -1, ", \"aabb_scale\": 16", c0, 3.0);
    snprintf(a, sizeof a, "%s/transforms.json", dir);
    snprintf(b, sizeof b, "%s/transforms_train.json", dir);
    assert_int_equal(rename(a, b), 0);
    char fmt[32];
    assert_int_equal(nrf_detect_format(dir, NULL, fmt, sizeof fmt), NRF_OK);
    assert_string_equal(fmt, "transforms");
    for (int pass = 0; pass < 2; pass++) {
        nrf_load_opts o;
        nrf_load_opts_default(&o);
        o.format = pass ? "transforms" : NULL;
        nrf_dataset tr, te;
        assert_int_equal(nrf_dataset_load(&tr, dir, &o), NRF_OK);
        o.split = "test";
        assert_int_equal(nrf_dataset_load(&te, dir, &o), NRF_OK);
        assert_int_equal(tr.n, 14);
        assert_int_equal(te.n, 2);
        assert_true(tr.unbounded);
        assert_int_equal(tr.cams[0].model, NRF_CAM_OPENCV);
        assert_non_null(tr.names);
        assert_string_equal(tr.names[0], "0001.png");
        assert_string_equal(te.names[1], "0008.png");
        nrf_dataset_free(&tr);
        nrf_dataset_free(&te);
    }
    /* Blender's form (camera_angle_x only) stays a Blender scene */
    char bdir[4200];
    subdir(bdir, sizeof bdir, "lone_blender");
    char img[4200];
    snprintf(img, sizeof img, "%s/train", bdir);
    mkdir(img, 0755);
    char js[8192];
    int o = snprintf(js, sizeof js, "{\"camera_angle_x\": 0.69, \"frames\": [");
    for (int i = 0; i < 9; i++) {
        char name[32], m[1024];
        snprintf(name, sizeof name, "r_%d.png", i);
        write_image(img, name, 8, 8, 4, (uint8_t)(20 * i));
        look_matrix(m, sizeof m, 2 * M_PI * i / 9, 4.0, c0);
        o += snprintf(js + o, sizeof js - (size_t)o,
                      "%s{\"file_path\": \"./train/r_%d\", \"transform_matrix\": %s}", i ? "," : "",
                      i, m);
    }
    snprintf(js + o, sizeof js - (size_t)o, "]}");
    write_text(bdir, "transforms_train.json", js);
    assert_int_equal(nrf_detect_format(bdir, NULL, fmt, sizeof fmt), NRF_OK);
    assert_string_equal(fmt, "blender");
    nrf_load_opts ob;
    nrf_load_opts_default(&ob);
    ob.split = "test";
    nrf_dataset te;
    assert_int_equal(nrf_dataset_load(&te, bdir, &ob), NRF_OK);
    assert_int_equal(te.n, 2); /* views 0 and 8 */
    assert_string_equal(te.names[1], "r_8.png");
    nrf_dataset_free(&te);
}

static void test_downscale_and_images_n(void **state) {
    (void)state;
    char dir[4200], d2[4200];
    subdir(dir, sizeof dir, "down");
    double c0[3] = {0, 0, 0};
    write_capture(dir, 4, -1, "", c0, 3.0);
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.split = "all";
    o.downscale = 2;
    nrf_dataset ds;
    assert_int_equal(nrf_dataset_load(&ds, dir, &o), NRF_OK);
    assert_int_equal(ds.cams[1].w, 16);
    assert_int_equal(ds.cams[1].h, 12);
    assert_true(fabs(ds.cams[1].fx - 15) < 1e-5 && fabs(ds.cams[1].cx - 8) < 1e-5);
    nrf_dataset_free(&ds);
    /* an images_2 folder with its own pixels is used instead of shrinking */
    snprintf(d2, sizeof d2, "%s/images_2", dir);
    mkdir(d2, 0755);
    for (int i = 0; i < 4; i++) {
        char name[64];
        snprintf(name, sizeof name, "%04d.png", i);
        write_image(d2, name, 16, 12, 3, 200);
    }
    assert_int_equal(nrf_dataset_load(&ds, dir, &o), NRF_OK);
    assert_int_equal(ds.cams[0].w, 16);
    assert_true(fabs(ds.cams[0].fx - 15) < 1e-5);
    assert_int_equal(ds.pixels[0], 200); /* from images_2 */
    nrf_dataset_free(&ds);
}

/* Distorting an undistorted point and inverting it gives it back (radial-tangential, fisheye). */
static void test_undistort(void **state) {
    (void)state;
    for (int model = 1; model <= 2; model++) {
        nrf_camera c;
        memset(&c, 0, sizeof c);
        c.model = model;
        c.k[0] = 0.08f, c.k[1] = -0.03f, c.k[2] = 0.01f, c.k[3] = model == 2 ? 0.002f : 0;
        c.p[0] = model == 1 ? 0.001f : 0, c.p[1] = model == 1 ? -0.0015f : 0;
        for (int i = 0; i < 50; i++) {
            double x = -0.6 + 1.2 * i / 49.0, y = 0.4 - 0.9 * ((i * 7) % 50) / 49.0;
            double xd, yd;
            if (model == 1) {
                double r2 = x * x + y * y;
                double rad = 1 + r2 * (c.k[0] + r2 * (c.k[1] + r2 * c.k[2]));
                xd = x * rad + 2 * c.p[0] * x * y + c.p[1] * (r2 + 2 * x * x);
                yd = y * rad + c.p[0] * (r2 + 2 * y * y) + 2 * c.p[1] * x * y;
            } else {
                double r = sqrt(x * x + y * y), th = atan(r), t2 = th * th;
                double thd = th * (1 + t2 * (c.k[0] + t2 * (c.k[1] + t2 * (c.k[2] + t2 * c.k[3]))));
                xd = r > 0 ? x * thd / r : 0;
                yd = r > 0 ? y * thd / r : 0;
            }
            float ux = (float)xd, uy = (float)yd;
            nrf_camera_undistort(&c, &ux, &uy);
            assert_true(fabs(ux - x) < 1e-5 && fabs(uy - y) < 1e-5);
        }
    }
}

static void test_masks(void **state) {
    (void)state;
    char dir[4200], imgdir[4200];
    subdir(dir, sizeof dir, "mask");
    snprintf(imgdir, sizeof imgdir, "%s/images", dir);
    mkdir(imgdir, 0755);
    write_image(imgdir, "a.png", 8, 8, 3, 50);
    nrf_image m;
    assert_int_equal(nrf_image_alloc(&m, 8, 8, 1), NRF_OK);
    for (int i = 0; i < 64; i++) m.data[i] = (i % 8) < 4 ? 0 : 255; /* left half masked out */
    char p[4300];
    snprintf(p, sizeof p, "%s/a_mask.png", imgdir);
    assert_int_equal(nrf_image_write_png(p, &m), NRF_OK);
    nrf_image_free(&m);
    write_text(dir, "transforms.json",
               "{\"camera_angle_x\": 0.8, \"frames\": [{\"file_path\": \"images/a.png\", "
               "\"mask_path\": \"images/a_mask.png\", \"transform_matrix\": "
               "[[1,0,0,0],[0,1,0,0],[0,0,1,3],[0,0,0,1]]}]}");
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.split = "all";
    nrf_dataset ds;
    assert_int_equal(nrf_dataset_load(&ds, dir, &o), NRF_OK);
    assert_non_null(ds.mask);
    for (int i = 0; i < 64; i++) assert_int_equal(ds.mask[i], (i % 8) < 4 ? 0 : 1);
    assert_true(fabs(ds.cams[0].fx - 0.5 * 8 / tan(0.4)) < 1e-4);
    nrf_dataset_free(&ds);
}

/* Broken transforms.json files: one-line errors naming the file, no crash. */
static void test_broken(void **state) {
    (void)state;
    static const char *cases[] = {
        "",
        "not json",
        "[1, 2]",
        "{\"fl_x\": 30}",
        "{\"fl_x\": 30, \"frames\": {}}",
        "{\"fl_x\": 30, \"frames\": [{\"transform_matrix\": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,"
        "1]]}]}",
        "{\"fl_x\": 30, \"frames\": [{\"file_path\": \"images/0000.png\", \"transform_matrix\": "
        "[[1,0,0],[0,1,0],[0,0,1]]}]}",
        "{\"fl_x\": 30, \"frames\": [{\"file_path\": \"images/0000.png\", \"transform_matrix\": "
        "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], \"fl_y\": \"x\"}]}",
        "{\"fl_x\": 30, \"frames\": [{\"file_path\": \"images/0000.png\", \"transform_matrix\": "
        "[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}",
        "{\"fl_x\": 30, \"frames\": [{\"file_path\": \"images/0000.png\", \"transform_matrix\": "
        "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,0]]}]}",
        "{\"frames\": [{\"file_path\": \"images/0000.png\", \"transform_matrix\": "
        "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}",
        "{\"fl_x\": 30, \"camera_model\": \"EQUIRECT\", \"frames\": [{\"file_path\": "
        "\"images/0000.png\", \"transform_matrix\": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}",
        "{\"fl_x\": 30, \"w\": -5, \"frames\": []}",
        "{\"fl_x\": 30, \"frames\": [{\"file_path\": \"images/nothere.png\", \"transform_matrix\": "
        "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}",
        "{\"fl_x\": 30, \"frames\": [{\"file_path\": \"images/0000.png\", \"mask_path\": "
        "\"nomask.png\", \"transform_matrix\": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}",
    };
    char dir[4200], imgdir[4200];
    subdir(dir, sizeof dir, "broken");
    snprintf(imgdir, sizeof imgdir, "%s/images", dir);
    mkdir(imgdir, 0755);
    write_image(imgdir, "0000.png", 8, 8, 3, 1);
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++) {
        write_text(dir, "transforms.json", cases[i]);
        nrf_scene_desc d;
        nrf_status s = nrf_transforms_load(&d, dir);
        if (s == NRF_OK) {
            print_error("case %zu was accepted\n", i);
            fail();
        }
        if (!strstr(nrf_last_error(), "transforms.json"))
            print_error("case %zu: %s\n", i, nrf_last_error());
        assert_non_null(strstr(nrf_last_error(), "transforms.json"));
        assert_null(strchr(nrf_last_error(), '\n'));
    }
    /* an image whose size disagrees with the camera */
    write_text(dir, "transforms.json",
               "{\"fl_x\": 30, \"w\": 20, \"h\": 8, \"frames\": [{\"file_path\": "
               "\"images/0000.png\", \"transform_matrix\": "
               "[[1,0,0,0],[0,1,0,0],[0,0,1,3],[0,0,0,1]]}]}");
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.split = "all";
    nrf_dataset ds;
    assert_int_not_equal(nrf_dataset_load(&ds, dir, &o), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "0000.png"));
    /* a folder with no dataset */
    char empty[4200];
    subdir(empty, sizeof empty, "empty");
    assert_int_not_equal(nrf_dataset_load(&ds, empty, &o), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "no dataset"));
}

/* NDC rays: the image of every world point on a ray lies on its NDC ray, the near plane maps to
 * z = -1 and infinity to z = +1 at t_far. */
static void test_ndc_rays(void **state) {
    (void)state;
    float w = 40, h = 30, f = 35, near = 1.0f;
    for (int i = 0; i < 50; i++) {
        float o[3] = {0.1f * (i % 5) - 0.2f, 0.05f * (i % 3), 0.1f * (i % 4)};
        float d[3] = {0.3f * ((i * 7) % 11 - 5) / 5.0f, 0.2f * ((i * 3) % 7 - 3) / 3.0f, -1.0f};
        float n = sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        for (int k = 0; k < 3; k++) d[k] /= n;
        float on[3] = {o[0], o[1], o[2]}, dn[3] = {d[0], d[1], d[2]}, tf;
        nrf_ndc_ray(w, h, f, near, on, dn, &tf);
        assert_float_equal(on[2], -1.0f, 1e-5f);
        assert_float_equal(on[2] + tf * dn[2], 1.0f, 1e-4f);
        for (int j = 1; j < 6; j++) {
            float t = (float)j * 2.0f + 1.5f;
            float p[3] = {o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]};
            float q[3] = {-2 * f / w * p[0] / p[2], -2 * f / h * p[1] / p[2], 1 + 2 * near / p[2]};
            /* distance of q from the NDC ray */
            float v[3] = {q[0] - on[0], q[1] - on[1], q[2] - on[2]};
            float along = v[0] * dn[0] + v[1] * dn[1] + v[2] * dn[2];
            float dist2 = 0;
            for (int k = 0; k < 3; k++) {
                float e = v[k] - along * dn[k];
                dist2 += e * e;
            }
            assert_true(sqrtf(dist2) < 1e-4f);
            assert_true(along > 0 && along < tf + 1e-4f);
        }
    }
}

/* The fox capture (when present): 67 frames, every 8th held out, distortion from the file. */
static void test_fox(void **state) {
    (void)state;
    const char *root = getenv("NRF_SHARED_DATA");
    char dir[4200];
    snprintf(dir, sizeof dir, "%s/fox", root ? root : "../shared/data");
    char tj[4300];
    snprintf(tj, sizeof tj, "%s/transforms.json", dir);
    FILE *f = fopen(tj, "r");
    if (!f) NRF_SKIP("fox: %s not found (set NRF_SHARED_DATA to the folder of fox)", tj);
    fclose(f);
    nrf_scene_desc d;
    assert_int_equal(nrf_transforms_load(&d, dir), NRF_OK);
    assert_int_equal(d.n + d.n_missing, 67);
    assert_int_equal(d.frames[0].model, NRF_CAM_OPENCV);
    assert_true(d.has_aabb_scale && d.aabb_scale == 4);
    nrf_scene_desc_free(&d);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_transforms_parse),
        cmocka_unit_test(test_normalise_and_split),
        cmocka_unit_test(test_lone_transforms_train),
        cmocka_unit_test(test_downscale_and_images_n),
        cmocka_unit_test(test_undistort),
        cmocka_unit_test(test_masks),
        cmocka_unit_test(test_broken),
        cmocka_unit_test(test_ndc_rays),
        cmocka_unit_test(test_fox),
    };
    return nrf_run_tests(tests, setup_dir, teardown_dir);
}
