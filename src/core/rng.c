#include "core/rng.h"

#include <math.h>

float nrf_rng_normal(nrf_rng *r) {
    float u1 = nrf_rng_f32(r), u2 = nrf_rng_f32(r);
    if (u1 < 1e-12f) u1 = 1e-12f;
    return sqrtf(-2.0f * logf(u1)) * cosf(6.28318530718f * u2);
}
