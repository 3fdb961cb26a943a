#include "render/sampler.h"

void nrf_sample_stratified(float *t, int n, float near, float far, nrf_rng *rng) {
    float h = (far - near) / (float)n;
    for (int j = 0; j < n; j++) t[j] = near + ((float)j + (rng ? nrf_rng_f32(rng) : 0.5f)) * h;
}

void nrf_sample_pdf(float *t_new, int n_new, const float *edges, const float *weights, int n_bins,
                    nrf_rng *rng) {
    /* inverse CDF of a piecewise-constant pdf; u increasing so outputs come out sorted */
    double total = 0;
    for (int j = 0; j < n_bins; j++) total += (double)weights[j] + 1e-5;
    int j = 0;
    double cdf_lo = 0, cdf_hi = ((double)weights[0] + 1e-5) / total;
    for (int k = 0; k < n_new; k++) {
        double u = ((double)k + (rng ? nrf_rng_f32(rng) : 0.5)) / n_new;
        while (u > cdf_hi && j < n_bins - 1) {
            j++;
            cdf_lo = cdf_hi;
            cdf_hi += ((double)weights[j] + 1e-5) / total;
        }
        double span = cdf_hi - cdf_lo;
        double f = span > 0 ? (u - cdf_lo) / span : 0.5;
        if (f < 0) f = 0;
        if (f > 1) f = 1;
        t_new[k] = (float)(edges[j] + f * (edges[j + 1] - edges[j]));
    }
}

void nrf_merge_sorted(float *out, const float *a, int na, const float *b, int nb) {
    int i = 0, j = 0, k = 0;
    while (i < na && j < nb) out[k++] = a[i] <= b[j] ? a[i++] : b[j++];
    while (i < na) out[k++] = a[i++];
    while (j < nb) out[k++] = b[j++];
}

void nrf_deltas(float *delta, const float *t, int n, float far) {
    for (int i = 0; i + 1 < n; i++) delta[i] = t[i + 1] - t[i];
    if (n > 0) {
        float d = far - t[n - 1];
        delta[n - 1] = d > 0 ? d : 0;
    }
}
