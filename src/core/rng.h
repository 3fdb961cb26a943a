/* PCG32 (O'Neill 2014): small, fast, reproducible across platforms. */
#ifndef NRF_CORE_RNG_H
#define NRF_CORE_RNG_H

#include <stdint.h>

typedef struct {
    uint64_t state, inc;
} nrf_rng;

static inline uint32_t nrf_rng_u32(nrf_rng *r) {
    uint64_t old = r->state;
    r->state = old * 6364136223846793005ULL + r->inc;
    uint32_t xorshifted = (uint32_t)(((old >> 18u) ^ old) >> 27u);
    uint32_t rot = (uint32_t)(old >> 59u);
    return (xorshifted >> rot) | (xorshifted << ((-rot) & 31));
}

static inline void nrf_rng_init(nrf_rng *r, uint64_t seed, uint64_t stream) {
    r->state = 0u;
    r->inc = (stream << 1u) | 1u;
    nrf_rng_u32(r);
    r->state += seed;
    nrf_rng_u32(r);
}

/* Uniform in [0, 1). */
static inline float nrf_rng_f32(nrf_rng *r) {
    return (float)(nrf_rng_u32(r) >> 8) * 0x1.0p-24f;
}

/* Uniform integer in [0, n). */
static inline uint32_t nrf_rng_below(nrf_rng *r, uint32_t n) {
    return (uint32_t)(((uint64_t)nrf_rng_u32(r) * n) >> 32);
}

/* Skips delta draws of nrf_rng_u32 in O(log delta) (a rank's place in a shared stream). */
void nrf_rng_advance(nrf_rng *r, uint64_t delta);

/* Standard normal via Box-Muller. */
float nrf_rng_normal(nrf_rng *r);

#endif
