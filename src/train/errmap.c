/* The error map (train/errmap.h). */
#include "train/errmap.h"

#include <stdlib.h>
#include <string.h>

nrf_status nrf_errmap_init(nrf_errmap *em, const nrf_dataset *ds) {
    memset(em, 0, sizeof *em);
    em->ds = ds;
    em->gw = malloc(sizeof(int) * (size_t)(ds->n > 0 ? ds->n : 1));
    em->off = malloc(sizeof(size_t) * (size_t)(ds->n + 1));
    if (!em->gw || !em->off) {
        nrf_errmap_free(em);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the error map");
    }
    size_t t = 0;
    for (int k = 0; k < ds->n; k++) {
        int gw = (ds->cams[k].w + NRF_ERRMAP_CELL - 1) / NRF_ERRMAP_CELL,
            gh = (ds->cams[k].h + NRF_ERRMAP_CELL - 1) / NRF_ERRMAP_CELL;
        em->gw[k] = gw, em->off[k] = t;
        t += (size_t)gw * (size_t)gh;
    }
    em->off[ds->n] = t;
    em->total = t;
    em->e = malloc(sizeof(float) * (t > 0 ? t : 1));
    em->cdf = malloc(sizeof(double) * (t > 0 ? t : 1));
    if (!em->e || !em->cdf) {
        nrf_errmap_free(em);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the error map (%zu cells)", t);
    }
    for (size_t i = 0; i < t; i++) em->e[i] = -1.0f; /* not seen yet */
    nrf_errmap_rebuild(em);
    return NRF_OK;
}

void nrf_errmap_free(nrf_errmap *em) {
    free(em->gw), free(em->off), free(em->e), free(em->cdf);
    memset(em, 0, sizeof *em);
}

void nrf_errmap_rebuild(nrf_errmap *em) {
    double s = 0;
    /* a cell no ray has reached yet weighs as the worst error (1: every channel off by 1) */
    for (size_t i = 0; i < em->total; i++) s += em->e[i] < 0 ? 1.0 : em->e[i], em->cdf[i] = s;
}

void nrf_errmap_draw(const nrf_errmap *em, nrf_rng *rng, int *k, int *x, int *y) {
    double r = (double)nrf_rng_f32(rng) * em->cdf[em->total - 1];
    size_t lo = 0, hi = em->total - 1;
    while (lo < hi) { /* the first cell whose running sum passes r */
        size_t mid = (lo + hi) / 2;
        if (em->cdf[mid] > r)
            hi = mid;
        else
            lo = mid + 1;
    }
    int v = 0, vh = em->ds->n - 1;
    while (v < vh) { /* its view */
        int mid = (v + vh + 1) / 2;
        if (em->off[mid] <= lo)
            v = mid;
        else
            vh = mid - 1;
    }
    const nrf_camera *c = &em->ds->cams[v];
    size_t q = lo - em->off[v];
    int cx = (int)(q % (size_t)em->gw[v]) * NRF_ERRMAP_CELL,
        cy = (int)(q / (size_t)em->gw[v]) * NRF_ERRMAP_CELL;
    int cw = c->w - cx < NRF_ERRMAP_CELL ? c->w - cx : NRF_ERRMAP_CELL,
        ch = c->h - cy < NRF_ERRMAP_CELL ? c->h - cy : NRF_ERRMAP_CELL;
    *k = v;
    *x = cx + (int)nrf_rng_below(rng, (uint32_t)cw);
    *y = cy + (int)nrf_rng_below(rng, (uint32_t)ch);
}

void nrf_errmap_add(nrf_errmap *em, int k, int x, int y, float e2) {
    size_t i = em->off[k] + (size_t)(y / NRF_ERRMAP_CELL) * (size_t)em->gw[k] +
               (size_t)(x / NRF_ERRMAP_CELL);
    if (!(e2 >= 0) || e2 > 3.0f) return;
    em->e[i] = em->e[i] < 0 ? e2 : em->e[i] + 0.1f * (e2 - em->e[i]);
}
