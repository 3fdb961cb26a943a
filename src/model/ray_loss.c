/* The per-ray losses of a training batch (model/model.h nrf_ray_loss). */
#include "model/model.h"

#include <math.h>

double nrf_ray_loss(const nrf_ray_batch *b, const float *rgb, const float *dif, const float *depth,
                    float *g_rgb, float *g_dif, float *g_depth) {
    int n = b->n;
    double sse = 0;
    float scale = 2.0f / (3.0f * (float)n);
    int dl = depth && g_depth && b->depth && b->w_depth > 0;
    float dscale = dl ? (float)(2.0 * b->w_depth / n) : 0.0f;
    for (int i = 0; i < n; i++) {
        float w = b->weight ? b->weight[i] : 1.0f, e2 = 0;
        int on_dif = dif && g_dif && b->diffuse && b->diffuse[i];
        const float *src = on_dif ? dif : rgb;
        for (int c = 0; c < 3; c++) {
            float e = src[3 * i + c] - b->target[3 * i + c];
            float gv = w * scale * e;
            g_rgb[3 * i + c] = on_dif ? 0.0f : gv;
            if (dif && g_dif) g_dif[3 * i + c] = on_dif ? gv : 0.0f;
            e2 += e * e;
        }
        sse += e2;
        if (b->err) b->err[i] = e2;
        if (g_depth) g_depth[i] = dl && b->depth[i] > 0 ? w * dscale * (depth[i] - b->depth[i]) : 0;
    }
    return isfinite(sse) ? sse / (3.0 * n) : NAN;
}
