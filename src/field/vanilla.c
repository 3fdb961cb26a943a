/* The vanilla NeRF field of Mildenhall et al. (2020), with the layout of the official code:
 *   h = PE10(x) (63) -> D ReLU layers of width W, PE10(x) concatenated to the output of layer
 *   index 4 (the fifth layer) before the next one; sigma = relu(h . w_sigma + b) ;
 *   f = h . W_feat + b (W values, no activation) ; g = relu([f, PE4(d)] . W_view + b) (W/2) ;
 *   rgb = sigmoid(g . W_rgb + b).
 * Parameters (W then b for each layer) sit in the order of the layer table below. */
#include "core/mem.h"
#include "field/field.h"
#include "field/mlp.h"

#include <stdlib.h>
#include <string.h>

#define VAN_SKIP 4
#define VAN_MAX_DEPTH 16

typedef struct {
    int k, m;
    size_t w_off, b_off;
} van_layer;

typedef struct {
    nrf_field base;
    int width, depth, fx, fd; /* fx, fd: frequencies for position and direction */
    int ex, ed;               /* encoded widths */
    int n_layers;             /* depth trunk + sigma + feat + view + rgb */
    van_layer L[VAN_MAX_DEPTH + 4];
    int cap;
    /* activations, [cap][...] */
    float *enc;                /* [ex] */
    float *act[VAN_MAX_DEPTH]; /* trunk outputs; act[VAN_SKIP] has width + ex columns */
    float *sig_raw;            /* [1] pre-ReLU sigma */
    float *viewin;             /* [width + ed]: feature then PE(d) */
    float *hview;              /* [width / 2] */
    float *rgb;                /* [3] */
    float *g0, *g1;            /* gradient scratch, [width + ex] each */
} van_field;

static int trunk_ld(const van_field *v, int i) {
    return i == VAN_SKIP && v->depth > VAN_SKIP + 1 ? v->width + v->ex : v->width;
}

static void van_free_buffers(van_field *v) {
    nrf_free(v->enc);
    for (int i = 0; i < v->depth; i++) nrf_free(v->act[i]), v->act[i] = NULL;
    nrf_free(v->sig_raw);
    nrf_free(v->viewin);
    nrf_free(v->hview);
    nrf_free(v->rgb);
    nrf_free(v->g0);
    nrf_free(v->g1);
    v->enc = v->sig_raw = v->viewin = v->hview = v->rgb = v->g0 = v->g1 = NULL;
    v->cap = 0;
}

static void van_destroy(nrf_field *f) {
    van_field *v = (van_field *)f;
    van_free_buffers(v);
    free(v);
}

static nrf_status van_reserve(nrf_field *f, int n) {
    van_field *v = (van_field *)f;
    if (n <= v->cap) return NRF_OK;
    van_free_buffers(v);
    size_t N = (size_t)n;
    int ok = 1;
#define VAN_ALLOC(p, cols) ok &= ((p) = nrf_alloc(N * (size_t)(cols) * sizeof(float))) != NULL
    VAN_ALLOC(v->enc, v->ex);
    for (int i = 0; i < v->depth; i++) VAN_ALLOC(v->act[i], trunk_ld(v, i));
    VAN_ALLOC(v->sig_raw, 1);
    VAN_ALLOC(v->viewin, v->width + v->ed);
    VAN_ALLOC(v->hview, v->width / 2);
    VAN_ALLOC(v->rgb, 3);
    VAN_ALLOC(v->g0, v->width + v->ex);
    VAN_ALLOC(v->g1, v->width + v->ex);
#undef VAN_ALLOC
    if (!ok) {
        van_free_buffers(v);
        return nrf_fail(NRF_ERR_NOMEM, "vanilla field: out of memory for a batch of %d samples", n);
    }
    v->cap = n;
    return NRF_OK;
}

static void van_init_params(nrf_field *f, float *params, nrf_rng *rng) {
    van_field *v = (van_field *)f;
    for (int i = 0; i < v->n_layers; i++)
        nrf_dense_init(params + v->L[i].w_off, params + v->L[i].b_off, v->L[i].k, v->L[i].m, rng);
}

static void van_forward(nrf_field *f, const float *P, int n, const float *xyz, const float *dir,
                        float *sigma, float *rgb) {
    /* xyz [n][3], dir [n][3] -> sigma [n], rgb [n][3] */
    van_field *v = (van_field *)f;
    NRF_ASSERT(n <= v->cap);
    int W = v->width, D = v->depth;
    nrf_freq_encode(v->enc, v->ex, xyz, n, v->fx);
    const float *in = v->enc;
    int ld_in = v->ex;
    for (int i = 0; i < D; i++) {
        const van_layer *l = &v->L[i];
        nrf_dense_forward(v->act[i], trunk_ld(v, i), in, ld_in, P + l->w_off, P + l->b_off, n, l->k,
                          l->m, NRF_ACT_RELU);
        if (i == VAN_SKIP && D > VAN_SKIP + 1) {
            int ld = W + v->ex;
#pragma omp parallel for schedule(static) if (n >= 4096)
            for (int s = 0; s < n; s++)
                memcpy(v->act[i] + (size_t)s * ld + W, v->enc + (size_t)s * v->ex,
                       sizeof(float) * v->ex);
        }
        in = v->act[i];
        ld_in = trunk_ld(v, i);
    }
    const van_layer *ls = &v->L[D], *lf = &v->L[D + 1], *lv = &v->L[D + 2], *lr = &v->L[D + 3];
    const float *h = v->act[D - 1];
    nrf_dense_forward(v->sig_raw, 1, h, W, P + ls->w_off, P + ls->b_off, n, W, 1, NRF_ACT_NONE);
    nrf_dense_forward(v->viewin, W + v->ed, h, W, P + lf->w_off, P + lf->b_off, n, W, W,
                      NRF_ACT_NONE);
    int ldv = W + v->ed;
    /* PE(d) into columns W.. of viewin */
    enum { CH = 1024 };
    float tmp[CH * 27];
    int pe_ok = v->ed <= 27;
    NRF_ASSERT(pe_ok);
    for (int s0 = 0; s0 < n; s0 += CH) {
        int cnt = n - s0 < CH ? n - s0 : CH;
        nrf_freq_encode(tmp, v->ed, dir + (size_t)s0 * 3, cnt, v->fd);
        for (int s = 0; s < cnt; s++)
            memcpy(v->viewin + (size_t)(s0 + s) * ldv + W, tmp + (size_t)s * v->ed,
                   sizeof(float) * v->ed);
    }
    nrf_dense_forward(v->hview, W / 2, v->viewin, ldv, P + lv->w_off, P + lv->b_off, n, lv->k,
                      lv->m, NRF_ACT_RELU);
    nrf_dense_forward(v->rgb, 3, v->hview, W / 2, P + lr->w_off, P + lr->b_off, n, lr->k, 3,
                      NRF_ACT_SIGMOID);
    for (int s = 0; s < n; s++) sigma[s] = v->sig_raw[s] > 0.0f ? v->sig_raw[s] : 0.0f;
    memcpy(rgb, v->rgb, sizeof(float) * 3 * (size_t)n);
}

static void van_backward(nrf_field *f, const float *P, float *dP, int n, const float *d_sigma,
                         const float *d_rgb) {
    /* d_sigma [n], d_rgb [n][3] -> dP += dL/dP */
    van_field *v = (van_field *)f;
    int W = v->width, D = v->depth, ldv = W + v->ed;
    const van_layer *ls = &v->L[D], *lf = &v->L[D + 1], *lv = &v->L[D + 2], *lr = &v->L[D + 3];
    float *g_rgb = v->g1; /* [n][3] */
    memcpy(g_rgb, d_rgb, sizeof(float) * 3 * (size_t)n);
    float *g_hv = v->g0; /* [n][W/2] */
    nrf_dense_backward(g_hv, W / 2, W / 2, dP + lr->w_off, dP + lr->b_off, g_rgb, 3, v->rgb, 3,
                       v->hview, W / 2, P + lr->w_off, n, lr->k, 3, NRF_ACT_SIGMOID);
    float *g_feat = v->g1; /* [n][W]: only the feature part of viewin */
    nrf_dense_backward(g_feat, W, W, dP + lv->w_off, dP + lv->b_off, g_hv, W / 2, v->hview, W / 2,
                       v->viewin, ldv, P + lv->w_off, n, lv->k, lv->m, NRF_ACT_RELU);
    float *g_h = v->g0; /* [n][W]: dL/d(last trunk output) */
    nrf_dense_backward(g_h, W, W, dP + lf->w_off, dP + lf->b_off, g_feat, W, v->viewin, ldv,
                       v->act[D - 1], W, P + lf->w_off, n, W, W, NRF_ACT_NONE);
    /* sigma head: relu(raw); d_raw = d_sigma * (raw > 0). g1 is free now. */
    float *g_sig = v->g1;
    for (int s = 0; s < n; s++) g_sig[s] = v->sig_raw[s] > 0.0f ? d_sigma[s] : 0.0f;
    {
        const float *ws = P + ls->w_off;
        float *dws = dP + ls->w_off;
        float db = 0.0f;
        const float *h = v->act[D - 1];
        for (int s = 0; s < n; s++) db += g_sig[s];
        dP[ls->b_off] += db;
#pragma omp parallel for schedule(static) if (n >= 4096)
        for (int s = 0; s < n; s++) {
            float gs = g_sig[s];
            if (gs == 0.0f) continue;
            float *gh = g_h + (size_t)s * W;
            for (int j = 0; j < W; j++) gh[j] += gs * ws[j];
        }
        /* dW_sigma[j] = sum_s h[s][j] g_sig[s], in fixed order */
        enum { JB = 16 };
#pragma omp parallel for schedule(static)
        for (int j0 = 0; j0 < W; j0 += JB) {
            float acc[JB] = {0};
            for (int s = 0; s < n; s++) {
                float gs = g_sig[s];
                const float *hr = h + (size_t)s * W + j0;
                for (int j = 0; j < JB && j0 + j < W; j++) acc[j] += hr[j] * gs;
            }
            for (int j = 0; j < JB && j0 + j < W; j++) dws[j0 + j] += acc[j];
        }
    }
    /* trunk, top down; g_cur holds dL/d(output of layer i), ld = W */
    float *g_cur = g_h, *g_next = v->g1;
    for (int i = D - 1; i >= 0; i--) {
        const van_layer *l = &v->L[i];
        const float *X = i == 0 ? v->enc : v->act[i - 1];
        int ldx = i == 0 ? v->ex : trunk_ld(v, i - 1);
        /* input gradient only for the trunk part (W columns); none for layer 0 */
        float *dX = i == 0 ? NULL : g_next;
        nrf_dense_backward(dX, W, W, dP + l->w_off, dP + l->b_off, g_cur, W, v->act[i],
                           trunk_ld(v, i), X, ldx, P + l->w_off, n, l->k, l->m, NRF_ACT_RELU);
        float *t = g_cur;
        g_cur = g_next;
        g_next = t;
    }
}

static const nrf_field_ops van_ops = {
    .name = "vanilla",
    .destroy = van_destroy,
    .reserve = van_reserve,
    .init_params = van_init_params,
    .forward = van_forward,
    .backward = van_backward,
};

nrf_field *nrf_vanilla_create(int width, int depth, int n_freq_xyz, int n_freq_dir) {
    if (depth < 1 || depth > VAN_MAX_DEPTH || width < 2 || width % 2 || n_freq_xyz < 0 ||
        n_freq_xyz > 16 || n_freq_dir < 0 || n_freq_dir > 4) {
        nrf_fail(NRF_ERR_ARG, "vanilla field: unsupported shape (width %d, depth %d)", width,
                 depth);
        return NULL;
    }
    van_field *v = calloc(1, sizeof *v);
    if (!v) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory");
        return NULL;
    }
    v->base.ops = &van_ops;
    v->width = width;
    v->depth = depth;
    v->fx = n_freq_xyz;
    v->fd = n_freq_dir;
    v->ex = nrf_freq_encode_dim(n_freq_xyz);
    v->ed = nrf_freq_encode_dim(n_freq_dir);
    size_t off = 0;
    int nl = 0;
    for (int i = 0; i < depth; i++) {
        int k = i == 0 ? v->ex : (i == VAN_SKIP + 1 ? width + v->ex : width);
        v->L[nl++] = (van_layer){k, width, 0, 0};
    }
    v->L[nl++] = (van_layer){width, 1, 0, 0};                 /* sigma */
    v->L[nl++] = (van_layer){width, width, 0, 0};             /* feature */
    v->L[nl++] = (van_layer){width + v->ed, width / 2, 0, 0}; /* view */
    v->L[nl++] = (van_layer){width / 2, 3, 0, 0};             /* rgb */
    v->n_layers = nl;
    for (int i = 0; i < nl; i++) {
        v->L[i].w_off = off;
        off += (size_t)v->L[i].k * v->L[i].m;
        v->L[i].b_off = off;
        off += (size_t)v->L[i].m;
    }
    v->base.n_params = off;
    return &v->base;
}
