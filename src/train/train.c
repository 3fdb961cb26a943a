#include "train/train.h"

#include "core/fs.h"
#include "core/log.h"
#include "core/mem.h"
#include "train/adam.h"

#include <errno.h>
#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

/* Whether every value is finite (the numerical guard: no step with a NaN or Inf reaches the
 * parameters). */
static int all_finite(const float *v, size_t n) {
    int ok = 1;
#pragma omp parallel for schedule(static) reduction(& : ok) if (n > 65536)
    for (size_t i = 0; i < n; i++) ok &= isfinite(v[i]) != 0;
    return ok;
}

static double ngp_step(nrf_model *m, int n, const float *o, const float *d, const float *target,
                       const float *bg, uint64_t seed, double lr) {
    /* n rays -> one Adam step; returns the MSE over the batch */
    memset(m->grads, 0, sizeof(float) * m->n_params);
    int samples = nrf_march_forward_train(&m->march, m->params, n, o, d, bg, seed);
    float *g = m->march.d_ray;
    double sse = 0;
    float scale = 2.0f / (3.0f * (float)n);
    for (int i = 0; i < 3 * n; i++) {
        float e = m->march.rgb[i] - target[i];
        g[i] = scale * e;
        sse += (double)e * e;
    }
    m->step++;
    if (!isfinite(sse)) return NAN; /* skipped: the parameters stay as they are */
    nrf_march_backward(&m->march, m->params, m->grads, g);
    size_t ng = m->grid_params;
    if (!all_finite(m->grads + ng, m->n_params - ng)) return NAN;
    nrf_adam_update(m->params, m->adam_m, m->adam_v, m->grads, ng, lr, m->cfg.adam_b1,
                    m->cfg.adam_b2, m->cfg.adam_eps, 0.0, m->step);
    nrf_adam_update(m->params + ng, m->adam_m + ng, m->adam_v + ng, m->grads + ng, m->n_params - ng,
                    lr, m->cfg.adam_b1, m->cfg.adam_b2, m->cfg.adam_eps, m->cfg.weight_decay,
                    m->step);
    /* rays per batch follow the sample budget */
    double want = (double)n * m->cfg.target_samples / (samples > 0 ? samples : 1);
    int next = (int)(0.8 * m->rays_next + 0.2 * want);
    if (next < 256) next = 256;
    if (next > m->max_rays) next = m->max_rays;
    m->rays_next = next;
    m->last_samples = samples;
    return sse / (3.0 * n);
}

double nrf_train_step(nrf_model *m, int n, const float *o, const float *d, const float *target,
                      const float *bg, uint64_t seed, double lr) {
    /* n rays -> one Adam step; returns the fine MSE over the batch */
    if (m->is_ngp) return ngp_step(m, n, o, d, target, bg, seed, lr);
    memset(m->grads, 0, sizeof(float) * m->n_params);
    int R = m->max_rays;
    double sse_f = 0;
    float *dc = m->ray_scratch;
    float *df = dc + 3 * (size_t)R;
    uint64_t *ids = m->ray_ids;
    float scale = 2.0f / (3.0f * (float)n);
    for (int r0 = 0; r0 < n; r0 += R) {
        int cnt = n - r0 < R ? n - r0 : R;
        for (int i = 0; i < cnt; i++) ids[i] = (uint64_t)(r0 + i);
        nrf_hier_forward(&m->hier, m->params + m->off_coarse, m->params + m->off_fine, cnt,
                         o + 3 * (size_t)r0, d + 3 * (size_t)r0, bg + 3 * (size_t)r0, 1, seed, ids);
        const float *tg = target + 3 * (size_t)r0;
        for (int i = 0; i < 3 * cnt; i++) {
            float ec = m->hier.rgb_c[i] - tg[i];
            float ef = m->hier.rgb_f[i] - tg[i];
            dc[i] = scale * ec;
            df[i] = scale * ef;
            sse_f += (double)ef * ef;
        }
        nrf_hier_backward(&m->hier, m->params + m->off_coarse, m->params + m->off_fine,
                          m->grads + m->off_coarse, m->grads + m->off_fine, dc, df);
    }
    m->step++;
    if (!isfinite(sse_f) || !all_finite(m->grads, m->n_params)) return NAN;
    nrf_adam_update(m->params, m->adam_m, m->adam_v, m->grads, m->n_params, lr, m->cfg.adam_b1,
                    m->cfg.adam_b2, m->cfg.adam_eps, 0.0, m->step);
    return sse_f / (3.0 * n);
}

/* Restores parameters, moments, step and occupancy grid from the checkpoint at path. */
static nrf_status rollback(nrf_model *m, const char *path) {
    nrf_model t;
    NRF_TRY(nrf_model_load(&t, path, 0, 1));
    nrf_status s = NRF_OK;
    if (t.n_params != m->n_params || !t.adam_m || t.is_ngp != m->is_ngp)
        s = nrf_fail(NRF_ERR_STATE, "%s: checkpoint does not match the model", path);
    if (s == NRF_OK) {
        memcpy(m->params, t.params, sizeof(float) * m->n_params);
        memcpy(m->adam_m, t.adam_m, sizeof(float) * m->n_params);
        memcpy(m->adam_v, t.adam_v, sizeof(float) * m->n_params);
        m->step = t.step;
        if (m->is_ngp) {
            size_t nc = (size_t)m->march.grid.res * m->march.grid.res * m->march.grid.res;
            memcpy(m->march.grid.density, t.march.grid.density, sizeof(float) * nc);
            nrf_occgrid_rebuild_bits(&m->march.grid, t.march.grid.threshold);
            m->rays_next = t.rays_next;
        }
    }
    nrf_model_free(&t);
    return s;
}

/* Picks a pixel uniformly over all training pixels (those a mask keeps, when there are masks:
 * up to 32 draws, then the last one is used). */
static void pick_pixel(const nrf_dataset *ds, const size_t *cum, nrf_rng *rng, int *k, int *x,
                       int *y) {
    size_t idx = 0;
    for (int tries = 0; tries < 32; tries++) {
        uint64_t r = ((uint64_t)nrf_rng_u32(rng) << 32) | nrf_rng_u32(rng);
        idx = (size_t)(r % ds->n_pixels);
        if (!ds->mask || ds->mask[idx]) break;
    }
    int lo = 0, hi = ds->n - 1;
    while (lo < hi) {
        int mid = (lo + hi + 1) / 2;
        if (cum[mid] <= idx)
            lo = mid;
        else
            hi = mid - 1;
    }
    size_t local = idx - cum[lo];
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
    NRF_TRY(nrf_mkdirs(job->out_dir));
    NRF_TRY(nrf_path_join(model_path, sizeof model_path, job->out_dir, "model.nrf"));
    NRF_TRY(nrf_path_join(metrics_path, sizeof metrics_path, job->out_dir, "metrics.jsonl"));
    FILE *mf = fopen(metrics_path, job->resume ? "a" : "w");
    if (!mf) return nrf_fail(NRF_ERR_IO, "%s: cannot create: %s", metrics_path, strerror(errno));
    int B = m->is_ngp ? nrf_model_max_batch_rays(m) : c->rays_per_batch;
    float *o = nrf_alloc(sizeof(float) * 12 * (size_t)B);
    size_t *cum = malloc(sizeof(size_t) * (size_t)ds->n);
    if (!o || !cum) {
        fclose(mf);
        nrf_free(o);
        free(cum);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the ray batch");
    }
    float *d = o + 3 * (size_t)B, *tgt = o + 6 * (size_t)B, *bg = o + 9 * (size_t)B;
    size_t acc = 0;
    for (int k = 0; k < ds->n; k++) cum[k] = acc, acc += (size_t)ds->cams[k].w * ds->cams[k].h;

    double t_train0 = nrf_now();
    double base = m->train_elapsed; /* seconds trained before a resume */
    double budget = c->time_budget > 0 ? c->time_budget - (t_train0 - job->t_start) - base : 0;
    double ckpt_every = job->ckpt_seconds > 0 ? job->ckpt_seconds : 300.0;
    double save_reserve = 2.0; /* seconds kept for writing the model at the end */
    double step_time = 0, last_ckpt = t_train0, loss = 0, psnr = 0, rays_total = 0;
    int64_t step0 = m->step;
    nrf_status st = NRF_OK;
    int consec_bad = 0, rollbacks = 0;
    double lr_scale = 1.0;
    for (;;) {
        int64_t done = m->step - step0;
        double now = nrf_now(), el = now - t_train0;
        if (c->steps > 0 && m->step >= c->steps) break;
        if (c->time_budget > 0 && el + step_time + save_reserve > budget) break;
        if (job->stop && *job->stop) {
            nrf_log("interrupted: saving the model at step %lld", (long long)m->step);
            break;
        }
        double prog_steps = c->steps > 0 ? (double)m->step / (double)c->steps : 0;
        double prog_time =
            c->time_budget > 0 && budget + base > 0 ? (el + base) / (budget + base) : 0;
        double progress = prog_steps > prog_time ? prog_steps : prog_time;
        double lr = lr_at(c, progress) * lr_scale;
        double tg = nrf_now();
        if ((st = nrf_model_update_grid(m, m->step, c->seed)) != NRF_OK) break;
        job->grid_seconds += nrf_now() - tg;
        if (m->is_ngp) B = m->rays_next;
        nrf_rng rng;
        nrf_rng_init(&rng, c->seed, 0x5eed0000ull + (uint64_t)m->step);
        for (int i = 0; i < B; i++) {
            int k, x, y;
            pick_pixel(ds, cum, &rng, &k, &x, &y);
            nrf_camera_ray(&ds->cams[k], (float)x + 0.5f, (float)y + 0.5f, o + 3 * i, d + 3 * i);
            float b[3];
            if (c->background == NRF_BG_RANDOM)
                b[0] = nrf_rng_f32(&rng), b[1] = nrf_rng_f32(&rng), b[2] = nrf_rng_f32(&rng);
            else
                nrf_background_rgb(c->background, b);
            memcpy(bg + 3 * i, b, sizeof b);
            nrf_dataset_pixel(ds, k, x, y, b, tgt + 3 * i);
        }
        nrf_model_map_rays(m, B, o, d);
        double ts = nrf_now();
        double mse =
            nrf_train_step(m, B, o, d, tgt, bg, c->seed * 1000003ull + (uint64_t)m->step, lr);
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
        if (done == 1 || m->step % 10 == 0) {
            fprintf(mf,
                    "{\"step\":%lld,\"loss\":%.6g,\"psnr\":%.4f,\"lr\":%.6g,\"rays_per_sec\":%.1f,"
                    "\"elapsed\":%.3f,\"rays\":%d,\"samples\":%d,\"live\":%d,\"occupied\":%.4f}\n",
                    (long long)m->step, loss, psnr, lr, rps, el, B,
                    m->is_ngp ? m->last_samples : B * (c->n_coarse * 2 + c->n_fine),
                    m->is_ngp ? m->march.n_live : B * (c->n_coarse * 2 + c->n_fine),
                    m->is_ngp ? m->march.grid.occupied_frac : 1.0);
            fflush(mf);
        }
        int due = job->ckpt_steps > 0 ? m->step % job->ckpt_steps == 0
                                      : nrf_now() - last_ckpt > ckpt_every;
        if (due) {
            m->train_elapsed = base + (nrf_now() - t_train0);
            nrf_status cs = nrf_model_save(m, model_path);
            if (cs != NRF_OK) nrf_log("warning: checkpoint failed: %s", nrf_last_error());
            last_ckpt = nrf_now();
        }
    }
    nrf_progress_end();
    job->steps_done = m->step - step0;
    job->train_seconds = nrf_now() - t_train0;
    job->final_loss = loss;
    job->final_psnr = psnr;
    job->rays_per_sec = job->train_seconds > 0 ? rays_total / job->train_seconds : 0;
    fprintf(mf,
            "{\"event\":\"end\",\"step\":%lld,\"loss\":%.6g,\"psnr\":%.4f,\"rays_per_sec\":%.1f,"
            "\"seconds\":%.3f}\n",
            (long long)m->step, loss, psnr, job->rays_per_sec, job->train_seconds);
    fclose(mf);
    nrf_free(o);
    free(cum);
    if (st != NRF_OK) return st;
    m->train_elapsed = base + job->train_seconds;
    return nrf_model_save(m, model_path);
}
