/* SHA-256 (core/digest.h) against the FIPS 180-4 examples, whole and fed in pieces, and the list
 * of items the ranks of a job compare (core/dist.h). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/digest.h"
#include "core/dist.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void hex(const uint8_t d[NRF_DIGEST_BYTES], char out[2 * NRF_DIGEST_BYTES + 1]) {
    for (int i = 0; i < NRF_DIGEST_BYTES; i++) snprintf(out + 2 * i, 3, "%02x", d[i]);
}

static void test_known_digests(void **state) {
    (void)state;
    static const char *in[] = {"", "abc",
                               "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"};
    static const char *want[] = {
        "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855",
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad",
        "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"};
    for (int i = 0; i < 3; i++) {
        uint8_t d[NRF_DIGEST_BYTES];
        char h[2 * NRF_DIGEST_BYTES + 1];
        nrf_sha256(in[i], strlen(in[i]), d);
        hex(d, h);
        assert_string_equal(h, want[i]);
    }
}

/* A million 'a' in pieces of every size from 1 to 129 bytes gives the one-call digest. */
static void test_pieces(void **state) {
    (void)state;
    size_t n = 1000000;
    char *a = malloc(n);
    assert_non_null(a);
    memset(a, 'a', n);
    nrf_sha256_ctx s;
    nrf_sha256_init(&s);
    for (size_t o = 0, k = 1; o < n; o += k, k = k % 129 + 1)
        nrf_sha256_update(&s, a + o, o + k <= n ? k : n - o);
    uint8_t d[NRF_DIGEST_BYTES];
    char h[2 * NRF_DIGEST_BYTES + 1];
    nrf_sha256_final(&s, d);
    hex(d, h);
    assert_string_equal(h, "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
    free(a);
}

/* Items keep their name, what is shown and the digest of their bytes; a job of one agrees. */
static void test_items(void **state) {
    (void)state;
    nrf_dist_items l;
    nrf_dist_items_init(&l);
    for (int k = 0; k < 300; k++) {
        int v = k;
        nrf_dist_items_add(&l, &v, sizeof v, k % 2 ? "odd" : NULL, "item %d", k);
    }
    assert_int_equal(l.n, 300);
    assert_false(l.oom);
    assert_string_equal(l.v[7].what, "item 7");
    assert_string_equal(l.v[7].shown, "odd");
    assert_string_equal(l.v[8].shown, "");
    int v = 7;
    uint8_t d[NRF_DIGEST_BYTES];
    nrf_sha256(&v, sizeof v, d);
    assert_memory_equal(l.v[7].digest, d, NRF_DIGEST_BYTES);
    assert_int_equal(nrf_dist_agree(&l, "test"), NRF_OK);
    nrf_dist_items_free(&l);
    assert_int_equal(l.n, 0);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_known_digests),
        cmocka_unit_test(test_pieces),
        cmocka_unit_test(test_items),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
