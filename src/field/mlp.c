#include "field/mlp.h"

#include "field/gemm.h"

#include <math.h>
#include <string.h>

void nrf_dense_forward(float *Y, int ldy, const float *X, int ldx, const float *W, const float *b,
                       int n, int k, int m, nrf_act act) {
    /* X [n][k] . W [k][m] + b -> Y [n][m] */
    nrf_sgemm(0, 0, n, m, k, 1.0f, X, ldx, W, m, 0.0f, Y, ldy);
#pragma omp parallel for schedule(static) if (n >= 2048)
    for (int i = 0; i < n; i++) {
        float *y = Y + (size_t)i * ldy;
        if (act == NRF_ACT_RELU)
            for (int j = 0; j < m; j++) {
                float v = y[j] + b[j];
                y[j] = v > 0.0f ? v : 0.0f;
            }
        else if (act == NRF_ACT_SIGMOID)
            for (int j = 0; j < m; j++) y[j] = 1.0f / (1.0f + expf(-(y[j] + b[j])));
        else
            for (int j = 0; j < m; j++) y[j] += b[j];
    }
}

/* db[j] += sum_i dY[i][j], summed in fixed row blocks so the result is thread-count independent. */
static void colsum_add(float *db, const float *dY, int ld, int n, int m) {
    enum { JB = 16 };
    int nb = (m + JB - 1) / JB;
#pragma omp parallel for schedule(static) if (n >= 2048)
    for (int bj = 0; bj < nb; bj++) {
        int j0 = bj * JB, j1 = j0 + JB < m ? j0 + JB : m;
        float acc[JB];
        memset(acc, 0, sizeof acc);
        for (int i = 0; i < n; i++) {
            const float *r = dY + (size_t)i * ld;
            for (int j = j0; j < j1; j++) acc[j - j0] += r[j];
        }
        for (int j = j0; j < j1; j++) db[j] += acc[j - j0];
    }
}

void nrf_dense_backward(float *dX, int lddx, int k_dx, float *dW, float *db, float *dY, int lddy,
                        const float *Y, int ldy, const float *X, int ldx, const float *W, int n,
                        int k, int m, nrf_act act) {
    /* dY [n][m] (post-act grad) -> pre-act grad; dW [k][m] += X^T dY; dX [n][k_dx] = dY W^T */
    if (act != NRF_ACT_NONE) {
#pragma omp parallel for schedule(static) if (n >= 2048)
        for (int i = 0; i < n; i++) {
            float *g = dY + (size_t)i * lddy;
            const float *y = Y + (size_t)i * ldy;
            if (act == NRF_ACT_RELU)
                for (int j = 0; j < m; j++) g[j] = y[j] > 0.0f ? g[j] : 0.0f;
            else
                for (int j = 0; j < m; j++) g[j] *= y[j] * (1.0f - y[j]);
        }
    }
    nrf_sgemm(1, 0, k, m, n, 1.0f, X, ldx, dY, lddy, 1.0f, dW, m);
    colsum_add(db, dY, lddy, n, m);
    if (dX) nrf_sgemm(0, 1, n, k_dx, m, 1.0f, dY, lddy, W, m, 0.0f, dX, lddx);
}

void nrf_dense_init(float *W, float *b, int k, int m, nrf_rng *rng) {
    float s = 1.0f / sqrtf((float)k);
    for (int i = 0; i < k * m; i++) W[i] = (2.0f * nrf_rng_f32(rng) - 1.0f) * s;
    for (int j = 0; j < m; j++) b[j] = (2.0f * nrf_rng_f32(rng) - 1.0f) * s;
}
