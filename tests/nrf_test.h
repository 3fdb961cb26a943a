/* Shared by the C tests. A case that cannot run (data, a program or a CPU feature missing) calls
 * NRF_SKIP("why"), which prints the reason and skips it; nrf_run_tests() then makes the test
 * program exit 77, which CTest reports as "Not Run / Skipped" (SKIP_RETURN_CODE 77), so a
 * missing prerequisite never reads as a pass. A failure still exits 1, skipped cases or not.
 * Include after <cmocka.h>. */
#ifndef NRF_TEST_H
#define NRF_TEST_H

#include <stdio.h>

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

#endif
