#include "cli/cli.h"

#include "core/fs.h"
#include "core/log.h"
#include "scene/load.h"
#include "scene/synth.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdio.h>

#include <string.h>

static const char *demo_usage =
    "usage: nerfc demo [--out DIR] [--time SEC] [--field NAME] [--removal ...]\n"
    "\n"
    "Ray-traces the built-in scene into a Blender-format dataset (OUT/data), trains a field on\n"
    "its training views (OUT/run), prints PSNR/SSIM on the held-out test views and writes the\n"
    "test renders (OUT/renders) and an orbit (OUT/orbit). Needs nothing from outside. A demo\n"
    "replaces what an earlier demo wrote in OUT.\n"
    "\n";

/* nerfc demo --removal: the removal scene, the three variants of the thesis's comparison and a
 * reference run on the scene without the object, each evaluated inside the masks. */
typedef struct {
    const char *name, *dir, *label;
    int remove, no_conf, empty;
} removal_variant;

static int removal_demo(const char *out, double budget, long long steps, const char *arch,
                        int threads, int side, int views, int tests, double depth_w,
                        int variants_mask) {
    double t_start = nrf_now();
    char data[4200], empty[4200], inpaint[4200];
    if (nrf_path_join(data, sizeof data, out, "data") != NRF_OK ||
        nrf_path_join(empty, sizeof empty, out, "data_empty") != NRF_OK ||
        nrf_path_join(inpaint, sizeof inpaint, out, "inpaint") != NRF_OK)
        return nrf_cli_error("demo");
    nrf_synth_opts so;
    nrf_synth_opts_default(&so);
    so.width = so.height = side;
    so.n_train = views, so.n_val = 0, so.n_test = tests;
    so.arc_deg = 100; /* one side: what the column hides is seen by few views */
    nrf_log("demo --removal: ray-tracing the removal scene (%d train views with the column, %d "
            "test views without, %dx%d) into %s and %s",
            views, tests, side, side, data, empty);
    so.extra_object = 1;
    if (nrf_mkdirs(data) != NRF_OK || nrf_synth_write(data, &so) != NRF_OK)
        return nrf_cli_error("demo");
    so.extra_object = 2;
    if (nrf_mkdirs(empty) != NRF_OK || nrf_synth_write(empty, &so) != NRF_OK)
        return nrf_cli_error("demo");
    /* how much of the training views the object covers */
    double cover = 0;
    {
        nrf_dataset ds;
        nrf_load_opts lo;
        nrf_load_opts_default(&lo);
        lo.split = "train";
        if (nrf_dataset_load(&ds, data, &lo) != NRF_OK) return nrf_cli_error("demo");
        size_t masked = 0;
        for (size_t i = 0; i < ds.n_pixels; i++) masked += ds.mask && !ds.mask[i];
        cover = ds.n_pixels ? (double)masked / (double)ds.n_pixels : 0;
        nrf_dataset_free(&ds);
    }
    nrf_log("demo --removal: the column covers %.1f%% of the training pixels", 100 * cover);
    static const removal_variant vs[4] = {
        {"masked", "masked", "Masked NeRF (masked pixels left out)", 0, 0, 0},
        {"inpainted", "inpainted", "Inpaintings, no confidence", 1, 1, 0},
        {"full", "full", "Full method (confidence + filtering)", 1, 0, 0},
        {"empty", "empty", "No object (reference)", 0, 0, 1},
    };
    nrf_eval_args res[4];
    double secs[4] = {0};
    long long done[4] = {0};
    int filtered[4] = {0};
    memset(res, 0, sizeof res);
    for (int v = 0; v < 4; v++) {
        res[v].psnr = NAN;
        if (!(variants_mask & (1 << v))) continue;
        char run[4200], model[4300];
        if (nrf_path_join(run, sizeof run, out, vs[v].dir) != NRF_OK) return nrf_cli_error("demo");
        snprintf(model, sizeof model, "%s/model.nrf", run);
        nrf_train_args ta;
        memset(&ta, 0, sizeof ta);
        ta.data = vs[v].empty ? empty : data;
        ta.out = run;
        ta.t_start = nrf_now();
        nrf_config_default(&ta.cfg, arch);
        const nrf_model_ops *ops = nrf_model_arch(arch);
        if (ops && side <= 2 * ops->demo_side) ops->demo_config(&ta.cfg); /* small views */
        if (steps > 0)
            ta.cfg.steps = steps;
        else
            ta.cfg.time_budget = budget;
        ta.cfg.threads = threads;
        ta.cfg.bakeable = 1; /* every variant on the same field: the full method's */
        ta.force = 1;
        ta.sup.depth_loss = depth_w;
        ta.sup.remove_masked = vs[v].remove;
        ta.sup.no_confidence = vs[v].no_conf;
        ta.sup.filter_rounds = -1;
        ta.sup.inpaint_dir = vs[v].remove ? inpaint : NULL;
        nrf_log("demo --removal: training '%s' (%s)", vs[v].name, vs[v].label);
        int rc = nrf_run_train(&ta);
        if (rc != 0) return rc;
        secs[v] = ta.train_seconds, done[v] = ta.steps_done, filtered[v] = ta.frames_filtered;
        nrf_eval_args *ea = &res[v];
        ea->model = model;
        ea->data = vs[v].empty ? empty : data;
        ea->split = "test";
        ea->downscale = 1;
        ea->bg = NRF_BG_WHITE;
        ea->mask_region = 1;
        rc = nrf_run_eval(ea);
        if (rc != 0) return rc;
    }
    printf("\nobject removal on the built-in scene: %d training views of %dx%d (the column covers "
           "%.1f%% of their pixels), %d test views without it; %s field, %s per variant, depth "
           "loss %g\n\n",
           views, side, side, 100 * cover, tests, arch, steps > 0 ? "a fixed step count" : "time",
           depth_w);
    printf("%-40s %9s %8s %10s %11s %9s %7s %6s\n", "variant", "PSNR in", "SSIM in", "depth L1 in",
           "PSNR out", "PSNR all", "steps", "secs");
    for (int v = 0; v < 4; v++) {
        if (!(variants_mask & (1 << v))) continue;
        const nrf_eval_args *e = &res[v];
        printf("%-40s %9.2f %8.4f %10.4f %11.2f %9.2f %7lld %6.0f\n", vs[v].label, e->psnr_in,
               e->ssim_in, e->depth_l1_in, e->psnr_out, e->psnr, done[v], secs[v]);
    }
    const nrf_eval_args *mk = &res[0], *ni = &res[1], *fu = &res[2], *em = &res[3];
    if ((variants_mask & 7) == 7)
        printf("\nfull - masked: %+.2f dB inside (bar: >= +2.0); full - no confidence: %+.2f dB "
               "(bar: >= +0.5); depth L1 inside: full %.4f vs masked %.4f (bar: lower)\n",
               fu->psnr_in - mk->psnr_in, fu->psnr_in - ni->psnr_in, fu->depth_l1_in,
               mk->depth_l1_in);
    if ((variants_mask & 12) == 12)
        printf("outside the masks: full %.2f dB vs no object %.2f dB (%+.2f; bar: within 0.5)\n",
               fu->psnr_out, em->psnr_out, fu->psnr_out - em->psnr_out);
    if (variants_mask & 4)
        printf("full method: %d frames filtered out of %d\n", filtered[2], views);
    /* the table as JSON beside the runs */
    cJSON *root = cJSON_CreateObject();
    if (root) {
        cJSON_AddNumberToObject(root, "side", side);
        cJSON_AddNumberToObject(root, "train_views", views);
        cJSON_AddNumberToObject(root, "test_views", tests);
        cJSON_AddNumberToObject(root, "object_pixel_fraction", cover);
        cJSON_AddNumberToObject(root, "depth_loss", depth_w);
        cJSON_AddStringToObject(root, "field", arch);
        for (int v = 0; v < 4; v++) {
            if (!(variants_mask & (1 << v))) continue;
            cJSON *o = cJSON_AddObjectToObject(root, vs[v].name);
            const nrf_eval_args *e = &res[v];
            const double f[] = {e->psnr_in,  e->ssim_in,      e->depth_l1_in, e->depth_l2_in,
                                e->psnr_out, e->ssim_out,     e->psnr,        e->ssim,
                                e->depth_l1, (double)done[v], secs[v],        filtered[v]};
            const char *k[] = {"psnr_mask",    "ssim_mask",    "depth_l1_mask", "depth_l2_mask",
                               "psnr_outside", "ssim_outside", "psnr",          "ssim",
                               "depth_l1",     "steps",        "train_seconds", "frames_filtered"};
            for (size_t i = 0; i < sizeof f / sizeof *f; i++)
                if (!isnan(f[i])) cJSON_AddNumberToObject(o, k[i], f[i]);
        }
        char *text = cJSON_Print(root);
        char path[4200];
        if (text && nrf_path_join(path, sizeof path, out, "removal.json") == NRF_OK &&
            nrf_write_file_atomic(path, text, strlen(text)) == NRF_OK)
            printf("table in %s (%.0f s in all)\n", path, nrf_now() - t_start);
        cJSON_free(text);
        cJSON_Delete(root);
    }
    return 0;
}

int nrf_cmd_demo(int argc, char **argv) {
    double t_start = nrf_now();
    const char *out = "demo_out";
    double budget = 120;
    char arch[16] = "ngp";
    int threads = 0, removal = 0, side = 400, views = 80, tests = 20, only = 15;
    long long steps = 0;
    double depth_w = 0.1;
    nrf_opt opts[] = {
        {"--removal", NRF_OPT_FLAG, &removal,
         .help = "the object-removal benchmark: a scene with a column that the masks\n"
                 "remove, the three variants (masked pixels left out; inpaintings\n"
                 "without confidence; the full method) and a run without the column,\n"
                 "scored inside the masks of the test views (table in OUT/removal.json);\n"
                 "--time is then per variant (default 300)"},
        {"--side", NRF_OPT_INT, &side, 16, 4096,
         .help = "--removal: image side in pixels (default 400)"},
        {"--views", NRF_OPT_INT, &views, 2, 10000,
         .help = "--removal: training views (default 80)"},
        {"--test-views", NRF_OPT_INT, &tests, 1, 10000,
         .help = "--removal: test views (default 20)"},
        {"--steps", NRF_OPT_I64, &steps, 1, 100000000,
         .help = "--removal: steps per variant instead of a time budget"},
        {"--depth-loss", NRF_OPT_DOUBLE, &depth_w, 0, 1e4, "W",
         .help = "--removal: depth loss weight of every variant (default 0.1)"},
        {"--variants", NRF_OPT_INT, &only, 1, 15, "BITS",
         .help = "--removal: which runs (bits: 1 masked, 2 inpainted, 4 full, 8 no\n"
                 "object; default 15: all)"},
        {"--out", NRF_OPT_PATH, &out, .meta = "DIR", .help = "output folder (default demo_out)"},
        {"--time", NRF_OPT_DOUBLE, &budget, 5, 1e6, "SEC",
         .help = "training budget in seconds (default 120)"},
        {"--field", NRF_OPT_CHOICE, arch, .cap = sizeof arch, .meta = nrf_cli_field_choices(),
         .choices = nrf_cli_field_choices(), .help = nrf_cli_field_help("ngp")},
        {"--threads", NRF_OPT_INT, &threads, 1, 1024, .help = "OpenMP threads"},
        {"--model", NRF_OPT_RENAMED,
         .help = "the field architecture is now --field NAME (nerfc demo --help lists the "
                 "names; --model names a model file)"},
    };
    nrf_cmd cmd = NRF_CMD("demo", demo_usage, opts);
    int prc = nrf_opts_parse(&cmd, argc, argv);
    if (prc >= 0) return prc;
    /* the options of the removal benchmark mean nothing to the plain demo: refused, not ignored */
    static const char *const removal_only[] = {"--steps",      "--side",       "--views",
                                               "--test-views", "--depth-loss", "--variants"};
    for (size_t i = 0; !removal && i < sizeof removal_only / sizeof *removal_only; i++)
        if (nrf_opts_seen(&cmd, removal_only[i])) {
            fprintf(stderr,
                    "nerfc demo: %s is an option of demo --removal (the plain demo trains for "
                    "--time on its own scene)\n",
                    removal_only[i]);
            return 2;
        }
    if (removal)
        return removal_demo(out, nrf_opts_seen(&cmd, "--time") ? budget : 300.0, steps, arch,
                            threads, side, views, tests, depth_w, only);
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
