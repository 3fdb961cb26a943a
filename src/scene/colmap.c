/* COLMAP sparse-model parser (scene/colmap.h). Binary layout (little endian), as written by
 * COLMAP's Reconstruction::Write*Binary:
 *   cameras.bin:  u64 n; n x {u32 camera_id, i32 model_id, u64 width, u64 height,
 *                             f64 params[num_params(model)]}
 *   images.bin:   u64 n; n x {u32 image_id, f64 qw qx qy qz, f64 tx ty tz, u32 camera_id,
 *                             NUL-terminated name, u64 n_points2D, n_points2D x {f64 x, f64 y,
 *                             i64 point3D_id}}
 *   points3D.bin: u64 n; n x {u64 id, f64 xyz[3], u8 rgb[3], f64 error, u64 track_length,
 *                             track_length x {u32 image_id, u32 point2D_idx}}
 * (COLMAP's camera_t / image_t are uint32; the bytes are those of int32 for any real id.)
 * Text: '#' comment lines and blank lines are skipped; cameras.txt "ID MODEL W H params...";
 * images.txt two lines per image, "IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME" then the 2D
 * points line "X Y POINT3D_ID ..." (possibly empty); points3D.txt
 * "ID X Y Z R G B ERROR IMAGE_ID POINT2D_IDX ...". */
#include "scene/colmap.h"

#include "core/fs.h"
#include "core/limits.h"

#include <errno.h>
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------------- camera models */

typedef struct {
    const char *name;
    int n_params;
    int supported;
} model_info;

/* Indexed by COLMAP's model id. */
static const model_info k_models[] = {{"SIMPLE_PINHOLE", 3, 1},
                                      {"PINHOLE", 4, 1},
                                      {"SIMPLE_RADIAL", 4, 1},
                                      {"RADIAL", 5, 1},
                                      {"OPENCV", 8, 1},
                                      {"OPENCV_FISHEYE", 8, 1},
                                      {"FULL_OPENCV", 12, 0},
                                      {"FOV", 5, 0},
                                      {"SIMPLE_RADIAL_FISHEYE", 4, 0},
                                      {"RADIAL_FISHEYE", 5, 0},
                                      {"THIN_PRISM_FISHEYE", 12, 0},
                                      {"RAD_TAN_THIN_PRISM_FISHEYE", 16, 0}};
#define N_MODELS ((int)(sizeof k_models / sizeof k_models[0]))
#define MAX_PARAMS 8
#define SUPPORTED_MODELS "SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, OPENCV_FISHEYE"

/* Smallest records, used to refuse counts the remaining bytes cannot hold. */
#define MIN_CAMERA_BYTES 48 /* 4 + 4 + 8 + 8 + 3 params x 8 */
#define MIN_IMAGE_BYTES 74  /* 4 + 7 x 8 + 4 + one-character name + NUL + 8 */
#define MIN_POINT_BYTES 51  /* 8 + 3 x 8 + 3 + 8 + 8 */
#define POINT2D_BYTES 24
#define TRACK_BYTES 8

typedef struct {
    uint32_t id;
    int model; /* COLMAP model id, supported */
    int w, h;
    double p[MAX_PARAMS];
} ccam;

typedef struct {
    nrf_scene_desc *d;
    const char *image_dir;
    ccam *cams;
    size_t n_cams;
    uint32_t *ids; /* image ids, parallel to d->frames until sorted */
    size_t n_ids, cap_ids;
    size_t n_track, cap_track; /* d->track_img's use and room */
} ctx;

/* Appends image id v to the tracks (d->track_img). */
static nrf_status push_track(ctx *c, const char *path, uint32_t v) {
    nrf_scene_desc *d = c->d;
    if (c->n_track == c->cap_track) {
        size_t ncap = c->cap_track ? 2 * c->cap_track : 4096;
        if (ncap > UINT32_MAX) return nrf_fail(NRF_ERR_LIMIT, "%s: tracks too long", path);
        uint32_t *t = realloc(d->track_img, ncap * sizeof *t);
        if (!t) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory for the tracks", path);
        d->track_img = t;
        c->cap_track = ncap;
    }
    d->track_img[c->n_track++] = v;
    return NRF_OK;
}

/* Copies up to 48 bytes of s into buf for a message, replacing anything unprintable. */
static const char *show(const char *s, size_t n, char buf[64]) {
    size_t m = n < 48 ? n : 48, i;
    for (i = 0; i < m; i++) {
        unsigned char ch = (unsigned char)s[i];
        buf[i] = ch < 0x20 || ch == 0x7f ? '?' : (char)ch;
    }
    if (m < n) buf[i++] = '.', buf[i++] = '.', buf[i++] = '.';
    buf[i] = 0;
    return buf;
}

/* |v| finite and representable as a float. */
static int float_ok(double v) {
    return fabs(v) <= FLT_MAX;
}

/* Validates a camera's size and parameters and stores the size; 0 when good, else the reason
 * in why. */
static int check_camera(ccam *c, long long w, long long h, char *why, size_t cap) {
    const model_info *m = &k_models[c->model];
    if (w <= 0 || h <= 0) {
        snprintf(why, cap, "width and height must be positive, got %lld x %lld", w, h);
        return 1;
    }
    if (w > NRF_COLMAP_MAX_SIDE || h > NRF_COLMAP_MAX_SIDE) {
        snprintf(why, cap, "size %lld x %lld exceeds the limit of %d pixels per side", w, h,
                 NRF_COLMAP_MAX_SIDE);
        return 1;
    }
    for (int i = 0; i < m->n_params; i++)
        if (!float_ok(c->p[i])) {
            snprintf(why, cap, "%s parameter %d is %s", m->name, i + 1,
                     isfinite(c->p[i]) ? "out of float range" : "not finite");
            return 1;
        }
    /* SIMPLE_PINHOLE, SIMPLE_RADIAL and RADIAL have one focal length, the others fx fy. */
    int two = c->model == 1 || c->model == 4 || c->model == 5;
    if (!(c->p[0] > 0) || (two && !(c->p[1] > 0))) {
        snprintf(why, cap, "focal length must be positive, got %g",
                 two && c->p[0] > 0 ? c->p[1] : c->p[0]);
        return 1;
    }
    c->w = (int)w;
    c->h = (int)h;
    return 0;
}

static void camera_to_frame(const ccam *c, nrf_frame *f) {
    const double *p = c->p;
    f->w = c->w;
    f->h = c->h;
    switch (c->model) {
    case 0: /* SIMPLE_PINHOLE: f cx cy */
    case 2: /* SIMPLE_RADIAL: f cx cy k */
    case 3: /* RADIAL: f cx cy k1 k2 */
        f->fx = f->fy = p[0];
        f->cx = p[1];
        f->cy = p[2];
        f->model = c->model == 0 ? NRF_CAM_PINHOLE : NRF_CAM_OPENCV;
        if (c->model >= 2) f->k[0] = p[3];
        if (c->model == 3) f->k[1] = p[4];
        break;
    default: /* PINHOLE: fx fy cx cy; OPENCV: + k1 k2 p1 p2; OPENCV_FISHEYE: + k1 k2 k3 k4 */
        f->fx = p[0];
        f->fy = p[1];
        f->cx = p[2];
        f->cy = p[3];
        if (c->model == 1) {
            f->model = NRF_CAM_PINHOLE;
        } else if (c->model == 4) {
            f->model = NRF_CAM_OPENCV;
            f->k[0] = p[4];
            f->k[1] = p[5];
            f->p[0] = p[6];
            f->p[1] = p[7];
        } else {
            f->model = NRF_CAM_FISHEYE;
            for (int i = 0; i < 4; i++) f->k[i] = p[4 + i];
        }
        break;
    }
}

static int cmp_cam(const void *a, const void *b) {
    uint32_t x = ((const ccam *)a)->id, y = ((const ccam *)b)->id;
    return x < y ? -1 : x > y;
}

static nrf_status finish_cameras(ctx *c, const char *path) {
    if (c->n_cams == 0) return nrf_fail(NRF_ERR_FORMAT, "%s: the model has no cameras", path);
    qsort(c->cams, c->n_cams, sizeof *c->cams, cmp_cam);
    for (size_t i = 1; i < c->n_cams; i++)
        if (c->cams[i].id == c->cams[i - 1].id)
            return nrf_fail(NRF_ERR_FORMAT, "%s: camera id %u appears more than once", path,
                            (unsigned)c->cams[i].id);
    return NRF_OK;
}

static const ccam *find_camera(const ctx *c, uint32_t id) {
    ccam key;
    key.id = id;
    return bsearch(&key, c->cams, c->n_cams, sizeof *c->cams, cmp_cam);
}

/* Why an image name is refused, or NULL. */
static const char *bad_name(const char *s, size_t n) {
    if (n == 0) return "the image name is empty";
    if (n > NRF_COLMAP_MAX_NAME) return "the image name is longer than 4095 bytes";
    if (s[0] == '/') return "the image name is an absolute path";
    for (size_t i = 0; i < n; i++) {
        unsigned char ch = (unsigned char)s[i];
        if (ch < 0x20 || ch == 0x7f) return "the image name contains a control character";
    }
    for (size_t i = 0; i < n;) { /* ".." components */
        size_t j = i;
        while (j < n && s[j] != '/') j++;
        if (j - i == 2 && s[i] == '.' && s[i + 1] == '.')
            return "the image name has a '..' component";
        i = j + 1;
    }
    return NULL;
}

/* Validates one image record and appends its frame. loc names the record for messages. */
static nrf_status add_image(ctx *c, const char *path, const char *loc, uint32_t id, uint32_t cam_id,
                            const double q[4], const double t[3], const char *name,
                            size_t name_len) {
    for (int i = 0; i < 4; i++)
        if (!isfinite(q[i]))
            return nrf_fail(NRF_ERR_FORMAT, "%s: %s: the rotation quaternion is not finite", path,
                            loc);
    for (int i = 0; i < 3; i++)
        if (!isfinite(t[i]))
            return nrf_fail(NRF_ERR_FORMAT, "%s: %s: the translation is not finite", path, loc);
    double qn = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    if (!(qn > 1e-12) || !isfinite(qn))
        return nrf_fail(NRF_ERR_FORMAT, "%s: %s: the rotation quaternion has norm %g, expected 1",
                        path, loc, sqrt(qn));
    double c2w[16];
    nrf_colmap_to_c2w(q, t, c2w);
    for (int i = 0; i < 3; i++)
        if (!float_ok(c2w[i * 4 + 3]))
            return nrf_fail(NRF_ERR_FORMAT, "%s: %s: the camera centre is out of float range", path,
                            loc);
    const char *why = bad_name(name, name_len);
    if (why) return nrf_fail(NRF_ERR_FORMAT, "%s: %s: %s", path, loc, why);
    const ccam *cam = find_camera(c, cam_id);
    if (!cam)
        return nrf_fail(NRF_ERR_FORMAT, "%s: %s: camera id %u is not in the cameras file", path,
                        loc, (unsigned)cam_id);
    if (c->d->n >= nrf_limit.frames)
        return nrf_fail(NRF_ERR_LIMIT, "%s: %s: more than %lld images (NERFC_MAX_FRAMES)", path,
                        loc, nrf_limit.frames);
    if (c->n_ids == c->cap_ids) {
        size_t ncap = c->cap_ids ? 2 * c->cap_ids : 64;
        uint32_t *ids = realloc(c->ids, ncap * sizeof *ids);
        if (!ids) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
        c->ids = ids;
        c->cap_ids = ncap;
    }
    const char *dir = c->image_dir && c->image_dir[0] ? c->image_dir : NULL;
    size_t dl = dir ? strlen(dir) : 0;
    char *img = malloc(dl + 1 + name_len + 1);
    if (!img) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
    char *o = img;
    if (dir) {
        memcpy(o, dir, dl);
        o += dl;
        if (dl && dir[dl - 1] != '/') *o++ = '/';
    }
    memcpy(o, name, name_len);
    o[name_len] = 0;
    nrf_frame *f = nrf_scene_desc_add(c->d);
    if (!f) {
        free(img);
        return nrf_fail_prefix(NRF_ERR_NOMEM, "%s", path);
    }
    f->image = img;
    f->src_id = id;
    camera_to_frame(cam, f);
    memcpy(f->c2w, c2w, sizeof c2w);
    c->ids[c->n_ids++] = id;
    return NRF_OK;
}

static int cmp_u32(const void *a, const void *b) {
    uint32_t x = *(const uint32_t *)a, y = *(const uint32_t *)b;
    return x < y ? -1 : x > y;
}

static int cmp_frame(const void *a, const void *b) {
    return strcmp(((const nrf_frame *)a)->image, ((const nrf_frame *)b)->image);
}

static nrf_status finish_images(ctx *c, const char *path) {
    nrf_scene_desc *d = c->d;
    if (d->n == 0) return nrf_fail(NRF_ERR_FORMAT, "%s: the model has no registered images", path);
    qsort(c->ids, c->n_ids, sizeof *c->ids, cmp_u32);
    for (size_t i = 1; i < c->n_ids; i++)
        if (c->ids[i] == c->ids[i - 1])
            return nrf_fail(NRF_ERR_FORMAT, "%s: image id %u appears more than once", path,
                            (unsigned)c->ids[i]);
    /* Every image path has the same prefix, so this is the order of the names. */
    qsort(d->frames, (size_t)d->n, sizeof *d->frames, cmp_frame);
    for (int i = 1; i < d->n; i++)
        if (!strcmp(d->frames[i].image, d->frames[i - 1].image)) {
            char b[64];
            const char *s = d->frames[i].image;
            return nrf_fail(NRF_ERR_FORMAT, "%s: image '%s' appears more than once", path,
                            show(s, strlen(s), b));
        }
    return NRF_OK;
}

/* ------------------------------------------------------------------------- binary reader */

typedef struct {
    const unsigned char *p;
    size_t n, off;
    const char *path;
    const char *kind; /* record kind for messages, NULL in the header */
    unsigned long long idx, count;
} brd;

static nrf_status b_short(const brd *r, size_t k, const char *what) {
    if (!r->kind)
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: truncated at byte %zu: expected %zu bytes for %s, %zu left", r->path,
                        r->off, k, what, r->n - r->off);
    return nrf_fail(NRF_ERR_FORMAT,
                    "%s: truncated at byte %zu in %s %llu of %llu: expected %zu bytes for %s, "
                    "%zu left",
                    r->path, r->off, r->kind, r->idx, r->count, k, what, r->n - r->off);
}

static nrf_status b_take(brd *r, size_t k, const char *what, const unsigned char **q) {
    if (r->n - r->off < k) return b_short(r, k, what);
    *q = r->p + r->off;
    r->off += k;
    return NRF_OK;
}

static nrf_status b_u64(brd *r, const char *what, uint64_t *v) {
    const unsigned char *q = NULL;
    NRF_TRY(b_take(r, 8, what, &q));
    uint64_t x = 0;
    for (int i = 7; i >= 0; i--) x = x << 8 | q[i];
    *v = x;
    return NRF_OK;
}

static nrf_status b_u32(brd *r, const char *what, uint32_t *v) {
    const unsigned char *q = NULL;
    NRF_TRY(b_take(r, 4, what, &q));
    *v = (uint32_t)q[0] | (uint32_t)q[1] << 8 | (uint32_t)q[2] << 16 | (uint32_t)q[3] << 24;
    return NRF_OK;
}

static nrf_status b_f64(brd *r, const char *what, double *v) {
    uint64_t u;
    NRF_TRY(b_u64(r, what, &u));
    memcpy(v, &u, sizeof *v);
    return NRF_OK;
}

/* Reads a record count and refuses it when the remaining bytes cannot hold that many records of
 * at least min_bytes, or when it exceeds limit. */
static nrf_status b_count(brd *r, const char *what, uint64_t min_bytes, uint64_t limit,
                          uint64_t *n) {
    size_t at = r->off;
    NRF_TRY(b_u64(r, "the record count", n));
    size_t left = r->n - r->off;
    if (*n > left / min_bytes)
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: byte %zu: the file claims %llu %s but only %zu bytes follow (at "
                        "least %llu per record)",
                        r->path, at, (unsigned long long)*n, what, left,
                        (unsigned long long)min_bytes);
    if (*n > limit)
        return nrf_fail(NRF_ERR_LIMIT, "%s: byte %zu: %llu %s, the limit is %llu", r->path, at,
                        (unsigned long long)*n, what, (unsigned long long)limit);
    return NRF_OK;
}

/* Skips count entries of size bytes inside a record (2D points, track elements). */
static nrf_status b_skip(brd *r, uint64_t count, size_t size, const char *what) {
    size_t left = r->n - r->off;
    if (count > left / size)
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: byte %zu in %s %llu of %llu: %llu %s of %zu bytes each do not fit "
                        "in the %zu bytes left",
                        r->path, r->off, r->kind, r->idx, r->count, (unsigned long long)count, what,
                        size, left);
    r->off += (size_t)count * size;
    return NRF_OK;
}

static nrf_status b_end(const brd *r, const char *what) {
    if (r->off != r->n)
        return nrf_fail(NRF_ERR_FORMAT, "%s: %zu unexpected byte(s) after the last %s (byte %zu)",
                        r->path, r->n - r->off, what, r->off);
    return NRF_OK;
}

static nrf_status cameras_bin(ctx *c, const char *path, const unsigned char *buf, size_t len) {
    brd r = {buf, len, 0, path, NULL, 0, 0};
    uint64_t n;
    NRF_TRY(b_count(&r, "cameras", MIN_CAMERA_BYTES, NRF_DESC_MAX_CAMERAS, &n));
    if (n == 0) return nrf_fail(NRF_ERR_FORMAT, "%s: the model has no cameras", path);
    c->cams = calloc((size_t)n, sizeof *c->cams);
    if (!c->cams)
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory for %llu cameras", path,
                        (unsigned long long)n);
    r.kind = "camera";
    r.count = n;
    for (uint64_t i = 0; i < n; i++) {
        size_t at = r.off;
        uint32_t id, model;
        uint64_t w, h;
        r.idx = i + 1;
        NRF_TRY(b_u32(&r, "camera_id", &id));
        NRF_TRY(b_u32(&r, "model_id", &model));
        NRF_TRY(b_u64(&r, "width", &w));
        NRF_TRY(b_u64(&r, "height", &h));
        char loc[128];
        snprintf(loc, sizeof loc, "camera %llu of %llu (byte %zu, id %u)",
                 (unsigned long long)i + 1, (unsigned long long)n, at, (unsigned)id);
        int32_t mid = (int32_t)model;
        if (mid < 0 || mid >= N_MODELS)
            return nrf_fail(NRF_ERR_FORMAT,
                            "%s: %s: unknown camera model id %d (supported: " SUPPORTED_MODELS ")",
                            path, loc, (int)mid);
        if (!k_models[mid].supported)
            return nrf_fail(
                NRF_ERR_FORMAT,
                "%s: %s: camera model %s (id %d) is not supported (supported: " SUPPORTED_MODELS
                ")",
                path, loc, k_models[mid].name, (int)mid);
        ccam *cm = &c->cams[c->n_cams++];
        cm->id = id;
        cm->model = mid;
        for (int k = 0; k < k_models[mid].n_params; k++)
            NRF_TRY(b_f64(&r, "a camera parameter", &cm->p[k]));
        char why[160];
        long long wl = w > (uint64_t)LLONG_MAX ? LLONG_MAX : (long long)w;
        long long hl = h > (uint64_t)LLONG_MAX ? LLONG_MAX : (long long)h;
        if (check_camera(cm, wl, hl, why, sizeof why))
            return nrf_fail(NRF_ERR_FORMAT, "%s: %s: %s", path, loc, why);
    }
    NRF_TRY(b_end(&r, "camera"));
    return finish_cameras(c, path);
}

static nrf_status images_bin(ctx *c, const char *path, const unsigned char *buf, size_t len) {
    brd r = {buf, len, 0, path, NULL, 0, 0};
    uint64_t n;
    NRF_TRY(b_count(&r, "images", MIN_IMAGE_BYTES, (uint64_t)nrf_limit.frames, &n));
    if (n == 0) return nrf_fail(NRF_ERR_FORMAT, "%s: the model has no registered images", path);
    r.kind = "image";
    r.count = n;
    for (uint64_t i = 0; i < n; i++) {
        size_t at = r.off;
        uint32_t id, cam;
        double q[4], t[3];
        static const char *qn[4] = {"qw", "qx", "qy", "qz"}, *tn[3] = {"tx", "ty", "tz"};
        r.idx = i + 1;
        NRF_TRY(b_u32(&r, "image_id", &id));
        for (int k = 0; k < 4; k++) NRF_TRY(b_f64(&r, qn[k], &q[k]));
        for (int k = 0; k < 3; k++) NRF_TRY(b_f64(&r, tn[k], &t[k]));
        NRF_TRY(b_u32(&r, "camera_id", &cam));
        size_t left = r.n - r.off;
        size_t lim = left < NRF_COLMAP_MAX_NAME + 1 ? left : NRF_COLMAP_MAX_NAME + 1;
        const unsigned char *z = memchr(r.p + r.off, 0, lim);
        if (!z) {
            if (left <= NRF_COLMAP_MAX_NAME)
                return nrf_fail(NRF_ERR_FORMAT,
                                "%s: truncated at byte %zu in image %llu of %llu: the image name "
                                "has no terminating NUL before the end of the file",
                                path, r.off, r.idx, r.count);
            return nrf_fail(NRF_ERR_FORMAT,
                            "%s: byte %zu in image %llu of %llu: the image name is longer than "
                            "%d bytes (no NUL found)",
                            path, r.off, r.idx, r.count, NRF_COLMAP_MAX_NAME);
        }
        const char *name = (const char *)(r.p + r.off);
        size_t nl = (size_t)(z - (r.p + r.off));
        r.off += nl + 1;
        uint64_t n2d;
        NRF_TRY(b_u64(&r, "n_points2D", &n2d));
        NRF_TRY(b_skip(&r, n2d, POINT2D_BYTES, "2D points"));
        char loc[160], sb[64];
        snprintf(loc, sizeof loc, "image %llu of %llu (byte %zu, id %u, '%s')",
                 (unsigned long long)i + 1, (unsigned long long)n, at, (unsigned)id,
                 show(name, nl, sb));
        NRF_TRY(add_image(c, path, loc, id, cam, q, t, name, nl));
    }
    NRF_TRY(b_end(&r, "image"));
    return finish_images(c, path);
}

static nrf_status points_bin(ctx *c, const char *path, const unsigned char *buf, size_t len) {
    nrf_scene_desc *d = c->d;
    brd r = {buf, len, 0, path, NULL, 0, 0};
    uint64_t n;
    NRF_TRY(b_count(&r, "points", MIN_POINT_BYTES, (uint64_t)nrf_limit.points, &n));
    if (n) {
        d->points = malloc((size_t)n * 3 * sizeof *d->points);
        d->track_off = malloc(((size_t)n + 1) * sizeof *d->track_off);
        if (!d->points || !d->track_off)
            return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory for %llu points", path,
                            (unsigned long long)n);
        d->track_off[0] = 0;
    }
    r.kind = "point";
    r.count = n;
    for (uint64_t i = 0; i < n; i++) {
        size_t at = r.off;
        uint64_t id, tl;
        double x[3], err;
        const unsigned char *rgb;
        static const char *xn[3] = {"x", "y", "z"};
        r.idx = i + 1;
        NRF_TRY(b_u64(&r, "point3D_id", &id));
        for (int k = 0; k < 3; k++) NRF_TRY(b_f64(&r, xn[k], &x[k]));
        NRF_TRY(b_take(&r, 3, "rgb", &rgb));
        NRF_TRY(b_f64(&r, "error", &err));
        NRF_TRY(b_u64(&r, "track_length", &tl));
        size_t at_track = r.off;
        NRF_TRY(b_skip(&r, tl, TRACK_BYTES, "track elements")); /* bounds-checked here */
        for (uint64_t e = 0; e < tl; e++) {
            const unsigned char *q = r.p + at_track + e * TRACK_BYTES;
            NRF_TRY(push_track(c, path,
                               (uint32_t)q[0] | (uint32_t)q[1] << 8 | (uint32_t)q[2] << 16 |
                                   (uint32_t)q[3] << 24));
        }
        d->track_off[i + 1] = (uint32_t)c->n_track;
        for (int k = 0; k < 3; k++)
            if (!float_ok(x[k]))
                return nrf_fail(NRF_ERR_FORMAT,
                                "%s: point %llu of %llu (byte %zu, id %llu): coordinate %s is %s",
                                path, (unsigned long long)i + 1, (unsigned long long)n, at,
                                (unsigned long long)id, xn[k],
                                isfinite(x[k]) ? "out of float range" : "not finite");
        if (!isfinite(err))
            return nrf_fail(NRF_ERR_FORMAT,
                            "%s: point %llu of %llu (byte %zu, id %llu): the error is not finite",
                            path, (unsigned long long)i + 1, (unsigned long long)n, at,
                            (unsigned long long)id);
        for (int k = 0; k < 3; k++) d->points[i * 3 + k] = (float)x[k];
    }
    NRF_TRY(b_end(&r, "point"));
    d->n_points = (size_t)n;
    return NRF_OK;
}

/* --------------------------------------------------------------------------- text reader */

typedef struct {
    const char *p, *end; /* what is left of the file */
    const char *path;
    long line;            /* number of the current line */
    const char *cur, *le; /* tokeniser position and end of the current line */
} trd;

static int is_sp(char ch) {
    return ch == ' ' || ch == '\t' || ch == '\r';
}

/* Next line, whatever it holds; 0 at the end of the file. */
static int t_next_raw(trd *t) {
    if (t->p >= t->end) return 0;
    const char *nl = memchr(t->p, '\n', (size_t)(t->end - t->p));
    t->cur = t->p;
    t->le = nl ? nl : t->end;
    t->p = nl ? nl + 1 : t->end;
    t->line++;
    return 1;
}

/* Next line that is neither blank nor a comment. */
static int t_next(trd *t) {
    while (t_next_raw(t)) {
        while (t->cur < t->le && is_sp(*t->cur)) t->cur++;
        if (t->cur < t->le && *t->cur != '#') return 1;
    }
    return 0;
}

static int t_tok(trd *t, const char **s, size_t *n) {
    while (t->cur < t->le && is_sp(*t->cur)) t->cur++;
    if (t->cur == t->le) return 0;
    *s = t->cur;
    while (t->cur < t->le && !is_sp(*t->cur)) t->cur++;
    *n = (size_t)(t->cur - *s);
    return 1;
}

static int parse_f64(const char *s, size_t n, double *v) {
    char buf[128], *e;
    if (n == 0 || n >= sizeof buf) return 0;
    memcpy(buf, s, n);
    buf[n] = 0;
    *v = strtod(buf, &e);
    return e == buf + n;
}

static int parse_i64(const char *s, size_t n, long long *v) {
    char buf[64], *e;
    if (n == 0 || n >= sizeof buf) return 0;
    memcpy(buf, s, n);
    buf[n] = 0;
    errno = 0;
    *v = strtoll(buf, &e, 10);
    return e == buf + n && errno == 0;
}

static nrf_status t_missing(const trd *t, const char *what) {
    return nrf_fail(NRF_ERR_FORMAT, "%s:%ld: missing field %s", t->path, t->line, what);
}

static nrf_status t_f64(trd *t, const char *what, double *v) {
    const char *s;
    size_t n;
    char b[64];
    if (!t_tok(t, &s, &n)) return t_missing(t, what);
    if (!parse_f64(s, n, v))
        return nrf_fail(NRF_ERR_FORMAT, "%s:%ld: %s: expected a number, found '%s'", t->path,
                        t->line, what, show(s, n, b));
    if (!isfinite(*v))
        return nrf_fail(NRF_ERR_FORMAT, "%s:%ld: %s is not finite ('%s')", t->path, t->line, what,
                        show(s, n, b));
    return NRF_OK;
}

static nrf_status t_int(trd *t, const char *what, long long lo, long long hi, long long *v) {
    const char *s;
    size_t n;
    char b[64];
    if (!t_tok(t, &s, &n)) return t_missing(t, what);
    if (!parse_i64(s, n, v) || *v < lo || *v > hi) {
        if (lo == LLONG_MIN && hi == LLONG_MAX)
            return nrf_fail(NRF_ERR_FORMAT, "%s:%ld: %s: expected an integer, found '%s'", t->path,
                            t->line, what, show(s, n, b));
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s:%ld: %s: expected an integer in [%lld, %lld], found '%s'", t->path,
                        t->line, what, lo, hi, show(s, n, b));
    }
    return NRF_OK;
}

static nrf_status t_end(trd *t) {
    const char *s;
    size_t n;
    char b[64];
    if (t_tok(t, &s, &n))
        return nrf_fail(NRF_ERR_FORMAT, "%s:%ld: unexpected extra field '%s'", t->path, t->line,
                        show(s, n, b));
    return NRF_OK;
}

static void t_init(trd *t, const char *path, const char *buf, size_t len) {
    memset(t, 0, sizeof *t);
    t->p = buf;
    t->end = buf + len;
    t->path = path;
    if (len >= 3 && !memcmp(buf, "\xEF\xBB\xBF", 3)) t->p += 3; /* UTF-8 byte order mark */
}

static nrf_status cameras_txt(ctx *c, const char *path, const char *buf, size_t len) {
    trd t;
    size_t cap = 0;
    t_init(&t, path, buf, len);
    while (t_next(&t)) {
        if (c->n_cams >= NRF_DESC_MAX_CAMERAS)
            return nrf_fail(NRF_ERR_LIMIT, "%s:%ld: more than %d cameras", path, t.line,
                            NRF_DESC_MAX_CAMERAS);
        if (c->n_cams == cap) {
            size_t ncap = cap ? 2 * cap : 16;
            ccam *nc = realloc(c->cams, ncap * sizeof *nc);
            if (!nc) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
            c->cams = nc;
            cap = ncap;
        }
        long long id, w, h;
        const char *s;
        size_t n;
        char b[64];
        NRF_TRY(t_int(&t, "CAMERA_ID", 0, UINT32_MAX, &id));
        if (!t_tok(&t, &s, &n)) return t_missing(&t, "MODEL");
        int mid = -1;
        for (int k = 0; k < N_MODELS; k++)
            if (strlen(k_models[k].name) == n && !memcmp(k_models[k].name, s, n)) mid = k;
        if (mid < 0)
            return nrf_fail(NRF_ERR_FORMAT,
                            "%s:%ld: unknown camera model '%s' (supported: " SUPPORTED_MODELS ")",
                            path, t.line, show(s, n, b));
        if (!k_models[mid].supported)
            return nrf_fail(NRF_ERR_FORMAT,
                            "%s:%ld: camera model %s is not supported (supported: " SUPPORTED_MODELS
                            ")",
                            path, t.line, k_models[mid].name);
        NRF_TRY(t_int(&t, "WIDTH", LLONG_MIN, LLONG_MAX, &w));
        NRF_TRY(t_int(&t, "HEIGHT", LLONG_MIN, LLONG_MAX, &h));
        ccam *cm = &c->cams[c->n_cams];
        memset(cm, 0, sizeof *cm);
        cm->id = (uint32_t)id;
        cm->model = mid;
        for (int k = 0; k < k_models[mid].n_params; k++) {
            char what[64];
            snprintf(what, sizeof what, "PARAMS[%d] (%s takes %d)", k, k_models[mid].name,
                     k_models[mid].n_params);
            NRF_TRY(t_f64(&t, what, &cm->p[k]));
        }
        NRF_TRY(t_end(&t));
        char why[160];
        if (check_camera(cm, w, h, why, sizeof why))
            return nrf_fail(NRF_ERR_FORMAT, "%s:%ld: camera %lld: %s", path, t.line, id, why);
        c->n_cams++;
    }
    return finish_cameras(c, path);
}

static nrf_status images_txt(ctx *c, const char *path, const char *buf, size_t len) {
    trd t;
    t_init(&t, path, buf, len);
    while (t_next(&t)) {
        long long id, cam;
        double q[4], tr[3];
        static const char *qn[4] = {"QW", "QX", "QY", "QZ"}, *tn[3] = {"TX", "TY", "TZ"};
        long line = t.line;
        NRF_TRY(t_int(&t, "IMAGE_ID", 0, UINT32_MAX, &id));
        for (int k = 0; k < 4; k++) NRF_TRY(t_f64(&t, qn[k], &q[k]));
        for (int k = 0; k < 3; k++) NRF_TRY(t_f64(&t, tn[k], &tr[k]));
        NRF_TRY(t_int(&t, "CAMERA_ID", 0, UINT32_MAX, &cam));
        /* NAME: the rest of the line, so that names with spaces survive */
        while (t.cur < t.le && is_sp(*t.cur)) t.cur++;
        const char *name = t.cur, *ne = t.le;
        while (ne > name && is_sp(ne[-1])) ne--;
        if (ne == name) return t_missing(&t, "NAME");
        size_t nl = (size_t)(ne - name);
        /* the 2D points line follows directly (it may be empty or, at the end, absent) */
        if (t_next_raw(&t)) {
            const char *s;
            size_t n, count = 0;
            double v;
            char b[64];
            while (t_tok(&t, &s, &n)) {
                if (!parse_f64(s, n, &v))
                    return nrf_fail(NRF_ERR_FORMAT,
                                    "%s:%ld: 2D points of image %lld: expected a number, found "
                                    "'%s'",
                                    path, t.line, id, show(s, n, b));
                count++;
            }
            if (count % 3)
                return nrf_fail(NRF_ERR_FORMAT,
                                "%s:%ld: 2D points of image %lld: %zu values, expected triples "
                                "X Y POINT3D_ID",
                                path, t.line, id, count);
        }
        char loc[160], sb[64];
        snprintf(loc, sizeof loc, "line %ld (image id %lld, '%s')", line, id, show(name, nl, sb));
        NRF_TRY(add_image(c, path, loc, (uint32_t)id, (uint32_t)cam, q, tr, name, nl));
    }
    return finish_images(c, path);
}

static nrf_status points_txt(ctx *c, const char *path, const char *buf, size_t len) {
    nrf_scene_desc *d = c->d;
    trd t;
    size_t n = 0;
    t_init(&t, path, buf, len);
    while (t_next(&t)) /* count first: allocate once, within the limit */
        if (++n > (size_t)nrf_limit.points)
            return nrf_fail(NRF_ERR_LIMIT, "%s:%ld: more than %lld points (NERFC_MAX_POINTS)", path,
                            t.line, nrf_limit.points);
    if (n == 0) return NRF_OK;
    d->points = malloc(n * 3 * sizeof *d->points);
    d->track_off = malloc((n + 1) * sizeof *d->track_off);
    if (!d->points || !d->track_off)
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory for %zu points", path, n);
    d->track_off[0] = 0;
    t_init(&t, path, buf, len);
    for (size_t i = 0; i < n && t_next(&t); i++) {
        long long id, rgb;
        double x[3], err;
        static const char *xn[3] = {"X", "Y", "Z"}, *cn[3] = {"R", "G", "B"};
        NRF_TRY(t_int(&t, "POINT3D_ID", 0, LLONG_MAX, &id));
        for (int k = 0; k < 3; k++) {
            NRF_TRY(t_f64(&t, xn[k], &x[k]));
            if (!float_ok(x[k]))
                return nrf_fail(NRF_ERR_FORMAT, "%s:%ld: %s is out of float range", path, t.line,
                                xn[k]);
        }
        for (int k = 0; k < 3; k++) NRF_TRY(t_int(&t, cn[k], 0, 255, &rgb));
        NRF_TRY(t_f64(&t, "ERROR", &err));
        const char *s;
        size_t sn, count = 0;
        long long v;
        char b[64];
        while (t_tok(&t, &s, &sn)) {
            if (!parse_i64(s, sn, &v))
                return nrf_fail(NRF_ERR_FORMAT,
                                "%s:%ld: track of point %lld: expected an integer, found '%s'",
                                path, t.line, id, show(s, sn, b));
            if (count % 2 == 0 && v >= 0 && v <= UINT32_MAX)
                NRF_TRY(push_track(c, path, (uint32_t)v)); /* IMAGE_ID of each pair */
            count++;
        }
        if (count % 2)
            return nrf_fail(NRF_ERR_FORMAT,
                            "%s:%ld: track of point %lld: %zu values, expected pairs IMAGE_ID "
                            "POINT2D_IDX",
                            path, t.line, id, count);
        d->track_off[i + 1] = (uint32_t)c->n_track;
        for (int k = 0; k < 3; k++) d->points[i * 3 + k] = (float)x[k];
    }
    d->n_points = n;
    return NRF_OK;
}

/* ------------------------------------------------------------------------------- loading */

/* path = dir/base.bin when it exists, else dir/base.txt when it exists; *binary 1, 0, or -1
 * when neither exists. */
static nrf_status pick(const char *dir, const char *base, char *path, size_t cap, int *binary) {
    char name[64];
    snprintf(name, sizeof name, "%s.bin", base);
    NRF_TRY(nrf_path_join(path, cap, dir, name));
    *binary = 1;
    if (nrf_file_exists(path)) return NRF_OK;
    snprintf(name, sizeof name, "%s.txt", base);
    NRF_TRY(nrf_path_join(path, cap, dir, name));
    *binary = 0;
    if (nrf_file_exists(path)) return NRF_OK;
    *binary = -1;
    return NRF_OK;
}

typedef nrf_status (*bin_parser)(ctx *, const char *, const unsigned char *, size_t);
typedef nrf_status (*txt_parser)(ctx *, const char *, const char *, size_t);

static nrf_status parse_file(ctx *c, const char *path, int binary, size_t limit, bin_parser pb,
                             txt_parser pt) {
    char *buf;
    size_t len;
    NRF_TRY(nrf_read_file(path, limit, &buf, &len));
    nrf_status s = binary ? pb(c, path, (const unsigned char *)buf, len) : pt(c, path, buf, len);
    free(buf);
    return s;
}

static nrf_status load_model(ctx *c, const char *dir) {
    char path[4096];
    int binary;
    NRF_TRY(pick(dir, "cameras", path, sizeof path, &binary));
    if (binary < 0)
        return nrf_fail(NRF_ERR_IO, "%s: no cameras.bin or cameras.txt in the COLMAP model", dir);
    NRF_TRY(parse_file(c, path, binary, NRF_COLMAP_MAX_BYTES, cameras_bin, cameras_txt));
    NRF_TRY(pick(dir, "images", path, sizeof path, &binary));
    if (binary < 0)
        return nrf_fail(NRF_ERR_IO, "%s: no images.bin or images.txt in the COLMAP model", dir);
    NRF_TRY(parse_file(c, path, binary, NRF_COLMAP_MAX_BYTES, images_bin, images_txt));
    NRF_TRY(pick(dir, "points3D", path, sizeof path, &binary));
    if (binary >= 0)
        NRF_TRY(parse_file(c, path, binary, NRF_COLMAP_MAX_POINTS_BYTES, points_bin, points_txt));
    return NRF_OK;
}

nrf_status nrf_colmap_load(nrf_scene_desc *d, const char *model_dir, const char *image_dir) {
    if (!d) return nrf_fail(NRF_ERR_ARG, "nrf_colmap_load: no scene description");
    nrf_scene_desc_init(d);
    if (!model_dir) return nrf_fail(NRF_ERR_ARG, "nrf_colmap_load: no model folder");
    ctx c;
    memset(&c, 0, sizeof c);
    c.d = d;
    c.image_dir = image_dir;
    nrf_status s = load_model(&c, model_dir);
    free(c.cams);
    free(c.ids);
    if (s != NRF_OK) {
        nrf_scene_desc_free(d);
        return s;
    }
    snprintf(d->format, sizeof d->format, "colmap");
    return NRF_OK;
}

static int has_model(const char *dir) {
    static const char *pairs[2][2] = {{"cameras.bin", "images.bin"}, {"cameras.txt", "images.txt"}};
    char a[4096], b[4096];
    for (int i = 0; i < 2; i++)
        if (nrf_path_join(a, sizeof a, dir, pairs[i][0]) == NRF_OK &&
            nrf_path_join(b, sizeof b, dir, pairs[i][1]) == NRF_OK && nrf_file_exists(a) &&
            nrf_file_exists(b))
            return 1;
    return 0;
}

nrf_status nrf_colmap_find(const char *dir, char *model_dir, size_t cap) {
    static const char *subs[] = {"sparse/0", "sparse", "colmap/sparse/0", "distorted/sparse/0"};
    char cand[4096];
    if (!dir || !dir[0]) return nrf_fail(NRF_ERR_ARG, "nrf_colmap_find: no dataset folder");
    for (int i = 0; i <= 4; i++) {
        if (i < 4)
            NRF_TRY(nrf_path_join(cand, sizeof cand, dir, subs[i]));
        else if (strlen(dir) < sizeof cand)
            memcpy(cand, dir, strlen(dir) + 1);
        else
            return nrf_fail(NRF_ERR_ARG, "%s: path too long", dir);
        if (!has_model(cand)) continue;
        if (strlen(cand) >= cap)
            return nrf_fail(NRF_ERR_ARG, "%s: path too long (%zu bytes, room for %zu)", cand,
                            strlen(cand), cap ? cap - 1 : 0);
        memcpy(model_dir, cand, strlen(cand) + 1);
        return NRF_OK;
    }
    return nrf_fail(NRF_ERR_IO,
                    "%s: no COLMAP model (cameras.bin + images.bin or cameras.txt + images.txt) in "
                    "sparse/0, sparse, colmap/sparse/0, distorted/sparse/0 or the folder itself",
                    dir);
}
