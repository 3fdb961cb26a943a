/* Shared by the C tests. A case that cannot run (data, a program or a CPU feature missing) calls
 * NRF_SKIP("why"), which prints the reason and skips it; nrf_run_tests() then makes the test
 * program exit 77, which CTest reports as "Not Run / Skipped" (SKIP_RETURN_CODE 77), so a
 * missing prerequisite never reads as a pass. A failure still exits 1, skipped cases or not.
 * Include after <cmocka.h>. */
#ifndef NRF_TEST_H
#define NRF_TEST_H

#include "core/fs.h"
#include "core/log.h"
#include "scene/synth.h"

#include <stdio.h>
#include <stdlib.h>

#define NRF_TEST_SKIPPED 77

static int nrf_test_skips;

#define NRF_SKIP(...)                                                                              \
    do {                                                                                           \
        fprintf(stderr, "SKIPPED: ");                                                              \
        fprintf(stderr, __VA_ARGS__);                                                              \
        fputc('\n', stderr);                                                                       \
        nrf_test_skips++;                                                                          \
        skip();                                                                                    \
    } while (0)

static inline int nrf_run_tests_(const char *name, const struct CMUnitTest *tests, size_t n,
                                 CMFixtureFunction setup, CMFixtureFunction teardown) {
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
