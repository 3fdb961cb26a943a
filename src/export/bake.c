/* The bake (export/bake.h). */
#include "export/bake.h"

#include "core/log.h"
#include "core/mem.h"
#include "render/occgrid.h"
#include "scene/space.h"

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

/* Visibility culling: every pixel ray of the cameras marched through the lattice; the blocks
 * that give no ray a share of at least o->cull of its colour (the sum of the weights of its
 * samples in the block) are dropped (the atlas compacted in order, the index renumbered). */
static nrf_status cull_blocks(nrf_baked *b, const nrf_bake_opts *o) {
    NRF_TRY(nrf_baked_prepare(b));
    size_t maxpix = 0;
    for (int k = 0; k < o->ncams; k++)
        if ((size_t)o->cams[k].w * o->cams[k].h > maxpix)
            maxpix = (size_t)o->cams[k].w * o->cams[k].h;
    float *wmax = calloc((size_t)(b->nb > 0 ? b->nb : 1), sizeof(float));
    float *ro = nrf_alloc(sizeof(float) * 3 * (maxpix ? maxpix : 1)),
          *rd = nrf_alloc(sizeof(float) * 3 * (maxpix ? maxpix : 1));
    nrf_status s = wmax && ro && rd ? NRF_OK : nrf_fail(NRF_ERR_NOMEM, "out of memory culling");
    for (int k = 0; s == NRF_OK && k < o->ncams; k++) {
        const nrf_camera *c = &o->cams[k];
        int w = c->w;
#pragma omp parallel for schedule(static)
        for (int y = 0; y < c->h; y++)
            for (int x = 0; x < w; x++) {
                size_t i = (size_t)y * w + x;
                nrf_camera_ray(c, (float)x + 0.5f, (float)y + 0.5f, ro + 3 * i, rd + 3 * i);
            }
        s = nrf_baked_visibility(b, w * c->h, ro, rd, wmax);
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
            nrf_log("bake: %d of %d blocks seen by the %d cameras (weight >= %g)", nb, b->nb,
                    o->ncams, (double)o->cull);
            b->nb = nb;
        }
        free(map);
    }
    free(wmax);
    return s;
}

nrf_status nrf_bake(const nrf_model *m, const nrf_bake_opts *o, nrf_baked *out) {
    const float *P;
    nrf_field *f = nrf_model_geometry_field(m, &P);
    if (!f->diffuse_feat)
        return nrf_fail(NRF_ERR_ARG, "the model has no bake-friendly colour head: train it with "
                                     "--bakeable");
    if (m->cfg.ndc)
        return nrf_fail(
            NRF_ERR_ARG,
            "baking a forward-facing (NDC) model is not supported (train it with --no-ndc)");
    int R = o->res, contract = m->cfg.contract != 0;
    memset(out, 0, sizeof *out);
    out->contract = contract;
    memcpy(out->aabb, m->aabb, sizeof out->aabb);
    out->near = m->near;
    out->far = m->far;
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
        s = nrf_model_diffuse(m, np, fx, fs, fd, ff, QUERY);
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
    if (s == NRF_OK) {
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
    if (o->cull > 0 && o->ncams > 0) {
        s = cull_blocks(out, o);
        if (s != NRF_OK) {
            nrf_baked_free(out);
            return s;
        }
    }
    s = nrf_baked_clear_unread(out);
    if (s != NRF_OK) {
        nrf_baked_free(out);
        return s;
    }
    NRF_TRY(nrf_baked_prepare(out));
    nrf_log("bake: %d blocks hold density (%.1f MB)", out->nb,
            (double)out->nb * NRF_BAKED_BLOCK_BYTES / 1e6);
    return NRF_OK;
}
