/* NumPy .npy reader: see npy.h. Layout: "\x93NUMPY", major, minor, header length (uint16 LE for
 * version 1, uint32 LE for 2 and 3), the header dict (ASCII/latin-1 or UTF-8, padded with
 * spaces and ended by '\n'), then the raw data. */
#include "io/npy.h"

#include "core/fs.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

void nrf_npy_free(nrf_npy *a) {
    free(a->data);
    memset(a, 0, sizeof *a);
}

/* ------------------------------------------------------------------------ header dict parser */

typedef struct {
    const char *path;
    const char *s, *p, *end; /* header text [s, end), cursor p */
    size_t base;             /* file offset of s */
} hparse;

static size_t hoff(const hparse *h) {
    return h->base + (size_t)(h->p - h->s);
}

static void skip_ws(hparse *h) {
    while (h->p < h->end && (*h->p == ' ' || *h->p == '\t' || *h->p == '\n' || *h->p == '\r'))
        h->p++;
}

static nrf_status hfail(const hparse *h, const char *what) {
    if (h->p >= h->end)
        return nrf_fail(NRF_ERR_FORMAT, "%s: .npy header ends early (byte %zu): %s", h->path,
                        hoff(h), what);
    unsigned char c = (unsigned char)*h->p;
    if (c >= 0x20 && c < 0x7f)
        return nrf_fail(NRF_ERR_FORMAT, "%s: .npy header byte %zu ('%c'): %s", h->path, hoff(h), c,
                        what);
    return nrf_fail(NRF_ERR_FORMAT, "%s: .npy header byte %zu (0x%02x): %s", h->path, hoff(h), c,
                    what);
}

static int accept(hparse *h, char c) {
    skip_ws(h);
    if (h->p < h->end && *h->p == c) {
        h->p++;
        return 1;
    }
    return 0;
}

/* A quoted Python string without escapes, copied into buf. */
static nrf_status parse_str(hparse *h, char *buf, size_t cap) {
    skip_ws(h);
    if (h->p >= h->end || (*h->p != '\'' && *h->p != '"'))
        return hfail(h, "expected a quoted string");
    char q = *h->p++;
    size_t n = 0;
    while (h->p < h->end && *h->p != q) {
        if (*h->p == '\\') return hfail(h, "escapes in strings are not supported");
        if ((unsigned char)*h->p < 0x20) return hfail(h, "control character in a string");
        if (n + 1 >= cap) return hfail(h, "string too long");
        buf[n++] = *h->p++;
    }
    if (h->p >= h->end) return hfail(h, "unterminated string");
    h->p++;
    buf[n] = 0;
    return NRF_OK;
}

static nrf_status parse_bool(hparse *h, int *v) {
    skip_ws(h);
    size_t left = (size_t)(h->end - h->p);
    if (left >= 4 && !memcmp(h->p, "True", 4)) {
        h->p += 4, *v = 1;
    } else if (left >= 5 && !memcmp(h->p, "False", 5)) {
        h->p += 5, *v = 0;
    } else
        return hfail(h, "'fortran_order' must be True or False");
    return NRF_OK;
}

/* '(' [int (',' int)* [',']] ')' ; ints are non-negative, optionally with a Python 2 'L'. */
static nrf_status parse_shape(hparse *h, size_t *shape, int *ndim) {
    *ndim = 0;
    if (!accept(h, '(')) return hfail(h, "'shape' must be a tuple");
    if (accept(h, ')')) return NRF_OK;
    for (;;) {
        skip_ws(h);
        if (h->p >= h->end || *h->p < '0' || *h->p > '9')
            return hfail(h, "expected a non-negative integer in 'shape'");
        if (*ndim == NRF_NPY_MAX_DIMS) {
            nrf_fail(NRF_ERR_LIMIT, "%s: .npy header byte %zu: more than %d dimensions in 'shape'",
                     h->path, hoff(h), NRF_NPY_MAX_DIMS);
            return NRF_ERR_LIMIT;
        }
        size_t v = 0;
        while (h->p < h->end && *h->p >= '0' && *h->p <= '9') {
            size_t d = (size_t)(*h->p - '0');
            if (v > (SIZE_MAX - d) / 10) return hfail(h, "dimension in 'shape' is too large");
            v = v * 10 + d;
            h->p++;
        }
        if (h->p < h->end && (*h->p == 'L' || *h->p == 'l')) h->p++;
        shape[(*ndim)++] = v;
        if (accept(h, ')')) return NRF_OK;
        if (!accept(h, ',')) return hfail(h, "expected ',' or ')' in 'shape'");
        if (accept(h, ')')) return NRF_OK;
    }
}

typedef struct {
    char descr[32];
    int fortran;
    size_t shape[NRF_NPY_MAX_DIMS];
    int ndim;
} npy_header;

static nrf_status parse_header(hparse *h, npy_header *hd) {
    int have_descr = 0, have_fortran = 0, have_shape = 0;
    if (!accept(h, '{')) return hfail(h, "header is not a dict literal (expected '{')");
    for (;;) {
        if (accept(h, '}')) break;
        char key[64];
        NRF_TRY(parse_str(h, key, sizeof key));
        if (!accept(h, ':')) return hfail(h, "expected ':' after a key");
        if (!strcmp(key, "descr")) {
            if (have_descr) return hfail(h, "duplicate key 'descr'");
            skip_ws(h);
            if (h->p < h->end && (*h->p == '[' || *h->p == '{'))
                return hfail(h, "structured dtypes are not supported");
            NRF_TRY(parse_str(h, hd->descr, sizeof hd->descr));
            have_descr = 1;
        } else if (!strcmp(key, "fortran_order")) {
            if (have_fortran) return hfail(h, "duplicate key 'fortran_order'");
            NRF_TRY(parse_bool(h, &hd->fortran));
            have_fortran = 1;
        } else if (!strcmp(key, "shape")) {
            if (have_shape) return hfail(h, "duplicate key 'shape'");
            NRF_TRY(parse_shape(h, hd->shape, &hd->ndim));
            have_shape = 1;
        } else {
            nrf_fail(NRF_ERR_FORMAT, "%s: .npy header byte %zu: unexpected key '%s'", h->path,
                     hoff(h), key);
            return NRF_ERR_FORMAT;
        }
        if (accept(h, '}')) break;
        if (!accept(h, ',')) return hfail(h, "expected ',' or '}' in the header dict");
    }
    skip_ws(h);
    if (h->p != h->end) return hfail(h, "unexpected text after the header dict");
    const char *missing = !have_descr     ? "descr"
                          : !have_fortran ? "fortran_order"
                          : !have_shape   ? "shape"
                                          : NULL;
    if (missing)
        return nrf_fail(NRF_ERR_FORMAT, "%s: .npy header (bytes %zu-%zu) has no '%s' key", h->path,
                        h->base, h->base + (size_t)(h->end - h->s), missing);
    return NRF_OK;
}

/* ------------------------------------------------------------------------------ data types */

typedef enum { T_F8, T_F4, T_U1 } npy_type;

static int parse_descr(const char *d, npy_type *t, int *big) {
    *big = 0;
    if (!strcmp(d, "<f8")) return *t = T_F8, 1;
    if (!strcmp(d, ">f8")) return *t = T_F8, *big = 1, 1;
    if (!strcmp(d, "<f4")) return *t = T_F4, 1;
    if (!strcmp(d, ">f4")) return *t = T_F4, *big = 1, 1;
    if (!strcmp(d, "|u1") || !strcmp(d, "<u1") || !strcmp(d, ">u1") || !strcmp(d, "u1") ||
        !strcmp(d, "|B") || !strcmp(d, "B"))
        return *t = T_U1, 1;
    return 0;
}

static uint64_t load_uint(const unsigned char *b, int n, int big) {
    uint64_t u = 0;
    for (int k = 0; k < n; k++) u |= (uint64_t)b[big ? n - 1 - k : k] << (8 * k);
    return u;
}

static double load_value(const unsigned char *b, npy_type t, int big) {
    if (t == T_F8) {
        uint64_t u = load_uint(b, 8, big);
        double v;
        memcpy(&v, &u, sizeof v);
        return v;
    }
    if (t == T_F4) {
        uint32_t u = (uint32_t)load_uint(b, 4, big);
        float v;
        memcpy(&v, &u, sizeof v);
        return v;
    }
    return b[0];
}

static void shape_str(char *buf, size_t cap, const size_t *shape, int ndim) {
    size_t n = (size_t)snprintf(buf, cap, "(");
    for (int k = 0; k < ndim && n < cap; k++)
        n += (size_t)snprintf(buf + n, cap - n, "%s%zu", k ? ", " : "", shape[k]);
    if (n < cap) n += (size_t)snprintf(buf + n, cap - n, ndim == 1 ? ",)" : ")");
}

/* ---------------------------------------------------------------------------------- reader */

static nrf_status decode(const char *path, const unsigned char *buf, size_t len, nrf_npy *out) {
    static const unsigned char magic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
    if (len < 10)
        return nrf_fail(NRF_ERR_FORMAT, "%s: file is %zu bytes, too short for an .npy header", path,
                        len);
    if (memcmp(buf, magic, 6) != 0)
        return nrf_fail(NRF_ERR_FORMAT, "%s: not an .npy file (bad magic at byte 0)", path);
    int major = buf[6], minor = buf[7];
    if ((major != 1 && major != 2 && major != 3) || minor != 0)
        return nrf_fail(NRF_ERR_FORMAT, "%s: unsupported .npy format version %d.%d (byte 6)", path,
                        major, minor);
    size_t pre = major == 1 ? 10 : 12;
    if (len < pre)
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: file is %zu bytes, too short for an .npy version %d header", path, len,
                        major);
    size_t hlen = (size_t)load_uint(buf + 8, major == 1 ? 2 : 4, 0);
    if (hlen > NRF_NPY_MAX_HEADER)
        return nrf_fail(NRF_ERR_LIMIT, "%s: .npy header length %zu (byte 8) exceeds the limit %d",
                        path, hlen, NRF_NPY_MAX_HEADER);
    if (hlen > len - pre)
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: .npy header length %zu (byte 8) runs past the end of the file "
                        "(%zu bytes)",
                        path, hlen, len);
    hparse h = {path, (const char *)buf + pre, (const char *)buf + pre,
                (const char *)buf + pre + hlen, pre};
    npy_header hd;
    memset(&hd, 0, sizeof hd);
    NRF_TRY(parse_header(&h, &hd));
    npy_type t;
    int big;
    if (!parse_descr(hd.descr, &t, &big))
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: .npy dtype '%s' is not supported (only '<f8', '<f4', '>f8', '>f4', "
                        "'|u1')",
                        path, hd.descr);
    size_t item = t == T_F8 ? 8 : t == T_F4 ? 4 : 1;
    char sh[160];
    shape_str(sh, sizeof sh, hd.shape, hd.ndim);
    size_t count = 1;
    for (int k = 0; k < hd.ndim; k++) {
        if (hd.shape[k] && count > SIZE_MAX / hd.shape[k])
            return nrf_fail(NRF_ERR_LIMIT, "%s: .npy shape %s: element count overflows", path, sh);
        count *= hd.shape[k];
    }
    if (count > SIZE_MAX / sizeof(double))
        return nrf_fail(NRF_ERR_LIMIT, "%s: .npy shape %s: element count overflows", path, sh);
    size_t have = len - pre - hlen, want = count * item;
    if (want != have)
        return nrf_fail(NRF_ERR_FORMAT,
                        "%s: .npy shape %s of '%s' needs %zu data bytes but the file has %zu "
                        "after the header (from byte %zu)",
                        path, sh, hd.descr, want, have, pre + hlen);
    memset(out, 0, sizeof *out);
    out->ndim = hd.ndim;
    for (int k = 0; k < hd.ndim; k++) out->shape[k] = hd.shape[k];
    out->count = count;
    if (count == 0) return NRF_OK;
    out->data = malloc(count * sizeof(double));
    if (!out->data) {
        memset(out, 0, sizeof *out);
        return nrf_fail(NRF_ERR_NOMEM, "%s: out of memory for %zu values", path, count);
    }
    const unsigned char *src = buf + pre + hlen;
    if (!hd.fortran || hd.ndim < 2) {
        for (size_t i = 0; i < count; i++) out->data[i] = load_value(src + i * item, t, big);
        return NRF_OK;
    }
    /* Fortran order: the first index varies fastest in the file; scatter into C order. */
    size_t cstride[NRF_NPY_MAX_DIMS], idx[NRF_NPY_MAX_DIMS] = {0};
    cstride[hd.ndim - 1] = 1;
    for (int k = hd.ndim - 2; k >= 0; k--) cstride[k] = cstride[k + 1] * hd.shape[k + 1];
    for (size_t i = 0; i < count; i++) {
        size_t dst = 0;
        for (int k = 0; k < hd.ndim; k++) dst += idx[k] * cstride[k];
        out->data[dst] = load_value(src + i * item, t, big);
        for (int k = 0; k < hd.ndim; k++) {
            if (++idx[k] < hd.shape[k]) break;
            idx[k] = 0;
        }
    }
    return NRF_OK;
}

nrf_status nrf_npy_read(const char *path, size_t max_bytes, nrf_npy *out) {
    memset(out, 0, sizeof *out);
    char *buf = NULL;
    size_t len = 0;
    NRF_TRY(nrf_read_file(path, max_bytes, &buf, &len));
    nrf_status s = decode(path, (const unsigned char *)buf, len, out);
    free(buf);
    return s;
}
