#include "eval/report.h"

#include "core/fs.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <png.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- shots: the worst and best views so far ---- */

void nrf_report_shots_init(nrf_report_shots *s) {
    memset(s, 0, sizeof *s);
}

void nrf_report_shots_free(nrf_report_shots *s) {
    for (int i = 0; i < s->n; i++) nrf_image_free(&s->shot[i].img);
    memset(s, 0, sizeof *s);
}

static double psnr_key(double p) {
    return isnan(p) ? -INFINITY : p;
}

/* Total order on (psnr, index): <0 when a ranks below b. */
static int shot_cmp(double pa, int ia, double pb, int ib) {
    double a = psnr_key(pa), b = psnr_key(pb);
    if (a != b) return a < b ? -1 : 1;
    return (ia > ib) - (ia < ib);
}

static float clamp01(float v) {
    return v > 0.0f ? (v < 1.0f ? v : 1.0f) : 0.0f;
}

static uint8_t to_u8(float v) {
    if (!(v > 0.0f)) return 0;
    if (v >= 1.0f) return 255;
    return (uint8_t)(v * 255.0f + 0.5f);
}

/* "hot" colour map: black -> red -> yellow -> white. */
static void heat(float v, uint8_t *rgb) {
    rgb[0] = to_u8(3.0f * v);
    rgb[1] = to_u8(3.0f * v - 1.0f);
    rgb[2] = to_u8(3.0f * v - 2.0f);
}

nrf_status nrf_report_triplet(nrf_image *out, const float *render, const float *gt, int w, int h,
                              int *panel_w, int *panel_h, int *shrink) {
    if (!render || !gt || w <= 0 || h <= 0)
        return nrf_fail(NRF_ERR_ARG, "report: invalid view image");
    int f = 1;
    while (w / f > NRF_REPORT_MAX_PANEL || h / f > NRF_REPORT_MAX_PANEL) f++;
    int pw = w / f, ph = h / f, tw = 3 * pw + 2 * NRF_REPORT_GAP;
    NRF_TRY(nrf_image_alloc(out, tw, ph, 3));
    memset(out->data, 255, (size_t)tw * ph * 3);
    float inv = 1.0f / (float)(f * f);
    for (int y = 0; y < ph; y++)
        for (int x = 0; x < pw; x++) {
            float sg[3] = {0, 0, 0}, sr[3] = {0, 0, 0}, se = 0;
            for (int j = 0; j < f; j++)
                for (int i = 0; i < f; i++) {
                    size_t p = ((size_t)(y * f + j) * w + (size_t)(x * f + i)) * 3;
                    float e = 0;
                    for (int c = 0; c < 3; c++) {
                        float g = clamp01(gt[p + c]), r = clamp01(render[p + c]);
                        sg[c] += g;
                        sr[c] += r;
                        e += fabsf(r - g);
                    }
                    se += e / 3.0f;
                }
            uint8_t *row = out->data + (size_t)y * tw * 3;
            uint8_t *pg = row + (size_t)x * 3, *pr = row + (size_t)(pw + NRF_REPORT_GAP + x) * 3,
                    *pe = row + (size_t)(2 * (pw + NRF_REPORT_GAP) + x) * 3;
            for (int c = 0; c < 3; c++) pg[c] = to_u8(sg[c] * inv), pr[c] = to_u8(sr[c] * inv);
            float v = NRF_REPORT_ERR_GAIN * se * inv;
            heat(v < 1.0f ? v : 1.0f, pe);
        }
    *panel_w = pw, *panel_h = ph, *shrink = f;
    return NRF_OK;
}

/* Whether shot j of s (or the candidate, j = -1) is among the K lowest or highest. */
static int survives(const nrf_report_shots *s, int j, double psnr, int index) {
    int lower = 0, higher = 0;
    for (int i = 0; i < s->n; i++) {
        if (i == j) continue;
        int c = shot_cmp(s->shot[i].psnr, s->shot[i].index, psnr, index);
        if (c < 0) lower++;
        if (c > 0) higher++;
    }
    return lower < NRF_REPORT_SHOTS || higher < NRF_REPORT_SHOTS;
}

nrf_status nrf_report_shots_offer(nrf_report_shots *s, int index, double psnr, const float *render,
                                  const float *gt, int w, int h) {
    if (!survives(s, -1, psnr, index)) return NRF_OK;
    nrf_report_shot *t = &s->shot[s->n];
    memset(t, 0, sizeof *t);
    NRF_TRY(nrf_report_triplet(&t->img, render, gt, w, h, &t->w, &t->h, &t->shrink));
    t->index = index;
    t->psnr = psnr;
    s->n++;
    /* Keeps the union of the K lowest and K highest: at most one shot drops out of each. */
    for (int j = s->n - 1; j >= 0; j--) {
        if (survives(s, j, s->shot[j].psnr, s->shot[j].index)) continue;
        nrf_image_free(&s->shot[j].img);
        memmove(&s->shot[j], &s->shot[j + 1], sizeof s->shot[0] * (size_t)(s->n - 1 - j));
        s->n--;
    }
    return NRF_OK;
}

/* ---- output helpers ---- */

static void put_html(FILE *f, const char *s) {
    for (; s && *s; s++) {
        switch (*s) {
        case '&':
            fputs("&amp;", f);
            break;
        case '<':
            fputs("&lt;", f);
            break;
        case '>':
            fputs("&gt;", f);
            break;
        case '"':
            fputs("&quot;", f);
            break;
        case '\'':
            fputs("&#39;", f);
            break;
        default:
            fputc(*s, f);
        }
    }
}

static void put_base64(FILE *f, const unsigned char *d, size_t n) {
    static const char tab[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    char buf[4096];
    size_t k = 0;
    for (size_t i = 0; i < n; i += 3) {
        unsigned v = (unsigned)d[i] << 16;
        if (i + 1 < n) v |= (unsigned)d[i + 1] << 8;
        if (i + 2 < n) v |= d[i + 2];
        buf[k++] = tab[(v >> 18) & 63];
        buf[k++] = tab[(v >> 12) & 63];
        buf[k++] = i + 1 < n ? tab[(v >> 6) & 63] : '=';
        buf[k++] = i + 2 < n ? tab[v & 63] : '=';
        if (k + 4 > sizeof buf) fwrite(buf, 1, k, f), k = 0;
    }
    fwrite(buf, 1, k, f);
}

/* 8-bit PNG of img in memory (malloc'd). */
static nrf_status png_encode(const nrf_image *img, unsigned char **out, size_t *n) {
    png_image im;
    memset(&im, 0, sizeof im);
    im.version = PNG_IMAGE_VERSION;
    im.width = (png_uint_32)img->w;
    im.height = (png_uint_32)img->h;
    im.format = PNG_FORMAT_RGB;
    png_alloc_size_t size = PNG_IMAGE_PNG_SIZE_MAX(im);
    *out = NULL;
    unsigned char *buf = malloc(size);
    if (!buf) return nrf_fail(NRF_ERR_NOMEM, "report: out of memory for a PNG");
    if (!png_image_write_to_memory(&im, buf, &size, 0, img->data, 0, NULL)) {
        nrf_status s = nrf_fail(NRF_ERR_IO, "report: PNG encoding failed: %s", im.message);
        png_image_free(&im);
        free(buf);
        return s;
    }
    *out = buf;
    *n = size;
    return NRF_OK;
}

/* ---- training curves ---- */

typedef struct {
    double step, elapsed, loss, psnr;
} curve_point;

typedef struct {
    curve_point *p;
    int n, bad; /* points, lines that were not JSON objects */
    int has_end;
    double end_step, end_seconds;
    char why[4400]; /* non-empty: no curves, and why */
} curves;

static double num_field(const cJSON *o, const char *name) {
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(o, name);
    return cJSON_IsNumber(v) ? v->valuedouble : NAN;
}

static void curves_load(curves *c, const char *path) {
    memset(c, 0, sizeof *c);
    char *txt = NULL;
    size_t len = 0;
    if (nrf_read_file(path, (size_t)1 << 30, &txt, &len) != NRF_OK) {
        snprintf(c->why, sizeof c->why, "%s", nrf_last_error());
        return;
    }
    int cap = 0;
    for (size_t i = 0; i < len; i++) cap += txt[i] == '\n';
    cap++;
    c->p = malloc(sizeof(curve_point) * (size_t)cap);
    if (!c->p) {
        snprintf(c->why, sizeof c->why, "%s: out of memory", path);
        free(txt);
        return;
    }
    for (size_t i = 0; i < len;) {
        size_t e = i;
        while (e < len && txt[e] != '\n') e++;
        size_t b = i;
        while (b < e && (txt[b] == ' ' || txt[b] == '\t' || txt[b] == '\r')) b++;
        if (b < e) {
            cJSON *o = cJSON_ParseWithLength(txt + b, e - b);
            if (!cJSON_IsObject(o)) {
                c->bad++;
            } else if (cJSON_GetObjectItemCaseSensitive(o, "event")) {
                const cJSON *ev = cJSON_GetObjectItemCaseSensitive(o, "event");
                if (cJSON_IsString(ev) && !strcmp(ev->valuestring, "end")) {
                    c->has_end = 1;
                    c->end_step = num_field(o, "step");
                    c->end_seconds = num_field(o, "seconds");
                }
            } else if (c->n < cap) {
                curve_point *p = &c->p[c->n++];
                p->step = num_field(o, "step");
                p->elapsed = num_field(o, "elapsed");
                p->loss = num_field(o, "loss");
                p->psnr = num_field(o, "psnr");
            }
            cJSON_Delete(o);
        }
        i = e + 1;
    }
    free(txt);
    if (c->n == 0)
        snprintf(c->why, sizeof c->why, "%s holds no training records%s", path,
                 c->bad ? " that could be read" : "");
}

typedef struct {
    double lo, hi, step; /* axis range; tick spacing (log axes: in decades) */
    int log;
} axis;

static double nice_step(double range, int target) {
    double raw = range / target, mag = pow(10.0, floor(log10(raw))), r = raw / mag;
    return (r < 1.5 ? 1 : r < 3 ? 2 : r < 7 ? 5 : 10) * mag;
}

static axis make_axis(double lo, double hi, int log_axis) {
    axis a = {0, 1, 1, log_axis};
    if (log_axis) {
        lo = log10(lo), hi = log10(hi);
        a.lo = floor(lo), a.hi = ceil(hi);
        if (a.hi <= a.lo) a.hi = a.lo + 1;
        a.step = a.hi - a.lo > 8 ? 2 : 1;
        return a;
    }
    if (!(hi > lo)) lo -= 0.5, hi += 0.5;
    a.step = nice_step(hi - lo, 5);
    a.lo = floor(lo / a.step) * a.step;
    a.hi = ceil(hi / a.step) * a.step;
    if (a.hi <= a.lo) a.hi = a.lo + a.step;
    return a;
}

static double axis_frac(const axis *a, double v) {
    if (a->log) v = log10(v);
    return (v - a->lo) / (a->hi - a->lo);
}

enum { SVG_W = 560, SVG_H = 300, M_L = 64, M_R = 16, M_T = 28, M_B = 44 };

static double point_x(const curve_point *p, int by_time) {
    return by_time ? p->elapsed : p->step;
}
static double point_y(const curve_point *p, int psnr) {
    return psnr ? p->psnr : p->loss;
}
static int point_ok(const curve_point *p, int by_time, int psnr) {
    double x = point_x(p, by_time), y = point_y(p, psnr);
    return isfinite(x) && isfinite(y) && (psnr || y > 0);
}

/* One chart: loss (log axis) or PSNR against step or elapsed seconds. eval_psnr (finite) is
 * drawn as a dashed line on PSNR charts. */
static void put_chart(FILE *f, const curves *c, int psnr, int by_time, double eval_psnr) {
    const char *yname = psnr ? "PSNR (dB, training batch)" : "loss (log scale)";
    const char *xname = by_time ? "elapsed (s)" : "step";
    double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
    int n = 0;
    for (int i = 0; i < c->n; i++) {
        const curve_point *p = &c->p[i];
        if (!point_ok(p, by_time, psnr)) continue;
        double x = point_x(p, by_time), y = point_y(p, psnr);
        xlo = fmin(xlo, x), xhi = fmax(xhi, x), ylo = fmin(ylo, y), yhi = fmax(yhi, y);
        n++;
    }
    int show_eval = psnr && isfinite(eval_psnr) && n > 0;
    if (show_eval) ylo = fmin(ylo, eval_psnr), yhi = fmax(yhi, eval_psnr);
    fprintf(f,
            "<svg class=\"chart\" width=\"%d\" height=\"%d\" "
            "viewBox=\"0 0 %d %d\" role=\"img\" aria-label=\"",
            SVG_W, SVG_H, SVG_W, SVG_H);
    fprintf(f, "%s against %s\">\n", psnr ? "PSNR" : "loss", xname);
    fprintf(f, "<title>%s against %s</title>\n", psnr ? "PSNR" : "loss", xname);
    fprintf(f, "<text x=\"%d\" y=\"18\" class=\"ctitle\">%s against %s</text>\n", M_L,
            psnr ? "PSNR" : "loss", xname);
    int pw = SVG_W - M_L - M_R, ph = SVG_H - M_T - M_B;
    fprintf(f, "<rect x=\"%d\" y=\"%d\" width=\"%d\" height=\"%d\" class=\"frame\"/>\n", M_L, M_T,
            pw, ph);
    if (n == 0) {
        fprintf(f, "<text x=\"%d\" y=\"%d\" text-anchor=\"middle\">no data</text>\n</svg>\n",
                M_L + pw / 2, M_T + ph / 2);
        return;
    }
    axis ax = make_axis(xlo, xhi, 0), ay = make_axis(ylo, yhi, !psnr);
    /* grid and tick labels */
    for (double t = ax.lo; t <= ax.hi + 1e-9 * ax.step; t += ax.step) {
        double px = M_L + pw * axis_frac(&ax, t);
        fprintf(f,
                "<line x1=\"%.1f\" y1=\"%d\" x2=\"%.1f\" y2=\"%d\" class=\"grid\"/>"
                "<text x=\"%.1f\" y=\"%d\" text-anchor=\"middle\">%g</text>\n",
                px, M_T, px, M_T + ph, px, M_T + ph + 16, fabs(t) < 1e-12 * ax.step ? 0.0 : t);
    }
    for (double t = ay.lo; t <= ay.hi + 1e-9 * ay.step; t += ay.step) {
        double v = ay.log ? pow(10.0, t) : t;
        double py = M_T + ph * (1.0 - axis_frac(&ay, v));
        fprintf(f,
                "<line x1=\"%d\" y1=\"%.1f\" x2=\"%d\" y2=\"%.1f\" class=\"grid\"/>"
                "<text x=\"%d\" y=\"%.1f\" text-anchor=\"end\">%g</text>\n",
                M_L, py, M_L + pw, py, M_L - 6, py + 4, fabs(v) < 1e-12 * ay.step ? 0.0 : v);
        if (ay.log && ay.step == 1 && ay.hi - ay.lo <= 2)
            for (int m = 2; m <= 5; m += 3) { /* 2x and 5x minor lines within a decade */
                double mv = m * v, my = M_T + ph * (1.0 - axis_frac(&ay, mv));
                if (t + 1 > ay.hi + 1e-9) break;
                fprintf(
                    f,
                    "<line x1=\"%d\" y1=\"%.1f\" x2=\"%d\" y2=\"%.1f\" class=\"minor\"/>"
                    "<text x=\"%d\" y=\"%.1f\" text-anchor=\"end\" class=\"mlabel\">%g</text>\n",
                    M_L, my, M_L + pw, my, M_L - 6, my + 4, mv);
            }
    }
    fprintf(f, "<text x=\"%d\" y=\"%d\" text-anchor=\"middle\">%s</text>\n", M_L + pw / 2,
            SVG_H - 8, xname);
    fprintf(f,
            "<text x=\"14\" y=\"%d\" text-anchor=\"middle\" transform=\"rotate(-90 14 %d)\">%s"
            "</text>\n",
            M_T + ph / 2, M_T + ph / 2, yname);
    if (show_eval) {
        double py = M_T + ph * (1.0 - axis_frac(&ay, eval_psnr));
        fprintf(f,
                "<line x1=\"%d\" y1=\"%.1f\" x2=\"%d\" y2=\"%.1f\" class=\"evalline\"/>"
                "<text x=\"%d\" y=\"%.1f\" text-anchor=\"end\" class=\"evallabel\">eval PSNR "
                "%.2f</text>\n",
                M_L, py, M_L + pw, py, M_L + pw - 4, py - 4, eval_psnr);
    }
    fputs("<polyline class=\"series\" points=\"", f);
    for (int i = 0; i < c->n; i++) {
        const curve_point *p = &c->p[i];
        if (!point_ok(p, by_time, psnr)) continue;
        double px = M_L + pw * axis_frac(&ax, point_x(p, by_time));
        double py = M_T + ph * (1.0 - axis_frac(&ay, point_y(p, psnr)));
        fprintf(f, "%.1f,%.1f ", px, py);
    }
    fputs("\"/>\n</svg>\n", f);
}

/* ---- the document ---- */

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void metrics_path_for(char *out, size_t cap, const char *model) {
    const char *slash = strrchr(model, '/');
    if (!slash)
        snprintf(out, cap, "metrics.jsonl");
    else
        snprintf(out, cap, "%.*s/metrics.jsonl", (int)(slash - model), model);
}

static const char *css =
    "body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;margin:24px auto;"
    "max-width:1180px;padding:0 16px;color:#222;background:#fff}\n"
    "h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.25em;margin-top:1.6em;"
    "border-bottom:1px solid #ddd;padding-bottom:.2em}\n"
    "dl.summary{display:grid;grid-template-columns:max-content auto;gap:4px 16px}\n"
    "dl.summary dt{font-weight:600}dl.summary dd{margin:0;word-break:break-all}\n"
    ".big{font-size:1.5em;font-weight:700}\n"
    "figure{margin:12px 0 20px}.trip{max-width:100%}.trip img{width:100%;height:auto;"
    "display:block}\nimg.px{image-rendering:pixelated}\n"
    "figcaption{font-size:.95em;margin-bottom:4px}\n"
    ".cols{display:flex;font-size:.85em;color:#555}.cols span{flex:1;text-align:center}\n"
    ".charts{display:grid;grid-template-columns:repeat(auto-fill,minmax(560px,1fr));gap:12px}\n"
    "svg.chart{font-size:12px;fill:#333;background:#fafafa}\n"
    "svg .frame{fill:none;stroke:#888}svg .grid{stroke:#ddd}svg .minor{stroke:#eee}\n"
    "svg .mlabel{fill:#999}svg .ctitle{font-weight:600}\n"
    "svg .series{fill:none;stroke:#1f77b4;stroke-width:1.5}\n"
    "svg .evalline{stroke:#d62728;stroke-dasharray:6 4}svg .evallabel{fill:#d62728}\n"
    "table.views{border-collapse:collapse;font-variant-numeric:tabular-nums}\n"
    "table.views th,table.views td{padding:2px 12px;text-align:right;border-bottom:1px solid "
    "#eee}\n"
    "tr.worst td{background:#fde8e8}tr.best td{background:#e6f4ea}\n"
    ".note{color:#555}\n";

static void put_shot(FILE *f, const char *label, int rank, const nrf_report_shot *t,
                     const nrf_report *r, const unsigned char *png, size_t png_n) {
    double ssim = NAN, secs = NAN;
    const char *name = NULL;
    for (int i = 0; i < r->n_views; i++)
        if (r->views[i].index == t->index)
            ssim = r->views[i].ssim, secs = r->views[i].seconds, name = r->views[i].name;
    fprintf(f, "<figure id=\"view-%d\"><figcaption><b>%s %d</b>: view %d", t->index, label, rank,
            t->index);
    if (name) {
        fputs(" (", f);
        put_html(f, name);
        fputs(")", f);
    }
    fprintf(f, " &mdash; PSNR %.2f dB, SSIM %.4f, rendered in %.3f s%s</figcaption>\n", t->psnr,
            ssim, secs, t->shrink > 1 ? " (shown shrunk)" : "");
    /* Small views are shown enlarged by an integer factor (pixelated), up to the page width
     * and 320 pixels high. */
    int scale = 1;
    while ((scale + 1) * t->img.w <= 1140 && (scale + 1) * t->img.h <= 320) scale++;
    fprintf(f,
            "<div class=\"trip\" style=\"width:%dpx\"><div class=\"cols\"><span>ground "
            "truth</span><span>render</span><span>error</span></div>\n",
            scale * t->img.w);
    fprintf(f,
            "<img%s width=\"%d\" height=\"%d\" alt=\"view %d: ground truth, render, error\" "
            "src=\"data:image/png;base64,",
            scale > 1 ? " class=\"px\"" : "", t->img.w, t->img.h, t->index);
    put_base64(f, png, png_n);
    fputs("\"></div></figure>\n", f);
}

nrf_status nrf_report_write(const char *path, const nrf_report *r) {
    if (!path || !r || r->n_views < 0 || (r->n_views > 0 && !r->views))
        return nrf_fail(NRF_ERR_ARG, "report: invalid arguments");
    /* Everything that can fail before writing is done first. */
    const nrf_report_shots *sh = r->shots;
    int ns = sh ? sh->n : 0, order[2 * NRF_REPORT_SHOTS + 1];
    for (int i = 0; i < ns; i++) order[i] = i;
    for (int i = 1; i < ns; i++) /* ascending PSNR */
        for (int j = i; j > 0; j--) {
            const nrf_report_shot *a = &sh->shot[order[j - 1]], *b = &sh->shot[order[j]];
            if (shot_cmp(a->psnr, a->index, b->psnr, b->index) <= 0) break;
            int t = order[j];
            order[j] = order[j - 1], order[j - 1] = t;
        }
    unsigned char *png[2 * NRF_REPORT_SHOTS + 1] = {0};
    size_t png_n[2 * NRF_REPORT_SHOTS + 1] = {0};
    nrf_status st = NRF_OK;
    for (int i = 0; i < ns && st == NRF_OK; i++)
        st = png_encode(&sh->shot[i].img, &png[i], &png_n[i]);
    double *secs = malloc(sizeof(double) * (size_t)(r->n_views > 0 ? r->n_views : 1));
    if (st == NRF_OK && !secs) st = nrf_fail(NRF_ERR_NOMEM, "report: out of memory");
    nrf_atomic_file af;
    memset(&af, 0, sizeof af);
    if (st == NRF_OK) st = nrf_atomic_open(&af, path);
    if (st != NRF_OK) {
        for (int i = 0; i < ns; i++) free(png[i]);
        free(secs);
        return st;
    }
    char mpath[4200];
    if (r->metrics_path)
        snprintf(mpath, sizeof mpath, "%s", r->metrics_path);
    else
        metrics_path_for(mpath, sizeof mpath, r->model_path ? r->model_path : "");
    curves cv;
    curves_load(&cv, mpath);

    FILE *f = af.f;
    const char *split = r->split ? r->split : "";
    fputs("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n", f);
    fputs("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n", f);
    fputs("<title>nerfc eval: ", f);
    put_html(f, split);
    fprintf(f, " PSNR %.2f dB, SSIM %.4f</title>\n<style>\n%s</style>\n</head>\n<body>\n", r->psnr,
            r->ssim, css);
    fputs("<h1>nerfc evaluation report</h1>\n<dl class=\"summary\">\n", f);
    fprintf(f, "<dt>PSNR</dt><dd class=\"big\">%.2f dB</dd>\n", r->psnr);
    fprintf(f, "<dt>SSIM</dt><dd class=\"big\">%.4f</dd>\n", r->ssim);
    fputs("<dt>Model</dt><dd>", f);
    put_html(f, r->model_path);
    fputs("</dd>\n<dt>Data</dt><dd>", f);
    put_html(f, r->data_path);
    fputs("</dd>\n<dt>Split</dt><dd>", f);
    put_html(f, split);
    fprintf(f, ", %d view%s", r->n_views, r->n_views == 1 ? "" : "s");
    if (r->width > 0 && r->height > 0) fprintf(f, " of %dx%d", r->width, r->height);
    fputs("</dd>\n", f);
    if (r->background) {
        fputs("<dt>Background</dt><dd>", f);
        put_html(f, r->background);
        fputs("</dd>\n", f);
    }
    for (int i = 0; i < r->n_views; i++) secs[i] = r->views[i].seconds;
    double med = 0;
    if (r->n_views > 0) {
        qsort(secs, (size_t)r->n_views, sizeof(double), cmp_double);
        int n = r->n_views;
        med = n % 2 ? secs[n / 2] : 0.5 * (secs[n / 2 - 1] + secs[n / 2]);
    }
    fprintf(f, "<dt>Render time</dt><dd>%.2f s in all, median %.3f s per view</dd>\n", r->seconds,
            med);
    fputs("<dt>Metrics</dt><dd>PSNR = 10 log<sub>10</sub>(1/MSE) over RGB in [0,1] and SSIM "
          "(11&times;11 Gaussian window, &sigma; 1.5), per image, averaged over the images</dd>\n"
          "</dl>\n",
          f);

    /* worst and best views */
    int nworst = ns < NRF_REPORT_SHOTS ? ns : NRF_REPORT_SHOTS;
    int nbest = ns - nworst < NRF_REPORT_SHOTS ? ns - nworst : NRF_REPORT_SHOTS;
    fputs("<h2>Worst and best views by PSNR</h2>\n", f);
    if (ns == 0) {
        fputs("<p class=\"note\">No view images were collected.</p>\n", f);
    } else {
        fprintf(f,
                "<p class=\"note\">Each row: ground truth, render, and the error: the mean over "
                "RGB of |render &minus; ground truth| &times;%g on a heat map (black 0, red, "
                "yellow, white &ge; %.3g).</p>\n",
                (double)NRF_REPORT_ERR_GAIN, 1.0 / NRF_REPORT_ERR_GAIN);
        for (int i = 0; i < nworst; i++) {
            int k = order[i];
            put_shot(f, "worst", i + 1, &sh->shot[k], r, png[k], png_n[k]);
        }
        for (int i = 0; i < nbest; i++) {
            int k = order[ns - 1 - i];
            put_shot(f, "best", i + 1, &sh->shot[k], r, png[k], png_n[k]);
        }
    }

    /* training curves */
    fputs("<h2>Training curves</h2>\n", f);
    if (cv.why[0]) {
        fputs("<p class=\"note\" id=\"no-curves\">Training curves are not available: ", f);
        put_html(f, cv.why);
        fputs(".</p>\n", f);
    } else {
        fputs("<p class=\"note\">From ", f);
        put_html(f, mpath);
        fprintf(f, ": %d record%s", cv.n, cv.n == 1 ? "" : "s");
        if (cv.bad) fprintf(f, ", %d unreadable line%s skipped", cv.bad, cv.bad == 1 ? "" : "s");
        if (cv.has_end)
            fprintf(f, "; the run ended at step %.0f after %.1f s of training", cv.end_step,
                    cv.end_seconds);
        else
            fputs("; no end record (the run was interrupted or is still going)", f);
        fputs(". Loss and PSNR are of the training batch; the dashed line is this evaluation's "
              "PSNR.</p>\n<div class=\"charts\">\n",
              f);
        put_chart(f, &cv, 0, 0, r->psnr);
        put_chart(f, &cv, 0, 1, r->psnr);
        put_chart(f, &cv, 1, 0, r->psnr);
        put_chart(f, &cv, 1, 1, r->psnr);
        fputs("</div>\n", f);
    }

    /* per-view table */
    fputs(
        "<h2>Per-view results</h2>\n<table class=\"views\">\n<thead><tr><th>view</th>"
        "<th>image</th><th>PSNR (dB)</th><th>SSIM</th><th>render (s)</th></tr></thead>\n<tbody>\n",
        f);
    for (int i = 0; i < r->n_views; i++) {
        const nrf_report_view *v = &r->views[i];
        const char *cls = "";
        for (int j = 0; j < nworst; j++)
            if (sh->shot[order[j]].index == v->index) cls = " class=\"worst\"";
        for (int j = 0; j < nbest; j++)
            if (sh->shot[order[ns - 1 - j]].index == v->index) cls = " class=\"best\"";
        fprintf(f, "<tr%s><td>%d</td><td>", cls, v->index);
        put_html(f, v->name ? v->name : "");
        fprintf(f, "</td><td>%.2f</td><td>%.4f</td><td>%.3f</td></tr>\n", v->psnr, v->ssim,
                v->seconds);
    }
    fputs("</tbody>\n</table>\n</body>\n</html>\n", f);

    free(cv.p);
    for (int i = 0; i < ns; i++) free(png[i]);
    free(secs);
    return nrf_atomic_commit(&af);
}
