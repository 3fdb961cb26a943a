/* Blender / NeRF-synthetic loader: transforms_<split>.json with camera_angle_x and frames of
 * {file_path, transform_matrix}. Images are composited later (premultiplied storage). */
#include "scene/dataset.h"

#include "core/fs.h"
#include "core/limits.h"
#include "core/log.h"
#include "core/mem.h"
#include "io/image.h"
#include "scene/extras.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    char path[4096];
    double m[16];
    nrf_frame_extras ex; /* mask, depth, inpaintings (scene/extras.h) */
} frame_info;

static void free_frames(frame_info *fi, int n) {
    if (!fi) return;
    for (int i = 0; i < n; i++) nrf_extras_free(&fi[i].ex);
    free(fi);
}

static nrf_status parse_frames(const char *json_path, cJSON *root, frame_info **out, int *n_out,
                               double *angle_x, int limit) {
    if (!cJSON_IsObject(root))
        return nrf_fail(NRF_ERR_FORMAT, "%s: top level is not a JSON object", json_path);
    cJSON *ang = cJSON_GetObjectItemCaseSensitive(root, "camera_angle_x");
    if (!ang)
        return nrf_fail(NRF_ERR_FORMAT, "%s: missing \"camera_angle_x\" (horizontal field of view)",
                        json_path);
    if (!cJSON_IsNumber(ang) || !isfinite(ang->valuedouble) || ang->valuedouble <= 0 ||
        ang->valuedouble >= M_PI)
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: \"camera_angle_x\" must be a number in (0, pi) radians", json_path);
    *angle_x = ang->valuedouble;
    double unit = NRF_DEPTH_UNIT_DEFAULT;
    if (nrf_extras_unit(json_path, "top level", root, &unit) < 0) return NRF_ERR_FORMAT;
    cJSON *frames = cJSON_GetObjectItemCaseSensitive(root, "frames");
    if (!cJSON_IsArray(frames))
        return nrf_fail(NRF_ERR_FORMAT,
                        frames ? "%s: \"frames\" is not an array" : "%s: missing \"frames\" array",
                        json_path);
    int n = cJSON_GetArraySize(frames);
    if (n <= 0) return nrf_fail(NRF_ERR_FORMAT, "%s: \"frames\" is empty", json_path);
    if (n > nrf_limit.frames)
        return nrf_fail(NRF_ERR_LIMIT, "%s: %d frames, the limit is %lld (NERFC_MAX_FRAMES)",
                        json_path, n, nrf_limit.frames);
    if (limit > 0 && n > limit) n = limit;
    frame_info *fi = calloc((size_t)n, sizeof *fi);
    if (!fi) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", json_path);
    char dir[4096];
    snprintf(dir, sizeof dir, "%s", json_path);
    char *slash = strrchr(dir, '/');
    if (slash)
        *slash = 0;
    else
        snprintf(dir, sizeof dir, ".");
    for (int i = 0; i < n; i++) {
        cJSON *fr = cJSON_GetArrayItem(frames, i);
        cJSON *fp = cJSON_GetObjectItemCaseSensitive(fr, "file_path");
        cJSON *tm = cJSON_GetObjectItemCaseSensitive(fr, "transform_matrix");
        if (!cJSON_IsObject(fr)) {
            free_frames(fi, n);
            return nrf_fail(NRF_ERR_FORMAT, "%s: frame %d is not an object", json_path, i);
        }
        if (!cJSON_IsString(fp) || !fp->valuestring[0]) {
            free_frames(fi, n);
            return nrf_fail(NRF_ERR_FORMAT, "%s: frame %d has no \"file_path\" string", json_path,
                            i);
        }
        if (!cJSON_IsArray(tm) || cJSON_GetArraySize(tm) != 4) {
            free_frames(fi, n);
            return nrf_fail(NRF_ERR_FORMAT, "%s: frame %d: \"transform_matrix\" is not 4x4",
                            json_path, i);
        }
        for (int r = 0; r < 4; r++) {
            cJSON *row = cJSON_GetArrayItem(tm, r);
            if (!cJSON_IsArray(row) || cJSON_GetArraySize(row) != 4) {
                free_frames(fi, n);
                return nrf_fail(NRF_ERR_FORMAT, "%s: frame %d: \"transform_matrix\" is not 4x4",
                                json_path, i);
            }
            for (int c = 0; c < 4; c++) {
                cJSON *v = cJSON_GetArrayItem(row, c);
                if (!cJSON_IsNumber(v)) {
                    free_frames(fi, n);
                    return nrf_fail(NRF_ERR_FORMAT,
                                    "%s: frame %d: \"transform_matrix\" has a non-number",
                                    json_path, i);
                }
                fi[i].m[r * 4 + c] = v->valuedouble;
            }
        }
        nrf_status s = nrf_check_rigid(fi[i].m, 1e-3);
        if (s == NRF_OK) {
            char where[64];
            snprintf(where, sizeof where, "frame %d", i);
            s = nrf_extras_parse(json_path, where, dir, fr, unit, &fi[i].ex);
            if (s != NRF_OK) {
                free_frames(fi, n);
                return s;
            }
        }
        if (s != NRF_OK) {
            free_frames(fi, n);
            return nrf_fail_prefix(s, "%s: frame %d (%s)", json_path, i, fp->valuestring);
        }
        const char *rel = fp->valuestring;
        if (rel[0] == '.' && rel[1] == '/') rel += 2;
        char base[4200];
        if (rel[0] == '/')
            snprintf(base, sizeof base, "%s", rel);
        else
            snprintf(base, sizeof base, "%s/%s", dir, rel);
        /* file_path with or without extension */
        const char *ext = strrchr(base, '.');
        const char *sl = strrchr(base, '/');
        int has_ext =
            ext && (!sl || ext > sl) &&
            (!strcasecmp(ext, ".png") || !strcasecmp(ext, ".jpg") || !strcasecmp(ext, ".jpeg"));
        if (strlen(base) + 6 >= sizeof fi[i].path) {
            free_frames(fi, n);
            return nrf_fail(NRF_ERR_FORMAT, "%s: frame %d: path too long", json_path, i);
        }
        if (has_ext || nrf_file_exists(base)) {
            snprintf(fi[i].path, sizeof fi[i].path, "%s", base);
        } else {
            static const char *exts[] = {".png", ".jpg", ".jpeg", ".PNG", ".JPG"};
            int found = 0;
            for (size_t e = 0; e < sizeof exts / sizeof *exts && !found; e++) {
                snprintf(fi[i].path, sizeof fi[i].path, "%s%s", base, exts[e]);
                found = nrf_file_exists(fi[i].path);
            }
            if (!found) snprintf(fi[i].path, sizeof fi[i].path, "%s.png", base);
        }
    }
    *out = fi;
    *n_out = n;
    return NRF_OK;
}

nrf_status nrf_dataset_load_blender(nrf_dataset *ds, const char *dir, const nrf_load_opts *o) {
    memset(ds, 0, sizeof *ds);
    if (o->downscale < 1 || o->downscale > 64)
        return nrf_fail(NRF_ERR_ARG, "--downscale must be between 1 and 64 (got %d)", o->downscale);
    char json_path[4096], name[128], val_path[4096], test_path[4096];
    /* only transforms_train.json (no val or test file, as many shared captures): every Nth
     * view is held out for val and test, as with a single transforms.json */
    NRF_TRY(nrf_path_join(val_path, sizeof val_path, dir, "transforms_val.json"));
    NRF_TRY(nrf_path_join(test_path, sizeof test_path, dir, "transforms_test.json"));
    int holdout = !nrf_file_exists(val_path) && !nrf_file_exists(test_path);
    int every = o->holdout_every;
    const char *split = o->split ? o->split : "train";
    if (holdout && strcmp(split, "train") && strcmp(split, "val") && strcmp(split, "test") &&
        strcmp(split, "all"))
        return nrf_fail(NRF_ERR_ARG, "--split: '%s' is not train, val, test or all", split);
    snprintf(name, sizeof name, "transforms_%s.json", holdout ? "train" : split);
    NRF_TRY(nrf_path_join(json_path, sizeof json_path, dir, name));
    char *text = NULL;
    size_t len = 0;
    NRF_TRY(nrf_read_file(json_path, NRF_JSON_MAX_BYTES, &text, &len));
    const char *err_at = NULL;
    cJSON *root = cJSON_ParseWithOpts(text, &err_at, 1);
    if (!root) {
        long off = err_at ? (long)(err_at - text) : -1;
        free(text);
        return nrf_fail(NRF_ERR_FORMAT, "%s: malformed JSON near byte %ld", json_path, off);
    }
    frame_info *fi = NULL;
    int n = 0;
    double angle_x = 0;
    nrf_status s = parse_frames(json_path, root, &fi, &n, &angle_x, holdout ? 0 : o->limit);
    cJSON_Delete(root);
    free(text);
    if (s != NRF_OK) return s;
    if (holdout) {
        int total = n, want_held = strcmp(split, "train") != 0, all = !strcmp(split, "all");
        n = 0;
        for (int i = 0; i < total; i++) {
            int held = every > 0 && i % every == 0;
            if (all || held == want_held)
                fi[n++] = fi[i];
            else
                nrf_extras_free(&fi[i].ex);
        }
        if (o->limit > 0 && n > o->limit) {
            for (int i = o->limit; i < n; i++) nrf_extras_free(&fi[i].ex);
            n = o->limit;
        }
        if (n == 0) {
            free_frames(fi, n);
            return nrf_fail(NRF_ERR_ARG,
                            "%s: no %s views (%d frames, no transforms_val.json or "
                            "transforms_test.json: every Nth held out by --holdout-every %d)",
                            json_path, split, total, every);
        }
    }

    /* Read the first image to learn the size; every image must match it. */
    nrf_image first;
    s = nrf_image_read(&first, fi[0].path, 4);
    if (s != NRF_OK) {
        free_frames(fi, n);
        return s;
    }
    int W = first.w, H = first.h, f = o->downscale;
    nrf_image_free(&first);
    if (W % f || H % f) {
        free_frames(fi, n);
        return nrf_fail(NRF_ERR_ARG, "%s: image size %dx%d is not divisible by --downscale %d",
                        json_path, W, H, f);
    }
    int w = W / f, h = H / f;
    size_t per = (size_t)w * h * 4;
    char what[4300];
    snprintf(what, sizeof what, "%s: %d images of %dx%d", json_path, n, w, h);
    if (nrf_check_ram(per * n, what) != NRF_OK) {
        free_frames(fi, n);
        return NRF_ERR_LIMIT;
    }
    ds->n = n;
    ds->cams = calloc((size_t)n, sizeof *ds->cams);
    ds->offset = calloc((size_t)n, sizeof *ds->offset);
    ds->pixels = malloc(per * n);
    if (!ds->cams || !ds->offset || !ds->pixels) {
        free_frames(fi, n);
        nrf_dataset_free(ds);
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory for %d images of %dx%d", json_path, n, w,
                        h);
    }
    double focal = 0.5 * W / tan(0.5 * angle_x) / f;
    int any_alpha = 0;
    nrf_status first_err = NRF_OK;
    char err_msg[1024] = {0};
    int err_idx = n;
#pragma omp parallel for schedule(dynamic) reduction(| : any_alpha)
    for (int i = 0; i < n; i++) {
        nrf_image img;
        nrf_status si = nrf_image_read(&img, fi[i].path, 4);
        if (si == NRF_OK && (img.w != W || img.h != H)) {
            si = nrf_fail(NRF_ERR_FORMAT, "%s: image is %dx%d but the first image is %dx%d",
                          fi[i].path, img.w, img.h, W, H);
            nrf_image_free(&img);
        }
        if (si != NRF_OK) {
#pragma omp critical(nrf_load_err)
            if (i < err_idx) {
                err_idx = i;
                first_err = si;
                snprintf(err_msg, sizeof err_msg, "%s", nrf_last_error());
            }
            continue;
        }
        for (size_t p = 0; p < (size_t)W * H; p++)
            if (img.data[p * 4 + 3] != 255) {
                any_alpha = 1;
                break;
            }
        nrf_premultiply_area(ds->pixels + per * i, &img, f, w, h);
        nrf_image_free(&img);
        nrf_camera *c = &ds->cams[i];
        for (int r = 0; r < 3; r++)
            for (int k = 0; k < 4; k++) c->c2w[r * 4 + k] = (float)fi[i].m[r * 4 + k];
        c->fx = c->fy = (float)focal;
        c->cx = 0.5f * w;
        c->cy = 0.5f * h;
        c->w = w;
        c->h = h;
        ds->offset[i] = per * i;
    }
    ds->n_pixels = (size_t)w * h * n;
    if (first_err == NRF_OK) {
        first_err = nrf_extras_alloc(ds, &fi[0].ex, n, sizeof *fi);
        if (first_err != NRF_OK) snprintf(err_msg, sizeof err_msg, "%s", nrf_last_error());
    }
    ds->depth_scale = 1.0f;
    for (int i = 0; i < n && first_err == NRF_OK; i++) {
        nrf_status si = nrf_extras_load_view(ds, i, &fi[i].ex, 1.0);
        if (si != NRF_OK) first_err = si, snprintf(err_msg, sizeof err_msg, "%s", nrf_last_error());
    }
    for (int i = 0; i < n && first_err == NRF_OK; i++)
        if (nrf_dataset_set_name(ds, i, fi[i].path) != NRF_OK)
            first_err = NRF_ERR_NOMEM, snprintf(err_msg, sizeof err_msg, "%s", nrf_last_error());
    free_frames(fi, n);
    if (first_err != NRF_OK) {
        nrf_dataset_free(ds);
        return nrf_fail(first_err, "%s", err_msg);
    }
    ds->n_pixels = (size_t)w * h * n;
    ds->has_alpha = any_alpha;
    ds->near = o->near > 0 ? o->near : 2.0f;
    ds->far = o->far > 0 ? o->far : 6.0f;
    if (ds->far <= ds->near) {
        nrf_dataset_free(ds);
        return nrf_fail(NRF_ERR_ARG, "--far (%g) must be greater than --near (%g)", o->far,
                        o->near);
    }
    /* Blender synthetic scenes fit in [-1.5, 1.5]^3. */
    for (int k = 0; k < 3; k++) ds->aabb[k] = -1.5f, ds->aabb[k + 3] = 1.5f;
    snprintf(ds->name, sizeof ds->name, "%s", split);
    if (holdout && every > 0)
        nrf_log("%s: no val or test file: %d %s views (1 frame in %d held out for val and test, "
                "--holdout-every)",
                json_path, n, split, every);
    else if (holdout)
        nrf_log("%s: no val or test file: %d %s views (none held out, --holdout-every 0)",
                json_path, n, split);
    return NRF_OK;
}
