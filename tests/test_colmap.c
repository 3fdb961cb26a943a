/* COLMAP sparse-model parser (scene/colmap.h): the same model written here in binary and in text
 * form loads to identical frames; every supported camera model maps to the right intrinsics and
 * distortion; poses follow COLMAP's projection convention (a projected world point lies on the
 * ray nrf_camera_ray gives for its pixel); model folders are found; broken files (truncated at
 * every length, huge counts, unknown models, bad references, non-finite values, missing fields,
 * empty files, random corruption) are refused with a message naming the file. All files live in
 * a mkdtemp folder that is removed at the end. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/status.h"
#include "scene/camera.h"
#include "scene/colmap.h"
#include "scene/desc.h"
#include "scene/load.h"
#include "io/image.h"

#include <ftw.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

/* Paths here are short (a mkdtemp folder plus a few names); the buffers are generous. */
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
    snprintf(g_dir, sizeof g_dir, "%s/nrf_colmap_XXXXXX", base && *base ? base : "/tmp");
    if (!mkdtemp(g_dir)) return -1;
    return 0;
}

static int teardown_dir(void **state) {
    (void)state;
    nftw(g_dir, rm_cb, 16, FTW_DEPTH | FTW_PHYS);
    return 0;
}

/* g_dir + "/" + name, created as a folder. */
static const char *subdir(char *buf, size_t cap, const char *name) {
    snprintf(buf, cap, "%s/%s", g_dir, name);
    char tmp[4200];
    snprintf(tmp, sizeof tmp, "%s", buf);
    for (char *p = tmp + strlen(g_dir) + 1; *p; p++)
        if (*p == '/') {
            *p = 0;
            mkdir(tmp, 0755);
            *p = '/';
        }
    if (mkdir(tmp, 0755) != 0) {
        struct stat st;
        assert_int_equal(stat(tmp, &st), 0);
        assert_true(S_ISDIR(st.st_mode));
    }
    return buf;
}

static void write_file(const char *dir, const char *name, const void *data, size_t n) {
    char path[4200];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    if (n) assert_int_equal(fwrite(data, 1, n, f), n);
    assert_int_equal(fclose(f), 0);
}

static void remove_file(const char *dir, const char *name) {
    char path[4200];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    remove(path);
}

/* ------------------------------------------------------------------------ byte builders */

typedef struct {
    unsigned char *p;
    size_t n, cap;
} bbuf;

static void bput(bbuf *b, const void *src, size_t n) {
    if (b->n + n > b->cap) {
        size_t cap = b->cap ? b->cap : 256;
        while (cap < b->n + n) cap *= 2;
        b->p = realloc(b->p, cap);
        assert_non_null(b->p);
        b->cap = cap;
    }
    memcpy(b->p + b->n, src, n);
    b->n += n;
}

static void bu32(bbuf *b, uint32_t v) {
    unsigned char q[4];
    for (int i = 0; i < 4; i++) q[i] = (unsigned char)(v >> (8 * i));
    bput(b, q, 4);
}

static void bu64(bbuf *b, uint64_t v) {
    unsigned char q[8];
    for (int i = 0; i < 8; i++) q[i] = (unsigned char)(v >> (8 * i));
    bput(b, q, 8);
}

static void bf64(bbuf *b, double v) {
    uint64_t u;
    memcpy(&u, &v, 8);
    bu64(b, u);
}

static void bprintf(bbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void bprintf(bbuf *b, const char *fmt, ...) {
    char tmp[8192];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(tmp, sizeof tmp, fmt, ap);
    va_end(ap);
    assert_true(n >= 0 && (size_t)n < sizeof tmp);
    bput(b, tmp, (size_t)n);
}

static void patch_u64(bbuf *b, size_t off, uint64_t v) {
    assert_true(off + 8 <= b->n);
    for (int i = 0; i < 8; i++) b->p[off + i] = (unsigned char)(v >> (8 * i));
}

static void patch_u32(bbuf *b, size_t off, uint32_t v) {
    assert_true(off + 4 <= b->n);
    for (int i = 0; i < 4; i++) b->p[off + i] = (unsigned char)(v >> (8 * i));
}

static void patch_f64(bbuf *b, size_t off, double v) {
    uint64_t u;
    memcpy(&u, &v, 8);
    patch_u64(b, off, u);
}

static bbuf bdup(const bbuf *b) {
    bbuf c = {0, 0, 0};
    bput(&c, b->p, b->n);
    return c;
}

/* ------------------------------------------------------------------------- test models */

static const char *k_model_names[] = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL",
                                      "RADIAL",         "OPENCV",  "OPENCV_FISHEYE"};
static const int k_model_np[] = {3, 4, 4, 5, 8, 8};

typedef struct {
    uint32_t id;
    int model;
    uint64_t w, h;
    double p[8];
} tcam;

typedef struct {
    uint32_t id;
    double q[4], t[3];
    uint32_t cam;
    const char *name;
    int n2d;
} timg;

typedef struct {
    uint64_t id;
    double x[3];
    unsigned char rgb[3];
    double err;
    int tl;
} tpt;

typedef struct {
    int nc, ni, np;
    tcam c[8];
    timg i[8];
    tpt p[32];
} tmodel;

static void axis_angle_quat(double ax, double ay, double az, double a, double q[4]) {
    double n = sqrt(ax * ax + ay * ay + az * az);
    q[0] = cos(a / 2);
    q[1] = sin(a / 2) * ax / n;
    q[2] = sin(a / 2) * ay / n;
    q[3] = sin(a / 2) * az / n;
}

/* 3 cameras (OPENCV, SIMPLE_RADIAL, PINHOLE), 5 images out of name order, 20 points. */
static void make_model(tmodel *m) {
    memset(m, 0, sizeof *m);
    m->nc = 3;
    m->c[0] = (tcam){1, 4, 640, 480, {500.5, 501.25, 320.1, 239.7, -0.1, 0.01, 0.001, -0.0005}};
    m->c[1] = (tcam){7, 2, 800, 600, {700.3, 400.0, 300.5, 0.05}};
    m->c[2] = (tcam){3, 1, 1024, 768, {900.0, 905.5, 512.25, 383.75}};
    static const char *names[5] = {"frame_003.jpg", "frame_001.jpg", "sub/frame_002.jpg",
                                   "frame_000.jpg", "frame_004.png"};
    static const uint32_t ids[5] = {10, 2, 33, 1, 5}, cams[5] = {1, 7, 3, 1, 7};
    static const int n2d[5] = {3, 0, 4, 1, 2};
    m->ni = 5;
    for (int i = 0; i < 5; i++) {
        timg *im = &m->i[i];
        im->id = ids[i];
        axis_angle_quat(0.3 + i, -0.7 + 0.2 * i, 1.1 - 0.3 * i, 0.4 + 0.9 * i, im->q);
        im->t[0] = 0.3 * i - 1.0 / 3.0;
        im->t[1] = 0.1 * i * i + 0.123456789;
        im->t[2] = 2.5 + i * 0.7;
        im->cam = cams[i];
        im->name = names[i];
        im->n2d = n2d[i];
    }
    m->np = 20;
    for (int i = 0; i < 20; i++) {
        tpt *p = &m->p[i];
        p->id = 100 + 3 * (uint64_t)i;
        p->x[0] = 3 * sin(i);
        p->x[1] = 2 * cos(1.3 * i);
        p->x[2] = 0.25 * i - 1.0 / 7.0;
        p->rgb[0] = (unsigned char)(10 * i);
        p->rgb[1] = (unsigned char)(255 - 5 * i);
        p->rgb[2] = 7;
        p->err = 0.5 + 0.01 * i;
        p->tl = i % 4;
    }
}

static void cameras_bin(const tmodel *m, bbuf *b) {
    bu64(b, (uint64_t)m->nc);
    for (int i = 0; i < m->nc; i++) {
        const tcam *c = &m->c[i];
        bu32(b, c->id);
        bu32(b, (uint32_t)c->model);
        bu64(b, c->w);
        bu64(b, c->h);
        for (int k = 0; k < k_model_np[c->model]; k++) bf64(b, c->p[k]);
    }
}

static void images_bin(const tmodel *m, bbuf *b) {
    bu64(b, (uint64_t)m->ni);
    for (int i = 0; i < m->ni; i++) {
        const timg *im = &m->i[i];
        bu32(b, im->id);
        for (int k = 0; k < 4; k++) bf64(b, im->q[k]);
        for (int k = 0; k < 3; k++) bf64(b, im->t[k]);
        bu32(b, im->cam);
        bput(b, im->name, strlen(im->name) + 1);
        bu64(b, (uint64_t)im->n2d);
        for (int k = 0; k < im->n2d; k++) {
            bf64(b, 10.5 + k);
            bf64(b, 20.25 * k);
            bu64(b, k % 2 ? (uint64_t)-1 : (uint64_t)(100 + 3 * k));
        }
    }
}

static void points_bin(const tmodel *m, bbuf *b) {
    bu64(b, (uint64_t)m->np);
    for (int i = 0; i < m->np; i++) {
        const tpt *p = &m->p[i];
        bu64(b, p->id);
        for (int k = 0; k < 3; k++) bf64(b, p->x[k]);
        bput(b, p->rgb, 3);
        bf64(b, p->err);
        bu64(b, (uint64_t)p->tl);
        for (int k = 0; k < p->tl; k++) {
            bu32(b, m->i[k % m->ni].id);
            bu32(b, (uint32_t)k);
        }
    }
}

/* COLMAP's text layout (as written by model_converter), with optional CRLF line ends. */
static void cameras_txt(const tmodel *m, bbuf *b, const char *nl) {
    bprintf(b, "# Camera list with one line of data per camera:%s", nl);
    bprintf(b, "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]%s", nl);
    bprintf(b, "# Number of cameras: %d%s", m->nc, nl);
    for (int i = 0; i < m->nc; i++) {
        const tcam *c = &m->c[i];
        bprintf(b, "%u %s %llu %llu", (unsigned)c->id, k_model_names[c->model],
                (unsigned long long)c->w, (unsigned long long)c->h);
        for (int k = 0; k < k_model_np[c->model]; k++) bprintf(b, " %.17g", c->p[k]);
        bprintf(b, "%s", nl);
    }
}

static void images_txt(const tmodel *m, bbuf *b, const char *nl) {
    bprintf(b, "# Image list with two lines of data per image:%s", nl);
    bprintf(b, "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME%s", nl);
    bprintf(b, "#   POINTS2D[] as (X, Y, POINT3D_ID)%s", nl);
    bprintf(b, "# Number of images: %d, mean observations per image: 2%s", m->ni, nl);
    for (int i = 0; i < m->ni; i++) {
        const timg *im = &m->i[i];
        bprintf(b, "%u", (unsigned)im->id);
        for (int k = 0; k < 4; k++) bprintf(b, " %.17g", im->q[k]);
        for (int k = 0; k < 3; k++) bprintf(b, " %.17g", im->t[k]);
        bprintf(b, " %u %s%s", (unsigned)im->cam, im->name, nl);
        for (int k = 0; k < im->n2d; k++)
            bprintf(b, "%s%.17g %.17g %lld", k ? " " : "", 10.5 + k, 20.25 * k,
                    k % 2 ? -1LL : (long long)(100 + 3 * k));
        bprintf(b, "%s", nl);
    }
}

static void points_txt(const tmodel *m, bbuf *b, const char *nl) {
    bprintf(b, "# 3D point list with one line of data per point:%s", nl);
    bprintf(b, "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)%s", nl);
    bprintf(b, "# Number of points: %d, mean track length: 1.5%s", m->np, nl);
    for (int i = 0; i < m->np; i++) {
        const tpt *p = &m->p[i];
        bprintf(b, "%llu %.17g %.17g %.17g %d %d %d %.17g", (unsigned long long)p->id, p->x[0],
                p->x[1], p->x[2], p->rgb[0], p->rgb[1], p->rgb[2], p->err);
        for (int k = 0; k < p->tl; k++) bprintf(b, " %u %d", (unsigned)m->i[k % m->ni].id, k);
        bprintf(b, "%s", nl);
    }
}

static void write_bbuf(const char *dir, const char *name, const bbuf *b) {
    write_file(dir, name, b->p, b->n);
}

static void write_model_bin(const char *dir, const tmodel *m, int with_points) {
    bbuf b[3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
    cameras_bin(m, &b[0]);
    images_bin(m, &b[1]);
    write_bbuf(dir, "cameras.bin", &b[0]);
    write_bbuf(dir, "images.bin", &b[1]);
    if (with_points) {
        points_bin(m, &b[2]);
        write_bbuf(dir, "points3D.bin", &b[2]);
    }
    for (int i = 0; i < 3; i++) free(b[i].p);
}

static void write_model_txt(const char *dir, const tmodel *m, int with_points, const char *nl) {
    bbuf b[3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
    cameras_txt(m, &b[0], nl);
    images_txt(m, &b[1], nl);
    write_bbuf(dir, "cameras.txt", &b[0]);
    write_bbuf(dir, "images.txt", &b[1]);
    if (with_points) {
        points_txt(m, &b[2], nl);
        write_bbuf(dir, "points3D.txt", &b[2]);
    }
    for (int i = 0; i < 3; i++) free(b[i].p);
}

/* ------------------------------------------------------------------------ expectations */

static const tcam *model_cam(const tmodel *m, uint32_t id) {
    for (int i = 0; i < m->nc; i++)
        if (m->c[i].id == id) return &m->c[i];
    fail_msg("no camera %u in the test model", (unsigned)id);
    return NULL;
}

/* The frame the spec asks for, written out independently of the parser. */
static void expected_frame(const tmodel *m, const timg *im, const char *image_dir, nrf_frame *f) {
    memset(f, 0, sizeof *f);
    const tcam *c = model_cam(m, im->cam);
    const double *p = c->p;
    static char path[8][4200];
    static int slot;
    char *img = path[slot++ % 8];
    snprintf(img, 4200, "%s/%s", image_dir, im->name);
    f->image = img;
    f->w = (int)c->w;
    f->h = (int)c->h;
    f->split = NRF_SPLIT_ANY;
    switch (c->model) {
    case 0:
        f->fx = f->fy = p[0], f->cx = p[1], f->cy = p[2], f->model = NRF_CAM_PINHOLE;
        break;
    case 1:
        f->fx = p[0], f->fy = p[1], f->cx = p[2], f->cy = p[3], f->model = NRF_CAM_PINHOLE;
        break;
    case 2:
        f->fx = f->fy = p[0], f->cx = p[1], f->cy = p[2], f->k[0] = p[3];
        f->model = NRF_CAM_OPENCV;
        break;
    case 3:
        f->fx = f->fy = p[0], f->cx = p[1], f->cy = p[2], f->k[0] = p[3], f->k[1] = p[4];
        f->model = NRF_CAM_OPENCV;
        break;
    case 4:
        f->fx = p[0], f->fy = p[1], f->cx = p[2], f->cy = p[3];
        f->k[0] = p[4], f->k[1] = p[5], f->p[0] = p[6], f->p[1] = p[7];
        f->model = NRF_CAM_OPENCV;
        break;
    case 5:
        f->fx = p[0], f->fy = p[1], f->cx = p[2], f->cy = p[3];
        for (int k = 0; k < 4; k++) f->k[k] = p[4 + k];
        f->model = NRF_CAM_FISHEYE;
        break;
    }
    nrf_colmap_to_c2w(im->q, im->t, f->c2w);
}

static void assert_frame_equal(const nrf_frame *a, const nrf_frame *b, double pose_tol) {
    assert_non_null(a->image);
    assert_non_null(b->image);
    assert_string_equal(a->image, b->image);
    assert_null(a->mask);
    assert_null(b->mask);
    for (int i = 0; i < 16; i++)
        if (!(fabs(a->c2w[i] - b->c2w[i]) <= pose_tol))
            fail_msg("%s: c2w[%d] %.17g vs %.17g", a->image, i, a->c2w[i], b->c2w[i]);
    assert_true(a->fx == b->fx && a->fy == b->fy && a->cx == b->cx && a->cy == b->cy);
    assert_int_equal(a->w, b->w);
    assert_int_equal(a->h, b->h);
    assert_int_equal(a->model, b->model);
    for (int i = 0; i < 4; i++) assert_true(a->k[i] == b->k[i]);
    assert_true(a->p[0] == b->p[0] && a->p[1] == b->p[1]);
    assert_int_equal(a->split, b->split);
    assert_true(a->near == b->near && a->far == b->far);
}

static int cmp_name(const void *a, const void *b) {
    return strcmp((*(const timg *const *)a)->name, (*(const timg *const *)b)->name);
}

/* d holds m's images in name order, as the spec says. */
static void assert_desc_matches(const nrf_scene_desc *d, const tmodel *m, const char *image_dir,
                                int with_points) {
    assert_string_equal(d->format, "colmap");
    assert_int_equal(d->n, m->ni);
    const timg *order[8];
    for (int i = 0; i < m->ni; i++) order[i] = &m->i[i];
    qsort(order, (size_t)m->ni, sizeof order[0], cmp_name);
    for (int i = 0; i < m->ni; i++) {
        nrf_frame want;
        expected_frame(m, order[i], image_dir, &want);
        assert_frame_equal(&d->frames[i], &want, 1e-12);
        assert_int_equal(nrf_check_rigid(d->frames[i].c2w, 1e-9), NRF_OK);
    }
    if (!with_points) {
        assert_int_equal(d->n_points, 0);
        assert_null(d->points);
        return;
    }
    assert_int_equal(d->n_points, (size_t)m->np);
    for (int i = 0; i < m->np; i++)
        for (int k = 0; k < 3; k++) assert_true(d->points[i * 3 + k] == (float)m->p[i].x[k]);
}

static void load_ok(nrf_scene_desc *d, const char *dir, const char *image_dir) {
    nrf_status s = nrf_colmap_load(d, dir, image_dir);
    if (s != NRF_OK) fail_msg("%s: %s", dir, nrf_last_error());
}

/* ------------------------------------------------------------------------------- tests */

/* (1) The same model in binary and in text form (as model_converter would write it) loads to
 * the same frames and points. */
/* Rotation matrix (row-major) to a unit quaternion (w, x, y, z). */
static void mat_quat(const double R[9], double q[4]) {
    double tr = R[0] + R[4] + R[8];
    if (tr > 0) {
        double s = 2 * sqrt(1 + tr);
        q[0] = s / 4, q[1] = (R[7] - R[5]) / s, q[2] = (R[2] - R[6]) / s, q[3] = (R[3] - R[1]) / s;
    } else if (R[0] > R[4] && R[0] > R[8]) {
        double s = 2 * sqrt(1 + R[0] - R[4] - R[8]);
        q[0] = (R[7] - R[5]) / s, q[1] = s / 4, q[2] = (R[1] + R[3]) / s, q[3] = (R[2] + R[6]) / s;
    } else if (R[4] > R[8]) {
        double s = 2 * sqrt(1 + R[4] - R[0] - R[8]);
        q[0] = (R[2] - R[6]) / s, q[1] = (R[1] + R[3]) / s, q[2] = s / 4, q[3] = (R[5] + R[7]) / s;
    } else {
        double s = 2 * sqrt(1 + R[8] - R[0] - R[4]);
        q[0] = (R[3] - R[1]) / s, q[1] = (R[2] + R[6]) / s, q[2] = (R[5] + R[7]) / s, q[3] = s / 4;
    }
}

/* The sparse points each training view sees (its tracks), projected into it: the ray through
 * each keypoint (through the camera's distortion, inverted by the ray generator) passes through
 * its point at the stored distance. Four views on a circle around 12 points, OPENCV and
 * SIMPLE_RADIAL cameras; every point is in the track of views 0, 1 and 3 only. */
static void test_sparse_keypoints(void **state) {
    (void)state;
    tmodel m;
    memset(&m, 0, sizeof m);
    m.nc = 2;
    m.c[0] = (tcam){1, 4, 64, 48, {60, 61, 32.5, 23.5, -0.05, 0.01, 0.002, -0.001}};
    m.c[1] = (tcam){2, 2, 64, 48, {58, 31, 24.5, 0.04}};
    m.ni = 4;
    static const char *names[4] = {"v0.png", "v1.png", "v2.png", "v3.png"};
    const double centre[3] = {1, 2, 0.5};
    for (int i = 0; i < 4; i++) {
        double a = 2 * M_PI * i / 4 + 0.3;
        double eye[3] = {centre[0] + 3 * cos(a), centre[1] + 3 * sin(a), centre[2] + 1};
        double z[3] = {centre[0] - eye[0], centre[1] - eye[1], centre[2] - eye[2]}; /* forward */
        double nz = sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
        for (int k = 0; k < 3; k++) z[k] /= nz;
        double up[3] = {0, 0, -1}; /* COLMAP's y points down */
        double x[3] = {up[1] * z[2] - up[2] * z[1], up[2] * z[0] - up[0] * z[2],
                       up[0] * z[1] - up[1] * z[0]};
        double nx = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
        for (int k = 0; k < 3; k++) x[k] /= nx;
        double y[3] = {z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2],
                       z[0] * x[1] - z[1] * x[0]};
        double R[9] = {x[0], x[1], x[2], y[0], y[1], y[2], z[0], z[1], z[2]}; /* world -> cam */
        timg *im = &m.i[i];
        im->id = (uint32_t)(7 + 2 * i);
        mat_quat(R, im->q);
        for (int r = 0; r < 3; r++)
            im->t[r] = -(R[r * 3] * eye[0] + R[r * 3 + 1] * eye[1] + R[r * 3 + 2] * eye[2]);
        im->cam = (uint32_t)(1 + i % 2);
        im->name = names[i];
    }
    m.np = 12;
    for (int i = 0; i < 12; i++) {
        tpt *p = &m.p[i];
        p->id = 500 + (uint64_t)i;
        p->x[0] = centre[0] + 0.4 * sin(1.7 * i);
        p->x[1] = centre[1] + 0.4 * cos(1.1 * i);
        p->x[2] = centre[2] + 0.05 * i - 0.3;
        p->err = 0.5;
        p->tl = 0; /* written below: views 0, 1, 3 */
    }
    char dir[4200], sp[4300], img[4300];
    subdir(dir, sizeof dir, "kp");
    snprintf(sp, sizeof sp, "%s/sparse", dir);
    mkdir(sp, 0755);
    snprintf(sp, sizeof sp, "%s/sparse/0", dir);
    mkdir(sp, 0755);
    bbuf b[3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
    cameras_bin(&m, &b[0]);
    images_bin(&m, &b[1]);
    bu64(&b[2], (uint64_t)m.np);
    for (int i = 0; i < m.np; i++) {
        bu64(&b[2], m.p[i].id);
        for (int k = 0; k < 3; k++) bf64(&b[2], m.p[i].x[k]);
        bput(&b[2], "\1\2\3", 3);
        bf64(&b[2], 0.5);
        bu64(&b[2], 3);
        static const int seen[3] = {0, 1, 3};
        for (int k = 0; k < 3; k++) bu32(&b[2], m.i[seen[k]].id), bu32(&b[2], 0);
    }
    write_bbuf(sp, "cameras.bin", &b[0]);
    write_bbuf(sp, "images.bin", &b[1]);
    write_bbuf(sp, "points3D.bin", &b[2]);
    for (int i = 0; i < 3; i++) free(b[i].p);
    snprintf(img, sizeof img, "%s/images", dir);
    mkdir(img, 0755);
    nrf_image im;
    assert_int_equal(nrf_image_alloc(&im, 64, 48, 3), NRF_OK);
    memset(im.data, 128, 64 * 48 * 3);
    for (int i = 0; i < 4; i++) {
        char p[4400];
        snprintf(p, sizeof p, "%s/%s", img, names[i]);
        assert_int_equal(nrf_image_write_png(p, &im), NRF_OK);
    }
    nrf_image_free(&im);
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.holdout_every = 3; /* views 0 and 3 are held out: 1 and 2 train */
    nrf_dataset ds;
    nrf_status s = nrf_dataset_load(&ds, dir, &o);
    if (s != NRF_OK) fail_msg("%s", nrf_last_error());
    assert_int_equal(ds.n, 2);
    assert_non_null(ds.kp);
    /* view 1 sees all 12 points, view 2 none (not in any track) */
    assert_int_equal(ds.kp_off[1] - ds.kp_off[0], 12);
    assert_int_equal(ds.kp_off[2] - ds.kp_off[1], 0);
    for (size_t e = 0; e < ds.kp_off[1]; e++) {
        const float *kp = ds.kp + 3 * e;
        float oo[3], dd[3];
        nrf_camera_ray(&ds.cams[0], kp[0], kp[1], oo, dd);
        float q[3] = {oo[0] + kp[2] * dd[0], oo[1] + kp[2] * dd[1], oo[2] + kp[2] * dd[2]};
        double best = 1e9;
        for (int i = 0; i < m.np; i++) {
            double pm[3];
            for (int r = 0; r < 3; r++)
                pm[r] = ds.xform[r * 4] * m.p[i].x[0] + ds.xform[r * 4 + 1] * m.p[i].x[1] +
                        ds.xform[r * 4 + 2] * m.p[i].x[2] + ds.xform[r * 4 + 3];
            double e2 = 0;
            for (int r = 0; r < 3; r++) e2 += (q[r] - pm[r]) * (q[r] - pm[r]);
            if (e2 < best) best = e2;
        }
        if (!(sqrt(best) < 1e-3)) fail_msg("keypoint %zu misses its point by %g", e, sqrt(best));
    }
    nrf_dataset_free(&ds);
}

static void test_bin_text_same(void **state) {
    (void)state;
    tmodel m;
    make_model(&m);
    char bdir[4200], tdir[4200], cdir[4200];
    subdir(bdir, sizeof bdir, "same/bin");
    subdir(tdir, sizeof tdir, "same/txt");
    subdir(cdir, sizeof cdir, "same/crlf");
    write_model_bin(bdir, &m, 1);
    write_model_txt(tdir, &m, 1, "\n");
    write_model_txt(cdir, &m, 1, "\r\n");
    {
        /* ... and a UTF-8 byte order mark in front of cameras.txt */
        bbuf c = {0, 0, 0};
        bput(&c, "\xEF\xBB\xBF", 3);
        cameras_txt(&m, &c, "\r\n");
        write_bbuf(cdir, "cameras.txt", &c);
        free(c.p);
    }
    const char *imgs = "/data/scene/images";
    nrf_scene_desc db, dt, dc;
    load_ok(&db, bdir, imgs);
    load_ok(&dt, tdir, imgs);
    load_ok(&dc, cdir, imgs);
    assert_desc_matches(&db, &m, imgs, 1);
    assert_desc_matches(&dt, &m, imgs, 1);
    assert_desc_matches(&dc, &m, imgs, 1);
    assert_int_equal(db.n, dt.n);
    for (int i = 0; i < db.n; i++) {
        assert_frame_equal(&db.frames[i], &dt.frames[i], 1e-9);
        assert_frame_equal(&db.frames[i], &dc.frames[i], 1e-9);
    }
    assert_int_equal(db.n_points, dt.n_points);
    assert_memory_equal(db.points, dt.points, db.n_points * 3 * sizeof(float));
    /* the tracks: which images see each point, the same from both forms */
    assert_non_null(db.track_off);
    assert_non_null(dt.track_off);
    for (int i = 0; i < m.np; i++) {
        assert_int_equal(db.track_off[i + 1] - db.track_off[i], m.p[i].tl);
        assert_int_equal(dt.track_off[i + 1] - dt.track_off[i], m.p[i].tl);
        for (int k = 0; k < m.p[i].tl; k++) {
            assert_int_equal(db.track_img[db.track_off[i] + k], m.i[k % m.ni].id);
            assert_int_equal(dt.track_img[dt.track_off[i] + k], m.i[k % m.ni].id);
        }
    }
    for (int i = 0; i < db.n; i++) assert_true(db.frames[i].src_id > 0);
    /* sorted by name; the subfolder name survives */
    assert_string_equal(db.frames[0].image, "/data/scene/images/frame_000.jpg");
    assert_string_equal(db.frames[4].image, "/data/scene/images/sub/frame_002.jpg");
    /* OPENCV camera 1 (frame_000): k1 k2 p1 p2 */
    assert_int_equal(db.frames[0].model, NRF_CAM_OPENCV);
    assert_true(db.frames[0].k[0] == -0.1 && db.frames[0].k[1] == 0.01);
    assert_true(db.frames[0].p[0] == 0.001 && db.frames[0].p[1] == -0.0005);
    assert_true(db.frames[0].k[2] == 0 && db.frames[0].k[3] == 0);
    nrf_scene_desc_free(&db);
    nrf_scene_desc_free(&dt);
    nrf_scene_desc_free(&dc);

    /* both forms present: binary is preferred (the text here has other focal lengths) */
    tmodel m2 = m;
    for (int i = 0; i < m2.nc; i++) m2.c[i].p[0] += 1;
    write_model_txt(bdir, &m2, 1, "\n");
    load_ok(&db, bdir, imgs);
    assert_desc_matches(&db, &m, imgs, 1);
    nrf_scene_desc_free(&db);
    /* points3D is optional; image_dir may be empty (frame.image = name) */
    remove_file(bdir, "points3D.bin");
    remove_file(bdir, "points3D.txt");
    load_ok(&db, bdir, "");
    assert_int_equal(db.n, 5);
    assert_int_equal(db.n_points, 0);
    assert_null(db.points);
    assert_string_equal(db.frames[0].image, "frame_000.jpg");
    nrf_scene_desc_free(&db);
    /* a header-only (or empty) points3D.txt is a model without points */
    write_file(tdir, "points3D.txt", "# 3D point list\n", 16);
    load_ok(&dt, tdir, imgs);
    assert_int_equal(dt.n_points, 0);
    assert_null(dt.points);
    nrf_scene_desc_free(&dt);
    write_file(tdir, "points3D.txt", "", 0);
    load_ok(&dt, tdir, imgs);
    assert_int_equal(dt.n_points, 0);
    nrf_scene_desc_free(&dt);
}

/* Every supported camera model, binary and text, maps to the documented fields. */
static void test_camera_models(void **state) {
    (void)state;
    tmodel m;
    memset(&m, 0, sizeof m);
    m.nc = 6;
    for (int k = 0; k < 6; k++) {
        tcam *c = &m.c[k];
        c->id = (uint32_t)(20 - k);
        c->model = k;
        c->w = 100 + (uint64_t)k;
        c->h = 50 + 2 * (uint64_t)k;
        for (int i = 0; i < 8; i++) c->p[i] = i < 4 ? 90.0 + 7 * i + k : 0.01 * (i - 3) * (k + 1);
    }
    m.ni = 6;
    static const char *names[6] = {"m0.png", "m1.png", "m2.png", "m3.png", "m4.png", "m5.png"};
    for (int k = 0; k < 6; k++) {
        timg *im = &m.i[k];
        im->id = (uint32_t)k + 1;
        axis_angle_quat(1, 2, 3, 0.1 * k, im->q);
        im->t[2] = 1 + k;
        im->cam = m.c[k].id;
        im->name = names[k];
    }
    char bdir[4200], tdir[4200];
    subdir(bdir, sizeof bdir, "models/bin");
    subdir(tdir, sizeof tdir, "models/txt");
    write_model_bin(bdir, &m, 0);
    write_model_txt(tdir, &m, 0, "\n");
    for (int pass = 0; pass < 2; pass++) {
        nrf_scene_desc d;
        load_ok(&d, pass ? tdir : bdir, "imgs");
        assert_desc_matches(&d, &m, "imgs", 0);
        /* spot checks written out by hand */
        const nrf_frame *f = d.frames;
        assert_int_equal(f[0].model, NRF_CAM_PINHOLE); /* SIMPLE_PINHOLE: f cx cy */
        assert_true(f[0].fx == 90 && f[0].fy == 90 && f[0].cx == 97 && f[0].cy == 104);
        assert_int_equal(f[1].model, NRF_CAM_PINHOLE); /* PINHOLE: fx fy cx cy */
        assert_true(f[1].fx == 91 && f[1].fy == 98 && f[1].cx == 105 && f[1].cy == 112);
        assert_int_equal(f[2].model, NRF_CAM_OPENCV); /* SIMPLE_RADIAL: f cx cy k */
        assert_true(f[2].fx == 92 && f[2].fy == 92 && f[2].k[0] == 113 && f[2].k[1] == 0);
        assert_int_equal(f[3].model, NRF_CAM_OPENCV); /* RADIAL: f cx cy k1 k2 */
        assert_true(f[3].k[0] == 114 && f[3].k[1] == 0.01 * 1 * 4 && f[3].p[0] == 0);
        assert_int_equal(f[4].model, NRF_CAM_OPENCV); /* OPENCV: ... k1 k2 p1 p2 */
        assert_true(f[4].k[0] == 0.01 * 1 * 5 && f[4].p[1] == 0.01 * 4 * 5 && f[4].k[2] == 0);
        assert_int_equal(f[5].model, NRF_CAM_FISHEYE); /* OPENCV_FISHEYE: ... k1 k2 k3 k4 */
        assert_true(f[5].k[3] == 0.01 * 4 * 6 && f[5].p[0] == 0 && f[5].p[1] == 0);
        assert_int_equal(f[5].w, 105);
        assert_int_equal(f[5].h, 60);
        nrf_scene_desc_free(&d);
    }
}

static void rot_to_quat(const double R[9], double q[4]);

/* Camera looking from centre C at target T (OpenCV axes: x right, y down, z forward). */
static void colmap_look_at(const double C[3], const double T[3], const double up[3], double R[9],
                           double q[4], double t[3]) {
    double z[3] = {T[0] - C[0], T[1] - C[1], T[2] - C[2]};
    double n = sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
    for (int i = 0; i < 3; i++) z[i] /= n;
    double x[3] = {z[1] * up[2] - z[2] * up[1], z[2] * up[0] - z[0] * up[2],
                   z[0] * up[1] - z[1] * up[0]};
    n = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    for (int i = 0; i < 3; i++) x[i] /= n;
    double y[3] = {z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]};
    for (int i = 0; i < 3; i++) R[0 * 3 + i] = x[i], R[1 * 3 + i] = y[i], R[2 * 3 + i] = z[i];
    for (int r = 0; r < 3; r++)
        t[r] = -(R[r * 3 + 0] * C[0] + R[r * 3 + 1] * C[1] + R[r * 3 + 2] * C[2]);
    rot_to_quat(R, q);
}

/* Rotation matrix (row-major) -> unit quaternion (w x y z) in Eigen's (COLMAP's) convention,
 * Shepperd's method. */
static void rot_to_quat(const double R[9], double q[4]) {
    double tr = R[0] + R[4] + R[8], s;
    if (tr > 0) {
        s = 2 * sqrt(tr + 1);
        q[0] = s / 4, q[1] = (R[7] - R[5]) / s, q[2] = (R[2] - R[6]) / s, q[3] = (R[3] - R[1]) / s;
    } else if (R[0] > R[4] && R[0] > R[8]) {
        s = 2 * sqrt(1 + R[0] - R[4] - R[8]);
        q[0] = (R[7] - R[5]) / s, q[1] = s / 4, q[2] = (R[1] + R[3]) / s, q[3] = (R[2] + R[6]) / s;
    } else if (R[4] > R[8]) {
        s = 2 * sqrt(1 + R[4] - R[0] - R[8]);
        q[0] = (R[2] - R[6]) / s, q[1] = (R[1] + R[3]) / s, q[2] = s / 4, q[3] = (R[5] + R[7]) / s;
    } else {
        s = 2 * sqrt(1 + R[8] - R[0] - R[4]);
        q[0] = (R[3] - R[1]) / s, q[1] = (R[2] + R[6]) / s, q[2] = (R[5] + R[7]) / s, q[3] = s / 4;
    }
}

/* (2) Pose convention: a world point projected with COLMAP's x_cam = R X + t,
 * u = fx x / z + cx, v = fy y / z + cy lies on the ray nrf_camera_ray gives for (u, v). */
static void test_pose_convention(void **state) {
    (void)state;
    /* identity rotation, t = 0: camera at the origin looking down world +z, y down */
    double q0[4] = {1, 0, 0, 0}, t0[3] = {0, 0, 0}, m0[16];
    nrf_colmap_to_c2w(q0, t0, m0);
    static const double want0[16] = {1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1};
    for (int i = 0; i < 16; i++) assert_true(m0[i] == want0[i]);
    /* +90 degrees about z: Eigen/COLMAP R = [0 -1 0; 1 0 0; 0 0 1] (world to camera), t = 1 2 3:
     * c2w rotation = R^T with its y and z columns negated, centre -R^T t = (-2, 1, -3) */
    double s2 = sqrt(0.5), q1[4] = {s2, 0, 0, s2}, t1[3] = {1, 2, 3}, m1[16];
    nrf_colmap_to_c2w(q1, t1, m1);
    static const double want1[16] = {0, -1, 0, -2, -1, 0, 0, 1, 0, 0, -1, -3, 0, 0, 0, 1};
    for (int i = 0; i < 16; i++)
        if (!(fabs(m1[i] - want1[i]) < 1e-12))
            fail_msg("c2w[%d] = %g, want %g", i, m1[i], want1[i]);
    /* and the test's own matrix -> quaternion helper inverts it */
    {
        static const double Rz[9] = {0, -1, 0, 1, 0, 0, 0, 0, 1};
        double q2[4];
        rot_to_quat(Rz, q2);
        for (int i = 0; i < 4; i++) assert_true(fabs(q2[i] - q1[i]) < 1e-12);
    }

    static const double poses[6][9] = {
        /* centre, target, world up */
        {0, 0, 5, 0, 0, 0, 0, 1, 0},   {3, -2, 1, 0.5, 0.2, -0.3, 0, 0, 1},
        {-1, 4, -3, 0, 0, 0, 0, 1, 0}, {0, 0, -5, 0, 0, 0, 0, 1, 0}, /* R = diag(-1,-1,1) */
        {2, 0, 0, 0, 0, 0, 0, -1, 0},  {0.1, -6, 0.2, 0.3, 0.4, -0.2, 1, 0, 0}};
    tmodel m;
    memset(&m, 0, sizeof m);
    m.nc = 1;
    m.c[0] = (tcam){4, 1, 640, 480, {600.0, 580.0, 320.5, 240.25}};
    m.ni = 6;
    static const char *names[6] = {"p0.png", "p1.png", "p2.png", "p3.png", "p4.png", "p5.png"};
    double R[6][9];
    for (int k = 0; k < 6; k++) {
        timg *im = &m.i[k];
        im->id = (uint32_t)k + 1;
        im->cam = 4;
        im->name = names[k];
        colmap_look_at(poses[k], poses[k] + 3, poses[k] + 6, R[k], im->q, im->t);
    }
    assert_true(fabs(m.i[3].q[0]) < 1e-12); /* the w = 0 branch of the quaternion is covered */
    char dir[4200];
    subdir(dir, sizeof dir, "pose");
    write_model_bin(dir, &m, 0);
    nrf_scene_desc d;
    load_ok(&d, dir, "x");
    assert_int_equal(d.n, 6);
    for (int k = 0; k < 6; k++) {
        const nrf_frame *f = &d.frames[k]; /* names sort as p0..p5 */
        assert_int_equal(nrf_check_rigid(f->c2w, 1e-9), NRF_OK);
        nrf_camera cam;
        memset(&cam, 0, sizeof cam); /* pinhole, no distortion */
        for (int i = 0; i < 12; i++) cam.c2w[i] = (float)f->c2w[i];
        cam.fx = (float)f->fx, cam.fy = (float)f->fy, cam.cx = (float)f->cx, cam.cy = (float)f->cy;
        cam.w = f->w, cam.h = f->h;
        for (int i = 0; i < 3; i++) assert_true(fabs(f->c2w[i * 4 + 3] - poses[k][i]) < 1e-9);
        const double *T = poses[k] + 3;
        for (int j = 0; j < 27; j++) {
            double X[3] = {T[0] + 0.4 * (j % 3 - 1), T[1] + 0.4 * (j / 3 % 3 - 1),
                           T[2] + 0.4 * (j / 9 - 1)};
            const double *Rk = R[k];
            double xc[3];
            for (int r = 0; r < 3; r++)
                xc[r] =
                    Rk[r * 3] * X[0] + Rk[r * 3 + 1] * X[1] + Rk[r * 3 + 2] * X[2] + m.i[k].t[r];
            assert_true(xc[2] > 0);
            double u = 600.0 * xc[0] / xc[2] + 320.5, v = 580.0 * xc[1] / xc[2] + 240.25;
            float o[3], dir3[3];
            nrf_camera_ray(&cam, (float)u, (float)v, o, dir3);
            double w[3] = {X[0] - o[0], X[1] - o[1], X[2] - o[2]};
            double along = w[0] * dir3[0] + w[1] * dir3[1] + w[2] * dir3[2];
            assert_true(along > 0); /* in front of the camera */
            double dist2 = 0;
            for (int i = 0; i < 3; i++) {
                double e = w[i] - along * dir3[i];
                dist2 += e * e;
            }
            if (!(sqrt(dist2) < 1e-4))
                fail_msg("pose %d point %d: the ray misses the point by %g", k, j, sqrt(dist2));
        }
    }
    nrf_scene_desc_free(&d);
}

/* Folder discovery. */
static void test_find(void **state) {
    (void)state;
    tmodel m;
    make_model(&m);
    char ds[4200], a[4200], out[4200];
    subdir(ds, sizeof ds, "find/ds1");
    assert_int_not_equal(nrf_colmap_find(ds, out, sizeof out), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "ds1"));
    /* the dataset folder itself (text) */
    write_model_txt(ds, &m, 0, "\n");
    assert_int_equal(nrf_colmap_find(ds, out, sizeof out), NRF_OK);
    assert_string_equal(out, ds);
    /* distorted/sparse/0 beats the folder, colmap/sparse/0 beats that, ... */
    static const char *order[4] = {"distorted/sparse/0", "colmap/sparse/0", "sparse", "sparse/0"};
    for (int i = 0; i < 4; i++) {
        char rel[256];
        snprintf(rel, sizeof rel, "find/ds1/%s", order[i]);
        subdir(a, sizeof a, rel);
        write_model_bin(a, &m, 1);
        assert_int_equal(nrf_colmap_find(ds, out, sizeof out), NRF_OK);
        assert_string_equal(out, a);
        nrf_scene_desc d;
        load_ok(&d, out, "i");
        assert_int_equal(d.n, 5);
        nrf_scene_desc_free(&d);
    }
    /* a folder with only cameras.bin does not count; too small a buffer is an error */
    subdir(ds, sizeof ds, "find/ds2/sparse/0");
    bbuf b = {0, 0, 0};
    cameras_bin(&m, &b);
    write_bbuf(ds, "cameras.bin", &b);
    free(b.p);
    subdir(ds, sizeof ds, "find/ds2");
    assert_int_equal(nrf_colmap_find(ds, out, sizeof out), NRF_ERR_IO);
    write_model_bin(ds, &m, 0);
    assert_int_equal(nrf_colmap_find(ds, out, sizeof out), NRF_OK);
    assert_string_equal(out, ds);
    assert_int_equal(nrf_colmap_find(ds, out, 8), NRF_ERR_ARG);
    /* no model at all */
    nrf_scene_desc d;
    subdir(ds, sizeof ds, "find/empty");
    assert_int_equal(nrf_colmap_load(&d, ds, "i"), NRF_ERR_IO);
    assert_non_null(strstr(nrf_last_error(), "cameras"));
    assert_int_equal(d.n, 0);
}

/* ------------------------------------------------------------------------ broken inputs */

static int g_verbose; /* messages are printed when this is set and NRF_TEST_VERBOSE is */
static int g_n_checked;

/* Loading dir fails, the one-line message names needle, and d is left empty. */
static void expect_fail(const char *dir, const char *needle, const char *needle2,
                        const char *label) {
    nrf_scene_desc d;
    nrf_status s = nrf_colmap_load(&d, dir, "img");
    if (s == NRF_OK) {
        nrf_scene_desc_free(&d);
        fail_msg("%s: loaded, expected an error", label);
    }
    const char *msg = nrf_last_error();
    if (!strstr(msg, needle)) fail_msg("%s: message '%s' does not name %s", label, msg, needle);
    if (needle2 && !strstr(msg, needle2))
        fail_msg("%s: message '%s' does not name %s", label, msg, needle2);
    if (strchr(msg, '\n')) fail_msg("%s: message '%s' is not one line", label, msg);
    assert_int_equal(d.n, 0);
    assert_null(d.frames);
    assert_null(d.points);
    assert_int_equal(d.n_points, 0);
    g_n_checked++;
    if (g_verbose && getenv("NRF_TEST_VERBOSE")) print_message("  %-34s %s\n", label, msg);
}

typedef struct {
    char dir[4200];
    bbuf good[3];
} fixture;

static const char *k_bin_files[3] = {"cameras.bin", "images.bin", "points3D.bin"};
static const char *k_txt_files[3] = {"cameras.txt", "images.txt", "points3D.txt"};

static void fixture_bin(fixture *fx, const tmodel *m, const char *name) {
    memset(fx, 0, sizeof *fx);
    subdir(fx->dir, sizeof fx->dir, name);
    cameras_bin(m, &fx->good[0]);
    images_bin(m, &fx->good[1]);
    points_bin(m, &fx->good[2]);
    for (int i = 0; i < 3; i++) write_bbuf(fx->dir, k_bin_files[i], &fx->good[i]);
}

static void fixture_txt(fixture *fx, const tmodel *m, const char *name) {
    memset(fx, 0, sizeof *fx);
    subdir(fx->dir, sizeof fx->dir, name);
    cameras_txt(m, &fx->good[0], "\n");
    images_txt(m, &fx->good[1], "\n");
    points_txt(m, &fx->good[2], "\n");
    for (int i = 0; i < 3; i++) write_bbuf(fx->dir, k_txt_files[i], &fx->good[i]);
}

static void fixture_free(fixture *fx) {
    for (int i = 0; i < 3; i++) free(fx->good[i].p);
}

/* Writes content as file f of the fixture, checks that loading fails naming the file, and
 * restores the good file. */
static void bad_bin2(fixture *fx, int f, const bbuf *content, const char *label,
                     const char *needle2) {
    write_bbuf(fx->dir, k_bin_files[f], content);
    expect_fail(fx->dir, k_bin_files[f], needle2, label);
    write_bbuf(fx->dir, k_bin_files[f], &fx->good[f]);
}

static void bad_bin(fixture *fx, int f, const bbuf *content, const char *label) {
    write_bbuf(fx->dir, k_bin_files[f], content);
    expect_fail(fx->dir, k_bin_files[f], NULL, label);
    write_bbuf(fx->dir, k_bin_files[f], &fx->good[f]);
}

static void bad_txt(fixture *fx, int f, const char *content, const char *label) {
    write_file(fx->dir, k_txt_files[f], content, strlen(content));
    expect_fail(fx->dir, k_txt_files[f], NULL, label);
    write_bbuf(fx->dir, k_txt_files[f], &fx->good[f]);
}

/* Offsets in the binary files of make_model(). */
#define CAM0_MODEL 12 /* u64 n, u32 id */
#define CAM0_WIDTH 16
#define CAM0_PARAM0 32
#define IMG0_QW 12 /* u64 n, u32 id */
#define IMG0_CAM 68
#define IMG0_NAME 72
#define PT0_X 16
#define PT0_TRACK 51

static void test_truncated_bin(void **state) {
    (void)state;
    tmodel m;
    make_model(&m);
    fixture fx;
    fixture_bin(&fx, &m, "trunc");
    int checked = g_n_checked;
    for (int f = 0; f < 3; f++) {
        bbuf b = bdup(&fx.good[f]);
        for (size_t len = 0; len < fx.good[f].n; len++) {
            char label[64];
            snprintf(label, sizeof label, "%s cut at %zu", k_bin_files[f], len);
            b.n = len;
            g_verbose = len == 0 || len == 7 || len == 13 || len == fx.good[f].n - 1;
            bad_bin(&fx, f, &b, label);
        }
        /* one byte too many */
        b.n = fx.good[f].n;
        bput(&b, "x", 1);
        g_verbose = 1;
        bad_bin(&fx, f, &b, "trailing byte");
        free(b.p);
    }
    print_message("  (%d truncated or padded files refused)\n", g_n_checked - checked);
    /* the good set still loads */
    nrf_scene_desc d;
    load_ok(&d, fx.dir, "img");
    nrf_scene_desc_free(&d);
    fixture_free(&fx);
}

static void test_bad_bin(void **state) {
    (void)state;
    g_verbose = 1;
    tmodel m;
    make_model(&m);
    fixture fx;
    fixture_bin(&fx, &m, "badbin");
    bbuf b;
    /* huge counts: refused before any allocation */
    for (int f = 0; f < 3; f++) {
        b = bdup(&fx.good[f]);
        patch_u64(&b, 0, 1ull << 60);
        bad_bin(&fx, f, &b, "count 2^60");
        patch_u64(&b, 0, ~0ull);
        bad_bin(&fx, f, &b, "count 2^64-1");
        patch_u64(&b, 0, 1000);
        bad_bin(&fx, f, &b, "count 1000, 3-20 records");
        free(b.p);
    }
    b = bdup(&fx.good[1]);
    patch_u64(&b, IMG0_NAME + strlen(m.i[0].name) + 1, 1ull << 60);
    bad_bin(&fx, 1, &b, "n_points2D 2^60");
    free(b.p);
    b = bdup(&fx.good[2]);
    patch_u64(&b, PT0_TRACK, 1ull << 60);
    bad_bin(&fx, 2, &b, "track_length 2^60");
    patch_u64(&b, PT0_TRACK, 1ull << 61); /* * 8 wraps to 0 in 64 bits */
    bad_bin(&fx, 2, &b, "track_length 2^61");
    free(b.p);
    {
        /* more cameras than NRF_DESC_MAX_CAMERAS, with the bytes to back the claim */
        bbuf big = {0, 0, 0};
        uint64_t n = NRF_DESC_MAX_CAMERAS + 1;
        bu64(&big, n);
        for (uint64_t i = 0; i < n; i++) {
            bu32(&big, (uint32_t)i + 1);
            bu32(&big, 0);
            bu64(&big, 64);
            bu64(&big, 48);
            bf64(&big, 50), bf64(&big, 32), bf64(&big, 24);
        }
        bad_bin(&fx, 0, &big, "cameras over the limit");
        free(big.p);
    }
    /* camera models */
    static const struct {
        uint32_t id;
        const char *needle;
    } models[] = {{6, "FULL_OPENCV"},
                  {7, "FOV"},
                  {10, "THIN_PRISM_FISHEYE"},
                  {99, "99"},
                  {(uint32_t)-1, "-1"}};
    for (size_t i = 0; i < sizeof models / sizeof models[0]; i++) {
        b = bdup(&fx.good[0]);
        patch_u32(&b, CAM0_MODEL, models[i].id);
        bad_bin2(&fx, 0, &b, "unsupported model", models[i].needle);
        free(b.p);
    }
    /* bad intrinsics */
    static const double focal[4] = {0.0, -500.0, NAN, INFINITY};
    for (int i = 0; i < 4; i++) {
        b = bdup(&fx.good[0]);
        patch_f64(&b, CAM0_PARAM0, focal[i]);
        bad_bin(&fx, 0, &b, "bad focal length");
        free(b.p);
    }
    b = bdup(&fx.good[0]);
    patch_f64(&b, CAM0_PARAM0 + 8 * 6, NAN);
    bad_bin(&fx, 0, &b, "NaN distortion");
    free(b.p);
    static const uint64_t sizes[3] = {0, 1ull << 40, ~0ull};
    for (int i = 0; i < 3; i++) {
        b = bdup(&fx.good[0]);
        patch_u64(&b, CAM0_WIDTH + (i == 1 ? 8 : 0), sizes[i]);
        bad_bin(&fx, 0, &b, "bad width/height");
        free(b.p);
    }
    {
        tmodel m2 = m; /* duplicate camera id */
        m2.c[2].id = m2.c[0].id;
        bbuf c = {0, 0, 0};
        cameras_bin(&m2, &c);
        bad_bin(&fx, 0, &c, "duplicate camera id");
        free(c.p);
    }
    /* images */
    b = bdup(&fx.good[1]);
    patch_u32(&b, IMG0_CAM, 42);
    bad_bin2(&fx, 1, &b, "unknown camera reference", "42");
    free(b.p);
    static const double qbad[3] = {NAN, INFINITY, -INFINITY};
    for (int i = 0; i < 3; i++) {
        b = bdup(&fx.good[1]);
        patch_f64(&b, IMG0_QW + 8 * (size_t)i, qbad[i]);
        bad_bin(&fx, 1, &b, "non-finite quaternion");
        free(b.p);
    }
    b = bdup(&fx.good[1]);
    patch_f64(&b, IMG0_QW + 8 * 5, NAN);
    bad_bin(&fx, 1, &b, "non-finite translation");
    free(b.p);
    b = bdup(&fx.good[1]);
    for (int k = 0; k < 4; k++) patch_f64(&b, IMG0_QW + 8 * (size_t)k, 0.0);
    bad_bin(&fx, 1, &b, "zero quaternion");
    free(b.p);
    static const char *names[] = {"", "/etc/passwd", "../up.png", "a/../../b.png", "tab\there"};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        tmodel m2 = m;
        m2.i[1].name = names[i];
        bbuf c = {0, 0, 0};
        images_bin(&m2, &c);
        bad_bin(&fx, 1, &c, "bad image name");
        free(c.p);
    }
    {
        char *longname = malloc(5000);
        assert_non_null(longname);
        memset(longname, 'a', 4999);
        longname[4999] = 0;
        tmodel m2 = m;
        m2.i[4].name = longname;
        bbuf c = {0, 0, 0};
        images_bin(&m2, &c);
        bad_bin(&fx, 1, &c, "name of 4999 bytes");
        free(c.p);
        c = (bbuf){0, 0, 0};
        longname[4095] = 0; /* exactly 4095 is accepted */
        images_bin(&m2, &c);
        write_bbuf(fx.dir, "images.bin", &c);
        nrf_scene_desc d;
        load_ok(&d, fx.dir, "img");
        nrf_scene_desc_free(&d);
        write_bbuf(fx.dir, "images.bin", &fx.good[1]);
        free(c.p);
        free(longname);
    }
    {
        tmodel m2 = m;
        m2.i[3].name = m2.i[0].name;
        bbuf c = {0, 0, 0};
        images_bin(&m2, &c);
        bad_bin(&fx, 1, &c, "duplicate image name");
        free(c.p);
        c = (bbuf){0, 0, 0};
        m2 = m;
        m2.i[3].id = m2.i[0].id;
        images_bin(&m2, &c);
        bad_bin(&fx, 1, &c, "duplicate image id");
        free(c.p);
        c = (bbuf){0, 0, 0};
        m2 = m;
        m2.ni = 0;
        images_bin(&m2, &c);
        bad_bin(&fx, 1, &c, "no registered images");
        free(c.p);
        c = (bbuf){0, 0, 0};
        m2 = m;
        m2.nc = 0;
        cameras_bin(&m2, &c);
        bad_bin(&fx, 0, &c, "no cameras");
        free(c.p);
    }
    /* points */
    static const double xbad[3] = {NAN, INFINITY, 1e300};
    for (int i = 0; i < 3; i++) {
        b = bdup(&fx.good[2]);
        patch_f64(&b, PT0_X + 8 * (size_t)i, xbad[i]);
        bad_bin(&fx, 2, &b, "bad point coordinate");
        free(b.p);
    }
    /* empty files */
    bbuf empty = {0, 0, 0};
    for (int f = 0; f < 3; f++) bad_bin(&fx, f, &empty, "empty file");
    /* the good set still loads */
    nrf_scene_desc d;
    load_ok(&d, fx.dir, "img");
    assert_desc_matches(&d, &m, "img", 1);
    nrf_scene_desc_free(&d);
    fixture_free(&fx);
}

static void test_bad_text(void **state) {
    (void)state;
    g_verbose = 1;
    tmodel m;
    make_model(&m);
    fixture fx;
    fixture_txt(&fx, &m, "badtxt");
    const char *img_ok = "1 0.1 0.2 0.3 0.4 0 0 1 1 a.png\n\n";
    static const struct {
        int f;
        const char *text, *label;
    } cases[] = {
        {0, "", "empty cameras.txt"},
        {0, "# only a comment\n\n", "comments only"},
        {0, "1 PINHOLE 640 480 500 500 320\n", "missing field"},
        {0, "1 PINHOLE 640 480 500 500 320 240 7\n", "extra field"},
        {0, "1 PINHOLE 640\n", "missing HEIGHT"},
        {0, "1\n", "missing MODEL"},
        {0, "1 FOO 640 480 500 500 320 240\n", "unknown model"},
        {0, "1 FULL_OPENCV 640 480 1 1 1 1 0 0 0 0 0 0 0 0\n", "unsupported model"},
        {0, "1 PINHOLE 640 480 abc 500 320 240\n", "not a number"},
        {0, "1 PINHOLE 640 480 nan 500 320 240\n", "nan focal"},
        {0, "1 PINHOLE 640 480 500 inf 320 240\n", "inf focal"},
        {0, "1 PINHOLE 640 480 0 500 320 240\n", "zero focal"},
        {0, "1 SIMPLE_PINHOLE 640 480 -5 320 240\n", "negative focal"},
        {0, "1 PINHOLE -640 480 500 500 320 240\n", "negative width"},
        {0, "1 PINHOLE 640 0 500 500 320 240\n", "zero height"},
        {0, "1 PINHOLE 640.5 480 500 500 320 240\n", "fractional width"},
        {0, "1 PINHOLE 99999999999999999999 480 500 500 320 240\n", "width overflow"},
        {0, "-1 PINHOLE 640 480 500 500 320 240\n", "negative camera id"},
        {0, "1 PINHOLE 640 480 500 500 320 240\n1 PINHOLE 64 48 50 50 32 24\n", "duplicate id"},
        {0, "1 PINHOLE 640 480 500 500 320 240x\n", "trailing junk"},
        {1, "", "empty images.txt"},
        {1, "# Image list\n# nothing\n", "no registered images"},
        {1, "1 0.1 0.2 0.3\n\n", "missing QZ"},
        {1, "1 0.1 0.2 0.3 0.4 0 0 1 1\n\n", "missing NAME"},
        {1, "1 0.1 0.2 0.3 0.4 0 0 1 42 a.png\n\n", "unknown camera reference"},
        {1, "1 nan 0.2 0.3 0.4 0 0 1 1 a.png\n\n", "nan quaternion"},
        {1, "1 0 0 0 0 0 0 1 1 a.png\n\n", "zero quaternion"},
        {1, "1 1 0 0 0 0 inf 1 1 a.png\n\n", "inf translation"},
        {1, "1 0.1 0.2 0.3 0.4 0 0 1 1 a.png\n1.0 2.0\n", "2D points not in triples"},
        {1, "1 0.1 0.2 0.3 0.4 0 0 1 1 a.png\n1.0 2.0 x\n", "2D point not a number"},
        {1, "1 0.1 0.2 0.3 0.4 0 0 1 1 a.png\n2 0.1 0.2 0.3 0.4 0 0 1 1 b.png\n\n",
         "missing 2D points line"},
        {1, "1 0.1 0.2 0.3 0.4 0 0 1 1 a.png\n\n2 0.1 0.2 0.3 0.4 0 0 1 1 a.png\n\n",
         "duplicate name"},
        {1, "1 0.1 0.2 0.3 0.4 0 0 1 1 a.png\n\n1 0.1 0.2 0.3 0.4 0 0 1 1 b.png\n\n",
         "duplicate image id"},
        {1, "1 0.1 0.2 0.3 0.4 0 0 1 1 ../a.png\n\n", "name with .."},
        {1, "1 0.1 0.2 0.3 0.4 0 0 1 1 /a.png\n\n", "absolute name"},
        {1, "1.5 0.1 0.2 0.3 0.4 0 0 1 1 a.png\n\n", "fractional image id"},
        {2, "1 0.5 0.5\n", "missing Z"},
        {2, "1 0.5 0.5 0.5 1 2\n", "missing B"},
        {2, "1 0.5 0.5 0.5 1 2 3\n", "missing ERROR"},
        {2, "1 0.5 0.5 0.5 300 2 3 0.1\n", "colour out of range"},
        {2, "1 0.5 nan 0.5 1 2 3 0.1\n", "nan coordinate"},
        {2, "1 0.5 1e300 0.5 1 2 3 0.1\n", "huge coordinate"},
        {2, "1 0.5 0.5 0.5 1 2 3 0.1 1\n", "odd track"},
        {2, "1 0.5 0.5 0.5 1 2 3 0.1 1 x\n", "track not a number"},
        {2, "1 0.5 0.5 0.5 1 2 3 nan\n", "nan error"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        /* images.txt cases run against a matching cameras.txt with camera 1 */
        if (cases[i].f == 1) {
            const char *cam1 = "1 PINHOLE 640 480 500 500 320 240\n";
            write_file(fx.dir, "cameras.txt", cam1, strlen(cam1));
        }
        bad_txt(&fx, cases[i].f, cases[i].text, cases[i].label);
        write_bbuf(fx.dir, "cameras.txt", &fx.good[0]);
    }
    /* the small images.txt the cases start from is itself fine */
    const char *cam1 = "1 PINHOLE 640 480 500 500 320 240\n";
    write_file(fx.dir, "cameras.txt", cam1, strlen(cam1));
    write_file(fx.dir, "images.txt", img_ok, strlen(img_ok));
    nrf_scene_desc d;
    load_ok(&d, fx.dir, "img");
    assert_int_equal(d.n, 1);
    assert_string_equal(d.frames[0].image, "img/a.png");
    nrf_scene_desc_free(&d);
    /* ... also without its (empty) 2D points line at the end of the file */
    write_file(fx.dir, "images.txt", img_ok, strlen(img_ok) - 2);
    load_ok(&d, fx.dir, "img");
    assert_int_equal(d.n, 1);
    nrf_scene_desc_free(&d);
    fixture_free(&fx);
}

/* Random corruption of good files: never a crash, a leak or a half-filled description. */
static uint64_t g_rng = 0x9E3779B97F4A7C15ull;
static uint32_t rnd(void) {
    g_rng ^= g_rng << 13;
    g_rng ^= g_rng >> 7;
    g_rng ^= g_rng << 17;
    return (uint32_t)(g_rng >> 11);
}

static void mutate_and_load(fixture *fx, const char *const *files, int text, int rounds) {
    static const char text_chars[] = " \n\t#0123456789.-+eE naxPINHOLE/";
    int ok = 0, bad = 0;
    for (int f = 0; f < 3; f++)
        for (int r = 0; r < rounds; r++) {
            bbuf b = bdup(&fx->good[f]);
            int nm = 1 + (int)(rnd() % 4);
            for (int k = 0; k < nm; k++) {
                size_t at = rnd() % b.n;
                b.p[at] = text ? (unsigned char)text_chars[rnd() % (sizeof text_chars - 1)]
                               : (unsigned char)rnd();
            }
            if (rnd() % 8 == 0) b.n = rnd() % b.n;
            write_bbuf(fx->dir, files[f], &b);
            nrf_scene_desc d;
            if (nrf_colmap_load(&d, fx->dir, "img") == NRF_OK) {
                assert_true(d.n > 0);
                for (int i = 0; i < d.n; i++) {
                    assert_non_null(d.frames[i].image);
                    assert_true(d.frames[i].fx > 0 && d.frames[i].fy > 0);
                    assert_true(d.frames[i].w > 0 && d.frames[i].h > 0);
                    assert_int_equal(nrf_check_rigid(d.frames[i].c2w, 1e-6), NRF_OK);
                }
                nrf_scene_desc_free(&d);
                ok++;
            } else {
                assert_int_equal(d.n, 0);
                assert_null(d.frames);
                assert_null(d.points);
                assert_true(strlen(nrf_last_error()) > 0);
                bad++;
            }
            free(b.p);
            write_bbuf(fx->dir, files[f], &fx->good[f]);
        }
    print_message("  (%s: %d corrupted models loaded, %d refused)\n", text ? "text" : "binary", ok,
                  bad);
}

static void test_random_corruption(void **state) {
    (void)state;
    tmodel m;
    make_model(&m);
    fixture fx;
    fixture_bin(&fx, &m, "fuzzbin");
    mutate_and_load(&fx, k_bin_files, 0, 300);
    fixture_free(&fx);
    fixture_txt(&fx, &m, "fuzztxt");
    mutate_and_load(&fx, k_txt_files, 1, 300);
    fixture_free(&fx);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bin_text_same),    cmocka_unit_test(test_camera_models),
        cmocka_unit_test(test_pose_convention),  cmocka_unit_test(test_find),
        cmocka_unit_test(test_truncated_bin),    cmocka_unit_test(test_bad_bin),
        cmocka_unit_test(test_bad_text),         cmocka_unit_test(test_random_corruption),
        cmocka_unit_test(test_sparse_keypoints),
    };
    return nrf_run_tests(tests, setup_dir, teardown_dir);
}
