#include "core/limits.h"

#include <errno.h>
#include <stdlib.h>

nrf_limits nrf_limit = {NRF_DEFAULT_MAX_IMAGE_SIDE, NRF_DEFAULT_MAX_IMAGE_PIXELS,
                        NRF_DEFAULT_MAX_FRAMES, NRF_DEFAULT_MAX_POINTS};

nrf_status nrf_limits_from_env(void) {
    struct {
        const char *name;
        long long ceiling;
        long long *field;
    } vars[] = {{"NERFC_MAX_IMAGE_SIDE", 65535, NULL},
                {"NERFC_MAX_IMAGE_PIXELS", 1ll << 30, NULL},
                {"NERFC_MAX_FRAMES", 10000000, NULL},
                {"NERFC_MAX_POINTS", 1ll << 30, NULL}};
    nrf_limits next = nrf_limit;
    vars[0].field = &next.image_side;
    vars[1].field = &next.image_pixels;
    vars[2].field = &next.frames;
    vars[3].field = &next.points;
    for (size_t i = 0; i < sizeof vars / sizeof *vars; i++) {
        const char *v = getenv(vars[i].name);
        if (!v) continue;
        char *end;
        errno = 0;
        long long x = strtoll(v, &end, 10);
        if (!v[0] || *end || errno || x < 1 || x > vars[i].ceiling)
            return nrf_fail(NRF_ERR_ARG, "%s='%s' is not a whole number in [1, %lld]", vars[i].name,
                            v, vars[i].ceiling);
        *vars[i].field = x;
    }
    nrf_limit = next;
    return NRF_OK;
}
