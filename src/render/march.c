#include "render/march.h"

#include "core/dist.h"

#include "core/mem.h"
#include "render/volume.h"
#include "render/loss.h"

#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

void nrf_march_free(nrf_march *m) {
    nrf_occgrid_free(&m->grid);
    void *b[] = {m->ray_off, m->ray_live, m->ray_cnt,  m->rgb,   m->depth,  m->opacity,
                 m->bg,      m->d_ray,    m->t,        m->xyz,   m->dir,    m->sigma,
                 m->col,     m->delta,    m->d_sig,    m->d_col, m->s_t,    m->s_T,
                 m->alive,   m->scratch,  m->dscratch, m->cond,  m->d_cond, m->d_xyz,
                 m->d_dir,   m->rgb_dif,  m->dif,      m->d_dif, m->cnt_all};
    for (size_t i = 0; i < sizeof b / sizeof *b; i++) nrf_free(b[i]);
    memset(m, 0, sizeof *m);
}

nrf_status nrf_march_init(nrf_march *m, nrf_field *f, const float aabb[6], int grid_res,
                          int contract, float near, float far, float dt, float cone, int max_rays,
                          int max_samples) {
    memset(m, 0, sizeof *m);
    NRF_TRY(nrf_occgrid_init(&m->grid, grid_res, aabb, contract));
    m->cone = cone;
    m->compact = 1;
    /* contracted space: the steps keep growing with t out to far (the contraction packs the
     * far shell into a few cells); a bounded box: at most 256 base steps */
    m->dt_max = cone <= 0 ? dt : contract ? 1e30f : 256.0f * dt;
    m->field = f;
    m->near = near;
    m->far = far;
    m->dt = dt;
    m->t_floor = 1e-4f;
    m->max_per_ray = 1024;
    m->max_rays = max_rays;
    m->max_samples = max_samples;
    size_t R = (size_t)max_rays, S = (size_t)max_samples;
    int ok = 1;
#define M_ALLOC(p, bytes) ok &= ((p) = nrf_alloc(bytes)) != NULL
    M_ALLOC(m->ray_off, sizeof(int) * R);
    M_ALLOC(m->ray_cnt, sizeof(int) * R);
    M_ALLOC(m->ray_live, sizeof(int) * R);
    M_ALLOC(m->rgb, sizeof(float) * 3 * R);
    M_ALLOC(m->depth, sizeof(float) * R);
    M_ALLOC(m->opacity, sizeof(float) * R);
    M_ALLOC(m->bg, sizeof(float) * 3 * R);
    M_ALLOC(m->d_ray, sizeof(float) * 3 * R);
    M_ALLOC(m->t, sizeof(float) * S);
    M_ALLOC(m->xyz, sizeof(float) * 3 * S);
    M_ALLOC(m->dir, sizeof(float) * 3 * S);
    M_ALLOC(m->sigma, sizeof(float) * S);
    M_ALLOC(m->col, sizeof(float) * 3 * S);
    M_ALLOC(m->delta, sizeof(float) * S);
    M_ALLOC(m->d_sig, sizeof(float) * S);
    M_ALLOC(m->d_col, sizeof(float) * 3 * S);
    m->scratch_threads = omp_get_max_threads();
    M_ALLOC(m->scratch, sizeof(float) * (size_t)m->max_per_ray * (size_t)m->scratch_threads);
    M_ALLOC(m->dscratch, sizeof(float) * 6 * (size_t)m->max_per_ray * (size_t)m->scratch_threads);
    if (f->cond_dim > 0) {
        M_ALLOC(m->cond, sizeof(float) * S * (size_t)f->cond_dim);
        M_ALLOC(m->d_cond, sizeof(float) * S * (size_t)f->cond_dim);
    }
#undef M_ALLOC
    if (!ok) {
        nrf_march_free(m);
        return nrf_fail(NRF_ERR_NOMEM, "renderer: out of memory for %d samples", max_samples);
    }
    nrf_status s = f->ops->reserve(f, max_samples);
    if (s != NRF_OK) nrf_march_free(m);
    return s;
}

/* The field on the first `total` samples, the codes of `n_rays` rays (laid out by ray_off and
 * ray_cnt; cam: their images, NULL: the render code) as its conditioning; train: a training
 * forward (the diffuse colours are kept with diffuse_on). */
static void field_forward(nrf_march *m, const float *P, int n_rays, const int *cam, int total,
                          int train) {
    nrf_field *f = m->field;
    nrf_field_aux aux;
    memset(&aux, 0, sizeof aux);
    if (m->app && m->cond) {
        nrf_appearance_fill(m->app, P, cam, n_rays, m->ray_off, m->ray_cnt, m->cond);
        aux.cond = m->cond;
    }
    if (m->input_grads) aux.d_xyz = m->d_xyz, aux.d_dir = m->d_dir; /* kept for backward */
    if (m->diffuse_on && train) aux.diffuse = m->dif;               /* training forwards only */
    f->aux = aux.cond || aux.d_xyz || aux.diffuse ? &aux : NULL;
    f->ops->forward(f, P, total, m->xyz, m->dir, m->sigma, m->col);
    f->aux = NULL;
}

/* Where the march of a ray starts and ends: [near, far] clipped to the aabb. */
static int ray_range(const nrf_march *m, const float *o, const float *d, float *t0, float *t1) {
    float a = m->near, b = m->far;
    if (!m->grid.contract && !nrf_ray_aabb(m->grid.aabb, o, d, &a, &b)) return 0;
    if (a < m->near) a = m->near;
    if (b > m->far) b = m->far;
    if (!(b > a)) return 0;
    *t0 = a;
    *t1 = b;
    return 1;
}

/* The sample counts of every ray of the batch, this rank's among them, into m->cnt_all. */
static nrf_status shared_counts(nrf_march *m, int n) {
    if (m->n_all > m->max_rays || m->ray0 + (uint64_t)n > (uint64_t)m->n_all)
        return nrf_fail(NRF_ERR_ARG, "a share of %d rays from %llu in a batch of %d", n,
                        (unsigned long long)m->ray0, m->n_all);
    if (!m->cnt_all && !(m->cnt_all = nrf_alloc(sizeof(int) * (size_t)m->max_rays)))
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the batch's sample counts");
    memcpy(m->cnt_all + m->ray0, m->ray_cnt, sizeof(int) * (size_t)n);
    return nrf_dist_allgather_i32(m->cnt_all, (size_t)m->n_all);
}

/* The per-ray state of rounds of marching (inference, and the training probe) for n rays. */
static nrf_status reserve_rounds(nrf_march *m, int n) {
    if (m->inf_cap >= n) return NRF_OK;
    nrf_free(m->s_t);
    nrf_free(m->s_T);
    nrf_free(m->alive);
    m->s_t = nrf_alloc(sizeof(float) * 2 * (size_t)n);
    m->s_T = nrf_alloc(sizeof(float) * (size_t)n);
    m->alive = nrf_alloc(sizeof(int) * (size_t)n);
    if (!m->s_t || !m->s_T || !m->alive) {
        m->inf_cap = 0;
        return nrf_fail(NRF_ERR_NOMEM, "renderer: out of memory for %d rays", n);
    }
    m->inf_cap = n;
    return NRF_OK;
}

/* One round of marching: up to K steps (and with used, at most max_per_ray - used[r] in all) for
 * each of the first rays_now rays of m->alive from s_t (advanced past them), laid out ray after ray
 * in m->t and m->delta (ray i of the round from ray_off[i], cnt[i] samples) with their positions in
 * m->xyz and, with dirs, directions in m->dir. The steps are marched into the per-sample buffers
 * of the gradients (unused at that point), then gathered. Returns the round's samples. */
static int march_round(nrf_march *m, int rays_now, int K, const float *o, const float *d,
                       const float *t_end, const int *used, int *cnt, int dirs) {
    float *st = m->d_col, *sd = m->d_col + (size_t)m->max_samples;
#pragma omp parallel for schedule(static)
    for (int i = 0; i < rays_now; i++) {
        int r = m->alive[i],
            k = used && m->max_per_ray - used[r] < K ? m->max_per_ray - used[r] : K;
        float tn;
        cnt[i] =
            nrf_occgrid_march(&m->grid, o + 3 * r, d + 3 * r, m->s_t[r], t_end[r], m->dt, m->cone,
                              m->dt_max, k, st + (size_t)i * K, sd + (size_t)i * K, &tn);
        m->s_t[r] = tn;
    }
    int total = 0;
    for (int i = 0; i < rays_now; i++) m->ray_off[i] = total, total += cnt[i];
#pragma omp parallel for schedule(static)
    for (int i = 0; i < rays_now; i++) {
        int r = m->alive[i];
        const float *oi = o + 3 * r, *di = d + 3 * r;
        for (int j = 0, s = m->ray_off[i]; j < cnt[i]; j++, s++) {
            float t = m->t[s] = st[(size_t)i * K + j];
            m->delta[s] = sd[(size_t)i * K + j];
            for (int k = 0; k < 3; k++) {
                m->xyz[3 * (size_t)s + k] = oi[k] + t * di[k];
                if (dirs) m->dir[3 * (size_t)s + k] = di[k];
            }
        }
    }
    return total;
}

/* The training march's counting pass with compaction: every ray's samples up to where its
 * transmittance falls below the floor (instant-ngp's early termination), found by marching in
 * rounds of a few steps per ray and evaluating only the density; a ray leaves once it stops.
 * The live counts go to ray_cnt (the fill pass marches those samples again: the same ones, as
 * a march resumes exactly where it stopped). Returns the samples evaluated, -1 on failure. */
static long probe_counts(nrf_march *m, const float *P, int n, const float *o, const float *d,
                         uint64_t seed) {
    if (reserve_rounds(m, n) != NRF_OK) return -1;
    float *t_end = m->s_t + n;
    int n_alive = 0;
    for (int r = 0; r < n; r++) {
        float t0, t1;
        m->ray_cnt[r] = 0;
        m->s_T[r] = 1.0f;
        if (!ray_range(m, o + 3 * r, d + 3 * r, &t0, &t1)) continue;
        nrf_rng rng;
        nrf_rng_init(&rng, seed, m->ray0 + (uint64_t)r);
        m->s_t[r] = t0 + nrf_rng_f32(&rng) * nrf_march_dt(t0, m->dt, m->cone, m->dt_max);
        t_end[r] = t1;
        m->alive[n_alive++] = r;
    }
    long probed = 0;
    int cap = m->max_samples;
    while (n_alive > 0) {
        int K = cap / n_alive;
        if (K < 1) K = 1;
        if (K > 16) K = 16;
        int rays_now = n_alive < cap / K ? n_alive : cap / K;
        int total = march_round(m, rays_now, K, o, d, t_end, m->ray_cnt, m->ray_live, 0);
        if (total > 0) m->field->ops->density(m->field, P, total, m->xyz, m->sigma);
        probed += total;
#pragma omp parallel for schedule(static)
        for (int i = 0; i < rays_now; i++) {
            int r = m->alive[i], c = m->ray_live[i], j = 0;
            const float *sg = m->sigma + m->ray_off[i], *dl = m->delta + m->ray_off[i];
            float T = m->s_T[r];
            for (; j < c && T >= m->t_floor; j++) T *= expf(-sg[j] * dl[j]);
            m->ray_cnt[r] += j;
            m->s_T[r] = T;
            m->ray_live[i] = j == c && T >= m->t_floor && m->s_t[r] < t_end[r] &&
                             m->ray_cnt[r] < m->max_per_ray; /* goes on */
        }
        int kept = 0;
        for (int i = 0; i < n_alive; i++)
            if (i >= rays_now || m->ray_live[i]) m->alive[kept++] = m->alive[i];
        n_alive = kept;
    }
    return probed;
}

int nrf_march_forward_train(nrf_march *m, const float *P, int n, const float *o, const float *d,
                            const float *bg, uint64_t seed) {
    NRF_ASSERT(n <= m->max_rays);
    float dt = m->dt;
    long probed = -1;
    if (m->compact && m->field->ops->density) probed = probe_counts(m, P, n, o, d, seed);
        /* pass 1: count (what the probe did not) */
#pragma omp parallel if (probed < 0)
    if (probed < 0) {
        /* counting pass: positions go to this thread's scratch slice */
        int tid = omp_get_thread_num();
        NRF_ASSERT(tid < m->scratch_threads);
        float *tmp = m->scratch + (size_t)tid * m->max_per_ray;
#pragma omp for schedule(static)
        for (int r = 0; r < n; r++) {
            float t0, t1, tn;
            m->ray_cnt[r] = 0;
            if (!ray_range(m, o + 3 * r, d + 3 * r, &t0, &t1)) continue;
            nrf_rng rng;
            nrf_rng_init(&rng, seed, m->ray0 + (uint64_t)r);
            float start = t0 + nrf_rng_f32(&rng) * nrf_march_dt(t0, dt, m->cone, m->dt_max);
            m->ray_cnt[r] = nrf_occgrid_march(&m->grid, o + 3 * r, d + 3 * r, start, t1, dt,
                                              m->cone, m->dt_max, m->max_per_ray, tmp, NULL, &tn);
        }
    }
    int total = 0;
    m->n_dropped = 0;
    if (m->n_all > n && shared_counts(m, n) == NRF_OK) {
        /* a rank's share: rays are dropped as the whole batch on one process would drop them */
        int all = 0;
        for (int i = 0; i < m->n_all; i++) {
            int c = m->cnt_all[i], r = i - (int)m->ray0, mine = r >= 0 && r < n;
            if (all + c > m->max_samples) {
                c = 0;
                if (mine) m->ray_cnt[r] = 0, m->n_dropped++;
            }
            all += c;
            if (mine) m->ray_off[r] = total, total += c;
        }
    } else {
        for (int r = 0; r < n; r++) {
            if (total + m->ray_cnt[r] > m->max_samples) m->ray_cnt[r] = 0, m->n_dropped++;
            m->ray_off[r] = total;
            total += m->ray_cnt[r];
        }
    }
    if (m->strict && m->n_dropped > 0) return -1;
        /* pass 2: fill */
#pragma omp parallel for schedule(static)
    for (int r = 0; r < n; r++) {
        if (!m->ray_cnt[r]) continue;
        float t0 = 0, t1 = 0, tn;
        ray_range(m, o + 3 * r, d + 3 * r, &t0, &t1);
        nrf_rng rng;
        nrf_rng_init(&rng, seed, m->ray0 + (uint64_t)r);
        float start = t0 + nrf_rng_f32(&rng) * nrf_march_dt(t0, dt, m->cone, m->dt_max);
        int off = m->ray_off[r];
        int c = nrf_occgrid_march(&m->grid, o + 3 * r, d + 3 * r, start, t1, dt, m->cone, m->dt_max,
                                  m->ray_cnt[r], m->t + off, m->delta + off, &tn);
        NRF_ASSERT(c == m->ray_cnt[r]);
        for (int j = 0; j < c; j++) {
            size_t s = (size_t)off + j;
            for (int k = 0; k < 3; k++) {
                m->xyz[3 * s + k] = o[3 * r + k] + m->t[s] * d[3 * r + k];
                m->dir[3 * s + k] = d[3 * r + k];
            }
        }
    }
    m->n_rays = n;
    m->n_samples = total;
    memcpy(m->bg, bg, sizeof(float) * 3 * (size_t)n);
    if (total > 0) field_forward(m, P, n, m->cam, total, 1);
    m->n_marched = probed >= 0 ? (int)probed : total;
    m->n_live = total;
    m->field->aux = NULL;
#pragma omp parallel for schedule(static)
    for (int r = 0; r < n; r++) {
        size_t off = (size_t)m->ray_off[r];
        nrf_composite_forward(m->ray_cnt[r], m->sigma + off, m->col + 3 * off, m->t + off,
                              m->delta + off, bg + 3 * r, m->rgb + 3 * r, m->depth + r,
                              m->opacity + r, NULL);
        if (m->diffuse_on) {
            float dd, op;
            nrf_composite_forward(m->ray_cnt[r], m->sigma + off, m->dif + 3 * off, m->t + off,
                                  m->delta + off, bg + 3 * r, m->rgb_dif + 3 * r, &dd, &op, NULL);
        }
    }
    return m->n_marched;
}

/* Normalised distance of ray distance t (render/proposal.h's spacing): with g0, g1 the
 * spacing of near and far. */
static float s_of(int contract, float g0, float g1, float t) {
    return (nrf_spacing_g(contract, t) - g0) / (g1 - g0);
}

void nrf_march_backward(nrf_march *m, const float *P, float *dP, const float *d_rgb) {
    /* d_rgb [n_rays][3] -> dP += */
    double ld = 0, lo = 0;
    int n = m->n_rays, ct = m->grid.contract;
    float g0 = nrf_spacing_g(ct, m->near), g1 = nrf_spacing_g(ct, m->far);
#pragma omp parallel reduction(+ : ld, lo)
    {
        float *sc = m->dscratch + (size_t)omp_get_thread_num() * 6 * (size_t)m->max_per_ray;
#pragma omp for schedule(static)
        for (int r = 0; r < n; r++) {
            size_t off = (size_t)m->ray_off[r];
            int c = m->ray_cnt[r];
            nrf_composite_backward(c, m->sigma + off, m->col + 3 * off, m->delta + off,
                                   m->bg + 3 * r, d_rgb + 3 * r, m->d_sig + off,
                                   m->d_col + 3 * off);
            if (m->w_dist > 0 && c > 0 && c <= m->max_per_ray) {
                float *mid = sc, *wd = sc + m->max_per_ray, *w = wd + m->max_per_ray,
                      *g = w + m->max_per_ray;
                float T = 1.0f;
                for (int j = 0; j < c; j++) {
                    float t = m->t[off + j], dl = m->delta[off + j];
                    float a = s_of(ct, g0, g1, t - 0.5f * dl), b = s_of(ct, g0, g1, t + 0.5f * dl);
                    mid[j] = 0.5f * (a + b);
                    wd[j] = b - a;
                    float al = 1.0f - expf(-m->sigma[off + j] * dl);
                    w[j] = T * al;
                    T *= 1.0f - al;
                }
                ld += nrf_distortion_loss_iv(c, mid, wd, w, g);
                float sc2 = m->w_dist / (float)n;
                for (int j = 0; j < c; j++) g[j] *= sc2;
                nrf_weights_backward(c, m->sigma + off, m->delta + off, g, m->d_sig + off);
            }
            if (m->w_occ > 0 && c > 0 && c <= m->max_per_ray) {
                /* L = w_occ / n sum_{t_j < range} w_j: only the first k samples take part */
                int k = 0;
                while (k < c && m->t[off + k] < m->occ_range) k++;
                if (k > 0) {
                    float *g = sc + 4 * (size_t)m->max_per_ray, T = 1.0f, sw = 0;
                    for (int j = 0; j < k; j++) {
                        float al = 1.0f - expf(-m->sigma[off + j] * m->delta[off + j]);
                        sw += T * al;
                        T *= 1.0f - al;
                        g[j] = m->w_occ / (float)n;
                    }
                    lo += sw;
                    nrf_weights_backward(k, m->sigma + off, m->delta + off, g, m->d_sig + off);
                }
            }
            if (m->diffuse_on && m->d_ray_dif && c > 0 && c <= m->max_per_ray) {
                const float *gd = m->d_ray_dif + 3 * r;
                if (gd[0] != 0.0f || gd[1] != 0.0f || gd[2] != 0.0f) {
                    float *ds = sc + 5 * (size_t)m->max_per_ray;
                    nrf_composite_backward(c, m->sigma + off, m->dif + 3 * off, m->delta + off,
                                           m->bg + 3 * r, gd, ds, m->d_dif + 3 * off);
                    for (int j = 0; j < c; j++) m->d_sig[off + j] += ds[j];
                } else {
                    memset(m->d_dif + 3 * off, 0, sizeof(float) * 3 * (size_t)c);
                }
            } else if (m->diffuse_on) {
                memset(m->d_dif + 3 * off, 0, sizeof(float) * 3 * (size_t)c);
            }
            if (m->d_depth && m->d_depth[r] != 0.0f && c > 0 && c <= m->max_per_ray) {
                /* depth = sum_j w_j t_j: dL/dw_j = dL/ddepth t_j */
                float *g = sc + 4 * (size_t)m->max_per_ray;
                for (int j = 0; j < c; j++) g[j] = m->d_depth[r] * m->t[off + j];
                nrf_weights_backward(c, m->sigma + off, m->delta + off, g, m->d_sig + off);
            }
        }
    }
    m->loss_dist = n > 0 ? ld / n : 0;
    m->loss_occ = n > 0 ? lo / n : 0;
    if (m->n_samples <= 0) return;
    nrf_field *f = m->field;
    nrf_field_aux aux;
    memset(&aux, 0, sizeof aux);
    int codes = m->app && m->d_cond;
    NRF_ASSERT(dP || codes);
    if (codes) aux.d_cond = m->d_cond;
    if (m->input_grads) aux.d_xyz = m->d_xyz, aux.d_dir = m->d_dir;
    if (m->diffuse_on && m->d_ray_dif && dP) aux.d_diffuse = m->d_dif;
    f->aux = aux.d_cond || aux.d_xyz || aux.d_diffuse ? &aux : NULL;
    f->ops->backward(f, P, dP, m->n_samples, m->d_sig, m->d_col);
    f->aux = NULL;
    if (codes)
        nrf_appearance_scatter(m->app, dP, m->cam, m->n_rays, m->ray_off, m->ray_cnt, m->d_cond);
}

nrf_status nrf_march_diffuse(nrf_march *m, int on) {
    if (!m->field->diffuse_feat) on = 0;
    if (on && !m->dif) {
        m->rgb_dif = nrf_alloc(sizeof(float) * 3 * (size_t)m->max_rays);
        m->dif = nrf_alloc(sizeof(float) * 3 * (size_t)m->max_samples);
        m->d_dif = nrf_alloc(sizeof(float) * 3 * (size_t)m->max_samples);
        if (!m->rgb_dif || !m->dif || !m->d_dif) {
            nrf_free(m->rgb_dif);
            nrf_free(m->dif);
            nrf_free(m->d_dif);
            m->rgb_dif = m->dif = m->d_dif = NULL;
            return nrf_fail(NRF_ERR_NOMEM, "renderer: out of memory for the diffuse colours");
        }
    }
    m->diffuse_on = on;
    return NRF_OK;
}

nrf_status nrf_march_input_grads(nrf_march *m, int on) {
    if (on && !m->d_xyz) {
        m->d_xyz = nrf_alloc(sizeof(float) * 3 * (size_t)m->max_samples);
        m->d_dir = nrf_alloc(sizeof(float) * 3 * (size_t)m->max_samples);
        if (!m->d_xyz || !m->d_dir) {
            nrf_free(m->d_xyz);
            nrf_free(m->d_dir);
            m->d_xyz = m->d_dir = NULL;
            return nrf_fail(NRF_ERR_NOMEM, "renderer: out of memory for input gradients");
        }
    }
    if (on && !m->field->input_grads)
        return nrf_fail(NRF_ERR_ARG, "field %s has no input gradients", m->field->ops->name);
    m->input_grads = on;
    m->aux = (nrf_field_aux){.d_xyz = on ? m->d_xyz : NULL, .d_dir = on ? m->d_dir : NULL};
    return NRF_OK;
}

void nrf_rays_input_grads(int n, const int *off, const int *cnt, const float *t, const float *d_xyz,
                          const float *d_dir, float *d_o, float *d_d) {
    /* per-sample [S][3] -> per-ray d_o, d_d [n][3] */
#pragma omp parallel for schedule(static) if (n >= 1024)
    for (int r = 0; r < n; r++) {
        float go[3] = {0, 0, 0}, gd[3] = {0, 0, 0};
        for (int j = 0; j < cnt[r]; j++) {
            size_t s = (size_t)off[r] + j;
            for (int k = 0; k < 3; k++) {
                float gx = d_xyz ? d_xyz[3 * s + k] : 0.0f;
                go[k] += gx;
                gd[k] += t[s] * gx + (d_dir ? d_dir[3 * s + k] : 0.0f);
            }
        }
        for (int k = 0; k < 3; k++) {
            if (d_o) d_o[3 * r + k] = go[k];
            if (d_d) d_d[3 * r + k] = gd[k];
        }
    }
}

void nrf_march_backward_rays(nrf_march *m, const float *P, float *dP, const float *d_rgb,
                             float *d_o, float *d_d) {
    if (!m->input_grads) {
        nrf_march_backward(m, P, dP, d_rgb);
        if (d_o) memset(d_o, 0, sizeof(float) * 3 * (size_t)m->n_rays);
        if (d_d) memset(d_d, 0, sizeof(float) * 3 * (size_t)m->n_rays);
        return;
    }
    nrf_march_backward(m, P, dP, d_rgb);
    nrf_rays_input_grads(m->n_rays, m->ray_off, m->ray_cnt, m->t,
                         m->n_samples > 0 ? m->d_xyz : NULL, m->n_samples > 0 ? m->d_dir : NULL,
                         d_o, d_d);
}

nrf_status nrf_march_render(nrf_march *m, const float *P, int n, const float *o, const float *d,
                            const float bg[3], float *rgb, float *depth, float *opacity) {
    NRF_TRY(reserve_rounds(m, n));
    float *t_end = m->s_t + n;
    int n_alive = 0;
    for (int r = 0; r < n; r++) {
        float t0, t1;
        rgb[3 * r] = rgb[3 * r + 1] = rgb[3 * r + 2] = 0;
        depth[r] = 0;
        m->s_T[r] = 1.0f;
        if (ray_range(m, o + 3 * r, d + 3 * r, &t0, &t1)) {
            /* half a step in: the same lattice the training jitter averages over */
            m->s_t[r] = t0 + 0.5f * nrf_march_dt(t0, m->dt, m->cone, m->dt_max);
            t_end[r] = t1;
            m->alive[n_alive++] = r;
        }
    }
    int cap = m->max_samples;
    while (n_alive > 0) {
        int K = cap / n_alive;
        if (K < 1) K = 1;
        if (K > 16) K = 16;
        int rays_now = n_alive < cap ? n_alive : cap;
        if (rays_now > m->max_rays) rays_now = m->max_rays;
        int total = march_round(m, rays_now, K, o, d, t_end, NULL, m->ray_cnt, 1);
        if (total > 0) field_forward(m, P, rays_now, NULL, total, 0);
#pragma omp parallel for schedule(static)
        for (int i = 0; i < rays_now; i++) {
            int r = m->alive[i];
            float T = m->s_T[r];
            for (int j = 0; j < m->ray_cnt[i]; j++) {
                int s = m->ray_off[i] + j;
                float a = 1.0f - expf(-m->sigma[s] * m->delta[s]);
                float w = T * a;
                rgb[3 * r] += w * m->col[3 * s];
                rgb[3 * r + 1] += w * m->col[3 * s + 1];
                rgb[3 * r + 2] += w * m->col[3 * s + 2];
                depth[r] += w * m->t[s];
                T *= 1.0f - a;
            }
            m->s_T[r] = T;
            m->ray_live[i] = T > m->t_floor && m->s_t[r] < t_end[r]; /* goes on */
        }
        /* rays not processed this round (beyond capacity) stay alive */
        int kept = 0;
        for (int i = 0; i < n_alive; i++)
            if (i >= rays_now || m->ray_live[i]) m->alive[kept++] = m->alive[i];
        n_alive = kept;
    }
    for (int r = 0; r < n; r++) {
        float T = m->s_T[r];
        for (int c = 0; c < 3; c++) rgb[3 * r + c] += T * bg[c];
        if (opacity) opacity[r] = 1.0f - T;
    }
    return NRF_OK;
}
