/* The fast path: spherical harmonics, the occupancy grid and marcher against a dense
 * reference renderer, and the whole ngp field's gradient. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "field/field.h"
#include "field/sh.h"
#include "render/march.h"
#include "render/occgrid.h"
#include "render/volume.h"
#include "scene/space.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Orthonormality of the 16 real SH functions, by quadrature on a Fibonacci sphere: an
 * independent check of every constant and polynomial. */
static void test_sh_orthonormal(void **state) {
    (void)state;
    enum { N = 200000 };
    float *dir = malloc(sizeof(float) * 3 * N), *y = malloc(sizeof(float) * 16 * N);
    for (int i = 0; i < N; i++) {
        double z = 1 - (2.0 * i + 1) / N, r = sqrt(1 - z * z), ph = i * 2.399963229728653;
        dir[3 * i] = (float)(r * cos(ph)), dir[3 * i + 1] = (float)(r * sin(ph)),
                dir[3 * i + 2] = (float)z;
    }
    nrf_sh4_encode(y, 16, dir, N);
    for (int a = 0; a < 16; a++)
        for (int b = a; b < 16; b++) {
            double s = 0;
            for (int i = 0; i < N; i++) s += (double)y[16 * i + a] * y[16 * i + b];
            s *= 4 * M_PI / N;
            assert_float_equal(s, a == b ? 1.0 : 0.0, 2e-3);
        }
    free(dir);
    free(y);
}

static void test_sh_backward(void **state) {
    (void)state;
    float d[3] = {0.3f, -0.5f, 0.81f}, g[16], out_p[16], out_m[16], dd[3];
    for (int k = 0; k < 16; k++) g[k] = 0.1f * (float)(k - 7);
    nrf_sh4_backward(dd, d, g, 16, 1);
    for (int c = 0; c < 3; c++) {
        float h = 1e-2f, dp[3], dm[3];
        memcpy(dp, d, sizeof d);
        memcpy(dm, d, sizeof d);
        dp[c] += h, dm[c] -= h;
        nrf_sh4_encode(out_p, 16, dp, 1);
        nrf_sh4_encode(out_m, 16, dm, 1);
        double fd = 0;
        for (int k = 0; k < 16; k++) fd += g[k] * ((double)out_p[k] - out_m[k]) / (2 * h);
        assert_float_equal(dd[c], fd, 2e-3);
    }
}

/* ---- an analytic field: a soft ball of radius 0.6 at (0.1, 0, 0) ---- */
typedef struct {
    nrf_field base;
} ball_field;

static float ball_sigma(const float *p) {
    float x = p[0] - 0.1f, y = p[1], z = p[2], r = sqrtf(x * x + y * y + z * z);
    return r < 0.6f ? 40.0f * (0.6f - r) / 0.6f + 5.0f : 0.0f;
}
static void ball_destroy(nrf_field *f) {
    free(f);
}
static nrf_status ball_reserve(nrf_field *f, int n) {
    (void)f, (void)n;
    return NRF_OK;
}
static void ball_init(nrf_field *f, float *p, nrf_rng *r) {
    (void)f, (void)p, (void)r;
}
static void ball_forward(nrf_field *f, const float *P, int n, const float *x, const float *d,
                         float *sigma, float *rgb) {
    (void)f, (void)P;
    for (int i = 0; i < n; i++) {
        sigma[i] = ball_sigma(x + 3 * i);
        rgb[3 * i] = 0.5f + 0.5f * d[3 * i];
        rgb[3 * i + 1] = 0.5f + 0.4f * sinf(6 * x[3 * i + 2]);
        rgb[3 * i + 2] = 0.3f;
    }
}
static void ball_density(nrf_field *f, const float *P, int n, const float *x, float *sigma) {
    (void)f, (void)P;
    for (int i = 0; i < n; i++) sigma[i] = ball_sigma(x + 3 * i);
}
static void ball_backward(nrf_field *f, const float *p, float *dp, int n, const float *ds,
                          const float *dc) {
    (void)f, (void)p, (void)dp, (void)n, (void)ds, (void)dc;
}
static const nrf_field_ops ball_ops = {"ball",       ball_destroy,  ball_reserve, ball_init,
                                       ball_forward, ball_backward, ball_density};

static void ball_cb(void *ctx, int n, const float *xyz, float *sigma) {
    nrf_field *f = ctx;
    f->ops->density(f, NULL, n, xyz, sigma);
}

static void test_march_matches_dense(void **state) {
    (void)state;
    ball_field *bf = calloc(1, sizeof *bf);
    bf->base.ops = &ball_ops;
    float aabb[6] = {-1, -1, -1, 1, 1, 1};
    nrf_march m;
    float dt = 2.0f * 1.7320508f / 1024.0f;
    assert_int_equal(
        nrf_march_init(&m, &bf->base, aabb, 64, 0, 0.5f, 5.0f, dt, 0.0f, 4096, 1 << 16), NRF_OK);
    nrf_rng rng;
    nrf_rng_init(&rng, 1, 1);
    /* repeated updates (as in training) let every boundary cell see a point inside the ball */
    for (int u = 0; u < 24; u++)
        assert_int_equal(
            nrf_occgrid_update(&m.grid, ball_cb, &bf->base, 1, 0, 0, 0.95f, 0.01f / dt, 8192, &rng),
            NRF_OK);
    /* the ball covers 4/3 pi 0.6^3 / 8 = 11% of the box: the grid must see about that */
    assert_true(m.grid.occupied_frac > 0.08 && m.grid.occupied_frac < 0.16);
    enum { R = 400 };
    float o[3 * R], d[3 * R], rgb[3 * R], depth[R], opac[R], bg[3] = {1, 1, 1};
    for (int i = 0; i < R; i++) {
        float u = -0.9f + 1.8f * (float)(i % 20) / 19, v = -0.9f + 1.8f * (float)(i / 20) / 19;
        float dir[3] = {u * 0.3f, v * 0.3f, -1}, n = sqrtf(dir[0] * dir[0] + dir[1] * dir[1] + 1);
        o[3 * i] = 0, o[3 * i + 1] = 0, o[3 * i + 2] = 3;
        for (int k = 0; k < 3; k++) d[3 * i + k] = dir[k] / n;
    }
    assert_int_equal(nrf_march_render(&m, NULL, R, o, d, bg, rgb, depth, opac), NRF_OK);
    /* dense reference: 20000 stratified samples over [0.5, 5], no grid, no early stop */
    enum { S = 20000 };
    float *t = malloc(sizeof(float) * S), *del = malloc(sizeof(float) * S),
          *sg = malloc(sizeof(float) * S), *col = malloc(sizeof(float) * 3 * S),
          *x = malloc(sizeof(float) * 3 * S), *dr = malloc(sizeof(float) * 3 * S);
    double max_err = 0;
    int hits = 0;
    for (int i = 0; i < R; i++) {
        for (int j = 0; j < S; j++) {
            t[j] = 0.5f + 4.5f * (j + 0.5f) / S;
            del[j] = 4.5f / S;
            for (int k = 0; k < 3; k++) x[3 * j + k] = o[3 * i + k] + t[j] * d[3 * i + k];
            memcpy(dr + 3 * j, d + 3 * i, sizeof(float) * 3);
        }
        ball_forward(&bf->base, NULL, S, x, dr, sg, col);
        float ref[3], rd, ra;
        nrf_composite_forward(S, sg, col, t, del, bg, ref, &rd, &ra, NULL);
        for (int c = 0; c < 3; c++) {
            double e = fabs(ref[c] - rgb[3 * i + c]);
            if (e > max_err) max_err = e;
        }
        assert_float_equal(opac[i], ra, 2e-2);
        if (ra > 0.5f) hits++;
    }
    assert_true(hits > 50);
    assert_true(max_err < 2e-2);
    /* the training path (jittered, no early stop) agrees too */
    float bgs[3 * R];
    for (int i = 0; i < 3 * R; i++) bgs[i] = 1.0f;
    int ns = nrf_march_forward_train(&m, NULL, R, o, d, bgs, 7);
    assert_true(ns > 0);
    for (int i = 0; i < 3 * R; i++) assert_float_equal(m.rgb[i], rgb[i], 3e-2);
    free(t), free(del), free(sg), free(col), free(x), free(dr);
    nrf_march_free(&m);
    free(bf);
}

static void test_march_skips_empty_space(void **state) {
    (void)state;
    float aabb[6] = {-1, -1, -1, 1, 1, 1};
    nrf_occgrid g;
    assert_int_equal(nrf_occgrid_init(&g, 32, aabb, 0), NRF_OK);
    memset(g.density, 0, sizeof(float) * 32 * 32 * 32);
    /* one occupied cell at the centre */
    int c = 16 + 32 * (16 + 32 * 16);
    g.density[c] = 100;
    nrf_occgrid_rebuild_bits(&g, 1.0f);
    float o[3] = {-2, 1.0f / 32 + 0.001f, 1.0f / 32 + 0.001f}, d[3] = {1, 0, 0}, t[64], tn;
    float dt = 0.01f;
    int n = nrf_occgrid_march(&g, o, d, 1.0f, 3.0f, dt, 0.0f, dt, 64, t, NULL, &tn);
    /* the cell spans x in [0, 1/16]: about 6 steps of 0.01, all inside it */
    assert_true(n >= 5 && n <= 7);
    for (int i = 0; i < n; i++) {
        float x = o[0] + t[i] * d[0];
        assert_true(x >= 0.0f && x <= 1.0f / 16 + 1e-5f);
    }
    nrf_occgrid_free(&g);
}

/* ---- a uniform fog: density everywhere, as an untrained field has ---- */
static void fog_forward(nrf_field *f, const float *P, int n, const float *x, const float *d,
                        float *sigma, float *rgb) {
    (void)f, (void)P, (void)x, (void)d;
    for (int i = 0; i < n; i++)
        sigma[i] = 10.0f, rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = 0.5f;
}
static void fog_density(nrf_field *f, const float *P, int n, const float *x, float *sigma) {
    (void)f, (void)P, (void)x;
    for (int i = 0; i < n; i++) sigma[i] = 10.0f;
}
static const nrf_field_ops fog_ops = {"fog",       ball_destroy,  ball_reserve, ball_init,
                                      fog_forward, ball_backward, fog_density};

/* Four training cameras on the x and y axes look at the origin through narrow frusta; a
 * held-out camera above looks down through space none of them sees. However dense the field
 * is there, the grid keeps that space empty: rays through it take no sample and render the
 * background, while rays through the seen column still do. Bounded and contracted grids. */
static void unseen_space(int contract) {
    ball_field *ff = calloc(1, sizeof *ff);
    ff->base.ops = &fog_ops;
    float aabb[6] = {-1, -1, -1, 1, 1, 1};
    nrf_march m;
    float dt = 2.0f * 1.7320508f / 1024.0f;
    assert_int_equal(nrf_march_init(&m, &ff->base, aabb, 32, contract, 0.05f,
                                    contract ? 50.0f : 6.0f, dt, contract ? 1.0f / 128 : 0.0f, 4096,
                                    1 << 18),
                     NRF_OK);
    nrf_camera cams[4];
    const float eyes[4][3] = {{3, 0, 0}, {-3, 0, 0}, {0, 3, 0}, {0, -3, 0}};
    const float target[3] = {0, 0, 0}, up[3] = {0, 0, 1};
    for (int k = 0; k < 4; k++) {
        memset(&cams[k], 0, sizeof cams[k]);
        cams[k].w = cams[k].h = 64;
        cams[k].fx = cams[k].fy = 32.0f / 0.08f; /* half-angle atan(0.08): 4.6 degrees */
        cams[k].cx = cams[k].cy = 32.0f;
        nrf_camera_look_at(&cams[k], eyes[k], target, up);
    }
    double seen = nrf_occgrid_mark_unseen(&m.grid, cams, 4, 0.05f);
    assert_true(seen > 0.01 && seen < 0.8);
    nrf_rng rng;
    nrf_rng_init(&rng, 3, 3);
    for (int u = 0; u < 4; u++)
        assert_int_equal(
            nrf_occgrid_update(&m.grid, ball_cb, &ff->base, 1, 0, 0, 0.95f, 0.01f / dt, 8192, &rng),
            NRF_OK);
    assert_true(m.grid.occupied_frac > 0.0005 && m.grid.occupied_frac <= seen + 1e-9);
    /* cells on a training camera's axis are seen and occupied; the origin's too */
    const float on_axis[2][3] = {{0, 0, 0}, {0.7f, 0, 0}};
    for (int k = 0; k < 2; k++) {
        int c = nrf_occgrid_cell_of(&m.grid, on_axis[k]);
        assert_true(c >= 0 && nrf_occgrid_test(&m.grid, c));
    }
    /* the held-out camera at (0, 0, 3): a ray towards (0.6, 0.6, 0) crosses no frustum, a ray
     * towards the origin crosses all four */
    float o[6] = {0, 0, 3, 0, 0, 3}, d[6] = {0.6f, 0.6f, -3, 0, 0, -1};
    float nd = sqrtf(0.72f + 9.0f);
    for (int k = 0; k < 3; k++) d[k] /= nd;
    float t[4096], tn;
    /* to where it leaves the inner box (z = -1): beyond, the contracted cells grow as large as
     * their distance and some camera sees each of them */
    float t_in = 2.0f * nd / 3.0f + 0.01f, t_out = 4.0f * nd / 3.0f - 0.01f;
    int n_unseen = nrf_occgrid_march(&m.grid, o, d, contract ? 0.05f : t_in, t_out, dt,
                                     contract ? 1.0f / 128 : 0.0f, 1.0f, 4096, t, NULL, &tn);
    int n_seen = nrf_occgrid_march(&m.grid, o + 3, d + 3, contract ? 0.05f : 2.01f, 6.0f, dt,
                                   contract ? 1.0f / 128 : 0.0f, 1.0f, 4096, t, NULL, &tn);
    assert_int_equal(n_unseen, 0);
    assert_true(n_seen > 10);
    float rgb[6], depth[2], opac[2], bg[3] = {1, 1, 1};
    assert_int_equal(nrf_march_render(&m, NULL, 2, o, d, bg, rgb, depth, opac), NRF_OK);
    if (contract) {
        /* whatever the ray gathers lies beyond the inner box */
        assert_true(opac[0] < 1e-6f || depth[0] > t_out);
    } else {
        assert_true(opac[0] < 1e-6f);
        for (int c = 0; c < 3; c++) assert_float_equal(rgb[c], 1.0f, 1e-6f);
    }
    assert_true(opac[1] > 0.5f);
    nrf_march_free(&m);
    free(ff);
}

static void test_unseen_space_is_empty(void **state) {
    (void)state;
    unseen_space(0);
}

static void test_unseen_space_is_empty_contracted(void **state) {
    (void)state;
    unseen_space(1);
}

/* Whole ngp field: backward against central differences of the float forward (a wiring
 * check across hash grid, both MLPs and the exp/sigmoid heads). */
static void ngp_field_grad(int contract, int bake) {
    nrf_ngp_shape sh = {4, 2, 10, 4, 32, 16, {-1, -1, -1, 1, 1, 1}, contract, 0, bake};
    nrf_field *f = nrf_ngp_create(&sh);
    assert_non_null(f);
    enum { N = 6 };
    assert_int_equal(f->ops->reserve(f, N), NRF_OK);
    size_t np = f->n_params, ng = nrf_ngp_grid_params(f);
    float *P = calloc(np, sizeof(float)), *dP = calloc(np, sizeof(float));
    nrf_rng rng;
    nrf_rng_init(&rng, 5, 5);
    f->ops->init_params(f, P, &rng);
    for (size_t i = 0; i < ng; i++) P[i] = 0.5f * (nrf_rng_f32(&rng) - 0.5f); /* live grid */
    float x[3 * N], d[3 * N], sg[N], rgb[3 * N], ws[N], wc[3 * N], dif[3 * N], wd[3 * N];
    /* bakeable: the loss also reads the diffuse colour (d_diffuse through the aux) */
    nrf_field_aux aux = {.diffuse = dif, .d_diffuse = wd};
    f->aux = bake ? &aux : NULL;
    memset(dif, 0, sizeof dif);
    for (int i = 0; i < N; i++) {
        /* contracted: half the points lie outside the inner box */
        float span = contract ? 4.0f : 1.6f;
        for (int k = 0; k < 3; k++) x[3 * i + k] = span * (nrf_rng_f32(&rng) - 0.5f);
        float v[3] = {nrf_rng_f32(&rng) - 0.5f, nrf_rng_f32(&rng) - 0.5f, 0.5f};
        float n = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        for (int k = 0; k < 3; k++) d[3 * i + k] = v[k] / n;
        ws[i] = 0.01f * (nrf_rng_f32(&rng) - 0.5f);
        for (int k = 0; k < 3; k++) wc[3 * i + k] = nrf_rng_f32(&rng) - 0.5f;
        for (int k = 0; k < 3; k++) wd[3 * i + k] = bake ? nrf_rng_f32(&rng) - 0.5f : 0.0f;
    }
    f->ops->forward(f, P, N, x, d, sg, rgb);
    f->ops->backward(f, P, dP, N, ws, wc);
    int checked = 0, nonzero = 0;
    for (size_t i = 0; i < np; i += 1 + np / 500) {
        float sv = P[i];
        double lp = 0, lm = 0;
        float h = 1e-3f;
        P[i] = sv + h;
        f->ops->forward(f, P, N, x, d, sg, rgb);
        for (int s = 0; s < N; s++) {
            lp += ws[s] * sg[s];
            for (int k = 0; k < 3; k++)
                lp += wc[3 * s + k] * rgb[3 * s + k] + wd[3 * s + k] * dif[3 * s + k];
        }
        P[i] = sv - h;
        f->ops->forward(f, P, N, x, d, sg, rgb);
        for (int s = 0; s < N; s++) {
            lm += ws[s] * sg[s];
            for (int k = 0; k < 3; k++)
                lm += wc[3 * s + k] * rgb[3 * s + k] + wd[3 * s + k] * dif[3 * s + k];
        }
        P[i] = sv;
        double fd = (lp - lm) / (2 * h);
        assert_float_equal(dP[i], fd, 2e-3 + 2e-2 * fabs(fd));
        checked++;
        if (fabs(fd) > 1e-4) nonzero++;
    }
    assert_true(checked > 200 && nonzero > 20);
    if (bake) {
        /* the diffuse colour and features do not depend on the direction; the view MLP on
         * one sample's diffuse and features gives that sample's colour */
        float dif2[3 * N], ft[NRF_BAKE_FEAT * N], ft2[NRF_BAKE_FEAT * N], d2[3 * N];
        for (int i = 0; i < N; i++)
            d2[3 * i] = d[3 * i + 2], d2[3 * i + 1] = -d[3 * i], d2[3 * i + 2] = d[3 * i + 1];
        aux.feat = ft;
        f->ops->forward(f, P, N, x, d, sg, rgb);
        aux.diffuse = dif2, aux.feat = ft2;
        float rgb2[3 * N];
        f->ops->forward(f, P, N, x, d2, sg, rgb2);
        assert_memory_equal(dif, dif2, sizeof dif);
        assert_memory_equal(ft, ft2, sizeof ft);
        nrf_view_mlp vm;
        assert_int_equal(nrf_ngp_view_mlp(f, P, NULL, &vm), NRF_OK);
        double maxe = 0, maxv = 0;
        for (int i = 0; i < N; i++) {
            float c[3];
            nrf_view_mlp_eval(&vm, dif + 3 * i, ft + NRF_BAKE_FEAT * i, d + 3 * i, c);
            for (int k = 0; k < 3; k++) {
                maxe = fmax(maxe, fabs(c[k] - rgb[3 * i + k]));
                maxv = fmax(maxv, fabs(rgb[3 * i + k] - rgb2[3 * i + k]));
            }
        }
        assert_true(maxe < 1e-5);
        assert_true(maxv > 1e-4); /* the colour itself does depend on the direction */
        f->aux = NULL;
    } else {
        nrf_view_mlp vm;
        assert_int_equal(nrf_ngp_view_mlp(f, P, NULL, &vm), NRF_ERR_ARG);
        assert_int_equal(f->diffuse_feat, 0);
    }
    free(P);
    free(dP);
    nrf_field_destroy(f);
}

static void test_ngp_field_grad(void **state) {
    (void)state;
    ngp_field_grad(0, 0);
}

static void test_ngp_field_grad_contracted(void **state) {
    (void)state;
    ngp_field_grad(1, 0);
}

/* The bake-friendly colour head (train --bakeable): the same check with a loss on the diffuse
 * colour too, which must be view-independent. */
static void test_ngp_field_grad_bakeable(void **state) {
    (void)state;
    ngp_field_grad(0, 1);
    ngp_field_grad(1, 1);
}

/* The contraction maps all of space into the unit cube, is the identity (up to the affine map)
 * inside the inner box, and nrf_space_from_unit inverts it. */
static void test_space_contraction(void **state) {
    (void)state;
    float aabb[6] = {-1, 0, -2, 1, 2, 2};
    nrf_rng rng;
    nrf_rng_init(&rng, 9, 9);
    for (int i = 0; i < 2000; i++) {
        float p[3], u[3], q[3];
        float r = i < 1000 ? 1.0f : 50.0f;
        for (int k = 0; k < 3; k++)
            p[k] = 0.5f * (aabb[k] + aabb[k + 3]) +
                   r * (nrf_rng_f32(&rng) - 0.5f) * (aabb[k + 3] - aabb[k]);
        nrf_space_to_unit(aabb, 1, p, u);
        for (int k = 0; k < 3; k++) assert_true(u[k] > 0.0f && u[k] < 1.0f);
        nrf_space_from_unit(aabb, 1, u, q);
        for (int k = 0; k < 3; k++) assert_float_equal(q[k], p[k], 1e-3f * (1 + fabsf(p[k])));
        if (i < 1000) /* inside the inner box: the middle half of the unit cube, linearly */
            for (int k = 0; k < 3; k++)
                assert_float_equal(u[k], 0.25f + 0.5f * (p[k] - aabb[k]) / (aabb[k + 3] - aabb[k]),
                                   1e-5f);
    }
}

/* In contracted mode rays run from near to far with steps clamp(t * cone, dt, dt_max). */
static void test_march_cone_steps(void **state) {
    (void)state;
    float aabb[6] = {-1, -1, -1, 1, 1, 1};
    nrf_occgrid g;
    assert_int_equal(nrf_occgrid_init(&g, 32, aabb, 1), NRF_OK); /* all occupied */
    float o[3] = {0, 0, 0}, d[3] = {0, 0, 1}, t[4096], dts[4096], tn;
    float dt = 0.01f, cone = 1.0f / 64, dt_max = 0.5f;
    int n = nrf_occgrid_march(&g, o, d, 0.05f, 100.0f, dt, cone, dt_max, 4096, t, dts, &tn);
    assert_true(n > 100 && n < 4096);
    for (int i = 0; i < n; i++) {
        float want = nrf_march_dt(t[i], dt, cone, dt_max);
        assert_float_equal(dts[i], want, 1e-6f);
        if (i > 0) assert_float_equal(t[i] - t[i - 1], dts[i - 1], 1e-4f * (1 + t[i]));
    }
    assert_true(t[n - 1] < 100.0f && t[n - 1] + dts[n - 1] >= 100.0f - 1e-3f);
    nrf_occgrid_free(&g);
}

/* The contracted march (the ray in inner-box units, one division a step) keeps the samples of
 * the reference: a step at a time through nrf_occgrid_cell_of (nrf_space_to_unit). Rounding may
 * put a point on a cell face into its neighbour: at most 1 in 10^4 of the steps may differ. */
static void test_march_contracted_matches_reference(void **state) {
    (void)state;
    float aabb[6] = {-1, -0.5f, -2, 1, 1.5f, 2};
    nrf_occgrid g;
    assert_int_equal(nrf_occgrid_init(&g, 64, aabb, 1), NRF_OK);
    nrf_rng rng;
    nrf_rng_init(&rng, 5, 5);
    int R = g.res, cells = R * R * R;
    for (int c = 0; c < cells; c++) /* about a third of the cells occupied, in blobs */
        if (nrf_rng_f32(&rng) > 0.67f || ((c % R) / 8 + (c / R % R) / 8) % 3 == 0)
            g.bits[c >> 3] |= (uint8_t)(1u << (c & 7));
        else
            g.bits[c >> 3] &= (uint8_t) ~(1u << (c & 7));
    nrf_occgrid_build_mip(&g);
    static float t[4096], tr[4096];
    long steps = 0, differ = 0;
    float dt = 0.004f, cone = 1.0f / 64, dt_max = 1.0f;
    for (int r = 0; r < 200; r++) {
        float o[3], d[3], n2 = 0, tn;
        for (int k = 0; k < 3; k++) {
            o[k] = 0.5f * (aabb[k] + aabb[k + 3]) + 1.5f * (nrf_rng_f32(&rng) - 0.5f);
            d[k] = nrf_rng_f32(&rng) - 0.5f;
            n2 += d[k] * d[k];
        }
        for (int k = 0; k < 3; k++) d[k] /= sqrtf(n2);
        int n = nrf_occgrid_march(&g, o, d, 0.05f, 150.0f, dt, cone, dt_max, 4096, t, NULL, &tn);
        int m = 0;
        for (float x = 0.05f; x < 150.0f; x += nrf_march_dt(x, dt, cone, dt_max), steps++) {
            float p[3] = {o[0] + x * d[0], o[1] + x * d[1], o[2] + x * d[2]};
            int cell = nrf_occgrid_cell_of(&g, p);
            if (cell < 0) break;
            if (nrf_occgrid_test(&g, cell) && m < 4096) tr[m++] = x;
        }
        int i = 0, j = 0;
        while (i < n || j < m) {
            if (i < n && j < m && t[i] == tr[j]) {
                i++, j++;
            } else if (j >= m || (i < n && t[i] < tr[j])) {
                i++, differ++;
            } else {
                j++, differ++;
            }
        }
    }
    fprintf(stderr, "contracted march: %ld of %ld steps differ from the reference\n", differ,
            steps);
    assert_true(steps > 50000); /* 98,800 */
    assert_true(differ * 10000 <= steps);
    nrf_occgrid_free(&g);
}

/* The bounded march jumps over the coarse levels' empty cells: its samples are those of a march
 * that tests every step of the dt lattice (up to the rounding of a sum of steps against t0 + j
 * dt), on a grid of a few blobs in empty space, the coarse levels all used. */
static void test_march_bounded_matches_reference(void **state) {
    (void)state;
    float aabb[6] = {-1, -0.5f, -2, 1, 1.5f, 2};
    nrf_occgrid g;
    assert_int_equal(nrf_occgrid_init(&g, 128, aabb, 0), NRF_OK);
    assert_int_equal(g.mip_levels, 5);
    nrf_rng rng;
    nrf_rng_init(&rng, 7, 7);
    int R = g.res;
    float ctr[6][4];
    for (int b = 0; b < 6; b++) {
        for (int k = 0; k < 3; k++) ctr[b][k] = (float)R * nrf_rng_f32(&rng);
        ctr[b][3] = 3.0f + 10.0f * nrf_rng_f32(&rng);
    }
    for (int z = 0; z < R; z++)
        for (int y = 0; y < R; y++)
            for (int x = 0; x < R; x++) {
                int c = x + R * (y + R * z), on = 0;
                for (int b = 0; b < 6; b++) {
                    float dx = x - ctr[b][0], dy = y - ctr[b][1], dz = z - ctr[b][2];
                    on |= dx * dx + dy * dy + dz * dz < ctr[b][3] * ctr[b][3] &&
                          nrf_rng_f32(&rng) < 0.7f;
                }
                g.density[c] = on ? 10.0f : 0.0f;
            }
    nrf_occgrid_rebuild_bits(&g, 1.0f);
    assert_true(g.occupied_frac > 0.001 && g.occupied_frac < 0.2);
    static float t[8192];
    long ref = 0, differ = 0;
    float dt = 2.0f * 1.7320508f / 1024.0f;
    for (int r = 0; r < 2000; r++) {
        float o[3], d[3], n2 = 0, tn, t0, t1;
        for (int k = 0; k < 3; k++) {
            o[k] = 0.5f * (aabb[k] + aabb[k + 3]) + 6.0f * (nrf_rng_f32(&rng) - 0.5f);
            /* towards a blob (half the rays) or anywhere in the box */
            float aim = r % 2 ? aabb[k] + (aabb[k + 3] - aabb[k]) * ctr[r / 2 % 6][k] / (float)R
                              : aabb[k] + (aabb[k + 3] - aabb[k]) * nrf_rng_f32(&rng);
            d[k] = aim + 0.05f * (nrf_rng_f32(&rng) - 0.5f) - o[k];
            n2 += d[k] * d[k];
        }
        for (int k = 0; k < 3; k++) d[k] /= sqrtf(n2);
        if (!nrf_ray_aabb(aabb, o, d, &t0, &t1)) continue;
        t0 += 0.5f * dt;
        int n = nrf_occgrid_march(&g, o, d, t0, t1, dt, 0.0f, dt, 8192, t, NULL, &tn);
        int i = 0;
        for (int j = 0;; j++) {
            float x = t0 + (float)j * dt;
            if (x >= t1) break;
            float p[3] = {o[0] + x * d[0], o[1] + x * d[1], o[2] + x * d[2]};
            int cell = nrf_occgrid_cell_of(&g, p);
            if (cell < 0) break;
            if (!nrf_occgrid_test(&g, cell)) continue;
            ref++;
            while (i < n && t[i] < x - 0.25f * dt) i++, differ++; /* a sample the reference lacks */
            if (i < n && fabsf(t[i] - x) <= 0.25f * dt)
                i++;
            else
                differ++;
        }
        differ += n - i;
    }
    fprintf(stderr, "bounded march: %ld of %ld reference samples differ\n", differ, ref);
    assert_true(ref > 10000);
    assert_true(differ * 1000 <= ref);
    nrf_occgrid_free(&g);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sh_orthonormal),
        cmocka_unit_test(test_sh_backward),
        cmocka_unit_test(test_march_matches_dense),
        cmocka_unit_test(test_march_skips_empty_space),
        cmocka_unit_test(test_unseen_space_is_empty),
        cmocka_unit_test(test_unseen_space_is_empty_contracted),
        cmocka_unit_test(test_ngp_field_grad),
        cmocka_unit_test(test_ngp_field_grad_contracted),
        cmocka_unit_test(test_ngp_field_grad_bakeable),
        cmocka_unit_test(test_space_contraction),
        cmocka_unit_test(test_march_cone_steps),
        cmocka_unit_test(test_march_contracted_matches_reference),
        cmocka_unit_test(test_march_bounded_matches_reference),
    };
    return nrf_run_tests(tests, NULL, NULL);
}
