/* The architecture interface: every registered architecture is created, trained, saved, loaded
 * and rendered through nrf_model_ops alone, and a new one registered by a test (a wrapper
 * counting calls) is driven by the trainer without the trainer knowing it. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/log.h"
#include "scene/synth.h"
#include "train/train.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static char g_dir[256];

static int setup(void **state) {
    (void)state;
    if (nrf_test_tmpdir(g_dir, sizeof g_dir, "arch")) return -1;
    nrf_synth_opts so = nrf_test_synth_opts(24, 8, 1, 1);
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

/* Small shapes of every architecture (the options are the config's, shared by all). */
static void small(nrf_config *c, const char *arch) {
    nrf_config_default(c, arch);
    c->width = 32, c->depth = 2, c->n_coarse = 8, c->n_fine = 8, c->rays_per_batch = 64;
    c->chunk = 64;
    c->levels = 4, c->log2_table = 10, c->target_samples = 4096, c->grid_res = 16;
    c->steps = 6;
    c->seed = 2;
}

/* Every registered architecture through the table only: the registry finds it by name, a run
 * trains, the file it writes loads back to the same parameters, and renders finite colours. */
static void test_every_architecture_round_trips(void **state) {
    (void)state;
    nrf_dataset ds;
    load_train(&ds);
    assert_true(nrf_model_arch_count() >= 2);
    assert_null(nrf_model_arch("no-such-field"));
    for (int a = 0; a < nrf_model_arch_count(); a++) {
        const nrf_model_ops *ops = nrf_model_arch_at(a);
        assert_ptr_equal(nrf_model_arch(ops->name), ops);
        assert_non_null(ops->create);
        assert_non_null(ops->train_batch);
        assert_non_null(ops->render);
        assert_true(ops->default_seconds > 0 && ops->query_batch > 0);
        nrf_config c;
        small(&c, ops->name);
        nrf_model m;
        assert_int_equal(nrf_model_create(&m, &c, NRF_GEOM(ds.near, ds.far, ds.aabb, 0, 0), 1),
                         NRF_OK);
        assert_ptr_equal(m.ops, ops);
        nrf_model_init_params(&m, c.seed);
        nrf_train_job job;
        memset(&job, 0, sizeof job);
        job.t_start = nrf_now();
        job.quiet = 1;
        char run[512], path[600];
        snprintf(run, sizeof run, "%s/%s", g_dir, ops->name);
        snprintf(path, sizeof path, "%s/model.nrf", run);
        job.out_dir = run;
        assert_int_equal(nrf_train_run(&m, &ds, &job), NRF_OK);
        assert_int_equal(m.step, 6);
        nrf_model t;
        assert_int_equal(nrf_model_load(&t, path, 0, 0), NRF_OK);
        assert_string_equal(t.ops->name, ops->name);
        assert_int_equal(t.n_params, m.n_params);
        assert_memory_equal(t.params, m.params, sizeof(float) * m.n_params);
        float o[3 * 4], d[3 * 4], rgb[3 * 4], dep[4], op[4], bg[3] = {1, 1, 1};
        for (int i = 0; i < 4; i++)
            nrf_camera_ray(&ds.cams[0], 4.0f + 5 * i, 12.0f, o + 3 * i, d + 3 * i);
        assert_int_equal(nrf_model_render(&t, 4, o, d, bg, rgb, dep, op), NRF_OK);
        for (int i = 0; i < 12; i++) assert_true(isfinite(rgb[i]) && rgb[i] >= 0 && rgb[i] <= 1);
        float sig[4];
        assert_int_equal(nrf_model_density(&t, 4, o, sig, 0), NRF_OK);
        for (int i = 0; i < 4; i++) assert_true(sig[i] >= 0 && isfinite(sig[i]));
        fprintf(stderr, "%s: %zu parameters, trained, saved, loaded and rendered\n", ops->name,
                m.n_params);
        nrf_model_free(&t);
        nrf_model_free(&m);
    }
    nrf_dataset_free(&ds);
}

/* An architecture the trainer has never heard of: a table that wraps another one and counts
 * the calls the trainer makes. The run goes through it, step by step. */
static const nrf_model_ops *g_inner;
static int g_batches, g_updates, g_after;

static double counted_batch(nrf_model *m, const nrf_ray_batch *b) {
    g_batches++;
    return g_inner->train_batch(m, b);
}

static nrf_status counted_update(nrf_model *m, int64_t step, uint64_t seed) {
    g_updates++;
    return g_inner->update ? g_inner->update(m, step, seed) : NRF_OK;
}

static void counted_after(nrf_model *m, int n, int samples) {
    g_after++;
    if (g_inner->after_step) g_inner->after_step(m, n, samples);
}

static void test_new_architecture_needs_no_trainer_change(void **state) {
    (void)state;
    nrf_dataset ds;
    load_train(&ds);
    nrf_config c;
    small(&c, "ngp");
    nrf_model m;
    assert_int_equal(nrf_model_create(&m, &c, NRF_GEOM(ds.near, ds.far, ds.aabb, 0, 0), 1), NRF_OK);
    nrf_model_init_params(&m, c.seed);
    g_inner = m.ops;
    nrf_model_ops counted = *m.ops;
    counted.name = "ngp"; /* its file stays loadable by the registered one */
    counted.train_batch = counted_batch;
    counted.update = counted_update;
    counted.after_step = counted_after;
    m.ops = &counted;
    nrf_train_job job;
    memset(&job, 0, sizeof job);
    job.t_start = nrf_now();
    job.quiet = 1;
    char run[512];
    snprintf(run, sizeof run, "%s/counted", g_dir);
    job.out_dir = run;
    assert_int_equal(nrf_train_run(&m, &ds, &job), NRF_OK);
    assert_int_equal(g_batches, 6);
    assert_int_equal(g_updates, 6);
    assert_int_equal(g_after, 6);
    nrf_model_free(&m);
    nrf_dataset_free(&ds);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_every_architecture_round_trips),
        cmocka_unit_test(test_new_architecture_needs_no_trainer_change),
    };
    return nrf_run_tests(tests, setup, teardown);
}
