/* UV atlas: axis-projected charts, overlap-checked, shelf-packed; the texel -> surface map. */
#include "export/mesh_uv.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* A chart's plane: unit axes e1, e2 with e1 x e2 = n, the seed triangle's normal. */
static void chart_basis(const float n[3], float e1[3], float e2[3]) {
    /* the world axis least aligned with n */
    int a = fabsf(n[0]) <= fabsf(n[1]) && fabsf(n[0]) <= fabsf(n[2]) ? 0
            : fabsf(n[1]) <= fabsf(n[2])                             ? 1
                                                                     : 2;
    float w[3] = {0, 0, 0};
    w[a] = 1;
    e1[0] = w[1] * n[2] - w[2] * n[1], e1[1] = w[2] * n[0] - w[0] * n[2],
    e1[2] = w[0] * n[1] - w[1] * n[0];
    float l = sqrtf(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]);
    e1[0] /= l, e1[1] /= l, e1[2] /= l;
    e2[0] = n[1] * e1[2] - n[2] * e1[1], e2[1] = n[2] * e1[0] - n[0] * e1[2],
    e2[2] = n[0] * e1[1] - n[1] * e1[0];
}

static void project(const float e1[3], const float e2[3], const float p[3], float uv[2]) {
    uv[0] = e1[0] * p[0] + e1[1] * p[1] + e1[2] * p[2];
    uv[1] = e2[0] * p[0] + e2[1] * p[1] + e2[2] * p[2];
}

/* a chart takes the triangles within 60 degrees of its seed's normal (each keeps at least half
 * its area in the projection) */
#define NRF_UV_CONE 0.5f
/* charts of at most this many triangles give theirs to larger neighbours where they fit */
#define NRF_UV_SMALL 15

typedef struct {
    uint64_t key;
    int32_t face;
} edge_rec;

static int cmp_edge(const void *a, const void *b) {
    const edge_rec *x = a, *y = b;
    if (x->key != y->key) return x->key < y->key ? -1 : 1;
    return x->face < y->face ? -1 : x->face > y->face;
}

/* nbr[3 t + k]: the triangle across edge k (q[k] -> q[k+1]) of t, or -1 (border or an edge of
 * more than two triangles) */
static int32_t *edge_neighbours(const nrf_mesh *m) {
    size_t n = 3 * (size_t)m->n_tris;
    edge_rec *e = malloc(sizeof *e * (n ? n : 1));
    int32_t *nbr = malloc(sizeof(int32_t) * (n ? n : 1));
    if (!e || !nbr) {
        free(e), free(nbr);
        return NULL;
    }
    for (size_t i = 0; i < n; i++) {
        size_t t = i / 3, k = i % 3;
        uint32_t a = (uint32_t)m->tri[3 * t + k], b = (uint32_t)m->tri[3 * t + (k + 1) % 3];
        if (a > b) {
            uint32_t s = a;
            a = b, b = s;
        }
        e[i].key = ((uint64_t)a << 32) | b;
        e[i].face = (int32_t)i; /* corner slot: triangle and edge */
        nbr[i] = -1;
    }
    qsort(e, n, sizeof *e, cmp_edge);
    for (size_t i = 0; i < n;) {
        size_t j = i;
        while (j < n && e[j].key == e[i].key) j++;
        if (j - i == 2) {
            nbr[e[i].face] = e[i + 1].face / 3;
            nbr[e[i + 1].face] = e[i].face / 3;
        }
        i = j;
    }
    free(e);
    return nbr;
}

/* Open-addressing set of (chart, cell) keys: which texels of a chart are taken. */
typedef struct {
    uint64_t *k;
    size_t mask;
} cell_set;

static int cell_set_init(cell_set *s, size_t want) {
    size_t cap = 1024;
    while (cap < 2 * want) cap *= 2;
    s->k = malloc(sizeof(uint64_t) * cap);
    if (!s->k) return 0;
    memset(s->k, 0xff, sizeof(uint64_t) * cap);
    s->mask = cap - 1;
    return 1;
}

static size_t cell_hash(uint64_t k) {
    k ^= k >> 33;
    k *= 0xff51afd7ed558ccdULL;
    k ^= k >> 33;
    return (size_t)k;
}

static int cell_has(const cell_set *s, uint64_t k) {
    for (size_t i = cell_hash(k) & s->mask;; i = (i + 1) & s->mask) {
        if (s->k[i] == k) return 1;
        if (s->k[i] == UINT64_MAX) return 0;
    }
}

/* 0 when full */
static int cell_add(cell_set *s, uint64_t k, size_t *count) {
    if (2 * (*count + 1) > s->mask + 1) return 0;
    for (size_t i = cell_hash(k) & s->mask;; i = (i + 1) & s->mask) {
        if (s->k[i] == k) return 1;
        if (s->k[i] == UINT64_MAX) {
            s->k[i] = k;
            (*count)++;
            return 1;
        }
    }
}

/* The cells (size h) whose centres lie inside the 2D triangle a b c, shrunk by a hair so that
 * neighbours sharing an edge never share a cell; visit(x, y) for each, stopping when it returns
 * 0. Returns 0 when stopped. */
typedef int (*cell_fn)(void *ctx, int64_t x, int64_t y);
static int triangle_cells(const float a[2], const float b[2], const float c[2], float h,
                          cell_fn visit, void *ctx) {
    float area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if (!(fabsf(area) > 0)) return 1;
    float sg = area > 0 ? 1.0f : -1.0f, eps = 1e-4f * fabsf(area);
    int64_t x0 = (int64_t)floorf(fminf(a[0], fminf(b[0], c[0])) / h - 0.5f),
            x1 = (int64_t)ceilf(fmaxf(a[0], fmaxf(b[0], c[0])) / h - 0.5f),
            y0 = (int64_t)floorf(fminf(a[1], fminf(b[1], c[1])) / h - 0.5f),
            y1 = (int64_t)ceilf(fmaxf(a[1], fmaxf(b[1], c[1])) / h - 0.5f);
    for (int64_t y = y0; y <= y1; y++)
        for (int64_t x = x0; x <= x1; x++) {
            float px = ((float)x + 0.5f) * h, py = ((float)y + 0.5f) * h;
            float w0 = sg * ((b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]));
            float w1 = sg * ((c[0] - b[0]) * (py - b[1]) - (c[1] - b[1]) * (px - b[0]));
            float w2 = sg * ((a[0] - c[0]) * (py - c[1]) - (a[1] - c[1]) * (px - c[0]));
            if (w0 > eps && w1 > eps && w2 > eps && !visit(ctx, x, y)) return 0;
        }
    return 1;
}

typedef struct {
    cell_set *set;
    uint64_t chart;
    size_t *count;
    int full;
} cell_ctx;

static uint64_t cell_key(uint64_t chart, int64_t x, int64_t y) {
    /* 24 bits a coordinate (offset so negatives fit), 16 bits of chart (collisions between
     * charts only cost a spurious split) */
    uint64_t ux = (uint64_t)(x + (1 << 23)) & 0xffffff, uy = (uint64_t)(y + (1 << 23)) & 0xffffff;
    return (chart << 48) ^ (ux << 24) ^ uy;
}

static int cell_free_fn(void *ctx, int64_t x, int64_t y) {
    cell_ctx *c = ctx;
    return !cell_has(c->set, cell_key(c->chart, x, y));
}

static int cell_take_fn(void *ctx, int64_t x, int64_t y) {
    cell_ctx *c = ctx;
    if (!cell_add(c->set, cell_key(c->chart, x, y), c->count)) c->full = 1;
    return 1;
}

typedef struct {
    float lo[2], hi[2];
    float e1[3], e2[3], n[3]; /* the plane's axes and normal */
    int x0, y0, w, h;         /* placed rectangle in texels */
} chart_t;

typedef struct {
    float area;
    int32_t t;
} seed_rec;

static int cmp_seed(const void *a, const void *b) {
    const seed_rec *x = a, *y = b;
    if (x->area != y->area) return x->area > y->area ? -1 : 1;
    return x->t < y->t ? -1 : x->t > y->t;
}

typedef struct {
    int idx;
    float h;
} chart_order;

static int cmp_order(const void *a, const void *b) {
    const chart_order *x = a, *y = b;
    if (x->h != y->h) return x->h > y->h ? -1 : 1;
    return x->idx - y->idx;
}

/* Shelf packing at scale s: 1 when every chart fits in size x size (rectangles placed). */
static int pack(chart_t *ch, const chart_order *ord, int n, double s, int size, int pad) {
    int x = 0, y = 0, shelf = 0;
    for (int i = 0; i < n; i++) {
        chart_t *c = &ch[ord[i].idx];
        double ew = (double)(c->hi[0] - c->lo[0]) * s, eh = (double)(c->hi[1] - c->lo[1]) * s;
        if (ew > size || eh > size) return 0;
        int w = (int)ceil(ew) + 1 + 2 * pad, h = (int)ceil(eh) + 1 + 2 * pad;
        if (w > size || h > size) return 0;
        if (x + w > size) {
            y += shelf;
            x = 0;
            shelf = 0;
        }
        if (y + h > size) return 0;
        c->x0 = x, c->y0 = y, c->w = w, c->h = h;
        x += w;
        if (h > shelf) shelf = h;
    }
    return 1;
}

typedef struct {
    int32_t v, chart, slot;
} corner_rec;

static int cmp_corner(const void *a, const void *b) {
    const corner_rec *x = a, *y = b;
    if (x->v != y->v) return x->v < y->v ? -1 : 1;
    if (x->chart != y->chart) return x->chart < y->chart ? -1 : 1;
    return x->slot - y->slot;
}

nrf_status nrf_mesh_uv_atlas(nrf_mesh *m, int size, int pad, nrf_uv_info *info) {
    nrf_uv_info dummy;
    if (!info) info = &dummy;
    memset(info, 0, sizeof *info);
    if (size < 16 || size > 16384)
        return nrf_fail(NRF_ERR_ARG, "texture size %d out of range [16, 16384]", size);
    if (pad < 1 || pad > 16) return nrf_fail(NRF_ERR_ARG, "chart gutter %d out of [1, 16]", pad);
    if (!m->tri || m->n_tris == 0) return nrf_fail(NRF_ERR_ARG, "a UV atlas needs triangles");
    int nt = m->n_tris;
    nrf_status st = NRF_OK;
    float *fn = malloc(sizeof(float) * 3 * (size_t)nt);
    seed_rec *seeds = malloc(sizeof(seed_rec) * (size_t)nt);
    float *tarea = malloc(sizeof(float) * (size_t)nt);
    int32_t *cnt = NULL, *remap = NULL;
    int32_t *chart_of = malloc(sizeof(int32_t) * (size_t)nt);
    int32_t *queue = malloc(sizeof(int32_t) * (size_t)nt);
    int32_t *rej = malloc(sizeof(int32_t) * (size_t)nt); /* the chart that turned t away */
    int32_t *nbr = edge_neighbours(m);
    chart_t *ch = NULL;
    chart_order *ord = NULL;
    corner_rec *cr = NULL;
    cell_set set = {0};
    float *npos = NULL, *nnrm = NULL, *nuv = NULL;
    uint8_t *nrgb = NULL;
    if (!fn || !seeds || !tarea || !chart_of || !queue || !rej || !nbr) goto nomem;
    double total_area = 0;
    for (int t = 0; t < nt; t++) {
        const int32_t *q = m->tri + 3 * (size_t)t;
        const float *a = m->pos + 3 * (size_t)q[0], *b = m->pos + 3 * (size_t)q[1],
                    *c = m->pos + 3 * (size_t)q[2];
        float u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]},
              w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        float *n = fn + 3 * (size_t)t;
        n[0] = u[1] * w[2] - u[2] * w[1], n[1] = u[2] * w[0] - u[0] * w[2],
        n[2] = u[0] * w[1] - u[1] * w[0];
        float l = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        total_area += 0.5 * l;
        if (l > 0)
            n[0] /= l, n[1] /= l, n[2] /= l;
        else
            n[0] = n[1] = 0, n[2] = 1;
        seeds[t].area = tarea[t] = 0.5f * l;
        seeds[t].t = t;
    }
    float small_area = (float)(0.25 * total_area / nt);
    /* seeds: the largest triangles first (flat regions, where simplification left them large) */
    qsort(seeds, (size_t)nt, sizeof *seeds, cmp_seed);
    /* the overlap check works on cells about a texel: the area a texel would cover if the
     * charts filled half the texture */
    double h = sqrt(2.0 * total_area / ((double)size * size));
    if (!(h > 0) || !isfinite(h)) h = 1e-3;
    size_t cells_want = (size_t)(total_area / (h * h)) + 1024;
    if (!cell_set_init(&set, cells_want * 2)) goto nomem;
    size_t cells = 0;
    for (int t = 0; t < nt; t++) chart_of[t] = -1, rej[t] = -1;
    int n_charts = 0, cap_charts = 0;
    /* rounds: a triangle turned away by a chart seeds or joins a later one */
    for (int left = 1; left;) {
        left = 0;
        for (int si = 0; si < nt; si++) {
            int seed = seeds[si].t;
            if (chart_of[seed] >= 0) continue;
            if (n_charts == cap_charts) {
                cap_charts = cap_charts ? 2 * cap_charts : 1024;
                chart_t *p = realloc(ch, sizeof *ch * (size_t)cap_charts);
                if (!p) goto nomem;
                ch = p;
            }
            int c = n_charts++;
            chart_t *C = &ch[c];
            memset(C, 0, sizeof *C);
            const float *sn = fn + 3 * (size_t)seed;
            chart_basis(sn, C->e1, C->e2);
            memcpy(C->n, sn, sizeof C->n);
            cell_ctx cc = {&set, (uint64_t)c & 0xffff, &cells, 0};
            int qh = 0, qt = 0;
            queue[qt++] = seed;
            chart_of[seed] = c;
            while (qh < qt) {
                int t = queue[qh++];
                const int32_t *q = m->tri + 3 * (size_t)t;
                float p2[3][2];
                for (int k = 0; k < 3; k++) project(C->e1, C->e2, m->pos + 3 * (size_t)q[k], p2[k]);
                if (t != seed &&
                    !triangle_cells(p2[0], p2[1], p2[2], (float)h, cell_free_fn, &cc)) {
                    chart_of[t] = -1; /* folds over the chart: left for another chart */
                    rej[t] = c;
                    left = 1;
                    continue;
                }
                triangle_cells(p2[0], p2[1], p2[2], (float)h, cell_take_fn, &cc);
                if (cc.full) {
                    /* the set is sized for the surface: only degenerate inputs get here */
                    st = nrf_fail(NRF_ERR_LIMIT, "UV atlas: chart cells overflow");
                    goto done;
                }
                for (int k = 0; k < 3; k++) {
                    int u = nbr[3 * (size_t)t + k];
                    if (u < 0 || chart_of[u] >= 0 || rej[u] == c) continue;
                    const float *un = fn + 3 * (size_t)u;
                    float d = un[0] * sn[0] + un[1] * sn[1] + un[2] * sn[2];
                    /* small triangles (slivers of the simplification, whose normals say little)
                     * join whenever they keep their orientation */
                    if (d > NRF_UV_CONE || (d > 0.1f && tarea[u] < small_area)) {
                        chart_of[u] = c;
                        queue[qt++] = u;
                    }
                }
            }
        }
    }
    /* charts of a few triangles (what the cone left over) join a larger neighbour that keeps
     * their orientation and has room for them */
    cnt = calloc((size_t)n_charts, sizeof(int32_t));
    remap = malloc(sizeof(int32_t) * (size_t)(n_charts > 0 ? n_charts : 1));
    if (!cnt || !remap) goto nomem;
    for (int t = 0; t < nt; t++) cnt[chart_of[t]]++;
    for (int pass = 0; pass < 4; pass++)
        for (int t = 0; t < nt; t++) {
            int c = chart_of[t];
            if (cnt[c] > NRF_UV_SMALL) continue;
            const int32_t *q = m->tri + 3 * (size_t)t;
            const float *tn = fn + 3 * (size_t)t;
            for (int k = 0; k < 3; k++) {
                int u = nbr[3 * (size_t)t + k];
                if (u < 0) continue;
                int d = chart_of[u];
                if (d == c || cnt[d] <= cnt[c]) continue;
                const chart_t *D = &ch[d];
                /* a small triangle may face away (a sliver): the cell test still keeps it from
                 * covering texels of others */
                if (!(tn[0] * D->n[0] + tn[1] * D->n[1] + tn[2] * D->n[2] > 0.05f) &&
                    !(tarea[t] < small_area))
                    continue;
                float p2[3][2];
                for (int j = 0; j < 3; j++) project(D->e1, D->e2, m->pos + 3 * (size_t)q[j], p2[j]);
                cell_ctx cc = {&set, (uint64_t)d & 0xffff, &cells, 0};
                if (!triangle_cells(p2[0], p2[1], p2[2], (float)h, cell_free_fn, &cc)) continue;
                triangle_cells(p2[0], p2[1], p2[2], (float)h, cell_take_fn, &cc);
                if (cc.full) {
                    st = nrf_fail(NRF_ERR_LIMIT, "UV atlas: chart cells overflow");
                    goto done;
                }
                chart_of[t] = d;
                cnt[c]--, cnt[d]++;
                break;
            }
        }
    /* drop the charts left empty; the rest's extents */
    int kept = 0;
    for (int c = 0; c < n_charts; c++) {
        remap[c] = cnt[c] > 0 ? kept : -1;
        if (cnt[c] > 0) {
            ch[kept] = ch[c];
            ch[kept].lo[0] = ch[kept].lo[1] = INFINITY;
            ch[kept].hi[0] = ch[kept].hi[1] = -INFINITY;
            kept++;
        }
    }
    n_charts = kept;
    for (int t = 0; t < nt; t++) {
        chart_of[t] = remap[chart_of[t]];
        chart_t *C = &ch[chart_of[t]];
        const int32_t *q = m->tri + 3 * (size_t)t;
        for (int k = 0; k < 3; k++) {
            float p2[2];
            project(C->e1, C->e2, m->pos + 3 * (size_t)q[k], p2);
            C->lo[0] = fminf(C->lo[0], p2[0]), C->lo[1] = fminf(C->lo[1], p2[1]);
            C->hi[0] = fmaxf(C->hi[0], p2[0]), C->hi[1] = fmaxf(C->hi[1], p2[1]);
        }
    }
    /* pack: the largest scale at which the shelves fit */
    ord = malloc(sizeof *ord * (size_t)n_charts);
    if (!ord) goto nomem;
    for (int c = 0; c < n_charts; c++) {
        ord[c].idx = c;
        ord[c].h = ch[c].hi[1] - ch[c].lo[1];
    }
    qsort(ord, (size_t)n_charts, sizeof *ord, cmp_order);
    double s_hi = (double)size / sqrt(total_area > 0 ? total_area : 1e-12), s_lo = 0;
    for (int it = 0; it < 40; it++) {
        double s = 0.5 * (s_lo + s_hi);
        if (pack(ch, ord, n_charts, s, size, pad))
            s_lo = s;
        else
            s_hi = s;
    }
    if (!(s_lo > 0) || !pack(ch, ord, n_charts, s_lo, size, pad)) {
        st = nrf_fail(NRF_ERR_LIMIT,
                      "UV atlas: %d charts do not fit a %dx%d texture (use a larger "
                      "--texture-size or fewer --faces)",
                      n_charts, size, size);
        goto done;
    }
    double s = s_lo;
    /* split the vertices on seams: one vertex per (vertex, chart) */
    size_t nc = 3 * (size_t)nt;
    cr = malloc(sizeof *cr * nc);
    if (!cr) goto nomem;
    for (size_t i = 0; i < nc; i++) {
        cr[i].v = m->tri[i];
        cr[i].chart = chart_of[i / 3];
        cr[i].slot = (int32_t)i;
    }
    qsort(cr, nc, sizeof *cr, cmp_corner);
    size_t nv = 0;
    for (size_t i = 0; i < nc; i++)
        if (i == 0 || cr[i].v != cr[i - 1].v || cr[i].chart != cr[i - 1].chart) nv++;
    if (nv > (size_t)INT32_MAX) {
        st = nrf_fail(NRF_ERR_LIMIT, "UV atlas: over 2^31 vertices");
        goto done;
    }
    npos = malloc(sizeof(float) * 3 * nv);
    nnrm = m->normal ? malloc(sizeof(float) * 3 * nv) : NULL;
    nrgb = m->rgb ? malloc(3 * nv) : NULL;
    nuv = malloc(sizeof(float) * 2 * nv);
    if (!npos || !nuv || (m->normal && !nnrm) || (m->rgb && !nrgb)) goto nomem;
    int32_t id = -1;
    for (size_t i = 0; i < nc; i++) {
        if (i == 0 || cr[i].v != cr[i - 1].v || cr[i].chart != cr[i - 1].chart) {
            id++;
            size_t v = (size_t)cr[i].v;
            memcpy(npos + 3 * (size_t)id, m->pos + 3 * v, 12);
            if (nnrm) memcpy(nnrm + 3 * (size_t)id, m->normal + 3 * v, 12);
            if (nrgb) memcpy(nrgb + 3 * (size_t)id, m->rgb + 3 * v, 3);
            const chart_t *C = &ch[cr[i].chart];
            float p2[2];
            project(C->e1, C->e2, m->pos + 3 * v, p2);
            double X = (double)(p2[0] - C->lo[0]) * s + C->x0 + pad + 0.5;
            double Y = (double)(p2[1] - C->lo[1]) * s + C->y0 + pad + 0.5;
            nuv[2 * (size_t)id] = (float)(X / size);
            nuv[2 * (size_t)id + 1] = (float)(Y / size);
        }
        m->tri[cr[i].slot] = id;
    }
    free(m->pos), free(m->normal), free(m->rgb), free(m->uv);
    m->pos = npos, m->normal = nnrm, m->rgb = nrgb, m->uv = nuv;
    npos = nnrm = nuv = NULL;
    nrgb = NULL;
    m->n_verts = (int)nv;
    m->tex_w = m->tex_h = size;
    info->charts = n_charts;
    info->texels_per_unit = (float)s;
    info->fill = (float)(total_area * s * s / ((double)size * size));
    goto done;
nomem:
    st = nrf_fail(NRF_ERR_NOMEM, "out of memory building the UV atlas of %d triangles", nt);
done:
    free(fn), free(seeds), free(tarea), free(cnt), free(remap), free(chart_of), free(queue),
        free(rej), free(nbr), free(ch), free(ord);
    free(cr), free(set.k), free(npos), free(nnrm), free(nuv), free(nrgb);
    return st;
}

/* ---- texels -> surface ---- */

void nrf_texel_map_free(nrf_texel_map *tm) {
    free(tm->pos), free(tm->normal), free(tm->state);
    memset(tm, 0, sizeof *tm);
}

/* closest point to p on segment a b: parameter in [0, 1] and squared distance */
static float seg_closest(const float a[2], const float b[2], const float p[2], float *d2) {
    float ex = b[0] - a[0], ey = b[1] - a[1];
    float l2 = ex * ex + ey * ey;
    float t = l2 > 0 ? ((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / l2 : 0;
    t = t < 0 ? 0 : t > 1 ? 1 : t;
    float dx = a[0] + t * ex - p[0], dy = a[1] + t * ey - p[1];
    *d2 = dx * dx + dy * dy;
    return t;
}

nrf_status nrf_texel_map_build(const nrf_mesh *m, int border, nrf_texel_map *tm) {
    memset(tm, 0, sizeof *tm);
    if (!m->uv || m->tex_w <= 0 || m->tex_h <= 0)
        return nrf_fail(NRF_ERR_ARG, "the mesh has no UV atlas");
    int W = m->tex_w, H = m->tex_h;
    size_t np = (size_t)W * H;
    float *dist = malloc(sizeof(float) * np);
    int32_t *face = malloc(sizeof(int32_t) * np);
    float *bary = malloc(sizeof(float) * 2 * np);
    tm->pos = malloc(sizeof(float) * 3 * np);
    tm->normal = malloc(sizeof(float) * 3 * np);
    tm->state = calloc(np, 1);
    if (!dist || !face || !bary || !tm->pos || !tm->normal || !tm->state) {
        free(dist), free(face), free(bary);
        nrf_texel_map_free(tm);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for a %dx%d texel map", W, H);
    }
    tm->w = W, tm->h = H;
    for (size_t i = 0; i < np; i++) dist[i] = INFINITY, face[i] = -1;
    float lim2 = (float)border * (float)border;
    for (int t = 0; t < m->n_tris; t++) {
        const int32_t *q = m->tri + 3 * (size_t)t;
        float P[3][2];
        for (int k = 0; k < 3; k++) {
            P[k][0] = m->uv[2 * (size_t)q[k]] * W;
            P[k][1] = m->uv[2 * (size_t)q[k] + 1] * H;
        }
        float area =
            (P[1][0] - P[0][0]) * (P[2][1] - P[0][1]) - (P[1][1] - P[0][1]) * (P[2][0] - P[0][0]);
        if (!(fabsf(area) > 1e-12f)) continue;
        float inv = 1.0f / area;
        int x0 = (int)floorf(fminf(P[0][0], fminf(P[1][0], P[2][0])) - 0.5f) - border,
            x1 = (int)ceilf(fmaxf(P[0][0], fmaxf(P[1][0], P[2][0])) - 0.5f) + border,
            y0 = (int)floorf(fminf(P[0][1], fminf(P[1][1], P[2][1])) - 0.5f) - border,
            y1 = (int)ceilf(fmaxf(P[0][1], fmaxf(P[1][1], P[2][1])) - 0.5f) + border;
        if (x0 < 0) x0 = 0;
        if (y0 < 0) y0 = 0;
        if (x1 > W - 1) x1 = W - 1;
        if (y1 > H - 1) y1 = H - 1;
        for (int y = y0; y <= y1; y++)
            for (int x = x0; x <= x1; x++) {
                float p[2] = {(float)x + 0.5f, (float)y + 0.5f};
                /* barycentrics of vertices 1 and 2 */
                float b1 = ((p[0] - P[0][0]) * (P[2][1] - P[0][1]) -
                            (p[1] - P[0][1]) * (P[2][0] - P[0][0])) *
                           inv;
                float b2 = ((P[1][0] - P[0][0]) * (p[1] - P[0][1]) -
                            (P[1][1] - P[0][1]) * (p[0] - P[0][0])) *
                           inv;
                float b0 = 1.0f - b1 - b2, d2 = 0;
                if (b0 < 0 || b1 < 0 || b2 < 0) {
                    /* outside: the nearest point on the border */
                    float best = INFINITY, bb1 = 0, bb2 = 0;
                    for (int e = 0; e < 3; e++) {
                        float dd;
                        float tt = seg_closest(P[e], P[(e + 1) % 3], p, &dd);
                        if (dd < best) {
                            float w[3] = {0, 0, 0};
                            w[e] = 1 - tt, w[(e + 1) % 3] = tt;
                            best = dd, bb1 = w[1], bb2 = w[2];
                        }
                    }
                    if (best > lim2) continue;
                    d2 = best > 0 ? best : 1e-12f, b1 = bb1, b2 = bb2;
                }
                size_t i = (size_t)y * W + x;
                if (d2 < dist[i]) {
                    dist[i] = d2;
                    face[i] = t;
                    bary[2 * i] = b1;
                    bary[2 * i + 1] = b2;
                }
            }
    }
    for (size_t i = 0; i < np; i++) {
        if (face[i] < 0) continue;
        const int32_t *q = m->tri + 3 * (size_t)face[i];
        float w[3] = {1.0f - bary[2 * i] - bary[2 * i + 1], bary[2 * i], bary[2 * i + 1]};
        float *p = tm->pos + 3 * i, *n = tm->normal + 3 * i;
        for (int a = 0; a < 3; a++) {
            p[a] = 0, n[a] = 0;
            for (int k = 0; k < 3; k++) {
                p[a] += w[k] * m->pos[3 * (size_t)q[k] + a];
                if (m->normal) n[a] += w[k] * m->normal[3 * (size_t)q[k] + a];
            }
        }
        if (!m->normal) {
            const float *a = m->pos + 3 * (size_t)q[0], *b = m->pos + 3 * (size_t)q[1],
                        *c = m->pos + 3 * (size_t)q[2];
            float u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]},
                  v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
            n[0] = u[1] * v[2] - u[2] * v[1], n[1] = u[2] * v[0] - u[0] * v[2],
            n[2] = u[0] * v[1] - u[1] * v[0];
        }
        float l = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (l > 0)
            n[0] /= l, n[1] /= l, n[2] /= l;
        else
            n[0] = n[1] = 0, n[2] = 1;
        tm->state[i] = dist[i] == 0 ? 1 : 2;
        if (dist[i] == 0)
            tm->n_inside++;
        else
            tm->n_border++;
    }
    free(dist), free(face), free(bary);
    return NRF_OK;
}
