/* The HTML evaluation report (eval/report.h), from synthetic per-view data and a synthetic
 * metrics.jsonl. Deterministic. Besides the cmocka tests, two helper modes serve
 * tests/test_report_chromium.py:
 *   test_report --write-report FILE   writes the synthetic report (and metrics.jsonl beside it)
 *   test_report --png-stats FILE      prints "W H DISTINCT_COLOURS NON_WHITE_PERMILLE" */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/rng.h"
#include "eval/metrics.h"
#include "eval/report.h"
#include "io/image.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define W 96
#define H 64
#define NV 10      /* views */
#define NM 37      /* training records in metrics.jsonl */
#define NOISE_N 12 /* distinct noise levels */

typedef struct {
    float *gt[NV], *rgb[NV];
    nrf_report_view views[NV];
    nrf_report_shots shots;
    double psnr, ssim;
} synth;

/* View k: a smooth coloured pattern; the render adds deterministic noise whose level is a
 * permutation of k (so PSNR is not monotonic in the index). */
static void synth_make(synth *s, int nv) {
    static const int level[NOISE_N] = {3, 7, 1, 9, 0, 5, 11, 2, 8, 4, 10, 6};
    memset(s, 0, sizeof *s);
    nrf_report_shots_init(&s->shots);
    for (int k = 0; k < nv; k++) {
        s->gt[k] = malloc(sizeof(float) * W * H * 3);
        s->rgb[k] = malloc(sizeof(float) * W * H * 3);
        assert_non_null(s->gt[k]);
        assert_non_null(s->rgb[k]);
        nrf_rng r;
        nrf_rng_init(&r, 1234, (uint64_t)k);
        double amp = 0.01 + 0.02 * level[k % NOISE_N];
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++)
                for (int c = 0; c < 3; c++) {
                    size_t i = ((size_t)y * W + x) * 3 + c;
                    double v = 0.5 + 0.4 * sin(0.13 * x + 0.7 * c + 0.3 * k) * cos(0.11 * y - c);
                    s->gt[k][i] = (float)v;
                    double n = v + amp * nrf_rng_normal(&r);
                    s->rgb[k][i] = (float)(n < 0 ? 0 : n > 1 ? 1 : n);
                }
        double p = nrf_psnr(s->rgb[k], s->gt[k], W, H), q = nrf_ssim(s->rgb[k], s->gt[k], W, H);
        s->views[k] = (nrf_report_view){k, p, q, 0.01 * (k + 1), NULL};
        s->psnr += p / nv;
        s->ssim += q / nv;
        assert_int_equal(nrf_report_shots_offer(&s->shots, k, p, s->rgb[k], s->gt[k], W, H),
                         NRF_OK);
    }
}

static void synth_free(synth *s) {
    for (int k = 0; k < NV; k++) free(s->gt[k]), free(s->rgb[k]);
    nrf_report_shots_free(&s->shots);
}

static void write_text(const char *path, const char *txt) {
    assert_int_equal(nrf_write_file_atomic(path, txt, strlen(txt)), NRF_OK);
}

/* metrics.jsonl as train.c writes it: NM records (steps 1, 10, 20, ...) and an end event. */
static void write_metrics(const char *path, int bad_lines) {
    static char buf[NM * 256 + 1024];
    size_t n = 0;
    for (int i = 0; i < NM; i++) {
        int step = i == 0 ? 1 : 10 * i;
        double loss = 0.05 * exp(-0.08 * i) + 0.002, psnr = -10 * log10(loss);
        n += (size_t)snprintf(buf + n, sizeof buf - n,
                              "{\"step\":%d,\"loss\":%.6g,\"psnr\":%.4f,\"lr\":0.01,"
                              "\"rays_per_sec\":12345.0,\"elapsed\":%.3f,\"rays\":4096,"
                              "\"samples\":262144,\"live\":200000,\"occupied\":0.2}\n",
                              step, loss, psnr, 0.37 * step);
        if (bad_lines && i == NM / 2)
            n += (size_t)snprintf(buf + n, sizeof buf - n, "{\"step\":12, \"loss\n[1,2]\n");
    }
    snprintf(buf + n, sizeof buf - n,
             "{\"event\":\"end\",\"step\":%d,\"loss\":0.003,\"psnr\":25.2,\"rays_per_sec\":1.0,"
             "\"seconds\":%.3f}\n",
             10 * (NM - 1), 0.37 * 10 * (NM - 1));
    write_text(path, buf);
}

static char tmpdir[256];

static int setup_dir(void **state) {
    (void)state;
    const char *t = getenv("TMPDIR");
    snprintf(tmpdir, sizeof tmpdir, "%s/nrf_report_XXXXXX", t && *t ? t : "/tmp");
    return mkdtemp(tmpdir) ? 0 : -1;
}

static int teardown_dir(void **state) {
    (void)state;
    static const char *names[] = {"metrics.jsonl", "report.html", "shot.png", "r2.html",
                                  "r3.html",       "r4.html",     "r5.html"};
    char p[512];
    for (size_t i = 0; i < sizeof names / sizeof *names; i++) {
        snprintf(p, sizeof p, "%s/%s", tmpdir, names[i]);
        unlink(p);
    }
    rmdir(tmpdir);
    return 0;
}

__attribute__((noinline)) static char *slurp(const char *path) {
    char *txt = NULL;
    size_t n = 0;
    assert_int_equal(nrf_read_file(path, (size_t)1 << 28, &txt, &n), NRF_OK);
    return txt;
}

static int count(const char *hay, const char *needle) {
    int n = 0;
    for (const char *p = strstr(hay, needle); p; p = strstr(p + strlen(needle), needle)) n++;
    return n;
}

static void fill_report(nrf_report *r, const synth *s, int nv, const char *model) {
    memset(r, 0, sizeof *r);
    r->model_path = model;
    r->data_path = "data/<synthetic> & co";
    r->split = "test";
    r->background = "white";
    r->width = W;
    r->height = H;
    r->psnr = s->psnr;
    r->ssim = s->ssim;
    r->seconds = 0.5;
    r->n_views = nv;
    r->views = s->views;
    r->shots = &s->shots;
}

/* Points in each polyline's points="..." attribute, into pts[] (returns the polyline count). */
static int polyline_points(const char *html, int *pts, int max) {
    int n = 0;
    for (const char *p = strstr(html, "<polyline"); p && n < max; p = strstr(p + 1, "<polyline")) {
        const char *a = strstr(p, "points=\"");
        assert_non_null(a);
        a += 8;
        const char *e = strchr(a, '"');
        assert_non_null(e);
        int k = 0;
        for (const char *q = a; q < e;) {
            while (q < e && *q == ' ') q++;
            if (q >= e) break;
            double x, y;
            int used = 0;
            assert_int_equal(sscanf(q, "%lf,%lf%n", &x, &y, &used), 2);
            assert_true(x >= 0 && x <= 560 && y >= 0 && y <= 300);
            q += used;
            k++;
        }
        pts[n++] = k;
    }
    return n;
}

static int b64val(int c) {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+') return 62;
    if (c == '/') return 63;
    return -1;
}

/* Decodes base64 from s up to the first character outside the alphabet (and '='). */
static unsigned char *b64decode(const char *s, size_t *n) {
    size_t len = 0;
    while (b64val((unsigned char)s[len]) >= 0 || s[len] == '=') len++;
    assert_int_equal(len % 4, 0);
    unsigned char *out = malloc(len / 4 * 3 + 1);
    assert_non_null(out);
    size_t k = 0;
    for (size_t i = 0; i < len; i += 4) {
        int v[4];
        for (int j = 0; j < 4; j++) v[j] = s[i + j] == '=' ? 0 : b64val((unsigned char)s[i + j]);
        unsigned x = (unsigned)(v[0] << 18 | v[1] << 12 | v[2] << 6 | v[3]);
        out[k++] = (unsigned char)(x >> 16);
        if (s[i + 2] != '=') out[k++] = (unsigned char)(x >> 8);
        if (s[i + 3] != '=') out[k++] = (unsigned char)x;
    }
    *n = k;
    return out;
}

static int cmp_view(const void *a, const void *b) {
    const nrf_report_view *x = a, *y = b;
    if (x->psnr != y->psnr) return x->psnr < y->psnr ? -1 : 1;
    return (x->index > y->index) - (x->index < y->index);
}

static void test_shots_keep_worst_and_best(void **state) {
    (void)state;
    synth s;
    synth_make(&s, NV);
    nrf_report_view sorted[NV];
    memcpy(sorted, s.views, sizeof sorted);
    qsort(sorted, NV, sizeof *sorted, cmp_view);
    assert_true(sorted[0].psnr < sorted[NV - 1].psnr - 3); /* the views differ */
    assert_int_equal(s.shots.n, 2 * NRF_REPORT_SHOTS);
    for (int i = 0; i < NV; i++) {
        int want = i < NRF_REPORT_SHOTS || i >= NV - NRF_REPORT_SHOTS, have = 0;
        for (int j = 0; j < s.shots.n; j++) have |= s.shots.shot[j].index == sorted[i].index;
        assert_int_equal(have, want);
    }
    for (int j = 0; j < s.shots.n; j++) {
        const nrf_report_shot *t = &s.shots.shot[j];
        assert_int_equal(t->w, W);
        assert_int_equal(t->h, H);
        assert_int_equal(t->shrink, 1);
        assert_int_equal(t->img.w, 3 * W + 2 * NRF_REPORT_GAP);
        assert_int_equal(t->img.h, H);
        assert_int_equal(t->img.c, 3);
    }
    synth_free(&s);
}

static void test_triplet_shrinks_large_views(void **state) {
    (void)state;
    int w = 1700, h = 900;
    float *a = calloc((size_t)w * h * 3, sizeof(float)), *b = malloc(sizeof(float) * w * h * 3);
    assert_non_null(a);
    assert_non_null(b);
    for (size_t i = 0; i < (size_t)w * h * 3; i++) b[i] = 0.125f; /* error 0.125 x4 = 0.5 */
    nrf_image img;
    int pw, ph, f;
    assert_int_equal(nrf_report_triplet(&img, b, a, w, h, &pw, &ph, &f), NRF_OK);
    assert_int_equal(f, 3);
    assert_int_equal(pw, 566);
    assert_int_equal(ph, 300);
    assert_int_equal(img.w, 3 * pw + 2 * NRF_REPORT_GAP);
    const uint8_t *g = img.data, *r = img.data + (pw + NRF_REPORT_GAP) * 3,
                  *e = img.data + 2 * (pw + NRF_REPORT_GAP) * 3, *gap = img.data + pw * 3;
    assert_int_equal(g[0], 0);
    assert_int_equal(r[0], 32); /* 0.125 * 255 + 0.5 */
    assert_int_equal(gap[0], 255);
    assert_int_equal(e[0], 255); /* heat(0.5) = (1, 0.5, 0) */
    assert_int_equal(e[1], 128);
    assert_int_equal(e[2], 0);
    nrf_image_free(&img);
    free(a);
    free(b);
}

static void test_report_document(void **state) {
    (void)state;
    synth s;
    synth_make(&s, NV);
    char model[512], metrics[512], path[512], png[512];
    snprintf(model, sizeof model, "%s/model.nrf", tmpdir);
    snprintf(metrics, sizeof metrics, "%s/metrics.jsonl", tmpdir);
    snprintf(path, sizeof path, "%s/report.html", tmpdir);
    snprintf(png, sizeof png, "%s/shot.png", tmpdir);
    write_metrics(metrics, 0);
    nrf_report r;
    fill_report(&r, &s, NV, model);
    assert_int_equal(nrf_report_write(path, &r), NRF_OK);
    char *html = slurp(path);

    /* one HTML document, nothing external */
    assert_int_equal(strncmp(html, "<!DOCTYPE html>\n<html", 21), 0);
    assert_int_equal(count(html, "<html"), 1);
    assert_int_equal(count(html, "</html>"), 1);
    assert_int_equal(count(html, "<body"), 1);
    assert_int_equal(strcmp(html + strlen(html) - 8, "</html>\n"), 0);
    assert_null(strstr(html, "http://"));
    assert_null(strstr(html, "https://"));
    assert_null(strstr(html, "<script"));
    assert_null(strstr(html, "<link"));
    assert_null(strstr(html, "url("));
    assert_non_null(strstr(html, "data/&lt;synthetic&gt; &amp; co")); /* escaped */
    assert_non_null(strstr(html, model));
    char want[128];
    snprintf(want, sizeof want, "%.2f dB", s.psnr);
    assert_non_null(strstr(html, want));
    snprintf(want, sizeof want, "%.4f", s.ssim);
    assert_non_null(strstr(html, want));
    assert_non_null(strstr(html, "test, 10 views of 96x64"));

    /* per-view table: a header row and one row per view */
    assert_int_equal(count(html, "<tr"), NV + 1);
    assert_int_equal(count(html, "<tr class=\"worst\">"), NRF_REPORT_SHOTS);
    assert_int_equal(count(html, "<tr class=\"best\">"), NRF_REPORT_SHOTS);

    /* six triplet images: worst first, lowest PSNR first */
    assert_int_equal(count(html, "<img"), 2 * NRF_REPORT_SHOTS);
    assert_int_equal(count(html, "data:image/png;base64,"), 2 * NRF_REPORT_SHOTS);
    nrf_report_view sorted[NV];
    memcpy(sorted, s.views, sizeof sorted);
    qsort(sorted, NV, sizeof *sorted, cmp_view);
    const char *fig = html;
    for (int i = 0; i < 2 * NRF_REPORT_SHOTS; i++) {
        fig = strstr(fig, "<figure id=\"view-");
        assert_non_null(fig);
        int idx = atoi(fig + 17);
        int want_idx = i < NRF_REPORT_SHOTS ? sorted[i].index : sorted[NV + 2 - i].index;
        assert_int_equal(idx, want_idx);
        fig++;
    }

    /* the first image decodes, through nrf_image_read, to exactly the worst view's triplet */
    const char *d = strstr(html, "data:image/png;base64,") + 22;
    size_t n;
    unsigned char *bytes = b64decode(d, &n);
    assert_true(n > 8 && !memcmp(bytes, "\x89PNG\r\n\x1a\n", 8));
    assert_int_equal(nrf_write_file_atomic(png, bytes, n), NRF_OK);
    free(bytes);
    nrf_image img, ref;
    assert_int_equal(nrf_image_read(&img, png, 0), NRF_OK);
    int k = sorted[0].index, pw, ph, f;
    assert_int_equal(nrf_report_triplet(&ref, s.rgb[k], s.gt[k], W, H, &pw, &ph, &f), NRF_OK);
    assert_int_equal(img.w, 3 * W + 2 * NRF_REPORT_GAP);
    assert_int_equal(img.h, H);
    assert_int_equal(img.c, 3);
    assert_memory_equal(img.data, ref.data, (size_t)img.w * img.h * 3);
    /* the ground-truth panel is the quantised ground truth */
    float g = s.gt[k][(5 * W + 7) * 3 + 1];
    assert_int_equal(img.data[(5 * img.w + 7) * 3 + 1], (int)(g * 255.0f + 0.5f));
    nrf_image_free(&img);
    nrf_image_free(&ref);

    /* training curves: 4 charts, one point per metrics line */
    int pts[8];
    assert_int_equal(polyline_points(html, pts, 8), 4);
    for (int i = 0; i < 4; i++) assert_int_equal(pts[i], NM);
    assert_int_equal(count(html, "<svg"), 4);
    assert_null(strstr(html, "no-curves"));
    assert_non_null(strstr(html, "ended at step 360"));
    free(html);
    synth_free(&s);
}

static void test_report_without_metrics(void **state) {
    (void)state;
    synth s;
    synth_make(&s, 4); /* fewer views than 2 NRF_REPORT_SHOTS: each shown once */
    assert_int_equal(s.shots.n, 4);
    char model[512], path[512];
    snprintf(model, sizeof model, "%s/nowhere/model.nrf", tmpdir);
    snprintf(path, sizeof path, "%s/r2.html", tmpdir);
    nrf_report r;
    fill_report(&r, &s, 4, model);
    assert_int_equal(nrf_report_write(path, &r), NRF_OK);
    char *html = slurp(path);
    assert_non_null(strstr(html, "id=\"no-curves\""));
    assert_non_null(strstr(html, "nowhere/metrics.jsonl"));
    assert_null(strstr(html, "<polyline"));
    assert_int_equal(count(html, "data:image/png;base64,"), 4);
    assert_int_equal(count(html, "<tr"), 4 + 1);
    assert_int_equal(count(html, "</html>"), 1);
    free(html);

    /* an unreadable (here: a directory) metrics file is stated too */
    snprintf(path, sizeof path, "%s/r3.html", tmpdir);
    r.metrics_path = tmpdir;
    assert_int_equal(nrf_report_write(path, &r), NRF_OK);
    html = slurp(path);
    assert_non_null(strstr(html, "id=\"no-curves\""));
    free(html);

    /* no shots, no views */
    snprintf(path, sizeof path, "%s/r4.html", tmpdir);
    r.shots = NULL;
    r.n_views = 0;
    assert_int_equal(nrf_report_write(path, &r), NRF_OK);
    html = slurp(path);
    assert_int_equal(count(html, "<img"), 0);
    assert_int_equal(count(html, "<tr"), 1);
    free(html);
    synth_free(&s);
}

static void test_report_skips_bad_lines(void **state) {
    (void)state;
    synth s;
    synth_make(&s, 3);
    char model[512], metrics[512], path[512];
    snprintf(model, sizeof model, "%s/model.nrf", tmpdir);
    snprintf(metrics, sizeof metrics, "%s/metrics.jsonl", tmpdir);
    snprintf(path, sizeof path, "%s/r5.html", tmpdir);
    write_metrics(metrics, 1);
    nrf_report r;
    fill_report(&r, &s, 3, model);
    assert_int_equal(nrf_report_write(path, &r), NRF_OK);
    char *html = slurp(path);
    int pts[8];
    assert_int_equal(polyline_points(html, pts, 8), 4);
    for (int i = 0; i < 4; i++) assert_int_equal(pts[i], NM);
    assert_non_null(strstr(html, "2 unreadable lines skipped"));
    free(html);
    synth_free(&s);
}

static void test_report_error_leaves_nothing(void **state) {
    (void)state;
    synth s;
    synth_make(&s, 2);
    char path[512];
    snprintf(path, sizeof path, "%s/no/such/dir/report.html", tmpdir);
    nrf_report r;
    fill_report(&r, &s, 2, "model.nrf");
    assert_int_not_equal(nrf_report_write(path, &r), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "no/such/dir/report.html"));
    assert_int_equal(access(path, F_OK), -1);
    synth_free(&s);
}

/* ---- helper modes for tests/test_report_chromium.py ---- */

static int write_report_mode(const char *path) {
    char dir[4096], model[4200], metrics[4200];
    snprintf(dir, sizeof dir, "%s", path);
    char *slash = strrchr(dir, '/');
    if (slash)
        *slash = 0;
    else
        snprintf(dir, sizeof dir, ".");
    snprintf(model, sizeof model, "%s/model.nrf", dir);
    snprintf(metrics, sizeof metrics, "%s/metrics.jsonl", dir);
    write_metrics(metrics, 0);
    synth s;
    synth_make(&s, NV);
    nrf_report r;
    fill_report(&r, &s, NV, model);
    nrf_status st = nrf_report_write(path, &r);
    synth_free(&s);
    if (st != NRF_OK) fprintf(stderr, "test_report: %s\n", nrf_last_error());
    return st == NRF_OK ? 0 : 1;
}

static int png_stats_mode(const char *path) {
    nrf_image img;
    if (nrf_image_read(&img, path, 3) != NRF_OK) {
        fprintf(stderr, "test_report: %s\n", nrf_last_error());
        return 1;
    }
    uint8_t *seen = calloc((size_t)1 << 21, 1); /* one bit per 24-bit colour */
    if (!seen) return 1;
    size_t n = (size_t)img.w * img.h, distinct = 0, nonwhite = 0;
    for (size_t i = 0; i < n; i++) {
        const uint8_t *p = img.data + 3 * i;
        uint32_t c = (uint32_t)p[0] << 16 | (uint32_t)p[1] << 8 | p[2];
        if (!(seen[c >> 3] & (1u << (c & 7)))) seen[c >> 3] |= (uint8_t)(1u << (c & 7)), distinct++;
        nonwhite += c != 0xffffff;
    }
    printf("%d %d %zu %zu\n", img.w, img.h, distinct, n ? nonwhite * 1000 / n : 0);
    free(seen);
    nrf_image_free(&img);
    return 0;
}

int main(int argc, char **argv) {
    if (argc == 3 && !strcmp(argv[1], "--write-report")) return write_report_mode(argv[2]);
    if (argc == 3 && !strcmp(argv[1], "--png-stats")) return png_stats_mode(argv[2]);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_shots_keep_worst_and_best),
        cmocka_unit_test(test_triplet_shrinks_large_views),
        cmocka_unit_test(test_report_document),
        cmocka_unit_test(test_report_without_metrics),
        cmocka_unit_test(test_report_skips_bad_lines),
        cmocka_unit_test(test_report_error_leaves_nothing),
    };
    return nrf_run_tests(tests, setup_dir, teardown_dir);
}
