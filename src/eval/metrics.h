/* Image quality metrics for evaluation: MSE, PSNR and SSIM.
 * Images are interleaved RGB floats (row-major, top row first, 3 floats per pixel), nominally
 * in [0, 1] (values are used as given, not clamped). w and h must be >= 1 and the pointers
 * non-NULL (checked with NRF_ASSERT). All sums are accumulated in double, in a fixed order, so
 * results do not depend on the number of threads. */
#ifndef NRF_EVAL_METRICS_H
#define NRF_EVAL_METRICS_H

#include <stdint.h>

/* PSNR reported for identical images (MSE == 0), where the true value is infinite. */
#define NRF_PSNR_MAX 100.0

/* SSIM parameters (Wang et al. 2004; as used by NeRF / mip-NeRF / nerfstudio evaluation). */
#define NRF_SSIM_WINDOW 11
#define NRF_SSIM_SIGMA 1.5
#define NRF_SSIM_K1 0.01
#define NRF_SSIM_K2 0.03

/* Mean of (a-b)^2 over all w*h*3 values. */
double nrf_mse(const float *a, const float *b, int w, int h);

/* 10*log10(1/MSE) over all 3 channels (data range 1); NRF_PSNR_MAX when MSE == 0. */
double nrf_psnr(const float *a, const float *b, int w, int h);

/* Mean SSIM: Gaussian window of NRF_SSIM_WINDOW taps (sigma NRF_SSIM_SIGMA, normalised to sum
 * 1), C1 = (K1)^2, C2 = (K2)^2 for data range 1, computed per channel with "valid" filtering
 * (only windows lying fully inside the image, like the JAX/mip-NeRF implementation), then
 * averaged over all valid positions and the 3 channels. As in mip-NeRF, the variances are
 * clamped at 0 and |covariance| at sqrt(var_a*var_b) against rounding. Images smaller than
 * the window in either side use the largest odd window that fits (nrf_ssim_window()), with the
 * same sigma, renormalised. Filtering is separable. Returns NAN if memory runs out (message
 * set). */
double nrf_ssim(const float *a, const float *b, int w, int h);

/* Window size nrf_ssim uses for a w x h image: min(NRF_SSIM_WINDOW, w, h), made odd. */
int nrf_ssim_window(int w, int h);

/* The same inside a region: sel [w*h] non-zero selects a pixel. MSE and PSNR over the selected
 * pixels' 3 channels; SSIM the mean of nrf_ssim's map over the window positions whose centre
 * pixel is selected (the region as the thesis scores it: metrics inside the object's mask
 * only). NAN when nothing is selected. */
double nrf_mse_region(const float *a, const float *b, int w, int h, const uint8_t *sel);
double nrf_psnr_region(const float *a, const float *b, int w, int h, const uint8_t *sel);
double nrf_ssim_region(const float *a, const float *b, int w, int h, const uint8_t *sel);

#endif
