/* The hash-grid architecture (instant-ngp): one field, marched through an occupancy grid with a
 * fixed (or cone-proportional) step; batches are sized in samples and their ray count adapts.
 * With cfg.appearance > 0 a code per training image conditions the colour MLP (parameters:
 * [field | codes], field/appearance.h). */
#include "core/mem.h"
#include "io/nrf.h"
#include "model/model.h"
#include "render/march.h"
#include "render/loss.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    nrf_field *field;
    nrf_march march;
    size_t grid_params; /* [0, grid_params) of the parameters are hash tables */
    int last_samples;   /* samples in the last batch */
    int max_rays;
    nrf_appearance app; /* dim 0: no codes */
    size_t field_params;
    int code_group; /* rays per march in code_batch that fit the sample capacity (0: any) */
    float *g_depth; /* [max_rays] dL/d(ray distance) of a batch with depth supervision */
    float *g_dif;   /* [max_rays][3] dL/d(composited diffuse colour) */
} ngp_impl;

static ngp_impl *impl(const nrf_model *m) {
    return (ngp_impl *)m->impl;
}

static void ngp_config_default(nrf_config *c) {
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

static nrf_ngp_shape shape_of(const nrf_config *c, const float aabb[6]) {
    nrf_ngp_shape sh = {c->levels, c->feat, c->log2_table,    c->base_res,   c->finest_res,
                        c->hidden, {0},     c->contract != 0, c->appearance, c->bakeable};
    memcpy(sh.aabb, aabb, sizeof sh.aabb);
    return sh;
}

static nrf_status ngp_check_config(const nrf_config *c, int training) {
    if (training && (c->target_samples < 1024 || c->target_samples > (1 << 22)))
        return nrf_fail(NRF_ERR_FORMAT, "target_samples %d out of range", c->target_samples);
    if (!(c->grid_decay > 0 && c->grid_decay <= 1))
        return nrf_fail(NRF_ERR_FORMAT, "grid_decay %g out of (0, 1]", c->grid_decay);
    if (c->march_div < 64 || c->march_div > 8192)
        return nrf_fail(NRF_ERR_FORMAT, "march_div %d out of [64, 8192]", c->march_div);
    if (c->grid_res < 8 || c->grid_res > 512 || c->grid_res % 8)
        return nrf_fail(NRF_ERR_FORMAT, "grid_res %d not a multiple of 8 in [8, 512]", c->grid_res);
    if (c->appearance < 0 || c->appearance > NRF_APPEARANCE_MAX_DIM)
        return nrf_fail(NRF_ERR_FORMAT, "appearance %d out of [0, %d]", c->appearance,
                        NRF_APPEARANCE_MAX_DIM);
    return NRF_OK;
}

static nrf_status ngp_check_file(const nrf_mf *r, const nrf_config *c) {
    static const float unit[6] = {-1, -1, -1, 1, 1, 1};
    const double *ab;
    int nab;
    NRF_TRY(nrf_mf_get_f64s(r, "scene.aabb", &ab, &nab));
    if (nab != 6) return nrf_fail(NRF_ERR_FORMAT, "scene.aabb has %d values", nab);
    nrf_ngp_shape sh = shape_of(c, unit);
    sh.contract = 0;
    nrf_field *probe = nrf_ngp_create(&sh);
    if (!probe) return NRF_ERR_FORMAT;
    size_t n = probe->n_params;
    nrf_field_destroy(probe);
    NRF_TRY(nrf_model_expect_tensor(r, "coarse.params", n));
    if (c->appearance > 0) {
        int64_t ni = 0;
        if (nrf_mf_get_i64(r, "train.n_images", &ni) != NRF_OK || ni < 1 || ni > NRF_MAX_IMAGES)
            return nrf_fail(NRF_ERR_FORMAT, "appearance codes without a count of training images");
        NRF_TRY(nrf_model_expect_tensor(r, "appearance.codes", (size_t)ni * c->appearance));
    }
    size_t g = (size_t)c->grid_res * c->grid_res * c->grid_res;
    return nrf_model_expect_tensor(r, "occ.density", g);
}

/* Step of the occupancy-grid march: sqrt(3)/div of the aabb's largest side (instant-ngp's 1024). */
static float march_step(const float aabb[6], int div) {
    float s = 0;
    for (int k = 0; k < 3; k++)
        if (aabb[k + 3] - aabb[k] > s) s = aabb[k + 3] - aabb[k];
    return s * 1.7320508f / (float)(div > 0 ? div : 1024);
}

static void ngp_destroy(nrf_model *m) {
    ngp_impl *v = impl(m);
    if (!v) return;
    nrf_march_free(&v->march);
    nrf_free(v->g_depth);
    nrf_free(v->g_dif);
    nrf_appearance_free(&v->app);
    nrf_field_destroy(v->field);
    free(v);
    m->impl = NULL;
}

static nrf_status ngp_create(nrf_model *m, const nrf_model_geom *g) {
    const nrf_config *cfg = &m->cfg;
    ngp_impl *v = calloc(1, sizeof *v);
    if (!v) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    m->impl = v;
    /* training: the batch size asked for; inference renders whole views at once (rays =
     * pixels of a view, samples in rounds) */
    int max_rays = g->max_rays > 0 ? g->max_rays : 1 << 16;
    if (!m->training && max_rays < (1 << 16)) max_rays = 1 << 16;
    int max_samples = g->max_samples > 0 ? g->max_samples
                      : m->training      ? 2 * cfg->target_samples
                                         : 1 << 18;
    nrf_ngp_shape sh = shape_of(cfg, g->aabb);
    v->field = nrf_ngp_create(&sh);
    if (!v->field) return NRF_ERR_ARG;
    v->grid_params = nrf_ngp_grid_params(v->field);
    v->max_rays = max_rays;
    if (m->training && (!(v->g_depth = nrf_alloc(sizeof(float) * (size_t)max_rays)) ||
                        !(v->g_dif = nrf_alloc(sizeof(float) * 3 * (size_t)max_rays))))
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    m->n_params = v->field_params = v->field->n_params;
    if (cfg->appearance > 0) {
        NRF_TRY(
            nrf_appearance_init(&v->app, cfg->appearance, g->n_images, v->field_params, max_rays));
        m->n_params += nrf_appearance_params(&v->app);
    }
    NRF_TRY(nrf_march_init(&v->march, v->field, g->aabb, cfg->grid_res, cfg->contract != 0, g->near,
                           g->far, march_step(g->aabb, cfg->march_div), (float)cfg->cone, max_rays,
                           max_samples));
    v->march.compact = !cfg->no_compact;
    v->march.w_dist = (float)cfg->distortion;
    v->march.w_occ = (float)cfg->occlusion;
    v->march.occ_range = (float)cfg->occlusion_range;
    if (v->app.dim) v->march.app = &v->app;
    m->rays_next = cfg->rays_per_batch < max_rays ? cfg->rays_per_batch : max_rays;
    return NRF_OK;
}

static void ngp_init_params(nrf_model *m, nrf_rng *rng) {
    nrf_field *f = impl(m)->field;
    f->ops->init_params(f, m->params, rng);
    if (impl(m)->app.dim) nrf_appearance_init_params(&impl(m)->app, m->params, rng);
}

static int ngp_param_groups(const nrf_model *m, nrf_param_group *g) {
    const ngp_impl *v = impl(m);
    size_t ng = v->grid_params;
    g[0] = (nrf_param_group){0, ng, 0.0};                                    /* hash tables */
    g[1] = (nrf_param_group){ng, v->field_params - ng, m->cfg.weight_decay}; /* MLPs */
    if (!v->app.dim) return 2;
    g[2] = (nrf_param_group){v->app.offset, nrf_appearance_params(&v->app), 0.0}; /* codes */
    return 3;
}

static int ngp_batch_rays(const nrf_model *m) {
    return m->rays_next;
}

static int ngp_max_batch_rays(const nrf_model *m) {
    return impl(m)->max_rays;
}

static void density_cb(void *ctx, int n, const float *xyz, float *sigma) {
    nrf_model *m = ctx;
    nrf_field *f = impl(m)->field;
    f->ops->density(f, m->params, n, xyz, sigma);
}

static nrf_status ngp_update(nrf_model *m, int64_t step, uint64_t seed) {
    nrf_march *mr = &impl(m)->march;
    int every = m->cfg.grid_interval > 0 ? m->cfg.grid_interval : 16;
    if (step % every) return NRF_OK;
    nrf_ngp_set_level_window(impl(m)->field, m->level_window);
    nrf_rng rng;
    nrf_rng_init(&rng, seed, 0x6a1dull + (uint64_t)step);
    size_t cells = (size_t)mr->grid.res * mr->grid.res * mr->grid.res;
    int all = step < 256;
    int batch = mr->max_samples < (1 << 18) ? mr->max_samples : (1 << 18);
    mr->grid.shared = m->training; /* training in a job of several ranks: a share each */
    float max_thr = 0.01f / mr->dt;
    size_t div = m->cfg.grid_update_div > 0 ? (size_t)m->cfg.grid_update_div : 4;
    return nrf_occgrid_update(&mr->grid, density_cb, m, all, (int)(cells / div), (int)(cells / div),
                              (float)m->cfg.grid_decay, max_thr, batch, &rng);
}

static double ngp_train_batch(nrf_model *m, const nrf_ray_batch *b) {
    ngp_impl *v = impl(m);
    nrf_march *mr = &v->march;
    int n = b->n;
    /* camera refinement asks for dL/d(ray origin, direction) */
    if (nrf_march_input_grads(mr, b->d_o || b->d_d) != NRF_OK) return NAN;
    /* rays scored on the view-independent colour (inpainted pixels), where the field has it */
    if (nrf_march_diffuse(mr, b->diffuse != NULL) != NRF_OK) return NAN;
    nrf_ngp_set_level_window(v->field, m->level_window);
    mr->cam = b->cam; /* the rays' images pick their codes */
    mr->ray0 = b->ray0;
    mr->n_all = b->n_all;
    v->last_samples = nrf_march_forward_train(mr, m->params, n, b->o, b->d, b->bg, b->seed);
    float *g = mr->d_ray;
    int with_depth = b->depth && b->w_depth > 0;
    float *g_dif = mr->diffuse_on ? v->g_dif : NULL;
    double mse = nrf_ray_loss(b, mr->rgb, mr->diffuse_on ? mr->rgb_dif : NULL, mr->depth, g, g_dif,
                              with_depth ? v->g_depth : NULL);
    if (!isfinite(mse)) {
        mr->cam = NULL;
        mr->diffuse_on = 0;
        mr->ray0 = 0;
        mr->n_all = 0;
        return NAN; /* skipped: nothing reaches the gradients */
    }
    mr->d_depth = with_depth ? v->g_depth : NULL;
    mr->d_ray_dif = g_dif;
    nrf_march_backward_rays(mr, m->params, m->grads, g, b->d_o, b->d_d);
    mr->d_depth = NULL;
    mr->d_ray_dif = NULL;
    mr->diffuse_on = 0;
    mr->cam = NULL;
    mr->ray0 = 0;
    mr->n_all = 0;
    return mse;
}

/* The field frozen, every ray with the render code: its gradient into app.d_code. Rays the
 * sample capacity cannot hold are marched again in smaller groups (no ray goes without its
 * samples, which would read as background). */
static double ngp_code_batch(nrf_model *m, const nrf_ray_batch *b) {
    ngp_impl *v = impl(m);
    nrf_march *mr = &v->march;
    if (!v->app.dim) return NAN;
    int n = b->n, group = n < v->max_rays ? n : v->max_rays;
    if (v->code_group > 0 && v->code_group < group) group = v->code_group;
    float scale = 2.0f / (3.0f * (float)n);
    double sse = 0;
    mr->cam = NULL;
    mr->strict = 1; /* a group that does not fit is halved before the field runs */
    for (int r0 = 0; r0 < n;) {
        int cnt = n - r0 < group ? n - r0 : group;
        int got = nrf_march_forward_train(mr, m->params, cnt, b->o + 3 * (size_t)r0,
                                          b->d + 3 * (size_t)r0, b->bg + 3 * (size_t)r0,
                                          b->seed + (uint64_t)r0);
        if (got < 0 && cnt > 1) {
            group = v->code_group = cnt / 2;
            continue;
        }
        mr->strict = 0;
        if (got < 0) /* one ray alone is too long: marched without its far samples */
            nrf_march_forward_train(mr, m->params, cnt, b->o + 3 * (size_t)r0,
                                    b->d + 3 * (size_t)r0, b->bg + 3 * (size_t)r0,
                                    b->seed + (uint64_t)r0);
        mr->strict = 1;
        float *g = mr->d_ray;
        double part = 0;
        for (int i = 0; i < 3 * cnt; i++) {
            float e = mr->rgb[i] - b->target[3 * (size_t)r0 + i];
            g[i] = scale * e;
            part += (double)e * e;
        }
        if (!isfinite(part)) {
            mr->strict = 0;
            return NAN;
        }
        sse += part;
        nrf_march_backward(mr, m->params, NULL, g);
        r0 += cnt;
    }
    mr->strict = 0;
    return sse / (3.0 * n);
}

static nrf_appearance *ngp_appearance(const nrf_model *m) {
    ngp_impl *v = impl(m);
    return v->app.dim ? &v->app : NULL;
}

/* Rays per batch follow the sample budget. */
static void ngp_after_step(nrf_model *m, int n, int samples) {
    double want = (double)n * m->cfg.target_samples / (samples > 0 ? samples : 1);
    int next = (int)(0.8 * m->rays_next + 0.2 * want);
    if (next < 256) next = 256;
    if (next > impl(m)->max_rays) next = impl(m)->max_rays;
    m->rays_next = next;
}

static void ngp_stats(const nrf_model *m, nrf_model_stats *s) {
    const ngp_impl *v = impl(m);
    s->samples = v->last_samples;
    s->live = v->march.n_live;
    s->occupied = v->march.grid.occupied_frac;
}

static nrf_status ngp_render(nrf_model *m, int n, const float *o, const float *d, const float bg[3],
                             float *rgb, float *depth, float *opacity) {
    ngp_impl *v = impl(m);
    nrf_ngp_set_level_window(v->field, m->level_window);
    int R = v->max_rays;
    for (int r0 = 0; r0 < n; r0 += R) {
        int cnt = n - r0 < R ? n - r0 : R;
        NRF_TRY(nrf_march_render(&v->march, m->params, cnt, o + 3 * (size_t)r0, d + 3 * (size_t)r0,
                                 bg, rgb + 3 * (size_t)r0, depth ? depth + r0 : v->march.depth,
                                 opacity ? opacity + r0 : NULL));
    }
    return NRF_OK;
}

static nrf_field *ngp_geometry(const nrf_model *m, const float **params) {
    *params = m->params;
    return impl(m)->field;
}

static nrf_status ngp_save(const nrf_model *m, nrf_mf_writer *w) {
    const ngp_impl *v = impl(m);
    int64_t gr = v->march.grid.res, shape[3] = {gr, gr, gr}, nc = (int64_t)v->field_params;
    NRF_TRY(nrf_mf_set_i64(w, "field.grid_params", (int64_t)v->grid_params));
    NRF_TRY(nrf_mf_set_f64(w, "occ.threshold", v->march.grid.threshold));
    NRF_TRY(nrf_mf_add_tensor(w, "occ.density", NRF_DTYPE_F32, 3, shape, v->march.grid.density));
    if (v->app.dim) {
        int64_t cs[2] = {v->app.n_images, v->app.dim};
        NRF_TRY(nrf_mf_add_tensor(w, "appearance.codes", NRF_DTYPE_F32, 2, cs,
                                  m->params + v->app.offset));
    }
    return nrf_mf_add_tensor(w, "coarse.params", NRF_DTYPE_F32, 1, &nc, m->params);
}

static nrf_status ngp_load(nrf_model *m, const nrf_mf *r) {
    ngp_impl *v = impl(m);
    const void *data;
    int nd;
    int64_t sh[4], gr = v->march.grid.res;
    NRF_TRY(nrf_mf_tensor(r, "occ.density", NRF_DTYPE_F32, gr * gr * gr, &data, &nd, sh));
    double thr = 0;
    NRF_TRY(nrf_mf_get_f64(r, "occ.threshold", &thr));
    memcpy(v->march.grid.density, data, sizeof(float) * (size_t)(gr * gr * gr));
    nrf_occgrid_rebuild_bits(&v->march.grid, (float)thr);
    NRF_TRY(
        nrf_mf_tensor(r, "coarse.params", NRF_DTYPE_F32, (int64_t)v->field_params, &data, &nd, sh));
    memcpy(m->params, data, sizeof(float) * v->field_params);
    if (v->app.dim) {
        size_t nc = nrf_appearance_params(&v->app);
        NRF_TRY(nrf_mf_tensor(r, "appearance.codes", NRF_DTYPE_F32, (int64_t)nc, &data, &nd, sh));
        memcpy(m->params + v->app.offset, data, sizeof(float) * nc);
    }
    return NRF_OK;
}

static void ngp_copy_state(nrf_model *dst, const nrf_model *src) {
    nrf_occgrid *a = &impl(dst)->march.grid;
    const nrf_occgrid *b = &impl(src)->march.grid;
    memcpy(a->density, b->density, sizeof(float) * (size_t)a->res * a->res * a->res);
    nrf_occgrid_rebuild_bits(a, b->threshold);
}

/* 100x100 views: a finest grid of 512 cells and 2^17-entry tables resolve them. */
static void ngp_demo_config(nrf_config *c) {
    c->finest_res = 512;
    c->log2_table = 17;
    c->target_samples = 1 << 17;
}

static const nrf_occgrid *ngp_occupancy(const nrf_model *m) {
    return &impl(m)->march.grid;
}

/* Real captures (BENCHMARKS.md, "Real captures"): in contracted space steps grow as t/128 (1/256,
 * instant-ngp's, suits full-resolution images; on the fox at --downscale 2 and 120 s, with the
 * distortion loss, 1/128 gave 30.27 dB against 29.38 for 1/64); batches of 2^16 samples (more
 * steps: 26.7 dB against 26.5 at 2^17 and 25.2 at 2^18); a 96^3 grid updated with cells/8 (5.5 s
 * of a 120 s fox run on the grid, against 19.7 s at 128^3 with cells/4); the distortion loss at
 * 0.02, which concentrates density so rays stop sooner and floaters go. */
static void ngp_capture_defaults(nrf_config *c, const nrf_capture_info *cap, nrf_given_fn given,
                                 const void *ctx, char *note, size_t cap_note) {
    note[0] = 0;
    if (cap->ndc) {
        /* forward-facing in NDC: the same batches and distortion loss, and steps of sqrt(3)/512
         * of the NDC box (NDC depth is already spaced in disparity). On horns at 300 s: 28.93 dB
         * at 42,232 rays/s and 40 samples per ray, against 27.65 dB, 14,214 rays/s and 176 with
         * the synthetic scenes' settings, and 28.15 dB, 17,661 rays/s without the coarser step */
        if (!given(ctx, "--batch-samples")) c->target_samples = 1 << 16;
        if (!given(ctx, "--distortion")) c->distortion = 0.02;
        if (!given(ctx, "--march-steps")) c->march_div = 512;
        snprintf(note, cap_note,
                 "NDC rays, %d samples per batch, march steps of sqrt(3)/%d, distortion loss %g",
                 c->target_samples, c->march_div, c->distortion);
        return;
    }
    if (!cap->unbounded) return;
    if (!given(ctx, "--cone-angle")) c->cone = 1.0 / 128.0;
    if (!given(ctx, "--batch-samples")) c->target_samples = 1 << 16;
    if (!given(ctx, "--grid-res")) c->grid_res = 96;
    c->grid_update_div = 8;
    if (!given(ctx, "--distortion")) c->distortion = 0.02;
    /* the depth of the sparse points each view sees, where the data has them (COLMAP): on the
     * cup (300 s) held-out 28.37 dB, worst view 20.2, against 23.46 and 13.5 without; 0.3 gave
     * 28.01 (worst 19.2), 0.1 26.98 (14.8) */
    if (!given(ctx, "--sparse-depth") && cap->sparse_points) c->sparse_depth = 1.0;
    snprintf(note, cap_note,
             "contracted space, steps growing as t*%g, %d samples per batch, occupancy grid %d^3, "
             "distortion loss %g%s",
             c->cone, c->target_samples, c->grid_res, c->distortion,
             c->sparse_depth > 0 && cap->sparse_points ? ", sparse-point depth loss" : "");
}

/* NDC rays live in the reference camera's frustum already: nothing to mark there. */
static double ngp_limit_to_views(nrf_model *m, const nrf_camera *cams, int n) {
    if (m->cfg.ndc) return 1.0;
    return nrf_occgrid_mark_unseen(&impl(m)->march.grid, cams, n, m->near);
}

static void ngp_describe(const nrf_model *m, char *buf, size_t cap) {
    const nrf_config *c = &m->cfg;
    int len = snprintf(buf, cap,
                       "hash grid %d levels x %d features, 2^%d entries; %d samples/batch, "
                       "occupancy grid %d^3",
                       c->levels, c->feat, c->log2_table, c->target_samples, c->grid_res);
    if (impl(m)->app.dim && len >= 0 && (size_t)len < cap)
        snprintf(buf + len, cap - (size_t)len, "; appearance codes %d x %d", impl(m)->app.n_images,
                 impl(m)->app.dim);
}

const nrf_model_ops nrf_arch_ngp = {
    .name = "ngp",
    .summary = "multiresolution hash encoding + tiny MLPs, occupancy-grid ray marching",
    .config_default = ngp_config_default,
    .check_config = ngp_check_config,
    .check_file = ngp_check_file,
    .create = ngp_create,
    .destroy = ngp_destroy,
    .init_params = ngp_init_params,
    .param_groups = ngp_param_groups,
    .batch_rays = ngp_batch_rays,
    .max_batch_rays = ngp_max_batch_rays,
    .update = ngp_update,
    .train_batch = ngp_train_batch,
    .after_step = ngp_after_step,
    .stats = ngp_stats,
    .render = ngp_render,
    .geometry = ngp_geometry,
    .save = ngp_save,
    .load = ngp_load,
    .copy_state = ngp_copy_state,
    .describe = ngp_describe,
    .demo_config = ngp_demo_config,
    .demo_side = 100,
    .default_seconds = 300, /* about 31.5 dB on lego (BENCHMARKS.md) */
    .query_batch = 1 << 16,
    .preview_side = 48,
    .log_density = 1,
    .depth_loss = 1,
    .appearance = ngp_appearance,
    .code_batch = ngp_code_batch,
    .occupancy = ngp_occupancy,
    .limit_to_views = ngp_limit_to_views,
    .capture_defaults = ngp_capture_defaults,
    .refines_cameras = 1,
};
