#include "core/fs.h"

#include <cjson/cJSON.h>

#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

nrf_status nrf_atomic_open(nrf_atomic_file *af, const char *path) {
    memset(af, 0, sizeof *af);
    if (strlen(path) >= sizeof af->path) return nrf_fail(NRF_ERR_ARG, "%s: path too long", path);
    snprintf(af->path, sizeof af->path, "%s", path);
    snprintf(af->tmp, sizeof af->tmp, "%s.tmp.%ld", path, (long)getpid());
    af->f = fopen(af->tmp, "wb");
    if (!af->f) return nrf_fail(NRF_ERR_IO, "%s: cannot create: %s", path, strerror(errno));
    return NRF_OK;
}

nrf_status nrf_atomic_commit(nrf_atomic_file *af) {
    if (!af->f) return nrf_fail(NRF_ERR_STATE, "%s: not open", af->path);
    int bad = ferror(af->f);
    if (fflush(af->f) != 0) bad = 1;
    if (!bad && fsync(fileno(af->f)) != 0) bad = 1;
    int err = errno;
    if (fclose(af->f) != 0) bad = 1;
    af->f = NULL;
    if (bad) {
        unlink(af->tmp);
        return nrf_fail(NRF_ERR_IO, "%s: write failed: %s", af->path, strerror(err ? err : EIO));
    }
    if (rename(af->tmp, af->path) != 0) {
        err = errno;
        unlink(af->tmp);
        return nrf_fail(NRF_ERR_IO, "%s: cannot rename into place: %s", af->path, strerror(err));
    }
    return NRF_OK;
}

void nrf_atomic_abort(nrf_atomic_file *af) {
    if (af->f) {
        fclose(af->f);
        af->f = NULL;
    }
    if (af->tmp[0]) unlink(af->tmp);
}

nrf_status nrf_write_file_atomic(const char *path, const void *data, size_t n) {
    nrf_atomic_file af;
    NRF_TRY(nrf_atomic_open(&af, path));
    if (n && fwrite(data, 1, n, af.f) != n) {
        nrf_atomic_abort(&af);
        return nrf_fail(NRF_ERR_IO, "%s: write failed: %s", path, strerror(errno));
    }
    return nrf_atomic_commit(&af);
}

nrf_status nrf_read_file(const char *path, size_t max_bytes, char **out, size_t *out_len) {
    *out = NULL;
    if (out_len) *out_len = 0;
    FILE *f = fopen(path, "rb");
    if (!f) return nrf_fail(NRF_ERR_IO, "%s: cannot open: %s", path, strerror(errno));
    struct stat st;
    if (fstat(fileno(f), &st) != 0 || !S_ISREG(st.st_mode)) {
        fclose(f);
        return nrf_fail(NRF_ERR_IO, "%s: not a regular file", path);
    }
    if ((unsigned long long)st.st_size > max_bytes) {
        fclose(f);
        return nrf_fail(NRF_ERR_LIMIT, "%s: file is %lld bytes, limit is %zu", path,
                        (long long)st.st_size, max_bytes);
    }
    size_t n = (size_t)st.st_size;
    char *buf = malloc(n + 1);
    if (!buf) {
        fclose(f);
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory reading %zu bytes", path, n);
    }
    size_t got = fread(buf, 1, n, f);
    fclose(f);
    if (got != n) {
        free(buf);
        return nrf_fail(NRF_ERR_IO, "%s: short read (%zu of %zu bytes)", path, got, n);
    }
    buf[n] = 0;
    *out = buf;
    if (out_len) *out_len = n;
    return NRF_OK;
}

nrf_status nrf_mkdirs(const char *path) {
    char buf[4096];
    if (strlen(path) >= sizeof buf) return nrf_fail(NRF_ERR_ARG, "%s: path too long", path);
    snprintf(buf, sizeof buf, "%s", path);
    for (char *p = buf + 1; *p; p++) {
        if (*p == '/') {
            *p = 0;
            if (mkdir(buf, 0777) != 0 && errno != EEXIST)
                return nrf_fail(NRF_ERR_IO, "%s: cannot create directory: %s", buf,
                                strerror(errno));
            *p = '/';
        }
    }
    if (mkdir(buf, 0777) != 0 && errno != EEXIST)
        return nrf_fail(NRF_ERR_IO, "%s: cannot create directory: %s", buf, strerror(errno));
    struct stat st;
    if (stat(buf, &st) != 0 || !S_ISDIR(st.st_mode))
        return nrf_fail(NRF_ERR_IO, "%s: exists and is not a directory", buf);
    return NRF_OK;
}

nrf_status nrf_mkdirs_parent(const char *path) {
    const char *slash = strrchr(path, '/');
    if (!slash || slash == path) return NRF_OK;
    char dir[4096];
    if ((size_t)(slash - path) >= sizeof dir)
        return nrf_fail(NRF_ERR_ARG, "%s: path too long", path);
    snprintf(dir, sizeof dir, "%.*s", (int)(slash - path), path);
    return nrf_mkdirs(dir);
}

int nrf_file_exists(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

nrf_status nrf_path_join(char *out, size_t cap, const char *dir, const char *name) {
    int n;
    if (name[0] == '/' || !dir || !dir[0])
        n = snprintf(out, cap, "%s", name);
    else
        n = snprintf(out, cap, "%s/%s", dir, name);
    if (n < 0 || (size_t)n >= cap) return nrf_fail(NRF_ERR_ARG, "%s/%s: path too long", dir, name);
    return NRF_OK;
}

nrf_status nrf_path_with_ext(const char *path, const char *ext, char *out, size_t cap) {
    const char *slash = strrchr(path, '/'), *dot = strrchr(path, '.');
    size_t stem = dot && (!slash || dot > slash) ? (size_t)(dot - path) : strlen(path);
    if (stem + strlen(ext) + 1 > cap) return nrf_fail(NRF_ERR_ARG, "%s: path too long", path);
    memcpy(out, path, stem);
    strcpy(out + stem, ext);
    return NRF_OK;
}

int nrf_find_program(const char *name, char *out, size_t cap) {
    const char *path = getenv("PATH");
    if (!path || !name || !*name || cap == 0) return 0;
    while (*path) {
        const char *e = strchr(path, ':');
        size_t n = e ? (size_t)(e - path) : strlen(path);
        if (n > 0 && n + strlen(name) + 2 <= cap) {
            snprintf(out, cap, "%.*s/%s", (int)n, path, name);
            struct stat st;
            if (stat(out, &st) == 0 && S_ISREG(st.st_mode) && access(out, X_OK) == 0) return 1;
        }
        path += n + (e ? 1 : 0);
    }
    out[0] = 0;
    return 0;
}

nrf_status nrf_read_json(const char *path, size_t max_bytes, cJSON **root) {
    char *text = NULL;
    size_t len = 0;
    NRF_TRY(nrf_read_file(path, max_bytes, &text, &len));
    const char *err_at = NULL;
    *root = cJSON_ParseWithOpts(text, &err_at, 1);
    long off = err_at ? (long)(err_at - text) : -1;
    free(text);
    if (!*root) return nrf_fail(NRF_ERR_FORMAT, "%s: malformed JSON near byte %ld", path, off);
    return NRF_OK;
}
