/* nerfstudio / instant-ngp transforms.json: global intrinsics (fl_x fl_y cx cy w h, or
 * camera_angle_x/y), OpenCV distortion (k1 k2 k3 k4 p1 p2, camera_model OPENCV or
 * OPENCV_FISHEYE), per-frame overrides of all of these, aabb_scale, scale/offset, mask_path and the
 * other per-frame extras of scene/extras.h (depth_file_path, inpaint_path, ...).
 * Frames whose image is missing are skipped and counted. */
#include "scene/transforms.h"

#include "scene/ply.h"

#include "core/fs.h"
#include "core/limits.h"
#include "scene/camera.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#define TF_MAX_BYTES (256u << 20)

typedef struct {
    double fx, fy, cx, cy, ax, ay;
    int w, h, model;
    double k[4], p[2];
} intrinsics;

/* Reads a finite number at key into *out; 0 when absent, -1 (message set) when malformed. */
static int get_num(const char *file, const char *where, cJSON *obj, const char *key, double *out) {
    cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, key);
    if (!v) return 0;
    if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble)) {
        nrf_fail(NRF_ERR_FORMAT, "%s: %s: \"%s\" is not a finite number", file, where, key);
        return -1;
    }
    *out = v->valuedouble;
    return 1;
}

static nrf_status read_intrinsics(const char *file, const char *where, cJSON *obj, intrinsics *in) {
    static const char *keys[] = {"fl_x", "fl_y", "cx", "cy", "camera_angle_x", "camera_angle_y"};
    double *dst[] = {&in->fx, &in->fy, &in->cx, &in->cy, &in->ax, &in->ay};
    for (int i = 0; i < 6; i++)
        if (get_num(file, where, obj, keys[i], dst[i]) < 0) return NRF_ERR_FORMAT;
    double w = 0, h = 0;
    int rw = get_num(file, where, obj, "w", &w), rh = get_num(file, where, obj, "h", &h);
    if (rw < 0 || rh < 0) return NRF_ERR_FORMAT;
    if ((rw && (w < 1 || w > 65536 || w != floor(w))) ||
        (rh && (h < 1 || h > 65536 || h != floor(h))))
        return nrf_fail(NRF_ERR_FORMAT, "%s: %s: \"w\"/\"h\" must be whole numbers in [1, 65536]",
                        file, where);
    if (rw) in->w = (int)w;
    if (rh) in->h = (int)h;
    static const char *dk[] = {"k1", "k2", "k3", "k4", "p1", "p2"};
    double *dd[] = {&in->k[0], &in->k[1], &in->k[2], &in->k[3], &in->p[0], &in->p[1]};
    int any = 0;
    for (int i = 0; i < 6; i++) {
        int r = get_num(file, where, obj, dk[i], dd[i]);
        if (r < 0) return NRF_ERR_FORMAT;
        if (r && *dd[i] != 0) any = 1;
    }
    if (any && in->model == NRF_CAM_PINHOLE) in->model = NRF_CAM_OPENCV;
    cJSON *cm = cJSON_GetObjectItemCaseSensitive(obj, "camera_model");
    if (cm) {
        if (!cJSON_IsString(cm))
            return nrf_fail(NRF_ERR_FORMAT, "%s: %s: \"camera_model\" is not a string", file,
                            where);
        if (!strcmp(cm->valuestring, "OPENCV_FISHEYE"))
            in->model = NRF_CAM_FISHEYE;
        else if (!strcmp(cm->valuestring, "OPENCV") || !strcmp(cm->valuestring, "SIMPLE_RADIAL") ||
                 !strcmp(cm->valuestring, "RADIAL"))
            in->model = NRF_CAM_OPENCV;
        else if (!strcmp(cm->valuestring, "PINHOLE") || !strcmp(cm->valuestring, "SIMPLE_PINHOLE"))
            in->model = any ? NRF_CAM_OPENCV : NRF_CAM_PINHOLE;
        else
            return nrf_fail(NRF_ERR_FORMAT,
                            "%s: %s: camera_model \"%s\" is not supported (PINHOLE, OPENCV, "
                            "OPENCV_FISHEYE)",
                            file, where, cm->valuestring);
    }
    return NRF_OK;
}

/* dir/rel, with "./" stripped; absolute rel kept. Returns a malloc'ed string or NULL. */
static char *resolve(const char *dir, const char *rel) {
    if (rel[0] == '.' && rel[1] == '/') rel += 2;
    size_t n = strlen(dir) + strlen(rel) + 8;
    if (n > 4096) return NULL;
    char *s = malloc(n);
    if (!s) return NULL;
    if (rel[0] == '/')
        snprintf(s, n, "%s", rel);
    else
        snprintf(s, n, "%s/%s", dir, rel);
    return s;
}

/* Blender-style file_path without an extension: try the usual ones. */
static char *with_extension(char *path) {
    if (nrf_file_exists(path)) return path;
    static const char *exts[] = {".png", ".jpg", ".jpeg", ".PNG", ".JPG", ".JPEG"};
    size_t n = strlen(path);
    char *s = malloc(n + 8);
    if (!s) return path;
    for (size_t e = 0; e < sizeof exts / sizeof *exts; e++) {
        snprintf(s, n + 8, "%s%s", path, exts[e]);
        if (nrf_file_exists(s)) {
            free(path);
            return s;
        }
    }
    free(s);
    return path;
}

#define MISSING_CAP 1024

/* first_missing[MISSING_CAP]: set to the first missing image's path. */
static nrf_status parse_file(nrf_scene_desc *d, const char *path, int split, int *top_done,
                             char *first_missing) {
    cJSON *root = NULL;
    NRF_TRY(nrf_read_json(path, TF_MAX_BYTES, &root));
    nrf_status s = NRF_OK;
    if (!cJSON_IsObject(root)) {
        s = nrf_fail(NRF_ERR_FORMAT, "%s: top level is not a JSON object", path);
        goto out;
    }
    intrinsics glob;
    memset(&glob, 0, sizeof glob);
    if ((s = read_intrinsics(path, "top level", root, &glob)) != NRF_OK) goto out;
    double depth_unit = NRF_DEPTH_UNIT_DEFAULT;
    if (nrf_extras_unit(path, "top level", root, &depth_unit) < 0) {
        s = NRF_ERR_FORMAT;
        goto out;
    }
    if (!*top_done) {
        double v;
        int r = get_num(path, "top level", root, "aabb_scale", &v);
        if (r < 0 || (r && !(v > 0 && v <= 128))) {
            s = r < 0 ? NRF_ERR_FORMAT
                      : nrf_fail(NRF_ERR_FORMAT, "%s: \"aabb_scale\" must be in (0, 128]", path);
            goto out;
        }
        if (r) d->has_aabb_scale = 1, d->aabb_scale = v;
        /* nerfstudio's sparse points (they centre the scene, as COLMAP's do) */
        cJSON *ply = cJSON_GetObjectItemCaseSensitive(root, "ply_file_path");
        if (ply && (!cJSON_IsString(ply) || !ply->valuestring[0])) {
            s = nrf_fail(NRF_ERR_FORMAT, "%s: \"ply_file_path\" is not a file name", path);
            goto out;
        }
        if (ply) {
            char pdir[4096];
            snprintf(pdir, sizeof pdir, "%s", path);
            char *sl = strrchr(pdir, '/');
            if (sl)
                *sl = 0;
            else
                snprintf(pdir, sizeof pdir, ".");
            char *pp = resolve(pdir, ply->valuestring);
            if (!pp) {
                s = nrf_fail(NRF_ERR_FORMAT, "%s: \"ply_file_path\" is too long", path);
                goto out;
            }
            s = nrf_ply_read_points(pp, &d->points, &d->n_points);
            free(pp);
            if (s != NRF_OK) goto out;
        }
        double sc = 0;
        r = get_num(path, "top level", root, "scale", &sc);
        if (r < 0 || (r && !(sc > 0))) {
            s = r < 0 ? NRF_ERR_FORMAT
                      : nrf_fail(NRF_ERR_FORMAT, "%s: \"scale\" must be positive", path);
            goto out;
        }
        cJSON *off = cJSON_GetObjectItemCaseSensitive(root, "offset");
        double ov[3] = {0.5, 0.5, 0.5};
        if (off) {
            if (!cJSON_IsArray(off) || cJSON_GetArraySize(off) != 3) {
                s = nrf_fail(NRF_ERR_FORMAT, "%s: \"offset\" is not an array of 3 numbers", path);
                goto out;
            }
            for (int k = 0; k < 3; k++) {
                cJSON *e = cJSON_GetArrayItem(off, k);
                if (!cJSON_IsNumber(e) || !isfinite(e->valuedouble)) {
                    s = nrf_fail(NRF_ERR_FORMAT, "%s: \"offset\" is not an array of 3 numbers",
                                 path);
                    goto out;
                }
                ov[k] = e->valuedouble;
            }
        }
        if (r || off) {
            d->has_ngp_box = 1;
            d->ngp_scale = r ? sc : 0.33;
            memcpy(d->ngp_offset, ov, sizeof ov);
        }
        *top_done = 1;
    }
    cJSON *frames = cJSON_GetObjectItemCaseSensitive(root, "frames");
    if (!cJSON_IsArray(frames)) {
        s = nrf_fail(NRF_ERR_FORMAT,
                     frames ? "%s: \"frames\" is not an array" : "%s: missing \"frames\" array",
                     path);
        goto out;
    }
    int n = cJSON_GetArraySize(frames);
    if (n == 0) {
        s = nrf_fail(NRF_ERR_FORMAT, "%s: \"frames\" is empty", path);
        goto out;
    }
    if (n > nrf_limit.frames) {
        s = nrf_fail(NRF_ERR_LIMIT, "%s: %d frames, the limit is %lld (NERFC_MAX_FRAMES)", path, n,
                     nrf_limit.frames);
        goto out;
    }
    char dir[4096];
    snprintf(dir, sizeof dir, "%s", path);
    char *slash = strrchr(dir, '/');
    if (slash)
        *slash = 0;
    else
        snprintf(dir, sizeof dir, ".");
    int i = 0;
    cJSON *fr;
    cJSON_ArrayForEach(fr, frames) {
        char where[64];
        snprintf(where, sizeof where, "frame %d", i);
        i++;
        if (!cJSON_IsObject(fr)) {
            s = nrf_fail(NRF_ERR_FORMAT, "%s: %s is not an object", path, where);
            goto out;
        }
        cJSON *fp = cJSON_GetObjectItemCaseSensitive(fr, "file_path");
        if (!cJSON_IsString(fp) || !fp->valuestring[0]) {
            s = nrf_fail(NRF_ERR_FORMAT, "%s: %s has no \"file_path\" string", path, where);
            goto out;
        }
        cJSON *tm = cJSON_GetObjectItemCaseSensitive(fr, "transform_matrix");
        double m[16];
        int ok = cJSON_IsArray(tm) && cJSON_GetArraySize(tm) == 4;
        for (int r = 0; ok && r < 4; r++) {
            cJSON *row = cJSON_GetArrayItem(tm, r);
            ok = cJSON_IsArray(row) && cJSON_GetArraySize(row) == 4;
            for (int c = 0; ok && c < 4; c++) {
                cJSON *v = cJSON_GetArrayItem(row, c);
                ok = cJSON_IsNumber(v);
                if (ok) m[r * 4 + c] = v->valuedouble;
            }
        }
        if (!ok) {
            s = nrf_fail(NRF_ERR_FORMAT,
                         "%s: %s: \"transform_matrix\" is not a 4x4 array of numbers", path, where);
            goto out;
        }
        if ((s = nrf_check_rigid(m, 2e-3)) != NRF_OK) {
            s = nrf_fail_prefix(s, "%s: %s (%s)", path, where, fp->valuestring);
            goto out;
        }
        intrinsics in = glob;
        if ((s = read_intrinsics(path, where, fr, &in)) != NRF_OK) goto out;
        char *img = resolve(dir, fp->valuestring);
        if (!img) {
            s = nrf_fail(NRF_ERR_FORMAT, "%s: %s: path too long", path, where);
            goto out;
        }
        img = with_extension(img);
        if (!nrf_file_exists(img)) {
            struct stat st;
            if (stat(img, &st) == 0) { /* there, but a folder, a FIFO or a device */
                s = nrf_fail(NRF_ERR_FORMAT, "%s: %s: image \"%s\" is not a regular file", path,
                             where, img);
                free(img);
                goto out;
            }
            if (!d->n_missing) snprintf(first_missing, MISSING_CAP, "%s", img);
            d->n_missing++;
            free(img);
            continue;
        }
        nrf_frame_extras ex;
        if ((s = nrf_extras_parse(path, where, dir, fr, depth_unit, &ex)) != NRF_OK) {
            free(img);
            goto out;
        }
        char *mask = ex.mask;
        ex.mask = NULL;
        nrf_frame *f = nrf_scene_desc_add(d);
        if (!f) {
            free(img);
            free(mask);
            nrf_extras_free(&ex);
            s = nrf_fail_prefix(NRF_ERR_LIMIT, "%s", path);
            goto out;
        }
        f->image = img;
        f->mask = mask;
        f->ex = ex;
        memcpy(f->c2w, m, sizeof m);
        f->fx = in.fx, f->fy = in.fy, f->cx = in.cx, f->cy = in.cy;
        f->angle_x = in.ax, f->angle_y = in.ay;
        f->w = in.w, f->h = in.h;
        f->model = in.model;
        memcpy(f->k, in.k, sizeof f->k);
        memcpy(f->p, in.p, sizeof f->p);
        f->split = split;
        if (f->fx < 0 || f->fy < 0) {
            s = nrf_fail(NRF_ERR_FORMAT, "%s: %s: \"%s\" is %g, a positive focal length expected",
                         path, where, f->fx < 0 ? "fl_x" : "fl_y", f->fx < 0 ? f->fx : f->fy);
            goto out;
        }
        if (f->angle_x < 0 || f->angle_x >= M_PI || f->angle_y < 0 || f->angle_y >= M_PI) {
            s = nrf_fail(NRF_ERR_FORMAT,
                         "%s: %s: \"camera_angle_x\"/\"camera_angle_y\" must be in (0, pi) radians",
                         path, where);
            goto out;
        }
        if (!(f->fx > 0) && !(f->angle_x > 0)) {
            s = nrf_fail(NRF_ERR_FORMAT,
                         "%s: %s: no focal length (\"fl_x\" or \"camera_angle_x\" expected)", path,
                         where);
            goto out;
        }
    }
out:
    cJSON_Delete(root);
    return s;
}

static int has_ngp_keys(const cJSON *o) {
    static const char *keys[] = {"fl_x", "fl_y", "k1",         "k2",           "p1", "p2",
                                 "w",    "h",    "aabb_scale", "camera_model", "cx", "cy"};
    if (!cJSON_IsObject(o)) return 0;
    for (size_t k = 0; k < sizeof keys / sizeof *keys; k++)
        if (cJSON_GetObjectItemCaseSensitive(o, keys[k])) return 1;
    return 0;
}

int nrf_transforms_is_ngp(const char *path) {
    cJSON *root = NULL;
    if (nrf_read_json(path, TF_MAX_BYTES, &root) != NRF_OK) return 0; /* its loader says why */
    const cJSON *frames = cJSON_GetObjectItemCaseSensitive(root, "frames");
    int r = has_ngp_keys(root) ||
            (cJSON_IsArray(frames) && has_ngp_keys(cJSON_GetArrayItem(frames, 0)));
    cJSON_Delete(root);
    return r;
}

nrf_status nrf_transforms_load(nrf_scene_desc *d, const char *dir) {
    nrf_scene_desc_init(d);
    snprintf(d->format, sizeof d->format, "transforms");
    char path[4200];
    int top = 0;
    char first_missing[MISSING_CAP] = "";
    nrf_status s = NRF_OK;
    if (nrf_path_join(path, sizeof path, dir, "transforms.json") == NRF_OK &&
        nrf_file_exists(path)) {
        s = parse_file(d, path, NRF_SPLIT_ANY, &top, first_missing);
    } else {
        static const char *names[] = {"transforms_train.json", "transforms_val.json",
                                      "transforms_test.json"};
        int found = 0, have[3] = {0, 0, 0};
        for (int k = 0; k < 3; k++)
            have[k] =
                nrf_path_join(path, sizeof path, dir, names[k]) == NRF_OK && nrf_file_exists(path);
        /* a lone transforms_train.json is every view of the capture: the loader holds out
         * every Nth view, as with a single transforms.json */
        int lone = have[0] && !have[1] && !have[2];
        for (int k = 0; k < 3 && s == NRF_OK; k++) {
            if (!have[k] || nrf_path_join(path, sizeof path, dir, names[k]) != NRF_OK) continue;
            found = 1;
            s = parse_file(d, path, lone ? NRF_SPLIT_ANY : k, &top, first_missing);
        }
        if (!found && s == NRF_OK)
            s = nrf_fail(NRF_ERR_IO, "%s: no transforms.json or transforms_train.json", dir);
    }
    if (s == NRF_OK && d->n == 0)
        s = nrf_fail(NRF_ERR_FORMAT, "%s: no frame has an existing image (%d missing, first %s)",
                     path, d->n_missing, first_missing);
    if (s != NRF_OK) nrf_scene_desc_free(d);
    return s;
}

static const char *model_name(int m) {
    return m == 2 ? "OPENCV_FISHEYE" : m == 1 ? "OPENCV" : "PINHOLE";
}

void nrf_transforms_add_camera(cJSON *o, const nrf_frame *f) {
    cJSON_AddNumberToObject(o, "fl_x", f->fx);
    cJSON_AddNumberToObject(o, "fl_y", f->fy);
    cJSON_AddNumberToObject(o, "cx", f->cx);
    cJSON_AddNumberToObject(o, "cy", f->cy);
    cJSON_AddNumberToObject(o, "w", f->w);
    cJSON_AddNumberToObject(o, "h", f->h);
    cJSON_AddStringToObject(o, "camera_model", model_name(f->model));
    static const char *kn[] = {"k1", "k2", "k3", "k4"};
    for (int k = 0; k < 4; k++) cJSON_AddNumberToObject(o, kn[k], f->k[k]);
    cJSON_AddNumberToObject(o, "p1", f->p[0]);
    cJSON_AddNumberToObject(o, "p2", f->p[1]);
    cJSON *m = cJSON_AddArrayToObject(o, "transform_matrix");
    for (int r = 0; r < 4; r++) cJSON_AddItemToArray(m, cJSON_CreateDoubleArray(f->c2w + 4 * r, 4));
}

nrf_status nrf_transforms_write(const nrf_scene_desc *d, const char *dir) {
    char path[4200], ply_path[4200];
    NRF_TRY(nrf_path_join(path, sizeof path, dir, "transforms.json"));
    NRF_TRY(nrf_path_join(ply_path, sizeof ply_path, dir, "sparse_pc.ply"));
    if (d->n_points > 0) NRF_TRY(nrf_ply_write_points(ply_path, d->points, d->n_points));
    cJSON *root = cJSON_CreateObject();
    if (!root) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    if (d->n_points > 0) cJSON_AddStringToObject(root, "ply_file_path", "sparse_pc.ply");
    cJSON *frames = cJSON_AddArrayToObject(root, "frames");
    for (int i = 0; i < d->n; i++) {
        const nrf_frame *f = &d->frames[i];
        cJSON *o = cJSON_CreateObject();
        const char *name = strrchr(f->image, '/');
        char rel[4200];
        snprintf(rel, sizeof rel, "images/%s", name ? name + 1 : f->image);
        cJSON_AddStringToObject(o, "file_path", rel);
        nrf_transforms_add_camera(o, f);
        cJSON_AddItemToArray(frames, o);
    }
    char *txt = cJSON_Print(root);
    cJSON_Delete(root);
    if (!txt) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    nrf_status s = nrf_write_file_atomic(path, txt, strlen(txt));
    free(txt);
    return s;
}
