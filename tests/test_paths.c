/* Render camera paths (model/paths.h) and outputs: orbits, spirals and interpolated paths are
 * rigid, continuous and aimed right; nerfstudio camera_path.json files parse; 16-bit depth PNGs
 * round-trip within their scale; and `nerfc render` writes depth/opacity PNGs and, with ffmpeg,
 * a video with one frame per camera. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/log.h"
#include "io/image.h"
#include "model/paths.h"
#include "model/view.h"
#include "scene/synth.h"
#include "train/train.h"

#include <cjson/cJSON.h>
#include <dirent.h>
#include <math.h>
#include <omp.h>
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

static char g_dir[256];

static int setup(void **state) {
    (void)state;
    return nrf_test_tmpdir(g_dir, sizeof g_dir, "paths");
}

static int teardown(void **state) {
    (void)state;
    return nrf_test_rmtree(g_dir);
}

static void intr_of(nrf_camera *c, int w, int h, float f) {
    memset(c, 0, sizeof *c);
    c->w = w, c->h = h, c->fx = c->fy = f, c->cx = 0.5f * w, c->cy = 0.5f * h;
}

static void assert_rigid(const nrf_camera *c) {
    double m[16] = {0};
    for (int i = 0; i < 12; i++) m[i] = c->c2w[i];
    m[15] = 1;
    for (int i = 0; i < 12; i++) assert_true(isfinite(m[i]));
    if (nrf_check_rigid(m, 1e-5) != NRF_OK) fail_msg("not rigid: %s", nrf_last_error());
    assert_int_equal(c->model, 0);
}

static void centre(const nrf_camera *c, double p[3]) {
    p[0] = c->c2w[3], p[1] = c->c2w[7], p[2] = c->c2w[11];
}

/* Distance from point q to the camera's optical axis (the ray along -z), and whether q lies in
 * front of the camera. */
static double axis_distance(const nrf_camera *c, const double q[3], int *in_front) {
    double d[3] = {-c->c2w[2], -c->c2w[6], -c->c2w[10]}, o[3], v[3];
    centre(c, o);
    for (int i = 0; i < 3; i++) v[i] = q[i] - o[i];
    double t = v[0] * d[0] + v[1] * d[1] + v[2] * d[2];
    if (in_front) *in_front = t > 0;
    double r2 = 0;
    for (int i = 0; i < 3; i++) r2 += (v[i] - t * d[i]) * (v[i] - t * d[i]);
    return sqrt(r2);
}

static double dist3(const double a[3], const double b[3]) {
    return sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                (a[2] - b[2]) * (a[2] - b[2]));
}

/* Rotation angle (radians) between two cameras' orientations. */
static double rot_angle(const nrf_camera *a, const nrf_camera *b) {
    double tr = 0; /* trace(Ra^T Rb) */
    for (int i = 0; i < 3; i++)
        for (int r = 0; r < 3; r++) tr += (double)a->c2w[r * 4 + i] * b->c2w[r * 4 + i];
    double c = (tr - 1) / 2;
    return acos(c > 1 ? 1 : c < -1 ? -1 : c);
}

static void synth_train(nrf_camera *cams, int n) {
    for (int k = 0; k < n; k++) {
        double m[16];
        assert_int_equal(nrf_synth_camera("train", k, n, 0, m), NRF_OK);
        intr_of(&cams[k], 32, 32, 44.4f);
        for (int i = 0; i < 12; i++) cams[k].c2w[i] = (float)m[i];
    }
}

static void test_orbit(void **state) {
    (void)state;
    nrf_camera intr, cams[12];
    intr_of(&intr, 40, 30, 50.0f);
    const float elevs[3] = {0.4f, -0.3f, (float)(M_PI / 2)};
    for (int e = 0; e < 3; e++) {
        for (int k = 0; k < 12; k++) {
            nrf_path_orbit(k, 12, 3.5f, elevs[e], &intr, &cams[k]);
            assert_rigid(&cams[k]);
            double c[3], o[3] = {0, 0, 0};
            centre(&cams[k], c);
            assert_true(fabs(dist3(c, o) - 3.5) < 1e-4);
            assert_true(fabs(asin(c[2] / 3.5) - elevs[e]) < 2e-3);
            int front;
            assert_true(axis_distance(&cams[k], o, &front) < 1e-4);
            assert_true(front);
            assert_int_equal(cams[k].w, 40);
            assert_int_equal(cams[k].h, 30);
            assert_true(cams[k].fy == 50.0f);
            if (e < 2) { /* image up leans towards world up +z */
                assert_true(cams[k].c2w[9] > 0);
                assert_true(fabs(cams[k].c2w[8]) < 1e-5); /* no roll: x axis horizontal */
            }
        }
        if (e < 2) {
            double a[3], b[3];
            centre(&cams[0], a);
            centre(&cams[3], b); /* a quarter turn */
            assert_true(fabs(atan2(b[1], b[0]) - atan2(a[1], a[0]) - M_PI / 2) < 1e-4);
        }
    }
    /* the model's orbit is the same circle at the training statistics */
    nrf_model m;
    memset(&m, 0, sizeof m);
    m.views.w = 40, m.views.h = 30, m.views.focal = 50, m.views.radius = 3.5f;
    m.views.elevation = 0.4f;
    nrf_camera a;
    nrf_orbit_camera(&m, 5, 12, 40, 30, &a);
    nrf_path_orbit(5, 12, 3.5f, 0.4f, &intr, &cams[0]);
    for (int i = 0; i < 12; i++) assert_true(fabsf(a.c2w[i] - cams[0].c2w[i]) < 1e-6f);
    nrf_camera mi;
    nrf_model_intrinsics(&m, 80, 0, &mi);
    assert_int_equal(mi.w, 80);
    assert_int_equal(mi.h, 60);
    assert_true(fabsf(mi.fx - 100.0f) < 1e-4f && fabsf(mi.fy - 100.0f) < 1e-4f);
}

/* A forward-facing capture: a 5x4 grid of cameras on the plane z = 3, all aimed at the origin. */
static void forward_facing(nrf_camera *cams) {
    float up[3] = {0, 1, 0}, target[3] = {0, 0, 0};
    for (int k = 0; k < 20; k++) {
        float eye[3] = {-0.8f + 0.4f * (k % 5), -0.45f + 0.3f * (k / 5), 3.0f};
        intr_of(&cams[k], 32, 24, 30.0f);
        nrf_camera_look_at(&cams[k], eye, target, up);
    }
}

static void check_spiral(const nrf_camera *sp, int n, const double focus[3], double max_step) {
    for (int i = 0; i < n; i++) {
        assert_rigid(&sp[i]);
        int front;
        double dd = axis_distance(&sp[i], focus, &front);
        if (dd > 1e-3) fail_msg("frame %d misses the focus by %g", i, dd);
        assert_true(front);
        if (i > 0) {
            double a[3], b[3];
            centre(&sp[i - 1], a);
            centre(&sp[i], b);
            if (dist3(a, b) > max_step)
                fail_msg("frames %d-%d are %g apart (max %g)", i - 1, i, dist3(a, b), max_step);
            /* aimed at a fixed point, a camera moving by s at distance d turns by about s / d */
            double turn = rot_angle(&sp[i - 1], &sp[i]);
            double bound = 2 * dist3(a, b) / fmin(dist3(a, focus), dist3(b, focus)) + 1e-3;
            if (turn > bound)
                fail_msg("frames %d-%d turn by %g rad (max %g)", i - 1, i, turn, bound);
        }
    }
}

static void test_spiral(void **state) {
    (void)state;
    enum { N = 120 };
    static nrf_camera tr[40], sp[N];
    nrf_camera intr;
    intr_of(&intr, 32, 24, 30.0f);
    /* forward-facing: the focus of the axes is the origin; the spiral stays near the grid */
    forward_facing(tr);
    float fp[3];
    nrf_path_focus(tr, 20, fp);
    double focus[3] = {fp[0], fp[1], fp[2]}, o[3] = {0, 0, 0};
    assert_true(dist3(focus, o) < 1e-3);
    assert_int_equal(nrf_path_spiral(tr, 20, N, 2.0f, &intr, sp), NRF_OK);
    /* radii: 90th percentiles of |x|, |y| offsets (0.8, 0.45) -> a step of at most 2 turns * 2 pi
     * * 0.8 / N, twice that for slack */
    check_spiral(sp, N, focus, 2 * 4 * M_PI * 0.8 / N);
    double xmax = 0, ymax = 0, zmin = 1e9, zmax = -1e9;
    for (int i = 0; i < N; i++) {
        xmax = fmax(xmax, fabs(sp[i].c2w[3]));
        ymax = fmax(ymax, fabs(sp[i].c2w[7]));
        zmin = fmin(zmin, sp[i].c2w[11]);
        zmax = fmax(zmax, sp[i].c2w[11]);
        assert_int_equal(sp[i].w, 32);
        assert_true(sp[i].fx == 30.0f);
    }
    assert_true(xmax > 0.6 && xmax < 0.85);
    assert_true(ymax > 0.3 && ymax < 0.5);
    assert_true(zmin > 2.5 && zmax < 3.5);
    /* 360 capture (the demo scene's training cameras): the axes meet at the origin */
    synth_train(tr, 40);
    nrf_path_focus(tr, 40, fp);
    focus[0] = fp[0], focus[1] = fp[1], focus[2] = fp[2];
    assert_true(dist3(focus, o) < 1e-2);
    assert_int_equal(nrf_path_spiral(tr, 40, N, 2.0f, &intr, sp), NRF_OK);
    check_spiral(sp, N, focus, 2 * 4 * M_PI * 4.0 / N);
    /* without poses: around the model's mean camera, looking at the origin */
    nrf_path_spiral_from_stats(4.0f, 0.5f, N, 2.0f, &intr, sp);
    check_spiral(sp, N, o, 2 * 4 * M_PI * 0.6 / N);
    assert_int_not_equal(nrf_path_spiral(tr, 0, N, 2.0f, &intr, sp), NRF_OK);
}

static void test_interpolate(void **state) {
    (void)state;
    enum { K = 6, PER = 10, N = (K - 1) * PER + 1 };
    static nrf_camera all[40], keys[K], path[N];
    synth_train(all, 40);
    for (int k = 0; k < K; k++) keys[k] = all[k * 7];
    keys[2].fx = keys[2].fy = 60.0f; /* intrinsics interpolate too */
    assert_int_equal(nrf_path_interpolate(keys, K, N, path), NRF_OK);
    double max_gap = 0, max_turn = 0;
    for (int k = 1; k < K; k++) {
        double a[3], b[3];
        centre(&keys[k - 1], a);
        centre(&keys[k], b);
        max_gap = fmax(max_gap, dist3(a, b));
        max_turn = fmax(max_turn, rot_angle(&keys[k - 1], &keys[k]));
    }
    for (int i = 0; i < N; i++) {
        assert_rigid(&path[i]);
        assert_int_equal(path[i].w, 32);
        if (i % PER == 0) { /* keyframe times: exactly the training camera */
            const nrf_camera *kc = &keys[i / PER];
            for (int j = 0; j < 12; j++)
                if (fabsf(path[i].c2w[j] - kc->c2w[j]) > 1e-5f)
                    fail_msg("frame %d entry %d: %g vs keyframe %g", i, j, path[i].c2w[j],
                             kc->c2w[j]);
            assert_true(fabsf(path[i].fx - kc->fx) < 1e-4f);
        }
        if (i > 0) {
            double a[3], b[3];
            centre(&path[i - 1], a);
            centre(&path[i], b);
            /* a tenth of a keyframe gap per frame, with room for the spline's bulge */
            assert_true(dist3(a, b) < 0.3 * max_gap);
            assert_true(rot_angle(&path[i - 1], &path[i]) < max_turn / PER + 1e-3);
        }
    }
    assert_true(fabsf(path[PER + PER / 2].fx - 0.5f * (keys[1].fx + 60.0f)) < 1e-3f);
    /* one keyframe: every frame is that camera; one frame: the first keyframe */
    assert_int_equal(nrf_path_interpolate(keys, 1, 4, path), NRF_OK);
    for (int j = 0; j < 12; j++) assert_true(fabsf(path[3].c2w[j] - keys[0].c2w[j]) < 1e-5f);
    assert_int_equal(nrf_path_interpolate(keys, K, 1, path), NRF_OK);
    for (int j = 0; j < 12; j++) assert_true(fabsf(path[0].c2w[j] - keys[0].c2w[j]) < 1e-5f);
    assert_int_not_equal(nrf_path_interpolate(keys, 0, 4, path), NRF_OK);
    /* quaternions: round trip and slerp halfway about one axis */
    double r[9], q[4], r2[9];
    for (int i = 0; i < 9; i++) r[i] = keys[3].c2w[(i / 3) * 4 + i % 3];
    nrf_quat_from_matrix(r, q);
    nrf_quat_to_matrix(q, r2);
    for (int i = 0; i < 9; i++) assert_true(fabs(r[i] - r2[i]) < 1e-6);
    double qa[4] = {1, 0, 0, 0}, qb[4] = {cos(0.5), 0, 0, sin(0.5)}, qm[4];
    nrf_quat_slerp(qa, qb, 0.5, qm);
    assert_true(fabs(qm[0] - cos(0.25)) < 1e-9 && fabs(qm[3] - sin(0.25)) < 1e-9);
}

static void write_text(const char *path, const char *text) {
    assert_int_equal(nrf_write_file_atomic(path, text, strlen(text)), NRF_OK);
}

static void test_camera_path_json(void **state) {
    (void)state;
    char path[512];
    snprintf(path, sizeof path, "%s/camera_path.json", g_dir);
    /* three keyframes: flat row-major, nested 4x4, flat again (a camera at (0,-4,0) looking +y) */
    write_text(
        path, "{\"keyframes\": [], \"camera_type\": \"perspective\", \"render_height\": 48,\n"
              " \"render_width\": 64, \"fps\": 24, \"seconds\": 0.125, \"smoothness_value\": 0.5,\n"
              " \"camera_path\": [\n"
              "  {\"camera_to_world\": [1,0,0,0.5, 0,1,0,0, 0,0,1,4, 0,0,0,1], \"fov\": 50,\n"
              "   \"aspect\": 1.3333333},\n"
              "  {\"camera_to_world\": [[1,0,0,0],[0,0,-1,-4],[0,1,0,0],[0,0,0,1]], \"fov\": 60,\n"
              "   \"aspect\": 1.3333333},\n"
              "  {\"camera_to_world\": [0.7071068,-0.7071068,0,1, 0.7071068,0.7071068,0,2,"
              " 0,0,1,3, 0,0,0,1], \"fov\": 40, \"aspect\": 1.3333333}]}\n");
    nrf_camera_path cp;
    assert_int_equal(nrf_camera_path_read(path, 10, 10, &cp), NRF_OK);
    assert_int_equal(cp.n, 3);
    assert_int_equal(cp.w, 64);
    assert_int_equal(cp.h, 48);
    assert_true(cp.fps == 24 && cp.seconds == 0.125);
    const double fov[3] = {50, 60, 40};
    const float want[3][12] = {
        {1, 0, 0, 0.5f, 0, 1, 0, 0, 0, 0, 1, 4},
        {1, 0, 0, 0, 0, 0, -1, -4, 0, 1, 0, 0},
        {0.7071068f, -0.7071068f, 0, 1, 0.7071068f, 0.7071068f, 0, 2, 0, 0, 1, 3}};
    for (int k = 0; k < 3; k++) {
        const nrf_camera *c = &cp.cams[k];
        double fy = 0.5 * 48 / tan(0.5 * fov[k] * M_PI / 180);
        assert_true(fabs(c->fy - fy) < 1e-3);
        assert_true(fabs(c->fx - fy) < 1e-3);
        assert_int_equal(c->w, 64);
        assert_int_equal(c->h, 48);
        assert_true(c->cx == 32.0f && c->cy == 24.0f);
        assert_rigid(c);
        for (int i = 0; i < 12; i++) assert_true(fabsf(c->c2w[i] - want[k][i]) < 1e-6f);
    }
    nrf_camera_path_free(&cp);
    /* no size in the file: the given default */
    write_text(path, "{\"camera_path\": [{\"camera_to_world\": [1,0,0,0, 0,1,0,0, 0,0,1,4, "
                     "0,0,0,1], \"fov\": 90}]}");
    assert_int_equal(nrf_camera_path_read(path, 20, 10, &cp), NRF_OK);
    assert_int_equal(cp.w, 20);
    assert_int_equal(cp.h, 10);
    assert_true(fabsf(cp.cams[0].fy - 5.0f) < 1e-4f);
    nrf_camera_path_free(&cp);
    /* errors name the file (and the entry) */
    snprintf(path, sizeof path, "%s/missing.json", g_dir);
    assert_int_equal(nrf_camera_path_read(path, 10, 10, &cp), NRF_ERR_IO);
    assert_non_null(strstr(nrf_last_error(), path));
    snprintf(path, sizeof path, "%s/broken.json", g_dir);
    write_text(path, "{\"camera_path\": [{\"camera_to_world\": [1,0,0,");
    assert_int_equal(nrf_camera_path_read(path, 10, 10, &cp), NRF_ERR_FORMAT);
    assert_non_null(strstr(nrf_last_error(), path));
    write_text(path, "{\"camera_path\": [{\"camera_to_world\": [1,0,0,0, 0,1,0,0, 0,0,1,4, "
                     "0,0,0,1], \"fov\": 50}, {\"camera_to_world\": [2,0,0,0, 0,2,0,0, 0,0,2,4, "
                     "0,0,0,1], \"fov\": 50}]}");
    assert_int_equal(nrf_camera_path_read(path, 10, 10, &cp), NRF_ERR_FORMAT);
    assert_non_null(strstr(nrf_last_error(), "camera_path[1]"));
    write_text(path, "{\"camera_path\": [{\"camera_to_world\": [1,0,0], \"fov\": 50}]}");
    assert_int_equal(nrf_camera_path_read(path, 10, 10, &cp), NRF_ERR_FORMAT);
    write_text(path, "{\"camera_path\": []}");
    assert_int_equal(nrf_camera_path_read(path, 10, 10, &cp), NRF_ERR_FORMAT);
    write_text(path, "[1, 2]");
    assert_int_equal(nrf_camera_path_read(path, 10, 10, &cp), NRF_ERR_FORMAT);
}

/* Reads a 16-bit grey PNG with libpng's low-level API (the library's reader rounds to 8 bits). */
static uint16_t *read_png16(const char *path, int *w, int *h) {
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    png_structp p = png_create_read_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png_create_info_struct(p);
    if (setjmp(png_jmpbuf(p))) fail_msg("%s: libpng could not read it", path);
    png_init_io(p, f);
    png_read_info(p, info);
    assert_int_equal(png_get_bit_depth(p, info), 16);
    assert_int_equal(png_get_color_type(p, info), PNG_COLOR_TYPE_GRAY);
    *w = (int)png_get_image_width(p, info);
    *h = (int)png_get_image_height(p, info);
    uint16_t *out = malloc(sizeof(uint16_t) * (size_t)*w * *h);
    png_bytep row = malloc((size_t)*w * 2);
    for (int y = 0; y < *h; y++) {
        png_read_row(p, row, NULL);
        for (int x = 0; x < *w; x++)
            out[(size_t)y * *w + x] = (uint16_t)(row[2 * x] << 8 | row[2 * x + 1]);
    }
    png_read_end(p, NULL);
    png_destroy_read_struct(&p, &info, NULL);
    free(row);
    fclose(f);
    return out;
}

static void test_depth16_roundtrip(void **state) {
    (void)state;
    enum { W = 37, H = 23 };
    static float depth[W * H], opac[W * H];
    const float near = 2.0f, far = 6.0f;
    for (int i = 0; i < W * H; i++) {
        float z = near + (far - near) * (float)((i * 7919) % 1000) / 999.0f;
        opac[i] = i % 5 == 0 ? 0.1f : i % 5 == 1 ? 0.75f : 1.0f;
        depth[i] = z * opac[i]; /* the renderer's depth is opacity-weighted */
    }
    char path[512], json[512];
    snprintf(path, sizeof path, "%s/depth_0000.png", g_dir);
    snprintf(json, sizeof json, "%s/depth_scale.json", g_dir);
    float scale = nrf_depth16_scale(far);
    assert_true(fabsf(scale * 65535.0f - far) < 1e-4f);
    assert_int_equal(nrf_write_depth16_png(path, depth, opac, W, H, scale), NRF_OK);
    assert_int_equal(nrf_write_depth_scale_json(json, scale, near, far), NRF_OK);
    char *text;
    assert_int_equal(nrf_read_file(json, 4096, &text, NULL), NRF_OK);
    cJSON *root = cJSON_Parse(text);
    assert_non_null(root);
    double s = cJSON_GetObjectItem(root, "scale_m_per_unit")->valuedouble;
    assert_true(fabs(s - scale) < 1e-9);
    assert_true(cJSON_GetObjectItem(root, "near")->valuedouble == 2.0);
    assert_true(cJSON_GetObjectItem(root, "far")->valuedouble == 6.0);
    cJSON_Delete(root);
    free(text);
    int w, h;
    uint16_t *v = read_png16(path, &w, &h);
    assert_int_equal(w, W);
    assert_int_equal(h, H);
    for (int i = 0; i < W * H; i++) {
        if (opac[i] <= NRF_DEPTH_OPACITY_MIN) {
            assert_int_equal(v[i], 0);
            continue;
        }
        double z = depth[i] / opac[i], back = v[i] * s;
        if (fabs(back - z) > 0.5 * s + 1e-6) fail_msg("pixel %d: %g -> %g", i, z, back);
    }
    free(v);
    /* the preview: 8-bit RGB, no-depth pixels black, near and far in different colours */
    snprintf(path, sizeof path, "%s/depth_0000_preview.png", g_dir);
    assert_int_equal(nrf_write_depth_preview_png(path, depth, opac, W, H, near, far), NRF_OK);
    nrf_image img;
    assert_int_equal(nrf_image_read(&img, path, 0), NRF_OK);
    assert_int_equal(img.c, 3);
    assert_true(img.data[0] == 0 && img.data[1] == 0 && img.data[2] == 0);
    assert_true(img.data[3 * 1] + img.data[3 * 1 + 1] + img.data[3 * 1 + 2] > 0);
    nrf_image_free(&img);
    uint8_t cn[3], cf[3];
    nrf_turbo(1.0f, cn);
    nrf_turbo(0.1f, cf);
    assert_true(cn[0] > cn[2] && cf[2] > cf[0]); /* near warm, far cool */
    snprintf(path, sizeof path, "%s/opacity_0000.png", g_dir);
    assert_int_equal(nrf_write_opacity_png(path, opac, W, H), NRF_OK);
    assert_int_equal(nrf_image_read(&img, path, 0), NRF_OK);
    assert_int_equal(img.c, 1);
    assert_int_equal(img.data[0], 26); /* 0.1 */
    assert_int_equal(img.data[2], 255);
    nrf_image_free(&img);
    /* the generic 16-bit writer stores values exactly */
    uint16_t rgb[2 * 3] = {0, 1, 255, 256, 40000, 65535};
    snprintf(path, sizeof path, "%s/rgb16.png", g_dir);
    assert_int_equal(nrf_image_write_png16(path, rgb, 2, 1, 3), NRF_OK);
    assert_int_equal(nrf_image_read(&img, path, 0), NRF_OK); /* rounded to 8 bits on reading */
    assert_int_equal(img.c, 3);
    assert_int_equal(img.data[5], 255);
    assert_int_equal(img.data[4], 156); /* 40000 / 257 */
    nrf_image_free(&img);
}

/* --- through the nerfc binary (env NRF_NERFC, as ctest sets it) ----------------------------- */

static int have_program(const char *name) {
    const char *path = getenv("PATH");
    char buf[4200];
    while (path && *path) {
        const char *e = strchr(path, ':');
        size_t n = e ? (size_t)(e - path) : strlen(path);
        if (n > 0 && n < 4000) {
            snprintf(buf, sizeof buf, "%.*s/%s", (int)n, path, name);
            if (access(buf, X_OK) == 0) return 1;
        }
        path += n + (e ? 1 : 0);
    }
    return 0;
}

static const char *nerfc_path(void) {
    const char *p = getenv("NRF_NERFC");
    return p && p[0] && access(p, X_OK) == 0 ? p : NULL;
}

/* A tiny vanilla model trained for a few steps on the demo scene (once per run). */
static const char *tiny_model(void) {
    static char model[600];
    if (model[0]) return model;
    char data[512], run[512];
    snprintf(data, sizeof data, "%s/demo", g_dir);
    snprintf(run, sizeof run, "%s/run", g_dir);
    nrf_synth_opts so = nrf_test_synth_opts(32, 12, 0, 2);
    so.samples_per_pixel = 1;
    assert_int_equal(nrf_test_synth_write(data, &so), 0);
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = "train";
    nrf_dataset ds;
    assert_int_equal(nrf_dataset_load_blender(&ds, data, &lo), NRF_OK);
    omp_set_num_threads(1); /* tiny work: one thread is fastest, and robust on a busy host */
    nrf_config c;
    nrf_config_default(&c, "vanilla");
    c.width = 32;
    c.n_coarse = 16;
    c.n_fine = 16;
    c.rays_per_batch = 256;
    c.chunk = 128;
    c.steps = 20;
    c.seed = 1;
    nrf_model m;
    assert_int_equal(nrf_model_create(&m, &c, NRF_GEOM(ds.near, ds.far, NULL, c.chunk, 0), 1),
                     NRF_OK);
    nrf_model_init_params(&m, c.seed);
    m.views.w = 32, m.views.h = 32, m.views.focal = ds.cams[0].fx;
    m.views.radius = 4.0f, m.views.elevation = 0.6f;
    nrf_train_job job;
    memset(&job, 0, sizeof job);
    job.t_start = nrf_now();
    job.out_dir = run;
    job.quiet = 1;
    assert_int_equal(nrf_train_run(&m, &ds, &job), NRF_OK);
    nrf_model_free(&m);
    nrf_dataset_free(&ds);
    snprintf(model, sizeof model, "%s/model.nrf", run);
    return model;
}

static int run_cmd(const char *cmd) {
    int st = system(cmd);
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

static int no_temporaries(const char *dir) {
    DIR *d = opendir(dir);
    if (!d) return 1;
    struct dirent *e;
    int ok = 1;
    while ((e = readdir(d)))
        if (strstr(e->d_name, ".tmp.")) ok = 0;
    closedir(d);
    return ok;
}

static void test_cli_depth_opacity(void **state) {
    (void)state;
    const char *nerfc = nerfc_path();
    if (!nerfc) fail_msg("NRF_NERFC does not name the nerfc program (ctest sets it)");
    const char *model = tiny_model();
    char out[512], cmd[4096], path[700];
    snprintf(out, sizeof out, "%s/frames", g_dir);
    snprintf(cmd, sizeof cmd,
             "OMP_NUM_THREADS=1 '%s' render --model '%s' --spiral 3 --width 24 --depth --opacity "
             "--out '%s' 2>'%s/render.log'",
             nerfc, model, out, g_dir);
    if (run_cmd(cmd) != 0) fail_msg("%s failed", cmd);
    static const char *names[] = {"0000.png",         "0002.png",
                                  "depth_0002.png",   "depth_0002_preview.png",
                                  "opacity_0002.png", "depth_scale.json"};
    for (size_t i = 0; i < sizeof names / sizeof *names; i++) {
        snprintf(path, sizeof path, "%s/%s", out, names[i]);
        if (!nrf_file_exists(path)) fail_msg("%s was not written", path);
    }
    snprintf(path, sizeof path, "%s/0001.png", out);
    int w, h;
    assert_int_equal(nrf_image_size(path, &w, &h), NRF_OK);
    assert_int_equal(w, 24);
    assert_int_equal(h, 24);
    snprintf(path, sizeof path, "%s/depth_0001.png", out);
    free(read_png16(path, &w, &h));
    assert_int_equal(w, 24);
    assert_true(no_temporaries(out));
}

static void test_cli_video_frames(void **state) {
    (void)state;
    const char *nerfc = nerfc_path();
    if (!nerfc) fail_msg("NRF_NERFC does not name the nerfc program (ctest sets it)");
    if (!have_program("ffmpeg") || !have_program("ffprobe"))
        NRF_SKIP("render --video: ffmpeg/ffprobe not on PATH (sh scripts/install-deps.sh)");
    const char *model = tiny_model();
    char vdir[512], video[600], cmd[4096];
    snprintf(vdir, sizeof vdir, "%s/video", g_dir);
    snprintf(video, sizeof video, "%s/X.mp4", vdir);
    snprintf(cmd, sizeof cmd,
             "OMP_NUM_THREADS=1 '%s' render --model '%s' --orbit 12 --width 32 --height 32 "
             "--video '%s' 2>'%s/video.log'",
             nerfc, model, video, g_dir);
    if (run_cmd(cmd) != 0) fail_msg("%s failed", cmd);
    assert_true(nrf_file_exists(video));
    assert_true(no_temporaries(vdir));
    snprintf(cmd, sizeof cmd,
             "ffprobe -v error -count_frames -select_streams v:0 -show_entries "
             "stream=nb_read_frames -of csv=p=0 '%s'",
             video);
    FILE *p = popen(cmd, "r");
    assert_non_null(p);
    char line[128] = {0};
    if (!fgets(line, sizeof line, p)) line[0] = 0;
    assert_int_equal(pclose(p), 0);
    if (atoi(line) != 12) fail_msg("ffprobe counted %s frames, expected 12", line);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_orbit),
        cmocka_unit_test(test_spiral),
        cmocka_unit_test(test_interpolate),
        cmocka_unit_test(test_camera_path_json),
        cmocka_unit_test(test_depth16_roundtrip),
        cmocka_unit_test(test_cli_depth_opacity),
        cmocka_unit_test(test_cli_video_frames),
    };
    return nrf_run_tests(tests, setup, teardown);
}
