/* The evaluation report: one self-contained HTML file (no external resources) with the overall
 * PSNR/SSIM, a per-view table, ground truth / render / error images of the worst and best
 * views by PSNR (base64 PNG data URIs) and the training curves from metrics.jsonl (inline SVG).
 *
 * The images are collected while evaluating: nrf_report_shots_offer() keeps only the views
 * that are, so far, among the NRF_REPORT_SHOTS lowest or highest PSNR, each as one small
 * ready-made triplet image, so memory does not grow with the number of views. */
#ifndef NRF_EVAL_REPORT_H
#define NRF_EVAL_REPORT_H

#include "core/status.h"
#include "io/image.h"

/* Worst and best views shown as images. */
#define NRF_REPORT_SHOTS 3
/* Panels are shrunk (area averaging, integer factor) until both sides fit this. */
#define NRF_REPORT_MAX_PANEL 800
/* White columns between the three panels of a triplet image. */
#define NRF_REPORT_GAP 4
/* The error panel shows min(1, NRF_REPORT_ERR_GAIN * mean_c |render - gt|) on a heat map
 * (black, red, yellow, white). */
#define NRF_REPORT_ERR_GAIN 4.0f

typedef struct {
    int index; /* view index in the split */
    double psnr, ssim, seconds;
    const char *name; /* its image's file name, or NULL */
} nrf_report_view;

typedef struct {
    int index;
    double psnr;
    int w, h;      /* one panel, after shrinking */
    int shrink;    /* the view was shrunk by this factor (1: full size) */
    nrf_image img; /* RGB, (3 w + 2 NRF_REPORT_GAP) x h: ground truth | render | error */
} nrf_report_shot;

typedef struct {
    int n; /* shots held, at most 2 NRF_REPORT_SHOTS */
    nrf_report_shot shot[2 * NRF_REPORT_SHOTS + 1];
} nrf_report_shots;

void nrf_report_shots_init(nrf_report_shots *s);
void nrf_report_shots_free(nrf_report_shots *s);
/* Offers one view (render and ground truth: interleaved float RGB [w*h*3], used clamped to
 * [0,1]). It is kept iff it is among the NRF_REPORT_SHOTS lowest or highest PSNR offered so
 * far (ties broken by index; a NaN PSNR counts as the lowest); shots that drop out of both are
 * freed. Only the triplet image is kept, not the inputs. */
nrf_status nrf_report_shots_offer(nrf_report_shots *s, int index, double psnr, const float *render,
                                  const float *gt, int w, int h);
/* The triplet image alone (what offer keeps), into *out (freed by the caller). */
nrf_status nrf_report_triplet(nrf_image *out, const float *render, const float *gt, int w, int h,
                              int *panel_w, int *panel_h, int *shrink);

typedef struct {
    const char *model_path, *data_path, *split; /* shown as given */
    const char *background;                     /* shown if non-NULL */
    int width, height;                          /* resolution of the views (0: not shown) */
    double psnr, ssim;                          /* means over the views */
    double seconds;                             /* total render time */
    int n_views;
    const nrf_report_view *views;  /* [n_views], in split order */
    const nrf_report_shots *shots; /* NULL: no images */
    const char *metrics_path;      /* NULL: metrics.jsonl in model_path's folder */
} nrf_report;

/* Writes the report to path atomically (no partial file on failure). A missing, unreadable or
 * empty metrics.jsonl is stated in the report, not an error. The curves plot every training
 * line (those without "event") with a numeric step, elapsed and loss (loss > 0, log axis) or
 * psnr: one polyline point per line and series. */
nrf_status nrf_report_write(const char *path, const nrf_report *r);

#endif
