#include "render/occgrid.h"

#include "core/dist.h"
#include "core/mem.h"

#include <math.h>
#include <string.h>

nrf_status nrf_occgrid_init(nrf_occgrid *g, int res, const float aabb[6], int contract) {
    memset(g, 0, sizeof *g);
    if (res < 8 || res > 512 || res % 8)
        return nrf_fail(NRF_ERR_ARG,
                        "occupancy grid: resolution %d not a multiple of 8 in [8, 512]", res);
    size_t n = (size_t)res * res * res;
    g->res = res;
    g->contract = contract;
    memcpy(g->aabb, aabb, sizeof g->aabb);
    g->density = nrf_alloc(sizeof(float) * n);
    g->bits = nrf_alloc(n / 8);
    size_t mn = 0;
    for (int l = 1; l < 8 && (res >> l) >= 2 && ((res >> l) << l) == res && l <= 5; l++) {
        g->mip_off[l] = mn;
        mn += (size_t)(res >> l) * (res >> l) * (res >> l);
        g->mip_levels = l;
    }
    g->mip = nrf_alloc(mn > 0 ? mn : 1);
    if (!g->density || !g->bits || !g->mip) {
        nrf_occgrid_free(g);
        return nrf_fail(NRF_ERR_NOMEM, "occupancy grid: out of memory");
    }
    memset(g->density, 0, sizeof(float) * n);
    memset(g->bits, 0xff, n / 8); /* everything may hold matter until measured */
    nrf_occgrid_build_mip(g);
    g->occupied_frac = 1.0;
    return NRF_OK;
}

void nrf_occgrid_build_mip(nrf_occgrid *g) {
    for (int l = 1; l <= g->mip_levels; l++) {
        int R = g->res >> l, F = g->res >> (l - 1);
        uint8_t *dst = g->mip + g->mip_off[l];
        const uint8_t *src = l > 1 ? g->mip + g->mip_off[l - 1] : NULL;
#pragma omp parallel for schedule(static) if (R >= 32)
        for (int z = 0; z < R; z++)
            for (int y = 0; y < R; y++)
                for (int x = 0; x < R; x++) {
                    int any = 0;
                    for (int c = 0; c < 8 && !any; c++) {
                        size_t f = (size_t)(2 * x + (c & 1)) +
                                   (size_t)F * ((size_t)(2 * y + ((c >> 1) & 1)) +
                                                (size_t)F * (size_t)(2 * z + (c >> 2)));
                        any = src ? src[f] : (g->bits[f >> 3] >> (f & 7)) & 1;
                    }
                    dst[(size_t)x + (size_t)R * ((size_t)y + (size_t)R * z)] = (uint8_t)any;
                }
    }
}

void nrf_occgrid_free(nrf_occgrid *g) {
    nrf_free(g->density);
    nrf_free(g->bits);
    nrf_free(g->mip);
    nrf_free(g->pts);
    nrf_free(g->sig);
    nrf_free(g->cells);
    memset(g, 0, sizeof *g);
}

void nrf_occgrid_rebuild_bits(nrf_occgrid *g, float threshold) {
    size_t n = (size_t)g->res * g->res * g->res;
    size_t occ = 0;
    g->threshold = threshold;
#pragma omp parallel for schedule(static) reduction(+ : occ)
    for (size_t b = 0; b < n / 8; b++) {
        uint8_t v = 0;
        for (int k = 0; k < 8; k++)
            if (g->density[b * 8 + k] > threshold) v |= (uint8_t)(1u << k), occ++;
        g->bits[b] = v;
    }
    nrf_occgrid_build_mip(g);
    g->occupied_frac = (double)occ / (double)n;
}

/* The camera's frustum as the tangents of its four sides (x right, y up, looking down -z): the
 * extremes over its border pixels, undistorted, with a margin of 2%. */
static void frustum_tangents(const nrf_camera *c, float t[4]) {
    float xl = 1e30f, xr = -1e30f, yb = 1e30f, yt = -1e30f;
    enum { K = 8 };
    for (int e = 0; e < 4; e++)
        for (int i = 0; i <= K; i++) {
            float f = (float)i / K, px, py;
            if (e == 0)
                px = f * (float)c->w, py = 0;
            else if (e == 1)
                px = f * (float)c->w, py = (float)c->h;
            else if (e == 2)
                px = 0, py = f * (float)c->h;
            else
                px = (float)c->w, py = f * (float)c->h;
            float x = (px - c->cx) / c->fx, y = (py - c->cy) / c->fy;
            if (c->model) nrf_camera_undistort(c, &x, &y);
            y = -y;
            if (x < xl) xl = x;
            if (x > xr) xr = x;
            if (y < yb) yb = y;
            if (y > yt) yt = y;
        }
    t[0] = -xl * 1.02f, t[1] = xr * 1.02f, t[2] = -yb * 1.02f, t[3] = yt * 1.02f;
}

/* 1 when the sphere (centre p, radius r, world) meets the frustum of camera c beyond `near`:
 * the camera-space centre against the near plane and the four side planes x = +-t z, y = +-t z. */
static int sphere_in_frustum(const nrf_camera *c, const float tan4[4], float near, const float p[3],
                             float r) {
    const float *m = c->c2w;
    float q[3] = {p[0] - m[3], p[1] - m[7], p[2] - m[11]};
    float x = m[0] * q[0] + m[4] * q[1] + m[8] * q[2];
    float y = m[1] * q[0] + m[5] * q[1] + m[9] * q[2];
    float z = -(m[2] * q[0] + m[6] * q[1] + m[10] * q[2]); /* depth along the view axis */
    if (z + r < near) return 0;
    float sx[2] = {-x, x}, sy[2] = {-y, y};
    for (int k = 0; k < 2; k++) {
        float a = tan4[k];
        if ((sx[k] - a * z) > r * sqrtf(1.0f + a * a)) return 0;
        a = tan4[2 + k];
        if ((sy[k] - a * z) > r * sqrtf(1.0f + a * a)) return 0;
    }
    return 1;
}

double nrf_occgrid_mark_unseen(nrf_occgrid *g, const nrf_camera *cams, int n, float near) {
    int R = g->res;
    size_t n_cells = (size_t)R * R * R, seen = 0;
    if (n < 1) return 1.0;
    float *tan4 = nrf_alloc(sizeof(float) * 4 * (size_t)n);
    if (!tan4) return 1.0; /* nothing marked: every cell stays a candidate */
    for (int k = 0; k < n; k++) frustum_tangents(&cams[k], tan4 + 4 * k);
#pragma omp parallel for schedule(dynamic, 256) reduction(+ : seen)
    for (size_t i = 0; i < n_cells; i++) {
        int cx = (int)(i % (size_t)R), cy = (int)((i / (size_t)R) % (size_t)R),
            cz = (int)(i / ((size_t)R * R));
        float u[3] = {((float)cx + 0.5f) / (float)R, ((float)cy + 0.5f) / (float)R,
                      ((float)cz + 0.5f) / (float)R};
        float p[3], r2 = 0;
        nrf_space_from_unit(g->aabb, g->contract, u, p);
        for (int k = 0; k < 8; k++) {
            float uc[3] = {(float)(cx + (k & 1)) / (float)R, (float)(cy + (k >> 1 & 1)) / (float)R,
                           (float)(cz + (k >> 2)) / (float)R},
                  pc[3];
            nrf_space_from_unit(g->aabb, g->contract, uc, pc);
            float dx = pc[0] - p[0], dy = pc[1] - p[1], dz = pc[2] - p[2];
            float d2 = dx * dx + dy * dy + dz * dz;
            if (d2 > r2) r2 = d2;
        }
        float r = sqrtf(r2);
        int vis = 0;
        for (int k = 0; k < n && !vis; k++)
            vis = sphere_in_frustum(&cams[k], tan4 + 4 * k, near, p, r);
        if (vis) {
            seen++;
            if (g->density[i] < 0) g->density[i] = 0;
        } else {
            g->density[i] = -1.0f;
        }
    }
    nrf_free(tan4);
    /* the seen cells keep their bits (all set before the first update) */
    size_t occ = 0;
    for (size_t i = 0; i < n_cells; i++) {
        if (g->density[i] < 0) g->bits[i >> 3] &= (uint8_t) ~(1u << (i & 7));
        occ += (size_t)nrf_occgrid_test(g, (int)i);
    }
    nrf_occgrid_build_mip(g);
    g->occupied_frac = (double)occ / (double)n_cells;
    return (double)seen / (double)n_cells;
}

nrf_status nrf_occgrid_update(nrf_occgrid *g, nrf_density_fn fn, void *ctx, int all_cells,
                              int n_uniform, int n_occupied, float decay, float max_threshold,
                              int batch, nrf_rng *rng) {
    int R = g->res;
    size_t n_cells = (size_t)R * R * R;
    if (g->scratch_cap < batch) {
        nrf_free(g->pts);
        nrf_free(g->sig);
        nrf_free(g->cells);
        g->pts = nrf_alloc(sizeof(float) * 3 * (size_t)batch);
        g->sig = nrf_alloc(sizeof(float) * (size_t)batch);
        g->cells = nrf_alloc(sizeof(uint32_t) * (size_t)batch);
        if (!g->pts || !g->sig || !g->cells) {
            g->scratch_cap = 0;
            return nrf_fail(NRF_ERR_NOMEM, "occupancy grid: out of memory for updates");
        }
        g->scratch_cap = batch;
    }
    /* decay every cell once per update */
#pragma omp parallel for schedule(static)
    for (size_t i = 0; i < n_cells; i++)
        if (g->density[i] > 0) g->density[i] *= decay; /* unseen cells stay at -1 */
    size_t total = all_cells ? n_cells : (size_t)n_uniform + (size_t)n_occupied;
    size_t done = 0;
    /* the points are drawn by both cores, in chunks of their own random streams (the same
     * points whatever the thread count, and on every rank of a job) */
    enum { CHUNK = 1024 };
    uint64_t base = (uint64_t)nrf_rng_u32(rng) << 32 | nrf_rng_u32(rng);
    while (done < total) {
        int cnt = (int)(total - done < (size_t)batch ? total - done : (size_t)batch);
#pragma omp parallel for schedule(static)
        for (int c0 = 0; c0 < cnt; c0 += CHUNK) {
            nrf_rng cr;
            nrf_rng_init(&cr, base, (uint64_t)(done + (size_t)c0));
            int c1 = cnt - c0 < CHUNK ? cnt : c0 + CHUNK;
            for (int i = c0; i < c1; i++) {
                uint32_t cell;
                size_t j = done + (size_t)i;
                if (all_cells)
                    cell = (uint32_t)j;
                else if (j < (size_t)n_uniform)
                    cell = nrf_rng_below(&cr, (uint32_t)n_cells);
                else {
                    /* a random occupied cell: rejection sampling, bounded tries */
                    cell = nrf_rng_below(&cr, (uint32_t)n_cells);
                    for (int t = 0; t < 64 && !nrf_occgrid_test(g, (int)cell); t++)
                        cell = nrf_rng_below(&cr, (uint32_t)n_cells);
                }
                g->cells[i] = cell;
                int cx = (int)(cell % (uint32_t)R), cy = (int)((cell / (uint32_t)R) % (uint32_t)R),
                    cz = (int)(cell / ((uint32_t)R * R));
                float u[3] = {((float)cx + nrf_rng_f32(&cr)) / (float)R,
                              ((float)cy + nrf_rng_f32(&cr)) / (float)R,
                              ((float)cz + nrf_rng_f32(&cr)) / (float)R};
                nrf_space_from_unit(g->aabb, g->contract, u, g->pts + 3 * i);
            }
        }
        if (g->shared && nrf_dist_size() > 1) {
            size_t lo, hi;
            nrf_dist_split((size_t)cnt, nrf_dist_rank(), &lo, &hi);
            if (hi > lo) fn(ctx, (int)(hi - lo), g->pts + 3 * lo, g->sig + lo);
            NRF_TRY(nrf_dist_allgather(g->sig, (size_t)cnt));
        } else {
            fn(ctx, cnt, g->pts, g->sig);
        }
        for (int i = 0; i < cnt; i++) {
            float s = g->sig[i];
            if (!(s == s)) s = 0; /* NaN guard */
            float *dc = &g->density[g->cells[i]];
            if (*dc >= 0 && s > *dc) *dc = s;
        }
        done += (size_t)cnt;
    }
    /* the mean over the cells a training camera sees: counting the unseen ones (never
     * occupied) as zeros would lower the threshold below the whole untrained field at the start,
     * and every seen cell would stay occupied (on the fox: 11.6 dB of fog instead of 30) */
    double sum = 0;
    size_t seen = 0;
#pragma omp parallel for schedule(static) reduction(+ : sum, seen)
    for (size_t i = 0; i < n_cells; i++)
        if (g->density[i] >= 0) sum += g->density[i], seen++;
    float mean = seen ? (float)(sum / (double)seen) : 0.0f;
    nrf_occgrid_rebuild_bits(g, mean < max_threshold ? mean : max_threshold);
    return NRF_OK;
}

int nrf_ray_aabb(const float aabb[6], const float o[3], const float d[3], float *t0, float *t1) {
    float lo = -INFINITY, hi = INFINITY;
    for (int k = 0; k < 3; k++) {
        float inv = 1.0f / d[k];
        float a = (aabb[k] - o[k]) * inv, b = (aabb[k + 3] - o[k]) * inv;
        if (a > b) {
            float t = a;
            a = b;
            b = t;
        }
        if (a > lo) lo = a;
        if (b < hi) hi = b;
    }
    if (!(hi > lo) || hi < 0) return 0;
    *t0 = lo;
    *t1 = hi;
    return 1;
}

int nrf_occgrid_march(const nrf_occgrid *g, const float o[3], const float d[3], float t_start,
                      float far, float dt, float cone, float dt_max, int max_out, float *t_out,
                      float *dt_out, float *t_next) {
    int R = g->res, n = 0;
    float t = t_start;
    if (g->contract || cone > 0) {
        /* contracted cells are not boxes in world space, and the steps are not a lattice: the
         * occupancy is tested step by step, but from an empty cell (the largest of the coarse
         * levels around the sample) the steps that cannot leave it are taken without a test:
         * the cell lies at least delta grid units away (max norm), and the ray moves at most
         * `rate` grid units per unit of t (contracted: the contraction is 4/3-Lipschitz in the
         * max norm). The ray in units of the inner box, y = yo + t yd, costs one division a
         * test (the contraction's, as nrf_space_to_unit). */
        float yo[3], yd[3], q = 0.25f * (float)R, rate = 0;
        for (int k = 0; k < 3; k++) {
            if (g->contract) {
                float h = 0.5f * (g->aabb[k + 3] - g->aabb[k]);
                yo[k] = (o[k] - (g->aabb[k] + h)) / h;
                yd[k] = d[k] / h;
                float r = q * (4.0f / 3.0f) * fabsf(yd[k]);
                rate = r > rate ? r : rate;
            } else {
                float r = fabsf(d[k]) * (float)R / (g->aabb[k + 3] - g->aabb[k]);
                rate = r > rate ? r : rate;
            }
        }
        while (t < far) {
            float u[3]; /* grid units */
            if (g->contract) {
                float y0 = yo[0] + t * yd[0], y1 = yo[1] + t * yd[1], y2 = yo[2] + t * yd[2];
                float a0 = fabsf(y0), a1 = fabsf(y1), a2 = fabsf(y2);
                float m = a0 > a1 ? a0 : a1;
                m = m > a2 ? m : a2;
                float s = m > 1.0f ? (2.0f - 1.0f / m) / m : 1.0f;
                u[0] = (y0 * s + 2.0f) * q, u[1] = (y1 * s + 2.0f) * q, u[2] = (y2 * s + 2.0f) * q;
                if (u[0] < 0.0f || u[1] < 0.0f || u[2] < 0.0f) break;
            } else { /* nrf_occgrid_cell_of's */
                for (int k = 0; k < 3; k++) {
                    float p = o[k] + t * d[k];
                    float v = (p - g->aabb[k]) / (g->aabb[k + 3] - g->aabb[k]);
                    if (v < 0.0f) goto end_cone;
                    u[k] = v * (float)R;
                }
            }
            int c[3] = {(int)u[0], (int)u[1], (int)u[2]};
            if (c[0] >= R || c[1] >= R || c[2] >= R) break;
            int cell = c[0] + R * (c[1] + R * c[2]);
            float s = nrf_march_dt(t, dt, cone, dt_max);
            if (nrf_occgrid_test(g, cell)) {
                if (n == max_out) {
                    *t_next = t;
                    return n;
                }
                if (dt_out) dt_out[n] = s;
                t_out[n++] = t;
                t += s;
                continue;
            }
            int l = 0;
            while (l < g->mip_levels) {
                int Rl = R >> (l + 1);
                size_t qi =
                    (size_t)(c[0] >> (l + 1)) +
                    (size_t)Rl * ((size_t)(c[1] >> (l + 1)) + (size_t)Rl * (c[2] >> (l + 1)));
                if (g->mip[g->mip_off[l + 1] + qi]) break;
                l++;
            }
            float delta = INFINITY;
            for (int k = 0; k < 3; k++) {
                float lo = (float)((c[k] >> l) << l), a = u[k] - lo,
                      b = lo + (float)(1 << l) - u[k];
                a = a < b ? a : b;
                delta = a < delta ? a : delta;
            }
            float t_safe = t + 0.999f * delta / rate;
            t += s;
            while (t < t_safe && t < far) t += nrf_march_dt(t, dt, cone, dt_max);
        }
    end_cone:
        *t_next = INFINITY;
        return n;
    }
    float cs[3], inv[3];
    for (int k = 0; k < 3; k++) {
        cs[k] = (g->aabb[k + 3] - g->aabb[k]) / (float)R;
        inv[k] = 1.0f / d[k];
    }
    while (t < far) {
        float p[3] = {o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]};
        int c[3]; /* nrf_occgrid_cell_of's cell */
        for (int k = 0; k < 3; k++) {
            float u = (p[k] - g->aabb[k]) / (g->aabb[k + 3] - g->aabb[k]);
            c[k] = (int)(u * (float)R);
            if (u < 0.0f || c[k] >= R) goto out;
        }
        int cell = c[0] + R * (c[1] + R * c[2]);
        if (nrf_occgrid_test(g, cell)) {
            if (n == max_out) {
                *t_next = t;
                return n;
            }
            if (dt_out) dt_out[n] = dt;
            t_out[n++] = t;
            t += dt;
            continue;
        }
        /* the largest empty cell around p among the coarse levels */
        int l = 0;
        while (l < g->mip_levels) {
            int Rl = R >> (l + 1);
            size_t q = (size_t)(c[0] >> (l + 1)) +
                       (size_t)Rl * ((size_t)(c[1] >> (l + 1)) + (size_t)Rl * (c[2] >> (l + 1)));
            if (g->mip[g->mip_off[l + 1] + q]) break;
            l++;
        }
        /* skip to the exit of that empty cell, then on to the next step of the dt lattice */
        float t_exit = INFINITY;
        for (int k = 0; k < 3; k++) {
            if (d[k] == 0.0f) continue;
            int lo = (c[k] >> l) << l;
            float bound = g->aabb[k] + cs[k] * (float)(d[k] > 0 ? lo + (1 << l) : lo);
            float te = (bound - o[k]) * inv[k];
            if (te > t && te < t_exit) t_exit = te;
        }
        if (!(t_exit < INFINITY)) break;
        float steps = ceilf((t_exit - t) / dt);
        t += (steps < 1.0f ? 1.0f : steps) * dt;
    }
out:
    *t_next = INFINITY;
    return n;
}
