/* Dense layers on row-major batches: fused AVX-512 kernels for small layers (k, m <= 128, the
 * instant-ngp MLPs), nrf_sgemm for wider ones. Results are bit-identical for any thread count;
 * called inside an OpenMP parallel region they run on the calling thread alone. */
#ifndef NRF_FIELD_MLP_H
#define NRF_FIELD_MLP_H

#include "core/rng.h"

typedef enum { NRF_ACT_NONE = 0, NRF_ACT_RELU, NRF_ACT_SIGMOID } nrf_act;

/* Y [n][ldy] = act(X [n][ldx] (first k columns) . W [k][m] + b [m]) */
void nrf_dense_forward(float *Y, int ldy, const float *X, int ldx, const float *W, const float *b,
                       int n, int k, int m, nrf_act act);

/* dY [n][lddy]: dL/d(activated output) on entry, turned in place into dL/d(pre-activation)
 * using Y (the activated output). Adds X^T dY to dW [k][m] and column sums to db [m]. If dX is
 * not NULL, writes dL/dX for the first k_dx input columns into dX [n][lddx]. */
void nrf_dense_backward(float *dX, int lddx, int k_dx, float *dW, float *db, float *dY, int lddy,
                        const float *Y, int ldy, const float *X, int ldx, const float *W, int n,
                        int k, int m, nrf_act act);

/* The GEMM-based implementations (nrf_sgemm + separate bias/activation/column-sum passes).
 * nrf_dense_forward/backward use them for k > 128 or m > 128 (and at the AVX2 SIMD level) and a
 * fused small-shape path otherwise; exposed for tests and benchmarks. */
void nrf_dense_forward_gemm(float *Y, int ldy, const float *X, int ldx, const float *W,
                            const float *b, int n, int k, int m, nrf_act act);
void nrf_dense_backward_gemm(float *dX, int lddx, int k_dx, float *dW, float *db, float *dY,
                             int lddy, const float *Y, int ldy, const float *X, int ldx,
                             const float *W, int n, int k, int m, nrf_act act);

/* Frees the calling thread's scratch buffers of the small-shape path (optional). */
void nrf_dense_release_buffers(void);

/* W [k][m], b [m] ~ U(-1/sqrt(k), 1/sqrt(k)) (PyTorch's default for nn.Linear). */
void nrf_dense_init(float *W, float *b, int k, int m, nrf_rng *rng);

#endif
