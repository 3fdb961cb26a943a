/* Surface colours from the field: z-buffered views, short rays rendered through each point,
 * the texture atlas and its push-pull fill. */
#include "export/mesh_texture.h"

#include "core/log.h"
#include "core/mem.h"
#include "export/mesh.h"
#include "export/mesh_clean.h"
#include "model/paths.h"
#include "model/view.h"

#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

/* A view for the visibility test: the camera (at the z-buffer's resolution) and its z-buffer
 * (distance along the optical axis of the nearest triangle, INFINITY where none). */
typedef struct {
    nrf_camera cam;
    float *z;
} zview;

/* camera coordinates of world point p: x right, y up, depth along the optical axis (> 0 in
 * front) and the pinhole pixel; 0 when behind the camera */
static inline int cam_project(const nrf_camera *c, const float p[3], float *px, float *py,
                              float *depth) {
    const float *M = c->c2w;
    float d[3] = {p[0] - M[3], p[1] - M[7], p[2] - M[11]};
    float x = M[0] * d[0] + M[4] * d[1] + M[8] * d[2];
    float y = M[1] * d[0] + M[5] * d[1] + M[9] * d[2];
    float z = -(M[2] * d[0] + M[6] * d[1] + M[10] * d[2]);
    *depth = z;
    if (!(z > 1e-6f)) return 0;
    *px = c->fx * x / z + c->cx;
    *py = -c->fy * y / z + c->cy;
    return 1;
}

/* Rasterises the depth of mesh's triangles into v->z (pixel centres, nearest wins). */
static void zbuffer(const nrf_mesh *mesh, zview *v, float *px) {
    const nrf_camera *c = &v->cam;
    int W = c->w, H = c->h;
    for (size_t i = 0; i < (size_t)W * H; i++) v->z[i] = INFINITY;
    for (int k = 0; k < mesh->n_verts; k++) {
        float *q = px + 3 * (size_t)k;
        if (!cam_project(c, mesh->pos + 3 * (size_t)k, q, q + 1, q + 2)) q[2] = -1;
    }
    for (int t = 0; t < mesh->n_tris; t++) {
        const int32_t *q = mesh->tri + 3 * (size_t)t;
        const float *a = px + 3 * (size_t)q[0], *b = px + 3 * (size_t)q[1],
                    *cc = px + 3 * (size_t)q[2];
        if (a[2] <= 0 || b[2] <= 0 || cc[2] <= 0) continue; /* crosses the camera plane */
        float area = (b[0] - a[0]) * (cc[1] - a[1]) - (b[1] - a[1]) * (cc[0] - a[0]);
        if (!(fabsf(area) > 1e-12f)) continue;
        int x0 = (int)ceilf(fminf(a[0], fminf(b[0], cc[0])) - 0.5f),
            x1 = (int)floorf(fmaxf(a[0], fmaxf(b[0], cc[0])) - 0.5f),
            y0 = (int)ceilf(fminf(a[1], fminf(b[1], cc[1])) - 0.5f),
            y1 = (int)floorf(fmaxf(a[1], fmaxf(b[1], cc[1])) - 0.5f);
        if (x0 < 0) x0 = 0;
        if (y0 < 0) y0 = 0;
        if (x1 > W - 1) x1 = W - 1;
        if (y1 > H - 1) y1 = H - 1;
        float inv = 1.0f / area;
        /* depth is affine in screen space through 1/z */
        float ia = 1.0f / a[2], ib = 1.0f / b[2], ic = 1.0f / cc[2];
        for (int y = y0; y <= y1; y++)
            for (int x = x0; x <= x1; x++) {
                float sx = (float)x + 0.5f, sy = (float)y + 0.5f;
                float w1 = ((sx - a[0]) * (cc[1] - a[1]) - (sy - a[1]) * (cc[0] - a[0])) * inv;
                float w2 = ((b[0] - a[0]) * (sy - a[1]) - (b[1] - a[1]) * (sx - a[0])) * inv;
                float w0 = 1.0f - w1 - w2;
                if (w0 < -1e-5f || w1 < -1e-5f || w2 < -1e-5f) continue;
                float iz = w0 * ia + w1 * ib + w2 * ic;
                if (!(iz > 0)) continue;
                float z = 1.0f / iz;
                float *dst = v->z + (size_t)y * W + x;
                if (z < *dst) *dst = z;
            }
    }
}

/* the z-buffer's deepest value in the 3x3 pixels around (x, y): lenient at silhouettes */
static inline float zmax3(const zview *v, int x, int y) {
    float r = -INFINITY;
    for (int j = y - 1; j <= y + 1; j++)
        for (int i = x - 1; i <= x + 1; i++) {
            if (i < 0 || j < 0 || i >= v->cam.w || j >= v->cam.h) continue;
            float z = v->z[(size_t)j * v->cam.w + i];
            if (z > r) r = z;
        }
    return r;
}

/* Whether view v sees point p of normal nn: p projects into its image (pixel *x, *y), faces
 * it (*cosv, the cosine to the camera, above 0.05) and is no deeper than tol past its z-buffer. */
static inline int sees(const zview *v, const float p[3], const float nn[3], float tol, float *x,
                       float *y, float *cosv) {
    const nrf_camera *c = &v->cam;
    float z;
    if (!cam_project(c, p, x, y, &z)) return 0;
    if (*x < 0 || *y < 0 || *x >= c->w || *y >= c->h) return 0;
    float e[3] = {c->c2w[3] - p[0], c->c2w[7] - p[1], c->c2w[11] - p[2]};
    float l = sqrtf(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
    *cosv = (e[0] * nn[0] + e[1] * nn[1] + e[2] * nn[2]) / l;
    if (!(*cosv > 0.05f)) return 0;
    return z <= zmax3(v, (int)*x, (int)*y) + tol;
}

enum { MAXV = 16 };

/* Colours rendered along rays o + t d (t from the model's near), normalised by their opacity;
 * n rays in chunks. rgb [n][3], op [n]. */
static nrf_status render_rays(nrf_model *m, size_t n, const float *o, const float *d, float *rgb,
                              float *op) {
    const float black[3] = {0, 0, 0};
    const size_t CH = 1 << 18;
    for (size_t i0 = 0; i0 < n; i0 += CH) {
        size_t c = n - i0 < CH ? n - i0 : CH;
        NRF_TRY(nrf_model_render(m, (int)c, o + 3 * i0, d + 3 * i0, black, rgb + 3 * i0, NULL,
                                 op + i0));
    }
    return NRF_OK;
}

static float default_cell(const nrf_model *m) {
    float side = 0;
    for (int a = 0; a < 3; a++) side = fmaxf(side, m->aabb[a + 3] - m->aabb[a]);
    if (!(side > 0) || !isfinite(side)) side = 3.0f;
    return side / 255.0f;
}

/* Diffuse head: the view-independent colour composited along the normal through each point. */
static nrf_status diffuse_colors(nrf_model *m, int n, const float *pts, const float *nrm,
                                 float window, int batch, float *rgb) {
    enum { S = 8 };
    const size_t CH = 1 << 16;
    float *xyz = malloc(sizeof(float) * 3 * S * CH), *sig = malloc(sizeof(float) * S * CH);
    float *dif = malloc(sizeof(float) * 3 * S * CH);
    nrf_status st = NRF_OK;
    if (!xyz || !sig || !dif) {
        st = nrf_fail(NRF_ERR_NOMEM, "out of memory colouring the surface");
        goto done;
    }
    float dt = 2.0f * window / (S - 1);
    for (size_t i0 = 0; i0 < (size_t)n && st == NRF_OK; i0 += CH) {
        size_t c = (size_t)n - i0 < CH ? (size_t)n - i0 : CH;
        for (size_t i = 0; i < c; i++)
            for (int k = 0; k < S; k++)
                for (int a = 0; a < 3; a++)
                    xyz[3 * (i * S + k) + a] =
                        pts[3 * (i0 + i) + a] + nrm[3 * (i0 + i) + a] * (window - (float)k * dt);
        st = nrf_model_diffuse(m, (int)(c * S), xyz, sig, dif, NULL, batch);
        for (size_t i = 0; i < c && st == NRF_OK; i++) {
            float T = 1, acc[3] = {0, 0, 0}, wsum = 0;
            for (int k = 0; k < S; k++) {
                float a = 1.0f - expf(-sig[i * S + k] * dt), w = T * a;
                for (int q = 0; q < 3; q++) acc[q] += w * dif[3 * (i * S + k) + q];
                wsum += w;
                T *= 1.0f - a;
            }
            for (int q = 0; q < 3; q++)
                rgb[3 * (i0 + i) + q] = wsum > 1e-4f ? acc[q] / wsum : dif[3 * (i * S) + q];
        }
    }
done:
    free(xyz), free(sig), free(dif);
    return st;
}

nrf_status nrf_surface_colors(nrf_model *m, const nrf_mesh *mesh, const nrf_color_opts *o, int n,
                              const float *pts, const float *nrm, float *rgb,
                              nrf_color_info *info) {
    nrf_color_info dummy;
    if (!info) info = &dummy;
    memset(info, 0, sizeof *info);
    float cell = default_cell(m);
    float window = o->window > 0 ? o->window : 2.0f * cell;
    float tol = o->tolerance > 0 ? o->tolerance : 2.0f * cell;
    if (m->cfg.bakeable && !(o->images && o->images->n > 0)) {
        info->diffuse = 1;
        return diffuse_colors(m, n, pts, nrm, window, o->batch, rgb);
    }
    int K = o->max_views > 0 ? (o->max_views < MAXV ? o->max_views : MAXV) : 10;
    int max_side = o->max_side > 0 ? o->max_side : 512;
    /* the views: the images' cameras, the given ones, else orbit views around the model */
    const nrf_dataset *ims = o->images && o->images->n > 0 ? o->images : NULL;
    int nv = ims ? ims->n : o->cams && o->n_cams > 0 ? o->n_cams : 24;
    zview *v = calloc((size_t)nv, sizeof *v);
    int nthr = omp_get_max_threads();
    float *px =
        malloc(sizeof(float) * 3 * (size_t)(mesh->n_verts > 0 ? mesh->n_verts : 1) * (size_t)nthr);
    uint8_t *nsel = malloc((size_t)(n > 0 ? n : 1));
    int32_t *sel = malloc(sizeof(int32_t) * K * (size_t)(n > 0 ? n : 1));
    float *selw = malloc(sizeof(float) * K * (size_t)(n > 0 ? n : 1));
    float *ro = NULL, *rd = NULL, *rc = NULL, *rop = NULL;
    nrf_status st = NRF_OK;
    if (!v || !px || !nsel || !sel || !selw) goto nomem;
    for (int k = 0; k < nv; k++) {
        nrf_camera c;
        if (ims) {
            c = ims->cams[k];
        } else if (o->cams && o->n_cams > 0) {
            c = o->cams[k];
        } else {
            int w = m->views.w > 0 ? m->views.w : 400, h = m->views.h > 0 ? m->views.h : w;
            nrf_export_orbit_camera(m, k, nv, w, h, &c);
        }
        int side = c.w > c.h ? c.w : c.h;
        if (side > max_side) {
            float s = (float)max_side / (float)side;
            int w = (int)lroundf((float)c.w * s), h = (int)lroundf((float)c.h * s);
            nrf_camera_resize(&c, w > 0 ? w : 1, h > 0 ? h : 1);
        }
        v[k].cam = c;
        v[k].z = malloc(sizeof(float) * (size_t)c.w * c.h);
        if (!v[k].z) goto nomem;
    }
    double t0 = nrf_now();
#pragma omp parallel for schedule(dynamic, 1)
    for (int k = 0; k < nv; k++)
        zbuffer(mesh, &v[k], px + 3 * (size_t)mesh->n_verts * (size_t)omp_get_thread_num());
    if (o->progress) nrf_log("texture: %d views z-buffered in %.1fs", nv, nrf_now() - t0);
    info->views = nv;
    if (ims) {
        /* the images: the mean over every view that sees the point, weighted by cos^2 of its
         * angle to the normal, of the premultiplied pixel there, over the mean alpha (so pixels
         * that mix in the background do not whiten the colour) */
        size_t unseen_i = 0;
        const double wpow = 2.0;
        const int KI = MAXV;
#pragma omp parallel for schedule(dynamic, 256) reduction(+ : unseen_i)
        for (int i = 0; i < n; i++) {
            const float *p = pts + 3 * (size_t)i, *nn = nrm + 3 * (size_t)i;
            double acc[4] = {0, 0, 0, 0};
            float bw[MAXV], bp[MAXV][4];
            int nk = 0;
            for (int k = 0; k < nv; k++) {
                float x, y, z, cosv;
                if (!sees(&v[k], p, nn, tol, &x, &y, &cosv)) continue;
                if (nk == KI && cosv <= bw[KI - 1]) continue;
                /* the pixel in the image itself (its resolution, its distortion) */
                const nrf_camera *ic = &ims->cams[k];
                float ix, iy;
                if (ic->model) {
                    if (!nrf_camera_project(ic, p, &ix, &iy)) continue;
                } else if (!cam_project(ic, p, &ix, &iy, &z)) {
                    continue;
                }
                ix -= 0.5f, iy -= 0.5f;
                int x0 = (int)floorf(ix), y0 = (int)floorf(iy);
                float fx = ix - (float)x0, fy = iy - (float)y0;
                float px4[4] = {0, 0, 0, 0};
                for (int dy = 0; dy < 2; dy++)
                    for (int dx = 0; dx < 2; dx++) {
                        int xx = x0 + dx < 0 ? 0 : x0 + dx >= ic->w ? ic->w - 1 : x0 + dx;
                        int yy = y0 + dy < 0 ? 0 : y0 + dy >= ic->h ? ic->h - 1 : y0 + dy;
                        const uint8_t *q =
                            ims->pixels + ims->offset[k] + 4 * ((size_t)yy * ic->w + xx);
                        float wgt = (dx ? fx : 1 - fx) * (dy ? fy : 1 - fy);
                        for (int a = 0; a < 4; a++) px4[a] += wgt * q[a];
                    }
                /* keep the KI best-facing views (insertion into a short sorted list) */
                if (nk == KI && cosv <= bw[KI - 1]) continue;
                int j = nk < KI ? nk++ : KI - 1;
                while (j > 0 && bw[j - 1] < cosv) {
                    bw[j] = bw[j - 1];
                    memcpy(bp[j], bp[j - 1], sizeof bp[j]);
                    j--;
                }
                bw[j] = cosv;
                memcpy(bp[j], px4, sizeof px4);
            }
            for (int j = 0; j < nk; j++) {
                double w = pow((double)bw[j], wpow);
                for (int a = 0; a < 4; a++) acc[a] += w * bp[j][a];
            }
            if (acc[3] > 1e-3 * 255.0) {
                for (int q = 0; q < 3; q++) {
                    double c = acc[q] / acc[3];
                    rgb[3 * (size_t)i + q] = (float)(c < 0 ? 0 : c > 1 ? 1 : c);
                }
                nsel[i] = 1;
            } else {
                nsel[i] = 0;
                unseen_i++;
            }
        }
        info->unseen = unseen_i;
        info->images = 1;
        /* what no image sees: the field, straight against the normal */
        size_t nu = unseen_i, u = 0;
        ro = malloc(sizeof(float) * 3 * (nu ? nu : 1));
        rd = malloc(sizeof(float) * 3 * (nu ? nu : 1));
        rc = malloc(sizeof(float) * 3 * (nu ? nu : 1));
        rop = malloc(sizeof(float) * (nu ? nu : 1));
        if (!ro || !rd || !rc || !rop) goto nomem;
        float back_n = m->near + window;
        for (int i = 0; i < n; i++) {
            if (nsel[i]) continue;
            for (int a = 0; a < 3; a++) {
                rd[3 * u + a] = -nrm[3 * (size_t)i + a];
                ro[3 * u + a] = pts[3 * (size_t)i + a] + back_n * nrm[3 * (size_t)i + a];
            }
            u++;
        }
        st = render_rays(m, nu, ro, rd, rc, rop);
        if (st != NRF_OK) goto done;
        u = 0;
        for (int i = 0; i < n; i++) {
            if (nsel[i]) continue;
            for (int q = 0; q < 3; q++) {
                float c = rop[u] > 0.05f ? rc[3 * u + q] / rop[u] : 0.5f;
                rgb[3 * (size_t)i + q] = c < 0 ? 0 : c > 1 ? 1 : c;
            }
            u++;
        }
        if (o->progress)
            nrf_log("texture: %d points from %d images (%zu seen by none) in %.1fs", n, nv, nu,
                    nrf_now() - t0);
        goto done;
    }
    /* choose each point's views: those that see it, facing it most squarely */
    size_t unseen = 0, total = 0;
#pragma omp parallel for schedule(dynamic, 256) reduction(+ : unseen, total)
    for (int i = 0; i < n; i++) {
        const float *p = pts + 3 * (size_t)i, *nn = nrm + 3 * (size_t)i;
        int cnt = 0;
        int32_t *s = sel + (size_t)K * i;
        float *w = selw + (size_t)K * i;
        for (int k = 0; k < nv; k++) {
            float x, y, cosv;
            if (!sees(&v[k], p, nn, tol, &x, &y, &cosv)) continue;
            /* keep the K best by cosine: insertion into the sorted short list */
            if (cnt == K && cosv <= w[K - 1]) continue;
            int j = cnt < K ? cnt++ : K - 1;
            while (j > 0 && w[j - 1] < cosv) {
                w[j] = w[j - 1], s[j] = s[j - 1];
                j--;
            }
            w[j] = cosv, s[j] = k;
        }
        nsel[i] = (uint8_t)cnt;
        if (!cnt) unseen++;
        total += cnt ? (size_t)cnt : 1;
    }
    info->unseen = unseen;
    ro = malloc(sizeof(float) * 3 * total);
    rd = malloc(sizeof(float) * 3 * total);
    rc = malloc(sizeof(float) * 3 * total);
    rop = malloc(sizeof(float) * total);
    if (!ro || !rd || !rc || !rop) goto nomem;
    /* rays: from each chosen camera through the point, or against the normal; the march starts
     * at the model's near plane, so the origin sits near + window before the point */
    float back = m->near + window;
    size_t r = 0;
    for (int i = 0; i < n; i++) {
        const float *p = pts + 3 * (size_t)i, *nn = nrm + 3 * (size_t)i;
        int cnt = nsel[i];
        for (int j = 0; j < (cnt ? cnt : 1); j++, r++) {
            float d[3];
            if (cnt) {
                const float *M = v[sel[(size_t)K * i + j]].cam.c2w;
                d[0] = p[0] - M[3], d[1] = p[1] - M[7], d[2] = p[2] - M[11];
                float l = sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                d[0] /= l, d[1] /= l, d[2] /= l;
            } else {
                d[0] = -nn[0], d[1] = -nn[1], d[2] = -nn[2];
            }
            for (int a = 0; a < 3; a++) {
                rd[3 * r + a] = d[a];
                ro[3 * r + a] = p[a] - back * d[a];
            }
        }
    }
    t0 = nrf_now();
    st = render_rays(m, total, ro, rd, rc, rop);
    if (st != NRF_OK) goto done;
    if (o->progress)
        nrf_log("texture: %zu rays for %d points (%zu seen by no view) in %.1fs", total, n, unseen,
                nrf_now() - t0);
    r = 0;
    for (int i = 0; i < n; i++) {
        int cnt = nsel[i];
        double acc[3] = {0, 0, 0}, ws = 0, fb[3] = {0, 0, 0}, fbw = 0;
        for (int j = 0; j < (cnt ? cnt : 1); j++, r++) {
            float a = rop[r], w = cnt ? selw[(size_t)K * i + j] : 1.0f;
            for (int q = 0; q < 3; q++) fb[q] += rc[3 * r + q];
            fbw += a;
            if (a < 0.05f) continue; /* the ray found nothing near the point */
            for (int q = 0; q < 3; q++) acc[q] += w * rc[3 * r + q] / a;
            ws += w;
        }
        for (int q = 0; q < 3; q++) {
            double c = ws > 0 ? acc[q] / ws : fbw > 0 ? fb[q] / fbw : 0.5;
            rgb[3 * (size_t)i + q] = (float)(c < 0 ? 0 : c > 1 ? 1 : c);
        }
    }
    goto done;
nomem:
    st = nrf_fail(NRF_ERR_NOMEM, "out of memory colouring %d surface points", n);
done:
    if (v)
        for (int k = 0; k < nv; k++) free(v[k].z);
    free(v), free(px), free(nsel), free(sel), free(selw), free(ro), free(rd), free(rc), free(rop);
    return st;
}

nrf_status nrf_texture_fill(float *rgb, const uint8_t *known, int w, int h) {
    /* pyramid of premultiplied colour and weight, halving to 1x1 */
    int levels = 1;
    for (int s = w > h ? w : h; s > 1; s = (s + 1) / 2) levels++;
    float **c = calloc((size_t)levels, sizeof *c), **a = calloc((size_t)levels, sizeof *a);
    int *lw = calloc((size_t)levels, sizeof *lw), *lh = calloc((size_t)levels, sizeof *lh);
    nrf_status st = NRF_OK;
    if (!c || !a || !lw || !lh) goto nomem;
    lw[0] = w, lh[0] = h;
    c[0] = malloc(sizeof(float) * 3 * (size_t)w * h);
    a[0] = malloc(sizeof(float) * (size_t)w * h);
    if (!c[0] || !a[0]) goto nomem;
    for (size_t i = 0; i < (size_t)w * h; i++) {
        float k = known[i] ? 1.0f : 0.0f;
        a[0][i] = k;
        for (int q = 0; q < 3; q++) c[0][3 * i + q] = k * rgb[3 * i + q];
    }
    for (int l = 1; l < levels; l++) {
        lw[l] = (lw[l - 1] + 1) / 2, lh[l] = (lh[l - 1] + 1) / 2;
        c[l] = calloc(3 * (size_t)lw[l] * lh[l], sizeof(float));
        a[l] = calloc((size_t)lw[l] * lh[l], sizeof(float));
        if (!c[l] || !a[l]) goto nomem;
        for (int y = 0; y < lh[l - 1]; y++)
            for (int x = 0; x < lw[l - 1]; x++) {
                size_t s = (size_t)y * lw[l - 1] + x, d = (size_t)(y / 2) * lw[l] + x / 2;
                a[l][d] += a[l - 1][s];
                for (int q = 0; q < 3; q++) c[l][3 * d + q] += c[l - 1][3 * s + q];
            }
    }
    /* pull: each level's empty texels from the one above (nearest), finest last */
    for (int l = levels - 2; l >= 0; l--)
        for (int y = 0; y < lh[l]; y++)
            for (int x = 0; x < lw[l]; x++) {
                size_t i = (size_t)y * lw[l] + x, u = (size_t)(y / 2) * lw[l + 1] + x / 2;
                if (a[l][i] > 0) continue;
                float au = a[l + 1][u];
                if (!(au > 0)) continue;
                /* normalise: weight 1 at this level */
                for (int q = 0; q < 3; q++) c[l][3 * i + q] = c[l + 1][3 * u + q] / au;
                a[l][i] = 1.0f;
            }
    for (size_t i = 0; i < (size_t)w * h; i++)
        if (!known[i]) {
            float al = a[0][i] > 0 ? a[0][i] : 1.0f;
            for (int q = 0; q < 3; q++) rgb[3 * i + q] = a[0][i] > 0 ? c[0][3 * i + q] / al : 0.5f;
        }
    goto done;
nomem:
    st = nrf_fail(NRF_ERR_NOMEM, "out of memory filling a %dx%d texture", w, h);
done:
    for (int l = 0; c && a && l < levels; l++) free(c[l]), free(a[l]);
    free(c), free(a), free(lw), free(lh);
    return st;
}

static uint8_t to_u8(float v) {
    if (!(v > 0.0f)) return 0;
    if (v >= 1.0f) return 255;
    return (uint8_t)(v * 255.0f + 0.5f);
}

nrf_status nrf_mesh_bake_texture(nrf_model *m, nrf_mesh *mesh, const nrf_texel_map *tm,
                                 const nrf_color_opts *o, nrf_color_info *info) {
    size_t np = (size_t)tm->w * tm->h, nk = tm->n_inside + tm->n_border;
    if (nk > (size_t)INT32_MAX) return nrf_fail(NRF_ERR_LIMIT, "texture: too many texels");
    float *pts = NULL, *nrm = NULL, *col = NULL, *img = NULL;
    uint8_t *known = NULL;
    pts = calloc(3 * (nk ? nk : 1), sizeof(float)); /* calloc: gcc cannot see every texel set */
    nrm = calloc(3 * (nk ? nk : 1), sizeof(float));
    col = malloc(sizeof(float) * 3 * (nk ? nk : 1));
    img = malloc(sizeof(float) * 3 * np);
    known = calloc(np, 1);
    nrf_status st = NRF_OK;
    if (!pts || !nrm || !col || !img || !known) {
        st = nrf_fail(NRF_ERR_NOMEM, "out of memory texturing %zu texels", nk);
        goto done;
    }
    size_t j = 0;
    for (size_t i = 0; i < np; i++)
        if (tm->state[i]) {
            memcpy(pts + 3 * j, tm->pos + 3 * i, 12);
            memcpy(nrm + 3 * j, tm->normal + 3 * i, 12);
            j++;
        }
    st = nrf_surface_colors(m, mesh, o, (int)nk, pts, nrm, col, info);
    if (st != NRF_OK) goto done;
    j = 0;
    for (size_t i = 0; i < np; i++) {
        if (tm->state[i]) {
            memcpy(img + 3 * i, col + 3 * j, 12);
            known[i] = 1;
            j++;
        }
    }
    st = nrf_texture_fill(img, known, tm->w, tm->h);
    if (st != NRF_OK) goto done;
    free(mesh->tex);
    mesh->tex = malloc(3 * np);
    free(mesh->rgb);
    mesh->rgb = malloc(3 * (size_t)(mesh->n_verts > 0 ? mesh->n_verts : 1));
    if (!mesh->tex || !mesh->rgb) {
        st = nrf_fail(NRF_ERR_NOMEM, "out of memory for a %dx%d texture", tm->w, tm->h);
        goto done;
    }
    for (size_t i = 0; i < 3 * np; i++) mesh->tex[i] = to_u8(img[i]);
    mesh->tex_w = tm->w, mesh->tex_h = tm->h;
    /* vertex colours: the texture at each vertex (bilinear) */
    for (int v = 0; v < mesh->n_verts; v++) {
        float x = mesh->uv[2 * (size_t)v] * tm->w - 0.5f,
              y = mesh->uv[2 * (size_t)v + 1] * tm->h - 0.5f;
        int x0 = (int)floorf(x), y0 = (int)floorf(y);
        float fx = x - (float)x0, fy = y - (float)y0;
        for (int q = 0; q < 3; q++) {
            float acc = 0;
            for (int dy = 0; dy < 2; dy++)
                for (int dx = 0; dx < 2; dx++) {
                    int xx = x0 + dx, yy = y0 + dy;
                    xx = xx < 0 ? 0 : xx >= tm->w ? tm->w - 1 : xx;
                    yy = yy < 0 ? 0 : yy >= tm->h ? tm->h - 1 : yy;
                    float wgt = (dx ? fx : 1 - fx) * (dy ? fy : 1 - fy);
                    acc += wgt * img[3 * ((size_t)yy * tm->w + xx) + q];
                }
            mesh->rgb[3 * (size_t)v + q] = to_u8(acc);
        }
    }
done:
    free(pts), free(nrm), free(col), free(img), free(known);
    return st;
}

nrf_status nrf_mesh_drop_hidden(const nrf_model *m, nrf_mesh *mesh, const nrf_camera *cams,
                                int n_cams, int n_sphere, float tolerance, int *dropped) {
    *dropped = 0;
    if (!mesh->tri || mesh->n_tris == 0) return NRF_OK;
    int nv = n_cams + n_sphere;
    zview *v = calloc((size_t)(nv > 0 ? nv : 1), sizeof *v);
    int nthr = omp_get_max_threads();
    float *px =
        malloc(sizeof(float) * 3 * (size_t)(mesh->n_verts > 0 ? mesh->n_verts : 1) * (size_t)nthr);
    uint8_t *seen = calloc((size_t)mesh->n_tris, 1);
    nrf_status st = NRF_OK;
    if (!v || !px || !seen) goto nomem;
    float ctr[3], ext = 0;
    for (int a = 0; a < 3; a++) {
        ctr[a] = 0.5f * (m->aabb[a] + m->aabb[a + 3]);
        ext = fmaxf(ext, m->aabb[a + 3] - m->aabb[a]);
    }
    float radius = m->views.radius > 0 ? m->views.radius : 2.0f * ext;
    const int side = 384;
    for (int k = 0; k < nv; k++) {
        nrf_camera c;
        if (k < n_cams) {
            c = cams[k];
            int s = c.w > c.h ? c.w : c.h;
            if (s > side) {
                float f = (float)side / (float)s;
                int w = (int)lroundf((float)c.w * f), h = (int)lroundf((float)c.h * f);
                nrf_camera_resize(&c, w > 0 ? w : 1, h > 0 ? h : 1);
            }
        } else {
            /* a Fibonacci sphere of directions around the box's centre */
            int j = k - n_cams;
            float zc = 1.0f - 2.0f * ((float)j + 0.5f) / (float)n_sphere;
            float r = sqrtf(fmaxf(0.0f, 1.0f - zc * zc)), phi = 2.39996323f * (float)j;
            float eye[3] = {ctr[0] + radius * r * cosf(phi), ctr[1] + radius * r * sinf(phi),
                            ctr[2] + radius * zc};
            float up[3] = {0, 0, 1};
            if (fabsf(zc) > 0.99f) up[0] = 1, up[2] = 0;
            memset(&c, 0, sizeof c);
            nrf_camera_look_at(&c, eye, ctr, up);
            /* the whole box in view */
            float half = 0.5f * ext * 1.8f;
            c.fx = c.fy = 0.5f * (float)side * radius / (half > 0 ? half : 1.0f);
            c.cx = c.cy = 0.5f * (float)side;
            c.w = c.h = side;
        }
        v[k].cam = c;
        v[k].z = malloc(sizeof(float) * (size_t)c.w * c.h);
        if (!v[k].z) goto nomem;
    }
#pragma omp parallel for schedule(dynamic, 1)
    for (int k = 0; k < nv; k++)
        zbuffer(mesh, &v[k], px + 3 * (size_t)mesh->n_verts * (size_t)omp_get_thread_num());
        /* a triangle is seen when its centroid passes a view's visibility test */
#pragma omp parallel for schedule(dynamic, 1024)
    for (int t = 0; t < mesh->n_tris; t++) {
        const int32_t *q = mesh->tri + 3 * (size_t)t;
        const float *a = mesh->pos + 3 * (size_t)q[0], *b = mesh->pos + 3 * (size_t)q[1],
                    *c = mesh->pos + 3 * (size_t)q[2];
        float g[3], u[3], w[3], nn[3];
        for (int i = 0; i < 3; i++) {
            g[i] = (a[i] + b[i] + c[i]) / 3.0f;
            u[i] = b[i] - a[i], w[i] = c[i] - a[i];
        }
        nn[0] = u[1] * w[2] - u[2] * w[1], nn[1] = u[2] * w[0] - u[0] * w[2],
        nn[2] = u[0] * w[1] - u[1] * w[0];
        for (int k = 0; k < nv && !seen[t]; k++) {
            const nrf_camera *cm = &v[k].cam;
            float x, y, z;
            if (!cam_project(cm, g, &x, &y, &z)) continue;
            if (x < 0 || y < 0 || x >= cm->w || y >= cm->h) continue;
            float e[3] = {cm->c2w[3] - g[0], cm->c2w[7] - g[1], cm->c2w[11] - g[2]};
            if (!(e[0] * nn[0] + e[1] * nn[1] + e[2] * nn[2] > 0)) continue;
            if (z > zmax3(&v[k], (int)x, (int)y) + tolerance) continue;
            seen[t] = 1;
        }
    }
    int out = 0;
    for (int t = 0; t < mesh->n_tris; t++)
        if (seen[t]) {
            if (out != t) memcpy(mesh->tri + 3 * (size_t)out, mesh->tri + 3 * (size_t)t, 12);
            out++;
        }
    *dropped = mesh->n_tris - out;
    mesh->n_tris = out;
    st = nrf_mesh_compact(mesh);
    goto done;
nomem:
    st = nrf_fail(NRF_ERR_NOMEM, "out of memory finding the hidden triangles");
done:
    if (v)
        for (int k = 0; k < nv; k++) free(v[k].z);
    free(v), free(px), free(seen);
    return st;
}
