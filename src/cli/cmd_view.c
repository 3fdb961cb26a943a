#include "cli/cli.h"

#include "core/fs.h"
#include "core/log.h"
#include "model/arch_baked.h"
#include "scene/load.h"
#include "view/view.h"

#include <omp.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

static const char *view_usage =
    "usage: nerfc view --model FILE [--baked DIR] [--port 7007] [--host 127.0.0.1] [options]\n"
    "       nerfc view --baked DIR [options]\n"
    "\n"
    "Serves the interactive viewer: open the printed address in a browser (orbit, pan, zoom\n"
    "and fly through the model, RGB, depth and opacity, the training cameras, camera paths\n"
    "for nerfc render --camera-path). Ctrl-C stops it. On a remote machine, forward the port:\n"
    "ssh -L 7007:127.0.0.1:7007 HOST, then open http://127.0.0.1:7007/ here.\n"
    "\n"
    "While the camera moves the page shows a baked copy of the model at full size, drawn by\n"
    "the browser (WebGL2) or, where it cannot, by nerfc's baked CPU renderer; when the camera\n"
    "stops, the model's own (neural) frame replaces it. The page says which it shows: neural,\n"
    "baked (GPU) or baked (server). The copy is baked in the background as nerfc export baked\n"
    "would (the training views cull and fit it when their folder is readable); until it is\n"
    "ready, or where the bake fails (one line says why), moving frames are neural\n"
    "at the resolution the machine allows. --baked DIR uses an export baked folder instead;\n"
    "alone, every frame comes from it.\n"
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
         .help = "viewer: frame rate aimed at while the camera moves, for the model's\n"
                 "own frames (default 15)"},
    };
    memcpy(out, t, sizeof t);
}

int nrf_cmd_view(int argc, char **argv) {
    const char *model = NULL, *data = NULL, *baked = NULL;
    char bpath[4096];
    int threads = 0, no_bake = 0;
    /* export baked's defaults, with a shorter fit */
    nrf_bake_opts bo;
    nrf_bake_opts_default(&bo);
    bo.fit_seconds = 60;
    nrf_viewer_opts vo;
    nrf_viewer_opts_default(&vo);
    nrf_opt opts[] = {
        {"--model", NRF_OPT_PATH, &model, .help = "model file (required, unless --baked)"},
        {"--baked", NRF_OPT_PATH, &baked, .meta = "DIR",
         .help = "a baked asset (nerfc export baked: DIR or DIR/baked.nrf) that moving\n"
                 "cameras are drawn from, instead of baking --model; alone, every\n"
                 "frame comes from it"},
        {"--no-bake", NRF_OPT_FLAG, &no_bake,
         .help = "no baked copy: every frame is the model's own"},
        {"--bake-res", NRF_OPT_INT, &bo.res, 8, NRF_BAKED_MAX_RES, .multiple = 8,
         .help = "lattice cells per side of the background bake (default as export\n"
                 "baked: 640 bounded, 400 unbounded; less bakes sooner and coarser)"},
        {"--bake-fit", NRF_OPT_DOUBLE, &bo.fit_seconds, 0, 86400, "SEC",
         .help = "seconds the background bake fits its colours to the training views\n"
                 "(default 60, as export baked; 0: none)"},
        {"--data", NRF_OPT_DATA, &data,
         .help = "dataset whose training cameras are drawn and that culls and fits the\n"
                 "bake (default: the one the model was trained on, when it is still there)"},
        {"--threads", NRF_OPT_INT, &threads, 1, 1024,
         .help = "OpenMP threads for rendering and baking (default: all cores)"},
    };
    nrf_cmd cmd = NRF_CMD("view", view_usage, opts);
    nrf_opt vopts[NRF_VIEWER_NOPTS];
    nrf_viewer_opt_entries(vopts, &vo);
    cmd.extra = vopts;
    cmd.n_extra = NRF_VIEWER_NOPTS;
    cmd.extra_heading = "viewer options:";
    int prc = nrf_opts_parse(&cmd, argc, argv);
    if (prc >= 0) return prc;
    if (baked) nrf_cli_baked_path(baked, bpath, sizeof bpath);
    if (baked && no_bake) {
        fprintf(stderr, "nerfc view: --baked and --no-bake: give one of them\n");
        return 2;
    }
    if (!model && baked) model = bpath; /* the asset alone: every frame from it */
    if (!model) {
        fprintf(stderr, "nerfc view: needs --model FILE (or --baked DIR; see nerfc view --help)\n");
        return 2;
    }
    if (threads > 0) omp_set_num_threads(threads);
    vo.threads = threads;
    nrf_model m;
    if (nrf_model_load(&m, model, 256, 0) != NRF_OK) return nrf_cli_error("view");
    int is_baked = nrf_baked_of(&m) != NULL;
    if (is_baked && baked && model != bpath) {
        nrf_model_free(&m);
        fprintf(stderr,
                "nerfc view: --model %s is a baked asset already: give it as --baked "
                "alone\n",
                model);
        return 2;
    }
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
    if (st == NRF_OK && (baked || is_baked)) { /* an asset given, or the model is one */
        st = nrf_viewer_use_baked(v, baked ? bpath : model);
        if (st != NRF_OK) nrf_viewer_stop(v);
    } else if (st == NRF_OK && !no_bake && !is_baked) {
        nrf_viewer_bake(v, model, &bo, &ds); /* the training views go with it */
    }
    nrf_dataset_free(&ds);
    if (st != NRF_OK) {
        sigaction(SIGINT, &old_int, NULL);
        sigaction(SIGTERM, &old_term, NULL);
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
