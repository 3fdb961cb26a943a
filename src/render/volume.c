#include "render/volume.h"

#include <math.h>

void nrf_composite_forward(int n, const float *sigma, const float *rgb, const float *t,
                           const float *delta, const float bg[3], float out_rgb[3], float *depth,
                           float *opacity, float *weights) {
    /* per ray: n samples -> colour, depth, opacity */
    float T = 1.0f, r = 0.0f, g = 0.0f, b = 0.0f, d = 0.0f, acc = 0.0f;
    for (int i = 0; i < n; i++) {
        float a = 1.0f - expf(-sigma[i] * delta[i]);
        float w = T * a;
        r += w * rgb[3 * i], g += w * rgb[3 * i + 1], b += w * rgb[3 * i + 2];
        d += w * t[i];
        acc += w;
        if (weights) weights[i] = w;
        T *= 1.0f - a;
    }
    out_rgb[0] = r + T * bg[0];
    out_rgb[1] = g + T * bg[1];
    out_rgb[2] = b + T * bg[2];
    if (depth) *depth = d;
    if (opacity) *opacity = acc;
}

void nrf_composite_backward(int n, const float *sigma, const float *rgb, const float *delta,
                            const float bg[3], const float d_out[3], float *d_sigma, float *d_rgb) {
    /* d_out [3] -> d_sigma [n], d_rgb [n][3]. Two forward passes, no storage, no division:
     * S_i = C - P_i with P_i = sum_{k<=i} w_k c_k, C the full composite. */
    double T = 1.0, C[3] = {0, 0, 0};
    for (int i = 0; i < n; i++) {
        double e = exp(-(double)sigma[i] * delta[i]);
        double w = T * (1.0 - e);
        for (int c = 0; c < 3; c++) C[c] += w * rgb[3 * i + c];
        T *= e;
    }
    for (int c = 0; c < 3; c++) C[c] += T * bg[c];
    double P[3] = {0, 0, 0};
    T = 1.0;
    for (int i = 0; i < n; i++) {
        double e = exp(-(double)sigma[i] * delta[i]);
        double w = T * (1.0 - e), Tn = T * e, dot = 0;
        for (int c = 0; c < 3; c++) {
            P[c] += w * rgb[3 * i + c];
            dot += d_out[c] * (Tn * rgb[3 * i + c] - (C[c] - P[c]));
            d_rgb[3 * i + c] = (float)(w * d_out[c]);
        }
        d_sigma[i] = (float)(delta[i] * dot);
        T = Tn;
    }
}
