#include "core/status.h"

#include <stdarg.h>
#include <string.h>

static _Thread_local char nrf_err_buf[1024];

nrf_status nrf_fail(nrf_status s, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(nrf_err_buf, sizeof nrf_err_buf, fmt, ap);
    va_end(ap);
    return s;
}

nrf_status nrf_fail_prefix(nrf_status s, const char *fmt, ...) {
    char prefix[512], old[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(prefix, sizeof prefix, fmt, ap);
    va_end(ap);
    memcpy(old, nrf_err_buf, sizeof old);
    size_t n = strlen(prefix);
    if (n > sizeof nrf_err_buf - 3) n = sizeof nrf_err_buf - 3;
    memcpy(nrf_err_buf, prefix, n);
    memcpy(nrf_err_buf + n, ": ", 2);
    size_t room = sizeof nrf_err_buf - n - 3;
    size_t m = strnlen(old, room);
    memcpy(nrf_err_buf + n + 2, old, m);
    nrf_err_buf[n + 2 + m] = 0;
    return s;
}

const char *nrf_last_error(void) {
    return nrf_err_buf[0] ? nrf_err_buf : "unknown error";
}

const char *nrf_status_name(nrf_status s) {
    switch (s) {
    case NRF_OK:
        return "ok";
    case NRF_ERR_ARG:
        return "bad argument";
    case NRF_ERR_IO:
        return "i/o error";
    case NRF_ERR_FORMAT:
        return "bad format";
    case NRF_ERR_LIMIT:
        return "limit exceeded";
    case NRF_ERR_NOMEM:
        return "out of memory";
    case NRF_ERR_STATE:
        return "bad state";
    }
    return "unknown";
}
