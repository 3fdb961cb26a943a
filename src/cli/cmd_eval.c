#include "cli/cli.h"

#include "core/dist.h"
#include "core/fs.h"
#include "core/log.h"
#include "eval/appearance_fit.h"
#include "eval/metrics.h"
#include "eval/report.h"
#include "model/view.h"
#include "scene/extras.h"
#include "scene/load.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

/* Views named as the worst in the log and the JSON. */
#define EVAL_WORST 5

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Median of v[0..n). */
static double median(double *v, int n) {
    if (n <= 0) return 0;
    double *t = malloc(sizeof(double) * (size_t)n);
    if (!t) return 0;
    memcpy(t, v, sizeof(double) * (size_t)n);
    qsort(t, (size_t)n, sizeof(double), cmp_double);
    double m = n % 2 ? t[n / 2] : 0.5 * (t[n / 2 - 1] + t[n / 2]);
    free(t);
    return m;
}

static const char *background_name(nrf_background bg) {
    return bg == NRF_BG_BLACK ? "black" : bg == NRF_BG_WHITE ? "white" : "random";
}

/* nrf_run_eval, plus the HTML report when report is non-NULL. */
static int run_eval(nrf_eval_args *ea, const char *report) {
    const char *cmd = "eval";
    if (ea->json) nrf_log_set_quiet(1);
    if (report) { /* an unwritable report path fails now, not after rendering everything */
        struct stat st;
        if (stat(report, &st) == 0 && S_ISDIR(st.st_mode)) {
            nrf_fail(NRF_ERR_ARG, "--report %s: is a directory", report);
            return nrf_cli_error(cmd);
        }
        nrf_atomic_file af;
        if (nrf_atomic_open(&af, report) != NRF_OK) return nrf_cli_error(cmd);
        nrf_atomic_abort(&af);
    }
    nrf_model m;
    if (nrf_model_load(&m, ea->model, 256, 0) != NRF_OK) return nrf_cli_error(cmd);
    if (nrf_cli_check_scene(ea->scene, &m, ea->model) != NRF_OK) {
        nrf_model_free(&m);
        return nrf_cli_error(cmd);
    }
    nrf_load_opts lo;
    nrf_cli_model_load_opts(&m, ea->model, ea->split, ea->downscale, &lo);
    lo.limit = ea->limit;
    nrf_dataset ds;
    if (nrf_cli_load_dataset(&ds, ea->data, &lo) != NRF_OK) {
        nrf_model_free(&m);
        return nrf_cli_error(cmd);
    }
    if (ea->out && nrf_mkdirs(ea->out) != NRF_OK) {
        nrf_model_free(&m);
        nrf_dataset_free(&ds);
        return nrf_cli_error(cmd);
    }
    float bg[3];
    nrf_background_rgb(ea->bg, bg);
    nrf_view_buffers vb = {0};
    size_t maxpix = 0;
    for (int k = 0; k < ds.n; k++)
        if ((size_t)ds.cams[k].w * ds.cams[k].h > maxpix)
            maxpix = (size_t)ds.cams[k].w * ds.cams[k].h;
    float *gt = malloc(sizeof(float) * 3 * maxpix);
    /* --appearance-fit: codes fitted on the left half of each view, the right half scored */
    nrf_appearance *app = nrf_model_appearance(&m);
    int fit = ea->appearance_fit;
    nrf_fit_opts fo;
    nrf_fit_opts_default(&fo);
    fo.seed = m.cfg.seed;
    float *crop = fit ? malloc(sizeof(float) * 6 * maxpix) : NULL;
    double fit_seconds = 0;
    size_t nimg = ds.n > 0 ? (size_t)ds.n : 1;
    double *psnr = calloc(nimg, sizeof(double)), *ssim = calloc(nimg, sizeof(double));
    double *secs = calloc(nimg, sizeof(double));
    /* per view: inside and outside the mask, depth over the whole view and inside the mask */
    enum { R_PIN, R_SIN, R_POUT, R_SOUT, R_FRAC, R_L1, R_L2, R_L1IN, R_L2IN, R_N };
    double *reg = malloc(sizeof(double) * R_N * nimg);
    uint8_t *sel = malloc(2 * maxpix + 1);
    int regions = ea->mask_region && ds.mask, depths = ds.depth != NULL;
    if (ea->mask_region && !ds.mask)
        nrf_log("warning: --mask-region: the %s views have no masks (mask_path): scoring whole "
                "views",
                ea->split);
    nrf_report_shots shots;
    nrf_report_shots_init(&shots);
    int rc = 0;
    double seconds = 0, sum_p = 0, sum_s = 0;
    if (!gt || !psnr || !ssim || !secs || !reg || !sel || (fit && !crop)) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory");
        rc = nrf_cli_error(cmd);
    }
    /* a job of several ranks: view k is rank k mod N's; the scores are summed to every rank
     * afterwards (each view's on one rank, zero on the others) */
    int rank = nrf_dist_rank(), N = nrf_dist_size();
    if (rc == 0 && N > 1 && report) {
        nrf_fail(NRF_ERR_ARG, "--report: run on one process (the report's images stay local)");
        rc = nrf_cli_error(cmd);
    }
    for (int k = 0; k < ds.n && rc == 0; k++) {
        if (k % N != rank) continue;
        const nrf_camera *cam = &ds.cams[k];
        for (int y = 0; y < cam->h; y++)
            for (int x = 0; x < cam->w; x++)
                nrf_dataset_pixel(&ds, k, x, y, bg, gt + 3 * ((size_t)y * cam->w + x));
        if (fit && app) {
            double tf = nrf_now();
            if (nrf_appearance_fit(&m, cam, gt, bg, k, &fo, NULL) != NRF_OK) {
                rc = nrf_cli_error(cmd);
                break;
            }
            fit_seconds += nrf_now() - tf;
        }
        double t0 = nrf_now();
        nrf_status vs = nrf_render_view(&m, cam, bg, &vb);
        if (app) nrf_appearance_set_code(app, NULL); /* the next view starts at the mean again */
        if (vs != NRF_OK) {
            rc = nrf_cli_error(cmd);
            break;
        }
        secs[k] = nrf_now() - t0;
        seconds += secs[k];
        const float *sr = vb.rgb, *sg = gt;
        int sw = cam->w;
        if (fit) { /* the right half only */
            int x0 = nrf_fit_split(cam->w);
            sw = cam->w - x0;
            nrf_image_columns(crop, vb.rgb, cam->w, cam->h, x0);
            nrf_image_columns(crop + 3 * maxpix, gt, cam->w, cam->h, x0);
            sr = crop, sg = crop + 3 * maxpix;
        }
        psnr[k] = nrf_psnr(sr, sg, sw, cam->h);
        ssim[k] = nrf_ssim(sr, sg, sw, cam->h);
        size_t np = (size_t)cam->w * cam->h, b0 = ds.offset[k] / 4;
        double *rk = reg + R_N * (size_t)k;
        for (int q = 0; q < R_N; q++) rk[q] = NAN;
        uint8_t *in = sel, *outside = sel + maxpix;
        size_t n_in = 0;
        for (size_t i = 0; i < np; i++) {
            in[i] = regions && ds.mask[b0 + i] == 0;
            outside[i] = !in[i];
            n_in += in[i];
        }
        if (regions && !fit) { /* the thesis's protocol: metrics inside the mask only */
            rk[R_FRAC] = (double)n_in / (double)np;
            if (n_in) rk[R_PIN] = nrf_psnr_region(vb.rgb, gt, cam->w, cam->h, in);
            if (n_in) rk[R_SIN] = nrf_ssim_region(vb.rgb, gt, cam->w, cam->h, in);
            if (n_in < np) rk[R_POUT] = nrf_psnr_region(vb.rgb, gt, cam->w, cam->h, outside);
            if (n_in < np) rk[R_SOUT] = nrf_ssim_region(vb.rgb, gt, cam->w, cam->h, outside);
        }
        if (depths) { /* z-depth errors in the dataset's units where the data has depth */
            double s1 = 0, s2 = 0, i1 = 0, i2 = 0;
            size_t c_all = 0, c_in = 0;
            float per = ds.depth_scale > 0 ? ds.depth_scale : 1.0f;
            for (int y = 0; y < cam->h; y++)
                for (int x = 0; x < cam->w; x++) {
                    size_t i = (size_t)y * cam->w + x;
                    float t = ds.depth[b0 + i];
                    if (!(t > 0)) continue;
                    double e =
                        (vb.depth[i] - t) / (nrf_camera_ray_len(cam, x + 0.5f, y + 0.5f) * per);
                    s1 += fabs(e), s2 += e * e, c_all++;
                    if (in[i]) i1 += fabs(e), i2 += e * e, c_in++;
                }
            if (c_all) rk[R_L1] = s1 / c_all, rk[R_L2] = s2 / c_all;
            if (c_in) rk[R_L1IN] = i1 / c_in, rk[R_L2IN] = i2 / c_in;
        }
        sum_p += psnr[k];
        sum_s += ssim[k];
        if (report && nrf_report_shots_offer(&shots, k, psnr[k], sr, sg, sw, cam->h) != NRF_OK) {
            rc = nrf_cli_error(cmd);
            break;
        }
        if (ea->out) {
            char name[64], path[4200];
            snprintf(name, sizeof name, NRF_VIEW_PNG, k);
            if (nrf_path_join(path, sizeof path, ea->out, name) != NRF_OK ||
                nrf_write_rgb_png(path, vb.rgb, cam->w, cam->h) != NRF_OK) {
                rc = nrf_cli_error(cmd);
                break;
            }
        }
        if (!ea->json)
            nrf_progress(k + 1 == ds.n, "eval %d/%d  psnr %.2f  ssim %.4f  (mean %.2f dB)", k + 1,
                         ds.n, psnr[k], ssim[k], sum_p / (k + 1));
    }
    nrf_progress_end();
    if (rc == 0 && N > 1) {
        /* each view's figures live on one rank: zero on the others; a region figure a view
         * does not have (NaN) travels as a zero with a zero presence */
        double *has = calloc(R_N * (size_t)ds.n + 1, sizeof(double));
        if (!has) {
            nrf_fail(NRF_ERR_NOMEM, "out of memory");
            rc = nrf_cli_error(cmd);
        }
        for (int k = 0; k < ds.n && has; k++)
            for (int q = 0; q < R_N; q++) {
                size_t i = R_N * (size_t)k + q;
                if (k % N == rank && !isnan(reg[i]))
                    has[i] = 1;
                else
                    reg[i] = 0;
            }
        if (has &&
            (nrf_dist_sum(psnr, ds.n) != NRF_OK || nrf_dist_sum(ssim, ds.n) != NRF_OK ||
             nrf_dist_sum(secs, ds.n) != NRF_OK || nrf_dist_sum(&fit_seconds, 1) != NRF_OK ||
             nrf_dist_sum(reg, R_N * ds.n) != NRF_OK || nrf_dist_sum(has, R_N * ds.n) != NRF_OK))
            rc = nrf_cli_error(cmd);
        for (size_t i = 0; has && i < R_N * (size_t)ds.n; i++)
            if (!(has[i] > 0)) reg[i] = NAN;
        free(has);
        sum_p = sum_s = seconds = 0;
        for (int k = 0; k < ds.n; k++) sum_p += psnr[k], sum_s += ssim[k], seconds += secs[k];
        if (rank > 0) ea->json = 0; /* one answer: rank 0's */
    }
    double rmean[R_N];
    for (int q = 0; q < R_N; q++) { /* the mean over the views that have the figure */
        double acc = 0;
        int cnt = 0;
        for (int k = 0; k < ds.n && rc == 0; k++)
            if (!isnan(reg[R_N * (size_t)k + q])) acc += reg[R_N * (size_t)k + q], cnt++;
        rmean[q] = cnt ? acc / cnt : NAN;
    }
    if (rc == 0) {
        ea->psnr = sum_p / ds.n;
        ea->ssim = sum_s / ds.n;
        ea->psnr_in = rmean[R_PIN], ea->ssim_in = rmean[R_SIN];
        ea->psnr_out = rmean[R_POUT], ea->ssim_out = rmean[R_SOUT], ea->mask_frac = rmean[R_FRAC];
        ea->depth_l1 = rmean[R_L1], ea->depth_l2 = rmean[R_L2];
        ea->depth_l1_in = rmean[R_L1IN], ea->depth_l2_in = rmean[R_L2IN];
    }
    if (rc == 0 && report) {
        nrf_report_view *views = malloc(sizeof(nrf_report_view) * nimg);
        nrf_status rs = views ? NRF_OK : nrf_fail(NRF_ERR_NOMEM, "out of memory");
        if (views) {
            for (int k = 0; k < ds.n; k++)
                views[k] =
                    (nrf_report_view){k, psnr[k], ssim[k], secs[k], ds.names ? ds.names[k] : NULL};
            nrf_report r = {0};
            r.model_path = ea->model;
            r.data_path = ea->data;
            r.split = ea->split;
            r.background = background_name(ea->bg);
            r.width = ds.n > 0 ? ds.cams[0].w : 0;
            r.height = ds.n > 0 ? ds.cams[0].h : 0;
            r.psnr = ea->psnr;
            r.ssim = ea->ssim;
            r.seconds = seconds;
            r.n_views = ds.n;
            r.views = views;
            r.shots = &shots;
            rs = nrf_report_write(report, &r);
            free(views);
        }
        if (rs != NRF_OK)
            rc = nrf_cli_error(cmd);
        else
            nrf_log("wrote the report %s", report);
    }
    /* the views by PSNR, lowest first: the worst are named in the log and the JSON */
    int *order = rc == 0 ? malloc(sizeof(int) * (size_t)(ds.n > 0 ? ds.n : 1)) : NULL;
    int nworst = 0;
    if (rc == 0 && !order) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory");
        rc = nrf_cli_error(cmd);
    }
    if (order) {
        for (int k = 0; k < ds.n; k++) order[k] = k;
        for (int i = 1; i < ds.n; i++) /* insertion sort: a few hundred views at most */
            for (int j = i; j > 0 && psnr[order[j]] < psnr[order[j - 1]]; j--) {
                int t = order[j];
                order[j] = order[j - 1];
                order[j - 1] = t;
            }
        nworst = ds.n < EVAL_WORST ? ds.n : EVAL_WORST;
    }
    if (rc == 0) {
        if (ea->json) {
            cJSON *o = cJSON_CreateObject();
            cJSON_AddNumberToObject(o, "psnr", ea->psnr);
            cJSON_AddNumberToObject(o, "ssim", ea->ssim);
            cJSON_AddNumberToObject(o, "n_images", ds.n);
            cJSON_AddNumberToObject(o, "seconds", seconds);
            cJSON_AddNumberToObject(o, "render_seconds_median", median(secs, ds.n));
            /* which pixels were scored, and how codes were chosen */
            cJSON_AddStringToObject(o, "protocol", fit ? "appearance-fit" : "full");
            if (fit) {
                cJSON *f = cJSON_AddObjectToObject(o, "appearance_fit");
                cJSON_AddBoolToObject(f, "codes", app != NULL);
                cJSON_AddStringToObject(f, "fitted_on", "left half: x < floor(W/2)");
                cJSON_AddStringToObject(f, "scored_on", "right half: x >= floor(W/2)");
                cJSON_AddNumberToObject(f, "iterations", app ? fo.iterations : 0);
                cJSON_AddNumberToObject(f, "rays_per_iteration", app ? fo.rays : 0);
                cJSON_AddNumberToObject(f, "lr", app ? fo.lr : 0);
                cJSON_AddNumberToObject(f, "seed", (double)fo.seed);
                cJSON_AddNumberToObject(f, "seconds", fit_seconds);
            }
            if (app) cJSON_AddNumberToObject(o, "appearance", app->dim);
            if (depths) {
                cJSON_AddNumberToObject(o, "depth_l1", ea->depth_l1);
                cJSON_AddNumberToObject(o, "depth_l2", ea->depth_l2);
            }
            if (regions && !fit) {
                cJSON *r = cJSON_AddObjectToObject(o, "mask_region");
                cJSON_AddNumberToObject(r, "psnr", ea->psnr_in);
                cJSON_AddNumberToObject(r, "ssim", ea->ssim_in);
                cJSON_AddNumberToObject(r, "psnr_outside", ea->psnr_out);
                cJSON_AddNumberToObject(r, "ssim_outside", ea->ssim_out);
                cJSON_AddNumberToObject(r, "pixel_fraction", ea->mask_frac);
                if (depths) {
                    cJSON_AddNumberToObject(r, "depth_l1", ea->depth_l1_in);
                    cJSON_AddNumberToObject(r, "depth_l2", ea->depth_l2_in);
                }
            }
            cJSON *worst = cJSON_AddArrayToObject(o, "worst");
            for (int j = 0; j < nworst; j++) {
                cJSON *e = cJSON_CreateObject();
                char nb[32];
                cJSON_AddNumberToObject(e, "index", order[j]);
                cJSON_AddStringToObject(e, "name", nrf_dataset_name(&ds, order[j], nb, sizeof nb));
                cJSON_AddNumberToObject(e, "psnr", psnr[order[j]]);
                cJSON_AddNumberToObject(e, "ssim", ssim[order[j]]);
                cJSON_AddItemToArray(worst, e);
            }
            cJSON_AddNumberToObject(o, "psnr_min", ds.n > 0 ? psnr[order[0]] : 0);
            cJSON *arr = cJSON_AddArrayToObject(o, "per_image");
            for (int k = 0; k < ds.n; k++) {
                cJSON *e = cJSON_CreateObject();
                char nb[32];
                cJSON_AddNumberToObject(e, "index", k);
                cJSON_AddStringToObject(e, "name", nrf_dataset_name(&ds, k, nb, sizeof nb));
                cJSON_AddNumberToObject(e, "psnr", psnr[k]);
                cJSON_AddNumberToObject(e, "ssim", ssim[k]);
                cJSON_AddNumberToObject(e, "render_seconds", secs[k]);
                const double *rk = reg + R_N * (size_t)k;
                if (regions && !fit && !isnan(rk[R_PIN]))
                    cJSON_AddNumberToObject(e, "psnr_mask_region", rk[R_PIN]);
                if (depths && !isnan(rk[R_L1])) cJSON_AddNumberToObject(e, "depth_l1", rk[R_L1]);
                cJSON_AddItemToArray(arr, e);
            }
            char *txt = cJSON_PrintUnformatted(o);
            printf("%s\n", txt);
            free(txt);
            cJSON_Delete(o);
        } else {
            nrf_log(
                "%s split: %d views of %dx%d  PSNR %.2f dB  SSIM %.4f  render %.2fs (median %.3f "
                "s/view)",
                ea->split, ds.n, ds.cams[0].w, ds.cams[0].h, ea->psnr, ea->ssim, seconds,
                median(secs, ds.n));
            char line[1024] = "";
            for (int j = 0; j < nworst; j++) {
                char nb[32], item[160];
                snprintf(item, sizeof item, "%s%s %.2f dB", j ? ", " : "",
                         nrf_dataset_name(&ds, order[j], nb, sizeof nb), psnr[order[j]]);
                strncat(line, item, sizeof line - strlen(line) - 1);
            }
            nrf_log("worst %s views: %s", ea->split, line);
            if (regions && !fit)
                nrf_log("inside the masks (%.1f%% of the pixels): PSNR %.2f dB  SSIM %.4f%s; "
                        "outside: PSNR %.2f dB  SSIM %.4f",
                        100 * ea->mask_frac, ea->psnr_in, ea->ssim_in, "", ea->psnr_out,
                        ea->ssim_out);
            if (depths)
                nrf_log("depth (z, dataset units): L1 %.4f  L2 %.5f%s", ea->depth_l1, ea->depth_l2,
                        "");
            if (regions && depths)
                nrf_log("depth inside the masks: L1 %.4f  L2 %.5f", ea->depth_l1_in,
                        ea->depth_l2_in);
            if (fit)
                nrf_log("scored on the right half of each view%s",
                        app ? " (a code fitted to the left half; NeRF-W protocol)"
                            : " (the model has no appearance codes: nothing fitted)");
        }
    }
    free(order);
    nrf_report_shots_free(&shots);
    free(crop);
    free(gt);
    free(psnr);
    free(ssim);
    free(secs);
    free(reg);
    free(sel);
    nrf_view_buffers_free(&vb);
    nrf_dataset_free(&ds);
    nrf_model_free(&m);
    return rc;
}

int nrf_run_eval(nrf_eval_args *ea) {
    return run_eval(ea, NULL);
}

nrf_status nrf_cli_check_scene(const nrf_scene_args *sc, const nrf_model *m, const char *path) {
    char msg[2048] = "";
    if (sc && nrf_scene_args_contradictions(sc, &m->cfg, "model's", msg, sizeof msg) > 0)
        return nrf_fail(NRF_ERR_ARG,
                        "%s: %s (the scene options are stored in the model; leave "
                        "them out to use the model's)",
                        path, msg);
    return NRF_OK;
}

static const char *eval_usage =
    "usage: nerfc eval (--model FILE | --baked DIR) --data DIR [options]\n"
    "\n"
    "Renders every view of a split and reports PSNR and SSIM against the ground truth,\n"
    "composited on the evaluation background (white by default, as the NeRF protocol).\n"
    "\n";

int nrf_cmd_eval(int argc, char **argv) {
    const char *report = NULL;
    nrf_eval_args ea;
    memset(&ea, 0, sizeof ea);
    ea.split = "test";
    ea.downscale = 0;
    ea.bg = NRF_BG_WHITE;
    int threads = 0;
    const char *baked = NULL;
    nrf_scene_args sc;
    nrf_scene_args_init(&sc);
    nrf_opt opts[] = {
        {"--model", NRF_OPT_PATH, &ea.model, .help = "model file (required, unless --baked)"},
        {"--baked", NRF_OPT_PATH, &baked,
         .help = "a baked asset (nerfc export baked: its folder or baked.nrf) instead\n"
                 "of --model"},
        {"--data", NRF_OPT_DATA, &ea.data,
         .help = "dataset folder, or its transforms.json (required)"},
        {"--split", NRF_OPT_CHOICE, &ea.split, .meta = "S", .choices = NRF_SPLITS,
         .help = "train|val|test|all (default test)"},
        {"--downscale", NRF_OPT_INT, &ea.downscale, 1, 64,
         .help = "evaluate at 1/N resolution (default: the model's training downscale)"},
        {"--limit", NRF_OPT_INT, &ea.limit, 1, 1000000, .help = "first N views only"},
        {"--background", NRF_OPT_CUSTOM, &ea.bg, .meta = "B", .parse = nrf_opt_background_wb,
         .help = "white|black (default white)"},
        {"--threads", NRF_OPT_INT, &threads, 1, 1024, .help = "OpenMP threads"},
        {"--json", NRF_OPT_FLAG, &ea.json,
         .help = "print one JSON object on stdout and nothing else"},
        {"--out", NRF_OPT_PATH, &ea.out, .meta = "DIR",
         .help = "also write the rendered views as OUT/NNNN.png (as render --out)"},
        {"--appearance-fit", NRF_OPT_FLAG, &ea.appearance_fit,
         .help = "NeRF-W protocol: per view, fit an appearance code (from the mean\n"
                 "code, the model frozen: 64 Adam steps of 1024 rays, lr 0.02, seeded)\n"
                 "to the left half of the pixels and score the right half only (a\n"
                 "model without codes: the right half, nothing fitted)"},
        {"--mask-region", NRF_OPT_FLAG, &ea.mask_region,
         .help = "also score inside each view's mask only (mask_path: where a removed\n"
                 "object was; PSNR, SSIM and depth L1/L2 there) and outside it"},
        {"--report", NRF_OPT_PATH, &report,
         .help = "also write a self-contained HTML report: summary, per-view table,\n"
                 "worst and best views with error images, training curves from the\n"
                 "metrics.jsonl next to the model"},
    };
    nrf_cmd cmd = NRF_CMD("eval", eval_usage, opts);
    nrf_opt scene_opts[NRF_SCENE_NOPTS];
    nrf_scene_opts(scene_opts, &sc);
    cmd.extra = scene_opts;
    cmd.n_extra = NRF_SCENE_NOPTS;
    cmd.extra_heading = "scene options (accepted where they agree with the model's stored ones):";
    int rc = nrf_opts_parse(&cmd, argc, argv);
    if (rc >= 0) return rc;
    if (threads > 0) omp_set_num_threads(threads);
    char bpath[4096];
    if (nrf_cli_model_or_baked("eval", &ea.model, baked, bpath, sizeof bpath)) return 2;
    if (!ea.model || !ea.data) {
        fprintf(stderr, "nerfc eval: --model FILE (or --baked DIR) and --data DIR are required\n");
        return 2;
    }
    ea.scene = &sc;
    return run_eval(&ea, report);
}
