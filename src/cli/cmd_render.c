#include "cli/cli.h"

#include "core/dist.h"
#include "core/fs.h"
#include "core/log.h"
#include "io/nrf.h"
#include "io/video.h"
#include "model/paths.h"
#include "model/view.h"
#include "scene/frame.h"
#include "scene/load.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <omp.h>
#include <signal.h>
#include <stdint.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

static const char *render_usage =
    "usage: nerfc render (--model FILE | --baked DIR) CAMERAS (--out DIR | --video FILE) "
    "[options]\n"
    "\n"
    "Renders a dataset's cameras or a camera path to OUT/NNNN.png and/or a video.\n"
    "\n";

/* A fatal signal during a video: stop the encoder, remove its temporary, die of the signal. */
static void on_fatal_signal(int sig) {
    nrf_video_signal_cleanup();
    signal(sig, SIG_DFL);
    raise(sig);
}

/* --- the command ------------------------------------------------------------------------- */

static nrf_status write_outputs(const char *out, int k, const nrf_camera *cam,
                                const nrf_view_buffers *vb, int depth, int opacity,
                                const nrf_model *m, float dscale) {
    char name[64], path[4200];
    snprintf(name, sizeof name, NRF_VIEW_PNG, k);
    NRF_TRY(nrf_path_join(path, sizeof path, out, name));
    NRF_TRY(nrf_write_rgb_png(path, vb->rgb, cam->w, cam->h));
    if (depth) {
        snprintf(name, sizeof name, "depth_%04d.png", k);
        NRF_TRY(nrf_path_join(path, sizeof path, out, name));
        NRF_TRY(nrf_write_depth16_png(path, vb->depth, vb->opacity, cam->w, cam->h, dscale));
        snprintf(name, sizeof name, "depth_%04d_preview.png", k);
        NRF_TRY(nrf_path_join(path, sizeof path, out, name));
        NRF_TRY(nrf_write_depth_preview_png(path, vb->depth, vb->opacity, cam->w, cam->h, m->near,
                                            m->far));
    }
    if (opacity) {
        snprintf(name, sizeof name, "opacity_%04d.png", k);
        NRF_TRY(nrf_path_join(path, sizeof path, out, name));
        NRF_TRY(nrf_write_opacity_png(path, vb->opacity, cam->w, cam->h));
    }
    return NRF_OK;
}

int nrf_cmd_render(int argc, char **argv) {
    const char *model = NULL, *data = NULL, *split = NULL, *out = NULL;
    const char *cam_path = NULL, *video = NULL, *dataparser = NULL, *frame = NULL;
    int orbit = 0, spiral_n = 0, interp = 0, width = 0, height = 0, downscale = 0, limit = 0;
    int threads = 0;
    const char *baked = NULL;
    char bpath[4096];
    double radius = 0, elev_deg = 0, fps = 0;
    int depth = 0, opacity = 0;
    nrf_background bgm = NRF_BG_WHITE;
    nrf_scene_args sc;
    nrf_scene_args_init(&sc);
    nrf_opt opts[] = {
        {"--model", NRF_OPT_PATH, &model, .help = "model file (required, unless --baked)"},
        {"--baked", NRF_OPT_PATH, &baked,
         .help = "a baked asset (nerfc export baked: its folder or baked.nrf) instead\n"
                 "of --model, rendered by the baked CPU renderer"},
        {"cameras (one of):", NRF_OPT_SECTION, .help = "cameras (one of):"},
        {"--data", NRF_OPT_DATA, &data,
         .help = "the cameras of a dataset split (--split, --limit, --downscale)"},
        {"--orbit", NRF_OPT_INT, &orbit, 1, 100000,
         .help = "N views on a circle around the scene's up axis (+z), looking at the\n"
                 "centre, at the training cameras' mean distance and elevation"},
        {"--radius", NRF_OPT_DOUBLE, &radius, 1e-6, 1e9, "R",
         .help = "with --orbit: orbit distance from the centre instead"},
        {"--elevation", NRF_OPT_DOUBLE, &elev_deg, -89.999, 89.999, "DEG",
         .help = "with --orbit: orbit elevation in degrees instead"},
        {"--spiral", NRF_OPT_INT, &spiral_n, 1, 100000,
         .help = "N views on an LLFF-style spiral (2 turns) around the mean training\n"
                 "pose, looking at the focus of the optical axes; radii from the 90th\n"
                 "percentile of the camera offsets. Reads the training cameras of\n"
                 "--data DIR when given, else spirals around the model's mean camera"},
        {"--interpolate", NRF_OPT_INT, &interp, 1, 100000,
         .help = "N views on a smooth path through the cameras of --data DIR (split\n"
                 "train unless --split), in file order: Catmull-Rom positions,\n"
                 "slerped rotations"},
        {"--camera-path", NRF_OPT_PATH, &cam_path,
         .help = "a nerfstudio camera_path.json: every entry of \"camera_path\" at\n"
                 "render_width x render_height; poses in the dataset's coordinates"},
        {"--dataparser-transforms", NRF_OPT_PATH, &dataparser,
         .help = "the camera path is in nerfstudio's normalised frame (made in its\n"
                 "viewer): FILE (the dataset's dataparser_transforms.json, its\n"
                 "\"transform\" and \"scale\") brings it into the dataset's"},
        {"options:", NRF_OPT_SECTION, .help = "options:"},
        {"--split", NRF_OPT_CHOICE, &split, .meta = "S", .choices = NRF_SPLITS,
         .help = "train|val|test|all (default test; train for --spiral/--interpolate)"},
        {"--downscale", NRF_OPT_INT, &downscale, 1, 64,
         .help = "load dataset cameras at 1/N resolution (default: the model's\n"
                 "training downscale)"},
        {"--limit", NRF_OPT_INT, &limit, 1, 1000000, .help = "first N dataset cameras only"},
        {"--width", NRF_OPT_INT, &width, 1, 16384, "W",
         .help = "image width (default: the cameras'; alone it keeps the aspect)"},
        {"--height", NRF_OPT_INT, &height, 1, 16384, "H",
         .help = "image height (default: the cameras'; alone it keeps the aspect)"},
        {"--background", NRF_OPT_CUSTOM, &bgm, .meta = "B", .parse = nrf_opt_background_wb,
         .help = "white|black (default white)"},
        {"--depth", NRF_OPT_FLAG, &depth,
         .help = "also write OUT/depth_NNNN.png (16-bit, value = round(depth / scale),\n"
                 "0 = no surface, scale in OUT/depth_scale.json) and\n"
                 "OUT/depth_NNNN_preview.png (turbo colour map, near warm, far cool)"},
        {"--opacity", NRF_OPT_FLAG, &opacity,
         .help = "also write OUT/opacity_NNNN.png (8-bit grey)"},
        {"--video", NRF_OPT_PATH, &video,
         .help = "encode the frames to FILE (H.264 .mp4) with ffmpeg; --out then\n"
                 "becomes optional"},
        {"--fps", NRF_OPT_DOUBLE, &fps, 1e-3, 1000, "F",
         .help = "video frame rate (default: the camera path's, else 30)"},
        {"--frame", NRF_OPT_CHOICE, &frame, .meta = "F", .choices = NRF_FRAMES,
         .help = "input (default): camera-path poses and depth maps are in the\n"
                 "dataset's own coordinates; model: in the model's normalised frame"},
        {"--threads", NRF_OPT_INT, &threads, 1, 1024, .help = "OpenMP threads"},
        {"--out", NRF_OPT_PATH, &out, .meta = "DIR",
         .help = "folder for the PNG frames (NNNN.png, as eval --out)"},
    };
    nrf_cmd cmd = NRF_CMD("render", render_usage, opts);
    nrf_opt scene_opts[NRF_SCENE_NOPTS];
    nrf_scene_opts(scene_opts, &sc);
    cmd.extra = scene_opts;
    cmd.n_extra = NRF_SCENE_NOPTS;
    cmd.extra_heading = "scene options (accepted where they agree with the model's stored ones):";
    int prc = nrf_opts_parse(&cmd, argc, argv);
    if (prc >= 0) return prc;
    int has_radius = nrf_opts_seen(&cmd, "--radius"), has_elev = nrf_opts_seen(&cmd, "--elevation");
    int model_frame = frame && !strcmp(frame, "model");
    if (threads > 0) omp_set_num_threads(threads);
    const char *paths[4] = {"--orbit", "--spiral", "--interpolate", "--camera-path"};
    int given[4] = {orbit > 0, spiral_n > 0, interp > 0, cam_path != NULL}, n_paths = 0, first = -1;
    for (int i = 0; i < 4; i++)
        if (given[i]) {
            if (first >= 0) {
                fprintf(stderr, "nerfc render: %s and %s exclude each other\n", paths[first],
                        paths[i]);
                return 2;
            }
            first = i, n_paths++;
        }
    if (nrf_cli_model_or_baked("render", &model, baked, bpath, sizeof bpath)) return 2;
    const char *err = NULL;
    if (!model)
        err = "needs --model FILE (or --baked DIR)";
    else if (!out && !video)
        err = "needs --out DIR (or --video FILE)";
    else if (!data && n_paths == 0)
        err = "needs cameras: --data DIR, --orbit N, --spiral N, --interpolate N or "
              "--camera-path FILE";
    else if (data && (orbit || cam_path))
        err = orbit ? "--orbit does not take --data (--data alone renders the dataset's cameras)"
                    : "--camera-path does not take --data";
    else if (interp && !data)
        err = "--interpolate needs --data DIR (the cameras to pass through)";
    else if ((has_radius || has_elev) && !orbit)
        err = "--radius and --elevation go with --orbit";
    else if ((depth || opacity) && !out)
        err = "--depth and --opacity write PNGs: they need --out DIR";
    else if (fps > 0 && !video)
        err = "--fps goes with --video";
    else if (dataparser && !cam_path)
        err = "--dataparser-transforms goes with --camera-path";
    else if (dataparser && model_frame)
        err = "--dataparser-transforms brings poses into the dataset's coordinates: it excludes "
              "--frame model";
    if (err) {
        fprintf(stderr, "nerfc render: %s (see nerfc render --help)\n", err);
        return 2;
    }
    char ffmpeg[4200];
    if (video && !nrf_find_program("ffmpeg", ffmpeg, sizeof ffmpeg)) {
        fprintf(stderr, "nerfc render: --video needs ffmpeg, which is not on PATH (on Debian: "
                        "apt-get install ffmpeg)\n");
        return 1;
    }
    nrf_model m;
    if (nrf_model_load(&m, model, 256, 0) != NRF_OK) return nrf_cli_error("render");
    if (nrf_cli_check_scene(&sc, &m, model) != NRF_OK) {
        nrf_model_free(&m);
        return nrf_cli_error("render");
    }
    nrf_camera_path cp = {0};
    if (cam_path) {
        nrf_camera intr; /* the size when the file gives none: the model's */
        nrf_model_intrinsics(&m, 0, 0, &intr);
        float ns[12];
        if (nrf_camera_path_read(cam_path, intr.w, intr.h, &cp) != NRF_OK ||
            (dataparser && nrf_dataparser_read(dataparser, ns) != NRF_OK)) {
            nrf_camera_path_free(&cp);
            nrf_model_free(&m);
            return nrf_cli_error("render");
        }
        /* poses: nerfstudio's frame -> the dataset's (input) -> the model's */
        float to_model[12];
        nrf_frame_identity(to_model);
        if (!model_frame) memcpy(to_model, m.frame, sizeof to_model);
        if (dataparser) {
            float un[12];
            nrf_frame_inverse(ns, un);
            nrf_frame_compose(to_model, un, to_model);
        }
        if (!model_frame && !m.has_frame)
            nrf_log("warning: %s stores no scene frame (written by an earlier nerfc): the camera "
                    "path is taken as it is, in the model's frame",
                    model);
        for (int k = 0; k < cp.n; k++) nrf_frame_pose(to_model, cp.cams[k].c2w);
    }
    nrf_dataset ds = {0};
    if (data) {
        nrf_load_opts lo;
        nrf_cli_model_load_opts(&m, model,
                                split                  ? split
                                : (spiral_n || interp) ? "train"
                                                       : "test",
                                downscale > 0 ? (int)downscale : 0, &lo);
        lo.limit = (int)limit;
        if (nrf_cli_load_dataset(&ds, data, &lo) != NRF_OK) {
            nrf_model_free(&m);
            nrf_camera_path_free(&cp);
            return nrf_cli_error("render");
        }
    }
    /* the cameras */
    int n = orbit      ? (int)orbit
            : spiral_n ? (int)spiral_n
            : interp   ? (int)interp
            : cam_path ? cp.n
                       : ds.n;
    nrf_camera *cams = calloc((size_t)(n > 0 ? n : 1), sizeof *cams);
    int rc = 0;
    if (!cams) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory for %d cameras", n);
        rc = nrf_cli_error("render");
    } else if (orbit) {
        float r, e;
        nrf_model_orbit(&m, &r, &e);
        if (has_radius) r = (float)radius;
        if (has_elev) e = (float)(elev_deg * M_PI / 180.0);
        nrf_camera intr;
        nrf_model_intrinsics(&m, 0, 0, &intr);
        for (int k = 0; k < n; k++) nrf_path_orbit(k, n, r, e, &intr, &cams[k]);
    } else if (spiral_n && data) {
        nrf_camera intr = ds.cams[0];
        if (nrf_path_spiral(ds.cams, ds.n, n, 2.0f, &intr, cams) != NRF_OK)
            rc = nrf_cli_error("render");
    } else if (spiral_n) {
        float r, e;
        nrf_model_orbit(&m, &r, &e);
        nrf_camera intr;
        nrf_model_intrinsics(&m, 0, 0, &intr);
        nrf_path_spiral_from_stats(r, e, n, 2.0f, &intr, cams);
    } else if (interp) {
        if (nrf_path_interpolate(ds.cams, ds.n, n, cams) != NRF_OK) rc = nrf_cli_error("render");
    } else if (cam_path) {
        memcpy(cams, cp.cams, sizeof *cams * (size_t)n);
    } else {
        memcpy(cams, ds.cams, sizeof *cams * (size_t)n);
    }
    if (rc == 0)
        for (int k = 0; k < n; k++) nrf_camera_resize(&cams[k], (int)width, (int)height);
    if (!(fps > 0)) fps = cp.fps > 0 ? cp.fps : 30.0;
    nrf_camera_path_free(&cp);
    nrf_dataset_free(&ds);
    for (int k = 1; rc == 0 && video && k < n; k++)
        if (cams[k].w != cams[0].w || cams[k].h != cams[0].h) {
            nrf_fail(NRF_ERR_ARG,
                     "--video: camera %d is %dx%d, camera 0 %dx%d (give --width and "
                     "--height)",
                     k, cams[k].w, cams[k].h, cams[0].w, cams[0].h);
            rc = nrf_cli_error("render");
        }
    float dscale = nrf_depth16_scale(m.far);
    /* depth maps in the dataset's units: the same 16-bit values, their scale over the frame's
     * (NDC depths are not distances, and stay as they are) */
    float to_input = 1.0f;
    if (!model_frame && m.has_frame && !m.cfg.ndc) to_input = (float)nrf_frame_scale(m.frame);
    if (rc == 0 && out) {
        char path[4200];
        if (nrf_mkdirs(out) != NRF_OK ||
            (depth && (nrf_path_join(path, sizeof path, out, "depth_scale.json") != NRF_OK ||
                       nrf_write_depth_scale_json(path, dscale / to_input, m.near / to_input,
                                                  m.far / to_input) != NRF_OK)))
            rc = nrf_cli_error("render");
    }
    nrf_video vo;
    memset(&vo, 0, sizeof vo);
    vo.fd = -1;
    struct sigaction sa, old_int, old_term, old_pipe;
    int video_on = 0;
    if (rc == 0 && video && nrf_dist_rank() == 0) {
        memset(&sa, 0, sizeof sa);
        sa.sa_handler = on_fatal_signal;
        sigaction(SIGINT, &sa, &old_int);
        sigaction(SIGTERM, &sa, &old_term);
        sa.sa_handler = SIG_IGN; /* a dead ffmpeg shows up as EPIPE */
        sigaction(SIGPIPE, &sa, &old_pipe);
        video_on = 1;
        if (nrf_video_open(&vo, ffmpeg, video, cams[0].w, cams[0].h, fps) != NRF_OK)
            rc = nrf_cli_error("render");
    }
    float bg[3];
    nrf_background_rgb(bgm, bg);
    nrf_view_buffers vb = {0};
    double t0 = nrf_now();
    /* a job of several ranks: view k is rank k mod N's, which writes its files; the video's
     * frames travel to rank 0 in order */
    int rank = nrf_dist_rank(), N = nrf_dist_size();
    size_t fpix = n > 0 ? (size_t)cams[0].w * cams[0].h : 0;
    float *vframe = video && N > 1 && rank == 0 ? malloc(sizeof(float) * 3 * fpix) : NULL;
    if (rc == 0 && video && N > 1 && rank == 0 && !vframe) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory for a frame of %zu pixels", fpix);
        rc = nrf_cli_error("render");
    }
    for (int k = 0; k < n && rc == 0; k++) {
        if (k % N != rank) {
            if (vframe && (nrf_dist_recv(vframe, sizeof(float) * 3 * fpix, k % N, 0) != NRF_OK ||
                           nrf_video_frame(&vo, vframe) != NRF_OK)) {
                rc = nrf_cli_error("render");
                break;
            }
            continue;
        }
        if (nrf_render_view(&m, &cams[k], bg, &vb) != NRF_OK ||
            (out && write_outputs(out, k, &cams[k], &vb, depth, opacity, &m, dscale) != NRF_OK) ||
            (video && rank == 0 && nrf_video_frame(&vo, vb.rgb) != NRF_OK) ||
            (video && rank > 0 &&
             nrf_dist_send(vb.rgb, sizeof(float) * 3 * fpix, 0, 0) != NRF_OK)) {
            rc = nrf_cli_error("render");
            break;
        }
        nrf_progress(k + 1 == n, "render %d/%d  %.2f s/view", k + 1, n, (nrf_now() - t0) / (k + 1));
    }
    free(vframe);
    nrf_progress_end();
    if (video_on) {
        if (rc == 0 && nrf_video_close(&vo) != NRF_OK) rc = nrf_cli_error("render");
        nrf_video_abort(&vo);
        sigaction(SIGINT, &old_int, NULL);
        sigaction(SIGTERM, &old_term, NULL);
        sigaction(SIGPIPE, &old_pipe, NULL);
    }
    if (rc == 0 && out) nrf_log("wrote %d views to %s in %.1fs", n, out, nrf_now() - t0);
    if (rc == 0 && video)
        nrf_log("wrote %s: %d frames of %dx%d at %g fps", video, n, cams[0].w, cams[0].h, fps);
    nrf_view_buffers_free(&vb);
    free(cams);
    nrf_model_free(&m);
    return rc;
}

/* The scene frame and the training cameras (from scene.views), in input coordinates or, with
 * model_frame, in the model's. */
static void print_scene(const nrf_mf *r, int model_frame, FILE *out) {
    const double *v;
    int nv;
    float f[12], inv[12];
    int has = nrf_mf_get_f64s(r, "scene.frame", &v, &nv) == NRF_OK && nv == 12;
    for (int i = 0; i < 12; i++) f[i] = has ? (float)v[i] : (i % 5 == 0);
    if (has && nrf_frame_check(f) != NRF_OK) has = 0, nrf_frame_identity(f);
    double s = nrf_frame_scale(f);
    if (has) {
        fprintf(out, "scene frame (dataset -> model): x_model = s R x + t, s %.9g, R", s);
        for (int i = 0; i < 3; i++)
            fprintf(out, "%s%.6f, %.6f, %.6f]", i ? ", [" : " [[", f[i * 4] / s, f[i * 4 + 1] / s,
                    f[i * 4 + 2] / s);
        fprintf(out, "], t (%.6g, %.6g, %.6g)\n", f[3], f[7], f[11]);
    } else {
        fprintf(out, "scene frame: not stored (a model from an earlier nerfc): coordinates are "
                     "the model's\n");
        model_frame = 1;
    }
    if (nrf_mf_get_f64s(r, "scene.views", &v, &nv) != NRF_OK || nv != 5 || !(v[0] > 0)) return;
    float centre[3] = {0, 0, 0}, up[3] = {0, 0, 1};
    double radius = v[3];
    if (!model_frame) {
        nrf_frame_inverse(f, inv);
        nrf_frame_point(inv, centre);
        nrf_frame_dir(inv, up);
        radius /= s;
    }
    fprintf(out,
            "training cameras (%s coordinates): %gx%g, focal %.6g px; mean distance %.6g from the "
            "scene centre (%.6g, %.6g, %.6g), mean elevation %.3f deg towards up (%.6f, %.6f, "
            "%.6f)\n",
            model_frame ? "model" : "dataset", v[0], v[1], v[2], radius, centre[0], centre[1],
            centre[2], v[4] * 180.0 / M_PI, up[0], up[1], up[2]);
}

static const char *info_usage =
    "usage: nerfc info FILE [--frame input|model]\n"
    "\n"
    "Prints a model file's version, metadata (including the full training config), tensor\n"
    "directory, scene frame and training cameras (in the dataset's own coordinates; --frame\n"
    "model: in the model's normalised frame).\n"
    "\n";

int nrf_cmd_info(int argc, char **argv) {
    const char *file = NULL, *frame = NULL;
    nrf_opt opts[] = {
        {"--frame", NRF_OPT_CHOICE, &frame, .meta = "F", .choices = NRF_FRAMES,
         .help = "input (default) or model: the coordinates of the cameras printed"},
    };
    nrf_cmd c = NRF_CMD("info", info_usage, opts);
    c.positional = &file;
    int files = 0;
    for (int i = 0; i < argc; i++) {
        if (!strcmp(argv[i], "--frame"))
            i++;
        else
            files += argv[i][0] != '-';
    }
    if (files > 1) {
        fprintf(stderr, "nerfc info: expects exactly one FILE (see nerfc info --help)\n");
        return 2;
    }
    int prc = nrf_opts_parse(&c, argc, argv);
    if (prc >= 0) return prc;
    if (!file) {
        fprintf(stderr, "nerfc info: expects exactly one FILE (see nerfc info --help)\n");
        return 2;
    }
    nrf_mf *r;
    if (nrf_mf_open(&r, file) != NRF_OK) return nrf_cli_error("info");
    nrf_mf_print(r, stdout);
    print_scene(r, frame && !strcmp(frame, "model"), stdout);
    nrf_mf_close(r);
    return 0;
}
