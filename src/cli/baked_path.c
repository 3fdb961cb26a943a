/* --baked of render, eval and view: the asset export baked writes. */
#include "cli/cli.h"

#include "core/fs.h"

#include <stdio.h>
#include <string.h>
#include <sys/stat.h>

const char *nrf_cli_baked_path(const char *arg, char *buf, size_t cap) {
    struct stat st;
    if (stat(arg, &st) == 0 && S_ISDIR(st.st_mode) &&
        nrf_path_join(buf, cap, arg, "baked.nrf") == NRF_OK)
        return buf;
    snprintf(buf, cap, "%s", arg);
    return buf;
}

int nrf_cli_model_or_baked(const char *cmd, const char **model, const char *baked, char *buf,
                           size_t cap) {
    if (!baked) return 0;
    if (*model) {
        fprintf(stderr, "nerfc %s: --model and --baked: give one of them\n", cmd);
        return 2;
    }
    *model = nrf_cli_baked_path(baked, buf, cap);
    return 0;
}
