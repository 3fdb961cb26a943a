/* The bake (export/bake.h). */
#include "export/bake.h"

#include "core/log.h"
#include "core/mem.h"
#include "core/status.h"
#include "export/bake_fit.h"
#include "model/paths.h"
#include "model/view.h"
#include "render/occgrid.h"
#include "scene/space.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define QUERY 65536     /* points per coarse query */
#define FINE_BLOCKS 64  /* blocks per fine query */
#define ALPHA_HI 100.0f /* code 255: sigma * step */

/* The world length of one cell (the inner box's, for contracted space): the smallest axis. */
static float cell_world(const nrf_model *m, int res, int contract) {
    float h = 1e30f;
    for (int k = 0; k < 3; k++) {
        float w = (m->aabb[k + 3] - m->aabb[k]) / (float)res * (contract ? 2.0f : 1.0f);
        if (w < h) h = w;
    }
    return h;
}

/* Whether the occupancy grid g (NULL: none) lets rendering sample at x (the model's space): an
 * occupied cell holds x, or touches it within tol grid cells (a lattice point on a cell's face
 * belongs to the cells on both sides). The neural renderer never samples the empty cells, so
 * whatever density the field holds there is not part of the model's picture. */
static int occ_sampled(const nrf_occgrid *g, const float x[3], float tol) {
    if (!g) return 1;
    float u[3];
    int lo[3], hi[3];
    nrf_space_to_unit(g->aabb, g->contract, x, u);
    for (int k = 0; k < 3; k++) {
        float c = u[k] * (float)g->res;
        lo[k] = (int)floorf(c - tol), hi[k] = (int)floorf(c + tol);
        lo[k] = lo[k] < 0 ? 0 : lo[k];
        hi[k] = hi[k] >= g->res ? g->res - 1 : hi[k];
        if (lo[k] > hi[k]) return 0;
    }
    for (int z = lo[2]; z <= hi[2]; z++)
        for (int y = lo[1]; y <= hi[1]; y++)
            for (int i = lo[0]; i <= hi[0]; i++)
                if (nrf_occgrid_test(g, i + g->res * (y + g->res * z))) return 1;
    return 0;
}

/* Visibility culling: every pixel ray of the cameras (o->cams, then the n cameras tc) marched
 * through the lattice; the blocks that give no ray a share of at least o->cull of its colour
 * (the sum of the weights of its samples in the block) are dropped (the atlas compacted in
 * order, the index renumbered). In NDC the training cameras' images are taken CULL_MARGIN_NDC
 * of their size wider on each side: the field's density there is the neural renderer's to show
 * (nothing limits its occupancy to the views in NDC), and a held-out camera beside the
 * training ones looks there at its image's edge (horns: without the margin its view 0 showed
 * the background in a strip along its right and bottom edges, 25.37 dB against the neural
 * model's 27.31). */
#define CULL_MARGIN_NDC 0.1f

/* The pixels culling adds on each side of camera c's image: CULL_MARGIN_NDC of it for a
 * training camera in NDC, none otherwise. */
static void cull_margin(const nrf_baked *b, const nrf_camera *c, int training, int *ex, int *ey) {
    int on = b->ndc && training;
    *ex = on ? (int)ceilf(CULL_MARGIN_NDC * (float)c->w) : 0;
    *ey = on ? (int)ceilf(CULL_MARGIN_NDC * (float)c->h) : 0;
}

static nrf_status cull_blocks(nrf_baked *b, const nrf_bake_opts *o, const nrf_camera *tc, int ntc) {
    NRF_TRY(nrf_baked_prepare(b));
    size_t maxpix = 0;
    int nall = o->ncams + (tc ? ntc : 0);
    for (int k = 0; k < nall; k++) {
        const nrf_camera *c = k < o->ncams ? &o->cams[k] : &tc[k - o->ncams];
        int ex, ey;
        cull_margin(b, c, k < o->ncams, &ex, &ey);
        size_t np = (size_t)(c->w + 2 * ex) * (size_t)(c->h + 2 * ey);
        if (np > maxpix) maxpix = np;
    }
    float *wmax = calloc((size_t)(b->nb > 0 ? b->nb : 1), sizeof(float));
    float *ro = nrf_alloc(sizeof(float) * 3 * (maxpix ? maxpix : 1)),
          *rd = nrf_alloc(sizeof(float) * 3 * (maxpix ? maxpix : 1));
    nrf_status s = wmax && ro && rd ? NRF_OK : nrf_fail(NRF_ERR_NOMEM, "out of memory culling");
    for (int k = 0; s == NRF_OK && k < nall; k++) {
        const nrf_camera *c = k < o->ncams ? &o->cams[k] : &tc[k - o->ncams];
        int ex, ey;
        cull_margin(b, c, k < o->ncams, &ex, &ey);
        int w = c->w + 2 * ex, h = c->h + 2 * ey;
#pragma omp parallel for schedule(static)
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++) {
                size_t i = (size_t)y * w + x;
                nrf_camera_ray(c, (float)(x - ex) + 0.5f, (float)(y - ey) + 0.5f, ro + 3 * i,
                               rd + 3 * i);
                nrf_baked_ray_in(b, ro + 3 * i, rd + 3 * i);
            }
        s = nrf_baked_visibility(b, w * h, ro, rd, wmax);
    }
    nrf_free(ro);
    nrf_free(rd);
    int nb = 0;
    if (s == NRF_OK) {
        uint32_t *map = malloc(sizeof(uint32_t) * (size_t)(b->nb > 0 ? b->nb : 1));
        if (!map) s = nrf_fail(NRF_ERR_NOMEM, "out of memory culling");
        for (int i = 0; map && i < b->nb; i++) {
            map[i] = NRF_BAKED_EMPTY;
            if (!(wmax[i] >= o->cull)) continue;
            if (nb != i)
                memmove(b->atlas + (size_t)nb * NRF_BAKED_BLOCK_BYTES,
                        b->atlas + (size_t)i * NRF_BAKED_BLOCK_BYTES, NRF_BAKED_BLOCK_BYTES);
            map[i] = (uint32_t)nb++;
        }
        size_t rb = (size_t)(b->res / NRF_BAKED_BLOCK), nblk = rb * rb * rb;
        for (size_t i = 0; map && i < nblk; i++)
            if (b->index[i] != NRF_BAKED_EMPTY) b->index[i] = map[b->index[i]];
        if (map) {
            nrf_log("bake: %d of %d blocks seen by the %d cameras (weight >= %g)", nb, b->nb, nall,
                    (double)o->cull);
            b->nb = nb;
        }
        free(map);
    }
    free(wmax);
    return s;
}

/* ---- the default colour head: colours from the training views ---- */

#define SPLAT_RAYS 4000000 /* pixel rays marched for the viewing directions (at most) */

/* Adds, at the 8 corners of the cell of every sample of the ray (o, d unit, the model's
 * space), its weight T alpha times the trilinear weight, times [d, 1, rgb] (rgb: the pixel's
 * colour, NULL: none), to acc [nb * 729][8]. */
static void splat_ray(const nrf_baked *b, const float o[3], const float d[3], const float *rgb,
                      nrf_bake_sample *smp, float *acc) {
    float T, x[7] = {d[0], d[1], d[2], 1, 0, 0, 0};
    if (rgb) memcpy(x + 4, rgb, sizeof(float) * 3);
    int n = nrf_bake_march(b, o, d, smp, NRF_BAKE_MAX_SAMPLES, &T), nc = rgb ? 7 : 4;
    for (int s = 0; s < n; s++)
        for (int j = 0; j < 8; j++) {
            float tw = smp[s].w * smp[s].tw[j], *a = acc + 8 * (size_t)smp[s].pt[j];
            for (int k = 0; k < nc; k++) {
#pragma omp atomic
                a[k] += tw * x[k];
            }
        }
}

/* The default head has no view-independent colour. Every lattice point a lookup reads starts
 * from what the training views see of it: their pixel rays (up to SPLAT_RAYS of them) are
 * marched through the lattice and every sample's weight T alpha, times its trilinear weight,
 * splatted on its cell's corners with the ray's direction and, where the views' pixels are at
 * hand (ds), its pixel's colour (on bg), summed over every copy of a point. A point gets the
 * weighted mean of those pixels; without pixels, or where no ray reaches it, the field's colour
 * along the mean direction it is seen from (a point no ray reaches: from the nearest training
 * camera). Features stay 0 and the view MLP 0 (the fit sets both). */
static nrf_status colors_from_views(nrf_baked *b, const nrf_model *m, const nrf_camera *cams,
                                    int ncams, const nrf_dataset *ds, const float bg[3]) {
    NRF_TRY(nrf_baked_prepare(b));
    enum { N = NRF_BAKED_PTS };
    if (ds && ds->pixels)
        cams = ds->cams, ncams = ds->n;
    else
        ds = NULL;
    size_t npts = (size_t)(b->nb > 0 ? b->nb : 1) * N, pix = 0;
    for (int k = 0; k < ncams; k++) pix += (size_t)cams[k].w * cams[k].h;
    int stride = 1;
    while (pix / ((size_t)stride * stride) > SPLAT_RAYS) stride++;
    float *acc = nrf_alloc(sizeof(float) * 8 * npts);
    if (!acc) return nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu lattice points", npts);
    memset(acc, 0, sizeof(float) * 8 * npts);
    double t0 = nrf_now();
    for (int k = 0; k < ncams; k++) {
        const nrf_camera *c = &cams[k];
        int W = (c->w + stride - 1) / stride, H = (c->h + stride - 1) / stride;
#pragma omp parallel
        {
            nrf_bake_sample *smp = malloc(sizeof(nrf_bake_sample) * NRF_BAKE_MAX_SAMPLES);
#pragma omp for schedule(dynamic, 4)
            for (int y = 0; y < H; y++)
                for (int x = 0; x < W && smp; x++) {
                    float o[3], d[3], rgb[3];
                    int px = x * stride, py = y * stride;
                    if (ds && ds->mask && !ds->mask[ds->offset[k] / 4 + (size_t)py * c->w + px])
                        continue;
                    if (ds) nrf_dataset_pixel(ds, k, px, py, bg, rgb);
                    nrf_camera_ray(c, (float)px + 0.5f, (float)py + 0.5f, o, d);
                    nrf_baked_ray_in(b, o, d);
                    splat_ray(b, o, d, ds ? rgb : NULL, smp, acc);
                }
            free(smp);
        }
    }
    uint32_t *cell = NULL;
    uint8_t *need = NULL;
    float *sum = NULL;
    nrf_status s = nrf_baked_block_cells(b, &cell);
    if (s == NRF_OK) s = nrf_baked_read_points(b, cell, &need);
    if (s == NRF_OK && !(sum = nrf_alloc(sizeof(float) * 8 * npts)))
        s = nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu lattice points", npts);
    if (s != NRF_OK) {
        free(cell), free(need), nrf_free(acc);
        return s;
    }
    /* every copy of a point gets the sum over its copies */
    int rb = b->res / NRF_BAKED_BLOCK;
#pragma omp parallel for schedule(static)
    for (int i = 0; i < b->nb; i++) {
        int bc[3] = {(int)(cell[i] % rb), (int)(cell[i] / rb % rb), (int)(cell[i] / rb / rb)};
        for (int p = 0; p < N; p++) {
            const float *a = acc + 8 * ((size_t)i * N + p);
            float *sm = sum + 8 * ((size_t)i * N + p);
            memcpy(sm, a, sizeof(float) * 8);
            if (cell[i] == NRF_BAKED_EMPTY) continue;
            int l[3] = {p % NRF_BAKED_BP, p / NRF_BAKED_BP % NRF_BAKED_BP,
                        p / (NRF_BAKED_BP * NRF_BAKED_BP)};
            for (int j = 1; j < 8; j++) {
                uint32_t ob;
                int op;
                if (!nrf_baked_other_copy(b, bc, l, j, &ob, &op)) continue;
                const float *q = acc + 8 * ((size_t)ob * N + op);
                for (int k = 0; k < 8; k++) sm[k] += q[k];
            }
        }
    }
    nrf_free(acc);
    /* the mean pixel where rays reached a point; the field's colour elsewhere */
    enum { Q = 65536 };
    float *xyz = nrf_alloc(sizeof(float) * 3 * Q), *dir = nrf_alloc(sizeof(float) * 3 * Q),
          *rgb = nrf_alloc(sizeof(float) * 3 * Q);
    size_t *who = malloc(sizeof(size_t) * Q);
    s = xyz && dir && rgb && who ? NRF_OK : nrf_fail(NRF_ERR_NOMEM, "out of memory");
    size_t done = 0, seen = 0;
    float R = (float)b->res;
    for (size_t i0 = 0; s == NRF_OK && i0 < npts;) {
        int n = 0;
        for (; i0 < npts && n < Q; i0++) {
            if (!need[i0] || cell[i0 / N] == NRF_BAKED_EMPTY) continue;
            const float *sm = sum + 8 * i0;
            done++;
            if (ds && sm[3] > 1e-4f) { /* the views' mean pixel */
                uint8_t *e = b->atlas + i0 * NRF_BAKED_CH;
                for (int c = 0; c < 3; c++) {
                    float v = sm[4 + c] / sm[3];
                    v = v < 0 ? 0 : v > 1 ? 1 : v;
                    e[1 + c] = (uint8_t)(v * 255.0f + 0.5f);
                }
                seen++;
                continue;
            }
            size_t i = i0 / N;
            int p = (int)(i0 % N);
            uint32_t c = cell[i];
            float u[3] = {
                ((float)((c % rb) * NRF_BAKED_BLOCK + p % NRF_BAKED_BP)) / R,
                ((float)((c / rb % rb) * NRF_BAKED_BLOCK + p / NRF_BAKED_BP % NRF_BAKED_BP)) / R,
                ((float)((c / rb / rb) * NRF_BAKED_BLOCK + p / (NRF_BAKED_BP * NRF_BAKED_BP))) / R};
            float *x = xyz + 3 * n, *dd = dir + 3 * n;
            nrf_space_from_unit(b->aabb, b->contract, u, x);
            float l = sqrtf(sm[0] * sm[0] + sm[1] * sm[1] + sm[2] * sm[2]);
            if (sm[3] > 0 && l > 1e-6f * sm[3]) {
                for (int k = 0; k < 3; k++) dd[k] = sm[k] / l;
            } else if (b->ndc) { /* the reference camera's rays: +z in NDC (nrf_ndc_ray) */
                dd[0] = dd[1] = 0, dd[2] = 1;
            } else { /* from the nearest training camera */
                float best = 1e30f;
                for (int k = 0; k < ncams; k++) {
                    const float *cw = cams[k].c2w;
                    float v[3] = {x[0] - cw[3], x[1] - cw[7], x[2] - cw[11]};
                    float q = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
                    if (q < best && q > 0) {
                        best = q;
                        float r = 1.0f / sqrtf(q);
                        for (int e = 0; e < 3; e++) dd[e] = v[e] * r;
                    }
                }
                if (!(best < 1e30f)) dd[0] = dd[1] = 0, dd[2] = -1;
            }
            who[n++] = i0;
        }
        if (!n) continue;
        s = nrf_model_color(m, n, xyz, dir, rgb, QUERY);
        for (int j = 0; s == NRF_OK && j < n; j++) {
            uint8_t *e = b->atlas + who[j] * NRF_BAKED_CH;
            for (int c = 0; c < 3; c++) {
                float v = rgb[3 * j + c];
                v = v < 0 ? 0 : v > 1 ? 1 : v;
                e[1 + c] = (uint8_t)(v * 255.0f + 0.5f);
            }
        }
    }
    nrf_free(xyz), nrf_free(dir), nrf_free(rgb), free(who), free(need), free(cell), nrf_free(sum);
    if (s == NRF_OK)
        nrf_log("bake: colours of %zu lattice points, %zu from the training views' pixels (1 in "
                "%d^2 marched) and the rest from the field, in %.1fs",
                done, seen, stride, nrf_now() - t0);
    return s;
}

/* Rotation matrix (row-major, of c2w's 3x4) <-> unit quaternion (w, x, y, z). */
static void quat_of(const float *m, double q[4]) {
    double r00 = m[0], r01 = m[1], r02 = m[2], r10 = m[4], r11 = m[5], r12 = m[6], r20 = m[8],
           r21 = m[9], r22 = m[10], tr = r00 + r11 + r22;
    if (tr > 0) {
        double s = 2 * sqrt(tr + 1);
        q[0] = 0.25 * s, q[1] = (r21 - r12) / s, q[2] = (r02 - r20) / s, q[3] = (r10 - r01) / s;
    } else if (r00 > r11 && r00 > r22) {
        double s = 2 * sqrt(1 + r00 - r11 - r22);
        q[0] = (r21 - r12) / s, q[1] = 0.25 * s, q[2] = (r01 + r10) / s, q[3] = (r02 + r20) / s;
    } else if (r11 > r22) {
        double s = 2 * sqrt(1 + r11 - r00 - r22);
        q[0] = (r02 - r20) / s, q[1] = (r01 + r10) / s, q[2] = 0.25 * s, q[3] = (r12 + r21) / s;
    } else {
        double s = 2 * sqrt(1 + r22 - r00 - r11);
        q[0] = (r10 - r01) / s, q[1] = (r02 + r20) / s, q[2] = (r12 + r21) / s, q[3] = 0.25 * s;
    }
}

static void rot_of(const double q[4], float *m) {
    double w = q[0], x = q[1], y = q[2], z = q[3];
    m[0] = (float)(1 - 2 * (y * y + z * z)), m[1] = (float)(2 * (x * y - z * w)),
    m[2] = (float)(2 * (x * z + y * w));
    m[4] = (float)(2 * (x * y + z * w)), m[5] = (float)(1 - 2 * (x * x + z * z)),
    m[6] = (float)(2 * (y * z - x * w));
    m[8] = (float)(2 * (x * z - y * w)), m[9] = (float)(2 * (y * z + x * w)),
    m[10] = (float)(1 - 2 * (x * x + y * y));
}

/* Teacher cameras for the fit: for every training camera k, a camera between it and one of
 * its four nearest neighbours (centre and rotation interpolated at a random fraction in [0.25,
 * 0.75]), with k's intrinsics scaled so that the views hold about as many pixels as the
 * training ones, at most 2^21 in all. *tcams [n] is allocated here; *total_out is their pixels. */
static nrf_status teacher_cameras(const nrf_camera *cams, int n, uint64_t seed, nrf_camera **tcams,
                                  size_t *total_out) {
    *tcams = NULL;
    double pix = 0;
    for (int k = 0; k < n; k++) pix += (double)cams[k].w * cams[k].h;
    double sc = pix > (double)(1 << 21) ? sqrt((double)(1 << 21) / pix) : 1.0;
    nrf_camera *tc = calloc((size_t)(n > 0 ? n : 1), sizeof *tc);
    if (!tc) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    nrf_rng rng;
    nrf_rng_init(&rng, seed, 0x7eac4e);
    size_t total = 0;
    for (int k = 0; k < n; k++) {
        int near[4], nn = 0;
        float nd[4];
        for (int j = 0; j < n; j++) {
            if (j == k) continue;
            float d2 = 0;
            for (int c = 0; c < 3; c++) {
                float e = cams[j].c2w[4 * c + 3] - cams[k].c2w[4 * c + 3];
                d2 += e * e;
            }
            int at = nn < 4 ? nn++ : 4;
            while (at > 0 && nd[at - 1] > d2) {
                if (at < 4) nd[at] = nd[at - 1], near[at] = near[at - 1];
                at--;
            }
            if (at < 4) nd[at] = d2, near[at] = j;
        }
        tc[k] = cams[k];
        if (nn > 0) {
            const nrf_camera *b = &cams[near[nrf_rng_u32(&rng) % (uint32_t)nn]];
            double a = 0.25 + 0.5 * nrf_rng_f32(&rng), qa[4], qb[4], q[4], dot = 0;
            quat_of(cams[k].c2w, qa), quat_of(b->c2w, qb);
            for (int c = 0; c < 4; c++) dot += qa[c] * qb[c];
            double sg = dot < 0 ? -1 : 1, nq = 0; /* normalised lerp along the shorter arc */
            for (int c = 0; c < 4; c++) q[c] = (1 - a) * qa[c] + a * sg * qb[c], nq += q[c] * q[c];
            for (int c = 0; c < 4; c++) q[c] /= sqrt(nq);
            rot_of(q, tc[k].c2w);
            for (int c = 0; c < 3; c++)
                tc[k].c2w[4 * c + 3] =
                    (float)((1 - a) * cams[k].c2w[4 * c + 3] + a * b->c2w[4 * c + 3]);
        }
        int w = (int)(cams[k].w * sc + 0.5), h = (int)(cams[k].h * sc + 0.5);
        nrf_camera_resize(&tc[k], w < 1 ? 1 : w, h < 1 ? 1 : h);
        total += (size_t)tc[k].w * tc[k].h;
    }
    *tcams = tc, *total_out = total;
    return NRF_OK;
}

/* The model's renders of the n teacher cameras tc on bg, one after another: *trgb [total * 3]
 * is allocated here. */
static nrf_status teacher_render(const nrf_model *m, const nrf_camera *tc, int n, size_t total,
                                 const float bg[3], float **trgb) {
    *trgb = NULL;
    float *rgb = nrf_alloc(sizeof(float) * 3 * (total ? total : 1));
    if (!rgb) return nrf_fail(NRF_ERR_NOMEM, "out of memory for the fit's teacher views");
    nrf_view_buffers vb = {0};
    nrf_status s = NRF_OK;
    double t0 = nrf_now();
    size_t at = 0;
    for (int k = 0; k < n && s == NRF_OK; k++) {
        /* rendering only uses the model's scratch buffers */
        s = nrf_render_view((nrf_model *)m, &tc[k], bg, &vb);
        size_t np = (size_t)tc[k].w * tc[k].h;
        if (s == NRF_OK) memcpy(rgb + 3 * at, vb.rgb, sizeof(float) * 3 * np);
        at += np;
    }
    nrf_view_buffers_free(&vb);
    if (s != NRF_OK) {
        nrf_free(rgb);
        return s;
    }
    nrf_log("bake: rendered %d teacher views (%zu pixels) between the training cameras in %.1fs", n,
            total, nrf_now() - t0);
    *trgb = rgb;
    return NRF_OK;
}

void nrf_bake_opts_default(nrf_bake_opts *o) {
    memset(o, 0, sizeof *o);
    o->res = 0, o->step = 1.25f, o->min_alpha = 0.01f, o->cull = 0.1f;
    o->fit_seconds = 180;
    o->fit_bg[0] = o->fit_bg[1] = o->fit_bg[2] = 1;
    o->fit_teacher = -1; /* the scene's: see bake.h */
    o->fit_smooth = -1;
    o->fit_density = 1;
}

nrf_status nrf_bake(const nrf_model *m, const nrf_bake_opts *o, nrf_baked *out) {
    const float *P;
    nrf_field *f = nrf_model_geometry_field(m, &P);
    int head = f->diffuse_feat != 0; /* the bake-friendly head; else colours from the views */
    int contract = m->cfg.contract != 0, R = o->res > 0 ? o->res : nrf_bake_default_res(contract);
    memset(out, 0, sizeof *out);
    out->contract = contract;
    memcpy(out->aabb, m->aabb, sizeof out->aabb);
    out->near = m->near;
    out->far = m->far;
    /* NDC (forward-facing): the field's box is the NDC one and rays are straight in it, so the
     * lattice is a bounded one over it; cameras' rays go in through nrf_ndc_ray */
    out->ndc = m->cfg.ndc != 0 && !contract;
    out->ndc_whf[0] = (float)m->cfg.ndc_w, out->ndc_whf[1] = (float)m->cfg.ndc_h;
    out->ndc_whf[2] = (float)m->cfg.ndc_f;
    out->step = o->step > 0 ? o->step : 1.0f;
    float dt = out->step * cell_world(m, R, contract);
    float min_alpha = o->min_alpha > 0 ? o->min_alpha : 0.01f;
    /* The model's occupancy grid bounds where density counts; tolerances in its cells: a coarse
     * cell's half width (its centre stands for the cell), a lattice point's rounding. */
    const nrf_occgrid *occ = nrf_model_occupancy(m);
    /* code 1: min_alpha opacity over one step, or the grid's threshold where that is lower
     * (density the neural renderer samples; a finer step would otherwise raise the floor and
     * drop thin matter that adds up along a ray) */
    float thr = min_alpha / dt;
    if (occ && occ->threshold > 0 && occ->threshold < thr) thr = occ->threshold;
    out->log_lo = logf(thr);
    out->log_hi = logf(ALPHA_HI / dt);
    nrf_baked_set_lut(out);
    NRF_TRY(nrf_baked_alloc(out, R, 0));
    int rb = R / NRF_BAKED_BLOCK, rc = R / 2; /* coarse cells: 4 per block side */
    size_t nblk = (size_t)rb * rb * rb, ncoarse = (size_t)rc * rc * rc;
    uint8_t *keep = calloc(nblk, 1);
    float *xyz = nrf_alloc(sizeof(float) * 3 * QUERY), *sig = nrf_alloc(sizeof(float) * QUERY);
    nrf_status s = keep && xyz && sig ? NRF_OK : nrf_fail(NRF_ERR_NOMEM, "out of memory baking");
    float ctol = occ ? 0.5f * (float)occ->res / (float)rc : 0, ftol = 1e-3f;
    /* coarse pass: cell centres; a dense one marks the blocks within one coarse cell of it */
    for (size_t c0 = 0; s == NRF_OK && c0 < ncoarse; c0 += QUERY) {
        int cnt = ncoarse - c0 < QUERY ? (int)(ncoarse - c0) : QUERY;
#pragma omp parallel for schedule(static)
        for (int i = 0; i < cnt; i++) {
            size_t c = c0 + (size_t)i;
            float u[3] = {((float)(c % rc) + 0.5f) / rc, ((float)(c / rc % rc) + 0.5f) / rc,
                          ((float)(c / rc / rc) + 0.5f) / rc};
            nrf_space_from_unit(m->aabb, contract, u, xyz + 3 * (size_t)i);
        }
        s = nrf_model_density(m, cnt, xyz, sig, QUERY);
        for (int i = 0; s == NRF_OK && i < cnt; i++) {
            if (!(sig[i] > thr) || !occ_sampled(occ, xyz + 3 * (size_t)i, ctol)) continue;
            size_t c = c0 + (size_t)i;
            int ci[3] = {(int)(c % rc), (int)(c / rc % rc), (int)(c / rc / rc)}, lo[3], hi[3];
            for (int k = 0; k < 3; k++) {
                lo[k] = (ci[k] - 1) * 2 / NRF_BAKED_BLOCK,
                hi[k] = (ci[k] + 1) * 2 / NRF_BAKED_BLOCK;
                lo[k] = lo[k] < 0 ? 0 : lo[k];
                hi[k] = hi[k] >= rb ? rb - 1 : hi[k];
            }
            for (int z = lo[2]; z <= hi[2]; z++)
                for (int y = lo[1]; y <= hi[1]; y++)
                    for (int x = lo[0]; x <= hi[0]; x++) keep[((size_t)z * rb + y) * rb + x] = 1;
        }
    }
    nrf_free(xyz);
    nrf_free(sig);
    size_t nkeep = 0;
    for (size_t i = 0; keep && i < nblk; i++) nkeep += keep[i];
    uint32_t *list = s == NRF_OK ? malloc(sizeof(uint32_t) * (nkeep ? nkeep : 1)) : NULL;
    uint8_t *atlas = s == NRF_OK ? nrf_alloc(NRF_BAKED_BLOCK_BYTES * (nkeep ? nkeep : 1)) : NULL;
    if (s == NRF_OK && (!list || !atlas))
        s = nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu baked blocks", nkeep);
    for (size_t i = 0, j = 0; s == NRF_OK && i < nblk; i++)
        if (keep[i]) list[j++] = (uint32_t)i;
    nrf_log("bake: %zu of %zu blocks (%d^3 cells) after the coarse pass", nkeep, nblk, R);
    /* fine pass: every lattice point of the kept blocks */
    size_t fp = (size_t)FINE_BLOCKS * NRF_BAKED_PTS;
    float *fx = nrf_alloc(sizeof(float) * 3 * fp), *fs = nrf_alloc(sizeof(float) * fp),
          *fd = nrf_alloc(sizeof(float) * 3 * fp),
          *ff = nrf_alloc(sizeof(float) * NRF_BAKE_FEAT * fp);
    if (s == NRF_OK && (!fx || !fs || !fd || !ff))
        s = nrf_fail(NRF_ERR_NOMEM, "out of memory baking");
    int nb = 0;
    for (size_t b0 = 0; s == NRF_OK && b0 < nkeep; b0 += FINE_BLOCKS) {
        int cb = nkeep - b0 < FINE_BLOCKS ? (int)(nkeep - b0) : FINE_BLOCKS;
        int np = cb * NRF_BAKED_PTS;
#pragma omp parallel for schedule(static)
        for (int i = 0; i < np; i++) {
            uint32_t blk = list[b0 + (size_t)(i / NRF_BAKED_PTS)];
            int p = i % NRF_BAKED_PTS, B = NRF_BAKED_BP;
            int g[3] = {(int)(blk % rb) * NRF_BAKED_BLOCK + p % B,
                        (int)(blk / rb % rb) * NRF_BAKED_BLOCK + p / B % B,
                        (int)(blk / rb / rb) * NRF_BAKED_BLOCK + p / B / B};
            float u[3] = {(float)g[0] / R, (float)g[1] / R, (float)g[2] / R};
            nrf_space_from_unit(m->aabb, contract, u, fx + 3 * (size_t)i);
        }
        if (head) {
            s = nrf_model_diffuse(m, np, fx, fs, fd, ff, QUERY);
        } else {
            s = nrf_model_density(m, np, fx, fs, QUERY);
            memset(fd, 0, sizeof(float) * 3 * fp);
            memset(ff, 0, sizeof(float) * NRF_BAKE_FEAT * fp);
        }
        for (int j = 0; s == NRF_OK && j < cb; j++) {
            uint8_t *q = atlas + (size_t)nb * NRF_BAKED_BLOCK_BYTES;
            int any = 0;
            for (int p = 0; p < NRF_BAKED_PTS; p++) {
                size_t i = (size_t)j * NRF_BAKED_PTS + p;
                uint8_t *e = q + (size_t)p * NRF_BAKED_CH;
                e[0] = occ_sampled(occ, fx + 3 * i, ftol) ? nrf_baked_code(out, fs[i]) : 0;
                any |= e[0];
                for (int c = 0; c < 7; c++) {
                    float v = c < 3 ? fd[3 * i + c] : ff[NRF_BAKE_FEAT * i + (c - 3)];
                    v = v < 0 ? 0 : v > 1 ? 1 : v;
                    e[1 + c] = (uint8_t)(v * 255.0f + 0.5f);
                }
            }
            if (any) out->index[list[b0 + j]] = (uint32_t)nb++;
        }
    }
    nrf_free(fx);
    nrf_free(fs);
    nrf_free(fd);
    nrf_free(ff);
    free(keep);
    free(list);
    if (s == NRF_OK && !head) {
        memset(&out->mlp, 0, sizeof out->mlp); /* no residual: the colour is the diffuse one */
    } else if (s == NRF_OK) {
        const nrf_appearance *app = nrf_model_appearance(m);
        float code[NRF_APPEARANCE_MAX_DIM];
        if (app && f->cond_dim == app->dim) nrf_appearance_render_code(app, P, code);
        s = nrf_ngp_view_mlp(f, P, app && f->cond_dim == app->dim ? code : NULL, &out->mlp);
    }
    if (s != NRF_OK) {
        nrf_free(atlas);
        nrf_baked_free(out);
        return s;
    }
    nrf_free(out->atlas);
    out->atlas = atlas;
    out->nb = nb;
    /* The fit's teacher cameras are drawn before culling, which keeps the blocks only they see:
     * views between the training cameras look through space no training ray weighs (fog near
     * the cameras), and without those blocks they show the background there (cup: 27.02 ->
     * 27.37 dB held out, 56.4 -> 59.4 MB; fox unchanged, 29.73 / 29.72; BENCHMARKS.md) */
    float share = o->fit_teacher >= 0 ? o->fit_teacher : m->cfg.contract ? 0.5f : 0.0f;
    int fit = o->fit_ds && o->fit_seconds > 0;
    nrf_camera *tc = NULL;
    size_t tpix = 0;
    if (fit && share > 0 && o->fit_ds->n > 0)
        s = teacher_cameras(o->fit_ds->cams, o->fit_ds->n, 20261224, &tc, &tpix);
    int ntc = tc ? o->fit_ds->n : 0;
    if (s == NRF_OK && o->cull > 0 && o->ncams > 0) s = cull_blocks(out, o, tc, ntc);
    if (s == NRF_OK && !head) {
        const nrf_camera *cams = o->ncams > 0 ? o->cams : m->train_cams;
        int ncams = o->ncams > 0 ? o->ncams : m->train_cams ? m->n_images : 0;
        s = ncams > 0 ? NRF_OK
                      : nrf_fail(NRF_ERR_ARG, "a model without the bake-friendly head (train "
                                              "--bakeable) bakes its colours from the training "
                                              "views: give --data DIR");
        if (s == NRF_OK) s = colors_from_views(out, m, cams, ncams, o->fit_ds, o->fit_bg);
    }
    if (s == NRF_OK && fit) {
        nrf_bake_fit_opts fo;
        memset(&fo, 0, sizeof fo);
        fo.ds = o->fit_ds, fo.seconds = o->fit_seconds, fo.init_mlp = !head, fo.seed = 20261224;
        memcpy(fo.bg, o->fit_bg, sizeof fo.bg);
        float *trgb = NULL;
        if (tc) s = teacher_render(m, tc, ntc, tpix, o->fit_bg, &trgb);
        fo.tcams = tc, fo.ntcams = ntc, fo.trgb = trgb;
        fo.teacher_share = share;
        fo.smooth = o->fit_smooth >= 0 ? o->fit_smooth : contract ? 1e-3f : 0.0f;
        fo.density = o->fit_density;
        if (s == NRF_OK) s = nrf_bake_fit(out, &fo);
        nrf_free(trgb);
    }
    free(tc);
    if (s == NRF_OK) s = nrf_baked_clear_unread(out);
    if (s != NRF_OK) {
        nrf_baked_free(out);
        return s;
    }
    NRF_TRY(nrf_baked_prepare(out));
    nrf_log("bake: %d blocks hold density (%.1f MB)", out->nb,
            (double)out->nb * NRF_BAKED_BLOCK_BYTES / 1e6);
    return NRF_OK;
}
