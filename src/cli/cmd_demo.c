#include "cli/cli.h"

#include "core/fs.h"
#include "core/log.h"
#include "scene/synth.h"

#include <string.h>

static const char *demo_help =
    "usage: nerfc demo [--out DIR] [--time SEC]\n"
    "\n"
    "Ray-traces the built-in scene into a Blender-format dataset (OUT/data), trains a field on\n"
    "its training views (OUT/run), prints PSNR/SSIM on the held-out test views and writes the\n"
    "test renders (OUT/renders) and an orbit (OUT/orbit). Needs nothing from outside.\n"
    "\n"
    "  --out DIR       output folder (default demo_out)\n"
    "  --time SEC      training budget in seconds (default 120)\n"
    "  --model M       ngp (default) or vanilla\n"
    "  --threads N     OpenMP threads\n";

int nrf_cmd_demo(int argc, char **argv) {
    double t_start = nrf_now();
    const char *out = "demo_out";
    double budget = 120;
    const char *arch = "ngp";
    long threads = 0;
    nrf_args a = {argc, argv, 0, "demo"};
    const char *opt;
    nrf_status s = NRF_OK;
    while (s == NRF_OK && nrf_args_next(&a, &opt)) {
        if (!strcmp(opt, "--help") || !strcmp(opt, "-h")) {
            fputs(demo_help, stdout);
            return 0;
        } else if (!strcmp(opt, "--out"))
            s = nrf_args_value(&a, opt, &out);
        else if (!strcmp(opt, "--time"))
            s = nrf_args_double(&a, opt, 5, 1e6, &budget);
        else if (!strcmp(opt, "--threads"))
            s = nrf_args_int(&a, opt, 1, 1024, &threads);
        else
            return nrf_cli_unknown("demo", opt);
    }
    if (s != NRF_OK) return nrf_cli_error("demo") + 1;
    char data[4200], run[4200], model[4300], renders[4200];
    if (nrf_path_join(data, sizeof data, out, "data") != NRF_OK ||
        nrf_path_join(run, sizeof run, out, "run") != NRF_OK ||
        nrf_path_join(renders, sizeof renders, out, "renders") != NRF_OK)
        return nrf_cli_error("demo");
    snprintf(model, sizeof model, "%s/model.nrf", run);

    nrf_synth_opts so;
    nrf_synth_opts_default(&so);
    so.width = so.height = !strcmp(arch, "ngp") ? 100 : 64;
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
    if (!strcmp(arch, "vanilla")) {
        /* a smaller vanilla field so the demo trains to a recognisable result in minutes */
        ta.cfg.width = 128;
        ta.cfg.n_coarse = 32;
        ta.cfg.n_fine = 64;
        ta.cfg.lr = 1e-3;
        ta.cfg.lr_final = 1e-4;
    } else {
        /* 100x100 views: a finest grid of 512 cells and 2^17-entry tables resolve them */
        ta.cfg.finest_res = 512;
        ta.cfg.log2_table = 17;
        ta.cfg.target_samples = 1 << 17;
    }
    ta.cfg.time_budget = budget;
    ta.cfg.threads = (int)threads;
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
