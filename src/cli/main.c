#include "cli/cli.h"
#include "core/fs.h"
#include "core/limits.h"

#include "core/cpu.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *usage =
    "nerfc: neural radiance fields on the CPU\n"
    "\n"
    "usage: nerfc <command> [options]   (nerfc <command> --help for its options)\n"
    "\n"
    "commands:\n"
    "  train   train a field on a dataset             nerfc train --data DIR --out RUN\n"
    "  eval    PSNR/SSIM of a model on a split          nerfc eval --model RUN/model.nrf --data "
    "DIR\n"
    "  render  render dataset views or an orbit        nerfc render --model FILE --orbit 60 --out "
    "DIR\n"
    "  export  mesh (marching cubes) or point cloud    nerfc export mesh --model FILE --out "
    "mesh.ply\n"
    "  info    describe a model file                   nerfc info RUN/model.nrf\n"
    "  demo    make a scene, train, evaluate, render   nerfc demo --out demo_out\n"
    "  process photos or a video to a posed dataset    nerfc process IMAGES --out DATASET\n";

int nrf_args_next(nrf_args *a, const char **opt) {
    if (a->i >= a->argc) return 0;
    *opt = a->argv[a->i++];
    return 1;
}

nrf_status nrf_args_value(nrf_args *a, const char *opt, const char **val) {
    if (a->i >= a->argc) return nrf_fail(NRF_ERR_ARG, "%s needs a value", opt);
    *val = a->argv[a->i++];
    return NRF_OK;
}

/* --data DIR, or the dataset's own file as instant-ngp takes it (DIR/transforms.json,
 * DIR/transforms_train.json, DIR/poses_bounds.npy): the folder is what the loaders want. */
nrf_status nrf_args_data(nrf_args *a, const char *opt, const char **val) {
    NRF_TRY(nrf_args_value(a, opt, val));
    static char dir[4096];
    const char *slash = strrchr(*val, '/');
    const char *base = slash ? slash + 1 : *val;
    static const char *names[] = {"transforms.json", "transforms_train.json", "transforms_val.json",
                                  "transforms_test.json", "poses_bounds.npy"};
    int known = 0;
    for (size_t i = 0; i < sizeof names / sizeof *names; i++) known |= !strcmp(base, names[i]);
    if (!known || !nrf_file_exists(*val)) return NRF_OK;
    if (!slash)
        snprintf(dir, sizeof dir, ".");
    else if ((size_t)(slash - *val) < sizeof dir)
        snprintf(dir, sizeof dir, "%.*s", slash == *val ? 1 : (int)(slash - *val), *val);
    else
        return nrf_fail(NRF_ERR_ARG, "%s: path too long", *val);
    *val = dir;
    return NRF_OK;
}

nrf_status nrf_args_int(nrf_args *a, const char *opt, long lo, long hi, long *v) {
    const char *s = NULL;
    NRF_TRY(nrf_args_value(a, opt, &s));
    char *end;
    errno = 0;
    long x = strtol(s, &end, 10);
    if (errno || end == s || *end || x < lo || x > hi)
        return nrf_fail(NRF_ERR_ARG, "%s: '%s' is not an integer in [%ld, %ld]", opt, s, lo, hi);
    *v = x;
    return NRF_OK;
}

nrf_status nrf_args_double(nrf_args *a, const char *opt, double lo, double hi, double *v) {
    const char *s = NULL;
    NRF_TRY(nrf_args_value(a, opt, &s));
    char *end;
    errno = 0;
    double x = strtod(s, &end);
    if (errno || end == s || *end || !isfinite(x) || x < lo || x > hi)
        return nrf_fail(NRF_ERR_ARG, "%s: '%s' is not a number in [%g, %g]", opt, s, lo, hi);
    *v = x;
    return NRF_OK;
}

int nrf_cli_scene_opt(nrf_args *a, const char *opt, nrf_config *cfg, nrf_status *s) {
    long v;
    double x;
    const char *str = NULL;
    if (!strcmp(opt, "--format")) {
        if ((*s = nrf_args_value(a, opt, &str)) == NRF_OK) {
            if (strcmp(str, "auto") && strcmp(str, "blender") && strcmp(str, "transforms") &&
                strcmp(str, "colmap") && strcmp(str, "llff"))
                *s = nrf_fail(NRF_ERR_ARG,
                              "--format: '%s' is not blender, transforms, colmap or llff", str);
            else
                snprintf(cfg->format, sizeof cfg->format, "%s", str);
        }
    } else if (!strcmp(opt, "--holdout-every")) {
        if ((*s = nrf_args_int(a, opt, 0, 1000000, &v)) == NRF_OK) cfg->holdout_every = (int)v;
    } else if (!strcmp(opt, "--center")) {
        if ((*s = nrf_args_value(a, opt, &str)) == NRF_OK) {
            if (strcmp(str, "auto") && strcmp(str, "focus") && strcmp(str, "poses") &&
                strcmp(str, "points") && strcmp(str, "none"))
                *s = nrf_fail(NRF_ERR_ARG, "--center: '%s' is not focus, poses, points or none",
                              str);
            else
                snprintf(cfg->center, sizeof cfg->center, "%s", str);
        }
    } else if (!strcmp(opt, "--scale")) {
        if ((*s = nrf_args_double(a, opt, 1e-6, 1e6, &x)) == NRF_OK) cfg->scene_scale = x;
    } else if (!strcmp(opt, "--aabb-scale")) {
        if ((*s = nrf_args_double(a, opt, 1e-3, 1e3, &x)) == NRF_OK) cfg->aabb_scale = x;
    } else if (!strcmp(opt, "--ndc") || !strcmp(opt, "--no-ndc")) {
        cfg->ndc_opt = !strcmp(opt, "--ndc");
        *s = NRF_OK;
    } else if (!strcmp(opt, "--bounded")) {
        cfg->bounded = 1;
        *s = NRF_OK;
    } else
        return 0;
    return 1;
}

void nrf_cli_load_opts(const nrf_config *cfg, nrf_load_opts *lo) {
    lo->format = cfg->format;
    lo->center = cfg->center;
    lo->scale = cfg->scene_scale;
    lo->aabb_scale = cfg->aabb_scale;
    lo->bounded = cfg->bounded;
    lo->holdout_every = cfg->holdout_every;
    lo->ndc = cfg->ndc_opt;
}

int nrf_cli_error(const char *cmd) {
    fprintf(stderr, "nerfc %s: %s\n", cmd, nrf_last_error());
    return 1;
}

int nrf_cli_unknown(const char *cmd, const char *opt) {
    fprintf(stderr, "nerfc %s: unknown option '%s' (see nerfc %s --help)\n", cmd, opt, cmd);
    return 2;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fputs(usage, stderr);
        return 2;
    }
    const char *cmd = argv[1];
    if (nrf_limits_from_env() != NRF_OK) {
        fprintf(stderr, "nerfc: %s\n", nrf_last_error());
        return 2;
    }
    if (!strcmp(cmd, "--help") || !strcmp(cmd, "-h") || !strcmp(cmd, "help")) {
        fputs(usage, stdout);
        return 0;
    }
    if (!strcmp(cmd, "--version")) {
        printf("nerfc 0.1.0 (%s kernels)\n", nrf_simd_name(nrf_cpu_simd()));
        return 0;
    }
    if (!strcmp(cmd, "train")) return nrf_cmd_train(argc - 2, argv + 2);
    if (!strcmp(cmd, "eval")) return nrf_cmd_eval(argc - 2, argv + 2);
    if (!strcmp(cmd, "render")) return nrf_cmd_render(argc - 2, argv + 2);
    if (!strcmp(cmd, "info")) return nrf_cmd_info(argc - 2, argv + 2);
    if (!strcmp(cmd, "demo")) return nrf_cmd_demo(argc - 2, argv + 2);
    if (!strcmp(cmd, "export")) return nrf_cmd_export(argc - 2, argv + 2);
    if (!strcmp(cmd, "process")) return nrf_cmd_process(argc - 2, argv + 2);
    fprintf(stderr, "nerfc: unknown command '%s' (see nerfc --help)\n", cmd);
    return 2;
}
