#include "train/train.h"

#include "core/dist.h"
#include "core/fs.h"
#include "core/log.h"
#include "core/mem.h"
#include "train/adam.h"
#include "train/agree.h"
#include "train/cameras.h"
#include "train/errmap.h"
#include "train/removal.h"

#include <errno.h>
#include <stdint.h>
#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

/* Whether every value is finite (the numerical guard: no step with a NaN or Inf reaches the
 * parameters). x * 0 is 0 for every finite x and NaN otherwise, so one vectorised sum tells. */
static int all_finite(const float *v, size_t n) {
    float acc = 0.0f;
#pragma omp parallel for simd schedule(static) reduction(+ : acc) if (n > 65536)
    for (size_t i = 0; i < n; i++) acc += v[i] * 0.0f;
    return acc == 0.0f;
}

double nrf_train_step(nrf_model *m, int n, const float *o, const float *d, const float *target,
                      const float *bg, uint64_t seed, double lr) {
    nrf_ray_batch b = {.n = n, .o = o, .d = d, .target = target, .bg = bg, .seed = seed};
    return nrf_train_step_batch(m, &b, lr);
}

/* The first half of a step: zeroed gradients, then the batch's (the step counts). */
static double step_grads(nrf_model *m, const nrf_ray_batch *b) {
    /* zeroed by both cores: at 12 M parameters one core's memset is a few ms per step */
    size_t np = m->n_params, chunk = 1 << 16;
#pragma omp parallel for schedule(static) if (np > 4 * chunk)
    for (size_t c0 = 0; c0 < np; c0 += chunk)
        memset(m->grads + c0, 0, sizeof(float) * (np - c0 < chunk ? np - c0 : chunk));
    double mse = m->ops->train_batch(m, b);
    m->step++;
    return mse;
}

/* Adam on one range of parameters, clipped to [lo, hi). */
static void adam_part(nrf_model *m, size_t off, size_t cnt, size_t lo, size_t hi, double lr,
                      double wd) {
    size_t a = off > lo ? off : lo, b = off + cnt < hi ? off + cnt : hi;
    if (b <= a) return;
    nrf_adam_update(m->params + a, m->adam_m + a, m->adam_v + a, m->grads + a, b - a, lr,
                    m->cfg.adam_b1, m->cfg.adam_b2, m->cfg.adam_eps, wd, m->step);
}

/* Adam over the architecture's groups and the per-image parameters (camera corrections: their
 * own rate), for the parameters in [lo, hi) (all of them, or a rank's share). */
static void adam_range(nrf_model *m, size_t lo, size_t hi, double lr, double cam_lr) {
    nrf_param_group g[NRF_MAX_PARAM_GROUPS];
    int ng = m->ops->param_groups(m, g);
    for (int i = 0; i < ng; i++)
        adam_part(m, g[i].offset, g[i].count, lo, hi, lr, g[i].weight_decay);
    if (m->cam_off < m->n_params)
        adam_part(m, m->cam_off, NRF_CAM_PARAMS * (size_t)m->n_images, lo, hi, cam_lr, 0.0);
}

static void after_step(nrf_model *m, int n, int samples) {
    if (m->ops->after_step) m->ops->after_step(m, n, samples);
}

/* The second half: the guard, then Adam. */
static double step_apply(nrf_model *m, int n, double mse, double lr, double cam_lr) {
    /* the guard covers every parameter, the hash tables included */
    if (!isfinite(mse) || !all_finite(m->grads, m->n_params)) return NAN;
    adam_range(m, 0, m->n_params, lr, cam_lr);
    nrf_model_stats ms;
    memset(&ms, 0, sizeof ms);
    nrf_model_stats_get(m, &ms);
    after_step(m, n, ms.samples);
    return mse;
}

/* What the ranks of a job agree on after each step (summed in rank order). */
enum {
    SY_SSE,     /* sum of squared errors / 3 over the rays of every rank */
    SY_SAMPLES, /* field samples */
    SY_LIVE,
    SY_BAD,    /* ranks with a non-finite loss or gradient */
    SY_STOP,   /* ranks asked to stop (SIGINT/SIGTERM) */
    SY_EL,     /* rank 0's training seconds: the learning rate's progress */
    SY_TIMEUP, /* rank 0: the time budget is spent */
    SY_CKPT,   /* rank 0: a checkpoint is due */
    SY_N
};

/* A step over a job of several ranks: each has its share [lo, hi) of the batch's rays; the
 * gradient is summed (weighted by the shares) into each rank's segment of the parameters, the
 * guard and Adam run on the segment, and the segments are shared again, so every rank ends with
 * the same parameters. sy gets the agreed values; rank 0 sets its own in sy first. Returns the
 * MSE over the whole batch (NaN: the step is skipped on every rank). */
static double dist_step(nrf_model *m, const nrf_ray_batch *rb, int B, double mse_local, double lr,
                        double cam_lr, double *sy, nrf_status *st) {
    int N = nrf_dist_size(), rank = nrf_dist_rank();
    double w[1024];
    for (int r = 0; r < N && r < 1024; r++) {
        size_t a, b;
        nrf_dist_split((size_t)B, r, &a, &b);
        w[r] = (double)(b - a) / (double)B;
    }
    size_t lo, hi;
    nrf_dist_split(m->n_params, rank, &lo, &hi);
    if ((*st = nrf_dist_reduce_scatter(m->grads, m->n_params, w)) != NRF_OK) return NAN;
    nrf_model_stats ms;
    memset(&ms, 0, sizeof ms);
    nrf_model_stats_get(m, &ms);
    int ok = isfinite(mse_local) && all_finite(m->grads + lo, hi - lo);
    sy[SY_SSE] = ok ? mse_local * rb->n : 0;
    sy[SY_SAMPLES] = ms.samples;
    sy[SY_LIVE] = ms.live;
    sy[SY_BAD] = !ok;
    if ((*st = nrf_dist_sum(sy, SY_N)) != NRF_OK) return NAN;
    if (sy[SY_BAD] > 0) return NAN;
    adam_range(m, lo, hi, lr, cam_lr);
    if ((*st = nrf_dist_allgather(m->params, m->n_params)) != NRF_OK) return NAN;
    after_step(m, B, (int)sy[SY_SAMPLES]);
    return sy[SY_SSE] / B;
}

/* Rank 0 writes the model: first it collects the optimiser moments every rank kept for its
 * segment (the parameters are the same everywhere). */
static nrf_status save_model(nrf_model *m, const char *path) {
    if (nrf_dist_size() > 1) {
        NRF_TRY(nrf_dist_gather0(m->adam_m, m->n_params));
        NRF_TRY(nrf_dist_gather0(m->adam_v, m->n_params));
        if (nrf_dist_rank() != 0) return NRF_OK;
    }
    return nrf_model_save(m, path);
}

double nrf_train_step_batch(nrf_model *m, const nrf_ray_batch *b, double lr) {
    /* b->n rays -> one Adam step; returns the MSE over the batch (NaN: skipped) */
    double mse = step_grads(m, b);
    return step_apply(m, b->n, mse, lr, nrf_cameras_lr(m, lr));
}

/* Restores parameters, moments, step and sampler state from the checkpoint at path. */
static nrf_status rollback(nrf_model *m, const char *path) {
    nrf_model t;
    NRF_TRY(nrf_model_load(&t, path, 0, 1));
    nrf_status s = NRF_OK;
    if (t.n_params != m->n_params || !t.adam_m || strcmp(t.ops->name, m->ops->name) != 0)
        s = nrf_fail(NRF_ERR_STATE, "%s: checkpoint does not match the model", path);
    if (s == NRF_OK) {
        memcpy(m->params, t.params, sizeof(float) * m->n_params);
        memcpy(m->adam_m, t.adam_m, sizeof(float) * m->n_params);
        memcpy(m->adam_v, t.adam_v, sizeof(float) * m->n_params);
        m->step = t.step;
        m->rays_next = t.rays_next;
        if (m->ops->copy_state) m->ops->copy_state(m, &t);
    }
    nrf_model_free(&t);
    return s;
}

/* ---- training pixels ---- */

void nrf_pixel_sampler_free(nrf_pixel_sampler *ps) {
    free(ps->cum);
    free(ps->kept);
    memset(ps, 0, sizeof *ps);
}

nrf_status nrf_pixel_sampler_init(nrf_pixel_sampler *ps, const nrf_dataset *ds) {
    memset(ps, 0, sizeof *ps);
    ps->ds = ds;
    ps->cum = malloc(sizeof(size_t) * (size_t)(ds->n > 0 ? ds->n : 1));
    if (!ps->cum) return nrf_fail(NRF_ERR_NOMEM, "out of memory for the pixel table");
    size_t acc = 0;
    if (!ds->mask) {
        for (int k = 0; k < ds->n; k++)
            ps->cum[k] = acc, acc += (size_t)ds->cams[k].w * ds->cams[k].h;
        ps->n = acc;
    } else {
        size_t kept = 0;
        for (size_t i = 0; i < ds->n_pixels; i++) kept += ds->mask[i] != 0;
        if (kept > UINT32_MAX || kept == 0) {
            nrf_pixel_sampler_free(ps);
            return nrf_fail(NRF_ERR_ARG,
                            kept ? "%zu kept pixels: more than 2^32"
                                 : "every training pixel is masked out (%zu kept)",
                            kept);
        }
        ps->kept = malloc(sizeof(uint32_t) * kept);
        if (!ps->kept) {
            nrf_pixel_sampler_free(ps);
            return nrf_fail(NRF_ERR_NOMEM, "out of memory for the table of %zu kept pixels", kept);
        }
        for (int k = 0; k < ds->n; k++) {
            ps->cum[k] = acc;
            const uint8_t *mk = ds->mask + ds->offset[k] / 4;
            size_t np = (size_t)ds->cams[k].w * ds->cams[k].h;
            for (size_t i = 0; i < np; i++)
                if (mk[i]) ps->kept[acc++] = (uint32_t)i;
        }
        ps->n = acc;
    }
    return NRF_OK;
}

/* The last of views 0..n-1 whose first entry start[k] is at most idx (start ascending,
 * start[0] = 0): the view an index into per-view runs falls in. */
static int view_of(const size_t *start, int n, size_t idx) {
    int lo = 0, hi = n - 1;
    while (lo < hi) {
        int mid = (lo + hi + 1) / 2;
        if (start[mid] <= idx)
            lo = mid;
        else
            hi = mid - 1;
    }
    return lo;
}

/* Uniform over the kept pixels of every view: a draw in [0, n), the view by binary search of
 * the cumulative counts, then the pixel (through the table of kept pixels when there is a
 * mask). The same cost with or without masks; a masked pixel is never drawn. */
void nrf_pixel_sampler_draw(const nrf_pixel_sampler *ps, nrf_rng *rng, int *k, int *x, int *y) {
    const nrf_dataset *ds = ps->ds;
    uint64_t r = ((uint64_t)nrf_rng_u32(rng) << 32) | nrf_rng_u32(rng);
    size_t idx = (size_t)(r % ps->n);
    int lo = view_of(ps->cum, ds->n, idx);
    size_t local = ps->kept ? ps->kept[idx] : idx - ps->cum[lo];
    *k = lo;
    *x = (int)(local % (size_t)ds->cams[lo].w);
    *y = (int)(local / (size_t)ds->cams[lo].w);
}

static double lr_at(const nrf_config *c, double progress) {
    if (progress < 0) progress = 0;
    if (progress > 1) progress = 1;
    double hold = c->lr_hold > 0 && c->lr_hold < 1 ? c->lr_hold : 0;
    if (progress <= hold) return c->lr;
    return c->lr * pow(c->lr_final / c->lr, (progress - hold) / (1.0 - hold));
}

nrf_status nrf_train_run(nrf_model *m, const nrf_dataset *ds, nrf_train_job *job) {
    const nrf_config *c = &m->cfg;
    char model_path[4200], metrics_path[4200];
    /* a job of several ranks: each draws its share of every batch, rank 0 writes */
    int rank = nrf_dist_rank(), N = nrf_dist_size();
    if (N > 1024) return nrf_fail(NRF_ERR_LIMIT, "%d ranks: at most 1024", N);
    /* every rank holds the same configuration, views and starting model (one line otherwise) */
    NRF_TRY(nrf_train_agree(m, ds));
    NRF_TRY(nrf_path_join(model_path, sizeof model_path, job->out_dir, "model.nrf"));
    NRF_TRY(nrf_path_join(metrics_path, sizeof metrics_path, job->out_dir, "metrics.jsonl"));
    FILE *mf = NULL;
    if (rank == 0) {
        NRF_TRY(nrf_mkdirs(job->out_dir));
        mf = fopen(metrics_path, job->resume ? "a" : "w");
        if (!mf)
            return nrf_fail(NRF_ERR_IO, "%s: cannot create: %s", metrics_path, strerror(errno));
    }
    int B = nrf_model_max_batch_rays(m);
    /* the training cameras are recorded in the model (export cameras, camera refinement) */
    int cams_on = m->cam_off < m->n_params;
    nrf_status cst = NRF_OK;
    if (m->n_images == ds->n && ds->n > 0) cst = nrf_model_set_train_cams(m, ds->cams, ds->n);
    /* space no training camera sees stays empty (held-out views would look through its fog) */
    double seen = nrf_model_limit_to_views(m, ds->cams, ds->n);
    if (seen < 1.0)
        nrf_log("occupancy: %.1f%% of the grid is seen by a training camera; the rest stays "
                "empty",
                100.0 * seen);
    if (cst == NRF_OK && cams_on && m->n_images != ds->n)
        cst = nrf_fail(NRF_ERR_ARG,
                       "camera refinement: the model has %d training images, the data %d",
                       m->n_images, ds->n);
    if (cst == NRF_OK && cams_on && (m->cfg.ndc || ds->ndc))
        cst = nrf_fail(NRF_ERR_ARG, "camera refinement does not support NDC rays (pass --no-ndc)");
    if (cst != NRF_OK) {
        if (mf) fclose(mf);
        return cst;
    }
    /* depth and inpainting supervision (train/removal.h); the pixels drawn are those its mask
     * keeps */
    const nrf_supervision *sup = &job->sup;
    if (sup->depth_loss > 0 && !m->ops->depth_loss) {
        fclose(mf);
        return nrf_fail(NRF_ERR_ARG, "--depth-loss: the %s field has no depth loss yet",
                        m->ops->name);
    }
    nrf_removal rm;
    double t_inp = nrf_now();
    nrf_status pst = nrf_removal_init(&rm, ds, sup, job->out_dir);
    job->inpaint_seconds = rm.inp ? nrf_now() - t_inp : 0;
    if (pst != NRF_OK) {
        if (mf) fclose(mf);
        return pst;
    }
    int supervised = rm.hole || (sup->depth_loss > 0 && ds->depth);
    /* sparse points' depth, where the data has no depth maps of its own */
    int sparse = !supervised && c->sparse_depth > 0 && ds->kp && ds->kp_off[ds->n] > 0 &&
                 m->ops->depth_loss && !m->cfg.ndc;
    nrf_pixel_sampler ps;
    pst = nrf_pixel_sampler_init(&ps, nrf_removal_draw_set(&rm));
    if (pst != NRF_OK) {
        nrf_removal_free(&rm);
        fclose(mf);
        return pst;
    }
    /* the error map: one process, every pixel drawable (no masks, no removal) */
    nrf_errmap em;
    memset(&em, 0, sizeof em);
    int emap = c->error_map > 0 && N == 1 && !supervised && !ds->mask && ds->n > 0;
    if (emap && (pst = nrf_errmap_init(&em, ds)) != NRF_OK) {
        nrf_pixel_sampler_free(&ps);
        nrf_removal_free(&rm);
        fclose(mf);
        return pst;
    }
    uint32_t emap_share = emap ? (uint32_t)(c->error_map * 4294967295.0) : 0;
    float *o = nrf_alloc(sizeof(float) * 15 * (size_t)B);
    int *pxy = emap ? nrf_alloc(sizeof(int) * 2 * (size_t)B) : NULL; /* a ray's pixel, -1: none */
    int *cam = nrf_alloc(sizeof(int) * (size_t)B);
    uint8_t *inp_ray = nrf_alloc((size_t)B);
    /* camera refinement: the corrected cameras, dL/d(origin, direction) of the rays, and the
     * per-image sums */
    nrf_camera *cc = cams_on ? malloc(sizeof(nrf_camera) * (size_t)ds->n) : NULL;
    float *g_od = cams_on ? nrf_alloc(sizeof(float) * 6 * (size_t)B) : NULL;
    double *c_scr = cams_on ? malloc(sizeof(double) * NRF_CAM_PARAMS * (size_t)ds->n) : NULL;
    if (!o || !cam || !inp_ray || (cams_on && (!cc || !g_od || !c_scr)) || (emap && !pxy)) {
        nrf_free(o);
        nrf_free(pxy);
        nrf_errmap_free(&em);
        nrf_free(cam);
        nrf_free(inp_ray);
        nrf_removal_free(&rm);
        free(cc);
        nrf_free(g_od);
        free(c_scr);
        if (mf) fclose(mf);
        nrf_pixel_sampler_free(&ps);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the ray batch");
    }
    float *d = o + 3 * (size_t)B, *tgt = o + 6 * (size_t)B, *bg = o + 9 * (size_t)B;
    float *r_depth = o + 12 * (size_t)B, *r_weight = o + 13 * (size_t)B,
          *r_err = o + 14 * (size_t)B;

    double t_train0 = nrf_now();
    double base = m->train_elapsed; /* seconds trained before a resume */
    /* the inpainting (a preprocessing step, cached) is left out of the budget */
    double budget = c->time_budget > 0
                        ? c->time_budget - (t_train0 - job->t_start) - base + job->inpaint_seconds
                        : 0;
    double ckpt_every = job->ckpt_seconds > 0 ? job->ckpt_seconds : 300.0;
    double save_reserve = 2.0; /* seconds kept for writing the model at the end */
    double step_time = 0, last_ckpt = t_train0, loss = 0, psnr = 0, rays_total = 0;
    int64_t step0 = m->step;
    nrf_status st = NRF_OK;
    int consec_bad = 0, rollbacks = 0;
    double lr_scale = 1.0;
    double sy[SY_N] = {0}; /* the last step's agreed values (several ranks) */
    for (;;) {
        int64_t done = m->step - step0;
        double now = nrf_now(), el = N > 1 ? sy[SY_EL] : now - t_train0;
        if (c->steps > 0 && m->step >= c->steps) break;
        if (N > 1 ? sy[SY_TIMEUP] > 0
                  : c->time_budget > 0 && el + step_time + save_reserve > budget)
            break;
        if (N > 1 ? sy[SY_STOP] > 0 : job->stop && *job->stop) {
            nrf_log("interrupted: saving the model at step %lld", (long long)m->step);
            break;
        }
        double prog_steps = c->steps > 0 ? (double)m->step / (double)c->steps : 0;
        double prog_time =
            c->time_budget > 0 && budget + base > 0 ? (el + base) / (budget + base) : 0;
        double progress = prog_steps > prog_time ? prog_steps : prog_time;
        double lr = lr_at(c, progress) * lr_scale;
        m->level_window = nrf_cameras_window(m, progress);
        double tg = nrf_now();
        if ((st = nrf_model_update(m, m->step, c->seed)) != NRF_OK) break;
        job->grid_seconds += nrf_now() - tg;
        B = nrf_model_batch_rays(m);
        nrf_rng rng;
        nrf_rng_init(&rng, c->seed, 0x5eed0000ull + (uint64_t)m->step);
        if (cams_on) nrf_cameras_corrected(m, cc);
        const nrf_camera *cams = cams_on ? cc : ds->cams;
        /* this rank's rays [r0, r0 + nb) of the batch, from their place in the one stream: every
         * ray takes 2 draws (pixel), 5 with a random background */
        size_t r0 = 0, r1 = (size_t)B;
        if (N > 1) nrf_dist_split((size_t)B, rank, &r0, &r1);
        int nb = (int)(r1 - r0);
        nrf_rng_advance(&rng, r0 * (c->background == NRF_BG_RANDOM ? 5u : 2u));
        for (int i = 0; i < nb; i++) {
            int k, x, y;
            float px, py, kp_depth = 0;
            if (sparse && r0 + (size_t)i < (size_t)B / 8) {
                /* a ray through a sparse point: its pixel's colour and the point's distance */
                size_t e = nrf_rng_below(&rng, (uint32_t)ds->kp_off[ds->n]);
                (void)nrf_rng_u32(&rng); /* two draws a ray, as a pixel's */
                const float *kp = ds->kp + 3 * e;
                k = view_of(ds->kp_off, ds->n, e), px = kp[0], py = kp[1], kp_depth = kp[2];
                x = (int)px, y = (int)py;
            } else if (emap_share && nrf_rng_u32(&rng) < emap_share) {
                nrf_errmap_draw(&em, &rng, &k, &x, &y);
                px = (float)x + 0.5f, py = (float)y + 0.5f;
            } else {
                nrf_pixel_sampler_draw(&ps, &rng, &k, &x, &y);
                px = (float)x + 0.5f, py = (float)y + 0.5f;
            }
            if (pxy) {
                int drawn = !(sparse && r0 + (size_t)i < (size_t)B / 8);
                pxy[2 * i] = drawn ? x : -1, pxy[2 * i + 1] = y;
            }
            cam[i] = k;
            nrf_camera_ray(&cams[k], px, py, o + 3 * i, d + 3 * i);
            float b[3];
            if (c->background == NRF_BG_RANDOM)
                b[0] = nrf_rng_f32(&rng), b[1] = nrf_rng_f32(&rng), b[2] = nrf_rng_f32(&rng);
            else
                nrf_background_rgb(c->background, b);
            memcpy(bg + 3 * i, b, sizeof b);
            if (supervised)
                nrf_removal_target(&rm, k, x, y, b, tgt + 3 * i, r_depth + i, r_weight + i,
                                   inp_ray + i);
            else
                nrf_dataset_pixel(ds, k, x, y, b, tgt + 3 * i);
            if (sparse) r_depth[i] = kp_depth;
        }
        nrf_model_map_rays(m, nb, o, d);
        double ts = nrf_now();
        nrf_ray_batch rb = {.n = nb,
                            .o = o,
                            .d = d,
                            .target = tgt,
                            .bg = bg,
                            .cam = cam,
                            .seed = c->seed * 1000003ull + (uint64_t)m->step,
                            .ray0 = r0,
                            .n_all = N > 1 ? B : 0};
        if (sparse) rb.depth = r_depth, rb.w_depth = c->sparse_depth;
        if (emap) rb.err = r_err;
        if (supervised) {
            rb.depth = sup->depth_loss > 0 && ds->depth ? r_depth : NULL;
            rb.w_depth = sup->depth_loss;
            rb.weight = rm.inp ? r_weight : NULL;
            rb.diffuse = rm.inp ? inp_ray : NULL;
            rb.err = rm.inp ? r_err : NULL;
        }
        double mse;
        if (cams_on) { /* the model's ray gradients become the corrections' (no NDC: d is world) */
            rb.d_o = g_od, rb.d_d = g_od + 3 * (size_t)B;
            mse = step_grads(m, &rb);
            if (isfinite(mse)) nrf_cameras_backward(m, cc, nb, cam, d, rb.d_o, rb.d_d, c_scr);
        } else if (N > 1) {
            mse = step_grads(m, &rb);
        }
        if (N > 1) {
            memset(sy, 0, sizeof sy);
            sy[SY_STOP] = job->stop && *job->stop;
            if (rank == 0) {
                double e = nrf_now() - t_train0, dt1 = nrf_now() - ts;
                double st1 = step_time == 0 ? dt1 : 0.9 * step_time + 0.1 * dt1;
                sy[SY_EL] = e;
                sy[SY_TIMEUP] = c->time_budget > 0 && e + st1 + save_reserve > budget;
                sy[SY_CKPT] = job->ckpt_steps <= 0 && nrf_now() - last_ckpt > ckpt_every;
            }
            mse = dist_step(m, &rb, B, mse, lr, nrf_cameras_lr(m, lr), sy, &st);
            if (st != NRF_OK) break;
        } else if (cams_on) {
            mse = step_apply(m, B, mse, lr, nrf_cameras_lr(m, lr));
        } else {
            mse = nrf_train_step_batch(m, &rb, lr);
        }
        double dt = nrf_now() - ts;
        step_time = step_time == 0 ? dt : 0.9 * step_time + 0.1 * dt;
        loss = mse;
        psnr = mse > 0 ? -10.0 * log10(mse) : 100.0;
        if (!isfinite(mse)) {
            /* numerical guard: the step was skipped; repeated failures roll back to the last
             * checkpoint with half the learning rate, three rollbacks end the run */
            job->skipped_steps++;
            if (++consec_bad >= 8) {
                if (rollbacks >= 3 || !nrf_file_exists(model_path) ||
                    rollback(m, model_path) != NRF_OK) {
                    st = nrf_fail(NRF_ERR_STATE,
                                  "training diverged at step %lld: %d steps in a row had a "
                                  "non-finite loss or gradient (%lld skipped in all); the last "
                                  "checkpoint is kept",
                                  (long long)m->step, consec_bad, (long long)job->skipped_steps);
                    break;
                }
                rollbacks++;
                lr_scale *= 0.5;
                consec_bad = 0;
                nrf_log("warning: non-finite steps: rolled back to step %lld, learning rate x%g",
                        (long long)m->step, lr_scale);
            }
            continue;
        }
        consec_bad = 0;
        if (emap) { /* the batch's errors into the map, in ray order; the draws follow every 16 */
            for (int i = 0; i < nb; i++)
                if (pxy[2 * i] >= 0)
                    nrf_errmap_add(&em, cam[i], pxy[2 * i], pxy[2 * i + 1], r_err[i]);
            if ((m->step - step0) % 16 == 0) nrf_errmap_rebuild(&em);
        }
        if (rm.inp) {
            nrf_removal_update(&rm, nb, cam, inp_ray, r_err);
            if (nrf_removal_filter(&rm, progress)) {
                nrf_pixel_sampler_free(&ps);
                if ((st = nrf_pixel_sampler_init(&ps, nrf_removal_draw_set(&rm))) != NRF_OK) break;
            }
        }
        done = m->step - step0;
        el = nrf_now() - t_train0;
        rays_total += B;
        double rps = (double)rays_total / el;
        double eta = -1;
        if (c->steps > 0) eta = (double)(c->steps - m->step) * step_time;
        if (c->time_budget > 0) {
            double left = budget - el;
            if (eta < 0 || left < eta) eta = left;
        }
        char total[32] = "";
        if (c->steps > 0) snprintf(total, sizeof total, "/%lld", (long long)c->steps);
        nrf_progress(done == 1,
                     "step %lld%s  loss %.5f  psnr %.2f dB  %.0f rays/s  lr %.2e  elapsed %.0fs  "
                     "eta %.0fs",
                     (long long)m->step, total, loss, psnr, rps, lr, el, eta > 0 ? eta : 0);
        if (mf && (done == 1 || m->step % 10 == 0)) {
            nrf_model_stats ms;
            nrf_model_stats_get(m, &ms);
            if (N > 1) ms.samples = (int)sy[SY_SAMPLES], ms.live = (int)sy[SY_LIVE];
            fprintf(mf,
                    "{\"step\":%lld,\"loss\":%.6g,\"psnr\":%.4f,\"lr\":%.6g,\"rays_per_sec\":%.1f,"
                    "\"elapsed\":%.3f,\"rays\":%d,\"samples\":%d,\"samples_per_ray\":%.2f,"
                    "\"live\":%d,\"occupied\":%.4f}\n",
                    (long long)m->step, loss, psnr, lr, rps, el, B, ms.samples,
                    B > 0 ? (double)ms.samples / B : 0.0, ms.live, ms.occupied);
            fflush(mf);
        }
        if (job->hook) {
            nrf_train_progress pr = {m->step, loss, psnr, lr, rps, el, eta};
            double paused = job->hook(job->hook_user, m, &pr);
            if (paused > 0) t_train0 += paused, last_ckpt += paused;
        }
        int due = job->ckpt_steps > 0 ? m->step % job->ckpt_steps == 0
                  : N > 1             ? sy[SY_CKPT] > 0
                                      : nrf_now() - last_ckpt > ckpt_every;
        if (due) {
            m->train_elapsed = base + (nrf_now() - t_train0);
            nrf_status cs = save_model(m, model_path);
            if (cs != NRF_OK) nrf_log("warning: checkpoint failed: %s", nrf_last_error());
            last_ckpt = nrf_now();
        }
    }
    nrf_progress_end();
    m->level_window = 0; /* the trained model: the whole encoding */
    job->steps_done = m->step - step0;
    job->train_seconds = nrf_now() - t_train0;
    job->final_loss = loss;
    job->final_psnr = psnr;
    job->rays_per_sec = job->train_seconds > 0 ? rays_total / job->train_seconds : 0;
    /* where the time went, when the architecture measures it */
    nrf_model_stats fs;
    memset(&fs, 0, sizeof fs);
    nrf_model_stats_get(m, &fs);
    char stages[1024] = "", line[1024] = "";
    size_t sl = 0, ll = 0;
    for (int i = 0; i < fs.n_stages && i < NRF_MAX_STAGES; i++) {
        double share = job->train_seconds > 0 ? fs.stage_seconds[i] / job->train_seconds : 0;
        sl +=
            (size_t)snprintf(stages + sl, sl < sizeof stages ? sizeof stages - sl : 0,
                             "%s\"%s\":%.3f", i ? "," : "", fs.stage_names[i], fs.stage_seconds[i]);
        ll += (size_t)snprintf(line + ll, ll < sizeof line ? sizeof line - ll : 0, "%s%s %.0f%%",
                               i ? ", " : "", fs.stage_names[i], 100 * share);
    }
    if (fs.n_stages > 0) nrf_log("time per stage: %s", line);
    if (N > 1) {
        double ws, sent;
        nrf_dist_traffic(&ws, &sent);
        job->comm_seconds = ws;
        nrf_log("%d ranks: %.1f MB sent per step by rank 0, %.1f ms per step waiting for the "
                "others' (%.1f s in all)",
                N, job->steps_done > 0 ? sent / 1e6 / (double)job->steps_done : 0,
                job->steps_done > 0 ? 1e3 * ws / (double)job->steps_done : 0, ws);
    }
    if (mf)
        fprintf(
            mf,
            "{\"event\":\"end\",\"step\":%lld,\"loss\":%.6g,\"psnr\":%.4f,\"rays_per_sec\":%.1f,"
            "\"seconds\":%.3f%s%s%s}\n",
            (long long)m->step, loss, psnr, job->rays_per_sec, job->train_seconds,
            fs.n_stages > 0 ? ",\"stage_seconds\":{" : "", stages, fs.n_stages > 0 ? "}" : "");
    if (mf) fclose(mf);
    nrf_free(o);
    nrf_free(cam);
    nrf_free(inp_ray);
    nrf_free(pxy);
    nrf_errmap_free(&em);
    free(cc);
    nrf_free(g_od);
    free(c_scr);
    nrf_pixel_sampler_free(&ps);
    if (rm.inp) {
        int kept = 0;
        for (int k = 0; k < ds->n; k++) kept += rm.active[k];
        job->frames_filtered = ds->n - kept;
        if (st == NRF_OK) st = nrf_removal_save(&rm, job->out_dir);
    }
    nrf_removal_free(&rm);
    if (st != NRF_OK) return st;
    m->train_elapsed = base + job->train_seconds;
    return save_model(m, model_path);
}
