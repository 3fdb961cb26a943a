/* Training: a step is independent of the thread count, and a short run on the built-in scene
 * clears a PSNR floor on held-out views. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/log.h"
#include "eval/metrics.h"
#include "model/paths.h"
#include "model/view.h"
#include "scene/synth.h"
#include "train/errmap.h"
#include "train/train.h"

#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static char g_dir[256];

static int setup(void **state) {
    (void)state;
    if (nrf_test_tmpdir(g_dir, sizeof g_dir, "train")) return -1;
    nrf_synth_opts so = nrf_test_synth_opts(32, 40, 2, 8);
    char data[512];
    snprintf(data, sizeof data, "%s/data", g_dir);
    return nrf_test_synth_write(data, &so);
}

static int teardown(void **state) {
    (void)state;
    return nrf_test_rmtree(g_dir);
}

static void small_config(nrf_config *c) {
    nrf_config_default(c, "vanilla");
    c->width = 64;
    c->n_coarse = 32;
    c->n_fine = 32;
    c->rays_per_batch = 512;
    c->chunk = 128;
    c->lr = 2e-3;
    c->lr_final = 2e-4;
}

static void load_split(nrf_dataset *ds, const char *split) {
    char data[512];
    snprintf(data, sizeof data, "%s/data", g_dir);
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = split;
    assert_int_equal(nrf_dataset_load_blender(ds, data, &lo), NRF_OK);
}

/* The training split and a small vanilla model on it (training: 1 for the training buffers),
 * its parameters from seed. */
static void small_model(nrf_dataset *ds, nrf_model *m, int training, uint64_t seed) {
    load_split(ds, "train");
    nrf_config c;
    small_config(&c);
    assert_int_equal(
        nrf_model_create(m, &c, NRF_GEOM(ds->near, ds->far, NULL, c.chunk, 0), training), NRF_OK);
    nrf_model_init_params(m, seed);
}

/* Runs `steps` steps with `threads` threads and returns a copy of the parameters. */
static float *run_steps(int threads, int steps, size_t *np) {
    omp_set_num_threads(threads);
    nrf_dataset ds;
    nrf_model m;
    small_model(&ds, &m, 1, 5);
    enum { B = 300 };
    static float o[3 * B], d[3 * B], tg[3 * B], bg[3 * B];
    nrf_rng rng;
    nrf_rng_init(&rng, 9, 9);
    for (int s = 0; s < steps; s++) {
        for (int i = 0; i < B; i++) {
            int k = (int)nrf_rng_below(&rng, (uint32_t)ds.n);
            int x = (int)nrf_rng_below(&rng, 32), y = (int)nrf_rng_below(&rng, 32);
            nrf_camera_ray(&ds.cams[k], x + 0.5f, y + 0.5f, o + 3 * i, d + 3 * i);
            float b[3] = {nrf_rng_f32(&rng), nrf_rng_f32(&rng), nrf_rng_f32(&rng)};
            memcpy(bg + 3 * i, b, sizeof b);
            nrf_dataset_pixel(&ds, k, x, y, b, tg + 3 * i);
        }
        double mse = nrf_train_step(&m, B, o, d, tg, bg, 77 + (uint64_t)s, 1e-3);
        assert_true(isfinite(mse));
    }
    float *p = malloc(sizeof(float) * m.n_params);
    memcpy(p, m.params, sizeof(float) * m.n_params);
    *np = m.n_params;
    nrf_model_free(&m);
    nrf_dataset_free(&ds);
    return p;
}

/* The numerical guard: a batch whose loss is not finite leaves parameters and moments as they
 * were (both fields). */
static void test_nonfinite_step_skipped(void **state) {
    (void)state;
    nrf_dataset ds;
    load_split(&ds, "train");
    for (int arch = 0; arch < 2; arch++) {
        nrf_config c;
        if (arch == 0)
            small_config(&c);
        else {
            nrf_config_default(&c, "ngp");
            c.levels = 4, c.log2_table = 12, c.target_samples = 8192, c.grid_res = 32;
        }
        nrf_model m;
        if (arch == 0)
            assert_int_equal(
                nrf_model_create(&m, &c, NRF_GEOM(ds.near, ds.far, NULL, c.chunk, 0), 1), NRF_OK);
        else
            assert_int_equal(
                nrf_model_create(&m, &c,
                                 NRF_GEOM(ds.near, ds.far, ds.aabb, 1024, 2 * c.target_samples), 1),
                NRF_OK);
        nrf_model_init_params(&m, 3);
        enum { B = 64 };
        static float o[3 * B], d[3 * B], tg[3 * B], bg[3 * B];
        for (int i = 0; i < B; i++) {
            nrf_camera_ray(&ds.cams[0], (float)(i % 32) + 0.5f, 16.5f, o + 3 * i, d + 3 * i);
            for (int k = 0; k < 3; k++) tg[3 * i + k] = 0.5f, bg[3 * i + k] = 1.0f;
        }
        tg[7] = NAN;
        float *before = malloc(sizeof(float) * m.n_params * 2);
        assert_non_null(before);
        memcpy(before, m.params, sizeof(float) * m.n_params);
        memcpy(before + m.n_params, m.adam_m, sizeof(float) * m.n_params);
        double mse = nrf_train_step(&m, B, o, d, tg, bg, 1, 1e-2);
        assert_false(isfinite(mse));
        assert_memory_equal(before, m.params, sizeof(float) * m.n_params);
        assert_memory_equal(before + m.n_params, m.adam_m, sizeof(float) * m.n_params);
        tg[7] = 0.5f; /* a finite batch does move them */
        mse = nrf_train_step(&m, B, o, d, tg, bg, 2, 1e-2);
        assert_true(isfinite(mse));
        assert_true(memcmp(before, m.params, sizeof(float) * m.n_params) != 0);
        free(before);
        nrf_model_free(&m);
    }
    nrf_dataset_free(&ds);
}

static void test_threads_agree(void **state) {
    (void)state;
    size_t n1, n2;
    float *p1 = run_steps(1, 3, &n1);
    float *p2 = run_steps(2, 3, &n2);
    assert_int_equal(n1, n2);
    size_t diff = 0;
    double max_d = 0;
    for (size_t i = 0; i < n1; i++) {
        double dd = fabs((double)p1[i] - p2[i]);
        if (dd > 0) diff++;
        if (dd > max_d) max_d = dd;
    }
    /* the step is deterministic by construction: fixed reduction orders everywhere */
    if (max_d > 0) fprintf(stderr, "1 vs 2 threads: %zu params differ, max %.3g\n", diff, max_d);
    assert_true(max_d == 0.0);
    free(p1);
    free(p2);
    omp_set_num_threads(2);
}

/* Trains m on tr into g_dir/NAME (the job's other settings zero); returns the steps done and,
 * with secs, the training seconds. */
static int64_t train_into(nrf_model *m, const nrf_dataset *tr, const char *name, char *run,
                          size_t cap, double *secs) {
    nrf_train_job job;
    memset(&job, 0, sizeof job);
    job.t_start = nrf_now();
    snprintf(run, cap, "%s/%s", g_dir, name);
    job.out_dir = run;
    assert_int_equal(nrf_train_run(m, tr, &job), NRF_OK);
    if (secs) *secs = nrf_now() - job.t_start;
    return job.steps_done;
}

/* Loads RUN/model.nrf and returns its mean PSNR over te's 32x32 views on white. */
static double score_run(const char *run, const nrf_dataset *te, nrf_model *m2) {
    char path[600];
    snprintf(path, sizeof path, "%s/model.nrf", run);
    assert_int_equal(nrf_model_load(m2, path, 128, 0), NRF_OK);
    float bg[3] = {1, 1, 1};
    nrf_view_buffers vb = {0};
    float *gt = malloc(sizeof(float) * 3 * 32 * 32);
    double sum = 0;
    for (int k = 0; k < te->n; k++) {
        assert_int_equal(nrf_render_view(m2, &te->cams[k], bg, &vb), NRF_OK);
        for (int y = 0; y < 32; y++)
            for (int x = 0; x < 32; x++) nrf_dataset_pixel(te, k, x, y, bg, gt + 3 * (y * 32 + x));
        sum += nrf_psnr(vb.rgb, gt, 32, 32);
    }
    free(gt);
    nrf_view_buffers_free(&vb);
    return sum / te->n;
}

/* A view through a distorted lens: nrf_render_view keeps the undistorted image-plane points
 * for the intrinsics it last saw; every ray it hands the renderer is still the pixel's
 * nrf_camera_ray when the pose changes (the points reused) and when the lens changes (made
 * again), and the view is the one fresh buffers render. */
static void test_view_rays_distorted(void **state) {
    (void)state;
    omp_set_num_threads(2);
    nrf_dataset ds;
    nrf_model m;
    small_model(&ds, &m, 0, 3);
    float bg[3] = {1, 1, 1};
    nrf_view_buffers vb = {0};
    for (int v = 0; v < 4; v++) {
        nrf_camera cam = ds.cams[v % 2];
        nrf_camera_resize(&cam, 24, 20);
        cam.model = v < 3 ? 1 : 2;
        cam.k[0] = v < 2 ? -0.12f : 0.08f, cam.k[1] = 0.03f, cam.p[0] = 1e-3f, cam.p[1] = -2e-3f;
        assert_int_equal(nrf_render_view(&m, &cam, bg, &vb), NRF_OK);
        for (int i = 0; i < 24 * 20; i++) {
            int p = vb.pix[i];
            float o[3], d[3];
            nrf_camera_ray(&cam, (float)(p % 24) + 0.5f, (float)(p / 24) + 0.5f, o, d);
            for (int k = 0; k < 3; k++) {
                assert_float_equal(vb.to[3 * i + k], o[k], 1e-6);
                assert_float_equal(vb.td[3 * i + k], d[k], 1e-6);
            }
        }
        nrf_view_buffers fresh = {0};
        assert_int_equal(nrf_render_view(&m, &cam, bg, &fresh), NRF_OK);
        for (int i = 0; i < 3 * 24 * 20; i++) assert_float_equal(vb.rgb[i], fresh.rgb[i], 1e-6);
        nrf_view_buffers_free(&fresh);
    }
    nrf_view_buffers_free(&vb);
    nrf_model_free(&m);
    nrf_dataset_free(&ds);
}

static void test_demo_scene_psnr_floor(void **state) {
    (void)state;
    omp_set_num_threads(2);
    nrf_dataset tr, te;
    load_split(&tr, "train");
    load_split(&te, "test");
    nrf_config c;
    small_config(&c);
    c.steps = 300;
    c.seed = 1;
    nrf_model m;
    assert_int_equal(nrf_model_create(&m, &c, NRF_GEOM(tr.near, tr.far, NULL, c.chunk, 0), 1),
                     NRF_OK);
    nrf_model_init_params(&m, c.seed);
    char run[512];
    assert_int_equal(train_into(&m, &tr, "run", run, sizeof run, NULL), 300);
    /* reload from disk: exercises the model file, then score held-out views on white */
    nrf_model m2;
    double psnr = score_run(run, &te, &m2);
    fprintf(stderr, "demo scene, 300 steps: held-out PSNR %.2f dB\n", psnr);
    /* reaches 17.64 dB (seed 1, any thread count); an untrained or constant-colour model scores
     * about 11 dB here */
    assert_true(psnr > 17.2);
    nrf_model_free(&m2);
    nrf_model_free(&m);
    nrf_dataset_free(&tr);
    nrf_dataset_free(&te);
}

static void test_ngp_demo_scene_psnr_floor(void **state) {
    (void)state;
    omp_set_num_threads(2);
    nrf_dataset tr, te;
    load_split(&tr, "train");
    load_split(&te, "test");
    nrf_config c;
    nrf_config_default(&c, "ngp");
    c.levels = 8;
    c.log2_table = 14;
    c.finest_res = 128;
    c.target_samples = 1 << 14;
    c.rays_per_batch = 512;
    c.grid_res = 64;
    c.steps = 300;
    c.seed = 3;
    nrf_model m;
    assert_int_equal(
        nrf_model_create(&m, &c, NRF_GEOM(tr.near, tr.far, tr.aabb, 1 << 14, 2 * c.target_samples),
                         1),
        NRF_OK);
    nrf_model_init_params(&m, c.seed);
    char run[512];
    train_into(&m, &tr, "run_ngp", run, sizeof run, NULL);
    nrf_model m2;
    double psnr = score_run(run, &te, &m2);
    assert_string_equal(m2.ops->name, "ngp");
    /* the grid must have carved away most of the empty box */
    nrf_model_stats ms;
    nrf_model_stats_get(&m2, &ms);
    assert_true(ms.occupied < 0.2); /* 0.123 today */
    fprintf(stderr, "ngp on the demo scene, 300 steps: held-out PSNR %.2f dB (occupied %.3f)\n",
            psnr, ms.occupied);
    assert_true(psnr > 22.2); /* reaches 22.69 dB (seed 3, any thread count) */
    nrf_model_free(&m2);
    nrf_model_free(&m);
    nrf_dataset_free(&tr);
    nrf_dataset_free(&te);
}

/* nerfacto (model/arch_nerfacto.c: the hash-grid field of the ngp case above, sampled by two
 * proposal density networks) on the same scene and budget: 300 steps of 512 rays. */
static void test_nerfacto_demo_scene_psnr_floor(void **state) {
    (void)state;
    omp_set_num_threads(2);
    nrf_dataset tr, te;
    load_split(&tr, "train");
    load_split(&te, "test");
    nrf_config c;
    nrf_config_default(&c, "nerfacto");
    c.levels = 8;
    c.log2_table = 14;
    c.finest_res = 128;
    c.rays_per_batch = 512;
    c.prop_log2_table = 12;
    c.prop_res[0] = 64, c.prop_res[1] = 128;
    c.prop_samples[0] = 128, c.prop_samples[1] = 64, c.nerf_samples = 32;
    c.anneal_steps = 100;
    c.steps = 300;
    c.seed = 3;
    nrf_model m;
    assert_int_equal(nrf_model_create(&m, &c, NRF_GEOM(tr.near, tr.far, tr.aabb, 0, 0), 1), NRF_OK);
    nrf_model_init_params(&m, c.seed);
    char run[512];
    double t_train;
    assert_int_equal(train_into(&m, &tr, "run_nerfacto", run, sizeof run, &t_train), 300);
    nrf_model m2;
    double psnr = score_run(run, &te, &m2);
    assert_string_equal(m2.ops->name, "nerfacto");
    fprintf(stderr,
            "nerfacto on the demo scene, 300 steps: held-out PSNR %.2f dB (trained in %.1f s)\n",
            psnr, t_train);
    assert_true(psnr > 22.5); /* measured 23.25 dB on 2026-12-24 */
    nrf_model_free(&m2);
    nrf_model_free(&m);
    nrf_dataset_free(&tr);
    nrf_dataset_free(&te);
}

/* The error map draws pixels in proportion to its cells' errors: cells no ray has reached
 * weigh 1, a reached cell its moving average; every draw lies in its view and its cell. */
static void test_error_map_draws(void **state) {
    (void)state;
    nrf_camera cams[2];
    memset(cams, 0, sizeof cams);
    cams[0].w = 40, cams[0].h = 24, cams[1].w = 20, cams[1].h = 33;
    nrf_dataset ds;
    memset(&ds, 0, sizeof ds);
    ds.n = 2, ds.cams = cams;
    nrf_errmap em;
    assert_int_equal(nrf_errmap_init(&em, &ds), NRF_OK);
    assert_int_equal((int)em.total, 3 * 2 + 2 * 3); /* 40x24: 3x2 cells, 20x33: 2x3 */
    nrf_rng rng;
    nrf_rng_init(&rng, 11, 3);
    int hits[12] = {0}, n = 24000;
    for (int i = 0; i < n; i++) { /* nothing reached yet: uniform over the cells */
        int k, x, y;
        nrf_errmap_draw(&em, &rng, &k, &x, &y);
        assert_true(k >= 0 && k < 2 && x >= 0 && x < cams[k].w && y >= 0 && y < cams[k].h);
        hits[em.off[k] + (size_t)(y / NRF_ERRMAP_CELL) * (size_t)em.gw[k] + x / NRF_ERRMAP_CELL]++;
    }
    for (int c = 0; c < 12; c++) assert_true(abs(hits[c] - n / 12) < n / 60);
    /* every cell reached with a small error, one (view 1, cell (1, 2)) with a large one */
    for (int k = 0; k < 2; k++)
        for (int y = 0; y < cams[k].h; y += NRF_ERRMAP_CELL)
            for (int x = 0; x < cams[k].w; x += NRF_ERRMAP_CELL)
                nrf_errmap_add(&em, k, x, y, k == 1 && x == 16 && y == 32 ? 0.5f : 0.01f);
    nrf_errmap_rebuild(&em);
    int in = 0;
    for (int i = 0; i < n; i++) {
        int k, x, y;
        nrf_errmap_draw(&em, &rng, &k, &x, &y);
        assert_true(k >= 0 && k < 2 && x >= 0 && x < cams[k].w && y >= 0 && y < cams[k].h);
        in += k == 1 && x >= 16 && y >= 32;
    }
    double want = 0.5 / (0.5 + 11 * 0.01); /* 0.82 */
    fprintf(stderr, "error map: %.3f of the draws in the hard cell (expected %.3f)\n",
            (double)in / n, want);
    assert_true(fabs((double)in / n - want) < 0.02);
    nrf_errmap_free(&em);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_error_map_draws),
        cmocka_unit_test(test_view_rays_distorted),
        cmocka_unit_test(test_threads_agree),
        cmocka_unit_test(test_nonfinite_step_skipped),
        cmocka_unit_test(test_demo_scene_psnr_floor),
        cmocka_unit_test(test_ngp_demo_scene_psnr_floor),
        cmocka_unit_test(test_nerfacto_demo_scene_psnr_floor),
    };
    return nrf_run_tests(tests, setup, teardown);
}
