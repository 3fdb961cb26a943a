/* The instant-ngp field: hash encoding + tiny MLPs, on the dense-layer kernels. Parameter
 * layout: [hash tables | density MLP (W, b per layer) | colour MLP]. The colour MLP reads
 * [16 density-MLP outputs | SH4(d) | cond_dim conditioning values (appearance codes)].
 * Bakeable (field.h): the density MLP gives [log-density | diffuse logits 3 | feature logits],
 * the colour MLP (the view MLP, NRF_BAKE_HIDDEN wide) reads [diffuse | feat | SH4(d) | cond]
 * and gives a residual r added to the diffuse logits. */
#include "core/mem.h"
#include "field/field.h"
#include "field/hashgrid.h"
#include "field/mlp.h"
#include "field/sh.h"
#include "scene/space.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define NGP_GEO 16 /* density MLP outputs: log-density + 15 features */
#define NGP_SH 16

typedef struct {
    int k, m;
    size_t w_off, b_off;
} ngp_layer;

typedef struct {
    nrf_field base;
    nrf_ngp_shape shape;
    nrf_hashgrid grid;
    int enc_dim, H;
    int C, ldc;     /* conditioning inputs, colour MLP inputs (32 + C; bakeable 23 + C) */
    int bake;       /* the bake-friendly head */
    int G, ldg0;    /* density MLP outputs (16; bakeable 4 + NRF_BAKE_FEAT) and their stride */
    int Hc;         /* colour MLP width (H; bakeable NRF_BAKE_HIDDEN) */
    ngp_layer L[5]; /* d0: enc->H, d1: H->16, c0: ldc->H, c1: H->H, c2: H->3 */
    float *d_col;   /* frozen backward: scratch gradients of the colour MLP's parameters */
    size_t col_off; /* the colour MLP's first parameter */
    int cap;
    float *u;         /* [3] positions in the unit cube */
    float *enc;       /* [enc_dim] */
    float *h0;        /* [H] */
    float *colin;     /* [ldc]: density MLP output, SH(d), conditioning */
    float *c0, *c1;   /* [H] */
    float *rgb;       /* [3] */
    float *g_a, *g_b; /* gradient scratch [max(H, enc_dim, 32)] */
    float *xin, *din; /* [3] the forward's xyz and dir, kept when input gradients are asked */
    float *geo;       /* bakeable: [G] density MLP outputs (else they sit in colin) */
    float *res, *gz;  /* bakeable: [3] the view MLP's residual, dL/d(a + r) */
    float *ggeo;      /* bakeable: [G] gradient of the density MLP outputs */
    int windowed;     /* coarse-to-fine: level weights lw (nrf_ngp_set_level_window) */
    float lw[NRF_HASHGRID_MAX_LEVELS];
} ngp_field;

size_t nrf_ngp_grid_params(const nrf_field *f) {
    return ((const ngp_field *)f)->grid.n_params;
}

static void ngp_free_buffers(ngp_field *v) {
    float **b[] = {&v->u,   &v->enc, &v->h0,  &v->colin, &v->c0,  &v->c1, &v->rgb, &v->g_a,
                   &v->g_b, &v->xin, &v->din, &v->geo,   &v->res, &v->gz, &v->ggeo};
    for (size_t i = 0; i < sizeof b / sizeof *b; i++) nrf_free(*b[i]), *b[i] = NULL;
    v->cap = 0;
}

static void ngp_destroy(nrf_field *f) {
    ngp_free_buffers((ngp_field *)f);
    nrf_free(((ngp_field *)f)->d_col);
    free(f);
}

static int gwidth(const ngp_field *v) {
    int w = v->H > v->enc_dim ? v->H : v->enc_dim;
    return w > v->ldc ? w : v->ldc;
}

static nrf_status ngp_reserve(nrf_field *f, int n) {
    ngp_field *v = (ngp_field *)f;
    if (n <= v->cap) return NRF_OK;
    ngp_free_buffers(v);
    size_t N = (size_t)n;
    int ok = 1;
#define NGP_ALLOC(p, cols) ok &= ((p) = nrf_alloc(N * (size_t)(cols) * sizeof(float))) != NULL
    NGP_ALLOC(v->u, 3);
    NGP_ALLOC(v->enc, v->enc_dim);
    NGP_ALLOC(v->h0, v->H);
    NGP_ALLOC(v->colin, v->ldc);
    NGP_ALLOC(v->c0, v->H);
    NGP_ALLOC(v->c1, v->H);
    NGP_ALLOC(v->rgb, 3);
    NGP_ALLOC(v->g_a, gwidth(v));
    NGP_ALLOC(v->g_b, gwidth(v));
    NGP_ALLOC(v->xin, 3);
    NGP_ALLOC(v->din, 3);
    if (v->bake) {
        NGP_ALLOC(v->geo, v->G);
        NGP_ALLOC(v->res, 3);
        NGP_ALLOC(v->gz, 3);
        NGP_ALLOC(v->ggeo, v->G);
    }
#undef NGP_ALLOC
    if (!ok) {
        ngp_free_buffers(v);
        return nrf_fail(NRF_ERR_NOMEM, "ngp field: out of memory for a batch of %d samples", n);
    }
    v->cap = n;
    return NRF_OK;
}

static void ngp_init_params(nrf_field *f, float *P, nrf_rng *rng) {
    ngp_field *v = (ngp_field *)f;
    nrf_hashgrid_init_params(&v->grid, P, rng);
    for (int i = 0; i < 5; i++)
        nrf_dense_init(P + v->L[i].w_off, P + v->L[i].b_off, v->L[i].k, v->L[i].m, rng);
}

void nrf_ngp_set_level_window(nrf_field *f, double alpha) {
    ngp_field *v = (ngp_field *)f;
    int L = v->grid.n_levels;
    v->windowed = alpha > 0 && alpha < L;
    for (int l = 0; l < L; l++) {
        double a = alpha - l;
        a = a < 0 ? 0 : a > 1 ? 1 : a;
        v->lw[l] = v->windowed ? (float)(0.5 * (1.0 - cos(M_PI * a))) : 1.0f;
    }
}

/* enc [n][enc_dim] *= the level weights, column by column. */
static void apply_window(const ngp_field *v, int n, float *e) {
    int F = v->grid.n_feat, D = v->enc_dim;
#pragma omp parallel for schedule(static) if (n >= 16384)
    for (int i = 0; i < n; i++)
        for (int k = 0; k < D; k++) e[(size_t)i * D + k] *= v->lw[k / F];
}

static void to_unit(const ngp_field *v, int n, const float *xyz, float *u) {
    const float *a = v->shape.aabb;
    int contract = v->shape.contract;
#pragma omp parallel for schedule(static) if (n >= 16384)
    for (int i = 0; i < n; i++) nrf_space_to_unit(a, contract, xyz + 3 * i, u + 3 * i);
}

static inline float trunc_exp(float x) {
    return expf(x < 15.0f ? x : 15.0f);
}

/* The density MLP's outputs: in colin (default head) or geo (bakeable), row stride ldg0. */
static float *geo_out(const ngp_field *v) {
    return v->bake ? v->geo : v->colin;
}

static void ngp_density_part(ngp_field *v, const float *P, int n, const float *xyz) {
    /* xyz -> u, enc, h0, geo_out[0..G) */
    to_unit(v, n, xyz, v->u);
    nrf_hashgrid_forward(&v->grid, P, n, v->u, v->enc, v->enc_dim);
    if (v->windowed) apply_window(v, n, v->enc);
    const ngp_layer *d0 = &v->L[0], *d1 = &v->L[1];
    nrf_dense_forward(v->h0, v->H, v->enc, v->enc_dim, P + d0->w_off, P + d0->b_off, n, d0->k,
                      d0->m, NRF_ACT_RELU);
    nrf_dense_forward(geo_out(v), v->ldg0, v->h0, v->H, P + d1->w_off, P + d1->b_off, n, d1->k,
                      d1->m, NRF_ACT_NONE);
}

static inline float sigm(float x) {
    return 1.0f / (1.0f + expf(-x));
}

/* Bakeable forward after the density part: colin = [diffuse | feat | SH4(d) | cond], the view
 * MLP, rgb = sigmoid(a + r). */
static void bake_forward(nrf_field *f, const float *P, int n, const float *dir, float *sigma,
                         float *rgb) {
    ngp_field *v = (ngp_field *)f;
    int ldc = v->ldc, C = v->C, G = v->G, Hc = v->Hc;
    const nrf_field_aux *ax = f->aux;
    const float *cond = ax ? ax->cond : NULL;
    float *dif = ax ? ax->diffuse : NULL, *feat = ax ? ax->feat : NULL;
#pragma omp parallel for schedule(static) if (n >= 16384)
    for (int i = 0; i < n; i++) {
        const float *g = v->geo + (size_t)i * G;
        float *ci = v->colin + (size_t)i * ldc;
        sigma[i] = trunc_exp(g[0]);
        for (int k = 0; k < 3 + NRF_BAKE_FEAT; k++) ci[k] = sigm(g[1 + k]);
        if (dif) memcpy(dif + 3 * (size_t)i, ci, sizeof(float) * 3);
        if (feat) memcpy(feat + (size_t)i * NRF_BAKE_FEAT, ci + 3, sizeof(float) * NRF_BAKE_FEAT);
        nrf_sh4_encode(ci + 3 + NRF_BAKE_FEAT, NGP_SH, dir + 3 * (size_t)i, 1);
        float *cc = ci + NRF_BAKE_IN;
        if (C > 0 && cond)
            memcpy(cc, cond + (size_t)i * C, sizeof(float) * (size_t)C);
        else if (C > 0)
            memset(cc, 0, sizeof(float) * (size_t)C);
    }
    const ngp_layer *c0 = &v->L[2], *c1 = &v->L[3], *c2 = &v->L[4];
    nrf_dense_forward(v->c0, Hc, v->colin, ldc, P + c0->w_off, P + c0->b_off, n, c0->k, c0->m,
                      NRF_ACT_RELU);
    nrf_dense_forward(v->c1, Hc, v->c0, Hc, P + c1->w_off, P + c1->b_off, n, c1->k, c1->m,
                      NRF_ACT_RELU);
    nrf_dense_forward(v->res, 3, v->c1, Hc, P + c2->w_off, P + c2->b_off, n, c2->k, 3,
                      NRF_ACT_NONE);
    for (size_t i = 0; i < (size_t)n; i++)
        for (int c = 0; c < 3; c++)
            v->rgb[3 * i + c] = sigm(v->geo[i * G + 1 + c] + v->res[3 * i + c]);
    memcpy(rgb, v->rgb, sizeof(float) * 3 * (size_t)n);
}

static void ngp_forward(nrf_field *f, const float *P, int n, const float *xyz, const float *dir,
                        float *sigma, float *rgb) {
    /* xyz [n][3], dir [n][3] -> sigma [n], rgb [n][3] */
    ngp_field *v = (ngp_field *)f;
    NRF_ASSERT(n <= v->cap);
    ngp_density_part(v, P, n, xyz);
    const nrf_field_aux *ax = f->aux;
    if (ax && (ax->d_xyz || ax->d_dir)) { /* kept for the input gradients of the backward */
        memcpy(v->xin, xyz, sizeof(float) * 3 * (size_t)n);
        memcpy(v->din, dir, sizeof(float) * 3 * (size_t)n);
    }
    if (v->bake) {
        bake_forward(f, P, n, dir, sigma, rgb);
        return;
    }
    int ldc = v->ldc, C = v->C;
    const float *cond = f->aux ? f->aux->cond : NULL;
#pragma omp parallel for schedule(static) if (n >= 16384)
    for (int i = 0; i < n; i++) {
        sigma[i] = trunc_exp(v->colin[(size_t)i * ldc]);
        nrf_sh4_encode(v->colin + (size_t)i * ldc + NGP_GEO, NGP_SH, dir + 3 * (size_t)i, 1);
        float *ci = v->colin + (size_t)i * ldc + NGP_GEO + NGP_SH;
        if (C > 0 && cond)
            memcpy(ci, cond + (size_t)i * C, sizeof(float) * (size_t)C);
        else if (C > 0)
            memset(ci, 0, sizeof(float) * (size_t)C);
    }
    const ngp_layer *c0 = &v->L[2], *c1 = &v->L[3], *c2 = &v->L[4];
    nrf_dense_forward(v->c0, v->H, v->colin, ldc, P + c0->w_off, P + c0->b_off, n, c0->k, c0->m,
                      NRF_ACT_RELU);
    nrf_dense_forward(v->c1, v->H, v->c0, v->H, P + c1->w_off, P + c1->b_off, n, c1->k, c1->m,
                      NRF_ACT_RELU);
    nrf_dense_forward(v->rgb, 3, v->c1, v->H, P + c2->w_off, P + c2->b_off, n, c2->k, 3,
                      NRF_ACT_SIGMOID);
    memcpy(rgb, v->rgb, sizeof(float) * 3 * (size_t)n);
}

static void ngp_density(nrf_field *f, const float *P, int n, const float *xyz, float *sigma) {
    ngp_field *v = (ngp_field *)f;
    NRF_ASSERT(n <= v->cap);
    ngp_density_part(v, P, n, xyz);
    int ld = v->ldg0;
    const float *g = geo_out(v);
    for (int i = 0; i < n; i++) sigma[i] = trunc_exp(g[(size_t)i * ld]);
}

static void density_backward(ngp_field *v, const float *P, float *dP, int n, const float *d_sigma,
                             float *g_geo, int ldg);

/* Bakeable backward: through sigmoid(a + r), the view MLP and the diffuse and feature
 * sigmoids to ggeo, then the density part. */
static void bake_backward(nrf_field *f, const float *P, float *dP, int n, const float *d_sigma,
                          const float *d_rgb) {
    ngp_field *v = (ngp_field *)f;
    int Hc = v->Hc, ldc = v->ldc, C = v->C, G = v->G;
    const ngp_layer *c0 = &v->L[2], *c1 = &v->L[3], *c2 = &v->L[4];
    const nrf_field_aux *ax = f->aux;
    float *d_cond = C > 0 && ax ? ax->d_cond : NULL;
    const float *d_dif = ax ? ax->d_diffuse : NULL;
    int frozen = dP == NULL;
    NRF_ASSERT(!frozen || (C > 0 && v->d_col));
    if (frozen) memset(v->d_col, 0, sizeof(float) * (f->n_params - v->col_off));
#define NGP_DW(l) (frozen ? v->d_col + ((l)->w_off - v->col_off) : dP + (l)->w_off)
#define NGP_DB(l) (frozen ? v->d_col + ((l)->b_off - v->col_off) : dP + (l)->b_off)
    for (size_t i = 0; i < 3 * (size_t)n; i++) {
        float y = v->rgb[i];
        v->gz[i] = d_rgb[i] * y * (1.0f - y);
    }
    float *g_c1 = v->g_b, *g_c0 = v->g_a, *g_in = v->g_b;
    nrf_dense_backward(g_c1, Hc, Hc, NGP_DW(c2), NGP_DB(c2), v->gz, 3, v->res, 3, v->c1, Hc,
                       P + c2->w_off, n, c2->k, 3, NRF_ACT_NONE);
    nrf_dense_backward(g_c0, Hc, Hc, NGP_DW(c1), NGP_DB(c1), g_c1, Hc, v->c1, Hc, v->c0, Hc,
                       P + c1->w_off, n, c1->k, c1->m, NRF_ACT_RELU);
    nrf_dense_backward(g_in, ldc, ldc, NGP_DW(c0), NGP_DB(c0), g_c0, Hc, v->c0, Hc, v->colin, ldc,
                       P + c0->w_off, n, c0->k, c0->m, NRF_ACT_RELU);
#undef NGP_DW
#undef NGP_DB
    if (d_cond)
        for (int i = 0; i < n; i++)
            memcpy(d_cond + (size_t)i * C, g_in + (size_t)i * ldc + NRF_BAKE_IN,
                   sizeof(float) * (size_t)C);
    if (frozen) return;
    if (ax && ax->d_dir) nrf_sh4_backward(ax->d_dir, v->din, g_in + 3 + NRF_BAKE_FEAT, ldc, n);
#pragma omp parallel for schedule(static) if (n >= 16384)
    for (int i = 0; i < n; i++) {
        const float *ci = v->colin + (size_t)i * ldc, *gi = g_in + (size_t)i * ldc;
        float *gg = v->ggeo + (size_t)i * G;
        gg[0] = 0;
        for (int k = 0; k < 3 + NRF_BAKE_FEAT; k++) {
            float y = ci[k], g = gi[k];
            if (k < 3 && d_dif) g += d_dif[3 * (size_t)i + k];
            gg[1 + k] = g * y * (1.0f - y) + (k < 3 ? v->gz[3 * (size_t)i + k] : 0.0f);
        }
    }
    density_backward(v, P, dP, n, d_sigma, v->ggeo, G);
}

static void ngp_backward(nrf_field *f, const float *P, float *dP, int n, const float *d_sigma,
                         const float *d_rgb) {
    /* d_sigma [n], d_rgb [n][3] -> dP += */
    ngp_field *v = (ngp_field *)f;
    if (v->bake) {
        bake_backward(f, P, dP, n, d_sigma, d_rgb);
        return;
    }
    int H = v->H, ldc = v->ldc, C = v->C;
    const ngp_layer *c0 = &v->L[2], *c1 = &v->L[3], *c2 = &v->L[4];
    float *d_cond = C > 0 && f->aux ? f->aux->d_cond : NULL;
    int frozen = dP == NULL; /* only d_cond: the colour MLP's parameter gradients are scratch */
    NRF_ASSERT(!frozen || (C > 0 && v->d_col));
    if (frozen) memset(v->d_col, 0, sizeof(float) * (f->n_params - v->col_off));
#define NGP_DW(l) (frozen ? v->d_col + ((l)->w_off - v->col_off) : dP + (l)->w_off)
#define NGP_DB(l) (frozen ? v->d_col + ((l)->b_off - v->col_off) : dP + (l)->b_off)
    float *g3 = v->g_a;
    memcpy(g3, d_rgb, sizeof(float) * 3 * (size_t)n);
    float *g_c1 = v->g_b;
    nrf_dense_backward(g_c1, H, H, NGP_DW(c2), NGP_DB(c2), g3, 3, v->rgb, 3, v->c1, H,
                       P + c2->w_off, n, c2->k, 3, NRF_ACT_SIGMOID);
    float *g_c0 = v->g_a;
    nrf_dense_backward(g_c0, H, H, NGP_DW(c1), NGP_DB(c1), g_c1, H, v->c1, H, v->c0, H,
                       P + c1->w_off, n, c1->k, c1->m, NRF_ACT_RELU);
    /* [n][ldg]: gradient of the density MLP outputs, and of the whole colour input when the
     * codes' gradient (appearance) or the direction's (camera refinement) is asked for */
    const nrf_field_aux *ax = f->aux;
    int want_in = ax && (ax->d_xyz || ax->d_dir);
    int ldg = d_cond || want_in ? ldc : NGP_GEO;
    float *g_geo = v->g_b;
    nrf_dense_backward(g_geo, ldg, ldg, NGP_DW(c0), NGP_DB(c0), g_c0, H, v->c0, H, v->colin, ldc,
                       P + c0->w_off, n, c0->k, c0->m, NRF_ACT_RELU);
    if (d_cond)
#pragma omp parallel for schedule(static) if (n >= 16384)
        for (int i = 0; i < n; i++)
            memcpy(d_cond + (size_t)i * C, g_geo + (size_t)i * ldg + NGP_GEO + NGP_SH,
                   sizeof(float) * (size_t)C);
#undef NGP_DW
#undef NGP_DB
    if (frozen) return;
    if (want_in && ax->d_dir) nrf_sh4_backward(ax->d_dir, v->din, g_geo + NGP_GEO, ldg, n);
    density_backward(v, P, dP, n, d_sigma, g_geo, ldg);
}

/* From dL/d(density MLP outputs) g_geo [n][ldg] (the log-density column still without d_sigma's
 * part) to the parameters and the position's gradient. g_geo must not be g_a. */
static void density_backward(ngp_field *v, const float *P, float *dP, int n, const float *d_sigma,
                             float *g_geo, int ldg) {
    int H = v->H, ld0 = v->ldg0;
    const ngp_layer *d0 = &v->L[0], *d1 = &v->L[1];
    const nrf_field_aux *ax = v->base.aux;
    int want_in = ax && (ax->d_xyz || ax->d_dir);
    const float *geo = geo_out(v);
    /* sigma = exp(raw) (clamped at 15: no gradient past the clamp) */
    for (int i = 0; i < n; i++) {
        float raw = geo[(size_t)i * ld0];
        g_geo[(size_t)i * ldg] += raw < 15.0f ? d_sigma[i] * expf(raw) : 0.0f;
    }
    float *g_h0 = v->g_a;
    nrf_dense_backward(g_h0, H, H, dP + d1->w_off, dP + d1->b_off, g_geo, ldg, geo, ld0, v->h0, H,
                       P + d1->w_off, n, d1->k, d1->m, NRF_ACT_NONE);
    float *g_enc = v->g_b;
    nrf_dense_backward(g_enc, v->enc_dim, v->enc_dim, dP + d0->w_off, dP + d0->b_off, g_h0, H,
                       v->h0, H, v->enc, v->enc_dim, P + d0->w_off, n, d0->k, d0->m, NRF_ACT_RELU);
    if (v->windowed) apply_window(v, n, g_enc); /* d(windowed)/d(encoding) */
    /* samples whose gradient is zero (past their ray's transmittance floor) skip the tables;
     * g_a and rgb are free by now and hold the gathered rows */
    nrf_hashgrid_backward_compact(&v->grid, dP, n, v->u, g_enc, v->enc_dim, v->rgb, v->g_a);
    if (want_in && ax->d_xyz) {
        /* dL/du of the encoding, then through the unit-cube mapping (and contraction) */
        nrf_hashgrid_input_grad(&v->grid, P, n, v->u, g_enc, v->enc_dim, ax->d_xyz);
        const float *a = v->shape.aabb;
        int contract = v->shape.contract;
#pragma omp parallel for schedule(static) if (n >= 16384)
        for (int i = 0; i < n; i++)
            nrf_space_to_unit_vjp(a, contract, v->xin + 3 * (size_t)i, ax->d_xyz + 3 * (size_t)i,
                                  ax->d_xyz + 3 * (size_t)i);
    }
}

static const nrf_field_ops ngp_ops = {
    .name = "ngp",
    .destroy = ngp_destroy,
    .reserve = ngp_reserve,
    .init_params = ngp_init_params,
    .forward = ngp_forward,
    .backward = ngp_backward,
    .density = ngp_density,
};

nrf_field *nrf_ngp_create(const nrf_ngp_shape *s) {
    ngp_field *v = calloc(1, sizeof *v);
    if (!v) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory");
        return NULL;
    }
    if (s->hidden < 8 || s->hidden > 1024 || !(s->aabb[3] > s->aabb[0]) ||
        !(s->aabb[4] > s->aabb[1]) || !(s->aabb[5] > s->aabb[2]) || s->cond_dim < 0 ||
        s->cond_dim > 64 || s->bakeable < 0 || s->bakeable > 1) {
        free(v);
        nrf_fail(NRF_ERR_ARG, "ngp field: bad shape (hidden %d, conditioning %d)", s->hidden,
                 s->cond_dim);
        return NULL;
    }
    if (nrf_hashgrid_init(&v->grid, s->n_levels, s->n_feat, s->log2_table, s->base_res,
                          s->finest_res) != NRF_OK) {
        free(v);
        return NULL;
    }
    v->base.ops = &ngp_ops;
    v->base.input_grads = 1;
    v->shape = *s;
    v->enc_dim = nrf_hashgrid_dim(&v->grid);
    v->H = s->hidden;
    v->C = s->cond_dim;
    v->bake = s->bakeable != 0;
    v->G = v->bake ? 4 + NRF_BAKE_FEAT : NGP_GEO;
    v->ldc = (v->bake ? NRF_BAKE_IN : NGP_GEO + NGP_SH) + v->C;
    v->ldg0 = v->bake ? v->G : v->ldc;
    v->Hc = v->bake ? NRF_BAKE_HIDDEN : s->hidden;
    v->base.cond_dim = v->C;
    v->base.diffuse_feat = v->bake ? NRF_BAKE_FEAT : 0;
    int H = v->H, Hc = v->Hc;
    v->L[0] = (ngp_layer){v->enc_dim, H, 0, 0};
    v->L[1] = (ngp_layer){H, v->G, 0, 0};
    v->L[2] = (ngp_layer){v->ldc, Hc, 0, 0};
    v->L[3] = (ngp_layer){Hc, Hc, 0, 0};
    v->L[4] = (ngp_layer){Hc, 3, 0, 0};
    size_t off = v->grid.n_params;
    for (int i = 0; i < 5; i++) {
        v->L[i].w_off = off;
        off += (size_t)v->L[i].k * v->L[i].m;
        v->L[i].b_off = off;
        off += (size_t)v->L[i].m;
    }
    v->base.n_params = off;
    v->col_off = v->L[2].w_off;
    if (v->C > 0) {
        v->d_col = nrf_alloc(sizeof(float) * (off - v->col_off));
        if (!v->d_col) {
            free(v);
            nrf_fail(NRF_ERR_NOMEM, "out of memory");
            return NULL;
        }
    }
    return &v->base;
}

nrf_status nrf_ngp_view_mlp(const nrf_field *f, const float *P, const float *cond,
                            nrf_view_mlp *out) {
    if (f->ops != &ngp_ops || !((const ngp_field *)f)->bake)
        return nrf_fail(NRF_ERR_ARG,
                        "the field has no bake-friendly colour head (train --bakeable)");
    const ngp_field *v = (const ngp_field *)f;
    const ngp_layer *c0 = &v->L[2], *c1 = &v->L[3], *c2 = &v->L[4];
    enum { IN = NRF_BAKE_IN, HB = NRF_BAKE_HIDDEN };
    for (int k = 0; k < IN; k++)
        memcpy(out->w0[k], P + c0->w_off + (size_t)k * HB, sizeof(float) * HB);
    for (int j = 0; j < HB; j++) {
        double b = P[c0->b_off + (size_t)j];
        for (int k = 0; cond && k < v->C; k++)
            b += (double)cond[k] * P[c0->w_off + (size_t)(IN + k) * HB + (size_t)j];
        out->b0[j] = (float)b;
    }
    memcpy(out->w1, P + c1->w_off, sizeof out->w1);
    memcpy(out->b1, P + c1->b_off, sizeof out->b1);
    memcpy(out->w2, P + c2->w_off, sizeof out->w2);
    memcpy(out->b2, P + c2->b_off, sizeof out->b2);
    return NRF_OK;
}

void nrf_view_mlp_eval(const nrf_view_mlp *v, const float *diffuse, const float *feat,
                       const float *dir, float *rgb) {
    enum { IN = NRF_BAKE_IN, HB = NRF_BAKE_HIDDEN };
    float x[IN], h0[HB], h1[HB], a[3];
    for (int c = 0; c < 3; c++) {
        float d = diffuse[c] < 1.0f / 512     ? 1.0f / 512
                  : diffuse[c] > 511.0f / 512 ? 511.0f / 512
                                              : diffuse[c];
        x[c] = d;
        a[c] = logf(d / (1.0f - d));
    }
    memcpy(x + 3, feat, sizeof(float) * NRF_BAKE_FEAT);
    nrf_sh4_encode(x + 3 + NRF_BAKE_FEAT, 16, dir, 1);
    for (int j = 0; j < HB; j++) h0[j] = v->b0[j];
    for (int k = 0; k < IN; k++)
        for (int j = 0; j < HB; j++) h0[j] += x[k] * v->w0[k][j];
    for (int j = 0; j < HB; j++) h1[j] = v->b1[j];
    for (int k = 0; k < HB; k++) {
        float h = h0[k] > 0 ? h0[k] : 0;
        for (int j = 0; j < HB; j++) h1[j] += h * v->w1[k][j];
    }
    for (int c = 0; c < 3; c++) {
        float r = v->b2[c];
        for (int k = 0; k < HB; k++) r += (h1[k] > 0 ? h1[k] : 0) * v->w2[k][c];
        rgb[c] = sigm(a[c] + r);
    }
}
