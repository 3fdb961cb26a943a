/* Any capture folder to a dataset: picks the format, parses it (scene/desc.h), normalises the
 * scene (up vector, centre, scale), picks the split and reads the images (with images_N/
 * folders for --downscale when present), the masks and the intrinsics. */
#include "scene/load.h"

#include "core/fs.h"
#include "core/log.h"
#include "core/mem.h"
#include "io/image.h"
#include "scene/frame.h"
#include "scene/transforms.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

/* Optional formats provided by their own parsers (COLMAP, LLFF) register here. */
#include "scene/colmap.h"
#include "scene/llff.h"

static int is_dir(const char *p) {
    struct stat st;
    return stat(p, &st) == 0 && S_ISDIR(st.st_mode);
}

static int exists_in(const char *dir, const char *name) {
    char p[4200];
    return nrf_path_join(p, sizeof p, dir, name) == NRF_OK && nrf_file_exists(p);
}

nrf_status nrf_detect_format(const char *dir, const char *want, char *out, size_t cap) {
    if (!is_dir(dir)) return nrf_fail(NRF_ERR_IO, "%s: not a folder", dir);
    const char *found[4];
    int n = 0;
    char model[4200];
    /* transforms_train.json in instant-ngp's form (pixel intrinsics, distortion, aabb_scale) is
     * a real capture whatever its name */
    char tt[4200];
    int ngp_train = exists_in(dir, "transforms_train.json") &&
                    nrf_path_join(tt, sizeof tt, dir, "transforms_train.json") == NRF_OK &&
                    nrf_transforms_is_ngp(tt);
    if (exists_in(dir, "transforms_train.json") && !ngp_train) found[n++] = "blender";
    if (exists_in(dir, "transforms.json") || ngp_train) found[n++] = "transforms";
    /* the COLMAP model `nerfc process` keeps in colmap/ beside its transforms.json is that
     * dataset's working copy, not a second dataset (--format colmap still reads it) */
    char kept[4200];
    int beside = exists_in(dir, "transforms.json") &&
                 nrf_path_join(kept, sizeof kept, dir, "colmap/sparse/0") == NRF_OK;
    if (nrf_colmap_find(dir, model, sizeof model) == NRF_OK && !(beside && !strcmp(model, kept)))
        found[n++] = "colmap";
    if (exists_in(dir, "poses_bounds.npy")) found[n++] = "llff";
    if (want && *want && strcmp(want, "auto")) {
        static const char *known[] = {"blender", "transforms", "colmap", "llff"};
        int ok = 0;
        for (int k = 0; k < 4; k++) ok |= !strcmp(want, known[k]);
        if (!ok)
            return nrf_fail(NRF_ERR_ARG,
                            "--format: '%s' is not blender, transforms, colmap or llff", want);
        snprintf(out, cap, "%s", want);
        return NRF_OK;
    }
    if (n == 0)
        return nrf_fail(NRF_ERR_IO,
                        "%s: no dataset found (expected transforms_train.json, transforms.json, a "
                        "COLMAP sparse model or poses_bounds.npy)",
                        dir);
    snprintf(out, cap, "%s", found[0]);
    if (n > 1) {
        char also[128] = "";
        for (int k = 1; k < n; k++) {
            strncat(also, k > 1 ? ", " : "", sizeof also - strlen(also) - 1);
            strncat(also, found[k], sizeof also - strlen(also) - 1);
        }
        nrf_log("%s holds several datasets; using %s (also found: %s; pick with --format)", dir,
                found[0], also);
    }
    return NRF_OK;
}

/* ---- normalisation ---------------------------------------------------------------------- */

static void normalize3(double v[3]) {
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (n > 0) v[0] /= n, v[1] /= n, v[2] /= n;
}

/* Rotation taking unit vector a onto unit vector b (Rodrigues), row-major 3x3. */
static void rotation_between(const double a[3], const double b[3], double R[9]) {
    double v[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
    double c = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    double K[9] = {0, -v[2], v[1], v[2], 0, -v[0], -v[1], v[0], 0};
    for (int i = 0; i < 9; i++) R[i] = (i % 4 == 0) ? 1.0 : 0.0;
    if (c < -1 + 1e-9) { /* opposite: rotate by pi about an axis orthogonal to a */
        double ax[3] = {1, 0, 0};
        if (fabs(a[0]) > 0.9) ax[0] = 0, ax[1] = 1;
        double o[3] = {a[1] * ax[2] - a[2] * ax[1], a[2] * ax[0] - a[0] * ax[2],
                       a[0] * ax[1] - a[1] * ax[0]};
        normalize3(o);
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) R[i * 3 + j] = 2 * o[i] * o[j] - (i == j ? 1 : 0);
        return;
    }
    double KK[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double s = 0;
            for (int k = 0; k < 3; k++) s += K[i * 3 + k] * K[k * 3 + j];
            KK[i * 3 + j] = s;
        }
    double f = 1.0 / (1.0 + c);
    for (int i = 0; i < 9; i++) R[i] += K[i] + KK[i] * f;
}

/* Least-squares point nearest to all optical axes; 0 when ill-conditioned. */
static int focus_point(const nrf_scene_desc *d, double out[3]) {
    double A[9] = {0}, b[3] = {0};
    for (int i = 0; i < d->n; i++) {
        const double *m = d->frames[i].c2w;
        double dir[3] = {-m[2], -m[6], -m[10]}, o[3] = {m[3], m[7], m[11]};
        normalize3(dir);
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) {
                double P = (r == c ? 1.0 : 0.0) - dir[r] * dir[c];
                A[r * 3 + c] += P;
                b[r] += P * o[c];
            }
    }
    double det = A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6]) +
                 A[2] * (A[3] * A[7] - A[4] * A[6]);
    double scale = A[0] + A[4] + A[8];
    if (!(fabs(det) > 1e-6 * scale * scale * scale)) return 0;
    double inv[9] = {
        A[4] * A[8] - A[5] * A[7], A[2] * A[7] - A[1] * A[8], A[1] * A[5] - A[2] * A[4],
        A[5] * A[6] - A[3] * A[8], A[0] * A[8] - A[2] * A[6], A[2] * A[3] - A[0] * A[5],
        A[3] * A[7] - A[4] * A[6], A[1] * A[6] - A[0] * A[7], A[0] * A[4] - A[1] * A[3]};
    for (int r = 0; r < 3; r++)
        out[r] = (inv[r * 3] * b[0] + inv[r * 3 + 1] * b[1] + inv[r * 3 + 2] * b[2]) / det;
    return isfinite(out[0]) && isfinite(out[1]) && isfinite(out[2]);
}

/* The normalising similarity x' = s R (x - c), applied to poses and points. */
static void apply_similarity(nrf_scene_desc *d, const double R[9], const double c[3], double s) {
    for (int i = 0; i < d->n; i++) {
        double *m = d->frames[i].c2w, out[16];
        for (int r = 0; r < 3; r++) {
            for (int k = 0; k < 3; k++)
                out[r * 4 + k] =
                    R[r * 3] * m[k] + R[r * 3 + 1] * m[4 + k] + R[r * 3 + 2] * m[8 + k];
            double p[3] = {m[3] - c[0], m[7] - c[1], m[11] - c[2]};
            out[r * 4 + 3] = s * (R[r * 3] * p[0] + R[r * 3 + 1] * p[1] + R[r * 3 + 2] * p[2]);
        }
        out[12] = out[13] = out[14] = 0, out[15] = 1;
        memcpy(m, out, sizeof out);
        if (d->frames[i].near > 0) d->frames[i].near *= s, d->frames[i].far *= s;
    }
    for (size_t i = 0; i < d->n_points; i++) {
        float *q = d->points + 3 * i;
        double p[3] = {q[0] - c[0], q[1] - c[1], q[2] - c[2]};
        for (int r = 0; r < 3; r++)
            q[r] = (float)(s * (R[r * 3] * p[0] + R[r * 3 + 1] * p[1] + R[r * 3 + 2] * p[2]));
    }
}

/* The similarity x' = M x (row-major 3x4 [s R | t]) applied to poses (rotation R, centre M c),
 * bounds (times s) and points. */
static void apply_xform(nrf_scene_desc *d, const double M[12]) {
    double det = M[0] * (M[5] * M[10] - M[6] * M[9]) - M[1] * (M[4] * M[10] - M[6] * M[8]) +
                 M[2] * (M[4] * M[9] - M[5] * M[8]);
    double s = det > 0 ? cbrt(det) : 1, R[9], c[3], Rt[9];
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < 3; k++) R[r * 3 + k] = M[r * 4 + k] / s, Rt[k * 3 + r] = R[r * 3 + k];
    /* x' = s R (x - c) with c = -R^T t / s */
    for (int r = 0; r < 3; r++)
        c[r] = -(Rt[r * 3] * M[3] + Rt[r * 3 + 1] * M[7] + Rt[r * 3 + 2] * M[11]) / s;
    apply_similarity(d, R, c, s);
}

/* a after b, row-major 3x4 similarities. */
static void compose(const double a[12], const double b[12], double out[12]) {
    double o[12];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 4; j++) {
            double v = j == 3 ? a[i * 4 + 3] : 0.0;
            for (int k = 0; k < 3; k++) v += a[i * 4 + k] * b[k * 4 + j];
            o[i * 4 + j] = v;
        }
    memcpy(out, o, sizeof o);
}

static void invert(const double f[12], double inv[12]) {
    double det = f[0] * (f[5] * f[10] - f[6] * f[9]) - f[1] * (f[4] * f[10] - f[6] * f[8]) +
                 f[2] * (f[4] * f[9] - f[5] * f[8]);
    double s2 = det > 0 ? pow(det, 2.0 / 3.0) : 1;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) inv[i * 4 + j] = f[j * 4 + i] / s2;
    for (int i = 0; i < 3; i++)
        inv[i * 4 + 3] = -(inv[i * 4] * f[3] + inv[i * 4 + 1] * f[7] + inv[i * 4 + 2] * f[11]);
}

/* The parser's own move of the poses (identity when none). */
static void parser_pre(const nrf_scene_desc *d, double pre[12]) {
    for (int i = 0; i < 12; i++) pre[i] = d->has_pre ? d->pre[i] : (i % 5 == 0 ? 1.0 : 0.0);
}

/* Brings the parsed poses into the model's stored frame: back to the file's coordinates, then
 * the stored similarity. ds->xform is the stored frame. */
static nrf_status apply_stored_frame(nrf_scene_desc *d, const float frame[12], nrf_dataset *ds) {
    double pre[12], un[12], F[12], M[12];
    parser_pre(d, pre);
    invert(pre, un);
    for (int i = 0; i < 12; i++) F[i] = frame[i];
    compose(F, un, M);
    apply_xform(d, M);
    memcpy(ds->xform, frame, sizeof ds->xform);
    return NRF_OK;
}

static int cmp_float(const void *a, const void *b) {
    float x = *(const float *)a, y = *(const float *)b;
    return (x > y) - (x < y);
}

static nrf_status normalise(nrf_scene_desc *d, const nrf_load_opts *o, nrf_dataset *ds) {
    double R[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, c[3] = {0, 0, 0}, s = 1;
    const char *center = o->frame ? "none" : o->center ? o->center : "auto";
    if (strcmp(center, "auto") && strcmp(center, "focus") && strcmp(center, "poses") &&
        strcmp(center, "points") && strcmp(center, "none"))
        return nrf_fail(NRF_ERR_ARG, "--center: '%s' is not focus, poses, points or none", center);
    const char *how = "none";
    double up_in[3] = {0, 0, 1};
    if (strcmp(center, "none")) {
        /* orient: the mean camera up vector becomes +z */
        double up[3] = {0, 0, 0};
        for (int i = 0; i < d->n; i++)
            for (int k = 0; k < 3; k++) up[k] += d->frames[i].c2w[k * 4 + 1];
        normalize3(up);
        memcpy(up_in, up, sizeof up);
        double z[3] = {0, 0, 1};
        if (up[0] * up[0] + up[1] * up[1] + up[2] * up[2] > 0.5) rotation_between(up, z, R);
        /* centre */
        int want_points = !strcmp(center, "points") || (!strcmp(center, "auto") && d->n_points > 0);
        if (want_points && d->n_points > 0) {
            /* per-axis median of the sparse points */
            float *tmp = malloc(sizeof(float) * d->n_points);
            if (!tmp) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
            for (int k = 0; k < 3; k++) {
                for (size_t i = 0; i < d->n_points; i++) tmp[i] = d->points[3 * i + k];
                qsort(tmp, d->n_points, sizeof(float), cmp_float);
                c[k] = tmp[d->n_points / 2];
            }
            free(tmp);
            how = "median of the sparse points";
        } else if (d->forward_facing && !strcmp(center, "auto")) {
            /* forward-facing (LLFF): the axes are near-parallel; centre in front of the cameras
             * at the middle of the depth bounds */
            double fwd[3] = {0, 0, 0}, pos[3] = {0, 0, 0}, nb = 0, fb = 0;
            for (int i = 0; i < d->n; i++) {
                const double *m = d->frames[i].c2w;
                for (int k = 0; k < 3; k++) fwd[k] -= m[k * 4 + 2], pos[k] += m[k * 4 + 3] / d->n;
                nb += d->frames[i].near / d->n;
                fb += d->frames[i].far / d->n;
            }
            normalize3(fwd);
            double depth = nb > 0 ? 0.5 * (nb + (fb < 4 * nb ? fb : 4 * nb)) : 1.0;
            for (int k = 0; k < 3; k++) c[k] = pos[k] + depth * fwd[k];
            how = "in front of the forward-facing cameras";
        } else if (strcmp(center, "poses") && focus_point(d, c)) {
            how = "focus of the optical axes";
        } else {
            for (int i = 0; i < d->n; i++)
                for (int k = 0; k < 3; k++) c[k] += d->frames[i].c2w[k * 4 + 3] / d->n;
            how = "mean camera position";
        }
        /* scale: cameras end up at a mean distance of 2.7 inner-box half-sizes from the centre,
         * the framing of the Blender scenes and of instant-ngp's unit cube */
        double dist = 0;
        for (int i = 0; i < d->n; i++) {
            const double *m = d->frames[i].c2w;
            double p[3] = {m[3] - c[0], m[7] - c[1], m[11] - c[2]};
            dist += sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) / d->n;
        }
        s = dist > 1e-9 ? 2.7 / dist : 1.0;
    }
    if (o->frame) {
        NRF_TRY(apply_stored_frame(d, o->frame, ds));
        s = nrf_frame_scale(o->frame);
        for (int k = 0; k < 3; k++) c[k] = 0;
        for (int k = 0; k < 9; k++) R[k] = o->frame[(k / 3) * 4 + k % 3] / s;
    } else {
        if (o->scale > 0) s = o->scale;
        apply_similarity(d, R, c, s);
        /* the frame from the file's coordinates: this similarity after the parser's own */
        double X[12], pre[12];
        for (int r = 0; r < 3; r++) {
            for (int k = 0; k < 3; k++) X[r * 4 + k] = s * R[r * 3 + k];
            X[r * 4 + 3] = -s * (R[r * 3] * c[0] + R[r * 3 + 1] * c[1] + R[r * 3 + 2] * c[2]);
        }
        parser_pre(d, pre);
        compose(X, pre, X);
        for (int i = 0; i < 12; i++) ds->xform[i] = (float)X[i];
    }
    ds->unbounded = !o->bounded;
    double half = 1.0;
    if (o->bounded)
        half = o->aabb_scale > 0 ? o->aabb_scale : d->has_aabb_scale ? d->aabb_scale : 1;
    for (int k = 0; k < 3; k++) ds->aabb[k] = (float)-half, ds->aabb[k + 3] = (float)half;
    ds->near = o->near > 0 ? o->near : 0.05f;
    ds->far = o->far > 0 ? o->far : ds->unbounded ? 200.0f : (float)(2.7 + 2 * 1.7320508 * half);
    if (!(ds->far > ds->near))
        return nrf_fail(NRF_ERR_ARG, "--far (%g) must be greater than --near (%g)", ds->far,
                        ds->near);
    const char *space = ds->unbounded
                            ? "unbounded: contracted outside [-1,1]^3 (--bounded to turn off)"
                            : "bounded";
    if (o->frame)
        nrf_log("scene: the model's stored frame (up (%.3f, %.3f, %.3f) -> +z, scale %.4f); %s",
                R[6], R[7], R[8], s, space);
    else
        nrf_log("scene: centre %s (%.3f, %.3f, %.3f), up (%.3f, %.3f, %.3f) -> +z, scale %.4f; %s",
                how, c[0], c[1], c[2], R[6], R[7], R[8], s, space);
    return NRF_OK;
}

/* ---- images ------------------------------------------------------------------------------- */

/* path with its parent folder "X" replaced by "X_<f>" when that file exists (images_2/...). */
static int downscaled_path(const char *path, int f, char *out, size_t cap) {
    if (f <= 1) return 0;
    const char *sl = strrchr(path, '/');
    if (!sl) return 0;
    size_t dl = (size_t)(sl - path);
    if (snprintf(out, cap, "%.*s_%d%s", (int)dl, path, f, sl) >= (int)cap) return 0;
    return nrf_file_exists(out);
}

typedef struct {
    int src_w, src_h;   /* the file's size */
    int full_w, full_h; /* the size the frame's intrinsics refer to */
    int f, w, h;        /* area-averaging factor and output size */
    char path[4200];
} image_plan;

/* Which file to read and how much to shrink it: an images_N/ copy is used when it exists; a
 * file already smaller than the frame's stated size (by the downscale factor) is taken as is. */
static nrf_status plan_image(const nrf_frame *fr, int down, image_plan *p) {
    char alt[4200];
    int from_alt = downscaled_path(fr->image, down, alt, sizeof alt);
    snprintf(p->path, sizeof p->path, "%s", from_alt ? alt : fr->image);
    NRF_TRY(nrf_image_size(p->path, &p->src_w, &p->src_h));
    int pre = from_alt; /* file already shrunk by `down` */
    if (fr->w > 0 && fr->h > 0) {
        if (fr->w == p->src_w && fr->h == p->src_h)
            pre = 0;
        else if (down > 1 && abs(fr->w / down - p->src_w) <= 1 && abs(fr->h / down - p->src_h) <= 1)
            pre = 1;
        else
            return nrf_fail(NRF_ERR_FORMAT, "%s: image is %dx%d but its camera says %dx%d", p->path,
                            p->src_w, p->src_h, fr->w, fr->h);
        p->full_w = fr->w, p->full_h = fr->h;
    } else {
        p->full_w = pre ? p->src_w * down : p->src_w;
        p->full_h = pre ? p->src_h * down : p->src_h;
    }
    p->f = pre ? 1 : down;
    p->w = p->src_w / p->f;
    p->h = p->src_h / p->f;
    if (p->w < 1 || p->h < 1)
        return nrf_fail(NRF_ERR_ARG, "%s: %dx%d is too small for --downscale %d", p->path, p->src_w,
                        p->src_h, down);
    return NRF_OK;
}

/* Intrinsics of frame fr (stated for full_w x full_h) for an output image of w x h. Area
 * averaging by f keeps continuous pixel coordinates exact under division by f. */
static nrf_status frame_camera(const nrf_frame *fr, const image_plan *p, nrf_camera *c) {
    memset(c, 0, sizeof *c);
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < 4; k++) c->c2w[r * 4 + k] = (float)fr->c2w[r * 4 + k];
    double fw = p->full_w, fh = p->full_h;
    double fx = fr->fx, fy = fr->fy;
    if (!(fx > 0)) fx = 0.5 * fw / tan(0.5 * fr->angle_x);
    if (!(fy > 0)) fy = fr->angle_y > 0 ? 0.5 * fh / tan(0.5 * fr->angle_y) : fx;
    double cx = fr->cx > 0 ? fr->cx : 0.5 * fw, cy = fr->cy > 0 ? fr->cy : 0.5 * fh;
    double scale = (double)p->src_w / fw / p->f; /* full-size pixel -> output pixel */
    c->fx = (float)(fx * scale), c->fy = (float)(fy * scale);
    c->cx = (float)(cx * scale), c->cy = (float)(cy * scale);
    c->w = p->w, c->h = p->h;
    c->model = fr->model;
    for (int k = 0; k < 4; k++) c->k[k] = (float)fr->k[k];
    c->p[0] = (float)fr->p[0], c->p[1] = (float)fr->p[1];
    if (!(c->fx > 0 && c->fy > 0 && isfinite(c->fx) && isfinite(c->fy) && isfinite(c->cx) &&
          isfinite(c->cy)))
        return nrf_fail(NRF_ERR_FORMAT, "%s: bad focal length or principal point", fr->image);
    return NRF_OK;
}

static int cmp_id_index(const void *a, const void *b) {
    const uint32_t *x = a, *y = b;
    return (x[0] > y[0]) - (x[0] < y[0]);
}

/* ds->kp from the tracks of d's sparse points: each point in every selected view that sees it
 * (view j is frame pick[j]). */
static nrf_status sparse_keypoints(nrf_dataset *ds, const nrf_scene_desc *d, const int *pick) {
    if (!d->track_off || !d->track_img || !d->n_points) return NRF_OK;
    uint32_t(*map)[2] = malloc(sizeof *map * (size_t)ds->n);
    ds->kp_off = calloc((size_t)ds->n + 1, sizeof *ds->kp_off);
    if (!map || !ds->kp_off) {
        free(map);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the sparse points");
    }
    for (int j = 0; j < ds->n; j++) map[j][0] = d->frames[pick[j]].src_id, map[j][1] = (uint32_t)j;
    qsort(map, (size_t)ds->n, sizeof *map, cmp_id_index);
    for (int pass = 0; pass < 2; pass++) {
        size_t *fill = pass ? calloc((size_t)ds->n, sizeof *fill) : NULL;
        if (pass && !fill) {
            free(map);
            return nrf_fail(NRF_ERR_NOMEM, "out of memory for the sparse points");
        }
        for (size_t i = 0; i < d->n_points; i++)
            for (uint32_t e = d->track_off[i]; e < d->track_off[i + 1]; e++) {
                uint32_t key[2] = {d->track_img[e], 0};
                const uint32_t *hit = bsearch(key, map, (size_t)ds->n, sizeof *map, cmp_id_index);
                if (!hit || !key[0]) continue;
                int j = (int)hit[1];
                float px, py;
                const float *p = d->points + 3 * i;
                if (!nrf_camera_project(&ds->cams[j], p, &px, &py)) continue;
                if (!pass) {
                    ds->kp_off[j + 1]++;
                    continue;
                }
                float *k = ds->kp + 3 * (ds->kp_off[j] + fill[j]++);
                const float *m = ds->cams[j].c2w;
                float dx = p[0] - m[3], dy = p[1] - m[7], dz = p[2] - m[11];
                k[0] = px, k[1] = py, k[2] = sqrtf(dx * dx + dy * dy + dz * dz);
            }
        if (!pass) {
            for (int j = 0; j < ds->n; j++) ds->kp_off[j + 1] += ds->kp_off[j];
            if (!ds->kp_off[ds->n]) break;
            ds->kp = malloc(sizeof(float) * 3 * ds->kp_off[ds->n]);
            if (!ds->kp) {
                free(map);
                return nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu sparse points",
                                ds->kp_off[ds->n]);
            }
        }
        free(fill);
    }
    free(map);
    if (!ds->kp) {
        free(ds->kp_off);
        ds->kp_off = NULL;
    }
    return NRF_OK;
}

static int in_split(const nrf_frame *fr, int idx, const char *split, int every) {
    int want = !strcmp(split, "train")  ? NRF_SPLIT_TRAIN
               : !strcmp(split, "val")  ? NRF_SPLIT_VAL
               : !strcmp(split, "test") ? NRF_SPLIT_TEST
                                        : -2;
    if (!strcmp(split, "all")) return 1;
    if (fr->split != NRF_SPLIT_ANY) return fr->split == want;
    int held = every > 0 && idx % every == 0;
    return want == NRF_SPLIT_TRAIN ? !held : held;
}

/* down: the area-averaging factor still to apply (1 when the parser already picked the
 * images_<N>/ copies of o->downscale and sized the frames for them). */
static nrf_status load_desc(nrf_dataset *ds, nrf_scene_desc *d, const nrf_load_opts *o, int down) {
    int ndc = d->forward_facing && o->ndc != 0;
    if (ndc && !o->frame && o->center && strcmp(o->center, "auto"))
        return nrf_fail(NRF_ERR_ARG,
                        "--center %s: NDC rays keep LLFF's own centring on the mean camera; "
                        "pass --no-ndc to centre a forward-facing capture yourself",
                        o->center);
    if (ndc) {
        /* LLFF already recentred the poses (mean camera looks down -z) and scaled the scene so
         * the nearest bound is at 1/0.75: NDC with the near plane at 1 covers it */
        if (o->frame) {
            NRF_TRY(apply_stored_frame(d, o->frame, ds));
        } else {
            double pre[12];
            parser_pre(d, pre);
            for (int i = 0; i < 12; i++) ds->xform[i] = (float)pre[i];
        }
        ds->ndc = 1;
        ds->unbounded = 0;
        for (int k = 0; k < 3; k++) ds->aabb[k] = -1.0f, ds->aabb[k + 3] = 1.0f;
        ds->aabb[0] = ds->aabb[1] = -1.5f, ds->aabb[3] = ds->aabb[4] = 1.5f;
        ds->near = 1e-4f;
        ds->far = 8.0f;
        nrf_log("scene: forward-facing, NDC rays (near plane 1; --no-ndc to turn off)");
    } else {
        NRF_TRY(normalise(d, o, ds));
    }
    const char *split = o->split ? o->split : "train";
    if (strcmp(split, "train") && strcmp(split, "val") && strcmp(split, "test") &&
        strcmp(split, "all"))
        return nrf_fail(NRF_ERR_ARG, "--split: '%s' is not train, val, test or all", split);
    int any_given = 0;
    for (int i = 0; i < d->n; i++) any_given |= d->frames[i].split != NRF_SPLIT_ANY;
    int every = o->holdout_every;
    int *pick = malloc(sizeof(int) * (size_t)d->n);
    if (!pick) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    int n = 0;
    for (int i = 0; i < d->n; i++)
        if (in_split(&d->frames[i], i, split, every)) pick[n++] = i;
    if (o->limit > 0 && n > o->limit) n = o->limit;
    if (n == 0) {
        free(pick);
        return nrf_fail(NRF_ERR_ARG, "no %s views (%d frames%s)", split, d->n,
                        any_given ? "" : ", every Nth held out by --holdout-every");
    }
    image_plan *plan = calloc((size_t)n, sizeof *plan);
    ds->cams = calloc((size_t)n, sizeof *ds->cams);
    ds->offset = calloc((size_t)n, sizeof *ds->offset);
    if (!plan || !ds->cams || !ds->offset) {
        free(pick);
        free(plan);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    }
    ds->n = n;
    nrf_status st = NRF_OK;
    char err[1024] = "";
    int err_idx = n;
    double t0 = nrf_now();
    /* pass 1: image headers (sizes) */
#pragma omp parallel for schedule(dynamic)
    for (int j = 0; j < n; j++) {
        nrf_status s = plan_image(&d->frames[pick[j]], down, &plan[j]);
        if (s != NRF_OK) {
#pragma omp critical(nrf_load_err)
            if (j < err_idx) err_idx = j, st = s, snprintf(err, sizeof err, "%s", nrf_last_error());
        }
    }
    size_t total = 0;
    int any_mask = 0;
    /* each view's extras, its mask included (views without: all NULL) */
    nrf_frame_extras *ex = calloc((size_t)n, sizeof *ex);
    if (!ex) st = nrf_fail(NRF_ERR_NOMEM, "out of memory");
    for (int j = 0; j < n && st == NRF_OK; j++) {
        ds->offset[j] = total * 4;
        size_t px = (size_t)plan[j].w * plan[j].h;
        if (total + px > ((size_t)1 << 33)) {
            st = nrf_fail(NRF_ERR_LIMIT,
                          "%s: the images hold more than 2^33 pixels in all (try --downscale)",
                          plan[j].path);
            break;
        }
        total += px;
        ex[j] = d->frames[pick[j]].ex;
        ex[j].mask = d->frames[pick[j]].mask;
        any_mask |= nrf_extras_any(&ex[j]);
    }
    char what[4300];
    snprintf(what, sizeof what, "%s: the %d images (%zu pixels)", n ? plan[0].path : "dataset", n,
             total);
    if (st == NRF_OK) st = nrf_check_ram(total * (any_mask ? 16 : 4), what);
    if (st == NRF_OK) {
        ds->pixels = malloc(total * 4);
        ds->n_pixels = total;
        if (!ds->pixels)
            st = nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu pixels", total);
        else
            st = nrf_extras_alloc(ds, ex, n, sizeof *ex);
    }
    double per_unit = nrf_xform_scale(ds->xform);
    ds->depth_scale = (float)per_unit;
    /* errors of this serial part are in this thread's message; the parallel passes keep the
     * first frame's in err */
    if (st != NRF_OK && !err[0]) snprintf(err, sizeof err, "%s", nrf_last_error());
    int any_alpha = 0;
    if (st == NRF_OK) {
#pragma omp parallel for schedule(dynamic) reduction(| : any_alpha)
        for (int j = 0; j < n; j++) {
            const nrf_frame *fr = &d->frames[pick[j]];
            image_plan *p = &plan[j];
            nrf_image img;
            nrf_status s = nrf_image_read(&img, p->path, 4);
            if (s == NRF_OK && (img.w != p->src_w || img.h != p->src_h)) {
                s = nrf_fail(NRF_ERR_FORMAT, "%s: image changed size while loading", p->path);
                nrf_image_free(&img);
            }
            if (s == NRF_OK) {
                for (size_t q = 0; q < (size_t)img.w * img.h; q++)
                    if (img.data[q * 4 + 3] != 255) {
                        any_alpha = 1;
                        break;
                    }
                nrf_premultiply_area(ds->pixels + ds->offset[j], &img, p->f, p->w, p->h);
                nrf_image_free(&img);
            }
            if (s == NRF_OK) s = frame_camera(fr, p, &ds->cams[j]);
            if (s == NRF_OK) s = nrf_extras_load_view(ds, j, &ex[j], per_unit);
            if (s != NRF_OK) {
#pragma omp critical(nrf_load_err)
                if (j < err_idx)
                    err_idx = j, st = s, snprintf(err, sizeof err, "%s", nrf_last_error());
            }
        }
    }
    for (int j = 0; j < n && st == NRF_OK; j++)
        if (nrf_dataset_set_name(ds, j, d->frames[pick[j]].image) != NRF_OK)
            st = NRF_ERR_NOMEM, snprintf(err, sizeof err, "%s", nrf_last_error());
    if (st == NRF_OK && !strcmp(split, "train") && sparse_keypoints(ds, d, pick) != NRF_OK)
        st = NRF_ERR_NOMEM, snprintf(err, sizeof err, "%s", nrf_last_error());
    free(pick);
    free(plan);
    free(ex);
    if (st != NRF_OK) return nrf_fail(st, "%s", err);
    ds->n_pixels = total;
    ds->has_alpha = any_alpha;
    if (ds->ndc) {
        ds->ndc_whf[0] = (float)ds->cams[0].w;
        ds->ndc_whf[1] = (float)ds->cams[0].h;
        ds->ndc_whf[2] = ds->cams[0].fx;
    }
    double el = nrf_now() - t0;
    nrf_log("%s: %d %s views of %dx%d in %.1fs (%.0f images/s)%s%s", d->format, n, split,
            ds->cams[0].w, ds->cams[0].h, el, el > 0 ? n / el : 0.0, ds->mask ? ", with masks" : "",
            ds->depth ? ", with depth" : "");
    return NRF_OK;
}

nrf_status nrf_dataset_load(nrf_dataset *ds, const char *dir, const nrf_load_opts *o) {
    memset(ds, 0, sizeof *ds);
    char fmt[16];
    NRF_TRY(nrf_detect_format(dir, o->format, fmt, sizeof fmt));
    if (o->downscale < 1 || o->downscale > 64)
        return nrf_fail(NRF_ERR_ARG, "--downscale must be between 1 and 64 (got %d)", o->downscale);
    if (!strcmp(fmt, "blender")) {
        NRF_TRY(nrf_dataset_load_blender(ds, dir, o));
        /* Blender scenes are used as they are; a stored frame (of a model trained on them:
         * the identity) still applies */
        nrf_frame_identity(ds->xform);
        if (o->frame) {
            for (int k = 0; k < ds->n; k++) nrf_frame_pose(o->frame, ds->cams[k].c2w);
            memcpy(ds->xform, o->frame, sizeof ds->xform);
        }
        return NRF_OK;
    }
    nrf_scene_desc d;
    nrf_status s;
    int pre_scaled = 0; /* > 1: the parser read images_<N>/ for --downscale N */
    if (!strcmp(fmt, "transforms")) {
        s = nrf_transforms_load(&d, dir);
    } else if (!strcmp(fmt, "colmap")) {
        char model[4200], images[4200];
        s = nrf_colmap_find(dir, model, sizeof model);
        if (s == NRF_OK) s = nrf_path_join(images, sizeof images, dir, "images");
        if (s == NRF_OK) s = nrf_colmap_load(&d, model, images);
    } else {
        /* full-size intrinsics; the image stage picks images_N/ copies or shrinks. A capture
         * that holds only images_N/ (no images/, as many shared copies of the LLFF scenes) is
         * read from it, the full size coming from poses_bounds.npy's hwf. */
        char full[4200];
        s = nrf_path_join(full, sizeof full, dir, "images");
        if (s == NRF_OK && o->downscale > 1 && !is_dir(full)) pre_scaled = o->downscale;
        if (s == NRF_OK) s = nrf_llff_load(&d, dir, pre_scaled > 1 ? pre_scaled : 1);
    }
    if (s != NRF_OK) return s;
    if (d.n_missing > 0)
        nrf_log("warning: %s: %d frames skipped because their image file is missing", dir,
                d.n_missing);
    s = load_desc(ds, &d, o, pre_scaled > 1 ? 1 : o->downscale);
    nrf_scene_desc_free(&d);
    if (s != NRF_OK) nrf_dataset_free(ds);
    snprintf(ds->name, sizeof ds->name, "%s", o->split ? o->split : "train");
    return s;
}
