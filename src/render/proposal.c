#include "render/proposal.h"

#include "core/log.h"
#include "core/mem.h"
#include "core/rng.h"
#include "render/volume.h"
#include "scene/space.h"
#include "render/loss.h"

#include <math.h>
#include <omp.h>
#include <string.h>

const char *const nrf_proposal_stage_names[NRF_PROP_STAGES] = {
    "sampling",       "proposal forward",  "field forward", "composite + losses",
    "field backward", "proposal backward", "other"};

float nrf_proposal_s_of_t(const nrf_proposal *p, float t) {
    return (nrf_spacing_g(p->contract, t) - p->g0) / (p->g1 - p->g0);
}

float nrf_proposal_t_of_s(const nrf_proposal *p, float s) {
    return nrf_spacing_t(p->contract, p->g0 + s * (p->g1 - p->g0));
}

void nrf_proposal_free(nrf_proposal *p) {
    for (int l = 0; l <= NRF_PROP_MAX_LEVELS; l++) {
        nrf_free(p->s[l]);
        nrf_free(p->t[l]);
        nrf_free(p->delta[l]);
        nrf_free(p->sigma[l]);
        nrf_free(p->w[l]);
        nrf_free(p->d_sig[l]);
    }
    void *b[] = {p->xyz_c, p->sig_c, p->keep,  p->occ,     p->xyz, p->dir,    p->col,
                 p->d_col, p->rgb,   p->depth, p->opacity, p->bg,  p->scratch};
    for (size_t i = 0; i < sizeof b / sizeof *b; i++) nrf_free(b[i]);
    memset(p, 0, sizeof *p);
}

nrf_status nrf_proposal_init(nrf_proposal *p, nrf_field *field, nrf_field *const *prop, int levels,
                             const int *ns, float near, float far, int contract,
                             const float aabb[6], int max_rays) {
    memset(p, 0, sizeof *p);
    if (levels < 1 || levels > NRF_PROP_MAX_LEVELS)
        return nrf_fail(NRF_ERR_ARG, "proposal sampler: %d levels (1 or 2)", levels);
    int most = 0;
    for (int l = 0; l <= levels; l++) {
        if (ns[l] < 1 || ns[l] > 4096)
            return nrf_fail(NRF_ERR_ARG, "proposal sampler: %d samples per ray at level %d", ns[l],
                            l);
        if (ns[l] > most) most = ns[l];
        p->ns[l] = ns[l];
    }
    if (!(near > 0) || !(far > near) || max_rays < 1)
        return nrf_fail(NRF_ERR_ARG, "proposal sampler: bad range %g..%g", near, far);
    p->levels = levels;
    p->field = field;
    for (int l = 0; l < levels; l++) p->prop[l] = prop[l];
    p->near = near;
    p->far = far;
    p->contract = contract;
    memcpy(p->aabb, aabb, sizeof p->aabb);
    memcpy(p->aabb, aabb, sizeof p->aabb);
    p->g0 = nrf_spacing_g(contract, near);
    p->g1 = nrf_spacing_g(contract, far);
    p->max_rays = max_rays;
    p->anneal = 1.0f;
    p->pad = 0.01f;
    size_t R = (size_t)max_rays;
    int ok = 1;
#define P_ALLOC(ptr, count) ok &= ((ptr) = nrf_alloc(sizeof(float) * (count))) != NULL
    for (int l = 0; l <= levels; l++) {
        size_t N = (size_t)ns[l];
        P_ALLOC(p->s[l], R * (N + 1));
        P_ALLOC(p->t[l], R * N);
        P_ALLOC(p->delta[l], R * N);
        P_ALLOC(p->sigma[l], R * N);
        P_ALLOC(p->w[l], R * N);
        P_ALLOC(p->d_sig[l], R * N);
    }
    size_t Nf = (size_t)ns[levels];
    P_ALLOC(p->xyz, 3 * R * (size_t)most);
    P_ALLOC(p->xyz_c, 3 * R * (size_t)most);
    P_ALLOC(p->sig_c, R * (size_t)most);
    ok &= (p->keep = nrf_alloc(sizeof(int) * (R * (size_t)most + R + 1))) != NULL;
    P_ALLOC(p->dir, 3 * R * Nf);
    P_ALLOC(p->col, 3 * R * Nf);
    P_ALLOC(p->d_col, 3 * R * Nf);
    P_ALLOC(p->rgb, 3 * R);
    P_ALLOC(p->depth, R);
    P_ALLOC(p->opacity, R);
    P_ALLOC(p->bg, 3 * R);
    p->threads = omp_get_max_threads();
    p->stride = most + 2;
    P_ALLOC(p->scratch, (size_t)p->threads * (size_t)p->stride);
#undef P_ALLOC
    if (!ok) {
        nrf_proposal_free(p);
        return nrf_fail(NRF_ERR_NOMEM, "proposal sampler: out of memory for %d rays", max_rays);
    }
    nrf_status st = field->ops->reserve(field, (int)(R * Nf));
    for (int l = 0; l < levels && st == NRF_OK; l++)
        st = prop[l]->ops->reserve(prop[l], (int)(R * (size_t)ns[l]));
    if (st != NRF_OK) nrf_proposal_free(p);
    return st;
}

/* New edges out [m+1] from the weights w [n] on edges e [n+1]: the weights raised to anneal,
 * padded, normalised into a CDF and inverted at m+1 sorted positions u (nerfstudio's
 * PDFSampler). Training: stratified u_k = (k + rand) / (m+1); otherwise u_k = k / m. */
static void sample_pdf(const float *e, const float *w, int n, int m, float anneal, float pad,
                       nrf_rng *rng, float *cdf, float *out) {
    double sum = 0;
    cdf[0] = 0;
    for (int i = 0; i < n; i++) {
        float wi = anneal == 1.0f ? w[i] : powf(w[i] > 0 ? w[i] : 0.0f, anneal);
        sum += wi + pad;
        cdf[i + 1] = (float)sum;
    }
    float inv = sum > 0 ? (float)(1.0 / sum) : 0.0f;
    for (int i = 1; i <= n; i++) {
        float c = cdf[i] * inv;
        cdf[i] = c < 1.0f ? c : 1.0f;
    }
    cdf[n] = 1.0f;
    int j = 0; /* cdf[j] <= u < cdf[j+1] */
    for (int k = 0; k <= m; k++) {
        float u = rng ? ((float)k + nrf_rng_f32(rng)) / (float)(m + 1) : (float)k / (float)m;
        if (u > 1.0f) u = 1.0f;
        while (j < n - 1 && cdf[j + 1] <= u) j++;
        float c0 = cdf[j], c1 = cdf[j + 1];
        float f = c1 > c0 ? (u - c0) / (c1 - c0) : 0.0f;
        f = f < 0 ? 0 : f > 1 ? 1 : f;
        out[k] = e[j] + f * (e[j + 1] - e[j]);
    }
    /* keep the edges nondecreasing and inside [0, 1] */
    out[0] = out[0] < 0 ? 0 : out[0];
    for (int k = 1; k <= m; k++)
        if (out[k] < out[k - 1]) out[k] = out[k - 1];
}

/* Midpoints, lengths and positions of one ray's intervals at level l. */
static void place(nrf_proposal *p, int l, int r, const float *o, const float *d) {
    int N = p->ns[l];
    const float *s = p->s[l] + (size_t)r * (N + 1);
    float *t = p->t[l] + (size_t)r * N, *dl = p->delta[l] + (size_t)r * N;
    float *xyz = p->xyz + 3 * (size_t)r * N;
    float ta = nrf_proposal_t_of_s(p, s[0]);
    for (int i = 0; i < N; i++) {
        float tb = nrf_proposal_t_of_s(p, s[i + 1]);
        t[i] = 0.5f * (ta + tb);
        dl[i] = tb - ta;
        for (int k = 0; k < 3; k++) xyz[3 * i + k] = o[k] + t[i] * d[k];
        ta = tb;
    }
}

/* Weights of one ray's intervals at level l from its densities. */
static void weights(nrf_proposal *p, int l, int r) {
    int N = p->ns[l];
    const float *sg = p->sigma[l] + (size_t)r * N, *dl = p->delta[l] + (size_t)r * N;
    float *w = p->w[l] + (size_t)r * N;
    float T = 1.0f;
    for (int i = 0; i < N; i++) {
        float a = 1.0f - expf(-sg[i] * dl[i]);
        w[i] = T * a;
        T *= 1.0f - a;
    }
}

void nrf_proposal_forward(nrf_proposal *p, const float *P, const float *const *PP, int n,
                          const float *o, const float *d, const float *bg, int train,
                          uint64_t seed) {
    NRF_ASSERT(n <= p->max_rays);
    p->n_rays = n;
    memcpy(p->bg, bg, sizeof(float) * 3 * (size_t)n);
    double t0 = nrf_now();
    for (int l = 0; l <= p->levels; l++) {
        int N = p->ns[l];
#pragma omp parallel
        {
            float *c = p->scratch + (size_t)omp_get_thread_num() * (size_t)p->stride;
#pragma omp for schedule(static)
            for (int r = 0; r < n; r++) {
                nrf_rng rng;
                nrf_rng_init(&rng, seed, ((uint64_t)l << 40) ^ (uint64_t)r);
                float *s = p->s[l] + (size_t)r * (N + 1);
                if (l == 0) {
                    /* even intervals; training: each inner edge jittered between the
                     * neighbouring midpoints (nerfstudio's stratified uniform sampler) */
                    for (int i = 0; i <= N; i++) {
                        float e = (float)i / (float)N;
                        if (train) {
                            float lo = i > 0 ? e - 0.5f / (float)N : 0.0f;
                            float hi = i < N ? e + 0.5f / (float)N : 1.0f;
                            e = lo + (hi - lo) * nrf_rng_f32(&rng);
                        }
                        s[i] = e;
                    }
                } else {
                    int Np = p->ns[l - 1];
                    sample_pdf(p->s[l - 1] + (size_t)r * (Np + 1), p->w[l - 1] + (size_t)r * Np, Np,
                               N, p->anneal, p->pad, train ? &rng : NULL, c, s);
                }
                place(p, l, r, o + 3 * (size_t)r, d + 3 * (size_t)r);
                if (l == p->levels)
                    for (int i = 0; i < N; i++)
                        memcpy(p->dir + 3 * ((size_t)r * N + i), d + 3 * (size_t)r,
                               sizeof(float) * 3);
            }
        }
        int total = n * N;
        double t1 = nrf_now();
        if (train) p->stage_s[0] += t1 - t0;
        t0 = t1;
        if (l < p->levels) {
            nrf_field *f = p->prop[l];
            if (train)
                f->ops->forward(f, PP[l], total, p->xyz, NULL, p->sigma[l], NULL);
            else
                f->ops->density(f, PP[l], total, p->xyz, p->sigma[l]);
#pragma omp parallel for schedule(static)
            for (int r = 0; r < n; r++) weights(p, l, r);
            t1 = nrf_now();
            if (train) p->stage_s[1] += t1 - t0;
            t0 = t1;
        } else {
            nrf_field *f = p->field;
            f->ops->forward(f, P, total, p->xyz, p->dir, p->sigma[l], p->col);
            t1 = nrf_now();
            if (train) p->stage_s[2] += t1 - t0;
            t0 = t1;
#pragma omp parallel for schedule(static)
            for (int r = 0; r < n; r++) {
                size_t off = (size_t)r * N;
                nrf_composite_forward(N, p->sigma[l] + off, p->col + 3 * off, p->t[l] + off,
                                      p->delta[l] + off, p->bg + 3 * (size_t)r,
                                      p->rgb + 3 * (size_t)r, p->depth + r, p->opacity + r,
                                      p->w[l] + off);
            }
        }
    }
}

#define T_FLOOR 1e-4f

/* Zeroes the gradients of the samples of one ray after its transmittance falls below T_FLOOR. */
static void zero_dead(int n, const float *sigma, const float *delta, float *d_sig, float *d_col) {
    float T = 1.0f;
    int i = 0;
    for (; i < n && T >= T_FLOOR; i++) T *= expf(-sigma[i] * delta[i]);
    for (; i < n; i++) {
        d_sig[i] = 0.0f;
        if (d_col) d_col[3 * i] = d_col[3 * i + 1] = d_col[3 * i + 2] = 0.0f;
    }
}

void nrf_proposal_backward(nrf_proposal *p, const float *P, const float *const *PP, float *dP,
                           float *const *dPP, const float *d_rgb, float w_dist, float w_inter) {
    int n = p->n_rays, L = p->levels, Nf = p->ns[L];
    double ld = 0, li = 0, t0 = nrf_now();
#pragma omp parallel reduction(+ : ld, li)
    {
        float *g = p->scratch + (size_t)omp_get_thread_num() * (size_t)p->stride;
#pragma omp for schedule(static)
        for (int r = 0; r < n; r++) {
            size_t off = (size_t)r * Nf;
            const float *sf = p->s[L] + (size_t)r * (Nf + 1), *wf = p->w[L] + off;
            float *dsf = p->d_sig[L] + off;
            nrf_composite_backward(Nf, p->sigma[L] + off, p->col + 3 * off, p->delta[L] + off,
                                   p->bg + 3 * (size_t)r, d_rgb + 3 * (size_t)r, dsf,
                                   p->d_col + 3 * off);
            if (w_dist > 0) {
                ld += nrf_distortion_loss(Nf, sf, wf, g);
                float sc = w_dist / (float)n;
                for (int i = 0; i < Nf; i++) g[i] *= sc;
                nrf_weights_backward(Nf, p->sigma[L] + off, p->delta[L] + off, g, dsf);
            } else {
                ld += nrf_distortion_loss(Nf, sf, wf, NULL);
            }
            /* past the transmittance floor a sample changes the colour by less than 1e-4:
             * its gradient is dropped, so it costs the field's tables nothing (as the
             * occupancy-grid marcher's compaction) */
            zero_dead(Nf, p->sigma[L] + off, p->delta[L] + off, dsf, p->d_col + 3 * off);
            for (int l = 0; l < L; l++) {
                int Np = p->ns[l];
                size_t op = (size_t)r * Np;
                float *dsp = p->d_sig[l] + op;
                li += nrf_interlevel_loss(Nf, sf, wf, Np, p->s[l] + (size_t)r * (Np + 1),
                                          p->w[l] + op, g);
                float sc = w_inter / ((float)n * (float)Nf);
                for (int i = 0; i < Np; i++) g[i] *= sc, dsp[i] = 0.0f;
                nrf_weights_backward(Np, p->sigma[l] + op, p->delta[l] + op, g, dsp);
                zero_dead(Np, p->sigma[l] + op, p->delta[l] + op, dsp, NULL);
            }
        }
    }
    p->loss_dist = ld / (n > 0 ? n : 1);
    p->loss_inter = li / ((double)(n > 0 ? n : 1) * Nf);
    double t1 = nrf_now();
    p->stage_s[3] += t1 - t0;
    if (n <= 0) return;
    p->field->ops->backward(p->field, P, dP, n * Nf, p->d_sig[L], p->d_col);
    double t2 = nrf_now();
    p->stage_s[4] += t2 - t1;
    for (int l = 0; l < L; l++)
        p->prop[l]->ops->backward(p->prop[l], PP[l], dPP[l], n * p->ns[l], p->d_sig[l], NULL);
    p->stage_s[5] += nrf_now() - t2;
}

/* ---------------------------------------------------------------- inference ---------- */

nrf_status nrf_proposal_build_occupancy(nrf_proposal *p, const float *P0, int res,
                                        float threshold) {
    if (res < 8 || res > 512 || res % 8)
        return nrf_fail(NRF_ERR_ARG, "proposal occupancy: resolution %d", res);
    size_t cells = (size_t)res * res * res;
    if (p->occ_res != res) {
        nrf_free(p->occ);
        p->occ = nrf_alloc(cells);
        if (!p->occ) {
            p->occ_res = 0;
            return nrf_fail(NRF_ERR_NOMEM, "proposal occupancy: out of memory");
        }
        p->occ_res = res;
    }
    uint8_t *hit = nrf_alloc(cells);
    if (!hit) return nrf_fail(NRF_ERR_NOMEM, "proposal occupancy: out of memory");
    memset(hit, 0, cells);
    /* 8 points per cell (at 1/4 and 3/4 of each side), in batches the scratch holds */
    size_t pts = cells * 8, batch = (size_t)p->max_rays * (size_t)p->ns[0];
    nrf_field *f = p->prop[0];
    for (size_t c0 = 0; c0 < pts; c0 += batch) {
        int cnt = (int)(pts - c0 < batch ? pts - c0 : batch);
#pragma omp parallel for schedule(static)
        for (int i = 0; i < cnt; i++) {
            size_t q = c0 + (size_t)i, c = q / 8;
            int sub = (int)(q % 8);
            float u[3] = {
                ((float)(c % (size_t)res) + 0.25f + 0.5f * (float)(sub & 1)) / (float)res,
                ((float)(c / (size_t)res % (size_t)res) + 0.25f + 0.5f * (float)((sub >> 1) & 1)) /
                    (float)res,
                ((float)(c / ((size_t)res * res)) + 0.25f + 0.5f * (float)(sub >> 2)) / (float)res};
            nrf_space_from_unit(p->aabb, p->contract, u, p->xyz + 3 * (size_t)i);
        }
        f->ops->density(f, P0, cnt, p->xyz, p->sig_c);
        for (int i = 0; i < cnt; i++)
            if (p->sig_c[i] > threshold) hit[(c0 + (size_t)i) / 8] = 1;
    }
    /* dilate by one cell: the density is seen at the centres only */
#pragma omp parallel for schedule(static)
    for (int z = 0; z < res; z++)
        for (int y = 0; y < res; y++)
            for (int x = 0; x < res; x++) {
                int on = 0;
                for (int dz = -1; dz <= 1 && !on; dz++)
                    for (int dy = -1; dy <= 1 && !on; dy++)
                        for (int dx = -1; dx <= 1 && !on; dx++) {
                            int a = x + dx, b = y + dy, c = z + dz;
                            if (a < 0 || b < 0 || c < 0 || a >= res || b >= res || c >= res)
                                continue;
                            on = hit[(size_t)a + (size_t)res * ((size_t)b + (size_t)res * c)];
                        }
                p->occ[(size_t)x + (size_t)res * ((size_t)y + (size_t)res * z)] = (uint8_t)on;
            }
    nrf_free(hit);
    return NRF_OK;
}

static int occupied(const nrf_proposal *p, const float *x) {
    float u[3];
    nrf_space_to_unit(p->aabb, p->contract, x, u);
    int res = p->occ_res, c[3];
    for (int k = 0; k < 3; k++) {
        int i = (int)(u[k] * (float)res);
        if (!(u[k] >= 0.0f) || i >= res) return 0;
        c[k] = i;
    }
    return p->occ[(size_t)c[0] + (size_t)res * ((size_t)c[1] + (size_t)res * c[2])];
}

/* keep[i] = 1 where the weights wp on the edges sp [np+1] over sample i's interval
 * [s_i, s_{i+1}] (outer bound, as the interlevel loss) reach eps. Returns the count. */
static int bound_keep(int n, const float *s, int np, const float *sp, const float *wp, float eps,
                      int *keep) {
    nrf_outer_walk it;
    nrf_outer_begin(&it);
    int kept = 0;
    for (int j = 0; j < n; j++) {
        int lo, hi;
        keep[j] = nrf_outer_next(&it, s[j], s[j + 1], np, sp, wp, &lo, &hi) >= eps;
        kept += keep[j];
    }
    return kept;
}

#define RENDER_EPS 1e-4f

void nrf_proposal_render(nrf_proposal *p, const float *P, const float *const *PP, int n,
                         const float *o, const float *d, const float bg[3]) {
    NRF_ASSERT(n <= p->max_rays);
    p->n_rays = n;
    for (int l = 0; l <= p->levels; l++) {
        int N = p->ns[l];
        int *flag = p->keep;                /* [n][N] */
        int *pre = p->keep + (size_t)n * N; /* [n + 1] prefix counts */
#pragma omp parallel
        {
            float *c = p->scratch + (size_t)omp_get_thread_num() * (size_t)p->stride;
#pragma omp for schedule(static)
            for (int r = 0; r < n; r++) {
                float *s = p->s[l] + (size_t)r * (N + 1);
                if (l == 0) {
                    for (int i = 0; i <= N; i++) s[i] = (float)i / (float)N;
                } else {
                    int Np = p->ns[l - 1];
                    sample_pdf(p->s[l - 1] + (size_t)r * (Np + 1), p->w[l - 1] + (size_t)r * Np, Np,
                               N, p->anneal, p->pad, NULL, c, s);
                }
                place(p, l, r, o + 3 * (size_t)r, d + 3 * (size_t)r);
                int *fl = flag + (size_t)r * N, k = 0;
                if (l == 0) {
                    const float *x = p->xyz + 3 * (size_t)r * N;
                    for (int i = 0; i < N; i++) k += fl[i] = !p->occ || occupied(p, x + 3 * i);
                } else {
                    int Np = p->ns[l - 1];
                    k = bound_keep(N, s, Np, p->s[l - 1] + (size_t)r * (Np + 1),
                                   p->w[l - 1] + (size_t)r * Np, RENDER_EPS, fl);
                }
                pre[r + 1] = k;
            }
        }
        pre[0] = 0;
        for (int r = 0; r < n; r++) pre[r + 1] += pre[r];
        int total = pre[n];
        /* gather the kept samples */
#pragma omp parallel for schedule(static)
        for (int r = 0; r < n; r++) {
            const int *fl = flag + (size_t)r * N;
            int q = pre[r];
            for (int i = 0; i < N; i++)
                if (fl[i]) {
                    memcpy(p->xyz_c + 3 * (size_t)q, p->xyz + 3 * ((size_t)r * N + i),
                           sizeof(float) * 3);
                    if (l == p->levels)
                        memcpy(p->dir + 3 * (size_t)q, d + 3 * (size_t)r, sizeof(float) * 3);
                    q++;
                }
        }
        float *sig = p->sigma[l];
        if (total > 0) {
            if (l < p->levels)
                p->prop[l]->ops->density(p->prop[l], PP[l], total, p->xyz_c, p->sig_c);
            else
                p->field->ops->forward(p->field, P, total, p->xyz_c, p->dir, p->sig_c, p->d_col);
        }
        /* scatter back; what was not evaluated is empty */
#pragma omp parallel for schedule(static)
        for (int r = 0; r < n; r++) {
            const int *fl = flag + (size_t)r * N;
            int q = pre[r];
            size_t off = (size_t)r * N;
            for (int i = 0; i < N; i++) {
                float sv = 0.0f;
                float *cv = l == p->levels ? p->col + 3 * (off + i) : NULL;
                if (fl[i]) {
                    sv = p->sig_c[q];
                    if (cv) memcpy(cv, p->d_col + 3 * (size_t)q, sizeof(float) * 3);
                    q++;
                } else if (cv) {
                    cv[0] = cv[1] = cv[2] = 0.0f;
                }
                sig[off + i] = sv;
            }
            if (l < p->levels) {
                weights(p, l, r);
            } else {
                nrf_composite_forward(N, sig + off, p->col + 3 * off, p->t[l] + off,
                                      p->delta[l] + off, bg, p->rgb + 3 * (size_t)r, p->depth + r,
                                      p->opacity + r, p->w[l] + off);
            }
        }
    }
}
