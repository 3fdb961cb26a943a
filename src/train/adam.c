#include "train/adam.h"

#include <math.h>

void nrf_adam_update(float *restrict p, float *restrict m, float *restrict v,
                     const float *restrict g, size_t n, double lr, double b1, double b2, double eps,
                     double weight_decay, int64_t step) {
    /* p, m, v, g [n] */
    float c1 = (float)(1.0 / (1.0 - pow(b1, (double)step)));
    float c2 = (float)(1.0 / (1.0 - pow(b2, (double)step)));
    float fb1 = (float)b1, fb2 = (float)b2, flr = (float)lr, feps = (float)eps;
    float wd = (float)weight_decay;
#pragma omp parallel for schedule(static) if (n > 65536)
    for (size_t i = 0; i < n; i++) {
        float gi = g[i] + wd * p[i];
        float mi = fb1 * m[i] + (1.0f - fb1) * gi;
        float vi = fb2 * v[i] + (1.0f - fb2) * gi * gi;
        m[i] = mi;
        v[i] = vi;
        p[i] -= flr * (mi * c1) / (sqrtf(vi * c2) + feps);
    }
}
