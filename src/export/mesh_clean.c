/* Floaters dropped, quadric simplification (meshoptimizer), vertex compaction. */
#include "export/mesh_clean.h"

#include <meshoptimizer.h>
#include <stdlib.h>
#include <string.h>

static int32_t uf_find(int32_t *p, int32_t a) {
    while (p[a] != a) {
        p[a] = p[p[a]];
        a = p[a];
    }
    return a;
}

/* comp[t]: the piece of triangle t, numbered 0.. in order of first appearance; returns the
 * number of pieces, or -1 when out of memory. */
static int label_components(const nrf_mesh *m, int32_t *comp) {
    int32_t *par = malloc(sizeof(int32_t) * (size_t)(m->n_verts > 0 ? m->n_verts : 1));
    if (!par) return -1;
    for (int v = 0; v < m->n_verts; v++) par[v] = v;
    for (int t = 0; t < m->n_tris; t++) {
        const int32_t *q = m->tri + 3 * (size_t)t;
        int32_t a = uf_find(par, q[0]);
        for (int k = 1; k < 3; k++) {
            int32_t b = uf_find(par, q[k]);
            if (a != b) {
                if (a < b)
                    par[b] = a;
                else
                    par[a] = b, a = b;
            }
        }
    }
    /* roots numbered in order of first use */
    int32_t *id = malloc(sizeof(int32_t) * (size_t)(m->n_verts > 0 ? m->n_verts : 1));
    if (!id) {
        free(par);
        return -1;
    }
    for (int v = 0; v < m->n_verts; v++) id[v] = -1;
    int n = 0;
    for (int t = 0; t < m->n_tris; t++) {
        int32_t r = uf_find(par, m->tri[3 * (size_t)t]);
        if (id[r] < 0) id[r] = n++;
        comp[t] = id[r];
    }
    free(id);
    free(par);
    return n;
}

typedef struct {
    int size, id;
} piece;

static int cmp_piece(const void *a, const void *b) {
    const piece *x = a, *y = b;
    if (x->size != y->size) return x->size > y->size ? -1 : 1;
    return x->id < y->id ? -1 : x->id > y->id;
}

/* Pieces sorted largest first; *out malloc'ed. */
static int sorted_pieces(const nrf_mesh *m, int32_t *comp, piece **out) {
    int n = label_components(m, comp);
    if (n < 0) return -1;
    piece *p = calloc((size_t)(n > 0 ? n : 1), sizeof *p);
    if (!p) return -1;
    for (int i = 0; i < n; i++) p[i].id = i;
    for (int t = 0; t < m->n_tris; t++) p[comp[t]].size++;
    qsort(p, (size_t)n, sizeof *p, cmp_piece);
    *out = p;
    return n;
}

nrf_status nrf_mesh_component_sizes(const nrf_mesh *m, int **sizes, int *n) {
    *sizes = NULL;
    *n = 0;
    int32_t *comp = malloc(sizeof(int32_t) * (size_t)(m->n_tris > 0 ? m->n_tris : 1));
    piece *p = NULL;
    int k = comp ? sorted_pieces(m, comp, &p) : -1;
    free(comp);
    if (k < 0) return nrf_fail(NRF_ERR_NOMEM, "out of memory finding the mesh's pieces");
    int *s = malloc(sizeof(int) * (size_t)(k > 0 ? k : 1));
    if (!s) {
        free(p);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory finding the mesh's pieces");
    }
    for (int i = 0; i < k; i++) s[i] = p[i].size;
    free(p);
    *sizes = s;
    *n = k;
    return NRF_OK;
}

nrf_status nrf_mesh_keep_components(nrf_mesh *m, int keep_n, float min_frac, int *n_comp,
                                    int *n_kept, int *tris_dropped) {
    if (n_comp) *n_comp = 0;
    if (n_kept) *n_kept = 0;
    if (tris_dropped) *tris_dropped = 0;
    if (!m->tri || m->n_tris == 0) return NRF_OK;
    int32_t *comp = malloc(sizeof(int32_t) * (size_t)m->n_tris);
    piece *p = NULL;
    int n = comp ? sorted_pieces(m, comp, &p) : -1;
    if (n < 0) {
        free(comp);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory finding the mesh's pieces");
    }
    uint8_t *keep = calloc((size_t)n, 1);
    if (!keep) {
        free(comp), free(p);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory finding the mesh's pieces");
    }
    double floor_tris = (double)min_frac * m->n_tris;
    int kept = 0;
    for (int i = 0; i < n; i++) {
        int ok = i == 0 || ((keep_n <= 0 || i < keep_n) && (double)p[i].size >= floor_tris);
        if (ok) keep[p[i].id] = 1, kept++;
    }
    int out = 0;
    for (int t = 0; t < m->n_tris; t++)
        if (keep[comp[t]]) {
            if (out != t) memcpy(m->tri + 3 * (size_t)out, m->tri + 3 * (size_t)t, 12);
            out++;
        }
    if (n_comp) *n_comp = n;
    if (n_kept) *n_kept = kept;
    if (tris_dropped) *tris_dropped = m->n_tris - out;
    m->n_tris = out;
    free(keep), free(comp), free(p);
    return nrf_mesh_compact(m);
}

nrf_status nrf_mesh_compact(nrf_mesh *m) {
    if (!m->tri) return NRF_OK;
    int32_t *map = malloc(sizeof(int32_t) * (size_t)(m->n_verts > 0 ? m->n_verts : 1));
    if (!map) return nrf_fail(NRF_ERR_NOMEM, "out of memory compacting the mesh");
    for (int v = 0; v < m->n_verts; v++) map[v] = -1;
    for (size_t i = 0; i < 3 * (size_t)m->n_tris; i++) map[m->tri[i]] = 0;
    int nv = 0;
    for (int v = 0; v < m->n_verts; v++) {
        if (map[v] < 0) continue;
        map[v] = nv;
        if (nv != v) {
            memcpy(m->pos + 3 * (size_t)nv, m->pos + 3 * (size_t)v, 12);
            if (m->normal) memcpy(m->normal + 3 * (size_t)nv, m->normal + 3 * (size_t)v, 12);
            if (m->rgb) memcpy(m->rgb + 3 * (size_t)nv, m->rgb + 3 * (size_t)v, 3);
            if (m->uv) memcpy(m->uv + 2 * (size_t)nv, m->uv + 2 * (size_t)v, 8);
        }
        nv++;
    }
    for (size_t i = 0; i < 3 * (size_t)m->n_tris; i++) m->tri[i] = map[m->tri[i]];
    m->n_verts = nv;
    free(map);
    return NRF_OK;
}

nrf_status nrf_mesh_simplify(nrf_mesh *m, int max_tris) {
    if (!m->tri || max_tris <= 0 || m->n_tris <= max_tris) return NRF_OK;
    size_t ni = 3 * (size_t)m->n_tris;
    unsigned int *idx = malloc(sizeof(unsigned int) * ni), *dst = malloc(sizeof(unsigned int) * ni);
    if (!idx || !dst) {
        free(idx), free(dst);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory simplifying %d triangles", m->n_tris);
    }
    for (size_t i = 0; i < ni; i++) idx[i] = (unsigned int)m->tri[i];
    size_t target = 3 * (size_t)max_tris;
    /* target_error 1: no error bound, the triangle count decides */
    size_t got =
        meshopt_simplify(dst, idx, ni, m->pos, (size_t)m->n_verts, 12, target, 1.0f, 0, NULL);
    if (got > target) {
        /* topology kept it from getting there: finish without it */
        memcpy(idx, dst, sizeof(unsigned int) * got);
        got = meshopt_simplifySloppy(dst, idx, got, m->pos, (size_t)m->n_verts, 12, target, 1.0f,
                                     NULL);
    }
    for (size_t i = 0; i < got; i++) m->tri[i] = (int32_t)dst[i];
    m->n_tris = (int)(got / 3);
    free(idx), free(dst);
    return nrf_mesh_compact(m);
}
