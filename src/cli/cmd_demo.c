#include "cli/cli.h"

#include "core/fs.h"
#include "core/log.h"
#include "scene/synth.h"

#include <string.h>

static const char *demo_usage =
    "usage: nerfc demo [--out DIR] [--time SEC] [--field ngp|vanilla]\n"
    "\n"
    "Ray-traces the built-in scene into a Blender-format dataset (OUT/data), trains a field on\n"
    "its training views (OUT/run), prints PSNR/SSIM on the held-out test views and writes the\n"
    "test renders (OUT/renders) and an orbit (OUT/orbit). Needs nothing from outside. A demo\n"
    "replaces what an earlier demo wrote in OUT.\n"
    "\n";

int nrf_cmd_demo(int argc, char **argv) {
    double t_start = nrf_now();
    const char *out = "demo_out";
    double budget = 120;
    char arch[16] = "ngp";
    int threads = 0;
    nrf_opt opts[] = {
        {"--out", NRF_OPT_PATH, &out, .meta = "DIR", .help = "output folder (default demo_out)"},
        {"--time", NRF_OPT_DOUBLE, &budget, 5, 1e6, "SEC",
         .help = "training budget in seconds (default 120)"},
        {"--field", NRF_OPT_CHOICE, arch, .cap = sizeof arch, .meta = "ngp|vanilla",
         .choices = nrf_cli_field_choices(), .help = "field architecture (default ngp)"},
        {"--threads", NRF_OPT_INT, &threads, 1, 1024, .help = "OpenMP threads"},
        {"--model", NRF_OPT_RENAMED,
         .help = "the field architecture is now --field ngp|vanilla (--model names a model "
                 "file)"},
    };
    nrf_cmd cmd = NRF_CMD("demo", demo_usage, opts);
    int prc = nrf_opts_parse(&cmd, argc, argv);
    if (prc >= 0) return prc;
    char data[4200], run[4200], model[4300], renders[4200];
    if (nrf_path_join(data, sizeof data, out, "data") != NRF_OK ||
        nrf_path_join(run, sizeof run, out, "run") != NRF_OK ||
        nrf_path_join(renders, sizeof renders, out, "renders") != NRF_OK)
        return nrf_cli_error("demo");
    snprintf(model, sizeof model, "%s/model.nrf", run);

    nrf_synth_opts so;
    nrf_synth_opts_default(&so);
    const nrf_model_ops *ops = nrf_model_arch(arch);
    so.width = so.height = ops->demo_side;
    nrf_log("demo: ray-tracing the built-in scene (%d train / %d test views, %dx%d) into %s",
            so.n_train, so.n_test, so.width, so.height, data);
    if (nrf_mkdirs(data) != NRF_OK || nrf_synth_write(data, &so) != NRF_OK)
        return nrf_cli_error("demo");

    nrf_train_args ta;
    memset(&ta, 0, sizeof ta);
    ta.data = data;
    ta.out = run;
    ta.t_start = nrf_now();
    nrf_config_default(&ta.cfg, arch);
    ops->demo_config(&ta.cfg);
    ta.cfg.time_budget = budget;
    ta.cfg.threads = threads;
    ta.force = 1; /* the demo's own folder: a new demo replaces the last one */
    nrf_log("demo: training the %s field for %.0f s", arch, budget);
    int rc = nrf_run_train(&ta);
    if (rc != 0) return rc;

    char orbit[4200];
    if (nrf_path_join(orbit, sizeof orbit, out, "orbit") != NRF_OK) return nrf_cli_error("demo");
    nrf_eval_args ea;
    memset(&ea, 0, sizeof ea);
    ea.model = model;
    ea.data = data;
    ea.split = "test";
    ea.downscale = 1;
    ea.out = renders;
    ea.bg = NRF_BG_WHITE;
    rc = nrf_run_eval(&ea);
    if (rc != 0) return rc;
    char n_orbit[] = "24", o_model[] = "--model", o_orbit[] = "--orbit", o_out[] = "--out";
    char *rargv[] = {o_model, model, o_orbit, n_orbit, o_out, orbit};
    rc = nrf_cmd_render(6, rargv);
    if (rc != 0) return rc;
    printf("demo: held-out test views: PSNR %.2f dB, SSIM %.4f (renders in %s, orbit in %s, %.0f s "
           "total)\n",
           ea.psnr, ea.ssim, renders, orbit, nrf_now() - t_start);
    return 0;
}
