/* Baking a model with the default colour head (export/bake.c, export/bake_fit.c): the colours
 * taken from the field along the views' directions render close to the neural model; the fit
 * to the training views lowers their error and keeps the held-out views; every copy of a
 * lattice point ends with the same bytes; the points nobody reads are exactly the ones the
 * bake clears; the fit's smoothness prior leaves neighbouring points closer; its gradients
 * (channels and log density) match central differences of its loss. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/cpu.h"
#include "core/fs.h"
#include "core/log.h"
#include "core/rng.h"
#include "eval/metrics.h"
#include "export/bake.h"
#include "export/bake_fit.h"
#include "scene/synth.h"
#include "train/train.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static char g_dir[256];
static nrf_model g_m; /* an ngp model with the default colour head, trained on the synthetic
                         scene */
static nrf_dataset g_train, g_test;

static int setup(void **state) {
    (void)state;
    snprintf(g_dir, sizeof g_dir, "/tmp/nrf_test_bake_fit_XXXXXX");
    if (!mkdtemp(g_dir)) return -1;
    nrf_synth_opts so;
    nrf_synth_opts_default(&so);
    so.width = so.height = 48;
    so.n_train = 24;
    so.n_val = 1;
    so.n_test = 3;
    char data[512];
    snprintf(data, sizeof data, "%s/data", g_dir);
    if (nrf_mkdirs(data) != NRF_OK || nrf_synth_write(data, &so) != NRF_OK) return -1;
    nrf_log_set_quiet(1);
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = "train";
    if (nrf_dataset_load_blender(&g_train, data, &lo) != NRF_OK) return -1;
    lo.split = "test";
    if (nrf_dataset_load_blender(&g_test, data, &lo) != NRF_OK) return -1;
    nrf_config c;
    nrf_config_default(&c, "ngp");
    c.levels = 8, c.log2_table = 14, c.finest_res = 256, c.target_samples = 16384;
    c.grid_res = 32;
    c.steps = 300;
    c.seed = 3;
    c.background = NRF_BG_WHITE;
    if (nrf_model_create(&g_m, &c, NRF_GEOM(g_train.near, g_train.far, g_train.aabb, 0, 0), 1) !=
        NRF_OK)
        return -1;
    nrf_model_init_params(&g_m, c.seed);
    nrf_train_job job;
    memset(&job, 0, sizeof job);
    job.t_start = nrf_now();
    job.quiet = 1;
    char run[600];
    snprintf(run, sizeof run, "%s/run", g_dir);
    job.out_dir = run;
    return nrf_train_run(&g_m, &g_train, &job) == NRF_OK ? 0 : -1;
}

static int teardown(void **state) {
    (void)state;
    nrf_model_free(&g_m);
    nrf_dataset_free(&g_train);
    nrf_dataset_free(&g_test);
    char cmd[600];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", g_dir);
    return system(cmd) == 0 ? 0 : -1;
}

static void rays(const nrf_camera *cam, float *o, float *d) {
    for (int y = 0; y < cam->h; y++)
        for (int x = 0; x < cam->w; x++)
            nrf_camera_ray(cam, x + 0.5f, y + 0.5f, o + 3 * (y * cam->w + x),
                           d + 3 * (y * cam->w + x));
}

/* Image v of ds on white (premultiplied RGBA pixels). */
static void truth(const nrf_dataset *ds, int v, float *rgb) {
    const nrf_camera *c = &ds->cams[v];
    const uint8_t *px = ds->pixels + ds->offset[v];
    for (int i = 0; i < c->w * c->h; i++)
        for (int k = 0; k < 3; k++)
            rgb[3 * i + k] = px[4 * i + k] / 255.0f + 1.0f - px[4 * i + 3] / 255.0f;
}

/* Mean PSNR over the views of ds: the baked lattice b against the truth, and (neural != NULL)
 * the neural model against the truth and against b. */
static double score(const nrf_baked *b, const nrf_dataset *ds, double *neural, double *vs) {
    const nrf_camera *cam = &ds->cams[0];
    int n = cam->w * cam->h;
    float *o = malloc(sizeof(float) * 3 * n), *d = malloc(sizeof(float) * 3 * n),
          *a = malloc(sizeof(float) * 3 * n), *nn = malloc(sizeof(float) * 3 * n),
          *gt = malloc(sizeof(float) * 3 * n), bg[3] = {1, 1, 1};
    double p = 0;
    if (neural) *neural = 0, *vs = 0;
    for (int v = 0; v < ds->n; v++) {
        rays(&ds->cams[v], o, d);
        assert_int_equal(nrf_baked_render(b, n, o, d, bg, a, NULL, NULL), NRF_OK);
        truth(ds, v, gt);
        p += nrf_psnr(a, gt, cam->w, cam->h) / ds->n;
        if (!neural) continue;
        assert_int_equal(nrf_model_render(&g_m, n, o, d, bg, nn, NULL, NULL), NRF_OK);
        *neural += nrf_psnr(nn, gt, cam->w, cam->h) / ds->n;
        *vs += nrf_psnr(nn, a, cam->w, cam->h) / ds->n;
    }
    free(o), free(d), free(a), free(nn), free(gt);
    return p;
}

/* Every copy of every lattice point holds the same 8 bytes. */
static void assert_copies_agree(const nrf_baked *b) {
    uint32_t *cell;
    assert_int_equal(nrf_baked_block_cells(b, &cell), NRF_OK);
    int rb = b->res / NRF_BAKED_BLOCK, P = NRF_BAKED_BP, checked = 0;
    for (int i = 0; i < b->nb; i++) {
        if (cell[i] == NRF_BAKED_EMPTY) continue;
        int bc[3] = {(int)(cell[i] % rb), (int)(cell[i] / rb % rb), (int)(cell[i] / rb / rb)};
        for (int p = 0; p < NRF_BAKED_PTS; p++) {
            int l[3] = {p % P, p / P % P, p / (P * P)};
            for (int j = 1; j < 8; j++) {
                uint32_t ob;
                int op;
                if (!nrf_baked_other_copy(b, bc, l, j, &ob, &op)) continue;
                assert_memory_equal(b->atlas + ((size_t)i * NRF_BAKED_PTS + p) * NRF_BAKED_CH,
                                    b->atlas + ((size_t)ob * NRF_BAKED_PTS + op) * NRF_BAKED_CH,
                                    NRF_BAKED_CH);
                checked++;
            }
        }
    }
    assert_true(checked > 0);
    free(cell);
}

/* The fit the tests run: 40 seeded steps of 4096 training rays (no teacher views, no prior). */
static nrf_bake_fit_opts fit40(void) {
    nrf_bake_fit_opts fo = {&g_train, 1e9, 40, 4096, {1, 1, 1}, 0, 0, 1, 7, NULL, 0, NULL, 0, 0, 0};
    return fo;
}

/* Two identical 128^3 bakes of the model, culled by and coloured from the training views. */
static void bake_two(nrf_baked *a, nrf_baked *b) {
    nrf_bake_opts bo = {128,       1.0f, 0.01f, 0, g_train.cams, g_train.n, &g_train, 0,
                        {1, 1, 1}, 0,    0,     0};
    assert_int_equal(nrf_bake(&g_m, &bo, a), NRF_OK);
    assert_int_equal(nrf_bake(&g_m, &bo, b), NRF_OK);
}

/* Without the fit: the colours from the field along the views' directions give a lattice that
 * renders the held-out views close to the neural model. With it: the training views' error
 * falls, the held-out views do not get worse, and the copies of a point agree; fitting the
 * density too gains on both. */
static void test_default_head_bakes(void **state) {
    (void)state;
    nrf_bake_opts bo = {128, 1.0f, 0.01f, 0, g_train.cams, g_train.n, NULL, 0, {1, 1, 1}, 0, 0, 0};
    nrf_baked bf, b0, b1;
    assert_int_equal(nrf_bake(&g_m, &bo, &bf), NRF_OK); /* the field's colours only */
    bo.fit_ds = &g_train;                               /* the views' pixels, no fit */
    assert_int_equal(nrf_bake(&g_m, &bo, &b0), NRF_OK);
    assert_int_equal(nrf_bake(&g_m, &bo, &b1), NRF_OK);
    nrf_baked b2; /* the same fit with the density fitted too */
    assert_int_equal(nrf_bake(&g_m, &bo, &b2), NRF_OK);
    nrf_bake_fit_opts fo = fit40();
    assert_int_equal(nrf_bake_fit(&b1, &fo), NRF_OK);
    fo.density = 1;
    assert_int_equal(nrf_bake_fit(&b2, &fo), NRF_OK);
    assert_int_equal(nrf_baked_prepare(&b2), NRF_OK);
    double neural, vs, tr_neural, tr_vs;
    double testf = score(&bf, &g_test, &neural, &vs), test0 = score(&b0, &g_test, NULL, NULL),
           test1 = score(&b1, &g_test, NULL, NULL), test2 = score(&b2, &g_test, NULL, NULL);
    double train0 = score(&b0, &g_train, &tr_neural, &tr_vs),
           train1 = score(&b1, &g_train, NULL, NULL), train2 = score(&b2, &g_train, NULL, NULL);
    fprintf(stderr,
            "default head baked 128^3, test views: the field's colours %.2f dB (neural %.2f, "
            "baked vs neural %.2f), the views' pixels %.2f, fitted %.2f (with the density "
            "%.2f); training views %.2f -> %.2f dB (%.2f; neural %.2f)\n",
            testf, neural, vs, test0, test1, test2, train0, train1, train2, tr_neural);
    assert_true(vs > 30.0);              /* measured 30.79 dB on 2026-12-24 */
    assert_true(train1 > train0 + 1.35); /* measured +1.50 dB on 2026-12-24 */
    assert_true(test1 > test0 + 0.95);   /* measured +1.05 dB on 2026-12-24 */
    /* the density fitted too: measured +0.14 dB held out, +0.23 on the training views
     * (2026-12-25) */
    assert_true(test2 > test1 + 0.07);
    assert_true(train2 > train1 + 0.15);
    assert_copies_agree(&b1);
    assert_copies_agree(&b2);
    nrf_baked_free(&bf);
    nrf_baked_free(&b0);
    nrf_baked_free(&b1);
    nrf_baked_free(&b2);
}

/* The points nrf_baked_read_points leaves out are the ones whose colours the bake cleared, and the
 * needed ones include every corner of every cell with density. */
static void test_needed_points(void **state) {
    (void)state;
    nrf_bake_opts bo = {64, 1.0f, 0.01f, 0, g_train.cams, g_train.n, NULL, 0, {1, 1, 1}, 0, 0, 0};
    nrf_baked b;
    assert_int_equal(nrf_bake(&g_m, &bo, &b), NRF_OK);
    uint32_t *cell;
    uint8_t *need;
    assert_int_equal(nrf_baked_block_cells(&b, &cell), NRF_OK);
    assert_int_equal(nrf_baked_read_points(&b, cell, &need), NRF_OK);
    size_t n_need = 0;
    for (size_t f = 0; f < (size_t)b.nb * NRF_BAKED_PTS; f++) {
        const uint8_t *e = b.atlas + f * NRF_BAKED_CH;
        int colour = 0;
        for (int c = 1; c < NRF_BAKED_CH; c++) colour |= e[c];
        if (!need[f]) assert_int_equal(colour, 0);
        if (e[0]) assert_true(need[f]);
        n_need += need[f];
    }
    assert_true(n_need > 0);
    free(cell), free(need);
    nrf_baked_free(&b);
}

/* Teacher views: a fit whose every ray comes from the model's own renders of some cameras (the
 * held-out ones here) brings the lattice's render of those cameras closer to the model's than
 * the same fit to the training pixels does. */
static void test_teacher_views(void **state) {
    (void)state;
    nrf_baked bp, bt;
    bake_two(&bp, &bt);
    const nrf_camera *cam = &g_test.cams[0];
    int n = cam->w * cam->h;
    float *o = malloc(sizeof(float) * 3 * n), *d = malloc(sizeof(float) * 3 * n),
          *rgb = malloc(sizeof(float) * 3 * (size_t)n * g_test.n), bg[3] = {1, 1, 1};
    for (int v = 0; v < g_test.n; v++) {
        rays(&g_test.cams[v], o, d);
        assert_int_equal(nrf_model_render(&g_m, n, o, d, bg, rgb + 3 * (size_t)n * v, NULL, NULL),
                         NRF_OK);
    }
    nrf_bake_fit_opts fo = fit40();
    assert_int_equal(nrf_bake_fit(&bp, &fo), NRF_OK);
    fo.tcams = g_test.cams, fo.ntcams = g_test.n, fo.trgb = rgb, fo.teacher_share = 1.0f;
    assert_int_equal(nrf_bake_fit(&bt, &fo), NRF_OK);
    double np, vp, nt, vt;
    score(&bp, &g_test, &np, &vp);
    score(&bt, &g_test, &nt, &vt);
    fprintf(stderr,
            "fitted to the training pixels: %.2f dB against the neural render of the "
            "held-out views; to those renders: %.2f dB\n",
            vp, vt);
    assert_true(vt > vp + 4.0); /* measured +4.37 dB on 2026-12-24 */
    free(o), free(d), free(rgb);
    nrf_baked_free(&bp);
    nrf_baked_free(&bt);
}

/* Culling with teacher views: the fit's teacher cameras (between the training ones) count as
 * cameras that see, so a bake that draws them keeps every block the training views alone keep
 * and the blocks only the views between them see; culling still drops blocks. */
static void test_teacher_views_cull(void **state) {
    (void)state;
    nrf_dataset few = g_train; /* four training views: the space between them is seen by few */
    few.n = 4;
    nrf_bake_opts bo = {96, 1.0f, 0.01f, 0.1f, few.cams, few.n, &few, 0.05, {1, 1, 1}, 0, 0, 0};
    nrf_baked a, b, all;
    assert_int_equal(nrf_bake(&g_m, &bo, &a), NRF_OK); /* culled by the six views alone */
    bo.fit_teacher = 1.0f;
    assert_int_equal(nrf_bake(&g_m, &bo, &b), NRF_OK); /* and by their teacher cameras */
    bo.cull = 0, bo.fit_seconds = 0;
    assert_int_equal(nrf_bake(&g_m, &bo, &all), NRF_OK);
    size_t rb = (size_t)(a.res / NRF_BAKED_BLOCK), nblk = rb * rb * rb;
    for (size_t i = 0; i < nblk; i++)
        if (a.index[i] != NRF_BAKED_EMPTY) assert_true(b.index[i] != NRF_BAKED_EMPTY);
    fprintf(stderr, "blocks kept: %d by the training views, %d with the teacher views, of %d\n",
            a.nb, b.nb, all.nb);
    assert_true(b.nb > a.nb); /* measured 314 and 318 of 466 on 2026-12-25 */
    assert_true(b.nb < all.nb);
    nrf_baked_free(&a);
    nrf_baked_free(&b);
    nrf_baked_free(&all);
}

/* Mean squared difference of the colour bytes (diffuse and features) of x-neighbouring lattice
 * points within a block where both are read by some lookup. */
static double roughness(const nrf_baked *b) {
    uint32_t *cell;
    uint8_t *need;
    assert_int_equal(nrf_baked_block_cells(b, &cell), NRF_OK);
    assert_int_equal(nrf_baked_read_points(b, cell, &need), NRF_OK);
    double sum = 0;
    size_t n = 0;
    for (size_t f = 0; f + 1 < (size_t)b->nb * NRF_BAKED_PTS; f++) {
        if ((int)(f % NRF_BAKED_BP) == NRF_BAKED_BP - 1 || !need[f] || !need[f + 1]) continue;
        const uint8_t *p = b->atlas + f * NRF_BAKED_CH, *q = p + NRF_BAKED_CH;
        for (int c = 1; c < NRF_BAKED_CH; c++) sum += (double)(p[c] - q[c]) * (p[c] - q[c]);
        n++;
    }
    free(cell), free(need);
    assert_true(n > 0);
    return sum / (double)n;
}

/* The smoothness prior of the fit: the same seeded fit with it leaves neighbouring lattice points
 * closer to each other, and the held-out views no worse. */
static void test_smoothness_prior(void **state) {
    (void)state;
    nrf_baked b0, b1;
    bake_two(&b0, &b1);
    nrf_bake_fit_opts fo = fit40();
    assert_int_equal(nrf_bake_fit(&b0, &fo), NRF_OK);
    fo.smooth = 1e-3f;
    assert_int_equal(nrf_bake_fit(&b1, &fo), NRF_OK);
    double r0 = roughness(&b0), r1 = roughness(&b1);
    double t0 = score(&b0, &g_test, NULL, NULL), t1 = score(&b1, &g_test, NULL, NULL);
    fprintf(stderr,
            "fit without the prior: neighbours differ by %.2f (mean square of 8-bit codes), "
            "held-out %.2f dB; with it (1e-3): %.2f, %.2f dB\n",
            r0, t0, r1, t1);
    assert_true(r1 < 0.75 * r0); /* measured 0.61 on 2026-12-25 (3133 -> 1900) */
    assert_true(t1 > t0 - 0.1);  /* measured -0.02 dB on 2026-12-25 */
    assert_copies_agree(&b1);
    nrf_baked_free(&b0);
    nrf_baked_free(&b1);
}

/* The fit's gradients against central differences of its loss: a ray's squared error as a
 * function of the log density of the points it reads, and of their channels (every flat point
 * its own parameter; a random view MLP). */
static void test_ray_gradients(void **state) {
    (void)state;
    nrf_bake_opts bo = {64, 1.0f, 0.01f, 0, g_train.cams, g_train.n, NULL, 0, {1, 1, 1}, 0, 0, 0};
    nrf_baked b;
    assert_int_equal(nrf_bake(&g_m, &bo, &b), NRF_OK);
    size_t np = (size_t)b.nb * NRF_BAKED_PTS;
    uint32_t *map = malloc(sizeof(uint32_t) * np);
    float *v = malloc(sizeof(float) * 7 * np), *sc = malloc(sizeof(float) * np);
    float *g = calloc(7 * np, sizeof(float)), *gd = calloc(np, sizeof(float));
    uint8_t *touched = calloc(np, 1);
    assert_true(map && v && sc && g && gd && touched);
    for (size_t f = 0; f < np; f++) {
        map[f] = (uint32_t)f;
        sc[f] = b.lut[b.atlas[f * NRF_BAKED_CH]];
        for (int c = 0; c < 7; c++) v[7 * f + c] = b.atlas[f * NRF_BAKED_CH + 1 + c] / 255.0f;
    }
    nrf_view_mlp mlp;
    nrf_rng rng;
    nrf_rng_init(&rng, 5, 5);
    float *mp = (float *)&mlp;
    for (size_t e = 0; e < sizeof mlp / sizeof(float); e++)
        mp[e] = 0.3f * (nrf_rng_f32(&rng) - 0.5f);
    const nrf_camera *cam = &g_train.cams[0];
    float o[3], d[3], gt[3] = {0.3f, 0.6f, 0.9f}, bg[3] = {1, 1, 1};
    int checked = 0;
    double worst_d = 0, worst_c = 0; /* the largest relative differences */
    for (int y = cam->h / 4; y < 3 * cam->h / 4 && checked < 12; y += 3)
        for (int x = cam->w / 4; x < 3 * cam->w / 4 && checked < 12; x += 3) {
            nrf_camera_ray(cam, x + 0.5f, y + 0.5f, o, d);
            memset(gd, 0, sizeof(float) * np);
            memset(touched, 0, np);
            float e0 = nrf_bake_ray_loss(&b, map, v, sc, &mlp, o, d, gt, bg, g, gd, touched);
            size_t best = np;
            for (size_t f = 0; f < np; f++)
                if (touched[f] && sc[f] > 0 && (best == np || fabsf(gd[f]) > fabsf(gd[best])))
                    best = f;
            if (best == np || !(fabsf(gd[best]) > 1e-3f)) continue;
            /* log density: sc e^(+-h) */
            const float h = 1e-2f, s0 = sc[best];
            sc[best] = s0 * expf(h);
            float ep = nrf_bake_ray_loss(&b, map, v, sc, &mlp, o, d, gt, bg, g, gd, touched);
            sc[best] = s0 * expf(-h);
            float em = nrf_bake_ray_loss(&b, map, v, sc, &mlp, o, d, gt, bg, g, gd, touched);
            sc[best] = s0;
            /* the analytic gradient of the first call (gd now holds three calls' sums) */
            memset(gd, 0, sizeof(float) * np);
            nrf_bake_ray_loss(&b, map, v, sc, &mlp, o, d, gt, bg, g, gd, touched);
            double fd = ((double)ep - em) / (2.0 * h);
            assert_true(isfinite(e0));
            worst_d = fmax(worst_d, fabs(fd - gd[best]) / fabs(gd[best]));
            if (fabs(fd - gd[best]) > 0.03 * fabs(gd[best]) + 1e-5)
                fail_msg("d error / d log density at point %zu: analytic %.6g, differences %.6g",
                         best, gd[best], fd);
            /* a channel of the same point: its diffuse red */
            memset(g, 0, sizeof(float) * 7 * np);
            nrf_bake_ray_loss(&b, map, v, sc, &mlp, o, d, gt, bg, g, gd, touched);
            float ga = g[7 * best], v0 = v[7 * best], hv = 1e-3f;
            v[7 * best] = v0 + hv;
            ep = nrf_bake_ray_loss(&b, map, v, NULL, &mlp, o, d, gt, bg, g, gd, touched);
            v[7 * best] = v0 - hv;
            em = nrf_bake_ray_loss(&b, map, v, NULL, &mlp, o, d, gt, bg, g, gd, touched);
            v[7 * best] = v0;
            fd = ((double)ep - em) / (2.0 * hv);
            if (fabs(ga) > 1e-3) worst_c = fmax(worst_c, fabs(fd - ga) / fabs(ga));
            if (fabs(fd - ga) > 0.03 * fabs(ga) + 1e-4)
                fail_msg("d error / d red at point %zu: analytic %.6g, differences %.6g", best, ga,
                         fd);
            checked++;
        }
    fprintf(stderr,
            "ray gradients: %d rays checked against central differences, largest relative "
            "difference %.2e (log density), %.2e (channel)\n",
            checked, worst_d, worst_c);
    /* measured 2026-12-25: 12 rays, largest relative differences 1.2e-3 and 3.8e-3 */
    assert_true(checked >= 6);
    free(map), free(v), free(sc), free(g), free(gd), free(touched);
    nrf_baked_free(&b);
}

/* The fit's per-point Adam step and smoothness prior: the AVX-512 paths give the scalar paths'
 * bits (values clamped to [0, 1], gradients of both threads summed and zeroed) over random
 * points and steps. */
static void test_adam7_paths_agree(void **state) {
    (void)state;
    if (nrf_cpu_simd() < NRF_SIMD_AVX512)
        NRF_SKIP("the AVX-512 Adam step was not tested: this CPU (or NRF_SIMD) stops at %s",
                 nrf_simd_name(nrf_cpu_simd()));
    enum { NP = 64, NV = 7 * NP, NT = 2 };
    static float v[2][NV], m1[2][NV], m2[2][NV], g[2][NT * NV];
    nrf_rng r;
    nrf_rng_init(&r, 12, 34);
    for (int i = 0; i < NV; i++) {
        v[0][i] = 1.2f * nrf_rng_f32(&r) - 0.1f; /* some outside [0, 1]: the clamp */
        m1[0][i] = 0.02f * (nrf_rng_f32(&r) - 0.5f), m2[0][i] = 1e-4f * nrf_rng_f32(&r);
    }
    memcpy(v[1], v[0], sizeof v[0]), memcpy(m1[1], m1[0], sizeof m1[0]);
    memcpy(m2[1], m2[0], sizeof m2[0]);
    for (int step = 1; step <= 20; step++) {
        for (int i = 0; i < NT * NV; i++) g[0][i] = g[1][i] = 0.05f * (nrf_rng_f32(&r) - 0.5f);
        float bc1 = 1.0f - powf(0.9f, (float)step), bc2 = 1.0f - powf(0.99f, (float)step);
        for (int e = 0; e < NP; e += 1 + step % 3)
            for (int s = 0; s < 2; s++)
                nrf_bake_adam7(s, v[s], m1[s], m2[s], g[s], NV, NT, (size_t)e, 1e-2f / step, bc1,
                               bc2);
        assert_memory_equal(g[0], g[1], sizeof g[0]);
    }
    assert_memory_equal(v[0], v[1], sizeof v[0]);
    assert_memory_equal(m1[0], m1[1], sizeof m1[0]);
    assert_memory_equal(m2[0], m2[1], sizeof m2[0]);
    int in = 1, moved = 0;
    for (int i = 0; i < NV; i++) in &= v[0][i] >= 0 && v[0][i] <= 1, moved += m1[0][i] != 0;
    assert_true(in && moved > NV / 2);
    /* the prior's pull, in a block whose points map to the 64 values (some to none), at points
     * inside it and on its faces */
    static uint32_t map[NRF_BAKED_PTS];
    for (int i = 0; i < NRF_BAKED_PTS; i++)
        map[i] = nrf_rng_f32(&r) < 0.2f ? NRF_BAKED_EMPTY : (uint32_t)(i % NP);
    for (int k = 0; k < 200; k++) {
        size_t f = nrf_rng_below(&r, NRF_BAKED_PTS), e = (size_t)(k % NP);
        for (int s = 0; s < 2; s++) nrf_bake_prior7(s, v[0], map, f, e, 1e-3f * (1 + k % 5), g[s]);
    }
    assert_memory_equal(g[0], g[1], sizeof g[0]);
    float sum = 0;
    for (int i = 0; i < NV; i++) sum += fabsf(g[0][i]);
    assert_true(sum > 0);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_needed_points),    cmocka_unit_test(test_default_head_bakes),
        cmocka_unit_test(test_teacher_views),    cmocka_unit_test(test_teacher_views_cull),
        cmocka_unit_test(test_smoothness_prior), cmocka_unit_test(test_adam7_paths_agree),
        cmocka_unit_test(test_ray_gradients),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
