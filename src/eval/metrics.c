#include "eval/metrics.h"

#include "core/status.h"

#include <math.h>
#include <stdlib.h>

double nrf_mse(const float *a, const float *b, int w, int h) {
    NRF_ASSERT(a && b && w > 0 && h > 0);
    size_t n = (size_t)w * (size_t)h * 3;
    double sum = 0.0;
    for (size_t i = 0; i < n; i++) {
        double d = (double)a[i] - (double)b[i];
        sum += d * d;
    }
    return sum / (double)n;
}

double nrf_psnr(const float *a, const float *b, int w, int h) {
    double mse = nrf_mse(a, b, w, h);
    if (mse == 0.0) return NRF_PSNR_MAX;
    return 10.0 * log10(1.0 / mse);
}

int nrf_ssim_window(int w, int h) {
    int k = NRF_SSIM_WINDOW;
    if (w < k) k = w;
    if (h < k) k = h;
    if (k % 2 == 0) k--;
    return k < 1 ? 1 : k;
}

/* Filtered (horizontally) statistics of one channel, h rows x ow columns each. */
typedef struct {
    double *x, *y, *xx, *yy, *xy;
} ssim_rows;

double nrf_mse_region(const float *a, const float *b, int w, int h, const uint8_t *sel) {
    NRF_ASSERT(a && b && sel && w > 0 && h > 0);
    size_t n = (size_t)w * (size_t)h, cnt = 0;
    double sum = 0.0;
    for (size_t i = 0; i < n; i++) {
        if (!sel[i]) continue;
        cnt++;
        for (int c = 0; c < 3; c++) {
            double d = (double)a[3 * i + c] - (double)b[3 * i + c];
            sum += d * d;
        }
    }
    return cnt ? sum / (3.0 * (double)cnt) : NAN;
}

double nrf_psnr_region(const float *a, const float *b, int w, int h, const uint8_t *sel) {
    double mse = nrf_mse_region(a, b, w, h, sel);
    if (!(mse == mse)) return NAN;
    if (mse == 0.0) return NRF_PSNR_MAX;
    return 10.0 * log10(1.0 / mse);
}

/* The mean SSIM over the window positions whose centre pixel sel selects (NULL: all). */
static double ssim_core(const float *a, const float *b, int w, int h, const uint8_t *sel) {
    NRF_ASSERT(a && b && w > 0 && h > 0);
    const int k = nrf_ssim_window(w, h);
    const int ow = w - k + 1, oh = h - k + 1;
    double g[NRF_SSIM_WINDOW];
    double gsum = 0.0;
    for (int t = 0; t < k; t++) {
        double u = (t - (k - 1) / 2) / NRF_SSIM_SIGMA;
        g[t] = exp(-0.5 * u * u);
        gsum += g[t];
    }
    for (int t = 0; t < k; t++) g[t] /= gsum;
    const double c1 = NRF_SSIM_K1 * NRF_SSIM_K1, c2 = NRF_SSIM_K2 * NRF_SSIM_K2;

    size_t plane = (size_t)h * (size_t)ow;
    double *mem = malloc(sizeof(double) * (5 * plane + 2 * (size_t)oh));
    if (!mem) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory computing SSIM of a %dx%d image", w, h);
        return NAN;
    }
    ssim_rows H = {mem, mem + plane, mem + 2 * plane, mem + 3 * plane, mem + 4 * plane};
    double *rowsum = mem + 5 * plane, *rowcnt = rowsum + oh;
    double total = 0.0, count = 0.0;
    const int half = (k - 1) / 2;

    for (int c = 0; c < 3; c++) {
        /* Horizontal pass: each row, valid columns only. */
#pragma omp parallel for schedule(static)
        for (int y = 0; y < h; y++) {
            const float *ra = a + (size_t)y * (size_t)w * 3 + c;
            const float *rb = b + (size_t)y * (size_t)w * 3 + c;
            size_t o = (size_t)y * (size_t)ow;
            for (int x = 0; x < ow; x++) {
                double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
                for (int t = 0; t < k; t++) {
                    double va = ra[(size_t)(x + t) * 3], vb = rb[(size_t)(x + t) * 3];
                    double gt = g[t];
                    sx += gt * va;
                    sy += gt * vb;
                    sxx += gt * (va * va);
                    syy += gt * (vb * vb);
                    sxy += gt * (va * vb);
                }
                H.x[o + x] = sx;
                H.y[o + x] = sy;
                H.xx[o + x] = sxx;
                H.yy[o + x] = syy;
                H.xy[o + x] = sxy;
            }
        }
        /* Vertical pass and the SSIM map, one sum per output row. */
#pragma omp parallel for schedule(static)
        for (int y = 0; y < oh; y++) {
            double acc = 0.0, cnt = 0.0;
            for (int x = 0; x < ow; x++) {
                if (sel && !sel[(size_t)(y + half) * (size_t)w + (size_t)(x + half)]) continue;
                cnt += 1.0;
                double mx = 0, my = 0, mxx = 0, myy = 0, mxy = 0;
                for (int t = 0; t < k; t++) {
                    size_t o = (size_t)(y + t) * (size_t)ow + (size_t)x;
                    double gt = g[t];
                    mx += gt * H.x[o];
                    my += gt * H.y[o];
                    mxx += gt * H.xx[o];
                    myy += gt * H.yy[o];
                    mxy += gt * H.xy[o];
                }
                double s00 = fmax(0.0, mxx - mx * mx);
                double s11 = fmax(0.0, myy - my * my);
                double s01 = mxy - mx * my;
                double lim = sqrt(s00 * s11);
                if (fabs(s01) > lim) s01 = s01 < 0 ? -lim : lim;
                double num = (2.0 * mx * my + c1) * (2.0 * s01 + c2);
                double den = (mx * mx + my * my + c1) * (s00 + s11 + c2);
                acc += num / den;
            }
            rowsum[y] = acc;
            rowcnt[y] = cnt;
        }
        for (int y = 0; y < oh; y++) total += rowsum[y], count += rowcnt[y];
    }
    free(mem);
    return count > 0 ? total / count : NAN;
}

double nrf_ssim(const float *a, const float *b, int w, int h) {
    return ssim_core(a, b, w, h, NULL);
}

double nrf_ssim_region(const float *a, const float *b, int w, int h, const uint8_t *sel) {
    NRF_ASSERT(sel);
    return ssim_core(a, b, w, h, sel);
}
