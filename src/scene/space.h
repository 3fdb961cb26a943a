/* Field coordinates: where a world point lands in the unit cube that the hash grid and the
 * occupancy grid cover. Bounded scenes map the aabb linearly onto [0,1]^3. Unbounded scenes
 * (real captures) use the mip-NeRF 360 contraction with the max norm: with y the point in
 * units of the inner box (centre 0, half-size 1), y stays as it is inside the box and becomes
 * (2 - 1/|y|) y/|y| outside, so all of space fits in [-2,2]^3, which maps linearly onto
 * [0,1]^3. The inner box keeps half the grid's resolution along each axis. */
#ifndef NRF_SCENE_SPACE_H
#define NRF_SCENE_SPACE_H

#include <math.h>

/* Largest contracted norm used for sampling the outer shell (|y| = 1/(2 - 1.995) = 200). */
#define NRF_CONTRACT_MAX 1.995f

static inline void nrf_space_to_unit(const float aabb[6], int contract, const float p[3],
                                     float u[3]) {
    if (!contract) {
        for (int k = 0; k < 3; k++) u[k] = (p[k] - aabb[k]) / (aabb[k + 3] - aabb[k]);
        return;
    }
    float y[3], m = 0;
    for (int k = 0; k < 3; k++) {
        float h = 0.5f * (aabb[k + 3] - aabb[k]);
        y[k] = (p[k] - (aabb[k] + h)) / h;
        float a = fabsf(y[k]);
        if (a > m) m = a;
    }
    float s = m > 1.0f ? (2.0f - 1.0f / m) / m : 1.0f;
    for (int k = 0; k < 3; k++) u[k] = 0.25f * (y[k] * s + 2.0f);
}

/* Inverse of nrf_space_to_unit (contracted norms are clamped to NRF_CONTRACT_MAX). */
static inline void nrf_space_from_unit(const float aabb[6], int contract, const float u[3],
                                       float p[3]) {
    if (!contract) {
        for (int k = 0; k < 3; k++) p[k] = aabb[k] + u[k] * (aabb[k + 3] - aabb[k]);
        return;
    }
    float y[3], m = 0;
    for (int k = 0; k < 3; k++) {
        y[k] = 4.0f * u[k] - 2.0f;
        float a = fabsf(y[k]);
        if (a > m) m = a;
    }
    float s = 1.0f;
    if (m > 1.0f) {
        float mc = m < NRF_CONTRACT_MAX ? m : NRF_CONTRACT_MAX;
        s = 1.0f / ((2.0f - mc) * m); /* |y_world| = 1/(2 - m) */
    }
    for (int k = 0; k < 3; k++) {
        float h = 0.5f * (aabb[k + 3] - aabb[k]);
        p[k] = aabb[k] + h + h * y[k] * s;
    }
}

#endif
