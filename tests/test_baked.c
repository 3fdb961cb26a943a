/* Baking (export/bake.c) and the baked renderer (render/baked.c): the lattice against the field
 * it was baked from at its points, the SIMD lookup and view MLP against their scalar
 * references, the baked render of a trained model against its neural render, and broken
 * assets refused. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/cpu.h"
#include "core/fs.h"
#include "core/log.h"
#include "core/rng.h"
#include "eval/metrics.h"
#include "export/bake.h"
#include "model/arch_baked.h"
#include "render/occgrid.h"
#include "scene/space.h"
#include "scene/synth.h"
#include "train/train.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static char g_dir[256];
static nrf_model g_m; /* a bakeable ngp model trained on the synthetic scene */
static nrf_dataset g_test;

static void small(nrf_config *c) {
    nrf_config_default(c, "ngp");
    c->levels = 8, c->log2_table = 14, c->finest_res = 256, c->target_samples = 16384;
    c->grid_res = 32;
    c->steps = 300;
    c->seed = 3;
    c->bakeable = 1;
    c->background = NRF_BG_WHITE;
}

static int setup(void **state) {
    (void)state;
    snprintf(g_dir, sizeof g_dir, "/tmp/nrf_test_baked_XXXXXX");
    if (!mkdtemp(g_dir)) return -1;
    nrf_synth_opts so;
    nrf_synth_opts_default(&so);
    so.width = so.height = 48;
    so.n_train = 24;
    so.n_val = 1;
    so.n_test = 2;
    char data[512];
    snprintf(data, sizeof data, "%s/data", g_dir);
    if (nrf_mkdirs(data) != NRF_OK || nrf_synth_write(data, &so) != NRF_OK) return -1;
    nrf_log_set_quiet(1);
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = "train";
    nrf_dataset ds;
    if (nrf_dataset_load_blender(&ds, data, &lo) != NRF_OK) return -1;
    lo.split = "test";
    if (nrf_dataset_load_blender(&g_test, data, &lo) != NRF_OK) return -1;
    nrf_config c;
    small(&c);
    if (nrf_model_create(&g_m, &c, NRF_GEOM(ds.near, ds.far, ds.aabb, 0, 0), 1) != NRF_OK)
        return -1;
    nrf_model_init_params(&g_m, c.seed);
    nrf_train_job job;
    memset(&job, 0, sizeof job);
    job.t_start = nrf_now();
    job.quiet = 1;
    char run[600];
    snprintf(run, sizeof run, "%s/run", g_dir);
    job.out_dir = run;
    nrf_status s = nrf_train_run(&g_m, &ds, &job);
    nrf_dataset_free(&ds);
    return s == NRF_OK ? 0 : -1;
}

static int teardown(void **state) {
    (void)state;
    nrf_model_free(&g_m);
    nrf_dataset_free(&g_test);
    char cmd[600];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", g_dir);
    return system(cmd) == 0 ? 0 : -1;
}

/* At every point of every kept block the lattice holds the field's values up to the 8-bit
 * quantisation: colours and features within half a level, density within half a log step;
 * a point inside a cell of the model's occupancy grid that is empty holds no density (the
 * neural renderer never samples there). */
static void test_bake_matches_field_at_lattice_points(void **state) {
    (void)state;
    nrf_bake_opts bo = {64, 1.0f, 0.01f, 0, NULL, 0, NULL, 0, {0}, 0, 0, 0};
    nrf_baked b;
    assert_int_equal(nrf_bake(&g_m, &bo, &b), NRF_OK);
    assert_true(b.nb > 0);
    int rb = b.res / NRF_BAKED_BLOCK, n = 0; /* points checked */
    float *x = malloc(sizeof(float) * 3 * NRF_BAKED_PTS),
          *s = malloc(sizeof(float) * NRF_BAKED_PTS),
          *dif = malloc(sizeof(float) * 3 * NRF_BAKED_PTS),
          *ft = malloc(sizeof(float) * NRF_BAKE_FEAT * NRF_BAKED_PTS);
    double max_c = 0, max_l = 0;
    int dense = 0, masked = 0, masked_dense = 0;
    const nrf_occgrid *occ = nrf_model_occupancy(&g_m);
    assert_non_null(occ);
    for (int bi = 0; bi < rb * rb * rb; bi++) {
        if (b.index[bi] == NRF_BAKED_EMPTY) continue;
        int g0[3] = {bi % rb * 8, bi / rb % rb * 8, bi / rb / rb * 8};
        for (int p = 0; p < NRF_BAKED_PTS; p++) {
            float u[3] = {(float)(g0[0] + p % 9) / b.res, (float)(g0[1] + p / 9 % 9) / b.res,
                          (float)(g0[2] + p / 81) / b.res};
            nrf_space_from_unit(b.aabb, b.contract, u, x + 3 * p);
        }
        assert_int_equal(nrf_model_diffuse(&g_m, NRF_BAKED_PTS, x, s, dif, ft, 0), NRF_OK);
        for (int p = 0; p < NRF_BAKED_PTS; p++) {
            float g[3] = {(float)(g0[0] + p % 9), (float)(g0[1] + p / 9 % 9),
                          (float)(g0[2] + p / 81)},
                  ch[7];
            /* the cell's own corner: nudge inside the block so the lookup reads this block */
            for (int k = 0; k < 3; k++)
                if (p / (k == 0 ? 1 : k == 1 ? 9 : 81) % 9 == 8) g[k] -= 1e-6f * b.res;
            float sb = nrf_baked_lookup_ref(&b, g, ch), uo[3];
            /* the occupancy cells the point touches (two along an axis on a cell face) */
            nrf_space_to_unit(occ->aabb, occ->contract, x + 3 * p, uo);
            int lo[3], hi[3], sampled = 0;
            for (int k = 0; k < 3; k++) {
                float c = uo[k] * (float)occ->res;
                lo[k] = (int)floorf(c - 1e-3f), hi[k] = (int)floorf(c + 1e-3f);
                lo[k] = lo[k] < 0 ? 0 : lo[k], hi[k] = hi[k] >= occ->res ? occ->res - 1 : hi[k];
            }
            for (int z = lo[2]; z <= hi[2]; z++)
                for (int y = lo[1]; y <= hi[1]; y++)
                    for (int i = lo[0]; i <= hi[0]; i++)
                        sampled |= nrf_occgrid_test(occ, i + occ->res * (y + occ->res * z));
            if (!sampled) {
                masked++;
                masked_dense += s[p] > expf(b.log_lo) * 1.1f;
                assert_true(sb == 0);
                continue;
            }
            if (s[p] > expf(b.log_lo) * 1.1f && s[p] < expf(b.log_hi) * 0.9f) {
                max_l = fmax(max_l, fabs(log(sb) - log(s[p])));
                for (int c = 0; c < 3; c++) max_c = fmax(max_c, fabs(ch[c] - dif[3 * p + c]));
                for (int k = 0; k < NRF_BAKE_FEAT; k++)
                    max_c = fmax(max_c, fabs(ch[3 + k] - ft[NRF_BAKE_FEAT * p + k]));
                dense++;
            }
            n++;
        }
    }
    double half_log = 0.5 * (b.log_hi - b.log_lo) / 254;
    fprintf(stderr,
            "bake 64^3: %d blocks, %d points, %d dense; max colour error %.4f (bound "
            "%.4f), max log-density error %.4f (bound %.4f); %d points in empty cells of the "
            "occupancy grid (%d of them dense in the field) hold no density\n",
            b.nb, n, dense, max_c, 0.5 / 255 + 2e-3, max_l, half_log + 2e-2, masked, masked_dense);
    /* enough points for the checks below (not floors): measured 45930 and 2217 on 2026-12-24 */
    assert_true(dense > 100);
    assert_true(masked_dense > 100);
    assert_true(max_c <= 0.5 / 255 + 2e-3); /* plus the nudge's interpolation */
    assert_true(max_l <= half_log + 2e-2);
    free(x), free(s), free(dif), free(ft);
    nrf_baked_free(&b);
}

/* The AVX-512 lookup and view MLP against the scalar references. */
static void test_simd_matches_reference(void **state) {
    (void)state;
    if (nrf_cpu_simd() < NRF_SIMD_AVX512)
        NRF_SKIP("the AVX-512 baked kernels were not tested: this CPU (or NRF_SIMD) stops at %s",
                 nrf_simd_name(nrf_cpu_simd()));
    nrf_bake_opts bo = {32, 1.0f, 0.01f, 0, NULL, 0, NULL, 0, {0}, 0, 0, 0};
    nrf_baked b;
    assert_int_equal(nrf_bake(&g_m, &bo, &b), NRF_OK);
    nrf_rng rng;
    nrf_rng_init(&rng, 7, 7);
    double max_e = 0;
    int hits = 0;
    for (int i = 0; i < 20000; i++) {
        float g[3] = {nrf_rng_f32(&rng) * b.res, nrf_rng_f32(&rng) * b.res,
                      nrf_rng_f32(&rng) * b.res},
              c1[7], c2[7];
        float s1 = nrf_baked_lookup_ref(&b, g, c1), s2 = nrf_baked_lookup(&b, g, c2);
        assert_true(s1 == s2);
        for (int c = 0; c < 7; c++) max_e = fmax(max_e, fabs(c1[c] - c2[c]));
        hits += s1 > 0;
    }
    assert_true(hits > 100);
    assert_true(max_e < 1e-5);
    enum { N = 37 };
    float dif[3 * N], ft[NRF_BAKE_FEAT * N], dir[3 * N], r1[3 * N], r2[3 * N];
    for (int i = 0; i < N; i++) {
        for (int c = 0; c < 3; c++) dif[3 * i + c] = nrf_rng_f32(&rng);
        for (int k = 0; k < NRF_BAKE_FEAT; k++) ft[NRF_BAKE_FEAT * i + k] = nrf_rng_f32(&rng);
        float v[3] = {nrf_rng_f32(&rng) - 0.5f, nrf_rng_f32(&rng) - 0.5f, nrf_rng_f32(&rng) - 0.5f};
        float l = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        for (int c = 0; c < 3; c++) dir[3 * i + c] = v[c] / l;
        nrf_view_mlp_eval(&b.mlp, dif + 3 * i, ft + NRF_BAKE_FEAT * i, dir + 3 * i, r1 + 3 * i);
    }
    nrf_baked_shade(&b.mlp, N, dif, ft, dir, r2);
    for (int i = 0; i < 3 * N; i++) assert_float_equal(r1[i], r2[i], 1e-5);
    nrf_baked_free(&b);
}

static void render(nrf_model *m, const nrf_camera *cam, float *rgb) {
    int n = cam->w * cam->h;
    float *o = malloc(sizeof(float) * 3 * n), *d = malloc(sizeof(float) * 3 * n), bg[3] = {1, 1, 1};
    for (int y = 0; y < cam->h; y++)
        for (int x = 0; x < cam->w; x++)
            nrf_camera_ray(cam, x + 0.5f, y + 0.5f, o + 3 * (y * cam->w + x),
                           d + 3 * (y * cam->w + x));
    assert_int_equal(nrf_model_render(m, n, o, d, bg, rgb, NULL, NULL), NRF_OK);
    free(o);
    free(d);
}

/* Test image v on white (the dataset's pixels are premultiplied RGBA). */
static void truth(int v, float *rgb) {
    const nrf_camera *c = &g_test.cams[v];
    const uint8_t *px = g_test.pixels + g_test.offset[v];
    for (int i = 0; i < c->w * c->h; i++)
        for (int k = 0; k < 3; k++)
            rgb[3 * i + k] = px[4 * i + k] / 255.0f + 1.0f - px[4 * i + 3] / 255.0f;
}

/* The baked asset written and loaded back as a model renders the held-out views close to the
 * neural model it came from, and close to the ground truth. */
static void test_baked_render_matches_neural(void **state) {
    (void)state;
    nrf_bake_opts bo = {128, 1.0f, 0.01f, 0, NULL, 0, NULL, 0, {0}, 0, 0, 0};
    nrf_baked b;
    assert_int_equal(nrf_bake(&g_m, &bo, &b), NRF_OK);
    size_t bytes = (size_t)b.nb * NRF_BAKED_BLOCK_BYTES;
    uint8_t *atlas = malloc(bytes);
    memcpy(atlas, b.atlas, bytes);
    int nb = b.nb;
    nrf_config c = g_m.cfg;
    snprintf(c.arch, sizeof c.arch, "baked");
    nrf_model bm;
    assert_int_equal(nrf_model_create(&bm, &c, NRF_GEOM(g_m.near, g_m.far, g_m.aabb, 0, 0), 0),
                     NRF_OK);
    assert_int_equal(nrf_baked_model_adopt(&bm, &b), NRF_OK);
    char path[600];
    snprintf(path, sizeof path, "%s/lattice.nrf", g_dir);
    assert_int_equal(nrf_model_save(&bm, path), NRF_OK);
    nrf_model_free(&bm);
    assert_int_equal(nrf_model_load(&bm, path, 0, 0), NRF_OK);
    assert_non_null(nrf_baked_of(&bm));
    /* the stored form (faces left out where the next block holds them, planar, deflated)
     * gives back every byte */
    assert_int_equal(nrf_baked_of(&bm)->nb, nb);
    assert_memory_equal(nrf_baked_of(&bm)->atlas, atlas, bytes);
    free(atlas);
    const nrf_camera *cam = &g_test.cams[0];
    int n = cam->w * cam->h;
    float *a = malloc(sizeof(float) * 3 * n), *bb = malloc(sizeof(float) * 3 * n),
          *gt = malloc(sizeof(float) * 3 * n);
    double p_nb = 0, p_ng = 0, p_bg = 0;
    for (int v = 0; v < g_test.n; v++) {
        render(&g_m, &g_test.cams[v], a);
        render(&bm, &g_test.cams[v], bb);
        truth(v, gt);
        p_nb += nrf_psnr(a, bb, cam->w, cam->h) / g_test.n;
        p_ng += nrf_psnr(a, gt, cam->w, cam->h) / g_test.n;
        p_bg += nrf_psnr(bb, gt, cam->w, cam->h) / g_test.n;
    }
    fprintf(stderr,
            "baked 128^3 vs neural: %.2f dB; neural %.2f dB, baked %.2f dB on the test "
            "views\n",
            p_nb, p_ng, p_bg);
    assert_true(p_nb > 36.3);       /* measured 37.30 dB on 2026-12-24 */
    assert_true(p_ng > 21.5);       /* measured 22.44 dB on 2026-12-24 */
    assert_true(p_bg > p_ng - 0.5); /* measured 22.46 dB (neural + 0.02) on 2026-12-24 */
    free(a);
    free(bb);
    free(gt);
    nrf_model_free(&bm);
}

/* The march without any skipping: every step from the lattice box's entry looked up. */
static void plain_render(const nrf_baked *b, int n, const float *o, const float *d, float *rgb) {
    float R = (float)b->res;
    for (int r = 0; r < n; r++) {
        float g0[3], gd[3], gl = 0, t0 = b->near, t1 = b->far;
        for (int k = 0; k < 3; k++) {
            float sc = R / (b->aabb[k + 3] - b->aabb[k]);
            g0[k] = (o[3 * r + k] - b->aabb[k]) * sc;
            gd[k] = d[3 * r + k] * sc;
            gl += gd[k] * gd[k];
            if (gd[k] == 0) continue;
            float ta = -g0[k] / gd[k], tb = (R - g0[k]) / gd[k];
            if (ta > tb) {
                float x = ta;
                ta = tb, tb = x;
            }
            t0 = ta > t0 ? ta : t0;
            t1 = tb < t1 ? tb : t1;
        }
        float T = 1, acc[7] = {0}, dt = b->step / sqrtf(gl);
        for (float t = t0 + 0.5f * dt; t0 < t1 && t < t1; t += dt) {
            float g[3] = {g0[0] + t * gd[0], g0[1] + t * gd[1], g0[2] + t * gd[2]}, ch[7];
            float s = nrf_baked_lookup_ref(b, g, ch);
            if (!(s > 0)) continue;
            float alpha = 1.0f - expf(-s * dt);
            for (int c = 0; c < 7; c++) acc[c] += T * alpha * ch[c];
            T *= 1.0f - alpha;
            if (T < NRF_BAKED_T_FLOOR) {
                T = 0;
                break;
            }
        }
        float a = 1.0f - T, c[3] = {1, 1, 1};
        if (a >= 1e-4f) {
            for (int k = 0; k < 7; k++) acc[k] /= a;
            nrf_view_mlp_eval(&b->mlp, acc, acc + 3, d + 3 * r, c);
        }
        for (int k = 0; k < 3; k++) rgb[3 * r + k] = a >= 1e-4f ? a * c[k] + (1 - a) : 1.0f;
    }
}

static void camera_rays(const nrf_camera *cam, float *o, float *d) {
    for (int y = 0; y < cam->h; y++)
        for (int x = 0; x < cam->w; x++)
            nrf_camera_ray(cam, x + 0.5f, y + 0.5f, o + 3 * (y * cam->w + x),
                           d + 3 * (y * cam->w + x));
}

/* The renderer's empty-space skipping (block distances, occupancy bits, eight rays at once)
 * changes no pixel against the plain march; visibility culling from the test views drops
 * blocks and leaves those views' renders nearly unchanged. */
static void test_skipping_and_culling(void **state) {
    (void)state;
    nrf_bake_opts bo = {64, 1.0f, 0.01f, 0, NULL, 0, NULL, 0, {0}, 0, 0, 0};
    nrf_baked b, c;
    assert_int_equal(nrf_bake(&g_m, &bo, &b), NRF_OK);
    bo.cull = 0.05f, bo.cams = g_test.cams, bo.ncams = g_test.n;
    assert_int_equal(nrf_bake(&g_m, &bo, &c), NRF_OK);
    const nrf_camera *cam = &g_test.cams[0];
    int n = cam->w * cam->h;
    float *o = malloc(sizeof(float) * 3 * n), *d = malloc(sizeof(float) * 3 * n),
          *fast = malloc(sizeof(float) * 3 * n), *plain = malloc(sizeof(float) * 3 * n),
          *culled = malloc(sizeof(float) * 3 * n), bg[3] = {1, 1, 1};
    double max_e = 0, p_cull = 0;
    for (int v = 0; v < g_test.n; v++) {
        camera_rays(&g_test.cams[v], o, d);
        assert_int_equal(nrf_baked_render(&b, n, o, d, bg, fast, NULL, NULL), NRF_OK);
        plain_render(&b, n, o, d, plain);
        for (int i = 0; i < 3 * n; i++) max_e = fmax(max_e, fabs(fast[i] - plain[i]));
        assert_int_equal(nrf_baked_render(&c, n, o, d, bg, culled, NULL, NULL), NRF_OK);
        p_cull += nrf_psnr(culled, fast, cam->w, cam->h) / g_test.n;
    }
    fprintf(stderr,
            "skipping vs plain march: max pixel difference %.2e; culling kept %d of %d blocks, "
            "%.2f dB against the full lattice\n",
            max_e, c.nb, b.nb, p_cull);
    assert_true(max_e < 2e-3);            /* measured 1.73e-06 on 2026-12-24 (float rounding) */
    assert_true(c.nb * 100 <= b.nb * 78); /* measured 136 of 192 blocks kept (71%) on 2026-12-24 */
    assert_true(p_cull > 60.8);           /* measured 61.84 dB on 2026-12-24 */
    free(o), free(d), free(fast), free(plain), free(culled);
    nrf_baked_free(&b);
    nrf_baked_free(&c);
}

/* A contracted lattice for the march tests: the 64^3 bake of the synthetic scene read as
 * contracted space around the same box (its content is only something for rays to meet). */
static void contracted_lattice(nrf_baked *b) {
    nrf_bake_opts bo;
    memset(&bo, 0, sizeof bo);
    bo.res = 64, bo.step = 1.0f, bo.min_alpha = 0.01f;
    assert_int_equal(nrf_bake(&g_m, &bo, b), NRF_OK);
    b->contract = 1;
    assert_int_equal(nrf_baked_prepare(b), NRF_OK);
}

typedef struct {
    int n, cap;
    float *t, *dt, *g;
} samples;

static int collect(void *ctx, float t, float dt, const float g[3]) {
    samples *s = ctx;
    if (s->n == s->cap) return 0;
    s->t[s->n] = t, s->dt[s->n] = dt;
    memcpy(s->g + 3 * s->n, g, sizeof(float) * 3);
    s->n++;
    return 1;
}

/* rho(t) = max(1, |y(t)|_inf), y the ray in inner-box units */
static double rho_at(const nrf_baked *b, const float o[3], const float d[3], double t) {
    double m = 1;
    for (int k = 0; k < 3; k++) {
        double h = 0.5 * (b->aabb[k + 3] - b->aabb[k]), y = (o[k] + t * d[k] - b->aabb[k] - h) / h;
        m = fabs(y) > m ? fabs(y) : m;
    }
    return m;
}

/* the integral of 1 / (dt0 rho^2) over [a, z] (Simpson, 4000 panels) */
static double k_between(const nrf_baked *b, const float o[3], const float d[3], double dt0,
                        double a, double z) {
    enum { P = 4000 };
    double h = (z - a) / P, s = 0;
    for (int i = 0; i <= P; i++) {
        double r = rho_at(b, o, d, a + i * h), v = 1 / (dt0 * r * r);
        s += (i == 0 || i == P ? 1 : i % 2 ? 4 : 2) * v;
    }
    return s * h / 3;
}

typedef struct {
    const nrf_baked *b;
    float T, acc[7];
} plain_ray;

static int plain_sample(void *ctx, float t, float dt, const float g[3]) {
    (void)t;
    plain_ray *p = ctx;
    float ch[7], s = nrf_baked_lookup_ref(p->b, g, ch);
    if (!(s > 0)) return 1;
    float alpha = 1.0f - expf(-s * dt);
    for (int c = 0; c < 7; c++) p->acc[c] += p->T * alpha * ch[c];
    p->T *= 1.0f - alpha;
    if (p->T < NRF_BAKED_T_FLOOR) {
        p->T = 0;
        return 0;
    }
    return 1;
}

/* every sample of nrf_baked_march looked up with the scalar reference, composited, shaded */
static void visited_render(const nrf_baked *b, int n, const float *o, const float *d, float *rgb) {
    for (int r = 0; r < n; r++) {
        plain_ray p = {b, 1, {0}};
        nrf_baked_march(b, o + 3 * r, d + 3 * r, 0, plain_sample, &p);
        float a = 1.0f - p.T, c[3] = {1, 1, 1};
        if (a >= 1e-4f) {
            for (int k = 0; k < 7; k++) p.acc[k] /= a;
            nrf_view_mlp_eval(&b->mlp, p.acc, p.acc + 3, d + 3 * r, c);
        }
        for (int k = 0; k < 3; k++) rgb[3 * r + k] = a >= 1e-4f ? a * c[k] + (1 - a) : 1.0f;
    }
}

static int count_sample(void *ctx, float t, float dt, const float g[3]) {
    (void)t, (void)dt, (void)g;
    ++*(long *)ctx;
    return 1;
}

/* The contracted march (docs/baked.md, "Rendering"): its samples sit where the integral of
 * 1 / (dt0 rho^2) from near reaches j + 1/2 (checked against a numerical integral), each with
 * the step dt0 rho^2 and the lattice position of the contraction; skipping the empty boxes
 * (exits from boxes of contracted space solved exactly) changes no pixel against looking up
 * every sample, and passes over a share of them. */
static void test_contracted_march(void **state) {
    (void)state;
    nrf_baked b;
    contracted_lattice(&b);
    float hmin = 1e30f;
    for (int k = 0; k < 3; k++) hmin = fminf(hmin, 0.5f * (b.aabb[k + 3] - b.aabb[k]));
    double dt0 = b.step * 4.0 * hmin / b.res, max_dk = 0, max_dt = 0, max_g = 0;
    const nrf_camera *cam = &g_test.cams[0];
    int n = cam->w * cam->h, checked = 0;
    float *o = malloc(sizeof(float) * 3 * n), *d = malloc(sizeof(float) * 3 * n);
    camera_rays(cam, o, d);
    samples sm = {0, 4096, malloc(sizeof(float) * 4096), malloc(sizeof(float) * 4096),
                  malloc(sizeof(float) * 3 * 4096)};
    for (int r = 0; r < n; r += 41) {
        sm.n = 0;
        nrf_baked_march(&b, o + 3 * r, d + 3 * r, 0, collect, &sm);
        assert_true(sm.n > 10 && sm.n < sm.cap);
        double prev = b.near, want = 0.5;
        for (int i = 0; i < sm.n; i++, want = 1) {
            double k = k_between(&b, o + 3 * r, d + 3 * r, dt0, prev, sm.t[i]);
            double rho = rho_at(&b, o + 3 * r, d + 3 * r, sm.t[i]);
            max_dk = fmax(max_dk, fabs(k - want));
            max_dt = fmax(max_dt, fabs(sm.dt[i] / (dt0 * rho * rho) - 1));
            float x[3], u[3];
            for (int c = 0; c < 3; c++) x[c] = o[3 * r + c] + sm.t[i] * d[3 * r + c];
            nrf_space_to_unit(b.aabb, 1, x, u);
            for (int c = 0; c < 3; c++) max_g = fmax(max_g, fabs(u[c] * b.res - sm.g[3 * i + c]));
            prev = sm.t[i];
            checked++;
        }
        assert_true(sm.t[sm.n - 1] < b.far);
    }
    long all = 0, looked = 0;
    for (int r = 0; r < n; r++) {
        nrf_baked_march(&b, o + 3 * r, d + 3 * r, 0, count_sample, &all);
        nrf_baked_march(&b, o + 3 * r, d + 3 * r, 1, count_sample, &looked);
    }
    float *fast = malloc(sizeof(float) * 3 * n), *plain = malloc(sizeof(float) * 3 * n),
          bg[3] = {1, 1, 1};
    assert_int_equal(nrf_baked_render(&b, n, o, d, bg, fast, NULL, NULL), NRF_OK);
    visited_render(&b, n, o, d, plain);
    double max_e = 0;
    int ink = 0;
    for (int i = 0; i < n; i++) {
        for (int c = 0; c < 3; c++) max_e = fmax(max_e, fabs(fast[3 * i + c] - plain[3 * i + c]));
        ink += plain[3 * i] < 0.9f;
    }
    fprintf(stderr,
            "contracted march: %d samples checked: k(t) steps off by at most %.2e, dt by "
            "%.2e (relative), lattice positions by %.2e cells; skipping looks up %ld of %ld "
            "samples, max pixel difference %.2e (%d of %d pixels on matter)\n",
            checked, max_dk, max_dt, max_g, looked, all, max_e, ink, n);
    assert_true(checked > 1000);          /* measured 2271 on 2026-12-24 */
    assert_true(max_dk < 2e-3);           /* measured 6.7e-06 (float rounding; Simpson's error) */
    assert_true(max_dt < 1e-4);           /* measured 6.1e-07 */
    assert_true(max_g < 2e-3);            /* measured 7.6e-06 cells */
    assert_true(ink > 100);               /* the rays meet the lattice's matter: measured 1778 */
    assert_true(looked * 100 < all * 66); /* measured 63.4 % of the samples looked up */
    assert_true(max_e < 2e-3);            /* measured 1.0e-06 */
    free(o), free(d), free(sm.t), free(sm.dt), free(sm.g), free(fast), free(plain);
    nrf_baked_free(&b);
}

/* The AVX-512 march (sixteen rays a vector) against the scalar one, bounded and contracted:
 * colours, depth, opacity and the blocks' visibility. */
static void test_simd_march_matches_reference(void **state) {
    (void)state;
    if (nrf_cpu_simd() < NRF_SIMD_AVX512)
        NRF_SKIP("the AVX-512 march was not tested: this CPU (or NRF_SIMD) stops at %s",
                 nrf_simd_name(nrf_cpu_simd()));
    nrf_baked bb, cb;
    nrf_bake_opts bo;
    memset(&bo, 0, sizeof bo);
    bo.res = 64, bo.step = 1.0f, bo.min_alpha = 0.01f;
    assert_int_equal(nrf_bake(&g_m, &bo, &bb), NRF_OK);
    contracted_lattice(&cb);
    const nrf_camera *cam = &g_test.cams[1];
    int n = cam->w * cam->h;
    float *o = malloc(sizeof(float) * 3 * n), *d = malloc(sizeof(float) * 3 * n), bg[3] = {1, 1, 1};
    float *out[2][3];
    for (int v = 0; v < 2; v++)
        for (int k = 0; k < 3; k++) out[v][k] = malloc(sizeof(float) * 3 * n);
    camera_rays(cam, o, d);
    for (int which = 0; which < 2; which++) {
        const nrf_baked *b = which ? &cb : &bb;
        float *wm[2];
        for (int v = 0; v < 2; v++) {
            nrf_cpu_force_simd(v ? -1 : NRF_SIMD_SCALAR);
            assert_int_equal(nrf_baked_render(b, n, o, d, bg, out[v][0], out[v][1], out[v][2]),
                             NRF_OK);
            wm[v] = calloc((size_t)b->nb, sizeof(float));
            assert_int_equal(nrf_baked_visibility(b, n, o, d, wm[v]), NRF_OK);
        }
        nrf_cpu_force_simd(-1);
        double e_rgb = 0, e_dep = 0, e_op = 0, e_vis = 0, ink = 0;
        for (int i = 0; i < n; i++) {
            for (int c = 0; c < 3; c++)
                e_rgb = fmax(e_rgb, fabs(out[0][0][3 * i + c] - out[1][0][3 * i + c]));
            e_dep = fmax(e_dep, fabs(out[0][1][i] - out[1][1][i]));
            e_op = fmax(e_op, fabs(out[0][2][i] - out[1][2][i]));
            ink += out[0][2][i] > 0.5f;
        }
        for (int i = 0; i < b->nb; i++) e_vis = fmax(e_vis, fabs(wm[0][i] - wm[1][i]));
        fprintf(stderr,
                "%s: AVX-512 march vs scalar: max difference rgb %.2e, depth %.2e, opacity "
                "%.2e, block visibility %.2e (%.0f of %d pixels opaque)\n",
                which ? "contracted" : "bounded", e_rgb, e_dep, e_op, e_vis, ink, n);
        /* measured 2026-12-24: rgb 1.2e-06 and 2.1e-06, opacity 1.3e-06 and 1.9e-06, visibility
         * 3.0e-06 and 1.7e-06 (float rounding: FMAs, the vector exp) */
        assert_true(ink > 100);
        assert_true(e_rgb < 1e-4 && e_op < 1e-4 && e_vis < 1e-4);
        assert_true(e_dep < 1e-4 * b->far);
        free(wm[0]), free(wm[1]);
    }
    for (int v = 0; v < 2; v++)
        for (int k = 0; k < 3; k++) free(out[v][k]);
    free(o), free(d);
    nrf_baked_free(&bb);
    nrf_baked_free(&cb);
}

/* The asset of a 16^3 bake with its index changed by edit, saved to path and loaded: the
 * load's status. */
static nrf_status save_edited(const char *path, void (*edit)(nrf_baked *b)) {
    nrf_bake_opts bo = {16, 1.0f, 0.01f, 0, NULL, 0, NULL, 0, {0}, 0, 0, 0};
    nrf_baked b;
    assert_int_equal(nrf_bake(&g_m, &bo, &b), NRF_OK);
    edit(&b);
    nrf_config c = g_m.cfg;
    snprintf(c.arch, sizeof c.arch, "baked");
    nrf_model bm, t;
    assert_int_equal(nrf_model_create(&bm, &c, NRF_GEOM(g_m.near, g_m.far, g_m.aabb, 0, 0), 0),
                     NRF_OK);
    nrf_baked_model_adopt(&bm, &b);
    assert_int_equal(nrf_model_save(&bm, path), NRF_OK);
    nrf_model_free(&bm);
    nrf_status s = nrf_model_load(&t, path, 0, 0);
    if (s == NRF_OK) nrf_model_free(&t);
    return s;
}

/* two index entries naming one atlas block */
static void name_twice(nrf_baked *b) {
    int rb = b->res / NRF_BAKED_BLOCK, a = -1;
    for (int i = 0; i < rb * rb * rb; i++) {
        if (b->index[i] == NRF_BAKED_EMPTY) continue;
        if (a < 0) {
            a = (int)b->index[i];
        } else {
            b->index[i] = (uint32_t)a;
            return;
        }
    }
    fail_msg("fewer than two blocks");
}

/* Broken assets: a block index past the atlas or naming one block twice, a flipped byte
 * (checksum), a truncation. */
static void test_broken_assets_refused(void **state) {
    (void)state;
    char twice[600];
    snprintf(twice, sizeof twice, "%s/twice.nrf", g_dir);
    assert_int_equal(save_edited(twice, name_twice), NRF_ERR_FORMAT);
    fprintf(stderr, "index naming a block twice: %s\n", nrf_last_error());
    assert_non_null(strstr(nrf_last_error(), "twice"));
    nrf_bake_opts bo = {16, 1.0f, 0.01f, 0, NULL, 0, NULL, 0, {0}, 0, 0, 0};
    nrf_baked b;
    assert_int_equal(nrf_bake(&g_m, &bo, &b), NRF_OK);
    int first = -1;
    for (int i = 0; i < 8 && first < 0; i++)
        if (b.index[i] != NRF_BAKED_EMPTY) first = i;
    assert_true(first >= 0);
    b.index[first] = (uint32_t)b.nb + 5;
    nrf_config c = g_m.cfg;
    snprintf(c.arch, sizeof c.arch, "baked");
    nrf_model bm;
    assert_int_equal(nrf_model_create(&bm, &c, NRF_GEOM(g_m.near, g_m.far, g_m.aabb, 0, 0), 0),
                     NRF_OK);
    nrf_baked_model_adopt(&bm, &b);
    char path[600];
    snprintf(path, sizeof path, "%s/broken.nrf", g_dir);
    assert_int_equal(nrf_model_save(&bm, path), NRF_OK);
    nrf_model_free(&bm);
    nrf_model t;
    assert_int_equal(nrf_model_load(&t, path, 0, 0), NRF_ERR_FORMAT);
    assert_non_null(strstr(nrf_last_error(), "bake.index"));
    /* a byte flipped in the atlas: its checksum */
    char *buf;
    size_t len;
    assert_int_equal(nrf_read_file(path, 1 << 26, &buf, &len), NRF_OK);
    buf[len - 100] ^= 0x20;
    assert_int_equal(nrf_write_file_atomic(path, buf, len), NRF_OK);
    assert_int_not_equal(nrf_model_load(&t, path, 0, 0), NRF_OK);
    fprintf(stderr, "flipped byte: %s\n", nrf_last_error());
    assert_int_equal(nrf_write_file_atomic(path, buf, len / 2), NRF_OK);
    assert_int_not_equal(nrf_model_load(&t, path, 0, 0), NRF_OK);
    fprintf(stderr, "truncated: %s\n", nrf_last_error());
    free(buf);
    /* a baked model cannot be trained */
    assert_int_not_equal(nrf_model_create(&t, &c, NRF_GEOM(g_m.near, g_m.far, g_m.aabb, 0, 0), 1),
                         NRF_OK);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bake_matches_field_at_lattice_points),
        cmocka_unit_test(test_simd_matches_reference),
        cmocka_unit_test(test_baked_render_matches_neural),
        cmocka_unit_test(test_skipping_and_culling),
        cmocka_unit_test(test_contracted_march),
        cmocka_unit_test(test_simd_march_matches_reference),
        cmocka_unit_test(test_broken_assets_refused),
    };
    return nrf_run_tests(tests, setup, teardown);
}
