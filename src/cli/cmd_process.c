/* nerfc process: photos (or a video) to a posed dataset by running Debian's colmap (and ffmpeg
 * for videos): feature extraction, matching, mapping, then a transforms.json with each
 * registered image's pose, intrinsics and distortion, and the sparse points as sparse_pc.ply
 * (they centre the scene). colmap's own model stays in OUT/colmap/sparse/0, which format
 * detection leaves alone beside a transforms.json: the folder is one dataset. */
#include "cli/cli.h"

#include "core/fs.h"
#include "core/log.h"
#include "scene/colmap.h"
#include "scene/transforms.h"

#include <cjson/cJSON.h>
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

static const char *process_usage =
    "usage: nerfc process IMAGES_DIR --out DATASET_DIR [options]\n"
    "       nerfc process --video FILE --fps N --out DATASET_DIR [options]\n"
    "\n"
    "Estimates camera poses with colmap (Debian package 'colmap'; video frames are extracted with\n"
    "'ffmpeg') and writes DATASET_DIR/transforms.json with DATASET_DIR/images/, ready for\n"
    "nerfc train. Runs on the CPU.\n"
    "\n";

/* Runs argv with stdout and stderr appended to log; returns the exit status, or -1 when the
 * program could not be started (message set). */
static int run_tool(char *const argv[], const char *log) {
    pid_t pid = fork();
    if (pid < 0) {
        nrf_fail(NRF_ERR_STATE, "cannot start %s: %s", argv[0], strerror(errno));
        return -1;
    }
    if (pid == 0) {
        int fd = open(log, O_WRONLY | O_CREAT | O_APPEND, 0644);
        if (fd >= 0) {
            dup2(fd, 1);
            dup2(fd, 2);
            close(fd);
        }
        execvp(argv[0], argv);
        _exit(127);
    }
    int st = 0;
    while (waitpid(pid, &st, 0) < 0)
        if (errno != EINTR) break;
    if (WIFEXITED(st) && WEXITSTATUS(st) == 127) {
        nrf_fail(NRF_ERR_IO, "%s is not installed (on Debian: apt-get install %s)", argv[0],
                 argv[0]);
        return -1;
    }
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + (WIFSIGNALED(st) ? WTERMSIG(st) : 0);
}

static int is_image_name(const char *n) {
    const char *e = strrchr(n, '.');
    return e && (!strcasecmp(e, ".jpg") || !strcasecmp(e, ".jpeg") || !strcasecmp(e, ".png"));
}

static nrf_status copy_file(const char *src, const char *dst) {
    char *data = NULL;
    size_t n = 0;
    NRF_TRY(nrf_read_file(src, (size_t)1 << 31, &data, &n));
    nrf_status s = nrf_write_file_atomic(dst, data, n);
    free(data);
    return s;
}

/* Copies the images of src into dst; returns how many. */
static nrf_status copy_images(const char *src, const char *dst, int *count) {
    DIR *d = opendir(src);
    if (!d) return nrf_fail(NRF_ERR_IO, "%s: cannot open folder: %s", src, strerror(errno));
    struct dirent *e;
    int n = 0;
    nrf_status s = NRF_OK;
    while (s == NRF_OK && (e = readdir(d))) {
        if (e->d_name[0] == '.' || !is_image_name(e->d_name)) continue;
        char a[4200], b[4200];
        if ((s = nrf_path_join(a, sizeof a, src, e->d_name)) != NRF_OK) break;
        if ((s = nrf_path_join(b, sizeof b, dst, e->d_name)) != NRF_OK) break;
        s = copy_file(a, b);
        n++;
    }
    closedir(d);
    *count = n;
    return s;
}

static int count_images(const char *dir) {
    DIR *d = opendir(dir);
    if (!d) return 0;
    struct dirent *e;
    int n = 0;
    while ((e = readdir(d)))
        if (e->d_name[0] != '.' && is_image_name(e->d_name)) n++;
    closedir(d);
    return n;
}

int nrf_cmd_process(int argc, char **argv) {
    const char *cmd = "process", *images = NULL, *out = NULL, *video = NULL, *matcher = NULL;
    const char *cam_model = "OPENCV";
    int fps = 2, max_size = 1024, threads = 0;
    nrf_opt opts[] = {
        {"--out", NRF_OPT_PATH, &out, .meta = "DIR", .help = "dataset folder to create (required)"},
        {"--video", NRF_OPT_PATH, &video,
         .help = "extract frames from a video first (with --fps, default 2)"},
        {"--fps", NRF_OPT_INT, &fps, 1, 240, .help = "frames per second taken from the video"},
        {"--matcher", NRF_OPT_CHOICE, &matcher, .meta = "M", .choices = "exhaustive|sequential",
         .help = "exhaustive|sequential (default: sequential for a video, else\nexhaustive)"},
        {"--max-image-size", NRF_OPT_INT, &max_size, 64, 16384,
         .help = "longest side SIFT works on (default 1024; colmap's is 3200)"},
        {"--camera-model", NRF_OPT_CHOICE, &cam_model, .meta = "M",
         .choices = "OPENCV|PINHOLE|SIMPLE_RADIAL|OPENCV_FISHEYE",
         .help = "OPENCV|PINHOLE|SIMPLE_RADIAL|OPENCV_FISHEYE (default OPENCV, one\n"
                 "camera shared by all images)"},
        {"--threads", NRF_OPT_INT, &threads, 1, 1024,
         .help = "threads for colmap (default: all cores)"},
    };
    nrf_cmd c = NRF_CMD(cmd, process_usage, opts);
    c.positional = &images;
    int prc = nrf_opts_parse(&c, argc, argv);
    if (prc >= 0) return prc;
    nrf_status s = NRF_OK;
    if (!out || (!images && !video) || (images && video)) {
        fprintf(stderr, "nerfc process: needs IMAGES_DIR or --video FILE, and --out DIR (see "
                        "nerfc process --help)\n");
        return 2;
    }
    if (!matcher) matcher = video ? "sequential" : "exhaustive";
    static const char *tools[] = {"colmap", "ffmpeg"};
    char tool[4200];
    for (int k = 0; k < (video ? 2 : 1); k++)
        if (!nrf_find_program(tools[k], tool, sizeof tool)) {
            nrf_fail(NRF_ERR_IO, "%s is not installed (on Debian: apt-get install %s)", tools[k],
                     tools[k]);
            return nrf_cli_error(cmd);
        }
    if (images) {
        struct stat st;
        if (stat(images, &st) != 0 || !S_ISDIR(st.st_mode)) {
            nrf_fail(NRF_ERR_IO, "%s: not a folder of images", images);
            return nrf_cli_error(cmd);
        }
    }
    if (threads <= 0) threads = omp_get_max_threads();
    char img_dir[4200], col_dir[4200], db[4200], sparse[4200], log[4200];
    if (nrf_mkdirs(out) != NRF_OK || nrf_path_join(img_dir, sizeof img_dir, out, "images") ||
        nrf_mkdirs(img_dir) != NRF_OK || nrf_path_join(col_dir, sizeof col_dir, out, "colmap") ||
        nrf_mkdirs(col_dir) != NRF_OK || nrf_path_join(db, sizeof db, col_dir, "database.db") ||
        nrf_path_join(sparse, sizeof sparse, col_dir, "sparse") || nrf_mkdirs(sparse) != NRF_OK ||
        nrf_path_join(log, sizeof log, col_dir, "log.txt"))
        return nrf_cli_error(cmd);
    double t0 = nrf_now(), t;
    int n_images = 0;
    if (video) {
        char pattern[4300], vf[64];
        snprintf(pattern, sizeof pattern, "%s/%%05d.jpg", img_dir);
        snprintf(vf, sizeof vf, "fps=%d", fps);
        char *av[] = {"ffmpeg", "-nostdin",  "-y", "-i",    (char *)video, "-vf",
                      vf,       "-qscale:v", "2",  pattern, NULL};
        t = nrf_now();
        int rc = run_tool(av, log);
        if (rc < 0) return nrf_cli_error(cmd);
        if (rc != 0) {
            nrf_fail(NRF_ERR_FORMAT, "%s: ffmpeg could not extract frames (exit %d; see %s)", video,
                     rc, log);
            return nrf_cli_error(cmd);
        }
        n_images = count_images(img_dir);
        nrf_log("process: %d frames from %s in %.1fs", n_images, video, nrf_now() - t);
    } else {
        if (copy_images(images, img_dir, &n_images) != NRF_OK) return nrf_cli_error(cmd);
    }
    if (n_images < 2) {
        nrf_fail(NRF_ERR_ARG, "%s: %d images found; at least 2 are needed", video ? video : images,
                 n_images);
        return nrf_cli_error(cmd);
    }
    remove(db);
    char th[32], ms[32];
    snprintf(th, sizeof th, "%d", threads);
    snprintf(ms, sizeof ms, "%d", max_size);
    char *fe[] = {"colmap",
                  "feature_extractor",
                  "--database_path",
                  db,
                  "--image_path",
                  img_dir,
                  "--ImageReader.single_camera",
                  "1",
                  "--ImageReader.camera_model",
                  (char *)cam_model,
                  "--SiftExtraction.use_gpu",
                  "0",
                  "--SiftExtraction.max_image_size",
                  ms,
                  "--SiftExtraction.num_threads",
                  th,
                  NULL};
    t = nrf_now();
    nrf_log("process: extracting features from %d images (colmap log: %s)", n_images, log);
    int rc = run_tool(fe, log);
    if (rc < 0) return nrf_cli_error(cmd);
    if (rc != 0) {
        nrf_fail(NRF_ERR_STATE, "colmap feature_extractor failed (exit %d; see %s)", rc, log);
        return nrf_cli_error(cmd);
    }
    nrf_log("process: features in %.1fs", nrf_now() - t);
    char match_cmd[32];
    snprintf(match_cmd, sizeof match_cmd, "%s_matcher", matcher);
    char *mt[] = {"colmap",
                  match_cmd,
                  "--database_path",
                  db,
                  "--SiftMatching.use_gpu",
                  "0",
                  "--SiftMatching.num_threads",
                  th,
                  NULL};
    t = nrf_now();
    rc = run_tool(mt, log);
    if (rc != 0) {
        if (rc > 0)
            nrf_fail(NRF_ERR_STATE, "colmap %s failed (exit %d; see %s)", match_cmd, rc, log);
        return nrf_cli_error(cmd);
    }
    nrf_log("process: %s matching in %.1fs", matcher, nrf_now() - t);
    char *mp[] = {"colmap",
                  "mapper",
                  "--database_path",
                  db,
                  "--image_path",
                  img_dir,
                  "--output_path",
                  sparse,
                  "--Mapper.num_threads",
                  th,
                  NULL};
    t = nrf_now();
    rc = run_tool(mp, log);
    if (rc != 0) {
        if (rc > 0) nrf_fail(NRF_ERR_STATE, "colmap mapper failed (exit %d; see %s)", rc, log);
        return nrf_cli_error(cmd);
    }
    nrf_log("process: mapping in %.1fs", nrf_now() - t);
    /* the largest reconstruction */
    nrf_scene_desc best;
    nrf_scene_desc_init(&best);
    char best_dir[4300] = "";
    for (int k = 0; k < 100; k++) {
        char md[4300];
        snprintf(md, sizeof md, "%s/%d", sparse, k);
        struct stat st;
        if (stat(md, &st) != 0) break;
        nrf_scene_desc d;
        if (nrf_colmap_load(&d, md, img_dir) != NRF_OK) continue;
        if (d.n > best.n) {
            nrf_scene_desc_free(&best);
            best = d;
            snprintf(best_dir, sizeof best_dir, "%s", md);
        } else {
            nrf_scene_desc_free(&d);
        }
    }
    if (best.n == 0) {
        nrf_fail(NRF_ERR_STATE,
                 "colmap registered none of the %d images (too little overlap or texture?); see %s",
                 n_images, log);
        return nrf_cli_error(cmd);
    }
    s = nrf_transforms_write(&best, out);
    int reg = best.n;
    nrf_scene_desc_free(&best);
    if (s != NRF_OK) return nrf_cli_error(cmd);
    nrf_log("process: registered %d of %d images (model %s); wrote %s/transforms.json and "
            "sparse_pc.ply in %.1fs total",
            reg, n_images, best_dir, out, nrf_now() - t0);
    if (reg < n_images)
        nrf_log("warning: %d images could not be registered and are not in the dataset",
                n_images - reg);
    return 0;
}
