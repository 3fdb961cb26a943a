/* The proposal-sampled hash-grid architecture (nerfacto, mip-NeRF 360's proposal sampling on
 * instant-ngp's field): the ngp field is evaluated at a fixed number of samples per ray that
 * small proposal density fields place (render/proposal.h). Every ray costs the same, however
 * much of space is occupied: made for real, unbounded captures. Parameter block:
 * [field | proposal 0 | proposal 1]. */
#include "core/mem.h"
#include "io/nrf.h"
#include "model/model.h"
#include "render/loss.h"
#include "render/proposal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    nrf_field *field;
    nrf_field *prop[NRF_PROP_MAX_LEVELS];
    size_t off[NRF_PROP_MAX_LEVELS]; /* parameter offsets of the proposal networks */
    size_t grid_params, field_params;
    nrf_proposal ps;
    int max_rays;
    int last_rays;
    int64_t occ_step; /* training step the render-time occupancy was built at (-1: none) */
} nfa_impl;

static nfa_impl *impl(const nrf_model *m) {
    return (nfa_impl *)m->impl;
}

static void nfa_config_default(nrf_config *c) {
    c->rays_per_batch = 4096;
    c->lr = 1e-2;
    c->lr_final = 1e-3;
    c->lr_hold = 0.5;
    c->adam_b2 = 0.99;
    c->adam_eps = 1e-15;
    c->weight_decay = 1e-6;
    c->background = NRF_BG_RANDOM;
    c->chunk = 4096;
    c->distortion = 0.002;
}

static nrf_ngp_shape field_shape(const nrf_config *c, const float aabb[6]) {
    nrf_ngp_shape sh = {c->levels, c->feat, c->log2_table,    c->base_res, c->finest_res,
                        c->hidden, {0},     c->contract != 0, 0,           c->bakeable};
    memcpy(sh.aabb, aabb, sizeof sh.aabb);
    return sh;
}

static nrf_density_shape prop_shape(const nrf_config *c, int l, const float aabb[6]) {
    nrf_density_shape sh = {c->prop_hash_levels, 2,   c->prop_log2_table, 16, c->prop_res[l],
                            c->prop_hidden,      {0}, c->contract != 0};
    memcpy(sh.aabb, aabb, sizeof sh.aabb);
    return sh;
}

static nrf_status nfa_check_config(const nrf_config *c, int training) {
    (void)training;
    if (c->prop_levels < 1 || c->prop_levels > NRF_PROP_MAX_LEVELS)
        return nrf_fail(NRF_ERR_FORMAT, "prop_levels %d: 1 or 2", c->prop_levels);
    for (int l = 0; l < c->prop_levels; l++) {
        if (c->prop_samples[l] < 2 || c->prop_samples[l] > 1024)
            return nrf_fail(NRF_ERR_FORMAT, "proposal samples %d out of [2, 1024]",
                            c->prop_samples[l]);
        if (c->prop_res[l] < 16 || c->prop_res[l] > 4096)
            return nrf_fail(NRF_ERR_FORMAT, "proposal resolution %d out of [16, 4096]",
                            c->prop_res[l]);
    }
    if (c->nerf_samples < 2 || c->nerf_samples > 1024)
        return nrf_fail(NRF_ERR_FORMAT, "field samples %d out of [2, 1024]", c->nerf_samples);
    if (c->prop_hash_levels < 1 || c->prop_hash_levels > 16 || c->prop_log2_table < 8 ||
        c->prop_log2_table > 22 || c->prop_hidden < 4 || c->prop_hidden > 128)
        return nrf_fail(NRF_ERR_FORMAT, "proposal network shape out of range");
    if (c->rays_per_batch < 1 || c->rays_per_batch > (1 << 16))
        return nrf_fail(NRF_ERR_FORMAT, "rays_per_batch %d out of [1, 65536]", c->rays_per_batch);
    if (!(c->distortion >= 0 && c->distortion <= 10) ||
        !(c->interlevel >= 0 && c->interlevel <= 100))
        return nrf_fail(NRF_ERR_FORMAT, "loss weights out of range");
    return NRF_OK;
}

/* Parameters of the whole block for the shape in c (probing fields without scratch). */
static nrf_status param_count(const nrf_config *c, size_t *n) {
    static const float unit[6] = {-1, -1, -1, 1, 1, 1};
    nrf_ngp_shape fs = field_shape(c, unit);
    nrf_field *f = nrf_ngp_create(&fs);
    if (!f) return NRF_ERR_FORMAT;
    *n = f->n_params;
    nrf_field_destroy(f);
    for (int l = 0; l < c->prop_levels; l++) {
        nrf_density_shape ps = prop_shape(c, l, unit);
        nrf_field *p = nrf_density_field_create(&ps);
        if (!p) return NRF_ERR_FORMAT;
        *n += p->n_params;
        nrf_field_destroy(p);
    }
    return NRF_OK;
}

static nrf_status nfa_check_file(const nrf_mf *r, const nrf_config *c) {
    size_t n = 0;
    NRF_TRY(param_count(c, &n));
    return nrf_model_expect_tensor(r, "params", n);
}

static void nfa_destroy(nrf_model *m) {
    nfa_impl *v = impl(m);
    if (!v) return;
    nrf_proposal_free(&v->ps);
    nrf_field_destroy(v->field);
    for (int l = 0; l < NRF_PROP_MAX_LEVELS; l++) nrf_field_destroy(v->prop[l]);
    free(v);
    m->impl = NULL;
}

static nrf_status nfa_create(nrf_model *m, const nrf_model_geom *g) {
    const nrf_config *c = &m->cfg;
    NRF_TRY(nfa_check_config(c, m->training));
    nfa_impl *v = calloc(1, sizeof *v);
    if (!v) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    m->impl = v;
    nrf_ngp_shape fs = field_shape(c, g->aabb);
    v->field = nrf_ngp_create(&fs);
    if (!v->field) return NRF_ERR_ARG;
    v->grid_params = nrf_ngp_grid_params(v->field);
    v->field_params = v->field->n_params;
    size_t off = v->field_params;
    for (int l = 0; l < c->prop_levels; l++) {
        nrf_density_shape ps = prop_shape(c, l, g->aabb);
        v->prop[l] = nrf_density_field_create(&ps);
        if (!v->prop[l]) return NRF_ERR_ARG;
        v->off[l] = off;
        off += v->prop[l]->n_params;
    }
    m->n_params = off;
    int max_rays = m->training ? c->rays_per_batch : 4096;
    if (g->max_rays > 0 && g->max_rays < max_rays) max_rays = g->max_rays;
    v->max_rays = max_rays;
    int ns[NRF_PROP_MAX_LEVELS + 1];
    for (int l = 0; l < c->prop_levels; l++) ns[l] = c->prop_samples[l];
    ns[c->prop_levels] = c->nerf_samples;
    NRF_TRY(nrf_proposal_init(&v->ps, v->field, v->prop, c->prop_levels, ns, g->near, g->far,
                              c->contract != 0, g->aabb, max_rays));
    v->occ_step = -1;
    m->rays_next = max_rays;
    return NRF_OK;
}

static void nfa_init_params(nrf_model *m, nrf_rng *rng) {
    nfa_impl *v = impl(m);
    v->field->ops->init_params(v->field, m->params, rng);
    for (int l = 0; l < m->cfg.prop_levels; l++)
        v->prop[l]->ops->init_params(v->prop[l], m->params + v->off[l], rng);
}

static int nfa_param_groups(const nrf_model *m, nrf_param_group *g) {
    const nfa_impl *v = impl(m);
    g[0] = (nrf_param_group){0, v->grid_params, 0.0}; /* the field's hash tables */
    g[1] = (nrf_param_group){v->grid_params, v->field_params - v->grid_params,
                             m->cfg.weight_decay}; /* its MLPs */
    g[2] = (nrf_param_group){v->field_params, m->n_field_params - v->field_params,
                             0.0}; /* proposals */
    return 3;
}

static int nfa_batch_rays(const nrf_model *m) {
    return impl(m)->max_rays;
}

static nrf_status nfa_update(nrf_model *m, int64_t step, uint64_t seed) {
    (void)seed;
    /* nerfstudio's anneal: the proposal weights enter resampling raised to a power that goes
     * from 0 (flat) to 1 over anneal_steps, with slope 10 */
    int A = m->cfg.anneal_steps;
    double x = A > 0 ? (double)step / A : 1.0;
    if (x > 1) x = 1;
    double b = 10.0;
    impl(m)->ps.anneal = (float)(b * x / ((b - 1.0) * x + 1.0));
    return NRF_OK;
}

static void prop_params(const nrf_model *m, const float **PP, float **dPP) {
    const nfa_impl *v = impl(m);
    for (int l = 0; l < NRF_PROP_MAX_LEVELS; l++) {
        PP[l] = l < m->cfg.prop_levels ? m->params + v->off[l] : NULL;
        if (dPP) dPP[l] = l < m->cfg.prop_levels && m->grads ? m->grads + v->off[l] : NULL;
    }
}

static double nfa_train_batch(nrf_model *m, const nrf_ray_batch *b) {
    nfa_impl *v = impl(m);
    nrf_proposal *ps = &v->ps;
    int n = b->n;
    NRF_ASSERT(n <= v->max_rays);
    const float *PP[NRF_PROP_MAX_LEVELS];
    float *dPP[NRF_PROP_MAX_LEVELS];
    prop_params(m, PP, dPP);
    nrf_proposal_forward(ps, m->params, PP, n, b->o, b->d, b->bg, 1, b->seed);
    v->last_rays = n;
    float *g = ps->rgb; /* dL/dcolour, in place of the colours once the loss is taken */
    double mse = nrf_ray_loss(b, ps->rgb, NULL, NULL, g, NULL, NULL);
    if (!isfinite(mse)) return NAN;
    nrf_proposal_backward(ps, m->params, PP, m->grads, dPP, g, (float)m->cfg.distortion,
                          (float)m->cfg.interlevel);
    return mse;
}

static void nfa_stats(const nrf_model *m, nrf_model_stats *s) {
    const nfa_impl *v = impl(m);
    s->samples = s->live = v->last_rays * m->cfg.nerf_samples;
    s->occupied = 1.0;
    s->n_stages = NRF_PROP_STAGES - 1;
    for (int i = 0; i < s->n_stages; i++) {
        s->stage_names[i] = nrf_proposal_stage_names[i];
        s->stage_seconds[i] = v->ps.stage_s[i];
    }
}

static nrf_status nfa_render(nrf_model *m, int n, const float *o, const float *d, const float bg[3],
                             float *rgb, float *depth, float *opacity) {
    nfa_impl *v = impl(m);
    nrf_proposal *ps = &v->ps;
    const float *PP[NRF_PROP_MAX_LEVELS];
    prop_params(m, PP, NULL);
    if (v->occ_step != m->step) {
        /* where the first proposal network sees anything: rebuilt once per state of the model */
        NRF_TRY(nrf_proposal_build_occupancy(ps, PP[0], 64, 0.01f));
        v->occ_step = m->step;
    }
    int R = v->max_rays;
    for (int r0 = 0; r0 < n; r0 += R) {
        int cnt = n - r0 < R ? n - r0 : R;
        nrf_proposal_render(ps, m->params, PP, cnt, o + 3 * (size_t)r0, d + 3 * (size_t)r0, bg);
        memcpy(rgb + 3 * (size_t)r0, ps->rgb, sizeof(float) * 3 * (size_t)cnt);
        if (depth) memcpy(depth + r0, ps->depth, sizeof(float) * (size_t)cnt);
        if (opacity) memcpy(opacity + r0, ps->opacity, sizeof(float) * (size_t)cnt);
    }
    return NRF_OK;
}

static nrf_field *nfa_geometry(const nrf_model *m, const float **params) {
    *params = m->params;
    return impl(m)->field;
}

static nrf_status nfa_save(const nrf_model *m, nrf_mf_writer *w) {
    int64_t n = (int64_t)m->n_field_params;
    NRF_TRY(nrf_mf_set_i64(w, "field.grid_params", (int64_t)impl(m)->grid_params));
    return nrf_mf_add_tensor(w, "params", NRF_DTYPE_F32, 1, &n, m->params);
}

static nrf_status nfa_load(nrf_model *m, const nrf_mf *r) {
    const void *data;
    int nd;
    int64_t sh[4];
    NRF_TRY(nrf_mf_tensor(r, "params", NRF_DTYPE_F32, (int64_t)m->n_field_params, &data, &nd, sh));
    memcpy(m->params, data, sizeof(float) * m->n_field_params);
    return NRF_OK;
}

static void nfa_describe(const nrf_model *m, char *buf, size_t cap) {
    const nrf_config *c = &m->cfg;
    char lv[64];
    if (c->prop_levels == 2)
        snprintf(lv, sizeof lv, "%d -> %d -> %d", c->prop_samples[0], c->prop_samples[1],
                 c->nerf_samples);
    else
        snprintf(lv, sizeof lv, "%d -> %d", c->prop_samples[0], c->nerf_samples);
    snprintf(buf, cap,
             "hash grid %d levels x %d features, 2^%d entries; proposal sampling %s samples/ray, "
             "%d rays/batch, distortion %g",
             c->levels, c->feat, c->log2_table, lv, impl(m)->max_rays, c->distortion);
}

static void nfa_demo_config(nrf_config *c) {
    c->finest_res = 512;
    c->log2_table = 17;
    c->rays_per_batch = 2048;
}

const nrf_model_ops nrf_arch_nerfacto = {
    .name = "nerfacto",
    .summary = "hash-grid field sampled by proposal networks (nerfacto): a fixed\n"
               "number of samples per ray, for real unbounded captures",
    .config_default = nfa_config_default,
    .check_config = nfa_check_config,
    .check_file = nfa_check_file,
    .create = nfa_create,
    .destroy = nfa_destroy,
    .init_params = nfa_init_params,
    .param_groups = nfa_param_groups,
    .batch_rays = nfa_batch_rays,
    .max_batch_rays = nfa_batch_rays,
    .update = nfa_update,
    .train_batch = nfa_train_batch,
    .after_step = NULL,
    .stats = nfa_stats,
    .render = nfa_render,
    .geometry = nfa_geometry,
    .save = nfa_save,
    .load = nfa_load,
    .copy_state = NULL,
    .describe = nfa_describe,
    .demo_config = nfa_demo_config,
    .demo_side = 100,
    .max_sample_stages = 3,
    .default_seconds = 300,
    .query_batch = 1 << 16,
    .preview_side = 48,
    .log_density = 1,
};
