/* A trained (or training) radiance field: configuration, fields, sampler and parameters.
 * Parameters, gradients and Adam moments sit in one allocation at matching offsets. This is
 * what a .nrf file holds (docs/format.md). */
#ifndef NRF_MODEL_MODEL_H
#define NRF_MODEL_MODEL_H

#include "field/field.h"
#include "render/hier.h"
#include "render/march.h"
#include "scene/dataset.h"

#include <stdint.h>

typedef struct {
    char arch[16];        /* "vanilla" */
    int64_t steps;        /* 0: unbounded (time only) */
    double time_budget;   /* seconds for the whole command, 0: none */
    int rays_per_batch;   /* 1024 */
    int n_coarse, n_fine; /* 64, 128 */
    double lr, lr_final;  /* 5e-4 -> 5e-5, exponential over the run */
    double lr_hold;       /* fraction of the run at the initial rate before the decay */
    double adam_b1, adam_b2, adam_eps;
    uint64_t seed;
    int threads; /* 0: OpenMP default */
    nrf_background background;
    int downscale;
    float near, far; /* <= 0: from the data */
    int chunk;       /* rays per forward/backward pass (memory vs speed) */
    int width, depth, freq_xyz, freq_dir;
    /* ngp */
    int levels, feat, log2_table, base_res, finest_res, hidden, grid_res;
    int target_samples;  /* samples per batch; rays per batch adapt to it */
    double weight_decay; /* L2 on MLP weights */
    int grid_interval;   /* occupancy-grid update period in steps */
    int contract;        /* 1: unbounded scene, contracted outside the aabb (scene/space.h) */
    double cone;         /* > 0: march steps grow as t * cone (unbounded scenes) */
    int no_compact;      /* 1: backward over every marched sample (for comparisons) */
    int ndc;             /* rays are mapped to NDC (forward-facing scenes), with: */
    double ndc_w, ndc_h, ndc_f; /* the training images' width, height and focal */
    /* how the training data was loaded (scene/load.h), reused by eval and render */
    char format[16], center[16];
    double scene_scale, aabb_scale;
    int bounded, holdout_every, ndc_opt; /* ndc_opt: --ndc 1, --no-ndc 0, default -1 */
} nrf_config;

void nrf_config_default(nrf_config *c, const char *arch);
/* Full config as a JSON object (caller frees). */
char *nrf_config_to_json(const nrf_config *c);
/* Reads a config written by nrf_config_to_json; unknown keys ignored, missing keys default. */
nrf_status nrf_config_from_json(nrf_config *c, const char *json);

/* Statistics of the training cameras, kept for orbits and default render sizes. */
typedef struct {
    int w, h;
    float focal, radius, elevation; /* mean camera distance from the origin and elevation (rad) */
} nrf_view_stats;

typedef struct {
    nrf_config cfg;
    nrf_field *coarse, *fine;
    size_t n_params, off_coarse, off_fine;
    float *params, *grads, *adam_m, *adam_v; /* grads/moments NULL when not training */
    float *block;                            /* the one allocation */
    nrf_hier hier;                           /* vanilla */
    nrf_march march;                         /* ngp */
    int is_ngp;
    size_t grid_params; /* ngp: parameters [0, grid_params) of the field are hash tables */
    int rays_next;      /* ngp: rays for the next batch */
    int last_samples;   /* ngp: samples in the last batch */
    int max_rays;
    float *ray_scratch; /* vanilla: [max_rays][6] colour gradients, [max_rays][3] backgrounds */
    uint64_t *ray_ids;  /* vanilla: [max_rays] */
    float near, far, aabb[6];
    nrf_view_stats views;
    int64_t step;
    double train_elapsed; /* training seconds before this process (resumed runs) */
    float *ray_map;       /* [2][max view rays][3] NDC copies of rendered rays, grown on demand */
    size_t ray_map_cap;
    char data_dir[1024]; /* dataset the model was trained on (for --resume) */
} nrf_model;

/* Builds the fields and sampler for cfg; with_optimizer allocates gradients and moments. */
nrf_status nrf_model_create(nrf_model *m, const nrf_config *cfg, float near, float far,
                            int max_rays, int with_optimizer);
/* The ngp architecture also needs the region its grids cover and the sample capacity. */
nrf_status nrf_model_create_ngp(nrf_model *m, const nrf_config *cfg, float near, float far,
                                const float aabb[6], int max_rays, int max_samples,
                                int with_optimizer);
void nrf_model_init_params(nrf_model *m, uint64_t seed);
void nrf_model_free(nrf_model *m);
nrf_status nrf_model_save(const nrf_model *m, const char *path);
/* Loads a model for inference (and with_optimizer for resuming). */
nrf_status nrf_model_load(nrf_model *m, const char *path, int max_rays, int with_optimizer);

/* Maximum rays one training batch may use. */
int nrf_model_max_batch_rays(const nrf_model *m);

/* Occupancy-grid maintenance between training steps (ngp; no-op for vanilla). */
nrf_status nrf_model_update_grid(nrf_model *m, int64_t step, uint64_t seed);

/* Maps rays in place to the space the field lives in (NDC for forward-facing models; a no-op
 * otherwise). Training and rendering both call it. */
void nrf_model_map_rays(const nrf_model *m, int n, float *o, float *d);

/* Inference: n rays (o, d unit [n][3]) on a constant background -> rgb [n][3], depth [n],
 * opacity [n] (either may be NULL). Processes max_rays at a time. */
nrf_status nrf_model_render(nrf_model *m, int n, const float *o, const float *d, const float bg[3],
                            float *rgb, float *depth, float *opacity);

#endif
