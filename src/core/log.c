#include "core/log.h"

#include <stdarg.h>
#include <stdio.h>
#include <time.h>
#include <unistd.h>

static int quiet, muted;
static int line_open;
static double last_plain = -1e30;

double nrf_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

void nrf_log_set_quiet(int q) {
    quiet = q;
}

void nrf_log_mute(int m) {
    muted = m;
}

void nrf_log(const char *fmt, ...) {
    if (quiet || muted) return;
    if (line_open) nrf_progress_end();
    va_list ap;
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

void nrf_progress(int force, const char *fmt, ...) {
    if (quiet || muted) return;
    char buf[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (isatty(2)) {
        fprintf(stderr, "\r\033[K%s", buf);
        fflush(stderr);
        line_open = 1;
    } else {
        double t = nrf_now();
        if (!force && t - last_plain < 10.0) return;
        last_plain = t;
        fprintf(stderr, "%s\n", buf);
    }
}

void nrf_progress_end(void) {
    if (line_open) {
        fputc('\n', stderr);
        line_open = 0;
    }
}
