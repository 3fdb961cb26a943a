#include "model/model.h"

#include "core/limits.h"
#include "core/mem.h"
#include "io/nrf.h"
#include "scene/frame.h"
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
    c->grid_update_div = 4;
    c->prop_levels = 2;
    c->prop_samples[0] = 256;
    c->prop_samples[1] = 96;
    c->nerf_samples = 48;
    c->prop_hash_levels = 5;
    c->prop_log2_table = 17;
    c->prop_res[0] = 128;
    c->prop_res[1] = 256;
    c->prop_hidden = 16;
    c->distortion = 0;
    c->occlusion = 0;
    c->occlusion_range = 0;
    c->march_div = 1024;
    c->grid_decay = 0.95;
    c->sparse_depth = 0;
    c->error_map = 0;
    c->interlevel = 1.0;
    c->anneal_steps = 1000;
    c->contract = 0;
    c->cone = 0;
    snprintf(c->format, sizeof c->format, "auto");
    snprintf(c->center, sizeof c->center, "auto");
    c->scene_scale = 0;
    c->aabb_scale = 0;
    c->bounded = 0;
    c->holdout_every = 8;
    c->ndc_opt = -1;
    c->optimize_cameras = 0;
    /* on lego with every training pose 2 degrees and 0.06 off, 300 s: the rotation error left
     * 0.249 degrees with these, 0.348 with 6e-4 and 0.3, 0.83 with 6e-4 and no coarse-to-fine
     * (BENCHMARKS.md) */
    c->camera_lr = 1.5e-3;
    c->camera_warmup = 100;
    c->camera_barf = 0.5;
    const nrf_model_ops *ops = nrf_model_arch(c->arch);
    if (ops) ops->config_default(c);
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
    cJSON_AddNumberToObject(o, "appearance", c->appearance);
    cJSON_AddNumberToObject(o, "bakeable", c->bakeable);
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
    cJSON_AddNumberToObject(o, "grid_update_div", c->grid_update_div);
    cJSON_AddNumberToObject(o, "prop_levels", c->prop_levels);
    cJSON_AddNumberToObject(o, "prop_samples0", c->prop_samples[0]);
    cJSON_AddNumberToObject(o, "prop_samples1", c->prop_samples[1]);
    cJSON_AddNumberToObject(o, "nerf_samples", c->nerf_samples);
    cJSON_AddNumberToObject(o, "prop_hash_levels", c->prop_hash_levels);
    cJSON_AddNumberToObject(o, "prop_log2_table", c->prop_log2_table);
    cJSON_AddNumberToObject(o, "prop_res0", c->prop_res[0]);
    cJSON_AddNumberToObject(o, "prop_res1", c->prop_res[1]);
    cJSON_AddNumberToObject(o, "prop_hidden", c->prop_hidden);
    cJSON_AddNumberToObject(o, "distortion", c->distortion);
    cJSON_AddNumberToObject(o, "occlusion", c->occlusion);
    cJSON_AddNumberToObject(o, "march_div", c->march_div);
    cJSON_AddNumberToObject(o, "grid_decay", c->grid_decay);
    cJSON_AddNumberToObject(o, "occlusion_range", c->occlusion_range);
    cJSON_AddNumberToObject(o, "sparse_depth", c->sparse_depth);
    if (c->error_map > 0) cJSON_AddNumberToObject(o, "error_map", c->error_map);
    cJSON_AddNumberToObject(o, "interlevel", c->interlevel);
    cJSON_AddNumberToObject(o, "anneal_steps", c->anneal_steps);
    if (c->optimize_cameras) { /* absent: off (files written before camera refinement) */
        cJSON_AddNumberToObject(o, "optimize_cameras", c->optimize_cameras);
        cJSON_AddNumberToObject(o, "camera_lr", c->camera_lr);
        cJSON_AddNumberToObject(o, "camera_warmup", c->camera_warmup);
        cJSON_AddNumberToObject(o, "camera_barf", c->camera_barf);
    }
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
    GETN("appearance", appearance, int);
    GETN("bakeable", bakeable, int);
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
    GETN("grid_update_div", grid_update_div, int);
    GETN("prop_levels", prop_levels, int);
    GETN("prop_samples0", prop_samples[0], int);
    GETN("prop_samples1", prop_samples[1], int);
    GETN("nerf_samples", nerf_samples, int);
    GETN("prop_hash_levels", prop_hash_levels, int);
    GETN("prop_log2_table", prop_log2_table, int);
    GETN("prop_res0", prop_res[0], int);
    GETN("prop_res1", prop_res[1], int);
    GETN("prop_hidden", prop_hidden, int);
    GETN("distortion", distortion, double);
    GETN("occlusion", occlusion, double);
    GETN("march_div", march_div, int);
    GETN("grid_decay", grid_decay, double);
    GETN("occlusion_range", occlusion_range, double);
    GETN("sparse_depth", sparse_depth, double);
    GETN("error_map", error_map, double);
    GETN("interlevel", interlevel, double);
    GETN("anneal_steps", anneal_steps, int);
    GETN("optimize_cameras", optimize_cameras, int);
    GETN("camera_lr", camera_lr, double);
    GETN("camera_warmup", camera_warmup, int);
    GETN("camera_barf", camera_barf, double);
#undef GETN
    cJSON *b = cJSON_GetObjectItemCaseSensitive(o, "background");
    if (cJSON_IsString(b)) nrf_parse_background(b->valuestring, &c->background);
    cJSON_Delete(o);
    return NRF_OK;
}

void nrf_model_free(nrf_model *m) {
    if (m->ops && m->ops->destroy) m->ops->destroy(m);
    nrf_free(m->ray_map);
    nrf_free(m->block);
    free(m->train_cams);
    memset(m, 0, sizeof *m);
}

static nrf_status alloc_params(nrf_model *m, int with_optimizer) {
    size_t copies = with_optimizer ? 4 : 1;
    m->block = nrf_alloc(sizeof(float) * m->n_params * copies);
    if (!m->block) return nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu parameters", m->n_params);
    m->params = m->block;
    if (with_optimizer) {
        m->grads = m->block + m->n_params;
        m->adam_m = m->block + 2 * m->n_params;
        m->adam_v = m->block + 3 * m->n_params;
    }
    return NRF_OK;
}

nrf_model_geom nrf_model_geom_make(float near, float far, const float *aabb, int max_rays,
                                   int max_samples) {
    nrf_model_geom g;
    memset(&g, 0, sizeof g);
    g.near = near;
    g.far = far;
    if (aabb) memcpy(g.aabb, aabb, sizeof g.aabb);
    g.max_rays = max_rays;
    g.max_samples = max_samples;
    return g;
}

static nrf_status unknown_arch(const char *name) {
    return nrf_fail(NRF_ERR_ARG, "unknown model architecture '%.64s'", name);
}

nrf_status nrf_model_create(nrf_model *m, const nrf_config *cfg, const nrf_model_geom *g,
                            int with_optimizer) {
    memset(m, 0, sizeof *m);
    const nrf_model_ops *ops = nrf_model_arch(cfg->arch);
    if (!ops) return unknown_arch(cfg->arch);
    if (!(g->near > 0) || !(g->far > g->near))
        return nrf_fail(NRF_ERR_ARG, "bad ray range near %g far %g", g->near, g->far);
    m->cfg = *cfg;
    m->ops = ops;
    m->training = with_optimizer;
    m->near = g->near;
    m->far = g->far;
    memcpy(m->aabb, g->aabb, sizeof m->aabb);
    if (g->n_images < 0 || g->n_images > NRF_MAX_IMAGES)
        return nrf_fail(NRF_ERR_ARG, "%d training images: at most %d", g->n_images, NRF_MAX_IMAGES);
    m->n_images = g->n_images;
    if (cfg->optimize_cameras && g->n_images < 1)
        return nrf_fail(NRF_ERR_ARG, "camera refinement needs the number of training images");
    if (cfg->appearance != 0 && !ops->appearance)
        return nrf_fail(NRF_ERR_ARG,
                        "--appearance: the %s architecture has no appearance codes (use --field "
                        "ngp)",
                        ops->name);
    if (cfg->appearance < 0 || cfg->appearance > NRF_APPEARANCE_MAX_DIM)
        return nrf_fail(NRF_ERR_ARG, "appearance codes of %d floats: 0 to %d", cfg->appearance,
                        NRF_APPEARANCE_MAX_DIM);
    if (cfg->appearance > 0 && g->n_images < 1)
        return nrf_fail(NRF_ERR_ARG, "appearance codes need the number of training images");
    if (cfg->bakeable < 0 || cfg->bakeable > 1)
        return nrf_fail(NRF_ERR_ARG, "bakeable %d: 0 or 1", cfg->bakeable);
    nrf_status s = ops->create(m, g);
    const float *gp;
    if (s == NRF_OK && cfg->bakeable && !nrf_model_geometry_field(m, &gp)->diffuse_feat)
        s = nrf_fail(NRF_ERR_ARG,
                     "--bakeable: the %s architecture has no bake-friendly colour "
                     "head (use --field ngp)",
                     ops->name);
    if (s == NRF_OK) {
        /* per-image parameters after the architecture's: camera corrections */
        m->n_field_params = m->n_params;
        m->cam_off = m->n_params;
        if (cfg->optimize_cameras) m->n_params += 6 * (size_t)m->n_images;
    }
    if (s == NRF_OK) s = alloc_params(m, with_optimizer);
    if (s != NRF_OK) nrf_model_free(m);
    return s;
}

int nrf_model_batch_rays(const nrf_model *m) {
    return m->ops->batch_rays(m);
}

int nrf_model_max_batch_rays(const nrf_model *m) {
    return m->ops->max_batch_rays(m);
}

void nrf_model_stats_get(const nrf_model *m, nrf_model_stats *s) {
    memset(s, 0, sizeof *s);
    s->occupied = 1.0;
    if (m->ops->stats) m->ops->stats(m, s);
}

nrf_status nrf_model_update(nrf_model *m, int64_t step, uint64_t seed) {
    return m->ops->update ? m->ops->update(m, step, seed) : NRF_OK;
}

void nrf_model_init_params(nrf_model *m, uint64_t seed) {
    nrf_rng rng;
    nrf_rng_init(&rng, seed, 1);
    m->ops->init_params(m, &rng);
    for (size_t i = m->n_field_params; i < m->n_params; i++) m->params[i] = 0.0f;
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
    return m->ops->render(m, n, o, d, bg, rgb, depth, opacity);
}

/* ---- queries at points (mesh and point-cloud export) ---- */

nrf_field *nrf_model_geometry_field(const nrf_model *m, const float **params) {
    return m->ops->geometry(m, params);
}

nrf_appearance *nrf_model_appearance(const nrf_model *m) {
    return m->ops->appearance ? m->ops->appearance(m) : NULL;
}

static float clean_sigma(float s) {
    if (!(s >= 0.0f)) return 0.0f; /* NaN, negative */
    return s < 1e30f ? s : 1e30f;
}

nrf_status nrf_model_density(const nrf_model *m, int n, const float *xyz, float *sigma, int batch) {
    const float *P;
    nrf_field *f = nrf_model_geometry_field(m, &P);
    if (batch <= 0) batch = m->ops->query_batch;
    NRF_TRY(f->ops->reserve(f, batch));
    float *dir = NULL, *rgb = NULL;
    if (!f->ops->density) {
        dir = nrf_alloc(sizeof(float) * 3 * (size_t)batch);
        rgb = nrf_alloc(sizeof(float) * 3 * (size_t)batch);
        if (!dir || !rgb) {
            nrf_free(dir);
            nrf_free(rgb);
            return nrf_fail(NRF_ERR_NOMEM, "out of memory for a batch of %d samples", batch);
        }
        for (int i = 0; i < batch; i++) dir[3 * i] = dir[3 * i + 1] = 0, dir[3 * i + 2] = 1;
    }
    for (int i0 = 0; i0 < n; i0 += batch) {
        int cnt = n - i0 < batch ? n - i0 : batch;
        if (f->ops->density)
            f->ops->density(f, P, cnt, xyz + 3 * (size_t)i0, sigma + i0);
        else
            f->ops->forward(f, P, cnt, xyz + 3 * (size_t)i0, dir, sigma + i0, rgb);
        for (int i = i0; i < i0 + cnt; i++) sigma[i] = clean_sigma(sigma[i]);
    }
    nrf_free(dir);
    nrf_free(rgb);
    return NRF_OK;
}

nrf_status nrf_model_color(const nrf_model *m, int n, const float *xyz, const float *dir,
                           float *rgb, int batch) {
    const float *P;
    nrf_field *f = nrf_model_geometry_field(m, &P);
    if (batch <= 0) batch = m->ops->query_batch;
    NRF_TRY(f->ops->reserve(f, batch));
    float *sig = nrf_alloc(sizeof(float) * (size_t)batch);
    /* appearance codes: every point takes the render code (the mean of the training codes) */
    const nrf_appearance *app = nrf_model_appearance(m);
    int D = app && f->cond_dim == app->dim ? app->dim : 0;
    float *cond = D ? nrf_alloc(sizeof(float) * (size_t)batch * D) : NULL;
    if (!sig || (D && !cond)) {
        nrf_free(sig);
        nrf_free(cond);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for a batch of %d samples", batch);
    }
    nrf_field_aux aux;
    memset(&aux, 0, sizeof aux);
    if (D) {
        nrf_appearance_render_code(app, m->params, cond);
        for (int i = 1; i < batch; i++) memcpy(cond + (size_t)i * D, cond, sizeof(float) * D);
        aux.cond = cond;
    }
    for (int i0 = 0; i0 < n; i0 += batch) {
        int cnt = n - i0 < batch ? n - i0 : batch;
        f->aux = D ? &aux : NULL;
        f->ops->forward(f, P, cnt, xyz + 3 * (size_t)i0, dir + 3 * (size_t)i0, sig,
                        rgb + 3 * (size_t)i0);
        f->aux = NULL;
    }
    nrf_free(sig);
    nrf_free(cond);
    return NRF_OK;
}

const struct nrf_occgrid *nrf_model_occupancy(const nrf_model *m) {
    return m->ops->occupancy ? m->ops->occupancy(m) : NULL;
}

nrf_status nrf_model_diffuse(const nrf_model *m, int n, const float *xyz, float *sigma,
                             float *diffuse, float *feat, int batch) {
    const float *P;
    nrf_field *f = nrf_model_geometry_field(m, &P);
    if (!f->diffuse_feat)
        return nrf_fail(NRF_ERR_ARG, "the model has no view-independent colour (train --bakeable)");
    if (batch <= 0) batch = m->ops->query_batch;
    NRF_TRY(f->ops->reserve(f, batch));
    float *sig = nrf_alloc(sizeof(float) * (size_t)batch),
          *dir = nrf_alloc(sizeof(float) * 3 * (size_t)batch),
          *rgb = nrf_alloc(sizeof(float) * 3 * (size_t)batch);
    if (!sig || !dir || !rgb) {
        nrf_free(sig);
        nrf_free(dir);
        nrf_free(rgb);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for a batch of %d samples", batch);
    }
    for (int i = 0; i < batch; i++) dir[3 * i] = dir[3 * i + 1] = 0, dir[3 * i + 2] = 1;
    nrf_field_aux aux;
    memset(&aux, 0, sizeof aux);
    for (int i0 = 0; i0 < n; i0 += batch) {
        int cnt = n - i0 < batch ? n - i0 : batch;
        aux.diffuse = diffuse + 3 * (size_t)i0;
        aux.feat = feat ? feat + (size_t)f->diffuse_feat * i0 : NULL;
        f->aux = &aux;
        f->ops->forward(f, P, cnt, xyz + 3 * (size_t)i0, dir, sig, rgb);
        f->aux = NULL;
        for (int i = 0; sigma && i < cnt; i++) sigma[i0 + i] = clean_sigma(sig[i]);
    }
    nrf_free(sig);
    nrf_free(dir);
    nrf_free(rgb);
    return NRF_OK;
}

/* ---- training cameras ---- */

#define CAM_FLOATS 25 /* c2w[12], fx, fy, cx, cy, w, h, model, k[4], p[2] */

static void cam_pack(const nrf_camera *c, float *o) {
    memcpy(o, c->c2w, sizeof c->c2w);
    float v[13] = {c->fx,   c->fy,   c->cx,   c->cy,   (float)c->w, (float)c->h, (float)c->model,
                   c->k[0], c->k[1], c->k[2], c->k[3], c->p[0],     c->p[1]};
    memcpy(o + 12, v, sizeof v);
}

static nrf_status cam_unpack(const float *v, nrf_camera *c) {
    memset(c, 0, sizeof *c);
    for (int i = 0; i < CAM_FLOATS; i++)
        if (!isfinite(v[i])) return nrf_fail(NRF_ERR_FORMAT, "\"cameras.train\" is not finite");
    if (!(v[16] >= 1 && v[16] <= nrf_limit.image_side && v[17] >= 1 &&
          v[17] <= nrf_limit.image_side && v[18] >= 0 && v[18] <= 2))
        return nrf_fail(NRF_ERR_FORMAT, "\"cameras.train\": a camera of bad size or model");
    memcpy(c->c2w, v, sizeof c->c2w);
    c->fx = v[12], c->fy = v[13], c->cx = v[14], c->cy = v[15];
    c->w = (int)v[16], c->h = (int)v[17], c->model = (int)v[18];
    for (int k = 0; k < 4; k++) c->k[k] = v[19 + k];
    c->p[0] = v[23], c->p[1] = v[24];
    return NRF_OK;
}

double nrf_model_limit_to_views(nrf_model *m, const nrf_camera *cams, int n) {
    return m->ops->limit_to_views && n > 0 ? m->ops->limit_to_views(m, cams, n) : 1.0;
}

nrf_status nrf_model_set_train_cams(nrf_model *m, const nrf_camera *cams, int n) {
    if (n != m->n_images)
        return nrf_fail(NRF_ERR_ARG, "%d training cameras for a model of %d training images", n,
                        m->n_images);
    nrf_camera *c = malloc(sizeof(nrf_camera) * (size_t)(n > 0 ? n : 1));
    if (!c) return nrf_fail(NRF_ERR_NOMEM, "out of memory for %d cameras", n);
    memcpy(c, cams, sizeof(nrf_camera) * (size_t)n);
    free(m->train_cams);
    m->train_cams = c;
    return NRF_OK;
}

static nrf_status save_cams(const nrf_model *m, nrf_mf_writer *w) {
    if (m->cam_off < m->n_params) {
        int64_t sh[2] = {m->n_images, 6};
        NRF_TRY(nrf_mf_add_tensor(w, "cameras.correction", NRF_DTYPE_F32, 2, sh,
                                  m->params + m->cam_off));
    }
    if (!m->train_cams || m->n_images < 1) return NRF_OK;
    float *v = malloc(sizeof(float) * CAM_FLOATS * (size_t)m->n_images);
    if (!v) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    for (int k = 0; k < m->n_images; k++) cam_pack(&m->train_cams[k], v + CAM_FLOATS * (size_t)k);
    int64_t sh[2] = {m->n_images, CAM_FLOATS};
    nrf_status s = nrf_mf_add_tensor(w, "cameras.train", NRF_DTYPE_F32, 2, sh, v);
    free(v); /* the writer keeps its own copy */
    return s;
}

static nrf_status load_cams(nrf_model *m, const nrf_mf *r) {
    const void *data;
    int nd;
    int64_t sh[4];
    if (m->cam_off < m->n_params) {
        NRF_TRY(nrf_mf_tensor(r, "cameras.correction", NRF_DTYPE_F32, 6 * (int64_t)m->n_images,
                              &data, &nd, sh));
        memcpy(m->params + m->cam_off, data, sizeof(float) * 6 * (size_t)m->n_images);
    }
    if (m->n_images < 1 || !nrf_mf_has_tensor(r, "cameras.train")) return NRF_OK;
    NRF_TRY(nrf_mf_tensor(r, "cameras.train", NRF_DTYPE_F32, CAM_FLOATS * (int64_t)m->n_images,
                          &data, &nd, sh));
    nrf_camera *c = malloc(sizeof(nrf_camera) * (size_t)m->n_images);
    if (!c) return nrf_fail(NRF_ERR_NOMEM, "out of memory for %d cameras", m->n_images);
    for (int k = 0; k < m->n_images; k++) {
        float v[CAM_FLOATS];
        memcpy(v, (const float *)data + CAM_FLOATS * (size_t)k, sizeof v);
        nrf_status s = cam_unpack(v, &c[k]);
        if (s != NRF_OK) {
            free(c);
            return s;
        }
    }
    free(m->train_cams);
    m->train_cams = c;
    return NRF_OK;
}

/* ---- model files ---- */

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
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "train.n_images", m->n_images);
    if (s == NRF_OK && m->data_dir[0]) s = nrf_mf_set_str(w, "train.data", m->data_dir);
    if (s == NRF_OK) s = nrf_mf_set_f64(w, "scene.near", m->near);
    if (s == NRF_OK) s = nrf_mf_set_f64(w, "scene.far", m->far);
    if (s == NRF_OK) s = nrf_mf_set_f64s(w, "scene.aabb", aabb, 6);
    if (s == NRF_OK) s = nrf_mf_set_f64s(w, "scene.views", views, 5);
    double frame[12]; /* the scene frame (input -> model); absent when unknown */
    for (int i = 0; i < 12; i++) frame[i] = m->frame[i];
    if (s == NRF_OK && m->has_frame) s = nrf_mf_set_f64s(w, "scene.frame", frame, 12);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "field.width", m->cfg.width);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "field.depth", m->cfg.depth);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "field.freq_xyz", m->cfg.freq_xyz);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "field.freq_dir", m->cfg.freq_dir);
    free(cfg);
    if (s == NRF_OK) s = m->ops->save(m, w);
    if (s == NRF_OK) s = save_cams(m, w);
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

nrf_status nrf_model_expect_tensor(const nrf_mf *r, const char *name, size_t want) {
    int64_t have = tensor_count(r, name);
    if (have < 0) return nrf_fail(NRF_ERR_FORMAT, "tensor '%s' missing", name);
    if ((uint64_t)have != (uint64_t)want)
        return nrf_fail(NRF_ERR_FORMAT,
                        "tensor '%s' has %lld values, the model shape in config.json needs %zu",
                        name, (long long)have, want);
    return NRF_OK;
}

/* Reads what the file says of the scene and the run into m (after the architecture's tensors). */
static nrf_status load_common(nrf_model *m, const nrf_mf *r, const char *path, int with_optimizer) {
    const void *data;
    int ndim;
    int64_t shape[4];
    nrf_status s = NRF_OK;
    if (with_optimizer && nrf_mf_has_tensor(r, "optim.adam_m")) {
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
        rn <= nrf_model_max_batch_rays(m))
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
    nrf_frame_identity(m->frame); /* absent in files written before frames were stored */
    if (s == NRF_OK && nrf_mf_get_f64s(r, "scene.frame", &v, &nv) == NRF_OK) {
        float f[12];
        for (int i = 0; i < 12 && nv == 12; i++) f[i] = (float)v[i];
        if (nv != 12 || nrf_frame_check(f) != NRF_OK)
            s = nrf_fail(NRF_ERR_FORMAT, "\"scene.frame\" is not a 3x4 similarity");
        else
            memcpy(m->frame, f, sizeof f), m->has_frame = 1;
    }
    return s;
}

/* The box of scene.aabb (absent: all zero; architectures that need it say so). */
static nrf_status read_aabb(const nrf_mf *r, const char *path, float aabb[6]) {
    memset(aabb, 0, sizeof(float) * 6);
    const double *v;
    int nv;
    if (!nrf_mf_has(r, "scene.aabb")) return NRF_OK;
    NRF_TRY(nrf_mf_get_f64s(r, "scene.aabb", &v, &nv));
    if (nv != 6) return nrf_fail(NRF_ERR_FORMAT, "%s: scene.aabb has %d values", path, nv);
    for (int i = 0; i < 3; i++)
        if (!(fabs(v[i]) < 1e30 && fabs(v[i + 3]) < 1e30 && v[i] <= v[i + 3]))
            return nrf_fail(NRF_ERR_FORMAT, "%s: \"scene.aabb\" is not a box (min <= max, finite)",
                            path);
    for (int i = 0; i < 6; i++) aabb[i] = (float)v[i];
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
    const nrf_model_ops *ops = nrf_model_arch(arch);
    if (!ops || strcmp(arch, cfg.arch) != 0) {
        /* arch lives in the file's buffer: the message is made before it is closed */
        nrf_fail(NRF_ERR_FORMAT, "%s: unknown model architecture '%.64s'", path, arch);
        nrf_mf_close(r);
        return NRF_ERR_FORMAT;
    }
    /* The shape in config.json decides how much is allocated: the parameter and grid tensors
     * the file holds must match it before anything large is (a hostile 400-byte file could
     * otherwise ask for a 2^26-entry, 32-level table). */
    s = ops->check_config(&cfg, with_optimizer);
    if (s == NRF_OK) s = ops->check_file(r, &cfg);
    nrf_model_geom g = {(float)near, (float)far, {0}, max_rays, 0, 0};
    int64_t n_images = 0; /* absent in files written before per-image state */
    if (s == NRF_OK && nrf_mf_has(r, "train.n_images"))
        s = nrf_mf_get_i64(r, "train.n_images", &n_images);
    if (s == NRF_OK && (n_images < 0 || n_images > NRF_MAX_IMAGES))
        s = nrf_fail(NRF_ERR_FORMAT, "%s: \"train.n_images\" %lld out of [0, %d]", path,
                     (long long)n_images, NRF_MAX_IMAGES);
    g.n_images = (int)n_images;
    if (s == NRF_OK) s = read_aabb(r, path, g.aabb);
    if (s == NRF_OK) s = nrf_model_create(m, &cfg, &g, with_optimizer);
    if (s == NRF_OK) s = ops->load(m, r);
    if (s == NRF_OK) s = load_cams(m, r);
    if (s == NRF_OK) s = load_common(m, r, path, with_optimizer);
    nrf_mf_close(r);
    if (s != NRF_OK) {
        nrf_model_free(m);
        return nrf_fail_prefix(s, "%s", path);
    }
    for (size_t i = 0; i < m->n_params; i++)
        if (!isfinite(m->params[i])) {
            nrf_model_free(m);
            return nrf_fail(NRF_ERR_FORMAT, "%s: parameters contain non-finite values", path);
        }
    return NRF_OK;
}
