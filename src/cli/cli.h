/* nerfc subcommands. Each returns a process exit code; only this layer turns statuses into
 * exit codes and prints "nerfc: <message>" for errors. Options are parsed by cli/opts.h. */
#ifndef NRF_CLI_CLI_H
#define NRF_CLI_CLI_H

#include "cli/opts.h"
#include "core/status.h"
#include "export/mesh.h"
#include "model/model.h"
#include "scene/dataset.h"
#include "train/train.h"
#include "view/view.h"

int nrf_cmd_train(int argc, char **argv);
int nrf_cmd_eval(int argc, char **argv);
int nrf_cmd_render(int argc, char **argv);
int nrf_cmd_info(int argc, char **argv);
int nrf_cmd_demo(int argc, char **argv);
int nrf_cmd_export(int argc, char **argv);
int nrf_cmd_process(int argc, char **argv);
int nrf_cmd_view(int argc, char **argv);

/* The viewer options view and train --viewer share (cli/cmd_view.c). */
#define NRF_VIEWER_NOPTS 4
void nrf_viewer_opt_entries(nrf_opt out[NRF_VIEWER_NOPTS], nrf_viewer_opts *vo);

/* Shared by train and demo. */
typedef struct {
    const char *data, *out;
    nrf_config cfg;
    int quiet;
    double t_start;
    const char *resume; /* run folder to continue (its model.nrf and metrics.jsonl) */
    int out_given;
    int force;           /* replace an existing OUT/model.nrf */
    double ckpt_seconds; /* --checkpoint-every N[s] */
    long ckpt_steps;     /* --checkpoint-every Nsteps */
    /* train's parsed options (NULL from demo): on --resume, those given must agree with the
     * checkpoint */
    const nrf_cmd *opts;
    const nrf_scene_args *scene;
    int viewer;            /* serve the viewer while training */
    nrf_viewer_opts vopts; /* its options */
    nrf_supervision sup;   /* depth and inpainting supervision (train/removal.h) */
    /* results (for demo) */
    double train_seconds, inpaint_seconds;
    int64_t steps_done;
    int frames_filtered;
} nrf_train_args;
int nrf_run_train(nrf_train_args *ta);
/* Shared by eval and demo: prints a report (or JSON) and returns the exit code. */
typedef struct {
    const char *model, *data, *split, *out;
    int downscale, limit, json;
    int appearance_fit; /* NeRF-W protocol: fit codes on the left halves, score the right */
    nrf_background bg;
    const nrf_scene_args *scene; /* given scene options, checked against the model's (or NULL) */
    double psnr, ssim;           /* results */
    int mask_region; /* score inside each view's mask (where the object was) and outside it */
    /* results of the mask region (NAN: not measured) and of depth (where the data has it) */
    double psnr_in, ssim_in, psnr_out, ssim_out, mask_frac;
    double depth_l1, depth_l2, depth_l1_in, depth_l2_in;
} nrf_eval_args;
/* Fails (message set, naming the model) when a given scene option contradicts the model's. */
nrf_status nrf_cli_check_scene(const nrf_scene_args *sc, const nrf_model *m, const char *path);
int nrf_run_eval(nrf_eval_args *ea);
/* nrf_dataset_load, with --split all for every format (a Blender dataset's split files are
 * joined: train, val, test, those present). */
nrf_status nrf_cli_load_dataset(nrf_dataset *ds, const char *dir, const nrf_load_opts *lo);
/* The file name of view k in --out folders (render and eval): NNNN.png. */
#define NRF_VIEW_PNG "%04d.png"

/* The scene frame (cli/frame_opts.c): lo->frame = the model's stored frame (a warning when the
 * model has none); a mesh or point cloud from the model frame into input coordinates; an
 * input-coordinates box to the model frame (the box around its image). --frame is a choice
 * option, NRF_FRAMES. */
#define NRF_FRAMES "input|model"
void nrf_cli_use_frame(const nrf_model *m, const char *model_path, nrf_load_opts *lo);
/* The loading options that show a dataset as model m (file model_path) saw it in training: the
 * split, downscale (> 0; else the model's), the model's near and far, its stored scene options
 * and its frame (nrf_cli_use_frame). */
void nrf_cli_model_load_opts(const nrf_model *m, const char *model_path, const char *split,
                             int downscale, nrf_load_opts *lo);
void nrf_cli_mesh_to_input(const nrf_model *m, nrf_mesh *mesh);
void nrf_cli_box_to_model(const nrf_model *m, float bb[6]);
/* --baked X (render, eval, view): X, or X/baked.nrf when X is the folder export baked wrote;
 * the path is written to buf. */
const char *nrf_cli_baked_path(const char *arg, char *buf, size_t cap);
/* With --baked given: *model becomes its path (0), or both were given (an error line, 2). */
int nrf_cli_model_or_baked(const char *cmd, const char **model, const char *baked, char *buf,
                           size_t cap);

#endif
