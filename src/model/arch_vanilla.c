/* The original NeRF architecture (Mildenhall et al. 2020): coarse and fine positional-encoding
 * MLPs, 64 stratified + 128 importance samples per ray through the two-pass renderer. */
#include "core/mem.h"
#include "io/nrf.h"
#include "model/model.h"
#include "render/hier.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    nrf_field *coarse, *fine; /* fine may be NULL */
    size_t off_fine;          /* parameters: [coarse | fine] */
    nrf_hier hier;
    int max_rays;       /* rays per forward/backward pass (the chunk) */
    float *ray_scratch; /* [max_rays][6] colour gradients, [max_rays][3] backgrounds */
    uint64_t *ray_ids;  /* [max_rays] */
} vanilla_impl;

static vanilla_impl *impl(const nrf_model *m) {
    return (vanilla_impl *)m->impl;
}

static void vanilla_config_default(nrf_config *c) {
    (void)c; /* the common defaults are the NeRF paper's */
}

static nrf_status vanilla_check_config(const nrf_config *c, int training) {
    (void)training;
    if (c->n_coarse < 2 || c->n_coarse > 4096 || c->n_fine < 0 || c->n_fine > 4096 ||
        c->width < 2 || c->width > 4096 || c->depth < 1 || c->depth > 16)
        return nrf_fail(NRF_ERR_FORMAT, "model shape out of range");
    return NRF_OK;
}

static nrf_status vanilla_check_file(const nrf_mf *r, const nrf_config *c) {
    nrf_field *probe = nrf_vanilla_create(c->width, c->depth, c->freq_xyz, c->freq_dir);
    if (!probe) return NRF_ERR_FORMAT;
    size_t n = probe->n_params;
    nrf_field_destroy(probe);
    NRF_TRY(nrf_model_expect_tensor(r, "coarse.params", n));
    if (c->n_fine > 0) NRF_TRY(nrf_model_expect_tensor(r, "fine.params", n));
    return NRF_OK;
}

static void vanilla_destroy(nrf_model *m) {
    vanilla_impl *v = impl(m);
    if (!v) return;
    nrf_hier_free(&v->hier);
    nrf_free(v->ray_scratch);
    nrf_free(v->ray_ids);
    nrf_field_destroy(v->coarse);
    nrf_field_destroy(v->fine);
    free(v);
    m->impl = NULL;
}

static nrf_status vanilla_create(nrf_model *m, const nrf_model_geom *g) {
    const nrf_config *cfg = &m->cfg;
    vanilla_impl *v = calloc(1, sizeof *v);
    if (!v) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    m->impl = v;
    int R = g->max_rays;
    if (R <= 0) { /* the chunk; a training batch smaller than it is one pass */
        R = cfg->chunk > 0 ? cfg->chunk : 256;
        if (m->training && cfg->rays_per_batch > 0 && cfg->rays_per_batch < R)
            R = cfg->rays_per_batch;
    }
    v->max_rays = R;
    v->coarse = nrf_vanilla_create(cfg->width, cfg->depth, cfg->freq_xyz, cfg->freq_dir);
    if (!v->coarse) return NRF_ERR_ARG;
    if (cfg->n_fine > 0) {
        v->fine = nrf_vanilla_create(cfg->width, cfg->depth, cfg->freq_xyz, cfg->freq_dir);
        if (!v->fine) return NRF_ERR_ARG;
    }
    v->off_fine = nrf_pad_floats(v->coarse->n_params);
    m->n_params = v->off_fine + (v->fine ? nrf_pad_floats(v->fine->n_params) : 0);
    v->ray_scratch = nrf_alloc(sizeof(float) * 9 * (size_t)R);
    v->ray_ids = nrf_alloc(sizeof(uint64_t) * (size_t)R);
    if (!v->ray_scratch || !v->ray_ids) return NRF_ERR_NOMEM;
    m->rays_next = cfg->rays_per_batch;
    nrf_status s =
        nrf_hier_init(&v->hier, v->coarse, v->fine, cfg->n_coarse, cfg->n_fine, R, g->near, g->far);
    v->hier.ndc = cfg->ndc != 0; /* NDC rays: samples over [0, 1] of NDC depth (LLFF) */
    return s;
}

static void vanilla_init_params(nrf_model *m, nrf_rng *rng) {
    vanilla_impl *v = impl(m);
    v->coarse->ops->init_params(v->coarse, m->params, rng);
    if (v->fine) v->fine->ops->init_params(v->fine, m->params + v->off_fine, rng);
}

static int vanilla_param_groups(const nrf_model *m, nrf_param_group *g) {
    g[0] = (nrf_param_group){0, m->n_field_params, 0.0};
    return 1;
}

static int vanilla_batch_rays(const nrf_model *m) {
    return m->cfg.rays_per_batch;
}

static double vanilla_train_batch(nrf_model *m, const nrf_ray_batch *b) {
    vanilla_impl *v = impl(m);
    int n = b->n;
    const float *o = b->o, *d = b->d, *target = b->target, *bg = b->bg;
    uint64_t seed = b->seed;
    int R = v->max_rays;
    double sse_f = 0;
    float *dc = v->ray_scratch;
    float *df = dc + 3 * (size_t)R;
    uint64_t *ids = v->ray_ids;
    float *pc = m->params, *pf = m->params + v->off_fine;
    float *gc = m->grads, *gf = m->grads + v->off_fine;
    float scale = 2.0f / (3.0f * (float)n);
    for (int r0 = 0; r0 < n; r0 += R) {
        int cnt = n - r0 < R ? n - r0 : R;
        for (int i = 0; i < cnt; i++) ids[i] = (uint64_t)(r0 + i);
        nrf_hier_forward(&v->hier, pc, pf, cnt, o + 3 * (size_t)r0, d + 3 * (size_t)r0,
                         bg + 3 * (size_t)r0, 1, seed, ids);
        const float *tg = target + 3 * (size_t)r0;
        for (int i = 0; i < 3 * cnt; i++) {
            float ec = v->hier.rgb_c[i] - tg[i];
            float ef = v->hier.rgb_f[i] - tg[i];
            float w = b->weight ? b->weight[r0 + i / 3] : 1.0f; /* render/loss.h nrf_ray_loss */
            dc[i] = w * scale * ec;
            df[i] = w * scale * ef;
            sse_f += (double)ef * ef;
            if (b->err) b->err[r0 + i / 3] = (i % 3 ? b->err[r0 + i / 3] : 0.0f) + ef * ef;
        }
        nrf_hier_backward(&v->hier, pc, pf, gc, gf, dc, df);
    }
    if (!isfinite(sse_f)) return NAN;
    return sse_f / (3.0 * n);
}

static void vanilla_stats(const nrf_model *m, nrf_model_stats *s) {
    int per_ray = m->cfg.n_coarse * 2 + m->cfg.n_fine;
    s->samples = s->live = m->cfg.rays_per_batch * per_ray;
    s->occupied = 1.0;
}

static nrf_status vanilla_render(nrf_model *m, int n, const float *o, const float *d,
                                 const float bg[3], float *rgb, float *depth, float *opacity) {
    vanilla_impl *v = impl(m);
    int R = v->max_rays;
    float *bgs = v->ray_scratch + 6 * (size_t)R;
    for (int i = 0; i < R; i++) memcpy(bgs + 3 * i, bg, sizeof(float) * 3);
    for (int r0 = 0; r0 < n; r0 += R) {
        int cnt = n - r0 < R ? n - r0 : R;
        nrf_hier_forward(&v->hier, m->params, m->params + v->off_fine, cnt, o + 3 * (size_t)r0,
                         d + 3 * (size_t)r0, bgs, 0, 0, NULL);
        memcpy(rgb + 3 * (size_t)r0, v->hier.rgb_f, sizeof(float) * 3 * (size_t)cnt);
        if (depth) memcpy(depth + r0, v->hier.depth, sizeof(float) * (size_t)cnt);
        if (opacity) memcpy(opacity + r0, v->hier.opacity, sizeof(float) * (size_t)cnt);
    }
    return NRF_OK;
}

static nrf_field *vanilla_geometry(const nrf_model *m, const float **params) {
    vanilla_impl *v = impl(m);
    if (v->fine) {
        *params = m->params + v->off_fine;
        return v->fine;
    }
    *params = m->params;
    return v->coarse;
}

static nrf_status vanilla_save(const nrf_model *m, nrf_mf_writer *w) {
    vanilla_impl *v = impl(m);
    int64_t nc = (int64_t)v->coarse->n_params;
    NRF_TRY(nrf_mf_add_tensor(w, "coarse.params", NRF_DTYPE_F32, 1, &nc, m->params));
    if (!v->fine) return NRF_OK;
    int64_t nf = (int64_t)v->fine->n_params;
    return nrf_mf_add_tensor(w, "fine.params", NRF_DTYPE_F32, 1, &nf, m->params + v->off_fine);
}

static nrf_status vanilla_load(nrf_model *m, const nrf_mf *r) {
    vanilla_impl *v = impl(m);
    const void *data;
    int nd;
    int64_t sh[4];
    NRF_TRY(nrf_mf_tensor(r, "coarse.params", NRF_DTYPE_F32, (int64_t)v->coarse->n_params, &data,
                          &nd, sh));
    memcpy(m->params, data, sizeof(float) * v->coarse->n_params);
    if (!v->fine) return NRF_OK;
    NRF_TRY(
        nrf_mf_tensor(r, "fine.params", NRF_DTYPE_F32, (int64_t)v->fine->n_params, &data, &nd, sh));
    memcpy(m->params + v->off_fine, data, sizeof(float) * v->fine->n_params);
    return NRF_OK;
}

/* A smaller field so the demo trains to a recognisable result in minutes. */
static void vanilla_demo_config(nrf_config *c) {
    c->width = 128;
    c->n_coarse = 32;
    c->n_fine = 64;
    c->lr = 1e-3;
    c->lr_final = 1e-4;
}

static void vanilla_describe(const nrf_model *m, char *buf, size_t cap) {
    const nrf_config *c = &m->cfg;
    snprintf(buf, cap, "%dx%d MLPs; %d rays/batch, %d+%d samples/ray", c->depth, c->width,
             c->rays_per_batch, c->n_coarse, c->n_fine);
}

const nrf_model_ops nrf_arch_vanilla = {
    .name = "vanilla",
    .summary = "the original NeRF: positional encoding, 8x256 MLPs, coarse + fine sampling",
    .config_default = vanilla_config_default,
    .check_config = vanilla_check_config,
    .check_file = vanilla_check_file,
    .create = vanilla_create,
    .destroy = vanilla_destroy,
    .init_params = vanilla_init_params,
    .param_groups = vanilla_param_groups,
    .batch_rays = vanilla_batch_rays,
    .max_batch_rays = vanilla_batch_rays,
    .train_batch = vanilla_train_batch,
    .stats = vanilla_stats,
    .render = vanilla_render,
    .geometry = vanilla_geometry,
    .save = vanilla_save,
    .load = vanilla_load,
    .describe = vanilla_describe,
    .demo_config = vanilla_demo_config,
    .demo_side = 64,
    .max_sample_stages = 2,
    .default_seconds = 1800, /* 235-323 rays/s here: the paper's 20000 steps would take a day */
    .query_batch = 1 << 13,
    .preview_side = 32, /* its renders cost ~100x more per ray */
};
