#include "io/video.h"

#include "core/fs.h"

#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

/* For nrf_video_signal_cleanup: the encoder to stop and the temporary to remove. */
static volatile pid_t g_video_pid;
static char g_video_tmp[4200];

void nrf_video_signal_cleanup(void) {
    if (g_video_pid > 0) kill(g_video_pid, SIGKILL);
    if (g_video_tmp[0]) unlink(g_video_tmp);
}

/* The last non-empty line the encoder printed. */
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

void nrf_video_abort(nrf_video *v) {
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

nrf_status nrf_video_open(nrf_video *v, const char *encoder, const char *path, int w, int h,
                          double fps) {
    memset(v, 0, sizeof *v);
    v->fd = -1;
    v->w = w;
    v->h = h;
    if (w < 1 || h < 1 || !(fps > 0))
        return nrf_fail(NRF_ERR_ARG, "%s: bad video size %dx%d or rate %g", path, w, h, fps);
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
    nrf_status s = nrf_mkdirs_parent(path);
    if (s != NRF_OK) {
        v->tmp[0] = 0;
        return s;
    }
    v->frame = malloc((size_t)w * h * 3);
    v->log = tmpfile();
    if (!v->frame || !v->log) {
        v->tmp[0] = 0;
        nrf_video_abort(v);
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
        int err = errno;
        v->tmp[0] = 0;
        nrf_video_abort(v);
        return nrf_fail(NRF_ERR_IO, "%s: cannot start ffmpeg: %s", path, strerror(err));
    }
    fflush(NULL);
    pid_t pid = fork();
    if (pid < 0) {
        int err = errno;
        close(fds[0]);
        close(fds[1]);
        v->tmp[0] = 0;
        nrf_video_abort(v);
        return nrf_fail(NRF_ERR_IO, "%s: cannot start ffmpeg: %s", path, strerror(err));
    }
    if (pid == 0) {
        /* own process group: a Ctrl-C reaches nerfc, which stops ffmpeg and cleans up */
        setpgid(0, 0);
        dup2(fds[0], 0);
        dup2(fileno(v->log), 1);
        dup2(fileno(v->log), 2);
        execv(encoder, (char *const *)av);
        _exit(127);
    }
    close(fds[0]);
    v->fd = fds[1];
    v->pid = pid;
    snprintf(g_video_tmp, sizeof g_video_tmp, "%s", v->tmp);
    g_video_pid = pid;
    return NRF_OK;
}

static nrf_status video_fail(nrf_video *v, const char *what) {
    char msg[600];
    last_log_line(v->log, msg, sizeof msg);
    nrf_status s =
        nrf_fail(NRF_ERR_IO, "%s: ffmpeg %s%s%s", v->path, what, msg[0] ? ": " : "", msg);
    nrf_video_abort(v);
    return s;
}

nrf_status nrf_video_frame(nrf_video *v, const float *rgb) {
    if (v->fd < 0 || !v->frame) return nrf_fail(NRF_ERR_STATE, "%s: video not open", v->path);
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
            /* the encoder has gone: reap it for its message */
            close(v->fd);
            v->fd = -1;
            int st = 0;
            while (waitpid(v->pid, &st, 0) < 0 && errno == EINTR) {
            }
            v->pid = 0;
            g_video_pid = 0;
            return video_fail(v, WIFEXITED(st) && WEXITSTATUS(st) == 127
                                     ? "could not be started"
                                     : "stopped reading frames");
        }
        p += k;
        n -= (size_t)k;
    }
    return NRF_OK;
}

nrf_status nrf_video_close(nrf_video *v) {
    if (v->pid <= 0) return nrf_fail(NRF_ERR_STATE, "%s: video not open", v->path);
    if (v->fd >= 0) close(v->fd);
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
        nrf_video_abort(v);
        return nrf_fail(NRF_ERR_IO, "%s: cannot rename into place: %s", v->path, strerror(err));
    }
    v->tmp[0] = 0;
    g_video_tmp[0] = 0;
    nrf_video_abort(v); /* frees the rest; nothing left to remove */
    return NRF_OK;
}
