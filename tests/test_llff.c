/* The .npy reader (round trips of every supported dtype and header version, Fortran order,
 * malformed files) and the LLFF loader (pose conversion against hand-computed matrices,
 * rescaling, recentring, images_N selection, bad captures) and its spiral render path. Every
 * file is written by the test itself into a mkdtemp folder that is removed at the end. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/status.h"
#include "io/image.h"
#include "io/npy.h"
#include "scene/camera.h"
#include "scene/desc.h"
#include "scene/load.h"
#include "scene/llff.h"

#include <ftw.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* Paths here are short (a mkdtemp folder plus a few names); the buffers are generous. */
#ifndef __clang__
#pragma GCC diagnostic ignored "-Wformat-truncation"
#endif

static char g_dir[4096];

static int rm_cb(const char *path, const struct stat *sb, int flag, struct FTW *ftw) {
    (void)sb;
    (void)flag;
    (void)ftw;
    return remove(path);
}

static int setup_dir(void **state) {
    (void)state;
    snprintf(g_dir, sizeof g_dir, "/tmp/nrf_llff_XXXXXX");
    if (!mkdtemp(g_dir)) return -1;
    return 0;
}

static int teardown_dir(void **state) {
    (void)state;
    nftw(g_dir, rm_cb, 16, FTW_DEPTH | FTW_PHYS);
    return 0;
}

static const char *tpath(char *buf, size_t cap, const char *name) {
    snprintf(buf, cap, "%s/%s", g_dir, name);
    return buf;
}

static void write_bytes(const char *path, const void *data, size_t n) {
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    if (n) assert_int_equal(fwrite(data, 1, n, f), n);
    assert_int_equal(fclose(f), 0);
}

static void mkdir_p(const char *path) {
    if (mkdir(path, 0755) != 0) {
        struct stat st;
        assert_int_equal(stat(path, &st), 0);
        assert_true(S_ISDIR(st.st_mode));
    }
}

/* ------------------------------------------------------------------------------ npy writer */

/* Builds an .npy file in memory from a header dict text and raw data bytes, padding the
 * header with spaces and a '\n' to a multiple of 64 as NumPy does. Returns the length. */
static size_t build_npy(uint8_t *buf, size_t cap, int version, const char *dict, const void *data,
                        size_t nbytes) {
    size_t pre = version == 1 ? 10 : 12, dl = strlen(dict);
    size_t total = pre + dl + 1;
    size_t pad = (64 - total % 64) % 64;
    size_t hlen = dl + pad + 1;
    assert_true(pre + hlen + nbytes <= cap);
    memcpy(buf, "\x93NUMPY", 6);
    buf[6] = (uint8_t)version;
    buf[7] = 0;
    if (version == 1) {
        buf[8] = (uint8_t)(hlen & 255), buf[9] = (uint8_t)(hlen >> 8);
    } else {
        for (int k = 0; k < 4; k++) buf[8 + k] = (uint8_t)(hlen >> (8 * k));
    }
    memcpy(buf + pre, dict, dl);
    memset(buf + pre + dl, ' ', pad);
    buf[pre + dl + pad] = '\n';
    if (nbytes) memcpy(buf + pre + hlen, data, nbytes);
    return pre + hlen + nbytes;
}

static void put_le(uint8_t *p, uint64_t v, int n, int big) {
    for (int k = 0; k < n; k++) p[big ? n - 1 - k : k] = (uint8_t)(v >> (8 * k));
}

/* Encodes count doubles as dtype ('f8', 'f4' or 'u1', big-endian when big) into out. */
static size_t encode(uint8_t *out, const double *v, size_t count, char kind, int big) {
    size_t item = kind == '8' ? 8 : kind == '4' ? 4 : 1;
    for (size_t i = 0; i < count; i++) {
        if (kind == '8') {
            uint64_t u;
            memcpy(&u, &v[i], 8);
            put_le(out + i * 8, u, 8, big);
        } else if (kind == '4') {
            float f = (float)v[i];
            uint32_t u;
            memcpy(&u, &f, 4);
            put_le(out + i * 4, u, 4, big);
        } else {
            out[i] = (uint8_t)v[i];
        }
    }
    return count * item;
}

/* Writes a C-order float64 array as a version 1.0 .npy file (the way np.save does). */
static void write_npy_f8(const char *path, const double *v, const size_t *shape, int ndim) {
    char dict[256], sh[128] = "";
    size_t count = 1, n = 0;
    for (int k = 0; k < ndim; k++) {
        n += (size_t)snprintf(sh + n, sizeof sh - n, "%zu, ", shape[k]);
        count *= shape[k];
    }
    if (ndim > 1) sh[n - 2] = 0; /* "(2, 3)"; a 1-d shape keeps its comma: "(5,)" */
    if (ndim == 1) sh[n - 1] = 0;
    snprintf(dict, sizeof dict, "{'descr': '<f8', 'fortran_order': False, 'shape': (%s), }", sh);
    size_t cap = 256 + count * 8;
    uint8_t *raw = malloc(count * 8 + 1), *buf = malloc(cap);
    assert_non_null(raw);
    assert_non_null(buf);
    encode(raw, v, count, '8', 0);
    size_t len = build_npy(buf, cap, 1, dict, raw, count * 8);
    write_bytes(path, buf, len);
    free(raw);
    free(buf);
}

/* ---------------------------------------------------------------------------- npy tests */

static void check_npy(const char *path, const double *expect, size_t count, const size_t *shape,
                      int ndim) {
    nrf_npy a;
    nrf_status s = nrf_npy_read(path, 1 << 20, &a);
    if (s != NRF_OK) fail_msg("%s", nrf_last_error());
    assert_int_equal(a.ndim, ndim);
    for (int k = 0; k < ndim; k++) assert_int_equal(a.shape[k], shape[k]);
    assert_int_equal(a.count, count);
    for (size_t i = 0; i < count; i++)
        if (a.data[i] != expect[i])
            fail_msg("%s: value %zu is %.17g, expected %.17g", path, i, a.data[i], expect[i]);
    nrf_npy_free(&a);
    assert_null(a.data);
}

static void test_npy_round_trip(void **state) {
    (void)state;
    double v[24];
    for (int i = 0; i < 24; i++) v[i] = (i - 7) * 0.25 + (i % 3 ? 0 : 1e-3); /* f4 rounds 1e-3 */
    double v4[24], vu[24];
    for (int i = 0; i < 24; i++) v4[i] = (float)v[i], vu[i] = (double)((i * 37 + 5) % 256);
    static const struct {
        const char *descr;
        char kind;
        int big;
    } types[] = {{"<f8", '8', 0}, {"<f4", '4', 0}, {">f8", '8', 1},
                 {">f4", '4', 1}, {"|u1", 'u', 0}, {"<u1", 'u', 0}};
    static const struct {
        size_t shape[4];
        int ndim;
        const char *text;
    } shapes[] = {{{2, 3}, 2, "(2, 3)"},
                  {{24}, 1, "(24,)"},
                  {{0}, 0, "()"},
                  {{2, 3, 4}, 3, "(2,3,4)"},
                  {{1, 2, 3, 4}, 4, "(1, 2, 3, 4,)"},
                  {{0, 5}, 2, "(0, 5)"},
                  {{6, 4}, 2, "(6L, 4L)"}};
    uint8_t raw[24 * 8], buf[1024];
    char dict[256], path[4200];
    int files = 0;
    for (int version = 1; version <= 3; version++)
        for (size_t t = 0; t < sizeof types / sizeof *types; t++)
            for (size_t k = 0; k < sizeof shapes / sizeof *shapes; k++) {
                size_t count = 1;
                for (int j = 0; j < shapes[k].ndim; j++) count *= shapes[k].shape[j];
                const double *src = types[t].kind == '8' ? v : types[t].kind == '4' ? v4 : vu;
                size_t nb = encode(raw, src, count, types[t].kind, types[t].big);
                /* key order and quotes vary; NumPy itself writes descr, fortran_order, shape */
                if (k % 2)
                    snprintf(dict, sizeof dict,
                             "{\"shape\": %s, \"fortran_order\": False, \"descr\": \"%s\"}",
                             shapes[k].text, types[t].descr);
                else
                    snprintf(dict, sizeof dict,
                             "{'descr': '%s', 'fortran_order': False, 'shape': %s, }",
                             types[t].descr, shapes[k].text);
                char name[64];
                snprintf(name, sizeof name, "rt_v%d_%zu_%zu.npy", version, t, k);
                size_t len = build_npy(buf, sizeof buf, version, dict, raw, nb);
                write_bytes(tpath(path, sizeof path, name), buf, len);
                check_npy(path, src, count, shapes[k].shape, shapes[k].ndim);
                files++;
            }
    assert_int_equal(files, 3 * 6 * 7);

    /* an empty array has no data buffer */
    nrf_npy a;
    snprintf(dict, sizeof dict, "{'descr': '<f8', 'fortran_order': False, 'shape': (0, 17), }");
    write_bytes(tpath(path, sizeof path, "empty.npy"), buf,
                build_npy(buf, sizeof buf, 1, dict, NULL, 0));
    assert_int_equal(nrf_npy_read(path, 4096, &a), NRF_OK);
    assert_int_equal(a.count, 0);
    assert_null(a.data);
    nrf_npy_free(&a);

    /* the helper used for the LLFF files */
    size_t sh[2] = {4, 6};
    write_npy_f8(tpath(path, sizeof path, "helper.npy"), v, sh, 2);
    check_npy(path, v, 24, sh, 2);
}

static void test_npy_fortran_order(void **state) {
    (void)state;
    /* C-order a[i][j][k] = 100 i + 10 j + k with shape (2, 3, 4); the file holds it in Fortran
     * order (i fastest). */
    enum { A = 2, B = 3, C = 4 };
    double c_order[A * B * C], f_order[A * B * C];
    for (int i = 0; i < A; i++)
        for (int j = 0; j < B; j++)
            for (int k = 0; k < C; k++) {
                double x = 100 * i + 10 * j + k;
                c_order[(i * B + j) * C + k] = x;
                f_order[i + A * (j + B * k)] = x;
            }
    uint8_t raw[A * B * C * 8], buf[1024];
    char path[4200];
    encode(raw, f_order, A * B * C, '8', 0);
    size_t len =
        build_npy(buf, sizeof buf, 1,
                  "{'descr': '<f8', 'fortran_order': True, 'shape': (2, 3, 4), }", raw, sizeof raw);
    write_bytes(tpath(path, sizeof path, "fortran.npy"), buf, len);
    size_t shape[3] = {A, B, C};
    check_npy(path, c_order, A * B * C, shape, 3);
    /* 2-d, f4 */
    double m_c[6] = {1, 2, 3, 4, 5, 6}, m_f[6] = {1, 4, 2, 5, 3, 6}; /* [[1,2,3],[4,5,6]] */
    encode(raw, m_f, 6, '4', 0);
    len = build_npy(buf, sizeof buf, 2,
                    "{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3), }", raw, 24);
    write_bytes(tpath(path, sizeof path, "fortran2.npy"), buf, len);
    size_t shape2[2] = {2, 3};
    check_npy(path, m_c, 6, shape2, 2);
    /* 1-d Fortran order is the same as C order */
    encode(raw, m_c, 6, '8', 0);
    len = build_npy(buf, sizeof buf, 1, "{'descr': '<f8', 'fortran_order': True, 'shape': (6,), }",
                    raw, 48);
    write_bytes(tpath(path, sizeof path, "fortran1.npy"), buf, len);
    size_t shape1[1] = {6};
    check_npy(path, m_c, 6, shape1, 1);
}

/* Expects nrf_npy_read to refuse path with a one-line message naming it and containing
 * needle; *out must be left empty. */
static void expect_npy_error(const char *path, size_t max_bytes, const char *needle,
                             const char *what) {
    nrf_npy a;
    memset(&a, 0x5a, sizeof a);
    nrf_status s = nrf_npy_read(path, max_bytes, &a);
    if (s == NRF_OK) fail_msg("%s: accepted", what);
    const char *msg = nrf_last_error();
    if (!strstr(msg, path)) fail_msg("%s: message does not name the file: %s", what, msg);
    if (!strstr(msg, needle)) fail_msg("%s: message lacks '%s': %s", what, needle, msg);
    if (strchr(msg, '\n')) fail_msg("%s: message is not one line: %s", what, msg);
    assert_null(a.data);
    assert_int_equal(a.count, 0);
    assert_int_equal(a.ndim, 0);
}

static void test_npy_broken(void **state) {
    (void)state;
    char path[4200];
    uint8_t buf[4096], raw[256];
    memset(raw, 0, sizeof raw);
    static const struct {
        int version;
        const char *dict;
        size_t nbytes;
        const char *needle, *what;
    } cases[] = {
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (3, 4), }", 80,
         "needs 96 data bytes but the file has 80", "shape/bytes mismatch (short)"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (3, 4), }", 104,
         "needs 96 data bytes but the file has 104", "shape/bytes mismatch (long)"},
        {2, "{'descr': '<f4', 'fortran_order': False, 'shape': (10,), }", 8,
         "needs 40 data bytes but the file has 8", "f4 mismatch"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000, 17), }", 16,
         "needs 136000000000000 data bytes", "huge shape"},
        {1,
         "{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296, "
         "4294967296), }",
         16, "overflows", "overflow shape"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (2305843009213693952,), }", 16,
         "overflows", "count * 8 overflows"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (99999999999999999999999, 1), }", 16,
         "too large", "dimension past SIZE_MAX"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (1, 1, 1, 1, 1), }", 8,
         "more than 4 dimensions", "five dimensions"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (-3, 2), }", 48,
         "non-negative integer", "negative dimension"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': [3, 2], }", 48, "tuple",
         "shape as a list"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (3 2), }", 48, "expected ','",
         "shape without comma"},
        {1, "['descr', '<f8']", 8, "not a dict", "non-dict header"},
        {1, "", 8, "not a dict", "empty header"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (1,)", 8, "ends early",
         "unterminated dict"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), } junk", 8,
         "unexpected text after", "text after the dict"},
        {1, "{'descr': '<f8', 'fortran_order': False, }", 8, "no 'shape' key", "missing shape"},
        {1, "{'fortran_order': False, 'shape': (1,), }", 8, "no 'descr' key", "missing descr"},
        {1, "{'descr': '<f8', 'shape': (1,), }", 8, "no 'fortran_order' key",
         "missing fortran_order"},
        {1, "{'descr': '<f8', 'descr': '<f8', 'fortran_order': False, 'shape': (1,), }", 8,
         "duplicate key 'descr'", "duplicate key"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), 'extra': 1}", 8,
         "unexpected key 'extra'", "unknown key"},
        {1, "{'descr': '<i8', 'fortran_order': False, 'shape': (1,), }", 8,
         "dtype '<i8' is not supported", "int64"},
        {1, "{'descr': '<c16', 'fortran_order': False, 'shape': (1,), }", 16,
         "dtype '<c16' is not supported", "complex"},
        {1, "{'descr': [('x', '<f8')], 'fortran_order': False, 'shape': (1,), }", 8,
         "structured dtypes", "structured dtype"},
        {1, "{'descr': '<f8', 'fortran_order': 1, 'shape': (1,), }", 8, "True or False",
         "fortran_order not a bool"},
        {1, "{'descr': '<f8, 'fortran_order': False, 'shape': (1,), }", 8, "expected ',' or '}'",
         "broken quoting"},
        {1, "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), 'x\\'': 1}", 8, "escapes",
         "escaped quote"},
        {1, "{descr: '<f8', 'fortran_order': False, 'shape': (1,), }", 8, "quoted string",
         "unquoted key"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++) {
        char name[64];
        snprintf(name, sizeof name, "bad_%zu.npy", i);
        size_t len =
            build_npy(buf, sizeof buf, cases[i].version, cases[i].dict, raw, cases[i].nbytes);
        write_bytes(tpath(path, sizeof path, name), buf, len);
        expect_npy_error(path, 1 << 20, cases[i].needle, cases[i].what);
    }

    /* a valid reference file, then broken variants of its prefix */
    double v[6] = {1, 2, 3, 4, 5, 6};
    encode(raw, v, 6, '8', 0);
    size_t good_len = build_npy(
        buf, sizeof buf, 1, "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }", raw, 48);
    uint8_t bad[4096];
    tpath(path, sizeof path, "prefix.npy");

    write_bytes(path, buf, 8); /* magic and version only */
    expect_npy_error(path, 1 << 20, "too short", "truncated before the header length");
    write_bytes(path, buf, 0);
    expect_npy_error(path, 1 << 20, "too short", "empty file");
    write_bytes(path, buf, 40); /* header cut in the middle */
    expect_npy_error(path, 1 << 20, "runs past the end of the file", "truncated header");

    memcpy(bad, buf, good_len);
    bad[5] = 'Z';
    write_bytes(path, bad, good_len);
    expect_npy_error(path, 1 << 20, "bad magic at byte 0", "bad magic");
    memcpy(bad, buf, good_len);
    bad[0] = 0x89;
    write_bytes(path, bad, good_len);
    expect_npy_error(path, 1 << 20, "bad magic", "PNG-like magic");

    memcpy(bad, buf, good_len);
    bad[6] = 4;
    write_bytes(path, bad, good_len);
    expect_npy_error(path, 1 << 20, "version 4.0 (byte 6)", "version 4");
    memcpy(bad, buf, good_len);
    bad[7] = 1;
    write_bytes(path, bad, good_len);
    expect_npy_error(path, 1 << 20, "version 1.1", "minor version");

    memcpy(bad, buf, good_len);
    bad[8] = 0xff, bad[9] = 0x00; /* header length 255 > file */
    write_bytes(path, bad, good_len);
    expect_npy_error(path, 1 << 20, "header length 255 (byte 8) runs past", "header too long");

    /* version 2 with a 4 GiB header length */
    size_t l2 = build_npy(bad, sizeof bad, 2,
                          "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }", raw, 48);
    bad[8] = bad[9] = bad[10] = bad[11] = 0xff;
    write_bytes(path, bad, l2);
    expect_npy_error(path, 1 << 20, "exceeds the limit", "v2 huge header length");
    write_bytes(path, bad, 11);
    expect_npy_error(path, 1 << 20, "too short for an .npy version 2 header", "v2 truncated");

    /* a NUL byte in the header */
    memcpy(bad, buf, good_len);
    bad[12] = 0; /* inside the key 'descr' */
    write_bytes(path, bad, good_len);
    expect_npy_error(path, 1 << 20, "(0x00)", "NUL in the header");

    /* over the byte limit, a missing file */
    write_bytes(path, buf, good_len);
    expect_npy_error(path, good_len - 1, "limit", "over max_bytes");
    tpath(path, sizeof path, "no_such_file.npy");
    expect_npy_error(path, 1 << 20, "cannot open", "missing file");

    /* every truncation of the good file is refused, and no read passes the end (ASan) */
    tpath(path, sizeof path, "cut.npy");
    for (size_t n = 0; n < good_len; n++) {
        write_bytes(path, buf, n);
        nrf_npy a;
        assert_int_not_equal(nrf_npy_read(path, 1 << 20, &a), NRF_OK);
        assert_non_null(strstr(nrf_last_error(), path));
        assert_null(a.data);
    }
    /* every single-byte corruption of the header either fails cleanly or reads 6 values */
    for (size_t i = 0; i < good_len - 48; i++)
        for (int x = 0; x < 3; x++) {
            static const uint8_t subst[3] = {0x00, ')', '9'};
            memcpy(bad, buf, good_len);
            bad[i] = subst[x];
            write_bytes(path, bad, good_len);
            nrf_npy a;
            if (nrf_npy_read(path, 1 << 20, &a) == NRF_OK) {
                assert_int_equal(a.count, 6);
                nrf_npy_free(&a);
            } else {
                assert_non_null(strstr(nrf_last_error(), path));
                assert_null(a.data);
            }
        }
}

/* -------------------------------------------------------------------------- LLFF captures */

/* One poses_bounds row: LLFF rotation columns [down, right, back] L (row-major 3x3), camera
 * centre t, hwf, bounds. */
static void llff_row(double row[17], const double L[9], const double t[3], double H, double W,
                     double focal, double near, double far) {
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++) row[r * 5 + c] = L[r * 3 + c];
        row[r * 5 + 3] = t[r];
    }
    row[4] = H, row[9] = W, row[14] = focal;
    row[15] = near, row[16] = far;
}

/* The LLFF rotation whose converted (OpenGL) rotation is G: down = -G.y, right = G.x,
 * back = G.z. */
static void llff_from_gl(const double G[9], double L[9]) {
    for (int r = 0; r < 3; r++) {
        L[r * 3 + 0] = -G[r * 3 + 1];
        L[r * 3 + 1] = G[r * 3 + 0];
        L[r * 3 + 2] = G[r * 3 + 2];
    }
}

static void rot_axis(double R[9], const double ax_in[3], double ang) {
    double n = sqrt(ax_in[0] * ax_in[0] + ax_in[1] * ax_in[1] + ax_in[2] * ax_in[2]);
    double x = ax_in[0] / n, y = ax_in[1] / n, z = ax_in[2] / n;
    double c = cos(ang), s = sin(ang), C = 1 - c;
    double r[9] = {x * x * C + c,     x * y * C - z * s, x * z * C + y * s,
                   y * x * C + z * s, y * y * C + c,     y * z * C - x * s,
                   z * x * C - y * s, z * y * C + x * s, z * z * C + c};
    memcpy(R, r, sizeof r);
}

static void make_capture(const char *dir, const double *rows, int n) {
    mkdir_p(dir);
    char path[4200];
    snprintf(path, sizeof path, "%s/poses_bounds.npy", dir);
    size_t shape[2] = {(size_t)n, 17};
    write_npy_f8(path, rows, shape, 2);
}

/* Writes count w x h RGB PNGs named names[i] into dir/sub. */
static void write_images(const char *dir, const char *sub, const char *const *names, int count,
                         int w, int h) {
    char folder[4200], path[4400];
    snprintf(folder, sizeof folder, "%s/%s", dir, sub);
    mkdir_p(folder);
    nrf_image img;
    assert_int_equal(nrf_image_alloc(&img, w, h, 3), NRF_OK);
    for (int i = 0; i < w * h * 3; i++) img.data[i] = (uint8_t)(i * 29 + 3);
    for (int i = 0; i < count; i++) {
        snprintf(path, sizeof path, "%s/%s", folder, names[i]);
        assert_int_equal(nrf_image_write_png(path, &img), NRF_OK);
    }
    nrf_image_free(&img);
}

static void load_ok(nrf_scene_desc *d, const char *dir, int downscale) {
    nrf_status s = nrf_llff_load(d, dir, downscale);
    if (s != NRF_OK) fail_msg("%s", nrf_last_error());
}

static void assert_near(double got, double want, double tol, const char *what) {
    if (!(fabs(got - want) <= tol)) fail_msg("%s: got %.15g, expected %.15g", what, got, want);
}

/* The average pose of load_llff.py (poses_avg), computed here from first principles. */
static void average_pose(const nrf_scene_desc *d, double avg[16]) {
    double c[3] = {0}, z[3] = {0}, up[3] = {0};
    for (int i = 0; i < d->n; i++)
        for (int r = 0; r < 3; r++) {
            c[r] += d->frames[i].c2w[r * 4 + 3] / d->n;
            z[r] += d->frames[i].c2w[r * 4 + 2];
            up[r] += d->frames[i].c2w[r * 4 + 1];
        }
    double nz = sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
    for (int r = 0; r < 3; r++) z[r] /= nz;
    double x[3] = {up[1] * z[2] - up[2] * z[1], up[2] * z[0] - up[0] * z[2],
                   up[0] * z[1] - up[1] * z[0]};
    double nx = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    for (int r = 0; r < 3; r++) x[r] /= nx;
    double y[3] = {z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]};
    memset(avg, 0, 16 * sizeof *avg);
    for (int r = 0; r < 3; r++) {
        avg[r * 4 + 0] = x[r], avg[r * 4 + 1] = y[r], avg[r * 4 + 2] = z[r];
        avg[r * 4 + 3] = c[r];
    }
    avg[15] = 1;
}

static void assert_identity(const double m[16], double tol, const char *what) {
    for (int i = 0; i < 16; i++) {
        double want = (i % 5 == 0) ? 1.0 : 0.0;
        if (fabs(m[i] - want) > tol)
            fail_msg("%s: entry %d is %.15g, expected %g", what, i, m[i], want);
    }
}

static const char *base_name(const char *p) {
    const char *s = strrchr(p, '/');
    return s ? s + 1 : p;
}

/* Two cameras whose OpenGL rotations are Rz(+60) and Rz(-60) and whose centres are opposite:
 * the average pose is the identity, so recentring changes nothing and the loaded c2w must be
 * exactly the converted pose with the translation scaled. */
static void test_llff_conversion(void **state) {
    (void)state;
    char dir[4200];
    snprintf(dir, sizeof dir, "%s/conv", g_dir);
    const double s60 = sqrt(3.0) / 2, c60 = 0.5;
    /* LLFF columns [down, right, back] of Rz(+60) (OpenGL x = (c, s, 0), y = (-s, c, 0)):
     * down = -y = (s, -c, 0), right = x = (c, s, 0), back = (0, 0, 1) */
    const double La[9] = {s60, c60, 0, -c60, s60, 0, 0, 0, 1};
    const double Lb[9] = {-s60, c60, 0, -c60, -s60, 0, 0, 0, 1}; /* Rz(-60) */
    const double ta[3] = {1.5, 0.75, -0.3}, tb[3] = {-1.5, -0.75, 0.3};
    double rows[2 * 17];
    llff_row(rows, La, ta, 480, 640, 500, 2.0, 10.0);
    llff_row(rows + 17, Lb, tb, 480, 640, 510, 3.0, 12.0);
    make_capture(dir, rows, 2);
    static const char *const names[2] = {"IMG_0001.JPG", "IMG_0002.JPG"};
    write_images(dir, "images", names, 2, 8, 6);
    nrf_scene_desc d;
    load_ok(&d, dir, 1);
    assert_int_equal(d.n, 2);
    assert_string_equal(d.format, "llff");
    assert_int_equal(d.forward_facing, 1);
    const double sc = 1.0 / (2.0 * 0.75);
    /* hand-computed: columns x, y, z of Rz(+-60), centre t * sc */
    const double want[2][16] = {
        {c60, -s60, 0, 1.5 * sc, s60, c60, 0, 0.75 * sc, 0, 0, 1, -0.3 * sc, 0, 0, 0, 1},
        {c60, s60, 0, -1.5 * sc, -s60, c60, 0, -0.75 * sc, 0, 0, 1, 0.3 * sc, 0, 0, 0, 1}};
    for (int i = 0; i < 2; i++) {
        const nrf_frame *f = &d.frames[i];
        for (int k = 0; k < 16; k++) {
            char what[64];
            snprintf(what, sizeof what, "frame %d c2w[%d]", i, k);
            assert_near(f->c2w[k], want[i][k], 1e-12, what);
        }
        assert_int_equal(nrf_check_rigid(f->c2w, 1e-12), NRF_OK);
        assert_int_equal(f->w, 0);
        assert_int_equal(f->h, 0);
        assert_near(f->fx, i ? 510 : 500, 0, "fx");
        assert_near(f->fy, i ? 510 : 500, 0, "fy");
        assert_near(f->cx, 320, 0, "cx");
        assert_near(f->cy, 240, 0, "cy");
        assert_int_equal(f->model, NRF_CAM_PINHOLE);
        assert_int_equal(f->split, NRF_SPLIT_ANY);
        assert_null(f->mask);
        assert_string_equal(base_name(f->image), names[i]);
    }
    /* the smallest bound becomes 1 / 0.75; the others scale with it */
    assert_near(d.frames[0].near, 1 / 0.75, 1e-12, "near 0");
    assert_near(d.frames[0].far, 10 * sc, 1e-12, "far 0");
    assert_near(d.frames[1].near, 3 * sc, 1e-12, "near 1");
    assert_near(d.frames[1].far, 12 * sc, 1e-12, "far 1");
    /* the camera looks down -z in the OpenGL convention: (0, 0, -1) in world */
    nrf_scene_desc_free(&d);
}

/* Every camera has the LLFF identity rotation (down = x, right = y, back = z), i.e. the OpenGL
 * rotation with columns x = (0, 1, 0), y = (-1, 0, 0), z = (0, 0, 1) (Rz(90)). The average pose
 * has that rotation and the mean centre, so after recentring every rotation is the identity and
 * a centre c becomes Rz(90)^T (c - mean) * sc = (c_y, -c_x, c_z) relative to the mean. */
static void test_llff_identity_recentre(void **state) {
    (void)state;
    char dir[4200];
    snprintf(dir, sizeof dir, "%s/ident", g_dir);
    const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    const double t[3][3] = {{1, 2, 3}, {3, 2, 1}, {2, 5, 2}}; /* mean (2, 3, 2) */
    double rows[3 * 17];
    for (int i = 0; i < 3; i++) llff_row(rows + 17 * i, I, t[i], 30, 40, 35, 4.0 + i, 50.0);
    make_capture(dir, rows, 3);
    static const char *const names[3] = {"a.png", "b.png", "c.png"};
    write_images(dir, "images", names, 3, 4, 3);
    nrf_scene_desc d;
    load_ok(&d, dir, 1);
    const double sc = 1.0 / (4.0 * 0.75);
    const double want_t[3][3] = {
        {-1 * sc, 1 * sc, 1 * sc}, {-1 * sc, -1 * sc, -1 * sc}, {2 * sc, 0, 0}};
    for (int i = 0; i < 3; i++) {
        double rot[16];
        memcpy(rot, d.frames[i].c2w, sizeof rot);
        for (int r = 0; r < 3; r++) {
            char what[64];
            snprintf(what, sizeof what, "frame %d centre[%d]", i, r);
            assert_near(rot[r * 4 + 3], want_t[i][r], 1e-12, what);
            rot[r * 4 + 3] = 0;
        }
        assert_identity(rot, 1e-12, "recentred rotation");
    }
    double avg[16];
    average_pose(&d, avg);
    assert_identity(avg, 1e-12, "average pose after recentring");
    assert_near(d.frames[0].near, 1 / 0.75, 1e-12, "min near");
    nrf_scene_desc_free(&d);
}

/* Deterministic pseudo-random numbers in [0, 1). */
static double urand(uint64_t *s) {
    *s = *s * 6364136223846793005ull + 1442695040888963407ull;
    return (double)(*s >> 11) / 9007199254740992.0;
}

static void mat_inv_rigid(const double m[16], double o[16]) {
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++) o[r * 4 + c] = m[c * 4 + r];
        o[r * 4 + 3] = -(m[r] * m[3] + m[4 + r] * m[7] + m[8 + r] * m[11]);
    }
    o[12] = o[13] = o[14] = 0, o[15] = 1;
}

static void mat_mul(const double a[16], const double b[16], double o[16]) {
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) {
            double s = 0;
            for (int k = 0; k < 4; k++) s += a[r * 4 + k] * b[k * 4 + c];
            o[r * 4 + c] = s;
        }
}

enum { GN = 7 };
static double g_rows[GN * 17];

/* A forward-facing capture: GN cameras around a yaw of 0.7 rad, tilted a little each. */
static void make_general(const char *dir) {
    uint64_t seed = 12345;
    double base[9];
    const double up_axis[3] = {0.1, 1, 0.2};
    rot_axis(base, up_axis, 0.7);
    for (int i = 0; i < GN; i++) {
        double ax[3] = {urand(&seed) - 0.5, urand(&seed) - 0.5, urand(&seed) - 0.5};
        double R[9], G[9], L[9];
        rot_axis(R, ax, 0.3 * urand(&seed));
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) {
                double s = 0;
                for (int k = 0; k < 3; k++) s += base[r * 3 + k] * R[k * 3 + c];
                G[r * 3 + c] = s;
            }
        llff_from_gl(G, L);
        double t[3] = {4 * urand(&seed) - 2 + 10, 2 * urand(&seed) - 1 - 3, urand(&seed) - 0.5};
        double near = 2.5 + urand(&seed), far = 30 + 20 * urand(&seed);
        llff_row(g_rows + 17 * i, L, t, 120, 160, 150, near, far);
    }
    make_capture(dir, g_rows, GN);
    const char *names[GN];
    char buf[GN][32];
    for (int i = 0; i < GN; i++) snprintf(buf[i], sizeof buf[i], "%03d.png", i), names[i] = buf[i];
    write_images(dir, "images", names, GN, 4, 3);
}

/* General rotations: recentring makes the average pose the identity, keeps every camera rigid
 * and keeps the cameras' relative poses (inv(P_i) P_j) those of the converted, scaled input. */
static void test_llff_recentre_general(void **state) {
    (void)state;
    char dir[4200];
    snprintf(dir, sizeof dir, "%s/general", g_dir);
    make_general(dir);
    nrf_scene_desc d;
    load_ok(&d, dir, 1);
    assert_int_equal(d.n, GN);
    double bmin = INFINITY;
    for (int i = 0; i < GN; i++) bmin = fmin(bmin, g_rows[17 * i + 15]);
    double sc = 1.0 / (bmin * 0.75);
    double conv[GN][16];
    for (int i = 0; i < GN; i++) {
        const double *row = g_rows + 17 * i;
        memset(conv[i], 0, sizeof conv[i]);
        for (int r = 0; r < 3; r++) {
            conv[i][r * 4 + 0] = row[r * 5 + 1];
            conv[i][r * 4 + 1] = -row[r * 5 + 0];
            conv[i][r * 4 + 2] = row[r * 5 + 2];
            conv[i][r * 4 + 3] = row[r * 5 + 3] * sc;
        }
        conv[i][15] = 1;
        assert_int_equal(nrf_check_rigid(d.frames[i].c2w, 1e-10), NRF_OK);
        assert_near(d.frames[i].near, row[15] * sc, 1e-12, "near");
        assert_near(d.frames[i].far, row[16] * sc, 1e-12, "far");
    }
    double avg[16];
    average_pose(&d, avg);
    assert_identity(avg, 1e-12, "average pose after recentring");
    double mn = INFINITY;
    for (int i = 0; i < GN; i++) mn = fmin(mn, d.frames[i].near);
    assert_near(mn, 1 / 0.75, 1e-12, "min near");
    for (int i = 0; i < GN; i++)
        for (int j = 0; j < GN; j++) {
            double a[16], b[16], ra[16], rb[16];
            mat_inv_rigid(d.frames[i].c2w, a);
            mat_mul(a, d.frames[j].c2w, ra);
            mat_inv_rigid(conv[i], b);
            mat_mul(b, conv[j], rb);
            for (int k = 0; k < 16; k++) {
                char what[64];
                snprintf(what, sizeof what, "relative pose %d->%d [%d]", i, j, k);
                assert_near(ra[k], rb[k], 1e-10, what);
            }
        }
    nrf_scene_desc_free(&d);
}

/* images_N selection, sorting and filtering of the image folder. */
static void test_llff_images_n(void **state) {
    (void)state;
    char dir[4200], path[4400];
    snprintf(dir, sizeof dir, "%s/imgn", g_dir);
    const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    double rows[4 * 17];
    for (int i = 0; i < 4; i++) {
        double t[3] = {0.1 * i, 0, 0};
        llff_row(rows + 17 * i, I, t, 12, 16, 20, 1.0, 8.0);
    }
    make_capture(dir, rows, 4);
    /* strcmp order: "A.JPG" < "B.jpeg" < "a.PNG" < "b.png" (all PNG content) */
    static const char *const names[4] = {"b.png", "a.PNG", "B.jpeg", "A.JPG"};
    static const char *const sorted[4] = {"A.JPG", "B.jpeg", "a.PNG", "b.png"};
    write_images(dir, "images", names, 4, 16, 12);
    write_images(dir, "images_4", names, 4, 4, 3);
    /* ignored: other extensions, hidden files, a folder named like an image */
    static const char *const junk[3] = {"notes.txt", ".hidden.png", "c.gif"};
    write_images(dir, "images", junk, 3, 2, 2);
    write_images(dir, "images_4", junk, 3, 2, 2);
    snprintf(path, sizeof path, "%s/images/z.png", dir);
    mkdir_p(path);

    nrf_scene_desc d;
    load_ok(&d, dir, 4); /* images_4 exists: intrinsics at 4x3 */
    assert_int_equal(d.n, 4);
    for (int i = 0; i < 4; i++) {
        const nrf_frame *f = &d.frames[i];
        snprintf(path, sizeof path, "%s/images_4/%s", dir, sorted[i]);
        assert_string_equal(f->image, path);
        assert_int_equal(f->w, 4);
        assert_int_equal(f->h, 3);
        assert_near(f->fx, 5, 1e-12, "fx / 4");
        assert_near(f->fy, 5, 1e-12, "fy / 4");
        assert_near(f->cx, 2, 0, "cx");
        assert_near(f->cy, 1.5, 0, "cy");
    }
    nrf_scene_desc_free(&d);

    for (int ds = 1; ds <= 2; ds++) { /* no images_2: full-resolution images/, w = h = 0 */
        load_ok(&d, dir, ds);
        assert_int_equal(d.n, 4);
        for (int i = 0; i < 4; i++) {
            const nrf_frame *f = &d.frames[i];
            snprintf(path, sizeof path, "%s/images/%s", dir, sorted[i]);
            assert_string_equal(f->image, path);
            assert_int_equal(f->w, 0);
            assert_int_equal(f->h, 0);
            assert_near(f->fx, 20, 0, "fx");
            assert_near(f->fy, 20, 0, "fy");
            assert_near(f->cx, 8, 0, "cx");
            assert_near(f->cy, 6, 0, "cy");
        }
        nrf_scene_desc_free(&d);
    }

    /* images_8 that is not a downscale of hwf (portrait 3x4 for a landscape 16x12) */
    write_images(dir, "images_8", names, 4, 3, 4);
    assert_int_not_equal(nrf_llff_load(&d, dir, 8), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "not a downscale"));
    assert_int_equal(d.n, 0);
    assert_null(d.frames);
    /* non-integer factor: 16x12 -> 5x4 (W ratio 3.2, H ratio 3) keeps per-axis focal */
    write_images(dir, "images_3", names, 4, 5, 4);
    load_ok(&d, dir, 3);
    assert_near(d.frames[0].fx, 20 * 5 / 16.0, 1e-12, "fx non-integer factor");
    assert_near(d.frames[0].fy, 20 * 4 / 12.0, 1e-12, "fy non-integer factor");
    assert_int_equal(d.frames[0].w, 5);
    nrf_scene_desc_free(&d);
}

/* An LLFF folder with only images_4/ (no full-resolution images/, as many shared copies of the
 * LLFF scenes) loads with --downscale 4: the full size comes from poses_bounds.npy's hwf. */
static void test_llff_only_images_n(void **state) {
    (void)state;
    char dir[4200];
    snprintf(dir, sizeof dir, "%s/onlyn", g_dir);
    const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    double rows[9 * 17];
    for (int i = 0; i < 9; i++) {
        double t[3] = {0.1 * i, 0.05 * (i % 3), 0};
        llff_row(rows + 17 * i, I, t, 12, 16, 20, 1.0, 8.0);
    }
    make_capture(dir, rows, 9);
    static const char *const names[9] = {"0.png", "1.png", "2.png", "3.png", "4.png",
                                         "5.png", "6.png", "7.png", "8.png"};
    write_images(dir, "images_4", names, 9, 4, 3);
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.downscale = 4;
    nrf_dataset ds;
    nrf_status s = nrf_dataset_load(&ds, dir, &o);
    if (s != NRF_OK) fail_msg("%s", nrf_last_error());
    assert_int_equal(ds.n, 7); /* views 0 and 8 held out */
    assert_int_equal(ds.cams[0].w, 4);
    assert_int_equal(ds.cams[0].h, 3);
    assert_near(ds.cams[0].fx, 5, 1e-5, "fx = focal 20 x 4 / 16");
    assert_near(ds.cams[0].fy, 5, 1e-5, "fy = focal 20 x 3 / 12");
    assert_near(ds.cams[0].cx, 2, 1e-6, "cx");
    assert_near(ds.cams[0].cy, 1.5, 1e-6, "cy");
    assert_int_equal(ds.ndc, 1);
    nrf_dataset_free(&ds);
    /* the same with --no-ndc (normalised, unbounded) */
    o.ndc = 0;
    s = nrf_dataset_load(&ds, dir, &o);
    if (s != NRF_OK) fail_msg("%s", nrf_last_error());
    assert_int_equal(ds.cams[0].w, 4);
    nrf_dataset_free(&ds);
    /* full resolution is not there: a clear error naming the folder */
    o.downscale = 1;
    assert_int_not_equal(nrf_dataset_load(&ds, dir, &o), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "images"));
    /* nor images_2 */
    o.downscale = 2;
    assert_int_not_equal(nrf_dataset_load(&ds, dir, &o), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "images_2"));
}

/* mip-NeRF 360's layout: poses_bounds.npy with images_4/, 16 cameras on a tilted circle around
 * a subject at (5, -2, 1), each looking at it. Read as an inward capture: not forward-facing,
 * no NDC, contracted, centred on the focus of the optical axes (the subject maps to the origin)
 * without a flag; --center poses centres on the mean camera instead, and --center with NDC
 * rays (a forward-facing capture) is refused in one line. */
static void test_llff_360_layout(void **state) {
    (void)state;
    char dir[4200];
    snprintf(dir, sizeof dir, "%s/ring360", g_dir);
    enum { N = 16 };
    const double subject[3] = {5, -2, 1}, up[3] = {0.1, 0.2, 1};
    double rows[N * 17];
    for (int i = 0; i < N; i++) {
        double a = 2 * M_PI * i / N;
        double eye[3] = {subject[0] + 4 * cos(a), subject[1] + 4 * sin(a),
                         subject[2] + 1.5 + 0.3 * sin(3 * a)};
        double z[3] = {eye[0] - subject[0], eye[1] - subject[1], eye[2] - subject[2]}; /* back */
        double nz = sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
        for (int k = 0; k < 3; k++) z[k] /= nz;
        double x[3] = {up[1] * z[2] - up[2] * z[1], up[2] * z[0] - up[0] * z[2],
                       up[0] * z[1] - up[1] * z[0]};
        double nx = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
        for (int k = 0; k < 3; k++) x[k] /= nx;
        double y[3] = {z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2],
                       z[0] * x[1] - z[1] * x[0]};
        double G[9], L[9];
        for (int r = 0; r < 3; r++) G[r * 3] = x[r], G[r * 3 + 1] = y[r], G[r * 3 + 2] = z[r];
        llff_from_gl(G, L);
        llff_row(rows + 17 * i, L, eye, 12, 16, 20, 2.0, 9.0);
    }
    make_capture(dir, rows, N);
    const char *names[N];
    char buf[N][32];
    for (int i = 0; i < N; i++) snprintf(buf[i], sizeof buf[i], "%02d.png", i), names[i] = buf[i];
    write_images(dir, "images_4", names, N, 4, 3);
    nrf_scene_desc d;
    load_ok(&d, dir, 4);
    assert_int_equal(d.forward_facing, 0);
    nrf_scene_desc_free(&d);
    nrf_load_opts o;
    nrf_load_opts_default(&o);
    o.downscale = 4;
    nrf_dataset ds;
    nrf_status s = nrf_dataset_load(&ds, dir, &o);
    if (s != NRF_OK) fail_msg("%s", nrf_last_error());
    assert_int_equal(ds.n, 14); /* views 0 and 8 held out */
    assert_int_equal(ds.ndc, 0);
    assert_int_equal(ds.unbounded, 1);
    /* the subject, through the stored frame (file -> model), lands on the origin; every
     * training camera looks at it */
    double q[3];
    for (int r = 0; r < 3; r++)
        q[r] = ds.xform[r * 4] * subject[0] + ds.xform[r * 4 + 1] * subject[1] +
               ds.xform[r * 4 + 2] * subject[2] + ds.xform[r * 4 + 3];
    for (int r = 0; r < 3; r++) assert_near(q[r], 0, 1e-4, "subject in the model frame");
    for (int k = 0; k < ds.n; k++) {
        const float *m = ds.cams[k].c2w;
        double c[3] = {m[3], m[7], m[11]}, f[3] = {-m[2], -m[6], -m[10]};
        double nc = sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
        assert_near((c[0] * f[0] + c[1] * f[1] + c[2] * f[2]) / nc, -1, 1e-4,
                    "looks at the origin");
        assert_near(nc, 2.7, 0.15, "camera distance"); /* 2.7 is the mean over all 16 */
    }
    nrf_dataset_free(&ds);
    /* --center poses: the mean camera centre is the origin instead */
    o.center = "poses";
    s = nrf_dataset_load(&ds, dir, &o);
    if (s != NRF_OK) fail_msg("%s", nrf_last_error());
    double mean[3] = {0, 0, 0};
    for (int k = 0; k < ds.n; k++)
        for (int r = 0; r < 3; r++) mean[r] += ds.cams[k].c2w[r * 4 + 3] / ds.n;
    /* the 14 training cameras of the 16: their mean is off the circle's centre, which is
     * itself 1.5 above the subject: a centre that is not the subject's */
    for (int r = 0; r < 3; r++) q[r] = 0;
    for (int r = 0; r < 3; r++)
        q[r] = ds.xform[r * 4] * subject[0] + ds.xform[r * 4 + 1] * subject[1] +
               ds.xform[r * 4 + 2] * subject[2] + ds.xform[r * 4 + 3];
    assert_true(sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]) > 0.5);
    nrf_dataset_free(&ds);
    /* a forward-facing capture in NDC keeps LLFF's centring: --center is refused there */
    snprintf(dir, sizeof dir, "%s/onlyn", g_dir);
    o.center = "focus";
    assert_int_not_equal(nrf_dataset_load(&ds, dir, &o), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "--no-ndc"));
    assert_null(strchr(nrf_last_error(), '\n'));
    o.ndc = 0; /* without NDC it is obeyed */
    s = nrf_dataset_load(&ds, dir, &o);
    if (s != NRF_OK) fail_msg("%s", nrf_last_error());
    nrf_dataset_free(&ds);
}

static void expect_llff_error(const char *dir, int downscale, const char *n1, const char *n2,
                              const char *what) {
    nrf_scene_desc d;
    memset(&d, 0x33, sizeof d);
    nrf_status s = nrf_llff_load(&d, dir, downscale);
    if (s == NRF_OK) fail_msg("%s: accepted", what);
    const char *msg = nrf_last_error();
    if (!strstr(msg, n1)) fail_msg("%s: message lacks '%s': %s", what, n1, msg);
    if (n2 && !strstr(msg, n2)) fail_msg("%s: message lacks '%s': %s", what, n2, msg);
    if (strchr(msg, '\n')) fail_msg("%s: message is not one line: %s", what, msg);
    assert_int_equal(d.n, 0);
    assert_null(d.frames);
}

static void test_llff_errors(void **state) {
    (void)state;
    char dir[4200], path[4400];
    snprintf(dir, sizeof dir, "%s/bad", g_dir);
    mkdir_p(dir);
    expect_llff_error(dir, 1, "poses_bounds.npy", "cannot open", "no poses_bounds.npy");

    const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, t0[3] = {0, 0, 0}, t1[3] = {1, 0, 0};
    double rows[3 * 17];
    llff_row(rows, I, t0, 12, 16, 20, 1, 8);
    llff_row(rows + 17, I, t1, 12, 16, 20, 1, 8);
    make_capture(dir, rows, 2);
    expect_llff_error(dir, 1, "/images", "not a folder", "no images folder");
    expect_llff_error(dir, 4, "no images_4/ or images/", NULL, "no images folders");

    static const char *const names[3] = {"0.png", "1.png", "2.png"};
    write_images(dir, "images", names, 3, 16, 12);
    expect_llff_error(dir, 1, "3 images but", "has 2 poses", "image count mismatch");
    write_images(dir, "images_2", names, 1, 8, 6);
    expect_llff_error(dir, 2, "images_2: 1 images but", "has 2 poses", "images_2 count");
    snprintf(path, sizeof path, "%s/images/2.png", dir);
    assert_int_equal(remove(path), 0);
    write_images(dir, "images_2", names + 1, 1, 8, 6);
    nrf_scene_desc d;
    load_ok(&d, dir, 1); /* the good capture loads */
    nrf_scene_desc_free(&d);
    load_ok(&d, dir, 2);
    assert_int_equal(d.frames[1].w, 8);
    nrf_scene_desc_free(&d);

    expect_llff_error(dir, 0, "between 1 and 64", NULL, "downscale 0");
    expect_llff_error(dir, 65, "between 1 and 64", NULL, "downscale 65");

    /* broken rows */
    static const struct {
        int index;
        double value;
        const char *n1, *n2;
    } bad_values[] = {
        {15, 0.0, "row 1", "0 < near < far"},
        {15, -1.0, "row 1", "bounds"},
        {16, 0.5, "row 1", "near 1 far 0.5"},
        {4, 0.0, "row 1", "hwf"},
        {14, -3, "row 1", "hwf"},
        {3, NAN, "row 1: value 3 is not finite", NULL},
        {16, INFINITY, "not finite", NULL},
        {0, 2.0, "row 1", "not rigid"},
        {12, -1.0, "row 1", "reflection"},
    };
    for (size_t i = 0; i < sizeof bad_values / sizeof *bad_values; i++) {
        double r2[2 * 17];
        memcpy(r2, rows, sizeof r2);
        r2[17 + bad_values[i].index] = bad_values[i].value;
        make_capture(dir, r2, 2);
        expect_llff_error(dir, 1, bad_values[i].n1, bad_values[i].n2, "bad row value");
        assert_non_null(strstr(nrf_last_error(), "poses_bounds.npy"));
    }
    /* two cameras looking in opposite directions: no mean view direction, so not a
     * forward-facing capture (an inward one, centred like any other) */
    {
        const double Lback[9] = {-1, 0, 0, 0, 1, 0, 0, 0, -1}; /* rotation by pi about y */
        double r2[2 * 17];
        memcpy(r2, rows, sizeof r2);
        llff_row(r2 + 17, Lback, t1, 12, 16, 20, 1, 8);
        make_capture(dir, r2, 2);
        nrf_scene_desc d;
        load_ok(&d, dir, 1);
        assert_int_equal(d.forward_facing, 0);
        nrf_scene_desc_free(&d);
    }
    /* wrong shapes */
    snprintf(path, sizeof path, "%s/poses_bounds.npy", dir);
    size_t sh15[2] = {2, 15}, sh1[1] = {34}, sh0[2] = {0, 17};
    write_npy_f8(path, rows, sh15, 2);
    expect_llff_error(dir, 1, "expected an N x 17 array, got shape (2, 15)", NULL, "2 x 15");
    write_npy_f8(path, rows, sh1, 1);
    expect_llff_error(dir, 1, "got shape (34,)", NULL, "flat");
    write_npy_f8(path, rows, sh0, 2);
    expect_llff_error(dir, 1, "no poses", NULL, "0 x 17");
    /* a broken npy file is reported by the npy reader */
    write_bytes(path, "\x93NUMPY\x01\x00", 8);
    expect_llff_error(dir, 1, "poses_bounds.npy", "too short", "truncated npy");
    /* an unreadable first image in images_N */
    make_capture(dir, rows, 2);
    snprintf(path, sizeof path, "%s/images_2/0.png", dir);
    write_bytes(path, "not a png", 9);
    expect_llff_error(dir, 2, "images_2/0.png", NULL, "corrupt first image");
}

/* render_path_spiral: rigid poses around the average pose looking at the focus point. */
static void test_llff_spiral(void **state) {
    (void)state;
    char dir[4200];
    snprintf(dir, sizeof dir, "%s/spiral", g_dir);
    make_general(dir);
    nrf_scene_desc d;
    load_ok(&d, dir, 1);
    enum { NF = 120 };
    static double poses[NF][16];
    memset(poses, 0, sizeof poses);
    nrf_llff_spiral(&d, NF, poses);

    /* focus depth and radii, from the definitions */
    double bmin = INFINITY, bmax = 0;
    for (int i = 0; i < d.n; i++)
        bmin = fmin(bmin, d.frames[i].near), bmax = fmax(bmax, d.frames[i].far);
    double close = 0.9 * bmin, inf = 5 * bmax;
    double focal = 1 / ((1 - 0.75) / close + 0.75 / inf);
    double avg[16];
    average_pose(&d, avg); /* identity after recentring */
    double focus[3];
    for (int r = 0; r < 3; r++) focus[r] = avg[r * 4 + 3] - focal * avg[r * 4 + 2];
    double rads[3];
    for (int r = 0; r < 3; r++) {
        double v[GN];
        for (int i = 0; i < GN; i++) v[i] = fabs(d.frames[i].c2w[r * 4 + 3]);
        for (int a = 0; a < GN; a++) /* insertion sort */
            for (int b = a; b > 0 && v[b] < v[b - 1]; b--) {
                double t = v[b];
                v[b] = v[b - 1], v[b - 1] = t;
            }
        double pos = 0.9 * (GN - 1);
        int lo = (int)pos;
        rads[r] = v[lo] + (v[lo + 1] - v[lo]) * (pos - lo);
    }
    for (int k = 0; k < NF; k++) {
        const double *m = poses[k];
        if (nrf_check_rigid(m, 1e-9) != NRF_OK) fail_msg("spiral pose %d: %s", k, nrf_last_error());
        double dir_f[3], n = 0, dot = 0, fwd = 0;
        for (int r = 0; r < 3; r++) dir_f[r] = focus[r] - m[r * 4 + 3], n += dir_f[r] * dir_f[r];
        n = sqrt(n);
        for (int r = 0; r < 3; r++) {
            dot += -m[r * 4 + 2] * dir_f[r] / n;
            fwd += -m[r * 4 + 2] * -avg[r * 4 + 2];
        }
        if (dot < 0.9) fail_msg("spiral pose %d looks away from the focus (dot %g)", k, dot);
        assert_near(dot, 1, 1e-9, "spiral pose looks at the focus point");
        if (fwd < 0.9) fail_msg("spiral pose %d: view direction . mean view %g", k, fwd);
        /* centre = avg @ (cos t rx, -sin t ry, -sin(t / 2) rz) */
        double th = 4 * M_PI * k / NF;
        double c[3] = {cos(th) * rads[0], -sin(th) * rads[1], -sin(0.5 * th) * rads[2]};
        for (int r = 0; r < 3; r++) {
            double want = avg[r * 4 + 3];
            for (int q = 0; q < 3; q++) want += avg[r * 4 + q] * c[q];
            assert_near(m[r * 4 + 3], want, 1e-9, "spiral centre");
        }
        /* up stays close to the mean up (+y) */
        assert_true(m[5] > 0.9);
    }
    /* n_frames 0 writes nothing */
    double sentinel[1][16];
    memset(sentinel, 0x7f, sizeof sentinel);
    nrf_llff_spiral(&d, 0, sentinel);
    for (int i = 0; i < 16; i++) assert_true(sentinel[0][i] == sentinel[0][0]);
    nrf_scene_desc_free(&d);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_npy_round_trip),
        cmocka_unit_test(test_npy_fortran_order),
        cmocka_unit_test(test_npy_broken),
        cmocka_unit_test(test_llff_conversion),
        cmocka_unit_test(test_llff_identity_recentre),
        cmocka_unit_test(test_llff_recentre_general),
        cmocka_unit_test(test_llff_images_n),
        cmocka_unit_test(test_llff_only_images_n),
        cmocka_unit_test(test_llff_360_layout),
        cmocka_unit_test(test_llff_errors),
        cmocka_unit_test(test_llff_spiral),
    };
    return nrf_run_tests(tests, setup_dir, teardown_dir);
}
