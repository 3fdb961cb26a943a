/* Shared by the C tests. A case that cannot run (data, a program or a CPU feature missing) calls
 * NRF_SKIP("why"), which prints the reason and skips it; nrf_run_tests() then makes the test
 * program exit 77, which CTest reports as "Not Run / Skipped" (SKIP_RETURN_CODE 77), so a
 * missing prerequisite never reads as a pass, even when every other case passed (.ci/run fails
 * on any skip: scripts/ctest_no_skips.py). cmocka's own skip() is counted the same way. A
 * failure still exits 1, skipped cases or not. Include after <cmocka.h>. */
#ifndef NRF_TEST_H
#define NRF_TEST_H

#include "core/fs.h"
#include "core/log.h"
#include "scene/synth.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define NRF_TEST_SKIPPED 77

static int nrf_test_skips;

/* cmocka's skip(), counted: a case that calls it directly also makes the program exit 77. */
#undef skip
#define skip()                                                                                     \
    do {                                                                                           \
        nrf_test_skips++;                                                                          \
        _skip(__FILE__, __LINE__);                                                                 \
    } while (0)

#define NRF_SKIP(...)                                                                              \
    do {                                                                                           \
        fprintf(stderr, "SKIPPED: ");                                                              \
        fprintf(stderr, __VA_ARGS__);                                                              \
        fputc('\n', stderr);                                                                       \
        skip();                                                                                    \
    } while (0)

static inline int nrf_run_tests_(const char *name, const struct CMUnitTest *tests, size_t n,
                                 CMFixtureFunction setup, CMFixtureFunction teardown) {
    /* NRF_TEST_FILTER=PATTERN (cmocka's wildcards) runs only the matching cases: for development */
    const char *filter = getenv("NRF_TEST_FILTER");
    if (filter && *filter) {
        fprintf(stderr, "%s: NRF_TEST_FILTER=%s: only the matching cases run\n", name, filter);
        cmocka_set_test_filter(filter);
    }
    int failed = _cmocka_run_group_tests(name, tests, n, setup, teardown);
    if (failed) return 1;
    if (nrf_test_skips) {
        fprintf(stderr, "%s: %d case%s skipped (see SKIPPED above): exit %d\n", name,
                nrf_test_skips, nrf_test_skips == 1 ? "" : "s", NRF_TEST_SKIPPED);
        return NRF_TEST_SKIPPED;
    }
    return 0;
}

#define nrf_run_tests(tests, setup, teardown)                                                      \
    nrf_run_tests_(#tests, tests, sizeof(tests) / sizeof((tests)[0]), setup, teardown)

/* The nerfc program: $NRF_NERFC (ctest sets it), else the nerfc beside this test program (the
 * build folder holds both); NULL when neither is an executable file. */
static inline const char *nrf_test_nerfc(void) {
    static char path[1024];
    const char *env = getenv("NRF_NERFC");
    if (env && access(env, X_OK) == 0) return env;
    ssize_t n = readlink("/proc/self/exe", path, sizeof path - 8);
    if (n <= 0) return NULL;
    path[n] = 0;
    char *slash = strrchr(path, '/');
    if (!slash) return NULL;
    memcpy(slash + 1, "nerfc", 6);
    return access(path, X_OK) == 0 ? path : NULL;
}

/* ---- the fixture most C tests share: a temporary folder, the synthetic scene in it ---- */

/* Makes the folder "/tmp/nrf_test_<name>_XXXXXX" (dir [cap] gets its path) and quiets the log;
 * 0 on success (a cmocka setup's return). */
static inline int nrf_test_tmpdir(char *dir, size_t cap, const char *name) {
    snprintf(dir, cap, "/tmp/nrf_test_%s_XXXXXX", name);
    if (!mkdtemp(dir)) return -1;
    nrf_log_set_quiet(1);
    return 0;
}

/* Removes dir and everything in it; 0 on success (a cmocka teardown's return). */
static inline int nrf_test_rmtree(const char *dir) {
    char cmd[600];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
    return system(cmd) == 0 ? 0 : -1;
}

/* The synthetic scene's defaults (scene/synth.h) at side x side pixels with these views. */
static inline nrf_synth_opts nrf_test_synth_opts(int side, int n_train, int n_val, int n_test) {
    nrf_synth_opts so;
    nrf_synth_opts_default(&so);
    so.width = so.height = side;
    so.n_train = n_train, so.n_val = n_val, so.n_test = n_test;
    return so;
}

/* Writes the synthetic scene so into dir, made first; 0 on success. */
static inline int nrf_test_synth_write(const char *dir, const nrf_synth_opts *so) {
    return nrf_mkdirs(dir) == NRF_OK && nrf_synth_write(dir, so) == NRF_OK ? 0 : -1;
}

#endif
