/* LLFF loader and spiral render path: see llff.h. Follows _load_data, load_llff_data,
 * poses_avg, recenter_poses and render_path_spiral of load_llff.py (NeRF, Mildenhall et al.). */
#include "scene/llff.h"

#include "core/fs.h"
#include "core/limits.h"
#include "io/image.h"
#include "io/npy.h"
#include "scene/camera.h"

#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#define LLFF_NPY_MAX_BYTES ((size_t)4096 + (size_t)NRF_DESC_MAX_FRAMES * 17 * 8)

/* ------------------------------------------------------------------------------ 3-vectors */

static double dot3(const double a[3], const double b[3]) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void cross3(const double a[3], const double b[3], double o[3]) {
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2],
           z = a[0] * b[1] - a[1] * b[0];
    o[0] = x, o[1] = y, o[2] = z;
}

/* Normalises v in place; returns its former length. */
static double normalize3(double v[3]) {
    double n = sqrt(dot3(v, v));
    if (n > 0) v[0] /= n, v[1] /= n, v[2] /= n;
    return n;
}

/* viewmatrix(z, up, pos) of load_llff.py: columns x = normalize(up x z), y = z x x, z, pos.
 * Returns 0 when z or up x z vanishes. */
static int viewmatrix(const double zin[3], const double up[3], const double pos[3], double m[16]) {
    double z[3] = {zin[0], zin[1], zin[2]}, x[3], y[3];
    if (!(normalize3(z) > 1e-12)) return 0;
    cross3(up, z, x);
    if (!(normalize3(x) > 1e-12)) return 0;
    cross3(z, x, y);
    normalize3(y);
    for (int r = 0; r < 3; r++) {
        m[r * 4 + 0] = x[r];
        m[r * 4 + 1] = y[r];
        m[r * 4 + 2] = z[r];
        m[r * 4 + 3] = pos[r];
    }
    m[12] = m[13] = m[14] = 0;
    m[15] = 1;
    return 1;
}

/* poses_avg: mean centre, normalised sum of z axes, sum of y axes as up. */
static int poses_avg(const nrf_frame *f, int n, double avg[16]) {
    double c[3] = {0, 0, 0}, z[3] = {0, 0, 0}, up[3] = {0, 0, 0};
    for (int i = 0; i < n; i++)
        for (int r = 0; r < 3; r++) {
            c[r] += f[i].c2w[r * 4 + 3];
            z[r] += f[i].c2w[r * 4 + 2];
            up[r] += f[i].c2w[r * 4 + 1];
        }
    for (int r = 0; r < 3; r++) c[r] /= n;
    return viewmatrix(z, up, c, avg);
}

/* out = a * b for rigid 4x4 row-major matrices (out may alias b). */
static void mul44(const double a[16], const double b[16], double out[16]) {
    double t[16];
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) {
            double s = 0;
            for (int k = 0; k < 4; k++) s += a[r * 4 + k] * b[k * 4 + c];
            t[r * 4 + c] = s;
        }
    memcpy(out, t, sizeof t);
}

/* Inverse of a rigid transform: [R^T | -R^T t]. */
static void rigid_inverse(const double m[16], double inv[16]) {
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++) inv[r * 4 + c] = m[c * 4 + r];
        inv[r * 4 + 3] = -(m[0 * 4 + r] * m[3] + m[1 * 4 + r] * m[7] + m[2 * 4 + r] * m[11]);
    }
    inv[12] = inv[13] = inv[14] = 0;
    inv[15] = 1;
}

/* ------------------------------------------------------------------------- image listing */

static int is_dir(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

static int is_image_name(const char *name) {
    static const char *const exts[] = {".png", ".jpg", ".jpeg", ".PNG", ".JPG"};
    if (name[0] == '.') return 0;
    size_t n = strlen(name);
    for (size_t e = 0; e < sizeof exts / sizeof *exts; e++) {
        size_t k = strlen(exts[e]);
        if (n > k && !strcmp(name + n - k, exts[e])) return 1;
    }
    return 0;
}

static int cmp_str(const void *a, const void *b) {
    return strcmp(*(char *const *)a, *(char *const *)b);
}

typedef struct {
    char **v;
    int n, cap;
} str_list;

static void str_list_free(str_list *l) {
    for (int i = 0; i < l->n; i++) free(l->v[i]);
    free(l->v);
    memset(l, 0, sizeof *l);
}

/* Sorted full paths of the image files in folder. */
static nrf_status list_images(const char *folder, str_list *out) {
    memset(out, 0, sizeof *out);
    DIR *dp = opendir(folder);
    if (!dp) return nrf_fail(NRF_ERR_IO, "%s: cannot open the image folder", folder);
    nrf_status s = NRF_OK;
    struct dirent *e;
    while ((e = readdir(dp)) != NULL) {
        if (!is_image_name(e->d_name)) continue;
        char path[4096];
        s = nrf_path_join(path, sizeof path, folder, e->d_name);
        if (s != NRF_OK) break;
        if (!nrf_file_exists(path)) continue; /* regular files (or links to them) only */
        if (out->n >= nrf_limit.frames) {
            s = nrf_fail(NRF_ERR_LIMIT, "%s: more than %lld images (NERFC_MAX_FRAMES)", folder,
                         nrf_limit.frames);
            break;
        }
        if (out->n == out->cap) {
            int ncap = out->cap ? 2 * out->cap : 64;
            char **v = realloc(out->v, sizeof *v * (size_t)ncap);
            if (!v) {
                s = nrf_fail(NRF_ERR_NOMEM, "%s: out of memory listing images", folder);
                break;
            }
            out->v = v;
            out->cap = ncap;
        }
        char *p = strdup(path);
        if (!p) {
            s = nrf_fail(NRF_ERR_NOMEM, "%s: out of memory listing images", folder);
            break;
        }
        out->v[out->n++] = p;
    }
    closedir(dp);
    if (s != NRF_OK) {
        str_list_free(out);
        return s;
    }
    if (out->n > 1) qsort(out->v, (size_t)out->n, sizeof *out->v, cmp_str);
    return NRF_OK;
}

/* ---------------------------------------------------------------------------------- loader */

static nrf_status check_rows(const char *path, const nrf_npy *a) {
    if (a->ndim != 2 || a->shape[1] != 17) {
        char sh[128] = "()";
        if (a->ndim == 1) snprintf(sh, sizeof sh, "(%zu,)", a->shape[0]);
        if (a->ndim == 2) snprintf(sh, sizeof sh, "(%zu, %zu)", a->shape[0], a->shape[1]);
        if (a->ndim > 2) snprintf(sh, sizeof sh, "%d dimensions", a->ndim);
        return nrf_fail(NRF_ERR_FORMAT, "%s: expected an N x 17 array, got shape %s", path, sh);
    }
    if (a->shape[0] == 0) return nrf_fail(NRF_ERR_FORMAT, "%s: no poses (shape (0, 17))", path);
    if (a->shape[0] > (size_t)nrf_limit.frames)
        return nrf_fail(NRF_ERR_LIMIT, "%s: %zu poses, the limit is %lld (NERFC_MAX_FRAMES)", path,
                        a->shape[0], nrf_limit.frames);
    for (size_t i = 0; i < a->shape[0]; i++) {
        const double *row = a->data + i * 17;
        for (int k = 0; k < 17; k++)
            if (!isfinite(row[k]))
                return nrf_fail(NRF_ERR_FORMAT, "%s: row %zu: value %d is not finite", path, i, k);
        double H = row[4], W = row[9], focal = row[14], near = row[15], far = row[16];
        if (!(H >= 1 && W >= 1 && focal > 0))
            return nrf_fail(NRF_ERR_FORMAT,
                            "%s: row %zu: hwf (%g, %g, %g) must be a positive size and focal", path,
                            i, H, W, focal);
        if (!(near > 0 && far > near))
            return nrf_fail(NRF_ERR_FORMAT,
                            "%s: row %zu: bounds near %g far %g (need 0 < near < far)", path, i,
                            near, far);
    }
    return NRF_OK;
}

nrf_status nrf_llff_load(nrf_scene_desc *d, const char *dir, int downscale) {
    nrf_scene_desc_init(d);
    if (downscale < 1 || downscale > NRF_LLFF_MAX_DOWNSCALE)
        return nrf_fail(NRF_ERR_ARG, "--downscale must be between 1 and %d (got %d)",
                        NRF_LLFF_MAX_DOWNSCALE, downscale);
    char npy_path[4096], folder[4096];
    NRF_TRY(nrf_path_join(npy_path, sizeof npy_path, dir, "poses_bounds.npy"));
    nrf_npy a;
    NRF_TRY(nrf_npy_read(npy_path, LLFF_NPY_MAX_BYTES, &a));
    str_list imgs = {0};
    nrf_status s = check_rows(npy_path, &a);
    if (s != NRF_OK) goto done;
    int n = (int)a.shape[0];

    /* the image folder */
    int scaled = 0;
    if (downscale > 1) {
        char name[32];
        snprintf(name, sizeof name, "images_%d", downscale);
        s = nrf_path_join(folder, sizeof folder, dir, name);
        if (s != NRF_OK) goto done;
        scaled = is_dir(folder);
    }
    if (!scaled) {
        s = nrf_path_join(folder, sizeof folder, dir, "images");
        if (s != NRF_OK) goto done;
        if (!is_dir(folder)) {
            if (downscale > 1)
                s = nrf_fail(NRF_ERR_IO, "%s: no images_%d/ or images/ folder", dir, downscale);
            else
                s = nrf_fail(NRF_ERR_IO, "%s: not a folder (LLFF images)", folder);
            goto done;
        }
    }
    s = list_images(folder, &imgs);
    if (s != NRF_OK) goto done;
    if (imgs.n != n) {
        s = nrf_fail(NRF_ERR_FORMAT, "%s: %d images but %s has %d poses", folder, imgs.n, npy_path,
                     n);
        goto done;
    }
    int w = 0, h = 0;
    if (scaled) {
        nrf_image first;
        s = nrf_image_read(&first, imgs.v[0], 0);
        if (s != NRF_OK) goto done;
        w = first.w, h = first.h;
        nrf_image_free(&first);
    }

    /* scale = 1 / (min bound * bd_factor) */
    double bmin = INFINITY;
    for (int i = 0; i < n; i++) bmin = fmin(bmin, fmin(a.data[i * 17 + 15], a.data[i * 17 + 16]));
    double sc = 1.0 / (bmin * NRF_LLFF_BD_FACTOR);

    for (int i = 0; i < n; i++) {
        const double *row = a.data + (size_t)i * 17;
        nrf_frame *f = nrf_scene_desc_add(d);
        if (!f) {
            s = nrf_fail_prefix(NRF_ERR_NOMEM, "%s", npy_path);
            goto done;
        }
        f->image = imgs.v[i];
        imgs.v[i] = NULL;
        /* [down, right, back, t] -> [right, up, back, t]: [col1, -col0, col2, t * sc] */
        for (int r = 0; r < 3; r++) {
            const double *m = row + r * 5;
            f->c2w[r * 4 + 0] = m[1];
            f->c2w[r * 4 + 1] = -m[0];
            f->c2w[r * 4 + 2] = m[2];
            f->c2w[r * 4 + 3] = m[3] * sc;
        }
        s = nrf_check_rigid(f->c2w, 1e-3);
        if (s != NRF_OK) {
            s = nrf_fail_prefix(s, "%s: row %d", npy_path, i);
            goto done;
        }
        double H = row[4], W = row[9], focal = row[14];
        if (scaled) {
            if (fabs(h - H * w / W) > 1.0 + 1e-9) {
                s = nrf_fail(NRF_ERR_FORMAT,
                             "%s: %s is %dx%d, not a downscale of the %gx%g (W x H) of row %d "
                             "of %s",
                             folder, imgs.v[0] ? imgs.v[0] : d->frames[0].image, w, h, W, H, i,
                             npy_path);
                goto done;
            }
            f->w = w, f->h = h;
            f->fx = focal * w / W;
            f->fy = focal * h / H;
            f->cx = 0.5 * w;
            f->cy = 0.5 * h;
        } else {
            f->w = f->h = 0;
            f->fx = f->fy = focal;
            f->cx = 0.5 * W;
            f->cy = 0.5 * H;
        }
        f->near = row[15] * sc;
        f->far = row[16] * sc;
    }

    /* forward-facing (LLFF) or an inward capture (mip-NeRF 360's scenes share this layout): the
     * cameras face one way when every view axis lies within 60 degrees of their mean */
    double zbar[3] = {0, 0, 0}, min_cos = 1;
    for (int i = 0; i < n; i++)
        for (int r = 0; r < 3; r++) zbar[r] += d->frames[i].c2w[r * 4 + 2];
    if (normalize3(zbar) > 1e-9 * n) {
        for (int i = 0; i < n; i++) {
            double z[3] = {d->frames[i].c2w[2], d->frames[i].c2w[6], d->frames[i].c2w[10]};
            double c = dot3(z, zbar) / sqrt(dot3(z, z));
            if (c < min_cos) min_cos = c;
        }
    } else {
        min_cos = -1;
    }
    snprintf(d->format, sizeof d->format, "llff");
    if (min_cos < 0.5) {
        /* around the subject: no recentring on the mean pose (there is none); the loader centres
         * the scene on the focus of the optical axes like any other capture */
        d->forward_facing = 0;
        d->has_pre = 1;
        for (int r = 0; r < 3; r++)
            for (int k = 0; k < 4; k++) d->pre[r * 4 + k] = k < 3 ? (r == k ? sc : 0.0) : 0.0;
        goto done;
    }
    /* recenter_poses: left-multiply by the inverse of the average pose */
    double avg[16], inv[16];
    if (!poses_avg(d->frames, n, avg)) {
        s = nrf_fail(NRF_ERR_FORMAT,
                     "%s: the poses' mean view direction or up vector is degenerate", npy_path);
        goto done;
    }
    rigid_inverse(avg, inv);
    for (int i = 0; i < n; i++) mul44(inv, d->frames[i].c2w, d->frames[i].c2w);
    /* what was done to the file's poses: x -> inv (sc x) */
    d->has_pre = 1;
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < 4; k++)
            d->pre[r * 4 + k] = k < 3 ? sc * inv[r * 4 + k] : inv[r * 4 + 3];
    d->forward_facing = 1;

done:
    str_list_free(&imgs);
    nrf_npy_free(&a);
    if (s != NRF_OK) nrf_scene_desc_free(d);
    return s;
}

/* ---------------------------------------------------------------------------------- spiral */

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* np.percentile with linear interpolation; sorts v. */
static double percentile(double *v, int n, double q) {
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    double pos = q / 100.0 * (n - 1);
    int lo = (int)floor(pos), hi = lo + 1 < n ? lo + 1 : n - 1;
    return v[lo] + (v[hi] - v[lo]) * (pos - lo);
}

void nrf_llff_spiral(const nrf_scene_desc *d, int n_frames, double (*c2w)[16]) {
    if (!d || d->n <= 0 || n_frames <= 0) return;
    int n = d->n;
    double avg[16];
    if (!poses_avg(d->frames, n, avg)) {
        for (int k = 0; k < n_frames; k++) {
            memset(c2w[k], 0, sizeof c2w[k]);
            c2w[k][0] = c2w[k][5] = c2w[k][10] = c2w[k][15] = 1;
        }
        return;
    }
    double up[3] = {0, 0, 0};
    double bmin = INFINITY, bmax = 0;
    for (int i = 0; i < n; i++) {
        for (int r = 0; r < 3; r++) up[r] += d->frames[i].c2w[r * 4 + 1];
        double b[2] = {d->frames[i].near, d->frames[i].far};
        for (int k = 0; k < 2; k++)
            if (b[k] > 0) bmin = fmin(bmin, b[k]), bmax = fmax(bmax, b[k]);
    }
    normalize3(up);
    double focal = 1.0;
    if (bmax > 0) {
        double close = bmin * 0.9, inf = bmax * 5.0, dt = NRF_LLFF_BD_FACTOR;
        focal = 1.0 / ((1.0 - dt) / close + dt / inf);
    }
    double rads[3];
    double *tmp = malloc(sizeof *tmp * (size_t)n);
    for (int r = 0; r < 3; r++) {
        if (!tmp) {
            rads[r] = 0;
            continue;
        }
        for (int i = 0; i < n; i++) tmp[i] = fabs(d->frames[i].c2w[r * 4 + 3]);
        rads[r] = percentile(tmp, n, 90.0);
    }
    free(tmp);
    const double rots = 2.0, zrate = 0.5;
    /* focus point: avg @ (0, 0, -focal, 1) */
    double target[3];
    for (int r = 0; r < 3; r++) target[r] = avg[r * 4 + 3] - focal * avg[r * 4 + 2];
    for (int k = 0; k < n_frames; k++) {
        double th = 2.0 * M_PI * rots * k / n_frames;
        double v[4] = {cos(th) * rads[0], -sin(th) * rads[1], -sin(th * zrate) * rads[2], 1.0};
        double c[3], z[3];
        for (int r = 0; r < 3; r++) {
            c[r] = avg[r * 4 + 0] * v[0] + avg[r * 4 + 1] * v[1] + avg[r * 4 + 2] * v[2] +
                   avg[r * 4 + 3];
            z[r] = c[r] - target[r];
        }
        if (!viewmatrix(z, up, c, c2w[k])) { /* centre at the focus point or z along up */
            memcpy(c2w[k], avg, sizeof avg);
            for (int r = 0; r < 3; r++) c2w[k][r * 4 + 3] = c[r];
        }
    }
}
