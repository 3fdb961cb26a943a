#include "cli/cli.h"

#include "core/cpu.h"
#include "core/fs.h"
#include "core/log.h"
#include "scene/load.h"
#include "train/train.h"

#include <math.h>
#include <omp.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>

static const char *train_help =
    "usage: nerfc train --data DIR [options]\n"
    "\n"
    "Trains a radiance field on the capture in DIR (Blender transforms_train.json, instant-ngp /\n"
    "nerfstudio transforms.json, a COLMAP sparse model, or LLFF poses_bounds.npy) and writes\n"
    "OUT/model.nrf and OUT/metrics.jsonl.\n"
    "\n"
    "  --data DIR            dataset folder, or its transforms.json (required)\n"
    "  --out DIR             run folder (default: runs/latest)\n"
    "  --model ngp|vanilla   field architecture (default ngp: hash grid + occupancy marching;\n"
    "                        vanilla: the 2020 paper's MLP with hierarchical sampling)\n"
    "  --steps N             optimisation steps (default 20000 unless --time is given)\n"
    "  --time SEC            wall-clock budget for the whole command; stops in time to save\n"
    "  --rays N              vanilla: rays per batch (default 1024); ngp: first batch\n"
    "  --batch-samples N     ngp: samples per batch; rays per batch adapt (default 262144)\n"
    "  --samples C,F         vanilla: coarse and fine samples per ray (default 64,128)\n"
    "  --levels L --feat F --log2-table T   ngp hash grid shape (default 16, 2, 19)\n"
    "  --grid-res N          ngp occupancy grid cells per side, a multiple of 8 (default 128)\n"
    "  --lr X                initial learning rate (vanilla 5e-4, ngp 1e-2; decays 10x over the "
    "run)\n"
    "  --threads N           OpenMP threads (default: all cores)\n"
    "  --seed N              random seed (default 0)\n"
    "  --downscale N         integer image downscale by area averaging (default 1)\n"
    "  --background B        white|black|random compositing of RGBA images\n"
    "                        (default: random for ngp, white for vanilla)\n"
    "  --near X --far X      ray range (default: from the data; Blender 2 and 6)\n"
    "  --width N --depth N   MLP width and depth (default 256, 8)\n"
    "  --chunk N             rays per forward/backward pass (default 256)\n"
    "  --quiet               no progress output\n"
    "  --checkpoint-every X  write OUT/model.nrf every X seconds (300s) or X steps (1000steps)\n"
    "  --resume RUN          continue the run in folder RUN from its last checkpoint (same\n"
    "                        configuration; --steps/--time/--threads may be given)\n"
    "  --no-compact          ngp: backward over every marched sample, not just those before\n"
    "                        the ray's transmittance falls below 1e-4 (for "
    "comparisons)\n" NRF_SCENE_HELP;

static volatile sig_atomic_t g_stop_sig;
static volatile int g_stop;

static void on_sigint(int sig) {
    g_stop_sig = sig;
    g_stop = 1;
}

int nrf_run_train(nrf_train_args *ta) {
    nrf_config *cfg = &ta->cfg;
    nrf_model m;
    char resume_path[4200];
    if (ta->resume) {
        /* continue a run: its configuration, parameters, optimiser moments, step, batch size and
         * occupancy grid come from the checkpoint; --steps/--time/--threads may be changed */
        if (nrf_path_join(resume_path, sizeof resume_path, ta->resume, "model.nrf") != NRF_OK ||
            nrf_model_load(&m, resume_path, 0, 1) != NRF_OK)
            return nrf_cli_error("train");
        if (!m.adam_m || !m.grads) {
            nrf_model_free(&m);
            nrf_fail(NRF_ERR_FORMAT, "%s: no optimiser state to resume from", resume_path);
            return nrf_cli_error("train");
        }
        nrf_config keep = *cfg;
        *cfg = m.cfg;
        if (keep.steps > 0) cfg->steps = keep.steps, cfg->time_budget = 0;
        if (keep.time_budget > 0) cfg->time_budget = keep.time_budget, cfg->steps = keep.steps;
        cfg->threads = keep.threads;
        m.cfg.steps = cfg->steps;
        m.cfg.time_budget = cfg->time_budget;
        if (!ta->data) ta->data = m.data_dir[0] ? m.data_dir : NULL;
        if (!ta->data) {
            nrf_model_free(&m);
            nrf_fail(NRF_ERR_ARG, "%s: the dataset is not recorded; pass --data DIR", resume_path);
            return nrf_cli_error("train");
        }
        if (!ta->out_given) ta->out = ta->resume;
    }
    if (cfg->threads > 0) omp_set_num_threads(cfg->threads);
    if (cfg->steps <= 0 && cfg->time_budget <= 0) cfg->steps = 20000;
    nrf_log_set_quiet(ta->quiet);
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = "train";
    lo.downscale = cfg->downscale;
    lo.near = cfg->near;
    lo.far = cfg->far;
    nrf_cli_load_opts(cfg, &lo);
    nrf_dataset ds;
    double t0 = nrf_now();
    if (nrf_dataset_load(&ds, ta->data, &lo) != NRF_OK) {
        if (ta->resume) nrf_model_free(&m);
        return nrf_cli_error("train");
    }
    if (ds.unbounded) {
        /* real capture: contracted space, cone-proportional steps (instant-ngp: 1/256) */
        cfg->contract = 1;
        cfg->cone = 1.0 / 256.0;
    }
    if (ds.ndc) {
        cfg->ndc = 1;
        cfg->ndc_w = ds.ndc_whf[0], cfg->ndc_h = ds.ndc_whf[1], cfg->ndc_f = ds.ndc_whf[2];
    }
    nrf_log("loaded %d training views of %dx%d from %s in %.1fs (%s kernels, %d threads)", ds.n,
            ds.cams[0].w, ds.cams[0].h, ta->data, nrf_now() - t0, nrf_simd_name(nrf_cpu_simd()),
            omp_get_max_threads());
    if (ta->resume) {
        nrf_log("resuming %s at step %lld (%.0fs trained)", resume_path, (long long)m.step,
                m.train_elapsed);
    } else {
        nrf_model_geom g = nrf_model_geom_make(ds.near, ds.far, ds.aabb, 0, 0);
        nrf_status cs = nrf_model_create(&m, cfg, &g, 1);
        if (cs != NRF_OK) {
            nrf_dataset_free(&ds);
            return nrf_cli_error("train");
        }
        nrf_model_init_params(&m, cfg->seed);
        double rad = 0, elev = 0;
        for (int k = 0; k < ds.n; k++) {
            const float *c = ds.cams[k].c2w;
            double r = sqrt((double)c[3] * c[3] + (double)c[7] * c[7] + (double)c[11] * c[11]);
            rad += r;
            elev += r > 0 ? asin(c[11] / r) : 0;
        }
        m.views.w = ds.cams[0].w;
        m.views.h = ds.cams[0].h;
        m.views.focal = ds.cams[0].fx;
        m.views.radius = (float)(rad / ds.n);
        m.views.elevation = (float)(elev / ds.n);
        char *abs = realpath(ta->data, NULL);
        snprintf(m.data_dir, sizeof m.data_dir, "%s",
                 abs && strlen(abs) < sizeof m.data_dir ? abs : "");
        free(abs);
    }
    const char *bgname = cfg->background == NRF_BG_WHITE   ? "white"
                         : cfg->background == NRF_BG_BLACK ? "black"
                                                           : "random";
    char desc[256];
    m.ops->describe(&m, desc, sizeof desc);
    nrf_log("model %s: %zu parameters (%s), %s background", m.ops->name, m.n_params, desc, bgname);
    nrf_train_job job;
    memset(&job, 0, sizeof job);
    job.t_start = ta->t_start;
    job.data_dir = ta->data;
    job.out_dir = ta->out;
    job.stop = &g_stop;
    job.resume = ta->resume != NULL;
    job.ckpt_seconds = ta->ckpt_seconds;
    job.ckpt_steps = ta->ckpt_steps;
    struct sigaction sa, old_int, old_term;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_sigint;
    sigaction(SIGINT, &sa, &old_int);
    sigaction(SIGTERM, &sa, &old_term);
    nrf_status s = nrf_train_run(&m, &ds, &job);
    sigaction(SIGINT, &old_int, NULL);
    sigaction(SIGTERM, &old_term, NULL);
    nrf_model_free(&m);
    nrf_dataset_free(&ds);
    if (s != NRF_OK) return nrf_cli_error("train");
    nrf_log("trained %lld steps in %.1fs (%.0f rays/s, %.1fs in occupancy updates); final "
            "train loss %.5f (%.2f dB); model in %s/model.nrf",
            (long long)job.steps_done, job.train_seconds, job.rays_per_sec, job.grid_seconds,
            job.final_loss, job.final_psnr, ta->out);
    if (g_stop_sig) return 128 + (int)g_stop_sig; /* 130 for SIGINT, 143 for SIGTERM */
    return 0;
}

int nrf_cmd_train(int argc, char **argv) {
    nrf_train_args ta;
    memset(&ta, 0, sizeof ta);
    ta.t_start = nrf_now();
    ta.out = "runs/latest";
    const char *arch = "ngp";
    for (int i = 0; i < argc; i++)
        if (!strcmp(argv[i], "--model") && i + 1 < argc) arch = argv[i + 1];
    if (strcmp(arch, "vanilla") != 0 && strcmp(arch, "ngp") != 0) {
        fprintf(stderr, "nerfc train: --model: unknown architecture '%s' (known: ngp, vanilla)\n",
                arch);
        return 2;
    }
    nrf_config_default(&ta.cfg, arch);
    nrf_args a = {argc, argv, 0, "train"};
    const char *opt;
    nrf_status s = NRF_OK;
    while (s == NRF_OK && nrf_args_next(&a, &opt)) {
        long v;
        double x;
        const char *str;
        if (!strcmp(opt, "--help") || !strcmp(opt, "-h")) {
            fputs(train_help, stdout);
            return 0;
        } else if (!strcmp(opt, "--data"))
            s = nrf_args_data(&a, opt, &ta.data);
        else if (!strcmp(opt, "--out")) {
            s = nrf_args_value(&a, opt, &ta.out);
            ta.out_given = 1;
        } else if (!strcmp(opt, "--resume"))
            s = nrf_args_value(&a, opt, &ta.resume);
        else if (!strcmp(opt, "--checkpoint-every")) {
            if ((s = nrf_args_value(&a, opt, &str)) == NRF_OK) {
                char *end;
                double x2 = strtod(str, &end);
                if (end != str && x2 >= 1 && x2 <= 1e9 && !strcmp(end, "steps") && x2 == (long)x2)
                    ta.ckpt_steps = (long)x2;
                else if (end != str && x2 >= 1 && x2 <= 1e9 && (!*end || !strcmp(end, "s")))
                    ta.ckpt_seconds = x2;
                else
                    s = nrf_fail(NRF_ERR_ARG,
                                 "--checkpoint-every: '%s' is not SECONDS (e.g. 300 or 300s) or "
                                 "STEPS (e.g. 1000steps)",
                                 str);
            }
        } else if (!strcmp(opt, "--model"))
            s = nrf_args_value(&a, opt, &str);
        else if (!strcmp(opt, "--steps")) {
            if ((s = nrf_args_int(&a, opt, 1, 100000000, &v)) == NRF_OK) ta.cfg.steps = v;
        } else if (!strcmp(opt, "--time")) {
            if ((s = nrf_args_double(&a, opt, 1, 1e7, &x)) == NRF_OK) ta.cfg.time_budget = x;
        } else if (!strcmp(opt, "--rays")) {
            if ((s = nrf_args_int(&a, opt, 1, 1 << 20, &v)) == NRF_OK)
                ta.cfg.rays_per_batch = (int)v;
        } else if (!strcmp(opt, "--samples")) {
            int c = 0, f = 0;
            if ((s = nrf_args_value(&a, opt, &str)) == NRF_OK &&
                (sscanf(str, "%d,%d", &c, &f) != 2 || c < 2 || c > 4096 || f < 0 || f > 4096))
                s = nrf_fail(NRF_ERR_ARG, "--samples: '%s' is not COARSE,FINE (e.g. 64,128)", str);
            ta.cfg.n_coarse = c, ta.cfg.n_fine = f;
        } else if (!strcmp(opt, "--lr")) {
            if ((s = nrf_args_double(&a, opt, 1e-8, 1, &x)) == NRF_OK) {
                ta.cfg.lr_final = ta.cfg.lr_final / ta.cfg.lr * x;
                ta.cfg.lr = x;
            }
        } else if (!strcmp(opt, "--threads")) {
            if ((s = nrf_args_int(&a, opt, 1, 1024, &v)) == NRF_OK) ta.cfg.threads = (int)v;
        } else if (!strcmp(opt, "--seed")) {
            if ((s = nrf_args_int(&a, opt, 0, 2147483647L, &v)) == NRF_OK)
                ta.cfg.seed = (uint64_t)v;
        } else if (!strcmp(opt, "--downscale")) {
            if ((s = nrf_args_int(&a, opt, 1, 64, &v)) == NRF_OK) ta.cfg.downscale = (int)v;
        } else if (!strcmp(opt, "--background")) {
            if ((s = nrf_args_value(&a, opt, &str)) == NRF_OK)
                s = nrf_parse_background(str, &ta.cfg.background);
        } else if (!strcmp(opt, "--near")) {
            if ((s = nrf_args_double(&a, opt, 1e-6, 1e6, &x)) == NRF_OK) ta.cfg.near = (float)x;
        } else if (!strcmp(opt, "--far")) {
            if ((s = nrf_args_double(&a, opt, 1e-6, 1e6, &x)) == NRF_OK) ta.cfg.far = (float)x;
        } else if (!strcmp(opt, "--width")) {
            if ((s = nrf_args_int(&a, opt, 2, 4096, &v)) == NRF_OK) {
                if (v % 2) s = nrf_fail(NRF_ERR_ARG, "--width must be even");
                ta.cfg.width = (int)v;
            }
        } else if (!strcmp(opt, "--depth")) {
            if ((s = nrf_args_int(&a, opt, 1, 16, &v)) == NRF_OK) ta.cfg.depth = (int)v;
        } else if (!strcmp(opt, "--chunk")) {
            if ((s = nrf_args_int(&a, opt, 1, 65536, &v)) == NRF_OK) ta.cfg.chunk = (int)v;
        } else if (!strcmp(opt, "--batch-samples")) {
            if ((s = nrf_args_int(&a, opt, 1024, 1 << 22, &v)) == NRF_OK)
                ta.cfg.target_samples = (int)v;
        } else if (!strcmp(opt, "--levels")) {
            if ((s = nrf_args_int(&a, opt, 1, 32, &v)) == NRF_OK) ta.cfg.levels = (int)v;
        } else if (!strcmp(opt, "--feat")) {
            if ((s = nrf_args_int(&a, opt, 1, 8, &v)) == NRF_OK) ta.cfg.feat = (int)v;
        } else if (!strcmp(opt, "--log2-table")) {
            if ((s = nrf_args_int(&a, opt, 8, 24, &v)) == NRF_OK) ta.cfg.log2_table = (int)v;
        } else if (!strcmp(opt, "--grid-res")) {
            if ((s = nrf_args_int(&a, opt, 8, 512, &v)) == NRF_OK) {
                if (v % 8)
                    s = nrf_fail(NRF_ERR_ARG, "--grid-res %lld is not a multiple of 8",
                                 (long long)v);
                else
                    ta.cfg.grid_res = (int)v;
            }
        } else if (!strcmp(opt, "--quiet"))
            ta.quiet = 1;
        else if (!strcmp(opt, "--no-compact"))
            ta.cfg.no_compact = 1;
        else if (!nrf_cli_scene_opt(&a, opt, &ta.cfg, &s))
            return nrf_cli_unknown("train", opt);
    }
    if (s != NRF_OK) return nrf_cli_error("train") + 1;
    if (!ta.data && !ta.resume) {
        fprintf(stderr, "nerfc train: --data DIR is required (see nerfc train --help)\n");
        return 2;
    }
    return nrf_run_train(&ta);
}
