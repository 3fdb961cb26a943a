#include "cli/cli.h"

#include "core/cpu.h"
#include "core/dist.h"
#include "core/fs.h"
#include "core/log.h"
#include "field/hashgrid.h"
#include "scene/load.h"
#include "train/train.h"

#include <errno.h>
#include <math.h>
#include <omp.h>
#include <signal.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>

static int resume_contradictions(const nrf_cmd *opts, const nrf_config *given,
                                 const nrf_scene_args *scene, const nrf_config *stored, char *msg,
                                 size_t cap);

static volatile sig_atomic_t g_stop_sig;
static volatile int g_stop;

static void on_sigint(int sig) {
    g_stop_sig = sig;
    g_stop = 1;
}

static int g_samples_given; /* how many numbers --samples had (0: not given) */

/* nrf_given_fn over the parsed command line (NULL: nothing given, as in a demo's training). */
static int given_cb(const void *ctx, const char *flag) {
    return ctx && nrf_opts_seen(ctx, flag);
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
        char msg[2048] = "";
        if (ta->opts &&
            resume_contradictions(ta->opts, &keep, ta->scene, &m.cfg, msg, sizeof msg)) {
            nrf_model_free(&m);
            nrf_fail(NRF_ERR_ARG, "%s: %s (leave them out to continue the run, or train a new one)",
                     resume_path, msg);
            return nrf_cli_error("train");
        }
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
    const nrf_model_ops *arch = nrf_model_arch(cfg->arch);
    if (arch && g_samples_given > arch->max_sample_stages) {
        nrf_fail(NRF_ERR_ARG, "--samples: %s takes at most %d numbers", cfg->arch,
                 arch->max_sample_stages);
        if (ta->resume) nrf_model_free(&m);
        return nrf_cli_error("train");
    }
    if (cfg->threads > 0) omp_set_num_threads(cfg->threads);
    if (cfg->steps <= 0 && cfg->time_budget <= 0) {
        const nrf_model_ops *ops = nrf_model_arch(cfg->arch);
        cfg->time_budget = ops ? ops->default_seconds : 300.0;
    }
    if (!ta->force && (!ta->resume || strcmp(ta->out, ta->resume))) {
        /* an existing run is not replaced by accident (checked before minutes of loading) */
        char existing[4200];
        if (nrf_path_join(existing, sizeof existing, ta->out, "model.nrf") != NRF_OK) {
            if (ta->resume) nrf_model_free(&m);
            return nrf_cli_error("train");
        }
        if (nrf_file_exists(existing)) {
            if (ta->resume) nrf_model_free(&m);
            nrf_fail(NRF_ERR_ARG,
                     "%s exists: pass --force to replace it, or --resume %s to continue it",
                     existing, ta->out);
            return nrf_cli_error("train");
        }
    }
    /* the ranks of a job all look before rank 0 writes anything */
    if ((ta->viewer || ta->sup.remove_masked) && nrf_dist_size() > 1) {
        if (ta->resume) nrf_model_free(&m);
        nrf_fail(NRF_ERR_ARG, "%s: train on one process (this job has %d ranks)",
                 ta->viewer ? "--viewer" : "--remove-masked", nrf_dist_size());
        return nrf_cli_error("train");
    }
    if (nrf_dist_barrier() != NRF_OK) {
        if (ta->resume) nrf_model_free(&m);
        return nrf_cli_error("train");
    }
    nrf_log_set_quiet(ta->quiet);
    nrf_load_opts lo;
    nrf_load_opts_default(&lo);
    lo.split = "train";
    lo.downscale = cfg->downscale;
    lo.near = cfg->near;
    lo.far = cfg->far;
    nrf_cli_load_opts(cfg, &lo);
    if (ta->resume && m.has_frame) lo.frame = m.frame; /* the checkpoint's scene frame */
    /* the model records the format it was trained on, so eval and render load the same one */
    char fmt[sizeof cfg->format];
    if (nrf_detect_format(ta->data, cfg->format, fmt, sizeof fmt) != NRF_OK) {
        if (ta->resume) nrf_model_free(&m);
        return nrf_cli_error("train");
    }
    snprintf(cfg->format, sizeof cfg->format, "%s", fmt);
    nrf_dataset ds;
    double t0 = nrf_now();
    if (nrf_dataset_load(&ds, ta->data, &lo) != NRF_OK) {
        if (ta->resume) nrf_model_free(&m);
        return nrf_cli_error("train");
    }
    if (ds.unbounded && !ta->resume) cfg->contract = 1; /* real capture: contracted space */
    if ((ds.unbounded || ds.ndc) && !ta->resume && arch && arch->capture_defaults) {
        /* the architecture's settings for real captures (chosen by measurement) */
        nrf_capture_info cap = {ds.unbounded, ds.ndc, ds.n, ds.kp_off ? ds.kp_off[ds.n] : 0};
        char note[512];
        arch->capture_defaults(cfg, &cap, given_cb, ta->opts, note, sizeof note);
        if (note[0]) nrf_log("real capture: %s", note);
    }
    if (!ta->resume && cfg->occlusion > 0 && !(cfg->occlusion_range > 0)) {
        /* a tenth of the cameras' mean distance from the scene's centre */
        double r = 0;
        for (int k = 0; k < ds.n; k++) {
            const float *c = ds.cams[k].c2w;
            r += sqrt((double)c[3] * c[3] + (double)c[7] * c[7] + (double)c[11] * c[11]) / ds.n;
        }
        cfg->occlusion_range = 0.1 * r;
    }
    if (cfg->sparse_depth > 0)
        nrf_log(
            "sparse depth: %zu observations of sparse points by the training views, weight %g%s",
            ds.kp_off ? ds.kp_off[ds.n] : (size_t)0, cfg->sparse_depth,
            ds.kp_off && ds.kp_off[ds.n] ? "" : " (none: off)");
    if (!ta->resume && cfg->occlusion > 0)
        nrf_log("occlusion regulariser: weight %g on samples nearer than %g to their camera",
                cfg->occlusion, cfg->occlusion_range);
    if (ds.ndc) {
        cfg->ndc = 1;
        cfg->ndc_w = ds.ndc_whf[0], cfg->ndc_h = ds.ndc_whf[1], cfg->ndc_f = ds.ndc_whf[2];
    }
    nrf_log("loaded %d training views of %dx%d from %s in %.1fs (%s kernels, %d threads)", ds.n,
            ds.cams[0].w, ds.cams[0].h, ta->data, nrf_now() - t0, nrf_simd_name(nrf_cpu_simd()),
            omp_get_max_threads());
    if (ta->resume && m.cfg.appearance > 0 && m.n_images != ds.n) {
        nrf_fail(NRF_ERR_ARG, "%s: %d appearance codes, but the data has %d training views",
                 resume_path, m.n_images, ds.n);
        nrf_model_free(&m);
        nrf_dataset_free(&ds);
        return nrf_cli_error("train");
    }
    if (ta->resume) {
        nrf_log("resuming %s at step %lld (%.0fs trained)", resume_path, (long long)m.step,
                m.train_elapsed);
    } else {
        /* object removal supervises the masked region on the view-independent colour */
        if (ta->sup.remove_masked) cfg->bakeable = 1;
        nrf_model_geom g = nrf_model_geom_make(ds.near, ds.far, ds.aabb, 0, 0);
        g.n_images = ds.n;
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
    if (!m.has_frame) { /* the scene frame the data was normalised with, kept in the model */
        memcpy(m.frame, ds.xform, sizeof m.frame);
        m.has_frame = 1;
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
    job.sup = ta->sup;
    struct sigaction sa, old_int, old_term;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_sigint;
    sigaction(SIGINT, &sa, &old_int);
    sigaction(SIGTERM, &sa, &old_term);
    nrf_viewer *viewer = NULL;
    if (ta->viewer) { /* the page renders snapshots of the model between steps */
        char url[512];
        if (nrf_viewer_start(&viewer, &ta->vopts, &m, 1, ds.cams, ds.n, &g_stop, url, sizeof url) !=
            NRF_OK) {
            sigaction(SIGINT, &old_int, NULL);
            sigaction(SIGTERM, &old_term, NULL);
            nrf_model_free(&m);
            nrf_dataset_free(&ds);
            return nrf_cli_error("train");
        }
        printf("viewer: %s\n", url);
        fflush(stdout);
        job.hook = nrf_viewer_train_hook;
        job.hook_user = viewer;
    }
    nrf_status s = nrf_train_run(&m, &ds, &job);
    nrf_viewer_training_done(viewer);
    nrf_viewer_stop(viewer);
    sigaction(SIGINT, &old_int, NULL);
    sigaction(SIGTERM, &old_term, NULL);
    nrf_model_free(&m);
    nrf_dataset_free(&ds);
    if (s != NRF_OK) return nrf_cli_error("train");
    ta->train_seconds = job.train_seconds, ta->inpaint_seconds = job.inpaint_seconds;
    ta->steps_done = job.steps_done, ta->frames_filtered = job.frames_filtered;
    struct rusage ru;
    double peak_mb = getrusage(RUSAGE_SELF, &ru) == 0 ? ru.ru_maxrss / 1024.0 : 0;
    nrf_log("trained %lld steps in %.1fs (%.0f rays/s, %.1fs in occupancy updates); final "
            "train loss %.5f (%.2f dB); peak memory %.0f MB; model in %s/model.nrf",
            (long long)job.steps_done, job.train_seconds, job.rays_per_sec, job.grid_seconds,
            job.final_loss, job.final_psnr, peak_mb, ta->out);
    if (g_stop_sig) return 128 + (int)g_stop_sig; /* 130 for SIGINT, 143 for SIGTERM */
    return 0;
}

/* --- the command ------------------------------------------------------------------------- */

static const char *train_usage =
    "usage: nerfc train --data DIR [options]\n"
    "\n"
    "Trains a radiance field on the capture in DIR (Blender transforms_train.json, instant-ngp /\n"
    "nerfstudio transforms.json, a COLMAP sparse model, or LLFF poses_bounds.npy) and writes\n"
    "OUT/model.nrf and OUT/metrics.jsonl.\n"
    "\n";

static nrf_status parse_checkpoint_every(const char *opt, const char *str, void *dst) {
    nrf_train_args *ta = dst;
    char *end;
    double x = strtod(str, &end);
    if (end != str && x >= 1 && x <= 1e9 && !strcmp(end, "steps") && x == (long)x)
        ta->ckpt_steps = (long)x;
    else if (end != str && x >= 1 && x <= 1e9 && (!*end || !strcmp(end, "s")))
        ta->ckpt_seconds = x;
    else
        return nrf_fail(NRF_ERR_ARG,
                        "%s: '%s' is not SECONDS (e.g. 300 or 300s) or STEPS (e.g. 1000steps)", opt,
                        str);
    return NRF_OK;
}

/* Samples per ray at each stage: vanilla COARSE,FINE; nerfacto PROPOSAL[,PROPOSAL],FIELD. */
static nrf_status parse_samples(const char *opt, const char *str, void *dst) {
    nrf_config *cfg = dst;
    int v[3] = {0, 0, 0};
    char tail;
    int k = sscanf(str, "%d,%d,%d%c", &v[0], &v[1], &v[2], &tail);
    int ok = k == 2 || k == 3;
    for (int i = 0; i < k && i < 3; i++) ok &= v[i] >= 2 && v[i] <= 1024;
    if (k == 2 && v[1] == 0) ok = 1; /* vanilla without a fine pass */
    if (!ok)
        return nrf_fail(NRF_ERR_ARG,
                        "%s: '%s' is not COARSE,FINE (vanilla, e.g. 64,128) or "
                        "PROPOSAL[,PROPOSAL],FIELD (nerfacto, e.g. 256,96,48), each in [2, 1024]",
                        opt, str);
    g_samples_given = k;
    if (k == 2) {
        cfg->n_coarse = v[0], cfg->n_fine = v[1];
        cfg->prop_levels = 1, cfg->prop_samples[0] = v[0], cfg->nerf_samples = v[1];
    } else {
        cfg->prop_levels = 2, cfg->prop_samples[0] = v[0], cfg->prop_samples[1] = v[1];
        cfg->nerf_samples = v[2];
    }
    return NRF_OK;
}

static nrf_status parse_lr(const char *opt, const char *str, void *dst) {
    nrf_config *cfg = dst;
    char *end;
    errno = 0;
    double x = strtod(str, &end);
    if (errno || end == str || *end || !isfinite(x) || x < 1e-8 || x > 1)
        return nrf_fail(NRF_ERR_ARG, "%s: '%s' is not a number in [1e-08, 1]", opt, str);
    cfg->lr_final = cfg->lr_final / cfg->lr * x; /* the field's decay ratio is kept */
    cfg->lr = x;
    return NRF_OK;
}

static nrf_status parse_seed(const char *opt, const char *str, void *dst) {
    char *end;
    errno = 0;
    long long x = strtoll(str, &end, 10);
    if (errno || end == str || *end || x < 0 || x > 2147483647LL)
        return nrf_fail(NRF_ERR_ARG, "%s: '%s' is not an integer in [0, 2147483647]", opt, str);
    *(uint64_t *)dst = (uint64_t)x;
    return NRF_OK;
}

/* The options of train that the checkpoint fixes: on --resume, each one given must agree with
 * it (the rest of the run's configuration comes from the checkpoint). */
typedef enum { F_STR, F_INT, F_I64, F_U64, F_DBL, F_FLT, F_SAMPLES, F_BG } field_kind;
static const struct {
    const char *opt;
    field_kind kind;
    size_t off;
} resume_fields[] = {
    {"--field", F_STR, offsetof(nrf_config, arch)},
    {"--rays", F_INT, offsetof(nrf_config, rays_per_batch)},
    {"--batch-samples", F_INT, offsetof(nrf_config, target_samples)},
    {"--samples", F_SAMPLES, offsetof(nrf_config, n_coarse)},
    {"--levels", F_INT, offsetof(nrf_config, levels)},
    {"--feat", F_INT, offsetof(nrf_config, feat)},
    {"--log2-table", F_INT, offsetof(nrf_config, log2_table)},
    {"--finest-res", F_INT, offsetof(nrf_config, finest_res)},
    {"--grid-res", F_INT, offsetof(nrf_config, grid_res)},
    {"--lr", F_DBL, offsetof(nrf_config, lr)},
    {"--seed", F_U64, offsetof(nrf_config, seed)},
    {"--downscale", F_INT, offsetof(nrf_config, downscale)},
    {"--background", F_BG, offsetof(nrf_config, background)},
    {"--near", F_FLT, offsetof(nrf_config, near)},
    {"--far", F_FLT, offsetof(nrf_config, far)},
    {"--mlp-width", F_INT, offsetof(nrf_config, width)},
    {"--mlp-depth", F_INT, offsetof(nrf_config, depth)},
    {"--chunk", F_INT, offsetof(nrf_config, chunk)},
    {"--no-compact", F_INT, offsetof(nrf_config, no_compact)},
    {"--optimize-cameras", F_INT, offsetof(nrf_config, optimize_cameras)},
    {"--camera-lr", F_DBL, offsetof(nrf_config, camera_lr)},
    {"--camera-warmup", F_INT, offsetof(nrf_config, camera_warmup)},
    {"--camera-barf", F_DBL, offsetof(nrf_config, camera_barf)},
    {"--appearance", F_INT, offsetof(nrf_config, appearance)},
    {"--bakeable", F_INT, offsetof(nrf_config, bakeable)},
    {"--occlusion", F_DBL, offsetof(nrf_config, occlusion)},
    {"--occlusion-range", F_DBL, offsetof(nrf_config, occlusion_range)},
    {"--sparse-depth", F_DBL, offsetof(nrf_config, sparse_depth)},
    {"--error-map", F_DBL, offsetof(nrf_config, error_map)},
    {"--march-steps", F_INT, offsetof(nrf_config, march_div)},
    {"--grid-decay", F_DBL, offsetof(nrf_config, grid_decay)},
};

static void field_text(const nrf_config *c, field_kind k, size_t off, char *out, size_t cap) {
    const char *p = (const char *)c + off;
    static const char *bg[] = {"white", "black", "random"};
    switch (k) {
    case F_STR:
        snprintf(out, cap, "%s", p);
        break;
    case F_INT:
        snprintf(out, cap, "%d", *(const int *)p);
        break;
    case F_I64:
        snprintf(out, cap, "%lld", (long long)*(const int64_t *)p);
        break;
    case F_U64:
        snprintf(out, cap, "%llu", (unsigned long long)*(const uint64_t *)p);
        break;
    case F_DBL:
        snprintf(out, cap, "%g", *(const double *)p);
        break;
    case F_FLT:
        snprintf(out, cap, "%g", (double)*(const float *)p);
        break;
    case F_SAMPLES:
        snprintf(out, cap, "%d,%d", ((const int *)p)[0], ((const int *)p)[1]);
        break;
    case F_BG: {
        int b = (int)*(const nrf_background *)p;
        snprintf(out, cap, "%s", b >= 0 && b < 3 ? bg[b] : "?");
        break;
    }
    }
}

static int resume_contradictions(const nrf_cmd *opts, const nrf_config *given,
                                 const nrf_scene_args *scene, const nrf_config *stored, char *msg,
                                 size_t cap) {
    int n = 0;
    for (size_t i = 0; i < sizeof resume_fields / sizeof *resume_fields; i++) {
        if (!nrf_opts_seen(opts, resume_fields[i].opt)) continue;
        char a[128], b[128];
        field_text(given, resume_fields[i].kind, resume_fields[i].off, a, sizeof a);
        field_text(stored, resume_fields[i].kind, resume_fields[i].off, b, sizeof b);
        if (resume_fields[i].kind == F_DBL
                ? fabs(*(const double *)((const char *)given + resume_fields[i].off) -
                       *(const double *)((const char *)stored + resume_fields[i].off)) <=
                      1e-12 * fabs(*(const double *)((const char *)stored + resume_fields[i].off))
                : !strcmp(a, b))
            continue;
        size_t len = strlen(msg);
        if (!strcmp(resume_fields[i].opt, "--no-compact"))
            snprintf(msg + len, cap - len,
                     "%s--no-compact contradicts the checkpoint (trained "
                     "with compaction)",
                     len ? "; " : "");
        else
            snprintf(msg + len, cap - len, "%s%s %s contradicts the checkpoint's %s %s",
                     len ? "; " : "", resume_fields[i].opt, a, resume_fields[i].opt, b);
        n++;
    }
    if (scene) n += nrf_scene_args_contradictions(scene, stored, "checkpoint's", msg, cap);
    return n;
}

int nrf_cmd_train(int argc, char **argv) {
    nrf_train_args ta;
    memset(&ta, 0, sizeof ta);
    ta.t_start = nrf_now();
    ta.out = "runs/latest";
    nrf_viewer_opts_default(&ta.vopts);
    ta.sup.filter_rounds = -1;
    /* the field's defaults first, then the options over them */
    const char *field = "ngp";
    for (int i = 0; i + 1 < argc; i++)
        if (!strcmp(argv[i], "--field") && nrf_model_arch(argv[i + 1])) field = argv[i + 1];
    nrf_config_default(&ta.cfg, field);
    nrf_config *c = &ta.cfg;
    nrf_scene_args sc;
    nrf_scene_args_init(&sc);
    nrf_opt opts[] = {
        {"--data", NRF_OPT_DATA, &ta.data,
         .help = "dataset folder, or its transforms.json (required)"},
        {"--out", NRF_OPT_PATH, &ta.out, .meta = "DIR",
         .help = "run folder (default: runs/latest); an existing OUT/model.nrf is\n"
                 "replaced only with --force"},
        {"--force", NRF_OPT_FLAG, &ta.force, .help = "replace an existing OUT/model.nrf"},
        {"--field", NRF_OPT_CHOICE, c->arch, .cap = sizeof c->arch, .meta = nrf_cli_field_choices(),
         .choices = nrf_cli_field_choices(), .help = nrf_cli_field_help("ngp")},
        {"--steps", NRF_OPT_I64, &c->steps, 1, 100000000,
         .help = "optimisation steps (without --steps or --time: a budget of 300 s\n"
                 "for ngp, 1800 s for vanilla)"},
        {"--time", NRF_OPT_DOUBLE, &c->time_budget, 1, 1e7, "SEC",
         .help = "wall-clock budget for the whole command; stops in time to save"},
        {"--rays", NRF_OPT_INT, &c->rays_per_batch, 1, 1 << 20,
         .help = "vanilla: rays per batch (default 1024); ngp: first batch"},
        {"--batch-samples", NRF_OPT_INT, &c->target_samples, 1024, 1 << 22,
         .help = "ngp: samples per batch; rays per batch adapt (default 262144;\n"
                 "65536 on real captures)"},
        {"--samples", NRF_OPT_CUSTOM, c, .meta = "N,N[,N]", .parse = parse_samples,
         .help = "samples per ray at each stage: vanilla COARSE,FINE (default\n"
                 "64,128); nerfacto PROPOSAL[,PROPOSAL],FIELD (default 256,96,48)"},
        {"--distortion", NRF_OPT_DOUBLE, &c->distortion, 0, 10, "W",
         .help = "weight of the distortion loss against floaters (mip-NeRF 360;\n"
                 "default: nerfacto 0.002, ngp 0.02 on real captures, 0 on\n"
                 "bounded scenes)"},
        {"--grid-decay", NRF_OPT_DOUBLE, &c->grid_decay, 0.01, 1, "X",
         .help = "ngp: each occupancy-grid update keeps max(X * density, new): how\n"
                 "fast space the field has emptied stops being sampled (default 0.95)"},
        {"--march-steps", NRF_OPT_INT, &c->march_div, 64, 8192, "N",
         .help = "ngp: the march's finest step is sqrt(3)/N of the scene box's side\n"
                 "(default 1024, instant-ngp's; 512 with NDC rays)"},
        {"--occlusion", NRF_OPT_DOUBLE, &c->occlusion, 0, 10, "W",
         .help = "ngp: weight of the occlusion regulariser against floaters in front\n"
                 "of the cameras (FreeNeRF): the rendering weight of samples nearer\n"
                 "a training camera than --occlusion-range (default 0: off)"},
        {"--occlusion-range", NRF_OPT_DOUBLE, &c->occlusion_range, 0, 100, "X",
         .help = "with --occlusion: that distance, in the model's units (cameras are\n"
                 "2.7 from the centre of a real capture; default 0.27)"},
        {"--levels", NRF_OPT_INT, &c->levels, 1, 32, "L",
         .help = "ngp hash grid levels (default 16)"},
        {"--feat", NRF_OPT_INT, &c->feat, 1, 8, "F", .help = "ngp features per level (default 2)"},
        {"--log2-table", NRF_OPT_INT, &c->log2_table, 8, 24, "T",
         .help = "ngp hash table entries per level, log2 (default 19)"},
        {"--finest-res", NRF_OPT_INT, &c->finest_res, 16, NRF_HASHGRID_MAX_RES, "N",
         .help = "ngp, nerfacto: the hash grid's finest resolution, cells per side\n"
                 "of the box (default 2048); its levels run from 16 to N in equal ratios"},
        {"--cone-angle", NRF_OPT_DOUBLE, &c->cone, 0, 0.25, "X",
         .help = "ngp: march steps grow as t*X (0: a fixed step; default 1/128 on\n"
                 "real captures, 0 on bounded scenes)"},
        {"--grid-res", NRF_OPT_INT, &c->grid_res, 8, 512, .multiple = 8,
         .help = "ngp occupancy grid cells per side, a multiple of 8 (default 128;\n"
                 "96 on real captures)"},
        {"--mlp-width", NRF_OPT_INT, &c->width, 2, 4096, .multiple = 2,
         .help = "vanilla: MLP width, even (default 256)"},
        {"--mlp-depth", NRF_OPT_INT, &c->depth, 1, 16,
         .help = "vanilla: MLP depth in layers (default 8)"},
        {"--lr", NRF_OPT_CUSTOM, c, .meta = "X", .parse = parse_lr,
         .help = "initial learning rate (vanilla 5e-4, ngp 1e-2; decays 10x over the\nrun)"},
        {"--threads", NRF_OPT_INT, &c->threads, 1, 1024,
         .help = "OpenMP threads (default: all cores)"},
        {"--seed", NRF_OPT_CUSTOM, &c->seed, .meta = "N", .parse = parse_seed,
         .help = "random seed (default 0)"},
        {"--downscale", NRF_OPT_INT, &c->downscale, 1, 64,
         .help = "integer image downscale by area averaging (default 1)"},
        {"--background", NRF_OPT_CUSTOM, &c->background, .meta = "B", .parse = nrf_opt_background,
         .help = "white|black|random compositing of RGBA images\n"
                 "(default: random for ngp, white for vanilla)"},
        {"--near", NRF_OPT_FLOAT, &c->near, 1e-6, 1e6,
         .help = "ray range start (default: from the data; Blender 2)"},
        {"--far", NRF_OPT_FLOAT, &c->far, 1e-6, 1e6,
         .help = "ray range end (default: from the data; Blender 6)"},
        {"--chunk", NRF_OPT_INT, &c->chunk, 1, 65536,
         .help = "rays per forward/backward pass (default 256)"},
        {"--quiet", NRF_OPT_FLAG, &ta.quiet, .help = "no progress output"},
        {"--checkpoint-every", NRF_OPT_CUSTOM, &ta, .meta = "X", .parse = parse_checkpoint_every,
         .help = "write OUT/model.nrf every X seconds (300s) or X steps (1000steps)"},
        {"--resume", NRF_OPT_PATH, &ta.resume, .meta = "RUN",
         .help = "continue the run in folder RUN from its last checkpoint; options\n"
                 "that contradict it are refused (--steps, --time, --threads,\n"
                 "--out, --data, --quiet and --checkpoint-every may change)"},
        {"--appearance", NRF_OPT_INT, &c->appearance, 0, NRF_APPEARANCE_MAX_DIM, "DIM",
         .help = "a learned appearance code of DIM floats per training image\n"
                 "conditions the colour head (NeRF-W; ngp only; default 0: off);\n"
                 "renders use the mean code, eval --appearance-fit fits one"},
        {"--bakeable", NRF_OPT_FLAG, &c->bakeable,
         .help = "ngp: the bake-friendly colour head (view-independent diffuse colour +\n"
                 "features decoded with the direction by a tiny MLP), for export baked"},
        {"--viewer", NRF_OPT_FLAG, &ta.viewer,
         .help = "serve the interactive viewer while training (nerfc view --help); the\n"
                 "address is printed, and serving ends with the run"},
        {"--viewer-share", NRF_OPT_DOUBLE, &ta.vopts.share, 0.01, 1, "X",
         .help = "viewer: share of the cores rendering may take while training\n"
                 "(default 0.25; a slider in the page changes it)"},
        {"--no-compact", NRF_OPT_FLAG, &c->no_compact,
         .help = "ngp: backward over every marched sample, not just those before\n"
                 "the ray's transmittance falls below 1e-4 (for comparisons)"},
        {"--optimize-cameras", NRF_OPT_FLAG, &c->optimize_cameras,
         .help = "ngp: refine the training poses (a rotation and a translation per\n"
                 "image, SO3xR3) with the field; nerfc export cameras writes them"},
        {"--camera-lr", NRF_OPT_DOUBLE, &c->camera_lr, 1e-8, 1, "X",
         .help = "with --optimize-cameras: their initial learning rate (default\n"
                 "1.5e-3; decays with the field's)"},
        {"--camera-warmup", NRF_OPT_INT, &c->camera_warmup, 0, 100000000, "N",
         .help = "with --optimize-cameras: steps of linear warm-up of that rate\n"
                 "(default 100)"},
        {"--camera-barf", NRF_OPT_DOUBLE, &c->camera_barf, 0, 1, "F",
         .help = "with --optimize-cameras: coarse-to-fine over the hash levels (BARF)\n"
                 "during the first fraction F of the run (default 0.5; 0: off)"},
        {"--depth-loss", NRF_OPT_DOUBLE, &ta.sup.depth_loss, 0, 1e4, "W",
         .help = "weight of a depth loss on the expected ray distance where the data\n"
                 "has depth (depth_file_path; default 0: off; ngp)"},
        {"--error-map", NRF_OPT_DOUBLE, &c->error_map, 0, 1, "F",
         .help = "share of each batch's pixels drawn in proportion to a map of the\n"
                 "training images' error (instant-ngp's error map; default 0: uniform;\n"
                 "one process, no masks or removal)"},
        {"--sparse-depth", NRF_OPT_DOUBLE, &c->sparse_depth, 0, 1e4, "W",
         .help = "weight of a depth loss on rays through the sparse points each view\n"
                 "sees (COLMAP's tracks; DS-NeRF), an eighth of every batch (ngp;\n"
                 "default 1 where the data has them, else 0: off)"},
        {"--remove-masked", NRF_OPT_FLAG, &ta.sup.remove_masked,
         .help = "remove what the masks mark: their pixels are supervised by 2D\n"
                 "inpaintings (computed, or inpaint_path), weighted by a learned\n"
                 "confidence per frame, on the view-independent colour of the\n"
                 "bake-friendly head (implies --bakeable; ngp). Without it masked pixels\n"
                 "are left out of the loss"},
        {"--mask-dilate", NRF_OPT_INT, &ta.sup.mask_dilate, 0, 256, "PX",
         .help = "grow the masks by PX pixels before use (default 0)"},
        {"--filter-rounds", NRF_OPT_INT, &ta.sup.filter_rounds, 0, 100, "N",
         .help = "with --remove-masked: N times in the run the least confident frames\n"
                 "stop supervising their masked region (default 4)"},
        {"--filter-drop", NRF_OPT_DOUBLE, &ta.sup.filter_drop, 1e-3, 1, "F",
         .help = "the fraction of the frames still supervising dropped each round\n"
                 "(default 0.75)"},
        {"--no-confidence", NRF_OPT_FLAG, &ta.sup.no_confidence,
         .help = "with --remove-masked: every inpainting weighs 1 (no confidence, no\n"
                 "filtering)"},
        {"--no-reproject", NRF_OPT_FLAG, &ta.sup.no_reproject,
         .help = "with --remove-masked and depth: inpaint in 2D also the masked pixels\n"
                 "that other frames see (by default those are filled from them)"},
        {"--confidence-reg", NRF_OPT_DOUBLE, &ta.sup.conf_reg, 1e-6, 10, "X",
         .help = "the confidences' regulariser weight (default 0.005)"},
        {"--inpaint-dir", NRF_OPT_PATH, &ta.sup.inpaint_dir, .meta = "DIR",
         .help = "where the computed inpaintings are cached (default OUT/inpaint);\n"
                 "runs on the same data may share it"},
        {"--model", NRF_OPT_RENAMED,
         .help = "the field architecture is now --field NAME (nerfc train --help lists the "
                 "names; --model names a model file, as in eval and render; --resume RUN "
                 "continues a run)"},
        {"--width", NRF_OPT_RENAMED,
         .help = "the MLP width is now --mlp-width N (--width is an image width, as in render)"},
        {"--depth", NRF_OPT_RENAMED,
         .help = "the MLP depth is now --mlp-depth N (--depth is the depth-map switch of "
                 "render)"},
    };
    nrf_cmd cmd = NRF_CMD("train", train_usage, opts);
    /* the scene options, then the viewer's (--port, --host, --max-res, --target-fps) */
    nrf_opt scene_opts[NRF_SCENE_NOPTS + NRF_VIEWER_NOPTS];
    nrf_scene_opts(scene_opts, &sc);
    nrf_viewer_opt_entries(scene_opts + NRF_SCENE_NOPTS, &ta.vopts);
    cmd.extra = scene_opts;
    cmd.n_extra = NRF_SCENE_NOPTS + NRF_VIEWER_NOPTS;
    cmd.extra_heading = "scene options (how a capture is loaded; stored in the model), and the "
                        "viewer's (with --viewer):";
    int rc = nrf_opts_parse(&cmd, argc, argv);
    if (rc >= 0) return rc;
    ta.out_given = nrf_opts_seen(&cmd, "--out");
    static const char *vflags[] = {"--port", "--host", "--max-res", "--target-fps",
                                   "--viewer-share"};
    for (size_t i = 0; i < sizeof vflags / sizeof *vflags && !ta.viewer; i++)
        if (nrf_opts_seen(&cmd, vflags[i])) {
            fprintf(stderr, "nerfc train: %s goes with --viewer (see nerfc train --help)\n",
                    vflags[i]);
            return 2;
        }
    nrf_scene_args_apply(&sc, c);
    if ((nrf_opts_seen(&cmd, "--camera-lr") || nrf_opts_seen(&cmd, "--camera-warmup") ||
         nrf_opts_seen(&cmd, "--camera-barf")) &&
        !c->optimize_cameras && !ta.resume) {
        fprintf(stderr, "nerfc train: --camera-lr, --camera-warmup and --camera-barf go with "
                        "--optimize-cameras\n");
        return 2;
    }
    const nrf_model_ops *arch = nrf_model_arch(c->arch);
    if (c->optimize_cameras && arch && !arch->refines_cameras) {
        fprintf(stderr, "nerfc train: --optimize-cameras: the %s field does not refine cameras\n",
                c->arch);
        return 2;
    }
    if ((nrf_opts_seen(&cmd, "--filter-rounds") || nrf_opts_seen(&cmd, "--no-confidence") ||
         nrf_opts_seen(&cmd, "--filter-drop") || nrf_opts_seen(&cmd, "--confidence-reg") ||
         nrf_opts_seen(&cmd, "--inpaint-dir")) &&
        !ta.sup.remove_masked) {
        fprintf(stderr, "nerfc train: --filter-rounds, --filter-drop, --no-confidence, "
                        "--confidence-reg and --inpaint-dir go with --remove-masked\n");
        return 2;
    }
    if (!ta.data && !ta.resume) {
        fprintf(stderr, "nerfc train: --data DIR is required (see nerfc train --help)\n");
        return 2;
    }
    ta.opts = &cmd;
    ta.scene = &sc;
    return nrf_run_train(&ta);
}
