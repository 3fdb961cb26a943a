/* Spherical-harmonics direction encoding, degree 4 (16 values). */
#ifndef NRF_FIELD_SH_H
#define NRF_FIELD_SH_H

void nrf_sh4_encode(float *restrict out, int ld_out, const float *restrict dir, int n);
/* Gradient with respect to the (unnormalised-as-given) direction components. */
void nrf_sh4_backward(float *restrict d_dir, const float *restrict dir, const float *restrict d_out,
                      int ld, int n);

#endif
