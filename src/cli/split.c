/* --split all for every format: the capture loaders take it as it is; a Blender dataset, whose
 * splits are separate files, is loaded file by file (train, val, test: those present) into one
 * dataset. */
#include "cli/cli.h"

#include "core/fs.h"
#include "scene/load.h"

#include <stdlib.h>
#include <string.h>

/* Appends b's views to a (b is emptied). */
static nrf_status append(nrf_dataset *a, nrf_dataset *b) {
    if (a->n == 0) {
        *a = *b;
        memset(b, 0, sizeof *b);
        return NRF_OK;
    }
    int n = a->n + b->n;
    size_t pix = a->n_pixels + b->n_pixels;
    nrf_camera *cams = realloc(a->cams, sizeof *cams * (size_t)n);
    if (cams) a->cams = cams;
    size_t *off = realloc(a->offset, sizeof *off * (size_t)n);
    if (off) a->offset = off;
    uint8_t *px = realloc(a->pixels, 4 * pix);
    if (px) a->pixels = px;
    uint8_t *mask = NULL;
    if (a->mask || b->mask) {
        mask = realloc(a->mask, pix);
        if (mask) {
            if (!a->mask) memset(mask, 255, a->n_pixels);
            if (b->mask)
                memcpy(mask + a->n_pixels, b->mask, b->n_pixels);
            else
                memset(mask + a->n_pixels, 255, b->n_pixels);
            a->mask = mask;
        }
    }
    /* the views' names (eval names its worst views), b's moved over */
    char **names = NULL;
    if (a->names || b->names) {
        names = realloc(a->names, sizeof *names * (size_t)n);
        if (names) {
            if (!a->names) memset(names, 0, sizeof *names * (size_t)a->n);
            memset(names + a->n, 0, sizeof *names * (size_t)b->n);
            a->names = names;
        }
    }
    if (!cams || !off || !px || ((a->mask || b->mask) && !mask) ||
        ((a->names || b->names) && !names))
        return nrf_fail(NRF_ERR_NOMEM, "out of memory joining the splits (%zu pixels)", pix);
    memcpy(a->cams + a->n, b->cams, sizeof *cams * (size_t)b->n);
    for (int k = 0; k < b->n; k++) a->offset[a->n + k] = b->offset[k] + 4 * a->n_pixels;
    memcpy(a->pixels + 4 * a->n_pixels, b->pixels, 4 * b->n_pixels);
    for (int k = 0; b->names && k < b->n; k++) a->names[a->n + k] = b->names[k], b->names[k] = NULL;
    a->has_alpha |= b->has_alpha;
    a->n = n;
    a->n_pixels = pix;
    nrf_dataset_free(b);
    return NRF_OK;
}

nrf_status nrf_cli_load_dataset(nrf_dataset *ds, const char *dir, const nrf_load_opts *lo) {
    char fmt[16];
    if (!lo->split || strcmp(lo->split, "all")) return nrf_dataset_load(ds, dir, lo);
    NRF_TRY(nrf_detect_format(dir, lo->format, fmt, sizeof fmt));
    if (strcmp(fmt, "blender")) return nrf_dataset_load(ds, dir, lo);
    /* only transforms_train.json: the loader holds views out of it, and its "all" is all */
    char val[4200], test[4200];
    NRF_TRY(nrf_path_join(val, sizeof val, dir, "transforms_val.json"));
    NRF_TRY(nrf_path_join(test, sizeof test, dir, "transforms_test.json"));
    if (!nrf_file_exists(val) && !nrf_file_exists(test)) return nrf_dataset_load(ds, dir, lo);
    static const char *splits[] = {"train", "val", "test"};
    memset(ds, 0, sizeof *ds);
    for (int i = 0; i < 3 && (lo->limit <= 0 || ds->n < lo->limit); i++) {
        char name[64], path[4200];
        snprintf(name, sizeof name, "transforms_%s.json", splits[i]);
        NRF_TRY(nrf_path_join(path, sizeof path, dir, name));
        if (!nrf_file_exists(path)) continue;
        nrf_load_opts o = *lo;
        o.split = splits[i];
        if (lo->limit > 0) o.limit = lo->limit - ds->n;
        nrf_dataset part;
        nrf_status s = nrf_dataset_load(&part, dir, &o);
        if (s == NRF_OK && (s = append(ds, &part)) != NRF_OK) nrf_dataset_free(&part);
        if (s != NRF_OK) {
            nrf_dataset_free(ds);
            return s;
        }
    }
    snprintf(ds->name, sizeof ds->name, "all");
    return NRF_OK;
}
