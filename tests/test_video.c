/* io/video.c, the ffmpeg process handling of `nerfc render --video`, driven against stand-in
 * encoders (small /bin/sh scripts that take ffmpeg's command line), so it runs where ffmpeg is
 * not installed: the frames arrive on the encoder's stdin byte for byte, the command line
 * carries the size, rate and padding of odd sides, the temporary file sits beside the target
 * with its extension and is renamed into place only when the encoder succeeds, and every
 * failure (an encoder that exits non-zero, stops reading, writes nothing or cannot be started;
 * an abort; a fatal signal) leaves no file behind and quotes the encoder's last line. The real
 * ffmpeg is exercised end to end by test_paths (render --video, frames counted by ffprobe). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "io/video.h"

#include <dirent.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

static char g_dir[256];

static int setup(void **state) {
    (void)state;
    snprintf(g_dir, sizeof g_dir, "/tmp/nrf_test_video_XXXXXX");
    if (!mkdtemp(g_dir)) return -1;
    signal(SIGPIPE, SIG_IGN); /* as nerfc render does: a dead encoder shows up as EPIPE */
    return 0;
}

static int teardown(void **state) {
    (void)state;
    char cmd[600];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", g_dir);
    return system(cmd) == 0 ? 0 : -1;
}

/* Writes an executable script g_dir/name with body after "#!/bin/sh"; returns its path. */
static const char *script(const char *name, const char *body) {
    static char path[4][600];
    static int k;
    char *p = path[k++ % 4];
    snprintf(p, 600, "%s/%s", g_dir, name);
    FILE *f = fopen(p, "w");
    assert_non_null(f);
    fprintf(f, "#!/bin/sh\n%s\n", body);
    fclose(f);
    assert_int_equal(chmod(p, 0755), 0);
    return p;
}

/* Files in dir whose name contains needle. */
static int count_files(const char *dir, const char *needle) {
    DIR *d = opendir(dir);
    if (!d) return 0;
    struct dirent *e;
    int n = 0;
    while ((e = readdir(d)))
        if (e->d_name[0] != '.' && strstr(e->d_name, needle)) n++;
    closedir(d);
    return n;
}

static long file_size(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 ? (long)st.st_size : -1;
}

/* A stand-in for ffmpeg that copies stdin to its last argument and records its arguments. */
#define COPY_ENCODER                                                                               \
    "for a; do out=\"$a\"; done\n"                                                                 \
    "echo \"$@\" > \"$(dirname \"$0\")/args.txt\"\n"                                               \
    "cat > \"$out\""

static void test_frames_reach_the_encoder(void **state) {
    (void)state;
    const char *enc = script("copy.sh", COPY_ENCODER);
    char dir[700], target[800], args_path[700];
    snprintf(dir, sizeof dir, "%s/videos/sub", g_dir); /* the folder is created */
    snprintf(target, sizeof target, "%s/orbit.mp4", dir);
    snprintf(args_path, sizeof args_path, "%s/args.txt", g_dir);
    enum { W = 5, H = 3, FRAMES = 3 }; /* odd sides: padded for yuv420p */
    float rgb[W * H * 3];
    nrf_video v;
    assert_int_equal(nrf_video_open(&v, enc, target, W, H, 24), NRF_OK);
    for (int f = 0; f < FRAMES; f++) {
        for (int i = 0; i < W * H * 3; i++) rgb[i] = (float)((i + f) % 5) / 4.0f - 0.1f;
        rgb[0] = 2.0f; /* clamped to 255 */
        assert_int_equal(nrf_video_frame(&v, rgb), NRF_OK);
    }
    /* the temporary, beside the target, until the encoder is done */
    for (int t = 0; t < 200 && count_files(dir, ".tmp.") == 0; t++) usleep(10000);
    assert_int_equal(count_files(dir, ".tmp."), 1);
    assert_int_equal(count_files(dir, "orbit.mp4"), 0);
    assert_int_equal(nrf_video_close(&v), NRF_OK);
    nrf_video_abort(&v); /* safe after a close */
    assert_int_equal(file_size(target), (long)W * H * 3 * FRAMES);
    assert_int_equal(count_files(dir, ".tmp."), 0);
    /* the bytes: quantised, clamped, in frame order */
    FILE *f = fopen(target, "rb");
    assert_non_null(f);
    unsigned char got[W * H * 3 * FRAMES];
    assert_int_equal(fread(got, 1, sizeof got, f), sizeof got);
    fclose(f);
    for (int fr = 0; fr < FRAMES; fr++)
        for (int i = 0; i < W * H * 3; i++) {
            float x = i == 0 ? 2.0f : (float)((i + fr) % 5) / 4.0f - 0.1f;
            int want = !(x > 0) ? 0 : x >= 1 ? 255 : (int)(x * 255.0f + 0.5f);
            assert_int_equal(got[fr * W * H * 3 + i], want);
        }
    /* the command line: raw RGB of this size and rate on stdin, odd sides padded, H.264,
     * written to a temporary that keeps the extension */
    char *args = NULL;
    assert_int_equal(nrf_read_file(args_path, 1 << 16, &args, NULL), NRF_OK);
    const char *needles[] = {"-f rawvideo", "-pix_fmt rgb24", "-s 5x3",  "-r 24", "-i -",
                             "pad=6:4",     "libx264",        "yuv420p", ".mp4\n"};
    for (size_t i = 0; i < sizeof needles / sizeof *needles; i++)
        if (!strstr(args, needles[i]))
            fail_msg("'%s' not in the encoder's arguments: %s", needles[i], args);
    assert_non_null(strstr(args, dir));
    assert_null(strstr(args, "-f mp4")); /* the extension names the container */
    free(args);
}

static void test_no_extension_is_mp4(void **state) {
    (void)state;
    const char *enc = script("copy.sh", COPY_ENCODER);
    char target[700], args_path[700];
    snprintf(target, sizeof target, "%s/noext", g_dir);
    snprintf(args_path, sizeof args_path, "%s/args.txt", g_dir);
    float rgb[4 * 2 * 3] = {0};
    nrf_video v;
    assert_int_equal(nrf_video_open(&v, enc, target, 4, 2, 30), NRF_OK);
    assert_int_equal(nrf_video_frame(&v, rgb), NRF_OK);
    assert_int_equal(nrf_video_close(&v), NRF_OK);
    assert_int_equal(file_size(target), 4 * 2 * 3);
    char *args = NULL;
    assert_int_equal(nrf_read_file(args_path, 1 << 16, &args, NULL), NRF_OK);
    assert_non_null(strstr(args, "-f mp4"));
    assert_null(strstr(args, "pad=")); /* even sides: no padding */
    free(args);
}

/* Opens a video to g_dir/name.mp4 with the encoder body, writes `frames` frames and closes it;
 * expects a failure whose message holds each needle and no file left behind. */
static void expect_failure(const char *name, const char *body, int frames, const char *needle1,
                           const char *needle2) {
    char sub[700], target[800];
    snprintf(sub, sizeof sub, "%s/%s", g_dir, name);
    snprintf(target, sizeof target, "%s/out.mp4", sub);
    char sname[100];
    snprintf(sname, sizeof sname, "%s.sh", name);
    const char *enc = body ? script(sname, body) : "/nonexistent/ffmpeg";
    float rgb[8 * 8 * 3];
    for (int i = 0; i < 8 * 8 * 3; i++) rgb[i] = 0.5f;
    nrf_video v;
    nrf_status s = nrf_video_open(&v, enc, target, 8, 8, 30);
    assert_int_equal(s, NRF_OK);
    for (int f = 0; f < frames && s == NRF_OK; f++) s = nrf_video_frame(&v, rgb);
    if (s == NRF_OK) s = nrf_video_close(&v);
    nrf_video_abort(&v);
    if (s == NRF_OK) fail_msg("%s: the video was accepted", name);
    const char *msg = nrf_last_error();
    if (!strstr(msg, target) || (needle1 && !strstr(msg, needle1)) ||
        (needle2 && !strstr(msg, needle2)))
        fail_msg("%s: message '%s' does not name %s, '%s' and '%s'", name, msg, target,
                 needle1 ? needle1 : "", needle2 ? needle2 : "");
    if (strchr(msg, '\n')) fail_msg("%s: message of several lines: '%s'", name, msg);
    assert_int_equal(count_files(sub, "out"), 0);
    assert_int_equal(count_files(sub, ".tmp."), 0);
}

static void test_failures_leave_nothing(void **state) {
    (void)state;
    /* exits non-zero after reading everything: its last line is quoted */
    expect_failure("fails",
                   "cat > /dev/null\necho 'first line' >&2\n"
                   "echo 'Unknown encoder libx264' >&2\nexit 1",
                   2, "failed (exit 1)", "Unknown encoder libx264");
    /* writes its output, then fails: the partial file is removed */
    expect_failure("partial",
                   "for a; do out=\"$a\"; done\nhead -c 10 > \"$out\"\n"
                   "echo 'Conversion failed!' >&2\nexit 1",
                   40, "ffmpeg", "Conversion failed!");
    /* stops reading at once: the frames cannot be delivered */
    expect_failure("quits", "echo 'Invalid argument' >&2\nexit 3", 400, "ffmpeg",
                   "Invalid argument");
    /* succeeds without writing anything */
    expect_failure("nofile", "cat > /dev/null\nexit 0", 1, "wrote no file", NULL);
    /* killed by a signal */
    expect_failure("killed", "kill -9 $$", 1, "ffmpeg", NULL);
    /* cannot be started */
    expect_failure("missing", NULL, 1, "could not be started", NULL);
}

static void test_abort_and_signal_cleanup(void **state) {
    (void)state;
    const char *enc = script("copy.sh", COPY_ENCODER);
    char sub[700], target[800];
    snprintf(sub, sizeof sub, "%s/aborted", g_dir);
    snprintf(target, sizeof target, "%s/out.mp4", sub);
    float rgb[8 * 8 * 3] = {0};
    nrf_video v;
    assert_int_equal(nrf_video_open(&v, enc, target, 8, 8, 30), NRF_OK);
    assert_int_equal(nrf_video_frame(&v, rgb), NRF_OK);
    pid_t pid = v.pid;
    nrf_video_abort(&v);
    assert_int_equal(kill(pid, 0), -1); /* the encoder is gone (reaped) */
    assert_int_equal(count_files(sub, "out"), 0);
    nrf_video_abort(&v); /* twice is safe */

    /* what a fatal-signal handler calls: the encoder is killed and its temporary removed */
    snprintf(sub, sizeof sub, "%s/signalled", g_dir);
    snprintf(target, sizeof target, "%s/out.mp4", sub);
    assert_int_equal(nrf_video_open(&v, enc, target, 8, 8, 30), NRF_OK);
    assert_int_equal(nrf_video_frame(&v, rgb), NRF_OK);
    usleep(100000); /* let the encoder create its output */
    nrf_video_signal_cleanup();
    int st = 0;
    assert_int_equal(waitpid(v.pid, &st, 0), v.pid);
    assert_true(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL);
    assert_int_equal(count_files(sub, ".tmp."), 0);
    v.pid = 0;
    nrf_video_abort(&v);
    assert_int_equal(count_files(sub, "out"), 0);
}

static void test_bad_arguments(void **state) {
    (void)state;
    nrf_video v;
    char target[700];
    snprintf(target, sizeof target, "%s/bad.mp4", g_dir);
    assert_int_equal(nrf_video_open(&v, "/bin/true", target, 0, 8, 30), NRF_ERR_ARG);
    nrf_video_abort(&v);
    assert_int_equal(nrf_video_open(&v, "/bin/true", target, 8, 8, 0), NRF_ERR_ARG);
    nrf_video_abort(&v);
    /* a folder in the way of the target's folder */
    char blocker[700], inside[800];
    snprintf(blocker, sizeof blocker, "%s/afile", g_dir);
    FILE *f = fopen(blocker, "w");
    assert_non_null(f);
    fclose(f);
    snprintf(inside, sizeof inside, "%s/v.mp4", blocker);
    assert_int_not_equal(nrf_video_open(&v, "/bin/true", inside, 8, 8, 30), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), blocker));
    nrf_video_abort(&v);
    assert_int_equal(count_files(g_dir, "bad"), 0);
}

static void test_find_program(void **state) {
    (void)state;
    char path[4200];
    const char *saved = getenv("PATH");
    char *keep = saved ? strdup(saved) : NULL;
    char dirs[1600];
    /* the first directory on PATH that holds an executable of that name; non-executable files
     * and folders of that name are passed over */
    char a[700], b[700], c[800];
    snprintf(a, sizeof a, "%s/bin_a", g_dir);
    snprintf(b, sizeof b, "%s/bin_b", g_dir);
    assert_int_equal(nrf_mkdirs(a), NRF_OK);
    assert_int_equal(nrf_mkdirs(b), NRF_OK);
    snprintf(c, sizeof c, "%s/tool", a);
    FILE *f = fopen(c, "w");
    assert_non_null(f);
    fclose(f); /* not executable */
    snprintf(c, sizeof c, "%s/tool", b);
    f = fopen(c, "w");
    assert_non_null(f);
    fclose(f);
    assert_int_equal(chmod(c, 0755), 0);
    snprintf(c, sizeof c, "%s/dirtool", a);
    assert_int_equal(nrf_mkdirs(c), NRF_OK);
    snprintf(dirs, sizeof dirs, "::%s:%s", a, b);
    setenv("PATH", dirs, 1);
    assert_int_equal(nrf_find_program("tool", path, sizeof path), 1);
    snprintf(c, sizeof c, "%s/tool", b);
    assert_string_equal(path, c);
    assert_int_equal(nrf_find_program("dirtool", path, sizeof path), 0);
    assert_int_equal(nrf_find_program("nonexistent-tool", path, sizeof path), 0);
    unsetenv("PATH");
    assert_int_equal(nrf_find_program("tool", path, sizeof path), 0);
    if (keep) setenv("PATH", keep, 1);
    free(keep);
    assert_int_equal(nrf_find_program("sh", path, sizeof path), 1);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_frames_reach_the_encoder),
        cmocka_unit_test(test_no_extension_is_mp4),
        cmocka_unit_test(test_failures_leave_nothing),
        cmocka_unit_test(test_abort_and_signal_cleanup),
        cmocka_unit_test(test_bad_arguments),
        cmocka_unit_test(test_find_program),
    };
    return nrf_run_tests(tests, setup, teardown);
}
