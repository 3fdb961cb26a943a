#include "train/removal.h"

#include "core/fs.h"
#include "core/log.h"
#include "core/mem.h"
#include "inpaint/inpaint.h"
#include "io/image.h"
#include "scene/extras.h"
#include "train/adam.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define CACHE_VERSION 1

static size_t base_of(const nrf_dataset *ds, int k) {
    return ds->offset[k] / 4;
}

/* hole [w*h] grown by rad pixels (square neighbourhood), separably, through tmp [w*h]. */
static void dilate(uint8_t *hole, uint8_t *tmp, int w, int h, int rad) {
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            uint8_t v = 0;
            for (int dx = -rad; dx <= rad && !v; dx++) {
                int xx = x + dx;
                if (xx >= 0 && xx < w) v = hole[(size_t)y * w + xx];
            }
            tmp[(size_t)y * w + x] = v;
        }
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            uint8_t v = 0;
            for (int dy = -rad; dy <= rad && !v; dy++) {
                int yy = y + dy;
                if (yy >= 0 && yy < h) v = tmp[(size_t)yy * w + x];
            }
            hole[(size_t)y * w + x] = v;
        }
}

static uint64_t fnv(uint64_t h, const void *p, size_t n) {
    const uint8_t *b = p;
    for (size_t i = 0; i < n; i++) h = (h ^ b[i]) * 0x100000001b3ull;
    return h;
}

/* What the cache must agree with: the pixels, the holes and the settings. */
static uint64_t cache_key(const nrf_removal *r) {
    const nrf_dataset *ds = r->ds;
    uint64_t h = 0xcbf29ce484222325ull;
    int v = CACHE_VERSION;
    h = fnv(h, &v, sizeof v);
    h = fnv(h, &ds->n, sizeof ds->n);
    h = fnv(h, ds->pixels, ds->n_pixels * 4);
    h = fnv(h, r->hole, ds->n_pixels);
    if (ds->depth) h = fnv(h, ds->depth, ds->n_pixels * sizeof(float));
    if (ds->given) h = fnv(h, ds->given, (size_t)ds->n);
    return h;
}

/* Inpaints frame k (colour and, with depth, depth) into r->inp and r->inp_depth. */
static nrf_status inpaint_frame(nrf_removal *r, int k) {
    const nrf_dataset *ds = r->ds;
    const nrf_camera *c = &ds->cams[k];
    int w = c->w, h = c->h;
    size_t np = (size_t)w * h, b = base_of(ds, k);
    const uint8_t *hole = r->hole + b;
    size_t nh = 0;
    for (size_t i = 0; i < np; i++) nh += hole[i] != 0;
    uint8_t *out = r->inp + 4 * b;
    memcpy(out, ds->pixels + ds->offset[k], np * 4);
    if (nh == 0) return NRF_OK;
    int given = ds->given ? ds->given[k] : 0;
    float *img = malloc(sizeof(float) * np * 4);
    uint8_t *unknown = malloc(np);
    nrf_status st = img && unknown ? NRF_OK : nrf_fail(NRF_ERR_NOMEM, "out of memory");
    if (st == NRF_OK && (given & 1)) {
        for (size_t i = 0; i < np; i++)
            if (hole[i]) {
                memcpy(out + 4 * i, ds->inpaint + 3 * (b + i), 3);
                out[4 * i + 3] = 255;
            }
    } else if (st == NRF_OK) {
        for (size_t i = 0; i < np * 4; i++) img[i] = ds->pixels[ds->offset[k] + i] * (1.0f / 255);
        nrf_inpaint_opts o;
        nrf_inpaint_opts_default(&o);
        o.seed = (uint64_t)k;
        st = nrf_inpaint_patch(img, hole, w, h, 4, &o);
        if (st == NRF_OK)
            for (size_t i = 0; i < np; i++)
                if (hole[i]) {
                    float a = img[4 * i + 3] < 0 ? 0 : img[4 * i + 3] > 1 ? 1 : img[4 * i + 3];
                    for (int ch = 0; ch < 4; ch++) {
                        float v = ch < 3 ? fminf(fmaxf(img[4 * i + ch], 0.0f), a) : a;
                        out[4 * i + ch] = (uint8_t)lrintf(255.0f * v);
                    }
                }
    }
    if (st == NRF_OK && r->inp_depth) {
        float *dst = r->inp_depth + b;
        const float *src = ds->depth + b;
        if (given & 2) {
            memcpy(dst, ds->inpaint_depth + b, sizeof(float) * np);
        } else {
            /* inverse z-depth, affine in the image over a plane */
            for (int y = 0; y < h; y++)
                for (int x = 0; x < w; x++) {
                    size_t i = (size_t)y * w + x;
                    float len = nrf_camera_ray_len(c, x + 0.5f, y + 0.5f);
                    unknown[i] = hole[i] || !(src[i] > 0);
                    img[i] = unknown[i] ? 0.0f : len / src[i];
                }
            size_t known = 0;
            for (size_t i = 0; i < np; i++) known += !unknown[i];
            if (known) st = nrf_inpaint_smooth(img, unknown, w, h, 1);
            for (int y = 0; y < h && st == NRF_OK; y++)
                for (int x = 0; x < w; x++) {
                    size_t i = (size_t)y * w + x;
                    float len = nrf_camera_ray_len(c, x + 0.5f, y + 0.5f);
                    /* a hole pixel the colour fill leaves mostly empty gets no depth */
                    int surf = out[4 * i + 3] >= 128;
                    dst[i] = !hole[i] ? src[i] : known && surf && img[i] > 0 ? len / img[i] : 0.0f;
                }
        }
    }
    free(img);
    free(unknown);
    return st;
}

static nrf_status cache_paths(const nrf_removal *r, const char *dir, int k, char *png, char *dpng,
                              size_t cap) {
    (void)r;
    char name[64];
    snprintf(name, sizeof name, "%04d.png", k);
    NRF_TRY(nrf_path_join(png, cap, dir, name));
    snprintf(name, sizeof name, "%04d_depth.png", k);
    return nrf_path_join(dpng, cap, dir, name);
}

/* Writes frame k's inpainting (straight RGBA, and 16-bit ray distance) to the cache. */
static nrf_status cache_write(const nrf_removal *r, const char *dir, int k, float dscale) {
    const nrf_dataset *ds = r->ds;
    const nrf_camera *c = &ds->cams[k];
    size_t np = (size_t)c->w * c->h, b = base_of(ds, k);
    char png[4300], dpng[4300];
    NRF_TRY(cache_paths(r, dir, k, png, dpng, sizeof png));
    nrf_image im;
    NRF_TRY(nrf_image_alloc(&im, c->w, c->h, 4));
    for (size_t i = 0; i < np; i++) {
        const uint8_t *p = r->inp + 4 * (b + i);
        for (int ch = 0; ch < 3; ch++)
            im.data[4 * i + ch] = p[3] ? (uint8_t)((p[ch] * 255 + p[3] / 2) / p[3]) : 0;
        im.data[4 * i + 3] = p[3];
    }
    nrf_status st = nrf_image_write_png(png, &im);
    nrf_image_free(&im);
    if (st != NRF_OK || !r->inp_depth) return st;
    uint16_t *d = malloc(sizeof(uint16_t) * np);
    if (!d) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    for (size_t i = 0; i < np; i++) {
        double q = r->inp_depth[b + i] / dscale;
        d[i] = (uint16_t)(q <= 0 ? 0 : q > 65535 ? 65535 : lrint(q));
    }
    st = nrf_image_write_png16(dpng, d, c->w, c->h, 1);
    free(d);
    return st;
}

/* Reads frame k back from the cache (straight RGBA -> premultiplied). */
static nrf_status cache_read(nrf_removal *r, const char *dir, int k, float dscale) {
    const nrf_dataset *ds = r->ds;
    const nrf_camera *c = &ds->cams[k];
    size_t np = (size_t)c->w * c->h, b = base_of(ds, k);
    char png[4300], dpng[4300];
    NRF_TRY(cache_paths(r, dir, k, png, dpng, sizeof png));
    nrf_image im;
    NRF_TRY(nrf_image_read(&im, png, 4));
    if (im.w != c->w || im.h != c->h) {
        nrf_image_free(&im);
        return nrf_fail(NRF_ERR_FORMAT, "%s: not %dx%d", png, c->w, c->h);
    }
    nrf_premultiply_area(r->inp + 4 * b, &im, 1, c->w, c->h);
    nrf_image_free(&im);
    if (!r->inp_depth) return NRF_OK;
    uint16_t *d;
    int w, h;
    NRF_TRY(nrf_image_read_u16(dpng, &d, &w, &h));
    if (w != c->w || h != c->h) {
        free(d);
        return nrf_fail(NRF_ERR_FORMAT, "%s: not %dx%d", dpng, c->w, c->h);
    }
    for (size_t i = 0; i < np; i++) r->inp_depth[b + i] = d[i] * dscale;
    free(d);
    return NRF_OK;
}

static nrf_status inpaint_all(nrf_removal *r, const char *dir) {
    const nrf_dataset *ds = r->ds;
    char meta[4300], key[32];
    NRF_TRY(nrf_mkdirs(dir));
    NRF_TRY(nrf_path_join(meta, sizeof meta, dir, "cache.json"));
    snprintf(key, sizeof key, "%016llx", (unsigned long long)cache_key(r));
    float dscale = nrf_depth16_scale(ds->far);
    /* the cache is used when its key matches */
    cJSON *root = NULL;
    int cached = 0;
    if (nrf_file_exists(meta) && nrf_read_json(meta, 1 << 16, &root) == NRF_OK) {
        cJSON *kj = cJSON_GetObjectItemCaseSensitive(root, "key");
        cached = cJSON_IsString(kj) && !strcmp(kj->valuestring, key);
        cJSON_Delete(root);
    }
    nrf_status st = NRF_OK;
    char err[1024] = "";
    int err_k = ds->n;
    double t0 = nrf_now();
    if (cached) {
        for (int k = 0; k < ds->n && st == NRF_OK; k++) st = cache_read(r, dir, k, dscale);
        if (st == NRF_OK) {
            nrf_log("inpaintings: %d frames from the cache in %s", ds->n, dir);
            return NRF_OK;
        }
        nrf_log("warning: inpainting cache %s unreadable (%s): computing again", dir,
                nrf_last_error());
        st = NRF_OK;
    }
    int done = 0;
#pragma omp parallel for schedule(dynamic)
    for (int k = 0; k < ds->n; k++) {
        nrf_status s = inpaint_frame(r, k);
        if (s == NRF_OK) s = cache_write(r, dir, k, dscale);
        if (s != NRF_OK) {
#pragma omp critical(nrf_inpaint_err)
            if (k < err_k) err_k = k, st = s, snprintf(err, sizeof err, "%s", nrf_last_error());
        }
#pragma omp atomic
        done++;
    }
    if (st != NRF_OK) return nrf_fail(st, "%s", err);
    char text[256];
    snprintf(text, sizeof text, "{\"version\":%d,\"key\":\"%s\",\"frames\":%d}\n", CACHE_VERSION,
             key, ds->n);
    NRF_TRY(nrf_write_file_atomic(meta, text, strlen(text)));
    nrf_log("inpaintings: %d frames in %.1fs (PatchMatch colour%s), cached in %s", done,
            nrf_now() - t0, r->inp_depth ? ", harmonic inverse depth" : "", dir);
    return NRF_OK;
}

nrf_status nrf_removal_init(nrf_removal *r, const nrf_dataset *ds, const nrf_supervision *sup,
                            const char *out_dir) {
    memset(r, 0, sizeof *r);
    r->ds = ds;
    r->sup = *sup;
    if (r->sup.conf_reg <= 0) r->sup.conf_reg = 0.005;
    if (r->sup.conf_lr <= 0) r->sup.conf_lr = 0.01;
    if (r->sup.filter_rounds < 0) r->sup.filter_rounds = 4;
    if (r->sup.filter_drop <= 0) r->sup.filter_drop = 0.15;
    if (r->sup.no_confidence) r->sup.filter_rounds = 0;
    r->draw = *ds;
    r->draw.mask = NULL; /* owned: the pixels to draw */
    if (sup->remove_masked && !ds->mask)
        return nrf_fail(NRF_ERR_ARG, "--remove-masked: the training views have no masks "
                                     "(\"mask_path\" per frame marks the object with 0)");
    if (ds->ndc && sup->depth_loss > 0)
        return nrf_fail(NRF_ERR_ARG, "--depth-loss: not with NDC rays (pass --no-ndc)");
    if (sup->depth_loss > 0 && !ds->depth)
        nrf_log("warning: --depth-loss: the training views have no depth (depth_file_path)");
    if (!ds->mask) return NRF_OK;
    size_t np = ds->n_pixels;
    int n = ds->n > 0 ? ds->n : 1;
    r->hole = malloc(np);
    uint8_t *drawm = malloc(np);
    r->draw.mask = drawm;
    r->active = malloc((size_t)n);
    r->u = calloc((size_t)n * 4, sizeof(float));
    if (!r->hole || !drawm || !r->active || !r->u) {
        nrf_removal_free(r);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the masks");
    }
    r->u_m = r->u + n, r->u_v = r->u + 2 * n, r->u_g = r->u + 3 * n;
    for (size_t i = 0; i < np; i++) r->hole[i] = ds->mask[i] == 0;
    if (sup->mask_dilate > 0)
        for (int k = 0; k < ds->n; k++)
            dilate(r->hole + base_of(ds, k), drawm + base_of(ds, k), ds->cams[k].w, ds->cams[k].h,
                   sup->mask_dilate);
    for (size_t i = 0; i < np; i++) drawm[i] = sup->remove_masked || !r->hole[i];
    memset(r->active, sup->remove_masked ? 1 : 0, (size_t)n);
    r->n_active = sup->remove_masked ? ds->n : 0;
    if (!sup->remove_masked) return NRF_OK;
    r->inp = malloc(np * 4);
    if (ds->depth) r->inp_depth = calloc(np, sizeof(float));
    if (!r->inp || (ds->depth && !r->inp_depth)) {
        nrf_removal_free(r);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the inpaintings");
    }
    char dir[4300];
    nrf_status st = NRF_OK;
    if (sup->inpaint_dir)
        snprintf(dir, sizeof dir, "%s", sup->inpaint_dir);
    else
        st = nrf_path_join(dir, sizeof dir, out_dir, "inpaint");
    if (st == NRF_OK) st = inpaint_all(r, dir);
    if (st != NRF_OK) nrf_removal_free(r);
    return st;
}

void nrf_removal_free(nrf_removal *r) {
    free(r->hole);
    free((void *)r->draw.mask);
    free(r->inp);
    free(r->inp_depth);
    free(r->active);
    free(r->u);
    memset(r, 0, sizeof *r);
}

const nrf_dataset *nrf_removal_draw_set(const nrf_removal *r) {
    return &r->draw;
}

void nrf_removal_target(const nrf_removal *r, int k, int x, int y, const float bg[3], float tgt[3],
                        float *depth, float *weight, uint8_t *diffuse) {
    const nrf_dataset *ds = r->ds;
    size_t i = base_of(ds, k) + (size_t)y * ds->cams[k].w + x;
    if (r->hole && r->hole[i] && r->inp) {
        const uint8_t *p = r->inp + 4 * i;
        float a = p[3] * (1.0f / 255.0f);
        for (int c = 0; c < 3; c++) tgt[c] = p[c] * (1.0f / 255.0f) + (1.0f - a) * bg[c];
        *depth = r->inp_depth ? r->inp_depth[i] : 0.0f;
        *weight = r->sup.no_confidence ? 1.0f : expf(-r->u[k]);
        *diffuse = 1;
        return;
    }
    nrf_dataset_pixel(ds, k, x, y, bg, tgt);
    *depth = ds->depth ? ds->depth[i] : 0.0f;
    *weight = 1.0f;
    *diffuse = 0;
}

void nrf_removal_update(nrf_removal *r, int n, const int *cam, const uint8_t *diffuse,
                        const float *err) {
    if (!r->inp || r->sup.no_confidence || n <= 0) return;
    int nf = r->ds->n;
    memset(r->u_g, 0, sizeof(float) * (size_t)nf);
    float lam = (float)r->sup.conf_reg;
    for (int i = 0; i < n; i++) {
        if (!diffuse[i]) continue;
        int k = cam[i];
        /* d/du [exp(-u) e/3 + lambda u] / n */
        r->u_g[k] += (-expf(-r->u[k]) * err[i] / 3.0f + lam) / (float)n;
    }
    r->u_step++;
    nrf_adam_update(r->u, r->u_m, r->u_v, r->u_g, (size_t)nf, r->sup.conf_lr, 0.9, 0.999, 1e-8, 0.0,
                    r->u_step);
    for (int k = 0; k < nf; k++)
        if (r->u[k] < 0) r->u[k] = 0;
}

static int cmp_desc(const void *a, const void *b) {
    float x = ((const float *)a)[0], y = ((const float *)b)[0];
    return x < y ? 1 : x > y ? -1 : 0;
}

int nrf_removal_filter(nrf_removal *r, double progress) {
    int R = r->sup.filter_rounds;
    if (!r->inp || R <= 0 || r->rounds_done >= R) return 0;
    if (progress < (double)(r->rounds_done + 1) / (R + 1)) return 0;
    r->rounds_done++;
    const nrf_dataset *ds = r->ds;
    int nf = ds->n, cand = 0;
    float *order = malloc(sizeof(float) * 2 * (size_t)(nf > 0 ? nf : 1));
    if (!order) return 0;
    for (int k = 0; k < nf; k++) {
        if (!r->active[k]) continue;
        order[2 * cand] = r->u[k], order[2 * cand + 1] = (float)k;
        cand++;
    }
    qsort(order, (size_t)cand, 2 * sizeof(float), cmp_desc);
    int drop = (int)ceil(r->sup.filter_drop * cand);
    if (drop >= cand) drop = cand - 1; /* one frame keeps supervising */
    uint8_t *drawm = (uint8_t *)r->draw.mask;
    for (int j = 0; j < drop; j++) {
        int k = (int)order[2 * j + 1];
        r->active[k] = 0;
        size_t b = base_of(ds, k), np = (size_t)ds->cams[k].w * ds->cams[k].h;
        for (size_t i = 0; i < np; i++)
            if (r->hole[b + i]) drawm[b + i] = 0;
    }
    r->n_active = cand - (drop > 0 ? drop : 0);
    nrf_log("filtering round %d of %d: %d frames with the lowest confidence (<= %.3f) stop "
            "supervising their masked region; %d still do",
            r->rounds_done, R, drop > 0 ? drop : 0, drop > 0 ? exp(-order[2 * (drop - 1)]) : 1.0,
            r->n_active);
    free(order);
    return drop > 0;
}

nrf_status nrf_removal_save(const nrf_removal *r, const char *out_dir) {
    if (!r->inp) return NRF_OK;
    const nrf_dataset *ds = r->ds;
    cJSON *root = cJSON_CreateObject(), *conf = cJSON_CreateArray(), *act = cJSON_CreateArray();
    if (!root || !conf || !act) {
        cJSON_Delete(root);
        cJSON_Delete(conf);
        cJSON_Delete(act);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    }
    for (int k = 0; k < ds->n; k++) {
        cJSON_AddItemToArray(conf, cJSON_CreateNumber(r->sup.no_confidence ? 1.0 : exp(-r->u[k])));
        cJSON_AddItemToArray(act, cJSON_CreateBool(r->active[k]));
    }
    cJSON_AddNumberToObject(root, "regulariser", r->sup.conf_reg);
    cJSON_AddNumberToObject(root, "filter_rounds", r->rounds_done);
    cJSON_AddItemToObject(root, "confidence", conf);
    cJSON_AddItemToObject(root, "supervising", act);
    char *text = cJSON_Print(root);
    cJSON_Delete(root);
    if (!text) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    char path[4300];
    nrf_status st = nrf_path_join(path, sizeof path, out_dir, "confidence.json");
    if (st == NRF_OK) st = nrf_write_file_atomic(path, text, strlen(text));
    cJSON_free(text);
    return st;
}
