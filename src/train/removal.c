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

#define CACHE_VERSION 4

/* Reprojection (seen_fill): a point carried from another frame lands on a masked pixel when it
 * lies beyond the masked surface by more than REPROJ_FRONT of its distance; the points within
 * REPROJ_TOL of the nearest one give the pixel; a pixel needs REPROJ_MIN of them, and one farther
 * than REPROJ_CRACK beyond the nearest pixel filled around it (a farther surface seen through a
 * gap between the splats) is left to the 2D inpainting. */
#define REPROJ_FRONT 0.01f
#define REPROJ_TOL 0.015f
#define REPROJ_MIN 2
#define REPROJ_CRACK 0.04f
#define REPROJ_RAD 2
#define REPROJ_SAMPLES 256 /* free-space test: samples along the box's diagonal */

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
    int rep = r->seen != NULL;
    h = fnv(h, &rep, sizeof rep);
    return h;
}

/* Where world point X lands in pinhole camera c: pixel (px, py) and the point relative to the
 * camera centre (v); 0 when X is behind the camera or outside the image. */
static int pinhole_project(const nrf_camera *c, const float X[3], float *px, float *py,
                           float v[3]) {
    const float *m = c->c2w;
    v[0] = X[0] - m[3], v[1] = X[1] - m[7], v[2] = X[2] - m[11];
    float zc = -(m[2] * v[0] + m[6] * v[1] + m[10] * v[2]);
    if (!(zc > 1e-6f)) return 0;
    float xc = m[0] * v[0] + m[4] * v[1] + m[8] * v[2];
    float yc = m[1] * v[0] + m[5] * v[1] + m[9] * v[2];
    *px = c->cx + c->fx * xc / zc, *py = c->cy - c->fy * yc / zc;
    return *px >= 0 && *py >= 0 && *px < (float)c->w && *py < (float)c->h;
}

/* The masked pixels of frame k that other frames see, from their depth: every opaque pixel with
 * depth outside another frame's mask is carried to its 3D point and projected into frame k; where
 * it lands on a masked pixel behind the masked surface (the object), the nearest such points
 * (a z-buffer with a tolerance) give the pixel's colour (premultiplied RGBA, opaque) and ray
 * distance. A masked pixel whose ray, behind the masked surface and within the box of what the
 * frames see, is seen through by another frame all along is empty (transparent, no depth); for
 * the others t_free [np] gets the distance up to which the ray is so seen through (the nearest a
 * surface there can be). Sets seen [np] to 1 on the pixels filled; zb [np], acc [np][5] are
 * scratch. Pinhole frames only (a distorted frame neither gives nor takes). Returns the count
 * filled. */
static size_t seen_fill(const nrf_removal *r, int k, uint8_t *out, float *dst_depth, uint8_t *seen,
                        float *zb, float *acc, float *t_free) {
    const nrf_dataset *ds = r->ds;
    const nrf_camera *ck = &ds->cams[k];
    int w = ck->w, h = ck->h;
    size_t np = (size_t)w * h, bk = base_of(ds, k);
    const uint8_t *hole = r->hole + bk;
    const float *dk = ds->depth + bk;
    memset(seen, 0, np);
    memset(t_free, 0, sizeof(float) * np);
    if (ck->model) return 0;
    for (size_t i = 0; i < np; i++) zb[i] = INFINITY;
    memset(acc, 0, sizeof(float) * 5 * np);
    for (int j = 0; j < ds->n; j++) {
        const nrf_camera *cj = &ds->cams[j];
        if (j == k || cj->model) continue;
        size_t bj = base_of(ds, j);
        const uint8_t *pj = ds->pixels + ds->offset[j];
        for (int y = 0; y < cj->h; y++)
            for (int x = 0; x < cj->w; x++) {
                size_t q = (size_t)y * cj->w + x;
                float dq = ds->depth[bj + q];
                if (r->hole[bj + q] || !(dq > 0) || pj[4 * q + 3] != 255) continue;
                float o[3], d[3], v[3], px, py;
                nrf_camera_ray(cj, x + 0.5f, y + 0.5f, o, d);
                float X[3] = {o[0] + dq * d[0], o[1] + dq * d[1], o[2] + dq * d[2]};
                if (!pinhole_project(ck, X, &px, &py, v)) continue;
                size_t p = (size_t)(int)py * w + (size_t)(int)px;
                if (!hole[p]) continue;
                float dist = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
                if (dk[p] > 0 && dist < dk[p] * (1.0f - REPROJ_FRONT)) continue;
                float *a = acc + 5 * p;
                if (dist < zb[p] * (1.0f - REPROJ_TOL)) {
                    zb[p] = dist;
                    a[0] = a[1] = a[2] = a[3] = a[4] = 0;
                } else if (dist > zb[p] * (1.0f + REPROJ_TOL)) {
                    continue;
                } else if (dist < zb[p]) {
                    zb[p] = dist;
                }
                for (int c = 0; c < 3; c++) a[c] += pj[4 * q + c];
                a[3] += dist, a[4] += 1;
            }
    }
    size_t filled = 0;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            size_t p = (size_t)y * w + x;
            const float *a = acc + 5 * p;
            if (!hole[p] || a[4] < REPROJ_MIN) continue;
            float zn = zb[p];
            for (int yy = y - REPROJ_RAD; yy <= y + REPROJ_RAD; yy++)
                for (int xx = x - REPROJ_RAD; xx <= x + REPROJ_RAD; xx++)
                    if (yy >= 0 && yy < h && xx >= 0 && xx < w &&
                        acc[5 * ((size_t)yy * w + xx) + 4] >= REPROJ_MIN &&
                        zb[(size_t)yy * w + xx] < zn)
                        zn = zb[(size_t)yy * w + xx];
            if (zb[p] > zn * (1.0f + REPROJ_CRACK)) continue;
            seen[p] = 1;
            filled++;
        }
    for (size_t p = 0; p < np; p++)
        if (seen[p]) {
            const float *a = acc + 5 * p;
            for (int c = 0; c < 3; c++) out[4 * p + c] = (uint8_t)lrintf(a[c] / a[4]);
            out[4 * p + 3] = 255;
            if (dst_depth) dst_depth[p] = a[3] / a[4];
        }
    /* the rest: empty when every point of the ray behind the masked surface, within the box of
     * what the frames saw, is seen through by another frame */
    float step = 0;
    for (int a = 0; a < 3; a++) step += (r->box[a + 3] - r->box[a]) * (r->box[a + 3] - r->box[a]);
    step = sqrtf(step) / REPROJ_SAMPLES;
    for (int y = 0; y < h && step > 0; y++)
        for (int x = 0; x < w; x++) {
            size_t p = (size_t)y * w + x;
            if (!hole[p] || seen[p]) continue;
            float o[3], d[3], t0 = 0, t1 = INFINITY;
            nrf_camera_ray(ck, x + 0.5f, y + 0.5f, o, d);
            for (int a = 0; a < 3; a++) { /* the ray's span in the box */
                float inv = 1.0f / d[a];
                float ta = (r->box[a] - o[a]) * inv, tb = (r->box[a + 3] - o[a]) * inv;
                if (ta > tb) {
                    float tt = ta;
                    ta = tb, tb = tt;
                }
                if (ta > t0) t0 = ta;
                if (tb < t1) t1 = tb;
            }
            if (dk[p] > 0 && dk[p] > t0) t0 = dk[p];
            int free_all = 1;
            float t = t0 + 0.5f * step;
            for (; t < t1 && free_all; t += step) {
                float X[3] = {o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]};
                free_all = 0;
                for (int jj = 0; jj < ds->n && !free_all; jj++) {
                    int j = (k + ds->n / 2 + jj) % ds->n;
                    const nrf_camera *cj = &ds->cams[j];
                    if (j == k || cj->model) continue;
                    float v[3], px, py;
                    if (!pinhole_project(cj, X, &px, &py, v)) continue;
                    size_t q = (size_t)(int)py * cj->w + (size_t)(int)px, bj = base_of(ds, j);
                    if (r->hole[bj + q]) continue;
                    float dq = ds->depth[bj + q];
                    float dist = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
                    if (dq > 0 ? dq > dist * (1.0f + REPROJ_TOL) + step
                               : ds->pixels[ds->offset[j] + 4 * q + 3] == 0)
                        free_all = 1;
                }
            }
            if (!free_all) {
                t_free[p] = t - 1.5f * step; /* the last sample seen through */
                continue;
            }
            seen[p] = 1;
            filled++;
            memset(out + 4 * p, 0, 4);
            if (dst_depth) dst_depth[p] = 0;
        }
    return filled;
}

/* Inpaints frame k (colour and, with depth, depth) into r->inp and r->inp_depth: with depth, the
 * masked pixels that other frames see first (seen_fill, marked in r->seen), then PatchMatch and
 * the harmonic fill on the rest. */
static nrf_status inpaint_frame(nrf_removal *r, int k) {
    const nrf_dataset *ds = r->ds;
    const nrf_camera *c = &ds->cams[k];
    int w = c->w, h = c->h;
    size_t np = (size_t)w * h, b = base_of(ds, k);
    const uint8_t *hole0 = r->hole + b;
    size_t nh = 0;
    for (size_t i = 0; i < np; i++) nh += hole0[i] != 0;
    uint8_t *out = r->inp + 4 * b;
    memcpy(out, ds->pixels + ds->offset[k], np * 4);
    if (r->seen) memset(r->seen + b, 0, np);
    if (nh == 0) return NRF_OK;
    int given = ds->given ? ds->given[k] : 0;
    float *img = malloc(sizeof(float) * np * 7);
    uint8_t *unknown = malloc(np * 2);
    nrf_status st = img && unknown ? NRF_OK : nrf_fail(NRF_ERR_NOMEM, "out of memory");
    uint8_t *hole = unknown ? unknown + np : NULL; /* what the 2D fills are left with */
    float *dst = r->inp_depth ? r->inp_depth + b : NULL;
    /* img [6np, 7np): how far the rays of the pixels left are seen through (kept to the end) */
    float *t_free = img ? img + 6 * np : NULL;
    if (t_free) memset(t_free, 0, sizeof(float) * np);
    if (st == NRF_OK) {
        memcpy(hole, hole0, np);
        if (r->seen && !(given & 1)) {
            /* scratch: img holds [np] z-buffer then [np][5] sums */
            size_t filled = seen_fill(r, k, out, dst, r->seen + b, img, img + np, t_free);
            for (size_t i = 0; i < np; i++)
                if (r->seen[b + i]) hole[i] = 0;
            nh -= filled;
        }
    }
    if (st == NRF_OK && nh == 0) {
        /* every masked pixel seen elsewhere */
    } else if (st == NRF_OK && (given & 1)) {
        for (size_t i = 0; i < np; i++)
            if (hole[i]) {
                memcpy(out + 4 * i, ds->inpaint + 3 * (b + i), 3);
                out[4 * i + 3] = 255;
            }
    } else if (st == NRF_OK) {
        for (size_t i = 0; i < np * 4; i++) img[i] = out[i] * (1.0f / 255);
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
    if (st == NRF_OK && dst) {
        const float *src = ds->depth + b;
        if (given & 2) {
            memcpy(dst, ds->inpaint_depth + b, sizeof(float) * np);
        } else {
            /* inverse z-depth, affine in the image over a plane */
            for (int y = 0; y < h; y++)
                for (int x = 0; x < w; x++) {
                    size_t i = (size_t)y * w + x;
                    float len = nrf_camera_ray_len(c, x + 0.5f, y + 0.5f);
                    float known = hole0[i] ? (hole[i] ? 0.0f : dst[i]) : src[i];
                    unknown[i] = !(known > 0);
                    img[i] = unknown[i] ? 0.0f : len / known;
                }
            size_t known = 0;
            for (size_t i = 0; i < np; i++) known += !unknown[i];
            if (known && nh) st = nrf_inpaint_smooth(img, unknown, w, h, 1);
            for (int y = 0; y < h && st == NRF_OK; y++)
                for (int x = 0; x < w; x++) {
                    size_t i = (size_t)y * w + x;
                    float len = nrf_camera_ray_len(c, x + 0.5f, y + 0.5f);
                    /* a hole pixel the colour fill leaves mostly empty gets no depth */
                    int surf = out[4 * i + 3] >= 128;
                    if (!hole0[i])
                        dst[i] = src[i];
                    else if (hole[i]) /* no nearer than the space other frames see through */
                        dst[i] =
                            known && surf && img[i] > 0 ? fmaxf(len / img[i], t_free[i]) : 0.0f;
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

/* The cache's map of the masked pixels filled from other frames (r->seen). */
static nrf_status seen_path(const char *dir, int k, char *out, size_t cap) {
    char name[64];
    snprintf(name, sizeof name, "%04d_seen.png", k);
    return nrf_path_join(out, cap, dir, name);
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
    if (st == NRF_OK && r->seen) {
        nrf_image sm;
        st = seen_path(dir, k, png, sizeof png);
        if (st == NRF_OK) st = nrf_image_alloc(&sm, c->w, c->h, 1);
        if (st == NRF_OK) {
            for (size_t i = 0; i < np; i++) sm.data[i] = r->seen[b + i] ? 255 : 0;
            st = nrf_image_write_png(png, &sm);
            nrf_image_free(&sm);
        }
    }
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
    if (r->seen) {
        NRF_TRY(seen_path(dir, k, png, sizeof png));
        NRF_TRY(nrf_image_read(&im, png, 1));
        if (im.w != c->w || im.h != c->h) {
            nrf_image_free(&im);
            return nrf_fail(NRF_ERR_FORMAT, "%s: not %dx%d", png, c->w, c->h);
        }
        for (size_t i = 0; i < np; i++) r->seen[b + i] = r->hole[b + i] && im.data[i] >= 128;
        nrf_image_free(&im);
    }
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
    size_t nhole = 0, nseen = 0;
    for (size_t i = 0; i < ds->n_pixels; i++) nhole += r->hole[i] != 0;
    if (r->seen)
        for (size_t i = 0; i < ds->n_pixels; i++) nseen += r->seen[i] != 0;
    nrf_log("inpaintings: %d frames in %.1fs (%.1f%% of the masked pixels from what the other "
            "frames see, the rest PatchMatch colour%s), cached in %s",
            done, nrf_now() - t0, nhole ? 100.0 * (double)nseen / (double)nhole : 0.0,
            r->inp_depth ? ", harmonic inverse depth" : "", dir);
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
    if (r->sup.filter_drop <= 0) r->sup.filter_drop = 0.75;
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
    if (ds->depth && !sup->no_reproject) r->seen = calloc(np, 1);
    if (!r->inp || (ds->depth && !r->inp_depth) || (ds->depth && !sup->no_reproject && !r->seen)) {
        nrf_removal_free(r);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the inpaintings");
    }
    if (r->seen) { /* the box of the points the frames see outside their masks */
        for (int a = 0; a < 3; a++) r->box[a] = INFINITY, r->box[a + 3] = -INFINITY;
        for (int k = 0; k < ds->n; k++) {
            const nrf_camera *c = &ds->cams[k];
            size_t b = base_of(ds, k);
            for (int y = 0; y < c->h; y++)
                for (int x = 0; x < c->w; x++) {
                    size_t i = b + (size_t)y * c->w + x;
                    if (r->hole[i] || !(ds->depth[i] > 0)) continue;
                    float o[3], d[3];
                    nrf_camera_ray(c, x + 0.5f, y + 0.5f, o, d);
                    for (int a = 0; a < 3; a++) {
                        float v = o[a] + ds->depth[i] * d[a];
                        r->box[a] = fminf(r->box[a], v), r->box[a + 3] = fmaxf(r->box[a + 3], v);
                    }
                }
        }
        if (!(r->box[0] <= r->box[3])) memset(r->box, 0, sizeof r->box);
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
    free(r->seen);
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
    if (r->hole && r->hole[i] && r->seen && r->seen[i]) {
        /* seen by other frames: supervised as an observation */
        const uint8_t *p = r->inp + 4 * i;
        float a = p[3] * (1.0f / 255.0f);
        for (int c = 0; c < 3; c++) tgt[c] = p[c] * (1.0f / 255.0f) + (1.0f - a) * bg[c];
        *depth = r->inp_depth ? r->inp_depth[i] : 0.0f;
        *weight = 1.0f;
        *diffuse = 0;
        return;
    }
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
        for (size_t i = 0; i < np; i++) /* the pixels seen by other frames stay */
            if (r->hole[b + i] && !(r->seen && r->seen[b + i])) drawm[b + i] = 0;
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
