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
        fprintf(stderr, "nerfc: %s\n", nrf_last_error());
        return 2;
    }
    int rc = run(argc, argv);
    if (rc == 0) nrf_dist_finalize();
    return rc;
}

static int run(int argc, char **argv) {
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
        printf("nerfc 0.1.0 (%s kernels%s)\n", nrf_simd_name(nrf_cpu_simd()),
               nrf_dist_compiled() ? ", MPI" : "");
        return 0;
    }
    if (!strcmp(cmd, "train")) return nrf_cmd_train(argc - 2, argv + 2);
    if (!strcmp(cmd, "eval")) return nrf_cmd_eval(argc - 2, argv + 2);
    if (!strcmp(cmd, "render")) return nrf_cmd_render(argc - 2, argv + 2);
    if (!strcmp(cmd, "info")) return nrf_cmd_info(argc - 2, argv + 2);
    if (!strcmp(cmd, "demo")) return nrf_cmd_demo(argc - 2, argv + 2);
    if (!strcmp(cmd, "export")) return nrf_cmd_export(argc - 2, argv + 2);
    if (!strcmp(cmd, "process")) return nrf_cmd_process(argc - 2, argv + 2);
    if (!strcmp(cmd, "view")) return nrf_cmd_view(argc - 2, argv + 2);
    fprintf(stderr, "nerfc: unknown command '%s' (see nerfc --help)\n", cmd);
    return 2;
}
