/* nerfc subcommands. Each returns a process exit code; only this layer turns statuses into
 * exit codes and prints "nerfc: <message>" for errors. */
#ifndef NRF_CLI_CLI_H
#define NRF_CLI_CLI_H

#include "core/status.h"
#include "model/model.h"

/* Small option parser: --name VALUE or --flag. */
typedef struct {
    int argc;
    char **argv;
    int i;
    const char *cmd;
} nrf_args;

int nrf_args_next(nrf_args *a, const char **opt);
nrf_status nrf_args_value(nrf_args *a, const char *opt, const char **val);
/* --data: a dataset folder, or its transforms*.json / poses_bounds.npy (then its folder). */
nrf_status nrf_args_data(nrf_args *a, const char *opt, const char **val);
nrf_status nrf_args_int(nrf_args *a, const char *opt, long lo, long hi, long *v);
nrf_status nrf_args_double(nrf_args *a, const char *opt, double lo, double hi, double *v);
int nrf_cli_error(const char *cmd);
int nrf_cli_unknown(const char *cmd, const char *opt);

/* Scene options shared by train, eval and render (--format, --holdout-every, --center,
 * --scale, --aabb-scale, --bounded): returns 1 and sets *s when opt is one of them. */
int nrf_cli_scene_opt(nrf_args *a, const char *opt, nrf_config *cfg, nrf_status *s);
/* Load options from a config's scene fields. */
void nrf_cli_load_opts(const nrf_config *cfg, nrf_load_opts *lo);
#define NRF_SCENE_HELP                                                                             \
    "  --format F            blender|transforms|colmap|llff (default: detected)\n"                 \
    "  --holdout-every N     without a split in the data, every Nth view is a test view (8)\n"     \
    "  --center C            focus|poses|points|none: scene centre (default: sparse points if\n"   \
    "                        any, else the focus of the optical axes)\n"                           \
    "  --scale X             scene scale (default: cameras 2.7 units from the centre)\n"           \
    "  --bounded             no contraction outside [-1,1]^3 (real captures are unbounded)\n"      \
    "  --aabb-scale X        with --bounded: half-size of the box (default: the data's)\n"         \
    "  --ndc, --no-ndc       forward-facing (LLFF) captures: rays in NDC (default on for LLFF)\n"

int nrf_cmd_train(int argc, char **argv);
int nrf_cmd_eval(int argc, char **argv);
int nrf_cmd_render(int argc, char **argv);
int nrf_cmd_info(int argc, char **argv);
int nrf_cmd_demo(int argc, char **argv);
int nrf_cmd_export(int argc, char **argv);
int nrf_cmd_process(int argc, char **argv);

/* Shared by train and demo. */
typedef struct {
    const char *data, *out;
    nrf_config cfg;
    int quiet;
    double t_start;
    const char *resume; /* run folder to continue (its model.nrf and metrics.jsonl) */
    int out_given;
    double ckpt_seconds; /* --checkpoint-every N[s] */
    long ckpt_steps;     /* --checkpoint-every Nsteps */
} nrf_train_args;
int nrf_run_train(nrf_train_args *ta);
/* Shared by eval and demo: prints a report (or JSON) and returns the exit code. */
typedef struct {
    const char *model, *data, *split, *out;
    int downscale, limit, json;
    nrf_background bg;
    double psnr, ssim; /* results */
} nrf_eval_args;
int nrf_run_eval(nrf_eval_args *ea);

#endif
