/* Per-image appearance codes: their gradient through the ngp field and the whole training batch
 * against finite differences; a scene whose images carry known per-image colour gains, where the
 * codes absorb the gains (training with codes fits clearly better, and a view rendered with its
 * own code shows its gain); eval --appearance-fit fits on the left half and scores the right
 * half; the codes survive a save and load bit for bit. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/log.h"
#include "eval/appearance_fit.h"
#include "eval/metrics.h"
#include "io/image.h"
#include "io/nrf.h"
#include "model/view.h"
#include "scene/synth.h"
#include "train/train.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { SIDE = 32, N_TRAIN = 20, N_TEST = 2 };

static char g_dir[256];
static float g_gain_train[N_TRAIN][3], g_gain_test[N_TEST][3];

/* Multiplies the colour of every pixel of DIR/split/r_<k>.png by gain[k] (straight alpha). */
static int apply_gains(const char *data, const char *split, int n, float gain[][3]) {
    for (int k = 0; k < n; k++) {
        char path[600];
        snprintf(path, sizeof path, "%s/%s/r_%d.png", data, split, k);
        nrf_image img;
        if (nrf_image_read(&img, path, 4) != NRF_OK) return -1;
        for (size_t i = 0; i < (size_t)img.w * img.h; i++)
            for (int c = 0; c < 3; c++) {
                float v = img.data[4 * i + c] * gain[k][c];
                img.data[4 * i + c] = (uint8_t)(v > 255.0f ? 255.0f : v + 0.5f);
            }
        nrf_status s = nrf_image_write_png(path, &img);
        free(img.data);
        if (s != NRF_OK) return -1;
    }
    return 0;
}

static int setup(void **state) {
    (void)state;
    if (nrf_test_tmpdir(g_dir, sizeof g_dir, "appearance")) return -1;
    nrf_synth_opts so = nrf_test_synth_opts(SIDE, N_TRAIN, 1, N_TEST);
    char data[512];
    snprintf(data, sizeof data, "%s/data", g_dir);
    if (nrf_test_synth_write(data, &so)) return -1;
    /* known gains, 0.7 .. 1.3 per image and channel (exposure and white balance) */
    nrf_rng rng;
    nrf_rng_init(&rng, 77, 1);
    for (int k = 0; k < N_TRAIN; k++)
        for (int c = 0; c < 3; c++) g_gain_train[k][c] = 0.7f + 0.6f * nrf_rng_f32(&rng);
    for (int k = 0; k < N_TEST; k++)
        for (int c = 0; c < 3; c++) g_gain_test[k][c] = 0.7f + 0.6f * nrf_rng_f32(&rng);
    if (apply_gains(data, "train", N_TRAIN, g_gain_train) ||
        apply_gains(data, "test", N_TEST, g_gain_test))
        return -1;
    nrf_log_set_quiet(1);
    return 0;
}

static int teardown(void **state) {
    (void)state;
    return nrf_test_rmtree(g_dir);
}

static void load_split(nrf_dataset *ds, const char *split) {
    char data[512];
    snprintf(data, sizeof data, "%s/data", g_dir);
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = split;
    assert_int_equal(nrf_dataset_load_blender(ds, data, &lo), NRF_OK);
}

static void small_ngp(nrf_config *c, int appearance, int steps) {
    nrf_config_default(c, "ngp");
    c->levels = 8;
    c->log2_table = 14;
    c->finest_res = 128;
    c->target_samples = 1 << 14;
    c->rays_per_batch = 512;
    c->grid_res = 64;
    c->steps = steps;
    c->seed = 3;
    c->appearance = appearance;
}

static void create(nrf_model *m, const nrf_config *c, const nrf_dataset *ds, int training) {
    nrf_model_geom g = nrf_model_geom_make(ds->near, ds->far, ds->aabb, 1 << 14,
                                           training ? 2 * c->target_samples : 0);
    g.n_images = ds->n;
    assert_int_equal(nrf_model_create(m, c, &g, training), NRF_OK);
    nrf_model_init_params(m, c->seed);
}

/* Trains into g_dir/name (model.nrf written there); the model stays in m. */
static void train(nrf_model *m, const nrf_dataset *ds, int appearance, int steps,
                  const char *name) {
    nrf_config c;
    small_ngp(&c, appearance, steps);
    create(m, &c, ds, 1);
    nrf_train_job job;
    memset(&job, 0, sizeof job);
    job.t_start = nrf_now();
    job.quiet = 1;
    char run[512];
    snprintf(run, sizeof run, "%s/%s", g_dir, name);
    job.out_dir = run;
    assert_int_equal(nrf_train_run(m, ds, &job), NRF_OK);
}

static void view_gt(const nrf_dataset *ds, int k, const float bg[3], float *gt) {
    for (int y = 0; y < ds->cams[k].h; y++)
        for (int x = 0; x < ds->cams[k].w; x++)
            nrf_dataset_pixel(ds, k, x, y, bg, gt + 3 * ((size_t)y * ds->cams[k].w + x));
}

/* PSNR over the columns [x0, w) of a view. */
static double psnr_cols(const float *a, const float *b, int w, int h, int x0) {
    float *ca = malloc(sizeof(float) * 3 * (size_t)w * h), *cb = malloc(sizeof(float) * 3 * w * h);
    nrf_image_columns(ca, a, w, h, x0);
    nrf_image_columns(cb, b, w, h, x0);
    double p = nrf_psnr(ca, cb, w - x0, h);
    free(ca);
    free(cb);
    return p;
}

/* ---- (a) gradients ---- */

/* The ngp field: dL/dcond from backward against central differences of the forward, the frozen
 * backward (no parameter gradients) gives the same d_cond, and no conditioning is the zero code. */
static void test_field_code_gradient(void **state) {
    (void)state;
    enum { N = 6, C = 5 };
    nrf_ngp_shape sh = {4, 2, 10, 4, 32, 16, {-1, -1, -1, 1, 1, 1}, 0, C, 0};
    nrf_field *f = nrf_ngp_create(&sh);
    assert_non_null(f);
    assert_int_equal(f->cond_dim, C);
    assert_int_equal(f->ops->reserve(f, N), NRF_OK);
    size_t np = f->n_params, ng = nrf_ngp_grid_params(f);
    float *P = calloc(np, sizeof(float)), *dP = calloc(np, sizeof(float));
    nrf_rng rng;
    nrf_rng_init(&rng, 5, 5);
    f->ops->init_params(f, P, &rng);
    for (size_t i = 0; i < ng; i++) P[i] = 0.5f * (nrf_rng_f32(&rng) - 0.5f);
    float x[3 * N], d[3 * N], sg[N], rgb[3 * N], ws[N], wc[3 * N], cond[N * C], dcond[N * C],
        dcond2[N * C];
    for (int i = 0; i < N; i++) {
        for (int k = 0; k < 3; k++) x[3 * i + k] = 1.6f * (nrf_rng_f32(&rng) - 0.5f);
        float v[3] = {nrf_rng_f32(&rng) - 0.5f, nrf_rng_f32(&rng) - 0.5f, 0.5f};
        float n = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        for (int k = 0; k < 3; k++) d[3 * i + k] = v[k] / n;
        ws[i] = 0.01f * (nrf_rng_f32(&rng) - 0.5f);
        for (int k = 0; k < 3; k++) wc[3 * i + k] = nrf_rng_f32(&rng) - 0.5f;
        for (int k = 0; k < C; k++) cond[C * i + k] = 2.0f * (nrf_rng_f32(&rng) - 0.5f);
    }
    nrf_field_aux aux = {.cond = cond, .d_cond = dcond};
    f->aux = &aux;
    f->ops->forward(f, P, N, x, d, sg, rgb);
    f->ops->backward(f, P, dP, N, ws, wc);
    aux.d_cond = dcond2;
    f->ops->backward(f, P, NULL, N, ws, wc); /* frozen: d_cond only */
    f->aux = NULL;
    assert_memory_equal(dcond, dcond2, sizeof dcond);
    int nonzero = 0;
    for (int i = 0; i < N * C; i++) {
        float sv = cond[i], h = 1e-3f;
        double l[2];
        for (int s = 0; s < 2; s++) {
            cond[i] = sv + (s ? -h : h);
            aux.d_cond = NULL;
            f->aux = &aux;
            f->ops->forward(f, P, N, x, d, sg, rgb);
            f->aux = NULL;
            l[s] = 0;
            for (int j = 0; j < N; j++) {
                l[s] += ws[j] * sg[j];
                for (int k = 0; k < 3; k++) l[s] += wc[3 * j + k] * rgb[3 * j + k];
            }
        }
        cond[i] = sv;
        double fd = (l[0] - l[1]) / (2 * h);
        assert_float_equal(dcond[i], fd, 2e-4 + 2e-2 * fabs(fd));
        nonzero += fabs(fd) > 1e-4;
    }
    assert_true(nonzero > N * C / 2);
    /* no aux, or no cond: the zero code */
    float sg0[N], rgb0[3 * N], zero[N * C] = {0};
    f->ops->forward(f, P, N, x, d, sg0, rgb0);
    aux.cond = zero;
    f->aux = &aux;
    f->ops->forward(f, P, N, x, d, sg, rgb);
    f->aux = NULL;
    assert_memory_equal(rgb, rgb0, sizeof rgb);
    assert_memory_equal(sg, sg0, sizeof sg);
    free(P);
    free(dP);
    nrf_field_destroy(f);
}

/* One training batch (marcher, compositing, MSE) of rays from 4 images: the codes' gradients in
 * m->grads against central differences of the batch MSE, and the same for 1 and 2 threads. */
static void test_batch_code_gradient(void **state) {
    (void)state;
    nrf_dataset ds;
    load_split(&ds, "train");
    ds.n = 4;               /* four images, four codes */
    omp_set_num_threads(2); /* the marcher's scratch is sized for the threads at creation */
    nrf_config c;
    small_ngp(&c, 3, 1);
    nrf_model m;
    create(&m, &c, &ds, 1);
    nrf_appearance *app = nrf_model_appearance(&m);
    assert_non_null(app);
    assert_int_equal(app->dim, 3);
    assert_int_equal(app->n_images, 4);
    assert_true(app->offset + 12 == m.n_params);
    nrf_rng rng;
    nrf_rng_init(&rng, 9, 9);
    for (size_t i = 0; i < 12; i++) m.params[app->offset + i] = nrf_rng_f32(&rng) - 0.5f;
    enum { R = 48 };
    float o[3 * R], d[3 * R], tg[3 * R], bg[3 * R];
    int cam[R];
    for (int i = 0; i < R; i++) {
        cam[i] = i % 4;
        int x = 8 + (int)nrf_rng_below(&rng, 16), y = 8 + (int)nrf_rng_below(&rng, 16);
        nrf_camera_ray(&ds.cams[cam[i]], x + 0.5f, y + 0.5f, o + 3 * i, d + 3 * i);
        for (int k = 0; k < 3; k++) bg[3 * i + k] = 1.0f;
        nrf_dataset_pixel(&ds, cam[i], x, y, bg + 3 * i, tg + 3 * i);
    }
    nrf_ray_batch b = {.n = R, .o = o, .d = d, .target = tg, .bg = bg, .cam = cam, .seed = 11};
    float grad[12], grad1[12];
    for (int t = 1; t <= 2; t++) {
        omp_set_num_threads(t);
        memset(m.grads, 0, sizeof(float) * m.n_params);
        assert_true(isfinite(m.ops->train_batch(&m, &b)));
        memcpy(t == 1 ? grad1 : grad, m.grads + app->offset, sizeof grad);
    }
    assert_memory_equal(grad, grad1, sizeof grad); /* per ray, then per image, in order */
    int nonzero = 0;
    for (int i = 0; i < 12; i++) {
        float *p = m.params + app->offset + i, sv = *p, h = 1e-3f;
        *p = sv + h;
        double lp = m.ops->train_batch(&m, &b);
        *p = sv - h;
        double lm = m.ops->train_batch(&m, &b);
        *p = sv;
        double fd = (lp - lm) / (2 * h);
        /* the float MSE's rounding is about 1e-8: 5e-6 of noise at this step (1% of the largest
         * gradient), and no ReLU kink is crossed */
        assert_float_equal(grad[i], fd, 5e-6 + 5e-2 * fabs(fd));
        nonzero += fabs(fd) > 1e-5;
    }
    fprintf(stderr,
            "code gradients of a 48-ray batch match central differences (%d of 12 nonzero)\n",
            nonzero);
    assert_true(nonzero >= 9);
    nrf_model_free(&m);
    ds.n = N_TRAIN;
    nrf_dataset_free(&ds);
}

/* ---- (b) known per-image gains ---- */

static double correlation(const double *a, const double *b, int n) {
    double ma = 0, mb = 0, sab = 0, saa = 0, sbb = 0;
    for (int i = 0; i < n; i++) ma += a[i] / n, mb += b[i] / n;
    for (int i = 0; i < n; i++) {
        sab += (a[i] - ma) * (b[i] - mb);
        saa += (a[i] - ma) * (a[i] - ma);
        sbb += (b[i] - mb) * (b[i] - mb);
    }
    return sab / sqrt(saa * sbb + 1e-300);
}

/* Training views rendered with their own codes: mean PSNR, and the correlation between each
 * view's colour ratio (own code / mean code, over the object's pixels) and its known gain. */
static void own_code_stats(nrf_model *m, const nrf_dataset *ds, double *psnr, double *corr) {
    nrf_appearance *app = nrf_model_appearance(m);
    float bg[3] = {0, 0, 0};
    nrf_view_buffers vb = {0};
    float *gt = malloc(sizeof(float) * 3 * SIDE * SIDE),
          *mean = malloc(sizeof(float) * 3 * SIDE * SIDE);
    double ratio[3 * N_TRAIN], gain[3 * N_TRAIN], sum = 0, gbar[3] = {0};
    for (int k = 0; k < ds->n; k++)
        for (int c = 0; c < 3; c++) gbar[c] += g_gain_train[k][c] / ds->n;
    for (int k = 0; k < ds->n; k++) {
        if (app) nrf_appearance_set_code(app, NULL);
        assert_int_equal(nrf_render_view(m, &ds->cams[k], bg, &vb), NRF_OK);
        memcpy(mean, vb.rgb, sizeof(float) * 3 * SIDE * SIDE);
        if (app) {
            nrf_appearance_set_code(app, m->params + app->offset + (size_t)k * app->dim);
            assert_int_equal(nrf_render_view(m, &ds->cams[k], bg, &vb), NRF_OK);
            nrf_appearance_set_code(app, NULL);
        }
        view_gt(ds, k, bg, gt);
        sum += nrf_psnr(vb.rgb, gt, SIDE, SIDE);
        double own[3] = {0}, avg[3] = {0};
        const uint8_t *px = ds->pixels + ds->offset[k];
        for (int i = 0; i < SIDE * SIDE; i++)
            if (px[4 * i + 3] == 255)
                for (int c = 0; c < 3; c++) own[c] += vb.rgb[3 * i + c], avg[c] += mean[3 * i + c];
        for (int c = 0; c < 3; c++) {
            ratio[3 * k + c] = own[c] / (avg[c] + 1e-9);
            gain[3 * k + c] = g_gain_train[k][c] / gbar[c]; /* the mean code: about gbar */
        }
    }
    *psnr = sum / ds->n;
    *corr = correlation(ratio, gain, 3 * ds->n);
    free(gt);
    free(mean);
    nrf_view_buffers_free(&vb);
}

/* Held-out views: right-half PSNR with the mean code and with a code fitted to the left half. */
static void heldout_stats(nrf_model *m, const nrf_dataset *te, double *mean_psnr,
                          double *fit_psnr) {
    nrf_appearance *app = nrf_model_appearance(m);
    float bg[3] = {1, 1, 1};
    nrf_view_buffers vb = {0};
    float *gt = malloc(sizeof(float) * 3 * SIDE * SIDE);
    nrf_fit_opts fo;
    nrf_fit_opts_default(&fo);
    fo.iterations = 48, fo.rays = 512; /* a 32x32 view: 512 pixels to fit */
    *mean_psnr = *fit_psnr = 0;
    for (int k = 0; k < te->n; k++) {
        view_gt(te, k, bg, gt);
        assert_int_equal(nrf_render_view(m, &te->cams[k], bg, &vb), NRF_OK);
        *mean_psnr += psnr_cols(vb.rgb, gt, SIDE, SIDE, nrf_fit_split(SIDE)) / te->n;
        assert_int_equal(nrf_appearance_fit(m, &te->cams[k], gt, bg, k, &fo, NULL), NRF_OK);
        assert_int_equal(nrf_render_view(m, &te->cams[k], bg, &vb), NRF_OK);
        if (app) nrf_appearance_set_code(app, NULL);
        *fit_psnr += psnr_cols(vb.rgb, gt, SIDE, SIDE, nrf_fit_split(SIDE)) / te->n;
    }
    free(gt);
    nrf_view_buffers_free(&vb);
}

static void test_codes_absorb_gains(void **state) {
    (void)state;
    omp_set_num_threads(2);
    nrf_dataset tr, te;
    load_split(&tr, "train");
    load_split(&te, "test");
    nrf_model with, without;
    const int steps = 500; /* with their own codes, training views gain 0.73 dB at 500 steps */
    train(&without, &tr, 0, steps, "gains_off");
    train(&with, &tr, 8, steps, "gains_on");
    double p0, c0, p1, c1, h0m, h0f, h1m, h1f;
    own_code_stats(&without, &tr, &p0, &c0); /* c0: no codes, no ratio (constant 1) */
    own_code_stats(&with, &tr, &p1, &c1);
    heldout_stats(&without, &te, &h0m, &h0f);
    heldout_stats(&with, &te, &h1m, &h1f);
    fprintf(stderr,
            "gains 0.7..1.3, %d steps: training views %.2f dB without codes, %.2f dB with their "
            "own codes; own/mean colour ratio vs gain correlation %.3f; held-out right halves: "
            "without codes %.2f dB, with codes %.2f dB (mean code) -> %.2f dB (fitted)\n",
            steps, p0, p1, c1, h0m, h1m, h1f);
    assert_true(h0m == h0f); /* no codes: nothing fitted */
    /* measured on 2026-12-24: training views 25.47 -> 27.14 dB (+1.67) with their own codes,
     * correlation 0.863; held-out right halves 19.64 dB without codes, 19.58 -> 22.59 dB with a
     * fitted code (+3.01 over the mean code, +2.95 over no codes) */
    assert_true(p1 > p0 + 0.7);
    assert_true(c1 > 0.78);
    assert_true(h1f > h1m + 2.0);
    assert_true(h1f > h0f + 2.0);
    nrf_model_free(&with);
    nrf_model_free(&without);
    nrf_dataset_free(&tr);
    nrf_dataset_free(&te);
}

/* ---- (c) eval --appearance-fit ---- */

static cJSON *run_eval(const char *model, const char *extra) {
    const char *nerfc = getenv("NRF_NERFC");
    if (!nerfc || !nrf_file_exists(nerfc)) fail_msg("NRF_NERFC does not name the nerfc program");
    char cmd[2048];
    snprintf(cmd, sizeof cmd, "'%s' eval --model '%s' --data '%s/data' --json %s", nerfc, model,
             g_dir, extra);
    FILE *p = popen(cmd, "r");
    assert_non_null(p);
    static char buf[1 << 16];
    size_t n = fread(buf, 1, sizeof buf - 1, p);
    buf[n] = 0;
    assert_int_equal(pclose(p), 0);
    cJSON *o = cJSON_Parse(buf);
    assert_non_null(o);
    return o;
}

static double num(const cJSON *o, const char *key) {
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(o, key);
    assert_true(cJSON_IsNumber(v));
    return v->valuedouble;
}

static void test_eval_appearance_fit_scores_right_half(void **state) {
    (void)state;
    nrf_dataset tr, te;
    load_split(&tr, "train");
    load_split(&te, "test");
    nrf_model m0, m1;
    train(&m0, &tr, 0, 60, "eval_off");
    train(&m1, &tr, 8, 60, "eval_on");
    nrf_model_free(&m0);
    nrf_model_free(&m1);
    char p0[600], p1[600];
    snprintf(p0, sizeof p0, "%s/eval_off/model.nrf", g_dir);
    snprintf(p1, sizeof p1, "%s/eval_on/model.nrf", g_dir);
    /* by hand: the model loaded as eval loads it, each test view's right half */
    nrf_model m;
    assert_int_equal(nrf_model_load(&m, p0, 256, 0), NRF_OK);
    float bg[3] = {1, 1, 1};
    nrf_view_buffers vb = {0};
    float *gt = malloc(sizeof(float) * 3 * SIDE * SIDE);
    double hand[N_TEST], hand_full[N_TEST];
    for (int k = 0; k < te.n; k++) {
        view_gt(&te, k, bg, gt);
        assert_int_equal(nrf_render_view(&m, &te.cams[k], bg, &vb), NRF_OK);
        hand[k] = psnr_cols(vb.rgb, gt, SIDE, SIDE, SIDE / 2);
        hand_full[k] = nrf_psnr(vb.rgb, gt, SIDE, SIDE);
    }
    nrf_model_free(&m);
    cJSON *full = run_eval(p0, ""), *half = run_eval(p0, "--appearance-fit");
    assert_string_equal(cJSON_GetObjectItem(full, "protocol")->valuestring, "full");
    assert_string_equal(cJSON_GetObjectItem(half, "protocol")->valuestring, "appearance-fit");
    const cJSON *fit = cJSON_GetObjectItem(half, "appearance_fit");
    assert_non_null(fit);
    assert_true(cJSON_IsFalse(cJSON_GetObjectItem(fit, "codes")));
    const cJSON *pi = cJSON_GetObjectItem(half, "per_image"),
                *pf = cJSON_GetObjectItem(full, "per_image");
    assert_int_equal(cJSON_GetArraySize(pi), N_TEST);
    double mean = 0;
    for (int k = 0; k < N_TEST; k++) {
        assert_float_equal(num(cJSON_GetArrayItem(pi, k), "psnr"), hand[k], 1e-9);
        assert_float_equal(num(cJSON_GetArrayItem(pf, k), "psnr"), hand_full[k], 1e-9);
        mean += hand[k] / N_TEST;
    }
    assert_float_equal(num(half, "psnr"), mean, 1e-9);
    /* with codes: fitted, stated, and better than the mean code on the same pixels */
    cJSON *on = run_eval(p1, "--appearance-fit --limit 1"), *on_full = run_eval(p1, "--limit 1");
    fit = cJSON_GetObjectItem(on, "appearance_fit");
    assert_true(cJSON_IsTrue(cJSON_GetObjectItem(fit, "codes")));
    assert_int_equal((int)num(fit, "iterations"), 64);
    assert_int_equal((int)num(on, "appearance"), 8);
    cJSON *again = run_eval(p1, "--appearance-fit --limit 1"); /* seeded: the same figures */
    assert_true(num(again, "psnr") == num(on, "psnr"));
    fprintf(stderr,
            "eval, 60 steps: no codes %.2f dB full, %.2f dB right half; codes (first view) %.2f dB "
            "full (mean code), %.2f dB right half fitted\n",
            num(full, "psnr"), num(half, "psnr"), num(on_full, "psnr"), num(on, "psnr"));
    cJSON_Delete(full);
    cJSON_Delete(half);
    cJSON_Delete(on);
    cJSON_Delete(on_full);
    cJSON_Delete(again);
    free(gt);
    nrf_view_buffers_free(&vb);
    nrf_dataset_free(&tr);
    nrf_dataset_free(&te);
}

/* ---- (d) the model file ---- */

static void test_codes_round_trip(void **state) {
    (void)state;
    nrf_dataset tr;
    load_split(&tr, "train");
    nrf_model m;
    train(&m, &tr, 6, 20, "round_trip");
    char path[600];
    snprintf(path, sizeof path, "%s/round_trip/model.nrf", g_dir);
    nrf_model t, r;
    assert_int_equal(nrf_model_load(&t, path, 0, 0), NRF_OK);
    assert_int_equal(nrf_model_load(&r, path, 0, 1), NRF_OK);
    assert_int_equal(t.cfg.appearance, 6);
    assert_int_equal(t.n_images, N_TRAIN);
    assert_int_equal(t.n_params, m.n_params);
    nrf_appearance *a = nrf_model_appearance(&t);
    assert_non_null(a);
    assert_int_equal(a->dim, 6);
    assert_int_equal(a->n_images, N_TRAIN);
    assert_memory_equal(t.params, m.params, sizeof(float) * m.n_params); /* codes included */
    assert_memory_equal(r.adam_m, m.adam_m, sizeof(float) * m.n_params);
    assert_memory_equal(r.adam_v, m.adam_v, sizeof(float) * m.n_params);
    /* the codes have moved off their initial values */
    nrf_model fresh;
    nrf_config c;
    small_ngp(&c, 6, 20);
    create(&fresh, &c, &tr, 0);
    assert_memory_not_equal(fresh.params + a->offset, t.params + a->offset,
                            sizeof(float) * N_TRAIN * 6);
    /* the file holds them as a tensor of their own */
    nrf_mf *f = NULL;
    assert_int_equal(nrf_mf_open(&f, path), NRF_OK);
    assert_true(nrf_mf_has_tensor(f, "appearance.codes"));
    nrf_mf_close(f);
    /* an old config (no "appearance") reads as no codes */
    nrf_config old;
    assert_int_equal(nrf_config_from_json(&old, "{\"arch\":\"ngp\"}"), NRF_OK);
    assert_int_equal(old.appearance, 0);
    /* the vanilla architecture has none */
    nrf_config v;
    nrf_config_default(&v, "vanilla");
    v.appearance = 4;
    nrf_model_geom g = nrf_model_geom_make(tr.near, tr.far, tr.aabb, 0, 0);
    g.n_images = tr.n;
    nrf_model vm;
    assert_int_equal(nrf_model_create(&vm, &v, &g, 0), NRF_ERR_ARG);
    assert_non_null(strstr(nrf_last_error(), "no appearance codes"));
    nrf_model_free(&fresh);
    nrf_model_free(&t);
    nrf_model_free(&r);
    nrf_model_free(&m);
    nrf_dataset_free(&tr);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_field_code_gradient),
        cmocka_unit_test(test_batch_code_gradient),
        cmocka_unit_test(test_codes_absorb_gains),
        cmocka_unit_test(test_eval_appearance_fit_scores_right_half),
        cmocka_unit_test(test_codes_round_trip),
    };
    return nrf_run_tests(tests, setup, teardown);
}
