#include "inpaint/inpaint.h"

#include "core/rng.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

void nrf_inpaint_opts_default(nrf_inpaint_opts *o) {
    o->patch = 7;
    o->em_coarse = 12;
    o->em_fine = 4;
    o->pm_iters = 2;
    o->coarse_side = 40;
    o->seed = 0;
}

/* ---- harmonic fill ---------------------------------------------------------------------- */

/* Gauss-Seidel with over-relaxation over the unknown pixels, in raster order (deterministic). */
static void sor(float *img, const uint8_t *unknown, const int *list, int nl, int w, int h, int c,
                double tol, int max_sweeps) {
    for (int it = 0; it < max_sweeps; it++) {
        double moved = 0;
        for (int li = 0; li < nl; li++) {
            int i = list[li], x = i % w, y = i / w;
            int nb[4], k = 0;
            if (x > 0) nb[k++] = i - 1;
            if (x + 1 < w) nb[k++] = i + 1;
            if (y > 0) nb[k++] = i - w;
            if (y + 1 < h) nb[k++] = i + w;
            for (int ch = 0; ch < c; ch++) {
                double s = 0;
                for (int j = 0; j < k; j++) s += img[(size_t)nb[j] * c + ch];
                float *v = &img[(size_t)i * c + ch];
                double nv = *v + 1.9 * (s / k - *v);
                double dv = fabs(nv - *v);
                if (dv > moved) moved = dv;
                *v = (float)nv;
            }
        }
        (void)unknown;
        if (moved <= tol) break;
    }
}

static nrf_status smooth_level(float *img, const uint8_t *unknown, int w, int h, int c, double tol,
                               int depth) {
    size_t np = (size_t)w * h;
    int nl = 0;
    for (size_t i = 0; i < np; i++) nl += unknown[i] != 0;
    if (nl == 0) return NRF_OK;
    int *list = malloc(sizeof(int) * (size_t)nl);
    if (!list) return nrf_fail(NRF_ERR_NOMEM, "inpainting: out of memory");
    nl = 0;
    for (size_t i = 0; i < np; i++)
        if (unknown[i]) list[nl++] = (int)i;
    nrf_status st = NRF_OK;
    int w2 = w / 2, h2 = h / 2;
    if (w2 >= 4 && h2 >= 4 && depth < 12) {
        /* coarse start: a pixel is known when any child is (the mean of the known ones) */
        float *ci = calloc((size_t)w2 * h2 * c, sizeof(float));
        uint8_t *cu = malloc((size_t)w2 * h2);
        if (!ci || !cu) {
            st = nrf_fail(NRF_ERR_NOMEM, "inpainting: out of memory");
        } else {
            for (int y = 0; y < h2; y++)
                for (int x = 0; x < w2; x++) {
                    int cnt = 0;
                    float *o = ci + ((size_t)y * w2 + x) * c;
                    for (int dy = 0; dy < 2; dy++)
                        for (int dx = 0; dx < 2; dx++) {
                            size_t i = (size_t)(2 * y + dy) * w + 2 * x + dx;
                            if (unknown[i]) continue;
                            cnt++;
                            for (int ch = 0; ch < c; ch++) o[ch] += img[i * c + ch];
                        }
                    for (int ch = 0; ch < c && cnt; ch++) o[ch] /= cnt;
                    cu[(size_t)y * w2 + x] = cnt == 0;
                }
            st = smooth_level(ci, cu, w2, h2, c, tol, depth + 1);
            if (st == NRF_OK)
                for (int li = 0; li < nl; li++) {
                    int i = list[li], x = i % w / 2, y = i / w / 2;
                    if (x >= w2) x = w2 - 1;
                    if (y >= h2) y = h2 - 1;
                    memcpy(img + (size_t)i * c, ci + ((size_t)y * w2 + x) * c,
                           sizeof(float) * (size_t)c);
                }
        }
        free(ci);
        free(cu);
    } else {
        /* the coarsest level: start from the mean of the known values */
        double mean[4] = {0, 0, 0, 0};
        size_t cnt = 0;
        for (size_t i = 0; i < np; i++)
            if (!unknown[i]) {
                cnt++;
                for (int ch = 0; ch < c && ch < 4; ch++) mean[ch] += img[i * c + ch];
            }
        for (int li = 0; li < nl; li++)
            for (int ch = 0; ch < c; ch++)
                img[(size_t)list[li] * c + ch] = cnt && ch < 4 ? (float)(mean[ch] / cnt) : 0.0f;
    }
    if (st == NRF_OK) sor(img, unknown, list, nl, w, h, c, tol, depth == 0 ? 20000 : 4000);
    free(list);
    return st;
}

nrf_status nrf_inpaint_smooth(float *img, const uint8_t *unknown, int w, int h, int c) {
    if (w < 1 || h < 1 || c < 1 || c > 4)
        return nrf_fail(NRF_ERR_ARG, "inpainting: bad image %dx%dx%d", w, h, c);
    size_t np = (size_t)w * h, known = 0;
    float lo = FLT_MAX, hi = -FLT_MAX;
    for (size_t i = 0; i < np; i++)
        if (!unknown[i]) {
            known++;
            for (int ch = 0; ch < c; ch++) {
                float v = img[i * c + ch];
                lo = v < lo ? v : lo, hi = v > hi ? v : hi;
            }
        }
    if (!known) return nrf_fail(NRF_ERR_ARG, "inpainting: no known pixel to fill from");
    double tol = 1e-6 * (hi > lo ? hi - lo : 1.0);
    return smooth_level(img, unknown, w, h, c, tol, 0);
}

/* ---- PatchMatch ------------------------------------------------------------------------- */

typedef struct {
    int w, h;
    float *img;
    uint8_t *hole;
} level;

typedef struct {
    const level *L;
    int c, r;
    uint8_t *src_ok; /* [w*h] centre of a valid source patch */
    int *srcs, n_src;
    int *tgt, n_tgt; /* centres of patches touching the hole, raster order */
    int *nnf;        /* [w*h] source centre of each target (-1: none) */
    float *dist;     /* [w*h] its distance (per compared value) */
    nrf_rng rng;
} pm_state;

/* Sum of squared differences between the patches at p and q over the offsets that keep p's
 * patch in the image; stops early past `best` (returned as is then). */
static float patch_dist(const pm_state *s, int p, int q, float best, int *count) {
    const level *L = s->L;
    int w = L->w, h = L->h, c = s->c, r = s->r;
    int px = p % w, py = p / w, qx = q % w, qy = q / w;
    double acc = 0;
    int cnt = 0;
    for (int dy = -r; dy <= r; dy++) {
        int y = py + dy;
        if (y < 0 || y >= h) continue;
        const float *a = L->img + ((size_t)y * w) * c;
        const float *b = L->img + ((size_t)(qy + dy) * w) * c;
        for (int dx = -r; dx <= r; dx++) {
            int x = px + dx;
            if (x < 0 || x >= w) continue;
            const float *pa = a + (size_t)x * c, *pb = b + (size_t)(qx + dx) * c;
            for (int ch = 0; ch < c; ch++) {
                float e = pa[ch] - pb[ch];
                acc += (double)e * e;
            }
            cnt += c;
        }
        if (acc > (double)best * cnt && best < FLT_MAX) {
            *count = cnt;
            return best;
        }
    }
    *count = cnt;
    return cnt ? (float)(acc / cnt) : 0.0f;
}

static void try_cand(pm_state *s, int p, int q) {
    if (q < 0 || q >= s->L->w * s->L->h || !s->src_ok[q] || q == s->nnf[p]) return;
    int cnt;
    float d = patch_dist(s, p, q, s->dist[p], &cnt);
    if (d < s->dist[p]) s->dist[p] = d, s->nnf[p] = q;
}

static void pm_pass(pm_state *s, int backward) {
    int w = s->L->w, h = s->L->h;
    int step = backward ? -1 : 1;
    for (int k = 0; k < s->n_tgt; k++) {
        int p = s->tgt[backward ? s->n_tgt - 1 - k : k];
        int px = p % w, py = p / w;
        /* propagation: the neighbour before p in scan order, its source shifted by one */
        int nx = px - step, ny = py - step;
        if (nx >= 0 && nx < w && s->nnf[p - step] >= 0) try_cand(s, p, s->nnf[p - step] + step);
        if (ny >= 0 && ny < h && s->nnf[p - step * w] >= 0)
            try_cand(s, p, s->nnf[p - step * w] + step * w);
        /* random search around the best so far, the radius halving */
        int q = s->nnf[p];
        int qx = q % w, qy = q / w;
        for (int R = w > h ? w : h; R >= 1; R /= 2) {
            int cx = qx + (int)nrf_rng_below(&s->rng, 2u * R + 1) - R;
            int cy = qy + (int)nrf_rng_below(&s->rng, 2u * R + 1) - R;
            if (cx < 0 || cy < 0 || cx >= w || cy >= h) continue;
            try_cand(s, p, cy * w + cx);
            q = s->nnf[p], qx = q % w, qy = q / w;
        }
    }
}

/* Each hole pixel: the similarity-weighted mean of what the overlapping patches' sources hold. */
static void vote(pm_state *s, double *acc, double *wsum) {
    const level *L = s->L;
    int w = L->w, h = L->h, c = s->c, r = s->r;
    size_t np = (size_t)w * h;
    memset(acc, 0, sizeof(double) * np * c);
    memset(wsum, 0, sizeof(double) * np);
    /* the weights' scale: the mean distance of the matches */
    double md = 0;
    for (int k = 0; k < s->n_tgt; k++) md += s->dist[s->tgt[k]];
    md = s->n_tgt ? md / s->n_tgt : 0;
    double s2 = 2.0 * (md > 1e-8 ? md : 1e-8);
    for (int k = 0; k < s->n_tgt; k++) {
        int p = s->tgt[k], q = s->nnf[p];
        if (q < 0) continue;
        double wt = exp(-s->dist[p] / s2);
        int px = p % w, py = p / w, qx = q % w, qy = q / w;
        for (int dy = -r; dy <= r; dy++) {
            int y = py + dy;
            if (y < 0 || y >= h) continue;
            for (int dx = -r; dx <= r; dx++) {
                int x = px + dx;
                if (x < 0 || x >= w) continue;
                size_t i = (size_t)y * w + x;
                if (!L->hole[i]) continue;
                const float *src = L->img + ((size_t)(qy + dy) * w + qx + dx) * c;
                for (int ch = 0; ch < c; ch++) acc[i * c + ch] += wt * src[ch];
                wsum[i] += wt;
            }
        }
    }
    for (size_t i = 0; i < np; i++)
        if (L->hole[i] && wsum[i] > 0)
            for (int ch = 0; ch < c; ch++) L->img[i * c + ch] = (float)(acc[i * c + ch] / wsum[i]);
}

/* Inclusive 2-D prefix sums of hole (w+1 x h+1). */
static void prefix(const uint8_t *m, int w, int h, int *S) {
    memset(S, 0, sizeof(int) * (size_t)(w + 1));
    for (int y = 0; y < h; y++) {
        int row = 0;
        S[(size_t)(y + 1) * (w + 1)] = 0;
        for (int x = 0; x < w; x++) {
            row += m[(size_t)y * w + x] != 0;
            S[(size_t)(y + 1) * (w + 1) + x + 1] = S[(size_t)y * (w + 1) + x + 1] + row;
        }
    }
}

static int box_sum(const int *S, int w, int x0, int y0, int x1, int y1) {
    /* [x0, x1] x [y0, y1], inclusive, inside the image */
    int W = w + 1;
    return S[(size_t)(y1 + 1) * W + x1 + 1] - S[(size_t)y0 * W + x1 + 1] -
           S[(size_t)(y1 + 1) * W + x0] + S[(size_t)y0 * W + x0];
}

/* Sets up the sources and targets of a level; returns the number of valid sources. */
static int pm_setup(pm_state *s, int *S) {
    const level *L = s->L;
    int w = L->w, h = L->h, r = s->r;
    prefix(L->hole, w, h, S);
    s->n_src = s->n_tgt = 0;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            int i = y * w + x;
            int in = x >= r && y >= r && x + r < w && y + r < h;
            s->src_ok[i] = in && box_sum(S, w, x - r, y - r, x + r, y + r) == 0;
            if (s->src_ok[i]) s->srcs[s->n_src++] = i;
            int x0 = x - r < 0 ? 0 : x - r, y0 = y - r < 0 ? 0 : y - r;
            int x1 = x + r >= w ? w - 1 : x + r, y1 = y + r >= h ? h - 1 : y + r;
            if (box_sum(S, w, x0, y0, x1, y1) > 0) s->tgt[s->n_tgt++] = i;
            s->nnf[i] = -1;
        }
    return s->n_src;
}

nrf_status nrf_inpaint_patch(float *img, const uint8_t *hole, int w, int h, int c,
                             const nrf_inpaint_opts *o) {
    nrf_inpaint_opts def;
    if (!o) nrf_inpaint_opts_default(&def), o = &def;
    if (w < 1 || h < 1 || c < 1 || c > 4 || o->patch < 3 || o->patch > 31 || !(o->patch & 1))
        return nrf_fail(NRF_ERR_ARG, "inpainting: bad image %dx%dx%d or patch %d", w, h, c,
                        o->patch);
    size_t np = (size_t)w * h;
    /* the smooth fill first: the start of the coarsest level, and the answer where no source
     * patch exists */
    NRF_TRY(nrf_inpaint_smooth(img, hole, w, h, c));
    enum { MAXL = 16 };
    level L[MAXL];
    int nl = 1;
    L[0] = (level){w, h, img, (uint8_t *)hole};
    nrf_status st = NRF_OK;
    while (nl < MAXL) {
        const level *f = &L[nl - 1];
        int w2 = f->w / 2, h2 = f->h / 2;
        if ((w2 < h2 ? w2 : h2) < o->coarse_side) break;
        level *g = &L[nl];
        g->w = w2, g->h = h2;
        g->img = calloc((size_t)w2 * h2 * c, sizeof(float));
        g->hole = malloc((size_t)w2 * h2);
        if (!g->img || !g->hole) {
            free(g->img);
            free(g->hole);
            st = nrf_fail(NRF_ERR_NOMEM, "inpainting: out of memory");
            break;
        }
        nl++;
        for (int y = 0; y < h2; y++)
            for (int x = 0; x < w2; x++) {
                int holes = 0;
                float *out = g->img + ((size_t)y * w2 + x) * c;
                for (int dy = 0; dy < 2; dy++)
                    for (int dx = 0; dx < 2; dx++) {
                        size_t i = (size_t)(2 * y + dy) * f->w + 2 * x + dx;
                        holes += f->hole[i] != 0;
                        for (int ch = 0; ch < c; ch++) out[ch] += 0.25f * f->img[i * c + ch];
                    }
                g->hole[(size_t)y * w2 + x] = holes > 0;
            }
    }
    pm_state s;
    memset(&s, 0, sizeof s);
    s.c = c, s.r = o->patch / 2;
    s.src_ok = malloc(np);
    s.srcs = malloc(sizeof(int) * np);
    s.tgt = malloc(sizeof(int) * np);
    s.nnf = malloc(sizeof(int) * np);
    s.dist = malloc(sizeof(float) * np);
    int *prev = malloc(sizeof(int) * np), prev_w = 0, prev_h = 0, have_prev = 0;
    int *S = malloc(sizeof(int) * (size_t)(w + 1) * (h + 1));
    double *acc = malloc(sizeof(double) * np * c), *wsum = malloc(sizeof(double) * np);
    if (st == NRF_OK &&
        (!s.src_ok || !s.srcs || !s.tgt || !s.nnf || !s.dist || !prev || !S || !acc || !wsum))
        st = nrf_fail(NRF_ERR_NOMEM, "inpainting: out of memory");
    nrf_rng_init(&s.rng, o->seed, 0x1a9a17ull);
    for (int li = nl - 1; li >= 0 && st == NRF_OK; li--) {
        level *lv = &L[li];
        s.L = lv;
        int lw = lv->w;
        if (li < nl - 1) { /* the coarser level's answer starts this one's hole */
            const level *g = &L[li + 1];
            for (int y = 0; y < lv->h; y++)
                for (int x = 0; x < lw; x++) {
                    size_t i = (size_t)y * lw + x;
                    if (!lv->hole[i]) continue;
                    int gx = x / 2 < g->w ? x / 2 : g->w - 1, gy = y / 2 < g->h ? y / 2 : g->h - 1;
                    memcpy(lv->img + i * c, g->img + ((size_t)gy * g->w + gx) * c,
                           sizeof(float) * (size_t)c);
                }
        }
        if (pm_setup(&s, S) == 0) { /* no whole source patch: keep what the level holds */
            have_prev = 0;
            continue;
        }
        /* start: the coarser field's matches doubled, else random sources */
        for (int k = 0; k < s.n_tgt; k++) {
            int p = s.tgt[k], q = -1;
            if (have_prev) {
                int px = p % lw, py = p / lw;
                int gx = px / 2 < prev_w ? px / 2 : prev_w - 1;
                int gy = py / 2 < prev_h ? py / 2 : prev_h - 1;
                int gq = prev[gy * prev_w + gx];
                if (gq >= 0) {
                    int qx = 2 * (gq % prev_w) + px % 2, qy = 2 * (gq / prev_w) + py % 2;
                    if (qx < lw && qy < lv->h && s.src_ok[qy * lw + qx]) q = qy * lw + qx;
                }
            }
            if (q < 0) q = s.srcs[nrf_rng_below(&s.rng, (uint32_t)s.n_src)];
            int cnt;
            s.nnf[p] = q;
            s.dist[p] = patch_dist(&s, p, q, FLT_MAX, &cnt);
        }
        int em = li == nl - 1 ? o->em_coarse : o->em_fine;
        for (int e = 0; e < em; e++) {
            for (int it = 0; it < o->pm_iters; it++) pm_pass(&s, it & 1);
            vote(&s, acc, wsum);
            /* the image changed under the matches: their distances again */
            for (int k = 0; k < s.n_tgt; k++) {
                int p = s.tgt[k], cnt;
                s.dist[p] = patch_dist(&s, p, s.nnf[p], FLT_MAX, &cnt);
            }
        }
        memcpy(prev, s.nnf, sizeof(int) * (size_t)lw * lv->h);
        prev_w = lw, prev_h = lv->h, have_prev = 1;
    }
    for (int li = 1; li < nl; li++) {
        free(L[li].img);
        free(L[li].hole);
    }
    free(s.src_ok);
    free(s.srcs);
    free(s.tgt);
    free(s.nnf);
    free(s.dist);
    free(prev);
    free(S);
    free(acc);
    free(wsum);
    return st;
}
