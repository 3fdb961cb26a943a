#include "field/field.h"

#include <math.h>

void nrf_freq_encode(float *restrict out, int ld_out, const float *restrict x, int n, int n_freq) {
    /* x [n][3] -> out [n][ld_out], first 3 + 6 * n_freq columns written */
#pragma omp parallel for schedule(static) if (n > 4096)
    for (int i = 0; i < n; i++) {
        float *o = out + (size_t)i * ld_out;
        const float *p = x + (size_t)i * 3;
        o[0] = p[0], o[1] = p[1], o[2] = p[2];
        for (int l = 0; l < n_freq; l++) {
            float s = (float)(1 << l);
            for (int c = 0; c < 3; c++) {
                float v = p[c] * s;
                o[3 + 6 * l + c] = sinf(v);
                o[6 + 6 * l + c] = cosf(v);
            }
        }
    }
}
