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

/* Vector-Jacobian product of nrf_space_to_unit at p: g_p = (du/dp)^T g_u (g_p may alias g_u).
 * Contracted, outside the inner box (m = |y|_max > 1, reached at the first axis a with
 * |y_a| = m): u = (y s(m) + 2) / 4 with s = (2 - 1/m) / m, so du_k/dy_j = (s [k = j] +
 * y_k s'(m) sign(y_a) [j = a]) / 4, s' = 2 (1 - m) / m^3; dy_j/dp_j = 1 / h_j. */
static inline void nrf_space_to_unit_vjp(const float aabb[6], int contract, const float p[3],
                                         const float g_u[3], float g_p[3]) {
    if (!contract) {
        for (int k = 0; k < 3; k++) g_p[k] = g_u[k] / (aabb[k + 3] - aabb[k]);
        return;
    }
    float y[3], h[3], m = 0;
    int am = 0;
    for (int k = 0; k < 3; k++) {
        h[k] = 0.5f * (aabb[k + 3] - aabb[k]);
        y[k] = (p[k] - (aabb[k] + h[k])) / h[k];
        float a = fabsf(y[k]);
        if (a > m) m = a, am = k;
    }
    float g[3] = {g_u[0], g_u[1], g_u[2]};
    if (!(m > 1.0f)) {
        for (int k = 0; k < 3; k++) g_p[k] = 0.25f * g[k] / h[k];
        return;
    }
    float s = (2.0f - 1.0f / m) / m, ds = 2.0f * (1.0f - m) / (m * m * m);
    float yg = y[0] * g[0] + y[1] * g[1] + y[2] * g[2];
    for (int k = 0; k < 3; k++) {
        float gy = s * g[k];
        if (k == am) gy += (y[k] < 0 ? -1.0f : 1.0f) * ds * yg;
        g_p[k] = 0.25f * gy / h[k];
    }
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

/* The ray-distance spacing of samplers and of the distortion loss: g(t) = t for bounded scenes;
 * for unbounded ones t/2 up to distance 1, then 1 - 1/(2t) (even in distance, then in disparity),
 * and its inverse. */
static inline float nrf_spacing_g(int contract, float t) {
    if (!contract) return t;
    return t < 1.0f ? 0.5f * t : 1.0f - 0.5f / t;
}

static inline float nrf_spacing_t(int contract, float y) {
    if (!contract) return y;
    if (y < 0.5f) return 2.0f * y;
    float q = 1.0f - y;
    return q > 1e-7f ? 0.5f / q : 5e6f;
}

/* Normalised device coordinates for forward-facing captures (NeRF's ndc_rays): the frustum of
 * a camera of w x h pixels and focal f looking down -z, from the plane z = -near to infinity,
 * becomes [-1,1]^3 with straight rays. o, d (unit) are replaced by the NDC origin on the near
 * plane and the unit NDC direction; the ray reaches z = +1 (infinity) after *t_far. */
static inline void nrf_ndc_ray(float w, float h, float f, float near, float o[3], float d[3],
                               float *t_far) {
    float dz = d[2];
    if (dz > -1e-6f) dz = -1e-6f; /* rays must head into the scene (-z) */
    float t = -(near + o[2]) / dz;
    float ox = o[0] + t * d[0], oy = o[1] + t * d[1], oz = o[2] + t * dz;
    float ax = -2.0f * f / w, ay = -2.0f * f / h;
    float o0 = ax * ox / oz, o1 = ay * oy / oz, o2 = 1.0f + 2.0f * near / oz;
    float d0 = ax * (d[0] / dz - ox / oz), d1 = ay * (d[1] / dz - oy / oz), d2 = -2.0f * near / oz;
    float n = sqrtf(d0 * d0 + d1 * d1 + d2 * d2);
    o[0] = o0, o[1] = o1, o[2] = o2;
    d[0] = d0 / n, d[1] = d1 / n, d[2] = d2 / n;
    *t_far = n; /* the NDC segment from t' = 0 to 1 has length |d_ndc| */
}

#endif
