/* Volume rendering quadrature (Max 1995; NeRF eq. 3) for one ray of n samples sorted by t:
 *   a_i = 1 - exp(-sigma_i delta_i),  T_i = prod_{j<i} (1 - a_j),  w_i = T_i a_i,
 *   C = sum_i w_i c_i + T_n bg,  depth = sum_i w_i t_i,  opacity = sum_i w_i. */
#ifndef NRF_RENDER_VOLUME_H
#define NRF_RENDER_VOLUME_H

/* sigma [n], rgb [n][3], t [n], delta [n] -> out_rgb [3], depth, opacity; weights [n] if not NULL
 */
void nrf_composite_forward(int n, const float *sigma, const float *rgb, const float *t,
                           const float *delta, const float bg[3], float out_rgb[3], float *depth,
                           float *opacity, float *weights);

/* Gradient of the composite colour: given dL/dC (d_out [3]) writes dL/dsigma [n] and
 * dL/dc [n][3]. Uses dC/dsigma_i = delta_i (T_{i+1} c_i - S_i), S_i = sum_{k>i} w_k c_k + T_n bg.
 */
void nrf_composite_backward(int n, const float *sigma, const float *rgb, const float *delta,
                            const float bg[3], const float d_out[3], float *d_sigma, float *d_rgb);

#endif
