/* The baked architecture (model/arch_baked.h; the file format: docs/baked.md). Its parameter
 * block is the view MLP (so the model file's finiteness checks cover it); the lattice lives in
 * the architecture's state. */
#include "model/arch_baked.h"

#include "core/mem.h"
#include "io/nrf.h"
#include "scene/space.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#define MLP_FLOATS (sizeof(nrf_view_mlp) / sizeof(float))

typedef struct {
    nrf_field base; /* the geometry: the lattice behind the field interface */
    nrf_baked b;
} baked_impl;

static baked_impl *impl(const nrf_model *m) {
    return (baked_impl *)m->impl;
}

extern const nrf_model_ops nrf_arch_baked;

const nrf_baked *nrf_baked_of(const nrf_model *m) {
    return m->ops == &nrf_arch_baked ? &impl(m)->b : NULL;
}

/* ---- the lattice as a field: trilinear lookups, the view MLP per sample ---- */

static void bf_destroy(nrf_field *f) {
    (void)f;
}
static nrf_status bf_reserve(nrf_field *f, int n) {
    (void)f, (void)n;
    return NRF_OK;
}
static void bf_init(nrf_field *f, float *p, nrf_rng *r) {
    (void)f, (void)p, (void)r;
}
static float bf_at(const nrf_baked *b, const float *x, float ch[7]) {
    float u[3], g[3];
    nrf_space_to_unit(b->aabb, b->contract, x, u);
    for (int k = 0; k < 3; k++) g[k] = u[k] * (float)b->res;
    return nrf_baked_lookup_ref(b, g, ch);
}
static void bf_forward(nrf_field *f, const float *P, int n, const float *xyz, const float *dir,
                       float *sigma, float *rgb) {
    (void)P;
    const nrf_baked *b = &((baked_impl *)f)->b;
    const nrf_field_aux *ax = f->aux;
#pragma omp parallel for schedule(static) if (n >= 4096)
    for (int i = 0; i < n; i++) {
        float ch[7];
        sigma[i] = bf_at(b, xyz + 3 * (size_t)i, ch);
        nrf_view_mlp_eval(&b->mlp, ch, ch + 3, dir + 3 * (size_t)i, rgb + 3 * (size_t)i);
        if (ax && ax->diffuse) memcpy(ax->diffuse + 3 * (size_t)i, ch, sizeof(float) * 3);
        if (ax && ax->feat)
            memcpy(ax->feat + (size_t)NRF_BAKE_FEAT * i, ch + 3, sizeof(float) * NRF_BAKE_FEAT);
    }
}
static void bf_backward(nrf_field *f, const float *p, float *dp, int n, const float *ds,
                        const float *dc) {
    (void)f, (void)p, (void)dp, (void)n, (void)ds, (void)dc; /* not trainable */
}
static void bf_density(nrf_field *f, const float *P, int n, const float *xyz, float *sigma) {
    (void)P;
    const nrf_baked *b = &((baked_impl *)f)->b;
#pragma omp parallel for schedule(static) if (n >= 4096)
    for (int i = 0; i < n; i++) {
        float ch[7];
        sigma[i] = bf_at(b, xyz + 3 * (size_t)i, ch);
    }
}
static const nrf_field_ops bf_ops = {"baked",    bf_destroy,  bf_reserve, bf_init,
                                     bf_forward, bf_backward, bf_density};

/* ---- the architecture ---- */

static void bk_config_default(nrf_config *c) {
    (void)c;
}

static nrf_status bk_check_config(const nrf_config *c, int training) {
    if (training)
        return nrf_fail(NRF_ERR_ARG, "a baked model is not trainable (nerfc export baked makes "
                                     "one from a model trained with --bakeable)");
    if (c->appearance || c->optimize_cameras)
        return nrf_fail(NRF_ERR_FORMAT, "a baked model has no appearance codes or camera "
                                        "corrections");
    if (c->ndc && c->contract)
        return nrf_fail(NRF_ERR_FORMAT, "a baked model is in NDC or contracted space, not both");
    if (c->ndc && !(c->ndc_w >= 1 && c->ndc_h >= 1 && c->ndc_f > 0 && c->ndc_w <= 1e6 &&
                    c->ndc_h <= 1e6 && c->ndc_f <= 1e9))
        return nrf_fail(NRF_ERR_FORMAT, "a baked NDC model without its image size and focal");
    return NRF_OK;
}

/* The asset's version, lattice size and block count, checked before anything is allocated. */
static nrf_status get_shape(const nrf_mf *r, int *ver, int *res, int64_t *nb) {
    int64_t v = 0, rs = 0;
    NRF_TRY(nrf_mf_get_i64(r, "bake.version", &v));
    if (v != 1 && v != NRF_BAKED_VERSION)
        return nrf_fail(NRF_ERR_FORMAT, "baked asset version %lld (this nerfc reads 1 and %d)",
                        (long long)v, NRF_BAKED_VERSION);
    *ver = (int)v;
    NRF_TRY(nrf_mf_get_i64(r, "bake.res", &rs));
    if (rs < NRF_BAKED_BLOCK || rs > NRF_BAKED_MAX_RES || rs % NRF_BAKED_BLOCK)
        return nrf_fail(NRF_ERR_FORMAT, "bake.res %lld: a multiple of %d up to %d", (long long)rs,
                        NRF_BAKED_BLOCK, NRF_BAKED_MAX_RES);
    *res = (int)rs;
    int64_t rb = rs / NRF_BAKED_BLOCK;
    if (v == 1) {
        int nd;
        int64_t sh[4];
        NRF_TRY(nrf_mf_tensor(r, "bake.atlas", NRF_DTYPE_U8, -1, NULL, &nd, sh));
        if (nd != 2 || sh[1] != (int64_t)NRF_BAKED_BLOCK_BYTES)
            return nrf_fail(NRF_ERR_FORMAT, "tensor 'bake.atlas' is not [blocks][%zu]",
                            NRF_BAKED_BLOCK_BYTES);
        *nb = sh[0];
    } else {
        NRF_TRY(nrf_mf_get_i64(r, "bake.blocks", nb));
        NRF_TRY(nrf_mf_tensor(r, "bake.atlas_z", NRF_DTYPE_U8, -1, NULL, NULL, NULL));
    }
    if (*nb < 0 || *nb > rb * rb * rb)
        return nrf_fail(NRF_ERR_FORMAT, "the atlas has %lld blocks, the grid only %lld",
                        (long long)*nb, (long long)(rb * rb * rb));
    return NRF_OK;
}

/* The stored form of the atlas (version 2). A block's points on its +x (+y, +z) face are the
 * -x (-y, -z) face of the block next to it; where that block is in the atlas they are left out
 * and copied back from it on loading. What is left is written planar: byte c of every stored
 * point, then byte c + 1 (deflate then finds each channel's runs and smooth stretches). */
typedef struct {
    uint8_t *flags; /* [nb] bit k: the block at +e_k is in the atlas */
    uint32_t *cell; /* [nb] the block's position in the index (x fastest) */
    size_t *first;  /* [nb + 1] stored points before the block */
} atlas_plan;

static void plan_free(atlas_plan *p) {
    free(p->flags), free(p->cell), free(p->first);
}

static inline int point_stored(int p, int f) {
    int x = p % NRF_BAKED_BP, y = p / NRF_BAKED_BP % NRF_BAKED_BP,
        z = p / (NRF_BAKED_BP * NRF_BAKED_BP);
    return !((x == NRF_BAKED_BLOCK && (f & 1)) || (y == NRF_BAKED_BLOCK && (f & 2)) ||
             (z == NRF_BAKED_BLOCK && (f & 4)));
}

/* From the index; with check (loading), fails on an atlas block named twice. */
static nrf_status plan_make(const nrf_baked *b, int check, atlas_plan *p) {
    int nb = b->nb, rb = b->res / NRF_BAKED_BLOCK;
    size_t nblk = (size_t)rb * rb * rb;
    p->flags = calloc((size_t)nb + 1, 1);
    p->cell = malloc(sizeof(uint32_t) * ((size_t)nb + 1));
    p->first = malloc(sizeof(size_t) * ((size_t)nb + 1));
    if (!p->flags || !p->cell || !p->first) {
        plan_free(p);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the atlas");
    }
    for (int i = 0; i < nb; i++) p->cell[i] = NRF_BAKED_EMPTY;
    for (size_t c = 0; c < nblk; c++) {
        uint32_t a = b->index[c];
        if (a >= (uint32_t)nb) continue; /* empty (the loader refuses entries past the atlas) */
        if (check && p->cell[a] != NRF_BAKED_EMPTY) {
            plan_free(p);
            return nrf_fail(NRF_ERR_FORMAT, "bake.index names atlas block %u twice", a);
        }
        p->cell[a] = (uint32_t)c;
        int x = (int)(c % rb), y = (int)(c / rb % rb), z = (int)(c / rb / rb), f = 0;
        if (x + 1 < rb && b->index[c + 1] < (uint32_t)nb) f |= 1;
        if (y + 1 < rb && b->index[c + rb] < (uint32_t)nb) f |= 2;
        if (z + 1 < rb && b->index[c + (size_t)rb * rb] < (uint32_t)nb) f |= 4;
        p->flags[a] = (uint8_t)f;
    }
    p->first[0] = 0;
    for (int i = 0; i < nb; i++) {
        size_t k = 0;
        for (int q = 0; q < NRF_BAKED_PTS; q++) k += (size_t)point_stored(q, p->flags[i]);
        p->first[i + 1] = p->first[i] + k;
    }
    return NRF_OK;
}

/* atlas -> pl [NRF_BAKED_CH][first[nb]] */
static void pack_atlas(const nrf_baked *b, const atlas_plan *p, uint8_t *pl) {
    size_t ns = p->first[b->nb];
#pragma omp parallel for schedule(static)
    for (int c = 0; c < NRF_BAKED_CH; c++) {
        uint8_t *o = pl + (size_t)c * ns;
        for (int i = 0; i < b->nb; i++) {
            const uint8_t *blk = b->atlas + (size_t)i * NRF_BAKED_BLOCK_BYTES;
            for (int q = 0; q < NRF_BAKED_PTS; q++)
                if (point_stored(q, p->flags[i])) *o++ = blk[(size_t)q * NRF_BAKED_CH + c];
        }
    }
}

/* pl -> atlas, then the left-out faces from the blocks beside them. Those lie at larger
 * index positions, so filling in falling index order finds every source complete. */
static void unpack_atlas(nrf_baked *b, const atlas_plan *p, const uint8_t *pl) {
    size_t ns = p->first[b->nb];
    int rb = b->res / NRF_BAKED_BLOCK, P = NRF_BAKED_BP;
#pragma omp parallel for schedule(static)
    for (int c = 0; c < NRF_BAKED_CH; c++) {
        const uint8_t *s = pl + (size_t)c * ns;
        for (int i = 0; i < b->nb; i++) {
            uint8_t *blk = b->atlas + (size_t)i * NRF_BAKED_BLOCK_BYTES;
            for (int q = 0; q < NRF_BAKED_PTS; q++)
                if (point_stored(q, p->flags[i])) blk[(size_t)q * NRF_BAKED_CH + c] = *s++;
        }
    }
    size_t nblk = (size_t)rb * rb * rb, step[3] = {1, (size_t)rb, (size_t)rb * rb};
    for (size_t c = nblk; c-- > 0;) {
        uint32_t a = b->index[c];
        if (a == NRF_BAKED_EMPTY || !p->flags[a]) continue;
        uint8_t *blk = b->atlas + (size_t)a * NRF_BAKED_BLOCK_BYTES;
        for (int q = 0; q < NRF_BAKED_PTS; q++) {
            int f = p->flags[a];
            if (point_stored(q, f)) continue;
            int l[3] = {q % P, q / P % P, q / (P * P)}, k = 0;
            while (!(l[k] == NRF_BAKED_BLOCK && (f >> k & 1))) k++;
            l[k] = 0;
            const uint8_t *src = b->atlas + (size_t)b->index[c + step[k]] * NRF_BAKED_BLOCK_BYTES;
            memcpy(blk + (size_t)q * NRF_BAKED_CH,
                   src + (size_t)((l[2] * P + l[1]) * P + l[0]) * NRF_BAKED_CH, NRF_BAKED_CH);
        }
    }
}

/* Inflates the zlib stream z [zn] into exactly want bytes at out; anything else is an error. */
static nrf_status inflate_exact(const uint8_t *z, size_t zn, uint8_t *out, size_t want) {
    z_stream st;
    memset(&st, 0, sizeof st);
    if (inflateInit(&st) != Z_OK) return nrf_fail(NRF_ERR_NOMEM, "out of memory (zlib)");
    st.next_in = (Bytef *)z;
    st.next_out = out;
    size_t in_left = zn, out_left = want;
    int rc = Z_OK;
    while (rc == Z_OK) {
        /* zlib counts in uInt: feed and drain in pieces of at most 1 GiB */
        uInt ci = in_left > (1u << 30) ? (1u << 30) : (uInt)in_left;
        uInt co = out_left > (1u << 30) ? (1u << 30) : (uInt)out_left;
        st.avail_in = ci, st.avail_out = co;
        rc = inflate(&st, Z_NO_FLUSH);
        in_left -= ci - st.avail_in, out_left -= co - st.avail_out;
        if (rc == Z_OK && st.avail_in == ci && st.avail_out == co) rc = Z_BUF_ERROR;
    }
    inflateEnd(&st);
    if (rc != Z_STREAM_END || out_left || in_left)
        return nrf_fail(NRF_ERR_FORMAT,
                        "tensor 'bake.atlas_z' does not inflate to the %zu bytes "
                        "of the atlas (%s)",
                        want,
                        rc == Z_DATA_ERROR ? "corrupt stream"
                        : out_left         ? "too short"
                                           : "too long");
    return NRF_OK;
}

static nrf_status bk_check_file(const nrf_mf *r, const nrf_config *c) {
    (void)c;
    int ver = 0, res = 0;
    int64_t nb = 0;
    NRF_TRY(get_shape(r, &ver, &res, &nb));
    size_t rb = (size_t)(res / NRF_BAKED_BLOCK);
    NRF_TRY(nrf_model_expect_tensor(r, "bake.index", rb * rb * rb));
    NRF_TRY(nrf_model_expect_tensor(r, "bake.mlp", MLP_FLOATS));
    const double *lr;
    int n;
    NRF_TRY(nrf_mf_get_f64s(r, "bake.log_range", &lr, &n));
    if (n != 2 || !(fabs(lr[0]) < 100 && fabs(lr[1]) < 100 && lr[0] < lr[1]))
        return nrf_fail(NRF_ERR_FORMAT, "bake.log_range is not two increasing values in "
                                        "(-100, 100)");
    double st;
    NRF_TRY(nrf_mf_get_f64(r, "bake.step", &st));
    if (!(st >= 0.05 && st <= 8))
        return nrf_fail(NRF_ERR_FORMAT, "bake.step %g out of [0.05, 8] cells", st);
    return NRF_OK;
}

static nrf_status bk_create(nrf_model *m, const nrf_model_geom *g) {
    if (m->training) return bk_check_config(&m->cfg, 1);
    baked_impl *v = calloc(1, sizeof *v);
    if (!v) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    m->impl = v;
    v->base.ops = &bf_ops;
    v->base.diffuse_feat = NRF_BAKE_FEAT;
    v->b.near = g->near;
    v->b.far = g->far;
    memcpy(v->b.aabb, g->aabb, sizeof v->b.aabb);
    v->b.contract = m->cfg.contract != 0;
    /* NDC: nrf_model_render takes the cameras' rays into NDC before the lattice sees them */
    v->b.ndc = m->cfg.ndc != 0;
    v->b.ndc_whf[0] = (float)m->cfg.ndc_w, v->b.ndc_whf[1] = (float)m->cfg.ndc_h;
    v->b.ndc_whf[2] = (float)m->cfg.ndc_f;
    v->b.step = 1;
    m->n_params = MLP_FLOATS;
    m->rays_next = 1;
    return NRF_OK;
}

static void bk_destroy(nrf_model *m) {
    baked_impl *v = impl(m);
    if (!v) return;
    nrf_baked_free(&v->b);
    free(v);
    m->impl = NULL;
}

static void bk_init_params(nrf_model *m, nrf_rng *rng) {
    (void)rng;
    memcpy(m->params, &impl(m)->b.mlp, sizeof(nrf_view_mlp));
}

static int bk_param_groups(const nrf_model *m, nrf_param_group *g) {
    g[0] = (nrf_param_group){0, m->n_params, 0.0};
    return 1;
}

static int bk_batch_rays(const nrf_model *m) {
    (void)m;
    return 1;
}

static double bk_train_batch(nrf_model *m, const nrf_ray_batch *b) {
    (void)m, (void)b;
    return NAN;
}

static nrf_status bk_render(nrf_model *m, int n, const float *o, const float *d, const float bg[3],
                            float *rgb, float *depth, float *opacity) {
    return nrf_baked_render(&impl(m)->b, n, o, d, bg, rgb, depth, opacity);
}

static nrf_field *bk_geometry(const nrf_model *m, const float **params) {
    *params = m->params;
    return &impl(m)->base;
}

static nrf_status bk_save(const nrf_model *m, nrf_mf_writer *w) {
    const nrf_baked *b = &impl(m)->b;
    int64_t rb = b->res / NRF_BAKED_BLOCK, ni = rb * rb * rb, nm = (int64_t)MLP_FLOATS;
    double lr[2] = {b->log_lo, b->log_hi};
    atlas_plan p;
    NRF_TRY(plan_make(b, 0, &p));
    size_t raw = p.first[b->nb] * NRF_BAKED_CH;
    uLongf zn = compressBound((uLong)raw);
    uint8_t *pl = nrf_alloc(raw ? raw : 1), *z = nrf_alloc(zn);
    nrf_status s = pl && z ? NRF_OK : nrf_fail(NRF_ERR_NOMEM, "out of memory saving the atlas");
    if (s == NRF_OK) {
        pack_atlas(b, &p, pl);
        if (compress2(z, &zn, pl, (uLong)raw, 6) != Z_OK)
            s = nrf_fail(NRF_ERR_NOMEM, "deflating the atlas failed");
    }
    plan_free(&p);
    int64_t zs = (int64_t)zn;
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "bake.version", NRF_BAKED_VERSION);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "bake.res", b->res);
    if (s == NRF_OK) s = nrf_mf_set_i64(w, "bake.blocks", b->nb);
    if (s == NRF_OK) s = nrf_mf_set_f64(w, "bake.step", b->step);
    if (s == NRF_OK) s = nrf_mf_set_f64s(w, "bake.log_range", lr, 2);
    if (s == NRF_OK) s = nrf_mf_add_tensor(w, "bake.mlp", NRF_DTYPE_F32, 1, &nm, m->params);
    if (s == NRF_OK) s = nrf_mf_add_tensor(w, "bake.index", NRF_DTYPE_U32, 1, &ni, b->index);
    if (s == NRF_OK) s = nrf_mf_add_tensor(w, "bake.atlas_z", NRF_DTYPE_U8, 1, &zs, z);
    nrf_free(pl);
    nrf_free(z);
    return s;
}

static nrf_status bk_load(nrf_model *m, const nrf_mf *r) {
    baked_impl *v = impl(m);
    int ver = 0, res = 0;
    int64_t nb = 0;
    NRF_TRY(get_shape(r, &ver, &res, &nb));
    NRF_TRY(nrf_baked_alloc(&v->b, res, (int)nb));
    const void *data;
    size_t rb = (size_t)(res / NRF_BAKED_BLOCK), ni = rb * rb * rb;
    NRF_TRY(nrf_mf_tensor(r, "bake.index", NRF_DTYPE_U32, (int64_t)ni, &data, NULL, NULL));
    memcpy(v->b.index, data, sizeof(uint32_t) * ni);
    for (size_t i = 0; i < ni; i++)
        if (v->b.index[i] != NRF_BAKED_EMPTY && v->b.index[i] >= (uint32_t)nb)
            return nrf_fail(NRF_ERR_FORMAT, "bake.index[%zu] = %u: only %lld blocks", i,
                            v->b.index[i], (long long)nb);
    size_t raw = NRF_BAKED_BLOCK_BYTES * (size_t)nb;
    if (ver == 1) {
        NRF_TRY(nrf_mf_tensor(r, "bake.atlas", NRF_DTYPE_U8, (int64_t)raw, &data, NULL, NULL));
        memcpy(v->b.atlas, data, raw);
    } else {
        int64_t zn[4];
        int nd = 0;
        NRF_TRY(nrf_mf_tensor(r, "bake.atlas_z", NRF_DTYPE_U8, -1, &data, &nd, zn));
        if (nd != 1) return nrf_fail(NRF_ERR_FORMAT, "tensor 'bake.atlas_z' is not 1-D");
        atlas_plan p;
        NRF_TRY(plan_make(&v->b, 1, &p));
        size_t packed = p.first[nb] * NRF_BAKED_CH;
        uint8_t *pl = nrf_alloc(packed ? packed : 1);
        nrf_status s = pl ? inflate_exact(data, (size_t)zn[0], pl, packed)
                          : nrf_fail(NRF_ERR_NOMEM, "out of memory for the atlas");
        if (s == NRF_OK) unpack_atlas(&v->b, &p, pl);
        nrf_free(pl);
        plan_free(&p);
        NRF_TRY(s);
    }
    NRF_TRY(nrf_mf_tensor(r, "bake.mlp", NRF_DTYPE_F32, (int64_t)MLP_FLOATS, &data, NULL, NULL));
    memcpy(m->params, data, sizeof(nrf_view_mlp));
    memcpy(&v->b.mlp, data, sizeof(nrf_view_mlp));
    const double *lr;
    int n;
    double st;
    NRF_TRY(nrf_mf_get_f64s(r, "bake.log_range", &lr, &n));
    NRF_TRY(nrf_mf_get_f64(r, "bake.step", &st));
    v->b.log_lo = (float)lr[0];
    v->b.log_hi = (float)lr[1];
    v->b.step = (float)st;
    NRF_TRY(nrf_baked_prepare(&v->b));
    for (size_t i = 0; i < MLP_FLOATS; i++)
        if (!isfinite(m->params[i])) return nrf_fail(NRF_ERR_FORMAT, "bake.mlp is not finite");
    return NRF_OK;
}

nrf_status nrf_baked_model_adopt(nrf_model *m, nrf_baked *b) {
    baked_impl *v = impl(m);
    b->near = m->near, b->far = m->far;
    nrf_baked_free(&v->b);
    v->b = *b;
    memset(b, 0, sizeof *b);
    memcpy(m->params, &v->b.mlp, sizeof(nrf_view_mlp));
    return NRF_OK;
}

nrf_status nrf_baked_model_from(nrf_model *bm, const nrf_model *m, nrf_baked *b) {
    nrf_config cfg = m->cfg;
    snprintf(cfg.arch, sizeof cfg.arch, "baked");
    cfg.appearance = 0, cfg.optimize_cameras = 0;
    nrf_status st = nrf_model_create(bm, &cfg, NRF_GEOM(m->near, m->far, m->aabb, 0, 0), 0);
    if (st != NRF_OK) {
        nrf_baked_free(b);
        return st;
    }
    st = nrf_baked_model_adopt(bm, b);
    bm->views = m->views;
    memcpy(bm->frame, m->frame, sizeof bm->frame);
    bm->has_frame = m->has_frame;
    bm->step = m->step;
    memcpy(bm->data_dir, m->data_dir, sizeof bm->data_dir);
    if (st != NRF_OK) nrf_model_free(bm);
    return st;
}

static void bk_copy_state(nrf_model *dst, const nrf_model *src) {
    (void)dst, (void)src;
}

static void bk_describe(const nrf_model *m, char *buf, size_t cap) {
    const nrf_baked *b = &impl(m)->b;
    snprintf(buf, cap, "baked lattice %d^3, %d blocks of %d^3 cells (%.1f MB)", b->res, b->nb,
             NRF_BAKED_BLOCK, (double)b->nb * NRF_BAKED_BLOCK_BYTES / 1e6);
}

static void bk_demo_config(nrf_config *c) {
    (void)c;
}

const nrf_model_ops nrf_arch_baked = {
    .name = "baked",
    .summary = "a baked lattice (nerfc export baked; render and eval only)",
    .config_default = bk_config_default,
    .check_config = bk_check_config,
    .check_file = bk_check_file,
    .create = bk_create,
    .destroy = bk_destroy,
    .init_params = bk_init_params,
    .param_groups = bk_param_groups,
    .batch_rays = bk_batch_rays,
    .max_batch_rays = bk_batch_rays,
    .train_batch = bk_train_batch,
    .render = bk_render,
    .geometry = bk_geometry,
    .save = bk_save,
    .load = bk_load,
    .copy_state = bk_copy_state,
    .describe = bk_describe,
    .demo_config = bk_demo_config,
    .demo_side = 0,
    .default_seconds = 0,
    .query_batch = 1 << 16,
    .preview_side = 48,
    .log_density = 0,
};
