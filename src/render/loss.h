/* Losses on the weights of one ray, forward and backward side by side (each gradient-checked
 * in tests/test_loss.c). Weights w_i = T_i (1 - exp(-sigma_i delta_i)) of a ray's intervals
 * [s_i, s_{i+1}] in the sampler's normalised distance s in [0, 1]. */
#ifndef NRF_RENDER_LOSS_H
#define NRF_RENDER_LOSS_H

/* Gradient of the weights with respect to the densities: given g = dL/dw [n], adds dL/dsigma
 * [n] (dw_i/dsigma_k = -delta_k w_i for k < i, delta_i T_{i+1} for k = i, 0 for k > i). */
void nrf_weights_backward(int n, const float *sigma, const float *delta, const float *g,
                          float *d_sigma);

/* mip-NeRF 360's distortion loss of one ray (intervals s [n+1], weights w [n]):
 *   L = sum_{i,j} w_i w_j |m_i - m_j| + 1/3 sum_i w_i^2 (s_{i+1} - s_i),  m_i the midpoints,
 * computed in O(n) with prefix sums. Returns L; if g is not NULL, writes dL/dw [n]. */
double nrf_distortion_loss(int n, const float *s, const float *w, float *g);

/* The same for intervals given by midpoints mid [n] (increasing) and widths width [n], which
 * need not touch (samples of an occupancy-grid march skip empty cells). */
double nrf_distortion_loss_iv(int n, const float *mid, const float *width, const float *w,
                              float *g);

/* mip-NeRF 360's interlevel (proposal) loss of one ray: the proposal's weights wp [np] on the
 * intervals sp [np+1] must bound the field's weights w [n] on s [n+1]:
 *   L = sum_j max(0, w_j - outer_j)^2 / (w_j + 1e-7),  outer_j = sum of wp over the proposal
 * intervals that overlap [s_j, s_{j+1}] (nerfstudio's lossfun_outer). The field's weights are
 * constants; if gp is not NULL, writes dL/dwp [np]. Returns L. */
double nrf_interlevel_loss(int n, const float *s, const float *w, int np, const float *sp,
                           const float *wp, float *gp);

/* The walk behind outer_j, shared by the interlevel loss and the proposal sampler's inference
 * skipping: call nrf_outer_next for j = 0, 1, ... n-1 in order with the interval [s0, s1] =
 * [s_j, s_{j+1}] (s and sp sorted, so the walk is O(n + np)). It returns outer_j and sets
 * [*lo, *hi], the proposal intervals summed: lo = #(sp <= s0) - 1 and hi = #(sp <= s1)
 * (searchsorted, side right), both clamped to [0, np-1]. */
typedef struct {
    int a, b, lo_c, hi_c;  /* #(sp <= s0), #(sp <= s1); the sums' extents */
    double acc_lo, acc_hi; /* sum_{m < lo_c} wp[m], sum_{m <= hi_c} wp[m] */
} nrf_outer_walk;

static inline void nrf_outer_begin(nrf_outer_walk *it) {
    it->a = it->b = it->lo_c = 0;
    it->hi_c = -1;
    it->acc_lo = it->acc_hi = 0;
}

static inline double nrf_outer_next(nrf_outer_walk *it, float s0, float s1, int np, const float *sp,
                                    const float *wp, int *lo, int *hi) {
    while (it->a <= np && sp[it->a] <= s0) it->a++;
    while (it->b <= np && sp[it->b] <= s1) it->b++;
    int l = it->a - 1, h = it->b;
    l = l < 0 ? 0 : l > np - 1 ? np - 1 : l;
    h = h < 0 ? 0 : h > np - 1 ? np - 1 : h;
    while (it->lo_c < l) it->acc_lo += wp[it->lo_c++];
    while (it->hi_c < h) it->acc_hi += wp[++it->hi_c];
    *lo = l, *hi = h;
    return it->acc_hi - it->acc_lo;
}

#endif
