#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>

#include "nrf_test.h"

#include "core/fs.h"
#include "core/rng.h"
#include "io/nrf.h"
#include "field/field.h"
#include "model/model.h"

#include <dirent.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

static char g_dir[64];

/* ---- helpers ---- */

static void path_in(char *out, size_t cap, const char *name) {
    snprintf(out, cap, "%s/%s", g_dir, name);
}

static int count_tmp_files(void) {
    DIR *d = opendir(g_dir);
    assert_non_null(d);
    int n = 0;
    struct dirent *e;
    while ((e = readdir(d)) != NULL)
        if (strstr(e->d_name, ".tmp.")) n++;
    closedir(d);
    return n;
}

static int setup(void **state) {
    (void)state;
    snprintf(g_dir, sizeof g_dir, "/tmp/test_nrf.XXXXXX");
    return mkdtemp(g_dir) ? 0 : -1;
}

static void rm_tree(const char *path) {
    struct stat st;
    if (lstat(path, &st) != 0) return;
    if (S_ISDIR(st.st_mode)) {
        DIR *d = opendir(path);
        if (d) {
            struct dirent *e;
            while ((e = readdir(d)) != NULL) {
                if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
                char sub[4096];
                snprintf(sub, sizeof sub, "%s/%s", path, e->d_name);
                rm_tree(sub);
            }
            closedir(d);
        }
        rmdir(path);
    } else {
        unlink(path);
    }
}

static int teardown(void **state) {
    (void)state;
    rm_tree(g_dir);
    return 0;
}

static uint16_t rd16(const unsigned char *p) {
    uint16_t v;
    memcpy(&v, p, 2);
    return v;
}
static uint32_t rd32(const unsigned char *p) {
    uint32_t v;
    memcpy(&v, p, 4);
    return v;
}
static uint64_t rd64(const unsigned char *p) {
    uint64_t v;
    memcpy(&v, p, 8);
    return v;
}
static void wr16(unsigned char *p, uint16_t v) {
    memcpy(p, &v, 2);
}
static void wr32(unsigned char *p, uint32_t v) {
    memcpy(p, &v, 4);
}
static void wr64(unsigned char *p, uint64_t v) {
    memcpy(p, &v, 8);
}
static uint64_t pad8(uint64_t n) {
    return (n + 7) & ~(uint64_t)7;
}

/* An independent walk over the layout of docs/format.md. */
#define MAXE 64
typedef struct {
    uint64_t hs, data_off, file_size;
    uint32_t nkv, nt;
    size_t kv_pos[MAXE]; /* offset of each metadata entry */
    size_t t_pos[MAXE];  /* offset of each tensor directory entry */
    uint64_t t_off[MAXE], t_bytes[MAXE];
    const char *t_name[MAXE];
    size_t dir_end;
} layout;

static void walk(const unsigned char *b, size_t len, layout *L) {
    assert_true(len >= 64);
    L->file_size = rd64(b + 16);
    L->hs = rd64(b + 24);
    L->data_off = rd64(b + 32);
    L->nkv = rd32(b + 40);
    L->nt = rd32(b + 44);
    assert_true(L->nkv <= MAXE && L->nt <= MAXE);
    size_t pos = 64;
    for (uint32_t i = 0; i < L->nkv; i++) {
        L->kv_pos[i] = pos;
        pos += 8 + pad8(rd16(b + pos)) + pad8(rd32(b + pos + 4));
    }
    for (uint32_t i = 0; i < L->nt; i++) {
        L->t_pos[i] = pos;
        L->t_off[i] = rd64(b + pos + 40);
        L->t_bytes[i] = rd64(b + pos + 48);
        L->t_name[i] = (const char *)b + pos + 64;
        pos += 64 + pad8(rd16(b + pos));
    }
    L->dir_end = pos;
    assert_true(pos == 64 + L->hs);
}

static size_t g_len; /* length of the buffer fix_crc works on */

static void fix_crc(unsigned char *b) {
    uint64_t data_off = rd64(b + 32);
    if (data_off < 64 || data_off > g_len) return; /* nothing sensible to cover */
    uLong c = crc32(0L, Z_NULL, 0);
    c = crc32(c, b, 60);
    c = crc32(c, b + 64, (uInt)(data_off - 64));
    wr32(b + 60, (uint32_t)c);
}

static unsigned char *read_all(const char *path, size_t *len) {
    char *buf;
    assert_int_equal(nrf_read_file(path, 1u << 30, &buf, len), NRF_OK);
    return (unsigned char *)buf;
}

static void write_all(const char *path, const void *data, size_t n) {
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(data, 1, n, f), n);
    assert_int_equal(fclose(f), 0);
}

/* Expects opening these bytes to fail with a message containing want (if not NULL). */
static void expect_bad(const unsigned char *b, size_t len, const char *want) {
    nrf_mf *r = (nrf_mf *)(uintptr_t)1;
    nrf_status s = nrf_mf_open_buffer(&r, "bad.nrf", b, len);
    if (s == NRF_OK) fail_msg("accepted a corrupt file (expected '%s')", want ? want : "");
    assert_null(r);
    const char *msg = nrf_last_error();
    if (strncmp(msg, "bad.nrf: ", 9) != 0) fail_msg("message does not name the file: %s", msg);
    if (strchr(msg, '\n')) fail_msg("message is not one line: %s", msg);
    if (want && !strstr(msg, want)) fail_msg("expected '%s' in: %s", want, msg);
}

/* ---- the sample model ---- */

#define N_F32A 15
#define N_F32B 7
#define N_U8A 13
#define N_U8B 120
#define N_U32 9
#define N_BF16A 9
#define N_BF16B 17
static float f32a[N_F32A], f32b[N_F32B], f32s[1];
static uint8_t u8a[N_U8A], u8b[N_U8B];
static uint32_t u32a[N_U32];
static uint16_t bf16a[N_BF16A], bf16b[N_BF16B];
static const double aabb[6] = {-1.5, -1, -0.25, 1.5, 1, 0.125};
static const char *utf8 = "h\xc3\xa9llo \xe2\x9c\x93 \xe6\x97\xa5\xe6\x9c\xac \xf0\x9f\x98\x80";

static char *big_config(void) {
    size_t cap = 20000, n = 0;
    char *s = malloc(cap);
    assert_non_null(s);
    n += (size_t)snprintf(s + n, cap - n, "{\"field\": {\"arch\": \"hashgrid\", \"levels\": 16}, ");
    n += (size_t)snprintf(s + n, cap - n, "\"list\": [");
    for (int i = 0; i < 200; i++) n += (size_t)snprintf(s + n, cap - n, "%s%d", i ? ", " : "", i);
    n += (size_t)snprintf(s + n, cap - n, "], \"params\": {");
    for (int i = 0; i < 160; i++)
        n += (size_t)snprintf(s + n, cap - n, "%s\"p%d\": %d", i ? ", " : "", i, i * i);
    n += (size_t)snprintf(s + n, cap - n, "}, \"lr\": 0.01, \"name\": \"quote\\\" \\\\ tab\\t\"}");
    return s;
}

static void fill_data(void) {
    for (int i = 0; i < N_F32A; i++) f32a[i] = (float)i * 0.5f - 3.0f;
    for (int i = 0; i < N_F32B; i++) f32b[i] = (float)sin(i);
    f32s[0] = 42.0f;
    for (int i = 0; i < N_U8A; i++) u8a[i] = (uint8_t)(i * 19);
    for (int i = 0; i < N_U8B; i++) u8b[i] = (uint8_t)(255 - i);
    for (int i = 0; i < N_U32; i++) u32a[i] = 0xdeadbeefu ^ (uint32_t)i * 2654435761u;
    for (int i = 0; i < N_BF16A; i++) bf16a[i] = (uint16_t)(0x3f80 + i);
    for (int i = 0; i < N_BF16B; i++) bf16b[i] = (uint16_t)(0xbf00 | i);
}

static nrf_mf_writer *sample_writer(void) {
    fill_data();
    nrf_mf_writer *w = nrf_mf_writer_new();
    assert_non_null(w);
    assert_int_equal(nrf_mf_set_str(w, "field.arch", "hashgrid"), NRF_OK);
    assert_int_equal(nrf_mf_set_i64(w, "train.step", 30000), NRF_OK);
    assert_int_equal(nrf_mf_set_i64(w, "x.min", INT64_MIN), NRF_OK);
    assert_int_equal(nrf_mf_set_i64(w, "x.max", INT64_MAX), NRF_OK);
    assert_int_equal(nrf_mf_set_f64(w, "scene.scale", 0.1), NRF_OK);
    assert_int_equal(nrf_mf_set_f64(w, "x.inf", -INFINITY), NRF_OK);
    assert_int_equal(nrf_mf_set_f64(w, "x.tiny", 5e-324), NRF_OK);
    assert_int_equal(nrf_mf_set_f64s(w, "scene.aabb", aabb, 6), NRF_OK);
    assert_int_equal(nrf_mf_set_f64s(w, "x.empty", NULL, 0), NRF_OK);
    assert_int_equal(nrf_mf_set_str(w, "x.utf8", utf8), NRF_OK);
    assert_int_equal(nrf_mf_set_str(w, "x.emptystr", ""), NRF_OK);
    assert_int_equal(nrf_mf_set_str(w, "x.long", "line one\nline two\n"), NRF_OK);
    assert_int_equal(nrf_mf_set_str(w, "dup.a1", "one"), NRF_OK);
    assert_int_equal(nrf_mf_set_str(w, "dup.a2", "two"), NRF_OK);
    char *cfg = big_config();
    assert_int_equal(nrf_mf_set_str(w, "config.json", cfg), NRF_OK);
    free(cfg);
    /* Replacing a key (even with another type) keeps one entry. */
    assert_int_equal(nrf_mf_set_str(w, "x.replaced", "old"), NRF_OK);
    assert_int_equal(nrf_mf_set_i64(w, "x.replaced", -7), NRF_OK);

    int64_t s2[] = {3, 5}, s1[] = {N_F32B}, s_u8a[] = {N_U8A}, s_u8b[] = {2, 3, 4, 5};
    int64_t s_u32[] = {N_U32}, s_bf16a[] = {3, 3}, s_bf16b[] = {1, 1, 1, N_BF16B}, s0[] = {0, 4};
    assert_int_equal(nrf_mf_add_tensor(w, "field.w0", NRF_DTYPE_F32, 2, s2, f32a), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "field.b0", NRF_DTYPE_F32, 1, s1, f32b), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "field.scalar", NRF_DTYPE_F32, 0, NULL, f32s), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "occ.bits", NRF_DTYPE_U8, 1, s_u8a, u8a), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "occ.grid", NRF_DTYPE_U8, 4, s_u8b, u8b), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "idx.u32", NRF_DTYPE_U32, 1, s_u32, u32a), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "half.a", NRF_DTYPE_BF16, 2, s_bf16a, bf16a), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "half.b", NRF_DTYPE_BF16, 4, s_bf16b, bf16b), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "empty", NRF_DTYPE_F32, 2, s0, NULL), NRF_OK);
    /* Data is copied: scribbling on the source after add must not matter. */
    float scratch[N_F32B];
    memcpy(scratch, f32b, sizeof scratch);
    assert_int_equal(nrf_mf_add_tensor(w, "copied", NRF_DTYPE_F32, 1, s1, scratch), NRF_OK);
    memset(scratch, 0xff, sizeof scratch);
    return w;
}

/* Writes the sample model to name in g_dir; returns its bytes. */
static unsigned char *sample_bytes(const char *name, size_t *len) {
    char p[256];
    path_in(p, sizeof p, name);
    nrf_mf_writer *w = sample_writer();
    assert_int_equal(nrf_mf_write(w, p), NRF_OK);
    nrf_mf_writer_free(w);
    return read_all(p, len);
}

static void check_tensor(const nrf_mf *r, const char *name, nrf_dtype dt, const void *want,
                         size_t bytes, int want_ndim, const int64_t *want_shape) {
    const void *data = NULL;
    int ndim = -1;
    int64_t shape[4] = {9, 9, 9, 9};
    size_t es = nrf_dtype_size(dt);
    assert_int_equal(nrf_mf_tensor(r, name, dt, (int64_t)(bytes / es), &data, &ndim, shape),
                     NRF_OK);
    assert_non_null(data);
    assert_int_equal((uintptr_t)data % 64, 0);
    assert_int_equal(ndim, want_ndim);
    for (int d = 0; d < 4; d++) assert_int_equal(shape[d], d < ndim ? want_shape[d] : 0);
    if (bytes) assert_memory_equal(data, want, bytes);
    assert_true(nrf_mf_has_tensor(r, name));
    /* Any count, and NULL outputs. */
    assert_int_equal(nrf_mf_tensor(r, name, dt, -1, NULL, NULL, NULL), NRF_OK);
}

/* ---- tests ---- */

static void test_round_trip(void **state) {
    (void)state;
    size_t len;
    unsigned char *bytes = sample_bytes("rt.nrf", &len);
    assert_memory_equal(bytes, NRF_MF_MAGIC, 8);
    assert_int_equal(rd16(bytes + 8), 1);
    assert_int_equal(rd16(bytes + 10), 0);

    char p[256];
    path_in(p, sizeof p, "rt.nrf");
    nrf_mf *r = NULL;
    assert_int_equal(nrf_mf_open(&r, p), NRF_OK);
    assert_non_null(r);
    int major, minor;
    nrf_mf_version(r, &major, &minor);
    assert_int_equal(major, 1);
    assert_int_equal(minor, 0);
    assert_string_equal(nrf_mf_path(r), p);

    int64_t i;
    double f;
    const char *s;
    const double *fa;
    int n;
    assert_int_equal(nrf_mf_get_i64(r, "train.step", &i), NRF_OK);
    assert_true(i == 30000);
    assert_int_equal(nrf_mf_get_i64(r, "x.min", &i), NRF_OK);
    assert_true(i == INT64_MIN);
    assert_int_equal(nrf_mf_get_i64(r, "x.max", &i), NRF_OK);
    assert_true(i == INT64_MAX);
    assert_int_equal(nrf_mf_get_i64(r, "x.replaced", &i), NRF_OK);
    assert_true(i == -7);
    assert_int_equal(nrf_mf_get_f64(r, "scene.scale", &f), NRF_OK);
    assert_true(f == 0.1);
    assert_int_equal(nrf_mf_get_f64(r, "x.inf", &f), NRF_OK);
    assert_true(isinf(f) && f < 0);
    assert_int_equal(nrf_mf_get_f64(r, "x.tiny", &f), NRF_OK);
    assert_true(f == 5e-324);
    assert_int_equal(nrf_mf_get_f64s(r, "scene.aabb", &fa, &n), NRF_OK);
    assert_int_equal(n, 6);
    assert_memory_equal(fa, aabb, sizeof aabb);
    assert_int_equal(nrf_mf_get_f64s(r, "x.empty", &fa, &n), NRF_OK);
    assert_int_equal(n, 0);
    assert_int_equal(nrf_mf_get_str(r, "field.arch", &s), NRF_OK);
    assert_string_equal(s, "hashgrid");
    assert_int_equal(nrf_mf_get_str(r, "x.utf8", &s), NRF_OK);
    assert_string_equal(s, utf8);
    assert_int_equal(nrf_mf_get_str(r, "x.emptystr", &s), NRF_OK);
    assert_string_equal(s, "");
    char *cfg = big_config();
    assert_int_equal(nrf_mf_get_str(r, "config.json", &s), NRF_OK);
    assert_string_equal(s, cfg);
    free(cfg);
    assert_true(nrf_mf_has(r, "config.json"));
    assert_false(nrf_mf_has(r, "no.such.key"));

    /* Getter errors name the file and the key. */
    assert_int_not_equal(nrf_mf_get_i64(r, "no.such.key", &i), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), p));
    assert_non_null(strstr(nrf_last_error(), "'no.such.key'"));
    assert_int_not_equal(nrf_mf_get_i64(r, "scene.scale", &i), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "'scene.scale'"));
    assert_non_null(strstr(nrf_last_error(), "f64"));
    assert_int_not_equal(nrf_mf_get_str(r, "train.step", &s), NRF_OK);
    assert_int_not_equal(nrf_mf_get_f64s(r, "scene.scale", &fa, &n), NRF_OK);
    assert_int_not_equal(nrf_mf_get_f64(r, "scene.aabb", &f), NRF_OK);

    int64_t s2[] = {3, 5}, s1[] = {N_F32B}, s_u8a[] = {N_U8A}, s_u8b[] = {2, 3, 4, 5};
    int64_t s_u32[] = {N_U32}, s_bf16a[] = {3, 3}, s_bf16b[] = {1, 1, 1, N_BF16B}, s0[] = {0, 4};
    check_tensor(r, "field.w0", NRF_DTYPE_F32, f32a, sizeof f32a, 2, s2);
    check_tensor(r, "field.b0", NRF_DTYPE_F32, f32b, sizeof f32b, 1, s1);
    check_tensor(r, "field.scalar", NRF_DTYPE_F32, f32s, sizeof f32s, 0, NULL);
    check_tensor(r, "occ.bits", NRF_DTYPE_U8, u8a, sizeof u8a, 1, s_u8a);
    check_tensor(r, "occ.grid", NRF_DTYPE_U8, u8b, sizeof u8b, 4, s_u8b);
    check_tensor(r, "idx.u32", NRF_DTYPE_U32, u32a, sizeof u32a, 1, s_u32);
    check_tensor(r, "half.a", NRF_DTYPE_BF16, bf16a, sizeof bf16a, 2, s_bf16a);
    check_tensor(r, "half.b", NRF_DTYPE_BF16, bf16b, sizeof bf16b, 4, s_bf16b);
    check_tensor(r, "copied", NRF_DTYPE_F32, f32b, sizeof f32b, 1, s1);
    const void *d;
    int nd;
    int64_t sh[4];
    assert_int_equal(nrf_mf_tensor(r, "empty", NRF_DTYPE_F32, 0, &d, &nd, sh), NRF_OK);
    assert_int_equal(nd, 2);
    assert_true(sh[0] == s0[0] && sh[1] == s0[1]);
    assert_int_equal(nrf_mf_tensor_count(r), 10);
    const char *tn;
    nrf_dtype tdt;
    nrf_mf_tensor_at(r, 3, &tn, &tdt, &nd, sh);
    assert_string_equal(tn, "occ.bits");
    assert_int_equal(tdt, NRF_DTYPE_U8);

    /* Tensor errors name the tensor. */
    assert_int_not_equal(nrf_mf_tensor(r, "field.w0", NRF_DTYPE_U8, -1, &d, NULL, NULL), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "'field.w0'"));
    assert_int_not_equal(nrf_mf_tensor(r, "field.w0", NRF_DTYPE_F32, 16, &d, NULL, NULL), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "'field.w0'"));
    assert_non_null(strstr(nrf_last_error(), "15"));
    assert_int_not_equal(nrf_mf_tensor(r, "nope", NRF_DTYPE_F32, -1, &d, NULL, NULL), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "'nope'"));
    assert_false(nrf_mf_has_tensor(r, "nope"));

    /* The file-level layout: every tensor 64-byte aligned, in the data section. */
    layout L;
    walk(bytes, len, &L);
    assert_int_equal(L.file_size, len);
    assert_int_equal(L.data_off % 64, 0);
    assert_int_equal(L.nt, 10);
    for (uint32_t k = 0; k < L.nt; k++) {
        assert_int_equal(L.t_off[k] % 64, 0);
        assert_true(L.t_off[k] >= L.data_off && L.t_off[k] + L.t_bytes[k] <= len);
    }

    /* The printout. */
    char *text = NULL;
    size_t text_len = 0;
    FILE *out = open_memstream(&text, &text_len);
    assert_non_null(out);
    nrf_mf_print(r, out);
    fclose(out);
    const char *want[] = {"format 1.0",   "train.step", "30000",  "scene.aabb",    "-1.5",
                          "config.json",  "json",       "levels", "more lines",    "occ.grid",
                          "[2, 3, 4, 5]", "bf16",       "u32",    "parameters: 56"};
    for (size_t k = 0; k < sizeof want / sizeof want[0]; k++)
        if (!strstr(text, want[k])) fail_msg("'%s' missing from:\n%s", want[k], text);
    free(text);

    nrf_mf_close(r);
    nrf_mf_close(NULL);
    free(bytes);

    /* An empty model is valid too. */
    nrf_mf_writer *w = nrf_mf_writer_new();
    path_in(p, sizeof p, "empty.nrf");
    assert_int_equal(nrf_mf_write(w, p), NRF_OK);
    nrf_mf_writer_free(w);
    assert_int_equal(nrf_mf_open(&r, p), NRF_OK);
    assert_int_equal(nrf_mf_tensor_count(r), 0);
    nrf_mf_close(r);
}

static void test_writer_rejects_bad_input(void **state) {
    (void)state;
    nrf_mf_writer *w = nrf_mf_writer_new();
    char longkey[300];
    memset(longkey, 'k', sizeof longkey - 1);
    longkey[sizeof longkey - 1] = 0;
    assert_int_equal(nrf_mf_set_i64(w, "", 1), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_set_i64(w, "has space", 1), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_set_i64(w, longkey, 1), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_set_i64(w, NULL, 1), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_set_str(w, "s", "bad \xff utf8"), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_set_str(w, "s", "overlong \xc0\xaf"), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_set_str(w, "s", "surrogate \xed\xa0\x80"), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_set_str(w, "s", "cut \xe2\x9c"), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_set_str(w, "s", NULL), NRF_ERR_ARG);
    assert_int_not_equal(nrf_mf_set_f64s(w, "a", NULL, -1), NRF_OK);
    assert_int_not_equal(nrf_mf_set_f64s(w, "a", NULL, 3), NRF_OK);
    float x[4] = {0};
    int64_t sh[] = {4}, neg[] = {-4}, five[] = {1, 1, 1, 1, 4};
    assert_int_equal(nrf_mf_add_tensor(w, "t", (nrf_dtype)7, 1, sh, x), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_add_tensor(w, "t", NRF_DTYPE_F32, 5, five, x), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_add_tensor(w, "t", NRF_DTYPE_F32, 1, neg, x), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_add_tensor(w, "t", NRF_DTYPE_F32, 1, sh, NULL), NRF_ERR_ARG);
    assert_int_equal(nrf_mf_add_tensor(w, "bad name", NRF_DTYPE_F32, 1, sh, x), NRF_ERR_ARG);
    int64_t huge[] = {1ll << 31, 1ll << 31};
    assert_int_equal(nrf_mf_add_tensor(w, "t", NRF_DTYPE_F32, 2, huge, x), NRF_ERR_LIMIT);
    assert_int_equal(nrf_mf_add_tensor(w, "t", NRF_DTYPE_F32, 1, sh, x), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "t", NRF_DTYPE_F32, 1, sh, x), NRF_ERR_ARG);
    assert_non_null(strstr(nrf_last_error(), "'t'"));
    nrf_mf_writer_free(w);
    nrf_mf_writer_free(NULL);
}

static void test_truncated(void **state) {
    (void)state;
    size_t len;
    unsigned char *b = sample_bytes("trunc.nrf", &len);
    assert_true(len > 1000 && len < 100000);
    for (size_t n = 0; n < len; n++) expect_bad(b, n, NULL);
    expect_bad(b, len / 2, "truncated");
    expect_bad(b, 30, "truncated");
    expect_bad(b, 5, "truncated");
    /* Same through a real file: the message names the path. */
    char p[256];
    path_in(p, sizeof p, "trunc.nrf");
    write_all(p, b, len - 1);
    nrf_mf *r = NULL;
    assert_int_equal(nrf_mf_open(&r, p), NRF_ERR_FORMAT);
    assert_null(r);
    assert_non_null(strstr(nrf_last_error(), p));
    assert_non_null(strstr(nrf_last_error(), "truncated"));
    /* A trailing byte is an error too. */
    unsigned char *longer = malloc(len + 1);
    memcpy(longer, b, len);
    longer[len] = 0;
    expect_bad(longer, len + 1, "trailing");
    free(longer);
    /* Missing file, wrong magic, garbage. */
    path_in(p, sizeof p, "missing.nrf");
    assert_int_equal(nrf_mf_open(&r, p), NRF_ERR_IO);
    assert_non_null(strstr(nrf_last_error(), p));
    assert_int_not_equal(nrf_mf_open(&r, g_dir), NRF_OK); /* a directory */
    static const char zip[] = "PK\x03\x04 not a model file at all, no sir......";
    expect_bad((const unsigned char *)zip, sizeof zip - 1, "bad magic");
    expect_bad(b, 0, "empty");
    free(b);
}

static void test_flipped_tensor_byte(void **state) {
    (void)state;
    size_t len;
    unsigned char *b = sample_bytes("flip.nrf", &len);
    layout L;
    walk(b, len, &L);
    for (uint32_t k = 0; k < L.nt; k++) {
        if (L.t_bytes[k] == 0) continue;
        uint64_t at[] = {0, L.t_bytes[k] / 2, L.t_bytes[k] - 1};
        for (int j = 0; j < 3; j++) {
            char want[300];
            snprintf(want, sizeof want, "tensor '%s' (bytes %llu to %llu): checksum mismatch",
                     L.t_name[k], (unsigned long long)L.t_off[k],
                     (unsigned long long)(L.t_off[k] + L.t_bytes[k]));
            b[L.t_off[k] + at[j]] ^= 0x10;
            expect_bad(b, len, want);
            b[L.t_off[k] + at[j]] ^= 0x10;
        }
    }
    /* Via a real file. */
    char p[256];
    path_in(p, sizeof p, "flip.nrf");
    b[L.t_off[0] + 1] ^= 0x01;
    write_all(p, b, len);
    nrf_mf *r = NULL;
    assert_int_equal(nrf_mf_open(&r, p), NRF_ERR_FORMAT);
    assert_non_null(strstr(nrf_last_error(), p));
    assert_non_null(strstr(nrf_last_error(), L.t_name[0]));
    free(b);
}

static void test_flipped_header_byte(void **state) {
    (void)state;
    size_t len;
    unsigned char *b = sample_bytes("hdr.nrf", &len);
    layout L;
    walk(b, len, &L);
    /* Every byte up to the first tensor is covered (magic, version, sizes or the CRC). */
    for (uint64_t i = 0; i < L.data_off; i++) {
        for (int bit = 0; bit < 8; bit += 7) {
            b[i] ^= (unsigned char)(1u << bit);
            expect_bad(b, len, NULL);
            b[i] ^= (unsigned char)(1u << bit);
        }
    }
    b[L.kv_pos[0] + 9] ^= 0x20;
    expect_bad(b, len, "header checksum mismatch");
    b[L.kv_pos[0] + 9] ^= 0x20;
    b[0] = 'X';
    expect_bad(b, len, "bad magic");
    free(b);
}

static void test_newer_major(void **state) {
    (void)state;
    size_t len;
    unsigned char *b = sample_bytes("major.nrf", &len);
    wr16(b + 8, 2);
    wr16(b + 10, 3);
    expect_bad(b, len, "written by a newer nerfc (format version 2.x); this build reads 1.x");
    /* Structure unknown: the version is checked before anything else, even on a short file. */
    expect_bad(b, 16, "written by a newer nerfc (format version 2.x); this build reads 1.x");
    wr16(b + 8, 0);
    expect_bad(b, len, "unsupported format version 0.3");

    /* A properly written (CRC-valid) 7.x file through the path API. */
    char p[256];
    path_in(p, sizeof p, "major7.nrf");
    nrf_mf_writer *w = sample_writer();
    nrf_mf_writer_set_version(w, 7, 0);
    assert_int_equal(nrf_mf_write(w, p), NRF_OK);
    nrf_mf_writer_free(w);
    nrf_mf *r = NULL;
    assert_int_equal(nrf_mf_open(&r, p), NRF_ERR_FORMAT);
    char want[512];
    snprintf(want, sizeof want,
             "%s: written by a newer nerfc (format version 7.x); this build reads 1.x", p);
    assert_string_equal(nrf_last_error(), want);
    free(b);
}

static void test_future_minor(void **state) {
    (void)state;
    char p[256];
    path_in(p, sizeof p, "minor.nrf");
    nrf_mf_writer *w = sample_writer();
    nrf_mf_writer_set_version(w, 1, 9);
    const unsigned char raw[] = {1, 2, 3, 4, 5};
    assert_int_equal(nrf_mf_set_raw(w, "future.blob", 99, raw, sizeof raw), NRF_OK);
    assert_int_equal(nrf_mf_set_i64(w, "future.count", 5), NRF_OK);
    assert_int_equal(nrf_mf_write(w, p), NRF_OK);
    nrf_mf_writer_free(w);

    size_t len;
    unsigned char *b = read_all(p, &len);
    layout L;
    walk(b, len, &L);
    g_len = len;
    /* A newer minor may also append data after the directory, inside the header. */
    assert_true(L.data_off - L.dir_end >= 8);
    memcpy(b + L.dir_end, "FUTURE!!", 8);
    wr64(b + 24, L.hs + 8);
    fix_crc(b);
    /* And fill the reserved preamble bytes and flags. */
    memset(b + 48, 0xab, 12);
    wr32(b + 12, 0x5);
    fix_crc(b);
    write_all(p, b, len);

    nrf_mf *r = NULL;
    assert_int_equal(nrf_mf_open(&r, p), NRF_OK);
    int major, minor;
    nrf_mf_version(r, &major, &minor);
    assert_int_equal(major, 1);
    assert_int_equal(minor, 9);
    int64_t i;
    assert_int_equal(nrf_mf_get_i64(r, "train.step", &i), NRF_OK);
    assert_true(i == 30000);
    assert_int_equal(nrf_mf_get_i64(r, "future.count", &i), NRF_OK);
    assert_true(nrf_mf_has(r, "future.blob"));
    assert_int_not_equal(nrf_mf_get_i64(r, "future.blob", &i), NRF_OK);
    assert_non_null(strstr(nrf_last_error(), "unknown type 99"));
    const void *d;
    assert_int_equal(nrf_mf_tensor(r, "field.w0", NRF_DTYPE_F32, N_F32A, &d, NULL, NULL), NRF_OK);
    assert_memory_equal(d, f32a, sizeof f32a);
    char *text = NULL;
    size_t text_len = 0;
    FILE *out = open_memstream(&text, &text_len);
    nrf_mf_print(r, out);
    fclose(out);
    assert_non_null(strstr(text, "format 1.9"));
    assert_non_null(strstr(text, "unknown type 99"));
    free(text);
    nrf_mf_close(r);
    free(b);
}

/* Field edits with a recomputed header CRC: the reader must not rely on the checksum. */
static void test_hostile_fields(void **state) {
    (void)state;
    size_t len;
    unsigned char *orig = sample_bytes("hostile.nrf", &len);
    unsigned char *b = malloc(len);
    g_len = len;
    layout L;
    walk(orig, len, &L);
    size_t k0 = L.kv_pos[0], t0 = L.t_pos[0];
    size_t dup2 = 0;
    for (uint32_t i = 0; i < L.nkv; i++)
        if (!strcmp((const char *)orig + L.kv_pos[i] + 8, "dup.a2")) dup2 = L.kv_pos[i];
    assert_true(dup2 != 0);
    size_t arch = 0; /* "field.arch" = "hashgrid" */
    for (uint32_t i = 0; i < L.nkv; i++)
        if (!strcmp((const char *)orig + L.kv_pos[i] + 8, "field.arch")) arch = L.kv_pos[i];
    size_t arch_val = arch + 8 + pad8(rd16(orig + arch));

#define CASE(edit, want)                                                                           \
    do {                                                                                           \
        memcpy(b, orig, len);                                                                      \
        edit;                                                                                      \
        fix_crc(b);                                                                                \
        expect_bad(b, len, want);                                                                  \
    } while (0)

    CASE(wr32(b + 40, 100001), "exceed the limit");
    CASE(wr32(b + 44, 0xffffffffu), "exceed the limit");
    CASE(wr32(b + 40, L.nkv + 1), NULL);
    CASE(wr32(b + 44, L.nt + 1), NULL);
    CASE(wr32(b + 40, 5000), "cannot fit");
    CASE(wr64(b + 16, UINT64_MAX), "truncated");
    CASE(wr64(b + 16, len - 1), "trailing");
    CASE(wr64(b + 24, UINT64_MAX), "corrupt preamble");
    CASE(wr64(b + 24, L.data_off), "corrupt preamble");
    CASE(wr64(b + 32, UINT64_MAX - 10), "corrupt preamble");
    CASE(wr64(b + 32, 8), "corrupt preamble");
    CASE(wr64(b + 24, L.hs - 8), "runs past the header");
    CASE(wr32(b + k0 + 4, 0xffffffffu), "runs past the header");
    CASE(wr32(b + k0 + 4, 0x7ffffff8u), "runs past the header");
    CASE(wr16(b + k0, 0), "bad key");
    CASE(wr16(b + k0, 0xffff), NULL);
    CASE(b[k0 + 8 + 2] = 0, "bad key");
    CASE(b[k0 + 8 + 2] = ' ', "bad key");
    CASE(b[k0 + 8 + 2] = '\x1b', "bad key");
    CASE(b[t0 + 64 + 1] = (char)0x9b, "bad name");
    CASE(wr16(b + arch + 2, 1), "expected 8");
    CASE(wr16(b + arch + 2, 4), "malformed f64 array");
    CASE(b[arch_val + 8] = 'x', "malformed string"); /* the NUL terminator */
    CASE(b[arch_val + 3] = 0, "malformed string");   /* an embedded NUL */
    CASE(b[arch_val + 3] = (char)0xff, "UTF-8");
    CASE(b[dup2 + 8 + 5] = '1', "appears twice");
    CASE(b[t0 + 2] = 9, "unknown dtype 9");
    CASE(b[t0 + 2] = 0xff, "unknown dtype");
    CASE(b[t0 + 3] = 5, "ndim");
    CASE(wr64(b + t0 + 8, UINT64_MAX), "shape");
    CASE((wr64(b + t0 + 8, 1ull << 31), wr64(b + t0 + 16, 1ull << 31)), "shape");
    CASE(wr64(b + t0 + 8, 4), "do not match its shape");
    CASE(wr64(b + t0 + 48, UINT64_MAX), "do not match its shape");
    CASE(wr64(b + t0 + 40, len), "outside the data section");
    CASE(wr64(b + t0 + 40, UINT64_MAX - 63), "outside the data section");
    CASE(wr64(b + t0 + 40, L.t_off[0] + 4), "misaligned");
    CASE(wr64(b + t0 + 40, 0), "outside the data section");
    CASE(wr64(b + t0 + 40, L.t_off[L.nt - 1] + 64 * ((len - L.t_off[L.nt - 1]) / 64 + 1)),
         "outside the data section");
    CASE(wr16(b + t0, 1), "bad name");
    CASE(wr16(b + t0, 0xfff0), NULL);
    CASE(memcpy(b + L.t_pos[1] + 64, "field.w0", 9), NULL); /* a duplicate name */
#undef CASE

    /* Random mutations, CRC fixed up so they reach the parser: never a crash. */
    nrf_rng rng;
    nrf_rng_init(&rng, 1234, 5);
    int accepted = 0;
    for (int it = 0; it < 3000; it++) {
        memcpy(b, orig, len);
        int nflip = 1 + (int)nrf_rng_below(&rng, 4);
        for (int j = 0; j < nflip; j++) {
            size_t at = 8 + nrf_rng_below(&rng, (uint32_t)(L.data_off - 8));
            if (at >= 60 && at < 64) continue;
            switch (nrf_rng_below(&rng, 3)) {
            case 0:
                b[at] ^= (unsigned char)(1u << nrf_rng_below(&rng, 8));
                break;
            case 1:
                b[at] = (unsigned char)nrf_rng_u32(&rng);
                break;
            default:
                b[at] = (unsigned char)(nrf_rng_below(&rng, 2) ? 0xff : 0);
                break;
            }
        }
        fix_crc(b);
        nrf_mf *r = NULL;
        if (nrf_mf_open_buffer(&r, "fuzz.nrf", b, len) == NRF_OK) {
            accepted++;
            char *text = NULL;
            size_t tl = 0;
            FILE *out = open_memstream(&text, &tl);
            nrf_mf_print(r, out);
            fclose(out);
            free(text);
            nrf_mf_close(r);
        } else {
            assert_null(r);
            assert_non_null(strstr(nrf_last_error(), "fuzz.nrf: "));
        }
    }
    /* Pure garbage after a valid magic. */
    for (int it = 0; it < 500; it++) {
        size_t n = 64 + nrf_rng_below(&rng, 2000);
        unsigned char *g = malloc(n);
        for (size_t j = 0; j < n; j++) g[j] = (unsigned char)nrf_rng_u32(&rng);
        memcpy(g, NRF_MF_MAGIC, 8);
        wr16(g + 8, 1);
        if (it % 2) {
            wr64(g + 16, n);
            wr64(g + 32, 64 + 64 * nrf_rng_below(&rng, (uint32_t)((n - 64) / 64 + 1)));
            wr64(g + 24, rd64(g + 32) - 64 - 8 * nrf_rng_below(&rng, 3));
            g_len = n;
            fix_crc(g);
        }
        nrf_mf *r = NULL;
        if (nrf_mf_open_buffer(&r, "garbage.nrf", g, n) == NRF_OK) nrf_mf_close(r);
        free(g);
    }
    (void)accepted;
    free(b);
    free(orig);
}

/* A well-formed container whose config.json asks for a 32-level, 8-feature, 2^26-entry hash
 * grid (64 GiB of parameters) and a 512^3 occupancy grid, next to tiny tensors: the load must be
 * refused from the sizes alone, before any of it is allocated (under ASan an allocation that
 * large aborts the test). Regression for a load that created the model before checking. */
static void write_shape_lie(const char *path, int levels, int feat, int log2_table, int grid_res,
                            size_t n_params) {
    nrf_config cfg;
    nrf_config_default(&cfg, "ngp");
    cfg.levels = levels, cfg.feat = feat, cfg.log2_table = log2_table;
    cfg.finest_res = 1 << 19, cfg.grid_res = grid_res;
    char *json = nrf_config_to_json(&cfg);
    assert_non_null(json);
    nrf_mf_writer *w = nrf_mf_writer_new();
    assert_int_equal(nrf_mf_set_str(w, "field.arch", "ngp"), NRF_OK);
    assert_int_equal(nrf_mf_set_str(w, "config.json", json), NRF_OK);
    free(json);
    assert_int_equal(nrf_mf_set_f64(w, "scene.near", 0.1), NRF_OK);
    assert_int_equal(nrf_mf_set_f64(w, "scene.far", 6), NRF_OK);
    const double aabb[6] = {-1, -1, -1, 1, 1, 1};
    assert_int_equal(nrf_mf_set_f64s(w, "scene.aabb", aabb, 6), NRF_OK);
    /* n_params 0: 16 values; otherwise the true count for the shape */
    int64_t np = 16, n8 = 8;
    if (n_params) np = (int64_t)n_params;
    float *params = calloc((size_t)np, sizeof(float));
    assert_non_null(params);
    assert_int_equal(nrf_mf_add_tensor(w, "coarse.params", NRF_DTYPE_F32, 1, &np, params), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "occ.density", NRF_DTYPE_F32, 1, &n8, params), NRF_OK);
    free(params);
    assert_int_equal(nrf_mf_set_f64(w, "occ.threshold", 0.01), NRF_OK);
    assert_int_equal(nrf_mf_write(w, path), NRF_OK);
    nrf_mf_writer_free(w);
}

static void test_model_shape_checked_before_allocation(void **state) {
    (void)state;
    char p[256];
    path_in(p, sizeof p, "shape_lie.nrf");
    nrf_model m;
    write_shape_lie(p, 32, 8, 26, 128, 0);
    assert_int_equal(nrf_model_load(&m, p, 4096, 1), NRF_ERR_FORMAT);
    assert_non_null(strstr(nrf_last_error(), "tensor 'coarse.params' has 16 values"));
    assert_non_null(strstr(nrf_last_error(), p));
    /* the parameters match a small grid, the occupancy grid (512^3 asked, 8 stored) does not */
    nrf_config cfg;
    nrf_config_default(&cfg, "ngp");
    nrf_ngp_shape sh = {1, 1, 8, cfg.base_res, 1 << 19, cfg.hidden, {-1, -1, -1, 1, 1, 1}, 0, 0, 0};
    nrf_field *f = nrf_ngp_create(&sh);
    assert_non_null(f);
    size_t n = f->n_params;
    nrf_field_destroy(f);
    write_shape_lie(p, 1, 1, 8, 512, n);
    assert_int_equal(nrf_model_load(&m, p, 4096, 1), NRF_ERR_FORMAT);
    assert_non_null(strstr(nrf_last_error(), "tensor 'occ.density' has 8 values"));
    unlink(p);
}

/* field.arch that is not config.json's arch (found by fuzz_nrf): the message named the arch
 * from the file's buffer after closing it (a use after free under ASan). */
static void test_unknown_arch_message(void **state) {
    (void)state;
    char p[256];
    path_in(p, sizeof p, "arch.nrf");
    nrf_config cfg;
    nrf_config_default(&cfg, "vanilla");
    char *json = nrf_config_to_json(&cfg);
    assert_non_null(json);
    const char *archs[] = {"van", "nerfacto", "ngp"};
    for (int k = 0; k < 3; k++) {
        nrf_mf_writer *w = nrf_mf_writer_new();
        assert_int_equal(nrf_mf_set_str(w, "field.arch", archs[k]), NRF_OK);
        assert_int_equal(nrf_mf_set_str(w, "config.json", json), NRF_OK);
        assert_int_equal(nrf_mf_set_f64(w, "scene.near", 2), NRF_OK);
        assert_int_equal(nrf_mf_set_f64(w, "scene.far", 6), NRF_OK);
        assert_int_equal(nrf_mf_write(w, p), NRF_OK);
        nrf_mf_writer_free(w);
        nrf_model m;
        assert_int_equal(nrf_model_load(&m, p, 64, 1), NRF_ERR_FORMAT);
        char want[64];
        snprintf(want, sizeof want, "unknown model architecture '%s'", archs[k]);
        assert_non_null(strstr(nrf_last_error(), want));
        assert_non_null(strstr(nrf_last_error(), p));
    }
    free(json);
    unlink(p);
}

/* Numbers a C conversion cannot hold (found by fuzz_nrf under UBSan: a double of 8.8e199 in
 * scene.views converted to int): refused by name, never converted. */
static void write_vanilla(const char *path, const char *cfg_json, const double views[5]) {
    nrf_config cfg;
    nrf_config_default(&cfg, "vanilla");
    cfg.width = 8, cfg.depth = 2, cfg.n_fine = 0;
    char *json = nrf_config_to_json(&cfg);
    assert_non_null(json);
    nrf_field *f = nrf_vanilla_create(cfg.width, cfg.depth, cfg.freq_xyz, cfg.freq_dir);
    assert_non_null(f);
    int64_t np = (int64_t)f->n_params;
    nrf_field_destroy(f);
    float *params = calloc((size_t)np, sizeof(float));
    assert_non_null(params);
    nrf_mf_writer *w = nrf_mf_writer_new();
    assert_int_equal(nrf_mf_set_str(w, "field.arch", "vanilla"), NRF_OK);
    assert_int_equal(nrf_mf_set_str(w, "config.json", cfg_json ? cfg_json : json), NRF_OK);
    assert_int_equal(nrf_mf_set_f64(w, "scene.near", 2), NRF_OK);
    assert_int_equal(nrf_mf_set_f64(w, "scene.far", 6), NRF_OK);
    assert_int_equal(nrf_mf_set_f64s(w, "scene.views", views, 5), NRF_OK);
    assert_int_equal(nrf_mf_add_tensor(w, "coarse.params", NRF_DTYPE_F32, 1, &np, params), NRF_OK);
    assert_int_equal(nrf_mf_write(w, path), NRF_OK);
    nrf_mf_writer_free(w);
    free(params);
    free(json);
}

static void test_out_of_range_numbers(void **state) {
    (void)state;
    char p[256];
    path_in(p, sizeof p, "range.nrf");
    nrf_model m;
    const double ok[5] = {8, 8, 10, 4, 0}, huge[5] = {8.8e199, 8, 10, 4, 0},
                 neg[5] = {8, -3, 10, 4, 0};
    write_vanilla(p, NULL, ok);
    assert_int_equal(nrf_model_load(&m, p, 64, 0), NRF_OK);
    assert_int_equal(m.views.w, 8);
    nrf_model_free(&m);
    write_vanilla(p, NULL, huge);
    assert_int_equal(nrf_model_load(&m, p, 64, 0), NRF_ERR_FORMAT);
    assert_non_null(strstr(nrf_last_error(), "scene.views"));
    write_vanilla(p, NULL, neg);
    assert_int_equal(nrf_model_load(&m, p, 64, 0), NRF_ERR_FORMAT);
    assert_non_null(strstr(nrf_last_error(), "scene.views"));
    const char *bad_cfg[] = {
        "{\"arch\": \"vanilla\", \"width\": 1e300}", "{\"arch\": \"vanilla\", \"steps\": -1e300}",
        "{\"arch\": \"vanilla\", \"seed\": -1}", "{\"arch\": \"vanilla\", \"near\": 1e999}"};
    const char *key[] = {"\"width\"", "\"steps\"", "\"seed\"", "\"near\""};
    for (int k = 0; k < 4; k++) {
        write_vanilla(p, bad_cfg[k], ok);
        assert_int_equal(nrf_model_load(&m, p, 64, 0), NRF_ERR_FORMAT);
        assert_non_null(strstr(nrf_last_error(), key[k]));
        assert_non_null(strstr(nrf_last_error(), "out of range"));
    }
    unlink(p);
}

static void test_write_to_missing_dir(void **state) {
    (void)state;
    char p[256];
    path_in(p, sizeof p, "no/such/dir/model.nrf");
    nrf_mf_writer *w = sample_writer();
    assert_int_equal(nrf_mf_write(w, p), NRF_ERR_IO);
    assert_non_null(strstr(nrf_last_error(), p));
    assert_null(strchr(nrf_last_error(), '\n'));
    nrf_mf_writer_free(w);
    assert_false(nrf_file_exists(p));
    assert_int_equal(count_tmp_files(), 0);
    char d[256];
    path_in(d, sizeof d, "no");
    struct stat st;
    assert_int_not_equal(stat(d, &st), 0);
}

static void test_failed_write_keeps_old_file(void **state) {
    (void)state;
    char p[256];
    path_in(p, sizeof p, "keep.nrf");
    size_t len;
    unsigned char *good = sample_bytes("keep.nrf", &len);

    /* A much bigger model that cannot be written past a small file-size limit. */
    nrf_mf_writer *w = sample_writer();
    size_t nbig = 1 << 18;
    float *big = calloc(nbig, sizeof *big);
    int64_t sh[] = {(int64_t)nbig};
    assert_int_equal(nrf_mf_add_tensor(w, "big", NRF_DTYPE_F32, 1, sh, big), NRF_OK);
    free(big);
    struct rlimit old, lim;
    assert_int_equal(getrlimit(RLIMIT_FSIZE, &old), 0);
    lim = old;
    lim.rlim_cur = 64 * 1024;
    void (*prev)(int) = signal(SIGXFSZ, SIG_IGN);
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &lim), 0);
    nrf_status s = nrf_mf_write(w, p);
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &old), 0);
    signal(SIGXFSZ, prev);
    assert_int_equal(s, NRF_ERR_IO);
    assert_non_null(strstr(nrf_last_error(), p));
    assert_int_equal(count_tmp_files(), 0);
    size_t now_len;
    unsigned char *now = read_all(p, &now_len);
    assert_int_equal(now_len, len);
    assert_memory_equal(now, good, len);
    free(now);
    nrf_mf *r = NULL;
    assert_int_equal(nrf_mf_open(&r, p), NRF_OK);
    nrf_mf_close(r);

    /* Without the limit the same write succeeds and replaces the file. */
    assert_int_equal(nrf_mf_write(w, p), NRF_OK);
    assert_int_equal(nrf_mf_open(&r, p), NRF_OK);
    assert_true(nrf_mf_has_tensor(r, "big"));
    nrf_mf_close(r);

    /* Renaming onto a directory fails: the directory stays, no temporary is left. */
    char d[256];
    path_in(d, sizeof d, "adir");
    assert_int_equal(mkdir(d, 0700), 0);
    assert_int_equal(nrf_mf_write(w, d), NRF_ERR_IO);
    struct stat st;
    assert_int_equal(stat(d, &st), 0);
    assert_true(S_ISDIR(st.st_mode));
    assert_int_equal(count_tmp_files(), 0);
    nrf_mf_writer_free(w);
    free(good);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trip),
        cmocka_unit_test(test_writer_rejects_bad_input),
        cmocka_unit_test(test_truncated),
        cmocka_unit_test(test_flipped_tensor_byte),
        cmocka_unit_test(test_flipped_header_byte),
        cmocka_unit_test(test_newer_major),
        cmocka_unit_test(test_future_minor),
        cmocka_unit_test(test_hostile_fields),
        cmocka_unit_test(test_model_shape_checked_before_allocation),
        cmocka_unit_test(test_unknown_arch_message),
        cmocka_unit_test(test_out_of_range_numbers),
        cmocka_unit_test(test_write_to_missing_dir),
        cmocka_unit_test(test_failed_write_keeps_old_file),
    };
    return nrf_run_tests(tests, setup, teardown);
}
