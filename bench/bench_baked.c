/* Frame time of the baked CPU renderer: every test view of a Blender dataset rendered from a
 * baked asset at the dataset's size and at 2x, median and mean of the wall time per view
 * (ray generation, marching and shading; one warm-up view first). One JSON line on stdout.
 * usage: bench_baked ASSET.nrf DATA_DIR [SCALE...] */
#include "core/log.h"
#include "model/arch_baked.h"
#include "model/paths.h"
#include "model/view.h"
#include "scene/load.h"

#include <omp.h>
#include <stdio.h>
#include <stdlib.h>

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: bench_baked ASSET.nrf DATA_DIR [SCALE...]\n");
        return 2;
    }
    nrf_log_set_quiet(1);
    nrf_model m;
    if (nrf_model_load(&m, argv[1], 0, 0) != NRF_OK || !nrf_baked_of(&m)) {
        fprintf(stderr, "bench_baked: %s: %s\n", argv[1], nrf_last_error());
        return 1;
    }
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = "test";
    nrf_dataset ds;
    if (nrf_dataset_load_blender(&ds, argv[2], &lo) != NRF_OK) {
        fprintf(stderr, "bench_baked: %s\n", nrf_last_error());
        return 1;
    }
    const nrf_baked *b = nrf_baked_of(&m);
    printf("{\"asset\": \"%s\", \"res\": %d, \"blocks\": %d, \"threads\": %d", argv[1], b->res,
           b->nb, omp_get_max_threads());
    int ns = argc > 3 ? argc - 3 : 2;
    double *t = malloc(sizeof(double) * (size_t)ds.n);
    nrf_view_buffers vb = {0};
    float bg[3] = {1, 1, 1};
    for (int si = 0; si < ns; si++) {
        double scale = argc > 3 ? atof(argv[3 + si]) : (si == 0 ? 1.0 : 2.0);
        int w = 0, h = 0;
        for (int k = -1; k < ds.n; k++) {
            nrf_camera cam = ds.cams[k < 0 ? 0 : k];
            w = (int)(cam.w * scale + 0.5), h = (int)(cam.h * scale + 0.5);
            nrf_camera_resize(&cam, w, h);
            double t0 = nrf_now();
            nrf_render_view(&m, &cam, bg, &vb);
            if (k >= 0) t[k] = nrf_now() - t0;
        }
        double mean = 0;
        for (int k = 0; k < ds.n; k++) mean += t[k] / ds.n;
        qsort(t, (size_t)ds.n, sizeof *t, cmp);
        printf(", \"%dx%d\": {\"views\": %d, \"median_ms\": %.2f, \"mean_ms\": %.2f, "
               "\"max_ms\": %.2f}",
               w, h, ds.n, 1e3 * t[ds.n / 2], 1e3 * mean, 1e3 * t[ds.n - 1]);
    }
    printf("}\n");
    free(t);
    nrf_view_buffers_free(&vb);
    nrf_dataset_free(&ds);
    nrf_model_free(&m);
    return 0;
}
