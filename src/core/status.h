/* Status codes, error messages and always-on assertions.
 * Library functions that can fail return nrf_status and leave a one-line, human-readable
 * reason in a thread-local buffer (nrf_last_error()). The library never calls exit(). */
#ifndef NRF_CORE_STATUS_H
#define NRF_CORE_STATUS_H

#include <stdio.h>
#include <stdlib.h>

typedef enum {
    NRF_OK = 0,
    NRF_ERR_ARG,    /* bad argument or option */
    NRF_ERR_IO,     /* file missing, unreadable, unwritable */
    NRF_ERR_FORMAT, /* file exists but its contents are malformed */
    NRF_ERR_LIMIT,  /* input exceeds a documented limit */
    NRF_ERR_NOMEM,  /* allocation failed */
    NRF_ERR_STATE   /* operation not valid now (e.g. interrupted) */
} nrf_status;

/* Sets the thread-local error message (printf-style) and returns s. */
nrf_status nrf_fail(nrf_status s, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Prefixes the current message with "prefix: ". Returns s. */
nrf_status nrf_fail_prefix(nrf_status s, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));
const char *nrf_last_error(void);
const char *nrf_status_name(nrf_status s);

#define NRF_TRY(expr)                                                                              \
    do {                                                                                           \
        nrf_status nrf_try_s_ = (expr);                                                            \
        if (nrf_try_s_ != NRF_OK) return nrf_try_s_;                                               \
    } while (0)

#define NRF_ASSERT(cond)                                                                           \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            fprintf(stderr, "nerfc: internal error: %s:%d: assertion '%s' failed\n", __FILE__,     \
                    __LINE__, #cond);                                                              \
            abort();                                                                               \
        }                                                                                          \
    } while (0)

#endif
