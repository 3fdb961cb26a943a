#include "cli/cli.h"

#include "core/fs.h"
#include "core/log.h"
#include "scene/load.h"
#include "view/view.h"

#include <omp.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

static const char *view_usage =
    "usage: nerfc view (--model FILE | --baked DIR) [--port 7007] [--host 127.0.0.1] [options]\n"
    "\n"
    "Serves the interactive viewer: open the printed address in a browser (orbit, pan, zoom\n"
    "and fly through the model, RGB, depth and opacity, the training cameras, camera paths\n"
    "for nerfc render --camera-path). Ctrl-C stops it. On a remote machine, forward the port:\n"
    "ssh -L 7007:127.0.0.1:7007 HOST, then open http://127.0.0.1:7007/ here.\n"
    "\n";

static volatile sig_atomic_t g_view_stop;

static void on_signal(int sig) {
    (void)sig;
    g_view_stop = 1;
}

/* The --port, --host and --max-res entries train --viewer shares with view. */
void nrf_viewer_opt_entries(nrf_opt out[NRF_VIEWER_NOPTS], nrf_viewer_opts *vo) {
    nrf_opt t[NRF_VIEWER_NOPTS] = {
        {"--port", NRF_OPT_INT, &vo->port, 1, 65535, .help = "viewer: TCP port (default 7007)"},
        {"--host", NRF_OPT_STRING, &vo->host, .meta = "ADDR",
         .help = "viewer: address to listen on (default 127.0.0.1, this machine only);\n"
                 "any other needs the random token printed in the address"},
        {"--max-res", NRF_OPT_INT, &vo->max_res, 16, NRF_VIEWER_MAX_SIDE, "PX",
         .help = "viewer: long side of refined frames (default 512, up to 1920)"},
        {"--target-fps", NRF_OPT_DOUBLE, &vo->target_fps, 1, 120, "F",
         .help = "viewer: frame rate aimed at while the camera moves (default 15)"},
    };
    memcpy(out, t, sizeof t);
}

int nrf_cmd_view(int argc, char **argv) {
    const char *model = NULL, *data = NULL, *baked = NULL;
    char bpath[4096];
    int threads = 0;
    nrf_viewer_opts vo;
    nrf_viewer_opts_default(&vo);
    nrf_opt opts[] = {
        {"--model", NRF_OPT_PATH, &model, .help = "model file (required, unless --baked)"},
        {"--baked", NRF_OPT_PATH, &baked,
         .help = "a baked asset (nerfc export baked) instead of --model: frames from\n"
                 "the baked CPU renderer (its WebGL page is the asset's index.html)"},
        {"--data", NRF_OPT_DATA, &data,
         .help = "dataset whose training cameras are drawn (default: the one the model\n"
                 "was trained on, when it is still there)"},
        {"--threads", NRF_OPT_INT, &threads, 1, 1024,
         .help = "OpenMP threads for rendering (default: all cores)"},
    };
    nrf_cmd cmd = NRF_CMD("view", view_usage, opts);
    nrf_opt vopts[NRF_VIEWER_NOPTS];
    nrf_viewer_opt_entries(vopts, &vo);
    cmd.extra = vopts;
    cmd.n_extra = NRF_VIEWER_NOPTS;
    cmd.extra_heading = "viewer options:";
    int prc = nrf_opts_parse(&cmd, argc, argv);
    if (prc >= 0) return prc;
    if (nrf_cli_model_or_baked("view", &model, baked, bpath, sizeof bpath)) return 2;
    if (!model) {
        fprintf(stderr, "nerfc view: needs --model FILE (or --baked DIR; see nerfc view --help)\n");
        return 2;
    }
    if (threads > 0) omp_set_num_threads(threads);
    vo.threads = threads;
    nrf_model m;
    if (nrf_model_load(&m, model, 256, 0) != NRF_OK) return nrf_cli_error("view");
    /* the training cameras, for the frustums: from --data, else the model's own dataset */
    nrf_dataset ds;
    memset(&ds, 0, sizeof ds);
    struct stat sb;
    const char *dir = data;
    if (!dir && m.data_dir[0] && stat(m.data_dir, &sb) == 0 && S_ISDIR(sb.st_mode))
        dir = m.data_dir;
    if (dir) {
        nrf_load_opts lo;
        nrf_cli_model_load_opts(&m, model, "train", 0, &lo);
        if (nrf_cli_load_dataset(&ds, dir, &lo) != NRF_OK) {
            if (data) {
                nrf_model_free(&m);
                return nrf_cli_error("view");
            }
            nrf_log("warning: training cameras not shown: %s", nrf_last_error());
            memset(&ds, 0, sizeof ds);
        }
    }
    nrf_viewer *v;
    char url[512];
    struct sigaction sa, old_int, old_term;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, &old_int);
    sigaction(SIGTERM, &sa, &old_term);
    nrf_status st = nrf_viewer_start(&v, &vo, &m, 0, ds.cams, ds.n, NULL, url, sizeof url);
    nrf_dataset_free(&ds);
    if (st != NRF_OK) {
        nrf_model_free(&m);
        return nrf_cli_error("view");
    }
    printf("%s\n", url);
    fflush(stdout);
    nrf_log("viewer: serving %s at %s (Ctrl-C stops)", model, url);
    while (!g_view_stop) {
        struct timespec ts = {0, 100 * 1000000L};
        nanosleep(&ts, NULL);
    }
    nrf_viewer_stop(v);
    sigaction(SIGINT, &old_int, NULL);
    sigaction(SIGTERM, &old_term, NULL);
    nrf_model_free(&m);
    return 0;
}
