/* The training loop: random ray batches over all training pixels, MSE on coarse and fine,
 * Adam with an exponential learning-rate decay over the run, progress and metrics.jsonl. */
#ifndef NRF_TRAIN_TRAIN_H
#define NRF_TRAIN_TRAIN_H

#include "model/model.h"

#include <stdint.h>

/* What a step reached, for a hook that watches training (the viewer). */
typedef struct {
    int64_t step;
    double loss, psnr, lr, rays_per_sec;
    double elapsed; /* training seconds in this process (paused time excluded) */
    double eta;     /* seconds left by --steps or --time, < 0: unknown */
} nrf_train_progress;

/* Called on the training thread after every step that reached the parameters, with the model in
 * a consistent state (between steps). It must not change the model; it may read it (copy a
 * snapshot) and may block (pause). Returns the seconds it blocked, which the time budget leaves
 * out. */
typedef double (*nrf_train_hook)(void *user, const nrf_model *m, const nrf_train_progress *p);

/* Supervision beyond the colour of the kept pixels (train/removal.h). Zeroed: none. */
typedef struct {
    double depth_loss;  /* weight of the depth loss on pixels with depth (0: off) */
    int remove_masked;  /* masked pixels are supervised by inpaintings of them */
    int mask_dilate;    /* pixels the masks grow by before use (0) */
    int no_confidence;  /* 1: inpaintings weigh 1 (no learned confidence, no filtering) */
    double conf_reg;    /* the confidences' regulariser weight (0: 0.005, the thesis's) */
    double conf_lr;     /* their learning rate (0: 0.01) */
    int filter_rounds;  /* times the least confident frames stop supervising the masked region
                           (-1: the default, 4) */
    double filter_drop; /* fraction of the frames still supervising dropped each round (0: 0.15) */
    const char *inpaint_dir; /* cache of the computed inpaintings (NULL: OUT/inpaint) */
    int no_reproject; /* 1: masked pixels other frames see (by their depth) are inpainted in 2D
                         like the rest instead of filled from those frames */
} nrf_supervision;

typedef struct {
    double t_start; /* nrf_now() at command start: --time covers the whole command */
    const char *data_dir;
    const char *out_dir;
    int quiet;
    volatile int *stop;  /* set asynchronously (SIGINT) to stop early and save */
    double ckpt_seconds; /* checkpoint period in seconds (0: 300 s) */
    int64_t ckpt_steps;  /* > 0: checkpoint every this many steps instead */
    int resume;          /* append to metrics.jsonl instead of starting it */
    nrf_train_hook hook; /* NULL: none (training is the same either way) */
    void *hook_user;
    nrf_supervision sup; /* depth and inpainting supervision (zeroed: none) */
    /* results */
    int64_t steps_done;
    int64_t skipped_steps; /* steps left out by the numerical guard */
    double final_loss, final_psnr, rays_per_sec, train_seconds, grid_seconds;
    double inpaint_seconds; /* computing the inpaintings (left out of the time budget) */
    int frames_filtered;    /* frames whose masked region stopped supervising */
    double comm_seconds;    /* a job of several ranks: seconds waiting in collectives */
} nrf_train_job;

/* Draws training pixels uniformly over the pixels a mask keeps (all of them without masks). */
typedef struct {
    const nrf_dataset *ds;
    size_t *cum;    /* [n views]: draws before view k */
    uint32_t *kept; /* with a mask: the kept pixels' indices within their view, view by view */
    size_t n;       /* pixels to draw from */
} nrf_pixel_sampler;
/* Fails when every pixel is masked out. */
nrf_status nrf_pixel_sampler_init(nrf_pixel_sampler *ps, const nrf_dataset *ds);
void nrf_pixel_sampler_draw(const nrf_pixel_sampler *ps, nrf_rng *rng, int *k, int *x, int *y);
void nrf_pixel_sampler_free(nrf_pixel_sampler *ps);

/* Trains on ds (the train split); writes out_dir/model.nrf and out_dir/metrics.jsonl. */
nrf_status nrf_train_run(nrf_model *m, const nrf_dataset *ds, nrf_train_job *job);

/* One optimisation step on n rays with targets [n][3] and backgrounds [n][3]; returns the
 * fine (or coarse) MSE. Exposed for tests and benchmarks. */
double nrf_train_step(nrf_model *m, int n, const float *o, const float *d, const float *target,
                      const float *bg, uint64_t seed, double lr);
/* The same for a batch that carries per-ray training images (and pose gradients). */
double nrf_train_step_batch(nrf_model *m, const nrf_ray_batch *b, double lr);

#endif
