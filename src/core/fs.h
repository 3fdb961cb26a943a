/* File-system helpers: atomic writes, directory creation, bounded whole-file reads. */
#ifndef NRF_CORE_FS_H
#define NRF_CORE_FS_H

#include "core/status.h"

#include <stddef.h>
#include <stdio.h>

/* An output file written to "<path>.tmp.<pid>" and renamed over <path> on commit, so a
 * reader never sees a half-written file and an interrupted write leaves the old one intact. */
typedef struct {
    FILE *f;
    char path[4096];
    char tmp[4200];
} nrf_atomic_file;

nrf_status nrf_atomic_open(nrf_atomic_file *af, const char *path);
/* Flushes, fsyncs and renames; on any failure removes the temporary and reports. */
nrf_status nrf_atomic_commit(nrf_atomic_file *af);
/* Removes the temporary; safe to call after a failed commit or on an unopened struct. */
void nrf_atomic_abort(nrf_atomic_file *af);

/* Writes a whole buffer atomically. */
nrf_status nrf_write_file_atomic(const char *path, const void *data, size_t n);

/* Reads a whole file (NUL-terminated for convenience); fails if larger than max_bytes. */
nrf_status nrf_read_file(const char *path, size_t max_bytes, char **out, size_t *out_len);
/* Reads and parses the JSON file at path (at most max_bytes); a parse error names the byte
 * offset. The caller frees *root with cJSON_Delete. */
struct cJSON;
nrf_status nrf_read_json(const char *path, size_t max_bytes, struct cJSON **root);

/* mkdir -p. */
nrf_status nrf_mkdirs(const char *path);
/* mkdir -p of the folder that will hold the file at path (nothing when path has no folder). */
nrf_status nrf_mkdirs_parent(const char *path);
int nrf_file_exists(const char *path);
/* out = dir + "/" + name (name used as is when absolute). */
nrf_status nrf_path_join(char *out, size_t cap, const char *dir, const char *name);
/* out = path with its extension (after the last '.' of its file name, if any) replaced by ext
 * (".png"). */
nrf_status nrf_path_with_ext(const char *path, const char *ext, char *out, size_t cap);
/* The full path of the executable `name` on PATH (the first directory holding it), written to
 * out; returns 0 when there is none (or PATH is unset). */
int nrf_find_program(const char *name, char *out, size_t cap);

#endif
