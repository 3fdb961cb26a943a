#include "model/paths.h"

#include "core/fs.h"
#include "scene/dataset.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define NRF_PATH_MAX_ENTRIES 1000000

static void set_intrinsics(nrf_camera *cam, const nrf_camera *intr) {
    cam->w = intr->w;
    cam->h = intr->h;
    cam->fx = intr->fx;
    cam->fy = intr->fy;
    cam->cx = intr->cx;
    cam->cy = intr->cy;
    cam->model = 0;
    cam->k[0] = cam->k[1] = cam->k[2] = cam->k[3] = cam->p[0] = cam->p[1] = 0;
}

static double norm3(const double v[3]) {
    return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
}

static void cross3(const double a[3], const double b[3], double o[3]) {
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2],
           z = a[0] * b[1] - a[1] * b[0];
    o[0] = x, o[1] = y, o[2] = z;
}

static double dot3(const double a[3], const double b[3]) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* A unit vector perpendicular to unit z: the world axis least aligned with z, orthogonalised. */
static void any_perpendicular(const double z[3], double x[3]) {
    int a = 0;
    for (int i = 1; i < 3; i++)
        if (fabs(z[i]) < fabs(z[a])) a = i;
    double e[3] = {0, 0, 0};
    e[a] = 1;
    double d = dot3(e, z);
    for (int i = 0; i < 3; i++) x[i] = e[i] - d * z[i];
    double n = norm3(x);
    for (int i = 0; i < 3; i++) x[i] /= n;
}

/* Rigid frame from a back axis z (not necessarily unit) and an up hint: x = up x z, y = z x x.
 * When up is (nearly) parallel to z, x is any perpendicular. Writes the 3x4 c2w with centre c. */
static void frame_from(const double zin[3], const double up[3], const double c[3], float c2w[12]) {
    double z[3] = {zin[0], zin[1], zin[2]}, x[3], y[3];
    double n = norm3(z);
    if (!(n > 0)) z[0] = 0, z[1] = 0, z[2] = 1, n = 1;
    for (int i = 0; i < 3; i++) z[i] /= n;
    cross3(up, z, x);
    n = norm3(x);
    if (n > 1e-6 * (norm3(up) > 0 ? norm3(up) : 1) && n > 0) {
        for (int i = 0; i < 3; i++) x[i] /= n;
    } else {
        any_perpendicular(z, x);
    }
    cross3(z, x, y);
    for (int r = 0; r < 3; r++) {
        c2w[r * 4 + 0] = (float)x[r];
        c2w[r * 4 + 1] = (float)y[r];
        c2w[r * 4 + 2] = (float)z[r];
        c2w[r * 4 + 3] = (float)c[r];
    }
}

void nrf_path_orbit(int k, int n, float radius, float elevation, const nrf_camera *intr,
                    nrf_camera *cam) {
    float az = 2.0f * (float)M_PI * (float)k / (float)(n > 0 ? n : 1);
    float eye[3] = {radius * cosf(elevation) * cosf(az), radius * cosf(elevation) * sinf(az),
                    radius * sinf(elevation)};
    float target[3] = {0, 0, 0}, up[3] = {0, 0, 1};
    if (fabsf(cosf(elevation)) > 1e-5f) {
        nrf_camera_look_at(cam, eye, target, up);
    } else {
        /* straight above or below: keep the image's up towards the azimuth direction */
        double z[3] = {eye[0], eye[1], eye[2]}, u[3] = {cos(az), sin(az), 0},
               c[3] = {eye[0], eye[1], eye[2]};
        if (elevation > 0) u[0] = -u[0], u[1] = -u[1];
        frame_from(z, u, c, cam->c2w);
    }
    set_intrinsics(cam, intr);
}

void nrf_path_mean_pose(const nrf_camera *cams, int n, float c2w[12]) {
    double c[3] = {0, 0, 0}, z[3] = {0, 0, 0}, up[3] = {0, 0, 0};
    for (int k = 0; k < n; k++) {
        const float *m = cams[k].c2w;
        for (int r = 0; r < 3; r++) {
            c[r] += m[r * 4 + 3] / n;
            z[r] += m[r * 4 + 2];
            up[r] += m[r * 4 + 1];
        }
    }
    if (!(norm3(z) > 1e-6 * n) && n > 0) /* cameras looking every way: use the first one's */
        for (int r = 0; r < 3; r++) z[r] = cams[0].c2w[r * 4 + 2];
    double zu[3] = {z[0], z[1], z[2]}, x[3];
    double nz = norm3(zu);
    for (int i = 0; i < 3; i++) zu[i] /= nz > 0 ? nz : 1;
    cross3(up, zu, x);
    if (!(norm3(x) > 1e-6 * n) && n > 0) {
        /* up parallel to the mean axis (cameras all around looking inwards from above): take the
         * first camera's y axis as the hint */
        for (int r = 0; r < 3; r++) up[r] = cams[0].c2w[r * 4 + 1];
    }
    frame_from(z, up, c, c2w);
}

/* Solves the symmetric 3x3 system a x = b by Cramer's rule; returns 0 when singular. */
static int solve3(const double a[9], const double b[3], double x[3]) {
    double det = a[0] * (a[4] * a[8] - a[5] * a[7]) - a[1] * (a[3] * a[8] - a[5] * a[6]) +
                 a[2] * (a[3] * a[7] - a[4] * a[6]);
    if (!(fabs(det) > 1e-300)) return 0;
    for (int c = 0; c < 3; c++) {
        double m[9];
        memcpy(m, a, sizeof m);
        for (int r = 0; r < 3; r++) m[r * 3 + c] = b[r];
        x[c] = (m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) +
                m[2] * (m[3] * m[7] - m[4] * m[6])) /
               det;
    }
    return 1;
}

void nrf_path_focus(const nrf_camera *cams, int n, float p[3]) {
    /* sum_k (I - d_k d_k^T) (p - c_k) = 0, plus lambda p = 0 (lambda small) */
    double a[9] = {0}, b[3] = {0}, x[3] = {0, 0, 0};
    for (int k = 0; k < n; k++) {
        const float *m = cams[k].c2w;
        double d[3] = {m[2], m[6], m[10]}, c[3] = {m[3], m[7], m[11]};
        double nd = norm3(d);
        if (!(nd > 0)) continue;
        for (int i = 0; i < 3; i++) d[i] /= nd;
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                double pij = (i == j ? 1.0 : 0.0) - d[i] * d[j];
                a[i * 3 + j] += pij;
                b[i] += pij * c[j];
            }
    }
    double lambda = 1e-4 * (n > 0 ? n : 1);
    a[0] += lambda, a[4] += lambda, a[8] += lambda;
    if (!solve3(a, b, x)) x[0] = x[1] = x[2] = 0;
    for (int i = 0; i < 3; i++) p[i] = (float)x[i];
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y ? 1 : 0;
}

/* numpy.percentile with linear interpolation; sorts v. */
static double percentile(double *v, int n, double q) {
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    double pos = q / 100.0 * (n - 1);
    int lo = (int)floor(pos);
    if (lo >= n - 1) return v[n - 1];
    double f = pos - lo;
    return v[lo] * (1 - f) + v[lo + 1] * f;
}

/* The spiral of render_path_spiral around pose c2w (3x4) with radii rads, looking at focus with
 * up_hint as the up direction (LLFF: the normalised sum of the cameras' y axes). */
static void spiral(const float c2w[12], const double up_hint[3], const double rads[3],
                   const double focus[3], int n, float rotations, const nrf_camera *intr,
                   nrf_camera *out) {
    const double zrate = 0.5;
    double up[3] = {up_hint[0], up_hint[1], up_hint[2]};
    if (!(norm3(up) > 1e-9)) up[0] = c2w[1], up[1] = c2w[5], up[2] = c2w[9];
    for (int i = 0; i < n; i++) {
        double th = 2.0 * M_PI * rotations * i / n;
        double l[3] = {cos(th) * rads[0], -sin(th) * rads[1], -sin(th * zrate) * rads[2]};
        double c[3], z[3];
        for (int r = 0; r < 3; r++) {
            c[r] = c2w[r * 4 + 3] + c2w[r * 4 + 0] * l[0] + c2w[r * 4 + 1] * l[1] +
                   c2w[r * 4 + 2] * l[2];
            z[r] = c[r] - focus[r];
        }
        frame_from(z, up, c, out[i].c2w);
        set_intrinsics(&out[i], intr);
    }
}

nrf_status nrf_path_spiral(const nrf_camera *train, int n_train, int n, float rotations,
                           const nrf_camera *intr, nrf_camera *out) {
    if (n_train < 1) return nrf_fail(NRF_ERR_ARG, "a spiral needs at least one training camera");
    if (n < 1) return nrf_fail(NRF_ERR_ARG, "a spiral needs at least one frame");
    float mp[12], fp[3];
    nrf_path_mean_pose(train, n_train, mp);
    nrf_path_focus(train, n_train, fp);
    double *off = malloc(sizeof(double) * 3 * (size_t)n_train);
    if (!off) return nrf_fail(NRF_ERR_NOMEM, "out of memory for a spiral");
    for (int k = 0; k < n_train; k++) {
        const float *m = train[k].c2w;
        double d[3] = {m[3] - mp[3], m[7] - mp[7], m[11] - mp[11]};
        for (int a = 0; a < 3; a++) /* offset in the mean pose's frame: R^T d */
            off[a * n_train + k] = fabs(mp[0 + a] * d[0] + mp[4 + a] * d[1] + mp[8 + a] * d[2]);
    }
    double rads[3];
    for (int a = 0; a < 3; a++) rads[a] = percentile(off + (size_t)a * n_train, n_train, 90.0);
    free(off);
    double c[3] = {mp[3], mp[7], mp[11]}, z[3] = {mp[2], mp[6], mp[10]};
    double focus[3] = {fp[0], fp[1], fp[2]};
    double ahead[3] = {c[0] - focus[0], c[1] - focus[1], c[2] - focus[2]};
    if (!(dot3(ahead, z) > 1e-3 * (norm3(ahead) + 1e-9))) {
        /* the focus is behind the mean camera: look along its axis at the origin's distance */
        double dist = norm3(c) > 1e-3 ? norm3(c) : 1.0;
        for (int r = 0; r < 3; r++) focus[r] = c[r] - z[r] * dist;
    }
    double up[3] = {0, 0, 0};
    for (int k = 0; k < n_train; k++)
        for (int r = 0; r < 3; r++) up[r] += train[k].c2w[r * 4 + 1];
    double nu = norm3(up);
    for (int r = 0; r < 3; r++) up[r] = nu > 1e-6 * n_train ? up[r] / nu : 0;
    spiral(mp, up, rads, focus, n, rotations, intr, out);
    return NRF_OK;
}

void nrf_path_spiral_from_stats(float radius, float elevation, int n, float rotations,
                                const nrf_camera *intr, nrf_camera *out) {
    nrf_camera mean;
    nrf_path_orbit(0, 1, radius, elevation, intr, &mean);
    double rads[3] = {0.15 * radius, 0.15 * radius, 0.05 * radius}, focus[3] = {0, 0, 0};
    double up[3] = {0, 0, 1};
    spiral(mean.c2w, up, rads, focus, n, rotations, intr, out);
}

void nrf_quat_from_matrix(const double r[9], double q[4]) {
    double tr = r[0] + r[4] + r[8];
    if (tr > 0) {
        double s = sqrt(tr + 1.0) * 2;
        q[0] = 0.25 * s;
        q[1] = (r[7] - r[5]) / s;
        q[2] = (r[2] - r[6]) / s;
        q[3] = (r[3] - r[1]) / s;
    } else if (r[0] > r[4] && r[0] > r[8]) {
        double s = sqrt(1.0 + r[0] - r[4] - r[8]) * 2;
        q[0] = (r[7] - r[5]) / s;
        q[1] = 0.25 * s;
        q[2] = (r[1] + r[3]) / s;
        q[3] = (r[2] + r[6]) / s;
    } else if (r[4] > r[8]) {
        double s = sqrt(1.0 + r[4] - r[0] - r[8]) * 2;
        q[0] = (r[2] - r[6]) / s;
        q[1] = (r[1] + r[3]) / s;
        q[2] = 0.25 * s;
        q[3] = (r[5] + r[7]) / s;
    } else {
        double s = sqrt(1.0 + r[8] - r[0] - r[4]) * 2;
        q[0] = (r[3] - r[1]) / s;
        q[1] = (r[2] + r[6]) / s;
        q[2] = (r[5] + r[7]) / s;
        q[3] = 0.25 * s;
    }
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int i = 0; i < 4; i++) q[i] /= n;
    if (q[0] < 0)
        for (int i = 0; i < 4; i++) q[i] = -q[i];
}

void nrf_quat_to_matrix(const double q[4], double r[9]) {
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double n = sqrt(w * w + x * x + y * y + z * z);
    w /= n, x /= n, y /= n, z /= n;
    r[0] = 1 - 2 * (y * y + z * z), r[1] = 2 * (x * y - w * z), r[2] = 2 * (x * z + w * y);
    r[3] = 2 * (x * y + w * z), r[4] = 1 - 2 * (x * x + z * z), r[5] = 2 * (y * z - w * x);
    r[6] = 2 * (x * z - w * y), r[7] = 2 * (y * z + w * x), r[8] = 1 - 2 * (x * x + y * y);
}

void nrf_quat_slerp(const double a[4], const double b[4], double t, double out[4]) {
    double bb[4] = {b[0], b[1], b[2], b[3]};
    double d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
    if (d < 0) {
        d = -d;
        for (int i = 0; i < 4; i++) bb[i] = -bb[i];
    }
    double wa, wb;
    if (d > 0.9995) { /* nearly equal: linear, normalised below */
        wa = 1 - t, wb = t;
    } else {
        double th = acos(d), s = sin(th);
        wa = sin((1 - t) * th) / s, wb = sin(t * th) / s;
    }
    double n = 0;
    for (int i = 0; i < 4; i++) out[i] = wa * a[i] + wb * bb[i], n += out[i] * out[i];
    n = sqrt(n);
    for (int i = 0; i < 4; i++) out[i] /= n;
}

static void rot_of(const nrf_camera *c, double r[9]) {
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) r[i * 3 + j] = c->c2w[i * 4 + j];
}

/* Centripetal Catmull-Rom (Barry-Goldman) between p1 and p2 at u in [0,1]. */
static void catmull_rom(const double p0[3], const double p1[3], const double p2[3],
                        const double p3[3], double u, double out[3]) {
    double d01[3], d12[3], d23[3];
    for (int i = 0; i < 3; i++)
        d01[i] = p1[i] - p0[i], d12[i] = p2[i] - p1[i], d23[i] = p3[i] - p2[i];
    double l12 = norm3(d12);
    if (!(l12 > 1e-12)) {
        memcpy(out, p1, sizeof(double) * 3);
        return;
    }
    double e = 1e-6 * sqrt(l12);
    double t0 = 0, t1 = t0 + fmax(sqrt(norm3(d01)), e), t2 = t1 + sqrt(l12),
           t3 = t2 + fmax(sqrt(norm3(d23)), e);
    double t = t1 + u * (t2 - t1);
    for (int i = 0; i < 3; i++) {
        double a1 = ((t1 - t) * p0[i] + (t - t0) * p1[i]) / (t1 - t0);
        double a2 = ((t2 - t) * p1[i] + (t - t1) * p2[i]) / (t2 - t1);
        double a3 = ((t3 - t) * p2[i] + (t - t2) * p3[i]) / (t3 - t2);
        double b1 = ((t2 - t) * a1 + (t - t0) * a2) / (t2 - t0);
        double b2 = ((t3 - t) * a2 + (t - t1) * a3) / (t3 - t1);
        out[i] = ((t2 - t) * b1 + (t - t1) * b2) / (t2 - t1);
    }
}

nrf_status nrf_path_interpolate(const nrf_camera *keys, int n_keys, int n, nrf_camera *out) {
    if (n_keys < 1) return nrf_fail(NRF_ERR_ARG, "an interpolated path needs a camera");
    if (n < 1) return nrf_fail(NRF_ERR_ARG, "an interpolated path needs at least one frame");
    for (int i = 0; i < n; i++) {
        double s = n > 1 ? (double)i * (n_keys - 1) / (n - 1) : 0.0;
        int j = (int)floor(s);
        if (j > n_keys - 2) j = n_keys - 2;
        if (j < 0) j = 0;
        double u = n_keys > 1 ? s - j : 0.0;
        if (u < 0) u = 0;
        if (u > 1) u = 1;
        int j1 = n_keys > 1 ? j + 1 : j;
        const nrf_camera *a = &keys[j], *b = &keys[j1];
        double p[4][3];
        for (int r = 0; r < 3; r++) {
            p[1][r] = a->c2w[r * 4 + 3];
            p[2][r] = b->c2w[r * 4 + 3];
            p[0][r] = j > 0 ? keys[j - 1].c2w[r * 4 + 3] : 2 * p[1][r] - p[2][r];
            p[3][r] = j1 + 1 < n_keys ? keys[j1 + 1].c2w[r * 4 + 3] : 2 * p[2][r] - p[1][r];
        }
        double c[3], ra[9], rb[9], qa[4], qb[4], q[4], rr[9];
        if (u == 0.0)
            memcpy(c, p[1], sizeof c);
        else if (u == 1.0)
            memcpy(c, p[2], sizeof c);
        else
            catmull_rom(p[0], p[1], p[2], p[3], u, c);
        rot_of(a, ra);
        rot_of(b, rb);
        nrf_quat_from_matrix(ra, qa);
        nrf_quat_from_matrix(rb, qb);
        nrf_quat_slerp(qa, qb, u, q);
        nrf_quat_to_matrix(q, rr);
        nrf_camera *o = &out[i];
        for (int r = 0; r < 3; r++) {
            for (int cc = 0; cc < 3; cc++) o->c2w[r * 4 + cc] = (float)rr[r * 3 + cc];
            o->c2w[r * 4 + 3] = (float)c[r];
        }
        nrf_camera in = keys[0];
        in.fx = (float)((1 - u) * a->fx + u * b->fx);
        in.fy = (float)((1 - u) * a->fy + u * b->fy);
        in.cx = (float)((1 - u) * a->cx + u * b->cx);
        in.cy = (float)((1 - u) * a->cy + u * b->cy);
        set_intrinsics(o, &in);
    }
    return NRF_OK;
}

void nrf_camera_resize(nrf_camera *cam, int w, int h) {
    if (w <= 0 && h <= 0) return;
    if (w <= 0) w = (int)lround((double)h * cam->w / cam->h);
    if (h <= 0) h = (int)lround((double)w * cam->h / cam->w);
    if (w < 1) w = 1;
    if (h < 1) h = 1;
    cam->fx *= (float)w / cam->w;
    cam->cx *= (float)w / cam->w;
    cam->fy *= (float)h / cam->h;
    cam->cy *= (float)h / cam->h;
    cam->w = w;
    cam->h = h;
}

void nrf_camera_path_free(nrf_camera_path *p) {
    free(p->cams);
    memset(p, 0, sizeof *p);
}

/* camera_to_world: 16 or 12 numbers row-major, or 4 (or 3) rows of 4 numbers. */
static int read_matrix(const cJSON *v, double m[16]) {
    static const double last[4] = {0, 0, 0, 1};
    int n = cJSON_GetArraySize(v);
    if (!cJSON_IsArray(v) || n < 1) return 0;
    const cJSON *first = cJSON_GetArrayItem(v, 0);
    if (cJSON_IsNumber(first)) {
        if (n != 16 && n != 12) return 0;
        for (int i = 0; i < n; i++) {
            const cJSON *e = cJSON_GetArrayItem(v, i);
            if (!cJSON_IsNumber(e)) return 0;
            m[i] = e->valuedouble;
        }
    } else {
        if (n != 4 && n != 3) return 0;
        for (int r = 0; r < n; r++) {
            const cJSON *row = cJSON_GetArrayItem(v, r);
            if (!cJSON_IsArray(row) || cJSON_GetArraySize(row) != 4) return 0;
            for (int c = 0; c < 4; c++) {
                const cJSON *e = cJSON_GetArrayItem(row, c);
                if (!cJSON_IsNumber(e)) return 0;
                m[r * 4 + c] = e->valuedouble;
            }
        }
        n *= 4;
    }
    if (n == 12) memcpy(m + 12, last, sizeof last);
    return 1;
}

static int get_number(const cJSON *o, const char *key, double *out) {
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(o, key);
    if (!v) return 0;
    if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble)) return -1;
    *out = v->valuedouble;
    return 1;
}

static nrf_status parse_path(const char *path, const cJSON *root, int def_w, int def_h,
                             nrf_camera_path *out) {
    if (!cJSON_IsObject(root))
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: not a JSON object (expected a nerfstudio "
                        "camera_path.json)",
                        path);
    const cJSON *ct = cJSON_GetObjectItemCaseSensitive(root, "camera_type");
    if (ct && !(cJSON_IsString(ct) && !strcmp(ct->valuestring, "perspective")))
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: \"camera_type\" must be \"perspective\" (the only "
                        "kind supported)",
                        path);
    const cJSON *arr = cJSON_GetObjectItemCaseSensitive(root, "camera_path");
    if (!cJSON_IsArray(arr))
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: no \"camera_path\" array (expected a nerfstudio "
                        "camera_path.json)",
                        path);
    int n = cJSON_GetArraySize(arr);
    if (n < 1) return nrf_fail(NRF_ERR_FORMAT, "%s: \"camera_path\" is empty", path);
    if (n > NRF_PATH_MAX_ENTRIES)
        return nrf_fail(NRF_ERR_LIMIT, "%s: %d camera_path entries, limit is %d", path, n,
                        NRF_PATH_MAX_ENTRIES);
    double rw = 0, rh = 0, fps = 0, secs = 0;
    static const char *keys[4] = {"render_width", "render_height", "fps", "seconds"};
    double *vals[4] = {&rw, &rh, &fps, &secs};
    for (int i = 0; i < 4; i++) {
        int g = get_number(root, keys[i], vals[i]);
        if (g < 0 || (g > 0 && *vals[i] <= 0) ||
            (g > 0 && i < 2 && (*vals[i] != floor(*vals[i]) || *vals[i] > NRF_PATH_MAX_ENTRIES)))
            return nrf_fail(NRF_ERR_FORMAT, "%s: \"%s\" must be a positive %s", path, keys[i],
                            i < 2 ? "integer" : "number");
    }
    if ((rw > 16384 || rh > 16384))
        return nrf_fail(NRF_ERR_LIMIT, "%s: render size %gx%g exceeds 16384", path, rw, rh);
    double aspect0 = 0;
    const cJSON *e0 = cJSON_GetArrayItem(arr, 0);
    if (cJSON_IsObject(e0) && get_number(e0, "aspect", &aspect0) <= 0) aspect0 = 0;
    int w = (int)rw, h = (int)rh;
    if (w <= 0 && h <= 0)
        w = def_w, h = def_h;
    else if (w <= 0)
        w = aspect0 > 0 ? (int)lround(h * aspect0) : h;
    else if (h <= 0)
        h = aspect0 > 0 ? (int)lround(w / aspect0) : w;
    if (w < 1 || h < 1 || w > 16384 || h > 16384)
        return nrf_fail(NRF_ERR_LIMIT, "%s: render size %dx%d outside 1..16384", path, w, h);
    nrf_camera *cams = calloc((size_t)n, sizeof *cams);
    if (!cams) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory for %d cameras", path, n);
    for (int k = 0; k < n; k++) {
        const cJSON *e = cJSON_GetArrayItem(arr, k);
        double m[16], fov = 0, aspect = 0;
        nrf_status st = NRF_OK;
        if (!cJSON_IsObject(e))
            st = nrf_fail(NRF_ERR_FORMAT, "%s: camera_path[%d] is not an object", path, k);
        else if (!read_matrix(cJSON_GetObjectItemCaseSensitive(e, "camera_to_world"), m))
            st = nrf_fail(NRF_ERR_FORMAT,
                          "%s: camera_path[%d]: \"camera_to_world\" must be 16 numbers (row-major "
                          "4x4) or a nested 4x4 array",
                          path, k);
        else if (get_number(e, "fov", &fov) <= 0 || !(fov > 0 && fov < 180))
            st = nrf_fail(NRF_ERR_FORMAT,
                          "%s: camera_path[%d]: \"fov\" must be the vertical field of view in "
                          "degrees, in (0, 180)",
                          path, k);
        else if (get_number(e, "aspect", &aspect) < 0 ||
                 (cJSON_GetObjectItemCaseSensitive(e, "aspect") && !(aspect > 0)))
            st = nrf_fail(NRF_ERR_FORMAT, "%s: camera_path[%d]: \"aspect\" must be positive", path,
                          k);
        else if (nrf_check_rigid(m, 1e-2) != NRF_OK)
            st = nrf_fail_prefix(NRF_ERR_FORMAT, "%s: camera_path[%d]", path, k);
        if (st != NRF_OK) {
            free(cams);
            return st;
        }
        /* re-orthonormalise through a quaternion: JSON rounding leaves the rotation inexact */
        double r[9], q[4];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) r[i * 3 + j] = m[i * 4 + j];
        nrf_quat_from_matrix(r, q);
        nrf_quat_to_matrix(q, r);
        nrf_camera *c = &cams[k];
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) c->c2w[i * 4 + j] = (float)r[i * 3 + j];
            c->c2w[i * 4 + 3] = (float)m[i * 4 + 3];
        }
        double f = 0.5 * h / tan(0.5 * fov * M_PI / 180.0);
        c->fx = c->fy = (float)f;
        c->cx = 0.5f * w;
        c->cy = 0.5f * h;
        c->w = w;
        c->h = h;
    }
    out->n = n;
    out->cams = cams;
    out->w = w;
    out->h = h;
    out->fps = fps;
    out->seconds = secs;
    return NRF_OK;
}

nrf_status nrf_camera_path_read(const char *path, int def_w, int def_h, nrf_camera_path *out) {
    memset(out, 0, sizeof *out);
    char *text;
    size_t len;
    NRF_TRY(nrf_read_file(path, NRF_JSON_MAX_BYTES, &text, &len));
    const char *err_at = NULL;
    cJSON *root = cJSON_ParseWithOpts(text, &err_at, 1);
    if (!root) {
        long off = err_at ? (long)(err_at - text) : 0;
        free(text);
        return nrf_fail(NRF_ERR_FORMAT, "%s: malformed JSON near byte %ld", path, off);
    }
    nrf_status s = parse_path(path, root, def_w, def_h, out);
    cJSON_Delete(root);
    free(text);
    return s;
}
