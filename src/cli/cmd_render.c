#include "cli/cli.h"

#include "core/fs.h"
#include "core/log.h"
#include "io/nrf.h"
#include "model/view.h"
#include "scene/load.h"

#include <omp.h>
#include <string.h>

static const char *render_help =
    "usage: nerfc render --model FILE (--data DIR [--split S] | --orbit N) --out DIR [options]\n"
    "\n"
    "Renders the cameras of a dataset split, or N views on a circle around the scene at the\n"
    "training cameras' mean distance and elevation, to OUT/NNNN.png.\n"
    "\n"
    "  --model FILE        model file (required)\n"
    "  --data DIR          dataset whose cameras to render\n"
    "  --split S           test|val|train (default test)\n"
    "  --downscale N       render dataset cameras at 1/N resolution (default: the model's\n"
    "                      training downscale)\n"
    "  --limit N           first N cameras only\n"
    "  --orbit N           N views on an orbit instead of dataset cameras\n"
    "  --width W --height H  image size (default: training resolution)\n"
    "  --background B      white|black (default white)\n"
    "  --depth             also write OUT/depth_NNNN.png (near bright, far dark)\n"
    "  --threads N         OpenMP threads\n"
    "  --out DIR           output folder (required)\n";

int nrf_cmd_render(int argc, char **argv) {
    const char *model = NULL, *data = NULL, *split = "test", *out = NULL, *str;
    long orbit = 0, width = 0, height = 0, downscale = 0, limit = 0;
    int depth = 0;
    nrf_background bgm = NRF_BG_WHITE;
    nrf_args a = {argc, argv, 0, "render"};
    const char *opt;
    nrf_status s = NRF_OK;
    while (s == NRF_OK && nrf_args_next(&a, &opt)) {
        long v;
        if (!strcmp(opt, "--help") || !strcmp(opt, "-h")) {
            fputs(render_help, stdout);
            return 0;
        } else if (!strcmp(opt, "--model"))
            s = nrf_args_value(&a, opt, &model);
        else if (!strcmp(opt, "--data"))
            s = nrf_args_value(&a, opt, &data);
        else if (!strcmp(opt, "--split"))
            s = nrf_args_value(&a, opt, &split);
        else if (!strcmp(opt, "--out"))
            s = nrf_args_value(&a, opt, &out);
        else if (!strcmp(opt, "--orbit"))
            s = nrf_args_int(&a, opt, 1, 100000, &orbit);
        else if (!strcmp(opt, "--width"))
            s = nrf_args_int(&a, opt, 1, 16384, &width);
        else if (!strcmp(opt, "--height"))
            s = nrf_args_int(&a, opt, 1, 16384, &height);
        else if (!strcmp(opt, "--downscale"))
            s = nrf_args_int(&a, opt, 1, 64, &downscale);
        else if (!strcmp(opt, "--limit"))
            s = nrf_args_int(&a, opt, 1, 1000000, &limit);
        else if (!strcmp(opt, "--depth"))
            depth = 1;
        else if (!strcmp(opt, "--threads")) {
            if ((s = nrf_args_int(&a, opt, 1, 1024, &v)) == NRF_OK) omp_set_num_threads((int)v);
        } else if (!strcmp(opt, "--background")) {
            if ((s = nrf_args_value(&a, opt, &str)) == NRF_OK &&
                (s = nrf_parse_background(str, &bgm)) == NRF_OK && bgm == NRF_BG_RANDOM)
                s = nrf_fail(NRF_ERR_ARG, "--background: rendering needs white or black");
        } else
            return nrf_cli_unknown("render", opt);
    }
    if (s != NRF_OK) return nrf_cli_error("render") + 1;
    if (!model || !out || (!data && !orbit) || (data && orbit)) {
        fprintf(stderr, "nerfc render: needs --model FILE, --out DIR and one of --data DIR or "
                        "--orbit N\n");
        return 2;
    }
    nrf_model m;
    if (nrf_model_load(&m, model, 256, 0) != NRF_OK) return nrf_cli_error("render");
    nrf_dataset ds = {0};
    int n = (int)orbit;
    if (data) {
        nrf_load_opts lo;
        nrf_load_opts_default(&lo);
        lo.split = split;
        lo.downscale = downscale > 0 ? (int)downscale : m.cfg.downscale > 0 ? m.cfg.downscale : 1;
        lo.limit = (int)limit;
        lo.near = m.near;
        lo.far = m.far;
        nrf_cli_load_opts(&m.cfg, &lo);
        if (nrf_dataset_load(&ds, data, &lo) != NRF_OK) {
            nrf_model_free(&m);
            return nrf_cli_error("render");
        }
        n = ds.n;
    }
    if (nrf_mkdirs(out) != NRF_OK) {
        nrf_model_free(&m);
        nrf_dataset_free(&ds);
        return nrf_cli_error("render");
    }
    float bg[3];
    nrf_background_rgb(bgm, bg);
    nrf_view_buffers vb = {0};
    int rc = 0;
    double t0 = nrf_now();
    for (int k = 0; k < n && rc == 0; k++) {
        nrf_camera cam;
        if (data) {
            cam = ds.cams[k];
            if (width > 0 || height > 0) {
                int w = width > 0 ? (int)width : cam.w, h = height > 0 ? (int)height : cam.h;
                cam.fx *= (float)w / cam.w;
                cam.fy *= (float)h / cam.h;
                cam.cx *= (float)w / cam.w;
                cam.cy *= (float)h / cam.h;
                cam.w = w;
                cam.h = h;
            }
        } else {
            int w = width > 0 ? (int)width : (m.views.w > 0 ? m.views.w : 400);
            int h = height > 0 ? (int)height : (m.views.h > 0 ? m.views.h : w);
            nrf_orbit_camera(&m, k, n, w, h, &cam);
        }
        char name[64], path[4200];
        if (nrf_render_view(&m, &cam, bg, &vb) != NRF_OK) {
            rc = nrf_cli_error("render");
            break;
        }
        snprintf(name, sizeof name, "%04d.png", k);
        if (nrf_path_join(path, sizeof path, out, name) != NRF_OK ||
            nrf_write_rgb_png(path, vb.rgb, cam.w, cam.h) != NRF_OK) {
            rc = nrf_cli_error("render");
            break;
        }
        if (depth) {
            snprintf(name, sizeof name, "depth_%04d.png", k);
            if (nrf_path_join(path, sizeof path, out, name) != NRF_OK ||
                nrf_write_depth_png(path, vb.depth, vb.opacity, cam.w, cam.h, m.near, m.far) !=
                    NRF_OK) {
                rc = nrf_cli_error("render");
                break;
            }
        }
        nrf_progress(k + 1 == n, "render %d/%d  %.2f s/view", k + 1, n, (nrf_now() - t0) / (k + 1));
    }
    nrf_progress_end();
    if (rc == 0) nrf_log("wrote %d views to %s in %.1fs", n, out, nrf_now() - t0);
    nrf_view_buffers_free(&vb);
    nrf_dataset_free(&ds);
    nrf_model_free(&m);
    return rc;
}

int nrf_cmd_info(int argc, char **argv) {
    if (argc == 1 && (!strcmp(argv[0], "--help") || !strcmp(argv[0], "-h"))) {
        fputs("usage: nerfc info FILE\n\nPrints a model file's version, metadata (including the "
              "full training config)\nand tensor directory.\n",
              stdout);
        return 0;
    }
    if (argc != 1) {
        fprintf(stderr, "nerfc info: expects exactly one FILE (see nerfc info --help)\n");
        return 2;
    }
    nrf_mf *r;
    if (nrf_mf_open(&r, argv[0]) != NRF_OK) return nrf_cli_error("info");
    nrf_mf_print(r, stdout);
    nrf_mf_close(r);
    return 0;
}
