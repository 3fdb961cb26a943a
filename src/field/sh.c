/* Real spherical harmonics up to degree 4 (16 values), with the constants and sign
 * convention of tiny-cuda-nn's SphericalHarmonics encoding. */
#include "field/sh.h"

#include <stddef.h>

void nrf_sh4_encode(float *restrict out, int ld_out, const float *restrict dir, int n) {
    /* dir [n][3] unit -> out [n][ld_out], 16 values */
    for (int i = 0; i < n; i++) {
        float x = dir[3 * i], y = dir[3 * i + 1], z = dir[3 * i + 2];
        float x2 = x * x, y2 = y * y, z2 = z * z;
        float *o = out + (size_t)i * ld_out;
        o[0] = 0.28209479177387814f;
        o[1] = -0.48860251190291987f * y;
        o[2] = 0.48860251190291987f * z;
        o[3] = -0.48860251190291987f * x;
        o[4] = 1.0925484305920792f * x * y;
        o[5] = -1.0925484305920792f * y * z;
        o[6] = 0.94617469575755997f * z2 - 0.31539156525251999f;
        o[7] = -1.0925484305920792f * x * z;
        o[8] = 0.54627421529603959f * (x2 - y2);
        o[9] = 0.59004358992664352f * y * (-3.0f * x2 + y2);
        o[10] = 2.8906114426405538f * x * y * z;
        o[11] = 0.45704579946446572f * y * (1.0f - 5.0f * z2);
        o[12] = 0.3731763325901154f * z * (5.0f * z2 - 3.0f);
        o[13] = 0.45704579946446572f * x * (1.0f - 5.0f * z2);
        o[14] = 1.4453057213202769f * z * (x2 - y2);
        o[15] = 0.59004358992664352f * x * (-x2 + 3.0f * y2);
    }
}

void nrf_sh4_backward(float *restrict d_dir, const float *restrict dir, const float *restrict d_out,
                      int ld, int n) {
    /* d_out [n][ld] (16 used) -> d_dir [n][3] = sum_k d_out[k] * d(out_k)/d(dir) */
    for (int i = 0; i < n; i++) {
        float x = dir[3 * i], y = dir[3 * i + 1], z = dir[3 * i + 2];
        float x2 = x * x, y2 = y * y, z2 = z * z;
        const float *g = d_out + (size_t)i * ld;
        const float c1 = 0.48860251190291987f, c2 = 1.0925484305920792f, c6 = 0.94617469575755997f,
                    c8 = 0.54627421529603959f, c9 = 0.59004358992664352f, c10 = 2.8906114426405538f,
                    c11 = 0.45704579946446572f, c12 = 0.3731763325901154f,
                    c14 = 1.4453057213202769f;
        float dx = -c1 * g[3] + c2 * y * g[4] - c2 * z * g[7] + 2 * c8 * x * g[8] +
                   c9 * y * (-6 * x) * g[9] + c10 * y * z * g[10] + c11 * (1 - 5 * z2) * g[13] +
                   c14 * z * 2 * x * g[14] + c9 * (-3 * x2 + 3 * y2) * g[15];
        float dy = -c1 * g[1] + c2 * x * g[4] - c2 * z * g[5] - 2 * c8 * y * g[8] +
                   c9 * (-3 * x2 + 3 * y2) * g[9] + c10 * x * z * g[10] +
                   c11 * (1 - 5 * z2) * g[11] - c14 * z * 2 * y * g[14] + c9 * x * 6 * y * g[15];
        float dz = c1 * g[2] - c2 * y * g[5] + 2 * c6 * z * g[6] - c2 * x * g[7] +
                   c10 * x * y * g[10] + c11 * y * (-10 * z) * g[11] + c12 * (15 * z2 - 3) * g[12] +
                   c11 * x * (-10 * z) * g[13] + c14 * (x2 - y2) * g[14];
        d_dir[3 * i] = dx;
        d_dir[3 * i + 1] = dy;
        d_dir[3 * i + 2] = dz;
    }
}
