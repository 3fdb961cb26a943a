/* TSDF fusion of rendered depth maps, and the sparse points' region of interest. */
#include "export/mesh_tsdf.h"

#include "core/log.h"
#include "export/mesh_clean.h"
#include "model/paths.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    nrf_camera cam;
    float *depth; /* [h][w] ray distance, 0: nothing seen (free space) */
} depth_view;

/* Renders view k's expected ray distance, blanking low opacity and depth edges. */
static nrf_status render_depth(nrf_model *m, depth_view *v, float min_op, float *o, float *d,
                               float *rgb, float *op) {
    int W = v->cam.w, H = v->cam.h;
    size_t n = (size_t)W * H;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            size_t i = (size_t)y * W + x;
            nrf_camera_ray(&v->cam, (float)x + 0.5f, (float)y + 0.5f, o + 3 * i, d + 3 * i);
        }
    const float black[3] = {0, 0, 0};
    NRF_TRY(nrf_model_render(m, (int)n, o, d, black, rgb, v->depth, op));
    for (size_t i = 0; i < n; i++) v->depth[i] = op[i] >= min_op ? v->depth[i] / op[i] : 0;
    /* depth edges: a pixel whose neighbour is 10% nearer or further mixes two surfaces */
    uint8_t *edge = (uint8_t *)rgb; /* rgb is free again: n bytes of it */
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            size_t i = (size_t)y * W + x;
            float z = v->depth[i];
            int e = 0;
            if (z > 0) {
                static const int off[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
                for (int k = 0; k < 4 && !e; k++) {
                    int xx = x + off[k][0], yy = y + off[k][1];
                    if (xx < 0 || yy < 0 || xx >= W || yy >= H) continue;
                    float zn = v->depth[(size_t)yy * W + xx];
                    if (zn <= 0 || fabsf(zn - z) > 0.1f * fminf(z, zn)) e = 1;
                }
            }
            edge[i] = (uint8_t)e;
        }
    for (size_t i = 0; i < n; i++)
        if (edge[i]) v->depth[i] = -1; /* unknown: neither surface nor free */
    return NRF_OK;
}

nrf_status nrf_tsdf_mesh(nrf_model *m, const nrf_tsdf_opts *o, nrf_mesh *out) {
    memset(out, 0, sizeof *out);
    if (!o->cams || o->n_cams <= 0)
        return nrf_fail(NRF_ERR_ARG, "TSDF fusion needs the training cameras (none recorded)");
    int R = o->resolution;
    if (R < 2 || R > 1024) return nrf_fail(NRF_ERR_ARG, "resolution %d out of range [2, 1024]", R);
    const float *bb = o->bbox;
    float ext = 0;
    for (int a = 0; a < 3; a++) {
        if (!(bb[a + 3] > bb[a]) || !isfinite(bb[a]) || !isfinite(bb[a + 3]))
            return nrf_fail(NRF_ERR_ARG, "bbox [%g %g %g, %g %g %g] is empty or not finite", bb[0],
                            bb[1], bb[2], bb[3], bb[4], bb[5]);
        ext = fmaxf(ext, bb[a + 3] - bb[a]);
    }
    float h = ext / (float)(R - 1);
    int dims[3];
    float org[3], sp[3] = {h, h, h};
    for (int a = 0; a < 3; a++) {
        dims[a] = (int)ceilf((bb[a + 3] - bb[a]) / h) + 1;
        if (dims[a] < 2) dims[a] = 2;
        if (dims[a] > R) dims[a] = R;
        /* centred on the box */
        org[a] = 0.5f * (bb[a] + bb[a + 3]) - 0.5f * h * (float)(dims[a] - 1);
    }
    float mu = (o->trunc > 0 ? o->trunc : 4.0f) * h;
    int ds = o->downscale > 0 ? o->downscale : 1, max_side = o->max_side > 0 ? o->max_side : 640;
    float min_op = o->min_opacity > 0 ? o->min_opacity : 0.5f;
    int nv = o->n_cams;
    size_t N = (size_t)dims[0] * dims[1] * dims[2];
    depth_view *v = calloc((size_t)nv, sizeof *v);
    float *tsdf = malloc(sizeof(float) * N), *wsum = calloc(N, sizeof(float));
    float *ro = NULL, *rd = NULL, *rgb = NULL, *op = NULL;
    nrf_status st = NRF_OK;
    if (!v || !tsdf || !wsum) goto nomem;
    size_t maxpix = 0;
    for (int k = 0; k < nv; k++) {
        nrf_camera c = o->cams[k];
        int w = c.w / ds, hh = c.h / ds;
        int side = w > hh ? w : hh;
        if (side > max_side) w = w * max_side / side, hh = hh * max_side / side;
        nrf_camera_resize(&c, w > 0 ? w : 1, hh > 0 ? hh : 1);
        v[k].cam = c;
        size_t np = (size_t)c.w * c.h;
        v[k].depth = malloc(sizeof(float) * np);
        if (!v[k].depth) goto nomem;
        if (np > maxpix) maxpix = np;
    }
    ro = malloc(sizeof(float) * 3 * maxpix);
    rd = malloc(sizeof(float) * 3 * maxpix);
    rgb = malloc(sizeof(float) * 3 * maxpix);
    op = malloc(sizeof(float) * maxpix);
    if (!ro || !rd || !rgb || !op) goto nomem;
    double t0 = nrf_now();
    for (int k = 0; k < nv; k++) {
        st = render_depth(m, &v[k], min_op, ro, rd, rgb, op);
        if (st != NRF_OK) goto done;
        if (o->progress)
            nrf_progress(k + 1 == nv, "mesh: depth of view %d/%d  %.1fs", k + 1, nv,
                         nrf_now() - t0);
    }
    if (o->progress) nrf_progress_end();
    free(ro), free(rd), free(rgb), free(op);
    ro = rd = rgb = op = NULL;
    t0 = nrf_now();
    /* integrate: every voxel against every view */
#pragma omp parallel for schedule(dynamic, 1)
    for (int k = 0; k < dims[2]; k++)
        for (int j = 0; j < dims[1]; j++)
            for (int i = 0; i < dims[0]; i++) {
                size_t idx = (size_t)i + (size_t)dims[0] * ((size_t)j + (size_t)dims[1] * k);
                float p[3] = {org[0] + h * (float)i, org[1] + h * (float)j, org[2] + h * (float)k};
                float acc = 0, w = 0;
                for (int q = 0; q < nv; q++) {
                    const nrf_camera *c = &v[q].cam;
                    float px, py;
                    if (!nrf_camera_project(c, p, &px, &py)) continue;
                    int x = (int)px, y = (int)py;
                    if (x < 0 || y < 0 || x >= c->w || y >= c->h) continue;
                    float D = v[q].depth[(size_t)y * c->w + x];
                    if (D < 0) continue; /* a depth edge: unknown */
                    float e[3] = {p[0] - c->c2w[3], p[1] - c->c2w[7], p[2] - c->c2w[11]};
                    float r = sqrtf(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
                    float sdf = D > 0 ? D - r : mu; /* nothing seen: free space */
                    if (sdf < -mu) continue;        /* behind what the view sees */
                    acc += sdf < mu ? sdf / mu : 1.0f;
                    w += 1.0f;
                }
                tsdf[idx] = w > 0 ? acc / w : 1.0f;
                wsum[idx] = w;
            }
    if (o->progress)
        nrf_log("mesh: TSDF of %dx%dx%d voxels (%.4g units) fused from %d views in %.1fs", dims[0],
                dims[1], dims[2], h, nv, nrf_now() - t0);
    /* inside positive for marching cubes; the box's outer layer empty so the surface closes
     * where the box cuts the scene */
    for (size_t i = 0; i < N; i++) tsdf[i] = -tsdf[i];
    for (int k = 0; k < dims[2]; k++)
        for (int j = 0; j < dims[1]; j++)
            for (int i = 0; i < dims[0]; i++)
                if (!i || !j || !k || i == dims[0] - 1 || j == dims[1] - 1 || k == dims[2] - 1) {
                    size_t idx = (size_t)i + (size_t)dims[0] * ((size_t)j + (size_t)dims[1] * k);
                    tsdf[idx] = -1.0f;
                }
    st = nrf_marching_cubes(out, tsdf, dims, org, sp, 0.0f);
    if (st != NRF_OK) goto done;
    /* faces only where every corner of their cube was measured: the cube holds the centroid */
    int kept = 0;
    for (int t = 0; t < out->n_tris; t++) {
        const int32_t *q = out->tri + 3 * (size_t)t;
        int c[3], ok = 1;
        for (int a = 0; a < 3; a++) {
            float g = (out->pos[3 * (size_t)q[0] + a] + out->pos[3 * (size_t)q[1] + a] +
                       out->pos[3 * (size_t)q[2] + a]) /
                      3.0f;
            c[a] = (int)floorf((g - org[a]) / h);
            if (c[a] < 0) c[a] = 0;
            if (c[a] > dims[a] - 2) c[a] = dims[a] - 2;
        }
        for (int z = 0; z < 2 && ok; z++)
            for (int y = 0; y < 2 && ok; y++)
                for (int x = 0; x < 2 && ok; x++) {
                    size_t idx =
                        (size_t)(c[0] + x) +
                        (size_t)dims[0] * ((size_t)(c[1] + y) + (size_t)dims[1] * (c[2] + z));
                    if (!(wsum[idx] > 0)) ok = 0;
                }
        if (ok) memmove(out->tri + 3 * (size_t)kept++, q, 12);
    }
    out->n_tris = kept;
    st = nrf_mesh_compact(out);
    goto done;
nomem:
    st = nrf_fail(NRF_ERR_NOMEM, "out of memory for a TSDF of %dx%dx%d voxels and %d depth maps",
                  dims[0], dims[1], dims[2], nv);
done:
    if (v)
        for (int k = 0; k < nv; k++) free(v[k].depth);
    free(v), free(tsdf), free(wsum), free(ro), free(rd), free(rgb), free(op);
    if (st != NRF_OK) nrf_mesh_free(out);
    return st;
}

nrf_status nrf_dataset_sparse_points(const nrf_dataset *ds, float **pts, size_t *n) {
    *pts = NULL;
    *n = 0;
    if (!ds->kp || !ds->kp_off) return NRF_OK;
    size_t total = ds->kp_off[ds->n];
    if (!total) return NRF_OK;
    float *p = malloc(sizeof(float) * 3 * total);
    if (!p) return nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu sparse points", total);
    size_t j = 0;
    for (int k = 0; k < ds->n; k++)
        for (size_t i = ds->kp_off[k]; i < ds->kp_off[k + 1]; i++) {
            const float *q = ds->kp + 3 * i;
            float o[3], d[3];
            nrf_camera_ray(&ds->cams[k], q[0], q[1], o, d);
            for (int a = 0; a < 3; a++) p[3 * j + a] = o[a] + q[2] * d[a];
            j++;
        }
    *pts = p;
    *n = j;
    return NRF_OK;
}

static int cmp_float(const void *a, const void *b) {
    float x = *(const float *)a, y = *(const float *)b;
    return x < y ? -1 : x > y;
}

nrf_status nrf_points_box(const float *pts, size_t n, float q, float grow, float box[6]) {
    if (n < 16) return nrf_fail(NRF_ERR_STATE, "%zu sparse points: too few for a box", n);
    float *v = malloc(sizeof(float) * n);
    if (!v) return nrf_fail(NRF_ERR_NOMEM, "out of memory for %zu points", n);
    for (int a = 0; a < 3; a++) {
        for (size_t i = 0; i < n; i++) v[i] = pts[3 * i + a];
        qsort(v, n, sizeof *v, cmp_float);
        size_t lo = (size_t)((double)q * (double)(n - 1)),
               hi = (size_t)((1.0 - (double)q) * (double)(n - 1));
        float a0 = v[lo], a1 = v[hi], g = grow * (a1 - a0);
        box[a] = a0 - g;
        box[a + 3] = a1 + g;
    }
    free(v);
    return NRF_OK;
}
