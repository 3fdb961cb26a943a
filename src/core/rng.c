#include "core/rng.h"

#include <math.h>

float nrf_rng_normal(nrf_rng *r) {
    float u1 = nrf_rng_f32(r), u2 = nrf_rng_f32(r);
    if (u1 < 1e-12f) u1 = 1e-12f;
    return sqrtf(-2.0f * logf(u1)) * cosf(6.28318530718f * u2);
}

/* The LCG's jump-ahead (Brown 1994, as in O'Neill's pcg_advance): the affine step composed with
 * itself by squaring. */
void nrf_rng_advance(nrf_rng *r, uint64_t delta) {
    uint64_t cur_mult = 6364136223846793005ULL, cur_plus = r->inc, acc_mult = 1, acc_plus = 0;
    while (delta > 0) {
        if (delta & 1) {
            acc_mult *= cur_mult;
            acc_plus = acc_plus * cur_mult + cur_plus;
        }
        cur_plus = (cur_mult + 1) * cur_plus;
        cur_mult *= cur_mult;
        delta >>= 1;
    }
    r->state = acc_mult * r->state + acc_plus;
}
