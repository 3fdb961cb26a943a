/* Masks are exact: a masked pixel is never drawn for training, so what a masked region holds
 * cannot change the model; and the numerical guard covers every parameter (hash tables too). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/log.h"
#include "core/rng.h"
#include "scene/synth.h"
#include "train/train.h"

#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static char g_dir[256];

static int setup(void **state) {
    (void)state;
    if (nrf_test_tmpdir(g_dir, sizeof g_dir, "masks")) return -1;
    nrf_synth_opts so = nrf_test_synth_opts(32, 20, 1, 1);
    char data[512];
    snprintf(data, sizeof data, "%s/data", g_dir);
    return nrf_test_synth_write(data, &so);
}

static int teardown(void **state) {
    (void)state;
    return nrf_test_rmtree(g_dir);
}

static void load_train(nrf_dataset *ds) {
    char data[512];
    snprintf(data, sizeof data, "%s/data", g_dir);
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = "train";
    assert_int_equal(nrf_dataset_load_blender(ds, data, &lo), NRF_OK);
}

/* Keeps about `keep` of the pixels (fixed seed), the rest masked out. */
static size_t add_mask(nrf_dataset *ds, double keep) {
    ds->mask = malloc(ds->n_pixels);
    assert_non_null(ds->mask);
    nrf_rng rng;
    nrf_rng_init(&rng, 42, 7);
    size_t kept = 0;
    for (size_t i = 0; i < ds->n_pixels; i++) {
        ds->mask[i] = nrf_rng_f32(&rng) < keep;
        kept += ds->mask[i];
    }
    return kept;
}

static int masked(const nrf_dataset *ds, int k, int x, int y) {
    return !ds->mask[ds->offset[k] / 4 + (size_t)y * ds->cams[k].w + x];
}

/* With 5% of the pixels kept, no draw lands on a masked one (the old sampler, 32 rejection
 * draws then the last, put about 19% of its rays there), and every kept pixel is drawn about
 * equally often. */
static void test_sampler_never_draws_masked(void **state) {
    (void)state;
    nrf_dataset ds;
    load_train(&ds);
    size_t kept = add_mask(&ds, 0.05);
    assert_true(kept > 500);
    nrf_pixel_sampler ps;
    assert_int_equal(nrf_pixel_sampler_init(&ps, &ds), NRF_OK);
    assert_int_equal(ps.n, kept);
    nrf_rng rng;
    nrf_rng_init(&rng, 1, 2);
    unsigned *hits = calloc(ds.n_pixels, sizeof *hits);
    size_t draws = 400 * kept, bad = 0;
    for (size_t i = 0; i < draws; i++) {
        int k, x, y;
        nrf_pixel_sampler_draw(&ps, &rng, &k, &x, &y);
        assert_true(k >= 0 && k < ds.n && x >= 0 && x < ds.cams[k].w && y >= 0 && y < ds.cams[k].h);
        bad += masked(&ds, k, x, y);
        hits[ds.offset[k] / 4 + (size_t)y * ds.cams[k].w + x]++;
    }
    assert_int_equal(bad, 0);
    /* uniform over the kept pixels: 400 expected each, chi-square per degree of freedom ~1 */
    double chi = 0;
    for (size_t i = 0; i < ds.n_pixels; i++)
        if (ds.mask[i]) chi += (hits[i] - 400.0) * (hits[i] - 400.0) / 400.0;
    chi /= (double)(kept - 1);
    fprintf(stderr, "masked draws %zu of %zu; chi-square per dof %.3f\n", bad, draws, chi);
    assert_true(chi > 0.8 && chi < 1.2);
    free(hits);
    nrf_pixel_sampler_free(&ps);
    /* every pixel masked: a clear error, no endless loop */
    memset(ds.mask, 0, ds.n_pixels);
    assert_int_equal(nrf_pixel_sampler_init(&ps, &ds), NRF_ERR_ARG);
    assert_non_null(strstr(nrf_last_error(), "masked out"));
    nrf_dataset_free(&ds);
}

static void small_ngp(nrf_config *c) {
    nrf_config_default(c, "ngp");
    c->levels = 4, c->log2_table = 12, c->target_samples = 8192, c->grid_res = 32;
    c->steps = 40;
    c->seed = 5;
}

/* Trains a small ngp model on ds into g_dir/name; returns its parameters (malloc'ed). */
static float *train_copy(nrf_dataset *ds, const char *name, size_t *np) {
    nrf_config c;
    small_ngp(&c);
    nrf_model m;
    assert_int_equal(nrf_model_create(&m, &c, NRF_GEOM(ds->near, ds->far, ds->aabb, 1 << 14, 0), 1),
                     NRF_OK);
    nrf_model_init_params(&m, c.seed);
    nrf_train_job job;
    memset(&job, 0, sizeof job);
    job.t_start = nrf_now();
    job.quiet = 1;
    char run[512];
    snprintf(run, sizeof run, "%s/%s", g_dir, name);
    job.out_dir = run;
    assert_int_equal(nrf_train_run(&m, ds, &job), NRF_OK);
    float *p = malloc(sizeof(float) * m.n_params);
    memcpy(p, m.params, sizeof(float) * m.n_params);
    *np = m.n_params;
    nrf_model_free(&m);
    return p;
}

/* The masked regions of a copy hold noise: same seed, steps and threads give the same model,
 * bit for bit. */
static void test_masked_noise_trains_same_model(void **state) {
    (void)state;
    omp_set_num_threads(2);
    nrf_dataset a, b;
    load_train(&a);
    load_train(&b);
    add_mask(&a, 0.1); /* the old sampler drew a masked pixel for 0.9^32 = 3.4% of rays */
    add_mask(&b, 0.1);
    nrf_rng rng;
    nrf_rng_init(&rng, 9, 9);
    size_t changed = 0;
    for (int k = 0; k < b.n; k++)
        for (int y = 0; y < b.cams[k].h; y++)
            for (int x = 0; x < b.cams[k].w; x++) {
                if (!masked(&b, k, x, y)) continue;
                uint8_t *p = b.pixels + b.offset[k] + ((size_t)y * b.cams[k].w + x) * 4;
                for (int ch = 0; ch < 4; ch++) p[ch] = (uint8_t)nrf_rng_u32(&rng);
                changed++;
            }
    assert_true(changed > b.n_pixels / 2);
    size_t na, nb;
    float *pa = train_copy(&a, "clean", &na);
    float *pb = train_copy(&b, "noise", &nb);
    assert_int_equal(na, nb);
    size_t diff = 0;
    for (size_t i = 0; i < na; i++) diff += memcmp(pa + i, pb + i, sizeof(float)) != 0;
    fprintf(stderr, "clean vs noise under the mask: %zu of %zu parameters differ\n", diff, na);
    assert_int_equal(diff, 0);
    free(pa);
    free(pb);
    nrf_dataset_free(&a);
    nrf_dataset_free(&b);
}

/* ---- the numerical guard ---- */

static double (*g_real_batch)(nrf_model *, const nrf_ray_batch *);
static size_t g_poison_index;
static int64_t g_poison_from = -1;

/* The real batch, then a NaN in one gradient entry from step g_poison_from on: the loss stays
 * finite, only the gradient is not. */
static double poisoned_batch(nrf_model *m, const nrf_ray_batch *b) {
    double mse = g_real_batch(m, b);
    if (g_poison_from >= 0 && m->step >= g_poison_from) m->grads[g_poison_index] = NAN;
    return mse;
}

static void make_batch(const nrf_dataset *ds, int B, nrf_rng *rng, float *o, float *d, float *tg,
                       float *bg) {
    for (int i = 0; i < B; i++) {
        int k = (int)nrf_rng_below(rng, (uint32_t)ds->n);
        int x = (int)nrf_rng_below(rng, 32), y = (int)nrf_rng_below(rng, 32);
        nrf_camera_ray(&ds->cams[k], x + 0.5f, y + 0.5f, o + 3 * i, d + 3 * i);
        float b[3] = {1, 1, 1};
        memcpy(bg + 3 * i, b, sizeof b);
        nrf_dataset_pixel(ds, k, x, y, b, tg + 3 * i);
    }
}

/* A non-finite gradient in the hash table (the loss finite) skips the step: no parameter and
 * no moment changes. Before, the guard looked at the MLP gradients only and the NaN reached the
 * table. */
static void test_guard_nonfinite_gradient(void **state) {
    (void)state;
    nrf_dataset ds;
    load_train(&ds);
    nrf_config c;
    small_ngp(&c);
    nrf_model m;
    assert_int_equal(nrf_model_create(&m, &c, NRF_GEOM(ds.near, ds.far, ds.aabb, 1024, 0), 1),
                     NRF_OK);
    nrf_model_init_params(&m, 3);
    nrf_model_ops ops = *m.ops;
    g_real_batch = ops.train_batch;
    ops.train_batch = poisoned_batch;
    m.ops = &ops;
    nrf_param_group g[NRF_MAX_PARAM_GROUPS];
    assert_true(m.ops->param_groups(&m, g) >= 2);
    g_poison_index = g[0].offset + g[0].count / 2; /* inside the hash tables */
    enum { B = 256 };
    static float o[3 * B], d[3 * B], tg[3 * B], bg[3 * B];
    nrf_rng rng;
    nrf_rng_init(&rng, 4, 4);
    for (int s = 0; s < 3; s++) {
        assert_int_equal(nrf_model_update(&m, m.step, 1), NRF_OK);
        make_batch(&ds, B, &rng, o, d, tg, bg);
        assert_true(isfinite(nrf_train_step(&m, B, o, d, tg, bg, (uint64_t)s, 1e-2)));
    }
    size_t n = m.n_params;
    float *before = malloc(sizeof(float) * 3 * n);
    memcpy(before, m.params, sizeof(float) * n);
    memcpy(before + n, m.adam_m, sizeof(float) * n);
    memcpy(before + 2 * n, m.adam_v, sizeof(float) * n);
    g_poison_from = 0;
    make_batch(&ds, B, &rng, o, d, tg, bg);
    double mse = nrf_train_step(&m, B, o, d, tg, bg, 99, 1e-2);
    assert_true(isnan(mse));
    assert_memory_equal(before, m.params, sizeof(float) * n);
    assert_memory_equal(before + n, m.adam_m, sizeof(float) * n);
    assert_memory_equal(before + 2 * n, m.adam_v, sizeof(float) * n);
    g_poison_from = -1;
    free(before);
    nrf_model_free(&m);
    nrf_dataset_free(&ds);
}

/* A run whose gradients stay non-finite rolls back to its checkpoint three times, then ends with
 * a clear error; the checkpoint on disk stays finite and loadable. */
static void test_guard_run_rolls_back_then_stops(void **state) {
    (void)state;
    nrf_dataset ds;
    load_train(&ds);
    nrf_config c;
    small_ngp(&c);
    c.steps = 200;
    nrf_model m;
    assert_int_equal(nrf_model_create(&m, &c, NRF_GEOM(ds.near, ds.far, ds.aabb, 1 << 14, 0), 1),
                     NRF_OK);
    nrf_model_init_params(&m, c.seed);
    nrf_model_ops ops = *m.ops;
    g_real_batch = ops.train_batch;
    ops.train_batch = poisoned_batch;
    m.ops = &ops;
    g_poison_index = 17;
    g_poison_from = 20;
    nrf_train_job job;
    memset(&job, 0, sizeof job);
    job.t_start = nrf_now();
    job.quiet = 1;
    job.ckpt_steps = 10;
    char run[512], path[600];
    snprintf(run, sizeof run, "%s/guard", g_dir);
    snprintf(path, sizeof path, "%s/model.nrf", run);
    job.out_dir = run;
    assert_int_equal(nrf_train_run(&m, &ds, &job), NRF_ERR_STATE);
    assert_non_null(strstr(nrf_last_error(), "diverged"));
    assert_true(job.skipped_steps >= 32); /* 8 in a row, three rollbacks, then 8 more */
    g_poison_from = -1;
    nrf_model t;
    assert_int_equal(nrf_model_load(&t, path, 0, 0), NRF_OK);
    assert_int_equal(t.step, 20);
    for (size_t i = 0; i < t.n_params; i++) assert_true(isfinite(t.params[i]));
    nrf_model_free(&t);
    nrf_model_free(&m);
    nrf_dataset_free(&ds);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sampler_never_draws_masked),
        cmocka_unit_test(test_masked_noise_trains_same_model),
        cmocka_unit_test(test_guard_nonfinite_gradient),
        cmocka_unit_test(test_guard_run_rolls_back_then_stops),
    };
    return nrf_run_tests(tests, setup, teardown);
}
