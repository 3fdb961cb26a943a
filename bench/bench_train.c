/* Training and rendering throughput of both fields on the built-in scene (or a dataset given
 * as argv[1]), printed as JSON lines. Usage: bench_train [DATA_DIR] [--vanilla-steps N]
 * [--ngp-steps N] [--only vanilla|ngp] */
#include "core/cpu.h"
#include "core/fs.h"
#include "core/log.h"
#include "model/view.h"
#include "scene/synth.h"
#include "train/train.h"

#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void make_batch(const nrf_dataset *ds, int B, nrf_rng *rng, float *o, float *d, float *tg,
                       float *bg) {
    for (int i = 0; i < B; i++) {
        int k = (int)nrf_rng_below(rng, (uint32_t)ds->n);
        int x = (int)nrf_rng_below(rng, (uint32_t)ds->cams[k].w);
        int y = (int)nrf_rng_below(rng, (uint32_t)ds->cams[k].h);
        nrf_camera_ray(&ds->cams[k], x + 0.5f, y + 0.5f, o + 3 * i, d + 3 * i);
        float b[3] = {1, 1, 1};
        memcpy(bg + 3 * i, b, sizeof b);
        nrf_dataset_pixel(ds, k, x, y, b, tg + 3 * i);
    }
}

int main(int argc, char **argv) {
    const char *data = NULL, *only = NULL;
    int vsteps = 4, nsteps = 60;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--vanilla-steps") && i + 1 < argc)
            vsteps = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--ngp-steps") && i + 1 < argc)
            nsteps = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--only") && i + 1 < argc)
            only = argv[++i];
        else
            data = argv[i];
    }
    nrf_log_set_quiet(1);
    char tmp[64] = "/tmp/nrf_bench_XXXXXX";
    if (!data) {
        if (!mkdtemp(tmp)) return 1;
        nrf_synth_opts so;
        nrf_synth_opts_default(&so);
        so.width = so.height = 100;
        if (nrf_synth_write(tmp, &so) != NRF_OK) return 1;
        data = tmp;
    }
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    nrf_dataset ds;
    if (nrf_dataset_load_blender(&ds, data, &lo) != NRF_OK) {
        fprintf(stderr, "bench_train: %s\n", nrf_last_error());
        return 1;
    }
    int threads = omp_get_max_threads();
    const char *cpu = nrf_cpu_model();
    nrf_rng rng;
    nrf_rng_init(&rng, 1, 2);
    if (!only || !strcmp(only, "vanilla")) {
        nrf_config c;
        nrf_config_default(&c, "vanilla");
        nrf_model m;
        if (nrf_model_create(&m, &c, NRF_GEOM(ds.near, ds.far, NULL, c.chunk, 0), 1) != NRF_OK)
            return 1;
        nrf_model_init_params(&m, 0);
        int B = c.rays_per_batch;
        float *buf = malloc(sizeof(float) * 12 * B);
        float *o = buf, *d = buf + 3 * B, *tg = buf + 6 * B, *bg = buf + 9 * B;
        make_batch(&ds, B, &rng, o, d, tg, bg);
        nrf_train_step(&m, B, o, d, tg, bg, 0, 5e-4); /* warm-up */
        double t0 = nrf_now();
        for (int s = 0; s < vsteps; s++) {
            make_batch(&ds, B, &rng, o, d, tg, bg);
            nrf_train_step(&m, B, o, d, tg, bg, (uint64_t)s, 5e-4);
        }
        double dt = nrf_now() - t0;
        double rps = (double)B * vsteps / dt;
        /* dense FLOPs: forward per sample ~ 2 * MACs; x3 for forward + backward */
        double macs = 63.0 * 256 + 4 * 65536.0 + 319.0 * 256 + 2 * 65536.0 + 256 + 65536.0 +
                      283.0 * 128 + 128 * 3;
        double flops_per_ray = 3 * 2 * macs * (c.n_coarse + c.n_coarse + c.n_fine);
        printf("{\"bench\":\"vanilla_train_step\",\"cpu\":\"%s\",\"threads\":%d,\"rays\":%d,"
               "\"samples\":\"%d+%d\",\"rays_per_sec\":%.1f,\"gflops\":%.1f}\n",
               cpu, threads, B, c.n_coarse, c.n_fine, rps, rps * flops_per_ray * 1e-9);
        fflush(stdout);
        free(buf);
        nrf_model_free(&m);
    }
    if (!only || !strcmp(only, "ngp")) {
        nrf_config c;
        nrf_config_default(&c, "ngp");
        nrf_model m;
        if (nrf_model_create(&m, &c,
                             NRF_GEOM(ds.near, ds.far, ds.aabb, 1 << 16, 2 * c.target_samples),
                             1) != NRF_OK) {
            fprintf(stderr, "bench_train: %s\n", nrf_last_error());
            return 1;
        }
        nrf_model_init_params(&m, 0);
        int Bmax = 1 << 16;
        float *buf = malloc(sizeof(float) * 12 * Bmax);
        float *o = buf, *d = buf + 3 * Bmax, *tg = buf + 6 * Bmax, *bg = buf + 9 * Bmax;
        double rays = 0, samples = 0, t_steps = 0, t0 = nrf_now();
        for (int s = 0; s < nsteps; s++) {
            nrf_model_update(&m, m.step, 0);
            int B = nrf_model_batch_rays(&m);
            make_batch(&ds, B, &rng, o, d, tg, bg);
            double ts = nrf_now();
            nrf_train_step(&m, B, o, d, tg, bg, (uint64_t)s, 1e-2);
            if (s >= nsteps / 2) { /* after the grid has carved empty space */
                t_steps += nrf_now() - ts;
                rays += B;
                nrf_model_stats ms;
                nrf_model_stats_get(&m, &ms);
                samples += ms.samples;
            }
        }
        double total = nrf_now() - t0;
        nrf_model_stats ms;
        nrf_model_stats_get(&m, &ms);
        printf("{\"bench\":\"ngp_train_step\",\"cpu\":\"%s\",\"threads\":%d,\"steps\":%d,"
               "\"rays_per_sec\":%.0f,\"samples_per_sec\":%.0f,\"samples_per_step\":%.0f,"
               "\"steps_per_sec\":%.2f,\"occupied\":%.3f,\"wall\":%.1f}\n",
               cpu, threads, nsteps, rays / t_steps, samples / t_steps,
               samples / (nsteps - nsteps / 2), (nsteps - nsteps / 2) / t_steps, ms.occupied,
               total);
        fflush(stdout);
        /* render the first training view */
        float bgw[3] = {1, 1, 1};
        nrf_view_buffers vb = {0};
        nrf_render_view(&m, &ds.cams[0], bgw, &vb);
        double tr = nrf_now();
        int reps = 3;
        for (int r = 0; r < reps; r++) nrf_render_view(&m, &ds.cams[0], bgw, &vb);
        double per = (nrf_now() - tr) / reps;
        printf("{\"bench\":\"ngp_render\",\"cpu\":\"%s\",\"threads\":%d,\"width\":%d,\"height\":%d,"
               "\"seconds_per_view\":%.3f,\"rays_per_sec\":%.0f}\n",
               cpu, threads, ds.cams[0].w, ds.cams[0].h, per,
               (double)ds.cams[0].w * ds.cams[0].h / per);
        nrf_view_buffers_free(&vb);
        free(buf);
        nrf_model_free(&m);
    }
    nrf_dataset_free(&ds);
    if (tmp[15] != 'X') {
        char cmd[128];
        snprintf(cmd, sizeof cmd, "rm -rf '%s'", tmp);
        if (system(cmd) != 0) return 1;
    }
    return 0;
}
