#include "io/nrf.h"

#include "core/fs.h"

#include <cJSON.h>
#include <errno.h>
#include <stdarg.h>
#include <string.h>
#include <sys/stat.h>
#include <zlib.h>

#if !defined(__BYTE_ORDER__) || __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "nrf.c serves tensor and f64 array data in place and assumes a little-endian host"
#endif

/* ---- layout constants (docs/format.md) ---- */

#define PRE_SIZE 64 /* fixed preamble */
#define PRE_CRC_OFF 60
#define KV_FIXED 8
#define TD_FIXED 64

static uint64_t pad8(uint64_t n) {
    return (n + 7) & ~(uint64_t)7;
}
static uint64_t pad64(uint64_t n) {
    return (n + 63) & ~(uint64_t)63;
}

static uint16_t rd16(const unsigned char *p) {
    uint16_t v;
    memcpy(&v, p, sizeof v);
    return v;
}
static uint32_t rd32(const unsigned char *p) {
    uint32_t v;
    memcpy(&v, p, sizeof v);
    return v;
}
static uint64_t rd64(const unsigned char *p) {
    uint64_t v;
    memcpy(&v, p, sizeof v);
    return v;
}
static void wr16(unsigned char *p, uint16_t v) {
    memcpy(p, &v, sizeof v);
}
static void wr32(unsigned char *p, uint32_t v) {
    memcpy(p, &v, sizeof v);
}
static void wr64(unsigned char *p, uint64_t v) {
    memcpy(p, &v, sizeof v);
}

/* zlib's crc32 takes a uInt length: feed large buffers in pieces. */
static uint32_t crc_update(uint32_t crc, const void *data, uint64_t n) {
    const unsigned char *p = data;
    uLong c = crc;
    while (n > 0) {
        uInt chunk = n > (1u << 30) ? (1u << 30) : (uInt)n;
        c = crc32(c, p, chunk);
        p += chunk;
        n -= chunk;
    }
    return (uint32_t)c;
}
/* Fuzzing builds (fuzz/, the libFuzzer convention) accept any checksum so that mutated files
 * reach the parser behind it; every other build verifies them. */
#ifdef FUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION
#define CHECKSUMS_IGNORED 1
#else
#define CHECKSUMS_IGNORED 0
#endif

static uint32_t crc_of(const void *data, uint64_t n) {
    return crc_update((uint32_t)crc32(0L, Z_NULL, 0), data, n);
}

size_t nrf_dtype_size(nrf_dtype dt) {
    switch (dt) {
    case NRF_DTYPE_F32:
        return 4;
    case NRF_DTYPE_U8:
        return 1;
    case NRF_DTYPE_U32:
        return 4;
    case NRF_DTYPE_BF16:
        return 2;
    }
    return 0;
}

const char *nrf_dtype_name(nrf_dtype dt) {
    switch (dt) {
    case NRF_DTYPE_F32:
        return "f32";
    case NRF_DTYPE_U8:
        return "u8";
    case NRF_DTYPE_U32:
        return "u32";
    case NRF_DTYPE_BF16:
        return "bf16";
    }
    return "?";
}

static const char *type_name(unsigned t) {
    switch (t) {
    case NRF_MF_I64:
        return "i64";
    case NRF_MF_F64:
        return "f64";
    case NRF_MF_STR:
        return "string";
    case NRF_MF_F64S:
        return "f64 array";
    }
    return "unknown";
}

/* Strict UTF-8: no overlong forms, no surrogates, nothing above U+10FFFF. */
static int utf8_valid(const unsigned char *s, size_t n) {
    size_t i = 0;
    while (i < n) {
        unsigned c = s[i];
        if (c < 0x80) {
            i++;
            continue;
        }
        size_t len;
        unsigned cp, min;
        if (c >= 0xc2 && c <= 0xdf)
            len = 2, cp = c & 0x1f, min = 0x80;
        else if (c >= 0xe0 && c <= 0xef)
            len = 3, cp = c & 0x0f, min = 0x800;
        else if (c >= 0xf0 && c <= 0xf4)
            len = 4, cp = c & 0x07, min = 0x10000;
        else
            return 0;
        if (n - i < len) return 0;
        for (size_t k = 1; k < len; k++) {
            if ((s[i + k] & 0xc0) != 0x80) return 0;
            cp = (cp << 6) | (s[i + k] & 0x3f);
        }
        if (cp < min || cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff)) return 0;
        i += len;
    }
    return 1;
}

static nrf_status check_name(const char *what, const char *name) {
    if (!name) return nrf_fail(NRF_ERR_ARG, "%s name is NULL", what);
    size_t n = strlen(name);
    if (n == 0 || n > NRF_MF_MAX_NAME)
        return nrf_fail(NRF_ERR_ARG, "%s name '%.40s' must be 1..%d bytes", what, name,
                        NRF_MF_MAX_NAME);
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)name[i];
        if (c < 0x21 || c > 0x7e)
            return nrf_fail(NRF_ERR_ARG,
                            "%s name '%.40s': only printable ASCII without spaces is allowed", what,
                            name);
    }
    return NRF_OK;
}

/* ================================ writer ================================ */

typedef struct {
    char *key;
    uint16_t type;
    uint32_t len;
    unsigned char *val;
} w_kv;

typedef struct {
    char *name;
    nrf_dtype dt;
    int ndim;
    int64_t shape[NRF_MF_MAX_NDIM];
    uint64_t nbytes;
    void *data;
    uint32_t crc;
} w_tensor;

struct nrf_mf_writer {
    w_kv *kv;
    int nkv, cap_kv;
    w_tensor *t;
    int nt, cap_t;
    uint16_t major, minor;
};

nrf_mf_writer *nrf_mf_writer_new(void) {
    nrf_mf_writer *w = calloc(1, sizeof *w);
    if (!w) {
        nrf_fail(NRF_ERR_NOMEM, "out of memory creating a model writer");
        return NULL;
    }
    w->major = NRF_MF_MAJOR;
    w->minor = NRF_MF_MINOR;
    return w;
}

void nrf_mf_writer_free(nrf_mf_writer *w) {
    if (!w) return;
    for (int i = 0; i < w->nkv; i++) {
        free(w->kv[i].key);
        free(w->kv[i].val);
    }
    for (int i = 0; i < w->nt; i++) {
        free(w->t[i].name);
        free(w->t[i].data);
    }
    free(w->kv);
    free(w->t);
    free(w);
}

void nrf_mf_writer_set_version(nrf_mf_writer *w, uint16_t major, uint16_t minor) {
    w->major = major;
    w->minor = minor;
}

static char *dup_str(const char *s) {
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

/* Takes ownership of val (even on failure). */
static nrf_status set_entry(nrf_mf_writer *w, const char *key, uint16_t type, unsigned char *val,
                            uint32_t len) {
    nrf_status s = check_name("key", key);
    if (s != NRF_OK) {
        free(val);
        return s;
    }
    for (int i = 0; i < w->nkv; i++) {
        if (strcmp(w->kv[i].key, key) == 0) {
            free(w->kv[i].val);
            w->kv[i].type = type;
            w->kv[i].len = len;
            w->kv[i].val = val;
            return NRF_OK;
        }
    }
    if (w->nkv >= NRF_MF_MAX_KEYS) {
        free(val);
        return nrf_fail(NRF_ERR_LIMIT, "key '%s': more than %d metadata keys", key,
                        NRF_MF_MAX_KEYS);
    }
    if (w->nkv == w->cap_kv) {
        int cap = w->cap_kv ? 2 * w->cap_kv : 16;
        w_kv *kv = realloc(w->kv, (size_t)cap * sizeof *kv);
        if (!kv) {
            free(val);
            return nrf_fail(NRF_ERR_NOMEM, "out of memory adding key '%s'", key);
        }
        w->kv = kv;
        w->cap_kv = cap;
    }
    char *k = dup_str(key);
    if (!k) {
        free(val);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory adding key '%s'", key);
    }
    w->kv[w->nkv++] = (w_kv){k, type, len, val};
    return NRF_OK;
}

static nrf_status set_copy(nrf_mf_writer *w, const char *key, uint16_t type, const void *bytes,
                           uint32_t len) {
    unsigned char *val = malloc(len ? len : 1);
    if (!val) return nrf_fail(NRF_ERR_NOMEM, "out of memory setting key '%s'", key);
    if (len) memcpy(val, bytes, len);
    return set_entry(w, key, type, val, len);
}

nrf_status nrf_mf_set_i64(nrf_mf_writer *w, const char *key, int64_t v) {
    return set_copy(w, key, NRF_MF_I64, &v, 8);
}

nrf_status nrf_mf_set_f64(nrf_mf_writer *w, const char *key, double v) {
    return set_copy(w, key, NRF_MF_F64, &v, 8);
}

nrf_status nrf_mf_set_str(nrf_mf_writer *w, const char *key, const char *v) {
    if (!v) return nrf_fail(NRF_ERR_ARG, "key '%s': string value is NULL", key ? key : "?");
    size_t n = strlen(v);
    if (n > NRF_MF_MAX_STR)
        return nrf_fail(NRF_ERR_LIMIT, "key '%s': string of %zu bytes exceeds the %u-byte limit",
                        key ? key : "?", n, NRF_MF_MAX_STR);
    if (!utf8_valid((const unsigned char *)v, n))
        return nrf_fail(NRF_ERR_ARG, "key '%s': string is not valid UTF-8", key ? key : "?");
    return set_copy(w, key, NRF_MF_STR, v, (uint32_t)(n + 1));
}

nrf_status nrf_mf_set_f64s(nrf_mf_writer *w, const char *key, const double *v, int n) {
    if (n < 0 || n > NRF_MF_MAX_F64S)
        return nrf_fail(NRF_ERR_LIMIT, "key '%s': f64 array length %d outside 0..%d",
                        key ? key : "?", n, NRF_MF_MAX_F64S);
    if (n > 0 && !v) return nrf_fail(NRF_ERR_ARG, "key '%s': f64 array is NULL", key ? key : "?");
    return set_copy(w, key, NRF_MF_F64S, v, (uint32_t)n * 8u);
}

nrf_status nrf_mf_set_raw(nrf_mf_writer *w, const char *key, uint16_t type, const void *bytes,
                          uint32_t len) {
    if (len > NRF_MF_MAX_STR + 1u)
        return nrf_fail(NRF_ERR_LIMIT, "key '%s': raw value of %u bytes is too large",
                        key ? key : "?", len);
    if (len && !bytes) return nrf_fail(NRF_ERR_ARG, "key '%s': value is NULL", key ? key : "?");
    return set_copy(w, key, type, bytes, len);
}

nrf_status nrf_mf_add_tensor(nrf_mf_writer *w, const char *name, nrf_dtype dt, int ndim,
                             const int64_t *shape, const void *data) {
    NRF_TRY(check_name("tensor", name));
    size_t es = nrf_dtype_size(dt);
    if (es == 0) return nrf_fail(NRF_ERR_ARG, "tensor '%s': unknown dtype %d", name, (int)dt);
    if (ndim < 0 || ndim > NRF_MF_MAX_NDIM)
        return nrf_fail(NRF_ERR_ARG, "tensor '%s': ndim %d outside 0..%d", name, ndim,
                        NRF_MF_MAX_NDIM);
    if (ndim > 0 && !shape) return nrf_fail(NRF_ERR_ARG, "tensor '%s': shape is NULL", name);
    uint64_t count = 1;
    for (int i = 0; i < ndim; i++) {
        if (shape[i] < 0)
            return nrf_fail(NRF_ERR_ARG, "tensor '%s': negative dimension %lld", name,
                            (long long)shape[i]);
        uint64_t d = (uint64_t)shape[i];
        if (d > NRF_MF_MAX_FILE || (d > 0 && count > NRF_MF_MAX_FILE / d))
            return nrf_fail(NRF_ERR_LIMIT, "tensor '%s' is larger than the %llu-byte file limit",
                            name, (unsigned long long)NRF_MF_MAX_FILE);
        count *= d;
    }
    uint64_t nbytes = count * es;
    if (nbytes > NRF_MF_MAX_FILE)
        return nrf_fail(NRF_ERR_LIMIT, "tensor '%s' is larger than the %llu-byte file limit", name,
                        (unsigned long long)NRF_MF_MAX_FILE);
    if (nbytes > 0 && !data) return nrf_fail(NRF_ERR_ARG, "tensor '%s': data is NULL", name);
    for (int i = 0; i < w->nt; i++)
        if (strcmp(w->t[i].name, name) == 0)
            return nrf_fail(NRF_ERR_ARG, "tensor '%s' added twice", name);
    if (w->nt >= NRF_MF_MAX_TENSORS)
        return nrf_fail(NRF_ERR_LIMIT, "tensor '%s': more than %d tensors", name,
                        NRF_MF_MAX_TENSORS);
    if (w->nt == w->cap_t) {
        int cap = w->cap_t ? 2 * w->cap_t : 16;
        w_tensor *t = realloc(w->t, (size_t)cap * sizeof *t);
        if (!t) return nrf_fail(NRF_ERR_NOMEM, "out of memory adding tensor '%s'", name);
        w->t = t;
        w->cap_t = cap;
    }
    w_tensor t = {0};
    t.name = dup_str(name);
    t.data = malloc(nbytes ? (size_t)nbytes : 1);
    if (!t.name || !t.data) {
        free(t.name);
        free(t.data);
        return nrf_fail(NRF_ERR_NOMEM, "out of memory copying tensor '%s' (%llu bytes)", name,
                        (unsigned long long)nbytes);
    }
    if (nbytes) memcpy(t.data, data, (size_t)nbytes);
    t.dt = dt;
    t.ndim = ndim;
    for (int i = 0; i < ndim; i++) t.shape[i] = shape[i];
    t.nbytes = nbytes;
    t.crc = crc_of(t.data, nbytes);
    w->t[w->nt++] = t;
    return NRF_OK;
}

static nrf_status write_zeros(FILE *f, uint64_t n) {
    static const unsigned char z[64];
    while (n > 0) {
        size_t k = n > sizeof z ? sizeof z : (size_t)n;
        if (fwrite(z, 1, k, f) != k) return NRF_ERR_IO;
        n -= k;
    }
    return NRF_OK;
}

nrf_status nrf_mf_write(nrf_mf_writer *w, const char *path) {
    if (!path) return nrf_fail(NRF_ERR_ARG, "model path is NULL");
    /* Layout. */
    uint64_t hs = 0;
    for (int i = 0; i < w->nkv; i++)
        hs += KV_FIXED + pad8(strlen(w->kv[i].key) + 1) + pad8(w->kv[i].len);
    for (int i = 0; i < w->nt; i++) hs += TD_FIXED + pad8(strlen(w->t[i].name) + 1);
    uint64_t data_off = pad64(PRE_SIZE + hs);
    uint64_t *offs = malloc(sizeof(uint64_t) * (size_t)(w->nt ? w->nt : 1));
    if (!offs) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", path);
    uint64_t end = data_off;
    for (int i = 0; i < w->nt; i++) {
        offs[i] = pad64(end);
        end = offs[i] + w->t[i].nbytes;
        if (end > NRF_MF_MAX_FILE) break;
    }
    if (end > NRF_MF_MAX_FILE || data_off > NRF_MF_MAX_FILE) {
        free(offs);
        return nrf_fail(NRF_ERR_LIMIT, "%s: model would exceed the %llu-byte file limit", path,
                        (unsigned long long)NRF_MF_MAX_FILE);
    }
    uint64_t file_size = end;

    /* Preamble + header + padding up to the first tensor, built in memory. */
    unsigned char *h = calloc(1, (size_t)data_off);
    if (!h) {
        free(offs);
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory building the header", path);
    }
    memcpy(h, NRF_MF_MAGIC, NRF_MF_MAGIC_LEN);
    wr16(h + 8, w->major);
    wr16(h + 10, w->minor);
    wr32(h + 12, 0);
    wr64(h + 16, file_size);
    wr64(h + 24, hs);
    wr64(h + 32, data_off);
    wr32(h + 40, (uint32_t)w->nkv);
    wr32(h + 44, (uint32_t)w->nt);
    unsigned char *p = h + PRE_SIZE;
    for (int i = 0; i < w->nkv; i++) {
        const w_kv *e = &w->kv[i];
        size_t kl = strlen(e->key) + 1;
        wr16(p, (uint16_t)kl);
        wr16(p + 2, e->type);
        wr32(p + 4, e->len);
        p += KV_FIXED;
        memcpy(p, e->key, kl);
        p += pad8(kl);
        if (e->len) memcpy(p, e->val, e->len);
        p += pad8(e->len);
    }
    for (int i = 0; i < w->nt; i++) {
        const w_tensor *t = &w->t[i];
        size_t nl = strlen(t->name) + 1;
        wr16(p, (uint16_t)nl);
        p[2] = (unsigned char)t->dt;
        p[3] = (unsigned char)t->ndim;
        wr32(p + 4, 0);
        for (int d = 0; d < NRF_MF_MAX_NDIM; d++)
            wr64(p + 8 + 8 * d, d < t->ndim ? (uint64_t)t->shape[d] : 0);
        wr64(p + 40, offs[i]);
        wr64(p + 48, t->nbytes);
        wr32(p + 56, t->crc);
        wr32(p + 60, 0);
        p += TD_FIXED;
        memcpy(p, t->name, nl);
        p += pad8(nl);
    }
    NRF_ASSERT((uint64_t)(p - h) == PRE_SIZE + hs);
    uint32_t crc = crc_of(h, PRE_CRC_OFF);
    crc = crc_update(crc, h + PRE_SIZE, data_off - PRE_SIZE);
    wr32(h + PRE_CRC_OFF, crc);

    nrf_atomic_file af;
    nrf_status s = nrf_atomic_open(&af, path);
    if (s != NRF_OK) {
        free(h);
        free(offs);
        return s;
    }
    int bad = fwrite(h, 1, (size_t)data_off, af.f) != (size_t)data_off;
    uint64_t pos = data_off;
    for (int i = 0; i < w->nt && !bad; i++) {
        if (write_zeros(af.f, offs[i] - pos) != NRF_OK)
            bad = 1;
        else if (w->t[i].nbytes &&
                 fwrite(w->t[i].data, 1, (size_t)w->t[i].nbytes, af.f) != w->t[i].nbytes)
            bad = 1;
        pos = offs[i] + w->t[i].nbytes;
    }
    int err = errno;
    free(h);
    free(offs);
    if (bad) {
        nrf_atomic_abort(&af);
        return nrf_fail(NRF_ERR_IO, "%s: write failed: %s", path, strerror(err ? err : EIO));
    }
    return nrf_atomic_commit(&af);
}

/* ================================ reader ================================ */

typedef struct {
    const char *key;
    uint16_t type;
    uint32_t len;
    const unsigned char *val;
} r_kv;

typedef struct {
    const char *name;
    nrf_dtype dt;
    int ndim;
    int64_t shape[NRF_MF_MAX_NDIM];
    uint64_t off, nbytes, count;
    uint32_t crc;
} r_tensor;

struct nrf_mf {
    char *path;
    unsigned char *buf; /* whole file, 64-byte aligned */
    size_t len;
    int major, minor;
    uint32_t nkv, nt;
    r_kv *kv;         /* file order */
    r_kv **kv_sorted; /* by key, for lookup */
    r_tensor *t;
    r_tensor **t_sorted;
};

static nrf_status bad(nrf_status s, const char *path, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static nrf_status bad(nrf_status s, const char *path, const char *fmt, ...) {
    char msg[768];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return nrf_fail(s, "%s: %s", path, msg);
}

void nrf_mf_close(nrf_mf *r) {
    if (!r) return;
    free(r->path);
    free(r->buf);
    free(r->kv);
    free(r->kv_sorted);
    free(r->t);
    free(r->t_sorted);
    free(r);
}

static int cmp_kv(const void *a, const void *b) {
    return strcmp((*(r_kv *const *)a)->key, (*(r_kv *const *)b)->key);
}
static int cmp_t(const void *a, const void *b) {
    return strcmp((*(r_tensor *const *)a)->name, (*(r_tensor *const *)b)->name);
}

/* Validates a NUL-terminated name of name_len bytes (NUL included) at p: 1..255 printable
 * ASCII characters without spaces. */
static int name_ok(const unsigned char *p, uint32_t name_len) {
    if (name_len < 2 || name_len > NRF_MF_MAX_NAME + 1) return 0;
    if (p[name_len - 1] != 0) return 0;
    /* Same charset the writer enforces: names end up in messages and on terminals. */
    for (uint32_t i = 0; i + 1 < name_len; i++)
        if (p[i] < 0x21 || p[i] > 0x7e) return 0;
    return 1;
}

/* Parses and validates r->buf[0..r->len). Everything read from the file is checked against
 * the file length before it is used. */
static nrf_status parse(nrf_mf *r) {
    const char *path = r->path;
    const unsigned char *b = r->buf;
    const uint64_t len = r->len;

    if (len < NRF_MF_MAGIC_LEN) {
        if (len > 0 && memcmp(b, NRF_MF_MAGIC, (size_t)len) == 0)
            return bad(NRF_ERR_FORMAT, path, "truncated (%llu bytes)", (unsigned long long)len);
        return bad(NRF_ERR_FORMAT, path, "not a nerfc model file (%s)",
                   len ? "bad magic" : "empty file");
    }
    if (memcmp(b, NRF_MF_MAGIC, NRF_MF_MAGIC_LEN) != 0)
        return bad(NRF_ERR_FORMAT, path, "not a nerfc model file (bad magic)");
    if (len < 12)
        return bad(NRF_ERR_FORMAT, path, "truncated (%llu bytes)", (unsigned long long)len);
    r->major = rd16(b + 8);
    r->minor = rd16(b + 10);
    if (r->major > NRF_MF_MAJOR)
        return bad(NRF_ERR_FORMAT, path,
                   "written by a newer nerfc (format version %d.x); this build reads %d.x",
                   r->major, NRF_MF_MAJOR);
    if (r->major < 1)
        return bad(NRF_ERR_FORMAT, path, "unsupported format version %d.%d; this build reads %d.x",
                   r->major, r->minor, NRF_MF_MAJOR);
    if (len < PRE_SIZE)
        return bad(NRF_ERR_FORMAT, path, "truncated (%llu bytes, preamble needs %d)",
                   (unsigned long long)len, PRE_SIZE);
    uint64_t file_size = rd64(b + 16);
    uint64_t hs = rd64(b + 24);
    uint64_t data_off = rd64(b + 32);
    uint32_t nkv = rd32(b + 40);
    uint32_t nt = rd32(b + 44);
    if (file_size > len)
        return bad(NRF_ERR_FORMAT, path,
                   "truncated or corrupt: the preamble (byte 16) records %llu bytes, the file has "
                   "%llu",
                   (unsigned long long)file_size, (unsigned long long)len);
    if (file_size < len)
        return bad(NRF_ERR_FORMAT, path, "%llu unexpected trailing bytes after the model data",
                   (unsigned long long)(len - file_size));
    if (data_off < PRE_SIZE || data_off > len || hs > data_off - PRE_SIZE)
        return bad(NRF_ERR_FORMAT, path,
                   "corrupt preamble (header size %llu, data offset %llu, file size %llu)",
                   (unsigned long long)hs, (unsigned long long)data_off, (unsigned long long)len);
    uint32_t crc = crc_of(b, PRE_CRC_OFF);
    crc = crc_update(crc, b + PRE_SIZE, data_off - PRE_SIZE);
    uint32_t stored = rd32(b + PRE_CRC_OFF);
    if (crc != stored && !CHECKSUMS_IGNORED)
        return bad(NRF_ERR_FORMAT, path,
                   "header checksum mismatch (stored %08x, computed %08x): file is corrupt", stored,
                   crc);
    if (nkv > NRF_MF_MAX_KEYS)
        return bad(NRF_ERR_LIMIT, path, "%u metadata keys exceed the limit of %d", nkv,
                   NRF_MF_MAX_KEYS);
    if (nt > NRF_MF_MAX_TENSORS)
        return bad(NRF_ERR_LIMIT, path, "%u tensors exceed the limit of %d", nt,
                   NRF_MF_MAX_TENSORS);
    /* Every entry needs at least its fixed part: this bounds the counts by the header size
     * before anything is allocated. */
    if ((uint64_t)nkv * (KV_FIXED + 8) + (uint64_t)nt * (TD_FIXED + 8) > hs)
        return bad(NRF_ERR_FORMAT, path, "%u keys and %u tensors cannot fit in a %llu-byte header",
                   nkv, nt, (unsigned long long)hs);
    r->kv = calloc(nkv ? nkv : 1, sizeof *r->kv);
    r->kv_sorted = calloc(nkv ? nkv : 1, sizeof *r->kv_sorted);
    r->t = calloc(nt ? nt : 1, sizeof *r->t);
    r->t_sorted = calloc(nt ? nt : 1, sizeof *r->t_sorted);
    if (!r->kv || !r->kv_sorted || !r->t || !r->t_sorted)
        return bad(NRF_ERR_NOMEM, path, "out of memory indexing the header");

    uint64_t pos = PRE_SIZE;
    const uint64_t hend = PRE_SIZE + hs;
    for (uint32_t i = 0; i < nkv; i++) {
        if (hend - pos < KV_FIXED)
            return bad(NRF_ERR_FORMAT, path, "metadata entry %u runs past the header", i);
        const unsigned char *e = b + pos;
        uint32_t kl = rd16(e), vl = rd32(e + 4);
        uint16_t type = rd16(e + 2);
        if (pad8(kl) + pad8(vl) > hend - pos - KV_FIXED)
            return bad(NRF_ERR_FORMAT, path, "metadata entry %u runs past the header", i);
        const unsigned char *k = e + KV_FIXED;
        if (!name_ok(k, kl)) return bad(NRF_ERR_FORMAT, path, "metadata entry %u: bad key", i);
        const unsigned char *v = k + pad8(kl);
        const char *key = (const char *)k;
        switch (type) {
        case NRF_MF_I64:
        case NRF_MF_F64:
            if (vl != 8)
                return bad(NRF_ERR_FORMAT, path, "key '%s': %s value of %u bytes, expected 8", key,
                           type_name(type), vl);
            break;
        case NRF_MF_STR:
            if (vl < 1 || v[vl - 1] != 0 || memchr(v, 0, vl - 1) != NULL)
                return bad(NRF_ERR_FORMAT, path, "key '%s': malformed string", key);
            if (vl - 1 > NRF_MF_MAX_STR)
                return bad(NRF_ERR_LIMIT, path, "key '%s': string exceeds %u bytes", key,
                           NRF_MF_MAX_STR);
            if (!utf8_valid(v, vl - 1))
                return bad(NRF_ERR_FORMAT, path, "key '%s': string is not valid UTF-8", key);
            break;
        case NRF_MF_F64S:
            if (vl % 8 != 0 || vl / 8 > NRF_MF_MAX_F64S)
                return bad(NRF_ERR_FORMAT, path, "key '%s': malformed f64 array (%u bytes)", key,
                           vl);
            break;
        default:
            break; /* unknown type from a newer minor: kept, ignored */
        }
        r->kv[i] = (r_kv){key, type, vl, v};
        r->kv_sorted[i] = &r->kv[i];
        pos += KV_FIXED + pad8(kl) + pad8(vl);
    }
    for (uint32_t i = 0; i < nt; i++) {
        if (hend - pos < TD_FIXED)
            return bad(NRF_ERR_FORMAT, path, "tensor entry %u runs past the header", i);
        const unsigned char *e = b + pos;
        uint32_t nl = rd16(e);
        if (pad8(nl) > hend - pos - TD_FIXED)
            return bad(NRF_ERR_FORMAT, path, "tensor entry %u runs past the header", i);
        const unsigned char *n = e + TD_FIXED;
        if (!name_ok(n, nl)) return bad(NRF_ERR_FORMAT, path, "tensor entry %u: bad name", i);
        r_tensor *t = &r->t[i];
        t->name = (const char *)n;
        unsigned dt = e[2];
        t->ndim = e[3];
        size_t es = nrf_dtype_size((nrf_dtype)dt);
        if (es == 0) return bad(NRF_ERR_FORMAT, path, "tensor '%s': unknown dtype %u", t->name, dt);
        t->dt = (nrf_dtype)dt;
        if (t->ndim > NRF_MF_MAX_NDIM)
            return bad(NRF_ERR_FORMAT, path, "tensor '%s': ndim %d exceeds %d", t->name, t->ndim,
                       NRF_MF_MAX_NDIM);
        uint64_t count = 1;
        for (int d = 0; d < t->ndim; d++) {
            uint64_t dim = rd64(e + 8 + 8 * d);
            if (dim > NRF_MF_MAX_FILE || (dim > 0 && count > NRF_MF_MAX_FILE / dim))
                return bad(NRF_ERR_FORMAT, path, "tensor '%s': shape exceeds the file size limit",
                           t->name);
            count *= dim;
            t->shape[d] = (int64_t)dim;
        }
        t->count = count;
        t->off = rd64(e + 40);
        t->nbytes = rd64(e + 48);
        t->crc = rd32(e + 56);
        if (count > len / es || count * es != t->nbytes)
            return bad(NRF_ERR_FORMAT, path,
                       "tensor '%s': %llu bytes do not match its shape (%llu x %zu bytes)", t->name,
                       (unsigned long long)t->nbytes, (unsigned long long)count, es);
        if (t->off % NRF_MF_TENSOR_ALIGN != 0 || t->off < data_off || t->off > len ||
            t->nbytes > len - t->off)
            return bad(NRF_ERR_FORMAT, path,
                       "tensor '%s': data at offset %llu (+%llu bytes) lies outside the data "
                       "section or is misaligned",
                       t->name, (unsigned long long)t->off, (unsigned long long)t->nbytes);
        r->t_sorted[i] = t;
        pos += TD_FIXED + pad8(nl);
    }
    /* Bytes between the last entry and the header end are ignored (room for a newer minor). */

    qsort(r->kv_sorted, nkv, sizeof *r->kv_sorted, cmp_kv);
    for (uint32_t i = 1; i < nkv; i++)
        if (strcmp(r->kv_sorted[i - 1]->key, r->kv_sorted[i]->key) == 0)
            return bad(NRF_ERR_FORMAT, path, "key '%s' appears twice", r->kv_sorted[i]->key);
    qsort(r->t_sorted, nt, sizeof *r->t_sorted, cmp_t);
    for (uint32_t i = 1; i < nt; i++)
        if (strcmp(r->t_sorted[i - 1]->name, r->t_sorted[i]->name) == 0)
            return bad(NRF_ERR_FORMAT, path, "tensor '%s' appears twice", r->t_sorted[i]->name);
    r->nkv = nkv;
    r->nt = nt;

    for (uint32_t i = 0; i < nt; i++) {
        const r_tensor *t = &r->t[i];
        uint32_t c = crc_of(b + t->off, t->nbytes);
        if (c != t->crc && !CHECKSUMS_IGNORED)
            return bad(NRF_ERR_FORMAT, path,
                       "tensor '%s' (bytes %llu to %llu): checksum mismatch (stored %08x, "
                       "computed %08x): file is corrupt",
                       t->name, (unsigned long long)t->off,
                       (unsigned long long)(t->off + t->nbytes), t->crc, c);
    }
    return NRF_OK;
}

static nrf_status new_reader(nrf_mf **out, const char *name, size_t len) {
    nrf_mf *r = calloc(1, sizeof *r);
    if (!r) return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory", name);
    r->path = dup_str(name);
    r->buf = aligned_alloc(NRF_MF_TENSOR_ALIGN, (size_t)pad64(len ? len : 1));
    r->len = len;
    if (!r->path || !r->buf) {
        nrf_mf_close(r);
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory reading %zu bytes", name, len);
    }
    *out = r;
    return NRF_OK;
}

static nrf_status finish_open(nrf_mf **out, nrf_mf *r) {
    nrf_status s = parse(r);
    if (s != NRF_OK) {
        nrf_mf_close(r);
        return s;
    }
    *out = r;
    return NRF_OK;
}

nrf_status nrf_mf_open_buffer(nrf_mf **out, const char *name, const void *data, size_t len) {
    *out = NULL;
    if (!name) name = "(buffer)";
    if (len > NRF_MF_MAX_FILE)
        return nrf_fail(NRF_ERR_LIMIT, "%s: %zu bytes exceed the %llu-byte model file limit", name,
                        len, (unsigned long long)NRF_MF_MAX_FILE);
    if (len && !data) return nrf_fail(NRF_ERR_ARG, "%s: data is NULL", name);
    nrf_mf *r;
    NRF_TRY(new_reader(&r, name, len));
    if (len) memcpy(r->buf, data, len);
    return finish_open(out, r);
}

nrf_status nrf_mf_open(nrf_mf **out, const char *path) {
    *out = NULL;
    if (!path) return nrf_fail(NRF_ERR_ARG, "model path is NULL");
    /* Like nrf_read_file (bounded by size before allocating), but into an aligned buffer so
     * tensor data is served 64-byte aligned. */
    FILE *f = fopen(path, "rb");
    if (!f) return nrf_fail(NRF_ERR_IO, "%s: cannot open: %s", path, strerror(errno));
    struct stat st;
    if (fstat(fileno(f), &st) != 0 || !S_ISREG(st.st_mode)) {
        fclose(f);
        return nrf_fail(NRF_ERR_IO, "%s: not a regular file", path);
    }
    if ((unsigned long long)st.st_size > NRF_MF_MAX_FILE) {
        fclose(f);
        return nrf_fail(NRF_ERR_LIMIT, "%s: file is %lld bytes, limit is %llu", path,
                        (long long)st.st_size, (unsigned long long)NRF_MF_MAX_FILE);
    }
    size_t n = (size_t)st.st_size;
    nrf_mf *r;
    nrf_status s = new_reader(&r, path, n);
    if (s != NRF_OK) {
        fclose(f);
        return s;
    }
    size_t got = n ? fread(r->buf, 1, n, f) : 0;
    int err = errno;
    fclose(f);
    if (got != n) {
        nrf_mf_close(r);
        return nrf_fail(NRF_ERR_IO, "%s: short read (%zu of %zu bytes): %s", path, got, n,
                        strerror(err ? err : EIO));
    }
    return finish_open(out, r);
}

static const r_kv *find_kv(const nrf_mf *r, const char *key) {
    if (!key) return NULL;
    size_t lo = 0, hi = r->nkv;
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        int c = strcmp(r->kv_sorted[mid]->key, key);
        if (c == 0) return r->kv_sorted[mid];
        if (c < 0)
            lo = mid + 1;
        else
            hi = mid;
    }
    return NULL;
}

static const r_tensor *find_t(const nrf_mf *r, const char *name) {
    if (!name) return NULL;
    size_t lo = 0, hi = r->nt;
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        int c = strcmp(r->t_sorted[mid]->name, name);
        if (c == 0) return r->t_sorted[mid];
        if (c < 0)
            lo = mid + 1;
        else
            hi = mid;
    }
    return NULL;
}

static nrf_status get_typed(const nrf_mf *r, const char *key, unsigned type, const r_kv **e) {
    *e = find_kv(r, key);
    if (!*e) return nrf_fail(NRF_ERR_FORMAT, "%s: missing key '%s'", r->path, key ? key : "");
    if ((*e)->type != type) {
        if ((*e)->type >= NRF_MF_I64 && (*e)->type <= NRF_MF_F64S)
            return nrf_fail(NRF_ERR_FORMAT, "%s: key '%s' is a %s, expected a %s", r->path, key,
                            type_name((*e)->type), type_name(type));
        return nrf_fail(NRF_ERR_FORMAT, "%s: key '%s' has unknown type %u, expected a %s", r->path,
                        key, (unsigned)(*e)->type, type_name(type));
    }
    return NRF_OK;
}

nrf_status nrf_mf_get_i64(const nrf_mf *r, const char *key, int64_t *v) {
    const r_kv *e;
    NRF_TRY(get_typed(r, key, NRF_MF_I64, &e));
    memcpy(v, e->val, 8);
    return NRF_OK;
}

nrf_status nrf_mf_get_f64(const nrf_mf *r, const char *key, double *v) {
    const r_kv *e;
    NRF_TRY(get_typed(r, key, NRF_MF_F64, &e));
    memcpy(v, e->val, 8);
    return NRF_OK;
}

nrf_status nrf_mf_get_str(const nrf_mf *r, const char *key, const char **v) {
    const r_kv *e;
    NRF_TRY(get_typed(r, key, NRF_MF_STR, &e));
    *v = (const char *)e->val;
    return NRF_OK;
}

nrf_status nrf_mf_get_f64s(const nrf_mf *r, const char *key, const double **v, int *n) {
    const r_kv *e;
    NRF_TRY(get_typed(r, key, NRF_MF_F64S, &e));
    *v = (const double *)(const void *)e->val; /* 8-byte aligned by construction */
    *n = (int)(e->len / 8);
    return NRF_OK;
}

int nrf_mf_has(const nrf_mf *r, const char *key) {
    return find_kv(r, key) != NULL;
}

int nrf_mf_has_tensor(const nrf_mf *r, const char *name) {
    return find_t(r, name) != NULL;
}

static void shape_str(char *out, size_t cap, int ndim, const int64_t *shape) {
    size_t n = 0;
    n += (size_t)snprintf(out + n, cap - n, "[");
    for (int d = 0; d < ndim && n < cap; d++)
        n += (size_t)snprintf(out + n, cap - n, "%s%lld", d ? ", " : "", (long long)shape[d]);
    if (n < cap) snprintf(out + n, cap - n, "]");
}

nrf_status nrf_mf_tensor(const nrf_mf *r, const char *name, nrf_dtype dt, int64_t expect_count,
                         const void **data, int *ndim, int64_t shape[4]) {
    const r_tensor *t = find_t(r, name);
    if (!t) return nrf_fail(NRF_ERR_FORMAT, "%s: missing tensor '%s'", r->path, name ? name : "");
    if (t->dt != dt)
        return nrf_fail(NRF_ERR_FORMAT, "%s: tensor '%s' is %s, expected %s", r->path, name,
                        nrf_dtype_name(t->dt), nrf_dtype_name(dt));
    if (expect_count >= 0 && (uint64_t)expect_count != t->count) {
        char sh[128];
        shape_str(sh, sizeof sh, t->ndim, t->shape);
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: tensor '%s' has %llu elements (shape %s), expected %lld", r->path,
                        name, (unsigned long long)t->count, sh, (long long)expect_count);
    }
    if (data) *data = r->buf + t->off;
    if (ndim) *ndim = t->ndim;
    if (shape)
        for (int d = 0; d < NRF_MF_MAX_NDIM; d++) shape[d] = d < t->ndim ? t->shape[d] : 0;
    return NRF_OK;
}

void nrf_mf_version(const nrf_mf *r, int *major, int *minor) {
    if (major) *major = r->major;
    if (minor) *minor = r->minor;
}

const char *nrf_mf_path(const nrf_mf *r) {
    return r->path;
}

int nrf_mf_tensor_count(const nrf_mf *r) {
    return (int)r->nt;
}

void nrf_mf_tensor_at(const nrf_mf *r, int i, const char **name, nrf_dtype *dt, int *ndim,
                      int64_t shape[4]) {
    NRF_ASSERT(i >= 0 && (uint32_t)i < r->nt);
    const r_tensor *t = &r->t[i];
    if (name) *name = t->name;
    if (dt) *dt = t->dt;
    if (ndim) *ndim = t->ndim;
    if (shape)
        for (int d = 0; d < NRF_MF_MAX_NDIM; d++) shape[d] = d < t->ndim ? t->shape[d] : 0;
}

/* ---- printing ---- */

#define PRINT_STR_INLINE 100 /* strings up to this many bytes, on one line, are shown whole */
#define PRINT_JSON_LINES 120 /* a whole training configuration */
#define PRINT_F64S 16

static void print_f64(FILE *out, double v) {
    char buf[40];
    for (int prec = 15; prec <= 17; prec++) { /* shortest of these that round-trips */
        snprintf(buf, sizeof buf, "%.*g", prec, v);
        if (strtod(buf, NULL) == v) break;
    }
    fputs(buf, out);
}

/* Prints s[0..n) quoted, escaping quotes, backslashes and control characters. */
static void print_escaped(FILE *out, const char *s, size_t n) {
    fputc('"', out);
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)s[i];
        if (c == '"' || c == '\\')
            fprintf(out, "\\%c", c);
        else if (c == '\n')
            fputs("\\n", out);
        else if (c == '\t')
            fputs("\\t", out);
        else if (c < 0x20 || c == 0x7f)
            fprintf(out, "\\x%02x", c);
        else if (c == 0xc2 && i + 1 < n && (unsigned char)s[i + 1] < 0xa0) /* C1 controls */
            fprintf(out, "\\u%04x", (unsigned char)s[++i]);
        else
            fputc(c, out);
    }
    fputc('"', out);
}

/* Cuts n back so it does not split a UTF-8 sequence. */
static size_t utf8_cut(const char *s, size_t n) {
    while (n > 0 && ((unsigned char)s[n] & 0xc0) == 0x80) n--;
    return n;
}

static int ends_with(const char *s, const char *suffix) {
    size_t a = strlen(s), b = strlen(suffix);
    return a >= b && strcmp(s + a - b, suffix) == 0;
}

static void print_json(FILE *out, const char *pretty, int indent) {
    int lines = 0, total = 1;
    for (const char *p = pretty; *p; p++) total += *p == '\n';
    const char *p = pretty;
    while (*p && lines < PRINT_JSON_LINES) {
        fprintf(out, "%*s", indent, "");
        int lead = 1; /* cJSON indents with tabs and puts one after each ':' */
        for (; *p && *p != '\n'; p++) {
            if (*p == '\t')
                fputs(lead ? "  " : " ", out);
            else {
                lead = 0;
                fputc(*p, out);
            }
        }
        fputc('\n', out);
        if (*p) p++;
        lines++;
    }
    if (*p) fprintf(out, "%*s... (%d more lines)\n", indent, "", total - lines);
}

static void print_str_value(FILE *out, const char *key, const char *s, size_t n, int indent) {
    if (n > 0 && (ends_with(key, ".json") || s[0] == '{' || s[0] == '[')) {
        cJSON *j = cJSON_ParseWithLength(s, n);
        if (j) {
            char *flat = cJSON_PrintUnformatted(j);
            if (flat && strlen(flat) <= PRINT_STR_INLINE) {
                fprintf(out, "%s  (json)\n", flat);
                cJSON_free(flat);
                cJSON_Delete(j);
                return;
            }
            cJSON_free(flat);
            char *pretty = cJSON_Print(j);
            cJSON_Delete(j);
            if (pretty) {
                fprintf(out, "(json, %zu bytes)\n", n);
                print_json(out, pretty, indent);
                cJSON_free(pretty);
                return;
            }
        }
    }
    if (n <= PRINT_STR_INLINE) {
        print_escaped(out, s, n);
        fputc('\n', out);
        return;
    }
    size_t cut = utf8_cut(s, n < PRINT_STR_INLINE ? n : PRINT_STR_INLINE);
    print_escaped(out, s, cut);
    fprintf(out, "...  (string, %zu bytes)\n", n);
}

static void print_bytes(FILE *out, unsigned long long n) {
    if (n < 1024)
        fprintf(out, "%llu B", n);
    else if (n < 1024ull * 1024)
        fprintf(out, "%.1f KiB", (double)n / 1024);
    else if (n < 1024ull * 1024 * 1024)
        fprintf(out, "%.1f MiB", (double)n / (1024.0 * 1024));
    else
        fprintf(out, "%.2f GiB", (double)n / (1024.0 * 1024 * 1024));
}

void nrf_mf_print(const nrf_mf *r, FILE *out) {
    fprintf(out, "%s: nerfc model, format %d.%d", r->path, r->major, r->minor);
    if (r->minor > NRF_MF_MINOR)
        fprintf(out, " (newer than this build's %d.%d; unknown entries ignored)", NRF_MF_MAJOR,
                NRF_MF_MINOR);
    fprintf(out, ", %zu bytes (", r->len);
    print_bytes(out, r->len);
    fprintf(out, ")\n");

    fprintf(out, "metadata (%u keys):\n", r->nkv);
    int kw = 0;
    for (uint32_t i = 0; i < r->nkv; i++) {
        int l = (int)strlen(r->kv[i].key);
        if (l > kw) kw = l;
    }
    if (kw > 32) kw = 32;
    for (uint32_t i = 0; i < r->nkv; i++) {
        const r_kv *e = &r->kv[i];
        fprintf(out, "  %-*s = ", kw, e->key);
        switch (e->type) {
        case NRF_MF_I64: {
            int64_t v;
            memcpy(&v, e->val, 8);
            fprintf(out, "%lld\n", (long long)v);
            break;
        }
        case NRF_MF_F64: {
            double v;
            memcpy(&v, e->val, 8);
            print_f64(out, v);
            fputc('\n', out);
            break;
        }
        case NRF_MF_STR:
            print_str_value(out, e->key, (const char *)e->val, e->len - 1, 6);
            break;
        case NRF_MF_F64S: {
            uint32_t n = e->len / 8;
            fputc('[', out);
            for (uint32_t k = 0; k < n && k < PRINT_F64S; k++) {
                double v;
                memcpy(&v, e->val + 8 * k, 8);
                if (k) fputs(", ", out);
                print_f64(out, v);
            }
            if (n > PRINT_F64S) fprintf(out, ", ... (%u values)", n);
            fputs("]\n", out);
            break;
        }
        default:
            fprintf(out, "(unknown type %u, %u bytes; ignored)\n", (unsigned)e->type, e->len);
            break;
        }
    }

    fprintf(out, "tensors (%u):\n", r->nt);
    int nw = 4;
    for (uint32_t i = 0; i < r->nt; i++) {
        int l = (int)strlen(r->t[i].name);
        if (l > nw) nw = l;
    }
    if (nw > 40) nw = 40;
    if (r->nt)
        fprintf(out, "  %-*s  %-5s  %-22s  %12s  %s\n", nw, "name", "dtype", "shape", "bytes",
                "crc32");
    unsigned long long params = 0, elems = 0, data_bytes = 0;
    for (uint32_t i = 0; i < r->nt; i++) {
        const r_tensor *t = &r->t[i];
        char sh[128];
        shape_str(sh, sizeof sh, t->ndim, t->shape);
        fprintf(out, "  %-*s  %-5s  %-22s  %12llu  %08x\n", nw, t->name, nrf_dtype_name(t->dt), sh,
                (unsigned long long)t->nbytes, t->crc);
        elems += t->count;
        data_bytes += t->nbytes;
        if (t->dt == NRF_DTYPE_F32 || t->dt == NRF_DTYPE_BF16) params += t->count;
    }
    fprintf(out, "parameters: %llu (f32/bf16 elements; %llu elements in all tensors)\n", params,
            elems);
    fprintf(out, "tensor data: %llu bytes (", data_bytes);
    print_bytes(out, data_bytes);
    fprintf(out, "); file size: %zu bytes (", r->len);
    print_bytes(out, r->len);
    fprintf(out, ")\n");
}
