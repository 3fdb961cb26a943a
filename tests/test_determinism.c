/* End-to-end determinism of `nerfc train` with the default field (ngp): on the built-in scene,
 * the same seed and thread count give the same model, tensor for tensor and byte for byte (the
 * parameters, the Adam moments and the occupancy grid; the file's metadata also records the
 * elapsed seconds and the data path, which differ between runs and are not compared), and so do
 * one and two threads: every reduction runs in a fixed order whatever the thread count (the
 * GEMM's reductions over the batch in fixed chunks, the hash-grid and occupancy updates in a fixed
 * order; docs/architecture.md), so no tolerance is needed. The loss curves in metrics.jsonl are
 * compared too, and a different seed must give a different model (the comparison can fail). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/log.h"
#include "io/nrf.h"
#include "scene/synth.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define STEPS 40 /* the occupancy grid is updated at steps 0, 16 and 32 */

static char g_dir[256], g_data[300];

static int setup(void **state) {
    (void)state;
    snprintf(g_dir, sizeof g_dir, "/tmp/nrf_test_determinism_XXXXXX");
    if (!mkdtemp(g_dir)) return -1;
    nrf_log_set_quiet(1);
    snprintf(g_data, sizeof g_data, "%s/data", g_dir);
    nrf_synth_opts so;
    nrf_synth_opts_default(&so);
    so.width = so.height = 32;
    so.n_train = 30;
    so.n_val = 0;
    so.n_test = 2;
    return nrf_synth_write(g_data, &so) == NRF_OK ? 0 : -1;
}

static int teardown(void **state) {
    (void)state;
    char cmd[600];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", g_dir);
    return system(cmd) == 0 ? 0 : -1;
}

/* Trains RUN (a fresh folder under the test's folder) and returns the model's path. The field
 * is not named: the default one is tested. */
static const char *train(const char *run, int threads, int seed) {
    static char model[8][600];
    static int slot;
    const char *nerfc = getenv("NRF_NERFC");
    if (!nerfc || !*nerfc || access(nerfc, X_OK) != 0)
        fail_msg("NRF_NERFC does not name the nerfc program (ctest sets it)");
    char cmd[4096];
    /* passive waiting keeps a busy machine from slowing two spinning threads several times */
    snprintf(cmd, sizeof cmd,
             "OMP_WAIT_POLICY=passive '%s' train --data '%s' --out '%s/%s' --steps %d --threads %d "
             "--seed %d --quiet --batch-samples 16384 --log2-table 14 --levels 8 --grid-res 64 "
             "2>'%s/%s.log'",
             nerfc, g_data, g_dir, run, STEPS, threads, seed, g_dir, run);
    if (system(cmd) != 0) fail_msg("%s failed (see %s/%s.log)", cmd, g_dir, run);
    char *p = model[slot++ & 7];
    snprintf(p, 600, "%s/%s/model.nrf", g_dir, run);
    return p;
}

/* Number of tensors of a that are missing from b or differ from it in dtype, shape or bytes
 * (each named on stderr); *n_tensors gets a's tensor count. */
static int tensors_differ(const char *a, const char *b, int *n_tensors) {
    nrf_mf *ra = NULL, *rb = NULL;
    if (nrf_mf_open(&ra, a) != NRF_OK || nrf_mf_open(&rb, b) != NRF_OK)
        fail_msg("%s", nrf_last_error());
    int n = nrf_mf_tensor_count(ra), bad = 0;
    *n_tensors = n;
    if (nrf_mf_tensor_count(rb) != n) {
        fprintf(stderr, "%d tensors in %s, %d in %s\n", n, a, nrf_mf_tensor_count(rb), b);
        bad++;
    }
    for (int i = 0; i < n; i++) {
        const char *name;
        nrf_dtype dt;
        int nd, ndb;
        int64_t sh[4], shb[4];
        nrf_mf_tensor_at(ra, i, &name, &dt, &nd, sh);
        const void *da, *db;
        int64_t count = 1;
        for (int d = 0; d < nd; d++) count *= sh[d];
        if (nrf_mf_tensor(ra, name, dt, -1, &da, NULL, NULL) != NRF_OK ||
            nrf_mf_tensor(rb, name, dt, -1, &db, &ndb, shb) != NRF_OK || ndb != nd ||
            memcmp(sh, shb, sizeof(int64_t) * nd) != 0) {
            fprintf(stderr, "tensor '%s': missing from %s or of another type or shape\n", name, b);
            bad++;
            continue;
        }
        size_t bytes = (size_t)count * nrf_dtype_size(dt);
        if (memcmp(da, db, bytes) != 0) {
            size_t k = 0;
            while (((const unsigned char *)da)[k] == ((const unsigned char *)db)[k]) k++;
            fprintf(stderr, "tensor '%s' (%zu bytes): differs from byte %zu\n", name, bytes, k);
            bad++;
        }
    }
    int64_t sa = -1, sb = -2;
    if (nrf_mf_get_i64(ra, "train.step", &sa) != NRF_OK ||
        nrf_mf_get_i64(rb, "train.step", &sb) != NRF_OK || sa != sb || sa != STEPS) {
        fprintf(stderr, "train.step %lld and %lld, expected %d\n", (long long)sa, (long long)sb,
                STEPS);
        bad++;
    }
    nrf_mf_close(ra);
    nrf_mf_close(rb);
    return bad;
}

/* The "loss" of every step line of RUN/metrics.jsonl (as printed, so compared exactly). */
static int read_losses(const char *model, char losses[][32], int max) {
    char path[700];
    snprintf(path, sizeof path, "%s", model);
    char *slash = strrchr(path, '/');
    snprintf(slash + 1, sizeof path - (size_t)(slash + 1 - path), "metrics.jsonl");
    FILE *f = fopen(path, "r");
    if (!f) fail_msg("%s: cannot open", path);
    char line[4096];
    int n = 0;
    while (fgets(line, sizeof line, f) && n < max) {
        const char *p = strstr(line, "\"loss\":");
        if (!p || strstr(line, "\"event\"")) continue;
        sscanf(p + 7, "%31[^,}]", losses[n++]);
    }
    fclose(f);
    return n;
}

static void assert_same_run(const char *a, const char *b) {
    int n_tensors;
    int bad = tensors_differ(a, b, &n_tensors);
    fprintf(stderr, "%s vs %s: %d of %d tensors differ\n", a, b, bad, n_tensors);
    assert_int_equal(bad, 0);
    assert_true(n_tensors >= 2); /* the parameters and the occupancy grid at least */
    static char la[64][32], lb[64][32];
    int na = read_losses(a, la, 64), nb = read_losses(b, lb, 64);
    assert_int_equal(na, nb);
    assert_true(na >= STEPS / 10);
    for (int i = 0; i < na; i++)
        if (strcmp(la[i], lb[i])) fail_msg("loss line %d: %s vs %s", i, la[i], lb[i]);
}

static void test_same_seed_same_threads(void **state) {
    (void)state;
    const char *a = train("t2_a", 2, 7), *b = train("t2_b", 2, 7);
    assert_same_run(a, b);
    /* a different seed: different parameters (the comparison above can see a difference) */
    const char *c = train("t2_seed8", 2, 8);
    fprintf(stderr, "seed 7 vs seed 8 (must differ):\n");
    int n_tensors;
    assert_true(tensors_differ(a, c, &n_tensors) > 0);
}

static void test_one_vs_two_threads(void **state) {
    (void)state;
    char path[600];
    snprintf(path, sizeof path, "%s/t2_a/model.nrf", g_dir);
    const char *two = nrf_file_exists(path) ? path : train("t2_c", 2, 7);
    const char *one = train("t1", 1, 7);
    assert_same_run(one, two);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_same_seed_same_threads),
        cmocka_unit_test(test_one_vs_two_threads),
    };
    return nrf_run_tests(tests, setup, teardown);
}
