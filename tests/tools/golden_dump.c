/* Dumps a tiny seeded vanilla-NeRF case as JSON for tests/test_golden.py, which recomputes it
 * with numpy: inputs (parameters, samples, targets) and the library's outputs (encoding, field
 * outputs, composited colours, loss, parameter gradients). */
#include "field/field.h"
#include "render/sampler.h"
#include "render/volume.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

static cJSON *arr(const float *v, size_t n) {
    cJSON *a = cJSON_CreateArray();
    for (size_t i = 0; i < n; i++) cJSON_AddItemToArray(a, cJSON_CreateNumber((double)v[i]));
    return a;
}

int main(void) {
    enum { W = 16, D = 8, R = 3, S = 12, N = R * S };
    nrf_field *f = nrf_vanilla_create(W, D, 10, 4);
    if (!f || f->ops->reserve(f, N) != NRF_OK) return 1;
    size_t np = f->n_params;
    float *P = calloc(np, sizeof(float)), *dP = calloc(np, sizeof(float));
    nrf_rng rng;
    nrf_rng_init(&rng, 2024, 1);
    f->ops->init_params(f, P, &rng);
    /* a positive density bias so that the rays see matter and every gradient path is live */
    size_t off = 0;
    for (int i = 0; i < D; i++) {
        int k = i == 0 ? 63 : (i == 5 ? W + 63 : W);
        off += (size_t)k * W + W;
    }
    P[off + W] = 1.5f;
    float o[3 * R], d[3 * R], bg[3 * R], tgt[3 * R], t[N], delta[N], xyz[3 * N], dir[3 * N];
    for (int r = 0; r < R; r++) {
        float v[3] = {nrf_rng_f32(&rng) - 0.5f, nrf_rng_f32(&rng) - 0.5f, -1.0f};
        float n = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        for (int c = 0; c < 3; c++) {
            o[3 * r + c] = c == 2 ? 3.0f : 0.3f * (nrf_rng_f32(&rng) - 0.5f);
            d[3 * r + c] = v[c] / n;
            bg[3 * r + c] = nrf_rng_f32(&rng);
            tgt[3 * r + c] = nrf_rng_f32(&rng);
        }
        nrf_sample_stratified(t + r * S, S, 2.0f, 4.0f, &rng);
        nrf_deltas(delta + r * S, t + r * S, S, 4.0f);
        for (int j = 0; j < S; j++)
            for (int c = 0; c < 3; c++) {
                xyz[3 * (r * S + j) + c] = o[3 * r + c] + t[r * S + j] * d[3 * r + c];
                dir[3 * (r * S + j) + c] = d[3 * r + c];
            }
    }
    float enc[N * 63], sigma[N], rgb[3 * N], col[3 * R], dcol[3 * R], dsig[N], drgb[3 * N];
    nrf_freq_encode(enc, 63, xyz, N, 10);
    f->ops->forward(f, P, N, xyz, dir, sigma, rgb);
    double loss = 0;
    for (int r = 0; r < R; r++) {
        nrf_composite_forward(S, sigma + r * S, rgb + 3 * r * S, t + r * S, delta + r * S,
                              bg + 3 * r, col + 3 * r, NULL, NULL, NULL);
        for (int c = 0; c < 3; c++) {
            float e = col[3 * r + c] - tgt[3 * r + c];
            loss += (double)e * e / (3.0 * R);
            dcol[3 * r + c] = 2.0f * e / (3.0f * R);
        }
        nrf_composite_backward(S, sigma + r * S, rgb + 3 * r * S, delta + r * S, bg + 3 * r,
                               dcol + 3 * r, dsig + r * S, drgb + 3 * r * S);
    }
    f->ops->backward(f, P, dP, N, dsig, drgb);
    cJSON *root = cJSON_CreateObject();
    cJSON_AddNumberToObject(root, "width", W);
    cJSON_AddNumberToObject(root, "depth", D);
    cJSON_AddNumberToObject(root, "rays", R);
    cJSON_AddNumberToObject(root, "samples", S);
    cJSON_AddItemToObject(root, "params", arr(P, np));
    cJSON_AddItemToObject(root, "xyz", arr(xyz, 3 * N));
    cJSON_AddItemToObject(root, "dir", arr(dir, 3 * N));
    cJSON_AddItemToObject(root, "t", arr(t, N));
    cJSON_AddItemToObject(root, "delta", arr(delta, N));
    cJSON_AddItemToObject(root, "bg", arr(bg, 3 * R));
    cJSON_AddItemToObject(root, "target", arr(tgt, 3 * R));
    cJSON_AddItemToObject(root, "enc", arr(enc, 63 * N));
    cJSON_AddItemToObject(root, "sigma", arr(sigma, N));
    cJSON_AddItemToObject(root, "rgb", arr(rgb, 3 * N));
    cJSON_AddItemToObject(root, "color", arr(col, 3 * R));
    cJSON_AddNumberToObject(root, "loss", loss);
    cJSON_AddItemToObject(root, "grad", arr(dP, np));
    char *s = cJSON_PrintUnformatted(root);
    puts(s);
    free(s);
    cJSON_Delete(root);
    free(P);
    free(dP);
    nrf_field_destroy(f);
    return 0;
}
