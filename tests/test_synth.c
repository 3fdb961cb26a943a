#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "io/image.h"
#include "scene/synth.h"

#include <cjson/cJSON.h>
#include <ftw.h>
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int rm_cb(const char *path, const struct stat *sb, int flag, struct FTW *ftw) {
    (void)sb;
    (void)flag;
    (void)ftw;
    return remove(path);
}

static void rm_rf(const char *dir) {
    nftw(dir, rm_cb, 16, FTW_DEPTH | FTW_PHYS);
}

static char *make_tmpdir(void) {
    const char *base = getenv("TMPDIR");
    char tmpl[4096];
    snprintf(tmpl, sizeof tmpl, "%s/nrf_synth_XXXXXX", base && *base ? base : "/tmp");
    char *d = mkdtemp(tmpl);
    assert_non_null(d);
    return strdup(d);
}

static cJSON *load_json(const char *dir, const char *split) {
    char path[4200], *text = NULL;
    snprintf(path, sizeof path, "%s/transforms_%s.json", dir, split);
    assert_int_equal(nrf_read_file(path, 1 << 24, &text, NULL), NRF_OK);
    cJSON *j = cJSON_Parse(text);
    free(text);
    assert_non_null(j);
    return j;
}

/* Reads frame k's 4x4 c2w into m (row-major). */
static void frame_matrix(const cJSON *frame, double m[16]) {
    const cJSON *tm = cJSON_GetObjectItemCaseSensitive(frame, "transform_matrix");
    assert_true(cJSON_IsArray(tm));
    assert_int_equal(cJSON_GetArraySize(tm), 4);
    for (int i = 0; i < 4; i++) {
        const cJSON *row = cJSON_GetArrayItem(tm, i);
        assert_true(cJSON_IsArray(row));
        assert_int_equal(cJSON_GetArraySize(row), 4);
        for (int j = 0; j < 4; j++) {
            const cJSON *v = cJSON_GetArrayItem(row, j);
            assert_true(cJSON_IsNumber(v));
            m[i * 4 + j] = v->valuedouble;
        }
    }
}

static void test_trace_ground(void **state) {
    (void)state;
    /* straight down at the plate's centre: no object above (0, 0) */
    const float o[3] = {0.0f, 0.0f, 3.0f}, d[3] = {0.0f, 0.0f, -1.0f};
    float rgb[3];
    assert_true(nrf_synth_trace(o, d, rgb) == 1.0f);
    for (int i = 0; i < 3; i++) assert_true(rgb[i] >= 0.0f && rgb[i] <= 1.0f);
    assert_true(rgb[0] + rgb[1] + rgb[2] > 0.3f); /* at least ambient-lit */
    /* the plate is grey-ish: no strongly saturated channel */
    assert_true(fabsf(rgb[0] - rgb[2]) < 0.25f);
}

static void test_trace_sphere(void **state) {
    (void)state;
    /* straight down onto the top of the red/yellow sphere centred at (-0.4, -0.45) */
    const float o[3] = {-0.4f, -0.45f, 3.0f}, d[3] = {0.0f, 0.0f, -1.0f};
    float rgb[3];
    assert_true(nrf_synth_trace(o, d, rgb) == 1.0f);
    assert_true(rgb[0] > 0.6f);          /* lit from above */
    assert_true(rgb[0] - rgb[2] > 0.4f); /* red or yellow, not grey */
}

static void test_trace_miss(void **state) {
    (void)state;
    float rgb[3] = {1, 1, 1};
    const float o1[3] = {0.0f, 0.0f, 3.0f}, d1[3] = {0.0f, 0.0f, 1.0f};
    assert_true(nrf_synth_trace(o1, d1, rgb) == 0.0f);
    assert_true(rgb[0] == 0.0f && rgb[1] == 0.0f && rgb[2] == 0.0f);
    const float o2[3] = {3.0f, 0.5f, 0.0f}, d2[3] = {1.0f, 0.0f, 0.0f};
    assert_true(nrf_synth_trace(o2, d2, rgb) == 0.0f);
    /* from outside, passing well above everything */
    const float o3[3] = {-4.0f, 0.0f, 1.5f}, d3[3] = {1.0f, 0.0f, 0.0f};
    assert_true(nrf_synth_trace(o3, d3, rgb) == 0.0f);
    /* beneath the plate, looking down */
    const float o4[3] = {0.0f, 0.0f, -1.0f}, d4[3] = {0.0f, 0.0f, -1.0f};
    assert_true(nrf_synth_trace(o4, d4, rgb) == 0.0f);
}

static void check_split(const char *dir, const char *split, int n, int w, int h) {
    cJSON *j = load_json(dir, split);
    const cJSON *ca = cJSON_GetObjectItemCaseSensitive(j, "camera_angle_x");
    assert_true(cJSON_IsNumber(ca));
    assert_true(fabs(ca->valuedouble - 0.6911112070083618) < 1e-12);
    const cJSON *frames = cJSON_GetObjectItemCaseSensitive(j, "frames");
    assert_true(cJSON_IsArray(frames));
    assert_int_equal(cJSON_GetArraySize(frames), n);
    for (int k = 0; k < n; k++) {
        const cJSON *fr = cJSON_GetArrayItem(frames, k);
        const cJSON *fp = cJSON_GetObjectItemCaseSensitive(fr, "file_path");
        assert_true(cJSON_IsString(fp));
        char want[64];
        snprintf(want, sizeof want, "./%s/r_%d", split, k);
        assert_string_equal(fp->valuestring, want);
        assert_true(cJSON_IsNumber(cJSON_GetObjectItemCaseSensitive(fr, "rotation")));

        double m[16];
        frame_matrix(fr, m);
        assert_true(m[12] == 0.0 && m[13] == 0.0 && m[14] == 0.0 && m[15] == 1.0);
        /* orthonormal rotation, det +1 */
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++) {
                double s = 0;
                for (int i = 0; i < 3; i++) s += m[i * 4 + a] * m[i * 4 + b];
                assert_true(fabs(s - (a == b ? 1.0 : 0.0)) < 1e-6);
            }
        double det = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
                     m[2] * (m[4] * m[9] - m[5] * m[8]);
        assert_true(fabs(det - 1.0) < 1e-6);
        /* centre at radius 4 on the upper hemisphere (elevation 15..60 degrees) */
        double c[3] = {m[3], m[7], m[11]};
        double r = sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
        assert_true(fabs(r - 4.0) < 1e-6);
        double el = asin(c[2] / r) * 180.0 / 3.14159265358979;
        assert_true(el >= 15.0 - 1e-6 && el <= 60.0 + 1e-6);
        /* -z axis points at the origin */
        for (int i = 0; i < 3; i++) assert_true(fabs(-m[i * 4 + 2] - (-c[i] / r)) < 1e-5);
        /* camera +x is horizontal (world up +z, no roll), camera +y points upwards */
        assert_true(fabs(m[8]) < 1e-9);
        assert_true(m[9] > 0.0);

        char path[4200];
        snprintf(path, sizeof path, "%s/%s/r_%d.png", dir, split, k);
        assert_true(nrf_file_exists(path));
        nrf_image img = {0};
        assert_int_equal(nrf_image_read(&img, path, 0), NRF_OK);
        assert_int_equal(img.w, w);
        assert_int_equal(img.h, h);
        assert_int_equal(img.c, 4);
        /* corners miss (nothing cut off), the centre is covered */
        assert_int_equal(img.data[3], 0);
        assert_int_equal(img.data[((size_t)h * w - 1) * 4 + 3], 0);
        assert_int_equal(img.data[(((size_t)h / 2) * w + w / 2) * 4 + 3], 255);
        nrf_image_free(&img);
    }
    cJSON_Delete(j);
}

static void small_opts(nrf_synth_opts *o) {
    nrf_synth_opts_default(o);
    o->width = o->height = 16;
    o->n_train = 3;
    o->n_val = 1;
    o->n_test = 2;
    o->seed = 7;
}

static void test_defaults(void **state) {
    (void)state;
    nrf_synth_opts o;
    nrf_synth_opts_default(&o);
    assert_int_equal(o.width, 100);
    assert_int_equal(o.height, 100);
    assert_int_equal(o.n_train, 60);
    assert_int_equal(o.n_val, 10);
    assert_int_equal(o.n_test, 20);
    assert_int_equal(o.samples_per_pixel, 2);
}

static void test_write_small(void **state) {
    (void)state;
    char *dir = make_tmpdir();
    nrf_synth_opts o;
    small_opts(&o);
    assert_int_equal(nrf_synth_write(dir, &o), NRF_OK);
    check_split(dir, "train", 3, 16, 16);
    check_split(dir, "val", 1, 16, 16);
    check_split(dir, "test", 2, 16, 16);
    rm_rf(dir);
    free(dir);
}

/* A non-square image with one sample at each pixel centre must match nrf_synth_trace along the
 * ray the loader builds from the stored JSON (pixel centre (i+0.5, j+0.5), camera-space direction
 * ((x - W/2)/f, -(y - H/2)/f, -1)). */
static void test_ray_convention(void **state) {
    (void)state;
    char *dir = make_tmpdir();
    nrf_synth_opts o;
    nrf_synth_opts_default(&o);
    o.width = 40;
    o.height = 30;
    o.n_train = 2;
    o.n_val = 0;
    o.n_test = 1;
    o.samples_per_pixel = 1;
    o.seed = 3;
    assert_int_equal(nrf_synth_write(dir, &o), NRF_OK);
    const char *splits[2] = {"train", "test"};
    long total = 0, bad = 0, covered = 0;
    for (int s = 0; s < 2; s++) {
        cJSON *j = load_json(dir, splits[s]);
        double cax = cJSON_GetObjectItemCaseSensitive(j, "camera_angle_x")->valuedouble;
        double f = 0.5 * o.width / tan(0.5 * cax);
        const cJSON *frames = cJSON_GetObjectItemCaseSensitive(j, "frames");
        for (int k = 0; k < cJSON_GetArraySize(frames); k++) {
            double m[16];
            frame_matrix(cJSON_GetArrayItem(frames, k), m);
            char path[4200];
            snprintf(path, sizeof path, "%s/%s/r_%d.png", dir, splits[s], k);
            nrf_image img = {0};
            assert_int_equal(nrf_image_read(&img, path, 4), NRF_OK);
            for (int y = 0; y < o.height; y++)
                for (int x = 0; x < o.width; x++) {
                    double dc[3] = {(x + 0.5 - 0.5 * o.width) / f, -(y + 0.5 - 0.5 * o.height) / f,
                                    -1.0};
                    double dw[3], l = 0;
                    for (int i = 0; i < 3; i++) {
                        dw[i] = m[i * 4] * dc[0] + m[i * 4 + 1] * dc[1] + m[i * 4 + 2] * dc[2];
                        l += dw[i] * dw[i];
                    }
                    float org[3], d[3], rgb[3];
                    for (int i = 0; i < 3; i++) {
                        org[i] = (float)m[i * 4 + 3];
                        d[i] = (float)(dw[i] / sqrt(l));
                    }
                    float a = nrf_synth_trace(org, d, rgb);
                    const uint8_t *p = img.data + ((size_t)y * o.width + x) * 4;
                    int ok = abs((int)p[3] - (int)lrintf(a * 255.0f)) <= 1;
                    for (int i = 0; i < 3 && ok; i++)
                        ok = abs((int)p[i] - (int)lrintf(rgb[i] * 255.0f)) <= 2;
                    total++;
                    bad += !ok;
                    covered += p[3] > 0;
                }
            nrf_image_free(&img);
        }
        cJSON_Delete(j);
    }
    /* a few pixels may sit exactly on an edge and flip under float rounding */
    assert_true(bad * 100 <= total);
    /* the scene fills a good part of the frame but not all of it */
    assert_true(covered > total / 5 && covered < total * 9 / 10);
    rm_rf(dir);
    free(dir);
}

static void compare_dirs(const char *a, const char *b, int expect_same) {
    const char *names[] = {"transforms_train.json", "transforms_val.json", "transforms_test.json",
                           "train/r_0.png",         "train/r_1.png",       "train/r_2.png",
                           "val/r_0.png",           "test/r_0.png",        "test/r_1.png"};
    int all_same = 1;
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        char pa[4200], pb[4200], *da, *db;
        size_t na, nb;
        snprintf(pa, sizeof pa, "%s/%s", a, names[i]);
        snprintf(pb, sizeof pb, "%s/%s", b, names[i]);
        assert_int_equal(nrf_read_file(pa, 1 << 24, &da, &na), NRF_OK);
        assert_int_equal(nrf_read_file(pb, 1 << 24, &db, &nb), NRF_OK);
        int same = na == nb && memcmp(da, db, na) == 0;
        if (expect_same) assert_true(same);
        all_same &= same;
        free(da);
        free(db);
    }
    if (!expect_same) assert_false(all_same);
}

static void test_deterministic(void **state) {
    (void)state;
    char *d1 = make_tmpdir(), *d2 = make_tmpdir(), *d3 = make_tmpdir();
    nrf_synth_opts o;
    small_opts(&o);
    int saved = omp_get_max_threads();
    omp_set_num_threads(1);
    assert_int_equal(nrf_synth_write(d1, &o), NRF_OK);
    omp_set_num_threads(2);
    assert_int_equal(nrf_synth_write(d2, &o), NRF_OK);
    omp_set_num_threads(saved);
    compare_dirs(d1, d2, 1);
    o.seed = 8;
    assert_int_equal(nrf_synth_write(d3, &o), NRF_OK);
    compare_dirs(d1, d3, 0);
    rm_rf(d1);
    rm_rf(d2);
    rm_rf(d3);
    free(d1);
    free(d2);
    free(d3);
}

/* Held-out cameras are not training cameras, and the training cameras are spread around. */
static void test_camera_sets(void **state) {
    (void)state;
    enum { NT = 60, NV = 10, NS = 20 };
    double tr[NT][3];
    double m[16];
    int quadrant[4] = {0};
    for (int k = 0; k < NT; k++) {
        assert_int_equal(nrf_synth_camera("train", k, NT, 0, m), NRF_OK);
        tr[k][0] = m[3];
        tr[k][1] = m[7];
        tr[k][2] = m[11];
        quadrant[(m[3] > 0) * 2 + (m[7] > 0)]++;
    }
    for (int q = 0; q < 4; q++) assert_true(quadrant[q] >= NT / 8);
    const char *held[2] = {"val", "test"};
    const int nh[2] = {NV, NS};
    for (int s = 0; s < 2; s++)
        for (int k = 0; k < nh[s]; k++) {
            assert_int_equal(nrf_synth_camera(held[s], k, nh[s], 0, m), NRF_OK);
            for (int t = 0; t < NT; t++) {
                double dx = m[3] - tr[t][0], dy = m[7] - tr[t][1], dz = m[11] - tr[t][2];
                assert_true(sqrt(dx * dx + dy * dy + dz * dz) > 1e-3);
            }
        }
    assert_int_equal(nrf_synth_camera("bogus", 0, 1, 0, m), NRF_ERR_ARG);
    assert_int_equal(nrf_synth_camera("train", 1, 1, 0, m), NRF_ERR_ARG);
}

static void test_bad_opts(void **state) {
    (void)state;
    nrf_synth_opts o;
    small_opts(&o);
    o.width = 0;
    assert_int_equal(nrf_synth_write("/nonexistent/never", &o), NRF_ERR_ARG);
    small_opts(&o);
    o.n_train = 0;
    assert_int_equal(nrf_synth_write("/nonexistent/never", &o), NRF_ERR_ARG);
    small_opts(&o);
    o.samples_per_pixel = 0;
    assert_int_equal(nrf_synth_write("/nonexistent/never", &o), NRF_ERR_ARG);
    small_opts(&o);
    o.n_val = -1;
    assert_int_equal(nrf_synth_write("/nonexistent/never", &o), NRF_ERR_ARG);
    assert_int_equal(nrf_synth_write(NULL, &o), NRF_ERR_ARG);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_trace_ground),  cmocka_unit_test(test_trace_sphere),
        cmocka_unit_test(test_trace_miss),    cmocka_unit_test(test_defaults),
        cmocka_unit_test(test_write_small),   cmocka_unit_test(test_ray_convention),
        cmocka_unit_test(test_deterministic), cmocka_unit_test(test_camera_sets),
        cmocka_unit_test(test_bad_opts),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
