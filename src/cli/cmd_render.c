#include "cli/cli.h"

#include "core/fs.h"
#include "core/log.h"
#include "io/nrf.h"
#include "model/paths.h"
#include "model/view.h"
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

static const char *render_help =
    "usage: nerfc render --model FILE CAMERAS (--out DIR | --video FILE) [options]\n"
    "\n"
    "Renders a dataset's cameras or a camera path to OUT/NNNN.png and/or a video.\n"
    "\n"
    "  --model FILE        model file (required)\n"
    "cameras (one of):\n"
    "  --data DIR          the cameras of a dataset split (--split, --limit, --downscale)\n"
    "  --orbit N           N views on a circle around the scene's up axis (+z), looking at the\n"
    "                      centre, at the training cameras' mean distance and elevation\n"
    "    --radius R        orbit distance from the centre instead\n"
    "    --elevation DEG   orbit elevation in degrees instead\n"
    "  --spiral N          N views on an LLFF-style spiral (2 turns) around the mean training\n"
    "                      pose, looking at the focus of the optical axes; radii from the 90th\n"
    "                      percentile of the camera offsets. Reads the training cameras of\n"
    "                      --data DIR when given, else spirals around the model's mean camera\n"
    "  --interpolate N     N views on a smooth path through the cameras of --data DIR (split\n"
    "                      train unless --split), in file order: Catmull-Rom positions,\n"
    "                      slerped rotations\n"
    "  --camera-path FILE  a nerfstudio camera_path.json: every entry of \"camera_path\" at\n"
    "                      render_width x render_height\n"
    "options:\n"
    "  --split S           test|val|train (default test; train for --spiral/--interpolate)\n"
    "  --downscale N       load dataset cameras at 1/N resolution (default: the model's\n"
    "                      training downscale)\n"
    "  --limit N           first N dataset cameras only\n"
    "  --width W --height H  image size (default: the cameras'; one alone keeps the aspect)\n"
    "  --background B      white|black (default white)\n"
    "  --depth             also write OUT/depth_NNNN.png (16-bit, value = round(depth / scale),\n"
    "                      0 = no surface, scale in OUT/depth_scale.json) and\n"
    "                      OUT/depth_NNNN_preview.png (turbo colour map, near warm, far cool)\n"
    "  --opacity           also write OUT/opacity_NNNN.png (8-bit grey)\n"
    "  --video FILE        encode the frames to FILE (H.264 .mp4) with ffmpeg; --out then\n"
    "                      becomes optional\n"
    "  --fps F             video frame rate (default: the camera path's, else 30)\n"
    "  --threads N         OpenMP threads\n"
    "  --out DIR           folder for the PNG frames\n";

/* --- video through ffmpeg ------------------------------------------------------------------ */

typedef struct {
    pid_t pid;
    int fd;    /* ffmpeg's stdin */
    FILE *log; /* ffmpeg's stdout and stderr (an unlinked temporary) */
    int w, h;
    uint8_t *frame;
    char path[4096], tmp[4200];
} video_out;

/* For the signal handler: the encoder to stop and the temporary to remove. */
static volatile pid_t g_video_pid;
static char g_video_tmp[4200];

static void on_fatal_signal(int sig) {
    if (g_video_pid > 0) kill(g_video_pid, SIGKILL);
    if (g_video_tmp[0]) unlink(g_video_tmp);
    signal(sig, SIG_DFL);
    raise(sig);
}

/* Full path of an executable on PATH, or 0. */
static int find_on_path(const char *name, char *out, size_t cap) {
    const char *path = getenv("PATH");
    if (!path) return 0;
    while (*path) {
        const char *e = strchr(path, ':');
        size_t n = e ? (size_t)(e - path) : strlen(path);
        if (n > 0 && n + strlen(name) + 2 <= cap) {
            snprintf(out, cap, "%.*s/%s", (int)n, path, name);
            if (access(out, X_OK) == 0) return 1;
        }
        path += n + (e ? 1 : 0);
    }
    return 0;
}

/* The last non-empty line ffmpeg printed. */
static void last_log_line(FILE *log, char *buf, size_t cap) {
    buf[0] = 0;
    if (!log) return;
    fflush(log);
    rewind(log);
    char line[1024];
    while (fgets(line, sizeof line, log)) {
        size_t n = strlen(line);
        while (n && (line[n - 1] == '\n' || line[n - 1] == '\r' || line[n - 1] == ' ')) n--;
        line[n] = 0;
        if (n) { /* keep it, truncated to fit */
            size_t k = n < cap - 1 ? n : cap - 1;
            memcpy(buf, line, k);
            buf[k] = 0;
        }
    }
}

static void video_abort(video_out *v) {
    if (v->fd >= 0) close(v->fd);
    v->fd = -1;
    if (v->pid > 0) {
        kill(v->pid, SIGKILL);
        while (waitpid(v->pid, NULL, 0) < 0 && errno == EINTR) {
        }
    }
    v->pid = 0;
    g_video_pid = 0;
    if (v->tmp[0]) unlink(v->tmp);
    v->tmp[0] = 0;
    g_video_tmp[0] = 0;
    if (v->log) fclose(v->log);
    v->log = NULL;
    free(v->frame);
    v->frame = NULL;
}

static nrf_status video_start(video_out *v, const char *ffmpeg, const char *path, int w, int h,
                              double fps) {
    memset(v, 0, sizeof *v);
    v->fd = -1;
    v->w = w;
    v->h = h;
    if (strlen(path) >= sizeof v->path) return nrf_fail(NRF_ERR_ARG, "%s: path too long", path);
    snprintf(v->path, sizeof v->path, "%s", path);
    /* the temporary keeps the extension (ffmpeg picks the container from it) */
    const char *slash = strrchr(path, '/'), *dot = strrchr(path, '.');
    int has_ext = dot && (!slash || dot > slash + 1) && dot[1];
    if (has_ext)
        snprintf(v->tmp, sizeof v->tmp, "%.*s.tmp.%ld%s", (int)(dot - path), path, (long)getpid(),
                 dot);
    else
        snprintf(v->tmp, sizeof v->tmp, "%s.tmp.%ld", path, (long)getpid());
    if (slash && slash > path) {
        char dir[4096];
        snprintf(dir, sizeof dir, "%.*s", (int)(slash - path), path);
        NRF_TRY(nrf_mkdirs(dir));
    }
    v->frame = malloc((size_t)w * h * 3);
    v->log = tmpfile();
    if (!v->frame || !v->log) {
        video_abort(v);
        return nrf_fail(NRF_ERR_NOMEM, "%s: cannot set up the video encoder", path);
    }
    char size[64], rate[64], pad[128];
    snprintf(size, sizeof size, "%dx%d", w, h);
    snprintf(rate, sizeof rate, "%.9g", fps);
    /* yuv420p needs even sides: pad odd ones by a black row/column */
    snprintf(pad, sizeof pad, "pad=%d:%d", w + (w & 1), h + (h & 1));
    const char *av[32];
    int a = 0;
    const char *fixed[] = {"ffmpeg", "-hide_banner", "-loglevel", "error", "-y",
                           "-f",     "rawvideo",     "-pix_fmt",  "rgb24", "-s",
                           size,     "-r",           rate,        "-i",    "-"};
    for (size_t i = 0; i < sizeof fixed / sizeof *fixed; i++) av[a++] = fixed[i];
    if ((w | h) & 1) av[a++] = "-vf", av[a++] = pad;
    av[a++] = "-c:v", av[a++] = "libx264", av[a++] = "-pix_fmt", av[a++] = "yuv420p";
    if (!has_ext) av[a++] = "-f", av[a++] = "mp4";
    av[a++] = v->tmp;
    av[a] = NULL;
    int fds[2];
    if (pipe2(fds, O_CLOEXEC) != 0) {
        video_abort(v);
        return nrf_fail(NRF_ERR_IO, "cannot start ffmpeg: %s", strerror(errno));
    }
    fflush(NULL);
    pid_t pid = fork();
    if (pid < 0) {
        int err = errno;
        close(fds[0]);
        close(fds[1]);
        video_abort(v);
        return nrf_fail(NRF_ERR_IO, "cannot start ffmpeg: %s", strerror(err));
    }
    if (pid == 0) {
        /* own process group: a Ctrl-C reaches nerfc, which stops ffmpeg and cleans up */
        setpgid(0, 0);
        dup2(fds[0], 0);
        dup2(fileno(v->log), 1);
        dup2(fileno(v->log), 2);
        execv(ffmpeg, (char *const *)av);
        _exit(127);
    }
    close(fds[0]);
    v->fd = fds[1];
    v->pid = pid;
    snprintf(g_video_tmp, sizeof g_video_tmp, "%s", v->tmp);
    g_video_pid = pid;
    return NRF_OK;
}

static nrf_status video_fail(video_out *v, const char *what) {
    char msg[600];
    last_log_line(v->log, msg, sizeof msg);
    nrf_status s =
        nrf_fail(NRF_ERR_IO, "%s: ffmpeg %s%s%s", v->path, what, msg[0] ? ": " : "", msg);
    video_abort(v);
    return s;
}

static nrf_status video_frame(video_out *v, const float *rgb) {
    size_t n = (size_t)v->w * v->h * 3;
    for (size_t i = 0; i < n; i++) {
        float x = rgb[i];
        v->frame[i] = !(x > 0) ? 0 : x >= 1 ? 255 : (uint8_t)(x * 255.0f + 0.5f);
    }
    const uint8_t *p = v->frame;
    while (n > 0) {
        ssize_t k = write(v->fd, p, n);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) {
            /* ffmpeg has gone: reap it for its message */
            close(v->fd);
            v->fd = -1;
            int st = 0;
            while (waitpid(v->pid, &st, 0) < 0 && errno == EINTR) {
            }
            v->pid = 0;
            return video_fail(v, "stopped reading frames");
        }
        p += k;
        n -= (size_t)k;
    }
    return NRF_OK;
}

static nrf_status video_finish(video_out *v) {
    close(v->fd);
    v->fd = -1;
    int st = 0;
    while (waitpid(v->pid, &st, 0) < 0)
        if (errno != EINTR) break;
    v->pid = 0;
    g_video_pid = 0;
    if (!WIFEXITED(st) || WEXITSTATUS(st) != 0) {
        char what[64];
        if (WIFEXITED(st) && WEXITSTATUS(st) == 127)
            snprintf(what, sizeof what, "could not be started");
        else if (WIFEXITED(st))
            snprintf(what, sizeof what, "failed (exit %d)", WEXITSTATUS(st));
        else
            snprintf(what, sizeof what, "failed (signal %d)", WIFSIGNALED(st) ? WTERMSIG(st) : 0);
        return video_fail(v, what);
    }
    int fd = open(v->tmp, O_RDONLY);
    if (fd < 0) return video_fail(v, "wrote no file");
    fsync(fd);
    close(fd);
    if (rename(v->tmp, v->path) != 0) {
        int err = errno;
        video_abort(v);
        return nrf_fail(NRF_ERR_IO, "%s: cannot rename into place: %s", v->path, strerror(err));
    }
    v->tmp[0] = 0;
    g_video_tmp[0] = 0;
    video_abort(v); /* frees the rest; nothing left to remove */
    return NRF_OK;
}

/* --- the command ------------------------------------------------------------------------- */

static nrf_status write_outputs(const char *out, int k, const nrf_camera *cam,
                                const nrf_view_buffers *vb, int depth, int opacity,
                                const nrf_model *m, float dscale) {
    char name[64], path[4200];
    snprintf(name, sizeof name, "%04d.png", k);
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
    const char *model = NULL, *data = NULL, *split = NULL, *out = NULL, *str;
    const char *cam_path = NULL, *video = NULL;
    long orbit = 0, spiral_n = 0, interp = 0, width = 0, height = 0, downscale = 0, limit = 0;
    double radius = 0, elev_deg = 0, fps = 0;
    int depth = 0, opacity = 0, has_radius = 0, has_elev = 0;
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
            s = nrf_args_data(&a, opt, &data);
        else if (!strcmp(opt, "--split"))
            s = nrf_args_value(&a, opt, &split);
        else if (!strcmp(opt, "--out"))
            s = nrf_args_value(&a, opt, &out);
        else if (!strcmp(opt, "--orbit"))
            s = nrf_args_int(&a, opt, 1, 100000, &orbit);
        else if (!strcmp(opt, "--radius")) {
            s = nrf_args_double(&a, opt, 1e-6, 1e9, &radius);
            has_radius = 1;
        } else if (!strcmp(opt, "--elevation")) {
            s = nrf_args_double(&a, opt, -89.999, 89.999, &elev_deg);
            has_elev = 1;
        } else if (!strcmp(opt, "--spiral"))
            s = nrf_args_int(&a, opt, 1, 100000, &spiral_n);
        else if (!strcmp(opt, "--interpolate"))
            s = nrf_args_int(&a, opt, 1, 100000, &interp);
        else if (!strcmp(opt, "--camera-path"))
            s = nrf_args_value(&a, opt, &cam_path);
        else if (!strcmp(opt, "--video"))
            s = nrf_args_value(&a, opt, &video);
        else if (!strcmp(opt, "--fps"))
            s = nrf_args_double(&a, opt, 1e-3, 1000, &fps);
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
        else if (!strcmp(opt, "--opacity"))
            opacity = 1;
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
    const char *err = NULL;
    if (!model)
        err = "needs --model FILE";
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
    if (err) {
        fprintf(stderr, "nerfc render: %s (see nerfc render --help)\n", err);
        return 2;
    }
    char ffmpeg[4200];
    if (video && !find_on_path("ffmpeg", ffmpeg, sizeof ffmpeg)) {
        fprintf(stderr, "nerfc render: --video needs ffmpeg, which is not on PATH (on Debian: "
                        "apt-get install ffmpeg)\n");
        return 1;
    }
    nrf_model m;
    if (nrf_model_load(&m, model, 256, 0) != NRF_OK) return nrf_cli_error("render");
    nrf_camera_path cp = {0};
    if (cam_path) {
        nrf_camera intr; /* the size when the file gives none: the model's */
        nrf_model_intrinsics(&m, 0, 0, &intr);
        if (nrf_camera_path_read(cam_path, intr.w, intr.h, &cp) != NRF_OK) {
            nrf_model_free(&m);
            return nrf_cli_error("render");
        }
    }
    nrf_dataset ds = {0};
    if (data) {
        nrf_load_opts lo;
        nrf_load_opts_default(&lo);
        lo.split = split ? split : (spiral_n || interp) ? "train" : "test";
        lo.downscale = downscale > 0 ? (int)downscale : m.cfg.downscale > 0 ? m.cfg.downscale : 1;
        lo.limit = (int)limit;
        lo.near = m.near;
        lo.far = m.far;
        nrf_cli_load_opts(&m.cfg, &lo);
        if (nrf_dataset_load(&ds, data, &lo) != NRF_OK) {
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
    if (rc == 0 && out) {
        char path[4200];
        if (nrf_mkdirs(out) != NRF_OK ||
            (depth && (nrf_path_join(path, sizeof path, out, "depth_scale.json") != NRF_OK ||
                       nrf_write_depth_scale_json(path, dscale, m.near, m.far) != NRF_OK)))
            rc = nrf_cli_error("render");
    }
    video_out vo;
    memset(&vo, 0, sizeof vo);
    vo.fd = -1;
    struct sigaction sa, old_int, old_term, old_pipe;
    int video_on = 0;
    if (rc == 0 && video) {
        memset(&sa, 0, sizeof sa);
        sa.sa_handler = on_fatal_signal;
        sigaction(SIGINT, &sa, &old_int);
        sigaction(SIGTERM, &sa, &old_term);
        sa.sa_handler = SIG_IGN; /* a dead ffmpeg shows up as EPIPE */
        sigaction(SIGPIPE, &sa, &old_pipe);
        video_on = 1;
        if (video_start(&vo, ffmpeg, video, cams[0].w, cams[0].h, fps) != NRF_OK)
            rc = nrf_cli_error("render");
    }
    float bg[3];
    nrf_background_rgb(bgm, bg);
    nrf_view_buffers vb = {0};
    double t0 = nrf_now();
    for (int k = 0; k < n && rc == 0; k++) {
        if (nrf_render_view(&m, &cams[k], bg, &vb) != NRF_OK ||
            (out && write_outputs(out, k, &cams[k], &vb, depth, opacity, &m, dscale) != NRF_OK) ||
            (video && video_frame(&vo, vb.rgb) != NRF_OK)) {
            rc = nrf_cli_error("render");
            break;
        }
        nrf_progress(k + 1 == n, "render %d/%d  %.2f s/view", k + 1, n, (nrf_now() - t0) / (k + 1));
    }
    nrf_progress_end();
    if (video_on) {
        if (rc == 0 && video_finish(&vo) != NRF_OK) rc = nrf_cli_error("render");
        video_abort(&vo);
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
