#include "core/cpu.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int forced = -1;

static nrf_simd_level detect(void) {
    __builtin_cpu_init();
    nrf_simd_level l = NRF_SIMD_SCALAR;
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) l = NRF_SIMD_AVX2;
    if (l == NRF_SIMD_AVX2 && __builtin_cpu_supports("avx512f") &&
        __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl") &&
        __builtin_cpu_supports("avx512dq"))
        l = NRF_SIMD_AVX512;
    const char *env = getenv("NRF_SIMD");
    if (env) {
        nrf_simd_level cap = l;
        if (!strcmp(env, "scalar"))
            cap = NRF_SIMD_SCALAR;
        else if (!strcmp(env, "avx2"))
            cap = NRF_SIMD_AVX2;
        else if (!strcmp(env, "avx512"))
            cap = NRF_SIMD_AVX512;
        if (cap < l) l = cap;
    }
    return l;
}

nrf_simd_level nrf_cpu_simd(void) {
    static int cached = -1;
    if (forced >= 0) return (nrf_simd_level)forced;
    if (cached < 0) cached = (int)detect();
    return (nrf_simd_level)cached;
}

void nrf_cpu_force_simd(int level) {
    forced = level;
}

const char *nrf_simd_name(nrf_simd_level l) {
    switch (l) {
    case NRF_SIMD_SCALAR:
        return "scalar";
    case NRF_SIMD_AVX2:
        return "avx2";
    case NRF_SIMD_AVX512:
        return "avx512";
    }
    return "?";
}

const char *nrf_cpu_model(void) {
    static char model[256];
    if (model[0]) return model;
    snprintf(model, sizeof model, "unknown");
    FILE *f = fopen("/proc/cpuinfo", "r");
    if (!f) return model;
    char line[512];
    while (fgets(line, sizeof line, f)) {
        if (!strncmp(line, "model name", 10)) {
            char *p = strchr(line, ':');
            if (p) {
                p++;
                while (*p == ' ') p++;
                snprintf(model, sizeof model, "%s", p);
                model[strcspn(model, "\n")] = 0;
            }
            break;
        }
    }
    fclose(f);
    return model;
}
