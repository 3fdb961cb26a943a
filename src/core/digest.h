/* SHA-256 (FIPS 180-4): the digests the ranks of a job compare before they compute together
 * (core/dist.h nrf_dist_agree). Incremental: init, any number of updates, final. */
#ifndef NRF_CORE_DIGEST_H
#define NRF_CORE_DIGEST_H

#include <stddef.h>
#include <stdint.h>

#define NRF_DIGEST_BYTES 32

typedef struct {
    uint32_t h[8];
    uint64_t len; /* bytes hashed so far */
    uint8_t buf[64];
    size_t fill; /* bytes waiting in buf */
} nrf_sha256_ctx;

void nrf_sha256_init(nrf_sha256_ctx *s);
void nrf_sha256_update(nrf_sha256_ctx *s, const void *data, size_t n);
void nrf_sha256_final(nrf_sha256_ctx *s, uint8_t out[NRF_DIGEST_BYTES]);
/* The digest of n bytes at data, in one call. */
void nrf_sha256(const void *data, size_t n, uint8_t out[NRF_DIGEST_BYTES]);

#endif
