/* Shared by the libFuzzer targets: each target writes its input to files in a private scratch
 * folder (the loaders under test take paths, as the program does) and calls the loader. A loader
 * may fail in any way it likes on bad input; what the fuzzer looks for is a crash, a hang, a
 * sanitizer report, a leak or an allocation past -malloc_limit_mb. */
#ifndef NRF_FUZZ_COMMON_H
#define NRF_FUZZ_COMMON_H

#include "core/log.h"
#include "core/status.h"
#include "io/image.h"

#include <ftw.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* Separates the files of a multi-file input (COLMAP's cameras, images, points3D). */
#define FUZZ_SEP "\n--nrf-file--\n"

static char fuzz_dir[4096];

static int fuzz_rm(const char *p, const struct stat *sb, int flag, struct FTW *ftw) {
    (void)sb, (void)flag, (void)ftw;
    return remove(p);
}

static void fuzz_cleanup(void) {
    if (fuzz_dir[0]) nftw(fuzz_dir, fuzz_rm, 8, FTW_DEPTH | FTW_PHYS);
}

/* The scratch folder, made once per process (in /dev/shm when there is one). */
static inline const char *fuzz_scratch(void) {
    if (fuzz_dir[0]) return fuzz_dir;
    const char *base = access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp";
    snprintf(fuzz_dir, sizeof fuzz_dir, "%s/nrf-fuzz-XXXXXX", base);
    if (!mkdtemp(fuzz_dir)) {
        perror("mkdtemp");
        abort();
    }
    atexit(fuzz_cleanup);
    nrf_log_set_quiet(1);
    return fuzz_dir;
}

/* Writes n bytes to scratch/name and returns the full path (static buffer per slot). */
static inline const char *fuzz_write(const char *name, const uint8_t *data, size_t n) {
    static char paths[8][4200];
    static int slot;
    char *p = paths[slot++ & 7];
    snprintf(p, 4200, "%s/%s", fuzz_scratch(), name);
    FILE *f = fopen(p, "wb");
    if (!f || (n && fwrite(data, 1, n, f) != n) || fclose(f) != 0) {
        perror(p);
        abort();
    }
    return p;
}

static inline void fuzz_remove(const char *name) {
    char p[4200];
    snprintf(p, sizeof p, "%s/%s", fuzz_scratch(), name);
    unlink(p);
}

/* Splits data at FUZZ_SEP into at most max parts; returns the count, parts[i]/lens[i] set. */
static inline int fuzz_split(const uint8_t *data, size_t n, int max, const uint8_t **parts,
                             size_t *lens) {
    const size_t sl = sizeof FUZZ_SEP - 1;
    int k = 0;
    size_t start = 0;
    for (size_t i = 0; k < max - 1 && i + sl <= n; i++)
        if (!memcmp(data + i, FUZZ_SEP, sl)) {
            parts[k] = data + start, lens[k] = i - start, k++;
            start = i + sl;
            i += sl - 1;
        }
    parts[k] = data + start, lens[k] = n - start, k++;
    return k;
}

/* Writes a w x h PNG with c channels, byte i = px(i), to scratch/name (setup, once). */
static inline void fuzz_write_png(const char *name, int w, int h, int c, uint8_t (*px)(int)) {
    nrf_image img;
    char p[4200];
    if (nrf_image_alloc(&img, w, h, c) != NRF_OK) abort();
    for (int i = 0; i < w * h * c; i++) img.data[i] = px(i);
    snprintf(p, sizeof p, "%s/%s", fuzz_scratch(), name);
    if (nrf_image_write_png(p, &img) != NRF_OK) abort();
    nrf_image_free(&img);
}

/* NRF_FUZZ_VERBOSE=1: prints each loader's verdict (to check that seeds load). */
static inline nrf_status fuzz_verdict(const char *what, nrf_status s) {
    static int verbose = -1;
    if (verbose < 0) verbose = getenv("NRF_FUZZ_VERBOSE") != NULL;
    if (verbose) fprintf(stderr, "%s: %s\n", what, s == NRF_OK ? "ok" : nrf_last_error());
    return s;
}

#endif
