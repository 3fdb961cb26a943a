/* A density-only hash-grid field: the proposal networks of nerfacto (mip-NeRF 360's proposal
 * MLP on a small hash encoding). Parameter layout: [hash tables | W0 b0 (enc -> H, ReLU) |
 * W1 b1 (H -> 1)], sigma = exp(raw) (clamped at 15 like the ngp field). No colour: forward
 * leaves rgb untouched (it may be NULL). */
#include "core/mem.h"
#include "field/field.h"
#include "field/hashgrid.h"
#include "field/mlp.h"
#include "scene/space.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    nrf_field base;
    nrf_density_shape shape;
    nrf_hashgrid grid;
    int enc_dim, H;
    size_t w0, b0, w1, b1;
    int cap;
    float *u, *enc, *h0, *raw, *g_h0, *g_enc;
} density_field;

static void df_free_buffers(density_field *v) {
    float **b[] = {&v->u, &v->enc, &v->h0, &v->raw, &v->g_h0, &v->g_enc};
    for (size_t i = 0; i < sizeof b / sizeof *b; i++) nrf_free(*b[i]), *b[i] = NULL;
    v->cap = 0;
}

static void df_destroy(nrf_field *f) {
    df_free_buffers((density_field *)f);
    free(f);
}

static nrf_status df_reserve(nrf_field *f, int n) {
    density_field *v = (density_field *)f;
    if (n <= v->cap) return NRF_OK;
    df_free_buffers(v);
    size_t N = (size_t)n;
    int ok = 1;
#define DF_ALLOC(p, cols) ok &= ((p) = nrf_alloc(N * (size_t)(cols) * sizeof(float))) != NULL
    DF_ALLOC(v->u, 3);
    DF_ALLOC(v->enc, v->enc_dim);
    DF_ALLOC(v->h0, v->H);
    DF_ALLOC(v->raw, 1);
    DF_ALLOC(v->g_h0, v->H);
    DF_ALLOC(v->g_enc, v->enc_dim);
#undef DF_ALLOC
    if (!ok) {
        df_free_buffers(v);
        return nrf_fail(NRF_ERR_NOMEM, "density field: out of memory for a batch of %d samples", n);
    }
    v->cap = n;
    return NRF_OK;
}

static void df_init_params(nrf_field *f, float *P, nrf_rng *rng) {
    density_field *v = (density_field *)f;
    nrf_hashgrid_init_params(&v->grid, P, rng);
    nrf_dense_init(P + v->w0, P + v->b0, v->enc_dim, v->H, rng);
    nrf_dense_init(P + v->w1, P + v->b1, v->H, 1, rng);
}

static void df_density(nrf_field *f, const float *P, int n, const float *xyz, float *sigma) {
    density_field *v = (density_field *)f;
    NRF_ASSERT(n <= v->cap);
    const float *a = v->shape.aabb;
    int contract = v->shape.contract;
#pragma omp parallel for schedule(static) if (n >= 16384)
    for (int i = 0; i < n; i++) nrf_space_to_unit(a, contract, xyz + 3 * i, v->u + 3 * i);
    nrf_hashgrid_forward(&v->grid, P, n, v->u, v->enc, v->enc_dim);
    nrf_dense_forward(v->h0, v->H, v->enc, v->enc_dim, P + v->w0, P + v->b0, n, v->enc_dim, v->H,
                      NRF_ACT_RELU);
    nrf_dense_forward(v->raw, 1, v->h0, v->H, P + v->w1, P + v->b1, n, v->H, 1, NRF_ACT_NONE);
    for (int i = 0; i < n; i++) {
        float r = v->raw[i];
        sigma[i] = expf(r < 15.0f ? r : 15.0f);
    }
}

static void df_forward(nrf_field *f, const float *P, int n, const float *xyz, const float *dir,
                       float *sigma, float *rgb) {
    (void)dir, (void)rgb;
    df_density(f, P, n, xyz, sigma);
}

static void df_backward(nrf_field *f, const float *P, float *dP, int n, const float *d_sigma,
                        const float *d_rgb) {
    (void)d_rgb;
    density_field *v = (density_field *)f;
    /* raw -> dL/draw in place of the output buffer's gradient (g_raw reuses g_enc's head) */
    float *g_raw = v->g_enc;
    for (int i = 0; i < n; i++) {
        float r = v->raw[i];
        g_raw[i] = r < 15.0f ? d_sigma[i] * expf(r) : 0.0f;
    }
    nrf_dense_backward(v->g_h0, v->H, v->H, dP + v->w1, dP + v->b1, g_raw, 1, v->raw, 1, v->h0,
                       v->H, P + v->w1, n, v->H, 1, NRF_ACT_NONE);
    /* g_raw (inside g_enc) is consumed: g_enc is free for the encoding gradient */
    nrf_dense_backward(v->g_enc, v->enc_dim, v->enc_dim, dP + v->w0, dP + v->b0, v->g_h0, v->H,
                       v->h0, v->H, v->enc, v->enc_dim, P + v->w0, n, v->enc_dim, v->H,
                       NRF_ACT_RELU);
    if (v->H >= v->enc_dim) /* g_h0 and h0 are free by now: they hold the gathered rows */
        nrf_hashgrid_backward_compact(&v->grid, dP, n, v->u, v->g_enc, v->enc_dim, v->g_h0, v->h0);
    else
        nrf_hashgrid_backward(&v->grid, dP, n, v->u, v->g_enc, v->enc_dim);
}

static const nrf_field_ops density_ops = {
    .name = "density",
    .destroy = df_destroy,
    .reserve = df_reserve,
    .init_params = df_init_params,
    .forward = df_forward,
    .backward = df_backward,
    .density = df_density,
};

nrf_field *nrf_density_field_create(const nrf_density_shape *s) {
    density_field *v = calloc(1, sizeof *v);
    if (!v) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory");
        return NULL;
    }
    if (s->hidden < 1 || s->hidden > 128 || !(s->aabb[3] > s->aabb[0]) ||
        !(s->aabb[4] > s->aabb[1]) || !(s->aabb[5] > s->aabb[2])) {
        free(v);
        nrf_fail(NRF_ERR_ARG, "density field: bad shape (hidden %d)", s->hidden);
        return NULL;
    }
    if (nrf_hashgrid_init(&v->grid, s->n_levels, s->n_feat, s->log2_table, s->base_res,
                          s->finest_res) != NRF_OK) {
        free(v);
        return NULL;
    }
    v->base.ops = &density_ops;
    v->shape = *s;
    v->enc_dim = nrf_hashgrid_dim(&v->grid);
    v->H = s->hidden;
    size_t off = v->grid.n_params;
    v->w0 = off, off += (size_t)v->enc_dim * v->H;
    v->b0 = off, off += (size_t)v->H;
    v->w1 = off, off += (size_t)v->H;
    v->b1 = off, off += 1;
    v->base.n_params = off;
    return &v->base;
}
