#include "scene/extras.h"

#include "core/fs.h"
#include "core/mem.h"
#include "io/image.h"
#include "io/npy.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#define DEPTH_NPY_MAX_BYTES ((size_t)1 << 31)

int nrf_extras_unit(const char *file, const char *where, const cJSON *obj, double *unit) {
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, "depth_unit_scale_factor");
    if (!v) return 0;
    if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble) || v->valuedouble <= 0) {
        nrf_fail(NRF_ERR_FORMAT, "%s: %s: \"depth_unit_scale_factor\" is not a positive number",
                 file, where);
        return -1;
    }
    *unit = v->valuedouble;
    return 1;
}

/* The file named by key in fr, resolved against dir; NULL without the key. */
static nrf_status path_of(const char *file, const char *where, const char *dir, const cJSON *fr,
                          const char *key, char **out) {
    *out = NULL;
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(fr, key);
    if (!v) return NRF_OK;
    if (!cJSON_IsString(v) || !v->valuestring[0])
        return nrf_fail(NRF_ERR_FORMAT, "%s: %s: \"%s\" is not a string", file, where, key);
    const char *rel = v->valuestring;
    if (rel[0] == '.' && rel[1] == '/') rel += 2;
    char buf[4200];
    if (rel[0] == '/') {
        if (strlen(rel) >= sizeof buf)
            return nrf_fail(NRF_ERR_FORMAT, "%s: %s: \"%s\" is too long", file, where, key);
        snprintf(buf, sizeof buf, "%s", rel);
    } else if (nrf_path_join(buf, sizeof buf, dir, rel) != NRF_OK) {
        return nrf_fail(NRF_ERR_FORMAT, "%s: %s: \"%s\" is too long", file, where, key);
    }
    if (!nrf_file_exists(buf))
        return nrf_fail(NRF_ERR_IO, "%s: %s: %s \"%s\" does not exist", file, where, key,
                        v->valuestring);
    *out = strdup(buf);
    if (!*out) return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    return NRF_OK;
}

nrf_status nrf_extras_parse(const char *file, const char *where, const char *dir, const cJSON *fr,
                            double unit, nrf_frame_extras *ex) {
    memset(ex, 0, sizeof *ex);
    ex->depth_unit = unit;
    if (nrf_extras_unit(file, where, fr, &ex->depth_unit) < 0) return NRF_ERR_FORMAT;
    static const char *keys[4] = {"mask_path", "depth_file_path", "inpaint_path",
                                  "inpaint_depth_path"};
    char **dst[4] = {&ex->mask, &ex->depth, &ex->inpaint, &ex->inpaint_depth};
    for (int i = 0; i < 4; i++) {
        nrf_status s = path_of(file, where, dir, fr, keys[i], dst[i]);
        if (s != NRF_OK) {
            nrf_extras_free(ex);
            return s;
        }
    }
    return NRF_OK;
}

void nrf_extras_free(nrf_frame_extras *ex) {
    free(ex->mask);
    free(ex->depth);
    free(ex->inpaint);
    free(ex->inpaint_depth);
    ex->mask = ex->depth = ex->inpaint = ex->inpaint_depth = NULL;
}

int nrf_extras_any(const nrf_frame_extras *ex) {
    return ex->mask || ex->depth || ex->inpaint || ex->inpaint_depth;
}

nrf_status nrf_extras_alloc(nrf_dataset *ds, const nrf_frame_extras *ex, int n, size_t stride) {
    int m = 0, d = 0, c = 0, cd = 0;
    for (int i = 0; i < n; i++) {
        const nrf_frame_extras *e = (const nrf_frame_extras *)((const char *)ex + stride * i);
        m |= e->mask != NULL, d |= e->depth != NULL, c |= e->inpaint != NULL;
        cd |= e->inpaint_depth != NULL;
    }
    size_t np = ds->n_pixels;
    if ((c || cd) && !(ds->given = calloc((size_t)(ds->n > 0 ? ds->n : 1), 1)))
        return nrf_fail(NRF_ERR_NOMEM, "out of memory");
    if ((m && !ds->mask && !(ds->mask = malloc(np))) ||
        (d && !(ds->depth = calloc(np, sizeof(float)))) || (c && !(ds->inpaint = calloc(np, 3))) ||
        (cd && !(ds->inpaint_depth = calloc(np, sizeof(float)))))
        return nrf_fail(NRF_ERR_NOMEM, "out of memory for the masks and depths of %zu pixels", np);
    if (m) memset(ds->mask, 1, np);
    return NRF_OK;
}

float nrf_camera_ray_len(const nrf_camera *c, float px, float py) {
    float x = (px - c->cx) / c->fx, y = (py - c->cy) / c->fy;
    if (c->model) nrf_camera_undistort(c, &x, &y);
    return sqrtf(x * x + y * y + 1.0f);
}

double nrf_xform_scale(const float m[12]) {
    return sqrt((double)m[0] * m[0] + (double)m[4] * m[4] + (double)m[8] * m[8]);
}

/* The block factor of a file of fw x fh for a view of w x h: an integer k >= 1 with
 * fw = k w and fh = k h (up to k - 1 pixels more); 0 when there is none. */
static int block_of(int fw, int fh, int w, int h) {
    if (w <= 0 || h <= 0 || fw < w) return 0;
    /* k w <= fw < (k + 1) w... a full-size file of an odd size under --downscale k still fits,
     * with less than k pixels left over on each side */
    int k = fw / w;
    return fw / k == w && fh / k == h && fw - k * w < k && fh - k * h < k ? k : 0;
}

nrf_status nrf_depth_read(const char *path, double unit, const nrf_camera *cam,
                          double model_per_unit, float *t) {
    int w = cam->w, h = cam->h, fw = 0, fh = 0;
    double *vals = NULL;
    uint16_t *u16 = NULL;
    const char *ext = strrchr(path, '.');
    if (ext && !strcasecmp(ext, ".npy")) {
        nrf_npy a;
        NRF_TRY(nrf_npy_read(path, DEPTH_NPY_MAX_BYTES, &a));
        if (!(a.ndim == 2 || (a.ndim == 3 && a.shape[2] == 1)) || a.shape[0] > (1u << 16) ||
            a.shape[1] > (1u << 16)) {
            nrf_npy_free(&a);
            return nrf_fail(NRF_ERR_FORMAT, "%s: a depth map must have shape (h, w) or (h, w, 1)",
                            path);
        }
        fh = (int)a.shape[0], fw = (int)a.shape[1];
        vals = a.data;
    } else {
        NRF_TRY(nrf_image_read_u16(path, &u16, &fw, &fh));
    }
    int k = block_of(fw, fh, w, h);
    if (!k) {
        free(vals);
        free(u16);
        return nrf_fail(NRF_ERR_FORMAT, "%s: depth map is %dx%d, the image is %dx%d", path, fw, fh,
                        w, h);
    }
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            double acc = 0;
            int cnt = 0;
            for (int dy = 0; dy < k; dy++)
                for (int dx = 0; dx < k; dx++) {
                    size_t i = (size_t)(y * k + dy) * fw + (size_t)(x * k + dx);
                    double v = vals ? vals[i] : (double)u16[i];
                    if (isfinite(v) && v > 0) acc += v, cnt++;
                }
            float z = 2 * cnt >= k * k ? (float)(acc / cnt * unit * model_per_unit) : 0.0f;
            t[(size_t)y * w + x] =
                z > 0 && isfinite(z) ? z * nrf_camera_ray_len(cam, x + 0.5f, y + 0.5f) : 0.0f;
        }
    free(vals);
    free(u16);
    return NRF_OK;
}

static nrf_status read_mask(const char *path, int w, int h, uint8_t *dst) {
    nrf_image mk;
    NRF_TRY(nrf_image_read(&mk, path, 1));
    int f = block_of(mk.w, mk.h, w, h);
    if (!f) {
        int mw = mk.w, mh = mk.h;
        nrf_image_free(&mk);
        return nrf_fail(NRF_ERR_FORMAT, "%s: mask is %dx%d, the image is %dx%d", path, mw, mh, w,
                        h);
    }
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            unsigned acc = 0;
            for (int dy = 0; dy < f; dy++)
                for (int dx = 0; dx < f; dx++)
                    acc += mk.data[(size_t)(y * f + dy) * mk.w + x * f + dx] >= 128;
            dst[(size_t)y * w + x] = (uint8_t)(2 * acc >= (unsigned)(f * f));
        }
    nrf_image_free(&mk);
    return NRF_OK;
}

static nrf_status read_rgb(const char *path, int w, int h, uint8_t *dst) {
    nrf_image im;
    NRF_TRY(nrf_image_read(&im, path, 3));
    int f = block_of(im.w, im.h, w, h);
    if (!f) {
        nrf_image_free(&im);
        return nrf_fail(NRF_ERR_FORMAT, "%s: inpainting is %dx%d, the image is %dx%d", path, im.w,
                        im.h, w, h);
    }
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            for (int c = 0; c < 3; c++) {
                unsigned acc = 0;
                for (int dy = 0; dy < f; dy++)
                    for (int dx = 0; dx < f; dx++)
                        acc += im.data[((size_t)(y * f + dy) * im.w + x * f + dx) * 3 + c];
                dst[((size_t)y * w + x) * 3 + c] = (uint8_t)((acc + f * f / 2) / (f * f));
            }
    nrf_image_free(&im);
    return NRF_OK;
}

nrf_status nrf_extras_load_view(nrf_dataset *ds, int k, const nrf_frame_extras *ex,
                                double model_per_unit) {
    const nrf_camera *c = &ds->cams[k];
    size_t base = ds->offset[k] / 4;
    if (ex->mask && ds->mask) NRF_TRY(read_mask(ex->mask, c->w, c->h, ds->mask + base));
    if (ex->depth && ds->depth)
        NRF_TRY(nrf_depth_read(ex->depth, ex->depth_unit, c, model_per_unit, ds->depth + base));
    if (ex->inpaint && ds->inpaint) {
        NRF_TRY(read_rgb(ex->inpaint, c->w, c->h, ds->inpaint + 3 * base));
        ds->given[k] |= 1;
    }
    if (ex->inpaint_depth && ds->inpaint_depth) {
        NRF_TRY(nrf_depth_read(ex->inpaint_depth, ex->depth_unit, c, model_per_unit,
                               ds->inpaint_depth + base));
        ds->given[k] |= 2;
    }
    return NRF_OK;
}
