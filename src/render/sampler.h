/* Samplers along rays: stratified bins and hierarchical (inverse-CDF) resampling. */
#ifndef NRF_RENDER_SAMPLER_H
#define NRF_RENDER_SAMPLER_H

#include "core/rng.h"

/* n samples in [near, far]: bin j = [near + j h, near + (j+1) h], h = (far-near)/n, sample at
 * the bin centre (rng NULL) or uniformly jittered inside its bin. */
void nrf_sample_stratified(float *t, int n, float near, float far, nrf_rng *rng);

/* n_new samples from the piecewise-constant pdf over n_bins bins with edges [n_bins + 1] and
 * weights [n_bins] (+ eps); u stratified: (k + U) / n_new (rng) or (k + 0.5) / n_new (NULL).
 * Output is sorted. */
void nrf_sample_pdf(float *t_new, int n_new, const float *edges, const float *weights, int n_bins,
                    nrf_rng *rng);

/* Merges two sorted arrays into out [na + nb]. */
void nrf_merge_sorted(float *out, const float *a, int na, const float *b, int nb);

/* delta_i = t_{i+1} - t_i, and far - t_{n-1} for the last sample (>= 0). */
void nrf_deltas(float *delta, const float *t, int n, float far);

#endif
