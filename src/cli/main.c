#include "cli/cli.h"
#include "core/limits.h"

#include "core/cpu.h"
#include "core/dist.h"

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
    "  process photos or a video to a posed dataset    nerfc process IMAGES --out DATASET\n"
    "  view    the interactive viewer in a browser     nerfc view --model FILE\n";

static int run(int argc, char **argv);

/* Under mpirun/srun every process joins the job first; a rank that fails just exits (the launcher
 * ends the others), one that succeeds leaves the job in step with the rest. */
int main(int argc, char **argv) {
    if (nrf_dist_init(&argc, &argv) != NRF_OK) {
        if (!nrf_dist_quiet()) fprintf(stderr, "nerfc: %s\n", nrf_last_error());
        return 2;
    }
    int rc = run(argc, argv);
    if (rc == 0) nrf_dist_finalize();
    return rc;
}

/* The commands; `parallel`: its work is shared by the ranks of a job (core/dist.h). The others
 * refuse a job of several ranks before doing anything. */
static const struct {
    const char *name;
    int (*fn)(int argc, char **argv);
    int parallel;
} commands[] = {
    {"train", nrf_cmd_train, 1},     {"eval", nrf_cmd_eval, 1}, {"render", nrf_cmd_render, 1},
    {"info", nrf_cmd_info, 0},       {"demo", nrf_cmd_demo, 0}, {"export", nrf_cmd_export, 0},
    {"process", nrf_cmd_process, 0}, {"view", nrf_cmd_view, 0},
};

static int run(int argc, char **argv) {
    /* what main itself prints, rank 0 prints for the job */
    int speak = nrf_dist_rank() == 0;
    if (argc < 2) {
        if (speak) fputs(usage, stderr);
        return 2;
    }
    const char *cmd = argv[1];
    if (nrf_limits_from_env() != NRF_OK) {
        if (speak) fprintf(stderr, "nerfc: %s\n", nrf_last_error());
        return 2;
    }
    if (!strcmp(cmd, "--help") || !strcmp(cmd, "-h") || !strcmp(cmd, "help")) {
        if (speak) fputs(usage, stdout);
        return 0;
    }
    if (!strcmp(cmd, "--version")) {
        if (speak)
            printf("nerfc 0.1.0 (%s kernels%s)\n", nrf_simd_name(nrf_cpu_simd()),
                   nrf_dist_compiled() ? ", MPI" : "");
        return 0;
    }
    for (size_t i = 0; i < sizeof commands / sizeof *commands; i++) {
        if (strcmp(cmd, commands[i].name)) continue;
        int n = nrf_dist_size();
        if (!commands[i].parallel && n > 1) {
            if (speak) {
                fprintf(stderr,
                        "nerfc %s: runs on one process, and this job has %d ranks (only train, "
                        "eval and render share their work): start it without mpirun/srun\n",
                        cmd, n);
                fflush(stderr);
            }
            nrf_dist_finalize(); /* every rank leaves once rank 0 has said it */
            return 2;
        }
        return commands[i].fn(argc - 2, argv + 2);
    }
    if (speak) fprintf(stderr, "nerfc: unknown command '%s' (see nerfc --help)\n", cmd);
    return 2;
}
