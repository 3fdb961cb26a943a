/* A trained (or training) radiance field: configuration, fields, sampler and parameters.
 * Parameters, gradients and Adam moments sit in one allocation at matching offsets. This is
 * what a .nrf file holds (docs/format.md). */
#ifndef NRF_MODEL_MODEL_H
#define NRF_MODEL_MODEL_H

#include "field/appearance.h"
#include "field/field.h"
#include "scene/dataset.h"

#include <stdint.h>

typedef struct {
    char arch[16];        /* architecture: a name of the registry (model/registry.c) */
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
    int grid_update_div; /* an update evaluates cells/div random cells and as many occupied
                            ones (instant-ngp's 4) */
    int march_div;       /* the march's base step is sqrt(3)/march_div of the box's largest
                            side (instant-ngp's 1024) */
    double grid_decay;   /* each occupancy update keeps max(decay * density, new) (0.95) */
    int contract;        /* 1: unbounded scene, contracted outside the aabb (scene/space.h) */
    double cone;         /* > 0: march steps grow as t * cone (unbounded scenes) */
    int no_compact;      /* 1: backward over every marched sample (for comparisons) */
    /* proposal sampling (nerfacto) */
    int prop_levels;            /* proposal networks, 1 or 2 */
    int prop_samples[2];        /* intervals per ray at each proposal level (256, 96) */
    int nerf_samples;           /* field samples per ray (48) */
    int prop_hash_levels;       /* hash levels of a proposal network (5) */
    int prop_log2_table;        /* its table size, log2 (17) */
    int prop_res[2];            /* finest resolution of each proposal network (128, 256) */
    int prop_hidden;            /* its hidden width (16) */
    double distortion;          /* distortion loss weight */
    double occlusion;           /* occlusion regulariser weight (FreeNeRF): the rendering weight
                                   of training samples nearer their camera than occlusion_range */
    double occlusion_range;     /* in model units (0: none) */
    double sparse_depth;        /* weight of the depth loss on rays through the sparse points each
                                   training view sees (nrf_dataset.kp; 0: off): an eighth of every
                                   batch is such rays */
    double error_map;           /* share of each batch's pixels drawn in proportion to an error
                                   map of the training images (train/errmap.h; 0: uniform) */
    double interlevel;          /* interlevel loss weight (1) */
    int anneal_steps;           /* steps over which proposal weights anneal from flat (1000) */
    int appearance;             /* floats per per-image appearance code (0: none; at most 64) */
    int bakeable;               /* 1: the bake-friendly colour head (nrf_ngp_shape.bakeable) */
    int ndc;                    /* rays are mapped to NDC (forward-facing scenes), with: */
    double ndc_w, ndc_h, ndc_f; /* the training images' width, height and focal */
    /* how the training data was loaded (scene/load.h), reused by eval and render */
    char format[16], center[16];
    double scene_scale, aabb_scale;
    int bounded, holdout_every, ndc_opt; /* ndc_opt: --ndc 1, --no-ndc 0, default -1 */
    /* camera refinement (train/cameras.h): per-image SO3xR3 pose corrections */
    int optimize_cameras;
    double camera_lr;   /* their initial learning rate (6e-4), decaying with the field's */
    int camera_warmup;  /* steps of linear warm-up of that rate from 0 */
    double camera_barf; /* > 0: coarse-to-fine over the hash levels during this fraction of the
                           run (BARF); 0: off */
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

/* Where a model lives and how much one pass may hold. */
typedef struct {
    float near, far; /* ray range */
    float aabb[6];   /* region the field covers (min xyz, max xyz) */
    int max_rays;    /* rays per forward/backward pass; 0: the field's default */
    int max_samples; /* samples per training batch; 0: the field's default */
    int n_images;    /* training images (per-image codes and corrections); 0: none */
} nrf_model_geom;
#define NRF_MAX_IMAGES (1 << 20)

/* One training batch of rays. */
typedef struct {
    int n;
    const float *o, *d;  /* [n][3], d unit, in the field's space */
    const float *target; /* [n][3] */
    const float *bg;     /* [n][3] background behind each ray */
    const int *cam;      /* [n] training image of each ray, or NULL (unknown: the mean code) */
    float *d_o, *d_d;    /* NULL, or [n][3]: dL/d origin and dL/d direction are written */
    uint64_t seed;
    /* optional supervision (render/loss.h nrf_ray_loss); zero/NULL: plain colour MSE */
    const float *depth;     /* [n] target expected ray distance (model units), 0: none */
    double w_depth;         /* weight of the depth loss (architectures with depth_loss) */
    const float *weight;    /* [n] weight of each ray's colour and depth loss (NULL: 1) */
    const uint8_t *diffuse; /* [n] 1: the ray's colour loss is on the view-independent colour
                               (architectures with a diffuse head; else on the colour) */
    float *err;             /* NULL, or [n]: each ray's squared colour error is written */
    /* A rank's share of a batch split over a job (core/dist.h nrf_dist_split): the whole batch's
     * rays and the index of this share's first ray in it (n_all 0: the batch is all here). */
    uint64_t ray0;
    int n_all;
} nrf_ray_batch;

/* A range of parameters with its own optimiser setting. */
typedef struct {
    size_t offset, count;
    double weight_decay;
} nrf_param_group;
#define NRF_MAX_PARAM_GROUPS 8

#define NRF_MAX_STAGES 12

/* What the last training batch cost. */
typedef struct {
    int samples;     /* samples evaluated by the field */
    int live;        /* of those, before their ray's transmittance floor */
    double occupied; /* occupied fraction of the sampler's acceleration structure (1: none) */
    /* seconds spent in each stage of training so far (0 stages: not measured) */
    int n_stages;
    const char *stage_names[NRF_MAX_STAGES];
    double stage_seconds[NRF_MAX_STAGES];
} nrf_model_stats;

/* What a loaded capture is, for an architecture's defaults (nrf_model_ops.capture_defaults). */
typedef struct {
    int unbounded;        /* a real capture: contracted space beyond the inner box */
    int ndc;              /* a forward-facing capture: rays in NDC */
    int n_views;          /* training views */
    size_t sparse_points; /* sparse points seen by the training views (their tracks; 0: none) */
} nrf_capture_info;

/* 1 when the user set the option `flag` (e.g. "--grid-res") on the command line. */
typedef int (*nrf_given_fn)(const void *ctx, const char *flag);

typedef struct nrf_model nrf_model;
typedef struct nrf_mf nrf_mf;
typedef struct nrf_mf_writer nrf_mf_writer;

/* An architecture: a field (or fields) with its sampler. model.c and train.c reach every
 * architecture through this table only; a new one is a file of its own (model/arch_*.c) and a
 * line in model/registry.c. */
typedef struct {
    const char *name;    /* config "arch" and `train --field` */
    const char *summary; /* one line for --help */
    /* Sets the defaults of this architecture over the common ones. */
    void (*config_default)(nrf_config *c);
    /* Checks the shape in c (a model file's, or the command line's) before anything is
     * allocated; training: also the sizes only training needs. */
    nrf_status (*check_config)(const nrf_config *c, int training);
    /* Checks that the file's tensors have the sizes the shape in c needs. */
    nrf_status (*check_file)(const nrf_mf *r, const nrf_config *c);
    /* Builds fields, sampler and scratch for m->cfg; sets m->n_params and m->impl. Parameters
     * are allocated afterwards by the caller. */
    nrf_status (*create)(nrf_model *m, const nrf_model_geom *g);
    void (*destroy)(nrf_model *m);
    void (*init_params)(nrf_model *m, nrf_rng *rng);
    /* Fills g with the parameter ranges and their settings; returns how many. */
    int (*param_groups)(const nrf_model *m, nrf_param_group *g);
    /* Rays in the next training batch, and the most any batch may have. */
    int (*batch_rays)(const nrf_model *m);
    int (*max_batch_rays)(const nrf_model *m);
    /* State maintenance before step `step` (occupancy grids); NULL: none. */
    nrf_status (*update)(nrf_model *m, int64_t step, uint64_t seed);
    /* One batch: forward, loss and backward; adds dL/dparams to m->grads (zeroed by the
     * caller). Returns the MSE of the batch (NaN when not finite: nothing is added then). */
    double (*train_batch)(nrf_model *m, const nrf_ray_batch *b);
    /* After a step that reached the parameters (batch-size adaptation): n rays and the field
     * samples they took, over the whole batch (every rank); NULL: none. */
    void (*after_step)(nrf_model *m, int n, int samples);
    void (*stats)(const nrf_model *m, nrf_model_stats *s);
    /* Inference over up to any n rays in the field's space. */
    nrf_status (*render)(nrf_model *m, int n, const float *o, const float *d, const float bg[3],
                         float *rgb, float *depth, float *opacity);
    /* The field that carries the geometry, and its parameters. */
    nrf_field *(*geometry)(const nrf_model *m, const float **params);
    /* Its tensors and state into a model file, and back (sizes already checked). */
    nrf_status (*save)(const nrf_model *m, nrf_mf_writer *w);
    nrf_status (*load)(nrf_model *m, const nrf_mf *r);
    /* Copies the sampler state of src (same shape) into dst (checkpoint rollback). */
    void (*copy_state)(nrf_model *dst, const nrf_model *src);
    /* Its shape and sampling in a few words, for the log. */
    void (*describe)(const nrf_model *m, char *buf, size_t cap);
    /* The demo's settings for its small built-in scene (views demo_side pixels square). */
    void (*demo_config)(nrf_config *c);
    int demo_side;
    double default_seconds; /* training budget without --steps or --time */
    int query_batch;        /* points per field call for density and colour queries */
    int preview_side;       /* side of the small views export renders to calibrate (cost per ray) */
    int log_density;        /* density is exp of the network output: iso-surfaces in log space */
    int depth_loss;         /* train_batch applies nrf_ray_batch's depth supervision */
    /* Per-image appearance (field/appearance.h); NULL where the architecture has none (then
     * cfg.appearance must be 0). appearance: the model's code table, or NULL when it was made
     * without codes. code_batch: the parameters frozen, one batch rendered with the render code
     * (b->cam is not used); adds dMSE/d(render code) to the table's d_code and returns the
     * batch's MSE (the fit of eval --appearance-fit). */
    nrf_appearance *(*appearance)(const nrf_model *m);
    double (*code_batch)(nrf_model *m, const nrf_ray_batch *b);
    /* The occupancy grid the sampler marches through (render/occgrid.h: rendering never
     * samples its empty cells), or NULL where the architecture has none (NULL op: none). */
    const struct nrf_occgrid *(*occupancy)(const nrf_model *m);
    /* Marks the space that no camera of cams[n] (the training views, model frame) sees as empty
     * for the sampler, in training and rendering; returns the fraction of its cells left seen
     * (1: nothing marked). NULL: the architecture samples everywhere. */
    double (*limit_to_views)(nrf_model *m, const nrf_camera *cams, int n);
    /* The architecture's settings for a real capture (unbounded or NDC, cap) over c, chosen by
     * measurement (BENCHMARKS.md), leaving alone every option given(ctx, flag) says the user set;
     * writes what it chose, in a few words, to note (cap bytes; "" when nothing). NULL: none. */
    void (*capture_defaults)(nrf_config *c, const nrf_capture_info *cap, nrf_given_fn given,
                             const void *ctx, char *note, size_t cap_note);
    int refines_cameras;   /* 1: camera refinement (cfg.optimize_cameras) is supported */
    int max_sample_stages; /* `train --samples`: the most numbers it takes (0: not used) */
} nrf_model_ops;

/* For architectures: NRF_OK when the file's tensor `name` holds exactly `want` values. */
nrf_status nrf_model_expect_tensor(const nrf_mf *r, const char *name, size_t want);

/* The registered architectures (model/registry.c); NULL for an unknown name. nrf_model_arch also
 * finds the load-only ones (made by export: "baked"), which count/at do not list. */
const nrf_model_ops *nrf_model_arch(const char *name);
int nrf_model_arch_count(void);
const nrf_model_ops *nrf_model_arch_at(int i);

struct nrf_model {
    nrf_config cfg;
    const nrf_model_ops *ops;
    void *impl; /* the architecture's own state */
    size_t n_params;
    int n_images; /* training images the model keeps per-image state for (0: none) */
    float *params, *grads, *adam_m, *adam_v; /* grads/moments NULL when not training */
    float *block;                            /* the one allocation */
    int training;                            /* created with the optimiser */
    int rays_next;                           /* rays for the next training batch */
    float near, far, aabb[6];
    nrf_view_stats views;
    int64_t step;
    double train_elapsed; /* training seconds before this process (resumed runs) */
    float *ray_map;       /* [2][max view rays][3] NDC copies of rendered rays, grown on demand */
    size_t ray_map_cap;
    char data_dir[1024]; /* dataset the model was trained on (for --resume) */
    float frame[12];     /* the scene frame: input -> model similarity (scene/frame.h) */
    int has_frame;       /* 0: a model written before frames were stored (frame = identity) */
    /* n_params is all parameters: the architecture's [0, n_field_params), then per-image ones:
     * camera corrections [n_images][6] at params + cam_off (cfg.optimize_cameras; else
     * cam_off == n_params) */
    size_t n_field_params, cam_off;
    nrf_camera *train_cams; /* [n_images] training cameras (model frame) before any correction,
                               or NULL (not recorded: files written before them) */
    double level_window;    /* coarse-to-fine over the hash levels (camera refinement, BARF):
                               the trainer's alpha, 0: off (see nrf_ngp_set_level_window) */
};

/* Records the n training cameras (model frame, uncorrected) in the model, for export cameras
 * and camera refinement; n must equal m->n_images. */
nrf_status nrf_model_set_train_cams(nrf_model *m, const nrf_camera *cams, int n);

/* Builds the architecture cfg->arch for the region g; with_optimizer allocates gradients and
 * moments. */
nrf_status nrf_model_create(nrf_model *m, const nrf_config *cfg, const nrf_model_geom *g,
                            int with_optimizer);
/* g for a ray range and box (NULL: all zero) with pass sizes (0: the field's defaults). */
nrf_model_geom nrf_model_geom_make(float near, float far, const float *aabb, int max_rays,
                                   int max_samples);
/* nrf_model_create(m, cfg, NRF_GEOM(near, far, aabb, max_rays, max_samples), ...) */
#define NRF_GEOM(near, far, aabb, max_rays, max_samples)                                           \
    (&(nrf_model_geom[1]){nrf_model_geom_make(near, far, aabb, max_rays, max_samples)}[0])
void nrf_model_init_params(nrf_model *m, uint64_t seed);
void nrf_model_free(nrf_model *m);
nrf_status nrf_model_save(const nrf_model *m, const char *path);
/* Loads a model for inference (and with_optimizer for resuming). max_rays: rays per pass
 * (0: the field's default). */
nrf_status nrf_model_load(nrf_model *m, const char *path, int max_rays, int with_optimizer);

/* nrf_model_ops.limit_to_views (1 where the architecture has none). */
double nrf_model_limit_to_views(nrf_model *m, const nrf_camera *cams, int n);

/* Rays in the next training batch, and the most a batch may have. */
int nrf_model_batch_rays(const nrf_model *m);
int nrf_model_max_batch_rays(const nrf_model *m);
void nrf_model_stats_get(const nrf_model *m, nrf_model_stats *s);

/* Sampler-state maintenance between training steps (occupancy grids; a no-op for fields
 * without). */
nrf_status nrf_model_update(nrf_model *m, int64_t step, uint64_t seed);

/* Maps rays in place to the space the field lives in (NDC for forward-facing models; a no-op
 * otherwise). Training and rendering both call it. */
void nrf_model_map_rays(const nrf_model *m, int n, float *o, float *d);

/* Inference: n rays (o, d unit [n][3]) on a constant background -> rgb [n][3], depth [n],
 * opacity [n] (either may be NULL). */
nrf_status nrf_model_render(nrf_model *m, int n, const float *o, const float *d, const float bg[3],
                            float *rgb, float *depth, float *opacity);

/* The model's appearance codes (NULL: none). */
nrf_appearance *nrf_model_appearance(const nrf_model *m);

/* The field that carries a model's geometry (ngp: its one field; vanilla: the fine field when
 * there is one) and its parameters. */
nrf_field *nrf_model_geometry_field(const nrf_model *m, const float **params);
/* Density sigma [n] at points xyz [n][3] of the model's space, any n (batches of up to
 * `batch`; 0: the architecture's query_batch). Non-finite or negative outputs read as 0. */
nrf_status nrf_model_density(const nrf_model *m, int n, const float *xyz, float *sigma, int batch);
/* The bake-friendly head's view-independent outputs (cfg.bakeable; field/field.h): sigma [n],
 * diffuse [n][3] and feat [n][NRF_BAKE_FEAT] at xyz [n][3] (sigma or feat may be NULL).
 * NRF_ERR_ARG for a model without the head. */
nrf_status nrf_model_diffuse(const nrf_model *m, int n, const float *xyz, float *sigma,
                             float *diffuse, float *feat, int batch);
/* The sampler's occupancy grid (nrf_model_ops.occupancy), or NULL. */
const struct nrf_occgrid *nrf_model_occupancy(const nrf_model *m);
/* Colour rgb [n][3] at xyz [n][3] seen along unit directions dir [n][3] (with the render code
 * of a model with appearance codes). */
nrf_status nrf_model_color(const nrf_model *m, int n, const float *xyz, const float *dir,
                           float *rgb, int batch);

/* The per-ray losses of a training batch b given its rendered colours rgb [n][3], its composited
 * view-independent colours dif [n][3] (NULL: the field has none) and expected ray distances
 * depth [n] (NULL: no depth loss):
 *   L = 1/(3n) sum_i w_i |rgb_i - target_i|^2 + w_depth / n sum_{i: depth*_i > 0} w_i
 *       (depth_i - depth*_i)^2,   w_i = b->weight[i] (1 without weights).
 * where a ray with b->diffuse[i] (and dif given) is scored on dif instead of rgb. Writes dL/drgb
 * into g_rgb [n][3] (which may alias rgb), dL/ddif into g_dif [n][3] (with dif; 0 for the other
 * rays) and, when g_depth is not NULL, dL/ddepth into g_depth [n] (0 for rays without depth);
 * b->err gets each ray's squared colour error (on what it is scored on). Returns the
 * unweighted MSE of what the rays are scored on (NaN when a value is not finite). */
double nrf_ray_loss(const nrf_ray_batch *b, const float *rgb, const float *dif, const float *depth,
                    float *g_rgb, float *g_dif, float *g_depth);

#endif
