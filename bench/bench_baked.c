/* Frame time of the baked CPU renderer: the test views of a dataset (any format; loaded in the
 * asset's stored frame at its training downscale, as eval --baked loads them) rendered from a
 * baked asset at the dataset's size times each SCALE (default 1 and 2), one warm-up view first.
 * Per view: the wall time of nrf_render_view (ray generation, marching and shading), of
 * nrf_baked_render alone (marching and shading), and the CPU time of the whole process during
 * nrf_baked_render (on a machine shared with other jobs the wall time grows with their load,
 * the CPU time much less: compare versions by it, or by wall time on a quiet machine). Median,
 * mean and max over the views; one JSON line on stdout.
 * --limit N: the first N test views only.
 * usage: bench_baked ASSET.nrf DATA_DIR [--limit N] [SCALE...] */
#include "core/log.h"
#include "model/arch_baked.h"
#include "model/paths.h"
#include "model/view.h"
#include "scene/load.h"

#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double cpu_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* "name": {"median_ms": .., "mean_ms": .., "max_ms": ..} of t [n] (sorted here) */
static void stats(const char *name, double *t, int n) {
    double mean = 0;
    for (int k = 0; k < n; k++) mean += t[k] / n;
    qsort(t, (size_t)n, sizeof *t, cmp);
    printf("\"%s\": {\"median_ms\": %.2f, \"mean_ms\": %.2f, \"max_ms\": %.2f}", name,
           1e3 * t[n / 2], 1e3 * mean, 1e3 * t[n - 1]);
}

int main(int argc, char **argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: bench_baked ASSET.nrf DATA_DIR [--limit N] [SCALE...]\n");
        return 2;
    }
    int a = 3, limit = 0;
    if (argc > a + 1 && !strcmp(argv[a], "--limit")) limit = atoi(argv[a + 1]), a += 2;
    nrf_log_set_quiet(1);
    nrf_model m;
    if (nrf_model_load(&m, argv[1], 0, 0) != NRF_OK || !nrf_baked_of(&m)) {
        fprintf(stderr, "bench_baked: %s: %s\n", argv[1], nrf_last_error());
        return 1;
    }
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = "test";
    lo.downscale = m.cfg.downscale > 0 ? m.cfg.downscale : 1;
    lo.near = m.near, lo.far = m.far;
    lo.bounded = !m.cfg.contract;

    if (m.has_frame) lo.frame = m.frame;
    nrf_dataset ds;
    if (nrf_dataset_load(&ds, argv[2], &lo) != NRF_OK) {
        fprintf(stderr, "bench_baked: %s\n", nrf_last_error());
        return 1;
    }
    int nv = limit > 0 && limit < ds.n ? limit : ds.n; /* the first views of the split */
    const nrf_baked *b = nrf_baked_of(&m);
    printf("{\"asset\": \"%s\", \"res\": %d, \"blocks\": %d, \"contract\": %d, \"threads\": %d",
           argv[1], b->res, b->nb, b->contract, omp_get_max_threads());
    int ns = argc > a ? argc - a : 2;
    double *tv = malloc(sizeof(double) * 3 * (size_t)nv), *tr = tv + nv, *tc = tr + nv;
    nrf_view_buffers vb = {0};
    float bg[3] = {1, 1, 1};
    for (int si = 0; si < ns; si++) {
        double scale = argc > a ? atof(argv[a + si]) : (si == 0 ? 1.0 : 2.0);
        int w = 0, h = 0;
        for (int k = -1; k < nv; k++) {
            nrf_camera cam = ds.cams[k < 0 ? 0 : k];
            w = (int)(cam.w * scale + 0.5), h = (int)(cam.h * scale + 0.5);
            nrf_camera_resize(&cam, w, h);
            double t0 = nrf_now();
            nrf_render_view(&m, &cam, bg, &vb); /* rays into vb, then the render */
            double t1 = nrf_now(), c1 = cpu_now();
            /* the rays in the order nrf_render_view gives them to the renderer */
            nrf_baked_render(b, w * h, vb.to, vb.td, bg, vb.trgb, vb.tdepth, vb.topacity);
            double t2 = nrf_now(), c2 = cpu_now();
            if (k >= 0) tv[k] = t1 - t0, tr[k] = t2 - t1, tc[k] = c2 - c1;
        }
        printf(", \"%dx%d\": {\"views\": %d, ", w, h, nv);
        stats("view", tv, nv);
        printf(", ");
        stats("render", tr, nv);
        printf(", ");
        stats("render_cpu", tc, nv);
        printf(", \"median_ms\": %.2f}", 1e3 * tv[nv / 2]);
    }
    printf("}\n");
    free(tv);
    nrf_view_buffers_free(&vb);
    nrf_dataset_free(&ds);
    nrf_model_free(&m);
    return 0;
}
