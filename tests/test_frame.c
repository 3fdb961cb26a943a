/* The scene frame is part of the model: a capture and the same capture moved by a known
 * similarity S (rotation, translation, scale 2.5) train to the same normalised scene, and the
 * meshes and point clouds `nerfc export` writes (in each dataset's own coordinates) map onto each
 * other by S within one voxel; `render --camera-path` of a pose given in the dataset's
 * coordinates (or in nerfstudio's normalised frame with --dataparser-transforms) renders the
 * dataset's own view at that pose, also after frames were removed from the dataset. Runs the nerfc
 * binary (env NRF_NERFC, as ctest sets it). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/status.h"
#include "io/image.h"
#include "scene/synth.h"

#include <ftw.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#ifndef __clang__
#pragma GCC diagnostic ignored "-Wformat-truncation"
#endif

static char g_dir[4096];
static const char *g_nerfc;

enum { W = 32, NTRAIN = 16, NTEST = 2, NF = NTRAIN + NTEST, RES = 40 };

static int rm_cb(const char *path, const struct stat *sb, int flag, struct FTW *ftw) {
    (void)sb, (void)flag, (void)ftw;
    return remove(path);
}

static int setup(void **state) {
    (void)state;
    snprintf(g_dir, sizeof g_dir, "/tmp/nrf_frame_XXXXXX");
    return mkdtemp(g_dir) ? 0 : -1;
}

static int teardown(void **state) {
    (void)state;
    nftw(g_dir, rm_cb, 16, FTW_DEPTH | FTW_PHYS);
    return 0;
}

static void run(const char *fmt, ...) {
    char args[3000], cmd[4200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(args, sizeof args, fmt, ap);
    va_end(ap);
    snprintf(cmd, sizeof cmd, "OMP_NUM_THREADS=2 OMP_WAIT_POLICY=passive '%s' %s >%s/log.txt 2>&1",
             g_nerfc, args, g_dir);
    if (system(cmd) != 0) {
        char log[4300];
        snprintf(log, sizeof log, "tail -5 %s/log.txt", g_dir);
        if (system(log)) {
        }
        fail_msg("failed: nerfc %s", args);
    }
}

/* Row-major 3x4 similarity [sR | t] applied to a pose (4x4 row-major, rigid result) */
static void move_pose(const double S[12], const double in[16], double out[16]) {
    double s = cbrt(S[0] * (S[5] * S[10] - S[6] * S[9]) - S[1] * (S[4] * S[10] - S[6] * S[8]) +
                    S[2] * (S[4] * S[9] - S[5] * S[8]));
    double o[16] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1};
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++)
            for (int k = 0; k < 3; k++) o[r * 4 + c] += S[r * 4 + k] / s * in[k * 4 + c];
        o[r * 4 + 3] = S[r * 4 + 3];
        for (int k = 0; k < 3; k++) o[r * 4 + 3] += S[r * 4 + k] * in[k * 4 + 3];
    }
    memcpy(out, o, sizeof o);
}

static void move_point(const double S[12], const float in[3], double out[3]) {
    for (int r = 0; r < 3; r++)
        out[r] = S[r * 4] * in[0] + S[r * 4 + 1] * in[1] + S[r * 4 + 2] * in[2] + S[r * 4 + 3];
}

/* Rotation about the unit axis a by angle t, as the 3x3 part of a 3x4 with scale s. */
static void axis_angle(double M[12], const double a[3], double t, double s) {
    double c = cos(t), sn = sin(t), C = 1 - c, x = a[0], y = a[1], z = a[2];
    double r[9] = {x * x * C + c,      x * y * C - z * sn, x * z * C + y * sn,
                   y * x * C + z * sn, y * y * C + c,      y * z * C - x * sn,
                   z * x * C - y * sn, z * y * C + x * sn, z * z * C + c};
    memset(M, 0, sizeof(double) * 12);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) M[i * 4 + j] = s * r[i * 3 + j];
}

static void write_capture(const char *dir, double poses[NF][16], int n, const char *img_dir) {
    assert_int_equal(nrf_mkdirs(dir), NRF_OK);
    char path[4200];
    snprintf(path, sizeof path, "%s/transforms.json", dir);
    FILE *f = fopen(path, "w");
    assert_non_null(f);
    fprintf(f, "{\"camera_angle_x\": %.17g, \"frames\": [\n", NRF_SYNTH_CAMERA_ANGLE_X);
    for (int i = 0; i < n; i++) {
        const char *split = i < NTRAIN ? "train" : "test";
        int k = i < NTRAIN ? i : i - NTRAIN;
        fprintf(f, "%s{\"file_path\": \"%s/%s/r_%d.png\", \"transform_matrix\": [", i ? ",\n" : "",
                img_dir, split, k);
        for (int r = 0; r < 4; r++)
            fprintf(f, "%s[%.17g, %.17g, %.17g, %.17g]", r ? ", " : "", poses[i][r * 4],
                    poses[i][r * 4 + 1], poses[i][r * 4 + 2], poses[i][r * 4 + 3]);
        fprintf(f, "]}");
    }
    fprintf(f, "]}\n");
    assert_int_equal(fclose(f), 0);
}

/* Vertices of a binary little-endian PLY written by nerfc (x y z first, then optional normal
 * and colour properties). */
static float *read_ply(const char *path, int *n) {
    FILE *f = fopen(path, "rb");
    if (!f) fail_msg("%s: cannot open", path);
    char line[256];
    int nv = -1, props = 0, uchars = 0;
    while (fgets(line, sizeof line, f)) {
        if (sscanf(line, "element vertex %d", &nv) == 1) continue;
        if (!strncmp(line, "property float", 14)) props++;
        if (!strncmp(line, "property uchar", 14)) uchars++;
        if (!strncmp(line, "end_header", 10)) break;
    }
    assert_true(nv > 0);
    size_t rec = 4 * (size_t)props + (size_t)uchars;
    uint8_t *buf = malloc(rec * (size_t)nv);
    float *pos = malloc(sizeof(float) * 3 * (size_t)nv);
    assert_int_equal(fread(buf, rec, (size_t)nv, f), (size_t)nv);
    for (int v = 0; v < nv; v++) memcpy(pos + 3 * v, buf + rec * v, 12);
    free(buf);
    fclose(f);
    *n = nv;
    return pos;
}

/* Fraction of the points S(a) whose nearest point of b is within tol, and their median
 * distance. */
static void match(const double S[12], const float *a, int na, const float *b, int nb, double tol,
                  double *within, double *median) {
    double *dist = malloc(sizeof(double) * (size_t)na);
    int ok = 0;
    for (int i = 0; i < na; i++) {
        double p[3], best = 1e300;
        move_point(S, a + 3 * i, p);
        for (int j = 0; j < nb; j++) {
            double dx = p[0] - b[3 * j], dy = p[1] - b[3 * j + 1], dz = p[2] - b[3 * j + 2];
            double d2 = dx * dx + dy * dy + dz * dz;
            if (d2 < best) best = d2;
        }
        dist[i] = sqrt(best);
        ok += dist[i] <= tol;
    }
    for (int i = 1; i < na; i++) { /* insertion sort (na is a few thousand) */
        double v = dist[i];
        int j = i - 1;
        while (j >= 0 && dist[j] > v) dist[j + 1] = dist[j], j--;
        dist[j + 1] = v;
    }
    *within = (double)ok / na;
    *median = dist[na / 2];
    free(dist);
}

static double image_diff(const char *pa, const char *pb, double *max_out) {
    nrf_image a, b;
    assert_int_equal(nrf_image_read(&a, pa, 3), NRF_OK);
    assert_int_equal(nrf_image_read(&b, pb, 3), NRF_OK);
    assert_int_equal(a.w, b.w);
    assert_int_equal(a.h, b.h);
    double sum = 0, mx = 0;
    for (size_t i = 0; i < (size_t)a.w * a.h * 3; i++) {
        double d = fabs((double)a.data[i] - b.data[i]);
        sum += d;
        mx = d > mx ? d : mx;
    }
    double mean = sum / ((double)a.w * a.h * 3);
    nrf_image_free(&a);
    nrf_image_free(&b);
    *max_out = mx;
    return mean;
}

static void write_camera_path(const char *path, const double c2w[16]) {
    FILE *f = fopen(path, "w");
    assert_non_null(f);
    fprintf(f, "{\"render_width\": %d, \"render_height\": %d, \"fps\": 24, \"camera_path\": [{", W,
            W);
    fprintf(f, "\"fov\": %.17g, \"aspect\": 1, \"camera_to_world\": [",
            NRF_SYNTH_CAMERA_ANGLE_X * 180.0 / M_PI);
    for (int i = 0; i < 16; i++) fprintf(f, "%s%.17g", i ? ", " : "", c2w[i]);
    fprintf(f, "]}]}\n");
    fclose(f);
}

static void test_frame(void **state) {
    (void)state;
    g_nerfc = getenv("NRF_NERFC");
    if (!g_nerfc || access(g_nerfc, X_OK) != 0) {
        fprintf(stderr, "SKIP: NRF_NERFC is not set to the nerfc binary\n");
        exit(77);
    }
    char syn[4200], da[4200], db[4200];
    snprintf(syn, sizeof syn, "%s/syn", g_dir);
    snprintf(da, sizeof da, "%s/a", g_dir);
    snprintf(db, sizeof db, "%s/b", g_dir);
    nrf_synth_opts so;
    nrf_synth_opts_default(&so);
    so.width = so.height = W;
    so.n_train = NTRAIN, so.n_val = 0, so.n_test = NTEST;
    so.samples_per_pixel = 1;
    assert_int_equal(nrf_mkdirs(syn), NRF_OK);
    assert_int_equal(nrf_synth_write(syn, &so), NRF_OK);

    /* capture a: the synthetic cameras tilted 30 degrees about x (its up is no longer +z) */
    static double pa[NF][16], pb[NF][16];
    double T0[12];
    const double ex[3] = {1, 0, 0};
    axis_angle(T0, ex, 30.0 * M_PI / 180.0, 1.0);
    for (int i = 0; i < NF; i++) {
        double c[16];
        if (i < NTRAIN)
            assert_int_equal(nrf_synth_camera("train", i, NTRAIN, so.seed, c), NRF_OK);
        else
            assert_int_equal(nrf_synth_camera("test", i - NTRAIN, NTEST, so.seed, c), NRF_OK);
        move_pose(T0, c, pa[i]);
    }
    /* S: scale 2.5, a rotation about the axis u x z (u: a's mean camera up), so both captures
     * normalise to the same scene (nerfc takes the mean up to +z by the rotation in the plane
     * of u and z), and a translation */
    double u[3] = {0, 0, 0}, k[3], S[12];
    for (int i = 0; i < NF; i++)
        for (int r = 0; r < 3; r++) u[r] += pa[i][r * 4 + 1];
    double un = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    for (int r = 0; r < 3; r++) u[r] /= un;
    k[0] = u[1], k[1] = -u[0], k[2] = 0; /* u x (0, 0, 1) */
    double kn = sqrt(k[0] * k[0] + k[1] * k[1]);
    assert_true(kn > 0.3);
    k[0] /= kn, k[1] /= kn;
    axis_angle(S, k, -55.0 * M_PI / 180.0, 2.5);
    S[3] = 3.0, S[7] = -1.25, S[11] = 0.5;
    for (int i = 0; i < NF; i++) move_pose(S, pa[i], pb[i]);
    write_capture(da, pa, NF, syn);
    write_capture(db, pb, NF, syn);

    /* the same training on both (deterministic: seed, steps, threads) */
    const char *opts = "--steps 60 --batch-samples 8192 --levels 8 --log2-table 14 "
                       "--grid-res 32 --threads 2 --seed 3 --bounded --quiet";
    run("train --data %s --out %s/ra %s", da, g_dir, opts);
    run("train --data %s --out %s/rb %s", db, g_dir, opts);

    /* meshes, in each dataset's own coordinates */
    run("export mesh --model %s/ra/model.nrf --out %s/ma.ply --resolution %d --no-color "
        "--threads 2",
        g_dir, g_dir, RES);
    run("export mesh --model %s/rb/model.nrf --out %s/mb.ply --resolution %d --no-color "
        "--threads 2",
        g_dir, g_dir, RES);
    char p1[4300], p2[4300];
    snprintf(p1, sizeof p1, "%s/ma.ply", g_dir);
    snprintf(p2, sizeof p2, "%s/mb.ply", g_dir);
    int na, nb;
    float *ma = read_ply(p1, &na), *mb = read_ply(p2, &nb);
    /* one voxel of b's grid in b's coordinates: the box [-1, 1]^3 over RES samples, divided by
     * the frame's scale (cameras at 2.7 from the centre; b's are 2.5 x 4 from it) */
    double voxel_b = 2.0 / (RES - 1) / (2.7 / (2.5 * 4.0));
    double within, median;
    match(S, ma, na, mb, nb, voxel_b, &within, &median);
    printf("mesh: %d and %d vertices; S(a) within one voxel (%.4f) of b: %.4f, median %.5f\n", na,
           nb, voxel_b, within, median);
    assert_true(na > 100);
    assert_true(abs(na - nb) <= na / 20);
    /* measured 1.0000 and 0 on 2026-12-24 (the two models train alike) */
    assert_true(within >= 0.99);
    assert_true(median <= 0.25 * voxel_b);
    free(ma), free(mb);

    /* point clouds from each dataset's training cameras (export points --data, transforms.json) */
    run("export points --model %s/ra/model.nrf --data %s --views 4 --limit 4000 --out %s/pa.ply",
        g_dir, da, g_dir);
    run("export points --model %s/rb/model.nrf --data %s --views 4 --limit 4000 --out %s/pb.ply",
        g_dir, db, g_dir);
    snprintf(p1, sizeof p1, "%s/pa.ply", g_dir);
    snprintf(p2, sizeof p2, "%s/pb.ply", g_dir);
    ma = read_ply(p1, &na), mb = read_ply(p2, &nb);
    match(S, ma, na, mb, nb, voxel_b, &within, &median);
    printf("points: %d and %d; S(a) within one voxel of b: %.4f, median %.5f\n", na, nb, within,
           median);
    assert_true(na > 100);       /* measured 1144 on 2026-12-24 */
    assert_true(within >= 0.99); /* measured 1.0000 on 2026-12-24 */
    free(ma), free(mb);

    /* render --camera-path of b's first test view (frame 0, held out) given in b's coordinates
     * renders what render --data renders for that view */
    char cp[4300], ref[4300], got[4300];
    snprintf(cp, sizeof cp, "%s/path.json", g_dir);
    write_camera_path(cp, pb[0]);
    run("render --model %s/rb/model.nrf --data %s --split test --limit 1 --out %s/ref", g_dir, db,
        g_dir);
    run("render --model %s/rb/model.nrf --camera-path %s --out %s/cam", g_dir, cp, g_dir);
    snprintf(ref, sizeof ref, "%s/ref/0000.png", g_dir);
    snprintf(got, sizeof got, "%s/cam/0000.png", g_dir);
    double mx, mean = image_diff(ref, got, &mx);
    printf("camera path vs dataset view: mean |diff| %.4f, max %.0f (of 255)\n", mean, mx);
    assert_true(mean < 0.05 && mx <= 2); /* measured 0.0003 and 1 on 2026-12-24 */
    /* the stored frame, not one derived from the folder as it is today: with half the frames
     * gone (another mean up, centre and scale), the dataset's view 0 renders the same */
    write_capture(db, pb, NF / 2, syn);
    run("render --model %s/rb/model.nrf --data %s --split test --limit 1 --out %s/half", g_dir, db,
        g_dir);
    snprintf(got, sizeof got, "%s/half/0000.png", g_dir);
    mean = image_diff(ref, got, &mx);
    printf("dataset view with half the frames gone: mean |diff| %.4f, max %.0f\n", mean, mx);
    assert_true(mean < 0.05 && mx <= 2); /* measured 0.0000 and 0 on 2026-12-24 */
    /* the same pose in nerfstudio's normalised frame: x_ns = scale (T x) */
    double T[12], ns[12], pns[16];
    const double ey[3] = {0.0, 0.6, 0.8};
    axis_angle(T, ey, 0.7, 1.0);
    T[3] = 0.3, T[7] = -0.2, T[11] = 0.1;
    for (int i = 0; i < 12; i++) ns[i] = 0.4 * T[i];
    move_pose(ns, pb[0], pns);
    write_camera_path(cp, pns);
    char dp[4300];
    snprintf(dp, sizeof dp, "%s/dataparser_transforms.json", g_dir);
    FILE *f = fopen(dp, "w");
    assert_non_null(f);
    fprintf(f, "{\"transform\": [");
    for (int r = 0; r < 3; r++)
        fprintf(f, "%s[%.17g, %.17g, %.17g, %.17g]", r ? ", " : "", T[r * 4], T[r * 4 + 1],
                T[r * 4 + 2], T[r * 4 + 3]);
    fprintf(f, "], \"scale\": 0.4}\n");
    fclose(f);
    run("render --model %s/rb/model.nrf --camera-path %s --dataparser-transforms %s --out %s/ns",
        g_dir, cp, dp, g_dir);
    snprintf(got, sizeof got, "%s/ns/0000.png", g_dir);
    mean = image_diff(ref, got, &mx);
    printf("nerfstudio camera path vs dataset view: mean |diff| %.4f, max %.0f\n", mean, mx);
    assert_true(mean < 0.05 && mx <= 2); /* measured 0.0000 and 0 on 2026-12-24 */
}

/* export points --data with a Blender dataset (the transforms.json case is test_frame's): the
 * points of a model trained on the synthetic scene lie in its box [-1.2, 1.2]^3 */
static void test_points_blender(void **state) {
    (void)state;
    char syn[4200], p[4300];
    snprintf(syn, sizeof syn, "%s/syn", g_dir);
    run("train --data %s --out %s/rs --steps 60 --batch-samples 8192 --levels 8 --log2-table 14 "
        "--grid-res 32 --threads 2 --seed 3 --quiet",
        syn, g_dir);
    run("export points --model %s/rs/model.nrf --data %s --views 3 --limit 3000 --out %s/ps.ply",
        g_dir, syn, g_dir);
    snprintf(p, sizeof p, "%s/ps.ply", g_dir);
    int n;
    float *pts = read_ply(p, &n);
    int inside = 0;
    for (int i = 0; i < n; i++)
        inside += fabsf(pts[3 * i]) < 1.3f && fabsf(pts[3 * i + 1]) < 1.3f &&
                  fabsf(pts[3 * i + 2]) < 1.3f;
    printf("blender points: %d, %.3f inside the scene box\n", n, (double)inside / n);
    assert_true(n > 100);           /* measured 847 on 2026-12-24 */
    assert_true(inside >= 0.9 * n); /* measured all of them on 2026-12-24 */
    free(pts);
}

int main(void) {
    const struct CMUnitTest tests[] = {cmocka_unit_test(test_frame),
                                       cmocka_unit_test(test_points_blender)};
    return nrf_run_tests(tests, setup, teardown);
}
