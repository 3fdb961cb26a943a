#include "model/model.h"

#include "core/limits.h"
#include "core/mem.h"
#include "io/nrf.h"
#include "scene/space.h"

#include <cjson/cJSON.h>
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

void nrf_config_default(nrf_config *c, const char *arch) {
    memset(c, 0, sizeof *c);
    snprintf(c->arch, sizeof c->arch, "%s", arch ? arch : "ngp");
    c->steps = 0;
    c->time_budget = 0;
    c->rays_per_batch = 1024;
    c->n_coarse = 64;
    c->n_fine = 128;
    c->lr = 5e-4;
    c->lr_final = 5e-5;
    c->adam_b1 = 0.9;
    c->adam_b2 = 0.999;
    c->adam_eps = 1e-7;
    c->seed = 0;
    c->threads = 0;
    c->background = NRF_BG_WHITE;
    c->downscale = 1;
    c->near = -1;
    c->far = -1;
    c->chunk = 256;
    c->width = 256;
    c->depth = 8;
    c->freq_xyz = 10;
    c->freq_dir = 4;
    c->levels = 16;
    c->feat = 2;
    c->log2_table = 19;
    c->base_res = 16;
    c->finest_res = 2048;
    c->hidden = 64;
    c->grid_res = 128;
    c->target_samples = 1 << 18;
    c->weight_decay = 0;
    c->grid_interval = 16;
    c->contract = 0;
    c->cone = 0;
    snprintf(c->format, sizeof c->format, "auto");
    snprintf(c->center, sizeof c->center, "auto");
    c->scene_scale = 0;
    c->aabb_scale = 0;
    c->bounded = 0;
    c->holdout_every = 8;
    c->ndc_opt = -1;
    if (!strcmp(c->arch, "ngp")) {
        c->rays_per_batch = 4096; /* first batch; later batches adapt to target_samples */
        c->lr = 1e-2;
        c->lr_final = 1e-3;
        c->lr_hold = 0.5;
        c->adam_b2 = 0.99;
        c->adam_eps = 1e-15;
        c->weight_decay = 1e-6;
        c->background = NRF_BG_RANDOM;
        c->chunk = 65536;
    }
}

static const char *bg_names[] = {"white", "black", "random"};

char *nrf_config_to_json(const nrf_config *c) {
    cJSON *o = cJSON_CreateObject();
    cJSON_AddStringToObject(o, "arch", c->arch);
    cJSON_AddNumberToObject(o, "steps", (double)c->steps);
    cJSON_AddNumberToObject(o, "time", c->time_budget);
    cJSON_AddNumberToObject(o, "rays_per_batch", c->rays_per_batch);
    cJSON_AddNumberToObject(o, "n_coarse", c->n_coarse);
    cJSON_AddNumberToObject(o, "n_fine", c->n_fine);
    cJSON_AddNumberToObject(o, "lr", c->lr);
    cJSON_AddNumberToObject(o, "lr_final", c->lr_final);
    cJSON_AddNumberToObject(o, "lr_hold", c->lr_hold);
    cJSON_AddNumberToObject(o, "adam_b1", c->adam_b1);
    cJSON_AddNumberToObject(o, "adam_b2", c->adam_b2);
    cJSON_AddNumberToObject(o, "adam_eps", c->adam_eps);
    cJSON_AddNumberToObject(o, "seed", (double)c->seed);
    cJSON_AddNumberToObject(o, "threads", c->threads);
    cJSON_AddStringToObject(o, "background", bg_names[c->background]);
    cJSON_AddNumberToObject(o, "downscale", c->downscale);
    cJSON_AddNumberToObject(o, "near", c->near);
    cJSON_AddNumberToObject(o, "far", c->far);
    cJSON_AddNumberToObject(o, "chunk", c->chunk);
    cJSON_AddNumberToObject(o, "contract", c->contract);
    cJSON_AddNumberToObject(o, "cone", c->cone);
    cJSON_AddNumberToObject(o, "no_compact", c->no_compact);
    cJSON_AddNumberToObject(o, "ndc", c->ndc);
    cJSON_AddNumberToObject(o, "ndc_w", c->ndc_w);
    cJSON_AddNumberToObject(o, "ndc_h", c->ndc_h);
    cJSON_AddNumberToObject(o, "ndc_f", c->ndc_f);
    cJSON_AddNumberToObject(o, "ndc_opt", c->ndc_opt);
    cJSON_AddStringToObject(o, "format", c->format);
    cJSON_AddStringToObject(o, "center", c->center);
    cJSON_AddNumberToObject(o, "scene_scale", c->scene_scale);
    cJSON_AddNumberToObject(o, "aabb_scale", c->aabb_scale);
    cJSON_AddNumberToObject(o, "bounded", c->bounded);
    cJSON_AddNumberToObject(o, "holdout_every", c->holdout_every);
    cJSON_AddNumberToObject(o, "width", c->width);
    cJSON_AddNumberToObject(o, "depth", c->depth);
    cJSON_AddNumberToObject(o, "freq_xyz", c->freq_xyz);
    cJSON_AddNumberToObject(o, "freq_dir", c->freq_dir);
    cJSON_AddNumberToObject(o, "levels", c->levels);
    cJSON_AddNumberToObject(o, "feat", c->feat);
    cJSON_AddNumberToObject(o, "log2_table", c->log2_table);
    cJSON_AddNumberToObject(o, "base_res", c->base_res);
    cJSON_AddNumberToObject(o, "finest_res", c->finest_res);
    cJSON_AddNumberToObject(o, "hidden", c->hidden);
    cJSON_AddNumberToObject(o, "grid_res", c->grid_res);
    cJSON_AddNumberToObject(o, "target_samples", c->target_samples);
    cJSON_AddNumberToObject(o, "weight_decay", c->weight_decay);
    cJSON_AddNumberToObject(o, "grid_interval", c->grid_interval);
    char *s = cJSON_PrintUnformatted(o);
    cJSON_Delete(o);
    return s;
}

nrf_status nrf_config_from_json(nrf_config *c, const char *json) {
    cJSON *o = cJSON_Parse(json);
    if (!cJSON_IsObject(o)) {
        cJSON_Delete(o);
        return nrf_fail(NRF_ERR_FORMAT, "config is not a JSON object");
    }
    cJSON *a = cJSON_GetObjectItemCaseSensitive(o, "arch");
    nrf_config_default(c, cJSON_IsString(a) ? a->valuestring : "vanilla");
/* A number outside the field's type (1e300 for an int, 1e999 = inf for anything) is an error,
 * not an undefined conversion. */
// clang-format off
#define NUM_MAX(x) _Generic((x), int: (double)INT_MAX, int64_t: 9.2e18, uint64_t: 1.8e19, \
                                 float: (double)FLT_MAX, double: DBL_MAX)
#define NUM_MIN(x) _Generic((x), uint64_t: 0.0, default: -NUM_MAX(x))
// clang-format on
#define GETN(key, field, type)                                                                     \
    do {                                                                                           \
        cJSON *v_ = cJSON_GetObjectItemCaseSensitive(o, key);                                      \
        if (cJSON_IsNumber(v_)) {                                                                  \
            double d_ = v_->valuedouble;                                                           \
            if (!(d_ >= NUM_MIN(c->field) && d_ <= NUM_MAX(c->field))) {                           \
                cJSON_Delete(o);                                                                   \
                return nrf_fail(NRF_ERR_FORMAT, "config.json: \"%s\" = %g is out of range", key,   \
                                d_);                                                               \
            }                                                                                      \
            c->field = (type)d_;                                                                   \
        }                                                                                          \
    } while (0)
    GETN("steps", steps, int64_t);
    GETN("time", time_budget, double);
    GETN("rays_per_batch", rays_per_batch, int);
    GETN("n_coarse", n_coarse, int);
    GETN("n_fine", n_fine, int);
    GETN("lr", lr, double);
    GETN("lr_final", lr_final, double);
    GETN("lr_hold", lr_hold, double);
    GETN("adam_b1", adam_b1, double);
    GETN("adam_b2", adam_b2, double);
    GETN("adam_eps", adam_eps, double);
    GETN("seed", seed, uint64_t);
    GETN("threads", threads, int);
    GETN("downscale", downscale, int);
    GETN("near", near, float);
    GETN("far", far, float);
    GETN("chunk", chunk, int);
    GETN("contract", contract, int);
    GETN("cone", cone, double);
    GETN("no_compact", no_compact, int);
    GETN("ndc", ndc, int);
    GETN("ndc_w", ndc_w, double);
    GETN("ndc_h", ndc_h, double);
    GETN("ndc_f", ndc_f, double);
    GETN("ndc_opt", ndc_opt, int);
    GETN("scene_scale", scene_scale, double);
    GETN("aabb_scale", aabb_scale, double);
    GETN("bounded", bounded, int);
    GETN("holdout_every", holdout_every, int);
#define GETS(key, field)                                                                           \
    do {                                                                                           \
        cJSON *v_ = cJSON_GetObjectItemCaseSensitive(o, key);                                      \
        if (cJSON_IsString(v_) && strlen(v_->valuestring) < sizeof c->field)                       \
            snprintf(c->field, sizeof c->field, "%s", v_->valuestring);                            \
    } while (0)
    GETS("format", format);
    GETS("center", center);
#undef GETS
    GETN("width", width, int);
    GETN("depth", depth, int);
    GETN("freq_xyz", freq_xyz, int);
    GETN("freq_dir", freq_dir, int);
    GETN("levels", levels, int);
    GETN("feat", feat, int);
    GETN("log2_table", log2_table, int);
    GETN("base_res", base_res, int);
    GETN("finest_res", finest_res, int);
    GETN("hidden", hidden, int);
    GETN("grid_res", grid_res, int);
    GETN("target_samples", target_samples, int);
    GETN("weight_decay", weight_decay, double);
    GETN("grid_interval", grid_interval, int);
#undef GETN
    cJSON *b = cJSON_GetObjectItemCaseSensitive(o, "background");
    if (cJSON_IsString(b)) nrf_parse_background(b->valuestring, &c->background);
    cJSON_Delete(o);
    return NRF_OK;
}

void nrf_model_free(nrf_model *m) {
    nrf_hier_free(&m->hier);
    nrf_march_free(&m->march);
    nrf_free(m->ray_scratch);
    nrf_free(m->ray_ids);
    nrf_free(m->ray_map);
    nrf_field_destroy(m->coarse);
    nrf_field_destroy(m->fine);
    nrf_free(m->block);
    memset(m, 0, sizeof *m);
}

static nrf_status alloc_params(nrf_model *m, int with_optimizer) {
    size_t copies = with_optimizer ? 4 : 1;
    m->block = nrf_alloc(sizeof(float) * m->n_params * copies);
    if (!m->block) return NRF_ERR_NOMEM;
    m->params = m->block;
    if (with_optimizer) {
        m->grads = m->block + m->n_params;
        m->adam_m = m->block + 2 * m->n_params;
        m->adam_v = m->block + 3 * m->n_params;
    }
    return NRF_OK;
}

/* Step of the occupancy-grid march: sqrt(3)/1024 of the aabb's largest side. */
static float march_step(const float aabb[6]) {
    float s = 0;
    for (int k = 0; k < 3; k++)
        if (aabb[k + 3] - aabb[k] > s) s = aabb[k + 3] - aabb[k];
    return s * 1.7320508f / 1024.0f;
}

nrf_status nrf_model_create(nrf_model *m, const nrf_config *cfg, float near, float far,
                            int max_rays, int with_optimizer) {
    memset(m, 0, sizeof *m);
    m->cfg = *cfg;
    if (!(near > 0) || !(far > near))
        return nrf_fail(NRF_ERR_ARG, "bad ray range near %g far %g", near, far);
    m->near = near;
    m->far = far;
    m->max_rays = max_rays;
    if (!strcmp(cfg->arch, "ngp")) {
        m->is_ngp = 1;
        /* the aabb must be known (set by the caller into cfg-independent m->aabb later);
         * Blender scenes: [-1.5, 1.5]^3 */
        return NRF_OK;
    }
    if (strcmp(cfg->arch, "vanilla") != 0)
        return nrf_fail(NRF_ERR_ARG, "unknown model architecture '%s'", cfg->arch);
    m->coarse = nrf_vanilla_create(cfg->width, cfg->depth, cfg->freq_xyz, cfg->freq_dir);
    if (!m->coarse) return NRF_ERR_ARG;
    if (cfg->n_fine > 0) {
        m->fine = nrf_vanilla_create(cfg->width, cfg->depth, cfg->freq_xyz, cfg->freq_dir);
        if (!m->fine) {
            nrf_model_free(m);
            return NRF_ERR_ARG;
        }
    }
    m->off_coarse = 0;
    m->off_fine = nrf_pad_floats(m->coarse->n_params);
    m->n_params = m->off_fine + (m->fine ? nrf_pad_floats(m->fine->n_params) : 0);
    m->ray_scratch = nrf_alloc(sizeof(float) * 9 * (size_t)max_rays);
    m->ray_ids = nrf_alloc(sizeof(uint64_t) * (size_t)max_rays);
    if (alloc_params(m, with_optimizer) != NRF_OK || !m->ray_scratch || !m->ray_ids) {
        nrf_model_free(m);
        return NRF_ERR_NOMEM;
    }
    nrf_status s = nrf_hier_init(&m->hier, m->coarse, m->fine, cfg->n_coarse, cfg->n_fine, max_rays,
                                 near, far);
    if (s != NRF_OK) {
        nrf_model_free(m);
        return s;
    }
    return NRF_OK;
}

nrf_status nrf_model_create_ngp(nrf_model *m, const nrf_config *cfg, float near, float far,
                                const float aabb[6], int max_rays, int max_samples,
                                int with_optimizer) {
    NRF_TRY(nrf_model_create(m, cfg, near, far, max_rays, with_optimizer));
    if (!m->is_ngp) return nrf_fail(NRF_ERR_ARG, "not an ngp config");
    memcpy(m->aabb, aabb, sizeof m->aabb);
    nrf_ngp_shape sh = {cfg->levels, cfg->feat, cfg->log2_table,   cfg->base_res, cfg->finest_res,
                        cfg->hidden, {0},       cfg->contract != 0};
    memcpy(sh.aabb, aabb, sizeof sh.aabb);
    m->coarse = nrf_ngp_create(&sh);
    if (!m->coarse) {
        nrf_model_free(m);
        return NRF_ERR_ARG;
    }
    m->grid_params = nrf_ngp_grid_params(m->coarse);
    m->n_params = m->coarse->n_params;
    if (alloc_params(m, with_optimizer) != NRF_OK) {
        nrf_model_free(m);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu parameters", m->n_params);
    }
    nrf_status s =
        nrf_march_init(&m->march, m->coarse, aabb, cfg->grid_res, cfg->contract != 0, near, far,
                       march_step(aabb), (float)cfg->cone, max_rays, max_samples);
    if (s == NRF_OK) m->march.compact = !cfg->no_compact;
    if (s != NRF_OK) {
        nrf_model_free(m);
        return s;
    }
    m->rays_next = cfg->rays_per_batch < max_rays ? cfg->rays_per_batch : max_rays;
    return NRF_OK;
}

int nrf_model_max_batch_rays(const nrf_model *m) {
    return m->max_rays;
}

typedef struct {
    nrf_model *m;
} density_ctx;

static void density_cb(void *ctx, int n, const float *xyz, float *sigma) {
    nrf_model *m = ((density_ctx *)ctx)->m;
    nrf_field *f = m->coarse;
    if (f->ops->density) f->ops->density(f, m->params, n, xyz, sigma);
}

nrf_status nrf_model_update_grid(nrf_model *m, int64_t step, uint64_t seed) {
    if (!m->is_ngp) return NRF_OK;
    int every = m->cfg.grid_interval > 0 ? m->cfg.grid_interval : 16;
    if (step % every) return NRF_OK;
    nrf_rng rng;
    nrf_rng_init(&rng, seed, 0x6a1dull + (uint64_t)step);
    density_ctx ctx = {m};
    size_t cells = (size_t)m->march.grid.res * m->march.grid.res * m->march.grid.res;
    int all = step < 256;
    int batch = m->march.max_samples < (1 << 18) ? m->march.max_samples : (1 << 18);
    float max_thr = 0.01f / m->march.dt;
    return nrf_occgrid_update(&m->march.grid, density_cb, &ctx, all, (int)(cells / 4),
                              (int)(cells / 4), 0.95f, max_thr, batch, &rng);
}

void nrf_model_init_params(nrf_model *m, uint64_t seed) {
    nrf_rng rng;
    nrf_rng_init(&rng, seed, 1);
    m->coarse->ops->init_params(m->coarse, m->params + m->off_coarse, &rng);
    if (m->is_ngp) return;
    if (m->fine) m->fine->ops->init_params(m->fine, m->params + m->off_fine, &rng);
}

void nrf_model_map_rays(const nrf_model *m, int n, float *o, float *d) {
    if (!m->cfg.ndc) return;
    float w = (float)m->cfg.ndc_w, h = (float)m->cfg.ndc_h, f = (float)m->cfg.ndc_f, tf;
#pragma omp parallel for schedule(static) private(tf) if (n > 4096)
    for (int i = 0; i < n; i++)
        nrf_ndc_ray(w, h, f, 1.0f, o + 3 * (size_t)i, d + 3 * (size_t)i, &tf);
}

nrf_status nrf_model_render(nrf_model *m, int n, const float *o, const float *d, const float bg[3],
                            float *rgb, float *depth, float *opacity) {
    /* n rays -> rgb [n][3], depth [n], opacity [n], in chunks of max_rays */
    if (m->cfg.ndc) {
        size_t need = 6 * (size_t)n;
        if (m->ray_map_cap < need) {
            nrf_free(m->ray_map);
            m->ray_map = nrf_alloc(sizeof(float) * need);
            m->ray_map_cap = m->ray_map ? need : 0;
            if (!m->ray_map) return nrf_fail(NRF_ERR_NOMEM, "out of memory for %d rays", n);
        }
        float *o2 = m->ray_map, *d2 = m->ray_map + 3 * (size_t)n;
        memcpy(o2, o, sizeof(float) * 3 * (size_t)n);
        memcpy(d2, d, sizeof(float) * 3 * (size_t)n);
        nrf_model_map_rays(m, n, o2, d2);
        o = o2, d = d2;
    }
    if (m->is_ngp) {
        for (int r0 = 0; r0 < n; r0 += m->max_rays) {
            int cnt = n - r0 < m->max_rays ? n - r0 : m->max_rays;
            NRF_TRY(nrf_march_render(&m->march, m->params, cnt, o + 3 * (size_t)r0,
                                     d + 3 * (size_t)r0, bg, rgb + 3 * (size_t)r0,
                                     depth ? depth + r0 : m->march.depth,
                                     opacity ? opacity + r0 : NULL));
        }
        return NRF_OK;
    }
    int R = m->max_rays;
    float *bgs = m->ray_scratch + 6 * (size_t)R;
    for (int i = 0; i < R; i++) memcpy(bgs + 3 * i, bg, sizeof(float) * 3);
    for (int r0 = 0; r0 < n; r0 += R) {
        int cnt = n - r0 < R ? n - r0 : R;
        nrf_hier_forward(&m->hier, m->params + m->off_coarse, m->params + m->off_fine, cnt,
                         o + 3 * (size_t)r0, d + 3 * (size_t)r0, bgs, 0, 0, NULL);
        memcpy(rgb + 3 * (size_t)r0, m->hier.rgb_f, sizeof(float) * 3 * (size_t)cnt);
        if (depth) memcpy(depth + r0, m->hier.depth, sizeof(float) * (size_t)cnt);
        if (opacity) memcpy(opacity + r0, m->hier.opacity, sizeof(float) * (size_t)cnt);
    }
    return NRF_OK;
}

nrf_status nrf_model_save(const nrf_model *m, const char *path) {
    for (size_t i = 0; i < m->n_params; i++)
        if (!isfinite(m->params[i]))
            return nrf_fail(NRF_ERR_STATE,
                            "%s: not written: parameter %zu is not finite (the previous file, if "
                            "any, is kept)",
                            path, i);
    nrf_mf_writer *w = nrf_mf_writer_new();
    if (!w) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    char *cfg = nrf_config_to_json(&m->cfg);
    nrf_status s = NRF_OK;
    double aabb[6],
        views[5] = {m->views.w, m->views.h, m->views.focal, m->views.radius, m->views.elevation};
    for (int i = 0; i < 6; i++) aabb[i] = m->aabb[i];
    if (s == NRF_OK) s = nrf_mf_set_str(w, "field.arch", m->cfg.arch);
    if (s == NRF_OK) s = nrf_mf_set_str(w, "config.json", cfg ? cfg : "{}");
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "train.step", m->step);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "train.rays_next", m->rays_next);
    if (s == NRF_OK) s = nrf_mf_set_f64(w, "train.elapsed", m->train_elapsed);
    if (s == NRF_OK && m->data_dir[0]) s = nrf_mf_set_str(w, "train.data", m->data_dir);
    if (s == NRF_OK) s = nrf_mf_set_f64(w, "scene.near", m->near);
    if (s == NRF_OK) s = nrf_mf_set_f64(w, "scene.far", m->far);
    if (s == NRF_OK) s = nrf_mf_set_f64s(w, "scene.aabb", aabb, 6);
    if (s == NRF_OK) s = nrf_mf_set_f64s(w, "scene.views", views, 5);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "field.width", m->cfg.width);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "field.depth", m->cfg.depth);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "field.freq_xyz", m->cfg.freq_xyz);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "field.freq_dir", m->cfg.freq_dir);
    free(cfg);
    int64_t nc = (int64_t)m->coarse->n_params;
    if (s == NRF_OK && m->is_ngp) {
        int64_t gr = m->march.grid.res, shape[3] = {gr, gr, gr};
        s = nrf_mf_set_i64(w, "field.grid_params", (int64_t)m->grid_params);
        if (s == NRF_OK) s = nrf_mf_set_f64(w, "occ.threshold", m->march.grid.threshold);
        if (s == NRF_OK)
            s = nrf_mf_add_tensor(w, "occ.density", NRF_DTYPE_F32, 3, shape, m->march.grid.density);
    }
    if (s == NRF_OK)
        s = nrf_mf_add_tensor(w, "coarse.params", NRF_DTYPE_F32, 1, &nc, m->params + m->off_coarse);
    if (s == NRF_OK && m->fine) {
        int64_t nf = (int64_t)m->fine->n_params;
        s = nrf_mf_add_tensor(w, "fine.params", NRF_DTYPE_F32, 1, &nf, m->params + m->off_fine);
    }
    if (s == NRF_OK && m->adam_m) {
        int64_t n = (int64_t)m->n_params;
        s = nrf_mf_add_tensor(w, "optim.adam_m", NRF_DTYPE_F32, 1, &n, m->adam_m);
        if (s == NRF_OK) s = nrf_mf_add_tensor(w, "optim.adam_v", NRF_DTYPE_F32, 1, &n, m->adam_v);
    }
    if (s == NRF_OK) s = nrf_mf_write(w, path);
    nrf_mf_writer_free(w);
    return s;
}

/* Element count of a tensor in the file, or -1 when absent. */
static int64_t tensor_count(const nrf_mf *r, const char *name) {
    for (int i = 0, n = nrf_mf_tensor_count(r); i < n; i++) {
        const char *tn;
        nrf_dtype dt;
        int nd;
        int64_t sh[4];
        nrf_mf_tensor_at(r, i, &tn, &dt, &nd, sh);
        if (strcmp(tn, name) != 0) continue;
        int64_t c = 1;
        for (int k = 0; k < nd; k++) c *= sh[k];
        return c;
    }
    return -1;
}

static nrf_status expect_count(const nrf_mf *r, const char *name, size_t want) {
    int64_t have = tensor_count(r, name);
    if (have < 0) return nrf_fail(NRF_ERR_FORMAT, "tensor '%s' missing", name);
    if ((uint64_t)have != (uint64_t)want)
        return nrf_fail(NRF_ERR_FORMAT,
                        "tensor '%s' has %lld values, the model shape in config.json needs %zu",
                        name, (long long)have, want);
    return NRF_OK;
}

static nrf_status check_tensor_sizes(const nrf_mf *r, const nrf_config *cfg, int is_ngp) {
    nrf_field *probe;
    if (is_ngp) {
        nrf_ngp_shape sh = {cfg->levels,     cfg->feat,   cfg->log2_table,       cfg->base_res,
                            cfg->finest_res, cfg->hidden, {-1, -1, -1, 1, 1, 1}, 0};
        probe = nrf_ngp_create(&sh);
    } else {
        probe = nrf_vanilla_create(cfg->width, cfg->depth, cfg->freq_xyz, cfg->freq_dir);
    }
    if (!probe) return NRF_ERR_FORMAT;
    size_t n = probe->n_params;
    nrf_field_destroy(probe);
    NRF_TRY(expect_count(r, "coarse.params", n));
    if (!is_ngp && cfg->n_fine > 0) NRF_TRY(expect_count(r, "fine.params", n));
    if (is_ngp) {
        if (cfg->grid_res < 8 || cfg->grid_res > 512 || cfg->grid_res % 8)
            return nrf_fail(NRF_ERR_FORMAT, "grid_res %d not a multiple of 8 in [8, 512]",
                            cfg->grid_res);
        size_t g = (size_t)cfg->grid_res * cfg->grid_res * cfg->grid_res;
        NRF_TRY(expect_count(r, "occ.density", g));
    }
    return NRF_OK;
}

nrf_status nrf_model_load(nrf_model *m, const char *path, int max_rays, int with_optimizer) {
    memset(m, 0, sizeof *m);
    nrf_mf *r = NULL;
    NRF_TRY(nrf_mf_open(&r, path));
    const char *cfg_json = NULL, *arch = NULL;
    double near = 0, far = 0;
    nrf_config cfg;
    nrf_status s = nrf_mf_get_str(r, "field.arch", &arch);
    if (s == NRF_OK) s = nrf_mf_get_str(r, "config.json", &cfg_json);
    if (s == NRF_OK) s = nrf_config_from_json(&cfg, cfg_json);
    if (s == NRF_OK) s = nrf_mf_get_f64(r, "scene.near", &near);
    if (s == NRF_OK) s = nrf_mf_get_f64(r, "scene.far", &far);
    if (s != NRF_OK) {
        nrf_mf_close(r);
        return nrf_fail_prefix(s, "%s", path);
    }
    int is_ngp = !strcmp(arch, "ngp");
    if (strcmp(arch, cfg.arch) != 0 || (strcmp(arch, "vanilla") != 0 && !is_ngp)) {
        /* arch lives in the file's buffer: the message is made before it is closed */
        nrf_fail(NRF_ERR_FORMAT, "%s: unknown model architecture '%.64s'", path, arch);
        nrf_mf_close(r);
        return NRF_ERR_FORMAT;
    }
    if (!is_ngp &&
        (cfg.n_coarse < 2 || cfg.n_coarse > 4096 || cfg.n_fine < 0 || cfg.n_fine > 4096 ||
         cfg.width < 2 || cfg.width > 4096 || cfg.depth < 1 || cfg.depth > 16)) {
        nrf_mf_close(r);
        return nrf_fail(NRF_ERR_FORMAT, "%s: model shape out of range", path);
    }
    if (is_ngp && with_optimizer && (cfg.target_samples < 1024 || cfg.target_samples > (1 << 22))) {
        nrf_mf_close(r);
        return nrf_fail(NRF_ERR_FORMAT, "%s: target_samples %d out of range", path,
                        cfg.target_samples);
    }
    /* The shape in config.json decides how much is allocated: the parameter and grid tensors
     * the file holds must match it before anything large is (a hostile 400-byte file could
     * otherwise ask for a 2^26-entry, 32-level table). */
    s = check_tensor_sizes(r, &cfg, is_ngp);
    if (s != NRF_OK) {
        nrf_mf_close(r);
        return nrf_fail_prefix(s, "%s", path);
    }
    if (is_ngp) {
        const double *ab;
        int nab;
        float aabb[6];
        s = nrf_mf_get_f64s(r, "scene.aabb", &ab, &nab);
        if (s == NRF_OK && nab != 6) s = nrf_fail(NRF_ERR_FORMAT, "scene.aabb has %d values", nab);
        if (s == NRF_OK)
            for (int i = 0; i < 6; i++) aabb[i] = (float)ab[i];
        /* inference renders whole views at once: rays = pixels of a view, samples in rounds */
        if (s == NRF_OK)
            s = nrf_model_create_ngp(
                m, &cfg, (float)near, (float)far, aabb, max_rays > (1 << 16) ? max_rays : (1 << 16),
                with_optimizer ? 2 * cfg.target_samples : 1 << 18, with_optimizer);
        if (s == NRF_OK) {
            const void *dd;
            int nd;
            int64_t sh[4], gr = m->march.grid.res;
            s = nrf_mf_tensor(r, "occ.density", NRF_DTYPE_F32, gr * gr * gr, &dd, &nd, sh);
            double thr = 0;
            if (s == NRF_OK) s = nrf_mf_get_f64(r, "occ.threshold", &thr);
            if (s == NRF_OK) {
                memcpy(m->march.grid.density, dd, sizeof(float) * (size_t)(gr * gr * gr));
                nrf_occgrid_rebuild_bits(&m->march.grid, (float)thr);
            } else {
                nrf_model_free(m);
            }
        }
    } else {
        s = nrf_model_create(m, &cfg, (float)near, (float)far,
                             max_rays > 0 ? max_rays : (cfg.chunk > 0 ? cfg.chunk : 256),
                             with_optimizer);
    }
    if (s != NRF_OK) {
        nrf_mf_close(r);
        return nrf_fail_prefix(s, "%s", path);
    }
    const void *data;
    int ndim;
    int64_t shape[4];
    s = nrf_mf_tensor(r, "coarse.params", NRF_DTYPE_F32, (int64_t)m->coarse->n_params, &data, &ndim,
                      shape);
    if (s == NRF_OK) memcpy(m->params + m->off_coarse, data, sizeof(float) * m->coarse->n_params);
    if (s == NRF_OK && m->fine) {
        s = nrf_mf_tensor(r, "fine.params", NRF_DTYPE_F32, (int64_t)m->fine->n_params, &data, &ndim,
                          shape);
        if (s == NRF_OK) memcpy(m->params + m->off_fine, data, sizeof(float) * m->fine->n_params);
    }
    if (s == NRF_OK && with_optimizer && nrf_mf_has_tensor(r, "optim.adam_m")) {
        s = nrf_mf_tensor(r, "optim.adam_m", NRF_DTYPE_F32, (int64_t)m->n_params, &data, &ndim,
                          shape);
        if (s == NRF_OK) memcpy(m->adam_m, data, sizeof(float) * m->n_params);
        if (s == NRF_OK)
            s = nrf_mf_tensor(r, "optim.adam_v", NRF_DTYPE_F32, (int64_t)m->n_params, &data, &ndim,
                              shape);
        if (s == NRF_OK) memcpy(m->adam_v, data, sizeof(float) * m->n_params);
    }
    int64_t step = 0;
    if (s == NRF_OK && nrf_mf_get_i64(r, "train.step", &step) == NRF_OK) m->step = step;
    int64_t rn = 0;
    if (s == NRF_OK && nrf_mf_get_i64(r, "train.rays_next", &rn) == NRF_OK && rn >= 1 &&
        rn <= m->max_rays)
        m->rays_next = (int)rn;
    double te = 0;
    if (s == NRF_OK && nrf_mf_get_f64(r, "train.elapsed", &te) == NRF_OK && isfinite(te) && te >= 0)
        m->train_elapsed = te;
    const char *dd = NULL;
    if (s == NRF_OK && nrf_mf_get_str(r, "train.data", &dd) == NRF_OK && dd &&
        strlen(dd) < sizeof m->data_dir)
        snprintf(m->data_dir, sizeof m->data_dir, "%s", dd);
    const double *v;
    int nv;
    if (s == NRF_OK && nrf_mf_get_f64s(r, "scene.aabb", &v, &nv) == NRF_OK && nv == 6) {
        for (int i = 0; i < 3; i++)
            if (!(fabs(v[i]) < 1e30 && fabs(v[i + 3]) < 1e30 && v[i] <= v[i + 3]))
                s = nrf_fail(NRF_ERR_FORMAT, "%s: \"scene.aabb\" is not a box (min <= max, finite)",
                             path);
        for (int i = 0; s == NRF_OK && i < 6; i++) m->aabb[i] = (float)v[i];
    }
    if (s == NRF_OK && nrf_mf_get_f64s(r, "scene.views", &v, &nv) == NRF_OK && nv == 5) {
        if (!(v[0] >= 0 && v[0] <= nrf_limit.image_side && v[1] >= 0 &&
              v[1] <= nrf_limit.image_side && fabs(v[2]) < 1e30 && fabs(v[3]) < 1e30 &&
              fabs(v[4]) < 1e30)) {
            s = nrf_fail(NRF_ERR_FORMAT, "%s: \"scene.views\" out of range (size %g x %g)", path,
                         v[0], v[1]);
        } else {
            m->views.w = (int)v[0];
            m->views.h = (int)v[1];
            m->views.focal = (float)v[2];
            m->views.radius = (float)v[3];
            m->views.elevation = (float)v[4];
        }
    }
    nrf_mf_close(r);
    if (s != NRF_OK) {
        nrf_model_free(m);
        return s;
    }
    for (size_t i = 0; i < m->n_params; i++)
        if (!isfinite(m->params[i])) {
            nrf_model_free(m);
            return nrf_fail(NRF_ERR_FORMAT, "%s: parameters contain non-finite values", path);
        }
    return NRF_OK;
}
