/* The dataset functions every loader shares: load options, freeing, backgrounds and the
 * premultiplying area filter. The loaders themselves are blender.c and load.c. */
#include "scene/dataset.h"

#include <stdlib.h>
#include <string.h>

void nrf_load_opts_default(nrf_load_opts *o) {
    o->split = "train";
    o->downscale = 1;
    o->near = -1;
    o->far = -1;
    o->limit = 0;
    o->format = NULL;
    o->holdout_every = 8;
    o->center = NULL;
    o->scale = 0;
    o->aabb_scale = 0;
    o->bounded = 0;
    o->ndc = -1;
    o->frame = NULL;
}

void nrf_dataset_free(nrf_dataset *ds) {
    free(ds->mask);
    free(ds->depth);
    free(ds->inpaint);
    free(ds->inpaint_depth);
    free(ds->given);
    free(ds->cams);
    free(ds->pixels);
    free(ds->offset);
    if (ds->names)
        for (int k = 0; k < ds->n; k++) free(ds->names[k]);
    free(ds->names);
    free(ds->kp);
    free(ds->kp_off);
    memset(ds, 0, sizeof *ds);
}

nrf_status nrf_dataset_set_name(nrf_dataset *ds, int k, const char *path) {
    if (k < 0 || k >= ds->n) return nrf_fail(NRF_ERR_ARG, "view %d of %d", k, ds->n);
    if (!ds->names && !(ds->names = calloc((size_t)ds->n, sizeof *ds->names)))
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    const char *b = strrchr(path, '/');
    b = b ? b + 1 : path;
    free(ds->names[k]);
    if (!(ds->names[k] = strdup(b))) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    return NRF_OK;
}

const char *nrf_dataset_name(const nrf_dataset *ds, int k, char *buf, size_t cap) {
    if (ds->names && k >= 0 && k < ds->n && ds->names[k]) return ds->names[k];
    snprintf(buf, cap, "view %d", k);
    return buf;
}

nrf_status nrf_parse_background(const char *s, nrf_background *bg) {
    if (!strcmp(s, "white"))
        *bg = NRF_BG_WHITE;
    else if (!strcmp(s, "black"))
        *bg = NRF_BG_BLACK;
    else if (!strcmp(s, "random"))
        *bg = NRF_BG_RANDOM;
    else
        return nrf_fail(NRF_ERR_ARG, "--background: '%s' is not white, black or random", s);
    return NRF_OK;
}

void nrf_background_rgb(nrf_background b, float rgb[3]) {
    float v = b == NRF_BG_BLACK ? 0.0f : 1.0f;
    rgb[0] = rgb[1] = rgb[2] = v;
}

void nrf_premultiply_area(uint8_t *dst, const nrf_image *src, int f, int w, int h) {
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            unsigned acc[4] = {0, 0, 0, 0};
            for (int dy = 0; dy < f; dy++)
                for (int dx = 0; dx < f; dx++) {
                    const uint8_t *p = src->data + ((size_t)(y * f + dy) * src->w + x * f + dx) * 4;
                    unsigned a = p[3];
                    for (int c = 0; c < 3; c++) acc[c] += (p[c] * a * 2 + 255) / 510;
                    acc[3] += a;
                }
            unsigned n = (unsigned)(f * f);
            uint8_t *q = dst + ((size_t)y * w + x) * 4;
            for (int c = 0; c < 4; c++) q[c] = (uint8_t)((acc[c] + n / 2) / n);
        }
}
